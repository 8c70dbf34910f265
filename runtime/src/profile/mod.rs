//! Latency profiler, cheap enough to stay on.
//!
//! - Per [`Stage`], a fixed-size [`Histogram`] of log-spaced buckets (16 per octave, so a
//!   bucket spans at most 1/16 of its lower bound); recording is a few relaxed atomic adds,
//!   from any thread, with no allocation or lock.
//! - The last `K` timed spans in a lock-free ring (a sequence number per slot guards against
//!   torn reads), written out as a Chrome trace (`chrome://tracing`, Perfetto): complete
//!   events `"ph":"X"` with `ts`/`dur` in microseconds.
//! - [`Profiler::report`] gives p50/p95/p99/max/mean per stage; its `Display` is a table.
//! - [`live`]: the pose stream fed live by the long-horizon producer (worker thread, commands,
//!   preemption); [`cmd`]: `dip profile` on top of it (table, Chrome trace, PNG histogram).

use std::cell::Cell;
use std::fmt;
use std::io::{self, Write};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering, fence};
use std::time::Instant;

/// A profiled stage of the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stage {
    /// One denoiser evaluation of the sampler.
    DenoiseStep,
    /// One vector-Jacobian product through the denoiser (DIP guidance).
    Vjp,
    /// The reward calls of one chunk's guidance, summed (FK, the six terms, their scene
    /// queries, the VJP back to the poses).
    Rewards,
    /// One scene SDF dispatch of a reward call (`SceneField::sdf_batch`: one Vulkan dispatch
    /// and readback on the GPU path, the CPU grid otherwise).
    SceneQuery,
    /// Forward kinematics (and its VJP) of a chunk.
    Fk,
    /// Blending a chunk into the history.
    Blend,
    /// A whole chunk, from request to queued.
    Chunk,
    /// One `PoseStream::pose_at` call.
    PoseSample,
    /// Chunks waiting in the pose queue (a count, not a time).
    QueueDepth,
    /// From a new command to its first displayed pose.
    FirstPose,
}

/// The unit of a stage's values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// Durations in nanoseconds.
    Nanos,
    /// Plain counts.
    Count,
}

impl Stage {
    /// Every stage, in table order.
    pub const ALL: [Stage; 10] = [
        Stage::DenoiseStep,
        Stage::Vjp,
        Stage::Rewards,
        Stage::SceneQuery,
        Stage::Fk,
        Stage::Blend,
        Stage::Chunk,
        Stage::PoseSample,
        Stage::QueueDepth,
        Stage::FirstPose,
    ];

    /// The stage's name in tables and traces.
    pub fn name(self) -> &'static str {
        match self {
            Stage::DenoiseStep => "denoise_step",
            Stage::Vjp => "vjp",
            Stage::Rewards => "rewards",
            Stage::SceneQuery => "scene_sdf",
            Stage::Fk => "fk",
            Stage::Blend => "blend",
            Stage::Chunk => "chunk",
            Stage::PoseSample => "pose_sample",
            Stage::QueueDepth => "queue_depth",
            Stage::FirstPose => "first_pose",
        }
    }

    /// What the stage's values measure.
    pub fn unit(self) -> Unit {
        match self {
            Stage::QueueDepth => Unit::Count,
            _ => Unit::Nanos,
        }
    }

    fn index(self) -> usize {
        self as usize
    }

    fn from_index(i: u64) -> Option<Stage> {
        Stage::ALL.get(usize::try_from(i).ok()?).copied()
    }
}

/// Sub-buckets per octave (a power of two).
const SUB_BITS: u32 = 4;
const SUB: usize = 1 << SUB_BITS;
/// Buckets: one for 0, then 16 per octave for 64 octaves.
pub const NUM_BUCKETS: usize = 1 + 64 * SUB;

/// The bucket holding `v`: 0 for 0, else by octave and the next 4 bits below the top bit.
#[inline]
pub fn bucket_index(v: u64) -> usize {
    if v == 0 {
        return 0;
    }
    let octave = 63 - v.leading_zeros();
    let sub = if octave >= SUB_BITS {
        (v >> (octave - SUB_BITS)) as usize & (SUB - 1)
    } else {
        (v << (SUB_BITS - octave)) as usize & (SUB - 1)
    };
    1 + octave as usize * SUB + sub
}

