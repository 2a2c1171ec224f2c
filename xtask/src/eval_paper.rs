//! `cargo xtask eval-paper`: the paper's evaluation (Tables 1–3 of Pavlakos et al.,
//! arXiv:2312.05251) of a checkpoint on HaMeR's own evaluation files, with the paper's
//! HaMeR numbers beside ours.
//!
//! The sets are those of HaMeR's `hamer/configs/datasets_eval.yaml` (file names in
//! `hamer_evaluation_data/`) and `eval.py`: FreiHAND and HO3Dv2 (their ground truth is
//! held by the benchmark servers, so our side is the prediction file `hamer evaluate`
//! writes for them) and the nine HInt files (New Days, VISOR = EPIC-Kitchens, Ego4D, each
//! all / visible / occluded, scored here by PCK). Every set whose npz is in `--data` and
//! whose image folder was given with `--images` is evaluated in one `hamer evaluate` run
//! (release build); the others are listed as skipped, and no set at all is an error.
//! `--freihand-gt ROOT` (the FreiHAND_pub_v2_eval folder, with its public evaluation
//! labels) also scores FreiHAND here (`hamer evaluate --dataset freihand-evaluation:ROOT`:
//! PA-MPJPE, PA-MPVPE, F@5, F@15 after Procrustes alignment, FreiHAND's protocol).
//!
//! Writes `OUT/eval.{json,csv}` (hamer evaluate's table), `OUT/eval.freihand-val.json` and
//! `OUT/eval.ho3d-val.json` (the servers' prediction files) and `OUT/tables.md` (the
//! tables, also printed). The xtask reads hamer evaluate's CSV (xtask has no JSON parser
//! and needs none: every number of the tables is a CSV column).
//!
//! ```text
//! cargo xtask eval-paper --checkpoint hamer.safetensors --data hamer_evaluation_data \
//!     --images freihand=FreiHAND_pub_v2_eval/evaluation/rgb --images ho3d=HO3D_v2/evaluation \
//!     --images newdays=HInt/TEST_newdays_img --images epick=HInt/TEST_epick_img \
//!     --images ego4d=HInt/TEST_ego4d_img --device cuda --out results/paper
//! ```
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::setup;
use crate::shell::{cargo, project_root, run_echo};

const USAGE: &str = "\
usage: cargo xtask eval-paper --checkpoint FILE [--config FILE|PRESET] --data hamer_evaluation_data/
           --images NAME=DIR [--images NAME=DIR ...] [--freihand-gt FreiHAND_pub_v2_eval]
           [--device cpu|cuda|cuda:N] [--batch-size N] [--skip-missing] --out DIR
  NAME: freihand, ho3d, newdays, epick, ego4d (the image folders of datasets_eval.yaml:
        FreiHAND_pub_v2_eval/evaluation/rgb, HO3D_v2/evaluation, HInt's TEST_<name>_img)
  writes DIR/eval.json, DIR/eval.csv, DIR/eval.freihand-val.json, DIR/eval.ho3d-val.json
  and DIR/tables.md (Tables 1-3 of the paper with its HaMeR numbers beside ours)";

/// A HInt subset.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Subset {
    All,
    Visible,
    Occluded,
}

/// What a set is scored as.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Freihand,
    Ho3d,
    /// HInt: the dataset's column group (index into [`HINT_DATASETS`]) and subset.
    Hint(usize, Subset),
}

/// One set of `datasets_eval.yaml`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct EvalSet {
    /// eval.py's name; `hamer evaluate` names the row so for these file names.
    name: &'static str,
    file: &'static str,
    /// The `--images NAME=DIR` that holds its images.
    images: &'static str,
    kind: Kind,
}

/// HInt's three sources as the paper's Table 3 names them, with their image key.
const HINT_DATASETS: [(&str, &str); 3] = [("New Days", "newdays"), ("VISOR", "epick"), ("Ego4D", "ego4d")];

const fn hint(name: &'static str, file: &'static str, images: &'static str, d: usize, s: Subset) -> EvalSet {
    EvalSet { name, file, images, kind: Kind::Hint(d, s) }
}

