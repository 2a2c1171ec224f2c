//! The error type of the crate: every variant names the file, key or input at fault.

use std::path::PathBuf;

/// Everything that can go wrong when loading a model or running the forward pass.
#[derive(Debug, thiserror::Error)]
pub enum ManoError {
    /// The file could not be read.
    #[error("cannot access {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// An output file could not be written (the error names it; the cause is its source).
    #[error(transparent)]
    Write(#[from] outfile::WriteError),
    /// The extension is neither `.pkl` nor `.npz`.
    #[error("{path}: unknown model format (expected a .pkl or .npz file)")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
    /// The container (zip archive, npy header, pickle stream) is malformed.
    #[error("{path}: malformed {format} data: {reason}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// `npz`, `npy` or `pickle`.
        format: &'static str,
        /// What is wrong, naming the entry where known.
        reason: String,
    },
    /// The pickle stream was rejected by the safe reader.
    #[error("{path}: {source}")]
    Pickle {
        /// The file.
        path: PathBuf,
        /// What the reader rejected.
        source: pickle::PickleError,
    },
    /// A required key is absent.
    #[error("{path}: missing key `{key}`")]
    MissingKey {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
    },
    /// An array has the wrong shape.
    #[error("{path}: key `{key}` has shape {found:?}, expected {expected}")]
    ShapeMismatch {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
        /// The expected shape, in numpy notation.
        expected: String,
        /// The shape in the file.
        found: Vec<usize>,
    },
    /// A value has an unsupported type or element type.
    #[error("{path}: key `{key}` has type {found}, expected {expected}")]
    WrongType {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
        /// What is accepted.
        expected: &'static str,
        /// What the file holds.
        found: String,
    },
    /// A value has the right shape but impossible contents (a face index out of range, a
    /// kinematic tree that is not MANO's, a non-finite number, ...).
    #[error("{path}: key `{key}`: {reason}")]
    InvalidValue {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A forward-pass input has the wrong length for the batch size.
    #[error("input `{name}` has length {found}, expected {expected}")]
    InputLength {
        /// The input.
        name: &'static str,
        /// The expected number of elements.
        expected: usize,
        /// The number of elements given.
        found: usize,
    },
    /// A parameter file's entry is invalid (`at` names the file, entry and key).
    #[error("{at}: {reason}")]
    InvalidParams {
        /// Where: `FILE: params[3].betas`.
        at: String,
        /// What is wrong.
        reason: String,
    },
    /// A forward-pass input is out of its valid range.
    #[error("input `{name}`: {reason}")]
    InvalidInput {
        /// The input.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = ManoError> = std::result::Result<T, E>;
