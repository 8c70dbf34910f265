//! Two-level BVH (obvhs `Bvh2`) and an exact closest-point query.
//!
//! Each block owns a `Bvh2` over its triangles, built when the block is validated; the scene
//! keeps a top-level `Bvh2` over the block boxes, rebuilt on every accepted change (a few
//! hundred boxes: microseconds). A block update therefore rebuilds one block BVH and the top
//! level, never the whole scene.
//!
//! obvhs has no closest-point query; [`closest_in_bvh`] is a depth-first traversal over
//! `Bvh2::nodes` / `primitive_indices` with a fixed-size stack of [`STACK_SIZE`] entries
//! (node, squared box distance), visiting the nearer child first and pruning boxes farther
//! than the best distance so far.
//!
//! # Stack overflow policy
//! When a push would overflow the fixed stack, the traversal stops pruning that BVH and falls
//! back to a linear scan of all its primitives (so the answer stays exact), and counts the
//! event in the returned flag; a BVH deeper than `STACK_SIZE` is the only way to get there
//! (obvhs builds are far shallower: depth ~ 2 log2 n).

use std::collections::BTreeMap;
use std::time::Duration;

use glam::{Vec3, Vec3A};
use obvhs::BvhBuildParams;
use obvhs::aabb::Aabb;
use obvhs::bvh2::Bvh2;
use obvhs::bvh2::builder::build_bvh2;

use super::closest::closest_point_on_triangle;
use super::gpu_layout::TriangleRecord;
use super::mesh::{Block, Scene};

/// Entries of the fixed traversal stack.
pub const STACK_SIZE: usize = 64;

fn to_aabb(min: Vec3, max: Vec3) -> Aabb {
    Aabb::new(Vec3A::from(min), Vec3A::from(max))
}

fn box_d2(a: &Aabb, p: Vec3A) -> f32 {
    let d = (a.min - p).max(p - a.max).max(Vec3A::ZERO);
    d.length_squared()
}

/// A block's BVH over its triangle records.
#[derive(Clone, Default)]
pub struct BlockBvh {
    /// The obvhs tree; primitive ids are indices into the block's records.
    pub bvh: Bvh2,
}

impl std::fmt::Debug for BlockBvh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "BlockBvh({} nodes)", self.bvh.nodes.len())
    }
}

impl std::fmt::Debug for TopLevel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "TopLevel({} blocks)", self.ids.len())
    }
}

impl BlockBvh {
    /// Builds the BVH over the records' triangle boxes.
    pub fn build(records: &[TriangleRecord]) -> BlockBvh {
        let boxes: Vec<Aabb> = records
            .iter()
            .map(|r| {
                let (a, b, c) = (r.vertex(0), r.vertex(1), r.vertex(2));
                to_aabb(a.min(b).min(c), a.max(b).max(c))
            })
            .collect();
        if boxes.is_empty() {
            return BlockBvh::default();
        }
        let bvh = build_bvh2(
            &boxes,
            BvhBuildParams::fast_build(),
            &mut Duration::default(),
        );
        BlockBvh { bvh }
    }
}

/// The top-level BVH over block boxes, with the block id of each primitive.
#[derive(Clone, Default)]
pub struct TopLevel {
    /// The obvhs tree over block boxes.
    pub bvh: Bvh2,
    /// Block id of each top-level primitive.
    pub ids: Vec<u64>,
}

impl TopLevel {
    /// Builds the top level over all blocks.
    pub fn build(blocks: &BTreeMap<u64, Block>) -> TopLevel {
        let ids: Vec<u64> = blocks.keys().copied().collect();
        let boxes: Vec<Aabb> = blocks
            .values()
            .map(|b| to_aabb(b.aabb.min, b.aabb.max))
            .collect();
        if boxes.is_empty() {
            return TopLevel::default();
        }
        let bvh = build_bvh2(
            &boxes,
            BvhBuildParams::fast_build(),
            &mut Duration::default(),
        );
        TopLevel { bvh, ids }
    }
}

