//! Batching for training: deterministic batches of augmented crops, made on a
//! background thread (crops in parallel with rayon) so the trainer never waits
//! on data.
//!
//! Batch `k` of a run is a pure function of `(seed, k)`: the training indices
//! are shuffled once per epoch with a seeded permutation and each crop's
//! augmentation draws from its own generator keyed by its position in the
//! run. A run resumed at step `k` therefore sees exactly the batches the
//! uninterrupted run would have seen.
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;

use rand::seq::SliceRandom;
use rayon::prelude::*;

use crate::augment::{make_crop, AugmentConfig, Perturbation, TrainCrop};
use crate::rng::{sample_rng, Stream};
use crate::sample::{Sample, NUM_KEYPOINTS};

/// One batch in flat row-major buffers, ready to become tensors.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// The training step this batch belongs to.
    pub step: usize,
    pub size: usize,
    pub crop: usize,
    /// `[B, 3, S, S]`, ImageNet-normalised.
    pub images: Vec<f32>,
    /// `[B, 21, 3]`: normalised crop coordinates and confidence.
    pub keypoints_2d: Vec<f32>,
    /// `[B, 21, 4]`: root-relative metres and confidence.
    pub keypoints_3d: Vec<f32>,
    /// `[B, 3]`, `[B, 45]`, `[B, 10]`: axis-angle MANO parameters of right hands.
    pub global_orient: Vec<f32>,
    pub hand_pose: Vec<f32>,
    pub betas: Vec<f32>,
    /// `[B]`: 1 where the sample has MANO parameters / 3D keypoints.
    pub has_mano: Vec<f32>,
    pub has_3d: Vec<f32>,
}

impl Batch {
    /// Concatenates crops into one batch.
    pub fn from_crops(step: usize, crops: &[TrainCrop]) -> Batch {
        let size = crops.len();
        let crop = crops.first().map_or(0, |c| c.size);
        let mut b = Batch {
            step,
            size,
            crop,
            images: Vec::with_capacity(size * 3 * crop * crop),
            keypoints_2d: Vec::with_capacity(size * NUM_KEYPOINTS * 3),
            keypoints_3d: Vec::with_capacity(size * NUM_KEYPOINTS * 4),
            global_orient: Vec::with_capacity(size * 3),
            hand_pose: Vec::with_capacity(size * 45),
            betas: Vec::with_capacity(size * 10),
            has_mano: Vec::with_capacity(size),
            has_3d: Vec::with_capacity(size),
        };
        for c in crops {
            b.images.extend_from_slice(&c.pixels);
            b.keypoints_2d.extend(c.keypoints_2d.iter().flatten());
            b.keypoints_3d.extend(c.keypoints_3d.iter().flatten());
            b.global_orient.extend_from_slice(&c.global_orient);
            b.hand_pose.extend_from_slice(&c.hand_pose);
            b.betas.extend_from_slice(&c.betas);
            b.has_mano.push(f32::from(u8::from(c.has_mano)));
            b.has_3d.push(f32::from(u8::from(c.has_3d)));
        }
        b
    }
}

/// What a loader draws from and how.
#[derive(Clone, Debug)]
pub struct LoaderConfig {
    pub seed: u64,
    pub batch_size: usize,
    pub crop_size: usize,
    pub rescale_factor: f32,
    pub augment: AugmentConfig,
}

