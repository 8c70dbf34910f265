//! The `dip` command line.
//!
//! ```text
//! dip demo [--out DIR]           the main job (today: the body preview, see README Status)
//! dip body-preview [--out DIR]   body rest pose and a posed frame: PNGs and a glTF
//! ```
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Result, bail};

const USAGE: &str = "usage: dip <demo|body-preview> [--out DIR]";

fn parse_out(args: &[String], default: &str) -> Result<PathBuf> {
    let mut out = PathBuf::from(default);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--out" => match it.next() {
                Some(d) => out = PathBuf::from(d),
                None => bail!("--out needs a directory\n{USAGE}"),
            },
            other => bail!("unknown argument {other:?}\n{USAGE}"),
        }
    }
    Ok(out)
}

fn run() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(cmd) = args.first() else {
        bail!("{USAGE}")
    };
    match cmd.as_str() {
        "demo" | "body-preview" => {
            let out = parse_out(&args[1..], "out")?;
            if cmd == "demo" {
                println!(
                    "dip demo: the scene-aware demo (tasks in a room with the trained prior) is not \
                     built yet; running the body preview (see README Status)."
                );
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
