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

    // Resume: all four cells are finished, so nothing is retrained.
    let log = run(&["--resume"]);
    let earlier = |what: &str| log.lines().filter(|l| l.contains(what) && l.contains("finished earlier")).count();
    assert_eq!((earlier("] cell "), earlier("] pretraining ")), (4, 2), "{log}");
    std::fs::remove_dir_all(&out).unwrap();
}
