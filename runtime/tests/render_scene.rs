//! Rendering a real scanned room (ICL-NUIM living room, from ../shared/data) with a sphere,
//! a path and markers: the picture has the floor, the room and the sphere where they belong.

use std::path::{Path, PathBuf};

use dip_runtime::render::{Camera, Canvas, Image, Projection, RenderOptions, Stroke, grid};
use glam::Vec3;

/// Finds the shared data folder: `$DIP_DATA`, or `../shared/data` beside the checkout (or
/// one level further up, for git worktrees).
fn data_dir() -> PathBuf {
    if let Ok(d) = std::env::var("DIP_DATA") {
        return PathBuf::from(d);
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for up in ["../shared/data", "../../shared/data"] {
        let p = root.join(up);
        if p.is_dir() {
            return p;
        }
    }
    panic!("shared data not found: set DIP_DATA or put it at ../shared/data beside the checkout");
}

/// Tiny OBJ reader for tests: `v` and `f` lines (1-based or negative indices, `a/b/c`
/// forms, polygons fanned into triangles); everything else is ignored.
fn read_obj(path: &Path) -> Result<(Vec<Vec3>, Vec<[u32; 3]>), String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let (mut v, mut f) = (Vec::new(), Vec::new());
    for (ln, line) in text.lines().enumerate() {
        let err = |what: &str| format!("{}:{}: {what}", path.display(), ln + 1);
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f32> = it
                    .take(3)
                    .map(|s| s.parse().map_err(|_| err("bad number")))
                    .collect::<Result<_, _>>()?;
                if c.len() != 3 {
                    return Err(err("vertex needs 3 coordinates"));
                }
                v.push(Vec3::new(c[0], c[1], c[2]));
            }
            Some("f") => {
                let mut idx = Vec::new();
                for tok in it {
                    let first = tok.split('/').next().unwrap_or("");
                    let i: i64 = first.parse().map_err(|_| err("bad face index"))?;
                    let i = if i < 0 { v.len() as i64 + i } else { i - 1 };
                    if i < 0 || i as usize >= v.len() {
                        return Err(err("face index out of range"));
                    }
                    idx.push(i as u32);
                }
                if idx.len() < 3 {
                    return Err(err("face needs 3 vertices"));
                }
                for k in 1..idx.len() - 1 {
                    f.push([idx[0], idx[k], idx[k + 1]]);
                }
            }
            _ => {}
        }
    }
    Ok((v, f))
}

/// The ICL living room in the dip world: up axis -Y becomes +z (a rotation of -90 degrees
/// about x: (x, y, z) -> (x, z, -y)), floor moved to z = 0 (its 1st percentile height).
fn living_room() -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let path = data_dir().join("scenes/iclnuim/icl_livingroom_kt2_planeopt.obj");
    let (v, f) = read_obj(&path).unwrap_or_else(|e| panic!("{e}"));
    let mut v: Vec<Vec3> = v.into_iter().map(|p| Vec3::new(p.x, p.z, -p.y)).collect();
    let mut zs: Vec<f32> = v.iter().map(|p| p.z).collect();
    zs.sort_by(f32::total_cmp);
    let floor = zs[zs.len() / 100];
    for p in &mut v {
        p.z -= floor;
    }
    (v, f)
}

/// UV sphere with `stacks * slices * 2` triangles (minus the pole caps' degenerate halves).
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
            let a = i * slices + j;
            let b = i * slices + (j + 1) % slices;
            let (c, d) = (a + slices, b + slices);
            if i != 0 {
                f.push([a, c, b]);
            }
            if i != stacks - 1 {
                f.push([b, c, d]);
            }
        }
    }
    (v, f)
}

fn bounds(v: &[Vec3]) -> (Vec3, Vec3) {
    v.iter()
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &p| {
            (lo.min(p), hi.max(p))
        })
}

const BG: [u8; 3] = [235, 235, 240];
const ROOM: [u8; 3] = [190, 185, 175];
const SPHERE: [u8; 3] = [220, 60, 40];

