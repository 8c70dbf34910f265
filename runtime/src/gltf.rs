//! glTF 2.0 binary (.glb) writer: static meshes (the room) and a skinned, animated body.
//!
//! Coordinates: the dip world is metres, z up, right-handed, the body facing +y. glTF is
//! y up, right-handed. Everything is placed under one root node `zup_to_yup` whose rotation
//! (by default -90 degrees about x, see [`ZUP_TO_YUP`]) maps world z to glTF +y and world +y
//! to glTF -z; all vertex data, joint translations and animation values are written in the
//! dip world frame, unchanged. glTF's convention is that an asset's front faces +z, so with
//! the default rotation the body faces -z; `GlbBuilder::new().with_root_rotation(`
//! [`ZUP_TO_YUP_FRONT_PLUS_Z`]`)` makes it face +z instead.
//!
//! The skinned mesh node is a root node of the scene with no transform (as the glTF spec
//! recommends: its transform is ignored by skinning); its joints are nodes under the
//! `zup_to_yup` root, so the conversion reaches the skinned vertices through the joints.
//!
//! Skeleton convention: in the rest pose every joint's rotation is the identity, its
//! translation is the offset from its parent's rest position (world frame), so the inverse
//! bind matrix of joint j is a translation by `-rest_joint_positions[j]`. Animation values
//! are local rotations (relative to the parent joint, the root's relative to the world) and
//! the world position of the root joint, sampled at `fps` with LINEAR interpolation.

use std::path::Path;

use glam::{Quat, Vec3};
use serde_json::{Value, json};

/// Rotation of the `zup_to_yup` root node: -90 degrees about x (world z -> glTF +y,
/// world +y -> glTF -z).
pub const ZUP_TO_YUP: Quat = Quat::from_xyzw(
    -std::f32::consts::FRAC_1_SQRT_2,
    0.0,
    0.0,
    std::f32::consts::FRAC_1_SQRT_2,
);

/// Alternative root rotation: 180 degrees about glTF y after [`ZUP_TO_YUP`], so the body's
/// front (world +y) faces glTF +z, the front glTF viewers expect (world +x becomes glTF -x).
pub const ZUP_TO_YUP_FRONT_PLUS_Z: Quat = Quat::from_xyzw(
    0.0,
    std::f32::consts::FRAC_1_SQRT_2,
    std::f32::consts::FRAC_1_SQRT_2,
    0.0,
);

/// Errors from building or writing a glTF file.
#[derive(Debug, thiserror::Error)]
pub enum GltfError {
    /// The output file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// File path.
        path: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Two inputs that must have the same length do not.
    #[error("{mesh}: {what} has {got} entries, expected {expected}")]
    LengthMismatch {
        /// Mesh or animation name.
        mesh: String,
        /// Which input.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// A face refers to a vertex that does not exist.
    #[error("{mesh}: face {face} refers to vertex {index}, but there are {count} vertices")]
    IndexOutOfRange {
        /// Mesh name.
        mesh: String,
        /// Face number.
        face: usize,
        /// Offending index.
        index: u32,
        /// Vertex count.
        count: usize,
    },
    /// A NaN or infinite value.
    #[error("{mesh}: {what} {index} is not finite")]
    NonFinite {
        /// Mesh or animation name.
        mesh: String,
        /// Which input.
        what: &'static str,
        /// Element index.
        index: usize,
    },
    /// Skinning data that cannot be written (bad joint index, negative or zero weights).
    #[error("{mesh}: vertex {vertex}: {what}")]
    BadSkin {
        /// Mesh name.
        mesh: String,
        /// Vertex index.
        vertex: usize,
        /// What is wrong.
        what: String,
    },
    /// A skeleton whose parents are not a tree rooted at joint 0 with parents before children.
    #[error(
        "{mesh}: joint {joint} has parent {parent}; joint 0 must be the only root and parents must precede children"
    )]
    BadParent {
        /// Mesh name.
        mesh: String,
        /// Joint index.
        joint: usize,
        /// Its parent as given.
        parent: i8,
    },
    /// An empty mesh, skeleton or animation, or a non-positive frame rate.
    #[error("{mesh}: {what}")]
    Empty {
        /// Mesh or animation name.
        mesh: String,
        /// What is empty or invalid.
        what: &'static str,
    },
}

