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
        let (best, arg) = argmin_abs(&sd[base..base + per_frame]);
        if best > eps && best.is_finite() {
            sum += (best - eps) as f64;
            if scale != 0.0 {
                d[base + arg] += scale * sign0(sd[base + arg]) * sg[base + arg];
            }
        }
    }
    sum
}

/// `(min_i |v_i|, first arg-min)`; `(inf, 0)` when no value is below infinity (NaN never wins).
#[inline]
fn argmin_abs(v: &[f32]) -> (f32, usize) {
    let (mut best, mut arg) = (f32::INFINITY, 0usize);
    for (i, x) in v.iter().enumerate() {
        let h = x.abs();
        if h < best {
            best = h;
            arg = i;
        }
    }
    (best, arg)
}

/// One point's gradient at one frame: what the sparse terms send back (the minima put their
/// subgradient on one point per frame, so a dense per-point buffer would be almost all zero).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct PointGrad {
    /// Frame of the clip.
    pub frame: u32,
    /// Point index in its set.
    pub point: u32,
    /// d(loss)/d(point position), weighted.
    pub d: Vec3,
}

/// [`sdf_contact`] with the gradient as sparse [`PointGrad`]s: `sd`, `sg` hold only the
/// frames `frames` (`frames.len() * per_frame` values, from `frames.start`).
pub(crate) fn sdf_contact_sparse(
    sd: &[f32],
    sg: &[Vec3],
    per_frame: usize,
    frames: core::ops::Range<usize>,
    eps: f32,
    scale: f32,
    out: &mut Vec<PointGrad>,
) -> f64 {
    if per_frame == 0 {
        return 0.0;
    }
    let mut sum = 0.0f64;
    for (l, f) in frames.enumerate() {
        let base = l * per_frame;
        let (best, arg) = argmin_abs(&sd[base..base + per_frame]);
        if best > eps && best.is_finite() {
            sum += (best - eps) as f64;
            if scale != 0.0 {
                out.push(PointGrad {
                    frame: f as u32,
                    point: arg as u32,
                    d: scale * sign0(sd[base + arg]) * sg[base + arg],
                });
            }
        }
    }
    sum
}

/// Per-frame running minima over the points of a contact set, folded one point at a time
/// from its trajectory (SIMD over frames). Visiting the points in set order with a strict
/// `<` keeps the first minimal point, exactly as [`floor_contact`] and [`skating`] pick it;
/// the arg-min stays 0 where nothing is below infinity, as there.
#[derive(Clone, Debug, Default)]
pub(crate) struct FrameMinima {
    /// Per frame: `min_i |z - floor|` and its arg-min.
    h: Vec<f32>,
    h_arg: Vec<u32>,
    /// Per frame pair `(f, f + 1)`: `min_i |x[f+1] - x[f]|^2` and its arg-min.
    s2: Vec<f32>,
    s_arg: Vec<u32>,
}

impl FrameMinima {
    /// Minima with room for `frames` frames.
    pub fn with_capacity(frames: usize) -> Self {
        Self {
            h: Vec::with_capacity(frames),
            h_arg: Vec::with_capacity(frames),
            s2: Vec::with_capacity(frames),
            s_arg: Vec::with_capacity(frames),
        }
    }

    /// Empties the minima for a clip of `frames` frames.
    pub fn reset(&mut self, frames: usize) {
        let steps = frames.saturating_sub(1);
        for (v, n) in [(&mut self.h, frames), (&mut self.s2, steps)] {
            v.clear();
            v.resize(n, f32::INFINITY);
        }
        for (v, n) in [(&mut self.h_arg, frames), (&mut self.s_arg, steps)] {
            v.clear();
            v.resize(n, 0);
        }
    }

    /// Addresses of the buffers (tests check that nothing reallocates).
    #[cfg(test)]
    pub fn buffer_ptrs(&self) -> [usize; 4] {
        [
            self.h.as_ptr() as usize,
            self.h_arg.as_ptr() as usize,
            self.s2.as_ptr() as usize,
            self.s_arg.as_ptr() as usize,
        ]
    }

    /// Folds point `point`'s heights `z` (one per frame, from frame `start`) into the
    /// floor-contact minima.
    #[inline]
    pub fn fold_height(&mut self, point: u32, z: &[f32], floor: f32, start: usize) {
        let n = z.len();
        let (h, arg) = (
            &mut self.h[start..start + n],
            &mut self.h_arg[start..start + n],
        );
        for f in 0..n {
            let a = (z[f] - floor).abs();
            let t = a < h[f];
            h[f] = if t { a } else { h[f] };
            arg[f] = if t { point } else { arg[f] };
        }
    }

    /// Folds point `point`'s trajectory (one position per frame, from frame `start`) into
    /// the skating minima of the frame pairs it covers.
    #[inline]
    pub fn fold_step(&mut self, point: u32, x: &[f32], y: &[f32], z: &[f32], start: usize) {
        let n = x.len().saturating_sub(1);
        let (x, y, z) = (&x[..n + 1], &y[..n + 1], &z[..n + 1]);
        let (s2, arg) = (
            &mut self.s2[start..start + n],
            &mut self.s_arg[start..start + n],
        );
        for f in 0..n {
            let (dx, dy, dz) = (x[f + 1] - x[f], y[f + 1] - y[f], z[f + 1] - z[f]);
            let d2 = dx * dx + dy * dy + dz * dz;
            let t = d2 < s2[f];
            s2[f] = if t { d2 } else { s2[f] };
            arg[f] = if t { point } else { arg[f] };
        }
    }

