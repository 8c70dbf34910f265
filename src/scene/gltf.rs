//! glTF 2.0 / GLB loader via the `gltf` crate (JSON + validation; buffers loaded here).
//!
//! Buffers come from the GLB `BIN` chunk, files relative to the document, or base64 `data:`
//! URIs. Every triangle-list primitive reachable from the default scene (or every scene when
//! none is default) becomes one block, with its node's world transform applied; ids are in
//! traversal order. glTF is +Y up, right-handed, metres: pass [`Axes::Y_UP`]. Strips, fans,
//! points and lines are rejected with an error naming the mesh.

use std::path::Path;

use glam::{Mat4, Vec3};

use super::load::{Axes, LoadError, read_file};
use super::mesh::RawBlock;

/// Loads a `.gltf` or `.glb` file into raw blocks, normalising axes with `axes`.
///
/// # Errors
/// I/O errors, invalid glTF/GLB (the crate's message), buffers shorter than declared,
/// unsupported primitive modes or URIs, primitives without positions.
pub fn load_gltf(path: &Path, axes: Axes) -> Result<Vec<RawBlock>, LoadError> {
    let bytes = read_file(path)?;
    parse_gltf(&bytes, path, axes)
}

fn decode_base64(s: &str) -> Option<Vec<u8>> {
    let val = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => (c - b'A') as u32,
            b'a'..=b'z' => (c - b'a' + 26) as u32,
            b'0'..=b'9' => (c - b'0' + 52) as u32,
            b'+' | b'-' => 62,
            b'/' | b'_' => 63,
            _ => return None,
        })
    };
    let bytes: Vec<u8> = s
        .bytes()
        .filter(|&c| c != b'=' && !c.is_ascii_whitespace())
        .collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let mut acc = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            acc |= val(c)? << (18 - 6 * i);
        }
        let n = match chunk.len() {
            4 => 3,
            3 => 2,
            2 => 1,
            _ => return None,
        };
        out.extend(&acc.to_be_bytes()[1..1 + n]);
    }
    Some(out)
}

