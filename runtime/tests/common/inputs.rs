//! Random denoiser inputs and the relative error the trained-model tests compare with.
//! Include with `#[path = "common/inputs.rs"] mod inputs;`.

use dip::diffusion::denoiser::{DenoiserInput, DenoiserShape};
use dip::diffusion::rng::Pcg32;

/// Two x_t, a cotangent v, hints with every `mask_every`-th joint set, t and action.
pub struct Inputs {
    pub x: Vec<f32>,
    pub x2: Vec<f32>,
    pub v: Vec<f32>,
    pub hint: Vec<f32>,
    pub mask: Vec<f32>,
    pub t: Vec<i32>,
    pub action: Vec<i32>,
}

impl Inputs {
    /// Normal x_t, x2, v and hints from `seed` (in that order), batch 1.
    pub fn new(s: &DenoiserShape, seed: u64, mask_every: usize, t: i32, action: i32) -> Self {
        let n = s.motion_len();
        let mut rng = Pcg32::new(seed, 0);
        let mut draw = |len: usize| {
            let mut v = vec![0.0f32; len];
            rng.fill_normal(&mut v);
            v
        };
        let (x, x2, v, hint) = (draw(n), draw(n), draw(n), draw(s.hint_len()));
        let mask = (0..s.mask_len())
            .map(|i| (i % mask_every == 0) as u8 as f32)
            .collect();
        Self {
            x,
            x2,
            v,
            hint,
            mask,
            t: vec![t],
            action: vec![action],
        }
    }

    /// The input at `x` (or at `x2`).
    pub fn input(&self, second: bool) -> DenoiserInput<'_> {
        DenoiserInput {
            x_t: if second { &self.x2 } else { &self.x },
            t: &self.t,
            action: &self.action,
            hint: &self.hint,
            mask: &self.mask,
        }
    }
}

/// max |a - b| / max |b|.
pub fn rel(a: &[f32], b: &[f32]) -> f32 {
    let num = a
        .iter()
        .zip(b)
        .map(|(p, q)| (p - q).abs())
        .fold(0.0f32, f32::max);
    num / b.iter().map(|q| q.abs()).fold(0.0f32, f32::max)
}
