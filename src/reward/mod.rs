//! Rewards: the six DIP rewards with analytic gradients and the `SceneField` trait.
//!
//! Each reward is written as a loss `L >= 0` (lower is better; the reward is `-L`) over one
//! clip of `S` frames of 69-D poses at [`FPS`] frames per second. [`Rewards::evaluate`] runs
//! forward kinematics once, evaluates every term on the joints and skinned points, and, when
//! asked, chains the analytic gradient of the weighted total back to the poses through the
//! body VJP ([`FkGrad`] + [`ForwardKinematics::backprop`]). All buffers live in a caller-owned
//! [`RewardScratch`]: nothing allocates once it has seen a clip of the same size.
//!
//! The terms (`x[f, i]`: point `i` of frame `f`; joints `J`; sums run over all frames unless
//! said otherwise):
//!
//! | term | loss |
//! |---|---|
//! | history | `1/(H 22) sum_{f<H} sum_j |J[f,j] - J_hist[f,j]|^2`, the first `H` frames against the last `H` frames of the previous chunk |
//! | smoothness | `sum_{f=1}^{S-2} sum_j ReLU(|a[f,j]| - eps_acc)`, `a[f] = (J[f+1] - 2 J[f] + J[f-1]) fps^2` |
//! | goal (locomotion) | `|J_pelvis[g].xy - goal.xy|`, `g` from [`goal_frame`] |
//! | goal (sit / lie) | mean over the last `k` frames of `|J_pelvis - goal|` (+ optional facing term) |
//! | contact (locomotion) | `sum_f ReLU(min_{v in feet} |v.z - floor| - eps_cont)` |
//! | contact (sit / lie) | `sum_{last k frames} ReLU(min_{v in seat set} |SDF(v)| - eps_cont)` |
//! | penetration | `sum_{f,m} ReLU(-min(SDF(m), m.z - floor) - 0.03)` over the 67 markers |
//! | skating | `sum_{f=0}^{S-2} ReLU(min_{v in feet} |v[f+1] - v[f]| fps - eps_vel)` |
//!
//! Choices, and why:
//! - Acceleration is the central second difference times `fps^2`, so `eps_acc = 50` is in
//!   m/s^2 at 40 fps (about 5 g): a physical threshold that penalises frame-to-frame jitter
//!   and pops, not ordinary motion. PROBES.md does not record the original's scaling; this
//!   unit choice keeps the threshold meaningful whatever the frame rate. Velocities
//!   (skating) are forward differences times `fps`, in m/s. Both are taken inside the clip.
//! - The minima (contact, skating) are plain minima over all vertices of the contact sets
//!   (`left_heel`, `left_toe`, `right_heel`, `right_toe` for the feet; `gluteus` for sit,
//!   `back` for lie) with the subgradient sent to the arg-min vertex only: this is what the
//!   original's `min` under autograd does, and the hinge makes the loss flat near contact so
//!   the kink at `|z - floor| = 0` is never differentiated.
//! - Penetration treats the floor as an obstacle (`min(SDF, z - floor)`), so a body sunk into
//!   the floor is penalised even when the field models only furniture.
//! - Sit/lie contact and goal act on the last `k` frames of the clip (the frames where the body
//!   should be seated or lying), not on the approach.
//! - Every norm that is differentiated uses a zero direction at zero length ([`terms::NORM_EPS2`]).
//!
//! All positions (poses, history joints, goals, the scene) are in one frame, the room's.
//!
//! How one call is kept cheap (the guidance makes 16 per chunk; `benches/reward_call.rs`
//! times it against [`Rewards::evaluate_reference`], the plain dense form of the same
//! definitions, which the tests also check it against: values bit for bit, gradients to
//! float rounding):
//! - Only what the evaluated terms read is computed. With a gradient, a zero-weight term is
//!   skipped (it reads 0 in the breakdown): locomotion (penetration 0) skins no markers and
//!   makes no SDF query; lie (skating 0, contact on the back set) skins no foot vertex. A
//!   call without a gradient evaluates every term.
//! - The 808 foot vertices: each vertex's trajectory over the clip is skinned at once, SIMD
//!   over frames ([`ForwardKinematics::skin_point_frames`], bit for bit the per-frame
//!   skinning), in blocks that stay in L1, and folded into per-frame running minima of
//!   `|z - floor|` and of the squared step; nothing per vertex and frame is stored.
//! - Point gradients are sparse: the minima send their subgradient to one vertex per frame
//!   (per frame pair for skating), so the feet and the seat set send a few hundred
//!   [`FkGrad::add_point`]s instead of a dense buffer of every vertex at every frame.
//! - The joint chain keeps the Rodrigues coefficients of the forward pass for the VJP and
//!   writes both Rodrigues' formula and its VJP without matrix products (see `body::fk`).

pub mod field;
pub mod terms;

#[cfg(test)]
mod tests;

use std::cmp::Ordering::Greater;
use std::time::{Duration, Instant};

use glam::{Vec2, Vec3};

use crate::body::BodyModel;
use crate::body::fk::{FkGrad, FkState, ForwardKinematics, POSE_DIM, PointSet};
use crate::body::skeleton::{NUM_JOINTS, joint};
pub use crate::motion::pose::FPS;
use field::SceneField;
use terms::{FacingJoints, FrameMinima, PointGrad};

/// The action a clip performs (it selects reward weights, contact sets and goal form).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Action {
    /// Walking on the floor.
    Locomotion,
    /// Sitting down on an object.
    Sit,
    /// Lying down on an object.
    Lie,
}

impl Action {
    /// All actions, in index order.
    pub const ALL: [Action; 3] = [Action::Locomotion, Action::Sit, Action::Lie];

    /// Index of the action (0 locomotion, 1 sit, 2 lie), as the prior's condition uses it.
    pub fn index(self) -> usize {
        match self {
            Action::Locomotion => 0,
            Action::Sit => 1,
            Action::Lie => 2,
        }
    }
}

/// Errors building the rewards.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RewardError {
    /// The body model lacks a vertex set the rewards need.
    #[error("body model has no vertex set named `{0}` (needed by the contact rewards)")]
    MissingVertexSet(String),
}

/// Weights of the six terms in the total loss (the paper's lambdas).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RewardWeights {
    /// History consistency.
    pub history: f32,
    /// Smoothness (acceleration hinge).
    pub smoothness: f32,
    /// Goal reaching.
    pub goal: f32,
    /// Contact.
    pub contact: f32,
    /// Non-penetration.
    pub penetration: f32,
    /// Non-skating.
    pub skating: f32,
}

