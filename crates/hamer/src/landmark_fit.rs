//! A reconstruction that needs no checkpoint: the MANO hand fitted to a landmark detector's
//! 21 keypoints with [`mano::fit`] (`hamer reconstruct --method fit`). This is an optimisation
//! on a detector's keypoints, not HaMeR's network; its answers are as good as the landmarks.
//!
//! For every hand:
//! 1. left hands are mirrored to right hands (`x ← −x` for the metric landmarks, `u ← W − u`
//!    for the image landmarks), because HaMeR, and so every output of this crate, describes
//!    a left hand as the x-mirror of a right-hand MANO fit;
//! 2. **articulation and shape** from the 21 metric ("world") landmarks: a 3D fit of global
//!    orientation, the 15 joint rotations, the 10 betas and a translation
//!    ([`FitOptions::for_3d`]); the landmarks' orientation is the camera's, their origin
//!    arbitrary;
//! 3. **placement** from the 21 image landmarks: the translation that projects the fitted
//!    keypoints onto them under the full-image camera of HaMeR's demo (focal
//!    `5000/256 · max(W, H)`, principal point at the image centre;
//!    [`data::camera::solve_translation`]), then a 2D fit of orientation and translation alone
//!    (articulation and shape stay those of step 2);
//! 4. the result mapped back to the hand's own side and written as a [`HandReconstruction`],
//!    the same record the network path produces: `pred_cam` and `cam_t_crop` are the crop
//!    camera that gives the fitted full-image translation, and `keypoints_2d_crop` holds the
//!    detector's landmarks (OpenCV's pixel-index convention, as the network's).
//!
//! With the user's intrinsics the translation is also solved for them, as on the network path.
//!
//! Pixel convention of [`Landmarks::image`]: continuous coordinates, `(0, 0)` the top-left
//! corner of the top-left pixel (MediaPipe's normalised coordinates times the image size),
//! the convention the full-image camera projects in.

use data::camera::{
    crop_cam_t, full_image_focal, solve_translation, CameraError, FullImageCamera, Intrinsics,
};
use data::preprocess::CropInfo;
use mano::fit::{FitError, FitOptions, Fitter, FreeParams, HandParams, PinholeCamera, Target2d, Target3d};
use mano::{ManoInput, ManoLayer, ManoModel, ManoOutput, Side};

use crate::inference::{project_full, HandReconstruction, IntrinsicsCamera};

/// Number of landmarks (OpenPose hand order).
pub const NUM_LANDMARKS: usize = 21;

/// A posed hand: its vertices and its 21 keypoints, metres.
type Posed = (Vec<[f64; 3]>, Vec<[f64; 3]>);

/// One hand as a landmark detector sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Landmarks {
    /// The 21 landmarks in image pixels (see the module docs for the pixel convention).
    pub image: [[f64; 2]; NUM_LANDMARKS],
    /// The 21 landmarks in metres, in the camera's orientation (x right, y down, z away from
    /// the camera), any origin.
    pub world: [[f64; 3]; NUM_LANDMARKS],
    /// The person's side: true for a right hand.
    pub right: bool,
}

impl Landmarks {
    /// The landmarks of a [`detect::hands::Hand`].
    pub fn from_detection(hand: &detect::hands::Hand) -> Landmarks {
        Landmarks {
            image: hand.keypoints_2d.map(|p| p.map(f64::from)),
            world: hand.world_keypoints.map(|p| p.map(f64::from)),
            right: hand.right,
        }
    }
}

/// How well one fit went.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitReport {
    /// Mean distance between the fitted keypoints and the metric landmarks after the 3D fit
    /// (step 2), millimetres.
    pub world_error_mm: f64,
    /// Mean distance between the fitted keypoints projected with the full-image camera and the
    /// image landmarks, pixels.
    pub reprojection_px: f64,
    /// Levenberg–Marquardt iterations of the 3D and the 2D fit together.
    pub iterations: usize,
}

