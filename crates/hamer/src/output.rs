//! The documents and pictures `hamer reconstruct` writes, owned by the library so that every
//! program (and every reader of the files) shares one definition: the per-hand JSON
//! [`HandOutput`], the run's [`RunSummary`], and the hand's mesh and camera for the renders
//! ([`HandReconstruction::camera_mesh`], [`HandReconstruction::render_camera`], drawn with
//! [`render::figure_views`]).
//!
//! The hand document follows what HaMeR's `demo.py` computes per hand (`pred_cam`,
//! `pred_cam_t_full`, the MANO parameters, vertices and keypoints, `scaled_focal_length`), in
//! the conventions of this workspace:
//! * 3D: metres, OpenCV camera frame (x right, y down, z forward);
//! * 2D: image pixels, x right, y down (each field says which pixel convention it uses);
//! * rotations: row-major 3x3 matrices `[[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]]`,
//!   also as axis-angle vectors (radians, the angle is the vector's length);
//! * MANO parameters are those of the right-hand model, as predicted: a left hand is the
//!   x-mirror of that right hand (the vertices and keypoints are already mirrored back).
//!
//! Numbers are written as the f32 (or f64) values they are, in the shortest form that reads
//! back to the same value. Every document carries [`SCHEMA_VERSION`]; a reader that meets
//! another version refuses it ([`OutputError::Version`]) rather than guessing.
//!
//! ```
//! let text = r#"{"schema_version": 1, "image": "a.png", "hand_index": 0, "right": true,
//!   "bbox": [0, 0, 10, 10],
//!   "crop": {"box_center": [5, 5], "box_size": 26.7, "rescale_factor": 2, "image_size": [10, 10]},
//!   "mano": {"frame": "right", "global_orient": [[1,0,0],[0,1,0],[0,0,1]], "hand_pose": [],
//!            "global_orient_axis_angle": [0, 0, 0], "hand_pose_axis_angle": [], "betas": []},
//!   "pred_cam": [0.9, 0, 0], "cam_t_crop": [0, 0, 43.4],
//!   "camera": {"cam_t_full": [0, 0, 43.4], "focal_length": 195.3, "principal_point": [5, 5],
//!              "crop_focal_length": 5000, "crop_size": 256},
//!   "intrinsics_camera": null, "units": "metres", "keypoints_3d": [], "keypoints_2d": [],
//!   "keypoints_2d_network": [], "vertices": []}"#;
//! let hand = hamer::output::HandOutput::from_json(text, "a_0.json")?;
//! assert_eq!((hand.schema_version, hand.method.as_str(), hand.camera.focal_length), (1, "network", 195.3));
//! let newer = text.replace(r#""schema_version": 1"#, r#""schema_version": 3"#);
//! assert!(hamer::output::HandOutput::from_json(&newer, "a_0.json").is_err());
//! # Ok::<(), hamer::output::OutputError>(())
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::inference::HandReconstruction;
use crate::model::Config;

/// Version of the documents of this module; raised whenever a field changes meaning, type
/// or name, or goes away (adding a field keeps it). Version 2 added `method` and `fit` (the
/// checkpoint-free landmark fit) and made the run's `checkpoint` and `config` optional; a
/// version-1 document reads as a version-2 one of method `network`.
pub const SCHEMA_VERSION: u32 = 2;

/// The oldest version [`HandOutput::from_json`] and [`RunSummary::from_json`] read.
pub const OLDEST_READABLE_VERSION: u32 = 1;

/// [`HandOutput::method`] of a hand reconstructed by the network.
pub const METHOD_NETWORK: &str = "network";
/// [`HandOutput::method`] of a hand fitted to a detector's landmarks ([`crate::landmark_fit`]).
pub const METHOD_FIT: &str = "fit";

/// What [`HandOutput::units`] says, for a reader who has only the file.
pub const UNITS: &str = "metres in the camera frame (x right, y down, z forward); keypoints_2d in image pixels";

/// What [`ManoOutput::frame`] says.
pub const MANO_FRAME: &str = "right-hand MANO model (a left hand is the x-mirror of this right hand)";

/// Errors of reading a document of this module.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} is not a reconstruct output: {source}")]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("{path} has schema_version {found}; this program reads versions {oldest} to {newest}")]
    Version { path: PathBuf, found: u32, oldest: u32, newest: u32 },
}

