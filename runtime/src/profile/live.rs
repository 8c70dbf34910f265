//! The live pose stream fed by the long-horizon producer.
//!
//! ```text
//!  LiveCommands::submit (any thread)     worker thread (drive)              display thread
//!    tasks -> slot, then epoch.bump() ->  LiveSource: resolve goals from  -> PoseStream::pose_at(t)
//!                                         the pose at `now`, one guided       at display rate
//!                                         chunk per request (Horizon::run
//!                                         on the last H frames), blended
//!                                         into its own history
//! ```
//!
//! [`LiveSource`] is a [`ChunkSource`]: each request makes ONE 160-frame chunk with
//! [`Horizon::run`] (one sub-task, one chunk) from the last `H` frames of the motion it has
//! made so far, so chunks continue each other exactly as in `dip demo` (history inpainting and
//! reward, power-space blending of the overlap). A chunk's frame 0 is the first overlap frame;
//! its start time is that frame's time, so the consumer switches inside the overlap, where
//! the two chunks agree.
//!
//! Timing rules (stream clock, seconds):
//! - Same command: the chunk starts at the time of its first overlap frame. When the motion
//!   made so far ends before `now + last chunk's production time` (the producer fell behind:
//!   the display is holding or will be), the history is re-timed to end then, so the next
//!   chunk starts about when it arrives (a hold, not a jump); the shift is counted as a stall.
//! - New command (epoch change): the history is cut at `now` (frames after it are queued
//!   motion of the old command, now dropped), goals are resolved from the pelvis there
//!   ([`crate::demo::resolve_tasks_with`] on the room's index, built once, with the room's
//!   start moved to it), and the first chunk starts at the
//!   tail's first frame: it is in the past when it arrives, so `pose_at` shows it at once,
//!   blending in from the displayed pose (the stream's blend window).
//!
//! A chunk being made when a newer command comes is abandoned at its next denoiser call
//! (the time to first pose then does not wait for a chunk nobody will see).
//!
//! Sub-tasks advance when [`Horizon::run`] reports the goal reached, or after
//! `max_chunks` chunks (a failure, recorded). The profiler gets every denoiser and VJP call
//! ([`ProfiledDenoiser`]), every reward SDF dispatch ([`ProfiledField`]), the blend and chunk
//! times, and one FK+VJP of each chunk's poses timed alone (as one reward call runs it),
//! after the chunk is queued.

use std::cell::RefCell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use dip::body::BodyModel;
use dip::body::skeleton::joint;
use dip::diffusion::denoiser::{Denoiser, DenoiserError, DenoiserInput, DenoiserShape};
use dip::diffusion::guidance::GuidanceConfig;
use dip::diffusion::schedule::{Normalizer, Schedule};
use dip::motion::pose::{self, FPS, POSE_DIM};
use dip::reward::field::BoxRoomField;
use dip::reward::field::SceneField;
use dip::reward::{Action, Goal, RewardPhases, RewardScratch, RewardTask, RewardWeights, Rewards};
use dip::task::SubTask;
use dip::task::horizon::{FailReason, Horizon, HorizonConfig, Outcome, PlannedSubTask};
use glam::{Vec2, Vec3};

use crate::demo::{DemoRoom, ProfiledDenoiser, resolve_tasks_with, room_index};
use crate::profile::{Profiler, Stage};
use crate::stream::{
    CHUNK_FRAMES, ChunkHeader, ChunkProducer, ChunkRequest, ChunkSource, CommandEpoch,
    MonotonicClock,
};
use dip::task::placement::RoomIndex;

/// Queue capacity of the live stream (holds 3 chunks: one shown, one queued, one being made).
pub const LIVE_QUEUE: usize = 4;

/// Error code: no command for the requested epoch.
pub const CODE_IDLE: u32 = 1;
/// Error code: the command's sub-tasks could not be resolved in the room.
pub const CODE_RESOLVE: u32 = 2;
/// Error code: the long-horizon loop failed on a chunk.
pub const CODE_HORIZON: u32 = 3;
/// Error code: the chunk budget is spent.
pub const CODE_BUDGET: u32 = 4;
/// Error code: the chunk was abandoned because a newer command came (not a failure).
pub const CODE_PREEMPTED: u32 = 5;

