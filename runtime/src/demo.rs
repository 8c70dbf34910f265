//! `dip demo` / `dip run`: a multi-task command in a room with the shipped prior.
//!
//! Pipeline: load the room (mesh blocks) -> floor estimate -> SDF bake on the scene backend
//! (Vulkan when a device exists, else the CPU reference; [`BackendChoice::Auto`]) -> parse the
//! task text -> resolve each sub-task to a world-frame goal ([`resolve_tasks`]) -> load the
//! prior's ONNX graphs through tract ([`TractDenoiser`]) -> the long-horizon loop
//! ([`dip::task::horizon`]) -> a per-sub-task summary, per-stage timings, and into the output
//! folder `dip_demo.glb` (the room as a static mesh plus the skinned animated body) and
//! `dip_demo_filmstrip.png` (top-down and side views of the avatar in the room at several
//! frames).
//!
//! The model folder holds `<name>_fwd_b<B>.onnx`, `<name>_vjp_b<B>.onnx` and
//! `<name>_schedule.json` (see `training/README.md`); the default is `models/` of the
//! repository with name `student` and batch 1.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use dip::body::fk::{FkState, ForwardKinematics, POSE_DIM, PointSet};
use dip::body::skeleton::{JOINT_NAMES, PARENTS, joint};
use dip::body::{BodyModel, NUM_JOINTS};
use dip::diffusion::denoiser::{Denoiser, DenoiserError, DenoiserInput, DenoiserShape};
use dip::diffusion::guidance::GuidanceConfig;
use dip::diffusion::schedule::{Normalizer, Schedule, ScheduleError, load_schedule_json};
use dip::motion::pose;
use dip::motion::rotation::aa_to_quat;
use dip::reward::Action as PriorAction;
use dip::scene::floor::{FloorParams, estimate_floor};
use dip::scene::furnish::{DefaultRoom, FurnishError, FurnitureKind};
use dip::scene::load::{Axes, LoadError, load_path};
use dip::scene::mesh::{Aabb3, RawBlock, Scene};
use dip::scene::sdf::GridSpec;
use dip::task::horizon::{
    Horizon, HorizonConfig, HorizonError, HorizonOutput, PlannedGoal, PlannedSubTask,
};
use dip::task::placement::{RoomIndex, place_goal};
use dip::task::{Action, SubTask, Target, TaskFileError, TaskParseError, parse_task};
use glam::{Quat, Vec2, Vec3};

use crate::gltf::{Animation, GlbBuilder, GltfError, SkinnedMesh, StaticMesh};
use crate::gpu::{BackendChoice, BackendKind, GpuError, SceneCompute};
use crate::infer::{InferError, TractDenoiser};
use crate::profile::{Profiler, Report, Stage};
use crate::render::{Camera, Canvas, Image, MeshRef, RenderError, RenderOptions, Stroke, grid};

/// SDF band (m): distances beyond it are clamped (rewards and metrics only need the near field).
pub const SDF_BAND: f32 = 0.2;

/// The default multi-task command.
pub const DEFAULT_TASK: &str = "walk to sofa; sit on sofa; lie on bed";

/// The repository's model folder (the default for `--models`).
pub fn default_model_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

/// Where the prior's files are.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelSpec {
    /// Folder of the graphs and the schedule JSON.
    pub dir: PathBuf,
    /// File name prefix (`student`, or `tiny` for the golden model).
    pub name: String,
    /// Batch size of the graphs (candidates per chunk; best-of-N when > 1).
    pub batch: usize,
}

impl Default for ModelSpec {
    fn default() -> Self {
        Self {
            dir: default_model_dir(),
            name: "student".into(),
            batch: 1,
        }
    }
}

impl ModelSpec {
    /// The forward graph, forward+VJP graph and schedule JSON paths.
    pub fn files(&self) -> [PathBuf; 3] {
        let (d, n, b) = (&self.dir, &self.name, self.batch);
        [
            d.join(format!("{n}_fwd_b{b}.onnx")),
            d.join(format!("{n}_vjp_b{b}.onnx")),
            d.join(format!("{n}_schedule.json")),
        ]
    }

    /// The VJP split graphs (`<name>_fwdres_b<B>.onnx`, `<name>_bwd_b<B>.onnx`), when both
    /// exist: guidance then runs the forward once per iteration instead of twice.
    pub fn split_files(&self) -> Option<[PathBuf; 2]> {
        let (d, n, b) = (&self.dir, &self.name, self.batch);
        let f = [
            d.join(format!("{n}_fwdres_b{b}.onnx")),
            d.join(format!("{n}_bwd_b{b}.onnx")),
        ];
        f.iter().all(|p| p.is_file()).then_some(f)
    }

    /// The file of layer piece `piece` in `mode` (`<name>_<piece>-<mode>_b<B>.onnx`).
    pub fn piece_file(&self, piece: &str, mode: &str) -> PathBuf {
        let (d, n, b) = (&self.dir, &self.name, self.batch);
        d.join(format!("{n}_{piece}-{mode}_b{b}.onnx"))
    }

    /// The number of layers when every layer piece is present (`base0`, `base1`, ... up to
    /// the first missing one, with `ctrl<i>`, `pre` and `post`, in all three modes): the
    /// denoiser then runs its two branches on two threads.
    pub fn piece_layers(&self) -> Option<usize> {
        let layers = (0..)
            .take_while(|i| self.piece_file(&format!("base{i}"), "fwd").is_file())
            .count();
        let all = crate::infer::package::piece_names(layers).iter().all(|pc| {
            crate::infer::package::PIECE_MODES
                .iter()
                .all(|md| self.piece_file(pc, md).is_file())
        });
        (layers > 0 && all).then_some(layers)
    }

    /// Loads the forward and forward+VJP graphs, the VJP split and the layer pieces when
    /// present (the pieces only on a CPU with two or more threads,
    /// [`crate::infer::layered_pays`]).
    ///
    /// # Errors
    /// [`crate::infer::InferError`] naming the graph file that failed.
    pub fn load(&self) -> Result<TractDenoiser, crate::infer::InferError> {
        let [fwd, vjp, _] = self.files();
        let d = TractDenoiser::load(&fwd, &vjp, DenoiserShape::dip(self.batch))?;
        match (
            self.piece_layers().filter(|_| crate::infer::layered_pays()),
            self.split_files(),
        ) {
            (Some(layers), split) => {
                let d = d.with_layered(&|pc: &str, md: &str| self.piece_file(pc, md), layers)?;
                Ok(match split {
                    Some([fr, bw]) => d.with_split_deferred(&fr, &bw),
                    None => d,
                })
            }
            (None, Some([fr, bw])) => d.with_split(&fr, &bw),
            (None, None) => Ok(d),
        }
    }
}