/// A static triangle mesh (e.g. the room), in one colour.
#[derive(Clone, Copy, Debug)]
pub struct StaticMesh<'a> {
    /// Node and mesh name.
    pub name: &'a str,
    /// Vertex positions (world, z up).
    pub vertices: &'a [Vec3],
    /// Triangles.
    pub faces: &'a [[u32; 3]],
    /// Base colour (sRGB, converted to glTF's linear factor).
    pub color: [u8; 3],
}

/// A linear-blend-skinned mesh and its skeleton, independent of any body asset.
#[derive(Clone, Copy, Debug)]
pub struct SkinnedMesh<'a> {
    /// Mesh name; joint nodes are named `joint_names[j]` or `joint_<j>`.
    pub name: &'a str,
    /// Rest-pose vertices (world, z up).
    pub rest_vertices: &'a [Vec3],
    /// Triangles.
    pub faces: &'a [[u32; 3]],
    /// Up to 4 joint influences per vertex.
    pub joints: &'a [[u8; 4]],
    /// Weights of those influences (non-negative; normalised to sum 1 on writing).
    pub weights: &'a [[f32; 4]],
    /// Parent of each joint: -1 for joint 0 (the root), otherwise a smaller index.
    pub joint_parents: &'a [i8],
    /// Rest-pose joint positions (world).
    pub rest_joint_positions: &'a [Vec3],
    /// Joint names (empty for `joint_<j>`).
    pub joint_names: &'a [&'a str],
    /// Base colour (sRGB).
    pub color: [u8; 3],
}

/// A skeletal animation: local joint rotations and the root position per frame.
///
/// `R` is any per-frame container of one quaternion per joint (`[Quat; 22]`, `Vec<Quat>`).
#[derive(Clone, Debug)]
pub struct Animation<R = Vec<Quat>> {
    /// Animation name.
    pub name: String,
    /// Frames per second (dip motion is 40).
    pub fps: f32,
    /// Per frame, per joint: rotation relative to the parent joint (joint 0: relative to the
    /// world), identity in the rest pose.
    pub rotations: Vec<R>,
    /// Per frame: world position of the root joint.
    pub root_translations: Vec<Vec3>,
}

/// Accumulates meshes and animations and writes one binary glTF (.glb).
#[derive(Debug)]
pub struct GlbBuilder {
    bin: Vec<u8>,
    buffer_views: Vec<Value>,
    accessors: Vec<Value>,
    meshes: Vec<Value>,
    materials: Vec<Value>,
    nodes: Vec<Value>,
    root_children: Vec<usize>,
    scene_roots: Vec<usize>,
    skins: Vec<Value>,
    animations: Vec<Value>,
}

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_BYTE: u32 = 5121;
const UNSIGNED_INT: u32 = 5125;

impl Default for GlbBuilder {
    fn default() -> GlbBuilder {
        GlbBuilder::new()
    }
}

impl GlbBuilder {
    /// An empty file with the `zup_to_yup` root node (rotation [`ZUP_TO_YUP`]).
    pub fn new() -> GlbBuilder {
        let root = json!({ "name": "zup_to_yup", "rotation": quat_json(ZUP_TO_YUP) });
        GlbBuilder {
            bin: Vec::new(),
            buffer_views: Vec::new(),
            accessors: Vec::new(),
            meshes: Vec::new(),
            materials: Vec::new(),
            nodes: vec![root],
            root_children: Vec::new(),
            scene_roots: vec![0],
            skins: Vec::new(),
            animations: Vec::new(),
        }
    }

    /// Replaces the root node's rotation (e.g. `Quat::from_rotation_y(PI) * ZUP_TO_YUP` to
    /// make a +y-facing body face glTF's +z front).
    pub fn with_root_rotation(mut self, rotation: Quat) -> GlbBuilder {
        self.nodes[0]["rotation"] = quat_json(rotation.normalize());
        self
    }

    /// Adds a static mesh as a child of the root node.
    ///
    /// # Errors
    /// [`GltfError::IndexOutOfRange`], [`GltfError::NonFinite`] or [`GltfError::Empty`] for
    /// invalid input; nothing is added then.
    pub fn add_static_mesh(&mut self, mesh: &StaticMesh<'_>) -> Result<usize, GltfError> {
        check_mesh(mesh.name, mesh.vertices, mesh.faces)?;
        let material = self.add_material(mesh.name, mesh.color);
        let pos = self.add_positions(mesh.vertices);
        let nrm = self.add_vec3(&vertex_normals(mesh.vertices, mesh.faces), ARRAY_BUFFER);
        let idx = self.add_indices(mesh.faces);
        let m = self.meshes.len();
        self.meshes.push(json!({
            "name": mesh.name,
            "primitives": [{
                "attributes": { "POSITION": pos, "NORMAL": nrm },
                "indices": idx, "material": material, "mode": 4
            }]
        }));
        let node = self.nodes.len();
        self.nodes.push(json!({ "name": mesh.name, "mesh": m }));
        self.root_children.push(node);
        Ok(node)
    }

