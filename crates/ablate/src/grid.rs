//! Runs the grid: datasets (generated once, re-used by config hash), the four
//! cells (cached by config hash; `--resume` skips finished cells and continues
//! interrupted ones from their last checkpoint), the mean-pose baseline, and
//! the report files and figure sheets.
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use data::sample::Sample;
use data::store;
use data::synth::{Domain, DomainShare, HandModels, SynthConfig};
use hamer::evaluate::{evaluate, mean_pose_model, EvalOptions};
use hamer::model::{BackboneSpec, Hamer};
use hamer::train::{BackboneInit, RunDir, RunOptions, Subset, TrainConfig, TrainData, TrainSummary, Trainer};
use serde::{Deserialize, Serialize};
use tch::Device;

use crate::hits;
use metrics::bootstrap::{self, Hits};
use crate::curves::{self, Curves};
use crate::preset::Preset;
pub use crate::preset::Family;
use crate::report::{CellResult, Comparison, DomainPck, GridReport, PretrainResult, Studio3d};

/// The four rows of the paper's Table 5.
pub const ROWS: [(&str, Family, Scale); 4] = [
    ("Base design", Family::Resnet, Scale::Small),
    ("+ large data", Family::Resnet, Scale::Large),
    ("+ large model", Family::Vit, Scale::Small),
    ("HaMeR", Family::Vit, Scale::Large),
];

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scale {
    Small,
    Large,
}

/// Options of one `cargo xtask ablate` call.
#[derive(Clone, Debug)]
pub struct Options {
    pub preset: Preset,
    pub out: PathBuf,
    pub resume: bool,
    pub device: Device,
    pub progress: bool,
    pub commit: Option<String>,
    /// What `--preset` was given (a name or a file), passed on to the cells' processes.
    pub preset_source: String,
    /// Set by another thread: the training in progress writes a resume checkpoint and stops.
    pub stop: Option<Arc<std::sync::atomic::AtomicBool>>,
    /// HaMeR's released training data (`--data`), in place of the synthetic training set.
    pub real: Option<RealData>,
    /// Seeds per cell (`--seeds`): seed index `s` trains with the preset's seed + `s`.
    pub seeds: usize,
    /// Devices the cells' processes are placed on, one cell per device at a time
    /// (`--devices`); empty: `device`, with the preset's `cell_processes`.
    pub devices: Vec<Device>,
}

/// Where a cell of seed index `seed` is, and what it is called: seed 0 keeps the names a
/// one-seed grid has always used (its cached cells are re-used).
fn cell_slug(k: usize, seed: usize) -> String {
    match seed {
        0 => slug(ROWS[k].0),
        s => format!("{}_seed{s}", slug(ROWS[k].0)),
    }
}

/// `cell 2/4 + large data` (and ` seed S` for seed indices above 0).
fn cell_label(k: usize, seed: usize) -> String {
    match seed {
        0 => format!("cell {}/4 {}", k + 1, ROWS[k].0),
        s => format!("cell {}/4 {} seed {s}", k + 1, ROWS[k].0),
    }
}

/// The paper's own training data for the cells (`ablate --data ROOT[,MIX.toml]`): HaMeR's
/// `mix_all` streamed from its released shards (or the mixture a TOML file describes), the
/// data-scale switch a per-dataset sample fraction, the backbones starting from the given
/// weights (the paper's: ViTPose-H converted by `cargo xtask convert-vitpose`, ImageNet
/// ResNet-50) instead of the synthetic pretraining stage.
#[derive(Clone, Debug)]
pub struct RealData {
    /// The `--data` argument (passed on to the cells' processes).
    pub spec: String,
    /// Its mixture, fraction 1.
    pub mixture: data::mixture::Mixture,
    /// Each family's starting weights (`None`: trained from scratch, said in the log).
    pub inits: crate::preset::Families<Option<BackboneInit>>,
}

impl RealData {
    /// Reads `--data ROOT[,MIX.toml]` (ROOT: `hamer_training_data/` or its `dataset_tars/`).
    ///
    /// # Errors
    /// A release or mixture file that cannot be read (naming what is missing).
    pub fn new(spec: &str, vit: Option<PathBuf>, resnet: Option<PathBuf>) -> Result<Self> {
        // Not a release or a mixture file: mix_all's error names what is missing.
        let mixture = match data::mixture::Mixture::from_release_arg(spec)? {
            Some(m) => m,
            None => data::mixture::Mixture::mix_all(Path::new(spec))?,
        };
        for path in vit.iter().chain(&resnet) {
            anyhow::ensure!(path.is_file(), "backbone weights {} do not exist", path.display());
        }
        Ok(Self { spec: spec.to_string(), mixture, inits: crate::preset::Families { resnet: resnet.map(BackboneInit::File), vit: vit.map(BackboneInit::File) } })
    }
}

/// What a finished stage (pretraining run or cell) leaves in its `results.json`:
/// the hash of the configuration it ran and what it reports.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Record<T> {
    config_hash: String,
    #[serde(flatten)]
    body: T,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct PretrainBody {
    result: PretrainResult,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct CellBody {
    result: CellResult,
    curves: Curves,
    /// Per test image of each wild domain, the keypoints within each PCK threshold (for
    /// the bootstrap comparisons).
    #[serde(default)]
    hits: Vec<Hits>,
    /// The hash of the test sets `result` and `hits` were measured on.
    #[serde(default)]
    tests: String,
}

/// A stage's run folder, `OUT/cells/<name>-<hash prefix>`.
struct Stage<T> {
    dir: PathBuf,
    run: RunDir,
    record_path: PathBuf,
    /// The record of a finished run of this configuration, when `--resume` may re-use it.
    finished: Option<T>,
    /// `--resume` and a resume checkpoint is there.
    resuming: bool,
}

impl<T: serde::de::DeserializeOwned + Serialize> Stage<T> {
    /// Looks up the stage's folder; without `--resume` an earlier run there is cleared.
    fn open(opts: &Options, name: &str, hash: &str) -> Result<Self> {
        let dir = opts.out.join("cells").join(format!("{name}-{}", &hash[..12]));
        let record_path = dir.join("results.json");
        let run = RunDir::new(&dir);
        let finished = if opts.resume {
            read_record(&record_path, hash)
        } else {
            if dir.exists() {
                std::fs::remove_dir_all(&dir).with_context(|| format!("clearing {}", dir.display()))?;
            }
            None
        };
        let resuming = opts.resume && run.last().exists();
        Ok(Self { dir, run, record_path, finished, resuming })
    }

    /// The record of a finished run of the configuration `hash`, read now (after a child
    /// process has run the stage).
    fn finished_now(&self, hash: &str) -> Option<T> {
        read_record(&self.record_path, hash)
    }

    /// Records a finished run of the configuration `hash`.
    fn finish(&self, hash: String, body: T) -> Result<()> {
        write_atomic(&self.record_path, &serde_json::to_string_pretty(&Record { config_hash: hash, body })?)
    }
}

/// The body of the record at `path` when it is readable and made for `hash`.
fn read_record<T: serde::de::DeserializeOwned>(path: &Path, hash: &str) -> Option<T> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str::<Record<T>>(&text).ok().filter(|r| r.config_hash == hash).map(|r| r.body)
}

