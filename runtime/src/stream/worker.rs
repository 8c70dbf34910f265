//! The producer end and the worker thread that drives a [`ChunkSource`].

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use super::spsc::{Receiver, Sender};
use super::{
    CHUNK_FRAMES, Chunk, CommandEpoch, ERROR_QUEUE, MonotonicClock, ProducerError,
    ProducerErrorKind,
};

/// What the worker asks a [`ChunkSource`] for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChunkRequest {
    /// The command epoch to produce for.
    pub epoch: u64,
    /// Index of this chunk within the epoch (0 = the first chunk of a new command).
    pub index: u64,
    /// The stream clock's reading when the request was made.
    pub now: f64,
}

/// What a [`ChunkSource`] made: start time of frame 0 and the number of frames written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChunkHeader {
    /// Seconds on the stream clock at which frame 0 is to be shown.
    pub start: f64,
    /// Frames written, `1..=CHUNK_FRAMES`.
    pub frames: usize,
}

/// Makes motion chunks (the sampler, or a clip player in tests and demos).
///
/// Chunks of one epoch must already be overlap-blended into each other
/// (`dip::motion::blend::blend_overlap`): the stream only interpolates and switches.
pub trait ChunkSource: Send {
    /// Fills `frames` (`CHUNK_FRAMES * POSE_DIM` floats) with the next chunk for `req`.
    ///
    /// # Errors
    /// A source-defined code, sent to the error queue; the worker retries later.
    fn produce(&mut self, req: ChunkRequest, frames: &mut [f32]) -> Result<ChunkHeader, u32>;
}

/// The producer end of a pose stream: takes pooled buffers, sends filled chunks.
#[derive(Debug)]
pub struct ChunkProducer<const N: usize> {
    chunks: Sender<Chunk, N>,
    free: Receiver<Chunk, N>,
    errors: Sender<ProducerError, ERROR_QUEUE>,
    epoch: CommandEpoch,
    spare: Option<Chunk>,
    dropped_errors: u64,
    /// Epoch of the last chunk sent and the index of the next chunk in it.
    last_epoch: u64,
    index: u64,
}

impl<const N: usize> ChunkProducer<N> {
    pub(super) fn new(
        chunks: Sender<Chunk, N>,
        free: Receiver<Chunk, N>,
        errors: Sender<ProducerError, ERROR_QUEUE>,
        epoch: CommandEpoch,
    ) -> Self {
        Self {
            chunks,
            free,
            errors,
            epoch,
            spare: None,
            dropped_errors: 0,
            last_epoch: 0,
            index: 0,
        }
    }

    /// A free buffer from the pool (contents are whatever it last held), or `None` if all
    /// are queued or displayed.
    pub fn acquire(&mut self) -> Option<Chunk> {
        self.spare.take().or_else(|| self.free.recv())
    }

    /// Gives back a buffer that will not be sent (e.g. made for a preempted command).
    pub fn release(&mut self, chunk: Chunk) {
        // At most one buffer is ever outside the pool on this side, so the slot is free;
        // a second one would be dropped (deallocated), never leaked.
        self.spare = Some(chunk);
    }

    /// Sends a filled chunk; a full queue hands it back as `Err(chunk)`.
    pub fn submit(&mut self, chunk: Chunk) -> Result<(), Chunk> {
        self.chunks.send(chunk)
    }

    /// Reports an error without blocking; returns `false` (and counts it) if the queue is full.
    pub fn report(&mut self, error: ProducerError) -> bool {
        let ok = self.errors.send(error).is_ok();
        if !ok {
            self.dropped_errors += 1;
        }
        ok
    }

    /// Errors lost because the error queue was full.
    pub fn dropped_errors(&self) -> u64 {
        self.dropped_errors
    }

    /// The latest command epoch.
    pub fn epoch(&self) -> u64 {
        self.epoch.current()
    }

    /// Chunks waiting in the queue now.
    pub fn queued(&self) -> usize {
        self.chunks.len()
    }

    /// One production step: fills and sends a chunk if a buffer is free.
    ///
    /// Returns `true` if a chunk was sent. The chunk index restarts at 0 when the epoch
    /// changes. A chunk made for an epoch that was preempted meanwhile is not sent; its
    /// buffer goes back to the spare slot.
    pub fn step<S: ChunkSource + ?Sized>(
        &mut self,
        source: &mut S,
        clock: &MonotonicClock,
    ) -> bool {
        let Some(mut chunk) = self.acquire() else {
            return false;
        };
        let epoch = self.epoch();
        if epoch != self.last_epoch {
            self.last_epoch = epoch;
            self.index = 0;
        }
        let index = self.index;
        let req = ChunkRequest {
            epoch,
            index,
            now: clock.now(),
        };
        let header = match source.produce(req, chunk.buffer_mut()) {
            Ok(h) => h,
            Err(code) => {
                self.report(ProducerError {
                    kind: ProducerErrorKind::Source(code),
                    epoch,
                });
                self.release(chunk);
                return false;
            }
        };
        if header.frames == 0 || header.frames > CHUNK_FRAMES {
            self.report(ProducerError {
                kind: ProducerErrorKind::BadHeader,
                epoch,
            });
            self.release(chunk);
            return false;
        }
        // Set above: the count is in range.
        let _ = chunk.set_header(epoch, header.start, header.frames);
        if self.epoch() != epoch {
            self.release(chunk);
            return false;
        }
        match self.submit(chunk) {
            Ok(()) => {
                self.index += 1;
                true
            }
            Err(chunk) => {
                // Cannot happen (the queue holds the whole pool); keep the buffer.
                self.release(chunk);
                false
            }
        }
    }
}

/// A running worker thread; [`Worker::stop`] ends it and returns the source.
#[derive(Debug)]
pub struct Worker<S> {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<S>>,
}

/// How long the worker sleeps when no buffer is free or the source failed.
const IDLE_POLL: Duration = Duration::from_millis(1);

/// Starts a thread that keeps the queue full from `source`.
///
/// The thread calls [`ChunkProducer::step`] whenever a pooled buffer is free (up to `N - 1`
/// chunks ahead) and sleeps 1 ms when idle or after a source error.
///
/// # Errors
/// If the OS cannot start the thread.
pub fn spawn_worker<S, const N: usize>(
    mut producer: ChunkProducer<N>,
    mut source: S,
    clock: MonotonicClock,
) -> std::io::Result<Worker<S>>
where
    S: ChunkSource + 'static,
{
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    let handle = std::thread::Builder::new()
        .name("dip-pose-worker".into())
        .spawn(move || {
            while !flag.load(Ordering::Acquire) {
                if !producer.step(&mut source, &clock) {
                    std::thread::sleep(IDLE_POLL);
                }
            }
            source
        })?;
    Ok(Worker {
        stop,
        handle: Some(handle),
    })
}

impl<S> Worker<S> {
    /// Stops the thread and returns its source (`None` if the source panicked).
    pub fn stop(mut self) -> Option<S> {
        self.stop.store(true, Ordering::Release);
        self.handle.take().and_then(|h| h.join().ok())
    }
}

impl<S> Drop for Worker<S> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