/// Frames of motion history kept (older frames are never shown again).
const HISTORY_KEEP: usize = (LIVE_QUEUE + 1) * CHUNK_FRAMES;

/// A command handed to the producer, waiting for its epoch.
#[derive(Debug, Clone)]
struct Pending {
    epoch: u64,
    tasks: Vec<SubTask>,
    submitted: f64,
}

/// What [`LiveCommands::submit`] did: the new epoch and when (stream clock, and as an instant).
#[derive(Debug, Clone, Copy)]
pub struct Submitted {
    /// The command's epoch.
    pub epoch: u64,
    /// Stream-clock time of the submission (s).
    pub at: f64,
    /// The same moment as an instant (for the profiler).
    pub instant: Instant,
}

/// Issues commands to a [`LiveSource`] from any thread (a short lock the display thread
/// never takes), then bumps the stream's epoch so queued motion becomes stale.
#[derive(Debug, Clone)]
pub struct LiveCommands {
    slot: Arc<Mutex<Option<Pending>>>,
    epoch: CommandEpoch,
    clock: MonotonicClock,
}

impl LiveCommands {
    /// A command channel for the stream whose epoch is `epoch` (clock: the stream's).
    pub fn new(epoch: CommandEpoch, clock: MonotonicClock) -> Self {
        Self {
            slot: Arc::new(Mutex::new(None)),
            epoch,
            clock,
        }
    }

    /// Hands `tasks` to the producer and preempts the motion queued for older commands.
    /// A command not yet started by the producer is replaced.
    pub fn submit(&self, tasks: Vec<SubTask>) -> Submitted {
        let mut slot = self.slot.lock().unwrap_or_else(|p| p.into_inner());
        let instant = Instant::now();
        let at = self.clock.at(instant);
        let epoch = self.epoch.current() + 1;
        *slot = Some(Pending {
            epoch,
            tasks,
            submitted: at,
        });
        // Bumped while the slot is held: two submitters cannot interleave.
        let e = self.epoch.bump();
        debug_assert_eq!(e, epoch);
        Submitted { epoch, at, instant }
    }

    /// The latest command's epoch.
    pub fn current(&self) -> u64 {
        self.epoch.current()
    }
}

/// A [`SceneField`] that times every `sdf_batch` call (the rewards' dispatch to the scene
/// backend: one Vulkan dispatch and readback on the GPU path).
///
/// Calls are buffered; [`ProfiledField::finish`] records those of the sampling as
/// [`Stage::SceneQuery`] spans and drops the metrics' calls that follow them.
#[derive(Debug)]
pub struct ProfiledField<'a, F: ?Sized> {
    inner: &'a F,
    calls: RefCell<Vec<(Instant, Duration)>>,
}

impl<'a, F: SceneField + ?Sized> ProfiledField<'a, F> {
    /// Wraps `inner`.
    pub fn new(inner: &'a F) -> Self {
        Self {
            inner,
            calls: RefCell::new(Vec::with_capacity(512)),
        }
    }

    /// Records the buffered calls except the last `trailing` (e.g. a long-horizon loop's
    /// penetration metric with metrics on: one call per new frame, after sampling) as
    /// [`Stage::SceneQuery`] spans; returns how many were recorded and clears the buffer.
    pub fn finish(&self, prof: &Profiler, trailing: usize) -> usize {
        let mut calls = self.calls.borrow_mut();
        let n = calls.len().saturating_sub(trailing);
        for &(t, d) in &calls[..n] {
            let start = prof.ns_at(t);
            prof.record_span(Stage::SceneQuery, start, ns(d));
        }
        calls.clear();
        n
    }
}

