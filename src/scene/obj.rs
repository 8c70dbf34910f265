//! Wavefront OBJ loader (geometry only): `v` and `f` records, `o`/`g` groups become blocks.
//!
//! Faces accept `v`, `v/vt`, `v/vt/vn` and `v//vn` references, positive (1-based) or negative
//! (relative to the vertices read so far) indices, and polygons, fan-triangulated from their
//! first vertex. Other records (vt, vn, usemtl, mtllib, s, l, p, ...) are ignored. Each `o` or
//! `g` starts a new block (ids 0, 1, ... in file order; empty groups are skipped); a file with
//! no groups is one block. Errors name the file and the 1-based line.

use std::collections::HashMap;
use std::path::Path;

use glam::Vec3;

use super::load::{Axes, LoadError, read_file};
use super::mesh::RawBlock;

/// Loads an OBJ file into raw blocks, normalising axes with `axes`.
///
/// # Errors
/// I/O errors; `Syntax` with the line for non-numeric or non-finite coordinates, missing
/// coordinates, faces with fewer than 3 vertices, index 0 or indices out of range.
pub fn load_obj(path: &Path, axes: Axes) -> Result<Vec<RawBlock>, LoadError> {
    let bytes = read_file(path)?;
    let text = String::from_utf8_lossy(&bytes);
    parse_obj(&text, path, axes)
}

struct Group {
    name: String,
    // (line, global 0-based vertex indices of one triangle)
    tris: Vec<[u32; 3]>,
}

