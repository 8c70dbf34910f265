//! The canonical frame of a clip (DIP appendix): pelvis at the origin, body facing +y.
//!
//! A [`RigidZ`] maps world points `y` to `y' = Rz(yaw) (y + t)`: first translate by `t`,
//! then turn about the world z axis. For the canonical frame, `t = -J_pelvis` of the first
//! frame and `yaw` turns the horizontal part of the hip axis `J_rhip - J_lhip` onto +x, so the
//! body (right side towards +x, see [`crate::body::model`]) faces +y.
//!
//! # Poses
//! A 69-D frame places every body point as `y = R_root u + rest_pelvis + trans`, with `u` the
//! point relative to the pelvis in the root's local frame (the root rotation acts about the
//! pelvis, `pelvis_world = rest_pelvis + trans`). Then
//! `y' = Rz (R_root u + rest_pelvis + trans + t) = (Rz R_root) u + rest_pelvis + trans'` with
//!
//! - `R_root' = Rz R_root`,
//! - `trans' = Rz (rest_pelvis + trans + t) - rest_pelvis`.
//!
//! The 21 body-joint rotations are relative to their parents and do not change.

use glam::{Mat3, Quat, Vec3};

use super::MotionError;
use super::pose::{self, POSE_DIM};
use super::rotation::{aa_to_quat, quat_to_aa};
use crate::body::skeleton::{NUM_JOINTS, joint};

/// Smallest horizontal hip-axis length (metres) that defines a yaw.
pub const MIN_HIP_AXIS: f32 = 1e-3;

/// A rigid motion made of a translation then a turn about world z: `y' = Rz(yaw) (y + t)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidZ {
    /// Turn about +z (radians, counter-clockwise seen from above), applied second.
    pub yaw: f32,
    /// Translation (metres), applied first.
    pub t: Vec3,
}

impl Default for RigidZ {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl RigidZ {
    /// The identity motion.
    pub const IDENTITY: Self = Self {
        yaw: 0.0,
        t: Vec3::ZERO,
    };

    /// The canonical frame from the first frame's pelvis and hip joints (world positions).
    ///
    /// # Errors
    /// [`MotionError::DegenerateHipAxis`] when the hip axis is within [`MIN_HIP_AXIS`] of
    /// vertical (or not finite), [`MotionError::NonFiniteJoints`] when the pelvis is not finite.
    pub fn from_hips(pelvis: Vec3, left_hip: Vec3, right_hip: Vec3) -> Result<Self, MotionError> {
        if !pelvis.is_finite() {
            return Err(MotionError::NonFiniteJoints);
        }
        let axis = right_hip - left_hip;
        let horizontal = axis.truncate().length();
        if !axis.is_finite() || horizontal < MIN_HIP_AXIS {
            return Err(MotionError::DegenerateHipAxis {
                axis: axis.to_array(),
                horizontal,
                min: MIN_HIP_AXIS,
            });
        }
        Ok(Self {
            yaw: -axis.y.atan2(axis.x),
            t: -pelvis,
        })
    }

    /// The canonical frame from one frame's 22 joint positions (skeleton order).
    ///
    /// # Errors
    /// As [`RigidZ::from_hips`].
    ///
    /// # Panics
    /// If `joints.len() != NUM_JOINTS`.
    pub fn from_joints(joints: &[Vec3]) -> Result<Self, MotionError> {
        assert!(
            joints.len() == NUM_JOINTS,
            "expected {NUM_JOINTS} joints, got {}",
            joints.len()
        );
        Self::from_hips(
            joints[joint::PELVIS],
            joints[joint::LEFT_HIP],
            joints[joint::RIGHT_HIP],
        )
    }

    /// The turn as a matrix.
    #[inline]
    pub fn rotation(&self) -> Mat3 {
        Mat3::from_rotation_z(self.yaw)
    }

    /// The turn as a quaternion.
    #[inline]
    pub fn quat(&self) -> Quat {
        Quat::from_rotation_z(self.yaw)
    }

