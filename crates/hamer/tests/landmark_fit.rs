//! The checkpoint-free reconstruction (MediaPipe Hands on the TFLite executor, then
//! `hamer::landmark_fit`) measured where ground truth exists and on real photos:
//!
//! * the synthetic world's studio domain (hands of the built-in MANO model rendered by the
//!   project's ray tracer, full 3D labels): the share of hands the real detector finds, how
//!   often it gives their side right, and the Procrustes-aligned keypoint and vertex errors
//!   (PA-MPJPE, PA-MPVPE) of the fitted mesh against the rendered one, over the hands found
//!   with the right side (a hand fitted as its mirror image cannot be aligned by a rotation).
//!   The built-in hand is not MANO and the renders are not photos, so the detector finds
//!   fewer of them than of real hands and guesses their side near chance: the floors below are
//!   set under the measured values (13 of 40 found, 6 of them with the right side, PA-MPJPE
//!   17.1 mm, PA-MPVPE 17.2 mm) to catch a regression, not to praise the detector;
//! * the photos of `tests/fixtures/images`: the mean distance between the fitted hand's
//!   projected keypoints and the landmarks it was fitted to, in pixels and as a share of the
//!   hand's box diagonal.
//!
//! Both need the hand models that `cargo xtask setup` installs (`cargo xtask test` runs it).
use std::path::{Path, PathBuf};

use data::boxes::HandBox;
use data::preprocess::{CropInfo, DEFAULT_RESCALE_FACTOR};
use data::synth::{Domain, SynthConfig, World};
use detect::hands::{Hand, HandDetector, Options};
use detect::models::HandModels;
use hamer::inference::HandReconstruction;
use hamer::landmark_fit::{LandmarkFitter, Landmarks};
use metrics::protocols::{compute_similarity_transform, mean_distance};

/// Synthetic frames scored (studio domain, one hand each).
const SYNTHETIC_FRAMES: usize = 40;
/// Smallest share of the synthetic hands the detector must find (either side).
const MIN_DETECTION_RATE: f64 = 0.25;
/// Largest mean PA-MPJPE / PA-MPVPE allowed over the hands found with the right side, mm.
const MAX_PA_MPJPE_MM: f64 = 22.0;
const MAX_PA_MPVPE_MM: f64 = 22.0;
/// Largest mean reprojection error allowed per real-photo hand, share of its box diagonal.
const MAX_REPROJECTION: f64 = 0.05;

fn detector() -> HandDetector {
    let models = HandModels::locate(None).expect("the hand models are installed by `cargo xtask setup`");
    HandDetector::new(&models, tch::Device::Cpu).expect("the hand models load")
}

fn fitter() -> LandmarkFitter {
    LandmarkFitter::new(&mano::ManoModel::builtin(mano::Side::Right)).unwrap()
}

fn fit(fitter: &LandmarkFitter, hand: &Hand, width: u32, height: u32) -> HandReconstruction {
    let hand_box = HandBox::new(hand.bbox, hand.right).unwrap();
    let crop = CropInfo::new(&hand_box, width, height, DEFAULT_RESCALE_FACTOR).unwrap();
    fitter.fit(&Landmarks::from_detection(hand), &crop, None).unwrap()
}

fn f64s(points: &[[f32; 3]]) -> Vec<[f64; 3]> {
    points.iter().map(|p| p.map(f64::from)).collect()
}

/// Procrustes-aligned mean distance, millimetres.
fn pa_error_mm(pred: &[[f32; 3]], gt: &[[f32; 3]]) -> f64 {
    let (pred, gt) = (f64s(pred), f64s(gt));
    mean_distance(&compute_similarity_transform(&pred, &gt), &gt) * 1e3
}

fn iou(a: [f32; 4], b: [f32; 4]) -> f32 {
    let ix = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let iy = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = ix * iy;
    let area = |r: [f32; 4]| (r[2] - r[0]) * (r[3] - r[1]);
    inter / (area(a) + area(b) - inter)
}

