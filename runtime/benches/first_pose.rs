//! Time to first pose of a new command, chunk throughput against real time, and `pose_at`
//! latency under the live long-horizon producer (issue 7 targets: first pose of a new
//! sub-task <= 300 ms; `pose_at` p99 <= 20 us).
//!
//! The live pipeline of `dip profile` (`dip_runtime::profile::live`): a worker thread makes
//! guided chunks with the prior (default: the shipped student in `models/`) in a room
//! (default: the shipped default room) into the pose stream's SPSC queue; this thread polls
//! `pose_at(now)` at 1 kHz (so a first pose is timed to about 1 ms; the per-call cost is what
//! a 72-120 Hz display pays). Commands alternate between `walk to sofa` and `walk to bed`;
//! each one is submitted `DIP_BENCH_HOLD` s (1.0) after the previous one's first pose, so it
//! preempts queued motion, as a user's new command does.
//!
//! - first pose: from `LiveCommands::submit` to the first `pose_at` call that returns the new
//!   command's motion (the stream shows a new command's chunk as soon as it is queued: its
//!   start time is the submission time). Command 1 is reported apart (cold: tract's first
//!   runs). `DIP_BENCH_FIRST_K` sets the guidance iterations of each command's first chunk
//!   (default 1, `full` for the horizon's own). The split per command: goal resolution, `Horizon` setup, `Horizon::run` (of
//!   which the per-chunk metrics), queueing.
//! - throughput: seconds of new motion per second of chunk production (request to ready);
//!   a factor of 1 or more keeps up with real time. After the last command, the producer
//!   makes `DIP_BENCH_EXTRA` (4) more chunks of it.
//! - pose_at: every call timed alone (`Instant` pairs), exact percentiles, while the worker
//!   runs tract on the other core(s).
//!
//! Guards regressions in the producer's first-chunk path (resolution, setup, sampling,
//! metrics) and in the stream's handover under load. Timings need a release build
//! (`cargo bench -p dip-runtime --bench first_pose`); a debug run is only indicative.
//!
//! Environment: `DIP_BENCH_MODEL_DIR` (models/), `DIP_BENCH_MODEL_NAME` (student),
//! `DIP_BENCH_ROOM` (default | box | PATH), `DIP_BENCH_BACKEND` (auto | cpu | vulkan),
//! `DIP_BENCH_COMMANDS` (8), `DIP_BENCH_HOLD` (1.0 s), `DIP_BENCH_EXTRA` (4),
//! `DIP_BENCH_OUT` (a folder for `first_pose.json` and the plot `first_pose.png`).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use dip::body::BodyModel;
use dip::motion::pose::POSE_DIM;
use dip::task::horizon::{Horizon, HorizonConfig};
use dip::task::parse_task;
use dip_runtime::demo::{DemoOptions, ModelSpec, ProfiledDenoiser, RoomSource};
use dip_runtime::gpu::BackendChoice;
use dip_runtime::plot::{Series, bar_chart};
use dip_runtime::profile::Profiler;
use dip_runtime::profile::cmd::{Prepared, prepare};
use dip_runtime::profile::live::{
    LIVE_QUEUE, LiveCommands, LiveConfig, LiveSource, LiveStatus, drive,
};
use dip_runtime::stream::{MonotonicClock, StreamConfig, StreamParts, pose_stream};

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn pct(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

fn main() {
    let model = ModelSpec {
        dir: std::env::var("DIP_BENCH_MODEL_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|_| dip_runtime::demo::default_model_dir()),
        name: std::env::var("DIP_BENCH_MODEL_NAME").unwrap_or_else(|_| "student".into()),
        batch: 1,
    };
    let room = match std::env::var("DIP_BENCH_ROOM").as_deref() {
        Ok("box") => RoomSource::Box,
        Ok("default") | Err(_) => RoomSource::Default,
        Ok(p) => RoomSource::Path(PathBuf::from(p)),
    };
    let backend = match std::env::var("DIP_BENCH_BACKEND").as_deref() {
        Ok("cpu") => BackendChoice::Cpu,
        Ok("vulkan") => BackendChoice::Vulkan,
        _ => BackendChoice::Auto,
    };
    let n_commands: usize = env("DIP_BENCH_COMMANDS", 8usize).max(1);
    let hold: f64 = env("DIP_BENCH_HOLD", 1.0f64);
    let extra: usize = env("DIP_BENCH_EXTRA", 4usize);
    let opts = DemoOptions {
        room,
        model,
        backend,
        ..DemoOptions::default()
    };
    let Prepared {
        room,
        field,
        sched,
        norm,
        den,
        backend_note,
        setup,
    } = match prepare(&opts) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("first_pose bench: setup failed: {e}");
            std::process::exit(1);
        }
    };
    println!(
        "first_pose: model {}/{}, room {} ({} triangles), backend {:?}{}",
        opts.model.dir.display(),
        opts.model.name,
        room.name,
        room.faces.len(),
        field.kind(),
        backend_note.map(|n| format!(" ({n})")).unwrap_or_default()
    );
    for (name, d) in &setup {
        println!("  setup {name:<14} {:>9.1} ms", d.as_secs_f64() * 1e3);
    }

    let prof = Profiler::new(1 << 12);
    let body = BodyModel::embedded();
    let hcfg = HorizonConfig {
        max_chunks: 64,
        seed: 1,
        ..HorizonConfig::default()
    };
    let start = Horizon::new(body, hcfg.clone())
        .expect("horizon config")
        .standing_pose(room.start.0, room.floor, room.start.1);
    let mut rest = [0.0f32; POSE_DIM];
    rest.copy_from_slice(&start);
    let StreamParts {
        mut producer,
        mut stream,
        epoch,
        ..
    } = pose_stream::<LIVE_QUEUE>(StreamConfig {
        rest_pose: rest,
        ..StreamConfig::default()
    })
    .expect("stream config");
    let clock = MonotonicClock::new();
    let commands = LiveCommands::new(epoch, clock);
    let mut source = LiveSource::new(
        ProfiledDenoiser::new(den, &prof),
        &sched,
        &norm,
        &field,
        room,
        body,
        &start,
        LiveConfig {
            horizon: hcfg,
            chunk_budget: usize::MAX,
            // DIP_BENCH_FIRST_K: guidance iterations of a command's first chunk ("full": the
            // horizon's own, i.e. no fast first chunk).
            first_chunk_iterations: match std::env::var("DIP_BENCH_FIRST_K").as_deref() {
                Ok("full") => None,
                Ok(v) => Some(
                    v.parse()
                        .expect("DIP_BENCH_FIRST_K: a whole number or full"),
                ),
                Err(_) => LiveConfig::default().first_chunk_iterations,
            },
        },
        &prof,
        &commands,
    )
    .expect("live source");
    let status = LiveStatus::default();
    let texts = ["walk to sofa", "walk to bed"];

    let mut pose_ns: Vec<u64> = Vec::with_capacity(1 << 22);
    let mut pose = [0.0f32; POSE_DIM];
    let mut first: Vec<(String, Option<f64>)> = Vec::new();
    let t_run = Instant::now();
    std::thread::scope(|s| {
        let worker = s.spawn(|| drive(&mut producer, &mut source, &clock, &status));
        let mut poll =
            |until: &mut dyn FnMut(&dip_runtime::stream::PoseStream<LIVE_QUEUE>) -> bool,
             limit: f64| {
                let t0 = clock.now();
                loop {
                    let now = clock.now();
                    let a = Instant::now();
                    stream.pose_at(now, &mut pose);
                    let d = a.elapsed();
                    if pose_ns.len() < pose_ns.capacity() {
                        pose_ns.push(d.as_nanos() as u64);
                    }
                    if until(&stream) {
                        return Some(clock.now() - t0);
                    }
                    if now - t0 > limit {
                        return None;
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
            };
        for k in 0..n_commands {
            let text = texts[k % texts.len()];
            let tasks = parse_task(text).expect("command text");
            let sub = commands.submit(tasks);
            let shown = poll(&mut |st| st.displayed_epoch() == Some(sub.epoch), 120.0)
                .map(|_| clock.now() - sub.at);
            first.push((text.to_string(), shown));
            // Let the producer queue motion ahead, then preempt it.
            poll(&mut |_| false, hold);
        }
        // Throughput: the last command keeps going for `extra` more chunks.
        let target = status.made() + extra as u64;
        let last = commands.current();
        let t0 = clock.now();
        while status.made() < target && status.done_epoch() != last && clock.now() - t0 < 600.0 {
            poll(&mut |_| false, 0.05);
        }
        status.stop();
        worker.join().expect("worker thread");
    });
    let wall = t_run.elapsed();

    let cold = first.first().and_then(|f| f.1);
    let warm = sorted(first.iter().skip(1).filter_map(|f| f.1).collect());
    let never = first.iter().filter(|f| f.1.is_none()).count();
    let firsts: Vec<_> = source
        .chunks
        .iter()
        .filter(|c| c.index == 0)
        .cloned()
        .collect();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    println!("\ntime to first pose (submit -> first pose_at showing the command):");
    println!(
        "  command 1 (cold): {}",
        cold.map_or("never".into(), |v| format!("{:.1} ms", v * 1e3))
    );
    println!(
        "  commands 2..{n_commands} (warm, preempting): p50 {:.1} ms, p95 {:.1} ms, max {:.1} ms ({} never shown)",
        pct(&warm, 0.5) * 1e3,
        pct(&warm, 0.95) * 1e3,
        warm.last().copied().unwrap_or(f64::NAN) * 1e3,
        never
    );
    println!("  per command: resolve / horizon setup / run (metrics) / ready-after-submit, ms");
    for (c, (text, shown)) in firsts.iter().zip(&first) {
        let sub_at = source
            .first_chunks
            .iter()
            .find(|f| f.0 == c.epoch)
            .map_or(f64::NAN, |f| f.1);
        println!(
            "    {:>2} {:<13} {:>7.1} {:>7.1} {:>8.1} ({:>6.1}) {:>8.1}   shown {}",
            c.epoch,
            text,
            ms(c.resolve_time),
            ms(c.setup_time),
            ms(c.horizon_time),
            ms(c.metrics_time),
            (c.ready - sub_at) * 1e3,
            shown.map_or("never".into(), |v| format!("{:.1} ms", v * 1e3))
        );
    }
    let made = sorted(
        source
            .chunks
            .iter()
            .map(|c| c.ready - c.requested)
            .collect(),
    );
    let motion: f64 = source.chunks.iter().map(|c| c.new_frames).sum::<usize>() as f64 / 40.0;
    let production: f64 = made.iter().sum();
    let rtf = motion / production;
    println!(
        "\nchunks: {} made, request to ready p50 {:.1} ms, max {:.1} ms; {:.2} s of motion in {:.2} s \
         of production: {:.2}x real time",
        made.len(),
        pct(&made, 0.5) * 1e3,
        made.last().copied().unwrap_or(f64::NAN) * 1e3,
        motion,
        production,
        rtf
    );
    let mut p = pose_ns.clone();
    p.sort_unstable();
    let pf: Vec<f64> = p.iter().map(|&v| v as f64 / 1e3).collect();
    let (p50, p99, p999) = (pct(&pf, 0.5), pct(&pf, 0.99), pct(&pf, 0.999));
    println!(
        "pose_at under load: {} calls at ~1 kHz: p50 {p50:.2} us, p99 {p99:.2} us, p99.9 {p999:.2} us, max {:.2} us",
        pf.len(),
        pf.last().copied().unwrap_or(f64::NAN)
    );
    let st = stream.stats();
    println!(
        "stream: {} switches, {} stale chunks dropped, {} rejected, {} chunks abandoned in the \
         making; wall {:.1} s",
        st.switches,
        st.dropped_stale,
        st.rejected_non_finite,
        source.abandoned,
        wall.as_secs_f64()
    );
    for e in &source.errors {
        println!("producer error: {e}");
    }
    let first_ok = never == 0 && !warm.is_empty() && pct(&warm, 0.95) <= 0.300;
    println!(
        "\ntargets: first pose (warm p95) <= 300 ms: {}; pose_at p99 <= 20 us: {}; real time: {}",
        if first_ok { "PASS" } else { "FAIL" },
        if p99 <= 20.0 { "PASS" } else { "FAIL" },
        if rtf >= 1.0 { "PASS" } else { "FAIL" }
    );
    if let Ok(dir) = std::env::var("DIP_BENCH_OUT") {
        let j = serde_json::json!({
            "model": format!("{}/{}", opts.model.dir.display(), opts.model.name),
            "backend": format!("{:?}", field.kind()),
            "first_pose_cold_ms": cold.map(|v| v * 1e3),
            "first_pose_warm_ms": warm.iter().map(|v| v * 1e3).collect::<Vec<_>>(),
            "first_pose_warm_p95_ms": pct(&warm, 0.95) * 1e3,
            "chunk_made_ms": made.iter().map(|v| v * 1e3).collect::<Vec<_>>(),
            "real_time_factor": rtf,
            "pose_at_us": {"calls": pf.len(), "p50": p50, "p99": p99, "p999": p999},
            "stale_dropped": st.dropped_stale,
            "abandoned": source.abandoned,
        });
        let path = PathBuf::from(&dir).join("first_pose.json");
        match std::fs::write(&path, serde_json::to_string_pretty(&j).unwrap_or_default()) {
            Ok(()) => println!("wrote {}", path.display()),
            Err(e) => eprintln!("{}: {e}", path.display()),
        }
        // The plot: time to first pose of every command, with the 300 ms target.
        let shown: Vec<f64> = first.iter().filter_map(|f| f.1).map(|v| v * 1e3).collect();
        let labels: Vec<String> = (1..=shown.len()).map(|i| format!("CMD {i}")).collect();
        let cats: Vec<&str> = labels.iter().map(String::as_str).collect();
        let values = shown;
        let chart = bar_chart(
            "time to first pose of a new command (ms; target 300)",
            "ms",
            &cats,
            &[
                Series {
                    label: "first pose".into(),
                    values: values.clone(),
                },
                Series {
                    label: "target".into(),
                    values: vec![300.0; values.len()],
                },
            ],
        );
        let png = PathBuf::from(&dir).join("first_pose.png");
        match chart.save_png(&png) {
            Ok(()) => println!("wrote {}", png.display()),
            Err(e) => eprintln!("{}: {e}", png.display()),
        }
    }
}
