//! `dip profile` end to end on the CPU path with the tiny RANDOM-weight golden model
//! (`training/golden/tiny_*`) in the box room: the motion is meaningless, the pipeline is real
//! (worker thread -> long-horizon producer -> SPSC queue -> `pose_at` at display rate, a
//! preempting command, the profiler's table, Chrome trace and PNG histogram).

use std::path::{Path, PathBuf};
use std::process::Command;

use dip::diffusion::guidance::GuidanceConfig;
use dip_runtime::demo::{DemoOptions, ModelSpec, RoomSource};
use dip_runtime::gpu::BackendChoice;
use dip_runtime::profile::Stage;
use dip_runtime::profile::cmd::{ProfileOptions, run_profile};

fn golden() -> ModelSpec {
    ModelSpec {
        dir: Path::new(env!("CARGO_MANIFEST_DIR")).join("../training/golden"),
        name: "tiny".into(),
        batch: 1,
    }
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dip_profile_test_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn opts(chunks: usize, preempt: Option<&str>, out: PathBuf) -> ProfileOptions {
    ProfileOptions {
        demo: DemoOptions {
            task: "walk to sofa; sit on sofa".into(),
            room: RoomSource::Box,
            model: golden(),
            out,
            backend: BackendChoice::Cpu,
            max_chunks: 1,
            seed: 3,
            voxel: 0.08,
            guidance: GuidanceConfig::dip(),
            film_frames: 1,
        },
        chunks,
        display_hz: 90.0,
        preempt: preempt.map(String::from),
        preempt_after: 0.1,
        max_seconds: 60.0,
    }
}

fn non_empty(p: &Path) -> u64 {
    std::fs::metadata(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .len()
}

#[test]
fn profile_of_one_chunk_prints_the_stage_table_and_writes_trace_and_histogram() {
    let out = out_dir("one");
    let r = run_profile(&opts(1, None, out.clone())).expect("profile runs");
    assert!(!r.timed_out, "{}", r.render());
    assert_eq!(r.chunks.len(), 1, "{}", r.render());
    assert!(r.errors.is_empty(), "{:?}", r.errors);
    let c = &r.chunks[0];
    assert_eq!(c.epoch, 1);
    assert!(c.frames > c.new_frames && c.new_frames > 0, "{c:?}");
    // The display saw the chunk: one switch, time to first pose measured on both sides.
    assert_eq!(r.stream.switches, 1);
    let cmd = &r.commands[0];
    let (ready, shown) = (
        cmd.first_ready.expect("ready"),
        cmd.first_shown.expect("shown"),
    );
    assert!(ready > 0.0 && shown >= ready, "{cmd:?}");
    // Every stage of the list has values.
    for stage in [
        Stage::DenoiseStep,
        Stage::Vjp,
        Stage::Rewards,
        Stage::Fk,
        Stage::Blend,
        Stage::Chunk,
        Stage::PoseSample,
        Stage::QueueDepth,
        Stage::FirstPose,
    ] {
        assert!(
            r.report
                .rows
                .iter()
                .any(|row| row.stage == stage && row.count > 0),
            "no {} in\n{}",
            stage.name(),
            r.report
        );
    }
    let row = |s: Stage| {
        r.report
            .rows
            .iter()
            .find(|row| row.stage == s)
            .expect("row")
    };
    assert_eq!(row(Stage::Chunk).count, 1);
    assert_eq!(row(Stage::Fk).count, 1);
    assert_eq!(row(Stage::FirstPose).count, 1);
    assert!(row(Stage::DenoiseStep).count >= 8, "8 steps and guidance");
    // The chunk's reward calls are one rewards span; a walk's gradient calls read no SDF
    // (penetration weight 0), so no scene dispatch is recorded (the metrics' are not counted).
    assert!(c.reward_calls > 0);
    assert_eq!(row(Stage::Rewards).count, 1);
    assert_eq!(c.reward_dispatches, 0, "{c:?}");
    assert!(
        r.report
            .rows
            .iter()
            .all(|row| row.stage != Stage::SceneQuery || row.count == 0)
    );
    assert_eq!(row(Stage::PoseSample).count, r.display.0);
    let text = r.render();
    for word in [
        "denoise_step",
        "vjp",
        "rewards",
        "fk",
        "blend",
        "pose_sample",
        "queue_depth",
        "first_pose",
        "p99",
        "real time",
    ] {
        assert!(text.contains(word), "{word} missing from\n{text}");
    }
    assert!(non_empty(&r.trace) > 100);
    assert!(non_empty(&r.histogram) > 1000);
    let trace = std::fs::read_to_string(&r.trace).expect("trace");
    let json: serde_json::Value = serde_json::from_str(&trace).expect("trace is JSON");
    let events = json["traceEvents"].as_array().expect("events");
    assert!(events.iter().any(|e| e["name"] == "denoise_step"));
    assert!(events.iter().any(|e| e["name"] == "pose_sample"));
    let png = std::fs::read(&r.histogram).expect("png");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_preempting_command_is_shown_after_the_first_and_drops_queued_motion() {
    let out = out_dir("preempt");
    // Command 1 has two sub-tasks of at most 2 chunks each: with a budget of 5, command 2
    // gets at least one chunk however fast command 1's chunks are made (its first chunk
    // is made with one guidance iteration, so three could be ready before 1.5 s).
    let mut o = opts(5, Some("walk to bed"), out.clone());
    o.demo.max_chunks = 2;
    o.preempt_after = 1.5;
    let r = run_profile(&o).expect("profile runs");
    eprintln!("{}", r.render());
    assert!(!r.timed_out);
    assert!(r.errors.is_empty(), "{:?}", r.errors);
    assert_eq!(r.commands.len(), 2);
    let (a, b) = (&r.commands[0], &r.commands[1]);
    assert_eq!((a.epoch, b.epoch), (1, 2));
    assert!(b.submitted > a.submitted);
    assert!(b.first_ready.is_some() && b.first_shown.is_some());
    // The new command's first chunk starts at (or before) the time it was asked for (its
    // tail is the motion shown then): it is in the past when ready, so it is shown at once.
    let first_b = r
        .chunks
        .iter()
        .find(|c| c.epoch == 2)
        .expect("a chunk of command 2");
    assert_eq!(first_b.index, 0);
    assert!(first_b.requested >= b.submitted, "{first_b:?} vs {b:?}");
    assert!(first_b.start <= first_b.requested + 1e-9, "{first_b:?}");
    let (ready, shown) = (
        b.first_ready.unwrap_or(f64::NAN),
        b.first_shown.unwrap_or(f64::NAN),
    );
    assert!(shown >= ready && shown - ready < 0.25, "{b:?}");
    // Motion of command 1 queued before the preemption for later than it is dropped.
    let queued_for_later = r
        .chunks
        .iter()
        .filter(|c| c.epoch == 1 && c.ready < b.submitted - 0.05 && c.start > b.submitted)
        .count();
    eprintln!("queued for after the preemption: {queued_for_later}");
    assert!(
        r.stream.dropped_stale as usize >= queued_for_later.min(1),
        "{:?}",
        r.stream
    );
    // Both sub-tasks of command 1 are reported: done, failed, or preempted (no outcome).
    assert_eq!(
        r.subtasks.iter().filter(|s| s.epoch == 1).count(),
        2,
        "{:?}",
        r.subtasks
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn dip_profile_command_line_runs_and_reports() {
    let out = out_dir("cli");
    let golden = golden();
    let o = Command::new(env!("CARGO_BIN_EXE_dip"))
        .args([
            "profile",
            "--chunks",
            "1",
            "--no-preempt",
            "--room",
            "box",
            "--backend",
            "cpu",
        ])
        .arg("--models")
        .arg(&golden.dir)
        .args(["--model-name", "tiny", "--task", "walk to 1.0 2.5", "--out"])
        .arg(&out)
        .output()
        .expect("runs dip");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.contains("pose_sample") && stdout.contains("p99"),
        "{stdout}"
    );
    assert!(non_empty(&out.join("dip_profile_trace.json")) > 0);
    assert!(non_empty(&out.join("dip_profile_histogram.png")) > 0);
    let bad = Command::new(env!("CARGO_BIN_EXE_dip"))
        .args(["profile", "--hz", "fast"])
        .output()
        .expect("runs dip");
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--hz"));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_sit_chunk_records_its_scene_dispatches_two_per_reward_call() {
    let out = out_dir("sit");
    let mut o = opts(1, None, out.clone());
    o.demo.task = "sit on sofa".into();
    let r = run_profile(&o).expect("profile runs");
    assert!(r.errors.is_empty(), "{:?}", r.errors);
    let c = &r.chunks[0];
    // A sit's reward call reads the SDF twice (the penetration markers, the seat contact
    // points); the chunk metrics' calls after sampling are not counted.
    assert!(c.reward_calls > 0);
    assert_eq!(c.reward_dispatches, 2 * c.reward_calls, "{c:?}");
    let row = r
        .report
        .rows
        .iter()
        .find(|row| row.stage == Stage::SceneQuery)
        .expect("scene_sdf row");
    assert_eq!(row.count, c.reward_dispatches as u64);
    let _ = std::fs::remove_dir_all(&out);
}