/// The paper's evaluation list (geopavlakos/hamer `hamer/configs/datasets_eval.yaml`).
const EVAL_SETS: [EvalSet; 11] = [
    EvalSet { name: "FREIHAND-VAL", file: "freihand_val.npz", images: "freihand", kind: Kind::Freihand },
    EvalSet { name: "HO3D-VAL", file: "ho3d_val.npz", images: "ho3d", kind: Kind::Ho3d },
    hint("NEWDAYS-TEST-ALL", "TEST_newdays_img_all.npz", "newdays", 0, Subset::All),
    hint("NEWDAYS-TEST-VIS", "TEST_newdays_img_vis.npz", "newdays", 0, Subset::Visible),
    hint("NEWDAYS-TEST-OCC", "TEST_newdays_img_occ.npz", "newdays", 0, Subset::Occluded),
    hint("EPICK-TEST-ALL", "TEST_epick_img_all.npz", "epick", 1, Subset::All),
    hint("EPICK-TEST-VIS", "TEST_epick_img_vis.npz", "epick", 1, Subset::Visible),
    hint("EPICK-TEST-OCC", "TEST_epick_img_occ.npz", "epick", 1, Subset::Occluded),
    hint("EGO4D-TEST-ALL", "TEST_ego4d_img_all.npz", "ego4d", 2, Subset::All),
    hint("EGO4D-TEST-VIS", "TEST_ego4d_img_vis.npz", "ego4d", 2, Subset::Visible),
    hint("EGO4D-TEST-OCC", "TEST_ego4d_img_occ.npz", "ego4d", 2, Subset::Occluded),
];

/// HaMeR's row of Table 1 (FreiHAND): PA-MPJPE, PA-MPVPE (mm), F@5, F@15.
/// arXiv:2312.05251v1, Table 1 (the same numbers as quoted by later comparisons).
const PAPER_FREIHAND: [Option<f64>; 4] = [Some(6.0), Some(5.7), Some(0.785), Some(0.990)];

/// HaMeR's row of Table 2 (HO3Dv2): PA-MPJPE, PA-MPVPE (mm), F@5, F@15, AUC_J, AUC_V.
/// arXiv:2312.05251v1, Table 2 (as WiLoR's HO3Dv2 table quotes it).
const PAPER_HO3D: [Option<f64>; 6] = [Some(7.7), Some(7.9), Some(0.635), Some(0.980), Some(0.846), Some(0.841)];

/// HaMeR's row of Table 3 (HInt), PCK in % at 0.05 / 0.1 / 0.15, per dataset of
/// [`HINT_DATASETS`] and subset (all, visible, occluded). arXiv:2312.05251v1, Table 3.
/// Only New Days / All is transcribed (48.0 / 78.0 / 88.8, also the HaMeR row of Table 5);
/// the stored copy of the paper page could not be read past its opening, so the other
/// cells are `None` (printed `?`) until they are copied from the paper.
const PAPER_HINT: [[[Option<f64>; 3]; 3]; 3] = {
    const N: [Option<f64>; 3] = [None; 3];
    [[[Some(48.0), Some(78.0), Some(88.8)], N, N], [N, N, N], [N, N, N]]
};

/// The parsed command line.
#[derive(Debug, Default)]
struct Args {
    checkpoint: Option<PathBuf>,
    config: Option<String>,
    data: Option<PathBuf>,
    images: BTreeMap<String, PathBuf>,
    freihand_gt: Option<PathBuf>,
    device: Option<String>,
    batch_size: Option<String>,
    skip_missing: bool,
    out: Option<PathBuf>,
}

fn parse(args: &[String]) -> Result<Option<Args>> {
    let mut a = Args::default();
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        if matches!(flag.as_str(), "-h" | "--help") {
            println!("{USAGE}");
            return Ok(None);
        }
        if flag == "--skip-missing" {
            a.skip_missing = true;
            continue;
        }
        let value = it.next().with_context(|| format!("{flag} needs a value\n{USAGE}"))?;
        match flag.as_str() {
            "--checkpoint" => a.checkpoint = Some(value.into()),
            "--config" => a.config = Some(value.clone()),
            "--data" => a.data = Some(value.into()),
            "--freihand-gt" => a.freihand_gt = Some(value.into()),
            "--device" => a.device = Some(value.clone()),
            "--batch-size" => a.batch_size = Some(value.clone()),
            "--out" => a.out = Some(value.into()),
            "--images" => {
                let Some((name, dir)) = value.split_once('=') else {
                    bail!("--images {value}: expected NAME=DIR\n{USAGE}");
                };
                let name = name.to_ascii_lowercase();
                if !EVAL_SETS.iter().any(|s| s.images == name) {
                    bail!("--images {value}: unknown name `{name}` (expected freihand, ho3d, newdays, epick or ego4d)");
                }
                a.images.insert(name, dir.into());
            }
            other => bail!("unknown argument `{other}`\n{USAGE}"),
        }
    }
    Ok(Some(a))
}

