//! `hamer bench`: throughput numbers, printed as Markdown tables.
//!
//! Modes (`--mode`):
//! - `forward` (the default): wall time and peak memory of the network (backbone +
//!   head) forward pass with random weights, without gradients, at several batch sizes;
//! - `synth`: synthetic-world generation samples/s per domain (rayon);
//! - `loader`: training-batch samples/s (crop + augment + batch) from an in-memory set;
//! - `train`: trainer samples/s (optimizer steps/s x batch) of training presets, timed
//!   through the trainer itself ([`hamer::train::run`]);
//! - `detect`: photos to hands (MediaPipe Hands on the TFLite executor) and to fitted 3D
//!   hands ([`hamer::landmark_fit`]), per image and per hand; `cargo xtask bench-detect` runs
//!   it beside the `mediapipe` Python package on the same images.
//!
//! Each prints the machine first (cores, CPU model, thread counts, load average).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use data::augment::AugmentConfig;
use data::loader::{make_batch, LoaderConfig};
use data::sample::Sample;
use data::synth::{Domain, HandModels, SynthConfig, World};
use hamer::model::{Config, Hamer};
use hamer::train::{presets, RunDir, RunOptions, TrainData, Trainer};
use tch::{Device, Kind, Tensor};

/// What to measure.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// Network forward pass (no gradients), per batch size.
    Forward,
    /// Synthetic-world generation, per domain.
    Synth,
    /// Training batches (crop + augment + batch) from memory, per batch size.
    Loader,
    /// Training steps of the CPU presets, per preset and batch size.
    Train,
    /// Hand detection and the landmark fit on photos, per image and per hand.
    Detect,
}

/// Throughput benchmarks: network forward pass (default), data generation, loader, training.
///
/// `--mode forward`: for each batch size one warm-up pass, then `--runs` timed passes of
/// the network of `--preset` (an architecture, or a training preset's model) with random
/// weights at its crop size; the median, minimum and maximum wall time and the
/// process's peak resident memory so far (`VmHWM` of /proc/self/status).
///
/// `--mode synth`: per domain, `--runs` batches of `--count` samples of `--image-size`
/// px at `--spp` (after one warm-up batch), generated in parallel; median samples/s.
///
/// `--mode loader`: `--steps` training batches per run from an in-memory set of 64
/// training-mixture samples (`--image-size` px frames, `--crop-size` px crops, the
/// paper's augmentation); median samples/s over `--runs` runs.
///
/// `--mode train`: per preset of `--train-presets` and batch size, `--runs` calls of the
/// trainer of `1 + --steps` steps each on 64 in-memory studio samples (adversarial
/// term on, as in the presets); the first step of each call is a warm-up. Step times
/// come from the trainer's own log (metrics.jsonl, every step); the median step time
/// gives steps/s and samples/s = steps/s x batch.
///
/// `--mode detect`: per image of `--images`, one warm-up call, then `--runs` timed calls of
/// the detector (palm detector + landmark model, MediaPipe's defaults) and of the detector
/// followed by the landmark fit of every hand (built-in hand); medians per image, and the
/// sums over images divided by the hands found (ms per hand). `--json FILE` also writes the
/// numbers; `--reference FILE` prints the `mediapipe` package's numbers for the same images
/// beside them (`cargo xtask bench-detect` runs both).
#[derive(Debug, Args)]
#[command(
    after_help = "Examples:\n  hamer bench                       # ViT-H + head, batch 1 and 8, 3 runs\n  hamer bench --preset small --batch-sizes 1,8,32 --runs 5\n  hamer bench --mode synth --count 32 --runs 3\n  hamer bench --mode loader --batch-sizes 16,64\n  hamer bench --mode train --train-presets micro,cpu_resnet,cpu_vit --batch-sizes 16"
)]
pub struct BenchArgs {
    /// What to measure.
    #[arg(long, value_enum, default_value_t = Mode::Forward)]
    mode: Mode,
    /// Model of --mode forward: an architecture (hamer, hamer_resnet50, small, small_resnet,
    /// tiny, micro) or a training preset (its model, e.g. cpu_vit).
    #[arg(long, default_value = "hamer")]
    preset: String,
    /// Comma-separated batch sizes (default: 1,8 for forward, 16 for loader and train).
    #[arg(long, value_delimiter = ',')]
    batch_sizes: Option<Vec<i64>>,
    /// Timed runs per row (forward and synth after one warm-up run).
    #[arg(long, default_value_t = 3)]
    runs: usize,
    /// Training presets of --mode train (see `hamer train --print-config`).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "micro,cpu_resnet,cpu_vit,small_resnet,small"
    )]
    train_presets: Vec<String>,
    /// Samples per generated batch (--mode synth).
    #[arg(long, default_value_t = 32)]
    count: usize,
    /// Frame side in pixels of generated samples (--mode synth and loader).
    #[arg(long, default_value_t = 128)]
    image_size: u32,
    /// Anti-aliasing samples per pixel (--mode synth).
    #[arg(long, default_value_t = 1)]
    spp: u32,
    /// Crop side in pixels (--mode loader).
    #[arg(long, default_value_t = 128)]
    crop_size: usize,
    /// Batches per loader run, or timed steps per trainer call (--mode loader and train).
    #[arg(long, default_value_t = 8)]
    steps: usize,
    /// libtorch intra-op threads (default: libtorch's choice).
    #[arg(long)]
    threads: Option<i32>,
    /// Device: cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Photos of --mode detect (files or one folder).
    #[arg(long, value_name = "FILES|DIR", num_args = 1..)]
    images: Vec<PathBuf>,
    /// Folder of the hand models (--mode detect; default: where `cargo xtask setup` puts them).
    #[arg(long, value_name = "DIR")]
    models: Option<PathBuf>,
    /// Also write the numbers of --mode detect as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// --mode detect: the JSON of the `mediapipe` package's run on the same images
    /// (crates/detect/bench/mediapipe_hands.py), to print beside ours with the ratio.
    #[arg(long, value_name = "FILE")]
    reference: Option<PathBuf>,
}

