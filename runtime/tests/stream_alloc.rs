//! The pose stream allocates nothing in steady state: `pose_at`, chunk switches, preemption,
//! the producer's acquire/fill/submit, and a running worker thread.
//!
//! A counting global allocator counts allocations made by threads that armed themselves
//! (a thread-local flag) while the global `MEASURING` flag is set, so other tests' threads in
//! this binary are never counted.

use std::sync::atomic::Ordering;

use dip::motion::pose::{self, FPS, NUM_ROTATIONS, POSE_DIM};
use dip_runtime::stream::{
    CHUNK_FRAMES, ChunkHeader, ChunkRequest, ChunkSource, MonotonicClock, PoseState, StreamConfig,
    pose_stream, spawn_worker,
};
use glam::Vec3;

mod common;
use common::{ALLOCS, ARMED, MEASURING};

fn arm(on: bool) {
    ARMED.with(|a| a.set(on));
}

/// Tests in this file share `MEASURING`: run them one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn motion(t: f64, phase: f32, out: &mut [f32]) {
    let t = t as f32;
    for j in 0..NUM_ROTATIONS {
        let axis = Vec3::new(1.0, 0.2 * j as f32 - 2.0, 0.5).normalize();
        pose::set_joint_aa(out, j, axis * (0.3 + phase + (0.5 * t).sin()));
    }
    pose::set_trans(out, Vec3::new(0.8 * t, 0.1 * t, 0.9));
}

/// Chunks of a smooth motion overlapping by 10 frames; a new epoch restarts at `now`.
/// Arms its thread (the worker) from its `arm_after`-th call on.
struct Source {
    calls: usize,
    arm_after: usize,
    epoch_start: f64,
    epoch: u64,
}

impl ChunkSource for Source {
    fn produce(&mut self, req: ChunkRequest, frames: &mut [f32]) -> Result<ChunkHeader, u32> {
        self.calls += 1;
        if self.calls == self.arm_after {
            arm(true);
        }
        if req.epoch != self.epoch {
            self.epoch = req.epoch;
            self.epoch_start = req.now;
        }
        let start = self.epoch_start + req.index as f64 * 150.0 / f64::from(FPS);
        let phase = 0.05 * req.epoch as f32;
        for (i, f) in frames.chunks_exact_mut(POSE_DIM).enumerate() {
            motion(start + i as f64 / f64::from(FPS), phase, f);
        }
        Ok(ChunkHeader {
            start,
            frames: CHUNK_FRAMES,
        })
    }
}

#[test]
fn pose_at_chunk_switches_and_preemption_allocate_nothing_in_steady_state() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut parts = pose_stream::<4>(StreamConfig::default()).expect("valid config");
    let clock = MonotonicClock::new();
    let mut source = Source {
        calls: 0,
        arm_after: usize::MAX,
        epoch_start: 0.0,
        epoch: 0,
    };
    let mut out = [0.0f32; POSE_DIM];
    // Simulated display time (the source reads the real clock for a new epoch's start; the
    // display runs ahead of it, which is fine for this test).
    let dt = 1.0 / 90.0;
    let mut t = 0.0f64;
    let mut poses = 0usize;
    let mut run = |parts: &mut dip_runtime::stream::StreamParts<4>, seconds: f64| {
        let end = t + seconds;
        while t < end {
            while parts.producer.step(&mut source, &clock) {}
            std::hint::black_box(parts.stream.pose_at(t, &mut out));
            t += dt;
            poses += 1;
        }
    };
    run(&mut parts, 10.0); // warm up: every buffer has been through both queues
    let before = parts.stream.stats();
    ALLOCS.store(0, Ordering::Relaxed);
    MEASURING.store(true, Ordering::Relaxed);
    arm(true);
    for _ in 0..5 {
        run(&mut parts, 9.0);
        parts.epoch.bump(); // preempt: queued chunks go stale, the new motion blends in
    }
    run(&mut parts, 9.0);
    arm(false);
    MEASURING.store(false, Ordering::Relaxed);
    let allocs = ALLOCS.load(Ordering::Relaxed);
    let after = parts.stream.stats();
    assert!(
        after.switches - before.switches >= 15,
        "exercised chunk switches: {before:?} -> {after:?}"
    );
    assert!(after.dropped_stale > before.dropped_stale, "{after:?}");
    assert!(poses > 4000);
    assert_eq!(allocs, 0, "allocations in steady state");
}

#[test]
fn worker_thread_and_display_thread_allocate_nothing_in_steady_state() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let parts = pose_stream::<4>(StreamConfig::default()).expect("valid config");
    let (producer, mut stream) = (parts.producer, parts.stream);
    let clock = MonotonicClock::new();
    let source = Source {
        calls: 0,
        arm_after: 4, // after the first pass over the pool
        epoch_start: 0.0,
        epoch: 0,
    };
    let worker = spawn_worker(producer, source, clock).expect("thread");
    let mut out = [0.0f32; POSE_DIM];
    let dt = 1.0 / 90.0;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    let mut step = 0u64;
    // Warm up outside the measurement, then measure 60 s of simulated display.
    let mut play = |stream: &mut dip_runtime::stream::PoseStream<4>, steps: u64| {
        for _ in 0..steps {
            let t = step as f64 * dt;
            while matches!(
                stream.pose_at(t, &mut out),
                PoseState::Holding | PoseState::Rest
            ) {
                assert!(std::time::Instant::now() < deadline, "worker stalled");
                std::thread::yield_now();
            }
            step += 1;
        }
    };
    play(&mut stream, 900);
    ALLOCS.store(0, Ordering::Relaxed);
    MEASURING.store(true, Ordering::Relaxed);
    arm(true);
    play(&mut stream, 5400);
    arm(false);
    MEASURING.store(false, Ordering::Relaxed);
    let allocs = ALLOCS.load(Ordering::Relaxed);
    let source = worker.stop().expect("worker returns its source");
    // 6300 display steps at 90 Hz = 70 s shown without holding, so chunks of 4 s covering
    // 70 s were made: at least 18 (the queue may be ahead by 0-4 more, depending on load;
    // it was 19 once on a loaded machine, so the old bound of 20 was a timing assumption).
    assert!(
        source.calls >= 18,
        "worker produced {} chunks",
        source.calls
    );
    assert!(stream.stats().switches >= 15, "{:?}", stream.stats());
    assert_eq!(allocs, 0, "allocations on the worker or display thread");
}

#[test]
fn the_counter_sees_allocations_of_armed_threads() {
    // Guards the two tests above against a counter that cannot count.
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    ALLOCS.store(0, Ordering::Relaxed);
    MEASURING.store(true, Ordering::Relaxed);
    arm(true);
    let v = std::hint::black_box(vec![1u8; 100]);
    arm(false);
    MEASURING.store(false, Ordering::Relaxed);
    drop(v);
    assert_eq!(ALLOCS.load(Ordering::Relaxed), 1);
}