/// Sets to run, each with its image folder.
type Found = Vec<(EvalSet, PathBuf)>;
/// Sets not run, each with why.
type Skipped = Vec<(EvalSet, String)>;

/// The sets to run (with their image folders) and those skipped (with why).
fn find_sets(data: &Path, images: &BTreeMap<String, PathBuf>) -> (Found, Skipped) {
    let (mut found, mut skipped) = (Vec::new(), Vec::new());
    for set in EVAL_SETS {
        let npz = data.join(set.file);
        if !npz.is_file() {
            skipped.push((set, format!("no {}", npz.display())));
        } else if let Some(dir) = images.get(set.images) {
            found.push((set, dir.clone()));
        } else {
            skipped.push((set, format!("no --images {}=DIR", set.images)));
        }
    }
    (found, skipped)
}

/// A CSV line's fields (RFC 4180 quoting, as hamer evaluate writes names with commas).
fn csv_fields(line: &str) -> Vec<String> {
    let (mut fields, mut cur, mut quoted, mut chars) = (Vec::new(), String::new(), false, line.chars().peekable());
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => fields.push(std::mem::take(&mut cur)),
            _ => cur.push(c),
        }
    }
    fields.push(cur);
    fields
}

/// hamer evaluate's CSV as dataset → column → value (empty cells absent).
fn read_table(csv: &str) -> Result<BTreeMap<String, BTreeMap<String, f64>>> {
    let mut lines = csv.lines();
    let header = csv_fields(lines.next().context("empty CSV")?);
    let col = |name: &str| header.iter().position(|h| h == name).with_context(|| format!("the CSV has no column {name}"));
    let dataset = col("dataset")?;
    let model = col("model")?;
    let mut out = BTreeMap::new();
    for line in lines.filter(|l| !l.is_empty()) {
        let f = csv_fields(line);
        // Rows of the checkpoint only (a mean-pose baseline would be model `mean_pose`).
        if f.get(model).is_some_and(|m| m == "mean_pose") {
            continue;
        }
        let mut values = BTreeMap::new();
        for (h, v) in header.iter().zip(&f) {
            if let Ok(x) = v.parse::<f64>() {
                values.insert(h.clone(), x);
            }
        }
        out.insert(f.get(dataset).cloned().unwrap_or_default(), values);
    }
    Ok(out)
}

fn cell(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "?".to_string(), |x| format!("{x:.digits$}"))
}