    /// The inverse motion: `y = Rz(-yaw) (y' - Rz(yaw) t)`.
    #[inline]
    pub fn inverse(&self) -> Self {
        Self {
            yaw: -self.yaw,
            t: -(self.rotation() * self.t),
        }
    }

    /// The motion `other` after `self`: `y'' = other(self(y))`.
    #[inline]
    pub fn then(&self, other: &Self) -> Self {
        Self {
            yaw: self.yaw + other.yaw,
            t: self.t + self.rotation().transpose() * other.t,
        }
    }

    /// Applies the motion to one point.
    #[inline]
    pub fn apply_point(&self, p: Vec3) -> Vec3 {
        self.rotation() * (p + self.t)
    }

    /// Applies the motion in place to points.
    pub fn apply_vec3s(&self, points: &mut [Vec3]) {
        let r = self.rotation();
        for p in points {
            *p = r * (*p + self.t);
        }
    }

    /// Applies the motion in place to flat `x y z` points (any count, e.g. S x 67 x 3 markers).
    ///
    /// # Panics
    /// If `xyz.len()` is not a multiple of 3.
    pub fn apply_points(&self, xyz: &mut [f32]) {
        assert!(
            xyz.len() % 3 == 0,
            "{} floats are not whole points",
            xyz.len()
        );
        let r = self.rotation();
        for c in xyz.chunks_exact_mut(3) {
            let p = r * (Vec3::from_slice(c) + self.t);
            c.copy_from_slice(&p.to_array());
        }
    }

    /// Applies the motion in place to a joint array of S x 22 x 3 floats.
    ///
    /// # Panics
    /// If `joints.len()` is not a multiple of `3 * NUM_JOINTS`.
    pub fn apply_joints(&self, joints: &mut [f32]) {
        assert!(
            joints.len() % (3 * NUM_JOINTS) == 0,
            "{} floats are not whole {NUM_JOINTS}-joint frames",
            joints.len()
        );
        self.apply_points(joints);
    }

    /// Applies the motion in place to one 69-D frame whose body has its pelvis at `rest_pelvis`.
    ///
    /// The root orientation is written back as a principal axis-angle (angle <= pi).
    ///
    /// # Panics
    /// If `frame.len() != POSE_DIM`.
    pub fn apply_frame(&self, frame: &mut [f32], rest_pelvis: Vec3) {
        let root = self.quat() * aa_to_quat(pose::root_orient(frame));
        pose::set_root_orient(frame, quat_to_aa(root));
        let tr = self.rotation() * (rest_pelvis + pose::trans(frame) + self.t) - rest_pelvis;
        pose::set_trans(frame, tr);
    }

