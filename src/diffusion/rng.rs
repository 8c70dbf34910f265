//! Seeded noise for the sampler: PCG32 with Box-Muller normals.
//!
//! [`Pcg32`] is O'Neill's PCG-XSH-RR 64/32 generator (64-bit LCG state, multiplier
//! 6364136223846793005, odd increment from the stream id, xorshift-high + random rotation
//! output). A normal draw takes two 64-bit uniforms `u1 in (0, 1]`, `u2 in [0, 1)` (53 bits
//! each, built from two 32-bit outputs) and returns both Box-Muller values
//! `sqrt(-2 ln u1) (cos, sin)(2 pi u2)` computed in f64 then rounded to f32. The same seed and
//! stream give the same sequence bit for bit on one platform (f64 `ln`/`cos`/`sin` come from
//! the platform libm; different libms may differ in the last bit of a few values).

/// PCG-XSH-RR 64/32 random number generator.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pcg32 {
    state: u64,
    inc: u64,
    spare: Option<u32>,
}

const MULT: u64 = 6_364_136_223_846_793_005;

impl Pcg32 {
    /// A generator for `seed` on stream `stream` (the reference PCG seeding procedure).
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut r = Self {
            state: 0,
            inc: (stream << 1) | 1,
            spare: None,
        };
        r.next_u32();
        r.state = r.state.wrapping_add(seed);
        r.next_u32();
        r
    }

    /// Next 32 random bits.
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old.wrapping_mul(MULT).wrapping_add(self.inc);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        let hi = u64::from(self.next_u32());
        let lo = u64::from(self.next_u32());
        (((hi << 32) | lo) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// One standard normal value (Box-Muller; the second value of each pair is kept).
    pub fn next_normal(&mut self) -> f32 {
        if let Some(bits) = self.spare.take() {
            return f32::from_bits(bits);
        }
        let u1 = 1.0 - self.next_f64(); // (0, 1]: ln is finite
        let u2 = self.next_f64();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(((r * s) as f32).to_bits());
        (r * c) as f32
    }

    /// Fills `out` with standard normal values.
    pub fn fill_normal(&mut self, out: &mut [f32]) {
        for x in out {
            *x = self.next_normal();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pcg32_matches_the_reference_sequence() {
        // pcg32-global demo (O'Neill, pcg-c-basic): seed 42, stream 54.
        let mut r = Pcg32::new(42, 54);
        let got: Vec<u32> = (0..6).map(|_| r.next_u32()).collect();
        assert_eq!(
            got,
            [
                0xa15c02b7, 0x7b47f409, 0xba1d3330, 0x83d2f293, 0xbfa4784b, 0xcbed606e
            ]
        );
    }

    #[test]
    fn same_seed_gives_same_normals_and_other_seeds_differ() {
        let mut a = Pcg32::new(7, 0);
        let mut b = Pcg32::new(7, 0);
        let mut c = Pcg32::new(8, 0);
        let (mut x, mut y, mut z) = (vec![0.0f32; 101], vec![0.0f32; 101], vec![0.0f32; 101]);
        a.fill_normal(&mut x);
        b.fill_normal(&mut y);
        c.fill_normal(&mut z);
        assert!(x.iter().zip(&y).all(|(p, q)| p.to_bits() == q.to_bits()));
        assert!(x.iter().zip(&z).filter(|(p, q)| p != q).count() > 95);
    }

    #[test]
    fn normals_have_unit_moments() {
        let mut r = Pcg32::new(1, 3);
        let n = 200_000;
        let (mut s1, mut s2, mut s4) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..n {
            let x = f64::from(r.next_normal());
            assert!(x.is_finite());
            s1 += x;
            s2 += x * x;
            s4 += x * x * x * x;
        }
        let nf = n as f64;
        let (m, v, k) = (s1 / nf, s2 / nf, s4 / nf);
        // Standard errors: mean 1/sqrt(n) = 0.0022, var sqrt(2/n) = 0.0032, 4th moment ~0.011.
        assert!(m.abs() < 0.012, "mean {m}");
        assert!((v - 1.0).abs() < 0.016, "var {v}");
        assert!((k - 3.0).abs() < 0.06, "kurtosis {k}");
    }
}
