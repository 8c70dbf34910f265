//! Blending a new chunk into the history in rotation power space.
//!
//! Over an overlap of `H` frames, frame `k = 1..=H` becomes, per rotation (22 per frame),
//! `R = (R_new R_old^-1)^gamma_k R_old` with `gamma_k = k / (H + 1)`, and the translation
//! `(1 - gamma) t_old + gamma t_new`. `gamma = 0` gives the old frame and `gamma = 1` the new
//! one, bit for bit. The power uses the logarithm of `D = R_new R_old^-1`; when `D` is a
//! half-turn the two logarithms `+-pi n` are both geodesics, and [`blend_overlap`] keeps the
//! one continuous with the previous overlap frame (see [`choose_log_branch`]).

use core::f32::consts::{PI, TAU};

use glam::{Mat3, Vec3};

use super::pose::{self, NUM_ROTATIONS, POSE_DIM};
use super::rotation::{aa_to_mat, mat_to_aa};

/// The blend weight of overlap frame `k` (1-based) of `h`: `k / (h + 1)`.
#[inline]
pub fn overlap_gamma(k: usize, h: usize) -> f32 {
    k as f32 / (h + 1) as f32
}

/// `(R_new R_old^-1)^gamma R_old` on the principal logarithm; exact at `gamma` 0 and 1.
#[inline]
pub fn blend_rotation(r_old: Mat3, r_new: Mat3, gamma: f32) -> Mat3 {
    blend_rotation_on_branch(r_old, r_new, gamma, None).0
}

/// Within this angle (radians) of a half-turn, [`choose_log_branch`] may leave the principal log.
pub const BRANCH_WINDOW: f32 = 0.5;

/// The logarithm of a rotation (given by its principal log `v`) nearest to `prev`.
///
/// The candidates are `v` and the other branch `v - 2 pi v / |v|` (same rotation); the other
/// branch is only considered when `|v| > pi - BRANCH_WINDOW`, so away from a half-turn the
/// principal log is always kept.
#[inline]
pub fn choose_log_branch(v: Vec3, prev: Vec3) -> Vec3 {
    let theta = v.length();
    if theta <= PI - BRANCH_WINDOW {
        return v;
    }
    let alt = v * (1.0 - TAU / theta);
    if (alt - prev).length_squared() < (v - prev).length_squared() {
        alt
    } else {
        v
    }
}

/// Blends one rotation, taking the log of `D = R_new R_old^T` nearest to `prev` if given.
///
/// Returns the blended rotation and the log of `D` used.
fn blend_rotation_on_branch(
    r_old: Mat3,
    r_new: Mat3,
    gamma: f32,
    prev: Option<Vec3>,
) -> (Mat3, Vec3) {
    let v = mat_to_aa(r_new * r_old.transpose());
    let v = match prev {
        Some(p) => choose_log_branch(v, p),
        None => v,
    };
    if gamma == 0.0 {
        return (r_old, v);
    }
    if gamma == 1.0 {
        return (r_new, v);
    }
    (aa_to_mat(v * gamma) * r_old, v)
}

/// Blends two 69-D frames with weight `gamma` (0 = `old`, 1 = `new`, exact copies).
///
/// Rotations use the principal logarithm; outputs are principal axis-angles.
///
/// # Panics
/// If any slice's length is not `POSE_DIM`.
pub fn blend_frames(old: &[f32], new: &[f32], gamma: f32, out: &mut [f32]) {
    blend_frames_tracked(old, new, gamma, out, None);
}

/// [`blend_frames`] with per-rotation log-branch tracking (`prev` is read and updated).
fn blend_frames_tracked(
    old: &[f32],
    new: &[f32],
    gamma: f32,
    out: &mut [f32],
    mut prev: Option<&mut [Vec3; NUM_ROTATIONS]>,
) {
    assert!(
        old.len() == POSE_DIM && new.len() == POSE_DIM && out.len() == POSE_DIM,
        "blend frames must have {POSE_DIM} floats"
    );
    if gamma == 0.0 || gamma == 1.0 {
        out.copy_from_slice(if gamma == 0.0 { old } else { new });
        return;
    }
    for j in 0..NUM_ROTATIONS {
        let r_old = aa_to_mat(pose::joint_aa(old, j));
        let r_new = aa_to_mat(pose::joint_aa(new, j));
        let p = prev.as_deref().map(|p| p[j]);
        let (r, v) = blend_rotation_on_branch(r_old, r_new, gamma, p);
        if let Some(p) = prev.as_deref_mut() {
            p[j] = v;
        }
        pose::set_joint_aa(out, j, mat_to_aa(r));
    }
    let t = pose::trans(old).lerp(pose::trans(new), gamma);
    pose::set_trans(out, t);
}