/// Exact closest primitive in one BVH: calls `visit(prim, &mut best_d2)` for every primitive
/// in a box closer than `best_d2`; `visit` tightens `best_d2`.
///
/// Returns true when the fixed stack overflowed and the linear fallback ran (see the module
/// doc). Ties are resolved by `visit` (keep the first strictly better one).
pub fn closest_in_bvh(
    bvh: &Bvh2,
    p: Vec3,
    best_d2: &mut f32,
    mut visit: impl FnMut(u32, &mut f32),
) -> bool {
    if bvh.nodes.is_empty() {
        return false;
    }
    let pa = Vec3A::from(p);
    let mut stack = [(0u32, 0.0f32); STACK_SIZE];
    let mut sp = 1usize;
    stack[0] = (0, box_d2(bvh.nodes[0].aabb(), pa));
    while sp > 0 {
        sp -= 1;
        let (ni, nd) = stack[sp];
        if nd > *best_d2 {
            continue;
        }
        let node = &bvh.nodes[ni as usize];
        if node.is_leaf() {
            let s = node.first_index as usize;
            for &prim in &bvh.primitive_indices[s..s + node.prim_count as usize] {
                visit(prim, best_d2);
            }
            continue;
        }
        let c0 = node.first_index;
        let c1 = c0 + 1;
        let d0 = box_d2(bvh.nodes[c0 as usize].aabb(), pa);
        let d1 = box_d2(bvh.nodes[c1 as usize].aabb(), pa);
        // Push the farther child first so the nearer one is popped next.
        let (near, dn, far, df) = if d0 <= d1 {
            (c0, d0, c1, d1)
        } else {
            (c1, d1, c0, d0)
        };
        for (c, d) in [(far, df), (near, dn)] {
            if d <= *best_d2 {
                if sp == STACK_SIZE {
                    // Overflow: exact linear fallback over every primitive of this BVH.
                    for i in 0..bvh.primitive_indices.len() {
                        visit(bvh.primitive_indices[i], best_d2);
                    }
                    return true;
                }
                stack[sp] = (c, d);
                sp += 1;
            }
        }
    }
    false
}

/// A triangle in the scene: block id and index into that block's triangles/records.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TriangleId {
    /// Block id.
    pub block: u64,
    /// Triangle index within the block.
    pub index: u32,
}

/// The result of a closest-point query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosestHit {
    /// Unsigned distance.
    pub distance: f32,
    /// The closest surface point.
    pub point: Vec3,
    /// The triangle it lies on.
    pub triangle: TriangleId,
    /// Feature code (0 face, 1 + k edge k, 4 + k vertex k); see `closest::Feature`.
    pub feature: u32,
    /// The triangle's record (vertices and pseudo-normals).
    pub record: TriangleRecord,
}

impl ClosestHit {
    /// The pseudo-normal sign of `p` relative to this hit: -1 inside, +1 outside (0 dot = +1).
    pub fn sign(&self, p: Vec3) -> f32 {
        if (p - self.point).dot(self.record.normal(self.feature)) < 0.0 {
            -1.0
        } else {
            1.0
        }
    }
}

impl Scene {
    /// Exact closest surface point to `p` within `max_dist` (use `f32::INFINITY` for no limit).
    ///
    /// Returns None when no triangle is within `max_dist` (or the scene is empty). The answer
    /// is the lexicographic minimum of (squared distance, [`TriangleId`]) over all triangles,
    /// so it does not depend on the traversal order.
    pub fn closest_point(&self, p: Vec3, max_dist: f32) -> Option<ClosestHit> {
        self.closest_point_hinted(p, max_dist, None)
    }

    /// [`Scene::closest_point`] seeded with a triangle likely to be close (e.g. the previous
    /// grid node's answer): its exact distance bounds the search from the start. The result is
    /// identical to the unhinted query (same tie rule); only the speed changes.
    pub fn closest_point_hinted(
        &self,
        p: Vec3,
        max_dist: f32,
        hint: Option<TriangleId>,
    ) -> Option<ClosestHit> {
        let mut best_d2 = if max_dist.is_finite() {
            max_dist * max_dist
        } else {
            f32::INFINITY
        };
        let mut best: Option<(TriangleId, Vec3, u32)> = None;
        let mut consider = |tid: TriangleId, r: &TriangleRecord, bd2: &mut f32| {
            let (q, f) = closest_point_on_triangle(p, r.vertex(0), r.vertex(1), r.vertex(2));
            let d2 = (p - q).length_squared();
            let better = match &best {
                None => d2 <= *bd2,
                Some((bt, _, _)) => d2 < *bd2 || (d2 == *bd2 && tid < *bt),
            };
            if better {
                *bd2 = d2;
                best = Some((tid, q, f));
            }
        };
        if let Some(h) = hint {
            if let Some(r) = self
                .block(h.block)
                .and_then(|b| b.records.get(h.index as usize))
            {
                consider(h, r, &mut best_d2);
            }
        }
        let top = &self.top;
        closest_in_bvh(&top.bvh, p, &mut best_d2, |bi, bd2| {
            let id = top.ids[bi as usize];
            let Some(block) = self.block(id) else { return };
            closest_in_bvh(&block.bvh.bvh, p, bd2, |ti, bd2| {
                let tid = TriangleId {
                    block: id,
                    index: ti,
                };
                consider(tid, &block.records[ti as usize], bd2);
            });
        });
        let (tid, q, f) = best?;
        let record = self.block(tid.block)?.records[tid.index as usize];
        Some(ClosestHit {
            distance: best_d2.sqrt(),
            point: q,
            triangle: tid,
            feature: f,
            record,
        })
    }

