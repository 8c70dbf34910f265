//! `dip demo` end to end on the CPU path with the tiny RANDOM-weight golden model
//! (`training/golden/tiny_*`): the motion is meaningless, the pipeline is real (task text ->
//! goals -> SDF bake -> tract sampling with DIP guidance -> blending -> metrics -> glTF + PNG).

use std::path::{Path, PathBuf};

use dip::diffusion::guidance::GuidanceConfig;
use dip::task::horizon::Outcome;
use dip::task::horizon::PlannedGoal;
use dip::task::{RoomIndex, SupportKind, parse_task, place_goal};
use dip_runtime::demo::{
    DemoError, DemoOptions, ModelSpec, RoomSource, box_room, resolve_tasks, run_demo, summary_table,
};
use dip_runtime::gpu::{BackendChoice, BackendKind};
use dip_runtime::render::Image;

fn golden() -> ModelSpec {
    ModelSpec {
        dir: Path::new(env!("CARGO_MANIFEST_DIR")).join("../training/golden"),
        name: "tiny".into(),
        batch: 1,
    }
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dip_demo_test_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn opts(task: &str, out: PathBuf) -> DemoOptions {
    DemoOptions {
        task: task.into(),
        room: RoomSource::Box,
        model: golden(),
        out,
        backend: BackendChoice::Cpu,
        max_chunks: 1,
        seed: 3,
        voxel: 0.08,
        guidance: GuidanceConfig::dip(),
        film_frames: 3,
    }
}

#[test]
fn demo_runs_end_to_end_on_the_cpu_path_with_the_golden_model() {
    let out = out_dir("e2e");
    let r = run_demo(&opts("walk to sofa; sit on sofa", out.clone())).expect("demo runs");
    assert_eq!(r.backend, BackendKind::Cpu);
    let o = &r.output;
    assert_eq!(o.subtasks.len(), 2);
    assert_eq!(o.chunks.len(), 2, "one chunk per sub-task at max_chunks 1");
    assert!(o.poses.iter().all(|x| x.is_finite()), "poses finite");
    for s in &o.subtasks {
        assert!(s.frames > 0 && s.time_s > 0.0, "{s:?}");
        for v in [
            s.goal_distance,
            s.contact,
            s.penetration_mean,
            s.penetration_max,
        ] {
            assert!(v.is_finite(), "{s:?}");
        }
        assert!((0.0..=1.0).contains(&s.contact), "{s:?}");
        assert!(s.penetration_max >= s.penetration_mean, "{s:?}");
        if let Outcome::Failed(why) = &s.outcome {
            assert!(!why.to_string().is_empty());
        }
    }
    // The guided sampler really called the graphs (8 steps + guidance).
    assert!(o.chunks[0].sample.denoise_calls >= 8);
    assert!(o.chunks[0].sample.guide.vjp_calls > 0);
    let table = summary_table(o);
    assert!(
        table.contains("walk to sofa") && table.contains("sit on sofa"),
        "{table}"
    );
    eprintln!("{table}");

    // glTF: the room mesh, the skinned body and its animation with one key per frame.
    let bytes = std::fs::read(&r.glb).expect("glb written");
    let g = gltf::Gltf::from_slice(&bytes).expect("gltf crate loads the .glb");
    let names: Vec<_> = g
        .meshes()
        .filter_map(|m| m.name().map(String::from))
        .collect();
    assert!(names.iter().any(|n| n == "room"), "{names:?}");
    assert!(names.iter().any(|n| n == "dip_body"), "{names:?}");
    assert_eq!(g.skins().count(), 1);
    let blob = g.blob.clone().expect("BIN chunk");
    let a = g.animations().next().expect("animation");
    let ch = a.channels().next().expect("channel");
    let inputs = ch
        .reader(|_| Some(blob.as_slice()))
        .read_inputs()
        .expect("inputs")
        .count();
    assert_eq!(inputs, o.frames());

    // PNG filmstrip: decodes, has drawn pixels.
    let img = Image::load_png(&r.png).expect("png decodes");
    assert!(img.w > 300 && img.h > 200, "{}x{}", img.w, img.h);
    assert!(img.count_not([250, 250, 250]) > 1000);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn demo_without_model_files_says_which_are_missing() {
    let mut o = opts("walk to sofa", out_dir("missing"));
    o.model.dir = PathBuf::from("/nonexistent/models");
    o.model.name = "student".into();
    let e = run_demo(&o).expect_err("no model");
    assert!(matches!(e, DemoError::ModelMissing { .. }), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("student_fwd_b1.onnx") && msg.contains("--models"),
        "{msg}"
    );
}

#[test]
fn demo_with_an_unknown_object_or_bad_task_is_a_clear_error() {
    let e = run_demo(&opts("walk to piano", out_dir("piano"))).expect_err("no piano");
    let msg = e.to_string();
    assert!(msg.contains("piano") && msg.contains("sofa"), "{msg}");
    let e = run_demo(&opts("walk sofa", out_dir("bad"))).expect_err("bad text");
    assert!(matches!(e, DemoError::Task { .. }), "{e}");
}

#[test]
fn box_room_goals_come_from_the_placement_and_the_grid_path() {
    let room = box_room().expect("box room");
    let ix = RoomIndex::build(&room.scene).expect("index");
    assert!(
        ix.supports.iter().any(|s| s.kind == SupportKind::Seat),
        "the box sofa is a seat: {:?}",
        ix.supports
    );
    let tasks = parse_task("walk to sofa; sit on sofa").expect("task");
    let planned = resolve_tasks(&room, &tasks).expect("resolves");
    let start = room.start.0.extend(room.floor + ix.body.pelvis_height);
    let walk = place_goal(&tasks[0], &ix, start).expect("walk placed");
    let PlannedGoal::Walk { waypoints } = &planned[0].goal else {
        panic!("{:?}", planned[0].goal)
    };
    let end = *waypoints.last().expect("waypoints");
    assert!(
        (end - walk.approach).length() < 1e-5,
        "{end} vs {}",
        walk.approach
    );
    let mut prev = room.start.0;
    for w in waypoints {
        assert!(
            ix.grid.segment_free(prev, *w),
            "{prev} -> {w} crosses an obstacle"
        );
        prev = *w;
    }
    let sit = place_goal(&tasks[1], &ix, walk.pelvis).expect("sit placed");
    assert_eq!(
        planned[1].goal,
        PlannedGoal::Interact {
            pelvis: sit.pelvis,
            facing: Some(sit.facing),
            keyframe: dip_runtime::demo::keyframe_joints(sit.keyframe.as_ref()),
        }
    );
}
