//! The `dip` command line.
//!
//! ```text
//! dip demo [OPTIONS]                       the main job: "walk to sofa; sit on sofa; lie on bed"
//!                                          in the default room with the shipped student model
//! dip run --room DIR|FILE --task FILE [OPTIONS]   a task file in another room
//! dip eval [--seeds N] [OPTIONS]          the demo task over N seeds, scored like the paper
//!                                          (mean and best of N): out/eval.{md,json}
//! dip body-preview [--out DIR]             body rest pose and a posed frame: PNGs and a glTF
//! dip profile [OPTIONS]                    the live pose stream on a short workload: per-stage
//!                                          latency table, Chrome trace, PNG histogram
//!
//! demo and run write into --out: dip_demo.glb (room + skinned body), dip_demo.bvh (the
//! motion, Y up, cm) and dip_demo_filmstrip.png.
//!
//! OPTIONS: --out DIR (out)  --task TEXT (demo)  --models DIR (models/)  --model-name NAME
//!          (student)  --batch N (1)  --room DIR|FILE|box  --backend auto|cpu|vulkan
//!          --chunks N (max chunks per sub-task, 3)  --seed N (0)  --voxel M (0.08)
//!          --guidance dip|mu|none  --guidance-scale S (1, times the step-mass match)
//!          --guidance-k K (iterations per step, 2)  --no-mass-match  --frames N (filmstrip
//!          frames, 6)
//! ```
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use dip::diffusion::guidance::GuidanceConfig;
use dip::task::{format_task, parse_task_file};
use dip_runtime::demo::{DemoOptions, RoomSource, chunk_stage_table, run_demo, summary_table};
use dip_runtime::gpu::{BackendChoice, BackendKind};
use dip_runtime::profile::cmd::{ProfileOptions, run_profile};

const USAGE: &str = "usage: dip <demo|run|eval|profile|body-preview> [options]
  dip demo [--task TEXT] [--out DIR] [--models DIR] [--model-name NAME] [--batch N]
           [--room DIR|FILE|box] [--backend auto|cpu|vulkan] [--chunks N] [--seed N]
           [--voxel M] [--guidance dip|mu|none] [--guidance-scale S] [--guidance-k K]
           [--no-mass-match] [--frames N]
  dip run --room DIR|FILE --task FILE [same options]
  dip eval [--seeds N (5)] [demo options]   the demo task over N seeds: mean and best
  dip body-preview [--out DIR]
  dip profile [--chunks N (in all, 4)] [--sub-chunks N (per sub-task, 3)] [--hz F (90)]
              [--preempt TEXT (walk to bed) | --no-preempt] [--preempt-after S (1.0)]
              [--max-seconds S (300)] [demo options but --chunks and --frames]";

fn value<'a>(it: &mut impl Iterator<Item = &'a String>, flag: &str) -> Result<&'a String> {
    it.next()
        .with_context(|| format!("{flag} needs a value\n{USAGE}"))
}

