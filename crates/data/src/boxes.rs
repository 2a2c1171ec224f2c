//! Hand boxes: the `boxes.json` file of `hamer reconstruct` and boxes derived
//! from 2D hand keypoints, as HaMeR's demo (`demo.py`) derives them.
//!
//! A box is `[x0, y0, x1, y1]` in image pixels with `x1 > x0`, `y1 > y0`, plus
//! whether it holds a right hand. Boxes are stored as `f32` because HaMeR's
//! `ViTDetDataset` casts them to float32 before any arithmetic, and the crop
//! maths in [`crate::preprocess`] reproduces that rounding.
//!
//! `boxes.json` maps an image file name to its hands:
//! ```json
//! { "test1.jpg": [ {"bbox": [80, 64, 176, 192], "right": true} ] }
//! ```
//! Parsing is strict: unknown fields, wrong types, non-finite numbers and
//! zero-area or inverted boxes are errors naming the file, entry and field.
//!
//! The detections file of `hamer detect` is a `boxes.json` too: each hand may also carry
//! [`DETECTION_FIELDS`] (`score`, `handedness_score`, `keypoints_2d` as 21 `[x, y]`,
//! `world_keypoints` as 21 `[x, y, z]`), which are checked for their shape and otherwise
//! left to the tools that want them.
//!
//! Keypoint sources (HaMeR's demo runs ViTPose and keeps a hand when more than
//! three of its 21 keypoints have confidence above 0.5; the box is the min/max
//! of those keypoints, left hand before right hand for each person):
//! - OpenPose JSON: `people[].hand_left_keypoints_2d` / `hand_right_keypoints_2d`
//!   (63 numbers, `x, y, confidence` per keypoint);
//! - COCO-WholeBody style: annotations with `lefthand_kpts` / `righthand_kpts`
//!   (63 numbers) or the 133-keypoint whole-body `keypoints` array (399 numbers,
//!   left hand = keypoints 91..112, right hand = 112..133, as the demo slices it).
//!
//! ```
//! use data::boxes::{parse_boxes_json, HandBox};
//! let text = r#"{"a.png": [{"bbox": [10, 20, 50, 80], "right": false}]}"#;
//! let boxes = parse_boxes_json(text, "boxes.json".as_ref()).unwrap();
//! assert_eq!(boxes["a.png"], vec![HandBox::new([10.0, 20.0, 50.0, 80.0], false).unwrap()]);
//! assert!(HandBox::new([10.0, 20.0, 10.0, 80.0], true).is_err()); // zero width
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::{Map, Value};

/// Number of keypoints of one hand (OpenPose / COCO-WholeBody order).
pub const HAND_KEYPOINTS: usize = 21;

/// HaMeR's demo keeps a hand only when strictly more than this many keypoints
/// are confident (`sum(valid) > 3` in `demo.py`).
pub const MIN_CONFIDENT_KEYPOINTS_EXCLUSIVE: usize = 3;

/// A keypoint is confident when its score is strictly above this (`demo.py`).
pub const KEYPOINT_CONFIDENCE_THRESHOLD: f32 = 0.5;

/// Per-hand fields of `hamer detect`'s output that a boxes file may carry besides `bbox` and
/// `right` (see the module docs).
pub const DETECTION_FIELDS: [&str; 4] = ["score", "handedness_score", "keypoints_2d", "world_keypoints"];

/// Errors of box files and box validation.
#[derive(Debug, thiserror::Error)]
pub enum BoxError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not valid json: {source}")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("{path}: {entry}: {message}")]
    Format {
        path: PathBuf,
        entry: String,
        message: String,
    },
    #[error("invalid box {bbox:?}: {reason}")]
    InvalidBox {
        bbox: [f64; 4],
        reason: &'static str,
    },
    #[error("{path}: {entry}: invalid box {bbox:?}: {reason}")]
    InvalidBoxAt {
        path: PathBuf,
        entry: String,
        bbox: [f64; 4],
        reason: &'static str,
    },
    /// The file names the output; the cause is its source.
    #[error(transparent)]
    Write(#[from] outfile::WriteError),
}

/// One hand to reconstruct: its box in image pixels and its side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandBox {
    /// `[x0, y0, x1, y1]`, image pixels, `x1 > x0` and `y1 > y0`, all finite.
    pub bbox: [f32; 4],
    /// `true` for a right hand; left hands are flipped before the network.
    pub right: bool,
}

