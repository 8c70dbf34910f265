//! One DIP-guided 160-frame chunk, batch 1, through tract: the issue-5 latency target
//! (<= 250 ms on the 2-core CPU), split per stage, with what tract allocates per call.
//!
//! Model (first found): `DIP_BENCH_MODEL` (a package folder with `manifest.json`, or a raw
//! export with `<DIP_BENCH_NAME>_{fwd,vjp}_b1.onnx` and `<DIP_BENCH_NAME>_schedule.json`,
//! name default `student`); `<repo>/models` when it holds a package; else the TINY golden
//! package (`training/golden/packaged`, d 64: pipeline overhead only).
//!
//! Chunk: the model's schedule (8 steps for the student), `GuidanceConfig::dip()` (K = 2), the
//! six DIP rewards (`SceneReward`: locomotion, reach goal (2, 0.5) m, no history) on
//! a box room. Stages (median over `DIP_BENCH_RUNS` chunks, default 10, after 2 warm-ups):
//! denoise (the steps' forward calls), guidance forward, VJP, rewards (the six terms with
//! their FK and its VJP; the FK share is timed separately on the same poses), other (wall
//! minus all of those: posterior, noise, normalisation, clipping, copies). Also: median per
//! forward and per forward+VJP call, the allocations tract makes per call (counting global
//! allocator), and a determinism check (same seed -> same bits). With `DIP_BENCH_ORT_JSON`
//! (written by `scripts/bench_ort.py`) it adds the onnxruntime per-call times, the sgemm peak
//! and the FLOP floor. With `DIP_BENCH_OUT` it writes `sampler.json`, `sampler.md` and
//! `sampler.png` there. Guards: the chunk latency and the sampler's own overhead.

use std::alloc::{GlobalAlloc, Layout, System};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use dip::body::BodyModel;
use dip::diffusion::denoiser::{Denoiser, DenoiserInput, DenoiserShape};
use dip::diffusion::guidance::GuidanceConfig;
use dip::diffusion::reward_adapter::SceneReward;
use dip::diffusion::rng::Pcg32;
use dip::diffusion::sampler::{Conditioning, Noise, SampleStats, Sampler};
use dip::diffusion::schedule::{Normalizer, Schedule, load_schedule_json};
use dip::reward::field::BoxRoomField;
use dip::reward::{Action, Goal, RewardPhases, RewardScratch, RewardTask, Rewards};
use dip_runtime::infer::TractDenoiser;
use dip_runtime::infer::package::ModelPackage;
use dip_runtime::plot::{Series, bar_chart};
use glam::{Vec2, Vec3};
use serde_json::{Value, json};