    /// Applies the motion in place to every frame of a clip (S x 69 floats).
    ///
    /// # Panics
    /// If `clip.len()` is not a multiple of `POSE_DIM`.
    pub fn apply_clip(&self, clip: &mut [f32], rest_pelvis: Vec3) {
        assert!(
            clip.len() % POSE_DIM == 0,
            "clip of {} floats is not whole frames",
            clip.len()
        );
        for f in clip.chunks_exact_mut(POSE_DIM) {
            self.apply_frame(f, rest_pelvis);
        }
    }
}

/// Moves a clip into the canonical frame of its first frame; returns the motion applied.
///
/// `first_joints` are the 22 world joint positions of the clip's first frame (from forward
/// kinematics); undo with `transform.inverse().apply_clip(..)`.
///
/// # Errors
/// As [`RigidZ::from_hips`]; the clip is untouched on error.
///
/// # Panics
/// If `first_joints.len() != NUM_JOINTS` or `clip.len()` is not a multiple of `POSE_DIM`.
pub fn canonicalize_clip(
    clip: &mut [f32],
    first_joints: &[Vec3],
    rest_pelvis: Vec3,
) -> Result<RigidZ, MotionError> {
    let tf = RigidZ::from_joints(first_joints)?;
    tf.apply_clip(clip, rest_pelvis);
    Ok(tf)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::rotation::aa_to_mat;
    use crate::motion::test_util::Rng;
    use core::f32::consts::PI;

    const REST_PELVIS: Vec3 = Vec3::new(0.0, 0.01, 0.95);
    /// Synthetic rest hips relative to the pelvis (right at +x, facing +y).
    const REST_LHIP: Vec3 = Vec3::new(-0.09, 0.0, -0.07);
    const REST_RHIP: Vec3 = Vec3::new(0.09, 0.0, -0.07);

    fn random_clip(rng: &mut Rng, frames: usize) -> Vec<f32> {
        let mut clip = vec![0.0; frames * POSE_DIM];
        for f in clip.chunks_exact_mut(POSE_DIM) {
            for j in 0..22 {
                pose::set_joint_aa(f, j, rng.aa(PI - 0.1));
            }
            let t = Vec3::new(
                rng.range(-3.0, 3.0),
                rng.range(-3.0, 3.0),
                rng.range(-0.5, 0.5),
            );
            pose::set_trans(f, t);
        }
        clip
    }

    /// World position of a point `u` (relative to the pelvis, root-local) under a frame.
    fn place(frame: &[f32], u: Vec3) -> Vec3 {
        aa_to_mat(pose::root_orient(frame)) * u + REST_PELVIS + pose::trans(frame)
    }

    /// 22 synthetic joints of a frame: pelvis and hips placed rigidly, the rest at the pelvis.
    fn synthetic_joints(frame: &[f32]) -> [Vec3; NUM_JOINTS] {
        let mut j = [place(frame, Vec3::ZERO); NUM_JOINTS];
        j[joint::LEFT_HIP] = place(frame, REST_LHIP);
        j[joint::RIGHT_HIP] = place(frame, REST_RHIP);
        j
    }

    fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn canonical_clip_puts_first_pelvis_at_origin_and_hip_axis_on_plus_x() {
        let mut rng = Rng::new(11);
        for _ in 0..200 {
            let mut clip = random_clip(&mut rng, 4);
            let joints = synthetic_joints(pose::frame(&clip, 0));
            let tf = canonicalize_clip(&mut clip, &joints, REST_PELVIS).expect("hips tilt < 90");
            let f0 = pose::frame(&clip, 0);
            assert!(
                place(f0, Vec3::ZERO).length() < 1e-5,
                "{:?}",
                place(f0, Vec3::ZERO)
            );
            let axis = place(f0, REST_RHIP) - place(f0, REST_LHIP);
            assert!(
                axis.x > 0.0 && axis.y.abs() < 1e-5 * axis.length(),
                "{axis:?}"
            );
            // The pose transform moves every body point like the point transform.
            let moved = synthetic_joints(f0);
            for (a, b) in joints.iter().zip(&moved) {
                assert!((tf.apply_point(*a) - *b).length() < 2e-5);
            }
        }
    }

    #[test]
    fn pose_and_point_transforms_agree_on_every_frame() {
        let mut rng = Rng::new(12);
        let u = Vec3::new(0.2, -0.3, 0.5);
        for _ in 0..100 {
            let clip = random_clip(&mut rng, 5);
            let tf = RigidZ {
                yaw: rng.range(-PI, PI),
                t: rng.unit_vec3() * rng.range(0.0, 4.0),
            };
            let mut moved = clip.clone();
            tf.apply_clip(&mut moved, REST_PELVIS);
            for i in 0..5 {
                let before = place(pose::frame(&clip, i), u);
                let after = place(pose::frame(&moved, i), u);
                assert!((tf.apply_point(before) - after).length() < 2e-5);
                // Body joint rotations are untouched.
                assert_eq!(
                    &pose::frame(&clip, i)[pose::BODY],
                    &pose::frame(&moved, i)[pose::BODY]
                );
            }
        }
    }

    #[test]
    fn canonicalising_then_inverting_restores_the_clip() {
        let mut rng = Rng::new(13);
        for _ in 0..100 {
            let orig = random_clip(&mut rng, 6);
            let mut clip = orig.clone();
            let joints = synthetic_joints(pose::frame(&clip, 0));
            let tf = canonicalize_clip(&mut clip, &joints, REST_PELVIS).expect("valid hips");
            tf.inverse().apply_clip(&mut clip, REST_PELVIS);
            assert!(
                max_abs_diff(&orig, &clip) < 2e-5,
                "{}",
                max_abs_diff(&orig, &clip)
            );
        }
    }

    #[test]
    fn joint_and_point_arrays_round_trip_through_the_inverse() {
        let mut rng = Rng::new(14);
        let orig: Vec<f32> = (0..3 * 66).map(|_| rng.range(-5.0, 5.0)).collect();
        let tf = RigidZ {
            yaw: 2.0,
            t: Vec3::new(1.0, -2.0, 0.5),
        };
        let mut a = orig.clone();
        tf.apply_joints(&mut a);
        assert!(max_abs_diff(&orig, &a) > 0.1);
        tf.inverse().apply_joints(&mut a);
        assert!(max_abs_diff(&orig, &a) < 1e-5);
        let mut v: Vec<Vec3> = orig.chunks_exact(3).map(Vec3::from_slice).collect();
        tf.apply_vec3s(&mut v);
        for (p, c) in v.iter().zip(orig.chunks_exact(3)) {
            assert!((*p - tf.apply_point(Vec3::from_slice(c))).length() < 1e-6);
        }
    }

    #[test]
    fn then_composes_and_inverse_cancels() {
        let a = RigidZ {
            yaw: 0.7,
            t: Vec3::new(1.0, 2.0, 3.0),
        };
        let b = RigidZ {
            yaw: -2.1,
            t: Vec3::new(-0.5, 0.25, 1.0),
        };
        let p = Vec3::new(0.3, -1.2, 0.8);
        assert!((a.then(&b).apply_point(p) - b.apply_point(a.apply_point(p))).length() < 1e-5);
        let id = a.then(&a.inverse());
        assert!(id.yaw.abs() < 1e-7 && id.t.length() < 1e-6);
        // Translation first, then the turn: the pelvis goes to the origin.
        let pelvis = Vec3::new(2.0, 3.0, 1.0);
        let tf = RigidZ::from_hips(pelvis, pelvis - Vec3::Y * 0.1, pelvis + Vec3::Y * 0.1);
        let tf = tf.expect("horizontal hips");
        assert!(tf.apply_point(pelvis).length() < 1e-6);
        assert!((tf.yaw + PI / 2.0).abs() < 1e-6);
    }

    #[test]
    fn vertical_or_non_finite_hip_axis_is_an_error() {
        let p = Vec3::new(0.0, 0.0, 1.0);
        let err =
            RigidZ::from_hips(p, p, p + Vec3::new(1e-4, 0.0, 0.2)).expect_err("vertical hips");
        assert!(
            matches!(err, MotionError::DegenerateHipAxis { .. }),
            "{err}"
        );
        assert!(err.to_string().contains("hip axis"));
        let nan = Vec3::new(f32::NAN, 0.0, 0.0);
        assert!(RigidZ::from_hips(p, nan, p).is_err());
        assert_eq!(
            RigidZ::from_hips(nan, p, p + Vec3::X),
            Err(MotionError::NonFiniteJoints)
        );
        let mut clip = vec![0.5; POSE_DIM];
        let joints = [p; NUM_JOINTS];
        assert!(canonicalize_clip(&mut clip, &joints, REST_PELVIS).is_err());
        assert!(clip.iter().all(|&x| x == 0.5), "clip changed on error");
    }

    #[test]
    #[should_panic(expected = "not whole frames")]
    fn ragged_clip_panics() {
        RigidZ::IDENTITY.apply_clip(&mut [0.0; 70], REST_PELVIS);
    }
}
