//! Behaviour of the pose stream: sampling, holding, rejection, preemption, queues, worker.

use dip::motion::pose::{self, FPS, NUM_ROTATIONS, POSE_DIM};
use dip_runtime::stream::{
    CHUNK_FRAMES, Chunk, ChunkHeader, ChunkRequest, ChunkSource, MonotonicClock, PoseState,
    ProducerErrorKind, StreamConfig, pose_stream, spawn_worker,
};
use glam::{Quat, Vec3};

/// A smooth motion: every rotation turns about its own axis at its own rate, the root walks.
/// `phase` shifts all angles (a different but nearby motion for a new command).
fn motion(t: f64, phase: f32, out: &mut [f32]) {
    let t = t as f32;
    for j in 0..NUM_ROTATIONS {
        let axis = Vec3::new(1.0, 0.3 * j as f32 - 2.0, 0.5).normalize();
        let rate = 0.4 + 0.03 * j as f32;
        pose::set_joint_aa(out, j, axis * (0.3 + phase + (rate * t).sin()));
    }
    pose::set_trans(out, Vec3::new(0.8 * t, 0.1 * t + phase, 0.9));
}

/// Fills a chunk of `len` frames of `motion(phase)` starting at time `start`.
fn fill(chunk: &mut Chunk, epoch: u64, start: f64, len: usize, phase: f32) {
    for (i, f) in chunk
        .buffer_mut()
        .chunks_exact_mut(POSE_DIM)
        .enumerate()
        .take(len)
    {
        motion(start + i as f64 / f64::from(FPS), phase, f);
    }
    chunk.set_header(epoch, start, len).expect("valid header");
}

/// Largest rotation angle (radians) and translation distance between two poses.
fn pose_change(a: &[f32], b: &[f32]) -> (f32, f32) {
    let mut ang = 0.0f32;
    for j in 0..NUM_ROTATIONS {
        let qa = Quat::from_scaled_axis(pose::joint_aa(a, j));
        let qb = Quat::from_scaled_axis(pose::joint_aa(b, j));
        // 2 atan2(|v|, |w|) of qa^-1 qb: accurate for small angles (acos of the dot is not).
        let d = qa.inverse() * qb;
        ang = ang.max(2.0 * d.xyz().length().atan2(d.w.abs()));
    }
    (ang, (pose::trans(a) - pose::trans(b)).length())
}

fn send(
    producer: &mut dip_runtime::stream::ChunkProducer<8>,
    epoch: u64,
    start: f64,
    len: usize,
    phase: f32,
) {
    let mut c = producer.acquire().expect("a free buffer");
    fill(&mut c, epoch, start, len, phase);
    producer.submit(c).expect("room in the queue");
}

#[test]
fn rest_pose_is_shown_before_the_first_chunk_starts() {
    let mut rest = [0.0; POSE_DIM];
    rest[5] = 0.25;
    let config = StreamConfig {
        rest_pose: rest,
        ..StreamConfig::default()
    };
    let mut parts = pose_stream::<8>(config).expect("valid config");
    let mut out = [1.0; POSE_DIM];
    assert_eq!(parts.stream.pose_at(3.0, &mut out), PoseState::Rest);
    assert_eq!(out, rest);
    send(&mut parts.producer, 0, 10.0, CHUNK_FRAMES, 0.0);
    assert_eq!(parts.stream.pose_at(9.99, &mut out), PoseState::Rest);
    assert_eq!(out, rest);
    assert_eq!(parts.stream.queued(), 1);
    assert_ne!(parts.stream.pose_at(10.0, &mut out), PoseState::Rest);
    assert_eq!(parts.stream.queued(), 0);
}

