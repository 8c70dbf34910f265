//! x0-prediction ancestral sampling with inpainting, ControlNet hints, DIP guidance and
//! best-of-N, in fixed-size buffers.
//!
//! Per step `t -> t_prev` of a [`Schedule`]: `x0_hat = D(x_t, t)`; inpainted poses replace
//! `x0_hat` where the [`Inpaint`] mask is 1 while `t > t_inpaint`; on the last step the result
//! is `x0_hat`; otherwise `mu = coef_x0 x0_hat + coef_xt x_t` (f32, in that order, as the
//! golden run of `training/dip_train/golden.py`), guidance moves `mu`
//! ([`crate::diffusion::guidance`]), and `x_{t_prev} = mu + sqrt(variance) z`. Guidance on the
//! last step moves the result itself. Noise comes from a seeded [`Pcg32`] (initial `x_T` first,
//! then one tensor per non-final step, batch-major) or is replayed from external tensors.
//!
//! [`Sampler`] owns every buffer it needs, sized at construction from the denoiser's shape:
//! a sampling run allocates nothing in this crate (the denoiser backend may).

use std::time::{Duration, Instant};

use crate::diffusion::denoiser::{Denoiser, DenoiserError, DenoiserInput, DenoiserShape};
use crate::diffusion::guidance::{
    GuidanceConfig, GuideContext, GuideScratch, GuideStats, RewardFn, guide_mu,
};
use crate::diffusion::rng::Pcg32;
use crate::diffusion::schedule::{Normalizer, Schedule};

/// Why sampling could not run.
#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    /// The denoiser failed.
    #[error(transparent)]
    Denoiser(#[from] DenoiserError),
    /// A buffer, schedule or normaliser does not fit the denoiser's shape.
    #[error("sampler: {0}")]
    Shape(String),
    /// A hint or inpainting input is out of range or not finite.
    #[error("sampler input: {0}")]
    Input(String),
}

fn shape_err(what: &str, got: usize, want: usize) -> SampleError {
    SampleError::Shape(format!("{what}: {got} values, expected {want}"))
}

/// Fixed poses written into `x0_hat` (normalised space) where `mask` is 1, while `t > t_inpaint`.
#[derive(Debug, Clone, PartialEq)]
pub struct Inpaint {
    /// Normalised values, `[batch, frames, pose_dim]`.
    pub values: Vec<f32>,
    /// 1 where `values` replaces `x0_hat`, 0 elsewhere (values in between blend).
    pub mask: Vec<f32>,
    /// Inpainting is active for `t > t_inpaint` (the original: 49, i.e. `t >= 50`).
    pub t_inpaint: i32,
}

impl Inpaint {
    /// Nothing fixed yet (mask all 0).
    pub fn new(shape: &DenoiserShape, t_inpaint: i32) -> Self {
        Self {
            values: vec![0.0; shape.motion_len()],
            mask: vec![0.0; shape.motion_len()],
            t_inpaint,
        }
    }

    /// Fixes whole frames `first_frame..` of candidate `item` to the de-normalised `poses`
    /// (`n * pose_dim` values).
    ///
    /// # Errors
    /// [`SampleError::Input`] when the frames or candidate are out of range or a value is not
    /// finite.
    pub fn set_frames(
        &mut self,
        shape: &DenoiserShape,
        norm: &Normalizer,
        item: usize,
        first_frame: usize,
        poses: &[f32],
    ) -> Result<(), SampleError> {
        let p = shape.pose_dim;
        if norm.dim() != p || poses.len() % p != 0 {
            return Err(SampleError::Input(format!(
                "inpaint poses: {} values, not whole {p}-D frames",
                poses.len()
            )));
        }
        let n = poses.len() / p;
        if item >= shape.batch || first_frame + n > shape.frames {
            return Err(SampleError::Input(format!(
                "inpaint frames {first_frame}..{} of candidate {item}: outside {} frames x {} candidates",
                first_frame + n,
                shape.frames,
                shape.batch
            )));
        }
        if let Some(i) = poses.iter().position(|x| !x.is_finite()) {
            return Err(SampleError::Input(format!(
                "inpaint pose value {i} is not finite"
            )));
        }
        let off = (item * shape.frames + first_frame) * p;
        norm.normalize(poses, &mut self.values[off..off + n * p]);
        self.mask[off..off + n * p].fill(1.0);
        Ok(())
    }

