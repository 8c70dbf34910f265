//! Body previews: the rest pose and a posed frame rendered front and side, and a glTF of the
//! skinned body moving between them. The main job until the full demo lands (issue 7).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use dip::body::fk::{FkState, ForwardKinematics, POSE_DIM, PointSet};
use dip::body::skeleton::{JOINT_NAMES, PARENTS, joint};
use dip::body::{BodyModel, NUM_JOINTS};
use dip::motion::interp::interpolate_frames;
use dip::motion::rotation::aa_to_quat;
use glam::{Quat, Vec3};

use crate::gltf::{Animation, GlbBuilder, SkinnedMesh, ZUP_TO_YUP_FRONT_PLUS_Z};
use crate::render::{MeshRef, RenderOptions, SkeletonRef, front_side_views};

/// Skin colour of the preview body.
const BODY_COLOR: [u8; 3] = [214, 170, 140];

/// A hand-set mid-stride pose (not model output): the left leg forward, the right leg back
/// with its knee bent, arms swinging against the legs, a slight forward lean. Local
/// axis-angle rotations in the rest frame (x: the body's right, so +x flexes a hip forward).
pub fn stride_pose() -> [f32; POSE_DIM] {
    let mut p = [0.0f32; POSE_DIM];
    let mut set = |j: usize, aa: Vec3| p[3 * j..3 * j + 3].copy_from_slice(&aa.to_array());
    set(joint::LEFT_HIP, Vec3::new(0.45, 0.0, 0.0));
    set(joint::LEFT_KNEE, Vec3::new(-0.25, 0.0, 0.0));
    set(joint::RIGHT_HIP, Vec3::new(-0.3, 0.0, 0.0));
    set(joint::RIGHT_KNEE, Vec3::new(-0.6, 0.0, 0.0));
    set(joint::RIGHT_ANKLE, Vec3::new(0.25, 0.0, 0.0));
    set(joint::SPINE1, Vec3::new(0.08, 0.0, 0.0));
    set(joint::LEFT_SHOULDER, Vec3::new(-0.35, 0.0, 0.0));
    set(joint::RIGHT_SHOULDER, Vec3::new(0.35, 0.0, 0.0));
    set(joint::LEFT_ELBOW, Vec3::new(0.2, 0.0, 0.0));
    set(joint::RIGHT_ELBOW, Vec3::new(0.5, 0.0, 0.0));
    set(joint::HEAD, Vec3::new(-0.05, 0.0, 0.0));
    p
}

/// Posed body: mesh vertices and joints of one 69-D frame.
pub fn pose_body(
    body: &BodyModel,
    fk: &ForwardKinematics,
    frame: &[f32],
) -> (Vec<Vec3>, Vec<Vec3>) {
    let mut st = FkState::with_capacity(1);
    fk.forward(frame, &mut st);
    let mesh = PointSet::from_vertices(body, 0..body.vertices.len() as u32);
    let mut verts = vec![Vec3::ZERO; mesh.len()];
    fk.skin_frame(&st, 0, &mesh, &mut verts);
    (verts, st.joints().to_vec())
}

/// What [`body_preview`] wrote.
#[derive(Debug)]
pub struct PreviewOutput {
    /// The PNG files.
    pub pngs: Vec<PathBuf>,
    /// The glTF file.
    pub glb: PathBuf,
}

/// Renders `body_rest.png` and `body_posed.png` (front and side, with the skeleton) and
/// `body.glb` (the skinned body animating rest -> stride -> rest over 2 s) into `out`.
///
/// # Errors
/// If the directory or a file cannot be written.
pub fn body_preview(out: &Path) -> Result<PreviewOutput> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let body = BodyModel::embedded();
    let fk = ForwardKinematics::new(body);
    let rest = [0.0f32; POSE_DIM];
    let stride = stride_pose();
    let mut pngs = Vec::new();
    for (name, frame) in [("body_rest.png", &rest), ("body_posed.png", &stride)] {
        let (verts, joints) = pose_body(body, &fk, frame);
        let mesh = MeshRef {
            vertices: &verts,
            faces: &body.faces,
            color: BODY_COLOR,
        };
        let skel = SkeletonRef {
            joints: &joints,
            parents: &PARENTS,
        };
        let img = front_side_views(&[mesh], Some(skel), 360, 520, RenderOptions::default())?;
        let path = out.join(name);
        img.save_png(&path)?;
        pngs.push(path);
    }
    let glb = out.join("body.glb");
    write_body_glb(body, &[rest, stride], &glb)?;
    Ok(PreviewOutput { pngs, glb })
}

/// Writes the skinned body with an animation through `keys` (1 s apart, 40 fps, slerped,
/// looping back to the first key).
///
/// # Errors
/// If the glTF is invalid or cannot be written.
pub fn write_body_glb(body: &BodyModel, keys: &[[f32; POSE_DIM]], path: &Path) -> Result<()> {
    let fps = 40.0f32;
    let mut rotations = Vec::new();
    let mut root = Vec::new();
    let mut frame = [0.0f32; POSE_DIM];
    for k in 0..keys.len() {
        let (a, b) = (&keys[k], &keys[(k + 1) % keys.len()]);
        for i in 0..fps as usize {
            interpolate_frames(a, b, i as f32 / fps, &mut frame);
            let q: Vec<Quat> = (0..NUM_JOINTS)
                .map(|j| aa_to_quat(Vec3::new(frame[3 * j], frame[3 * j + 1], frame[3 * j + 2])))
                .collect();
            rotations.push(q);
            root.push(body.rest_joints[0] + Vec3::new(frame[66], frame[67], frame[68]));
        }
    }
    let anim = Animation {
        name: "preview".into(),
        fps,
        rotations,
        root_translations: root,
    };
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
    // Face glTF viewers' default camera (+z front) rather than showing the back.
    let mut b = GlbBuilder::new().with_root_rotation(ZUP_TO_YUP_FRONT_PLUS_Z);
    b.add_skinned_mesh(&mesh, Some(&anim))?;
    b.write(path)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