/// The three tables as markdown. `table` is hamer evaluate's CSV read by [`read_table`];
/// `out` names the prediction files; `skipped` the sets not run.
fn render(table: &BTreeMap<String, BTreeMap<String, f64>>, out: &Path, ran: &[EvalSet], skipped: &[(EvalSet, String)]) -> String {
    let mut md = String::from("# HaMeR's evaluation (arXiv:2312.05251, Tables 1-3): the paper's HaMeR and this checkpoint\n\n");
    let ran_kind = |k: Kind| ran.iter().any(|s| s.kind == k);
    let fh_local = table.iter().find(|(name, _)| name.starts_with("freihand-evaluation:"));

    md.push_str("## Table 1: FreiHAND\n\n| | PA-MPJPE (mm) ↓ | PA-MPVPE (mm) ↓ | F@5 ↑ | F@15 ↑ |\n|---|---|---|---|---|\n");
    md.push_str(&format!(
        "| HaMeR (paper) | {} | {} | {} | {} |\n",
        cell(PAPER_FREIHAND[0], 1),
        cell(PAPER_FREIHAND[1], 1),
        cell(PAPER_FREIHAND[2], 3),
        cell(PAPER_FREIHAND[3], 3)
    ));
    if let Some((name, v)) = fh_local {
        let g = |c: &str| v.get(c).copied();
        md.push_str(&format!("| ours ({name}) | {} | {} | {} | {} |\n", cell(g("pa_mpjpe_mm"), 1), cell(g("pa_mpvpe_mm"), 1), cell(g("f5"), 3), cell(g("f15"), 3)));
    }
    if ran_kind(Kind::Freihand) {
        md.push_str(&format!("\nOurs for the server: `{}` (FREIHAND-VAL predictions; FreiHAND's server scores them).\n", predictions_file(out, "FREIHAND-VAL").display()));
    } else if fh_local.is_none() {
        md.push_str("\nOurs: not run.\n");
    }

    md.push_str("\n## Table 2: HO3Dv2\n\n| | PA-MPJPE (mm) ↓ | PA-MPVPE (mm) ↓ | F@5 ↑ | F@15 ↑ | AUC_J ↑ | AUC_V ↑ |\n|---|---|---|---|---|---|---|\n");
    let p = PAPER_HO3D;
    md.push_str(&format!(
        "| HaMeR (paper) | {} | {} | {} | {} | {} | {} |\n",
        cell(p[0], 1),
        cell(p[1], 1),
        cell(p[2], 3),
        cell(p[3], 3),
        cell(p[4], 3),
        cell(p[5], 3)
    ));
    if ran_kind(Kind::Ho3d) {
        md.push_str(&format!("\nOurs for the server: `{}` (HO3D-VAL predictions in HO3D's joint order and OpenGL axes; the HO3D server scores them).\n", predictions_file(out, "HO3D-VAL").display()));
    } else {
        md.push_str("\nOurs: not run.\n");
    }

    md.push_str("\n## Table 3: HInt, PCK (%) at 0.05 / 0.1 / 0.15 of the box\n");
    for (d, (label, _)) in HINT_DATASETS.iter().enumerate() {
        md.push_str(&format!("\n### {label}\n\n| | All @0.05 | @0.1 | @0.15 | Visible @0.05 | @0.1 | @0.15 | Occluded @0.05 | @0.1 | @0.15 |\n|---|---|---|---|---|---|---|---|---|---|\n"));
        let paper: Vec<String> = PAPER_HINT[d].iter().flatten().map(|v| cell(*v, 1)).collect();
        md.push_str(&format!("| HaMeR (paper) | {} |\n", paper.join(" | ")));
        let mut ours = Vec::with_capacity(9);
        for subset in [Subset::All, Subset::Visible, Subset::Occluded] {
            let set = EVAL_SETS.iter().find(|s| s.kind == Kind::Hint(d, subset)).expect("every HInt cell has a set");
            let row = table.get(set.name);
            for c in ["pck_all_0.05", "pck_all_0.1", "pck_all_0.15"] {
                ours.push(match row {
                    Some(r) => r.get(c).map_or_else(|| "null".to_string(), |v| format!("{:.1}", 100.0 * v)),
                    None => "–".to_string(),
                });
            }
        }
        md.push_str(&format!("| ours | {} |\n", ours.join(" | ")));
    }
    md.push_str("\nVisible and Occluded are the PCK over all annotated keypoints of HInt's `_vis` and `_occ` files. `?`: the paper's value is not transcribed here; `–`: the set was not run; `null`: no keypoint annotated.\n");
    if !skipped.is_empty() {
        md.push_str("\nSkipped:\n");
        for (set, why) in skipped {
            md.push_str(&format!("- {} ({}): {why}\n", set.name, set.file));
        }
    }
    md
}

/// `hamer evaluate --out OUT/eval` writes `OUT/eval.<name in lower case>.json`.
fn predictions_file(out: &Path, name: &str) -> PathBuf {
    out.join(format!("eval.{}.json", name.to_ascii_lowercase()))
}

