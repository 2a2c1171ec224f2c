//! Hand reconstruction from images, as HaMeR's `demo.py`: crops from
//! [`data::preprocess`] (left hands cropped from the mirrored image), the model
//! in batches, then everything mapped back to the hand's own side and to the
//! full image:
//! - left hands were reconstructed as right hands, so vertices and keypoints
//!   are mirrored back (`x ← −x`) and the camera's `tx` flips sign
//!   ([`data::camera::hand_camera_full`]);
//! - the full-image camera is `cam_crop_to_full` with the demo's focal
//!   `5000/256 · max(W, H)` and principal point at the image centre;
//! - 2D keypoints in image pixels are the 3D keypoints projected with that camera;
//! - with the user's intrinsics, the translation is solved so the 21 keypoints
//!   project onto the network's 2D prediction ([`data::camera::fit_hand_translation`]).
//!
//! MANO parameters are reported as the network predicts them: for the
//! right-hand MANO model (for left hands that is the mirrored hand). The files
//! `hamer reconstruct` makes of a [`HandReconstruction`] are defined in
//! [`crate::output`].
//!
//! ```no_run
//! use data::{boxes::HandBox, preprocess};
//! use hamer::{inference, model::{Config, Hamer}, output::HandOutput};
//! let mano = mano::ManoModel::builtin(mano::Side::Right);
//! let model = Hamer::new(&Config::tiny(), &mano, tch::Device::Cpu)?;
//! let image = preprocess::load_rgb("hand.png".as_ref())?;
//! let hand = HandBox::new([80.0, 64.0, 176.0, 192.0], true)?;
//! let crops = vec![preprocess::preprocess_hand(&image, &hand, 2.0)?];
//! let hands = inference::reconstruct_crops(&model, &crops, 8, None, |_| {})?;
//! assert_eq!(hands[0].vertices.len(), 778);
//! // The per-hand document of `hamer reconstruct`, and the mesh and camera of its renders.
//! let document = HandOutput::new("hand.png".as_ref(), 0, hand.bbox, &hands[0], 2.0);
//! let mesh = hands[0].camera_mesh("hand", &mano.faces)?;
//! let pictures = render::figure_views(&[mesh], &hands[0].render_camera()?, &image, &[render::View::Front],
//!                                     &render::RenderSettings::preview())?;
//! assert_eq!((document.schema_version, pictures.len()), (1, 1));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use tch::{Device, Kind, Tensor};

use data::camera::{
    fit_hand_translation, hand_camera_full, mirror_to_side, CameraError, FullImageCamera,
    Intrinsics, TranslationFit,
};
use crate::model::{Hamer, ModelError};
use data::preprocess::{CropInfo, HandCrop, CROP_SIZE};

/// Errors of [`reconstruct_crops`].
#[derive(Debug, thiserror::Error)]
pub enum InferenceError {
    #[error("batch size must be at least 1, got {0}")]
    BatchSize(usize),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("reading the network output {key}: {message}")]
    Output { key: &'static str, message: String },
}

/// The translation solved for the user's intrinsics.
#[derive(Debug, Clone, PartialEq)]
pub struct IntrinsicsCamera {
    pub intrinsics: Intrinsics,
    /// The solve's result; `Err` (the solver's message) when it failed, e.g. for
    /// a degenerate prediction.
    pub fit: Result<TranslationFit, String>,
}

