//! `hamer detect` through the binary on HaMeR's example photos: the detections file has
//! MediaPipe's hands (counts and sides of `tests/fixtures/detector/reference.json`), an
//! empty list for a photo without hands, and `hamer reconstruct --boxes` accepts it; a
//! corrupt image or a models folder without the models is one clear error, exit code 1,
//! and no output.
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use hamer::model::{Config, Hamer};
use serde_json::Value;
use tch::Device;

fn hamer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hamer")).args(args).output().expect("hamer runs")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("test paths are UTF-8")
}

fn photo(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/images").join(name)
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// Runs a command that must fail with exit code 1 and write nothing at `out`; returns stderr.
fn fails(args: &[&str], out: &Path) -> String {
    let result = hamer(args);
    let stderr = String::from_utf8_lossy(&result.stderr).into_owned();
    assert_eq!(result.status.code(), Some(1), "{args:?}: {stderr}");
    assert!(stderr.starts_with("error: "), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    assert!(!out.exists(), "{} was written", out.display());
    stderr
}

#[test]
fn detections_match_mediapipe_and_feed_reconstruct() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("detections.json");
    let (one, two, five) = (photo("hands_1.jpg"), photo("hands_2.jpg"), photo("hands_5.jpg"));
    let result = hamer(&["detect", "--images", s(&one), s(&two), s(&five), "--max-hands", "8", "--out", s(&out)]);
    assert!(result.status.success(), "{}", String::from_utf8_lossy(&result.stderr));

    let det = read_json(&out);
    let reference = read_json(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/detector/reference.json"));
    let images = det.as_object().unwrap();
    assert_eq!(images.keys().collect::<Vec<_>>(), ["hands_1.jpg", "hands_2.jpg", "hands_5.jpg"]);
    for (name, hands) in images {
        let hands = hands.as_array().unwrap();
        let want = reference["pipeline"][name]["hands"].as_array().unwrap();
        assert_eq!(hands.len(), want.len(), "{name}");
        let mut sides: Vec<bool> = hands.iter().map(|h| h["right"].as_bool().unwrap()).collect();
        let mut want_sides: Vec<bool> = want.iter().map(|h| h["right"].as_bool().unwrap()).collect();
        sides.sort();
        want_sides.sort();
        assert_eq!(sides, want_sides, "{name}: sides");
        for h in hands {
            let fields: Vec<&str> = h.as_object().unwrap().keys().map(String::as_str).collect();
            assert_eq!(fields.len(), 6, "{fields:?}");
            let kp = h["keypoints_2d"].as_array().unwrap();
            let world = h["world_keypoints"].as_array().unwrap();
            assert_eq!((kp.len(), world.len()), (21, 21));
            // The box is the extent of the keypoints.
            let b: Vec<f64> = h["bbox"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let xs: Vec<f64> = kp.iter().map(|p| p[0].as_f64().unwrap()).collect();
            let ys: Vec<f64> = kp.iter().map(|p| p[1].as_f64().unwrap()).collect();
            let min = |v: &[f64]| v.iter().copied().fold(f64::MAX, f64::min);
            let max = |v: &[f64]| v.iter().copied().fold(f64::MIN, f64::max);
            assert_eq!(b, [min(&xs), min(&ys), max(&xs), max(&ys)]);
            let (score, hs) = (h["score"].as_f64().unwrap(), h["handedness_score"].as_f64().unwrap());
            assert!(score > 0.5 && score <= 1.0 && (0.5..=1.0).contains(&hs), "{score} {hs}");
            // World landmarks are metres around the hand: a hand is well under 30 cm across.
            assert!(world.iter().all(|p| (0..3).all(|d| p[d].as_f64().unwrap().abs() < 0.15)));
        }
    }
    // The wrist of each MediaPipe hand of hands_5.jpg is within a few pixels of one of ours.
    for theirs in reference["pipeline"]["hands_5.jpg"]["hands"].as_array().unwrap() {
        let w = &theirs["keypoints_2d"][0];
        let (wx, wy) = (w[0].as_f64().unwrap(), w[1].as_f64().unwrap());
        let nearest = images["hands_5.jpg"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| (h["keypoints_2d"][0][0].as_f64().unwrap() - wx).hypot(h["keypoints_2d"][0][1].as_f64().unwrap() - wy))
            .fold(f64::MAX, f64::min);
        assert!(nearest < 5.0, "wrist {nearest:.2} px from MediaPipe's");
    }

    // The library reads the file as boxes, and `hamer reconstruct` runs on it.
    let boxes = data::boxes::load_boxes_json(&out).unwrap();
    assert_eq!(boxes["hands_1.jpg"].len(), 2);
    assert!(boxes["hands_2.jpg"].is_empty());
    let ckpt = dir.path().join("tiny.safetensors");
    tch::manual_seed(3);
    let mano = mano::ManoModel::builtin(mano::Side::Right);
    hamer::checkpoint::save(&Hamer::new(&Config::tiny(), &mano, Device::Cpu).unwrap(), &ckpt).unwrap();
    let rec = dir.path().join("rec");
    let result = hamer(&["reconstruct", "--checkpoint", s(&ckpt), "--images", s(&one), s(&two), "--boxes", s(&out), "--out", s(&rec)]);
    assert!(result.status.success(), "{}", String::from_utf8_lossy(&result.stderr));
    for k in 0..2 {
        let hand = read_json(&rec.join(format!("hands_1_{k}.json")));
        assert_eq!(hand["right"], Value::Bool(boxes["hands_1.jpg"][k].right), "hand {k}");
    }
    assert!(!rec.join("hands_2_0.json").exists());

    // Without a checkpoint, the same file's landmarks are fitted: the hands detected once.
    let fitted = dir.path().join("fitted");
    let result = hamer(&["reconstruct", "--images", s(&one), s(&two), "--boxes", s(&out), "--out", s(&fitted)]);
    assert!(result.status.success(), "{}", String::from_utf8_lossy(&result.stderr));
    let summary = hamer::output::RunSummary::read(fitted.join("summary.json")).unwrap();
    assert_eq!((summary.method.as_str(), summary.hands_from.as_str()), ("fit", "boxes"));
    for k in 0..2 {
        let hand = hamer::output::HandOutput::read(fitted.join(format!("hands_1_{k}.json"))).unwrap();
        assert_eq!(hand.right, boxes["hands_1.jpg"][k].right, "hand {k}");
        let report = hand.fit.expect("a fitted hand has its report");
        let [x0, y0, x1, y1] = hand.bbox;
        assert!(report.reprojection_px < 0.05 * f64::from((x1 - x0).hypot(y1 - y0)), "{report:?}");
    }
    // A boxes file without landmarks cannot be fitted (named), and a broken landmark list
    // is named too; nothing is written either way.
    let plain = dir.path().join("plain.json");
    std::fs::write(&plain, r#"{"hands_1.jpg": [{"bbox": [10, 10, 200, 200], "right": true}]}"#).unwrap();
    let none = dir.path().join("none");
    let err = fails(&["reconstruct", "--images", s(&one), "--boxes", s(&plain), "--out", s(&none)], &none);
    assert!(err.contains("--method fit needs the detector's landmarks") && err.contains("hand 0 of hands_1.jpg"), "{err}");
    let mut broken = det.clone();
    broken["hands_1.jpg"][1]["world_keypoints"] = serde_json::json!([[0.0, 0.0, 0.0]]);
    let broken_path = dir.path().join("broken.json");
    std::fs::write(&broken_path, broken.to_string()).unwrap();
    let err = fails(&["reconstruct", "--images", s(&one), "--boxes", s(&broken_path), "--out", s(&none)], &none);
    assert!(err.contains("hands_1.jpg") && err.contains("world_keypoints") && err.contains("21 points"), "{err}");
}

#[test]
fn bad_inputs_are_one_clear_error_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("detections.json");
    let good = photo("hands_1.jpg");

    // A corrupt image, after a good one: named, and no file written.
    let corrupt = dir.path().join("broken.jpg");
    let mut bytes = std::fs::read(&good).unwrap();
    bytes.truncate(600);
    std::fs::write(&corrupt, bytes).unwrap();
    let err = fails(&["detect", "--images", s(&good), s(&corrupt), "--out", s(&out)], &out);
    assert!(err.contains("broken.jpg"), "{err}");

    // An image that does not exist.
    let err = fails(&["detect", "--images", s(&dir.path().join("nope.png")), "--out", s(&out)], &out);
    assert!(err.contains("nope.png"), "{err}");

    // A models folder without the models: the file and how to get it.
    let empty = dir.path().join("models");
    std::fs::create_dir(&empty).unwrap();
    let err = fails(&["detect", "--images", s(&good), "--models", s(&empty), "--out", s(&out)], &out);
    assert!(err.contains("palm_detection_full.tflite is missing") && err.contains("cargo xtask setup"), "{err}");

    // Options out of range.
    let err = fails(&["detect", "--images", s(&good), "--max-hands", "0", "--out", s(&out)], &out);
    assert!(err.contains("max_hands must be at least 1"), "{err}");
    let err = fails(&["detect", "--images", s(&good), "--min-score", "2", "--out", s(&out)], &out);
    assert!(err.contains("min_detection_score must be in [0, 1]"), "{err}");

    // Two images with one file name would share a key.
    let sub = dir.path().join("sub");
    std::fs::create_dir(&sub).unwrap();
    std::fs::copy(&good, sub.join("hands_1.jpg")).unwrap();
    let err = fails(&["detect", "--images", s(&good), s(&sub.join("hands_1.jpg")), "--out", s(&out)], &out);
    assert!(err.contains("share the file name"), "{err}");
}

/// `hamer reconstruct` without a checkpoint, boxes or keypoints: MediaPipe Hands finds the
/// hands and the landmark fit reconstructs them, with the network path's files; a photo
/// without hands gives no hand files and exit 0.
#[test]
fn reconstruct_detects_and_fits_without_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec");
    let sheet = dir.path().join("figures").join("sheet.png");
    let (one, two) = (photo("hands_1.jpg"), photo("hands_2.jpg"));
    let result = hamer(&[
        "reconstruct", "--images", s(&one), s(&two), "--side-view", "--top-view", "--save-mesh", "--full-frame",
        "--intrinsics", "900,900,424,282", "--sheet", s(&sheet), "--out", s(&out),
    ]);
    assert!(result.status.success(), "{}", String::from_utf8_lossy(&result.stderr));
    let summary = hamer::output::RunSummary::read(out.join("summary.json")).unwrap();
    assert_eq!((summary.method.as_str(), summary.hands_from.as_str()), ("fit", "detector"));
    assert_eq!((summary.checkpoint.as_deref(), summary.config.is_none()), (None, true));
    assert_eq!(summary.images.iter().map(|i| i.hands.len()).collect::<Vec<_>>(), [2, 0]);
    let reference = read_json(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/detector/reference.json"));
    for k in 0..2 {
        let hand = hamer::output::HandOutput::read(out.join(format!("hands_1_{k}.json"))).unwrap();
        assert_eq!(hand.method, "fit");
        let report = hand.fit.expect("a fitted hand has its report");
        let [x0, y0, x1, y1] = hand.bbox;
        assert!(report.reprojection_px < 0.05 * f64::from((x1 - x0).hypot(y1 - y0)), "{report:?}");
        // The sides are MediaPipe's (person's side).
        let sides: Vec<bool> = reference["pipeline"]["hands_1.jpg"]["hands"].as_array().unwrap().iter().map(|h| h["right"].as_bool().unwrap()).collect();
        assert!(sides.contains(&hand.right));
        // Placed for the given intrinsics too.
        assert!(matches!(hand.intrinsics_camera.as_ref().map(|c| &c.fit), Some(hamer::output::IntrinsicsFit::Solved { .. })));
        for file in ["json", "obj"].iter().map(|e| format!("hands_1_{k}.{e}")).chain(["front", "side", "top"].iter().map(|v| format!("hands_1_{k}_{v}.png"))) {
            assert!(out.join(&file).is_file(), "{file}");
        }
    }
    assert!(out.join("hands_1_all.png").is_file());
    assert!(!out.join("hands_2_0.json").exists());
    let sheet = image::open(&sheet).expect("the sheet is a PNG").to_rgb8();
    assert!(sheet.width() > 5 * 300 && sheet.height() > 2 * 300, "{}x{}", sheet.width(), sheet.height());

    // The network path needs a checkpoint; the fit needs the detector's landmarks.
    let none = dir.path().join("none");
    let err = fails(&["reconstruct", "--method", "network", "--images", s(&one), "--out", s(&none)], &none);
    assert!(err.contains("--method network needs --checkpoint"), "{err}");
    let err = fails(&["reconstruct", "--images", s(&one), "--whole-image", "--out", s(&none)], &none);
    assert!(err.contains("--method fit") && err.contains("--whole-image"), "{err}");
    // No models: named, nothing written.
    let empty = dir.path().join("models");
    std::fs::create_dir(&empty).unwrap();
    let err = fails(&["reconstruct", "--images", s(&one), "--models", s(&empty), "--out", s(&none)], &none);
    assert!(err.contains("palm_detection_full.tflite is missing"), "{err}");
}
