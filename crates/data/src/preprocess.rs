//! Image loading and the hand crop that feeds the network, exactly as HaMeR's
//! demo prepares it (`hamer/datasets/vitdet_dataset.py` `ViTDetDataset` with
//! `hamer/datasets/utils.py` `expand_to_aspect_ratio`,
//! `generate_image_patch_cv2`, `gen_trans_from_patch_cv`).
//!
//! Box → crop (all arithmetic in float32 where HaMeR's numpy code is float32):
//! 1. centre = box centre; size = `rescale_factor · (w, h) / 200 · 200`;
//! 2. the size is expanded to the 192:256 (w:h) aspect ratio of the ViT input
//!    and the larger side is the square crop side `box_size`;
//! 3. left hands: the image is mirrored and the centre becomes `W − cx − 1`
//!    (OpenCV's pixel-centre convention: pixel `i` sits at coordinate `i`);
//! 4. when `box_size / 256 / 2 > 1.1` (downsampling by more than 2.2x) the
//!    image is blurred first with a Gaussian of σ = `(box_size / 512 − 1) / 2`
//!    (skimage `gaussian`: truncate 4, edge-replicating border, float output);
//! 5. an affine warp to 256x256 with bilinear sampling and a constant zero
//!    border, reproducing OpenCV's `warpAffine` (coordinates quantised to 1/32
//!    pixel, 15-bit fixed-point weights and rounding to 8 bits for an unblurred
//!    image, float weights without rounding for a blurred one);
//! 6. ImageNet normalisation in 0..255 space, float32:
//!    `(v − f32(255·mean)) / f32(255·std)`, CHW, RGB.
//!
//! Images load with the `image` crate and are converted like OpenCV's
//! `imread(..., IMREAD_COLOR)` would: grayscale is replicated to RGB, alpha is
//! dropped, 16-bit samples keep their high byte, the EXIF orientation is
//! applied.
//!
//! ```no_run
//! use data::boxes::HandBox;
//! use data::preprocess::{load_rgb, preprocess_hand, DEFAULT_RESCALE_FACTOR};
//! let image = load_rgb("hand.jpg".as_ref())?;
//! let hand = HandBox::new([80.0, 64.0, 176.0, 192.0], true)?;
//! let crop = preprocess_hand(&image, &hand, DEFAULT_RESCALE_FACTOR)?;
//! assert_eq!(crop.pixels.len(), 3 * 256 * 256);
//! // hamer::inference::crops_to_tensor(&[crop]) makes the [1, 3, 256, 256] network input.
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::path::{Path, PathBuf};

use image::{DynamicImage, ImageDecoder, ImageReader, RgbImage};

use crate::boxes::{BoxError, HandBox};

/// Side of the square network input crop (`MODEL.IMAGE_SIZE`).
pub const CROP_SIZE: usize = 256;

/// Aspect ratio `(w, h)` boxes are expanded to (`MODEL.BBOX_SHAPE`), the
/// 192x256 window the ViT sees in the middle of the crop.
pub const BBOX_SHAPE: [f32; 2] = [192.0, 256.0];

/// Box padding factor of HaMeR's demo (`--rescale_factor`, default 2.0).
pub const DEFAULT_RESCALE_FACTOR: f32 = 2.0;

/// ImageNet mean in 0..1 RGB (`MODEL.IMAGE_MEAN`).
pub const IMAGE_MEAN: [f64; 3] = [0.485, 0.456, 0.406];

/// ImageNet standard deviation in 0..1 RGB (`MODEL.IMAGE_STD`).
pub const IMAGE_STD: [f64; 3] = [0.229, 0.224, 0.225];

/// The image is blurred when half the downsampling factor exceeds this.
pub const BLUR_THRESHOLD: f32 = 1.1;

/// Crops whose side exceeds this many times the image's larger side are
/// refused: the whole image would fill fewer than 8 of the 256 crop pixels,
/// and the anti-alias blur's cost grows with the crop side.
pub const MAX_CROP_TO_IMAGE_RATIO: f32 = 32.0;

/// Gaussian kernels reach `truncate · σ` pixels (skimage / scipy default 4).
const GAUSSIAN_TRUNCATE: f64 = 4.0;

/// OpenCV `warpAffine`: coordinates carry `AB_BITS` fractional bits before
/// being cut to `INTER_BITS`, i.e. 1/32 pixel for the interpolation weights.
const AB_BITS: u32 = 10;
const INTER_BITS: u32 = 5;
const INTER_TAB_SIZE: i32 = 1 << INTER_BITS;
/// OpenCV's bilinear weights for 8-bit images are 15-bit fixed point.
const REMAP_COEF_BITS: u32 = 15;