/// Parses OBJ text; `path` names the file in errors and block sources.
///
/// # Errors
/// See [`load_obj`].
pub fn parse_obj(text: &str, path: &Path, axes: Axes) -> Result<Vec<RawBlock>, LoadError> {
    let syntax = |line: usize, msg: String| LoadError::Syntax {
        path: path.to_owned(),
        line,
        msg,
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string());
    let mut verts: Vec<Vec3> = Vec::new();
    let mut groups: Vec<Group> = vec![Group {
        name: String::new(),
        tris: Vec::new(),
    }];
    // Positive indices may (rarely) refer to vertices defined later: check them at the end.
    let mut pending: Vec<(usize, usize, u32)> = Vec::new(); // (line, group, max index)
    let mut poly: Vec<u32> = Vec::new();
    for (ln, raw_line) in text.lines().enumerate() {
        let line = ln + 1;
        let l = raw_line.split('#').next().unwrap_or("").trim();
        let mut it = l.split_ascii_whitespace();
        let Some(tag) = it.next() else { continue };
        match tag {
            "v" => {
                let mut c = [0.0f32; 3];
                for (k, ck) in c.iter_mut().enumerate() {
                    let tok = it.next().ok_or_else(|| {
                        syntax(line, format!("vertex has {k} coordinates, need 3"))
                    })?;
                    let x: f32 = tok.parse().map_err(|_| {
                        syntax(line, format!("vertex coordinate {tok:?} is not a number"))
                    })?;
                    if !x.is_finite() {
                        return Err(syntax(
                            line,
                            format!("vertex coordinate {tok:?} is not finite"),
                        ));
                    }
                    *ck = x;
                }
                verts.push(Vec3::from(c));
            }
            "f" => {
                poly.clear();
                let mut max_pos = 0u32;
                for tok in it {
                    let first = tok.split('/').next().unwrap_or("");
                    let i: i64 = first.parse().map_err(|_| {
                        syntax(line, format!("face index {tok:?} is not an integer"))
                    })?;
                    let resolved = if i > 0 {
                        let z = i - 1;
                        if z > u32::MAX as i64 - 1 {
                            return Err(syntax(line, format!("face index {i} is too large")));
                        }
                        max_pos = max_pos.max(z as u32 + 1);
                        z as u32
                    } else if i < 0 {
                        let z = verts.len() as i64 + i;
                        if z < 0 {
                            return Err(syntax(
                                line,
                                format!(
                                    "face index {i} refers before the first vertex ({} read so far)",
                                    verts.len()
                                ),
                            ));
                        }
                        z as u32
                    } else {
                        return Err(syntax(line, "face index 0 (OBJ indices start at 1)".into()));
                    };
                    poly.push(resolved);
                }
                if poly.len() < 3 {
                    return Err(syntax(
                        line,
                        format!("face has {} vertices, need at least 3", poly.len()),
                    ));
                }
                let g = groups.len() - 1;
                if max_pos as usize > verts.len() {
                    pending.push((line, g, max_pos));
                }
                for k in 1..poly.len() - 1 {
                    groups[g].tris.push([poly[0], poly[k], poly[k + 1]]);
                }
            }
            "o" | "g" => {
                let gname: Vec<&str> = it.collect();
                groups.push(Group {
                    name: gname.join(" "),
                    tris: Vec::new(),
                });
            }
            _ => {}
        }
    }
    if let Some(&(line, _, max)) = pending.iter().find(|(_, _, m)| *m as usize > verts.len()) {
        return Err(syntax(
            line,
            format!(
                "face index {max} is out of range (file has {} vertices)",
                verts.len()
            ),
        ));
    }
    // One block per non-empty group, with its own compact vertex list.
    let mut blocks = Vec::new();
    let mut local: HashMap<u32, u32> = HashMap::new();
    for g in groups.into_iter().filter(|g| !g.tris.is_empty()) {
        local.clear();
        let mut vertices = Vec::new();
        let mut indices = Vec::with_capacity(g.tris.len() * 3);
        for t in &g.tris {
            for &gi in t {
                let li = *local.entry(gi).or_insert_with(|| {
                    vertices.push(verts[gi as usize]);
                    (vertices.len() - 1) as u32
                });
                indices.push(li);
            }
        }
        axes.apply(&mut vertices, &mut indices);
        let id = blocks.len() as u64;
        let origin = if g.name.is_empty() {
            format!("{name}#{id}")
        } else {
            format!("{name}#{id} ({})", g.name)
        };
        blocks.push(RawBlock {
            id,
            origin,
            vertices,
            indices,
        });
    }
    Ok(blocks)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<Vec<RawBlock>, LoadError> {
        parse_obj(s, Path::new("t.obj"), Axes::Z_UP)
    }

    #[test]
    fn quads_and_negative_indices_are_fan_triangulated() {
        let b = parse("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf -4 -3 -2 -1\n").expect("parse");
        assert_eq!(b.len(), 1);
        assert_eq!(b[0].indices, vec![0, 1, 2, 0, 2, 3]);
    }

    #[test]
    fn slash_forms_and_comments_are_accepted() {
        let s = "# c\nv 0 0 0 # x\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nf 1/1/1 2//1 3/1\n";
        let b = parse(s).expect("parse");
        assert_eq!(b[0].indices.len(), 3);
    }

    #[test]
    fn groups_become_blocks_with_local_vertices() {
        let s = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\no a\nf 1 2 3\ng b\nf 1 2 4\n";
        let b = parse(s).expect("parse");
        assert_eq!(b.len(), 2);
        assert_eq!(b[1].vertices[2], Vec3::Z);
        assert!(b[1].origin.contains("(b)"));
    }

    #[test]
    fn malformed_lines_are_rejected_with_file_and_line() {
        let cases = [
            ("v 0 0\n", 1, "2 coordinates"),
            ("v 0 zero 0\n", 1, "not a number"),
            ("v 0 nan 0\n", 1, "not finite"),
            ("v 0 0 0\nv 1 0 0\nf 1 2\n", 3, "need at least 3"),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", 4, "out of range"),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", 4, "index 0"),
            ("v 0 0 0\nf -1 -2 -3\n", 2, "before the first vertex"),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 x 3\n", 4, "not an integer"),
        ];
        for (src, line, what) in cases {
            let e = parse(src).expect_err(src);
            let s = e.to_string();
            assert!(s.starts_with(&format!("t.obj:{line}: ")), "{s}");
            assert!(s.contains(what), "{s}");
        }
    }

    #[test]
    fn fixture_file_with_truncated_face_is_rejected() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/scene/truncated.obj");
        let e = load_obj(&p, Axes::Y_UP).expect_err("truncated");
        assert!(e.to_string().contains("truncated.obj:5:"), "{e}");
        let e = load_obj(Path::new("/nonexistent/x.obj"), Axes::Y_UP).expect_err("missing");
        assert!(e.to_string().contains("/nonexistent/x.obj"), "{e}");
    }

    #[test]
    fn icl_living_room_loads_with_minus_y_up() {
        let Some(p) =
            crate::scene::load::shared_data_path("scenes/iclnuim/icl_livingroom_kt2_planeopt.obj")
        else {
            eprintln!("skipped: shared data not found");
            return;
        };
        let b = load_obj(&p, Axes::NEG_Y_UP).expect("load");
        let (scene, errs) = crate::scene::mesh::Scene::from_blocks(b);
        assert!(errs.is_empty(), "{errs:?}");
        let bx = scene.aabb().expect("box");
        eprintln!(
            "icl living room: {} triangles, box {:?}",
            scene.triangle_count(),
            bx
        );
        // A living room: a few metres wide, 2-3.5 m high.
        assert!(bx.size().z > 2.0 && bx.size().z < 3.5, "{bx:?}");
    }
}