/// The values `[lo, hi]` (inclusive) that fall into bucket `i`.
pub fn bucket_bounds(i: usize) -> (u64, u64) {
    if i == 0 {
        return (0, 0);
    }
    let octave = ((i - 1) / SUB) as u32;
    let sub = ((i - 1) % SUB) as u64;
    if octave >= SUB_BITS {
        let shift = octave - SUB_BITS;
        let lo = (SUB as u64 + sub) << shift;
        (lo, lo + ((1u64 << shift) - 1))
    } else {
        // Fewer than 16 values in the octave: bucket holds one value (or none).
        let step = SUB as u64 >> octave;
        let v = (SUB as u64 + sub) / step;
        (v, v)
    }
}

/// A fixed-size histogram of `u64` values; record from any thread without allocating.
#[derive(Debug)]
pub struct Histogram {
    buckets: Box<[AtomicU64]>,
    count: AtomicU64,
    sum: AtomicU64,
    min: AtomicU64,
    max: AtomicU64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram (allocates its buckets once).
    pub fn new() -> Self {
        Self {
            buckets: (0..NUM_BUCKETS).map(|_| AtomicU64::new(0)).collect(),
            count: AtomicU64::new(0),
            sum: AtomicU64::new(0),
            min: AtomicU64::new(u64::MAX),
            max: AtomicU64::new(0),
        }
    }

    /// Adds one value.
    #[inline]
    pub fn record(&self, v: u64) {
        self.buckets[bucket_index(v)].fetch_add(1, Ordering::Relaxed);
        self.count.fetch_add(1, Ordering::Relaxed);
        self.sum.fetch_add(v, Ordering::Relaxed);
        self.min.fetch_min(v, Ordering::Relaxed);
        self.max.fetch_max(v, Ordering::Relaxed);
    }

    /// Number of values recorded.
    pub fn count(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }

    /// Smallest value, if any.
    pub fn min(&self) -> Option<u64> {
        (self.count() > 0).then(|| self.min.load(Ordering::Relaxed))
    }

    /// Largest value, if any.
    pub fn max(&self) -> Option<u64> {
        (self.count() > 0).then(|| self.max.load(Ordering::Relaxed))
    }

    /// Mean value, if any.
    pub fn mean(&self) -> Option<f64> {
        let n = self.count();
        (n > 0).then(|| self.sum.load(Ordering::Relaxed) as f64 / n as f64)
    }

    /// The `q`-quantile (`0 <= q <= 1`), within a bucket: at most 1/32 relative error
    /// (the bucket's midpoint, clamped to the exact min and max). `None` when empty.
    pub fn percentile(&self, q: f64) -> Option<u64> {
        let n = self.count();
        if n == 0 {
            return None;
        }
        let (lo_v, hi_v) = (
            self.min.load(Ordering::Relaxed),
            self.max.load(Ordering::Relaxed),
        );
        let q = if q.is_nan() { 0.5 } else { q.clamp(0.0, 1.0) };
        let rank = ((q * n as f64).ceil() as u64).clamp(1, n);
        let mut seen = 0u64;
        for (i, b) in self.buckets.iter().enumerate() {
            seen += b.load(Ordering::Relaxed);
            if seen >= rank {
                let (lo, hi) = bucket_bounds(i);
                return Some((lo + (hi - lo) / 2).clamp(lo_v, hi_v));
            }
        }
        // Racing writers: counts ran ahead of buckets.
        Some(hi_v)
    }

    /// Non-empty buckets as `(lo, hi, count)` with inclusive bounds, ascending.
    pub fn buckets(&self) -> impl Iterator<Item = (u64, u64, u64)> + '_ {
        self.buckets.iter().enumerate().filter_map(|(i, b)| {
            let c = b.load(Ordering::Relaxed);
            (c > 0).then(|| {
                let (lo, hi) = bucket_bounds(i);
                (lo, hi, c)
            })
        })
    }

    /// Clears all counts.
    pub fn reset(&self) {
        for b in self.buckets.iter() {
            b.store(0, Ordering::Relaxed);
        }
        self.count.store(0, Ordering::Relaxed);
        self.sum.store(0, Ordering::Relaxed);
        self.min.store(u64::MAX, Ordering::Relaxed);
        self.max.store(0, Ordering::Relaxed);
    }
}

/// One timed span, as read back from the ring.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Span {
    /// The stage timed.
    pub stage: Stage,
    /// Small per-process thread number (1, 2, ... in order of first use).
    pub thread: u32,
    /// Start, nanoseconds since the profiler's creation.
    pub start_ns: u64,
    /// Duration in nanoseconds.
    pub dur_ns: u64,
}

