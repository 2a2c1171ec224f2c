//! The folder of a training run and every file in it (see [`super`] for what each
//! holds). Nothing else names these files: callers ask a [`RunDir`] for a path to
//! read (`hamer evaluate` loads [`RunDir::model`]) and the trainer writes through it.
//!
//! Every file is written whole or not at all: the text files through [`outfile`],
//! the two safetensors files through `safetensors::serialize_to_file`, which itself
//! writes a temporary file beside the target and renames it (so a resume state of a
//! large model is streamed to disk instead of being assembled in memory first).
//! `metrics.jsonl` is the exception: the log is appended to, one line per event.
//!
//! ```
//! use hamer::train::RunDir;
//! let run = RunDir::new("runs/vit");
//! assert_eq!(run.model(), std::path::Path::new("runs/vit/model.safetensors"));
//! assert!(!run.has_resume_state());
//! ```
use std::collections::HashMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{Result, TrainConfig, TrainError};
use crate::checkpoint::TensorBytes;
use crate::model::Hamer;

/// A run's folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunDir {
    dir: PathBuf,
}

impl RunDir {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// `config.toml`: the [`TrainConfig`] the run was started with.
    pub fn config(&self) -> PathBuf {
        self.dir.join("config.toml")
    }

    /// `last.safetensors`: the resume state.
    pub fn last(&self) -> PathBuf {
        self.dir.join("last.safetensors")
    }

    /// `model.safetensors`: the final weights (a checkpoint for [`crate::checkpoint::load`]).
    pub fn model(&self) -> PathBuf {
        self.dir.join("model.safetensors")
    }

    /// `metrics.jsonl`: the log.
    pub fn metrics(&self) -> PathBuf {
        self.dir.join("metrics.jsonl")
    }

    /// `summary.json`: the [`TrainSummary`] of the last call.
    pub fn summary(&self) -> PathBuf {
        self.dir.join("summary.json")
    }

    /// `data_stats.json`: for a streamed run, what each dataset's stream read, left out,
    /// skipped (with why) and filtered.
    pub fn data_stats(&self) -> PathBuf {
        self.dir.join("data_stats.json")
    }

    /// Whether there is a resume state to continue from.
    pub fn has_resume_state(&self) -> bool {
        self.last().is_file()
    }

    /// Reads the run's `config.toml`.
    ///
    /// # Errors
    /// [`TrainError::Io`] when it cannot be read, [`TrainError::Config`] when it is not a
    /// valid config (the error names the file).
    pub fn read_config(&self) -> Result<TrainConfig> {
        let path = self.config();
        let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
        TrainConfig::from_toml_str(&text, &path.display().to_string())
    }

    /// Reads the run's `summary.json`.
    ///
    /// # Errors
    /// [`TrainError::Io`] when it cannot be read or parsed.
    pub fn read_summary(&self) -> Result<TrainSummary> {
        let path = self.summary();
        let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
        serde_json::from_str(&text).map_err(|e| TrainError::Io { path, message: e.to_string() })
    }

    /// Creates the folder and writes `config.toml` (`config_text`, the config's TOML).
    pub(crate) fn create(&self, config_text: &str) -> Result<()> {
        std::fs::create_dir_all(&self.dir).map_err(io_err(&self.dir))?;
        outfile::write(self.config(), config_text)?;
        Ok(())
    }

    /// Removes the log of an earlier run in this folder (a fresh run's would mix with it).
    pub(crate) fn clear_metrics(&self) {
        // Nothing to remove is the common case; a file that cannot be removed shows up as an
        // error when the first line is appended.
        let _ = std::fs::remove_file(self.metrics());
    }

    /// Appends one line to `metrics.jsonl`.
    pub(crate) fn append_metrics(&self, line: &serde_json::Value) -> Result<()> {
        let path = self.metrics();
        let mut f = std::fs::OpenOptions::new().create(true).append(true).open(&path).map_err(io_err(&path))?;
        writeln!(f, "{line}").map_err(io_err(&path))
    }

    /// Writes `last.safetensors` from named tensors and metadata.
    pub(crate) fn write_state(&self, tensors: &[(String, TensorBytes)], metadata: HashMap<String, String>) -> Result<()> {
        let path = self.last();
        let views = tensors.iter().map(|(k, v)| (k.as_str(), v));
        safetensors::serialize_to_file(views, Some(metadata), &path).map_err(|e| TrainError::Checkpoint { path, message: e.to_string() })
    }

    /// Writes `model.safetensors`.
    pub(crate) fn write_weights(&self, model: &Hamer) -> Result<()> {
        let path = self.model();
        crate::checkpoint::save(model, &path).map_err(|e| TrainError::Checkpoint { path, message: e.to_string() })
    }

    /// Writes `summary.json`.
    pub(crate) fn write_summary(&self, summary: &TrainSummary) -> Result<()> {
        let text = serde_json::to_string_pretty(summary).map_err(|e| TrainError::Io { path: self.summary(), message: e.to_string() })?;
        outfile::write(self.summary(), text)?;
        Ok(())
    }

    pub(crate) fn write_data_stats(&self, step: usize, stats: &[data::mixture::SourceStats]) -> Result<()> {
        let value = serde_json::json!({"step": step, "datasets": stats});
        let text = serde_json::to_string_pretty(&value).map_err(|e| TrainError::Io { path: self.data_stats(), message: e.to_string() })? + "\n";
        outfile::write(self.data_stats(), text)?;
        Ok(())
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |e| TrainError::Io { path: path.to_path_buf(), message: e.to_string() }
}

/// What a finished (or resumed-and-finished) run reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    pub steps: usize,
    /// Steps run by this call (0 when the run was already complete).
    pub steps_run: usize,
    pub resumed_from: Option<usize>,
    pub train_samples: usize,
    /// The digest of the training subset ([`super::SubsetRecord::digest`]).
    pub subset_digest: String,
    pub wall_clock_s: f64,
    pub samples_per_s: f64,
    pub first_loss: Option<f64>,
    pub last_loss: Option<f64>,
    /// `(step, loss)` of every log line of the whole run.
    pub loss_curve: Vec<(u64, f64)>,
    /// `(step, PCK@0.1)` of every validation of the whole run.
    pub val_curve: Vec<(u64, f64)>,
}

