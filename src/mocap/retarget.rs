//! Retargeting CMU 31-joint BVH motion onto the 22-joint dip body.
//!
//! The goal is that a BVH frame gives the same **world bone directions** on our body.
//!
//! 1. BVH forward kinematics from per-frame local rotations (quaternions, never Euler
//!    interpolation): world rotations `G_k` and positions `P_k` of all 31 joints and their
//!    End Sites. Dropped joints (LHipJoint, RHipJoint, Neck1, fingers) fold in automatically:
//!    a segment's world direction is read from the BVH world positions, whatever chain of
//!    joints moved it.
//! 2. Axes: a proper rotation `C` takes BVH coordinates (y up, CMU actors in their zero pose
//!    face +z, their left side at +x) to ours (z up, facing +y, left at -x):
//!    `(x, y, z) -> (-x, z, y)` (det +1). A test checks it on the real skeleton (toes point
//!    +y, the left hip is at -x, the head is up).
//! 3. For each of our joints `j`, a *segment*: our bone from joint `j` to a child point (the
//!    child joint, or a marker vertex for leaves: toe tip, top of head, middle knuckle),
//!    and the BVH segment between the same anatomical points, plus a *twist reference*
//!    direction given in both rest poses (world forward, lateral, or the thumb). Per frame,
//!    `G_j = F(d, G'_k s_bvh) F(b_j, s_ours)^T`, where `F(u, v)` is the orthonormal frame
//!    with first axis `u` and second axis `v` orthogonalised against `u`, `d` the BVH world
//!    segment direction, `G'_k = C G_k C^T` the world rotation of the BVH joint `k` that
//!    drives the segment and `s_bvh` its rest twist reference. In the BVH rest pose this is
//!    the constant rest alignment `A_j = F(C o_j, s_bvh) F(b_j, s_ours)^T` (our rest bone
//!    frame to the BVH rest bone frame, T-pose vs our A-pose with bent forearms); in general
//!    it is `G'_k A_j` whenever the segment is one BVH bone. So our bone `j` points exactly
//!    along the BVH segment (up to float rounding) for every joint with a single child;
//!    the pelvis and spine3 have several children and only the first ones listed below
//!    match exactly.
//! 4. Local rotations `R_j = G_parent^T G_j` as axis-angle (69-D pose); the root translation
//!    is the BVH Hips position in metres times the leg-length ratio (ours / the file's
//!    skeleton, hip-knee + knee-ankle); [`fix_floor`] then puts the lowest foot joint of the
//!    clip at its rest height.
//!
//! | our joint | BVH segment | twist reference |
//! |---|---|---|
//! | pelvis | LeftUpLeg -> RightUpLeg (hip axis) | up: Hips -> Spine (Hips) |
//! | hip, knee | UpLeg -> Leg, Leg -> Foot | forward |
//! | ankle | Foot -> ToeBase | lateral (+x) |
//! | foot (toe base) | ToeBase -> its End Site (ours: toe-tip marker LTOE/RTOE) | lateral |
//! | spine1, spine2 | LowerBack (= Hips) -> Spine, Spine -> Spine1 | forward |
//! | spine3 | Spine1 -> Neck1 | forward (Spine1) |
//! | neck | Neck1 -> Head | forward |
//! | head | Head -> its End Site (ours: marker ARIEL) | forward |
//! | collar | Shoulder (= Spine1) -> Arm | forward |
//! | shoulder | Arm -> ForeArm | forward |
//! | elbow | ForeArm -> Hand | thumb: Hand -> Thumb End Site (ours: marker LTHM/RTHM) |
//! | wrist | Hand -> HandIndex1 End Site in the rest pose, turned rigidly by the Hand rotation (fingers ignored; ours: knuckle marker LFIN/RFIN) | thumb |

use glam::{Mat3, Quat, Vec3};

use super::bvh::Joint;
use super::resample::RotationClip;
use crate::body::BodyModel;
use crate::body::skeleton::{NUM_JOINTS, PARENTS, joint};
use crate::motion::pose::{self, POSE_DIM};
use crate::motion::rotation::mat_to_aa;

/// BVH coordinates (y up, facing +z, left +x) to dip coordinates (z up, facing +y, left -x).
pub const BVH_TO_DIP: Mat3 = Mat3::from_cols(
    Vec3::new(-1.0, 0.0, 0.0),
    Vec3::new(0.0, 0.0, 1.0),
    Vec3::new(0.0, 1.0, 0.0),
);

