//! glTF writer: the .glb parses back (chunks, alignment, accessors, min/max), the skeleton,
//! skin and animation say what was given, and skinning the file's data reproduces the pose.

use dip::body::skeleton::{NUM_JOINTS, PARENTS};
use dip_runtime::gltf::{
    Animation, GlbBuilder, GltfError, SkinnedMesh, StaticMesh, ZUP_TO_YUP, ZUP_TO_YUP_FRONT_PLUS_Z,
};
use glam::{Mat4, Quat, Vec3};
use serde_json::Value;

/// A parsed .glb: the JSON document and the BIN chunk.
struct Glb {
    json: Value,
    bin: Vec<u8>,
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// Minimal GLB reader that checks the container rules of the glTF 2.0 spec.
fn read_glb(bytes: &[u8]) -> Glb {
    assert!(bytes.len() >= 20, "file too short");
    assert_eq!(&bytes[0..4], b"glTF", "magic");
    assert_eq!(u32_at(bytes, 4), 2, "version");
    assert_eq!(u32_at(bytes, 8) as usize, bytes.len(), "header length");
    let jlen = u32_at(bytes, 12) as usize;
    assert_eq!(u32_at(bytes, 16), 0x4E4F534A, "first chunk must be JSON");
    assert_eq!(jlen % 4, 0, "JSON chunk length not 4-aligned");
    let jtext = std::str::from_utf8(&bytes[20..20 + jlen]).expect("JSON is UTF-8");
    let json: Value = serde_json::from_str(jtext.trim_end_matches(' ')).expect("JSON parses");
    let mut bin = Vec::new();
    let at = 20 + jlen;
    if at < bytes.len() {
        let blen = u32_at(bytes, at) as usize;
        assert_eq!(
            u32_at(bytes, at + 4),
            0x004E4942,
            "second chunk must be BIN"
        );
        assert_eq!(blen % 4, 0, "BIN chunk length not 4-aligned");
        assert_eq!(at + 8 + blen, bytes.len(), "trailing bytes after BIN chunk");
        bin = bytes[at + 8..at + 8 + blen].to_vec();
        let declared = json["buffers"][0]["byteLength"]
            .as_u64()
            .expect("buffer length") as usize;
        assert!(
            declared <= blen && blen - declared < 4,
            "buffer byteLength {declared} vs chunk {blen}"
        );
    }
    Glb { json, bin }
}

fn uint(v: &Value) -> usize {
    v.as_u64()
        .unwrap_or_else(|| panic!("not an unsigned integer: {v}")) as usize
}

impl Glb {
    /// Checks every buffer view and accessor fits, is aligned, and has a known type.
    fn check_accessors(&self) {
        let views = self.json["bufferViews"].as_array().expect("bufferViews");
        for v in views {
            let (off, len) = (uint(&v["byteOffset"]), uint(&v["byteLength"]));
            assert_eq!(off % 4, 0, "bufferView offset {off} not 4-aligned");
            assert!(off + len <= self.bin.len(), "bufferView past the buffer");
        }
        for a in self.json["accessors"].as_array().expect("accessors") {
            let view = &views[uint(&a["bufferView"])];
            let comp = match uint(&a["componentType"]) {
                5121 => 1,
                5123 => 2,
                5125 | 5126 => 4,
                c => panic!("component type {c}"),
            };
            let n = match a["type"].as_str().expect("type") {
                "SCALAR" => 1,
                "VEC3" => 3,
                "VEC4" => 4,
                "MAT4" => 16,
                t => panic!("type {t}"),
            };
            assert_eq!(
                uint(&a["count"]) * comp * n,
                uint(&view["byteLength"]),
                "accessor size vs view: {a}"
            );
        }
    }

    fn accessor(&self, i: usize) -> &Value {
        &self.json["accessors"][i]
    }

    fn bytes(&self, accessor: usize) -> &[u8] {
        let view = &self.json["bufferViews"][uint(&self.accessor(accessor)["bufferView"])];
        let off = uint(&view["byteOffset"]);
        &self.bin[off..off + uint(&view["byteLength"])]
    }

    fn floats(&self, accessor: usize) -> Vec<f32> {
        assert_eq!(uint(&self.accessor(accessor)["componentType"]), 5126);
        self.bytes(accessor)
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }

