//! MANO parameters as JSON: the parameter files of the `pose` and `gltf` examples.
//!
//! A parameter file is a JSON array of objects, one per hand (or per frame of a sequence),
//! with the keys
//! * `global_orient`: `[3]` axis-angle or `[3][3]` rotation matrix (required);
//! * `hand_pose`: `[45]` axis-angle, `[15][3][3]` matrices, or `{"pca": [k numbers]}`
//!   (required);
//! * `betas`: up to 10 numbers (default: zeros);
//! * `transl`: `[3]` metres (default: zeros);
//! * `flat_hand_mean`: bool (default true; false adds `hands_mean` to axis-angle / PCA poses,
//!   as smplx's `MANO(flat_hand_mean=False)`).
//!
//! Unknown keys, wrong shapes and non-finite numbers are errors naming the entry and the key
//! (`params[3].betas: ...`).
//!
//! ```
//! let text = r#"[{"global_orient": [0, 0, 0], "hand_pose": {"pca": [0.5, -0.2]}, "betas": [1.0]}]"#;
//! let entries = mano::params::parse(text)?;
//! let layer = mano::ManoLayer::<f64>::new(&mano::ManoModel::builtin(mano::Side::Right))?;
//! let mut out = mano::ManoOutput::new();
//! layer.forward(&entries[0].input(), &mut out)?;
//! assert_eq!(out.vertices.len(), 778 * 3);
//! # Ok::<(), mano::ManoError>(())
//! ```

use serde_json::Value;

use crate::error::{ManoError, Result};
use crate::layer::{HandPose, ManoInput, Rotations};
use crate::model::{NUM_BETAS, NUM_HAND_POSE};

/// The keys a parameter object may have.
pub const KEYS: [&str; 5] = ["global_orient", "hand_pose", "betas", "transl", "flat_hand_mean"];

/// How an entry gives its 15 finger rotations.
#[derive(Debug, Clone, PartialEq)]
pub enum HandPoseParams {
    /// 45 axis-angle numbers.
    AxisAngle(Vec<f64>),
    /// 15 row-major 3x3 matrices (135 numbers).
    Matrix(Vec<f64>),
    /// 1 to 45 PCA coefficients.
    Pca(Vec<f64>),
}

/// One parameter object of a parameter file.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseParams {
    /// The root rotation: 3 axis-angle numbers, or 9 (a row-major matrix) when
    /// `global_orient_is_matrix`.
    pub global_orient: Vec<f64>,
    /// Whether `global_orient` is a matrix.
    pub global_orient_is_matrix: bool,
    /// The finger rotations.
    pub hand_pose: HandPoseParams,
    /// Up to 10 shape coefficients (missing ones are zero).
    pub betas: Vec<f64>,
    /// Translation, metres.
    pub transl: [f64; 3],
    /// smplx's `flat_hand_mean`.
    pub flat_hand_mean: bool,
}

impl PoseParams {
    /// The forward-pass input of this entry (batch 1).
    pub fn input(&self) -> ManoInput<'_, f64> {
        let global_orient = if self.global_orient_is_matrix {
            Rotations::Matrix(&self.global_orient[..])
        } else {
            Rotations::AxisAngle(&self.global_orient[..])
        };
        let hand_pose = match &self.hand_pose {
            HandPoseParams::AxisAngle(d) => HandPose::Rotations(Rotations::AxisAngle(d)),
            HandPoseParams::Matrix(d) => HandPose::Rotations(Rotations::Matrix(d)),
            HandPoseParams::Pca(d) => HandPose::Pca { coeffs: d, num_comps: d.len() },
        };
        ManoInput {
            batch: 1,
            global_orient,
            hand_pose,
            betas: &self.betas,
            transl: Some(&self.transl),
            flat_hand_mean: self.flat_hand_mean,
        }
    }

    /// The ten shape coefficients, missing ones zero.
    pub fn betas10(&self) -> [f64; NUM_BETAS] {
        let mut b = [0.0; NUM_BETAS];
        b[..self.betas.len()].copy_from_slice(&self.betas);
        b
    }
}