/// Errors building a retargeter from a BVH skeleton.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RetargetError {
    /// A joint the CMU mapping needs is not in the file.
    #[error("{file}: BVH joint '{name}' needed for retargeting is missing")]
    MissingJoint {
        /// The BVH file.
        file: String,
        /// The missing joint.
        name: String,
    },
    /// A joint the mapping reads an End Site of has none.
    #[error("{file}: BVH joint '{name}' has no End Site (needed for retargeting)")]
    MissingEndSite {
        /// The BVH file.
        file: String,
        /// The joint.
        name: String,
    },
    /// A segment has (nearly) zero length or is parallel to its twist reference.
    #[error("{file}: degenerate rest segment for our joint {joint} ({detail})")]
    Degenerate {
        /// The BVH file.
        file: String,
        /// Our joint index.
        joint: usize,
        /// What is degenerate.
        detail: String,
    },
    /// The clip's joint count does not match the skeleton.
    #[error("clip has {got} joints per frame, the skeleton {want}")]
    JointCount {
        /// Joints in the clip.
        got: usize,
        /// Joints in the skeleton.
        want: usize,
    },
    /// The metres-per-unit scale is not finite and positive.
    #[error("metres per BVH unit must be finite and > 0, got {0}")]
    BadScale(f32),
}

/// A point of the BVH skeleton: a joint, or the End Site of a joint.
#[derive(Clone, Copy, Debug, PartialEq)]
enum BvhPoint {
    Joint(usize),
    EndSite(usize),
}

/// Our rest twist reference or the BVH's.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Twist {
    Forward,
    Lateral,
    /// Pelvis: up along the lower spine.
    PelvisUp,
    /// Elbow and wrist: towards the thumb.
    Thumb,
}

/// One of our joints' segment on both skeletons.
#[derive(Clone, Copy, Debug)]
struct Segment {
    from: BvhPoint,
    to: BvhPoint,
    /// BVH joint whose world rotation carries the twist reference.
    driver: usize,
    /// Twist reference in the BVH rest pose (dip axes).
    s_bvh: Vec3,
    /// `F(b_j, s_ours)^T`: the inverse of our rest bone frame.
    ours_inv: Mat3,
    /// `F(C o_j, s_bvh)`: the BVH rest bone frame (dip axes).
    bvh_rest: Mat3,
    /// The segment is rigid in the driver's frame (`G_j = G'_k A_j`): used for the wrists,
    /// whose BVH segment ends past the dropped finger joints (their noisy rotations would
    /// otherwise swing our hand and flip its twist).
    rigid: bool,
}

/// Orthonormal frame with first axis along `u` and second along `v` orthogonalised; `None`
/// when `u` is (nearly) zero or `v` (nearly) parallel to it.
fn frame(u: Vec3, v: Vec3) -> Option<Mat3> {
    let e1 = u.try_normalize()?;
    let e2 = (v - v.dot(e1) * e1).try_normalize()?;
    if (v - v.dot(e1) * e1).length() < 1e-4 * v.length() {
        return None;
    }
    Some(Mat3::from_cols(e1, e2, e1.cross(e2)))
}

/// The names the CMU mapping reads, per side (`{S}` = Left / Right, `{s}` = L / R).
fn side(name: &str, left: bool) -> String {
    name.replace("{S}", if left { "Left" } else { "Right" })
        .replace("{s}", if left { "L" } else { "R" })
}

/// Retargets BVH motion of one skeleton (one file's OFFSETs) onto the dip body.
#[derive(Clone, Debug)]
pub struct Retargeter {
    joints: Vec<Joint>,
    segments: [Segment; NUM_JOINTS],
    hips: usize,
    /// Metres per BVH unit.
    metres_per_unit: f32,
    /// Our leg length / the BVH leg length (both in metres).
    leg_ratio: f32,
    rest_pelvis: Vec3,
    /// Rest height of our lowest foot joint (the toe-base joints).
    rest_foot_height: f32,
    /// BVH joint index of each of our joints (the joint with our joint's CMU name).
    cmu_index: [usize; NUM_JOINTS],
}

/// World rotations and positions of a BVH skeleton in one frame (BVH axes and units).
#[derive(Clone, Debug, Default)]
pub struct BvhPose {
    /// World rotation per joint.
    pub rot: Vec<Quat>,
    /// World position per joint.
    pub pos: Vec<Vec3>,
}

