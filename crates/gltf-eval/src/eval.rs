//! Scene evaluation: node hierarchy ("Nodes and Hierarchy", "Transformations"), animation
//! overrides, morph targets ("Morph Targets", "Applying Morph Data") and skinning ("Skins",
//! "Skinned Mesh Primitives").

use std::collections::BTreeSet;

use gltf::json::accessor::{ComponentType, Type};
use gltf::json::mesh::{Mode, Semantic};
use gltf::json::validation::Checked;

use crate::accessor::{component_name, type_name, Data};
use crate::animation::Path;
use crate::math::{self, Mat4};
use crate::{Document, EvalError, Evaluated, EvaluatedNode, EvaluatedPrimitive};

/// How far a node matrix's or an inverse bind matrix's fourth row may be from `0 0 0 1`.
const AFFINE_TOLERANCE: f64 = 1e-6;

/// A node's local transform before it is turned into a matrix.
#[derive(Clone, Copy, Debug)]
enum Local {
    Matrix(Mat4),
    Trs {
        t: [f64; 3],
        r: [f64; 4],
        s: [f64; 3],
    },
}

fn widen<const N: usize>(v: [f32; N]) -> [f64; N] {
    v.map(f64::from)
}

fn bottom_row_is_affine(m: &Mat4) -> bool {
    let row = m[3];
    row[0].abs() <= AFFINE_TOLERANCE
        && row[1].abs() <= AFFINE_TOLERANCE
        && row[2].abs() <= AFFINE_TOLERANCE
        && (row[3] - 1.0).abs() <= AFFINE_TOLERANCE
}

/// The matrix stored column-major in element `i` of a `MAT4` accessor.
fn mat4_element(data: &Data, i: usize) -> Mat4 {
    let e = data.element(i);
    math::from_column_major(&std::array::from_fn(|k| e[k]))
}

/// Which skin drives a primitive, and the skin's joint matrices `M_j · B_j`.
struct Skinning {
    skin: usize,
    joint_matrices: Vec<Mat4>,
}

