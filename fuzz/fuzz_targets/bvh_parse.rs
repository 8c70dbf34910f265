//! Feeds arbitrary bytes to the BVH reader: it must return Ok or Err, never panic, hang or
//! allocate without bound; on Ok the result's invariants must hold and FK must not panic.
#![no_main]

use dip::mocap::bvh::{Bvh, BvhLimits};
use dip::mocap::euler::{bvh_world_end_sites, bvh_world_joints, clip_local_rotations};
use dip::mocap::resample::RotationClip;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // Tighter caps than the defaults keep each run fast; the logic is the same.
    let limits = BvhLimits {
        max_joints: 256,
        max_frames: 10_000,
        max_values: 1 << 20,
        max_line_bytes: 1 << 16,
    };
    match Bvh::from_reader_with_limits(data, "<fuzz>", limits) {
        Ok(b) => {
            assert_eq!(b.data().len(), b.n_frames() * b.n_channels());
            assert!(b.frame_time() > 0.0 && b.frame_time().is_finite());
            assert!(b.data().iter().all(|v| v.is_finite()));
            let mut channels = 0;
            for (i, j) in b.joints().iter().enumerate() {
                assert!(j.parent.is_none_or(|p| p < i));
                assert_eq!(j.first_channel, channels);
                channels += j.channels.len();
            }
            assert_eq!(channels, b.n_channels());
            for f in 0..b.n_frames().min(4) {
                let p = bvh_world_joints(&b, f).expect("frame in range");
                assert_eq!(p.len(), b.joints().len());
                let _ = bvh_world_end_sites(&b, f);
            }
            assert!(bvh_world_joints(&b, b.n_frames()).is_none());
            let _ = clip_local_rotations(&b);
            let clip = RotationClip::from_bvh(&b, b.leading_tpose_frames());
            if let Ok(r) = clip.resample(1.0 / 40.0) {
                assert_eq!(r.rotations.len(), r.n_frames() * r.n_joints);
            }
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.starts_with("<fuzz>:"), "{msg}");
        }
    }
});
