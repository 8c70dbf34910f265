//! One reward call per action, before and after: `Rewards::evaluate_reference` (the dense
//! path: every point set skinned for every frame, every term, dense point gradients) against
//! `Rewards::evaluate` (only what the nonzero-weight terms read, foot minima folded over
//! trajectories SIMD over frames, sparse point gradients), both with the gradient, on the
//! same 160-frame clip and room as `benches/reward.rs`.
//!
//! Prints, per action, the median ms per call of each path (rounds interleave the two, so
//! both see the same load) and the split into FK forward (joints and skinned points), terms
//! (losses, minima, SDF queries) and VJP (point gradients to joints, backprop to poses), from
//! `evaluate_profiled` / the reference's phases. Guards the per-guidance-iteration reward
//! cost: a guided chunk makes 16 such calls (K = 2 iterations x 8 steps).
//! Rows: the synthetic clip of `benches/reward.rs` per action, and (`Locomotion CMU`) 160
//! frames of the real CMU walk 05_01 when the shared data folder has it.
//! Measured 2026-12-13 on the 2-core dev VM (load ~3 from other work, medians, warm):
//! locomotion 1.601 -> 0.523 ms (3.06x), CMU walk 1.549 -> 0.540 (2.87x), sit 1.668 -> 0.592
//! (2.82x), lie 1.826 -> 0.409 (4.47x); cold 2.7-4.3x. The "before" path shares the faster
//! joint chain (backprop 0.125 -> 0.068 ms), so it slightly understates the old code:
//! `benches/reward.rs` at main 5458323 vs this branch, back to back: 1.57 -> 0.54 ms
//! (locomotion), 1.60 -> 0.63 (sit), 1.78 -> 0.43 (lie).
//! Run: `cargo bench -p dip --bench reward_call` (`DIP_BENCH_ROUNDS` rounds of 20 calls each).
use dip::body::BodyModel;
use dip::body::fk::POSE_DIM;
use dip::reward::{Action, Goal, RewardPhases, RewardScratch, RewardTask, Rewards};
use glam::{Vec2, Vec3};
use std::hint::black_box;
use std::time::Instant;

#[path = "common/reward_room.rs"]
mod reward_room;
use reward_room::{FRAMES, Room, clip, history_joints};
const PER_ROUND: usize = 20;

