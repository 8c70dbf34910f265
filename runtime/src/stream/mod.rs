//! The pose stream: a worker thread makes motion chunks ahead of time; the display thread
//! samples them at its own rate.
//!
//! ```text
//!  ChunkSource (sampler)        worker thread                 display thread (72-120 Hz)
//!        |  fills a pooled buffer    |   chunk queue (SPSC, N)    |
//!        +-------------------------> +--------------------------> PoseStream::pose_at(t)
//!                                    | <------------------------- |   spent buffers back
//!                                    |   free queue (SPSC, N)     |
//!                                    +--------------------------> ErrorReceiver (SPSC codes)
//! ```
//!
//! - Chunks are [`CHUNK_FRAMES`] frames of the 69-D pose at 40 fps, with the start time of
//!   frame 0 on a [`MonotonicClock`] (f64 seconds) and the command epoch they were made for.
//! - All chunk buffers (`N - 1`) are allocated by [`pose_stream`]; they circulate through the
//!   two queues, so in steady state nothing allocates, on either side.
//! - [`PoseStream::pose_at`] takes the display time as an argument (no clock read), never
//!   allocates, locks or makes a syscall, and always writes a finite pose: the rest pose
//!   before the first chunk, the last frame held past the end, the last good pose when a
//!   chunk is rejected for non-finite values.
//! - A new command bumps the [`CommandEpoch`]; queued chunks of older epochs are dropped by
//!   the consumer, and the first chunk of the new epoch blends in from the displayed pose.

mod pose;
pub mod spsc;
mod worker;

pub use pose::{PoseState, PoseStream, StreamStats};
pub use worker::{ChunkHeader, ChunkProducer, ChunkRequest, ChunkSource, Worker, spawn_worker};

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use dip::motion::pose::{CLIP_FRAMES, FPS, POSE_DIM};

/// Frames in one chunk (4 s at 40 fps).
pub const CHUNK_FRAMES: usize = CLIP_FRAMES;
/// Floats in one chunk buffer.
pub const CHUNK_FLOATS: usize = CHUNK_FRAMES * POSE_DIM;
/// Capacity (`N`, holding `N - 1`) of the producer error queue.
pub const ERROR_QUEUE: usize = 16;
/// Default preemption blend window, seconds.
pub const DEFAULT_BLEND_WINDOW: f64 = 0.25;

/// A monotonic clock in f64 seconds since its creation; copies share the origin.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    origin: Instant,
}

impl MonotonicClock {
    /// A clock whose zero is now.
    pub fn new() -> Self {
        Self {
            origin: Instant::now(),
        }
    }

    /// Seconds since the origin (reads the OS clock: not for the display thread's hot path).
    pub fn now(&self) -> f64 {
        self.at(Instant::now())
    }

    /// The clock's reading at `instant` (negative before the origin).
    pub fn at(&self, instant: Instant) -> f64 {
        match instant.checked_duration_since(self.origin) {
            Some(d) => d.as_secs_f64(),
            None => -(self.origin - instant).as_secs_f64(),
        }
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

/// The command epoch shared by whoever issues commands, the worker and the display thread.
///
/// Issue a command by handing it to the source first, then calling [`CommandEpoch::bump`].
#[derive(Debug, Clone, Default)]
pub struct CommandEpoch(Arc<AtomicU64>);

impl CommandEpoch {
    /// Starts a new command: returns the new epoch; older queued motion becomes stale.
    pub fn bump(&self) -> u64 {
        self.0.fetch_add(1, Ordering::AcqRel) + 1
    }

    /// The epoch of the latest command.
    #[inline]
    pub fn current(&self) -> u64 {
        self.0.load(Ordering::Acquire)
    }
}

/// A pooled motion chunk: up to [`CHUNK_FRAMES`] frames, a start time and an epoch.
#[derive(Debug)]
pub struct Chunk {
    frames: Box<[f32]>,
    len: usize,
    start: f64,
    epoch: u64,
}

impl Chunk {
    /// A zeroed chunk buffer (allocates; the pool is made once by [`pose_stream`]).
    pub fn new() -> Self {
        Self {
            frames: vec![0.0; CHUNK_FLOATS].into_boxed_slice(),
            len: CHUNK_FRAMES,
            start: 0.0,
            epoch: 0,
        }
    }

    /// The whole buffer, [`CHUNK_FLOATS`] floats, for the producer to fill.
    pub fn buffer_mut(&mut self) -> &mut [f32] {
        &mut self.frames
    }

    /// The valid frames, `len * POSE_DIM` floats.
    pub fn frames(&self) -> &[f32] {
        &self.frames[..self.len * POSE_DIM]
    }

    /// Sets the header: command epoch, start time of frame 0 (seconds), valid frame count.
    ///
    /// # Errors
    /// [`StreamError::BadFrameCount`] unless `1 <= len <= CHUNK_FRAMES`.
    pub fn set_header(&mut self, epoch: u64, start: f64, len: usize) -> Result<(), StreamError> {
        if !(1..=CHUNK_FRAMES).contains(&len) {
            return Err(StreamError::BadFrameCount { len });
        }
        self.epoch = epoch;
        self.start = start;
        self.len = len;
        Ok(())
    }

    /// Number of valid frames.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the chunk has no valid frames (never, once a header is set).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Start time of frame 0, seconds on the stream's clock.
    pub fn start(&self) -> f64 {
        self.start
    }

    /// Time of the last valid frame.
    pub fn end(&self) -> f64 {
        self.start + (self.len - 1) as f64 / f64::from(FPS)
    }

    /// The command epoch the chunk was made for.
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// Whether the start time and every valid float are finite.
    pub fn is_finite(&self) -> bool {
        // A branch-free fold vectorizes; 11k floats take about a microsecond.
        self.start.is_finite() && self.frames().iter().fold(true, |ok, x| ok & x.is_finite())
    }
}

impl Default for Chunk {
    fn default() -> Self {
        Self::new()
    }
}

/// Errors of the stream's setup and chunk headers.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum StreamError {
    /// A chunk header's frame count is outside `1..=CHUNK_FRAMES`.
    #[error("chunk frame count {len} outside 1..={CHUNK_FRAMES}")]
    BadFrameCount {
        /// The count given.
        len: usize,
    },
    /// The blend window is not finite and positive.
    #[error("blend window {0} s must be finite and > 0")]
    BadBlendWindow(f64),
    /// The rest pose has a non-finite value.
    #[error("rest pose has a non-finite value")]
    NonFiniteRestPose,
}

/// What went wrong on the producer side, sent as a small code through the error queue.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProducerErrorKind {
    /// The chunk source failed with its own code.
    Source(u32),
    /// The source returned a header that does not fit a chunk.
    BadHeader,
}

