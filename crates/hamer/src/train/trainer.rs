//! [`Trainer`]: a run's model, optimiser and data, started afresh ([`Trainer::new`]) or
//! continued from its resume state ([`Trainer::resume`]), moved on one optimisation step
//! at a time ([`Trainer::step`]). What happens between steps (logging, validation,
//! checkpoints, a progress bar) is the loop's business ([`super::run()`]).

use heads::losses::{adversarial_discriminator_loss, hamer_loss, Labels, Predictions};
use heads::rotation::aa_to_rotmat;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;
use tch::{Device, Tensor};

use data::loader::{Batch, Loader, LoaderConfig};
use data::mixture::{SourceStats, StreamLoader, StreamPosition};
use data::rng::{sample_rng, Stream};
use data::sample::Sample;
use data::synth::HandModels;

use super::init::{is_backbone, starting_model};
use super::keypoint_head::{keypoint_loss, KeypointHead};
use super::optim::AdamW;
use super::run_dir::RunDir;
use super::state::{self, History, Saved};
use super::subset::TrainData;
use super::{Objective, Result, SubsetRecord, TrainConfig, TrainError};
use crate::evaluate::{evaluate, EvalOptions};
use crate::model::Hamer;

/// The loss terms of one step, as logged in `metrics.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum LossTerms {
    /// HaMeR's weighted terms, and the discriminator's loss when it trains.
    Hamer { keypoints_3d: f64, keypoints_2d: f64, global_orient: f64, hand_pose: f64, betas: f64, adversarial: f64, discriminator: Option<f64> },
    /// The heatmap head's 2D keypoint loss.
    Keypoints2d { keypoints_2d: f64 },
}

/// What [`Trainer::step`] reports.
#[derive(Clone, Debug, PartialEq)]
pub struct StepLosses {
    /// Steps done after this one (the step's 1-based number).
    pub step: usize,
    /// Samples in the step's batch.
    pub samples: usize,
    /// The loss that was minimised (the generator's, for HaMeR's objective).
    pub loss: f64,
    pub terms: LossTerms,
}

/// A training run in progress.
pub struct Trainer<'a> {
    cfg: TrainConfig,
    hands: &'a HandModels,
    data: TrainData,
    subset_record: SubsetRecord,
    run: RunDir,
    device: Device,
    model: Hamer,
    /// The heatmap head of the keypoint objective.
    keypoint_head: Option<KeypointHead>,
    opt: AdamW,
    disc_vars: Vec<Tensor>,
    /// Steps done.
    step: usize,
    resumed_from: Option<usize>,
    pub(super) history: History,
    /// Batches `step..loader_end`, made on a thread ahead of the steps; started by the
    /// first step (and again by a step past `loader_end`).
    loader: Option<(Batches, usize)>,
    /// For streamed data: where the stream is after the last batch taken (saved with the
    /// resume state).
    stream_position: StreamPosition,
    /// For streamed data: what the datasets' streams have done (the loader's last report).
    stream_stats: Vec<SourceStats>,
    /// The data-parallel group this run is one rank of ([`Trainer::join`]).
    group: Option<std::sync::Arc<dist::ProcessGroup>>,
    /// Where the next loader stops making batches (the loop's last step).
    pub(super) loader_end: usize,
}

/// Where batches come from: the in-memory loader or the mixture's stream.
enum Batches {
    Memory(Loader),
    Stream(StreamLoader),
}

impl std::fmt::Debug for Trainer<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer").field("run", &self.run).field("step", &self.step).field("steps", &self.cfg.schedule.steps).finish_non_exhaustive()
    }
}

