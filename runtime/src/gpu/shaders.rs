//! SPIR-V of every kernel in `shaders/`, compiled by `runtime/build.rs` and embedded.
#![allow(missing_docs)]
include!(concat!(env!("OUT_DIR"), "/shaders.rs"));
