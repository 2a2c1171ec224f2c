//! The export cases the glTF tests share: models, parameter files and what MANO's forward
//! pass (the `pose` example's computation) gives for them.

use std::path::PathBuf;

use mano::gltf::{self, Axes, ExportOptions};
use mano::params::PoseParams;
use mano::{ManoLayer, ManoModel, ManoOutput, Side, NUM_JOINTS, NUM_VERTS};

pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/mano").join(name)
}

/// The fixture model (real MANO layout, pose correctives, at most four weights per vertex).
pub fn fixture_model() -> ManoModel {
    ManoModel::from_path(fixture("synth_MANO_RIGHT.npz")).expect("the fixture model loads")
}

/// The fixture model with dense skin weights: every vertex blends all 16 joints, as the
/// official MANO's weights do for many vertices, so four attribute sets are needed.
pub fn dense_model() -> ManoModel {
    let mut m = fixture_model();
    let joints = m.rest_joints();
    for v in 0..NUM_VERTS {
        let p = m.v_template[v];
        let soft: Vec<f64> = joints
            .iter()
            .map(|j| {
                let d = ((p[0] - j[0]).powi(2) + (p[1] - j[1]).powi(2) + (p[2] - j[2]).powi(2)).sqrt();
                (-d / 0.02).exp() + 1e-3
            })
            .collect();
        let total: f64 = soft.iter().sum();
        for j in 0..NUM_JOINTS {
            let w = &mut m.weights[v * NUM_JOINTS + j];
            *w = 0.6 * *w + 0.4 * soft[j] / total;
        }
    }
    m
}

/// A small deterministic generator (xorshift64*), uniform in [-1, 1).
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// `n` frames of a parameter file, as the `pose` and `gltf` examples read it: one shared
/// shape, axis-angle poses moving smoothly (or matrices, or PCA, by `kind`), a translation.
pub fn params(n: usize, seed: u64, kind: &str, transl: [f64; 3]) -> Vec<PoseParams> {
    let mut rng = Rng::new(seed);
    let betas: Vec<f64> = (0..10).map(|_| 1.5 * rng.next()).collect();
    let go0: Vec<f64> = (0..3).map(|_| 1.2 * rng.next()).collect();
    let hp0: Vec<f64> = (0..45).map(|_| 0.5 * rng.next()).collect();
    let dgo: Vec<f64> = (0..3).map(|_| 0.2 * rng.next()).collect();
    let dhp: Vec<f64> = (0..45).map(|_| 0.15 * rng.next()).collect();
    let entries: Vec<serde_json::Value> = (0..n)
        .map(|k| {
            let t = k as f64;
            let go: Vec<f64> = go0.iter().zip(&dgo).map(|(a, b)| a + b * t).collect();
            let hp: Vec<f64> = hp0.iter().zip(&dhp).map(|(a, b)| a + b * t).collect();
            let tr: Vec<f64> = transl.iter().enumerate().map(|(i, x)| x + 0.01 * t * (i as f64 - 1.0)).collect();
            let hand_pose = match kind {
                "matrix" => serde_json::json!(hp.chunks(3).map(|r| mano::rotation::axis_angle_to_matrix([r[0], r[1], r[2]])).collect::<Vec<_>>()),
                "pca" => serde_json::json!({ "pca": hp[..6].to_vec() }),
                _ => serde_json::json!(hp),
            };
            serde_json::json!({ "global_orient": go, "hand_pose": hand_pose, "betas": betas, "transl": tr, "flat_hand_mean": kind != "pca" })
        })
        .collect();
    mano::params::parse(&serde_json::Value::Array(entries).to_string()).expect("the generated parameters parse")
}

/// One export: a name, the model, the parameter entries and the axes.
pub struct Case {
    pub name: &'static str,
    pub model: ManoModel,
    pub entries: Vec<PoseParams>,
    pub axes: Axes,
}

/// What the forward pass gives for one frame, in the file's axes.
pub struct Expected {
    pub vertices: Vec<[f64; 3]>,
    pub joints: Vec<[f64; 3]>,
    pub keypoints: Vec<[f64; 3]>,
}

pub fn cases() -> Vec<Case> {
    vec![
        Case { name: "builtin_one_frame", model: ManoModel::builtin(Side::Right), entries: params(1, 1, "axis", [0.0; 3]), axes: Axes::Model },
        Case { name: "builtin_many_frames", model: ManoModel::builtin(Side::Right), entries: params(6, 2, "pca", [0.01, 0.02, 0.0]), axes: Axes::Model },
        Case { name: "fixture_many_frames", model: fixture_model(), entries: params(4, 3, "axis", [0.05, -0.02, 0.1]), axes: Axes::Model },
        Case { name: "fixture_one_frame_matrices", model: fixture_model(), entries: params(1, 4, "matrix", [0.0; 3]), axes: Axes::Model },
        Case { name: "dense_weights", model: dense_model(), entries: params(3, 5, "axis", [0.0; 3]), axes: Axes::Model },
        Case { name: "builtin_left_camera", model: ManoModel::builtin(Side::Left), entries: params(3, 6, "axis", [0.1, 0.05, 0.6]), axes: Axes::Camera },
        Case { name: "fixture_left_camera", model: fixture_model().mirrored(), entries: params(3, 7, "matrix", [-0.2, 0.1, 4.0]), axes: Axes::Camera },
    ]
}

impl Case {
    pub fn glb(&self) -> Vec<u8> {
        let layer = ManoLayer::<f64>::new(&self.model).expect("valid model");
        let (betas, frames) = gltf::frames_from_params(&layer, &self.entries).expect("the frames");
        gltf::to_glb(&self.model, &betas, &frames, &ExportOptions { fps: 30.0, axes: self.axes, name: self.name.into() }).expect("the export")
    }

    /// The forward pass of every entry (the `pose` example's outputs), in the file's axes.
    pub fn expected(&self) -> Vec<Expected> {
        let layer = ManoLayer::<f64>::new(&self.model).expect("valid model");
        let mut out = ManoOutput::new();
        let conv = |p: &[f64]| match self.axes {
            Axes::Model => [p[0], p[1], p[2]],
            Axes::Camera => [p[0], -p[1], -p[2]],
        };
        self.entries
            .iter()
            .map(|e| {
                layer.forward(&e.input(), &mut out).expect("forward");
                Expected {
                    vertices: out.vertices.chunks(3).map(conv).collect(),
                    joints: out.joints.chunks(3).map(conv).collect(),
                    keypoints: out.keypoints.chunks(3).map(conv).collect(),
                }
            })
            .collect()
    }
}

/// The 21 node names of the OpenPose keypoints.
pub fn keypoint_nodes() -> Vec<&'static str> {
    mano::MANO_TO_OPENPOSE
        .iter()
        .map(|&i| if i < NUM_JOINTS { gltf::JOINT_NAMES[i] } else { gltf::TIP_NAMES[i - NUM_JOINTS] })
        .collect()
}

pub fn max_diff(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs())).fold(0.0, f64::max)
}

/// The JSON chunk of a GLB.
pub fn glb_json(glb: &[u8]) -> serde_json::Value {
    let len = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    serde_json::from_slice(&glb[20..20 + len]).expect("the JSON chunk parses")
}
