//! Sampler and guidance tests with the closed-form [`MockDenoiser`].

use glam::Vec3;

use crate::body::BodyModel;
use crate::body::fk::{FkGrad, FkState, ForwardKinematics};
use crate::body::skeleton::NUM_JOINTS;
use crate::diffusion::denoiser::DenoiserShape;
use crate::diffusion::guidance::{
    GuidanceConfig, GuidanceMode, GuideContext, GuideScratch, GuideStats, NoReward, RewardFn,
    guide_mu, reward_grad_through_denoiser,
};
use crate::diffusion::mock::MockDenoiser;
use crate::diffusion::rng::Pcg32;
use crate::diffusion::sampler::{Conditioning, Inpaint, JointGoal, Noise, SampleError, Sampler};
use crate::diffusion::schedule::{Normalizer, Schedule, Step};

const P: usize = 69;
const TX: usize = 66;

fn shape(batch: usize, frames: usize) -> DenoiserShape {
    DenoiserShape {
        batch,
        frames,
        pose_dim: P,
        joints: 22,
        timesteps: 1000,
        actions: 3,
    }
}

fn norm_varied() -> Normalizer {
    let mean = (0..P).map(|i| 0.01 * i as f32 - 0.3).collect();
    let std = (0..P).map(|i| 0.2 + 0.05 * (i % 7) as f32).collect();
    Normalizer::new(mean, std).expect("valid normaliser")
}

fn student() -> Schedule {
    Schedule::respaced(8, 1000).expect("valid")
}

/// R = -sum_frames (tx - goal)^2 on the root translation x (de-normalised).
fn trans_x_goal(goal: f32) -> impl FnMut(&[f32], &mut [f32]) -> f32 {
    move |poses: &[f32], g: &mut [f32]| {
        g.fill(0.0);
        let mut r = 0.0;
        for (pf, gf) in poses.chunks_exact(P).zip(g.chunks_exact_mut(P)) {
            let d = pf[TX] - goal;
            r -= d * d;
            gf[TX] = -2.0 * d;
        }
        r
    }
}

fn replay_noise(s: &DenoiserShape, k: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
    let mut r = Pcg32::new(seed, 0);
    let mut init = vec![0.0; s.motion_len()];
    let mut steps = vec![0.0; (k - 1) * s.motion_len()];
    r.fill_normal(&mut init);
    r.fill_normal(&mut steps);
    (init, steps)
}

#[test]
fn unguided_sampling_matches_the_closed_form_chain_of_a_linear_denoiser() {
    let s = shape(2, 8);
    let sched = student();
    let mut den = MockDenoiser::new(s, 0.7, 0.0, 0.1);
    let (init, steps) = replay_noise(&s, 8, 5);
    let mut sampler = Sampler::new(s);
    let norm = Normalizer::identity(P);
    let cond = Conditioning::new(&s, 0);
    sampler
        .sample(
            &mut den,
            &sched,
            &norm,
            &cond,
            &GuidanceConfig::none(),
            &mut NoReward,
            Noise::Replay {
                init: &init,
                steps: &steps,
            },
        )
        .expect("samples");
    // Reference in f64: x0 = a x + b; x <- c0 x0 + ct x + sqrt(var) z; last step returns x0.
    let n = s.motion_len();
    let mut x: Vec<f64> = init.iter().map(|&v| f64::from(v)).collect();
    for (i, st) in sched.steps().iter().enumerate() {
        for (j, xj) in x.iter_mut().enumerate() {
            let x0 = 0.7 * *xj + 0.1;
            *xj = if st.is_last() {
                x0
            } else {
                st.coef_x0 * x0
                    + st.coef_xt * *xj
                    + st.variance.sqrt() * f64::from(steps[i * n + j])
            };
        }
    }
    let err = sampler
        .result()
        .iter()
        .zip(&x)
        .map(|(a, b)| (f64::from(*a) - b).abs())
        .fold(0.0, f64::max);
    assert!(err < 1e-5, "max abs err {err}");
    let ts: Vec<i32> = sched.steps().iter().map(|s| s.t).collect();
    assert_eq!(
        den.forward_ts, ts,
        "denoiser called once per step, at the schedule's timesteps"
    );
}

