//! Test helpers: a small deterministic RNG and rotation comparisons.

use glam::{Mat3, Vec3};

/// SplitMix64: tiny, deterministic, good enough for property tests.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from a seed, XORed with `DIP_TEST_SEED` when set (default 0: deterministic).
    pub fn new(seed: u64) -> Self {
        Self(
            seed ^ std::env::var("DIP_TEST_SEED")
                .ok()
                .and_then(|s| s.parse().ok())
                .unwrap_or(0u64),
        )
    }

    /// Next raw 64-bit value.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }

    /// A uniformly random unit vector.
    pub fn unit_vec3(&mut self) -> Vec3 {
        loop {
            let v = Vec3::new(
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            );
            let l = v.length();
            if l > 0.1 && l <= 1.0 {
                return v / l;
            }
        }
    }

    /// A random axis-angle vector with angle uniform in [0, max_angle).
    pub fn aa(&mut self, max_angle: f32) -> Vec3 {
        self.unit_vec3() * self.range(0.0, max_angle)
    }
}

/// Largest deviation of `m^T m` from the identity.
pub fn orthonormality_error(m: Mat3) -> f32 {
    let e = m.transpose() * m - Mat3::IDENTITY;
    e.x_axis
        .abs()
        .max_element()
        .max(e.y_axis.abs().max_element())
        .max(e.z_axis.abs().max_element())
}

/// Largest absolute element difference between two matrices.
pub fn mat_diff(a: Mat3, b: Mat3) -> f32 {
    let e = a - b;
    e.x_axis
        .abs()
        .max_element()
        .max(e.y_axis.abs().max_element())
        .max(e.z_axis.abs().max_element())
}