/// Peak resident set size of this process in MiB (`VmHWM`), when the kernel reports it.
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// The middle value, or the mean of the two middle values for an even count.
fn median(values: &mut [f64]) -> f64 {
    values.sort_by(|a, c| a.total_cmp(c));
    let n = values.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    }
}

/// One line naming the machine: logical cores, CPU model, thread pools, load average.
fn machine() -> String {
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let load = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map_or("n/a".into(), |t| {
            t.split_whitespace().take(3).collect::<Vec<_>>().join(" ")
        });
    format!(
        "machine: {cores} logical cores ({cpu}), {} rayon threads, {} libtorch threads, load average {load}",
        rayon::current_num_threads(),
        tch::get_num_threads()
    )
}

/// Runs `hamer bench`.
pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    if args.runs == 0 {
        bail!("--runs must be at least 1");
    }
    if let Some(n) = args.threads {
        tch::set_num_threads(n);
    }
    match args.mode {
        Mode::Forward => forward(&args),
        Mode::Synth => synth(&args),
        Mode::Loader => loader(&args),
        Mode::Train => train_steps(&args),
        Mode::Detect => detect(&args),
    }
}

fn batch_sizes(args: &BenchArgs, default: &[i64]) -> anyhow::Result<Vec<i64>> {
    let sizes = args.batch_sizes.clone().unwrap_or_else(|| default.to_vec());
    if sizes.is_empty() || sizes.iter().any(|&b| b < 1) {
        bail!("every batch size must be at least 1, got {sizes:?}");
    }
    Ok(sizes)
}