    fn vec3s(&self, accessor: usize) -> Vec<Vec3> {
        self.floats(accessor)
            .chunks_exact(3)
            .map(Vec3::from_slice)
            .collect()
    }

    /// POSITION accessors must carry min/max equal to the data's bounds.
    fn check_position_bounds(&self) -> usize {
        let mut checked = 0;
        for m in self.json["meshes"].as_array().expect("meshes") {
            for p in m["primitives"].as_array().expect("primitives") {
                let pos = uint(&p["attributes"]["POSITION"]);
                let a = self.accessor(pos);
                let data = self.vec3s(pos);
                let lo = data.iter().fold(Vec3::INFINITY, |a, &b| a.min(b));
                let hi = data.iter().fold(Vec3::NEG_INFINITY, |a, &b| a.max(b));
                let get = |k: &str| {
                    Vec3::from_slice(
                        &serde_json::from_value::<Vec<f32>>(a[k].clone()).expect("min/max arrays"),
                    )
                };
                assert_eq!(get("min"), lo, "POSITION min");
                assert_eq!(get("max"), hi, "POSITION max");
                checked += 1;
            }
        }
        checked
    }
}

/// Box room: floor and four walls, open at the top.
fn room() -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let (x, y, z) = (2.0, 2.5, 2.4);
    let v = vec![
        Vec3::new(-x, -y, 0.0),
        Vec3::new(x, -y, 0.0),
        Vec3::new(x, y, 0.0),
        Vec3::new(-x, y, 0.0),
        Vec3::new(-x, -y, z),
        Vec3::new(x, -y, z),
        Vec3::new(x, y, z),
        Vec3::new(-x, y, z),
    ];
    let f = vec![
        [0, 1, 2],
        [0, 2, 3],
        [0, 4, 5],
        [0, 5, 1],
        [1, 5, 6],
        [1, 6, 2],
        [2, 6, 7],
        [2, 7, 3],
        [3, 7, 4],
        [3, 4, 0],
    ];
    (v, f)
}

/// Synthetic 22-joint stick figure on the dip skeleton: joints spread out, and a small box of
/// 8 vertices around each joint's position, each box skinned to its joint (with a second
/// influence on the parent for half of the vertices).
struct Figure {
    joints_pos: Vec<Vec3>,
    vertices: Vec<Vec3>,
    faces: Vec<[u32; 3]>,
    joints: Vec<[u8; 4]>,
    weights: Vec<[f32; 4]>,
}

fn figure() -> Figure {
    let joints_pos: Vec<Vec3> = (0..NUM_JOINTS)
        .map(|j| {
            let side = if j % 3 == 1 {
                0.1
            } else if j % 3 == 2 {
                -0.1
            } else {
                0.0
            };
            Vec3::new(
                side * (1.0 + j as f32 * 0.1),
                0.01 * j as f32,
                0.9 + 0.04 * j as f32 - if j % 3 != 0 && j < 12 { 0.6 } else { 0.0 },
            )
        })
        .collect();
    let mut f = Figure {
        joints_pos: joints_pos.clone(),
        vertices: vec![],
        faces: vec![],
        joints: vec![],
        weights: vec![],
    };
    for (j, &c) in joints_pos.iter().enumerate() {
        let base = f.vertices.len() as u32;
        for i in 0..8 {
            let d = Vec3::new(
                if i & 1 == 0 { -0.02 } else { 0.02 },
                if i & 2 == 0 { -0.02 } else { 0.02 },
                if i & 4 == 0 { -0.02 } else { 0.03 },
            );
            f.vertices.push(c + d);
            let parent = PARENTS[j].max(0) as u8;
            if i % 2 == 0 || j == 0 {
                f.joints.push([j as u8, 0, 0, 0]);
                f.weights.push([1.0, 0.0, 0.0, 0.0]);
            } else {
                // Unnormalised on purpose: the writer normalises.
                f.joints.push([j as u8, parent, 0, 0]);
                f.weights.push([1.5, 0.5, 0.0, 0.0]);
            }
        }
        for t in [
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ] {
            f.faces.push([base + t[0], base + t[1], base + t[2]]);
        }
    }
    f
}

