//! Dense, truncated signed distance grid around the room: CPU bake (the reference for the
//! Vulkan kernel) and incremental re-bake per changed block.
//!
//! # Grid
//! Values live on grid NODES: voxel (i, j, k) holds the SDF at `origin + h * (i, j, k)`,
//! stored x fastest: `index = i + dims.x * (j + dims.y * k)`.
//!
//! # Value
//! `sdf(p) = s * min(d, tau)`, with `d` the exact unsigned distance to the nearest triangle
//! (two-level BVH, [`Scene::closest_point`]) and `s` the angle-weighted pseudo-normal sign of
//! its closest feature (see [`crate::scene::closest`]): negative inside/behind surfaces. A
//! voxel with no triangle within `tau` holds exactly `+tau` ("at least tau from any surface,
//! treated as free space"): the sign is not computed beyond the band, so the interior of thick
//! solids deeper than tau also reads `+tau`. Ties between equidistant triangles keep the one
//! with the smallest (block id, triangle index), so the value does not depend on the
//! traversal order (the bake seeds each query with the previous node's triangle).
//!
//! # Incremental bake
//! A block change can only alter voxels within `tau` of the old or new block geometry, so
//! [`SdfGrid::rebake`] visits the voxels inside `(old box U new box)` grown by `tau` (the
//! query itself only considers triangles within `tau` of each voxel, i.e. those of blocks
//! whose box is within `tau` of that region), and recomputes those whose current |value| does
//! not rule the block out (see `rebake`). Voxels outside are untouched and still exact.

use glam::{UVec3, Vec3};

use super::gpu_layout::GridParams;
use super::mesh::{Aabb3, Changed, Scene};

/// Where the grid is and how fine it is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridSpec {
    /// World position of node (0, 0, 0), metres.
    pub origin: Vec3,
    /// Node spacing, metres (e.g. 0.02 - 0.05).
    pub voxel_size: f32,
    /// Node counts along x, y, z (each >= 2).
    pub dims: UVec3,
}

impl GridSpec {
    /// A grid covering `aabb` grown by `margin` on every side, at spacing `voxel_size`.
    ///
    /// # Panics
    /// When `voxel_size` is not a positive finite number or `aabb` is empty.
    pub fn around(aabb: Aabb3, voxel_size: f32, margin: f32) -> GridSpec {
        assert!(
            voxel_size > 0.0 && voxel_size.is_finite(),
            "voxel size must be positive, got {voxel_size}"
        );
        assert!(!aabb.is_empty(), "grid around an empty box");
        let b = aabb.expanded(margin);
        let n = ((b.size() / voxel_size).ceil().as_uvec3() + UVec3::ONE).max(UVec3::splat(2));
        GridSpec {
            origin: b.min,
            voxel_size,
            dims: n,
        }
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.dims.x as usize * self.dims.y as usize * self.dims.z as usize
    }

    /// True when the grid has no nodes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Linear index of node (i, j, k).
    #[inline]
    pub fn index(&self, i: u32, j: u32, k: u32) -> usize {
        i as usize + self.dims.x as usize * (j as usize + self.dims.y as usize * k as usize)
    }

    /// World position of node (i, j, k).
    #[inline]
    pub fn position(&self, i: u32, j: u32, k: u32) -> Vec3 {
        self.origin + self.voxel_size * Vec3::new(i as f32, j as f32, k as f32)
    }

    /// The box spanned by the nodes.
    pub fn bounds(&self) -> Aabb3 {
        Aabb3 {
            min: self.origin,
            max: self.origin + self.voxel_size * (self.dims - UVec3::ONE).as_vec3(),
        }
    }

    /// Node index range `[lo, hi)` of the nodes inside `b` (clipped to the grid; empty
    /// when `lo >= hi` on some axis).
    pub fn node_range(&self, b: Aabb3) -> (UVec3, UVec3) {
        if b.is_empty() {
            return (UVec3::ZERO, UVec3::ZERO);
        }
        let lo = ((b.min - self.origin) / self.voxel_size).ceil();
        let hi = ((b.max - self.origin) / self.voxel_size).floor() + Vec3::ONE;
        let clamp = |v: Vec3| v.max(Vec3::ZERO).min(self.dims.as_vec3()).as_uvec3();
        (clamp(lo), clamp(hi))
    }

