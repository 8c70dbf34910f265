//! Pose stream latency on the display thread, and the profiler's own cost.
//!
//! - `pose_at latency distribution` (printed, not a criterion group): 1e6 `pose_at` calls at
//!   90 Hz display times over a 40 fps motion, each timed alone; chunks are refilled between
//!   calls (untimed), so about one call in 337 switches chunk and a preemption every 10 s
//!   blends a new command in. Prints p50/p99/p99.9/max of all calls and of the switching calls.
//!   Target: p99 <= 20 us (issue 7). Guards regressions in interpolation (22 slerps per call)
//!   and in chunk handover (NaN scan of 11k floats plus queue traffic).
//! - `pose_at/steady`, `pose_at/blending`: criterion times of one call inside a chunk, and
//!   one call during a preemption blend (slerp + power-space blend).
//! - `chunk_switch`: one `pose_at` call that switches to a queued chunk of the same command.
//! - `profiler/record_span`: one span into the histograms and the ring (the cost of staying on).
use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use dip::motion::pose::{self, FPS, NUM_ROTATIONS, POSE_DIM};
use dip_runtime::profile::{Profiler, Stage};
use dip_runtime::stream::{
    CHUNK_FRAMES, ChunkHeader, ChunkRequest, ChunkSource, MonotonicClock, StreamConfig,
    StreamParts, pose_stream,
};
use glam::Vec3;

fn motion(t: f64, phase: f32, out: &mut [f32]) {
    let t = t as f32;
    for j in 0..NUM_ROTATIONS {
        let axis = Vec3::new(1.0, 0.2 * j as f32 - 2.0, 0.5).normalize();
        pose::set_joint_aa(out, j, axis * (0.3 + phase + (0.5 * t + j as f32).sin()));
    }
    pose::set_trans(out, Vec3::new(0.8 * t, 0.1 * t, 0.9));
}

/// Consecutive chunks overlapping by 10 frames; a new epoch restarts at `next_epoch_start`.
struct Source {
    epoch: u64,
    epoch_start: f64,
    next_epoch_start: f64,
}

impl ChunkSource for Source {
    fn produce(&mut self, req: ChunkRequest, frames: &mut [f32]) -> Result<ChunkHeader, u32> {
        if req.epoch != self.epoch {
            self.epoch = req.epoch;
            self.epoch_start = self.next_epoch_start;
        }
        let start = self.epoch_start + req.index as f64 * 150.0 / f64::from(FPS);
        for (i, f) in frames.chunks_exact_mut(POSE_DIM).enumerate() {
            motion(
                start + i as f64 / f64::from(FPS),
                0.05 * req.epoch as f32,
                f,
            );
        }
        Ok(ChunkHeader {
            start,
            frames: CHUNK_FRAMES,
        })
    }
}

const N: usize = 4;
const DT: f64 = 1.0 / 90.0;

fn setup() -> (StreamParts<N>, Source, MonotonicClock) {
    let parts = pose_stream::<N>(StreamConfig::default()).expect("valid config");
    let source = Source {
        epoch: 0,
        epoch_start: 0.0,
        next_epoch_start: 0.0,
    };
    (parts, source, MonotonicClock::new())
}

