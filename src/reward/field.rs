//! The scene as the rewards see it: a signed distance field with its gradient, and the floor.
//!
//! [`SceneField`] is the seam between rewards and backends: [`CpuSceneField`] samples a baked
//! [`SdfGrid`]; a Vulkan field implements the same trait; [`BoxRoomField`] is an exact
//! analytic room for tests. Convention: metres, z up, SDF positive in free space.

use glam::Vec3;

use crate::scene::floor::FloorEstimate;
use crate::scene::sdf::SdfGrid;

/// A signed distance field of the room plus its floor height.
pub trait SceneField {
    /// Signed distance at `p` (positive in free space, negative inside geometry).
    fn sdf(&self, p: Vec3) -> f32;

    /// Signed distance and its gradient at `p`.
    fn sdf_grad(&self, p: Vec3) -> (f32, Vec3);

    /// Height (z) of the main floor.
    fn floor_height(&self) -> f32;

    /// Signed distances and gradients for many points (e.g. all markers of all frames).
    ///
    /// # Panics
    /// When `out_d` or `out_g` is shorter than `points`.
    fn sdf_batch(&self, points: &[Vec3], out_d: &mut [f32], out_g: &mut [Vec3]) {
        assert!(out_d.len() >= points.len() && out_g.len() >= points.len());
        for ((p, d), g) in points.iter().zip(out_d.iter_mut()).zip(out_g.iter_mut()) {
            (*d, *g) = self.sdf_grad(*p);
        }
    }
}

/// The CPU field: a baked grid sampled trilinearly (clamped outside; see `scene::sample`).
#[derive(Clone, Debug)]
pub struct CpuSceneField {
    /// The baked grid.
    pub grid: SdfGrid,
    /// Floor height (z).
    pub floor: f32,
}

impl CpuSceneField {
    /// A field from a grid and a floor estimate.
    pub fn new(grid: SdfGrid, floor: &FloorEstimate) -> CpuSceneField {
        CpuSceneField {
            grid,
            floor: floor.height,
        }
    }
}

impl SceneField for CpuSceneField {
    fn sdf(&self, p: Vec3) -> f32 {
        self.grid.sample(p)
    }

    fn sdf_grad(&self, p: Vec3) -> (f32, Vec3) {
        self.grid.sample_grad(p)
    }

    fn floor_height(&self) -> f32 {
        self.floor
    }
}

/// An exact analytic room: the free space is the box `[min, max]` (floor at `min.z`, walls,
/// ceiling); outside it (inside walls, under the floor) the SDF is negative.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxRoomField {
    /// Room interior minimum corner (z = floor).
    pub min: Vec3,
    /// Room interior maximum corner (z = ceiling).
    pub max: Vec3,
}

impl SceneField for BoxRoomField {
    fn sdf(&self, p: Vec3) -> f32 {
        self.sdf_grad(p).0
    }

    /// Exact: minus the box SDF `|max(q, 0)| + min(max_i q_i, 0)`, `q = |p - c| - h`.
    fn sdf_grad(&self, p: Vec3) -> (f32, Vec3) {
        let c = 0.5 * (self.min + self.max);
        let h = 0.5 * (self.max - self.min);
        let r = p - c;
        let q = r.abs() - h;
        let sgn = Vec3::select(r.cmplt(Vec3::ZERO), Vec3::NEG_ONE, Vec3::ONE);
        let outside = q.max(Vec3::ZERO);
        let lo = outside.length();
        if lo > 0.0 {
            // Outside the room box: distance to it, gradient along the outward offset.
            return (-lo, -(outside / lo) * sgn);
        }
        // Inside: distance to the nearest face (largest q); gradient away from that face.
        let ax = if q.x >= q.y && q.x >= q.z {
            0
        } else if q.y >= q.z {
            1
        } else {
            2
        };
        let mut g = Vec3::ZERO;
        g[ax] = -sgn[ax];
        (-q[ax], g)
    }