impl<F: SceneField + ?Sized> SceneField for ProfiledField<'_, F> {
    fn sdf(&self, p: Vec3) -> f32 {
        self.inner.sdf(p)
    }

    fn sdf_grad(&self, p: Vec3) -> (f32, Vec3) {
        self.inner.sdf_grad(p)
    }

    fn floor_height(&self) -> f32 {
        self.inner.floor_height()
    }

    fn sdf_batch(&self, points: &[Vec3], out_d: &mut [f32], out_g: &mut [Vec3]) {
        let t = Instant::now();
        self.inner.sdf_batch(points, out_d, out_g);
        self.calls.borrow_mut().push((t, t.elapsed()));
    }
}

fn ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// A denoiser that refuses to run once a newer command exists, so a chunk being made for a
/// preempted command stops at its next denoiser call instead of running to the end.
#[derive(Debug)]
struct Preemptible<'a, D> {
    inner: ProfiledDenoiser<'a, D>,
    epoch: CommandEpoch,
    producing: u64,
    aborted: bool,
}

impl<D: Denoiser> Preemptible<'_, D> {
    fn check(&mut self) -> Result<(), DenoiserError> {
        if self.epoch.current() != self.producing {
            self.aborted = true;
            return Err(DenoiserError::Backend(
                "preempted by a newer command".into(),
            ));
        }
        Ok(())
    }
}

impl<D: Denoiser> Denoiser for Preemptible<'_, D> {
    fn shape(&self) -> DenoiserShape {
        self.inner.shape()
    }

    fn x0(&mut self, input: &DenoiserInput<'_>, out: &mut [f32]) -> Result<(), DenoiserError> {
        self.check()?;
        self.inner.x0(input, out)
    }

    fn x0_vjp(
        &mut self,
        input: &DenoiserInput<'_>,
        v: &[f32],
        out_x0: &mut [f32],
        out_grad: &mut [f32],
    ) -> Result<(), DenoiserError> {
        self.check()?;
        self.inner.x0_vjp(input, v, out_x0, out_grad)
    }

    fn x0_keep(&mut self, input: &DenoiserInput<'_>, out: &mut [f32]) -> Result<(), DenoiserError> {
        self.check()?;
        self.inner.x0_keep(input, out)
    }

    fn vjp_last(
        &mut self,
        input: &DenoiserInput<'_>,
        v: &[f32],
        scratch_x0: &mut [f32],
        out_grad: &mut [f32],
    ) -> Result<(), DenoiserError> {
        self.check()?;
        self.inner.vjp_last(input, v, scratch_x0, out_grad)
    }
}

/// FK and its VJP of a clip as one locomotion reward call runs them (the joints, the skinned
/// foot points the terms read, backprop), timed on each chunk's poses by the reward's own
/// phase clock ([`Rewards::evaluate_profiled`]: FK + VJP, the terms excluded).
#[derive(Debug)]
struct FkTimer {
    rewards: Rewards,
    scratch: RewardScratch,
    field: BoxRoomField,
    grad: Vec<f32>,
}

impl FkTimer {
    fn new(body: &BodyModel) -> Result<Self, dip::reward::RewardError> {
        let rewards = Rewards::new(body, RewardWeights::for_action(Action::Locomotion))?;
        Ok(Self {
            scratch: RewardScratch::new(&rewards, CHUNK_FRAMES),
            rewards,
            field: BoxRoomField {
                min: Vec3::new(-50.0, -50.0, 0.0),
                max: Vec3::new(50.0, 50.0, 3.0),
            },
            grad: Vec::new(),
        })
    }

    fn run(&mut self, poses: &[f32], prof: &Profiler) {
        let frames = poses.len() / POSE_DIM;
        if frames == 0 {
            return;
        }
        self.grad.resize(poses.len(), 0.0);
        let task = RewardTask {
            action: Action::Locomotion,
            history: &[],
            goal: Goal::Reach {
                target: Vec2::ZERO,
                speed: 1.0,
            },
        };
        let mut phases = RewardPhases::default();
        let t0 = Instant::now();
        self.rewards.evaluate_profiled(
            &poses[..frames * POSE_DIM],
            &task,
            &self.field,
            &mut self.scratch,
            Some(&mut self.grad),
            &mut phases,
        );
        let start = prof.ns_at(t0);
        prof.record_span(Stage::Fk, start, ns(phases.fk + phases.vjp));
    }
}

