//! # dip-runtime: how dip runs
//!
//! Devices (Vulkan compute via ash, OpenXR), inference (tract), threads and clocks, and the
//! `dip` command line. The meaning lives in the `dip` crate; this crate only runs it.
#![deny(missing_docs)]

pub mod demo;
pub mod eval;
pub mod gltf;
pub mod gpu;
pub mod infer;
pub mod plot;
pub mod preview;
pub mod profile;
pub mod render;
pub mod stream;
pub mod xr;
