//! Evaluation on HaMeR's own evaluation files (`hamer_evaluation_data/*.npz` with their
//! image folders), as the official `eval.py` runs it.
//!
//! * [`predict`] runs a model on every entry of a [`data::hamer_eval::EvalFile`], batch by
//!   batch: each batch's crops are made in parallel (rayon), go through the model and are
//!   dropped, so memory holds one batch of crops, never the whole set. The crop is the
//!   official evaluation loader's (`EvalFile::item`): HInt's subsets at rescale factor 2,
//!   FreiHAND and HO3D at −1 (the 192:256-expanded box). Left hands are mirrored before the
//!   network and its outputs mirrored back.
//! * [`score_pck`] is HaMeR's `EvaluatorPCK` on the predictions, with no model: PCK at
//!   [`PCK_THRESHOLDS`] of the 2D keypoints, a keypoint counted when its ground-truth
//!   confidence exceeds [`CONFIDENCE_MIN`] and correct when its distance is at most
//!   `threshold ·` the *unexpanded* box (`box_size /` the expansion factor, i.e.
//!   `box_size / 2` for HInt's files); the number reported is the unweighted mean over the
//!   21 keypoints of each keypoint's PCK (`kpAvg_pck_<thr>`), computed by
//!   [`metrics::protocols::pck`]. HInt ships its visible and occluded subsets as separate
//!   files (`*_vis.npz`, `*_occ.npz`): the paper's "Visible" and "Occluded" numbers are each
//!   file's own PCK over all its annotated keypoints.
//! * [`freihand_json`] and [`ho3d_json`] write what the two benchmarks' servers take (their
//!   ground truth is not public): `[xyz_list, verts_list]`, one 21 x 3 and one 778 x 3 list per
//!   entry in file order, metres, in the model frame (root-relative MANO output without the
//!   camera translation), as `eval.py`'s `save_preds_result` writes them. FreiHAND's are
//!   written as they are (OpenPose joint order). For HO3D the convention of the HaMeR line of
//!   work is applied (WiLoR's `pose_utils` for `HO3D-VAL`): joints reordered from OpenPose to
//!   HO3D's order with [`HO3D_FROM_OPENPOSE`] (`ho3d[i] = openpose[HO3D_FROM_OPENPOSE[i]]`),
//!   and joints and vertices turned into HO3D's OpenGL camera axes by negating y and z
//!   ([`opengl`]).
//!
//! The mask threshold follows HaMeR's `EvaluatorPCK` (geopavlakos/hamer
//! `hamer/utils/pose_utils.py` @3a01849, as the metric fixtures in
//! `shared/fixtures/metrics` record, and 4D-Humans' copy of the same class): `conf > 0.5`.
//! HInt's confidences are 0 or 1, so `> 0` would count the same keypoints.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use hamer::evaluate_npz::{predict, score_pck, NpzOptions};
//! let mano = mano::ManoModel::builtin(mano::Side::Right);
//! let model = hamer::checkpoint::load("model.safetensors".as_ref(), None, &mano, tch::Device::Cpu)?;
//! let file = data::hamer_eval::EvalFile::open("TEST_newdays_img_all.npz", "TEST_newdays_img")?;
//! let run = predict(&model, &file, &NpzOptions { batch_size: 16, rescale_factor: 2.0, skip_missing: false })?;
//! let score = score_pck(&run.predictions, &run.labels)?;
//! println!("PCK@0.05 {:?}", score.pck.thr_0_05);
//! # Ok(()) }
//! ```
use rayon::prelude::*;
use serde::Serialize;
use tch::{Kind, Tensor};

use data::hamer_eval::{EvalFile, EvalFileError};
use data::hamer_tars::{TarItem, NUM_KEYPOINTS};
use data::sample::NUM_VERTICES;
use metrics::report::PckAtThresholds;
use metrics::PointSets;

use crate::model::Hamer;

/// Side of the crops `EvalFile::item` makes (HaMeR's `IMAGE_SIZE`).
pub const CROP_SIZE: usize = 256;

/// HaMeR's HInt thresholds (`eval.py`: `pck_thresholds = [0.05, 0.1, 0.15]`).
pub const PCK_THRESHOLDS: [f64; 3] = [0.05, 0.1, 0.15];

/// A ground-truth keypoint counts when its confidence is above this (`gt_conf_2d > 0.5`).
pub const CONFIDENCE_MIN: f32 = 0.5;

