//! The six reward terms as losses on point trajectories, with their analytic gradients.
//!
//! Every function here reads frame-major point trajectories (`frames * per_frame` points),
//! returns the loss (accumulated in `f64`), and, when `scale != 0`, ADDS `scale * dloss/dpoint`
//! into `d` (same layout). Nothing allocates. Where a norm is differentiated, the direction is
//! taken as zero when the squared norm is below [`NORM_EPS2`] (the loss is then flat or at a
//! hinge's inactive side, so no NaN and no spurious push).

use glam::{Vec2, Vec3};

/// Squared norms below this are treated as zero-length (no direction, zero gradient).
pub const NORM_EPS2: f32 = 1e-20;

/// `v / |v|`, or zero for a (near) zero-length vector.
#[inline]
pub(crate) fn safe_dir3(v: Vec3) -> Vec3 {
    let l2 = v.length_squared();
    if l2 > NORM_EPS2 && l2.is_finite() {
        v / l2.sqrt()
    } else {
        Vec3::ZERO
    }
}

/// `v / |v|`, or zero for a (near) zero-length vector.
#[inline]
fn safe_dir2(v: Vec2) -> Vec2 {
    let l2 = v.length_squared();
    if l2 > NORM_EPS2 && l2.is_finite() {
        v / l2.sqrt()
    } else {
        Vec2::ZERO
    }
}

/// `sign(x)` with `sign(0) = 0` (the subgradient of `|x|` picked at 0).
#[inline]
fn sign0(x: f32) -> f32 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// History consistency: `1/(H n) sum_{f<H} sum_i |x[f,i] - hist[f,i]|^2`, `n` points per
/// frame, `H = min(hist frames, clip frames)` (squared Euclidean distance per joint, mean
/// over the `H n` joints).
pub(crate) fn history_mse(
    x: &[Vec3],
    hist: &[Vec3],
    per_frame: usize,
    scale: f32,
    d: &mut [Vec3],
) -> f64 {
    let n = hist.len().min(x.len()) / per_frame * per_frame;
    if n == 0 {
        return 0.0;
    }
    let inv = 1.0 / n as f64;
    let mut sum = 0.0f64;
    let gscale = scale * 2.0 * inv as f32;
    for i in 0..n {
        let e = x[i] - hist[i];
        sum += e.length_squared() as f64;
        if scale != 0.0 {
            d[i] += gscale * e;
        }
    }
    sum * inv
}

/// Smoothness: `sum_{f=1}^{S-2} sum_i ReLU(|a[f,i]| - eps)` with the central second
/// difference `a[f] = (x[f+1] - 2 x[f] + x[f-1]) fps^2` (m/s^2).
pub(crate) fn accel_hinge(
    x: &[Vec3],
    per_frame: usize,
    fps: f32,
    eps: f32,
    scale: f32,
    d: &mut [Vec3],
) -> f64 {
    let frames = x.len() / per_frame;
    let f2 = fps * fps;
    let mut sum = 0.0f64;
    for f in 1..frames.saturating_sub(1) {
        for i in 0..per_frame {
            let (m, c, p) = (
                (f - 1) * per_frame + i,
                f * per_frame + i,
                (f + 1) * per_frame + i,
            );
            let a = (x[p] - 2.0 * x[c] + x[m]) * f2;
            let an = a.length();
            if an > eps {
                sum += (an - eps) as f64;
                if scale != 0.0 {
                    let g = scale * f2 * safe_dir3(a);
                    d[p] += g;
                    d[c] -= 2.0 * g;
                    d[m] += g;
                }
            }
        }
    }
    sum
}

/// Foot contact with the floor: `sum_{f in frames} ReLU(min_i |z[f,i] - floor| - eps)`.
/// Plain min; its subgradient goes to the arg-min point only.
pub(crate) fn floor_contact(
    x: &[Vec3],
    per_frame: usize,
    frames: core::ops::Range<usize>,
    floor: f32,
    eps: f32,
    scale: f32,
    d: &mut [Vec3],
) -> f64 {
    if per_frame == 0 {
        return 0.0;
    }
    let mut sum = 0.0f64;
    for f in frames {
        let pts = &x[f * per_frame..(f + 1) * per_frame];
        let (mut best, mut arg) = (f32::INFINITY, 0usize);
        for (i, p) in pts.iter().enumerate() {
            let h = (p.z - floor).abs();
            if h < best {
                best = h;
                arg = i;
            }
        }
        if best > eps && best.is_finite() {
            sum += (best - eps) as f64;
            if scale != 0.0 {
                d[f * per_frame + arg].z += scale * sign0(pts[arg].z - floor);
            }
        }
    }
    sum
}

/// Contact with the scene: `sum_{f in frames} ReLU(min_i |sdf[f,i]| - eps)` from precomputed
/// distances `sd` and gradients `sg` (same layout as the points). Plain min, subgradient to
/// the arg-min point: `sign(sdf) grad sdf`.
pub(crate) fn sdf_contact(
    sd: &[f32],
    sg: &[Vec3],
    per_frame: usize,
    frames: core::ops::Range<usize>,
    eps: f32,
    scale: f32,
    d: &mut [Vec3],
) -> f64 {
    if per_frame == 0 {
        return 0.0;
    }
    let mut sum = 0.0f64;
    for f in frames {
        let base = f * per_frame;
        let (mut best, mut arg) = (f32::INFINITY, 0usize);
        for (i, v) in sd[base..base + per_frame].iter().enumerate() {
            let h = v.abs();
            if h < best {
                best = h;
                arg = i;
            }
        }
        if best > eps && best.is_finite() {
            sum += (best - eps) as f64;
            if scale != 0.0 {
                d[base + arg] += scale * sign0(sd[base + arg]) * sg[base + arg];
            }
        }
    }
    sum
}