impl RewardWeights {
    /// All weights zero.
    pub const ZERO: RewardWeights = RewardWeights {
        history: 0.0,
        smoothness: 0.0,
        goal: 0.0,
        contact: 0.0,
        penetration: 0.0,
        skating: 0.0,
    };

    /// The paper's weights for an action: `lambda_his = lambda_goal = 1`, `lambda_cont = 0.1`
    /// for all; locomotion `lambda_skt = 1e-3`; sit `lambda_skt = 3e-4`, `lambda_pene = 0.1`,
    /// `lambda_acc = 1e-3`; lie `lambda_pene = 3e-2`, `lambda_acc = 1e-3`; every other 0.
    pub fn for_action(action: Action) -> Self {
        let base = RewardWeights {
            history: 1.0,
            goal: 1.0,
            contact: 0.1,
            ..Self::ZERO
        };
        match action {
            Action::Locomotion => RewardWeights {
                skating: 1e-3,
                ..base
            },
            Action::Sit => RewardWeights {
                skating: 3e-4,
                penetration: 0.1,
                smoothness: 1e-3,
                ..base
            },
            Action::Lie => RewardWeights {
                penetration: 3e-2,
                smoothness: 1e-3,
                ..base
            },
        }
    }
}

/// Thresholds and constants of the terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RewardParams {
    /// Frame rate of the clip (frames per second).
    pub fps: f32,
    /// Acceleration hinge `eps_acc` (m/s^2).
    pub eps_acc: f32,
    /// Contact hinge `eps_cont` (m).
    pub eps_cont: f32,
    /// Skating hinge `eps_vel` (m/s).
    pub eps_vel: f32,
    /// Penetration margin: markers deeper than this inside an object are penalised (m).
    pub pene_margin: f32,
    /// Weight of the facing term inside the sit/lie goal (per unit of `1 - cos`).
    pub facing_weight: f32,
}

impl Default for RewardParams {
    fn default() -> Self {
        Self {
            fps: FPS,
            eps_acc: 50.0,
            eps_cont: 0.01,
            eps_vel: 0.5,
            pene_margin: 0.03,
            facing_weight: 1.0,
        }
    }
}

/// The goal of a clip.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Goal {
    /// No goal (the goal term is zero).
    None,
    /// Bring the pelvis (xy) to `target` at the frame [`goal_frame`] picks for `speed` (m/s).
    Reach {
        /// Target pelvis position on the floor plane (m).
        target: Vec2,
        /// Action speed used to pick the goal frame (m/s, e.g. 1.0 for walking).
        speed: f32,
    },
    /// Hold the pelvis at `pelvis` (3D) over the last `frames` frames, optionally facing
    /// `facing` (the body's forward direction; +z for lying on the back).
    Interact {
        /// Target pelvis position (m).
        pelvis: Vec3,
        /// Desired forward direction of the body (any length; zero or `None`: no facing term).
        facing: Option<Vec3>,
        /// Number of final frames the goal (and the sit/lie contact) act on (clamped to the clip).
        frames: usize,
    },
}

/// What one clip should do.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RewardTask<'a> {
    /// The action.
    pub action: Action,
    /// Joints of the last `H` frames of the previous chunk (`H * 22`, frame-major); empty for
    /// none. They are compared with the first `H` frames of the clip.
    pub history: &'a [Vec3],
    /// The goal.
    pub goal: Goal,
}

/// Per-term losses of one clip (unweighted) and the weighted total.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RewardBreakdown {
    /// History consistency loss (m^2).
    pub history: f32,
    /// Smoothness loss.
    pub smoothness: f32,
    /// Goal loss (m, plus the facing term).
    pub goal: f32,
    /// Contact loss.
    pub contact: f32,
    /// Penetration loss.
    pub penetration: f32,
    /// Skating loss.
    pub skating: f32,
    /// Weighted total `sum lambda_k L_k` (the guidance minimises it).
    pub total: f32,
    /// The goal frame used (locomotion), or the first goal frame (sit/lie); 0 without a goal.
    pub goal_frame: usize,
}

impl RewardBreakdown {
    /// The reward, `-total`.
    pub fn reward(&self) -> f32 {
        -self.total
    }
}

/// The frame at which a locomotion goal should be reached.
///
/// `g = first + round(dist / speed * fps)` clamped to `[first, frames - 1]`, where `dist` is
/// the horizontal distance from `start` (the pelvis at the last history frame, or at frame 0
/// without history) to `target`, and `first` is the first frame after the history
/// (`history_frames`, or `frames - 1` if the history covers the clip). A goal further than the
/// clip can walk is asked for at the last frame; a non-finite distance or a speed that is not
/// a positive finite number also gives the last frame. Returns 0 for an empty clip.
pub fn goal_frame(
    start: Vec2,
    target: Vec2,
    speed: f32,
    fps: f32,
    frames: usize,
    history_frames: usize,
) -> usize {
    if frames == 0 {
        return 0;
    }
    let last = frames - 1;
    let first = history_frames.min(last);
    let dist = (target - start).length();
    if !(speed.is_finite() && speed > 0.0 && dist.is_finite() && fps.is_finite() && fps > 0.0) {
        return last;
    }
    let steps = (dist / speed * fps).round();
    if steps >= (last - first) as f32 {
        last
    } else {
        first + steps as usize
    }
}

/// The six rewards for one body: its FK, contact vertex sets, weights and thresholds.
#[derive(Clone, Debug)]
pub struct Rewards {
    fk: ForwardKinematics,
    feet: PointSet,
    feet_idx: Vec<u32>,
    foot_cull: FootCull,
    gluteus: PointSet,
    back: PointSet,
    /// Term weights (the evaluation uses these; change them freely).
    pub weights: RewardWeights,
    /// Thresholds and constants.
    pub params: RewardParams,
}

