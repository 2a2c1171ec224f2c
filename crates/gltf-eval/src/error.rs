//! What can be wrong with a document, each variant naming the object (and its index) at fault.

use std::path::PathBuf;

/// Why a document could not be read or evaluated.
///
/// Every variant names what is wrong: the GLB byte range, or the kind and index of the glTF object
/// (accessor, buffer view, node, mesh primitive, skin, animation channel or sampler) together with
/// the reason.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// The file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Fewer bytes than the 12-byte GLB header.
    #[error("not a GLB: {len} bytes is shorter than the 12-byte GLB header")]
    TooShort {
        /// The number of bytes given.
        len: usize,
    },
    /// The first four bytes are not the GLB magic `glTF` (`0x46546C67`).
    #[error("not a GLB: the magic is {found:#010x}, not 0x46546c67 (\"glTF\")")]
    BadMagic {
        /// The little-endian `u32` found at offset 0.
        found: u32,
    },
    /// A GLB container version other than 2.
    #[error("GLB container version {version} is not supported (only version 2 is)")]
    GlbVersion {
        /// The version found in the header.
        version: u32,
    },
    /// A part of the GLB lies beyond the end of the data.
    #[error("GLB truncated: {what} needs bytes {start}..{end} but there are only {len}")]
    Truncated {
        /// What was being read (the whole file per its header, a chunk header, a chunk's data).
        what: String,
        /// The first byte needed.
        start: u64,
        /// One past the last byte needed.
        end: u64,
        /// The number of bytes available.
        len: u64,
    },
    /// A GLB layout rule is broken (chunk order, alignment, header length).
    #[error("GLB: {reason}")]
    Glb {
        /// The rule that is broken.
        reason: String,
    },
    /// The JSON chunk is not a glTF 2.0 JSON document.
    #[error("the glTF JSON does not parse: {0}")]
    Json(#[source] gltf::json::Error),
    /// `asset.version` is not a 2.x version.
    #[error("asset version {version:?} is not glTF 2.x")]
    AssetVersion {
        /// The version string of the asset.
        version: String,
    },
    /// The asset lists an extension in `extensionsRequired`; none is implemented.
    #[error("required extension {name} is not supported")]
    UnsupportedExtension {
        /// The extension's name.
        name: String,
    },
    /// An index into one of the document's arrays is out of range.
    #[error("{kind} index {index} is out of range ({count} defined), referenced by {referrer}")]
    IndexOutOfRange {
        /// The array: "accessor", "buffer view", "buffer", "node", "mesh", "skin", "scene",
        /// "animation", "sampler".
        kind: &'static str,
        /// The index.
        index: usize,
        /// The array's length.
        count: usize,
        /// The object holding the index.
        referrer: String,
    },
    /// A buffer cannot supply its data.
    #[error("buffer {buffer}: {reason}")]
    Buffer {
        /// The buffer's index.
        buffer: usize,
        /// What is wrong.
        reason: String,
    },
    /// A buffer view is malformed.
    #[error("buffer view {view}: {reason}")]
    BufferView {
        /// The buffer view's index.
        view: usize,
        /// What is wrong.
        reason: String,
    },
    /// An accessor is malformed, or its data does not suit its use.
    #[error("accessor {accessor}: {reason}")]
    Accessor {
        /// The accessor's index.
        accessor: usize,
        /// What is wrong.
        reason: String,
    },
    /// A scene is malformed.
    #[error("scene {scene}: {reason}")]
    Scene {
        /// The scene's index.
        scene: usize,
        /// What is wrong.
        reason: String,
    },
    /// A node is malformed.
    #[error("node {node}: {reason}")]
    Node {
        /// The node's index.
        node: usize,
        /// What is wrong.
        reason: String,
    },
    /// A mesh is malformed.
    #[error("mesh {mesh}: {reason}")]
    Mesh {
        /// The mesh's index.
        mesh: usize,
        /// What is wrong.
        reason: String,
    },
    /// A mesh primitive is malformed or unsupported.
    #[error("mesh {mesh} primitive {primitive}: {reason}")]
    Primitive {
        /// The mesh's index.
        mesh: usize,
        /// The primitive's index within the mesh.
        primitive: usize,
        /// What is wrong.
        reason: String,
    },
    /// A skin is malformed.
    #[error("skin {skin}: {reason}")]
    Skin {
        /// The skin's index.
        skin: usize,
        /// What is wrong.
        reason: String,
    },
    /// An animation channel is malformed.
    #[error("animation {animation} channel {channel}: {reason}")]
    Channel {
        /// The animation's index.
        animation: usize,
        /// The channel's index within the animation.
        channel: usize,
        /// What is wrong.
        reason: String,
    },
    /// An animation channel targets the translation, rotation or scale of a node that has a
    /// `matrix`, which the specification forbids.
    #[error(
        "animation {animation} channel {channel} targets the {path} of node {node}, \
         which has a matrix"
    )]
    ChannelTargetsMatrixNode {
        /// The animation's index.
        animation: usize,
        /// The channel's index within the animation.
        channel: usize,
        /// The targeted node.
        node: usize,
        /// The targeted path: "translation", "rotation" or "scale".
        path: &'static str,
    },
    /// An animation sampler is malformed.
    #[error("animation {animation} sampler {sampler}: {reason}")]
    Sampler {
        /// The animation's index.
        animation: usize,
        /// The sampler's index within the animation.
        sampler: usize,
        /// What is wrong.
        reason: String,
    },
    /// The document has no scene to evaluate.
    #[error("the document has no scenes")]
    NoScene,
    /// The requested animation time is NaN or infinite.
    #[error("animation time {time} is not finite")]
    BadTime {
        /// The time asked for.
        time: f32,
    },
}