impl<'a> Trainer<'a> {
    /// Starts a fresh run of `cfg` on `data` in `run` (an earlier run's log there is
    /// removed, its resume state overwritten at the first checkpoint). The folder and its
    /// `config.toml` appear once the model and its initialisation are in place, so a
    /// refused run leaves nothing behind.
    ///
    /// # Errors
    /// An invalid config ([`TrainError::Config`]), an empty subset or one drawn from another
    /// set size, an unreadable `backbone_init`, a model that cannot be built, or a run
    /// folder that cannot be written.
    pub fn new(cfg: TrainConfig, hands: &'a HandModels, data: TrainData, run: RunDir, device: Device) -> Result<Self> {
        let (trainer, config_text) = Self::build(cfg, hands, data, run, device)?;
        trainer.run.clear_metrics();
        trainer.run.create(&config_text)?;
        Ok(trainer)
    }

    /// Continues the run in `run` from its `last.safetensors`, which must have been
    /// written by a run of `cfg` on the same subset of `data`.
    ///
    /// # Errors
    /// As [`Trainer::new`]; [`TrainError::NoResumeState`] without a resume state;
    /// [`TrainError::DifferentConfig`] / [`TrainError::DifferentSubset`] when the stored
    /// config or subset is not the one passed; [`TrainError::Checkpoint`] for a damaged file.
    pub fn resume(cfg: TrainConfig, hands: &'a HandModels, data: TrainData, run: RunDir, device: Device) -> Result<Self> {
        if !run.has_resume_state() {
            return Err(TrainError::NoResumeState { path: run.last() });
        }
        let (mut trainer, config_text) = Self::build(cfg, hands, data, run, device)?;
        let (step, history, position) = state::load(&trainer.run.last(), &mut trainer.model, &mut trainer.opt, &trainer.cfg, &trainer.subset_record)?;
        (trainer.step, trainer.history, trainer.resumed_from) = (step, history, Some(step));
        if trainer.data.stream.is_some() {
            trainer.stream_position = position.ok_or_else(|| TrainError::Checkpoint { path: trainer.run.last(), message: "no data stream position in the metadata (written by a run on stored data?)".into() })?;
        }
        trainer.run.create(&config_text)?;
        Ok(trainer)
    }

    /// Everything [`Trainer::new`] and [`Trainer::resume`] share: the checks, the
    /// model at its starting point and the optimiser; also the config's TOML.
    fn build(cfg: TrainConfig, hands: &'a HandModels, data: TrainData, run: RunDir, device: Device) -> Result<(Self, String)> {
        cfg.validate("train config")?;
        // Everything that can fail on the config itself fails before the run folder exists.
        let config_text = cfg.to_toml()?;
        data.check()?;
        let (model, keypoint_head) = starting_model(&cfg, hands.right(), &data, device)?;
        let s = &cfg.schedule;
        let opt = AdamW::new(&model.var_store().variables(), s.lr, s.weight_decay, &is_backbone, s.backbone_lr_ratio);
        let disc_vars = model.var_store().variables().into_iter().filter(|(k, _)| is_disc(k)).map(|(_, t)| t).collect();
        let subset_record = data.record();
        let loader_end = cfg.schedule.steps;
        let trainer = Self { cfg, hands, data, subset_record, run, device, model, keypoint_head, opt, disc_vars, step: 0, resumed_from: None, history: History::default(), loader: None, stream_position: StreamPosition::default(), stream_stats: Vec::new(), group: None, loader_end };
        Ok((trainer, config_text))
    }

    /// Does one optimisation step: the batch of step [`Trainer::steps_done`] with
    /// libtorch's generator seeded from `(seed, step)`, the objective's update(s).
    ///
    /// # Errors
    /// [`TrainError::Complete`] once the schedule is done; [`TrainError::Diverged`] for a
    /// loss that is not finite; errors of the forward pass.
    pub fn step(&mut self) -> Result<StepLosses> {
        let step = self.step;
        if step >= self.cfg.schedule.steps {
            return Err(TrainError::Complete { steps: self.cfg.schedule.steps });
        }
        tch::manual_seed(step_seed(self.cfg.seed, step));
        let batch = self.next_batch(step)?;
        if self.group.is_some() {
            let shard = self.shard();
            vit::vit::set_batch_shard(shard.positions(self.cfg.schedule.batch_size).start as i64, self.cfg.schedule.batch_size as i64);
        }
        let bt = to_tensors(&batch, self.device);
        self.opt.lr = self.cfg.schedule.lr_at(step);
        self.opt.zero_grad();
        let (loss, terms) = match self.cfg.objective.clone() {
            Objective::Keypoints2d {} => self.keypoints_update(step, &bt)?,
            Objective::Hamer { adversarial, loss } => self.hamer_update(step, &bt, adversarial, &loss)?,
        };
        self.step += 1;
        // The global batch's loss (each rank's part summed), as one process would report it.
        let (loss, samples) = match &self.group {
            Some(g) => (self.sum_over_ranks(loss)?, batch.size * g.world_size()),
            None => (loss, batch.size),
        };
        self.history.first_loss.get_or_insert(loss);
        Ok(StepLosses { step: self.step, samples, loss, terms })
    }