/// Renders the room, a sphere standing on the floor at the room centre, a path and markers.
fn scene_views(w: u32, h: u32) -> (Vec<Image>, Camera, Vec3) {
    let (rv, rf) = living_room();
    let (lo, hi) = bounds(&rv);
    let c = (lo + hi) * 0.5;
    let ball = Vec3::new(c.x, c.y, 0.35);
    let (sv, sf) = uv_sphere(ball, 0.35, 24, 48);
    let path: Vec<Vec3> = (0..=40)
        .map(|i| {
            let t = i as f32 / 40.0;
            Vec3::new(c.x - 1.5 + 3.0 * t, c.y + 0.8 * (t * 6.0).sin(), 0.02)
        })
        .collect();
    let persp = Camera::look_at(
        Vec3::new(lo.x + 0.4, lo.y + 0.4, 1.7),
        ball,
        Vec3::Z,
        Projection::Perspective {
            fov_y: 70f32.to_radians(),
        },
    );
    let top = Camera::ortho_fit(lo, hi, Vec3::NEG_Z, Vec3::Y, w as f32 / h as f32, 0.02);
    // The top view leaves out the (partial) ceiling: faces entirely above 2 m.
    let no_ceiling: Vec<[u32; 3]> = rf
        .iter()
        .copied()
        .filter(|f| f.iter().any(|&i| rv[i as usize].z < 2.0))
        .collect();
    let mut images = Vec::new();
    for (cam, faces) in [(persp, &rf), (top, &no_ceiling)] {
        let mut cv = Canvas::new(
            w,
            h,
            cam,
            RenderOptions {
                background: BG,
                ..RenderOptions::default()
            },
        );
        cv.draw_mesh(&rv, faces, ROOM).expect("room indices valid");
        cv.draw_mesh(&sv, &sf, SPHERE)
            .expect("sphere indices valid");
        cv.draw_polyline(&path, Stroke::new([30, 90, 200], 3.0));
        cv.draw_points(&path[..1], Stroke::new([20, 160, 60], 10.0).on_top());
        cv.draw_points(&path[40..], Stroke::new([20, 20, 20], 10.0).on_top());
        images.push(cv.finish());
    }
    (images, persp, ball)
}

fn reddish(p: [u8; 4]) -> bool {
    p[0] as i32 > p[1] as i32 + 40 && p[0] as i32 > p[2] as i32 + 40
}

#[test]
fn icl_living_room_obj_loads_with_the_documented_size() {
    let (v, f) = living_room();
    assert_eq!((v.len(), f.len()), (22_112, 41_867));
    let (lo, hi) = bounds(&v);
    let ext = hi - lo;
    // SOURCE.md: 5.00 x 2.51 x 5.18 m with -Y up, i.e. 5.00 wide, 5.18 deep, 2.51 tall here.
    assert!(
        (ext.x - 5.00).abs() < 0.02 && (ext.y - 5.18).abs() < 0.02 && (ext.z - 2.51).abs() < 0.05,
        "extent {ext}"
    );
}

#[test]
fn tiny_obj_reader_reports_file_and_line() {
    let dir = std::env::temp_dir().join(format!("dip_obj_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let p = dir.join("bad.obj");
    std::fs::write(&p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n").expect("written");
    let e = read_obj(&p).expect_err("index 9");
    assert!(e.contains("bad.obj:5"), "{e}");
    std::fs::write(&p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n").expect("written");
    assert_eq!(read_obj(&p).expect("negative indices").1, vec![[0, 1, 2]]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn room_render_shows_floor_walls_and_the_sphere_in_place() {
    let (w, h) = (240, 180);
    let (images, persp, ball) = scene_views(w, h);
    let view = &images[0];
    // Inside the room most of the picture is room; the scan has holes in the floor and a
    // partial ceiling (measured: 0.66 of this view covered).
    let covered = view.count_not(BG) as f64 / (w * h) as f64;
    assert!(covered > 0.55, "room covers {covered:.2} of the view");
    // The sphere is seen where the camera projects its centre, and the floor below it.
    let (x, y) = persp.project(ball, w, h).expect("sphere in front");
    assert!(
        reddish(view.pixel(x as u32, y as u32).expect("inside")),
        "sphere not at its projection"
    );
    let bottom = view.pixel(w / 2, h - 2).expect("inside");
    assert!(
        !reddish(bottom) && bottom[..3] != BG,
        "floor missing below: {bottom:?}"
    );
    // Top view: the room fills the frame, the sphere sits at the centre, seen from above.
    let top = &images[1];
    assert!(
        reddish(top.pixel(w / 2, h / 2).expect("inside")),
        "sphere not at the top view's centre"
    );
    // Framed by ortho_fit: the room's footprint spans the image's full height (it is the
    // limiting side at 4:3) and most of its width. The floor is holey: only part is covered.
    let rows = (0..h)
        .filter(|&y| (0..w).any(|x| top.pixel(x, y).map(|p| p[..3] != BG) == Some(true)))
        .count();
    let cols = (0..w)
        .filter(|&x| (0..h).any(|y| top.pixel(x, y).map(|p| p[..3] != BG) == Some(true)))
        .count();
    assert!(
        rows as f64 > 0.9 * h as f64 && cols as f64 > 0.6 * w as f64,
        "top view spans {cols} x {rows} px"
    );
}

/// Regenerates docs/render_sample.png (run with `--ignored`).
#[test]
#[ignore = "writes docs/render_sample.png"]
fn write_docs_render_sample() {
    let (images, _, _) = scene_views(480, 360);
    let g = grid(
        &images,
        2,
        &["ICL LIVING ROOM", "TOP (ORTHO)"],
        6,
        [255, 255, 255],
    );
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/render_sample.png");
    std::fs::create_dir_all(out.parent().expect("has parent")).expect("docs dir");
    g.save_png(&out).expect("written");
    eprintln!("wrote {} ({} x {})", out.display(), g.w, g.h);
}
