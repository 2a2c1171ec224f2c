//! c10d's Gloo group across real processes on this machine: `dist-check` started twice with
//! a Slurm-style environment (the variables `srun` sets, set here), and by the project venv's
//! `torchrun --no-python --nproc_per_node=2`; a rank that dies makes the other's next
//! collective fail at once with an error, not hang; a launcher variable missing is named.
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn check_bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dist-check"))
}

/// `world` copies of dist-check with the variables `srun` would set.
fn slurm_ranks(world: usize, extra: &[&str]) -> Vec<Output> {
    let port = free_port().to_string();
    let children: Vec<_> = (0..world)
        .map(|rank| {
            check_bin()
                .args(extra)
                .env_remove("RANK")
                .env_remove("WORLD_SIZE")
                .env("SLURM_PROCID", rank.to_string())
                .env("SLURM_NTASKS", world.to_string())
                .env("SLURM_LOCALID", rank.to_string())
                .env("SLURM_JOB_NODELIST", "localhost")
                .env("MASTER_PORT", &port)
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    children.into_iter().map(|c| c.wait_with_output().unwrap()).collect()
}

fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr)
}

#[test]
fn a_slurm_style_environment_forms_a_group_of_three() {
    let outs = slurm_ranks(3, &["--timeout-s", "60"]);
    for (rank, o) in outs.iter().enumerate() {
        assert!(o.status.success(), "rank {rank}: {}", text(o));
        let line = String::from_utf8_lossy(&o.stdout);
        assert!(line.contains(&format!("rank {rank}/3 local {rank} via slurm")) && line.contains("all-reduce 6, broadcast ok, barrier ok"), "{line}");
    }
}

#[test]
fn torchrun_starts_a_two_rank_group() {
    let torchrun = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/torchrun");
    assert!(torchrun.is_file(), "{} is missing: run `cargo xtask setup`", torchrun.display());
    let port = free_port().to_string();
    let o = Command::new(&torchrun)
        .args(["--no-python", "--nproc_per_node=2", "--master_port", &port, env!("CARGO_BIN_EXE_dist-check"), "--timeout-s", "60"])
        .env_remove("RANK")
        .env_remove("SLURM_PROCID")
        .output()
        .unwrap();
    let out = text(&o);
    assert!(o.status.success(), "{out}");
    for rank in 0..2 {
        assert!(out.contains(&format!("rank {rank}/2 local {rank} via torchrun")) && out.contains("all-reduce 3, broadcast ok"), "{out}");
    }
}

#[test]
fn a_lost_rank_fails_the_others_collective_instead_of_hanging() {
    let t0 = Instant::now();
    let outs = slurm_ranks(2, &["--die-rank", "1", "--timeout-s", "10"]);
    assert!(t0.elapsed() < Duration::from_secs(60), "took {:?}", t0.elapsed());
    assert_eq!(outs[1].status.code(), Some(3), "{}", text(&outs[1]));
    let err = String::from_utf8_lossy(&outs[0].stderr).into_owned();
    assert!(!outs[0].status.success() && err.starts_with("error: after ") && err.contains("all-reduce (rank 0 of 2)"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}

#[test]
fn missing_launcher_variables_are_named() {
    let o = check_bin().env_remove("SLURM_PROCID").env("RANK", "0").env("WORLD_SIZE", "2").env_remove("MASTER_ADDR").env("MASTER_PORT", "1").output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("MASTER_ADDR is not set"), "{err}");
    let o = check_bin().env_remove("SLURM_PROCID").env_remove("RANK").env_remove("WORLD_SIZE").output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("no launcher variables"));
}