    /// Whether inpainting applies at timestep `t`.
    pub fn active(&self, t: i32) -> bool {
        t > self.t_inpaint
    }

    /// `x0 <- mask * values + (1 - mask) * x0`.
    pub fn apply(&self, x0: &mut [f32]) {
        for ((x, v), m) in x0.iter_mut().zip(&self.values).zip(&self.mask) {
            *x = m * v + (1.0 - m) * *x;
        }
    }

    /// Chain rule of [`Self::apply`]: `g <- (1 - mask) * g`.
    pub fn mask_gradient(&self, g: &mut [f32]) {
        for (x, m) in g.iter_mut().zip(&self.mask) {
            *x *= 1.0 - m;
        }
    }
}

/// A joint position the ControlNet should reach at a frame (canonical frame, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointGoal {
    /// Frame of the chunk.
    pub frame: usize,
    /// Joint index (0 = pelvis).
    pub joint: usize,
    /// Target position.
    pub position: [f32; 3],
}

/// What a sampling run conditions on, one entry per candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct Conditioning {
    /// Action per candidate (0 locomotion, 1 sit, 2 lie).
    pub action: Vec<i32>,
    /// ControlNet joint hints `[batch, frames, joints, 3]`.
    pub hint: Vec<f32>,
    /// Hint mask `[batch, frames, joints]`.
    pub mask: Vec<f32>,
    /// Inpainting of fixed poses, if any.
    pub inpaint: Option<Inpaint>,
}

impl Conditioning {
    /// Every candidate with `action`, no hints, no inpainting.
    pub fn new(shape: &DenoiserShape, action: i32) -> Self {
        Self {
            action: vec![action; shape.batch],
            hint: vec![0.0; shape.hint_len()],
            mask: vec![0.0; shape.mask_len()],
            inpaint: None,
        }
    }

    /// Sets candidate `item`'s hints: the pelvis over the first `H` frames from the last `H`
    /// history frames (`history_pelvis`, already in the chunk's canonical frame: chunk frame
    /// `i` overlaps history frame `len - H + i`), plus `goals`. Clears the item's old hints.
    ///
    /// # Errors
    /// [`SampleError::Input`] for an out-of-range candidate, frame or joint, or a non-finite
    /// position.
    pub fn set_hints(
        &mut self,
        shape: &DenoiserShape,
        item: usize,
        history_pelvis: &[[f32; 3]],
        goals: &[JointGoal],
    ) -> Result<(), SampleError> {
        let (f, j) = (shape.frames, shape.joints);
        if item >= shape.batch {
            return Err(SampleError::Input(format!(
                "hint candidate {item} outside batch {}",
                shape.batch
            )));
        }
        if history_pelvis.len() > f {
            return Err(SampleError::Input(format!(
                "{} history frames exceed {f} frames",
                history_pelvis.len()
            )));
        }
        let all = history_pelvis
            .iter()
            .enumerate()
            .map(|(i, p)| JointGoal {
                frame: i,
                joint: 0,
                position: *p,
            })
            .chain(goals.iter().copied());
        for g in all.clone() {
            if g.frame >= f || g.joint >= j {
                return Err(SampleError::Input(format!(
                    "hint at frame {} joint {}: outside {f} frames x {j} joints",
                    g.frame, g.joint
                )));
            }
            if g.position.iter().any(|x| !x.is_finite()) {
                return Err(SampleError::Input(format!(
                    "hint at frame {} joint {} is not finite",
                    g.frame, g.joint
                )));
            }
        }
        self.hint[item * f * j * 3..(item + 1) * f * j * 3].fill(0.0);
        self.mask[item * f * j..(item + 1) * f * j].fill(0.0);
        for g in all {
            let k = (item * f + g.frame) * j + g.joint;
            self.hint[3 * k..3 * k + 3].copy_from_slice(&g.position);
            self.mask[k] = 1.0;
        }
        Ok(())
    }