/// `--mode forward`.
fn forward(args: &BenchArgs) -> anyhow::Result<()> {
    let config = Config::preset(&args.preset)
        .or_else(|| presets::preset(&args.preset).map(|t| t.model))
        .with_context(|| {
            format!(
                "unknown preset {:?} (expected an architecture of {:?} or a training preset of {:?})",
                args.preset,
                Config::PRESETS,
                presets::NAMES
            )
        })?;
    let batch_sizes = batch_sizes(args, &[1, 8])?;
    let device = torch_env::device::parse_device(&args.device)?;
    tch::manual_seed(0);
    let mano = mano::ManoModel::builtin(mano::Side::Right);
    let model = Hamer::new(&config, &mano, device)?;
    let params: i64 = model
        .var_store()
        .trainable_variables()
        .iter()
        .map(|t| t.numel() as i64)
        .sum();
    println!("{}", machine());
    println!(
        "preset {} ({:.1} M parameters), device {:?}, {} threads, {} timed runs after 1 warm-up",
        args.preset,
        params as f64 / 1e6,
        device,
        tch::get_num_threads(),
        args.runs
    );
    println!("| batch | median s | min s | max s | median s / image | peak RSS MiB |");
    println!("|---:|---:|---:|---:|---:|---:|");
    for &b in &batch_sizes {
        let side = config.image_size;
        let img = Tensor::randn([b, 3, side, side], (Kind::Float, device));
        let mut times = Vec::with_capacity(args.runs);
        for run in 0..=args.runs {
            let start = std::time::Instant::now();
            let out = model.forward_network(&img)?;
            // Reading a value waits for asynchronous (CUDA) work to finish.
            let _ = out.pred_cam_t.sum(Kind::Float).double_value(&[]);
            if matches!(device, Device::Cuda(_)) {
                tch::Cuda::synchronize(0);
            }
            if run > 0 {
                times.push(start.elapsed().as_secs_f64());
            }
        }
        let median = median(&mut times);
        let peak = peak_rss_mib().map_or("n/a".to_string(), |m| format!("{m:.0}"));
        println!(
            "| {b} | {median:.3} | {:.3} | {:.3} | {:.3} | {peak} |",
            times[0],
            times[times.len() - 1],
            median / b as f64
        );
    }
    Ok(())
}

/// `--mode synth`.
fn synth(args: &BenchArgs) -> anyhow::Result<()> {
    if args.count == 0 {
        bail!("--count must be at least 1");
    }
    println!("{}", machine());
    println!(
        "synthetic generation: {} px frames, spp {}, batches of {} samples, {} timed batches after 1 warm-up per domain",
        args.image_size, args.spp, args.count, args.runs
    );
    println!("| domain | median samples/s | min samples/s | max samples/s | median ms / sample |");
    println!("|---|---:|---:|---:|---:|");
    for domain in Domain::ALL {
        let mut cfg = SynthConfig::single(domain, 0, args.count * (args.runs + 1), args.image_size);
        cfg.spp = args.spp;
        cfg.validate()
            .context("checking the synthetic configuration")?;
        let world = World::new(cfg, HandModels::builtin()?)?;
        let mut rates = Vec::with_capacity(args.runs);
        for run in 0..=args.runs {
            let start = Instant::now();
            let samples = world.generate(run * args.count..(run + 1) * args.count)?;
            let dt = start.elapsed().as_secs_f64();
            if run > 0 {
                rates.push(samples.len() as f64 / dt.max(1e-9));
            }
        }
        let med = median(&mut rates);
        println!(
            "| {} | {med:.1} | {:.1} | {:.1} | {:.2} |",
            domain.name(),
            rates[0],
            rates[rates.len() - 1],
            1000.0 / med
        );
    }
    Ok(())
}

/// In-memory samples for the loader and trainer benchmarks.
fn samples(cfg: SynthConfig) -> anyhow::Result<Vec<Sample>> {
    let n = cfg.count;
    Ok(World::new(cfg, HandModels::builtin()?)?.generate(0..n)?)
}

