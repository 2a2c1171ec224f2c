//! `hamer train`: starts (or resumes) a [`Trainer`] on a stored or real dataset and runs
//! it with [`hamer::train::run`]; `hamer train --print-config` prints an editable
//! configuration.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context};
use clap::Args;
use data::synth::HandModels;
use hamer::train::{presets, subset, RunDir, RunOptions, Subset, TrainConfig, TrainData, Trainer};

use super::datasets::{DataSpec, Purpose};

/// What `--print-config` prints without a name: the ViT model the CPU ablation trains.
const DEFAULT_PRINTED: &str = "cpu_vit";

/// Train a HaMeR model (or resume a run).
///
/// `--config` is a TOML file in the format `--print-config` prints (every field
/// required, unknown fields rejected) or the name of a training preset (micro, cpu_vit,
/// cpu_resnet, small, small_resnet, hamer, hamer_resnet50, ...; `hamer train
/// --print-config NAME` shows one). `--steps` and `--seed` replace the config's fields;
/// the config actually used is written to RUNDIR/config.toml. With `--resume` and no
/// `--config`, that file is used. `--data` and `--val` name a stored dataset folder
/// (`hamer synth`) or a reader: `freihand:ROOT` (training split;
/// `freihand-evaluation:ROOT` for the other), `hint:ANNOTATIONS[,IMAGES]`,
/// `coco:ANNOTATION_FILE[,IMAGES]`, or HaMeR's released shards streamed as its `mix_all`
/// mixture: `hamer-tars:ROOT` (HaMeR's `hamer_training_data/`), `hamer-tars:ROOT,MIX.toml`
/// (datasets, weights and shards of your own), `hamer-tars:PATTERN[;PATTERN...]` (one
/// dataset's shards). `--data-fraction` trains on a seeded subset of `--data` (the
/// data-scale switch; for shards, that fraction of each dataset's samples); a resumed run
/// must get the same data and fraction. A streamed run writes RUNDIR/data_stats.json (per
/// dataset: samples read, left out, skipped with why, and what each filter removed).
/// Everything is read and checked before RUNDIR is touched.
///
/// RUNDIR gets config.toml, last.safetensors (resume state, every
/// `schedule.checkpoint_every` steps), metrics.jsonl (loss terms, samples/s,
/// validation PCK), summary.json and, once the schedule is complete,
/// model.safetensors (the weights, for `hamer evaluate`).
#[derive(Debug, Args)]
#[command(
    after_help = "Examples:\n  hamer train --print-config micro > run.toml\n  hamer train --config run.toml --data data/train --val data/val --out runs/micro\n  hamer train --config cpu_vit --data data/train --out runs/vit --steps 300 --data-fraction 0.25\n  hamer train --out runs/vit --data data/train --resume\n  hamer train --config hamer --data hamer-tars:hamer_training_data --out runs/hamer --device cuda"
)]
pub struct TrainArgs {
    /// Print a complete training config (TOML) and exit: a preset name (default cpu_vit).
    #[arg(long, value_name = "PRESET", num_args = 0..=1, default_missing_value = DEFAULT_PRINTED, exclusive = true)]
    print_config: Option<String>,
    /// Training config: a TOML file or a preset name.
    #[arg(long, value_name = "FILE|PRESET")]
    config: Option<String>,
    /// Training data: a dataset folder or READER:PATH.
    #[arg(long, value_name = "DATASET", required_unless_present = "print_config")]
    data: Option<String>,
    /// Validation data (PCK@0.1 curve in metrics.jsonl): a dataset folder or READER:PATH.
    #[arg(long, value_name = "DATASET")]
    val: Option<String>,
    /// Run folder.
    #[arg(long, value_name = "RUNDIR", required_unless_present = "print_config")]
    out: Option<PathBuf>,
    /// Continue from RUNDIR/last.safetensors (the config, data and fraction must be the run's).
    #[arg(long)]
    resume: bool,
    /// Device: cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Train on this fraction of --data, in (0, 1] (a subset drawn with the config's seed).
    #[arg(long, value_name = "F", default_value_t = 1.0)]
    data_fraction: f64,
    /// Replace the config's schedule.steps.
    #[arg(long, value_name = "N")]
    steps: Option<usize>,
    /// Replace the config's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Stop after this step (a resume checkpoint is written there); continue later with --resume.
    #[arg(long, value_name = "STEP")]
    stop_after: Option<usize>,
    /// Skip entries of real datasets whose image file is missing instead of failing.
    #[arg(long)]
    skip_missing: bool,
    /// libtorch intra-op threads (default: libtorch's choice; 1 is often faster on a
    /// small machine shared with other work, see the README's benchmarks).
    #[arg(long)]
    threads: Option<i32>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// The config text of preset `name`, with a header saying how to use it.
pub fn printed_config(name: &str) -> anyhow::Result<String> {
    let text = presets::text(name).with_context(|| format!("unknown config preset {name:?} (expected one of {:?})", presets::NAMES))?;
    Ok(format!(
        "# hamer train config (preset `{name}`); edit it and pass it with --config FILE.\n\
         # Every field is required; unknown fields are rejected.\n{text}"
    ))
}

/// Reads `--config` (a file, else a preset name) or, for `--resume` without it,
/// the run's own config.toml. Returns the config and a name for errors.
fn read_config(arg: Option<&str>, run: &RunDir, resume: bool) -> anyhow::Result<(TrainConfig, String)> {
    match arg {
        Some(a) if Path::new(a).exists() => {
            let text = std::fs::read_to_string(a).with_context(|| format!("reading train config {a}"))?;
            Ok((TrainConfig::from_toml_str(&text, a)?, a.to_string()))
        }
        Some(a) => match presets::preset(a) {
            Some(cfg) => Ok((cfg, format!("preset {a}"))),
            None => bail!("train config {a:?}: no such file, and not a preset (expected one of {:?})", presets::NAMES),
        },
        None if resume && run.config().is_file() => Ok((run.read_config()?, run.config().display().to_string())),
        None => bail!("--config is required (a TOML file or a preset; print one with --print-config)"),
    }
}

/// How long a data-parallel rank waits for the others in one collective before it stops
/// with an error (`HAMER_DIST_TIMEOUT_S` replaces it).
const DIST_TIMEOUT_S: f64 = 300.0;

/// One line per dataset of a streamed run's counts (the file is RUNDIR/data_stats.json).
fn print_stream_stats(trainer: &Trainer<'_>) {
    for s in trainer.stream_stats() {
        let f = &s.filters;
        eprintln!(
            "{}: {} samples read ({} left out by the fraction, {} skipped), {} hands: {} kept, {} with too few keypoints, {} over the reprojection threshold",
            s.name, s.samples_read, s.samples_left_out, s.skipped, f.hands_read, f.hands_kept, f.dropped_few_keypoints, f.dropped_reprojection
        );
    }
}

/// Runs `hamer train`.
pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    if let Some(name) = &args.print_config {
        print!("{}", printed_config(name)?);
        return Ok(());
    }
    let (Some(data), Some(out)) = (args.data.as_deref(), args.out.as_deref()) else {
        bail!("--data and --out are required");
    };
    let run = RunDir::new(out);
    let (mut cfg, mut source) = read_config(args.config.as_deref(), &run, args.resume)?;
    let mut overrides = Vec::new();
    if let Some(steps) = args.steps {
        cfg.schedule.steps = steps;
        overrides.push(format!("--steps {steps}"));
    }
    if let Some(seed) = args.seed {
        cfg.seed = seed;
        overrides.push(format!("--seed {seed}"));
    }
    if !overrides.is_empty() {
        source = format!("{source} with {}", overrides.join(" "));
    }
    cfg.validate(&source)?;
    subset::check_fraction(args.data_fraction).with_context(|| format!("--data-fraction {}", args.data_fraction))?;
    if args.stop_after == Some(0) {
        bail!("--stop-after must be at least 1");
    }
    let device = torch_env::device::parse_device(&args.device)?;
    match args.threads {
        Some(n) if n < 1 => bail!("--threads must be at least 1, got {n}"),
        Some(n) => tch::set_num_threads(n),
        None => {}
    }

