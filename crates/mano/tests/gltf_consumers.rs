//! `mano::gltf`'s files through two real consumers, run with Node from the npm packages that
//! `cargo xtask setup` installs (`npm ci` in `tests/gltf-consumers`, versions locked there):
//! * the Khronos glTF-Validator reports no error and no warning on any exported file;
//! * three.js (`GLTFLoader`, its `AnimationMixer` at every keyframe, skinned positions from
//!   its own bone matrices and morph targets) agrees with MANO's forward pass to 1e-4 m.

mod gltf_cases;

use std::path::{Path, PathBuf};
use std::process::Command;

use gltf_cases::{cases, keypoint_nodes, max_diff};
use mano::gltf::JOINT_NAMES;

fn consumers() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/gltf-consumers");
    for package in ["gltf-validator", "three"] {
        assert!(
            dir.join("node_modules").join(package).join("package.json").is_file(),
            "{} has no node_modules/{package}: run `cargo xtask setup` (npm ci there; needs node and npm)",
            dir.display()
        );
    }
    dir
}

fn node(dir: &Path, args: &[&std::ffi::OsStr]) -> Vec<serde_json::Value> {
    let out = Command::new("node").current_dir(dir).args(args).output().expect("node runs (apt-get install nodejs)");
    assert!(out.status.success(), "node {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap().lines().map(|l| serde_json::from_str(l).expect("one JSON object per line")).collect()
}

#[test]
fn khronos_validator_reports_no_errors_or_warnings() {
    let dir = consumers();
    let tmp = tempfile::tempdir().unwrap();
    let mut files = Vec::new();
    for case in cases() {
        let path = tmp.path().join(format!("{}.glb", case.name));
        std::fs::write(&path, case.glb()).unwrap();
        files.push(path);
    }
    let mut args = vec![std::ffi::OsStr::new("validate.mjs")];
    args.extend(files.iter().map(|f| f.as_os_str()));
    let reports = node(&dir, &args);
    assert_eq!(reports.len(), files.len());
    for r in &reports {
        let (errors, warnings) = (r["errors"].as_u64().unwrap(), r["warnings"].as_u64().unwrap());
        eprintln!(
            "{}: validator {}: {errors} errors, {warnings} warnings, {} infos, {} hints",
            r["file"], r["validator"], r["infos"], r["hints"]
        );
        assert!(errors == 0 && warnings == 0, "{}: {}", r["file"], r["messages"]);
    }
}

#[test]
fn three_js_skins_and_morphs_to_the_forward_pass() {
    let dir = consumers();
    let tmp = tempfile::tempdir().unwrap();
    for case in cases() {
        let path = tmp.path().join(format!("{}.glb", case.name));
        let glb = case.glb();
        std::fs::write(&path, &glb).unwrap();
        let frames = node(&dir, &["three_skin.mjs".as_ref(), path.as_os_str()]);
        let expected = case.expected();
        assert_eq!(frames.len(), expected.len(), "{}: three.js sees one keyframe per entry", case.name);
        let sets = gltf_cases::glb_json(&glb)["meshes"][0]["primitives"][0]["attributes"]
            .as_object()
            .unwrap()
            .keys()
            .filter(|k| k.starts_with("JOINTS_"))
            .count();
        let (mut worst_v, mut worst_j) = (0.0f64, 0.0f64);
        for (k, (f, want)) in frames.iter().zip(&expected).enumerate() {
            assert_eq!(f["joint_sets"].as_u64().unwrap() as usize, sets, "{}: three.js loaded every joint set", case.name);
            assert_eq!(f["morph_targets"], 135, "{}", case.name);
            let flat: Vec<f64> = f["vertices"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            let vertices: Vec<[f64; 3]> = flat.chunks(3).map(|p| [p[0], p[1], p[2]]).collect();
            let node = |n: &str| {
                let p = &f["nodes"][n];
                [0, 1, 2].map(|i| p[i].as_f64().unwrap_or_else(|| panic!("{}: no node {n} in three.js's scene", case.name)))
            };
            let joints: Vec<[f64; 3]> = JOINT_NAMES.iter().map(|n| node(n)).collect();
            let keypoints: Vec<[f64; 3]> = keypoint_nodes().iter().map(|n| node(n)).collect();
            let dv = max_diff(&vertices, &want.vertices);
            let dj = max_diff(&joints, &want.joints).max(max_diff(&keypoints, &want.keypoints));
            assert!(dv < 1e-4 && dj < 1e-4, "{} frame {k}: three.js off by {dv:e} m (vertices), {dj:e} m (joints)", case.name);
            worst_v = worst_v.max(dv);
            worst_j = worst_j.max(dj);
        }
        eprintln!("{}: three.js, {} frames, {sets} joint sets: max |Δ| vertices {worst_v:.2e} m, joints+keypoints {worst_j:.2e} m", case.name, frames.len());
    }
}
