//! Parity of the tract denoiser with JAX: the committed tiny graphs and golden vectors in
//! `training/golden/` (written by `python -m dip_train.golden`, see training/README.md).

use std::path::{Path, PathBuf};

use dip::diffusion::denoiser::{Denoiser, DenoiserError, DenoiserInput, DenoiserShape};
use dip_runtime::infer::{InferError, TractDenoiser};
use serde_json::Value;

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../training/golden")
}

fn manifest() -> Value {
    let p = golden_dir().join("manifest.json");
    let s = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&s).expect("manifest.json parses")
}

fn raw(m: &Value, name: &str) -> (Vec<u8>, Vec<usize>, String) {
    let t = &m["tensors"][name];
    let file = t["file"]
        .as_str()
        .unwrap_or_else(|| panic!("tensor {name} not in manifest"));
    let bytes = std::fs::read(golden_dir().join(file)).expect("golden tensor file");
    let shape: Vec<usize> = t["shape"]
        .as_array()
        .expect("shape")
        .iter()
        .map(|v| v.as_u64().expect("dim") as usize)
        .collect();
    let n: usize = shape.iter().product();
    assert_eq!(bytes.len(), 4 * n, "{file}: size");
    (
        bytes,
        shape,
        t["dtype"].as_str().expect("dtype").to_string(),
    )
}