fn slug(row: &str) -> String {
    row.chars().filter_map(|c| if c.is_ascii_alphanumeric() { Some(c.to_ascii_lowercase()) } else if c == ' ' { Some('_') } else { None }).collect::<String>().trim_matches('_').to_string()
}

fn say(msg: impl AsRef<str>) {
    eprintln!("[ablate] {}", msg.as_ref());
}

/// Generates (or re-uses) one synthetic dataset under `root`.
fn dataset(root: &Path, name: &str, cfg: &SynthConfig) -> Result<Vec<Sample>> {
    let hash = store::config_hash(cfg)?;
    let dir = root.join(format!("{name}-{}", &hash[..12]));
    let made = store::generate_or_reuse(&dir, cfg, HandModels::builtin()?)?;
    let n = made.index.count;
    if made.reused {
        say(format!("data {name}: re-using {n} samples in {}", dir.display()));
    } else {
        let dt = made.seconds;
        say(format!("data {name}: generated {n} samples in {dt:.1} s ({:.0} samples/s)", n as f64 / dt.max(1e-9)));
    }
    Ok(store::read_all(&dir, &made.index)?)
}

/// The evaluation of one model on every test domain, as a report row, with its
/// per-image hits on the wild domains.
fn score(model: &Hamer, row: &str, backbone: &str, fraction: f64, tests: &[(Domain, Vec<Sample>)], opts: &EvalOptions) -> Result<(Vec<DomainPck>, Studio3d, Vec<Hits>)> {
    let mut wild = Vec::new();
    let mut hits = Vec::new();
    let mut studio = Studio3d { pa_mpjpe_mm: None, pa_mpvpe_mm: None, f5: None, f15: None };
    for (domain, samples) in tests {
        let what = || format!("evaluating {row} ({backbone}, fraction {fraction}) on {}", domain.name());
        let e = evaluate(model, samples, opts).with_context(what)?;
        let r = e.report;
        if *domain == Domain::Studio {
            studio = Studio3d { pa_mpjpe_mm: r.freihand.pa_mpjpe_mm, pa_mpvpe_mm: r.freihand.pa_mpvpe_mm, f5: r.freihand.f5_aligned, f15: r.freihand.f15_aligned };
        } else {
            let p = |t: &metrics::report::PckAtThresholds| [t.thr_0_05, t.thr_0_1, t.thr_0_15];
            wild.push(DomainPck { domain: domain.name().to_string(), all: p(&r.pck.all), visible: p(&r.pck.visible), occluded: p(&r.pck.occluded) });
            hits.push(hits::hits(domain.name(), samples, &e.predictions).with_context(what)?);
        }
    }
    Ok((wild, studio, hits))
}

fn backbone_name(spec: &BackboneSpec) -> String {
    match spec {
        BackboneSpec::Preset(p) => serde_json::to_string(p).unwrap_or_default().trim_matches('"').to_string(),
        BackboneSpec::Vit(c) => format!("vit_d{}_w{}{}", c.depth, c.embed_dim, if c.hybrid.is_some() { "_hybrid" } else { "" }),
        BackboneSpec::Resnet(c) => format!("resnet{:?}_w{}", c.layers, c.width).replace([' ', '[', ']'], "").replace(',', "-"),
    }
}

fn write_atomic(path: &Path, text: &str) -> Result<()> {
    Ok(outfile::write(path, text)?)
}

/// The validation set (PCK curves): the wild domains in equal shares.
fn val_set(p: &Preset, data_root: &Path) -> Result<Vec<Sample>> {
    let mut val_cfg = SynthConfig { spp: p.spp, ..SynthConfig::single(Domain::ThirdPerson, p.seed + 1000, p.val_count, p.image_size()) };
    val_cfg.mixture = Domain::WILD.iter().map(|&domain| DomainShare { domain, weight: 1.0 }).collect();
    dataset(data_root, "val", &val_cfg)
}

/// The preset's backbone of a family.
fn backbone_of(p: &Preset, family: Family) -> &BackboneSpec {
    &p.cells.get(family).model.backbone
}

/// What the cells' backbones start from.
struct Pretrained {
    results: Vec<PretrainResult>,
    /// Per family, the weights whose `backbone.*` the cells copy.
    weights: Vec<(Family, BackboneInit)>,
    /// Families whose pretraining run was re-used by `--resume`.
    reused: Vec<String>,
}

/// The JSON record beside a shipped weights file.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ShippedRecord {
    /// The preset whose `[pretrain]` stage made the weights.
    pub preset: String,
    /// The workspace commit that made them.
    pub commit: Option<String>,
    pub pretrain_set: SynthConfig,
    pub result: PretrainResult,
}

const FAMILIES: [Family; 2] = Family::ALL;

/// The preset's shipped weights and their records (ResNet, ViT), checked: both
/// there (embedded in the library, or files with a JSON record beside them), the record
/// readable and made for the preset's backbone.
fn shipped_records(p: &Preset) -> Result<Vec<(BackboneInit, ShippedRecord)>> {
    let mut out = Vec::new();
    for family in FAMILIES {
        let Some(init) = p.shipped_weights(family) else { return Ok(Vec::new()) };
        let name = family.name();
        let backbone = backbone_of(p, family);
        let (text, source) = match init {
            BackboneInit::Shipped(shipped) => {
                let text = hamer::train::shipped::record(shipped).with_context(|| format!("preset {}: {name} weights {init}: no such shipped backbone (expected one of {:?})", p.name, hamer::train::shipped::NAMES))?;
                (text.to_string(), init.to_string())
            }
            BackboneInit::File(path) => {
                let record_path = path.with_extension("json");
                let missing = |what: &Path| {
                    anyhow::anyhow!(
                        "preset {}: the shipped {name} backbone's {} is missing; remake it with `cargo xtask ablate --preset {} --pretrain-only` (then copy OUT/pretrained/) or drop [pretrain.weights]",
                        p.name,
                        what.display(),
                        p.name
                    )
                };
                if !path.is_file() {
                    return Err(missing(path));
                }
                let text = std::fs::read_to_string(&record_path).map_err(|_| missing(&record_path))?;
                (text, record_path.display().to_string())
            }
        };
        let record: ShippedRecord = serde_json::from_str(&text).with_context(|| format!("reading the record of {source}"))?;
        if record.result.backbone != backbone_name(backbone) {
            anyhow::bail!("{init} was made for backbone {}, preset {} has {}", record.result.backbone, p.name, backbone_name(backbone));
        }
        out.push((init.clone(), record));
    }
    Ok(out)
}

/// The cells' starting weights when the preset ships them (`shipped`, from [`shipped_records`]).
fn from_shipped(shipped: Vec<(BackboneInit, ShippedRecord)>) -> Pretrained {
    let mut out = Pretrained { results: Vec::new(), weights: Vec::new(), reused: Vec::new() };
    for (family, (init, record)) in FAMILIES.into_iter().zip(shipped) {
        let name = family.name();
        say(format!(
            "pretraining {name}: shipped weights {init} ({} steps on {} samples at commit {}, 2D PCK@0.1 {})",
            record.result.steps,
            record.result.samples,
            record.commit.as_deref().unwrap_or("?"),
            pct_text(record.result.val_pck_0_1)
        ));
        out.results.push(PretrainResult { shipped: Some(init.to_string()), ..record.result });
        out.weights.push((family, init));
    }
    out
}

