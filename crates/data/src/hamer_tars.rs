//! HaMeR's released training data: its webdataset shards, read as the official loader reads
//! them (`ImageDataset.load_tars_as_webdataset` and `process_webdataset_tar_item` of
//! geopavlakos/hamer, with `get_example` of its dataset utilities).
//!
//! # The shards
//! Plain tar files (`<dataset>-train/{000000..N}.tar`). A sample is the run of consecutive
//! members sharing a key (webdataset's rule: the member path up to the first `.` of its file
//! name): `<key>.jpg` / `.jpeg` / `.png`, `<key>.data.pyd` (a pickle of a list of dicts, one
//! per hand, read by the safe [`pickle`] reader: numpy arrays and object arrays, nothing
//! executed) and optionally `<key>.detection.npz` (`masks`: hands x H x W booleans, indexed by
//! the hand's `extra_info.detection_npz_idx`). Images are decoded as PIL's `convert("RGB")`
//! (grey replicated, alpha dropped, no EXIF rotation).
//!
//! # The filters ([`FilterConfig::low1`])
//! HaMeR's `data_filtering/low1` with the default `BETAS_REG`, in the official order:
//! [`suppress_bad_keypoints`] (confidence below 0.3 set to 0), [`suppress_bad_betas`] (a
//! hand whose betas exceed 3 in magnitude loses them), [`poses_betas_simultaneous`] (both or
//! neither), [`enough_keypoints`] (more than 4 keypoints with confidence above 0; a hand
//! with fewer is dropped), [`reprojection_ok`] (`reprojection_loss` below 31000, or absent;
//! else dropped), then [`betas_for_regularisation`] (hands without betas get zero betas
//! marked available). [`FilterCounts`] counts what each step changed or removed.
//!
//! # The crop ([`crop_item`], evaluation mode: no augmentation)
//! Box side = the 192:256-expanded `scale · 200`, its larger side; the image with the mask as
//! a fourth channel (255 inside) is mirrored for left hands (`right == 0`) and warped onto
//! 256x256 by OpenCV's bilinear `warpAffine` with a zero border, as OpenCV 4.11 and later
//! compute it ([`crate::preprocess::warp_u8_float`], bit for bit; the reference loader ran
//! on such an OpenCV); RGB is normalised with ImageNet's mean and
//! std (computed in f64, stored f32); the mask is `alpha / 255`, all ones when no pixel
//! reaches 0.5. 2D keypoints (mirrored `x → W − x − 1` for left hands) go through the warp
//! and are normalised `p / 256 − 0.5`; 3D keypoints of left hands get `x → (1 − x) − 1` (the
//! official float32 expression); MANO poses of left hands are mirrored (`(x, −y, −z)` per
//! joint) and the global orientation goes through the zero-angle in-plane rotation of the
//! official code (a Rodrigues round trip).
//!
//! # How close
//! Against the fixture made by the official loader (`tests/hamer_tars.rs`): the same hands
//! in the same order, labels (keypoints, boxes, MANO fields, flags) within 1.5e-8, 7 of the 9
//! PNG crops and 12 of the 13 masks bit for bit; the others differ by one 8-bit level at 1 to
//! 11 of 196 608 values (34 of 65 536 mask pixels): pixels whose source coordinate's float32
//! rounding in OpenCV differs from ours, which we have not traced further. JPEG samples are
//! decoded by the `image` crate, the reference by PIL (libjpeg): up to 3 levels apart.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use image::RgbImage;
use pickle::Value;
use rayon::prelude::*;

use crate::preprocess::{expand_to_aspect_ratio, patch_transform_cv, warp_u8_float, BBOX_SHAPE, CROP_SIZE, IMAGE_MEAN, IMAGE_STD};

/// Number of hand keypoints.
pub const NUM_KEYPOINTS: usize = 21;

