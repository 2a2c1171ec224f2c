//! A reference evaluator of glTF 2.0 geometry, written from the glTF 2.0 specification so that
//! exported `.glb` files can be checked against known meshes: it computes, in `f64`, where every
//! vertex of every mesh instance of a scene ends up, at rest or at any time of an animation.
//!
//! The parts of the specification it implements:
//!
//! - **GLB File Format Specification**: the 12-byte header (magic `glTF`, version 2, total length),
//!   the JSON chunk and the optional BIN chunk, 4-byte chunk alignment, unknown chunks skipped.
//!   Only the GLB-stored buffer (buffer 0 without a `uri`) supplies data; buffers with a `uri`
//!   (files or `data:` URIs) are an error.
//! - **Buffers and Buffer Views**, **Accessors**: component types and `normalized` conversions,
//!   element sizes (matrix columns padded to 4 bytes), `byteStride`, bounds and alignment checks,
//!   accessors without a buffer view (implicit zeros) and **Sparse Accessors**.
//! - **Nodes and Hierarchy**, **Transformations**: a node's local transform is its `matrix` (stored
//!   column-major) or `T · R · S`; a node's world transform is its parent's world transform times
//!   its local transform, from the scene's root nodes down.
//! - **Morph Targets** ("Applying Morph Data"): `POSITION + Σ_m W_m · ΔPOSITION_m`, with the
//!   weights taken from the animation, else `node.weights`, else `mesh.weights`, else zeros
//!   (negative weights included).
//! - **Skins**, **Skinned Mesh Primitive Attributes** and **Skinned Mesh Primitives**: the skinned
//!   position is `Σ_i W_i · M_{J_i} · B_{J_i} · [p; 1]` over all `JOINTS_n` / `WEIGHTS_n` sets,
//!   with `M_j` the world transform of joint node `j` and `B_j` its inverse bind matrix (identity
//!   when the skin has none). As the specification says, the world transform of the node that
//!   instantiates a skinned mesh is not used: the result is in world space. (This equals the common
//!   formulation with joint matrices `inverse(world(mesh node)) · M_j · B_j` followed by the mesh
//!   node's world transform.) Primitives without skinning attributes on a skinned node are placed
//!   by the node's world transform like any other.
//! - **Animations** and **Appendix C: Animation Sampler Interpolation Modes**: channels on
//!   `translation`, `rotation`, `scale` and `weights`; `STEP`, `LINEAR` (spherical linear
//!   interpolation along the shorter arc for rotations) and `CUBICSPLINE` (the Hermite formula with
//!   in-tangent / value / out-tangent triplets, tangents scaled by the keyframe interval, rotations
//!   normalized afterwards); times before the first and after the last keyframe clamp to those
//!   keyframes.
//! - **Meshes** ("Topology and Connectivity"): triangle lists (mode 4), indexed or not.
//!
//! What it does not do: materials, textures, images, cameras, normals and tangents, vertex colours
//! and texture coordinates, primitive modes other than triangle lists, external or `data:` buffers,
//! and any extension (a document with `extensionsRequired` is refused). The `gltf` crate supplies
//! the JSON document model; GLB chunks and accessor data are read here, so malformed input is
//! reported as an [`EvalError`] naming the object at fault rather than a panic.
//!
//! ```no_run
//! let doc = gltf_eval::Document::from_path("hand.glb")?;
//! let rest = doc.evaluate(None)?;
//! let posed = doc.evaluate(Some((0, 0.5)))?;
//! println!("{} vertices", posed.primitives[0].positions.len());
//! println!("wrist at {:?}", rest.node_by_name("wrist").map(|n| n.translation()));
//! # Ok::<(), gltf_eval::EvalError>(())
//! ```

#![forbid(unsafe_code)]
#![warn(missing_docs)]

mod accessor;
mod animation;
mod error;
mod eval;
mod glb;
pub mod math;

use std::path::Path;

pub use error::EvalError;
pub use math::Mat4;

