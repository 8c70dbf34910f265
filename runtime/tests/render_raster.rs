//! Rasteriser behaviour: coverage, depth order, clipping, camera conventions, strokes, PNG.

use dip_runtime::render::{
    Camera, Canvas, Image, Light, MeshRef, Projection, RenderError, RenderOptions, SkeletonRef,
    Stroke, front_side_views, grid, skeleton_segments,
};
use glam::Vec3;

const BG: [u8; 3] = [255, 255, 255];

fn opts(ss: u32) -> RenderOptions {
    RenderOptions {
        supersample: ss,
        background: BG,
        light: Light::default(),
        cull_back_faces: false,
    }
}

/// Axis-aligned box as 8 vertices and 12 triangles (counter-clockwise seen from outside).
fn cuboid(min: Vec3, max: Vec3) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let v = (0..8)
        .map(|i| {
            Vec3::new(
                if i & 1 == 0 { min.x } else { max.x },
                if i & 2 == 0 { min.y } else { max.y },
                if i & 4 == 0 { min.z } else { max.z },
            )
        })
        .collect();
    let f = vec![
        [0, 2, 1],
        [1, 2, 3], // z min
        [4, 5, 6],
        [5, 7, 6], // z max
        [0, 1, 4],
        [1, 5, 4], // y min
        [2, 6, 3],
        [3, 6, 7], // y max
        [0, 4, 2],
        [2, 4, 6], // x min
        [1, 3, 5],
        [3, 7, 5], // x max
    ];
    (v, f)
}

/// Quad in the plane y = `y`, spanning x, z in [-s, s], wound counter-clockwise seen from +y.
fn quad_y(y: f32, s: f32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let v = vec![
        Vec3::new(-s, y, -s),
        Vec3::new(s, y, -s),
        Vec3::new(s, y, s),
        Vec3::new(-s, y, s),
    ];
    (v, vec![[0, 2, 1], [0, 3, 2]])
}

fn coverage(cam: Camera, w: u32, h: u32, v: &[Vec3], f: &[[u32; 3]]) -> usize {
    let mut c = Canvas::new(w, h, cam, opts(1));
    c.draw_mesh(v, f, [10, 10, 10]).expect("valid mesh");
    let n = c.finish().count_not(BG);
    eprintln!("COVERAGE {n}");
    n
}

#[test]
fn unit_cube_face_on_orthographic_covers_its_area() {
    let (v, f) = cuboid(Vec3::splat(-0.5), Vec3::splat(0.5));
    let cam = Camera::front(Vec3::ZERO, 5.0, Projection::Orthographic { height: 2.0 });
    // 200 px per metre: the unit square is 200 x 200 pixels.
    let n = coverage(cam, 400, 400, &v, &f);
    assert!((n as f64 - 40_000.0).abs() <= 400.0, "covered {n}");
}

#[test]
fn unit_cube_along_diagonal_covers_a_hexagon_of_area_sqrt3() {
    let (v, f) = cuboid(Vec3::splat(-0.5), Vec3::splat(0.5));
    let cam = Camera::look_at(
        Vec3::splat(3.0),
        Vec3::ZERO,
        Vec3::Z,
        Projection::Orthographic { height: 2.0 },
    );
    let n = coverage(cam, 400, 400, &v, &f) as f64;
    let expected = 3f64.sqrt() * 200.0 * 200.0;
    assert!(
        (n - expected).abs() / expected < 0.01,
        "covered {n}, expected {expected}"
    );
}

#[test]
fn unit_cube_face_on_perspective_covers_its_projected_front_face() {
    let (v, f) = cuboid(Vec3::splat(-0.5), Vec3::splat(0.5));
    let fov = 40f32.to_radians();
    let cam = Camera::front(Vec3::ZERO, 5.0, Projection::Perspective { fov_y: fov });
    let n = coverage(cam, 400, 400, &v, &f) as f64;
    // The front face at depth 4.5 bounds the silhouette: side = focal * 1 / 4.5.
    let focal = 200.0 / (fov as f64 / 2.0).tan();
    let side = focal / 4.5;
    let expected = side * side;
    assert!(
        (n - expected).abs() / expected < 0.02,
        "covered {n}, expected {expected}"
    );
}