/// Errors of [`LandmarkFitter`].
#[derive(Debug, thiserror::Error)]
pub enum LandmarkFitError {
    #[error("the landmark fit needs the right-hand MANO model (left hands are fitted as mirrored right hands), got a {0:?} model")]
    LeftModel(Side),
    #[error("a landmark is not finite: {what} {index}")]
    NonFinite { what: &'static str, index: usize },
    #[error("fitting the hand model to the metric landmarks")]
    Articulation(#[source] FitError),
    #[error("placing the hand under the full-image camera")]
    Translation(#[source] CameraError),
    #[error("fitting the hand's orientation and position to the image landmarks")]
    Placement(#[source] FitError),
    #[error(transparent)]
    Mano(#[from] mano::ManoError),
}

/// Fits one MANO model to landmarks; cheap to share across threads.
#[derive(Debug, Clone)]
pub struct LandmarkFitter {
    articulation: Fitter,
    placement: Fitter,
    layer: ManoLayer<f64>,
}

impl LandmarkFitter {
    /// A fitter for the right-hand `model` (a real MANO file or the built-in hand).
    ///
    /// # Errors
    /// [`LandmarkFitError::LeftModel`] for a left-hand model.
    pub fn new(model: &ManoModel) -> Result<LandmarkFitter, LandmarkFitError> {
        if model.side != Side::Right {
            return Err(LandmarkFitError::LeftModel(model.side));
        }
        let articulation = Fitter::new(model, FitOptions::for_3d()).map_err(LandmarkFitError::Articulation)?;
        let rigid = FitOptions {
            free: FreeParams { global_orient: true, hand_pose: false, betas: false, transl: true },
            ..FitOptions::for_2d()
        };
        let placement = Fitter::new(model, rigid).map_err(LandmarkFitError::Placement)?;
        Ok(LandmarkFitter { articulation, placement, layer: ManoLayer::new(model)? })
    }

    /// Fits one hand whose crop (box, image size, side) is `crop`; with `intrinsics` the
    /// translation is also solved for them. The hand's side is `landmarks.right` (the crop is
    /// expected to agree). The result's [`HandReconstruction::fit`] says how well it went.
    ///
    /// # Errors
    /// [`LandmarkFitError::NonFinite`] for a non-finite landmark, and the fit's or the
    /// translation solve's error for degenerate landmarks (all on one point, say).
    pub fn fit(
        &self,
        landmarks: &Landmarks,
        crop: &CropInfo,
        intrinsics: Option<&Intrinsics>,
    ) -> Result<HandReconstruction, LandmarkFitError> {
        check_finite(landmarks)?;
        let [width, height] = crop.img_size.map(f64::from);
        let right = landmarks.right;
        // 1. To the right-hand frame.
        let mirror = if right { 1.0 } else { -1.0 };
        let world = landmarks.world.map(|p| [mirror * p[0], p[1], p[2]]);
        let image = landmarks.image.map(|p| if right { p } else { [width - p[0], p[1]] });

        // 2. Articulation and shape.
        let shaped = self.articulation.fit_3d(&Target3d::new(world), None).map_err(LandmarkFitError::Articulation)?;
        let mut params = HandParams { transl: [0.0; 3], ..shaped.params };

        // 3. Placement under the full-image camera.
        let focal = full_image_focal(crop.img_size);
        let camera = PinholeCamera { fx: focal as f64, fy: focal as f64, cx: width / 2.0, cy: height / 2.0 };
        let k = Intrinsics { fx: camera.fx, fy: camera.fy, cx: camera.cx, cy: camera.cy };
        let relative = self.articulation.keypoints(&params);
        params.transl = solve_translation(&k, &relative, &image).map_err(LandmarkFitError::Translation)?.t;
        let placed = self
            .placement
            .fit_2d(&Target2d::new(image, camera), Some(&params))
            .map_err(LandmarkFitError::Placement)?;
        let params = placed.params;

        // 4. Back to the hand's own side, as the network path reports it.
        let (vertices, keypoints) = self.posed(&params)?;
        let side = |points: Vec<[f64; 3]>| -> Vec<[f32; 3]> {
            points.iter().map(|p| [(mirror * p[0]) as f32, p[1] as f32, p[2] as f32]).collect()
        };
        let keypoints_3d = side(keypoints);
        let t = params.transl;
        let full = FullImageCamera {
            cam_t: [(mirror * t[0]) as f32, t[1] as f32, t[2] as f32],
            focal,
            principal: [crop.img_size[0] / 2.0, crop.img_size[1] / 2.0],
        };
        let pred_cam = crop_camera(&full, crop);
        let keypoints_2d = project_full(&keypoints_3d, &full);
        let reprojection_px = keypoints_2d
            .iter()
            .zip(&landmarks.image)
            .map(|(p, q)| (p[0] as f64 - q[0]).hypot(p[1] as f64 - q[1]))
            .sum::<f64>()
            / NUM_LANDMARKS as f64;
        let intrinsics_camera = intrinsics.map(|k| {
            let points: Vec<[f64; 3]> = keypoints_3d.iter().map(|p| p.map(f64::from)).collect();
            IntrinsicsCamera {
                intrinsics: *k,
                fit: solve_translation(k, &points, &landmarks.image).map_err(|e| e.to_string()),
            }
        });
        let rotation = |r: &[f64]| mano::rotation::axis_angle_to_matrix([r[0], r[1], r[2]]).map(|row| row.map(|v| v as f32));
        let report = FitReport {
            world_error_mm: shaped.mean_error * 1e3,
            reprojection_px,
            iterations: shaped.iterations + placed.iterations,
        };
        Ok(HandReconstruction {
            crop: *crop,
            global_orient: rotation(&params.global_orient),
            hand_pose: params.hand_pose.chunks(3).map(rotation).collect(),
            betas: params.betas.iter().map(|&b| b as f32).collect(),
            pred_cam,
            cam_t_crop: crop_cam_t(pred_cam),
            camera: full,
            keypoints_3d,
            keypoints_2d,
            keypoints_2d_crop: landmarks.image.iter().map(|p| [(p[0] - 0.5) as f32, (p[1] - 0.5) as f32]).collect(),
            vertices: side(vertices),
            intrinsics_camera,
            fit: Some(report),
        })
    }

    /// Vertices and keypoints of `params` without translation (right-hand frame, metres).
    fn posed(&self, params: &HandParams) -> Result<Posed, mano::ManoError> {
        let mut out = ManoOutput::new();
        self.layer.forward(&ManoInput::axis_angle(1, &params.global_orient, &params.hand_pose, &params.betas), &mut out)?;
        let triples = |v: &[f64]| v.chunks(3).map(|c| [c[0], c[1], c[2]]).collect::<Vec<_>>();
        Ok((triples(out.vertices_of(0)), triples(out.keypoints_of(0))))
    }
}

/// The crop camera `(s, tx, ty)` (network frame: `tx` of a left hand mirrored) whose
/// `cam_crop_to_full` is `full`'s translation: the inverse of
/// [`data::camera::hand_camera_full`] up to its 1e-9 guard.
fn crop_camera(full: &FullImageCamera, crop: &CropInfo) -> [f32; 3] {
    let [x, y, tz] = full.cam_t.map(f64::from);
    let bs = 2.0 * full.focal as f64 / tz;
    let s = bs / crop.box_size as f64;
    let tx = x - 2.0 * (crop.box_center[0] as f64 - crop.img_size[0] as f64 / 2.0) / bs;
    let ty = y - 2.0 * (crop.box_center[1] as f64 - crop.img_size[1] as f64 / 2.0) / bs;
    let mirror = if crop.right { 1.0 } else { -1.0 };
    [s as f32, (mirror * tx) as f32, ty as f32]
}

fn check_finite(landmarks: &Landmarks) -> Result<(), LandmarkFitError> {
    if let Some(index) = landmarks.image.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(LandmarkFitError::NonFinite { what: "image landmark", index });
    }
    if let Some(index) = landmarks.world.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(LandmarkFitError::NonFinite { what: "world landmark", index });
    }
    Ok(())
}
