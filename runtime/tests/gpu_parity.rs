//! GPU kernels against their CPU references, on whatever Vulkan device exists (lavapipe on
//! CI). Without a Vulkan device each test prints "skipped: no Vulkan device" and passes.

use dip_runtime::gpu::{GpuContext, GpuGrid, GridDesc, SdfSampler};

fn context() -> Option<GpuContext> {
    match GpuContext::new() {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            eprintln!("skipped: no Vulkan device ({e})");
            None
        }
    }
}

fn lcg(state: &mut u64) -> f32 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 40) as f32) / ((1u64 << 24) as f32)
}

#[test]
fn sampling_reproduces_a_linear_field_and_its_gradient() {
    let Some(mut ctx) = context() else { return };
    let desc = GridDesc {
        origin: [-1.0, 0.5, 2.0],
        h: 0.1,
        dims: [7, 5, 9],
    };
    let a = [0.3f32, -1.2, 0.7];
    let mut values = Vec::with_capacity(desc.len());
    for z in 0..desc.dims[2] {
        for y in 0..desc.dims[1] {
            for x in 0..desc.dims[0] {
                let p = [
                    x as f32 * desc.h + desc.origin[0],
                    y as f32 * desc.h + desc.origin[1],
                    z as f32 * desc.h + desc.origin[2],
                ];
                values.push(a[0] * p[0] + a[1] * p[1] + a[2] * p[2] + 0.25);
            }
        }
    }
    let grid = GpuGrid::from_values(&ctx, desc, &values).unwrap();
    let mut sampler = SdfSampler::new(&ctx).unwrap();
    let mut s = 3u64;
    let points: Vec<[f32; 3]> = (0..500)
        .map(|_| {
            [
                desc.origin[0] + lcg(&mut s) * 0.6,
                desc.origin[1] + lcg(&mut s) * 0.4,
                desc.origin[2] + lcg(&mut s) * 0.8,
            ]
        })
        .collect();
    let mut out = vec![[0.0f32; 4]; points.len()];
    sampler.sample(&mut ctx, &grid, &points, &mut out).unwrap();
    for (p, o) in points.iter().zip(&out) {
        let want = a[0] * p[0] + a[1] * p[1] + a[2] * p[2] + 0.25;
        assert!(
            (o[0] - want).abs() < 1e-5,
            "value {} want {want} at {p:?}",
            o[0]
        );
        for k in 0..3 {
            assert!(
                (o[1 + k] - a[k]).abs() < 1e-3,
                "grad {:?} want {a:?}",
                &o[1..]
            );
        }
    }
}
