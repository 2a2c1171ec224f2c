//! HaMeR's training mixture streamed from its released shards: the ten datasets of
//! `mix_all` with their weights, each an endless stream of hands read shard by shard
//! through a shuffle buffer and [`crate::hamer_tars`]'s filters, mixed by weight, and made
//! into training batches by the same augmentation and crop as every other source
//! ([`crate::augment::make_crop`]).
//!
//! # The mixture
//! [`MIX_ALL`] lists HaMeR's `configs_hydra/data/mix_all.yaml`: FREIHAND-TRAIN 0.25,
//! INTERHAND26M-TRAIN 0.25, MTC-TRAIN 0.1, COCOW-TRAIN 0.1, RHD-TRAIN, HALPE-TRAIN,
//! MPIINZSL-TRAIN, HO3D-TRAIN, H2O3D-TRAIN and DEX-TRAIN 0.05 each, with the folders of the
//! released `hamer_training_data/dataset_tars/` and, for the record, the released sample and
//! shard counts (2 720 872 samples in 2 165 shards; the paper's "2.7M"). Draw `d` of a run
//! takes from dataset `i` with probability `weight_i / Σ weight` (a generator keyed by the
//! run's seed and `d`), so the mixture is a pure function of the seed, like webdataset's
//! `RandomMix`. Each dataset streams forever (its shards in a new seeded order every pass,
//! as `resampled` shards are), so the official `epoch_size`s, which only say when a pass
//! restarts, do not change what is drawn.
//!
//! # One dataset's stream
//! Shards are read one after the other on a background thread (one per dataset, a few
//! samples ahead: memory is bounded whatever the shard count), samples go through a
//! shuffle buffer of [`Mixture::shuffle_buffer`] samples (HaMeR uses 100, before
//! decoding) holding the undecoded bytes, then the hands of each sample's `data.pyd`
//! through the filters; each hand that passes is one *slot*. Images are decoded only when
//! a slot goes into a batch, in parallel (in a data-parallel run, each process decodes its
//! own part of the batch). A sample whose pickle is malformed, a shard that
//! ends early and an image that does not decode are skipped and counted with their key
//! ([`SourceStats`]), never a crash; a dataset that yields no hand in a whole pass is an
//! error naming it.
//!
//! # The data-scale switch
//! [`Mixture::fraction`] keeps that fraction of each dataset's *samples* (images, with all
//! their hands), chosen by a hash of the run's seed, the dataset name and the sample key.
//! Per sample rather than per shard because the datasets have from 16 to 1 057 shards: a
//! quarter of MPII-NZSL's 16 shards is 4 shards of unequal content, while a quarter of its
//! samples is a quarter of it to within sampling noise, for every dataset, whatever its
//! sharding; and the mixture weights stay the paper's. The skipped three quarters are read
//! (the shards are sequential files) but not decoded.
//!
//! # Resuming
//! A run's position in the stream is [`StreamPosition`]: how many draws were made and how
//! many slots each dataset has given (the batches record it; a run stores it with its
//! resume state). [`MixtureStream::new`] replays each dataset's reading and filters up to
//! its count without decoding images, so a resumed run sees exactly the batches the
//! uninterrupted run would have.
//!
//! # Labels
//! A slot becomes a [`Sample`] with the full image: the box is HaMeR's (its side the
//! 192:256-expanded `scale · 200`, see [`slot_labels`]), keypoints are shifted by half a
//! pixel into this crate's pixel convention (HaMeR's are OpenCV's, centres at integers),
//! 2D keypoints are labels where their confidence (after the filters) is positive, 3D
//! keypoints where every 3D confidence is, and MANO parameters where `has_hand_pose` is.
//! HaMeR's `BETAS_REG` zero-beta targets for hands without a fit, and per-keypoint
//! confidences as loss weights, have no counterpart in [`Sample`] and are not used.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::augment::{make_crop, Perturbation, TrainCrop};
use crate::hamer_tars::{expand_braces, filter_hand, parse_hands, read_shards, Event, FilterConfig, FilterCounts, HandRecord, RawSample, Skip, TarError, NUM_KEYPOINTS};
use crate::loader::{Batch, LoaderConfig, Shard};
use crate::rng::{key, sample_rng, Stream};
use crate::sample::{HandLabels, ManoLabel, Sample};

/// One dataset of HaMeR's released training data.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KnownDataset {
    /// HaMeR's name (`datasets_tar.yaml`).
    pub name: &'static str,
    /// Its folder under `dataset_tars/`.
    pub folder: &'static str,
    /// Its weight in `mix_all`.
    pub weight: f64,
    /// Samples in the release.
    pub samples: u64,
    /// Shards in the release.
    pub shards: usize,
}