/// The starting weights of each family's backbone: the `shipped` files and records
/// ([`shipped_records`]) when there are any, else one 2D keypoint pretraining run per
/// family (cached like the cells; only family `only` when given); nothing without `[pretrain]`.
fn pretraining(opts: &Options, hands: &HandModels, data_root: &Path, val: &[Sample], shipped: Vec<(BackboneInit, ShippedRecord)>, only: Option<Family>) -> Result<Pretrained> {
    let p = &opts.preset;
    let mut out = Pretrained { results: Vec::new(), weights: Vec::new(), reused: Vec::new() };
    let Some(pre_cfg) = p.pretrain_set() else { return Ok(out) };
    if !shipped.is_empty() {
        return Ok(from_shipped(shipped));
    }
    let pre_set = Arc::new(dataset(data_root, "pretrain", &pre_cfg)?);
    for family in FAMILIES.into_iter().filter(|f| only.is_none_or(|o| o == *f)) {
        let name = family.name();
        let backbone = backbone_of(p, family);
        let cfg = p.pretrain.as_ref().expect("pretrain section present").configs.get(family).clone();
        let hash = match p.cpu_isa {
            None => store::config_hash(&(&cfg, &pre_cfg))?,
            Some(pin) => store::config_hash(&(&cfg, &pre_cfg, pin.to_string()))?,
        };
        let stage = Stage::<PretrainBody>::open(opts, &format!("pretrain_{name}"), &hash)?;
        let result = match &stage.finished {
            Some(body) if stage.run.model().exists() => {
                say(format!("pretraining {name}: finished earlier, re-using {}", stage.dir.display()));
                out.reused.push(name.to_string());
                body.result.clone()
            }
            _ => {
                say(format!("pretraining {name}: {} on 2D keypoints of {} samples, {} steps{}", backbone_name(backbone), pre_set.len(), cfg.schedule.steps, if stage.resuming { " (resuming)" } else { "" }));
                let t0 = Instant::now();
                let data = TrainData::all(pre_set.clone());
                let summary = train_run(opts, cfg, hands, data, &stage.run, val, None).with_context(|| format!("pretraining {name}"))?;
                let result = PretrainResult {
                    backbone: backbone_name(backbone),
                    samples: summary.train_samples,
                    steps: summary.steps,
                    wall_clock_s: t0.elapsed().as_secs_f64(),
                    resumed_from: summary.resumed_from,
                    first_loss: summary.first_loss,
                    last_loss: summary.last_loss,
                    val_pck_0_1: summary.val_curve.last().map(|v| v.1),
                    shipped: None,
                };
                stage.finish(hash, PretrainBody { result: result.clone() })?;
                say(format!("pretraining {name}: done in {:.1} s, 2D PCK@0.1 of its heatmap head {}", result.wall_clock_s, pct_text(result.val_pck_0_1)));
                result
            }
        };
        out.results.push(result);
        out.weights.push((family, BackboneInit::File(stage.run.model())));
    }
    Ok(out)
}

fn pct_text(v: Option<f64>) -> String {
    v.map_or("–".into(), |v| format!("{:.1} %", 100.0 * v))
}

/// `--pretrain-only`: runs the preset's pretraining stage (ignoring shipped weights)
/// and writes each family's `backbone.*` tensors and its [`ShippedRecord`] to
/// `OUT/pretrained/<family>.{safetensors,json}`, ready to ship as `[pretrain.weights]`;
/// `only`: just that family (to remake one backbone).
pub fn pretrain_only(opts: &Options, only: Option<Family>) -> Result<Vec<PathBuf>> {
    let p = &opts.preset;
    anyhow::ensure!(p.pretrain.is_some(), "preset {} has no [pretrain] section", p.name);
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let hands = HandModels::builtin()?;
    let data_root = opts.out.join("data");
    let val = val_set(p, &data_root)?;
    let pre = pretraining(opts, &hands, &data_root, &val, Vec::new(), only)?;
    let dir = opts.out.join("pretrained");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut written = Vec::new();
    for ((family, init), result) in pre.weights.iter().zip(&pre.results) {
        let name = family.name();
        // The stage ran here (no shipped weights were passed), so its weights are its run's file.
        let BackboneInit::File(checkpoint) = init else { anyhow::bail!("pretraining {name} made no checkpoint file") };
        let tensors = tch::Tensor::read_safetensors(checkpoint).with_context(|| format!("reading {}", checkpoint.display()))?;
        let backbone: Vec<(String, tch::Tensor)> = tensors.into_iter().filter(|(k, _)| k.starts_with("backbone.")).collect();
        anyhow::ensure!(!backbone.is_empty(), "{} holds no backbone.* tensors", checkpoint.display());
        let path = dir.join(format!("{name}.safetensors"));
        outfile::write_with_path(&path, |tmp| tch::Tensor::write_safetensors(&backbone, tmp).map_err(std::io::Error::other))?;
        let record = ShippedRecord { preset: p.name.clone(), commit: opts.commit.clone(), pretrain_set: p.pretrain_set().expect("pretrain section"), result: result.clone() };
        write_atomic(&path.with_extension("json"), &serde_json::to_string_pretty(&record)?)?;
        say(format!("wrote {} and its record", path.display()));
        written.push(path);
    }
    Ok(written)
}

/// The evaluation options of every cell and of the baseline.
fn eval_options() -> EvalOptions {
    EvalOptions { batch_size: 32, rescale_factor: 2.0 }
}

/// What the cells need: the datasets and their backbones' starting weights.
struct Inputs {
    hands: HandModels,
    train_set: Arc<Vec<Sample>>,
    val: Vec<Sample>,
    tests: Vec<(Domain, Vec<Sample>)>,
    /// The hash of the test sets' configs (what a cell's scores were measured on).
    tests_hash: String,
    pre: Pretrained,
}

/// Generates (or re-uses) the datasets (the training mixture, a validation set over
/// the wild domains, one test set per domain) and runs (or re-uses) the pretraining.
fn inputs(opts: &Options, shipped: Vec<(BackboneInit, ShippedRecord)>) -> Result<Inputs> {
    let p = &opts.preset;
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let hands = HandModels::builtin()?;
    let data_root = opts.out.join("data");
    // With HaMeR's data the cells stream it; the baseline's mean parameters come from the
    // labels of its first draws, as a streamed cell's head does.
    let train_set = match &opts.real {
        Some(real) => Arc::new(data::mixture::first_labels(&real.mixture, p.seed, hamer::train::subset::MEAN_PARAM_DRAWS, p.cells.resnet.rescale_factor)?),
        None => {
            let train_cfg = SynthConfig { spp: p.spp, ..SynthConfig::training(p.seed, p.train_count, p.image_size()) };
            Arc::new(dataset(&data_root, "train", &train_cfg)?)
        }
    };
    let val = val_set(p, &data_root)?;
    let mut tests = Vec::new();
    let mut test_cfgs = Vec::new();
    for (i, domain) in Domain::ALL.into_iter().enumerate() {
        let cfg = SynthConfig { spp: p.spp, ..SynthConfig::single(domain, p.seed + 2000 + i as u64, p.test_count, p.image_size()) };
        tests.push((domain, dataset(&data_root, &format!("test-{}", domain.name()), &cfg)?));
        test_cfgs.push(cfg);
    }
    let tests_hash = store::config_hash(&test_cfgs)?;
    let pre = match &opts.real {
        Some(real) => {
            let mut pre = Pretrained { results: Vec::new(), weights: Vec::new(), reused: Vec::new() };
            for family in FAMILIES {
                match real.inits.get(family) {
                    Some(init) => {
                        say(format!("{}: the backbone starts from {init}", family.name()));
                        pre.weights.push((family, init.clone()));
                    }
                    None => say(format!("{}: no starting weights given (--vitpose / --resnet-init); its backbone trains from scratch", family.name())),
                }
            }
            pre
        }
        None => pretraining(opts, &hands, &data_root, &val, shipped, None)?,
    };
    Ok(Inputs { hands, train_set, val, tests, tests_hash, pre })
}