/// Caller-owned buffers for [`Rewards::evaluate`] (reuse one per thread).
#[derive(Clone, Debug, Default)]
pub struct RewardScratch {
    state: FkState,
    grad: FkGrad,
    d_joints: Vec<Vec3>,
    markers: Vec<Vec3>,
    d_markers: Vec<Vec3>,
    sdf_d: Vec<f32>,
    sdf_g: Vec<Vec3>,
    /// The seat set over the goal's final frames only (`tail * ns`), with its SDF.
    seat: Vec<Vec3>,
    seat_sdf_d: Vec<f32>,
    seat_sdf_g: Vec<Vec3>,
    /// Trajectories of a block of [`FOOT_BLOCK`] foot points, coordinate-major per point
    /// (`point * frames + f`).
    px: Vec<f32>,
    py: Vec<f32>,
    pz: Vec<f32>,
    /// One point's coordinates over the clip, for the markers and the seat set.
    coords: [Vec<f32>; 3],
    /// Per-frame minima over the foot points.
    minima: FrameMinima,
    /// The frames each rigid foot group must be evaluated at.
    cull: CullPlan,
    /// Sparse point gradients of the feet and of the seat set.
    feet_grads: Vec<PointGrad>,
    seat_grads: Vec<PointGrad>,
    /// Buffers of [`Rewards::evaluate_reference`] only (sized on its first use).
    dense: DenseScratch,
}

/// The dense per-point buffers of [`Rewards::evaluate_reference`].
#[derive(Clone, Debug, Default)]
struct DenseScratch {
    feet: Vec<Vec3>,
    d_feet: Vec<Vec3>,
    seat: Vec<Vec3>,
    d_seat: Vec<Vec3>,
    seat_sdf_d: Vec<f32>,
    seat_sdf_g: Vec<Vec3>,
}

/// Foot points skinned per block before their minima are folded (the block's trajectories,
/// `3 * 16 * 160` floats for a 160-frame clip, stay in the L1 cache).
const FOOT_BLOCK: usize = 16;

impl RewardScratch {
    /// Scratch sized for clips of up to `frames` frames (no allocation for those).
    pub fn new(rewards: &Rewards, frames: usize) -> Self {
        let nm = frames * rewards.fk.markers.len();
        let ns = frames * rewards.gluteus.len().max(rewards.back.len());
        let nb = FOOT_BLOCK * frames;
        Self {
            state: FkState::with_capacity(frames),
            grad: FkGrad::with_capacity(frames),
            d_joints: Vec::with_capacity(frames * NUM_JOINTS),
            markers: Vec::with_capacity(nm),
            d_markers: Vec::with_capacity(nm),
            sdf_d: Vec::with_capacity(nm),
            sdf_g: Vec::with_capacity(nm),
            seat: Vec::with_capacity(ns),
            seat_sdf_d: Vec::with_capacity(ns),
            seat_sdf_g: Vec::with_capacity(ns),
            px: Vec::with_capacity(nb),
            py: Vec::with_capacity(nb),
            pz: Vec::with_capacity(nb),
            coords: std::array::from_fn(|_| Vec::with_capacity(frames)),
            minima: FrameMinima::with_capacity(frames),
            cull: CullPlan::with_capacity(rewards.foot_cull.groups.len(), frames),
            feet_grads: Vec::with_capacity(3 * frames),
            seat_grads: Vec::with_capacity(frames),
            dense: DenseScratch::default(),
        }
    }

    /// Joint positions of the last evaluated clip (`frames * 22`).
    pub fn joints(&self) -> &[Vec3] {
        self.state.joints()
    }

    /// How much of the foot work the exact culling skipped in the last evaluation that read
    /// the feet: `(culled, total)` (rigid foot group, frame) pairs.
    pub fn feet_culled(&self) -> (usize, usize) {
        self.cull.culled()
    }

    /// Marker positions of the last evaluated clip (`frames * 67`); empty when that
    /// evaluation did not read them (a gradient with penetration weight 0).
    pub fn markers(&self) -> &[Vec3] {
        &self.markers
    }
}

/// Time spent in the parts of [`Rewards::evaluate_profiled`], accumulated over its calls.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RewardPhases {
    /// Forward kinematics: the joints and the skinned points the evaluated terms read.
    pub fk: Duration,
    /// The terms: losses, minima, SDF queries, their point gradients.
    pub terms: Duration,
    /// The VJP: point gradients into joint gradients, then back to the poses.
    pub vjp: Duration,
    /// Calls accumulated.
    pub calls: u32,
}

/// A stopwatch that charges each lap to one of the [`RewardPhases`]; idle without them.
struct Laps<'a> {
    phases: Option<&'a mut RewardPhases>,
    at: Option<Instant>,
}

impl<'a> Laps<'a> {
    /// Counts a call in `phases` and starts the watch.
    fn new(mut phases: Option<&'a mut RewardPhases>) -> Self {
        if let Some(p) = phases.as_deref_mut() {
            p.calls += 1;
        }
        let at = phases.as_ref().map(|_| Instant::now());
        Self { phases, at }
    }

    /// Charges the time since the last lap to `part`.
    #[inline]
    fn lap(&mut self, part: fn(&mut RewardPhases) -> &mut Duration) {
        if let (Some(p), Some(at)) = (self.phases.as_deref_mut(), self.at.as_mut()) {
            let now = Instant::now();
            *part(p) += now - *at;
            *at = now;
        }
    }
}

/// Edge of the rest-offset cells that split the rigid foot points into culling groups (m): a
/// group's radius bounds how far its points can be from its representative.
const CULL_CELL: f32 = 0.025;

/// Culled gaps shorter than this many frames are evaluated anyway (a run costs a call).
const CULL_GAP: usize = 8;

/// Marks a foot point that belongs to no rigid group (it is blended over several joints).
const NO_GROUP: u8 = u8::MAX;

/// Foot points that move rigidly with one joint (one influence of weight 1: 614 of the 808
/// foot vertices, on the ankles and feet), grouped by joint and by [`CULL_CELL`] cell of
/// their rest offset, for exact culling: at a frame
/// where a group's lower bound exceeds an upper bound of the minimum over all points, no
/// point of the group can be (or tie) the minimum, so it is neither skinned nor folded there.
///
/// With `rep` a point of the group and `r = max |o_i - o_rep|` over its rest offsets:
/// heights `|z_i - floor| >= |z_rep - floor| - r` (a rotation moves no offset by more than
/// its length) and steps `|x_i[f+1] - x_i[f]| >= |x_rep[f+1] - x_rep[f]| - |G[f+1] - G[f]|_F r`.
/// The upper bound is the smallest `rep` value over the groups (each `rep` is a point of the
/// set). A margin far above the f32 rounding of the positions keeps the culling exact: the
/// minima, arg-mins and so the losses and gradients are those of every point evaluated.
/// While one foot is planted the other one's groups are culled. Used where skating alone
/// reads the feet (sit); see `evaluate_inner` for why not with the floor contact.
#[derive(Clone, Debug, Default)]
struct FootCull {
    /// Per foot point: its group, or [`NO_GROUP`].
    group_of: Vec<u8>,
    groups: Vec<RigidGroup>,
}