/// Which room to use.
#[derive(Debug, Clone, PartialEq)]
pub enum RoomSource {
    /// The shipped default room: the real HoloLens office scan with a CC0 sofa and bed
    /// ([`DefaultRoom::load_embedded`]).
    Default,
    /// A floor with a sofa and a bed as boxes (no files needed).
    Box,
    /// A furnished room folder (with `manifest.json`, see [`dip::scene::furnish`]), or a scene
    /// file (`.room`, `.obj`, `.ply`, `.gltf`, `.glb`) or a folder of them (no named objects,
    /// so targets must be points).
    Path(PathBuf),
}

/// Settings of a demo run.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// The task in the text form (`walk to sofa; sit on sofa`).
    pub task: String,
    /// The room.
    pub room: RoomSource,
    /// The prior.
    pub model: ModelSpec,
    /// Output folder.
    pub out: PathBuf,
    /// Scene backend.
    pub backend: BackendChoice,
    /// Chunks a sub-task may take before it fails.
    pub max_chunks: usize,
    /// Sampler seed.
    pub seed: u64,
    /// SDF voxel size (m).
    pub voxel: f32,
    /// Guidance settings.
    pub guidance: GuidanceConfig,
    /// Frames shown in the filmstrip.
    pub film_frames: usize,
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self {
            task: DEFAULT_TASK.into(),
            room: RoomSource::Default,
            model: ModelSpec::default(),
            out: PathBuf::from("out"),
            backend: BackendChoice::Auto,
            max_chunks: 3,
            seed: 0,
            voxel: 0.08,
            guidance: GuidanceConfig::dip(),
            film_frames: 6,
        }
    }
}