impl Retargeter {
    /// Prepares retargeting from the joints of a CMU-named BVH file onto `body`.
    ///
    /// `file` names the source in errors; `metres_per_unit` is 0.056444 for CMU.
    ///
    /// # Errors
    /// A [`RetargetError`] naming the file when a needed joint or End Site is missing or a
    /// rest segment is degenerate.
    pub fn new(
        body: &BodyModel,
        bvh_joints: &[Joint],
        file: &str,
        metres_per_unit: f32,
    ) -> Result<Self, RetargetError> {
        if !(metres_per_unit.is_finite() && metres_per_unit > 0.0) {
            return Err(RetargetError::BadScale(metres_per_unit));
        }
        let find = |name: &str| -> Result<usize, RetargetError> {
            bvh_joints
                .iter()
                .position(|j| j.name == name)
                .ok_or_else(|| RetargetError::MissingJoint {
                    file: file.to_owned(),
                    name: name.to_owned(),
                })
        };
        let end = |i: usize| -> Result<BvhPoint, RetargetError> {
            if bvh_joints[i].end_site.is_some() {
                Ok(BvhPoint::EndSite(i))
            } else {
                Err(RetargetError::MissingEndSite {
                    file: file.to_owned(),
                    name: bvh_joints[i].name.clone(),
                })
            }
        };
        // BVH rest pose (all rotations zero): positions are sums of offsets.
        let mut rest_pos = vec![Vec3::ZERO; bvh_joints.len()];
        for (i, j) in bvh_joints.iter().enumerate() {
            rest_pos[i] = j.parent.map_or(Vec3::ZERO, |p| rest_pos[p]) + j.offset;
        }
        let rest_point = |p: BvhPoint| -> Vec3 {
            match p {
                BvhPoint::Joint(i) => rest_pos[i],
                BvhPoint::EndSite(i) => rest_pos[i] + bvh_joints[i].end_site.unwrap_or(Vec3::ZERO),
            }
        };
        let marker = |name: &str| -> Option<Vec3> {
            let m = body.marker_names.iter().position(|n| n == name)?;
            Some(body.vertices[body.markers[m] as usize])
        };
        let rest = body.rest_joints;
        let mut cmu_index = [0usize; NUM_JOINTS];
        for (j, name) in crate::body::skeleton::CMU_BONES.iter().enumerate() {
            cmu_index[j] = find(name)?;
        }
        let hips = find("Hips")?;
        let mut segments: Vec<Segment> = Vec::with_capacity(NUM_JOINTS);
        for j in 0..NUM_JOINTS {
            let left = crate::body::skeleton::JOINT_NAMES[j].starts_with("left");
            let s = |n: &str| side(n, left);
            let jj = |n: &str| find(&s(n)).map(BvhPoint::Joint);
            // (from, to, driver, twist, our child point)
            let child_joint = |c: usize| rest[c];
            let m = |n: &str| {
                marker(&s(n)).ok_or_else(|| RetargetError::Degenerate {
                    file: file.to_owned(),
                    joint: j,
                    detail: format!("body marker {} missing", s(n)),
                })
            };
            let (from, to, driver, twist, ours_to): (BvhPoint, BvhPoint, usize, Twist, Vec3) =
                match j {
                    joint::PELVIS => (
                        jj("LeftUpLeg")?,
                        jj("RightUpLeg")?,
                        hips,
                        Twist::PelvisUp,
                        // Our hip axis starts at the left hip: handled below.
                        rest[joint::RIGHT_HIP],
                    ),
                    joint::LEFT_HIP | joint::RIGHT_HIP => (
                        jj("{S}UpLeg")?,
                        jj("{S}Leg")?,
                        find(&s("{S}UpLeg"))?,
                        Twist::Forward,
                        child_joint(j + 3),
                    ),
                    joint::LEFT_KNEE | joint::RIGHT_KNEE => (
                        jj("{S}Leg")?,
                        jj("{S}Foot")?,
                        find(&s("{S}Leg"))?,
                        Twist::Forward,
                        child_joint(j + 3),
                    ),
                    joint::LEFT_ANKLE | joint::RIGHT_ANKLE => (
                        jj("{S}Foot")?,
                        jj("{S}ToeBase")?,
                        find(&s("{S}Foot"))?,
                        Twist::Lateral,
                        child_joint(j + 3),
                    ),
                    joint::LEFT_FOOT | joint::RIGHT_FOOT => {
                        let t = find(&s("{S}ToeBase"))?;
                        (BvhPoint::Joint(t), end(t)?, t, Twist::Lateral, m("{s}TOE")?)
                    }
                    joint::SPINE1 => (
                        jj("LowerBack")?,
                        jj("Spine")?,
                        find("LowerBack")?,
                        Twist::Forward,
                        rest[joint::SPINE2],
                    ),
                    joint::SPINE2 => (
                        jj("Spine")?,
                        jj("Spine1")?,
                        find("Spine")?,
                        Twist::Forward,
                        rest[joint::SPINE3],
                    ),
                    joint::SPINE3 => (
                        jj("Spine1")?,
                        jj("Neck1")?,
                        find("Spine1")?,
                        Twist::Forward,
                        rest[joint::NECK],
                    ),
                    joint::NECK => (
                        jj("Neck1")?,
                        jj("Head")?,
                        find("Neck1")?,
                        Twist::Forward,
                        rest[joint::HEAD],
                    ),
                    joint::HEAD => {
                        let h = find("Head")?;
                        (BvhPoint::Joint(h), end(h)?, h, Twist::Forward, m("ARIEL")?)
                    }
                    joint::LEFT_COLLAR | joint::RIGHT_COLLAR => (
                        jj("{S}Shoulder")?,
                        jj("{S}Arm")?,
                        find(&s("{S}Shoulder"))?,
                        Twist::Forward,
                        child_joint(j + 3),
                    ),
                    joint::LEFT_SHOULDER | joint::RIGHT_SHOULDER => (
                        jj("{S}Arm")?,
                        jj("{S}ForeArm")?,
                        find(&s("{S}Arm"))?,
                        Twist::Forward,
                        child_joint(j + 2),
                    ),
                    joint::LEFT_ELBOW | joint::RIGHT_ELBOW => (
                        jj("{S}ForeArm")?,
                        jj("{S}Hand")?,
                        find(&s("{S}ForeArm"))?,
                        Twist::Thumb,
                        child_joint(j + 2),
                    ),
                    _ => {
                        // Wrists.
                        let idx = find(&s("{S}HandIndex1"))?;
                        (
                            jj("{S}Hand")?,
                            end(idx)?,
                            find(&s("{S}Hand"))?,
                            Twist::Thumb,
                            m("{s}FIN")?,
                        )
                    }
                };
            let ours_from = if j == joint::PELVIS {
                rest[joint::LEFT_HIP]
            } else {
                rest[j]
            };
            let (s_ours, s_bvh) = match twist {
                Twist::Forward => (Vec3::Y, Vec3::Y),
                Twist::Lateral => (Vec3::X, Vec3::X),
                Twist::PelvisUp => (
                    rest[joint::SPINE2] - rest[joint::PELVIS],
                    BVH_TO_DIP * (rest_pos[find("Spine")?] - rest_pos[hips]),
                ),
                Twist::Thumb => {
                    let th = find(&s("{s}Thumb"))?;
                    let hand = find(&s("{S}Hand"))?;
                    let tip = rest_point(end(th)?);
                    let wrist = if j == joint::LEFT_ELBOW || j == joint::RIGHT_ELBOW {
                        j + 2
                    } else {
                        j
                    };
                    (
                        m("{s}THM")? - rest[wrist],
                        BVH_TO_DIP * (tip - rest_pos[hand]),
                    )
                }
            };
            let degenerate = |what: &str| RetargetError::Degenerate {
                file: file.to_owned(),
                joint: j,
                detail: what.to_owned(),
            };
            let ours = frame(ours_to - ours_from, s_ours).ok_or_else(|| degenerate("ours"))?;
            let bvh_rest = frame(BVH_TO_DIP * (rest_point(to) - rest_point(from)), s_bvh)
                .ok_or_else(|| degenerate("BVH rest"))?;
            segments.push(Segment {
                from,
                to,
                driver,
                s_bvh,
                ours_inv: ours.transpose(),
                bvh_rest,
                rigid: j == joint::LEFT_WRIST || j == joint::RIGHT_WRIST,
            });
        }
        let leg = |up: &str, lo: &str, ft: &str| -> Result<f32, RetargetError> {
            let (a, b, c) = (find(up)?, find(lo)?, find(ft)?);
            Ok((rest_pos[b] - rest_pos[a]).length() + (rest_pos[c] - rest_pos[b]).length())
        };
        let bvh_leg = 0.5
            * (leg("LeftUpLeg", "LeftLeg", "LeftFoot")?
                + leg("RightUpLeg", "RightLeg", "RightFoot")?)
            * metres_per_unit;
        let our_leg = 0.5
            * ((rest[joint::LEFT_KNEE] - rest[joint::LEFT_HIP]).length()
                + (rest[joint::LEFT_ANKLE] - rest[joint::LEFT_KNEE]).length()
                + (rest[joint::RIGHT_KNEE] - rest[joint::RIGHT_HIP]).length()
                + (rest[joint::RIGHT_ANKLE] - rest[joint::RIGHT_KNEE]).length());
        // Written to also reject NaN.
        if bvh_leg.is_nan() || bvh_leg <= 1e-3 {
            return Err(RetargetError::Degenerate {
                file: file.to_owned(),
                joint: joint::LEFT_HIP,
                detail: format!("BVH leg length {bvh_leg} m"),
            });
        }
        let segments: [Segment; NUM_JOINTS] = match segments.try_into() {
            Ok(a) => a,
            Err(_) => unreachable!("one segment per joint"),
        };
        Ok(Self {
            joints: bvh_joints.to_vec(),
            segments,
            hips,
            metres_per_unit,
            leg_ratio: our_leg / bvh_leg,
            rest_pelvis: rest[joint::PELVIS],
            rest_foot_height: FOOT_JOINTS
                .iter()
                .map(|&j| rest[j].z)
                .fold(f32::INFINITY, f32::min),
            cmu_index,
        })
    }