#[test]
fn pose_at_frame_times_equals_the_frames_and_interpolates_between() {
    let config = StreamConfig {
        blend_window: 1e-9,
        ..StreamConfig::default()
    };
    let mut parts = pose_stream::<8>(config).expect("valid config");
    let start = 12.3456;
    send(&mut parts.producer, 0, start, CHUNK_FRAMES, 0.0);
    let mut out = [0.0; POSE_DIM];
    let mut want = [0.0; POSE_DIM];
    parts.stream.pose_at(start, &mut out);
    for i in [1usize, 2, 17, 80, 159] {
        let t = start + i as f64 / 40.0;
        assert_eq!(parts.stream.pose_at(t, &mut out), PoseState::Playing);
        motion(t, 0.0, &mut want);
        assert_eq!(out, want, "frame {i}");
    }
    // Between frames: on the slerp, within the chord error of the smooth motion, h^2/8 *
    // max angular acceleration (rate^2 <= 1.07) = 8.3e-5 rad at h = 1/40 s; translation is
    // linear, so exact up to f32 rounding.
    for k in [10.5, 33.5, 100.25, 158.9] {
        let t = start + k / 40.0;
        parts.stream.pose_at(t, &mut out);
        motion(t, 0.0, &mut want);
        let (ang, dist) = pose_change(&out, &want);
        assert!(ang < 1.2e-4 && dist < 1e-5, "frame {k}: {ang} {dist}");
    }
}

#[test]
fn last_frame_is_held_past_the_end() {
    let mut parts = pose_stream::<8>(StreamConfig::default()).expect("valid config");
    send(&mut parts.producer, 0, 0.0, 10, 0.0);
    let mut out = [0.0; POSE_DIM];
    let mut last = [0.0; POSE_DIM];
    motion(9.0 / 40.0, 0.0, &mut last);
    for t in [0.0, 0.5, 1.0, 100.0] {
        parts.stream.pose_at(t, &mut out);
    }
    assert_eq!(parts.stream.pose_at(1e4, &mut out), PoseState::Holding);
    assert_eq!(out, last);
    // A non-finite display time changes nothing.
    assert_eq!(parts.stream.pose_at(f64::NAN, &mut out), PoseState::Holding);
    assert_eq!(out, last);
}

#[test]
fn chunk_with_a_non_finite_value_is_rejected_and_the_last_good_pose_held() {
    let mut parts = pose_stream::<8>(StreamConfig::default()).expect("valid config");
    send(&mut parts.producer, 0, 0.0, CHUNK_FRAMES, 0.0);
    let mut out = [0.0; POSE_DIM];
    parts.stream.pose_at(0.0, &mut out); // switch (and blend in from rest until 0.25 s)
    parts.stream.pose_at(1.0, &mut out);
    for (k, bad) in [(0usize, f32::NAN), (1, f32::INFINITY)] {
        let mut c = parts.producer.acquire().expect("buffer");
        fill(&mut c, 0, 2.0 + k as f64, CHUNK_FRAMES, 0.0);
        c.buffer_mut()[5 * POSE_DIM + 7] = bad;
        parts.producer.submit(c).expect("room");
    }
    let mut c = parts.producer.acquire().expect("buffer");
    fill(&mut c, 0, 2.5, CHUNK_FRAMES, 0.0);
    c.set_header(0, f64::NAN, CHUNK_FRAMES).expect("header");
    parts.producer.submit(c).expect("room");
    // Past the end of the good chunk: it is held, the bad ones never shown.
    for i in 0..200 {
        let t = 1.0 + i as f64 * 0.05;
        parts.stream.pose_at(t, &mut out);
        assert!(out.iter().all(|x| x.is_finite()));
        let mut want = [0.0; POSE_DIM];
        motion(t.min(159.0 / 40.0), 0.0, &mut want);
        let (ang, dist) = pose_change(&out, &want);
        assert!(ang < 1.2e-4 && dist < 1e-5, "t {t}: shows the good chunk");
    }
    assert_eq!(parts.stream.stats().rejected_non_finite, 3);
    // A later good chunk still plays.
    send(&mut parts.producer, 0, 20.0, CHUNK_FRAMES, 0.0);
    parts.stream.pose_at(21.0, &mut out);
    let mut want = [0.0; POSE_DIM];
    motion(21.0, 0.0, &mut want);
    assert_eq!(out, want);
}