    /// The batch of `step` from the loader thread, started here when there is none for it.
    fn next_batch(&mut self, step: usize) -> Result<Batch> {
        if self.loader.as_ref().is_none_or(|(_, end)| step >= *end) {
            let end = self.loader_end.clamp(step + 1, self.cfg.schedule.steps);
            let c = &self.cfg;
            let loader_cfg = LoaderConfig { seed: c.seed, batch_size: c.schedule.batch_size, crop_size: c.model.image_size as usize, rescale_factor: c.rescale_factor, augment: c.augment.clone() };
            let batches = match &self.data.stream {
                None => Batches::Memory(Loader::spawn_shard(self.data.samples.clone(), self.data.subset.shared(), loader_cfg, step, end, 2, self.shard())),
                Some(m) => Batches::Stream(StreamLoader::spawn(m.clone(), loader_cfg, self.stream_position.clone(), step, end, 2, self.shard())),
            };
            self.loader = Some((batches, end));
        }
        let stopped = || TrainError::Io { path: self.run.dir().to_path_buf(), message: "the data loader stopped early".into() };
        let batch = match &mut self.loader.as_mut().expect("started above").0 {
            Batches::Memory(loader) => loader.next_batch().ok_or_else(stopped)?,
            Batches::Stream(loader) => {
                let (batch, position) = loader.next_batch().ok_or_else(stopped)?.map_err(|message| TrainError::Data { message })?;
                self.stream_position = position;
                if let Ok(stats) = loader.stats.lock() {
                    self.stream_stats.clone_from(&stats);
                }
                batch
            }
        };
        debug_assert_eq!(batch.step, step);
        Ok(batch)
    }

    /// One update of the backbone and heatmap head on the 2D keypoints.
    fn keypoints_update(&mut self, step: usize, bt: &BatchTensors) -> Result<(f64, LossTerms)> {
        let head = self.keypoint_head.as_ref().expect("built for the keypoint objective");
        let pred = head.forward_t(&self.model, &bt.img, true)?;
        let l = match &self.group {
            None => keypoint_loss(&pred, &bt.kp2d),
            // The loss is normalised by the global batch's label confidence, so that the
            // ranks' gradients add up to the one-process gradient.
            Some(_) => {
                let conf = bt.kp2d.narrow(2, 2, 1);
                let num = ((&pred - bt.kp2d.narrow(2, 0, 2)).abs() * &conf).sum(tch::Kind::Float);
                let total = self.sum_over_ranks(conf.sum(tch::Kind::Float).double_value(&[]))?;
                num / (total + 1e-6)
            }
        };
        let loss = finite(l.double_value(&[]), step)?;
        self.backward(&l)?;
        self.sync_gradients(&is_gen)?;
        self.opt.step(&is_gen, self.cfg.schedule.grad_clip);
        Ok((loss, LossTerms::Keypoints2d { keypoints_2d: loss }))
    }