    fn check(&self, s: &DenoiserShape) -> Result<(), SampleError> {
        if self.action.len() != s.batch {
            return Err(shape_err("action", self.action.len(), s.batch));
        }
        if self.hint.len() != s.hint_len() {
            return Err(shape_err("hint", self.hint.len(), s.hint_len()));
        }
        if self.mask.len() != s.mask_len() {
            return Err(shape_err("hint mask", self.mask.len(), s.mask_len()));
        }
        if let Some(p) = &self.inpaint
            && (p.values.len() != s.motion_len() || p.mask.len() != s.motion_len())
        {
            return Err(shape_err(
                "inpaint",
                p.values.len().min(p.mask.len()),
                s.motion_len(),
            ));
        }
        Ok(())
    }
}

/// Where the sampler's noise comes from.
#[derive(Debug)]
pub enum Noise<'a> {
    /// Draw from a seeded generator (initial `x_T`, then one tensor per non-final step).
    Seeded(&'a mut Pcg32),
    /// Replay external tensors: `init` `[batch, frames, pose_dim]`, `steps`
    /// `[K - 1, batch, frames, pose_dim]` (the noise added after each non-final step).
    Replay {
        /// Initial `x_T`.
        init: &'a [f32],
        /// Per-step noise.
        steps: &'a [f32],
    },
}

/// Counters and stage times of one sampling run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SampleStats {
    /// Denoising forward calls (one per step).
    pub denoise_calls: usize,
    /// Time in denoising forward calls.
    pub denoise_time: Duration,
    /// Guidance counters and times.
    pub guide: GuideStats,
}

/// The result of best-of-N selection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BestOfN {
    /// Index of the chosen candidate.
    pub index: usize,
    /// Its total reward.
    pub reward: f32,
}

/// Ancestral sampler with caller-independent, preallocated buffers for one denoiser shape.
#[derive(Debug, Clone)]
pub struct Sampler {
    shape: DenoiserShape,
    x: Vec<f32>,
    x0: Vec<f32>,
    t: Vec<i32>,
    z: Vec<f32>,
    scratch: GuideScratch,
}

impl Sampler {
    /// Buffers for `shape`.
    pub fn new(shape: DenoiserShape) -> Self {
        let n = shape.motion_len();
        Self {
            shape,
            x: vec![0.0; n],
            x0: vec![0.0; n],
            t: vec![0; shape.batch],
            z: vec![0.0; n],
            scratch: GuideScratch::new(&shape),
        }
    }

    /// The shape this sampler was built for.
    pub fn shape(&self) -> DenoiserShape {
        self.shape
    }

    /// The last run's result, normalised (`[batch, frames, pose_dim]`).
    pub fn result(&self) -> &[f32] {
        &self.x
    }

    /// Candidate `item` of the last result, de-normalised, into `out` (`frames * pose_dim`).
    ///
    /// # Panics
    /// If `item >= batch` or `out` has the wrong length.
    pub fn result_poses(&self, norm: &Normalizer, item: usize, out: &mut [f32]) {
        let per = self.shape.frames * self.shape.pose_dim;
        norm.denormalize(&self.x[item * per..(item + 1) * per], out);
    }

