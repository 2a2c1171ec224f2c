//! HaMeR's evaluation files (`hamer_evaluation_data/*.npz` with an image folder), read as
//! the official `ImageDataset.__getitem__` reads them in evaluation mode.
//!
//! Keys: `imgname` (file names relative to the image folder), `center` (N x 2, pixels),
//! `scale` (N or N x k, the box size in pixels: divided by 200 on reading, as the official
//! code, a single column used for both sides), optional `right` (N; default right hands),
//! `hand_keypoints_2d` (N x 21 x 3; default zeros), `hand_keypoints_3d` (N x 21 x 4; default
//! zeros), `hand_pose` + `has_hand_pose`, `betas` + `has_betas` (defaults: zeros, not
//! labels). The crop is [`crate::hamer_tars::crop_item_sized`]'s with the box side
//! `rescale_factor · max(scale) · 200` (HaMeR's HInt subsets use 2), or, for a rescale factor
//! of −1, the larger side of the 192:256-expanded box (FreiHAND and HO3D).

use std::io::Read;
use std::path::{Path, PathBuf};

use crate::hamer_tars::{box_size, crop_item_sized, HandRecord, TarItem, NUM_KEYPOINTS};

/// Errors reading an evaluation file (each names the file and the key).
#[derive(Debug, thiserror::Error)]
pub enum EvalFileError {
    /// The file cannot be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a valid npz or an array is malformed.
    #[error("{path}: {reason}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the key.
        reason: String,
    },
    /// An image cannot be read.
    #[error("{path}: entry {index}: image {image}: {reason}")]
    Image {
        /// The npz file.
        path: PathBuf,
        /// The entry.
        index: usize,
        /// The image path.
        image: PathBuf,
        /// The cause.
        reason: String,
    },
}

/// One array of an npz: shape and values (f64), or strings.
enum Column {
    Numbers(Vec<usize>, Vec<f64>),
    Strings(Vec<String>),
}

/// An evaluation file in memory.
#[derive(Debug, Clone)]
pub struct EvalFile {
    path: PathBuf,
    images: PathBuf,
    /// Image names, relative to the image folder.
    pub imgname: Vec<String>,
    /// One record per entry, in the tar records' form (f32 as the official code casts).
    pub hands: Vec<HandRecord>,
}

fn read_columns(path: &Path) -> Result<std::collections::HashMap<String, Column>, EvalFileError> {
    let bad = |reason: String| EvalFileError::Malformed { path: path.to_path_buf(), reason };
    let bytes = std::fs::read(path).map_err(|source| EvalFileError::Io { path: path.to_path_buf(), source })?;
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(&bytes[..])).map_err(|e| bad(format!("not an npz (zip) archive: {e}")))?;
    let mut out = std::collections::HashMap::new();
    for i in 0..zip.len() {
        let mut entry = zip.by_index(i).map_err(|e| bad(format!("entry {i}: {e}")))?;
        let Some(key) = entry.name().strip_suffix(".npy").map(str::to_string) else {
            continue;
        };
        let cap = (bytes.len() as u64).saturating_mul(1032).min(entry.size());
        let mut npy = Vec::new();
        (&mut entry).take(cap).read_to_end(&mut npy).map_err(|e| bad(format!("`{key}`: {e}")))?;
        let file = npyz::NpyFile::new(&npy[..]).map_err(|e| bad(format!("`{key}`: {e}")))?;
        let shape: Vec<usize> = file.shape().iter().map(|&d| d as usize).collect();
        let count = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).ok_or_else(|| bad(format!("`{key}`: shape {shape:?} overflows")))?;
        if count > npy.len() {
            return Err(bad(format!("`{key}`: shape {shape:?} declares more values than the entry holds")));
        }
        let dtype = file.dtype();
        let column = match &dtype {
            npyz::DType::Plain(t) if t.type_char() == npyz::TypeChar::UnicodeStr || t.type_char() == npyz::TypeChar::ByteStr => {
                Column::Strings(file.into_vec::<String>().map_err(|e| bad(format!("`{key}`: {e}")))?)
            }
            npyz::DType::Plain(t) => {
                let values: Vec<f64> = match (t.type_char(), t.size_field()) {
                    (npyz::TypeChar::Float, 4) => file.into_vec::<f32>().map(|v| v.into_iter().map(f64::from).collect()),
                    (npyz::TypeChar::Float, 8) => file.into_vec::<f64>(),
                    (npyz::TypeChar::Int, 4) => file.into_vec::<i32>().map(|v| v.into_iter().map(f64::from).collect()),
                    (npyz::TypeChar::Int, 8) => file.into_vec::<i64>().map(|v| v.into_iter().map(|x| x as f64).collect()),
                    (npyz::TypeChar::Bool, _) => file.into_vec::<bool>().map(|v| v.into_iter().map(|b| f64::from(u8::from(b))).collect()),
                    _ => continue, // other dtypes (object arrays of extra info) are not read
                }
                .map_err(|e| bad(format!("`{key}`: {e}")))?;
                Column::Numbers(shape, values)
            }
            _ => continue,
        };
        out.insert(key, column);
    }
    Ok(out)
}

