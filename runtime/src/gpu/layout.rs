//! Buffer layouts shared with `shaders/common.wgsl` (`#[repr(C)]`, Pod, static size asserts).
//!
//! Every struct is made of 16-byte fields, so its WGSL layout (storage buffers and push
//! constants) equals its Rust layout. The bake's `TriangleRecord` and `GridParams` are
//! defined once, in `dip::scene::gpu_layout`, and mirrored in the same header.

use bytemuck::{Pod, Zeroable};

/// Push constants of `sdf_sample.wgsl` (32 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SampleParams {
    /// xyz = world position of grid node (0,0,0), w = voxel size (metres).
    pub origin_h: [f32; 4],
    /// xyz = node counts, w = number of points.
    pub dims_count: [u32; 4],
}
const _: () = assert!(std::mem::size_of::<SampleParams>() == 32);

/// Push constants of `rewards.wgsl` (64 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct RewardParams {
    /// xyz = world position of grid node (0,0,0), w = voxel size (metres).
    pub origin_h: [f32; 4],
    /// xyz = node counts, w = markers per frame M.
    pub dims: [u32; 4],
    /// x = frames per candidate S, y = candidates N.
    pub shape: [u32; 4],
    /// x = penetration margin (metres), y = contact epsilon (metres).
    pub consts: [f32; 4],
}
const _: () = assert!(std::mem::size_of::<RewardParams>() == 64);

/// Per-frame output of `rewards.wgsl` (32 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct FrameReward {
    /// x = sum over markers of ReLU(-sdf - margin); y = min |sdf| over contact markers
    /// (+inf when the frame has none); z = the sdf at that marker; w = 0.
    pub sums: [f32; 4],
    /// x = marker index of the contact minimum (`u32::MAX` when none).
    pub arg: [u32; 4],
}
const _: () = assert!(std::mem::size_of::<FrameReward>() == 32);

/// Per-candidate output of `rewards.wgsl` (16 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct CandidateReward {
    /// x = sum over frames of the penetration sums; y = sum over frames of
    /// max(contact_min - eps, 0); z = max over frames of the penetration sum; w = number of
    /// frames with a contact marker.
    pub v: [f32; 4],
}
const _: () = assert!(std::mem::size_of::<CandidateReward>() == 16);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reward_params_fields_sit_on_16_byte_boundaries() {
        assert_eq!(std::mem::offset_of!(RewardParams, dims), 16);
        assert_eq!(std::mem::offset_of!(RewardParams, shape), 32);
        assert_eq!(std::mem::offset_of!(RewardParams, consts), 48);
        assert_eq!(std::mem::offset_of!(FrameReward, arg), 16);
        assert_eq!(std::mem::offset_of!(SampleParams, dims_count), 16);
    }
}