impl HandBox {
    /// A validated box: finite, `x1 > x0`, `y1 > y0` (after rounding to f32).
    ///
    /// # Errors
    /// [`BoxError::InvalidBox`] when a coordinate is not finite, or the box is inverted or has
    /// zero area.
    pub fn new(bbox: [f32; 4], right: bool) -> Result<Self, BoxError> {
        validate_bbox(bbox.map(f64::from)).map(|b| HandBox { bbox: b, right })
    }

    /// Box centre `((x0 + x1) / 2, (y0 + y1) / 2)` in float32, as `ViTDetDataset`.
    pub fn center(&self) -> [f32; 2] {
        let [x0, y0, x1, y1] = self.bbox;
        [(x0 + x1) / 2.0, (y0 + y1) / 2.0]
    }

    /// Box width and height.
    pub fn size(&self) -> [f32; 2] {
        let [x0, y0, x1, y1] = self.bbox;
        [x1 - x0, y1 - y0]
    }

    /// The whole image as one right hand (`hamer reconstruct` without boxes).
    ///
    /// # Errors
    /// [`BoxError::InvalidBox`] when `width` or `height` is 0.
    pub fn full_image(width: u32, height: u32) -> Result<Self, BoxError> {
        HandBox::new([0.0, 0.0, width as f32, height as f32], true)
    }
}

/// Checks a box and rounds it to f32; the reason names what is wrong.
fn validate_bbox(bbox: [f64; 4]) -> Result<[f32; 4], BoxError> {
    let err = |reason| Err(BoxError::InvalidBox { bbox, reason });
    if bbox.iter().any(|v| !v.is_finite()) {
        return err("coordinates must be finite numbers");
    }
    let b = bbox.map(|v| v as f32);
    if b.iter().any(|v| !v.is_finite()) {
        return err("coordinates overflow f32");
    }
    let [x0, y0, x1, y1] = b;
    if x1 < x0 || y1 < y0 {
        return err("box is inverted (need x0 < x1 and y0 < y1)");
    }
    if x1 == x0 || y1 == y0 {
        return err("box has zero area");
    }
    Ok(b)
}

/// Reads a `boxes.json` file (see the module docs).
///
/// # Errors
/// [`BoxError::Io`] when the file cannot be read, and the errors of [`parse_boxes_json`].
pub fn load_boxes_json(path: &Path) -> Result<BTreeMap<String, Vec<HandBox>>, BoxError> {
    Ok(only_boxes(load_detections_json(path)?))
}

/// One hand of a boxes file with the landmarks `hamer detect` writes beside its box, where
/// the entry has them.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxedHand {
    pub hand: HandBox,
    /// `keypoints_2d`: 21 `[x, y]`, image pixels.
    pub keypoints_2d: Option<[[f64; 2]; HAND_KEYPOINTS]>,
    /// `world_keypoints`: 21 `[x, y, z]`, metres.
    pub world_keypoints: Option<[[f64; 3]; HAND_KEYPOINTS]>,
}

/// Reads a `boxes.json` file like [`load_boxes_json`], keeping each hand's landmarks.
///
/// # Errors
/// As [`load_boxes_json`].
pub fn load_detections_json(path: &Path) -> Result<BTreeMap<String, Vec<BoxedHand>>, BoxError> {
    let text = std::fs::read_to_string(path).map_err(|source| BoxError::Io {
        path: path.into(),
        source,
    })?;
    parse_detections_json(&text, path)
}

fn only_boxes(file: BTreeMap<String, Vec<BoxedHand>>) -> BTreeMap<String, Vec<HandBox>> {
    file.into_iter().map(|(image, hands)| (image, hands.into_iter().map(|h| h.hand).collect())).collect()
}

/// Parses `boxes.json` text; `path` only names the source in errors.
///
/// # Errors
/// [`BoxError::Json`] when `text` is not JSON, [`BoxError::Format`] naming the entry that is
/// not an object of box lists with exactly `bbox` (4 numbers) and `right` (a bool), and
/// [`BoxError::InvalidBoxAt`] naming the entry whose box is not finite, inverted or of zero
/// area.
pub fn parse_boxes_json(
    text: &str,
    path: &Path,
) -> Result<BTreeMap<String, Vec<HandBox>>, BoxError> {
    Ok(only_boxes(parse_detections_json(text, path)?))
}