impl EvalFile {
    /// Reads `path` (an npz) whose images are under `images`.
    ///
    /// # Errors
    /// [`EvalFileError`] naming the file and the missing or malformed key (`imgname` and
    /// `center` are required, `scale` too).
    pub fn open(path: impl AsRef<Path>, images: impl AsRef<Path>) -> Result<EvalFile, EvalFileError> {
        let path = path.as_ref();
        let bad = |reason: String| EvalFileError::Malformed { path: path.to_path_buf(), reason };
        let cols = read_columns(path)?;
        let imgname = match cols.get("imgname") {
            Some(Column::Strings(s)) => s.clone(),
            Some(Column::Numbers(..)) => return Err(bad("`imgname` must hold strings".into())),
            None => return Err(bad("missing key `imgname`".into())),
        };
        let n = imgname.len();
        let numbers = |key: &str, per: usize, required: bool| -> Result<Option<Vec<f64>>, EvalFileError> {
            match cols.get(key) {
                Some(Column::Numbers(shape, v)) => {
                    if shape.first() != Some(&n) || v.len() != n * per {
                        return Err(bad(format!("`{key}` has shape {shape:?}, expected ({n}, {per} values each)")));
                    }
                    Ok(Some(v.clone()))
                }
                Some(Column::Strings(_)) => Err(bad(format!("`{key}` must hold numbers"))),
                None if required => Err(bad(format!("missing key `{key}`"))),
                None => Ok(None),
            }
        };
        let center = numbers("center", 2, true)?.expect("required");
        let scale_col = match cols.get("scale") {
            Some(Column::Numbers(shape, v)) if shape.first() == Some(&n) && !v.is_empty() && v.len() % n == 0 => (v.len() / n, v.clone()),
            Some(_) => return Err(bad(format!("`scale` must hold {n} rows of numbers"))),
            None => return Err(bad("missing key `scale`".into())),
        };
        let right = numbers("right", 1, false)?;
        let kp2 = numbers("hand_keypoints_2d", NUM_KEYPOINTS * 3, false)?;
        let kp3 = numbers("hand_keypoints_3d", NUM_KEYPOINTS * 4, false)?;
        let pose = numbers("hand_pose", 48, false)?;
        let has_pose = numbers("has_hand_pose", 1, false)?;
        let betas = numbers("betas", 10, false)?;
        let has_betas = numbers("has_betas", 1, false)?;
        let mut hands = Vec::with_capacity(n);
        for i in 0..n {
            let (k, cols_s) = (scale_col.0, &scale_col.1);
            // scale / 200 in float32, as the official code (a float32 array divided by 200.0).
            let s: Vec<f32> = cols_s[i * k..(i + 1) * k].iter().map(|&v| v as f32 / 200.0).collect();
            let scale = if k == 1 { [s[0], s[0]] } else { [s[0], s[1]] };
            let mut keypoints_2d = [[0f32; 3]; NUM_KEYPOINTS];
            let mut keypoints_3d = [[0f32; 4]; NUM_KEYPOINTS];
            if let Some(v) = &kp2 {
                for (j, row) in keypoints_2d.iter_mut().enumerate() {
                    for c in 0..3 {
                        row[c] = v[(i * NUM_KEYPOINTS + j) * 3 + c] as f32;
                    }
                }
            }
            if let Some(v) = &kp3 {
                for (j, row) in keypoints_3d.iter_mut().enumerate() {
                    for c in 0..4 {
                        row[c] = v[(i * NUM_KEYPOINTS + j) * 4 + c] as f32;
                    }
                }
            }
            let mut hand_pose = [0f32; 48];
            if let Some(v) = &pose {
                for (c, p) in hand_pose.iter_mut().enumerate() {
                    *p = v[i * 48 + c] as f32;
                }
            }
            let mut b = [0f32; 10];
            if let Some(v) = &betas {
                for (c, p) in b.iter_mut().enumerate() {
                    *p = v[i * 10 + c] as f32;
                }
            }
            hands.push(HandRecord {
                keypoints_2d,
                keypoints_3d,
                center: [center[2 * i] as f32, center[2 * i + 1] as f32],
                scale,
                hand_pose,
                betas: b,
                right: right.as_ref().map_or(1.0, |r| r[i]),
                has_hand_pose: if pose.is_some() { has_pose.as_ref().map_or(0.0, |h| h[i]) } else { 0.0 },
                has_betas: if betas.is_some() { has_betas.as_ref().map_or(0.0, |h| h[i]) } else { 0.0 },
                reprojection_loss: None,
                detection_npz_idx: None,
            });
        }
        Ok(EvalFile { path: path.to_path_buf(), images: images.as_ref().to_path_buf(), imgname, hands })
    }