/// Errors that stop a reader (a skipped sample is a [`Skip`], not an error).
#[derive(Debug, thiserror::Error)]
pub enum TarError {
    /// A shard pattern is malformed.
    #[error("shard pattern {pattern:?}: {reason}")]
    Pattern {
        /// The pattern.
        pattern: String,
        /// What is wrong.
        reason: String,
    },
    /// A shard cannot be written.
    #[error("cannot write shard {path}: {reason}")]
    Write {
        /// The shard.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
    /// A shard cannot be opened.
    #[error("cannot open shard {path}: {source}")]
    Open {
        /// The shard.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
}

/// One hand of a sample's `data.pyd`, as the official code holds it (float32 arrays, 0-d
/// float64 flags).
#[derive(Debug, Clone, PartialEq)]
pub struct HandRecord {
    /// `(x, y, confidence)` per keypoint, image pixels.
    pub keypoints_2d: [[f32; 3]; NUM_KEYPOINTS],
    /// `(x, y, z, confidence)` per keypoint.
    pub keypoints_3d: [[f32; 4]; NUM_KEYPOINTS],
    /// Box centre, pixels.
    pub center: [f32; 2],
    /// Box size / 200, `(w, h)`.
    pub scale: [f32; 2],
    /// Axis-angle pose, global orientation first (48).
    pub hand_pose: [f32; 48],
    /// Shape coefficients.
    pub betas: [f32; 10],
    /// 1 for a right hand, 0 for a left one.
    pub right: f64,
    /// Whether `hand_pose` is a label.
    pub has_hand_pose: f64,
    /// Whether `betas` is a label.
    pub has_betas: f64,
    /// `extra_info.fitting_loss.item()['reprojection_loss']`, when present.
    pub reprojection_loss: Option<f64>,
    /// `extra_info.detection_npz_idx`: the hand's mask in the sample's `detection.npz`.
    pub detection_npz_idx: Option<usize>,
}

fn floats<const N: usize>(v: Option<&Value>, key: &str) -> Result<[f32; N], String> {
    let Some(Value::Array(a)) = v else {
        return Err(format!("`{key}` is {}, expected a numpy array", v.map_or("missing", |v| v.type_name())));
    };
    let data = a.to_f64();
    if data.len() != N {
        return Err(format!("`{key}` has shape {:?} ({} values), expected {N} values", a.shape, data.len()));
    }
    let mut out = [0f32; N];
    for (o, x) in out.iter_mut().zip(data) {
        *o = x as f32;
    }
    Ok(out)
}

fn scalar(v: Option<&Value>, key: &str) -> Result<f64, String> {
    match v {
        Some(Value::Array(a)) if a.len() == 1 => Ok(a.to_f64()[0]),
        Some(Value::Float(x)) => Ok(*x),
        Some(Value::Int(i)) => Ok(*i as f64),
        Some(Value::Bool(b)) => Ok(f64::from(u8::from(*b))),
        other => Err(format!("`{key}` is {}, expected a number", other.map_or("missing", |v| v.type_name()))),
    }
}

fn rows<const W: usize>(flat: &[f32]) -> [[f32; W]; NUM_KEYPOINTS] {
    let mut out = [[0f32; W]; NUM_KEYPOINTS];
    for (k, row) in out.iter_mut().enumerate() {
        row.copy_from_slice(&flat[k * W..(k + 1) * W]);
    }
    out
}

impl HandRecord {
    /// One hand dict of a `data.pyd`.
    ///
    /// # Errors
    /// A message naming the first key that is missing or of the wrong shape or type.
    pub fn from_pickle(v: &Value) -> Result<HandRecord, String> {
        if !matches!(v, Value::Dict(_)) {
            return Err(format!("a hand is {}, expected a dict", v.type_name()));
        }
        let kp2: [f32; 63] = floats(v.get("keypoints_2d"), "keypoints_2d")?;
        let kp3: [f32; 84] = floats(v.get("keypoints_3d"), "keypoints_3d")?;
        let (mut reprojection_loss, mut detection_npz_idx) = (None, None);
        match v.get("extra_info") {
            None | Some(Value::None) => {}
            Some(extra @ Value::Dict(_)) => {
                match extra.get("fitting_loss") {
                    None => {}
                    Some(Value::ObjectArray(o)) => match o.item() {
                        Some(losses @ Value::Dict(_)) => {
                            if let Some(l) = losses.get("reprojection_loss") {
                                reprojection_loss = Some(scalar(Some(l), "extra_info.fitting_loss.reprojection_loss")?);
                            }
                        }
                        Some(other) => return Err(format!("`extra_info.fitting_loss` holds {}, expected a dict", other.type_name())),
                        None => return Err(format!("`extra_info.fitting_loss` has shape {:?}, expected one element", o.shape)),
                    },
                    Some(losses @ Value::Dict(_)) => {
                        if let Some(l) = losses.get("reprojection_loss") {
                            reprojection_loss = Some(scalar(Some(l), "extra_info.fitting_loss.reprojection_loss")?);
                        }
                    }
                    Some(other) => return Err(format!("`extra_info.fitting_loss` is {}, expected a dict in an object array", other.type_name())),
                }
                if let Some(idx) = extra.get("detection_npz_idx") {
                    let i = scalar(Some(idx), "extra_info.detection_npz_idx")?;
                    if !(i >= 0.0 && i.fract() == 0.0 && i < 1e6) {
                        return Err(format!("`extra_info.detection_npz_idx` is {i}, expected a mask index"));
                    }
                    detection_npz_idx = Some(i as usize);
                }
            }
            Some(other) => return Err(format!("`extra_info` is {}, expected a dict", other.type_name())),
        }
        Ok(HandRecord {
            keypoints_2d: rows::<3>(&kp2),
            keypoints_3d: rows::<4>(&kp3),
            center: floats(v.get("center"), "center")?,
            scale: floats(v.get("scale"), "scale")?,
            hand_pose: floats(v.get("hand_pose"), "hand_pose")?,
            betas: floats(v.get("betas"), "betas")?,
            right: scalar(v.get("right"), "right")?,
            has_hand_pose: scalar(v.get("has_hand_pose"), "has_hand_pose")?,
            has_betas: scalar(v.get("has_betas"), "has_betas")?,
            reprojection_loss,
            detection_npz_idx,
        })
    }
}

/// The hands of one `data.pyd`.
///
/// # Errors
/// A message for a pickle the safe reader rejects (a disallowed global: nothing is executed)
/// or of the wrong structure, naming the hand and key.
pub fn parse_hands(bytes: &[u8]) -> Result<Vec<HandRecord>, String> {
    let value = pickle::parse(bytes).map_err(|e| format!("data.pyd: {e}"))?;
    let Value::List(hands) = &value else {
        return Err(format!("data.pyd holds {}, expected a list of hand dicts", value.type_name()));
    };
    hands.iter().enumerate().map(|(i, h)| HandRecord::from_pickle(h).map_err(|e| format!("data.pyd: hand {i}: {e}"))).collect()
}

/// HaMeR's data-filtering settings (its `DATASETS` config keys).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterConfig {
    /// `SUPPRESS_KP_CONF_THRESH`: confidences below it become 0 (0 disables).
    pub suppress_kp_conf_thresh: f32,
    /// `SUPPRESS_BETAS_THRESH`: betas beyond it in magnitude are dropped (0 disables).
    pub suppress_betas_thresh: f32,
    /// `POSES_BETAS_SIMULTANEOUS`.
    pub poses_betas_simultaneous: bool,
    /// `FILTER_NUM_KP`: hands need more than this many confident keypoints (0 disables).
    pub filter_num_kp: usize,
    /// `FILTER_NUM_KP_THRESH`: the confidence a keypoint must exceed to count.
    pub filter_num_kp_thresh: f32,
    /// `FILTER_REPROJ_THRESH`: hands whose fit's reprojection loss reaches it are dropped
    /// (0 disables).
    pub filter_reproj_thresh: f64,
    /// `BETAS_REG`: hands without betas get zero betas, marked available.
    pub betas_reg: bool,
}

impl FilterConfig {
    /// `data_filtering/low1.yaml` plus the default config's `BETAS_REG: True`.
    pub const fn low1() -> FilterConfig {
        FilterConfig {
            suppress_kp_conf_thresh: 0.3,
            suppress_betas_thresh: 3.0,
            poses_betas_simultaneous: true,
            filter_num_kp: 4,
            filter_num_kp_thresh: 0.0,
            filter_reproj_thresh: 31000.0,
            betas_reg: true,
        }
    }
}

/// What each filter did, over the hands it saw.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FilterCounts {
    /// Hands read from the pickles.
    pub hands_read: u64,
    /// Hands that had at least one keypoint confidence zeroed.
    pub keypoints_suppressed: u64,
    /// Hands whose betas were marked unavailable for exceeding the threshold.
    pub betas_suppressed: u64,
    /// Hands that lost a pose or betas label to `poses_betas_simultaneous`.
    pub labels_unpaired: u64,
    /// Hands dropped for too few confident keypoints.
    pub dropped_few_keypoints: u64,
    /// Hands dropped for a reprojection loss at or above the threshold.
    pub dropped_reprojection: u64,
    /// Hands given zero betas by `betas_reg`.
    pub betas_zeroed: u64,
    /// Hands kept.
    pub hands_kept: u64,
}

