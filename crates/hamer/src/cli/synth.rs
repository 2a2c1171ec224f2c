//! `hamer synth`: generates a synthetic dataset with the world of
//! [`data::synth`] and stores it with [`data::store`], re-using
//! the folder when it already holds the same configuration's data.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use data::store;
use data::synth::{Domain, HandModels, SynthConfig};

/// Which samples to generate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
#[value(rename_all = "snake_case")]
pub enum DomainArg {
    /// FreiHAND-like studio frames with full 3D labels.
    Studio,
    /// HInt New Days-like frames (2D labels).
    ThirdPerson,
    /// HInt VISOR-like egocentric frames (2D labels).
    Egocentric,
    /// HInt Ego4D-like wide-lens egocentric frames (2D labels).
    EgocentricWide,
    /// The training mixture: 94 % studio, 2 % of each wild domain.
    Training,
    /// The four domains in equal shares (the backbone pretraining set).
    Even,
}

impl DomainArg {
    /// The world's configuration for this choice.
    pub fn config(self, seed: u64, count: usize, image_size: u32) -> SynthConfig {
        let single = |d| SynthConfig::single(d, seed, count, image_size);
        match self {
            DomainArg::Studio => single(Domain::Studio),
            DomainArg::ThirdPerson => single(Domain::ThirdPerson),
            DomainArg::Egocentric => single(Domain::Egocentric),
            DomainArg::EgocentricWide => single(Domain::EgocentricWide),
            DomainArg::Training => SynthConfig::training(seed, count, image_size),
            DomainArg::Even => SynthConfig::even(seed, count, image_size),
        }
    }
}

/// Generate a synthetic hand dataset (rendered by the workspace's ray tracer).
///
/// Every sample is a deterministic function of (seed, index). The folder gets
/// `dataset.json` (the configuration and its hash) and safetensors shards; when
/// `--out` already holds a complete dataset of the same configuration it is re-used
/// and nothing is rendered. A folder holding another configuration's dataset is
/// replaced; a non-empty folder that is not a dataset is refused. Generation writes
/// into a temporary folder that is renamed into place at the end, so an interrupted
/// run leaves no complete-looking dataset. Studio samples carry 3D keypoints,
/// vertices, MANO parameters and intrinsics; the other domains 2D labels only.
#[derive(Debug, Args)]
#[command(
    after_help = "Examples:\n  hamer synth --domain studio --count 200 --seed 1 --image-size 128 --out data/studio_test\n  hamer synth --domain training --count 4000 --seed 0 --image-size 128 --spp 1 --out data/train\n  hamer synth --domain studio --count 2000 --format hamer-tars --shard-size 500 --out data/studio-tars"
)]
pub struct SynthArgs {
    /// Domain (or the training mixture).
    #[arg(long, value_enum)]
    domain: DomainArg,
    /// Number of samples.
    #[arg(long)]
    count: usize,
    /// Seed of the world.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Frame side in pixels (square frames, 16..=1024).
    #[arg(long, default_value_t = 128)]
    image_size: u32,
    /// Anti-aliasing samples per pixel (the world's default is 2).
    #[arg(long, default_value_t = 2)]
    spp: u32,
    /// Dataset folder.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// `store` (this project's dataset store) or `hamer-tars` (HaMeR's webdataset shards,
    /// `OUT/000000.tar` ...: `<key>.png` + `<key>.data.pyd` per sample, readable by HaMeR's own
    /// loader and by `hamer-tars:` datasets).
    #[arg(long, value_enum, default_value = "store")]
    format: FormatArg,
    /// Samples per shard (`hamer-tars`).
    #[arg(long, default_value_t = 1000)]
    shard_size: usize,
}

/// The output format of `hamer synth`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
#[value(rename_all = "kebab-case")]
pub enum FormatArg {
    /// The dataset store (`dataset.json` + safetensors shards).
    Store,
    /// HaMeR's training-data layout (webdataset tars).
    HamerTars,
}

/// Runs `hamer synth`.
pub fn run(args: SynthArgs) -> anyhow::Result<()> {
    if args.count == 0 {
        bail!("--count must be at least 1");
    }
    let mut cfg = args.domain.config(args.seed, args.count, args.image_size);
    cfg.spp = args.spp;
    cfg.validate()
        .context("checking the synthetic configuration")?;
    if args.format == FormatArg::HamerTars {
        return write_tars(&args, cfg);
    }
    let hash = store::config_hash(&cfg)?;
    let made = store::generate_or_reuse(&args.out, &cfg, HandModels::builtin()?)
        .with_context(|| format!("generating the dataset in {}", args.out.display()))?;
    let n = made.index.count;
    if made.reused {
        println!(
            "re-using {n} samples in {} (same configuration, hash {})",
            args.out.display(),
            &hash[..12]
        );
    } else {
        println!(
            "generated {n} samples in {} in {:.1} s ({:.1} samples/s, {} threads), hash {}",
            args.out.display(),
            made.seconds,
            n as f64 / made.seconds.max(1e-9),
            rayon::current_num_threads(),
            &hash[..12]
        );
    }
    Ok(())
}

/// `--format hamer-tars`: the samples as HaMeR's shards, shard by shard (each written whole
/// through a temporary file), keys `synth_<index>`.
fn write_tars(args: &SynthArgs, cfg: SynthConfig) -> anyhow::Result<()> {
    if args.shard_size == 0 {
        bail!("--shard-size must be at least 1");
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let world = data::synth::World::new(cfg, HandModels::builtin()?)?;
    let started = std::time::Instant::now();
    let shards = args.count.div_ceil(args.shard_size);
    for shard in 0..shards {
        let range = shard * args.shard_size..((shard + 1) * args.shard_size).min(args.count);
        let samples: Vec<_> = world
            .generate(range.clone())?
            .into_iter()
            .zip(range)
            .map(|(s, i)| (format!("synth_{i:08}"), s.image, vec![data::hamer_tars::record_from_labels(&s.labels)]))
            .collect();
        data::hamer_tars::write_shard(&args.out.join(format!("{shard:06}.tar")), &samples)?;
    }
    println!(
        "wrote {} samples as {shards} shards in {} ({:.1} s); read them with --dataset 'hamer-tars:{}/{{000000..{:06}}}.tar'",
        args.count,
        args.out.display(),
        started.elapsed().as_secs_f64(),
        args.out.display(),
        shards - 1
    );
    Ok(())
}
