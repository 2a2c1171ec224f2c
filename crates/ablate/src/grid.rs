//! Runs the grid: datasets (generated once, re-used by config hash), the four
//! cells (cached by config hash; `--resume` skips finished cells and continues
//! interrupted ones from their last checkpoint), the mean-pose baseline, and
//! the report files and figure sheets.
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use hamer::data::sample::Sample;
use hamer::data::store;
use hamer::data::synth::{Domain, DomainShare, HandModels, SynthConfig};
use hamer::evaluate::{evaluate, EvalOptions};
use hamer::model::{BackboneSpec, Hamer};
use hamer::train::{mean_pose_model, train, RunDir, RunOptions, TrainSummary};
use serde::{Deserialize, Serialize};
use tch::Device;

use crate::curves::{self, Curves};
use crate::preset::Preset;
use crate::report::{CellResult, DomainPck, GridReport, PretrainResult, Studio3d};

/// The four rows of the paper's Table 5.
pub const ROWS: [(&str, Family, Scale); 4] = [
    ("Base design", Family::Resnet, Scale::Small),
    ("+ large data", Family::Resnet, Scale::Large),
    ("+ large model", Family::Vit, Scale::Small),
    ("HaMeR", Family::Vit, Scale::Large),
];

/// A backbone family; `--family resnet|vit` on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Family {
    Resnet,
    Vit,
}

impl Family {
    /// `resnet` / `vit`, as in stage folders, shipped file names and `--family`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Resnet => "resnet",
            Self::Vit => "vit",
        }
    }
}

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
            std::fs::read_to_string(&record_path).ok().and_then(|t| serde_json::from_str::<Record<T>>(&t).ok()).filter(|r| r.config_hash == hash).map(|r| r.body)
        } else {
            if dir.exists() {
                std::fs::remove_dir_all(&dir).with_context(|| format!("clearing {}", dir.display()))?;
            }
            None
        };
        let resuming = opts.resume && run.last().exists();
        Ok(Self { dir, run, record_path, finished, resuming })
    }

    /// Records a finished run of the configuration `hash`.
    fn finish(&self, hash: String, body: T) -> Result<()> {
        write_atomic(&self.record_path, &serde_json::to_string_pretty(&Record { config_hash: hash, body })?)
    }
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

/// The evaluation of one model on every test domain, as a report row.
fn score(model: &Hamer, row: &str, backbone: &str, fraction: f64, tests: &[(Domain, Vec<Sample>)], opts: &EvalOptions) -> Result<(Vec<DomainPck>, Studio3d)> {
    let mut wild = Vec::new();
    let mut studio = Studio3d { pa_mpjpe_mm: None, pa_mpvpe_mm: None, f5: None, f15: None };
    for (domain, samples) in tests {
        let r = evaluate(model, samples, opts).with_context(|| format!("evaluating {row} ({backbone}, fraction {fraction}) on {}", domain.name()))?.report;
        if *domain == Domain::Studio {
            studio = Studio3d { pa_mpjpe_mm: r.freihand.pa_mpjpe_mm, pa_mpvpe_mm: r.freihand.pa_mpvpe_mm, f5: r.freihand.f5_aligned, f15: r.freihand.f15_aligned };
        } else {
            let p = |t: &hamer::eval::report::PckAtThresholds| [t.thr_0_05, t.thr_0_1, t.thr_0_15];
            wild.push(DomainPck { domain: domain.name().to_string(), all: p(&r.pck.all), visible: p(&r.pck.visible), occluded: p(&r.pck.occluded) });
        }
    }
    Ok((wild, studio))
}

fn backbone_name(spec: &BackboneSpec) -> String {
    match spec {
        BackboneSpec::Preset(p) => serde_json::to_string(p).unwrap_or_default().trim_matches('"').to_string(),
        BackboneSpec::Vit(c) => format!("vit_d{}_w{}{}", c.depth, c.embed_dim, if c.hybrid.is_some() { "_hybrid" } else { "" }),
        BackboneSpec::Resnet(c) => format!("resnet{:?}_w{}", c.layers, c.width).replace([' ', '[', ']'], "").replace(',', "-"),
    }
}

fn write_atomic(path: &Path, text: &str) -> Result<()> {
    Ok(render::io::write_atomic(path, text.as_bytes())?)
}

/// The validation set (PCK curves): the wild domains in equal shares.
fn val_set(p: &Preset, data_root: &Path) -> Result<Vec<Sample>> {
    let mut val_cfg = SynthConfig { spp: p.spp, ..SynthConfig::single(Domain::ThirdPerson, p.seed + 1000, p.val_count, p.image_size) };
    val_cfg.mixture = Domain::WILD.iter().map(|&domain| DomainShare { domain, weight: 1.0 }).collect();
    dataset(data_root, "val", &val_cfg)
}

/// SHA-256 of a file's bytes, hex.
fn file_digest(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(store::sha256_hex(&bytes))
}

