//! Without any Vulkan driver the context reports an error (no crash) and `Auto` selects the
//! CPU path. Its own test binary: it points the Vulkan loader at a driver list that does not
//! exist before any Vulkan call of this process.

use dip::scene::sdf::{GridSpec, SdfGrid};
use dip_runtime::gpu::{BackendChoice, BackendKind, GpuContext, SceneCompute};
use glam::{UVec3, Vec3};

#[test]
fn without_a_vulkan_driver_auto_falls_back_to_the_cpu() {
    // SAFETY: this binary has a single test, so no other thread reads the environment.
    unsafe {
        std::env::set_var("VK_DRIVER_FILES", "/nonexistent/dip_no_driver.json");
        std::env::set_var("VK_ICD_FILENAMES", "/nonexistent/dip_no_driver.json");
    }
    let err = GpuContext::new().expect_err("no driver, no device");
    eprintln!("GpuContext::new without a driver: {err}");
    let spec = GridSpec {
        origin: Vec3::ZERO,
        voxel_size: 0.1,
        dims: UVec3::splat(3),
    };
    let grid = SdfGrid {
        spec,
        tau: 0.1,
        values: vec![0.1; spec.len()],
    };
    let c = SceneCompute::from_grid(grid.clone(), 0.0, BackendChoice::Auto).expect("CPU fallback");
    assert_eq!(c.kind(), &BackendKind::Cpu);
    assert!(SceneCompute::from_grid(grid, 0.0, BackendChoice::Vulkan).is_err());
}
