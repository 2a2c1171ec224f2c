//! `mano::gltf` checked through an independent evaluator of the glTF 2.0 specification
//! (`gltf-eval`: node hierarchy, animation sampling, morph targets, skinning, written from
//! the specification): every frame of every exported file reproduces MANO's forward pass (the
//! `pose` example's vertices, 16 joints and 21 keypoints) to 1e-5 m, and bad inputs write
//! nothing.

mod gltf_cases;

use gltf_cases::{cases, glb_json, keypoint_nodes, max_diff, params};
use gltf_eval::Document;
use mano::gltf::{self, Axes, ExportOptions, Frame, JOINT_NAMES};
use mano::{ManoLayer, ManoModel, Side};

const TOLERANCE: f64 = 1e-5;

#[test]
fn every_frame_reproduces_the_forward_pass() {
    for case in cases() {
        let glb = case.glb();
        let doc = Document::from_glb(&glb).unwrap_or_else(|e| panic!("{}: {e}", case.name));
        let expected = case.expected();
        let times = doc.keyframe_times(0).unwrap();
        assert_eq!(times.len(), expected.len(), "{}: one keyframe per entry", case.name);
        let (mut worst_v, mut worst_j) = (0.0f64, 0.0f64);
        for (k, (t, want)) in times.iter().zip(&expected).enumerate() {
            assert!((*t as f64 - k as f64 / 30.0).abs() < 1e-6, "{}: keyframe {k} at {t} s", case.name);
            let ev = doc.evaluate(Some((0, *t))).unwrap();
            assert_eq!(ev.primitives.len(), 1);
            let dv = max_diff(&ev.primitives[0].positions, &want.vertices);
            let joints: Vec<[f64; 3]> = JOINT_NAMES.iter().map(|n| ev.node_by_name(n).expect("joint node").translation()).collect();
            let keypoints: Vec<[f64; 3]> = keypoint_nodes().iter().map(|n| ev.node_by_name(n).expect("keypoint node").translation()).collect();
            let dj = max_diff(&joints, &want.joints).max(max_diff(&keypoints, &want.keypoints));
            assert!(dv < TOLERANCE && dj < TOLERANCE, "{} frame {k}: vertices off by {dv:e} m, joints by {dj:e} m", case.name);
            worst_v = worst_v.max(dv);
            worst_j = worst_j.max(dj);
            if k == 0 {
                // The stored state (no animation applied) is frame 0.
                let rest = doc.evaluate(None).unwrap();
                let d0 = max_diff(&rest.primitives[0].positions, &want.vertices);
                assert!(d0 < TOLERANCE, "{}: the stored pose is off frame 0 by {d0:e} m", case.name);
            }
        }
        eprintln!("{}: {} frames, max |Δ| vertices {worst_v:.2e} m, joints+keypoints {worst_j:.2e} m", case.name, times.len());
        // The triangles are the model's (its winding is outward for its side).
        let tri: Vec<[u32; 3]> = doc.evaluate(None).unwrap().primitives[0].triangles.clone();
        assert_eq!(tri, case.model.faces, "{}", case.name);
    }
}

#[test]
fn every_skin_weight_is_kept() {
    for case in cases() {
        let doc = glb_json(&case.glb());
        let attributes = doc["meshes"][0]["primitives"][0]["attributes"].as_object().unwrap().clone();
        let max_influences = case.model.weights.chunks(16).map(|r| r.iter().filter(|w| **w as f32 != 0.0).count()).max().unwrap();
        let sets = max_influences.div_ceil(4);
        for s in 0..4 {
            assert_eq!(attributes.contains_key(&format!("JOINTS_{s}")), s < sets, "{}: JOINTS_{s}", case.name);
            assert_eq!(attributes.contains_key(&format!("WEIGHTS_{s}")), s < sets, "{}: WEIGHTS_{s}", case.name);
        }
        if case.name == "dense_weights" {
            assert_eq!(sets, 4, "the dense model blends all 16 joints");
        }
        assert_eq!(doc["meshes"][0]["primitives"][0]["targets"].as_array().unwrap().len(), 135);
        assert_eq!(doc["meshes"][0]["extras"]["targetNames"][0], "index1_R00");
        let extras = &doc["scenes"][0]["extras"]["mano"];
        assert_eq!(extras["side"], if case.model.side == Side::Right { "right" } else { "left" });
        assert_eq!(extras["axes"], if case.axes == Axes::Camera { "camera" } else { "model" });
        assert_eq!(extras["frames"], case.entries.len());
    }
}

fn write_err(path: &std::path::Path, model: &ManoModel, frames: &[Frame], fps: f64) -> String {
    let options = ExportOptions { fps, axes: Axes::Model, name: "bad".into() };
    let e = gltf::write_glb(path, model, &[0.0; 10], frames, &options).expect_err("a bad input is refused").to_string();
    assert!(!path.exists(), "nothing may be written on error ({e})");
    assert_eq!(std::fs::read_dir(path.parent().unwrap()).unwrap().count(), 0, "no temporary file is left");
    e
}

#[test]
fn bad_inputs_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hand.glb");
    let model = ManoModel::builtin(Side::Right);
    let layer = ManoLayer::<f64>::new(&model).unwrap();

    // Entries with different betas cannot share one rest mesh.
    let mut entries = params(3, 9, "axis", [0.0; 3]);
    entries[1].betas[2] += 0.5;
    let e = gltf::frames_from_params(&layer, &entries).unwrap_err().to_string();
    assert!(e.contains("params[1].betas") && e.contains("share one shape"), "{e}");
    assert!(gltf::frames_from_params(&layer, &[]).unwrap_err().to_string().contains("no entries"));

    let (_, frames) = gltf::frames_from_params(&layer, &params(2, 9, "axis", [0.0; 3])).unwrap();
    for fps in [0.0, -30.0, f64::NAN, f64::INFINITY] {
        let e = write_err(&path, &model, &frames, fps);
        assert!(e.contains("fps") && e.contains("positive frame rate"), "{e}");
    }
    let mut nan = frames.clone();
    nan[1].rotations[7][0][2] = f64::NAN;
    let e = write_err(&path, &model, &nan, 30.0);
    assert!(e.contains("frame 1, joint 7 (pinky1)"), "{e}");
    let mut nan = frames.clone();
    nan[0].transl[0] = f64::NAN;
    assert!(write_err(&path, &model, &nan, 30.0).contains("frame 0: translation"));
    let mut scaled = frames.clone();
    scaled[0].rotations[0][1][1] *= 1.1;
    assert!(write_err(&path, &model, &scaled, 30.0).contains("not a rotation"));
    // NaN cannot be written in JSON; a parameter file holding one is refused by the parser.
    let e = mano::params::parse(r#"[{"global_orient": [NaN, 0, 0], "hand_pose": {"pca": [1]}}]"#).unwrap_err().to_string();
    assert!(e.contains("invalid JSON"), "{e}");
    let e = mano::params::parse(r#"[{"global_orient": [1e999, 0, 0], "hand_pose": {"pca": [1]}}]"#).unwrap_err().to_string();
    assert!(e.contains("params") && (e.contains("finite") || e.contains("invalid JSON")), "{e}");

    // A good export lands whole.
    gltf::write_glb(&path, &model, &[0.0; 10], &frames, &ExportOptions { fps: 30.0, axes: Axes::Model, name: "ok".into() }).unwrap();
    assert_eq!(&std::fs::read(&path).unwrap()[..4], b"glTF");
}