/// HaMeR's `mix_all` (weights from `configs_hydra/data/mix_all.yaml`; sizes of the released
/// tars).
pub const MIX_ALL: [KnownDataset; 10] = [
    KnownDataset { name: "FREIHAND-TRAIN", folder: "freihand-train", weight: 0.25, samples: 130_240, shards: 131 },
    KnownDataset { name: "INTERHAND26M-TRAIN", folder: "interhand26m-train", weight: 0.25, samples: 1_424_632, shards: 1_057 },
    KnownDataset { name: "MTC-TRAIN", folder: "mtc-train", weight: 0.1, samples: 363_947, shards: 307 },
    KnownDataset { name: "COCOW-TRAIN", folder: "cocow-train", weight: 0.1, samples: 78_666, shards: 37 },
    KnownDataset { name: "RHD-TRAIN", folder: "rhd-train", weight: 0.05, samples: 61_705, shards: 42 },
    KnownDataset { name: "HALPE-TRAIN", folder: "halpe-train", weight: 0.05, samples: 34_289, shards: 23 },
    KnownDataset { name: "MPIINZSL-TRAIN", folder: "mpiinzsl-train", weight: 0.05, samples: 15_184, shards: 16 },
    KnownDataset { name: "HO3D-TRAIN", folder: "ho3d-train", weight: 0.05, samples: 83_325, shards: 84 },
    KnownDataset { name: "H2O3D-TRAIN", folder: "h2o3d-train", weight: 0.05, samples: 121_996, shards: 61 },
    KnownDataset { name: "DEX-TRAIN", folder: "dex-train", weight: 0.05, samples: 406_888, shards: 407 },
];

/// HaMeR's shuffle buffer (samples, before decoding).
pub const DEFAULT_SHUFFLE_BUFFER: usize = 100;

/// Errors building or reading a mixture.
#[derive(Debug, thiserror::Error)]
pub enum MixtureError {
    /// The mixture's description is wrong (names the field).
    #[error("{0}")]
    Spec(String),
    /// A shard pattern or file.
    #[error(transparent)]
    Tar(#[from] TarError),
    /// A dataset gave no hand in a whole pass over its shards.
    #[error("dataset {name}: no usable hand in a whole pass over its {shards} shards ({skipped} samples skipped{first})")]
    Empty {
        /// The dataset.
        name: String,
        /// Its shard count.
        shards: usize,
        /// Samples skipped so far.
        skipped: u64,
        /// The first skip's reason, when there was one.
        first: String,
    },
}

/// One dataset of a mixture: its name, shards (in file order) and weight.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MixSource {
    /// The dataset's name (reports, stats, the fraction's hash).
    pub name: String,
    /// Its shard files.
    pub shards: Vec<PathBuf>,
    /// Its weight (positive; normalised over the mixture).
    pub weight: f64,
}

/// A training mixture: what is read and how.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mixture {
    /// The datasets.
    pub sources: Vec<MixSource>,
    /// HaMeR's filters.
    pub filters: FilterConfig,
    /// Samples in each dataset's shuffle buffer (0 or 1: no shuffling).
    pub shuffle_buffer: usize,
    /// The fraction of each dataset's samples used, in (0, 1] (see the module docs).
    pub fraction: f64,
}

/// The optional TOML file that replaces the built-in `mix_all` (paths relative to the root):
///
/// ```toml
/// shuffle_buffer = 100                 # optional
/// [datasets.FREIHAND-TRAIN]
/// weight = 0.5
/// [datasets.MY-DATA]
/// weight = 0.5
/// shards = "my-data/{000000..000009}.tar"   # a pattern or a folder; default: the
///                                           # known folder of a mix_all name
/// [filters]                            # optional: HaMeR's low1 + BETAS_REG by default
/// suppress_kp_conf_thresh = 0.3
/// # ... every FilterConfig field
/// ```
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MixFile {
    shuffle_buffer: Option<usize>,
    datasets: std::collections::BTreeMap<String, MixFileDataset>,
    filters: Option<FilterConfig>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MixFileDataset {
    weight: f64,
    shards: Option<String>,
}

/// The `.tar` files of a folder, sorted by name.
fn tars_in(dir: &Path) -> Result<Vec<PathBuf>, MixtureError> {
    let entries = std::fs::read_dir(dir).map_err(|e| MixtureError::Spec(format!("cannot list {}: {e}", dir.display())))?;
    let mut out: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_file() && p.extension().is_some_and(|x| x == "tar")).collect();
    out.sort();
    Ok(out)
}

