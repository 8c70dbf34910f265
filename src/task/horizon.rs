//! The long-horizon loop: a task is a sequence of planned sub-tasks, each made of 160-frame
//! chunks sampled by the DIP sampler and blended into a growing world-frame history.
//!
//! Per chunk:
//! 1. The chunk starts at history frame `len - H` (`H = min(history_frames, len)`, at most 10):
//!    its canonical frame ([`RigidZ::from_joints`] of that frame's joints) is the frame the
//!    model works in. The last `H` history poses are moved into it.
//! 2. Conditioning (all in the canonical frame): the `H` history poses are inpainted into
//!    frames `0..H` (while `t > t_inpaint`); the ControlNet gets the pelvis of those frames
//!    plus a pelvis goal hint; the history reward compares the first `H` frames' joints with
//!    the history's.
//! 3. The goal of the chunk: for a walk, the farthest remaining waypoint whose path length from
//!    the pelvis is within reach of one chunk (`walk_speed * (160 - H) / fps`), else the next
//!    waypoint; the hint is clamped to the reach; for sit/lie, the goal pelvis (and facing).
//! 4. Sampling with DIP guidance on the six rewards ([`SceneReward`]) with the action's weights;
//!    the scene is seen through [`CanonicalField`] (the world field moved into the canonical
//!    frame, so rewards and gradients are exact); best of N when the denoiser's batch is > 1.
//! 5. The chunk goes back to the world frame and its first `H` frames are blended into the
//!    history's last `H` ([`blend_overlap`]: power-space rotations, linear translation); the
//!    rest is appended. A walk that reaches its goal (xy distance < `reach_tolerance`) inside
//!    the chunk is cut at the first frame that reaches it.
//! 6. A sub-task advances when its goal is reached (walk: the xy test above; sit/lie: the pelvis
//!    of the chunk's last frame within `interact_tolerance` of the goal pelvis, 3D) and fails
//!    with [`FailReason::ChunkLimit`] after `max_chunks` chunks; the loop then goes on with
//!    the next sub-task from where the body is.
//!
//! Metrics per sub-task ([`SubTaskRecord`], the DIMOS metrics as PROBES.md records them):
//! time = frames / 40; goal distance (xy for walk, 3D pelvis for sit/lie) at the last frame;
//! contact = mean over frames of `exp(-max(v_min - 0.075, 0)) * exp(-max(|h_min| - 0.05, 0))`
//! where `v_min` is the smallest foot-joint speed (ankles and feet, m/s, forward differences)
//! and `h_min` the lowest foot joint's height above the floor; penetration = per frame the sum
//! over the body's mesh vertices of `|min(SDF, 0)|` (metres), reported as the mean and max over
//! the sub-task's frames.

use std::cell::RefCell;
use std::time::{Duration, Instant};

use glam::{Vec2, Vec3};

use crate::body::BodyModel;
use crate::body::fk::{FkState, ForwardKinematics, PointSet};
use crate::body::skeleton::{NUM_JOINTS, joint};
use crate::diffusion::denoiser::Denoiser;
use crate::diffusion::guidance::GuidanceConfig;
use crate::diffusion::reward_adapter::SceneReward;
use crate::diffusion::rng::Pcg32;
use crate::diffusion::sampler::{
    Conditioning, Inpaint, JointGoal, Noise, SampleError, SampleStats, Sampler,
};
use crate::diffusion::schedule::{Normalizer, Schedule};
use crate::motion::MotionError;
use crate::motion::blend::blend_overlap;
use crate::motion::canonical::RigidZ;
use crate::motion::pose::{FPS, POSE_DIM};
use crate::reward::field::SceneField;
use crate::reward::{Action, Goal, RewardError, RewardTask, RewardWeights, Rewards, goal_frame};

/// Largest history overlap the loop uses (frames).
pub const MAX_HISTORY: usize = 10;