/// `--mode loader`.
fn loader(args: &BenchArgs) -> anyhow::Result<()> {
    let batch_sizes = batch_sizes(args, &[16])?;
    if args.steps == 0 || !(16..=1024).contains(&args.crop_size) {
        bail!("--steps must be at least 1 and --crop-size in 16..=1024");
    }
    let mut cfg = SynthConfig::training(0, 64, args.image_size);
    cfg.spp = 1;
    let set = samples(cfg)?;
    let indices: Vec<usize> = (0..set.len()).collect();
    println!("{}", machine());
    println!(
        "loader: {} in-memory samples ({} px frames) -> {} px crops, paper augmentation, {} batches per run, {} runs",
        set.len(),
        args.image_size,
        args.crop_size,
        args.steps,
        args.runs
    );
    println!("| batch | median samples/s | min samples/s | max samples/s | median ms / batch |");
    println!("|---:|---:|---:|---:|---:|");
    for &b in &batch_sizes {
        let lc = LoaderConfig {
            seed: 0,
            batch_size: b as usize,
            crop_size: args.crop_size,
            rescale_factor: 2.0,
            augment: AugmentConfig::hamer(),
        };
        // Warm-up: first touches of the sample images and the rayon pool.
        let _ = make_batch(&set, &indices, &lc, 0);
        let mut rates = Vec::with_capacity(args.runs);
        for run in 0..args.runs {
            let start = Instant::now();
            let mut made = 0;
            for k in 0..args.steps {
                made += make_batch(&set, &indices, &lc, 1 + run * args.steps + k).size;
            }
            rates.push(made as f64 / start.elapsed().as_secs_f64().max(1e-9));
        }
        let med = median(&mut rates);
        println!(
            "| {b} | {med:.1} | {:.1} | {:.1} | {:.1} |",
            rates[0],
            rates[rates.len() - 1],
            1000.0 * b as f64 / med
        );
    }
    Ok(())
}

/// Per-step wall times from a trainer log: the log's `samples_per_s` is the rate
/// since the call started, so step `k` ended `k * batch / rate` seconds in.
fn step_times(metrics: &str, batch: usize) -> anyhow::Result<Vec<f64>> {
    let mut ends = Vec::new();
    for line in metrics.lines() {
        let v: serde_json::Value =
            serde_json::from_str(line).context("parsing the trainer's metrics.jsonl")?;
        if let (Some(step), Some(rate)) = (v["step"].as_u64(), v["samples_per_s"].as_f64()) {
            ends.push((step, step as f64 * batch as f64 / rate.max(1e-12)));
        }
    }
    ends.sort_by_key(|e| e.0);
    // Steps 2.. only: the first includes the warm-up (allocation, first kernels).
    Ok(ends
        .windows(2)
        .map(|w| (w[1].1 - w[0].1) / (w[1].0 - w[0].0) as f64)
        .collect())
}