    /// Runs one sampling run; the result is in [`Self::result`].
    ///
    /// # Errors
    /// [`SampleError::Shape`] when the schedule, normaliser, conditioning or replayed noise do
    /// not fit the denoiser's shape; [`SampleError::Denoiser`] when a denoiser call fails.
    #[allow(clippy::too_many_arguments)]
    pub fn sample<D: Denoiser + ?Sized>(
        &mut self,
        den: &mut D,
        sched: &Schedule,
        norm: &Normalizer,
        cond: &Conditioning,
        guidance: &GuidanceConfig,
        reward: &mut dyn RewardFn,
        noise: Noise<'_>,
    ) -> Result<SampleStats, SampleError> {
        let s = self.shape;
        if den.shape() != s {
            return Err(SampleError::Shape(format!(
                "denoiser shape {:?} differs from sampler shape {s:?}",
                den.shape()
            )));
        }
        if sched.timesteps() != s.timesteps {
            return Err(SampleError::Shape(format!(
                "schedule has T={}, denoiser T={}",
                sched.timesteps(),
                s.timesteps
            )));
        }
        if norm.dim() != s.pose_dim {
            return Err(shape_err("normaliser", norm.dim(), s.pose_dim));
        }
        cond.check(&s)?;
        let n = s.motion_len();
        let k = sched.steps().len();
        let mut noise = noise;
        match &mut noise {
            Noise::Seeded(r) => r.fill_normal(&mut self.x),
            Noise::Replay { init, steps } => {
                if init.len() != n {
                    return Err(shape_err("replayed initial noise", init.len(), n));
                }
                if steps.len() != (k - 1) * n {
                    return Err(shape_err("replayed step noise", steps.len(), (k - 1) * n));
                }
                self.x.copy_from_slice(init);
            }
        }
        let resolved = guidance.resolved(sched);
        let guidance = &resolved;
        let ctx = GuideContext {
            shape: s,
            norm,
            action: &cond.action,
            hint: &cond.hint,
            mask: &cond.mask,
            inpaint: cond.inpaint.as_ref(),
        };
        let mut stats = SampleStats::default();
        for (i, st) in sched.steps().iter().enumerate() {
            self.t.fill(st.t);
            let input = DenoiserInput {
                x_t: &self.x,
                t: &self.t,
                action: &cond.action,
                hint: &cond.hint,
                mask: &cond.mask,
            };
            let t0 = Instant::now();
            den.x0(&input, &mut self.x0)?;
            stats.denoise_time += t0.elapsed();
            stats.denoise_calls += 1;
            if let Some(p) = cond.inpaint.as_ref().filter(|p| p.active(st.t)) {
                p.apply(&mut self.x0);
            }
            // mu goes into x0's buffer; x keeps x_t until mu is complete.
            if st.is_last() {
                guide_mu(
                    den,
                    guidance,
                    st,
                    &ctx,
                    reward,
                    &mut self.x0,
                    &mut self.scratch,
                    &mut stats.guide,
                )?;
                self.x.copy_from_slice(&self.x0);
                break;
            }
            let (c0, ct, sd) = (
                st.coef_x0 as f32,
                st.coef_xt as f32,
                st.variance.sqrt() as f32,
            );
            for (m, x) in self.x0.iter_mut().zip(&self.x) {
                *m = c0 * *m + ct * x;
            }
            guide_mu(
                den,
                guidance,
                st,
                &ctx,
                reward,
                &mut self.x0,
                &mut self.scratch,
                &mut stats.guide,
            )?;
            match &mut noise {
                Noise::Seeded(r) => r.fill_normal(&mut self.z),
                Noise::Replay { steps, .. } => self.z.copy_from_slice(&steps[i * n..(i + 1) * n]),
            }
            for ((x, m), z) in self.x.iter_mut().zip(&self.x0).zip(&self.z) {
                *x = *m + sd * z;
            }
        }
        Ok(stats)
    }

    /// Evaluates `reward` on every candidate of the last result and picks the best (a
    /// non-finite reward never wins; all non-finite picks candidate 0 with reward -inf).
    /// The per-candidate rewards are in [`Self::rewards`].
    pub fn best_of_n(&mut self, norm: &Normalizer, reward: &mut dyn RewardFn) -> BestOfN {
        let per = self.shape.frames * self.shape.pose_dim;
        norm.denormalize(&self.x, &mut self.scratch.poses);
        let mut best = BestOfN {
            index: 0,
            reward: f32::NEG_INFINITY,
        };
        for b in 0..self.shape.batch {
            let r = reward.evaluate(
                &self.scratch.poses[b * per..(b + 1) * per],
                &mut self.scratch.pose_grad,
            );
            self.scratch.rewards[b] = r;
            if r.is_finite() && r > best.reward {
                best = BestOfN {
                    index: b,
                    reward: r,
                };
            }
        }
        best
    }

    /// Per-candidate rewards of the last [`Self::best_of_n`] (or last guidance evaluation).
    pub fn rewards(&self) -> &[f32] {
        self.scratch.rewards()
    }
}
