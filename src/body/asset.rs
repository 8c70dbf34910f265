//! Loading the committed binary body asset (`assets/body/dip_body.bin`).
//!
//! The asset is written by `training/body/convert_anny.py`; its format is documented in
//! `docs/body.md`. In short: a 72-byte header (magic, version, counts, payload length, sha256
//! of the payload), then tagged sections `JNAM JPAR JNTS VERT FACE SKJT SKWT MARK MNAM VSET`,
//! all little-endian. Every field is validated on load.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use glam::Vec3;
use sha2::{Digest, Sha256};

use super::model::{BodyModel, MAX_INFLUENCES, NUM_MARKERS, Skin, VertexSet};
use super::skeleton::{JOINT_NAMES, NUM_JOINTS, PARENTS};

/// First 8 bytes of every body asset.
pub const MAGIC: [u8; 8] = *b"DIPBODY\0";
/// The format version this build reads.
pub const FORMAT_VERSION: u32 = 1;
/// Header size in bytes: magic, 8 `u32`s, sha256.
pub const HEADER_LEN: usize = 72;
/// Largest accepted deviation of a vertex's skin-weight sum from 1.
pub const WEIGHT_SUM_TOLERANCE: f32 = 1e-4;
/// Vertex sets every asset must hold.
pub const REQUIRED_VERTEX_SETS: [&str; 6] = [
    "left_heel",
    "left_toe",
    "right_heel",
    "right_toe",
    "gluteus",
    "back",
];
/// Where the embedded asset lives in the repository.
pub const EMBEDDED_PATH: &str = "assets/body/dip_body.bin";

static EMBEDDED_BYTES: &[u8] = include_bytes!("../../assets/body/dip_body.bin");

/// Section tags in file order.
const SECTIONS: [&str; 10] = [
    "JNAM", "JPAR", "JNTS", "VERT", "FACE", "SKJT", "SKWT", "MARK", "MNAM", "VSET",
];

/// Why a body asset was rejected.
#[derive(Debug, thiserror::Error)]
pub enum AssetError {
    /// The file could not be read.
    #[error("{}: cannot read body asset: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file was read but its content is invalid.
    #[error("{}: {source}", path.display())]
    InFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        source: Box<AssetError>,
    },
    /// The first bytes are not [`MAGIC`].
    #[error("not a dip body asset: magic is {found:?}, expected {MAGIC:?}")]
    BadMagic {
        /// The first 8 bytes.
        found: [u8; 8],
    },
    /// A format version this build cannot read.
    #[error("unsupported body asset version {found} (this build reads {FORMAT_VERSION})")]
    UnsupportedVersion {
        /// The version in the header.
        found: u32,
    },
    /// The data ends before a field.
    #[error("truncated: {what} needs {needed} bytes at offset {offset}, only {available} left")]
    Truncated {
        /// The field being read.
        what: &'static str,
        /// Byte offset of the field.
        offset: usize,
        /// Bytes the field needs.
        needed: usize,
        /// Bytes left.
        available: usize,
    },
    /// The payload length in the header disagrees with the data.
    #[error("header says the payload is {declared} bytes but {actual} follow the header")]
    LengthMismatch {
        /// Payload length in the header.
        declared: usize,
        /// Bytes after the header.
        actual: usize,
    },
    /// The payload does not hash to the stored sha256.
    #[error("checksum mismatch: header has sha256 {expected}, payload hashes to {actual}")]
    ChecksumMismatch {
        /// Hex sha256 stored in the header.
        expected: String,
        /// Hex sha256 of the payload.
        actual: String,
    },
    /// A count in the header that this build cannot accept.
    #[error("{what} is {found}, expected {expected}")]
    CountMismatch {
        /// Which count.
        what: &'static str,
        /// The count in the file.
        found: usize,
        /// The count required.
        expected: String,
    },
    /// A section tag other than the one expected at this place.
    #[error("section {index}: expected tag {expected}, found {found:?}")]
    UnexpectedSection {
        /// Section number (0-based).
        index: usize,
        /// The tag expected.
        expected: &'static str,
        /// The 4 bytes found.
        found: [u8; 4],
    },
    /// A section whose length disagrees with the header's counts or its own content.
    #[error("section {tag} is {found} bytes, expected {expected}")]
    SectionLength {
        /// The section tag.
        tag: &'static str,
        /// Its length in the file.
        found: usize,
        /// The length its content requires.
        expected: usize,
    },
    /// Bytes after the last section.
    #[error("{len} trailing bytes after the last section")]
    TrailingBytes {
        /// How many.
        len: usize,
    },
    /// An index that points outside what it indexes.
    #[error("{what} {index} is {value}, outside 0..{bound}")]
    IndexOutOfRange {
        /// What the index is (face corner, marker, skin joint...).
        what: &'static str,
        /// Which element holds it.
        index: usize,
        /// The index value.
        value: u64,
        /// One past the largest valid value.
        bound: usize,
    },
    /// A NaN or infinite coordinate or weight.
    #[error("{what} {index} is not finite")]
    NonFinite {
        /// What the value is.
        what: &'static str,
        /// Which element.
        index: usize,
    },
    /// A negative skin weight.
    #[error("vertex {vertex}: negative skin weight {weight}")]
    NegativeWeight {
        /// The vertex.
        vertex: usize,
        /// The weight.
        weight: f32,
    },
    /// Skin weights that do not sum to 1.
    #[error(
        "vertex {vertex}: skin weights sum to {sum}, expected 1 (tolerance {WEIGHT_SUM_TOLERANCE})"
    )]
    WeightSum {
        /// The vertex.
        vertex: usize,
        /// The sum.
        sum: f32,
    },
    /// A name that is not valid UTF-8 or is empty.
    #[error("{what} {index}: name is empty or not UTF-8")]
    BadName {
        /// Whose name.
        what: &'static str,
        /// Which one.
        index: usize,
    },
    /// A joint name that differs from the skeleton's.
    #[error("joint {index} is named {found:?}, the skeleton expects {expected:?}")]
    JointName {
        /// The joint.
        index: usize,
        /// Name in the file.
        found: String,
        /// Name in [`JOINT_NAMES`].
        expected: &'static str,
    },
    /// A joint parent that differs from the skeleton's.
    #[error("joint {index} has parent {found}, the skeleton expects {expected}")]
    JointParent {
        /// The joint.
        index: usize,
        /// Parent in the file.
        found: i8,
        /// Parent in [`PARENTS`].
        expected: i8,
    },
    /// Two markers or two vertex sets with one name.
    #[error("{what} name {name:?} appears twice")]
    DuplicateName {
        /// Markers or vertex sets.
        what: &'static str,
        /// The name.
        name: String,
    },
    /// A vertex set every asset must hold is missing.
    #[error("vertex set {name:?} is missing")]
    MissingVertexSet {
        /// The set's name.
        name: &'static str,
    },
    /// A vertex set without vertices.
    #[error("vertex set {name:?} is empty")]
    EmptyVertexSet {
        /// The set's name.
        name: String,
    },
}

