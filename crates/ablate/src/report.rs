//! Report writers for the ablation grid: `report.md`, `table.tex` and
//! `results.csv`, all from one [`GridReport`], so the three always agree.
//!
//! The layout follows Table 5 of the HaMeR paper (Pavlakos et al., CVPR 2024):
//! one row per cell (base design, + large data, + large model, HaMeR), one
//! column group per in-the-wild test domain with PCK at 0.05 / 0.1 / 0.15 of
//! the (unexpanded) hand-box size, and separate blocks for all, visible and
//! occluded joints. The studio domain adds the 3D errors (PA-MPJPE, PA-MPVPE,
//! F@5mm, F@15mm) that the paper reports on FreiHAND.
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

/// PCK thresholds, as fractions of the unexpanded box size (HInt's protocol).
pub const PCK_THRESHOLDS: [&str; 3] = ["0.05", "0.1", "0.15"];
/// Joint subsets of HInt's protocol, in the order the report prints them.
pub const SUBSETS: [&str; 3] = ["all", "visible", "occluded"];

/// PCK at the three thresholds; `None` where undefined (e.g. no occluded joint).
pub type Pck3 = [Option<f64>; 3];

/// One domain's PCK over the three joint subsets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DomainPck {
    pub domain: String,
    pub all: Pck3,
    pub visible: Pck3,
    pub occluded: Pck3,
}

impl DomainPck {
    pub fn subset(&self, name: &str) -> Option<&Pck3> {
        match name {
            "all" => Some(&self.all),
            "visible" => Some(&self.visible),
            "occluded" => Some(&self.occluded),
            _ => None,
        }
    }
}

/// 3D errors on the studio domain (mm for the errors, fractions for F-scores).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Studio3d {
    pub pa_mpjpe_mm: Option<f64>,
    pub pa_mpvpe_mm: Option<f64>,
    pub f5: Option<f64>,
    pub f15: Option<f64>,
}

/// Everything measured for one cell of the grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellResult {
    /// Row label, e.g. "Base design".
    pub row: String,
    /// Backbone preset name, e.g. "resnet50_w0.25".
    pub backbone: String,
    /// Fraction of the training set used.
    pub data_fraction: f64,
    pub train_samples: usize,
    pub steps: usize,
    pub seed: u64,
    /// Training wall-clock of the call that finished the cell (for a resumed cell, the
    /// resumed part only).
    pub wall_clock_s: f64,
    /// The step a resumed cell continued from (`None`: trained in one call).
    #[serde(default)]
    pub resumed_from: Option<usize>,
    pub wild: Vec<DomainPck>,
    pub studio: Studio3d,
}

/// The whole grid plus the facts the report states about it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridReport {
    pub preset: String,
    pub synthetic: bool,
    /// What the cells trained on when it is not the synthetic world (`--data`: HaMeR's
    /// released mixture, described).
    #[serde(default)]
    pub training_data: Option<String>,
    /// Seeds per cell (`--seeds`; 1 for older reports).
    #[serde(default = "one_seed")]
    pub seeds: usize,
    /// The cells of the seed indices after the first (`cells` holds the first's), in seed
    /// order, four per seed.
    #[serde(default)]
    pub other_seeds: Vec<CellResult>,
    pub commit: Option<String>,
    /// The machine the call ran on and libtorch's CPU kernels
    /// ([`torch_env::cpu`]: numbers are reproducible on the same kernels).
    #[serde(default)]
    pub machine: Option<String>,
    /// Wall-clock of the call that wrote the report.
    pub total_wall_clock_s: f64,
    /// Rows whose finished cell was re-used from an earlier call (`--resume`).
    #[serde(default)]
    pub reused_rows: Vec<String>,
    /// The 2D keypoint pretraining runs the cells' backbones start from (none
    /// when the preset has no `[pretrain]` section).
    #[serde(default)]
    pub pretraining: Vec<PretrainResult>,
    /// The mean-pose baseline (untrained model outputting the mean parameters).
    pub baseline: Option<CellResult>,
    pub cells: Vec<CellResult>,
    /// Paired-bootstrap comparisons on the "all joints" columns: every cell against the
    /// baseline and every later cell against the base design (empty: not computed).
    #[serde(default)]
    pub comparisons: Vec<Comparison>,
    /// Resamples of the test images behind each comparison's interval.
    #[serde(default)]
    pub bootstrap_resamples: usize,
}

