//! Backbone weights shipped inside the crate, and [`BackboneInit`], where a run's
//! backbone starts.
//!
//! `crates/hamer/pretrained/` holds the 2D keypoint pretraining of the CPU ablation's two
//! backbones (made by `cargo xtask ablate --preset cpu --pretrain-only`, see its
//! README), the stand-in for the ViTPose / ImageNet weights the paper downloads. They
//! are embedded in the library (`include_bytes!`, about 15 MB; the linker keeps them only
//! in programs that can start a run from them), so an installed `hamer` trains
//! `cpu_resnet` from any folder. A config names them `backbone_init = "shipped:cpu_resnet"`;
//! any other text is a path to a safetensors file with `backbone.*` tensors.
//!
//! ```
//! use hamer::train::BackboneInit;
//! let init: BackboneInit = "shipped:cpu_resnet".parse().unwrap();
//! assert_eq!(init, BackboneInit::Shipped("cpu_resnet".into()));
//! assert!(init.bytes().unwrap().len() > 1_000_000);
//! assert!(hamer::train::shipped::record("cpu_resnet").unwrap().contains("\"preset\""));
//! let file: BackboneInit = "runs/pre/model.safetensors".parse().unwrap();
//! assert_eq!(file.to_string(), "runs/pre/model.safetensors");
//! ```
use std::borrow::Cow;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::{Result, TrainError};

/// `(name, weights, JSON record of the run that made them)`.
const SHIPPED: [(&str, &[u8], &str); 2] = [
    ("cpu_resnet", include_bytes!("../../pretrained/cpu_resnet.safetensors"), include_str!("../../pretrained/cpu_resnet.json")),
    ("cpu_vit", include_bytes!("../../pretrained/cpu_vit.safetensors"), include_str!("../../pretrained/cpu_vit.json")),
];

/// Names of the shipped backbones.
pub const NAMES: [&str; SHIPPED.len()] = {
    let mut out = [""; SHIPPED.len()];
    let mut i = 0;
    while i < SHIPPED.len() {
        out[i] = SHIPPED[i].0;
        i += 1;
    }
    out
};

/// The shipped backbone `name` (safetensors bytes, `backbone.*` tensors).
pub fn weights(name: &str) -> Option<&'static [u8]> {
    SHIPPED.iter().find(|s| s.0 == name).map(|s| s.1)
}

/// The JSON record of the run that made the shipped backbone `name` (the ablation's
/// `ShippedRecord`: preset, commit, pretraining set and result).
pub fn record(name: &str) -> Option<&'static str> {
    SHIPPED.iter().find(|s| s.0 == name).map(|s| s.2)
}

/// Where a run's backbone weights come from: `"shipped:NAME"` or a file path in TOML.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Deserialize)]
#[serde(from = "String")]
pub enum BackboneInit {
    /// One of [`NAMES`].
    Shipped(String),
    /// A safetensors file (e.g. a `keypoints_2d` run's `model.safetensors`); relative
    /// paths are relative to the working folder.
    File(PathBuf),
}

/// Prefix of shipped names in TOML.
const PREFIX: &str = "shipped:";

impl BackboneInit {
    /// The safetensors bytes.
    ///
    /// # Errors
    /// [`TrainError::UnknownShipped`] for a name not in [`NAMES`]; [`TrainError::Io`] for
    /// a file that cannot be read.
    pub fn bytes(&self) -> Result<Cow<'static, [u8]>> {
        match self {
            Self::Shipped(name) => weights(name).map(Cow::Borrowed).ok_or_else(|| TrainError::UnknownShipped { name: name.clone(), known: &NAMES }),
            Self::File(path) => std::fs::read(path).map(Cow::Owned).map_err(|e| TrainError::Io { path: path.clone(), message: format!("backbone_init: {e}") }),
        }
    }

    /// SHA-256 of [`BackboneInit::bytes`], hex: the weights' identity, whatever their path.
    ///
    /// # Errors
    /// As [`BackboneInit::bytes`].
    pub fn digest(&self) -> Result<String> {
        Ok(data::store::sha256_hex(&self.bytes()?))
    }
}

impl std::fmt::Display for BackboneInit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Shipped(name) => write!(f, "{PREFIX}{name}"),
            Self::File(path) => write!(f, "{}", path.display()),
        }
    }
}

impl std::str::FromStr for BackboneInit {
    type Err = std::convert::Infallible;

    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        Ok(match s.strip_prefix(PREFIX) {
            Some(name) => Self::Shipped(name.to_string()),
            None => Self::File(PathBuf::from(s)),
        })
    }
}

impl From<String> for BackboneInit {
    fn from(s: String) -> Self {
        match s.parse() {
            Ok(init) => init,
            Err(never) => match never {},
        }
    }
}

/// The TOML text: `shipped:NAME` or the path; a path that is not UTF-8 has none, and
/// serialising it is an error rather than a lossy name.
impl Serialize for BackboneInit {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            Self::Shipped(name) => s.serialize_str(&format!("{PREFIX}{name}")),
            Self::File(path) => match path.to_str() {
                Some(text) => s.serialize_str(text),
                None => Err(serde::ser::Error::custom(format!("backbone_init path {} is not UTF-8", path.display()))),
            },
        }
    }
}