/// A bounds-checked little-endian reader over the asset bytes.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], AssetError> {
        let available = self.bytes.len() - self.pos;
        if n > available {
            return Err(AssetError::Truncated {
                what,
                offset: self.pos,
                needed: n,
                available,
            });
        }
        let s = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], AssetError> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N, what)?);
        Ok(out)
    }

    fn u8(&mut self, what: &'static str) -> Result<u8, AssetError> {
        Ok(self.array::<1>(what)?[0])
    }

    fn u32(&mut self, what: &'static str) -> Result<u32, AssetError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    fn f32(&mut self, what: &'static str) -> Result<f32, AssetError> {
        Ok(f32::from_le_bytes(self.array(what)?))
    }

    fn remaining(&self) -> usize {
        self.bytes.len() - self.pos
    }

    /// A `u8` length then that many UTF-8 bytes (non-empty).
    fn name(&mut self, what: &'static str, index: usize) -> Result<String, AssetError> {
        let len = self.u8(what)? as usize;
        let b = self.take(len, what)?;
        match std::str::from_utf8(b) {
            Ok(s) if !s.is_empty() => Ok(s.to_owned()),
            _ => Err(AssetError::BadName { what, index }),
        }
    }

    /// The next section, which must carry `tag`; returns a reader over its content.
    fn section(&mut self, index: usize) -> Result<Reader<'a>, AssetError> {
        let expected = SECTIONS[index];
        let found: [u8; 4] = self.array(expected)?;
        if found.as_slice() != expected.as_bytes() {
            return Err(AssetError::UnexpectedSection {
                index,
                expected,
                found,
            });
        }
        let len = self.u32(expected)? as usize;
        let bytes = self.take(len, expected)?;
        Ok(Reader { bytes, pos: 0 })
    }

    /// Checks a section holds exactly `expected` bytes.
    fn expect_len(&self, tag: &'static str, expected: usize) -> Result<(), AssetError> {
        if self.bytes.len() != expected {
            return Err(AssetError::SectionLength {
                tag,
                found: self.bytes.len(),
                expected,
            });
        }
        Ok(())
    }

    /// Checks a variable-length section was consumed exactly.
    fn finish(&self, tag: &'static str) -> Result<(), AssetError> {
        if self.remaining() != 0 {
            return Err(AssetError::SectionLength {
                tag,
                found: self.bytes.len(),
                expected: self.pos,
            });
        }
        Ok(())
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn count(what: &'static str, found: u32, expected: usize) -> Result<(), AssetError> {
    if found as usize != expected {
        return Err(AssetError::CountMismatch {
            what,
            found: found as usize,
            expected: expected.to_string(),
        });
    }
    Ok(())
}

fn finite_vec3(r: &mut Reader<'_>, what: &'static str, index: usize) -> Result<Vec3, AssetError> {
    let v = Vec3::new(r.f32(what)?, r.f32(what)?, r.f32(what)?);
    if !v.is_finite() {
        return Err(AssetError::NonFinite { what, index });
    }
    Ok(v)
}

fn vertex_index(
    r: &mut Reader<'_>,
    what: &'static str,
    index: usize,
    num_vertices: usize,
) -> Result<u32, AssetError> {
    let i = r.u32(what)?;
    if i as usize >= num_vertices {
        return Err(AssetError::IndexOutOfRange {
            what,
            index,
            value: u64::from(i),
            bound: num_vertices,
        });
    }
    Ok(i)
}

impl BodyModel {
    /// Parses and validates a body asset (see `docs/body.md` for the format).
    ///
    /// # Errors
    /// Any [`AssetError`] other than `Io` / `InFile`: bad magic or version, truncation,
    /// length or checksum mismatch, counts or names that disagree with the skeleton,
    /// out-of-range indices, non-finite values, skin weights that do not sum to 1, missing or
    /// empty vertex sets.
    pub fn from_bytes(bytes: &[u8]) -> Result<BodyModel, AssetError> {
        let mut h = Reader { bytes, pos: 0 };
        let magic: [u8; 8] = h.array("magic")?;
        if magic != MAGIC {
            return Err(AssetError::BadMagic { found: magic });
        }
        let version = h.u32("version")?;
        if version != FORMAT_VERSION {
            return Err(AssetError::UnsupportedVersion { found: version });
        }
        let num_joints = h.u32("joint count")?;
        let num_vertices = h.u32("vertex count")? as usize;
        let num_faces = h.u32("face count")? as usize;
        let max_influences = h.u32("influence count")?;
        let num_markers = h.u32("marker count")?;
        let num_sets = h.u32("vertex set count")? as usize;
        let payload_len = h.u32("payload length")? as usize;
        let sha: [u8; 32] = h.array("sha256")?;
        debug_assert_eq!(h.pos, HEADER_LEN);
        count("joint count", num_joints, NUM_JOINTS)?;
        count("influence count", max_influences, MAX_INFLUENCES)?;
        count("marker count", num_markers, NUM_MARKERS)?;
        if num_vertices == 0 || num_vertices > u32::MAX as usize / 16 {
            return Err(AssetError::CountMismatch {
                what: "vertex count",
                found: num_vertices,
                expected: "1 or more".into(),
            });
        }
        if num_faces > u32::MAX as usize / 16 {
            return Err(AssetError::CountMismatch {
                what: "face count",
                found: num_faces,
                expected: "less than 2^28".into(),
            });
        }

        let payload = &bytes[HEADER_LEN..];
        if payload.len() != payload_len {
            return Err(AssetError::LengthMismatch {
                declared: payload_len,
                actual: payload.len(),
            });
        }
        let digest = Sha256::digest(payload);
        if digest.as_slice() != sha {
            return Err(AssetError::ChecksumMismatch {
                expected: hex(&sha),
                actual: hex(&digest),
            });
        }

        let mut p = Reader {
            bytes: payload,
            pos: 0,
        };

        // JNAM: joint names, checked against the skeleton.
        let mut s = p.section(0)?;
        for (index, expected) in JOINT_NAMES.iter().enumerate() {
            let found = s.name("joint name", index)?;
            if found != *expected {
                return Err(AssetError::JointName {
                    index,
                    found,
                    expected,
                });
            }
        }
        s.finish("JNAM")?;

        // JPAR: joint parents, checked against the skeleton.
        let mut s = p.section(1)?;
        s.expect_len("JPAR", NUM_JOINTS)?;
        for (index, expected) in PARENTS.iter().enumerate() {
            let found = s.u8("joint parent")? as i8;
            if found != *expected {
                return Err(AssetError::JointParent {
                    index,
                    found,
                    expected: *expected,
                });
            }
        }

        // JNTS: rest joint centres.
        let mut s = p.section(2)?;
        s.expect_len("JNTS", NUM_JOINTS * 12)?;
        let mut rest_joints = [Vec3::ZERO; NUM_JOINTS];
        for (j, slot) in rest_joints.iter_mut().enumerate() {
            *slot = finite_vec3(&mut s, "rest joint", j)?;
        }

        // VERT: rest vertices.
        let mut s = p.section(3)?;
        s.expect_len("VERT", num_vertices * 12)?;
        let mut vertices = Vec::with_capacity(num_vertices);
        for v in 0..num_vertices {
            vertices.push(finite_vec3(&mut s, "vertex", v)?);
        }

        // FACE: triangles.
        let mut s = p.section(4)?;
        s.expect_len("FACE", num_faces * 12)?;
        let mut faces = Vec::with_capacity(num_faces);
        for f in 0..num_faces {
            let mut tri = [0u32; 3];
            for corner in &mut tri {
                *corner = vertex_index(&mut s, "face", f, num_vertices)?;
            }
            faces.push(tri);
        }

        // SKJT + SKWT: skinning.
        let mut sj = p.section(5)?;
        sj.expect_len("SKJT", num_vertices * MAX_INFLUENCES)?;
        let mut sw = p.section(6)?;
        sw.expect_len("SKWT", num_vertices * MAX_INFLUENCES * 4)?;
        let mut skin = Vec::with_capacity(num_vertices);
        for v in 0..num_vertices {
            let mut k = Skin::default();
            for slot in 0..MAX_INFLUENCES {
                let j = sj.u8("skin joint")?;
                if j as usize >= NUM_JOINTS {
                    return Err(AssetError::IndexOutOfRange {
                        what: "skin joint of vertex",
                        index: v,
                        value: u64::from(j),
                        bound: NUM_JOINTS,
                    });
                }
                k.joints[slot] = j;
            }
            for slot in 0..MAX_INFLUENCES {
                let w = sw.f32("skin weight")?;
                if !w.is_finite() {
                    return Err(AssetError::NonFinite {
                        what: "skin weight of vertex",
                        index: v,
                    });
                }
                if w < 0.0 {
                    return Err(AssetError::NegativeWeight {
                        vertex: v,
                        weight: w,
                    });
                }
                k.weights[slot] = w;
            }
            let sum: f32 = k.weights.iter().sum();
            if (sum - 1.0).abs() > WEIGHT_SUM_TOLERANCE {
                return Err(AssetError::WeightSum { vertex: v, sum });
            }
            skin.push(k);
        }

        // MARK + MNAM: markers.
        let mut s = p.section(7)?;
        s.expect_len("MARK", NUM_MARKERS * 4)?;
        let mut markers = [0u32; NUM_MARKERS];
        for (m, slot) in markers.iter_mut().enumerate() {
            *slot = vertex_index(&mut s, "marker", m, num_vertices)?;
        }
        let mut s = p.section(8)?;
        let mut marker_names: Vec<String> = Vec::with_capacity(NUM_MARKERS);
        for m in 0..NUM_MARKERS {
            let name = s.name("marker name", m)?;
            if marker_names.contains(&name) {
                return Err(AssetError::DuplicateName {
                    what: "marker",
                    name,
                });
            }
            marker_names.push(name);
        }
        s.finish("MNAM")?;

        // VSET: named vertex sets.
        let mut s = p.section(9)?;
        // No preallocation: `num_sets` is not yet checked against the data.
        let mut vertex_sets: Vec<VertexSet> = Vec::new();
        for set in 0..num_sets {
            let name = s.name("vertex set name", set)?;
            if vertex_sets.iter().any(|vs| vs.name == name) {
                return Err(AssetError::DuplicateName {
                    what: "vertex set",
                    name,
                });
            }
            let n = s.u32("vertex set size")? as usize;
            if n == 0 {
                return Err(AssetError::EmptyVertexSet { name });
            }
            if n > s.remaining() / 4 {
                return Err(AssetError::Truncated {
                    what: "vertex set indices",
                    offset: s.pos,
                    needed: n.saturating_mul(4),
                    available: s.remaining(),
                });
            }
            let mut idx = Vec::with_capacity(n);
            for _ in 0..n {
                idx.push(vertex_index(
                    &mut s,
                    "vertex set element",
                    set,
                    num_vertices,
                )?);
            }
            vertex_sets.push(VertexSet {
                name,
                vertices: idx,
            });
        }
        s.finish("VSET")?;
        if p.remaining() != 0 {
            return Err(AssetError::TrailingBytes { len: p.remaining() });
        }
        for name in REQUIRED_VERTEX_SETS {
            if !vertex_sets.iter().any(|vs| vs.name == name) {
                return Err(AssetError::MissingVertexSet { name });
            }
        }

        Ok(BodyModel {
            version,
            rest_joints,
            vertices,
            faces,
            skin,
            marker_names,
            markers,
            vertex_sets,
        })
    }

    /// Reads and validates a body asset file.
    ///
    /// # Errors
    /// [`AssetError::Io`] if the file cannot be read, otherwise [`AssetError::InFile`] naming
    /// the file and wrapping the [`BodyModel::from_bytes`] error.
    pub fn load(path: impl AsRef<Path>) -> Result<BodyModel, AssetError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| AssetError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        BodyModel::from_bytes(&bytes).map_err(|e| AssetError::InFile {
            path: path.to_path_buf(),
            source: Box::new(e),
        })
    }

    /// The body asset compiled into this crate (`assets/body/dip_body.bin`), parsed once.
    ///
    /// # Panics
    /// If the embedded asset is invalid, which the crate's tests rule out.
    pub fn embedded() -> &'static BodyModel {
        static MODEL: OnceLock<BodyModel> = OnceLock::new();
        MODEL.get_or_init(|| match BodyModel::from_bytes(EMBEDDED_BYTES) {
            Ok(model) => model,
            Err(e) => panic!("{EMBEDDED_PATH} (embedded): {e}"),
        })
    }

    /// The raw bytes of the embedded asset.
    pub fn embedded_bytes() -> &'static [u8] {
        EMBEDDED_BYTES
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::skeleton::{MIRROR, joint};

    fn embedded_copy() -> Vec<u8> {
        BodyModel::embedded_bytes().to_vec()
    }

    /// Recomputes the header checksum after a test edits the payload.
    fn reseal(bytes: &mut [u8]) {
        let digest = Sha256::digest(&bytes[HEADER_LEN..]);
        bytes[40..72].copy_from_slice(&digest);
    }

    /// Absolute offset of the content of section `tag`.
    fn section_offset(bytes: &[u8], tag: &str) -> usize {
        let mut pos = HEADER_LEN;
        loop {
            let len = u32::from_le_bytes(bytes[pos + 4..pos + 8].try_into().expect("4 bytes"));
            if &bytes[pos..pos + 4] == tag.as_bytes() {
                return pos + 8;
            }
            pos += 8 + len as usize;
        }
    }

    fn put_u32(bytes: &mut [u8], at: usize, v: u32) {
        bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
    }

    fn put_f32(bytes: &mut [u8], at: usize, v: f32) {
        bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
    }

    fn err(bytes: &[u8]) -> AssetError {
        match BodyModel::from_bytes(bytes) {
            Ok(_) => panic!("malformed asset was accepted"),
            Err(e) => e,
        }
    }

    fn body() -> &'static BodyModel {
        BodyModel::embedded()
    }

    fn set(name: &str) -> Vec<Vec3> {
        let b = body();
        let s = b
            .vertex_set(name)
            .unwrap_or_else(|| panic!("vertex set {name} missing"));
        s.vertices.iter().map(|&i| b.vertices[i as usize]).collect()
    }

    fn marker(name: &str) -> Vec3 {
        let b = body();
        let m = b
            .marker_names
            .iter()
            .position(|n| n == name)
            .expect("marker exists");
        b.vertices[b.markers[m] as usize]
    }

    // ---- malformed input ----

    #[test]
    fn truncated_asset_is_rejected_at_every_length_without_panicking() {
        let bytes = embedded_copy();
        for cut in [
            0,
            1,
            7,
            8,
            11,
            40,
            HEADER_LEN - 1,
            HEADER_LEN,
            HEADER_LEN + 5,
            bytes.len() - 1,
        ] {
            let e = err(&bytes[..cut]);
            assert!(
                matches!(
                    e,
                    AssetError::Truncated { .. } | AssetError::LengthMismatch { .. }
                ),
                "cut at {cut}: {e}"
            );
        }
    }

    #[test]
    fn truncation_inside_a_resealed_payload_is_reported_not_panicked() {
        let bytes = embedded_copy();
        // Cut the payload at many places, fix the header so only the sections are wrong.
        for cut in (HEADER_LEN..bytes.len()).step_by(9973) {
            let mut b = bytes[..cut].to_vec();
            let len = (cut - HEADER_LEN) as u32;
            put_u32(&mut b, 36, len);
            reseal(&mut b);
            let e = err(&b);
            assert!(
                matches!(
                    e,
                    AssetError::Truncated { .. } | AssetError::SectionLength { .. }
                ),
                "cut at {cut}: {e}"
            );
        }
    }

    #[test]
    fn bad_magic_is_rejected() {
        let mut b = embedded_copy();
        b[0] = b'X';
        assert!(matches!(err(&b), AssetError::BadMagic { .. }));
    }

    #[test]
    fn unknown_version_is_rejected() {
        let mut b = embedded_copy();
        put_u32(&mut b, 8, FORMAT_VERSION + 1);
        assert!(matches!(err(&b), AssetError::UnsupportedVersion { found } if found == 2));
    }

    #[test]
    fn corrupted_payload_fails_the_checksum() {
        let mut b = embedded_copy();
        let at = section_offset(&b, "VERT") + 100;
        b[at] ^= 0x01;
        let e = err(&b);
        assert!(matches!(e, AssetError::ChecksumMismatch { .. }), "{e}");
    }

    #[test]
    fn trailing_bytes_after_the_payload_are_rejected() {
        let mut b = embedded_copy();
        b.push(0);
        assert!(matches!(err(&b), AssetError::LengthMismatch { .. }));
    }

    #[test]
    fn header_counts_that_disagree_with_the_sections_are_rejected() {
        let mut b = embedded_copy();
        let nv = u32::from_le_bytes(b[16..20].try_into().expect("4 bytes"));
        put_u32(&mut b, 16, nv + 1);
        assert!(matches!(
            err(&b),
            AssetError::SectionLength { tag: "VERT", .. }
        ));
        // Huge counts are refused from the section lengths, before any allocation.
        let mut b = embedded_copy();
        put_u32(&mut b, 16, u32::MAX / 16);
        assert!(matches!(
            err(&b),
            AssetError::SectionLength { tag: "VERT", .. }
        ));
        let mut b = embedded_copy();
        put_u32(&mut b, 32, u32::MAX);
        assert!(matches!(err(&b), AssetError::Truncated { .. }));
        let mut b = embedded_copy();
        put_u32(&mut b, 16, u32::MAX);
        assert!(matches!(
            err(&b),
            AssetError::CountMismatch {
                what: "vertex count",
                ..
            }
        ));
        let mut b = embedded_copy();
        put_u32(&mut b, 28, 66);
        assert!(matches!(
            err(&b),
            AssetError::CountMismatch {
                what: "marker count",
                ..
            }
        ));
    }

    #[test]
    fn out_of_range_face_index_is_rejected() {
        let mut b = embedded_copy();
        let nv = body().vertices.len() as u32;
        let at = section_offset(&b, "FACE") + 12 * 5 + 4;
        put_u32(&mut b, at, nv);
        reseal(&mut b);
        let e = err(&b);
        assert!(
            matches!(e, AssetError::IndexOutOfRange { what: "face", index: 5, value, .. } if value == u64::from(nv)),
            "{e}"
        );
    }

    #[test]
    fn out_of_range_marker_set_and_skin_indices_are_rejected() {
        let nv = body().vertices.len() as u32;
        let mut b = embedded_copy();
        let at = section_offset(&b, "MARK") + 4 * 3;
        put_u32(&mut b, at, nv + 7);
        reseal(&mut b);
        assert!(matches!(
            err(&b),
            AssetError::IndexOutOfRange {
                what: "marker",
                index: 3,
                ..
            }
        ));

        let mut b = embedded_copy();
        let at = section_offset(&b, "SKJT") + 4 * 10 + 1;
        b[at] = NUM_JOINTS as u8;
        reseal(&mut b);
        assert!(matches!(
            err(&b),
            AssetError::IndexOutOfRange {
                what: "skin joint of vertex",
                index: 10,
                ..
            }
        ));

        // First vertex of the first set: after its name (u8 length + bytes) and size.
        let mut b = embedded_copy();
        let at = section_offset(&b, "VSET");
        let name_len = b[at] as usize;
        put_u32(&mut b, at + 1 + name_len + 4, u32::MAX);
        reseal(&mut b);
        assert!(matches!(
            err(&b),
            AssetError::IndexOutOfRange {
                what: "vertex set element",
                index: 0,
                ..
            }
        ));
    }

    #[test]
    fn nan_vertex_and_infinite_joint_are_rejected() {
        let mut b = embedded_copy();
        let at = section_offset(&b, "VERT") + 12 * 42 + 8;
        put_f32(&mut b, at, f32::NAN);
        reseal(&mut b);
        assert!(matches!(
            err(&b),
            AssetError::NonFinite {
                what: "vertex",
                index: 42
            }
        ));

        let mut b = embedded_copy();
        let at = section_offset(&b, "JNTS") + 12 * 3;
        put_f32(&mut b, at, f32::INFINITY);
        reseal(&mut b);
        assert!(matches!(
            err(&b),
            AssetError::NonFinite {
                what: "rest joint",
                index: 3
            }
        ));
    }

    #[test]
    fn skin_weights_that_do_not_sum_to_one_are_rejected() {
        let mut b = embedded_copy();
        let at = section_offset(&b, "SKWT") + 16 * 9;
        let w0 = f32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"));
        put_f32(&mut b, at, w0 + 0.01);
        reseal(&mut b);
        assert!(matches!(err(&b), AssetError::WeightSum { vertex: 9, .. }));

        let mut b = embedded_copy();
        let at = section_offset(&b, "SKWT") + 16 * 2;
        put_f32(&mut b, at, f32::NAN);
        reseal(&mut b);
        assert!(matches!(
            err(&b),
            AssetError::NonFinite {
                what: "skin weight of vertex",
                index: 2
            }
        ));
    }

    #[test]
    fn a_joint_name_other_than_the_skeletons_is_rejected() {
        let mut b = embedded_copy();
        // "pelvis" -> "pelviz"
        let at = section_offset(&b, "JNAM") + 6;
        b[at] = b'z';
        reseal(&mut b);
        let e = err(&b);
        assert!(matches!(e, AssetError::JointName { index: 0, .. }), "{e}");
    }

    #[test]
    fn load_names_the_file_in_its_errors() {
        let dir = std::env::temp_dir().join(format!("dip-asset-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let missing = dir.join("missing.bin");
        let e = BodyModel::load(&missing).expect_err("missing file");
        assert!(matches!(e, AssetError::Io { .. }));
        assert!(e.to_string().contains("missing.bin"), "{e}");

        let bad = dir.join("bad_magic.bin");
        let mut b = embedded_copy();
        b[1] = 0;
        std::fs::write(&bad, &b).expect("write");
        let e = BodyModel::load(&bad).expect_err("bad magic");
        let msg = e.to_string();
        assert!(
            msg.contains("bad_magic.bin") && msg.contains("magic"),
            "{msg}"
        );

        let good = dir.join("good.bin");
        std::fs::write(&good, BodyModel::embedded_bytes()).expect("write");
        assert_eq!(&BodyModel::load(&good).expect("valid file"), body());
        let _ = std::fs::remove_dir_all(&dir);
    }

    // ---- the embedded asset ----

    #[test]
    fn embedded_asset_has_the_documented_counts() {
        let b = body();
        assert_eq!(b.version, FORMAT_VERSION);
        assert_eq!(b.vertices.len(), 13_380);
        assert_eq!(b.faces.len(), 26_756);
        assert_eq!(b.skin.len(), b.vertices.len());
        assert_eq!(b.marker_names.len(), NUM_MARKERS);
        // Sizes in docs/body.md.
        let sizes = [
            ("left_heel", 36),
            ("left_toe", 368),
            ("right_heel", 36),
            ("right_toe", 368),
            ("gluteus", 151),
            ("back", 334),
        ];
        for (name, n) in sizes {
            assert_eq!(set(name).len(), n, "{name}");
        }
        // Every vertex is used by some face.
        let mut used = vec![false; b.vertices.len()];
        for f in &b.faces {
            for &i in f {
                used[i as usize] = true;
            }
        }
        assert!(used.iter().all(|&u| u));
    }

    #[test]
    fn rest_joints_sit_at_the_documented_places() {
        let j = &body().rest_joints;
        // The converter puts the pelvis on the z axis.
        assert!(j[joint::PELVIS].x.abs() < 1e-6 && j[joint::PELVIS].y.abs() < 1e-6);
        // Numbers in docs/body.md (converter report), to 1 mm.
        assert!(
            (j[joint::PELVIS].z - 0.8894).abs() < 1e-3,
            "{}",
            j[joint::PELVIS]
        );
        assert!((j[joint::LEFT_HIP].z - 0.8654).abs() < 1e-3);
        for (hip, knee, ankle) in [
            (joint::LEFT_HIP, joint::LEFT_KNEE, joint::LEFT_ANKLE),
            (joint::RIGHT_HIP, joint::RIGHT_KNEE, joint::RIGHT_ANKLE),
        ] {
            let leg = j[hip].distance(j[ankle]);
            assert!((leg - 0.8010).abs() < 1e-3, "hip-ankle {leg}");
            assert!(j[hip].z > j[knee].z && j[knee].z > j[ankle].z);
        }
        // Spine rises from the pelvis to the head; the head is the highest joint.
        let chain = [
            joint::PELVIS,
            joint::SPINE1,
            joint::SPINE2,
            joint::SPINE3,
            joint::NECK,
            joint::HEAD,
        ];
        assert!(chain.windows(2).all(|w| j[w[0]].z < j[w[1]].z));
        assert!(j.iter().all(|p| p.z <= j[joint::HEAD].z));
    }

    /// Cells of the markdown table rows of docs/body.md whose first cell satisfies `pick`.
    fn doc_rows(pick: impl Fn(&str) -> bool) -> Vec<Vec<String>> {
        include_str!("../../docs/body.md")
            .lines()
            .filter_map(|l| l.strip_prefix('|'))
            .map(|l| {
                l.split('|')
                    .map(|c| c.trim().to_owned())
                    .collect::<Vec<_>>()
            })
            .filter(|cells| pick(&cells[0]))
            .collect()
    }

    #[test]
    fn rest_joints_match_the_table_in_the_docs() {
        let rows = doc_rows(|c| JOINT_NAMES.contains(&c));
        assert_eq!(rows.len(), NUM_JOINTS);
        for row in rows {
            let j = JOINT_NAMES
                .iter()
                .position(|n| *n == row[0])
                .expect("joint name");
            let xyz: Vec<f32> = row[3]
                .trim_matches(|c| c == '(' || c == ')')
                .split(',')
                .map(|t| t.trim().parse().expect("number"))
                .collect();
            let documented = Vec3::new(xyz[0], xyz[1], xyz[2]);
            let got = body().rest_joints[j];
            assert!(
                (got - documented).abs().max_element() < 1e-4,
                "{}: {got} vs docs {documented}",
                row[0]
            );
        }
    }

    #[test]
    fn markers_match_the_table_in_the_docs() {
        let b = body();
        let rows = doc_rows(|c| c.chars().next().is_some_and(|ch| ch.is_ascii_uppercase()));
        let mut seen = 0;
        for row in rows.iter().filter(|r| {
            r.len() >= 6
                && r[4]
                    .chars()
                    .all(|c| c.is_ascii_digit() || c == ' ' || c == '/')
        }) {
            let names: Vec<&str> = row[0].split(" / ").collect();
            let ids: Vec<u32> = row[4]
                .split(" / ")
                .map(|t| t.parse().expect("vertex index"))
                .collect();
            assert_eq!(names.len(), ids.len(), "{row:?}");
            for (n, id) in names.iter().zip(ids) {
                let m = b
                    .marker_names
                    .iter()
                    .position(|x| x == n)
                    .unwrap_or_else(|| panic!("marker {n}"));
                assert_eq!(b.markers[m], id, "marker {n}");
                seen += 1;
            }
        }
        assert_eq!(seen, NUM_MARKERS);
    }

    #[test]
    fn rest_pose_is_left_right_symmetric_with_the_left_side_at_negative_x() {
        let b = body();
        for (i, name) in JOINT_NAMES.iter().enumerate() {
            let m = b.rest_joints[MIRROR[i]];
            let p = b.rest_joints[i];
            assert!(
                (p - Vec3::new(-m.x, m.y, m.z)).length() < 1e-4,
                "{name} is not the mirror of {}",
                JOINT_NAMES[MIRROR[i]]
            );
            if name.starts_with("left_") {
                assert!(p.x < -0.01, "{name} at x = {}", p.x);
            }
            if name.starts_with("right_") {
                assert!(p.x > 0.01, "{name} at x = {}", p.x);
            }
        }
        for (n, &v) in b.marker_names.iter().zip(&b.markers) {
            let p = b.vertices[v as usize];
            match n.as_bytes()[0] {
                b'L' => {
                    assert!(p.x < 0.0, "{n} at x = {}", p.x);
                    let q = marker(&format!("R{}", &n[1..]));
                    assert!(
                        (p - Vec3::new(-q.x, q.y, q.z)).length() < 1e-6,
                        "{n} not mirrored"
                    );
                }
                b'R' => assert!(p.x > 0.0, "{n} at x = {}", p.x),
                _ => assert_eq!(p.x, 0.0, "mid-line marker {n}"),
            }
        }
        let pairs = b.marker_names.iter().filter(|n| n.starts_with('L')).count();
        assert_eq!(
            NUM_MARKERS - 2 * pairs,
            7,
            "7 mid-line markers and 30 pairs"
        );
    }

    #[test]
    fn skin_of_lateral_vertices_is_on_their_own_side() {
        let b = body();
        for (v, k) in b.vertices.iter().zip(&b.skin) {
            let dominant = JOINT_NAMES[k.joints[0] as usize];
            if v.x < -0.05 {
                assert!(
                    !dominant.starts_with("right_"),
                    "vertex at {v} skinned to {dominant}"
                );
            }
            if v.x > 0.05 {
                assert!(
                    !dominant.starts_with("left_"),
                    "vertex at {v} skinned to {dominant}"
                );
            }
        }
    }

    #[test]
    fn mesh_is_closed_with_outward_winding_and_plausible_volume() {
        let b = body();
        let mut edges = std::collections::HashMap::new();
        let mut volume = 0.0f64;
        for f in &b.faces {
            for k in 0..3 {
                let (u, v) = (f[k], f[(k + 1) % 3]);
                *edges.entry((u.min(v), u.max(v))).or_insert(0u32) += 1;
            }
            let [p, q, r] = f.map(|i| b.vertices[i as usize].as_dvec3());
            volume += p.dot(q.cross(r)) / 6.0;
        }
        assert!(
            edges.values().all(|&n| n == 2),
            "an edge is not shared by exactly 2 triangles"
        );
        // Positive signed volume: outward winding. docs/body.md: 0.0549 m^3 (about 55 kg).
        assert!((volume - 0.0549).abs() < 1e-3, "volume {volume}");
    }

    #[test]
    fn mesh_and_skin_weights_are_mirror_symmetric() {
        let b = body();
        let key = |v: Vec3| {
            (
                (v.x * 1e5).round() as i64,
                (v.y * 1e5).round() as i64,
                (v.z * 1e5).round() as i64,
            )
        };
        let index: std::collections::HashMap<_, usize> = b
            .vertices
            .iter()
            .enumerate()
            .map(|(i, &v)| (key(v), i))
            .collect();
        let weights = |k: &Skin| {
            let mut w = [0.0f32; NUM_JOINTS];
            for (j, x) in k.joints.iter().zip(k.weights) {
                w[*j as usize] += x;
            }
            w
        };
        let mut worst = 0.0f32;
        for (i, v) in b.vertices.iter().enumerate() {
            let m = *index
                .get(&key(Vec3::new(-v.x, v.y, v.z)))
                .unwrap_or_else(|| panic!("vertex {i} at {v} has no mirror"));
            let (wi, wm) = (weights(&b.skin[i]), weights(&b.skin[m]));
            for j in 0..NUM_JOINTS {
                worst = worst.max((wi[j] - wm[MIRROR[j]]).abs());
            }
        }
        assert!(worst < 1e-5, "largest left/right weight difference {worst}");
    }

    #[test]
    fn body_height_and_feet_on_the_floor_are_plausible() {
        let b = body();
        let min_z = b.vertices.iter().map(|v| v.z).fold(f32::INFINITY, f32::min);
        let max_z = b
            .vertices
            .iter()
            .map(|v| v.z)
            .fold(f32::NEG_INFINITY, f32::max);
        assert_eq!(min_z, 0.0);
        assert!((1.6..1.9).contains(&max_z), "height {max_z}");
        assert!(
            (max_z - 1.6659).abs() < 1e-3,
            "height {max_z} (docs/body.md says 1.6659)"
        );
        for side in ["left", "right"] {
            let heel = set(&format!("{side}_heel"));
            let toe = set(&format!("{side}_toe"));
            let foot_min = heel
                .iter()
                .chain(&toe)
                .map(|v| v.z)
                .fold(f32::INFINITY, f32::min);
            assert!(foot_min < 0.002, "{side} foot lowest at {foot_min}");
            assert!(
                heel.iter().chain(&toe).all(|v| v.z <= 0.0151),
                "{side} sole vertex too high"
            );
            // Facing +y: the toes are in front of the heels.
            let mean_y = |s: &[Vec3]| s.iter().map(|v| v.y).sum::<f32>() / s.len() as f32;
            assert!(
                mean_y(&toe) > mean_y(&heel) + 0.1,
                "{side} toes not in front of heel"
            );
            let sign = if side == "left" { -1.0 } else { 1.0 };
            assert!(
                heel.iter().chain(&toe).all(|v| v.x * sign > 0.05),
                "{side} foot on wrong side"
            );
        }
        assert!(marker("LTOE").y > marker("LHEE").y + 0.15);
        assert!(marker("RFHD").y > marker("RBHD").y + 0.1);
        assert!(marker("STRN").y > marker("T10").y);
    }

    #[test]
    fn contact_sets_lie_where_sitting_and_lying_touch() {
        let j = &body().rest_joints;
        let glut = set("gluteus");
        assert!(
            glut.iter()
                .all(|v| v.y < j[joint::LEFT_HIP].y && v.z < j[joint::PELVIS].z + 1e-4)
        );
        // Behind the hips, between the thighs' top and the pelvis joint, about as many on
        // each side.
        let left = glut.iter().filter(|v| v.x < -1e-4).count();
        let right = glut.iter().filter(|v| v.x > 1e-4).count();
        assert!(
            left.abs_diff(right) <= 2 && left > 50,
            "{left} left, {right} right"
        );
        let back = set("back");
        assert!(
            back.iter()
                .all(|v| v.y < 0.0 && v.z > j[joint::PELVIS].z && v.z <= j[joint::NECK].z + 1e-4)
        );
        // The back is behind the torso's joints.
        let mean_y = back.iter().map(|v| v.y).sum::<f32>() / back.len() as f32;
        assert!(
            mean_y
                < j[joint::SPINE1]
                    .y
                    .min(j[joint::SPINE2].y)
                    .min(j[joint::SPINE3].y)
        );
    }
}
