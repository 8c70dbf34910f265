//! [`RewardFn`] over the six DIP rewards ([`Rewards::evaluate`]) on a [`SceneField`].
//!
//! `Rewards::evaluate` returns the weighted total LOSS and its gradient; guidance maximises a
//! reward, so [`SceneReward`] returns `-total` and negates the gradient.

use crate::diffusion::guidance::RewardFn;
use crate::reward::field::SceneField;
use crate::reward::{RewardBreakdown, RewardScratch, RewardTask, Rewards};

/// The six rewards of one task on one scene, as a guidance reward.
#[derive(Debug)]
pub struct SceneReward<'a, F: SceneField + ?Sized> {
    rewards: &'a Rewards,
    /// The task (action, history joints, goal).
    pub task: RewardTask<'a>,
    scene: &'a F,
    scratch: RewardScratch,
    last: RewardBreakdown,
}

impl<'a, F: SceneField + ?Sized> SceneReward<'a, F> {
    /// An adapter for clips of `frames` frames (scratch sized once).
    pub fn new(rewards: &'a Rewards, task: RewardTask<'a>, scene: &'a F, frames: usize) -> Self {
        Self {
            rewards,
            task,
            scene,
            scratch: RewardScratch::new(rewards, frames),
            last: RewardBreakdown::default(),
        }
    }

    /// The per-term breakdown of the last evaluation (a guidance call: zero-weight terms are
    /// skipped there and read 0; see [`SceneReward::breakdown`]).
    pub fn last(&self) -> &RewardBreakdown {
        &self.last
    }

    /// Every term of `poses` (no gradient, zero-weight terms included), e.g. for a record of
    /// the chosen sample; also becomes [`SceneReward::last`].
    ///
    /// # Panics
    /// As [`Rewards::evaluate`].
    pub fn breakdown(&mut self, poses: &[f32]) -> RewardBreakdown {
        self.last = self
            .rewards
            .evaluate(poses, &self.task, self.scene, &mut self.scratch, None);
        self.last
    }
}

impl<F: SceneField + ?Sized> RewardFn for SceneReward<'_, F> {
    fn evaluate(&mut self, poses: &[f32], grad_out: &mut [f32]) -> f32 {
        self.last = self.rewards.evaluate(
            poses,
            &self.task,
            self.scene,
            &mut self.scratch,
            Some(&mut *grad_out),
        );
        for g in grad_out.iter_mut() {
            *g = -*g;
        }
        self.last.reward()
    }
}

#[cfg(test)]
mod tests {
    use glam::{Vec2, Vec3};

    use super::*;
    use crate::body::BodyModel;
    use crate::diffusion::denoiser::DenoiserShape;
    use crate::diffusion::guidance::GuidanceConfig;
    use crate::diffusion::mock::MockDenoiser;
    use crate::diffusion::rng::Pcg32;
    use crate::diffusion::sampler::{Conditioning, Noise, Sampler};
    use crate::diffusion::schedule::{Normalizer, Schedule};
    use crate::reward::field::BoxRoomField;
    use crate::reward::{Action, Goal};

    fn task() -> RewardTask<'static> {
        RewardTask {
            action: Action::Locomotion,
            history: &[],
            goal: Goal::Reach {
                target: Vec2::new(1.0, 1.5),
                speed: 1.0,
            },
        }
    }

    #[test]
    fn scene_reward_is_minus_the_loss_and_its_gradient_matches_finite_differences() {
        let rewards =
            Rewards::for_action(BodyModel::embedded(), Action::Locomotion).expect("rewards");
        let room = BoxRoomField {
            min: Vec3::new(-5.0, -5.0, 0.0),
            max: Vec3::new(5.0, 5.0, 3.0),
        };
        let frames = 6;
        let mut r = SceneReward::new(&rewards, task(), &room, frames);
        let mut rng = Pcg32::new(2, 0);
        let mut poses = vec![0.0f32; frames * 69];
        rng.fill_normal(&mut poses);
        poses.iter_mut().for_each(|p| *p *= 0.2);
        let mut g = vec![0.0; poses.len()];
        let val = r.evaluate(&poses, &mut g);
        assert_eq!(val, -r.last().total);
        // The full breakdown: the same total as the guidance call (which skipped the
        // zero-weight terms), and a zero-weight term evaluated.
        let full = r.breakdown(&poses);
        assert!(
            (full.total + val).abs() <= 1e-6 * val.abs(),
            "{full:?} vs {val}"
        );
        assert_eq!(*r.last(), full);
        let mut g2 = vec![0.0; poses.len()];
        r.evaluate(&poses, &mut g2);
        assert_eq!(
            r.last().smoothness,
            0.0,
            "skipped with a gradient (weight 0)"
        );
        assert!(full.smoothness > 0.0, "{full:?}");
        let mut dir = vec![0.0f32; poses.len()];
        rng.fill_normal(&mut dir);
        let eps = 1e-3f32;
        let mut scratch = vec![0.0; poses.len()];
        let mut at = |s: f32| {
            let p: Vec<f32> = poses.iter().zip(&dir).map(|(a, d)| a + s * d).collect();
            f64::from(r.evaluate(&p, &mut scratch))
        };
        let fd = (at(eps) - at(-eps)) / (2.0 * f64::from(eps));
        let an: f64 = g
            .iter()
            .zip(&dir)
            .map(|(a, d)| f64::from(*a) * f64::from(*d))
            .sum();
        assert!(
            (fd - an).abs() < 2e-2 * an.abs().max(1.0),
            "fd {fd} vs analytic {an}"
        );
    }

    #[test]
    fn dip_guidance_with_the_six_rewards_raises_the_reward() {
        let rewards =
            Rewards::for_action(BodyModel::embedded(), Action::Locomotion).expect("rewards");
        let room = BoxRoomField {
            min: Vec3::new(-5.0, -5.0, 0.0),
            max: Vec3::new(5.0, 5.0, 3.0),
        };
        let s = DenoiserShape {
            batch: 1,
            frames: 16,
            pose_dim: 69,
            joints: 22,
            timesteps: 1000,
            actions: 3,
        };
        let norm = Normalizer::new(vec![0.0; 69], vec![0.3; 69]).expect("norm");
        let sched = Schedule::respaced(8, 1000).expect("schedule");
        let run = |cfg: GuidanceConfig| {
            let mut den = MockDenoiser::new(s, 0.6, 0.3, 0.0);
            let mut r = SceneReward::new(&rewards, task(), &room, 16);
            let mut sampler = Sampler::new(s);
            sampler
                .sample(
                    &mut den,
                    &sched,
                    &norm,
                    &Conditioning::new(&s, 0),
                    &cfg,
                    &mut r,
                    Noise::Seeded(&mut Pcg32::new(6, 0)),
                )
                .expect("samples");
            sampler.best_of_n(&norm, &mut r).reward
        };
        let (none, dip) = (run(GuidanceConfig::none()), run(GuidanceConfig::dip()));
        assert!(dip > none, "dip {dip} vs none {none}");
    }
}
