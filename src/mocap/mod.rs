//! Real motion capture: BVH reader and retargeting onto the dip body.
pub mod bvh;
pub mod bvh_write;
pub mod dataset;
pub mod euler;
pub mod index;
pub mod resample;
pub mod retarget;