/// Errors of image loading and cropping.
#[derive(Debug, thiserror::Error)]
pub enum PreprocessError {
    #[error("cannot open image {path}: {source}")]
    Open {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot decode image {path}: {source}")]
    Decode {
        path: PathBuf,
        source: image::ImageError,
    },
    #[error("image {path} is empty ({width}x{height})")]
    EmptyImage {
        path: PathBuf,
        width: u32,
        height: u32,
    },
    #[error("rescale factor must be a finite number > 0, found {value}")]
    RescaleFactor { value: f32 },
    #[error(transparent)]
    Box(#[from] BoxError),
    #[error("box {bbox:?} lies entirely outside the {width}x{height} image")]
    BoxOutsideImage {
        bbox: [f32; 4],
        width: u32,
        height: u32,
    },
    #[error("box {bbox:?} gives an unusable crop size {box_size}")]
    CropSize { bbox: [f32; 4], box_size: f32 },
    #[error("box {bbox:?} gives a crop side of {box_size} px, more than {limit} px (32x the image's larger side)")]
    CropTooLarge {
        bbox: [f32; 4],
        box_size: f32,
        limit: f32,
    },
    #[error("image is empty ({width}x{height})")]
    EmptyInput { width: u32, height: u32 },
}

/// Loads an image file as 8-bit RGB, converting like OpenCV's `imread`
/// (see the module docs).
///
/// # Errors
/// Each naming the file: [`PreprocessError::Open`] when it cannot be opened or
/// read, [`PreprocessError::Decode`] when it is not a decodable image, and
/// [`PreprocessError::EmptyImage`] when it has no pixels.
pub fn load_rgb(path: &Path) -> Result<RgbImage, PreprocessError> {
    let open = |source| PreprocessError::Open {
        path: path.into(),
        source,
    };
    let decode = |source| PreprocessError::Decode {
        path: path.into(),
        source,
    };
    let reader = ImageReader::open(path)
        .map_err(open)?
        .with_guessed_format()
        .map_err(open)?;
    let mut decoder = reader.into_decoder().map_err(decode)?;
    let orientation = decoder.orientation().map_err(decode)?;
    let mut image = DynamicImage::from_decoder(decoder).map_err(decode)?;
    image.apply_orientation(orientation);
    let rgb = to_rgb8_like_opencv(image);
    if rgb.width() == 0 || rgb.height() == 0 {
        return Err(PreprocessError::EmptyImage {
            path: path.into(),
            width: rgb.width(),
            height: rgb.height(),
        });
    }
    Ok(rgb)
}

/// 8-bit RGB as OpenCV's `IMREAD_COLOR` gives it: 16-bit samples keep their
/// high byte (libpng's `strip_16`, not a rounded `v / 257`), alpha is dropped
/// without compositing, gray is replicated.
pub fn to_rgb8_like_opencv(image: DynamicImage) -> RgbImage {
    let hi = |v: u16| (v >> 8) as u8;
    let (w, h) = (image.width(), image.height());
    let from_fn =
        |f: &dyn Fn(u32, u32) -> [u8; 3]| RgbImage::from_fn(w, h, |x, y| image::Rgb(f(x, y)));
    match &image {
        DynamicImage::ImageLuma16(g) => from_fn(&|x, y| [hi(g.get_pixel(x, y)[0]); 3]),
        DynamicImage::ImageLumaA16(g) => from_fn(&|x, y| [hi(g.get_pixel(x, y)[0]); 3]),
        DynamicImage::ImageRgb16(c) => from_fn(&|x, y| c.get_pixel(x, y).0.map(hi)),
        DynamicImage::ImageRgba16(c) => from_fn(&|x, y| {
            let [r, g, b, _] = c.get_pixel(x, y).0;
            [hi(r), hi(g), hi(b)]
        }),
        // 8-bit gray/alpha/RGB(A) convert exactly; float images (not produced by
        // the PNG/JPEG decoders) go through the crate's clamped rounding.
        _ => image.to_rgb8(),
    }
}

/// Where a hand's crop comes from: everything needed to build it and to map
/// the network's outputs back to the full image (HaMeR's `box_center`,
/// `box_size`, `img_size`, `right` batch entries, plus the affine warp).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CropInfo {
    /// Box centre in the original (unmirrored) image, pixels.
    pub box_center: [f32; 2],
    /// Side of the square image region mapped onto the 256x256 crop, pixels.
    pub box_size: f32,
    /// `[W, H]` of the original image.
    pub img_size: [f32; 2],
    /// Right hand; left hands are cropped from the mirrored image.
    pub right: bool,
    /// Forward affine map, rows of a 2x3 matrix: (mirrored, for left hands)
    /// image coordinates → crop coordinates, OpenCV pixel-centre convention.
    pub trans: [[f64; 3]; 2],
}

impl CropInfo {
    /// The crop of `hand` in a `width` x `height` image with HaMeR's box padding
    /// `rescale_factor`.
    ///
    /// # Errors
    /// [`PreprocessError::EmptyInput`] for a zero-size image,
    /// [`PreprocessError::RescaleFactor`] when `rescale_factor` is not finite and
    /// positive, [`PreprocessError::Box`] for an invalid box,
    /// [`PreprocessError::BoxOutsideImage`] when it lies entirely outside the
    /// image, and [`PreprocessError::CropSize`] / [`PreprocessError::CropTooLarge`]
    /// when the padded crop side is unusable or more than 32 times the image's
    /// larger side.
    pub fn new(
        hand: &HandBox,
        width: u32,
        height: u32,
        rescale_factor: f32,
    ) -> Result<Self, PreprocessError> {
        if width == 0 || height == 0 {
            return Err(PreprocessError::EmptyInput { width, height });
        }
        if !(rescale_factor.is_finite() && rescale_factor > 0.0) {
            return Err(PreprocessError::RescaleFactor {
                value: rescale_factor,
            });
        }
        // The fields are public, so re-check what `HandBox::new` guarantees.
        let hand = HandBox::new(hand.bbox, hand.right)?;
        let [x0, y0, x1, y1] = hand.bbox;
        if x1 <= 0.0 || y1 <= 0.0 || x0 >= width as f32 || y0 >= height as f32 {
            return Err(PreprocessError::BoxOutsideImage {
                bbox: hand.bbox,
                width,
                height,
            });
        }
        let center = hand.center();
        // ViTDetDataset: scale = rescale_factor * (x1 - x0, y1 - y0) / 200 (f32),
        // later multiplied back by 200; the round trip is kept for parity.
        let [bw, bh] = hand.size().map(|s| ((rescale_factor * s) / 200.0) * 200.0);
        let [ew, eh] = expand_to_aspect_ratio([bw, bh], BBOX_SHAPE);
        let box_size = if eh > ew { eh } else { ew };
        if !(box_size.is_finite() && box_size > 0.0) {
            return Err(PreprocessError::CropSize {
                bbox: hand.bbox,
                box_size,
            });
        }
        let limit = MAX_CROP_TO_IMAGE_RATIO * width.max(height) as f32;
        if box_size > limit {
            return Err(PreprocessError::CropTooLarge {
                bbox: hand.bbox,
                box_size,
                limit,
            });
        }
        // generate_image_patch_cv2 mirrors the image and the centre for left
        // hands: pixel i goes to W - 1 - i, so the centre goes to W - cx - 1.
        let cx = if hand.right {
            center[0]
        } else {
            (width as f32 - center[0]) - 1.0
        };
        let trans = patch_transform(cx, center[1], box_size, CROP_SIZE as f32);
        Ok(CropInfo {
            box_center: center,
            box_size,
            img_size: [width as f32, height as f32],
            right: hand.right,
            trans,
        })
    }