/// One reconstructed hand.
#[derive(Debug, Clone, PartialEq)]
pub struct HandReconstruction {
    /// Where the crop came from (box centre and size, image size, side).
    pub crop: CropInfo,
    /// Root rotation (right-hand MANO frame, as predicted).
    pub global_orient: [[f32; 3]; 3],
    /// The 15 joint rotations relative to their parents.
    pub hand_pose: Vec<[[f32; 3]; 3]>,
    /// Shape coefficients (10).
    pub betas: Vec<f32>,
    /// Weak-perspective crop camera `(s, tx, ty)`.
    pub pred_cam: [f32; 3],
    /// Crop-camera translation `(tx, ty, 2f/(256 s))` (network frame).
    pub cam_t_crop: [f32; 3],
    /// Full-image camera (translation of the hand on its own side, focal, principal point).
    pub camera: FullImageCamera,
    /// 21 keypoints (OpenPose order) on the hand's own side, without translation, metres.
    pub keypoints_3d: Vec<[f32; 3]>,
    /// `keypoints_3d + camera.cam_t` projected with `camera`: image pixels.
    pub keypoints_2d: Vec<[f32; 2]>,
    /// The network's own 2D keypoints (crop camera) mapped into image pixels.
    pub keypoints_2d_crop: Vec<[f32; 2]>,
    /// 778 MANO vertices on the hand's own side, without translation, metres.
    pub vertices: Vec<[f32; 3]>,
    /// The translation for the user's intrinsics, when given.
    pub intrinsics_camera: Option<IntrinsicsCamera>,
    /// How the landmark fit went, for hands of [`crate::landmark_fit`]; `None` for the
    /// network's.
    pub fit: Option<crate::landmark_fit::FitReport>,
}

impl HandReconstruction {
    /// The hand's mesh in the full-image camera frame (translation [`Self::camera`]'s
    /// `cam_t` applied), as written to `<stem>_<k>.obj` and rendered; left hands get their
    /// triangles re-wound (`faces` are the right-hand model's) so the mirrored mesh stays
    /// outward-facing. `name` labels render errors.
    ///
    /// # Errors
    /// [`render::RenderError`] when the mesh is invalid (no faces, a non-finite vertex, a
    /// face index out of range).
    pub fn camera_mesh(&self, name: &str, faces: &[[u32; 3]]) -> Result<render::Mesh, render::RenderError> {
        let t = self.camera.cam_t;
        let positions = self.vertices.iter().map(|v| [v[0] + t[0], v[1] + t[1], v[2] + t[2]]).collect();
        let mut faces = faces.to_vec();
        if !self.crop.right {
            mano::geometry::mirror_faces(&mut faces);
        }
        render::Mesh::new(name, positions, faces)
    }

    /// The hand's pose for [`mano::gltf`]: its rotations on its own side (a left hand's are
    /// mirrored, `M R M`, for the mirrored right-hand model, [`mano::ManoModel::mirrored`]) and
    /// the full-image translation, so the exported file poses the mesh of
    /// [`Self::camera_mesh`] (export it with [`mano::gltf::Axes::Camera`] and
    /// [`Self::betas`]).
    pub fn gltf_frame(&self) -> mano::gltf::Frame {
        let widen = |m: &[[f32; 3]; 3]| {
            let m = m.map(|r| r.map(f64::from));
            if self.crop.right {
                m
            } else {
                mano::geometry::mirror_matrix(&m)
            }
        };
        let mut frame = mano::gltf::Frame::rest();
        frame.rotations[0] = widen(&self.global_orient);
        for (r, m) in frame.rotations[1..].iter_mut().zip(&self.hand_pose) {
            *r = widen(m);
        }
        frame.transl = self.camera.cam_t.map(f64::from);
        frame
    }

    /// HaMeR's full-image camera ([`Self::camera`]) as a render camera of the input image's
    /// size, identity pose.
    ///
    /// # Errors
    /// [`render::RenderError::InvalidCamera`] for a non-finite or non-positive focal length
    /// (a degenerate prediction).
    pub fn render_camera(&self) -> Result<render::Camera, render::RenderError> {
        let c = &self.camera;
        let [w, h] = self.crop.img_size;
        render::Camera::new(w as u32, h as u32, c.focal, c.focal, c.principal[0], c.principal[1])
    }
}

