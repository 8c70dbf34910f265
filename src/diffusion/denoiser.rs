//! The `Denoiser` trait: the motion prior as the sampler sees it.
//!
//! A denoiser predicts x0 from a noisy motion x_t (normalised 69-D poses, row-major
//! `[batch, frames, pose_dim]`), the teacher timestep t (`0..timesteps`), the action
//! (0 locomotion, 1 sit, 2 lie) and ControlNet joint hints (`[batch, frames, joints, 3]`
//! metres in the canonical frame, with a `[batch, frames, joints]` mask, 1 where given). It
//! also gives the vector-Jacobian product `J^T v` with `J = d x0_hat / d x_t`, which DIP
//! guidance chains reward gradients through. Implementations run with caller-owned buffers.

/// Fixed sizes of a denoiser's calls.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DenoiserShape {
    /// Motions per call (the graph's fixed batch size).
    pub batch: usize,
    /// Frames per motion (160).
    pub frames: usize,
    /// Values per frame (69).
    pub pose_dim: usize,
    /// Joints a hint can address (22).
    pub joints: usize,
    /// Teacher timesteps T; valid t are `0..timesteps`.
    pub timesteps: i32,
    /// Number of actions; valid actions are `0..actions`.
    pub actions: i32,
}

impl DenoiserShape {
    /// The shape of the shipped prior for a batch size: 160 frames, 69-D, 22 joints, T 1000, 3 actions.
    pub const fn dip(batch: usize) -> Self {
        Self {
            batch,
            frames: 160,
            pose_dim: 69,
            joints: 22,
            timesteps: 1000,
            actions: 3,
        }
    }

    /// Length of an x_t, x0, v or gradient buffer.
    pub const fn motion_len(&self) -> usize {
        self.batch * self.frames * self.pose_dim
    }

    /// Length of a hint buffer.
    pub const fn hint_len(&self) -> usize {
        self.batch * self.frames * self.joints * 3
    }

    /// Length of a mask buffer.
    pub const fn mask_len(&self) -> usize {
        self.batch * self.frames * self.joints
    }
}

/// Borrowed inputs of one denoiser call (row-major, see the module doc).
#[derive(Debug, Clone, Copy)]
pub struct DenoiserInput<'a> {
    /// Noisy motion `[batch, frames, pose_dim]`, normalised.
    pub x_t: &'a [f32],
    /// Timestep per motion `[batch]`.
    pub t: &'a [i32],
    /// Action per motion `[batch]`.
    pub action: &'a [i32],
    /// Joint hints `[batch, frames, joints, 3]`.
    pub hint: &'a [f32],
    /// Hint mask `[batch, frames, joints]`.
    pub mask: &'a [f32],
}

/// Why a denoiser call failed.
#[derive(Debug, thiserror::Error)]
pub enum DenoiserError {
    /// A buffer has the wrong number of values.
    #[error("denoiser buffer `{what}`: expected {expected} values, got {got}")]
    Length {
        /// Which buffer.
        what: &'static str,
        /// Values the shape needs.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A timestep outside `0..timesteps`.
    #[error("denoiser timestep {t} outside 0..{max}")]
    Timestep {
        /// The timestep given.
        t: i32,
        /// The number of timesteps.
        max: i32,
    },
    /// An action outside `0..actions`.
    #[error("denoiser action {action} outside 0..{max}")]
    Action {
        /// The action given.
        action: i32,
        /// The number of actions.
        max: i32,
    },
    /// The backend (e.g. tract) failed; its message.
    #[error("denoiser backend: {0}")]
    Backend(String),
}

fn check_len(what: &'static str, got: usize, expected: usize) -> Result<(), DenoiserError> {
    if got == expected {
        Ok(())
    } else {
        Err(DenoiserError::Length {
            what,
            expected,
            got,
        })
    }
}

impl DenoiserInput<'_> {
    /// Check every buffer length and the timestep and action ranges against a shape.
    ///
    /// # Errors
    /// The first mismatch found, as a [`DenoiserError`].
    pub fn check(&self, s: &DenoiserShape) -> Result<(), DenoiserError> {
        check_len("x_t", self.x_t.len(), s.motion_len())?;
        check_len("t", self.t.len(), s.batch)?;
        check_len("action", self.action.len(), s.batch)?;
        check_len("hint", self.hint.len(), s.hint_len())?;
        check_len("mask", self.mask.len(), s.mask_len())?;
        if let Some(&t) = self.t.iter().find(|&&t| t < 0 || t >= s.timesteps) {
            return Err(DenoiserError::Timestep {
                t,
                max: s.timesteps,
            });
        }
        if let Some(&a) = self.action.iter().find(|&&a| a < 0 || a >= s.actions) {
            return Err(DenoiserError::Action {
                action: a,
                max: s.actions,
            });
        }
        Ok(())
    }
}

