//! The MediaPipe Hands pipeline in static-image mode: palms, hand regions, one batched
//! landmark call, hands in image pixels.
//!
//! What MediaPipe's `HandLandmarkTrackingCpu` graph does when the Python solution runs with
//! `static_image_mode=True` (`mediapipe/python/solutions/hands.py` sets
//! `use_prev_landmarks = False`, so every image goes through the palm detector;
//! `min_detection_confidence` becomes the palm score threshold and `min_tracking_confidence`
//! the hand presence threshold; graphs as compiled into the `mediapipe==0.10.21` wheel):
//!
//! 1. The whole image, letterboxed to 192x192 (black border), values in `[0, 1]`, through the
//!    palm detector; decoding, weighted NMS (IoU 0.3) and letterbox removal ([`crate::palm`]).
//! 2. The first `max_hands` palms (by decreasing score) become rotated hand regions
//!    ([`crate::roi`]); a region overlapping a later one by IoU > 0.5 is dropped.
//! 3. Each region cropped to 224x224 (replicated border), values in `[0, 1]`
//!    ([`crate::crop`]), all crops in one batch through the landmark model.
//! 4. Hands whose presence score exceeds the threshold are kept, their landmarks projected
//!    back to the image ([`crate::landmarks`]).
//!
//! ```no_run
//! use detect::hands::{HandDetector, Options};
//! use detect::models::HandModels;
//! let models = HandModels::locate(None)?;
//! let detector = HandDetector::new(&models, tch::Device::Cpu)?;
//! let image = image::open("hands.jpg")?.to_rgb8();
//! for hand in detector.detect(&image, &Options::mediapipe_defaults())? {
//!     println!("{} hand, wrist at {:?}", if hand.right { "right" } else { "left" }, hand.keypoints_2d[0]);
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
use std::path::{Path, PathBuf};

use image::RgbImage;
use tch::{Device, Kind, Tensor};

use crate::crop::{self, Border};
use crate::landmarks::{self, NUM_LANDMARKS};
use crate::models::HandModels;
use crate::palm::{self, Anchor, AnchorOptions, DecodeOptions, NUM_ANCHORS, NUM_COORDS};
use crate::roi::{self, NormRect, RectTransform};
use crate::tflite::{Interpreter, Model, TfliteError};

/// `min_suppression_threshold` of the palm graph's `NonMaxSuppressionCalculator`.
pub const PALM_NMS_IOU: f32 = 0.3;
/// `min_similarity_threshold` of the tracking graph's `AssociationNormRectCalculator`.
pub const REGION_ASSOCIATION_IOU: f32 = 0.5;
/// The models' input tensor name.
const INPUT: &str = "input_1";
const LANDMARK_SIDE: u32 = landmarks::INPUT_SIDE as u32;
const PALM_SIDE: u32 = palm::INPUT_SIDE as u32;

/// What to keep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// At most this many palms go on to the landmark model (`max_num_hands`).
    pub max_hands: usize,
    /// Palms scoring below this are dropped (`min_detection_confidence`), in `[0, 1]`.
    pub min_detection_score: f32,
    /// Hands whose presence score is not above this are dropped (`min_tracking_confidence`,
    /// which is the presence threshold in static-image mode), in `[0, 1]`.
    pub min_presence: f32,
}

impl Options {
    /// MediaPipe Hands' defaults: 2 hands, 0.5, 0.5.
    pub const fn mediapipe_defaults() -> Self {
        Options { max_hands: 2, min_detection_score: 0.5, min_presence: 0.5 }
    }

    /// Checks the ranges: at least one hand, thresholds in `[0, 1]`.
    ///
    /// # Errors
    /// [`DetectError::Options`] naming the value out of range.
    pub fn validate(&self) -> Result<(), DetectError> {
        if self.max_hands == 0 {
            return Err(DetectError::Options("max_hands must be at least 1".into()));
        }
        for (name, v) in [("min_detection_score", self.min_detection_score), ("min_presence", self.min_presence)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(DetectError::Options(format!("{name} must be in [0, 1], got {v}")));
            }
        }
        Ok(())
    }
}

