//! `hamer evaluate --dataset hamer-npz:...` through the binary on the fixture evaluation
//! file (`tests/fixtures/hamer_data/eval.npz`, six hands, three of them left) with small
//! random-weight checkpoints: the row's PCK equals an independent computation in image
//! pixels from the model run in process, the prediction files hold the model's 3D output
//! in FreiHAND's and HO3D's layouts, and bad inputs (an npz without `center`, a missing
//! image, a bad option) fail naming the culprit, with a non-zero exit and no output files.
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use data::hamer_eval::EvalFile;
use hamer::model::{Config, Hamer};
use serde_json::Value;
use tch::Device;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/hamer_data").join(name)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("temporary paths are UTF-8")
}

fn hamer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hamer")).args(args).output().expect("hamer runs")
}

fn ok(args: &[&str]) -> String {
    let out = hamer(args);
    assert!(out.status.success(), "{args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Runs a command that must fail; returns its stderr.
fn fails(args: &[&str]) -> String {
    let out = hamer(args);
    assert!(!out.status.success(), "{args:?} succeeded:\n{}", String::from_utf8_lossy(&out.stdout));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A random-weight model of `config`, its camera near HaMeR's mean so that the hand lands
/// inside the crop, saved at `path`.
fn save_checkpoint(config: &Config, path: &Path) {
    tch::manual_seed(11);
    let mano = mano::ManoModel::builtin(mano::Side::Right);
    let model = Hamer::new(config, &mano, Device::Cpu).unwrap();
    let identity6d: Vec<f32> = (0..16).flat_map(|_| [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]).collect();
    model.head().set_mean_params(&identity6d, &[0.0; 10], &[0.9, 0.0, 0.0]).unwrap();
    hamer::checkpoint::save(&model, path).unwrap();
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// The CSV's rows as maps from header to cell.
fn csv_rows(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(str::to_string).collect();
    (header, lines.map(|l| l.split(',').map(str::to_string).collect()).collect())
}

/// HaMeR's kpAvg PCK recomputed in image pixels: the npz's own pixel keypoints against the
/// predictions mapped to the image, thresholds in units of `max(scale)` (the unexpanded box).
fn oracle_pck(file: &EvalFile, preds: &[hamer::evaluate_npz::NpzPrediction], thr: f64) -> f64 {
    let mut per_keypoint = Vec::new();
    for k in 0..21 {
        let (mut hit, mut n) = (0usize, 0usize);
        for p in preds {
            let h = &file.hands[p.index];
            if h.keypoints_2d[k][2] <= 0.5 {
                continue;
            }
            n += 1;
            let d = ((f64::from(p.keypoints_2d[k][0]) - f64::from(h.keypoints_2d[k][0])).powi(2) + (f64::from(p.keypoints_2d[k][1]) - f64::from(h.keypoints_2d[k][1])).powi(2)).sqrt();
            let box_px = f64::from(h.scale[0].max(h.scale[1]) * 200.0);
            hit += usize::from(d <= thr * box_px);
        }
        per_keypoint.push(hit as f64 / n as f64);
    }
    per_keypoint.iter().sum::<f64>() / 21.0
}

/// Nothing was written under `dir`.
fn assert_empty(dir: &Path) {
    let entries: Vec<_> = std::fs::read_dir(dir).map(|r| r.map(|e| e.unwrap().path()).collect()).unwrap_or_default();
    assert!(entries.is_empty(), "files written: {entries:?}");
}

struct Setup {
    _dir: tempfile::TempDir,
    root: PathBuf,
    ckpt: PathBuf,
    npz: String,
}

fn setup() -> Setup {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let ckpt = root.join("tiny.safetensors");
    save_checkpoint(&Config::tiny(), &ckpt);
    let npz = format!("{},{}", s(&fixture("eval.npz")), s(&fixture("eval_images")));
    Setup { _dir: dir, root, ckpt, npz }
}

#[test]
fn hint_protocol_row_matches_pck_recomputed_in_image_pixels() {
    let t = setup();
    let out = t.root.join("results/tiny");
    let dataset = format!("hamer-npz:{}", t.npz);
    let log = ok(&["evaluate", "--checkpoint", s(&t.ckpt), "--dataset", &dataset, "--batch-size", "4", "--out", s(&out)]);
    assert!(log.contains("on eval (6 of 6 entries, 0 skipped"), "{log}");

    // The same model in process, on the same crops.
    let file = EvalFile::open(fixture("eval.npz"), fixture("eval_images")).unwrap();
    let mano = mano::ManoModel::builtin(mano::Side::Right);
    let model = hamer::checkpoint::load(&t.ckpt, None, &mano, Device::Cpu).unwrap();
    let opts = hamer::evaluate_npz::NpzOptions { batch_size: 4, rescale_factor: 2.0, skip_missing: false };
    let run = hamer::evaluate_npz::predict(&model, &file, &opts).unwrap();
    assert_eq!(run.predictions.iter().map(|p| p.index).collect::<Vec<_>>(), (0..6).collect::<Vec<_>>());
    let want: Vec<f64> = [0.05, 0.1, 0.15].iter().map(|&thr| oracle_pck(&file, &run.predictions, thr)).collect();
    // A random model still puts some keypoints within 0.15 of the box, not all within 0.05.
    assert!(want[2] > 0.0 && want[0] < 1.0, "{want:?}");

    let (header, rows) = csv_rows(&out.with_extension("csv"));
    assert_eq!(&header[..6], ["model", "dataset", "samples", "pck_all_0.05", "pck_all_0.1", "pck_all_0.15"]);
    assert_eq!(rows.len(), 1);
    let row = &rows[0];
    assert_eq!((row[1].as_str(), row[2].as_str()), ("eval", "6"));
    for (k, w) in want.iter().enumerate() {
        let got: f64 = row[3 + k].parse().unwrap();
        assert!((got - w).abs() < 1e-12, "PCK@{}: {got} vs {w}", [0.05, 0.1, 0.15][k]);
    }
    // Visible / occluded columns and the 3D metrics are empty: the files carry their own subsets.
    assert!(row[6..].iter().all(String::is_empty), "{row:?}");

    let json = read_json(&out.with_extension("json"));
    assert_eq!(json["rows"][0]["dataset"], "eval");
    assert_eq!(json["rows"][0]["pck_all"][1].as_f64().unwrap(), row[4].parse::<f64>().unwrap());
    let npz = &json["npz"][0];
    assert_eq!(npz["rescale_factor"], 2.0);
    assert_eq!((npz["entries"].as_u64(), npz["evaluated"].as_u64()), (Some(6), Some(6)));
    // 13 + 3 + 17 + 13 + 15 + 15 keypoints with confidence above 0.5 in the fixture.
    assert_eq!(npz["annotated_keypoints"], 76);
    assert!(npz["predictions_file"].is_null() && npz["skipped"].as_array().unwrap().is_empty());
    // No prediction file for a PCK set.
    let written: Vec<_> = std::fs::read_dir(out.parent().unwrap()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(written.len(), 2, "{written:?}");
}

#[test]
fn freihand_and_ho3d_prediction_files_hold_the_models_3d_output() {
    let t = setup();
    let out = t.root.join("r/tiny");
    let fh = format!("hamer-npz:{},rf=-1,preds=freihand,name=fix-freihand", t.npz);
    let ho = format!("hamer-npz:{},rf=-1,preds=ho3d,name=FIX-HO3D", t.npz);
    ok(&["evaluate", "--checkpoint", s(&t.ckpt), "--dataset", &fh, "--dataset", &ho, "--out", s(&out)]);
    let fh_json = read_json(&t.root.join("r/tiny.fix-freihand.json"));
    let ho_json = read_json(&t.root.join("r/tiny.fix-ho3d.json"));
    for j in [&fh_json, &ho_json] {
        let top = j.as_array().unwrap();
        assert_eq!(top.len(), 2);
        assert_eq!(top[0].as_array().unwrap().len(), 6);
        assert_eq!(top[1].as_array().unwrap().len(), 6);
        for e in 0..6 {
            let joints = top[0][e].as_array().unwrap();
            let verts = top[1][e].as_array().unwrap();
            assert_eq!((joints.len(), verts.len()), (21, 778));
            assert!(joints.iter().chain(verts).all(|p| p.as_array().unwrap().len() == 3 && p.as_array().unwrap().iter().all(|v| v.as_f64().unwrap().is_finite())));
        }
    }
    // FreiHAND's file is the model's output as it is.
    let file = EvalFile::open(fixture("eval.npz"), fixture("eval_images")).unwrap();
    let mano = mano::ManoModel::builtin(mano::Side::Right);
    let model = hamer::checkpoint::load(&t.ckpt, None, &mano, Device::Cpu).unwrap();
    let opts = hamer::evaluate_npz::NpzOptions { batch_size: 16, rescale_factor: -1.0, skip_missing: false };
    let run = hamer::evaluate_npz::predict(&model, &file, &opts).unwrap();
    let v = |x: &Value| x.as_f64().unwrap() as f32;
    for (e, p) in run.predictions.iter().enumerate() {
        for k in 0..21 {
            let got: Vec<f32> = fh_json[0][e][k].as_array().unwrap().iter().map(v).collect();
            assert_eq!(got, p.keypoints_3d[k], "entry {e} joint {k}");
        }
        assert_eq!(fh_json[1][e][500].as_array().unwrap().iter().map(v).collect::<Vec<_>>(), p.vertices[500]);
        // HO3D's joint 13 is OpenPose's 1 (thumb MCP), with y and z negated; vertices flipped.
        let [x, y, z] = p.keypoints_3d[1];
        assert_eq!(ho_json[0][e][13].as_array().unwrap().iter().map(v).collect::<Vec<_>>(), [x, -y, -z]);
        let [x, y, z] = p.vertices[777];
        assert_eq!(ho_json[1][e][777].as_array().unwrap().iter().map(v).collect::<Vec<_>>(), [x, -y, -z]);
    }
    // Left hands are mirrored back: the network saw the mirrored crop, so a left hand's
    // 3D output is the x-mirror of what the network gives for that crop; right hands' as
    // given (entry 0 is a left hand, entry 1 a right one).
    assert!(!file.is_right(0) && file.is_right(1));
    for (e, sx) in [(0usize, -1.0f32), (1, 1.0)] {
        let item = file.item(e, -1.0).unwrap();
        let img = tch::Tensor::from_slice(&item.img).view([1, 3, 256, 256]);
        let o = model.forward(&img).unwrap();
        let kp3 = Vec::<f32>::try_from(o.keypoints_3d.flatten(0, -1)).unwrap();
        // A batch of one against the run's batch of six: equal up to float summation order.
        for k in 0..21 {
            let got = run.predictions[e].keypoints_3d[k];
            let want = [sx * kp3[3 * k], kp3[3 * k + 1], kp3[3 * k + 2]];
            assert!(got.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-6), "entry {e} joint {k}: {got:?} vs {want:?}");
        }
        // Image pixels: x = cx + sx * u * box_size.
        let kp2 = Vec::<f32>::try_from(o.keypoints_2d.flatten(0, -1)).unwrap();
        let want_x = item.box_center[0] + sx * kp2[0] * item.box_size;
        assert!((run.predictions[e].keypoints_2d[0][0] - want_x).abs() < 1e-3, "entry {e}");
    }
    let json = read_json(&t.root.join("r/tiny.json"));
    let names: Vec<&str> = json["rows"].as_array().unwrap().iter().map(|r| r["dataset"].as_str().unwrap()).collect();
    assert_eq!(names, ["fix-freihand", "FIX-HO3D"]);
    assert_eq!(json["npz"][0]["rescale_factor"], -1.0);
    assert_eq!(json["npz"][0]["submission"], "freihand");
    assert!(json["npz"][1]["predictions_file"].as_str().unwrap().ends_with("tiny.fix-ho3d.json"));
}

#[test]
fn a_model_on_smaller_crops_sees_the_evaluation_crop_downsampled() {
    // The micro preset takes 64 px crops: the 256 px evaluation crop is averaged 4 x 4.
    let t = setup();
    let micro = t.root.join("micro.safetensors");
    save_checkpoint(&Config::micro(), &micro);
    let out = t.root.join("m/micro");
    ok(&["evaluate", "--checkpoint", s(&micro), "--dataset", &format!("hamer-npz:{}", t.npz), "--out", s(&out)]);
    let (_, rows) = csv_rows(&out.with_extension("csv"));
    assert_eq!(rows[0][2], "6");
    let pck: Vec<f64> = rows[0][3..6].iter().map(|c| c.parse().unwrap()).collect();
    assert!(pck.iter().all(|p| (0.0..=1.0).contains(p)) && pck[0] <= pck[1] && pck[1] <= pck[2], "{pck:?}");
}

#[test]
fn bad_inputs_fail_naming_the_culprit_and_write_nothing() {
    let t = setup();
    let out_dir = t.root.join("out");
    let out = out_dir.join("r");
    let run = |dataset: &str, extra: &[&str]| {
        let mut args = vec!["evaluate", "--checkpoint", s(&t.ckpt), "--dataset", dataset, "--out", s(&out)];
        args.extend_from_slice(extra);
        fails(&args)
    };

    // An npz without `center`: every other array copied as it is.
    let no_center = t.root.join("no_center.npz");
    {
        let mut zip = zip::ZipArchive::new(std::fs::File::open(fixture("eval.npz")).unwrap()).unwrap();
        let mut writer = zip::ZipWriter::new(std::fs::File::create(&no_center).unwrap());
        for i in 0..zip.len() {
            let entry = zip.by_index(i).unwrap();
            if entry.name() != "center.npy" {
                writer.raw_copy_file(entry).unwrap();
            }
        }
        writer.finish().unwrap();
    }
    let err = run(&format!("hamer-npz:{},{}", s(&no_center), s(&fixture("eval_images"))), &[]);
    assert!(err.contains("missing key `center`") && err.contains("no_center.npz"), "{err}");
    assert_empty(&out_dir);

    // A missing image: entry 3's.
    let images = t.root.join("images");
    std::fs::create_dir(&images).unwrap();
    for i in [0, 1, 2, 4, 5] {
        let name = format!("img_00{i}.png");
        std::fs::copy(fixture("eval_images").join(&name), images.join(&name)).unwrap();
    }
    let partial = format!("hamer-npz:{},{}", s(&fixture("eval.npz")), s(&images));
    let err = run(&partial, &[]);
    assert!(err.contains("entry 3") && err.contains("img_003.png") && err.contains("does not exist"), "{err}");
    assert_empty(&out_dir);
    // With --skip-missing a prediction file cannot be written (the server needs every entry).
    let err = run(&format!("{partial},preds=freihand"), &["--skip-missing"]);
    assert!(err.contains("1 of 6 images missing") && err.contains("needs every entry"), "{err}");
    assert_empty(&out_dir);

    // Bad options.
    let err = run(&format!("hamer-npz:{},rf=0", t.npz), &[]);
    assert!(err.contains("rescale factor must be positive or -1, got 0"), "{err}");
    let err = run(&format!("hamer-npz:{},preds=coco", t.npz), &[]);
    assert!(err.contains("preds=coco"), "{err}");
    let err = run(&format!("hamer-npz:{}", s(&fixture("eval.npz"))), &[]);
    assert!(err.contains("expected hamer-npz:FILE,IMAGES"), "{err}");
    assert_empty(&out_dir);

    // The same missing image skipped and counted for a PCK set.
    ok(&["evaluate", "--checkpoint", s(&t.ckpt), "--dataset", &partial, "--skip-missing", "--out", s(&out)]);
    let json = read_json(&out.with_extension("json"));
    assert_eq!(json["rows"][0]["samples"], 5);
    let skipped = &json["npz"][0]["skipped"];
    assert_eq!(skipped.as_array().unwrap().len(), 1);
    assert_eq!(skipped[0]["index"], 3);
    assert!(skipped[0]["reason"].as_str().unwrap().contains("img_003.png"));
}