/// One cell of the grid: what it trains, on which part of the training set, and the hash
/// it is cached by.
#[derive(Clone, Debug)]
struct Cell {
    config: TrainConfig,
    /// The share of the training set (the paper's data scale).
    fraction: f64,
    subset: Subset,
    /// With HaMeR's data: the mixture at the cell's fraction.
    mixture: Option<data::mixture::Mixture>,
    hash: String,
    /// The seed index (0-based; the config's seed is the preset's plus it).
    seed: usize,
}

/// Cell `k` (0-based, in [`ROWS`] order): its family's training preset starting from the
/// family's pretrained backbone, on its data scale's subset of the `train_count` samples.
fn cell_config(p: &Preset, real: Option<&RealData>, pre: &Pretrained, k: usize, seed: usize) -> Result<Cell> {
    let (_, family, scale) = ROWS[k];
    let fraction = match scale {
        Scale::Small => p.small_fraction,
        Scale::Large => 1.0,
    };
    let mut config = p.cells.get(family).clone();
    config.seed += seed as u64;
    config.backbone_init = pre.weights.iter().find(|(f, _)| *f == family).map(|(_, init)| init.clone());
    let mixture = real.map(|r| data::mixture::Mixture { fraction, ..r.mixture.clone() });
    let subset = match &mixture {
        Some(_) => Subset::all(0),
        None => Subset::fraction(p.train_count, fraction, config.seed)?,
    };
    let record = match &mixture {
        Some(m) => hamer::train::SubsetRecord { samples: 0, of: 0, digest: m.fingerprint(), mixture: Some(m.describe()) },
        None => subset.record(),
    };
    // The weights' content is part of the cell's identity (shipped files can be remade in
    // place), their path is not (a moved checkout keeps its cached cells).
    let init_digest = config.backbone_init.as_ref().map(BackboneInit::digest).transpose()?;
    let identity = TrainConfig { backbone_init: None, ..config.clone() };
    // A pinned instruction set is part of the identity too (it changes the rounding);
    // unpinned cells keep the hashes they had before pins existed.
    let hash = match p.cpu_isa {
        None => store::config_hash(&(&identity, &init_digest, &record))?,
        Some(pin) => store::config_hash(&(&identity, &init_digest, &record, pin.to_string()))?,
    };
    Ok(Cell { config, fraction, subset, mixture, hash, seed })
}

/// The line that announces cell `k`.
fn cell_banner(p: &Preset, k: usize, cell: &Cell, resuming: bool) -> String {
    let of = match &cell.mixture {
        Some(m) => format!("each dataset of HaMeR's data ({} datasets, {} shards)", m.sources.len(), m.shard_count()),
        None => format!("{} samples", cell.subset.of()),
    };
    format!(
        "{}: {} on {:.0} % of {of}, {} steps{}",
        cell_label(k, cell.seed),
        backbone_name(backbone_of(p, ROWS[k].1)),
        100.0 * cell.fraction,
        cell.config.schedule.steps,
        if resuming { " (resuming)" } else { "" }
    )
}

/// Trains a run of `cfg` on `data` in `run` to the end of its schedule: continued from
/// its resume state under `--resume` when there is one, else from the start.
fn train_run(opts: &Options, cfg: TrainConfig, hands: &HandModels, data: TrainData, run: &RunDir, val: &[Sample], stop: Option<Arc<std::sync::atomic::AtomicBool>>) -> Result<TrainSummary> {
    let mut trainer = if opts.resume && run.has_resume_state() {
        Trainer::resume(cfg, hands, data, run.clone(), opts.device)?
    } else {
        Trainer::new(cfg, hands, data, run.clone(), opts.device)?
    };
    Ok(hamer::train::run(&mut trainer, val, &RunOptions { progress: opts.progress, stop_after: None, stop })?)
}

/// Trains (or continues) cell `k` in this process, scores it on the test sets and
/// records it in its folder.
fn train_cell(opts: &Options, inp: &Inputs, k: usize, cell: &Cell, stage: &Stage<CellBody>) -> Result<CellBody> {
    let row = ROWS[k].0;
    let cfg = &cell.config;
    let backbone = backbone_name(&cfg.model.backbone);
    let t0 = Instant::now();
    let data = match &cell.mixture {
        Some(m) => TrainData::mixture(m.clone(), cfg.seed, cfg.rescale_factor)?,
        None => TrainData::new(inp.train_set.clone(), cell.subset.clone()),
    };
    let label = cell_label(k, cell.seed);
    let summary = train_run(opts, cfg.clone(), &inp.hands, data, &stage.run, &inp.val, opts.stop.clone()).with_context(|| format!("training {label}"))?;
    let model = hamer::checkpoint::load(&stage.run.model(), None, inp.hands.right(), opts.device)?;
    let (wild, studio, hits) = score(&model, row, &backbone, cell.fraction, &inp.tests, &eval_options())?;
    let result = CellResult {
        row: row.to_string(),
        backbone,
        data_fraction: cell.fraction,
        train_samples: summary.train_samples,
        steps: summary.steps,
        seed: cfg.seed,
        wall_clock_s: t0.elapsed().as_secs_f64(),
        resumed_from: summary.resumed_from,
        wild,
        studio,
    };
    let curves = Curves { label: row.to_string(), loss: summary.loss_curve.clone(), val_pck: summary.val_curve.clone() };
    let body = CellBody { result, curves, hits, tests: inp.tests_hash.clone() };
    stage.finish(cell.hash.clone(), body.clone())?;
    say(format!("{label}: done in {:.1} s, {:.1} samples/s", body.result.wall_clock_s, summary.samples_per_s));
    Ok(body)
}

/// `ablate --cell K` (started by the grid when the preset's `cell_processes` is above 1):
/// trains and scores cell `k` (0-based) with `threads` libtorch threads, continuing
/// from its last checkpoint when there is one. The grid's process has made the
/// datasets and the pretraining and cleared stale cell folders; this one re-uses them.
pub fn run_cell(opts: &Options, k: usize, seed: usize, threads: usize) -> Result<()> {
    anyhow::ensure!(k < ROWS.len(), "--cell {k}: the grid has cells 0 to {}", ROWS.len() - 1);
    tch::set_num_threads(threads.max(1) as i32);
    let opts = Options { resume: true, stop: stop_with_parent(), ..opts.clone() };
    let shipped = shipped_records(&opts.preset)?;
    let inp = inputs(&opts, shipped)?;
    let cell = cell_config(&opts.preset, opts.real.as_ref(), &inp.pre, k, seed)?;
    let stage = Stage::<CellBody>::open(&opts, &cell_slug(k, seed), &cell.hash)?;
    if stage.finished.is_some() {
        say(format!("{}: finished earlier", cell_label(k, seed)));
        return Ok(());
    }
    say(cell_banner(&opts.preset, k, &cell, stage.resuming));
    train_cell(&opts, &inp, k, &cell, &stage)?;
    Ok(())
}