    fn floor_height(&self) -> f32 {
        self.min.z
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::mesh::{Aabb3, BlockUpdate, RawBlock, Scene};
    use crate::scene::sdf::GridSpec;

    fn room() -> BoxRoomField {
        BoxRoomField {
            min: Vec3::new(0.0, 0.0, 0.0),
            max: Vec3::new(4.0, 3.0, 2.5),
        }
    }

    #[test]
    fn box_room_values_on_known_points() {
        let r = room();
        assert!((r.sdf(Vec3::new(2.0, 1.5, 0.3)) - 0.3).abs() < 1e-6);
        assert!((r.sdf(Vec3::new(2.0, 1.5, -0.1)) + 0.1).abs() < 1e-6);
        assert!((r.sdf(Vec3::new(-0.3, -0.4, 1.0)) + 0.5).abs() < 1e-6);
        assert_eq!(r.sdf_grad(Vec3::new(2.0, 1.5, 0.3)).1, Vec3::Z);
        assert_eq!(r.floor_height(), 0.0);
    }

    #[test]
    fn box_room_gradient_matches_finite_differences() {
        let r = room();
        let eps = 1e-3;
        for p in [
            Vec3::new(1.0, 1.2, 0.4),
            Vec3::new(3.7, 1.0, 1.1),
            Vec3::new(-0.5, 1.0, 1.0),
            Vec3::new(4.3, 3.4, -0.2),
            Vec3::new(2.0, 2.9, 1.5),
        ] {
            let (_, g) = r.sdf_grad(p);
            for ax in 0..3 {
                let mut e = Vec3::ZERO;
                e[ax] = eps;
                let fd = (r.sdf(p + e) - r.sdf(p - e)) / (2.0 * eps);
                assert!(
                    (fd - g[ax]).abs() < 1e-2,
                    "{p} axis {ax}: fd {fd} an {}",
                    g[ax]
                );
            }
        }
    }

    #[test]
    fn batch_default_matches_pointwise() {
        let r = room();
        let pts = [Vec3::new(1.0, 1.0, 1.0), Vec3::new(-1.0, 0.5, 0.2)];
        let mut d = [0.0; 2];
        let mut g = [Vec3::ZERO; 2];
        r.sdf_batch(&pts, &mut d, &mut g);
        for i in 0..2 {
            assert_eq!((d[i], g[i]), r.sdf_grad(pts[i]));
        }
    }

    #[test]
    fn cpu_field_of_a_meshed_floor_and_wall_agrees_with_the_box_room() {
        // A floor quad (up) and a wall quad at x = 0 (facing +x), as a scan would give them.
        let floor = RawBlock {
            id: 0,
            origin: "floor".into(),
            vertices: vec![
                Vec3::new(-1.0, -1.0, 0.0),
                Vec3::new(5.0, -1.0, 0.0),
                Vec3::new(5.0, 4.0, 0.0),
                Vec3::new(-1.0, 4.0, 0.0),
            ],
            indices: vec![0, 1, 2, 0, 2, 3],
        };
        let wall = RawBlock {
            id: 1,
            origin: "wall".into(),
            vertices: vec![
                Vec3::new(0.0, -1.0, -1.0),
                Vec3::new(0.0, 4.0, -1.0),
                Vec3::new(0.0, 4.0, 3.0),
                Vec3::new(0.0, -1.0, 3.0),
            ],
            indices: vec![0, 1, 2, 0, 2, 3],
        };
        let mut sc = Scene::new();
        sc.apply(BlockUpdate::Add(floor)).expect("floor");
        sc.apply(BlockUpdate::Add(wall)).expect("wall");
        let spec = GridSpec::around(
            Aabb3 {
                min: Vec3::new(-0.5, 0.5, -0.5),
                max: Vec3::new(1.5, 2.5, 1.0),
            },
            0.05,
            0.0,
        );
        let f = CpuSceneField {
            grid: SdfGrid::bake(&sc, spec, 0.3),
            floor: 0.0,
        };
        let r = BoxRoomField {
            min: Vec3::new(0.0, -10.0, 0.0),
            max: Vec3::new(10.0, 10.0, 10.0),
        };
        for p in [
            Vec3::new(0.6, 1.0, 0.13),
            Vec3::new(0.12, 1.3, 0.7),
            Vec3::new(0.5, 1.7, -0.04),
            Vec3::new(0.22, 1.1, 0.6),
        ] {
            let (d, g) = f.sdf_grad(p);
            let (dr, gr) = r.sdf_grad(p);
            assert!((d - dr).abs() < 0.01, "{p}: {d} vs {dr}");
            assert!((g - gr).length() < 0.25, "{p}: {g} vs {gr}");
        }
    }
}
