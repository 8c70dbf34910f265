//! Forward kinematics of whole clips and its exact vector-Jacobian product (VJP).
//!
//! For a clip of `S` frames of 69-D poses (root orientation, 21 joint rotations, all
//! axis-angle, then root translation), each frame computes
//!
//! ```text
//! R_j = exp([a_j]x)                      local rotation (Rodrigues)
//! G_0 = R_0,           p_0 = rest_0 + trans
//! G_j = G_par R_j,     p_j = p_par + G_par (rest_j - rest_par)
//! x   = sum_k w_k (G_k (v_rest - rest_k) + p_k)    any skinned point (marker, vertex)
//! ```
//!
//! The VJP runs the chain rule backwards in two phases: skinned-point gradients are
//! accumulated into per-joint gradients of the global position and rotation
//! ([`FkGrad`]), then [`ForwardKinematics::backprop`] walks the tree from the leaves to the root
//! and differentiates Rodrigues' formula analytically. Nothing allocates once the state and
//! gradient buffers have the capacity for the clip.
//!
//! For speed: the forward pass also keeps the transforms frame-minor, so
//! [`ForwardKinematics::skin_point_frames`] skins one point over many frames with SIMD across
//! frames (same products and sums as the per-frame [`ForwardKinematics::skin_frame`], so the
//! same bits); it keeps the Rodrigues coefficients for the VJP; Rodrigues' formula is written
//! as `(1 - B |a|^2) I + A [a]x + B a a^T` and its VJP in closed form (no 3x3 products), and
//! sparse point gradients go in one at a time with [`FkGrad::add_point`].

use glam::{Mat3, Mat3A, Vec3, Vec3A};

use super::model::{BodyModel, MAX_INFLUENCES};
use super::skeleton::{NUM_JOINTS, PARENTS};

pub use crate::motion::pose::POSE_DIM;
/// Offset of the root translation in a frame.
pub const TRANS_OFFSET: usize = crate::motion::pose::TRANS.start;
/// Components per joint and frame in [`FkState`]'s frame-minor layout (`G` then `p`).
const COLS: usize = 12;

/// A point rigidly attached to the skeleton by linear blend skinning.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SkinnedPoint {
    /// Influencing joints.
    pub joints: [u8; MAX_INFLUENCES],
    /// Weights (sum 1; unused slots 0).
    pub weights: [f32; MAX_INFLUENCES],
    /// Rest-pose offset of the point from each influencing joint.
    pub offsets: [Vec3; MAX_INFLUENCES],
}

/// A set of skinned points (the markers, the whole mesh, the foot soles...).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointSet {
    /// The points.
    pub points: Vec<SkinnedPoint>,
}

