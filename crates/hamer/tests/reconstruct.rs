//! `hamer reconstruct` end to end on a small random-weight checkpoint (tiny ViT
//! preset) with the built-in hand and synthetic images: files exist and parse,
//! 778 vertices, 2D keypoints = the 3D ones projected with the reported camera,
//! and a mirrored image of a right hand, boxed as a left hand, gives exactly
//! mirrored vertices (the mirrored crop of the mirrored image is the same crop).
//! Bad inputs are one clear error each and leave the output folder empty.
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use hamer::model::{Config, Hamer};
use image::{Rgb, RgbImage};
use serde_json::Value;
use tch::{Device, Tensor};

const W: u32 = 200;
const H: u32 = 160;
/// Right-hand box in the test image (pixel-index coordinates).
const BOX: [f32; 4] = [50.0, 30.0, 130.0, 140.0];

/// A deterministic test picture: smooth gradients, a skin-coloured blob and stripes.
fn test_image() -> RgbImage {
    RgbImage::from_fn(W, H, |x, y| {
        let (fx, fy) = (x as f32, y as f32);
        let d = ((fx - 90.0).powi(2) / 900.0 + (fy - 85.0).powi(2) / 1600.0).sqrt();
        if d < 1.0 {
            Rgb([
                220,
                (150.0 + 30.0 * d) as u8,
                (120.0 + 40.0 * (fx / 37.0).sin()) as u8,
            ])
        } else {
            Rgb([
                (x * 255 / W) as u8,
                (y * 255 / H) as u8,
                if (x / 9 + y / 13) % 2 == 0 { 40 } else { 200 },
            ])
        }
    })
}

/// A tiny random-weight model whose camera sits near HaMeR's mean (s = 0.9), saved.
fn save_checkpoint(path: &Path) {
    tch::manual_seed(7);
    let mano = mano::ManoModel::builtin(mano::Side::Right);
    let model = Hamer::new(&Config::tiny(), &mano, Device::Cpu).unwrap();
    let identity6d: Vec<f32> = (0..16)
        .flat_map(|_| [1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
        .collect();
    model
        .head()
        .set_mean_params(&identity6d, &[0.0; 10], &[0.9, 0.0, 0.0])
        .unwrap();
    tch::no_grad(|| {
        let vars = model.var_store().variables();
        for key in ["mano_head.deccam.weight", "mano_head.deccam.bias"] {
            let mut v = vars[key].shallow_clone();
            let scaled = &v * 0.05;
            v.copy_(&scaled);
        }
    });
    hamer::checkpoint::save(&model, path).unwrap();
}

fn hamer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hamer"))
        .args(args)
        .output()
        .expect("hamer runs")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(
        &std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .unwrap()
}

fn points<const N: usize>(v: &Value) -> Vec<[f64; N]> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| std::array::from_fn(|k| p[k].as_f64().unwrap()))
        .collect()
}

struct Setup {
    _dir: tempfile::TempDir,
    root: PathBuf,
    ckpt: PathBuf,
}

fn setup() -> Setup {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let ckpt = root.join("tiny.safetensors");
    save_checkpoint(&ckpt);
    Setup {
        _dir: dir,
        root,
        ckpt,
    }
}

