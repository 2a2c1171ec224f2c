//! Rigged glTF 2.0 export: the MANO hand as a skinned, morphing, animated `.glb` that
//! animation tools (Blender, three.js, game engines) load.
//!
//! The file holds what MANO's forward pass is made of, so a consumer that applies morph
//! targets and linear-blend skinning as the glTF 2.0 specification defines them reproduces
//! MANO's vertices exactly (to float32 storage), not approximately:
//!
//! * **Rest mesh**: the template with the shape (`betas`) applied, `v_shaped = v_template +
//!   shapedirs · betas`, its triangles (the model's outward winding) and area-weighted normals.
//! * **Skeleton**: one node per MANO joint (16, named `wrist`, `index1` … `thumb3`, in MANO's
//!   order and tree) with the rest offsets `J_j − J_parent` of the shaped joints
//!   `J = J_regressor · v_shaped`, plus five fingertip leaf nodes (`thumb_tip` …
//!   `pinky_tip`) placed on MANO's fingertip vertices in every frame, so the 21 OpenPose
//!   keypoints are nodes too. Inverse bind matrices are `[I | −J_j]`.
//! * **Skin weights**: MANO's weights, every non-zero influence kept: vertex attribute sets
//!   `JOINTS_0/WEIGHTS_0`, `JOINTS_1/WEIGHTS_1`, … as many as the vertex with the most
//!   influences needs (four per set, largest first, each vertex's weights summing to 1).
//! * **Pose correctives as morph targets**: 135 targets, target `9 (j − 1) + 3 r + c` being
//!   MANO's `posedirs` column for entry `(r, c)` of `R_j − I` (`j` = 1..15), with that entry
//!   as its weight (weights are signed; glTF allows it). Target names are in the mesh's
//!   `extras.targetNames`.
//! * **Animation** `mano`: one keyframe per given frame at `k / fps` seconds: the wrist's
//!   translation (`J_0 + transl`) and rotation, the 15 joint rotations, the fingertip nodes'
//!   offsets and the 135 morph weights, all LINEAR (exact at the keyframes; between them
//!   consumers slerp rotations and lerp weights). The nodes' and the mesh's stored values are
//!   frame 0, so a single pose is a one-frame animation plus the posed rest state.
//!
//! Why it is exact: MANO poses a vertex as `Σ_j w_vj A_j (v_shaped + posedirs · (R − I)) +
//! transl` with `A_j = G_j [I | −J_j]`, `G_j` the chained joint transforms. glTF skins a
//! vertex as `Σ_j w_vj (G_j^world · IBM_j) (base + Σ_k weight_k target_k)`; with base =
//! `v_shaped`, the targets and weights above, the joint nodes' world transforms = `G_j`
//! (translation added at the wrist; MANO's weights sum to 1) and `IBM_j = [I | −J_j]`, the two
//! are the same expression.
//!
//! Frames ([`Axes`]): glTF is +Y up, metres. [`Axes::Model`] keeps MANO's own axes (the
//! built-in hand's palm faces −y, its fingers point along +x). [`Axes::Camera`] is for hands
//! placed in a camera frame with x right, y down, z forward (OpenCV's and HaMeR's): a root node
//! `camera_to_gltf` turns it 180° about x so the hand is in front of a glTF camera at the
//! origin looking down −Z, and the mesh data are stored in that converted frame. The scene's
//! `extras.mano` states which frame was used, the side, the betas, the frame rate and the
//! meaning of the morph targets.
//!
//! Left hands are exported from a left-hand model: `MANO_LEFT` or [`ManoModel::mirrored`]
//! (the built-in left hand is the mirrored right one, winding fixed).
//!
//! ```
//! use mano::{gltf, ManoModel, Side};
//! let model = ManoModel::builtin(Side::Right);
//! let mut frame = gltf::Frame::rest();
//! frame.rotations[2] = mano::rotation::axis_angle_to_matrix([0.0, 0.0, -1.2]); // index PIP
//! let options = gltf::ExportOptions { fps: 30.0, axes: gltf::Axes::Model, name: "hand".into() };
//! let glb = gltf::to_glb(&model, &[0.0; 10], &[frame], &options)?;
//! assert_eq!(&glb[..4], b"glTF");
//! # Ok::<(), mano::ManoError>(())
//! ```

use std::collections::BTreeMap;
use std::path::Path;