/// `suppress_bad_kps`: keypoint confidences below `thresh` become 0. Returns whether any did.
pub fn suppress_bad_keypoints(h: &mut HandRecord, thresh: f32) -> bool {
    let mut changed = false;
    if thresh > 0.0 {
        for k in &mut h.keypoints_2d {
            if k[2] < thresh && k[2] != 0.0 {
                changed = true;
            }
            if k[2] < thresh {
                k[2] = 0.0;
            }
        }
    }
    changed
}

/// `supress_bad_betas`: a hand with betas whose magnitude exceeds `thresh` loses them.
/// Returns whether it did.
pub fn suppress_bad_betas(h: &mut HandRecord, thresh: f32) -> bool {
    if thresh > 0.0 && h.has_betas != 0.0 && h.betas.iter().any(|b| b.abs() > thresh) {
        h.has_betas = 0.0;
        return true;
    }
    false
}

/// `poses_betas_simultaneous`: both labels or neither. Returns whether a label was lost.
pub fn poses_betas_simultaneous(h: &mut HandRecord) -> bool {
    let both = h.has_hand_pose > 0.0 && h.has_betas > 0.0;
    let v = f64::from(u8::from(both));
    let changed = h.has_hand_pose != v || h.has_betas != v;
    h.has_hand_pose = v;
    h.has_betas = v;
    changed
}

/// `filter_numkp`: more than `numkp` keypoints with confidence above `thresh`.
pub fn enough_keypoints(h: &HandRecord, numkp: usize, thresh: f32) -> bool {
    h.keypoints_2d.iter().filter(|k| k[2] > thresh).count() > numkp
}

/// `filter_reproj_error`: no reprojection loss, or one below `thresh`.
pub fn reprojection_ok(h: &HandRecord, thresh: f64) -> bool {
    h.reprojection_loss.is_none_or(|l| l < thresh)
}

/// `set_betas_for_reg`: a hand without betas gets zero betas, marked available. Returns
/// whether it did.
pub fn betas_for_regularisation(h: &mut HandRecord) -> bool {
    if h.has_betas > 0.0 {
        return false;
    }
    h.has_betas = 1.0;
    // `betas * 0`, as the official code (negative betas give −0).
    for b in &mut h.betas {
        *b *= 0.0;
    }
    true
}

/// The filters of `cfg` in the official order; `None` when the hand is dropped.
pub fn filter_hand(mut h: HandRecord, cfg: &FilterConfig, counts: &mut FilterCounts) -> Option<HandRecord> {
    counts.hands_read += 1;
    if suppress_bad_keypoints(&mut h, cfg.suppress_kp_conf_thresh) {
        counts.keypoints_suppressed += 1;
    }
    if suppress_bad_betas(&mut h, cfg.suppress_betas_thresh) {
        counts.betas_suppressed += 1;
    }
    if cfg.poses_betas_simultaneous && poses_betas_simultaneous(&mut h) {
        counts.labels_unpaired += 1;
    }
    if cfg.filter_num_kp > 0 && !enough_keypoints(&h, cfg.filter_num_kp, cfg.filter_num_kp_thresh) {
        counts.dropped_few_keypoints += 1;
        return None;
    }
    if cfg.filter_reproj_thresh > 0.0 && !reprojection_ok(&h, cfg.filter_reproj_thresh) {
        counts.dropped_reprojection += 1;
        return None;
    }
    if cfg.betas_reg && betas_for_regularisation(&mut h) {
        counts.betas_zeroed += 1;
    }
    counts.hands_kept += 1;
    Some(h)
}