/// The folder holding the dataset folders: `ROOT/dataset_tars` when it exists (ROOT is
/// HaMeR's unpacked `hamer_training_data/`), else ROOT.
fn tars_root(root: &Path) -> PathBuf {
    let inner = root.join("dataset_tars");
    if inner.is_dir() {
        inner
    } else {
        root.to_path_buf()
    }
}

/// Shards of a `shards` entry: a folder (its `.tar` files) or a brace pattern, relative to
/// `base` unless absolute; every file must exist.
fn resolve_shards(base: &Path, spec: &str, what: &str) -> Result<Vec<PathBuf>, MixtureError> {
    let path = base.join(spec);
    if path.is_dir() {
        let t = tars_in(&path)?;
        if t.is_empty() {
            return Err(MixtureError::Spec(format!("{what}: no .tar files in {}", path.display())));
        }
        return Ok(t);
    }
    let pattern = path.to_string_lossy().into_owned();
    let shards: Vec<PathBuf> = expand_braces(&pattern)?.into_iter().map(PathBuf::from).collect();
    if let Some(missing) = shards.iter().find(|p| !p.is_file()) {
        return Err(MixtureError::Spec(format!("{what}: shard {} does not exist", missing.display())));
    }
    if shards.is_empty() {
        return Err(MixtureError::Spec(format!("{what}: `{spec}` names no shards")));
    }
    Ok(shards)
}

impl Mixture {
    /// HaMeR's `mix_all` over the release unpacked at `root` (HaMeR's
    /// `hamer_training_data/`, or its `dataset_tars/`): every dataset folder must be there
    /// with at least one shard.
    ///
    /// # Errors
    /// [`MixtureError::Spec`] naming each missing folder and what the root holds.
    pub fn mix_all(root: &Path) -> Result<Mixture, MixtureError> {
        let base = tars_root(root);
        let mut sources = Vec::new();
        let mut missing = Vec::new();
        for d in &MIX_ALL {
            let dir = base.join(d.folder);
            match dir.is_dir().then(|| tars_in(&dir)).transpose()? {
                Some(shards) if !shards.is_empty() => sources.push(MixSource { name: d.name.to_string(), shards, weight: d.weight }),
                _ => missing.push(format!("{} ({}/*.tar)", d.name, d.folder)),
            }
        }
        if !missing.is_empty() {
            let mut present: Vec<String> = std::fs::read_dir(&base).map(|r| r.filter_map(|e| e.ok()).filter(|e| e.path().is_dir()).map(|e| e.file_name().to_string_lossy().into_owned()).collect()).unwrap_or_default();
            present.sort();
            return Err(MixtureError::Spec(format!(
                "{}: mix_all needs {} but they are missing (folders there: {}); give a mixture TOML listing the datasets you have",
                base.display(),
                missing.join(", "),
                if present.is_empty() { "none".to_string() } else { present.join(", ") }
            )));
        }
        Ok(Mixture { sources, filters: FilterConfig::low1(), shuffle_buffer: DEFAULT_SHUFFLE_BUFFER, fraction: 1.0 })
    }

    /// The mixture a TOML file describes (see [`MixFile`]'s docs), shards relative to
    /// `root` (or its `dataset_tars/`).
    ///
    /// # Errors
    /// [`MixtureError::Spec`] naming the file and what is wrong.
    pub fn from_toml(root: &Path, text: &str, source_name: &str) -> Result<Mixture, MixtureError> {
        let file: MixFile = toml::from_str(text).map_err(|e| MixtureError::Spec(format!("{source_name}: {e}")))?;
        let base = tars_root(root);
        let mut sources = Vec::new();
        for (name, d) in &file.datasets {
            let what = format!("{source_name}: dataset {name}");
            let spec = match (&d.shards, MIX_ALL.iter().find(|k| k.name == name)) {
                (Some(s), _) => s.clone(),
                (None, Some(k)) => k.folder.to_string(),
                (None, None) => return Err(MixtureError::Spec(format!("{what}: not a mix_all dataset, so it needs `shards`"))),
            };
            sources.push(MixSource { name: name.clone(), shards: resolve_shards(&base, &spec, &what)?, weight: d.weight });
        }
        let m = Mixture { sources, filters: file.filters.unwrap_or(FilterConfig::low1()), shuffle_buffer: file.shuffle_buffer.unwrap_or(DEFAULT_SHUFFLE_BUFFER), fraction: 1.0 };
        m.validate().map_err(|e| MixtureError::Spec(format!("{source_name}: {e}")))?;
        Ok(m)
    }

