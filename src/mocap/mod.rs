//! Real motion capture: BVH reader and retargeting onto the dip body.