/// Non-penetration: `sum_{f,i} ReLU(-e[f,i] - margin)` with `e = min(sdf, z - floor)` (the
/// floor is an obstacle whether or not the field models it). The gradient follows the active
/// branch of the min.
pub(crate) fn penetration(
    x: &[Vec3],
    sd: &[f32],
    sg: &[Vec3],
    floor: f32,
    margin: f32,
    scale: f32,
    d: &mut [Vec3],
) -> f64 {
    let mut sum = 0.0f64;
    for i in 0..x.len() {
        let hz = x[i].z - floor;
        let (e, ge) = if sd[i] <= hz {
            (sd[i], sg[i])
        } else {
            (hz, Vec3::Z)
        };
        let v = -e - margin;
        if v > 0.0 && v.is_finite() {
            sum += v as f64;
            if scale != 0.0 {
                d[i] -= scale * ge;
            }
        }
    }
    sum
}

/// Non-skating: `sum_{f=0}^{S-2} ReLU(min_i |v[f,i]| - eps)` with the forward difference
/// `v[f] = (x[f+1] - x[f]) fps` (m/s). Plain min over the contact points, subgradient to the
/// slowest point.
pub(crate) fn skating(
    x: &[Vec3],
    per_frame: usize,
    fps: f32,
    eps: f32,
    scale: f32,
    d: &mut [Vec3],
) -> f64 {
    if per_frame == 0 {
        return 0.0;
    }
    let frames = x.len() / per_frame;
    let mut sum = 0.0f64;
    for f in 0..frames.saturating_sub(1) {
        let (b0, b1) = (f * per_frame, (f + 1) * per_frame);
        let (mut best, mut arg) = (f32::INFINITY, 0usize);
        for i in 0..per_frame {
            let s2 = (x[b1 + i] - x[b0 + i]).length_squared();
            if s2 < best {
                best = s2;
                arg = i;
            }
        }
        let v = (x[b1 + arg] - x[b0 + arg]) * fps;
        let speed = v.length();
        if speed > eps && speed.is_finite() {
            sum += (speed - eps) as f64;
            if scale != 0.0 {
                let g = scale * fps * safe_dir3(v);
                d[b1 + arg] += g;
                d[b0 + arg] -= g;
            }
        }
    }
    sum
}

/// Locomotion goal: `|x[i].xy - target|` (`i`: the pelvis at the goal frame).
pub(crate) fn goal_xy(x: &[Vec3], i: usize, target: Vec2, scale: f32, d: &mut [Vec3]) -> f64 {
    let e = x[i].truncate() - target;
    if scale != 0.0 {
        d[i] += (scale * safe_dir2(e)).extend(0.0);
    }
    (e.length() as f64).min(f32::MAX as f64)
}

/// Joint indices an interaction goal reads in each frame.
#[derive(Clone, Copy, Debug)]
pub(crate) struct FacingJoints {
    pub pelvis: usize,
    pub left_hip: usize,
    pub right_hip: usize,
    pub spine: usize,
}

/// Sit/lie goal over the given frames: mean of `|pelvis - target|` plus, with `facing`,
/// `facing_weight` times the mean of `1 - <f/|f|, facing/|facing|>` (none for a zero
/// `facing`), where the body's forward
/// direction is `f = (spine - pelvis) x (right_hip - left_hip)` (+y in the rest pose).
#[allow(clippy::too_many_arguments)]
pub(crate) fn goal_interaction(
    x: &[Vec3],
    per_frame: usize,
    frames: core::ops::Range<usize>,
    j: FacingJoints,
    target: Vec3,
    facing: Option<Vec3>,
    facing_weight: f32,
    scale: f32,
    d: &mut [Vec3],
) -> f64 {
    let count = frames.len();
    if count == 0 {
        return 0.0;
    }
    let inv = 1.0 / count as f32;
    let want = facing.map(safe_dir3).filter(|w| *w != Vec3::ZERO);
    let mut sum = 0.0f64;
    for f in frames {
        let b = f * per_frame;
        let e = x[b + j.pelvis] - target;
        sum += (e.length() as f64).min(f32::MAX as f64) * inv as f64;
        if scale != 0.0 {
            d[b + j.pelvis] += scale * inv * safe_dir3(e);
        }
        if let Some(w) = want {
            let up = x[b + j.spine] - x[b + j.pelvis];
            let hip = x[b + j.right_hip] - x[b + j.left_hip];
            let fwd = up.cross(hip);
            let n2 = fwd.length_squared();
            let (cosv, g_fwd) = if n2 > NORM_EPS2 && n2.is_finite() {
                let n = n2.sqrt();
                let u = fwd / n;
                let c = u.dot(w);
                // d(1 - u.w)/d fwd = -(w - u (u.w)) / |fwd|
                (c, -(w - u * c) / n)
            } else {
                (0.0, Vec3::ZERO)
            };
            sum += (facing_weight * (1.0 - cosv) * inv) as f64;
            if scale != 0.0 {
                let g = scale * facing_weight * inv * g_fwd;
                // fwd = up x hip: d/d up = hip x g, d/d hip = g x up.
                let g_up = hip.cross(g);
                let g_hip = g.cross(up);
                d[b + j.spine] += g_up;
                d[b + j.pelvis] -= g_up;
                d[b + j.right_hip] += g_hip;
                d[b + j.left_hip] -= g_hip;
            }
        }
    }
    sum
}