    /// Adds a skinned mesh, its skeleton (joint nodes under the root node) and, if given, its
    /// animation. Returns the index of the skinned mesh's node.
    ///
    /// # Errors
    /// A [`GltfError`] naming the mesh for inconsistent lengths, bad indices or parents,
    /// invalid weights, non-finite values, or an animation with no frames or `fps <= 0`;
    /// nothing is added then.
    pub fn add_skinned_mesh<R: AsRef<[Quat]>>(
        &mut self,
        mesh: &SkinnedMesh<'_>,
        animation: Option<&Animation<R>>,
    ) -> Result<usize, GltfError> {
        let name = mesh.name;
        check_mesh(name, mesh.rest_vertices, mesh.faces)?;
        let nv = mesh.rest_vertices.len();
        let nj = mesh.joint_parents.len();
        let mismatch = |what, expected, got| GltfError::LengthMismatch {
            mesh: name.into(),
            what,
            expected,
            got,
        };
        if mesh.joints.len() != nv {
            return Err(mismatch("joints", nv, mesh.joints.len()));
        }
        if mesh.weights.len() != nv {
            return Err(mismatch("weights", nv, mesh.weights.len()));
        }
        if nj == 0 {
            return Err(GltfError::Empty {
                mesh: name.into(),
                what: "skeleton has no joints",
            });
        }
        if nj > 256 {
            return Err(mismatch("joint_parents (at most 256 joints)", 256, nj));
        }
        if mesh.rest_joint_positions.len() != nj {
            return Err(mismatch(
                "rest_joint_positions",
                nj,
                mesh.rest_joint_positions.len(),
            ));
        }
        if !mesh.joint_names.is_empty() && mesh.joint_names.len() != nj {
            return Err(mismatch("joint_names", nj, mesh.joint_names.len()));
        }
        for (j, &p) in mesh.joint_parents.iter().enumerate() {
            let ok = if j == 0 {
                p == -1
            } else {
                p >= 0 && (p as usize) < j
            };
            if !ok {
                return Err(GltfError::BadParent {
                    mesh: name.into(),
                    joint: j,
                    parent: p,
                });
            }
        }
        if let Some(i) = mesh
            .rest_joint_positions
            .iter()
            .position(|p| !p.is_finite())
        {
            return Err(GltfError::NonFinite {
                mesh: name.into(),
                what: "rest joint position",
                index: i,
            });
        }
        let (joints, weights) = normalise_skin(name, mesh.joints, mesh.weights, nj)?;
        if let Some(a) = animation {
            check_animation(name, a, nj)?;
        }

        // Joint nodes.
        let first_joint = self.nodes.len();
        for j in 0..nj {
            let parent = mesh.joint_parents[j];
            let t = if j == 0 {
                mesh.rest_joint_positions[0]
            } else {
                mesh.rest_joint_positions[j] - mesh.rest_joint_positions[parent as usize]
            };
            let jname = match mesh.joint_names.get(j) {
                Some(n) => n.to_string(),
                None => format!("joint_{j}"),
            };
            self.nodes
                .push(json!({ "name": jname, "translation": vec3_json(t) }));
        }
        for j in 1..nj {
            let parent = first_joint + mesh.joint_parents[j] as usize;
            let children = self.nodes[parent]
                .as_object_mut()
                .map(|o| o.entry("children").or_insert_with(|| json!([])));
            if let Some(Value::Array(c)) = children {
                c.push(json!(first_joint + j));
            }
        }
        self.root_children.push(first_joint);

        // Inverse bind matrices: translation by -rest position (column-major 4x4).
        let mut ibm = Vec::with_capacity(nj * 16);
        for p in mesh.rest_joint_positions {
            ibm.extend_from_slice(&[
                1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -p.x, -p.y, -p.z, 1.0,
            ]);
        }
        let ibm_view = self.add_view(bytemuck::cast_slice(&ibm), None);
        let ibm_acc = self.add_accessor(json!({
            "bufferView": ibm_view, "componentType": FLOAT, "count": nj, "type": "MAT4"
        }));
        let skin = self.skins.len();
        self.skins.push(json!({
            "name": format!("{name}_skin"),
            "inverseBindMatrices": ibm_acc,
            "skeleton": first_joint,
            "joints": (first_joint..first_joint + nj).collect::<Vec<_>>()
        }));

        // Mesh.
        let material = self.add_material(name, mesh.color);
        let pos = self.add_positions(mesh.rest_vertices);
        let nrm = self.add_vec3(
            &vertex_normals(mesh.rest_vertices, mesh.faces),
            ARRAY_BUFFER,
        );
        let jv = self.add_view(bytemuck::cast_slice(&joints), Some(ARRAY_BUFFER));
        let jacc = self.add_accessor(json!({
            "bufferView": jv, "componentType": UNSIGNED_BYTE, "count": nv, "type": "VEC4"
        }));
        let wv = self.add_view(bytemuck::cast_slice(&weights), Some(ARRAY_BUFFER));
        let wacc = self.add_accessor(json!({
            "bufferView": wv, "componentType": FLOAT, "count": nv, "type": "VEC4"
        }));
        let idx = self.add_indices(mesh.faces);
        let m = self.meshes.len();
        self.meshes.push(json!({
            "name": name,
            "primitives": [{
                "attributes": { "POSITION": pos, "NORMAL": nrm, "JOINTS_0": jacc, "WEIGHTS_0": wacc },
                "indices": idx, "material": material, "mode": 4
            }]
        }));
        let node = self.nodes.len();
        self.nodes
            .push(json!({ "name": name, "mesh": m, "skin": skin }));
        self.scene_roots.push(node);

        if let Some(a) = animation {
            self.add_animation(a, first_joint, nj);
        }
        Ok(node)
    }

