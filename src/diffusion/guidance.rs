//! DIP guidance: move the posterior mean `mu` up the reward, through the denoiser.
//!
//! At an ancestral step `t -> t_prev` with posterior mean `mu` (normalised space), DIP
//! ([`GuidanceMode::Dip`]) treats `mu` as a sample at `t_prev`, predicts
//! `x0_hat(mu, t_prev)` with the denoiser, evaluates the reward `R` on the de-normalised
//! `x0_hat`, and chains `v = dR/dx0_norm = std * dR/dx` back through the denoiser's VJP graph:
//! `g = J^T v` with `J = d x0_hat / d mu` (GAN-inversion style). The update is the original
//! implementation's step scaling, written for a reward (a loss is `-R`):
//! `mu <- mu + scale * max(sigma_post(t)^2, min_variance) * g`, repeated `iterations` times,
//! only on steps with `t >= min_t`; the sampler adds the ancestral noise after guidance.
//! On the last step (`t_prev = -1`) `x0_hat(mu) = mu` (J = I).
//!
//! Each DIP iteration costs one forward call (for `x0_hat(mu)`, which `v` needs) and one
//! forward+VJP call. [`GuidanceMode::MuDirect`] is the OmniControl-style baseline: the reward
//! is evaluated at `x0 = mu` itself and `g = v` (no denoiser call). [`GuidanceMode::None`]
//! leaves `mu` alone.
//!
//! Robustness (far goals, bodies inside walls): a candidate whose reward or gradient is not
//! finite gets no update that iteration (counted in [`GuideStats::skipped_nonfinite`]); `v` is
//! clipped per candidate to an L2 norm of at most [`GuidanceConfig::max_grad_norm`]
//! (normalised space, whole motion; counted in [`GuideStats::clipped`]), so one step moves a
//! candidate by at most `scale * max(var, min_variance) * ||J|| * max_grad_norm`.

use std::time::{Duration, Instant};

use crate::diffusion::denoiser::{Denoiser, DenoiserError, DenoiserInput, DenoiserShape};
use crate::diffusion::sampler::Inpaint;
use crate::diffusion::schedule::{Normalizer, Schedule, Step};

/// A differentiable reward of one motion.
pub trait RewardFn {
    /// Reward of one motion `poses` (de-normalised, `frames * 69`), writing `dR/dposes` into
    /// `grad_out` (same length, overwritten). Larger is better.
    fn evaluate(&mut self, poses: &[f32], grad_out: &mut [f32]) -> f32;
}

impl<F: FnMut(&[f32], &mut [f32]) -> f32> RewardFn for F {
    fn evaluate(&mut self, poses: &[f32], grad_out: &mut [f32]) -> f32 {
        self(poses, grad_out)
    }
}

/// The reward that is always 0 (no gradient): for unguided sampling.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoReward;

impl RewardFn for NoReward {
    fn evaluate(&mut self, _poses: &[f32], grad_out: &mut [f32]) -> f32 {
        grad_out.fill(0.0);
        0.0
    }
}

/// Which guidance the sampler applies (the paper's ablation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GuidanceMode {
    /// No guidance.
    None,
    /// DIP: reward gradient through the denoiser's VJP at `x0_hat(mu, t_prev)`.
    Dip,
    /// OmniControl-style baseline: reward gradient at `x0 = mu`, applied to `mu` directly.
    MuDirect,
}

/// Guidance settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidanceConfig {
    /// Which guidance.
    pub mode: GuidanceMode,
    /// Gradient iterations per step (K; the original uses 10 with 1000 steps).
    pub iterations: usize,
    /// Step scale (multiplies `max(sigma_post^2, min_variance)`).
    pub scale: f32,
    /// Guide only steps with `t >= min_t` (the original: 10).
    pub min_t: i32,
    /// Floor of the posterior variance in the step size (the original: 0.01).
    pub min_variance: f64,
    /// Per-candidate L2 clip of `dR/dx0_norm` (`f32::INFINITY` disables it).
    pub max_grad_norm: f32,
    /// Multiply `scale` by [`GuidanceConfig::mass_factor`] of the schedule being sampled, so
    /// that a few-step schedule moves mu as far in total as the original's 1000 steps x 10
    /// iterations (see [`ORIGINAL_STEP_MASS`]).
    pub match_mass: bool,
}

