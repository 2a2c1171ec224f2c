//! The loop around [`Trainer::step`]: steps to the end of the schedule (or
//! [`RunOptions::stop_after`]), logging every `schedule.log_every` steps, validating
//! every `schedule.eval_every` steps and at the end, writing the resume state every
//! `schedule.checkpoint_every` steps and at the end, the weights once the schedule is
//! complete, and the [`TrainSummary`]. Its options are not part of the run's identity:
//! a run continued with other options ends with the same weights.
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;


use data::sample::Sample;

use super::run_dir::TrainSummary;
use super::trainer::{StepLosses, Trainer};
use super::{Result, TrainError};

/// Options of one call of [`run()`].
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Show a progress bar.
    pub progress: bool,
    /// Stop after this step even if the schedule is longer (a resume checkpoint is
    /// written there).
    pub stop_after: Option<usize>,
    /// When another thread sets it, the run writes its resume checkpoint at the end of
    /// the current step and returns [`TrainError::Stopped`].
    pub stop: Option<Arc<AtomicBool>>,
}

/// Trains `trainer` to the end of its schedule (or `opts.stop_after`), validating on
/// `val` (PCK@0.1 curve; nothing when empty); see the module docs.
///
/// # Errors
/// Errors of a step ([`Trainer::step`]), of validation and of writing the run's files;
/// [`TrainError::Stopped`] when `opts.stop` was set (after writing the resume state).
pub fn run(trainer: &mut Trainer<'_>, val: &[Sample], opts: &RunOptions) -> Result<TrainSummary> {
    let schedule = trainer.config().schedule.clone();
    let steps = schedule.steps;
    let start = trainer.steps_done();
    let end = opts.stop_after.map_or(steps, |s| s.min(steps));
    trainer.loader_end = end;
    // In a data-parallel run only rank 0 shows progress, validates and writes files.
    let writer = trainer.is_writer();
    let bar = (opts.progress && writer).then(|| progress_bar(trainer, end.saturating_sub(start)));
    let t0 = Instant::now();
    let mut seen = 0usize;
    let mut last_loss = trainer.history.loss.last().map(|p| p.1);
    while trainer.steps_done() < end {
        let s = trainer.step()?;
        let done = s.step;
        seen += s.samples;
        last_loss = Some(s.loss);
        if writer && schedule.log_every > 0 && (done % schedule.log_every == 0 || done == end) {
            let rate = seen as f64 / t0.elapsed().as_secs_f64().max(1e-9);
            log_step(trainer, &s, rate)?;
            if let Some(pb) = &bar {
                pb.set_message(format!("loss {:.4} {rate:.1} samples/s", s.loss));
            }
        }
        if writer && !val.is_empty() && ((schedule.eval_every > 0 && done % schedule.eval_every == 0) || done == steps) {
            let pck = trainer.validate(val)?;
            trainer.history.val.push((done as u64, pck));
            trainer.run_dir().append_metrics(&serde_json::json!({"step": done, "val_pck_0.1": pck}))?;
        }
        let stopping = opts.stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed)) && done < end;
        if writer && (done % schedule.checkpoint_every.max(1) == 0 || done == end || stopping) {
            trainer.save_checkpoint()?;
        }
        if stopping {
            if writer {
                write_stream_stats(trainer)?;
            }
            return Err(TrainError::Stopped { step: done });
        }
        if let Some(pb) = &bar {
            pb.inc(1);
        }
    }
    if let Some(pb) = bar {
        pb.finish_and_clear();
    }
    let summary = TrainSummary::of(trainer, end.saturating_sub(start), seen, t0.elapsed().as_secs_f64(), last_loss);
    if !writer {
        return Ok(summary);
    }
    if trainer.steps_done() == steps {
        trainer.save_weights()?;
    }
    write_stream_stats(trainer)?;
    trainer.run_dir().write_summary(&summary)?;
    Ok(summary)
}

impl TrainSummary {
    /// The summary of a call that ran `steps_run` steps on `seen` samples in `wall` seconds.
    fn of(trainer: &Trainer<'_>, steps_run: usize, seen: usize, wall: f64, last_loss: Option<f64>) -> Self {
        let history = trainer.history();
        Self {
            steps: trainer.steps_done(),
            steps_run,
            resumed_from: trainer.resumed_from(),
            train_samples: trainer.subset().samples,
            subset_digest: trainer.subset().digest.clone(),
            wall_clock_s: wall,
            samples_per_s: seen as f64 / wall.max(1e-9),
            first_loss: history.first_loss,
            last_loss,
            loss_curve: history.loss.clone(),
            val_curve: history.val.clone(),
        }
    }
}

/// For a streamed run, RUNDIR/data_stats.json ([`super::RunDir::data_stats`]).
fn write_stream_stats(trainer: &Trainer<'_>) -> Result<()> {
    if trainer.stream_stats().is_empty() {
        return Ok(());
    }
    trainer.run_dir().write_data_stats(trainer.steps_done(), trainer.stream_stats())
}

/// Records the loss of step `s` in the run's history and its log line (loss terms, loss,
/// `rate` samples/s since the call started) in `metrics.jsonl`.
fn log_step(trainer: &mut Trainer<'_>, s: &StepLosses, rate: f64) -> Result<()> {
    trainer.history.loss.push((s.step as u64, s.loss));
    let mut line = serde_json::to_value(&s.terms).map_err(|e| TrainError::Io { path: trainer.run_dir().metrics(), message: e.to_string() })?;
    line["step"] = s.step.into();
    line["loss"] = s.loss.into();
    line["samples_per_s"] = rate.into();
    trainer.run_dir().append_metrics(&line)
}

fn progress_bar(trainer: &Trainer<'_>, len: usize) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::new(len as u64);
    pb.set_style(indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg} ETA {eta}").expect("valid template").progress_chars("=> "));
    pb.set_prefix(format!("train {}", trainer.run_dir().dir().display()));
    pb
}
