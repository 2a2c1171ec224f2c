//! `hamer evaluate`: scores a checkpoint (and optionally the mean-pose baseline) on
//! one or more datasets with [`hamer::evaluate::evaluate`] and writes one table
//! row per (model, dataset), as the paper's tables do.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::Args;
use hamer::checkpoint;
use data::synth::HandModels;
use metrics::report::MetricsReport;
use hamer::evaluate::{evaluate, mean_pose_model, EvalOptions};
use hamer::evaluate_npz::{self, NpzOptions, Submission};
use data::hamer_eval::EvalFile;
use hamer::model::Config;
use hamer::train::{subset, RunDir, Subset, TrainConfig};
use serde::Serialize;

use super::datasets::{DataSpec, Purpose};

/// Evaluate a checkpoint on datasets: PCK, PA-MPJPE, PA-MPVPE, F-scores.
///
/// Each `--dataset` (a stored dataset folder, or `freihand:ROOT` (evaluation split),
/// `hint:ANNOTATIONS[,IMAGES]`, `coco:ANNOTATION_FILE[,IMAGES]`) becomes one row:
/// PCK@0.05/0.1/0.15 of the 2D keypoints on all / visible / occluded joints (box-size
/// normalised, HInt's protocol), and where the data has 3D labels PA-MPJPE and
/// PA-MPVPE (mm), F@5 mm and F@15 mm (after Procrustes alignment, FreiHAND's
/// protocol) and the root-relative MPJPE (mm). Undefined metrics are null (JSON) or
/// empty (CSV). `--baseline-mean-pose` adds a row per dataset for the model that
/// always outputs the mean parameters of `--train-data` (the paper's mean-pose
/// baseline), or of the `--data-fraction` subset of it the run trained on (checked
/// against the run's summary.json when there is one).
///
/// `--config` is optional: a run's config.toml (its model and box padding; also what
/// the baseline is built from), a model config JSON or a model preset name. Without
/// it the config stored in the checkpoint is used, and the baseline reads
/// config.toml beside the checkpoint. Writes OUT.json (every metric, per row) and
/// OUT.csv (the table), atomically, after every dataset has been scored.
///
/// HaMeR's own evaluation files: `--dataset hamer-npz:FILE,IMAGES[,rf=R][,preds=P][,name=N]`
/// runs the checkpoint on `hamer_evaluation_data/*.npz` (cropped as the official loader
/// does, at rescale factor R: 2 for HInt, -1 for the 192:256-expanded box of FreiHAND and
/// HO3D) and adds a row named N with PCK@0.05/0.1/0.15 in the pck_all columns (HaMeR's
/// kpAvg PCK of the keypoints with confidence > 0.5, thresholds in units of the unexpanded
/// box; null where the file has no 2D labels). P = freihand or ho3d also writes the
/// benchmark server's prediction file OUT.<n>.json (n = N in lower case): `[xyz_list,
/// verts_list]`, 21x3 and 778x3 per entry in file order, metres, model frame; ho3d in HO3D's
/// joint order with y and z negated (OpenGL axes); P = none writes none. For the paper's
/// file names (datasets_eval.yaml) N, R and P default to eval.py's: freihand_val.npz →
/// FREIHAND-VAL, -1, freihand; ho3d_val.npz → HO3D-VAL, -1, ho3d;
/// TEST_newdays_img_vis.npz → NEWDAYS-TEST-VIS, 2, none (and so on for epick, ego4d and
/// all/vis/occ: the paper's Visible and Occluded numbers are the pck_all of the _vis and
/// _occ files). Other files: N = the file stem, R = -1 and P = freihand when the name
/// contains "freihand", R = -1 and P = ho3d when it contains "ho3d", else R = 2 and
/// P = none. --rescale-factor does not apply to these files. With --skip-missing, entries
/// whose image is missing or unreadable are skipped and counted (OUT.json's `npz` section
/// lists them); a set with a prediction file may not skip any (the servers need every
/// entry). Prediction files are written for the checkpoint only, not the baseline.
#[derive(Debug, Args)]
#[command(
    after_help = "Examples:\n  hamer evaluate --checkpoint runs/micro/model.safetensors --dataset data/studio_test \\\n      --dataset data/ego_test --out results/micro\n  hamer evaluate --checkpoint runs/vit/model.safetensors --dataset freihand:FreiHAND_pub_v2_eval \\\n      --baseline-mean-pose --train-data data/train --out results/vit\n  hamer evaluate --checkpoint hamer.safetensors --out results/hint \\\n      --dataset hamer-npz:hamer_evaluation_data/TEST_newdays_img_all.npz,HInt/TEST_newdays_img \\\n      --dataset hamer-npz:hamer_evaluation_data/freihand_val.npz,FreiHAND_pub_v2_eval/evaluation/rgb"
)]
pub struct EvaluateArgs {
    /// Checkpoint (safetensors), e.g. RUNDIR/model.safetensors.
    #[arg(long, value_name = "FILE")]
    checkpoint: PathBuf,
    /// A run's config.toml, a model config (JSON) or a model preset.
    #[arg(long, value_name = "FILE|PRESET")]
    config: Option<String>,
    /// Dataset to score (repeat for several): a dataset folder, READER:PATH or
    /// hamer-npz:FILE,IMAGES[,rf=R][,preds=freihand|ho3d|none][,name=N].
    #[arg(long = "dataset", value_name = "DATASET", required = true)]
    datasets: Vec<String>,
    /// Output path without extension: writes OUT.json and OUT.csv.
    #[arg(long, value_name = "OUT")]
    out: PathBuf,
    /// Also score the mean-pose baseline (needs --train-data).
    #[arg(long, requires = "train_data")]
    baseline_mean_pose: bool,
    /// The training data the baseline's mean parameters come from.
    #[arg(long, value_name = "DATASET")]
    train_data: Option<String>,
    /// The fraction of --train-data the run trained on (`hamer train --data-fraction`).
    #[arg(long, value_name = "F", default_value_t = 1.0, requires = "train_data")]
    data_fraction: f64,
    /// Crops per forward pass.
    #[arg(long, default_value_t = 16)]
    batch_size: usize,
    /// Box padding at crop time (default: the run config's, else HaMeR's 2.0).
    #[arg(long)]
    rescale_factor: Option<f32>,
    /// Device: cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Skip entries of real datasets whose image file is missing instead of failing.
    #[arg(long)]
    skip_missing: bool,
}