#[test]
fn posterior_step_maps_the_forward_marginal_at_t_to_the_one_at_t_prev() {
    // With the oracle x0 (a constant c), x_t ~ N(sqrt(ab_t) c, 1 - ab_t) must map to
    // x_prev ~ N(sqrt(ab_prev) c, 1 - ab_prev) under the posterior + noise.
    let sched = student();
    let c = 0.8f64;
    let mut r = Pcg32::new(11, 2);
    let n = 100_000;
    for st in &sched.steps()[..7] {
        let (mut s1, mut s2) = (0.0f64, 0.0f64);
        for _ in 0..n {
            let xt =
                st.alpha_bar.sqrt() * c + (1.0 - st.alpha_bar).sqrt() * f64::from(r.next_normal());
            let xp =
                st.coef_x0 * c + st.coef_xt * xt + st.variance.sqrt() * f64::from(r.next_normal());
            s1 += xp;
            s2 += xp * xp;
        }
        let m = s1 / n as f64;
        let v = s2 / n as f64 - m * m;
        let (wm, wv) = (st.alpha_bar_prev.sqrt() * c, 1.0 - st.alpha_bar_prev);
        assert!((m - wm).abs() < 0.02, "t={}: mean {m} vs {wm}", st.t);
        assert!(
            (v - wv).abs() < 0.02 * wv.max(0.1),
            "t={}: var {v} vs {wv}",
            st.t
        );
    }
}

fn run_guided(
    seed: u64,
    cfg: &GuidanceConfig,
    reward: &mut dyn RewardFn,
) -> (
    Vec<f32>,
    crate::diffusion::sampler::SampleStats,
    MockDenoiser,
) {
    let s = shape(2, 12);
    let mut den = MockDenoiser::new(s, 0.6, 0.3, 0.05);
    let mut sampler = Sampler::new(s);
    let mut rng = Pcg32::new(seed, 0);
    let stats = sampler
        .sample(
            &mut den,
            &student(),
            &norm_varied(),
            &Conditioning::new(&s, 1),
            cfg,
            reward,
            Noise::Seeded(&mut rng),
        )
        .expect("samples");
    (sampler.result().to_vec(), stats, den)
}

#[test]
fn same_seed_gives_the_same_motion_bit_for_bit() {
    let cfg = GuidanceConfig::dip();
    let (a, _, _) = run_guided(42, &cfg, &mut trans_x_goal(1.0));
    let (b, _, _) = run_guided(42, &cfg, &mut trans_x_goal(1.0));
    let (c, _, _) = run_guided(43, &cfg, &mut trans_x_goal(1.0));
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert!(a.iter().zip(&c).filter(|(x, y)| x != y).count() > a.len() / 2);
}

fn final_reward(x: &[f32], reward: &mut dyn RewardFn) -> f32 {
    let norm = norm_varied();
    let mut poses = vec![0.0; x.len()];
    norm.denormalize(x, &mut poses);
    let mut g = vec![0.0; 12 * P];
    poses
        .chunks_exact(12 * P)
        .map(|m| reward.evaluate(m, &mut g))
        .sum()
}

#[test]
fn dip_and_mu_direct_guidance_increase_the_reward_they_optimise() {
    let goal = 1.5;
    for seed in [1u64, 2, 3] {
        let none = final_reward(
            &run_guided(seed, &GuidanceConfig::none(), &mut trans_x_goal(goal)).0,
            &mut trans_x_goal(goal),
        );
        let dip = final_reward(
            &run_guided(seed, &GuidanceConfig::dip(), &mut trans_x_goal(goal)).0,
            &mut trans_x_goal(goal),
        );
        let mud = final_reward(
            &run_guided(seed, &GuidanceConfig::mu_direct(), &mut trans_x_goal(goal)).0,
            &mut trans_x_goal(goal),
        );
        assert!(dip > none + 1.0, "seed {seed}: dip {dip} vs none {none}");
        assert!(
            mud > none + 1.0,
            "seed {seed}: mu-direct {mud} vs none {none}"
        );
    }
}