    /// Our leg length over the BVH skeleton's (the root translation scale).
    pub fn leg_ratio(&self) -> f32 {
        self.leg_ratio
    }

    /// BVH joint index of each of our joints (the joint of the same CMU name).
    pub fn cmu_index(&self) -> &[usize; NUM_JOINTS] {
        &self.cmu_index
    }

    /// Number of BVH joints.
    pub fn n_bvh_joints(&self) -> usize {
        self.joints.len()
    }

    /// BVH forward kinematics of one frame of local rotations and a root translation
    /// (BVH axes and units) into `out`.
    pub fn bvh_pose(&self, local: &[Quat], root: Vec3, out: &mut BvhPose) {
        let n = self.joints.len();
        out.rot.clear();
        out.pos.clear();
        for (i, j) in self.joints.iter().enumerate().take(n) {
            let r = local.get(i).copied().unwrap_or(Quat::IDENTITY);
            match j.parent {
                None => {
                    out.rot.push(r);
                    out.pos.push(if i == 0 { root } else { j.offset });
                }
                Some(p) => {
                    let (pr, pp) = (out.rot[p], out.pos[p]);
                    out.rot.push((pr * r).normalize());
                    out.pos.push(pp + pr * j.offset);
                }
            }
        }
    }

    fn point(&self, p: BvhPoint, bp: &BvhPose) -> Vec3 {
        match p {
            BvhPoint::Joint(i) => bp.pos[i],
            BvhPoint::EndSite(i) => {
                bp.pos[i] + bp.rot[i] * self.joints[i].end_site.unwrap_or(Vec3::ZERO)
            }
        }
    }