/// HO3D's joint order from OpenPose's: `ho3d[i] = openpose[HO3D_FROM_OPENPOSE[i]]`.
/// HO3D lists the wrist, then the three joints of index, middle, pinky, ring and thumb
/// (MCP, PIP, DIP; MANO's kinematic order), then the tips of thumb, index, middle, ring and
/// pinky.
pub const HO3D_FROM_OPENPOSE: [usize; NUM_KEYPOINTS] =
    [0, 5, 6, 7, 9, 10, 11, 17, 18, 19, 13, 14, 15, 1, 2, 3, 4, 8, 12, 16, 20];

/// The benchmark server a prediction file is written for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Submission {
    /// FreiHAND's ([`freihand_json`]).
    Freihand,
    /// HO3D's ([`ho3d_json`]).
    Ho3d,
}

impl Submission {
    /// The prediction file's text for `predictions`.
    pub fn json(self, predictions: &[NpzPrediction]) -> String {
        match self {
            Submission::Freihand => freihand_json(predictions),
            Submission::Ho3d => ho3d_json(predictions),
        }
    }
}

/// One of the paper's evaluation sets, as HaMeR's `hamer/configs/datasets_eval.yaml` and
/// `eval.py` define it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalSet {
    /// The dataset's name in `eval.py` (`FREIHAND-VAL`, `NEWDAYS-TEST-VIS`, ...).
    pub name: &'static str,
    /// The npz file's name in `hamer_evaluation_data/`.
    pub file: &'static str,
    /// The crop's rescale factor.
    pub rescale_factor: f32,
    /// The server the predictions go to; `None` for the sets scored here (HInt's PCK).
    pub submission: Option<Submission>,
}

const fn hint_set(name: &'static str, file: &'static str) -> EvalSet {
    EvalSet { name, file, rescale_factor: 2.0, submission: None }
}

/// The paper's evaluation sets, in `eval.py`'s default order.
pub const EVAL_SETS: [EvalSet; 11] = [
    EvalSet { name: "FREIHAND-VAL", file: "freihand_val.npz", rescale_factor: -1.0, submission: Some(Submission::Freihand) },
    EvalSet { name: "HO3D-VAL", file: "ho3d_val.npz", rescale_factor: -1.0, submission: Some(Submission::Ho3d) },
    hint_set("NEWDAYS-TEST-ALL", "TEST_newdays_img_all.npz"),
    hint_set("NEWDAYS-TEST-VIS", "TEST_newdays_img_vis.npz"),
    hint_set("NEWDAYS-TEST-OCC", "TEST_newdays_img_occ.npz"),
    hint_set("EPICK-TEST-ALL", "TEST_epick_img_all.npz"),
    hint_set("EPICK-TEST-VIS", "TEST_epick_img_vis.npz"),
    hint_set("EPICK-TEST-OCC", "TEST_epick_img_occ.npz"),
    hint_set("EGO4D-TEST-ALL", "TEST_ego4d_img_all.npz"),
    hint_set("EGO4D-TEST-VIS", "TEST_ego4d_img_vis.npz"),
    hint_set("EGO4D-TEST-OCC", "TEST_ego4d_img_occ.npz"),
];

/// The paper's set whose npz file is called `file_name` (case-insensitive).
pub fn eval_set(file_name: &str) -> Option<&'static EvalSet> {
    EVAL_SETS.iter().find(|s| s.file.eq_ignore_ascii_case(file_name))
}