/// Why the long-horizon loop could not run.
#[derive(Debug, thiserror::Error)]
pub enum HorizonError {
    /// The sampler failed (denoiser error or a shape mismatch).
    #[error(transparent)]
    Sample(#[from] SampleError),
    /// The canonical frame of a chunk is undefined (degenerate or non-finite pose).
    #[error("chunk {chunk}: {source}")]
    Canonical {
        /// Index of the chunk.
        chunk: usize,
        /// The motion error.
        source: MotionError,
    },
    /// The body model lacks a vertex set the rewards need.
    #[error(transparent)]
    Reward(#[from] RewardError),
    /// Bad input: empty or ragged start poses, a non-finite goal, a bad configuration.
    #[error("long-horizon input: {0}")]
    Input(String),
}

/// What one sub-task aims at, in the world frame (metres, z up).
#[derive(Debug, Clone, PartialEq)]
pub enum PlannedGoal {
    /// Walk along `waypoints` (xy, the last one is the goal; at least one).
    Walk {
        /// Waypoints in order; the last is the goal.
        waypoints: Vec<Vec2>,
    },
    /// Sit or lie with the pelvis at `pelvis`, optionally facing `facing`.
    Interact {
        /// Goal pelvis position.
        pelvis: Vec3,
        /// Forward direction of the body at the goal (none: no facing term).
        facing: Option<Vec3>,
        /// Keyframe joints of the goal pose (joint index, world position), given to the
        /// ControlNet at the goal frame when [`HorizonConfig::keyframe_hints`] is on; the
        /// pelvis is always hinted from `pelvis`, so a pelvis entry here is ignored.
        keyframe: Vec<(usize, Vec3)>,
    },
}

/// A sub-task resolved to an action of the prior and a world-frame goal.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedSubTask {
    /// Text for reports (e.g. `walk to sofa`).
    pub label: String,
    /// The prior's action (selects the reward weights and contact sets).
    pub action: Action,
    /// The goal.
    pub goal: PlannedGoal,
}

/// Settings of the long-horizon loop.
#[derive(Debug, Clone, PartialEq)]
pub struct HorizonConfig {
    /// History overlap H (frames, `1..=MAX_HISTORY`).
    pub history_frames: usize,
    /// Chunks a sub-task may take before it fails.
    pub max_chunks: usize,
    /// Walking speed used for reach and the goal frame (m/s).
    pub walk_speed: f32,
    /// A walk succeeds when the pelvis is this close (xy, m) to its goal.
    pub reach_tolerance: f32,
    /// A sit/lie succeeds when the final pelvis is this close (3D, m) to its goal.
    pub interact_tolerance: f32,
    /// Least number of final frames a sit/lie goal and contact act on (the goal frame is
    /// at the latest `frames - interact_frames`).
    pub interact_frames: usize,
    /// Approach speed of a sit/lie (m/s): with [`Self::interact_settle`] it picks the goal
    /// frame from the pelvis's horizontal distance to the goal.
    pub interact_speed: f32,
    /// Frames a sit/lie takes beyond the approach (turning round, lowering the body).
    pub interact_settle: usize,
    /// Give the goal's keyframe joints ([`PlannedGoal::Interact::keyframe`]) to the
    /// ControlNet at the goal frame.
    pub keyframe_hints: bool,
    /// Multiplier of the guidance step scale per action ([`Action::index`] order), on top of
    /// the sampler's step-mass match ([`GuidanceConfig::match_mass`], which makes a few-step
    /// sampler move `mu` as far in total as the original 1000-step, 10-iteration DIP
    /// sampler: about 34x for the shipped 8-step student with 2 iterations).
    pub guidance_scale: [f32; 3],
    /// Keyframe inpainting of a sit/lie: the goal pelvis (the translation of the pose) is
    /// inpainted at this many frames from the goal frame on, while `t > t_inpaint` (as the
    /// history is); 0: off.
    pub keyframe_inpaint_frames: usize,
    /// Pelvis hints of a sit/lie between the history and the goal frame, every this many
    /// frames (0: none), on the smoothstep blend from the last history pelvis to the goal.
    pub approach_hint_every: usize,
    /// When a walk's goal is within reach of a chunk: pelvis hints at the goal every this
    /// many frames after the goal frame (standing there; 0: none).
    pub walk_stop_hint_every: usize,
    /// Inpainting of the history is active while `t > t_inpaint`.
    pub t_inpaint: i32,
    /// Guidance (mode, iterations, step scale).
    pub guidance: GuidanceConfig,
    /// Reward weights per action, in [`Action::index`] order.
    pub weights: [RewardWeights; 3],
    /// Seed of the sampler's noise (same seed, same motion).
    pub seed: u64,
    /// Compute the per-sub-task contact and penetration metrics (whole-body SDF over every
    /// frame: 30-190 ms a chunk here). A live producer turns them off: the records then
    /// hold NaN for those three and the pose is ready that much sooner.
    pub metrics: bool,
}

impl Default for HorizonConfig {
    fn default() -> Self {
        Self {
            history_frames: MAX_HISTORY,
            max_chunks: 4,
            walk_speed: 1.2,
            reach_tolerance: 0.2,
            interact_tolerance: 0.3,
            interact_frames: 40,
            interact_speed: 0.6,
            interact_settle: 60,
            keyframe_hints: true,
            guidance_scale: [1.0, 0.1, 0.1],
            keyframe_inpaint_frames: 0,
            approach_hint_every: 0,
            walk_stop_hint_every: 0,
            t_inpaint: 49,
            guidance: GuidanceConfig::dip(),
            weights: Action::ALL.map(|a| RewardWeights {
                // The paper's acceleration weight, in this crate's m/s^2 units, is 300x the
                // goal term on the shipped (jittery) prior and diverges once the guidance
                // budget is matched (docs/demo.md): off for sit and lie.
                smoothness: 0.0,
                ..RewardWeights::for_action(a)
            }),
            seed: 0,
            metrics: true,
        }
    }
}

/// Why a sub-task failed.
#[derive(Debug, Clone, PartialEq)]
pub enum FailReason {
    /// The goal was not reached within the chunk limit.
    ChunkLimit {
        /// Chunks used.
        chunks: usize,
        /// Goal distance at the end (m).
        distance: f32,
    },
}

impl std::fmt::Display for FailReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FailReason::ChunkLimit { chunks, distance } => write!(
                f,
                "goal not reached after {chunks} chunks ({distance:.2} m away)"
            ),
        }
    }
}

/// How a sub-task ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Its goal was reached.
    Reached,
    /// It failed.
    Failed(FailReason),
}

impl Outcome {
    /// Whether the goal was reached.
    pub fn success(&self) -> bool {
        matches!(self, Outcome::Reached)
    }
}

/// Results of one sub-task (see the module doc for the metrics).
#[derive(Debug, Clone, PartialEq)]
pub struct SubTaskRecord {
    /// The sub-task's label.
    pub label: String,
    /// Its action.
    pub action: Action,
    /// First output frame of the sub-task.
    pub start_frame: usize,
    /// Frames it added.
    pub frames: usize,
    /// `frames / fps` (s).
    pub time_s: f32,
    /// Chunks sampled.
    pub chunks: usize,
    /// Goal distance at its last frame (m; xy for walk, 3D pelvis for sit/lie).
    pub goal_distance: f32,
    /// DIMOS contact score (0..1).
    pub contact: f32,
    /// Mean over frames of the per-frame penetration sum (m).
    pub penetration_mean: f32,
    /// Max over frames of the per-frame penetration sum (m).
    pub penetration_max: f32,
    /// Largest pelvis displacement between consecutive frames (m; 0.03 is 1.2 m/s): shows
    /// jumps (the prior's token seams, chunk seams) that no other metric shows.
    pub max_step: f32,
    /// How it ended.
    pub outcome: Outcome,
}

/// What one chunk did, with its stage times.
#[derive(Debug, Clone, PartialEq)]
pub struct ChunkRecord {
    /// Index of its sub-task.
    pub subtask: usize,
    /// Frames it appended to the output (after the overlap).
    pub frames_added: usize,
    /// Its goal in the world frame (pelvis xy for walk, pelvis for sit/lie).
    pub target: Vec3,
    /// Sampler counters and times.
    pub sample: SampleStats,
    /// Whole sampling call (denoise + guidance + rewards).
    pub sample_time: Duration,
    /// Conditioning: FK of the history, canonical frame, hints, inpainting.
    pub condition_time: Duration,
    /// Back to world and blending.
    pub blend_time: Duration,
    /// Largest pelvis step (m) between consecutive frames from the last kept history frame
    /// through the blended overlap to the first new frame (the seam).
    pub seam_step: f32,
    /// Goal distance at the chunk's last kept frame (m; as [`SubTaskRecord::goal_distance`]).
    pub end_distance: f32,
    /// The chunk's goal frame (canonical chunk frame index: walk, the hint frame; sit/lie,
    /// the first frame the goal acts on).
    pub goal_frame: usize,
    /// The rewards of the chosen sample (unweighted terms and the weighted total; all zero
    /// when [`HorizonConfig::metrics`] is off).
    pub rewards: crate::reward::RewardBreakdown,
}