/// Runs the model on `crops` in batches of `batch_size` and maps every hand
/// back to its image (see the module docs). `on_batch` gets the number of
/// hands done after each batch (for progress bars).
pub fn reconstruct_crops(
    model: &Hamer,
    crops: &[HandCrop],
    batch_size: usize,
    intrinsics: Option<&Intrinsics>,
    mut on_batch: impl FnMut(usize),
) -> Result<Vec<HandReconstruction>, InferenceError> {
    if batch_size == 0 {
        return Err(InferenceError::BatchSize(batch_size));
    }
    let mut hands = Vec::with_capacity(crops.len());
    let size = model.config().image_size;
    for chunk in crops.chunks(batch_size) {
        let img = crops_to_tensor(chunk).to_device(model.device());
        // HaMeR's crops are 256 px; a model trained at another size (the cpu presets' 128)
        // sees them resized (bilinear; at 128 each pixel is the mean of a 2x2 block). The crop
        // camera is relative to the crop, so the full-image camera is unchanged.
        let img = if size == CROP_SIZE as i64 { img } else { img.upsample_bilinear2d([size, size], false, None, None) };
        let out = run_model(model, &img)?;
        let b = chunk.len();
        let rot =
            |t: &Tensor, key| flat(t, key, b * t.size()[1..].iter().product::<i64>() as usize);
        let global_orient = rot(&out.global_orient, "global_orient")?;
        let hand_pose = rot(&out.hand_pose, "hand_pose")?;
        let betas = flat(&out.betas, "betas", b * 10)?;
        let pred_cam = flat(&out.pred_cam, "pred_cam", b * 3)?;
        let cam_t = flat(&out.cam_t, "cam_t", b * 3)?;
        let vertices = flat(&out.vertices, "vertices", b * 778 * 3)?;
        let keypoints_3d = flat(&out.keypoints_3d, "keypoints_3d", b * 21 * 3)?;
        let keypoints_2d = flat(&out.keypoints_2d, "keypoints_2d", b * 21 * 2)?;
        for (i, crop) in chunk.iter().enumerate() {
            let mat = |v: &[f32]| -> [[f32; 3]; 3] {
                [[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]]
            };
            let pose = &hand_pose[i * 135..(i + 1) * 135];
            let three =
                |v: &[f32], k: usize| -> [f32; 3] { [v[3 * k], v[3 * k + 1], v[3 * k + 2]] };
            let points = |v: &[f32], n: usize| -> Vec<[f32; 3]> {
                (0..n).map(|k| three(v, i * n + k)).collect()
            };
            let kp2d_net: Vec<[f32; 2]> = (0..21)
                .map(|k| {
                    [
                        keypoints_2d[(i * 21 + k) * 2],
                        keypoints_2d[(i * 21 + k) * 2 + 1],
                    ]
                })
                .collect();
            hands.push(finish_hand(
                &crop.info,
                mat(&global_orient[i * 9..(i + 1) * 9]),
                (0..15).map(|j| mat(&pose[j * 9..(j + 1) * 9])).collect(),
                betas[i * 10..(i + 1) * 10].to_vec(),
                three(&pred_cam, i),
                three(&cam_t, i),
                points(&vertices, 778),
                points(&keypoints_3d, 21),
                &kp2d_net,
                intrinsics,
            ));
        }
        on_batch(hands.len());
    }
    Ok(hands)
}

/// The model in evaluation mode. On CUDA the network runs under libtorch's
/// mixed-precision autocast (float16 matrix products) and MANO in float32 on
/// its f32 outputs; on the CPU everything is float32, as HaMeR's demo.
fn run_model(model: &Hamer, img: &Tensor) -> Result<crate::model::Output, ModelError> {
    if !matches!(model.device(), Device::Cuda(_)) {
        return model.forward(img);
    }
    let net = tch::autocast(true, || model.forward_network(img))?;
    let cfg = model.config();
    let net = net.to_float(cfg.focal_length, cfg.image_size as f64);
    tch::no_grad(|| model.complete(net))
}

/// Copies a tensor to the CPU as `n` f32 values.
fn flat(t: &Tensor, key: &'static str, n: usize) -> Result<Vec<f32>, InferenceError> {
    let v = Vec::<f32>::try_from(
        t.to_device(Device::Cpu)
            .to_kind(Kind::Float)
            .contiguous()
            .flatten(0, -1),
    )
    .map_err(|e| InferenceError::Output {
        key,
        message: e.to_string(),
    })?;
    if v.len() != n {
        return Err(InferenceError::Output {
            key,
            message: format!("expected {n} values, got {}", v.len()),
        });
    }
    Ok(v)
}