#[test]
fn synthetic_hands_are_found_and_fitted_close_to_the_truth() {
    let detector = detector();
    let fitter = fitter();
    let world = World::new(SynthConfig::single(Domain::Studio, 11, SYNTHETIC_FRAMES, 256), data::synth::HandModels::builtin().unwrap()).unwrap();
    let samples = world.generate(0..SYNTHETIC_FRAMES).unwrap();
    let (mut found, mut wrong_side) = (0, 0);
    let (mut mpjpe, mut mpvpe) = (Vec::new(), Vec::new());
    for sample in &samples {
        let labels = &sample.labels;
        let hands = detector.detect(&sample.image, &Options::mediapipe_defaults()).unwrap();
        // The detection of the labelled hand: the one whose box overlaps its box most.
        let Some(hand) = hands.iter().filter(|h| iou(h.bbox, labels.bbox) > 0.3).max_by(|a, b| iou(a.bbox, labels.bbox).total_cmp(&iou(b.bbox, labels.bbox))) else {
            continue;
        };
        found += 1;
        if hand.right != labels.right {
            wrong_side += 1;
            continue;
        }
        let fitted = fit(&fitter, hand, sample.image.width(), sample.image.height());
        mpjpe.push(pa_error_mm(&fitted.keypoints_3d, labels.keypoints_3d.as_ref().unwrap()));
        mpvpe.push(pa_error_mm(&fitted.vertices, labels.vertices.as_ref().unwrap()));
    }
    let rate = found as f64 / SYNTHETIC_FRAMES as f64;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    eprintln!(
        "synthetic studio hands: {found}/{SYNTHETIC_FRAMES} found ({:.0} %), {} of them with the right side; \
         PA-MPJPE {:.1} mm, PA-MPVPE {:.1} mm (mean over those)",
        100.0 * rate,
        found - wrong_side,
        mean(&mpjpe),
        mean(&mpvpe)
    );
    assert!(!mpjpe.is_empty(), "no synthetic hand was found with its right side");
    assert!(rate >= MIN_DETECTION_RATE, "detection rate {rate}");
    assert!(mean(&mpjpe) <= MAX_PA_MPJPE_MM, "PA-MPJPE {} mm", mean(&mpjpe));
    assert!(mean(&mpvpe) <= MAX_PA_MPVPE_MM, "PA-MPVPE {} mm", mean(&mpvpe));
}

fn photos() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/images");
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "jpg")).collect();
    files.sort();
    files
}

#[test]
fn fitted_hands_reproject_onto_the_photos_landmarks() {
    let detector = detector();
    let fitter = fitter();
    let mut hands_seen = 0;
    for path in photos() {
        let image = data::preprocess::load_rgb(&path).unwrap();
        for (k, hand) in detector.detect(&image, &Options::mediapipe_defaults()).unwrap().iter().enumerate() {
            let fitted = fit(&fitter, hand, image.width(), image.height());
            let report = fitted.fit.expect("a fitted hand carries its report");
            let [x0, y0, x1, y1] = hand.bbox;
            let diagonal = f64::from((x1 - x0).hypot(y1 - y0));
            // The report's number is the mean over the 21 keypoints of the written 2D keypoints.
            let mean: f64 = fitted
                .keypoints_2d
                .iter()
                .zip(&hand.keypoints_2d)
                .map(|(p, q)| f64::from(p[0] - q[0]).hypot(f64::from(p[1] - q[1])))
                .sum::<f64>()
                / 21.0;
            assert!((mean - report.reprojection_px).abs() < 1e-3, "{mean} vs {}", report.reprojection_px);
            eprintln!(
                "{} hand {k} ({}): reprojection {:.1} px = {:.2} % of the box diagonal ({diagonal:.0} px); \
                 world landmarks fitted to {:.1} mm; {} iterations",
                path.file_name().unwrap().to_string_lossy(),
                if hand.right { "right" } else { "left" },
                report.reprojection_px,
                100.0 * report.reprojection_px / diagonal,
                report.world_error_mm,
                report.iterations
            );
            assert!(report.reprojection_px / diagonal <= MAX_REPROJECTION, "{}: hand {k}", path.display());
            // The written record is consistent with the network path's conventions.
            assert_eq!(fitted.crop.right, hand.right);
            assert!(fitted.camera.cam_t[2] > 0.0);
            assert_eq!((fitted.vertices.len(), fitted.hand_pose.len(), fitted.betas.len()), (778, 15, 10));
            hands_seen += 1;
        }
    }
    assert_eq!(hands_seen, 5, "the five photos hold 2 + 0 + 1 + 0 + 2 hands");
}