    /// HaMeR's generator step, then (with the adversarial term) the discriminator's step
    /// on the detached predictions against prior samples.
    fn hamer_update(&mut self, step: usize, bt: &BatchTensors, adversarial: bool, weights: &heads::losses::LossWeights) -> Result<(f64, LossTerms)> {
        let clip = self.cfg.schedule.grad_clip;
        self.set_disc_grad(false);
        let out = self.model.forward_t(&bt.img, true)?;
        let disc_out = match (adversarial, self.model.discriminator()) {
            (true, Some(d)) => Some(d.forward(&out.hand_pose, &out.betas)?),
            _ => None,
        };
        let preds = Predictions { keypoints_3d: &out.keypoints_3d, keypoints_2d: &out.keypoints_2d, global_orient: &out.global_orient, hand_pose: &out.hand_pose, betas: &out.betas };
        let labels = Labels {
            keypoints_3d: &bt.kp3d,
            keypoints_2d: &bt.kp2d,
            global_orient: &bt.go,
            hand_pose: &bt.hp,
            betas: &bt.betas,
            has_global_orient: &bt.has_mano,
            has_hand_pose: &bt.has_mano,
            has_betas: &bt.has_mano,
        };
        let terms = hamer_loss(&preds, &labels, disc_out.as_ref(), weights)?;
        // HaMeR's terms are sums over the batch but the adversarial one, a mean: a rank's
        // adversarial term is scaled to its share of the global batch, so that the ranks'
        // gradients add up to the one-process gradient.
        let share = self.batch_share(bt.size);
        let total = if share == 1.0 { terms.total.shallow_clone() } else { &terms.total - &terms.adversarial * (weights.adversarial * (1.0 - share)) };
        let loss = finite(total.double_value(&[]), step)?;
        self.backward(&total)?;
        self.sync_gradients(&is_gen)?;
        self.opt.step(&is_gen, clip);
        let mut discriminator = None;
        if let (true, Some(d)) = (adversarial, self.model.discriminator()) {
            self.opt.zero_grad();
            self.set_disc_grad(true);
            // The prior's draws of the global batch, this rank's part of them.
            let global = self.cfg.schedule.batch_size;
            let (real_hp, real_betas) = if self.group.is_some() {
                let r = self.shard().positions(global);
                let (hp, b) = real_poses(self.hands, self.cfg.seed, step, global, self.device);
                (hp.narrow(0, r.start as i64, r.len() as i64), b.narrow(0, r.start as i64, r.len() as i64))
            } else {
                real_poses(self.hands, self.cfg.seed, step, bt.size, self.device)
            };
            let fake = d.forward(&out.hand_pose.detach(), &out.betas.detach())?;
            let real = d.forward(&real_hp, &real_betas)?;
            let l = adversarial_discriminator_loss(&fake, &real) * (weights.adversarial * share);
            discriminator = Some(self.sum_over_ranks(l.double_value(&[]))?);
            l.backward();
            self.sync_gradients(&is_disc)?;
            self.opt.step(&is_disc, clip);
        }
        let v = |t: &Tensor| t.double_value(&[]);
        let logged = LossTerms::Hamer {
            keypoints_3d: v(&terms.keypoints_3d),
            keypoints_2d: v(&terms.keypoints_2d),
            global_orient: v(&terms.global_orient),
            hand_pose: v(&terms.hand_pose),
            betas: v(&terms.betas),
            adversarial: v(&terms.adversarial),
            discriminator,
        };
        Ok((loss, logged))
    }

    fn set_disc_grad(&self, on: bool) {
        for t in &self.disc_vars {
            let mut t = t.shallow_clone();
            let _ = t.requires_grad_(on);
        }
    }

    /// PCK@0.1 on all joints of `val` (NaN where undefined): of the heatmap head's
    /// keypoints for the keypoint objective, of the model's otherwise.
    ///
    /// # Errors
    /// Errors of the forward pass or of scoring (e.g. an empty `val`).
    pub fn validate(&self, val: &[Sample]) -> Result<f64> {
        let batch_size = self.cfg.schedule.batch_size.max(8);
        let rescale_factor = self.cfg.rescale_factor;
        let pck = match &self.keypoint_head {
            Some(head) => super::keypoint_head::val_pck(&self.model, head, val, rescale_factor, batch_size)?,
            None => evaluate(&self.model, val, &EvalOptions { batch_size, rescale_factor })?.report.pck.all.thr_0_1,
        };
        Ok(pck.unwrap_or(f64::NAN))
    }

