//! The display side of `dip profile` allocates nothing per frame: `Display::frame` (timed
//! `pose_at`, queue depth into the profiler) and `Display::note_first_pose`, across chunk
//! switches and a preemption. Counting allocator as in `stream_alloc.rs` (tests/common).

use std::sync::atomic::Ordering;

use dip::motion::pose::{self, FPS, NUM_ROTATIONS, POSE_DIM};
use dip_runtime::profile::cmd::Display;
use dip_runtime::profile::live::{LiveCommands, Submitted};
use dip_runtime::profile::{Profiler, Stage};
use dip_runtime::stream::{
    CHUNK_FRAMES, ChunkHeader, ChunkRequest, ChunkSource, MonotonicClock, StreamConfig, pose_stream,
};
use glam::Vec3;

mod common;
use common::{ALLOCS, ARMED, MEASURING};

/// Chunks of a smooth motion overlapping by 10 frames; a new epoch starts at `now`.
struct Source {
    epoch: u64,
    epoch_start: f64,
}

impl ChunkSource for Source {
    fn produce(&mut self, req: ChunkRequest, frames: &mut [f32]) -> Result<ChunkHeader, u32> {
        if req.epoch != self.epoch {
            self.epoch = req.epoch;
            self.epoch_start = req.now;
        }
        let start = self.epoch_start + req.index as f64 * 150.0 / f64::from(FPS);
        for (i, f) in frames.chunks_exact_mut(POSE_DIM).enumerate() {
            let t = (start + i as f64 / f64::from(FPS)) as f32;
            for j in 0..NUM_ROTATIONS {
                let axis = Vec3::new(1.0, 0.2 * j as f32 - 2.0, 0.5).normalize();
                pose::set_joint_aa(f, j, axis * (0.3 + (0.5 * t).sin()));
            }
            pose::set_trans(f, Vec3::new(0.8 * t, 0.1 * t, 0.9));
        }
        Ok(ChunkHeader {
            start,
            frames: CHUNK_FRAMES,
        })
    }
}

#[test]
fn display_frames_and_first_pose_notes_allocate_nothing() {
    let mut parts = pose_stream::<4>(StreamConfig::default()).expect("valid config");
    let clock = MonotonicClock::new();
    let commands = LiveCommands::new(parts.epoch.clone(), clock);
    let prof = Profiler::new(256);
    let mut display = Display::new(&prof, 90.0);
    let mut source = Source {
        epoch: 0,
        epoch_start: 0.0,
    };
    let mut subs: [Option<Submitted>; 2] = [None, None];
    // Commands are submitted outside the measured frames (submission allocates the task list).
    subs[0] = Some(commands.submit(Vec::new()));
    let mut t = clock.now();
    let mut frames = |display: &mut Display<'_>,
                      parts: &mut dip_runtime::stream::StreamParts<4>,
                      subs: &[Option<Submitted>; 2],
                      n: usize| {
        for _ in 0..n {
            while parts.producer.step(&mut source, &clock) {}
            display.frame(&mut parts.stream, t);
            for s in subs.iter().flatten() {
                display.note_first_pose(&parts.stream, s, &clock);
            }
            t += 1.0 / 90.0;
        }
    };
    frames(&mut display, &mut parts, &subs, 90); // warm up: every buffer through both queues
    ALLOCS.store(0, Ordering::Relaxed);
    MEASURING.store(true, Ordering::Relaxed);
    ARMED.with(|a| a.set(true));
    frames(&mut display, &mut parts, &subs, 900);
    ARMED.with(|a| a.set(false));
    subs[1] = Some(commands.submit(Vec::new()));
    ARMED.with(|a| a.set(true));
    frames(&mut display, &mut parts, &subs, 900);
    ARMED.with(|a| a.set(false));
    MEASURING.store(false, Ordering::Relaxed);
    let allocs = ALLOCS.load(Ordering::Relaxed);
    let st = parts.stream.stats();
    assert!(st.switches >= 4, "{st:?}");
    assert!(display.first_shown(1).is_some() && display.first_shown(2).is_some());
    assert_eq!(prof.histogram(Stage::PoseSample).count(), 1890);
    assert_eq!(prof.histogram(Stage::FirstPose).count(), 2);
    assert_eq!(allocs, 0, "allocations on the display side");
}