/// One detected hand.
#[derive(Debug, Clone, PartialEq)]
pub struct Hand {
    /// The 21 landmarks in image pixels (MediaPipe's normalised coordinates times the image
    /// size, so `(0, 0)` is the top-left corner of the top-left pixel); MediaPipe's order is
    /// OpenPose's hand order (0 wrist, 1-4 thumb, 5-8 index, 9-12 middle, 13-16 ring, 17-20
    /// pinky).
    pub keypoints_2d: [[f32; 2]; NUM_LANDMARKS],
    /// MediaPipe's relative depth of each landmark, on the scale of x (divide-by-width)
    /// units: the wrist is near 0, smaller is nearer the camera.
    pub z: [f32; NUM_LANDMARKS],
    /// The landmarks in metres, origin near the hand's centre, x right, y down, z away from
    /// the camera (the model's world landmarks turned by the hand region's rotation).
    pub world_keypoints: [[f32; 3]; NUM_LANDMARKS],
    /// The person's side: true for a right hand. MediaPipe labels hands as if the image were
    /// mirrored, so its label "Left" is reported here as `right`.
    pub right: bool,
    /// The model's probability of the reported side (at least 0.5).
    pub handedness_score: f32,
    /// The landmark model's hand presence score.
    pub score: f32,
    /// The palm detector's score of the palm this hand was found from.
    pub palm_score: f32,
    /// `[x0, y0, x1, y1]` in pixels: the extent of the 21 keypoints.
    pub bbox: [f32; 4],
}

/// What can go wrong loading the models or detecting.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    #[error("cannot load the {model}")]
    Load {
        model: &'static str,
        #[source]
        source: TfliteError,
    },
    #[error("{} is not MediaPipe's {model}: {message}", path.display())]
    NotTheModel { model: &'static str, path: PathBuf, message: String },
    #[error("the {model} failed")]
    Run {
        model: &'static str,
        #[source]
        source: TfliteError,
    },
    #[error("the {model} gave output `{name}` with shape {found:?}, expected {expected:?}")]
    OutputShape { model: &'static str, name: &'static str, expected: Vec<i64>, found: Vec<i64> },
    #[error("cannot read the {model}'s output `{name}`")]
    Output {
        model: &'static str,
        name: &'static str,
        #[source]
        source: tch::TchError,
    },
    #[error("the image is empty ({width}x{height} pixels)")]
    EmptyImage { width: u32, height: u32 },
    #[error("invalid detection options: {0}")]
    Options(String),
}

const PALM_MODEL: &str = "palm detector";
const LANDMARK_MODEL: &str = "hand landmark model";

/// The palm detector and the landmark model, ready on a device.
pub struct HandDetector {
    palm: Interpreter,
    landmark: Interpreter,
    anchors: Vec<Anchor>,
    device: Device,
}

impl HandDetector {
    /// Loads both models of `models` onto `device` and checks that their inputs and outputs
    /// are MediaPipe's.
    ///
    /// # Errors
    /// A model that cannot be read or prepared ([`DetectError::Load`]), or whose tensors are
    /// not the expected ones ([`DetectError::NotTheModel`]).
    pub fn new(models: &HandModels, device: Device) -> Result<HandDetector, DetectError> {
        let palm = load(
            PALM_MODEL,
            &models.palm_detection,
            &[1, 192, 192, 3],
            &[("Identity", &[1, NUM_ANCHORS as i64, NUM_COORDS as i64]), ("Identity_1", &[1, NUM_ANCHORS as i64, 1])],
            device,
        )?;
        let lm = 3 * NUM_LANDMARKS as i64;
        let landmark = load(
            LANDMARK_MODEL,
            &models.hand_landmark,
            &[1, 224, 224, 3],
            &[("Identity", &[1, lm]), ("Identity_1", &[1, 1]), ("Identity_2", &[1, 1]), ("Identity_3", &[1, lm])],
            device,
        )?;
        Ok(HandDetector { palm, landmark, anchors: palm::anchors(&AnchorOptions::palm_detection_full()), device })
    }