    /// The GPU uniform for baking nodes `[lo, hi)` with band `tau` over `count` records.
    pub fn gpu_params(&self, tau: f32, count: u32, lo: UVec3, hi: UVec3) -> GridParams {
        GridParams {
            origin_h: [self.origin.x, self.origin.y, self.origin.z, self.voxel_size],
            dims_count: [self.dims.x, self.dims.y, self.dims.z, count],
            band: [tau, 0.0, 0.0, 0.0],
            region_min: [lo.x, lo.y, lo.z, 0],
            region_max: [hi.x, hi.y, hi.z, 0],
        }
    }
}

/// The truncated SDF at one point (see the module doc for the definition).
#[inline]
pub fn sdf_value(scene: &Scene, p: Vec3, tau: f32) -> f32 {
    match scene.closest_point(p, tau) {
        Some(h) => h.sign(p) * h.distance.min(tau),
        None => tau,
    }
}

/// A baked grid: spec, band and node values.
#[derive(Clone, Debug, PartialEq)]
pub struct SdfGrid {
    /// Grid placement.
    pub spec: GridSpec,
    /// Truncation band (metres); values are in [-tau, tau].
    pub tau: f32,
    /// Node values, x fastest.
    pub values: Vec<f32>,
}

impl SdfGrid {
    /// Bakes every node on the CPU.
    pub fn bake(scene: &Scene, spec: GridSpec, tau: f32) -> SdfGrid {
        let mut g = SdfGrid {
            spec,
            tau,
            values: vec![tau; spec.len()],
        };
        g.bake_nodes(scene, UVec3::ZERO, spec.dims);
        g
    }

    /// Recomputes nodes `[lo, hi)`; returns how many.
    pub fn bake_nodes(&mut self, scene: &Scene, lo: UVec3, hi: UVec3) -> usize {
        let s = self.spec;
        let tau = self.tau;
        let mut n = 0;
        // The previous node's triangle seeds each query (exact same answer, fewer visits).
        let mut hint = None;
        for k in lo.z..hi.z {
            for j in lo.y..hi.y {
                for i in lo.x..hi.x {
                    let p = s.position(i, j, k);
                    let h = scene.closest_point_hinted(p, tau, hint);
                    self.values[s.index(i, j, k)] = match &h {
                        Some(h) => h.sign(p) * h.distance.min(tau),
                        None => tau,
                    };
                    if let Some(h) = h {
                        hint = Some(h.triangle);
                    }
                    n += 1;
                }
            }
        }
        n
    }

    /// The node range a change can affect: its old U new box grown by tau.
    pub fn affected_range(&self, changed: &Changed) -> (UVec3, UVec3) {
        self.spec.node_range(changed.region().expanded(self.tau))
    }

    /// Re-bakes only the nodes `changed` can affect; `scene` must already hold the change.
    /// Returns the number of nodes recomputed.
    ///
    /// Within the affected range a node is skipped when both the block's old and new boxes are
    /// farther from it than its current |value| (plus 1e-5 m of slack for rounding): then its
    /// nearest triangle was not in the block before, and the block's new triangles are farther
    /// than it now, so its value cannot change (the tie rule included).
    pub fn rebake(&mut self, scene: &Scene, changed: &Changed) -> usize {
        let (lo, hi) = self.affected_range(changed);
        if lo.cmpge(hi).any() {
            return 0;
        }
        let s = self.spec;
        let tau = self.tau;
        let (old, new) = (changed.old_aabb, changed.new_aabb);
        let mut n = 0;
        let mut hint = None;
        for k in lo.z..hi.z {
            for j in lo.y..hi.y {
                for i in lo.x..hi.x {
                    let p = s.position(i, j, k);
                    let ix = s.index(i, j, k);
                    let r = self.values[ix].abs() + 1e-5;
                    let r2 = r * r;
                    if old.distance_sq(p) > r2 && new.distance_sq(p) > r2 {
                        continue;
                    }
                    let h = scene.closest_point_hinted(p, tau, hint);
                    self.values[ix] = match &h {
                        Some(h) => h.sign(p) * h.distance.min(tau),
                        None => tau,
                    };
                    if let Some(h) = h {
                        hint = Some(h.triangle);
                    }
                    n += 1;
                }
            }
        }
        n
    }

    /// Value at node (i, j, k).
    #[inline]
    pub fn at(&self, i: u32, j: u32, k: u32) -> f32 {
        self.values[self.spec.index(i, j, k)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::mesh::{BlockUpdate, RawBlock};

    fn lcg(s: &mut u64) -> f32 {
        *s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*s >> 40) as f32) / ((1u64 << 24) as f32)
    }

    pub(crate) fn cube_block(id: u64, lo: Vec3, size: f32) -> RawBlock {
        RawBlock::cube(id, lo, size)
    }

