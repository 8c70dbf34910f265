//! Tests on the real scans in `../shared/data/scenes` (skipped with a message when absent).

use glam::{Vec2, Vec3};

use super::floor::{Cell, FloorParams, estimate_floor};
use super::load::{Axes, shared_data_path};
use super::mesh::Scene;
use super::sdf::{GridSpec, SdfGrid, sdf_value};

fn hololens() -> Option<Scene> {
    let p = shared_data_path("scenes/mrtk_hololens_office/ExampleSpatialMesh.room")?;
    let raw = super::room::load_room(&p).ok()?;
    let (s, errs) = Scene::from_blocks(raw);
    assert!(errs.is_empty(), "{errs:?}");
    Some(s)
}

fn lcg(s: &mut u64) -> f32 {
    *s = s
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*s >> 40) as f32) / ((1u64 << 24) as f32)
}

#[test]
fn hololens_closest_point_is_exact_against_brute_force() {
    let Some(s) = hololens() else {
        eprintln!("skipped: shared data not found");
        return;
    };
    let b = s.aabb().expect("box").expanded(0.5);
    let mut r = 1234u64;
    for _ in 0..60 {
        let p = b.min + b.size() * Vec3::new(lcg(&mut r), lcg(&mut r), lcg(&mut r));
        let h = s.closest_point(p, f32::INFINITY).expect("hit");
        let bf = s.closest_point_brute_force(p).expect("hit");
        assert_eq!(h.distance, bf.distance, "p {p}");
        assert!(((p - h.point).length() - h.distance).abs() < 1e-5);
    }
}

#[test]
fn hololens_floor_and_walkable_area() {
    let Some(s) = hololens() else {
        eprintln!("skipped: shared data not found");
        return;
    };
    let f = estimate_floor(&s, &FloorParams::default()).expect("floor");
    let b = s.aabb().expect("box");
    let w = f.walkable_area();
    eprintln!(
        "hololens floor z = {:.3} (scene z {:.3}..{:.3}), floor area {:.1} m^2, walkable {:.1} m^2 of {:.1} m^2 box",
        f.height,
        b.min.z,
        b.max.z,
        f.floor_area,
        w,
        b.size().x * b.size().y
    );
    // The floor is the large support near the bottom of an office scan, not a desk top.
    assert!(
        f.height - b.min.z < 0.5,
        "floor {} min {}",
        f.height,
        b.min.z
    );
    assert!(f.floor_area > 10.0);
    assert!(w > 5.0 && w < b.size().x * b.size().y);
}

#[test]
fn icl_living_room_floor_and_walkable_area() {
    let Some(p) = shared_data_path("scenes/iclnuim/icl_livingroom_kt2_planeopt.obj") else {
        eprintln!("skipped: shared data not found");
        return;
    };
    let raw = super::obj::load_obj(&p, Axes::NEG_Y_UP).expect("load");
    let (s, errs) = Scene::from_blocks(raw);
    assert!(errs.is_empty());
    let f = estimate_floor(&s, &FloorParams::default()).expect("floor");
    let b = s.aabb().expect("box");
    eprintln!(
        "icl living room floor z = {:.3} (scene z {:.3}..{:.3}), floor area {:.1} m^2, walkable {:.1} m^2",
        f.height,
        b.min.z,
        b.max.z,
        f.floor_area,
        f.walkable_area()
    );
    assert!(f.height - b.min.z < 0.3);
    assert!(f.walkable_area() > 3.0);
}

#[test]
fn hololens_sign_above_and_below_the_floor() {
    let Some(s) = hololens() else {
        eprintln!("skipped: shared data not found");
        return;
    };
    let f = estimate_floor(&s, &FloorParams::default()).expect("floor");
    let tau = 0.3;
    let (mut n, mut above_pos, mut below_neg) = (0, 0, 0);
    for j in 0..f.dims.y {
        for i in 0..f.dims.x {
            let xy = f.origin + f.cell * (Vec2::new(i as f32, j as f32) + 0.5);
            if f.cell_at(xy) != Cell::Walkable {
                continue;
            }
            n += 1;
            if sdf_value(&s, xy.extend(f.height + 0.5), tau) > 0.0 {
                above_pos += 1;
            }
            if sdf_value(&s, xy.extend(f.height - 0.05), tau) < 0.0 {
                below_neg += 1;
            }
        }
    }
    let (fa, fb) = (above_pos as f32 / n as f32, below_neg as f32 / n as f32);
    eprintln!(
        "hololens sign over {n} walkable cells: 0.5 m above floor positive {fa:.4}, 5 cm below negative {fb:.4}"
    );
    assert!(n > 500);
    // Measured 0.9587 / 0.9486: the misses are points under one-sided desk tops (above) and
    // patches of down-facing scan noise at floor level (below); see the report.
    assert!(fa > 0.94, "{fa}");
    assert!(fb > 0.93, "{fb}");
}

