//! MRTK `.room` spatial-mesh files (HoloLens scans saved by the Mixed Reality Toolkit).
//!
//! Format: repeated little-endian blocks `[i32 vertex count, i32 index count,
//! f32 xyz * vertex count, i32 * index count]` until end of file. Unity axes (left-handed,
//! +Y up, metres): converted with [`Axes::UNITY`] (winding flipped). Block ids are the block's
//! position in the file (0, 1, ...); sources are `"<file>#<block>"`.

use std::path::Path;

use glam::Vec3;

use super::load::{Axes, LoadError, read_file};
use super::mesh::RawBlock;

/// Counts above this are treated as corruption rather than allocated (2^26 = 67 M).
const MAX_COUNT: i64 = 1 << 26;

/// Loads a `.room` file into raw blocks (Unity axes converted to ours).
///
/// # Errors
/// I/O errors; `Binary` for a truncated block or a negative or absurd count, naming the
/// byte offset and block number.
pub fn load_room(path: &Path) -> Result<Vec<RawBlock>, LoadError> {
    let bytes = read_file(path)?;
    parse_room(&bytes, path)
}

/// Parses `.room` bytes; `path` is used for error messages and block sources.
///
/// # Errors
/// See [`load_room`].
pub fn parse_room(bytes: &[u8], path: &Path) -> Result<Vec<RawBlock>, LoadError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string());
    let err = |offset: usize, msg: String| LoadError::Binary {
        path: path.to_owned(),
        offset,
        msg,
    };
    let mut blocks = Vec::new();
    let mut off = 0usize;
    let read_i32 = |off: usize| -> Option<i32> {
        let b = bytes.get(off..off + 4)?;
        Some(i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    while off < bytes.len() {
        let id = blocks.len() as u64;
        let start = off;
        let (Some(nv), Some(ni)) = (read_i32(off), read_i32(off + 4)) else {
            return Err(err(
                start,
                format!(
                    "block {id}: truncated header ({} bytes left, need 8)",
                    bytes.len() - off
                ),
            ));
        };
        for (what, n) in [("vertex", nv), ("index", ni)] {
            if n < 0 || i64::from(n) > MAX_COUNT {
                return Err(err(start, format!("block {id}: bad {what} count {n}")));
            }
        }
        let (nv, ni) = (nv as usize, ni as usize);
        off += 8;
        let need = nv * 12 + ni * 4;
        if bytes.len() - off < need {
            return Err(err(
                start,
                format!(
                    "block {id}: truncated ({nv} vertices, {ni} indices need {need} bytes, {} left)",
                    bytes.len() - off
                ),
            ));
        }
        let f = |o: usize| f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        let mut vertices: Vec<Vec3> = (0..nv)
            .map(|i| {
                let o = off + 12 * i;
                Vec3::new(f(o), f(o + 4), f(o + 8))
            })
            .collect();
        off += nv * 12;
        let mut indices = Vec::with_capacity(ni);
        for i in 0..ni {
            let o = off + 4 * i;
            let v = i32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
            // Negative indices become u32::MAX-range values the scene rejects as out of range.
            indices.push(if v < 0 { u32::MAX } else { v as u32 });
        }
        off += ni * 4;
        Axes::UNITY.apply(&mut vertices, &mut indices);
        blocks.push(RawBlock {
            id,
            origin: format!("{name}#{id}"),
            vertices,
            indices,
        });
    }
    Ok(blocks)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::mesh::{Scene, SceneError};

    fn block(v: &[[f32; 3]], ix: &[i32]) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend((v.len() as i32).to_le_bytes());
        b.extend((ix.len() as i32).to_le_bytes());
        for p in v {
            for c in p {
                b.extend(c.to_le_bytes());
            }
        }
        for i in ix {
            b.extend(i.to_le_bytes());
        }
        b
    }

    const TRI: [[f32; 3]; 3] = [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]];

    #[test]
    fn two_blocks_parse_with_unity_axes_converted() {
        let mut bytes = block(&TRI, &[0, 1, 2]);
        bytes.extend(block(&TRI, &[0, 1, 2]));
        let b = parse_room(&bytes, Path::new("t.room")).expect("parse");
        assert_eq!(b.len(), 2);
        assert_eq!(b[1].origin, "t.room#1");
        // Unity z (forward) becomes our y; winding flipped so the normal points up (+z).
        assert_eq!(b[0].vertices[1], Vec3::new(0.0, 1.0, 0.0));
        let v = &b[0].vertices;
        let ix = &b[0].indices;
        let n =
            (v[ix[1] as usize] - v[ix[0] as usize]).cross(v[ix[2] as usize] - v[ix[0] as usize]);
        assert!(n.z > 0.0);
    }

    #[test]
    fn truncated_file_is_rejected_with_offset_and_block() {
        let mut bytes = block(&TRI, &[0, 1, 2]);
        bytes.extend(block(&TRI, &[0, 1, 2]));
        bytes.truncate(bytes.len() - 3);
        let e = parse_room(&bytes, Path::new("t.room")).expect_err("truncated");
        let s = e.to_string();
        assert!(
            s.contains("t.room") && s.contains("block 1") && s.contains("truncated"),
            "{s}"
        );
        let e = parse_room(&bytes[..5], Path::new("t.room")).expect_err("short header");
        assert!(e.to_string().contains("truncated header"), "{e}");
    }

    #[test]
    fn negative_counts_are_rejected() {
        let mut bytes = Vec::new();
        bytes.extend((-3i32).to_le_bytes());
        bytes.extend(0i32.to_le_bytes());
        let e = parse_room(&bytes, Path::new("n.room")).expect_err("negative");
        assert!(e.to_string().contains("bad vertex count -3"), "{e}");
    }

    #[test]
    fn bad_index_and_nan_reject_only_their_block() {
        let mut bytes = block(&TRI, &[0, 1, 2]);
        bytes.extend(block(&TRI, &[0, 1, 7]));
        bytes.extend(block(
            &[[0.0, f32::NAN, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            &[0, 1, 2],
        ));
        bytes.extend(block(&TRI, &[0, -1, 2]));
        let raw = parse_room(&bytes, Path::new("t.room")).expect("parse");
        let (scene, errs) = Scene::from_blocks(raw);
        assert_eq!(scene.block_count(), 1);
        assert_eq!(errs.len(), 3);
        assert!(matches!(
            errs[0],
            SceneError::IndexOutOfRange {
                block: 1,
                index: 7,
                ..
            }
        ));
        assert!(errs[0].to_string().starts_with("t.room#1"), "{}", errs[0]);
        assert!(matches!(
            errs[1],
            SceneError::NonFiniteVertex { block: 2, .. }
        ));
        assert!(matches!(
            errs[2],
            SceneError::IndexOutOfRange { block: 3, .. }
        ));
    }

    /// The real HoloLens scan: 247 blocks, 85,988 vertices, 117,689 triangles (data README).
    #[test]
    fn real_hololens_scan_loads_all_blocks() {
        let Some(path) = crate::scene::load::shared_data_path(
            "scenes/mrtk_hololens_office/ExampleSpatialMesh.room",
        ) else {
            eprintln!("skipped: shared data not found");
            return;
        };
        let raw = load_room(&path).expect("load");
        assert_eq!(raw.len(), 247);
        let nv: usize = raw.iter().map(|b| b.vertices.len()).sum();
        let nt: usize = raw.iter().map(|b| b.indices.len() / 3).sum();
        assert_eq!(nv, 85_988);
        assert_eq!(nt, 117_689);
        let (scene, errs) = Scene::from_blocks(raw);
        assert!(errs.is_empty(), "{errs:?}");
        let size = scene.aabb().expect("box").size();
        eprintln!(
            "hololens: {} blocks, {} triangles kept, box {size}",
            scene.block_count(),
            scene.triangle_count()
        );
        // 10.5 x 4.1 (height) x 9.9 m in Unity axes -> 10.5 x 9.9 x 4.1 with z up.
        assert!(
            (size.x - 10.5).abs() < 0.3 && (size.y - 9.9).abs() < 0.3 && (size.z - 4.1).abs() < 0.3
        );
    }
}