/// `--mode train`.
fn train_steps(args: &BenchArgs) -> anyhow::Result<()> {
    let batch_sizes = batch_sizes(args, &[16])?;
    if args.steps == 0 {
        bail!("--steps must be at least 1");
    }
    let device = torch_env::device::parse_device(&args.device)?;
    let mut configs = Vec::new();
    for name in &args.train_presets {
        let cfg = presets::preset(name).with_context(|| {
            format!("unknown training preset {name:?} (expected one of {:?})", presets::NAMES)
        })?;
        configs.push((name.clone(), cfg));
    }
    let hands = HandModels::builtin()?;
    let mut sets: Vec<(u32, Arc<Vec<Sample>>)> = Vec::new();
    println!("{}", machine());
    println!(
        "trainer: {} timed steps per call after 1 warm-up step, {} calls per row, 64 in-memory studio samples, device {device:?}",
        args.steps, args.runs
    );
    println!("| preset | backbone | crop px | M params | batch | median s / step | steps/s | samples/s | peak RSS MiB |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|");
    let tmp = std::env::temp_dir().join(format!("hamer-bench-train-{}", std::process::id()));
    for (name, base) in &configs {
        let size = base.model.image_size as u32;
        let set = match sets.iter().find(|(s, _)| *s == size) {
            Some((_, set)) => set.clone(),
            None => {
                let mut cfg = SynthConfig::single(Domain::Studio, 0, 64, size);
                cfg.spp = 1;
                let set = Arc::new(samples(cfg)?);
                sets.push((size, set.clone()));
                set
            }
        };
        let params: i64 = Hamer::new(&base.model, hands.right(), Device::Cpu)?
            .var_store()
            .trainable_variables()
            .iter()
            .map(|t| t.numel() as i64)
            .sum();
        let backbone = match base.model.backbone.resolve() {
            vit::BackboneConfig::Vit(c) => {
                let hybrid = c.hybrid.as_ref().map(|h| format!(" on ResNet {:?} w{}", h.layers, h.width)).unwrap_or_default();
                format!("ViT d{} w{} h{}{hybrid}", c.depth, c.embed_dim, c.num_heads)
            }
            vit::BackboneConfig::Resnet(c) => format!("ResNet {:?} w{}", c.layers, c.width),
        };
        for &b in &batch_sizes {
            let mut cfg = base.clone();
            cfg.schedule.steps = 1 + args.steps;
            // The learning-rate schedule does not change a step's cost.
            cfg.schedule.warmup_steps = 0;
            cfg.schedule.batch_size = b as usize;
            cfg.schedule.log_every = 1;
            cfg.schedule.eval_every = 0;
            cfg.schedule.checkpoint_every = cfg.schedule.steps;
            let mut times = Vec::new();
            for call in 0..args.runs {
                let run = RunDir::new(tmp.join(format!("{name}-{b}-{call}")));
                let what = || format!("training preset {name} at batch {b}");
                let result = Trainer::new(cfg.clone(), &hands, TrainData::all(set.clone()), run.clone(), device)
                    .and_then(|mut t| hamer::train::run(&mut t, &[], &RunOptions::default()))
                    .with_context(what);
                let log = result.and_then(|_| {
                    std::fs::read_to_string(run.metrics())
                        .with_context(|| format!("reading {}", run.metrics().display()))
                });
                let _ = std::fs::remove_dir_all(run.dir());
                times.extend(step_times(&log?, b as usize)?);
            }
            let med = median(&mut times);
            let peak = peak_rss_mib().map_or("n/a".to_string(), |m| format!("{m:.0}"));
            println!(
                "| {name} | {backbone} | {size} | {:.2} | {b} | {med:.4} | {:.2} | {:.1} | {peak} |",
                params as f64 / 1e6,
                1.0 / med,
                b as f64 / med
            );
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_times_come_from_cumulative_rates() {
        // Batch 4; steps end at 2.0 s, 3.0 s and 3.5 s after the start.
        let log = "{\"step\":1,\"samples_per_s\":2.0}\n{\"step\":2,\"samples_per_s\":2.6666666666666665}\n{\"step\":2,\"val_pck_0.1\":0.5}\n{\"step\":3,\"samples_per_s\":3.4285714285714284}\n";
        let t = step_times(log, 4).unwrap();
        assert_eq!(t.len(), 2);
        assert!(
            (t[0] - 1.0).abs() < 1e-9 && (t[1] - 0.5).abs() < 1e-9,
            "{t:?}"
        );
        assert_eq!(median(&mut [3.0, 1.0, 2.0, 10.0]), 2.5);
    }
}

/// `--mode detect`.
fn detect(args: &BenchArgs) -> anyhow::Result<()> {
    use data::boxes::HandBox;
    use data::preprocess::{load_rgb, CropInfo, DEFAULT_RESCALE_FACTOR};
    use detect::hands::Options;
    use hamer::landmark_fit::{LandmarkFitter, Landmarks};

    if args.images.is_empty() {
        bail!("--mode detect needs --images");
    }
    let paths = super::image_paths(&args.images)?;
    let device = torch_env::device::parse_device(&args.device)?;
    let detector = super::hand_detector(args.models.as_deref(), device)?;
    let fitter = LandmarkFitter::new(&mano::ManoModel::builtin(mano::Side::Right))?;
    let opts = Options::mediapipe_defaults();
    let fit_all = |image: &image::RgbImage, hands: &[detect::hands::Hand]| -> anyhow::Result<()> {
        for hand in hands {
            let Ok(hand_box) = HandBox::new(hand.bbox, hand.right) else { continue };
            let crop = CropInfo::new(&hand_box, image.width(), image.height(), DEFAULT_RESCALE_FACTOR)?;
            fitter.fit(&Landmarks::from_detection(hand), &crop, None)?;
        }
        Ok(())
    };
    println!("{}", machine());
    println!("\n| image | size | hands | detect (ms, median) | detect + fit (ms, median) |");
    println!("|---|---|---|---|---|");
    let mut rows = Vec::new();
    let (mut total_detect, mut total_both, mut total_hands) = (0.0, 0.0, 0usize);
    for path in &paths {
        let image = load_rgb(path)?;
        let hands = detector.detect(&image, &opts)?; // warm-up
        fit_all(&image, &hands)?;
        let mut detect_ms = Vec::with_capacity(args.runs);
        let mut both_ms = Vec::with_capacity(args.runs);
        for _ in 0..args.runs {
            let t = Instant::now();
            detector.detect(&image, &opts)?;
            detect_ms.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            let found = detector.detect(&image, &opts)?;
            fit_all(&image, &found)?;
            both_ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let (d, b) = (median(&mut detect_ms), median(&mut both_ms));
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        println!("| {name} | {}x{} | {} | {d:.1} | {b:.1} |", image.width(), image.height(), hands.len());
        total_detect += d;
        total_both += b;
        total_hands += hands.len();
        rows.push(serde_json::json!({"image": name, "width": image.width(), "height": image.height(),
            "hands": hands.len(), "detect_ms": d, "detect_fit_ms": b}));
    }
    let n = paths.len() as f64;
    let per_hand = |total: f64| if total_hands > 0 { total / total_hands as f64 } else { f64::NAN };
    println!(
        "\n{} images, {total_hands} hands: detect {:.1} ms per image, {:.1} ms per hand; detect + fit {:.1} ms per image, {:.1} ms per hand",
        paths.len(),
        total_detect / n,
        per_hand(total_detect),
        total_both / n,
        per_hand(total_both)
    );
    if let Some(path) = &args.json {
        let doc = serde_json::json!({
            "machine": machine(),
            "runs": args.runs,
            "images": rows,
            "hands": total_hands,
            "detect_ms_per_image": total_detect / n,
            "detect_ms_per_hand": per_hand(total_detect),
            "detect_fit_ms_per_image": total_both / n,
            "detect_fit_ms_per_hand": per_hand(total_both),
        });
        outfile::write(path, serde_json::to_string_pretty(&doc)? + "\n")?;
    }
    if let Some(path) = &args.reference {
        compare_with_reference(path, &rows, total_detect, total_hands)?;
    }
    Ok(())
}

/// Prints our per-image detection times beside MediaPipe's (the reference JSON), and the
/// ratios of the totals.
fn compare_with_reference(path: &std::path::Path, ours: &[serde_json::Value], total_ms: f64, hands: usize) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let reference: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))?;
    let theirs = reference["images"].as_array().with_context(|| format!("{}: no \"images\" list", path.display()))?;
    println!("\nagainst the mediapipe package {} (same images, same protocol):\n", reference["mediapipe"].as_str().unwrap_or("?"));
    println!("| image | hands (ours / mediapipe) | ours (ms) | mediapipe (ms) | mediapipe / ours |");
    println!("|---|---|---|---|---|");
    let mut their_total = 0.0;
    let mut their_hands = 0;
    for row in ours {
        let name = row["image"].as_str().unwrap_or_default();
        let Some(other) = theirs.iter().find(|r| r["image"].as_str() == Some(name)) else {
            bail!("{}: no entry for image {name}", path.display());
        };
        let (a, b) = (row["detect_ms"].as_f64().unwrap_or(f64::NAN), other["detect_ms"].as_f64().unwrap_or(f64::NAN));
        let other_hands = other["hands"].as_u64().unwrap_or(0) as usize;
        their_total += b;
        their_hands += other_hands;
        println!("| {name} | {} / {other_hands} | {a:.1} | {b:.1} | {:.2} |", row["hands"], b / a);
    }
    println!(
        "\ntotal over images: ours {total_ms:.1} ms for {hands} hands, mediapipe {their_total:.1} ms for {their_hands} hands; mediapipe / ours = {:.2} (above 1: ours is faster)",
        their_total / total_ms
    );
    Ok(())
}
