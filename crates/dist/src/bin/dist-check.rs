//! `dist-check`: joins the c10d group its launcher describes (`torchrun --no-python
//! --nproc_per_node=N dist-check`, `srun dist-check`) and checks the collectives: an
//! all-reduce (the sum of `rank + 1` over the group), a broadcast from rank 0 and a barrier;
//! one line per rank on stdout, a non-zero exit and one error line when anything fails.
//!
//! Options: `--timeout-s S` (default 30), `--bench-floats N [--repeat K]` (also time K
//! all-reduces of N float32 values: the median in ms, e.g. 631M for ViT-H's gradients),
//! `--die-rank R` (rank R leaves after the barrier; the others' next all-reduce must fail
//! within the timeout: the lost-rank check).
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use tch::{Device, Kind, Tensor};

fn main() -> std::process::ExitCode {
    errline::exit_code(run())
}

fn run() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str| args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1)).cloned();
    let timeout_s: f64 = value("--timeout-s").map_or(Ok(30.0), |v| v.parse()).context("--timeout-s")?;
    let bench: Option<i64> = value("--bench-floats").map(|v| v.parse()).transpose().context("--bench-floats")?;
    let repeat: usize = value("--repeat").map_or(Ok(3), |v| v.parse()).context("--repeat")?;
    let die: Option<usize> = value("--die-rank").map(|v| v.parse()).transpose().context("--die-rank")?;
    let rdv = dist::Rendezvous::from_env()?.context("no launcher variables (RANK/WORLD_SIZE/MASTER_ADDR/MASTER_PORT of torchrun, or SLURM_PROCID/SLURM_NTASKS of srun)")?;
    let t0 = Instant::now();
    let pg = dist::ProcessGroup::gloo(&rdv, Duration::from_secs_f64(timeout_s))?;
    let joined = t0.elapsed().as_secs_f64();
    let (rank, world) = (pg.rank(), pg.world_size());
    tch::set_num_threads(1);
    let mut t = Tensor::full([4], (rank + 1) as f64, (Kind::Float, Device::Cpu));
    pg.all_reduce_sum(&mut t)?;
    let want = (world * (world + 1) / 2) as f64;
    let got = Vec::<f32>::try_from(&t)?;
    if got.iter().any(|&v| f64::from(v) != want) {
        bail!("all-reduce gave {got:?}, expected {want} everywhere");
    }
    let mut b = if rank == 0 { Tensor::arange(5, (Kind::Float, Device::Cpu)) } else { Tensor::zeros([5], (Kind::Float, Device::Cpu)) };
    pg.broadcast(&mut b, 0)?;
    let got_b = Vec::<f32>::try_from(&b)?;
    if got_b != [0.0, 1.0, 2.0, 3.0, 4.0] {
        bail!("broadcast gave {got_b:?}");
    }
    pg.barrier()?;
    let mut line = format!("rank {rank}/{world} local {} via {}: joined in {joined:.2} s, all-reduce {want}, broadcast ok, barrier ok", rdv.local_rank, rdv.launcher);
    if let Some(n) = bench {
        let mut big = Tensor::ones([n], (Kind::Float, Device::Cpu));
        let mut ms = Vec::new();
        for _ in 0..repeat.max(1) {
            let s = Instant::now();
            pg.all_reduce_sum(&mut big)?;
            ms.push(s.elapsed().as_secs_f64() * 1e3);
        }
        ms.sort_by(f64::total_cmp);
        line.push_str(&format!(", all-reduce of {n} floats: median {:.1} ms over {} (min {:.1}, max {:.1})", ms[ms.len() / 2], ms.len(), ms[0], ms[ms.len() - 1]));
    }
    println!("{line}");
    if let Some(d) = die {
        if rank == d {
            std::process::exit(3);
        }
        let s = Instant::now();
        let mut again = Tensor::ones([4], (Kind::Float, Device::Cpu));
        match pg.all_reduce_sum(&mut again) {
            Ok(()) => bail!("rank {d} left, yet the all-reduce completed"),
            Err(e) => bail!("after {:.2} s: {e}", s.elapsed().as_secs_f64()),
        }
    }
    Ok(())
}
