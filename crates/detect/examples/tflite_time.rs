//! Median wall time of parsing, preparing and running a TFLite model on the CPU, with a
//! random input of the model's shape:
//!
//! ```text
//! cargo run --release -p detect --example tflite_time -- MODEL.tflite [RUNS] [THREADS] [BATCH] [profile]
//! ```
//! (defaults: 20 runs after one warm-up, 2 libtorch threads, batch 1). With `profile`,
//! the median time of each operator over the runs is also summed by operator type and
//! the slowest operators are listed.
use std::time::Instant;

use detect::tflite::{Interpreter, Model};
use tch::{Device, Kind, Tensor};

fn median_ms<E>(n: usize, mut f: impl FnMut() -> Result<(), E>) -> Result<f64, E> {
    let mut times = Vec::with_capacity(n);
    for _ in 0..n {
        let t = Instant::now();
        f()?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args.next().ok_or("usage: tflite_time MODEL.tflite [RUNS] [THREADS] [BATCH]")?;
    let runs: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(20).max(1);
    let threads: i32 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(2);
    let batch: i64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(1);
    tch::set_num_threads(threads);
    let bytes = std::fs::read(&path)?;
    let parse = median_ms(5, || Model::from_bytes(&bytes).map(drop))?;
    let model = Model::from_bytes(&bytes)?;
    let prepare = median_ms(5, || Interpreter::new(&model, Device::Cpu).map(drop))?;
    let net = Interpreter::new(&model, Device::Cpu)?;
    let info = &model.inputs()[0];
    let mut shape = info.shape.clone();
    shape[0] = batch;
    let x = Tensor::rand(&shape, (Kind::Float, Device::Cpu));
    net.run(&[(&info.name, &x)])?;
    let run = median_ms(runs, || net.run(&[(&info.name, &x)]).map(drop))?;
    println!("{path}: parse {parse:.2} ms, prepare {prepare:.2} ms, run {run:.2} ms (batch {batch}, median of {runs}, {threads} threads)");
    if args.next().as_deref() == Some("profile") {
        let profiles = (0..runs).map(|_| net.profile(&[(&info.name, &x)])).collect::<Result<Vec<_>, _>>()?;
        let steps: Vec<(f64, &detect::tflite::StepTime)> = (0..profiles[0].len())
            .map(|k| {
                let mut t: Vec<f64> = profiles.iter().map(|p| p[k].seconds * 1e3).collect();
                t.sort_by(f64::total_cmp);
                (t[t.len() / 2], &profiles[0][k])
            })
            .collect();
        let mut by_kind: Vec<(&str, f64, usize)> = Vec::new();
        for (t, s) in &steps {
            match by_kind.iter_mut().find(|(k, _, _)| *k == s.operator) {
                Some(e) => {
                    e.1 += t;
                    e.2 += 1;
                }
                None => by_kind.push((s.operator, *t, 1)),
            }
        }
        by_kind.sort_by(|a, b| b.1.total_cmp(&a.1));
        let total: f64 = steps.iter().map(|(t, _)| t).sum();
        println!("sum of operator medians {total:.2} ms over {} operators", steps.len());
        for (kind, t, n) in by_kind {
            println!("  {kind:<20} {n:>4} ops {t:>8.2} ms {:>5.1} %", 100.0 * t / total);
        }
        let mut slow = steps.clone();
        slow.sort_by(|a, b| b.0.total_cmp(&a.0));
        for (t, s) in slow.iter().take(20) {
            println!("  op {:>3} {:<20} {:>7.3} ms -> {:?}", s.index, s.operator, t, s.output_shape);
        }
    }
    Ok(())
}
