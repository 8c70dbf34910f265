//! Why every `TractDenoiser` call ends with `vzeroupper`: the time of 11,040 normal draws
//! (our scalar code) before any tract call, right after one, and after clearing the upper
//! vector state.
//!
//! `cargo run --release -p dip-runtime --example avx_state [models]`
use std::time::Instant;

use dip::diffusion::denoiser::{Denoiser, DenoiserInput};
use dip::diffusion::rng::Pcg32;
use dip_runtime::infer::{TractDenoiser, clear_upper_vector_state, package::ModelPackage};

fn draws(r: &mut Pcg32, v: &mut [f32]) -> f64 {
    let t0 = Instant::now();
    r.fill_normal(v);
    t0.elapsed().as_secs_f64() * 1e3
}

fn main() {
    let dir = std::env::args().nth(1).unwrap_or_else(|| "models".into());
    let pkg = ModelPackage::open(std::path::Path::new(&dir)).expect("package");
    let mut d = TractDenoiser::load_package(&pkg, 1).expect("load");
    let s = d.shape();
    let x = vec![0.3f32; s.motion_len()];
    let (t, a) = (vec![400], vec![0]);
    let (h, m) = (vec![0f32; s.hint_len()], vec![0f32; s.mask_len()]);
    let inp = DenoiserInput {
        x_t: &x,
        t: &t,
        action: &a,
        hint: &h,
        mask: &m,
    };
    let mut out = vec![0f32; s.motion_len()];
    let mut r = Pcg32::new(1, 0);
    let mut v = vec![0f32; s.motion_len()];
    let before = draws(&mut r, &mut v);
    for _ in 0..3 {
        // The raw tract call, without the denoiser's own clearing.
        d.x0_uncleared(&inp, &mut out).expect("x0");
        let dirty = draws(&mut r, &mut v);
        let dirty2 = draws(&mut r, &mut v);
        clear_upper_vector_state();
        let clean = draws(&mut r, &mut v);
        println!(
            "{} normals: before any tract call {before:.3} ms; after a tract call {dirty:.3} / \
             {dirty2:.3} ms; after vzeroupper {clean:.3} ms",
            v.len()
        );
    }
}
