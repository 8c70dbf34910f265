//! Independent oracle: our CPU distances against Python trimesh (tests/oracle/sdf_trimesh.py).
//!
//! Runs only when the project venv exists (`.venv/bin/python`, made by scripts/setup.sh from
//! tests/oracle/requirements.txt); otherwise each test prints "skipped: no .venv" and passes.

use std::path::{Path, PathBuf};
use std::process::Command;

use glam::Vec3;

use super::load::{Axes, shared_data_path};
use super::mesh::Scene;
use super::obj::load_obj;

fn venv_python() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    p.exists().then_some(p)
}

fn lcg(s: &mut u64) -> f32 {
    *s = s
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*s >> 40) as f32) / ((1u64 << 24) as f32)
}

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("dip-oracle-{}-{name}", std::process::id()))
}

/// Writes points with our values, runs the oracle, asserts it passes; returns its summary.
fn run_oracle(py: &Path, mesh: &Path, scene: &Scene, n: usize, signed: bool, seed: u64) -> String {
    let b = scene.aabb().expect("box");
    let b = b.expanded(0.15 * b.size().max_element());
    let mut s = seed;
    let mut text = String::new();
    for _ in 0..n {
        let p = b.min + b.size() * Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s));
        let h = scene.closest_point(p, f32::INFINITY).expect("hit");
        let d = if signed {
            h.sign(p) * h.distance
        } else {
            h.distance
        };
        text.push_str(&format!("{} {} {} {}\n", p.x, p.y, p.z, d));
    }
    let pts = tmp(&format!("{seed}.txt"));
    std::fs::write(&pts, text).expect("write points");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/oracle/sdf_trimesh.py");
    let mut cmd = Command::new(py);
    cmd.arg(script).arg(mesh).arg(&pts).args(["--tol", "1e-4"]);
    if signed {
        cmd.arg("--signed");
    }
    let out = cmd.output().expect("run oracle");
    let _ = std::fs::remove_file(&pts);
    let msg = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "oracle failed on {}: {msg}",
        mesh.display()
    );
    msg
}

/// A closed torus (major radius 1, minor 0.35), outward counter-clockwise faces, as OBJ.
fn torus_obj(nu: usize, nv: usize) -> String {
    let mut s = String::new();
    for i in 0..nu {
        for j in 0..nv {
            let (u, v) = (
                i as f32 / nu as f32 * std::f32::consts::TAU,
                j as f32 / nv as f32 * std::f32::consts::TAU,
            );
            let r = 1.0 + 0.35 * v.cos();
            s.push_str(&format!(
                "v {} {} {}\n",
                r * u.cos(),
                r * u.sin(),
                0.35 * v.sin()
            ));
        }
    }
    let id = |i: usize, j: usize| (i % nu) * nv + (j % nv) + 1;
    for i in 0..nu {
        for j in 0..nv {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            s.push_str(&format!("f {a} {b} {c}\nf {a} {c} {d}\n"));
        }
    }
    s
}

#[test]
fn unsigned_distance_matches_trimesh_on_the_icl_living_room() {
    let Some(py) = venv_python() else {
        eprintln!("skipped: no .venv");
        return;
    };
    let Some(mesh) = shared_data_path("scenes/iclnuim/icl_livingroom_kt2_planeopt.obj") else {
        eprintln!("skipped: shared data not found");
        return;
    };
    // Z_UP = the file's own coordinates, exactly what trimesh reads.
    let (scene, errs) = Scene::from_blocks(load_obj(&mesh, Axes::Z_UP).expect("load"));
    assert!(errs.is_empty());
    let msg = run_oracle(&py, &mesh, &scene, 300, false, 1);
    eprintln!("icl living room: {msg}");
}

#[test]
fn signed_distance_matches_trimesh_on_a_closed_torus() {
    let Some(py) = venv_python() else {
        eprintln!("skipped: no .venv");
        return;
    };
    let mesh = tmp("torus.obj");
    std::fs::write(&mesh, torus_obj(48, 24)).expect("write torus");
    let (scene, errs) = Scene::from_blocks(load_obj(&mesh, Axes::Z_UP).expect("load"));
    assert!(errs.is_empty());
    let msg = run_oracle(&py, &mesh, &scene, 300, true, 2);
    let _ = std::fs::remove_file(&mesh);
    eprintln!("torus: {msg}");
}

#[test]
fn signed_distance_matches_trimesh_on_a_cc0_folding_chair() {
    let Some(py) = venv_python() else {
        eprintln!("skipped: no .venv");
        return;
    };
    let sh3f = Path::new("/usr/share/sweethome3d/furniture/BlendSwap-CC-0.sh3f");
    if !sh3f.exists() {
        eprintln!("skipped: sweethome3d-furniture not installed");
        return;
    }
    // Extract the one watertight CC0 model with Python's zipfile (no zip crate needed).
    let mesh = tmp("foldingChair.obj");
    let code = "import sys, zipfile; open(sys.argv[2], 'wb').write(zipfile.ZipFile(sys.argv[1]).read('blendswap-cc-0/foldingChair/foldingChair.obj'))";
    let st = Command::new(&py)
        .args(["-c", code])
        .arg(sh3f)
        .arg(&mesh)
        .status()
        .expect("extract");
    assert!(st.success());
    let (scene, errs) = Scene::from_blocks(load_obj(&mesh, Axes::Z_UP).expect("load"));
    assert!(errs.is_empty(), "{errs:?}");
    let msg = run_oracle(&py, &mesh, &scene, 200, true, 3);
    let _ = std::fs::remove_file(&mesh);
    eprintln!("folding chair: {msg}");
}