#[test]
fn hololens_sign_flips_away_from_surfaces_are_rare() {
    let Some(s) = hololens() else {
        eprintln!("skipped: shared data not found");
        return;
    };
    // Whole scan at 10 cm (about 0.45 M nodes; keeps the test at seconds).
    let h = 0.1;
    let spec = GridSpec::around(s.aabb().expect("box"), h, 0.2);
    let g = SdfGrid::bake(&s, spec, 0.3);
    let (mut pairs, mut flips, mut neg, mut in_band_flips) = (0usize, 0usize, 0usize, 0usize);
    let d = spec.dims;
    for k in 0..d.z {
        for j in 0..d.y {
            for i in 0..d.x {
                let v = g.at(i, j, k);
                if v < 0.0 {
                    neg += 1;
                }
                if v.abs() <= 2.0 * h {
                    continue;
                }
                for (di, dj, dk) in [(1, 0, 0), (0, 1, 0), (0, 0, 1)] {
                    let (a, b, c) = (i + di, j + dj, k + dk);
                    if a >= d.x || b >= d.y || c >= d.z {
                        continue;
                    }
                    let w = g.at(a, b, c);
                    if w.abs() <= 2.0 * h {
                        continue;
                    }
                    pairs += 1;
                    if (v < 0.0) != (w < 0.0) {
                        flips += 1;
                        if v.abs() < 0.3 && w.abs() < 0.3 {
                            in_band_flips += 1;
                        }
                    }
                }
            }
        }
    }
    let frac = flips as f64 / pairs as f64;
    eprintln!(
        "hololens 10 cm grid {:?}: {} nodes, {:.3} negative; neighbour pairs > 2 voxels from surfaces: {pairs}, sign flips {flips} ({frac:.5}), of which both nodes inside the band {in_band_flips} ({:.5})",
        d,
        spec.len(),
        neg as f64 / spec.len() as f64,
        in_band_flips as f64 / pairs as f64
    );
    // Measured 0.0217 (see the report); most flips pair a -band node under a one-sided
    // sheet (desk tops scanned from above only) with a +tau node beyond the band.
    assert!(frac < 0.03, "{frac}");
    assert!((in_band_flips as f64 / pairs as f64) < 0.01);
}

#[test]
#[ignore]
fn diag_sign_failures() {
    let s = hololens().expect("data");
    let f = estimate_floor(&s, &FloorParams::default()).expect("floor");
    let mut hist = std::collections::HashMap::new();
    let mut shown = 0;
    for j in 0..f.dims.y {
        for i in 0..f.dims.x {
            let xy = f.origin + f.cell * (Vec2::new(i as f32, j as f32) + 0.5);
            if f.cell_at(xy) != Cell::Walkable {
                continue;
            }
            for (dz, want_pos) in [(0.5f32, true), (-0.05, false)] {
                let p = xy.extend(f.height + dz);
                let Some(h) = s.closest_point(p, 0.3) else {
                    continue;
                };
                let pos = h.sign(p) > 0.0;
                if pos != want_pos {
                    *hist.entry((dz > 0.0, h.feature)).or_insert(0) += 1;
                    if shown < 12 {
                        shown += 1;
                        eprintln!(
                            "dz {dz} p {p} d {:.3} feat {} q {} face n {} pn {} blk {}",
                            h.distance,
                            h.feature,
                            h.point,
                            h.record.normal(0),
                            h.record.normal(h.feature),
                            h.triangle.block
                        );
                    }
                }
            }
        }
    }
    eprintln!("{hist:?}");
}
