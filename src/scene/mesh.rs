//! A room as a set of mesh blocks keyed by a u64 id, updated the way headset scene-mesh APIs
//! deliver them (block added, updated, removed).
//!
//! Each block is validated on its own ([`Scene::apply`]); a rejected block leaves the scene as
//! it was (the last good version of that block stays live), and the error names the block and
//! the file or stream it came from.

use std::collections::BTreeMap;

use glam::Vec3;
use thiserror::Error;

use super::bvh::{BlockBvh, TopLevel};
use super::closest::{build_records, is_degenerate};
use super::gpu_layout::TriangleRecord;

/// An axis-aligned box (min <= max on every axis unless empty).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb3 {
    /// Minimum corner.
    pub min: Vec3,
    /// Maximum corner.
    pub max: Vec3,
}

impl Aabb3 {
    /// The empty box (min = +inf, max = -inf); union with it is the identity.
    pub const EMPTY: Aabb3 = Aabb3 {
        min: Vec3::splat(f32::INFINITY),
        max: Vec3::splat(f32::NEG_INFINITY),
    };

    /// The smallest box holding all `points` (EMPTY for none).
    pub fn from_points(points: &[Vec3]) -> Aabb3 {
        points.iter().fold(Aabb3::EMPTY, |b, &p| b.extended(p))
    }

    /// True when the box holds no point.
    pub fn is_empty(&self) -> bool {
        !(self.min.cmple(self.max).all())
    }

    /// This box grown to hold `p`.
    pub fn extended(self, p: Vec3) -> Aabb3 {
        Aabb3 {
            min: self.min.min(p),
            max: self.max.max(p),
        }
    }

    /// The smallest box holding both.
    pub fn union(self, o: Aabb3) -> Aabb3 {
        Aabb3 {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
        }
    }

    /// This box grown by `r` on every side (EMPTY stays EMPTY).
    pub fn expanded(self, r: f32) -> Aabb3 {
        if self.is_empty() {
            return self;
        }
        Aabb3 {
            min: self.min - Vec3::splat(r),
            max: self.max + Vec3::splat(r),
        }
    }

    /// Squared distance from `p` to the box (0 inside; +inf for EMPTY).
    pub fn distance_sq(&self, p: Vec3) -> f32 {
        if self.is_empty() {
            return f32::INFINITY;
        }
        let d = (self.min - p).max(p - self.max).max(Vec3::ZERO);
        d.length_squared()
    }

    /// True when the two boxes overlap (touching counts).
    pub fn intersects(&self, o: &Aabb3) -> bool {
        self.min.cmple(o.max).all() && o.min.cmple(self.max).all()
    }

    /// Size along each axis (zero for EMPTY).
    pub fn size(&self) -> Vec3 {
        if self.is_empty() {
            Vec3::ZERO
        } else {
            self.max - self.min
        }
    }
}

/// A block as delivered by a loader or a headset, before validation.
#[derive(Clone, Debug, PartialEq)]
pub struct RawBlock {
    /// The block's id (stable across updates).
    pub id: u64,
    /// Where it came from, for errors: e.g. `"ExampleSpatialMesh.room#12"` or `"xr:mesh"`.
    pub origin: String,
    /// Vertex positions in metres, z up.
    pub vertices: Vec<Vec3>,
    /// Triangle list, three indices per triangle, counter-clockwise seen from outside.
    pub indices: Vec<u32>,
}

impl RawBlock {
    /// An axis-aligned closed cube of edge `size` with its lowest corner at `lo`, wound
    /// outward (12 triangles): a box obstacle, and the fixture the bake tests share.
    pub fn cube(id: u64, lo: Vec3, size: f32) -> RawBlock {
        let vertices: Vec<Vec3> = (0..8)
            .map(|i| {
                lo + size * Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32)
            })
            .collect();
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let indices = quads
            .iter()
            .flat_map(|q| [q[0], q[1], q[2], q[0], q[2], q[3]])
            .collect();
        RawBlock {
            id,
            origin: "cube".into(),
            vertices,
            indices,
        }
    }
}

/// One change to the room.
#[derive(Clone, Debug, PartialEq)]
pub enum BlockUpdate {
    /// A new block (its id must not exist yet).
    Add(RawBlock),
    /// A new version of an existing block.
    Update(RawBlock),
    /// The block with this id is gone.
    Remove(u64),
}

