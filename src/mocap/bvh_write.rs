//! BVH export of dip motion (69-D poses) on the body's 22-joint skeleton.
//!
//! The file is what BVH tools expect: Y up, centimetres, one `ROOT` (the pelvis) with six
//! channels `Xposition Yposition Zposition Zrotation Xrotation Yrotation` and three rotation
//! channels `Zrotation Xrotation Yrotation` per joint (intrinsic, listed order, as
//! [`super::euler`] reads them), an `End Site` on every leaf (head, wrists, toes: 40% of the
//! leaf's own bone, along it). The root `OFFSET` is zero and its position channels hold the
//! whole pelvis position, so readers that add the offset and readers that ignore it agree.
//!
//! dip is Z up, +Y forward, metres. The change of frame is `C`: `(x, y, z) -> (x, z, -y)` (a
//! proper rotation, -90 degrees about X); positions and bone offsets map by `C`, every
//! rotation (root and local) by `C R C^T`, which keeps the forward kinematics the same:
//! `fk_bvh(C-converted) = C * fk_dip`. Tested by reading the file back with [`super::bvh`]
//! and comparing its world joints with [`crate::body::fk`].

use std::io::{self, Write};

use glam::{EulerRot, Mat3, Quat, Vec3};

use crate::body::BodyModel;
use crate::body::fk::{POSE_DIM, TRANS_OFFSET, rodrigues};
use crate::body::skeleton::{JOINT_NAMES, NUM_JOINTS, PARENTS};

/// Centimetres per metre in the written file.
pub const BVH_UNITS_PER_METRE: f32 = 100.0;

/// dip (Z up) to BVH (Y up) coordinates.
#[inline]
pub fn to_y_up(v: Vec3) -> Vec3 {
    Vec3::new(v.x, v.z, -v.y)
}

/// BVH (Y up) to dip (Z up) coordinates (inverse of [`to_y_up`]).
#[inline]
pub fn from_y_up(v: Vec3) -> Vec3 {
    Vec3::new(v.x, -v.z, v.y)
}

fn c_mat() -> Mat3 {
    Mat3::from_cols(to_y_up(Vec3::X), to_y_up(Vec3::Y), to_y_up(Vec3::Z))
}

/// Why motion cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum BvhWriteError {
    /// `poses` is empty or not a whole number of 69-D frames.
    #[error("BVH export: {0} pose values is not a positive multiple of 69")]
    Length(usize),
    /// A pose value is NaN or infinite.
    #[error("BVH export: frame {frame} has a non-finite value")]
    NonFinite {
        /// The frame.
        frame: usize,
    },
    /// The frame rate is not a positive finite number.
    #[error("BVH export: frame rate {0} is not positive and finite")]
    Fps(f32),
    /// Writing failed.
    #[error("BVH export: {0}")]
    Io(#[from] io::Error),
}

/// ZXY Euler angles in degrees (intrinsic, `R = Rz Rx Ry`) of a rotation matrix.
fn zxy_degrees(m: Mat3) -> [f32; 3] {
    let q = Quat::from_mat3(&m).normalize();
    let (z, x, y) = q.to_euler(EulerRot::ZXY);
    [z.to_degrees(), x.to_degrees(), y.to_degrees()]
}