fn f32s(m: &Value, name: &str) -> Vec<f32> {
    let (b, _, dt) = raw(m, name);
    assert_eq!(dt, "f32", "{name}");
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn i32s(m: &Value, name: &str) -> Vec<i32> {
    let (b, _, dt) = raw(m, name);
    assert_eq!(dt, "i32", "{name}");
    b.chunks_exact(4)
        .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// max |a - b| / max |b|.
fn rel_err(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    let num = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    let den = b.iter().map(|y| y.abs()).fold(0.0f32, f32::max);
    assert!(den > 0.0, "reference is all zero: the test could not fail");
    num / den
}

fn denoiser(batch: usize) -> TractDenoiser {
    let d = golden_dir();
    TractDenoiser::load(
        &d.join(format!("tiny_fwd_b{batch}.onnx")),
        &d.join(format!("tiny_vjp_b{batch}.onnx")),
        DenoiserShape::dip(batch),
    )
    .expect("tiny graphs load")
}

fn check_batch(batch: usize) {
    let m = manifest();
    let p = |k: &str| format!("b{batch}_{k}");
    let (x_t, t, a, h, mk, v) = (
        f32s(&m, &p("x_t")),
        i32s(&m, &p("t")),
        i32s(&m, &p("action")),
        f32s(&m, &p("hint")),
        f32s(&m, &p("mask")),
        f32s(&m, &p("v")),
    );
    let mut den = denoiser(batch);
    let inp = DenoiserInput {
        x_t: &x_t,
        t: &t,
        action: &a,
        hint: &h,
        mask: &mk,
    };
    let n = den.shape().motion_len();
    let mut x0 = vec![0.0f32; n];
    den.x0(&inp, &mut x0).expect("forward runs");
    let e = rel_err(&x0, &f32s(&m, &p("x0")));
    assert!(e < 1e-4, "forward b{batch}: rel err {e}");
    let (mut y, mut g) = (vec![0.0f32; n], vec![0.0f32; n]);
    den.x0_vjp(&inp, &v, &mut y, &mut g).expect("vjp runs");
    let ey = rel_err(&y, &f32s(&m, &p("vjp_x0")));
    let eg = rel_err(&g, &f32s(&m, &p("grad")));
    assert!(
        ey < 1e-4 && eg < 1e-4,
        "vjp b{batch}: x0 rel err {ey}, grad rel err {eg}"
    );
    // A second run on the same state gives the same numbers (no state leaks between runs).
    let mut x0b = vec![0.0f32; n];
    den.x0(&inp, &mut x0b).expect("forward runs twice");
    assert_eq!(x0, x0b);
}

#[test]
fn tract_forward_and_vjp_match_jax_golden_batch_1() {
    check_batch(1);
}

#[test]
fn tract_forward_and_vjp_match_jax_golden_batch_8() {
    check_batch(8);
}

#[test]
fn unguided_few_step_sampling_replays_the_jax_run() {
    let m = manifest();
    let sched_path = golden_dir().join(m["sample_schedule"].as_str().expect("schedule name"));
    let sched: Value =
        serde_json::from_str(&std::fs::read_to_string(&sched_path).expect("schedule"))
            .expect("json");
    let steps = sched["steps"].as_array().expect("steps");
    let action = [m["sample_action"].as_i64().expect("action") as i32];
    let mut den = denoiser(1);
    let s = den.shape();
    let n = s.motion_len();
    let (hint, mask) = (vec![0.0f32; s.hint_len()], vec![0.0f32; s.mask_len()]);
    let noise = f32s(&m, "sample_noise");
    assert_eq!(noise.len(), (steps.len() - 1) * n);
    let mut x = f32s(&m, "sample_x_init");
    let mut x0 = vec![0.0f32; n];
    for (i, st) in steps.iter().enumerate() {
        let t = [st["t"].as_i64().expect("t") as i32];
        let inp = DenoiserInput {
            x_t: &x,
            t: &t,
            action: &action,
            hint: &hint,
            mask: &mask,
        };
        den.x0(&inp, &mut x0).expect("denoise step");
        if i + 1 == steps.len() {
            x.copy_from_slice(&x0);
        } else {
            let c0 = st["coef_x0"].as_f64().expect("coef_x0") as f32;
            let ct = st["coef_xt"].as_f64().expect("coef_xt") as f32;
            let sd = (st["variance"].as_f64().expect("variance").sqrt()) as f32;
            let z = &noise[i * n..(i + 1) * n];
            for k in 0..n {
                x[k] = c0 * x0[k] + ct * x[k] + sd * z[k];
            }
        }
    }
    let e = rel_err(&x, &f32s(&m, "sample_x0"));
    assert!(e < 1e-4, "sampling run: rel err {e}");
}

#[test]
fn wrong_buffer_lengths_are_rejected_before_running() {
    let mut den = denoiser(1);
    let s = den.shape();
    let (x, h, mk) = (
        vec![0.0f32; s.motion_len()],
        vec![0.0f32; s.hint_len()],
        vec![0.0f32; s.mask_len()],
    );
    let inp = DenoiserInput {
        x_t: &x,
        t: &[10],
        action: &[0],
        hint: &h,
        mask: &mk,
    };
    let mut short = vec![0.0f32; s.motion_len() - 1];
    assert!(matches!(
        den.x0(&inp, &mut short),
        Err(DenoiserError::Length { what: "out", .. })
    ));
    let mut o = vec![0.0f32; s.motion_len()];
    let mut g = vec![0.0f32; s.motion_len()];
    assert!(matches!(
        den.x0_vjp(&inp, &x[1..], &mut o, &mut g),
        Err(DenoiserError::Length { what: "v", .. })
    ));
}

#[test]
fn missing_or_mismatched_graph_files_give_errors_naming_the_file() {
    let d = golden_dir();
    let missing = d.join("no_such_graph.onnx");
    match TractDenoiser::load(&missing, &d.join("tiny_vjp_b1.onnx"), DenoiserShape::dip(1)) {
        Err(InferError::Load { path, .. }) => assert_eq!(path, missing),
        other => panic!("expected a load error, got {other:?}"),
    }
    // A forward graph where the VJP graph belongs has too few inputs.
    let fwd = d.join("tiny_fwd_b1.onnx");
    match TractDenoiser::load(&fwd, &fwd, DenoiserShape::dip(1)) {
        Err(e @ InferError::Interface { .. }) => {
            assert!(e.to_string().contains("tiny_fwd_b1.onnx"))
        }
        other => panic!("expected an interface error, got {other:?}"),
    }
    // A batch-1 graph asked to run at batch 8 is rejected at load time.
    let r = TractDenoiser::load(&fwd, &d.join("tiny_vjp_b1.onnx"), DenoiserShape::dip(8));
    assert!(r.is_err(), "batch mismatch must not load");
}