/// Parses `boxes.json` text like [`parse_boxes_json`], keeping each hand's landmarks.
///
/// # Errors
/// As [`parse_boxes_json`].
pub fn parse_detections_json(
    text: &str,
    path: &Path,
) -> Result<BTreeMap<String, Vec<BoxedHand>>, BoxError> {
    let value: Value = serde_json::from_str(text).map_err(|source| BoxError::Json {
        path: path.into(),
        source,
    })?;
    let fmt = |entry: String, message: String| BoxError::Format {
        path: path.into(),
        entry,
        message,
    };
    let Value::Object(images) = value else {
        return Err(fmt(
            "top level".into(),
            format!(
                "expected an object mapping image names to box lists, found {}",
                kind(&value)
            ),
        ));
    };
    let mut out = BTreeMap::new();
    for (image, hands) in images {
        let Value::Array(hands) = hands else {
            return Err(fmt(
                format!("{image:?}"),
                format!("expected a list of boxes, found {}", kind(&hands)),
            ));
        };
        let mut parsed = Vec::with_capacity(hands.len());
        for (k, hand) in hands.iter().enumerate() {
            let entry = format!("{image:?}[{k}]");
            let Value::Object(fields) = hand else {
                return Err(fmt(
                    entry,
                    format!(
                        "expected an object with \"bbox\" and \"right\", found {}",
                        kind(hand)
                    ),
                ));
            };
            let known = |f: &str| f == "bbox" || f == "right" || DETECTION_FIELDS.contains(&f);
            if let Some(unknown) = fields.keys().find(|f| !known(f)) {
                return Err(fmt(
                    entry,
                    format!(
                        "unknown field {unknown:?} (allowed: \"bbox\", \"right\", and from `hamer detect`: {})",
                        DETECTION_FIELDS.map(|f| format!("{f:?}")).join(", ")
                    ),
                ));
            }
            let (keypoints_2d, world_keypoints) = detection_fields(fields).map_err(|m| fmt(entry.clone(), m))?;
            let bbox = number_array::<4>(fields, "bbox").map_err(|m| fmt(entry.clone(), m))?;
            let right = match fields.get("right") {
                Some(Value::Bool(b)) => *b,
                Some(other) => {
                    return Err(fmt(
                        entry,
                        format!(
                            "field \"right\" must be true or false, found {}",
                            kind(other)
                        ),
                    ))
                }
                None => return Err(fmt(entry, "missing field \"right\"".into())),
            };
            let bbox = validate_bbox(bbox).map_err(|e| at(e, path, &entry))?;
            parsed.push(BoxedHand { hand: HandBox { bbox, right }, keypoints_2d, world_keypoints });
        }
        out.insert(image, parsed);
    }
    Ok(out)
}

/// Writes boxes in the `boxes.json` format, atomically ([`outfile::write`]), so a
/// failed write leaves no partial file.
///
/// # Errors
/// [`BoxError::Write`] when the file cannot be written.
pub fn save_boxes_json(
    path: &Path,
    boxes: &BTreeMap<String, Vec<HandBox>>,
) -> Result<(), BoxError> {
    let map: Map<String, Value> = boxes
        .iter()
        .map(|(image, hands)| {
            let list = hands
                .iter()
                .map(|h| serde_json::json!({ "bbox": h.bbox, "right": h.right }))
                .collect();
            (image.clone(), Value::Array(list))
        })
        .collect();
    let text = serde_json::to_string_pretty(&Value::Object(map))
        .expect("a map of numbers and bools always serialises");
    Ok(outfile::write(path, text + "\n")?)
}