    /// Writes the resume state at the current step.
    ///
    /// # Errors
    /// [`TrainError::Checkpoint`] when it cannot be written.
    pub fn save_checkpoint(&self) -> Result<()> {
        let stream = self.data.stream.is_some().then_some(&self.stream_position);
        let saved = Saved { step: self.step, cfg: &self.cfg, subset: &self.subset_record, history: &self.history, stream };
        state::save(&self.run, &self.model, &self.opt, &saved)
    }

    /// Writes the weights (`model.safetensors`, for `hamer evaluate`).
    ///
    /// # Errors
    /// [`TrainError::Checkpoint`] when they cannot be written.
    pub fn save_weights(&self) -> Result<()> {
        self.run.write_weights(&self.model)
    }

    /// Steps done so far (the next step's 0-based index).
    pub fn steps_done(&self) -> usize {
        self.step
    }

    /// The step the run was resumed from (`None` for a fresh run).
    pub fn resumed_from(&self) -> Option<usize> {
        self.resumed_from
    }

    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }

    pub fn model(&self) -> &Hamer {
        &self.model
    }

    pub fn run_dir(&self) -> &RunDir {
        &self.run
    }

    /// What the run trains on.
    pub fn subset(&self) -> &SubsetRecord {
        &self.subset_record
    }

    /// Makes this run rank `group.rank()` of a data-parallel group (DDP's scheme): every
    /// rank starts from rank 0's weights (broadcast), makes its slice of each global batch of
    /// `schedule.batch_size` ([`data::loader::Shard`]; stochastic depth drawn for the whole
    /// batch, [`vit::vit::set_batch_shard`]), and the gradients are summed over the ranks in
    /// buckets, in reverse parameter order, before each update (the losses scaled so the sum
    /// is the one-process gradient); only rank 0 writes the run's files. Call before the
    /// first step, on every rank.
    ///
    /// # Errors
    /// [`TrainError::Distributed`] for what the group cannot train yet (a batch size the
    /// world does not divide, a CUDA device, BatchNorm outside the backbone) or a failed
    /// broadcast.
    pub fn join(&mut self, group: std::sync::Arc<dist::ProcessGroup>) -> Result<()> {
        let world = group.world_size();
        let bad = |message: String| TrainError::Distributed { message };
        if self.cfg.schedule.batch_size % world != 0 {
            return Err(bad(format!("the global batch of {} does not split over {world} ranks", self.cfg.schedule.batch_size)));
        }
        if self.device != Device::Cpu {
            return Err(bad("data-parallel training runs on the CPU (Gloo); NCCL for CUDA devices is not built yet".into()));
        }
        // The backbones' BatchNorm layers are synchronised over the ranks (SyncBN); others
        // (the keypoint objective's heatmap head) are not yet.
        if let Some(bn) = self.model.var_store().variables().keys().find(|k| k.ends_with(".running_mean") && !k.starts_with("backbone.")) {
            return Err(bad(format!("{}: BatchNorm outside the backbone is not synchronised over ranks yet", bn.trim_end_matches(".running_mean"))));
        }
        if self.model.var_store().variables().keys().any(|k| k.starts_with("backbone.") && k.ends_with(".running_mean")) {
            vit::resnet::set_sync_batch_norm(Some(std::sync::Arc::new(GroupSum(group.clone()))));
        }
        // Rank 0's weights everywhere (a fresh run's are the same on every rank already; a
        // resumed run's are read from the same file; this makes it so whatever happened).
        let mut names: Vec<(String, Tensor)> = self.model.var_store().variables().into_iter().collect();
        names.sort_by(|a, b| a.0.cmp(&b.0));
        tch::no_grad(|| -> Result<()> {
            for (name, t) in &names {
                let mut c = t.detach().contiguous();
                group.broadcast(&mut c, 0).map_err(|e| bad(format!("broadcasting {name}: {e}")))?;
                t.shallow_clone().copy_(&c);
            }
            Ok(())
        })?;
        self.group = Some(group);
        Ok(())
    }

    /// `loss.backward()` (synchronised BatchNorm's sums over the ranks run inside it); a
    /// failed sum of the forward or the backward is an error, not a panic.
    fn backward(&self, loss: &Tensor) -> Result<()> {
        let fail = |message: String| {
            let world = self.group.as_ref().map_or(1, |g| g.world_size());
            TrainError::Distributed { message: format!("step {}: synchronised BatchNorm: {message}; a rank of the {world} has stopped or is too slow", self.step) }
        };
        if let Some(e) = vit::resnet::take_sync_batch_norm_error() {
            return Err(fail(e));
        }
        loss.f_backward().map_err(|e| fail(e.to_string()))
    }

    /// This rank's part of the global batches.
    fn shard(&self) -> data::loader::Shard {
        self.group.as_ref().map_or(data::loader::Shard::WHOLE, |g| data::loader::Shard { rank: g.rank(), world: g.world_size() })
    }

    /// The fraction of the global batch a local batch of `local` is.
    fn batch_share(&self, local: usize) -> f64 {
        match &self.group {
            None => 1.0,
            Some(_) => local as f64 / self.cfg.schedule.batch_size as f64,
        }
    }

    /// `v` summed over the ranks (itself without a group).
    fn sum_over_ranks(&self, v: f64) -> Result<f64> {
        let Some(g) = &self.group else { return Ok(v) };
        let mut t = Tensor::from_slice(&[v]);
        g.all_reduce_sum(&mut t).map_err(|e| TrainError::Distributed { message: format!("step {}: {e}; a rank of the {} has stopped or is too slow", self.step, g.world_size()) })?;
        Ok(t.double_value(&[0]))
    }

    /// Sums the gradients of the parameters that pass `select` over the ranks: buckets of up
    /// to [`BUCKET_FLOATS`] values, filled in reverse parameter order (as DDP's reducer
    /// buckets them), each flattened into one buffer, all-reduced and copied back.
    fn sync_gradients(&mut self, select: &dyn Fn(&str) -> bool) -> Result<()> {
        let Some(g) = self.group.clone() else { return Ok(()) };
        let grads: Vec<Tensor> = self.opt.gradients(select);
        let fail = |e: dist::DistError| TrainError::Distributed { message: format!("step {}: summing the gradients: {e}; a rank of the {} has stopped or is too slow", self.step, g.world_size()) };
        tch::no_grad(|| -> Result<()> {
            let mut bucket: Vec<&Tensor> = Vec::new();
            let mut filled = 0i64;
            let flush = |bucket: &mut Vec<&Tensor>| -> Result<()> {
                if bucket.is_empty() {
                    return Ok(());
                }
                let flat: Vec<Tensor> = bucket.iter().map(|t| t.reshape([-1])).collect();
                let mut buf = Tensor::cat(&flat, 0);
                g.all_reduce_sum(&mut buf).map_err(fail)?;
                let mut at = 0i64;
                for t in bucket.iter() {
                    let n = t.numel() as i64;
                    t.shallow_clone().copy_(&buf.narrow(0, at, n).view_as(t));
                    at += n;
                }
                bucket.clear();
                Ok(())
            };
            for t in grads.iter().rev() {
                let n = t.numel() as i64;
                if filled + n > BUCKET_FLOATS && !bucket.is_empty() {
                    flush(&mut bucket)?;
                    filled = 0;
                }
                bucket.push(t);
                filled += n;
            }
            flush(&mut bucket)
        })
    }

    /// Whether this process writes the run's files (rank 0, or the only process).
    pub fn is_writer(&self) -> bool {
        self.group.as_ref().is_none_or(|g| g.rank() == 0)
    }

    /// For streamed data: what each dataset's stream has read, filtered and skipped (over
    /// the whole run, a resumed run's replay included); empty otherwise.
    pub fn stream_stats(&self) -> &[SourceStats] {
        &self.stream_stats
    }

    /// The loss and validation curves of the whole run so far.
    pub fn history(&self) -> &History {
        &self.history
    }
}

