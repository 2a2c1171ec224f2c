//! The MANO hand model in pure Rust: loading, the forward pass (linear blend skinning),
//! rotations and mesh helpers, with no Python and no libtorch.
//!
//! MANO (Romero, Tzionas and Black, "Embodied Hands: Modeling and Capturing Hands and Bodies
//! Together", SIGGRAPH Asia 2017) is a parametric hand: a 778-vertex, 1538-triangle template
//! deformed by 10 shape coefficients (`betas`) and posed by 16 joint rotations (wrist + 15 finger
//! joints) through pose-corrective blend shapes and linear blend skinning. HaMeR predicts MANO
//! parameters; this crate turns them into meshes and keypoints.
//!
//! * [`ManoModel`]: the model arrays, from the official `MANO_RIGHT.pkl` / `MANO_LEFT.pkl`
//!   ([`ManoModel::from_path`]; the safe pickle reader of the [`pickle`] crate executes
//!   nothing), from smplx-style cleaned pickles or `.npz`, or the built-in hand
//!   ([`ManoModel::builtin`]).
//! * [`ManoLayer`]: the batched forward pass, exactly smplx's `lbs` ([`lbs`] has one function
//!   per step), f32 by default or f64, with axis-angle, matrix, HaMeR-6D or PCA inputs; outputs
//!   vertices, the 16 MANO joints and the 21 OpenPose keypoints (HaMeR's order).
//! * [`rotation`] and [`geometry`]: rotation conversions, left/right mirroring, normals, OBJ.
//! * [`gltf`]: the hand as a rigged, animated glTF 2.0 file (skeleton, skin, pose correctives
//!   as morph targets) that reproduces the forward pass exactly.
//!
//! Conventions (metres, joint order, fingertip ids, OpenPose order) are the constants in
//! [`model`]: [`PARENTS`], [`FINGERTIP_VERTEX_IDS`], [`MANO_TO_OPENPOSE`].
//!
//! **Licence.** The MANO model files are not part of this project and may not be redistributed:
//! download `MANO_RIGHT.pkl` / `MANO_LEFT.pkl` yourself from the MANO website
//! (<https://mano.is.tue.mpg.de>) under its licence. The built-in hand ([`builtin`]) is a
//! synthetic stand-in generated in code with MANO's layout (so code written for MANO runs
//! unchanged); it is **not** MANO and not a substitute for it in measurements.
//!
//! ```
//! use mano::{ManoInput, ManoLayer, ManoModel, ManoOutput, Side};
//!
//! let model = ManoModel::builtin(Side::Right); // or ManoModel::from_path("MANO_RIGHT.pkl")?
//! let layer = ManoLayer::<f32>::new(&model)?;
//! let (global_orient, betas) = ([0.0f32; 3], [0.0f32; 10]);
//! let mut hand_pose = [0.0f32; 45];
//! hand_pose[5] = -1.2; // index PIP (joint 2): 1.2 rad about -z, curling towards the palm
//! let mut out = ManoOutput::new(); // reuse it: no allocation on later calls
//! layer.forward(&ManoInput::axis_angle(1, &global_orient, &hand_pose, &betas), &mut out)?;
//! assert_eq!((out.vertices.len(), out.keypoints.len()), (778 * 3, 21 * 3));
//! let index_tip = &out.keypoints_of(0)[8 * 3..9 * 3]; // OpenPose 8 = index tip (metres)
//! assert!(index_tip[1] < -0.02); // the palm faces -y
//! # Ok::<(), mano::ManoError>(())
//! ```
//!
//! # Modules
//! * [`model`]: [`ManoModel`], the dimensions and conventions, [`Side`];
//! * `load` (private): the `.npz` and `.pkl` readers behind the `ManoModel::from_*`
//!   constructors;
//! * [`builtin`]: the synthetic built-in hand, its joint frames and limits, a pose sampler;
//! * [`layer`] and [`lbs`]: the forward pass ([`ManoLayer`]) and its steps; [`scalar`]: f32/f64;
//! * [`rotation`] and [`geometry`]: rotation conversions, mirroring, normals, OBJ;
//! * [`fit`]: fitting MANO to 2D or 3D keypoints;
//! * [`gltf`]: rigged glTF 2.0 export; [`params`]: MANO parameters as JSON (the examples' files);
//! * [`error`]: the error type, [`ManoError`];
//! * [`pickle`]: the safe pickle reader, re-exported so that `mano::pickle::parse` keeps working.

pub mod builtin;
pub mod error;
pub mod fit;
pub mod geometry;
pub mod gltf;
pub mod layer;
pub mod lbs;
mod load;
pub mod model;
pub mod params;
pub mod rotation;
pub mod scalar;

/// The safe pickle reader (the [`pickle`] crate), re-exported for existing users:
///
/// ```
/// // pickle.dumps(7, protocol=2)
/// assert_eq!(mano::pickle::parse(b"\x80\x02K\x07.")?, mano::pickle::Value::Int(7));
/// # Ok::<(), mano::pickle::PickleError>(())
/// ```
pub use ::pickle;

pub use error::{ManoError, Result};
pub use layer::{HandPose, ManoInput, ManoLayer, ManoOutput, Rotations};
pub use model::*;
pub use scalar::Scalar;
