//! Diffusion: schedules, posterior math, the `Denoiser` trait, the sampler and DIP guidance.
pub mod denoiser;