impl Document {
    /// Evaluates the default scene (`scene`, or scene 0 when none is marked) at rest (`None`: the
    /// nodes' stored TRS / matrix and stored morph weights) or with animation `a` sampled at `t`
    /// seconds (`Some((a, t))`), whose channels override the nodes' stored translation, rotation,
    /// scale and weights.
    pub fn evaluate(&self, animation: Option<(usize, f32)>) -> Result<Evaluated, EvalError> {
        let root = &self.root;
        let nodes = &root.nodes;
        let n = nodes.len();

        let scene_index = match root.scene {
            Some(s) => s.value(),
            None if root.scenes.is_empty() => return Err(EvalError::NoScene),
            None => 0,
        };
        let scene = root
            .scenes
            .get(scene_index)
            .ok_or_else(|| EvalError::IndexOutOfRange {
                kind: "scene",
                index: scene_index,
                count: root.scenes.len(),
                referrer: "the document's scene property".into(),
            })?;

        // The hierarchy: every node has at most one parent.
        let mut parent: Vec<Option<usize>> = vec![None; n];
        for (i, node) in nodes.iter().enumerate() {
            for child in node.children.iter().flatten() {
                let c = child.value();
                if c >= n {
                    return Err(EvalError::IndexOutOfRange {
                        kind: "node",
                        index: c,
                        count: n,
                        referrer: format!("the children of node {i}"),
                    });
                }
                if c == i {
                    return Err(EvalError::Node {
                        node: i,
                        reason: "it lists itself as a child".into(),
                    });
                }
                if let Some(p) = parent[c] {
                    return Err(EvalError::Node {
                        node: c,
                        reason: format!("it is a child of both node {p} and node {i}"),
                    });
                }
                parent[c] = Some(i);
            }
        }

        // Stored local transforms.
        let mut locals = Vec::with_capacity(n);
        for (i, node) in nodes.iter().enumerate() {
            let err = |reason: String| EvalError::Node { node: i, reason };
            let local = match node.matrix {
                Some(m) => {
                    if node.translation.is_some() || node.rotation.is_some() || node.scale.is_some()
                    {
                        return Err(err(
                            "it has both a matrix and translation / rotation / scale".into(),
                        ));
                    }
                    let m = widen(m);
                    if m.iter().any(|v| !v.is_finite()) {
                        return Err(err("its matrix is not finite".into()));
                    }
                    let m = math::from_column_major(&m);
                    if !bottom_row_is_affine(&m) {
                        return Err(err(format!(
                            "its matrix's fourth row is {:?}, not [0, 0, 0, 1]",
                            m[3]
                        )));
                    }
                    Local::Matrix(m)
                }
                None => {
                    let t = widen(node.translation.unwrap_or([0.0; 3]));
                    let r = widen(node.rotation.map_or([0.0, 0.0, 0.0, 1.0], |q| q.0));
                    let s = widen(node.scale.unwrap_or([1.0; 3]));
                    if t.iter().chain(&r).chain(&s).any(|v| !v.is_finite()) {
                        return Err(err(
                            "its translation, rotation or scale is not finite".into()
                        ));
                    }
                    Local::Trs { t, r, s }
                }
            };
            locals.push(local);
        }

        // Animation overrides.
        let mut animated_weights: Vec<Option<Vec<f64>>> = vec![None; n];
        if let Some((a, time)) = animation {
            if !time.is_finite() {
                return Err(EvalError::BadTime { time });
            }
            for channel in self.channels(a)? {
                let value = channel
                    .track
                    .sample(f64::from(time), channel.path == Path::Rotation)
                    .ok_or_else(|| EvalError::Channel {
                        animation: a,
                        channel: channel.index,
                        reason: format!(
                            "its CUBICSPLINE rotation at time {time} is the zero quaternion"
                        ),
                    })?;
                match (&mut locals[channel.node], channel.path) {
                    (Local::Trs { t, .. }, Path::Translation) => {
                        *t = [value[0], value[1], value[2]]
                    }
                    (Local::Trs { r, .. }, Path::Rotation) => {
                        *r = [value[0], value[1], value[2], value[3]]
                    }
                    (Local::Trs { s, .. }, Path::Scale) => *s = [value[0], value[1], value[2]],
                    (_, Path::Weights) => animated_weights[channel.node] = Some(value),
                    // `channels` refuses TRS channels on matrix nodes.
                    (Local::Matrix(_), _) => {}
                }
            }
        }
        let locals: Vec<Mat4> = locals
            .iter()
            .map(|l| match *l {
                Local::Matrix(m) => m,
                Local::Trs { t, r, s } => math::from_trs(t, r, s),
            })
            .collect();

        // World transforms along the scene's hierarchy.
        let mut world: Vec<Option<Mat4>> = vec![None; n];
        for r in &scene.nodes {
            let r = r.value();
            if r >= n {
                return Err(EvalError::IndexOutOfRange {
                    kind: "node",
                    index: r,
                    count: n,
                    referrer: format!("scene {scene_index}"),
                });
            }
            if let Some(p) = parent[r] {
                return Err(EvalError::Scene {
                    scene: scene_index,
                    reason: format!("its root node {r} is a child of node {p}"),
                });
            }
            if world[r].is_some() {
                return Err(EvalError::Scene {
                    scene: scene_index,
                    reason: format!("it lists node {r} twice"),
                });
            }
            world[r] = Some(locals[r]);
            let mut stack = vec![r];
            while let Some(i) = stack.pop() {
                let Some(wi) = world[i] else { continue };
                for child in nodes[i].children.iter().flatten() {
                    let c = child.value();
                    world[c] = Some(math::mul(&wi, &locals[c]));
                    stack.push(c);
                }
            }
        }

        let mut primitives = Vec::new();
        for i in 0..n {
            if let (Some(wi), Some(_)) = (world[i], nodes[i].mesh) {
                self.evaluate_mesh_node(
                    i,
                    &wi,
                    &world,
                    animated_weights[i].take(),
                    &mut primitives,
                )?;
            }
        }
        let nodes = nodes
            .iter()
            .zip(world)
            .map(|(node, w)| {
                w.map(|world| EvaluatedNode {
                    name: node.name.clone(),
                    world,
                })
            })
            .collect();
        Ok(Evaluated { nodes, primitives })
    }