/// Parses glTF/GLB bytes; `path` names the file in errors and locates external buffers.
///
/// # Errors
/// See [`load_gltf`].
pub fn parse_gltf(bytes: &[u8], path: &Path, axes: Axes) -> Result<Vec<RawBlock>, LoadError> {
    let bad = |msg: String| LoadError::Unsupported {
        path: path.to_owned(),
        msg,
    };
    let g = gltf::Gltf::from_slice(bytes).map_err(|e| bad(format!("invalid glTF: {e}")))?;
    let mut buffers: Vec<Vec<u8>> = Vec::new();
    for b in g.document.buffers() {
        let data = match b.source() {
            gltf::buffer::Source::Bin => g.blob.clone().ok_or_else(|| {
                bad(format!(
                    "buffer {} refers to a missing BIN chunk",
                    b.index()
                ))
            })?,
            gltf::buffer::Source::Uri(uri) => {
                if let Some(rest) = uri.strip_prefix("data:") {
                    let (_, b64) = rest.split_once(";base64,").ok_or_else(|| {
                        bad(format!("buffer {}: data URI is not base64", b.index()))
                    })?;
                    decode_base64(b64)
                        .ok_or_else(|| bad(format!("buffer {}: bad base64", b.index())))?
                } else if uri.contains("://") {
                    return Err(bad(format!(
                        "buffer {}: remote URI {uri:?} not supported",
                        b.index()
                    )));
                } else {
                    let p = path.parent().unwrap_or(Path::new(".")).join(uri);
                    read_file(&p)?
                }
            }
        };
        if data.len() < b.length() {
            return Err(bad(format!(
                "buffer {} has {} bytes, declares {}",
                b.index(),
                data.len(),
                b.length()
            )));
        }
        buffers.push(data);
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string());
    let mut blocks = Vec::new();
    let mut stack: Vec<(gltf::Node, Mat4)> = Vec::new();
    let roots: Vec<gltf::Scene> = match g.document.default_scene() {
        Some(s) => vec![s],
        None => g.document.scenes().collect(),
    };
    for s in roots {
        for n in s.nodes() {
            stack.push((n, Mat4::IDENTITY));
        }
    }
    while let Some((node, parent)) = stack.pop() {
        let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        for c in node.children() {
            stack.push((c, world));
        }
        let Some(mesh) = node.mesh() else { continue };
        for prim in mesh.primitives() {
            if prim.mode() != gltf::mesh::Mode::Triangles {
                return Err(bad(format!(
                    "mesh {} primitive {}: mode {:?} not supported (triangles only)",
                    mesh.index(),
                    prim.index(),
                    prim.mode()
                )));
            }
            let reader = prim.reader(|b| buffers.get(b.index()).map(|v| v.as_slice()));
            let pos = reader.read_positions().ok_or_else(|| {
                bad(format!(
                    "mesh {} primitive {}: no positions",
                    mesh.index(),
                    prim.index()
                ))
            })?;
            let mut vertices: Vec<Vec3> =
                pos.map(|p| world.transform_point3(Vec3::from(p))).collect();
            let mut indices: Vec<u32> = match reader.read_indices() {
                Some(ix) => ix.into_u32().collect(),
                None => (0..vertices.len() as u32).collect(),
            };
            // A mirroring node transform flips the winding too.
            if world.determinant() < 0.0 {
                for t in indices.chunks_exact_mut(3) {
                    t.swap(1, 2);
                }
            }
            axes.apply(&mut vertices, &mut indices);
            let id = blocks.len() as u64;
            blocks.push(RawBlock {
                id,
                origin: format!(
                    "{name}#{id} (mesh {} primitive {})",
                    mesh.index(),
                    prim.index()
                ),
                vertices,
                indices,
            });
        }
    }
    Ok(blocks)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A one-triangle glTF with an embedded base64 buffer: 3 float3 positions + 3 u16 indices.
    fn tri_gltf(translate_y: f32, buffer_len: usize) -> String {
        let mut data = Vec::new();
        for v in [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]] {
            for c in v {
                data.extend(c.to_le_bytes());
            }
        }
        for i in [0u16, 1, 2] {
            data.extend(i.to_le_bytes());
        }
        data.extend([0u8, 0]);
        let b64 = encode(&data[..buffer_len.min(data.len())]);
        format!(
            r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],
"nodes":[{{"mesh":0,"translation":[0,{translate_y},0]}}],
"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}}],
"buffers":[{{"byteLength":44,"uri":"data:application/octet-stream;base64,{b64}"}}],
"bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":36}},{{"buffer":0,"byteOffset":36,"byteLength":6}}],
"accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,-1],"max":[1,0,0]}},
{{"bufferView":1,"componentType":5123,"count":3,"type":"SCALAR"}}]}}"#
        )
    }

    fn encode(d: &[u8]) -> String {
        const A: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut s = String::new();
        for c in d.chunks(3) {
            let n = c.len();
            let v = (c[0] as u32) << 16
                | (*c.get(1).unwrap_or(&0) as u32) << 8
                | *c.get(2).unwrap_or(&0) as u32;
            for i in 0..4 {
                if i <= n {
                    s.push(A[(v >> (18 - 6 * i) & 63) as usize] as char);
                } else {
                    s.push('=');
                }
            }
        }
        s
    }

    #[test]
    fn embedded_triangle_loads_with_node_transform_and_y_up() {
        let g = tri_gltf(2.0, 44);
        let b = parse_gltf(g.as_bytes(), Path::new("t.gltf"), Axes::Y_UP).expect("parse");
        assert_eq!(b.len(), 1);
        assert_eq!(b[0].indices, vec![0, 1, 2]);
        // Node moves it 2 m up (glTF +Y) -> our z = 2; glTF -z (forward) -> our +y.
        assert_eq!(b[0].vertices[2], Vec3::new(0.0, 1.0, 2.0));
        let v = &b[0].vertices;
        let n = (v[1] - v[0]).cross(v[2] - v[0]);
        assert!(n.z > 0.0, "front face points up: {n}");
    }

    #[test]
    fn malformed_gltf_is_rejected_naming_the_file() {
        let e = parse_gltf(b"{not json", Path::new("bad.gltf"), Axes::Y_UP).expect_err("json");
        assert!(e.to_string().starts_with("bad.gltf: invalid glTF"), "{e}");
        let short = tri_gltf(0.0, 30);
        let e = parse_gltf(short.as_bytes(), Path::new("s.gltf"), Axes::Y_UP).expect_err("short");
        assert!(e.to_string().contains("declares 44"), "{e}");
        let e = parse_gltf(b"glTF\x02\x00\x00\x00\x08", Path::new("t.glb"), Axes::Y_UP)
            .expect_err("glb");
        assert!(e.to_string().starts_with("t.glb:"), "{e}");
    }

    #[test]
    fn base64_round_trips() {
        let d: Vec<u8> = (0..=255u8).collect();
        for n in [0, 1, 2, 3, 4, 100, 256] {
            assert_eq!(decode_base64(&encode(&d[..n])).expect("decode"), &d[..n]);
        }
    }
}
