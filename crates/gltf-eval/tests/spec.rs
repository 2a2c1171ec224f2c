//! Hand-built GLB files evaluated against positions and transforms worked out by hand from the glTF
//! 2.0 specification's formulas.

mod common;

use std::f64::consts::{FRAC_1_SQRT_2, FRAC_PI_4};

use common::{assert_matrix, assert_point, Builder};
use gltf_eval::{math, Document, EvalError};
use serde_json::json;

const H: f32 = std::f32::consts::FRAC_1_SQRT_2;

fn rot_y(angle: f64) -> [[f64; 4]; 4] {
    let (s, c) = angle.sin_cos();
    [
        [c, 0.0, s, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [-s, 0.0, c, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

fn rot_x(angle: f64) -> [[f64; 4]; 4] {
    let (s, c) = angle.sin_cos();
    [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, c, -s, 0.0],
        [0.0, s, c, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

fn scale(k: f64) -> [[f64; 4]; 4] {
    [
        [k, 0.0, 0.0, 0.0],
        [0.0, k, 0.0, 0.0],
        [0.0, 0.0, k, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

// -------------------------------------------------------------------------------------------------
// Skinning: the Khronos "SimpleSkin" sample set-up.
// -------------------------------------------------------------------------------------------------

/// SimpleSkin: a strip of 10 vertices (two columns, x = 0 and 1, at y = 0, 0.5, ..., 2), two joints
/// (node 1 at the origin, its child node 2 at y = 1), inverse bind matrices identity and
/// translation (0, -1, 0), and an animation turning joint 1 from the identity to 90 degrees about z
/// over one second. `mesh_node_trs` is put on the skinned mesh node (node 0), whose transform the
/// specification says is not used.
fn simple_skin(mesh_node_trs: serde_json::Value) -> Vec<u8> {
    let mut b = Builder::new();
    let positions: Vec<f32> = (0..5)
        .flat_map(|row| [0.0, row as f32 * 0.5, 0.0, 1.0, row as f32 * 0.5, 0.0])
        .collect();
    let pos = b.f32s(&positions, "VEC3");
    let indices = b.u16s(
        &[
            0, 1, 3, 0, 3, 2, 2, 3, 5, 2, 5, 4, 4, 5, 7, 4, 7, 6, 6, 7, 9, 6, 9, 8,
        ],
        "SCALAR",
        false,
    );
    let joints = b.u16s(&[0, 1, 0, 0].repeat(10), "VEC4", false);
    let row_weights = [
        [1.0, 0.0],
        [0.75, 0.25],
        [0.5, 0.5],
        [0.25, 0.75],
        [0.0, 1.0],
    ];
    let weights: Vec<f32> = row_weights
        .iter()
        .flat_map(|w| [w[0], w[1], 0.0, 0.0, w[0], w[1], 0.0, 0.0])
        .collect();
    let weights = b.f32s(&weights, "VEC4");
    #[rustfmt::skip]
    let ibms = b.f32s(&[
        1.0, 0.0, 0.0, 0.0,  0.0, 1.0, 0.0, 0.0,  0.0, 0.0, 1.0, 0.0,  0.0, 0.0, 0.0, 1.0,
        1.0, 0.0, 0.0, 0.0,  0.0, 1.0, 0.0, 0.0,  0.0, 0.0, 1.0, 0.0,  0.0, -1.0, 0.0, 1.0,
    ], "MAT4");
    let times = b.f32s(&[0.0, 1.0], "SCALAR");
    let rotations = b.f32s(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, H, H], "VEC4");
    let mut mesh_node = json!({ "name": "skinned", "mesh": 0, "skin": 0 });
    for (k, v) in mesh_node_trs.as_object().cloned().unwrap_or_default() {
        mesh_node[k] = v;
    }
    b.finish(json!({
        "scene": 0,
        "scenes": [{ "nodes": [0, 1] }],
        "nodes": [
            mesh_node,
            { "name": "joint0", "children": [2] },
            { "name": "joint1", "translation": [0.0, 1.0, 0.0] },
        ],
        "meshes": [{ "primitives": [{
            "attributes": { "POSITION": pos, "JOINTS_0": joints, "WEIGHTS_0": weights },
            "indices": indices,
        }] }],
        "skins": [{ "inverseBindMatrices": ibms, "joints": [1, 2] }],
        "animations": [{
            "channels": [{ "sampler": 0, "target": { "node": 2, "path": "rotation" } }],
            "samplers": [{ "input": times, "interpolation": "LINEAR", "output": rotations }],
        }],
    }))
}

/// The SimpleSkin vertices, bottom row first.
fn simple_skin_rest() -> Vec<[f64; 3]> {
    (0..5)
        .flat_map(|row| [[0.0, row as f64 * 0.5, 0.0], [1.0, row as f64 * 0.5, 0.0]])
        .collect()
}

#[test]
fn simple_skin_at_rest_is_the_bind_pose() {
    let doc = Document::from_glb(&simple_skin(json!({}))).unwrap();
    let eval = doc.evaluate(None).unwrap();
    assert_eq!(eval.primitives.len(), 1);
    let prim = &eval.primitives[0];
    assert_eq!(
        (prim.node, prim.mesh, prim.primitive, prim.skin),
        (0, 0, 0, Some(0))
    );
    assert_eq!(prim.triangles.len(), 8);
    assert_eq!(prim.triangles[1], [0, 3, 2]);
    // The inverse bind matrices undo the joints' rest transforms exactly, so every joint matrix is
    // I.
    for (v, (got, rest)) in prim.positions.iter().zip(simple_skin_rest()).enumerate() {
        assert_point(*got, rest, 0.0, &format!("vertex {v}"));
    }
    assert_eq!(
        eval.node_by_name("joint1").unwrap().translation(),
        [0.0, 1.0, 0.0]
    );
    // The second inverse bind matrix is the inverse of joint 1's bind-time world transform.
    let joint1 = eval.node_by_name("joint1").unwrap().world;
    let inverse = math::inverse(&joint1).unwrap();
    assert_matrix(
        &inverse,
        &[
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, -1.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        0.0,
        "IBM",
    );
}

#[test]
fn simple_skin_with_joint_one_turned_90_degrees() {
    let doc = Document::from_glb(&simple_skin(json!({}))).unwrap();
    let eval = doc.evaluate(Some((0, 1.0))).unwrap();
    // Joint 1's matrix M1 * B1 maps p to Rz(90)(p - (0, 1, 0)) + (0, 1, 0), Rz(90)(x, y, z) = (-y,
    // x, z); joint 0's is the identity. Each vertex is w0 * p + w1 * M1 B1 p, worked out here row
    // by row:
    let expected = [
        [0.0, 0.0, 0.0],      // w = (1, 0)
        [1.0, 0.0, 0.0],      // w = (1, 0)
        [0.125, 0.625, 0.0],  // 0.75 (0, 0.5) + 0.25 (0.5, 1)
        [0.875, 0.875, 0.0],  // 0.75 (1, 0.5) + 0.25 (0.5, 2)
        [0.0, 1.0, 0.0],      // 0.5 (0, 1) + 0.5 (0, 1)
        [0.5, 1.5, 0.0],      // 0.5 (1, 1) + 0.5 (0, 2)
        [-0.375, 1.125, 0.0], // 0.25 (0, 1.5) + 0.75 (-0.5, 1)
        [-0.125, 1.875, 0.0], // 0.25 (1, 1.5) + 0.75 (-0.5, 2)
        [-1.0, 1.0, 0.0],     // w = (0, 1)
        [-1.0, 2.0, 0.0],     // w = (0, 1)
    ];
    let prim = &eval.primitives[0];
    for (v, (got, want)) in prim.positions.iter().zip(expected).enumerate() {
        // The file's quaternion is float32 (0.70710677), so the rotation is exact to about 1e-7.
        assert_point(*got, want, 1e-6, &format!("vertex {v}"));
    }
}

#[test]
fn simple_skin_halfway_is_the_45_degree_pose() {
    let doc = Document::from_glb(&simple_skin(json!({}))).unwrap();
    let eval = doc.evaluate(Some((0, 0.5))).unwrap();
    // Slerp halfway from the identity to Rz(90) is Rz(45): joint 1 maps p to R45 (p - (0, 1, 0)) +
    // (0, 1, 0).
    let (s, c) = FRAC_PI_4.sin_cos();
    let joint1 = |p: [f64; 3]| {
        let (x, y) = (p[0], p[1] - 1.0);
        [c * x - s * y, s * x + c * y + 1.0, p[2]]
    };
    let row_weights = [0.0, 0.25, 0.5, 0.75, 1.0];
    let prim = &eval.primitives[0];
    for (v, p) in simple_skin_rest().into_iter().enumerate() {
        let w1 = row_weights[v / 2];
        let q = joint1(p);
        let want = [
            (1.0 - w1) * p[0] + w1 * q[0],
            (1.0 - w1) * p[1] + w1 * q[1],
            0.0,
        ];
        assert_point(prim.positions[v], want, 1e-6, &format!("vertex {v}"));
    }
    // The top right corner, all joint 1: (1, 1) turned 45 degrees is (0, sqrt 2), plus (0, 1).
    assert_point(
        prim.positions[9],
        [0.0, 1.0 + std::f64::consts::SQRT_2, 0.0],
        1e-6,
        "vertex 9",
    );
    assert_point(
        prim.positions[8],
        [-FRAC_1_SQRT_2, 1.0 + FRAC_1_SQRT_2, 0.0],
        1e-6,
        "vertex 8",
    );
}

#[test]
fn the_skinned_mesh_nodes_own_transform_is_not_used() {
    let moved = simple_skin(json!({ "translation": [10.0, -3.0, 2.0], "scale": [3.0, 3.0, 3.0] }));
    let doc = Document::from_glb(&moved).unwrap();
    let eval = doc.evaluate(None).unwrap();
    for (v, (got, rest)) in eval.primitives[0]
        .positions
        .iter()
        .zip(simple_skin_rest())
        .enumerate()
    {
        assert_point(*got, rest, 0.0, &format!("vertex {v}"));
    }
    assert_eq!(
        eval.node_by_name("skinned").unwrap().translation(),
        [10.0, -3.0, 2.0]
    );
}

#[test]
fn quantized_joints_and_weights_in_two_sets() {
    // Three joints without inverse bind matrices: J0 at (1, 0, 0), J1 at (0, 2, 0), J2 at (0, 0, 3)
    // scaled 2.
    let mut b = Builder::new();
    let pos = b.f32s(&[1.0, 1.0, 1.0, 0.0, 0.0, 0.0, -1.0, 2.0, 0.5], "VEC3");
    // Set 0: uint8 joints, unorm8 weights 51/255 = 0.2 and 102/255 = 0.4 (vertex 2: joint 1 alone).
    let j0 = b.u8s(&[0, 1, 0, 0, 0, 1, 0, 0, 1, 0, 0, 0], "VEC4", false);
    let w0 = b.u8s(&[51, 102, 0, 0, 51, 102, 0, 0, 255, 0, 0, 0], "VEC4", true);
    // Set 1: uint16 joints, unorm16 weight 26214/65535 = 0.4 on joint 2 (vertex 2: nothing).
    let j1 = b.u16s(&[2, 0, 0, 0, 2, 0, 0, 0, 0, 0, 0, 0], "VEC4", false);
    let w1 = b.u16s(&[26214, 0, 0, 0, 26214, 0, 0, 0, 0, 0, 0, 0], "VEC4", true);
    let glb = b.finish(json!({
        "scenes": [{ "nodes": [0, 1, 2, 3] }],
        "nodes": [
            { "mesh": 0, "skin": 0, "translation": [100.0, 100.0, 100.0] },
            { "translation": [1.0, 0.0, 0.0] },
            { "translation": [0.0, 2.0, 0.0] },
            { "translation": [0.0, 0.0, 3.0], "scale": [2.0, 2.0, 2.0] },
        ],
        "meshes": [{ "primitives": [{ "attributes": {
            "POSITION": pos, "JOINTS_0": j0, "WEIGHTS_0": w0, "JOINTS_1": j1, "WEIGHTS_1": w1,
        } }] }],
        "skins": [{ "joints": [1, 2, 3] }],
    }));
    let eval = Document::from_glb(&glb).unwrap().evaluate(None).unwrap();
    // 0.2 (p + (1,0,0)) + 0.4 (p + (0,2,0)) + 0.4 (2p + (0,0,3)) = 1.4 p + (0.2, 0.8, 1.2).
    let prim = &eval.primitives[0];
    assert_point(prim.positions[0], [1.6, 2.2, 2.6], 1e-12, "vertex 0");
    assert_point(prim.positions[1], [0.2, 0.8, 1.2], 1e-12, "vertex 1");
    // Vertex 2 follows joint 1 alone: p + (0, 2, 0).
    assert_point(prim.positions[2], [-1.0, 4.0, 0.5], 1e-12, "vertex 2");
    assert_eq!(prim.triangles, vec![[0, 1, 2]]);
}

// -------------------------------------------------------------------------------------------------
// Morph targets: the "SimpleMorph" set-up (one triangle, two targets).
// -------------------------------------------------------------------------------------------------

/// One triangle with two position targets. Mesh 0 has default weights (0.5, -0.25); mesh 1 uses the
/// same accessors without weights. Node 0: mesh 0; node 1: mesh 0 with its own weights (1, 0),
/// moved 10 along z; node 2: mesh 1. Animation 0 drives node 0's weights linearly from (0, 0) at 0
/// s to (2, -4) at 1 s.
fn simple_morph() -> Vec<u8> {
    let mut b = Builder::new();
    let pos = b.f32s(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.5, 0.5, 0.0], "VEC3");
    let t0 = b.f32s(&[0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0], "VEC3");
    let t1 = b.f32s(&[0.0, 0.0, 1.0, -1.0, 0.0, 0.5, 0.0, -0.25, 0.0], "VEC3");
    let times = b.f32s(&[0.0, 1.0], "SCALAR");
    let weights = b.f32s(&[0.0, 0.0, 2.0, -4.0], "SCALAR");
    let primitive = json!({
        "attributes": { "POSITION": pos },
        "targets": [{ "POSITION": t0 }, { "POSITION": t1 }],
    });
    b.finish(json!({
        "scenes": [{ "nodes": [0, 1, 2] }],
        "nodes": [
            { "mesh": 0 },
            { "mesh": 0, "weights": [1.0, 0.0], "translation": [0.0, 0.0, 10.0] },
            { "mesh": 1 },
        ],
        "meshes": [
            { "primitives": [primitive.clone()], "weights": [0.5, -0.25] },
            { "primitives": [primitive] },
        ],
        "animations": [{
            "channels": [{ "sampler": 0, "target": { "node": 0, "path": "weights" } }],
            "samplers": [{ "input": times, "output": weights }],
        }],
    }))
}

#[test]
fn simple_morph_with_mesh_node_and_zero_weights() {
    let eval = Document::from_glb(&simple_morph())
        .unwrap()
        .evaluate(None)
        .unwrap();
    assert_eq!(eval.primitives.len(), 3);
    // Mesh weights (0.5, -0.25): base + 0.5 t0 - 0.25 t1.
    let p = &eval.primitives[0];
    assert_eq!(p.weights, vec![0.5, -0.25]);
    assert_point(
        p.positions[0],
        [0.125, 0.0, -0.25],
        0.0,
        "mesh weights, vertex 0",
    );
    assert_point(
        p.positions[1],
        [1.25, 0.0, -0.125],
        0.0,
        "mesh weights, vertex 1",
    );
    assert_point(
        p.positions[2],
        [0.5, 0.8125, 0.0],
        0.0,
        "mesh weights, vertex 2",
    );
    // Node weights (1, 0) override the mesh's: base + t0, then the node's translation.
    let p = &eval.primitives[1];
    assert_eq!(p.node, 1);
    assert_point(
        p.positions[0],
        [0.25, 0.0, 10.0],
        0.0,
        "node weights, vertex 0",
    );
    assert_point(
        p.positions[1],
        [1.0, 0.0, 10.0],
        0.0,
        "node weights, vertex 1",
    );
    assert_point(
        p.positions[2],
        [0.5, 1.0, 10.0],
        0.0,
        "node weights, vertex 2",
    );
    // No weights anywhere: zeros, the base triangle.
    let p = &eval.primitives[2];
    assert_eq!(p.weights, vec![0.0, 0.0]);
    assert_point(
        p.positions[2],
        [0.5, 0.5, 0.0],
        0.0,
        "zero weights, vertex 2",
    );
}

#[test]
fn animated_morph_weights_override_the_stored_ones() {
    let doc = Document::from_glb(&simple_morph()).unwrap();
    let eval = doc.evaluate(Some((0, 0.25))).unwrap();
    // A quarter of the way from (0, 0) to (2, -4): (0.5, -1).
    let p = &eval.primitives[0];
    assert_eq!(p.weights, vec![0.5, -1.0]);
    assert_point(p.positions[0], [0.125, 0.0, -1.0], 0.0, "vertex 0");
    assert_point(p.positions[1], [2.0, 0.0, -0.5], 0.0, "vertex 1");
    assert_point(p.positions[2], [0.5, 1.0, 0.0], 0.0, "vertex 2");
    // Node 1 is not animated and keeps its own weights.
    assert_eq!(eval.primitives[1].weights, vec![1.0, 0.0]);
}

#[test]
fn sparse_accessors_replace_elements() {
    let mut b = Builder::new();
    let pos = b.f32s(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.5, 0.5, 0.0], "VEC3");
    let index_view = b.view(&2u16.to_le_bytes());
    let value_view = b.view(
        &[0.0f32, 2.0, 0.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<_>>(),
    );
    let base_index_view = b.view(&[0u8]);
    let base_value_view = b.view(
        &[9.0f32, 9.0, 9.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<_>>(),
    );
    let accessors = b.accessors_mut();
    // A target without a buffer view: zeros, with element 2 replaced by (0, 2, 0).
    accessors.push(json!({
        "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [0, 2, 0],
        "sparse": { "count": 1,
            "indices": { "bufferView": index_view, "componentType": 5123 },
            "values": { "bufferView": value_view } },
    }));
    // The base positions with element 0 replaced by (9, 9, 9).
    let mut sparse_base = accessors[pos].clone();
    sparse_base["sparse"] = json!({ "count": 1,
        "indices": { "bufferView": base_index_view, "componentType": 5121 },
        "values": { "bufferView": base_value_view } });
    accessors.push(sparse_base);
    let (target, base) = (accessors.len() - 2, accessors.len() - 1);
    let glb = b.finish(json!({
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "mesh": 0 }],
        "meshes": [{
            "primitives": [{
                "attributes": { "POSITION": base },
                "targets": [{ "POSITION": target }],
            }],
            "weights": [0.5],
        }],
    }));
    let eval = Document::from_glb(&glb).unwrap().evaluate(None).unwrap();
    let p = &eval.primitives[0].positions;
    assert_point(p[0], [9.0, 9.0, 9.0], 0.0, "sparse base vertex 0");
    assert_point(p[1], [1.0, 0.0, 0.0], 0.0, "vertex 1");
    assert_point(
        p[2],
        [0.5, 1.5, 0.0],
        0.0,
        "vertex 2 with half of the sparse target",
    );
}

#[test]
fn interleaved_attributes_use_the_byte_stride() {
    // POSITION and a second VEC3 interleaved in one buffer view with byteStride 24.
    let mut b = Builder::new();
    let data: Vec<f32> = vec![
        0.0, 0.0, 0.0, 7.0, 7.0, 7.0, 1.0, 0.0, 0.0, 7.0, 7.0, 7.0, 0.0, 1.0, 0.0, 7.0, 7.0, 7.0,
    ];
    let view = b.view(
        &data
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<_>>(),
    );
    b.views_mut()[view]["byteStride"] = json!(24);
    b.accessors_mut().push(json!({
        "bufferView": view, "componentType": 5126, "count": 3, "type": "VEC3",
        "min": [0, 0, 0], "max": [1, 1, 0],
    }));
    let glb = b.finish(json!({
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "mesh": 0, "translation": [0.0, 0.0, 1.0] }],
        "meshes": [{ "primitives": [{ "attributes": { "POSITION": 0 }, "mode": 4 }] }],
    }));
    let eval = Document::from_glb(&glb).unwrap().evaluate(None).unwrap();
    let p = &eval.primitives[0].positions;
    assert_eq!(p, &vec![[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]]);
}

// -------------------------------------------------------------------------------------------------
// Animation sampling.
// -------------------------------------------------------------------------------------------------

/// Nodes: 0 "mover" (translation, LINEAR over [0, 2]), 1 "stepper" (scale, STEP over [0, 1, 2]), 2
/// "spinner" (rotation, LINEAR over [1, 3], identity to 90 degrees about y), 3 "short" (the same
/// with the second quaternion negated), 4 "tilter" (rotation LINEAR over [0, 1], 20 to 100 degrees
/// about x), 5 "morph" (two targets, weights CUBICSPLINE over [0, 2]).
fn sampled() -> Vec<u8> {
    let mut b = Builder::new();
    let t02 = b.f32s(&[0.0, 2.0], "SCALAR");
    let t012 = b.f32s(&[0.0, 1.0, 2.0], "SCALAR");
    let t13 = b.f32s(&[1.0, 3.0], "SCALAR");
    let t01 = b.f32s(&[0.0, 1.0], "SCALAR");
    let translations = b.f32s(&[0.0, 0.0, 0.0, 4.0, -2.0, 6.0], "VEC3");
    let scales = b.f32s(&[1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 3.0, 3.0, 3.0], "VEC3");
    let spin = b.f32s(&[0.0, 0.0, 0.0, 1.0, 0.0, H, 0.0, H], "VEC4");
    let spin_negated = b.f32s(&[0.0, 0.0, 0.0, 1.0, 0.0, -H, 0.0, -H], "VEC4");
    let (s20, c20) = 10f32.to_radians().sin_cos();
    let (s100, c100) = 50f32.to_radians().sin_cos();
    let tilt = b.f32s(&[s20, 0.0, 0.0, c20, s100, 0.0, 0.0, c100], "VEC4");
    // Per keyframe: in-tangents (2 targets), values (2), out-tangents (2). The first in-tangents
    // and the last out-tangents are not used by the spline, so they hold nonsense here.
    #[rustfmt::skip]
    let cubic = b.f32s(&[
        100.0, -100.0,  0.0, 0.0,  1.0, 0.0,
        -2.0, 0.0,      1.0, 4.0,  -50.0, 50.0,
    ], "SCALAR");
    let pos = b.f32s(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], "VEC3");
    let dx = b.f32s(&[1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0], "VEC3");
    let dy = b.f32s(&[0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0], "VEC3");
    let channel = |sampler: usize, node: usize, path: &str| {
        let target = json!({ "node": node, "path": path });
        json!({ "sampler": sampler, "target": target })
    };
    b.finish(json!({
        "scenes": [{ "nodes": [0, 1, 2, 3, 4, 5] }],
        "nodes": [
            { "name": "mover" }, { "name": "stepper" }, { "name": "spinner" }, { "name": "short" },
            { "name": "tilter" }, { "name": "morph", "mesh": 0 },
        ],
        "meshes": [{ "primitives": [{
            "attributes": { "POSITION": pos },
            "targets": [{ "POSITION": dx }, { "POSITION": dy }],
        }] }],
        "animations": [{
            "channels": [
                channel(0, 0, "translation"), channel(1, 1, "scale"), channel(2, 2, "rotation"),
                channel(3, 3, "rotation"), channel(4, 4, "rotation"), channel(5, 5, "weights"),
            ],
            "samplers": [
                { "input": t02, "interpolation": "LINEAR", "output": translations },
                { "input": t012, "interpolation": "STEP", "output": scales },
                { "input": t13, "output": spin },
                { "input": t13, "interpolation": "LINEAR", "output": spin_negated },
                { "input": t01, "interpolation": "LINEAR", "output": tilt },
                { "input": t02, "interpolation": "CUBICSPLINE", "output": cubic },
            ],
        }],
    }))
}

#[test]
fn keyframe_times_are_the_sorted_union_of_the_sampler_inputs() {
    let doc = Document::from_glb(&sampled()).unwrap();
    assert_eq!(doc.animation_count(), 1);
    assert_eq!(doc.keyframe_times(0).unwrap(), vec![0.0, 1.0, 2.0, 3.0]);
    assert!(matches!(
        doc.keyframe_times(1),
        Err(EvalError::IndexOutOfRange {
            kind: "animation",
            index: 1,
            ..
        })
    ));
}

#[test]
fn linear_translation_and_clamping() {
    let doc = Document::from_glb(&sampled()).unwrap();
    let at = |t: f32| {
        doc.evaluate(Some((0, t)))
            .unwrap()
            .node_by_name("mover")
            .unwrap()
            .translation()
    };
    // t = 0.5 is a quarter of [0, 2]: 0.25 (4, -2, 6).
    assert_eq!(at(0.5), [1.0, -0.5, 1.5]);
    assert_eq!(at(1.0), [2.0, -1.0, 3.0]);
    assert_eq!(at(-1.0), [0.0, 0.0, 0.0]);
    assert_eq!(at(2.0), [4.0, -2.0, 6.0]);
    assert_eq!(at(7.5), [4.0, -2.0, 6.0]);
    // At rest the node's stored (absent) translation holds.
    let rest = doc.evaluate(None).unwrap();
    assert_eq!(
        rest.node_by_name("mover").unwrap().translation(),
        [0.0, 0.0, 0.0]
    );
}

#[test]
fn step_holds_each_keyframe_until_the_next() {
    let doc = Document::from_glb(&sampled()).unwrap();
    let at = |t: f32| {
        doc.evaluate(Some((0, t)))
            .unwrap()
            .node_by_name("stepper")
            .unwrap()
            .world
    };
    for (t, k) in [
        (-1.0, 1.0),
        (0.0, 1.0),
        (0.99, 1.0),
        (1.0, 2.0),
        (1.5, 2.0),
        (2.0, 3.0),
        (4.0, 3.0),
    ] {
        assert_matrix(&at(t), &scale(k), 0.0, &format!("scale at t = {t}"));
    }
}

#[test]
fn slerp_matches_the_closed_form_half_angle_rotation() {
    let doc = Document::from_glb(&sampled()).unwrap();
    // Halfway (t = 2 in [1, 3]) between the identity and 90 degrees about y is 45 degrees about y:
    // the quaternion (0, sin 22.5, 0, cos 22.5).
    let eval = doc.evaluate(Some((0, 2.0))).unwrap();
    assert_matrix(
        &eval.node_by_name("spinner").unwrap().world,
        &rot_y(FRAC_PI_4),
        1e-7,
        "spinner at t = 2",
    );
    // The negated end quaternion is the same rotation; the shorter arc gives the same halfway
    // rotation.
    assert_matrix(
        &eval.node_by_name("short").unwrap().world,
        &rot_y(FRAC_PI_4),
        1e-7,
        "short at t = 2",
    );
    // A quarter of the way: 22.5 degrees.
    let eval = doc.evaluate(Some((0, 1.5))).unwrap();
    let quarter = rot_y(FRAC_PI_4 / 2.0);
    assert_matrix(
        &eval.node_by_name("spinner").unwrap().world,
        &quarter,
        1e-7,
        "spinner at t = 1.5",
    );
    assert_matrix(
        &eval.node_by_name("short").unwrap().world,
        &quarter,
        1e-7,
        "short at t = 1.5",
    );
    // Before the first keyframe (t = 1) the first value holds; at and after the last, the last.
    let eval = doc.evaluate(Some((0, 0.25))).unwrap();
    assert_matrix(
        &eval.node_by_name("spinner").unwrap().world,
        &math::IDENTITY,
        0.0,
        "spinner at t = 0.25",
    );
    let eval = doc.evaluate(Some((0, 3.0))).unwrap();
    assert_matrix(
        &eval.node_by_name("spinner").unwrap().world,
        &rot_y(2.0 * FRAC_PI_4),
        1e-7,
        "spinner at t = 3",
    );
    // Between rotations of 20 and 100 degrees about x, a quarter of the way is 40 degrees.
    let eval = doc.evaluate(Some((0, 0.25))).unwrap();
    assert_matrix(
        &eval.node_by_name("tilter").unwrap().world,
        &rot_x(40f64.to_radians()),
        1e-6,
        "tilter at 0.25",
    );
}

#[test]
fn cubic_spline_weights_follow_the_hermite_formula() {
    let doc = Document::from_glb(&sampled()).unwrap();
    // v(t) = (2u^3 - 3u^2 + 1) v0 + td (u^3 - 2u^2 + u) b0 + (-2u^3 + 3u^2) v1 + td (u^3 - u^2) a1,
    // td = 2, with target 0: v0 = 0, b0 = 1, v1 = 1, a1 = -2, and target 1: v0 = 0, b0 = 0, v1 = 4,
    // a1 = 0. t = 1 (u = 0.5): target 0: 2 * 0.125 * 1 + 0.5 * 1 + 2 * (-0.125) * (-2) = 1.25;
    // target 1: 0.5 * 4 = 2. t = 0.5 (u = 0.25): target 0: 2 * 0.140625 + 0.15625 + 2 * (-0.046875)
    // * (-2) = 0.625; target 1: 0.15625 * 4 = 0.625.
    for (t, w) in [
        (1.0, [1.25, 2.0]),
        (0.5, [0.625, 0.625]),
        (-3.0, [0.0, 0.0]),
        (2.0, [1.0, 4.0]),
        (9.0, [1.0, 4.0]),
    ] {
        let eval = doc.evaluate(Some((0, t))).unwrap();
        let p = &eval.primitives[0];
        assert_eq!(p.node, 5);
        for k in 0..2 {
            assert!(
                (p.weights[k] - w[k]).abs() < 1e-12,
                "t = {t}: weights {:?}, expected {w:?}",
                p.weights
            );
        }
        // The targets move every vertex by (w0, w1, 0).
        assert_point(
            p.positions[1],
            [1.0 + w[0], w[1], 0.0],
            1e-12,
            &format!("vertex 1 at t = {t}"),
        );
    }
}

// -------------------------------------------------------------------------------------------------
// Node hierarchy.
// -------------------------------------------------------------------------------------------------

#[test]
fn hierarchy_of_trs_and_a_column_major_matrix() {
    let mut b = Builder::new();
    let pos = b.f32s(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "VEC3");
    let glb = b.finish(json!({
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [
            { "name": "parent", "translation": [1.0, 2.0, 3.0], "rotation": [0.0, 0.0, H, H],
              "scale": [2.0, 2.0, 2.0], "children": [1] },
            // Rotation 90 degrees about y and translation (5, 0, 0), stored column by column.
            { "name": "child", "children": [2], "matrix": [
                0.0, 0.0, -1.0, 0.0,  0.0, 1.0, 0.0, 0.0,  1.0, 0.0, 0.0, 0.0,  5.0, 0.0, 0.0, 1.0,
            ] },
            { "name": "leaf", "translation": [0.0, 0.0, 1.0], "mesh": 0 },
            { "name": "orphan", "mesh": 0 },
        ],
        "meshes": [{ "primitives": [{ "attributes": { "POSITION": pos } }] }],
    }));
    let eval = Document::from_glb(&glb).unwrap().evaluate(None).unwrap();
    // parent = T(1, 2, 3) Rz(90) S(2): p -> 2 (-y, x, z) + (1, 2, 3).
    let parent = [
        [0.0, -2.0, 0.0, 1.0],
        [2.0, 0.0, 0.0, 2.0],
        [0.0, 0.0, 2.0, 3.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    assert_matrix(
        &eval.node_by_name("parent").unwrap().world,
        &parent,
        1e-6,
        "parent",
    );
    // child world = parent * [Ry(90) | (5, 0, 0)]: rotation 2 Rz(90) Ry(90), origin parent(5, 0, 0)
    // = (1, 12, 3).
    let child = [
        [0.0, -2.0, 0.0, 1.0],
        [0.0, 0.0, 2.0, 12.0],
        [-2.0, 0.0, 0.0, 3.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    assert_matrix(
        &eval.node_by_name("child").unwrap().world,
        &child,
        1e-6,
        "child",
    );
    // leaf = child * T(0, 0, 1): origin (1, 12, 3) + (0, 2, 0).
    assert_point(
        eval.node_by_name("leaf").unwrap().translation(),
        [1.0, 14.0, 3.0],
        1e-6,
        "leaf",
    );
    assert!(eval.nodes[3].is_none(), "the orphan is outside the scene");
    assert!(eval.node_by_name("orphan").is_none());
    assert_eq!(
        eval.nodes[2].as_ref().unwrap().name.as_deref(),
        Some("leaf")
    );
    // The leaf's mesh, placed by its world transform; the orphan's instance is not evaluated.
    assert_eq!(eval.primitives.len(), 1);
    let p = &eval.primitives[0];
    assert_eq!(p.node, 2);
    assert_point(
        p.positions[0],
        [1.0, 14.0, 1.0],
        1e-6,
        "leaf vertex (1, 0, 0)",
    );
    assert_point(
        p.positions[1],
        [-1.0, 14.0, 3.0],
        1e-6,
        "leaf vertex (0, 1, 0)",
    );
    assert_point(
        p.positions[2],
        [1.0, 16.0, 3.0],
        1e-6,
        "leaf vertex (0, 0, 1)",
    );
    assert_eq!(p.skin, None);
    assert!(p.weights.is_empty());
}

#[test]
fn the_default_scene_is_used() {
    let mut b = Builder::new();
    let pos = b.f32s(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], "VEC3");
    let glb = b.finish(json!({
        "scene": 1,
        "scenes": [{ "nodes": [0] }, { "nodes": [1] }],
        "nodes": [{ "mesh": 0 }, { "mesh": 0, "translation": [0.0, 5.0, 0.0] }],
        "meshes": [{ "primitives": [{ "attributes": { "POSITION": pos } }] }],
    }));
    let eval = Document::from_glb(&glb).unwrap().evaluate(None).unwrap();
    assert!(eval.nodes[0].is_none());
    assert_eq!(eval.primitives.len(), 1);
    assert_eq!(eval.primitives[0].node, 1);
    assert_eq!(eval.primitives[0].positions[0], [0.0, 5.0, 0.0]);
}

// -------------------------------------------------------------------------------------------------
// Errors.
// -------------------------------------------------------------------------------------------------

/// A one-triangle document whose complete JSON `edit` may change before packing.
fn triangle_with(edit: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
    let mut b = Builder::new();
    let pos = b.f32s(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], "VEC3");
    let (mut doc, bin) = b.into_parts(json!({
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "mesh": 0 }],
        "meshes": [{ "primitives": [{ "attributes": { "POSITION": pos } }] }],
    }));
    edit(&mut doc);
    common::pack(&doc, &bin)
}

#[test]
fn truncated_and_foreign_bytes_are_refused() {
    let glb = triangle_with(|_| {});
    assert!(Document::from_glb(&glb).is_ok());
    let cut = &glb[..glb.len() - 8];
    match Document::from_glb(cut) {
        Err(EvalError::Truncated { end, len, .. }) => {
            assert_eq!((end, len), (glb.len() as u64, cut.len() as u64))
        }
        other => panic!("expected Truncated, got {other:?}"),
    }
    assert!(matches!(
        Document::from_glb(&glb[..8]),
        Err(EvalError::TooShort { len: 8 })
    ));
    // A JSON chunk that claims more bytes than the file has.
    let mut long = glb.clone();
    long[12..16].copy_from_slice(&(glb.len() as u32).to_le_bytes());
    assert!(matches!(
        Document::from_glb(&long),
        Err(EvalError::Truncated { .. })
    ));

    let mut magic = glb.clone();
    magic[..4].copy_from_slice(b"glTf");
    let err = Document::from_glb(&magic).unwrap_err();
    assert!(
        matches!(err, EvalError::BadMagic { found: 0x6654_6C67 }),
        "{err:?}"
    );
    assert!(err.to_string().contains("0x66546c67"), "{err}");

    let mut version = glb;
    version[4] = 1;
    assert!(matches!(
        Document::from_glb(&version),
        Err(EvalError::GlbVersion { version: 1 })
    ));

    let json = common::glb(b"{ not json", None);
    assert!(matches!(Document::from_glb(&json), Err(EvalError::Json(_))));
    let err = Document::from_path("/nonexistent/model.glb").unwrap_err();
    assert!(matches!(err, EvalError::Io { .. }), "{err:?}");
}

#[test]
fn an_accessor_index_out_of_range_is_named() {
    let glb = triangle_with(|doc| {
        doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(99)
    });
    let doc = Document::from_glb(&glb).unwrap();
    let err = doc.evaluate(None).unwrap_err();
    match &err {
        EvalError::IndexOutOfRange {
            kind,
            index,
            count,
            referrer,
        } => {
            assert_eq!((*kind, *index, *count), ("accessor", 99, 1));
            assert!(
                referrer.contains("mesh 0 primitive 0") && referrer.contains("POSITION"),
                "{referrer}"
            );
        }
        other => panic!("expected IndexOutOfRange, got {other:?}"),
    }
    assert!(err.to_string().contains("accessor index 99"), "{err}");
}

#[test]
fn a_channel_on_a_matrix_node_is_refused() {
    let mut b = Builder::new();
    let times = b.f32s(&[0.0, 1.0], "SCALAR");
    let values = b.f32s(&[0.0, 0.0, 0.0, 1.0, 1.0, 1.0], "VEC3");
    let identity = [
        1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
    ];
    let glb = b.finish(json!({
        "scenes": [{ "nodes": [0, 1] }],
        "nodes": [{}, { "matrix": identity }],
        "animations": [{
            "channels": [{ "sampler": 0, "target": { "node": 1, "path": "translation" } }],
            "samplers": [{ "input": times, "output": values }],
        }],
    }));
    let doc = Document::from_glb(&glb).unwrap();
    assert!(
        doc.evaluate(None).is_ok(),
        "at rest the animation is not used"
    );
    let err = doc.evaluate(Some((0, 0.5))).unwrap_err();
    assert!(
        matches!(
            err,
            EvalError::ChannelTargetsMatrixNode {
                animation: 0,
                channel: 0,
                node: 1,
                path: "translation"
            }
        ),
        "{err:?}"
    );
}

#[test]
fn other_malformed_documents_are_named_errors() {
    let eval_err = |glb: Vec<u8>| {
        Document::from_glb(&glb)
            .and_then(|d| d.evaluate(None))
            .unwrap_err()
    };

    let err = eval_err(triangle_with(|doc| {
        doc["buffers"] = json!([{ "byteLength": 36, "uri": "data.bin" }])
    }));
    assert!(
        matches!(err, EvalError::Buffer { buffer: 0, .. }),
        "{err:?}"
    );

    let err = eval_err(triangle_with(|doc| {
        doc["meshes"][0]["primitives"][0]["mode"] = json!(1)
    }));
    assert!(
        matches!(
            err,
            EvalError::Primitive {
                mesh: 0,
                primitive: 0,
                ..
            }
        ),
        "{err:?}"
    );

    let err = eval_err(triangle_with(|doc| {
        doc["extensionsRequired"] = json!(["KHR_draco_mesh_compression"])
    }));
    let draco = "KHR_draco_mesh_compression";
    assert!(
        matches!(err, EvalError::UnsupportedExtension { ref name } if name == draco),
        "{err:?}"
    );

    let err = eval_err(triangle_with(|doc| {
        doc["nodes"][0]["weights"] = json!([1.0])
    }));
    assert!(matches!(err, EvalError::Node { node: 0, .. }), "{err:?}");

    let err = eval_err(triangle_with(|doc| {
        doc["nodes"][0]["children"] = json!([0])
    }));
    assert!(matches!(err, EvalError::Node { node: 0, .. }), "{err:?}");

    let err = eval_err(triangle_with(|doc| doc["scenes"] = json!([])));
    assert!(matches!(err, EvalError::NoScene), "{err:?}");

    // A node that has both a matrix and a translation.
    let err = eval_err(triangle_with(|doc| {
        doc["nodes"][0]["matrix"] = json!([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);
        doc["nodes"][0]["translation"] = json!([1, 0, 0]);
    }));
    assert!(matches!(err, EvalError::Node { node: 0, .. }), "{err:?}");

    // The accessor claims more elements than its buffer view holds.
    let err = eval_err(triangle_with(|doc| doc["accessors"][0]["count"] = json!(4)));
    assert!(
        matches!(err, EvalError::Accessor { accessor: 0, .. }),
        "{err:?}"
    );

    let err = Document::from_glb(&triangle_with(|doc| doc["asset"]["version"] = json!("1.0")))
        .unwrap_err();
    assert!(
        matches!(err, EvalError::AssetVersion { ref version } if version == "1.0"),
        "{err:?}"
    );

    // Four vertices without indices do not make whole triangles; an index beyond the vertices.
    let mut b = Builder::new();
    let pos = b.f32s(&[0.0; 12], "VEC3");
    let indices = b.u8s(&[0, 1, 7], "SCALAR", false);
    let (doc, bin) = b.into_parts(json!({
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "mesh": 0 }],
        "meshes": [{ "primitives": [{ "attributes": { "POSITION": pos } }] }],
    }));
    let err = eval_err(common::pack(&doc, &bin));
    assert!(
        matches!(
            err,
            EvalError::Primitive {
                mesh: 0,
                primitive: 0,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("4 vertices"), "{err}");
    let mut indexed = doc;
    indexed["meshes"][0]["primitives"][0]["indices"] = json!(indices);
    let err = eval_err(common::pack(&indexed, &bin));
    assert!(
        err.to_string()
            .contains("index 2 is 7 but there are 4 vertices"),
        "{err}"
    );

    let doc = Document::from_glb(&triangle_with(|_| {})).unwrap();
    assert!(matches!(
        doc.evaluate(Some((3, 0.0))),
        Err(EvalError::IndexOutOfRange {
            kind: "animation",
            ..
        })
    ));
}

#[test]
fn skinning_and_animation_errors_are_named() {
    // A joint index beyond the skin's joints.
    let mut b = Builder::new();
    let pos = b.f32s(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], "VEC3");
    let joints = b.u8s(&[0, 0, 0, 0, 1, 0, 0, 0, 5, 0, 0, 0], "VEC4", false);
    let weights = b.f32s(
        &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        "VEC4",
    );
    let not_mat4 = b.f32s(&[0.0; 16], "VEC4");
    let times = b.f32s(&[0.0, 1.0, 1.0], "SCALAR");
    let values = b.f32s(&[0.0; 9], "VEC3");
    let (doc_json, bin) = b.into_parts(json!({
        "scenes": [{ "nodes": [0, 1, 2] }],
        "nodes": [{ "mesh": 0, "skin": 0 }, {}, {}],
        "meshes": [{ "primitives": [{
            "attributes": { "POSITION": pos, "JOINTS_0": joints, "WEIGHTS_0": weights },
        }] }],
        "skins": [{ "joints": [1, 2] }],
        "animations": [{
            "channels": [{ "sampler": 0, "target": { "node": 1, "path": "translation" } }],
            "samplers": [{ "input": times, "output": values }],
        }],
    }));
    let mut bad_ibm = doc_json.clone();
    bad_ibm["skins"][0]["inverseBindMatrices"] = json!(not_mat4);
    let mut outside = doc_json.clone();
    outside["scenes"][0]["nodes"] = json!([0, 1]);
    let glb = common::pack(&doc_json, &bin);
    let repack = |v: serde_json::Value| common::pack(&v, &bin);

    let doc = Document::from_glb(&glb).unwrap();
    let err = doc.evaluate(None).unwrap_err();
    assert!(
        matches!(
            err,
            EvalError::Primitive {
                mesh: 0,
                primitive: 0,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("JOINTS_0[0] is 5"), "{err}");
    // Keyframe times that do not increase strictly.
    let err = doc.keyframe_times(0).unwrap_err();
    assert!(
        matches!(
            err,
            EvalError::Sampler {
                animation: 0,
                sampler: 0,
                ..
            }
        ),
        "{err:?}"
    );

    let err = Document::from_glb(&repack(bad_ibm))
        .unwrap()
        .evaluate(None)
        .unwrap_err();
    assert!(matches!(err, EvalError::Skin { skin: 0, .. }), "{err:?}");
    assert!(err.to_string().contains("MAT4"), "{err}");

    let err = Document::from_glb(&repack(outside))
        .unwrap()
        .evaluate(None)
        .unwrap_err();
    assert!(matches!(err, EvalError::Skin { skin: 0, .. }), "{err:?}");
    assert!(err.to_string().contains("node 2"), "{err}");

    let doc = Document::from_glb(&simple_skin(json!({}))).unwrap();
    assert!(matches!(
        doc.evaluate(Some((0, f32::NAN))),
        Err(EvalError::BadTime { .. })
    ));
}
