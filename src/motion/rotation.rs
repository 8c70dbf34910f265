//! Rotations: axis-angle, matrices, quaternions, log/exp maps, slerp and powers.
//!
//! Axis-angle vectors `v = theta * n` (radians). All conversions are `f32`, branch-free of
//! NaN for every finite input, and accurate near angle 0 (Taylor expansions) and near pi:
//! matrices are read with Shepperd's method, which near pi takes the axis from the symmetric
//! part `(R + R^T) / 2 = cos(theta) I + (1 - cos(theta)) n n^T` (its largest diagonal entry)
//! and the angle's sine from the antisymmetric part, so the angle stays accurate there.
//!
//! Returned axis-angles are principal: angle in `[0, pi]`. At exactly pi the two vectors
//! `+-pi n` are the same rotation; the one returned is the one whose component of largest
//! magnitude is positive. Just past pi (from rounding) the result is `(2 pi - theta)` about
//! `-n`, which is the same rotation, so the map is continuous as a map of rotations.

use glam::{Mat3, Quat, Vec3};

/// Below this angle the trigonometric ratios use Taylor series (error < 1e-15).
const TAYLOR_ANGLE: f32 = 1e-2;

/// The skew-symmetric matrix `[v]x` with `[v]x w = v x w`.
#[inline]
pub fn skew(v: Vec3) -> Mat3 {
    Mat3::from_cols(
        Vec3::new(0.0, v.z, -v.y),
        Vec3::new(-v.z, 0.0, v.x),
        Vec3::new(v.y, -v.x, 0.0),
    )
}

/// Axis-angle to rotation matrix (Rodrigues' formula), the exponential map of SO(3).
#[inline]
pub fn aa_to_mat(v: Vec3) -> Mat3 {
    let t2 = v.length_squared();
    let t = t2.sqrt();
    // a = sin(t)/t, b = (1 - cos t)/t^2 = (sin(t/2)/(t/2))^2 / 2 (no cancellation).
    let (a, b) = if t < TAYLOR_ANGLE {
        (
            1.0 - t2 / 6.0 + t2 * t2 / 120.0,
            0.5 - t2 / 24.0 + t2 * t2 / 720.0,
        )
    } else {
        let h = 0.5 * t;
        let sh = h.sin() / h;
        (t.sin() / t, 0.5 * sh * sh)
    };
    // R = I + a [v]x + b [v]x^2, with [v]x^2 = v v^T - t^2 I.
    let c = 1.0 - b * t2;
    let bv = v * b;
    let av = v * a;
    Mat3::from_cols(
        Vec3::new(c + bv.x * v.x, bv.y * v.x + av.z, bv.z * v.x - av.y),
        Vec3::new(bv.x * v.y - av.z, c + bv.y * v.y, bv.z * v.y + av.x),
        Vec3::new(bv.x * v.z + av.y, bv.y * v.z - av.x, c + bv.z * v.z),
    )
}

/// Rotation matrix to principal axis-angle (angle in `[0, pi]`), the logarithm of SO(3).
///
/// The input should be a rotation; small deviations from orthonormality are tolerated.
#[inline]
pub fn mat_to_aa(m: Mat3) -> Vec3 {
    quat_to_aa(mat_to_quat(m))
}

/// The exponential map of SO(3): same as [`aa_to_mat`].
#[inline]
pub fn exp_map(v: Vec3) -> Mat3 {
    aa_to_mat(v)
}

/// The (principal) logarithm of SO(3): same as [`mat_to_aa`].
#[inline]
pub fn log_map(m: Mat3) -> Vec3 {
    mat_to_aa(m)
}

/// Axis-angle to unit quaternion (`w < 0` when the angle exceeds pi).
#[inline]
pub fn aa_to_quat(v: Vec3) -> Quat {
    let t2 = v.length_squared();
    let t = t2.sqrt();
    // k = sin(t/2)/t, w = cos(t/2).
    let (k, w) = if t < TAYLOR_ANGLE {
        (
            0.5 - t2 / 48.0 + t2 * t2 / 3840.0,
            1.0 - t2 / 8.0 + t2 * t2 / 384.0,
        )
    } else {
        let h = 0.5 * t;
        (h.sin() / t, h.cos())
    };
    Quat::from_xyzw(v.x * k, v.y * k, v.z * k, w)
}

