//! BVH Euler channels to rotations, and BVH world-space forward kinematics.
//!
//! Convention (the BVH one, as in Biovision's spec, Blender's importer and most readers):
//! a joint's rotation channels are applied in the order they are listed, each about the
//! axis of the frame produced by the previous ones (intrinsic), so for channels
//! `Zrotation Yrotation Xrotation` the local rotation is `R = Rz * Ry * Rx` (column vectors,
//! `v_parent = R * v_local + t`). Angles are degrees. CMU files list `Zrotation Yrotation
//! Xrotation` for every joint. The test `listed_order_keeps_walking_feet_still_reversed_does_not`
//! (tests/mocap_bvh.rs) checks this on real data: the listed order gives
//! still feet in stance, the reversed order does not.
//!
//! Euler angles are converted per frame; they are never interpolated (CMU angles are not
//! unwrapped and jump by 360 degrees at times). Interpolate the quaternions instead.

use glam::{Mat3, Quat, Vec3};

use super::bvh::{Bvh, Channel, Joint};

/// Metres per CMU BVH unit (the CMU FAQ: (1 / 0.45) * 2.54 / 100 = 0.056444).
pub const CMU_METRES_PER_UNIT: f32 = 0.056444;

/// The rotation of one channel by `degrees`; `None` for a position channel.
pub fn channel_rotation(channel: Channel, degrees: f32) -> Option<Quat> {
    channel
        .is_rotation()
        .then(|| Quat::from_axis_angle(channel.axis(), degrees.to_radians()))
}

/// The rotation matrix of one channel by `degrees`; `None` for a position channel.
pub fn channel_matrix(channel: Channel, degrees: f32) -> Option<Mat3> {
    let a = degrees.to_radians();
    match channel {
        Channel::Xrotation => Some(Mat3::from_rotation_x(a)),
        Channel::Yrotation => Some(Mat3::from_rotation_y(a)),
        Channel::Zrotation => Some(Mat3::from_rotation_z(a)),
        _ => None,
    }
}

/// Local rotation of a joint from its channels and their values: the product of the
/// rotation channels in listed order, `R_first * R_second * R_third` (position channels are
/// skipped). Extra values or channels beyond the shorter of the two slices are ignored.
pub fn euler_to_quat(channels: &[Channel], values: &[f32]) -> Quat {
    let mut q = Quat::IDENTITY;
    for (&c, &v) in channels.iter().zip(values) {
        if let Some(r) = channel_rotation(c, v) {
            q *= r;
        }
    }
    q.normalize()
}

/// As [`euler_to_quat`], as a matrix product of the per-axis matrices.
pub fn euler_to_mat3(channels: &[Channel], values: &[f32]) -> Mat3 {
    let mut m = Mat3::IDENTITY;
    for (&c, &v) in channels.iter().zip(values) {
        if let Some(r) = channel_matrix(c, v) {
            m *= r;
        }
    }
    m
}

/// Local translation of a joint: its OFFSET plus its position channels (if any).
pub fn joint_translation(joint: &Joint, values: &[f32]) -> Vec3 {
    let mut t = joint.offset;
    for (&c, &v) in joint.channels.iter().zip(values) {
        match c {
            Channel::Xposition => t.x += v,
            Channel::Yposition => t.y += v,
            Channel::Zposition => t.z += v,
            _ => {}
        }
    }
    t
}

/// The values of `joint`'s channels within one frame (empty if the frame is too short).
fn joint_values<'a>(joint: &Joint, frame: &'a [f32]) -> &'a [f32] {
    joint
        .first_channel
        .checked_add(joint.channels.len())
        .and_then(|end| frame.get(joint.first_channel..end))
        .unwrap_or(&[])
}

/// Local rotations of every joint for one frame; `None` if `frame` is out of range.
pub fn frame_local_rotations(bvh: &Bvh, frame: usize) -> Option<Vec<Quat>> {
    let values = bvh.frame(frame)?;
    Some(
        bvh.joints()
            .iter()
            .map(|j| euler_to_quat(&j.channels, joint_values(j, values)))
            .collect(),
    )
}

/// Local rotations of every joint for every frame, frame-major (`n_frames x n_joints`).
pub fn clip_local_rotations(bvh: &Bvh) -> Vec<Quat> {
    let mut out = Vec::with_capacity(bvh.n_frames() * bvh.joints().len());
    for f in 0..bvh.n_frames() {
        if let Some(values) = bvh.frame(f) {
            out.extend(
                bvh.joints()
                    .iter()
                    .map(|j| euler_to_quat(&j.channels, joint_values(j, values))),
            );
        }
    }
    out
}

/// World rotation and position of every joint for one frame, in file units and axes
/// (CMU: y up, scale by [`CMU_METRES_PER_UNIT`]); `None` if `frame` is out of range.
pub fn bvh_world_transforms(bvh: &Bvh, frame: usize) -> Option<Vec<(Quat, Vec3)>> {
    let values = bvh.frame(frame)?;
    let mut world: Vec<(Quat, Vec3)> = Vec::with_capacity(bvh.joints().len());
    for j in bvh.joints() {
        let v = joint_values(j, values);
        let r = euler_to_quat(&j.channels, v);
        let t = joint_translation(j, v);
        // Parents precede children (parser invariant); a root has no parent.
        let (pr, pt) = j
            .parent
            .and_then(|p| world.get(p).copied())
            .unwrap_or((Quat::IDENTITY, Vec3::ZERO));
        world.push(((pr * r).normalize(), pt + pr * t));
    }
    Some(world)
}

