//! CPU ray tracer for hand meshes: the pictures of HaMeR's qualitative figures (each
//! reconstruction over the input image, from the side and from the top) without OpenGL.
//!
//! HaMeR (Pavlakos et al., CVPR 2024) renders with pyrender; this crate reproduces its look —
//! the light-blue hand material, a three-light "Raymond" rig and the 90° side/top views — with
//! a BVH ray tracer, so the pictures are identical on every machine and need neither a GPU nor
//! a display. The same tracer gives exact depth and triangle-id maps for labelling keypoint
//! occlusion.
//!
//! # Modules
//! * [`mesh`] ([`Mesh`]), [`camera`] ([`Camera`], OpenCV pinhole), [`geometry`] ([`Ray`] /
//!   [`Hit`]): the geometry.
//! * [`bvh`]: [`Bvh`], obvhs's compressed wide BVH with a watertight triangle test;
//!   [`Bvh::intersect`], [`Bvh::occluded`] and batched variants over rayon.
//! * [`scene`]: [`Scene`], [`Material`], [`Light`], [`Background`], what is rendered; HaMeR's
//!   defaults are [`Material::hamer_hand`] and [`Light::hamer_rig`].
//! * [`shade`]: [`render`] with [`RenderSettings`] gives a [`Frame`]: linear RGBA, depth, mask,
//!   normals and triangle ids; [`Frame::composite`] puts it over a background in sRGB.
//! * [`view`]: [`View`] / [`view_mesh`] / [`render_views`], front, side, top and turntable
//!   views; [`figure_views`], the finished pictures of a figure (overlay on the input, turned
//!   views).
//! * [`draw`]: OpenPose hand skeletons, boxes and text; [`sheet`]: [`Sheet`], labelled figure
//!   grids; [`io`]: saving pictures as whole files (through `outfile`).
//! * [`error`] holds [`RenderError`].
//!
//! ```
//! use render::{render, Camera, Material, Mesh, RenderSettings, Scene};
//! let mesh = Mesh::new("quad", vec![[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [1.0, 1.0, 2.0], [-1.0, 1.0, 2.0]],
//!                      vec![[0, 1, 2], [0, 2, 3]]).unwrap();
//! let camera = Camera::new(32, 32, 40.0, 40.0, 16.0, 16.0).unwrap();
//! let scene = Scene::single(mesh, Material::hamer_hand(), &camera).unwrap();
//! let frame = render(&scene, &camera, &RenderSettings::preview()).unwrap();
//! assert!(frame.mask.iter().all(|&m| m));
//! ```

pub mod bvh;
pub mod camera;
pub mod draw;
pub mod error;
pub mod geometry;
pub mod io;
pub mod mesh;
pub mod scene;
pub mod shade;
pub mod sheet;
pub mod view;

pub use bvh::Bvh;
pub use camera::Camera;
pub use error::{RenderError, Result};
pub use geometry::{Hit, Ray};
pub use glam;
pub use mesh::Mesh;
pub use scene::{Background, Light, Material, Scene, HAMER_LIGHT_BLUE};
pub use shade::{render, AmbientOcclusion, Frame, RenderSettings};
pub use sheet::Sheet;
pub use view::{figure_views, render_views, view_mesh, Framing, View};