/// What kind of change was applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChangeKind {
    /// A block was added.
    Added,
    /// A block was replaced.
    Updated,
    /// A block was removed.
    Removed,
}

/// The result of one accepted update: enough to re-bake only what it affects.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Changed {
    /// The block id.
    pub block: u64,
    /// Added, updated or removed.
    pub kind: ChangeKind,
    /// The block's box before the change (EMPTY when added).
    pub old_aabb: Aabb3,
    /// The block's box after the change (EMPTY when removed).
    pub new_aabb: Aabb3,
    /// Degenerate triangles dropped from the new block.
    pub dropped_degenerate: usize,
    /// The scene revision after the change.
    pub revision: u64,
}

impl Changed {
    /// Union of the old and new block boxes: the region whose geometry changed.
    pub fn region(&self) -> Aabb3 {
        self.old_aabb.union(self.new_aabb)
    }
}

/// Why a block was rejected. The scene is unchanged when one of these is returned.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SceneError {
    /// An index refers past the end of the vertex list.
    #[error(
        "{origin}: block {block}: index {index} at position {position} is out of range (block has {vertices} vertices)"
    )]
    IndexOutOfRange {
        /// Source of the block.
        origin: String,
        /// Block id.
        block: u64,
        /// Position in the index list.
        position: usize,
        /// The bad index.
        index: u32,
        /// Vertex count of the block.
        vertices: usize,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("{origin}: block {block}: vertex {vertex} is not finite ({value})")]
    NonFiniteVertex {
        /// Source of the block.
        origin: String,
        /// Block id.
        block: u64,
        /// Vertex number.
        vertex: usize,
        /// The vertex as text.
        value: String,
    },
    /// The index list length is not a multiple of 3.
    #[error("{origin}: block {block}: index count {count} is not a multiple of 3")]
    IndexCountNotMultipleOf3 {
        /// Source of the block.
        origin: String,
        /// Block id.
        block: u64,
        /// The index count.
        count: usize,
    },
    /// No vertices, no triangles, or only degenerate triangles.
    #[error(
        "{origin}: block {block}: empty block ({vertices} vertices, {triangles} triangles, {degenerate} degenerate)"
    )]
    EmptyBlock {
        /// Source of the block.
        origin: String,
        /// Block id.
        block: u64,
        /// Vertex count.
        vertices: usize,
        /// Triangle count before dropping degenerates.
        triangles: usize,
        /// Degenerate triangles among them.
        degenerate: usize,
    },
    /// `Add` of an id that already exists.
    #[error("{origin}: block {block} already exists (use Update)")]
    DuplicateBlock {
        /// Source of the block.
        origin: String,
        /// Block id.
        block: u64,
    },
    /// `Update` or `Remove` of an id that does not exist.
    #[error("block {block} does not exist")]
    UnknownBlock {
        /// Block id.
        block: u64,
    },
}

/// A validated block with its triangle records and BVH.
#[derive(Debug, Clone)]
pub struct Block {
    /// The block id.
    pub id: u64,
    /// Where it came from.
    pub origin: String,
    /// Vertex positions (metres, z up).
    pub vertices: Vec<Vec3>,
    /// Non-degenerate triangles.
    pub triangles: Vec<[u32; 3]>,
    /// Box of the vertices used by triangles.
    pub aabb: Aabb3,
    /// One record per triangle (same order), with pseudo-normals.
    pub records: Vec<TriangleRecord>,
    /// BVH over `records`.
    pub bvh: BlockBvh,
    /// Degenerate triangles dropped on validation.
    pub dropped_degenerate: usize,
}

