//! `dip eval` end to end on the CPU path with the tiny RANDOM-weight golden model in the box
//! room (meaningless motion, real pipeline): two seeds, one chunk per sub-task.

use std::path::Path;

use dip::diffusion::guidance::GuidanceConfig;
use dip_runtime::demo::{DemoOptions, ModelSpec, RoomSource};
use dip_runtime::eval::{EvalOptions, run_eval, write_report};
use dip_runtime::gpu::BackendChoice;

#[test]
fn eval_runs_every_seed_and_reports_each_sub_task_with_mean_and_best() {
    let out = std::env::temp_dir().join(format!("dip_eval_test_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = EvalOptions {
        demo: DemoOptions {
            task: "walk to sofa; sit on sofa".into(),
            room: RoomSource::Box,
            model: ModelSpec {
                dir: Path::new(env!("CARGO_MANIFEST_DIR")).join("../training/golden"),
                name: "tiny".into(),
                batch: 1,
            },
            out: out.clone(),
            backend: BackendChoice::Cpu,
            max_chunks: 1,
            seed: 5,
            voxel: 0.08,
            guidance: GuidanceConfig::dip(),
            film_frames: 1,
        },
        seeds: 2,
    };
    let r = run_eval(&o).expect("eval runs");
    assert_eq!(r.seeds, vec![5, 6]);
    assert_eq!(r.runs.len(), 2);
    assert!(
        r.runs.iter().all(|s| s.len() == 2),
        "two sub-tasks per seed"
    );
    // Different seeds give different motion.
    assert_ne!(r.runs[0][0].goal_distance, r.runs[1][0].goal_distance);
    let table = r.render();
    assert!(
        table.contains("| walk to sofa |") && table.contains("| sit on sofa |"),
        "{table}"
    );
    assert!(
        table.contains("/2 |"),
        "success counted over 2 seeds:\n{table}"
    );
    let [md, js] = write_report(&r, &out).expect("writes");
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&js).expect("json")).expect("parses");
    assert_eq!(j["runs"].as_array().map(Vec::len), Some(2));
    assert!(
        j["runs"][1][1]["goal_distance"]
            .as_f64()
            .is_some_and(f64::is_finite)
    );
    assert!(std::fs::metadata(&md).expect("md").len() > 100);
    let _ = std::fs::remove_dir_all(&out);
}