#[test]
fn full_queue_hands_the_chunk_back_and_empty_pool_gives_none() {
    let mut parts = pose_stream::<4>(StreamConfig::default()).expect("valid config");
    // N = 4: three buffers in the pool, the queue holds three.
    let bufs: Vec<Chunk> = (0..3)
        .map(|_| parts.producer.acquire().expect("pooled"))
        .collect();
    assert!(parts.producer.acquire().is_none(), "pool exhausted");
    for (i, mut c) in bufs.into_iter().enumerate() {
        fill(&mut c, 0, i as f64, CHUNK_FRAMES, 0.0);
        parts.producer.submit(c).expect("room");
    }
    assert_eq!(parts.producer.queued(), 3);
    let extra = Chunk::new();
    let back = parts
        .producer
        .submit(extra)
        .expect_err("full queue hands the chunk back");
    assert_eq!(back.len(), CHUNK_FRAMES);
    // The consumer switches through them and recycles the spent buffers.
    let mut out = [0.0; POSE_DIM];
    parts.stream.pose_at(2.5, &mut out);
    assert_eq!(parts.stream.queued(), 0);
    assert_eq!(parts.stream.stats().switches, 3);
    assert!(parts.producer.acquire().is_some() && parts.producer.acquire().is_some());
    assert!(
        parts.producer.acquire().is_none(),
        "one buffer is being displayed"
    );
}

#[test]
fn preemption_drops_stale_chunks_and_blends_in_without_jumps() {
    let config = StreamConfig {
        rest_pose: {
            let mut r = [0.0; POSE_DIM];
            motion(0.0, 0.0, &mut r);
            r
        },
        blend_window: 0.25,
    };
    let mut parts = pose_stream::<8>(config).expect("valid config");
    // Old command: two chunks queued ahead.
    send(&mut parts.producer, 0, 0.0, CHUNK_FRAMES, 0.0);
    send(&mut parts.producer, 0, 150.0 / 40.0, CHUNK_FRAMES, 0.0);
    let dt = 1.0 / 90.0;
    let mut out = [0.0; POSE_DIM];
    let mut prev = [0.0; POSE_DIM];
    let mut max_step = (0.0f32, 0.0f32);
    let mut step = 0usize;
    let mut run = |stream: &mut dip_runtime::stream::PoseStream<8>,
                   until: f64,
                   out: &mut [f32; POSE_DIM],
                   prev: &mut [f32; POSE_DIM],
                   max_step: &mut (f32, f32)| {
        loop {
            let t = step as f64 * dt;
            if t >= until {
                break;
            }
            stream.pose_at(t, out);
            if step > 0 {
                let (a, d) = pose_change(prev, out);
                max_step.0 = max_step.0.max(a);
                max_step.1 = max_step.1.max(d);
            }
            *prev = *out;
            step += 1;
        }
    };
    run(&mut parts.stream, 1.0, &mut out, &mut prev, &mut max_step);
    assert_eq!(parts.stream.queued(), 1);
    // New command: bump, then the new motion (a nearby but different motion) from t = 1.2.
    let e = parts.epoch.bump();
    assert_eq!(parts.producer.epoch(), e);
    send(&mut parts.producer, e, 1.2, CHUNK_FRAMES, 0.1);
    run(
        &mut parts.stream,
        1.2 + 0.5 * dt,
        &mut out,
        &mut prev,
        &mut max_step,
    );
    assert_eq!(
        parts.stream.stats().dropped_stale,
        1,
        "the queued old chunk is dropped"
    );
    assert_eq!(parts.stream.displayed_epoch(), Some(e));
    let mut state = PoseState::Rest;
    let mut blending_steps = 0;
    let mut run_states = |stream: &mut dip_runtime::stream::PoseStream<8>, until: f64| {
        loop {
            let t = step as f64 * dt;
            if t >= until {
                break;
            }
            state = stream.pose_at(t, &mut out);
            blending_steps += usize::from(state == PoseState::Blending);
            let (a, d) = pose_change(&prev, &out);
            max_step.0 = max_step.0.max(a);
            max_step.1 = max_step.1.max(d);
            prev = out;
            step += 1;
        }
    };
    run_states(&mut parts.stream, 3.0);
    assert_eq!(state, PoseState::Playing);
    // After the blend: exactly the new motion.
    let mut want = [0.0; POSE_DIM];
    let t_end = (step - 1) as f64 * dt;
    motion(t_end, 0.1, &mut want);
    let (a, d) = pose_change(&prev, &want);
    assert!(a < 1.2e-4 && d < 1e-5, "{a} {d}");
    // No display step moved further than the motion itself moves in one 40 fps frame.
    let mut own = (0.0f32, 0.0f32);
    let (mut f0, mut f1) = ([0.0; POSE_DIM], [0.0; POSE_DIM]);
    for phase in [0.0, 0.1] {
        for i in 0..160 {
            motion(i as f64 / 40.0, phase, &mut f0);
            motion((i + 1) as f64 / 40.0, phase, &mut f1);
            let (a, d) = pose_change(&f0, &f1);
            own = (own.0.max(a), own.1.max(d));
        }
    }
    assert!(
        max_step.0 <= own.0 && max_step.1 <= own.1,
        "display step {max_step:?} vs motion frame {own:?}"
    );
    // The blend lasted the window (0.25 s at 90 Hz, about 22 steps).
    assert!((20..=24).contains(&blending_steps), "{blending_steps}");
}

