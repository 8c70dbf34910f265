//! PLY loader: `ascii 1.0` and `binary_little_endian 1.0`, vertex `x y z` and face
//! `vertex_indices` (or `vertex_index`) lists; other elements and properties are skipped.
//!
//! Polygons are fan-triangulated. The whole file is one block (id 0). Errors name the file
//! and the line (header and ascii body) or the byte offset (binary body).

use std::path::Path;

use glam::Vec3;

use super::load::{Axes, LoadError, read_file};
use super::mesh::RawBlock;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn read_le(self, b: &[u8]) -> f64 {
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    }
}

#[derive(Clone, Debug)]
enum Prop {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Prop>,
}

/// Loads a PLY file into one raw block, normalising axes with `axes`.
///
/// # Errors
/// I/O errors; `Syntax` (header or ascii body, with line) or `Binary` (with offset) for a bad
/// header, unsupported format, missing x/y/z or faces, non-numeric or non-finite values,
/// truncated data, or face indices out of range.
pub fn load_ply(path: &Path, axes: Axes) -> Result<Vec<RawBlock>, LoadError> {
    let bytes = read_file(path)?;
    parse_ply(&bytes, path, axes)
}

/// Parses PLY bytes; `path` names the file in errors.
///
/// # Errors
/// See [`load_ply`].
pub fn parse_ply(bytes: &[u8], path: &Path, axes: Axes) -> Result<Vec<RawBlock>, LoadError> {
    let syntax = |line: usize, msg: String| LoadError::Syntax {
        path: path.to_owned(),
        line,
        msg,
    };
    let binerr = |offset: usize, msg: String| LoadError::Binary {
        path: path.to_owned(),
        offset,
        msg,
    };
    // Header: lines up to "end_header".
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let next_line = |pos: &mut usize| -> Option<String> {
        if *pos >= bytes.len() {
            return None;
        }
        let rest = &bytes[*pos..];
        let end = rest.iter().position(|&c| c == b'\n').unwrap_or(rest.len());
        *pos += (end + 1).min(rest.len());
        Some(
            String::from_utf8_lossy(&rest[..end])
                .trim_end_matches('\r')
                .to_string(),
        )
    };
    let mut binary = false;
    let mut elements: Vec<Element> = Vec::new();
    let mut magic = false;
    loop {
        let Some(l) = next_line(&mut pos) else {
            return Err(syntax(line_no, "header ends before end_header".into()));
        };
        line_no += 1;
        let t: Vec<&str> = l.split_ascii_whitespace().collect();
        if !magic {
            if t.first() != Some(&"ply") {
                return Err(syntax(
                    line_no,
                    "not a PLY file (first line is not \"ply\")".into(),
                ));
            }
            magic = true;
            continue;
        }
        match t.as_slice() {
            ["format", "ascii", _] => binary = false,
            ["format", "binary_little_endian", _] => binary = true,
            ["format", f, ..] => return Err(syntax(line_no, format!("unsupported format {f:?}"))),
            ["comment", ..] | ["obj_info", ..] | [] => {}
            ["element", name, n] => {
                let count = n
                    .parse()
                    .map_err(|_| syntax(line_no, format!("element count {n:?} is not a number")))?;
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            ["property", "list", ct, it, name] => {
                let (Some(ct), Some(it)) = (Scalar::parse(ct), Scalar::parse(it)) else {
                    return Err(syntax(line_no, format!("bad list property types in {l:?}")));
                };
                let e = elements
                    .last_mut()
                    .ok_or_else(|| syntax(line_no, "property before any element".into()))?;
                e.props.push(Prop::List(name.to_string(), ct, it));
            }
            ["property", ty, name] => {
                let ty = Scalar::parse(ty)
                    .ok_or_else(|| syntax(line_no, format!("unknown property type {ty:?}")))?;
                let e = elements
                    .last_mut()
                    .ok_or_else(|| syntax(line_no, "property before any element".into()))?;
                e.props.push(Prop::Scalar(name.to_string(), ty));
            }
            ["end_header"] => break,
            _ => return Err(syntax(line_no, format!("unrecognised header line {l:?}"))),
        }
    }
    let header_lines = line_no;
    let vi = elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| syntax(header_lines, "no vertex element".into()))?;
    let xyz: Vec<usize> = ["x", "y", "z"]
        .iter()
        .map(|n| {
            elements[vi]
                .props
                .iter()
                .position(|p| matches!(p, Prop::Scalar(pn, _) if pn == n))
                .ok_or_else(|| {
                    syntax(
                        header_lines,
                        format!("vertex element has no scalar property {n}"),
                    )
                })
        })
        .collect::<Result<_, _>>()?;
    let fi = elements.iter().position(|e| e.name == "face");
    let face_prop = match fi {
        Some(fi) => Some(
            elements[fi]
                .props
                .iter()
                .position(|p| matches!(p, Prop::List(n, _, _) if n == "vertex_indices" || n == "vertex_index"))
                .ok_or_else(|| syntax(header_lines, "face element has no vertex_indices list".into()))?,
        ),
        None => None,
    };
    let nv = elements[vi].count;
    let mut vertices: Vec<Vec3> = Vec::with_capacity(nv.min(1 << 24));
    let mut indices: Vec<u32> = Vec::new();
    let mut poly: Vec<f64> = Vec::new();
    // Where (line or offset) each face started, for index-range errors.
    let mut face_at: Vec<(usize, usize)> = Vec::new(); // (location, first index position)

    if binary {
        let mut off = pos;
        for (ei, e) in elements.iter().enumerate() {
            for row in 0..e.count {
                let mut coord = [0.0f64; 3];
                let row_off = off;
                for (pi, p) in e.props.iter().enumerate() {
                    match p {
                        Prop::Scalar(_, ty) => {
                            let b = bytes.get(off..off + ty.size()).ok_or_else(|| {
                                binerr(off, format!("truncated in element {} row {row}", e.name))
                            })?;
                            let v = ty.read_le(b);
                            off += ty.size();
                            if ei == vi {
                                if let Some(k) = xyz.iter().position(|&x| x == pi) {
                                    coord[k] = v;
                                }
                            }
                        }
                        Prop::List(_, ct, it) => {
                            let b = bytes.get(off..off + ct.size()).ok_or_else(|| {
                                binerr(off, format!("truncated in element {} row {row}", e.name))
                            })?;
                            let n = ct.read_le(b);
                            if !(n >= 0.0) || n > 1e6 {
                                return Err(binerr(
                                    off,
                                    format!("bad list length {n} in element {} row {row}", e.name),
                                ));
                            }
                            off += ct.size();
                            let n = n as usize;
                            let need = n * it.size();
                            let data = bytes.get(off..off + need).ok_or_else(|| {
                                binerr(off, format!("truncated in element {} row {row}", e.name))
                            })?;
                            if Some(ei) == fi && Some(pi) == face_prop {
                                poly.clear();
                                poly.extend(data.chunks_exact(it.size()).map(|c| it.read_le(c)));
                                push_face(&poly, &mut indices, &mut face_at, row_off)
                                    .map_err(|m| binerr(row_off, format!("face {row}: {m}")))?;
                            }
                            off += need;
                        }
                    }
                }
                if ei == vi {
                    let v = Vec3::new(coord[0] as f32, coord[1] as f32, coord[2] as f32);
                    if !v.is_finite() {
                        return Err(binerr(row_off, format!("vertex {row} is not finite ({v})")));
                    }
                    vertices.push(v);
                }
            }
        }
        let loc_err = |at: usize, m: String| binerr(at, m);
        check_ranges(&indices, &face_at, nv, loc_err)?;
    } else {
        let text = String::from_utf8_lossy(&bytes[pos..]);
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (header_lines + i + 1, l));
        for (ei, e) in elements.iter().enumerate() {
            for row in 0..e.count {
                let Some((ln, l)) = lines.next() else {
                    return Err(syntax(
                        header_lines + text.lines().count(),
                        format!(
                            "file ends in element {} at row {row} of {}",
                            e.name, e.count
                        ),
                    ));
                };
                let mut toks = l.split_ascii_whitespace();
                let mut num = |what: &str| -> Result<f64, LoadError> {
                    let t = toks.next().ok_or_else(|| {
                        syntax(
                            ln,
                            format!("too few values in {} row {row} ({what})", e.name),
                        )
                    })?;
                    t.parse::<f64>()
                        .map_err(|_| syntax(ln, format!("value {t:?} is not a number ({what})")))
                };
                let mut coord = [0.0f64; 3];
                for (pi, p) in e.props.iter().enumerate() {
                    match p {
                        Prop::Scalar(n, _) => {
                            let v = num(n)?;
                            if ei == vi {
                                if let Some(k) = xyz.iter().position(|&x| x == pi) {
                                    coord[k] = v;
                                }
                            }
                        }
                        Prop::List(n, _, _) => {
                            let c = num(n)?;
                            if !(c >= 0.0) || c.fract() != 0.0 || c > 1e6 {
                                return Err(syntax(ln, format!("bad list length {c}")));
                            }
                            poly.clear();
                            for _ in 0..c as usize {
                                poly.push(num(n)?);
                            }
                            if Some(ei) == fi && Some(pi) == face_prop {
                                push_face(&poly, &mut indices, &mut face_at, ln)
                                    .map_err(|m| syntax(ln, m))?;
                            }
                        }
                    }
                }
                if ei == vi {
                    let v = Vec3::new(coord[0] as f32, coord[1] as f32, coord[2] as f32);
                    if !v.is_finite() {
                        return Err(syntax(ln, format!("vertex {row} is not finite ({v})")));
                    }
                    vertices.push(v);
                }
            }
        }
        check_ranges(&indices, &face_at, nv, syntax)?;
    }
    if indices.is_empty() {
        return Err(syntax(header_lines, "no faces".into()));
    }
    axes.apply(&mut vertices, &mut indices);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string());
    Ok(vec![RawBlock {
        id: 0,
        origin: format!("{name}#0"),
        vertices,
        indices,
    }])
}