/// The sample indices of step `step` (epoch-wise seeded shuffles of `indices`).
pub fn batch_indices(indices: &[usize], batch_size: usize, seed: u64, step: usize) -> Vec<usize> {
    let n = indices.len();
    if n == 0 || batch_size == 0 {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(batch_size);
    let mut pos = step * batch_size;
    let mut cached: Option<(usize, Vec<usize>)> = None;
    while out.len() < batch_size {
        let epoch = pos / n;
        let perm = match &cached {
            Some((e, p)) if *e == epoch => p,
            _ => {
                let mut p = indices.to_vec();
                p.shuffle(&mut sample_rng(seed, Stream::Subset, 1_000_000 + epoch as u64));
                cached = Some((epoch, p));
                &cached.as_ref().expect("just set").1
            }
        };
        out.push(perm[pos % n]);
        pos += 1;
    }
    out
}

/// Makes the batch of `step` (crops in parallel).
pub fn make_batch(samples: &[Sample], indices: &[usize], cfg: &LoaderConfig, step: usize) -> Batch {
    make_batch_shard(samples, indices, cfg, step, Shard::WHOLE)
}

/// The part of each global batch one process of a data-parallel run makes: rank `rank` of
/// `world` takes positions `rank · b .. (rank + 1) · b` of the `batch_size` (`b = batch_size /
/// world`), as PyTorch's `DistributedSampler` splits a batch, each crop augmented by the
/// generator of its position in the global batch, so the union over ranks is the batch one
/// process would make.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub rank: usize,
    pub world: usize,
}

impl Shard {
    /// One process making whole batches.
    pub const WHOLE: Shard = Shard { rank: 0, world: 1 };

    /// The positions of a global batch of `batch_size` this shard makes.
    pub fn positions(self, batch_size: usize) -> std::ops::Range<usize> {
        let b = batch_size / self.world.max(1);
        self.rank * b..(self.rank + 1) * b
    }
}

/// [`make_batch`] for one shard of the global batch (see [`Shard`]).
pub fn make_batch_shard(samples: &[Sample], indices: &[usize], cfg: &LoaderConfig, step: usize, shard: Shard) -> Batch {
    let idx = batch_indices(indices, cfg.batch_size, cfg.seed, step);
    let positions = shard.positions(cfg.batch_size);
    let crops: Vec<TrainCrop> = idx[positions.clone()]
        .par_iter()
        .zip(positions)
        .map(|(&i, j)| {
            let mut rng = sample_rng(cfg.seed, Stream::Augment, (step * cfg.batch_size + j) as u64);
            let p = Perturbation::draw(&cfg.augment, &mut rng);
            make_crop(&samples[i], cfg.rescale_factor, cfg.crop_size, &p)
        })
        .collect();
    Batch::from_crops(step, &crops)
}

/// A background producer of batches `start..end`, a few steps ahead.
pub struct Loader {
    rx: Receiver<Batch>,
    handle: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for Loader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Loader").finish_non_exhaustive()
    }
}

impl Loader {
    pub fn spawn(samples: Arc<Vec<Sample>>, indices: Arc<Vec<usize>>, cfg: LoaderConfig, start: usize, end: usize, prefetch: usize) -> Loader {
        Self::spawn_shard(samples, indices, cfg, start, end, prefetch, Shard::WHOLE)
    }

    /// [`Loader::spawn`] making `shard`'s part of each batch.
    pub fn spawn_shard(samples: Arc<Vec<Sample>>, indices: Arc<Vec<usize>>, cfg: LoaderConfig, start: usize, end: usize, prefetch: usize, shard: Shard) -> Loader {
        let (tx, rx) = sync_channel(prefetch.max(1));
        let handle = std::thread::Builder::new()
            .name("hamer-loader".into())
            .spawn(move || {
                for step in start..end {
                    if tx.send(make_batch_shard(&samples, &indices, &cfg, step, shard)).is_err() {
                        break; // the trainer stopped
                    }
                }
            })
            .expect("spawning a thread only fails when the OS is out of resources");
        Loader { rx, handle: Some(handle) }
    }

    /// The next batch, or `None` once the range is exhausted.
    pub fn next_batch(&mut self) -> Option<Batch> {
        self.rx.recv().ok()
    }
}