/// Check that an output buffer has the motion length of a shape.
///
/// # Errors
/// [`DenoiserError::Length`] naming the buffer.
pub fn check_motion_buffer(
    what: &'static str,
    buf: &[f32],
    s: &DenoiserShape,
) -> Result<(), DenoiserError> {
    check_len(what, buf.len(), s.motion_len())
}

/// An x0-predicting motion prior with its vector-Jacobian product.
pub trait Denoiser {
    /// The fixed sizes this denoiser runs at.
    fn shape(&self) -> DenoiserShape;

    /// Predict x0 into `out` (`motion_len` values).
    ///
    /// # Errors
    /// Wrong buffer lengths, out-of-range t or action, or a backend failure.
    fn x0(&mut self, input: &DenoiserInput<'_>, out: &mut [f32]) -> Result<(), DenoiserError>;

    /// Predict x0 into `out_x0` and write `J^T v` (J = d x0 / d x_t) into `out_grad`.
    ///
    /// # Errors
    /// Wrong buffer lengths, out-of-range t or action, or a backend failure.
    fn x0_vjp(
        &mut self,
        input: &DenoiserInput<'_>,
        v: &[f32],
        out_x0: &mut [f32],
        out_grad: &mut [f32],
    ) -> Result<(), DenoiserError>;

    /// Predict x0 like [`Denoiser::x0`], keeping what [`Denoiser::vjp_last`] needs to give
    /// `J^T v` at this same input without running the forward pass again (a backend with the
    /// VJP split at its residuals). Default: [`Denoiser::x0`].
    ///
    /// # Errors
    /// As [`Denoiser::x0`].
    fn x0_keep(&mut self, input: &DenoiserInput<'_>, out: &mut [f32]) -> Result<(), DenoiserError> {
        self.x0(input, out)
    }

    /// `J^T v` at `input` into `out_grad`. When `input` is the input of the last
    /// [`Denoiser::x0_keep`] call, a backend that kept its residuals runs only the backward
    /// part; otherwise (and by default) this is [`Denoiser::x0_vjp`], which may overwrite
    /// `scratch_x0` with x0.
    ///
    /// # Errors
    /// As [`Denoiser::x0_vjp`].
    fn vjp_last(
        &mut self,
        input: &DenoiserInput<'_>,
        v: &[f32],
        scratch_x0: &mut [f32],
        out_grad: &mut [f32],
    ) -> Result<(), DenoiserError> {
        self.x0_vjp(input, v, scratch_x0, out_grad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bufs(s: &DenoiserShape) -> (Vec<f32>, Vec<i32>, Vec<i32>, Vec<f32>, Vec<f32>) {
        (
            vec![0.0; s.motion_len()],
            vec![0; s.batch],
            vec![0; s.batch],
            vec![0.0; s.hint_len()],
            vec![0.0; s.mask_len()],
        )
    }

    #[test]
    fn input_check_accepts_matching_buffers() {
        let s = DenoiserShape::dip(2);
        let (x, t, a, h, m) = bufs(&s);
        let inp = DenoiserInput {
            x_t: &x,
            t: &t,
            action: &a,
            hint: &h,
            mask: &m,
        };
        assert!(inp.check(&s).is_ok());
    }

    #[test]
    fn input_check_names_the_short_buffer() {
        let s = DenoiserShape::dip(2);
        let (x, t, a, h, m) = bufs(&s);
        let inp = DenoiserInput {
            x_t: &x,
            t: &t,
            action: &a,
            hint: &h[1..],
            mask: &m,
        };
        let e = inp.check(&s).unwrap_err();
        assert!(
            matches!(e, DenoiserError::Length { what: "hint", .. }),
            "{e}"
        );
    }

    #[test]
    fn input_check_rejects_out_of_range_timestep_and_action() {
        let s = DenoiserShape::dip(1);
        let (x, _, a, h, m) = bufs(&s);
        let inp = DenoiserInput {
            x_t: &x,
            t: &[1000],
            action: &a,
            hint: &h,
            mask: &m,
        };
        assert!(matches!(
            inp.check(&s),
            Err(DenoiserError::Timestep { t: 1000, .. })
        ));
        let inp = DenoiserInput {
            x_t: &x,
            t: &[5],
            action: &[3],
            hint: &h,
            mask: &m,
        };
        assert!(matches!(
            inp.check(&s),
            Err(DenoiserError::Action { action: 3, .. })
        ));
        let inp = DenoiserInput {
            x_t: &x,
            t: &[-1],
            action: &a,
            hint: &h,
            mask: &m,
        };
        assert!(inp.check(&s).is_err());
    }
}
