//! Scene SDF bake on the CPU path, HoloLens office scan (247 blocks, 117,531 triangles).
//!
//! - `full_bake_5cm`: one full CPU bake of the whole scan at 5 cm, tau 0.3 m (its number is
//!   the time from a loaded scene to a complete grid; guards the BVH closest-point cost).
//! - `block_update_rebake_5cm`: apply one block update (block 120 moved 1 cm up) and re-bake
//!   only the nodes it can affect; the target for the faster path is <= 10 ms. Uses
//!   all cores (`SdfGrid::rebake`); `_1thread` is the same on one thread, `_before` the
//!   pre-optimisation loop (`SdfGrid::rebake_reference`: box need test, every node of each
//!   triangle's grown box), all on the same change in the same run.
//! - `block_update_rebake_5cm_move20cm`: extra row, moves of 20 cm (past the optimistic
//!   per-node bound, so part of the nodes are scanned twice).
//! - `block_update_apply_only` / `block_rebake_only`: the two halves of the first row.
//! - `block_bvh_and_records`: validating + building records/BVH for that block alone.
//! - `scene_build_all_blocks`: validating + building all 247 blocks and the top level (what a
//!   global rebuild per change would cost, against the per-block rebuild above).
//!
//! Besides criterion's report, writes the medians of criterion's samples as a table and a
//! bar chart to `docs/bench/scene.md` and `docs/bench/scene.png` (`DIP_BENCH_OUT` overrides
//! the folder; the plotting helpers are `runtime/src/plot.rs`, included by path since this
//! crate cannot depend on dip-runtime). CPU path only: the CPU / lavapipe ratios are in
//! the gpu_scene bench of dip-runtime.

use std::hint::black_box;
use std::sync::Mutex;
use std::time::{Duration, Instant};

#[allow(dead_code, missing_docs, unused_imports)]
#[path = "../runtime/src/plot.rs"]
mod plot;