/// One hand of one image: `<stem>_<k>.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandOutput {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// The input image's path, as given on the command line.
    pub image: String,
    /// Index `k` of the hand among the image's boxes (the `<k>` of the file names).
    pub hand_index: usize,
    /// `true` for a right hand; left hands were reconstructed as right hands from the
    /// mirrored image and mirrored back.
    pub right: bool,
    /// How the hand was reconstructed: [`METHOD_NETWORK`] (HaMeR's network) or [`METHOD_FIT`]
    /// (the hand model fitted to a detector's landmarks, no network).
    #[serde(default = "method_network")]
    pub method: String,
    /// For [`METHOD_FIT`], how well the fit went; `null` for the network.
    #[serde(default)]
    pub fit: Option<crate::landmark_fit::FitReport>,
    /// The hand's box `[x0, y0, x1, y1]` in image pixels, as given (boxes file, keypoint
    /// extent, or `[0, 0, W, H]` for a whole image).
    pub bbox: [f32; 4],
    /// Where the network's 256x256 crop came from.
    pub crop: CropOutput,
    /// The MANO parameters the network predicted, or the fit found.
    pub mano: ManoOutput,
    /// The network's weak-perspective crop camera `(s, tx, ty)` (scale relative to the crop,
    /// translation in MANO units; right-hand frame, as predicted); for [`METHOD_FIT`] the crop
    /// camera that gives the fitted `cam_t_full`.
    pub pred_cam: [f32; 3],
    /// Translation of the (right-hand, as predicted) mesh for the crop camera: `(tx, ty,
    /// 2·f/(256·s))` with f = [`CameraOutput::crop_focal_length`], metres.
    pub cam_t_crop: [f32; 3],
    /// The full-image camera of HaMeR's demo: the hand's translation, focal length and
    /// principal point.
    pub camera: CameraOutput,
    /// The translation solved for the intrinsics given with `--intrinsics`; `null` without.
    pub intrinsics_camera: Option<IntrinsicsOutput>,
    /// [`UNITS`]: a reminder of the conventions for a reader who has only the file.
    pub units: String,
    /// 21 keypoints in OpenPose order, metres, camera orientation, WITHOUT the translation
    /// (add [`CameraOutput::cam_t_full`] to place them), on the hand's own side.
    pub keypoints_3d: Vec<[f32; 3]>,
    /// `keypoints_3d + cam_t_full` projected with the full-image camera, image pixels
    /// (`u = f·X/Z + cx`, `v = f·Y/Z + cy`; the pixel `(i, j)` covers `[i, i+1) x [j, j+1)`,
    /// the convention the overlay picture is drawn in).
    pub keypoints_2d: Vec<[f32; 2]>,
    /// The network's own 2D keypoints (crop camera) mapped back through the crop warp, image
    /// pixels in OpenCV's pixel-index convention (pixel `i`'s centre at coordinate `i`), as
    /// HaMeR's crop uses; for [`METHOD_FIT`] the detector's landmarks the fit aimed at, in
    /// the same convention.
    pub keypoints_2d_network: Vec<[f32; 2]>,
    /// The 778 MANO vertices, metres, camera orientation, WITHOUT the translation (add
    /// [`CameraOutput::cam_t_full`]), on the hand's own side; faces are MANO's (mirrored,
    /// i.e. re-wound, for left hands).
    pub vertices: Vec<[f32; 3]>,
}

/// Where the crop came from ([`data::preprocess::CropInfo`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CropOutput {
    /// Box centre in the original (unmirrored) image, pixels.
    pub box_center: [f32; 2],
    /// Side of the square image region mapped onto the crop, pixels (the box padded by
    /// `rescale_factor` and expanded to the ViT's 192:256 aspect ratio).
    pub box_size: f32,
    /// The box padding factor of the run (`--rescale-factor`; HaMeR's demo: 2.0).
    pub rescale_factor: f32,
    /// `[W, H]` of the input image, pixels.
    pub image_size: [f32; 2],
}

/// The MANO parameters (right-hand model, see [`MANO_FRAME`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ManoOutput {
    /// [`MANO_FRAME`].
    pub frame: String,
    /// Root rotation, row-major 3x3 matrix.
    pub global_orient: [[f32; 3]; 3],
    /// The 15 joint rotations relative to their parents (MANO joint order 1..15), row-major
    /// 3x3 matrices.
    pub hand_pose: Vec<[[f32; 3]; 3]>,
    /// `global_orient` as an axis-angle vector, radians.
    pub global_orient_axis_angle: [f64; 3],
    /// `hand_pose` as axis-angle vectors, radians.
    pub hand_pose_axis_angle: Vec<[f64; 3]>,
    /// The 10 shape coefficients.
    pub betas: Vec<f32>,
}