/// One row of the table.
#[derive(Debug, Serialize)]
struct Row {
    model: String,
    dataset: String,
    samples: usize,
    pck_all: [Option<f64>; 3],
    pck_visible: [Option<f64>; 3],
    pck_occluded: [Option<f64>; 3],
    pa_mpjpe_mm: Option<f64>,
    pa_mpvpe_mm: Option<f64>,
    f5: Option<f64>,
    f15: Option<f64>,
    mpjpe_rootrel_mm: Option<f64>,
    report: MetricsReport,
}

impl Row {
    fn new(model: &str, dataset: &str, samples: usize, report: MetricsReport) -> Self {
        let p = |t: &metrics::report::PckAtThresholds| [t.thr_0_05, t.thr_0_1, t.thr_0_15];
        Row {
            model: model.to_string(),
            dataset: dataset.to_string(),
            samples,
            pck_all: p(&report.pck.all),
            pck_visible: p(&report.pck.visible),
            pck_occluded: p(&report.pck.occluded),
            pa_mpjpe_mm: report.freihand.pa_mpjpe_mm,
            pa_mpvpe_mm: report.freihand.pa_mpvpe_mm,
            f5: report.freihand.f5_aligned,
            f15: report.freihand.f15_aligned,
            mpjpe_rootrel_mm: report.hamer.mpjpe_rootrel_mm,
            report,
        }
    }
}

/// The whole output file.
#[derive(Debug, Serialize)]
struct Results {
    checkpoint: String,
    model_config: Config,
    rescale_factor: f32,
    /// Column order of `pck_*`.
    pck_thresholds: [f64; 3],
    rows: Vec<Row>,
    /// HaMeR's evaluation files scored (absent when none).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    npz: Vec<NpzInfo>,
}

