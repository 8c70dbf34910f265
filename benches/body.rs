//! Body FK + VJP of one 160-frame clip (the work the rewards do per guidance iteration).
//!
//! `fk_vjp_markers`: forward kinematics of joints and the 67 markers, then the exact VJP back to
//! the 69-D poses. `fk_vjp_mesh`: the same through every body vertex (~13k) per frame. Guards
//! regressions in the per-iteration body cost of DIP guidance (which must stay a small fraction
//! of the denoiser's cost).
use criterion::{Criterion, criterion_group, criterion_main};
use dip::body::fk::{FkGrad, FkState, ForwardKinematics, POSE_DIM, PointSet};
use dip::body::{BodyModel, NUM_JOINTS};
use glam::Vec3;
use std::hint::black_box;

const FRAMES: usize = 160;

fn clip() -> Vec<f32> {
    // A deterministic smooth clip: every rotation a sinusoid of moderate amplitude.
    (0..FRAMES * POSE_DIM)
        .map(|i| {
            let (f, d) = ((i / POSE_DIM) as f32, (i % POSE_DIM) as f32);
            0.4 * (0.05 * f + 0.7 * d).sin()
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let body = BodyModel::embedded();
    let fk = ForwardKinematics::new(body);
    let poses = clip();
    let mut st = FkState::with_capacity(FRAMES);
    let mut grad = FkGrad::with_capacity(FRAMES);
    let mut d_pose = vec![0.0f32; FRAMES * POSE_DIM];
    let nm = fk.markers.len();
    let mut markers = vec![Vec3::ZERO; FRAMES * nm];
    let dj = vec![Vec3::ONE; FRAMES * NUM_JOINTS];
    let dm = vec![Vec3::ONE; FRAMES * nm];
    c.bench_function("fk_vjp_markers_160", |b| {
        b.iter(|| {
            fk.forward(black_box(&poses), &mut st);
            fk.skin_points(&st, &fk.markers, &mut markers);
            fk.vjp(&st, &dj, &dm, &mut grad, &mut d_pose);
            black_box(&d_pose);
        })
    });
    let mesh = PointSet::from_vertices(body, 0..body.vertices.len() as u32);
    let nv = mesh.len();
    let mut verts = vec![Vec3::ZERO; FRAMES * nv];
    let dv = vec![Vec3::ONE; FRAMES * nv];
    c.bench_function("fk_vjp_mesh_160", |b| {
        b.iter(|| {
            fk.forward(black_box(&poses), &mut st);
            fk.skin_points(&st, &mesh, &mut verts);
            grad.reset(FRAMES);
            grad.add_joint_grads(&dj);
            fk.accumulate_points(&st, &mesh, &dv, &mut grad);
            fk.backprop(&st, &mut grad, &mut d_pose);
            black_box(&d_pose);
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