    /// [`floor_contact`] over all frames from the folded minima, the gradient as sparse
    /// [`PointGrad`]s; `z_of(point, frame)` gives a point's height (recomputed for the
    /// arg-min only).
    pub fn floor_contact(
        &self,
        z_of: impl Fn(u32, usize) -> f32,
        floor: f32,
        eps: f32,
        scale: f32,
        out: &mut Vec<PointGrad>,
    ) -> f64 {
        let mut sum = 0.0f64;
        for (f, &best) in self.h.iter().enumerate() {
            if best > eps && best.is_finite() {
                sum += (best - eps) as f64;
                if scale != 0.0 {
                    let point = self.h_arg[f];
                    out.push(PointGrad {
                        frame: f as u32,
                        point,
                        d: Vec3::new(0.0, 0.0, scale * sign0(z_of(point, f) - floor)),
                    });
                }
            }
        }
        sum
    }

    /// [`skating`] from the folded minima, the gradient as sparse [`PointGrad`]s;
    /// `step_of(point, f)` gives a point's `x[f+1] - x[f]` (recomputed for the arg-min only).
    pub fn skating(
        &self,
        step_of: impl Fn(u32, usize) -> Vec3,
        fps: f32,
        eps: f32,
        scale: f32,
        out: &mut Vec<PointGrad>,
    ) -> f64 {
        let mut sum = 0.0f64;
        for (f, &point) in self.s_arg.iter().enumerate() {
            let v = step_of(point, f) * fps;
            let speed = v.length();
            if speed > eps && speed.is_finite() {
                sum += (speed - eps) as f64;
                if scale != 0.0 {
                    let g = scale * fps * safe_dir3(v);
                    out.push(PointGrad {
                        frame: f as u32 + 1,
                        point,
                        d: g,
                    });
                    out.push(PointGrad {
                        frame: f as u32,
                        point,
                        d: -g,
                    });
                }
            }
        }
        sum
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Trajectories with ties (repeated points), a NaN point and an overflowing one.
    fn trajectories(frames: usize, points: usize) -> Vec<Vec3> {
        let mut x = vec![Vec3::ZERO; frames * points];
        for f in 0..frames {
            for i in 0..points {
                let t = f as f32 * 0.1;
                let j = (i % 5) as f32;
                x[f * points + i] = Vec3::new(
                    (t * (1.0 + j)).sin() * 0.1,
                    t * 0.5 * j,
                    0.02 * j - 0.01 + 0.005 * (t * 3.0 + j).cos(),
                );
            }
            x[f * points + 3] = Vec3::NAN;
            if f % 4 == 2 {
                x[f * points + 6] = Vec3::splat(3e38);
            }
        }
        x
    }

    #[test]
    fn folded_minima_give_the_dense_contact_and_skating_losses_and_gradients() {
        let (frames, points) = (9, 12);
        let x = trajectories(frames, points);
        let (mut fc_seen, mut sk_seen) = (false, false);
        for (floor, eps_c, eps_v) in [(0.0, 0.01, 0.5), (0.03, 0.0, 0.0), (-0.2, 0.001, 0.05)] {
            let mut m = FrameMinima::with_capacity(frames);
            m.reset(frames);
            for i in 0..points {
                let c =
                    |k: usize| -> Vec<f32> { (0..frames).map(|f| x[f * points + i][k]).collect() };
                let (px, py, pz) = (c(0), c(1), c(2));
                m.fold_height(i as u32, &pz, floor, 0);
                m.fold_step(i as u32, &px, &py, &pz, 0);
            }
            let pos = |i: u32, f: usize| x[f * points + i as usize];
            let mut sparse = Vec::new();
            let fc = m.floor_contact(|i, f| pos(i, f).z, floor, eps_c, 0.7, &mut sparse);
            let sk = m.skating(
                |i, f| pos(i, f + 1) - pos(i, f),
                40.0,
                eps_v,
                0.3,
                &mut sparse,
            );
            let mut dense = vec![Vec3::ZERO; x.len()];
            let fc_d = floor_contact(&x, points, 0..frames, floor, eps_c, 0.7, &mut dense);
            let sk_d = skating(&x, points, 40.0, eps_v, 0.3, &mut dense);
            assert_eq!((fc, sk), (fc_d, sk_d));
            fc_seen |= fc > 0.0;
            sk_seen |= sk > 0.0;
            let mut from_sparse = vec![Vec3::ZERO; x.len()];
            for g in &sparse {
                from_sparse[g.frame as usize * points + g.point as usize] += g.d;
            }
            assert_eq!(from_sparse, dense);
        }
        assert!(fc_seen && sk_seen, "a term was never active");
    }

    #[test]
    fn sparse_seat_contact_matches_the_dense_one_on_its_frames() {
        let (frames, points) = (7, 5);
        let sd: Vec<f32> = (0..frames * points)
            .map(|k| ((k * 37) % 11) as f32 * 0.01 - 0.03)
            .collect();
        let sg: Vec<Vec3> = (0..frames * points)
            .map(|k| Vec3::new(k as f32, 1.0, -2.0))
            .collect();
        let mut dense = vec![Vec3::ZERO; sd.len()];
        let want = sdf_contact(&sd, &sg, points, 3..7, 0.0, 2.0, &mut dense);
        let mut sparse = Vec::new();
        let r = 3 * points..7 * points;
        let got = sdf_contact_sparse(&sd[r.clone()], &sg[r], points, 3..7, 0.0, 2.0, &mut sparse);
        assert_eq!(got, want);
        let mut from_sparse = vec![Vec3::ZERO; sd.len()];
        for g in &sparse {
            from_sparse[g.frame as usize * points + g.point as usize] += g.d;
        }
        assert_eq!(from_sparse, dense);
    }
}