impl Block {
    /// Validates a raw block: finite vertices, indices in range, count multiple of 3,
    /// degenerate triangles dropped (counted), at least one triangle left.
    ///
    /// # Errors
    /// A [`SceneError`] naming the block's origin and id.
    pub fn validate(raw: RawBlock) -> Result<Block, SceneError> {
        let RawBlock {
            id,
            origin,
            vertices,
            indices,
        } = raw;
        if let Some((i, v)) = vertices.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(SceneError::NonFiniteVertex {
                origin,
                block: id,
                vertex: i,
                value: format!("{v}"),
            });
        }
        if indices.len() % 3 != 0 {
            return Err(SceneError::IndexCountNotMultipleOf3 {
                origin,
                block: id,
                count: indices.len(),
            });
        }
        if let Some((i, &ix)) = indices
            .iter()
            .enumerate()
            .find(|&(_, &ix)| ix as usize >= vertices.len())
        {
            return Err(SceneError::IndexOutOfRange {
                origin,
                block: id,
                position: i,
                index: ix,
                vertices: vertices.len(),
            });
        }
        let total = indices.len() / 3;
        let mut triangles = Vec::with_capacity(total);
        let mut aabb = Aabb3::EMPTY;
        for t in indices.chunks_exact(3) {
            let (a, b, c) = (
                vertices[t[0] as usize],
                vertices[t[1] as usize],
                vertices[t[2] as usize],
            );
            if is_degenerate(a, b, c) {
                continue;
            }
            aabb = aabb.extended(a).extended(b).extended(c);
            triangles.push([t[0], t[1], t[2]]);
        }
        let dropped = total - triangles.len();
        if triangles.is_empty() {
            return Err(SceneError::EmptyBlock {
                origin,
                block: id,
                vertices: vertices.len(),
                triangles: total,
                degenerate: dropped,
            });
        }
        if dropped > 0 {
            log::debug!("{origin}: block {id}: dropped {dropped} degenerate triangles");
        }
        let records = build_records(&vertices, &triangles);
        let bvh = BlockBvh::build(&records);
        Ok(Block {
            id,
            origin,
            vertices,
            triangles,
            aabb,
            records,
            bvh,
            dropped_degenerate: dropped,
        })
    }
}

/// The room: validated blocks, a scene box, a revision counter and a two-level BVH.
#[derive(Debug, Clone, Default)]
pub struct Scene {
    blocks: BTreeMap<u64, Block>,
    revision: u64,
    aabb: Option<Aabb3>,
    pub(crate) top: TopLevel,
    /// The version a block had before the latest accepted change replaced or removed it,
    /// with that change's revision (so an incremental re-bake can tell which grid nodes
    /// the old geometry was nearest to).
    previous: Option<(u64, Block)>,
}

impl Scene {
    /// An empty room.
    pub fn new() -> Scene {
        Scene::default()
    }

    /// Applies one update. On error the scene is unchanged.
    ///
    /// # Errors
    /// The block's validation error, or a duplicate/unknown id.
    pub fn apply(&mut self, update: BlockUpdate) -> Result<Changed, SceneError> {
        let (id, kind, old, new, dropped) = match update {
            BlockUpdate::Add(raw) => {
                if self.blocks.contains_key(&raw.id) {
                    return Err(SceneError::DuplicateBlock {
                        origin: raw.origin,
                        block: raw.id,
                    });
                }
                let b = Block::validate(raw)?;
                let (id, aabb, d) = (b.id, b.aabb, b.dropped_degenerate);
                self.blocks.insert(id, b);
                self.previous = None;
                (id, ChangeKind::Added, Aabb3::EMPTY, aabb, d)
            }
            BlockUpdate::Update(raw) => {
                if !self.blocks.contains_key(&raw.id) {
                    return Err(SceneError::UnknownBlock { block: raw.id });
                }
                let b = Block::validate(raw)?;
                let (id, aabb, d) = (b.id, b.aabb, b.dropped_degenerate);
                let prev = self.blocks.insert(id, b);
                let old = prev.as_ref().map_or(Aabb3::EMPTY, |o| o.aabb);
                self.previous = prev.map(|o| (self.revision + 1, o));
                (id, ChangeKind::Updated, old, aabb, d)
            }
            BlockUpdate::Remove(id) => {
                let old = self
                    .blocks
                    .remove(&id)
                    .ok_or(SceneError::UnknownBlock { block: id })?;
                let aabb = old.aabb;
                self.previous = Some((self.revision + 1, old));
                (id, ChangeKind::Removed, aabb, Aabb3::EMPTY, 0)
            }
        };
        self.revision += 1;
        self.refresh();
        Ok(Changed {
            block: id,
            kind,
            old_aabb: old,
            new_aabb: new,
            dropped_degenerate: dropped,
            revision: self.revision,
        })
    }

    /// Applies updates one by one; returns the accepted changes and the rejections.
    pub fn apply_all(
        &mut self,
        updates: impl IntoIterator<Item = BlockUpdate>,
    ) -> (Vec<Changed>, Vec<SceneError>) {
        let mut ok = Vec::new();
        let mut bad = Vec::new();
        for u in updates {
            match self.apply(u) {
                Ok(c) => ok.push(c),
                Err(e) => bad.push(e),
            }
        }
        (ok, bad)
    }

