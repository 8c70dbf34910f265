//! Preview-render cost: one 800x600 frame of a body-sized mesh (a 26.6k-triangle UV sphere,
//! like the dip body's 13,380 vertices / 26,756 triangles)
//! inside the real 117,689-triangle HoloLens office scan, at 1x and 2x2 supersampling.
//! Guards the "well under a second per preview frame" budget of `dip demo`'s PNG output.
//! Needs ../shared/data (or $DIP_DATA).

use std::path::{Path, PathBuf};

use criterion::{Criterion, criterion_group, criterion_main};
use dip_runtime::render::{Camera, Canvas, Projection, RenderOptions, Stroke};
use glam::Vec3;

fn data_dir() -> PathBuf {
    if let Ok(d) = std::env::var("DIP_DATA") {
        return PathBuf::from(d);
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for up in ["../shared/data", "../../shared/data"] {
        if root.join(up).is_dir() {
            return root.join(up);
        }
    }
    panic!("shared data not found: set DIP_DATA");
}

/// MRTK `.room`: repeated [i32 vertex count, i32 index count, f32 xyz..., i32 indices...],
/// Unity axes (left-handed, y up) turned into dip's z up: (x, y, z) -> (x, z, y).
fn read_room(path: &Path) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let rd = |at: usize| [b[at], b[at + 1], b[at + 2], b[at + 3]];
    let (mut v, mut f) = (Vec::new(), Vec::new());
    let mut at = 0;
    while at + 8 <= b.len() {
        let nv = i32::from_le_bytes(rd(at)) as usize;
        let ni = i32::from_le_bytes(rd(at + 4)) as usize;
        at += 8;
        let base = v.len() as u32;
        for _ in 0..nv {
            let p = [0, 4, 8].map(|o| f32::from_le_bytes(rd(at + o)));
            v.push(Vec3::new(p[0], p[2], p[1]));
            at += 12;
        }
        for t in 0..ni / 3 {
            let i = [0, 4, 8].map(|o| base + i32::from_le_bytes(rd(at + t * 12 + o)) as u32);
            f.push(i);
        }
        at += ni * 4;
    }
    (v, f)
}

fn uv_sphere(center: Vec3, r: f32, stacks: u32, slices: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut v = Vec::new();
    for i in 0..=stacks {
        let th = std::f32::consts::PI * i as f32 / stacks as f32;
        for j in 0..slices {
            let ph = std::f32::consts::TAU * j as f32 / slices as f32;
            v.push(center + r * Vec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()));
        }
    }
    let mut f = Vec::new();
    for i in 0..stacks {
        for j in 0..slices {
            let (a, b) = (i * slices + j, i * slices + (j + 1) % slices);
            if i != 0 {
                f.push([a, a + slices, b]);
            }
            if i != stacks - 1 {
                f.push([b, a + slices, b + slices]);
            }
        }
    }
    (v, f)
}

fn bench(c: &mut Criterion) {
    let (rv, rf) =
        read_room(&data_dir().join("scenes/mrtk_hololens_office/ExampleSpatialMesh.room"));
    let (lo, hi) = rv
        .iter()
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(a, b), &p| {
            (a.min(p), b.max(p))
        });
    let centre = (lo + hi) * 0.5;
    let body_at = Vec3::new(centre.x, centre.y, lo.z + 0.9);
    let (bv, bf) = uv_sphere(body_at, 0.5, 96, 140);
    eprintln!("room {} triangles, body {} triangles", rf.len(), bf.len());
    let cam = Camera::look_at(
        body_at + Vec3::new(2.5, 3.0, 0.8),
        body_at,
        Vec3::Z,
        Projection::Perspective { fov_y: 1.2 },
    );
    let skeleton: Vec<Vec3> = (0..22)
        .map(|j| body_at + Vec3::new(0.0, 0.0, 0.05 * j as f32 - 0.5))
        .collect();
    let mut g = c.benchmark_group("render_800x600_body27k_room118k");
    g.sample_size(10);
    for ss in [1, 2] {
        g.bench_function(format!("supersample_{ss}"), |b| {
            b.iter(|| {
                let mut cv = Canvas::new(
                    800,
                    600,
                    cam,
                    RenderOptions {
                        supersample: ss,
                        ..RenderOptions::default()
                    },
                );
                cv.draw_mesh(&rv, &rf, [190, 185, 175]).expect("valid room");
                cv.draw_mesh(&bv, &bf, [220, 60, 40]).expect("valid body");
                cv.draw_polyline(&skeleton, Stroke::new([20, 20, 20], 3.0).on_top());
                cv.finish()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