impl Drop for Loader {
    fn drop(&mut self) {
        // Dropping the receiver first unblocks a producer waiting to send.
        let (_, rx) = sync_channel(1);
        drop(std::mem::replace(&mut self.rx, rx));
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sample::{HandLabels, ManoLabel};
    use image::RgbImage;

    fn samples(n: usize) -> Vec<Sample> {
        (0..n)
            .map(|i| Sample {
                image: RgbImage::from_fn(32, 32, |x, y| image::Rgb([(x * 8) as u8, (y * 8) as u8, i as u8])),
                labels: HandLabels {
                    domain: "studio".into(),
                    right: i % 2 == 0,
                    bbox: [10.0, 10.0, 22.0, 22.0],
                    keypoints_2d: [[16.0, 16.0]; NUM_KEYPOINTS],
                    valid: [true; NUM_KEYPOINTS],
                    occluded: [false; NUM_KEYPOINTS],
                    keypoints_3d: (i % 3 == 0).then_some([[0.0, 0.0, 0.5]; NUM_KEYPOINTS]),
                    vertices: None,
                    mano: (i % 3 == 0).then(|| ManoLabel { global_orient: [0.0; 3], hand_pose: vec![0.1; 45], betas: vec![0.0; 10] }),
                    intrinsics: None,
                },
            })
            .collect()
    }

    fn cfg() -> LoaderConfig {
        LoaderConfig { seed: 4, batch_size: 3, crop_size: 16, rescale_factor: 2.0, augment: AugmentConfig::hamer() }
    }

    #[test]
    fn every_index_appears_once_per_epoch() {
        let idx: Vec<usize> = (0..7).map(|i| i * 10).collect();
        let seen: Vec<usize> = (0..7).flat_map(|s| batch_indices(&idx, 1, 3, s)).collect();
        let mut sorted = seen.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, idx);
        // Steps spanning an epoch boundary continue into the next permutation.
        let b = batch_indices(&idx, 3, 3, 2);
        assert_eq!(b[0], seen[6]);
        assert_eq!(b.len(), 3);
    }

    #[test]
    fn background_batches_equal_direct_ones_and_resume_is_exact() {
        let s = Arc::new(samples(10));
        let idx = Arc::new((0..10).collect::<Vec<_>>());
        let mut full = Loader::spawn(s.clone(), idx.clone(), cfg(), 0, 6, 2);
        let all: Vec<Batch> = std::iter::from_fn(|| full.next_batch()).collect();
        assert_eq!(all.len(), 6);
        let mut resumed = Loader::spawn(s.clone(), idx.clone(), cfg(), 4, 6, 2);
        assert_eq!(resumed.next_batch().as_ref(), Some(&all[4]));
        assert_eq!(all[2], make_batch(&s, &idx, &cfg(), 2));
        let b = &all[0];
        assert_eq!(b.images.len(), 3 * 3 * 16 * 16);
        assert_eq!(b.keypoints_3d.len(), 3 * 21 * 4);
        assert_eq!(b.has_mano.len(), 3);
    }

    #[test]
    fn the_shards_of_a_batch_make_the_whole_batch() {
        let s = samples(10);
        let idx: Vec<usize> = (0..10).collect();
        let cfg = LoaderConfig { batch_size: 4, ..cfg() };
        let whole = make_batch(&s, &idx, &cfg, 3);
        let parts: Vec<Batch> = (0..2).map(|rank| make_batch_shard(&s, &idx, &cfg, 3, Shard { rank, world: 2 })).collect();
        assert_eq!(parts[0].size, 2);
        assert_eq!([parts[0].images.clone(), parts[1].images.clone()].concat(), whole.images);
        assert_eq!([parts[0].keypoints_2d.clone(), parts[1].keypoints_2d.clone()].concat(), whole.keypoints_2d);
        assert_eq!([parts[0].hand_pose.clone(), parts[1].hand_pose.clone()].concat(), whole.hand_pose);
    }

    #[test]
    fn dropping_a_loader_mid_run_stops_its_thread() {
        let s = Arc::new(samples(4));
        let idx = Arc::new((0..4).collect::<Vec<_>>());
        let mut l = Loader::spawn(s, idx, cfg(), 0, 1_000_000, 1);
        assert!(l.next_batch().is_some());
        drop(l); // must return: the producer sees the closed channel
    }
}
