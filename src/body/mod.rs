//! The body model: skeleton, rest pose, skinning, markers, forward kinematics and its VJP.

pub mod asset;
pub mod fk;
pub mod model;
pub mod skeleton;

pub use model::{BodyModel, NUM_MARKERS};
pub use skeleton::NUM_JOINTS;