#[derive(Debug)]
struct Slot {
    /// `2 i + 1` while span `i` is written, `2 i + 2` once written.
    seq: AtomicU64,
    stage_thread: AtomicU64,
    start: AtomicU64,
    dur: AtomicU64,
}

static NEXT_THREAD: AtomicU32 = AtomicU32::new(1);
thread_local! {
    static THREAD: Cell<u32> = const { Cell::new(0) };
}

fn thread_number() -> u32 {
    THREAD
        .try_with(|t| {
            if t.get() == 0 {
                t.set(NEXT_THREAD.fetch_add(1, Ordering::Relaxed));
            }
            t.get()
        })
        .unwrap_or(0)
}

/// The profiler: a histogram per stage and a ring of recent spans. Share it by reference
/// (`&'static`, `Arc`); every method takes `&self`.
#[derive(Debug)]
pub struct Profiler {
    origin: Instant,
    stages: Box<[Histogram]>,
    ring: Box<[Slot]>,
    head: AtomicU64,
}

impl Profiler {
    /// A profiler keeping the last `ring_capacity` spans (at least 1); allocates once.
    pub fn new(ring_capacity: usize) -> Self {
        Self {
            origin: Instant::now(),
            stages: Stage::ALL.iter().map(|_| Histogram::new()).collect(),
            ring: (0..ring_capacity.max(1))
                .map(|_| Slot {
                    seq: AtomicU64::new(0),
                    stage_thread: AtomicU64::new(0),
                    start: AtomicU64::new(0),
                    dur: AtomicU64::new(0),
                })
                .collect(),
            head: AtomicU64::new(0),
        }
    }

    /// Nanoseconds since the profiler's creation (reads the monotonic clock).
    #[inline]
    pub fn now_ns(&self) -> u64 {
        self.ns_at(Instant::now())
    }

    /// The profiler's time of `instant`, nanoseconds (0 before its creation).
    #[inline]
    pub fn ns_at(&self, instant: Instant) -> u64 {
        u64::try_from(instant.saturating_duration_since(self.origin).as_nanos()).unwrap_or(u64::MAX)
    }

    /// Records a value (a duration in ns, or a count for [`Unit::Count`] stages); no span.
    #[inline]
    pub fn record(&self, stage: Stage, value: u64) {
        self.stages[stage.index()].record(value);
    }

    /// Records a span that started at `start_ns` (profiler time) and lasted `dur_ns`.
    #[inline]
    pub fn record_span(&self, stage: Stage, start_ns: u64, dur_ns: u64) {
        self.record(stage, dur_ns);
        let i = self.head.fetch_add(1, Ordering::Relaxed);
        let slot = &self.ring[(i % self.ring.len() as u64) as usize];
        slot.seq.store(2 * i + 1, Ordering::Relaxed);
        fence(Ordering::Release);
        let tag = stage.index() as u64 | (u64::from(thread_number()) << 32);
        slot.stage_thread.store(tag, Ordering::Relaxed);
        slot.start.store(start_ns, Ordering::Relaxed);
        slot.dur.store(dur_ns, Ordering::Relaxed);
        slot.seq.store(2 * i + 2, Ordering::Release);
    }

    /// Times a closure as one span of `stage`.
    #[inline]
    pub fn time<R>(&self, stage: Stage, f: impl FnOnce() -> R) -> R {
        let t0 = Instant::now();
        let r = f();
        let t1 = Instant::now();
        let start = self.ns_at(t0);
        self.record_span(stage, start, self.ns_at(t1).saturating_sub(start));
        r
    }