/// A process group as the sum synchronised BatchNorm needs.
struct GroupSum(std::sync::Arc<dist::ProcessGroup>);

impl vit::resnet::StatsReducer for GroupSum {
    fn sum(&self, t: &Tensor) -> std::result::Result<Tensor, String> {
        self.0.all_reduce_sum_autograd(t).map_err(|e| e.to_string())
    }
}

/// Gradient values per all-reduce of [`Trainer::sync_gradients`] (25 MiB of float32, DDP's
/// default bucket size).
const BUCKET_FLOATS: i64 = 25 * 1024 * 1024 / 4;

fn is_disc(name: &str) -> bool {
    name.starts_with("discriminator.")
}

fn is_gen(name: &str) -> bool {
    !is_disc(name)
}

fn finite(loss: f64, step: usize) -> Result<f64> {
    if loss.is_finite() {
        Ok(loss)
    } else {
        Err(TrainError::Diverged { step, loss })
    }
}

/// The seed of libtorch's generator for the update at `step`: output `step` of a
/// SplitMix64 stream started at the run's seed, made non-negative.
fn step_seed(seed: u64, step: usize) -> i64 {
    use data::rng::{splitmix64, GOLDEN_GAMMA};
    (splitmix64(seed.wrapping_add((step as u64).wrapping_mul(GOLDEN_GAMMA))) >> 1) as i64
}