#[allow(clippy::too_many_arguments)]
fn finish_hand(
    crop: &CropInfo,
    global_orient: [[f32; 3]; 3],
    hand_pose: Vec<[[f32; 3]; 3]>,
    betas: Vec<f32>,
    pred_cam: [f32; 3],
    cam_t_crop: [f32; 3],
    mut vertices: Vec<[f32; 3]>,
    keypoints_net: Vec<[f32; 3]>,
    keypoints_2d_net: &[[f32; 2]],
    intrinsics: Option<&Intrinsics>,
) -> HandReconstruction {
    let camera = hand_camera_full(pred_cam, crop);
    let intrinsics_camera = intrinsics.map(|k| IntrinsicsCamera {
        intrinsics: *k,
        fit: fit_hand_translation(k, crop, &keypoints_net, keypoints_2d_net)
            .map_err(|e: CameraError| e.to_string()),
    });
    let mut keypoints_3d = keypoints_net;
    mirror_to_side(&mut keypoints_3d, crop.right);
    mirror_to_side(&mut vertices, crop.right);
    let keypoints_2d = project_full(&keypoints_3d, &camera);
    let keypoints_2d_crop = keypoints_2d_net
        .iter()
        .map(|p| {
            let q = crop.normalized_to_image(*p);
            [q[0] as f32, q[1] as f32]
        })
        .collect();
    HandReconstruction {
        crop: *crop,
        global_orient,
        hand_pose,
        betas,
        pred_cam,
        cam_t_crop,
        camera,
        keypoints_3d,
        keypoints_2d,
        keypoints_2d_crop,
        vertices,
        intrinsics_camera,
        fit: None,
    }
}

/// Pixels of `points + camera.cam_t` under the full-image camera (f32, as the
/// demo's renderer). Points at or behind the camera plane give non-finite values.
pub fn project_full(points: &[[f32; 3]], camera: &FullImageCamera) -> Vec<[f32; 2]> {
    let t = camera.cam_t;
    points
        .iter()
        .map(|p| {
            let z = p[2] + t[2];
            [
                camera.focal * (p[0] + t[0]) / z + camera.principal[0],
                camera.focal * (p[1] + t[1]) / z + camera.principal[1],
            ]
        })
        .collect()
}

/// Stacks crops into a `[B, 3, 256, 256]` float tensor on the CPU (the `img`
/// batch entry of HaMeR); `B = 0` gives an empty batch of that shape.
pub fn crops_to_tensor(crops: &[HandCrop]) -> Tensor {
    let mut data = Vec::with_capacity(crops.len() * 3 * CROP_SIZE * CROP_SIZE);
    for c in crops {
        data.extend_from_slice(&c.pixels);
    }
    let [c, h, w] = HandCrop::SHAPE.map(|d| d as i64);
    Tensor::from_slice(&data).reshape([crops.len() as i64, c, h, w])
}

#[cfg(test)]
mod batch_tests {
    use super::*;

    #[test]
    fn crops_stack_in_order_into_one_batch() {
        let info = |x: f32| CropInfo::new(&data::boxes::HandBox::new([x, 10.0, x + 40.0, 60.0], true).unwrap(), 200, 100, 2.0).unwrap();
        let n = HandCrop::SHAPE.iter().product::<usize>();
        let crops: Vec<HandCrop> =
            (0..3).map(|i| HandCrop { pixels: (0..n).map(|k| (k % 97) as f32 + i as f32 * 1000.0).collect(), info: info(10.0 * i as f32) }).collect();
        let batch = crops_to_tensor(&crops);
        assert_eq!(batch.size(), vec![3, 3, CROP_SIZE as i64, CROP_SIZE as i64]);
        for (i, crop) in crops.iter().enumerate() {
            let got: Vec<f32> = Vec::try_from(batch.get(i as i64).flatten(0, -1)).unwrap();
            assert_eq!(got, crop.pixels, "crop {i}");
        }
        assert_eq!(crops_to_tensor(&[]).size(), vec![0, 3, CROP_SIZE as i64, CROP_SIZE as i64]);
    }
}