    /// Whether the crop is taken from the mirrored image (left hands).
    pub fn flipped(&self) -> bool {
        !self.right
    }

    /// σ of the anti-alias blur, `None` when the crop does not downsample by
    /// more than 2.2x (ViTDetDataset: `d = box_size / 256 / 2`, blur if
    /// `d > 1.1`, σ = `(d − 1) / 2`, in float32).
    pub fn blur_sigma(&self) -> Option<f32> {
        let d = (self.box_size / CROP_SIZE as f32) / 2.0;
        (d > BLUR_THRESHOLD).then(|| (d - 1.0) / 2.0)
    }

    /// Crop coordinates (OpenCV convention, pixel `j` at `j`) of an original
    /// image point, taking the left-hand mirror into account.
    pub fn image_to_crop(&self, p: [f64; 2]) -> [f64; 2] {
        let x = if self.right {
            p[0]
        } else {
            self.img_size[0] as f64 - 1.0 - p[0]
        };
        let t = &self.trans;
        [
            t[0][0] * x + t[0][1] * p[1] + t[0][2],
            t[1][0] * x + t[1][1] * p[1] + t[1][2],
        ]
    }

    /// Original image coordinates of a crop point (inverse of [`Self::image_to_crop`]).
    pub fn crop_to_image(&self, p: [f64; 2]) -> [f64; 2] {
        let inv = invert_affine(&self.trans);
        let x = inv[0] * p[0] + inv[1] * p[1] + inv[2];
        let y = inv[3] * p[0] + inv[4] * p[1] + inv[5];
        let x = if self.right {
            x
        } else {
            self.img_size[0] as f64 - 1.0 - x
        };
        [x, y]
    }