    /// The mixture a `ROOT[,MIX.toml]` argument names: `ROOT,MIX.toml` is the mixture the
    /// file describes over ROOT ([`Mixture::from_toml`]), a folder holding `dataset_tars/`
    /// or any `mix_all` folder is HaMeR's `mix_all` ([`Mixture::mix_all`]); `None` for
    /// anything else (shard patterns, say).
    ///
    /// # Errors
    /// An unreadable mixture file, or the errors of the two constructors.
    pub fn from_release_arg(arg: &str) -> Result<Option<Mixture>, MixtureError> {
        if let Some((root, file)) = arg.rsplit_once(',').filter(|(_, f)| f.ends_with(".toml")) {
            let text = std::fs::read_to_string(file).map_err(|e| MixtureError::Spec(format!("reading the mixture file {file}: {e}")))?;
            return Mixture::from_toml(Path::new(root), &text, file).map(Some);
        }
        let root = Path::new(arg);
        if root.is_dir() && (root.join("dataset_tars").is_dir() || MIX_ALL.iter().any(|d| root.join(d.folder).is_dir())) {
            return Mixture::mix_all(root).map(Some);
        }
        Ok(None)
    }

    /// One dataset of shards (patterns or folders, `;`-separated), weight 1.
    ///
    /// # Errors
    /// [`MixtureError`] for a bad pattern or a missing shard.
    pub fn single(name: &str, patterns: &str) -> Result<Mixture, MixtureError> {
        let mut shards = Vec::new();
        for p in patterns.split(';').filter(|p| !p.is_empty()) {
            shards.extend(resolve_shards(Path::new(""), p, name)?);
        }
        Ok(Mixture { sources: vec![MixSource { name: name.to_string(), shards, weight: 1.0 }], filters: FilterConfig::low1(), shuffle_buffer: DEFAULT_SHUFFLE_BUFFER, fraction: 1.0 })
    }

    /// Checks the weights, the shards and the fraction.
    ///
    /// # Errors
    /// A message naming the offending dataset or field.
    pub fn validate(&self) -> Result<(), String> {
        if self.sources.is_empty() {
            return Err("the mixture has no datasets".into());
        }
        for s in &self.sources {
            if !(s.weight.is_finite() && s.weight > 0.0) {
                return Err(format!("dataset {}: weight {} is not a positive number", s.name, s.weight));
            }
            if s.shards.is_empty() {
                return Err(format!("dataset {}: no shards", s.name));
            }
        }
        if !(self.fraction > 0.0 && self.fraction <= 1.0) {
            return Err(format!("the data fraction {} is not in (0, 1]", self.fraction));
        }
        Ok(())
    }

    /// The probability of each dataset per draw.
    pub fn probabilities(&self) -> Vec<f64> {
        let total: f64 = self.sources.iter().map(|s| s.weight).sum();
        self.sources.iter().map(|s| s.weight / total).collect()
    }

    /// Shards over all datasets.
    pub fn shard_count(&self) -> usize {
        self.sources.iter().map(|s| s.shards.len()).sum()
    }

    /// A one-line description for reports.
    pub fn describe(&self) -> String {
        let parts: Vec<String> = self.sources.iter().zip(self.probabilities()).map(|(s, p)| format!("{} {:.3} ({} shards)", s.name, p, s.shards.len())).collect();
        format!("{} datasets, {} shards, fraction {}: {}", self.sources.len(), self.shard_count(), self.fraction, parts.join(", "))
    }

    /// What identifies the data a run reads: names, weights, shard file names and sizes,
    /// filters, buffer and fraction (a resumed run must read the same).
    pub fn fingerprint(&self) -> String {
        let mut text = serde_json::to_string(&(&self.filters, self.shuffle_buffer, self.fraction)).expect("plain data");
        for s in &self.sources {
            text.push_str(&format!("\n{} {}", s.name, s.weight));
            for p in &s.shards {
                let len = std::fs::metadata(p).map_or(0, |m| m.len());
                text.push_str(&format!("\n  {} {len}", p.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned())));
            }
        }
        crate::store::sha256_hex(text.as_bytes())
    }
}

/// Where a run is in its mixture: draws made and slots (filtered hands) each dataset gave.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StreamPosition {
    /// Mixture draws made.
    pub draws: u64,
    /// Slots taken from each dataset, in the mixture's order.
    pub slots: Vec<u64>,
}

