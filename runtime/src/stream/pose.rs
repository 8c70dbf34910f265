//! The consumer end: samples the queued motion at display time.

use dip::motion::blend::blend_frames;
use dip::motion::interp::interpolate_frames;
use dip::motion::pose::{self, FPS, POSE_DIM};

use super::spsc::{Receiver, Sender};
use super::{Chunk, CommandEpoch, StreamConfig};

/// Counters of the consumer (all since creation).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StreamStats {
    /// Chunks switched to.
    pub switches: u64,
    /// Queued chunks dropped because a newer command preempted them.
    pub dropped_stale: u64,
    /// Chunks rejected for a non-finite value (start time or a float).
    pub rejected_non_finite: u64,
    /// Sampled poses that came out non-finite and were replaced by the last good pose.
    pub held_non_finite: u64,
    /// Spent buffers the free queue could not take (0 by construction; dropped if it happens).
    pub recycle_overflow: u64,
}

/// What [`PoseStream::pose_at`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseState {
    /// No chunk yet: the rest pose.
    Rest,
    /// Inside the current chunk's span.
    Playing,
    /// Blending a new command's motion in from the pose displayed at the switch.
    Blending,
    /// Past the end of the current chunk: its last frame, held.
    Holding,
}

/// The display-side end of a pose stream (see the module docs).
#[derive(Debug)]
pub struct PoseStream<const N: usize> {
    chunks: Receiver<Chunk, N>,
    free: Sender<Chunk, N>,
    epoch: CommandEpoch,
    current: Option<Chunk>,
    /// The last pose written (always finite).
    last: [f32; POSE_DIM],
    blend_from: [f32; POSE_DIM],
    /// Start time of the blend in progress.
    blend_t0: Option<f64>,
    blend_window: f64,
    scratch: [f32; POSE_DIM],
    stats: StreamStats,
}

impl<const N: usize> PoseStream<N> {
    pub(super) fn new(
        chunks: Receiver<Chunk, N>,
        free: Sender<Chunk, N>,
        epoch: CommandEpoch,
        config: StreamConfig,
    ) -> Self {
        Self {
            chunks,
            free,
            epoch,
            current: None,
            last: config.rest_pose,
            blend_from: config.rest_pose,
            blend_t0: None,
            blend_window: config.blend_window,
            scratch: [0.0; POSE_DIM],
            stats: StreamStats::default(),
        }
    }

    /// Writes the pose at display time `t` (seconds on the stream's clock) into `out`.
    ///
    /// Switches to queued chunks whose start time has come, drops chunks of preempted
    /// commands, interpolates the 40 fps motion (per-joint slerp, linear translation) and,
    /// after a command change, blends in from the pose displayed at the switch. Never
    /// allocates, locks, reads a clock or writes a non-finite value.
    /// A non-finite `t` changes nothing and returns the last pose.
    pub fn pose_at(&mut self, t: f64, out: &mut [f32; POSE_DIM]) -> PoseState {
        if !t.is_finite() {
            *out = self.last;
            return if self.current.is_some() {
                PoseState::Holding
            } else {
                PoseState::Rest
            };
        }
        self.advance(t);
        let Some(chunk) = &self.current else {
            *out = self.last;
            return PoseState::Rest;
        };
        sample_chunk(chunk, t, &mut self.scratch);
        let mut state = if t > chunk.end() {
            PoseState::Holding
        } else {
            PoseState::Playing
        };
        match self.blend_t0 {
            Some(t0) if t < t0 + self.blend_window => {
                let s = ((t - t0) / self.blend_window).clamp(0.0, 1.0) as f32;
                // Smoothstep: the blend starts and ends with zero rate of its own.
                let gamma = s * s * (3.0 - 2.0 * s);
                blend_frames(&self.blend_from, &self.scratch, gamma, out);
                state = PoseState::Blending;
            }
            Some(_) => {
                self.blend_t0 = None;
                *out = self.scratch;
            }
            None => *out = self.scratch,
        }
        if out.iter().fold(true, |ok, x| ok & x.is_finite()) {
            self.last = *out;
        } else {
            self.stats.held_non_finite += 1;
            *out = self.last;
        }
        state
    }

    /// Drops stale chunks and switches to every queued chunk whose start time has come.
    fn advance(&mut self, t: f64) {
        let latest = self.epoch.current();
        while let Some(front) = self.chunks.peek() {
            let stale = front.epoch() < latest;
            if !stale && front.start() > t {
                break;
            }
            let Some(chunk) = self.chunks.recv() else {
                break;
            };
            if stale {
                self.stats.dropped_stale += 1;
                self.recycle(chunk);
            } else if !chunk.is_finite() {
                self.stats.rejected_non_finite += 1;
                self.recycle(chunk);
            } else {
                self.switch_to(chunk, t);
            }
        }
    }

    fn switch_to(&mut self, chunk: Chunk, t: f64) {
        let new_command = self
            .current
            .as_ref()
            .is_none_or(|c| c.epoch() != chunk.epoch());
        if new_command {
            self.blend_from = self.last;
            self.blend_t0 = Some(t);
        }
        self.stats.switches += 1;
        if let Some(old) = self.current.replace(chunk) {
            self.recycle(old);
        }
    }

    fn recycle(&mut self, chunk: Chunk) {
        if let Err(chunk) = self.free.send(chunk) {
            // Cannot happen: the pool has as many buffers as the free queue holds.
            self.stats.recycle_overflow += 1;
            drop(chunk);
        }
    }

    /// The consumer's counters.
    pub fn stats(&self) -> StreamStats {
        self.stats
    }

    /// Chunks waiting in the queue now (the `queue_depth` the profiler records).
    pub fn queued(&self) -> usize {
        self.chunks.len()
    }

    /// The last pose written by [`PoseStream::pose_at`] (the rest pose before any).
    pub fn last_pose(&self) -> &[f32; POSE_DIM] {
        &self.last
    }

    /// Epoch of the chunk being displayed, if any.
    pub fn displayed_epoch(&self) -> Option<u64> {
        self.current.as_ref().map(Chunk::epoch)
    }
}

/// Display times within this many frames of a frame time show that frame exactly.
const SNAP_FRAMES: f64 = 1e-6;

/// The chunk's motion at time `t`: per-joint slerp between the two nearest frames, clamped
/// to the chunk's span.
fn sample_chunk(chunk: &Chunk, t: f64, out: &mut [f32; POSE_DIM]) {
    let frames = chunk.frames();
    let last = chunk.len() - 1;
    let p = ((t - chunk.start()) * f64::from(FPS)).clamp(0.0, last as f64);
    let r = p.round();
    let p = if (p - r).abs() < SNAP_FRAMES { r } else { p };
    // `p` is finite and in [0, last]: the cast cannot saturate.
    let i0 = p.floor() as usize;
    let alpha = (p - i0 as f64) as f32;
    if i0 >= last || alpha == 0.0 {
        out.copy_from_slice(pose::frame(frames, i0.min(last)));
    } else {
        interpolate_frames(
            pose::frame(frames, i0),
            pose::frame(frames, i0 + 1),
            alpha,
            out,
        );
    }
}