/// Writes `poses` (`frames * 69`, dip's world frame) at `fps` as a BVH file on `body`'s
/// skeleton.
///
/// # Errors
/// [`BvhWriteError`] for a bad length, a non-finite value or frame rate, or an I/O failure.
pub fn write_bvh<W: Write>(
    body: &BodyModel,
    poses: &[f32],
    fps: f32,
    out: &mut W,
) -> Result<(), BvhWriteError> {
    if poses.is_empty() || poses.len() % POSE_DIM != 0 {
        return Err(BvhWriteError::Length(poses.len()));
    }
    if !(fps.is_finite() && fps > 0.0) {
        return Err(BvhWriteError::Fps(fps));
    }
    let frames = poses.len() / POSE_DIM;
    if let Some(f) = (0..frames).find(|f| {
        poses[f * POSE_DIM..(f + 1) * POSE_DIM]
            .iter()
            .any(|v| !v.is_finite())
    }) {
        return Err(BvhWriteError::NonFinite { frame: f });
    }
    let rest = body.rest_joints;
    let s = BVH_UNITS_PER_METRE;
    let offset = |j: usize| -> Vec3 {
        let p = PARENTS[j];
        if p < 0 {
            Vec3::ZERO
        } else {
            to_y_up(rest[j] - rest[p as usize]) * s
        }
    };
    let children = |j: usize| (0..NUM_JOINTS).filter(move |&c| PARENTS[c] == j as i8);
    let mut text = String::with_capacity(4096 + frames * NUM_JOINTS * 30);
    text.push_str("HIERARCHY\n");
    // Depth-first in skeleton order (parents precede children; siblings in index order).
    fn emit(
        j: usize,
        depth: usize,
        text: &mut String,
        offset: &dyn Fn(usize) -> Vec3,
        children: &dyn Fn(usize) -> Vec<usize>,
        order: &mut Vec<usize>,
    ) {
        use std::fmt::Write as _;
        let ind = "  ".repeat(depth);
        order.push(j);
        let o = offset(j);
        if depth == 0 {
            let _ = writeln!(text, "ROOT {}", JOINT_NAMES[j]);
        } else {
            let _ = writeln!(text, "{ind}JOINT {}", JOINT_NAMES[j]);
        }
        let _ = writeln!(text, "{ind}{{");
        let _ = writeln!(text, "{ind}  OFFSET {:.6} {:.6} {:.6}", o.x, o.y, o.z);
        if depth == 0 {
            let _ = writeln!(
                text,
                "{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
            );
        } else {
            let _ = writeln!(text, "{ind}  CHANNELS 3 Zrotation Xrotation Yrotation");
        }
        let kids = children(j);
        if kids.is_empty() {
            let e = offset(j) * 0.4;
            let _ = writeln!(text, "{ind}  End Site");
            let _ = writeln!(text, "{ind}  {{");
            let _ = writeln!(text, "{ind}    OFFSET {:.6} {:.6} {:.6}", e.x, e.y, e.z);
            let _ = writeln!(text, "{ind}  }}");
        }
        for c in kids {
            emit(c, depth + 1, text, offset, children, order);
        }
        let _ = writeln!(text, "{ind}}}");
    }
    let mut order = Vec::with_capacity(NUM_JOINTS);
    emit(
        0,
        0,
        &mut text,
        &offset,
        &|j| children(j).collect(),
        &mut order,
    );
    {
        use std::fmt::Write as _;
        let _ = writeln!(text, "MOTION");
        let _ = writeln!(text, "Frames: {frames}");
        let _ = writeln!(text, "Frame Time: {:.8}", 1.0 / fps);
    }
    out.write_all(text.as_bytes())?;
    let c = c_mat();
    let ct = c.transpose();
    let mut line = String::with_capacity(NUM_JOINTS * 3 * 12 + 64);
    for f in 0..frames {
        use std::fmt::Write as _;
        line.clear();
        let pose = &poses[f * POSE_DIM..(f + 1) * POSE_DIM];
        let t = Vec3::new(
            pose[TRANS_OFFSET],
            pose[TRANS_OFFSET + 1],
            pose[TRANS_OFFSET + 2],
        );
        let root = to_y_up(rest[0] + t) * s;
        let _ = write!(line, "{:.5} {:.5} {:.5}", root.x, root.y, root.z);
        for &j in &order {
            let a = Vec3::new(pose[3 * j], pose[3 * j + 1], pose[3 * j + 2]);
            let r = c * rodrigues(a) * ct;
            let [z, x, y] = zxy_degrees(r);
            let _ = write!(line, " {z:.5} {x:.5} {y:.5}");
        }
        line.push('\n');
        out.write_all(line.as_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::fk::{FkState, ForwardKinematics};
    use crate::mocap::bvh::Bvh;
    use crate::mocap::euler::bvh_world_joints;

    fn clip(frames: usize) -> Vec<f32> {
        (0..frames * POSE_DIM)
            .map(|i| {
                let (f, d) = ((i / POSE_DIM) as f32, (i % POSE_DIM) as f32);
                if (i % POSE_DIM) >= TRANS_OFFSET {
                    0.3 * (0.1 * f + d).sin()
                } else {
                    0.9 * (0.07 * f + 1.3 * d).sin()
                }
            })
            .collect()
    }

    #[test]
    fn written_bvh_reads_back_with_the_same_world_joints_as_dip_fk() {
        let body = BodyModel::embedded();
        let poses = clip(12);
        let mut buf = Vec::new();
        write_bvh(body, &poses, 40.0, &mut buf).expect("writes");
        let bvh = Bvh::from_bytes(&buf).expect("our reader parses it");
        assert_eq!(bvh.n_frames(), 12);
        assert!((bvh.frame_time() - 0.025).abs() < 1e-6);
        assert_eq!(bvh.joints().len(), NUM_JOINTS);
        for (j, name) in JOINT_NAMES.iter().enumerate() {
            assert!(bvh.joint_index(name).is_some(), "{name} missing");
            let _ = j;
        }
        let fk = ForwardKinematics::new(body);
        let mut st = FkState::with_capacity(12);
        fk.forward(&poses, &mut st);
        let mut worst = 0.0f32;
        for f in 0..12 {
            let w = bvh_world_joints(&bvh, f).expect("frame");
            for (j, name) in JOINT_NAMES.iter().enumerate() {
                let bj = bvh.joint_index(name).expect("joint");
                let p = from_y_up(w[bj]) / BVH_UNITS_PER_METRE;
                worst = worst.max((p - st.joints()[f * NUM_JOINTS + j]).length());
            }
        }
        assert!(worst < 1e-4, "worst joint error {worst} m");
    }

    #[test]
    fn bad_motion_is_rejected_with_a_reason() {
        let body = BodyModel::embedded();
        let mut sink = Vec::new();
        assert!(matches!(
            write_bvh(body, &[0.0; 70], 40.0, &mut sink),
            Err(BvhWriteError::Length(70))
        ));
        assert!(matches!(
            write_bvh(body, &[], 40.0, &mut sink),
            Err(BvhWriteError::Length(0))
        ));
        let mut p = clip(3);
        p[POSE_DIM + 5] = f32::NAN;
        assert!(matches!(
            write_bvh(body, &p, 40.0, &mut sink),
            Err(BvhWriteError::NonFinite { frame: 1 })
        ));
        assert!(matches!(
            write_bvh(body, &clip(1), 0.0, &mut sink),
            Err(BvhWriteError::Fps(_))
        ));
    }

    #[test]
    fn axes_map_z_up_to_y_up_and_back() {
        for v in [Vec3::X, Vec3::Y, Vec3::Z, Vec3::new(0.3, -1.2, 2.0)] {
            assert!((from_y_up(to_y_up(v)) - v).length() < 1e-7);
        }
        assert_eq!(to_y_up(Vec3::Z), Vec3::Y);
        assert!((c_mat().determinant() - 1.0).abs() < 1e-6);
    }
}