/// The box of one hand from its 21 `(x, y, confidence)` keypoints, as HaMeR's
/// demo: keypoints with confidence > 0.5 count, the hand is kept only when more
/// than 3 of them do, and the box is their min/max. `None` when the hand is
/// not kept. A kept hand whose confident keypoints span zero width or height
/// is an error (it would give a zero-area box).
///
/// # Errors
/// [`BoxError::InvalidBox`] when a kept hand's confident keypoints have a non-finite
/// coordinate or span zero width or height.
pub fn box_from_keypoints(
    keypoints: &[[f32; 3]],
    right: bool,
) -> Result<Option<HandBox>, BoxError> {
    let confident: Vec<&[f32; 3]> = keypoints
        .iter()
        .filter(|k| k[2] > KEYPOINT_CONFIDENCE_THRESHOLD)
        .collect();
    if confident.len() <= MIN_CONFIDENT_KEYPOINTS_EXCLUSIVE {
        return Ok(None);
    }
    let mut b = [
        f32::INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NEG_INFINITY,
    ];
    for k in &confident {
        b = [
            b[0].min(k[0]),
            b[1].min(k[1]),
            b[2].max(k[0]),
            b[3].max(k[1]),
        ];
    }
    // min/max skip NaN, so a NaN coordinate must be caught explicitly.
    if confident
        .iter()
        .any(|k| !k[0].is_finite() || !k[1].is_finite())
    {
        return Err(BoxError::InvalidBox {
            bbox: b.map(f64::from),
            reason: "a confident keypoint has a non-finite coordinate",
        });
    }
    HandBox::new(b, right).map(Some)
}

/// Boxes derived from a keypoint file.
#[derive(Debug, Clone, PartialEq)]
pub enum KeypointBoxes {
    /// One image's hands (an OpenPose file, or a list of annotations).
    Image(Vec<HandBox>),
    /// Hands per image file name (a COCO-WholeBody file with `images`).
    Images(BTreeMap<String, Vec<HandBox>>),
}

/// Reads hand boxes from an OpenPose or COCO-WholeBody style keypoint file
/// (detected from its content: a top-level `people` list means OpenPose).
///
/// # Errors
/// [`BoxError::Io`] when the file cannot be read, [`BoxError::Json`] when it is not JSON, and
/// the errors of [`boxes_from_openpose`] or [`boxes_from_coco_wholebody`].
pub fn load_keypoint_boxes(path: &Path) -> Result<KeypointBoxes, BoxError> {
    let text = std::fs::read_to_string(path).map_err(|source| BoxError::Io {
        path: path.into(),
        source,
    })?;
    let value: Value = serde_json::from_str(&text).map_err(|source| BoxError::Json {
        path: path.into(),
        source,
    })?;
    if value.get("people").is_some() {
        boxes_from_openpose(&value, path).map(KeypointBoxes::Image)
    } else {
        boxes_from_coco_wholebody(&value, path)
    }
}

/// Hand boxes of an OpenPose JSON document: for each person, left hand then
/// right hand (the demo's order). Missing or empty hand arrays mean no hand.
///
/// # Errors
/// [`BoxError::Format`] naming the entry when there is no `people` list, a person is not an
/// object or a hand's keypoints are not triples of numbers, and [`BoxError::InvalidBoxAt`]
/// when a kept hand's box is invalid (see [`box_from_keypoints`]).
pub fn boxes_from_openpose(value: &Value, path: &Path) -> Result<Vec<HandBox>, BoxError> {
    let fmt = |entry: String, message: String| BoxError::Format {
        path: path.into(),
        entry,
        message,
    };
    let Some(Value::Array(people)) = value.get("people") else {
        return Err(fmt("top level".into(), "expected a \"people\" list".into()));
    };
    let mut out = Vec::new();
    for (p, person) in people.iter().enumerate() {
        let Value::Object(fields) = person else {
            return Err(fmt(
                format!("people[{p}]"),
                format!("expected an object, found {}", kind(person)),
            ));
        };
        for (field, right) in [
            ("hand_left_keypoints_2d", false),
            ("hand_right_keypoints_2d", true),
        ] {
            let entry = format!("people[{p}].{field}");
            if let Some(hand) =
                hand_keypoints(fields, field, 0).map_err(|m| fmt(entry.clone(), m))?
            {
                if let Some(b) =
                    box_from_keypoints(&hand, right).map_err(|e| at(e, path, &entry))?
                {
                    out.push(b);
                }
            }
        }
    }
    Ok(out)
}