/// One rigid group of foot points.
#[derive(Clone, Copy, Debug)]
struct RigidGroup {
    joint: usize,
    /// The representative point (the group's first, in set order).
    rep: usize,
    /// `max |o_i - o_rep|` over the group, slightly inflated.
    radius: f32,
}

impl FootCull {
    fn new(set: &PointSet) -> Self {
        let mut group_of = vec![NO_GROUP; set.len()];
        let mut groups: Vec<RigidGroup> = Vec::new();
        // Group key: the joint and the cell of the rest offset on a CULL_CELL grid.
        let mut keys: Vec<(usize, [i32; 3])> = Vec::new();
        for (i, sp) in set.points.iter().enumerate() {
            let mut live = (0..sp.weights.len()).filter(|&k| sp.weights[k] != 0.0);
            let (Some(k), None) = (live.next(), live.next()) else {
                continue;
            };
            if sp.weights[k] != 1.0 {
                continue;
            }
            let joint = sp.joints[k] as usize;
            let o = sp.offsets[k];
            let key = (joint, (o / CULL_CELL).floor().as_ivec3().to_array());
            let g = match keys.iter().position(|k| *k == key) {
                Some(g) => g,
                None if groups.len() < NO_GROUP as usize => {
                    keys.push(key);
                    groups.push(RigidGroup {
                        joint,
                        rep: i,
                        radius: 0.0,
                    });
                    groups.len() - 1
                }
                None => continue,
            };
            let rep = &set.points[groups[g].rep];
            let krep = (0..rep.weights.len())
                .find(|&k| rep.weights[k] != 0.0)
                .unwrap_or(0);
            let d = (o - rep.offsets[krep]).length();
            groups[g].radius = groups[g].radius.max(d);
            group_of[i] = g as u8;
        }
        for g in &mut groups {
            g.radius = g.radius * (1.0 + 1e-4) + 1e-6;
        }
        Self { group_of, groups }
    }

    /// The group of foot point `i` ([`NO_GROUP`] for none).
    #[inline]
    fn group(&self, i: usize) -> u8 {
        self.group_of.get(i).copied().unwrap_or(NO_GROUP)
    }

    /// Fills `plan` with the frame runs each group must be evaluated at on the last forward
    /// pass (`tmp`: one point's coordinates).
    #[allow(clippy::too_many_arguments)]
    fn plan(
        &self,
        fk: &ForwardKinematics,
        state: &FkState,
        set: &PointSet,
        floor: f32,
        heights: bool,
        steps: bool,
        plan: &mut CullPlan,
        tmp: &mut [Vec<f32>; 3],
    ) {
        let frames = state.frames();
        let ng = self.groups.len();
        plan.reset(ng, frames);
        if ng == 0 {
            return;
        }
        // Margin: far above the rounding of positions of this magnitude.
        let scale = state
            .joints()
            .iter()
            .fold(1.0f32, |m, p| m.max(p.abs().max_element()));
        let margin = 1e-5 * scale;
        for v in tmp.iter_mut() {
            v.clear();
            v.resize(frames, 0.0);
        }
        let steps_n = frames.saturating_sub(1);
        for (g, grp) in self.groups.iter().enumerate() {
            let [x, y, z] = &mut *tmp;
            fk.skin_point_frames(state, &set.points[grp.rep], 0..frames, x, y, z);
            for (h, zf) in plan.rep_h[g * frames..(g + 1) * frames].iter_mut().zip(&*z) {
                *h = (zf - floor).abs();
            }
            for f in 0..steps_n {
                let d = Vec3::new(x[f + 1] - x[f], y[f + 1] - y[f], z[f + 1] - z[f]);
                plan.rep_s[g * frames + f] = d.length();
            }
        }
        // |G[f+1] - G[f]|_F per joint and frame pair (the groups share a few joints).
        let rot = state.global_rotations();
        for (g, grp) in self.groups.iter().enumerate() {
            let j = grp.joint;
            if let Some(first) = self.groups[..g].iter().position(|o| o.joint == j) {
                plan.dg
                    .copy_within(first * frames..(first + 1) * frames, g * frames);
                continue;
            }
            for f in 0..steps_n {
                let dg = rot[(f + 1) * NUM_JOINTS + j] - rot[f * NUM_JOINTS + j];
                plan.dg[g * frames + f] = (dg.x_axis.length_squared()
                    + dg.y_axis.length_squared()
                    + dg.z_axis.length_squared())
                .sqrt();
            }
        }
        for f in 0..frames {
            let (mut ub_h, mut ub_s) = (f32::INFINITY, f32::INFINITY);
            for g in 0..ng {
                let h = plan.rep_h[g * frames + f];
                if h < ub_h {
                    ub_h = h;
                }
                if f < steps_n {
                    let v = plan.rep_s[g * frames + f];
                    if v < ub_s {
                        ub_s = v;
                    }
                }
            }
            for (g, grp) in self.groups.iter().enumerate() {
                // Culled only when the lower bound is greater: a NaN bound never culls.
                let keep = |lb: f32, ub: f32| lb.partial_cmp(&(ub + margin)) != Some(Greater);
                if heights && keep(plan.rep_h[g * frames + f] - grp.radius, ub_h) {
                    plan.need[g * frames + f] = true;
                }
                if steps && f < steps_n {
                    let lb = plan.rep_s[g * frames + f] - plan.dg[g * frames + f] * grp.radius;
                    if keep(lb, ub_s) {
                        plan.need[g * frames + f] = true;
                        plan.need[g * frames + f + 1] = true;
                    }
                }
            }
        }
        plan.build_runs(ng, frames);
    }
}

/// Per call: the frames each rigid foot group is evaluated at, as runs of frames.
#[derive(Clone, Debug, Default)]
struct CullPlan {
    rep_h: Vec<f32>,
    rep_s: Vec<f32>,
    /// `|G[f+1] - G[f]|_F` of each group's joint.
    dg: Vec<f32>,
    /// `need[g * frames + f]`.
    need: Vec<bool>,
    runs: Vec<core::ops::Range<usize>>,
    /// Group `g`'s runs are `runs[first[g]..first[g + 1]]`.
    first: Vec<usize>,
}

impl CullPlan {
    fn with_capacity(groups: usize, frames: usize) -> Self {
        let n = groups * frames;
        Self {
            rep_h: Vec::with_capacity(n),
            rep_s: Vec::with_capacity(n),
            dg: Vec::with_capacity(n),
            need: Vec::with_capacity(n),
            runs: Vec::with_capacity(n / 2 + groups),
            first: Vec::with_capacity(groups + 1),
        }
    }