fn skinned(f: &Figure) -> SkinnedMesh<'_> {
    SkinnedMesh {
        name: "body",
        rest_vertices: &f.vertices,
        faces: &f.faces,
        joints: &f.joints,
        weights: &f.weights,
        joint_parents: &PARENTS,
        rest_joint_positions: &f.joints_pos,
        joint_names: &dip::body::skeleton::JOINT_NAMES,
        color: [200, 150, 120],
    }
}

/// 2 s at 40 fps: the left knee bends to 90 degrees, the pelvis walks along +y and turns.
fn animation() -> Animation<[Quat; NUM_JOINTS]> {
    let frames = 80;
    let mut rotations = Vec::new();
    let mut root_translations = Vec::new();
    for k in 0..frames {
        let t = k as f32 / (frames - 1) as f32;
        let mut r = [Quat::IDENTITY; NUM_JOINTS];
        r[0] = Quat::from_rotation_z(0.5 * t);
        r[4] = Quat::from_rotation_x(std::f32::consts::FRAC_PI_2 * t);
        // A sign flip on one frame must be undone by the writer (same rotation).
        r[9] = if k == 40 {
            -Quat::from_rotation_y(0.2)
        } else {
            Quat::from_rotation_y(0.2)
        };
        rotations.push(r);
        root_translations.push(Vec3::new(0.0, 1.2 * t, 0.9));
    }
    Animation {
        name: "walk".into(),
        fps: 40.0,
        rotations,
        root_translations,
    }
}

fn build() -> (Vec<u8>, Figure, Animation<[Quat; NUM_JOINTS]>) {
    let (rv, rf) = room();
    let fig = figure();
    let anim = animation();
    let mut b = GlbBuilder::new();
    b.add_static_mesh(&StaticMesh {
        name: "room",
        vertices: &rv,
        faces: &rf,
        color: [180, 180, 170],
    })
    .expect("room ok");
    b.add_skinned_mesh(&skinned(&fig), Some(&anim))
        .expect("body ok");
    (b.to_glb(), fig, anim)
}

fn node_index(g: &Glb, name: &str) -> usize {
    g.json["nodes"]
        .as_array()
        .expect("nodes")
        .iter()
        .position(|n| n["name"] == name)
        .unwrap_or_else(|| panic!("no node {name}"))
}

#[test]
fn glb_container_accessors_and_position_bounds_are_valid() {
    let (bytes, fig, _) = build();
    let g = read_glb(&bytes);
    assert_eq!(g.json["asset"]["version"], "2.0");
    g.check_accessors();
    assert_eq!(g.check_position_bounds(), 2);
    let meshes = g.json["meshes"].as_array().expect("meshes");
    let body = meshes
        .iter()
        .find(|m| m["name"] == "body")
        .expect("body mesh");
    let attrs = &body["primitives"][0]["attributes"];
    assert_eq!(
        uint(&g.accessor(uint(&attrs["POSITION"]))["count"]),
        fig.vertices.len()
    );
    assert_eq!(
        uint(&g.accessor(uint(&attrs["NORMAL"]))["count"]),
        fig.vertices.len()
    );
    assert_eq!(
        uint(&g.accessor(uint(&attrs["JOINTS_0"]))["componentType"]),
        5121
    );
    assert_eq!(
        uint(&g.accessor(uint(&body["primitives"][0]["indices"]))["count"]),
        fig.faces.len() * 3
    );
    // Normals are unit length; weights are normalised.
    for n in g.vec3s(uint(&attrs["NORMAL"])) {
        assert!((n.length() - 1.0).abs() < 1e-5);
    }
    let w = g.floats(uint(&attrs["WEIGHTS_0"]));
    for v in w.chunks_exact(4) {
        assert!((v.iter().sum::<f32>() - 1.0).abs() < 1e-6, "weights {v:?}");
    }
    // Vertex 9 (joint 1, odd corner) was given [1.5, 0.5].
    assert_eq!(&w[36..40], &[0.75, 0.25, 0.0, 0.0]);
    // The scene has the z-up -> y-up root and the skinned mesh node at the top level.
    let roots: Vec<usize> =
        serde_json::from_value(g.json["scenes"][0]["nodes"].clone()).expect("roots");
    assert_eq!(roots, vec![0, node_index(&g, "body")]);
    let rot: Vec<f32> =
        serde_json::from_value(g.json["nodes"][0]["rotation"].clone()).expect("rotation");
    assert_eq!(
        rot,
        vec![ZUP_TO_YUP.x, ZUP_TO_YUP.y, ZUP_TO_YUP.z, ZUP_TO_YUP.w]
    );
    let up = ZUP_TO_YUP * Vec3::Z;
    assert!(
        (up - Vec3::Y).length() < 1e-6,
        "world up must become glTF +y"
    );
}