/// `row` against `against` on one column (domain, threshold) of the "all joints" block.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Comparison {
    pub row: String,
    pub against: String,
    pub domain: String,
    /// Index into [`PCK_THRESHOLDS`].
    pub threshold: usize,
    /// Test images of the domain.
    pub images: usize,
    /// PCK(row) - PCK(against) as measured (a fraction), with the 2.5 and 97.5
    /// percentiles of its paired bootstrap.
    pub diff: f64,
    pub lo: f64,
    pub hi: f64,
}

impl Comparison {
    fn column(&self) -> String {
        format!("{} @{}", self.domain, PCK_THRESHOLDS[self.threshold])
    }
}

/// One backbone's 2D keypoint pretraining run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PretrainResult {
    pub backbone: String,
    pub samples: usize,
    pub steps: usize,
    pub wall_clock_s: f64,
    pub resumed_from: Option<usize>,
    pub first_loss: Option<f64>,
    pub last_loss: Option<f64>,
    /// PCK@0.1 of the heatmap head on the validation set at the end.
    pub val_pck_0_1: Option<f64>,
    /// The shipped weights file this row describes (the run was not repeated by this call).
    #[serde(default)]
    pub shipped: Option<String>,
}

/// Values from Table 5 of the paper that this workspace states as reference:
/// New Days, all joints, PCK@0.05/0.1/0.15 (DESIGN.md, "the paper in one screen").
pub const PAPER_NEW_DAYS_ALL: [(&str, [f64; 3]); 2] =
    [("Base design", [16.9, 43.6, 62.6]), ("HaMeR", [48.0, 78.0, 88.8])];

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "–".to_owned(), |x| format!("{:.1}", 100.0 * x))
}

fn mm(v: Option<f64>) -> String {
    v.map_or_else(|| "–".to_owned(), |x| format!("{x:.1}"))
}

fn frac(v: Option<f64>) -> String {
    v.map_or_else(|| "–".to_owned(), |x| format!("{x:.3}"))
}

fn one_seed() -> usize {
    1
}

/// The two-sided 95 % quantile of Student's t with `df` degrees of freedom.
pub fn t95(df: usize) -> f64 {
    const T: [f64; 10] = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228];
    match df {
        0 => f64::NAN,
        1..=10 => T[df - 1],
        11..=15 => 2.131,
        16..=20 => 2.086,
        21..=30 => 2.042,
        _ => 1.960,
    }
}

/// Mean and the half-width of its 95 % t-interval (NaN half-width for one value); `None`
/// when a value is missing.
pub fn mean_interval(values: &[Option<f64>]) -> Option<(f64, f64)> {
    let v: Vec<f64> = values.iter().copied().collect::<Option<Vec<f64>>>()?;
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return Some((mean, f64::NAN));
    }
    let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    Some((mean, t95(v.len() - 1) * sd / n.sqrt()))
}

impl GridReport {
    /// Each row's cells over all seeds, seed order (the first seed's from `cells`).
    pub fn cells_over_seeds(&self) -> Vec<Vec<&CellResult>> {
        self.cells
            .iter()
            .enumerate()
            .map(|(k, c)| std::iter::once(c).chain(self.other_seeds.iter().skip(k).step_by(self.cells.len().max(1))).collect())
            .collect()
    }