/// What one dataset's stream has read, filtered and skipped.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SourceStats {
    /// The dataset.
    pub name: String,
    /// Samples read from the shards.
    pub samples_read: u64,
    /// Samples left out by the data fraction.
    pub samples_left_out: u64,
    /// Passes over the shards completed.
    pub passes: u64,
    /// What the filters did.
    pub filters: FilterCounts,
    /// Samples skipped (malformed pickle, truncated shard, image that does not decode).
    pub skipped: u64,
    /// The first skips, with why (at most [`MAX_SKIPS_KEPT`]).
    pub skips: Vec<Skip>,
}

/// Skips kept per dataset in [`SourceStats::skips`] (all are counted).
pub const MAX_SKIPS_KEPT: usize = 100;

impl SourceStats {
    fn skip(&mut self, s: Skip) {
        self.skipped += 1;
        if self.skips.len() < MAX_SKIPS_KEPT {
            self.skips.push(s);
        }
    }
}

/// One hand ready to go into a batch: its dataset, sample and filtered record.
#[derive(Clone, Debug)]
pub struct Slot {
    /// The dataset's index in the mixture.
    pub source: usize,
    /// The shard it came from.
    pub shard: PathBuf,
    /// The sample's key.
    pub key: String,
    /// The hand, after the filters.
    pub hand: HandRecord,
    sample: Arc<RawSample>,
}

/// A uniform number in [0, 1) from a 64-bit key.
fn unit(k: u64) -> f64 {
    (k >> 11) as f64 / (1u64 << 53) as f64
}

/// FNV-1a of a string (the fraction's per-sample hash input).
fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

/// One dataset's endless stream of slots.
struct SourceStream {
    index: usize,
    name: String,
    shard_count: usize,
    seed: u64,
    fraction: f64,
    filters: FilterConfig,
    buffer_size: usize,
    rx: Receiver<Event>,
    reader: Option<JoinHandle<()>>,
    buffer: Vec<(PathBuf, Arc<RawSample>)>,
    rng: StdRng,
    pending: VecDeque<Slot>,
    taken: u64,
    /// Passes ended and samples taken from the buffer since the last slot.
    passes_without_slot: u64,
    popped_since_slot: u64,
    /// Samples kept (by the fraction) in the current and the last pass.
    kept_this_pass: u64,
    kept_last_pass: u64,
    stats: SourceStats,
    error: Option<TarError>,
}

impl SourceStream {
    fn new(index: usize, src: &MixSource, mixture: &Mixture, seed: u64) -> SourceStream {
        let (tx, rx) = sync_channel(4);
        let shards = src.shards.clone();
        let order_seed = key(seed, Stream::Shuffle, 2 * index as u64);
        let reader = std::thread::Builder::new()
            .name(format!("hamer-mix-{index}"))
            .spawn(move || {
                for pass in 0u64.. {
                    let mut order = shards.clone();
                    order.shuffle(&mut sample_rng(order_seed, Stream::Shuffle, pass));
                    read_shards(order, &tx);
                    if tx.send(Event::EpochEnd).is_err() {
                        return;
                    }
                }
            })
            .expect("spawning a thread only fails when the OS is out of resources");
        SourceStream {
            index,
            name: src.name.clone(),
            shard_count: src.shards.len(),
            seed,
            fraction: mixture.fraction,
            filters: mixture.filters.clone(),
            buffer_size: mixture.shuffle_buffer.max(1),
            rx,
            reader: Some(reader),
            buffer: Vec::new(),
            rng: sample_rng(seed, Stream::Shuffle, 2 * index as u64 + 1),
            pending: VecDeque::new(),
            taken: 0,
            passes_without_slot: 0,
            popped_since_slot: 0,
            kept_this_pass: 0,
            kept_last_pass: 0,
            stats: SourceStats { name: src.name.clone(), ..SourceStats::default() },
            error: None,
        }
    }

    fn keeps(&self, key_: &str) -> bool {
        self.fraction >= 1.0 || unit(key(self.seed, Stream::Subset, fnv1a(&format!("{}/{key_}", self.name)))) < self.fraction
    }

