//! The 69-D pose layout: root orientation, 21 joint rotations, root translation.
//!
//! One frame is `[root orientation (3) | joints 1..22 (63) | root translation (3)]`, all
//! axis-angle vectors (radians, direction = axis) in the joint order of
//! [`crate::body::skeleton::JOINT_NAMES`]. Rotation `j` (0 = root orientation, `1..22` = the
//! joint of that index, relative to its parent) lives at `3 j .. 3 j + 3`. The translation is
//! in metres and moves the pelvis: `pelvis_world = rest_pelvis + trans`, and the root rotation
//! acts about the pelvis. A clip is `S` frames stored contiguously (`S * POSE_DIM` floats).

use core::ops::Range;

use glam::Vec3;

use crate::body::skeleton::NUM_JOINTS;

/// Floats per frame.
pub const POSE_DIM: usize = 69;
/// Rotations per frame (root orientation + 21 joints), one per skeleton joint.
pub const NUM_ROTATIONS: usize = NUM_JOINTS;
/// Range of the root orientation (axis-angle).
pub const ROOT_ORIENT: Range<usize> = 0..3;
/// Range of the 21 body-joint rotations (axis-angle, joints 1..22).
pub const BODY: Range<usize> = 3..66;
/// Range of the root translation (metres).
pub const TRANS: Range<usize> = 66..69;
/// Frame rate of the motion representation.
pub const FPS: f32 = 40.0;
/// Frames in one generated chunk (4 s at [`FPS`]).
pub const CLIP_FRAMES: usize = 160;

const _: () = assert!(3 * NUM_ROTATIONS + 3 == POSE_DIM);
const _: () = assert!(BODY.end == TRANS.start && ROOT_ORIENT.end == BODY.start);

#[inline]
fn check_frame(len: usize) {
    assert!(
        len == POSE_DIM,
        "pose frame has {len} floats, expected {POSE_DIM}"
    );
}

/// Axis-angle rotation `j` of a frame (0 = root orientation, `1..22` = joint `j`).
///
/// # Panics
/// If `frame.len() != POSE_DIM` or `j >= NUM_ROTATIONS`.
#[inline]
pub fn joint_aa(frame: &[f32], j: usize) -> Vec3 {
    check_frame(frame.len());
    assert!(j < NUM_ROTATIONS, "rotation index {j} out of range");
    Vec3::new(frame[3 * j], frame[3 * j + 1], frame[3 * j + 2])
}

/// Sets axis-angle rotation `j` of a frame (0 = root orientation).
///
/// # Panics
/// If `frame.len() != POSE_DIM` or `j >= NUM_ROTATIONS`.
#[inline]
pub fn set_joint_aa(frame: &mut [f32], j: usize, aa: Vec3) {
    check_frame(frame.len());
    assert!(j < NUM_ROTATIONS, "rotation index {j} out of range");
    frame[3 * j..3 * j + 3].copy_from_slice(&aa.to_array());
}

/// Root orientation (axis-angle) of a frame.
///
/// # Panics
/// If `frame.len() != POSE_DIM`.
#[inline]
pub fn root_orient(frame: &[f32]) -> Vec3 {
    joint_aa(frame, 0)
}

/// Sets the root orientation (axis-angle) of a frame.
///
/// # Panics
/// If `frame.len() != POSE_DIM`.
#[inline]
pub fn set_root_orient(frame: &mut [f32], aa: Vec3) {
    set_joint_aa(frame, 0, aa);
}

/// Root translation of a frame (`pelvis_world = rest_pelvis + trans`).
///
/// # Panics
/// If `frame.len() != POSE_DIM`.
#[inline]
pub fn trans(frame: &[f32]) -> Vec3 {
    check_frame(frame.len());
    Vec3::from_slice(&frame[TRANS])
}

/// Sets the root translation of a frame.
///
/// # Panics
/// If `frame.len() != POSE_DIM`.
#[inline]
pub fn set_trans(frame: &mut [f32], t: Vec3) {
    check_frame(frame.len());
    frame[TRANS].copy_from_slice(&t.to_array());
}

/// Number of frames in a clip.
///
/// # Panics
/// If `clip.len()` is not a multiple of `POSE_DIM`.
#[inline]
pub fn num_frames(clip: &[f32]) -> usize {
    assert!(
        clip.len() % POSE_DIM == 0,
        "clip of {} floats is not whole frames",
        clip.len()
    );
    clip.len() / POSE_DIM
}

/// Frame `i` of a clip.
///
/// # Panics
/// If frame `i` is not wholly inside `clip`.
#[inline]
pub fn frame(clip: &[f32], i: usize) -> &[f32] {
    &clip[i * POSE_DIM..(i + 1) * POSE_DIM]
}

/// Frame `i` of a clip, mutable.
///
/// # Panics
/// If frame `i` is not wholly inside `clip`.
#[inline]
pub fn frame_mut(clip: &mut [f32], i: usize) -> &mut [f32] {
    &mut clip[i * POSE_DIM..(i + 1) * POSE_DIM]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accessors_address_the_documented_ranges() {
        let mut f = [0.0f32; POSE_DIM];
        for (i, x) in f.iter_mut().enumerate() {
            *x = i as f32;
        }
        assert_eq!(root_orient(&f), Vec3::new(0.0, 1.0, 2.0));
        assert_eq!(joint_aa(&f, 1), Vec3::new(3.0, 4.0, 5.0));
        assert_eq!(joint_aa(&f, 21), Vec3::new(63.0, 64.0, 65.0));
        assert_eq!(trans(&f), Vec3::new(66.0, 67.0, 68.0));
        set_joint_aa(&mut f, 21, Vec3::splat(-1.0));
        set_trans(&mut f, Vec3::splat(-2.0));
        set_root_orient(&mut f, Vec3::splat(-3.0));
        assert_eq!(&f[63..66], &[-1.0; 3]);
        assert_eq!(&f[TRANS], &[-2.0; 3]);
        assert_eq!(&f[ROOT_ORIENT], &[-3.0; 3]);
        assert_eq!(f[BODY.start], 3.0);
    }

    #[test]
    fn clip_frames_are_contiguous_slices() {
        let mut clip = vec![0.0f32; 3 * POSE_DIM];
        frame_mut(&mut clip, 2)[0] = 7.0;
        assert_eq!(num_frames(&clip), 3);
        assert_eq!(frame(&clip, 2)[0], 7.0);
        assert_eq!(clip[2 * POSE_DIM], 7.0);
    }

    #[test]
    #[should_panic(expected = "expected 69")]
    fn short_frame_panics() {
        let f = [0.0f32; 68];
        let _ = joint_aa(&f, 0);
    }

    #[test]
    #[should_panic(expected = "out of range")]
    fn rotation_index_22_panics() {
        let f = [0.0f32; POSE_DIM];
        let _ = joint_aa(&f, 22);
    }

    #[test]
    #[should_panic(expected = "not whole frames")]
    fn ragged_clip_panics() {
        let _ = num_frames(&[0.0; 70]);
    }
}