/// The whole output: world-frame poses at [`FPS`] and the records.
#[derive(Debug, Clone, PartialEq)]
pub struct HorizonOutput {
    /// World-frame 69-D poses, `frames * 69` (the start poses first).
    pub poses: Vec<f32>,
    /// Frame rate of `poses`.
    pub fps: f32,
    /// One record per sub-task, in order.
    pub subtasks: Vec<SubTaskRecord>,
    /// One record per chunk, in order.
    pub chunks: Vec<ChunkRecord>,
    /// Per-frame penetration (sum over the body's vertices of `|min(SDF, 0)|`, m) of every
    /// sub-task frame; 0 for the start poses.
    pub penetration: Vec<f32>,
    /// Time computing the metrics.
    pub metrics_time: Duration,
}

impl HorizonOutput {
    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.poses.len() / POSE_DIM
    }
}

/// A [`SceneField`] seen from a chunk's canonical frame: points are moved to the world by
/// `to_world`, and gradients rotated back, so values and gradients are exact.
#[derive(Debug)]
pub struct CanonicalField<'a, F: SceneField + ?Sized> {
    inner: &'a F,
    to_world: RigidZ,
    to_canon: RigidZ,
    scratch: RefCell<Vec<Vec3>>,
}

impl<'a, F: SceneField + ?Sized> CanonicalField<'a, F> {
    /// The field `inner` (world frame) in the frame that `world_to_canon` maps the world to.
    pub fn new(inner: &'a F, world_to_canon: RigidZ) -> Self {
        Self {
            inner,
            to_world: world_to_canon.inverse(),
            to_canon: world_to_canon,
            scratch: RefCell::new(Vec::new()),
        }
    }
}

impl<F: SceneField + ?Sized> SceneField for CanonicalField<'_, F> {
    fn sdf(&self, p: Vec3) -> f32 {
        self.inner.sdf(self.to_world.apply_point(p))
    }

    fn sdf_grad(&self, p: Vec3) -> (f32, Vec3) {
        let (d, g) = self.inner.sdf_grad(self.to_world.apply_point(p));
        (d, self.to_canon.rotation() * g)
    }

    fn floor_height(&self) -> f32 {
        // Rotation is about z: heights shift by the translation only.
        self.inner.floor_height() + self.to_canon.t.z
    }

    fn sdf_batch(&self, points: &[Vec3], out_d: &mut [f32], out_g: &mut [Vec3]) {
        assert!(out_d.len() >= points.len() && out_g.len() >= points.len());
        let mut w = self.scratch.borrow_mut();
        w.clear();
        w.extend(points.iter().map(|&p| self.to_world.apply_point(p)));
        self.inner.sdf_batch(&w, out_d, out_g);
        let r = self.to_canon.rotation();
        for g in out_g[..points.len()].iter_mut() {
            *g = r * *g;
        }
    }
}

/// The long-horizon loop for one body (rewards, FK and metric point sets built once).
#[derive(Debug)]
pub struct Horizon {
    cfg: HorizonConfig,
    rewards: [Rewards; 3],
    fk: ForwardKinematics,
    rest_pelvis: Vec3,
    stand_height: f32,
    mesh: PointSet,
}

/// Foot joints of the contact metric.
const FOOT_JOINTS: [usize; 4] = [
    joint::LEFT_ANKLE,
    joint::RIGHT_ANKLE,
    joint::LEFT_FOOT,
    joint::RIGHT_FOOT,
];