    /// The next raw sample out of the shuffle buffer.
    fn next_sample(&mut self) -> Result<(PathBuf, Arc<RawSample>), MixtureError> {
        loop {
            if self.buffer.len() >= self.buffer_size {
                let k = self.rng.random_range(0..self.buffer.len());
                self.popped_since_slot += 1;
                return Ok(self.buffer.swap_remove(k));
            }
            if let Some(e) = self.error.take() {
                return Err(e.into());
            }
            match self.rx.recv() {
                Ok(Event::Sample(shard, raw)) => {
                    self.stats.samples_read += 1;
                    if self.keeps(&raw.key) {
                        self.kept_this_pass += 1;
                        self.buffer.push((shard, Arc::new(raw)));
                    } else {
                        self.stats.samples_left_out += 1;
                    }
                }
                Ok(Event::Skip(s)) => self.stats.skip(s),
                Ok(Event::EpochEnd) => {
                    self.stats.passes += 1;
                    self.passes_without_slot += 1;
                    self.kept_last_pass = std::mem::take(&mut self.kept_this_pass);
                    // Two passes without a slot, and every sample of a pass tried (or none
                    // kept): the dataset gives nothing.
                    let tried_a_pass = self.popped_since_slot >= self.kept_last_pass.max(1);
                    if self.passes_without_slot >= 2 && self.pending.is_empty() && (self.buffer.is_empty() || tried_a_pass) {
                        let first = self.stats.skips.first().map_or(String::new(), |s| format!("; first: {}: {}", s.key, s.reason));
                        return Err(MixtureError::Empty { name: self.name.clone(), shards: self.shard_count, skipped: self.stats.skipped, first });
                    }
                    // A dataset smaller than the buffer: after two passes without a slot,
                    // take one from the buffer rather than wait for it to fill.
                    if !self.buffer.is_empty() && self.passes_without_slot >= 2 {
                        let k = self.rng.random_range(0..self.buffer.len());
                        self.popped_since_slot += 1;
                        return Ok(self.buffer.swap_remove(k));
                    }
                }
                Ok(Event::Error(e)) => self.error = Some(e),
                Err(_) => return Err(MixtureError::Spec(format!("dataset {}: the shard reader stopped", self.name))),
            }
        }
    }

    /// The next slot.
    fn next_slot(&mut self) -> Result<Slot, MixtureError> {
        while self.pending.is_empty() {
            let (shard, raw) = self.next_sample()?;
            let hands = match raw.members.get("data.pyd") {
                None => Err("no data.pyd member".to_string()),
                Some(bytes) => parse_hands(bytes),
            };
            let hands = match hands {
                Ok(h) => h,
                Err(reason) => {
                    self.stats.skip(Skip { shard, key: raw.key.clone(), reason });
                    continue;
                }
            };
            if raw.image().is_none() {
                self.stats.skip(Skip { shard, key: raw.key.clone(), reason: "no jpg, jpeg or png member".into() });
                continue;
            }
            for h in hands {
                if let Some(h) = filter_hand(h, &self.filters, &mut self.stats.filters) {
                    self.pending.push_back(Slot { source: self.index, shard: shard.clone(), key: raw.key.clone(), hand: h, sample: raw.clone() });
                }
            }
            if !self.pending.is_empty() {
                self.passes_without_slot = 0;
                self.popped_since_slot = 0;
            }
        }
        self.taken += 1;
        Ok(self.pending.pop_front().expect("not empty"))
    }
}

impl Drop for SourceStream {
    fn drop(&mut self) {
        // Closing the channel unblocks the reader, which then returns.
        let (_, rx) = sync_channel(1);
        drop(std::mem::replace(&mut self.rx, rx));
        if let Some(h) = self.reader.take() {
            let _ = h.join();
        }
    }
}

/// The mixture's stream of slots for one run (one seed).
pub struct MixtureStream {
    sources: Vec<SourceStream>,
    cumulative: Vec<f64>,
    seed: u64,
    draws: u64,
}

impl std::fmt::Debug for MixtureStream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MixtureStream").field("draws", &self.draws).finish_non_exhaustive()
    }
}

impl MixtureStream {
    /// The stream of `mixture` for `seed`, at `position` (the start for a default one):
    /// each dataset is replayed up to its slot count without decoding images.
    ///
    /// # Errors
    /// An invalid mixture, a position of another mixture, or a dataset that cannot be read
    /// that far.
    pub fn new(mixture: &Mixture, seed: u64, position: &StreamPosition) -> Result<MixtureStream, MixtureError> {
        mixture.validate().map_err(MixtureError::Spec)?;
        if !position.slots.is_empty() && position.slots.len() != mixture.sources.len() {
            return Err(MixtureError::Spec(format!("the stream position has {} datasets, the mixture {}", position.slots.len(), mixture.sources.len())));
        }
        let mut cumulative = Vec::with_capacity(mixture.sources.len());
        let mut acc = 0.0;
        for p in mixture.probabilities() {
            acc += p;
            cumulative.push(acc);
        }
        let mut sources: Vec<SourceStream> = mixture.sources.iter().enumerate().map(|(i, s)| SourceStream::new(i, s, mixture, seed)).collect();
        for (s, &target) in sources.iter_mut().zip(&position.slots) {
            while s.taken < target {
                s.next_slot()?;
            }
        }
        Ok(MixtureStream { sources, cumulative, seed, draws: position.draws })
    }