fn pct(sorted: &[u64], q: f64) -> u64 {
    sorted[((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

fn latency_distribution() {
    const CALLS: usize = 1_000_000;
    let (mut parts, mut source, clock) = setup();
    let profiler = Profiler::new(1024);
    let mut out = [0.0f32; POSE_DIM];
    let mut all = Vec::with_capacity(CALLS);
    let mut switching = Vec::new();
    // Timer overhead: two Instant::now with nothing between.
    let mut overhead = Vec::with_capacity(10_000);
    for _ in 0..10_000 {
        let t0 = Instant::now();
        overhead.push(t0.elapsed().as_nanos() as u64);
    }
    overhead.sort_unstable();
    for i in 0..CALLS {
        let t = i as f64 * DT;
        if i % 900 == 899 {
            // A new command every 10 s of display time, starting 0.2 s later.
            source.next_epoch_start = t + 0.2;
            parts.epoch.bump();
        }
        while parts.producer.step(&mut source, &clock) {}
        let before = parts.stream.stats().switches;
        let t0 = Instant::now();
        black_box(parts.stream.pose_at(black_box(t), &mut out));
        let ns = t0.elapsed().as_nanos() as u64;
        all.push(ns);
        profiler.record(Stage::PoseSample, ns);
        if parts.stream.stats().switches != before {
            switching.push(ns);
        }
    }
    all.sort_unstable();
    switching.sort_unstable();
    let stats = parts.stream.stats();
    println!("pose_at latency over {CALLS} calls (90 Hz display times, 40 fps chunks):");
    println!(
        "  all calls:       p50 {:>6} ns  p99 {:>6} ns  p99.9 {:>6} ns  max {:>8} ns",
        pct(&all, 0.5),
        pct(&all, 0.99),
        pct(&all, 0.999),
        all[all.len() - 1]
    );
    println!(
        "  switching calls: n {}  p50 {:>6} ns  p99 {:>6} ns  max {:>8} ns",
        switching.len(),
        pct(&switching, 0.5),
        pct(&switching, 0.99),
        switching[switching.len() - 1]
    );
    println!(
        "  timer overhead (Instant pair): p50 {} ns; stream stats {stats:?}",
        pct(&overhead, 0.5)
    );
    println!(
        "  profiler table of the same samples:\n{}",
        profiler.report()
    );
}

fn bench(c: &mut Criterion) {
    latency_distribution();

    let mut g = c.benchmark_group("pose_at");
    // Steady: inside one long-lived chunk.
    let (mut parts, mut source, clock) = setup();
    parts.producer.step(&mut source, &clock);
    let mut out = [0.0f32; POSE_DIM];
    parts.stream.pose_at(0.0, &mut out);
    let mut k = 0u64;
    g.bench_function("steady", |b| {
        b.iter(|| {
            // Display times cycling 0.5 .. 3.5 s (past the initial blend-in).
            k = (k + 1) % 270;
            let t = 0.5 + k as f64 * DT;
            black_box(parts.stream.pose_at(black_box(t), &mut out))
        })
    });
    // Blending: a new command's chunk switched in at t = 1.0, sampled inside its window.
    let (mut parts, mut source, clock) = setup();
    parts.producer.step(&mut source, &clock);
    parts.stream.pose_at(0.5, &mut out);
    parts.epoch.bump();
    source.next_epoch_start = 1.0;
    parts.producer.step(&mut source, &clock);
    parts.stream.pose_at(1.0, &mut out);
    g.bench_function("blending", |b| {
        b.iter(|| {
            k = (k + 1) % 20;
            let t = 1.0 + 0.01 * k as f64;
            black_box(parts.stream.pose_at(black_box(t), &mut out))
        })
    });
    g.finish();

    c.bench_function("chunk_switch", |b| {
        b.iter_custom(|iters| {
            let (mut parts, mut source, clock) = setup();
            let mut out = [0.0f32; POSE_DIM];
            let mut total = Duration::ZERO;
            let mut next = 0.0f64;
            for _ in 0..iters {
                while parts.producer.step(&mut source, &clock) {}
                // Exactly at the queued chunk's start: this call switches.
                let t0 = Instant::now();
                black_box(parts.stream.pose_at(black_box(next), &mut out));
                total += t0.elapsed();
                next += 150.0 / f64::from(FPS);
            }
            total
        })
    });

    let profiler = Profiler::new(4096);
    let mut t = 0u64;
    c.bench_function("profiler/record_span", |b| {
        b.iter(|| {
            t += 1000;
            profiler.record_span(Stage::Fk, black_box(t), black_box(1234));
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    targets = bench
}
criterion_main!(benches);