    fn add_animation<R: AsRef<[Quat]>>(&mut self, a: &Animation<R>, first_joint: usize, nj: usize) {
        let frames = a.rotations.len();
        let times: Vec<f32> = (0..frames).map(|i| i as f32 / a.fps).collect();
        let tv = self.add_view(bytemuck::cast_slice(&times), None);
        let tacc = self.add_accessor(json!({
            "bufferView": tv, "componentType": FLOAT, "count": frames, "type": "SCALAR",
            "min": [times[0]], "max": [times[frames - 1]]
        }));
        let mut samplers = Vec::with_capacity(nj + 1);
        let mut channels = Vec::with_capacity(nj + 1);
        for j in 0..nj {
            // Unit quaternions, signs made continuous so LINEAR slerp takes the short way.
            let mut q = Vec::with_capacity(frames * 4);
            let mut prev = Quat::IDENTITY;
            for (f, frame) in a.rotations.iter().enumerate() {
                let mut r = frame.as_ref()[j].normalize();
                if f > 0 && r.dot(prev) < 0.0 {
                    r = -r;
                }
                prev = r;
                q.extend_from_slice(&[r.x, r.y, r.z, r.w]);
            }
            let qv = self.add_view(bytemuck::cast_slice(&q), None);
            let qacc = self.add_accessor(json!({
                "bufferView": qv, "componentType": FLOAT, "count": frames, "type": "VEC4"
            }));
            channels.push(json!({ "sampler": samplers.len(), "target": { "node": first_joint + j, "path": "rotation" } }));
            samplers.push(json!({ "input": tacc, "output": qacc, "interpolation": "LINEAR" }));
        }
        let tr = self.add_vec3(&a.root_translations, None);
        channels.push(json!({ "sampler": samplers.len(), "target": { "node": first_joint, "path": "translation" } }));
        samplers.push(json!({ "input": tacc, "output": tr, "interpolation": "LINEAR" }));
        self.animations
            .push(json!({ "name": a.name, "samplers": samplers, "channels": channels }));
    }

    fn add_material(&mut self, name: &str, color: [u8; 3]) -> usize {
        let lin = color.map(srgb_to_linear);
        self.materials.push(json!({
            "name": name,
            "pbrMetallicRoughness": {
                "baseColorFactor": [lin[0], lin[1], lin[2], 1.0],
                "metallicFactor": 0.0, "roughnessFactor": 0.85
            },
            "doubleSided": true
        }));
        self.materials.len() - 1
    }