    /// The dataset draw `d` takes from.
    pub fn choice(&self, d: u64) -> usize {
        let u = unit(key(self.seed, Stream::Mixture, d));
        self.cumulative.iter().position(|&c| u < c).unwrap_or(self.cumulative.len() - 1)
    }

    /// The next draw's slot.
    ///
    /// # Errors
    /// A dataset that cannot give a hand ([`MixtureError::Empty`]) or a shard error.
    pub fn next_slot(&mut self) -> Result<Slot, MixtureError> {
        let i = self.choice(self.draws);
        self.draws += 1;
        self.sources[i].next_slot()
    }

    /// Where the stream is.
    pub fn position(&self) -> StreamPosition {
        StreamPosition { draws: self.draws, slots: self.sources.iter().map(|s| s.taken).collect() }
    }

    /// What each dataset's stream has read, filtered and skipped so far.
    pub fn stats(&self) -> Vec<SourceStats> {
        self.sources.iter().map(|s| s.stats.clone()).collect()
    }

    fn skip_image(&mut self, slot: &Slot, reason: String) {
        self.sources[slot.source].stats.skip(Skip { shard: slot.shard.clone(), key: slot.key.clone(), reason });
    }
}

/// The labels of a slot's hand as a [`Sample`]'s, for crops padded by `rescale_factor`
/// (the box is `scale · 200 / rescale_factor` per side, so that [`make_crop`]'s box, which
/// multiplies by the rescale factor and expands to 192:256, is HaMeR's).
pub fn slot_labels(name: &str, h: &HandRecord, rescale_factor: f32) -> HandLabels {
    let half = [h.scale[0] * 200.0 / rescale_factor / 2.0, h.scale[1] * 200.0 / rescale_factor / 2.0];
    let c = [h.center[0] + 0.5, h.center[1] + 0.5];
    let keypoints_2d = std::array::from_fn(|k| [h.keypoints_2d[k][0] + 0.5, h.keypoints_2d[k][1] + 0.5]);
    let valid = std::array::from_fn(|k| h.keypoints_2d[k][2] > 0.0);
    let keypoints_3d = h.keypoints_3d.iter().all(|k| k[3] > 0.0).then(|| std::array::from_fn(|k| [h.keypoints_3d[k][0], h.keypoints_3d[k][1], h.keypoints_3d[k][2]]));
    let mano = (h.has_hand_pose > 0.0).then(|| ManoLabel { global_orient: [h.hand_pose[0], h.hand_pose[1], h.hand_pose[2]], hand_pose: h.hand_pose[3..].to_vec(), betas: h.betas.to_vec() });
    HandLabels {
        domain: name.to_string(),
        right: h.right > 0.5,
        bbox: [c[0] - half[0], c[1] - half[1], c[0] + half[0], c[1] + half[1]],
        keypoints_2d,
        valid,
        occluded: [false; NUM_KEYPOINTS],
        keypoints_3d,
        vertices: None,
        mano,
        intrinsics: None,
    }
}

/// A slot's decoded sample (the image as PIL's `convert("RGB")`).
///
/// # Errors
/// The reason the image does not decode.
pub fn slot_sample(mixture: &Mixture, slot: &Slot, rescale_factor: f32) -> Result<Sample, String> {
    let bytes = slot.sample.image().ok_or("no jpg, jpeg or png member")?;
    let image = image::load_from_memory(bytes).map_err(|e| format!("image: {e}"))?.to_rgb8();
    Ok(Sample { image, labels: slot_labels(&mixture.sources[slot.source].name, &slot.hand, rescale_factor) })
}

