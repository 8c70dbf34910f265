//! Interpolation between frames: per-joint slerp, clip sampling and resampling.

use super::MotionError;
use super::pose::{self, NUM_ROTATIONS, POSE_DIM};
use super::rotation::{aa_to_quat, quat_to_aa, slerp};

/// Interpolates two 69-D frames: per-rotation shortest-arc slerp, linear translation.
///
/// `alpha` 0 and 1 copy `a` and `b` exactly; other values give principal axis-angles
/// (values outside `[0, 1]` extrapolate).
///
/// # Panics
/// If any slice's length is not `POSE_DIM`.
pub fn interpolate_frames(a: &[f32], b: &[f32], alpha: f32, out: &mut [f32]) {
    assert!(
        a.len() == POSE_DIM && b.len() == POSE_DIM && out.len() == POSE_DIM,
        "interpolated frames must have {POSE_DIM} floats"
    );
    if alpha == 0.0 || alpha == 1.0 {
        out.copy_from_slice(if alpha == 0.0 { a } else { b });
        return;
    }
    for j in 0..NUM_ROTATIONS {
        let qa = aa_to_quat(pose::joint_aa(a, j));
        let qb = aa_to_quat(pose::joint_aa(b, j));
        pose::set_joint_aa(out, j, quat_to_aa(slerp(qa, qb, alpha)));
    }
    pose::set_trans(out, pose::trans(a).lerp(pose::trans(b), alpha));
}

/// The frame of a clip at time `t` (seconds, frame 0 at `t = 0`), clamped to the clip's span.
///
/// # Panics
/// If `clip` is empty or not whole frames, `out.len() != POSE_DIM`, or `fps` is not positive.
pub fn sample_clip(clip: &[f32], fps: f64, t: f64, out: &mut [f32]) {
    let n = pose::num_frames(clip);
    assert!(n > 0, "cannot sample an empty clip");
    assert!(fps > 0.0, "fps must be positive, got {fps}");
    let p = (t * fps).clamp(0.0, (n - 1) as f64);
    let (i0, alpha) = split_position(p, n);
    if alpha == 0.0 {
        out.copy_from_slice(pose::frame(clip, i0));
    } else {
        interpolate_frames(pose::frame(clip, i0), pose::frame(clip, i0 + 1), alpha, out);
    }
}

/// Splits a position `p` in `[0, n - 1]` into a frame index and a fraction towards the next.
fn split_position(p: f64, n: usize) -> (usize, f32) {
    let i0 = p.floor() as usize;
    if i0 + 1 >= n {
        (n - 1, 0.0)
    } else {
        (i0, (p - i0 as f64) as f32)
    }
}

/// Number of frames of a clip of `n` frames resampled from `src_fps` to `dst_fps`.
///
/// The output covers the same span, `floor((n - 1) dst / src) + 1` frames (0 for an empty clip);
/// a span within 1e-6 frame of a whole number counts as whole.
pub fn resampled_len(n: usize, src_fps: f64, dst_fps: f64) -> usize {
    if n == 0 {
        return 0;
    }
    ((n - 1) as f64 * dst_fps / src_fps + 1e-6).floor() as usize + 1
}