    #[test]
    fn closed_cube_bake_matches_analytic_box_sdf_within_band() {
        let mut sc = Scene::new();
        sc.apply(BlockUpdate::Add(cube_block(0, Vec3::ZERO, 1.0)))
            .expect("cube");
        let tau = 0.3;
        let spec = GridSpec::around(sc.aabb().expect("box"), 0.1, 0.4);
        let g = SdfGrid::bake(&sc, spec, tau);
        let (c, h) = (Vec3::splat(0.5), Vec3::splat(0.5));
        for k in 0..spec.dims.z {
            for j in 0..spec.dims.y {
                for i in 0..spec.dims.x {
                    let p = spec.position(i, j, k);
                    let q = (p - c).abs() - h;
                    let exact = q.max(Vec3::ZERO).length() + q.max_element().min(0.0);
                    // Beyond the band (even deep inside) the grid holds +tau by definition.
                    let want = if exact.abs() > tau { tau } else { exact };
                    assert!(
                        (g.at(i, j, k) - want).abs() < 1e-5,
                        "{p}: {} vs {want}",
                        g.at(i, j, k)
                    );
                }
            }
        }
    }

    #[test]
    fn incremental_rebake_equals_full_bake_after_add_update_remove() {
        let mut s = 5u64;
        let mut sc = Scene::new();
        for id in 0..6 {
            let lo = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) * 3.0;
            sc.apply(BlockUpdate::Add(cube_block(id, lo, 0.3 + lcg(&mut s))))
                .expect("add");
        }
        let tau = 0.25;
        let spec = GridSpec::around(
            Aabb3 {
                min: Vec3::ZERO,
                max: Vec3::splat(4.5),
            },
            0.1,
            0.3,
        );
        let mut g = SdfGrid::bake(&sc, spec, tau);
        let mut updates = vec![
            BlockUpdate::Update(cube_block(2, Vec3::new(1.0, 1.0, 1.0), 0.5)),
            BlockUpdate::Remove(4),
            BlockUpdate::Add(cube_block(9, Vec3::new(2.5, 0.2, 2.0), 0.7)),
        ];
        // Small moves of overlapping blocks (near-ties between blocks, partial skips).
        for id in [0u64, 1, 3, 9] {
            let lo = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) * 0.15 + Vec3::splat(1.2);
            updates.push(BlockUpdate::Update(cube_block(id, lo, 0.6)));
        }
        for u in updates {
            let ch = sc.apply(u).expect("apply");
            let n = g.rebake(&sc, &ch);
            let (lo, hi) = g.affected_range(&ch);
            let visited = ((hi - lo).x * (hi - lo).y * (hi - lo).z) as usize;
            assert!(n > 0 && n <= visited && visited < spec.len());
            let full = SdfGrid::bake(&sc, spec, tau);
            let diff = g
                .values
                .iter()
                .zip(&full.values)
                .filter(|(a, b)| a != b)
                .count();
            assert_eq!(diff, 0, "after {:?}", ch.kind);
        }
    }

    #[test]
    fn too_small_rebake_region_would_be_caught() {
        // Guard for the test above: rebaking only the new box without the tau margin leaves
        // stale nodes, so an equality test with the correct region is meaningful.
        let mut sc = Scene::new();
        sc.apply(BlockUpdate::Add(cube_block(0, Vec3::ZERO, 1.0)))
            .expect("add");
        let spec = GridSpec::around(sc.aabb().expect("box"), 0.1, 0.5);
        let mut g = SdfGrid::bake(&sc, spec, 0.3);
        let ch = sc
            .apply(BlockUpdate::Update(cube_block(0, Vec3::splat(0.2), 1.0)))
            .expect("up");
        let (lo, hi) = spec.node_range(ch.region());
        g.bake_nodes(&sc, lo, hi);
        let full = SdfGrid::bake(&sc, spec, 0.3);
        assert!(g.values != full.values);
    }

    #[test]
    fn node_range_covers_exactly_the_nodes_inside_the_box() {
        let spec = GridSpec {
            origin: Vec3::ZERO,
            voxel_size: 0.5,
            dims: UVec3::splat(10),
        };
        let (lo, hi) = spec.node_range(Aabb3 {
            min: Vec3::splat(0.6),
            max: Vec3::splat(1.5),
        });
        assert_eq!(lo, UVec3::splat(2));
        assert_eq!(hi, UVec3::splat(4));
        let (lo, hi) = spec.node_range(Aabb3 {
            min: Vec3::splat(-3.0),
            max: Vec3::splat(30.0),
        });
        assert_eq!((lo, hi), (UVec3::ZERO, UVec3::splat(10)));
    }
}