/// Why the demo could not run.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// Model files are missing.
    #[error(
        "model `{name}` not found in {dir_s}: missing {missing_s}. Train and export it \
         (training/README.md), or pass --models DIR --model-name NAME (e.g. --models \
         training/golden --model-name tiny for the tiny random-weight test model)",
        dir_s = .dir.display(),
        missing_s = join_paths(.missing)
    )]
    ModelMissing {
        /// The model folder.
        dir: PathBuf,
        /// The file prefix.
        name: String,
        /// Files not there.
        missing: Vec<PathBuf>,
    },
    /// The graphs could not be loaded.
    #[error(transparent)]
    Infer(#[from] InferError),
    /// The schedule JSON could not be read.
    #[error(transparent)]
    Schedule(#[from] ScheduleError),
    /// The task text does not parse.
    #[error("task {task:?}: {source}")]
    Task {
        /// The text.
        task: String,
        /// Where and why.
        source: TaskParseError,
    },
    /// The task file could not be read or parsed.
    #[error(transparent)]
    TaskFile(#[from] TaskFileError),
    /// A sub-task cannot be resolved in this room.
    #[error("sub-task {index} ({subtask}): {msg}")]
    Resolve {
        /// 1-based index.
        index: usize,
        /// Its text form.
        subtask: String,
        /// Why.
        msg: String,
    },
    /// The room could not be loaded.
    #[error(transparent)]
    RoomLoad(#[from] LoadError),
    /// The furnished room could not be loaded.
    #[error(transparent)]
    Furnish(#[from] FurnishError),
    /// The room is unusable (empty, no floor).
    #[error("room {0}")]
    Room(String),
    /// The scene backend failed.
    #[error(transparent)]
    Gpu(#[from] GpuError),
    /// The long-horizon loop failed.
    #[error(transparent)]
    Horizon(#[from] HorizonError),
    /// The glTF could not be built or written.
    #[error(transparent)]
    Gltf(#[from] GltfError),
    /// The filmstrip could not be rendered or written.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// A file or folder could not be written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

fn join_paths(v: &[PathBuf]) -> String {
    v.iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// What a named object of the room affords.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectKind {
    /// Something to sit on (and lie on).
    Seat,
    /// Something to lie on (and sit on).
    Bed,
}

/// A named piece of furniture: its box and the direction its front faces.
#[derive(Debug, Clone, PartialEq)]
pub struct RoomObject {
    /// Name used by tasks (`sofa`, `bed`).
    pub name: String,
    /// What it affords.
    pub kind: ObjectKind,
    /// Its axis-aligned box (world, m).
    pub aabb: Aabb3,
    /// Unit xy direction its front (the side one sits down from) faces.
    pub front: Vec2,
}

/// A room ready for the demo.
#[derive(Debug)]
pub struct DemoRoom {
    /// Name for reports.
    pub name: String,
    /// The mesh blocks.
    pub scene: Scene,
    /// Merged vertices (for glTF and rendering).
    pub vertices: Vec<Vec3>,
    /// Merged triangles.
    pub faces: Vec<[u32; 3]>,
    /// Named furniture.
    pub objects: Vec<RoomObject>,
    /// Floor height (z).
    pub floor: f32,
    /// Where the body starts (xy) and its facing (yaw about z, 0 faces +y).
    pub start: (Vec2, f32),
}

/// An axis-aligned closed box block `[lo, hi]`, wound outward.
pub fn box_block(id: u64, origin: &str, lo: Vec3, hi: Vec3) -> RawBlock {
    let mut b = RawBlock::cube(id, Vec3::ZERO, 1.0);
    for v in &mut b.vertices {
        *v = lo + *v * (hi - lo);
    }
    b.origin = origin.into();
    b
}

/// The box room: a 6 m x 5 m floor slab, a sofa (2.0 x 0.7 x 0.45 m, front facing -y; well under
/// 0.8 m deep so [`dip::task::placement`] classifies it as a seat, not a bed) and a bed
/// (2.0 x 1.6 x 0.5 m, front facing -x); the body starts at (1, 1) facing +y.
pub fn box_room() -> Result<DemoRoom, DemoError> {
    let sofa = Aabb3 {
        min: Vec3::new(0.5, 3.9, 0.0),
        max: Vec3::new(2.5, 4.6, 0.45),
    };
    let bed = Aabb3 {
        min: Vec3::new(3.6, 0.4, 0.0),
        max: Vec3::new(5.6, 2.0, 0.5),
    };
    let blocks = vec![
        box_block(
            0,
            "floor",
            Vec3::new(0.0, 0.0, -0.1),
            Vec3::new(6.0, 5.0, 0.0),
        ),
        box_block(1, "sofa", sofa.min, sofa.max),
        box_block(2, "bed", bed.min, bed.max),
    ];
    let objects = vec![
        RoomObject {
            name: "sofa".into(),
            kind: ObjectKind::Seat,
            aabb: sofa,
            front: Vec2::NEG_Y,
        },
        RoomObject {
            name: "bed".into(),
            kind: ObjectKind::Bed,
            aabb: bed,
            front: Vec2::NEG_X,
        },
    ];
    room_from_blocks(
        "box room",
        blocks,
        objects,
        Some((Vec2::new(1.0, 1.0), 0.0)),
    )
}

fn room_from_blocks(
    name: &str,
    blocks: Vec<RawBlock>,
    objects: Vec<RoomObject>,
    start: Option<(Vec2, f32)>,
) -> Result<DemoRoom, DemoError> {
    let mut vertices = Vec::new();
    let mut faces = Vec::new();
    for b in &blocks {
        let base = vertices.len() as u32;
        vertices.extend_from_slice(&b.vertices);
        faces.extend(
            b.indices
                .chunks_exact(3)
                .map(|t| [base + t[0], base + t[1], base + t[2]]),
        );
    }
    let (scene, errors) = Scene::from_blocks(blocks);
    if let Some(e) = errors.first() {
        log::warn!("{name}: {} blocks rejected, first: {e}", errors.len());
    }
    if scene.block_count() == 0 {
        return Err(DemoError::Room(format!("{name}: no valid mesh blocks")));
    }
    let fl = estimate_floor(&scene, &FloorParams::default())
        .ok_or_else(|| DemoError::Room(format!("{name}: no floor found")))?;
    let start = match start {
        Some(s) => s,
        None => (
            start_point(&scene, &fl, None).ok_or_else(|| {
                DemoError::Room(format!("{name}: no walkable floor cell to start on"))
            })?,
            0.0,
        ),
    };
    Ok(DemoRoom {
        name: name.into(),
        scene,
        vertices,
        faces,
        objects,
        floor: fl.height,
        start,
    })
}

/// Where the body starts: the most open free cell of the path grid's free region that holds
/// `near` (a furnished room: the first item's approach point), else of the largest free
/// region ([`dip::task::OccupancyGrid::open_start`]: walkable floor, obstacles inflated by
/// the body radius, so the first walk can be planned with A*); a room without free cells
/// falls back to the walkable cell nearest the walkable area's centre.
fn start_point(
    scene: &Scene,
    fl: &dip::scene::floor::FloorEstimate,
    near: Option<Vec2>,
) -> Option<Vec2> {
    use dip::task::path::{OccupancyGrid, PathParams};
    OccupancyGrid::build(scene, PathParams::default())
        .ok()
        .and_then(|g| g.open_start(near))
        .map(|(p, _)| p)
        .or_else(|| walkable_start(fl))
}

/// The walkable cell nearest to the centre of the walkable area.
fn walkable_start(fl: &dip::scene::floor::FloorEstimate) -> Option<Vec2> {
    use dip::scene::floor::Cell;
    let nx = fl.dims.x as usize;
    let cells: Vec<Vec2> = fl
        .cells
        .iter()
        .enumerate()
        .filter(|(_, c)| **c == Cell::Walkable)
        .map(|(i, _)| fl.origin + (Vec2::new((i % nx) as f32, (i / nx) as f32) + 0.5) * fl.cell)
        .collect();
    if cells.is_empty() {
        return None;
    }
    let c = cells.iter().copied().sum::<Vec2>() / cells.len() as f32;
    cells
        .into_iter()
        .min_by(|a, b| (*a - c).length().total_cmp(&(*b - c).length()))
}

/// Loads a room from a source.
///
/// # Errors
/// A loader error naming the file, or a room with no blocks or no floor.
pub fn load_room(src: &RoomSource) -> Result<DemoRoom, DemoError> {
    match src {
        RoomSource::Box => box_room(),
        RoomSource::Default => furnished(DefaultRoom::load_embedded()?),
        RoomSource::Path(p) if p.join("manifest.json").is_file() => {
            furnished(DefaultRoom::load(p)?)
        }
        RoomSource::Path(p) => {
            let files: Vec<PathBuf> = if p.is_dir() {
                let rd = std::fs::read_dir(p).map_err(|source| DemoError::Io {
                    path: p.clone(),
                    source,
                })?;
                let mut v: Vec<PathBuf> = rd
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|f| {
                        matches!(
                            f.extension()
                                .and_then(|e| e.to_str())
                                .map(str::to_ascii_lowercase)
                                .as_deref(),
                            Some("room" | "obj" | "ply" | "gltf" | "glb")
                        )
                    })
                    .collect();
                v.sort();
                if v.is_empty() {
                    return Err(DemoError::Room(format!(
                        "{}: no scene files (.room, .obj, .ply, .gltf, .glb)",
                        p.display()
                    )));
                }
                v
            } else {
                vec![p.clone()]
            };
            let mut blocks = Vec::new();
            for f in &files {
                let mut bs = load_path(f, Axes::Y_UP)?;
                let off = blocks.len() as u64;
                for b in &mut bs {
                    b.id += off << 32;
                }
                blocks.extend(bs);
            }
            room_from_blocks(&p.display().to_string(), blocks, Vec::new(), None)
        }
    }
}

/// A furnished room: its blocks, its furniture as named objects; the body starts at
/// [`start_point`], facing the first piece of furniture.
fn furnished(r: DefaultRoom) -> Result<DemoRoom, DemoError> {
    let mut vertices = Vec::new();
    let mut faces = Vec::new();
    for b in r.scene.blocks() {
        let base = vertices.len() as u32;
        vertices.extend_from_slice(&b.vertices);
        faces.extend(
            b.triangles
                .iter()
                .map(|t| [base + t[0], base + t[1], base + t[2]]),
        );
    }
    let fl = estimate_floor(&r.scene, &FloorParams::default())
        .ok_or_else(|| DemoError::Room(format!("{}: no floor found", r.name)))?;
    let objects: Vec<RoomObject> = r
        .furniture
        .iter()
        .map(|f| RoomObject {
            name: f.name.clone(),
            kind: match f.kind {
                FurnitureKind::Seat => ObjectKind::Seat,
                FurnitureKind::Bed => ObjectKind::Bed,
            },
            aabb: f.aabb,
            front: f.front().truncate(),
        })
        .collect();
    let start = start_point(&r.scene, &fl, objects.first().map(approach_point))
        .ok_or_else(|| DemoError::Room(format!("{}: no walkable floor to start on", r.name)))?;
    let yaw = objects
        .first()
        .map(|o| {
            let d = approach_point(o) - start;
            (-d.x).atan2(d.y)
        })
        .unwrap_or(0.0);
    Ok(DemoRoom {
        name: r.name,
        scene: r.scene,
        vertices,
        faces,
        objects,
        floor: fl.height,
        start: (start, yaw),
    })
}

/// Pelvis height above a seat's top when sitting (m).
pub const SIT_PELVIS_ABOVE_SEAT: f32 = 0.12;
/// Pelvis height above a bed's top when lying on the back (m).
pub const LIE_PELVIS_ABOVE_BED: f32 = 0.12;
/// Distance in front of an object's front face a walk to it ends at (m).
pub const APPROACH: f32 = 0.6;

fn approach_point(o: &RoomObject) -> Vec2 {
    let c = 0.5 * (o.aabb.min + o.aabb.max).truncate();
    let half = 0.5 * (o.aabb.max - o.aabb.min).truncate();
    let depth = (half * o.front).abs().dot(Vec2::ONE);
    c + o.front * (depth + APPROACH)
}

/// Resolves sub-tasks to world-frame goals in `room` with the placement and paths of
/// [`dip::task::placement`]: a [`RoomIndex`] is built from the scene (floor, seats and beds
/// found in the mesh, the occupancy grid), [`place_goal`] places each sub-task from the
/// body's current pelvis, and walks follow [`dip::task::OccupancyGrid::find_path`] from the current
/// position to the goal (the start itself dropped). Sit and lie become
/// [`PlannedGoal::Interact`] with the placement's pelvis and facing; the position then moves
/// to that pelvis (so a later stand up finds the support under it).
///
/// Where the index cannot be built, a placement fails, or no path is found, the sub-task
/// falls back to the simple box placement ([`resolve_tasks_simple`]'s rules; a walk whose
/// placement worked but whose path failed walks straight to the placed goal), and the reason
/// is printed to stderr.
///
/// # Errors
/// [`DemoError::Resolve`] when the fallback fails too: an unknown object, the user target
/// (no headset here), or a stand up / get up with nothing to stand up from.
pub fn resolve_tasks(room: &DemoRoom, tasks: &[SubTask]) -> Result<Vec<PlannedSubTask>, DemoError> {
    let index = room_index(room);
    resolve_tasks_with(room, index.as_ref(), tasks)
}

/// The room's goal-placement index ([`RoomIndex::build`]: supports and the walkable grid;
/// 60-900 ms on the scanned room), or `None` with a note on stderr when it cannot be built.
/// Build it once per room and pass it to [`resolve_tasks_with`] for every command.
pub fn room_index(room: &DemoRoom) -> Option<RoomIndex> {
    match RoomIndex::build(&room.scene) {
        Ok(ix) => Some(ix),
        Err(e) => {
            eprintln!(
                "note: {}: goal placement unavailable ({e}); using the simple box placement",
                room.name
            );
            None
        }
    }
}

/// [`resolve_tasks`] with a prebuilt [`room_index`] (`None`: the simple box placement).
///
/// # Errors
/// As [`resolve_tasks`].
pub fn resolve_tasks_with(
    room: &DemoRoom,
    index: Option<&RoomIndex>,
    tasks: &[SubTask],
) -> Result<Vec<PlannedSubTask>, DemoError> {
    let stand = index.map_or(0.9, |ix| ix.body.pelvis_height);
    let mut cur = room.start.0.extend(room.floor + stand);
    let mut last_object: Option<&RoomObject> = None;
    let mut out = Vec::with_capacity(tasks.len());
    for (i, t) in tasks.iter().enumerate() {
        let placed = index.map(|ix| (ix, place_goal(t, ix, cur)));
        let (action, goal) = match placed {
            Some((ix, Ok(g))) => {
                if let Some(Target::Object(n)) = &t.target {
                    if let Some(o) = room.objects.iter().find(|o| o.name == *n) {
                        last_object = Some(o);
                    }
                }
                if g.action == PriorAction::Locomotion {
                    let waypoints = match ix.grid.find_path(cur.truncate(), g.approach) {
                        Ok(p) if p.waypoints.len() > 1 => p.waypoints[1..].to_vec(),
                        Ok(_) => vec![g.approach],
                        Err(e) => {
                            eprintln!(
                                "note: sub-task {} ({t}): no path ({e}); walking straight to \
                                 ({:.2}, {:.2})",
                                i + 1,
                                g.approach.x,
                                g.approach.y
                            );
                            vec![g.approach]
                        }
                    };
                    cur = g.pelvis;
                    (PriorAction::Locomotion, PlannedGoal::Walk { waypoints })
                } else {
                    cur = g.pelvis;
                    (
                        g.action,
                        PlannedGoal::Interact {
                            pelvis: g.pelvis,
                            facing: Some(g.facing),
                            keyframe: keyframe_joints(g.keyframe.as_ref()),
                        },
                    )
                }
            }
            other => {
                if let Some((_, Err(e))) = &other {
                    eprintln!(
                        "note: sub-task {} ({t}): goal placement failed ({e}); using the simple \
                         box placement",
                        i + 1
                    );
                }
                let (action, goal) = simple_goal(room, i, t, &mut last_object)?;
                cur = match &goal {
                    PlannedGoal::Walk { waypoints } => waypoints
                        .last()
                        .map_or(cur, |w| w.extend(room.floor + stand)),
                    PlannedGoal::Interact { pelvis, .. } => *pelvis,
                };
                (action, goal)
            }
        };
        out.push(PlannedSubTask {
            label: t.to_string(),
            action,
            goal,
        });
    }
    Ok(out)
}

/// The set joints of a placement keyframe as (joint, world position) pairs.
pub fn keyframe_joints(k: Option<&dip::task::placement::Keyframe>) -> Vec<(usize, Vec3)> {
    k.map(|k| {
        (0..NUM_JOINTS)
            .filter(|&j| k.mask[j])
            .map(|j| (j, k.joints[j]))
            .collect()
    })
    .unwrap_or_default()
}

/// Resolves sub-tasks with the simple box placement only (the fallback of
/// [`resolve_tasks`]): sit at the front half of the seat's top, lie along the middle of the
/// top, walk in a straight line to a point in front.
///
/// # Errors
/// [`DemoError::Resolve`] for an unknown object, the user target (no headset here), or a
/// stand up / get up with nothing to stand up from.
pub fn resolve_tasks_simple(
    room: &DemoRoom,
    tasks: &[SubTask],
) -> Result<Vec<PlannedSubTask>, DemoError> {
    let mut last_object: Option<&RoomObject> = None;
    let mut out = Vec::with_capacity(tasks.len());
    for (i, t) in tasks.iter().enumerate() {
        let (action, goal) = simple_goal(room, i, t, &mut last_object)?;
        out.push(PlannedSubTask {
            label: t.to_string(),
            action,
            goal,
        });
    }
    Ok(out)
}

/// The simple box placement of sub-task `i` (0-based); `last_object` is the object of the
/// latest sub-task that named one (for stand up / get up) and is updated.
fn simple_goal<'r>(
    room: &'r DemoRoom,
    i: usize,
    t: &SubTask,
    last_object: &mut Option<&'r RoomObject>,
) -> Result<(PriorAction, PlannedGoal), DemoError> {
    let err = |msg: String| DemoError::Resolve {
        index: i + 1,
        subtask: t.to_string(),
        msg,
    };
    let find = |name: &str| {
        room.objects.iter().find(|o| o.name == name).ok_or_else(|| {
            let known: Vec<&str> = room.objects.iter().map(|o| o.name.as_str()).collect();
            err(format!(
                "no object named {name:?} in {} (known: {})",
                room.name,
                if known.is_empty() {
                    "none; use a point target `walk to X Y`".to_string()
                } else {
                    known.join(", ")
                }
            ))
        })
    };
    Ok(match (t.action, &t.target) {
        (Action::Walk, Some(Target::Point(x, y))) => (
            PriorAction::Locomotion,
            PlannedGoal::Walk {
                waypoints: vec![Vec2::new(*x, *y)],
            },
        ),
        (Action::Walk, Some(Target::Object(n))) => {
            let o = find(n)?;
            *last_object = Some(o);
            (
                PriorAction::Locomotion,
                PlannedGoal::Walk {
                    waypoints: vec![approach_point(o)],
                },
            )
        }
        (Action::Walk, Some(Target::User)) => {
            return Err(err("the user's position needs a headset (OpenXR)".into()));
        }
        (Action::Sit | Action::Lie, Some(Target::Object(n))) => {
            let o = find(n)?;
            *last_object = Some(o);
            let c = 0.5 * (o.aabb.min + o.aabb.max);
            let top = o.aabb.max.z;
            if t.action == Action::Sit {
                let half = 0.5 * (o.aabb.max - o.aabb.min).truncate();
                let depth = (half * o.front).abs().dot(Vec2::ONE);
                let xy = c.truncate() + o.front * (0.5 * depth);
                (
                    PriorAction::Sit,
                    PlannedGoal::Interact {
                        pelvis: xy.extend(top + SIT_PELVIS_ABOVE_SEAT),
                        facing: Some(o.front.extend(0.0)),
                        keyframe: Vec::new(),
                    },
                )
            } else {
                (
                    PriorAction::Lie,
                    PlannedGoal::Interact {
                        pelvis: c.truncate().extend(top + LIE_PELVIS_ABOVE_BED),
                        facing: Some(Vec3::Z),
                        keyframe: Vec::new(),
                    },
                )
            }
        }
        (Action::StandUp | Action::GetUp, None) => {
            let o = last_object
                .ok_or_else(|| err("nothing to stand up from (no earlier object)".into()))?;
            (
                PriorAction::Locomotion,
                PlannedGoal::Walk {
                    waypoints: vec![approach_point(o)],
                },
            )
        }
        _ => return Err(err("target does not fit the action".into())),
    })
}

/// A denoiser that records every call's duration in a [`Profiler`].
#[derive(Debug)]
pub struct ProfiledDenoiser<'a, D> {
    inner: D,
    prof: &'a Profiler,
}

impl<'a, D: Denoiser> ProfiledDenoiser<'a, D> {
    /// Wraps `inner`.
    pub fn new(inner: D, prof: &'a Profiler) -> Self {
        Self { inner, prof }
    }

    /// The wrapped denoiser.
    pub fn into_inner(self) -> D {
        self.inner
    }
}

impl<D: Denoiser> Denoiser for ProfiledDenoiser<'_, D> {
    fn shape(&self) -> DenoiserShape {
        self.inner.shape()
    }

    fn x0(&mut self, input: &DenoiserInput<'_>, out: &mut [f32]) -> Result<(), DenoiserError> {
        let inner = &mut self.inner;
        self.prof.time(Stage::DenoiseStep, || inner.x0(input, out))
    }

    fn x0_vjp(
        &mut self,
        input: &DenoiserInput<'_>,
        v: &[f32],
        out_x0: &mut [f32],
        out_grad: &mut [f32],
    ) -> Result<(), DenoiserError> {
        let inner = &mut self.inner;
        self.prof
            .time(Stage::Vjp, || inner.x0_vjp(input, v, out_x0, out_grad))
    }

    fn x0_keep(&mut self, input: &DenoiserInput<'_>, out: &mut [f32]) -> Result<(), DenoiserError> {
        let inner = &mut self.inner;
        self.prof
            .time(Stage::DenoiseStep, || inner.x0_keep(input, out))
    }

    fn vjp_last(
        &mut self,
        input: &DenoiserInput<'_>,
        v: &[f32],
        scratch_x0: &mut [f32],
        out_grad: &mut [f32],
    ) -> Result<(), DenoiserError> {
        let inner = &mut self.inner;
        self.prof.time(Stage::Vjp, || {
            inner.vjp_last(input, v, scratch_x0, out_grad)
        })
    }
}

/// What a demo run produced.
#[derive(Debug)]
pub struct DemoReport {
    /// The scene backend used.
    pub backend: BackendKind,
    /// Why the backend differs from the one asked for, if it does.
    pub backend_note: Option<String>,
    /// The room's name and triangle count.
    pub room: (String, usize),
    /// The motion and its records.
    pub output: HorizonOutput,
    /// Wall time of each setup/output stage, in order.
    pub timings: Vec<(&'static str, Duration)>,
    /// Per-call denoiser/VJP times and per-chunk stage times.
    pub profile: Report,
    /// The glTF file written.
    pub glb: PathBuf,
    /// The PNG filmstrip written.
    pub png: PathBuf,
}

fn timed<R>(
    log: &mut Vec<(&'static str, Duration)>,
    name: &'static str,
    f: impl FnOnce() -> R,
) -> R {
    let t = Instant::now();
    let r = f();
    log.push((name, t.elapsed()));
    r
}

/// What `dip demo`, `dip eval` and `dip profile` set up before the long-horizon loop.
#[derive(Debug)]
pub struct Prepared {
    /// The room.
    pub room: DemoRoom,
    /// Its SDF on the scene backend.
    pub field: SceneCompute,
    /// The sampler's schedule.
    pub sched: Schedule,
    /// The motion normalisation.
    pub norm: Normalizer,
    /// The prior.
    pub den: TractDenoiser,
    /// Why the backend differs from the one asked for, if it does.
    pub backend_note: Option<String>,
    /// Wall time of each setup stage.
    pub setup: Vec<(&'static str, Duration)>,
}

/// Loads the room, bakes its SDF (Vulkan when asked or available, the CPU path on `Auto`
/// when the device fails), loads the schedule and the prior's graphs.
///
/// # Errors
/// As `dip demo`'s setup: missing model files (a clear message), room, backend, graphs.
pub fn prepare(d: &DemoOptions) -> Result<Prepared, DemoError> {
    let mut setup = Vec::new();
    let files = d.model.files();
    let missing: Vec<PathBuf> = files.iter().filter(|p| !p.is_file()).cloned().collect();
    if !missing.is_empty() {
        return Err(DemoError::ModelMissing {
            dir: d.model.dir.clone(),
            name: d.model.name.clone(),
            missing,
        });
    }
    let room = timed(&mut setup, "room load", || load_room(&d.room))?;
    let aabb = room
        .scene
        .aabb()
        .ok_or_else(|| DemoError::Room(format!("{}: empty", room.name)))?;
    // The body lives between the floor and 2.2 m above it: no need to bake the ceiling.
    let aabb = Aabb3 {
        min: aabb
            .min
            .max(Vec3::new(f32::MIN, f32::MIN, room.floor - 0.3)),
        max: aabb
            .max
            .min(Vec3::new(f32::MAX, f32::MAX, room.floor + 2.2)),
    };
    let spec = GridSpec::around(aabb, d.voxel, 0.2);
    let mut backend_note = None;
    let field = timed(&mut setup, "sdf bake", || {
        match SceneCompute::bake(&room.scene, spec, SDF_BAND, room.floor, d.backend) {
            // Auto: a device that fails (e.g. a software driver timing out) falls back too.
            Err(e) if d.backend == BackendChoice::Auto => {
                backend_note = Some(format!(
                    "Vulkan bake failed ({e}); fell back to the CPU path"
                ));
                SceneCompute::bake(&room.scene, spec, SDF_BAND, room.floor, BackendChoice::Cpu)
            }
            r => r,
        }
    })?;
    let (sched, norm) = timed(&mut setup, "schedule load", || {
        load_schedule_json(&files[2])
    })?;
    let den = timed(&mut setup, "model load", || d.model.load())?;
    Ok(Prepared {
        room,
        field,
        sched,
        norm,
        den,
        backend_note,
        setup,
    })
}

/// Runs the demo: the task in the room, summary, timings, glTF and filmstrip.
///
/// # Errors
/// Any [`DemoError`]: missing model files (a clear message), a bad task, room or backend
/// failure, or an output that cannot be written.
pub fn run_demo(opts: &DemoOptions) -> Result<DemoReport, DemoError> {
    let mut timings = Vec::new();
    let tasks = parse_task(&opts.task).map_err(|source| DemoError::Task {
        task: opts.task.clone(),
        source,
    })?;
    let Prepared {
        room,
        field,
        sched,
        norm,
        den,
        backend_note,
        setup,
    } = prepare(opts)?;
    timings.extend(setup);
    let planned = resolve_tasks(&room, &tasks)?;
    let backend = field.kind().clone();
    let prof = Profiler::new(4096);
    let mut den = ProfiledDenoiser::new(den, &prof);
    let body = BodyModel::embedded();
    let horizon = Horizon::new(body, horizon_config(opts))?;
    eprintln!(
        "guidance step scale (step-mass matched): walk {:.2}, sit {:.2}, lie {:.2}",
        horizon.guidance_scale(&sched, PriorAction::Locomotion),
        horizon.guidance_scale(&sched, PriorAction::Sit),
        horizon.guidance_scale(&sched, PriorAction::Lie)
    );
    // Face the first waypoint of a first walk (its path), else the room's start facing.
    let yaw = match planned.first().map(|t| &t.goal) {
        Some(PlannedGoal::Walk { waypoints }) => waypoints
            .first()
            .map(|w| *w - room.start.0)
            .filter(|d| d.length() > 1e-3)
            .map_or(room.start.1, |d| (-d.x).atan2(d.y)),
        _ => room.start.1,
    };
    eprintln!(
        "start: ({:.2}, {:.2}) facing {:.0} deg",
        room.start.0.x,
        room.start.0.y,
        yaw.to_degrees()
    );
    let start = horizon.standing_pose(room.start.0, room.floor, yaw);
    let output = timed(&mut timings, "long-horizon loop", || {
        horizon.run(&mut den, &sched, &norm, &field, &start, &planned)
    })?;
    for c in &output.chunks {
        let ns = |d: Duration| d.as_nanos().min(u64::MAX as u128) as u64;
        prof.record(
            Stage::Chunk,
            ns(c.condition_time + c.sample_time + c.blend_time),
        );
        prof.record(Stage::Blend, ns(c.blend_time));
        prof.record(Stage::Rewards, ns(c.sample.guide.reward_time));
    }
    std::fs::create_dir_all(&opts.out).map_err(|source| DemoError::Io {
        path: opts.out.clone(),
        source,
    })?;
    let glb = opts.out.join("dip_demo.glb");
    timed(&mut timings, "write glb", || {
        write_demo_glb(&room, body, &output.poses, &glb)
    })?;
    let track = opts.out.join("dip_demo_track.csv");
    std::fs::write(&track, track_csv(body, &output)).map_err(|source| DemoError::Io {
        path: track.clone(),
        source,
    })?;
    let chunks = opts.out.join("dip_demo_chunks.txt");
    std::fs::write(&chunks, chunk_table(&output)).map_err(|source| DemoError::Io {
        path: chunks.clone(),
        source,
    })?;
    let png = opts.out.join("dip_demo_filmstrip.png");
    timed(&mut timings, "render filmstrip", || {
        render_filmstrip(&room, body, &output, opts.film_frames.max(1), &png)
    })?;
    timings.push(("metrics (in loop)", output.metrics_time));
    Ok(DemoReport {
        backend,
        backend_note,
        room: (room.name.clone(), room.faces.len()),
        output,
        timings,
        profile: prof.report(),
        glb,
        png,
    })
}

/// The long-horizon settings `dip demo` runs with: the options' chunk limit, guidance and
/// seed on the defaults, then the `DIPX_*` developer overrides (none unless set).
pub fn horizon_config(opts: &DemoOptions) -> HorizonConfig {
    let mut hcfg = HorizonConfig {
        max_chunks: opts.max_chunks,
        guidance: opts.guidance,
        seed: opts.seed,
        ..HorizonConfig::default()
    };
    experiment_env(&mut hcfg);
    hcfg
}

/// Developer overrides of the loop's settings from `DIPX_*` environment variables, for the
/// measurements in docs/demo.md (each names a [`HorizonConfig`] field; the whole config is
/// printed to stderr when any is set). `DIPX_GS=a,b,c` guidance_scale, `DIPX_MATCH=0|1`
/// guidance.match_mass (the step-mass match), `DIPX_KF=0|1` keyframe_hints, `DIPX_KI` keyframe_inpaint_frames,
/// `DIPX_AH` approach_hint_every, `DIPX_WS` walk_stop_hint_every, `DIPX_SETTLE`
/// interact_settle, `DIPX_ISPEED` interact_speed, `DIPX_HOLD` interact_frames, `DIPX_H`
/// history_frames, `DIPX_ITERS` / `DIPX_CLIP` / `DIPX_MINT` guidance iterations /
/// max_grad_norm / min_t, `DIPX_TOL` interact_tolerance, `DIPX_WSMOOTH` / `DIPX_WGOAL` /
/// `DIPX_WPEN` the sit and lie smoothness / goal / penetration weights.
fn experiment_env(c: &mut HorizonConfig) {
    if !std::env::vars().any(|(k, _)| k.starts_with("DIPX_")) {
        return;
    }
    let get = |k: &str| std::env::var(k).ok();
    if let Some(v) = get("DIPX_MATCH") {
        c.guidance.match_mass = v == "1";
    }
    if let Some(v) = get("DIPX_GS") {
        let v: Vec<f32> = v.split(',').filter_map(|x| x.parse().ok()).collect();
        if v.len() == 3 {
            c.guidance_scale = [v[0], v[1], v[2]];
        }
    }
    if let Some(v) = get("DIPX_KF") {
        c.keyframe_hints = v == "1";
    }
    // Parsed numeric overrides: `DIPX_<NAME>` into the field, unparsable values ignored.
    fn set<T: std::str::FromStr>(k: &str, field: &mut T) {
        if let Some(v) = std::env::var(k).ok().and_then(|v| v.parse().ok()) {
            *field = v;
        }
    }
    set("DIPX_SETTLE", &mut c.interact_settle);
    set("DIPX_ISPEED", &mut c.interact_speed);
    set("DIPX_HOLD", &mut c.interact_frames);
    set("DIPX_ITERS", &mut c.guidance.iterations);
    set("DIPX_CLIP", &mut c.guidance.max_grad_norm);
    set("DIPX_MINT", &mut c.guidance.min_t);
    set("DIPX_TOL", &mut c.interact_tolerance);
    set("DIPX_WS", &mut c.walk_stop_hint_every);
    set("DIPX_AH", &mut c.approach_hint_every);
    set("DIPX_H", &mut c.history_frames);
    set("DIPX_KI", &mut c.keyframe_inpaint_frames);
    // Sit and lie weights (index 1 and 2) together.
    for (k, w) in [
        ("DIPX_WSMOOTH", 0usize),
        ("DIPX_WGOAL", 1),
        ("DIPX_WPEN", 2),
    ] {
        if let Some(v) = get(k).and_then(|v| v.parse::<f32>().ok()) {
            for a in [1, 2] {
                let t = &mut c.weights[a];
                match w {
                    0 => t.smoothness = v,
                    1 => t.goal = v,
                    _ => t.penetration = v,
                }
            }
        }
    }
    eprintln!("developer overrides (DIPX_*): {c:?}");
}

/// The motion as CSV, one line per frame: frame, time (s), sub-task index (-1 for the start
/// poses), pelvis x y z (m), facing yaw (degrees about +z; the body's forward
/// `(spine3 - pelvis) x (right hip - left hip)` projected on the floor, 0 = +y), penetration (m).
pub fn track_csv(body: &BodyModel, out: &HorizonOutput) -> String {
    let n = out.frames();
    let fk = ForwardKinematics::new(body);
    let mut st = FkState::with_capacity(n);
    fk.forward(&out.poses, &mut st);
    let j = st.joints();
    let mut s =
        String::from("frame,time_s,subtask,pelvis_x,pelvis_y,pelvis_z,yaw_deg,penetration\n");
    for f in 0..n {
        let b = f * NUM_JOINTS;
        let p = j[b + joint::PELVIS];
        let fwd =
            (j[b + joint::SPINE3] - p).cross(j[b + joint::RIGHT_HIP] - j[b + joint::LEFT_HIP]);
        let yaw = (-fwd.x).atan2(fwd.y).to_degrees();
        let sub = out
            .subtasks
            .iter()
            .position(|r| f >= r.start_frame && f < r.start_frame + r.frames)
            .map_or(-1, |i| i as i64);
        let pen = out.penetration.get(f).copied().unwrap_or(0.0);
        let _ = writeln!(
            s,
            "{f},{:.3},{sub},{:.4},{:.4},{:.4},{yaw:.1},{pen:.4}",
            f as f32 / out.fps,
            p.x,
            p.y,
            p.z
        );
    }
    s
}

/// Per-chunk table: sub-task, frames added, goal frame, goal distance at its end, the
/// unweighted reward terms of the chosen sample and the guidance clip count.
pub fn chunk_table(out: &HorizonOutput) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>5} {:>3} {:>6} {:>5} {:>7} {:>8} {:>8} {:>7} {:>8} {:>9} {:>8} {:>9} {:>7}",
        "chunk",
        "sub",
        "frames",
        "goalf",
        "end m",
        "history",
        "smooth",
        "goal",
        "contact",
        "penetr",
        "skating",
        "total",
        "clipped"
    );
    for (i, c) in out.chunks.iter().enumerate() {
        let r = &c.rewards;
        let _ = writeln!(
            s,
            "{i:>5} {:>3} {:>6} {:>5} {:>7.3} {:>8.4} {:>8.1} {:>7.3} {:>8.3} {:>9.3} {:>8.2} {:>9.3} {:>7}",
            c.subtask,
            c.frames_added,
            c.goal_frame,
            c.end_distance,
            r.history,
            r.smoothness,
            r.goal,
            r.contact,
            r.penetration,
            r.skating,
            r.total,
            c.sample.guide.clipped
        );
    }
    s
}

/// Root-joint rotation quaternions and root positions per frame, for glTF animation.
fn animation_of(body: &BodyModel, poses: &[f32]) -> Animation {
    let mut rotations = Vec::new();
    let mut root = Vec::new();
    for f in poses.chunks_exact(POSE_DIM) {
        rotations.push(
            (0..NUM_JOINTS)
                .map(|j| aa_to_quat(pose::joint_aa(f, j)))
                .collect::<Vec<Quat>>(),
        );
        root.push(body.rest_joints[joint::PELVIS] + pose::trans(f));
    }
    Animation {
        name: "dip_demo".into(),
        fps: dip::motion::pose::FPS,
        rotations,
        root_translations: root,
    }
}

/// Writes the room (static mesh) and the skinned body animated by `poses` (world, 40 fps).
///
/// # Errors
/// Invalid mesh data or an unwritable file.
pub fn write_demo_glb(
    room: &DemoRoom,
    body: &BodyModel,
    poses: &[f32],
    path: &Path,
) -> Result<(), DemoError> {
    let mut b = GlbBuilder::new();
    b.add_static_mesh(&StaticMesh {
        name: "room",
        vertices: &room.vertices,
        faces: &room.faces,
        color: [180, 180, 170],
    })?;
    let joints: Vec<[u8; 4]> = body.skin.iter().map(|s| s.joints).collect();
    let weights: Vec<[f32; 4]> = body.skin.iter().map(|s| s.weights).collect();
    let mesh = SkinnedMesh {
        name: "dip_body",
        rest_vertices: &body.vertices,
        faces: &body.faces,
        joints: &joints,
        weights: &weights,
        joint_parents: &PARENTS,
        rest_joint_positions: &body.rest_joints,
        joint_names: &JOINT_NAMES,
        color: BODY_COLOR,
    };
    b.add_skinned_mesh(&mesh, Some(&animation_of(body, poses)))?;
    b.write(path)?;
    Ok(())
}

const BODY_COLOR: [u8; 3] = [214, 150, 120];
const ROOM_COLOR: [u8; 3] = [175, 180, 185];

/// Renders `frames` evenly spaced frames of the motion: a top-down view of the room below
/// 1.9 m above the floor (so the ceiling does not hide it) with the pelvis path so far, and a
/// side view of the body with the room within 1.8 m of it.
///
/// # Errors
/// A render failure or an unwritable file.
pub fn render_filmstrip(
    room: &DemoRoom,
    body: &BodyModel,
    out: &HorizonOutput,
    frames: usize,
    path: &Path,
) -> Result<(), DemoError> {
    let n = out.frames();
    let fk = ForwardKinematics::new(body);
    let mut st = FkState::with_capacity(n);
    fk.forward(&out.poses, &mut st);
    let pelvis: Vec<Vec3> = (0..n)
        .map(|f| st.joints()[f * NUM_JOINTS + joint::PELVIS])
        .collect();
    let low: Vec<[u32; 3]> = room
        .faces
        .iter()
        .copied()
        .filter(|t| {
            t.iter()
                .all(|&i| room.vertices[i as usize].z < room.floor + 1.9)
        })
        .collect();
    let mut lo = Vec3::INFINITY;
    let mut hi = Vec3::NEG_INFINITY;
    for t in &low {
        for &i in t {
            lo = lo.min(room.vertices[i as usize]);
            hi = hi.max(room.vertices[i as usize]);
        }
    }
    for p in &pelvis {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let mesh = PointSet::from_vertices(body, 0..body.vertices.len() as u32);
    let mut verts = vec![Vec3::ZERO; mesh.len()];
    let (w, h) = (360u32, 270u32);
    let opts = RenderOptions {
        supersample: 1,
        ..RenderOptions::default()
    };
    let picks: Vec<usize> = (0..frames)
        .map(|k| {
            if frames == 1 {
                n - 1
            } else {
                k * (n - 1) / (frames - 1)
            }
        })
        .collect();
    let mut tops = Vec::new();
    let mut sides = Vec::new();
    let mut labels = Vec::new();
    for &f in &picks {
        fk.skin_frame(&st, f, &mesh, &mut verts);
        let top = Camera::ortho_fit(lo, hi, Vec3::NEG_Z, Vec3::Y, w as f32 / h as f32, 0.03);
        let mut c = Canvas::new(w, h, top, opts);
        c.draw_meshes(&[
            MeshRef {
                vertices: &room.vertices,
                faces: &low,
                color: ROOM_COLOR,
            },
            MeshRef {
                vertices: &verts,
                faces: &body.faces,
                color: BODY_COLOR,
            },
        ])?;
        c.draw_polyline(&pelvis[..=f], Stroke::new([30, 90, 220], 2.0).on_top());
        tops.push(c.finish());
        let p = pelvis[f];
        let near: Vec<[u32; 3]> = room
            .faces
            .iter()
            .copied()
            .filter(|t| {
                let cen = t.iter().map(|&i| room.vertices[i as usize]).sum::<Vec3>() / 3.0;
                (cen.truncate() - p.truncate()).length() < 1.8 && cen.z < room.floor + 1.9
            })
            .collect();
        let blo = Vec3::new(p.x - 1.2, p.y - 1.2, room.floor - 0.05);
        let bhi = Vec3::new(p.x + 1.2, p.y + 1.2, room.floor + 1.9);
        let side = Camera::ortho_fit(
            blo,
            bhi,
            Vec3::new(-1.0, -0.35, -0.25),
            Vec3::Z,
            w as f32 / h as f32,
            0.0,
        );
        let mut c = Canvas::new(w, h, side, opts);
        c.draw_meshes(&[
            MeshRef {
                vertices: &room.vertices,
                faces: &near,
                color: ROOM_COLOR,
            },
            MeshRef {
                vertices: &verts,
                faces: &body.faces,
                color: BODY_COLOR,
            },
        ])?;
        sides.push(c.finish());
        let sub = out
            .subtasks
            .iter()
            .find(|s| f >= s.start_frame && f < s.start_frame + s.frames.max(1))
            .map(|s| s.label.as_str())
            .unwrap_or("start");
        labels.push(format!("{:.1}s {sub}", f as f32 / out.fps));
    }
    let mut tiles: Vec<Image> = tops;
    tiles.extend(sides);
    let mut lab: Vec<&str> = labels.iter().map(String::as_str).collect();
    lab.extend(std::iter::repeat_n("", picks.len()));
    let img = grid(&tiles, picks.len() as u32, &lab, 6, [250, 250, 250]);
    img.save_png(path)?;
    Ok(())
}

/// The per-sub-task summary table.
pub fn summary_table(out: &HorizonOutput) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<22} {:>6} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7}  {}",
        "sub-task",
        "chunks",
        "time s",
        "goal m",
        "contact",
        "pen mean",
        "pen max",
        "max step",
        "success",
        "note"
    );
    for r in &out.subtasks {
        let note = match &r.outcome {
            dip::task::horizon::Outcome::Reached => String::new(),
            dip::task::horizon::Outcome::Failed(why) => why.to_string(),
        };
        let _ = writeln!(
            s,
            "{:<22} {:>6} {:>7.2} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>7}  {}",
            r.label,
            r.chunks,
            r.time_s,
            r.goal_distance,
            r.contact,
            r.penetration_mean,
            r.penetration_max,
            r.max_step,
            if r.outcome.success() { "yes" } else { "no" },
            note
        );
    }
    s
}

/// Per-chunk stage times (mean and max over chunks, ms) from the chunk records.
pub fn chunk_stage_table(out: &HorizonOutput) -> String {
    let rows: [(&str, fn(&dip::task::horizon::ChunkRecord) -> Duration); 7] = [
        ("condition", |c| c.condition_time),
        ("denoise", |c| c.sample.denoise_time),
        ("guide fwd", |c| c.sample.guide.forward_time),
        ("guide vjp", |c| c.sample.guide.vjp_time),
        ("rewards+fk", |c| c.sample.guide.reward_time),
        ("blend", |c| c.blend_time),
        ("chunk total", |c| {
            c.condition_time + c.sample_time + c.blend_time
        }),
    ];
    let mut s = String::new();
    let n = out.chunks.len().max(1) as f64;
    let _ = writeln!(
        s,
        "{:<12} {:>10} {:>10}   (per chunk, {} chunks)",
        "stage",
        "mean ms",
        "max ms",
        out.chunks.len()
    );
    for (name, f) in rows {
        let v: Vec<f64> = out
            .chunks
            .iter()
            .map(|c| f(c).as_secs_f64() * 1e3)
            .collect();
        let mean = v.iter().sum::<f64>() / n;
        let max = v.iter().copied().fold(0.0, f64::max);
        let _ = writeln!(s, "{name:<12} {mean:>10.2} {max:>10.2}");
    }
    s
}