use gltf_json as json;
use json::validation::Checked::Valid;
use json::validation::USize64;
use serde_json::json as js;

use crate::error::{ManoError, Result};
use crate::geometry::vertex_normals;
use crate::layer::{HandPose, ManoInput, ManoLayer, ManoOutput, Rotations};
use crate::model::{ManoModel, Side, FINGERTIP_VERTEX_IDS, NUM_BETAS, NUM_JOINTS, NUM_POSE_FEATURES, NUM_VERTS, PARENTS};
use crate::params::PoseParams;
use crate::rotation::{matrix_to_quaternion, Mat3};

/// MANO's joint names in its joint order (the skeleton's node names).
pub const JOINT_NAMES: [&str; NUM_JOINTS] = [
    "wrist", "index1", "index2", "index3", "middle1", "middle2", "middle3", "pinky1", "pinky2", "pinky3", "ring1", "ring2",
    "ring3", "thumb1", "thumb2", "thumb3",
];

/// The fingertip nodes' names, in the order of [`FINGERTIP_VERTEX_IDS`].
pub const TIP_NAMES: [&str; 5] = ["thumb_tip", "index_tip", "middle_tip", "ring_tip", "pinky_tip"];

/// The MANO joint each fingertip node hangs from (the finger's distal joint).
pub const TIP_PARENTS: [usize; 5] = [15, 3, 6, 12, 9];

/// Largest tolerated `max |RᵀR − I|` of a given rotation: glTF stores unit quaternions, so a
/// matrix further from a rotation could not be exported faithfully.
pub const ROTATION_TOLERANCE: f64 = 1e-4;

/// The axes the exported hand is expressed in (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axes {
    /// MANO's own model frame, unchanged.
    Model,
    /// A camera frame with x right, y down, z forward, turned 180° about x into glTF's +Y up.
    Camera,
}

impl Axes {
    /// The rotation from these axes into the file's.
    fn matrix(self) -> Mat3<f64> {
        match self {
            Axes::Model => [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            Axes::Camera => [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
        }
    }

    fn description(self) -> &'static str {
        match self {
            Axes::Model => "MANO's model frame unchanged: glTF x, y, z = MANO x, y, z",
            Axes::Camera => {
                "camera frame (x right, y down, z forward) turned 180 degrees about x by the node camera_to_gltf: \
                 glTF +X = camera +X (right), +Y = camera -Y (up), +Z = camera -Z (towards the viewer)"
            }
        }
    }
}

/// One pose of the hand: the 16 local joint rotations (root first, MANO's order, row-major
/// matrices, as [`ManoOutput::rot_mats_of`] gives them) and the translation (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Local rotation of each joint relative to its parent; joint 0 is the global orientation.
    pub rotations: [Mat3<f64>; NUM_JOINTS],
    /// Translation added to every vertex (MANO's `transl`, or a camera translation).
    pub transl: [f64; 3],
}

impl Frame {
    /// The flat hand at the origin.
    pub fn rest() -> Frame {
        let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        Frame { rotations: [id; NUM_JOINTS], transl: [0.0; 3] }
    }

    /// Hand `b` of a forward pass's output, with translation `transl`.
    pub fn from_output(out: &ManoOutput<f64>, b: usize, transl: [f64; 3]) -> Frame {
        Frame { rotations: *out.rot_mats_of(b), transl }
    }
}

/// What [`to_glb`] needs besides the model and the poses.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// Frames per second of the animation (finite, > 0).
    pub fps: f64,
    /// The axes of the given poses.
    pub axes: Axes,
    /// The mesh's and the scene's name.
    pub name: String,
}

/// The shared betas and the frames of a parameter file's entries (see [`crate::params`]),
/// posed by `layer`: every entry is one frame, with its `transl`.
///
/// # Errors
/// [`ManoError::InvalidParams`] when the list is empty or an entry's betas differ from the
/// first entry's (a glTF file has one rest shape); the forward pass's errors otherwise.
pub fn frames_from_params(layer: &ManoLayer<f64>, entries: &[PoseParams]) -> Result<([f64; NUM_BETAS], Vec<Frame>)> {
    let first = entries
        .first()
        .ok_or_else(|| ManoError::InvalidParams { at: "params".into(), reason: "no entries: at least one pose is needed".into() })?;
    let betas = first.betas10();
    let mut out = ManoOutput::new();
    let mut frames = Vec::with_capacity(entries.len());
    for (i, e) in entries.iter().enumerate() {
        if e.betas10() != betas {
            return Err(ManoError::InvalidParams {
                at: format!("params[{i}].betas"),
                reason: format!(
                    "{:?} differ from params[0]'s {:?}: the frames of one glTF animation share one shape",
                    e.betas10(),
                    betas
                ),
            });
        }
        layer.forward(&e.input(), &mut out).map_err(|err| ManoError::InvalidParams { at: format!("params[{i}]"), reason: err.to_string() })?;
        frames.push(Frame::from_output(&out, 0, e.transl));
    }
    Ok((betas, frames))
}