/// The preset's backbone of a family.
fn backbone_of(p: &Preset, family: Family) -> &BackboneSpec {
    match family {
        Family::Resnet => &p.resnet,
        Family::Vit => &p.vit,
    }
}

/// What the cells' backbones start from.
struct Pretrained {
    results: Vec<PretrainResult>,
    /// Per family, the checkpoint whose `backbone.*` the cells copy.
    weights: Vec<(Family, PathBuf)>,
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

const FAMILIES: [Family; 2] = [Family::Resnet, Family::Vit];

/// The preset's shipped weights and their records (ResNet, ViT), checked: both
/// files there, the record readable and made for the preset's backbone.
fn shipped_records(p: &Preset) -> Result<Vec<(PathBuf, ShippedRecord)>> {
    let Some(files) = p.shipped_weights() else { return Ok(Vec::new()) };
    let mut out = Vec::new();
    for (family, path) in FAMILIES.into_iter().zip(files) {
        let name = family.name();
        let backbone = backbone_of(p, family);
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
            return Err(missing(&path));
        }
        let text = std::fs::read_to_string(&record_path).map_err(|_| missing(&record_path))?;
        let record: ShippedRecord = serde_json::from_str(&text).with_context(|| format!("reading {}", record_path.display()))?;
        if record.result.backbone != backbone_name(backbone) {
            anyhow::bail!("{} was made for backbone {}, preset {} has {}", path.display(), record.result.backbone, p.name, backbone_name(backbone));
        }
        out.push((path, record));
    }
    Ok(out)
}