/// Per-iteration times of each bench (from criterion's samples), for the report.
static SAMPLES: Mutex<Vec<(&'static str, Vec<Duration>)>> = Mutex::new(Vec::new());

fn record(name: &'static str, iters: u64, total: Duration) {
    let mut s = SAMPLES.lock().unwrap_or_else(|e| e.into_inner());
    let per = total / (iters.max(1) as u32);
    match s.iter_mut().find(|(n, _)| *n == name) {
        Some((_, v)) => v.push(per),
        None => s.push((name, vec![per])),
    }
}

/// CPU time (user + system, all threads) and iterations of each bench, for the report.
static CPU: Mutex<Vec<(&'static str, f64, u64)>> = Mutex::new(Vec::new());

/// This process's CPU time so far in seconds, all threads (/proc/self/stat utime + stime,
/// in clock ticks of 1/100 s); None where it cannot be read.
fn process_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = &s[s.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let (u, k): (f64, f64) = (f.get(11)?.parse().ok()?, f.get(12)?.parse().ok()?);
    Some((u + k) / 100.0)
}

/// `b.iter` that also records the time per iteration of every sample, and the CPU time.
fn timed<O>(b: &mut criterion::Bencher<'_>, name: &'static str, mut f: impl FnMut() -> O) {
    b.iter_custom(|iters| {
        let c0 = process_cpu_s();
        let t = Instant::now();
        for _ in 0..iters {
            black_box(f());
        }
        let e = t.elapsed();
        record(name, iters, e);
        if let (Some(c0), Some(c1)) = (c0, process_cpu_s()) {
            let mut c = CPU.lock().unwrap_or_else(|e| e.into_inner());
            match c.iter_mut().find(|(n, _, _)| *n == name) {
                Some((_, s, n)) => {
                    *s += c1 - c0;
                    *n += iters;
                }
                None => c.push((name, c1 - c0, iters)),
            }
        }
        e
    })
}

use criterion::{Criterion, criterion_group};
use dip::scene::load::shared_data_path;
use dip::scene::mesh::{Block, BlockUpdate, RawBlock, Scene};
use dip::scene::room::load_room;
use dip::scene::sdf::{GridSpec, SdfGrid};
use glam::Vec3;

fn bench(c: &mut Criterion) {
    let Some(path) = shared_data_path("scenes/mrtk_hololens_office/ExampleSpatialMesh.room") else {
        eprintln!("skipped: shared data not found");
        return;
    };
    let raw = load_room(&path).expect("load");
    let all = raw.clone();
    let block: RawBlock = raw[120].clone();
    let (mut scene, errs) = Scene::from_blocks(raw);
    assert!(errs.is_empty());
    let tau = 0.3;
    let spec = GridSpec::around(scene.aabb().expect("box"), 0.05, 0.1);
    eprintln!("grid {:?} = {} nodes", spec.dims, spec.len());
    let mut g = c.benchmark_group("scene");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(20));
    g.bench_function("full_bake_5cm", |b| {
        timed(b, "full_bake_5cm", || SdfGrid::bake(&scene, spec, tau))
    });
    let mut grid = SdfGrid::bake(&scene, spec, tau);
    let mut up = 0.0f32;
    let mut nodes = 0;
    let mut visited = 0;
    g.measurement_time(Duration::from_secs(5));
    g.bench_function("block_update_rebake_5cm", |b| {
        timed(b, "block_update_rebake_5cm", || {
            up = if up == 0.0 { 0.01 } else { 0.0 };
            let mut moved = block.clone();
            for v in &mut moved.vertices {
                *v += Vec3::new(0.0, 0.0, up);
            }
            let ch = scene.apply(BlockUpdate::Update(moved)).expect("update");
            nodes = grid.rebake(&scene, &ch);
            let (lo, hi) = grid.affected_range(&ch);
            visited = ((hi - lo).x * (hi - lo).y * (hi - lo).z) as usize;
            black_box(nodes)
        })
    });
    // The same update on one thread, and with the pre-optimisation loop (the "before" row).
    g.bench_function("block_update_rebake_5cm_1thread", |b| {
        timed(b, "block_update_rebake_5cm_1thread", || {
            up = if up == 0.0 { 0.01 } else { 0.0 };
            let mut moved = block.clone();
            for v in &mut moved.vertices {
                *v += Vec3::new(0.0, 0.0, up);
            }
            let ch = scene.apply(BlockUpdate::Update(moved)).expect("update");
            grid.rebake_with_threads(&scene, &ch, 1)
        })
    });
    g.bench_function("block_update_rebake_5cm_before", |b| {
        timed(b, "block_update_rebake_5cm_before", || {
            up = if up == 0.0 { 0.01 } else { 0.0 };
            let mut moved = block.clone();
            for v in &mut moved.vertices {
                *v += Vec3::new(0.0, 0.0, up);
            }
            let ch = scene.apply(BlockUpdate::Update(moved)).expect("update");
            grid.rebake_reference(&scene, &ch)
        })
    });
    // Extra row (not the target): moves of 20 cm, beyond the optimistic bound of a
    // re-baked node (old |value| + h/4), so the nodes the block moved away from are scanned
    // again with wider bounds.
    let mut far = 0.0f32;
    g.bench_function("block_update_rebake_5cm_move20cm", |b| {
        timed(b, "block_update_rebake_5cm_move20cm", || {
            far = if far == 0.0 { 0.2 } else { 0.0 };
            let mut moved = block.clone();
            for v in &mut moved.vertices {
                *v += Vec3::new(0.0, 0.0, far);
            }
            let ch = scene.apply(BlockUpdate::Update(moved)).expect("update");
            grid.rebake(&scene, &ch)
        })
    });
    if far != 0.0 {
        let ch = scene
            .apply(BlockUpdate::Update(block.clone()))
            .expect("update");
        grid.rebake(&scene, &ch);
    }
    // Breakdown of the first row: the scene update alone, and the re-bake alone (of the
    // same change, on a grid that already holds it).
    g.bench_function("block_update_apply_only", |b| {
        timed(b, "block_update_apply_only", || {
            up = if up == 0.0 { 0.01 } else { 0.0 };
            let mut moved = block.clone();
            for v in &mut moved.vertices {
                *v += Vec3::new(0.0, 0.0, up);
            }
            scene.apply(BlockUpdate::Update(moved)).expect("update")
        })
    });
    let ch = scene
        .apply(BlockUpdate::Update(block.clone()))
        .expect("update");
    grid = SdfGrid::bake(&scene, spec, tau);
    g.bench_function("block_rebake_only", |b| {
        timed(b, "block_rebake_only", || grid.rebake(&scene, &ch))
    });
    eprintln!(
        "block 120: {} triangles, rebake recomputed {nodes} of the {visited} nodes in its range",
        scene.block(120).map_or(0, |b| b.triangles.len())
    );
    g.bench_function("block_bvh_and_records", |b| {
        timed(b, "block_bvh_and_records", || {
            Block::validate(block.clone()).expect("valid")
        })
    });
    g.bench_function("scene_build_all_blocks", |b| {
        timed(b, "scene_build_all_blocks", || {
            Scene::from_blocks(all.clone()).0.triangle_count()
        })
    });
    g.finish();
}

/// The first three fields of /proc/loadavg ("?" where it cannot be read).
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

static LOAD_START: Mutex<String> = Mutex::new(String::new());

fn report() {
    let load_start = LOAD_START.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let load_end = load_average();
    let threads = dip::scene::sdf::bake_threads();
    let s = SAMPLES.lock().unwrap_or_else(|e| e.into_inner());
    if s.is_empty() {
        return;
    }
    let cpu = CPU.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let mut table = String::from(
        "| bench (CPU path) | median wall ms | samples | CPU ms per iteration (all threads) |\n\
         |---|---:|---:|---:|\n",
    );
    let mut cats = Vec::new();
    let mut vals = Vec::new();
    for (name, v) in s.iter() {
        let mut v = v.clone();
        v.sort();
        let med = v[v.len() / 2].as_secs_f64() * 1e3;
        let c = cpu
            .iter()
            .find(|(n, _, _)| n == name)
            .map_or("?".into(), |(_, s, n)| {
                format!("{:.1}", s * 1e3 / *n as f64)
            });
        table.push_str(&format!("| {name} | {med:.3} | {} | {c} |\n", v.len()));
        cats.push(match *name {
            "full_bake_5cm" => "FULL",
            "block_update_rebake_5cm" => "REBAKE",
            "block_update_rebake_5cm_1thread" => "1 THR",
            "block_update_rebake_5cm_before" => "OLD",
            "block_update_rebake_5cm_move20cm" => "20CM",
            "block_update_apply_only" => "APPLY",
            "block_rebake_only" => "ONLY",
            "block_bvh_and_records" => "BVH",
            _ => "ALL",
        });
        vals.push(med);
    }
    print!("{table}");
    let out = std::env::var("DIP_BENCH_OUT")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/bench"));
    let write = || -> Result<(), Box<dyn std::error::Error>> {
        std::fs::create_dir_all(&out)?;
        std::fs::write(
            out.join("scene.md"),
            format!(
                "# scene bench (CPU path)\n\nCommand: `cargo bench -p dip --bench scene` \
                 (HoloLens scan, 5 cm, tau 0.3 m). Medians of criterion's samples. \
                 {threads} threads available; load average (1, 5, 15 min) {load_start} at \
                 the start, {load_end} at the end.\n\n{table}\nChart labels (scene.png): FULL = \
                 full_bake_5cm, REBAKE = block_update_rebake_5cm, 1 THR = its 1-thread row, \
                 OLD = its pre-optimisation row, 20CM = the 20 cm move, APPLY = \
                 block_update_apply_only, ONLY = block_rebake_only, BVH = \
                 block_bvh_and_records, ALL = scene_build_all_blocks.\n"
            ),
        )?;
        let series = plot::Series {
            label: "CPU MS".into(),
            values: vals.clone(),
        };
        plot::bar_chart("SCENE BENCH, CPU PATH, MEDIAN MS", "MS", &cats, &[series])
            .save_png(&out.join("scene.png"))?;
        Ok(())
    };
    match write() {
        Ok(()) => eprintln!("wrote {}/scene.md and scene.png", out.display()),
        Err(e) => eprintln!("could not write the report under {}: {e}", out.display()),
    }
}

criterion_group!(benches, bench);

fn main() {
    *LOAD_START.lock().unwrap_or_else(|e| e.into_inner()) = load_average();
    benches();
    Criterion::default().configure_from_args().final_summary();
    report();
}
