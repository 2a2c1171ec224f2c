//! HaMeR's data in pure Rust (no libtorch): the labelled [`sample::Sample`], where samples
//! come from (a synthetic hand world rendered by `crates/render` from `crates/mano`, and
//! readers for FreiHAND, HInt and COCO-WholeBody), how they are stored, augmented and
//! batched, and the geometry that turns an image and a hand box into the network's crop and
//! back (HaMeR's `ViTDetDataset`, `generate_image_patch_cv2` and `cam_crop_to_full`).
//!
//! # Modules
//! * [`sample`]: the labelled sample every source produces; boxes from keypoints.
//! * [`synth`]: the synthetic world (domains, hand models, renders), with
//!   [`background`] and [`occluder`] for its scenes and [`rng`] for its seeding.
//! * [`readers`]: FreiHAND, HInt and COCO-WholeBody files into samples; [`hamer_tars`]:
//!   HaMeR's released training shards (webdataset tars), filters and crops as the official loader;
//!   [`hamer_eval`]: its evaluation npz files; [`mixture`]: its training mixture (`mix_all`)
//!   streamed from those shards into training batches.
//! * [`store`]: the on-disk dataset store (safetensors shards + an index with the
//!   generating configuration's hash); subsets by fraction.
//! * [`augment`]: HaMeR's training crop and augmentation; [`loader`]: deterministic batches.
//! * [`boxes`]: the `boxes.json` of `hamer reconstruct`, boxes from 2D keypoints.
//! * [`preprocess`]: image loading and the inference crop, bit for bit as HaMeR's demo.
//! * [`camera`]: crop and full-image cameras, projection, translation solves.
//!
//! ```
//! use data::boxes::HandBox;
//! use data::preprocess::{CropInfo, CROP_SIZE};
//! // A right hand in a 640x480 image, boxed 60x80 px (already 192:256): the crop is
//! // twice the box, then its larger side.
//! let hand = HandBox::new([300.0, 200.0, 360.0, 280.0], true)?;
//! let info = CropInfo::new(&hand, 640, 480, 2.0)?;
//! assert_eq!(info.box_center, [330.0, 240.0]);
//! assert!((info.box_size - 160.0).abs() < 1e-3); // float32 as in HaMeR
//! assert_eq!(CROP_SIZE, 256);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod augment;
pub mod background;
pub mod boxes;
pub mod camera;
pub mod hamer_eval;
pub mod hamer_tars;
pub mod loader;
pub mod mixture;
pub mod occluder;
pub mod preprocess;
pub mod readers;
pub mod rng;
pub mod sample;
pub mod store;
pub mod synth;