/// Settings of the live producer.
#[derive(Debug, Clone)]
pub struct LiveConfig {
    /// The long-horizon settings; `max_chunks` is the per-sub-task chunk limit, `seed` the
    /// base seed (chunk `k` is sampled with `seed + k`).
    pub horizon: HorizonConfig,
    /// Chunks to make in all (across commands); then the producer idles.
    pub chunk_budget: usize,
    /// Guidance iterations per step for the FIRST chunk of a command (`None`: the horizon's
    /// own). The first chunk decides how soon a new command shows; one iteration makes it
    /// ~0.6x as long, and the following chunks (made while it plays) use the full guidance.
    pub first_chunk_iterations: Option<usize>,
}

impl Default for LiveConfig {
    fn default() -> Self {
        Self {
            horizon: HorizonConfig {
                max_chunks: 3,
                ..HorizonConfig::default()
            },
            chunk_budget: usize::MAX,
            first_chunk_iterations: Some(1),
        }
    }
}

/// One chunk the producer made.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveChunk {
    /// Command epoch.
    pub epoch: u64,
    /// Index within the command.
    pub index: u64,
    /// The sub-task it belongs to.
    pub subtask: String,
    /// Stream time of frame 0 (s).
    pub start: f64,
    /// Frames in the chunk (overlap included).
    pub frames: usize,
    /// New frames (not overlapping the history).
    pub new_frames: usize,
    /// Stream time of the request (s).
    pub requested: f64,
    /// Stream time the chunk was ready to queue (s).
    pub ready: f64,
    /// Seconds the history was re-timed because the producer was behind (0 if not).
    pub stall: f64,
    /// Goal resolution time (first chunk of a command only).
    pub resolve_time: Duration,
    /// Time to set up the chunk's `Horizon` (reward sets, FK; per chunk for its seed).
    pub setup_time: Duration,
    /// Time in `Horizon::run` (conditioning, sampling, blending, metrics).
    pub horizon_time: Duration,
    /// Of which the per-chunk metrics (contact, penetration).
    pub metrics_time: Duration,
    /// Whether the sub-task's goal was reached in this chunk.
    pub reached: bool,
    /// Reward calls of the guidance (from the sampler's counters).
    pub reward_calls: usize,
    /// Scene SDF dispatches of those calls recorded as [`Stage::SceneQuery`] (none for a walk:
    /// its penetration weight is 0, so a gradient call reads no SDF).
    pub reward_dispatches: usize,
}

/// Outcome of one sub-task of a live command.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveSubTask {
    /// Command epoch.
    pub epoch: u64,
    /// Its text.
    pub label: String,
    /// Chunks it took.
    pub chunks: usize,
    /// Goal distance after its last chunk (m).
    pub goal_distance: f32,
    /// Reached, failed (chunk limit), or preempted by a newer command (`None`).
    pub outcome: Option<Outcome>,
}

#[derive(Debug)]
struct Active {
    epoch: u64,
    tasks: Vec<PlannedSubTask>,
    si: usize,
    chunks_in_sub: usize,
    index: u64,
    resolve_time: Duration,
}

/// The long-horizon producer of a live pose stream (see the module docs).
#[derive(Debug)]
pub struct LiveSource<'a, D, F: ?Sized> {
    den: Preemptible<'a, D>,
    sched: &'a Schedule,
    norm: &'a Normalizer,
    field: ProfiledField<'a, F>,
    room: DemoRoom,
    /// The room's goal-placement index, built once (not per command).
    index: Option<RoomIndex>,
    body: &'a BodyModel,
    cfg: LiveConfig,
    prof: &'a Profiler,
    slot: Arc<Mutex<Option<Pending>>>,
    clock: MonotonicClock,
    hist: Vec<f32>,
    hist_t0: f64,
    active: Option<Active>,
    made: usize,
    last_production: f64,
    fk: FkTimer,
    /// Frames at the end of the history whose FK timing is still to run (after queueing).
    fk_pending: usize,
    rest_pelvis: Vec3,
    /// Chunks made, in order.
    pub chunks: Vec<LiveChunk>,
    /// Sub-task outcomes, in order.
    pub subtasks: Vec<LiveSubTask>,
    /// Errors (the error queue carries only their codes).
    pub errors: Vec<String>,
    /// Chunks abandoned part-way because a newer command came.
    pub abandoned: usize,
    /// `(epoch, submitted, ready)`: stream times of each command's submission and of its
    /// first chunk being ready to queue.
    pub first_chunks: Vec<(u64, f64, f64)>,
}