/// One hand as the official loader yields it (evaluation mode).
#[derive(Debug, Clone, PartialEq)]
pub struct TarItem {
    /// The sample's key.
    pub key: String,
    /// Normalised RGB crop, CHW `3 x 256 x 256`.
    pub img: Vec<f32>,
    /// The hand's mask in the crop, `256 x 256`, 0..1.
    pub mask: Vec<f32>,
    /// Crop-normalised `(x, y)` in [-0.5, 0.5] and confidence.
    pub keypoints_2d: [[f32; 3]; NUM_KEYPOINTS],
    /// `(x, y, z, confidence)`, mirrored for left hands.
    pub keypoints_3d: [[f32; 4]; NUM_KEYPOINTS],
    /// Box centre in the original image.
    pub box_center: [f32; 2],
    /// Side of the square region cropped.
    pub box_size: f32,
    /// Axis-angle global orientation.
    pub global_orient: [f32; 3],
    /// Axis-angle finger pose (45).
    pub hand_pose: [f32; 45],
    /// Shape coefficients.
    pub betas: [f32; 10],
    /// Label flags of `global_orient`, `hand_pose`, `betas`.
    pub has_mano: [f32; 3],
}

/// The box side of a record: the larger side of the 192:256-expanded `scale · 200` (f32).
pub fn box_size(h: &HandRecord) -> f32 {
    let [w, ht] = expand_to_aspect_ratio([h.scale[0] * 200.0, h.scale[1] * 200.0], BBOX_SHAPE);
    if ht > w {
        ht
    } else {
        w
    }
}

/// Rodrigues vector → matrix → vector with a zero in-plane rotation between, as the official
/// `rot_aa(aa, 0)` does (in float64, then stored as float32).
fn rot_aa_zero(aa: [f32; 3]) -> [f32; 3] {
    let r = [aa[0] as f64, aa[1] as f64, aa[2] as f64];
    let theta = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    if theta < 1e-300 {
        return [0.0; 3];
    }
    let k = [r[0] / theta, r[1] / theta, r[2] / theta];
    let (s, c) = theta.sin_cos();
    let m = [
        [c + k[0] * k[0] * (1.0 - c), k[0] * k[1] * (1.0 - c) - k[2] * s, k[0] * k[2] * (1.0 - c) + k[1] * s],
        [k[1] * k[0] * (1.0 - c) + k[2] * s, c + k[1] * k[1] * (1.0 - c), k[1] * k[2] * (1.0 - c) - k[0] * s],
        [k[2] * k[0] * (1.0 - c) - k[1] * s, k[2] * k[1] * (1.0 - c) + k[0] * s, c + k[2] * k[2] * (1.0 - c)],
    ];
    // Matrix → axis-angle: the angle from the trace, the axis from the skew part (stable
    // away from π; near π from the largest diagonal entry).
    let cos_t = ((m[0][0] + m[1][1] + m[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0);
    let v = [m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1]];
    let sin_t = 0.5 * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let t = sin_t.atan2(cos_t);
    let out = if sin_t > 1e-5 {
        let f = t / (2.0 * sin_t);
        [v[0] * f, v[1] * f, v[2] * f]
    } else if cos_t > 0.0 {
        [v[0] / 2.0, v[1] / 2.0, v[2] / 2.0]
    } else {
        // θ ≈ π: R ≈ 2kkᵀ − I.
        let d = [(m[0][0] + 1.0) / 2.0, (m[1][1] + 1.0) / 2.0, (m[2][2] + 1.0) / 2.0].map(|x| x.max(0.0).sqrt());
        let i = if d[0] >= d[1] && d[0] >= d[2] { 0 } else if d[1] >= d[2] { 1 } else { 2 };
        let mut axis = [0.0; 3];
        axis[i] = d[i];
        for j in 0..3 {
            if j != i {
                axis[j] = (m[i][j] + m[j][i]) / (4.0 * d[i]);
            }
        }
        let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
        axis.map(|a| a / n * t)
    };
    out.map(|x| x as f32)
}

/// The official evaluation-mode processing of one hand of an image (see the module docs).
/// `mask` is the hand's `H x W` mask, or `None` for all ones.
///
/// # Panics
/// If `mask` is not `W · H` long.
#[track_caller]
pub fn crop_item(key: &str, image: &RgbImage, mask: Option<&[bool]>, hand: &HandRecord) -> TarItem {
    crop_item_sized(key, image, mask, hand, box_size(hand))
}

/// [`crop_item`] with the box side given (the evaluation files' rescale factors choose it).
///
/// # Panics
/// If `mask` is not `W · H` long.
#[track_caller]
pub fn crop_item_sized(key: &str, image: &RgbImage, mask: Option<&[bool]>, hand: &HandRecord, size: f32) -> TarItem {
    let (w, h) = image.dimensions();
    let n = (w * h) as usize;
    let mut rgba = Vec::with_capacity(n * 4);
    for (i, p) in image.as_raw().chunks_exact(3).enumerate() {
        rgba.extend_from_slice(p);
        rgba.push(if mask.is_none_or(|m| m[i]) { 255 } else { 0 });
    }
    if let Some(m) = mask {
        assert_eq!(m.len(), (w * h) as usize, "crop_item: mask size mismatch");
    }
    let flip = hand.right == 0.0;
    let cx = if flip { (w as f32 - hand.center[0]) - 1.0 } else { hand.center[0] };
    let trans = patch_transform_cv(cx, hand.center[1], size, CROP_SIZE as f32);
    let patch = warp_u8_float(&rgba, w, h, 4, flip, &trans);
    let npx = CROP_SIZE * CROP_SIZE;
    let mut img = vec![0f32; 3 * npx];
    let mut mask_out = vec![0f32; npx];
    for p in 0..npx {
        for c in 0..3 {
            let v = patch[p * 4 + c] as f64;
            img[c * npx + p] = ((v - 255.0 * IMAGE_MEAN[c]) / (255.0 * IMAGE_STD[c])) as f32;
        }
        mask_out[p] = (patch[p * 4 + 3] as f32 / 255.0).clamp(0.0, 1.0);
    }
    if mask_out.iter().all(|&m| m < 0.5) {
        mask_out.fill(1.0);
    }
    let mut keypoints_2d = hand.keypoints_2d;
    for k in &mut keypoints_2d {
        if flip {
            k[0] = (w as f32 - k[0]) - 1.0;
        }
        let (x, y) = (k[0] as f64, k[1] as f64);
        let u = trans[0][0] * x + trans[0][1] * y + trans[0][2];
        let v = trans[1][0] * x + trans[1][1] * y + trans[1][2];
        k[0] = u as f32 / CROP_SIZE as f32 - 0.5;
        k[1] = v as f32 / CROP_SIZE as f32 - 0.5;
    }
    let mut keypoints_3d = hand.keypoints_3d;
    if flip {
        for k in &mut keypoints_3d {
            k[0] = (1.0 - k[0]) - 1.0;
        }
    }
    let mut pose = hand.hand_pose;
    if flip {
        for (i, p) in pose.iter_mut().enumerate() {
            if i % 3 != 0 {
                *p = -*p;
            }
        }
    }
    let global_orient = rot_aa_zero([pose[0], pose[1], pose[2]]);
    let mut hand_pose = [0f32; 45];
    hand_pose.copy_from_slice(&pose[3..]);
    TarItem {
        key: key.to_string(),
        img,
        mask: mask_out,
        keypoints_2d,
        keypoints_3d,
        box_center: hand.center,
        box_size: size,
        global_orient,
        hand_pose,
        betas: hand.betas,
        has_mano: [hand.has_hand_pose as f32, hand.has_hand_pose as f32, hand.has_betas as f32],
    }
}

/// A sample or a member that was skipped, with why.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Skip {
    /// The shard.
    pub shard: PathBuf,
    /// The sample key (or the member path when no key could be formed).
    pub key: String,
    /// Why.
    pub reason: String,
}