/// Hand boxes of a COCO-WholeBody style document: an object with `images`
/// (`id`, `file_name`) and `annotations` (`image_id`) gives boxes per file
/// name; a list of annotations, an object with only `annotations`, or a single
/// annotation gives one image's boxes.
///
/// # Errors
/// [`BoxError::Format`] naming the entry when the document, its `annotations`, `images` or
/// an annotation's hand fields have the wrong form or an annotation refers to an image that
/// is not listed, and [`BoxError::InvalidBoxAt`] when a kept hand's box is invalid.
pub fn boxes_from_coco_wholebody(value: &Value, path: &Path) -> Result<KeypointBoxes, BoxError> {
    let fmt = |entry: String, message: String| BoxError::Format {
        path: path.into(),
        entry,
        message,
    };
    let (annotations, images): (Vec<&Value>, Option<&Value>) = match value {
        Value::Array(list) => (list.iter().collect(), None),
        Value::Object(obj) => match obj.get("annotations") {
            Some(Value::Array(list)) => (list.iter().collect(), obj.get("images")),
            Some(other) => {
                return Err(fmt(
                    "annotations".into(),
                    format!("expected a list, found {}", kind(other)),
                ))
            }
            None => (vec![value], None),
        },
        other => {
            return Err(fmt(
                "top level".into(),
                format!(
                    "expected an object or a list of annotations, found {}",
                    kind(other)
                ),
            ))
        }
    };
    let mut names = BTreeMap::new();
    if let Some(images) = images {
        let Value::Array(images) = images else {
            return Err(fmt(
                "images".into(),
                format!("expected a list, found {}", kind(images)),
            ));
        };
        for (i, image) in images.iter().enumerate() {
            let entry = format!("images[{i}]");
            let id = image
                .get("id")
                .and_then(Value::as_i64)
                .ok_or_else(|| fmt(entry.clone(), "missing integer field \"id\"".into()))?;
            let name = image
                .get("file_name")
                .and_then(Value::as_str)
                .ok_or_else(|| fmt(entry.clone(), "missing string field \"file_name\"".into()))?;
            names.insert(id, name.to_string());
        }
    }
    let mut per_image: BTreeMap<String, Vec<HandBox>> = BTreeMap::new();
    let mut single = Vec::new();
    for (a, ann) in annotations.iter().enumerate() {
        let Value::Object(fields) = ann else {
            return Err(fmt(
                format!("annotations[{a}]"),
                format!("expected an object, found {}", kind(ann)),
            ));
        };
        let mut hands = Vec::new();
        for (field, body_field_offset, right) in
            [("lefthand_kpts", 91, false), ("righthand_kpts", 112, true)]
        {
            let entry = format!("annotations[{a}].{field}");
            let hand = match hand_keypoints(fields, field, 0).map_err(|m| fmt(entry.clone(), m))? {
                Some(hand) => Some(hand),
                // The demo slices the 133 whole-body keypoints of ViTPose:
                // left hand [-42:-21] = 91..112, right hand [-21:] = 112..133.
                None => hand_keypoints(fields, "keypoints", body_field_offset)
                    .map_err(|m| fmt(format!("annotations[{a}].keypoints"), m))?,
            };
            if let Some(hand) = hand {
                if let Some(b) =
                    box_from_keypoints(&hand, right).map_err(|e| at(e, path, &entry))?
                {
                    hands.push(b);
                }
            }
        }
        if names.is_empty() {
            single.extend(hands);
        } else {
            let entry = format!("annotations[{a}]");
            let id = fields
                .get("image_id")
                .and_then(Value::as_i64)
                .ok_or_else(|| fmt(entry.clone(), "missing integer field \"image_id\"".into()))?;
            let name = names
                .get(&id)
                .ok_or_else(|| fmt(entry, format!("image_id {id} is not in \"images\"")))?;
            per_image.entry(name.clone()).or_default().extend(hands);
        }
    }
    if names.is_empty() {
        Ok(KeypointBoxes::Image(single))
    } else {
        // Images without any kept hand are listed too, with no boxes.
        for name in names.into_values() {
            per_image.entry(name).or_default();
        }
        Ok(KeypointBoxes::Images(per_image))
    }
}