/// A parsed glTF 2.0 document and the binary buffer of its GLB.
pub struct Document {
    root: gltf::json::Root,
    bin: Option<Vec<u8>>,
}

impl std::fmt::Debug for Document {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Document")
            .field("nodes", &self.root.nodes.len())
            .field("meshes", &self.root.meshes.len())
            .field("skins", &self.root.skins.len())
            .field("animations", &self.root.animations.len())
            .field("bin_bytes", &self.bin.as_ref().map(Vec::len))
            .finish()
    }
}

impl Document {
    /// Reads a binary glTF (`.glb`: a JSON chunk and an optional BIN chunk).
    ///
    /// Checks the container layout and `asset.version`, and refuses documents that require
    /// extensions. The rest of the document is checked as [`Document::evaluate`] uses it.
    pub fn from_glb(bytes: &[u8]) -> Result<Document, EvalError> {
        let chunks = glb::split(bytes)?;
        let root = gltf::json::Root::from_slice(chunks.json).map_err(EvalError::Json)?;
        let version = &root.asset.version;
        if version.split('.').next() != Some("2") {
            return Err(EvalError::AssetVersion {
                version: version.clone(),
            });
        }
        if let Some(name) = root.extensions_required.first() {
            return Err(EvalError::UnsupportedExtension { name: name.clone() });
        }
        Ok(Document {
            root,
            bin: chunks.bin.map(<[u8]>::to_vec),
        })
    }

    /// Reads the `.glb` file at `path` (see [`Document::from_glb`]).
    pub fn from_path(path: impl AsRef<Path>) -> Result<Document, EvalError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| EvalError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Document::from_glb(&bytes)
    }

    /// The glTF JSON document model.
    pub fn json(&self) -> &gltf::json::Root {
        &self.root
    }

    /// The number of animations.
    pub fn animation_count(&self) -> usize {
        self.root.animations.len()
    }
}

/// A scene evaluated at rest or at one time of an animation.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluated {
    /// One entry per node of the document, by node index: its name and world transform, or `None`
    /// for nodes outside the evaluated scene.
    pub nodes: Vec<Option<EvaluatedNode>>,
    /// One entry per (node of the scene with a mesh, primitive of that mesh), in node index order,
    /// then primitive order.
    pub primitives: Vec<EvaluatedPrimitive>,
}

impl Evaluated {
    /// The first node of the scene (in node index order) named `name`.
    pub fn node_by_name(&self, name: &str) -> Option<&EvaluatedNode> {
        self.nodes
            .iter()
            .flatten()
            .find(|n| n.name.as_deref() == Some(name))
    }
}

/// A node of the evaluated scene.
#[derive(Clone, Debug, PartialEq)]
pub struct EvaluatedNode {
    /// The node's name, if it has one.
    pub name: Option<String>,
    /// The node's global (world) transform, row-major (`world[row][column]`), acting on column
    /// vectors; scene roots have the identity as parent.
    pub world: Mat4,
}

impl EvaluatedNode {
    /// The origin of the node's frame in world space: the translation column of
    /// [`EvaluatedNode::world`].
    pub fn translation(&self) -> [f64; 3] {
        [self.world[0][3], self.world[1][3], self.world[2][3]]
    }
}

/// One mesh primitive as instantiated by one node.
#[derive(Clone, Debug, PartialEq)]
pub struct EvaluatedPrimitive {
    /// The index of the node instantiating the mesh.
    pub node: usize,
    /// The index of the mesh.
    pub mesh: usize,
    /// The index of the primitive within the mesh.
    pub primitive: usize,
    /// The skin that deformed the primitive: the node's skin when the primitive has skinning
    /// attributes.
    pub skin: Option<usize>,
    /// The morph target weights applied to the mesh (empty without morph targets).
    pub weights: Vec<f64>,
    /// World-space vertex positions, one per element of the `POSITION` accessor, after morphing and
    /// skinning (or the node's world transform when the primitive is not skinned).
    pub positions: Vec<[f64; 3]>,
    /// Triangles as indices into `positions`.
    pub triangles: Vec<[u32; 3]>,
}