    /// The joint matrices `M_j · B_j` of skin `s` (the joint's world transform times its inverse
    /// bind matrix).
    fn skinning(
        &self,
        s: usize,
        node: usize,
        world: &[Option<Mat4>],
    ) -> Result<Skinning, EvalError> {
        let skins = &self.root.skins;
        let skin = skins.get(s).ok_or_else(|| EvalError::IndexOutOfRange {
            kind: "skin",
            index: s,
            count: skins.len(),
            referrer: format!("node {node}"),
        })?;
        let err = |reason: String| EvalError::Skin { skin: s, reason };
        if skin.joints.is_empty() {
            return Err(err("it has no joints".into()));
        }
        let ibms = match skin.inverse_bind_matrices {
            Some(acc) => {
                let acc = acc.value();
                let data = self.read_accessor(acc, &format!("skin {s} inverseBindMatrices"))?;
                if data.ty != Type::Mat4 || data.component != ComponentType::F32 {
                    return Err(err(format!(
                        "inverseBindMatrices accessor {acc} is {} {}, not float32 MAT4",
                        component_name(data.component, data.normalized),
                        type_name(data.ty)
                    )));
                }
                if data.count() < skin.joints.len() {
                    return Err(err(format!(
                        "inverseBindMatrices accessor {acc} has {} matrices for {} joints",
                        data.count(),
                        skin.joints.len()
                    )));
                }
                let mut ibms = Vec::with_capacity(skin.joints.len());
                for j in 0..skin.joints.len() {
                    let m = mat4_element(&data, j);
                    if !bottom_row_is_affine(&m) {
                        return Err(err(format!(
                            "inverse bind matrix {j}'s fourth row is {:?}, not [0, 0, 0, 1]",
                            m[3]
                        )));
                    }
                    ibms.push(m);
                }
                ibms
            }
            None => vec![math::IDENTITY; skin.joints.len()],
        };
        let mut joint_matrices = Vec::with_capacity(skin.joints.len());
        for (j, (joint, ibm)) in skin.joints.iter().zip(&ibms).enumerate() {
            let jn = joint.value();
            let w = world
                .get(jn)
                .ok_or_else(|| EvalError::IndexOutOfRange {
                    kind: "node",
                    index: jn,
                    count: world.len(),
                    referrer: format!("skin {s} joint {j}"),
                })?
                .ok_or_else(|| {
                    err(format!(
                        "joint {j} (node {jn}) is not in the evaluated scene"
                    ))
                })?;
            joint_matrices.push(math::mul(&w, ibm));
        }
        Ok(Skinning {
            skin: s,
            joint_matrices,
        })
    }

    /// Evaluates every primitive of the mesh of node `i` (which has world transform `wi`) into
    /// `out`.
    fn evaluate_mesh_node(
        &self,
        i: usize,
        wi: &Mat4,
        world: &[Option<Mat4>],
        animated_weights: Option<Vec<f64>>,
        out: &mut Vec<EvaluatedPrimitive>,
    ) -> Result<(), EvalError> {
        let node = &self.root.nodes[i];
        let Some(mesh_ref) = node.mesh else {
            return Ok(());
        };
        let m = mesh_ref.value();
        let meshes = &self.root.meshes;
        let mesh = meshes.get(m).ok_or_else(|| EvalError::IndexOutOfRange {
            kind: "mesh",
            index: m,
            count: meshes.len(),
            referrer: format!("node {i}"),
        })?;
        let merr = |reason: String| EvalError::Mesh { mesh: m, reason };
        if mesh.primitives.is_empty() {
            return Err(merr("it has no primitives".into()));
        }

        // The mesh's number of morph targets is that of its first primitive with targets.
        let mut target_count: Option<(usize, usize)> = None;
        for (p, prim) in mesh.primitives.iter().enumerate() {
            let count = prim.targets.as_ref().map_or(0, Vec::len);
            if count == 0 {
                continue;
            }
            match target_count {
                None => target_count = Some((p, count)),
                Some((first, c)) if c != count => {
                    return Err(merr(format!(
                        "primitive {first} has {c} morph targets but primitive {p} has {count}"
                    )))
                }
                Some(_) => {}
            }
        }
        let target_count = target_count.map_or(0, |(_, c)| c);
        let weights: Vec<f64> = if let Some(w) = animated_weights {
            w
        } else if let Some(w) = &node.weights {
            if w.len() != target_count {
                return Err(EvalError::Node {
                    node: i,
                    reason: format!(
                        "it has {} weights but mesh {m} has {target_count} morph targets",
                        w.len()
                    ),
                });
            }
            w.iter().map(|&v| f64::from(v)).collect()
        } else if let Some(w) = &mesh.weights {
            if w.len() != target_count {
                return Err(merr(format!(
                    "it has {} weights but {target_count} morph targets",
                    w.len()
                )));
            }
            w.iter().map(|&v| f64::from(v)).collect()
        } else {
            vec![0.0; target_count]
        };
        if weights.iter().any(|w| !w.is_finite()) {
            return Err(EvalError::Node {
                node: i,
                reason: format!("its morph weights {weights:?} are not finite"),
            });
        }

        let skinning = match node.skin {
            Some(s) => Some(self.skinning(s.value(), i, world)?),
            None => None,
        };
        for (p, prim) in mesh.primitives.iter().enumerate() {
            out.push(self.evaluate_primitive(i, m, p, prim, &weights, wi, skinning.as_ref())?);
        }
        Ok(())
    }

