//! Room scenes: mesh blocks, loaders, BVH, closest point, CPU SDF reference.
