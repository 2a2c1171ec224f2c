//! Data-parallel `hamer train` on c10d's Gloo group (CPU): two ranks under the venv's
//! `torchrun --no-python --nproc_per_node=2`, with the config's `batch_size = 16` the global
//! batch (8 per rank), reach the weights of one process with `batch_size = 16` after 20
//! steps of the `micro` preset (to float32 rounding), with and without a stop-and-resume in
//! the middle; two ranks started with the variables `srun` sets train too, and when one is
//! killed the other stops with an error naming what happened while the last checkpoint stays
//! resumable; a BatchNorm backbone trains with its statistics synchronised over the ranks
//! (SyncBN) and takes the one-process step; what the group cannot train yet is refused.
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn hamer() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_hamer"));
    for v in ["RANK", "WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT", "LOCAL_RANK", "SLURM_PROCID", "SLURM_NTASKS", "SLURM_LOCALID", "SLURM_JOB_NODELIST", "SLURM_NODELIST"] {
        c.env_remove(v);
    }
    c
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr)
}

fn free_port() -> String {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port().to_string()
}

fn torchrun() -> PathBuf {
    let t = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/torchrun");
    assert!(t.is_file(), "{} is missing: run `cargo xtask setup`", t.display());
    t
}

/// 32 studio samples of 64 px and the micro preset with a global batch of 16.
fn setup(dir: &Path) -> (PathBuf, PathBuf) {
    let data = dir.join("data");
    let o = hamer().args(["synth", "--domain", "studio", "--count", "32", "--seed", "1", "--image-size", "64", "--spp", "1", "--out", s(&data)]).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let o = hamer().args(["train", "--print-config", "micro"]).output().unwrap();
    let cfg = String::from_utf8_lossy(&o.stdout).replace("\nbatch_size = 8\n", "\nbatch_size = 16\n");
    assert!(cfg.contains("\nbatch_size = 16\n"));
    let path = dir.join("cfg.toml");
    std::fs::write(&path, cfg).unwrap();
    (data, path)
}

fn floats(path: &Path) -> Vec<(String, Vec<f32>)> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut out: Vec<(String, Vec<f32>)> = st
        .tensors()
        .into_iter()
        .filter(|(_, v)| v.dtype() == safetensors::Dtype::F32)
        .map(|(k, v)| (k, v.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()))
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

fn max_diff(a: &Path, b: &Path) -> f32 {
    let (a, b) = (floats(a), floats(b));
    assert_eq!(a.len(), b.len());
    let mut m = 0f32;
    for ((ka, va), (kb, vb)) in a.iter().zip(&b) {
        assert_eq!(ka, kb);
        for (x, y) in va.iter().zip(vb) {
            m = m.max((x - y).abs());
        }
    }
    m
}

fn summary(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap()
}

fn train_torchrun(cfg: &Path, data: &Path, out: &Path, extra: &[&str]) -> String {
    let port = free_port();
    let o = Command::new(torchrun())
        .args(["--no-python", "--nproc_per_node=2", "--master_port", &port, env!("CARGO_BIN_EXE_hamer"), "train", "--config", s(cfg), "--data", s(data), "--out", s(out), "--steps", "20", "--quiet", "--threads", "1"])
        .args(extra)
        .env_remove("RANK")
        .env_remove("SLURM_PROCID")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    text(&o)
}