    /// World direction (dip axes, unit) of our joint `j`'s segment on the BVH skeleton (for
    /// the wrists: the hand's rest direction turned by the BVH hand rotation, fingers ignored).
    pub fn bvh_segment_direction(&self, j: usize, bp: &BvhPose) -> Vec3 {
        let s = &self.segments[j];
        if s.rigid {
            let g = BVH_TO_DIP * Mat3::from_quat(bp.rot[s.driver]) * BVH_TO_DIP.transpose();
            return g * s.bvh_rest.col(0);
        }
        (BVH_TO_DIP * (self.point(s.to, bp) - self.point(s.from, bp))).normalize_or_zero()
    }

    /// BVH world position of a BVH joint in dip axes and metres, scaled by the leg ratio
    /// (so it is comparable with our joints).
    pub fn bvh_point_dip(&self, bvh_joint: usize, bp: &BvhPose) -> Vec3 {
        BVH_TO_DIP * bp.pos[bvh_joint] * (self.metres_per_unit * self.leg_ratio)
    }

    /// Our world rotations for one BVH frame (`out[j]` = `G_j`).
    pub fn global_rotations(&self, bp: &BvhPose, out: &mut [Mat3; NUM_JOINTS]) {
        for (j, s) in self.segments.iter().enumerate() {
            let d = BVH_TO_DIP * (self.point(s.to, bp) - self.point(s.from, bp));
            let g = BVH_TO_DIP * Mat3::from_quat(bp.rot[s.driver]) * BVH_TO_DIP.transpose();
            let t = g * s.s_bvh;
            // A degenerate world frame (segment parallel to its twist reference, which a
            // rigid motion of the rest frame cannot produce up to rounding) falls back to
            // the driver's rotation applied to the rest frame.
            let f = if s.rigid {
                g * s.bvh_rest
            } else {
                frame(d, t).unwrap_or(g * s.bvh_rest)
            };
            out[j] = f * s.ours_inv;
        }
    }

    /// Retargets one frame to a 69-D pose (before [`fix_floor`]).
    pub fn retarget_frame(&self, bp: &BvhPose, out: &mut [f32]) {
        let mut g = [Mat3::IDENTITY; NUM_JOINTS];
        self.global_rotations(bp, &mut g);
        pose::set_root_orient(out, mat_to_aa(g[0]));
        for j in 1..NUM_JOINTS {
            let p = PARENTS[j] as usize;
            pose::set_joint_aa(out, j, mat_to_aa(g[p].transpose() * g[j]));
        }
        let pelvis = self.bvh_point_dip(self.hips, bp);
        pose::set_trans(out, pelvis - self.rest_pelvis);
    }

    /// Retargets a whole clip of BVH local rotations (any rate) to `S x 69` poses
    /// (before [`fix_floor`]).
    ///
    /// # Errors
    /// [`RetargetError::JointCount`] if the clip is not of this skeleton.
    pub fn retarget_clip(&self, clip: &RotationClip) -> Result<Vec<f32>, RetargetError> {
        let nj = self.joints.len();
        if clip.n_joints != nj || clip.rotations.len() != clip.n_frames() * nj {
            return Err(RetargetError::JointCount {
                got: clip.n_joints,
                want: nj,
            });
        }
        let mut out = vec![0.0f32; clip.n_frames() * POSE_DIM];
        let mut bp = BvhPose::default();
        for (f, o) in out.chunks_exact_mut(POSE_DIM).enumerate() {
            self.bvh_pose(&clip.rotations[f * nj..(f + 1) * nj], clip.root[f], &mut bp);
            self.retarget_frame(&bp, o);
        }
        Ok(out)
    }

    /// Rest height of our lowest foot joint (the floor reference of [`fix_floor`]).
    pub fn rest_foot_height(&self) -> f32 {
        self.rest_foot_height
    }
}

/// Our foot joints: ankles and toe bases.
pub const FOOT_JOINTS: [usize; 4] = [
    joint::LEFT_ANKLE,
    joint::RIGHT_ANKLE,
    joint::LEFT_FOOT,
    joint::RIGHT_FOOT,
];

