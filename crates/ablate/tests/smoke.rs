//! The `smoke` preset end to end through the `ablate` program (what `cargo
//! xtask ablate --preset smoke` runs): every output exists and parses, the
//! numbers of report.md are those of results.csv, and a rerun with --resume
//! re-uses the finished cells.
use std::process::Command;

#[test]
fn smoke_grid_writes_consistent_outputs_and_resumes() {
    let out = std::env::temp_dir().join(format!("hamer-ablate-smoke-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let run = |extra: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_ablate")).args(["--preset", "smoke", "--quiet", "--out"]).arg(&out).args(extra).output().unwrap();
        assert!(o.status.success(), "ablate failed: {}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    run(&[]);
    for f in ["report.md", "table.tex", "results.csv", "results.json", "curves.png", "figures/comparison.png", "figures/hamer_views.png"] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    for f in ["curves.png", "figures/comparison.png", "figures/hamer_views.png"] {
        image::open(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let report: ablate::report::GridReport = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(report.cells.len(), 4);
    assert_eq!(report.cells.iter().map(|c| c.row.as_str()).collect::<Vec<_>>(), ["Base design", "+ large data", "+ large model", "HaMeR"]);
    // Every value of results.csv appears in report.md, in the row of its cell.
    let mut checked = 0;
    for line in csv.lines().skip(1) {
        let fields: Vec<&str> = line.split(',').collect();
        let (row, value) = (fields[0], *fields.last().unwrap());
        if fields[6].starts_with("wall_clock") {
            continue;
        }
        assert!(md.lines().any(|l| l.starts_with(&format!("| {row} |")) && l.contains(&format!(" {value} |"))), "report.md has no `{value}` for {row} ({line})");
        checked += 1;
    }
    assert!(checked >= 5 * (3 * 3 * 3 + 4), "only {checked} values checked");
    // Both backbone families were pretrained first, and the report says so.
    assert_eq!(report.pretraining.len(), 2);
    assert!(md.contains("## Backbone pretraining"));
    // The small-data cells use a quarter of the training set.
    assert_eq!(report.cells[0].train_samples * 4, report.cells[1].train_samples);
    let tex = std::fs::read_to_string(out.join("table.tex")).unwrap();
    assert!(tex.contains("\\toprule") && tex.contains("HaMeR"));
    // The smoke preset trains two cells at a time in child processes, each with its log.
    for f in ["base_design", "large_data", "large_model", "hamer"] {
        assert!(out.join("logs").join(format!("{f}.log")).is_file(), "no log of cell {f}");
    }
    // Paired-bootstrap comparisons: every cell against the baseline, the later cells
    // against the base design and HaMeR against + large model, on 3 wild domains x 3
    // thresholds; each measured difference is the difference of the reported PCKs.
    let baseline = report.baseline.as_ref().unwrap();
    assert_eq!(report.comparisons.len(), 4 * 9 + 3 * 9 + 9);
    let pck = |row: &str, domain: &str, t: usize| {
        let c = if row == baseline.row { baseline } else { report.cells.iter().find(|c| c.row == row).unwrap() };
        c.wild.iter().find(|d| d.domain == domain).unwrap().all[t].unwrap()
    };
    for x in &report.comparisons {
        let expected = pck(&x.row, &x.domain, x.threshold) - pck(&x.against, &x.domain, x.threshold);
        assert!((x.diff - expected).abs() < 1e-9, "{x:?}: expected {expected}");
        assert!(x.lo <= x.hi && x.images == 12, "{x:?}");
    }
    assert!(md.contains("## Margin over the mean-pose baseline") && md.contains("Beyond the test set's noise"));

    // Resume: all four cells are finished, so nothing is retrained.
    let log = run(&["--resume"]);
    let earlier = |what: &str| log.lines().filter(|l| l.contains(what) && l.contains("finished earlier")).count();
    assert_eq!((earlier("] cell "), earlier("] pretraining ")), (4, 2), "{log}");

    // Larger test sets: the finished cells are scored again, not retrained.
    let more = out.join("more-tests.toml");
    std::fs::write(&more, include_str!("../presets/smoke.toml").replacen("test_count = 12", "test_count = 16", 1)).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_ablate")).args(["--quiet", "--resume", "--preset"]).arg(&more).arg("--out").arg(&out).output().unwrap();
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{log}");
    assert_eq!(log.matches("scoring it on this preset's test sets").count(), 4, "{log}");
    assert!(!log.contains("steps, in process") && !log.contains(": done in"), "retrained: {log}");
    let rescored: ablate::report::GridReport = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert!(rescored.comparisons.iter().all(|x| x.images == 16));

    // --pretrain-only exports the backbones (here re-using the finished pretraining runs)...
    let log = run(&["--resume", "--pretrain-only"]);
    assert_eq!(earlier("] pretraining "), 2, "{log}");
    let shipped = out.join("pretrained");
    for name in ["resnet", "vit"] {
        let weights = tch::Tensor::read_safetensors(shipped.join(format!("{name}.safetensors"))).unwrap();
        assert!(!weights.is_empty() && weights.iter().all(|(k, _)| k.starts_with("backbone.")), "{name}");
        let record: ablate::grid::ShippedRecord = serde_json::from_str(&std::fs::read_to_string(shipped.join(format!("{name}.json"))).unwrap()).unwrap();
        assert_eq!(record.result, report.pretraining[if name == "resnet" { 0 } else { 1 }]);
    }
    // ...and a preset that ships them runs its cells from those files without pretraining.
    let preset = out.join("shipped.toml");
    let text = format!(
        "{}\n[pretrain.weights]\nresnet = \"pretrained/resnet.safetensors\"\nvit = \"pretrained/vit.safetensors\"\n",
        include_str!("../presets/smoke.toml")
    );
    std::fs::write(&preset, text).unwrap();
    let grid = out.join("from-shipped");
    let o = Command::new(env!("CARGO_BIN_EXE_ablate")).args(["--quiet", "--preset"]).arg(&preset).arg("--out").arg(&grid).output().unwrap();
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{log}");
    assert_eq!(log.lines().filter(|l| l.contains("shipped weights")).count(), 2, "{log}");
    assert!(!log.contains("on 2D keypoints of"), "pretrained again: {log}");
    let md = std::fs::read_to_string(grid.join("report.md")).unwrap();
    assert_eq!(md.matches("(shipped, not rerun)").count(), 2, "{md}");
    // The same preset and weights in another folder (a moved checkout) keep the cached cells.
    let moved = out.join("moved");
    std::fs::create_dir_all(moved.join("pretrained")).unwrap();
    for f in ["resnet.safetensors", "resnet.json", "vit.safetensors", "vit.json"] {
        std::fs::copy(shipped.join(f), moved.join("pretrained").join(f)).unwrap();
    }
    std::fs::copy(&preset, moved.join("shipped.toml")).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_ablate")).args(["--quiet", "--resume", "--preset"]).arg(moved.join("shipped.toml")).arg("--out").arg(&grid).output().unwrap();
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{log}");
    assert_eq!(log.lines().filter(|l| l.contains("] cell ") && l.contains("finished earlier")).count(), 4, "{log}");
    // A shipped file that is gone is an error naming it and the command that remakes it.
    std::fs::remove_file(shipped.join("vit.json")).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_ablate")).args(["--quiet", "--preset"]).arg(&preset).arg("--out").arg(out.join("broken")).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("vit.json") && err.contains("--pretrain-only"), "{err}");
    assert!(!out.join("broken").exists(), "a refused grid must not leave output");
    std::fs::remove_dir_all(&out).unwrap();
}