/// What the worker shares with the display side: the epoch it has no more work for.
#[derive(Debug, Default)]
pub struct LiveStatus {
    done_epoch: AtomicU64,
    made: AtomicU64,
    stop: AtomicBool,
}

impl LiveStatus {
    /// The latest epoch the producer has finished (all sub-tasks made, failed, or budget spent).
    pub fn done_epoch(&self) -> u64 {
        self.done_epoch.load(Ordering::Acquire)
    }

    /// Chunks made so far (queued or abandoned by the stream, not those abandoned in the making).
    pub fn made(&self) -> u64 {
        self.made.load(Ordering::Acquire)
    }

    /// Asks [`drive`] to return.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Release);
    }
}

impl<'a, D: Denoiser, F: SceneField + ?Sized> LiveSource<'a, D, F> {
    /// A producer in `room` starting from `start` (one 69-D world pose, e.g.
    /// [`Horizon::standing_pose`]) with the denoiser, schedule and scene field given; `commands`
    /// must belong to the same stream (its epoch).
    ///
    /// # Errors
    /// A message when the body lacks the rewards' vertex sets or `start` is not one finite pose.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        den: ProfiledDenoiser<'a, D>,
        sched: &'a Schedule,
        norm: &'a Normalizer,
        field: &'a F,
        room: DemoRoom,
        body: &'a BodyModel,
        start: &[f32],
        cfg: LiveConfig,
        prof: &'a Profiler,
        commands: &LiveCommands,
    ) -> Result<Self, String> {
        if start.len() != POSE_DIM || !start.iter().all(|x| x.is_finite()) {
            return Err(format!(
                "start pose: {} values, need one finite 69-D pose",
                start.len()
            ));
        }
        let fk = FkTimer::new(body).map_err(|e| e.to_string())?;
        Ok(Self {
            den: Preemptible {
                inner: den,
                epoch: commands.epoch.clone(),
                producing: 0,
                aborted: false,
            },
            sched,
            norm,
            field: ProfiledField::new(field),
            index: room_index(&room),
            room,
            body,
            cfg,
            prof,
            slot: Arc::clone(&commands.slot),
            clock: commands.clock,
            hist: start.to_vec(),
            hist_t0: 0.0,
            active: None,
            made: 0,
            last_production: 0.0,
            fk,
            fk_pending: 0,
            rest_pelvis: body.rest_joints[joint::PELVIS],
            chunks: Vec::new(),
            subtasks: Vec::new(),
            errors: Vec::new(),
            abandoned: 0,
            first_chunks: Vec::new(),
        })
    }

    /// Whether a request for `latest` (the stream's epoch) would make a chunk.
    pub fn has_work(&self, latest: u64) -> bool {
        if self.made >= self.cfg.chunk_budget || latest == 0 {
            return false;
        }
        match &self.active {
            Some(a) if a.epoch == latest => a.si < a.tasks.len(),
            _ => true,
        }
    }

    /// Times FK+VJP of the chunk made last ([`Stage::Fk`]), once; [`drive`] calls it after
    /// the chunk is queued, so the measurement does not delay the chunk.
    pub fn time_fk_of_last_chunk(&mut self) {
        let k = std::mem::take(&mut self.fk_pending).min(self.frames());
        if k > 0 {
            let n = self.frames();
            self.fk.run(&self.hist[(n - k) * POSE_DIM..], self.prof);
        }
    }

    /// The room (given back when the producer is done with it).
    pub fn room(&self) -> &DemoRoom {
        &self.room
    }

    fn frame_time(&self, f: usize) -> f64 {
        self.hist_t0 + f as f64 / f64::from(FPS)
    }

    fn frames(&self) -> usize {
        self.hist.len() / POSE_DIM
    }

    /// Starts command `epoch`: cuts the history at `now`, resolves its goals from there.
    fn begin(&mut self, epoch: u64, now: f64) -> Result<(), u32> {
        if let Some(a) = self.active.take() {
            // Sub-tasks of the preempted command that were not finished.
            for (k, t) in a.tasks.iter().enumerate().skip(a.si) {
                self.subtasks.push(LiveSubTask {
                    epoch: a.epoch,
                    label: t.label.clone(),
                    chunks: if k == a.si { a.chunks_in_sub } else { 0 },
                    goal_distance: f32::NAN,
                    outcome: None,
                });
            }
        }
        let pending = self
            .slot
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take_if(|p| p.epoch == epoch);
        let Some(p) = pending else {
            self.active = Some(Active {
                epoch,
                tasks: Vec::new(),
                si: 0,
                chunks_in_sub: 0,
                index: 0,
                resolve_time: Duration::ZERO,
            });
            return Err(CODE_IDLE);
        };
        // Keep the frames shown up to `now` (at least one).
        let len = self.frames();
        let shown = if now < self.hist_t0 {
            1
        } else {
            (((now - self.hist_t0) * f64::from(FPS)).floor() as usize + 1).clamp(1, len)
        };
        self.hist.truncate(shown * POSE_DIM);
        let end = self.frame_time(shown - 1);
        if end < now {
            // The display holds the last frame until now.
            self.hist_t0 += now - end;
        }
        let last = &self.hist[(shown - 1) * POSE_DIM..];
        let pelvis = self.rest_pelvis + pose::trans(last);
        let t = Instant::now();
        let saved = self.room.start;
        self.room.start = (Vec2::new(pelvis.x, pelvis.y), saved.1);
        let planned = resolve_tasks_with(&self.room, self.index.as_ref(), &p.tasks);
        self.room.start = saved;
        let resolve_time = t.elapsed();
        match planned {
            Ok(tasks) => {
                self.active = Some(Active {
                    epoch,
                    tasks,
                    si: 0,
                    chunks_in_sub: 0,
                    index: 0,
                    resolve_time,
                });
                self.first_chunks.push((epoch, p.submitted, f64::NAN));
                Ok(())
            }
            Err(e) => {
                self.errors.push(format!("command {epoch}: {e}"));
                self.active = Some(Active {
                    epoch,
                    tasks: Vec::new(),
                    si: 0,
                    chunks_in_sub: 0,
                    index: 0,
                    resolve_time,
                });
                Err(CODE_RESOLVE)
            }
        }
    }
}

