//! Reader throughput: hands decoded, filtered and cropped per second from local HaMeR shards
//! (`data::hamer_tars::TarReader`, 256 px crops), the median of several passes.
//!
//! ```text
//! cargo run --release -p data --example tar_throughput -- [--shards 'DIR/{000000..000009}.tar'] [--repeat 40] [--runs 5]
//! ```
//!
//! Without `--shards` it reads the fixture's two shards (`tests/fixtures/hamer_data/tars`),
//! each listed `--repeat` times. Threads: rayon's default (one per core; `RAYON_NUM_THREADS`).

use std::time::Instant;

use data::hamer_tars::{FilterConfig, TarReader};

fn main() -> std::process::ExitCode {
    errline::exit_code(run())
}

fn run() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str| args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1)).cloned();
    let repeat: usize = value("--repeat").map_or(Ok(40), |v| v.parse())?;
    let runs: usize = value("--runs").map_or(Ok(5), |v| v.parse())?;
    let patterns: Vec<String> = match value("--shards") {
        Some(p) => vec![p],
        None => {
            let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/hamer_data/tars");
            (0..repeat).flat_map(|_| [format!("{dir}/000000.tar"), format!("{dir}/000001.tar")]).collect()
        }
    };
    let mut rates = Vec::new();
    for run in 0..runs {
        let start = Instant::now();
        let mut reader = TarReader::new(&patterns, FilterConfig::low1())?;
        let mut hands = 0usize;
        for item in reader.by_ref() {
            item?;
            hands += 1;
        }
        let s = start.elapsed().as_secs_f64();
        rates.push(hands as f64 / s);
        eprintln!("run {run}: {hands} hands ({} read) in {s:.2} s: {:.1} hands/s", reader.counts.hands_read, hands as f64 / s);
    }
    rates.sort_by(f64::total_cmp);
    println!("median {:.1} hands/s over {runs} runs ({} rayon threads)", rates[rates.len() / 2], rayon::current_num_threads());
    Ok(())
}