/// Errors of an evaluation on an npz file.
#[derive(Debug, thiserror::Error)]
pub enum NpzEvalError {
    /// The file or one of its entries cannot be read.
    #[error(transparent)]
    File(#[from] EvalFileError),
    /// An entry's image does not exist (and missing images are not skipped).
    #[error("{path}: entry {index}: image {image} does not exist (pass --skip-missing to skip such entries)")]
    MissingImage {
        /// The npz file.
        path: std::path::PathBuf,
        /// The entry.
        index: usize,
        /// The image path.
        image: std::path::PathBuf,
    },
    /// Every entry was skipped, or the file has none.
    #[error("{path}: no entries to evaluate ({skipped} skipped)")]
    Empty {
        /// The npz file.
        path: std::path::PathBuf,
        /// Entries skipped.
        skipped: usize,
    },
    /// The model's input size does not divide the evaluation crop.
    #[error("the model takes {size} px crops; evaluation crops are {CROP_SIZE} px, which must be a whole multiple of the model's")]
    CropSize {
        /// The model's `image_size`.
        size: i64,
    },
    /// A bad option.
    #[error("{0}")]
    Options(String),
    /// Predictions and labels do not pair up.
    #[error("{0}")]
    Mismatch(String),
    /// The model failed.
    #[error("model: {0}")]
    Model(#[from] crate::model::ModelError),
    /// The metric failed.
    #[error("metrics: {0}")]
    Metrics(#[from] metrics::MetricsError),
}

/// How to run an evaluation file.
#[derive(Clone, Debug)]
pub struct NpzOptions {
    /// Crops per forward pass (and per parallel cropping round).
    pub batch_size: usize,
    /// 2 (HInt) or −1 (FreiHAND, HO3D: the 192:256-expanded box), see `EvalFile::item`.
    pub rescale_factor: f32,
    /// Skip entries whose image is missing or unreadable (counted in [`NpzRun::skipped`])
    /// instead of failing.
    pub skip_missing: bool,
}

/// What scoring needs of one entry (no pixels).
#[derive(Clone, Debug, PartialEq)]
pub struct ItemLabels {
    /// The entry's index in the file.
    pub index: usize,
    /// Ground-truth keypoints in normalised crop coordinates (`pixel / 256 − 0.5`) of the
    /// crop the network saw (mirrored for left hands), with confidence.
    pub keypoints_2d: [[f32; 3]; NUM_KEYPOINTS],
    /// Box centre in the original image, pixels.
    pub box_center: [f32; 2],
    /// Side of the square region cropped, pixels (HaMeR's `box_size`).
    pub box_size: f32,
    /// The unexpanded box, pixels (`EvalFile::unexpanded_box_size`): PCK thresholds are
    /// fractions of it.
    pub unexpanded_box_size: f32,
    /// Right hand (left hands are mirrored into the crop).
    pub right: bool,
}

impl ItemLabels {
    /// The labels of `item`, entry `index` of `file`.
    pub fn of(item: &TarItem, file: &EvalFile, index: usize) -> Self {
        let keypoints_2d = item.keypoints_2d;
        ItemLabels {
            index,
            keypoints_2d,
            box_center: item.box_center,
            box_size: item.box_size,
            unexpanded_box_size: file.unexpanded_box_size(index),
            right: file.is_right(index),
        }
    }
}

/// The model's predictions for one entry.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NpzPrediction {
    /// The entry's index in the file.
    pub index: usize,
    /// 2D keypoints as the network outputs them: normalised crop coordinates of the crop it
    /// saw (mirrored for left hands).
    pub keypoints_2d_crop: [[f32; 2]; NUM_KEYPOINTS],
    /// 2D keypoints in the original image's pixels (mirrored back for left hands).
    pub keypoints_2d: [[f32; 2]; NUM_KEYPOINTS],
    /// 3D keypoints (OpenPose order) in the model frame, metres, without the camera
    /// translation; x negated back for left hands.
    pub keypoints_3d: [[f32; 3]; NUM_KEYPOINTS],
    /// The 778 MANO vertices in the same frame.
    pub vertices: Vec<[f32; 3]>,
}

/// An entry left out, with why.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Skipped {
    /// The entry's index in the file.
    pub index: usize,
    /// Why.
    pub reason: String,
}

/// Predictions and labels of the entries evaluated (in file order), and those skipped.
#[derive(Clone, Debug)]
pub struct NpzRun {
    /// One per entry evaluated.
    pub predictions: Vec<NpzPrediction>,
    /// The same entries' labels.
    pub labels: Vec<ItemLabels>,
    /// Entries skipped (`skip_missing`).
    pub skipped: Vec<Skipped>,
}

/// PCK of one file.
#[derive(Clone, Debug, PartialEq)]
pub struct NpzScore {
    /// `kpAvg` PCK at [`PCK_THRESHOLDS`]; `None` where a keypoint is never annotated (HaMeR's
    /// NaN).
    pub pck: PckAtThresholds,
    /// Entries scored.
    pub samples: usize,
    /// Keypoints annotated (confidence above [`CONFIDENCE_MIN`]) over all entries.
    pub annotated: usize,
}

/// Checks `rescale_factor` (positive or exactly −1).
///
/// # Errors
/// [`NpzEvalError::Options`] naming the value.
pub fn check_rescale_factor(rescale_factor: f32) -> Result<(), NpzEvalError> {
    if rescale_factor == -1.0 || rescale_factor.is_finite() && rescale_factor > 0.0 {
        Ok(())
    } else {
        Err(NpzEvalError::Options(format!("rescale factor must be positive or -1, got {rescale_factor}")))
    }
}

/// The entries of `file` whose image exists, and those skipped (all of them are errors
/// unless `skip_missing`). Checking costs one `stat` per entry, so a missing folder or a
/// typo fails before any model is run.
///
/// # Errors
/// [`NpzEvalError::MissingImage`] for the first missing image, [`NpzEvalError::Empty`]
/// when no entry is left.
pub fn check_images(file: &EvalFile, skip_missing: bool) -> Result<(Vec<usize>, Vec<Skipped>), NpzEvalError> {
    let mut kept = Vec::with_capacity(file.len());
    let mut skipped = Vec::new();
    for i in 0..file.len() {
        let image = file.image_path(i);
        if image.is_file() {
            kept.push(i);
        } else if skip_missing {
            skipped.push(Skipped { index: i, reason: format!("image {} does not exist", image.display()) });
        } else {
            return Err(NpzEvalError::MissingImage { path: file.path().to_path_buf(), index: i, image });
        }
    }
    if kept.is_empty() {
        return Err(NpzEvalError::Empty { path: file.path().to_path_buf(), skipped: skipped.len() });
    }
    Ok((kept, skipped))
}

/// A normalised crop coordinate `xy` of the crop of an entry (centre `center`, side
/// `box_size`, mirrored when not `right`) in the original image's pixels. The official crop
/// of a left hand mirrors the image (`x → W − 1 − x`, the centre with it), so the mirror
/// cancels out and `x = cx − u · box_size`.
pub fn crop_to_image(center: [f32; 2], box_size: f32, right: bool, xy: [f32; 2]) -> [f32; 2] {
    let sx = if right { 1.0 } else { -1.0 };
    [center[0] + sx * xy[0] * box_size, center[1] + xy[1] * box_size]
}

/// Averages `factor x factor` blocks of a CHW crop of side `side` (for models trained on
/// smaller crops than HaMeR's 256 px; a no-op copy at factor 1).
fn downsample(img: &[f32], side: usize, factor: usize) -> Vec<f32> {
    if factor == 1 {
        return img.to_vec();
    }
    let out_side = side / factor;
    let norm = 1.0 / (factor * factor) as f32;
    let mut out = vec![0f32; 3 * out_side * out_side];
    for c in 0..3 {
        for y in 0..out_side {
            for x in 0..out_side {
                let mut sum = 0f32;
                for dy in 0..factor {
                    let row = c * side * side + (y * factor + dy) * side + x * factor;
                    sum += img[row..row + factor].iter().sum::<f32>();
                }
                out[c * out_side * out_side + y * out_side + x] = sum * norm;
            }
        }
    }
    out
}

fn floats(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(t.to_device(tch::Device::Cpu).to_kind(Kind::Float).flatten(0, -1)).expect("a float tensor converts to Vec<f32>")
}

/// Runs `model` on every entry of `file` (those whose image is missing skipped when
/// `opts.skip_missing`), `opts.batch_size` crops at a time, and maps its outputs back to
/// the entries (see the module docs).
///
/// # Errors
/// A bad option, a missing image (without `skip_missing`), an unreadable image (without
/// `skip_missing`; the error names the entry), a model whose crop size does not divide
/// 256, or a failed forward pass.
pub fn predict(model: &Hamer, file: &EvalFile, opts: &NpzOptions) -> Result<NpzRun, NpzEvalError> {
    if opts.batch_size == 0 {
        return Err(NpzEvalError::Options("batch size must be at least 1".into()));
    }
    check_rescale_factor(opts.rescale_factor)?;
    let size = model.config().image_size;
    if size <= 0 || CROP_SIZE % size as usize != 0 {
        return Err(NpzEvalError::CropSize { size });
    }
    let (size, factor) = (size as usize, CROP_SIZE / size as usize);
    let (kept, mut skipped) = check_images(file, opts.skip_missing)?;
    let mut predictions = Vec::with_capacity(kept.len());
    let mut labels = Vec::with_capacity(kept.len());
    for chunk in kept.chunks(opts.batch_size) {
        // Crops of this batch only, made in parallel; they are dropped after the forward pass.
        let items: Vec<(usize, Result<TarItem, EvalFileError>)> = chunk.par_iter().map(|&i| (i, file.item(i, opts.rescale_factor))).collect();
        let mut batch = Vec::with_capacity(items.len());
        for (i, item) in items {
            match item {
                Ok(item) => batch.push((i, item)),
                Err(e) if opts.skip_missing => skipped.push(Skipped { index: i, reason: e.to_string() }),
                Err(e) => return Err(e.into()),
            }
        }
        if batch.is_empty() {
            continue;
        }
        let pixels: Vec<f32> = batch.par_iter().flat_map_iter(|(_, item)| downsample(&item.img, CROP_SIZE, factor)).collect();
        // B x 3 x S x S
        let img = Tensor::from_slice(&pixels).view([batch.len() as i64, 3, size as i64, size as i64]);
        drop(pixels);
        let out = model.forward(&img)?;
        let (kp2, kp3, verts) = (floats(&out.keypoints_2d), floats(&out.keypoints_3d), floats(&out.vertices));
        for (b, (i, item)) in batch.iter().enumerate() {
            let label = ItemLabels::of(item, file, *i);
            let sx = if label.right { 1.0 } else { -1.0 };
            let crop: [[f32; 2]; NUM_KEYPOINTS] = std::array::from_fn(|k| [kp2[(b * NUM_KEYPOINTS + k) * 2], kp2[(b * NUM_KEYPOINTS + k) * 2 + 1]]);
            let keypoints_2d = crop.map(|p| crop_to_image(label.box_center, label.box_size, label.right, p));
            let point = |v: &[f32], j: usize| [sx * v[3 * j], v[3 * j + 1], v[3 * j + 2]];
            let keypoints_3d = std::array::from_fn(|k| point(&kp3, b * NUM_KEYPOINTS + k));
            let vertices = (0..NUM_VERTICES).map(|v| point(&verts, b * NUM_VERTICES + v)).collect();
            predictions.push(NpzPrediction { index: *i, keypoints_2d_crop: crop, keypoints_2d, keypoints_3d, vertices });
            labels.push(label);
        }
    }
    if predictions.is_empty() {
        return Err(NpzEvalError::Empty { path: file.path().to_path_buf(), skipped: skipped.len() });
    }
    skipped.sort_by_key(|s| s.index);
    Ok(NpzRun { predictions, labels, skipped })
}

/// HaMeR's PCK of `predictions` against `labels` (paired in order, the same entries): see
/// the module docs. Distances are measured in the pixels of the crop frame (normalised
/// coordinates times `box_size`), thresholds are fractions of `unexpanded_box_size`.
///
/// # Errors
/// [`NpzEvalError::Mismatch`] when the two lists differ in length or pair different
/// entries, [`NpzEvalError::Empty`]-like [`NpzEvalError::Mismatch`] for no entries.
pub fn score_pck(predictions: &[NpzPrediction], labels: &[ItemLabels]) -> Result<NpzScore, NpzEvalError> {
    if predictions.len() != labels.len() {
        return Err(NpzEvalError::Mismatch(format!("{} predictions for {} labelled entries", predictions.len(), labels.len())));
    }
    if predictions.is_empty() {
        return Err(NpzEvalError::Mismatch("no predictions to score".into()));
    }
    if let Some((p, l)) = predictions.iter().zip(labels).find(|(p, l)| p.index != l.index) {
        return Err(NpzEvalError::Mismatch(format!("prediction of entry {} paired with the labels of entry {}", p.index, l.index)));
    }
    let px = |xy: [f32; 2], side: f32| [f64::from(xy[0]) * f64::from(side), f64::from(xy[1]) * f64::from(side)];
    let gt: Vec<[f64; 2]> = labels.iter().flat_map(|l| l.keypoints_2d.iter().map(|k| px([k[0], k[1]], l.box_size))).collect();
    let pred: Vec<[f64; 2]> = predictions.iter().zip(labels).flat_map(|(p, l)| p.keypoints_2d_crop.iter().map(|&k| px(k, l.box_size))).collect();
    let mask: Vec<bool> = labels.iter().flat_map(|l| l.keypoints_2d.iter().map(|k| k[2] > CONFIDENCE_MIN)).collect();
    let scale: Vec<f64> = labels.iter().map(|l| f64::from(l.unexpanded_box_size)).collect();
    let (gt, pred) = (PointSets::new(NUM_KEYPOINTS, gt)?, PointSets::new(NUM_KEYPOINTS, pred)?);
    let at = |thr: f64| -> Result<Option<f64>, NpzEvalError> {
        let p = metrics::protocols::pck(&gt, &pred, &mask, &scale, thr)?;
        Ok(p.kp_avg.is_finite().then_some(p.kp_avg))
    };
    Ok(NpzScore {
        pck: PckAtThresholds { thr_0_05: at(PCK_THRESHOLDS[0])?, thr_0_1: at(PCK_THRESHOLDS[1])?, thr_0_15: at(PCK_THRESHOLDS[2])? },
        samples: labels.len(),
        annotated: mask.iter().filter(|&&m| m).count(),
    })
}

/// A point in HO3D's OpenGL camera axes (y up, z towards the viewer): y and z negated.
pub fn opengl(p: [f32; 3]) -> [f32; 3] {
    [p[0], -p[1], -p[2]]
}

/// 21 OpenPose-order keypoints in HO3D's joint order and axes ([`HO3D_FROM_OPENPOSE`],
/// [`opengl`]).
pub fn openpose_to_ho3d(points: &[[f32; 3]; NUM_KEYPOINTS]) -> [[f32; 3]; NUM_KEYPOINTS] {
    HO3D_FROM_OPENPOSE.map(|j| opengl(points[j]))
}

/// FreiHAND's submission: `[xyz_list, verts_list]` of `predictions` in order, as they are.
pub fn freihand_json(predictions: &[NpzPrediction]) -> String {
    let xyz: Vec<&[[f32; 3]; NUM_KEYPOINTS]> = predictions.iter().map(|p| &p.keypoints_3d).collect();
    let verts: Vec<&Vec<[f32; 3]>> = predictions.iter().map(|p| &p.vertices).collect();
    serde_json::to_string(&(xyz, verts)).expect("lists of finite or non-finite floats serialise")
}

/// HO3D's submission: `[xyz_list, verts_list]` of `predictions` in order, joints in HO3D's
/// order, joints and vertices in OpenGL axes ([`openpose_to_ho3d`]).
pub fn ho3d_json(predictions: &[NpzPrediction]) -> String {
    let xyz: Vec<[[f32; 3]; NUM_KEYPOINTS]> = predictions.iter().map(|p| openpose_to_ho3d(&p.keypoints_3d)).collect();
    let verts: Vec<Vec<[f32; 3]>> = predictions.iter().map(|p| p.vertices.iter().map(|&v| opengl(v)).collect()).collect();
    serde_json::to_string(&(xyz, verts)).expect("lists of floats serialise")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An entry with every keypoint annotated at (0, 0) of a crop of side `box_size`
    /// around an unexpanded box of `box_size / 2`.
    fn labels(index: usize, box_size: f32, right: bool) -> ItemLabels {
        ItemLabels { index, keypoints_2d: [[0.0, 0.0, 1.0]; NUM_KEYPOINTS], box_center: [300.0, 200.0], box_size, unexpanded_box_size: box_size / 2.0, right }
    }

    /// A prediction of entry `index` with keypoint k offset by `offsets[k]` (normalised crop
    /// units, along x).
    fn prediction(index: usize, offsets: [f32; NUM_KEYPOINTS]) -> NpzPrediction {
        NpzPrediction {
            index,
            keypoints_2d_crop: offsets.map(|d| [d, 0.0]),
            keypoints_2d: [[0.0; 2]; NUM_KEYPOINTS],
            keypoints_3d: [[0.0; 3]; NUM_KEYPOINTS],
            vertices: vec![[0.0; 3]; NUM_VERTICES],
        }
    }

    fn pck(score: &NpzScore) -> [Option<f64>; 3] {
        [score.pck.thr_0_05, score.pck.thr_0_1, score.pck.thr_0_15]
    }

    #[test]
    fn pck_counts_offsets_at_known_fractions_of_the_unexpanded_box() {
        // Crop 200 px, unexpanded box 100 px. An offset of u crop units is 200 u px, i.e.
        // 2u of the unexpanded box: u = 0.02 → 0.04 (correct at every threshold), 0.04 →
        // 0.08 (from 0.1 on), 0.07 → 0.14 (at 0.15 only), 0.1 → 0.2 (never).
        let offsets: [f32; NUM_KEYPOINTS] = std::array::from_fn(|k| [0.02, 0.04, 0.07, 0.1][k % 4]);
        let score = score_pck(&[prediction(0, offsets)], &[labels(0, 200.0, true)]).unwrap();
        // Keypoints 0..20 by k % 4: 6 of class 0, 5 each of classes 1, 2, 3.
        assert_eq!(pck(&score), [Some(6.0 / 21.0), Some(11.0 / 21.0), Some(16.0 / 21.0)]);
        assert_eq!((score.samples, score.annotated), (1, 21));
    }

    #[test]
    fn pck_is_the_mean_over_keypoints_of_each_keypoints_pck() {
        // Two entries: the first exact, the second off by 0.2 (never correct) on keypoint 0
        // only, whose confidence there is 0.3 (not counted). So keypoint 0 has one annotated
        // sample, correct; every other keypoint two, both correct except keypoint 1 of
        // entry 1, off by 0.2: keypoint 1 gets 1/2, the mean (20 + 0.5) / 21.
        let mut l1 = labels(1, 100.0, false);
        l1.keypoints_2d[0][2] = 0.3;
        let mut off = [0.0; NUM_KEYPOINTS];
        off[0] = 0.2;
        off[1] = 0.2;
        let score = score_pck(&[prediction(0, [0.0; NUM_KEYPOINTS]), prediction(1, off)], &[labels(0, 100.0, true), l1]).unwrap();
        let want = Some(20.5 / 21.0);
        assert_eq!(pck(&score), [want, want, want]);
        assert_eq!(score.annotated, 41);
    }

    #[test]
    fn pck_exact_hit_on_the_threshold_counts() {
        // 1/16 of a 256 px crop = 16 px, exactly 0.1 of a 160 px unexpanded box (values
        // exact in binary, so the comparison is the boundary itself).
        let mut l = labels(0, 256.0, true);
        l.unexpanded_box_size = 160.0;
        let score = score_pck(&[prediction(0, [0.0625; NUM_KEYPOINTS])], &[l]).unwrap();
        assert_eq!(pck(&score), [Some(0.0), Some(1.0), Some(1.0)]);
    }

    #[test]
    fn a_keypoint_never_annotated_gives_no_pck_as_hamers_nan() {
        let mut l = labels(0, 100.0, true);
        l.keypoints_2d[20][2] = 0.0;
        let score = score_pck(&[prediction(0, [0.0; NUM_KEYPOINTS])], &[l]).unwrap();
        assert_eq!(pck(&score), [None, None, None]);
        assert_eq!(score.annotated, 20);
    }

    #[test]
    fn left_hands_score_in_the_crop_they_were_seen_in() {
        // The same crop-frame prediction scores the same for a left hand as for a right one:
        // the metric lives in the (mirrored) crop, where the labels are mirrored too.
        let offsets: [f32; NUM_KEYPOINTS] = std::array::from_fn(|k| if k < 7 { 0.01 } else { 0.3 });
        let right = score_pck(&[prediction(0, offsets)], &[labels(0, 100.0, true)]).unwrap();
        let left = score_pck(&[prediction(0, offsets)], &[labels(0, 100.0, false)]).unwrap();
        assert_eq!(pck(&left), pck(&right));
        assert_eq!(pck(&left)[0], Some(7.0 / 21.0));
    }

    #[test]
    fn scoring_refuses_unpaired_inputs() {
        let err = score_pck(&[prediction(0, [0.0; NUM_KEYPOINTS])], &[]).unwrap_err().to_string();
        assert_eq!(err, "1 predictions for 0 labelled entries");
        let err = score_pck(&[prediction(3, [0.0; NUM_KEYPOINTS])], &[labels(4, 100.0, true)]).unwrap_err().to_string();
        assert_eq!(err, "prediction of entry 3 paired with the labels of entry 4");
    }

    #[test]
    fn crop_coordinates_map_back_to_the_fixtures_pixels_for_both_hands() {
        // The fixture's ground truth, cropped by the official loader, maps back to the npz's
        // own pixel keypoints (three left and three right hands, both rescale factors).
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/hamer_data");
        let file = EvalFile::open(root.join("eval.npz"), root.join("eval_images")).unwrap();
        let mut worst = 0f32;
        for rf in [2.0, -1.0] {
            for i in 0..file.len() {
                let item = file.item(i, rf).unwrap();
                let l = ItemLabels::of(&item, &file, i);
                assert_eq!(l.right, file.hands[i].right != 0.0);
                for (k, g) in l.keypoints_2d.iter().enumerate() {
                    let back = crop_to_image(l.box_center, l.box_size, l.right, [g[0], g[1]]);
                    let want = file.hands[i].keypoints_2d[k];
                    worst = worst.max((back[0] - want[0]).abs()).max((back[1] - want[1]).abs());
                }
            }
        }
        // f32 rounding of the crop transform on boxes of up to 2 x 82 px.
        assert!(worst < 2e-4, "pixels off by {worst}");
        assert_eq!((0..file.len()).filter(|&i| !file.is_right(i)).count(), 3);
    }

    #[test]
    fn unexpanded_box_is_half_the_hint_crop() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/hamer_data");
        let file = EvalFile::open(root.join("eval.npz"), root.join("eval_images")).unwrap();
        for i in 0..file.len() {
            assert_eq!(file.box_size(i, 2.0) / 2.0, file.unexpanded_box_size(i));
            // FreiHAND / HO3D: the 192:256 expansion of a square box is 4/3 of it.
            let ratio = file.box_size(i, -1.0) / file.unexpanded_box_size(i);
            assert!((ratio - 4.0 / 3.0).abs() < 1e-5, "entry {i}: {ratio}");
        }
    }

