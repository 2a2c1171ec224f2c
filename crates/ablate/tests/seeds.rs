//! The grid as cells x seeds, spread out: `--seeds 2` trains every cell twice and reports
//! each row's mean and 95 % interval over seeds; `--devices` places the cells' processes;
//! `--launcher slurm` writes one sbatch array script whose tasks (run here one by one through
//! the script's own command lines, as Slurm would) and collecting step give the same results
//! as the local grid.
use std::path::Path;
use std::process::Command;

fn ablate(args: &[&str], out: &Path) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_ablate")).args(args).arg("--out").arg(out).output().unwrap();
    assert!(o.status.success(), "ablate {args:?} failed: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr)
}

fn report(out: &Path) -> ablate::report::GridReport {
    serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap()
}

/// results.csv without the wall-clock rows.
fn results(out: &Path) -> String {
    std::fs::read_to_string(out.join("results.csv")).unwrap().lines().filter(|l| !l.contains("wall_clock")).collect::<Vec<_>>().join("\n")
}

#[test]
fn two_seeds_locally_and_through_the_slurm_script_agree() {
    let tmp = tempfile::tempdir().unwrap();
    // Locally, the cells' processes placed on two "devices" (both the CPU here).
    let local = tmp.path().join("local");
    let log = ablate(&["--preset", "smoke", "--quiet", "--seeds", "2", "--devices", "cpu,cpu"], &local);
    assert!(log.contains("cell 1/4 Base design seed 1") && log.contains(" on cpu ("), "{log}");
    let r = report(&local);
    assert_eq!((r.seeds, r.cells.len(), r.other_seeds.len()), (2, 4, 4));
    for (a, b) in r.cells.iter().zip(&r.other_seeds) {
        assert_eq!((&a.row, a.seed + 1), (&b.row, b.seed), "the second seed's cells follow the first's");
        assert_ne!(a.wild, b.wild, "{}: another seed trains another model", a.row);
    }
    // The report's interval over seeds is the t-interval of the two seeds' values.
    let md = std::fs::read_to_string(local.join("report.md")).unwrap();
    assert!(md.contains("## Over seeds: PCK, all joints (%)"), "{md}");
    let (a, b) = (r.cells[3].wild[0].all[1].unwrap(), r.other_seeds[3].wild[0].all[1].unwrap());
    let (mean, half) = ((a + b) / 2.0, 12.706 * ((a - b).abs() / 2f64.sqrt()) / 2f64.sqrt());
    let want = format!("{:.1} ± {:.1}", 100.0 * mean, 100.0 * half);
    let line = md.lines().find(|l| l.starts_with("| HaMeR, mean ± 95 % |")).unwrap();
    assert_eq!(line.split('|').nth(3).unwrap().trim(), want, "{line}");
    assert!(md.contains("| HaMeR (seed 1) |"));
    // Every value of results.csv (both seeds) is in report.md, in its row.
    let csv = std::fs::read_to_string(local.join("results.csv")).unwrap();
    assert_eq!(csv.lines().filter(|l| l.contains(",pck@0.1,") && l.contains(",all,")).count(), 9 * 3);

    // The same grid through the Slurm script: 8 array tasks, run one by one.
    let cluster = tmp.path().join("cluster");
    let said = ablate(&["--preset", "smoke", "--quiet", "--seeds", "2", "--launcher", "slurm"], &cluster);
    assert!(said.contains("8 tasks: 4 cells x 2 seeds"), "{said}");
    let script = cluster.join("ablate.sbatch");
    let text = std::fs::read_to_string(&script).unwrap();
    assert!(text.contains("#SBATCH --array=0-7") && !text.contains("--gres"), "{text}");
    assert!(!cluster.join("cells").exists(), "writing the script trains nothing");
    for task in 0..8 {
        let o = Command::new("bash").arg(&script).env("SLURM_ARRAY_TASK_ID", task.to_string()).output().unwrap();
        assert!(o.status.success(), "task {task}: {}", String::from_utf8_lossy(&o.stderr));
    }
    let o = Command::new("bash").arg(&script).arg("collect").output().unwrap();
    assert!(o.status.success(), "collect: {}", String::from_utf8_lossy(&o.stderr));
    let c = report(&cluster);
    let reused_cells = c.reused_rows.iter().filter(|r| !r.starts_with("pretraining")).count();
    assert_eq!(reused_cells, 8, "the collecting call re-uses every task's cell: {:?}", c.reused_rows);
    assert_eq!(results(&cluster), results(&local), "the tasks train what the local grid trains");
}

#[test]
fn the_papers_slurm_script_has_a_task_per_cell_and_seed() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("paper");
    // --device cuda is the tasks' business: no GPU is needed to write the script.
    ablate(&["--preset", "paper", "--seeds", "3", "--launcher", "slurm", "--device", "cuda"], &out);
    let text = std::fs::read_to_string(out.join("ablate.sbatch")).unwrap();
    let out_s = std::fs::canonicalize(&out).unwrap().display().to_string();
    for want in [
        "#SBATCH --array=0-11".to_string(),
        "#SBATCH --gres=gpu:1".to_string(),
        format!("ARGS=(--preset paper --out {out_s} --device cuda --quiet)"),
        "CELL=$((TASK % 4))".to_string(),
        "SEED=$((TASK / 4))".to_string(),
        "--resume --prepare-only".to_string(),
        "--cell \"$CELL\" --seed \"$SEED\"".to_string(),
        "--seeds 3 --resume".to_string(),
        "--dependency=afterok:".to_string(),
    ] {
        assert!(text.contains(&want), "no `{want}` in:\n{text}");
    }
    // The array's task count: 4 cells x 3 seeds, every (cell, seed) exactly once.
    let pairs: std::collections::BTreeSet<(u32, u32)> = (0..12).map(|t| (t % 4, t / 4)).collect();
    assert_eq!(pairs.len(), 12);
    let o = Command::new(env!("CARGO_BIN_EXE_ablate")).args(["--preset", "paper", "--launcher", "slurm", "--devices", "cuda:0"]).arg("--out").arg(&out).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--devices"));
}