    /// Appends bytes as a new buffer view, 4-byte aligned.
    fn add_view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        let mut v = json!({ "buffer": 0, "byteOffset": offset, "byteLength": bytes.len() });
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.buffer_views.push(v);
        self.buffer_views.len() - 1
    }

    fn add_accessor(&mut self, a: Value) -> usize {
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    fn add_vec3(&mut self, v: &[Vec3], target: impl Into<Option<u32>>) -> usize {
        let flat: Vec<f32> = v.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
        let view = self.add_view(bytemuck::cast_slice(&flat), target.into());
        self.add_accessor(json!({
            "bufferView": view, "componentType": FLOAT, "count": v.len(), "type": "VEC3"
        }))
    }

    /// POSITION accessor with the min/max glTF requires.
    fn add_positions(&mut self, v: &[Vec3]) -> usize {
        let acc = self.add_vec3(v, ARRAY_BUFFER);
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for &p in v {
            lo = lo.min(p);
            hi = hi.max(p);
        }
        self.accessors[acc]["min"] = vec3_json(lo);
        self.accessors[acc]["max"] = vec3_json(hi);
        acc
    }

    fn add_indices(&mut self, faces: &[[u32; 3]]) -> usize {
        let view = self.add_view(bytemuck::cast_slice(faces), Some(ELEMENT_ARRAY_BUFFER));
        self.add_accessor(json!({
            "bufferView": view, "componentType": UNSIGNED_INT, "count": faces.len() * 3, "type": "SCALAR"
        }))
    }

    /// The glTF JSON document (without the binary chunk).
    pub fn json(&self) -> Value {
        let mut nodes = self.nodes.clone();
        if !self.root_children.is_empty() {
            nodes[0]["children"] = json!(self.root_children);
        }
        let mut doc = json!({
            "asset": {
                "version": "2.0",
                "generator": concat!("dip-runtime ", env!("CARGO_PKG_VERSION")),
                "extras": { "source_axes": "dip world: metres, z up, body faces +y; root node zup_to_yup converts to glTF y up" }
            },
            "scene": 0,
            "scenes": [{ "name": "dip", "nodes": self.scene_roots }],
            "nodes": nodes,
        });
        let fields: [(&str, &Vec<Value>); 6] = [
            ("meshes", &self.meshes),
            ("materials", &self.materials),
            ("accessors", &self.accessors),
            ("bufferViews", &self.buffer_views),
            ("skins", &self.skins),
            ("animations", &self.animations),
        ];
        for (k, v) in fields {
            if !v.is_empty() {
                doc[k] = json!(v);
            }
        }
        if !self.bin.is_empty() {
            doc["buffers"] = json!([{ "byteLength": self.bin.len() }]);
        }
        doc
    }

    /// The complete .glb file: header, JSON chunk (space padded) and BIN chunk (zero padded).
    pub fn to_glb(&self) -> Vec<u8> {
        let mut json = self.json().to_string().into_bytes();
        while json.len() % 4 != 0 {
            json.push(b' ');
        }
        let mut bin = self.bin.clone();
        while bin.len() % 4 != 0 {
            bin.push(0);
        }
        let has_bin = !bin.is_empty();
        let total = 12 + 8 + json.len() + if has_bin { 8 + bin.len() } else { 0 };
        let mut out = Vec::with_capacity(total);
        out.extend_from_slice(b"glTF");
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&(total as u32).to_le_bytes());
        out.extend_from_slice(&(json.len() as u32).to_le_bytes());
        out.extend_from_slice(&0x4E4F_534Au32.to_le_bytes());
        out.extend_from_slice(&json);
        if has_bin {
            out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
            out.extend_from_slice(&0x004E_4942u32.to_le_bytes());
            out.extend_from_slice(&bin);
        }
        out
    }

    /// Writes the .glb file.
    ///
    /// # Errors
    /// [`GltfError::Io`] naming the path if it cannot be written.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<(), GltfError> {
        let path = path.as_ref();
        std::fs::write(path, self.to_glb()).map_err(|source| GltfError::Io {
            path: path.display().to_string(),
            source,
        })
    }
}

fn check_mesh(name: &str, vertices: &[Vec3], faces: &[[u32; 3]]) -> Result<(), GltfError> {
    if vertices.is_empty() || faces.is_empty() {
        return Err(GltfError::Empty {
            mesh: name.into(),
            what: "mesh has no vertices or no faces",
        });
    }
    if let Some(i) = vertices.iter().position(|p| !p.is_finite()) {
        return Err(GltfError::NonFinite {
            mesh: name.into(),
            what: "vertex",
            index: i,
        });
    }
    for (fi, f) in faces.iter().enumerate() {
        if let Some(&index) = f.iter().find(|&&i| i as usize >= vertices.len()) {
            return Err(GltfError::IndexOutOfRange {
                mesh: name.into(),
                face: fi,
                index,
                count: vertices.len(),
            });
        }
    }
    Ok(())
}