#[test]
fn skeleton_nodes_follow_parents_with_rest_offsets_and_inverse_bind_matrices() {
    let (bytes, fig, _) = build();
    let g = read_glb(&bytes);
    let skin = &g.json["skins"][0];
    let joints: Vec<usize> = serde_json::from_value(skin["joints"].clone()).expect("joints");
    assert_eq!(joints.len(), NUM_JOINTS);
    assert_eq!(uint(&skin["skeleton"]), joints[0]);
    let nodes = g.json["nodes"].as_array().expect("nodes");
    // Root joint hangs under the conversion root; every other joint under its parent.
    let root_children: Vec<usize> =
        serde_json::from_value(nodes[0]["children"].clone()).expect("children");
    assert!(root_children.contains(&joints[0]));
    for j in 1..NUM_JOINTS {
        let p = joints[PARENTS[j] as usize];
        let ch: Vec<usize> =
            serde_json::from_value(nodes[p]["children"].clone()).expect("parent has children");
        assert!(
            ch.contains(&joints[j]),
            "joint {j} not a child of its parent"
        );
        let t: Vec<f32> =
            serde_json::from_value(nodes[joints[j]]["translation"].clone()).expect("translation");
        let want = fig.joints_pos[j] - fig.joints_pos[PARENTS[j] as usize];
        assert!((Vec3::from_slice(&t) - want).length() < 1e-6);
    }
    assert_eq!(nodes[joints[15]]["name"], "head");
    let ibm = g.floats(uint(&skin["inverseBindMatrices"]));
    assert_eq!(ibm.len(), NUM_JOINTS * 16);
    for j in 0..NUM_JOINTS {
        let m = Mat4::from_cols_slice(&ibm[j * 16..j * 16 + 16]);
        assert!(
            (m.transform_point3(fig.joints_pos[j])).length() < 1e-6,
            "IBM of {j} must map its rest position to 0"
        );
    }
}

#[test]
fn animation_has_linear_samplers_at_40_fps_with_continuous_unit_quaternions() {
    let (bytes, _, anim) = build();
    let g = read_glb(&bytes);
    let a = &g.json["animations"][0];
    assert_eq!(a["name"], "walk");
    let channels = a["channels"].as_array().expect("channels");
    assert_eq!(channels.len(), NUM_JOINTS + 1);
    let samplers = a["samplers"].as_array().expect("samplers");
    for s in samplers {
        assert_eq!(s["interpolation"], "LINEAR");
    }
    let input = uint(&samplers[0]["input"]);
    let times = g.floats(input);
    assert_eq!(times.len(), 80);
    for (i, t) in times.iter().enumerate() {
        assert!((t - i as f32 / 40.0).abs() < 1e-6);
    }
    assert_eq!(
        g.accessor(input)["max"][0].as_f64().map(|x| x as f32),
        Some(79.0 / 40.0)
    );
    let joints: Vec<usize> =
        serde_json::from_value(g.json["skins"][0]["joints"].clone()).expect("joints");
    for c in channels {
        let node = uint(&c["target"]["node"]);
        let out = g.floats(uint(&samplers[uint(&c["sampler"])]["output"]));
        match c["target"]["path"].as_str() {
            Some("rotation") => {
                let j = joints
                    .iter()
                    .position(|&n| n == node)
                    .expect("rotation targets a joint");
                let qs: Vec<Quat> = out.chunks_exact(4).map(Quat::from_slice).collect();
                assert_eq!(qs.len(), 80);
                for (k, q) in qs.iter().enumerate() {
                    assert!((q.length() - 1.0).abs() < 1e-5);
                    assert!(
                        q.dot(anim.rotations[k][j]).abs() > 1.0 - 1e-5,
                        "joint {j} frame {k}"
                    );
                    if k > 0 {
                        assert!(q.dot(qs[k - 1]) >= 0.0, "sign flip at joint {j} frame {k}");
                    }
                }
            }
            Some("translation") => {
                assert_eq!(node, joints[0]);
                let t: Vec<Vec3> = out.chunks_exact(3).map(Vec3::from_slice).collect();
                assert_eq!(t, anim.root_translations);
            }
            p => panic!("unexpected path {p:?}"),
        }
    }
}