#[test]
fn two_ranks_under_torchrun_reach_the_one_process_weights() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, cfg) = setup(tmp.path());
    let one = tmp.path().join("one");
    let o = hamer().args(["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&one), "--steps", "20", "--quiet", "--threads", "1"]).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));

    let two = tmp.path().join("two");
    let log = train_torchrun(&cfg, &data, &two, &[]);
    assert!(log.contains("data-parallel over 2 ranks (torchrun, Gloo") && log.contains("global batch 16, 8 per rank"), "{log}");
    let d = max_diff(&one.join("model.safetensors"), &two.join("model.safetensors"));
    eprintln!("one process vs two ranks after 20 steps: max |weight difference| = {d:e}");
    assert!(d < 1e-4, "two ranks end {d} away from one process");
    // The logged losses are the global batch's, as one process logs them.
    let (a, b) = (summary(&one), summary(&two));
    for key in ["first_loss", "last_loss"] {
        let (x, y) = (a[key].as_f64().unwrap(), b[key].as_f64().unwrap());
        assert!((x - y).abs() <= 1e-5 * x.abs().max(1.0), "{key}: {x} vs {y}");
    }
    assert_eq!(b["steps"].as_u64(), Some(20));

    // Stopped at step 10 and resumed: every rank restores the same state.
    let split = tmp.path().join("split");
    train_torchrun(&cfg, &data, &split, &["--stop-after", "10"]);
    assert!(split.join("last.safetensors").is_file() && !split.join("model.safetensors").exists());
    let log = train_torchrun(&cfg, &data, &split, &["--resume"]);
    assert!(log.contains("step 20 of 20 (10 this call, resumed from step 10)"), "{log}");
    assert_eq!(max_diff(&two.join("model.safetensors"), &split.join("model.safetensors")), 0.0, "the resumed run differs from the uninterrupted one");
}

/// Rank `rank` of 2 with the variables `srun` sets.
fn slurm_rank(rank: usize, port: &str, args: &[&str]) -> Child {
    hamer()
        .args(args)
        .env("SLURM_PROCID", rank.to_string())
        .env("SLURM_NTASKS", "2")
        .env("SLURM_LOCALID", rank.to_string())
        .env("SLURM_JOB_NODELIST", "localhost")
        .env("MASTER_PORT", port)
        .env("HAMER_DIST_TIMEOUT_S", "20")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn slurm_style_ranks_train_and_a_killed_rank_stops_the_other() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, cfg) = setup(tmp.path());
    let text_cfg = std::fs::read_to_string(&cfg).unwrap().replace("\ncheckpoint_every = 50\n", "\ncheckpoint_every = 10\n");
    std::fs::write(&cfg, text_cfg).unwrap();
    let run = tmp.path().join("run");
    let args = ["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&run), "--steps", "100000", "--quiet", "--threads", "1"];
    let port = free_port();
    let r0 = slurm_rank(0, &port, &args);
    let mut r1 = slurm_rank(1, &port, &args);
    // Kill rank 1 once rank 0 has written a checkpoint.
    let t0 = Instant::now();
    while !run.join("last.safetensors").is_file() {
        assert!(t0.elapsed() < Duration::from_secs(120), "no checkpoint after two minutes");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(300));
    r1.kill().unwrap();
    let _ = r1.wait();
    let killed = Instant::now();
    let o = r0.wait_with_output().unwrap();
    let waited = killed.elapsed();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!o.status.success(), "rank 0 went on without rank 1: {err}");
    assert!(waited < Duration::from_secs(40), "rank 0 took {waited:?} to stop");
    assert!(err.contains("data-parallel training: step") && err.contains("a rank of the 2 has stopped or is too slow"), "{err}");
    assert_eq!(err.lines().filter(|l| l.starts_with("error:")).count(), 1, "{err}");
    // The last checkpoint is intact: two ranks resume from it.
    let port = free_port();
    // Resume to ten steps past the last logged step (the checkpoint is at or before it).
    let log = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    let last: u64 = log.lines().filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok()).filter_map(|v| v["step"].as_u64()).max().unwrap();
    let stop = (last + 10).to_string();
    let args = ["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&run), "--steps", "100000", "--resume", "--stop-after", &stop, "--quiet", "--threads", "1"];
    let (a, b) = (slurm_rank(0, &port, &args), slurm_rank(1, &port, &args));
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    assert!(a.status.success() && b.status.success(), "{}\n{}", text(&a), text(&b));
    assert!(text(&a).contains("via slurm") || text(&a).contains("(slurm, Gloo"), "{}", text(&a));
    assert!(text(&a).contains(&format!("step {stop} of 100000")) && text(&a).contains("resumed from step"), "{}", text(&a));
}

#[test]
fn what_the_group_cannot_train_yet_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, cfg) = setup(tmp.path());
    let odd = tmp.path().join("odd.toml");
    std::fs::write(&odd, std::fs::read_to_string(&cfg).unwrap().replace("\nbatch_size = 16\n", "\nbatch_size = 15\n")).unwrap();
    for (config, want) in [(s(&odd).to_string(), "the global batch of 15 does not split over 2 ranks"), ("smoke_resnet_keypoints".to_string(), "BatchNorm outside the backbone is not synchronised")] {
        let port = free_port();
        let run = tmp.path().join(format!("run-{}", want.len()));
        let args = ["train", "--config", &config, "--data", s(&data), "--out", s(&run), "--steps", "2", "--quiet"];
        let (a, b) = (slurm_rank(0, &port, &args), slurm_rank(1, &port, &args));
        let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
        for o in [&a, &b] {
            assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains(want), "{}", text(o));
        }
    }
}