/// The 21 `(x, y, c)` keypoints of `field`, starting at keypoint `offset`.
/// `Ok(None)` when the field is absent or an empty list (no detection);
/// `offset > 0` reads a 133-keypoint whole-body array.
fn hand_keypoints(
    fields: &Map<String, Value>,
    field: &str,
    offset: usize,
) -> Result<Option<Vec<[f32; 3]>>, String> {
    let Some(value) = fields.get(field) else {
        return Ok(None);
    };
    let Value::Array(list) = value else {
        return Err(format!(
            "field {field:?} must be a list of numbers, found {}",
            kind(value)
        ));
    };
    if list.is_empty() {
        return Ok(None);
    }
    let expected = if offset == 0 {
        3 * HAND_KEYPOINTS
    } else {
        3 * 133
    };
    if list.len() != expected {
        return Err(format!("field {field:?} must hold {expected} numbers (x, y, confidence per keypoint), found {}", list.len()));
    }
    let mut nums = Vec::with_capacity(list.len());
    for (i, v) in list.iter().enumerate() {
        match v.as_f64() {
            Some(x) => nums.push(x as f32),
            None => {
                return Err(format!(
                    "field {field:?}[{i}] must be a number, found {}",
                    kind(v)
                ))
            }
        }
    }
    let hand = (0..HAND_KEYPOINTS)
        .map(|k| {
            let i = 3 * (offset + k);
            [nums[i], nums[i + 1], nums[i + 2]]
        })
        .collect();
    Ok(Some(hand))
}

/// The landmarks among the optional [`DETECTION_FIELDS`] of one hand, all of them checked:
/// finite scores, 21 points of 2 and 3 finite coordinates.
type DetectionLandmarks = (Option<[[f64; 2]; HAND_KEYPOINTS]>, Option<[[f64; 3]; HAND_KEYPOINTS]>);

fn detection_fields(fields: &Map<String, Value>) -> Result<DetectionLandmarks, String> {
    for field in ["score", "handedness_score"] {
        match fields.get(field) {
            None => {}
            Some(v) if v.as_f64().is_some_and(f64::is_finite) => {}
            Some(v) => return Err(format!("field {field:?} must be a finite number, found {}", kind(v))),
        }
    }
    Ok((points::<2>(fields, "keypoints_2d")?, points::<3>(fields, "world_keypoints")?))
}

/// The 21 points of `D` finite coordinates of an optional field.
fn points<const D: usize>(fields: &Map<String, Value>, field: &str) -> Result<Option<[[f64; D]; HAND_KEYPOINTS]>, String> {
    let Some(value) = fields.get(field) else { return Ok(None) };
    let Value::Array(list) = value else {
        return Err(format!("field {field:?} must be a list of {HAND_KEYPOINTS} points, found {}", kind(value)));
    };
    if list.len() != HAND_KEYPOINTS {
        return Err(format!("field {field:?} must hold {HAND_KEYPOINTS} points, found {}", list.len()));
    }
    let mut out = [[0.0; D]; HAND_KEYPOINTS];
    for (i, (p, slot)) in list.iter().zip(&mut out).enumerate() {
        let coords = p.as_array().filter(|c| c.len() == D).map(|c| c.iter().map(|v| v.as_f64().filter(|x| x.is_finite())).collect::<Option<Vec<f64>>>());
        let Some(Some(coords)) = coords else {
            return Err(format!("field {field:?}[{i}] must be {D} finite numbers, found {}", kind(p)));
        };
        slot.copy_from_slice(&coords);
    }
    Ok(Some(out))
}

/// `N` numbers of a field, or a message naming the field and what is wrong.
fn number_array<const N: usize>(
    fields: &Map<String, Value>,
    field: &str,
) -> Result<[f64; N], String> {
    let value = fields
        .get(field)
        .ok_or_else(|| format!("missing field {field:?}"))?;
    let Value::Array(list) = value else {
        return Err(format!(
            "field {field:?} must be a list of {N} numbers, found {}",
            kind(value)
        ));
    };
    if list.len() != N {
        return Err(format!(
            "field {field:?} must hold {N} numbers, found {}",
            list.len()
        ));
    }
    let mut out = [0.0; N];
    for (i, v) in list.iter().enumerate() {
        out[i] = v
            .as_f64()
            .ok_or_else(|| format!("field {field:?}[{i}] must be a number, found {}", kind(v)))?;
    }
    Ok(out)
}

/// Attaches the file and entry to a box validation error.
fn at(e: BoxError, path: &Path, entry: &str) -> BoxError {
    match e {
        BoxError::InvalidBox { bbox, reason } => BoxError::InvalidBoxAt {
            path: path.into(),
            entry: entry.into(),
            bbox,
            reason,
        },
        other => other,
    }
}

/// A JSON value's kind, for error messages.
fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "a list",
        Value::Object(_) => "an object",
    }
}