#[test]
fn dip_guidance_calls_the_vjp_at_t_prev_only_on_guided_steps() {
    let cfg = GuidanceConfig {
        iterations: 3,
        min_t: 200,
        ..GuidanceConfig::dip()
    };
    let (_, stats, den) = run_guided(9, &cfg, &mut trans_x_goal(0.0));
    let guided: Vec<i32> = student()
        .steps()
        .iter()
        .filter(|s| s.t >= 200)
        .map(|s| s.t_prev)
        .collect();
    assert_eq!(guided, [874, 749, 624, 499, 374, 249, 124]);
    let want: Vec<i32> = guided.iter().flat_map(|&t| [t; 3]).collect();
    assert_eq!(den.vjp_ts, want);
    assert_eq!(stats.denoise_calls, 8);
    assert_eq!(stats.guide.forward_calls, 21);
    assert_eq!(stats.guide.vjp_calls, 21);
    assert_eq!(stats.guide.reward_calls, 21 * 2);
    let (_, stats, den) = run_guided(
        9,
        &GuidanceConfig {
            iterations: 3,
            ..GuidanceConfig::mu_direct()
        },
        &mut trans_x_goal(0.0),
    );
    assert!(den.vjp_ts.is_empty() && stats.guide.forward_calls == 0);
    assert_eq!(
        stats.guide.reward_calls,
        8 * 3 * 2,
        "mu-direct also guides the last step (t=124 >= 10)"
    );
}

#[test]
fn guidance_step_is_scale_times_clamped_variance_times_normalised_gradient() {
    let s = shape(1, 4);
    let norm = norm_varied();
    let cond = Conditioning::new(&s, 0);
    let ctx = GuideContext {
        shape: s,
        norm: &norm,
        action: &cond.action,
        hint: &cond.hint,
        mask: &cond.mask,
        inpaint: None,
    };
    let mut den = MockDenoiser::new(s, 1.0, 0.0, 0.0);
    let mut scratch = GuideScratch::new(&s);
    for (variance, want_var) in [(0.5f64, 0.5f32), (0.001, 0.01)] {
        let st = Step {
            t: 500,
            t_prev: 400,
            variance,
            ..Step::posterior(500, 400, 0.5, 0.6)
        };
        let cfg = GuidanceConfig {
            iterations: 1,
            scale: 0.3,
            max_grad_norm: f32::INFINITY,
            ..GuidanceConfig::mu_direct()
        };
        let mut mu = vec![0.2f32; s.motion_len()];
        let before = mu.clone();
        let mut stats = GuideStats::default();
        guide_mu(
            &mut den,
            &cfg,
            &st,
            &ctx,
            &mut trans_x_goal(2.0),
            &mut mu,
            &mut scratch,
            &mut stats,
        )
        .expect("guides");
        for f in 0..4 {
            let i = f * P + TX;
            let x = before[i] * norm.std()[TX] + norm.mean()[TX];
            let want = 0.3 * want_var * (-2.0 * (x - 2.0)) * norm.std()[TX];
            assert!(
                (mu[i] - before[i] - want).abs() < 1e-6,
                "var {variance}: {} vs {want}",
                mu[i] - before[i]
            );
        }
        assert!(
            mu.iter()
                .zip(&before)
                .enumerate()
                .all(|(i, (a, b))| i % P == TX || a == b)
        );
    }
}

/// A smooth non-linear reward on all dimensions, for finite differences.
fn wavy(poses: &[f32], g: &mut [f32]) -> f32 {
    let mut r = 0.0;
    for (i, (&x, gi)) in poses.iter().zip(g.iter_mut()).enumerate() {
        let w = 0.1 + 0.01 * (i % 13) as f32;
        r += w * (1.3 * x).sin();
        *gi = w * 1.3 * (1.3 * x).cos();
    }
    r
}

