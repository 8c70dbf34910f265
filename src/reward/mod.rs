//! Rewards: the six DIP rewards with analytic gradients and the `SceneField` trait.

pub mod field;