    // Read everything before the run folder is touched.
    let hands = HandModels::builtin()?;
    let hands_mean = hands.right().hands_mean.clone();
    let spec = DataSpec::parse(data)?;
    let val = match args.val.as_deref() {
        Some(v) => DataSpec::parse(v)?
            .load(Purpose::Evaluate, args.skip_missing, &hands_mean)
            .with_context(|| format!("loading the validation data {v}"))?,
        None => Vec::new(),
    };
    let (train_data, n_train) = match spec.mixture(args.data_fraction)? {
        Some(mixture) => {
            eprintln!("streaming {}", mixture.describe());
            let d = TrainData::mixture(mixture, cfg.seed, cfg.rescale_factor).with_context(|| format!("reading the training data {data}"))?;
            (d, None)
        }
        None => {
            let train_set = spec.load(Purpose::Train, args.skip_missing, &hands_mean).with_context(|| format!("loading the training data {data}"))?;
            let n_train = train_set.len();
            let subset = Subset::fraction(n_train, args.data_fraction, cfg.seed)?;
            (TrainData::new(Arc::new(train_set), subset), Some(n_train))
        }
    };
    let what = || format!("training {} on {data}", out.display());
    // The trainer seeds libtorch's generator from the config's seed itself.
    let mut trainer = if args.resume && run.has_resume_state() {
        Trainer::resume(cfg.clone(), &hands, train_data, run.clone(), device).with_context(what)?
    } else {
        if args.resume {
            eprintln!("no resume state {}; starting at step 0", run.last().display());
        }
        Trainer::new(cfg.clone(), &hands, train_data, run.clone(), device).with_context(what)?
    };
    // Started by torchrun or srun: one rank of a data-parallel run (c10d's Gloo group).
    if let Some(rdv) = dist::Rendezvous::from_env()? {
        let timeout = match std::env::var("HAMER_DIST_TIMEOUT_S") {
            Ok(v) => v.parse::<f64>().ok().filter(|s| *s > 0.0).with_context(|| format!("HAMER_DIST_TIMEOUT_S={v:?} is not a positive number of seconds"))?,
            Err(_) => DIST_TIMEOUT_S,
        };
        let group = dist::ProcessGroup::gloo(&rdv, std::time::Duration::from_secs_f64(timeout))?;
        let world = group.world_size();
        trainer.join(Arc::new(group)).with_context(what)?;
        if rdv.rank == 0 {
            eprintln!(
                "data-parallel over {world} ranks ({}, Gloo, timeout {timeout} s): global batch {}, {} per rank; rank 0 writes {}",
                rdv.launcher,
                cfg.schedule.batch_size,
                cfg.schedule.batch_size / world,
                out.display()
            );
        }
    }
    let opts = RunOptions { progress: !args.quiet, stop_after: args.stop_after, stop: None };
    let result = hamer::train::run(&mut trainer, &val, &opts);
    print_stream_stats(&trainer);
    let summary = result.with_context(what)?;
    if !trainer.is_writer() {
        return Ok(());
    }

    let resumed = summary
        .resumed_from
        .map_or(String::new(), |s| format!(", resumed from step {s}"));
    let used = match n_train {
        Some(n) => format!("{} of {n} training samples used", summary.train_samples),
        None => format!("streamed from {data}, data stats in {}", run.data_stats().display()),
    };
    println!(
        "run {}: step {} of {} ({} this call{resumed}), {used}",
        out.display(),
        summary.steps,
        cfg.schedule.steps,
        summary.steps_run,
    );
    let loss = |l: Option<f64>| l.map_or("n/a".to_string(), |v| format!("{v:.5}"));
    println!(
        "loss: first {}, last {}",
        loss(summary.first_loss),
        loss(summary.last_loss)
    );
    println!(
        "{:.2} samples/s over {:.1} s",
        summary.samples_per_s, summary.wall_clock_s
    );
    if let Some((step, pck)) = summary.val_curve.last() {
        println!("validation PCK@0.1 at step {step}: {pck:.4}");
    }
    if run.model().is_file() && summary.steps == cfg.schedule.steps {
        println!("weights: {}", run.model().display());
    } else {
        println!(
            "stopped before the end of the schedule; resume state: {} (continue with --resume)",
            run.last().display()
        );
    }
    Ok(())
}