fn parse_opts(args: &[String], task_is_file: bool) -> Result<DemoOptions> {
    let mut o = DemoOptions::default();
    let mut room_given = false;
    let mut task_given = false;
    let (mut g_scale, mut g_k, mut g_match) = (None, None, true);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--out" => o.out = PathBuf::from(value(&mut it, a)?),
            "--task" => {
                let v = value(&mut it, a)?;
                task_given = true;
                o.task = if task_is_file {
                    let tasks = parse_task_file(std::path::Path::new(v))?;
                    format_task(&tasks)
                } else {
                    v.clone()
                };
            }
            "--models" => o.model.dir = PathBuf::from(value(&mut it, a)?),
            "--model-name" => o.model.name = value(&mut it, a)?.clone(),
            "--batch" => {
                o.model.batch = value(&mut it, a)?
                    .parse()
                    .context("--batch needs a whole number")?
            }
            "--room" => {
                let v = value(&mut it, a)?;
                room_given = true;
                o.room = if v == "box" {
                    RoomSource::Box
                } else {
                    RoomSource::Path(PathBuf::from(v))
                };
            }
            "--backend" => {
                o.backend = match value(&mut it, a)?.as_str() {
                    "auto" => BackendChoice::Auto,
                    "cpu" => BackendChoice::Cpu,
                    "vulkan" => BackendChoice::Vulkan,
                    v => bail!("--backend {v:?}: expected auto, cpu or vulkan"),
                }
            }
            "--chunks" => {
                o.max_chunks = value(&mut it, a)?
                    .parse()
                    .context("--chunks needs a whole number")?
            }
            "--seed" => {
                o.seed = value(&mut it, a)?
                    .parse()
                    .context("--seed needs a whole number")?
            }
            "--voxel" => {
                o.voxel = value(&mut it, a)?
                    .parse()
                    .context("--voxel needs a number (metres)")?;
                if !(o.voxel.is_finite() && o.voxel >= 0.01) {
                    bail!("--voxel must be at least 0.01 m");
                }
            }
            "--guidance" => {
                o.guidance = match value(&mut it, a)?.as_str() {
                    "dip" => GuidanceConfig::dip(),
                    "mu" => GuidanceConfig::mu_direct(),
                    "none" => GuidanceConfig::none(),
                    v => bail!("--guidance {v:?}: expected dip, mu or none"),
                }
            }
            "--guidance-scale" => {
                let v: f32 = value(&mut it, a)?
                    .parse()
                    .context("--guidance-scale needs a number")?;
                if !(v.is_finite() && v >= 0.0) {
                    bail!("--guidance-scale must be a finite number >= 0");
                }
                g_scale = Some(v);
            }
            "--guidance-k" => {
                g_k = Some(
                    value(&mut it, a)?
                        .parse()
                        .context("--guidance-k needs a whole number")?,
                );
            }
            "--no-mass-match" => g_match = false,
            "--frames" => {
                o.film_frames = value(&mut it, a)?
                    .parse()
                    .context("--frames needs a whole number")?
            }
            other => bail!("unknown argument {other:?}\n{USAGE}"),
        }
    }
    if task_is_file && !(room_given && task_given) {
        bail!("dip run needs --room DIR|FILE and --task FILE\n{USAGE}");
    }
    if let Some(v) = g_scale {
        o.guidance.scale = v;
    }
    if let Some(k) = g_k {
        o.guidance.iterations = k;
    }
    o.guidance.match_mass = g_match;
    Ok(o)
}

fn demo(opts: &DemoOptions) -> Result<()> {
    println!("dip demo: task \"{}\"", opts.task);
    println!(
        "model: {}/{}_*_b{}{}{}",
        opts.model.dir.display(),
        opts.model.name,
        opts.model.batch,
        if opts.model.split_files().is_some() {
            "; VJP split"
        } else {
            ""
        },
        if opts.model.piece_layers().is_some() && dip_runtime::infer::layered_pays() {
            "; layer pieces (base and ControlNet branch on two threads)"
        } else {
            ""
        }
    );
    println!(
        "guidance: {:?}, K = {}, scale {} ({})",
        opts.guidance.mode,
        opts.guidance.iterations,
        opts.guidance.scale,
        if opts.guidance.match_mass {
            "times the step-mass match"
        } else {
            "no step-mass match"
        }
    );
    let r = run_demo(opts)?;
    if let Some(note) = &r.backend_note {
        println!("scene backend: {note}");
    }
    match &r.backend {
        BackendKind::Vulkan(name) => println!("scene backend: Vulkan ({name})"),
        BackendKind::Cpu => println!(
            "scene backend: CPU reference{}",
            if opts.backend == BackendChoice::Cpu {
                " (asked for)"
            } else {
                " (no usable Vulkan device: the CPU path)"
            }
        ),
    }
    println!("room: {} ({} triangles)", r.room.0, r.room.1);
    println!(
        "motion: {} frames at {} fps ({:.1} s), {} chunks\n",
        r.output.frames(),
        r.output.fps,
        r.output.frames() as f32 / r.output.fps,
        r.output.chunks.len()
    );
    print!("{}", summary_table(&r.output));
    println!("\ntimings (wall):");
    for (name, d) in &r.timings {
        println!("  {name:<20} {:>9.1} ms", d.as_secs_f64() * 1e3);
    }
    println!();
    print!("{}", chunk_stage_table(&r.output));
    println!("\nprofiler (per denoiser call; chunk, blend, rewards per chunk):");
    print!("{}", r.profile);
    println!("\nwrote {}", r.glb.display());
    println!("wrote {}", r.png.display());
    // The motion alone, for animation tools (Y up, centimetres; src/mocap/bvh_write.rs).
    let bvh = r.glb.with_extension("bvh");
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(&bvh).with_context(|| format!("{}: cannot create", bvh.display()))?,
    );
    dip::mocap::bvh_write::write_bvh(
        dip::body::BodyModel::embedded(),
        &r.output.poses,
        r.output.fps,
        &mut f,
    )
    .with_context(|| format!("{}", bvh.display()))?;
    std::io::Write::flush(&mut f).with_context(|| format!("{}", bvh.display()))?;
    println!("wrote {}", bvh.display());
    Ok(())
}

