//! Diffusion: schedules, posterior math, the `Denoiser` trait, the sampler and DIP guidance.
pub mod denoiser;
pub mod guidance;
pub mod mock;
pub mod reward_adapter;
pub mod rng;
pub mod sampler;
pub mod schedule;

#[cfg(test)]
mod tests;