/// Blends the first `h` frames of a new chunk, in place, into the history's last `h` frames.
///
/// Frame `k` (1-based) of `new_head` becomes `blend_frames(history_tail[k], new_head[k],
/// k / (h + 1))`, except that each rotation's log of `R_new R_old^-1` follows the branch
/// nearest to the previous overlap frame's, so the result stays continuous even when old and
/// new differ by about 180 degrees. Frames of `new_head` after the first `h` are untouched.
///
/// # Panics
/// If `history_tail.len() != h * POSE_DIM` or `new_head.len() < h * POSE_DIM`.
pub fn blend_overlap(history_tail: &[f32], new_head: &mut [f32], h: usize) {
    assert!(
        history_tail.len() == h * POSE_DIM,
        "history tail has {} floats, expected {h} frames",
        history_tail.len()
    );
    assert!(
        new_head.len() >= h * POSE_DIM,
        "new chunk has {} floats, fewer than {h} frames",
        new_head.len()
    );
    let mut prev = [Vec3::ZERO; NUM_ROTATIONS];
    let mut out = [0.0f32; POSE_DIM];
    for k in 0..h {
        let old = pose::frame(history_tail, k);
        let new = pose::frame_mut(new_head, k);
        let gamma = overlap_gamma(k + 1, h);
        if k == 0 {
            // First overlap frame: principal branch, which seeds the tracking.
            blend_frames_seed(old, new, gamma, &mut out, &mut prev);
        } else {
            blend_frames_tracked(old, new, gamma, &mut out, Some(&mut prev));
        }
        new.copy_from_slice(&out);
    }
}