/// Webdataset's split of a member path into `(key, extension)`: the extension starts at the
/// first `.` of the file name.
pub fn split_key(path: &str) -> Option<(&str, &str)> {
    let name_start = path.rfind('/').map_or(0, |i| i + 1);
    let dot = path[name_start..].find('.')? + name_start;
    (dot > name_start).then(|| (&path[..dot], &path[dot + 1..]))
}

/// The members of one sample.
#[derive(Debug, Default)]
pub(crate) struct RawSample {
    pub(crate) key: String,
    pub(crate) members: BTreeMap<String, Vec<u8>>,
}

impl RawSample {
    /// The image member's bytes (`jpg`, `jpeg` or `png`, webdataset's `jpg;jpeg;png`).
    pub(crate) fn image(&self) -> Option<&[u8]> {
        ["jpg", "jpeg", "png"].iter().find_map(|e| self.members.get(*e)).map(Vec::as_slice)
    }
}

/// Expands shell-style brace patterns as webdataset's `braceexpand` does:
/// `{000000..000130}` (zero-padded numeric ranges, inclusive) and `{a,b}` lists, nested and
/// repeated; `~` and `$VAR` are not expanded.
///
/// # Errors
/// [`TarError::Pattern`] for an unbalanced brace or a bad range.
pub fn expand_braces(pattern: &str) -> Result<Vec<String>, TarError> {
    let bad = |reason: &str| TarError::Pattern { pattern: pattern.to_string(), reason: reason.to_string() };
    let Some(open) = pattern.find('{') else {
        if pattern.contains('}') {
            return Err(bad("`}` without `{`"));
        }
        return Ok(vec![pattern.to_string()]);
    };
    let mut depth = 0;
    let mut close = None;
    for (i, ch) in pattern[open..].char_indices() {
        match ch {
            '{' => depth += 1,
            '}' => {
                depth -= 1;
                if depth == 0 {
                    close = Some(open + i);
                    break;
                }
            }
            _ => {}
        }
    }
    let close = close.ok_or_else(|| bad("unbalanced `{`"))?;
    let (head, body, tail) = (&pattern[..open], &pattern[open + 1..close], &pattern[close + 1..]);
    let mut alternatives = Vec::new();
    if let Some((a, b)) = body.split_once("..").filter(|_| !body.contains(',') && !body.contains('{')) {
        let (lo, hi) = (a.parse::<u64>().map_err(|_| bad("range bounds must be numbers"))?, b.parse::<u64>().map_err(|_| bad("range bounds must be numbers"))?);
        if hi < lo || hi - lo > 10_000_000 {
            return Err(bad("range must go up and hold at most 10 million values"));
        }
        let width = if a.starts_with('0') && a.len() > 1 || b.starts_with('0') && b.len() > 1 { a.len().max(b.len()) } else { 0 };
        alternatives.extend((lo..=hi).map(|v| format!("{v:0width$}")));
    } else {
        // Split at top-level commas.
        let (mut depth, mut start) = (0, 0);
        for (i, ch) in body.char_indices() {
            match ch {
                '{' => depth += 1,
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    alternatives.push(body[start..i].to_string());
                    start = i + 1;
                }
                _ => {}
            }
        }
        alternatives.push(body[start..].to_string());
    }
    let mut out = Vec::new();
    for alt in alternatives {
        for expanded in expand_braces(&format!("{head}{alt}{tail}"))? {
            out.push(expanded);
        }
    }
    Ok(out)
}