fn invalid(at: String, reason: impl Into<String>) -> ManoError {
    ManoError::InvalidParams { at, reason: reason.into() }
}

/// Flattens a JSON array of numbers (nested to any depth) and records its shape.
fn numbers(v: &Value, at: &str) -> Result<(Vec<usize>, Vec<f64>)> {
    match v {
        Value::Number(n) => {
            let x = n.as_f64().filter(|x| x.is_finite()).ok_or_else(|| invalid(at.to_string(), format!("{n} is not a finite number")))?;
            Ok((vec![], vec![x]))
        }
        Value::Array(items) => {
            let mut shape = None;
            let mut flat = Vec::new();
            for item in items {
                let (s, d) = numbers(item, at)?;
                if shape.get_or_insert_with(|| s.clone()) != &s {
                    return Err(invalid(at.to_string(), "is a ragged array"));
                }
                flat.extend(d);
            }
            let mut full = vec![items.len()];
            full.extend(shape.unwrap_or_default());
            Ok((full, flat))
        }
        other => Err(invalid(at.to_string(), format!("must be numbers, found {other}"))),
    }
}

/// Parses entry `i` of a parameter file.
///
/// # Errors
/// [`ManoError::InvalidParams`] naming `params[i].<key>`.
pub fn parse_entry(i: usize, v: &Value) -> Result<PoseParams> {
    let obj = v.as_object().ok_or_else(|| invalid(format!("params[{i}]"), "must be an object"))?;
    if let Some(k) = obj.keys().find(|k| !KEYS.contains(&k.as_str())) {
        return Err(invalid(format!("params[{i}]"), format!("unknown key `{k}` (expected one of {KEYS:?})")));
    }
    let key = |k: &str| format!("params[{i}].{k}");
    let go = obj.get("global_orient").ok_or_else(|| invalid(key("global_orient"), "missing"))?;
    let (shape, global_orient) = numbers(go, &key("global_orient"))?;
    let global_orient_is_matrix = match shape.as_slice() {
        [3] => false,
        [3, 3] => true,
        s => return Err(invalid(key("global_orient"), format!("shape {s:?}, expected [3] (axis-angle) or [3][3] (matrix)"))),
    };
    let hp = obj.get("hand_pose").ok_or_else(|| invalid(key("hand_pose"), "missing"))?;
    let hand_pose = if let Some(o) = hp.as_object() {
        if let Some(k) = o.keys().find(|k| k.as_str() != "pca") {
            return Err(invalid(key("hand_pose"), format!("unknown key `{k}` (expected `pca`)")));
        }
        let pca = o.get("pca").ok_or_else(|| invalid(key("hand_pose"), "expected {\"pca\": [...]}"))?;
        let (shape, data) = numbers(pca, &key("hand_pose.pca"))?;
        if shape.len() != 1 || !(1..=NUM_HAND_POSE).contains(&shape[0]) {
            return Err(invalid(key("hand_pose.pca"), format!("shape {shape:?}, expected 1 to 45 coefficients")));
        }
        HandPoseParams::Pca(data)
    } else {
        let (shape, data) = numbers(hp, &key("hand_pose"))?;
        match shape.as_slice() {
            [45] => HandPoseParams::AxisAngle(data),
            [15, 3, 3] => HandPoseParams::Matrix(data),
            s => return Err(invalid(key("hand_pose"), format!("shape {s:?}, expected [45], [15][3][3] or {{\"pca\": [k]}}"))),
        }
    };
    let betas = match obj.get("betas") {
        None => vec![],
        Some(b) => {
            let (shape, data) = numbers(b, &key("betas"))?;
            if shape.len() != 1 || shape[0] > NUM_BETAS {
                return Err(invalid(key("betas"), format!("shape {shape:?}, expected up to 10 numbers")));
            }
            data
        }
    };
    let transl = match obj.get("transl") {
        None => [0.0; 3],
        Some(t) => {
            let (shape, data) = numbers(t, &key("transl"))?;
            if shape != [3] {
                return Err(invalid(key("transl"), format!("shape {shape:?}, expected [3]")));
            }
            [data[0], data[1], data[2]]
        }
    };
    let flat_hand_mean = match obj.get("flat_hand_mean") {
        None => true,
        Some(Value::Bool(b)) => *b,
        Some(other) => return Err(invalid(key("flat_hand_mean"), format!("expected true or false, found {other}"))),
    };
    Ok(PoseParams { global_orient, global_orient_is_matrix, hand_pose, betas, transl, flat_hand_mean })
}

