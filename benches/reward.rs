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
use dip::body::fk::POSE_DIM;
use dip::reward::field::SceneField;
use dip::reward::{Action, Goal, RewardScratch, RewardTask, Rewards};
use glam::{Vec2, Vec3};
use std::hint::black_box;

const FRAMES: usize = 160;

/// A 6 x 5 m room with a box sofa: SDF = min(distance to the walls, distance to the box).
struct Room {
    sofa_c: Vec3,
    sofa_half: Vec3,
}

impl SceneField for Room {
    fn sdf(&self, p: Vec3) -> f32 {
        self.sdf_grad(p).0
    }
    fn sdf_grad(&self, p: Vec3) -> (f32, Vec3) {
        // Walls at x = +-3, y = +-2.5 (inside positive).
        let walls = [
            (3.0 - p.x, Vec3::NEG_X),
            (p.x + 3.0, Vec3::X),
            (2.5 - p.y, Vec3::NEG_Y),
            (p.y + 2.5, Vec3::Y),
        ];
        let mut best = walls[0];
        for w in &walls[1..] {
            if w.0 < best.0 {
                best = *w;
            }
        }
        let rel = p - self.sofa_c;
        let q = rel.abs() - self.sofa_half;
        let s = rel.signum();
        let sofa = if q.max_element() > 0.0 {
            let o = q.max(Vec3::ZERO);
            let l = o.length();
            (l, if l > 0.0 { o / l * s } else { Vec3::ZERO })
        } else {
            let m = q.max_element();
            let g = if q.x == m {
                Vec3::X * s.x
            } else if q.y == m {
                Vec3::Y * s.y
            } else {
                Vec3::Z * s.z
            };
            (m, g)
        };
        if sofa.0 < best.0 { sofa } else { best }
    }
    fn floor_height(&self) -> f32 {
        0.0
    }
}

fn clip() -> Vec<f32> {
    // A deterministic smooth clip: every rotation a sinusoid of moderate amplitude, walking +y.
    (0..FRAMES * POSE_DIM)
        .map(|i| {
            let (f, d) = ((i / POSE_DIM) as f32, i % POSE_DIM);
            match d {
                66 => 0.0,
                67 => f / 40.0,
                68 => 0.02 * (0.3 * f).sin(),
                _ => 0.3 * (0.05 * f + 0.7 * d as f32).sin(),
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let body = BodyModel::embedded();
    let poses = clip();
    let room = Room {
        sofa_c: Vec3::new(0.0, 2.0, 0.22),
        sofa_half: Vec3::new(1.0, 0.4, 0.22),
    };
    let history: Vec<Vec3> = {
        let r = Rewards::for_action(body, Action::Locomotion).expect("body sets");
        let mut s = RewardScratch::new(&r, 10);
        let t = RewardTask {
            action: Action::Locomotion,
            history: &[],
            goal: Goal::None,
        };
        r.evaluate(&poses[..10 * POSE_DIM], &t, &room, &mut s, None);
        s.joints().to_vec()
    };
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