/// Plays `motion(phase 0)` as consecutive chunks overlapping by 10 frames.
struct ClipSource {
    fail_at: Option<u64>,
}

impl ChunkSource for ClipSource {
    fn produce(&mut self, req: ChunkRequest, frames: &mut [f32]) -> Result<ChunkHeader, u32> {
        if self.fail_at == Some(req.index) {
            self.fail_at = None;
            return Err(7);
        }
        let start = req.index as f64 * 150.0 / 40.0;
        for (i, f) in frames.chunks_exact_mut(POSE_DIM).enumerate() {
            motion(start + i as f64 / 40.0, 0.0, f);
        }
        Ok(ChunkHeader {
            start,
            frames: CHUNK_FRAMES,
        })
    }
}

#[test]
fn source_errors_reach_the_error_queue_without_blocking() {
    let mut parts = pose_stream::<8>(StreamConfig::default()).expect("valid config");
    let clock = MonotonicClock::new();
    let mut source = ClipSource { fail_at: Some(1) };
    assert!(parts.producer.step(&mut source, &clock));
    assert!(
        !parts.producer.step(&mut source, &clock),
        "index 1 fails once"
    );
    let err = parts.errors.poll().expect("an error");
    assert_eq!(err.kind, ProducerErrorKind::Source(7));
    assert!(parts.errors.poll().is_none());
    assert!(parts.producer.step(&mut source, &clock), "retried");
    assert_eq!(parts.producer.queued(), 2);
}

#[test]
fn worker_thread_keeps_the_stream_fed_across_chunk_switches() {
    let parts = pose_stream::<4>(StreamConfig::default()).expect("valid config");
    let (producer, mut stream) = (parts.producer, parts.stream);
    let worker = spawn_worker(
        producer,
        ClipSource { fail_at: None },
        MonotonicClock::new(),
    )
    .expect("thread");
    let mut out = [0.0; POSE_DIM];
    let mut want = [0.0; POSE_DIM];
    // 30 s of display at 90 Hz, as fast as the worker can feed it.
    let dt = 1.0 / 90.0;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    for step in 0..2700 {
        let t = step as f64 * dt;
        while stream.pose_at(t, &mut out) != PoseState::Playing
            && stream.pose_at(t, &mut out) != PoseState::Blending
        {
            assert!(
                std::time::Instant::now() < deadline,
                "worker stalled at t = {t}"
            );
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        if t > 0.3 {
            motion(t, 0.0, &mut want);
            let (a, d) = pose_change(&out, &want);
            assert!(a < 1.2e-4 && d < 1e-5, "t {t}: {a} {d}");
        }
    }
    assert!(stream.stats().switches >= 8, "{:?}", stream.stats());
    assert!(worker.stop().is_some());
}