impl<D: Denoiser + Send, F: SceneField + Sync + ?Sized> ChunkSource for LiveSource<'_, D, F> {
    fn produce(&mut self, req: ChunkRequest, frames: &mut [f32]) -> Result<ChunkHeader, u32> {
        let t_enter = Instant::now();
        if self.made >= self.cfg.chunk_budget {
            return Err(CODE_BUDGET);
        }
        if self.active.as_ref().map(|a| a.epoch) != Some(req.epoch) {
            self.begin(req.epoch, req.now)?;
        }
        let Some(a) = self.active.as_ref() else {
            return Err(CODE_IDLE);
        };
        let Some(task) = a.tasks.get(a.si).cloned() else {
            return Err(CODE_IDLE);
        };
        let first_of_command = a.index == 0;
        let resolve_time = if first_of_command {
            a.resolve_time
        } else {
            Duration::ZERO
        };
        // Behind real time: re-time so the next chunk starts about when it arrives.
        let len = self.frames();
        let end = self.frame_time(len - 1);
        let mut stall = 0.0;
        if !first_of_command && end < req.now + self.last_production {
            stall = req.now + self.last_production - end;
            self.hist_t0 += stall;
        }
        let h = self.cfg.horizon.history_frames.min(len);
        let first = len - h;
        let tail_t0 = self.frame_time(first);
        let t_new = Instant::now();
        let horizon = Horizon::new(
            self.body,
            HorizonConfig {
                max_chunks: 1,
                // The stream needs the poses, not the records' contact/penetration scores.
                metrics: false,
                seed: self.cfg.horizon.seed.wrapping_add(self.made as u64),
                guidance: match self.cfg.first_chunk_iterations {
                    Some(k) if first_of_command => GuidanceConfig {
                        iterations: k,
                        ..self.cfg.horizon.guidance
                    },
                    _ => self.cfg.horizon.guidance,
                },
                ..self.cfg.horizon.clone()
            },
        )
        .map_err(|e| {
            self.errors.push(format!("horizon: {e}"));
            CODE_HORIZON
        })?;
        let setup_time = t_new.elapsed();
        self.den.producing = req.epoch;
        self.den.aborted = false;
        let t_run = Instant::now();
        let run = horizon.run(
            &mut self.den,
            self.sched,
            self.norm,
            &self.field,
            &self.hist[first * POSE_DIM..],
            std::slice::from_ref(&task),
        );
        let horizon_time = t_run.elapsed();
        let out = match run {
            Ok(o) => o,
            Err(_) if self.den.aborted => {
                // A newer command came: the next request starts it.
                self.field.finish(self.prof, usize::MAX);
                self.abandoned += 1;
                return Err(CODE_PREEMPTED);
            }
            Err(e) => {
                self.field.finish(self.prof, usize::MAX);
                self.errors
                    .push(format!("command {} ({}): {e}", req.epoch, task.label));
                // Drop the command: retrying the same chunk would fail the same way.
                if let Some(a) = self.active.as_mut() {
                    a.si = a.tasks.len();
                }
                return Err(CODE_HORIZON);
            }
        };
        let keep = out.poses.len() / POSE_DIM;
        let (Some(c), Some(sub)) = (out.chunks.first(), out.subtasks.first()) else {
            self.errors.push("horizon made no chunk".into());
            return Err(CODE_HORIZON);
        };
        if keep == 0 || keep > CHUNK_FRAMES || frames.len() < out.poses.len() {
            self.errors.push(format!(
                "chunk of {keep} frames does not fit a stream chunk"
            ));
            return Err(CODE_HORIZON);
        }
        frames[..out.poses.len()].copy_from_slice(&out.poses);
        let ns_at = |d: Duration| self.prof.ns_at(t_run + d);
        self.prof.record_span(
            Stage::Blend,
            ns_at(c.condition_time + c.sample_time),
            ns(c.blend_time),
        );
        // The live horizon runs without metrics (`metrics: false` above), so every buffered
        // field call is a reward dispatch (with metrics, the last `sub.frames` calls would be
        // the penetration metric's, one per new frame).
        let reward_dispatches = self.field.finish(self.prof, 0);
        // The chunk's reward calls, summed, as one span (like the demo's profile).
        self.prof.record_span(
            Stage::Rewards,
            ns_at(c.condition_time),
            ns(c.sample.guide.reward_time),
        );
        self.fk_pending = keep;

        self.hist.truncate(first * POSE_DIM);
        self.hist.extend_from_slice(&out.poses);
        let n = self.frames();
        if n > HISTORY_KEEP {
            let drop = n - HISTORY_KEEP;
            self.hist.drain(..drop * POSE_DIM);
            self.hist_t0 += drop as f64 / f64::from(FPS);
        }
        let reached = sub.outcome.success();
        let a = self.active.as_mut().ok_or(CODE_IDLE)?;
        a.chunks_in_sub += 1;
        let index = a.index;
        a.index += 1;
        if reached || a.chunks_in_sub >= self.cfg.horizon.max_chunks {
            self.subtasks.push(LiveSubTask {
                epoch: a.epoch,
                label: task.label.clone(),
                chunks: a.chunks_in_sub,
                goal_distance: sub.goal_distance,
                outcome: Some(if reached {
                    Outcome::Reached
                } else {
                    Outcome::Failed(FailReason::ChunkLimit {
                        chunks: a.chunks_in_sub,
                        distance: sub.goal_distance,
                    })
                }),
            });
            a.si += 1;
            a.chunks_in_sub = 0;
        }
        self.made += 1;
        let ready = self.clock.now();
        if first_of_command {
            if let Some(f) = self
                .first_chunks
                .iter_mut()
                .rev()
                .find(|f| f.0 == req.epoch)
            {
                f.2 = ready;
            }
        }
        self.last_production = ready - req.now;
        self.chunks.push(LiveChunk {
            epoch: req.epoch,
            index,
            subtask: task.label,
            start: tail_t0,
            frames: keep,
            new_frames: c.frames_added,
            requested: req.now,
            ready,
            stall,
            resolve_time,
            setup_time,
            horizon_time,
            metrics_time: out.metrics_time,
            reached,
            reward_calls: c.sample.guide.reward_calls,
            reward_dispatches,
        });
        let start = self.prof.ns_at(t_enter);
        self.prof.record_span(
            Stage::Chunk,
            start,
            self.prof.now_ns().saturating_sub(start),
        );
        Ok(ChunkHeader {
            start: tail_t0,
            frames: keep,
        })
    }
}