    /// Brute-force closest point over every triangle (for tests and oracles).
    pub fn closest_point_brute_force(&self, p: Vec3) -> Option<ClosestHit> {
        let mut best: Option<ClosestHit> = None;
        for b in self.blocks() {
            for (i, r) in b.records.iter().enumerate() {
                let (q, f) = closest_point_on_triangle(p, r.vertex(0), r.vertex(1), r.vertex(2));
                let d = (p - q).length();
                if best.as_ref().is_none_or(|h| d < h.distance) {
                    best = Some(ClosestHit {
                        distance: d,
                        point: q,
                        triangle: TriangleId {
                            block: b.id,
                            index: i as u32,
                        },
                        feature: f,
                        record: *r,
                    });
                }
            }
        }
        best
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

    fn random_scene(blocks: u64, tris: usize, seed: u64) -> Scene {
        let mut s = seed;
        let mut sc = Scene::new();
        for id in 0..blocks {
            let c = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) * 4.0;
            let mut v = Vec::new();
            let mut ix = Vec::new();
            for t in 0..tris {
                for _ in 0..3 {
                    v.push(c + Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) * 0.5);
                }
                ix.extend([3 * t as u32, 3 * t as u32 + 1, 3 * t as u32 + 2]);
            }
            sc.apply(BlockUpdate::Add(RawBlock {
                id,
                origin: "rand".into(),
                vertices: v,
                indices: ix,
            }))
            .expect("valid");
        }
        sc
    }

    #[test]
    fn closest_point_matches_brute_force_on_random_soup() {
        let sc = random_scene(12, 200, 3);
        let mut s = 99u64;
        for _ in 0..500 {
            let p = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) * 6.0 - 1.0;
            let h = sc.closest_point(p, f32::INFINITY).expect("hit");
            let b = sc.closest_point_brute_force(p).expect("hit");
            assert_eq!(h.distance, b.distance, "p {p}");
            assert!(((p - h.point).length() - h.distance).abs() < 1e-5);
        }
    }

    #[test]
    fn hinted_query_gives_the_same_answer_as_unhinted() {
        let sc = random_scene(8, 100, 4);
        let mut s = 21u64;
        let mut prev = None;
        for _ in 0..300 {
            let p = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) * 5.0;
            let a = sc.closest_point(p, 0.4);
            let b = sc.closest_point_hinted(p, 0.4, prev);
            assert_eq!(a, b, "p {p}");
            // A bad hint (far triangle) must not change the answer either.
            let c = sc.closest_point_hinted(
                p,
                0.4,
                Some(TriangleId {
                    block: 7,
                    index: 99,
                }),
            );
            assert_eq!(a, c);
            prev = a.map(|h| h.triangle);
        }
    }

    #[test]
    fn max_distance_limits_the_query() {
        let sc = random_scene(2, 10, 5);
        let p = Vec3::splat(100.0);
        assert!(sc.closest_point(p, 1.0).is_none());
        assert!(sc.closest_point(p, f32::INFINITY).is_some());
        assert!(Scene::new().closest_point(p, f32::INFINITY).is_none());
    }

    #[test]
    fn stack_overflow_falls_back_to_exact_linear_scan() {
        // A hand-made degenerate chain BVH deeper than the stack: every inner node has a leaf
        // and another inner node as children. The traversal must still find the closest prim.
        use obvhs::bvh2::node::Bvh2Node;
        let depth = STACK_SIZE + 10;
        let mut bvh = Bvh2::default();
        let n = depth + 1; // primitives
        let big = to_aabb(Vec3::splat(-1e3), Vec3::splat(1e3));
        bvh.nodes.push(Bvh2Node::new(big, 0, 1));
        for i in 0..depth {
            // Children of this level: the inner node first (nearer-or-equal, popped first),
            // the leaf of primitive i second (left on the stack), so the stack grows by one per
            // level until it overflows.
            let first = bvh.nodes.len() as u32;
            let inner = if i + 1 == depth {
                Bvh2Node::new(big, 1, (i + 1) as u32)
            } else {
                Bvh2Node::new(big, 0, first + 2)
            };
            bvh.nodes.push(inner);
            bvh.nodes.push(Bvh2Node::new(big, 1, i as u32));
        }
        bvh.primitive_indices = (0..n as u32).collect();
        // Primitive k is a point at distance (n - k); the closest is the last (deepest) one.
        let mut best = f32::INFINITY;
        let mut arg = u32::MAX;
        let overflowed = closest_in_bvh(&bvh, Vec3::ZERO, &mut best, |prim, b| {
            let d2 = ((n as u32 - prim) as f32).powi(2);
            if d2 < *b {
                *b = d2;
                arg = prim;
            }
        });
        assert!(overflowed);
        assert_eq!(arg, n as u32 - 1);
        assert_eq!(best, 1.0);
    }
}