/// Resamples a clip from `src_fps` to `dst_fps`, replacing `out`'s contents.
///
/// Output frame `i` is the clip at time `i / dst_fps`, by [`interpolate_frames`]; frames that
/// fall on an input frame are copied exactly. `out` only allocates when it lacks capacity.
///
/// # Errors
/// [`MotionError::InvalidFps`] for a rate that is not finite and positive,
/// [`MotionError::RaggedClip`] when `frames` is not whole 69-D frames.
pub fn resample(
    frames: &[f32],
    src_fps: f32,
    dst_fps: f32,
    out: &mut Vec<f32>,
) -> Result<(), MotionError> {
    for fps in [src_fps, dst_fps] {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(MotionError::InvalidFps { fps });
        }
    }
    if frames.len() % POSE_DIM != 0 {
        return Err(MotionError::RaggedClip {
            len: frames.len(),
            dim: POSE_DIM,
        });
    }
    let n = frames.len() / POSE_DIM;
    let (src, dst) = (f64::from(src_fps), f64::from(dst_fps));
    let m = resampled_len(n, src, dst);
    out.clear();
    out.resize(m * POSE_DIM, 0.0);
    for (i, o) in out.chunks_exact_mut(POSE_DIM).enumerate() {
        let p = i as f64 * src / dst;
        // Snap positions within rounding of an input frame onto it.
        let p = if (p - p.round()).abs() < 1e-6 {
            p.round()
        } else {
            p
        }
        .min((n - 1) as f64);
        let (i0, alpha) = split_position(p, n);
        if alpha == 0.0 {
            o.copy_from_slice(pose::frame(frames, i0));
        } else {
            interpolate_frames(
                pose::frame(frames, i0),
                pose::frame(frames, i0 + 1),
                alpha,
                o,
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::rotation::{aa_to_mat, mat_angle_between};
    use crate::motion::test_util::Rng;
    use core::f32::consts::PI;
    use glam::Vec3;

    /// A clip whose rotations turn about fixed axes at constant rates and moves linearly.
    fn analytic_frame(t: f32, out: &mut [f32]) {
        for j in 0..NUM_ROTATIONS {
            let axis = Vec3::new(1.0, j as f32 * 0.3, -0.5).normalize();
            let rate = 0.5 + 0.05 * j as f32;
            pose::set_joint_aa(out, j, axis * (0.2 + rate * t));
        }
        pose::set_trans(
            out,
            Vec3::new(1.0, -0.5, 0.9) + Vec3::new(0.8, 0.3, -0.1) * t,
        );
    }

    fn analytic_clip(n: usize, fps: f32) -> Vec<f32> {
        let mut clip = vec![0.0; n * POSE_DIM];
        for (i, f) in clip.chunks_exact_mut(POSE_DIM).enumerate() {
            analytic_frame(i as f32 / fps, f);
        }
        clip
    }

    fn assert_frames_close(a: &[f32], b: &[f32], tol: f32) {
        for j in 0..NUM_ROTATIONS {
            let ra = aa_to_mat(pose::joint_aa(a, j));
            let rb = aa_to_mat(pose::joint_aa(b, j));
            assert!(mat_angle_between(ra, rb) < tol, "rotation {j}");
        }
        assert!((pose::trans(a) - pose::trans(b)).length() < tol);
    }

    #[test]
    fn interpolation_endpoints_are_exact_and_midpoint_is_on_the_arc() {
        let mut rng = Rng::new(31);
        let mut a = [0.0; POSE_DIM];
        let mut b = [0.0; POSE_DIM];
        for x in a.iter_mut().chain(b.iter_mut()) {
            *x = rng.range(-1.5, 1.5);
        }
        let mut out = [0.0; POSE_DIM];
        interpolate_frames(&a, &b, 0.0, &mut out);
        assert_eq!(out, a);
        interpolate_frames(&a, &b, 1.0, &mut out);
        assert_eq!(out, b);
        interpolate_frames(&a, &b, 0.3, &mut out);
        for j in 0..NUM_ROTATIONS {
            let ra = aa_to_mat(pose::joint_aa(&a, j));
            let rb = aa_to_mat(pose::joint_aa(&b, j));
            let r = aa_to_mat(pose::joint_aa(&out, j));
            let total = mat_angle_between(ra, rb);
            assert!((mat_angle_between(ra, r) - 0.3 * total).abs() < 1e-4);
            assert!((mat_angle_between(r, rb) - 0.7 * total).abs() < 1e-4);
        }
        let tr = pose::trans(&a).lerp(pose::trans(&b), 0.3);
        assert!((pose::trans(&out) - tr).length() < 1e-6);
    }

    #[test]
    fn interpolation_takes_the_short_way_across_pi() {
        let mut a = [0.0; POSE_DIM];
        let mut b = [0.0; POSE_DIM];
        // 0.95 pi about +z and 0.95 pi about -z are 0.1 pi apart the short way.
        pose::set_root_orient(&mut a, Vec3::Z * 0.95 * PI);
        pose::set_root_orient(&mut b, -Vec3::Z * 0.95 * PI);
        let mut out = [0.0; POSE_DIM];
        interpolate_frames(&a, &b, 0.5, &mut out);
        let r = aa_to_mat(pose::root_orient(&out));
        assert!(mat_angle_between(r, aa_to_mat(Vec3::Z * PI)) < 1e-5);
    }

    #[test]
    fn resampling_120_to_40_fps_keeps_every_third_frame() {
        let clip = analytic_clip(10, 120.0);
        let mut out = Vec::new();
        resample(&clip, 120.0, 40.0, &mut out).expect("valid rates");
        assert_eq!(pose::num_frames(&out), 4);
        for i in 0..4 {
            assert_eq!(pose::frame(&out, i), pose::frame(&clip, 3 * i));
        }
    }

    #[test]
    fn resampling_between_frames_follows_the_analytic_motion() {
        // 30 -> 40 fps: 3 of 4 output frames fall between input frames.
        let clip = analytic_clip(31, 30.0);
        let mut out = Vec::new();
        resample(&clip, 30.0, 40.0, &mut out).expect("valid rates");
        assert_eq!(pose::num_frames(&out), resampled_len(31, 30.0, 40.0));
        assert_eq!(pose::num_frames(&out), 41);
        let mut expect = [0.0; POSE_DIM];
        for i in 0..41 {
            analytic_frame(i as f32 / 40.0, &mut expect);
            assert_frames_close(pose::frame(&out, i), &expect, 1e-4);
        }
    }

    #[test]
    fn same_rate_resampling_copies_and_empty_clip_gives_empty() {
        let clip = analytic_clip(7, 40.0);
        let mut out = vec![1.0; 3];
        resample(&clip, 40.0, 40.0, &mut out).expect("valid rates");
        assert_eq!(out, clip);
        resample(&[], 120.0, 40.0, &mut out).expect("valid rates");
        assert!(out.is_empty());
    }

    #[test]
    fn invalid_rates_and_ragged_clips_are_errors() {
        let mut out = Vec::new();
        let clip = analytic_clip(2, 40.0);
        for bad in [0.0, -40.0, f32::NAN, f32::INFINITY] {
            let err = resample(&clip, bad, 40.0, &mut out).expect_err("bad rate");
            assert!(matches!(err, MotionError::InvalidFps { .. }), "{err}");
            assert!(err.to_string().contains("frame rate"));
            assert!(resample(&clip, 40.0, bad, &mut out).is_err());
        }
        let err = resample(&clip[..100], 40.0, 40.0, &mut out).expect_err("ragged");
        assert_eq!(
            err,
            MotionError::RaggedClip {
                len: 100,
                dim: POSE_DIM
            }
        );
        assert!(err.to_string().contains("100"));
    }

    #[test]
    fn sampling_a_clip_interpolates_and_clamps_to_its_span() {
        let clip = analytic_clip(9, 40.0);
        let mut out = [0.0; POSE_DIM];
        let mut expect = [0.0; POSE_DIM];
        for t in [0.0f64, 0.0125, 0.1, 0.137, 0.2] {
            sample_clip(&clip, 40.0, t, &mut out);
            analytic_frame(t as f32, &mut expect);
            assert_frames_close(&out, &expect, 1e-4);
        }
        sample_clip(&clip, 40.0, -1.0, &mut out);
        assert_eq!(&out[..], pose::frame(&clip, 0));
        sample_clip(&clip, 40.0, 10.0, &mut out);
        assert_eq!(&out[..], pose::frame(&clip, 8));
        sample_clip(pose::frame(&clip, 3), 40.0, 5.0, &mut out);
        assert_eq!(&out[..], pose::frame(&clip, 3));
    }
}