/// One producer error: its kind and the command epoch it happened in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProducerError {
    /// What happened.
    pub kind: ProducerErrorKind,
    /// The epoch being produced.
    pub epoch: u64,
}

/// The receiving end of the producer's error queue; polling never blocks.
#[derive(Debug)]
pub struct ErrorReceiver(spsc::Receiver<ProducerError, ERROR_QUEUE>);

impl ErrorReceiver {
    /// The oldest unread error, if any.
    pub fn poll(&mut self) -> Option<ProducerError> {
        self.0.recv()
    }
}

/// Settings of a pose stream.
#[derive(Debug, Clone, Copy)]
pub struct StreamConfig {
    /// Pose shown before the first chunk (69-D; zeros = the body's rest pose).
    pub rest_pose: [f32; POSE_DIM],
    /// Seconds over which a new command's motion blends in from the displayed pose.
    pub blend_window: f64,
}

impl Default for StreamConfig {
    fn default() -> Self {
        Self {
            rest_pose: [0.0; POSE_DIM],
            blend_window: DEFAULT_BLEND_WINDOW,
        }
    }
}

/// The ends of one pose stream.
#[derive(Debug)]
pub struct StreamParts<const N: usize> {
    /// Producer end (move it to the worker thread, e.g. with [`spawn_worker`]).
    pub producer: ChunkProducer<N>,
    /// Consumer end (the display thread).
    pub stream: PoseStream<N>,
    /// Producer errors (any thread that can report them).
    pub errors: ErrorReceiver,
    /// The command epoch (whoever issues commands).
    pub epoch: CommandEpoch,
}

/// Builds a pose stream whose queues hold `N - 1` chunks, with a pool of `N - 1` buffers.
///
/// This is the only place that allocates chunk buffers. `N >= 3` (one chunk displayed, one
/// queued, one being made).
///
/// # Errors
/// [`StreamError::BadBlendWindow`], [`StreamError::NonFiniteRestPose`].
pub fn pose_stream<const N: usize>(config: StreamConfig) -> Result<StreamParts<N>, StreamError> {
    const { assert!(N >= 3, "a pose stream needs N >= 3") };
    if !(config.blend_window.is_finite() && config.blend_window > 0.0) {
        return Err(StreamError::BadBlendWindow(config.blend_window));
    }
    if !config.rest_pose.iter().all(|x| x.is_finite()) {
        return Err(StreamError::NonFiniteRestPose);
    }
    let (chunk_tx, chunk_rx) = spsc::channel::<Chunk, N>();
    let (mut free_tx, free_rx) = spsc::channel::<Chunk, N>();
    let (err_tx, err_rx) = spsc::channel::<ProducerError, ERROR_QUEUE>();
    for _ in 0..N - 1 {
        // The free queue holds exactly N - 1: this cannot fail.
        let _ = free_tx.send(Chunk::new());
    }
    let epoch = CommandEpoch::default();
    Ok(StreamParts {
        producer: ChunkProducer::new(chunk_tx, free_rx, err_tx, epoch.clone()),
        stream: PoseStream::new(chunk_rx, free_tx, epoch.clone(), config),
        errors: ErrorReceiver(err_rx),
        epoch,
    })
}