/// 160 frames of CMU 05_01 ("walk") through the dataset pipeline (40 fps, retargeted, floor
/// fixed), from the shared data folder; None when it is not there.
fn cmu_walk() -> Option<Vec<f32>> {
    use dip::mocap::{bvh::Bvh, dataset, resample::RotationClip, retarget};
    let path = dip::scene::load::shared_data_path("mocap/cmu/bvh/05/05_01.bvh")?;
    let bvh = Bvh::from_path(&path).map_err(|e| eprintln!("{e}")).ok()?;
    let body = BodyModel::embedded();
    let skip = dataset::leading_padding_frames(&bvh);
    let rt = retarget::Retargeter::new(
        body,
        bvh.joints(),
        "05_01",
        dip::mocap::euler::CMU_METRES_PER_UNIT,
    )
    .map_err(|e| eprintln!("{e}"))
    .ok()?;
    let clip = RotationClip::from_bvh(&bvh, skip)
        .resample(1.0 / f64::from(dip::motion::pose::FPS))
        .map_err(|e| eprintln!("{e}"))
        .ok()?;
    let mut poses = rt.retarget_clip(&clip).map_err(|e| eprintln!("{e}")).ok()?;
    let fk = dip::body::fk::ForwardKinematics::new(body);
    let mut st = dip::body::fk::FkState::with_capacity(clip.n_frames());
    fk.forward(&poses, &mut st);
    let mut joints = st.joints().to_vec();
    retarget::fix_floor(&mut poses, &mut joints, rt.rest_foot_height());
    if poses.len() < FRAMES * POSE_DIM {
        eprintln!("{}: {} frames only", path.display(), poses.len() / POSE_DIM);
        return None;
    }
    Some(poses[..FRAMES * POSE_DIM].to_vec())
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Writes every cache line of `junk` (evicts the reward's buffers from L1/L2).
fn evict(junk: &mut [u8]) {
    for (i, b) in junk.iter_mut().step_by(64).enumerate() {
        *b = b.wrapping_add(i as u8);
    }
    black_box(&junk);
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

fn ms(p: &RewardPhases) -> [f64; 3] {
    let n = p.calls.max(1) as f64;
    [p.fk, p.terms, p.vjp].map(|d| d.as_secs_f64() * 1e3 / n)
}

fn main() {
    let rounds: usize = std::env::var("DIP_BENCH_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(25);
    // For profiling the new path alone (the table's "before" column is then empty).
    let fast_only = std::env::var_os("DIP_BENCH_FAST_ONLY").is_some();
    let ref_only = std::env::var_os("DIP_BENCH_REF_ONLY").is_some();
    println!("load average at start: {}", loadavg());
    let body = BodyModel::embedded();
    let poses = clip();
    let room = Room::with_sofa();
    let history = history_joints(body, &poses, &room);
    let mut grad = vec![0.0f32; poses.len()];
    let mut grad_ref = vec![0.0f32; poses.len()];
    let mut junk = vec![0u8; 16 << 20];
    println!("median ms per call (warm: back to back; cold: 16 MiB written between calls)");
    println!(
        "{:<11} {:>6} {:>6} {:>6} | {:>6} {:>6} {:>6} | {:>19} | {:>19} | {:>8}",
        "action",
        "before",
        "after",
        "warm",
        "before",
        "after",
        "cold",
        "before fk/terms/vjp",
        "after fk/terms/vjp",
        "max |dg|"
    );
    let walk = cmu_walk();
    if walk.is_none() {
        println!("(CMU 05_01 not found under the shared data folder: no real-walk row)");
    }
    for (action, goal, real) in [
        (
            Action::Locomotion,
            Goal::Reach {
                target: Vec2::new(0.5, 3.0),
                speed: 1.0,
            },
            false,
        ),
        (
            Action::Locomotion,
            Goal::Reach {
                target: Vec2::new(0.5, 3.0),
                speed: 1.0,
            },
            true,
        ),
        (
            Action::Sit,
            Goal::Interact {
                pelvis: Vec3::new(0.0, 2.0, 0.5),
                facing: Some(Vec3::NEG_Y),
                frames: 20,
            },
            false,
        ),
        (
            Action::Lie,
            Goal::Interact {
                pelvis: Vec3::new(0.0, 2.0, 0.55),
                facing: Some(Vec3::Z),
                frames: 20,
            },
            false,
        ),
    ] {
        let poses = match (real, &walk) {
            (false, _) => &poses,
            (true, Some(w)) => w,
            (true, None) => continue,
        };
        let rewards = Rewards::for_action(body, action).expect("body sets");
        let mut scratch = RewardScratch::new(&rewards, FRAMES);
        let mut scratch_ref = RewardScratch::new(&rewards, FRAMES);
        let task = RewardTask {
            action,
            history: &history,
            goal,
        };
        // [warm, cold] x [before, after]: warm = back-to-back calls; cold = 16 MiB written
        // between calls (untimed), as the network's weights and activations do in a chunk.
        let mut t: [[Vec<f64>; 2]; 2] = Default::default();
        for _ in 0..rounds {
            for cold in [false, true] {
                for fast in [false, true] {
                    if (fast && ref_only) || (!fast && fast_only) {
                        continue;
                    }
                    for _ in 0..PER_ROUND {
                        if cold {
                            evict(&mut junk);
                        }
                        let t0 = Instant::now();
                        if fast {
                            black_box(rewards.evaluate(
                                black_box(poses),
                                &task,
                                &room,
                                &mut scratch,
                                Some(&mut grad),
                            ));
                        } else {
                            black_box(rewards.evaluate_reference(
                                black_box(poses),
                                &task,
                                &room,
                                &mut scratch_ref,
                                Some(&mut grad_ref),
                                None,
                            ));
                        }
                        t[cold as usize][fast as usize].push(t0.elapsed().as_secs_f64() * 1e3);
                    }
                }
            }
        }
        let (mut pb, mut pa) = (RewardPhases::default(), RewardPhases::default());
        for _ in 0..rounds * PER_ROUND / 4 {
            rewards.evaluate_reference(
                poses,
                &task,
                &room,
                &mut scratch_ref,
                Some(&mut grad_ref),
                Some(&mut pb),
            );
            rewards.evaluate_profiled(poses, &task, &room, &mut scratch, Some(&mut grad), &mut pa);
        }
        let dg = grad
            .iter()
            .zip(&grad_ref)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        let [[wb, wa], [cb, ca]] = t.map(|v| v.map(|mut x| median(&mut x)));
        let f = |p: [f64; 3]| format!("{:.3}/{:.3}/{:.3}", p[0], p[1], p[2]);
        println!(
            "{:<11} {:>6.3} {:>6.3} {:>5.2}x | {:>6.3} {:>6.3} {:>5.2}x | {:>19} | {:>19} | {:>8.1e}",
            format!("{action:?}{}", if real { " CMU" } else { "" }),
            wb,
            wa,
            wb / wa,
            cb,
            ca,
            cb / ca,
            f(ms(&pb)),
            f(ms(&pa)),
            dg
        );
        let (culled, all) = scratch.feet_culled();
        if all > 0 {
            // The same call without the culling, interleaved with the culled one.
            let plain = Rewards::for_action(body, action)
                .expect("body sets")
                .without_foot_culling();
            let mut sp = RewardScratch::new(&plain, FRAMES);
            let (mut on, mut off) = (Vec::new(), Vec::new());
            for _ in 0..rounds {
                for (r, s, v) in [
                    (&rewards, &mut scratch, &mut on),
                    (&plain, &mut sp, &mut off),
                ] {
                    for _ in 0..PER_ROUND {
                        let t0 = Instant::now();
                        black_box(r.evaluate(black_box(poses), &task, &room, s, Some(&mut grad)));
                        v.push(t0.elapsed().as_secs_f64() * 1e3);
                    }
                }
            }
            println!(
                "{:<11} foot culling: {culled} of {all} (group, frame) pairs skipped; warm {:.3} ms \
                 with, {:.3} without",
                "",
                median(&mut on),
                median(&mut off)
            );
        }
    }
    // The joint chain alone (every action pays it): FK forward, and reset + backprop.
    let r = Rewards::for_action(body, Action::Lie).expect("body sets");
    let fk = r.fk();
    let mut st = dip::body::fk::FkState::with_capacity(FRAMES);
    let mut g = dip::body::fk::FkGrad::with_capacity(FRAMES);
    let dj = vec![Vec3::splat(0.1); FRAMES * dip::body::NUM_JOINTS];
    let (mut tf, mut tb) = (Vec::new(), Vec::new());
    for _ in 0..rounds * PER_ROUND {
        let t = Instant::now();
        fk.forward(black_box(&poses), &mut st);
        tf.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        g.reset(FRAMES);
        g.add_joint_grads(&dj);
        fk.backprop(&st, &mut g, &mut grad);
        tb.push(t.elapsed().as_secs_f64() * 1e3);
    }
    println!(
        "joint chain alone: forward {:.3} ms, reset + backprop {:.3} ms",
        median(&mut tf),
        median(&mut tb)
    );
    println!("load average at end: {}", loadavg());
}
