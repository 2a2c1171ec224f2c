//! Where MediaPipe's hand models live, and whether they are the expected files.
//!
//! The pipeline runs the two models that PyPI's `mediapipe==0.10.21` wheel ships
//! (`mediapipe/modules/palm_detection/palm_detection_full.tflite` and
//! `mediapipe/modules/hand_landmark/hand_landmark_full.tflite`, Apache-2.0). `cargo xtask
//! setup` installs them into [`default_dir`]: `$HAMER_MODELS` if set, else
//! `$XDG_DATA_HOME/hamer/models`, else `$HOME/.local/share/hamer/models` (the facts about the
//! files live in the pure `mediapipe-models` crate, shared with `xtask`). [`HandModels::locate`]
//! finds them there (or in a folder the user names) and checks their sha256, so a truncated
//! download or a different release is reported before any tensor is computed.
//!
//! ```
//! let dir = tempfile::tempdir()?;
//! let err = detect::models::HandModels::locate(Some(dir.path())).unwrap_err();
//! assert!(err.to_string().contains("palm_detection_full.tflite"));
//! assert!(err.to_string().contains("cargo xtask setup"));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
use std::io;
use std::path::{Path, PathBuf};

pub use mediapipe_models::{ModelFile, HAND_LANDMARK, MEDIAPIPE_VERSION, PALM_DETECTION};
use mediapipe_models::sha256_hex;

/// A model file that is absent, unreadable or not the expected one.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("no folder for the hand models: set HAMER_MODELS (or XDG_DATA_HOME or HOME), or pass --models DIR")]
    NoFolder,
    #[error(
        "{} is missing: run `cargo xtask setup`, or pass --models DIR with the files \
         palm_detection_full.tflite and hand_landmark_full.tflite of PyPI's mediapipe=={MEDIAPIPE_VERSION} wheel",
        path.display()
    )]
    Missing { path: PathBuf },
    #[error("cannot read {}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error(
        "{} is not the mediapipe=={MEDIAPIPE_VERSION} model: sha256 {found}, expected {expected} \
         (run `cargo xtask setup` to restore it)",
        path.display()
    )]
    Altered { path: PathBuf, expected: &'static str, found: String },
}

/// The folder `cargo xtask setup` installs the models into (see the module docs).
///
/// # Errors
/// [`ModelError::NoFolder`] when none of `HAMER_MODELS`, `XDG_DATA_HOME` and `HOME` is set.
pub fn default_dir() -> Result<PathBuf, ModelError> {
    mediapipe_models::default_dir().ok_or(ModelError::NoFolder)
}

/// The two verified model files of the pipeline.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HandModels {
    /// `palm_detection_full.tflite`.
    pub palm_detection: PathBuf,
    /// `hand_landmark_full.tflite`.
    pub hand_landmark: PathBuf,
}

impl HandModels {
    /// The models in `dir` (or in [`default_dir`] when `None`), after checking that both
    /// files exist and have the expected sha256.
    ///
    /// # Errors
    /// The first file that is missing ([`ModelError::Missing`], with how to get it),
    /// unreadable, or altered ([`ModelError::Altered`], with both digests); or no folder.
    pub fn locate(dir: Option<&Path>) -> Result<HandModels, ModelError> {
        let dir = match dir {
            Some(d) => d.to_path_buf(),
            None => default_dir()?,
        };
        Ok(HandModels { palm_detection: verify(&dir, &PALM_DETECTION)?, hand_landmark: verify(&dir, &HAND_LANDMARK)? })
    }
}

/// `dir/<file>` when it holds exactly `model`'s bytes.
fn verify(dir: &Path, model: &ModelFile) -> Result<PathBuf, ModelError> {
    let path = dir.join(model.file_name);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Err(ModelError::Missing { path }),
        Err(source) => return Err(ModelError::Read { path, source }),
    };
    let found = sha256_hex(&bytes);
    if found != model.sha256 {
        return Err(ModelError::Altered { path, expected: model.sha256, found });
    }
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_model_is_named_with_how_to_get_it() {
        let dir = tempfile::tempdir().unwrap();
        let err = HandModels::locate(Some(dir.path())).unwrap_err();
        let ModelError::Missing { path } = &err else { panic!("{err}") };
        assert_eq!(path, &dir.path().join("palm_detection_full.tflite"));
        let text = err.to_string();
        assert!(text.contains("cargo xtask setup") && text.contains("--models DIR") && text.contains("mediapipe==0.10.21"), "{text}");
    }

    #[test]
    fn an_altered_model_reports_both_digests() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(PALM_DETECTION.file_name), b"abc").unwrap();
        let err = HandModels::locate(Some(dir.path())).unwrap_err();
        let ModelError::Altered { path, expected, found } = &err else { panic!("{err}") };
        assert_eq!(path, &dir.path().join(PALM_DETECTION.file_name));
        assert_eq!(*expected, PALM_DETECTION.sha256);
        // sha256("abc"), the FIPS 180-2 test vector.
        assert_eq!(found, "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        assert!(err.to_string().contains(PALM_DETECTION.sha256));
    }

    #[test]
    fn installed_models_are_found_and_verified() {
        // The workspace's tests run after `cargo xtask setup`, which installs the models.
        let dir = default_dir().unwrap();
        let models = HandModels::locate(Some(&dir)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(models.palm_detection, dir.join(PALM_DETECTION.file_name));
        assert_eq!(models.hand_landmark, dir.join(HAND_LANDMARK.file_name));
        // A copy of the real files in another folder verifies as well: the check is on bytes.
        let copy = tempfile::tempdir().unwrap();
        for m in [PALM_DETECTION, HAND_LANDMARK] {
            std::fs::copy(dir.join(m.file_name), copy.path().join(m.file_name)).unwrap();
        }
        let copied = HandModels::locate(Some(copy.path())).unwrap();
        assert_eq!(copied.hand_landmark, copy.path().join(HAND_LANDMARK.file_name));
        // Flip one byte of the landmark model: now that file is named.
        let path = copy.path().join(HAND_LANDMARK.file_name);
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[100] ^= 1;
        std::fs::write(&path, bytes).unwrap();
        let err = HandModels::locate(Some(copy.path())).unwrap_err();
        assert!(matches!(&err, ModelError::Altered { path: p, .. } if p == &path), "{err}");
    }
}