/// Shifts a clip vertically so that its lowest foot joint over all frames is at
/// `rest_foot_height`; `joints` are the clip's FK joints (`S x 22`), shifted too. Returns the
/// shift (metres).
///
/// # Panics
/// If `joints.len() != S * 22` for the `S` frames of `poses`.
pub fn fix_floor(poses: &mut [f32], joints: &mut [Vec3], rest_foot_height: f32) -> f32 {
    let s = pose::num_frames(poses);
    assert_eq!(joints.len(), s * NUM_JOINTS, "joints must be S x 22");
    let lowest = joints
        .chunks_exact(NUM_JOINTS)
        .flat_map(|f| FOOT_JOINTS.iter().map(move |&j| f[j].z))
        .fold(f32::INFINITY, f32::min);
    if !lowest.is_finite() {
        return 0.0;
    }
    let dz = rest_foot_height - lowest;
    for f in poses.chunks_exact_mut(POSE_DIM) {
        f[pose::TRANS.start + 2] += dz;
    }
    for p in joints.iter_mut() {
        p.z += dz;
    }
    dz
}

/// Per-frame lowest foot-joint height of a clip's joints (`S x 22`).
pub fn min_foot_heights(joints: &[Vec3]) -> Vec<f32> {
    joints
        .chunks_exact(NUM_JOINTS)
        .map(|f| {
            FOOT_JOINTS
                .iter()
                .map(|&j| f[j].z)
                .fold(f32::INFINITY, f32::min)
        })
        .collect()
}