#[test]
fn reconstruct_writes_consistent_results_and_mirrors_left_hands() {
    let t = setup();
    let img = test_image();
    let right = t.root.join("right.png");
    img.save(&right).unwrap();
    let left = t.root.join("left.png");
    image::imageops::flip_horizontal(&img).save(&left).unwrap();
    // The mirror of a pixel-index box: x -> W - 1 - x.
    let w1 = (W - 1) as f32;
    let boxes = serde_json::json!({
        "right.png": [{"bbox": BOX, "right": true}],
        "left.png": [{"bbox": [w1 - BOX[2], BOX[1], w1 - BOX[0], BOX[3]], "right": false}],
    });
    let boxes_path = t.root.join("boxes.json");
    std::fs::write(&boxes_path, boxes.to_string()).unwrap();
    let out = t.root.join("out");
    let result = hamer(&[
        "reconstruct",
        "--checkpoint",
        s(&t.ckpt),
        "--mano",
        "builtin",
        "--images",
        s(&right),
        s(&left),
        "--boxes",
        s(&boxes_path),
        "--batch-size",
        "1",
        "--intrinsics",
        "300,300,100,80",
        "--side-view",
        "--top-view",
        "--save-mesh",
        "--save-gltf",
        "--full-frame",
        "--out",
        s(&out),
    ]);
    assert!(
        result.status.success(),
        "{}",
        String::from_utf8_lossy(&result.stderr)
    );
    for stem in ["right_0", "left_0"] {
        for suffix in [".json", ".obj", ".glb", "_front.png", "_side.png", "_top.png"] {
            assert!(
                out.join(format!("{stem}{suffix}")).is_file(),
                "{stem}{suffix}"
            );
        }
    }
    for name in ["right_all.png", "left_all.png"] {
        let png = image::open(out.join(name)).unwrap();
        assert_eq!((png.width(), png.height()), (W, H), "{name}");
    }
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(
        (
            summary["num_images"].as_u64(),
            summary["num_hands"].as_u64()
        ),
        (Some(2), Some(2))
    );

    let r = read_json(&out.join("right_0.json"));
    let l = read_json(&out.join("left_0.json"));
    round_trip_through_the_library_types(&out, &r);
    assert_eq!(
        (r["right"].as_bool(), l["right"].as_bool()),
        (Some(true), Some(false))
    );
    for hand in [&r, &l] {
        let verts = points::<3>(&hand["vertices"]);
        assert_eq!(verts.len(), 778);
        assert_eq!(hand["mano"]["hand_pose"].as_array().unwrap().len(), 15);
        assert_eq!(hand["mano"]["betas"].as_array().unwrap().len(), 10);
        // Axis-angle and matrices describe the same rotations.
        let aa: Vec<[f64; 3]> = points::<3>(&hand["mano"]["hand_pose_axis_angle"]);
        for (j, a) in aa.iter().enumerate() {
            let m = mano::rotation::axis_angle_to_matrix(*a);
            for row in 0..3 {
                for col in 0..3 {
                    let got = hand["mano"]["hand_pose"][j][row][col].as_f64().unwrap();
                    assert!(
                        (m[row][col] - got).abs() < 1e-4,
                        "joint {j}: {m:?} vs {}",
                        hand["mano"]["hand_pose"][j]
                    );
                }
            }
        }
        // 2D keypoints: the 3D ones + cam_t_full through the reported camera.
        let kp3 = points::<3>(&hand["keypoints_3d"]);
        let kp2 = points::<2>(&hand["keypoints_2d"]);
        let cam = &hand["camera"];
        let t: [f64; 3] = std::array::from_fn(|k| cam["cam_t_full"][k].as_f64().unwrap());
        let f = cam["focal_length"].as_f64().unwrap();
        let (cx, cy) = (
            cam["principal_point"][0].as_f64().unwrap(),
            cam["principal_point"][1].as_f64().unwrap(),
        );
        assert_eq!(f, 5000.0 / 256.0 * W as f64);
        assert_eq!((kp3.len(), kp2.len()), (21, 21));
        let net = points::<2>(&hand["keypoints_2d_network"]);
        let box_size = hand["crop"]["box_size"].as_f64().unwrap();
        for k in 0..21 {
            let p = [kp3[k][0] + t[0], kp3[k][1] + t[1], kp3[k][2] + t[2]];
            let (u, v) = (f * p[0] / p[2] + cx, f * p[1] / p[2] + cy);
            assert!(
                (u - kp2[k][0]).abs() < 1e-2 && (v - kp2[k][1]).abs() < 1e-2,
                "keypoint {k}: ({u}, {v}) vs {:?}",
                kp2[k]
            );
            // The network's crop projection agrees up to the weak-perspective
            // difference of the two cameras (depth offsets / tz ~ 1e-3).
            let d = ((u - net[k][0]).powi(2) + (v - net[k][1]).powi(2)).sqrt();
            assert!(
                d < 0.01 * box_size,
                "keypoint {k}: full-camera {:?} vs crop route {:?}",
                (u, v),
                net[k]
            );
        }
        // The intrinsics solve reproduces the network's 2D keypoints closely.
        let ic = &hand["intrinsics_camera"];
        assert!(ic["rms_px"].as_f64().unwrap() < 1.0, "{ic}");
        // The OBJ holds the translated mesh.
        let (obj_v, obj_f) = mano::geometry::read_obj(out.join(format!(
            "{}_0.obj",
            if hand == &r { "right" } else { "left" }
        )))
        .unwrap();
        assert_eq!((obj_v.len(), obj_f.len()), (778, 1538));
        // The glTF file, evaluated as the glTF specification defines skinning and morphing,
        // poses the same mesh: the JSON's vertices plus the full-image translation (the
        // camera frame turned 180 degrees about x into glTF's +Y up), the model's triangles
        // re-wound for a left hand.
        let stem = if hand == &r { "right" } else { "left" };
        let doc = gltf_eval::Document::from_path(out.join(format!("{stem}_0.glb"))).unwrap();
        let posed = doc.evaluate(None).unwrap();
        let prim = &posed.primitives[0];
        let camera_vertices: Vec<[f64; 3]> = verts.iter().map(|v| [v[0] + t[0], -(v[1] + t[1]), -(v[2] + t[2])]).collect();
        let worst = prim
            .positions
            .iter()
            .zip(&camera_vertices)
            .map(|(g, v)| (0..3).map(|k| (g[k] - v[k]).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max);
        assert!(worst < 1e-5, "{stem}: the glTF hand is {worst:e} m off the reconstruction");
        let mut faces = mano::ManoModel::builtin(mano::Side::Right).faces;
        if hand == &l {
            mano::geometry::mirror_faces(&mut faces);
        }
        assert_eq!(prim.triangles, faces, "{stem}: the glTF triangles");
    }
    // Mirror symmetry: identical crops, so the network outputs are identical and
    // the left hand is the exact x-mirror of the right one.
    assert_eq!(r["pred_cam"], l["pred_cam"]);
    assert_eq!(r["mano"], l["mano"]);
    let (vr, vl) = (points::<3>(&r["vertices"]), points::<3>(&l["vertices"]));
    for (a, b) in vr.iter().zip(&vl) {
        assert_eq!([a[0], a[1], a[2]], [-b[0], b[1], b[2]]);
    }
    let (kr, kl) = (
        points::<2>(&r["keypoints_2d"]),
        points::<2>(&l["keypoints_2d"]),
    );
    for (a, b) in kr.iter().zip(&kl) {
        // u_left = W - 1 - u_right in pixel-index coordinates, v unchanged.
        assert!(
            (a[0] + b[0] - (W - 1) as f64).abs() < 0.05 && (a[1] - b[1]).abs() < 1e-3,
            "{a:?} vs {b:?}"
        );
    }
}

#[test]
fn image_folders_odd_pixel_formats_and_default_boxes() {
    let t = setup();
    let images = t.root.join("images");
    std::fs::create_dir(&images).unwrap();
    let img = test_image();
    image::DynamicImage::ImageRgb8(img.clone())
        .to_luma8()
        .save(images.join("gray.png"))
        .unwrap();
    image::DynamicImage::ImageRgb8(img.clone())
        .to_rgba8()
        .save(images.join("alpha.png"))
        .unwrap();
    image::DynamicImage::ImageRgb8(img.clone())
        .to_rgb16()
        .save(images.join("deep.png"))
        .unwrap();
    img.save(images.join("plain.jpg")).unwrap();
    std::fs::write(images.join("notes.txt"), "not an image").unwrap();
    let out = t.root.join("out");
    let result = hamer(&[
        "reconstruct", "--whole-image",
        "--checkpoint",
        s(&t.ckpt),
        "--images",
        s(&images),
        "--out",
        s(&out),
    ]);
    assert!(
        result.status.success(),
        "{}",
        String::from_utf8_lossy(&result.stderr)
    );
    for stem in ["gray", "alpha", "deep", "plain"] {
        let hand = read_json(&out.join(format!("{stem}_0.json")));
        // Without boxes: one right hand filling the image.
        assert_eq!(
            hand["bbox"],
            serde_json::json!([0.0, 0.0, W as f32, H as f32])
        );
        assert_eq!(hand["vertices"].as_array().unwrap().len(), 778);
    }
    // 16-bit samples keep their high byte, so the 16-bit copy reconstructs like the
    // 8-bit original would; alpha is dropped: the same crop, the same hand (up to
    // the float rounding of different rows of one batch).
    let (a, d) = (
        read_json(&out.join("alpha_0.json")),
        read_json(&out.join("deep_0.json")),
    );
    for k in 0..3 {
        let (x, y) = (
            a["pred_cam"][k].as_f64().unwrap(),
            d["pred_cam"][k].as_f64().unwrap(),
        );
        assert!((x - y).abs() < 1e-5, "pred_cam {k}: {x} vs {y}");
    }
    assert_eq!(
        read_json(&out.join("summary.json"))["num_images"].as_u64(),
        Some(4)
    );
}

/// The files parse into `hamer::output`'s types, which write them back byte for byte (no
/// field is lost or renamed), with the current schema version; other versions are refused.
fn round_trip_through_the_library_types(out: &Path, right: &Value) {
    use hamer::output::{to_json_text, HandOutput, IntrinsicsFit, OutputError, RunSummary, SCHEMA_VERSION};
    let path = out.join("right_0.json");
    let text = std::fs::read_to_string(&path).unwrap();
    let hand = HandOutput::read(&path).unwrap();
    assert_eq!((hand.schema_version, SCHEMA_VERSION), (2, 2));
    assert_eq!(right["schema_version"].as_u64(), Some(2));
    assert_eq!((hand.method.as_str(), hand.fit), ("network", None));
    assert_eq!(to_json_text(&hand), text);
    assert!(hand.right && hand.hand_index == 0 && hand.image.ends_with("right.png"));
    assert_eq!((hand.vertices.len(), hand.keypoints_3d.len(), hand.mano.hand_pose.len()), (778, 21, 15));
    assert_eq!(hand.bbox, BOX);
    let fit = hand.intrinsics_camera.as_ref().map(|ic| &ic.fit);
    assert!(matches!(fit, Some(IntrinsicsFit::Solved { .. })), "{fit:?}");
    let summary_path = out.join("summary.json");
    let summary_text = std::fs::read_to_string(&summary_path).unwrap();
    let summary = RunSummary::read(&summary_path).unwrap();
    assert_eq!(to_json_text(&summary), summary_text);
    assert_eq!((summary.schema_version, summary.num_hands, summary.images.len()), (2, 2, 2));
    assert_eq!((summary.method.as_str(), summary.hands_from.as_str()), ("network", "boxes"));
    assert!(summary.checkpoint.is_some() && summary.config.is_some());
    assert_eq!(summary.images[0].hands[0].files[0], "right_0.json");
    assert_eq!(summary.intrinsics, Some([300.0, 300.0, 100.0, 80.0]));
    // A document of a newer version is refused by name, not misread; version 1 (before the
    // landmark fit) still reads, as the network's.
    let newer = text.replacen("\"schema_version\": 2", "\"schema_version\": 3", 1);
    assert_ne!(newer, text);
    let err = HandOutput::from_json(&newer, "right_0.json").unwrap_err();
    assert!(matches!(err, OutputError::Version { found: 3, oldest: 1, newest: 2, .. }), "{err}");
    let mut old: Value = serde_json::from_str(&text).unwrap();
    let fields = old.as_object_mut().unwrap();
    fields.remove("method");
    fields.remove("fit");
    fields.insert("schema_version".into(), 1.into());
    let old = HandOutput::from_json(&old.to_string(), "right_0.json").unwrap();
    assert_eq!((old.schema_version, old.method.as_str(), &old.vertices), (1, "network", &hand.vertices));
    assert!(err.to_string().contains("right_0.json"), "{err}");
    let err = HandOutput::from_json("{\"schema_version\": 2}", "bare.json").unwrap_err();
    assert!(matches!(err, OutputError::Json { .. }) && err.to_string().contains("bare.json"), "{err}");
}

/// Runs a failing reconstruct and checks the error text and the empty output folder.
fn assert_fails(args: &[&str], out: &Path, needle: &str) {
    let result = hamer(args);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(!result.status.success(), "should fail: {args:?}");
    assert!(
        stderr.contains(needle),
        "error should mention {needle:?}: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let leftovers: Vec<_> = std::fs::read_dir(out)
        .map(|d| d.map(|e| e.unwrap().file_name()).collect())
        .unwrap_or_default();
    assert!(leftovers.is_empty(), "partial output {leftovers:?}");
}

#[test]
fn bad_inputs_are_clear_errors_and_write_nothing() {
    let t = setup();
    let good = t.root.join("good.png");
    test_image().save(&good).unwrap();
    let corrupt = t.root.join("corrupt.png");
    let mut bytes = std::fs::read(&good).unwrap();
    bytes.truncate(bytes.len() / 3);
    std::fs::write(&corrupt, &bytes).unwrap();
    let garbage = t.root.join("garbage.jpg");
    std::fs::write(&garbage, b"\xff\xd8\xff this is not really a jpeg").unwrap();
    let out = t.root.join("out");
    let ckpt = s(&t.ckpt);
    // A corrupt image after a good one: nothing is written for the good one either.
    assert_fails(
        &[
            "reconstruct", "--whole-image",
            "--checkpoint",
            ckpt,
            "--images",
            s(&good),
            s(&corrupt),
            "--out",
            s(&out),
        ],
        &out,
        "corrupt.png",
    );
    assert_fails(
        &[
            "reconstruct", "--whole-image",
            "--checkpoint",
            ckpt,
            "--images",
            s(&garbage),
            "--out",
            s(&out),
        ],
        &out,
        "garbage.jpg",
    );
    assert_fails(
        &[
            "reconstruct", "--whole-image",
            "--checkpoint",
            ckpt,
            "--images",
            s(&t.root.join("absent.png")),
            "--out",
            s(&out),
        ],
        &out,
        "absent.png",
    );
    // A zero-area box and a NaN box.
    let boxes = t.root.join("boxes.json");
    std::fs::write(
        &boxes,
        r#"{"good.png": [{"bbox": [10, 10, 10, 50], "right": true}]}"#,
    )
    .unwrap();
    assert_fails(
        &[
            "reconstruct",
            "--checkpoint",
            ckpt,
            "--images",
            s(&good),
            "--boxes",
            s(&boxes),
            "--out",
            s(&out),
        ],
        &out,
        "zero area",
    );
    std::fs::write(
        &boxes,
        r#"{"good.png": [{"bbox": [10, 10, NaN, 50], "right": true}]}"#,
    )
    .unwrap();
    assert_fails(
        &[
            "reconstruct",
            "--checkpoint",
            ckpt,
            "--images",
            s(&good),
            "--boxes",
            s(&boxes),
            "--out",
            s(&out),
        ],
        &out,
        "boxes.json",
    );
    // A checkpoint missing a key and with a mis-shaped one: one error naming both.
    let mut tensors = Tensor::read_safetensors(&t.ckpt).unwrap();
    tensors.retain(|(k, _)| k != "mano_head.decshape.weight");
    for (k, v) in tensors.iter_mut() {
        if k == "backbone.pos_embed" {
            *v = v.narrow(1, 0, 100);
        }
    }
    let broken = t.root.join("broken.safetensors");
    Tensor::write_safetensors(&tensors, &broken).unwrap();
    let args = [
        "reconstruct", "--whole-image",
        "--checkpoint",
        s(&broken),
        "--config",
        "tiny",
        "--images",
        s(&good),
        "--out",
        s(&out),
    ];
    assert_fails(&args, &out, "mano_head.decshape.weight");
    assert_fails(&args, &out, "backbone.pos_embed");
    // An unknown config field.
    let mut cfg = serde_json::to_value(Config::tiny().resolved()).unwrap();
    cfg["head"]["explicit"]["layers"] = serde_json::json!(3);
    let cfg_path = t.root.join("cfg.json");
    std::fs::write(&cfg_path, cfg.to_string()).unwrap();
    assert_fails(
        &[
            "reconstruct", "--whole-image",
            "--checkpoint",
            ckpt,
            "--config",
            s(&cfg_path),
            "--images",
            s(&good),
            "--out",
            s(&out),
        ],
        &out,
        "layers",
    );
    // Bad intrinsics and a left-hand MANO file are refused up front.
    assert_fails(
        &[
            "reconstruct", "--whole-image",
            "--checkpoint",
            ckpt,
            "--images",
            s(&good),
            "--intrinsics",
            "1,2,3",
            "--out",
            s(&out),
        ],
        &out,
        "intrinsics",
    );
}

#[test]
fn boxes_from_openpose_keypoints() {
    let t = setup();
    let img = t.root.join("kp.png");
    test_image().save(&img).unwrap();
    // Right hand: 21 confident keypoints spanning [60, 120] x [40, 130]; left hand:
    // too few confident keypoints, so HaMeR's demo (and this program) skips it.
    let right: Vec<f64> = (0..21)
        .flat_map(|k| [60.0 + 3.0 * k as f64, 40.0 + 4.5 * k as f64, 0.9])
        .collect();
    let left: Vec<f64> = (0..21)
        .flat_map(|k| [10.0 + k as f64, 10.0, if k < 3 { 0.9 } else { 0.1 }])
        .collect();
    let kp = t.root.join("kp_keypoints.json");
    let doc = serde_json::json!({"people": [{"hand_left_keypoints_2d": left, "hand_right_keypoints_2d": right}]});
    std::fs::write(&kp, doc.to_string()).unwrap();
    let out = t.root.join("out");
    let result = hamer(&[
        "reconstruct", "--checkpoint", s(&t.ckpt), "--images", s(&img), "--keypoints", s(&kp), "--out", s(&out),
    ]);
    assert!(result.status.success(), "{}", String::from_utf8_lossy(&result.stderr));
    let hand = read_json(&out.join("kp_0.json"));
    assert_eq!(hand["right"].as_bool(), Some(true));
    assert_eq!(hand["bbox"], serde_json::json!([60.0, 40.0, 120.0, 130.0]));
    assert!(!out.join("kp_1.json").exists(), "the unconfident left hand is skipped");
    assert_eq!(read_json(&out.join("summary.json"))["num_hands"].as_u64(), Some(1));
}

/// A model trained at another crop size than HaMeR's 256 (the cpu presets' 128 px) takes the
/// crops resized, and its hands land in the image as a 256 px model's would.
#[test]
fn a_model_of_another_input_size_reconstructs() {
    let dir = tempfile::tempdir().unwrap();
    let config = hamer::train::presets::preset("cpu_resnet").unwrap().model;
    assert_ne!(config.image_size, 256);
    let mano = mano::ManoModel::builtin(mano::Side::Right);
    tch::manual_seed(1);
    let ckpt = dir.path().join("cpu.safetensors");
    hamer::checkpoint::save(&Hamer::new(&config, &mano, Device::Cpu).unwrap(), &ckpt).unwrap();
    let img = dir.path().join("a.png");
    test_image().save(&img).unwrap();
    let out = dir.path().join("out");
    let result = hamer(&["reconstruct", "--whole-image", "--checkpoint", s(&ckpt), "--images", s(&img), "--out", s(&out)]);
    assert!(result.status.success(), "{}", String::from_utf8_lossy(&result.stderr));
    let hand = hamer::output::HandOutput::read(out.join("a_0.json")).unwrap();
    assert!(hand.keypoints_2d.iter().flatten().all(|v| v.is_finite()));
    assert_eq!(hand.vertices.len(), 778);
}
