//! Trilinear sampling of an [`SdfGrid`] with its analytic gradient.
//!
//! # Outside the grid
//! The point is clamped to the node box `[origin, origin + h * (dims - 1)]` first: the value is
//! that of the nearest point of the box, and the gradient is the gradient of that clamped
//! function, i.e. its component along every clamped axis is 0 (inside, the trilinear
//! gradient of the cell). Cells are half-open: a point on a node plane uses the cell above it
//! (the last cell on the upper boundary).

use glam::Vec3;

use super::sdf::SdfGrid;

impl SdfGrid {
    /// Trilinear value at `p` (clamped to the grid).
    #[inline]
    pub fn sample(&self, p: Vec3) -> f32 {
        self.sample_grad(p).0
    }

    /// Trilinear value and its exact gradient at `p` (clamped to the grid; see the module doc).
    #[inline]
    pub fn sample_grad(&self, p: Vec3) -> (f32, Vec3) {
        let s = &self.spec;
        let max = (s.dims - glam::UVec3::ONE).as_vec3();
        let u_raw = (p - s.origin) / s.voxel_size;
        let u = u_raw.clamp(Vec3::ZERO, max);
        // Gradient mask: 0 along axes where p is outside (clamped), 1 inside.
        let inside = Vec3::select(
            u_raw.cmplt(Vec3::ZERO) | u_raw.cmpgt(max),
            Vec3::ZERO,
            Vec3::ONE,
        );
        let cell = u.floor().min(max - Vec3::ONE);
        let t = u - cell;
        let c = cell.as_uvec3();
        let v = |di: u32, dj: u32, dk: u32| self.at(c.x + di, c.y + dj, c.z + dk);
        let (c000, c100, c010, c110) = (v(0, 0, 0), v(1, 0, 0), v(0, 1, 0), v(1, 1, 0));
        let (c001, c101, c011, c111) = (v(0, 0, 1), v(1, 0, 1), v(0, 1, 1), v(1, 1, 1));
        // Interpolate along x, then y, then z.
        let c00 = c000 + t.x * (c100 - c000);
        let c10 = c010 + t.x * (c110 - c010);
        let c01 = c001 + t.x * (c101 - c001);
        let c11 = c011 + t.x * (c111 - c011);
        let c0 = c00 + t.y * (c10 - c00);
        let c1 = c01 + t.y * (c11 - c01);
        let value = c0 + t.z * (c1 - c0);
        // d/dt of each factor.
        let dx0 = (c100 - c000) + t.y * ((c110 - c010) - (c100 - c000));
        let dx1 = (c101 - c001) + t.y * ((c111 - c011) - (c101 - c001));
        let dx = dx0 + t.z * (dx1 - dx0);
        let dy = (c10 - c00) + t.z * ((c11 - c01) - (c10 - c00));
        let dz = c1 - c0;
        let grad = Vec3::new(dx, dy, dz) / s.voxel_size * inside;
        (value, grad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::sdf::GridSpec;
    use glam::UVec3;

    fn grid() -> SdfGrid {
        let spec = GridSpec {
            origin: Vec3::new(-1.0, 0.5, 2.0),
            voxel_size: 0.25,
            dims: UVec3::new(6, 5, 7),
        };
        let mut s = 3u64;
        let values = (0..spec.len())
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 40) as f32) / ((1u64 << 24) as f32) - 0.5
            })
            .collect();
        SdfGrid {
            spec,
            tau: 0.5,
            values,
        }
    }

    #[test]
    fn sampling_at_nodes_returns_node_values() {
        let g = grid();
        for (i, j, k) in [(0, 0, 0), (5, 4, 6), (2, 3, 1), (5, 0, 3)] {
            let p = g.spec.position(i, j, k);
            assert!((g.sample(p) - g.at(i, j, k)).abs() < 1e-6);
        }
    }

    #[test]
    fn trilinear_reproduces_a_linear_field_exactly() {
        let mut g = grid();
        let a = Vec3::new(0.3, -0.7, 0.2);
        let spec = g.spec;
        for k in 0..spec.dims.z {
            for j in 0..spec.dims.y {
                for i in 0..spec.dims.x {
                    g.values[spec.index(i, j, k)] = a.dot(spec.position(i, j, k)) + 0.1;
                }
            }
        }
        let p = Vec3::new(-0.4, 1.1, 2.9);
        let (v, gr) = g.sample_grad(p);
        assert!((v - (a.dot(p) + 0.1)).abs() < 1e-5);
        assert!((gr - a).length() < 1e-4);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let g = grid();
        let mut s = 17u64;
        let mut r = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32) / ((1u64 << 24) as f32)
        };
        let b = g.spec.bounds();
        let eps = 1e-3f32;
        let mut checked = 0;
        while checked < 300 {
            let p = b.min + (b.max - b.min) * Vec3::new(r(), r(), r());
            // Skip points within eps of a cell face (the gradient jumps there).
            let u = (p - g.spec.origin) / g.spec.voxel_size;
            let f = u - u.floor();
            if f.min_element() < 0.02 || f.max_element() > 0.98 {
                continue;
            }
            let (_, gr) = g.sample_grad(p);
            for ax in 0..3 {
                let mut e = Vec3::ZERO;
                e[ax] = eps;
                let fd = (g.sample(p + e) - g.sample(p - e)) / (2.0 * eps);
                assert!(
                    (fd - gr[ax]).abs() < 2e-3 * (1.0 + gr[ax].abs()),
                    "axis {ax} fd {fd} an {}",
                    gr[ax]
                );
            }
            checked += 1;
        }
    }

    #[test]
    fn outside_the_grid_is_clamped_with_zero_gradient_along_clamped_axes() {
        let g = grid();
        let b = g.spec.bounds();
        let inside = Vec3::new(b.min.x + 0.3, b.min.y + 0.4, b.min.z + 0.55);
        let outside = Vec3::new(b.min.x - 5.0, inside.y, inside.z);
        let (vi, gi) = g.sample_grad(Vec3::new(b.min.x, inside.y, inside.z));
        let (vo, go) = g.sample_grad(outside);
        assert_eq!(vi, vo);
        assert_eq!(go.x, 0.0);
        assert_eq!((go.y, go.z), (gi.y, gi.z));
        let (vf, gf) = g.sample_grad(b.max + Vec3::splat(3.0));
        let n = g.spec.dims - UVec3::ONE;
        assert!((vf - g.at(n.x, n.y, n.z)).abs() < 1e-6);
        assert_eq!(gf, Vec3::ZERO);
    }
}