    /// The hands in `image` (see the module docs), in MediaPipe's order.
    ///
    /// # Errors
    /// An empty image, options out of range, or a model that fails to run.
    pub fn detect(&self, image: &RgbImage, opts: &Options) -> Result<Vec<Hand>, DetectError> {
        opts.validate()?;
        let (w, h) = image.dimensions();
        let empty = DetectError::EmptyImage { width: w, height: h };
        if w == 0 || h == 0 {
            return Err(empty);
        }

        // 1. Palms on the letterboxed image.
        let mut roi = roi::whole_image(w, h);
        let padding = roi::pad_roi(&mut roi, PALM_SIDE, PALM_SIDE).ok_or(empty)?;
        let mut input = Vec::with_capacity((PALM_SIDE * PALM_SIDE * 3) as usize);
        crop::to_range(&crop::crop(image, &roi, PALM_SIDE, PALM_SIDE, Border::Zero), 0.0, 1.0, &mut input);
        let x = Tensor::from_slice(&input).view([1, PALM_SIDE as i64, PALM_SIDE as i64, 3]).to_device(self.device);
        let out = self.palm.run(&[(INPUT, &x)]).map_err(|source| DetectError::Run { model: PALM_MODEL, source })?;
        let boxes = output(&out, PALM_MODEL, "Identity", &[1, NUM_ANCHORS as i64, NUM_COORDS as i64])?;
        let scores = output(&out, PALM_MODEL, "Identity_1", &[1, NUM_ANCHORS as i64, 1])?;
        let decoded = palm::decode(&boxes, &scores, &self.anchors, &DecodeOptions::palm_detection_full(opts.min_detection_score));
        let mut palms = palm::weighted_nms(&decoded, PALM_NMS_IOU);
        palms.truncate(opts.max_hands);

        // 2. Hand regions, de-duplicated.
        let regions: Vec<(NormRect, f32)> = palms
            .iter_mut()
            .map(|p| {
                p.remove_letterbox(padding);
                (RectTransform::palm_to_hand().apply(&roi::palm_rect(p, w, h), w, h), p.score)
            })
            .collect();
        let regions = roi::associate(regions, REGION_ASSOCIATION_IOU);

        // 3. All crops in one landmark batch. A region without area cannot be sampled
        //    (MediaPipe's crop rejects it); it yields no hand.
        let side = LANDMARK_SIDE as usize;
        let mut crops = Vec::with_capacity(regions.len() * side * side * 3);
        let mut kept = Vec::with_capacity(regions.len());
        for (rect, palm_score) in regions {
            let mut roi = roi::pixel_roi(&rect, w, h);
            let Some(padding) = roi::pad_roi(&mut roi, LANDMARK_SIDE, LANDMARK_SIDE) else { continue };
            crop::to_range(&crop::crop(image, &roi, LANDMARK_SIDE, LANDMARK_SIDE, Border::Replicate), 0.0, 1.0, &mut crops);
            kept.push((rect, padding, palm_score));
        }
        if kept.is_empty() {
            return Ok(Vec::new());
        }
        let n = kept.len() as i64;
        let x = Tensor::from_slice(&crops).view([n, side as i64, side as i64, 3]).to_device(self.device);
        let out = self.landmark.run(&[(INPUT, &x)]).map_err(|source| DetectError::Run { model: LANDMARK_MODEL, source })?;
        let lm = 3 * NUM_LANDMARKS as i64;
        let raw = output(&out, LANDMARK_MODEL, "Identity", &[n, lm])?;
        let presence = output(&out, LANDMARK_MODEL, "Identity_1", &[n, 1])?;
        let left = output(&out, LANDMARK_MODEL, "Identity_2", &[n, 1])?;
        let world = output(&out, LANDMARK_MODEL, "Identity_3", &[n, lm])?;

        // 4. Present hands, in image pixels.
        let per_hand = 3 * NUM_LANDMARKS;
        let mut hands = Vec::new();
        for (i, (rect, padding, palm_score)) in kept.iter().enumerate() {
            if !landmarks::is_present(presence[i], opts.min_presence) {
                continue;
            }
            let projected = landmarks::project(&raw[i * per_hand..(i + 1) * per_hand], *padding, rect);
            let world_keypoints = landmarks::project_world(&world[i * per_hand..(i + 1) * per_hand], rect);
            let (right, handedness_score) = landmarks::handedness(left[i]);
            let keypoints_2d = projected.map(|[x, y, _]| [x * w as f32, y * h as f32]);
            hands.push(Hand {
                keypoints_2d,
                z: projected.map(|p| p[2]),
                world_keypoints,
                right,
                handedness_score,
                score: presence[i],
                palm_score: *palm_score,
                bbox: extent(&keypoints_2d),
            });
        }
        Ok(hands)
    }
}