/// What a `hamer-npz:` dataset was and what it gave.
#[derive(Debug, Serialize)]
struct NpzInfo {
    name: String,
    file: PathBuf,
    images: PathBuf,
    rescale_factor: f32,
    entries: usize,
    evaluated: usize,
    /// Keypoints with confidence > 0.5 (what PCK counts).
    annotated_keypoints: usize,
    predictions_file: Option<PathBuf>,
    submission: Option<Submission>,
    skipped: Vec<evaluate_npz::Skipped>,
}

/// A parsed `hamer-npz:FILE,IMAGES[,rf=R][,preds=P][,name=N]` argument.
#[derive(Debug, Clone, PartialEq)]
struct NpzSpec {
    file: PathBuf,
    images: PathBuf,
    rescale_factor: f32,
    submission: Option<Submission>,
    name: String,
}

impl NpzSpec {
    /// Parses what follows `hamer-npz:` (see the command's help for the defaults).
    fn parse(spec: &str) -> anyhow::Result<Self> {
        let mut parts = spec.split(',');
        let (Some(file), Some(images)) = (parts.next().filter(|s| !s.is_empty()), parts.next().filter(|s| !s.is_empty())) else {
            bail!("hamer-npz:{spec}: expected hamer-npz:FILE,IMAGES[,rf=R][,preds=freihand|ho3d|none][,name=N]");
        };
        let file = PathBuf::from(file);
        let file_name = file.file_name().and_then(|n| n.to_str()).unwrap_or_default().to_string();
        let lower = file_name.to_ascii_lowercase();
        let (mut name, mut rescale_factor, mut submission) = match evaluate_npz::eval_set(&file_name) {
            Some(set) => (set.name.to_string(), set.rescale_factor, set.submission),
            None => {
                let stem = file.file_stem().and_then(|n| n.to_str()).unwrap_or("npz").to_string();
                if lower.contains("freihand") {
                    (stem, -1.0, Some(Submission::Freihand))
                } else if lower.contains("ho3d") {
                    (stem, -1.0, Some(Submission::Ho3d))
                } else {
                    (stem, 2.0, None)
                }
            }
        };
        for option in parts {
            match option.split_once('=') {
                Some(("rf", v)) => {
                    rescale_factor = v.parse().map_err(|_| anyhow::anyhow!("hamer-npz:{spec}: rf={v} is not a number"))?;
                    evaluate_npz::check_rescale_factor(rescale_factor).with_context(|| format!("hamer-npz:{spec}"))?;
                }
                Some(("preds", v)) => {
                    submission = match v {
                        "freihand" => Some(Submission::Freihand),
                        "ho3d" => Some(Submission::Ho3d),
                        "none" => None,
                        other => bail!("hamer-npz:{spec}: preds={other} (expected freihand, ho3d or none)"),
                    }
                }
                Some(("name", v)) => {
                    if v.is_empty() || !v.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)) {
                        bail!("hamer-npz:{spec}: name={v} (letters, digits, '-', '_' and '.' only: it names a file)");
                    }
                    name = v.to_string();
                }
                _ => bail!("hamer-npz:{spec}: unknown option `{option}` (expected rf=R, preds=freihand|ho3d|none or name=N)"),
            }
        }
        Ok(NpzSpec { file, images: PathBuf::from(images), rescale_factor, submission, name })
    }
}

/// A `hamer-npz:` dataset, read and checked.
struct NpzSet {
    spec: NpzSpec,
    file: EvalFile,
}

const CSV_HEADER: &str = "model,dataset,samples,pck_all_0.05,pck_all_0.1,pck_all_0.15,pck_visible_0.05,pck_visible_0.1,pck_visible_0.15,pck_occluded_0.05,pck_occluded_0.1,pck_occluded_0.15,pa_mpjpe_mm,pa_mpvpe_mm,f5,f15,mpjpe_rootrel_mm";