/// First overlap frame: blend on the principal branch and record the logs used.
fn blend_frames_seed(
    old: &[f32],
    new: &[f32],
    gamma: f32,
    out: &mut [f32],
    prev: &mut [Vec3; NUM_ROTATIONS],
) {
    for (j, p) in prev.iter_mut().enumerate() {
        let d = aa_to_mat(pose::joint_aa(new, j)) * aa_to_mat(pose::joint_aa(old, j)).transpose();
        *p = mat_to_aa(d);
    }
    blend_frames(old, new, gamma, out);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::rotation::{aa_to_quat, mat_angle_between, quat_to_mat, slerp};
    use crate::motion::test_util::{Rng, mat_diff, orthonormality_error};

    fn random_frame(rng: &mut Rng, max_angle: f32) -> [f32; POSE_DIM] {
        let mut f = [0.0; POSE_DIM];
        for j in 0..NUM_ROTATIONS {
            pose::set_joint_aa(&mut f, j, rng.aa(max_angle));
        }
        pose::set_trans(&mut f, rng.unit_vec3() * rng.range(0.0, 3.0));
        f
    }

    #[test]
    fn blend_endpoints_are_exact_copies() {
        let mut rng = Rng::new(21);
        let (a, b) = (random_frame(&mut rng, PI), random_frame(&mut rng, PI));
        let mut out = [0.0; POSE_DIM];
        blend_frames(&a, &b, 0.0, &mut out);
        assert_eq!(out, a);
        blend_frames(&a, &b, 1.0, &mut out);
        assert_eq!(out, b);
        let (ra, rb) = (
            aa_to_mat(Vec3::new(0.1, 2.0, -0.4)),
            aa_to_mat(Vec3::new(-1.0, 0.3, 0.2)),
        );
        assert_eq!(blend_rotation(ra, rb, 0.0), ra);
        assert_eq!(blend_rotation(ra, rb, 1.0), rb);
    }

    #[test]
    fn blend_moves_monotonically_along_the_geodesic() {
        let mut rng = Rng::new(22);
        for _ in 0..50 {
            let (a, b) = (
                random_frame(&mut rng, PI - 0.05),
                random_frame(&mut rng, PI - 0.05),
            );
            let mut out = [0.0; POSE_DIM];
            for j in 0..NUM_ROTATIONS {
                let ra = aa_to_mat(pose::joint_aa(&a, j));
                let rb = aa_to_mat(pose::joint_aa(&b, j));
                let total = mat_angle_between(ra, rb);
                let (mut last_old, mut last_new) = (-1.0f32, f32::INFINITY);
                for s in 1..20 {
                    let g = s as f32 / 20.0;
                    blend_frames(&a, &b, g, &mut out);
                    let r = aa_to_mat(pose::joint_aa(&out, j));
                    let (d_old, d_new) = (mat_angle_between(ra, r), mat_angle_between(r, rb));
                    assert!(d_old > last_old && d_new < last_new, "joint {j} gamma {g}");
                    // On the geodesic: distances add up to the total.
                    assert!((d_old + d_new - total).abs() < 1e-4);
                    assert!((d_old - g * total).abs() < 1e-4);
                    (last_old, last_new) = (d_old, d_new);
                }
            }
        }
    }

    #[test]
    fn matrix_power_blend_equals_quaternion_slerp() {
        let mut rng = Rng::new(23);
        for _ in 0..500 {
            let (va, vb, g) = (rng.aa(PI), rng.aa(PI), rng.unit());
            let r = blend_rotation(aa_to_mat(va), aa_to_mat(vb), g);
            let q = slerp(aa_to_quat(va), aa_to_quat(vb), g);
            let rq = quat_to_mat(q);
            // Near a half-turn difference the two may take opposite (equally short) arcs.
            if mat_angle_between(aa_to_mat(va), aa_to_mat(vb)) < PI - 1e-2 {
                assert!(mat_diff(r, rq) < 1e-5, "{}", mat_diff(r, rq));
            }
        }
    }

    #[test]
    fn half_turn_difference_blends_to_valid_rotations() {
        let mut rng = Rng::new(24);
        for i in 0..200 {
            let r_old = aa_to_mat(rng.aa(PI));
            let eps = [0.0, 1e-7, -1e-7, 1e-4][i % 4];
            let d = aa_to_mat(rng.unit_vec3() * (PI + eps));
            let r_new = d * r_old;
            for g in [0.1f32, 0.5, 0.9] {
                let r = blend_rotation(r_old, r_new, g);
                assert!(r.is_finite() && orthonormality_error(r) < 2e-6);
                assert!((r.determinant() - 1.0).abs() < 2e-6);
                let d_old = mat_angle_between(r_old, r);
                assert!((d_old - g * PI).abs() < 2e-3, "gamma {g}: {d_old}");
            }
        }
    }

    #[test]
    fn translation_blends_linearly() {
        let mut a = [0.0; POSE_DIM];
        let mut b = [0.0; POSE_DIM];
        pose::set_trans(&mut a, Vec3::new(1.0, 2.0, 3.0));
        pose::set_trans(&mut b, Vec3::new(-3.0, 6.0, 3.5));
        let mut out = [0.0; POSE_DIM];
        blend_frames(&a, &b, 0.25, &mut out);
        assert!((pose::trans(&out) - Vec3::new(0.0, 3.0, 3.125)).length() < 1e-6);
    }

    #[test]
    fn overlap_uses_gamma_k_over_h_plus_one_and_leaves_later_frames() {
        let mut rng = Rng::new(25);
        let h = 5;
        let mut hist = vec![0.0; h * POSE_DIM];
        let mut new = vec![0.0; (h + 2) * POSE_DIM];
        for f in hist
            .chunks_exact_mut(POSE_DIM)
            .chain(new.chunks_exact_mut(POSE_DIM))
        {
            f.copy_from_slice(&random_frame(&mut rng, PI));
        }
        // New rotations within 2 rad of the old ones (away from the half-turn window).
        for k in 0..h {
            for j in 0..NUM_ROTATIONS {
                let r_old = aa_to_mat(pose::joint_aa(pose::frame(&hist, k), j));
                let r_new = aa_to_mat(rng.aa(2.0)) * r_old;
                pose::set_joint_aa(pose::frame_mut(&mut new, k), j, mat_to_aa(r_new));
            }
        }
        let orig = new.clone();
        blend_overlap(&hist, &mut new, h);
        for k in 0..h {
            let mut expect = [0.0; POSE_DIM];
            let g = (k + 1) as f32 / 6.0;
            blend_frames(pose::frame(&hist, k), pose::frame(&orig, k), g, &mut expect);
            let got = pose::frame(&new, k);
            let err = got
                .iter()
                .zip(&expect)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f32::max);
            assert!(err < 1e-6, "frame {k}: {err}");
        }
        assert_eq!(&new[h * POSE_DIM..], &orig[h * POSE_DIM..]);
        // h = 0 is a no-op.
        let before = new.clone();
        blend_overlap(&[], &mut new, 0);
        assert_eq!(new, before);
    }

    /// Old and new differ by a half-turn whose angle crosses pi inside the overlap.
    fn crossing_overlap(h: usize) -> (Vec<f32>, Vec<f32>) {
        let mut hist = vec![0.0; h * POSE_DIM];
        let mut new = vec![0.0; h * POSE_DIM];
        let n = Vec3::new(0.36, 0.48, 0.8);
        for k in 0..h {
            let r_old = aa_to_mat(Vec3::new(0.02 * k as f32, 0.1, -0.2));
            let angle = PI - 0.03 + 0.06 * k as f32 / (h - 1) as f32;
            let r_new = aa_to_mat(n * angle) * r_old;
            for j in 0..NUM_ROTATIONS {
                pose::set_joint_aa(pose::frame_mut(&mut hist, k), j, mat_to_aa(r_old));
                pose::set_joint_aa(pose::frame_mut(&mut new, k), j, mat_to_aa(r_new));
            }
        }
        (hist, new)
    }

    /// Largest geodesic step of rotation `j` between consecutive frames.
    fn max_step(clip: &[f32], j: usize) -> f32 {
        (1..pose::num_frames(clip))
            .map(|k| {
                let a = aa_to_mat(pose::joint_aa(pose::frame(clip, k - 1), j));
                let b = aa_to_mat(pose::joint_aa(pose::frame(clip, k), j));
                mat_angle_between(a, b)
            })
            .fold(0.0, f32::max)
    }

    #[test]
    fn overlap_stays_continuous_when_the_difference_crosses_a_half_turn() {
        let h = 9;
        let (hist, mut new) = crossing_overlap(h);
        let orig_new = new.clone();
        blend_overlap(&hist, &mut new, h);
        // Each step turns by about pi / (h + 1) ~ 0.31 rad; a branch flip would jump ~pi/2.
        for j in 0..NUM_ROTATIONS {
            assert!(max_step(&new, j) < 0.45, "joint {j}: {}", max_step(&new, j));
        }
        // Blending each frame on its own principal branch does jump: the tracking matters.
        let mut independent = orig_new.clone();
        for k in 0..h {
            let mut out = [0.0; POSE_DIM];
            let g = overlap_gamma(k + 1, h);
            blend_frames(
                pose::frame(&hist, k),
                pose::frame(&orig_new, k),
                g,
                &mut out,
            );
            pose::frame_mut(&mut independent, k).copy_from_slice(&out);
        }
        assert!(
            max_step(&independent, 0) > 1.0,
            "{}",
            max_step(&independent, 0)
        );
        for x in &new {
            assert!(x.is_finite());
        }
    }

    #[test]
    fn log_branch_choice_keeps_principal_far_from_pi() {
        let v = Vec3::new(0.5, 0.0, 0.0);
        assert_eq!(choose_log_branch(v, Vec3::new(-0.4, 0.0, 0.0)), v);
        let near = Vec3::new(PI - 0.01, 0.0, 0.0);
        let alt = choose_log_branch(near, Vec3::new(-(PI - 0.01), 0.0, 0.0));
        assert!((alt - Vec3::new(-(PI + 0.01), 0.0, 0.0)).length() < 1e-5);
        assert_eq!(choose_log_branch(Vec3::ZERO, Vec3::X), Vec3::ZERO);
    }

    #[test]
    #[should_panic(expected = "history tail")]
    fn overlap_with_short_history_panics() {
        blend_overlap(&[0.0; POSE_DIM], &mut [0.0; 2 * POSE_DIM], 2);
    }
}
