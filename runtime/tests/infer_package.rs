//! The packaged model form (`training/dip_train/package.py`): the tiny golden graphs packaged
//! into `training/golden/packaged{,_f16}/` (one shared external-data weights file, manifest
//! with sha256) load in tract, give the same numbers as the unpacked graphs, match the JAX
//! golden vectors, and a damaged package is refused with the file named.

use std::path::{Path, PathBuf};

use dip::diffusion::denoiser::{Denoiser, DenoiserInput, DenoiserShape};
use dip_runtime::infer::package::{GraphKind, ModelPackage};
use dip_runtime::infer::{InferError, TractDenoiser};
use serde_json::Value;

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../training/golden")
}

fn manifest() -> Value {
    let p = golden_dir().join("manifest.json");
    serde_json::from_str(&std::fs::read_to_string(&p).expect("golden manifest"))
        .expect("manifest parses")
}

fn read<T>(m: &Value, name: &str, f: fn([u8; 4]) -> T) -> Vec<T> {
    let file = m["tensors"][name]["file"].as_str().expect("tensor listed");
    std::fs::read(golden_dir().join(file))
        .expect("golden tensor")
        .chunks_exact(4)
        .map(|c| f([c[0], c[1], c[2], c[3]]))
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

/// (x0, grad) of a denoiser on the golden inputs of `batch`.
fn run(den: &mut TractDenoiser, batch: usize) -> (Vec<f32>, Vec<f32>) {
    let m = manifest();
    let p = |k: &str| format!("b{batch}_{k}");
    let (x_t, t, a) = (
        read(&m, &p("x_t"), f32::from_le_bytes),
        read(&m, &p("t"), i32::from_le_bytes),
        read(&m, &p("action"), i32::from_le_bytes),
    );
    let (h, mk, v) = (
        read(&m, &p("hint"), f32::from_le_bytes),
        read(&m, &p("mask"), f32::from_le_bytes),
        read(&m, &p("v"), f32::from_le_bytes),
    );
    let inp = DenoiserInput {
        x_t: &x_t,
        t: &t,
        action: &a,
        hint: &h,
        mask: &mk,
    };
    let n = den.shape().motion_len();
    let (mut x0, mut y, mut g) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    den.x0(&inp, &mut x0).expect("forward runs");
    den.x0_vjp(&inp, &v, &mut y, &mut g).expect("vjp runs");
    // Two graphs, optimised separately by tract: the same x0 up to float rounding.
    let worst = x0
        .iter()
        .zip(&y)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(
        worst < 1e-5,
        "forward and vjp graphs agree on x0 (worst |diff| {worst})"
    );
    (x0, g)
}

#[test]
fn packaged_tiny_model_equals_the_unpacked_graphs_and_matches_jax() {
    let pkg = ModelPackage::open(&golden_dir().join("packaged")).expect("package verifies");
    assert_eq!(pkg.batches(), vec![1, 8]);
    assert_eq!(pkg.shape(8), DenoiserShape::dip(8));
    assert_eq!(pkg.weights_dtype, "float32");
    let m = manifest();
    for batch in [1, 8] {
        let mut packed = TractDenoiser::load_package(&pkg, batch).expect("packaged graphs load");
        let d = golden_dir();
        let mut plain = TractDenoiser::load(
            &d.join(format!("tiny_fwd_b{batch}.onnx")),
            &d.join(format!("tiny_vjp_b{batch}.onnx")),
            DenoiserShape::dip(batch),
        )
        .expect("plain graphs load");
        let (x0, g) = run(&mut packed, batch);
        let (x0p, gp) = run(&mut plain, batch);
        assert_eq!(
            x0, x0p,
            "b{batch}: packaged forward differs from the unpacked graph"
        );
        assert_eq!(
            g, gp,
            "b{batch}: packaged VJP differs from the unpacked graph"
        );
        let e0 = rel_err(&x0, &read(&m, &format!("b{batch}_x0"), f32::from_le_bytes));
        let eg = rel_err(&g, &read(&m, &format!("b{batch}_grad"), f32::from_le_bytes));
        assert!(
            e0 < 1e-4 && eg < 1e-4,
            "b{batch}: rel err x0 {e0}, grad {eg}"
        );
    }
}

#[test]
fn float16_weights_package_loads_in_tract_and_stays_within_1e_2_of_jax() {
    let pkg = ModelPackage::open(&golden_dir().join("packaged_f16")).expect("package verifies");
    assert_eq!(pkg.weights_dtype, "float16");
    let mut den = TractDenoiser::load_package(&pkg, 1).expect("f16 graphs load");
    let m = manifest();
    let (x0, g) = run(&mut den, 1);
    let e0 = rel_err(&x0, &read(&m, "b1_x0", f32::from_le_bytes));
    let eg = rel_err(&g, &read(&m, "b1_grad", f32::from_le_bytes));
    eprintln!("float16 weights: rel err x0 {e0:.3e}, grad {eg:.3e}");
    assert!(e0 > 0.0, "float16 rounding should change the outputs");
    assert!(e0 < 1e-2 && eg < 1e-2, "rel err x0 {e0}, grad {eg}");
}

fn copy_package(to: &Path) {
    std::fs::create_dir_all(to).expect("tmp dir");
    for e in std::fs::read_dir(golden_dir().join("packaged")).expect("package dir") {
        let e = e.expect("entry");
        std::fs::copy(e.path(), to.join(e.file_name())).expect("copy");
    }
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dip_infer_package_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn package_err(dir: &Path) -> (PathBuf, String) {
    match ModelPackage::open(dir) {
        Err(InferError::Package { path, msg }) => (path, msg),
        other => panic!("expected a package error, got {other:?}"),
    }
}

#[test]
fn a_damaged_weights_file_is_refused_naming_it() {
    let d = tmp("damaged");
    copy_package(&d);
    let w = d.join("tiny_weights.bin");
    let mut bytes = std::fs::read(&w).expect("weights");
    bytes[1000] ^= 0x40;
    std::fs::write(&w, &bytes).expect("write");
    let (path, msg) = package_err(&d);
    assert_eq!(path, w, "{msg}");
    assert!(msg.contains("sha256"), "{msg}");
    std::fs::remove_file(&w).expect("rm");
    let (path, _) = package_err(&d);
    assert_eq!(path, w);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn malformed_manifests_are_refused_naming_the_manifest() {
    let d = tmp("manifest");
    copy_package(&d);
    let mp = d.join("manifest.json");
    let good = std::fs::read_to_string(&mp).expect("manifest");
    std::fs::write(&mp, "{ not json").expect("write");
    let (path, msg) = package_err(&d);
    assert_eq!(path, mp);
    assert!(msg.contains("not JSON"), "{msg}");
    let other = good.replace("dip-model-package/1", "dip-model-package/999");
    std::fs::write(&mp, other).expect("write");
    let (_, msg) = package_err(&d);
    assert!(msg.contains("format"), "{msg}");
    let mut v: Value = serde_json::from_str(&good).expect("json");
    v["files"]["../escape.bin"] = serde_json::json!({"bytes": 1, "sha256": "00"});
    std::fs::write(&mp, v.to_string()).expect("write");
    let (_, msg) = package_err(&d);
    assert!(msg.contains("leaves the folder"), "{msg}");
    // Layer piece entries need a piece name and one of the three modes.
    let mut v: Value = serde_json::from_str(&good).expect("json");
    let file = v["graphs"]["fwd_b1"]["file"].clone();
    v["graphs"]["x-fwd_b1"] = serde_json::json!({"file": file, "kind": "piece", "batch": 1});
    std::fs::write(&mp, v.to_string()).expect("write");
    let (_, msg) = package_err(&d);
    assert!(msg.contains("piece without piece/mode"), "{msg}");
    v["graphs"]["x-fwd_b1"] = serde_json::json!({"file": file, "kind": "piece", "piece": "pre", "mode": "sideways", "batch": 1});
    std::fs::write(&mp, v.to_string()).expect("write");
    let (_, msg) = package_err(&d);
    assert!(msg.contains("mode \"sideways\""), "{msg}");
    std::fs::remove_file(&mp).expect("rm");
    let (path, _) = package_err(&d);
    assert_eq!(path, mp);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn asking_for_a_batch_the_package_lacks_is_an_error() {
    let pkg = ModelPackage::open(&golden_dir().join("packaged")).expect("package verifies");
    assert!(pkg.graph(GraphKind::Forward, 1).is_ok());
    match TractDenoiser::load_package(&pkg, 3) {
        Err(InferError::Package { msg, .. }) => assert!(msg.contains("batch 3"), "{msg}"),
        other => panic!("expected a package error, got {other:?}"),
    }
}