/// A CSV field, quoted when it needs to be.
fn csv_text(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn csv(rows: &[Row]) -> String {
    let num = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x}"));
    let mut out = String::from(CSV_HEADER);
    out.push('\n');
    for r in rows {
        let mut cells = vec![
            csv_text(&r.model),
            csv_text(&r.dataset),
            r.samples.to_string(),
        ];
        for group in [&r.pck_all, &r.pck_visible, &r.pck_occluded] {
            cells.extend(group.iter().map(|v| num(*v)));
        }
        cells.extend(
            [
                r.pa_mpjpe_mm,
                r.pa_mpvpe_mm,
                r.f5,
                r.f15,
                r.mpjpe_rootrel_mm,
            ]
            .map(num),
        );
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    out
}

/// `OUT` → (`OUT.json`, `OUT.csv`); an extension `.json` / `.csv` on OUT is dropped.
fn output_paths(out: &Path) -> (PathBuf, PathBuf) {
    let stem = match out.extension().and_then(|e| e.to_str()) {
        Some("json" | "csv") => out.with_extension(""),
        _ => out.to_path_buf(),
    };
    let with = |ext: &str| {
        let mut s = stem.clone().into_os_string();
        s.push(ext);
        PathBuf::from(s)
    };
    (with(".json"), with(".csv"))
}

/// `OUT` → `OUT.<name in lower case>.json`, beside OUT.json.
fn predictions_path(out: &Path, name: &str) -> PathBuf {
    let (json, _) = output_paths(out);
    let mut s = json.with_extension("").into_os_string();
    s.push(format!(".{}.json", name.to_ascii_lowercase()));
    PathBuf::from(s)
}

/// Each `hamer-npz:` set's record and, when one is wanted, its prediction file's text.
type NpzOutputs = Vec<(NpzInfo, Option<String>)>;

/// Scores one model on every `hamer-npz:` set; the prediction files' texts when
/// `submissions`.
fn score_npz(
    model: &hamer::model::Hamer,
    label: &str,
    sets: &[NpzSet],
    batch_size: usize,
    skip_missing: bool,
    submissions: bool,
) -> anyhow::Result<(Vec<Row>, NpzOutputs)> {
    let mut rows = Vec::with_capacity(sets.len());
    let mut infos = Vec::with_capacity(sets.len());
    for set in sets {
        let t0 = std::time::Instant::now();
        let spec = &set.spec;
        let opts = NpzOptions { batch_size, rescale_factor: spec.rescale_factor, skip_missing };
        let run = evaluate_npz::predict(model, &set.file, &opts).with_context(|| format!("evaluating {label} on {}", spec.name))?;
        if spec.submission.is_some() && !run.skipped.is_empty() {
            bail!(
                "{}: {} of {} entries skipped (first: entry {}: {}); the {} prediction file needs every entry",
                spec.name,
                run.skipped.len(),
                set.file.len(),
                run.skipped[0].index,
                run.skipped[0].reason,
                spec.name
            );
        }
        let score = evaluate_npz::score_pck(&run.predictions, &run.labels).with_context(|| format!("scoring {label} on {}", spec.name))?;
        let mut report = MetricsReport::default();
        report.pck.all = score.pck.clone();
        let row = Row::new(label, &spec.name, score.samples, report);
        let pct = |v: Option<f64>| v.map_or("n/a".to_string(), |x| format!("{:.1}", 100.0 * x));
        eprintln!(
            "{label} on {} ({} of {} entries, {} skipped, {:.1} s): PCK {} / {} / {}",
            spec.name,
            score.samples,
            set.file.len(),
            run.skipped.len(),
            t0.elapsed().as_secs_f64(),
            pct(row.pck_all[0]),
            pct(row.pck_all[1]),
            pct(row.pck_all[2])
        );
        rows.push(row);
        let json = spec.submission.filter(|_| submissions).map(|s| s.json(&run.predictions));
        infos.push((
            NpzInfo {
                name: spec.name.clone(),
                file: spec.file.clone(),
                images: spec.images.clone(),
                rescale_factor: spec.rescale_factor,
                entries: set.file.len(),
                evaluated: score.samples,
                annotated_keypoints: score.annotated,
                predictions_file: None,
                submission: spec.submission,
                skipped: run.skipped,
            },
            json,
        ));
    }
    Ok((rows, infos))
}

/// What `--config` gave.
struct ConfigArg {
    model: Option<Config>,
    train: Option<TrainConfig>,
}

fn read_config_arg(arg: Option<&str>) -> anyhow::Result<ConfigArg> {
    let Some(arg) = arg else {
        return Ok(ConfigArg {
            model: None,
            train: None,
        });
    };
    if arg.ends_with(".toml") {
        let text =
            std::fs::read_to_string(arg).with_context(|| format!("reading train config {arg}"))?;
        let cfg = TrainConfig::from_toml_str(&text, arg)?;
        return Ok(ConfigArg {
            model: Some(cfg.model.clone()),
            train: Some(cfg),
        });
    }
    Ok(ConfigArg {
        model: Some(hamer::model::Config::from_name_or_file(Path::new(arg))?),
        train: None,
    })
}

/// Scores one model on every dataset.
fn score(
    model: &hamer::model::Hamer,
    label: &str,
    data: &[(String, Vec<data::sample::Sample>)],
    opts: &EvalOptions,
) -> anyhow::Result<Vec<Row>> {
    let mut rows = Vec::with_capacity(data.len());
    for (name, samples) in data {
        let t0 = std::time::Instant::now();
        let r = evaluate(model, samples, opts)
            .with_context(|| format!("evaluating {label} on {name}"))?;
        let row = Row::new(label, name, samples.len(), r.report);
        let pct = |v: Option<f64>| v.map_or("n/a".to_string(), |x| format!("{:.1}", 100.0 * x));
        eprintln!(
            "{label} on {name} ({} samples, {:.1} s): PCK all {} / {} / {}",
            samples.len(),
            t0.elapsed().as_secs_f64(),
            pct(row.pck_all[0]),
            pct(row.pck_all[1]),
            pct(row.pck_all[2])
        );
        rows.push(row);
    }
    Ok(rows)
}

/// Runs `hamer evaluate`.
pub fn run(args: EvaluateArgs) -> anyhow::Result<()> {
    if args.batch_size == 0 {
        bail!("--batch-size must be at least 1");
    }
    let device = torch_env::device::parse_device(&args.device)?;
    let given = read_config_arg(args.config.as_deref())?;
    let hands = HandModels::builtin()?;
    let hands_mean = hands.right().hands_mean.clone();

    // Read and check every input before anything is computed or written.
    let mut data = Vec::with_capacity(args.datasets.len());
    let mut npz_sets: Vec<NpzSet> = Vec::new();
    for arg in &args.datasets {
        // HaMeR's evaluation files are read here, not by the shared dataset readers: their
        // entries are cropped by the official loader's rules and scored by eval.py's.
        if let Some(rest) = arg.strip_prefix("hamer-npz:") {
            let spec = NpzSpec::parse(rest)?;
            let file = EvalFile::open(&spec.file, &spec.images).with_context(|| format!("loading evaluation dataset {arg}"))?;
            let (_, skipped) = evaluate_npz::check_images(&file, args.skip_missing).with_context(|| format!("loading evaluation dataset {arg}"))?;
            if spec.submission.is_some() && !skipped.is_empty() {
                bail!(
                    "loading evaluation dataset {arg}: {} of {} images missing (first: entry {}: {}); the {} prediction file needs every entry",
                    skipped.len(),
                    file.len(),
                    skipped[0].index,
                    skipped[0].reason,
                    spec.name
                );
            }
            let taken = data.iter().map(|(n, _): &(String, _)| n.as_str()).chain(npz_sets.iter().map(|s| s.spec.name.as_str())).any(|n| n == spec.name);
            if taken {
                bail!("two datasets are named {}: pass name=N to one of them", spec.name);
            }
            npz_sets.push(NpzSet { spec, file });
            continue;
        }
        let spec = DataSpec::parse(arg)?;
        let samples = spec
            .load(Purpose::Evaluate, args.skip_missing, &hands_mean)
            .with_context(|| format!("loading evaluation dataset {arg}"))?;
        data.push((spec.name(), samples));
    }
    // The run's train config: --config, else config.toml beside the checkpoint. It gives
    // the box padding the run was trained with and what the baseline is built from.
    let beside = args.checkpoint.parent().map(|d| RunDir::new(d).config()).filter(|p| p.is_file());
    let run_cfg = match (&given.train, &beside) {
        (Some(cfg), _) => Some(cfg.clone()),
        (None, Some(path)) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            Some(TrainConfig::from_toml_str(&text, &path.display().to_string())?)
        }
        (None, None) => None,
    };
    let baseline = if args.baseline_mean_pose {
        let train_arg = args
            .train_data
            .as_deref()
            .context("--baseline-mean-pose needs --train-data")?;
        let train_cfg = run_cfg.as_ref().with_context(|| {
            format!(
                "the mean-pose baseline needs the run's train config: no config.toml beside {}; pass --config RUNDIR/config.toml",
                args.checkpoint.display()
            )
        })?;
        subset::check_fraction(args.data_fraction).with_context(|| format!("--data-fraction {}", args.data_fraction))?;
        let train_set = DataSpec::parse(train_arg)?
            .load(Purpose::Train, args.skip_missing, &hands_mean)
            .with_context(|| format!("loading the baseline's training data {train_arg}"))?;
        let subset = Subset::fraction(train_set.len(), args.data_fraction, train_cfg.seed)?;
        // The run's summary says what it trained on; a baseline of other samples would
        // not be the run's.
        if let Some(run) = args.checkpoint.parent().map(RunDir::new).filter(|r| r.summary().is_file()) {
            let trained = run.read_summary()?;
            let mine = subset.record();
            if (trained.train_samples, &trained.subset_digest) != (mine.samples, &mine.digest) {
                bail!(
                    "the baseline's subset of {train_arg} ({mine}) is not the one the run trained on ({} samples, digest {}, in {}); pass the run's training data and --data-fraction",
                    trained.train_samples,
                    &trained.subset_digest[..trained.subset_digest.len().min(12)],
                    run.summary().display()
                );
            }
        }
        Some(
            mean_pose_model(&train_cfg.model, hands.right(), &train_set, subset.indices(), train_cfg.rescale_factor, device)
                .context("building the mean-pose baseline")?,
        )
    } else {
        None
    };
    let model = checkpoint::load(
        &args.checkpoint,
        given.model.as_ref(),
        hands.right(),
        device,
    )
    .with_context(|| format!("loading {}", args.checkpoint.display()))?;
    let rescale_factor = args
        .rescale_factor
        .or(run_cfg.as_ref().map(|t| t.rescale_factor))
        .unwrap_or(2.0);
    if !(rescale_factor.is_finite() && rescale_factor > 0.0) {
        bail!("--rescale-factor must be positive, got {rescale_factor}");
    }
    let opts = EvalOptions {
        batch_size: args.batch_size,
        rescale_factor,
    };

    let label = args.checkpoint.display().to_string();
    let mut rows = score(&model, &label, &data, &opts)?;
    let (npz_rows, npz_infos) = score_npz(&model, &label, &npz_sets, args.batch_size, args.skip_missing, true)?;
    rows.extend(npz_rows);
    if let Some(b) = &baseline {
        rows.extend(score(b, "mean_pose", &data, &opts)?);
        rows.extend(score_npz(b, "mean_pose", &npz_sets, args.batch_size, args.skip_missing, false)?.0);
    }
    let mut npz = Vec::with_capacity(npz_infos.len());
    let mut prediction_files = Vec::new();
    for (mut info, json) in npz_infos {
        if let Some(json) = json {
            let path = predictions_path(&args.out, &info.name);
            info.predictions_file = Some(path.clone());
            prediction_files.push((path, json));
        }
        npz.push(info);
    }
    let results = Results {
        checkpoint: label,
        model_config: model.config().resolved(),
        rescale_factor,
        pck_thresholds: [0.05, 0.1, 0.15],
        rows,
        npz,
    };
    let (json_path, csv_path) = output_paths(&args.out);
    if let Some(dir) = json_path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut json = serde_json::to_string_pretty(&results)?;
    json.push('\n');
    let table = csv(&results.rows);
    for (path, text) in &prediction_files {
        outfile::write(path, text)?;
        println!("wrote predictions {}", path.display());
    }
    outfile::write(&json_path, json)?;
    outfile::write(&csv_path, &table)?;
    print!("{table}");
    println!("wrote {} and {}", json_path.display(), csv_path.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_paths_add_both_extensions() {
        let check = |out: &str, json: &str, csv: &str| {
            assert_eq!(
                output_paths(Path::new(out)),
                (PathBuf::from(json), PathBuf::from(csv)),
                "{out}"
            );
        };
        check("results", "results.json", "results.csv");
        check("r/tiny.json", "r/tiny.json", "r/tiny.csv");
        check("r/v1.2", "r/v1.2.json", "r/v1.2.csv");
    }

    #[test]
    fn npz_specs_default_from_the_papers_file_names() {
        let check = |arg: &str, name: &str, rf: f32, submission: Option<Submission>| {
            let spec = NpzSpec::parse(arg).unwrap();
            assert_eq!((spec.name.as_str(), spec.rescale_factor, spec.submission), (name, rf, submission), "{arg}");
        };
        check("d/freihand_val.npz,img", "FREIHAND-VAL", -1.0, Some(Submission::Freihand));
        check("d/ho3d_val.npz,img", "HO3D-VAL", -1.0, Some(Submission::Ho3d));
        check("d/TEST_newdays_img_vis.npz,img", "NEWDAYS-TEST-VIS", 2.0, None);
        check("d/TEST_epick_img_occ.npz,img", "EPICK-TEST-OCC", 2.0, None);
        check("d/my_freihand_subset.npz,img", "my_freihand_subset", -1.0, Some(Submission::Freihand));
        check("d/eval.npz,img", "eval", 2.0, None);
        check("d/eval.npz,img,rf=-1,preds=ho3d,name=tiny-ho3d", "tiny-ho3d", -1.0, Some(Submission::Ho3d));
        check("d/freihand_val.npz,img,preds=none,rf=1.5", "FREIHAND-VAL", 1.5, None);
        let spec = NpzSpec::parse("d/eval.npz,imgs").unwrap();
        assert_eq!((spec.file, spec.images), (PathBuf::from("d/eval.npz"), PathBuf::from("imgs")));
    }

    #[test]
    fn bad_npz_specs_name_what_is_wrong() {
        let err = |arg: &str| format!("{:#}", NpzSpec::parse(arg).unwrap_err());
        assert!(err("d/eval.npz").contains("expected hamer-npz:FILE,IMAGES"));
        assert!(err("d/eval.npz,img,rf=0").contains("positive or -1"));
        assert!(err("d/eval.npz,img,rf=two").contains("rf=two is not a number"));
        assert!(err("d/eval.npz,img,preds=coco").contains("preds=coco"));
        assert!(err("d/eval.npz,img,name=a/b").contains("name=a/b"));
        assert!(err("d/eval.npz,img,scale=3").contains("unknown option `scale=3`"));
    }

    #[test]
    fn prediction_files_sit_beside_the_table() {
        assert_eq!(predictions_path(Path::new("r/hamer"), "FREIHAND-VAL"), PathBuf::from("r/hamer.freihand-val.json"));
        assert_eq!(predictions_path(Path::new("r/hamer.json"), "HO3D-VAL"), PathBuf::from("r/hamer.ho3d-val.json"));
    }

    #[test]
    fn csv_quotes_names_with_commas() {
        assert_eq!(csv_text("hint:a,b"), "\"hint:a,b\"");
        assert_eq!(csv_text("studio"), "studio");
    }
}