/// Largest rotation angle (radians) between consecutive frames, per frame pair and joint:
/// `out[f * 22 + j]` is the angle of `R_j(f+1) R_j(f)^T` (local rotations, root included).
pub fn rotation_jumps(poses: &[f32]) -> Vec<f32> {
    let s = pose::num_frames(poses);
    let mut out = Vec::with_capacity(s.saturating_sub(1) * NUM_JOINTS);
    for f in 1..s {
        let (a, b) = (pose::frame(poses, f - 1), pose::frame(poses, f));
        for j in 0..NUM_JOINTS {
            let qa = crate::motion::rotation::aa_to_quat(pose::joint_aa(a, j));
            let qb = crate::motion::rotation::aa_to_quat(pose::joint_aa(b, j));
            out.push(crate::motion::rotation::quat_angle_between(qa, qb));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bvh_to_dip_is_a_proper_rotation_taking_up_to_z_and_forward_to_y() {
        assert!((BVH_TO_DIP.determinant() - 1.0).abs() < 1e-6);
        assert_eq!(BVH_TO_DIP * Vec3::Y, Vec3::Z);
        assert_eq!(BVH_TO_DIP * Vec3::Z, Vec3::Y);
        assert_eq!(BVH_TO_DIP * Vec3::X, -Vec3::X);
    }

    #[test]
    fn frame_is_orthonormal_and_rejects_parallel_inputs() {
        let f = frame(Vec3::new(1.0, 2.0, 0.5), Vec3::Z).expect("not parallel");
        assert!((f.determinant() - 1.0).abs() < 1e-5);
        assert!((f.col(0) - Vec3::new(1.0, 2.0, 0.5).normalize()).length() < 1e-6);
        assert!(frame(Vec3::X, Vec3::X * 3.0).is_none());
        assert!(frame(Vec3::ZERO, Vec3::X).is_none());
    }

    use crate::body::fk::{FkState, ForwardKinematics};
    use crate::mocap::bvh::Bvh;
    use crate::mocap::euler::CMU_METRES_PER_UNIT;
    use std::path::{Path, PathBuf};

    /// `shared/data/mocap/cmu` above the crate root (or under `DIP_DATA_DIR`), if present.
    fn cmu_dir() -> Option<PathBuf> {
        if let Some(d) = std::env::var_os("DIP_DATA_DIR") {
            let p = PathBuf::from(d).join("mocap/cmu");
            if p.is_dir() {
                return Some(p);
            }
        }
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let found = root
            .ancestors()
            .skip(1)
            .map(|a| a.join("shared/data/mocap/cmu"))
            .find(|p| p.is_dir());
        if found.is_none() {
            println!("note: shared/data/mocap/cmu not found; real-data test skipped");
        }
        found
    }

    /// A real CMU walk (02_01, cgspeed, T-pose frame skipped) at 40 fps, retargeted and
    /// floor-fixed: (retargeter, BVH clip, poses, FK joints).
    fn walk() -> Option<(Retargeter, RotationClip, Vec<f32>, Vec<Vec3>)> {
        let path = cmu_dir()?.join("bvh/02/02_01.bvh");
        let bvh = Bvh::from_path(&path).expect("02_01 parses");
        let clip = RotationClip::from_bvh(&bvh, 1)
            .resample(1.0 / 40.0)
            .expect("resamples");
        let body = BodyModel::embedded();
        let rt = Retargeter::new(body, bvh.joints(), "02_01", CMU_METRES_PER_UNIT)
            .expect("CMU skeleton maps");
        let mut poses = rt.retarget_clip(&clip).expect("retargets");
        let fk = ForwardKinematics::new(body);
        let mut st = FkState::with_capacity(clip.n_frames());
        fk.forward(&poses, &mut st);
        let mut joints = st.joints().to_vec();
        fix_floor(&mut poses, &mut joints, rt.rest_foot_height());
        Some((rt, clip, poses, joints))
    }

    #[test]
    fn cmu_rest_pose_faces_plus_y_with_left_at_minus_x_after_axis_change() {
        let Some(dir) = cmu_dir() else { return };
        let bvh = Bvh::from_path(dir.join("bvh/02/02_01.bvh")).expect("parses");
        let rt = Retargeter::new(
            BodyModel::embedded(),
            bvh.joints(),
            "02_01",
            CMU_METRES_PER_UNIT,
        )
        .expect("maps");
        let mut bp = BvhPose::default();
        rt.bvh_pose(
            &vec![Quat::IDENTITY; rt.n_bvh_joints()],
            Vec3::ZERO,
            &mut bp,
        );
        // Toes point forward (+y), the head is up (+z), the left hip is at -x.
        assert!(rt.bvh_segment_direction(joint::LEFT_FOOT, &bp).y > 0.9);
        assert!(rt.bvh_segment_direction(joint::LEFT_ANKLE, &bp).y > 0.9);
        assert!(rt.bvh_segment_direction(joint::NECK, &bp).z > 0.9);
        let lh = rt.bvh_point_dip(rt.cmu_index()[joint::LEFT_HIP], &bp);
        let rh = rt.bvh_point_dip(rt.cmu_index()[joint::RIGHT_HIP], &bp);
        assert!(lh.x < -0.05 && rh.x > 0.05, "left hip {lh}, right hip {rh}");
        // Leg ratio: ours 0.803 m over subject 2's ~0.84 m.
        assert!((0.85..1.05).contains(&rt.leg_ratio()), "{}", rt.leg_ratio());
    }

    #[test]
    fn retargeted_cmu_walk_keeps_world_bone_directions() {
        let Some((rt, clip, _poses, joints)) = walk() else {
            return;
        };
        let nj = clip.n_joints;
        let mut bp = BvhPose::default();
        // Our bones from joint j to its child joint that the BVH segment of j ends at.
        let bones: [(usize, usize); 17] = [
            (joint::LEFT_HIP, joint::LEFT_KNEE),
            (joint::RIGHT_HIP, joint::RIGHT_KNEE),
            (joint::LEFT_KNEE, joint::LEFT_ANKLE),
            (joint::RIGHT_KNEE, joint::RIGHT_ANKLE),
            (joint::LEFT_ANKLE, joint::LEFT_FOOT),
            (joint::RIGHT_ANKLE, joint::RIGHT_FOOT),
            (joint::SPINE1, joint::SPINE2),
            (joint::SPINE2, joint::SPINE3),
            (joint::SPINE3, joint::NECK),
            (joint::NECK, joint::HEAD),
            (joint::LEFT_COLLAR, joint::LEFT_SHOULDER),
            (joint::RIGHT_COLLAR, joint::RIGHT_SHOULDER),
            (joint::LEFT_SHOULDER, joint::LEFT_ELBOW),
            (joint::RIGHT_SHOULDER, joint::RIGHT_ELBOW),
            (joint::LEFT_ELBOW, joint::LEFT_WRIST),
            (joint::RIGHT_ELBOW, joint::RIGHT_WRIST),
            (joint::LEFT_HIP, joint::RIGHT_HIP), // the pelvis segment: the hip axis
        ];
        let mut worst = 0.0f32;
        for f in 0..clip.n_frames() {
            rt.bvh_pose(&clip.rotations[f * nj..(f + 1) * nj], clip.root[f], &mut bp);
            let jf = &joints[f * NUM_JOINTS..(f + 1) * NUM_JOINTS];
            for (k, &(a, b)) in bones.iter().enumerate() {
                let seg = if k == 16 { joint::PELVIS } else { a };
                let want = rt.bvh_segment_direction(seg, &bp);
                let got = (jf[b] - jf[a]).normalize();
                worst = worst.max(got.dot(want).clamp(-1.0, 1.0).acos());
            }
        }
        assert!(worst < 2e-3, "largest bone direction error {worst} rad");
    }

    #[test]
    fn retargeted_cmu_walk_keeps_feet_near_the_floor_and_sides_right() {
        let Some((rt, clip, poses, joints)) = walk() else {
            return;
        };
        let h = rest_foot_height_quantiles(&joints, rt.rest_foot_height());
        // Walking: the lowest foot joint stays within a few cm of its rest height. Not 0: the
        // floor is fixed at the clip's single lowest foot point, and with matched world bone
        // directions our foot (rest pitch 22 degrees down, CMU's 14) lifts its toe joint
        // when the CMU foot is flat (measured on 02_01: median 3.8 cm, 90% 5.4 cm).
        assert!(
            h.0 < 0.05 && h.1 < 0.08,
            "median {} m, 90th percentile {} m",
            h.0,
            h.1
        );
        // Left/right: our left ankle follows the BVH LeftFoot, not the RightFoot.
        let nj = clip.n_joints;
        let mut bp = BvhPose::default();
        let (mut same, mut cross) = (0.0f32, 0.0f32);
        let ci = rt.cmu_index();
        for f in 0..clip.n_frames() {
            rt.bvh_pose(&clip.rotations[f * nj..(f + 1) * nj], clip.root[f], &mut bp);
            let jf = &joints[f * NUM_JOINTS..(f + 1) * NUM_JOINTS];
            let pel = rt.bvh_point_dip(ci[joint::PELVIS], &bp);
            let l = rt.bvh_point_dip(ci[joint::LEFT_ANKLE], &bp) - pel;
            let r = rt.bvh_point_dip(ci[joint::RIGHT_ANKLE], &bp) - pel;
            let ours = jf[joint::LEFT_ANKLE] - jf[joint::PELVIS];
            same += (ours - l).length();
            cross += (ours - r).length();
        }
        assert!(same < 0.5 * cross, "same side {same}, crossed {cross}");
        // No flips: consecutive 40 fps frames never turn a joint by more than 30 degrees.
        let jumps = rotation_jumps(&poses);
        let max = jumps.iter().copied().fold(0.0f32, f32::max);
        assert!(
            max < 30f32.to_radians(),
            "largest frame-to-frame turn {max} rad"
        );
    }

    #[test]
    fn retargeted_knees_bend_about_the_lateral_axis() {
        // The twist references matter for the local rotations (not for bone directions): a
        // wrong twist would show as knees bending about a tilted axis.
        let Some((_, _, poses, _)) = walk() else {
            return;
        };
        let (mut along, mut n) = (0.0f32, 0);
        for f in poses.chunks_exact(POSE_DIM) {
            for k in [joint::LEFT_KNEE, joint::RIGHT_KNEE] {
                let a = pose::joint_aa(f, k);
                if a.length() > 20f32.to_radians() {
                    along += a.normalize().x.abs();
                    n += 1;
                }
            }
        }
        assert!(n > 50, "a walk bends its knees ({n} frames)");
        let mean = along / n as f32;
        println!("knee rotation axis: mean abs x {mean} over {n} bent frames");
        assert!(mean > 0.9, "mean |x| of the knee rotation axis {mean}");
    }

    /// (median, 90th percentile) of the per-frame lowest foot height above its rest height.
    fn rest_foot_height_quantiles(joints: &[Vec3], rest: f32) -> (f32, f32) {
        let mut h: Vec<f32> = min_foot_heights(joints).iter().map(|z| z - rest).collect();
        h.sort_by(f32::total_cmp);
        (h[h.len() / 2], h[h.len() * 9 / 10])
    }

    #[test]
    fn non_cmu_skeleton_is_rejected_naming_the_file_and_joint() {
        let s = "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n JOINT LeftUpLeg\n {\n  OFFSET 1 -1 0\n  CHANNELS 3 Zrotation Yrotation Xrotation\n  End Site\n  {\n   OFFSET 0 -5 0\n  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.01\n0 0 0 0 0 0 0 0 0\n";
        let bvh = Bvh::from_bytes(s.as_bytes()).expect("valid BVH");
        let e = Retargeter::new(BodyModel::embedded(), bvh.joints(), "mine.bvh", 0.01)
            .expect_err("not a CMU skeleton");
        assert!(
            matches!(&e, RetargetError::MissingJoint { name, .. } if name == "RightUpLeg"),
            "{e}"
        );
        assert!(e.to_string().contains("mine.bvh"));
        let e = Retargeter::new(BodyModel::embedded(), bvh.joints(), "mine.bvh", f32::NAN)
            .expect_err("bad scale");
        assert!(matches!(e, RetargetError::BadScale(_)));
    }

    #[test]
    fn fix_floor_puts_the_lowest_foot_joint_at_rest_height() {
        let mut poses = vec![0.0f32; 2 * POSE_DIM];
        let mut joints = vec![Vec3::splat(1.0); 2 * NUM_JOINTS];
        joints[NUM_JOINTS + joint::LEFT_FOOT].z = 0.3;
        let dz = fix_floor(&mut poses, &mut joints, 0.02);
        assert!((dz - (0.02 - 0.3)).abs() < 1e-6);
        assert!((poses[POSE_DIM + pose::TRANS.start + 2] - dz).abs() < 1e-6);
        let mins = min_foot_heights(&joints);
        assert!((mins[1] - 0.02).abs() < 1e-6);
        assert!((mins[0] - (1.0 + dz)).abs() < 1e-6);
    }
}
