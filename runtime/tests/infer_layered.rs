//! The layer pieces on two threads (`infer::layered`) against the whole graphs, on the
//! shipped student: same x0, same `J^T v`, same guided sampling run; a package whose pieces
//! do not fit together is refused naming the file. Skips (with a message) when `models/`
//! holds no package.

use std::path::{Path, PathBuf};

use dip::body::BodyModel;
use dip::diffusion::denoiser::Denoiser;
use dip::diffusion::guidance::GuidanceConfig;
use dip::diffusion::reward_adapter::SceneReward;
use dip::diffusion::rng::Pcg32;
use dip::diffusion::sampler::{Conditioning, Noise, Sampler};
use dip::diffusion::schedule::load_schedule_json;
use dip::reward::field::BoxRoomField;
use dip::reward::{Action, Goal, RewardTask, Rewards};
use dip_runtime::infer::package::ModelPackage;
use dip_runtime::infer::{InferError, TractDenoiser};
use glam::{Vec2, Vec3};

#[path = "common/inputs.rs"]
mod inputs;
use inputs::{Inputs, rel};

fn models() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    if !dip_runtime::infer::layered_pays() {
        eprintln!("skipped: one hardware thread, the layer pieces are not loaded");
        return None;
    }
    if dir.join("manifest.json").exists() {
        Some(dir)
    } else {
        eprintln!("skipped: no model package in {}", dir.display());
        None
    }
}

#[test]
fn layer_pieces_on_two_threads_match_the_whole_graphs() {
    let Some(dir) = models() else { return };
    let pkg = ModelPackage::open(&dir).expect("models/ opens");
    assert!(
        pkg.has_pieces(1),
        "the shipped package has the layer pieces at batch 1"
    );
    let mut den = TractDenoiser::load_package(&pkg, 1).expect("student loads");
    assert!(den.has_layered());
    let s = pkg.shape(1);
    let n = s.motion_len();
    let ins = Inputs::new(&s, 5, 5, 611, 2);
    let (input, input2, v) = (ins.input(false), ins.input(true), &ins.v);
    // Reference: the whole forward and forward+VJP graphs.
    den.set_use_layered(false);
    let (mut y_ref, mut g_ref) = (vec![0.0f32; n], vec![0.0f32; n]);
    den.x0_vjp(&input, v, &mut y_ref, &mut g_ref)
        .expect("whole vjp");
    let mut y2_ref = vec![0.0f32; n];
    den.x0(&input2, &mut y2_ref).expect("whole x0");
    den.set_use_layered(true);
    let (mut y, mut g, mut scratch) = (vec![0.0f32; n], vec![0.0f32; n], vec![0.0f32; n]);
    den.x0(&input, &mut y).expect("layered x0");
    assert!(rel(&y, &y_ref) < 1e-5, "x0 rel err {}", rel(&y, &y_ref));
    den.x0_vjp(&input, v, &mut y, &mut g).expect("layered vjp");
    assert!(rel(&y, &y_ref) < 1e-5, "x0 rel err {}", rel(&y, &y_ref));
    assert!(rel(&g, &g_ref) < 1e-4, "J^T v rel err {}", rel(&g, &g_ref));
    g.fill(0.0);
    den.x0_keep(&input, &mut y).expect("layered x0_keep");
    den.vjp_last(&input, v, &mut scratch, &mut g)
        .expect("layered vjp_last");
    assert!(rel(&g, &g_ref) < 1e-4, "J^T v rel err {}", rel(&g, &g_ref));
    // A plain forward at another input leaves the kept residuals valid for `input`.
    den.x0(&input2, &mut y).expect("layered x0 at input2");
    assert!(rel(&y, &y2_ref) < 1e-5, "x0 rel err {}", rel(&y, &y2_ref));
    den.vjp_last(&input, v, &mut scratch, &mut g)
        .expect("vjp_last after x0");
    assert!(rel(&g, &g_ref) < 1e-4, "J^T v rel err {}", rel(&g, &g_ref));
    // vjp_last at an input nothing was kept for is the full VJP there, not the kept one.
    let mut g2_ref = vec![0.0f32; n];
    den.set_use_layered(false);
    den.x0_vjp(&input2, v, &mut scratch, &mut g2_ref)
        .expect("whole vjp at input2");
    den.set_use_layered(true);
    den.vjp_last(&input2, v, &mut scratch, &mut g)
        .expect("vjp_last at input2");
    assert!(
        rel(&g, &g2_ref) < 1e-4,
        "fallback rel err {}",
        rel(&g, &g2_ref)
    );
    assert!(rel(&g2_ref, &g_ref) > 1e-2, "the two inputs must differ");
}