/// A flag set when the process that started this one has gone (killed or interrupted),
/// so a stopped grid leaves no cell training on its own: the cell writes a resume
/// checkpoint at the end of its current step and stops.
fn stop_with_parent() -> Option<Arc<std::sync::atomic::AtomicBool>> {
    #[cfg(unix)]
    {
        let flag = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let set = flag.clone();
        let parent = std::os::unix::process::parent_id();
        std::thread::spawn(move || {
            while std::os::unix::process::parent_id() == parent {
                std::thread::sleep(std::time::Duration::from_millis(500));
            }
            say("the grid's process has ended; stopping this cell after its current step");
            set.store(true, std::sync::atomic::Ordering::Relaxed);
        });
        Some(flag)
    }
    #[cfg(not(unix))]
    None
}

/// The name `--device` takes for `device`.
fn device_arg(device: Device) -> String {
    match device {
        Device::Cuda(i) => format!("cuda:{i}"),
        _ => "cpu".into(),
    }
}

/// The `--data`, `--vitpose` and `--resnet-init` arguments of `opts`, for the processes and
/// scripts that run its cells.
fn data_args(opts: &Options) -> Vec<std::ffi::OsString> {
    let mut out = Vec::new();
    if let Some(real) = &opts.real {
        out.push("--data".into());
        out.push(real.spec.clone().into());
        for (flag, init) in [("--vitpose", &real.inits.vit), ("--resnet-init", &real.inits.resnet)] {
            if let Some(BackboneInit::File(path)) = init {
                out.push(flag.into());
                out.push(path.clone().into_os_string());
            }
        }
    }
    out
}

/// `ablate --prepare-only`: the datasets and the backbones' starting weights (pretraining
/// runs, cached like the cells), what every cell re-uses; run once before a cluster's
/// tasks train the cells.
pub fn prepare(opts: &Options) -> Result<()> {
    let shipped = shipped_records(&opts.preset)?;
    inputs(opts, shipped)?;
    say(format!("prepared {} (datasets and backbones for every cell)", opts.out.display()));
    Ok(())
}

/// A shell word: quoted unless it is made of safe characters.
fn sh_word(w: &std::ffi::OsStr) -> String {
    let t = w.to_string_lossy();
    if !t.is_empty() && t.chars().all(|c| c.is_ascii_alphanumeric() || "/._-=:,+@%".contains(c)) {
        t.into_owned()
    } else {
        format!("'{}'", t.replace('\'', "'\\''"))
    }
}

/// `ablate --launcher slurm`: the one sbatch array script that trains the grid on a Slurm
/// cluster, one task per cell and seed (`4 x seeds` tasks, task `i` = cell `i % 4`, seed
/// index `i / 4`), every task with the same `OUT` on shared storage. Each task first makes
/// the datasets and backbones under `flock` (the first task does the work, the others find
/// it cached), then runs `ablate --cell K --seed S`; task 0 submits the collecting job,
/// `afterok` on the whole array, which runs this script with `collect`: the grid with
/// `--resume`, re-using every finished cell and writing the report. `ablate` is the program
/// path `exe`, `device` the tasks' `--device` (a GPU is requested for `cuda`/`gpu` ones).
pub fn slurm_script(opts: &Options, device: &str, exe: &Path, script: &Path) -> String {
    let seeds = opts.seeds.max(1);
    let tasks = ROWS.len() * seeds;
    let mut args: Vec<std::ffi::OsString> = vec!["--preset".into(), opts.preset_source.clone().into(), "--out".into(), opts.out.clone().into_os_string(), "--device".into(), device.into(), "--quiet".into()];
    args.extend(data_args(opts));
    let args = args.iter().map(|a| sh_word(a)).collect::<Vec<_>>().join(" ");
    let out = sh_word(opts.out.as_os_str());
    let gpu = if device.starts_with("cuda") || device == "gpu" { "#SBATCH --gres=gpu:1\n" } else { "" };
    let name = format!("hamer-ablate-{}", slug(&opts.preset.name));
    format!(
        "#!/bin/bash\n\
         # The ablation grid of preset `{preset}` on Slurm: {tasks} tasks (4 cells x {seeds} seeds), written by\n\
         # `ablate --launcher slurm`. Submit with `sbatch {script}`; the report is written by the job\n\
         # that task 0 submits (`bash {script} collect`, after every task has succeeded).\n\
         #SBATCH --job-name={name}\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --output={out}/logs/slurm-%A_%a.log\n\
         {gpu}\
         set -euo pipefail\n\
         ABLATE={exe}\n\
         ARGS=({args})\n\
         mkdir -p {out}/logs\n\
         if [ \"${{1:-}}\" = collect ]; then\n\
         \x20 exec \"$ABLATE\" \"${{ARGS[@]}}\" --seeds {seeds} --resume\n\
         fi\n\
         TASK=\"${{SLURM_ARRAY_TASK_ID:?run this script with sbatch, or set SLURM_ARRAY_TASK_ID}}\"\n\
         CELL=$((TASK % 4))\n\
         SEED=$((TASK / 4))\n\
         if [ \"$TASK\" = 0 ] && [ -n \"${{SLURM_ARRAY_JOB_ID:-}}\" ] && command -v sbatch >/dev/null; then\n\
         \x20 sbatch --dependency=afterok:\"$SLURM_ARRAY_JOB_ID\" --job-name={name}-report --output={out}/logs/slurm-report-%j.log --wrap \"bash {script} collect\"\n\
         fi\n\
         # Datasets and backbones: made once, by whichever task takes the lock first.\n\
         flock {out}/.prepare.lock \"$ABLATE\" \"${{ARGS[@]}}\" --resume --prepare-only\n\
         \"$ABLATE\" \"${{ARGS[@]}}\" --cell \"$CELL\" --seed \"$SEED\" --threads \"${{SLURM_CPUS_PER_TASK:-1}}\"\n",
        preset = opts.preset.name,
        script = sh_word(script.as_os_str()),
        last = tasks - 1,
        exe = sh_word(exe.as_os_str()),
    )
}

/// Writes [`slurm_script`] to `OUT/ablate.sbatch` (atomically) and returns its path.
///
/// # Errors
/// The folder or file cannot be written, or this program's path cannot be found.
pub fn write_slurm_script(opts: &Options, device: &str) -> Result<PathBuf> {
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let out = std::fs::canonicalize(&opts.out).with_context(|| format!("resolving {}", opts.out.display()))?;
    let opts = Options { out: out.clone(), ..opts.clone() };
    let exe = std::env::current_exe().context("finding the ablate program for the script")?;
    let path = out.join("ablate.sbatch");
    write_atomic(&path, &slurm_script(&opts, device, &exe, &path))?;
    Ok(path)
}