#[derive(Debug)]
struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(l.size() as u64, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(l.size() as u64, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(n as u64, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// (allocations, bytes) made while running `f`.
fn counted<R>(f: impl FnOnce() -> R) -> (R, u64, u64) {
    let (a0, b0) = (ALLOCS.load(Ordering::SeqCst), BYTES.load(Ordering::SeqCst));
    let r = f();
    let (a1, b1) = (ALLOCS.load(Ordering::SeqCst), BYTES.load(Ordering::SeqCst));
    (r, a1 - a0, b1 - b0)
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn env_path(k: &str) -> Option<PathBuf> {
    std::env::var_os(k)
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
}

/// The model to bench: (label, denoiser, schedule, normaliser).
fn load_model() -> (String, TractDenoiser, Schedule, Normalizer) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let name = std::env::var("DIP_BENCH_NAME").unwrap_or_else(|_| "student".into());
    let dir = env_path("DIP_BENCH_MODEL")
        .or_else(|| {
            let m = root.join("models");
            m.join("manifest.json").is_file().then_some(m)
        })
        .unwrap_or_else(|| root.join("training/golden/packaged"));
    if dir.join("manifest.json").is_file() {
        let pkg = ModelPackage::open(&dir).unwrap_or_else(|e| panic!("{e}"));
        let den = TractDenoiser::load_package(&pkg, 1).unwrap_or_else(|e| panic!("{e}"));
        let sp = pkg
            .schedule
            .clone()
            .unwrap_or_else(|| panic!("{}: package has no schedule", dir.display()));
        let (s, n) = load_schedule_json(&sp).unwrap_or_else(|e| panic!("{e}"));
        let label = format!(
            "package {} ({}, {:.1} MB) at {}",
            pkg.name,
            pkg.weights_dtype,
            pkg.bytes as f64 / 1e6,
            dir.display()
        );
        return (label, den, s, n);
    }
    let den = TractDenoiser::load(
        &dir.join(format!("{name}_fwd_b1.onnx")),
        &dir.join(format!("{name}_vjp_b1.onnx")),
        DenoiserShape::dip(1),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let (s, n) = load_schedule_json(&dir.join(format!("{name}_schedule.json")))
        .unwrap_or_else(|e| panic!("{e}"));
    (format!("export {name} at {}", dir.display()), den, s, n)
}

#[derive(Debug, Default)]
struct Runs {
    wall: Vec<f64>,
    denoise: Vec<f64>,
    gfwd: Vec<f64>,
    vjp: Vec<f64>,
    reward: Vec<f64>,
    other: Vec<f64>,
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument is ignored.
    let runs: usize = std::env::var("DIP_BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10);
    let t_load = Instant::now();
    let (label, mut den, sched, norm) = load_model();
    let load_ms = ms(t_load.elapsed());
    let s = den.shape();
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
            target: Vec2::new(2.0, 0.5),
            speed: 1.0,
        },
    };
    let mut reward = SceneReward::new(&rewards, task, &room, s.frames);
    let cond = Conditioning::new(&s, 0);
    let cfg = GuidanceConfig::dip();
    let mut sampler = Sampler::new(s);

    let mut chunk_cfg =
        |seed: u64, sampler: &mut Sampler, den: &mut TractDenoiser, cfg: &GuidanceConfig| {
            let mut rng = Pcg32::new(seed, 0);
            let t0 = Instant::now();
            let st = sampler
                .sample(
                    den,
                    &sched,
                    &norm,
                    &cond,
                    cfg,
                    &mut reward,
                    Noise::Seeded(&mut rng),
                )
                .expect("samples");
            (st, t0.elapsed())
        };
    let mut chunk = |seed: u64, sampler: &mut Sampler, den: &mut TractDenoiser| {
        chunk_cfg(seed, sampler, den, &cfg)
    };
    for i in 0..2 {
        chunk(100 + i, &mut sampler, &mut den);
    }
    let mut r = Runs::default();
    let mut last = SampleStats::default();
    for i in 0..runs {
        let (st, wall) = chunk(1 + i as u64, &mut sampler, &mut den);
        let g = &st.guide;
        let parts = st.denoise_time + g.forward_time + g.vjp_time + g.reward_time;
        r.wall.push(ms(wall));
        r.denoise.push(ms(st.denoise_time));
        r.gfwd.push(ms(g.forward_time));
        r.vjp.push(ms(g.vjp_time));
        r.reward.push(ms(g.reward_time));
        r.other.push(ms(wall.saturating_sub(parts)));
        last = st;
    }
    // Determinism: the same seed twice gives the same bits.
    chunk(7, &mut sampler, &mut den);
    let a = sampler.result().to_vec();
    chunk(7, &mut sampler, &mut den);
    let deterministic = a == sampler.result();

    // Same run, for comparison: the chunk on the whole graphs on one thread (no layer
    // pieces), and also without the VJP split (forward+VJP graph for every guidance
    // iteration), and with K = 1 guidance iteration per step.
    let split = den.has_split();
    let layered = den.has_layered();
    let mut wall_of = |den: &mut TractDenoiser, sampler: &mut Sampler, cfg: &GuidanceConfig| {
        let mut w: Vec<f64> = (0..runs.max(3))
            .map(|i| ms(chunk_cfg(1 + i as u64, sampler, den, cfg).1))
            .collect();
        median(&mut w)
    };
    den.set_use_layered(false);
    let wall_whole = if layered {
        wall_of(&mut den, &mut sampler, &cfg)
    } else {
        f64::NAN
    };
    let wall_nosplit = if split {
        den.set_use_split(false);
        let w = wall_of(&mut den, &mut sampler, &cfg);
        den.set_use_split(true);
        w
    } else {
        f64::NAN
    };
    den.set_use_layered(true);
    let k1 = GuidanceConfig {
        iterations: 1,
        ..cfg
    };
    let wall_k1 = wall_of(&mut den, &mut sampler, &k1);
    let mut chunk = |seed: u64, sampler: &mut Sampler, den: &mut TractDenoiser| {
        chunk_cfg(seed, sampler, den, &cfg)
    };

    // The FK share of a reward call (the joints, the skinned points, the VJP), by the
    // reward's own phase clock on the last chunk's poses.
    let mut poses = vec![0.0f32; s.frames * s.pose_dim];
    sampler.result_poses(&norm, 0, &mut poses);
    let mut scratch = RewardScratch::new(&rewards, s.frames);
    let mut d_pose = vec![0.0f32; poses.len()];
    let mut fk_ms = Vec::new();
    for _ in 0..30 {
        let mut ph = RewardPhases::default();
        rewards.evaluate_profiled(
            &poses,
            &task,
            &room,
            &mut scratch,
            Some(&mut d_pose),
            &mut ph,
        );
        fk_ms.push(ms(ph.fk + ph.vjp));
    }
    let fk_call = median(&mut fk_ms);

    // Per-call tract times and allocations.
    let n = s.motion_len();
    let mut rng = Pcg32::new(3, 0);
    let mut x = vec![0.0f32; n];
    rng.fill_normal(&mut x);
    let mut v = vec![0.0f32; n];
    rng.fill_normal(&mut v);
    let (t, act) = (vec![500i32; s.batch], vec![0i32; s.batch]);
    let inp = DenoiserInput {
        x_t: &x,
        t: &t,
        action: &act,
        hint: &cond.hint,
        mask: &cond.mask,
    };
    let (mut o1, mut o2) = (vec![0.0f32; n], vec![0.0f32; n]);
    // One call of each kind, 20 times: (forward, forward+VJP, fwdres, bwd) medians and the
    // samples, on the whole graphs (one thread, what onnxruntime is compared with) or the
    // layer pieces (two threads).
    let per_call = |den: &mut TractDenoiser, o1: &mut [f32], o2: &mut [f32]| {
        let (mut tf, mut tv, mut tk, mut tb) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for _ in 0..20 {
            let t0 = Instant::now();
            den.x0(&inp, o1).expect("x0");
            tf.push(ms(t0.elapsed()));
            let t0 = Instant::now();
            den.x0_vjp(&inp, &v, o1, o2).expect("vjp");
            tv.push(ms(t0.elapsed()));
            // The split pair at the same input: x0_keep (fwdres) then vjp_last (bwd only).
            if den.has_split() || den.has_layered() {
                let t0 = Instant::now();
                den.x0_keep(&inp, o1).expect("x0_keep");
                tk.push(ms(t0.elapsed()));
                let t0 = Instant::now();
                den.vjp_last(&inp, &v, o1, o2).expect("vjp_last");
                tb.push(ms(t0.elapsed()));
            }
        }
        (tf, tv, tk, tb)
    };
    den.set_use_layered(false);
    let (mut tf, mut tv, mut tk, mut tb) = per_call(&mut den, &mut o1, &mut o2);
    let (_, fa, fb) = counted(|| den.x0(&inp, &mut o1).expect("x0"));
    let (_, va, vb) = counted(|| den.x0_vjp(&inp, &v, &mut o1, &mut o2).expect("vjp"));
    den.set_use_layered(true);
    let (mut lf, _, mut lk, mut lb) = if layered {
        per_call(&mut den, &mut o1, &mut o2)
    } else {
        Default::default()
    };
    let (l_fwd, l_keep, l_bwd) = (median(&mut lf), median(&mut lk), median(&mut lb));
    let (keep_call, bwd_call) = (median(&mut tk), median(&mut tb));
    let minf = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let (fwd_min, vjp_min) = (minf(&tf), minf(&tv));
    let (fwd_call, vjp_call) = (median(&mut tf), median(&mut tv));
    let (_, ca, cb) = counted(|| chunk(9, &mut sampler, &mut den));

    let calls = |c: usize| c as f64;
    let (nd, ngf, nv, nr) = (
        calls(last.denoise_calls),
        calls(last.guide.forward_calls),
        calls(last.guide.vjp_calls),
        calls(last.guide.reward_calls),
    );
    let med = |v: &Vec<f64>| median(&mut v.clone());
    let wall = med(&r.wall);
    let reward_ms = med(&r.reward);
    let fk_est = fk_call * nr;
    let rows = [
        ("denoise", med(&r.denoise), format!("{nd} forward calls")),
        (
            "guidance fwd",
            med(&r.gfwd),
            if split {
                format!("{ngf} fwdres calls (forward that keeps the VJP residuals)")
            } else {
                format!("{ngf} forward calls")
            },
        ),
        (
            "VJP",
            med(&r.vjp),
            if split {
                format!("{nv} bwd calls (backward from the kept residuals)")
            } else {
                format!("{nv} forward+VJP calls")
            },
        ),
        (
            "rewards",
            reward_ms - fk_est,
            format!("{nr} calls: six terms, SDF, normalisation of v (FK excluded)"),
        ),
        (
            "FK",
            fk_est,
            format!("{nr} x {fk_call:.3} ms: joints, the points the terms read, VJP (phase clock)"),
        ),
        (
            "other",
            med(&r.other),
            "posterior, noise, inpainting, copies".to_string(),
        ),
    ];
    let mut md = String::new();
    let _ = writeln!(md, "model: {label} (load + optimize {load_ms:.0} ms)");
    let _ = writeln!(
        md,
        "chunk: {} steps, K = {}, batch 1, {} frames; median of {runs} chunks; deterministic: {deterministic}",
        sched.steps().len(),
        cfg.iterations,
        s.frames
    );
    let _ = writeln!(md);
    let _ = writeln!(md, "| stage | ms per chunk | share | what |");
    let _ = writeln!(md, "|---|---|---|---|");
    for (k, v, w) in &rows {
        let _ = writeln!(md, "| {k} | {v:.1} | {:.0}% | {w} |", 100.0 * v / wall);
    }
    let _ = writeln!(
        md,
        "| **total (wall)** | **{wall:.1}** | | target <= 250 ms |"
    );
    let _ = writeln!(md);
    let _ = writeln!(
        md,
        "per call on the whole graphs, one thread (median / min of 20): forward {fwd_call:.2} / {fwd_min:.2} ms, forward+VJP \
         {vjp_call:.2} / {vjp_min:.2} ms; chunk wall min {:.1} ms",
        minf(&r.wall)
    );
    let split_wall = if layered { wall_whole } else { wall };
    if split {
        let _ = writeln!(
            md,
            "VJP split (same run): fwdres {keep_call:.2} ms + bwd {bwd_call:.2} ms per guidance \
             iteration vs forward + forward+VJP {:.2} ms (whole graphs); chunk wall {:.1} ms \
             with the split, {wall_nosplit:.1} ms without ({:.2}x)",
            fwd_call + vjp_call,
            split_wall,
            wall_nosplit / split_wall
        );
    }
    if layered {
        let _ = writeln!(
            md,
            "layer pieces on two threads (base and ControlNet branch at once; same run): \
             forward {l_fwd:.2} ms, fwdres {l_keep:.2} ms, bwd {l_bwd:.2} ms per call vs \
             {fwd_call:.2} / {keep_call:.2} / {bwd_call:.2} ms on the whole graphs (one \
             thread); chunk wall {wall:.1} ms layered vs {wall_whole:.1} ms whole graphs \
             ({:.2}x)",
            wall_whole / wall
        );
    }
    let _ = writeln!(
        md,
        "K = 1 guidance iteration per step (same run): chunk wall {wall_k1:.1} ms ({:.2} of K = {})",
        wall_k1 / wall,
        cfg.iterations
    );
    let _ = writeln!(
        md,
        "allocations (counting global allocator): forward call {fa} allocs / {:.2} MB, \
         forward+VJP call {va} / {:.2} MB, whole chunk {ca} / {:.1} MB",
        fb as f64 / 1e6,
        vb as f64 / 1e6,
        cb as f64 / 1e6
    );

    let mut out = json!({
        "model": label, "runs": runs, "deterministic": deterministic, "load_ms": load_ms,
        "calls": {"denoise": nd, "guide_forward": ngf, "vjp": nv, "reward": nr},
        "stages_ms": rows.iter().map(|(k, v, _)| (k.to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
        "wall_ms": wall, "wall_ms_all": r.wall, "fk_call_ms": fk_call,
        "tract_call_ms": {"forward": fwd_call, "vjp": vjp_call},
        "tract_call_min_ms": {"forward": fwd_min, "vjp": vjp_min},
        "allocs": {"forward": [fa, fb], "vjp": [va, vb], "chunk": [ca, cb]},
        "split": split, "wall_ms_no_split": wall_nosplit, "wall_ms_k1": wall_k1,
        "layered": layered, "wall_ms_whole_graphs": wall_whole,
        "layered_call_ms": {"forward": l_fwd, "fwdres": l_keep, "bwd": l_bwd},
        "split_call_ms": {"fwdres": keep_call, "bwd": bwd_call},
    });
    let mut series = vec![Series {
        label: "tract".into(),
        values: vec![fwd_call, vjp_call],
    }];
    if let Some(p) = env_path("DIP_BENCH_ORT_JSON") {
        let o: Value = serde_json::from_str(
            &std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display())),
        )
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let of = o["ort"]["forward"]["median_ms"]
            .as_f64()
            .unwrap_or(f64::NAN);
        let ov = o["ort"]["vjp"]["median_ms"].as_f64().unwrap_or(f64::NAN);
        let of_min = o["ort"]["forward"]["min_ms"].as_f64().unwrap_or(f64::NAN);
        let ov_min = o["ort"]["vjp"]["min_ms"].as_f64().unwrap_or(f64::NAN);
        let ff = o["flops"]["forward"].as_f64().unwrap_or(f64::NAN);
        let fv = o["flops"]["vjp"].as_f64().unwrap_or(f64::NAN);
        let g1 = o["sgemm"][0]["gflops"].as_f64().unwrap_or(f64::NAN);
        let gn = o["sgemm"][1]["gflops"].as_f64().unwrap_or(f64::NAN);
        let tn = o["sgemm"][1]["threads"].as_u64().unwrap_or(0);
        // With the split, each guidance iteration's VJP is only the backward half: the
        // forward+VJP graph's products minus one forward's.
        let chunk_flops = if split {
            (nd + ngf) * ff + nv * (fv - ff)
        } else {
            (nd + ngf) * ff + nv * fv
        };
        let floor1 = chunk_flops / g1 / 1e6;
        let floorn = chunk_flops / gn / 1e6;
        // The chunk's denoiser calls on one thread (whole graphs), from the per-call medians:
        // what onnxruntime (one thread) is compared with.
        let den_ms = if split {
            nd * fwd_call + ngf * keep_call + nv * bwd_call
        } else {
            (nd + ngf) * fwd_call + nv * vjp_call
        };
        let ort_chunk = match (
            o["ort"]["fwdres"]["median_ms"].as_f64(),
            o["ort"]["bwd"]["median_ms"].as_f64(),
        ) {
            (Some(ofr), Some(obw)) if split => nd * of + ngf * ofr + nv * obw,
            _ => (nd + ngf) * of + nv * ov,
        };
        let _ = writeln!(md);
        let _ = writeln!(
            md,
            "onnxruntime {} (1 thread, same graphs, same run): forward {of:.2} ms, forward+VJP \
             {ov:.2} ms; tract / onnxruntime = {:.2} (forward), {:.2} (forward+VJP); the \
             chunk's denoiser calls would take {ort_chunk:.1} ms in onnxruntime vs {den_ms:.1} \
             ms in tract, both one thread ({:.2}); min / min: {:.2} (forward), {:.2} (forward+VJP)",
            o["ort_version"].as_str().unwrap_or("?"),
            fwd_call / of,
            vjp_call / ov,
            den_ms / ort_chunk,
            fwd_min / of_min,
            vjp_min / ov_min
        );
        let _ = writeln!(
            md,
            "FLOP floor: {:.2} GFLOP per chunk ({:.1} MFLOP forward, {:.1} MFLOP forward+VJP, \
             matrix products); sgemm peak {g1:.1} GFLOP/s (1 thread), {gn:.1} GFLOP/s ({tn} \
             threads) -> floor {floor1:.1} ms (1 thread) / {floorn:.1} ms ({tn} threads); \
             denoiser calls (one thread) / floor(1 thread) = {:.2}, wall / floor(1 thread) = \
             {:.2}, wall / floor({tn} threads) = {:.2}",
            chunk_flops / 1e9,
            ff / 1e6,
            fv / 1e6,
            den_ms / floor1,
            wall / floor1,
            wall / floorn
        );
        let _ = writeln!(
            md,
            "host load average (1 min) when onnxruntime ran: {:.2}",
            o["host_load_1min"].as_f64().unwrap_or(f64::NAN)
        );
        series.push(Series {
            label: "onnxruntime".into(),
            values: vec![of, ov],
        });
        out["ort"] = o;
        out["floor_ms"] = json!({"one_thread": floor1, "all_threads": floorn});
        out["chunk_gflop"] = json!(chunk_flops / 1e9);
        out["ort_chunk_ms"] = json!(ort_chunk);
    }
    println!("{md}");
    if let Some(dir) = env_path("DIP_BENCH_OUT") {
        std::fs::create_dir_all(&dir).expect("out dir");
        std::fs::write(
            dir.join("sampler.json"),
            serde_json::to_string_pretty(&out).expect("json"),
        )
        .expect("write sampler.json");
        std::fs::write(dir.join("sampler.md"), &md).expect("write sampler.md");
        let cats: Vec<&str> = rows.iter().map(|(k, _, _)| *k).collect();
        let stage = bar_chart(
            "one guided chunk, batch 1: ms per stage",
            "ms",
            &cats,
            &[Series {
                label: "tract".into(),
                values: rows.iter().map(|(_, v, _)| *v).collect(),
            }],
        );
        stage
            .save_png(&dir.join("sampler_stages.png"))
            .expect("write png");
        let per = bar_chart(
            "ms per denoiser call, batch 1, 1 thread",
            "ms",
            &["forward", "forward+VJP"],
            &series,
        );
        per.save_png(&dir.join("sampler_calls.png"))
            .expect("write png");
        println!("wrote {}", dir.display());
    }
}
