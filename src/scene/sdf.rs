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
//! traversal order.
//!
//! # Bake order
//! The CPU bake is triangle-driven ("scatter"): every triangle whose box grown by tau touches
//! the nodes being baked is tested against the nodes of that grown box only (box and plane
//! distance lower bounds reject most pairs before the exact closest point), in (block id,
//! index) order, each node keeping the first strictly smaller squared distance. That is the
//! same lexicographic minimum [`Scene::closest_point`] returns, bit for bit (tested), at a
//! cost proportional to the band volume around the surface instead of one BVH query per node.
//!
//! # Incremental bake
//! A block change can only alter voxels within `tau` of the old or new block geometry, so
//! [`SdfGrid::rebake`] visits the voxels inside `(old box U new box)` grown by `tau` (the
//! query itself only considers triangles within `tau` of each voxel, i.e. those of blocks
//! whose box is within `tau` of that region), and recomputes those whose current |value| does
//! not rule the block out: first by the block's boxes, then (when the change is the scene's
//! latest, [`Scene::replaced_block`]) by the old and new block triangles themselves. Each
//! recomputed node starts from an optimistic bound (its old |value| plus a quarter voxel),
//! widened for the nodes that find no triangle within it. Voxels outside are untouched and
//! still exact; the result equals a full bake bit for bit (tested).
//!
//! # Threads
//! Bakes split the node range into z slabs of about equal work, one thread each (all
//! available cores by default; [`SdfGrid::rebake_with_threads`] picks); a node depends only
//! on the triangles, so the values do not depend on the split.

use glam::{UVec3, Vec3};

use super::closest::closest_point_on_triangle;
use super::gpu_layout::{GridParams, TriangleRecord};
use super::mesh::{Aabb3, Block, ChangeKind, Changed, Scene};