    /// Original image pixels of a network 2D keypoint, whose coordinates are
    /// normalised crop coordinates `x_norm = crop_px / 256 − 0.5`.
    pub fn normalized_to_image(&self, p: [f32; 2]) -> [f64; 2] {
        let s = CROP_SIZE as f64;
        self.crop_to_image([(p[0] as f64 + 0.5) * s, (p[1] as f64 + 0.5) * s])
    }
}

/// HaMeR's `expand_to_aspect_ratio`: grows the shorter side of `(w, h)` so that
/// `h / w` matches `target = (w_t, h_t)`; never shrinks. Float32 throughout,
/// as the numpy original (the comparison rounds `h_t / w_t` to f32 too).
pub fn expand_to_aspect_ratio(size: [f32; 2], target: [f32; 2]) -> [f32; 2] {
    let [w, h] = size;
    let [wt, ht] = target;
    if h / w < ht / wt {
        let grown = (w * ht) / wt;
        [w, if grown > h { grown } else { h }]
    } else {
        let grown = (h * wt) / ht;
        [if grown > w { grown } else { w }, h]
    }
}

/// `gen_trans_from_patch_cv` without rotation or augmentation scale: the affine
/// map taking the square of side `src_size` centred at `(cx, cy)` onto the
/// `dst_size` square. The three point pairs are built in float32 as HaMeR
/// does (so `cx + size/2` is rounded to f32), then solved in f64 like
/// `cv2.getAffineTransform`.
pub fn patch_transform(cx: f32, cy: f32, src_size: f32, dst_size: f32) -> [[f64; 3]; 2] {
    let half = src_size * 0.5;
    let src = [[cx, cy], [cx, cy + half], [cx + half, cy]].map(|p| p.map(f64::from));
    let dst_half = dst_size * 0.5;
    let dst = [
        [dst_half, dst_half],
        [dst_half, dst_size],
        [dst_size, dst_half],
    ]
    .map(|p| p.map(f64::from));
    // src[1] differs from src[0] in y only and src[2] in x only, so the 3x3
    // system separates into one scale and one offset per axis.
    let a = (dst[2][0] - dst[0][0]) / (src[2][0] - src[0][0]);
    let e = (dst[1][1] - dst[0][1]) / (src[1][1] - src[0][1]);
    [
        [a, 0.0, dst[0][0] - a * src[0][0]],
        [0.0, e, dst[0][1] - e * src[0][1]],
    ]
}

/// `cv2.getAffineTransform` of three float32 point pairs, with OpenCV's arithmetic: the 6x6
/// system `[x y 1 0 0 0; 0 0 0 x y 1] m = (u, v)` solved by Gaussian elimination with
/// partial pivoting (multipliers `a_ji · (1 / pivot)`, back substitution dividing by the
/// pivot), in float64. Bit for bit the matrix OpenCV returns (checked on 3000 random boxes
/// against opencv-python-headless 5.1.0), which matters where a source coordinate falls
/// exactly halfway between two float32 values.
pub fn get_affine_transform(src: [[f32; 2]; 3], dst: [[f32; 2]; 3]) -> [[f64; 3]; 2] {
    let mut a = [[0f64; 6]; 6];
    let mut b = [0f64; 6];
    for i in 0..3 {
        let (x, y) = (src[i][0] as f64, src[i][1] as f64);
        a[2 * i][..3].copy_from_slice(&[x, y, 1.0]);
        a[2 * i + 1][3..].copy_from_slice(&[x, y, 1.0]);
        b[2 * i] = dst[i][0] as f64;
        b[2 * i + 1] = dst[i][1] as f64;
    }
    for i in 0..6 {
        let mut k = i;
        for j in i + 1..6 {
            if a[j][i].abs() > a[k][i].abs() {
                k = j;
            }
        }
        a.swap(i, k);
        b.swap(i, k);
        if a[i][i] == 0.0 {
            // Degenerate points (OpenCV returns zeros).
            return [[0.0; 3]; 2];
        }
        let recip = 1.0 / a[i][i];
        for j in i + 1..6 {
            let l = a[j][i] * recip;
            for c in i + 1..6 {
                a[j][c] -= l * a[i][c];
            }
            b[j] -= l * b[i];
        }
    }
    for i in (0..6).rev() {
        let mut s = b[i];
        for c in i + 1..6 {
            s -= a[i][c] * b[c];
        }
        b[i] = s / a[i][i];
    }
    [[b[0], b[1], b[2]], [b[3], b[4], b[5]]]
}

/// `gen_trans_from_patch_cv` without rotation or augmentation scale, solved as OpenCV solves
/// it ([`get_affine_transform`]): the square of side `src_size` centred at `(cx, cy)` onto
/// the `dst_size` square, the three point pairs built in float32 as HaMeR builds them.
pub fn patch_transform_cv(cx: f32, cy: f32, src_size: f32, dst_size: f32) -> [[f64; 3]; 2] {
    let half = src_size * 0.5;
    let dh = dst_size * 0.5;
    get_affine_transform([[cx, cy], [cx, cy + half], [cx + half, cy]], [[dh, dh], [dh, dst_size], [dst_size, dh]])
}

/// The inverse of a 2x3 affine map as OpenCV's `warpAffine` computes it
/// (same operation order), flattened `[m00, m01, m02, m10, m11, m12]`.
fn invert_affine(t: &[[f64; 3]; 2]) -> [f64; 6] {
    let [[m0, m1, m2], [m3, m4, m5]] = *t;
    let d = m0 * m4 - m1 * m3;
    let d = if d != 0.0 { 1.0 / d } else { 0.0 };
    let (a11, a22) = (m4 * d, m0 * d);
    let (m1, m3) = (-m1 * d, -m3 * d);
    let b1 = -a11 * m2 - m1 * m5;
    let b2 = -m3 * m2 - a22 * m5;
    [a11, m1, b1, m3, a22, b2]
}

/// Source position of one crop pixel: integer top-left neighbour and the
/// 1/32-pixel fractions OpenCV interpolates with.
#[derive(Debug, Clone, Copy)]
struct Tap {
    sx: i32,
    sy: i32,
    fx: i32,
    fy: i32,
}

/// OpenCV `warpAffine` (INTER_LINEAR) source coordinates of every crop pixel,
/// row-major: `X = (round(m1·y + m2)·2^10 + 16 + round(m0·x·2^10)) >> 5`,
/// integer part `X >> 5`, fraction `X & 31` (round = round half to even,
/// like `cvRound`).
fn warp_taps(inv: &[f64; 6], size: usize) -> Vec<Tap> {
    let ab_scale = (1u32 << AB_BITS) as f64;
    let round_delta = (1i32 << AB_BITS) / INTER_TAB_SIZE / 2;
    let fix = |v: f64| (v * ab_scale).round_ties_even() as i32;
    let adelta: Vec<i32> = (0..size).map(|x| fix(inv[0] * x as f64)).collect();
    let bdelta: Vec<i32> = (0..size).map(|x| fix(inv[3] * x as f64)).collect();
    let mut taps = Vec::with_capacity(size * size);
    for y in 0..size {
        let x0 = fix(inv[1] * y as f64 + inv[2]).saturating_add(round_delta);
        let y0 = fix(inv[4] * y as f64 + inv[5]).saturating_add(round_delta);
        for x in 0..size {
            let xs = x0.saturating_add(adelta[x]) >> (AB_BITS - INTER_BITS);
            let ys = y0.saturating_add(bdelta[x]) >> (AB_BITS - INTER_BITS);
            taps.push(Tap {
                sx: xs >> INTER_BITS,
                sy: ys >> INTER_BITS,
                fx: xs & (INTER_TAB_SIZE - 1),
                fy: ys & (INTER_TAB_SIZE - 1),
            });
        }
    }
    taps
}

/// The four bilinear weights of a tap in units of 1/1024 (top-left, top-right,
/// bottom-left, bottom-right), exact products of the 1/32 fractions.
fn tap_weights(t: &Tap) -> [i32; 4] {
    let (fx, fy) = (t.fx, t.fy);
    let (gx, gy) = (INTER_TAB_SIZE - fx, INTER_TAB_SIZE - fy);
    [gx * gy, fx * gy, gx * fy, fx * fy]
}

/// Whether all four neighbours of a tap are outside a `w` x `h` image, in
/// which case OpenCV writes the border value without interpolating.
fn fully_outside(t: &Tap, w: i32, h: i32) -> bool {
    t.sx >= w || t.sx + 1 < 0 || t.sy >= h || t.sy + 1 < 0
}

/// OpenCV's `warpAffine` (INTER_LINEAR, constant zero border) of an 8-bit image of
/// `channels` interleaved channels onto the 256x256 crop of the forward map `trans`, the
/// source mirrored horizontally first when `flip` (as `generate_image_patch_cv2` does for
/// left hands): 15-bit fixed-point weights on 1/32-pixel fractions, rounded to 8 bits, bit
/// for bit. Returns the HWC crop.
///
/// # Panics
/// If `src` is not `width · height · channels` bytes long.
#[track_caller]
pub fn warp_u8(src: &[u8], width: u32, height: u32, channels: usize, flip: bool, trans: &[[f64; 3]; 2]) -> Vec<u8> {
    assert_eq!(src.len(), width as usize * height as usize * channels, "warp_u8: image size mismatch");
    let (w, h) = (width as i32, height as i32);
    let taps = warp_taps(&invert_affine(trans), CROP_SIZE);
    let at = |x: i32, y: i32, c: usize| -> u8 {
        let x = if flip { w - 1 - x } else { x };
        src[(y as usize * w as usize + x as usize) * channels + c]
    };
    let inside = |x: i32, y: i32| x >= 0 && x < w && y >= 0 && y < h;
    let mut out = vec![0u8; CROP_SIZE * CROP_SIZE * channels];
    // 15-bit weights (1/1024 units x 32), round to nearest.
    let half = 1i32 << (REMAP_COEF_BITS - 1);
    for (i, t) in taps.iter().enumerate() {
        if fully_outside(t, w, h) {
            continue;
        }
        let wts = tap_weights(t).map(|v| v * 32);
        let pts = [(t.sx, t.sy), (t.sx + 1, t.sy), (t.sx, t.sy + 1), (t.sx + 1, t.sy + 1)];
        for c in 0..channels {
            let mut acc = 0i32;
            for (k, &(x, y)) in pts.iter().enumerate() {
                if inside(x, y) {
                    acc += wts[k] * at(x, y, c) as i32;
                }
            }
            out[i * channels + c] = ((acc + half) >> REMAP_COEF_BITS).clamp(0, 255) as u8;
        }
    }
    out
}

/// OpenCV's `warpAffine` (INTER_LINEAR, constant zero border) of an 8-bit image as recent
/// OpenCV releases compute it (checked against opencv-python-headless 5.1.0): each source
/// coordinate in float64 (`M0·x + (M1·y + M2)`) rounded to float32, its fractional part
/// unquantised, the two bilinear passes in float32, rounded half to even and saturated. Up
/// to OpenCV 4.10 the same call quantises coordinates to 1/32 pixel and uses 15-bit
/// fixed-point weights ([`warp_u8`]); the two differ by a level or two on about a tenth of
/// the pixels. Arguments as [`warp_u8`].
///
/// # Panics
/// If `src` is not `width · height · channels` bytes long.
#[track_caller]
pub fn warp_u8_float(src: &[u8], width: u32, height: u32, channels: usize, flip: bool, trans: &[[f64; 3]; 2]) -> Vec<u8> {
    assert_eq!(src.len(), width as usize * height as usize * channels, "warp_u8_float: image size mismatch");
    match channels {
        1 => warp_float_n::<1>(src, width, height, flip, trans),
        3 => warp_float_n::<3>(src, width, height, flip, trans),
        4 => warp_float_n::<4>(src, width, height, flip, trans),
        _ => warp_float_any(src, width, height, channels, flip, trans),
    }
}

/// [`warp_u8_float`] for `C` channels known at compile time.
fn warp_float_n<const C: usize>(src: &[u8], width: u32, height: u32, flip: bool, trans: &[[f64; 3]; 2]) -> Vec<u8> {
    let (w, h) = (width as i32, height as i32);
    let m = invert_affine(trans);
    let stride = width as usize * C;
    let mut out = vec![0u8; CROP_SIZE * CROP_SIZE * C];
    for y in 0..CROP_SIZE {
        let (mx, my) = (y as f64 * m[1] + m[2], y as f64 * m[4] + m[5]);
        for x in 0..CROP_SIZE {
            let sx = (m[0] * x as f64 + mx) as f32;
            let sy = (m[3] * x as f64 + my) as f32;
            // floor(s) < -1 exactly when s < -1, and floor(s) >= w when s >= w; NaN fails both.
            if !(sx >= -1.0 && sx < w as f32 && sy >= -1.0 && sy < h as f32) {
                continue;
            }
            let (ix, iy) = (floor_i32(sx), floor_i32(sy));
            let (fx, fy) = (sx - ix as f32, sy - iy as f32);
            let o = (y * CROP_SIZE + x) * C;
            let mut p = [[0f32; C]; 4];
            if ix >= 0 && ix + 1 < w && iy >= 0 && iy + 1 < h {
                // All four neighbours inside: two adjacent pixels of two rows (mirrored: the
                // right neighbour sits one pixel to the left in memory).
                let (left, right) = if flip { ((w - 1 - ix) as usize - 1, (w - 1 - ix) as usize) } else { (ix as usize, ix as usize + 1) };
                let (x0, x1) = if flip { (right, left) } else { (left, right) };
                let r0 = iy as usize * stride;
                for c in 0..C {
                    p[0][c] = src[r0 + x0 * C + c] as f32;
                    p[1][c] = src[r0 + x1 * C + c] as f32;
                    p[2][c] = src[r0 + stride + x0 * C + c] as f32;
                    p[3][c] = src[r0 + stride + x1 * C + c] as f32;
                }
            } else {
                for (k, (dx, dy)) in [(0, 0), (1, 0), (0, 1), (1, 1)].into_iter().enumerate() {
                    let (xx, yy) = (ix + dx, iy + dy);
                    if xx >= 0 && xx < w && yy >= 0 && yy < h {
                        let xs = if flip { w - 1 - xx } else { xx } as usize;
                        for c in 0..C {
                            p[k][c] = src[yy as usize * stride + xs * C + c] as f32;
                        }
                    }
                }
            }
            for c in 0..C {
                let v0 = p[0][c] + fx * (p[1][c] - p[0][c]);
                let v1 = p[2][c] + fx * (p[3][c] - p[2][c]);
                out[o + c] = round_u8(v0 + fy * (v1 - v0));
            }
        }
    }
    out
}

/// [`warp_u8_float`] for any channel count (the slow general case).
fn warp_float_any(src: &[u8], width: u32, height: u32, channels: usize, flip: bool, trans: &[[f64; 3]; 2]) -> Vec<u8> {
    let mut out = vec![0u8; CROP_SIZE * CROP_SIZE * channels];
    let mut plane = vec![0u8; width as usize * height as usize];
    for c in 0..channels {
        for (d, s) in plane.iter_mut().zip(src.iter().skip(c).step_by(channels)) {
            *d = *s;
        }
        for (i, v) in warp_float_n::<1>(&plane, width, height, flip, trans).into_iter().enumerate() {
            out[i * channels + c] = v;
        }
    }
    out
}

/// `floor` of a float in `[-1, 2^31)` as an integer, without the libm call `f32::floor`
/// compiles to on baseline x86-64 (no SSE4.1 rounding instructions).
#[inline]
fn floor_i32(v: f32) -> i32 {
    let t = v as i32;
    if (t as f32) > v {
        t - 1
    } else {
        t
    }
}

/// `saturate_cast<uchar>` of a float: round half to even, clamp to 0..=255. Adding and
/// subtracting 2^23 rounds a float in [0, 2^23) to an integer in the current (nearest-even)
/// mode, without the libm call `round_ties_even` compiles to on baseline x86-64.
#[inline]
fn round_u8(v: f32) -> u8 {
    const MAGIC: f32 = 8_388_608.0;
    let v = v.clamp(0.0, 255.0);
    ((v + MAGIC) - MAGIC) as u8
}

/// The HWC RGB crop in 0..255 units (integers for an unblurred image), before
/// normalisation: the mirror, anti-alias blur and warp of the module docs.
pub fn crop_patch(image: &RgbImage, info: &CropInfo) -> Vec<f32> {
    let src = image.as_raw();
    let flip = info.flipped();
    let Some(sigma) = info.blur_sigma() else {
        return warp_u8(src, image.width(), image.height(), 3, flip, &info.trans).into_iter().map(f32::from).collect();
    };
    let (w, h) = (image.width() as i32, image.height() as i32);
    let taps = warp_taps(&invert_affine(&info.trans), CROP_SIZE);
    // Source sample (x, y) of the possibly mirrored image, channel c.
    let at = |x: i32, y: i32, c: usize| -> u8 {
        let x = if flip { w - 1 - x } else { x };
        src[(y as usize * w as usize + x as usize) * 3 + c]
    };
    let inside = |x: i32, y: i32| x >= 0 && x < w && y >= 0 && y < h;
    let mut out = vec![0f32; CROP_SIZE * CROP_SIZE * 3];
    // Float path: the blurred image is needed only at the pixels the
    // taps read, which lie on the grid of the rows and columns they
    // touch (a handful per crop pixel when downsampling). Blurring
    // just those is identical to blurring the whole image, as the
    // blur clamps at the image's edges, not the grid's.
    let live = || taps.iter().filter(|t| !fully_outside(t, w, h));
    let ys = touched(live().flat_map(|t| [t.sy, t.sy + 1]), h);
    let xs = touched(live().flat_map(|t| [t.sx, t.sx + 1]), w);
    if ys.is_empty() || xs.is_empty() {
        return out;
    }
    let src_f64 = |x: i32, y: i32, c: usize| at(x, y, c) as f64;
    let grid = BlurGrid::new(src_f64, w, h, ys, xs, sigma as f64);
    let wt = |t: &Tap| tap_weights(t).map(|v| v as f32 / 1024.0).map(f64::from);
    for (i, t) in live_indexed(&taps, w, h) {
        let wts = wt(t);
        let pts = [
            (t.sx, t.sy),
            (t.sx + 1, t.sy),
            (t.sx, t.sy + 1),
            (t.sx + 1, t.sy + 1),
        ];
        for c in 0..3 {
            let mut acc = 0f64;
            for (k, &(x, y)) in pts.iter().enumerate() {
                let v = if inside(x, y) { grid.get(x, y, c) } else { 0.0 };
                acc += v * wts[k];
            }
            out[i * 3 + c] = acc as f32;
        }
    }
    out
}

/// The normalised 1D Gaussian of scipy's `gaussian_filter1d`: radius
/// `⌊truncate·σ + 0.5⌋`, weights `exp(−x² / 2σ²)` divided by their sum.
pub fn gaussian_kernel(sigma: f64) -> Vec<f64> {
    let radius = (GAUSSIAN_TRUNCATE * sigma + 0.5) as i64;
    let s2 = sigma * sigma;
    let phi: Vec<f64> = (-radius..=radius)
        .map(|x| (-0.5 / s2 * (x * x) as f64).exp())
        .collect();
    let sum: f64 = phi.iter().sum();
    phi.into_iter().map(|p| p / sum).collect()
}

/// Crop taps that read at least one image pixel, with their crop pixel index.
fn live_indexed(taps: &[Tap], w: i32, h: i32) -> impl Iterator<Item = (usize, &Tap)> {
    taps.iter()
        .enumerate()
        .filter(move |(_, t)| !fully_outside(t, w, h))
}

/// Sorted distinct coordinates in `[0, len)`.
fn touched(coords: impl Iterator<Item = i32>, len: i32) -> Vec<i32> {
    let mut seen = vec![false; len as usize];
    for v in coords.filter(|v| (0..len).contains(v)) {
        seen[v as usize] = true;
    }
    (0..len).filter(|&v| seen[v as usize]).collect()
}

/// skimage `gaussian(img, sigma, channel_axis=2, preserve_range=True)` of a
/// `w` x `h` 3-channel image, evaluated on the grid `ys` x `xs` only:
/// separable, rows (y) first, then columns, `mode='nearest'` (edges
/// replicated), f64, with scipy's symmetric summation order (centre tap, then
/// mirrored pairs from the outside in).
struct BlurGrid {
    /// Grid column of image column x, `usize::MAX` when not on the grid.
    col: Vec<usize>,
    row: Vec<usize>,
    ncols: usize,
    /// HWC values on the grid.
    values: Vec<f64>,
}

impl BlurGrid {
    fn new(
        src: impl Fn(i32, i32, usize) -> f64,
        w: i32,
        h: i32,
        ys: Vec<i32>,
        xs: Vec<i32>,
        sigma: f64,
    ) -> Self {
        let k = gaussian_kernel(sigma);
        let r = (k.len() / 2) as i32;
        // Columns the horizontal pass reads: every clamped x ± d of the grid.
        let vcols = touched(
            xs.iter()
                .flat_map(|&x| (x - r..=x + r).map(|v| v.clamp(0, w - 1))),
            w,
        );
        let mut vcol = vec![usize::MAX; w as usize];
        for (i, &x) in vcols.iter().enumerate() {
            vcol[x as usize] = i;
        }
        // 1. Vertical pass at the grid rows, over those columns.
        let mut tmp = vec![0f64; ys.len() * vcols.len() * 3];
        for (j, &y) in ys.iter().enumerate() {
            for (i, &x) in vcols.iter().enumerate() {
                for c in 0..3 {
                    let mut acc = src(x, y, c) * k[r as usize];
                    for d in (1..=r).rev() {
                        let up = src(x, (y - d).clamp(0, h - 1), c);
                        let down = src(x, (y + d).clamp(0, h - 1), c);
                        acc += (up + down) * k[(r + d) as usize];
                    }
                    tmp[(j * vcols.len() + i) * 3 + c] = acc;
                }
            }
        }
        // 2. Horizontal pass at the grid columns.
        let nv = vcols.len();
        let mut values = vec![0f64; ys.len() * xs.len() * 3];
        for j in 0..ys.len() {
            let row = &tmp[j * nv * 3..(j + 1) * nv * 3];
            let at = |x: i32, c: usize| row[vcol[x.clamp(0, w - 1) as usize] * 3 + c];
            for (i, &x) in xs.iter().enumerate() {
                for c in 0..3 {
                    let mut acc = at(x, c) * k[r as usize];
                    for d in (1..=r).rev() {
                        acc += (at(x - d, c) + at(x + d, c)) * k[(r + d) as usize];
                    }
                    values[(j * xs.len() + i) * 3 + c] = acc;
                }
            }
        }
        let mut col = vec![usize::MAX; w as usize];
        for (i, &x) in xs.iter().enumerate() {
            col[x as usize] = i;
        }
        let mut row = vec![usize::MAX; h as usize];
        for (j, &y) in ys.iter().enumerate() {
            row[y as usize] = j;
        }
        BlurGrid {
            col,
            row,
            ncols: xs.len(),
            values,
        }
    }

