//! `hamer train` on HaMeR's released shard layout through the `mix_all` mixture (the
//! fixture shards, in the official format, copied into every dataset folder): a short run
//! trains, writes per-dataset counts, and a stopped run resumed with `--resume` ends with the
//! uninterrupted run's weights (the data stream restored from the resume state); the
//! data-scale switch runs and is part of the run's identity; a release with a dataset missing
//! is refused before anything is written.
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn hamer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hamer")).args(args).output().expect("hamer runs")
}

fn ok(args: &[&str]) -> String {
    let out = hamer(args);
    assert!(out.status.success(), "{args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr)
}

fn fails(args: &[&str]) -> String {
    let out = hamer(args);
    assert!(!out.status.success(), "{args:?} succeeded:\n{}", String::from_utf8_lossy(&out.stdout));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().expect("temporary paths are UTF-8")
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/hamer_data").join(name)
}

/// `hamer_training_data/dataset_tars/<folder>/{000000,000001}.tar` for every folder given.
fn release(root: &Path, folders: &[&str]) {
    for f in folders {
        let d = root.join("dataset_tars").join(f);
        std::fs::create_dir_all(&d).unwrap();
        for shard in ["000000.tar", "000001.tar"] {
            std::fs::copy(fixture(&format!("tars/{shard}")), d.join(shard)).unwrap();
        }
    }
}

fn weights(path: &Path) -> Vec<(String, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut out: Vec<(String, Vec<u8>)> = st.tensors().into_iter().map(|(k, v)| (k, v.data().to_vec())).collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

#[test]
fn training_streams_the_mixture_and_resumes_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("hamer_training_data");
    let folders: Vec<&str> = data::mixture::MIX_ALL.iter().map(|d| d.folder).collect();
    release(&root, &folders);
    let spec = format!("hamer-tars:{}", s(&root));
    let train = |run: &Path, extra: &[&str]| {
        let mut args = vec!["train", "--config", "micro", "--data", &spec, "--out", s(run), "--steps", "6", "--quiet", "--threads", "1"];
        args.extend_from_slice(extra);
        ok(&args)
    };

    let full = tmp.path().join("full");
    let out = train(&full, &[]);
    assert!(out.contains("streaming 10 datasets, 20 shards, fraction 1") && out.contains("FREIHAND-TRAIN 0.250"), "{out}");
    assert!(out.contains("step 6 of 6") && out.contains("data_stats.json"), "{out}");
    assert!(full.join("model.safetensors").is_file());
    let stats: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(full.join("data_stats.json")).unwrap()).unwrap();
    let datasets = stats["datasets"].as_array().unwrap();
    assert_eq!(datasets.iter().map(|d| d["name"].as_str().unwrap()).collect::<Vec<_>>(), data::mixture::MIX_ALL.iter().map(|d| d.name).collect::<Vec<_>>());
    // 6 steps of 8 hands, plus the 512 draws of the mean parameters' labels, are not in
    // the training stream's counts; what the training stream kept covers its 48 draws.
    let kept: u64 = datasets.iter().map(|d| d["filters"]["hands_kept"].as_u64().unwrap()).sum();
    assert!(kept >= 48, "{stats}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(full.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"].as_u64(), Some(6));

    let split = tmp.path().join("split");
    let half = train(&split, &["--stop-after", "3"]);
    assert!(half.contains("step 3 of 6"), "{half}");
    let resumed = train(&split, &["--resume"]);
    assert!(resumed.contains("step 6 of 6 (3 this call, resumed from step 3)"), "{resumed}");
    let (a, b) = (weights(&full.join("model.safetensors")), weights(&split.join("model.safetensors")));
    assert_eq!(a.len(), b.len());
    for ((ka, va), (kb, vb)) in a.iter().zip(&b) {
        assert_eq!(ka, kb);
        assert!(va == vb, "{ka}: the resumed run's weights differ from the uninterrupted run's");
    }

    // The data-scale switch: a quarter of each dataset's samples; it is part of the run's
    // identity, so resuming with another fraction is refused.
    let quarter = tmp.path().join("quarter");
    let out = train(&quarter, &["--stop-after", "2", "--data-fraction", "0.25"]);
    assert!(out.contains("fraction 0.25"), "{out}");
    let qs: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(quarter.join("data_stats.json")).unwrap()).unwrap();
    let left_out: u64 = qs["datasets"].as_array().unwrap().iter().map(|d| d["samples_left_out"].as_u64().unwrap()).sum();
    assert!(left_out > 0, "{qs}");
    let err = fails(&["train", "--config", "micro", "--data", &spec, "--out", s(&split), "--steps", "6", "--resume", "--data-fraction", "0.5", "--quiet"]);
    assert!(err.contains("different training subset"), "{err}");
}

#[test]
fn a_release_without_a_dataset_is_refused_before_anything_is_written() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("hamer_training_data");
    release(&root, &["freihand-train", "ho3d-train"]);
    let run = tmp.path().join("run");
    let err = fails(&["train", "--config", "micro", "--data", &format!("hamer-tars:{}", s(&root)), "--out", s(&run), "--steps", "2", "--quiet"]);
    assert!(err.contains("INTERHAND26M-TRAIN (interhand26m-train/*.tar)") && err.contains("folders there: freihand-train, ho3d-train"), "{err}");
    assert!(!run.exists());
    // The same release through a mixture file of the datasets present trains.
    let mix = tmp.path().join("mix.toml");
    std::fs::write(&mix, "[datasets.FREIHAND-TRAIN]\nweight = 0.25\n[datasets.HO3D-TRAIN]\nweight = 0.05\n").unwrap();
    let out = ok(&["train", "--config", "micro", "--data", &format!("hamer-tars:{},{}", s(&root), s(&mix)), "--out", s(&run), "--steps", "2", "--quiet", "--threads", "1"]);
    assert!(out.contains("FREIHAND-TRAIN 0.833") && out.contains("HO3D-TRAIN 0.167"), "{out}");
    // A mixture file with a typo is refused naming the file.
    std::fs::write(&mix, "[datasets.FREIHAND-TRAIN]\nwieght = 1\n").unwrap();
    let err = fails(&["train", "--config", "micro", "--data", &format!("hamer-tars:{},{}", s(&root), s(&mix)), "--out", s(&tmp.path().join("run2")), "--steps", "2", "--quiet"]);
    assert!(err.contains("mix.toml") && err.contains("unknown field"), "{err}");
    assert!(!tmp.path().join("run2").exists());
}
