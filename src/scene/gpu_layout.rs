//! Buffer layouts shared by the CPU reference and the GPU SDF kernels (`#[repr(C)]`, std430/WGSL).
//!
//! Every struct here is made of 16-byte fields only (`[f32; 4]` or `[u32; 4]`), so that its
//! std430 / WGSL storage-buffer layout is exactly its Rust layout: no implicit padding, 16-byte
//! alignment, array stride = size. A static assert pins each size. The WGSL mirror is
//!
//! ```wgsl
//! struct TriangleRecord {
//!     v: array<vec4<f32>, 3>,   // vertices a, b, c (xyz, metres; w = 0)
//!     n: array<vec4<f32>, 7>,   // pseudo-normals indexed by feature code (xyz; w = 0)
//! };
//! struct GridParams {
//!     origin_h: vec4<f32>,      // xyz = position of voxel (0,0,0), w = voxel size (metres)
//!     dims_count: vec4<u32>,    // xyz = voxel counts, w = number of triangle records
//!     band: vec4<f32>,          // x = tau (truncation band, metres), yzw = 0
//!     region_min: vec4<u32>,    // xyz = first voxel of the region to (re)bake, w = 0
//!     region_max: vec4<u32>,    // xyz = one past the last voxel of the region, w = 0
//! };
//! ```
//!
//! Feature codes (see [`crate::scene::closest`]): 0 = face interior, 1 + k = edge k (from
//! vertex k to vertex (k+1) mod 3), 4 + k = vertex k. `n[feature]` is the angle-weighted
//! pseudo-normal of that feature (Baerentzen & Aanaes 2005), so the sign of a point p with
//! closest point q on this triangle is `sign(dot(p - q, n[feature]))` (0 counts as positive).
//!
//! Bake rule (`crate::scene::sdf`): node value = sign * min(d, tau) for the nearest triangle
//! (ties: smallest block id, then triangle index); a node with no triangle within tau holds +tau.

use bytemuck::{Pod, Zeroable};

/// One triangle with the pseudo-normals of its face, 3 edges and 3 vertices (160 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct TriangleRecord {
    /// Vertices a, b, c: xyz in metres (z up), w = 0.
    pub v: [[f32; 4]; 3],
    /// Unit pseudo-normals indexed by feature code: [face, edge0, edge1, edge2, vertex0,
    /// vertex1, vertex2]; xyz, w = 0. Edge k joins vertex k and vertex (k+1) mod 3.
    pub n: [[f32; 4]; 7],
}

const _: () = assert!(core::mem::size_of::<TriangleRecord>() == 160);
const _: () = assert!(core::mem::align_of::<TriangleRecord>() == 4);

/// Uniform parameters of one SDF bake dispatch (80 bytes); see the module doc for the WGSL.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GridParams {
    /// xyz = world position of voxel (0,0,0) (a grid node), w = voxel size in metres.
    pub origin_h: [f32; 4],
    /// xyz = voxel counts along x, y, z; w = number of triangle records.
    pub dims_count: [u32; 4],
    /// x = tau, the truncation band in metres; yzw = 0.
    pub band: [f32; 4],
    /// xyz = first voxel index of the region to bake; w = 0.
    pub region_min: [u32; 4],
    /// xyz = one past the last voxel index of the region to bake; w = 0.
    pub region_max: [u32; 4],
}

const _: () = assert!(core::mem::size_of::<GridParams>() == 80);

impl TriangleRecord {
    /// Vertex `k` (0..3) as a `Vec3`.
    #[inline]
    pub fn vertex(&self, k: usize) -> glam::Vec3 {
        let v = self.v[k];
        glam::Vec3::new(v[0], v[1], v[2])
    }

    /// Pseudo-normal for a feature code (0..7) as a `Vec3`.
    #[inline]
    pub fn normal(&self, feature: u32) -> glam::Vec3 {
        let n = self.n[feature as usize];
        glam::Vec3::new(n[0], n[1], n[2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangle_record_layout_is_ten_vec4s() {
        assert_eq!(core::mem::offset_of!(TriangleRecord, v), 0);
        assert_eq!(core::mem::offset_of!(TriangleRecord, n), 48);
        let r = TriangleRecord::zeroed();
        assert_eq!(bytemuck::bytes_of(&r).len(), 160);
    }

    #[test]
    fn grid_params_fields_sit_on_16_byte_boundaries() {
        assert_eq!(core::mem::offset_of!(GridParams, dims_count), 16);
        assert_eq!(core::mem::offset_of!(GridParams, band), 32);
        assert_eq!(core::mem::offset_of!(GridParams, region_min), 48);
        assert_eq!(core::mem::offset_of!(GridParams, region_max), 64);
    }
}