/// "No triangle within the band" in the per-node winner scratch.
const NONE: u32 = u32::MAX;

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
        self.scatter_bake(scene, lo, hi, None, bake_threads(), MIN_PAIRS_PER_THREAD)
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
    /// than it now, so its value cannot change (the tie rule included). When `changed` is the
    /// scene's latest change the same test is then made with the block's old and new
    /// triangles (`refine_need`), which skips most of the rest. Uses all available cores.
    pub fn rebake(&mut self, scene: &Scene, changed: &Changed) -> usize {
        self.rebake_with_threads(scene, changed, bake_threads())
    }

    /// [`SdfGrid::rebake`] on at most `threads` threads (1: on the caller's thread only).
    /// The result does not depend on `threads`.
    pub fn rebake_with_threads(
        &mut self,
        scene: &Scene,
        changed: &Changed,
        threads: usize,
    ) -> usize {
        let Some(mut need) = self.need_mask(changed) else {
            return 0;
        };
        let (lo, hi) = self.affected_range(changed);
        self.refine_need(scene, changed, lo, hi, &mut need, threads);
        // Optimistic bound per needed node: its old distance plus a quarter voxel (and
        // rounding slack): right when its nearest triangle was not in the block, and when the
        // block moved away from it by less than that. A node with no triangle within its
        // bound is scanned again with a wider one (see `scatter_bake`), so the bound changes
        // the speed only.
        let (s, tau) = (self.spec, self.tau);
        let mut init = Vec::with_capacity(need.len());
        let mut li = 0;
        for k in lo.z..hi.z {
            for j in lo.y..hi.y {
                let row = s.index(0, j, k);
                for i in lo.x..hi.x {
                    init.push(if need[li] {
                        let r = self.values[row + i as usize].abs() * (1.0 + 1e-6)
                            + 1e-5
                            + REBAKE_SLACK_VOXELS * s.voxel_size;
                        (r * r).min(tau * tau)
                    } else {
                        -1.0
                    });
                    li += 1;
                }
            }
        }
        self.scatter_bake(scene, lo, hi, Some(init), threads, MIN_PAIRS_PER_THREAD)
    }

    /// Narrows `need` (the box test of `need_mask`) with the block's actual triangles, when
    /// `changed` is the scene's latest change and its old version is known
    /// ([`Scene::replaced_block`]; an add has none): a node stays needed only when some
    /// triangle of the old or the new version is within its current |value| (+1e-5 m).
    /// Otherwise its nearest triangle was not in the block, and none of the block's new
    /// triangles is as close, so its value (winner, tie rule and sign) cannot change. The
    /// distances are computed exactly as the bake computes them, and the 1e-5 m margin
    /// covers the rounding of |value| and of the lower bounds.
    fn refine_need(
        &self,
        scene: &Scene,
        changed: &Changed,
        lo: UVec3,
        hi: UVec3,
        need: &mut [bool],
        threads: usize,
    ) {
        if changed.revision != scene.revision() {
            return;
        }
        let old = match changed.kind {
            ChangeKind::Added => None,
            _ => match scene.replaced_block(changed) {
                Some(b) => Some(b),
                None => return,
            },
        };
        let blocks = old.into_iter().chain(scene.block(changed.block));
        let (s, tau) = (self.spec, self.tau);
        let cands = candidates(blocks, &s, tau, lo, hi);
        let mut d2 = Vec::with_capacity(need.len());
        let mut li = 0;
        for k in lo.z..hi.z {
            for j in lo.y..hi.y {
                let row = s.index(0, j, k);
                for i in lo.x..hi.x {
                    d2.push(if need[li] {
                        let r = self.values[row + i as usize].abs() + 1e-5;
                        r * r
                    } else {
                        -1.0
                    });
                    li += 1;
                }
            }
        }
        let mut win = vec![NONE; need.len()];
        let cuts = slab_cuts(&cands, lo, hi - lo, threads, MIN_PAIRS_PER_THREAD);
        let ctx = Ctx::new(s, tau, lo, hi, &cands);
        run_slabs(
            &ctx,
            &cuts,
            &mut d2,
            &mut win,
            &mut [],
            0,
            |ctx, z0, z1, d, r, _| {
                ctx.scan(z0, z1, (ctx.lo.with_z(z0), ctx.hi.with_z(z1)), d, r, true);
                0
            },
        );
        for (n, w) in need.iter_mut().zip(&win) {
            *n = *w != NONE;
        }
    }

    /// The pre-optimisation re-bake (one thread, every node of each triangle's grown box
    /// visited): the same values as [`SdfGrid::rebake`], kept as the bench's "before" row
    /// and as a test oracle.
    pub fn rebake_reference(&mut self, scene: &Scene, changed: &Changed) -> usize {
        let (lo, hi) = self.affected_range(changed);
        match self.need_mask(changed) {
            Some(need) => self.scatter_bake_reference(scene, lo, hi, Some(&need)),
            None => 0,
        }
    }

    /// The nodes of the affected range (local index, x fastest) that `rebake` recomputes;
    /// None when the range is empty.
    fn need_mask(&self, changed: &Changed) -> Option<Vec<bool>> {
        let (lo, hi) = self.affected_range(changed);
        if lo.cmpge(hi).any() {
            return None;
        }
        let s = self.spec;
        let (old, new) = (changed.old_aabb, changed.new_aabb);
        let ext = hi - lo;
        let mut need = Vec::with_capacity(ext.x as usize * ext.y as usize * ext.z as usize);
        for k in lo.z..hi.z {
            for j in lo.y..hi.y {
                for i in lo.x..hi.x {
                    let p = s.position(i, j, k);
                    let r = self.values[s.index(i, j, k)].abs() + 1e-5;
                    let r2 = r * r;
                    need.push(old.distance_sq(p) <= r2 || new.distance_sq(p) <= r2);
                }
            }
        }
        Some(need)
    }

    /// Bakes nodes `[lo, hi)` (those with `need[local index]` when given, x fastest within
    /// the region) triangle by triangle; returns the number of nodes written.
    ///
    /// Every triangle whose box grown by tau (and one node, for rounding) touches the region
    /// is visited in (block id, index) order and tested against the nodes of that grown box;
    /// each node keeps the first strictly smaller squared distance (the first one within
    /// tau^2 when it has none), i.e. the lexicographic min of (d^2, [`TriangleId`]) that
    /// [`Scene::closest_point`] returns. A node farther than tau from every triangle lies
    /// outside all grown boxes and keeps `+tau`. The closest point of each node's winner is
    /// recomputed at the end for the pseudo-normal sign.
    ///
    /// `init` (region-local, x fastest; all tau^2 when None) is each node's starting bound
    /// on d^2: -1 for a node not to bake (every box lower bound, >= 0, rejects it), else at
    /// most tau^2. A bound below tau^2 is optimistic: the scan then finds the lexicographic
    /// minimum among the triangles within it, which is the global one whenever any triangle
    /// is within it; a node left with no triangle under an optimistic bound is scanned again
    /// with a wider one (doubled distance plus a voxel, up to tau^2), only against the
    /// triangles near such nodes. So the bound changes the speed only.
    ///
    /// The work is split into z slabs of about equal cost, one per thread (up to
    /// `threads`, and at least `min_pairs` estimated (triangle, node) pairs per thread): a node's value depends only on the triangles, so the slabs are
    /// independent and the result does not depend on the split. Within a slab, a triangle
    /// skips the rows whose (y, z) box distance alone exceeds tau, and the nodes of a row
    /// outside the x interval where its box distance can be within tau (see [`row_span`]);
    /// the nodes it does test go through the same tests, in the same float operations, as a
    /// plain loop over the grown box, so every node keeps the same winner.
    ///
    /// [`TriangleId`]: crate::scene::bvh::TriangleId
    fn scatter_bake(
        &mut self,
        scene: &Scene,
        lo: UVec3,
        hi: UVec3,
        init: Option<Vec<f32>>,
        threads: usize,
        min_pairs: u64,
    ) -> usize {
        let hi = hi.min(self.spec.dims);
        if lo.cmpge(hi).any() {
            return 0;
        }
        let s = self.spec;
        let tau = self.tau;
        let ext = hi - lo;
        let n = ext.x as usize * ext.y as usize * ext.z as usize;
        let mut best_d2 = match init {
            Some(v) => {
                assert_eq!(v.len(), n, "one initial bound per node of the region");
                v
            }
            None => vec![tau * tau; n],
        };
        let mut best_r = vec![NONE; n];
        let cands = candidates(scene.blocks(), &s, tau, lo, hi);
        let cuts = slab_cuts(&cands, lo, ext, threads, min_pairs);
        let ctx = Ctx::new(s, tau, lo, hi, &cands);
        let plane_grid = s.dims.x as usize * s.dims.y as usize;
        let (_, values) = self.values.split_at_mut(lo.z as usize * plane_grid);
        run_slabs(
            &ctx,
            &cuts,
            &mut best_d2,
            &mut best_r,
            values,
            plane_grid,
            |ctx, z0, z1, d2, r, v| ctx.slab(z0, z1, d2, r, v),
        )
    }

    /// The plain loop of [`SdfGrid::scatter_bake`] (one thread, every node of each grown box,
    /// the same tests in the same float operations): the reference it must equal bit for bit.
    ///
    /// Every triangle whose box grown by tau (and one node, for rounding) touches the region
    /// is visited in (block id, index) order and tested against the nodes of that grown box;
    /// each node keeps the first strictly smaller squared distance (the first one within
    /// tau^2 when it has none), i.e. the lexicographic min of (d^2, [`TriangleId`]) that
    /// [`Scene::closest_point`] returns. A node farther than tau from every triangle lies
    /// outside all grown boxes and keeps `+tau`. The closest point of each node's winner is
    /// recomputed at the end for the pseudo-normal sign.
    ///
    /// [`TriangleId`]: crate::scene::bvh::TriangleId
    fn scatter_bake_reference(
        &mut self,
        scene: &Scene,
        lo: UVec3,
        hi: UVec3,
        need: Option<&[bool]>,
    ) -> usize {
        let hi = hi.min(self.spec.dims);
        if lo.cmpge(hi).any() {
            return 0;
        }
        let s = self.spec;
        let tau = self.tau;
        let tau2 = tau * tau;
        let ext = hi - lo;
        let (nx, ny) = (ext.x as usize, ext.y as usize);
        let n = nx * ny * ext.z as usize;
        let mut best_d2 = vec![tau2; n];
        let mut best_r = vec![NONE; n];
        let mut recs: Vec<&TriangleRecord> = Vec::new();
        let region = Aabb3 {
            min: s.position(lo.x, lo.y, lo.z),
            max: s.position(hi.x - 1, hi.y - 1, hi.z - 1),
        };
        let grow = tau + s.voxel_size;
        for b in scene.blocks() {
            if !b.aabb.expanded(grow).intersects(&region) {
                continue;
            }
            for r in &b.records {
                let (a, bb, c) = (r.vertex(0), r.vertex(1), r.vertex(2));
                let (tmin, tmax) = (a.min(bb).min(c), a.max(bb).max(c));
                let (tlo, thi) = s.node_range(
                    Aabb3 {
                        min: tmin,
                        max: tmax,
                    }
                    .expanded(grow),
                );
                let (tlo, thi) = (tlo.max(lo), thi.min(hi));
                if tlo.cmpge(thi).any() {
                    continue;
                }
                let id = recs.len() as u32;
                recs.push(r);
                let nrm = r.normal(0);
                for k in tlo.z..thi.z {
                    for j in tlo.y..thi.y {
                        let row = ((k - lo.z) as usize * ny + (j - lo.y) as usize) * nx;
                        for i in tlo.x..thi.x {
                            let li = row + (i - lo.x) as usize;
                            if need.is_some_and(|m| !m[li]) {
                                continue;
                            }
                            let p = s.position(i, j, k);
                            let bd = best_d2[li];
                            // Lower bounds first: the box distance (as the BVH prunes), then
                            // the plane distance with slack for rounding.
                            let e = (tmin - p).max(p - tmax).max(Vec3::ZERO);
                            if e.length_squared() > bd {
                                continue;
                            }
                            let pd = (p - a).dot(nrm);
                            if pd * pd > bd * 1.0001 + 1e-10 {
                                continue;
                            }
                            let (q, _) = closest_point_on_triangle(p, a, bb, c);
                            let d2 = (p - q).length_squared();
                            if d2 < bd || (best_r[li] == NONE && d2 <= bd) {
                                best_d2[li] = d2;
                                best_r[li] = id;
                            }
                        }
                    }
                }
            }
        }
        let mut written = 0;
        for k in lo.z..hi.z {
            for j in lo.y..hi.y {
                let row = ((k - lo.z) as usize * ny + (j - lo.y) as usize) * nx;
                for i in lo.x..hi.x {
                    let li = row + (i - lo.x) as usize;
                    if need.is_some_and(|m| !m[li]) {
                        continue;
                    }
                    let ix = s.index(i, j, k);
                    self.values[ix] = match best_r[li] {
                        NONE => tau,
                        t => {
                            let p = s.position(i, j, k);
                            let r = recs[t as usize];
                            let (q, f) =
                                closest_point_on_triangle(p, r.vertex(0), r.vertex(1), r.vertex(2));
                            let sign = if (p - q).dot(r.normal(f)) < 0.0 {
                                -1.0
                            } else {
                                1.0
                            };
                            sign * best_d2[li].sqrt().min(tau)
                        }
                    };
                    written += 1;
                }
            }
        }
        written
    }

    /// Value at node (i, j, k).
    #[inline]
    pub fn at(&self, i: u32, j: u32, k: u32) -> f32 {
        self.values[self.spec.index(i, j, k)]
    }
}