/// [`suppress_duplicates`]' default: two hands whose corresponding landmarks are on average
/// closer than this fraction of the better hand's box diagonal are one hand.
pub const DUPLICATE_LANDMARK_DISTANCE: f32 = 0.2;

/// Drops hands that repeat a better one: a hand is a duplicate of a kept, higher-scoring hand
/// when the mean distance between their corresponding landmarks is below `max_distance` times
/// the kept hand's box diagonal, whatever sides the two were given (a hand seen twice, once as
/// a left and once as a right hand, is the duplicate HaMeR's users meet with two keypoint
/// detections of one hand). Two distinct hands, even touching or overlapping, do not share
/// their landmarks' positions, so they stay. Scores rank by presence, then palm score; the
/// survivors keep their order.
///
/// MediaPipe's own graph only de-duplicates hand regions before the landmark model (IoU 0.5,
/// [`REGION_ASSOCIATION_IOU`]); two regions can still converge on one hand, which this step
/// removes. [`HandDetector::detect`] does not apply it, so its answers stay MediaPipe's.
pub fn suppress_duplicates(hands: Vec<Hand>, max_distance: f32) -> Vec<Hand> {
    let mut order: Vec<usize> = (0..hands.len()).collect();
    order.sort_by(|&a, &b| {
        let key = |h: &Hand| (h.score, h.palm_score);
        key(&hands[b]).partial_cmp(&key(&hands[a])).unwrap_or(std::cmp::Ordering::Equal)
    });
    let mut keep = vec![false; hands.len()];
    let mut kept: Vec<usize> = Vec::new();
    for i in order {
        let duplicate = kept.iter().any(|&k| {
            let [x0, y0, x1, y1] = hands[k].bbox;
            let diagonal = (x1 - x0).hypot(y1 - y0);
            mean_landmark_distance(&hands[i], &hands[k]) < max_distance * diagonal
        });
        if !duplicate {
            keep[i] = true;
            kept.push(i);
        }
    }
    hands.into_iter().zip(keep).filter_map(|(h, k)| k.then_some(h)).collect()
}

/// Mean distance between corresponding landmarks, pixels.
fn mean_landmark_distance(a: &Hand, b: &Hand) -> f32 {
    let sum: f32 = a.keypoints_2d.iter().zip(&b.keypoints_2d).map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1])).sum();
    sum / NUM_LANDMARKS as f32
}