/// World positions of every joint for one frame (see [`bvh_world_transforms`]).
pub fn bvh_world_joints(bvh: &Bvh, frame: usize) -> Option<Vec<Vec3>> {
    Some(
        bvh_world_transforms(bvh, frame)?
            .into_iter()
            .map(|(_, p)| p)
            .collect(),
    )
}

/// World positions of every joint's End Site for one frame (`None` entries for joints
/// without one); `None` if `frame` is out of range.
pub fn bvh_world_end_sites(bvh: &Bvh, frame: usize) -> Option<Vec<Option<Vec3>>> {
    let world = bvh_world_transforms(bvh, frame)?;
    Some(
        bvh.joints()
            .iter()
            .zip(&world)
            .map(|(j, &(r, p))| j.end_site.map(|e| p + r * e))
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use Channel::*;

    fn close_m(a: Mat3, b: Mat3, tol: f32) -> bool {
        a.to_cols_array()
            .iter()
            .zip(b.to_cols_array())
            .all(|(x, y)| (x - y).abs() <= tol)
    }

    #[test]
    fn single_axis_rotations_match_right_handed_hand_values() {
        // +90 degrees about z takes x to y; about x takes y to z; about y takes z to x.
        let q = euler_to_quat(&[Zrotation], &[90.0]);
        assert!((q * Vec3::X - Vec3::Y).length() < 1e-6);
        let q = euler_to_quat(&[Xrotation], &[90.0]);
        assert!((q * Vec3::Y - Vec3::Z).length() < 1e-6);
        let q = euler_to_quat(&[Yrotation], &[90.0]);
        assert!((q * Vec3::Z - Vec3::X).length() < 1e-6);
    }

    #[test]
    fn listed_order_is_r_first_times_r_second() {
        // Z 90 then X 90, listed order: R = Rz(90) * Rx(90). Hand-computed columns:
        // Rz(90) = [[0,-1,0],[1,0,0],[0,0,1]], Rx(90) = [[1,0,0],[0,0,-1],[0,1,0]],
        // product rows: [0,0,1],[1,0,0],[0,1,0].
        let expected = Mat3::from_cols(
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(1.0, 0.0, 0.0),
        );
        let m = euler_to_mat3(&[Zrotation, Xrotation], &[90.0, 90.0]);
        assert!(close_m(m, expected, 1e-6), "{m:?}");
        let q = euler_to_quat(&[Zrotation, Xrotation], &[90.0, 90.0]);
        assert!(close_m(Mat3::from_quat(q), expected, 1e-6));
        // The reverse listing is a different rotation: Rx(90) * Rz(90).
        let rev = euler_to_mat3(&[Xrotation, Zrotation], &[90.0, 90.0]);
        assert!(!close_m(rev, expected, 1e-3));
    }

    #[test]
    fn three_axis_orders_match_glam_intrinsic_euler() {
        use glam::EulerRot;
        let (a, b, c) = (37.0f32, -121.0f32, 64.5f32);
        let cases = [
            ([Zrotation, Yrotation, Xrotation], EulerRot::ZYX),
            ([Zrotation, Xrotation, Yrotation], EulerRot::ZXY),
            ([Xrotation, Yrotation, Zrotation], EulerRot::XYZ),
            ([Xrotation, Zrotation, Yrotation], EulerRot::XZY),
            ([Yrotation, Xrotation, Zrotation], EulerRot::YXZ),
            ([Yrotation, Zrotation, Xrotation], EulerRot::YZX),
        ];
        for (chs, order) in cases {
            let ours = euler_to_quat(&chs, &[a, b, c]);
            let glam_q = Quat::from_euler(order, a.to_radians(), b.to_radians(), c.to_radians());
            assert!(ours.dot(glam_q).abs() > 1.0 - 1e-6, "{order:?}");
            let m = euler_to_mat3(&chs, &[a, b, c]);
            assert!(close_m(m, Mat3::from_quat(ours), 1e-5), "{order:?}");
        }
    }

    #[test]
    fn position_channels_translate_and_do_not_rotate() {
        let j = Joint {
            name: "r".into(),
            parent: None,
            offset: Vec3::new(1.0, 2.0, 3.0),
            channels: vec![Zrotation, Xposition, Yposition, Zposition],
            first_channel: 0,
            end_site: None,
        };
        let v = [30.0, 10.0, 20.0, 30.0];
        assert_eq!(joint_translation(&j, &v), Vec3::new(11.0, 22.0, 33.0));
        let q = euler_to_quat(&j.channels, &v);
        assert!(q.dot(Quat::from_rotation_z(30f32.to_radians())).abs() > 1.0 - 1e-6);
    }

    #[test]
    fn world_fk_chains_parent_rotation_into_child_offset() {
        let s = "HIERARCHY
ROOT A
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT B
  {
    OFFSET 1 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 1 0 0
    }
  }
}
MOTION
Frames: 1
Frame Time: 0.01
5 0 0 90 0 0 0 0 90
";
        let b = Bvh::from_bytes(s.as_bytes()).expect("parses");
        let p = bvh_world_joints(&b, 0).expect("frame 0");
        // Root at (5,0,0) turned 90 about z: B's offset x -> +y.
        assert!((p[0] - Vec3::new(5.0, 0.0, 0.0)).length() < 1e-5);
        assert!((p[1] - Vec3::new(5.0, 1.0, 0.0)).length() < 1e-5);
        // B's own Y rotation of 90 takes its x to -z locally; the parent's z turn keeps -z.
        let e = bvh_world_end_sites(&b, 0).expect("frame 0");
        let tip = e[1].expect("B has an end site");
        assert!((tip - Vec3::new(5.0, 1.0, -1.0)).length() < 1e-5, "{tip}");
        assert!(bvh_world_joints(&b, 1).is_none());
    }
}