    /// Morphs, skins (or transforms) and assembles one primitive.
    fn evaluate_primitive(
        &self,
        node: usize,
        m: usize,
        p: usize,
        prim: &gltf::json::mesh::Primitive,
        weights: &[f64],
        wi: &Mat4,
        skinning: Option<&Skinning>,
    ) -> Result<EvaluatedPrimitive, EvalError> {
        let perr = |reason: String| EvalError::Primitive {
            mesh: m,
            primitive: p,
            reason,
        };
        match prim.mode {
            Checked::Valid(Mode::Triangles) => {}
            Checked::Valid(other) => {
                return Err(perr(format!(
                "its mode {} ({other:?}) is not TRIANGLES (4); only triangle lists are evaluated",
                other.as_gl_enum()
            )))
            }
            Checked::Invalid => {
                return Err(perr("its mode is not a glTF 2.0 primitive mode".into()))
            }
        }
        let attribute = |semantic: Semantic| {
            prim.attributes
                .get(&Checked::Valid(semantic))
                .map(|a| a.value())
        };
        let read = |acc: usize, what: &str| {
            self.read_accessor(acc, &format!("mesh {m} primitive {p} {what}"))
        };
        let check_vec3_f32 = |data: &Data, acc: usize, what: &str| {
            if data.ty == Type::Vec3 && data.component == ComponentType::F32 {
                Ok(())
            } else {
                Err(perr(format!(
                    "{what} accessor {acc} is {} {}, not float32 VEC3",
                    component_name(data.component, data.normalized),
                    type_name(data.ty)
                )))
            }
        };

        let pos_acc = attribute(Semantic::Positions)
            .ok_or_else(|| perr("it has no POSITION attribute".into()))?;
        let base = read(pos_acc, "attribute POSITION")?;
        check_vec3_f32(&base, pos_acc, "POSITION")?;
        let count = base.count();
        let mut positions: Vec<[f64; 3]> = (0..count)
            .map(|v| {
                let e = base.element(v);
                [e[0], e[1], e[2]]
            })
            .collect();

        // Morph targets: A' = A + sum_m W_m * dA_m.
        if let Some(targets) = prim.targets.as_ref().filter(|t| !t.is_empty()) {
            if targets.len() != weights.len() {
                return Err(perr(format!(
                    "it has {} morph targets but {} weights",
                    targets.len(),
                    weights.len()
                )));
            }
            for (k, target) in targets.iter().enumerate() {
                let Some(acc) = target.positions else {
                    continue;
                };
                let acc = acc.value();
                let what = format!("target {k} POSITION");
                let delta = read(acc, &what)?;
                check_vec3_f32(&delta, acc, &what)?;
                if delta.count() != count {
                    return Err(perr(format!(
                        "{what} accessor {acc} has {} elements for {count} vertices",
                        delta.count()
                    )));
                }
                let w = weights[k];
                for (v, pos) in positions.iter_mut().enumerate() {
                    let d = delta.element(v);
                    for c in 0..3 {
                        pos[c] += w * d[c];
                    }
                }
            }
        }

        // Skinning, when the node has a skin and the primitive has skinning attributes.
        let mut sets_j = BTreeSet::new();
        let mut sets_w = BTreeSet::new();
        for key in prim.attributes.keys() {
            match key {
                Checked::Valid(Semantic::Joints(set)) => {
                    sets_j.insert(*set);
                }
                Checked::Valid(Semantic::Weights(set)) => {
                    sets_w.insert(*set);
                }
                _ => {}
            }
        }
        let skin = skinning.filter(|_| !sets_j.is_empty() || !sets_w.is_empty());
        if let Some(skinning) = skin {
            if sets_j != sets_w {
                return Err(perr(format!(
                    "its JOINTS_n sets {sets_j:?} and WEIGHTS_n sets {sets_w:?} differ"
                )));
            }
            if sets_j.iter().copied().ne(0..sets_j.len() as u32) {
                return Err(perr(format!(
                    "its JOINTS_n / WEIGHTS_n sets {sets_j:?} do not run 0, 1, 2, ..."
                )));
            }
            let joints = &skinning.joint_matrices;
            let mut skinned = vec![[0.0f64; 4]; count];
            let mut any_weight = vec![false; count];
            for &set in &sets_j {
                let j_acc = attribute(Semantic::Joints(set)).unwrap_or_default();
                let w_acc = attribute(Semantic::Weights(set)).unwrap_or_default();
                let jd = read(j_acc, &format!("attribute JOINTS_{set}"))?;
                let wd = read(w_acc, &format!("attribute WEIGHTS_{set}"))?;
                if jd.ty != Type::Vec4
                    || !matches!(jd.component, ComponentType::U8 | ComponentType::U16)
                    || jd.normalized
                {
                    return Err(perr(format!(
                        "JOINTS_{set} accessor {j_acc} is {} {}, not uint8 / uint16 VEC4",
                        component_name(jd.component, jd.normalized),
                        type_name(jd.ty)
                    )));
                }
                let weights_ok = match wd.component {
                    ComponentType::F32 => true,
                    ComponentType::U8 | ComponentType::U16 => wd.normalized,
                    _ => false,
                };
                if wd.ty != Type::Vec4 || !weights_ok {
                    return Err(perr(format!(
                        "WEIGHTS_{set} accessor {w_acc} is {} {}, \
                         not float32 / unorm8 / unorm16 VEC4",
                        component_name(wd.component, wd.normalized),
                        type_name(wd.ty)
                    )));
                }
                if jd.count() != count || wd.count() != count {
                    return Err(perr(format!(
                        "JOINTS_{set} / WEIGHTS_{set} have {} / {} elements for {count} vertices",
                        jd.count(),
                        wd.count()
                    )));
                }
                for v in 0..count {
                    let (js, ws) = (jd.element(v), wd.element(v));
                    let [x, y, z] = positions[v];
                    for k in 0..4 {
                        let j = js[k] as usize;
                        let w = ws[k];
                        let Some(jm) = joints.get(j) else {
                            return Err(perr(format!(
                                "vertex {v} JOINTS_{set}[{k}] is {j} but skin {} has {} joints",
                                skinning.skin,
                                joints.len()
                            )));
                        };
                        if w < 0.0 {
                            return Err(perr(format!(
                                "vertex {v} WEIGHTS_{set}[{k}] is negative ({w})"
                            )));
                        }
                        if w != 0.0 {
                            any_weight[v] = true;
                            let q = math::mul_vec4(jm, [x, y, z, 1.0]);
                            for c in 0..4 {
                                skinned[v][c] += w * q[c];
                            }
                        }
                    }
                }
            }
            if let Some(v) = any_weight.iter().position(|&a| !a) {
                return Err(perr(format!(
                    "vertex {v} has no non-zero joint weight, so no skinning transform"
                )));
            }
            for (pos, s) in positions.iter_mut().zip(&skinned) {
                *pos = [s[0], s[1], s[2]];
            }
        } else {
            for pos in &mut positions {
                *pos = math::transform_point(wi, *pos);
            }
        }

        // Triangle list assembly.
        let triangles: Vec<[u32; 3]> = match prim.indices {
            Some(acc) => {
                let acc = acc.value();
                let data = read(acc, "indices")?;
                let restart = match data.component {
                    ComponentType::U8 if !data.normalized => f64::from(u8::MAX),
                    ComponentType::U16 if !data.normalized => f64::from(u16::MAX),
                    ComponentType::U32 => f64::from(u32::MAX),
                    _ => -1.0,
                };
                if data.ty != Type::Scalar || restart < 0.0 {
                    return Err(perr(format!(
                        "indices accessor {acc} is {} {}, not uint8 / uint16 / uint32 SCALAR",
                        component_name(data.component, data.normalized),
                        type_name(data.ty)
                    )));
                }
                if let Some(k) = data.values.iter().position(|&v| v == restart) {
                    return Err(perr(format!(
                        "index {k} is {restart}, the primitive-restart value"
                    )));
                }
                if let Some(k) = data.values.iter().position(|&v| v >= count as f64) {
                    return Err(perr(format!(
                        "index {k} is {} but there are {count} vertices",
                        data.values[k]
                    )));
                }
                if data.values.len() % 3 != 0 {
                    return Err(perr(format!(
                        "{} indices do not make whole triangles",
                        data.values.len()
                    )));
                }
                data.values
                    .chunks_exact(3)
                    .map(|t| [t[0] as u32, t[1] as u32, t[2] as u32])
                    .collect()
            }
            None => {
                if count % 3 != 0 {
                    return Err(perr(format!(
                        "{count} vertices without indices do not make whole triangles"
                    )));
                }
                let count = u32::try_from(count)
                    .map_err(|_| perr(format!("{count} vertices are too many")))?;
                (0..count / 3)
                    .map(|t| [3 * t, 3 * t + 1, 3 * t + 2])
                    .collect()
            }
        };

        Ok(EvaluatedPrimitive {
            node,
            mesh: m,
            primitive: p,
            skin: skin.map(|s| s.skin),
            weights: weights.to_vec(),
            positions,
            triangles,
        })
    }
}
