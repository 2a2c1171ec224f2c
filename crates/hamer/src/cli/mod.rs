//! Command-line interface of the `hamer` program: the top-level parser, the
//! [`Command`] enum with one variant per subcommand, and helpers the subcommands share.
//!
//! Each subcommand lives in its own file here: an `Args` struct (clap derive, `///`
//! help with an example) and a `run(args) -> anyhow::Result<()>` function. Adding one is
//! a new file, a `mod` line and a variant of [`Command`] with its arm in [`Cli::run`].
//! Every output file is written whole or not at all through the `outfile` crate.

mod bench;
mod datasets;
mod detect;
mod evaluate;
mod forward;
mod inspect_data;
mod metrics;
mod reconstruct;
mod synth;
mod tflite;
mod train;

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::{Parser, Subcommand};
use tch::Tensor;

/// HaMeR: 3D hand mesh recovery from one RGB image (Pavlakos et al., CVPR 2024).
#[derive(Debug, Parser)]
#[command(name = "hamer", version, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
enum Command {
    Metrics(metrics::MetricsArgs),
    Forward(forward::ForwardArgs),
    Reconstruct(reconstruct::ReconstructArgs),
    Detect(detect::DetectArgs),
    Bench(bench::BenchArgs),
    Synth(synth::SynthArgs),
    Train(train::TrainArgs),
    #[command(alias = "eval")]
    Evaluate(evaluate::EvaluateArgs),
    Tflite(tflite::TfliteArgs),
    InspectData(inspect_data::InspectDataArgs),
}

impl Cli {
    /// Runs the chosen subcommand.
    pub fn run(self) -> anyhow::Result<()> {
        match self.command {
            Command::Metrics(args) => metrics::run(args),
            Command::Forward(args) => forward::run(args),
            Command::Reconstruct(args) => reconstruct::run(args),
            Command::Detect(args) => detect::run(args),
            Command::Bench(args) => bench::run(args),
            Command::Synth(args) => synth::run(args),
            Command::Train(args) => train::run(args),
            Command::Evaluate(args) => evaluate::run(args),
            Command::Tflite(args) => tflite::run(args),
            Command::InspectData(args) => inspect_data::run(args),
        }
    }
}

/// The image files of an `--images FILES|DIR` argument: the files as given, or the
/// .png/.jpg/.jpeg files of one folder, sorted by name.
fn image_paths(args: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    if let [dir] = args {
        if dir.is_dir() {
            let mut files = Vec::new();
            for entry in
                std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))?
            {
                let path = entry?.path();
                let ext = path
                    .extension()
                    .and_then(|e| e.to_str())
                    .map(str::to_ascii_lowercase);
                if path.is_file() && matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg")) {
                    files.push(path);
                }
            }
            files.sort();
            if files.is_empty() {
                bail!("folder {} holds no .png/.jpg/.jpeg images", dir.display());
            }
            return Ok(files);
        }
    }
    Ok(args.to_vec())
}

/// The tensors of a safetensors file; `what` names the file's role in errors.
fn read_tensors(path: &Path, what: &str) -> anyhow::Result<Vec<(String, Tensor)>> {
    Tensor::read_safetensors(path).map_err(|e| anyhow::anyhow!("{e}")).with_context(|| format!("reading {what} {}", path.display()))
}

/// The tensor `name` of `tensors` (read from `path`); the error lists what the file holds
/// and what was expected (`expected`, e.g. "the model's inputs: input_1").
fn tensor_named<'a>(tensors: &'a [(String, Tensor)], name: &str, path: &Path, expected: &str) -> anyhow::Result<&'a Tensor> {
    tensors.iter().find(|(k, _)| k == name).map(|(_, t)| t).with_context(|| {
        let keys: Vec<&str> = tensors.iter().map(|(k, _)| k.as_str()).collect();
        format!(
            "{} has no tensor `{name}` ({expected}; the file holds: {})",
            path.display(),
            if keys.is_empty() { "nothing".to_string() } else { keys.join(", ") }
        )
    })
}

/// Writes tensors as safetensors, atomically: tch writes straight to a path, so a temporary
/// one beside the target is renamed into place.
fn write_tensors<S: AsRef<str>>(path: &Path, tensors: &[(S, Tensor)]) -> anyhow::Result<()> {
    outfile::write_with_path(path, |tmp| Tensor::write_safetensors(tensors, tmp).map_err(std::io::Error::other))?;
    Ok(())
}

/// The detector's options of `hamer detect` and `hamer reconstruct` (MediaPipe Hands on the
/// models `cargo xtask setup` installs).
#[derive(Debug, clap::Args)]
struct DetectorArgs {
    /// At most this many hands per image (MediaPipe's max_num_hands).
    #[arg(long, value_name = "N", default_value_t = 2)]
    max_hands: usize,
    /// Minimum palm detection score in [0, 1] (MediaPipe's min_detection_confidence).
    #[arg(long, value_name = "S", default_value_t = 0.5)]
    min_score: f32,
    /// Folder holding palm_detection_full.tflite and hand_landmark_full.tflite (default: the
    /// folder `cargo xtask setup` installs them into).
    #[arg(long, value_name = "DIR")]
    models: Option<PathBuf>,
}

impl DetectorArgs {
    /// The detection options, checked.
    fn options(&self) -> anyhow::Result<::detect::hands::Options> {
        let opts = ::detect::hands::Options {
            max_hands: self.max_hands,
            min_detection_score: self.min_score,
            ..::detect::hands::Options::mediapipe_defaults()
        };
        opts.validate().context("--max-hands / --min-score")?;
        Ok(opts)
    }

    /// The detector on the models of `--models` (see [`hand_detector`]).
    fn detector(&self, device: tch::Device) -> anyhow::Result<::detect::hands::HandDetector> {
        hand_detector(self.models.as_deref(), device)
    }
}

/// MediaPipe Hands on the verified models of `models` (or the default folder), on `device`.
fn hand_detector(models: Option<&Path>, device: tch::Device) -> anyhow::Result<::detect::hands::HandDetector> {
    let models = ::detect::models::HandModels::locate(models).context("cannot find the hand models")?;
    Ok(::detect::hands::HandDetector::new(&models, device)?)
}