    #[test]
    fn ho3d_reorders_joints_and_flips_y_and_z() {
        // Joint j at (j, 10 + j, 100 + j).
        let op: [[f32; 3]; NUM_KEYPOINTS] = std::array::from_fn(|j| [j as f32, 10.0 + j as f32, 100.0 + j as f32]);
        let ho3d = openpose_to_ho3d(&op);
        let xs: Vec<f32> = ho3d.iter().map(|p| p[0]).collect();
        let want = [0, 5, 6, 7, 9, 10, 11, 17, 18, 19, 13, 14, 15, 1, 2, 3, 4, 8, 12, 16, 20].map(|j| j as f32);
        assert_eq!(xs, want);
        // HO3D's joint 13 is the thumb MCP (OpenPose 1), 16 the thumb tip (OpenPose 4).
        assert_eq!(ho3d[13], [1.0, -11.0, -101.0]);
        assert_eq!(ho3d[16], [4.0, -14.0, -104.0]);
        assert_eq!(ho3d[20], [20.0, -30.0, -120.0]);
        // A permutation: every OpenPose joint appears once.
        let mut seen = HO3D_FROM_OPENPOSE;
        seen.sort_unstable();
        assert_eq!(seen, std::array::from_fn(|j| j));
    }

    #[test]
    fn submission_files_hold_joint_and_vertex_lists_in_order() {
        let mut p = prediction(0, [0.0; NUM_KEYPOINTS]);
        p.keypoints_3d[1] = [0.5, 0.25, -0.125];
        p.vertices[777] = [1.0, 2.0, 3.0];
        let preds = [p.clone(), prediction(1, [0.0; NUM_KEYPOINTS])];
        let fh: serde_json::Value = serde_json::from_str(&freihand_json(&preds)).unwrap();
        assert_eq!(fh.as_array().unwrap().len(), 2);
        assert_eq!(fh[0].as_array().unwrap().len(), 2);
        assert_eq!(fh[0][0].as_array().unwrap().len(), 21);
        assert_eq!(fh[1][0].as_array().unwrap().len(), 778);
        assert_eq!(fh[0][0][1], serde_json::json!([0.5, 0.25, -0.125]));
        assert_eq!(fh[1][0][777], serde_json::json!([1.0, 2.0, 3.0]));
        let ho: serde_json::Value = serde_json::from_str(&ho3d_json(&preds)).unwrap();
        // OpenPose joint 1 (thumb MCP) is HO3D's joint 13.
        assert_eq!(ho[0][0][13], serde_json::json!([0.5, -0.25, 0.125]));
        assert_eq!(ho[1][0][777], serde_json::json!([1.0, -2.0, -3.0]));
    }