/// The full-image camera (HaMeR's `cam_crop_to_full` with the demo's focal length).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraOutput {
    /// Translation of the hand (on its own side) in the full-image camera, metres.
    pub cam_t_full: [f32; 3],
    /// Focal length in pixels, `5000/256 · max(W, H)` (the demo's `scaled_focal_length`).
    pub focal_length: f32,
    /// Principal point, the image centre `(W/2, H/2)`, pixels.
    pub principal_point: [f32; 2],
    /// Focal length of the crop camera the network predicts for, pixels (5000).
    pub crop_focal_length: f32,
    /// Side of the crop that focal length refers to, pixels (256).
    pub crop_size: f32,
}

/// The user's intrinsics with the translation solved for them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IntrinsicsOutput {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// The solve's result, or why it failed.
    #[serde(flatten)]
    pub fit: IntrinsicsFit,
}

/// The outcome of the translation solve ([`data::camera::fit_hand_translation`]); its fields
/// sit beside the intrinsics in the document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum IntrinsicsFit {
    Solved {
        /// Translation of the hand (on its own side) that projects its keypoints onto the
        /// network's 2D keypoints under these intrinsics, metres.
        cam_t: [f64; 3],
        /// The closed-form linear estimate the Gauss–Newton solve started from, metres.
        linear_cam_t: [f64; 3],
        /// Root-mean-square reprojection error at `cam_t`, pixels.
        rms_px: f64,
        /// Gauss–Newton steps taken.
        iterations: usize,
    },
    Failed {
        /// The solver's message (e.g. for a degenerate prediction).
        error: String,
    },
}

/// The run: `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// [`METHOD_NETWORK`] or [`METHOD_FIT`], for every hand of the run.
    #[serde(default = "method_network")]
    pub method: String,
    /// Where the hands came from: `detector` (MediaPipe Hands), `boxes` (a boxes file),
    /// `keypoints` (a keypoint file) or `whole_image`.
    #[serde(default)]
    pub hands_from: String,
    /// The checkpoint's path, as given; `null` for [`METHOD_FIT`].
    pub checkpoint: Option<String>,
    /// The model config the checkpoint was built with; `null` for [`METHOD_FIT`].
    pub config: Option<Config>,
    /// The MANO model: a file path as given, or `builtin`.
    pub mano: String,
    /// The device, as given (`cpu`, `cuda`, `cuda:N`).
    pub device: String,
    /// Box padding factor.
    pub rescale_factor: f32,
    /// Hands per network batch (unused by [`METHOD_FIT`]).
    pub batch_size: usize,
    /// `--intrinsics` as `[fx, fy, cx, cy]`, pixels; `null` without.
    pub intrinsics: Option<[f64; 4]>,
    /// Number of input images.
    pub num_images: usize,
    /// Number of hands reconstructed, over all images.
    pub num_hands: usize,
    /// Wall-clock time of the run up to writing, seconds.
    pub seconds: f64,
    /// One entry per input image, in input order.
    pub images: Vec<ImageSummary>,
}

/// One input image of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageSummary {
    /// The image's path, as given.
    pub image: String,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Its hands, in box order.
    pub hands: Vec<HandSummary>,
    /// Files of the whole image (`<stem>_all.png` with `--full-frame`), names in the output
    /// folder.
    pub files: Vec<String>,
}

/// One hand of an image in the run summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandSummary {
    /// The hand's index `k` in its image.
    pub index: usize,
    /// Right hand.
    pub right: bool,
    /// Its box `[x0, y0, x1, y1]`, image pixels.
    pub bbox: [f32; 4],
    /// Its files (`<stem>_<k>.json` first), names in the output folder.
    pub files: Vec<String>,
}

