//! MediaPipe's hand model files, as the workspace uses them: which files they are (name, path
//! inside PyPI's `mediapipe==0.10.21` wheel, sha256, size), the folder they are kept in, and
//! the digest that tells a file apart. Pure Rust and tiny, so that both the program that runs
//! the models (`crates/detect`, on libtorch) and the task that installs them (`xtask`, which
//! must build without libtorch) read the same facts.
//!
//! The models folder is `$HAMER_MODELS` if set, else `$XDG_DATA_HOME/hamer/models`, else
//! `$HOME/.local/share/hamer/models` ([`default_dir`]), so an installed `hamer` finds them from
//! any working folder.
//!
//! ```
//! assert_eq!(mediapipe_models::PALM_DETECTION.file_name, "palm_detection_full.tflite");
//! // sha256("abc"), the FIPS 180-2 test vector.
//! assert_eq!(mediapipe_models::sha256_hex(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
//! ```
use std::path::PathBuf;

use sha2::{Digest, Sha256};

/// The MediaPipe release whose wheel carries the models (the last one that bundles them).
pub const MEDIAPIPE_VERSION: &str = "0.10.21";

/// One model file of the wheel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModelFile {
    /// Its name in the models folder.
    pub file_name: &'static str,
    /// Its path inside the wheel.
    pub wheel_path: &'static str,
    /// The sha256 of its bytes, lowercase hex.
    pub sha256: &'static str,
    /// Its size in bytes.
    pub size: u64,
}

/// MediaPipe's palm detector (`palm_detection_full`, 192x192 input).
pub const PALM_DETECTION: ModelFile = ModelFile {
    file_name: "palm_detection_full.tflite",
    wheel_path: "mediapipe/modules/palm_detection/palm_detection_full.tflite",
    sha256: "1b14e9422c6ad006cde6581a46c8b90dd573c07ab7f3934b5589e7cea3f89a54",
    size: 2_339_846,
};

/// MediaPipe's hand landmark model (`hand_landmark_full`, 224x224 input).
pub const HAND_LANDMARK: ModelFile = ModelFile {
    file_name: "hand_landmark_full.tflite",
    wheel_path: "mediapipe/modules/hand_landmark/hand_landmark_full.tflite",
    sha256: "11c272b891e1a99ab034208e23937a8008388cf11ed2a9d776ed3d01d0ba00e3",
    size: 5_478_917,
};

/// Both models.
pub const MODELS: [ModelFile; 2] = [PALM_DETECTION, HAND_LANDMARK];

/// The wheel's Apache-2.0 licence file, kept beside the models as [`LICENSE_NAME`].
pub const LICENSE_IN_WHEEL: &str = "mediapipe-0.10.21.dist-info/LICENSE";
/// The licence's name in the models folder.
pub const LICENSE_NAME: &str = "LICENSE-mediapipe.txt";

/// The models folder (see the crate docs); `None` when none of `HAMER_MODELS`,
/// `XDG_DATA_HOME` and `HOME` is set (an empty value counts as unset).
pub fn default_dir() -> Option<PathBuf> {
    let var = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty()).map(PathBuf::from);
    var("HAMER_MODELS")
        .or_else(|| var("XDG_DATA_HOME").map(|d| d.join("hamer").join("models")))
        .or_else(|| var("HOME").map(|h| h.join(".local").join("share").join("hamer").join("models")))
}

/// The sha256 of `bytes`, lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}