fn run() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(cmd) = args.first() else {
        bail!("{USAGE}")
    };
    match cmd.as_str() {
        "demo" => demo(&parse_opts(&args[1..], false)?),
        "run" => demo(&parse_opts(&args[1..], true)?),
        "profile" => {
            let (mut p, rest) = ProfileOptions::parse_extra(&args[1..])
                .map_err(|e| anyhow::anyhow!("{e}\n{USAGE}"))?;
            p.demo = parse_opts(&rest, false)?;
            println!(
                "dip profile: task \"{}\", {} chunks, pose_at at {} Hz",
                p.demo.task, p.chunks, p.display_hz
            );
            print!("{}", run_profile(&p)?.render());
            Ok(())
        }
        "eval" => {
            // --seeds N (5) first, the rest as demo options.
            let mut seeds = 5usize;
            let mut rest = Vec::new();
            let mut it = args[1..].iter();
            while let Some(a) = it.next() {
                if a == "--seeds" {
                    seeds = value(&mut it, a)?
                        .parse()
                        .context("--seeds needs a whole number")?;
                    if seeds == 0 {
                        bail!("--seeds must be at least 1");
                    }
                } else {
                    rest.push(a.clone());
                }
            }
            let demo = parse_opts(&rest, false)?;
            println!(
                "dip eval: task \"{}\", seeds {}..{}, guidance {:?} K = {}",
                demo.task,
                demo.seed,
                demo.seed + seeds as u64 - 1,
                demo.guidance.mode,
                demo.guidance.iterations
            );
            let out = demo.out.clone();
            let r = dip_runtime::eval::run_eval(&dip_runtime::eval::EvalOptions { demo, seeds })?;
            if let Some(n) = &r.backend_note {
                println!("scene backend: {n}");
            }
            print!("{}", r.render());
            let per: Vec<String> = r
                .times
                .iter()
                .map(|t| format!("{:.1}", t.as_secs_f64()))
                .collect();
            println!("long-horizon loop per seed (s): {}", per.join(" "));
            for p in dip_runtime::eval::write_report(&r, &out)? {
                println!("wrote {}", p.display());
            }
            Ok(())
        }
        "body-preview" => {
            let mut out = PathBuf::from("out");
            let mut it = args[1..].iter();
            while let Some(a) = it.next() {
                match a.as_str() {
                    "--out" => out = PathBuf::from(value(&mut it, a)?),
                    other => bail!("unknown argument {other:?}\n{USAGE}"),
                }
            }
            let t = std::time::Instant::now();
            let o = dip_runtime::preview::body_preview(&out)?;
            for p in &o.pngs {
                println!("wrote {}", p.display());
            }
            println!(
                "wrote {} ({:.2} s)",
                o.glb.display(),
                t.elapsed().as_secs_f64()
            );
            Ok(())
        }
        "-h" | "--help" | "help" => {
            println!("{USAGE}");
            Ok(())
        }
        other => bail!("unknown command {other:?}\n{USAGE}"),
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dip: {e:#}");
            ExitCode::FAILURE
        }
    }
}
