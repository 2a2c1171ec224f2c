//! hamer

pub mod data;
pub mod eval;
pub mod boxes;
pub mod preprocess;
pub mod camera;
pub mod checkpoint;
pub mod inference;
pub mod model;
pub mod evaluate;
pub mod train;
pub mod keypoint_head;