    fn reset(&mut self, groups: usize, frames: usize) {
        let n = groups * frames;
        refill(&mut self.rep_h, n, f32::INFINITY);
        refill(&mut self.rep_s, n, f32::INFINITY);
        refill(&mut self.dg, n, 0.0);
        refill(&mut self.need, n, false);
        self.runs.clear();
        self.first.clear();
        self.first.push(0);
    }

    fn build_runs(&mut self, groups: usize, frames: usize) {
        for g in 0..groups {
            let need = &self.need[g * frames..(g + 1) * frames];
            let start = self.runs.len();
            let mut f = 0;
            while f < frames {
                if need[f] {
                    let s = f;
                    while f < frames && need[f] {
                        f += 1;
                    }
                    // Gaps shorter than CULL_GAP frames are evaluated too (cheaper than
                    // another run; evaluating a culled frame changes nothing).
                    match self.runs[start..].last_mut() {
                        Some(last) if s - last.end < CULL_GAP => last.end = f,
                        _ => self.runs.push(s..f),
                    }
                } else {
                    f += 1;
                }
            }
            self.first.push(self.runs.len());
        }
    }

    /// The frame runs of group `g` (`all` for [`NO_GROUP`] or before any plan).
    #[inline]
    fn runs<'a>(
        &'a self,
        g: u8,
        all: &'a [core::ops::Range<usize>],
    ) -> impl Iterator<Item = core::ops::Range<usize>> + 'a {
        let r = if g == NO_GROUP || g as usize + 1 >= self.first.len() {
            all
        } else {
            &self.runs[self.first[g as usize]..self.first[g as usize + 1]]
        };
        r.iter().cloned()
    }

    /// `(group-frames culled, group-frames)` of the plan.
    fn culled(&self) -> (usize, usize) {
        (self.need.iter().filter(|n| !**n).count(), self.need.len())
    }
}

/// The frame count of `poses`, after the checks every evaluation makes.
///
/// # Panics
/// If `poses` is not whole 69-D frames (at least one), the history not whole 22-joint
/// frames, or the gradient buffer not as long as `poses`.
fn check_args(poses: &[f32], task: &RewardTask<'_>, grad: Option<&[f32]>) -> usize {
    assert!(
        !poses.is_empty() && poses.len() % POSE_DIM == 0,
        "poses must be S x 69 with S >= 1"
    );
    assert_eq!(
        task.history.len() % NUM_JOINTS,
        0,
        "history must be H x 22 joints"
    );
    if let Some(g) = grad {
        assert_eq!(g.len(), poses.len(), "gradient length");
    }
    poses.len() / POSE_DIM
}

/// The six unweighted term values of one evaluation (f64 sums).
struct RawTerms {
    history: f64,
    smoothness: f64,
    goal: f64,
    contact: f64,
    penetration: f64,
    skating: f64,
}

impl RawTerms {
    /// The breakdown: each term and the weighted total, clamped into f32.
    fn breakdown(&self, ws: &RewardWeights, goal_frame: usize) -> RewardBreakdown {
        let total = ws.history as f64 * self.history
            + ws.smoothness as f64 * self.smoothness
            + ws.goal as f64 * self.goal
            + ws.contact as f64 * self.contact
            + ws.penetration as f64 * self.penetration
            + ws.skating as f64 * self.skating;
        let c = |v: f64| v.min(f32::MAX as f64) as f32;
        RewardBreakdown {
            history: c(self.history),
            smoothness: c(self.smoothness),
            goal: c(self.goal),
            contact: c(self.contact),
            penetration: c(self.penetration),
            skating: c(self.skating),
            total: c(total),
            goal_frame,
        }
    }
}

/// The joint-only terms of one evaluation (see [`Rewards::joint_terms`]).
struct JointTerms {
    history: f64,
    smoothness: f64,
    goal: f64,
    goal_frame: usize,
    /// The final frames a sit/lie goal and contact act on (the last frame otherwise).
    tail: std::ops::Range<usize>,
}

/// Gives `v` length `n`, new entries `x`, old ones kept: for buffers that are overwritten
/// before they are read (no allocation within capacity).
#[inline]
fn sized<T: Copy>(v: &mut Vec<T>, n: usize, x: T) {
    v.resize(n, x);
}

/// Clears `v` and fills it with `n` copies of `x` (no allocation within capacity).
#[inline]
fn refill<T: Copy>(v: &mut Vec<T>, n: usize, x: T) {
    v.clear();
    v.resize(n, x);
}

impl Rewards {
    /// Rewards for `body` with the given weights and default thresholds.
    ///
    /// # Errors
    /// [`RewardError::MissingVertexSet`] if the body lacks a foot, `gluteus` or `back` set.
    pub fn new(body: &BodyModel, weights: RewardWeights) -> Result<Self, RewardError> {
        let set = |name: &str| {
            body.vertex_set(name)
                .map(|s| s.vertices.clone())
                .ok_or_else(|| RewardError::MissingVertexSet(name.to_string()))
        };
        let mut feet = Vec::new();
        for name in ["left_heel", "left_toe", "right_heel", "right_toe"] {
            feet.extend(set(name)?);
        }
        feet.sort_unstable();
        feet.dedup();
        let feet_set = PointSet::from_vertices(body, feet.iter().copied());
        let foot_cull = FootCull::new(&feet_set);
        Ok(Self {
            fk: ForwardKinematics::new(body),
            feet: feet_set,
            foot_cull,
            feet_idx: feet,
            gluteus: PointSet::from_vertices(body, set("gluteus")?),
            back: PointSet::from_vertices(body, set("back")?),
            weights,
            params: RewardParams::default(),
        })
    }

    /// Rewards with the paper's weights for `action`.
    ///
    /// # Errors
    /// As [`Rewards::new`].
    pub fn for_action(body: &BodyModel, action: Action) -> Result<Self, RewardError> {
        Self::new(body, RewardWeights::for_action(action))
    }

    /// The same rewards without the exact foot culling (see [`RewardScratch::feet_culled`]):
    /// the same results, every foot point evaluated at every frame; for measuring the
    /// culling.
    pub fn without_foot_culling(mut self) -> Self {
        self.foot_cull = FootCull::default();
        self
    }

    /// The forward kinematics the rewards use.
    pub fn fk(&self) -> &ForwardKinematics {
        &self.fk
    }