fn bad_input(name: &'static str, reason: String) -> ManoError {
    ManoError::InvalidInput { name, reason }
}

/// Checks the inputs of [`to_glb`]; every message names the frame and joint at fault.
fn check_inputs(betas: &[f64], frames: &[Frame], options: &ExportOptions) -> Result<()> {
    if !(options.fps.is_finite() && options.fps > 0.0) {
        return Err(bad_input("fps", format!("{} is not a positive frame rate", options.fps)));
    }
    if frames.is_empty() {
        return Err(bad_input("frames", "no frames: at least one pose is needed".into()));
    }
    if betas.len() > NUM_BETAS {
        return Err(bad_input("betas", format!("{} values, expected up to {NUM_BETAS}", betas.len())));
    }
    if let Some((i, b)) = betas.iter().enumerate().find(|(_, b)| !b.is_finite()) {
        return Err(bad_input("betas", format!("betas[{i}] is {b}")));
    }
    for (k, f) in frames.iter().enumerate() {
        if f.transl.iter().any(|x| !x.is_finite()) {
            return Err(bad_input("frames", format!("frame {k}: translation {:?} is not finite", f.transl)));
        }
        for (j, r) in f.rotations.iter().enumerate() {
            if r.iter().flatten().any(|x| !x.is_finite()) {
                return Err(bad_input("frames", format!("frame {k}, joint {j} ({}): the rotation has a non-finite entry", JOINT_NAMES[j])));
            }
            let mut dev: f64 = 0.0;
            for a in 0..3 {
                for b in 0..3 {
                    let dot: f64 = (0..3).map(|i| r[i][a] * r[i][b]).sum();
                    dev = dev.max((dot - if a == b { 1.0 } else { 0.0 }).abs());
                }
            }
            let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1]) - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
                + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
            if dev > ROTATION_TOLERANCE || det <= 0.0 {
                return Err(bad_input(
                    "frames",
                    format!(
                        "frame {k}, joint {j} ({}): not a rotation (max |RᵀR − I| = {dev:.2e}, det = {det:.4}); glTF stores unit quaternions",
                        JOINT_NAMES[j]
                    ),
                ));
            }
        }
    }
    Ok(())
}

fn apply(m: &Mat3<f64>, p: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|r| m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2])
}

/// glTF's `[x, y, z, w]` of a rotation matrix, in float32, unit length.
fn quaternion_xyzw(r: &Mat3<f64>) -> [f32; 4] {
    let [w, x, y, z] = matrix_to_quaternion(r);
    let n = (w * w + x * x + y * y + z * z).sqrt();
    [x / n, y / n, z / n, w / n].map(|v| v as f32)
}

/// The float32 bounds of `data` read as `width`-component elements.
fn bounds(data: &[f32], width: usize) -> (serde_json::Value, serde_json::Value) {
    let mut lo = vec![f32::INFINITY; width];
    let mut hi = vec![f32::NEG_INFINITY; width];
    for chunk in data.chunks_exact(width) {
        for (i, &v) in chunk.iter().enumerate() {
            lo[i] = lo[i].min(v);
            hi[i] = hi[i].max(v);
        }
    }
    (js!(lo), js!(hi))
}

/// The document being built and its binary chunk.
struct Builder {
    root: json::Root,
    buffer: json::Index<json::Buffer>,
    bin: Vec<u8>,
}

impl Builder {
    fn new() -> Builder {
        let mut root = json::Root::default();
        let buffer = root.push(json::Buffer { byte_length: USize64(0), name: None, uri: None, extensions: None, extras: None });
        Builder { root, buffer, bin: Vec::new() }
    }