#[test]
fn near_red_quad_occludes_far_blue_quad_in_either_draw_order() {
    let cam = Camera::front(Vec3::ZERO, 5.0, Projection::Perspective { fov_y: 0.8 });
    let (near, nf) = quad_y(1.0, 0.5);
    let (far, ff) = quad_y(-1.0, 1.5);
    let light = Light {
        direction: Vec3::Y,
        ambient: 1.0,
        diffuse: 0.0,
    };
    for red_first in [false, true] {
        let mut c = Canvas::new(200, 200, cam, RenderOptions { light, ..opts(1) });
        if red_first {
            c.draw_mesh(&near, &nf, [255, 0, 0]).expect("valid");
            c.draw_mesh(&far, &ff, [0, 0, 255]).expect("valid");
        } else {
            c.draw_mesh(&far, &ff, [0, 0, 255]).expect("valid");
            c.draw_mesh(&near, &nf, [255, 0, 0]).expect("valid");
        }
        let img = c.finish();
        assert_eq!(
            img.pixel(100, 100),
            Some([255, 0, 0, 255]),
            "red_first={red_first}"
        );
        // Outside the small near quad the far one shows: at x = 0.9 m (screen left of centre).
        let (x, y) = cam
            .project(Vec3::new(0.9, -1.0, 0.0), 200, 200)
            .expect("in front");
        assert_eq!(
            img.pixel(x as u32, y as u32),
            Some([0, 0, 255, 255]),
            "red_first={red_first}"
        );
    }
}

#[test]
fn front_view_looks_from_plus_y_with_z_up_and_body_right_on_image_left() {
    let cam = Camera::front(Vec3::ZERO, 3.0, Projection::Perspective { fov_y: 1.0 });
    assert!((cam.forward - Vec3::NEG_Y).length() < 1e-6);
    assert!((cam.up - Vec3::Z).length() < 1e-6);
    let (w, h) = (200, 100);
    let (xr, _) = cam
        .project(Vec3::new(0.5, 0.0, 0.0), w, h)
        .expect("visible");
    let (_, yu) = cam
        .project(Vec3::new(0.0, 0.0, 0.5), w, h)
        .expect("visible");
    assert!(
        xr < 100.0,
        "+x (the body's right) must be on the image's left, got x={xr}"
    );
    assert!(yu < 50.0, "+z must be up on the image, got y={yu}");
    // The body's front face (+y) is what the front view sees.
    let (front, ff) = quad_y(0.3, 0.5);
    let (back, bf) = quad_y(-0.3, 0.5);
    let mut c = Canvas::new(w, h, cam, opts(1));
    c.draw_mesh(&back, &bf, [0, 0, 200]).expect("valid");
    c.draw_mesh(&front, &ff, [200, 0, 0]).expect("valid");
    let p = c.finish().pixel(100, 50).expect("inside");
    assert!(
        p[0] > 0 && p[2] == 0,
        "front view must see the +y face, got {p:?}"
    );
    // Orbit at yaw 0 is the front view.
    let orbit = Camera::orbit(Vec3::ZERO, 0.0, 0.0, 3.0, cam.projection);
    assert!((orbit.eye - cam.eye).length() < 1e-5);
}

#[test]
fn side_view_looks_from_plus_x_with_body_front_on_image_right() {
    let cam = Camera::side(Vec3::ZERO, 3.0, Projection::Orthographic { height: 2.0 });
    assert!((cam.forward - Vec3::NEG_X).length() < 1e-6);
    let (xf, _) = cam
        .project(Vec3::new(0.0, 0.5, 0.0), 100, 100)
        .expect("visible");
    assert!(xf > 50.0, "+y (the front) must be on the right, got {xf}");
    let top = Camera::top(Vec3::ZERO, 3.0, Projection::Orthographic { height: 2.0 });
    let (x, y) = top
        .project(Vec3::new(0.5, 0.5, 0.0), 100, 100)
        .expect("visible");
    assert!(
        x > 50.0 && y < 50.0,
        "top view: +x right, +y up, got ({x}, {y})"
    );
}

#[test]
fn ortho_fit_frames_the_whole_box() {
    let (v, f) = cuboid(Vec3::new(-0.2, -0.1, 0.0), Vec3::new(0.2, 0.1, 1.8));
    let cam = Camera::ortho_fit(
        Vec3::new(-0.2, -0.1, 0.0),
        Vec3::new(0.2, 0.1, 1.8),
        Vec3::NEG_Y,
        Vec3::Z,
        1.0,
        0.05,
    );
    let img = {
        let mut c = Canvas::new(100, 100, cam, opts(1));
        c.draw_mesh(&v, &f, [0, 0, 0]).expect("valid");
        c.finish()
    };
    // Nothing touches the border, and the box spans most of the height.
    for i in 0..100 {
        for (x, y) in [(i, 0), (i, 99), (0, i), (99, i)] {
            assert_eq!(
                img.pixel(x, y),
                Some([255, 255, 255, 255]),
                "border pixel ({x},{y}) covered"
            );
        }
    }
    let rows = (0..100)
        .filter(|&y| (0..100).any(|x| img.pixel(x, y) != Some([255, 255, 255, 255])))
        .count();
    assert!(rows >= 85, "box spans {rows} rows");
}

