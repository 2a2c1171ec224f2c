//! HaMeR (Pavlakos et al., *Reconstructing Hands in 3D with Transformers*, CVPR 2024) on
//! libtorch: the assembled model, its checkpoints, inference on images, scoring on labelled
//! samples, training, and the `hamer` program. The layers live in `crates/vit` (backbones)
//! and `crates/heads` (MANO head, discriminator, losses); everything that needs no libtorch
//! (data, crops, cameras, metrics, MANO, rendering) lives in `crates/data`,
//! `crates/metrics`, `crates/mano` and `crates/render`.
//!
//! # Modules
//! * [`model`]: [`model::Hamer`] = backbone → MANO transformer head → MANO layer → crop
//!   camera, with the [`model::Config`] that names every architectural number.
//! * [`checkpoint`]: safetensors checkpoints with the official state-dict key names.
//! * [`inference`]: crops → model → MANO → full-image cameras, as HaMeR's `demo.py`.
//! * [`landmark_fit`]: the reconstruction that needs no checkpoint: MANO fitted to a landmark
//!   detector's keypoints (`hamer reconstruct --method fit`).
//! * [`output`]: the documents `hamer reconstruct` writes ([`output::HandOutput`] per hand,
//!   [`output::RunSummary`] per run), typed, versioned and documented field by field.
//! * [`evaluate`]: scoring a model on labelled samples (the paper's metrics via
//!   `crates/metrics`) and the mean-pose baseline with its mean parameters.
//! * [`evaluate_npz`]: HaMeR's own evaluation files (`hamer_evaluation_data/*.npz`): the
//!   model run batch by batch, HInt's PCK, FreiHAND's and HO3D's submission files.
//! * [`train`]: the trainer (objectives, schedules, the training presets, the shipped
//!   backbones, resumable runs in a run folder, 2D keypoint pretraining).
//!
//! The program (`src/main.rs`, `src/cli/`) has one file per subcommand.

pub mod checkpoint;
pub mod evaluate;
pub mod evaluate_npz;
pub mod inference;
pub mod landmark_fit;
pub mod model;
pub mod output;
pub mod train;