/// Threads a bake uses by default: the machine's available parallelism (read once: the
/// query reads cgroup files, tens of microseconds).
pub fn bake_threads() -> usize {
    static N: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *N.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// Below this many (triangle, node) pairs per thread a bake stays on one thread (a thread
/// costs tens of microseconds to start).
const MIN_PAIRS_PER_THREAD: u64 = 200_000;

/// Slab boundaries (region-local planes, from 0 to `ext.z`) at about equal shares of the
/// work, the (x, y) extent of every triangle range crossing each plane: one slab per thread,
/// up to `threads` and at least `min_pairs` estimated pairs each.
fn slab_cuts(
    cands: &[Cand<'_>],
    lo: UVec3,
    ext: UVec3,
    threads: usize,
    min_pairs: u64,
) -> Vec<u32> {
    let mut cost = vec![0u64; ext.z as usize];
    for c in cands {
        let e = c.thi - c.tlo;
        for k in c.tlo.z..c.thi.z {
            cost[(k - lo.z) as usize] += u64::from(e.x) * u64::from(e.y);
        }
    }
    let total: u64 = cost.iter().sum();
    let threads = threads
        .max(1)
        .min(ext.z as usize)
        .min((total / min_pairs.max(1)).max(1) as usize);
    let mut cuts = vec![0u32];
    let mut acc = 0u64;
    for (z, &c) in cost.iter().enumerate() {
        acc += c;
        let share = total * cuts.len() as u64 / threads as u64;
        if cuts.len() < threads && acc >= share && z + 1 < ext.z as usize {
            cuts.push(z as u32 + 1);
        }
    }
    cuts.push(ext.z);
    cuts
}

/// Runs `f` on every slab of `cuts`, each on its own thread but the first (on the
/// caller's): `d2` / `win` are carved into the slabs' region-local planes, `values` (the
/// grid from the region's first plane on; may be empty with `plane_grid` 0) into their
/// grid planes. Returns the sum of `f`'s results.
fn run_slabs<F>(
    ctx: &Ctx<'_>,
    cuts: &[u32],
    d2: &mut [f32],
    win: &mut [u32],
    values: &mut [f32],
    plane_grid: usize,
    f: F,
) -> usize
where
    F: Fn(&Ctx<'_>, u32, u32, &mut [f32], &mut [u32], &mut [f32]) -> usize + Sync,
{
    let plane_local = (ctx.hi.x - ctx.lo.x) as usize * (ctx.hi.y - ctx.lo.y) as usize;
    let z = ctx.lo.z;
    let mut slabs = Vec::with_capacity(cuts.len() - 1);
    let (mut d2_rest, mut r_rest, mut v_rest) = (d2, win, values);
    for w in cuts.windows(2) {
        let planes = (w[1] - w[0]) as usize;
        let (d, dr) = d2_rest.split_at_mut(planes * plane_local);
        let (r, rr) = r_rest.split_at_mut(planes * plane_local);
        let (v, vr) = v_rest.split_at_mut(planes * plane_grid);
        (d2_rest, r_rest, v_rest) = (dr, rr, vr);
        slabs.push((z + w[0], z + w[1], d, r, v));
    }
    let f = &f;
    std::thread::scope(|sc| {
        let mut it = slabs.into_iter();
        let Some((z0, z1, d, r, v)) = it.next() else {
            return 0;
        };
        let handles: Vec<_> = it
            .map(|(z0, z1, d, r, v)| sc.spawn(move || f(ctx, z0, z1, d, r, v)))
            .collect();
        let mut n = f(ctx, z0, z1, d, r, v);
        for h in handles {
            n += h.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
        }
        n
    })
}

/// [`GridSpec::node_range`] of the box `[min, max]` (non-empty, finite), with floor and
/// ceil by integer truncation (exact below 2^31 nodes; no libm call per triangle).
#[inline]
fn node_range_fast(s: &GridSpec, min: Vec3, max: Vec3) -> (UVec3, UVec3) {
    let lo = (min - s.origin) / s.voxel_size;
    let hi = (max - s.origin) / s.voxel_size;
    let dims = s.dims.as_vec3();
    let ceil = |v: f32| {
        let t = v as i32 as f32;
        if t < v { t + 1.0 } else { t }
    };
    let floor = |v: f32| {
        let t = v as i32 as f32;
        if t > v { t - 1.0 } else { t }
    };
    let clamp = |v: f32, d: f32| if v > 0.0 { if v < d { v } else { d } } else { 0.0 } as u32;
    (
        UVec3::new(
            clamp(ceil(lo.x), dims.x),
            clamp(ceil(lo.y), dims.y),
            clamp(ceil(lo.z), dims.z),
        ),
        UVec3::new(
            clamp(floor(hi.x) + 1.0, dims.x),
            clamp(floor(hi.y) + 1.0, dims.y),
            clamp(floor(hi.z) + 1.0, dims.z),
        ),
    )
}

/// One triangle of a scatter bake: its corners, face normal, box and node range (the
/// box grown by tau + one node, clipped to the region being baked).
struct Cand<'a> {
    rec: &'a TriangleRecord,
    a: Vec3,
    b: Vec3,
    c: Vec3,
    nrm: Vec3,
    tmin: Vec3,
    tmax: Vec3,
    tlo: UVec3,
    thi: UVec3,
}

/// The triangles whose grown box touches nodes `[lo, hi)`, in (block id, index) order: the
/// position in this list is the tie-break id.
fn candidates<'a>(
    blocks: impl Iterator<Item = &'a Block>,
    s: &GridSpec,
    tau: f32,
    lo: UVec3,
    hi: UVec3,
) -> Vec<Cand<'a>> {
    let region = Aabb3 {
        min: s.position(lo.x, lo.y, lo.z),
        max: s.position(hi.x - 1, hi.y - 1, hi.z - 1),
    };
    let grow = tau + s.voxel_size;
    let mut out = Vec::new();
    for blk in blocks {
        if !blk.aabb.expanded(grow).intersects(&region) {
            continue;
        }
        for r in &blk.records {
            let (a, b, c) = (r.vertex(0), r.vertex(1), r.vertex(2));
            let (tmin, tmax) = (a.min(b).min(c), a.max(b).max(c));
            let (tlo, thi) = node_range_fast(s, tmin - Vec3::splat(grow), tmax + Vec3::splat(grow));
            let (tlo, thi) = (tlo.max(lo), thi.min(hi));
            if tlo.cmpge(thi).any() {
                continue;
            }
            out.push(Cand {
                rec: r,
                a,
                b,
                c,
                nrm: r.normal(0),
                tmin,
                tmax,
                tlo,
                thi,
            });
        }
    }
    out
}