fn check_animation<R: AsRef<[Quat]>>(
    name: &str,
    a: &Animation<R>,
    nj: usize,
) -> Result<(), GltfError> {
    let mesh = format!("{name}/{}", a.name);
    if a.rotations.is_empty() {
        return Err(GltfError::Empty {
            mesh,
            what: "animation has no frames",
        });
    }
    if !(a.fps > 0.0 && a.fps.is_finite()) {
        return Err(GltfError::Empty {
            mesh,
            what: "animation fps must be positive",
        });
    }
    if a.root_translations.len() != a.rotations.len() {
        return Err(GltfError::LengthMismatch {
            mesh,
            what: "root_translations",
            expected: a.rotations.len(),
            got: a.root_translations.len(),
        });
    }
    for (f, frame) in a.rotations.iter().enumerate() {
        let r = frame.as_ref();
        if r.len() != nj {
            return Err(GltfError::LengthMismatch {
                mesh,
                what: "rotations of a frame",
                expected: nj,
                got: r.len(),
            });
        }
        if r.iter()
            .any(|q| !q.is_finite() || q.length_squared() < 1e-12)
        {
            return Err(GltfError::NonFinite {
                mesh,
                what: "rotation frame",
                index: f,
            });
        }
    }
    if let Some(f) = a.root_translations.iter().position(|t| !t.is_finite()) {
        return Err(GltfError::NonFinite {
            mesh,
            what: "root translation frame",
            index: f,
        });
    }
    Ok(())
}

/// Per-vertex joint indices and weights, as written to JOINTS_0 / WEIGHTS_0.
type SkinArrays = (Vec<[u8; 4]>, Vec<[f32; 4]>);

/// Validated skin: weights normalised to sum 1, duplicate joints merged, unused slots joint 0.
fn normalise_skin(
    name: &str,
    joints: &[[u8; 4]],
    weights: &[[f32; 4]],
    nj: usize,
) -> Result<SkinArrays, GltfError> {
    let mut oj = Vec::with_capacity(joints.len());
    let mut ow = Vec::with_capacity(joints.len());
    for (v, (j, w)) in joints.iter().zip(weights).enumerate() {
        let bad = |what: String| GltfError::BadSkin {
            mesh: name.into(),
            vertex: v,
            what,
        };
        let mut js = [0u8; 4];
        let mut ws = [0f32; 4];
        let mut n = 0;
        for k in 0..4 {
            if !(w[k].is_finite() && w[k] >= 0.0) {
                return Err(bad(format!("weight {} is negative or not finite", w[k])));
            }
            if w[k] == 0.0 {
                continue;
            }
            if j[k] as usize >= nj {
                return Err(bad(format!(
                    "joint {} out of range (skeleton has {nj})",
                    j[k]
                )));
            }
            match js[..n].iter().position(|&x| x == j[k]) {
                Some(p) => ws[p] += w[k],
                None => {
                    js[n] = j[k];
                    ws[n] = w[k];
                    n += 1;
                }
            }
        }
        let sum: f32 = ws.iter().sum();
        if sum.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return Err(bad("weights sum to zero".into()));
        }
        for x in &mut ws {
            *x /= sum;
        }
        oj.push(js);
        ow.push(ws);
    }
    Ok((oj, ow))
}

/// Area-weighted vertex normals; vertices without faces get +z (world up).
fn vertex_normals(vertices: &[Vec3], faces: &[[u32; 3]]) -> Vec<Vec3> {
    let mut n = vec![Vec3::ZERO; vertices.len()];
    for f in faces {
        let (a, b, c) = (
            vertices[f[0] as usize],
            vertices[f[1] as usize],
            vertices[f[2] as usize],
        );
        let fnrm = (b - a).cross(c - a);
        for &i in f {
            n[i as usize] += fnrm;
        }
    }
    n.into_iter()
        .map(|v| v.try_normalize().unwrap_or(Vec3::Z))
        .collect()
}

fn srgb_to_linear(c: u8) -> f32 {
    let c = c as f32 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

fn vec3_json(v: Vec3) -> Value {
    json!([v.x, v.y, v.z])
}

fn quat_json(q: Quat) -> Value {
    json!([q.x, q.y, q.z, q.w])
}
