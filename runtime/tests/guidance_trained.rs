//! DIP guidance on the shipped (trained) student: guidance raises the reward it optimises.
//!
//! Fixed scene (a box room), locomotion towards a goal 1.6 m away that the unguided prior
//! does not aim for; the same seeds with no guidance, DIP (gradient through the denoiser)
//! and the mu-direct baseline. The reward is the six-term DIP reward of `SceneReward`
//! evaluated on each run's final poses. Skips (with a message) when `models/` holds no
//! package, so a checkout without the model still passes.

use std::path::Path;

use dip::body::BodyModel;
use dip::diffusion::denoiser::Denoiser;
use dip::diffusion::guidance::{GuidanceConfig, RewardFn};
use dip::diffusion::reward_adapter::SceneReward;
use dip::diffusion::rng::Pcg32;
use dip::diffusion::sampler::{Conditioning, Noise, Sampler};
use dip::diffusion::schedule::load_schedule_json;
use dip::reward::field::BoxRoomField;
use dip::reward::{Action, Goal, RewardTask, Rewards};
use dip_runtime::infer::TractDenoiser;
use dip_runtime::infer::package::ModelPackage;
use glam::{Vec2, Vec3};

#[path = "common/inputs.rs"]
mod inputs;
use inputs::{Inputs, rel};

#[test]
fn dip_and_mu_direct_guidance_raise_the_scene_reward_of_the_trained_student() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    if !dir.join("manifest.json").exists() {
        eprintln!("skipped: no model package in {}", dir.display());
        return;
    }
    let pkg = ModelPackage::open(&dir).expect("models/ opens");
    let mut den = TractDenoiser::load_package(&pkg, 1).expect("student loads");
    let (sched, norm) =
        load_schedule_json(&dir.join("student_schedule.json")).expect("schedule loads");
    let s = pkg.shape(1);
    let body = BodyModel::embedded();
    let rewards = Rewards::for_action(body, Action::Locomotion).expect("rewards");
    let room = BoxRoomField {
        min: Vec3::new(-4.0, -4.0, 0.0),
        max: Vec3::new(4.0, 4.0, 2.8),
    };
    let task = RewardTask {
        action: Action::Locomotion,
        history: &[],
        goal: Goal::Reach {
            target: Vec2::new(-1.5, 0.6),
            speed: 1.0,
        },
    };
    let mut reward = SceneReward::new(&rewards, task, &room, s.frames);
    let cond = Conditioning::new(&s, 0);
    let mut sampler = Sampler::new(s);
    let mut poses = vec![0.0f32; s.motion_len()];
    let mut grad = vec![0.0f32; s.motion_len()];
    let mut run = |cfg: GuidanceConfig, seed: u64, reward: &mut SceneReward<'_, BoxRoomField>| {
        sampler
            .sample(
                &mut den,
                &sched,
                &norm,
                &cond,
                &cfg,
                reward,
                Noise::Seeded(&mut Pcg32::new(seed, 0)),
            )
            .expect("samples");
        sampler.result_poses(&norm, 0, &mut poses);
        assert!(poses.iter().all(|v| v.is_finite()), "{cfg:?} seed {seed}");
        let r = reward.evaluate(&poses, &mut grad);
        (r, reward.last().goal)
    };
    let seeds = [1u64, 2, 3];
    let (mut none, mut dip, mut mud) = ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0));
    for seed in seeds {
        let a = run(GuidanceConfig::none(), seed, &mut reward);
        let b = run(GuidanceConfig::dip(), seed, &mut reward);
        let c = run(GuidanceConfig::mu_direct(), seed, &mut reward);
        let k1 = GuidanceConfig {
            iterations: 1,
            ..GuidanceConfig::dip()
        };
        let d = run(k1, seed, &mut reward);
        eprintln!(
            "seed {seed}: reward none {:.4} dip {:.4} mu-direct {:.4} dip-K1 {:.4}; goal loss none {:.3} dip {:.3} mu-direct {:.3} dip-K1 {:.3}",
            a.0, b.0, c.0, d.0, a.1, b.1, c.1, d.1
        );
        for (acc, v) in [(&mut none, a), (&mut dip, b), (&mut mud, c)] {
            acc.0 += v.0 / seeds.len() as f32;
            acc.1 += v.1 / seeds.len() as f32;
        }
    }
    eprintln!(
        "mean reward none {:.4} dip {:.4} mu-direct {:.4}; goal loss none {:.3} dip {:.3} mu-direct {:.3}",
        none.0, dip.0, mud.0, none.1, dip.1, mud.1
    );
    assert!(
        dip.0 > none.0,
        "DIP mean reward {} vs none {}",
        dip.0,
        none.0
    );
    assert!(
        mud.0 > none.0,
        "mu-direct mean reward {} vs none {}",
        mud.0,
        none.0
    );
    // Measured 2026-12-13: goal loss none 1.55, dip 0.35, mu-direct 1.28 (mean of 3 seeds).
    assert!(
        dip.1 < 0.6 * none.1,
        "DIP mean goal loss {} vs none {}",
        dip.1,
        none.1
    );
    // The paper's ablation: the gradient through the denoiser beats moving mu directly.
    assert!(
        dip.0 > mud.0,
        "DIP mean reward {} vs mu-direct {}",
        dip.0,
        mud.0
    );
}

/// The VJP split (fwdres + bwd from kept residuals) gives the forward+VJP graph's x0 and
/// `J^T v`; `vjp_last` at another input than the kept one falls back to the full graph.
#[test]
fn vjp_split_matches_the_forward_vjp_graph_and_falls_back_on_another_input() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    if !dir.join("manifest.json").exists() {
        eprintln!("skipped: no model package in {}", dir.display());
        return;
    }
    let pkg = ModelPackage::open(&dir).expect("models/ opens");
    let mut den = TractDenoiser::load_package(&pkg, 1).expect("student loads");
    assert!(den.has_split(), "the shipped package has the VJP split");
    // The split on the whole graphs (the layer pieces have their own test, infer_layered.rs).
    den.set_use_layered(false);
    let s = pkg.shape(1);
    let n = s.motion_len();
    let ins = Inputs::new(&s, 11, 7, 437, 1);
    let (input, input2, v) = (ins.input(false), ins.input(true), &ins.v);
    let (mut y_ref, mut g_ref) = (vec![0.0f32; n], vec![0.0f32; n]);
    let (mut y, mut g, mut scratch) = (vec![0.0f32; n], vec![0.0f32; n], vec![0.0f32; n]);
    den.x0_vjp(&input, v, &mut y_ref, &mut g_ref).expect("vjp");
    den.x0_keep(&input, &mut y).expect("x0_keep");
    den.vjp_last(&input, v, &mut scratch, &mut g)
        .expect("vjp_last");
    assert!(rel(&y, &y_ref) < 1e-5, "x0 rel err {}", rel(&y, &y_ref));
    assert!(rel(&g, &g_ref) < 1e-4, "J^T v rel err {}", rel(&g, &g_ref));
    // Kept residuals belong to `input`; at `input2` vjp_last must not use them.
    den.x0_vjp(&input2, v, &mut y_ref, &mut g_ref)
        .expect("vjp at input2");
    den.vjp_last(&input2, v, &mut scratch, &mut g)
        .expect("vjp_last at input2");
    assert!(
        rel(&g, &g_ref) < 1e-5,
        "fallback rel err {}",
        rel(&g, &g_ref)
    );
}
