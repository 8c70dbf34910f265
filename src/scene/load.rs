//! Shared loader pieces: axis conventions, load errors, and loading by file extension.

use std::path::{Path, PathBuf};

use glam::Vec3;
use thiserror::Error;

use super::mesh::RawBlock;

/// The up axis and handedness a file uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Up {
    /// Right-handed, +Z up (ours): unchanged.
    Z,
    /// Right-handed, +Y up (glTF, most OBJ/PLY): (x, y, z) -> (x, -z, y).
    Y,
    /// Right-handed, -Y up (ICL-NUIM): (x, y, z) -> (x, z, -y).
    NegY,
    /// Left-handed, +Y up (Unity, MRTK `.room`): (x, y, z) -> (x, z, y), winding flipped.
    UnityLeftHandedY,
}

/// How to normalise a file's coordinates to ours: right-handed metres, z up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Axes {
    /// The file's up axis / handedness.
    pub up: Up,
    /// Multiply coordinates by this to get metres (e.g. 0.01 for centimetres).
    pub scale: f32,
}

impl Axes {
    /// Already ours: z up, metres.
    pub const Z_UP: Axes = Axes {
        up: Up::Z,
        scale: 1.0,
    };
    /// +Y up, right-handed, metres.
    pub const Y_UP: Axes = Axes {
        up: Up::Y,
        scale: 1.0,
    };
    /// -Y up, right-handed, metres (ICL-NUIM reconstructions).
    pub const NEG_Y_UP: Axes = Axes {
        up: Up::NegY,
        scale: 1.0,
    };
    /// Unity: left-handed, +Y up, metres (MRTK `.room`).
    pub const UNITY: Axes = Axes {
        up: Up::UnityLeftHandedY,
        scale: 1.0,
    };

    /// Maps a file point to ours.
    pub fn map(&self, v: Vec3) -> Vec3 {
        let r = match self.up {
            Up::Z => v,
            Up::Y => Vec3::new(v.x, -v.z, v.y),
            Up::NegY => Vec3::new(v.x, v.z, -v.y),
            Up::UnityLeftHandedY => Vec3::new(v.x, v.z, v.y),
        };
        r * self.scale
    }

    /// True when the mapping changes handedness, so triangle winding must be reversed to keep
    /// front faces counter-clockwise (a negative scale also flips).
    pub fn flips_winding(&self) -> bool {
        let mirror = matches!(self.up, Up::UnityLeftHandedY);
        mirror != (self.scale < 0.0)
    }

    /// Maps all vertices and fixes the winding of a triangle index list in place.
    pub fn apply(&self, vertices: &mut [Vec3], indices: &mut [u32]) {
        for v in vertices.iter_mut() {
            *v = self.map(*v);
        }
        if self.flips_winding() {
            for t in indices.chunks_exact_mut(3) {
                t.swap(1, 2);
            }
        }
    }
}

/// A file that could not be read into mesh blocks.
#[derive(Debug, Error)]
pub enum LoadError {
    /// The file could not be opened or read.
    #[error("{path}: {err}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        err: std::io::Error,
    },
    /// A text format had a bad line.
    #[error("{path}:{line}: {msg}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        msg: String,
    },
    /// A binary format was malformed (truncated, bad counts) at a byte offset.
    #[error("{path}: at byte {offset}: {msg}")]
    Binary {
        /// The file.
        path: PathBuf,
        /// Byte offset.
        offset: usize,
        /// What was wrong.
        msg: String,
    },
    /// The format itself is not supported or not recognised.
    #[error("{path}: {msg}")]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        msg: String,
    },
}

/// Reads a whole file, naming it on error.
///
/// # Errors
/// [`LoadError::Io`].
pub fn read_file(path: &Path) -> Result<Vec<u8>, LoadError> {
    std::fs::read(path).map_err(|err| LoadError::Io {
        path: path.to_owned(),
        err,
    })
}

/// Loads a scene file by extension (`.room`, `.obj`, `.ply`, `.gltf`, `.glb`).
///
/// `.room` files are always Unity axes; for the others `axes` says how to normalise.
///
/// # Errors
/// Any [`LoadError`] from the loader, or `Unsupported` for an unknown extension.
pub fn load_path(path: &Path, axes: Axes) -> Result<Vec<RawBlock>, LoadError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "room" => super::room::load_room(path),
        "obj" => super::obj::load_obj(path, axes),
        "ply" => super::ply::load_ply(path, axes),
        "gltf" | "glb" => super::gltf::load_gltf(path, axes),
        _ => Err(LoadError::Unsupported {
            path: path.to_owned(),
            msg: format!("unknown scene file extension {ext:?}"),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_up_convention_maps_its_up_vector_to_plus_z() {
        assert_eq!(Axes::Y_UP.map(Vec3::Y), Vec3::Z);
        assert_eq!(Axes::NEG_Y_UP.map(-Vec3::Y), Vec3::Z);
        assert_eq!(Axes::UNITY.map(Vec3::Y), Vec3::Z);
        assert_eq!(Axes::Z_UP.map(Vec3::Z), Vec3::Z);
    }

    #[test]
    fn right_handed_maps_are_rotations_and_unity_is_a_mirror() {
        for (a, det_sign) in [
            (Axes::Y_UP, 1.0),
            (Axes::NEG_Y_UP, 1.0),
            (Axes::Z_UP, 1.0),
            (Axes::UNITY, -1.0),
        ] {
            let m = glam::Mat3::from_cols(a.map(Vec3::X), a.map(Vec3::Y), a.map(Vec3::Z));
            assert!((m.determinant() - det_sign).abs() < 1e-6);
            assert_eq!(a.flips_winding(), det_sign < 0.0);
        }
    }

    #[test]
    fn winding_flip_keeps_the_front_normal_pointing_the_same_physical_way() {
        // A floor triangle facing up in Unity (clockwise seen from above in a left-handed
        // frame): Unity computes its normal as cross(b - a, c - a) and it points +Y (up).
        let (a, b, c) = (Vec3::ZERO, Vec3::Z, Vec3::X);
        assert!((b - a).cross(c - a).y > 0.0);
        let mut v = vec![a, b, c];
        let mut ix = vec![0, 1, 2];
        Axes::UNITY.apply(&mut v, &mut ix);
        let n =
            (v[ix[1] as usize] - v[ix[0] as usize]).cross(v[ix[2] as usize] - v[ix[0] as usize]);
        assert!(n.z > 0.0, "normal {n}");
    }
}

/// Finds a file under the project's shared data folder (`../shared/data` beside the checkout,
/// or `$DIP_SHARED_DATA`), for tests and benches; None when it is not there.
pub fn shared_data_path(rel: &str) -> Option<PathBuf> {
    let mut roots = Vec::new();
    if let Some(d) = std::env::var_os("DIP_SHARED_DATA") {
        roots.push(PathBuf::from(d));
    }
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    roots.push(manifest.join("../shared/data"));
    roots.push(manifest.join("../../shared/data"));
    roots.into_iter().map(|r| r.join(rel)).find(|p| p.exists())
}