    /// `## Over seeds`: per row, every seed's "all joints" PCK and the mean with its 95 %
    /// t-interval over seeds (empty for one seed).
    fn seed_table(&self) -> String {
        if self.other_seeds.is_empty() {
            return String::new();
        }
        let domains = self.domains();
        let mut s = format!(
            "\n## Over seeds: PCK, all joints (%)\n\nEach cell trained with {} seeds (the preset's seed + 0, 1, ...: initialisation, augmentation, \
             batch order and, for the small-data cells, which quarter of the data). Per row: each seed, then the mean over seeds \
             ± the half-width of its 95 % t-interval. The tables above and the test-image intervals are the first seed's.\n\n| row |",
            self.seeds
        );
        for d in &domains {
            for thr in PCK_THRESHOLDS {
                let _ = write!(s, " {d} @{thr} |");
            }
        }
        s.push_str("\n|---|");
        for _ in 0..domains.len() * 3 {
            s.push_str("---|");
        }
        s.push('\n');
        for cells in self.cells_over_seeds() {
            let row = &cells[0].row;
            for (i, c) in cells.iter().enumerate() {
                let _ = write!(s, "| {row} (seed {i}) |");
                for d in &c.wild {
                    for v in d.all {
                        let _ = write!(s, " {} |", pct(v));
                    }
                }
                s.push('\n');
            }
            let _ = write!(s, "| {row}, mean ± 95 % |");
            for (j, _) in domains.iter().enumerate() {
                for t in 0..3 {
                    let vals: Vec<Option<f64>> = cells.iter().map(|c| c.wild.get(j).and_then(|d| d.all[t])).collect();
                    match mean_interval(&vals) {
                        Some((m, h)) if h.is_finite() => {
                            let _ = write!(s, " {:.1} ± {:.1} |", 100.0 * m, 100.0 * h);
                        }
                        Some((m, _)) => {
                            let _ = write!(s, " {:.1} |", 100.0 * m);
                        }
                        None => s.push_str(" – |"),
                    }
                }
            }
            s.push('\n');
        }
        s
    }

    /// Domain names in the order of the first cell.
    pub fn domains(&self) -> Vec<String> {
        self.cells.first().map(|c| c.wild.iter().map(|d| d.domain.clone()).collect()).unwrap_or_default()
    }

    fn rows(&self) -> impl Iterator<Item = &CellResult> {
        self.baseline.iter().chain(self.cells.iter())
    }

    /// The rows of `results.csv`: the baseline, the first seed's cells, then the other
    /// seeds' (their `seed` column tells them apart).
    fn csv_rows(&self) -> impl Iterator<Item = &CellResult> {
        self.rows().chain(self.other_seeds.iter())
    }

    /// `results.csv`: one line per (cell, domain, subset, threshold) plus the studio metrics;
    /// numbers in the same units and rounding as `report.md`.
    pub fn csv(&self) -> String {
        let mut s = String::from("row,backbone,data_fraction,train_samples,steps,seed,metric,domain,subset,value\n");
        for c in self.csv_rows() {
            let head = format!(
                "{},{},{},{},{},{}",
                c.row, c.backbone, c.data_fraction, c.train_samples, c.steps, c.seed
            );
            for d in &c.wild {
                for subset in SUBSETS {
                    let v = d.subset(subset).expect("known subset");
                    for (t, thr) in PCK_THRESHOLDS.iter().enumerate() {
                        let _ = writeln!(s, "{head},pck@{thr},{},{subset},{}", d.domain, pct(v[t]));
                    }
                }
            }
            for (name, v) in [
                ("pa_mpjpe_mm", mm(c.studio.pa_mpjpe_mm)),
                ("pa_mpvpe_mm", mm(c.studio.pa_mpvpe_mm)),
                ("f5", frac(c.studio.f5)),
                ("f15", frac(c.studio.f15)),
            ] {
                let _ = writeln!(s, "{head},{name},studio,all,{v}");
            }
            let _ = writeln!(s, "{head},wall_clock_s,all,all,{:.1}", c.wall_clock_s);
        }
        s
    }