/// The original DIP's total guidance step mass, `sum over guided steps of K * max(sigma^2,
/// 0.01)` for the 1000-step cosine DDPM with K = 10 and t >= 10 (computed by
/// [`GuidanceConfig::original_step_mass`]; pinned by a test).
pub const ORIGINAL_STEP_MASS: f64 = 179.827_628;

impl GuidanceConfig {
    /// No guidance.
    pub const fn none() -> Self {
        Self {
            mode: GuidanceMode::None,
            ..Self::dip()
        }
    }

    /// DIP with the original's step rule: 2 iterations per step (few-step budget), scale 1
    /// times the step-mass match (`match_mass`), `min_t` 10, variance floor 0.01, gradient
    /// clip 100.
    pub const fn dip() -> Self {
        Self {
            mode: GuidanceMode::Dip,
            iterations: 2,
            scale: 1.0,
            min_t: 10,
            min_variance: 0.01,
            max_grad_norm: 100.0,
            match_mass: true,
        }
    }

    /// The total step mass of this config on `schedule`: the sum over the guided steps of
    /// `iterations * scale * max(variance, min_variance)` (what mu can move, per unit of
    /// reward gradient, over one sampling run).
    pub fn step_mass(&self, schedule: &Schedule) -> f64 {
        schedule
            .steps()
            .iter()
            .filter(|st| self.guides(st.t))
            .map(|st| {
                self.iterations as f64 * f64::from(self.scale) * st.variance.max(self.min_variance)
            })
            .sum()
    }

    /// [`Self::step_mass`] of the original DIP: 1000-step cosine DDPM, 10 iterations per
    /// step for t >= 10, scale 1, variance floor 0.01.
    pub fn original_step_mass() -> f64 {
        let original = Self {
            iterations: 10,
            scale: 1.0,
            min_t: 10,
            min_variance: 0.01,
            ..Self::dip()
        };
        Schedule::teacher(1000).map_or(f64::NAN, |s| original.step_mass(&s))
    }

    /// `ORIGINAL_STEP_MASS / step_mass(schedule)` at scale 1 (1 when nothing is guided): the
    /// factor that gives a few-step schedule the original's total step. For the shipped
    /// 8-step student with K = 2 it is ~34: with scale 1 the 16 guidance iterations moved mu
    /// ~3% as far as the original's 9,900, and guidance barely changed the motion.
    pub fn mass_factor(&self, schedule: &Schedule) -> f64 {
        let m = Self {
            scale: 1.0,
            ..*self
        }
        .step_mass(schedule);
        if m > 0.0 && m.is_finite() {
            ORIGINAL_STEP_MASS / m
        } else {
            1.0
        }
    }

    /// The config the sampler runs on `schedule`: with `match_mass`, `scale` multiplied by
    /// [`Self::mass_factor`] (and `match_mass` cleared); otherwise unchanged.
    pub fn resolved(&self, schedule: &Schedule) -> Self {
        if !self.match_mass {
            return *self;
        }
        Self {
            scale: (f64::from(self.scale) * self.mass_factor(schedule)) as f32,
            match_mass: false,
            ..*self
        }
    }

    /// The mu-direct baseline with the same step rule as [`Self::dip`].
    pub const fn mu_direct() -> Self {
        Self {
            mode: GuidanceMode::MuDirect,
            ..Self::dip()
        }
    }

    /// Whether a step with timestep `t` is guided.
    pub fn guides(&self, t: i32) -> bool {
        self.mode != GuidanceMode::None && self.iterations > 0 && t >= self.min_t
    }
}

impl Default for GuidanceConfig {
    fn default() -> Self {
        Self::dip()
    }
}

