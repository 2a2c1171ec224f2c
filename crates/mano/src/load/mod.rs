//! Loading a [`ManoModel`] from a file: the `.npz` archives of `np.savez` (`npz.rs`, bounded
//! against forged sizes) and the pickles MANO is distributed in (`pkl.rs`, through the safe
//! reader of the [`pickle`] crate, which executes nothing). Both are an `ArraySource` of MANO's
//! arrays by key, which `assemble` (`source.rs`) checks and turns into the model, so every
//! encoding is validated the same way.
//!
//! The constructors are [`ManoModel::from_path`] (by extension), [`ManoModel::from_npz`],
//! [`ManoModel::from_npz_bytes`], [`ManoModel::from_pickle`], [`ManoModel::from_pickle_bytes`]
//! and [`ManoModel::from_pickle_value`].

mod npz;
mod pkl;
mod source;

use std::path::Path;

use pickle::Value;

use crate::error::{ManoError, Result};
use crate::model::{ManoModel, Side};
use npz::NpzSource;
use pkl::PickleSource;
use source::assemble;

impl ManoModel {
    /// Loads a model file, choosing the reader by extension (`.pkl` or `.npz`).
    ///
    /// The side is taken from the file name: a name containing `left` (any case) is a left hand,
    /// anything else a right hand, as the official `MANO_LEFT.pkl` / `MANO_RIGHT.pkl`.
    ///
    /// # Errors
    /// [`ManoError::UnknownFormat`] for another extension; otherwise those of
    /// [`ManoModel::from_npz`] or [`ManoModel::from_pickle`].
    pub fn from_path(path: impl AsRef<Path>) -> Result<ManoModel> {
        let path = path.as_ref();
        let name = path.file_name().map(|n| n.to_string_lossy().to_lowercase()).unwrap_or_default();
        let side = if name.contains("left") { Side::Left } else { Side::Right };
        match path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref() {
            Some("npz") => ManoModel::from_npz(path, side),
            Some("pkl") => ManoModel::from_pickle(path, side),
            _ => Err(ManoError::UnknownFormat { path: path.to_path_buf() }),
        }
    }

    /// The model a command-line argument names: `builtin` is the built-in hand
    /// ([`ManoModel::builtin`]), anything else a model file ([`ManoModel::from_path`]).
    /// `left` asks for a left hand: the built-in left hand, or the file declared a left-hand
    /// model whatever its name.
    ///
    /// # Errors
    /// Those of [`ManoModel::from_path`].
    pub fn from_arg(arg: &str, left: bool) -> Result<ManoModel> {
        let side = if left { Side::Left } else { Side::Right };
        if arg == "builtin" {
            return Ok(ManoModel::builtin(side));
        }
        let mut model = ManoModel::from_path(arg)?;
        if left {
            model.side = Side::Left;
        }
        Ok(model)
    }

    /// Loads an `.npz` archive with MANO's keys (`np.savez` of the pickle's arrays).
    ///
    /// # Errors
    /// [`ManoError::Io`] when the file cannot be read; otherwise those of
    /// [`ManoModel::from_npz_bytes`].
    pub fn from_npz(path: impl AsRef<Path>, side: Side) -> Result<ManoModel> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| ManoError::Io { path: path.to_path_buf(), source })?;
        ManoModel::from_npz_bytes(&bytes, path, side)
    }

    /// Loads an `.npz` archive already in memory; `path` only names it in errors.
    ///
    /// # Errors
    /// [`ManoError::Malformed`] for a damaged archive or npy entry (including sizes the entry
    /// cannot hold), [`ManoError::MissingKey`], [`ManoError::ShapeMismatch`] or
    /// [`ManoError::WrongType`] for an array that is absent or not MANO's, and
    /// [`ManoError::InvalidValue`] for impossible contents (see [`ManoModel::validate`]).
    pub fn from_npz_bytes(bytes: &[u8], path: impl AsRef<Path>, side: Side) -> Result<ManoModel> {
        let mut src = NpzSource::new(bytes, path.as_ref())?;
        assemble(&mut src, side)
    }

    /// Builds a model from a decoded MANO pickle (a dict with MANO's keys); `path` only names
    /// the source in errors.
    ///
    /// # Errors
    /// [`ManoError::WrongType`] when `value` is not a dict or an array has the wrong type,
    /// [`ManoError::MissingKey`], [`ManoError::ShapeMismatch`], and [`ManoError::InvalidValue`]
    /// for impossible contents (see [`ManoModel::validate`]).
    pub fn from_pickle_value(value: &Value, side: Side, path: impl AsRef<Path>) -> Result<ManoModel> {
        let path = path.as_ref().to_path_buf();
        if !matches!(value, Value::Dict(_)) {
            return Err(ManoError::WrongType {
                path,
                key: "<root>",
                expected: "a dict of MANO arrays",
                found: value.type_name().to_string(),
            });
        }
        assemble(&mut PickleSource::new(value, path), side)
    }

    /// Parses and loads pickle bytes already in memory; `path` only names them in errors.
    ///
    /// # Errors
    /// [`ManoError::Pickle`] when the safe reader rejects the stream; otherwise those of
    /// [`ManoModel::from_pickle_value`].
    pub fn from_pickle_bytes(bytes: &[u8], side: Side, path: impl AsRef<Path>) -> Result<ManoModel> {
        let path = path.as_ref();
        let value = pickle::parse(bytes)
            .map_err(|source| ManoError::Pickle { path: path.to_path_buf(), source })?;
        ManoModel::from_pickle_value(&value, side, path)
    }

    /// Loads a `.pkl` model file (official Python-2 or cleaned Python-3 pickle).
    ///
    /// # Errors
    /// [`ManoError::Io`] when the file cannot be read; otherwise those of
    /// [`ManoModel::from_pickle_bytes`].
    pub fn from_pickle(path: impl AsRef<Path>, side: Side) -> Result<ManoModel> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| ManoError::Io { path: path.to_path_buf(), source })?;
        ManoModel::from_pickle_bytes(&bytes, side, path)
    }
}