impl HandOutput {
    /// The document of hand `hand_index` of `image`, boxed by `bbox` and cropped with
    /// `rescale_factor`.
    pub fn new(image: &Path, hand_index: usize, bbox: [f32; 4], hand: &HandReconstruction, rescale_factor: f32) -> Self {
        let cam = &hand.camera;
        let intrinsics_camera = hand.intrinsics_camera.as_ref().map(|ic| {
            let k = ic.intrinsics;
            let fit = match &ic.fit {
                Ok(fit) => IntrinsicsFit::Solved {
                    cam_t: fit.t,
                    linear_cam_t: fit.linear_t,
                    rms_px: fit.rms_px,
                    iterations: fit.iterations,
                },
                Err(error) => IntrinsicsFit::Failed { error: error.clone() },
            };
            IntrinsicsOutput { fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy, fit }
        });
        HandOutput {
            schema_version: SCHEMA_VERSION,
            image: image.display().to_string(),
            hand_index,
            right: hand.crop.right,
            method: if hand.fit.is_some() { METHOD_FIT } else { METHOD_NETWORK }.into(),
            fit: hand.fit,
            bbox,
            crop: CropOutput {
                box_center: hand.crop.box_center,
                box_size: hand.crop.box_size,
                rescale_factor,
                image_size: hand.crop.img_size,
            },
            mano: ManoOutput {
                frame: MANO_FRAME.into(),
                global_orient: hand.global_orient,
                hand_pose: hand.hand_pose.clone(),
                global_orient_axis_angle: axis_angle(&hand.global_orient),
                hand_pose_axis_angle: hand.hand_pose.iter().map(axis_angle).collect(),
                betas: hand.betas.clone(),
            },
            pred_cam: hand.pred_cam,
            cam_t_crop: hand.cam_t_crop,
            camera: CameraOutput {
                cam_t_full: cam.cam_t,
                focal_length: cam.focal,
                principal_point: cam.principal,
                crop_focal_length: data::camera::FOCAL_LENGTH,
                crop_size: data::camera::CROP_SIZE,
            },
            intrinsics_camera,
            units: UNITS.into(),
            keypoints_3d: hand.keypoints_3d.clone(),
            keypoints_2d: hand.keypoints_2d.clone(),
            keypoints_2d_network: hand.keypoints_2d_crop.clone(),
            vertices: hand.vertices.clone(),
        }
    }

    /// Parses a hand document; `name` (a file name) only labels errors.
    ///
    /// # Errors
    /// [`OutputError::Json`] when `text` is not such a document, [`OutputError::Version`]
    /// when its version is not from [`OLDEST_READABLE_VERSION`] to [`SCHEMA_VERSION`] (checked
    /// first, so a newer document with changed fields is reported as newer rather than as
    /// malformed).
    pub fn from_json(text: &str, name: impl AsRef<Path>) -> Result<Self, OutputError> {
        from_json(text, name.as_ref())
    }

    /// Reads `<stem>_<k>.json`.
    ///
    /// # Errors
    /// [`OutputError::Io`] when the file cannot be read, else as [`HandOutput::from_json`].
    pub fn read(path: impl AsRef<Path>) -> Result<Self, OutputError> {
        read(path.as_ref())
    }
}

impl RunSummary {
    /// Parses a run summary; `name` (a file name) only labels errors.
    ///
    /// # Errors
    /// As [`HandOutput::from_json`].
    pub fn from_json(text: &str, name: impl AsRef<Path>) -> Result<Self, OutputError> {
        from_json(text, name.as_ref())
    }

    /// Reads `summary.json`.
    ///
    /// # Errors
    /// As [`HandOutput::read`].
    pub fn read(path: impl AsRef<Path>) -> Result<Self, OutputError> {
        read(path.as_ref())
    }
}

/// The pretty-printed JSON of a document with a final newline, as `reconstruct` writes it.
pub fn to_json_text<T: Serialize>(document: &T) -> String {
    // Only numbers, strings, arrays and structs: serialising cannot fail, and a NaN (from a
    // degenerate projection) becomes `null` as serde_json writes non-finite floats.
    let mut text = serde_json::to_string_pretty(document).expect("the documents always serialise");
    text.push('\n');
    text
}

fn read<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, OutputError> {
    let text = std::fs::read_to_string(path).map_err(|source| OutputError::Io { path: path.into(), source })?;
    from_json(&text, path)
}

fn from_json<T: serde::de::DeserializeOwned>(text: &str, path: &Path) -> Result<T, OutputError> {
    let json = |source| OutputError::Json { path: path.into(), source };
    #[derive(Deserialize)]
    struct Versioned {
        schema_version: u32,
    }
    let Versioned { schema_version } = serde_json::from_str(text).map_err(json)?;
    if !(OLDEST_READABLE_VERSION..=SCHEMA_VERSION).contains(&schema_version) {
        return Err(OutputError::Version {
            path: path.into(),
            found: schema_version,
            oldest: OLDEST_READABLE_VERSION,
            newest: SCHEMA_VERSION,
        });
    }
    serde_json::from_str(text).map_err(json)
}

fn method_network() -> String {
    METHOD_NETWORK.into()
}

fn axis_angle(m: &[[f32; 3]; 3]) -> [f64; 3] {
    mano::rotation::matrix_to_axis_angle(&m.map(|r| r.map(f64::from)))
}