    /// `report.md` in the paper's layout.
    pub fn markdown(&self) -> String {
        let domains = self.domains();
        let mut s = String::new();
        let _ = writeln!(s, "# Data/model ablation (HaMeR Table 5), preset `{}`\n", self.preset);
        if let Some(data) = &self.training_data {
            let _ = writeln!(
                s,
                "The cells trained on HaMeR's released training data ({data}); the scores below are measured on the synthetic \
                 test domains of this workspace. Score the cells' `model.safetensors` on the paper's benchmarks with \
                 `cargo xtask eval-paper`.\n"
            );
        } else if self.synthetic {
            s.push_str(
                "All numbers are measured on the synthetic hand world rendered by this workspace \
                 (not on HInt/FreiHAND); they show the direction of each effect, not the paper's values.\n\n",
            );
        }
        if let Some(commit) = &self.commit {
            let _ = writeln!(s, "Commit: `{commit}`. ");
        }
        if let Some(machine) = &self.machine {
            let _ = writeln!(s, "Machine: {machine}. ");
        }
        if self.reused_rows.is_empty() {
            let _ = writeln!(s, "Total wall-clock: {:.1} s.\n", self.total_wall_clock_s);
        } else {
            let _ = writeln!(s, "Wall-clock of this call: {:.1} s; re-used from an earlier call: {}.\n", self.total_wall_clock_s, self.reused_rows.join(", "));
        }
        for subset in SUBSETS {
            let _ = writeln!(s, "## PCK, {subset} joints (%)\n");
            s.push_str("| row |");
            for d in &domains {
                for thr in PCK_THRESHOLDS {
                    let _ = write!(s, " {d} @{thr} |");
                }
            }
            s.push_str("\n|---|");
            for _ in 0..domains.len() * 3 {
                s.push_str("---|");
            }
            s.push('\n');
            for c in self.rows() {
                let _ = write!(s, "| {} |", c.row);
                for d in &c.wild {
                    for v in d.subset(subset).expect("known subset") {
                        let _ = write!(s, " {} |", pct(*v));
                    }
                }
                s.push('\n');
            }
            s.push('\n');
        }
        s.push_str("## Studio domain, 3D\n\n| row | PA-MPJPE (mm) | PA-MPVPE (mm) | F@5mm | F@15mm |\n|---|---|---|---|---|\n");
        for c in self.rows() {
            let st = &c.studio;
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} |",
                c.row,
                mm(st.pa_mpjpe_mm),
                mm(st.pa_mpvpe_mm),
                frac(st.f5),
                frac(st.f15)
            );
        }
        s.push_str(&self.seed_table());
        s.push_str(&self.margin_table());
        s.push_str("\n## Does each step improve over the base design?\n\n");
        s.push_str(&self.improvement_lines());
        s.push_str("\n## Cells\n\n| row | backbone | data fraction | train samples | steps | seed | wall-clock (s) |\n|---|---|---|---|---|---|---|\n");
        for c in self.rows() {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {:.1}{} |",
                c.row,
                c.backbone,
                c.data_fraction,
                c.train_samples,
                c.steps,
                c.seed,
                c.wall_clock_s,
                c.resumed_from.map_or(String::new(), |step| format!(" (resumed at step {step})"))
            );
        }
        if !self.pretraining.is_empty() {
            s.push_str(
                "\n## Backbone pretraining\n\nEach family's backbone is first trained on the 2D keypoints of a separate synthetic set \
                 (a heatmap head read out by soft-argmax), standing in for the ImageNet / ViTPose weights the paper starts from; \
                 both data scales of a family start from the same weights.",
            );
            if self.pretraining.iter().any(|r| r.shipped.is_some()) {
                s.push_str(
                    " Here the weights are the files the preset ships (made once by this stage, \
                     `cargo xtask ablate --preset <name> --pretrain-only`, at the commit and in the time their records give), \
                     not rerun by this call, as the paper downloads its backbones' weights.",
                );
            }
            s.push_str(
                "\n\n| backbone | samples | steps | first loss | last loss | 2D PCK@0.1 (val) | wall-clock (s) |\n|---|---|---|---|---|---|---|\n",
            );
            for r in &self.pretraining {
                let f = |v: Option<f64>| v.map_or_else(|| "–".to_owned(), |x| format!("{x:.4}"));
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} | {} | {:.1}{} |",
                    r.backbone,
                    r.samples,
                    r.steps,
                    f(r.first_loss),
                    f(r.last_loss),
                    pct(r.val_pck_0_1),
                    r.wall_clock_s,
                    match (&r.shipped, r.resumed_from) {
                        (Some(_), _) => " (shipped, not rerun)".to_string(),
                        (None, Some(step)) => format!(" (resumed at step {step})"),
                        (None, None) => String::new(),
                    }
                );
            }
        }
        s.push_str("\n## The paper's Table 5, for reference\n\nNew Days, all joints, PCK (%):\n\n| row | @0.05 | @0.1 | @0.15 |\n|---|---|---|---|\n");
        for (row, v) in PAPER_NEW_DAYS_ALL {
            let _ = writeln!(s, "| {row} | {:.1} | {:.1} | {:.1} |", v[0], v[1], v[2]);
        }
        s
    }

    /// One line per non-base cell and (domain, threshold) column of the "all" block,
    /// saying whether it beats the base design, as measured (and, with comparisons,
    /// beyond the test set's noise); then the large model's data-scale step.
    fn improvement_lines(&self) -> String {
        let mut s = String::new();
        let Some(base) = self.cells.first() else { return s };
        for c in self.cells.iter().skip(1) {
            s.push_str(&self.step_line(c, base, "the base design"));
        }
        if let [_, _, large_model, hamer] = self.cells.as_slice() {
            if self.comparisons.iter().any(|x| x.row == hamer.row && x.against == large_model.row) {
                let _ = write!(s, "\nThe data-scale step of the large model:\n\n");
                s.push_str(&self.step_line(hamer, large_model, &large_model.row));
            }
        }
        s
    }

    /// Whether `c` beats `against` in each column of the "all joints" block, as measured,
    /// and where the comparisons say so beyond noise.
    fn step_line(&self, c: &CellResult, against: &CellResult, name: &str) -> String {
        let mut s = String::new();
        let mut better = 0;
        let mut total = 0;
        let mut worse = Vec::new();
        for (d, bd) in c.wild.iter().zip(&against.wild) {
            for t in 0..3 {
                if let (Some(x), Some(b)) = (d.all[t], bd.all[t]) {
                    total += 1;
                    if x > b {
                        better += 1;
                    } else {
                        worse.push(format!("{} @{}", d.domain, PCK_THRESHOLDS[t]));
                    }
                }
            }
        }
        let _ = write!(s, "- {}: higher PCK (all joints) than {name} in {better} of {total} columns", c.row);
        if worse.is_empty() {
            s.push('.');
        } else {
            let _ = write!(s, "; not higher in {}.", worse.join(", "));
        }
        let pairs: Vec<&Comparison> = self.comparisons.iter().filter(|x| x.row == c.row && x.against == against.row).collect();
        if !pairs.is_empty() {
            let names = |f: &dyn Fn(&Comparison) -> bool| pairs.iter().filter(|x| f(x)).map(|x| x.column()).collect::<Vec<_>>();
            let (up, down) = (names(&|x| x.lo > 0.0), names(&|x| x.hi < 0.0));
            let list = |v: &[String]| if v.is_empty() { String::new() } else { format!(" ({})", v.join(", ")) };
            let _ = write!(
                s,
                " Beyond the test set's noise (95 % interval of the difference clear of 0): higher in {}{}, lower in {}{}; within noise in {}.",
                up.len(),
                list(&up),
                down.len(),
                list(&down),
                pairs.len() - up.len() - down.len()
            );
        }
        s.push('\n');
        s
    }

    /// The margin of each cell over the mean-pose baseline on the "all joints" columns,
    /// with its bootstrap interval (empty without comparisons).
    fn margin_table(&self) -> String {
        let mut s = String::new();
        let Some(baseline) = &self.baseline else { return s };
        let margins: Vec<&Comparison> = self.comparisons.iter().filter(|x| x.against == baseline.row).collect();
        let Some(first) = margins.first() else { return s };
        let columns: Vec<(String, usize)> = margins.iter().filter(|x| x.row == first.row).map(|x| (x.domain.clone(), x.threshold)).collect();
        let _ = writeln!(
            s,
            "\n## Margin over the mean-pose baseline\n\nPCK (all joints) of each cell minus the baseline's, in points, with the 95 % interval of a paired bootstrap \
             over the test images ({} resamples of the {} images of each domain; the interval is the noise of this test set, not of training).\n",
            self.bootstrap_resamples, first.images
        );
        s.push_str("| row |");
        for (d, t) in &columns {
            let _ = write!(s, " {d} @{} |", PCK_THRESHOLDS[*t]);
        }
        s.push_str("\n|---|");
        for _ in &columns {
            s.push_str("---|");
        }
        s.push('\n');
        for c in &self.cells {
            let _ = write!(s, "| {} |", c.row);
            for (d, t) in &columns {
                match margins.iter().find(|x| x.row == c.row && &x.domain == d && x.threshold == *t) {
                    Some(x) => {
                        let _ = write!(s, " {:+.1} [{:+.1}, {:+.1}] |", 100.0 * x.diff, 100.0 * x.lo, 100.0 * x.hi);
                    }
                    None => s.push_str(" – |"),
                }
            }
            s.push('\n');
        }
        let ratio = |c: &CellResult| {
            c.wild.iter().zip(&baseline.wild).flat_map(|(d, b)| (0..3).filter_map(move |t| Some(d.all[t]? / b.all[t]?))).fold(f64::INFINITY, f64::min)
        };
        let clear = |row: &str| margins.iter().filter(|x| x.row == row).all(|x| x.lo > 0.0);
        s.push('\n');
        for c in &self.cells {
            let _ = writeln!(
                s,
                "- {}: at least {:.1}x the baseline's PCK in every column; {}.",
                c.row,
                ratio(c),
                if clear(&c.row) { "every interval clear of 0" } else { "not every interval clear of 0" }
            );
        }
        s
    }

    /// `table.tex`: a booktabs table of the "all joints" block, like the paper's.
    pub fn latex(&self) -> String {
        let domains = self.domains();
        let mut s = String::from("% generated by cargo xtask ablate\n\\begin{tabular}{l");
        for _ in 0..domains.len() * 3 {
            s.push('c');
        }
        s.push_str("}\n\\toprule\n");
        for d in &domains {
            let _ = write!(s, " & \\multicolumn{{3}}{{c}}{{{}}}", d.replace('_', "\\_"));
        }
        s.push_str(" \\\\\n");
        for (i, _) in domains.iter().enumerate() {
            let _ = write!(s, "\\cmidrule(lr){{{}-{}}}", 2 + 3 * i, 4 + 3 * i);
        }
        s.push_str("\nMethod");
        for _ in &domains {
            s.push_str(" & @0.05 & @0.1 & @0.15");
        }
        s.push_str(" \\\\\n\\midrule\n");
        for c in self.rows() {
            s.push_str(&c.row.replace('+', "+\\,"));
            for d in &c.wild {
                for v in d.all {
                    let _ = write!(s, " & {}", pct(v).replace('–', "--"));
                }
            }
            s.push_str(" \\\\\n");
        }
        s.push_str("\\bottomrule\n\\end{tabular}\n");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(row: &str, base: f64) -> CellResult {
        CellResult {
            row: row.into(),
            backbone: "resnet50".into(),
            data_fraction: 0.25,
            train_samples: 100,
            steps: 10,
            seed: 1,
            wall_clock_s: 2.0,
            resumed_from: None,
            wild: ["third_person", "egocentric"]
                .iter()
                .map(|d| DomainPck {
                    domain: (*d).into(),
                    all: [Some(base), Some(base + 0.1), Some(base + 0.2)],
                    visible: [Some(base), Some(base + 0.15), Some(base + 0.25)],
                    occluded: [None, Some(base), Some(base + 0.1)],
                })
                .collect(),
            studio: Studio3d { pa_mpjpe_mm: Some(12.345), pa_mpvpe_mm: Some(11.0), f5: Some(0.25), f15: None },
        }
    }

    fn grid() -> GridReport {
        GridReport {
            pretraining: Vec::new(),
            preset: "smoke".into(),
            synthetic: true,
            training_data: None,
            seeds: 1,
            other_seeds: Vec::new(),
            commit: None,
            machine: None,
            total_wall_clock_s: 8.0,
            reused_rows: Vec::new(),
            baseline: None,
            cells: vec![cell("Base design", 0.1), cell("+ large data", 0.2), cell("+ large model", 0.05), cell("HaMeR", 0.3)],
            comparisons: Vec::new(),
            bootstrap_resamples: 0,
        }
    }

    #[test]
    fn resumed_and_reused_cells_are_stated() {
        let mut g = grid();
        assert!(g.markdown().contains("Total wall-clock: 8.0 s."));
        g.reused_rows = vec!["Base design".into()];
        g.cells[2].resumed_from = Some(400);
        let md = g.markdown();
        assert!(md.contains("Wall-clock of this call: 8.0 s; re-used from an earlier call: Base design."), "{md}");
        assert!(md.contains("| 2.0 (resumed at step 400) |"), "{md}");
        assert!(!md.contains("Total wall-clock"));
    }

    #[test]
    fn markdown_and_csv_carry_the_same_numbers() {
        let g = grid();
        let md = g.markdown();
        let csv = g.csv();
        // 4 cells x 2 domains x 3 subsets x 3 thresholds PCK lines + 5 other lines per cell.
        assert_eq!(csv.lines().count(), 1 + 4 * (2 * 3 * 3 + 5));
        for line in csv.lines().skip(1) {
            let value = line.rsplit(',').next().unwrap();
            assert!(md.contains(value), "report.md lacks {value} from `{line}`");
        }
        assert!(md.contains("| HaMeR | 30.0 | 40.0 | 50.0 |"));
        assert!(md.contains("| Base design | 12.3 | 11.0 | 0.250 | – |"));
    }

    #[test]
    fn margins_and_noise_are_stated_from_the_comparisons() {
        let mut g = grid();
        g.baseline = Some(cell("Mean-pose baseline", 0.05));
        g.bootstrap_resamples = 1000;
        for c in &g.cells {
            for d in ["third_person", "egocentric"] {
                for t in 0..3 {
                    let diff = c.wild[0].all[t].unwrap() - (0.05 + 0.1 * t as f64);
                    let cmp = |against: &str, diff: f64, half: f64| Comparison { row: c.row.clone(), against: against.into(), domain: d.into(), threshold: t, images: 500, diff, lo: diff - half, hi: diff + half };
                    g.comparisons.push(cmp("Mean-pose baseline", diff, 0.02));
                    if c.row != "Base design" {
                        let d_base = c.wild[0].all[t].unwrap() - g.cells[0].wild[0].all[t].unwrap();
                        g.comparisons.push(cmp("Base design", d_base, 0.06));
                    }
                }
            }
        }
        let md = g.markdown();
        assert!(md.contains("## Margin over the mean-pose baseline"), "{md}");
        assert!(md.contains("1000 resamples of the 500 images"), "{md}");
        // The base design is 0.1 against the baseline's 0.05 at @0.05: +5.0 points [+3.0, +7.0].
        assert!(md.contains("| Base design | +5.0 [+3.0, +7.0] |"), "{md}");
        // + large model sits 0.05 below the base design with a +-0.06 interval: within noise.
        assert!(md.contains("- + large model: at least 1.0x the baseline's PCK in every column; not every interval clear of 0."), "{md}");
        assert!(md.contains("- HaMeR: at least 2.0x the baseline's PCK in every column; every interval clear of 0."), "{md}");
        assert!(md.contains("higher in 0, lower in 0; within noise in 6."), "{md}");
        // + large data is 0.1 above with +-0.06: beyond noise in every column.
        assert!(md.contains("higher in 6 (third_person @0.05,"), "{md}");
        // No HaMeR-against-+ large model comparison here, so no line for that step...
        assert!(!md.contains("The data-scale step of the large model"), "{md}");
        // ...and with one (HaMeR 0.25 above + large model, +-0.06) the step is stated.
        for x in g.comparisons.clone().iter().filter(|x| x.row == "HaMeR" && x.against == "Base design") {
            g.comparisons.push(Comparison { against: "+ large model".into(), diff: 0.25, lo: 0.19, hi: 0.31, ..x.clone() });
        }
        let md = g.markdown();
        assert!(md.contains("The data-scale step of the large model:\n\n- HaMeR: higher PCK (all joints) than + large model in 6 of 6 columns."), "{md}");
    }

    #[test]
    fn improvement_is_stated_as_measured() {
        let md = grid().markdown();
        assert!(md.contains("- + large data: higher PCK (all joints) than the base design in 6 of 6 columns."));
        assert!(md.contains("- + large model: higher PCK (all joints) than the base design in 0 of 6 columns; not higher in third_person @0.05"));
    }

    #[test]
    fn latex_is_booktabs_with_one_column_per_domain_and_threshold() {
        let tex = grid().latex();
        assert!(tex.contains("\\begin{tabular}{lcccccc}"));
        assert!(tex.contains("\\multicolumn{3}{c}{third\\_person}"));
        assert!(tex.contains("HaMeR & 30.0 & 40.0 & 50.0 & 30.0 & 40.0 & 50.0 \\\\"));
        assert_eq!(tex.matches("\\\\\n").count(), 2 + 4);
    }
}
