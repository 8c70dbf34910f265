//! One DIP-guided 160-frame chunk (8-step schedule, 2 guidance iterations per step, batch 1)
//! through tract with the TINY random-weight golden model of `training/golden/` (d 64, 1
//! layer): this is the PIPELINE cost around the prior (sampler, guidance, FK, rewards, tract
//! call overhead), not the shipped model's cost. Guards the per-chunk overhead the sampler adds.
//! The reward is a pelvis xy goal plus a marker floor-penetration term through FK and its VJP
//! (a stand-in for the six rewards). Prints the time split per stage: denoise (forward calls
//! of the steps), guidance forward, VJP, FK (forward + VJP) and reward terms.

use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use dip::body::BodyModel;
use dip::body::fk::{FkGrad, FkState, ForwardKinematics};
use dip::body::skeleton::NUM_JOINTS;
use dip::diffusion::denoiser::DenoiserShape;
use dip::diffusion::guidance::{GuidanceConfig, RewardFn};
use dip::diffusion::rng::Pcg32;
use dip::diffusion::sampler::{Conditioning, Noise, SampleStats, Sampler};
use dip::diffusion::schedule::load_schedule_json;
use dip_runtime::infer::TractDenoiser;
use glam::Vec3;

struct BenchReward {
    fk: ForwardKinematics,
    state: FkState,
    grad: FkGrad,
    dj: Vec<Vec3>,
    markers: Vec<Vec3>,
    dm: Vec<Vec3>,
    fk_time: Duration,
    terms_time: Duration,
}

impl RewardFn for BenchReward {
    fn evaluate(&mut self, poses: &[f32], grad_out: &mut [f32]) -> f32 {
        let t0 = Instant::now();
        self.fk.forward(poses, &mut self.state);
        self.fk
            .skin_points(&self.state, &self.fk.markers, &mut self.markers);
        let t1 = Instant::now();
        let f = self.state.frames();
        let p = self.state.joints()[(f - 1) * NUM_JOINTS];
        let d = [p.x - 1.0, p.y - 1.0];
        self.dj.fill(Vec3::ZERO);
        self.dj[(f - 1) * NUM_JOINTS] = Vec3::new(-2.0 * d[0], -2.0 * d[1], 0.0);
        let mut r = -(d[0] * d[0] + d[1] * d[1]);
        for (m, g) in self.markers.iter().zip(self.dm.iter_mut()) {
            let pen = (-m.z).max(0.0);
            r -= 0.1 * pen * pen;
            *g = Vec3::new(0.0, 0.0, 0.2 * pen);
        }
        let t2 = Instant::now();
        self.fk
            .vjp(&self.state, &self.dj, &self.dm, &mut self.grad, grad_out);
        self.fk_time += (t1 - t0) + t2.elapsed();
        self.terms_time += t2 - t1;
        r
    }
}

fn bench(c: &mut Criterion) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../training/golden");
    let s = DenoiserShape::dip(1);
    let mut den = TractDenoiser::load(
        &dir.join("tiny_fwd_b1.onnx"),
        &dir.join("tiny_vjp_b1.onnx"),
        s,
    )
    .expect("tiny graphs load");
    let (sched, norm) = load_schedule_json(&dir.join("tiny_schedule.json")).expect("schedule");
    let body = BodyModel::embedded();
    let fk = ForwardKinematics::new(body);
    let nm = fk.markers.len();
    let mut reward = BenchReward {
        fk,
        state: FkState::with_capacity(160),
        grad: FkGrad::with_capacity(160),
        dj: vec![Vec3::ZERO; 160 * NUM_JOINTS],
        markers: vec![Vec3::ZERO; 160 * nm],
        dm: vec![Vec3::ZERO; 160 * nm],
        fk_time: Duration::ZERO,
        terms_time: Duration::ZERO,
    };
    let cond = Conditioning::new(&s, 0);
    let cfg = GuidanceConfig::dip();
    let mut sampler = Sampler::new(s);
    let mut rng = Pcg32::new(1, 0);
    let mut total = SampleStats::default();
    let mut runs = 0u32;
    let mut wall = Duration::ZERO;
    c.bench_function("dip_chunk_tiny_b1_8steps_k2", |b| {
        b.iter(|| {
            let t0 = Instant::now();
            let st = sampler
                .sample(
                    &mut den,
                    &sched,
                    &norm,
                    &cond,
                    &cfg,
                    &mut reward,
                    Noise::Seeded(&mut rng),
                )
                .expect("samples");
            wall += t0.elapsed();
            runs += 1;
            total.denoise_time += st.denoise_time;
            total.denoise_calls += st.denoise_calls;
            total.guide.forward_time += st.guide.forward_time;
            total.guide.vjp_time += st.guide.vjp_time;
            total.guide.reward_time += st.guide.reward_time;
            total.guide.forward_calls += st.guide.forward_calls;
            total.guide.vjp_calls += st.guide.vjp_calls;
            total.guide.reward_calls += st.guide.reward_calls;
        });
    });
    let per = |d: Duration| d.as_secs_f64() * 1e3 / f64::from(runs.max(1));
    let g = &total.guide;
    let fk = per(reward.fk_time);
    let terms = per(reward.terms_time);
    let other = per(wall)
        - per(total.denoise_time)
        - per(g.forward_time)
        - per(g.vjp_time)
        - per(g.reward_time);
    println!("per chunk over {runs} runs (tiny model, batch 1), ms:");
    println!("  total {:.3}", per(wall));
    println!(
        "  denoise   {:.3}  ({} calls/chunk)",
        per(total.denoise_time),
        total.denoise_calls / runs.max(1) as usize
    );
    println!(
        "  guide fwd {:.3}  ({} calls/chunk)",
        per(g.forward_time),
        g.forward_calls / runs.max(1) as usize
    );
    println!(
        "  VJP       {:.3}  ({} calls/chunk)",
        per(g.vjp_time),
        g.vjp_calls / runs.max(1) as usize
    );
    println!(
        "  FK        {fk:.3}  (forward + skin + VJP, {} reward calls/chunk)",
        g.reward_calls / runs.max(1) as usize
    );
    println!("  rewards   {terms:.3}");
    println!("  sampler/other {other:.3}  (posterior, noise, normalisation, clipping)");
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(Duration::from_secs(8));
    targets = bench
}
criterion_main!(benches);