pub fn run(args: &[String]) -> Result<()> {
    let Some(a) = parse(args)? else { return Ok(()) };
    let (Some(checkpoint), Some(data), Some(out)) = (&a.checkpoint, &a.data, &a.out) else {
        bail!("--checkpoint, --data and --out are required\n{USAGE}");
    };
    if !checkpoint.is_file() {
        bail!("checkpoint {} does not exist", checkpoint.display());
    }
    if !data.is_dir() {
        bail!("--data {}: not a folder", data.display());
    }
    let (found, skipped) = find_sets(data, &a.images);
    for (set, why) in &skipped {
        eprintln!("xtask: skipping {}: {why}", set.name);
    }
    if found.is_empty() && a.freihand_gt.is_none() {
        bail!("none of the paper's evaluation sets can be run from {} with the --images given (see the skipped list above)", data.display());
    }
    setup::torch(setup::Mode::IfNeeded)?;
    let root = project_root();
    let mut cmd = cargo();
    cmd.current_dir(&root).args(["run", "--release", "--quiet", "-p", "hamer", "--", "evaluate", "--checkpoint"]).arg(checkpoint);
    for (set, images) in &found {
        let mut spec = std::ffi::OsString::from("hamer-npz:");
        spec.push(data.join(set.file));
        spec.push(",");
        spec.push(images);
        cmd.arg("--dataset").arg(spec);
    }
    if let Some(gt) = &a.freihand_gt {
        let mut spec = std::ffi::OsString::from("freihand-evaluation:");
        spec.push(gt);
        cmd.arg("--dataset").arg(spec);
    }
    for (flag, value) in [("--config", &a.config), ("--device", &a.device), ("--batch-size", &a.batch_size)] {
        if let Some(v) = value {
            cmd.args([flag, v]);
        }
    }
    if a.skip_missing {
        cmd.arg("--skip-missing");
    }
    cmd.arg("--out").arg(out.join("eval"));
    run_echo(&mut cmd)?;
    let csv_path = out.join("eval.csv");
    let csv = std::fs::read_to_string(&csv_path).with_context(|| format!("reading {}", csv_path.display()))?;
    let table = read_table(&csv).with_context(|| format!("reading {}", csv_path.display()))?;
    let ran: Vec<EvalSet> = found.iter().map(|(s, _)| *s).collect();
    let md = render(&table, out, &ran, &skipped);
    print!("{md}");
    let tables = out.join("tables.md");
    outfile::write(&tables, &md)?;
    eprintln!("xtask: wrote {}", tables.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "model,dataset,samples,pck_all_0.05,pck_all_0.1,pck_all_0.15,pck_visible_0.05,pck_visible_0.1,pck_visible_0.15,pck_occluded_0.05,pck_occluded_0.1,pck_occluded_0.15,pa_mpjpe_mm,pa_mpvpe_mm,f5,f15,mpjpe_rootrel_mm";

    #[test]
    fn sets_are_found_by_npz_and_image_folder() {
        let dir = tempfile::tempdir().unwrap();
        for f in ["TEST_newdays_img_all.npz", "TEST_newdays_img_occ.npz", "freihand_val.npz", "TEST_ego4d_img_vis.npz"] {
            std::fs::write(dir.path().join(f), b"").unwrap();
        }
        let images: BTreeMap<String, PathBuf> = [("newdays".to_string(), PathBuf::from("/img/nd")), ("freihand".to_string(), PathBuf::from("/img/fh"))].into();
        let (found, skipped) = find_sets(dir.path(), &images);
        let names: Vec<&str> = found.iter().map(|(s, _)| s.name).collect();
        assert_eq!(names, ["FREIHAND-VAL", "NEWDAYS-TEST-ALL", "NEWDAYS-TEST-OCC"]);
        assert_eq!(found[1].1, PathBuf::from("/img/nd"));
        assert_eq!(skipped.len(), 8);
        let why: BTreeMap<&str, &str> = skipped.iter().map(|(s, w)| (s.name, w.as_str())).collect();
        assert_eq!(why["EGO4D-TEST-VIS"], "no --images ego4d=DIR");
        assert!(why["HO3D-VAL"].starts_with("no ") && why["HO3D-VAL"].ends_with("ho3d_val.npz"), "{}", why["HO3D-VAL"]);
        assert!(!why.contains_key("NEWDAYS-TEST-ALL"));
    }

    #[test]
    fn images_names_are_checked() {
        let args: Vec<String> = ["--images", "visor=/x"].iter().map(|s| s.to_string()).collect();
        assert!(parse(&args).unwrap_err().to_string().contains("unknown name `visor`"));
        let args: Vec<String> = ["--images", "EPICK=/x", "--skip-missing", "--out", "o"].iter().map(|s| s.to_string()).collect();
        let a = parse(&args).unwrap().unwrap();
        assert_eq!(a.images["epick"], PathBuf::from("/x"));
        assert!(a.skip_missing);
    }

    #[test]
    fn csv_quoting_is_undone() {
        assert_eq!(csv_fields("\"a,b\",c,\"say \"\"hi\"\"\",,"), ["a,b", "c", "say \"hi\"", "", ""]);
    }

    #[test]
    fn tables_put_our_numbers_beside_the_papers() {
        let csv = format!(
            "{HEADER}\n\
             ck.safetensors,NEWDAYS-TEST-ALL,100,0.5,0.75,0.875,,,,,,,,,,,\n\
             ck.safetensors,NEWDAYS-TEST-OCC,40,0.25,,0.625,,,,,,,,,,,\n\
             mean_pose,NEWDAYS-TEST-ALL,100,0.01,0.02,0.03,,,,,,,,,,,\n\
             \"ck.safetensors\",freihand-evaluation:FreiHAND_pub_v2_eval,3960,,,,,,,,,,6.25,5.5,0.75,0.875,9.0\n"
        );
        let table = read_table(&csv).unwrap();
        let ran: Vec<EvalSet> = EVAL_SETS.iter().filter(|s| matches!(s.name, "FREIHAND-VAL" | "NEWDAYS-TEST-ALL" | "NEWDAYS-TEST-OCC")).copied().collect();
        let skipped = vec![(EVAL_SETS[1], "no d/ho3d_val.npz".to_string())];
        let md = render(&table, Path::new("res"), &ran, &skipped);
        let lines: Vec<&str> = md.lines().collect();
        let after = |heading: &str, n: usize| -> &str {
            let i = lines.iter().position(|l| *l == heading).unwrap_or_else(|| panic!("no {heading} in\n{md}"));
            lines[i + n]
        };
        // Table 1: the paper's row, ours scored locally, the server file.
        assert_eq!(after("## Table 1: FreiHAND", 4), "| HaMeR (paper) | 6.0 | 5.7 | 0.785 | 0.990 |");
        assert_eq!(after("## Table 1: FreiHAND", 5), "| ours (freihand-evaluation:FreiHAND_pub_v2_eval) | 6.2 | 5.5 | 0.750 | 0.875 |");
        assert!(md.contains("`res/eval.freihand-val.json` (FREIHAND-VAL predictions"), "{md}");
        // Table 2: the paper's row; ours not run.
        assert_eq!(after("## Table 2: HO3Dv2", 4), "| HaMeR (paper) | 7.7 | 7.9 | 0.635 | 0.980 | 0.846 | 0.841 |");
        assert_eq!(after("## Table 2: HO3Dv2", 6), "Ours: not run.");
        // Table 3: New Days with our All and Occluded sets (a null cell where the CSV is empty),
        // Visible not run; the baseline row is not ours.
        assert_eq!(after("### New Days", 4), "| HaMeR (paper) | 48.0 | 78.0 | 88.8 | ? | ? | ? | ? | ? | ? |");
        assert_eq!(after("### New Days", 5), "| ours | 50.0 | 75.0 | 87.5 | – | – | – | 25.0 | null | 62.5 |");
        assert_eq!(after("### Ego4D", 5), "| ours | – | – | – | – | – | – | – | – | – |");
        assert!(md.ends_with("Skipped:\n- HO3D-VAL (ho3d_val.npz): no d/ho3d_val.npz\n"), "{md}");
    }

    #[test]
    fn the_list_is_datasets_eval_yaml() {
        assert_eq!(EVAL_SETS.len(), 11);
        assert_eq!(EVAL_SETS.iter().filter(|s| matches!(s.kind, Kind::Hint(..))).count(), 9);
        for (d, (_, images)) in HINT_DATASETS.iter().enumerate() {
            for (subset, suffix) in [(Subset::All, "all"), (Subset::Visible, "vis"), (Subset::Occluded, "occ")] {
                let set = EVAL_SETS.iter().find(|s| s.kind == Kind::Hint(d, subset)).unwrap();
                assert_eq!(set.file, format!("TEST_{images}_img_{suffix}.npz"));
                assert_eq!(set.images, *images);
            }
        }
    }
}
