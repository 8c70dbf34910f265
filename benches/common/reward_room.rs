//! What the reward benches share: a box room with a sofa and a synthetic clip
//! (`#[path]`-included by `benches/reward.rs` and `benches/reward_call.rs`).

use dip::body::BodyModel;
use dip::body::fk::POSE_DIM;
use dip::reward::field::SceneField;
use dip::reward::{Action, Goal, RewardScratch, RewardTask, Rewards};
use glam::Vec3;

/// Frames of the clip.
pub const FRAMES: usize = 160;

/// A 6 x 5 m room with a box sofa: SDF = min(distance to the walls, distance to the box).
pub struct Room {
    /// Sofa centre.
    pub sofa_c: Vec3,
    /// Sofa half extents.
    pub sofa_half: Vec3,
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

/// A deterministic smooth 160-frame clip.
pub fn clip() -> Vec<f32> {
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

impl Room {
    /// The benches' room: a 2 x 0.8 x 0.44 m sofa 2 m ahead.
    pub fn with_sofa() -> Self {
        Self {
            sofa_c: Vec3::new(0.0, 2.0, 0.22),
            sofa_half: Vec3::new(1.0, 0.4, 0.22),
        }
    }
}

/// The FK joints of the clip's first 10 frames (the history the benches' tasks continue).
pub fn history_joints(body: &BodyModel, poses: &[f32], room: &Room) -> Vec<Vec3> {
    let r = Rewards::for_action(body, Action::Locomotion).expect("body sets");
    let mut s = RewardScratch::new(&r, 10);
    let t = RewardTask {
        action: Action::Locomotion,
        history: &[],
        goal: Goal::None,
    };
    r.evaluate(&poses[..10 * POSE_DIM], &t, room, &mut s, None);
    s.joints().to_vec()
}