#[test]
fn floor_through_the_near_plane_is_clipped_not_mirrored() {
    // A huge floor around a camera 1 m above it looking horizontally along +y: vertices behind
    // the eye must be clipped, so nothing of the floor appears above the horizon.
    let s = 50.0;
    let v = [
        Vec3::new(-s, -s, 0.0),
        Vec3::new(s, -s, 0.0),
        Vec3::new(s, s, 0.0),
        Vec3::new(-s, s, 0.0),
    ];
    let f = [[0, 1, 2], [0, 2, 3]];
    let cam = Camera::look_at(
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::new(0.0, 1.0, 1.0),
        Vec3::Z,
        Projection::Perspective { fov_y: 1.2 },
    );
    let mut c = Canvas::new(100, 100, cam, opts(1));
    let drawn = c.draw_mesh(&v, &f, [0, 0, 0]).expect("valid");
    assert!(drawn >= 2, "clipped pieces drawn: {drawn}");
    let img = c.finish();
    let covered = |y: u32| {
        (0..100)
            .filter(|&x| img.pixel(x, y) != Some([255, 255, 255, 255]))
            .count()
    };
    for y in 0..50 {
        assert_eq!(covered(y), 0, "row {y} above the horizon is covered");
    }
    for y in 55..100 {
        assert_eq!(
            covered(y),
            100,
            "row {y} below the horizon is not fully covered"
        );
    }
}

#[test]
fn back_face_culling_drops_only_faces_turned_away() {
    let (v, f) = quad_y(0.0, 0.5); // counter-clockwise seen from +y
    for (from_front, cull, expect) in [
        (true, true, true),
        (false, true, false),
        (false, false, true),
    ] {
        let dist = if from_front { 3.0 } else { -3.0 };
        let cam = Camera::look_at(
            Vec3::new(0.0, dist, 0.0),
            Vec3::ZERO,
            Vec3::Z,
            Projection::Perspective { fov_y: 1.0 },
        );
        let mut c = Canvas::new(
            50,
            50,
            cam,
            RenderOptions {
                cull_back_faces: cull,
                ..opts(1)
            },
        );
        c.draw_mesh(&v, &f, [0, 0, 0]).expect("valid");
        let seen = c.finish().count_not(BG) > 0;
        assert_eq!(seen, expect, "from_front={from_front} cull={cull}");
    }
}

#[test]
fn out_of_range_face_index_is_an_error_and_draws_nothing() {
    let cam = Camera::front(Vec3::ZERO, 3.0, Projection::Perspective { fov_y: 1.0 });
    let mut c = Canvas::new(20, 20, cam, opts(1));
    let v = [Vec3::ZERO, Vec3::X, Vec3::Z];
    let err = c
        .draw_mesh(&v, &[[0, 1, 2], [0, 1, 3]], [0, 0, 0])
        .expect_err("index 3 is out of range");
    assert!(
        matches!(
            err,
            RenderError::IndexOutOfRange {
                element: 1,
                index: 3,
                count: 3
            }
        ),
        "{err}"
    );
    assert_eq!(c.finish().count_not(BG), 0);
    let mut c = Canvas::new(20, 20, cam, opts(1));
    assert!(
        c.draw_segments(&v, &[[0, 7]], Stroke::new([0, 0, 0], 1.0))
            .is_err()
    );
}

#[test]
fn non_finite_vertices_are_skipped() {
    let cam = Camera::front(Vec3::ZERO, 3.0, Projection::Perspective { fov_y: 1.0 });
    let mut c = Canvas::new(20, 20, cam, opts(1));
    let v = [
        Vec3::ZERO,
        Vec3::new(f32::NAN, 0.0, 0.0),
        Vec3::Z,
        Vec3::new(0.3, 0.0, f32::INFINITY),
    ];
    assert_eq!(
        c.draw_mesh(&v, &[[0, 1, 2], [0, 2, 3]], [0, 0, 0])
            .expect("valid indices"),
        0
    );
    c.draw_points(&v[1..2], Stroke::new([0, 0, 0], 3.0));
    c.draw_line(v[0], v[1], Stroke::new([0, 0, 0], 3.0));
    assert_eq!(c.finish().count_not(BG), 0);
}