    /// The foot contact points (union of the heel and toe sets).
    pub fn feet(&self) -> &PointSet {
        &self.feet
    }

    /// Body vertex indices of the foot contact points, in [`Rewards::feet`] order.
    pub fn feet_vertices(&self) -> impl Iterator<Item = u32> + '_ {
        self.feet_idx.iter().copied()
    }

    /// The contact set of an action for the scene contact (`None` for locomotion).
    fn seat_set(&self, action: Action) -> Option<&PointSet> {
        match action {
            Action::Locomotion => None,
            Action::Sit => Some(&self.gluteus),
            Action::Lie => Some(&self.back),
        }
    }

    /// Evaluates the six terms on one clip (`poses.len() = S * 69`, `S >= 1`) and, with
    /// `grad_out` (`S * 69`, overwritten), the gradient of the weighted total loss with
    /// respect to the poses.
    ///
    /// Without `grad_out` every term is evaluated (the breakdown is complete). With it, a
    /// term whose weight is 0 is skipped and reads 0 in the breakdown: it adds nothing to
    /// the total or the gradient, so neither changes, and no point set only it reads is
    /// skinned (locomotion reads no markers and no SDF; lie skins no feet). Use a call
    /// without `grad_out` for a complete breakdown.
    ///
    /// # Panics
    /// If `poses.len()` is not a positive multiple of 69, `grad_out` has another length, or
    /// `task.history` is not a whole number of 22-joint frames.
    pub fn evaluate<F: SceneField + ?Sized>(
        &self,
        poses: &[f32],
        task: &RewardTask<'_>,
        scene: &F,
        scratch: &mut RewardScratch,
        grad_out: Option<&mut [f32]>,
    ) -> RewardBreakdown {
        self.evaluate_inner(poses, task, scene, scratch, grad_out, None)
    }

    /// [`Rewards::evaluate`], adding the time of each part to `phases`.
    ///
    /// # Panics
    /// As [`Rewards::evaluate`].
    pub fn evaluate_profiled<F: SceneField + ?Sized>(
        &self,
        poses: &[f32],
        task: &RewardTask<'_>,
        scene: &F,
        scratch: &mut RewardScratch,
        grad_out: Option<&mut [f32]>,
        phases: &mut RewardPhases,
    ) -> RewardBreakdown {
        self.evaluate_inner(poses, task, scene, scratch, grad_out, Some(phases))
    }

    /// History, smoothness and goal on the FK joints, their gradients added to `d_joints`;
    /// `on` = [history, smoothness, goal]: a term that is off is 0 and adds nothing. The
    /// fast path and the reference share it (these terms read joints only).
    fn joint_terms(
        &self,
        joints: &[Vec3],
        task: &RewardTask<'_>,
        w: RewardWeights,
        on: [bool; 3],
        d_joints: &mut [Vec3],
    ) -> JointTerms {
        let p = &self.params;
        let frames = joints.len() / NUM_JOINTS;
        let hist_frames = (task.history.len() / NUM_JOINTS).min(frames);
        let history = if on[0] {
            terms::history_mse(joints, task.history, NUM_JOINTS, w.history, d_joints)
        } else {
            0.0
        };
        let smoothness = if on[1] {
            terms::accel_hinge(joints, NUM_JOINTS, p.fps, p.eps_acc, w.smoothness, d_joints)
        } else {
            0.0
        };
        let tail = match task.goal {
            Goal::Interact { frames: k, .. } => frames - k.clamp(1, frames)..frames,
            _ => frames - 1..frames,
        };
        let (goal, goal_frame) = match task.goal {
            Goal::None => (0.0, 0),
            Goal::Reach { target, speed } => {
                let start = if hist_frames > 0 {
                    task.history[(hist_frames - 1) * NUM_JOINTS + joint::PELVIS]
                } else {
                    joints[joint::PELVIS]
                };
                let g = goal_frame(start.truncate(), target, speed, p.fps, frames, hist_frames);
                let v = if on[2] {
                    terms::goal_xy(
                        joints,
                        g * NUM_JOINTS + joint::PELVIS,
                        target,
                        w.goal,
                        d_joints,
                    )
                } else {
                    0.0
                };
                (v, g)
            }
            Goal::Interact { pelvis, facing, .. } => {
                let v = if on[2] {
                    terms::goal_interaction(
                        joints,
                        NUM_JOINTS,
                        tail.clone(),
                        FacingJoints {
                            pelvis: joint::PELVIS,
                            left_hip: joint::LEFT_HIP,
                            right_hip: joint::RIGHT_HIP,
                            spine: joint::SPINE3,
                        },
                        pelvis,
                        facing,
                        p.facing_weight,
                        w.goal,
                        d_joints,
                    )
                } else {
                    0.0
                };
                (v, tail.start)
            }
        };
        JointTerms {
            history,
            smoothness,
            goal,
            goal_frame,
            tail,
        }
    }

    fn evaluate_inner<F: SceneField + ?Sized>(
        &self,
        poses: &[f32],
        task: &RewardTask<'_>,
        scene: &F,
        scratch: &mut RewardScratch,
        grad_out: Option<&mut [f32]>,
        phases: Option<&mut RewardPhases>,
    ) -> RewardBreakdown {
        let frames = check_args(poses, task, grad_out.as_deref());
        let mut laps = Laps::new(phases);
        let want_grad = grad_out.is_some();
        let ws = self.weights;
        let w = if want_grad { ws } else { RewardWeights::ZERO };
        // Which terms run: all for a value, those with a nonzero weight for a gradient.
        let on = |weight: f32| !want_grad || weight != 0.0;
        let seat = if on(ws.contact) {
            self.seat_set(task.action)
        } else {
            None
        };
        let floor_contact = on(ws.contact) && seat.is_none();
        let skating_on = on(ws.skating);
        let p = &self.params;
        let floor = scene.floor_height();
        let s = scratch;

        self.fk.forward(poses, &mut s.state);
        laps.lap(|t| &mut t.fk);
        refill(&mut s.d_joints, frames * NUM_JOINTS, Vec3::ZERO);
        let joints = s.state.joints();

        let JointTerms {
            history,
            smoothness,
            goal,
            goal_frame,
            tail,
        } = self.joint_terms(
            joints,
            task,
            w,
            [on(ws.history), on(ws.smoothness), on(ws.goal)],
            &mut s.d_joints,
        );
        laps.lap(|t| &mut t.terms);

        // Feet: each point's trajectory over the clip (SIMD over frames), folded into the
        // per-frame minima that floor contact and skating read; blocks of points keep the
        // trajectories in cache.
        s.feet_grads.clear();
        let (mut contact, mut skating) = (0.0, 0.0);
        if floor_contact || skating_on {
            let nf = self.feet.len();
            s.minima.reset(frames);
            let nb = FOOT_BLOCK * frames;
            for v in [&mut s.px, &mut s.py, &mut s.pz] {
                v.resize(nb, 0.0);
            }
            // Culling pays where only skating reads the feet (sit: measured 10-15% of the
            // call); with floor contact too (locomotion) its planning cost what it saved on
            // a real walk (CMU 05_01: 3-7% slower), so there every point is evaluated.
            if skating_on && !floor_contact {
                self.foot_cull.plan(
                    &self.fk,
                    &s.state,
                    &self.feet,
                    floor,
                    floor_contact,
                    skating_on,
                    &mut s.cull,
                    &mut s.coords,
                );
            } else {
                s.cull.reset(0, frames);
            }
            laps.lap(|t| &mut t.terms);
            let full = 0..frames;
            let all = core::slice::from_ref(&full);
            for start in (0..nf).step_by(FOOT_BLOCK) {
                let block = start..(start + FOOT_BLOCK).min(nf);
                for (b, i) in block.clone().enumerate() {
                    let sp = &self.feet.points[i];
                    for r in s.cull.runs(self.foot_cull.group(i), all) {
                        let o = b * frames + r.start..b * frames + r.end;
                        self.fk.skin_point_frames(
                            &s.state,
                            sp,
                            r.clone(),
                            &mut s.px[o.clone()],
                            &mut s.py[o.clone()],
                            &mut s.pz[o],
                        );
                    }
                }
                laps.lap(|t| &mut t.fk);
                for (b, i) in block.enumerate() {
                    for r in s.cull.runs(self.foot_cull.group(i), all) {
                        let o = b * frames + r.start..b * frames + r.end;
                        if floor_contact {
                            s.minima
                                .fold_height(i as u32, &s.pz[o.clone()], floor, r.start);
                        }
                        if skating_on {
                            s.minima.fold_step(
                                i as u32,
                                &s.px[o.clone()],
                                &s.py[o.clone()],
                                &s.pz[o],
                                r.start,
                            );
                        }
                    }
                }
                laps.lap(|t| &mut t.terms);
            }
            let (fk, st, feet) = (&self.fk, &s.state, &self.feet.points);
            if floor_contact {
                let z_of = |i: u32, f: usize| fk.skin_point_at(st, &feet[i as usize], f).z;
                contact =
                    s.minima
                        .floor_contact(z_of, floor, p.eps_cont, w.contact, &mut s.feet_grads);
            }
            if skating_on {
                let step_of = |i: u32, f: usize| {
                    let sp = &feet[i as usize];
                    fk.skin_point_at(st, sp, f + 1) - fk.skin_point_at(st, sp, f)
                };
                skating = s
                    .minima
                    .skating(step_of, p.fps, p.eps_vel, w.skating, &mut s.feet_grads);
            }
            laps.lap(|t| &mut t.terms);
        }

        // Markers: penetration (SDF per marker and frame).
        let penetration_on = on(ws.penetration);
        let nm = self.fk.markers.len();
        let penetration = if penetration_on {
            sized(&mut s.markers, frames * nm, Vec3::ZERO);
            self.fk.skin_points_by_point(
                &s.state,
                &self.fk.markers,
                0..frames,
                &mut s.markers,
                &mut s.coords,
            );
            laps.lap(|t| &mut t.fk);
            refill(&mut s.d_markers, frames * nm, Vec3::ZERO);
            sized(&mut s.sdf_d, frames * nm, 0.0);
            sized(&mut s.sdf_g, frames * nm, Vec3::ZERO);
            scene.sdf_batch(&s.markers, &mut s.sdf_d, &mut s.sdf_g);
            terms::penetration(
                &s.markers,
                &s.sdf_d,
                &s.sdf_g,
                floor,
                p.pene_margin,
                w.penetration,
                &mut s.d_markers,
            )
        } else {
            s.markers.clear();
            0.0
        };
        laps.lap(|t| &mut t.terms);

        // Seat (sit / lie): min |SDF| of the contact set over the final frames.
        s.seat_grads.clear();
        if let Some(set) = seat {
            let ns = set.len();
            let n = tail.len() * ns;
            sized(&mut s.seat, n, Vec3::ZERO);
            self.fk
                .skin_points_by_point(&s.state, set, tail.clone(), &mut s.seat, &mut s.coords);
            laps.lap(|t| &mut t.fk);
            sized(&mut s.seat_sdf_d, n, 0.0);
            sized(&mut s.seat_sdf_g, n, Vec3::ZERO);
            scene.sdf_batch(&s.seat, &mut s.seat_sdf_d, &mut s.seat_sdf_g);
            contact = terms::sdf_contact_sparse(
                &s.seat_sdf_d,
                &s.seat_sdf_g,
                ns,
                tail.clone(),
                p.eps_cont,
                w.contact,
                &mut s.seat_grads,
            );
            laps.lap(|t| &mut t.terms);
        }

        let raw = RawTerms {
            history,
            smoothness,
            goal,
            contact,
            penetration,
            skating,
        };

        if let Some(out) = grad_out {
            s.grad.reset(frames);
            s.grad.add_joint_grads(&s.d_joints);
            if penetration_on {
                self.fk
                    .accumulate_points(&s.state, &self.fk.markers, &s.d_markers, &mut s.grad);
            }
            for g in &s.feet_grads {
                let sp = &self.feet.points[g.point as usize];
                s.grad.add_point(g.frame as usize, sp, g.d);
            }
            if let Some(set) = seat {
                for g in &s.seat_grads {
                    s.grad
                        .add_point(g.frame as usize, &set.points[g.point as usize], g.d);
                }
            }
            self.fk.backprop(&s.state, &mut s.grad, out);
            laps.lap(|t| &mut t.vjp);
        }

        raw.breakdown(&ws, goal_frame)
    }

    /// The dense reference of [`Rewards::evaluate`]: every term evaluated (zero weights
    /// included), every point set skinned for every frame, every point gradient a dense
    /// buffer. The tests check [`Rewards::evaluate`] against it; `benches/reward_call.rs`
    /// times both. Same arguments and results (up to float rounding of the gradient sums;
    /// in gradient mode the breakdown also holds the zero-weight terms). With `phases`, the
    /// time of each part is added to it (the seat set's skinning counts as terms here).
    ///
    /// # Panics
    /// If `poses.len()` is not a positive multiple of 69, `grad_out` has another length, or
    /// `task.history` is not a whole number of 22-joint frames.
    pub fn evaluate_reference<F: SceneField + ?Sized>(
        &self,
        poses: &[f32],
        task: &RewardTask<'_>,
        scene: &F,
        scratch: &mut RewardScratch,
        grad_out: Option<&mut [f32]>,
        phases: Option<&mut RewardPhases>,
    ) -> RewardBreakdown {
        let mut laps = Laps::new(phases);
        let frames = check_args(poses, task, grad_out.as_deref());
        let want_grad = grad_out.is_some();
        let w = if want_grad {
            self.weights
        } else {
            RewardWeights::ZERO
        };
        let p = &self.params;
        let floor = scene.floor_height();
        let s = scratch;

        self.fk.forward(poses, &mut s.state);
        let nm = self.fk.markers.len();
        let nf = self.feet.len();
        refill(&mut s.markers, frames * nm, Vec3::ZERO);
        self.fk
            .skin_points(&s.state, &self.fk.markers, &mut s.markers);
        refill(&mut s.dense.feet, frames * nf, Vec3::ZERO);
        self.fk.skin_points(&s.state, &self.feet, &mut s.dense.feet);
        laps.lap(|t| &mut t.fk);
        refill(&mut s.d_joints, frames * NUM_JOINTS, Vec3::ZERO);
        refill(&mut s.d_markers, frames * nm, Vec3::ZERO);
        refill(&mut s.dense.d_feet, frames * nf, Vec3::ZERO);
        refill(&mut s.sdf_d, frames * nm, 0.0);
        refill(&mut s.sdf_g, frames * nm, Vec3::ZERO);
        scene.sdf_batch(&s.markers, &mut s.sdf_d, &mut s.sdf_g);
        let joints = s.state.joints();

        let JointTerms {
            history,
            smoothness,
            goal,
            goal_frame,
            tail,
        } = self.joint_terms(joints, task, w, [true; 3], &mut s.d_joints);
        let penetration = terms::penetration(
            &s.markers,
            &s.sdf_d,
            &s.sdf_g,
            floor,
            p.pene_margin,
            w.penetration,
            &mut s.d_markers,
        );
        let skating = terms::skating(
            &s.dense.feet,
            nf,
            p.fps,
            p.eps_vel,
            w.skating,
            &mut s.dense.d_feet,
        );

        let seat = self.seat_set(task.action);
        let contact = match seat {
            None => terms::floor_contact(
                &s.dense.feet,
                nf,
                0..frames,
                floor,
                p.eps_cont,
                w.contact,
                &mut s.dense.d_feet,
            ),
            Some(set) => {
                let ns = set.len();
                refill(&mut s.dense.seat, frames * ns, Vec3::ZERO);
                refill(&mut s.dense.d_seat, frames * ns, Vec3::ZERO);
                refill(&mut s.dense.seat_sdf_d, frames * ns, 0.0);
                refill(&mut s.dense.seat_sdf_g, frames * ns, Vec3::ZERO);
                let r = tail.start * ns..tail.end * ns;
                for f in tail.clone() {
                    let out = &mut s.dense.seat[f * ns..(f + 1) * ns];
                    self.fk.skin_frame(&s.state, f, set, out);
                }
                scene.sdf_batch(
                    &s.dense.seat[r.clone()],
                    &mut s.dense.seat_sdf_d[r.clone()],
                    &mut s.dense.seat_sdf_g[r],
                );
                terms::sdf_contact(
                    &s.dense.seat_sdf_d,
                    &s.dense.seat_sdf_g,
                    ns,
                    tail.clone(),
                    p.eps_cont,
                    w.contact,
                    &mut s.dense.d_seat,
                )
            }
        };

        let ws = self.weights;
        let raw = RawTerms {
            history,
            smoothness,
            goal,
            contact,
            penetration,
            skating,
        };

        laps.lap(|t| &mut t.terms);
        if let Some(out) = grad_out {
            s.grad.reset(frames);
            s.grad.add_joint_grads(&s.d_joints);
            self.fk
                .accumulate_points(&s.state, &self.fk.markers, &s.d_markers, &mut s.grad);
            self.fk
                .accumulate_points(&s.state, &self.feet, &s.dense.d_feet, &mut s.grad);
            if let Some(set) = seat {
                self.fk
                    .accumulate_points(&s.state, set, &s.dense.d_seat, &mut s.grad);
            }
            self.fk.backprop(&s.state, &mut s.grad, out);
            laps.lap(|t| &mut t.vjp);
        }

        raw.breakdown(&ws, goal_frame)
    }

    /// Evaluates `N` candidate clips of `frames` frames each (`poses.len() = N * frames * 69`)
    /// into `out` (`N` entries) and, with `grads` (`N * frames * 69`), their gradients.
    /// Returns the index of the best candidate (lowest total loss; the first on ties, NaN
    /// totals never win), or `None` if `N = 0` (or every total is NaN).
    ///
    /// # Panics
    /// If the lengths do not match, or as [`Rewards::evaluate`].
    #[allow(clippy::too_many_arguments)]
    pub fn evaluate_batch<F: SceneField + ?Sized>(
        &self,
        poses: &[f32],
        frames: usize,
        task: &RewardTask<'_>,
        scene: &F,
        scratch: &mut RewardScratch,
        mut grads: Option<&mut [f32]>,
        out: &mut [RewardBreakdown],
    ) -> Option<usize> {
        let clip = frames * POSE_DIM;
        assert!(clip > 0, "frames must be >= 1");
        assert_eq!(poses.len() % clip, 0, "poses must be N x frames x 69");
        let n = poses.len() / clip;
        assert_eq!(out.len(), n, "one breakdown per candidate");
        if let Some(g) = grads.as_deref() {
            assert_eq!(g.len(), poses.len(), "gradient length");
        }
        let mut best: Option<(usize, f32)> = None;
        for (i, o) in out.iter_mut().enumerate() {
            let g = grads
                .as_deref_mut()
                .map(|g| &mut g[i * clip..(i + 1) * clip]);
            *o = self.evaluate(&poses[i * clip..(i + 1) * clip], task, scene, scratch, g);
            if !o.total.is_nan() && best.is_none_or(|(_, b)| o.total < b) {
                best = Some((i, o.total));
            }
        }
        best.map(|(i, _)| i)
    }
}