/// Counters and stage times of guidance (accumulated over a sampling run).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GuideStats {
    /// Forward denoiser calls made by guidance.
    pub forward_calls: usize,
    /// Forward+VJP calls.
    pub vjp_calls: usize,
    /// Reward evaluations (one per candidate).
    pub reward_calls: usize,
    /// Candidate-iterations skipped for a non-finite reward or gradient.
    pub skipped_nonfinite: usize,
    /// Candidate-iterations whose gradient was clipped.
    pub clipped: usize,
    /// Time in guidance forward calls.
    pub forward_time: Duration,
    /// Time in forward+VJP calls.
    pub vjp_time: Duration,
    /// Time in the reward callback (FK and rewards).
    pub reward_time: Duration,
}

/// Fixed-size buffers guidance works in (allocated once).
#[derive(Debug, Clone)]
pub struct GuideScratch {
    pub(crate) x0: Vec<f32>,
    pub(crate) poses: Vec<f32>,
    pub(crate) pose_grad: Vec<f32>,
    pub(crate) v: Vec<f32>,
    pub(crate) grad: Vec<f32>,
    pub(crate) t: Vec<i32>,
    pub(crate) rewards: Vec<f32>,
}

impl GuideScratch {
    /// Buffers for a denoiser shape.
    pub fn new(s: &DenoiserShape) -> Self {
        let n = s.motion_len();
        Self {
            x0: vec![0.0; n],
            poses: vec![0.0; n],
            pose_grad: vec![0.0; s.frames * s.pose_dim],
            v: vec![0.0; n],
            grad: vec![0.0; n],
            t: vec![0; s.batch],
            rewards: vec![0.0; s.batch],
        }
    }

    /// Per-candidate rewards of the last evaluation.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }
}

/// What guidance conditions on (borrowed from the sampler's conditioning).
#[derive(Debug, Clone, Copy)]
pub struct GuideContext<'a> {
    /// Denoiser shape.
    pub shape: DenoiserShape,
    /// Data normalisation.
    pub norm: &'a Normalizer,
    /// Action per candidate.
    pub action: &'a [i32],
    /// ControlNet hints.
    pub hint: &'a [f32],
    /// Hint mask.
    pub mask: &'a [f32],
    /// Inpainting, if any.
    pub inpaint: Option<&'a Inpaint>,
}

/// Evaluates the reward of every candidate of `x0` (normalised) and writes
/// `v = dR/dx0_norm` into `s.v`, with the non-finite guard and the norm clip; `s.rewards` gets
/// the rewards. Returns the number of candidates clipped.
pub(crate) fn reward_grad(
    ctx: &GuideContext<'_>,
    cfg_clip: f32,
    reward: &mut dyn RewardFn,
    x0: &[f32],
    s: &mut GuideScratch,
    stats: &mut GuideStats,
) {
    let per = ctx.shape.frames * ctx.shape.pose_dim;
    ctx.norm.denormalize(x0, &mut s.poses);
    let t0 = Instant::now();
    for b in 0..ctx.shape.batch {
        let r = reward.evaluate(&s.poses[b * per..(b + 1) * per], &mut s.pose_grad);
        stats.reward_calls += 1;
        let vb = &mut s.v[b * per..(b + 1) * per];
        vb.copy_from_slice(&s.pose_grad);
        s.rewards[b] = r;
        if !r.is_finite() || vb.iter().any(|g| !g.is_finite()) {
            vb.fill(0.0);
            stats.skipped_nonfinite += 1;
            continue;
        }
        ctx.norm.grad_to_normalized(vb);
        let n2: f64 = vb.iter().map(|&g| f64::from(g) * f64::from(g)).sum();
        let n = n2.sqrt();
        if !n.is_finite() {
            vb.fill(0.0);
            stats.skipped_nonfinite += 1;
        } else if n > f64::from(cfg_clip) {
            let k = (f64::from(cfg_clip) / n) as f32;
            vb.iter_mut().for_each(|g| *g *= k);
            stats.clipped += 1;
        }
    }
    stats.reward_time += t0.elapsed();
}