    /// A guard that records a span of `stage` when dropped.
    #[inline]
    pub fn span(&self, stage: Stage) -> SpanGuard<'_> {
        SpanGuard {
            profiler: self,
            stage,
            start: Instant::now(),
        }
    }

    /// The histogram of a stage.
    pub fn histogram(&self, stage: Stage) -> &Histogram {
        &self.stages[stage.index()]
    }

    /// The spans still in the ring, oldest first (spans being overwritten are skipped).
    pub fn recent_spans(&self) -> Vec<Span> {
        let head = self.head.load(Ordering::Acquire);
        let k = self.ring.len() as u64;
        let mut out = Vec::with_capacity(head.min(k) as usize);
        for i in head.saturating_sub(k)..head {
            let slot = &self.ring[(i % k) as usize];
            let s1 = slot.seq.load(Ordering::Acquire);
            if s1 != 2 * i + 2 {
                continue;
            }
            let tag = slot.stage_thread.load(Ordering::Relaxed);
            let start_ns = slot.start.load(Ordering::Relaxed);
            let dur_ns = slot.dur.load(Ordering::Relaxed);
            fence(Ordering::Acquire);
            if slot.seq.load(Ordering::Relaxed) != s1 {
                continue;
            }
            if let Some(stage) = Stage::from_index(tag & 0xffff_ffff) {
                out.push(Span {
                    stage,
                    thread: (tag >> 32) as u32,
                    start_ns,
                    dur_ns,
                });
            }
        }
        out
    }

    /// Writes the recent spans as Chrome-trace JSON (`{"traceEvents":[...]}`), by start time.
    ///
    /// # Errors
    /// Those of `w`.
    pub fn write_chrome_trace(&self, mut w: impl Write) -> io::Result<()> {
        let mut spans = self.recent_spans();
        spans.sort_by_key(|s| (s.start_ns, s.thread));
        w.write_all(b"{\"traceEvents\":[")?;
        for (n, s) in spans.iter().enumerate() {
            if n > 0 {
                w.write_all(b",")?;
            }
            // Names are fixed identifiers (no escaping needed); times in us with ns digits.
            write!(
                w,
                "\n{{\"name\":\"{}\",\"cat\":\"dip\",\"ph\":\"X\",\"ts\":{}.{:03},\"dur\":{}.{:03},\"pid\":1,\"tid\":{}}}",
                s.stage.name(),
                s.start_ns / 1000,
                s.start_ns % 1000,
                s.dur_ns / 1000,
                s.dur_ns % 1000,
                s.thread
            )?;
        }
        w.write_all(b"\n],\"displayTimeUnit\":\"ms\"}\n")
    }

    /// Percentiles of every stage that has values.
    pub fn report(&self) -> Report {
        let rows = Stage::ALL
            .iter()
            .filter_map(|&stage| {
                let h = self.histogram(stage);
                Some(StageReport {
                    stage,
                    count: h.count(),
                    p50: h.percentile(0.50)?,
                    p95: h.percentile(0.95)?,
                    p99: h.percentile(0.99)?,
                    max: h.max()?,
                    mean: h.mean()?,
                })
            })
            .collect();
        Report { rows }
    }

    /// Clears the histograms (the ring keeps its spans).
    pub fn reset(&self) {
        for h in self.stages.iter() {
            h.reset();
        }
    }
}

/// Records a span when dropped (see [`Profiler::span`]).
#[derive(Debug)]
pub struct SpanGuard<'a> {
    profiler: &'a Profiler,
    stage: Stage,
    start: Instant,
}

impl Drop for SpanGuard<'_> {
    fn drop(&mut self) {
        let end = Instant::now();
        let start = self.profiler.ns_at(self.start);
        let dur = self.profiler.ns_at(end).saturating_sub(start);
        self.profiler.record_span(self.stage, start, dur);
    }
}

/// Summary of one stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageReport {
    /// The stage.
    pub stage: Stage,
    /// Values recorded.
    pub count: u64,
    /// Median.
    pub p50: u64,
    /// 95th percentile.
    pub p95: u64,
    /// 99th percentile.
    pub p99: u64,
    /// Largest value (exact).
    pub max: u64,
    /// Mean (exact).
    pub mean: f64,
}

/// Per-stage summaries; `Display` prints a table (times in ns/us/ms/s, counts as numbers).
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// One row per stage with values, in [`Stage::ALL`] order.
    pub rows: Vec<StageReport>,
}

fn fmt_value(unit: Unit, v: f64) -> String {
    match unit {
        Unit::Count => format!("{v:.1}"),
        Unit::Nanos if v < 1e3 => format!("{v:.0} ns"),
        Unit::Nanos if v < 1e6 => format!("{:.2} us", v / 1e3),
        Unit::Nanos if v < 1e9 => format!("{:.2} ms", v / 1e6),
        Unit::Nanos => format!("{:.2} s", v / 1e9),
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{:<14} {:>9} {:>11} {:>11} {:>11} {:>11} {:>11}",
            "stage", "count", "p50", "p95", "p99", "max", "mean"
        )?;
        for r in &self.rows {
            let u = r.stage.unit();
            writeln!(
                f,
                "{:<14} {:>9} {:>11} {:>11} {:>11} {:>11} {:>11}",
                r.stage.name(),
                r.count,
                fmt_value(u, r.p50 as f64),
                fmt_value(u, r.p95 as f64),
                fmt_value(u, r.p99 as f64),
                fmt_value(u, r.max as f64),
                fmt_value(u, r.mean),
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;

pub mod cmd;
pub mod live;