/// Batch tensors on `device`.
struct BatchTensors {
    size: usize,
    img: Tensor,
    kp2d: Tensor,
    kp3d: Tensor,
    go: Tensor,
    hp: Tensor,
    betas: Tensor,
    has_mano: Tensor,
}

fn to_tensors(b: &Batch, device: Device) -> BatchTensors {
    let n = b.size as i64;
    let s = b.crop as i64;
    let t = |v: &[f32], shape: &[i64]| Tensor::from_slice(v).view(shape).to_device(device);
    BatchTensors {
        size: b.size,
        img: t(&b.images, &[n, 3, s, s]),
        kp2d: t(&b.keypoints_2d, &[n, 21, 3]),
        kp3d: t(&b.keypoints_3d, &[n, 21, 4]),
        go: aa_to_rotmat(&t(&b.global_orient, &[n, 3])).view([n, 1, 3, 3]),
        hp: aa_to_rotmat(&t(&b.hand_pose, &[n * 15, 3])).view([n, 15, 3, 3]),
        betas: t(&b.betas, &[n, 10]),
        has_mano: t(&b.has_mano, &[n]),
    }
}

/// "Real" poses and shapes for the discriminator: draws from the model's pose
/// prior (the built-in hand's plausible-pose distribution or PCA sampling for
/// other models) and standard-normal betas, keyed by the step.
fn real_poses(hands: &HandModels, seed: u64, step: usize, n: usize, device: Device) -> (Tensor, Tensor) {
    let mut rng = sample_rng(seed, Stream::Pose, 10_000_000 + step as u64);
    let mut pose = Vec::with_capacity(n * 45);
    let mut betas = Vec::with_capacity(n * 10);
    for _ in 0..n {
        let grasp = rng.random_bool(0.3);
        pose.extend(hands.sample_pose(true, grasp, &mut rng));
        betas.extend((0..10).map(|_| StandardNormal.sample(&mut rng)).map(|b: f32| b.clamp(-2.5, 2.5)));
    }
    let hp = aa_to_rotmat(&Tensor::from_slice(&pose).view([n as i64 * 15, 3]).to_device(device)).view([n as i64, 15, 3, 3]);
    (hp, Tensor::from_slice(&betas).view([n as i64, 10]).to_device(device))
}