    /// Builds a scene by adding every block; returns it with the rejected blocks' errors.
    pub fn from_blocks(blocks: impl IntoIterator<Item = RawBlock>) -> (Scene, Vec<SceneError>) {
        let mut s = Scene::new();
        let mut bad = Vec::new();
        for raw in blocks {
            if s.blocks.contains_key(&raw.id) {
                bad.push(SceneError::DuplicateBlock {
                    origin: raw.origin,
                    block: raw.id,
                });
                continue;
            }
            match Block::validate(raw) {
                Ok(b) => {
                    s.blocks.insert(b.id, b);
                }
                Err(e) => bad.push(e),
            }
        }
        s.revision = 1;
        s.refresh();
        (s, bad)
    }

    fn refresh(&mut self) {
        let mut aabb = Aabb3::EMPTY;
        for b in self.blocks.values() {
            aabb = aabb.union(b.aabb);
        }
        self.aabb = (!aabb.is_empty()).then_some(aabb);
        self.top = TopLevel::build(&self.blocks);
    }

    /// The version of `changed.block` from before `changed`, when `changed` is the latest
    /// accepted change and it updated or removed that block (None otherwise: an add, or a
    /// later change since).
    pub fn replaced_block(&self, changed: &Changed) -> Option<&Block> {
        match &self.previous {
            Some((rev, b))
                if *rev == changed.revision
                    && *rev == self.revision
                    && b.id == changed.block
                    && changed.kind != ChangeKind::Added =>
            {
                Some(b)
            }
            _ => None,
        }
    }

    /// The scene box (None when there are no blocks).
    pub fn aabb(&self) -> Option<Aabb3> {
        self.aabb
    }

    /// Incremented by every accepted change.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// The blocks in id order.
    pub fn blocks(&self) -> impl Iterator<Item = &Block> {
        self.blocks.values()
    }

    /// One block by id.
    pub fn block(&self, id: u64) -> Option<&Block> {
        self.blocks.get(&id)
    }

    /// The number of blocks.
    pub fn block_count(&self) -> usize {
        self.blocks.len()
    }

    /// The number of (non-degenerate) triangles in all blocks.
    pub fn triangle_count(&self) -> usize {
        self.blocks.values().map(|b| b.triangles.len()).sum()
    }

    /// All triangle records, blocks in id order (the GPU bake's input buffer).
    pub fn records(&self) -> Vec<TriangleRecord> {
        self.blocks
            .values()
            .flat_map(|b| b.records.iter().copied())
            .collect()
    }