impl PointSet {
    /// Skinned points for the given body vertices.
    ///
    /// # Panics
    /// If an index is out of range of the body's vertices.
    pub fn from_vertices(body: &BodyModel, indices: impl IntoIterator<Item = u32>) -> Self {
        let points = indices
            .into_iter()
            .map(|v| {
                let v = v as usize;
                let s = body.skin[v];
                let mut offsets = [Vec3::ZERO; MAX_INFLUENCES];
                for (o, &j) in offsets.iter_mut().zip(&s.joints) {
                    *o = body.vertices[v] - body.rest_joints[j as usize];
                }
                SkinnedPoint {
                    joints: s.joints,
                    weights: s.weights,
                    offsets,
                }
            })
            .collect();
        Self { points }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// Per-clip forward state kept for the VJP: local and global rotations, joint positions.
#[derive(Clone, Debug, Default)]
pub struct FkState {
    frames: usize,
    /// Local rotations, `frames * 22`.
    local: Vec<Mat3>,
    /// Global rotations, `frames * 22`.
    global: Vec<Mat3>,
    /// Global joint positions, `frames * 22`.
    pos: Vec<Vec3>,
    /// The axis-angle inputs, `frames * 22` (for the Rodrigues derivative).
    aa: Vec<Vec3>,
    /// Their Rodrigues coefficients `(A, B, C1, C2)`, kept for the VJP.
    coef: Vec<[f32; 4]>,
    /// The same transforms frame-minor for SIMD over frames: `cols[(j * 12 + c) * frames + f]`,
    /// `c` = the 9 entries of `G_j` (column-major) then the 3 of `p_j`.
    cols: Vec<f32>,
}

impl FkState {
    /// State with room for `frames` frames (no allocation later for clips up to that size).
    pub fn with_capacity(frames: usize) -> Self {
        let n = frames * NUM_JOINTS;
        Self {
            frames: 0,
            local: Vec::with_capacity(n),
            global: Vec::with_capacity(n),
            pos: Vec::with_capacity(n),
            aa: Vec::with_capacity(n),
            coef: Vec::with_capacity(n),
            cols: Vec::with_capacity(n * COLS),
        }
    }

    /// Frames of the last forward pass.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Global joint positions of the last forward pass (`frames * 22`).
    pub fn joints(&self) -> &[Vec3] {
        &self.pos
    }

    /// Global joint rotations of the last forward pass (`frames * 22`).
    pub fn global_rotations(&self) -> &[Mat3] {
        &self.global
    }

    /// Local joint rotations of the last forward pass (`frames * 22`).
    pub fn local_rotations(&self) -> &[Mat3] {
        &self.local
    }
}

/// Gradient of a loss with respect to the global joint positions and rotations of a clip.
#[derive(Clone, Debug, Default)]
pub struct FkGrad {
    pos: Vec<Vec3>,
    /// Rotation gradients (SIMD form: the backward sweep multiplies them).
    rot: Vec<Mat3A>,
}

impl FkGrad {
    /// Buffers for `frames` frames.
    pub fn with_capacity(frames: usize) -> Self {
        let n = frames * NUM_JOINTS;
        Self {
            pos: Vec::with_capacity(n),
            rot: Vec::with_capacity(n),
        }
    }

    /// Zeroes the gradient for a clip of `frames` frames.
    pub fn reset(&mut self, frames: usize) {
        let n = frames * NUM_JOINTS;
        self.pos.clear();
        self.pos.resize(n, Vec3::ZERO);
        self.rot.clear();
        self.rot.resize(n, Mat3A::ZERO);
    }

    /// Adds `d_joints` (`frames * 22`) to the joint-position gradient.
    ///
    /// # Panics
    /// If the length does not match the reset size.
    pub fn add_joint_grads(&mut self, d_joints: &[Vec3]) {
        assert_eq!(d_joints.len(), self.pos.len(), "joint gradient length");
        for (g, d) in self.pos.iter_mut().zip(d_joints) {
            *g += *d;
        }
    }

    /// Adds the gradient `d` of one skinned point at `frame` (what
    /// [`ForwardKinematics::accumulate_points`] does per point, for sparse gradients).
    ///
    /// # Panics
    /// If `frame` is outside the reset size.
    #[inline]
    pub fn add_point(&mut self, frame: usize, point: &SkinnedPoint, d: Vec3) {
        let b = frame * NUM_JOINTS;
        assert!(b < self.pos.len(), "frame outside the reset size");
        for k in 0..MAX_INFLUENCES {
            let w = point.weights[k];
            if w != 0.0 {
                let j = b + point.joints[k] as usize;
                let wd = w * d;
                self.pos[j] += wd;
                self.rot[j] += outer_a(wd, point.offsets[k]);
            }
        }
    }
}

/// Forward kinematics for one body: precomputed bone offsets and the marker set.
#[derive(Clone, Debug)]
pub struct ForwardKinematics {
    rest: [Vec3; NUM_JOINTS],
    bone: [Vec3; NUM_JOINTS],
    /// The 67 markers as skinned points.
    pub markers: PointSet,
}

impl ForwardKinematics {
    /// Prepares FK for `body`.
    pub fn new(body: &BodyModel) -> Self {
        let rest = body.rest_joints;
        let mut bone = [Vec3::ZERO; NUM_JOINTS];
        for j in 1..NUM_JOINTS {
            bone[j] = rest[j] - rest[PARENTS[j] as usize];
        }
        let markers = PointSet::from_vertices(body, body.markers.iter().copied());
        Self {
            rest,
            bone,
            markers,
        }
    }

    /// Rest-pose joint centres.
    pub fn rest_joints(&self) -> &[Vec3; NUM_JOINTS] {
        &self.rest
    }

    /// Runs FK over a clip (`poses.len() = S * 69`) into `state`.
    ///
    /// # Panics
    /// If `poses.len()` is not a multiple of 69.
    pub fn forward(&self, poses: &[f32], state: &mut FkState) {
        assert_eq!(poses.len() % POSE_DIM, 0, "poses must be S x 69");
        let frames = poses.len() / POSE_DIM;
        let n = frames * NUM_JOINTS;
        state.frames = frames;
        state.local.resize(n, Mat3::IDENTITY);
        state.global.resize(n, Mat3::IDENTITY);
        state.pos.resize(n, Vec3::ZERO);
        state.aa.resize(n, Vec3::ZERO);
        state.coef.resize(n, [0.0; 4]);
        for f in 0..frames {
            let pose = &poses[f * POSE_DIM..(f + 1) * POSE_DIM];
            let base = f * NUM_JOINTS;
            for j in 0..NUM_JOINTS {
                let a = Vec3::new(pose[3 * j], pose[3 * j + 1], pose[3 * j + 2]);
                let t2 = a.length_squared();
                let c = rodrigues_coeffs(t2);
                let r = rodrigues_with(a, t2, c.0, c.1);
                state.aa[base + j] = a;
                state.coef[base + j] = [c.0, c.1, c.2, c.3];
                state.local[base + j] = r;
                if j == 0 {
                    let t = Vec3::new(
                        pose[TRANS_OFFSET],
                        pose[TRANS_OFFSET + 1],
                        pose[TRANS_OFFSET + 2],
                    );
                    state.global[base] = r;
                    state.pos[base] = self.rest[0] + t;
                } else {
                    let p = base + PARENTS[j] as usize;
                    let gp = Mat3A::from(state.global[p]);
                    state.global[base + j] = Mat3::from(gp * Mat3A::from(r));
                    state.pos[base + j] = state.pos[p] + Vec3::from(gp * Vec3A::from(self.bone[j]));
                }
            }
        }
        state.cols.resize(n * COLS, 0.0);
        if frames > 0 {
            let (global, pos) = (&state.global, &state.pos);
            for (j, c) in state.cols.chunks_exact_mut(COLS * frames).enumerate() {
                for (k, col) in c.chunks_exact_mut(frames).enumerate() {
                    let (g, p) = (global[j..].iter(), pos[j..].iter());
                    let g = g.step_by(NUM_JOINTS);
                    let p = p.step_by(NUM_JOINTS);
                    if k < 9 {
                        for (o, m) in col.iter_mut().zip(g) {
                            *o = m.col(k / 3)[k % 3];
                        }
                    } else {
                        for (o, v) in col.iter_mut().zip(p) {
                            *o = v[k - 9];
                        }
                    }
                }
            }
        }
    }

    /// Positions of a skinned point set over a range of frames (`out.len() = frames.len() *
    /// set.len()`, frame-major, local to the range), computed point by point with
    /// [`ForwardKinematics::skin_point_frames`] (SIMD over frames) through the caller's
    /// coordinate buffers `tmp` (resized to `frames.len()`; no allocation within capacity).
    /// Bit for bit as [`ForwardKinematics::skin_frame`].
    ///
    /// # Panics
    /// If `out` has the wrong length or the range is outside the last forward pass.
    pub fn skin_points_by_point(
        &self,
        state: &FkState,
        set: &PointSet,
        frames: core::ops::Range<usize>,
        out: &mut [Vec3],
        tmp: &mut [Vec<f32>; 3],
    ) {
        let (len, np) = (frames.len(), set.points.len());
        assert_eq!(out.len(), len * np, "output length");
        let [x, y, z] = tmp;
        for v in [&mut *x, &mut *y, &mut *z] {
            v.clear();
            v.resize(len, 0.0);
        }
        for (i, sp) in set.points.iter().enumerate() {
            self.skin_point_frames(state, sp, frames.clone(), x, y, z);
            for (l, o) in out[i..].iter_mut().step_by(np).take(len).enumerate() {
                *o = Vec3::new(x[l], y[l], z[l]);
            }
        }
    }

    /// One point's position at one frame of the last forward pass (bit for bit as
    /// [`ForwardKinematics::skin_frame`] and [`ForwardKinematics::skin_point_frames`]).
    ///
    /// # Panics
    /// If the frame is out of range.
    #[inline]
    pub fn skin_point_at(&self, state: &FkState, point: &SkinnedPoint, frame: usize) -> Vec3 {
        let (mut x, mut y, mut z) = ([0.0f32], [0.0f32], [0.0f32]);
        self.skin_point_frames(state, point, frame..frame + 1, &mut x, &mut y, &mut z);
        Vec3::new(x[0], y[0], z[0])
    }

    /// One point's positions over a range of frames of the last forward pass, as three
    /// coordinate slices (`x.len() = y.len() = z.len() = frames.len()`): SIMD over frames.
    ///
    /// The same products and sums, in the same order, as [`ForwardKinematics::skin_frame`],
    /// so the positions are bit for bit the same.
    ///
    /// # Panics
    /// If a slice has the wrong length or the range is outside the last forward pass.
    pub fn skin_point_frames(
        &self,
        state: &FkState,
        point: &SkinnedPoint,
        frames: core::ops::Range<usize>,
        x: &mut [f32],
        y: &mut [f32],
        z: &mut [f32],
    ) {
        let len = frames.len();
        assert!(frames.end <= state.frames, "frames out of range");
        assert!(
            x.len() == len && y.len() == len && z.len() == len,
            "output length"
        );
        let n = state.frames;
        let mut first = true;
        for k in 0..MAX_INFLUENCES {
            let w = point.weights[k];
            if w == 0.0 {
                continue;
            }
            let o = point.offsets[k];
            let base = point.joints[k] as usize * COLS * n;
            let col = |c: usize| {
                let s = base + c * n + frames.start;
                &state.cols[s..s + len]
            };
            let (g0, g1, g2, g3, g4, g5) = (col(0), col(1), col(2), col(3), col(4), col(5));
            let (g6, g7, g8, p0, p1, p2) = (col(6), col(7), col(8), col(9), col(10), col(11));
            // The first influence starts the sum (`0 + w v`, as skin_frame's zero start: the
            // same bits, the sign of a zero included) without reading the outputs.
            let (xs, ys, zs) = (&mut x[..len], &mut y[..len], &mut z[..len]);
            if first {
                for f in 0..len {
                    let vx = g0[f] * o.x + g3[f] * o.y + g6[f] * o.z + p0[f];
                    let vy = g1[f] * o.x + g4[f] * o.y + g7[f] * o.z + p1[f];
                    let vz = g2[f] * o.x + g5[f] * o.y + g8[f] * o.z + p2[f];
                    xs[f] = 0.0 + w * vx;
                    ys[f] = 0.0 + w * vy;
                    zs[f] = 0.0 + w * vz;
                }
            } else {
                for f in 0..len {
                    let vx = g0[f] * o.x + g3[f] * o.y + g6[f] * o.z + p0[f];
                    let vy = g1[f] * o.x + g4[f] * o.y + g7[f] * o.z + p1[f];
                    let vz = g2[f] * o.x + g5[f] * o.y + g8[f] * o.z + p2[f];
                    xs[f] += w * vx;
                    ys[f] += w * vy;
                    zs[f] += w * vz;
                }
            }
            first = false;
        }
        if first {
            // No influence: the point stays at the origin, as in skin_frame.
            x.fill(0.0);
            y.fill(0.0);
            z.fill(0.0);
        }
    }

    /// Positions of a skinned point set at every frame of the last forward pass
    /// (`out.len() = frames * set.len()`, frame-major).
    ///
    /// # Panics
    /// If `out` has the wrong length.
    pub fn skin_points(&self, state: &FkState, set: &PointSet, out: &mut [Vec3]) {
        let np = set.points.len();
        assert_eq!(out.len(), state.frames * np, "output length");
        for f in 0..state.frames {
            self.skin_frame(state, f, set, &mut out[f * np..(f + 1) * np]);
        }
    }

    /// Positions of a skinned point set at one frame of the last forward pass.
    ///
    /// # Panics
    /// If `out.len() != set.len()` or the frame is out of range.
    pub fn skin_frame(&self, state: &FkState, frame: usize, set: &PointSet, out: &mut [Vec3]) {
        assert_eq!(out.len(), set.points.len(), "output length");
        assert!(frame < state.frames, "frame out of range");
        // The frame's joint transforms in SIMD form once, then per point the blend in
        // Vec3A (same products and sums as `w * (G offset + p)`, in the same order).
        let mut g = [Mat3A::IDENTITY; NUM_JOINTS];
        let mut p = [Vec3A::ZERO; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            g[j] = Mat3A::from(state.global[frame * NUM_JOINTS + j]);
            p[j] = Vec3A::from(state.pos[frame * NUM_JOINTS + j]);
        }
        for (o, sp) in out.iter_mut().zip(&set.points) {
            let mut x = Vec3A::ZERO;
            for k in 0..MAX_INFLUENCES {
                let w = sp.weights[k];
                if w != 0.0 {
                    let j = sp.joints[k] as usize;
                    x += w * (g[j] * Vec3A::from(sp.offsets[k]) + p[j]);
                }
            }
            *o = Vec3::from(x);
        }
    }

    /// Accumulates the gradient of skinned points (`d_points.len() = frames * set.len()`)
    /// into the per-joint global gradients.
    ///
    /// # Panics
    /// If the lengths do not match the state or `grad` was not reset for this clip.
    pub fn accumulate_points(
        &self,
        state: &FkState,
        set: &PointSet,
        d_points: &[Vec3],
        grad: &mut FkGrad,
    ) {
        let np = set.points.len();
        assert_eq!(d_points.len(), state.frames * np, "point gradient length");
        assert_eq!(
            grad.pos.len(),
            state.frames * NUM_JOINTS,
            "grad not reset for this clip"
        );
        for f in 0..state.frames {
            let gp = &mut grad.pos[f * NUM_JOINTS..(f + 1) * NUM_JOINTS];
            let gr = &mut grad.rot[f * NUM_JOINTS..(f + 1) * NUM_JOINTS];
            for (d, sp) in d_points[f * np..(f + 1) * np].iter().zip(&set.points) {
                if *d == Vec3::ZERO {
                    continue;
                }
                for k in 0..MAX_INFLUENCES {
                    let w = sp.weights[k];
                    if w != 0.0 {
                        let j = sp.joints[k] as usize;
                        let wd = w * *d;
                        gp[j] += wd;
                        gr[j] += outer_a(wd, sp.offsets[k]);
                    }
                }
            }
        }
    }

    /// Chains the per-joint global gradients back to the 69-D poses
    /// (`d_pose.len() = frames * 69`, overwritten). Consumes `grad` (its values are
    /// changed by the backward sweep).
    ///
    /// # Panics
    /// If the lengths do not match the last forward pass.
    pub fn backprop(&self, state: &FkState, grad: &mut FkGrad, d_pose: &mut [f32]) {
        let frames = state.frames;
        assert_eq!(d_pose.len(), frames * POSE_DIM, "pose gradient length");
        assert_eq!(
            grad.pos.len(),
            frames * NUM_JOINTS,
            "grad not reset for this clip"
        );
        for f in 0..frames {
            let base = f * NUM_JOINTS;
            let out = &mut d_pose[f * POSE_DIM..(f + 1) * POSE_DIM];
            for j in (1..NUM_JOINTS).rev() {
                let p = base + PARENTS[j] as usize;
                let gpos = grad.pos[base + j];
                let grot = grad.rot[base + j];
                let gparent = Mat3A::from(state.global[p]);
                let local = Mat3A::from(state.local[base + j]);
                // p_j = p_par + G_par bone_j ; G_j = G_par R_j
                grad.pos[p] += gpos;
                let g_par_rot = outer_a(gpos, self.bone[j]) + grot * local.transpose();
                grad.rot[p] += g_par_rot;
                let g_local = Mat3::from(gparent.transpose() * grot);
                let da = rodrigues_vjp_with(state.aa[base + j], state.coef[base + j], g_local);
                out[3 * j..3 * j + 3].copy_from_slice(&da.to_array());
            }
            let da =
                rodrigues_vjp_with(state.aa[base], state.coef[base], Mat3::from(grad.rot[base]));
            out[0..3].copy_from_slice(&da.to_array());
            let gt = grad.pos[base];
            out[TRANS_OFFSET..TRANS_OFFSET + 3].copy_from_slice(&gt.to_array());
        }
    }

    /// VJP of joints and markers: given d(loss)/d(joints) (`frames * 22`) and
    /// d(loss)/d(markers) (`frames * 67`), writes d(loss)/d(pose) (`frames * 69`).
    ///
    /// # Panics
    /// If the lengths do not match the last forward pass.
    pub fn vjp(
        &self,
        state: &FkState,
        d_joints: &[Vec3],
        d_markers: &[Vec3],
        grad: &mut FkGrad,
        d_pose: &mut [f32],
    ) {
        grad.reset(state.frames);
        grad.add_joint_grads(d_joints);
        self.accumulate_points(state, &self.markers, d_markers, grad);
        self.backprop(state, grad, d_pose);
    }
}

/// `a b^T` in SIMD form.
#[inline]
fn outer_a(a: Vec3, b: Vec3) -> Mat3A {
    let a = Vec3A::from(a);
    Mat3A::from_cols(a * b.x, a * b.y, a * b.z)
}

/// `vee(M - M^T)`: the vector `w` with `<M, [e_i]x> = w_i`.
#[inline]
fn skew_part(m: Mat3) -> Vec3 {
    Vec3::new(
        m.y_axis.z - m.z_axis.y,
        m.z_axis.x - m.x_axis.z,
        m.x_axis.y - m.y_axis.x,
    )
}

/// Rodrigues coefficients `(A, B, C1, C2)` of `R = I + A K + B K^2` with
/// `A = sin t / t`, `B = (1 - cos t) / t^2`, `C1 = A'(t) / t`, `C2 = B'(t) / t`;
/// Taylor series below 0.3 rad, where the closed forms cancel.
#[inline]
fn rodrigues_coeffs(theta2: f32) -> (f32, f32, f32, f32) {
    if theta2 < 0.09 {
        let t2 = theta2;
        let t4 = t2 * t2;
        (
            1.0 - t2 / 6.0 + t4 / 120.0,
            0.5 - t2 / 24.0 + t4 / 720.0,
            -1.0 / 3.0 + t2 / 30.0 - t4 / 840.0,
            -1.0 / 12.0 + t2 / 180.0 - t4 / 6720.0,
        )
    } else {
        let t = theta2.sqrt();
        let (s, c) = t.sin_cos();
        let a = s / t;
        let b = (1.0 - c) / theta2;
        let c1 = (t * c - s) / (theta2 * t);
        let c2 = (t * s - 2.0 * (1.0 - c)) / (theta2 * theta2);
        (a, b, c1, c2)
    }
}

/// Axis-angle to rotation matrix (Rodrigues), stable at 0.
#[inline]
pub fn rodrigues(a: Vec3) -> Mat3 {
    let t2 = a.length_squared();
    let (ca, cb, _, _) = rodrigues_coeffs(t2);
    rodrigues_with(a, t2, ca, cb)
}

/// `R = I + A K + B K^2` written out with `K^2 = a a^T - |a|^2 I` (no matrix products):
/// `R = (1 - B |a|^2) I + A [a]x + B a a^T`.
#[inline]
fn rodrigues_with(a: Vec3, theta2: f32, ca: f32, cb: f32) -> Mat3 {
    let d = 1.0 - cb * theta2;
    let b = cb * a;
    let s = ca * a;
    Mat3::from_cols(
        Vec3::new(d + b.x * a.x, b.y * a.x + s.z, b.z * a.x - s.y),
        Vec3::new(b.x * a.y - s.z, d + b.y * a.y, b.z * a.y + s.x),
        Vec3::new(b.x * a.z + s.y, b.y * a.z - s.x, d + b.z * a.z),
    )
}

/// Gradient with respect to the axis-angle `a` of `<g, R(a)>` for a matrix gradient `g`.
///
/// Uses `dR/da_i = A E_i + B (E_i K + K E_i) + a_i (C1 K + C2 K^2)`, `E_i = [e_i]x`.
#[inline]
pub fn rodrigues_vjp(a: Vec3, g: Mat3) -> Vec3 {
    let c = rodrigues_coeffs(a.length_squared());
    rodrigues_vjp_with(a, [c.0, c.1, c.2, c.3], g)
}

/// [`rodrigues_vjp`] with the coefficients `(A, B, C1, C2)` of the forward pass, the matrix
/// products written out: with `w = vee(g - g^T)` and `S = g + g^T`,
/// `<g, E_i> = w_i`, `vee(gK - (gK)^T + Kg - (Kg)^T) = (tr S) a - S a`,
/// `<g, K> = a.w`, `<g, K^2> = a^T g a - |a|^2 tr g`.
#[inline]
fn rodrigues_vjp_with(a: Vec3, c: [f32; 4], g: Mat3) -> Vec3 {
    let [ca, cb, c1, c2] = c;
    let w = skew_part(g);
    let tr = g.x_axis.x + g.y_axis.y + g.z_axis.z;
    let ga = g * a;
    let gta = Vec3::new(g.x_axis.dot(a), g.y_axis.dot(a), g.z_axis.dot(a));
    let sym = (2.0 * tr) * a - (ga + gta);
    let fk = a.dot(w);
    let fkk = a.dot(ga) - a.length_squared() * tr;
    ca * w - cb * sym + a * (c1 * fk + c2 * fkk)
}

#[cfg(test)]
mod tests {
    use super::super::model::{Skin, VertexSet};
    use super::super::skeleton::MIRROR;
    use super::*;

    /// Small deterministic RNG (xorshift64*), uniform in [-1, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f32 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let v = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 40;
            (v as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        }
        fn vec3(&mut self) -> Vec3 {
            Vec3::new(self.next(), self.next(), self.next())
        }
    }

    /// A synthetic body: plausible rest joints, random vertices skinned to random joints.
    fn synthetic_body(rng: &mut Rng, nverts: usize) -> BodyModel {
        let mut rest = [Vec3::ZERO; NUM_JOINTS];
        rest[0] = Vec3::new(0.0, 0.0, 0.95);
        for j in 1..NUM_JOINTS {
            let side = if MIRROR[j] > j {
                -1.0
            } else if MIRROR[j] < j {
                1.0
            } else {
                0.0
            };
            rest[j] = rest[PARENTS[j] as usize]
                + Vec3::new(0.08 * side, 0.0, if j % 3 == 0 { 0.12 } else { -0.2 })
                + 0.03 * rng.vec3();
        }
        let mut vertices = Vec::new();
        let mut skin = Vec::new();
        for i in 0..nverts {
            let j0 = i % NUM_JOINTS;
            let j1 = (i * 7 + 3) % NUM_JOINTS;
            vertices.push(rest[j0] + 0.1 * rng.vec3());
            let w = 0.5 + 0.4 * rng.next();
            skin.push(Skin {
                joints: [j0 as u8, j1 as u8, 0, 0],
                weights: [w, 1.0 - w, 0.0, 0.0],
            });
        }
        let mut markers = [0u32; crate::body::NUM_MARKERS];
        for (m, v) in markers.iter_mut().enumerate() {
            *v = ((m * 13) % nverts) as u32;
        }
        BodyModel {
            version: 0,
            rest_joints: rest,
            vertices,
            faces: Vec::new(),
            skin,
            marker_names: (0..crate::body::NUM_MARKERS)
                .map(|m| format!("m{m}"))
                .collect(),
            markers,
            vertex_sets: vec![VertexSet {
                name: "all".into(),
                vertices: vec![0, 1, 2],
            }],
        }
    }

    fn random_clip(rng: &mut Rng, frames: usize, scale: f32) -> Vec<f32> {
        (0..frames * POSE_DIM)
            .map(|i| {
                if i % POSE_DIM >= TRANS_OFFSET {
                    rng.next()
                } else {
                    scale * rng.next()
                }
            })
            .collect()
    }

    #[test]
    fn rest_pose_reproduces_rest_joints() {
        let mut rng = Rng(7);
        let body = synthetic_body(&mut rng, 100);
        let fk = ForwardKinematics::new(&body);
        let mut st = FkState::with_capacity(2);
        fk.forward(&[0.0; 2 * POSE_DIM], &mut st);
        for f in 0..2 {
            for j in 0..NUM_JOINTS {
                assert!((st.joints()[f * NUM_JOINTS + j] - body.rest_joints[j]).length() < 1e-6);
            }
        }
        let set = PointSet::from_vertices(&body, 0..100);
        let mut out = vec![Vec3::ZERO; 100];
        fk.skin_frame(&st, 1, &set, &mut out);
        for (o, v) in out.iter().zip(&body.vertices) {
            assert!((*o - *v).length() < 1e-6);
        }
    }

    #[test]
    fn rodrigues_is_a_rotation_and_matches_the_closed_form() {
        let mut rng = Rng(11);
        for scale in [1e-6f32, 1e-3, 0.2, 0.31, 1.0, 3.0] {
            for _ in 0..20 {
                let a = scale * rng.vec3();
                let r = rodrigues(a);
                assert!((r * r.transpose() - Mat3::IDENTITY).abs_diff_eq(Mat3::ZERO, 1e-5));
                assert!((r.determinant() - 1.0).abs() < 1e-5);
                // Rotates the axis onto itself, rotates a perpendicular vector by |a|.
                assert!((r * a - a).length() < 1e-5 * a.length().max(1e-3));
                let q = glam::Quat::from_scaled_axis(a);
                assert!(Mat3::from_quat(q).abs_diff_eq(r, 2e-6));
            }
        }
    }

    #[test]
    fn rodrigues_vjp_matches_finite_differences_near_zero_and_large_angles() {
        let mut rng = Rng(3);
        for scale in [0.0f32, 1e-4, 0.1, 0.29, 0.31, 1.5, 3.0] {
            for _ in 0..10 {
                let a = scale * rng.vec3();
                let g = Mat3::from_cols(rng.vec3(), rng.vec3(), rng.vec3());
                let an = rodrigues_vjp(a, g);
                for i in 0..3 {
                    let h = 1e-3f64;
                    let mut ap = a.as_dvec3();
                    let mut am = a.as_dvec3();
                    ap[i] += h;
                    am[i] -= h;
                    let f = |x: glam::DVec3| -> f64 {
                        let r = glam::DMat3::from_quat(glam::DQuat::from_scaled_axis(x));
                        let gd = g.as_dmat3();
                        gd.x_axis.dot(r.x_axis) + gd.y_axis.dot(r.y_axis) + gd.z_axis.dot(r.z_axis)
                    };
                    let fd = (f(ap) - f(am)) / (2.0 * h);
                    assert!(
                        (fd - an[i] as f64).abs() < 1e-4 * (1.0 + fd.abs()),
                        "scale {scale} dim {i}: fd {fd} analytic {}",
                        an[i]
                    );
                }
            }
        }
    }

    /// Independent float64 reference FK (quaternion-based rotations) of one clip:
    /// joints (`frames * 22`) then markers (`frames * 67`).
    fn reference_fk_f64(body: &BodyModel, poses: &[f64]) -> Vec<glam::DVec3> {
        use glam::{DMat3, DQuat, DVec3};
        let frames = poses.len() / POSE_DIM;
        let mut joints = Vec::new();
        let mut markers = Vec::new();
        for f in 0..frames {
            let p = &poses[f * POSE_DIM..(f + 1) * POSE_DIM];
            let mut g = [DMat3::IDENTITY; NUM_JOINTS];
            let mut x = [DVec3::ZERO; NUM_JOINTS];
            for j in 0..NUM_JOINTS {
                let r = DMat3::from_quat(DQuat::from_scaled_axis(DVec3::new(
                    p[3 * j],
                    p[3 * j + 1],
                    p[3 * j + 2],
                )));
                let rest = body.rest_joints[j].as_dvec3();
                if j == 0 {
                    g[0] = r;
                    x[0] = rest + DVec3::new(p[66], p[67], p[68]);
                } else {
                    let q = PARENTS[j] as usize;
                    g[j] = g[q] * r;
                    x[j] = x[q] + g[q] * (rest - body.rest_joints[q].as_dvec3());
                }
            }
            joints.extend_from_slice(&x);
            for &v in &body.markers {
                let s = body.skin[v as usize];
                let mut m = DVec3::ZERO;
                for k in 0..MAX_INFLUENCES {
                    let j = s.joints[k] as usize;
                    let off = (body.vertices[v as usize] - body.rest_joints[j]).as_dvec3();
                    m += s.weights[k] as f64 * (g[j] * off + x[j]);
                }
                markers.push(m);
            }
        }
        joints.extend(markers);
        joints
    }

    #[test]
    fn f32_forward_matches_float64_reference() {
        let mut rng = Rng(5);
        let body = synthetic_body(&mut rng, 150);
        let fk = ForwardKinematics::new(&body);
        let poses = random_clip(&mut rng, 4, 3.0);
        let mut st = FkState::with_capacity(4);
        fk.forward(&poses, &mut st);
        let mut m = vec![Vec3::ZERO; 4 * fk.markers.len()];
        fk.skin_points(&st, &fk.markers, &mut m);
        let pd: Vec<f64> = poses.iter().map(|&v| v as f64).collect();
        let r = reference_fk_f64(&body, &pd);
        for (a, b) in st.joints().iter().chain(&m).zip(&r) {
            assert!((a.as_dvec3() - *b).length() < 2e-5, "{a} vs {b}");
        }
    }

    /// Checks the analytic f32 VJP of `L = <wj, joints> + <wm, markers>` against central
    /// differences of the float64 reference (h = 1e-6: no f32 rounding noise) on every input
    /// dimension; returns the worst relative error.
    fn check_vjp_against_fd(body: &BodyModel, poses: &[f32], rng: &mut Rng) -> f64 {
        let fk = ForwardKinematics::new(body);
        let frames = poses.len() / POSE_DIM;
        let wj: Vec<Vec3> = (0..frames * NUM_JOINTS).map(|_| rng.vec3()).collect();
        let wm: Vec<Vec3> = (0..frames * fk.markers.len()).map(|_| rng.vec3()).collect();
        let mut st = FkState::with_capacity(frames);
        fk.forward(poses, &mut st);
        let mut grad = FkGrad::with_capacity(frames);
        let mut an = vec![0.0f32; poses.len()];
        fk.vjp(&st, &wj, &wm, &mut grad, &mut an);
        let w: Vec<glam::DVec3> = wj.iter().chain(&wm).map(|v| v.as_dvec3()).collect();
        let loss = |p: &[f64]| -> f64 {
            reference_fk_f64(body, p)
                .iter()
                .zip(&w)
                .map(|(a, b)| a.dot(*b))
                .sum()
        };
        let pd: Vec<f64> = poses.iter().map(|&v| v as f64).collect();
        let rms = (an.iter().map(|g| (*g as f64).powi(2)).sum::<f64>() / an.len() as f64).sqrt();
        let h = 1e-6;
        let mut worst = 0.0f64;
        for i in 0..pd.len() {
            let mut p = pd.clone();
            p[i] = pd[i] + h;
            let lp = loss(&p);
            p[i] = pd[i] - h;
            let lm = loss(&p);
            let fd = (lp - lm) / (2.0 * h);
            let rel = (fd - an[i] as f64).abs() / (an[i].abs() as f64).max(0.05 * rms);
            worst = worst.max(rel);
            assert!(
                rel < 1e-3,
                "dim {i}: fd {fd} analytic {} (rel {rel})",
                an[i]
            );
        }
        worst
    }

    #[test]
    fn vjp_matches_central_finite_differences_on_every_input_dimension() {
        let mut rng = Rng(42);
        let body = synthetic_body(&mut rng, 200);
        // Mix of tiny, moderate and large rotations (up to ~2.6 rad per axis).
        let mut poses = random_clip(&mut rng, 3, 1.5);
        for v in poses.iter_mut().step_by(7) {
            *v *= 1e-3;
        }
        let worst = check_vjp_against_fd(&body, &poses, &mut rng);
        eprintln!("worst relative error over {} dims: {worst:e}", poses.len());
    }

    #[test]
    fn rest_pose_of_the_shipped_body_reproduces_its_joint_centres_and_markers() {
        let body = BodyModel::embedded();
        let fk = ForwardKinematics::new(body);
        let mut st = FkState::with_capacity(1);
        fk.forward(&[0.0; POSE_DIM], &mut st);
        for j in 0..NUM_JOINTS {
            assert!(
                (st.joints()[j] - body.rest_joints[j]).length() < 1e-6,
                "joint {j}"
            );
        }
        let mut m = vec![Vec3::ZERO; fk.markers.len()];
        fk.skin_frame(&st, 0, &fk.markers, &mut m);
        for (k, (p, &v)) in m.iter().zip(&body.markers).enumerate() {
            assert!(
                (*p - body.vertices[v as usize]).length() < 1e-5,
                "marker {k}"
            );
        }
    }

    #[test]
    fn vjp_on_the_shipped_body_matches_finite_differences() {
        let mut rng = Rng(9);
        let poses = random_clip(&mut rng, 2, 1.0);
        check_vjp_against_fd(BodyModel::embedded(), &poses, &mut rng);
    }

    #[test]
    fn forward_and_vjp_do_not_reallocate_once_sized() {
        let body = BodyModel::embedded();
        let fk = ForwardKinematics::new(body);
        let frames = 160;
        let mut rng = Rng(1);
        let poses = random_clip(&mut rng, frames, 0.5);
        let mut st = FkState::with_capacity(frames);
        let mut grad = FkGrad::with_capacity(frames);
        let mut d = vec![0.0f32; poses.len()];
        let dj = vec![Vec3::ONE; frames * NUM_JOINTS];
        let dm = vec![Vec3::ONE; frames * fk.markers.len()];
        fk.forward(&poses, &mut st);
        fk.vjp(&st, &dj, &dm, &mut grad, &mut d);
        let ptrs = (
            st.pos.as_ptr(),
            st.global.as_ptr(),
            grad.pos.as_ptr(),
            grad.rot.as_ptr(),
        );
        for _ in 0..3 {
            fk.forward(&poses, &mut st);
            fk.vjp(&st, &dj, &dm, &mut grad, &mut d);
        }
        let after = (
            st.pos.as_ptr(),
            st.global.as_ptr(),
            grad.pos.as_ptr(),
            grad.rot.as_ptr(),
        );
        assert_eq!(ptrs, after);
        assert!(d.iter().all(|v| v.is_finite()));
    }
    #[test]
    fn canonicalised_clip_has_pelvis_at_origin_and_faces_plus_y_through_fk() {
        use crate::body::skeleton::joint;
        use crate::motion::canonical::canonicalize_clip;
        let body = BodyModel::embedded();
        let fk = ForwardKinematics::new(body);
        let mut rng = Rng(21);
        let frames = 5;
        let mut clip = random_clip(&mut rng, frames, 0.6);
        for f in 0..frames {
            // Arbitrary heading and position in a room.
            clip[f * POSE_DIM + 2] += 2.5;
            clip[f * POSE_DIM + TRANS_OFFSET] += 3.0;
        }
        let mut st = FkState::with_capacity(frames);
        fk.forward(&clip, &mut st);
        let before = st.joints().to_vec();
        let mut canon = clip.clone();
        let rigid = canonicalize_clip(&mut canon, &before[..NUM_JOINTS], body.rest_joints[0])
            .expect("hips not vertical");
        fk.forward(&canon, &mut st);
        let after = st.joints();
        assert!(after[joint::PELVIS].length() < 1e-5);
        let axis = after[joint::RIGHT_HIP] - after[joint::LEFT_HIP];
        assert!(axis.y.abs() < 1e-5 && axis.x > 0.0, "hip axis {axis}");
        // Every joint of every frame moved by the same rigid transform.
        for (a, b) in after.iter().zip(&before) {
            assert!((*a - rigid.apply_point(*b)).length() < 1e-4);
        }
        // And back.
        rigid.inverse().apply_clip(&mut canon, body.rest_joints[0]);
        fk.forward(&canon, &mut st);
        for (a, b) in st.joints().iter().zip(&before) {
            assert!((*a - *b).length() < 1e-4);
        }
    }

    #[test]
    fn per_point_skinning_over_frames_is_bit_for_bit_the_per_frame_skinning() {
        let mut rng = Rng(31);
        let body = BodyModel::embedded();
        let fk = ForwardKinematics::new(body);
        let frames = 13;
        let mut poses = random_clip(&mut rng, frames, 2.0);
        for v in poses.iter_mut().skip(TRANS_OFFSET).step_by(POSE_DIM) {
            *v *= 40.0;
        }
        let mut st = FkState::with_capacity(frames);
        fk.forward(&poses, &mut st);
        let set = PointSet::from_vertices(body, (0..body.vertices.len() as u32).step_by(37));
        let mut want = vec![Vec3::ZERO; frames * set.len()];
        fk.skin_points(&st, &set, &mut want);
        let mut tmp: [Vec<f32>; 3] = Default::default();
        let mut got = vec![Vec3::ZERO; frames * set.len()];
        fk.skin_points_by_point(&st, &set, 0..frames, &mut got, &mut tmp);
        assert_eq!(got, want);
        // A sub-range, and single points at single frames.
        let mut part = vec![Vec3::ZERO; 4 * set.len()];
        fk.skin_points_by_point(&st, &set, 5..9, &mut part, &mut tmp);
        assert_eq!(part[..], want[5 * set.len()..9 * set.len()]);
        for (i, sp) in set.points.iter().enumerate().step_by(11) {
            for f in 0..frames {
                assert_eq!(fk.skin_point_at(&st, sp, f), want[f * set.len() + i]);
            }
        }
    }

    #[test]
    fn sparse_point_gradients_accumulate_as_the_dense_ones() {
        let mut rng = Rng(32);
        let body = BodyModel::embedded();
        let fk = ForwardKinematics::new(body);
        let frames = 6;
        let poses = random_clip(&mut rng, frames, 1.0);
        let mut st = FkState::with_capacity(frames);
        fk.forward(&poses, &mut st);
        let set = PointSet::from_vertices(body, (0..body.vertices.len() as u32).step_by(101));
        let np = set.len();
        let mut dense = vec![Vec3::ZERO; frames * np];
        let mut sparse = FkGrad::with_capacity(frames);
        sparse.reset(frames);
        for k in 0..40 {
            let (f, i) = ((k * 7) % frames, (k * 13) % np);
            let d = rng.vec3();
            dense[f * np + i] += d;
            sparse.add_point(f, &set.points[i], d);
        }
        let mut g = FkGrad::with_capacity(frames);
        g.reset(frames);
        fk.accumulate_points(&st, &set, &dense, &mut g);
        let (mut a, mut b) = (vec![0.0; poses.len()], vec![0.0; poses.len()]);
        fk.backprop(&st, &mut g, &mut a);
        fk.backprop(&st, &mut sparse, &mut b);
        let scale = a.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() <= 1e-5 * scale, "{x} vs {y}");
        }
    }

    #[test]
    fn rodrigues_vjp_closed_form_matches_the_matrix_product_form() {
        let mut rng = Rng(33);
        for scale in [0.0f32, 1e-4, 0.2, 0.31, 1.0, 3.0] {
            for _ in 0..20 {
                let a = scale * rng.vec3();
                let g = Mat3::from_cols(rng.vec3(), rng.vec3(), rng.vec3());
                // dR/da_i = A E_i + B (E_i K + K E_i) + a_i (C1 K + C2 K^2), by products.
                let (ca, cb, c1, c2) = rodrigues_coeffs(a.length_squared());
                let k = crate::motion::rotation::skew(a);
                let kk = k * k;
                let frob = |x: Mat3, y: Mat3| {
                    x.x_axis.dot(y.x_axis) + x.y_axis.dot(y.y_axis) + x.z_axis.dot(y.z_axis)
                };
                let want = ca * skew_part(g) - cb * (skew_part(g * k) + skew_part(k * g))
                    + a * (c1 * frob(g, k) + c2 * frob(g, kk));
                let got = rodrigues_vjp(a, g);
                assert!(
                    (got - want).length() < 1e-5 * (1.0 + want.length()),
                    "{got} vs {want}"
                );
                let r = Mat3::IDENTITY + k * ca + kk * cb;
                assert!(rodrigues(a).abs_diff_eq(r, 1e-6));
            }
        }
    }
}