/// One cell training in a child process.
struct Child {
    k: usize,
    seed: usize,
    /// The device it was placed on (an index into `Options::devices`), when placed.
    slot: Option<usize>,
    process: std::process::Child,
    log: PathBuf,
    metrics: PathBuf,
    bar: Option<indicatif::ProgressBar>,
    started: Instant,
}

/// The last step and loss logged in a run's `metrics.jsonl` (`None` before the first line).
fn last_logged(metrics: &Path) -> Option<(u64, Option<f64>)> {
    let text = std::fs::read_to_string(metrics).ok()?;
    let mut last = None;
    for v in text.lines().filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok()) {
        if let Some(step) = v.get("step").and_then(serde_json::Value::as_u64) {
            let loss = v.get("loss").and_then(serde_json::Value::as_f64).or(last.and_then(|(_, l)| l));
            last = Some((step, loss));
        }
    }
    last
}

/// The last lines of a child's log, for an error message.
fn log_tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

/// A cell to train in a child process.
#[derive(Clone)]
struct Job {
    /// 0-based, in [`ROWS`] order.
    k: usize,
    /// The seed index.
    seed: usize,
    steps: u64,
    /// The run's `metrics.jsonl`, which the progress display follows.
    metrics: PathBuf,
    banner: String,
}

/// Trains the cells `pending`, up to `cell_processes` at once, each in a child
/// `ablate --cell K` process with an equal share of the cores, its log in `OUT/logs/`.
/// The progress display follows each cell's `metrics.jsonl`. When a cell fails, the
/// others are stopped (each keeps its last checkpoint for `--resume`) and the error
/// names the cell and quotes its log.
fn train_in_processes(opts: &Options, pending: &[Job]) -> Result<()> {
    let p = &opts.preset;
    let n = if opts.devices.is_empty() { p.cell_processes } else { opts.devices.len() }.min(pending.len()).max(1);
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let threads = (cores / n).max(1);
    let exe = std::env::current_exe().context("finding the ablate program to start the cells with")?;
    let logs = opts.out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    say(format!("training {} cells, {n} at a time, each in its own process with {threads} libtorch thread(s) (logs in {})", pending.len(), logs.display()));
    let multi = opts.progress.then(indicatif::MultiProgress::new);
    let mut queue: std::collections::VecDeque<Job> = pending.iter().cloned().collect();
    let mut running: Vec<Child> = Vec::new();
    let mut failure: Option<anyhow::Error> = None;
    loop {
        while failure.is_none() && running.len() < n {
            let Some(Job { k, seed, steps, metrics, banner }) = queue.pop_front() else { break };
            let log = logs.join(format!("{}.log", cell_slug(k, seed)));
            // One cell per device: the first device no running cell holds.
            let slot = (!opts.devices.is_empty()).then(|| (0..opts.devices.len()).find(|i| running.iter().all(|c| c.slot != Some(*i))).expect("fewer cells running than devices"));
            let device = slot.map_or(opts.device, |i| opts.devices[i]);
            // With --resume appended to, so a resumed cell's log keeps the interrupted part.
            let mut open = std::fs::OpenOptions::new();
            open.create(true);
            if opts.resume {
                open.append(true);
            } else {
                open.write(true).truncate(true);
            }
            let file = open.open(&log).with_context(|| format!("opening {}", log.display()))?;
            let mut cmd = std::process::Command::new(&exe);
            cmd.arg("--preset").arg(&opts.preset_source).arg("--out").arg(&opts.out).args(["--device", &device_arg(device), "--quiet", "--cell", &k.to_string(), "--seed", &seed.to_string(), "--threads", &threads.to_string()]);
            cmd.args(data_args(opts));
            let process = cmd.stdout(std::process::Stdio::null()).stderr(file).spawn().with_context(|| format!("starting cell {} ({})", k + 1, exe.display()))?;
            let bar = multi.as_ref().map(|m| {
                let pb = m.add(indicatif::ProgressBar::new(steps));
                pb.set_style(indicatif::ProgressStyle::with_template("{prefix:14} [{bar:30}] {pos}/{len} {msg} ETA {eta}").expect("valid template").progress_chars("=> "));
                pb.set_prefix(match seed {
                    0 => format!("cell {}/4", k + 1),
                    s => format!("cell {}/4 s{s}", k + 1),
                });
                pb
            });
            let on = if slot.is_some() { format!(" on {}", device_arg(device)) } else { String::new() };
            say(format!("{banner}, in process {}{on} (log {})", process.id(), log.display()));
            running.push(Child { k, seed, slot, process, log, metrics, bar, started: Instant::now() });
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(500));
        let mut still = Vec::new();
        for mut c in running.drain(..) {
            if let (Some(bar), Some((step, loss))) = (&c.bar, last_logged(&c.metrics)) {
                bar.set_position(step);
                if let Some(l) = loss {
                    bar.set_message(format!("loss {l:.3}"));
                }
            }
            match c.process.try_wait() {
                Ok(None) => still.push(c),
                Ok(Some(status)) => {
                    if let Some(bar) = &c.bar {
                        bar.finish_and_clear();
                    }
                    if status.success() {
                        say(format!("{}: done in {:.1} s", cell_label(c.k, c.seed), c.started.elapsed().as_secs_f64()));
                    } else if failure.is_none() {
                        failure = Some(anyhow::anyhow!("{} failed ({status}); the end of its log {}:\n{}", cell_label(c.k, c.seed), c.log.display(), log_tail(&c.log, 20)));
                    }
                }
                Err(e) => {
                    failure.get_or_insert(anyhow::anyhow!("waiting for {}: {e}", cell_label(c.k, c.seed)));
                }
            }
        }
        running = still;
        if failure.is_some() {
            for c in &mut running {
                let _ = c.process.kill();
                let _ = c.process.wait();
            }
            running.clear();
        }
    }
    match failure {
        Some(e) => Err(e.context("the other cells were stopped at their last checkpoint; `--resume` continues them")),
        None => Ok(()),
    }
}

/// The paired-bootstrap comparisons of the report: every cell against the baseline, every
/// later cell against the first (the base design) and the fourth (HaMeR) against the third
/// (+ large model), on each wild domain and threshold
/// of the "all joints" block, from the same draws of that domain's test images.
fn compare<'a>(seed: u64, tests: &[(Domain, Vec<Sample>)], baseline_row: &str, baseline: &'a [Hits], cells: &[CellResult], hits: &'a [Vec<Hits>]) -> Result<Vec<Comparison>> {
    let mut out = Vec::new();
    for (domain, samples) in tests.iter().filter(|(d, _)| *d != Domain::Studio) {
        let name = domain.name();
        let mask = hits::valid_masks(samples);
        let keypoints = samples.first().map_or(0, |s| s.labels.keypoints_2d.len());
        let of = |h: &'a [Hits]| h.iter().find(|x| x.domain == name).with_context(|| format!("no per-image scores on {name}"));
        let rows: Vec<&Hits> = std::iter::once(of(baseline)).chain(hits.iter().map(|h| of(h))).collect::<Result<_>>()?;
        for t in 0..bootstrap::THRESHOLDS.len() {
            let within: Vec<&[u32]> = rows.iter().map(|h| h.within[t].as_slice()).collect();
            anyhow::ensure!(within.iter().all(|w| w.len() == mask.len()), "per-image scores on {name} do not match its {} test images", mask.len());
            let draws = bootstrap::resampled(&within, &mask, keypoints, bootstrap::RESAMPLES, rng_key(seed, t, name));
            let measured: Vec<f64> = within.iter().map(|w| bootstrap::pck_of(w, &mask, keypoints)).collect();
            let mut push = |a: usize, b: usize, against: &str| {
                let iv = bootstrap::interval(measured[a] - measured[b], &draws[a], &draws[b]);
                out.push(Comparison { row: cells[a - 1].row.clone(), against: against.to_string(), domain: name.to_string(), threshold: t, images: mask.len(), diff: iv.diff, lo: iv.lo, hi: iv.hi });
            };
            for a in 1..rows.len() {
                push(a, 0, baseline_row);
            }
            for a in 2..rows.len() {
                push(a, 1, &cells[0].row);
            }
            // The data-scale step of the large model (HaMeR against + large model).
            if rows.len() == 5 {
                push(4, 3, &cells[2].row);
            }
        }
    }
    Ok(out)
}

