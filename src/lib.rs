//! # dip: Diffusion Implicit Policy, the pure core
//!
//! The data path, in the order data flows (see `../shared/design/ARCHITECTURE.md`):
//!
//! - [`body`]: the 22-joint CC0 body (MakeHuman via `anny`), forward kinematics and its VJP.
//! - [`motion`]: the 69-D pose layout, rotations, canonical frame, power-space blending.
//! - [`mocap`]: BVH reading and retargeting of real motion capture onto our body.
//! - [`scene`]: room mesh blocks, BVH, closest point, CPU SDF reference.
//! - [`diffusion`]: schedules, posterior math, the `Denoiser` trait, sampler, DIP guidance.
//! - [`reward`]: the six rewards with gradients and the `SceneField` trait they read.
//! - [`task`]: sub-tasks, goal placement, the long-horizon loop.
//!
//! Everything here is deterministic and device-free; `dip-runtime` owns threads and devices.
#![deny(missing_docs)]

pub mod body;
pub mod diffusion;
pub mod mocap;
pub mod motion;
pub mod reward;
pub mod scene;
pub mod task;
