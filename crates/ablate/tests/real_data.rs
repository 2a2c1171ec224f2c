//! `ablate --data ROOT`: the grid's cells train on HaMeR's released shard layout (the
//! fixture shards, in the official format, copied into every `mix_all` folder) instead of
//! the synthetic world, in the cells' child processes, the base design on a quarter of each
//! dataset's samples; the report says what they trained on; missing data or weights are
//! refused before anything is trained.
use std::path::{Path, PathBuf};
use std::process::Command;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/hamer_data").join(name)
}

fn release(root: &Path, folders: &[&str]) {
    for f in folders {
        let d = root.join("dataset_tars").join(f);
        std::fs::create_dir_all(&d).unwrap();
        for shard in ["000000.tar", "000001.tar"] {
            std::fs::copy(fixture(&format!("tars/{shard}")), d.join(shard)).unwrap();
        }
    }
}

#[test]
fn the_grid_trains_on_hamers_data_when_given_it() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("hamer_training_data");
    release(&root, &data::mixture::MIX_ALL.iter().map(|d| d.folder).collect::<Vec<_>>());
    let out = tmp.path().join("grid");
    let o = Command::new(env!("CARGO_BIN_EXE_ablate")).args(["--preset", "smoke", "--quiet", "--data"]).arg(&root).arg("--out").arg(&out).output().unwrap();
    let log = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "ablate failed: {log}");
    assert!(log.contains("training on HaMeR's data: 10 datasets, 20 shards"), "{log}");
    assert!(log.contains("its backbone trains from scratch"), "{log}");
    let report: ablate::report::GridReport = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert!(report.training_data.as_deref().is_some_and(|d| d.contains("FREIHAND-TRAIN 0.250")), "{:?}", report.training_data);
    assert!(report.pretraining.is_empty(), "no synthetic pretraining with HaMeR's data");
    assert_eq!(report.cells.len(), 4);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("trained on HaMeR's released training data"), "{md}");
    // Each cell streamed the mixture (in its child process) and recorded what it read; the
    // small-data cells left three quarters of the samples out.
    let cells: Vec<PathBuf> = std::fs::read_dir(out.join("cells")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(cells.len(), 4, "{cells:?}");
    let mut left_out = Vec::new();
    for c in &cells {
        let stats: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(c.join("data_stats.json")).unwrap()).unwrap();
        let n: u64 = stats["datasets"].as_array().unwrap().iter().map(|d| d["samples_left_out"].as_u64().unwrap()).sum();
        left_out.push((c.file_name().unwrap().to_string_lossy().into_owned(), n));
    }
    for (name, n) in &left_out {
        let small = name.starts_with("base_design") || name.starts_with("large_model");
        assert_eq!(*n > 0, small, "{left_out:?}");
    }
    // No synthetic training set was generated.
    assert!(!out.join("data/train").exists());
}

#[test]
fn missing_data_or_weights_are_refused_before_training() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("hamer_training_data");
    release(&root, &["freihand-train"]);
    let out = tmp.path().join("grid");
    let run = |extra: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_ablate")).args(["--preset", "smoke", "--quiet", "--out"]).arg(&out).args(extra).output().unwrap();
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let err = run(&["--data", root.to_str().unwrap()]);
    assert!(err.contains("INTERHAND26M-TRAIN") && err.lines().count() == 1, "{err}");
    release(&root, &data::mixture::MIX_ALL.iter().map(|d| d.folder).collect::<Vec<_>>());
    let err = run(&["--data", root.to_str().unwrap(), "--vitpose", "/nonexistent/vitpose.safetensors"]);
    assert!(err.contains("/nonexistent/vitpose.safetensors do not exist"), "{err}");
    assert!(!out.exists());
}
