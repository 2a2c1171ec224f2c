//! `hamer inspect-data` on the shared HaMeR data fixture: the file it writes holds, under
//! the fixture's names without their prefix, the official loader's items (the reader itself
//! is checked value by value in `crates/data/tests/hamer_tars.rs`).

use std::path::{Path, PathBuf};
use std::process::Command;

use safetensors::SafeTensors;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/hamer_data").join(name)
}

fn hamer(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hamer")).args(args).output().expect("hamer runs")
}

fn floats(st: &SafeTensors, key: &str) -> Vec<f32> {
    st.tensor(key).unwrap_or_else(|_| panic!("missing {key}")).data().chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn inspect_data_writes_the_official_items() {
    let dir = tempfile::tempdir().unwrap();
    let expected_bytes = std::fs::read(fixture("expected.safetensors")).unwrap();
    let expected = SafeTensors::deserialize(&expected_bytes).unwrap();

    let out = dir.path().join("tars.safetensors");
    let spec = format!("hamer-tars:{}", fixture("tars/{000000..000001}.tar").display());
    let r = hamer(&["inspect-data", "--dataset", &spec, "--out", s(&out)]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(stderr.contains("18 hands read, 13 kept"), "{stderr}");
    let bytes = std::fs::read(&out).unwrap();
    let got = SafeTensors::deserialize(&bytes).unwrap();
    assert_eq!(got.len(), 13 * 12, "13 hands, 12 tensors each");
    for i in 0..13 {
        for name in ["keypoints_2d", "keypoints_3d", "box_center", "box_size", "mano.hand_pose", "mano.betas", "has_mano.betas"] {
            let d = max_diff(&floats(&got, &format!("{i}.{name}")), &floats(&expected, &format!("tar.{i}.{name}")));
            assert!(d < 1e-5, "{i}.{name}: {d}");
        }
    }
    assert_eq!(floats(&got, "0.img"), floats(&expected, "tar.0.img"), "a png sample's crop is the official one");
    let (_, metadata) = SafeTensors::read_metadata(&bytes).unwrap();
    let keys: Vec<String> = serde_json::from_str(&metadata.metadata().as_ref().unwrap()["keys"]).unwrap();
    assert_eq!(keys.first().map(String::as_str), Some("s0_000"));

    let out = dir.path().join("npz.safetensors");
    let spec = format!("hamer-npz:{},{}", fixture("eval.npz").display(), fixture("eval_images").display());
    let r = hamer(&["inspect-data", "--dataset", &spec, "--rescale-factor", "-1", "--limit", "4", "--out", s(&out)]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let bytes = std::fs::read(&out).unwrap();
    let got = SafeTensors::deserialize(&bytes).unwrap();
    for i in 0..4 {
        for name in ["img", "keypoints_2d", "keypoints_3d", "box_center", "box_size"] {
            let d = max_diff(&floats(&got, &format!("{i}.{name}")), &floats(&expected, &format!("npz_rf-1.{i}.{name}")));
            assert!(d < 1e-4, "npz {i}.{name}: {d}");
        }
    }
    assert!(got.tensor("4.img").is_err(), "--limit 4 writes four entries");

    // Bad inputs: a clear error, a non-zero exit, no file.
    for (args, needle) in [
        (vec!["--dataset", "hamer-tars:/nonexistent/{000000..000001}.tar"], "000000.tar"),
        (vec!["--dataset", "tars:/x"], "expected hamer-tars"),
        (vec!["--dataset", "hamer-npz:only_file.npz"], "comma"),
        (vec!["--dataset", "hamer-tars:a{0.."], "pattern"),
    ] {
        let bad = dir.path().join("bad.safetensors");
        let mut all = vec!["inspect-data"];
        all.extend(args);
        all.extend(["--out", s(&bad)]);
        let r = hamer(&all);
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success() && err.contains(needle), "{all:?}: {err}");
        assert!(!bad.exists(), "{all:?} wrote a file");
    }
}

#[test]
fn synth_writes_shards_that_inspect_data_reads() {
    let dir = tempfile::tempdir().unwrap();
    let shards = dir.path().join("tars");
    let r = hamer(&["synth", "--domain", "studio", "--count", "7", "--image-size", "64", "--format", "hamer-tars", "--shard-size", "3", "--out", s(&shards)]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let names: Vec<String> = {
        let mut n: Vec<String> = std::fs::read_dir(&shards).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        n.sort();
        n
    };
    assert_eq!(names, ["000000.tar", "000001.tar", "000002.tar"]);
    let out = dir.path().join("synth.safetensors");
    let spec = format!("hamer-tars:{}/{{000000..000002}}.tar", shards.display());
    let r = hamer(&["inspect-data", "--dataset", &spec, "--out", s(&out)]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(String::from_utf8_lossy(&r.stderr).contains("7 hands read, 7 kept"));
    let bytes = std::fs::read(&out).unwrap();
    let got = SafeTensors::deserialize(&bytes).unwrap();
    // Studio samples carry MANO labels: every hand is marked as having them.
    for i in 0..7 {
        assert_eq!(floats(&got, &format!("{i}.has_mano.hand_pose")), [1.0]);
    }
    let r = hamer(&["synth", "--domain", "studio", "--count", "2", "--format", "hamer-tars", "--shard-size", "0", "--out", s(&dir.path().join("x"))]);
    assert!(!r.status.success() && String::from_utf8_lossy(&r.stderr).contains("--shard-size"));
}
