//! A packaged model (`training/dip_train/package.py`): graphs sharing one external-data weights
//! file, described by `manifest.json` (format `dip-model-package/1`).
//!
//! [`ModelPackage::open`] reads the manifest and checks the size and sha256 of every file it
//! lists before anything is loaded; tract then reads the weights through ONNX external data
//! (`location` relative to the package folder, `offset`, `length`).

use std::path::{Path, PathBuf};

use dip::diffusion::denoiser::DenoiserShape;
use serde_json::Value;
use sha2::{Digest, Sha256};

use super::InferError;

/// The manifest format this runtime reads.
pub const PACKAGE_FORMAT: &str = "dip-model-package/1";

/// Which of the two graphs of a batch size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraphKind {
    /// Forward graph: `x0_hat`.
    Forward,
    /// Forward+VJP graph: `x0_hat` and `J^T v`.
    Vjp,
    /// The VJP split, forward half: `x0_hat` and the residuals (optional in a package).
    FwdRes,
    /// The VJP split, backward half: residuals and v -> `J^T v` (optional in a package).
    Bwd,
}

impl GraphKind {
    fn key(self) -> &'static str {
        match self {
            Self::Forward => "fwd",
            Self::Vjp => "vjp",
            Self::FwdRes => "fwdres",
            Self::Bwd => "bwd",
        }
    }
}

/// One graph listed in a manifest.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PackagedGraph {
    /// Forward or forward+VJP.
    pub kind: GraphKind,
    /// Fixed batch size.
    pub batch: usize,
    /// Path of the graph file.
    pub path: PathBuf,
}

/// One layer piece listed in a manifest (kind `piece`, `training/dip_train/export.py`'s
/// `export_layered`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PackagedPiece {
    /// `pre`, `base<i>`, `ctrl<i>` or `post`.
    pub piece: String,
    /// `fwd`, `fwdres` or `bwd`.
    pub mode: String,
    /// Fixed batch size.
    pub batch: usize,
    /// Path of the graph file.
    pub path: PathBuf,
}

/// The piece names of a model with `layers` layers, in execution order.
pub fn piece_names(layers: usize) -> Vec<String> {
    let mut v = vec!["pre".to_string()];
    for i in 0..layers {
        v.push(format!("base{i}"));
        v.push(format!("ctrl{i}"));
    }
    v.push("post".into());
    v
}

/// The three modes of a piece.
pub const PIECE_MODES: [&str; 3] = ["fwd", "fwdres", "bwd"];

/// A verified model package on disk.
#[derive(Debug, Clone)]
pub struct ModelPackage {
    dir: PathBuf,
    /// Model name (file prefix).
    pub name: String,
    /// The graphs, in manifest order.
    pub graphs: Vec<PackagedGraph>,
    /// The layer pieces (empty in packages without them).
    pub pieces: Vec<PackagedPiece>,
    /// Encoder layers of the model (`model.layers`; 0 when the manifest does not say).
    pub layers: usize,
    /// The schedule JSON, when the package ships one.
    pub schedule: Option<PathBuf>,
    /// Weight storage type (`float32` or `float16`).
    pub weights_dtype: String,
    /// Total bytes of the files the manifest lists.
    pub bytes: u64,
    frames: usize,
    pose_dim: usize,
    joints: usize,
    timesteps: i32,
    actions: i32,
}

fn err(path: &Path, msg: String) -> InferError {
    InferError::Package {
        path: path.to_path_buf(),
        msg,
    }
}

