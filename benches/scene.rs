//! Scene SDF bake on the CPU path, HoloLens office scan (247 blocks, 117,531 triangles).
//!
//! - `full_bake_5cm`: one full CPU bake of the whole scan at 5 cm, tau 0.3 m (its number is
//!   the time from a loaded scene to a complete grid; guards the BVH closest-point cost).
//! - `block_update_rebake_5cm`: apply one block update (block 120 moved 1 cm up) and re-bake
//!   only the nodes it can affect; the target for the faster path is <= 10 ms.
//! - `block_bvh_and_records`: validating + building records/BVH for that block alone.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use dip::scene::load::shared_data_path;
use dip::scene::mesh::{Block, BlockUpdate, RawBlock, Scene};
use dip::scene::room::load_room;
use dip::scene::sdf::{GridSpec, SdfGrid};
use glam::Vec3;

fn bench(c: &mut Criterion) {
    let Some(path) = shared_data_path("scenes/mrtk_hololens_office/ExampleSpatialMesh.room") else {
        eprintln!("skipped: shared data not found");
        return;
    };
    let raw = load_room(&path).expect("load");
    let block: RawBlock = raw[120].clone();
    let (mut scene, errs) = Scene::from_blocks(raw);
    assert!(errs.is_empty());
    let tau = 0.3;
    let spec = GridSpec::around(scene.aabb().expect("box"), 0.05, 0.1);
    eprintln!("grid {:?} = {} nodes", spec.dims, spec.len());
    let mut g = c.benchmark_group("scene");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(20));
    g.bench_function("full_bake_5cm", |b| {
        b.iter(|| black_box(SdfGrid::bake(&scene, spec, tau)))
    });
    let mut grid = SdfGrid::bake(&scene, spec, tau);
    let mut up = 0.0f32;
    let mut nodes = 0;
    g.measurement_time(Duration::from_secs(5));
    g.bench_function("block_update_rebake_5cm", |b| {
        b.iter(|| {
            up = if up == 0.0 { 0.01 } else { 0.0 };
            let mut moved = block.clone();
            for v in &mut moved.vertices {
                *v += Vec3::new(0.0, 0.0, up);
            }
            let ch = scene.apply(BlockUpdate::Update(moved)).expect("update");
            nodes = grid.rebake(&scene, &ch);
            black_box(nodes)
        })
    });
    eprintln!(
        "block 120: {} triangles, rebake touched {nodes} nodes",
        scene.block(120).map_or(0, |b| b.triangles.len())
    );
    g.bench_function("block_bvh_and_records", |b| {
        b.iter(|| black_box(Block::validate(block.clone()).expect("valid")))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