#[test]
fn skinning_the_files_data_bends_the_knee_about_the_knee_joint() {
    let (bytes, fig, anim) = build();
    let g = read_glb(&bytes);
    let nodes = g.json["nodes"].as_array().expect("nodes");
    let skin = &g.json["skins"][0];
    let joints: Vec<usize> = serde_json::from_value(skin["joints"].clone()).expect("joints");
    let ibm = g.floats(uint(&skin["inverseBindMatrices"]));
    let a = &g.json["animations"][0];
    let samplers = a["samplers"].as_array().expect("samplers");
    let frame = 79;
    // Local transforms at the last frame, from the file only.
    let mut rot = vec![Quat::IDENTITY; NUM_JOINTS];
    let mut trans: Vec<Vec3> = joints
        .iter()
        .map(|&n| {
            Vec3::from_slice(
                &serde_json::from_value::<Vec<f32>>(nodes[n]["translation"].clone()).expect("t"),
            )
        })
        .collect();
    for c in a["channels"].as_array().expect("channels") {
        let j = joints
            .iter()
            .position(|&n| n == uint(&c["target"]["node"]))
            .expect("joint");
        let out = g.floats(uint(&samplers[uint(&c["sampler"])]["output"]));
        if c["target"]["path"] == "rotation" {
            rot[j] = Quat::from_slice(&out[frame * 4..frame * 4 + 4]);
        } else {
            trans[j] = Vec3::from_slice(&out[frame * 3..frame * 3 + 3]);
        }
    }
    let mut global = vec![Mat4::IDENTITY; NUM_JOINTS];
    for j in 0..NUM_JOINTS {
        let local = Mat4::from_rotation_translation(rot[j], trans[j]);
        global[j] = if j == 0 {
            local
        } else {
            global[PARENTS[j] as usize] * local
        };
    }
    let attrs = &g.json["meshes"][1]["primitives"][0]["attributes"];
    let pos = g.vec3s(uint(&attrs["POSITION"]));
    let jts = g.bytes(uint(&attrs["JOINTS_0"])).to_vec();
    let wts = g.floats(uint(&attrs["WEIGHTS_0"]));
    let skin_vertex = |v: usize| -> Vec3 {
        let mut m = Mat4::ZERO;
        for k in 0..4 {
            let j = jts[v * 4 + k] as usize;
            m += (global[j] * Mat4::from_cols_slice(&ibm[j * 16..j * 16 + 16])) * wts[v * 4 + k];
        }
        m.transform_point3(pos[v])
    };
    // Independent expectation for the left ankle's box (joint 7, child of the left knee, 4):
    // world = root transform applied to (knee + R_knee (p - knee)), root about the pelvis.
    let (pelvis, knee) = (fig.joints_pos[0], fig.joints_pos[4]);
    let r0 = anim.rotations[frame][0];
    let r4 = anim.rotations[frame][4];
    for v in 7 * 8..7 * 8 + 8 {
        if fig.weights[v][1] != 0.0 {
            continue; // only the vertices fully on the ankle
        }
        let p = fig.vertices[v];
        let bent = knee + r4 * (p - knee);
        let want = anim.root_translations[frame] + r0 * (bent - pelvis);
        let got = skin_vertex(v);
        assert!((got - want).length() < 1e-4, "vertex {v}: {got} vs {want}");
    }
    // At rest (identity rotations, rest translations) skinning is the identity.
    let rest_global: Vec<Mat4> = {
        let mut gl = vec![Mat4::IDENTITY; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let t = Vec3::from_slice(
                &serde_json::from_value::<Vec<f32>>(nodes[joints[j]]["translation"].clone())
                    .expect("t"),
            );
            gl[j] = if j == 0 {
                Mat4::from_translation(t)
            } else {
                gl[PARENTS[j] as usize] * Mat4::from_translation(t)
            };
        }
        gl
    };
    for j in 0..NUM_JOINTS {
        let m = rest_global[j] * Mat4::from_cols_slice(&ibm[j * 16..j * 16 + 16]);
        assert!(
            m.abs_diff_eq(Mat4::IDENTITY, 1e-5),
            "joint {j} rest skinning is not the identity"
        );
    }
}