/// Makes the batch of `step` from the stream: `batch_size` draws, of which `shard`'s part
/// ([`Shard::positions`]) is decoded and cropped in parallel, each crop's augmentation keyed by
/// `(seed, step · batch_size + j)` with `j` its position in the whole batch, as
/// [`crate::loader::make_batch_shard`] does. Every process of a data-parallel run draws the
/// whole batch (reading pickles only for the others' parts), so their streams stay in step
/// without talking to each other. A draw whose image does not decode is skipped (counted)
/// and its position takes the next position of the same part whose image did decode (with
/// its own augmentation), so a batch never draws more than `batch_size` hands.
///
/// # Errors
/// As [`MixtureStream::next_slot`]; no image of the part decodes.
pub fn stream_batch(stream: &mut MixtureStream, mixture: &Mixture, cfg: &LoaderConfig, step: usize, shard: Shard) -> Result<Batch, MixtureError> {
    let mut slots = Vec::with_capacity(cfg.batch_size);
    for _ in 0..cfg.batch_size {
        slots.push(stream.next_slot()?);
    }
    let positions: Vec<usize> = shard.positions(cfg.batch_size).collect();
    let decoded: Vec<Result<Sample, String>> = positions.par_iter().map(|&j| slot_sample(mixture, &slots[j], cfg.rescale_factor)).collect();
    let good: Vec<usize> = (0..positions.len()).filter(|&i| decoded[i].is_ok()).collect();
    for (i, d) in decoded.iter().enumerate() {
        if let Err(reason) = d {
            stream.skip_image(&slots[positions[i]], reason.clone());
        }
    }
    if good.is_empty() && !positions.is_empty() {
        return Err(MixtureError::Spec(format!("step {step}: no image of the batch's {} draws decodes", positions.len())));
    }
    // The sample each position crops: its own, or the next one of the part that decoded.
    let source = |i: usize| -> usize { if decoded[i].is_ok() { i } else { good.iter().copied().find(|&g| g > i).unwrap_or(good[0]) } };
    let crops: Vec<TrainCrop> = (0..positions.len())
        .into_par_iter()
        .map(|i| {
            let j = positions[i];
            let sample = decoded[source(i)].as_ref().expect("a decoded source");
            let mut rng = sample_rng(cfg.seed, Stream::Augment, (step * cfg.batch_size + j) as u64);
            let p = Perturbation::draw(&cfg.augment, &mut rng);
            make_crop(sample, cfg.rescale_factor, cfg.crop_size, &p)
        })
        .collect();
    Ok(Batch::from_crops(step, &crops))
}

/// A batch and the stream's position after it.
pub type StreamBatch = (Batch, StreamPosition);

/// A background producer of the stream's batches `start..end`, a few steps ahead, with the
/// streams' stats shared.
pub struct StreamLoader {
    rx: Receiver<Result<StreamBatch, String>>,
    handle: Option<JoinHandle<()>>,
    /// What the datasets' streams have done so far (updated after every batch).
    pub stats: Arc<Mutex<Vec<SourceStats>>>,
}

impl std::fmt::Debug for StreamLoader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StreamLoader").finish_non_exhaustive()
    }
}

impl StreamLoader {
    /// Starts at `position` (the one recorded after batch `start - 1`), making `shard`'s part
    /// of each batch ([`stream_batch`]).
    pub fn spawn(mixture: Arc<Mixture>, cfg: LoaderConfig, position: StreamPosition, start: usize, end: usize, prefetch: usize, shard: Shard) -> StreamLoader {
        let (tx, rx) = sync_channel(prefetch.max(1));
        let stats = Arc::new(Mutex::new(Vec::new()));
        let shared = stats.clone();
        let handle = std::thread::Builder::new()
            .name("hamer-mix-loader".into())
            .spawn(move || {
                let mut stream = match MixtureStream::new(&mixture, cfg.seed, &position) {
                    Ok(s) => s,
                    Err(e) => {
                        let _ = tx.send(Err(e.to_string()));
                        return;
                    }
                };
                for step in start..end {
                    let made = stream_batch(&mut stream, &mixture, &cfg, step, shard).map(|b| (b, stream.position())).map_err(|e| e.to_string());
                    if let Ok(mut s) = shared.lock() {
                        *s = stream.stats();
                    }
                    let failed = made.is_err();
                    if tx.send(made).is_err() || failed {
                        break;
                    }
                }
            })
            .expect("spawning a thread only fails when the OS is out of resources");
        StreamLoader { rx, handle: Some(handle), stats }
    }

    /// The next batch (or why there is none), `None` once the range is exhausted.
    pub fn next_batch(&mut self) -> Option<Result<StreamBatch, String>> {
        self.rx.recv().ok()
    }
}

impl Drop for StreamLoader {
    fn drop(&mut self) {
        let (_, rx) = sync_channel(1);
        drop(std::mem::replace(&mut self.rx, rx));
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// The labels of the stream's first `n` draws (images not decoded; `Sample::image` is
/// empty): what a run's mean parameters are computed from.
///
/// # Errors
/// As [`MixtureStream::next_slot`].
pub fn first_labels(mixture: &Mixture, seed: u64, n: usize, rescale_factor: f32) -> Result<Vec<Sample>, MixtureError> {
    let mut stream = MixtureStream::new(mixture, seed, &StreamPosition::default())?;
    (0..n)
        .map(|_| {
            let s = stream.next_slot()?;
            Ok(Sample { image: image::RgbImage::new(0, 0), labels: slot_labels(&mixture.sources[s.source].name, &s.hand, rescale_factor) })
        })
        .collect()
}