/// The starting weights of each family's backbone: the `shipped` files and records
/// ([`shipped_records`]) when there are any, else one 2D keypoint pretraining run per
/// family (cached like the cells; only family `only` when given); nothing without `[pretrain]`.
fn pretraining(opts: &Options, hands: &HandModels, data_root: &Path, val: &[Sample], shipped: Vec<(PathBuf, ShippedRecord)>, only: Option<Family>) -> Result<Pretrained> {
    let p = &opts.preset;
    let mut out = Pretrained { results: Vec::new(), weights: Vec::new(), reused: Vec::new() };
    let Some(pre_cfg) = p.pretrain_set() else { return Ok(out) };
    if !shipped.is_empty() {
        for (family, (path, record)) in FAMILIES.into_iter().zip(shipped) {
            let name = family.name();
            say(format!(
                "pretraining {name}: shipped weights {} ({} steps on {} samples at commit {}, 2D PCK@0.1 {})",
                path.display(),
                record.result.steps,
                record.result.samples,
                record.commit.as_deref().unwrap_or("?"),
                pct_text(record.result.val_pck_0_1)
            ));
            out.results.push(PretrainResult { shipped: Some(path.display().to_string()), ..record.result });
            out.weights.push((family, path));
        }
        return Ok(out);
    }
    let pre_set = Arc::new(dataset(data_root, "pretrain", &pre_cfg)?);
    for family in FAMILIES.into_iter().filter(|f| only.is_none_or(|o| o == *f)) {
        let name = family.name();
        let backbone = backbone_of(p, family);
        let cfg = p.pretrain_config(backbone).expect("pretrain section present");
        let hash = store::config_hash(&(&cfg, &pre_cfg))?;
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
                let summary = train(&cfg, hands, pre_set.clone(), val, &stage.run, &RunOptions { device: opts.device, resume: opts.resume, progress: opts.progress, stop_after: None })
                    .with_context(|| format!("pretraining {name}"))?;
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
        out.weights.push((family, stage.run.model()));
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
    for ((family, checkpoint), result) in pre.weights.iter().zip(&pre.results) {
        let name = family.name();
        let tensors = tch::Tensor::read_safetensors(checkpoint).with_context(|| format!("reading {}", checkpoint.display()))?;
        let backbone: Vec<(String, tch::Tensor)> = tensors.into_iter().filter(|(k, _)| k.starts_with("backbone.")).collect();
        anyhow::ensure!(!backbone.is_empty(), "{} holds no backbone.* tensors", checkpoint.display());
        let path = dir.join(format!("{name}.safetensors"));
        let tmp = dir.join(format!(".{name}.safetensors.tmp"));
        tch::Tensor::write_safetensors(&backbone, &tmp).with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, &path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
        let record = ShippedRecord { preset: p.name.clone(), commit: opts.commit.clone(), pretrain_set: p.pretrain_set().expect("pretrain section"), result: result.clone() };
        write_atomic(&path.with_extension("json"), &serde_json::to_string_pretty(&record)?)?;
        say(format!("wrote {} and its record", path.display()));
        written.push(path);
    }
    Ok(written)
}

/// Runs the whole grid and writes its outputs into `opts.out`.
pub fn run(opts: &Options) -> Result<GridReport> {
    let t_start = Instant::now();
    let p = &opts.preset;
    // A missing shipped file stops the grid before anything is generated or trained.
    let shipped = shipped_records(p)?;
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let hands = HandModels::builtin()?;
    let data_root = opts.out.join("data");

    // 1. Datasets: the training mixture, a validation set over the wild domains, one test set per domain.
    let train_cfg = SynthConfig { spp: p.spp, ..SynthConfig::training(p.seed, p.train_count, p.image_size) };
    let train_set = Arc::new(dataset(&data_root, "train", &train_cfg)?);
    let val = val_set(p, &data_root)?;
    let mut tests = Vec::new();
    for (i, domain) in Domain::ALL.into_iter().enumerate() {
        let cfg = SynthConfig { spp: p.spp, ..SynthConfig::single(domain, p.seed + 2000 + i as u64, p.test_count, p.image_size) };
        tests.push((domain, dataset(&data_root, &format!("test-{}", domain.name()), &cfg)?));
    }
    let eval_opts = EvalOptions { batch_size: 32, rescale_factor: 2.0 };

    // 2. The backbones' starting weights: shipped ones, or a pretraining run per family.
    let pre = pretraining(opts, &hands, &data_root, &val, shipped, None)?;
    let (pretraining, pretrained, reused_pretraining) = (pre.results, pre.weights, pre.reused);

    // 3. The cells.
    let mut cells = Vec::new();
    let mut all_curves = Vec::new();
    let mut models = Vec::new();
    let mut reused_rows = Vec::new();
    for (k, (row, family, scale)) in ROWS.iter().enumerate() {
        let backbone = backbone_of(p, *family);
        let fraction = match scale {
            Scale::Small => p.small_fraction,
            Scale::Large => 1.0,
        };
        let mut cfg = p.train_config(backbone, fraction);
        cfg.backbone_init = pretrained.iter().find(|(f, _)| f == family).map(|(_, path)| path.clone());
        // The weights' content is part of the cell's identity (shipped files can be remade in place).
        let init_digest = cfg.backbone_init.as_deref().map(file_digest).transpose()?;
        let hash = store::config_hash(&(&cfg, &init_digest))?;
        let stage = Stage::<CellBody>::open(opts, &slug(row), &hash)?;
        let run = &stage.run;
        if let Some(body) = stage.finished {
            say(format!("cell {}/4 {row}: finished earlier, re-using {}", k + 1, stage.dir.display()));
            reused_rows.push(row.to_string());
            models.push(hamer::checkpoint::load(&run.model(), None, hands.right(), opts.device)?);
            all_curves.push(body.curves);
            cells.push(body.result);
            continue;
        }
        say(format!(
            "cell {}/4 {row}: {} on {:.0} % of {} samples, {} steps{}",
            k + 1,
            backbone_name(backbone),
            100.0 * fraction,
            train_set.len(),
            cfg.schedule.steps,
            if stage.resuming { " (resuming)" } else { "" }
        ));
        let t0 = Instant::now();
        let summary: TrainSummary = train(&cfg, &hands, train_set.clone(), &val, run, &RunOptions { device: opts.device, resume: opts.resume, progress: opts.progress, stop_after: None })
            .with_context(|| format!("training cell {row}"))?;
        let model = hamer::checkpoint::load(&run.model(), None, hands.right(), opts.device)?;
        let (wild, studio) = score(&model, row, &backbone_name(backbone), fraction, &tests, &eval_opts)?;
        let result = CellResult {
            row: row.to_string(),
            backbone: backbone_name(backbone),
            data_fraction: fraction,
            train_samples: summary.train_samples,
            steps: summary.steps,
            seed: cfg.seed,
            wall_clock_s: t0.elapsed().as_secs_f64(),
            resumed_from: summary.resumed_from,
            wild,
            studio,
        };
        let curves = Curves { label: row.to_string(), loss: summary.loss_curve.clone(), val_pck: summary.val_curve.clone() };
        stage.finish(hash, CellBody { result: result.clone(), curves: curves.clone() })?;
        say(format!("cell {}/4 {row}: done in {:.1} s, {:.1} samples/s", k + 1, result.wall_clock_s, summary.samples_per_s));
        models.push(model);
        all_curves.push(curves);
        cells.push(result);
    }

    // 4. The mean-pose baseline (same mean parameters as the cells start from).
    let base_cfg = p.train_config(&p.resnet, 1.0);
    let baseline_model = mean_pose_model(&base_cfg, &hands, &train_set, opts.device)?;
    let (wild, studio) = score(&baseline_model, "mean pose", "none", 0.0, &tests, &eval_opts)?;
    let baseline = CellResult { row: "Mean-pose baseline".into(), backbone: "none".into(), data_fraction: 0.0, train_samples: 0, steps: 0, seed: p.seed, wall_clock_s: 0.0, resumed_from: None, wild, studio };

    // 5. Reports, curves, figure sheets.
    reused_rows.extend(reused_pretraining.iter().map(|n| format!("pretraining {n}")));
    let report = GridReport { preset: p.name.clone(), synthetic: true, commit: opts.commit.clone(), total_wall_clock_s: t_start.elapsed().as_secs_f64(), reused_rows, pretraining, baseline: Some(baseline), cells };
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