#[test]
fn reward_gradient_through_the_denoiser_matches_finite_differences() {
    let s = shape(1, 3);
    let norm = norm_varied();
    let cond = Conditioning::new(&s, 2);
    let mut inpaint = Inpaint::new(&s, 100);
    inpaint
        .set_frames(&s, &norm, 0, 0, &vec![0.3; P])
        .expect("frame 0");
    for (t, inp) in [
        (300, None),
        (300, Some(&inpaint)),
        (50, Some(&inpaint)),
        (-1, None),
    ] {
        let ctx = GuideContext {
            shape: s,
            norm: &norm,
            action: &cond.action,
            hint: &cond.hint,
            mask: &cond.mask,
            inpaint: inp,
        };
        let mut den = MockDenoiser::new(s, 0.5, 0.8, 0.1);
        let mut sc = GuideScratch::new(&s);
        let mut st = GuideStats::default();
        let mut rng = Pcg32::new(3, 3);
        let mut mu = vec![0.0; s.motion_len()];
        rng.fill_normal(&mut mu);
        reward_grad_through_denoiser(
            &mut den,
            &ctx,
            f32::INFINITY,
            t,
            &mu,
            &mut wavy,
            &mut sc,
            &mut st,
        )
        .expect("grad");
        let grad = sc.grad.clone();
        let mut dir = vec![0.0; s.motion_len()];
        rng.fill_normal(&mut dir);
        let eps = 1e-2f32;
        let mut eval = |m: &[f32]| {
            reward_grad_through_denoiser(
                &mut den,
                &ctx,
                f32::INFINITY,
                t,
                m,
                &mut wavy,
                &mut sc,
                &mut st,
            )
            .expect("grad");
            f64::from(sc.rewards()[0])
        };
        let plus: Vec<f32> = mu.iter().zip(&dir).map(|(a, d)| a + eps * d).collect();
        let minus: Vec<f32> = mu.iter().zip(&dir).map(|(a, d)| a - eps * d).collect();
        let fd = (eval(&plus) - eval(&minus)) / (2.0 * f64::from(eps));
        let an: f64 = grad
            .iter()
            .zip(&dir)
            .map(|(g, d)| f64::from(*g) * f64::from(*d))
            .sum();
        assert!(
            (fd - an).abs() < 2e-3 * an.abs().max(1.0),
            "t={t} inpaint={}: fd {fd} vs analytic {an}",
            inp.is_some()
        );
        if inp.is_some_and(|p| p.active(t)) {
            assert!(
                grad[..P].iter().all(|&g| g == 0.0),
                "inpainted frame gets no gradient"
            );
        }
    }
}

#[test]
fn inpainted_frames_are_exact_in_the_result_while_active() {
    let s = shape(2, 10);
    let norm = norm_varied();
    let hist: Vec<f32> = (0..3 * P).map(|i| 0.01 * i as f32).collect();
    let mut cond = Conditioning::new(&s, 0);
    let mut inpaint = Inpaint::new(&s, -1);
    inpaint
        .set_frames(&s, &norm, 1, 2, &hist)
        .expect("frames 2..5 of candidate 1");
    cond.inpaint = Some(inpaint.clone());
    let mut den = MockDenoiser::new(s, 0.6, 0.3, 0.05);
    let mut sampler = Sampler::new(s);
    sampler
        .sample(
            &mut den,
            &student(),
            &norm,
            &cond,
            &GuidanceConfig::none(),
            &mut NoReward,
            Noise::Seeded(&mut Pcg32::new(1, 1)),
        )
        .expect("samples");
    let mut out = vec![0.0; 10 * P];
    sampler.result_poses(&norm, 1, &mut out);
    let err = out[2 * P..5 * P]
        .iter()
        .zip(&hist)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(err < 1e-5, "inpainted frames differ by {err}");
    // Inactive (t_inpaint above every timestep): the frames are sampled freely.
    inpaint.t_inpaint = 1000;
    cond.inpaint = Some(inpaint);
    sampler
        .sample(
            &mut den,
            &student(),
            &norm,
            &cond,
            &GuidanceConfig::none(),
            &mut NoReward,
            Noise::Seeded(&mut Pcg32::new(1, 1)),
        )
        .expect("samples");
    sampler.result_poses(&norm, 1, &mut out);
    let err = out[2 * P..5 * P]
        .iter()
        .zip(&hist)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(err > 0.1, "inactive inpainting still fixed the frames");
}

/// Pelvis xy at the last frame towards `goal`, through FK and its VJP: R = -|p_xy - goal|^2.
struct PelvisGoal {
    fk: ForwardKinematics,
    state: FkState,
    grad: FkGrad,
    dj: Vec<Vec3>,
    goal: [f32; 2],
}

impl PelvisGoal {
    fn new(frames: usize, goal: [f32; 2]) -> Self {
        Self {
            fk: ForwardKinematics::new(BodyModel::embedded()),
            state: FkState::with_capacity(frames),
            grad: FkGrad::with_capacity(frames),
            dj: vec![Vec3::ZERO; frames * NUM_JOINTS],
            goal,
        }
    }
}

impl RewardFn for PelvisGoal {
    fn evaluate(&mut self, poses: &[f32], grad_out: &mut [f32]) -> f32 {
        self.fk.forward(poses, &mut self.state);
        let f = self.state.frames();
        let p = self.state.joints()[(f - 1) * NUM_JOINTS];
        let d = [p.x - self.goal[0], p.y - self.goal[1]];
        self.dj.fill(Vec3::ZERO);
        self.dj[(f - 1) * NUM_JOINTS] = Vec3::new(-2.0 * d[0], -2.0 * d[1], 0.0);
        let dm = vec![Vec3::ZERO; f * 67];
        self.fk
            .vjp(&self.state, &self.dj, &dm, &mut self.grad, grad_out);
        -(d[0] * d[0] + d[1] * d[1])
    }
}