    /// Blurred value at an image pixel of the grid.
    fn get(&self, x: i32, y: i32, c: usize) -> f64 {
        self.values[(self.row[y as usize] * self.ncols + self.col[x as usize]) * 3 + c]
    }
}

/// Per-channel normalisation constants in 0..255 space, float32:
/// `(f32(255·mean), f32(255·std))`.
pub fn pixel_mean_std() -> ([f32; 3], [f32; 3]) {
    (
        IMAGE_MEAN.map(|m| (255.0 * m) as f32),
        IMAGE_STD.map(|s| (255.0 * s) as f32),
    )
}

/// HWC RGB patch (0..255) → normalised CHW network input,
/// `(v − mean[c]) / std[c]` in float32.
///
/// # Panics
/// If `patch_hwc` is not `256 · 256 · 3` long.
#[track_caller]
pub fn normalize_patch(patch_hwc: &[f32]) -> Vec<f32> {
    let n = CROP_SIZE * CROP_SIZE;
    assert_eq!(patch_hwc.len(), n * 3, "patch must be 256x256x3 (HWC)");
    let (mean, std) = pixel_mean_std();
    let mut chw = vec![0f32; n * 3];
    for c in 0..3 {
        for p in 0..n {
            chw[c * n + p] = (patch_hwc[p * 3 + c] - mean[c]) / std[c];
        }
    }
    chw
}

/// One hand ready for the network.
#[derive(Debug, Clone, PartialEq)]
pub struct HandCrop {
    /// Normalised input, CHW `[3, 256, 256]`, RGB.
    pub pixels: Vec<f32>,
    /// Where it came from (box centre and size, image size, side, warp).
    pub info: CropInfo,
}

impl HandCrop {
    /// Shape of [`HandCrop::pixels`].
    pub const SHAPE: [usize; 3] = [3, CROP_SIZE, CROP_SIZE];
}

/// Crops and normalises one hand (see the module docs).
///
/// # Errors
/// As [`CropInfo::new`].
pub fn preprocess_hand(
    image: &RgbImage,
    hand: &HandBox,
    rescale_factor: f32,
) -> Result<HandCrop, PreprocessError> {
    let info = CropInfo::new(hand, image.width(), image.height(), rescale_factor)?;
    Ok(HandCrop {
        pixels: normalize_patch(&crop_patch(image, &info)),
        info,
    })
}

/// Crops every hand of one image, in order.
///
/// # Errors
/// The first error of [`preprocess_hand`], in the order of `hands`.
pub fn preprocess_hands(
    image: &RgbImage,
    hands: &[HandBox],
    rescale_factor: f32,
) -> Result<Vec<HandCrop>, PreprocessError> {
    hands
        .iter()
        .map(|h| preprocess_hand(image, h, rescale_factor))
        .collect()
}

#[cfg(test)]
mod warp_tests {
    use super::*;

    /// The interleaved warps equal warping each channel on its own, mirrored or not, with
    /// the box partly outside the image (border taps) and inside it.
    #[test]
    fn float_warp_channels_are_independent() {
        let (w, h) = (37u32, 23u32);
        for ch in [1usize, 2, 3, 4, 5] {
            let src: Vec<u8> = (0..w as usize * h as usize * ch).map(|i| ((i * 7919) % 251) as u8).collect();
            for (flip, trans) in [(false, patch_transform_cv(18.3, 11.7, 30.0, 256.0)), (true, patch_transform_cv(2.0, 20.5, 41.0, 256.0))] {
                let all = warp_u8_float(&src, w, h, ch, flip, &trans);
                for c in 0..ch {
                    let plane: Vec<u8> = src.iter().skip(c).step_by(ch).copied().collect();
                    let one = warp_u8_float(&plane, w, h, 1, flip, &trans);
                    let got: Vec<u8> = all.iter().skip(c).step_by(ch).copied().collect();
                    assert_eq!(got, one, "{ch} channels, channel {c}, flip {flip}");
                }
                assert!(all.iter().any(|&v| v != 0) && all.contains(&0), "the crop has image and border");
            }
        }
    }
}