/// Reads a model and checks its input and output tensors.
fn load(model: &'static str, path: &Path, input: &[i64], outputs: &[(&str, &[i64])], device: Device) -> Result<Interpreter, DetectError> {
    let m = Model::read(path).map_err(|source| DetectError::Load { model, source })?;
    let not = |message: String| DetectError::NotTheModel { model, path: path.to_path_buf(), message };
    match m.inputs() {
        [only] if only.name == INPUT && only.shape == input => {}
        found => {
            let found: Vec<_> = found.iter().map(|t| format!("{} {:?}", t.name, t.shape)).collect();
            return Err(not(format!("inputs are [{}], expected [{INPUT} {input:?}]", found.join(", "))));
        }
    }
    for (name, shape) in outputs {
        match m.outputs().iter().find(|t| t.name == *name) {
            Some(t) if t.shape == *shape => {}
            Some(t) => return Err(not(format!("output {name} has shape {:?}, expected {shape:?}", t.shape))),
            None => return Err(not(format!("it has no output {name}"))),
        }
    }
    Interpreter::new(&m, device).map_err(|source| DetectError::Load { model, source })
}

/// The named output as f32 values on the CPU, after checking its shape.
fn output(outputs: &[(String, Tensor)], model: &'static str, name: &'static str, shape: &[i64]) -> Result<Vec<f32>, DetectError> {
    let Some((_, t)) = outputs.iter().find(|(n, _)| n == name) else {
        return Err(DetectError::OutputShape { model, name, expected: shape.to_vec(), found: Vec::new() });
    };
    if t.size() != shape {
        return Err(DetectError::OutputShape { model, name, expected: shape.to_vec(), found: t.size() });
    }
    let flat = t.to_device(Device::Cpu).to_kind(Kind::Float).flatten(0, -1);
    Vec::<f32>::try_from(&flat).map_err(|source| DetectError::Output { model, name, source })
}

/// `[x0, y0, x1, y1]` of a set of points.
fn extent(points: &[[f32; 2]]) -> [f32; 4] {
    let mut b = [f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY];
    for &[x, y] in points {
        b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_out_of_range_are_refused() {
        let bad = [
            Options { max_hands: 0, ..Options::mediapipe_defaults() },
            Options { min_detection_score: 1.5, ..Options::mediapipe_defaults() },
            Options { min_presence: f32::NAN, ..Options::mediapipe_defaults() },
        ];
        for o in bad {
            assert!(matches!(o.validate(), Err(DetectError::Options(_))), "{o:?}");
        }
        assert!(Options::mediapipe_defaults().validate().is_ok());
    }

    fn hand_at(offset: f32, right: bool, score: f32) -> Hand {
        let keypoints_2d: [[f32; 2]; NUM_LANDMARKS] = std::array::from_fn(|i| [offset + 5.0 * (i % 5) as f32, 4.0 * (i / 5) as f32]);
        Hand {
            keypoints_2d,
            z: [0.0; NUM_LANDMARKS],
            world_keypoints: [[0.0; 3]; NUM_LANDMARKS],
            right,
            handedness_score: 0.9,
            score,
            palm_score: 0.8,
            bbox: extent(&keypoints_2d),
        }
    }

    #[test]
    fn duplicates_of_one_hand_are_suppressed_distinct_hands_kept() {
        // The box is 20 x 16 (diagonal 25.6): 0.2 of it is 5.1 pixels.
        let hands = vec![
            hand_at(0.0, true, 0.7),
            hand_at(1.0, false, 0.9), // the same hand again, other side, better score
            hand_at(12.0, true, 0.8), // overlapping the first box, landmarks 12 px away: a hand
            hand_at(100.0, false, 0.6),
        ];
        let kept = suppress_duplicates(hands.clone(), DUPLICATE_LANDMARK_DISTANCE);
        assert_eq!(kept, vec![hands[1].clone(), hands[2].clone(), hands[3].clone()]);
        // Nothing is a duplicate of itself at distance zero, nor with a zero threshold.
        assert_eq!(suppress_duplicates(hands.clone(), 0.0), hands);
        assert!(suppress_duplicates(Vec::new(), DUPLICATE_LANDMARK_DISTANCE).is_empty());
    }

    #[test]
    fn extent_of_points() {
        assert_eq!(extent(&[[1.0, 5.0], [-2.0, 3.0], [4.0, 4.0]]), [-2.0, 3.0, 4.0, 5.0]);
    }
}
