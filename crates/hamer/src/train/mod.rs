//! The HaMeR trainer (`hamer train`).
//!
//! One training step follows HaMeR's `training_step`: the model predicts MANO
//! pose, shape and camera for a batch of crops; the generator loss is the
//! weighted sum of the paper's terms ([`heads::losses::hamer_loss`]: L1 on
//! root-relative 3D keypoints 0.05, L1 on 2D keypoints with confidences 0.01,
//! MSE on rotation matrices / betas where 3D ground truth exists 0.001 /
//! 0.001 / 0.0005, LSGAN adversarial 0.0005); then the discriminator takes a
//! step on the detached predictions against "real" poses and shapes drawn
//! from a pose prior. AdamW (lr 1e-5, weight decay 1e-4 in the paper's
//! schedule), gradient-norm clipping. The other [`Objective`] is 2D keypoint
//! pretraining of the backbone with a heatmap head ([`keypoint_head`]).
//!
//! A run lives in one folder, whose files only [`RunDir`] names and writes:
//! - `config.toml`: the [`TrainConfig`] it was started with;
//! - `last.safetensors`: the resume state, written atomically every
//!   `checkpoint_every` steps and at the end: every model variable under its
//!   official name plus the optimiser's moments (`optimizer.exp_avg.*`,
//!   `optimizer.exp_avg_sq.*`, `optimizer.step`) and, in the metadata, the
//!   step, the model config, the train config and the training subset;
//! - `model.safetensors`: the final weights alone (official key names, loads
//!   with [`crate::checkpoint::load`]);
//! - `metrics.jsonl`: one JSON object per logged step (loss terms, samples/s)
//!   and per validation (PCK);
//! - `summary.json`: the [`TrainSummary`] of the last call.
//!
//! Batches are a pure function of `(seed, step)` ([`data::loader`]), and
//! libtorch's generator (initialisation, drop-path, dropout) is seeded from the
//! config's seed before the model is built and from `(seed, step)` before every
//! step, so a run resumed from its last checkpoint continues exactly as the
//! uninterrupted run would have, and a run's result does not depend on what the
//! process ran before it; a killed run loses at most one checkpoint interval.
//! (The generator is global to the process: two runs must not train at once in
//! one process.)
//!
//! The caller decides what a run trains on ([`TrainData`]: the samples and the
//! [`Subset`] of them, e.g. a data fraction) and whether it starts afresh
//! ([`Trainer::new`]) or continues ([`Trainer::resume`]); [`run`] then steps the
//! trainer to the end of its schedule, validating, logging and checkpointing on the way.
//!
//! ```no_run
//! use std::sync::Arc;
//! use hamer::train::{self, presets, RunDir, RunOptions, Subset, TrainData, Trainer};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let hands = data::synth::HandModels::builtin()?;
//! let world = data::synth::World::new(data::synth::SynthConfig::single(data::synth::Domain::Studio, 0, 24, 64), data::synth::HandModels::builtin()?)?;
//! let samples = Arc::new(world.generate(0..24)?);
//! let cfg = presets::preset("micro").expect("a built-in preset");
//! let subset = Subset::fraction(samples.len(), 0.5, cfg.seed)?;
//! let data = TrainData::new(samples, subset);
//! let mut trainer = Trainer::new(cfg, &hands, data, RunDir::new("runs/micro"), tch::Device::Cpu)?;
//! let summary = train::run(&mut trainer, &[], &RunOptions::default())?;
//! println!("loss {:?} -> {:?}", summary.first_loss, summary.last_loss);
//! # Ok(())
//! # }
//! ```
//!
//! # Modules
//! * [`config`]: [`TrainConfig`] (objective, schedule, augmentation), its checks and TOML.
//! * [`presets`]: the named training configurations (`crates/hamer/presets/*.toml`).
//! * [`shipped`]: the backbone weights shipped with the crate and [`BackboneInit`].
//! * [`subset`]: [`Subset`], the part of a training set a run uses, and [`TrainData`].
//! * [`run_dir`]: [`RunDir`], the files of a run, and the [`TrainSummary`] it keeps.
//! * [`trainer`]: [`Trainer`] and its [`Trainer::step`].
//! * [`mod@run`]: the loop around the steps ([`run()`], [`RunOptions`]).
//! * [`keypoint_head`]: the heatmap head of 2D keypoint pretraining.
//! * `optim` (AdamW), `init` (the model's starting point), `state` (resume checkpoints).

pub mod config;
mod init;
pub use init::load_backbone;
pub mod keypoint_head;
mod optim;
pub mod presets;
pub mod run;
pub mod run_dir;
pub mod shipped;
mod state;
pub mod subset;
pub mod trainer;

use std::path::PathBuf;

pub use config::{LrDecay, Objective, Schedule, TrainConfig};
pub use run::{run, RunOptions};
pub use run_dir::{RunDir, TrainSummary};
pub use shipped::BackboneInit;
pub use subset::{Subset, SubsetRecord, TrainData};
pub use trainer::{LossTerms, StepLosses, Trainer};

/// Errors of a training run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("train config {source_name}: {message}")]
    Config { source_name: String, message: String },
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error(transparent)]
    Write(#[from] outfile::WriteError),
    #[error("checkpoint {path}: {message}")]
    Checkpoint { path: PathBuf, message: String },
    #[error("checkpoint {path}: it was written by a run with a different train config; use a new output folder or the same config")]
    DifferentConfig { path: PathBuf },
    #[error("checkpoint {path}: it was written by a run on a different training subset ({stored}; this call passes {given}); pass the run's training data and data fraction")]
    DifferentSubset { path: PathBuf, stored: Box<SubsetRecord>, given: Box<SubsetRecord> },
    #[error("no resume state {path} to continue from")]
    NoResumeState { path: PathBuf },
    #[error("model: {0}")]
    Model(#[from] crate::model::ModelError),
    #[error("{0}")]
    Head(#[from] heads::HeadError),
    #[error("mano: {0}")]
    Mano(#[from] mano::ManoError),
    #[error("evaluation: {0}")]
    Eval(#[from] crate::evaluate::EvalError),
    #[error("data_fraction must be in (0, 1], got {fraction}")]
    Fraction { fraction: f64 },
    #[error("the training subset is empty (a set of {of} samples)")]
    NoData { of: usize },
    #[error("the training subset is drawn from {subset} samples but the training set has {samples}")]
    SubsetSize { subset: usize, samples: usize },
    #[error("training data: {message}")]
    Data { message: String },
    #[error("data-parallel training: {message}")]
    Distributed { message: String },
    #[error("unknown shipped backbone `{name}` (expected one of {known:?})")]
    UnknownShipped { name: String, known: &'static [&'static str] },
    #[error("the schedule's {steps} steps are done")]
    Complete { steps: usize },
    #[error("training diverged at step {step}: loss is {loss}")]
    Diverged { step: usize, loss: f64 },
    #[error("stopped at step {step} (resume checkpoint written)")]
    Stopped { step: usize },
}

type Result<T> = std::result::Result<T, TrainError>;