/// The seed of one column's bootstrap draws.
fn rng_key(seed: u64, threshold: usize, domain: &str) -> u64 {
    domain.bytes().fold(data::rng::splitmix64(seed ^ (threshold as u64 + 1)), |h, b| data::rng::splitmix64(h ^ u64::from(b)))
}

/// The report's machine line: the CPU and the kernels libtorch ran (on a GPU, the device).
fn machine(device: Device) -> String {
    let cpu = torch_env::cpu::CpuInfo::current();
    if device != Device::Cpu {
        return format!("{cpu}; computing on {device:?}");
    }
    let pins = torch_env::cpu::pins_in_effect();
    if pins.is_empty() {
        format!("{cpu}; libtorch's CPU kernels: the CPU's own (not pinned)")
    } else {
        let list: Vec<String> = pins.iter().map(|(k, v)| format!("{k}={v}")).collect();
        format!("{cpu}; libtorch's CPU kernels pinned by {}", list.join(" "))
    }
}

/// Runs the whole grid and writes its outputs into `opts.out`.
pub fn run(opts: &Options) -> Result<GridReport> {
    let t_start = Instant::now();
    let p = &opts.preset;
    // A missing shipped file stops the grid before anything is generated or trained.
    let shipped = shipped_records(p)?;

    // 1-2. Datasets and the backbones' starting weights (shipped, or a pretraining run per family).
    let inp = inputs(opts, shipped)?;
    let eval_opts = eval_options();

    // 3. The cells (x seeds): finished ones re-used, the others trained here or in child
    // processes. Entry `i` is cell `i % 4` of seed index `i / 4`.
    let total = ROWS.len() * opts.seeds.max(1);
    let mut plans = Vec::new();
    let mut bodies: Vec<Option<CellBody>> = vec![None; total];
    let mut reused_rows = Vec::new();
    for i in 0..total {
        let (k, seed) = (i % ROWS.len(), i / ROWS.len());
        let row = ROWS[k].0;
        let label = cell_label(k, seed);
        let cell = cell_config(p, opts.real.as_ref(), &inp.pre, k, seed)?;
        let stage = Stage::<CellBody>::open(opts, &cell_slug(k, seed), &cell.hash)?;
        if let Some(mut body) = stage.finished.clone().filter(|_| stage.run.model().exists()) {
            say(format!("{label}: finished earlier, re-using {}", stage.dir.display()));
            if body.tests != inp.tests_hash {
                say(format!("{label}: scoring it on this preset's test sets (its record was measured on others)"));
                let model = hamer::checkpoint::load(&stage.run.model(), None, inp.hands.right(), opts.device)?;
                let (wild, studio, hits) = score(&model, row, &body.result.backbone, cell.fraction, &inp.tests, &eval_opts)?;
                (body.result.wild, body.result.studio, body.hits, body.tests) = (wild, studio, hits, inp.tests_hash.clone());
                stage.finish(cell.hash.clone(), body.clone())?;
            }
            reused_rows.push(if seed == 0 { row.to_string() } else { format!("{row} (seed {seed})") });
            bodies[i] = Some(body);
        }
        plans.push((cell, stage));
    }
    let pending: Vec<usize> = (0..total).filter(|&i| bodies[i].is_none()).collect();
    if (p.cell_processes > 1 || !opts.devices.is_empty()) && pending.len() > 1 {
        let jobs: Vec<Job> = pending
            .iter()
            .map(|&i| Job { k: i % ROWS.len(), seed: i / ROWS.len(), steps: plans[i].0.config.schedule.steps as u64, metrics: plans[i].1.run.metrics(), banner: cell_banner(p, i % ROWS.len(), &plans[i].0, plans[i].1.resuming) })
            .collect();
        train_in_processes(opts, &jobs)?;
        for &i in &pending {
            let (cell, stage) = &plans[i];
            let body = stage.finished_now(&cell.hash).with_context(|| format!("{} ended without recording its results in {}", cell_label(i % ROWS.len(), cell.seed), stage.record_path.display()))?;
            bodies[i] = Some(body);
        }
    } else {
        for &i in &pending {
            let (cell, stage) = &plans[i];
            say(cell_banner(p, i % ROWS.len(), cell, stage.resuming));
            bodies[i] = Some(train_cell(opts, &inp, i % ROWS.len(), cell, stage)?);
        }
    }
    // The first seed's cells make the tables, figures and test-image comparisons; the
    // others add the intervals over seeds.
    let mut cells = Vec::new();
    let mut other_seeds = Vec::new();
    let mut all_curves = Vec::new();
    let mut models = Vec::new();
    let mut cell_hits = Vec::new();
    for (i, body) in bodies.into_iter().enumerate() {
        let body = body.expect("every cell re-used or trained");
        if i >= ROWS.len() {
            other_seeds.push(body.result);
            continue;
        }
        models.push(hamer::checkpoint::load(&plans[i].1.run.model(), None, inp.hands.right(), opts.device)?);
        all_curves.push(body.curves);
        cells.push(body.result);
        cell_hits.push(body.hits);
    }
    let (hands, tests) = (&inp.hands, &inp.tests);

    // 4. The mean-pose baseline (same mean parameters as the cells start from).
    let base = &p.cells.resnet;
    let all = Subset::all(inp.train_set.len());
    let baseline_model = mean_pose_model(&base.model, hands.right(), &inp.train_set, all.indices(), base.rescale_factor, opts.device)?;
    let (wild, studio, baseline_hits) = score(&baseline_model, "mean pose", "none", 0.0, tests, &eval_opts)?;
    let baseline = CellResult { row: "Mean-pose baseline".into(), backbone: "none".into(), data_fraction: 0.0, train_samples: 0, steps: 0, seed: p.seed, wall_clock_s: 0.0, resumed_from: None, wild, studio };

    // 5. Reports, curves, figure sheets.
    let (pretraining, reused_pretraining) = (inp.pre.results.clone(), &inp.pre.reused);
    reused_rows.extend(reused_pretraining.iter().map(|n| format!("pretraining {n}")));
    let comparisons = compare(p.seed, tests, &baseline.row, &baseline_hits, &cells, &cell_hits)?;
    let report = GridReport {
        preset: p.name.clone(),
        synthetic: true,
        training_data: opts.real.as_ref().map(|r| format!("`{}`: {}", r.spec, r.mixture.describe())),
        seeds: opts.seeds.max(1),
        other_seeds,
        commit: opts.commit.clone(),
        machine: Some(machine(opts.device)),
        total_wall_clock_s: t_start.elapsed().as_secs_f64(),
        reused_rows,
        pretraining,
        baseline: Some(baseline),
        cells,
        comparisons,
        bootstrap_resamples: bootstrap::RESAMPLES,
    };
    write_atomic(&opts.out.join("report.md"), &report.markdown())?;
    write_atomic(&opts.out.join("table.tex"), &report.latex())?;
    write_atomic(&opts.out.join("results.csv"), &report.csv())?;
    write_atomic(&opts.out.join("results.json"), &serde_json::to_string_pretty(&report)?)?;
    curves::save(&all_curves, &opts.out.join("curves.png"))?;
    let figures = opts.out.join("figures");
    std::fs::create_dir_all(&figures)?;
    let rows: Vec<&Sample> = tests.iter().flat_map(|(_, s)| s.iter().take(p.figure_rows_per_domain)).collect();
    let labels: Vec<String> = tests.iter().flat_map(|(d, s)| s.iter().take(p.figure_rows_per_domain).enumerate().map(move |(i, _)| format!("{} {}", d.name(), i + 1))).collect();
    let names: Vec<String> = ROWS.iter().map(|r| r.0.to_string()).collect();
    crate::figures::comparison_sheet(&models, &names, &hands.right().faces, &rows, &labels, &eval_opts, &figures.join("comparison.png"))?;
    crate::figures::views_sheet(models.last().expect("four cells"), &hands.right().faces, &rows, &labels, &eval_opts, &figures.join("hamer_views.png"))?;
    say(format!("wrote {} (report.md, table.tex, results.csv, curves.png, figures/) in {:.1} s", opts.out.display(), t_start.elapsed().as_secs_f64()));
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use data::augment::AugmentConfig;
    use hamer::model::{Config, HeadPreset, HeadSpec};
    use hamer::train::{LrDecay, Objective, Schedule};
    use heads::losses::LossWeights;

    /// The cpu grid's four cells and two pretraining runs train the numbers the cpu
    /// preset spelled out before it named training presets (crates/ablate/presets/cpu.toml
    /// at 62deeaa), written out here.
    #[test]
    fn cpu_cells_and_pretraining_keep_their_numbers() {
        let p = Preset::load("cpu").unwrap();
        assert_eq!((p.seed, p.image_size(), p.train_count, p.test_count, p.val_count, p.small_fraction, p.spp, p.figure_rows_per_domain, p.cell_processes), (0, 128, 6000, 500, 60, 0.25, 1, 2, 2));
        let resnet = Config {
            backbone: BackboneSpec::Resnet(vit::resnet::Config { layers: [3, 4, 6, 3], width: 16, in_chans: 3, img_size: [128, 96], bn_eps: 1e-5, bn_momentum: 0.1 }),
            head: HeadSpec::Preset(HeadPreset::Small),
            focal_length: 2500.0,
            image_size: 128,
        };
        let vit = Config {
            backbone: BackboneSpec::Vit(vit::vit::Config {
                img_size: [128, 96],
                patch_size: 16,
                in_chans: 3,
                embed_dim: 192,
                depth: 4,
                num_heads: 3,
                mlp_ratio: 4.0,
                qkv_bias: true,
                drop_path_rate: 0.1,
                layernorm_eps: 1e-6,
                ratio: 1,
                last_norm: true,
                hybrid: Some(vit::vit::Hybrid { layers: vec![3, 4, 6], width: 16 }),
            }),
            ..resnet.clone()
        };
        let cells = Schedule { steps: 1400, batch_size: 16, lr: 5e-4, weight_decay: 1e-4, grad_clip: 1.0, checkpoint_every: 100, eval_every: 200, log_every: 10, warmup_steps: 100, decay: LrDecay::Cosine, min_lr_ratio: 0.05, backbone_lr_ratio: 0.2 };
        let no_augmentation = AugmentConfig { scale_factor: 0.0, rot_factor_deg: 0.0, rot_aug_rate: 0.0, trans_factor: 0.0, trans_aug_rate: 0.0, color_scale: 0.0, flip_aug_rate: 0.0 };
        let hamer_augmentation = AugmentConfig { scale_factor: 0.3, rot_factor_deg: 30.0, rot_aug_rate: 0.6, trans_factor: 0.02, trans_aug_rate: 0.5, color_scale: 0.2, flip_aug_rate: 0.0 };
        let loss = LossWeights { keypoints_3d: 0.05, keypoints_2d: 0.01, global_orient: 0.001, hand_pose: 0.001, betas: 0.0005, adversarial: 0.0005 };
        let cell = |model: &Config, shipped: &str| TrainConfig {
            seed: 0,
            backbone_init: Some(BackboneInit::Shipped(shipped.into())),
            rescale_factor: 2.0,
            objective: Objective::Hamer { adversarial: true, loss: loss.clone() },
            model: model.clone(),
            schedule: cells.clone(),
            augment: no_augmentation.clone(),
        };
        let pre = from_shipped(shipped_records(&p).unwrap());
        let expected = [(cell(&resnet, "cpu_resnet"), 0.25, 1500), (cell(&resnet, "cpu_resnet"), 1.0, 6000), (cell(&vit, "cpu_vit"), 0.25, 1500), (cell(&vit, "cpu_vit"), 1.0, 6000)];
        for (k, (config, fraction, samples)) in expected.into_iter().enumerate() {
            let c = cell_config(&p, None, &pre, k, 0).unwrap();
            assert_eq!(c.config, config, "cell {k}");
            assert_eq!((c.fraction, c.subset.len()), (fraction, samples), "cell {k}");
            assert_eq!(c.subset.indices(), store::subset_indices(6000, fraction, 0), "cell {k}");
        }
        // The cache key holds the weights' digest: the bytes of the files in the source tree.
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../hamer/pretrained");
        for name in ["cpu_resnet", "cpu_vit"] {
            let file = std::fs::read(dir.join(format!("{name}.safetensors"))).unwrap();
            assert_eq!(BackboneInit::Shipped(name.into()).digest().unwrap(), store::sha256_hex(&file));
        }
        let pretraining = Schedule { steps: 3000, batch_size: 32, lr: 1e-3, weight_decay: 1e-4, grad_clip: 1.0, checkpoint_every: 200, eval_every: 500, log_every: 10, warmup_steps: 100, decay: LrDecay::Cosine, min_lr_ratio: 0.05, backbone_lr_ratio: 1.0 };
        let pretrain = p.pretrain.as_ref().unwrap();
        for (family, model) in [(Family::Resnet, &resnet), (Family::Vit, &vit)] {
            let want = TrainConfig { seed: 0, backbone_init: None, rescale_factor: 2.0, objective: Objective::Keypoints2d {}, model: model.clone(), schedule: pretraining.clone(), augment: hamer_augmentation.clone() };
            assert_eq!(pretrain.configs.get(family), &want, "{family:?}");
        }
        assert_eq!(p.pretrain_set().unwrap(), SynthConfig { spp: 1, ..SynthConfig::even(3000, 12000, 128) });
    }
}