/// A decoded sample: its key, image and hands (before the filters), and its masks.
#[derive(Debug)]
pub struct Sample {
    /// The key.
    pub key: String,
    /// The decoded image.
    pub image: RgbImage,
    /// The hands of its `data.pyd`.
    pub hands: Vec<HandRecord>,
    /// `detection.npz`'s masks, `(count, H, W, data)`.
    pub masks: Option<(usize, usize, usize, Vec<bool>)>,
}

/// Decodes a raw sample; errors are the skip reason.
fn decode_sample(raw: RawSample) -> Result<Sample, String> {
    let image_bytes = raw.image().ok_or("no jpg, jpeg or png member")?;
    let data = raw.members.get("data.pyd").ok_or("no data.pyd member")?;
    let hands = parse_hands(data)?;
    let decoded = image::load_from_memory(image_bytes).map_err(|e| format!("image: {e}"))?;
    let image = decoded.to_rgb8();
    let masks = match raw.members.get("detection.npz") {
        None => None,
        Some(bytes) => Some(read_masks(bytes).map_err(|e| format!("detection.npz: {e}"))?),
    };
    if let Some((count, mh, mw, _)) = &masks {
        if (*mw as u32, *mh as u32) != image.dimensions() {
            return Err(format!("detection.npz masks are {mw}x{mh}, the image {}x{}", image.width(), image.height()));
        }
        if let Some((i, h)) = hands.iter().enumerate().find(|(_, h)| h.detection_npz_idx.is_some_and(|d| d >= *count)) {
            return Err(format!("hand {i} names mask {:?} of {count}", h.detection_npz_idx));
        }
    }
    Ok(Sample { key: raw.key, image, hands, masks })
}

/// `masks` of a `detection.npz`: `(count, H, W, values)`.
pub(crate) fn read_masks(bytes: &[u8]) -> Result<(usize, usize, usize, Vec<bool>), String> {
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|e| format!("not a zip archive: {e}"))?;
    let mut entry = zip.by_name("masks.npy").map_err(|_| "no `masks` array".to_string())?;
    let cap = (bytes.len() as u64).saturating_mul(1032).min(entry.size());
    let mut npy = Vec::new();
    (&mut entry).take(cap).read_to_end(&mut npy).map_err(|e| format!("masks: {e}"))?;
    let file = npyz::NpyFile::new(&npy[..]).map_err(|e| format!("masks: {e}"))?;
    let shape: Vec<usize> = file.shape().iter().map(|&d| d as usize).collect();
    let [count, h, w] = shape[..] else {
        return Err(format!("masks has shape {shape:?}, expected (hands, H, W)"));
    };
    let expected = count.checked_mul(h).and_then(|x| x.checked_mul(w)).ok_or("masks shape overflows")?;
    if expected > npy.len() {
        return Err(format!("masks declares {expected} values in {} bytes", npy.len()));
    }
    let values: Vec<bool> = file.into_vec::<bool>().map_err(|e| format!("masks: {e}"))?;
    if values.len() != expected {
        return Err(format!("masks holds {} values, expected {expected}", values.len()));
    }
    Ok((count, h, w, values))
}

/// What the shard-reading thread sends.
pub(crate) enum Event {
    Sample(PathBuf, RawSample),
    Skip(Skip),
    Error(TarError),
    /// A pass over the shards ended (sent by the mixture's readers, which read forever).
    EpochEnd,
}

/// Reads every shard in order on the calling thread, sending samples as they complete.
/// Returns early when the receiver is gone.
pub(crate) fn read_shards(shards: Vec<PathBuf>, tx: &std::sync::mpsc::SyncSender<Event>) {
    for path in shards {
        let file = match std::fs::File::open(&path) {
            Ok(f) => f,
            Err(source) => {
                let _ = tx.send(Event::Error(TarError::Open { path, source }));
                return;
            }
        };
        let mut archive = tar::Archive::new(std::io::BufReader::new(file));
        let mut current = RawSample::default();
        let flush = |sample: &mut RawSample| -> bool {
            let done = std::mem::take(sample);
            done.key.is_empty() || tx.send(Event::Sample(path.clone(), done)).is_ok()
        };
        let skip = |key: String, reason: String| tx.send(Event::Skip(Skip { shard: path.clone(), key, reason })).is_ok();
        let entries = match archive.entries() {
            Ok(e) => e,
            Err(e) => {
                if !skip("<shard>".into(), format!("not a tar archive: {e}")) {
                    return;
                }
                continue;
            }
        };
        for entry in entries {
            let mut entry = match entry {
                Ok(e) => e,
                Err(e) => {
                    // A truncated or corrupt shard: the sample being read is incomplete.
                    let key = if current.key.is_empty() { "<shard>".to_string() } else { std::mem::take(&mut current).key };
                    if !skip(key, format!("shard ends inside a sample or is corrupt: {e}")) {
                        return;
                    }
                    current = RawSample::default();
                    break;
                }
            };
            if !entry.header().entry_type().is_file() {
                continue;
            }
            let name = match entry.path() {
                Ok(p) => p.to_string_lossy().into_owned(),
                Err(e) => {
                    if !skip("<member>".into(), format!("unreadable member name: {e}")) {
                        return;
                    }
                    continue;
                }
            };
            let Some((key, ext)) = split_key(&name) else {
                continue;
            };
            let (key, ext) = (key.to_string(), ext.to_ascii_lowercase());
            let mut bytes = Vec::with_capacity(entry.size().min(1 << 26) as usize);
            if let Err(e) = entry.read_to_end(&mut bytes) {
                if !skip(key, format!("member {name} cannot be read: {e}")) {
                    return;
                }
                current = RawSample::default();
                break;
            }
            if key != current.key {
                if !flush(&mut current) {
                    return;
                }
                current.key = key;
            }
            current.members.insert(ext, bytes);
        }
        if !flush(&mut current) {
            return;
        }
    }
}

