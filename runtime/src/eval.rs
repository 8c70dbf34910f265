//! `dip eval`: the demo's task over many seeds, scored like the paper (mean over samples AND
//! best of N, not only the best).
//!
//! The room, SDF, schedule and graphs are set up once ([`crate::demo::prepare`], as
//! `dip demo` does it); the goals are resolved once; then the long-horizon loop runs the task
//! with seeds `seed0 .. seed0 + n`. Per sub-task (by position in the task) it reports the
//! success rate, the goal distance (mean, best, worst), the DIMOS contact score, the
//! penetration mean/max (mean over seeds, and of the best seed by goal distance), and the
//! time. The bars are printed beside the numbers they apply to.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use dip::body::BodyModel;
use dip::task::horizon::{Horizon, HorizonConfig, Outcome, SubTaskRecord};
use dip::task::parse_task;
use serde_json::json;

use crate::demo::{DemoError, DemoOptions, horizon_config, prepare, resolve_tasks};

/// What `dip eval` runs.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// The demo settings (task, room, model, backend, guidance, chunks); `demo.seed` is the
    /// first seed.
    pub demo: DemoOptions,
    /// How many seeds.
    pub seeds: usize,
}

/// The per-seed records and their summary.
#[derive(Debug, Clone)]
pub struct EvalReport {
    /// The seeds run, in order.
    pub seeds: Vec<u64>,
    /// `runs[s][i]`: sub-task `i` of seed `seeds[s]`.
    pub runs: Vec<Vec<SubTaskRecord>>,
    /// Wall time of each seed's long-horizon loop.
    pub times: Vec<Duration>,
    /// Setup stages (room, SDF bake, model load), once.
    pub setup: Vec<(&'static str, Duration)>,
    /// The scene backend's note, if it fell back.
    pub backend_note: Option<String>,
}

fn mean(v: impl Iterator<Item = f32>) -> f32 {
    let (mut s, mut n) = (0.0f64, 0usize);
    for x in v.filter(|x| x.is_finite()) {
        s += f64::from(x);
        n += 1;
    }
    if n == 0 {
        f32::NAN
    } else {
        (s / n as f64) as f32
    }
}

impl EvalReport {
    /// Sub-task labels (from the first seed).
    pub fn labels(&self) -> Vec<String> {
        self.runs
            .first()
            .map(|r| r.iter().map(|s| s.label.clone()).collect())
            .unwrap_or_default()
    }

    fn column(&self, i: usize) -> Vec<&SubTaskRecord> {
        self.runs.iter().filter_map(|r| r.get(i)).collect()
    }

    /// The table (markdown).
    pub fn render(&self) -> String {
        let mut s = String::new();
        let n = self.seeds.len();
        let _ = writeln!(
            s,
            "| sub-task | success | goal m mean / best / worst | contact mean | pen mean (mean over seeds) | pen max (mean over seeds) | best seed: goal / pen mean / pen max | time s |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
        for (i, label) in self.labels().iter().enumerate() {
            let c = self.column(i);
            let ok = c
                .iter()
                .filter(|r| matches!(r.outcome, Outcome::Reached))
                .count();
            let goals: Vec<f32> = c.iter().map(|r| r.goal_distance).collect();
            let best = c
                .iter()
                .min_by(|a, b| a.goal_distance.total_cmp(&b.goal_distance));
            let worst = goals.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let _ = writeln!(
                s,
                "| {label} | {ok}/{n} | {:.3} / {:.3} / {worst:.3} | {:.3} | {:.2} | {:.1} | {} | {:.1} |",
                mean(goals.iter().copied()),
                best.map_or(f32::NAN, |b| b.goal_distance),
                mean(c.iter().map(|r| r.contact)),
                mean(c.iter().map(|r| r.penetration_mean)),
                mean(c.iter().map(|r| r.penetration_max)),
                best.map_or("-".to_string(), |b| format!(
                    "{:.3} / {:.2} / {:.1}",
                    b.goal_distance, b.penetration_mean, b.penetration_max
                )),
                mean(c.iter().map(|r| r.time_s)),
            );
        }
        let _ = writeln!(
            s,
            "\nbars (DEVELOPERS.md): walk goal <= 0.05 m and contact >= 0.95; sit penetration mean/max <= 1.5 / 6; lie <= 8 / 25 (mean over samples)"
        );
        s
    }

    /// Everything as JSON.
    pub fn to_json(&self) -> serde_json::Value {
        json!({
            "seeds": self.seeds,
            "loop_s": self.times.iter().map(Duration::as_secs_f64).collect::<Vec<_>>(),
            "setup": self.setup.iter().map(|(k, d)| (k.to_string(), json!(d.as_secs_f64()))).collect::<serde_json::Map<_, _>>(),
            "runs": self.runs.iter().map(|r| r.iter().map(|s| json!({
                "label": s.label,
                "chunks": s.chunks,
                "time_s": s.time_s,
                "goal_distance": s.goal_distance,
                "contact": s.contact,
                "penetration_mean": s.penetration_mean,
                "penetration_max": s.penetration_max,
                "reached": matches!(s.outcome, Outcome::Reached),
                "outcome": format!("{:?}", s.outcome),
            })).collect::<Vec<_>>()).collect::<Vec<_>>(),
        })
    }
}

/// Runs the evaluation.
///
/// # Errors
/// As `dip demo`: a bad task, room, backend or missing model files.
pub fn run_eval(o: &EvalOptions) -> Result<EvalReport, DemoError> {
    let d = &o.demo;
    let tasks = parse_task(&d.task).map_err(|source| DemoError::Task {
        task: d.task.clone(),
        source,
    })?;
    let mut p = prepare(d)?;
    let planned = resolve_tasks(&p.room, &tasks)?;
    let body = BodyModel::embedded();
    let mut report = EvalReport {
        seeds: Vec::with_capacity(o.seeds),
        runs: Vec::with_capacity(o.seeds),
        times: Vec::with_capacity(o.seeds),
        setup: p.setup.clone(),
        backend_note: p.backend_note.clone(),
    };
    for k in 0..o.seeds as u64 {
        let seed = d.seed.wrapping_add(k);
        let horizon = Horizon::new(
            body,
            HorizonConfig {
                seed,
                ..horizon_config(d)
            },
        )?;
        let start = horizon.standing_pose(p.room.start.0, p.room.floor, p.room.start.1);
        let t0 = Instant::now();
        let out = horizon.run(&mut p.den, &p.sched, &p.norm, &p.field, &start, &planned)?;
        report.times.push(t0.elapsed());
        report.seeds.push(seed);
        report.runs.push(out.subtasks);
    }
    Ok(report)
}

/// Writes `eval.md` and `eval.json` into `dir`; returns their paths.
///
/// # Errors
/// An I/O failure, naming the file.
pub fn write_report(r: &EvalReport, dir: &std::path::Path) -> Result<[PathBuf; 2], DemoError> {
    let io = |path: &std::path::Path| {
        let path = path.to_path_buf();
        move |source| DemoError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let md = dir.join("eval.md");
    let js = dir.join("eval.json");
    std::fs::write(&md, r.render()).map_err(io(&md))?;
    let text = serde_json::to_string_pretty(&r.to_json()).unwrap_or_default();
    std::fs::write(&js, text).map_err(io(&js))?;
    Ok([md, js])
}