/// `max(max(lo - p, p - hi), 0)`, the per-axis box distance, with the comparisons of glam's
/// `Vec3::max` (so it has the bits of `(tmin - p).max(p - tmax).max(Vec3::ZERO)`).
#[inline(always)]
fn axis_gap(lo: f32, hi: f32, p: f32) -> f32 {
    let (l, h) = (lo - p, p - hi);
    let m = if l > h { l } else { h };
    if m > 0.0 { m } else { 0.0 }
}

/// What every slab of one scatter bake shares.
struct Ctx<'a> {
    s: GridSpec,
    tau: f32,
    lo: UVec3,
    hi: UVec3,
    cands: &'a [Cand<'a>],
    /// x coordinate of every node column of the region (`origin.x + h * i`, the bits of
    /// `GridSpec::position`), padded by `LANES` so a full lane group can always be read.
    px: Vec<f32>,
}

/// The plane, row and tile maxima of a scan's bounds are refreshed (one pass over the
/// slab) once the (triangle, row) visits since the last refresh, times LANES, exceed this
/// many times the slab's node count, and the bounds lowered since exceed the node count
/// over this: so refreshing costs a small fraction of the scan, and is skipped where the
/// bounds hardly move (a re-bake starting from tight bounds).
const ROW_MAX_REFRESH: usize = 8;