fn finite(v: &[f32]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl Horizon {
    /// Prepares the loop for `body` with `cfg`.
    ///
    /// # Errors
    /// [`HorizonError::Input`] for a configuration out of range; [`HorizonError::Reward`] if
    /// the body lacks a contact vertex set.
    pub fn new(body: &BodyModel, cfg: HorizonConfig) -> Result<Self, HorizonError> {
        if cfg.history_frames == 0 || cfg.history_frames > MAX_HISTORY {
            return Err(HorizonError::Input(format!(
                "history_frames {} outside 1..={MAX_HISTORY}",
                cfg.history_frames
            )));
        }
        if cfg.max_chunks == 0 {
            return Err(HorizonError::Input("max_chunks must be >= 1".into()));
        }
        if !(cfg.walk_speed.is_finite() && cfg.walk_speed > 0.0) {
            return Err(HorizonError::Input(format!(
                "walk_speed {} must be finite and > 0",
                cfg.walk_speed
            )));
        }
        let mut rewards = Vec::with_capacity(3);
        for a in Action::ALL {
            rewards.push(Rewards::new(body, cfg.weights[a.index()])?);
        }
        let rewards: [Rewards; 3] = rewards
            .try_into()
            .map_err(|_| HorizonError::Input("three reward sets".into()))?;
        let fk = ForwardKinematics::new(body);
        let rest_pelvis = body.rest_joints[joint::PELVIS];
        let min_z = body
            .vertices
            .iter()
            .map(|v| v.z)
            .fold(f32::INFINITY, f32::min);
        let mesh = PointSet::from_vertices(body, 0..body.vertices.len() as u32);
        Ok(Self {
            cfg,
            rewards,
            fk,
            rest_pelvis,
            stand_height: rest_pelvis.z - min_z,
            mesh,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &HorizonConfig {
        &self.cfg
    }

    /// The pelvis height above the floor of the body standing in its rest pose (m).
    pub fn stand_height(&self) -> f32 {
        self.stand_height
    }

    /// The rest pose standing on the floor at `(xy, floor)`, facing `yaw` (radians about z;
    /// 0 faces +y), as one 69-D frame.
    pub fn standing_pose(&self, xy: Vec2, floor: f32, yaw: f32) -> Vec<f32> {
        let mut f = vec![0.0f32; POSE_DIM];
        let pelvis = Vec3::new(xy.x, xy.y, floor + self.stand_height);
        crate::motion::pose::set_trans(&mut f, pelvis - self.rest_pelvis);
        let turn = RigidZ { yaw, t: Vec3::ZERO };
        // Turn about the pelvis: move it to the origin, turn, move back.
        let to0 = RigidZ {
            yaw: 0.0,
            t: -pelvis,
        };
        let back = RigidZ {
            yaw: 0.0,
            t: pelvis,
        };
        to0.then(&turn)
            .then(&back)
            .apply_frame(&mut f, self.rest_pelvis);
        f
    }

    /// Runs `tasks` from the `start` poses (world frame, `>= 1` frames of 69 values) with the
    /// denoiser `den` and schedule `sched` (normalisation `norm`) in the world field `scene`.
    ///
    /// # Errors
    /// [`HorizonError::Input`] for empty/ragged/non-finite start poses or goals;
    /// [`HorizonError::Canonical`] when a chunk's first pose has no canonical frame;
    /// [`HorizonError::Sample`] when the sampler or denoiser fails.
    pub fn run<D: Denoiser + ?Sized, F: SceneField + ?Sized>(
        &self,
        den: &mut D,
        sched: &Schedule,
        norm: &Normalizer,
        scene: &F,
        start: &[f32],
        tasks: &[PlannedSubTask],
    ) -> Result<HorizonOutput, HorizonError> {
        if start.is_empty() || start.len() % POSE_DIM != 0 || !finite(start) {
            return Err(HorizonError::Input(format!(
                "start poses: {} values, need whole finite 69-D frames (>= 1)",
                start.len()
            )));
        }
        for (i, t) in tasks.iter().enumerate() {
            let ok = match &t.goal {
                PlannedGoal::Walk { waypoints } => {
                    !waypoints.is_empty() && waypoints.iter().all(|w| w.is_finite())
                }
                PlannedGoal::Interact {
                    pelvis,
                    facing,
                    keyframe,
                } => {
                    pelvis.is_finite()
                        && facing.is_none_or(|f| f.is_finite())
                        && keyframe
                            .iter()
                            .all(|(j, p)| *j < NUM_JOINTS && p.is_finite())
                }
            };
            if !ok {
                return Err(HorizonError::Input(format!(
                    "sub-task {i} ({}): goal has no waypoint, a non-finite value or a bad joint",
                    t.label
                )));
            }
        }
        let shape = den.shape();
        let frames = shape.frames;
        let h_max = self.cfg.history_frames.min(frames - 1);
        let mut sampler = Sampler::new(shape);
        let mut rng = Pcg32::new(self.cfg.seed, 0x0d1b);
        let mut poses = start.to_vec();
        let mut chunk = vec![0.0f32; frames * POSE_DIM];
        let mut st = FkState::with_capacity(frames);
        let mut out_sub = Vec::with_capacity(tasks.len());
        let mut out_chunks = Vec::new();
        let mut metrics_time = Duration::ZERO;
        let mut pen_frames = vec![0.0f32; start.len() / POSE_DIM];
        let reach = self.cfg.walk_speed * (frames - h_max) as f32 / FPS;
        let floor_w = scene.floor_height();

        for (si, task) in tasks.iter().enumerate() {
            let start_frame = poses.len() / POSE_DIM;
            let mut next_wp = 0usize;
            let mut outcome = None;
            let mut chunks_used = 0;
            let mut distance = f32::INFINITY;
            while chunks_used < self.cfg.max_chunks {
                let t_cond = Instant::now();
                let len = poses.len() / POSE_DIM;
                let h = h_max.min(len);
                let first = len - h;
                // World joints of the history tail; the canonical frame of its first frame.
                self.fk.forward(&poses[first * POSE_DIM..], &mut st);
                let tail_joints_w: Vec<Vec3> = st.joints().to_vec();
                let mut tf =
                    RigidZ::from_joints(&tail_joints_w[..NUM_JOINTS]).map_err(|source| {
                        HorizonError::Canonical {
                            chunk: out_chunks.len(),
                            source,
                        }
                    })?;
                // The training clips keep the floor at z = 0 (xy translation + yaw only,
                // training/DATASET.md): the canonical frame moves the world floor to z = 0,
                // not the pelvis. With the pelvis at z = 0 the prior lifts the body by its
                // standing height every chunk (measured: 4 m up after 3 chunks).
                tf.t.z = -floor_w;
                let mut tail_c = poses[first * POSE_DIM..].to_vec();
                tf.apply_clip(&mut tail_c, self.rest_pelvis);
                let mut hist_joints = tail_joints_w.clone();
                tf.apply_vec3s(&mut hist_joints);
                let hist_pelvis: Vec<[f32; 3]> = (0..h)
                    .map(|f| hist_joints[f * NUM_JOINTS + joint::PELVIS].to_array())
                    .collect();
                let pelvis_now = tail_joints_w[(h - 1) * NUM_JOINTS + joint::PELVIS];

                // The chunk's goal, world then canonical.
                let mut pin: Option<(usize, Vec3)> = None;
                let (goal_c, hint_goal, target_w, goal_frame_c) = match &task.goal {
                    PlannedGoal::Walk { waypoints } => {
                        let (wi, tw) =
                            pick_waypoint(waypoints, next_wp, pelvis_now.truncate(), reach);
                        next_wp = wi;
                        let tc = tf.apply_point(tw.extend(floor_w)).truncate();
                        let start_c = hist_pelvis
                            .last()
                            .map(|p| Vec2::new(p[0], p[1]))
                            .unwrap_or(Vec2::ZERO);
                        let d = tc - start_c;
                        let hint_xy = if d.length() > reach {
                            start_c + d * (reach / d.length())
                        } else {
                            tc
                        };
                        let g = goal_frame(start_c, hint_xy, self.cfg.walk_speed, FPS, frames, h);
                        let z = floor_w + self.stand_height + tf.t.z;
                        let mut hints = vec![JointGoal {
                            frame: g,
                            joint: joint::PELVIS,
                            position: [hint_xy.x, hint_xy.y, z],
                        }];
                        // The walk's end within reach: stand there for the rest of the chunk.
                        let every = self.cfg.walk_stop_hint_every;
                        let last_wp = waypoints[waypoints.len() - 1];
                        if every > 0 && tw == last_wp && d.length() <= reach {
                            let mut f = g + every;
                            while f < frames {
                                hints.push(JointGoal {
                                    frame: f,
                                    joint: joint::PELVIS,
                                    position: [hint_xy.x, hint_xy.y, z],
                                });
                                f += every;
                            }
                        }
                        (
                            Goal::Reach {
                                target: tc,
                                speed: self.cfg.walk_speed,
                            },
                            hints,
                            tw.extend(floor_w),
                            g,
                        )
                    }
                    PlannedGoal::Interact {
                        pelvis,
                        facing,
                        keyframe,
                    } => {
                        let pc = tf.apply_point(*pelvis);
                        let fc = facing.map(|f| tf.rotation() * f);
                        let from = hist_joints[(h - 1) * NUM_JOINTS + joint::PELVIS];
                        let g = self.interact_goal_frame(from, pc, frames, h);
                        let k = frames - g;
                        pin = Some((g, pc));
                        let mut hints = vec![JointGoal {
                            frame: frames - 1,
                            joint: joint::PELVIS,
                            position: pc.to_array(),
                        }];
                        if g > h && g < frames - 1 {
                            hints.push(JointGoal {
                                frame: g,
                                joint: joint::PELVIS,
                                position: pc.to_array(),
                            });
                        }
                        let every = self.cfg.approach_hint_every;
                        if every > 0 && g > h {
                            let mut f = h + every;
                            while f < g {
                                let u = (f - h + 1) as f32 / (g - h + 1) as f32;
                                let w = u * u * (3.0 - 2.0 * u);
                                hints.push(JointGoal {
                                    frame: f,
                                    joint: joint::PELVIS,
                                    position: from.lerp(pc, w).to_array(),
                                });
                                f += every;
                            }
                        }
                        if self.cfg.keyframe_hints && g >= h {
                            for &(j, p) in keyframe.iter().filter(|(j, _)| *j != joint::PELVIS) {
                                hints.push(JointGoal {
                                    frame: g,
                                    joint: j,
                                    position: tf.apply_point(p).to_array(),
                                });
                            }
                        }
                        (
                            Goal::Interact {
                                pelvis: pc,
                                facing: fc,
                                frames: k,
                            },
                            hints,
                            *pelvis,
                            g,
                        )
                    }
                };

                let mut cond = Conditioning::new(&shape, task.action.index() as i32);
                let mut inpaint = Inpaint::new(&shape, self.cfg.t_inpaint);
                for b in 0..shape.batch {
                    cond.set_hints(&shape, b, &hist_pelvis, &hint_goal)?;
                    inpaint.set_frames(&shape, norm, b, 0, &tail_c)?;
                }
                if let Some((g, pc)) = pin.filter(|_| self.cfg.keyframe_inpaint_frames > 0) {
                    let t = pc - self.rest_pelvis;
                    let (mean, std) = (norm.mean(), norm.std());
                    let end = (g + self.cfg.keyframe_inpaint_frames).min(frames);
                    for b in 0..shape.batch {
                        for f in g.max(h)..end {
                            for (d, v) in crate::motion::pose::TRANS.zip(t.to_array()) {
                                let i = (b * frames + f) * POSE_DIM + d;
                                inpaint.values[i] = (v - mean[d]) / std[d];
                                inpaint.mask[i] = 1.0;
                            }
                        }
                    }
                }
                cond.inpaint = Some(inpaint);
                let field = CanonicalField::new(scene, tf);
                let rtask = RewardTask {
                    action: task.action,
                    history: &hist_joints,
                    goal: goal_c,
                };
                let mut reward =
                    SceneReward::new(&self.rewards[task.action.index()], rtask, &field, frames);
                // The per-action multiplier; the sampler applies the step-mass match.
                let mut guidance = self.cfg.guidance;
                guidance.scale *= self.cfg.guidance_scale[task.action.index()];
                let condition_time = t_cond.elapsed();

                let t_s = Instant::now();
                let stats = sampler.sample(
                    den,
                    sched,
                    norm,
                    &cond,
                    &guidance,
                    &mut reward,
                    Noise::Seeded(&mut rng),
                )?;
                let best = if shape.batch > 1 {
                    sampler.best_of_n(norm, &mut reward).index
                } else {
                    0
                };
                let sample_time = t_s.elapsed();

                let t_b = Instant::now();
                sampler.result_poses(norm, best, &mut chunk);
                // The chosen sample's reward terms, for the record (a diagnostic like the
                // metrics: skipped with them, e.g. by a live producer).
                let rewards = if self.cfg.metrics {
                    // Every term, zero-weight ones included (a gradient call skips those).
                    reward.breakdown(&chunk)
                } else {
                    crate::reward::RewardBreakdown::default()
                };
                tf.inverse().apply_clip(&mut chunk, self.rest_pelvis);
                let tail_w = poses[first * POSE_DIM..].to_vec();
                blend_overlap(&tail_w, &mut chunk, h);
                // Where the chunk ends for this sub-task: a walk stops where it reaches its goal.
                self.fk.forward(&chunk, &mut st);
                let pel = |f: usize| st.joints()[f * NUM_JOINTS + joint::PELVIS];
                let mut keep = frames;
                let reached = match &task.goal {
                    PlannedGoal::Walk { waypoints } => {
                        let goal = waypoints[waypoints.len() - 1];
                        match (h..frames).find(|&f| {
                            (pel(f).truncate() - goal).length() < self.cfg.reach_tolerance
                        }) {
                            Some(f) => {
                                keep = f + 1;
                                distance = (pel(f).truncate() - goal).length();
                                true
                            }
                            None => {
                                distance = (pel(frames - 1).truncate() - goal).length();
                                false
                            }
                        }
                    }
                    PlannedGoal::Interact { pelvis, .. } => {
                        distance = (pel(frames - 1) - *pelvis).length();
                        distance < self.cfg.interact_tolerance
                    }
                };
                if !finite(&chunk[..keep * POSE_DIM]) {
                    return Err(HorizonError::Input(format!(
                        "chunk {} of sub-task {si} ({}) is not finite",
                        out_chunks.len(),
                        task.label
                    )));
                }
                // Seam: last history frame before the overlap, the overlap, the first new frame.
                let mut seam_step = 0.0f32;
                let mut prev = if first > 0 {
                    self.fk
                        .forward(&poses[(first - 1) * POSE_DIM..first * POSE_DIM], &mut st);
                    let p0 = st.joints()[joint::PELVIS];
                    self.fk.forward(&chunk, &mut st);
                    Some(p0)
                } else {
                    None
                };
                for f in 0..(h + 1).min(keep) {
                    let p = st.joints()[f * NUM_JOINTS + joint::PELVIS];
                    if let Some(q) = prev {
                        seam_step = seam_step.max((p - q).length());
                    }
                    prev = Some(p);
                }
                poses.truncate(first * POSE_DIM);
                poses.extend_from_slice(&chunk[..keep * POSE_DIM]);
                let blend_time = t_b.elapsed();
                out_chunks.push(ChunkRecord {
                    subtask: si,
                    frames_added: keep - h,
                    target: target_w,
                    sample: stats,
                    sample_time,
                    condition_time,
                    blend_time,
                    seam_step,
                    end_distance: distance,
                    goal_frame: goal_frame_c,
                    rewards,
                });
                chunks_used += 1;
                if reached {
                    outcome = Some(Outcome::Reached);
                    break;
                }
            }
            let outcome = outcome.unwrap_or(Outcome::Failed(FailReason::ChunkLimit {
                chunks: chunks_used,
                distance,
            }));
            let t_m = Instant::now();
            let end = poses.len() / POSE_DIM;
            let (contact, pen_mean, pen_max, max_step) = if self.cfg.metrics {
                self.metrics(
                    &poses[start_frame * POSE_DIM..],
                    scene,
                    &mut st,
                    &mut pen_frames,
                )
            } else {
                (f32::NAN, f32::NAN, f32::NAN, f32::NAN)
            };
            metrics_time += t_m.elapsed();
            out_sub.push(SubTaskRecord {
                label: task.label.clone(),
                action: task.action,
                start_frame,
                frames: end - start_frame,
                time_s: (end - start_frame) as f32 / FPS,
                chunks: chunks_used,
                goal_distance: distance,
                contact,
                penetration_mean: pen_mean,
                penetration_max: pen_max,
                max_step,
                outcome,
            });
        }
        Ok(HorizonOutput {
            poses,
            fps: FPS,
            subtasks: out_sub,
            chunks: out_chunks,
            penetration: pen_frames,
            metrics_time,
        })
    }

    /// The guidance step scale the sampler ends up using for `action` with `sched`: the
    /// configured scale, times the action's [`HorizonConfig::guidance_scale`], times the
    /// step-mass match when [`GuidanceConfig::match_mass`] is on.
    pub fn guidance_scale(&self, sched: &Schedule, action: Action) -> f32 {
        let mut g = self.cfg.guidance;
        g.scale *= self.cfg.guidance_scale[action.index()];
        g.resolved(sched).scale
    }

    /// The first frame a sit/lie goal acts on: `h` (the first frame after the history) plus
    /// the approach time (horizontal pelvis distance `from -> to` at
    /// [`HorizonConfig::interact_speed`]) plus [`HorizonConfig::interact_settle`], at the
    /// latest `frames - interact_frames` (and never before `h`).
    fn interact_goal_frame(&self, from: Vec3, to: Vec3, frames: usize, h: usize) -> usize {
        let last = frames - 1;
        let lo = h.min(last);
        let hold = self.cfg.interact_frames.clamp(1, frames);
        let latest = (frames - hold).max(lo);
        let d = (to - from).truncate().length();
        let v = self.cfg.interact_speed;
        let g = lo as f32 + d / v * FPS + self.cfg.interact_settle as f32;
        if g.is_finite() && v > 0.0 {
            (g.round() as usize).clamp(lo, latest)
        } else {
            latest
        }
    }

    /// DIMOS contact score and penetration mean/max over `clip` (see the module doc); the
    /// per-frame penetration is appended to `per_frame`.
    fn metrics<F: SceneField + ?Sized>(
        &self,
        clip: &[f32],
        scene: &F,
        st: &mut FkState,
        per_frame: &mut Vec<f32>,
    ) -> (f32, f32, f32, f32) {
        let n = clip.len() / POSE_DIM;
        if n == 0 {
            return (0.0, 0.0, 0.0, 0.0);
        }
        self.fk.forward(clip, st);
        let j = st.joints();
        let max_step = (1..n)
            .map(|f| {
                (j[f * NUM_JOINTS + joint::PELVIS] - j[(f - 1) * NUM_JOINTS + joint::PELVIS])
                    .length()
            })
            .fold(0.0f32, f32::max);
        let floor = scene.floor_height();
        let mut contact = 0.0f64;
        for f in 0..n {
            let v_min = if n < 2 {
                0.0
            } else {
                let (a, b) = if f + 1 < n { (f, f + 1) } else { (f - 1, f) };
                FOOT_JOINTS
                    .iter()
                    .map(|&k| (j[b * NUM_JOINTS + k] - j[a * NUM_JOINTS + k]).length() * FPS)
                    .fold(f32::INFINITY, f32::min)
            };
            let h_min = FOOT_JOINTS
                .iter()
                .map(|&k| j[f * NUM_JOINTS + k].z - floor)
                .fold(f32::INFINITY, f32::min);
            contact += f64::from(
                (-(v_min - 0.075).max(0.0)).exp() * (-(h_min.abs() - 0.05).max(0.0)).exp(),
            );
        }
        let np = self.mesh.len();
        let mut pts = vec![Vec3::ZERO; np];
        let mut d = vec![0.0f32; np];
        let mut g = vec![Vec3::ZERO; np];
        let (mut sum, mut max) = (0.0f64, 0.0f32);
        for f in 0..n {
            self.fk.skin_frame(st, f, &self.mesh, &mut pts);
            scene.sdf_batch(&pts, &mut d, &mut g);
            let p: f32 = d.iter().map(|&x| (-x).max(0.0)).sum();
            per_frame.push(p);
            sum += f64::from(p);
            max = max.max(p);
        }
        (
            (contact / n as f64) as f32,
            (sum / n as f64) as f32,
            max,
            max_step,
        )
    }
}

/// The waypoint a chunk aims at. From `next` on, waypoints the body has passed are skipped
/// (within 0.3 m, or the following waypoint is nearer to `pos` than to the waypoint); of the
/// rest, the farthest whose path length from `pos` is within `reach`, else the first one.
/// Returns the index of the first waypoint not yet passed and the chosen position.
fn pick_waypoint(waypoints: &[Vec2], next: usize, pos: Vec2, reach: f32) -> (usize, Vec2) {
    let last = waypoints.len() - 1;
    let mut i = next.min(last);
    while i < last
        && ((waypoints[i] - pos).length() < 0.3
            || (waypoints[i + 1] - pos).length() < (waypoints[i + 1] - waypoints[i]).length())
    {
        i += 1;
    }
    let mut best = i;
    let mut along = (waypoints[i] - pos).length();
    for k in i + 1..=last {
        along += (waypoints[k] - waypoints[k - 1]).length();
        if along > reach {
            break;
        }
        best = k;
    }
    (i, waypoints[best])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diffusion::denoiser::{DenoiserError, DenoiserInput, DenoiserShape};
    use crate::diffusion::mock::MockDenoiser;
    use crate::motion::pose;
    use crate::reward::field::BoxRoomField;

    #[test]
    fn pick_waypoint_takes_the_farthest_within_reach() {
        let w = [
            Vec2::new(1.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(8.0, 0.0),
        ];
        let (i, p) = pick_waypoint(&w, 0, Vec2::ZERO, 4.5);
        assert_eq!((i, p), (0, Vec2::new(2.0, 0.0)));
        // Standing on the second waypoint: both are passed, the goal is next.
        let (i, p) = pick_waypoint(&w, 0, Vec2::new(1.9, 0.0), 4.5);
        assert_eq!((i, p), (2, Vec2::new(8.0, 0.0)));
    }

    #[test]
    fn horizon_guidance_scale_is_the_step_mass_match_times_the_action_multiplier() {
        // Reference computed independently with numpy (cosine schedule, s = 0.008, betas
        // clipped at 0.999, posterior variance, 10 * sum_{t >= 10} max(var, 0.01)): 179.83.
        let r = GuidanceConfig::original_step_mass();
        assert!((r - 179.83).abs() < 0.1, "{r}");
        // The 8-step respaced schedule with 2 iterations: sum by hand.
        let s = Schedule::respaced(8, 1000).expect("schedule");
        let g = GuidanceConfig::dip();
        let manual: f64 = 2.0
            * s.steps()
                .iter()
                .map(|st| st.variance.max(0.01))
                .sum::<f64>();
        let b = GuidanceConfig {
            match_mass: false,
            ..g
        }
        .step_mass(&s);
        assert!((b - manual).abs() < 1e-9, "{b} vs {manual}");
        assert!((r / b - 34.0).abs() < 2.0, "ratio {}", r / b);
        // No iterations: nothing guided; the horizon then keeps the configured scale.
        let none = GuidanceConfig { iterations: 0, ..g };
        let hz = horizon(1, none);
        assert_eq!(hz.guidance_scale(&s, Action::Locomotion), none.scale);
        let hz = horizon(1, g);
        let want = (r / b) as f32 * g.scale;
        assert!((hz.guidance_scale(&s, Action::Locomotion) - want).abs() < 1e-4 * want);
        assert!((hz.guidance_scale(&s, Action::Sit) - 0.1 * want).abs() < 1e-4 * want);
        // Without the match the multiplier alone.
        let plain = GuidanceConfig {
            match_mass: false,
            ..g
        };
        let hz = horizon(1, plain);
        assert!((hz.guidance_scale(&s, Action::Sit) - 0.1 * g.scale).abs() < 1e-7);
    }

    #[test]
    fn pick_waypoint_beyond_reach_gives_the_next_one() {
        let w = [Vec2::new(10.0, 0.0), Vec2::new(20.0, 0.0)];
        let (i, p) = pick_waypoint(&w, 0, Vec2::ZERO, 4.5);
        assert_eq!((i, p), (0, Vec2::new(10.0, 0.0)));
    }

    fn room() -> BoxRoomField {
        BoxRoomField {
            min: Vec3::new(-20.0, -20.0, 0.0),
            max: Vec3::new(20.0, 20.0, 3.0),
        }
    }

    #[test]
    fn canonical_field_equals_the_world_field_and_its_gradient_matches_finite_differences() {
        let world = BoxRoomField {
            min: Vec3::new(-1.0, -2.0, 0.0),
            max: Vec3::new(3.0, 2.5, 2.5),
        };
        let tf = RigidZ {
            yaw: 0.7,
            t: Vec3::new(-1.2, 0.4, -0.9),
        };
        let c = CanonicalField::new(&world, tf);
        assert!((c.floor_height() - (0.0 - 0.9)).abs() < 1e-6);
        let eps = 1e-3;
        for pw in [
            Vec3::new(0.5, 0.3, 0.4),
            Vec3::new(2.8, -1.7, 1.0),
            Vec3::new(-1.4, 0.2, 1.2),
        ] {
            let pc = tf.apply_point(pw);
            assert!((c.sdf(pc) - world.sdf(pw)).abs() < 1e-5);
            let (_, g) = c.sdf_grad(pc);
            for ax in 0..3 {
                let mut e = Vec3::ZERO;
                e[ax] = eps;
                let fd = (c.sdf(pc + e) - c.sdf(pc - e)) / (2.0 * eps);
                assert!(
                    (fd - g[ax]).abs() < 1e-2,
                    "{pw} axis {ax}: fd {fd} vs {}",
                    g[ax]
                );
            }
            let mut d = [0.0];
            let mut gb = [Vec3::ZERO];
            c.sdf_batch(&[pc], &mut d, &mut gb);
            assert!((d[0] - c.sdf(pc)).abs() < 1e-6 && (gb[0] - g).length() < 1e-6);
        }
    }

    /// A prior that always walks straight ahead (+y in the canonical frame) at `speed` m/s,
    /// whatever it is given (identity normalisation; its VJP is 0).
    #[derive(Debug)]
    struct Walker {
        shape: DenoiserShape,
        clip: Vec<f32>,
    }

    impl Walker {
        fn new(speed: f32) -> Self {
            let shape = DenoiserShape::dip(1);
            let body = BodyModel::embedded();
            let rest = body.rest_joints[joint::PELVIS];
            // Canonical frame: floor at z = 0, so the pelvis walks at its standing height:
            // the rest pose with its soles (lowest mesh vertex) on the floor, as the dataset
            // puts its floor (lowest foot joint at its rest height, docs/dataset.md) and as
            // `Horizon::stand_height` measures it. (Measuring from the lowest JOINT instead put
            // the toe-base joints on the floor, 1.65 cm too low: the offset the test saw.)
            let min_z = body
                .vertices
                .iter()
                .map(|v| v.z)
                .fold(f32::INFINITY, f32::min);
            let stand = rest.z - min_z;
            let mut clip = vec![0.0; shape.motion_len()];
            for (f, fr) in clip.chunks_exact_mut(POSE_DIM).enumerate() {
                pose::set_trans(fr, Vec3::new(0.0, speed * f as f32 / FPS, stand) - rest);
            }
            Self { shape, clip }
        }
    }

    impl Denoiser for Walker {
        fn shape(&self) -> DenoiserShape {
            self.shape
        }
        fn x0(&mut self, input: &DenoiserInput<'_>, out: &mut [f32]) -> Result<(), DenoiserError> {
            input.check(&self.shape)?;
            out.copy_from_slice(&self.clip);
            Ok(())
        }
        fn x0_vjp(
            &mut self,
            input: &DenoiserInput<'_>,
            _v: &[f32],
            out_x0: &mut [f32],
            out_grad: &mut [f32],
        ) -> Result<(), DenoiserError> {
            input.check(&self.shape)?;
            out_x0.copy_from_slice(&self.clip);
            out_grad.fill(0.0);
            Ok(())
        }
    }

    fn walk(label: &str, to: Vec2) -> PlannedSubTask {
        PlannedSubTask {
            label: label.into(),
            action: Action::Locomotion,
            goal: PlannedGoal::Walk {
                waypoints: vec![to],
            },
        }
    }

    fn horizon(max_chunks: usize, guidance: GuidanceConfig) -> Horizon {
        Horizon::new(
            BodyModel::embedded(),
            HorizonConfig {
                max_chunks,
                guidance,
                ..HorizonConfig::default()
            },
        )
        .expect("horizon")
    }

    fn pelvis_track(out: &HorizonOutput) -> Vec<Vec3> {
        let fk = ForwardKinematics::new(BodyModel::embedded());
        let mut st = FkState::with_capacity(out.frames());
        fk.forward(&out.poses, &mut st);
        (0..out.frames())
            .map(|f| st.joints()[f * NUM_JOINTS + joint::PELVIS])
            .collect()
    }

    #[test]
    fn sub_tasks_advance_when_reached_and_fail_after_the_chunk_limit() {
        let hz = horizon(2, GuidanceConfig::none());
        let sched = Schedule::respaced(4, 1000).expect("schedule");
        let norm = Normalizer::identity(POSE_DIM);
        // The body starts at (1, 2) facing +x (yaw -pi/2 turns +y onto +x).
        let start = hz.standing_pose(Vec2::new(1.0, 2.0), 0.0, -core::f32::consts::FRAC_PI_2);
        let tasks = [
            walk("near", Vec2::new(4.0, 2.0)),
            // 7.5 m further along +x: two chunks of ~4.5 m each.
            walk("far", Vec2::new(11.5, 2.0)),
            // To the side: the walker never turns.
            walk("side", Vec2::new(12.0, 8.0)),
        ];
        let out = hz
            .run(
                &mut Walker::new(1.2),
                &sched,
                &norm,
                &room(),
                &start,
                &tasks,
            )
            .expect("runs");
        let r = &out.subtasks;
        assert_eq!(r.len(), 3);
        assert_eq!(r[0].outcome, Outcome::Reached, "{:?}", r[0]);
        assert_eq!(r[0].chunks, 1);
        assert!(r[0].goal_distance < 0.2);
        // 2.8 m at 1.2 m/s is ~93 frames after the first.
        assert!(
            (r[0].frames as i32 - 93).abs() <= 2,
            "{} frames",
            r[0].frames
        );
        assert_eq!(r[1].outcome, Outcome::Reached, "{:?}", r[1]);
        assert_eq!(r[1].chunks, 2);
        match &r[2].outcome {
            Outcome::Failed(FailReason::ChunkLimit { chunks, distance }) => {
                assert_eq!(*chunks, 2);
                assert!(*distance > 1.0);
            }
            o => panic!("side walk should fail, got {o:?}"),
        }
        assert_eq!(out.chunks.len(), 5);
        let total: usize = r.iter().map(|s| s.frames).sum();
        assert_eq!(out.frames(), 1 + total);
        assert!((r[0].time_s - r[0].frames as f32 / 40.0).abs() < 1e-6);
        // The body really is where the records say.
        let track = pelvis_track(&out);
        let end0 = track[r[0].start_frame + r[0].frames - 1];
        assert!(
            (end0.truncate() - Vec2::new(4.0, 2.0)).length() < 0.2,
            "{end0}"
        );
        // Floor-at-zero canonical frames keep the walker at standing height (the old
        // pelvis-at-origin frames lifted it 0.9 m a chunk), to float precision.
        assert!(
            (end0.z - hz.stand_height()).abs() < 1e-3,
            "{end0} vs {}",
            hz.stand_height()
        );
    }

    #[test]
    fn chunk_seams_have_no_jump_and_everything_is_finite() {
        let hz = horizon(3, GuidanceConfig::none());
        let sched = Schedule::respaced(4, 1000).expect("schedule");
        let norm = Normalizer::identity(POSE_DIM);
        let start = hz.standing_pose(Vec2::new(0.0, 0.0), 0.0, 0.4);
        let out = hz
            .run(
                &mut Walker::new(1.2),
                &sched,
                &norm,
                &room(),
                &start,
                &[walk("far", Vec2::new(-50.0, 50.0))],
            )
            .expect("runs");
        assert_eq!(out.chunks.len(), 3);
        assert!(out.poses.iter().all(|x| x.is_finite()));
        let track = pelvis_track(&out);
        // 1.2 m/s at 40 fps is 0.03 m per frame; allow 50% for the blend.
        let step = 1.2 / 40.0;
        for w in track.windows(2) {
            let d = (w[1] - w[0]).length();
            assert!(d < 1.5 * step, "pelvis step {d} m");
        }
        for c in &out.chunks {
            assert!(c.seam_step < 1.5 * step, "seam {}", c.seam_step);
        }
        // Straight along the start's facing: yaw 0.4 turns +y by 0.4 rad.
        let dir = Vec2::new(-(0.4f32).sin(), (0.4f32).cos());
        let end = track[track.len() - 1].truncate();
        assert!((end.normalize() - dir).length() < 1e-2, "{end}");
        let r = &out.subtasks[0];
        assert!(r.contact.is_finite() && (0.0..=1.0).contains(&r.contact));
        assert!(r.penetration_mean.is_finite() && r.penetration_max >= r.penetration_mean);
    }

    #[test]
    fn guided_sit_with_the_mock_denoiser_stays_finite_and_fails_with_a_reason() {
        let hz = horizon(1, GuidanceConfig::dip());
        let sched = Schedule::respaced(4, 1000).expect("schedule");
        let norm = Normalizer::new(vec![0.0; POSE_DIM], vec![0.2; POSE_DIM]).expect("norm");
        let start = hz.standing_pose(Vec2::new(0.0, 0.0), 0.0, 0.0);
        let mut den = MockDenoiser::new(DenoiserShape::dip(1), 0.5, 0.3, 0.0);
        let out = hz
            .run(
                &mut den,
                &sched,
                &norm,
                &room(),
                &start,
                &[PlannedSubTask {
                    label: "sit far".into(),
                    action: Action::Sit,
                    goal: PlannedGoal::Interact {
                        pelvis: Vec3::new(30.0, 0.0, 0.5),
                        facing: Some(Vec3::Y),
                        keyframe: vec![(joint::LEFT_KNEE, Vec3::new(30.0, 0.4, 0.5))],
                    },
                }],
            )
            .expect("runs");
        assert!(out.poses.iter().all(|x| x.is_finite()));
        assert!(out.chunks[0].sample.guide.vjp_calls > 0);
        let r = &out.subtasks[0];
        assert!(matches!(r.outcome, Outcome::Failed(_)));
        assert!(r.goal_distance.is_finite() && r.goal_distance > 1.0);
        assert!(r.penetration_mean.is_finite() && r.contact.is_finite());
    }

    #[test]
    fn bad_inputs_are_errors_not_panics() {
        let hz = horizon(1, GuidanceConfig::none());
        let sched = Schedule::respaced(4, 1000).expect("schedule");
        let norm = Normalizer::identity(POSE_DIM);
        let mut w = Walker::new(1.0);
        let e = hz.run(&mut w, &sched, &norm, &room(), &[0.0; 10], &[]);
        assert!(matches!(e, Err(HorizonError::Input(_))));
        let start = hz.standing_pose(Vec2::ZERO, 0.0, 0.0);
        let bad = PlannedSubTask {
            label: "nowhere".into(),
            action: Action::Locomotion,
            goal: PlannedGoal::Walk { waypoints: vec![] },
        };
        let e = hz.run(&mut w, &sched, &norm, &room(), &start, &[bad]);
        assert!(matches!(e, Err(HorizonError::Input(m)) if m.contains("nowhere")));
        let cfg = HorizonConfig {
            history_frames: 11,
            ..HorizonConfig::default()
        };
        assert!(Horizon::new(BodyModel::embedded(), cfg).is_err());
    }
}