/// The worker loop: keeps the queue full from `source` while it has work, sleeping 1 ms when
/// idle, until [`LiveStatus::stop`]. Publishes the epochs it has finished in `status`.
pub fn drive<D, F, const N: usize>(
    producer: &mut ChunkProducer<N>,
    source: &mut LiveSource<'_, D, F>,
    clock: &MonotonicClock,
    status: &LiveStatus,
) where
    D: Denoiser + Send,
    F: SceneField + Sync + ?Sized,
{
    while !status.stop.load(Ordering::Acquire) {
        let latest = producer.epoch();
        if source.has_work(latest) {
            let ok = producer.step(source, clock);
            status.made.store(source.made as u64, Ordering::Release);
            if ok {
                source.time_fk_of_last_chunk();
            } else {
                std::thread::sleep(Duration::from_millis(1));
            }
        } else {
            status.done_epoch.store(latest, Ordering::Release);
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::Profiler;

    /// Records which trait methods reached it.
    #[derive(Debug, Default)]
    struct Calls {
        keep: usize,
        last: usize,
        x0: usize,
        vjp: usize,
    }

    impl Denoiser for Calls {
        fn shape(&self) -> DenoiserShape {
            DenoiserShape::dip(1)
        }
        fn x0(&mut self, _: &DenoiserInput<'_>, _: &mut [f32]) -> Result<(), DenoiserError> {
            self.x0 += 1;
            Ok(())
        }
        fn x0_vjp(
            &mut self,
            _: &DenoiserInput<'_>,
            _: &[f32],
            _: &mut [f32],
            _: &mut [f32],
        ) -> Result<(), DenoiserError> {
            self.vjp += 1;
            Ok(())
        }
        fn x0_keep(&mut self, _: &DenoiserInput<'_>, _: &mut [f32]) -> Result<(), DenoiserError> {
            self.keep += 1;
            Ok(())
        }
        fn vjp_last(
            &mut self,
            _: &DenoiserInput<'_>,
            _: &[f32],
            _: &mut [f32],
            _: &mut [f32],
        ) -> Result<(), DenoiserError> {
            self.last += 1;
            Ok(())
        }
    }

    #[test]
    fn wrappers_forward_the_vjp_split_calls_to_the_inner_denoiser() {
        let prof = Profiler::new(64);
        let epoch = CommandEpoch::default();
        let mut p = Preemptible {
            inner: ProfiledDenoiser::new(Calls::default(), &prof),
            producing: epoch.current(),
            epoch,
            aborted: false,
        };
        let z = vec![0.0f32; 4];
        let (t, a) = ([1i32], [0i32]);
        let inp = DenoiserInput {
            x_t: &z,
            t: &t,
            action: &a,
            hint: &z,
            mask: &z,
        };
        let (mut o1, mut o2) = (vec![0.0f32; 4], vec![0.0f32; 4]);
        p.x0_keep(&inp, &mut o1).expect("keep");
        p.vjp_last(&inp, &z, &mut o1, &mut o2).expect("last");
        let c = p.inner.into_inner();
        assert_eq!((c.keep, c.last, c.x0, c.vjp), (1, 1, 0, 0));
    }
}
