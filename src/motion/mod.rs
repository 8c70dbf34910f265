//! Motion representation: 69-D pose layout, rotations, canonical frame, blending.
//!
//! - [`pose`]: the 69-D per-frame layout and its accessors.
//! - [`rotation`]: axis-angle, matrices, quaternions, log/exp, slerp, powers (stable near 0 and pi).
//! - [`canonical`]: the DIP canonical frame (yaw + translation) applied to poses and points.
//! - [`blend`]: chunk blending in rotation power space.
//! - [`interp`]: per-joint slerp between frames, clip sampling and resampling.
//!
//! Everything works in `f32` on caller-given slices and allocates nothing (except
//! [`interp::resample`], which fills a caller-owned `Vec`).

pub mod blend;
pub mod canonical;
pub mod interp;
pub mod pose;
pub mod rotation;

#[cfg(test)]
pub(crate) mod test_util;

/// Errors of the motion module.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotionError {
    /// The hip axis of the first frame is (nearly) vertical, so the canonical yaw is undefined.
    #[error(
        "canonical frame undefined: hip axis {axis:?} has horizontal length {horizontal} (< {min})"
    )]
    DegenerateHipAxis {
        /// The hip axis `J_rhip - J_lhip`.
        axis: [f32; 3],
        /// Length of its projection on the xy plane.
        horizontal: f32,
        /// The smallest horizontal length accepted.
        min: f32,
    },
    /// Joint positions given for the canonical frame are not finite.
    #[error("canonical frame undefined: pelvis position is not finite")]
    NonFiniteJoints,
    /// A frame rate is not a finite positive number.
    #[error("invalid frame rate {fps} (must be finite and > 0)")]
    InvalidFps {
        /// The offending rate.
        fps: f32,
    },
    /// A clip's length is not a whole number of 69-D frames.
    #[error("clip of {len} floats is not a whole number of {dim}-D frames")]
    RaggedClip {
        /// Number of floats given.
        len: usize,
        /// Floats per frame.
        dim: usize,
    },
}
