//! Training-batch throughput from HaMeR's shards: hands per second that the trainer's
//! streamed loader (`data::mixture::StreamLoader`: the `mix_all` draws, shards read, the
//! low1 filters, images decoded, HaMeR's augmentation, 256 px crops, batches of 32 as the
//! `hamer` training preset) delivers, the median of several runs.
//!
//! ```text
//! cargo run --release -p data --example mix_throughput -- [--root hamer_training_data] [--batches 20] [--runs 5] [--batch-size 32]
//! ```
//!
//! Without `--root` the fixture's two shards (`tests/fixtures/hamer_data/tars`) are copied
//! into every `mix_all` folder of a temporary release. Threads: rayon's default (one per
//! core; `RAYON_NUM_THREADS`).

use std::sync::Arc;
use std::time::Instant;

use data::augment::AugmentConfig;
use data::loader::LoaderConfig;
use data::mixture::{Mixture, StreamLoader, StreamPosition, MIX_ALL};

fn main() -> std::process::ExitCode {
    errline::exit_code(run())
}

fn run() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str| args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1)).cloned();
    let batches: usize = value("--batches").map_or(Ok(20), |v| v.parse())?;
    let runs: usize = value("--runs").map_or(Ok(5), |v| v.parse())?;
    let batch_size: usize = value("--batch-size").map_or(Ok(32), |v| v.parse())?;
    let tmp = tempfile::tempdir()?;
    let root = match value("--root") {
        Some(r) => std::path::PathBuf::from(r),
        None => {
            let fixture = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/hamer_data/tars");
            for d in &MIX_ALL {
                let dir = tmp.path().join("dataset_tars").join(d.folder);
                std::fs::create_dir_all(&dir)?;
                for s in ["000000.tar", "000001.tar"] {
                    std::fs::copy(fixture.join(s), dir.join(s))?;
                }
            }
            tmp.path().to_path_buf()
        }
    };
    let mixture = Arc::new(Mixture::mix_all(&root)?);
    eprintln!("{}", mixture.describe());
    let cfg = LoaderConfig { seed: 0, batch_size, crop_size: 256, rescale_factor: 2.0, augment: AugmentConfig::hamer() };
    let mut rates = Vec::new();
    for run in 0..runs {
        // Each run draws a new part of the stream (its batches start where the last ended),
        // with the stream's start-up (reader threads, buffers) inside the timing.
        let start = Instant::now();
        let first = run * batches;
        let mut loader = StreamLoader::spawn(mixture.clone(), LoaderConfig { seed: run as u64, ..cfg.clone() }, StreamPosition::default(), first, first + batches, 2, data::loader::Shard::WHOLE);
        let mut hands = 0usize;
        while let Some(b) = loader.next_batch() {
            hands += b.map_err(anyhow::Error::msg)?.0.size;
        }
        let s = start.elapsed().as_secs_f64();
        rates.push(hands as f64 / s);
        eprintln!("run {run}: {hands} hands in {s:.2} s: {:.1} hands/s", hands as f64 / s);
    }
    rates.sort_by(f64::total_cmp);
    println!("median {:.1} hands/s over {runs} runs ({} rayon threads, batches of {batch_size} at 256 px)", rates[rates.len() / 2], rayon::current_num_threads());
    Ok(())
}