/// The gradient of `R(x0_hat(mu, t))` with respect to `mu` (normalised), through the denoiser
/// at timestep `t` (`t < 0`: `x0_hat = mu`), into `s.grad`; inpainting active at `t` is
/// applied to `x0_hat` and masks the chain rule. `s.rewards` gets the rewards at `mu`.
///
/// # Errors
/// A denoiser failure.
pub fn reward_grad_through_denoiser<D: Denoiser + ?Sized>(
    den: &mut D,
    ctx: &GuideContext<'_>,
    clip: f32,
    t: i32,
    mu: &[f32],
    reward: &mut dyn RewardFn,
    s: &mut GuideScratch,
    stats: &mut GuideStats,
) -> Result<(), DenoiserError> {
    if t < 0 {
        s.x0.copy_from_slice(mu);
        let x0 = std::mem::take(&mut s.x0);
        reward_grad(ctx, clip, reward, &x0, s, stats);
        s.x0 = x0;
        s.grad.copy_from_slice(&s.v);
        return Ok(());
    }
    s.t.fill(t);
    let input = DenoiserInput {
        x_t: mu,
        t: &s.t,
        action: ctx.action,
        hint: ctx.hint,
        mask: ctx.mask,
    };
    let t0 = Instant::now();
    den.x0_keep(&input, &mut s.x0)?;
    stats.forward_time += t0.elapsed();
    stats.forward_calls += 1;
    let inp = ctx.inpaint.filter(|p| p.active(t));
    if let Some(p) = inp {
        p.apply(&mut s.x0);
    }
    let x0 = std::mem::take(&mut s.x0);
    reward_grad(ctx, clip, reward, &x0, s, stats);
    s.x0 = x0;
    if let Some(p) = inp {
        p.mask_gradient(&mut s.v);
    }
    let t0 = Instant::now();
    let input = DenoiserInput {
        x_t: mu,
        t: &s.t,
        action: ctx.action,
        hint: ctx.hint,
        mask: ctx.mask,
    };
    den.vjp_last(&input, &s.v, &mut s.x0, &mut s.grad)?;
    stats.vjp_time += t0.elapsed();
    stats.vjp_calls += 1;
    Ok(())
}

/// Applies guidance to the posterior mean `mu` of `step` in place (see the module doc).
///
/// # Errors
/// A denoiser failure.
pub fn guide_mu<D: Denoiser + ?Sized>(
    den: &mut D,
    cfg: &GuidanceConfig,
    step: &Step,
    ctx: &GuideContext<'_>,
    reward: &mut dyn RewardFn,
    mu: &mut [f32],
    s: &mut GuideScratch,
    stats: &mut GuideStats,
) -> Result<(), DenoiserError> {
    if !cfg.guides(step.t) {
        return Ok(());
    }
    let lr = (f64::from(cfg.scale) * step.variance.max(cfg.min_variance)) as f32;
    for _ in 0..cfg.iterations {
        match cfg.mode {
            GuidanceMode::None => return Ok(()),
            GuidanceMode::Dip => {
                reward_grad_through_denoiser(
                    den,
                    ctx,
                    cfg.max_grad_norm,
                    step.t_prev,
                    mu,
                    reward,
                    s,
                    stats,
                )?;
            }
            GuidanceMode::MuDirect => {
                reward_grad(ctx, cfg.max_grad_norm, reward, mu, s, stats);
                s.grad.copy_from_slice(&s.v);
            }
        }
        let per = ctx.shape.frames * ctx.shape.pose_dim;
        for (mb, gb) in mu.chunks_exact_mut(per).zip(s.grad.chunks_exact(per)) {
            if gb.iter().any(|g| !g.is_finite()) {
                stats.skipped_nonfinite += 1;
                continue;
            }
            for (m, g) in mb.iter_mut().zip(gb) {
                *m += lr * g;
            }
        }
    }
    Ok(())
}