fn sha256_hex(path: &Path) -> std::io::Result<String> {
    use std::io::Read;
    let mut f = std::fs::File::open(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

impl ModelPackage {
    /// Reads `dir/manifest.json` and checks every listed file's size and sha256.
    ///
    /// # Errors
    /// [`InferError::Package`] naming the manifest or the file: unreadable or malformed
    /// manifest, another format, a missing file, a size or sha256 mismatch, a graph or schedule
    /// not listed among the checked files, or a file name leaving the folder.
    pub fn open(dir: &Path) -> Result<Self, InferError> {
        let mpath = dir.join("manifest.json");
        let text = std::fs::read_to_string(&mpath).map_err(|e| err(&mpath, e.to_string()))?;
        let m: Value =
            serde_json::from_str(&text).map_err(|e| err(&mpath, format!("not JSON: {e}")))?;
        let format = m["format"].as_str().unwrap_or("<none>");
        if format != PACKAGE_FORMAT {
            return Err(err(
                &mpath,
                format!("format {format:?}, expected {PACKAGE_FORMAT:?}"),
            ));
        }
        let files = m["files"]
            .as_object()
            .ok_or_else(|| err(&mpath, "no `files` object".into()))?;
        let mut bytes = 0u64;
        for (name, d) in files {
            if Path::new(name)
                .components()
                .any(|c| !matches!(c, std::path::Component::Normal(_)))
            {
                return Err(err(&mpath, format!("file name {name:?} leaves the folder")));
            }
            let p = dir.join(name);
            let want_len = d["bytes"]
                .as_u64()
                .ok_or_else(|| err(&mpath, format!("files.{name}: no `bytes`")))?;
            let want_sha = d["sha256"]
                .as_str()
                .ok_or_else(|| err(&mpath, format!("files.{name}: no `sha256`")))?;
            let len = std::fs::metadata(&p)
                .map_err(|e| err(&p, format!("listed in the manifest: {e}")))?
                .len();
            if len != want_len {
                return Err(err(&p, format!("{len} bytes, manifest says {want_len}")));
            }
            let sha = sha256_hex(&p).map_err(|e| err(&p, e.to_string()))?;
            if sha != want_sha {
                return Err(err(&p, format!("sha256 {sha} differs from the manifest")));
            }
            bytes += len;
        }
        let listed = |name: &str| files.contains_key(name);
        let gobj = m["graphs"]
            .as_object()
            .ok_or_else(|| err(&mpath, "no `graphs` object".into()))?;
        let mut graphs = Vec::new();
        let mut pieces = Vec::new();
        for (key, g) in gobj {
            let file = g["file"]
                .as_str()
                .ok_or_else(|| err(&mpath, format!("graphs.{key}: no `file`")))?;
            if !listed(file) {
                return Err(err(
                    &mpath,
                    format!("graph {file} has no checksum in `files`"),
                ));
            }
            let batch_of = |g: &Value| {
                g["batch"]
                    .as_u64()
                    .filter(|&b| b > 0)
                    .map(|b| b as usize)
                    .ok_or_else(|| err(&mpath, format!("graphs.{key}: no positive `batch`")))
            };
            if g["kind"].as_str() == Some("piece") {
                let (Some(piece), Some(mode)) = (g["piece"].as_str(), g["mode"].as_str()) else {
                    return Err(err(
                        &mpath,
                        format!("graphs.{key}: piece without piece/mode"),
                    ));
                };
                if !PIECE_MODES.contains(&mode) {
                    return Err(err(&mpath, format!("graphs.{key}: mode {mode:?}")));
                }
                pieces.push(PackagedPiece {
                    piece: piece.to_string(),
                    mode: mode.to_string(),
                    batch: batch_of(g)?,
                    path: dir.join(file),
                });
                continue;
            }
            let kind = match g["kind"].as_str() {
                Some("fwd") => GraphKind::Forward,
                Some("vjp") => GraphKind::Vjp,
                Some("fwdres") => GraphKind::FwdRes,
                Some("bwd") => GraphKind::Bwd,
                k => return Err(err(&mpath, format!("graphs.{key}: kind {k:?}"))),
            };
            graphs.push(PackagedGraph {
                kind,
                batch: batch_of(g)?,
                path: dir.join(file),
            });
        }
        let schedule = match m["schedule"].as_str() {
            Some(s) if listed(s) => Some(dir.join(s)),
            Some(s) => return Err(err(&mpath, format!("schedule {s} has no checksum"))),
            None => None,
        };
        let model = &m["model"];
        let dim = |k: &str, default: u64| -> Result<u64, InferError> {
            match &model[k] {
                Value::Null => Ok(default),
                v => v
                    .as_u64()
                    .filter(|&x| x > 0 && x <= 1 << 20)
                    .ok_or_else(|| err(&mpath, format!("model.{k} is {v}, expected a size"))),
            }
        };
        let d = DenoiserShape::dip(1);
        Ok(Self {
            dir: dir.to_path_buf(),
            name: m["name"].as_str().unwrap_or("").to_string(),
            graphs,
            pieces,
            layers: dim("layers", 0)? as usize,
            schedule,
            weights_dtype: m["weights"]["dtype"]
                .as_str()
                .unwrap_or("float32")
                .to_string(),
            bytes,
            frames: dim("frames", d.frames as u64)? as usize,
            pose_dim: dim("pose_dim", d.pose_dim as u64)? as usize,
            joints: dim("joints", d.joints as u64)? as usize,
            timesteps: dim("T", d.timesteps as u64)? as i32,
            actions: dim("n_actions", d.actions as u64)? as i32,
        })
    }

    /// The package folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The denoiser shape of the packaged model at `batch`.
    pub fn shape(&self, batch: usize) -> DenoiserShape {
        DenoiserShape {
            batch,
            frames: self.frames,
            pose_dim: self.pose_dim,
            joints: self.joints,
            timesteps: self.timesteps,
            actions: self.actions,
        }
    }

    /// Path of the `kind` graph at `batch`.
    ///
    /// # Errors
    /// [`InferError::Package`] when the package has no such graph.
    pub fn graph(&self, kind: GraphKind, batch: usize) -> Result<&Path, InferError> {
        self.graphs
            .iter()
            .find(|g| g.kind == kind && g.batch == batch)
            .map(|g| g.path.as_path())
            .ok_or_else(|| InferError::Package {
                path: self.dir.join("manifest.json"),
                msg: format!("no {} graph at batch {batch}", kind.key()),
            })
    }

    /// Path of layer piece `piece` in `mode` at `batch`, when the package has it.
    pub fn piece(&self, piece: &str, mode: &str, batch: usize) -> Option<&Path> {
        self.pieces
            .iter()
            .find(|p| p.piece == piece && p.mode == mode && p.batch == batch)
            .map(|p| p.path.as_path())
    }

    /// Whether every layer piece of the model (in every mode) is packaged at `batch`.
    pub fn has_pieces(&self, batch: usize) -> bool {
        self.layers > 0
            && piece_names(self.layers).iter().all(|pc| {
                PIECE_MODES
                    .iter()
                    .all(|md| self.piece(pc, md, batch).is_some())
            })
    }

    /// Batch sizes with both graphs present, ascending.
    pub fn batches(&self) -> Vec<usize> {
        let mut b: Vec<usize> = self
            .graphs
            .iter()
            .filter(|g| g.kind == GraphKind::Forward)
            .map(|g| g.batch)
            .filter(|&b| self.graph(GraphKind::Vjp, b).is_ok())
            .collect();
        b.sort_unstable();
        b.dedup();
        b
    }
}