/// Reads shards in order and yields the hands that pass the filters as [`TarItem`]s, in
/// reading order (the official loader's order without its shard shuffle and sample shuffle
/// buffer). Shards are read by a background thread a few samples ahead and the samples
/// decoded and cropped in parallel on rayon's pool (memory bounded by that read-ahead,
/// whatever the shard count); samples that cannot be decoded, and shards that end early, are
/// [`Skip`]ped with their key and kept in [`TarReader::skips`], never a crash.
pub struct TarReader {
    rx: std::sync::mpsc::Receiver<Event>,
    filters: FilterConfig,
    /// What the filters did so far.
    pub counts: FilterCounts,
    /// What was skipped so far, with why.
    pub skips: Vec<Skip>,
    pending: std::collections::VecDeque<TarItem>,
    done: bool,
    error: Option<TarError>,
    read_ahead: usize,
}

impl std::fmt::Debug for TarReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TarReader").field("counts", &self.counts).field("skips", &self.skips.len()).finish_non_exhaustive()
    }
}

/// Samples read ahead of the consumer, per decoding thread.
const READ_AHEAD_PER_THREAD: usize = 4;

impl TarReader {
    /// A reader over the shards the patterns expand to (see [`expand_braces`]), in order.
    ///
    /// # Errors
    /// [`TarError::Pattern`] for a malformed pattern.
    pub fn new(patterns: &[String], filters: FilterConfig) -> Result<TarReader, TarError> {
        let mut shards = Vec::new();
        for p in patterns {
            shards.extend(expand_braces(p)?.into_iter().map(PathBuf::from));
        }
        let read_ahead = READ_AHEAD_PER_THREAD * rayon::current_num_threads().max(1);
        let (tx, rx) = std::sync::mpsc::sync_channel(read_ahead);
        std::thread::spawn(move || read_shards(shards, &tx));
        Ok(TarReader {
            rx,
            filters,
            counts: FilterCounts::default(),
            skips: Vec::new(),
            pending: Default::default(),
            done: false,
            error: None,
            read_ahead,
        })
    }

}

/// What decoding one sample gives: its items, the filters' counts over its hands, or why it
/// was skipped.
fn process_sample(shard: &Path, raw: RawSample, filters: &FilterConfig) -> (Vec<TarItem>, FilterCounts, Option<Skip>) {
    let key = raw.key.clone();
    let mut counts = FilterCounts::default();
    let sample = match decode_sample(raw) {
        Ok(s) => s,
        Err(reason) => return (Vec::new(), counts, Some(Skip { shard: shard.to_path_buf(), key, reason })),
    };
    let mut items = Vec::new();
    for hand in sample.hands {
        let Some(hand) = filter_hand(hand, filters, &mut counts) else {
            continue;
        };
        let mask = match (&sample.masks, hand.detection_npz_idx) {
            (Some((_, h, w, values)), Some(i)) => Some(&values[i * h * w..(i + 1) * h * w]),
            _ => None,
        };
        items.push(crop_item(&sample.key, &sample.image, mask, &hand));
    }
    (items, counts, None)
}

impl FilterCounts {
    fn add(&mut self, o: &FilterCounts) {
        self.hands_read += o.hands_read;
        self.keypoints_suppressed += o.keypoints_suppressed;
        self.betas_suppressed += o.betas_suppressed;
        self.labels_unpaired += o.labels_unpaired;
        self.dropped_few_keypoints += o.dropped_few_keypoints;
        self.dropped_reprojection += o.dropped_reprojection;
        self.betas_zeroed += o.betas_zeroed;
        self.hands_kept += o.hands_kept;
    }
}

impl Iterator for TarReader {
    type Item = Result<TarItem, TarError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(item) = self.pending.pop_front() {
                return Some(Ok(item));
            }
            if self.done {
                return None;
            }
            // Every sample the reading thread has ready (at least one) is decoded at once, in
            // parallel on rayon's pool, and its items queued in reading order.
            let mut batch = Vec::new();
            let mut event = self.rx.recv().ok();
            while let Some(e) = event.take() {
                match e {
                    Event::Sample(shard, raw) => batch.push((shard, raw)),
                    Event::Skip(s) => self.skips.push(s),
                    Event::EpochEnd => {}
                    Event::Error(e) => {
                        self.error = Some(e);
                        break;
                    }
                }
                if batch.len() < self.read_ahead {
                    event = self.rx.try_recv().ok();
                }
            }
            if batch.is_empty() && self.error.is_none() {
                // The reading thread has finished (its sender is gone).
                self.done = true;
                continue;
            }
            let filters = &self.filters;
            let results: Vec<_> = batch.into_par_iter().map(|(shard, raw)| process_sample(&shard, raw, filters)).collect();
            for (items, counts, skip) in results {
                self.pending.extend(items);
                self.counts.add(&counts);
                self.skips.extend(skip);
            }
            if self.pending.is_empty() {
                if let Some(e) = self.error.take() {
                    self.done = true;
                    return Some(Err(e));
                }
            }
        }
    }
}