    #[test]
    fn downsampling_averages_blocks() {
        let side = 4;
        let img: Vec<f32> = (0..3 * side * side).map(|v| v as f32).collect();
        let out = downsample(&img, side, 2);
        // Channel 0, block (0, 0): 0, 1, 4, 5.
        assert_eq!(out[0], 2.5);
        // Channel 2, block (1, 1): 42, 43, 46, 47.
        assert_eq!(out[2 * 4 + 3], 44.5);
        assert_eq!(downsample(&img, side, 1), img);
    }

    #[test]
    fn the_papers_sets_are_found_by_file_name() {
        let fh = eval_set("FreiHAND_val.npz").unwrap();
        assert_eq!((fh.name, fh.rescale_factor, fh.submission), ("FREIHAND-VAL", -1.0, Some(Submission::Freihand)));
        let ho = eval_set("ho3d_val.npz").unwrap();
        assert_eq!((ho.rescale_factor, ho.submission), (-1.0, Some(Submission::Ho3d)));
        let occ = eval_set("TEST_ego4d_img_occ.npz").unwrap();
        assert_eq!((occ.name, occ.rescale_factor, occ.submission), ("EGO4D-TEST-OCC", 2.0, None));
        assert!(eval_set("eval.npz").is_none());
        assert_eq!(EVAL_SETS.iter().filter(|s| s.submission.is_none()).count(), 9);
    }

    #[test]
    fn rescale_factor_must_be_positive_or_minus_one() {
        assert!(check_rescale_factor(2.0).is_ok() && check_rescale_factor(-1.0).is_ok());
        for bad in [0.0, -2.0, f32::NAN] {
            assert!(check_rescale_factor(bad).unwrap_err().to_string().contains("positive or -1"), "{bad}");
        }
    }
}