#[test]
fn dip_guidance_brings_the_pelvis_closer_to_a_goal_through_fk() {
    let frames = 12;
    let goal = [1.0, 2.0];
    let dist = |cfg: GuidanceConfig| {
        let (x, _, _) = run_guided(5, &cfg, &mut PelvisGoal::new(frames, goal));
        let mut r = PelvisGoal::new(frames, goal);
        let mut poses = vec![0.0; x.len()];
        norm_varied().denormalize(&x, &mut poses);
        let mut g = vec![0.0; frames * P];
        (-r.evaluate(&poses[..frames * P], &mut g)).sqrt()
    };
    let none = dist(GuidanceConfig::none());
    let dip = dist(GuidanceConfig::dip());
    let mud = dist(GuidanceConfig::mu_direct());
    assert!(dip < 0.8 * none, "dip {dip} vs none {none}");
    assert!(mud < 0.8 * none, "mu-direct {mud} vs none {none}");
}

#[test]
fn far_goals_and_nan_rewards_give_finite_motion() {
    // Goal 1 km away: squared-distance gradients of ~2000 per frame are clipped.
    for cfg in [GuidanceConfig::dip(), GuidanceConfig::mu_direct()] {
        let (x, stats, _) = run_guided(4, &cfg, &mut trans_x_goal(1000.0));
        assert!(x.iter().all(|v| v.is_finite()));
        assert!(stats.guide.clipped > 0);
        let mut nan = |_: &[f32], g: &mut [f32]| {
            g.fill(f32::NAN);
            f32::NAN
        };
        let (x, stats, _) = run_guided(4, &cfg, &mut nan);
        assert!(x.iter().all(|v| v.is_finite()));
        assert_eq!(stats.guide.skipped_nonfinite, stats.guide.reward_calls);
        let (y, _, _) = run_guided(4, &GuidanceConfig::none(), &mut NoReward);
        assert_eq!(x, y, "skipped candidates are sampled as if unguided");
    }
}

#[test]
fn best_of_n_picks_the_highest_total_reward() {
    let s = shape(4, 6);
    let norm = norm_varied();
    let mut den = MockDenoiser::new(s, 0.6, 0.3, 0.05);
    let mut sampler = Sampler::new(s);
    sampler
        .sample(
            &mut den,
            &student(),
            &norm,
            &Conditioning::new(&s, 0),
            &GuidanceConfig::none(),
            &mut NoReward,
            Noise::Seeded(&mut Pcg32::new(8, 0)),
        )
        .expect("samples");
    let best = sampler.best_of_n(&norm, &mut trans_x_goal(0.5));
    let mut out = vec![0.0; 6 * P];
    let mut g = vec![0.0; 6 * P];
    let rs: Vec<f32> = (0..4)
        .map(|b| {
            sampler.result_poses(&norm, b, &mut out);
            trans_x_goal(0.5)(&out, &mut g)
        })
        .collect();
    assert_eq!(sampler.rewards(), &rs[..]);
    let argmax = (0..4)
        .max_by(|&a, &b| rs[a].total_cmp(&rs[b]))
        .expect("4 candidates");
    assert_eq!(best.index, argmax);
    assert_eq!(best.reward, rs[argmax]);
    assert!(rs.iter().any(|&r| r < best.reward), "candidates differ");
}