#[test]
fn points_are_hidden_behind_surfaces_unless_drawn_on_top() {
    let cam = Camera::front(Vec3::ZERO, 5.0, Projection::Perspective { fov_y: 0.8 });
    let (wall, wf) = quad_y(0.0, 1.0);
    let behind = [Vec3::new(0.0, -0.5, 0.0)];
    let on_wall = [Vec3::new(0.3, 0.0, 0.3)];
    let mut c = Canvas::new(100, 100, cam, opts(1));
    c.draw_mesh(&wall, &wf, [100, 100, 100]).expect("valid");
    c.draw_points(&behind, Stroke::new([255, 0, 0], 5.0));
    c.draw_points(&on_wall, Stroke::new([0, 255, 0], 5.0));
    let img = c.to_image();
    assert_ne!(
        img.pixel(50, 50),
        Some([255, 0, 0, 255]),
        "point behind the wall is visible"
    );
    let (x, y) = cam.project(on_wall[0], 100, 100).expect("visible");
    assert_eq!(
        img.pixel(x as u32, y as u32),
        Some([0, 255, 0, 255]),
        "point on the wall is hidden by it"
    );
    c.draw_points(&behind, Stroke::new([255, 0, 0], 5.0).on_top());
    assert_eq!(c.finish().pixel(50, 50), Some([255, 0, 0, 255]));
}

#[test]
fn lines_cover_their_midpoint_with_the_requested_width() {
    let cam = Camera::front(Vec3::ZERO, 5.0, Projection::Orthographic { height: 2.0 });
    let mut c = Canvas::new(100, 100, cam, opts(1));
    // A horizontal line across the image at z = 0, 6 px wide.
    c.draw_line(
        Vec3::new(-0.8, 0.0, 0.0),
        Vec3::new(0.8, 0.0, 0.0),
        Stroke::new([0, 0, 0], 6.0),
    );
    let img = c.finish();
    let col: Vec<bool> = (0..100)
        .map(|y| img.pixel(50, y) != Some([255, 255, 255, 255]))
        .collect();
    let thick = col.iter().filter(|&&b| b).count();
    assert!((5..=7).contains(&thick), "line is {thick} px thick");
    assert!(col[50] || col[49]);
    // Polyline through three points touches all three.
    let pts = [
        Vec3::new(-0.5, 0.0, -0.5),
        Vec3::new(0.0, 0.0, 0.5),
        Vec3::new(0.5, 0.0, -0.5),
    ];
    let mut c = Canvas::new(100, 100, cam, opts(1));
    c.draw_polyline(&pts, Stroke::new([0, 0, 0], 3.0));
    let img = c.finish();
    for p in pts {
        let (x, y) = cam.project(p, 100, 100).expect("visible");
        assert_ne!(img.pixel(x as u32, y as u32), Some([255, 255, 255, 255]));
    }
}

#[test]
fn supersampling_blends_edge_pixels() {
    let cam = Camera::front(Vec3::ZERO, 5.0, Projection::Perspective { fov_y: 0.8 });
    let v = [
        Vec3::new(-0.7, 0.0, -0.6),
        Vec3::new(0.8, 0.0, -0.5),
        Vec3::new(0.1, 0.0, 0.9),
    ];
    let light = Light {
        direction: Vec3::Y,
        ambient: 1.0,
        diffuse: 0.0,
    };
    let count_mixed = |ss| {
        let mut c = Canvas::new(80, 80, cam, RenderOptions { light, ..opts(ss) });
        c.draw_mesh(&v, &[[0, 1, 2]], [0, 0, 0]).expect("valid");
        let img = c.finish();
        img.rgba
            .chunks_exact(4)
            .filter(|p| p[0] != 0 && p[0] != 255)
            .count()
    };
    assert_eq!(count_mixed(1), 0);
    assert!(count_mixed(2) > 20, "edges are not anti-aliased");
}