/// Parses a whole parameter file (a JSON array of parameter objects).
///
/// # Errors
/// [`ManoError::InvalidParams`] for invalid JSON, a document that is not an array, or the
/// first entry that is invalid.
pub fn parse(text: &str) -> Result<Vec<PoseParams>> {
    let doc: Value = serde_json::from_str(text).map_err(|e| invalid("params".into(), format!("invalid JSON: {e}")))?;
    let list = doc.as_array().ok_or_else(|| invalid("params".into(), "expected a JSON array of objects"))?;
    list.iter().enumerate().map(|(i, v)| parse_entry(i, v)).collect()
}

/// Reads and parses a parameter file.
///
/// # Errors
/// [`ManoError::Io`] when it cannot be read; [`ManoError::InvalidParams`] (with the file named)
/// when it is invalid.
pub fn load(path: impl AsRef<std::path::Path>) -> Result<Vec<PoseParams>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| ManoError::Io { path: path.to_path_buf(), source })?;
    parse(&text).map_err(|e| match e {
        ManoError::InvalidParams { at, reason } => ManoError::InvalidParams { at: format!("{}: {at}", path.display()), reason },
        other => other,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_name_the_entry_and_key() {
        let e = parse(r#"[{"global_orient": [0,0,0], "hand_pose": [0]}]"#).unwrap_err().to_string();
        assert!(e.contains("params[0].hand_pose") && e.contains("[1]"), "{e}");
        let e = parse(r#"[{"global_orient": [0,0,0], "hand_pose": {"pca": [1]}, "bogus": 1}]"#).unwrap_err().to_string();
        assert!(e.contains("unknown key `bogus`"), "{e}");
        let e = parse(r#"[{"global_orient": [0,0], "hand_pose": {"pca": [1]}}]"#).unwrap_err().to_string();
        assert!(e.contains("params[0].global_orient") && e.contains("[2]"), "{e}");
        let e = parse(r#"{"a": 1}"#).unwrap_err().to_string();
        assert!(e.contains("expected a JSON array"), "{e}");
        let e = parse(r#"[{"global_orient": [0,0,0], "hand_pose": {"pca": [1]}, "betas": [0,0,0,0,0,0,0,0,0,0,0]}]"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("params[0].betas") && e.contains("up to 10"), "{e}");
    }

    #[test]
    fn parses_every_form() {
        let m = "[[1,0,0],[0,1,0],[0,0,1]]";
        let hp = format!("[{}]", vec![m; 15].join(","));
        let text = format!(
            r#"[{{"global_orient": {m}, "hand_pose": {hp}, "betas": [1, 2], "transl": [0.1, 0.2, 0.3], "flat_hand_mean": false}},
               {{"global_orient": [0.1, 0.2, 0.3], "hand_pose": [{}]}}]"#,
            vec!["0.5"; 45].join(",")
        );
        let e = parse(&text).unwrap();
        assert!(e[0].global_orient_is_matrix && !e[0].flat_hand_mean);
        assert_eq!(e[0].transl, [0.1, 0.2, 0.3]);
        assert_eq!(e[0].betas10()[..3], [1.0, 2.0, 0.0]);
        assert!(matches!(&e[0].hand_pose, HandPoseParams::Matrix(d) if d.len() == 135));
        assert!(matches!(&e[1].hand_pose, HandPoseParams::AxisAngle(d) if d.len() == 45));
        assert!(e[1].flat_hand_mean && e[1].transl == [0.0; 3]);
    }
}