#[test]
fn a_guided_sampling_run_is_the_same_on_the_layer_pieces_and_the_whole_graphs() {
    let Some(dir) = models() else { return };
    let pkg = ModelPackage::open(&dir).expect("models/ opens");
    let mut den = TractDenoiser::load_package(&pkg, 1).expect("student loads");
    let (sched, norm) =
        load_schedule_json(&dir.join("student_schedule.json")).expect("schedule loads");
    let s = pkg.shape(1);
    let rewards = Rewards::for_action(BodyModel::embedded(), Action::Locomotion).expect("rewards");
    let room = BoxRoomField {
        min: Vec3::new(-4.0, -4.0, 0.0),
        max: Vec3::new(4.0, 4.0, 2.8),
    };
    let task = RewardTask {
        action: Action::Locomotion,
        history: &[],
        goal: Goal::Reach {
            target: Vec2::new(1.2, 0.9),
            speed: 1.0,
        },
    };
    let mut reward = SceneReward::new(&rewards, task, &room, s.frames);
    let cond = Conditioning::new(&s, 0);
    let mut sampler = Sampler::new(s);
    let mut out = Vec::new();
    for layered in [true, false] {
        den.set_use_layered(layered);
        let mut rng = Pcg32::new(21, 0);
        sampler
            .sample(
                &mut den,
                &sched,
                &norm,
                &cond,
                &GuidanceConfig::dip(),
                &mut reward,
                Noise::Seeded(&mut rng),
            )
            .expect("samples");
        out.push(sampler.result().to_vec());
    }
    assert!(out[0].iter().all(|x| x.is_finite()));
    let e = rel(&out[0], &out[1]);
    eprintln!("guided run, layered vs whole graphs: rel err {e:.2e}");
    assert!(e < 1e-3, "rel err {e}");
}

#[test]
fn pieces_that_do_not_fit_together_are_refused_naming_the_file() {
    let Some(dir) = models() else { return };
    let d = std::env::temp_dir().join(format!("dip_infer_layered_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    for e in std::fs::read_dir(&dir).expect("models dir") {
        let e = e.expect("entry");
        std::fs::copy(e.path(), d.join(e.file_name())).expect("copy");
    }
    // base0's backward pointed at ctrl0's (which takes two cotangents, not one).
    let mp = d.join("manifest.json");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&mp).expect("manifest")).expect("json");
    m["graphs"]["base0-bwd_b1"]["file"] = "student_ctrl0-bwd_b1.onnx".into();
    std::fs::write(&mp, m.to_string()).expect("write");
    let pkg = ModelPackage::open(&d).expect("manifest still verifies");
    match TractDenoiser::load_package(&pkg, 1) {
        Err(InferError::Interface { path, msg }) => {
            assert_eq!(path, d.join("student_ctrl0-bwd_b1.onnx"), "{msg}");
            assert!(msg.contains("cotangents"), "{msg}");
        }
        other => panic!("expected an interface error, got {other:?}"),
    }
    // Without one piece the package has no layered form and loads on the whole graphs.
    m["graphs"]
        .as_object_mut()
        .expect("graphs")
        .remove("base0-bwd_b1");
    std::fs::write(&mp, m.to_string()).expect("write");
    let pkg = ModelPackage::open(&d).expect("manifest verifies");
    assert!(!pkg.has_pieces(1));
    let den = TractDenoiser::load_package(&pkg, 1).expect("loads on the whole graphs");
    assert!(!den.has_layered() && den.has_split());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn model_spec_finds_the_layer_pieces_by_file_name_and_only_when_all_are_there() {
    let Some(dir) = models() else { return };
    let spec = dip_runtime::demo::ModelSpec {
        dir: dir.clone(),
        ..Default::default()
    };
    assert_eq!(spec.piece_layers(), Some(4));
    // A folder with one piece file missing has no layered form.
    let d = std::env::temp_dir().join(format!("dip_infer_layered_spec_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    for e in std::fs::read_dir(&dir).expect("models dir") {
        let name = e.expect("entry").file_name();
        let n = name.to_string_lossy();
        if n.contains("-") && !n.starts_with("student_ctrl2-bwd") {
            std::fs::write(d.join(&name), b"").expect("touch");
        }
    }
    let partial = dip_runtime::demo::ModelSpec {
        dir: d.clone(),
        ..Default::default()
    };
    assert_eq!(partial.piece_layers(), None);
    std::fs::write(d.join("student_ctrl2-bwd_b1.onnx"), b"").expect("touch");
    assert_eq!(partial.piece_layers(), Some(4));
    let _ = std::fs::remove_dir_all(&d);
}