/// The `data.pyd` dict of one hand, as the released shards hold it (float32 arrays, 0-d
/// float64 flags, `extra_info` with the fit's loss in a 0-d object array when known).
fn hand_value(h: &HandRecord) -> Value {
    use pickle::{NdArray, ObjectArray};
    let s = |k: &str| Value::Str(k.to_string());
    let f32s = |shape: &[usize], v: &[f32]| Value::Array(NdArray::from_f32(shape, v));
    let flag = |x: f64| Value::Array(NdArray::from_f64(&[], &[x]));
    let mut extra = Vec::new();
    if let Some(loss) = h.reprojection_loss {
        let losses = Value::Dict(vec![(s("reprojection_loss"), Value::Float(loss))]);
        extra.push((s("fitting_loss"), Value::ObjectArray(ObjectArray { shape: vec![], items: vec![losses] })));
    }
    if let Some(i) = h.detection_npz_idx {
        extra.push((s("detection_npz_idx"), Value::Int(i as i64)));
    }
    Value::Dict(vec![
        (s("keypoints_2d"), f32s(&[NUM_KEYPOINTS, 3], &h.keypoints_2d.concat())),
        (s("keypoints_3d"), f32s(&[NUM_KEYPOINTS, 4], &h.keypoints_3d.concat())),
        (s("center"), f32s(&[2], &h.center)),
        (s("scale"), f32s(&[2], &h.scale)),
        (s("hand_pose"), f32s(&[48], &h.hand_pose)),
        (s("betas"), f32s(&[10], &h.betas)),
        (s("right"), flag(h.right)),
        (s("has_hand_pose"), flag(h.has_hand_pose)),
        (s("has_betas"), flag(h.has_betas)),
        (s("extra_info"), Value::Dict(extra)),
    ])
}

/// The `data.pyd` bytes of a sample's hands: a protocol-4 pickle of a list of hand dicts
/// that Python and numpy load as the released files.
pub fn hands_pickle(hands: &[HandRecord]) -> Vec<u8> {
    pickle::to_bytes(&Value::List(hands.iter().map(hand_value).collect())).expect("hand dicts hold no sparse matrices")
}

/// The record of a labelled sample, as HaMeR's shards store a hand: keypoint confidences
/// from the labels' validity, 3D keypoints (confidence 1) when known, the box as centre and
/// `size / 200`, the MANO parameters (global orientation first, the hand's own side) with
/// their flags, and no fitting loss.
pub fn record_from_labels(l: &crate::sample::HandLabels) -> HandRecord {
    let mut keypoints_2d = [[0f32; 3]; NUM_KEYPOINTS];
    for (k, p) in keypoints_2d.iter_mut().enumerate() {
        *p = [l.keypoints_2d[k][0], l.keypoints_2d[k][1], if l.valid[k] { 1.0 } else { 0.0 }];
    }
    let mut keypoints_3d = [[0f32; 4]; NUM_KEYPOINTS];
    if let Some(k3) = &l.keypoints_3d {
        for (k, p) in keypoints_3d.iter_mut().enumerate() {
            *p = [k3[k][0], k3[k][1], k3[k][2], 1.0];
        }
    }
    let [x0, y0, x1, y1] = l.bbox;
    let (mut hand_pose, mut betas, mut has) = ([0f32; 48], [0f32; 10], 0.0);
    if let Some(m) = &l.mano {
        hand_pose[..3].copy_from_slice(&m.global_orient);
        for (d, s) in hand_pose[3..].iter_mut().zip(&m.hand_pose) {
            *d = *s;
        }
        for (d, s) in betas.iter_mut().zip(&m.betas) {
            *d = *s;
        }
        has = 1.0;
    }
    HandRecord {
        keypoints_2d,
        keypoints_3d,
        center: [(x0 + x1) / 2.0, (y0 + y1) / 2.0],
        scale: [(x1 - x0) / 200.0, (y1 - y0) / 200.0],
        hand_pose,
        betas,
        right: if l.right { 1.0 } else { 0.0 },
        has_hand_pose: has,
        has_betas: has,
        reprojection_loss: None,
        detection_npz_idx: None,
    }
}

/// Writes one shard in the released layout: for each `(key, image, hands)` the members
/// `<key>.png` and `<key>.data.pyd`, through a temporary file and a rename.
///
/// # Errors
/// [`TarError::Write`] when the image cannot be encoded or the file written.
pub fn write_shard(path: &Path, samples: &[(String, RgbImage, Vec<HandRecord>)]) -> Result<(), TarError> {
    let fail = |reason: String| TarError::Write { path: path.to_path_buf(), reason };
    let mut builder = tar::Builder::new(Vec::new());
    let mut append = |name: String, bytes: &[u8]| -> Result<(), TarError> {
        let mut header = tar::Header::new_ustar();
        header.set_size(bytes.len() as u64);
        header.set_mode(0o644);
        header.set_cksum();
        builder.append_data(&mut header, &name, bytes).map_err(|e| fail(format!("{name}: {e}")))
    };
    for (key, image, hands) in samples {
        if key.contains('.') || key.contains('/') {
            return Err(fail(format!("sample key {key:?} may not contain '.' or '/'")));
        }
        let mut png = Vec::new();
        image.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).map_err(|e| fail(format!("{key}.png: {e}")))?;
        append(format!("{key}.png"), &png)?;
        append(format!("{key}.data.pyd"), &hands_pickle(hands))?;
    }
    let bytes = builder.into_inner().map_err(|e| fail(e.to_string()))?;
    outfile::write(path, &bytes).map_err(|e| fail(e.to_string()))
}
