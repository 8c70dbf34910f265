//! All six rewards plus their gradient for one 160-frame clip, on the CPU path.
//!
//! `rewards_grad_160_{locomotion,sit,lie}`: one [`Rewards::evaluate`] with a gradient: FK of
//! the clip, skinning of the 67 markers and the foot (and seat) contact vertices, the six
//! terms, an SDF query per marker and seat vertex, and the VJP back to the 69-D poses. The
//! scene is an analytic room (floor, four walls, a box sofa) so the number measures the
//! reward code, not a voxel grid. `rewards_value_160_sit`: the same without the gradient.
//! Guards the per-guidance-iteration reward cost (DIP runs K iterations per denoising step).
use criterion::{Criterion, criterion_group, criterion_main};
use dip::body::BodyModel;
use dip::reward::{Action, Goal, RewardScratch, RewardTask, Rewards};
use glam::{Vec2, Vec3};
use std::hint::black_box;

#[path = "common/reward_room.rs"]
mod reward_room;
use reward_room::{FRAMES, Room, clip, history_joints};

fn bench(c: &mut Criterion) {
    let body = BodyModel::embedded();
    let poses = clip();
    let room = Room::with_sofa();
    let history = history_joints(body, &poses, &room);
    let mut grad = vec![0.0f32; poses.len()];
    for (action, goal) in [
        (
            Action::Locomotion,
            Goal::Reach {
                target: Vec2::new(0.5, 3.0),
                speed: 1.0,
            },
        ),
        (
            Action::Sit,
            Goal::Interact {
                pelvis: Vec3::new(0.0, 2.0, 0.5),
                facing: Some(Vec3::NEG_Y),
                frames: 20,
            },
        ),
        (
            Action::Lie,
            Goal::Interact {
                pelvis: Vec3::new(0.0, 2.0, 0.55),
                facing: Some(Vec3::Z),
                frames: 20,
            },
        ),
    ] {
        let rewards = Rewards::for_action(body, action).expect("body sets");
        let mut scratch = RewardScratch::new(&rewards, FRAMES);
        let task = RewardTask {
            action,
            history: &history,
            goal,
        };
        let name = format!("rewards_grad_160_{action:?}").to_lowercase();
        c.bench_function(&name, |b| {
            b.iter(|| {
                black_box(rewards.evaluate(
                    black_box(&poses),
                    &task,
                    &room,
                    &mut scratch,
                    Some(&mut grad),
                ))
            })
        });
        if action == Action::Sit {
            c.bench_function("rewards_value_160_sit", |b| {
                b.iter(|| {
                    black_box(rewards.evaluate(black_box(&poses), &task, &room, &mut scratch, None))
                })
            });
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