#[test]
fn batchnorm_backbones_take_the_one_process_step_with_synchronised_statistics() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let o = hamer().args(["synth", "--domain", "studio", "--count", "32", "--seed", "1", "--image-size", "128", "--spp", "1", "--out", s(&data)]).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let o = hamer().args(["train", "--print-config", "smoke_resnet"]).output().unwrap();
    let cfg = String::from_utf8_lossy(&o.stdout).replace("\nbatch_size = 8\n", "\nbatch_size = 16\n");
    assert!(cfg.contains("\nbatch_size = 16\n"));
    let path = tmp.path().join("resnet.toml");
    std::fs::write(&path, cfg).unwrap();
    let one = tmp.path().join("one");
    let o = hamer().args(["train", "--config", s(&path), "--data", s(&data), "--out", s(&one), "--steps", "1", "--quiet", "--threads", "1"]).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let two = tmp.path().join("two");
    let port = free_port();
    let o = Command::new(torchrun())
        .args(["--no-python", "--nproc_per_node=2", "--master_port", &port, env!("CARGO_BIN_EXE_hamer"), "train", "--config", s(&path), "--data", s(&data), "--out", s(&two), "--steps", "1", "--quiet", "--threads", "1"])
        .env_remove("RANK")
        .env_remove("SLURM_PROCID")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    // The weights and the BatchNorm running statistics after one step of the global batch:
    // each rank normalised with the whole batch's statistics and got its whole gradient.
    let d = max_diff(&one.join("model.safetensors"), &two.join("model.safetensors"));
    eprintln!("ResNet, one process vs two ranks after one step: max |difference| = {d:e}");
    assert!(d < 1e-4, "two ranks end {d} away from one process");
}

#[test]
fn two_ranks_stream_hamers_shards_as_one_process_does() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("hamer_training_data");
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/hamer_data/tars");
    for d in data::mixture::MIX_ALL {
        let dir = root.join("dataset_tars").join(d.folder);
        std::fs::create_dir_all(&dir).unwrap();
        for shard in ["000000.tar", "000001.tar"] {
            std::fs::copy(fixture.join(shard), dir.join(shard)).unwrap();
        }
    }
    let spec = format!("hamer-tars:{}", s(&root));
    let o = hamer().args(["train", "--print-config", "micro"]).output().unwrap();
    let cfg = tmp.path().join("cfg.toml");
    std::fs::write(&cfg, String::from_utf8_lossy(&o.stdout).replace("\nbatch_size = 8\n", "\nbatch_size = 16\n")).unwrap();
    let one = tmp.path().join("one");
    let o = hamer().args(["train", "--config", s(&cfg), "--data", &spec, "--out", s(&one), "--steps", "6", "--quiet", "--threads", "1"]).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let run = |out: &Path, extra: &[&str]| {
        let port = free_port();
        let o = Command::new(torchrun())
            .args(["--no-python", "--nproc_per_node=2", "--master_port", &port, env!("CARGO_BIN_EXE_hamer"), "train", "--config", s(&cfg), "--data", &spec, "--out", s(out), "--steps", "6", "--quiet", "--threads", "1"])
            .args(extra)
            .env_remove("RANK")
            .env_remove("SLURM_PROCID")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o));
        text(&o)
    };
    let two = tmp.path().join("two");
    run(&two, &[]);
    let d = max_diff(&one.join("model.safetensors"), &two.join("model.safetensors"));
    eprintln!("streamed shards, one process vs two ranks after 6 steps: max |weight difference| = {d:e}");
    assert!(d < 1e-4, "two ranks end {d} away from one process");
    // Stopped at step 3 and resumed: every rank's stream continues from the saved position.
    let split = tmp.path().join("split");
    run(&split, &["--stop-after", "3"]);
    let log = run(&split, &["--resume"]);
    assert!(log.contains("resumed from step 3"), "{log}");
    assert_eq!(max_diff(&two.join("model.safetensors"), &split.join("model.safetensors")), 0.0);
}