#[test]
fn invalid_inputs_are_rejected_with_errors_naming_the_mesh() {
    let fig = figure();
    let anim = animation();
    let mut b = GlbBuilder::new();
    let bad_faces = [[0u32, 1, 999]];
    let err = b
        .add_static_mesh(&StaticMesh {
            name: "room",
            vertices: &fig.vertices,
            faces: &bad_faces,
            color: [0, 0, 0],
        })
        .expect_err("bad index");
    assert!(
        matches!(err, GltfError::IndexOutOfRange { index: 999, .. })
            && err.to_string().contains("room"),
        "{err}"
    );
    let mut nan = fig.vertices.clone();
    nan[3].y = f32::NAN;
    let err = b
        .add_static_mesh(&StaticMesh {
            name: "scan",
            vertices: &nan,
            faces: &fig.faces,
            color: [0, 0, 0],
        })
        .expect_err("nan");
    assert!(
        matches!(err, GltfError::NonFinite { index: 3, .. }) && err.to_string().contains("scan"),
        "{err}"
    );
    let err = b
        .add_static_mesh(&StaticMesh {
            name: "empty",
            vertices: &[],
            faces: &[],
            color: [0, 0, 0],
        })
        .expect_err("empty");
    assert!(matches!(err, GltfError::Empty { .. }), "{err}");

    let none: Option<&Animation> = None;
    let mut joints = fig.joints.clone();
    joints[5][0] = 40;
    let err = b
        .add_skinned_mesh(
            &SkinnedMesh {
                joints: &joints,
                ..skinned(&fig)
            },
            none,
        )
        .expect_err("joint 40");
    assert!(
        matches!(err, GltfError::BadSkin { vertex: 5, .. }) && err.to_string().contains("body"),
        "{err}"
    );
    let mut weights = fig.weights.clone();
    weights[2] = [-1.0, 0.0, 0.0, 0.0];
    let err = b
        .add_skinned_mesh(
            &SkinnedMesh {
                weights: &weights,
                ..skinned(&fig)
            },
            none,
        )
        .expect_err("negative");
    assert!(matches!(err, GltfError::BadSkin { vertex: 2, .. }), "{err}");
    weights[2] = [0.0; 4];
    let err = b
        .add_skinned_mesh(
            &SkinnedMesh {
                weights: &weights,
                ..skinned(&fig)
            },
            none,
        )
        .expect_err("zero sum");
    assert!(matches!(err, GltfError::BadSkin { vertex: 2, .. }), "{err}");
    let err = b
        .add_skinned_mesh(
            &SkinnedMesh {
                weights: &fig.weights[1..],
                ..skinned(&fig)
            },
            none,
        )
        .expect_err("short");
    assert!(
        matches!(
            err,
            GltfError::LengthMismatch {
                what: "weights",
                ..
            }
        ),
        "{err}"
    );
    let mut parents = PARENTS;
    parents[5] = 9; // a parent after its child
    let err = b
        .add_skinned_mesh(
            &SkinnedMesh {
                joint_parents: &parents,
                ..skinned(&fig)
            },
            none,
        )
        .expect_err("parent");
    assert!(
        matches!(
            err,
            GltfError::BadParent {
                joint: 5,
                parent: 9,
                ..
            }
        ),
        "{err}"
    );
    let err = b
        .add_skinned_mesh(
            &SkinnedMesh {
                rest_joint_positions: &fig.joints_pos[..21],
                ..skinned(&fig)
            },
            none,
        )
        .expect_err("21");
    assert!(matches!(err, GltfError::LengthMismatch { .. }), "{err}");

    let mut a = anim.clone();
    a.root_translations.pop();
    let err = b
        .add_skinned_mesh(&skinned(&fig), Some(&a))
        .expect_err("translations short");
    assert!(
        matches!(
            err,
            GltfError::LengthMismatch {
                what: "root_translations",
                ..
            }
        ) && err.to_string().contains("walk"),
        "{err}"
    );
    let short: Animation<Vec<Quat>> = Animation {
        name: "short".into(),
        fps: 40.0,
        rotations: vec![vec![Quat::IDENTITY; 21]],
        root_translations: vec![Vec3::ZERO],
    };
    let err = b
        .add_skinned_mesh(&skinned(&fig), Some(&short))
        .expect_err("21 rotations");
    assert!(
        matches!(
            err,
            GltfError::LengthMismatch {
                expected: 22,
                got: 21,
                ..
            }
        ),
        "{err}"
    );
    let mut a = anim.clone();
    a.fps = 0.0;
    assert!(matches!(
        b.add_skinned_mesh(&skinned(&fig), Some(&a)),
        Err(GltfError::Empty { .. })
    ));
    let mut a = anim.clone();
    a.rotations[3][2] = Quat::from_xyzw(f32::NAN, 0.0, 0.0, 1.0);
    assert!(matches!(
        b.add_skinned_mesh(&skinned(&fig), Some(&a)),
        Err(GltfError::NonFinite { index: 3, .. })
    ));
    // Nothing was added by the failed calls.
    let g = read_glb(&b.to_glb());
    assert_eq!(g.json["nodes"].as_array().map(Vec::len), Some(1));
    assert!(g.json.get("meshes").is_none() && g.bin.is_empty());
}

