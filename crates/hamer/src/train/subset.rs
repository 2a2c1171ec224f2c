//! The part of a training set a run uses (the paper's data-scale switch), and [`TrainData`],
//! the training set with the subset of it a run trains on.
//!
//! The caller decides it once ([`Subset::fraction`] or [`Subset::all`]) and passes the
//! same subset to the trainer and to the mean-pose baseline
//! ([`crate::evaluate::mean_pose_model`]). A run records what it trained on as a
//! [`SubsetRecord`] (how many samples of how many, and a digest of the indices), so a
//! resumed run refuses a different subset.
//!
//! ```
//! use hamer::train::Subset;
//! let quarter = Subset::fraction(100, 0.25, 7).unwrap();
//! assert_eq!(quarter.len(), 25);
//! // The subset of a smaller fraction lies inside the subset of a larger one.
//! let half = Subset::fraction(100, 0.5, 7).unwrap();
//! assert!(quarter.indices().iter().all(|i| half.indices().contains(i)));
//! assert_eq!(Subset::fraction(100, 1.0, 7).unwrap().record(), Subset::all(100).record());
//! assert!(Subset::fraction(100, 1.5, 7).is_err());
//! ```
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use data::mixture::Mixture;
use data::sample::Sample;

/// Draws of a mixture whose labels give a run's mean parameters.
pub const MEAN_PARAM_DRAWS: usize = 512;

use super::{Result, TrainError};

/// Indices into a training set of `of` samples, ascending.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Subset {
    indices: Arc<Vec<usize>>,
    of: usize,
}

impl Subset {
    /// Every sample of a set of `n`.
    pub fn all(n: usize) -> Self {
        Self { indices: Arc::new((0..n).collect()), of: n }
    }

    /// The first `ceil(fraction * n)` indices of a permutation of `0..n` seeded by `seed`
    /// ([`data::store::subset_indices`]; runs pass their config's seed).
    ///
    /// # Errors
    /// [`TrainError::Fraction`] unless `fraction` is in (0, 1].
    pub fn fraction(n: usize, fraction: f64, seed: u64) -> Result<Self> {
        check_fraction(fraction)?;
        Ok(Self { indices: Arc::new(data::store::subset_indices(n, fraction, seed)), of: n })
    }

    /// The sample indices, ascending.
    pub fn indices(&self) -> &[usize] {
        &self.indices
    }

    /// The indices, shared (for the loader thread).
    pub(crate) fn shared(&self) -> Arc<Vec<usize>> {
        self.indices.clone()
    }

    /// Samples in the subset.
    pub fn len(&self) -> usize {
        self.indices.len()
    }

    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    /// Samples of the set the subset is drawn from.
    pub fn of(&self) -> usize {
        self.of
    }

    /// What a run records of the subset it trained on.
    pub fn record(&self) -> SubsetRecord {
        let bytes: Vec<u8> = self.indices.iter().flat_map(|&i| (i as u64).to_le_bytes()).collect();
        SubsetRecord { samples: self.len(), of: self.of, digest: data::store::sha256_hex(&bytes), mixture: None }
    }
}

/// Checks a data fraction: in (0, 1].
///
/// # Errors
/// [`TrainError::Fraction`] naming the value.
pub fn check_fraction(fraction: f64) -> Result<()> {
    if fraction > 0.0 && fraction <= 1.0 {
        Ok(())
    } else {
        Err(TrainError::Fraction { fraction })
    }
}

/// What a run trained on: `samples` of a set of `of`, and the SHA-256 (hex) of the
/// indices as little-endian u64s.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubsetRecord {
    pub samples: usize,
    pub of: usize,
    pub digest: String,
    /// For a streamed mixture ([`TrainData::mixture`]): its description (`samples` and
    /// `of` are 0, the digest is the mixture's [`data::mixture::Mixture::fingerprint`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mixture: Option<String>,
}

impl std::fmt::Display for SubsetRecord {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.mixture {
            Some(m) => write!(f, "the mixture of {m}, digest {}", &self.digest[..self.digest.len().min(12)]),
            None => write!(f, "{} of {} samples, digest {}", self.samples, self.of, &self.digest[..self.digest.len().min(12)]),
        }
    }
}

/// What a run trains on: a training set and the subset of it the caller chose, or a
/// mixture streamed from shards ([`TrainData::mixture`]).
#[derive(Clone)]
pub struct TrainData {
    /// The training set (for a mixture: the labels of its first draws, which the head's
    /// mean parameters come from; their images are not decoded).
    pub samples: Arc<Vec<Sample>>,
    pub subset: Subset,
    /// The mixture the batches are streamed from, when there is one.
    pub stream: Option<Arc<Mixture>>,
}

impl std::fmt::Debug for TrainData {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrainData").field("samples", &self.samples.len()).field("subset", &self.subset.record()).finish()
    }
}

impl TrainData {
    /// Every sample of `samples`.
    pub fn all(samples: Arc<Vec<Sample>>) -> Self {
        let subset = Subset::all(samples.len());
        Self { samples, subset, stream: None }
    }

    /// The `subset` of `samples`.
    pub fn new(samples: Arc<Vec<Sample>>, subset: Subset) -> Self {
        Self { samples, subset, stream: None }
    }

    /// Batches streamed from `mixture` with the run's `seed` (its fraction is the data-scale
    /// switch); the head's mean parameters come from the labels of the first
    /// [`MEAN_PARAM_DRAWS`] draws.
    ///
    /// # Errors
    /// [`TrainError::Data`] for a mixture that cannot be read.
    pub fn mixture(mixture: Mixture, seed: u64, rescale_factor: f32) -> Result<Self> {
        let labels = data::mixture::first_labels(&mixture, seed, MEAN_PARAM_DRAWS, rescale_factor).map_err(|e| TrainError::Data { message: e.to_string() })?;
        let samples = Arc::new(labels);
        Ok(Self { subset: Subset::all(samples.len()), samples, stream: Some(Arc::new(mixture)) })
    }

    /// What a run records of its data.
    pub fn record(&self) -> SubsetRecord {
        match &self.stream {
            None => self.subset.record(),
            Some(m) => SubsetRecord { samples: 0, of: 0, digest: m.fingerprint(), mixture: Some(m.describe()) },
        }
    }

    pub(super) fn check(&self) -> Result<()> {
        if self.subset.of() != self.samples.len() {
            return Err(TrainError::SubsetSize { subset: self.subset.of(), samples: self.samples.len() });
        }
        if self.subset.is_empty() {
            return Err(TrainError::NoData { of: self.samples.len() });
        }
        Ok(())
    }
}