    /// Number of entries.
    pub fn len(&self) -> usize {
        self.hands.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.hands.is_empty()
    }

    /// The npz file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The image of entry `i` (the image folder joined with its `imgname`).
    pub fn image_path(&self, i: usize) -> PathBuf {
        self.images.join(&self.imgname[i])
    }

    /// Whether entry `i` is a right hand (`right` absent counts as right, as the official code).
    pub fn is_right(&self, i: usize) -> bool {
        self.hands[i].right != 0.0
    }

    /// The unexpanded box side of entry `i` in pixels, `max(scale) · 200` in f32: what
    /// HaMeR's PCK divides `box_size` by to get the box expansion factor
    /// (`box_size / (_scale · 200).max()`), i.e. the box a PCK threshold is a fraction of.
    pub fn unexpanded_box_size(&self, i: usize) -> f32 {
        let s = self.hands[i].scale;
        (if s[0] > s[1] { s[0] } else { s[1] }) * 200.0
    }

    /// The box side of entry `i` for `rescale_factor` (see the module docs).
    pub fn box_size(&self, i: usize, rescale_factor: f32) -> f32 {
        let h = &self.hands[i];
        if rescale_factor == -1.0 {
            box_size(h)
        } else {
            let s = if h.scale[0] > h.scale[1] { h.scale[0] } else { h.scale[1] };
            rescale_factor * s * 200.0
        }
    }

    /// Entry `i` cropped as the official evaluation loader crops it. Images are decoded
    /// without EXIF rotation (`IMREAD_IGNORE_ORIENTATION`).
    ///
    /// # Errors
    /// [`EvalFileError::Image`] when the image cannot be read or the box is empty.
    pub fn item(&self, i: usize, rescale_factor: f32) -> Result<TarItem, EvalFileError> {
        let image_path = self.image_path(i);
        let fail = |reason: String| EvalFileError::Image { path: self.path.clone(), index: i, image: image_path.clone(), reason };
        let image = image::open(&image_path).map_err(|e| fail(e.to_string()))?;
        let image = crate::preprocess::to_rgb8_like_opencv(image);
        let size = self.box_size(i, rescale_factor);
        if !(size.is_finite() && size >= 1.0) {
            return Err(fail(format!("box side {size} (rescale factor {rescale_factor}) is not a usable crop")));
        }
        Ok(crop_item_sized(&self.imgname[i], &image, None, &self.hands[i], size))
    }
}