#[test]
fn write_reports_the_path_on_failure_and_writes_the_same_bytes() {
    let (rv, rf) = room();
    let mut b = GlbBuilder::new();
    b.add_static_mesh(&StaticMesh {
        name: "room",
        vertices: &rv,
        faces: &rf,
        color: [1, 2, 3],
    })
    .expect("ok");
    let dir = std::env::temp_dir().join(format!("dip_gltf_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("room.glb");
    b.write(&path).expect("written");
    assert_eq!(std::fs::read(&path).expect("read"), b.to_glb());
    let err = b
        .write(dir.join("missing_dir").join("x.glb"))
        .expect_err("no dir");
    assert!(err.to_string().contains("missing_dir"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Writes the sample file for an external validator: `DIP_GLB_OUT=/tmp/x.glb cargo test -p
/// dip-runtime --test render_gltf -- --ignored` then `gltf_validator /tmp/x.glb`.
#[test]
#[ignore = "writes a file for external validation"]
fn write_sample_glb_for_external_validator() {
    let (bytes, _, _) = build();
    let out = std::env::var("DIP_GLB_OUT").unwrap_or_else(|_| {
        std::env::temp_dir()
            .join("dip_sample.glb")
            .display()
            .to_string()
    });
    std::fs::write(&out, bytes).expect("written");
    eprintln!("wrote {out}");
}

#[test]
fn independent_gltf_reader_loads_and_validates_the_file() {
    let (bytes, fig, anim) = build();
    let g = gltf::Gltf::from_slice(&bytes).expect("gltf crate validates and loads the .glb");
    let blob = g.blob.clone().expect("BIN chunk");
    let get = |b: gltf::Buffer<'_>| match b.source() {
        gltf::buffer::Source::Bin => Some(blob.as_slice()),
        gltf::buffer::Source::Uri(_) => None,
    };
    let meshes: Vec<_> = g.meshes().collect();
    assert_eq!(meshes.len(), 2);
    let body = meshes
        .iter()
        .find(|m| m.name() == Some("body"))
        .expect("body");
    let prim = body.primitives().next().expect("primitive");
    let r = prim.reader(get);
    let pos: Vec<[f32; 3]> = r.read_positions().expect("positions").collect();
    assert_eq!(pos.len(), fig.vertices.len());
    assert_eq!(Vec3::from(pos[10]), fig.vertices[10]);
    let joints: Vec<[u16; 4]> = r.read_joints(0).expect("joints").into_u16().collect();
    assert_eq!(joints[9], [1, 0, 0, 0]);
    let weights: Vec<[f32; 4]> = r.read_weights(0).expect("weights").into_f32().collect();
    assert_eq!(weights[9], [0.75, 0.25, 0.0, 0.0]);
    assert_eq!(
        r.read_indices().expect("indices").into_u32().count(),
        fig.faces.len() * 3
    );
    let skin = g.skins().next().expect("skin");
    assert_eq!(skin.joints().count(), NUM_JOINTS);
    let ibm: Vec<[[f32; 4]; 4]> = skin
        .reader(get)
        .read_inverse_bind_matrices()
        .expect("IBM")
        .collect();
    assert_eq!(ibm[4][3][..3], (-fig.joints_pos[4]).to_array());
    let a = g.animations().next().expect("animation");
    assert_eq!(a.channels().count(), NUM_JOINTS + 1);
    for ch in a.channels() {
        let rd = ch.reader(get);
        assert_eq!(
            rd.read_inputs().expect("inputs").count(),
            anim.rotations.len()
        );
        match rd.read_outputs().expect("outputs") {
            gltf::animation::util::ReadOutputs::Rotations(q) => {
                assert_eq!(q.into_f32().count(), 80)
            }
            gltf::animation::util::ReadOutputs::Translations(t) => {
                assert_eq!(ch.target().node().name(), Some("pelvis"));
                assert_eq!(t.count(), 80);
            }
            _ => panic!("unexpected output kind"),
        }
    }
}

/// The official Khronos glTF-Validator (npm package `gltf-validator`, 2.0.0-dev.3.10) finds no
/// errors, warnings, infos or hints in our file. Needs Node.js and the package: run
/// `npm install --prefix DIR gltf-validator@2.0.0-dev.3.10`, then
/// `GLTF_VALIDATOR_DIR=DIR cargo test -p dip-runtime --test render_gltf -- --ignored khronos`.
#[test]
#[ignore = "needs node and the npm package gltf-validator (GLTF_VALIDATOR_DIR)"]
fn khronos_validator_reports_no_issues() {
    let dir =
        std::env::var("GLTF_VALIDATOR_DIR").expect("set GLTF_VALIDATOR_DIR to the npm prefix");
    let (bytes, _, _) = build();
    let path = std::env::temp_dir().join(format!("dip_khronos_{}.glb", std::process::id()));
    std::fs::write(&path, bytes).expect("written");
    let script = "const v = require('gltf-validator'); const fs = require('fs');\
        v.validateBytes(new Uint8Array(fs.readFileSync(process.argv[1])))\
        .then(r => { console.log(JSON.stringify(r.issues)); })\
        .catch(e => { console.error(e); process.exit(2); });";
    let out = std::process::Command::new("node")
        .arg("-e")
        .arg(script)
        .arg(&path)
        .env("NODE_PATH", std::path::Path::new(&dir).join("node_modules"))
        .output()
        .expect("node runs");
    std::fs::remove_file(&path).ok();
    assert!(
        out.status.success(),
        "validator failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let issues: Value = serde_json::from_slice(&out.stdout).expect("validator JSON");
    eprintln!("khronos validator: {issues}");
    for k in ["numErrors", "numWarnings", "numInfos", "numHints"] {
        assert_eq!(issues[k], 0, "{k}: {issues}");
    }
}

#[test]
fn root_rotations_map_world_up_to_gltf_y_and_front_as_documented() {
    let close = |a: Vec3, b: Vec3| (a - b).length() < 1e-6;
    assert!(close(ZUP_TO_YUP * Vec3::Z, Vec3::Y) && close(ZUP_TO_YUP * Vec3::Y, Vec3::NEG_Z));
    assert!(close(ZUP_TO_YUP * Vec3::X, Vec3::X));
    let q = ZUP_TO_YUP_FRONT_PLUS_Z;
    assert!((q.length() - 1.0).abs() < 1e-6);
    assert!(
        close(q * Vec3::Z, Vec3::Y)
            && close(q * Vec3::Y, Vec3::Z)
            && close(q * Vec3::X, Vec3::NEG_X)
    );
    let expected = Quat::from_rotation_y(std::f32::consts::PI) * ZUP_TO_YUP;
    assert!(q.dot(expected).abs() > 1.0 - 1e-6);
    let b = GlbBuilder::new().with_root_rotation(q);
    let rot: Vec<f32> =
        serde_json::from_value(b.json()["nodes"][0]["rotation"].clone()).expect("rotation");
    assert!(Quat::from_slice(&rot).dot(q).abs() > 1.0 - 1e-6);
}