/// Quaternion (any nonzero scale, either sign) to principal axis-angle (angle in `[0, pi]`).
///
/// The zero quaternion gives the zero vector.
#[inline]
pub fn quat_to_aa(q: Quat) -> Vec3 {
    let q = if q.w < 0.0 { -q } else { q };
    let v = q.xyz();
    let s = v.length();
    if s == 0.0 {
        return Vec3::ZERO;
    }
    let w = q.w;
    // angle = 2 atan2(s, w); factor = angle / s. Taylor when s << w.
    let f = if s < 1e-4 * w {
        let r = s / w;
        2.0 / w * (1.0 - r * r / 3.0)
    } else {
        2.0 * s.atan2(w) / s
    };
    v * f
}

/// Quaternion (any nonzero scale) to rotation matrix.
#[inline]
pub fn quat_to_mat(q: Quat) -> Mat3 {
    Mat3::from_quat(q.normalize())
}

/// Rotation matrix to unit quaternion with `w >= 0` (Shepperd's method).
///
/// At exactly `w = 0` (angle pi) the sign makes the largest of `|x|, |y|, |z|` positive.
#[inline]
pub fn mat_to_quat(m: Mat3) -> Quat {
    let (m00, m10, m20) = (m.x_axis.x, m.x_axis.y, m.x_axis.z);
    let (m01, m11, m21) = (m.y_axis.x, m.y_axis.y, m.y_axis.z);
    let (m02, m12, m22) = (m.z_axis.x, m.z_axis.y, m.z_axis.z);
    // 4w^2, 4x^2, 4y^2, 4z^2; divide by the largest for accuracy.
    let w4 = 1.0 + m00 + m11 + m22;
    let x4 = 1.0 + m00 - m11 - m22;
    let y4 = 1.0 - m00 + m11 - m22;
    let z4 = 1.0 - m00 - m11 + m22;
    let q = if w4 >= x4 && w4 >= y4 && w4 >= z4 {
        let s = 2.0 * w4.sqrt();
        Quat::from_xyzw((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    } else if x4 >= y4 && x4 >= z4 {
        let s = 2.0 * x4.sqrt();
        Quat::from_xyzw(0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    } else if y4 >= z4 {
        let s = 2.0 * y4.sqrt();
        Quat::from_xyzw((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    } else {
        let s = 2.0 * z4.sqrt();
        Quat::from_xyzw((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)
    };
    let q = if q.w < 0.0 { -q } else { q };
    q.normalize()
}

/// The principal axis-angle (angle in `[0, pi]`) of the same rotation as `v`.
#[inline]
pub fn principal_aa(v: Vec3) -> Vec3 {
    quat_to_aa(aa_to_quat(v))
}

/// Rotation angle in `[0, pi]` of a unit quaternion.
#[inline]
pub fn quat_angle(q: Quat) -> f32 {
    2.0 * q.xyz().length().atan2(q.w.abs())
}

/// Geodesic distance (radians, `[0, pi]`) between two rotation matrices.
#[inline]
pub fn mat_angle_between(a: Mat3, b: Mat3) -> f32 {
    quat_angle(mat_to_quat(a.transpose() * b))
}

/// Geodesic distance (radians, `[0, pi]`) between two unit quaternions.
#[inline]
pub fn quat_angle_between(a: Quat, b: Quat) -> f32 {
    quat_angle(a.conjugate() * b)
}

/// `exp(gamma log q)` for a unit quaternion, on the principal branch (angle `<= pi`).
#[inline]
pub fn quat_power(q: Quat, gamma: f32) -> Quat {
    aa_to_quat(gamma * quat_to_aa(q))
}

/// `R^gamma = exp(gamma log R)` on the principal branch of the logarithm.
///
/// Near an angle of pi the axis sign follows [`mat_to_aa`]'s rule, so the result is always a
/// valid rotation of angle `gamma * theta` (no NaN); at exactly pi either way round is a
/// geodesic and the documented one is taken.
#[inline]
pub fn rotation_power(m: Mat3, gamma: f32) -> Mat3 {
    aa_to_mat(gamma * mat_to_aa(m))
}

/// Spherical interpolation of unit quaternions along the shortest arc; exact at `t` = 0 and 1.
///
/// Computed as `q0 exp(t log(q0^-1 q1))`, which stays accurate for nearly equal inputs and
/// for rotations pi apart (where either arc is shortest; the principal log picks one).
/// At `t = 1` the result is `q1` or `-q1` (the same rotation), continuous in `t`.
#[inline]
pub fn slerp(q0: Quat, q1: Quat, t: f32) -> Quat {
    let q1 = if q0.dot(q1) < 0.0 { -q1 } else { q1 };
    if t == 0.0 {
        return q0;
    }
    if t == 1.0 {
        return q1;
    }
    let d = quat_to_aa(q0.conjugate() * q1);
    q0 * aa_to_quat(d * t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::test_util::{Rng, mat_diff, orthonormality_error};
    use core::f32::consts::PI;

    const ANGLES: [f32; 9] = [0.0, 1e-7, 1e-4, 0.5, 1.0, 2.5, PI - 1e-4, PI - 1e-6, PI];

    /// Largest acceptable round-trip error of an axis-angle of this angle.
    fn tol(theta: f32) -> f32 {
        // Relative accuracy near 0; absolute ~ a few ulps of pi elsewhere.
        4e-7 * theta.max(1e-30) + if theta > 1e-3 { 1e-6 } else { 0.0 }
    }

    /// Round-trip check allowing `v' = -v (2 pi - theta)/theta` only within 2e-6 of pi.
    fn check_aa_round_trip(v: Vec3, back: Vec3, what: &str) {
        let theta = v.length();
        let err = (back - v).length();
        if theta > PI - 2e-6 {
            let err_flip = (back + v).length();
            assert!(
                err.min(err_flip) <= tol(theta),
                "{what}: theta {theta} v {v:?} back {back:?} err {err} flip {err_flip}"
            );
        } else {
            assert!(
                err <= tol(theta),
                "{what}: theta {theta} v {v:?} back {back:?} err {err}"
            );
        }
        assert!(
            back.length() <= PI + 1e-6,
            "{what}: not principal: {back:?}"
        );
    }

    #[test]
    fn aa_to_mat_to_aa_round_trips_at_small_and_near_pi_angles() {
        let mut rng = Rng::new(1);
        for &theta in &ANGLES {
            for _ in 0..300 {
                let v = rng.unit_vec3() * theta;
                let m = aa_to_mat(v);
                assert!(orthonormality_error(m) < 2e-6, "theta {theta}: {m:?}");
                assert!((m.determinant() - 1.0).abs() < 1e-6);
                check_aa_round_trip(v, mat_to_aa(m), "mat");
            }
        }
    }

    #[test]
    fn aa_to_quat_to_aa_round_trips_at_small_and_near_pi_angles() {
        let mut rng = Rng::new(2);
        for &theta in &ANGLES {
            for _ in 0..300 {
                let v = rng.unit_vec3() * theta;
                let q = aa_to_quat(v);
                assert!((q.length() - 1.0).abs() < 1e-6);
                check_aa_round_trip(v, quat_to_aa(q), "quat");
            }
        }
    }

    #[test]
    fn mat_to_aa_to_mat_reproduces_random_rotations() {
        let mut rng = Rng::new(3);
        for i in 0..2000 {
            // Half uniform angles, half within 1e-3 of pi.
            let theta = if i % 2 == 0 {
                rng.range(0.0, PI)
            } else {
                PI - rng.range(0.0, 1e-3)
            };
            let m = aa_to_mat(rng.unit_vec3() * theta);
            let back = aa_to_mat(mat_to_aa(m));
            assert!(
                mat_diff(m, back) < 2e-6,
                "theta {theta}: {}",
                mat_diff(m, back)
            );
            let q = mat_to_quat(m);
            assert!(q.w >= 0.0);
            assert!(mat_diff(quat_to_mat(q), m) < 2e-6);
        }
    }

    #[test]
    fn rodrigues_matches_glam_and_the_quaternion_route() {
        let mut rng = Rng::new(4);
        for _ in 0..1000 {
            let n = rng.unit_vec3();
            let theta = rng.range(1e-3, 2.0 * PI);
            let m = aa_to_mat(n * theta);
            assert!(mat_diff(m, Mat3::from_axis_angle(n, theta)) < 1e-6);
            assert!(mat_diff(m, quat_to_mat(aa_to_quat(n * theta))) < 1e-6);
        }
    }

    #[test]
    fn taylor_branches_are_continuous_at_the_switch_angle() {
        let n = Vec3::new(0.48, -0.6, 0.64);
        let lo = aa_to_mat(n * (TAYLOR_ANGLE * (1.0 - 1e-6)));
        let hi = aa_to_mat(n * (TAYLOR_ANGLE * (1.0 + 1e-6)));
        assert!(mat_diff(lo, hi) < 1e-7);
        let (ql, qh) = (
            aa_to_quat(n * TAYLOR_ANGLE * 0.999_999),
            aa_to_quat(n * TAYLOR_ANGLE),
        );
        assert!((ql - qh).length() < 1e-7);
        // The small-angle matrix equals I + [v]x to first order.
        let v = n * 1e-7;
        assert!(mat_diff(aa_to_mat(v), Mat3::IDENTITY + skew(v)) < 1e-12);
    }

    #[test]
    fn exactly_pi_picks_the_axis_with_positive_largest_component() {
        // Exactly representable half-turns: diag matrices and a 45-degree axis.
        let cases = [
            (Mat3::from_diagonal(Vec3::new(1.0, -1.0, -1.0)), Vec3::X),
            (Mat3::from_diagonal(Vec3::new(-1.0, 1.0, -1.0)), Vec3::Y),
            (Mat3::from_diagonal(Vec3::new(-1.0, -1.0, 1.0)), Vec3::Z),
            // Half-turn about (-1, 1, 0)/sqrt 2: R = 2 n n^T - I.
            (
                Mat3::from_cols(
                    Vec3::new(0.0, -1.0, 0.0),
                    Vec3::new(-1.0, 0.0, 0.0),
                    Vec3::new(0.0, 0.0, -1.0),
                ),
                Vec3::new(1.0, -1.0, 0.0).normalize(),
            ),
        ];
        for (m, axis) in cases {
            let v = mat_to_aa(m);
            assert!((v.length() - PI).abs() < 1e-6, "{v:?}");
            assert!((v.normalize() - axis).length() < 1e-6, "{v:?} vs {axis:?}");
            assert!(mat_diff(aa_to_mat(v), m) < 1e-6);
        }
    }

    #[test]
    fn crossing_pi_flips_to_the_opposite_axis_continuously() {
        let n = Vec3::new(0.36, 0.48, 0.8);
        let below = mat_to_aa(aa_to_mat(n * (PI - 1e-3)));
        let above = mat_to_aa(aa_to_mat(n * (PI + 1e-3)));
        assert!((below - n * (PI - 1e-3)).length() < 1e-5);
        assert!((above + n * (PI - 1e-3)).length() < 1e-5, "{above:?}");
    }

    #[test]
    fn log_and_exp_are_inverse() {
        let mut rng = Rng::new(5);
        for _ in 0..1000 {
            let v = rng.aa(PI - 1e-3);
            assert!((log_map(exp_map(v)) - v).length() < 2e-6);
            let m = exp_map(rng.aa(PI));
            assert!(mat_diff(exp_map(log_map(m)), m) < 2e-6);
        }
    }

    #[test]
    fn zero_and_unnormalised_quaternions_do_not_produce_nan() {
        assert_eq!(quat_to_aa(Quat::from_xyzw(0.0, 0.0, 0.0, 0.0)), Vec3::ZERO);
        let v = Vec3::new(0.3, -0.2, 0.9);
        let q = aa_to_quat(v);
        assert!((quat_to_aa(q * 3.0) - v).length() < 1e-6);
        assert!((quat_to_aa(-q) - v).length() < 1e-6);
        assert!(mat_diff(quat_to_mat(q * 0.5), aa_to_mat(v)) < 1e-6);
    }

    #[test]
    fn principal_aa_wraps_angles_above_pi() {
        let n = Vec3::new(0.0, 0.6, 0.8);
        assert!((principal_aa(n * (1.5 * PI)) + n * (0.5 * PI)).length() < 1e-6);
        assert!((principal_aa(n * (2.0 * PI))).length() < 1e-6);
        assert!((principal_aa(n * 0.7) - n * 0.7).length() < 1e-7);
    }

    #[test]
    fn rotation_power_scales_the_angle_and_stays_a_rotation_near_pi() {
        let mut rng = Rng::new(6);
        for i in 0..500 {
            let theta = if i % 2 == 0 {
                rng.range(0.0, PI)
            } else {
                PI - rng.range(0.0, 1e-5)
            };
            let m = aa_to_mat(rng.unit_vec3() * theta);
            assert!(mat_diff(rotation_power(m, 0.0), Mat3::IDENTITY) < 1e-7);
            assert!(mat_diff(rotation_power(m, 1.0), m) < 2e-6);
            let half = rotation_power(m, 0.5);
            assert!(mat_diff(half * half, m) < 4e-6);
            for g in [0.1f32, 0.37, 0.8] {
                let p = rotation_power(m, g);
                assert!(orthonormality_error(p) < 1e-6);
                assert!((mat_angle_between(Mat3::IDENTITY, p) - g * theta).abs() < 2e-5);
            }
        }
        // Exactly pi: the documented half-turn axis, then a quarter-turn about it.
        let p = rotation_power(Mat3::from_diagonal(Vec3::new(-1.0, 1.0, -1.0)), 0.5);
        assert!(mat_diff(p, Mat3::from_rotation_y(PI / 2.0)) < 1e-6);
        let qp = quat_power(Quat::from_xyzw(0.0, 1.0, 0.0, 0.0), 0.5);
        assert!(quat_angle_between(qp, Quat::from_rotation_y(PI / 2.0)) < 1e-6);
        // f32 PI exceeds pi, so this half-turn is just past pi: the short way is about -y.
        let qp = quat_power(Quat::from_rotation_y(PI), 0.5);
        assert!(quat_angle_between(qp, Quat::from_rotation_y(-PI / 2.0)) < 1e-6);
    }

    #[test]
    fn slerp_is_exact_at_endpoints_shortest_and_uniform() {
        let mut rng = Rng::new(7);
        for _ in 0..500 {
            let q0 = aa_to_quat(rng.aa(PI));
            let q1 = aa_to_quat(rng.aa(PI));
            assert_eq!(slerp(q0, q1, 0.0), q0);
            let end = slerp(q0, q1, 1.0);
            assert!(end == q1 || end == -q1);
            let total = quat_angle_between(q0, q1);
            for t in [0.25f32, 0.5, 0.9] {
                let q = slerp(q0, q1, t);
                // Same result when q1 is given with the other sign: shortest arc either way.
                assert!(quat_angle_between(q, slerp(q0, -q1, t)) < 1e-5);
                assert!((quat_angle_between(q0, q) - t * total).abs() < 2e-5);
                assert!((quat_angle_between(q, q1) - (1.0 - t) * total).abs() < 2e-5);
                assert!(quat_angle_between(q, q0.slerp(q1, t)) < 1e-3);
            }
        }
    }

    #[test]
    fn slerp_of_nearly_equal_quaternions_is_accurate() {
        let q0 = aa_to_quat(Vec3::new(0.3, 0.2, -0.1));
        let q1 = q0 * aa_to_quat(Vec3::new(0.0, 0.0, 2e-6));
        let q = slerp(q0, q1, 0.5);
        let expect = q0 * aa_to_quat(Vec3::new(0.0, 0.0, 1e-6));
        assert!((q - expect).length() < 2e-7);
        assert!(!q.is_nan());
    }
}
