//! The Rust sampler through tract against the golden whole-sampling run of `training/golden/`
//! (tiny RANDOM-weight model, 8-step schedule, noise tensors saved; see
//! `training/dip_train/golden.py`), plus determinism and guidance on the same graphs.
//!
//! Tolerance: tract matches JAX per call to ~1e-6 relative (infer_golden.rs checks 1e-4);
//! over 8 chained steps the error of each step's x0_hat is carried by `coef_xt` (< 0.6) and
//! re-enters the network, so the whole run is checked at 1e-4 of the largest magnitude, every
//! intermediate x_t included.

use std::path::{Path, PathBuf};

use dip::body::BodyModel;
use dip::body::fk::{FkGrad, FkState, ForwardKinematics};
use dip::body::skeleton::NUM_JOINTS;
use dip::diffusion::denoiser::DenoiserShape;
use dip::diffusion::guidance::{GuidanceConfig, NoReward, RewardFn};
use dip::diffusion::rng::Pcg32;
use dip::diffusion::sampler::{Conditioning, Noise, Sampler};
use dip::diffusion::schedule::{Normalizer, Schedule, load_schedule_json};
use dip_runtime::infer::TractDenoiser;
use glam::Vec3;
use serde_json::Value;

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../training/golden")
}

fn f32s(m: &Value, name: &str) -> Vec<f32> {
    let t = &m["tensors"][name];
    assert_eq!(t["dtype"], "f32", "{name}");
    let file = t["file"].as_str().expect("tensor file");
    let bytes = std::fs::read(golden_dir().join(file)).expect("golden tensor");
    let n: u64 = t["shape"]
        .as_array()
        .expect("shape")
        .iter()
        .map(|v| v.as_u64().expect("dim"))
        .product();
    assert_eq!(bytes.len() as u64, 4 * n, "{file} size");
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn manifest() -> Value {
    let s = std::fs::read_to_string(golden_dir().join("manifest.json")).expect("manifest");
    serde_json::from_str(&s).expect("manifest parses")
}

fn tiny(batch: usize) -> TractDenoiser {
    let d = golden_dir();
    TractDenoiser::load(
        &d.join(format!("tiny_fwd_b{batch}.onnx")),
        &d.join(format!("tiny_vjp_b{batch}.onnx")),
        DenoiserShape::dip(batch),
    )
    .expect("tiny graphs load")
}

fn schedule() -> (Schedule, Normalizer) {
    load_schedule_json(&golden_dir().join("tiny_schedule.json")).expect("schedule loads")
}

fn rel_err(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    let num = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    let den = b.iter().map(|y| y.abs()).fold(0.0f32, f32::max);
    assert!(den > 0.0, "reference is all zero");
    num / den
}

#[test]
fn unguided_sampling_through_tract_matches_the_golden_run() {
    let m = manifest();
    let (sched, norm) = schedule();
    let (init, noise, want) = (
        f32s(&m, "sample_x_init"),
        f32s(&m, "sample_noise"),
        f32s(&m, "sample_x0"),
    );
    let traj = f32s(&m, "sample_traj");
    let s = DenoiserShape::dip(1);
    let n = s.motion_len();
    let action = m["sample_action"].as_i64().expect("sample_action") as i32;
    let cond = Conditioning::new(&s, action);
    let mut den = tiny(1);
    let mut sampler = Sampler::new(s);
    // Whole run, and each prefix (K' steps end at golden x_t) to locate a divergence.
    sampler
        .sample(
            &mut den,
            &sched,
            &norm,
            &cond,
            &GuidanceConfig::none(),
            &mut NoReward,
            Noise::Replay {
                init: &init,
                steps: &noise,
            },
        )
        .expect("samples");
    let e = rel_err(sampler.result(), &want);
    assert!(e < 1e-4, "final x0 rel err {e}");
    // One-step runs from each golden x_t with a 1-step "schedule" are not expressible (the
    // schedule validator requires t_prev = -1 last), so check trajectory consistency: each golden
    // x_{k+1} = c0 D(x_k) + ct x_k + sd z_k with D through tract.
    use dip::diffusion::denoiser::{Denoiser, DenoiserInput};
    let (h, mk) = (vec![0.0; s.hint_len()], vec![0.0; s.mask_len()]);
    let mut x0 = vec![0.0; n];
    for (k, st) in sched
        .steps()
        .iter()
        .enumerate()
        .take(sched.steps().len() - 1)
    {
        let xk = &traj[k * n..(k + 1) * n];
        den.x0(
            &DenoiserInput {
                x_t: xk,
                t: &[st.t],
                action: &[action],
                hint: &h,
                mask: &mk,
            },
            &mut x0,
        )
        .expect("fwd");
        let (c0, ct, sd) = (
            st.coef_x0 as f32,
            st.coef_xt as f32,
            st.variance.sqrt() as f32,
        );
        let next: Vec<f32> = (0..n)
            .map(|i| c0 * x0[i] + ct * xk[i] + sd * noise[k * n + i])
            .collect();
        let e = rel_err(&next, &traj[(k + 1) * n..(k + 2) * n]);
        assert!(e < 1e-4, "step {k} (t={}): rel err {e}", st.t);
    }
}

#[test]
fn same_seed_gives_the_same_motion_bit_for_bit_through_tract() {
    let (sched, norm) = schedule();
    let s = DenoiserShape::dip(1);
    let cond = Conditioning::new(&s, 0);
    let mut den = tiny(1);
    let mut sampler = Sampler::new(s);
    let mut run = |seed: u64| {
        let mut goal = PelvisGoal::new([0.5, 0.5]);
        sampler
            .sample(
                &mut den,
                &sched,
                &norm,
                &cond,
                &GuidanceConfig::dip(),
                &mut goal,
                Noise::Seeded(&mut Pcg32::new(seed, 0)),
            )
            .expect("samples");
        sampler.result().to_vec()
    };
    let (a, b, c) = (run(3), run(3), run(4));
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert!(a != c);
}

/// R = -|pelvis_xy(last frame) - goal|^2 through FK and its VJP.
struct PelvisGoal {
    fk: ForwardKinematics,
    state: FkState,
    grad: FkGrad,
    dj: Vec<Vec3>,
    dm: Vec<Vec3>,
    goal: [f32; 2],
}

impl PelvisGoal {
    fn new(goal: [f32; 2]) -> Self {
        Self {
            fk: ForwardKinematics::new(BodyModel::embedded()),
            state: FkState::with_capacity(160),
            grad: FkGrad::with_capacity(160),
            dj: vec![Vec3::ZERO; 160 * NUM_JOINTS],
            dm: vec![Vec3::ZERO; 160 * 67],
            goal,
        }
    }
}

impl RewardFn for PelvisGoal {
    fn evaluate(&mut self, poses: &[f32], grad_out: &mut [f32]) -> f32 {
        self.fk.forward(poses, &mut self.state);
        let f = self.state.frames();
        let p = self.state.joints()[(f - 1) * NUM_JOINTS];
        let d = [p.x - self.goal[0], p.y - self.goal[1]];
        self.dj.fill(Vec3::ZERO);
        self.dj[(f - 1) * NUM_JOINTS] = Vec3::new(-2.0 * d[0], -2.0 * d[1], 0.0);
        self.fk
            .vjp(&self.state, &self.dj, &self.dm, &mut self.grad, grad_out);
        -(d[0] * d[0] + d[1] * d[1])
    }
}

fn goal_distance(cfg: GuidanceConfig, goal: [f32; 2], seed: u64) -> (f32, Vec<f32>) {
    let (sched, norm) = schedule();
    let s = DenoiserShape::dip(1);
    let mut den = tiny(1);
    let mut sampler = Sampler::new(s);
    let mut r = PelvisGoal::new(goal);
    sampler
        .sample(
            &mut den,
            &sched,
            &norm,
            &Conditioning::new(&s, 0),
            &cfg,
            &mut r,
            Noise::Seeded(&mut Pcg32::new(seed, 0)),
        )
        .expect("samples");
    let mut poses = vec![0.0; s.motion_len()];
    sampler.result_poses(&norm, 0, &mut poses);
    let mut g = vec![0.0; s.motion_len()];
    (
        (-r.evaluate(&poses, &mut g)).sqrt(),
        sampler.result().to_vec(),
    )
}

/// Failed (dip 0.8227 m vs none 0.8133 m) while the guidance step was the original's per-step
/// rule with scale 1: 16 iterations moved mu ~3% as far as the original's 9,900. With the
/// step-mass match (`GuidanceConfig::match_mass`) dip reaches ~0.45 m against 0.8 m.
#[test]
fn dip_and_mu_direct_guidance_reduce_the_pelvis_goal_distance_of_the_tiny_model() {
    let goal = [1.0, 1.0];
    for seed in [1u64, 2] {
        let (none, _) = goal_distance(GuidanceConfig::none(), goal, seed);
        let (dip, _) = goal_distance(GuidanceConfig::dip(), goal, seed);
        let (mud, _) = goal_distance(GuidanceConfig::mu_direct(), goal, seed);
        eprintln!(
            "seed {seed}: goal distance none {none:.4} m, dip {dip:.4} m, mu-direct {mud:.4} m"
        );
        assert!(dip < none, "seed {seed}: dip {dip} vs none {none}");
        assert!(mud < none, "seed {seed}: mu-direct {mud} vs none {none}");
    }
}

#[test]
fn a_goal_one_kilometre_away_gives_finite_motion() {
    for cfg in [GuidanceConfig::dip(), GuidanceConfig::mu_direct()] {
        let (d, x) = goal_distance(cfg, [1000.0, -1000.0], 7);
        assert!(d.is_finite() && x.iter().all(|v| v.is_finite()), "{cfg:?}");
    }
}