#[test]
fn png_round_trip_gives_the_same_pixels() {
    let (v, f) = cuboid(Vec3::splat(-0.5), Vec3::splat(0.5));
    let cam = Camera::orbit(
        Vec3::ZERO,
        0.6,
        0.4,
        4.0,
        Projection::Perspective { fov_y: 0.7 },
    );
    let mut c = Canvas::new(64, 48, cam, RenderOptions::default());
    c.draw_mesh(&v, &f, [200, 120, 60]).expect("valid");
    let img = c.finish();
    let dir = std::env::temp_dir().join(format!("dip_render_png_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("cube.png");
    img.save_png(&path).expect("written");
    // Decode with the png crate directly.
    let file = std::fs::File::open(&path).expect("exists");
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .expect("png header");
    let mut buf = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut buf).expect("frame");
    assert_eq!((info.width, info.height), (64, 48));
    assert_eq!(info.color_type, png::ColorType::Rgba);
    assert_eq!(&buf[..info.buffer_size()], img.rgba.as_slice());
    assert_eq!(Image::load_png(&path).expect("readable"), img);
    assert_eq!(
        img.encode_png().expect("encodes"),
        std::fs::read(&path).expect("readable")
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn malformed_png_errors_name_the_file() {
    let dir = std::env::temp_dir().join(format!("dip_render_badpng_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let bytes = Image::new(8, 8, [1, 2, 3]).encode_png().expect("encodes");
    let truncated = dir.join("truncated.png");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).expect("written");
    let err = Image::load_png(&truncated).expect_err("truncated");
    assert!(
        matches!(err, RenderError::PngDecode { .. }) && err.to_string().contains("truncated.png"),
        "{err}"
    );
    let garbage = dir.join("garbage.png");
    std::fs::write(&garbage, b"not a png at all").expect("written");
    let err = Image::load_png(&garbage).expect_err("garbage");
    assert!(err.to_string().contains("garbage.png"), "{err}");
    let missing = dir.join("missing.png");
    let err = Image::load_png(&missing).expect_err("missing");
    assert!(
        matches!(err, RenderError::Io { .. }) && err.to_string().contains("missing.png"),
        "{err}"
    );
    let err = Image::new(4, 4, [0, 0, 0])
        .save_png(dir.join("no_such_dir").join("x.png"))
        .expect_err("no dir");
    assert!(err.to_string().contains("no_such_dir"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn grid_places_tiles_and_labels() {
    let a = Image::new(30, 20, [255, 0, 0]);
    let b = Image::new(30, 20, [0, 255, 0]);
    let c = Image::new(30, 20, [0, 0, 255]);
    let g = grid(&[a, b, c], 2, &["", "", ""], 2, [0, 0, 0]);
    assert_eq!((g.w, g.h), (2 * 30 + 3 * 2, 2 * 20 + 3 * 2));
    assert_eq!(g.pixel(2, 2), Some([255, 0, 0, 255]));
    assert_eq!(g.pixel(2 + 30 + 2, 2), Some([0, 255, 0, 255]));
    assert_eq!(g.pixel(2, 2 + 20 + 2), Some([0, 0, 255, 255]));
    assert_eq!(g.pixel(0, 0), Some([0, 0, 0, 255]));
    let big = Image::new(80, 40, [255, 255, 255]);
    let labelled = grid(std::slice::from_ref(&big), 1, &["T 12"], 0, [0, 0, 0]);
    assert_ne!(labelled, big, "label drew nothing");
}

#[test]
fn text_stays_inside_its_measured_box() {
    let text = "FRONT 01\nside: 2.5";
    let (tw, th) = Image::text_size(text, 2);
    let mut img = Image::new(tw + 20, th + 20, [255, 255, 255]);
    img.draw_text(10, 10, text, [0, 0, 0], 2);
    let mut inked = 0;
    for y in 0..img.h {
        for x in 0..img.w {
            if img.pixel(x, y) != Some([255, 255, 255, 255]) {
                inked += 1;
                assert!(
                    (10..10 + tw).contains(&x) && (10..10 + th).contains(&y),
                    "ink at ({x},{y}) outside the box"
                );
            }
        }
    }
    assert!(inked > 100, "only {inked} pixels inked");
    // Distinct glyphs draw distinct patterns.
    let draw = |s: &str| {
        let mut i = Image::new(6, 7, [255, 255, 255]);
        i.draw_text(0, 0, s, [0, 0, 0], 1);
        i
    };
    assert_ne!(draw("0"), draw("8"));
    assert_ne!(draw("1"), draw("7"));
}

#[test]
fn skeleton_segments_join_each_joint_to_its_parent() {
    assert_eq!(
        skeleton_segments(&[-1, 0, 0, 1]),
        vec![[0, 1], [0, 2], [1, 3]]
    );
}

#[test]
fn front_side_views_frame_a_tall_box_with_its_skeleton_in_both_tiles() {
    // A 0.4 wide (x), 0.2 deep (y), 1.8 tall box: narrower from the side than from the front.
    let (v, f) = cuboid(Vec3::new(-0.2, -0.1, 0.0), Vec3::new(0.2, 0.1, 1.8));
    let joints = [
        Vec3::new(0.0, 0.0, 0.9),
        Vec3::new(0.0, 0.0, 1.6),
        Vec3::new(0.15, 0.0, 0.1),
    ];
    let parents = [-1i8, 0, 0];
    let mesh = MeshRef {
        vertices: &v,
        faces: &f,
        color: [128, 128, 128],
    };
    let skel = SkeletonRef {
        joints: &joints,
        parents: &parents,
    };
    let img = front_side_views(&[mesh], Some(skel), 100, 200, opts(1)).expect("valid");
    assert_eq!((img.w, img.h), (2 * 100 + 3 * 4, 200 + 2 * 4));
    let tile_width = |x0: u32| {
        let row = 4 + 100; // mid height of the tile
        (x0..x0 + 100)
            .filter(|&x| img.pixel(x, row) != Some([255, 255, 255, 255]))
            .count()
    };
    let (front, side) = (tile_width(4), tile_width(108));
    assert!(
        front > side + 5,
        "front view {front} px should be wider than side {side} px"
    );
    let has = |x0: u32, rgb: [u8; 3]| {
        (x0..x0 + 100)
            .any(|x| (4..204).any(|y| img.pixel(x, y).map(|p| p[..3] == rgb) == Some(true)))
    };
    for x0 in [4, 108] {
        assert!(has(x0, [30, 60, 200]), "bones missing in tile at {x0}");
        assert!(has(x0, [200, 30, 30]), "joints missing in tile at {x0}");
    }
    let bad = [-1i8, 5, 0];
    assert!(
        front_side_views(
            &[mesh],
            Some(SkeletonRef {
                joints: &joints,
                parents: &bad
            }),
            50,
            50,
            opts(1)
        )
        .is_ok()
    );
}

#[test]
fn look_at_with_up_parallel_to_the_view_still_gives_an_orthonormal_basis() {
    let cam = Camera::look_at(
        Vec3::new(0.0, 0.0, 5.0),
        Vec3::ZERO,
        Vec3::Z,
        Projection::Orthographic { height: 2.0 },
    );
    for v in [cam.forward, cam.right, cam.up] {
        assert!(v.is_finite() && (v.length() - 1.0).abs() < 1e-5, "{v}");
    }
    assert!(cam.forward.dot(cam.right).abs() < 1e-6 && cam.forward.dot(cam.up).abs() < 1e-6);
    assert!(cam.project(Vec3::ZERO, 10, 10).is_some());
}

#[test]
fn face_colours_colour_each_face_and_must_match_the_face_count() {
    let cam = Camera::front(Vec3::ZERO, 5.0, Projection::Orthographic { height: 2.0 });
    // Two triangles split along a diagonal, 1 m x 1 m at 50 px/m: 2500 pixels, each exactly
    // once (the top-left rule leaves no gap or overlap on the shared edge).
    let (v, f) = quad_y(0.0, 0.5);
    let light = Light {
        direction: Vec3::Y,
        ambient: 1.0,
        diffuse: 0.0,
    };
    let mut c = Canvas::new(100, 100, cam, RenderOptions { light, ..opts(1) });
    c.draw_mesh_face_colors(&v, &f, &[[255, 0, 0], [0, 0, 255]])
        .expect("one colour per face");
    let img = c.finish();
    let reds = img
        .rgba
        .chunks_exact(4)
        .filter(|p| p[..3] == [255, 0, 0])
        .count();
    let blues = img
        .rgba
        .chunks_exact(4)
        .filter(|p| p[..3] == [0, 0, 255])
        .count();
    assert!(
        reds > 1000 && blues > 1000 && reds + blues == 2500,
        "red {reds} blue {blues}"
    );
    let mut c = Canvas::new(10, 10, cam, opts(1));
    let err = c
        .draw_mesh_face_colors(&v, &f, &[[0, 0, 0]])
        .expect_err("one colour for two faces");
    assert!(
        matches!(
            err,
            RenderError::LengthMismatch {
                expected: 2,
                got: 1,
                ..
            }
        ),
        "{err}"
    );
}