/// The optimistic bound of a re-baked node is its old |value| plus this many voxels (see
/// `rebake_with_threads`).
const REBAKE_SLACK_VOXELS: f32 = 0.25;

/// Nodes of a row tested at once by the box lower bound.
const LANES: usize = 16;

impl<'a> Ctx<'a> {
    fn new(s: GridSpec, tau: f32, lo: UVec3, hi: UVec3, cands: &'a [Cand<'a>]) -> Ctx<'a> {
        Ctx {
            s,
            tau,
            lo,
            hi,
            cands,
            px: (lo.x..hi.x + LANES as u32)
                .map(|i| s.origin.x + s.voxel_size * i as f32)
                .collect(),
        }
    }

    /// Bakes grid planes `[z0, z1)` of the region: `d2` / `win` are the slab's part of the
    /// scratch (region-local, x fastest), `values` the grid's planes `z0..z1`. Returns the
    /// number of nodes written.
    fn slab(&self, z0: u32, z1: u32, d2: &mut [f32], win: &mut [u32], values: &mut [f32]) -> usize {
        // Only the triangles whose range meets the box of the nodes to bake.
        let (lo, ext) = (self.lo, self.hi - self.lo);
        let (mut a, mut b) = (UVec3::MAX, UVec3::ZERO);
        for (li, _) in d2.iter().enumerate().filter(|(_, d)| **d >= 0.0) {
            let (nx, ny) = (ext.x as usize, ext.y as usize);
            let u = UVec3::new(
                (li % nx) as u32,
                ((li / nx) % ny) as u32,
                (li / (nx * ny)) as u32,
            ) + lo.with_z(z0);
            (a, b) = (a.min(u), b.max(u + UVec3::ONE));
        }
        if a.cmpge(b).any() {
            return 0;
        }
        let mut only = (a, b);
        let mut written = 0;
        loop {
            self.scan(z0, z1, only, d2, win, false);
            let (w, retry) = self.finish(z0, z1, d2, win, values);
            written += w;
            match retry {
                Some(r) => only = r,
                None => return written,
            }
        }
    }

    /// The triangle loop over slab planes `[z0, z1)`, for the triangles whose node range
    /// meets `only` (a node box holding every node still to bake). With `any`, a node only
    /// needs some triangle within its bound (its winner is then one such, not the nearest).
    ///
    /// Skipping: the largest bound of each plane, row and tile (LANES nodes of a row,
    /// aligned to the region; -1 where nothing is to bake) is kept; a plane, row or tile
    /// whose box distance to the triangle (a lower bound of every node's, rounding being
    /// monotone) exceeds it cannot hold a node passing the box test, and is skipped whole.
    /// Bounds only shrink, so stale maxima are still upper bounds; they are refreshed now
    /// and then (ROW_MAX_REFRESH).
    fn scan(
        &self,
        z0: u32,
        z1: u32,
        only: (UVec3, UVec3),
        d2: &mut [f32],
        win: &mut [u32],
        any: bool,
    ) {
        let (s, lo, hi) = (&self.s, self.lo, self.hi);
        let (o, h) = (s.origin, s.voxel_size);
        let ext = hi - lo;
        let (nx, ny) = (ext.x as usize, ext.y as usize);
        let nt = nx.div_ceil(LANES);
        let rows = (z1 - z0) as usize * ny;
        let mut tile_max = vec![0.0f32; rows * nt];
        // Padded by one lane group, so LANES rows can always be read at once (the padding
        // is -1: such rows never pass).
        let mut row_max = vec![-1.0f32; rows + LANES];
        let mut ey2s: Vec<f32> = Vec::new();
        let mut plane_max = vec![0.0f32; (z1 - z0) as usize];
        let fmax = |a: f32, b: f32| if b > a { b } else { a };
        let refresh =
            |tile_max: &mut [f32], row_max: &mut [f32], plane_max: &mut [f32], d2: &[f32]| {
                for ((tm, rm), r) in tile_max
                    .chunks_exact_mut(nt)
                    .zip(row_max.iter_mut())
                    .zip(d2.chunks_exact(nx))
                {
                    for (m, t) in tm.iter_mut().zip(r.chunks(LANES)) {
                        // Running maxima per lane (vectorised), then their maximum.
                        let mut acc = [-1.0f32; LANES];
                        for (a, &b) in acc.iter_mut().zip(t) {
                            *a = fmax(*a, b);
                        }
                        *m = acc.iter().fold(-1.0f32, |a, &b| fmax(a, b));
                    }
                    *rm = tm.iter().fold(-1.0f32, |a, &b| fmax(a, b));
                }
                for (pm, r) in plane_max.iter_mut().zip(row_max[..rows].chunks_exact(ny)) {
                    *pm = r.iter().fold(-1.0f32, |a, &b| fmax(a, b));
                }
            };
        // The tile maxima again, tile-major (one padded block of rows per tile), so the
        // rows of one tile column are contiguous for the LANES-rows-at-once test below.
        let rows_p = rows + LANES;
        let mut tile_rows = vec![-1.0f32; nt * rows_p];
        let transpose = |tile_max: &[f32], tile_rows: &mut [f32]| {
            for (r, tm) in tile_max.chunks_exact(nt).enumerate() {
                for (t, &m) in tm.iter().enumerate() {
                    tile_rows[t * rows_p + r] = m;
                }
            }
        };
        refresh(&mut tile_max, &mut row_max, &mut plane_max, d2);
        transpose(&tile_max, &mut tile_rows);
        // Bounds lowered, and (triangle, row) visits, since the last refresh.
        let (mut since, mut visits) = (0usize, 0usize);
        for (id, c) in self.cands.iter().enumerate() {
            if c.tlo.cmpge(only.1).any() || only.0.cmpge(c.thi).any() {
                continue;
            }
            let (ka, kb) = (c.tlo.z.max(z0), c.thi.z.min(z1));
            if ka >= kb {
                continue;
            }
            visits += (kb - ka) as usize * (c.thi.y - c.tlo.y) as usize;
            if visits * LANES > ROW_MAX_REFRESH * d2.len() && since * ROW_MAX_REFRESH > d2.len() {
                refresh(&mut tile_max, &mut row_max, &mut plane_max, d2);
                transpose(&tile_max, &mut tile_rows);
                (since, visits) = (0, 0);
            }
            let first = (c.tlo.x - lo.x) as usize;
            let end = (c.thi.x - lo.x) as usize;
            let (t_first, t_last) = (first / LANES, (end - 1) / LANES);
            // (y) box distance of each row of the range, padded with +inf to whole lane
            // groups (a padded lane never passes).
            let nj = (c.thi.y - c.tlo.y) as usize;
            ey2s.clear();
            ey2s.extend((c.tlo.y..c.thi.y).map(|j| {
                let g = axis_gap(c.tmin.y, c.tmax.y, o.y + h * j as f32);
                g * g
            }));
            ey2s.resize(nj.div_ceil(LANES) * LANES, f32::INFINITY);
            for k in ka..kb {
                let pz = o.z + h * k as f32;
                let gz = axis_gap(c.tmin.z, c.tmax.z, pz);
                let ez2 = gz * gz;
                if ez2 > plane_max[(k - z0) as usize] {
                    continue;
                }
                let tz = (pz - c.a.z) * c.nrm.z;
                let r0 = (k - z0) as usize * ny + (c.tlo.y - lo.y) as usize;
                for jc in (0..nj).step_by(LANES) {
                    // Rows whose (y, z) box distance is within their maximum, LANES at once:
                    // (gx^2 + ey2) + ez2 >= ey2 + ez2 for every node of a row.
                    // A range within two tiles is tested against those tiles' maxima only.
                    let mut rm = 0u32;
                    let rs = r0 + jc..r0 + jc + LANES;
                    let (ma, mb) = if t_last - t_first <= 1 {
                        (
                            &tile_rows[t_first * rows_p..][rs.clone()],
                            &tile_rows[t_last * rows_p..][rs],
                        )
                    } else {
                        (&row_max[rs.clone()], &row_max[rs])
                    };
                    if let (Ok(e), Ok(ma), Ok(mb)) = (
                        <&[f32; LANES]>::try_from(&ey2s[jc..jc + LANES]),
                        <&[f32; LANES]>::try_from(ma),
                        <&[f32; LANES]>::try_from(mb),
                    ) {
                        for t in 0..LANES {
                            let m = if ma[t] > mb[t] { ma[t] } else { mb[t] };
                            rm |= u32::from(e[t] + ez2 <= m) << t;
                        }
                    }
                    while rm != 0 {
                        let jt = rm.trailing_zeros() as usize;
                        rm &= rm - 1;
                        let (j, ey2) = (c.tlo.y + (jc + jt) as u32, ey2s[jc + jt]);
                        let py = o.y + h * j as f32;
                        let r = r0 + jc + jt;
                        let ty = (py - c.a.y) * c.nrm.y;
                        let row = r * nx;
                        for tile in first / LANES..end.div_ceil(LANES) {
                            let xb = tile * LANES;
                            // Box distance to the tile's x interval: at most each node's gx.
                            let (pf, pl) = (self.px[xb], self.px[xb + LANES - 1]);
                            let tg = {
                                let (l, r) = (c.tmin.x - pl, pf - c.tmax.x);
                                let m = if l > r { l } else { r };
                                if m > 0.0 { m } else { 0.0 }
                            };
                            if (tg * tg + ey2) + ez2 > tile_max[r * nt + tile] {
                                continue;
                            }
                            let b = row + xb;
                            // Box lower bound of LANES nodes at once (branch-free, vectorised);
                            // lanes outside the triangle's range are masked off below.
                            let mut m = match (
                                <&[f32; LANES]>::try_from(d2.get(b..b + LANES).unwrap_or(&[])),
                                <&[f32; LANES]>::try_from(&self.px[xb..xb + LANES]),
                            ) {
                                (Ok(bd), Ok(px)) => {
                                    let mut m = 0u32;
                                    for t in 0..LANES {
                                        let gx = axis_gap(c.tmin.x, c.tmax.x, px[t]);
                                        m |= u32::from((gx * gx + ey2) + ez2 <= bd[t]) << t;
                                    }
                                    m
                                }
                                _ => {
                                    let mut m = 0u32;
                                    for t in 0..(nx - xb).min(LANES) {
                                        let gx = axis_gap(c.tmin.x, c.tmax.x, self.px[xb + t]);
                                        m |= u32::from((gx * gx + ey2) + ez2 <= d2[b + t]) << t;
                                    }
                                    m
                                }
                            };
                            let (t_lo, t_hi) = (first.max(xb) - xb, end.min(xb + LANES) - xb);
                            m &= (u32::MAX >> (32 - t_hi)) & !((1u32 << t_lo) - 1);
                            while m != 0 {
                                let t = m.trailing_zeros() as usize;
                                m &= m - 1;
                                let li = b + t;
                                let bd = d2[li];
                                let px = self.px[xb + t];
                                // Then the plane distance, with slack for rounding.
                                let pd = ((px - c.a.x) * c.nrm.x + ty) + tz;
                                if pd * pd > bd * 1.0001 + 1e-10 {
                                    continue;
                                }
                                let p = Vec3::new(px, py, pz);
                                let (q, _) = closest_point_on_triangle(p, c.a, c.b, c.c);
                                let dd = (p - q).length_squared();
                                if dd < bd || (win[li] == NONE && dd <= bd) {
                                    // With `any` the first triangle within the bound is
                                    // enough: -1 takes the node out of the scan.
                                    d2[li] = if any { -1.0 } else { dd };
                                    win[li] = id as u32;
                                    since += 1;
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    /// Writes the values of the slab's baked nodes and marks them done (-1). A node whose
    /// optimistic bound held no triangle gets a wider bound instead (tau^2 at most), for
    /// another scan: returns the nodes written and the node box of those left, if any.
    fn finish(
        &self,
        z0: u32,
        z1: u32,
        d2: &mut [f32],
        win: &mut [u32],
        values: &mut [f32],
    ) -> (usize, Option<(UVec3, UVec3)>) {
        let (s, lo, hi) = (&self.s, self.lo, self.hi);
        let tau2 = self.tau * self.tau;
        let ext = hi - lo;
        let (nx, ny) = (ext.x as usize, ext.y as usize);
        let (mut rlo, mut rhi) = (UVec3::MAX, UVec3::ZERO);
        let mut written = 0;
        for k in z0..z1 {
            for j in lo.y..hi.y {
                let row = ((k - z0) as usize * ny + (j - lo.y) as usize) * nx;
                for i in lo.x..hi.x {
                    let li = row + (i - lo.x) as usize;
                    let bd = d2[li];
                    if bd < 0.0 {
                        continue;
                    }
                    let t = win[li];
                    if t == NONE && bd < tau2 {
                        // Widen the bound (at least doubling the distance, so a node needs
                        // a few rounds at most) and scan again.
                        let r = 2.0 * bd.sqrt() + s.voxel_size;
                        d2[li] = (r * r).min(tau2);
                        let u = UVec3::new(i, j, k);
                        (rlo, rhi) = (rlo.min(u), rhi.max(u + UVec3::ONE));
                        continue;
                    }
                    let ix = s.index(i, j, k - z0);
                    values[ix] = if t == NONE {
                        self.tau
                    } else {
                        let p = s.position(i, j, k);
                        let c = &self.cands[t as usize];
                        let (q, f) = closest_point_on_triangle(p, c.a, c.b, c.c);
                        let sign = if (p - q).dot(c.rec.normal(f)) < 0.0 {
                            -1.0
                        } else {
                            1.0
                        };
                        sign * bd.sqrt().min(self.tau)
                    };
                    d2[li] = -1.0;
                    written += 1;
                }
            }
        }
        (written, (rlo.cmplt(rhi).all()).then_some((rlo, rhi)))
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
    fn scatter_bake_equals_the_per_node_bvh_query_on_random_triangles() {
        // Random small triangles in three blocks (ties across blocks, oblique planes): every
        // node equals sdf_value, the BVH closest-point query, bit for bit.
        let mut s = 21u64;
        let mut sc = Scene::new();
        for id in 0..3u64 {
            let mut vertices = Vec::new();
            let mut indices = Vec::new();
            for t in 0..60u32 {
                let c = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) * 1.5;
                for _ in 0..3 {
                    vertices
                        .push(c + (Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) - 0.5) * 0.3);
                }
                indices.extend([3 * t, 3 * t + 1, 3 * t + 2]);
            }
            sc.apply(BlockUpdate::Add(RawBlock {
                id,
                origin: "random".into(),
                vertices,
                indices,
            }))
            .expect("add");
        }
        let tau = 0.15;
        let spec = GridSpec::around(sc.aabb().expect("box"), 0.06, 0.2);
        let g = SdfGrid::bake(&sc, spec, tau);
        let (mut inside, mut band) = (0, 0);
        for k in 0..spec.dims.z {
            for j in 0..spec.dims.y {
                for i in 0..spec.dims.x {
                    let want = sdf_value(&sc, spec.position(i, j, k), tau);
                    assert_eq!(g.at(i, j, k), want, "node ({i}, {j}, {k})");
                    inside += usize::from(want < 0.0);
                    band += usize::from(want.abs() < tau);
                }
            }
        }
        assert!(
            inside > 100 && band > 1000,
            "{inside} inside, {band} in band"
        );
    }

    #[test]
    fn scatter_bake_equals_the_bvh_query_around_the_largest_hololens_block() {
        let Some(path) = crate::scene::load::shared_data_path(
            "scenes/mrtk_hololens_office/ExampleSpatialMesh.room",
        ) else {
            eprintln!("skipped: shared data not found");
            return;
        };
        let raw = crate::scene::room::load_room(&path).expect("load");
        let (sc, errs) = Scene::from_blocks(raw);
        assert!(errs.is_empty(), "{errs:?}");
        let big = sc
            .blocks()
            .max_by_key(|b| b.records.len())
            .expect("a block");
        let tau = 0.1;
        let spec = GridSpec::around(sc.aabb().expect("box"), 0.05, tau);
        let mut g = SdfGrid {
            spec,
            tau,
            values: vec![f32::NAN; spec.len()],
        };
        let (lo, hi) = spec.node_range(big.aabb.expanded(tau));
        let n = g.bake_nodes(&sc, lo, hi);
        let mut band = 0;
        for k in lo.z..hi.z {
            for j in lo.y..hi.y {
                for i in lo.x..hi.x {
                    let want = sdf_value(&sc, spec.position(i, j, k), tau);
                    assert_eq!(g.at(i, j, k), want, "node ({i}, {j}, {k})");
                    band += usize::from(want.abs() < tau);
                }
            }
        }
        assert!(n > 1000 && band > 1000, "{n} nodes, {band} in band");
    }

    #[test]
    fn sliced_threaded_bounded_scatter_bake_equals_the_plain_reference_loop() {
        // Random triangles of mixed sizes (a few large ones spanning many rows) in four
        // blocks: the lane masks, the row skipping, every z-slab split (1 to 7 threads, no
        // minimum work per thread) and optimistic starting bounds (rescanned when too small)
        // give the plain loop's values bit for bit, on the whole grid, on a sub-range, and
        // with a need mask.
        let mut s = 77u64;
        let mut sc = Scene::new();
        for id in 0..4u64 {
            let mut vertices = Vec::new();
            let mut indices = Vec::new();
            for t in 0..40u32 {
                let c = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) * 1.5;
                let size = if t % 13 == 0 { 1.2 } else { 0.2 };
                for _ in 0..3 {
                    vertices
                        .push(c + (Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) - 0.5) * size);
                }
                indices.extend([3 * t, 3 * t + 1, 3 * t + 2]);
            }
            sc.apply(BlockUpdate::Add(RawBlock {
                id,
                origin: "random".into(),
                vertices,
                indices,
            }))
            .expect("add");
        }
        let tau = 0.2;
        let spec = GridSpec::around(sc.aabb().expect("box"), 0.07, 0.25);
        let ext = spec.dims;
        let ranges = [
            (UVec3::ZERO, ext),
            (
                UVec3::new(3, 5, 2),
                UVec3::new(ext.x - 4, ext.y - 1, ext.z - 3),
            ),
        ];
        for (lo, hi) in ranges {
            let e = hi - lo;
            let need: Vec<bool> = (0..e.x * e.y * e.z).map(|_| lcg(&mut s) < 0.6).collect();
            for mask in [None, Some(&need[..])] {
                let mut want = SdfGrid {
                    spec,
                    tau,
                    values: vec![f32::NAN; spec.len()],
                };
                let n_want = want.scatter_bake_reference(&sc, lo, hi, mask);
                assert!(n_want > 1000);
                // Starting bounds: tau^2 (or -1 where masked off); then random optimistic
                // ones, many too small (no triangle within: those nodes are rescanned).
                let plain: Vec<f32> = (0..need.len())
                    .map(|li| match mask {
                        Some(m) if !m[li] => -1.0,
                        _ => tau * tau,
                    })
                    .collect();
                let optimistic: Vec<f32> = plain
                    .iter()
                    .map(|&b| if b < 0.0 { b } else { b * lcg(&mut s).powi(3) })
                    .collect();
                for (threads, init) in [1, 2, 3, 7]
                    .into_iter()
                    .flat_map(|t| [(t, plain.clone()), (t, optimistic.clone())])
                {
                    let mut got = SdfGrid {
                        spec,
                        tau,
                        values: vec![f32::NAN; spec.len()],
                    };
                    let n = got.scatter_bake(&sc, lo, hi, Some(init), threads, 0);
                    assert_eq!(n, n_want);
                    let diff = got
                        .values
                        .iter()
                        .zip(&want.values)
                        .filter(|(a, b)| a.to_bits() != b.to_bits())
                        .count();
                    assert_eq!(
                        diff,
                        0,
                        "{threads} threads, range {lo}..{hi}, mask {}",
                        mask.is_some()
                    );
                }
            }
        }
    }

    #[test]
    fn hololens_block_rebake_equals_the_full_bake_for_small_and_large_moves_and_removal() {
        // Block 120 of the real scan moved 1 cm (within the optimistic bound), 20 cm (nodes
        // rescanned with wider bounds), then removed and added back: after each, the
        // re-bake equals a full bake of the grid bit for bit, recomputes fewer nodes than
        // the box test alone (`rebake_reference`, which gives the same values), and the
        // same on one thread as on several.
        let Some(path) = crate::scene::load::shared_data_path(
            "scenes/mrtk_hololens_office/ExampleSpatialMesh.room",
        ) else {
            eprintln!("skipped: shared data not found");
            return;
        };
        let raw = crate::scene::room::load_room(&path).expect("load");
        let block = raw[120].clone();
        let (mut sc, errs) = Scene::from_blocks(raw);
        assert!(errs.is_empty(), "{errs:?}");
        let tau = 0.3;
        let b = sc.block(block.id).expect("block").aabb;
        let spec = GridSpec::around(b, 0.05, 0.8);
        let mut g = SdfGrid::bake(&sc, spec, tau);
        let moved = |dz: f32| {
            let mut m = block.clone();
            for v in &mut m.vertices {
                v.z += dz;
            }
            BlockUpdate::Update(m)
        };
        let updates = [
            moved(0.01),
            moved(0.21),
            BlockUpdate::Remove(block.id),
            BlockUpdate::Add(block.clone()),
        ];
        for u in updates {
            let before = g.clone();
            let ch = sc.apply(u).expect("apply");
            let n = g.rebake(&sc, &ch);
            let mut one = before.clone();
            assert_eq!(one.rebake_with_threads(&sc, &ch, 1), n);
            let mut by_box = before.clone();
            let n_box = by_box.rebake_reference(&sc, &ch);
            assert!(n < n_box, "{:?}: {n} of {n_box}", ch.kind);
            let full = SdfGrid::bake(&sc, spec, tau);
            for (name, got) in [("rebake", &g), ("1 thread", &one), ("box test", &by_box)] {
                let diff = got
                    .values
                    .iter()
                    .zip(&full.values)
                    .filter(|(a, b)| a.to_bits() != b.to_bits())
                    .count();
                assert_eq!(diff, 0, "{name} after {:?}", ch.kind);
            }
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
    fn fast_node_range_equals_node_range() {
        let spec = GridSpec {
            origin: Vec3::new(-3.1, 0.7, -1.3),
            voxel_size: 0.05,
            dims: UVec3::new(90, 70, 50),
        };
        let mut s = 3u64;
        for _ in 0..20_000 {
            let c = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) * 8.0 - 4.0;
            let e = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) * 0.6;
            // Corners on node positions too (exact integers after the division).
            let (min, max) = if lcg(&mut s) < 0.2 {
                let p = spec.position(7, 9, 11);
                (p, p + e)
            } else {
                (c - e, c + e)
            };
            let b = Aabb3 { min, max };
            assert_eq!(
                node_range_fast(&spec, min, max),
                spec.node_range(b),
                "{b:?}"
            );
        }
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
