//! Room scenes: mesh blocks, loaders, BVH, closest point, CPU SDF reference.

pub mod bvh;
pub mod closest;
pub mod gpu_layout;
pub mod mesh;