    /// A buffer view over `bytes` (4-byte aligned in the binary chunk).
    fn view(&mut self, bytes: &[u8], target: Option<json::buffer::Target>) -> json::Index<json::buffer::View> {
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        self.root.push(json::buffer::View {
            buffer: self.buffer,
            byte_length: USize64::from(bytes.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            name: None,
            target: target.map(Valid),
            extensions: None,
            extras: None,
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn accessor(
        &mut self,
        bytes: &[u8],
        count: usize,
        component: json::accessor::ComponentType,
        type_: json::accessor::Type,
        normalized: bool,
        target: Option<json::buffer::Target>,
        bounds: Option<(serde_json::Value, serde_json::Value)>,
    ) -> json::Index<json::Accessor> {
        let view = self.view(bytes, target);
        let (min, max) = match bounds {
            Some((lo, hi)) => (Some(lo), Some(hi)),
            None => (None, None),
        };
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(count),
            component_type: Valid(json::accessor::GenericComponentType(component)),
            type_: Valid(type_),
            min,
            max,
            name: None,
            normalized,
            sparse: None,
            extensions: None,
            extras: None,
        })
    }

    /// Float32 elements of `width` components (1, 3, 4 or 16).
    fn floats(&mut self, data: &[f32], width: usize, target: Option<json::buffer::Target>, with_bounds: bool) -> json::Index<json::Accessor> {
        use json::accessor::Type;
        let type_ = match width {
            1 => Type::Scalar,
            3 => Type::Vec3,
            4 => Type::Vec4,
            16 => Type::Mat4,
            _ => unreachable!("no accessor of width {width} is written"),
        };
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        let b = with_bounds.then(|| bounds(data, width));
        self.accessor(&bytes, data.len() / width, json::accessor::ComponentType::F32, type_, false, target, b)
    }

    /// The GLB container: header, JSON chunk (space-padded), BIN chunk (zero-padded).
    fn finish(mut self) -> Result<Vec<u8>> {
        self.root.buffers[self.buffer.value()].byte_length = USize64::from(self.bin.len());
        let mut text = self.root.to_vec().map_err(|e| bad_input("glTF document", e.to_string()))?;
        while text.len() % 4 != 0 {
            text.push(b' ');
        }
        let total = 12 + 8 + text.len() + 8 + self.bin.len();
        let total32 = u32::try_from(total).map_err(|_| bad_input("frames", format!("the file would be {total} bytes, over GLB's 4 GiB")))?;
        let mut glb = Vec::with_capacity(total);
        glb.extend_from_slice(b"glTF");
        glb.extend_from_slice(&2u32.to_le_bytes());
        glb.extend_from_slice(&total32.to_le_bytes());
        glb.extend_from_slice(&(text.len() as u32).to_le_bytes());
        glb.extend_from_slice(b"JSON");
        glb.extend_from_slice(&text);
        glb.extend_from_slice(&(self.bin.len() as u32).to_le_bytes());
        glb.extend_from_slice(b"BIN\0");
        glb.extend_from_slice(&self.bin);
        Ok(glb)
    }
}

fn raw(value: serde_json::Value) -> json::Extras {
    Some(serde_json::value::to_raw_value(&value).expect("a serde_json::Value always serialises"))
}

/// Row-major 3x4 `[m | t]` as glTF's column-major 4x4.
fn column_major(m: &Mat3<f64>, t: [f64; 3]) -> [f32; 16] {
    let mut out = [0.0f32; 16];
    for c in 0..3 {
        for r in 0..3 {
            out[c * 4 + r] = m[r][c] as f32;
        }
    }
    for r in 0..3 {
        out[12 + r] = t[r] as f32;
    }
    out[15] = 1.0;
    out
}

/// Skin influences of one vertex, largest first, as float32 weights summing to 1.
fn influences(row: &[f64]) -> Vec<(u8, f32)> {
    let mut inf: Vec<(u8, f64)> = row.iter().enumerate().filter(|(_, &w)| w as f32 != 0.0).map(|(j, &w)| (j as u8, w)).collect();
    inf.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let total: f64 = inf.iter().map(|x| x.1).sum();
    let mut out: Vec<(u8, f32)> = inf.iter().map(|&(j, w)| (j, (w / total) as f32)).collect();
    // Rounding to float32 leaves the sum a few ulp off 1; the largest weight takes the rest.
    if let Some(first) = out.first().map(|x| x.1) {
        let rest: f64 = out[1..].iter().map(|x| x.1 as f64).sum();
        out[0].1 = (1.0 - rest) as f32;
        debug_assert!((out[0].1 - first).abs() < 1e-5);
    }
    out
}

/// The `.glb` bytes of `model` with shape `betas` (up to 10 values), animated over `frames`.
///
/// # Errors
/// [`ManoError::InvalidInput`] for a frame rate that is not positive and finite, no frames,
/// non-finite betas, translations or rotations, or a rotation that is not one (see
/// [`ROTATION_TOLERANCE`]); [`ManoError::InvalidValue`] when the model is invalid.
pub fn to_glb(model: &ManoModel, betas: &[f64], frames: &[Frame], options: &ExportOptions) -> Result<Vec<u8>> {
    use json::accessor::{ComponentType, Type};
    use json::buffer::Target;
    check_inputs(betas, frames, options)?;
    let layer = ManoLayer::<f64>::new(model)?;
    let n_frames = frames.len();
    let c = options.axes.matrix();

    // The forward pass of every frame, without translation: the joint transforms G_j and the
    // posed fingertip vertices (the tip nodes' offsets).
    let mut go = Vec::with_capacity(n_frames * 9);
    let mut hp = Vec::with_capacity(n_frames * 135);
    let mut all_betas = Vec::with_capacity(n_frames * NUM_BETAS);
    let mut b10 = [0.0; NUM_BETAS];
    b10[..betas.len()].copy_from_slice(betas);
    for f in frames {
        go.extend(f.rotations[0].iter().flatten());
        hp.extend(f.rotations[1..].iter().flatten().flatten());
        all_betas.extend(b10);
    }
    let mut out = ManoOutput::new();
    let input = ManoInput {
        batch: n_frames,
        global_orient: Rotations::Matrix(&go),
        hand_pose: HandPose::Rotations(Rotations::Matrix(&hp)),
        betas: &all_betas,
        transl: None,
        flat_hand_mean: true,
    };
    layer.forward(&input, &mut out)?;
    let rest_joints = *out.rest_joints_of(0);
    let v_shaped = model.shaped_vertices(&b10);

    let mut g = Builder::new();
    g.root.asset = json::Asset {
        copyright: None,
        generator: Some(format!("mano::gltf {}", env!("CARGO_PKG_VERSION"))),
        min_version: None,
        version: "2.0".into(),
        extensions: None,
        extras: None,
    };

    // Mesh data, in the file's axes.
    let positions: Vec<[f64; 3]> = v_shaped.iter().map(|&p| apply(&c, p)).collect();
    let pos32: Vec<f32> = positions.iter().flatten().map(|&x| x as f32).collect();
    let pos_acc = g.floats(&pos32, 3, Some(Target::ArrayBuffer), true);
    let normals: Vec<f32> = vertex_normals(&positions, &model.faces)
        .into_iter()
        .flat_map(|n| if n == [0.0; 3] { [0.0, 0.0, 1.0] } else { n.map(|x| x as f32) })
        .collect();
    let normal_acc = g.floats(&normals, 3, Some(Target::ArrayBuffer), false);
    let index_bytes: Vec<u8> = model.faces.iter().flatten().flat_map(|&i| (i as u16).to_le_bytes()).collect();
    let index_acc = g.accessor(&index_bytes, model.faces.len() * 3, ComponentType::U16, Type::Scalar, false, Some(Target::ElementArrayBuffer), None);

    let rows: Vec<Vec<(u8, f32)>> = model.weights.chunks_exact(NUM_JOINTS).map(influences).collect();
    let n_sets = rows.iter().map(Vec::len).max().unwrap_or(1).div_ceil(4).max(1);
    let mut attributes = BTreeMap::new();
    attributes.insert(Valid(json::mesh::Semantic::Positions), pos_acc);
    attributes.insert(Valid(json::mesh::Semantic::Normals), normal_acc);
    for set in 0..n_sets {
        let mut joints = Vec::with_capacity(NUM_VERTS * 4);
        let mut weights = Vec::with_capacity(NUM_VERTS * 4);
        for row in &rows {
            for k in 4 * set..4 * set + 4 {
                let (j, w) = row.get(k).copied().unwrap_or((0, 0.0));
                joints.push(j);
                weights.push(w);
            }
        }
        let joints_acc = g.accessor(&joints, NUM_VERTS, ComponentType::U8, Type::Vec4, false, Some(Target::ArrayBuffer), None);
        let weights_acc = g.floats(&weights, 4, Some(Target::ArrayBuffer), false);
        attributes.insert(Valid(json::mesh::Semantic::Joints(set as u32)), joints_acc);
        attributes.insert(Valid(json::mesh::Semantic::Weights(set as u32)), weights_acc);
    }

    let mut targets = Vec::with_capacity(NUM_POSE_FEATURES);
    let mut target_names = Vec::with_capacity(NUM_POSE_FEATURES);
    for p in 0..NUM_POSE_FEATURES {
        let d: Vec<f32> = (0..NUM_VERTS)
            .flat_map(|v| {
                let col = [0, 1, 2].map(|k| model.posedirs[(v * 3 + k) * NUM_POSE_FEATURES + p]);
                apply(&c, col).map(|x| x as f32)
            })
            .collect();
        let acc = g.floats(&d, 3, Some(Target::ArrayBuffer), true);
        targets.push(json::mesh::MorphTarget { positions: Some(acc), normals: None, tangents: None });
        let (j, r, col) = (p / 9 + 1, (p % 9) / 3, p % 3);
        target_names.push(format!("{}_R{r}{col}", JOINT_NAMES[j]));
    }

    let morph_weights = |b: usize| -> Vec<f32> {
        let r = out.rot_mats_of(b);
        (0..NUM_POSE_FEATURES)
            .map(|p| {
                let (j, row, col) = (p / 9 + 1, (p % 9) / 3, p % 3);
                (r[j][row][col] - if row == col { 1.0 } else { 0.0 }) as f32
            })
            .collect()
    };

    let material = g.root.push(json::Material {
        name: Some("skin".into()),
        pbr_metallic_roughness: json::material::PbrMetallicRoughness {
            base_color_factor: json::material::PbrBaseColorFactor([0.80, 0.62, 0.52, 1.0]),
            metallic_factor: json::material::StrengthFactor(0.0),
            roughness_factor: json::material::StrengthFactor(0.7),
            ..Default::default()
        },
        ..Default::default()
    });
    let mesh = g.root.push(json::Mesh {
        name: Some(options.name.clone()),
        primitives: vec![json::mesh::Primitive {
            attributes,
            indices: Some(index_acc),
            material: Some(material),
            mode: Valid(json::mesh::Mode::Triangles),
            targets: Some(targets),
            extensions: None,
            extras: None,
        }],
        weights: Some(morph_weights(0)),
        extensions: None,
        extras: raw(js!({ "targetNames": target_names })),
    });

    // Nodes: 0 the axes root, 1 + j the joints, 17 + t the fingertips, 22 the skinned mesh.
    let joint_node = |j: usize| json::Index::<json::Node>::new(1 + j as u32);
    let tip_node = |t: usize| json::Index::<json::Node>::new(1 + (NUM_JOINTS + t) as u32);
    let n_nodes = 1 + NUM_JOINTS + 5;
    let axes_rotation = match options.axes {
        Axes::Model => None,
        Axes::Camera => Some(json::scene::UnitQuaternion([1.0, 0.0, 0.0, 0.0])),
    };
    g.root.push(json::Node {
        name: Some(if options.axes == Axes::Camera { "camera_to_gltf" } else { "hand" }.into()),
        rotation: axes_rotation,
        children: Some(vec![joint_node(0)]),
        ..Default::default()
    });

    // Per-frame channel values.
    let mut quats: Vec<Vec<f32>> = (0..NUM_JOINTS).map(|_| Vec::with_capacity(n_frames * 4)).collect();
    let mut root_t = Vec::with_capacity(n_frames * 3);
    let mut tip_t: Vec<Vec<f32>> = (0..5).map(|_| Vec::with_capacity(n_frames * 3)).collect();
    let mut weights = Vec::with_capacity(n_frames * NUM_POSE_FEATURES);
    for (b, f) in frames.iter().enumerate() {
        for j in 0..NUM_JOINTS {
            let mut q = quaternion_xyzw(&f.rotations[j]);
            // Keep consecutive keyframes on the same side of the sphere, so slerp between
            // them takes the short way whatever the consumer does.
            if b > 0 {
                let prev = &quats[j][(b - 1) * 4..b * 4];
                if (0..4).map(|i| prev[i] * q[i]).sum::<f32>() < 0.0 {
                    q = q.map(|x| -x);
                }
            }
            quats[j].extend(q);
        }
        root_t.extend([0, 1, 2].map(|k| (rest_joints[0][k] + f.transl[k]) as f32));
        let gt = out.global_transforms_of(b);
        let verts = out.vertices_of(b);
        for (t, (&vid, &parent)) in FINGERTIP_VERTEX_IDS.iter().zip(&TIP_PARENTS).enumerate() {
            let a = &gt[parent];
            let d = [0, 1, 2].map(|k| verts[vid * 3 + k] - a[k][3]);
            // The tip in its parent joint's frame: R_parentᵀ (tip − t_parent).
            tip_t[t].extend([0, 1, 2].map(|k| (a[0][k] * d[0] + a[1][k] * d[1] + a[2][k] * d[2]) as f32));
        }
        weights.extend(morph_weights(b));
    }

    for j in 0..NUM_JOINTS {
        let translation = if j == 0 {
            [root_t[0], root_t[1], root_t[2]]
        } else {
            let p = PARENTS[j] as usize;
            [0, 1, 2].map(|k| (rest_joints[j][k] - rest_joints[p][k]) as f32)
        };
        let mut children: Vec<_> = (1..NUM_JOINTS).filter(|&i| PARENTS[i] as usize == j).map(joint_node).collect();
        children.extend(TIP_PARENTS.iter().enumerate().filter(|(_, &p)| p == j).map(|(t, _)| tip_node(t)));
        g.root.push(json::Node {
            name: Some(JOINT_NAMES[j].into()),
            translation: Some(translation),
            rotation: Some(json::scene::UnitQuaternion([quats[j][0], quats[j][1], quats[j][2], quats[j][3]])),
            children: (!children.is_empty()).then_some(children),
            ..Default::default()
        });
    }
    for t in 0..5 {
        g.root.push(json::Node { name: Some(TIP_NAMES[t].into()), translation: Some([tip_t[t][0], tip_t[t][1], tip_t[t][2]]), ..Default::default() });
    }

    // Inverse bind matrices: inverse(C · T(rest point)) = T(−rest point) · Cᵀ, i.e.
    // x ↦ Cᵀ x − rest point (the mesh data are stored in the file's axes, C v).
    let ct = [0, 1, 2].map(|r| [0, 1, 2].map(|k| c[k][r]));
    let ibm_of = |p: [f64; 3]| column_major(&ct, p.map(|x| -x));
    let mut ibm = Vec::with_capacity((NUM_JOINTS + 5) * 16);
    for j in 0..NUM_JOINTS {
        ibm.extend(ibm_of(rest_joints[j]));
    }
    for &vid in &FINGERTIP_VERTEX_IDS {
        ibm.extend(ibm_of(v_shaped[vid]));
    }
    let ibm_acc = g.floats(&ibm, 16, None, false);
    let skin = g.root.push(json::Skin {
        name: Some("mano".into()),
        inverse_bind_matrices: Some(ibm_acc),
        joints: (0..NUM_JOINTS).map(joint_node).chain((0..5).map(tip_node)).collect(),
        skeleton: Some(joint_node(0)),
        extensions: None,
        extras: None,
    });
    let mesh_node = g.root.push(json::Node { name: Some(format!("{}_mesh", options.name)), mesh: Some(mesh), skin: Some(skin), ..Default::default() });
    debug_assert_eq!(mesh_node.value(), n_nodes);

    // The animation.
    let times: Vec<f32> = (0..n_frames).map(|k| (k as f64 / options.fps) as f32).collect();
    if times.windows(2).any(|w| w[1] <= w[0]) {
        return Err(bad_input("fps", format!("{} frames per second gives keyframe times that float32 cannot tell apart", options.fps)));
    }
    let input = g.floats(&times, 1, None, true);
    let mut samplers = Vec::new();
    let mut channels = Vec::new();
    let mut add = |g: &mut Builder, data: &[f32], width: usize, node: json::Index<json::Node>, path: json::animation::Property| {
        let output = g.floats(data, width, None, false);
        let sampler = json::Index::new(samplers.len() as u32);
        samplers.push(json::animation::Sampler {
            input,
            interpolation: Valid(json::animation::Interpolation::Linear),
            output,
            extensions: None,
            extras: None,
        });
        channels.push(json::animation::Channel {
            sampler,
            target: json::animation::Target { node, path: Valid(path), extensions: None, extras: None },
            extensions: None,
            extras: None,
        });
    };
    use json::animation::Property;
    add(&mut g, &root_t, 3, joint_node(0), Property::Translation);
    for j in 0..NUM_JOINTS {
        add(&mut g, &quats[j], 4, joint_node(j), Property::Rotation);
    }
    for t in 0..5 {
        add(&mut g, &tip_t[t], 3, tip_node(t), Property::Translation);
    }
    add(&mut g, &weights, 1, mesh_node, Property::MorphTargetWeights);
    g.root.push(json::Animation { name: Some("mano".into()), channels, samplers, extensions: None, extras: None });

    let side = match model.side {
        Side::Right => "right",
        Side::Left => "left",
    };
    let keypoint_nodes: Vec<&str> =
        crate::model::MANO_TO_OPENPOSE.iter().map(|&i| if i < NUM_JOINTS { JOINT_NAMES[i] } else { TIP_NAMES[i - NUM_JOINTS] }).collect();
    let scene = g.root.push(json::Scene {
        name: Some(options.name.clone()),
        nodes: vec![json::Index::new(0), mesh_node],
        extensions: None,
        extras: raw(js!({ "mano": {
            "side": side,
            "units": "metres",
            "axes": options.axes,
            "axes_description": options.axes.description(),
            "betas": b10,
            "fps": options.fps,
            "frames": n_frames,
            "joints": JOINT_NAMES,
            "keypoints_openpose": keypoint_nodes,
            "morph_targets": "target 9*(j-1)+3*r+c is the pose corrective of entry (r, c) of R_j - I for MANO joint j = 1..15; its weight is that entry",
        }})),
    });
    g.root.scene = Some(scene);
    g.finish()
}

/// [`to_glb`], written to `path` through a temporary file and a rename: on error nothing is
/// written.
///
/// # Errors
/// Those of [`to_glb`], and [`ManoError::Write`] when the file cannot be written.
pub fn write_glb(path: impl AsRef<Path>, model: &ManoModel, betas: &[f64], frames: &[Frame], options: &ExportOptions) -> Result<()> {
    let bytes = to_glb(model, betas, frames, options)?;
    outfile::write(path.as_ref(), &bytes)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn influences_keep_every_weight_and_sum_to_one() {
        let mut row = [0.0; NUM_JOINTS];
        row[3] = 0.1;
        row[0] = 0.5;
        row[7] = 0.25;
        row[9] = 0.05;
        row[11] = 0.1;
        let inf = influences(&row);
        assert_eq!(inf.iter().map(|x| x.0).collect::<Vec<_>>(), [0, 7, 3, 11, 9]);
        let sum: f64 = inf.iter().map(|x| x.1 as f64).sum();
        assert!((sum - 1.0).abs() < 1e-7, "{sum}");
    }

    #[test]
    fn bad_inputs_are_named() {
        let model = ManoModel::builtin(Side::Right);
        let opts = ExportOptions { fps: 0.0, axes: Axes::Model, name: "h".into() };
        let e = to_glb(&model, &[], &[Frame::rest()], &opts).unwrap_err().to_string();
        assert!(e.contains("fps") && e.contains("positive"), "{e}");
        let opts = ExportOptions { fps: 30.0, ..opts };
        let e = to_glb(&model, &[], &[], &opts).unwrap_err().to_string();
        assert!(e.contains("no frames"), "{e}");
        let mut f = Frame::rest();
        f.rotations[4][1][1] = f64::NAN;
        let e = to_glb(&model, &[], &[Frame::rest(), f], &opts).unwrap_err().to_string();
        assert!(e.contains("frame 1, joint 4 (middle1)") && e.contains("non-finite"), "{e}");
        let mut f = Frame::rest();
        f.rotations[2][0][0] = 2.0;
        let e = to_glb(&model, &[], &[f], &opts).unwrap_err().to_string();
        assert!(e.contains("not a rotation"), "{e}");
        let mut f = Frame::rest();
        f.transl[2] = f64::INFINITY;
        let e = to_glb(&model, &[], &[f], &opts).unwrap_err().to_string();
        assert!(e.contains("translation"), "{e}");
        let e = to_glb(&model, &[f64::NAN], &[Frame::rest()], &opts).unwrap_err().to_string();
        assert!(e.contains("betas[0] is NaN"), "{e}");
    }
}
