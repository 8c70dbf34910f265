//! The layered two-thread denoiser vs the whole graphs: per-call time and largest difference.
//!
//! `cargo run --release -p dip-runtime --example layered_vs_whole [models]`
use std::time::Instant;

use dip::diffusion::denoiser::{Denoiser, DenoiserInput};
use dip_runtime::infer::{TractDenoiser, package::ModelPackage};

fn main() {
    let dir = std::env::args().nth(1).unwrap_or_else(|| "models".into());
    let pkg = ModelPackage::open(std::path::Path::new(&dir)).expect("package");
    let mut d = TractDenoiser::load_package(&pkg, 1).expect("load");
    assert!(d.has_layered(), "package has no layer pieces");
    let s = d.shape();
    let n = s.motion_len();
    let x: Vec<f32> = (0..n)
        .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
        .collect();
    let v: Vec<f32> = (0..n)
        .map(|i| ((i * 104729) % 1000) as f32 / 5000.0 - 0.1)
        .collect();
    let (t, a) = (vec![400i32], vec![1i32]);
    let mut hint = vec![0f32; s.hint_len()];
    let mut mask = vec![0f32; s.mask_len()];
    for f in 0..10 {
        mask[f * s.joints] = 1.0;
        hint[f * s.joints * 3] = 0.01 * f as f32;
    }
    let inp = DenoiserInput {
        x_t: &x,
        t: &t,
        action: &a,
        hint: &hint,
        mask: &mask,
    };
    let mut out = [vec![0f32; n], vec![0f32; n]];
    let mut g = [vec![0f32; n], vec![0f32; n]];
    let mut scratch = vec![0f32; n];
    for (k, layered) in [true, false].into_iter().enumerate() {
        d.set_use_layered(layered);
        d.x0_keep(&inp, &mut out[k]).expect("denoiser call");
        d.vjp_last(&inp, &v, &mut scratch, &mut g[k])
            .expect("denoiser call");
    }
    let rel = |a: &[f32], b: &[f32]| {
        let m = b.iter().fold(0f32, |m, x| m.max(x.abs()));
        a.iter().zip(b).fold(0f32, |e, (x, y)| e.max((x - y).abs())) / m
    };
    println!(
        "layered vs whole: x0 rel {:.2e}, J^T v rel {:.2e}",
        rel(&out[0], &out[1]),
        rel(&g[0], &g[1])
    );
    let reps = 30;
    for round in 0..3 {
        for layered in [true, false] {
            d.set_use_layered(layered);
            let t0 = Instant::now();
            for _ in 0..reps {
                d.x0(&inp, &mut out[0]).expect("denoiser call");
            }
            let fwd = t0.elapsed().as_secs_f64() * 1e3 / reps as f64;
            let t0 = Instant::now();
            for _ in 0..reps {
                d.x0_keep(&inp, &mut out[0]).expect("denoiser call");
            }
            let keep = t0.elapsed().as_secs_f64() * 1e3 / reps as f64;
            let t0 = Instant::now();
            for _ in 0..reps {
                d.vjp_last(&inp, &v, &mut scratch, &mut g[0])
                    .expect("denoiser call");
            }
            let bwd = t0.elapsed().as_secs_f64() * 1e3 / reps as f64;

            println!(
                "round {round} {}: forward {fwd:.2} ms, forward keeping residuals {keep:.2} ms, backward {bwd:.2} ms",
                if layered {
                    "layered (2 threads)"
                } else {
                    "whole graphs       "
                }
            );
        }
    }
}