    /// Records of the blocks whose box is within `r` of `region` (an incremental bake's input).
    pub fn records_near(&self, region: Aabb3, r: f32) -> Vec<TriangleRecord> {
        let g = region.expanded(r);
        self.blocks
            .values()
            .filter(|b| b.aabb.intersects(&g))
            .flat_map(|b| b.records.iter().copied())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad(id: u64, z: f32) -> RawBlock {
        RawBlock {
            id,
            origin: "test".into(),
            vertices: vec![
                Vec3::new(0.0, 0.0, z),
                Vec3::new(1.0, 0.0, z),
                Vec3::new(1.0, 1.0, z),
                Vec3::new(0.0, 1.0, z),
            ],
            indices: vec![0, 1, 2, 0, 2, 3],
        }
    }

    #[test]
    fn add_update_remove_track_aabb_and_revision() {
        let mut s = Scene::new();
        let c = s.apply(BlockUpdate::Add(quad(1, 0.0))).expect("add");
        assert_eq!(c.kind, ChangeKind::Added);
        assert_eq!(s.revision(), 1);
        s.apply(BlockUpdate::Add(quad(2, 2.0))).expect("add");
        assert_eq!(s.aabb().expect("box").max.z, 2.0);
        let c = s.apply(BlockUpdate::Update(quad(2, 3.0))).expect("update");
        assert_eq!(c.old_aabb.max.z, 2.0);
        assert_eq!(c.new_aabb.max.z, 3.0);
        assert_eq!(c.region().min.z, 2.0);
        assert_eq!(s.aabb().expect("box").max.z, 3.0);
        s.apply(BlockUpdate::Remove(2)).expect("remove");
        assert_eq!(s.aabb().expect("box").max.z, 0.0);
        assert_eq!(s.revision(), 4);
        assert_eq!(s.triangle_count(), 2);
    }

    #[test]
    fn rejected_block_leaves_last_good_scene() {
        let mut s = Scene::new();
        s.apply(BlockUpdate::Add(quad(1, 0.0))).expect("add");
        let mut bad = quad(1, 5.0);
        bad.indices[4] = 9;
        let e = s.apply(BlockUpdate::Update(bad)).expect_err("bad index");
        assert!(matches!(e, SceneError::IndexOutOfRange { index: 9, .. }));
        assert!(e.to_string().contains("test: block 1"), "{e}");
        assert_eq!(s.revision(), 1);
        assert_eq!(s.aabb().expect("box").max.z, 0.0);
    }

    #[test]
    fn each_malformed_block_kind_is_rejected() {
        let mut s = Scene::new();
        let mut nan = quad(1, 0.0);
        nan.vertices[2].y = f32::NAN;
        assert!(matches!(
            s.apply(BlockUpdate::Add(nan)),
            Err(SceneError::NonFiniteVertex { vertex: 2, .. })
        ));
        let mut inf = quad(1, 0.0);
        inf.vertices[0].x = f32::INFINITY;
        assert!(matches!(
            s.apply(BlockUpdate::Add(inf)),
            Err(SceneError::NonFiniteVertex { vertex: 0, .. })
        ));
        let mut n4 = quad(1, 0.0);
        n4.indices.pop();
        assert!(matches!(
            s.apply(BlockUpdate::Add(n4)),
            Err(SceneError::IndexCountNotMultipleOf3 { count: 5, .. })
        ));
        let mut deg = quad(1, 0.0);
        deg.indices = vec![0, 1, 1, 2, 2, 2];
        assert!(matches!(
            s.apply(BlockUpdate::Add(deg)),
            Err(SceneError::EmptyBlock { degenerate: 2, .. })
        ));
        let empty = RawBlock {
            id: 1,
            origin: "x".into(),
            vertices: vec![],
            indices: vec![],
        };
        assert!(matches!(
            s.apply(BlockUpdate::Add(empty)),
            Err(SceneError::EmptyBlock { .. })
        ));
        assert!(matches!(
            s.apply(BlockUpdate::Remove(7)),
            Err(SceneError::UnknownBlock { block: 7 })
        ));
        assert_eq!(s.revision(), 0);
        assert!(s.aabb().is_none());
    }

    #[test]
    fn degenerate_triangles_are_dropped_with_a_count() {
        let mut s = Scene::new();
        let mut q = quad(1, 0.0);
        q.indices.extend([0, 0, 1, 1, 2, 1]);
        let c = s.apply(BlockUpdate::Add(q)).expect("add");
        assert_eq!(c.dropped_degenerate, 2);
        assert_eq!(s.triangle_count(), 2);
    }

    #[test]
    fn replaced_block_is_the_pre_change_version_for_the_latest_change_only() {
        let mut s = Scene::new();
        let a = s.apply(BlockUpdate::Add(quad(1, 0.0))).expect("add");
        assert!(s.replaced_block(&a).is_none());
        let u = s.apply(BlockUpdate::Update(quad(1, 2.0))).expect("update");
        let old = s.replaced_block(&u).expect("old version");
        assert_eq!(old.aabb.max.z, 0.0);
        assert_eq!(s.block(1).expect("new").aabb.max.z, 2.0);
        // A rejected update changes nothing; an accepted one makes the record stale.
        let mut bad = quad(1, 5.0);
        bad.indices[0] = 99;
        assert!(s.apply(BlockUpdate::Update(bad)).is_err());
        assert!(s.replaced_block(&u).is_some());
        s.apply(BlockUpdate::Add(quad(2, 1.0))).expect("add");
        assert!(s.replaced_block(&u).is_none());
        let r = s.apply(BlockUpdate::Remove(1)).expect("remove");
        assert_eq!(s.replaced_block(&r).expect("removed").aabb.max.z, 2.0);
    }

    #[test]
    fn duplicate_add_is_rejected() {
        let mut s = Scene::new();
        s.apply(BlockUpdate::Add(quad(1, 0.0))).expect("add");
        assert!(matches!(
            s.apply(BlockUpdate::Add(quad(1, 1.0))),
            Err(SceneError::DuplicateBlock { block: 1, .. })
        ));
    }
}