#[test]
fn hints_from_history_and_goals_land_at_their_frames_and_joints() {
    let s = shape(2, 10);
    let mut c = Conditioning::new(&s, 0);
    let hist = [[1.0, 2.0, 0.9], [1.1, 2.0, 0.9], [1.2, 2.0, 0.9]];
    let goal = JointGoal {
        frame: 9,
        joint: 0,
        position: [3.0, 4.0, 0.5],
    };
    c.set_hints(&s, 1, &hist, &[goal]).expect("valid hints");
    let (f, j) = (10, 22);
    let k = |fr: usize, jt: usize| (f + fr) * j + jt;
    assert_eq!(c.mask.iter().filter(|&&m| m == 1.0).count(), 4);
    assert_eq!(c.mask[k(2, 0)], 1.0);
    assert_eq!(&c.hint[3 * k(2, 0)..3 * k(2, 0) + 3], &[1.2, 2.0, 0.9]);
    assert_eq!(&c.hint[3 * k(9, 0)..3 * k(9, 0) + 3], &[3.0, 4.0, 0.5]);
    assert!(
        c.mask[..f * j].iter().all(|&m| m == 0.0),
        "candidate 0 untouched"
    );
    c.set_hints(&s, 1, &[], &[]).expect("clear");
    assert!(c.mask.iter().all(|&m| m == 0.0));
    assert!(matches!(
        c.set_hints(&s, 2, &[], &[]),
        Err(SampleError::Input(_))
    ));
    let bad = JointGoal { frame: 10, ..goal };
    assert!(c.set_hints(&s, 0, &[], &[bad]).is_err());
    let bad = JointGoal { joint: 22, ..goal };
    assert!(c.set_hints(&s, 0, &[], &[bad]).is_err());
    let bad = JointGoal {
        position: [f32::NAN, 0.0, 0.0],
        ..goal
    };
    assert!(c.set_hints(&s, 0, &[], &[bad]).is_err());
}

#[test]
fn mismatched_noise_schedule_and_conditioning_are_rejected() {
    let s = shape(1, 4);
    let mut den = MockDenoiser::new(s, 0.5, 0.0, 0.0);
    let mut sampler = Sampler::new(s);
    let norm = Normalizer::identity(P);
    let cond = Conditioning::new(&s, 0);
    let (init, steps) = replay_noise(&s, 8, 1);
    let mut run =
        |sched: &Schedule, cond: &Conditioning, norm: &Normalizer, init: &[f32], steps: &[f32]| {
            sampler
                .sample(
                    &mut den,
                    sched,
                    norm,
                    cond,
                    &GuidanceConfig::none(),
                    &mut NoReward,
                    Noise::Replay { init, steps },
                )
                .expect_err("must be rejected")
                .to_string()
        };
    assert!(run(&student(), &cond, &norm, &init, &steps[1..]).contains("step noise"));
    assert!(run(&student(), &cond, &norm, &init[1..], &steps).contains("initial noise"));
    assert!(
        run(
            &Schedule::respaced(8, 500).expect("valid"),
            &cond,
            &norm,
            &init,
            &steps
        )
        .contains("T=500")
    );
    assert!(
        run(&student(), &cond, &Normalizer::identity(68), &init, &steps).contains("normaliser")
    );
    let mut bad = cond.clone();
    bad.action.push(0);
    assert!(run(&student(), &bad, &norm, &init, &steps).contains("action"));
    let mut bad = cond.clone();
    bad.action[0] = 7;
    assert!(run(&student(), &bad, &norm, &init, &steps).contains("action 7"));
}

#[test]
fn guidance_modes_select_what_they_say() {
    assert!(!GuidanceConfig::none().guides(999));
    assert!(GuidanceConfig::dip().guides(10) && !GuidanceConfig::dip().guides(9));
    assert_eq!(GuidanceConfig::mu_direct().mode, GuidanceMode::MuDirect);
    assert!(
        !GuidanceConfig {
            iterations: 0,
            ..GuidanceConfig::dip()
        }
        .guides(999)
    );
}

#[test]
fn original_step_mass_is_pinned_and_matching_restores_it_on_a_few_step_schedule() {
    let m = GuidanceConfig::original_step_mass();
    assert!(
        (m - crate::diffusion::guidance::ORIGINAL_STEP_MASS).abs() < 1e-3,
        "original step mass {m}"
    );
    let sched = Schedule::respaced(8, 1000).expect("8-step schedule");
    let cfg = GuidanceConfig::dip();
    let f = cfg.mass_factor(&sched);
    assert!(
        f > 5.0,
        "an 8-step K=2 schedule should need a larger scale, got {f}"
    );
    let r = cfg.resolved(&sched);
    assert!(!r.match_mass && (r.step_mass(&sched) - m).abs() < 1e-3 * m);
    // Without match_mass the scale is left alone.
    let plain = GuidanceConfig {
        match_mass: false,
        ..cfg
    };
    assert_eq!(plain.resolved(&sched), plain);
    // Nothing guided: factor 1, no division by zero.
    assert_eq!(GuidanceConfig::none().mass_factor(&sched), 1.0);
}