fn push_face(
    poly: &[f64],
    indices: &mut Vec<u32>,
    face_at: &mut Vec<(usize, usize)>,
    at: usize,
) -> Result<(), String> {
    if poly.len() < 3 {
        return Err(format!("face has {} vertices, need at least 3", poly.len()));
    }
    if let Some(bad) = poly
        .iter()
        .find(|&&i| !(i >= 0.0) || i.fract() != 0.0 || i > u32::MAX as f64)
    {
        return Err(format!("face index {bad} is not a valid index"));
    }
    face_at.push((at, indices.len()));
    for k in 1..poly.len() - 1 {
        indices.extend([poly[0] as u32, poly[k] as u32, poly[k + 1] as u32]);
    }
    Ok(())
}

fn check_ranges(
    indices: &[u32],
    face_at: &[(usize, usize)],
    nv: usize,
    err: impl Fn(usize, String) -> LoadError,
) -> Result<(), LoadError> {
    if let Some(p) = indices.iter().position(|&i| i as usize >= nv) {
        let f = face_at.partition_point(|&(_, start)| start <= p) - 1;
        return Err(err(
            face_at[f].0,
            format!(
                "face {f}: index {} is out of range ({nv} vertices)",
                indices[p]
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const ASCII: &str = "ply\nformat ascii 1.0\ncomment test\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0 1\n1 0 0 1\n1 1 0 1\n0 1 0 1\n4 0 1 2 3\n";

    fn parse(b: &[u8]) -> Result<Vec<RawBlock>, LoadError> {
        parse_ply(b, Path::new("t.ply"), Axes::Z_UP)
    }

    fn binary(nv_claim: usize, bad_index: bool, truncate: usize) -> Vec<u8> {
        let mut b = format!(
            "ply\nformat binary_little_endian 1.0\nelement vertex {nv_claim}\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar uint vertex_indices\nend_header\n"
        )
        .into_bytes();
        for v in [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]] {
            for c in v {
                b.extend(c.to_le_bytes());
            }
        }
        b.push(3);
        for i in [0u32, 1, if bad_index { 5 } else { 2 }] {
            b.extend(i.to_le_bytes());
        }
        b.truncate(b.len() - truncate);
        b
    }

    #[test]
    fn ascii_quad_with_extra_property_is_fan_triangulated() {
        let b = parse(ASCII.as_bytes()).expect("parse");
        assert_eq!(b[0].vertices.len(), 4);
        assert_eq!(b[0].indices, vec![0, 1, 2, 0, 2, 3]);
    }

    #[test]
    fn binary_little_endian_triangle_parses() {
        let b = parse(&binary(3, false, 0)).expect("parse");
        assert_eq!(b[0].indices, vec![0, 1, 2]);
        assert_eq!(b[0].vertices[1], Vec3::X);
    }

    #[test]
    fn malformed_binary_files_are_rejected_with_offsets() {
        let e = parse(&binary(3, false, 2)).expect_err("truncated");
        assert!(
            e.to_string().contains("t.ply: at byte") && e.to_string().contains("truncated"),
            "{e}"
        );
        let e = parse(&binary(3, true, 0)).expect_err("bad index");
        assert!(e.to_string().contains("out of range"), "{e}");
        // Claims 4 vertices but holds 3: the face bytes are eaten as vertex 4, then it fails.
        let e = parse(&binary(4, false, 0)).expect_err("wrong count");
        assert!(e.to_string().starts_with("t.ply: at byte"), "{e}");
    }

    #[test]
    fn malformed_ascii_files_are_rejected_with_lines() {
        let cases = [
            (
                ASCII.replace("1 1 0 1", "1 one 0 1"),
                "t.ply:14:",
                "not a number",
            ),
            (
                ASCII.replace("1 1 0 1", "1 nan 0 1"),
                "t.ply:14:",
                "not finite",
            ),
            (
                ASCII.replace("4 0 1 2 3", "4 0 1 2 9"),
                "t.ply:16:",
                "out of range",
            ),
            (
                ASCII.replace("4 0 1 2 3", "2 0 1"),
                "t.ply:16:",
                "need at least 3",
            ),
            (
                ASCII.replace("4 0 1 2 3\n", ""),
                "t.ply:",
                "file ends in element face",
            ),
            (
                ASCII.replace("format ascii", "format binary_big_endian"),
                "t.ply:2:",
                "unsupported format",
            ),
            (
                ASCII.replace("property float y", "property float q"),
                "t.ply:",
                "no scalar property y",
            ),
            (
                ASCII.replace("end_header\n", ""),
                "t.ply:",
                "unrecognised header",
            ),
            ("plx\n".to_string(), "t.ply:1:", "not a PLY"),
        ];
        for (src, loc, what) in cases {
            let e = parse(src.as_bytes()).expect_err(what);
            let s = e.to_string();
            assert!(s.starts_with(loc) && s.contains(what), "{s}");
        }
    }
}
