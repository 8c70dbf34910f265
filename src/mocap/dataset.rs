//! The motion-prior training set: clip slicing, content labels, mirror augmentation,
//! keyframe hints, normalisation statistics and a raw `.npy` writer.
//!
//! The pipeline (run by the `dip-dataset` binary, documented in `docs/dataset.md`):
//! BVH -> 40 fps quaternion resampling -> [`super::retarget`] -> floor fix -> 160-frame
//! windows every 20 frames ([`window_starts`]) -> content label ([`content_action`],
//! [`final_action`]) -> canonical frame of each window's first frame -> time-reversed
//! copies of get-up windows ([`reverse_clip`]) -> mirrored copies ([`mirror_poses`],
//! [`mirror_joints`]) -> hints ([`make_hints`]) -> split by subject -> statistics
//! ([`pose_stats`]).

use std::io::{self, Write};

use glam::Vec3;

use super::index::{Action, ActionLabels};
use crate::body::skeleton::{MIRROR, NUM_JOINTS, joint};
use crate::motion::pose::{self, NUM_ROTATIONS, POSE_DIM};

/// Frames per training clip (4 s at 40 fps).
pub const CLIP_LEN: usize = crate::motion::pose::CLIP_FRAMES;
/// Frames between the starts of consecutive windows.
pub const STRIDE: usize = 20;

/// Start frames of the `len`-frame windows of an `n`-frame sequence, every `stride` frames
/// (only whole windows; none when `n < len`).
///
/// # Panics
/// If `stride == 0`.
pub fn window_starts(n: usize, len: usize, stride: usize) -> Vec<usize> {
    assert!(stride > 0, "stride must be positive");
    if n < len || len == 0 {
        return Vec::new();
    }
    (0..=n - len).step_by(stride).collect()
}

/// Reflects an axis-angle rotation through the plane x = 0: `S R S` with `S = diag(-1, 1, 1)`
/// is the rotation of axis-angle `(x, -y, -z)`.
#[inline]
fn reflect_aa(v: Vec3) -> Vec3 {
    Vec3::new(v.x, -v.y, -v.z)
}

/// Mirrors a clip of 69-D poses left/right in place: joint `j` takes the reflected rotation of
/// joint `MIRROR[j]`, the translation's x flips. With the body's exactly symmetric rest pose
/// (pelvis at x = 0) this reflects every FK joint through x = 0 and swaps sides; it is an
/// involution.
///
/// # Panics
/// If `poses` is not whole 69-D frames.
pub fn mirror_poses(poses: &mut [f32]) {
    let _ = pose::num_frames(poses);
    for f in poses.chunks_exact_mut(POSE_DIM) {
        let old: [Vec3; NUM_ROTATIONS] = core::array::from_fn(|j| pose::joint_aa(f, j));
        for (j, &m) in MIRROR.iter().enumerate() {
            pose::set_joint_aa(f, j, reflect_aa(old[m]));
        }
        let t = pose::trans(f);
        pose::set_trans(f, Vec3::new(-t.x, t.y, t.z));
    }
}

/// Mirrors joint positions (`S x 22`) in place: `x -> -x` and left/right swapped.
///
/// # Panics
/// If `joints.len()` is not a multiple of 22.
pub fn mirror_joints(joints: &mut [Vec3]) {
    assert!(joints.len() % NUM_JOINTS == 0, "joints must be S x 22");
    for f in joints.chunks_exact_mut(NUM_JOINTS) {
        let old: [Vec3; NUM_JOINTS] = core::array::from_fn(|j| f[j]);
        for (j, &m) in MIRROR.iter().enumerate() {
            f[j] = Vec3::new(-old[m].x, old[m].y, old[m].z);
        }
    }
}

/// Reverses the frame order of a clip's poses (`S x 69`) and joints (`S x 22`) in place.
///
/// # Panics
/// If the lengths do not describe the same frames.
pub fn reverse_clip(poses: &mut [f32], joints: &mut [Vec3]) {
    let s = pose::num_frames(poses);
    assert_eq!(joints.len(), s * NUM_JOINTS, "joints must be S x 22");
    for i in 0..s / 2 {
        let k = s - 1 - i;
        for d in 0..POSE_DIM {
            poses.swap(i * POSE_DIM + d, k * POSE_DIM + d);
        }
        for d in 0..NUM_JOINTS {
            joints.swap(i * NUM_JOINTS + d, k * NUM_JOINTS + d);
        }
    }
}

/// Thresholds of the content labels (metres, seconds, radians). See `docs/dataset.md`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContentRule {
    /// A frame is lying when the pelvis is below this height...
    pub lie_pelvis_below: f32,
    /// ... and the trunk (pelvis -> neck) is tilted more than this from vertical.
    pub lie_trunk_tilt: f32,
    /// A frame is seated when both thighs (hip -> knee) are raised more than this from
    /// straight down...
    pub sit_thigh_angle: f32,
    /// ... the pelvis is above `lie_pelvis_below` and moves slower than this (m/s).
    pub sit_max_speed: f32,
    /// A window is lie / sit when at least this many of its frames are lying / seated.
    pub min_frames: usize,
    /// A window is locomotion when the pelvis's mean horizontal speed is above this (m/s)...
    pub loco_speed: f32,
    /// ... or the hip axis turns faster than this on average (rad/s).
    pub loco_turn_rate: f32,
}

impl Default for ContentRule {
    fn default() -> Self {
        ContentRule {
            lie_pelvis_below: 0.40,
            lie_trunk_tilt: 50f32.to_radians(),
            sit_thigh_angle: 50f32.to_radians(),
            sit_max_speed: 0.5,
            min_frames: 10,
            loco_speed: 0.30,
            loco_turn_rate: 30f32.to_radians(),
        }
    }
}

/// Content measurements of one window of world joints (floor at z = 0).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContentStats {
    /// Lowest pelvis height (m).
    pub pelvis_min: f32,
    /// Mean pelvis height (m).
    pub pelvis_mean: f32,
    /// Mean horizontal pelvis speed (m/s).
    pub speed_mean: f32,
    /// Mean absolute turning rate of the hip axis (rad/s).
    pub turn_rate: f32,
    /// Frames classed as lying.
    pub lying_frames: usize,
    /// Frames classed as seated.
    pub seated_frames: usize,
}

fn angle_from_down(v: Vec3) -> f32 {
    let n = v.normalize_or_zero();
    (-n.z).clamp(-1.0, 1.0).acos()
}

/// Measures a window of world joints (`S x 22`, z up, floor at 0) at `fps`.
///
/// # Panics
/// If `joints.len()` is not a multiple of 22 or `fps <= 0`.
pub fn content_stats(joints: &[Vec3], fps: f32, rule: &ContentRule) -> ContentStats {
    assert!(joints.len() % NUM_JOINTS == 0, "joints must be S x 22");
    assert!(fps > 0.0, "fps must be positive");
    let s = joints.len() / NUM_JOINTS;
    let fr = |f: usize| &joints[f * NUM_JOINTS..(f + 1) * NUM_JOINTS];
    let mut st = ContentStats {
        pelvis_min: f32::INFINITY,
        ..Default::default()
    };
    if s == 0 {
        return st;
    }
    let mut speed_sum = 0.0;
    let mut turn_sum = 0.0;
    for f in 0..s {
        let j = fr(f);
        let p = j[joint::PELVIS];
        st.pelvis_min = st.pelvis_min.min(p.z);
        st.pelvis_mean += p.z / s as f32;
        let speed = if f > 0 {
            let q = fr(f - 1)[joint::PELVIS];
            (p - q).truncate().length() * fps
        } else if s > 1 {
            (fr(1)[joint::PELVIS] - p).truncate().length() * fps
        } else {
            0.0
        };
        if f > 0 {
            speed_sum += speed;
            let a0 = (fr(f - 1)[joint::RIGHT_HIP] - fr(f - 1)[joint::LEFT_HIP]).truncate();
            let a1 = (j[joint::RIGHT_HIP] - j[joint::LEFT_HIP]).truncate();
            let d = a0.perp_dot(a1).atan2(a0.dot(a1));
            if d.is_finite() {
                turn_sum += d.abs() * fps;
            }
        }
        let trunk = j[joint::NECK] - p;
        let tilt = (trunk.normalize_or_zero().z).clamp(-1.0, 1.0).acos();
        if p.z < rule.lie_pelvis_below && tilt > rule.lie_trunk_tilt {
            st.lying_frames += 1;
        }
        let tl = angle_from_down(j[joint::LEFT_KNEE] - j[joint::LEFT_HIP]);
        let tr = angle_from_down(j[joint::RIGHT_KNEE] - j[joint::RIGHT_HIP]);
        if tl > rule.sit_thigh_angle
            && tr > rule.sit_thigh_angle
            && p.z >= rule.lie_pelvis_below
            && speed < rule.sit_max_speed
        {
            st.seated_frames += 1;
        }
    }
    if s > 1 {
        st.speed_mean = speed_sum / (s - 1) as f32;
        st.turn_rate = turn_sum / (s - 1) as f32;
    }
    st
}

/// The action a window's content shows, by priority lie > sit > locomotion; `None` for
/// anything else (standing, fidgeting, in-place gestures).
pub fn content_action(st: &ContentStats, rule: &ContentRule) -> Option<Action> {
    if st.lying_frames >= rule.min_frames {
        Some(Action::Lie)
    } else if st.seated_frames >= rule.min_frames {
        Some(Action::Sit)
    } else if st.speed_mean > rule.loco_speed || st.turn_rate > rule.loco_turn_rate {
        Some(Action::Locomotion)
    } else {
        None
    }
}

/// A window's label: the content action when the source description's keywords include it,
/// otherwise none (the window is dropped). Windows of sources without any keyword are dropped.
pub fn final_action(keywords: ActionLabels, content: Option<Action>) -> Option<Action> {
    content.filter(|&a| keywords.contains(a))
}

/// Splits camelCase words ("SlowWalk" -> "Slow Walk") so that keyword labelling
/// ([`super::index::label_actions`], which matches word starts) sees them: subject 105's
/// descriptions are written that way.
pub fn split_camel_case(description: &str) -> String {
    let mut out = String::with_capacity(description.len() + 8);
    let mut prev_lower = false;
    for c in description.chars() {
        if c.is_ascii_uppercase() && prev_lower {
            out.push(' ');
        }
        prev_lower = c.is_ascii_lowercase();
        out.push(c);
    }
    out
}

/// The action code written to the dataset: 0 locomotion, 1 sit, 2 lie.
pub fn action_code(a: Action) -> i32 {
    match a {
        Action::Locomotion => 0,
        Action::Sit => 1,
        Action::Lie => 2,
    }
}

/// SplitMix64: a tiny deterministic generator (seeded hints).
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// A uniform integer in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * n as f64) as usize % n.max(1)
    }
}

/// How many keyframe hints a clip gets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HintRule {
    /// Fewest hinted frames.
    pub min_frames: usize,
    /// Most hinted frames.
    pub max_frames: usize,
}

impl Default for HintRule {
    fn default() -> Self {
        HintRule {
            min_frames: 1,
            max_frames: 4,
        }
    }
}

/// Keyframe joint hints for one clip (as in the DIP paper's ControlNet training): between
/// `min_frames` and `max_frames` distinct random frames each get one random joint's position
/// from the clip's own joints; everything else is zero with mask 0.
///
/// `joints` is `S x 22`; `hint` is `S x 22 x 3` and `mask` `S x 22`, both overwritten.
/// Returns the number of hinted frames.
///
/// # Panics
/// If the lengths disagree or the rule is empty (`max_frames < min_frames` or 0 frames).
pub fn make_hints(
    joints: &[Vec3],
    rule: &HintRule,
    rng: &mut SplitMix64,
    hint: &mut [f32],
    mask: &mut [u8],
) -> usize {
    let s = joints.len() / NUM_JOINTS;
    assert!(
        joints.len() == s * NUM_JOINTS
            && hint.len() == 3 * joints.len()
            && mask.len() == joints.len(),
        "hint buffers must be S x 22 x 3 and S x 22"
    );
    assert!(rule.max_frames >= rule.min_frames, "empty hint rule");
    hint.fill(0.0);
    mask.fill(0);
    if s == 0 {
        return 0;
    }
    let k = (rule.min_frames + rng.below(rule.max_frames - rule.min_frames + 1)).min(s);
    let mut n = 0;
    while n < k {
        let f = rng.below(s);
        let base = f * NUM_JOINTS;
        if mask[base..base + NUM_JOINTS].iter().any(|&m| m != 0) {
            continue;
        }
        let j = rng.below(NUM_JOINTS);
        mask[base + j] = 1;
        hint[3 * (base + j)..3 * (base + j) + 3].copy_from_slice(&joints[base + j].to_array());
        n += 1;
    }
    k
}

/// Per-dimension mean and standard deviation of the poses of clips selected by `keep`
/// (`poses` is `N x S x 69`, `keep` has `N` entries). Standard deviations below `min_std`
/// are raised to it (dimensions that never vary).
///
/// # Panics
/// If `poses.len()` is not `keep.len() * S * 69` for a whole `S`.
pub fn pose_stats(
    poses: &[f32],
    keep: &[bool],
    min_std: f32,
) -> ([f32; POSE_DIM], [f32; POSE_DIM]) {
    let n = keep.len();
    assert!(
        n == 0 || poses.len() % (n * POSE_DIM) == 0,
        "poses must be N x S x 69"
    );
    let per = poses.len().checked_div(n).unwrap_or(0);
    let mut sum = [0f64; POSE_DIM];
    let mut sq = [0f64; POSE_DIM];
    let mut count = 0f64;
    for (c, &k) in keep.iter().enumerate() {
        if !k {
            continue;
        }
        for f in poses[c * per..(c + 1) * per].chunks_exact(POSE_DIM) {
            for d in 0..POSE_DIM {
                let x = f64::from(f[d]);
                sum[d] += x;
                sq[d] += x * x;
            }
            count += 1.0;
        }
    }
    let mut mean = [0f32; POSE_DIM];
    let mut std = [1f32; POSE_DIM];
    if count > 0.0 {
        for d in 0..POSE_DIM {
            let m = sum[d] / count;
            let v = (sq[d] / count - m * m).max(0.0);
            mean[d] = m as f32;
            std[d] = (v.sqrt() as f32).max(min_std);
        }
    }
    (mean, std)
}

/// Errors reading an `.npy` header.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NpyError {
    /// The bytes do not start with a version-1 `.npy` header.
    #[error("{file}: not a version 1.0 .npy file ({detail})")]
    Header {
        /// File name.
        file: String,
        /// What is wrong.
        detail: String,
    },
}

/// The header of a version 1.0 `.npy` file for a C-order array (`descr` e.g. `<f4`, `<i4`,
/// `|i1`, `|u1`), padded so the data starts on a 64-byte boundary.
pub fn npy_header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims = match shape {
        [one] => format!("({one},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {dims}, }}");
    let unpadded = 10 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    dict.push_str(&" ".repeat(pad));
    dict.push('\n');
    let mut out = Vec::with_capacity(10 + dict.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

/// Parses a version 1.0 `.npy` header: `(descr, shape, data offset)`.
///
/// # Errors
/// [`NpyError::Header`] naming `file` for a bad magic, version, length or dictionary.
pub fn parse_npy_header(bytes: &[u8], file: &str) -> Result<(String, Vec<usize>, usize), NpyError> {
    let bad = |d: &str| NpyError::Header {
        file: file.to_owned(),
        detail: d.to_owned(),
    };
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad("bad magic"));
    }
    if bytes[6] != 1 || bytes[7] != 0 {
        return Err(bad("version is not 1.0"));
    }
    let hl = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let dict = bytes
        .get(10..10 + hl)
        .ok_or_else(|| bad("header truncated"))?;
    let dict = std::str::from_utf8(dict).map_err(|_| bad("header is not UTF-8"))?;
    let field = |key: &str| -> Result<&str, NpyError> {
        let k = format!("'{key}':");
        let at = dict.find(&k).ok_or_else(|| bad(&format!("no '{key}'")))?;
        Ok(dict[at + k.len()..].trim_start())
    };
    let d = field("descr")?;
    let d = d
        .strip_prefix('\'')
        .ok_or_else(|| bad("descr not quoted"))?;
    let descr = d[..d.find('\'').ok_or_else(|| bad("descr not closed"))?].to_owned();
    if !field("fortran_order")?.starts_with("False") {
        return Err(bad("fortran_order is not False"));
    }
    let sh = field("shape")?;
    let sh = sh
        .strip_prefix('(')
        .ok_or_else(|| bad("shape not a tuple"))?;
    let sh = &sh[..sh.find(')').ok_or_else(|| bad("shape not closed"))?];
    let shape = sh
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| bad("shape entry not an integer"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((descr, shape, 10 + hl))
}

/// Writes an `.npy` array: the header, then `data` (already little-endian).
///
/// # Errors
/// I/O errors of `w`.
pub fn write_npy(mut w: impl Write, descr: &str, shape: &[usize], data: &[u8]) -> io::Result<()> {
    w.write_all(&npy_header(descr, shape))?;
    w.write_all(data)
}

/// `f32` values as little-endian bytes.
pub fn f32_le_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// `i32` values as little-endian bytes.
pub fn i32_le_bytes(v: &[i32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Leading frames to skip: cgspeed files start with an added T-pose frame (and a few with
/// all-zero frames after it) whose rotation values are all integers; a real captured frame
/// never is. Returns the length of that leading run (0 if the whole file is such frames).
pub fn leading_padding_frames(bvh: &super::bvh::Bvh) -> usize {
    let rot_idx: Vec<usize> = bvh
        .joints()
        .iter()
        .flat_map(|j| {
            j.channels
                .iter()
                .enumerate()
                .filter(|(_, c)| c.is_rotation())
                .map(move |(k, _)| j.first_channel + k)
        })
        .collect();
    let int = |v: f32| (v - v.round()).abs() < 1e-6;
    let run = (0..bvh.n_frames())
        .take_while(|&f| {
            bvh.frame(f)
                .is_some_and(|fr| rot_idx.iter().all(|&i| fr.get(i).is_some_and(|&v| int(v))))
        })
        .count();
    if run == bvh.n_frames() { 0 } else { run }
}

/// CRC-32 (IEEE, as in zip and PNG) of `data`, continuing from `crc` (start with 0).
pub fn crc32(crc: u32, data: &[u8]) -> u32 {
    static TABLE: std::sync::OnceLock<[u32; 256]> = std::sync::OnceLock::new();
    let t = TABLE.get_or_init(|| {
        core::array::from_fn(|i| {
            let mut c = i as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
            c
        })
    });
    let mut c = !crc;
    for &b in data {
        c = t[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8);
    }
    !c
}

/// Writes a NumPy `.npz` (a zip archive of `.npy` members, stored uncompressed, as
/// `np.savez` does) to any writer, one member at a time. Members and the archive must stay
/// below 4 GiB (no zip64).
#[derive(Debug)]
pub struct NpzWriter<W: Write> {
    w: W,
    offset: u64,
    central: Vec<u8>,
    entries: u16,
}

/// Fixed DOS date of every member (1980-01-01), so output is reproducible.
const DOS_DATE: u16 = (1 << 5) | 1;

impl<W: Write> NpzWriter<W> {
    /// A writer that starts the archive at the writer's current position.
    pub fn new(w: W) -> Self {
        NpzWriter {
            w,
            offset: 0,
            central: Vec::new(),
            entries: 0,
        }
    }

    /// Adds the array `name` (stored as `name.npy`); `chunks` yields its little-endian data
    /// and is called twice (once for the CRC, once to write).
    ///
    /// # Errors
    /// I/O errors of the writer; `InvalidInput` when the member or archive passes 4 GiB.
    pub fn add<'a, I>(
        &mut self,
        name: &str,
        descr: &str,
        shape: &[usize],
        chunks: impl Fn() -> I,
    ) -> io::Result<()>
    where
        I: Iterator<Item = std::borrow::Cow<'a, [u8]>>,
    {
        let header = npy_header(descr, shape);
        let mut crc = crc32(0, &header);
        let mut size = header.len() as u64;
        for c in chunks() {
            crc = crc32(crc, &c);
            size += c.len() as u64;
        }
        let too_big = || {
            io::Error::new(
                io::ErrorKind::InvalidInput,
                "npz member or archive over 4 GiB",
            )
        };
        let size32 = u32::try_from(size).map_err(|_| too_big())?;
        let off32 = u32::try_from(self.offset).map_err(|_| too_big())?;
        let fname = format!("{name}.npy");
        let mut local = Vec::with_capacity(30 + fname.len());
        local.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        for v in [20u16, 0, 0, 0, DOS_DATE] {
            local.extend_from_slice(&v.to_le_bytes());
        }
        for v in [crc, size32, size32] {
            local.extend_from_slice(&v.to_le_bytes());
        }
        local.extend_from_slice(&(fname.len() as u16).to_le_bytes());
        local.extend_from_slice(&0u16.to_le_bytes());
        local.extend_from_slice(fname.as_bytes());
        self.w.write_all(&local)?;
        self.w.write_all(&header)?;
        let mut written = header.len() as u64;
        for c in chunks() {
            self.w.write_all(&c)?;
            written += c.len() as u64;
        }
        if written != size {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                format!("npz member {name}: data changed between passes"),
            ));
        }
        let cd = &mut self.central;
        cd.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
        for v in [20u16, 20, 0, 0, 0, DOS_DATE] {
            cd.extend_from_slice(&v.to_le_bytes());
        }
        for v in [crc, size32, size32] {
            cd.extend_from_slice(&v.to_le_bytes());
        }
        for v in [fname.len() as u16, 0, 0, 0, 0] {
            cd.extend_from_slice(&v.to_le_bytes());
        }
        cd.extend_from_slice(&0u32.to_le_bytes());
        cd.extend_from_slice(&off32.to_le_bytes());
        cd.extend_from_slice(fname.as_bytes());
        self.offset += local.len() as u64 + size;
        self.entries += 1;
        Ok(())
    }

    /// Writes the central directory and returns the inner writer.
    ///
    /// # Errors
    /// I/O errors; `InvalidInput` past 4 GiB.
    pub fn finish(mut self) -> io::Result<W> {
        let off32 = u32::try_from(self.offset)
            .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "npz archive over 4 GiB"))?;
        self.w.write_all(&self.central)?;
        let mut end = Vec::with_capacity(22);
        end.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
        for v in [0u16, 0, self.entries, self.entries] {
            end.extend_from_slice(&v.to_le_bytes());
        }
        end.extend_from_slice(&(self.central.len() as u32).to_le_bytes());
        end.extend_from_slice(&off32.to_le_bytes());
        end.extend_from_slice(&0u16.to_le_bytes());
        self.w.write_all(&end)?;
        self.w.flush()?;
        Ok(self.w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::BodyModel;
    use crate::body::fk::{FkState, ForwardKinematics};

    fn random_poses(rng: &mut SplitMix64, frames: usize) -> Vec<f32> {
        let mut u = || (rng.next_u64() >> 11) as f32 / (1u64 << 53) as f32 * 2.0 - 1.0;
        (0..frames * POSE_DIM).map(|_| u() * 1.2).collect()
    }

    #[test]
    fn window_starts_count_whole_windows_every_stride() {
        assert_eq!(window_starts(159, 160, 20), Vec::<usize>::new());
        assert_eq!(window_starts(160, 160, 20), vec![0]);
        assert_eq!(window_starts(179, 160, 20), vec![0]);
        assert_eq!(window_starts(180, 160, 20), vec![0, 20]);
        let w = window_starts(1000, 160, 20);
        assert_eq!(w.len(), (1000 - 160) / 20 + 1);
        assert_eq!(*w.last().expect("non-empty"), 840);
        assert!(w.iter().all(|&s| s + 160 <= 1000));
    }

    #[test]
    fn mirror_is_an_involution_and_mirrored_fk_is_reflected_fk() {
        let body = BodyModel::embedded();
        let fk = ForwardKinematics::new(body);
        let mut rng = SplitMix64::new(7);
        let poses = random_poses(&mut rng, 6);
        let mut m = poses.clone();
        mirror_poses(&mut m);
        assert_ne!(m, poses);
        let mut mm = m.clone();
        mirror_poses(&mut mm);
        assert_eq!(
            mm, poses,
            "mirroring twice must give the input back exactly"
        );

        let (mut s0, mut s1) = (FkState::with_capacity(6), FkState::with_capacity(6));
        fk.forward(&poses, &mut s0);
        fk.forward(&m, &mut s1);
        let mut reflected = s0.joints().to_vec();
        mirror_joints(&mut reflected);
        let err = reflected
            .iter()
            .zip(s1.joints())
            .map(|(a, b)| (*a - *b).length())
            .fold(0.0f32, f32::max);
        assert!(
            err < 1e-5,
            "mirrored FK differs from reflected FK by {err} m"
        );
        let mut back = reflected.clone();
        mirror_joints(&mut back);
        assert_eq!(back, s0.joints());
    }

    #[test]
    fn reverse_clip_twice_is_the_identity() {
        let mut rng = SplitMix64::new(3);
        let poses = random_poses(&mut rng, 5);
        let joints: Vec<Vec3> = (0..5 * NUM_JOINTS).map(|i| Vec3::splat(i as f32)).collect();
        let (mut p, mut j) = (poses.clone(), joints.clone());
        reverse_clip(&mut p, &mut j);
        assert_eq!(&p[..POSE_DIM], &poses[4 * POSE_DIM..]);
        assert_eq!(j[0], joints[4 * NUM_JOINTS]);
        reverse_clip(&mut p, &mut j);
        assert_eq!((p, j), (poses, joints));
    }

    #[test]
    fn hints_have_the_clip_shape_and_zero_outside_the_mask() {
        let mut rng = SplitMix64::new(11);
        let joints: Vec<Vec3> = (0..CLIP_LEN * NUM_JOINTS)
            .map(|i| Vec3::new(i as f32 + 1.0, 2.0, 3.0))
            .collect();
        let mut hint = vec![9.0f32; CLIP_LEN * NUM_JOINTS * 3];
        let mut mask = vec![9u8; CLIP_LEN * NUM_JOINTS];
        for _ in 0..50 {
            let k = make_hints(
                &joints,
                &HintRule::default(),
                &mut rng,
                &mut hint,
                &mut mask,
            );
            assert!((1..=4).contains(&k));
            assert_eq!(mask.iter().filter(|&&m| m == 1).count(), k);
            assert!(mask.iter().all(|&m| m <= 1));
            for f in 0..CLIP_LEN {
                let row = &mask[f * NUM_JOINTS..(f + 1) * NUM_JOINTS];
                assert!(
                    row.iter().filter(|&&m| m == 1).count() <= 1,
                    "one joint per frame"
                );
            }
            for (i, &m) in mask.iter().enumerate() {
                let h = &hint[3 * i..3 * i + 3];
                if m == 0 {
                    assert_eq!(h, &[0.0; 3], "masked-out hint entries must be zero");
                } else {
                    assert_eq!(h, &joints[i].to_array());
                }
            }
        }
        // Seeded: the same seed gives the same hints.
        let (mut h2, mut m2) = (hint.clone(), mask.clone());
        make_hints(
            &joints,
            &HintRule::default(),
            &mut SplitMix64::new(5),
            &mut hint,
            &mut mask,
        );
        make_hints(
            &joints,
            &HintRule::default(),
            &mut SplitMix64::new(5),
            &mut h2,
            &mut m2,
        );
        assert_eq!((hint, mask), (h2, m2));
    }

    #[test]
    fn npy_header_round_trips_and_aligns_data() {
        for (descr, shape) in [
            ("<f4", vec![3usize, 160, 69]),
            ("<i4", vec![7]),
            ("|u1", vec![2, 160, 22]),
            ("|i1", vec![0]),
        ] {
            let h = npy_header(descr, &shape);
            assert_eq!(h.len() % 64, 0);
            assert_eq!(*h.last().expect("non-empty"), b'\n');
            let (d, s, off) = parse_npy_header(&h, "t.npy").expect("parses");
            assert_eq!((d.as_str(), s, off), (descr, shape, h.len()));
        }
        let mut buf = Vec::new();
        write_npy(&mut buf, "<f4", &[2], &f32_le_bytes(&[1.5, -2.0])).expect("writes");
        let (_, _, off) = parse_npy_header(&buf, "t.npy").expect("parses");
        assert_eq!(&buf[off..], &[0, 0, 0xc0, 0x3f, 0, 0, 0, 0xc0]);
    }

    #[test]
    fn leading_t_pose_and_zero_frames_are_found_on_real_files() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let Some(dir) = root
            .ancestors()
            .skip(1)
            .map(|a| a.join("shared/data/mocap/cmu"))
            .find(|p| p.is_dir())
        else {
            println!("note: shared/data/mocap/cmu not found; real-data test skipped");
            return;
        };
        let n = |p: &str| {
            let b = crate::mocap::bvh::Bvh::from_path(dir.join(p)).expect("parses");
            leading_padding_frames(&b)
        };
        assert_eq!(n("bvh/02/02_01.bvh"), 1, "cgspeed T-pose frame");
        assert_eq!(n("bvh/07/07_12.bvh"), 2, "T-pose then an all-zero frame");
        assert_eq!(n("bvh/09/09_10.bvh"), 5, "T-pose then four all-zero frames");
        assert_eq!(n("bvh_30fps/13_01.bvh"), 1);
        assert_eq!(
            n("bvh_from_amc/16/16_02.bvh"),
            0,
            "AMC conversions have none"
        );
    }

    #[test]
    fn crc32_matches_the_standard_check_value() {
        assert_eq!(crc32(0, b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(crc32(0, b"1234"), b"56789"), 0xCBF4_3926);
    }

    #[test]
    fn npz_members_are_stored_with_their_npy_header_and_listed_in_the_directory() {
        use std::borrow::Cow;
        let data = f32_le_bytes(&[1.0, 2.0, 3.0]);
        let mut w = NpzWriter::new(Vec::new());
        w.add("a", "<f4", &[3], || {
            std::iter::once(Cow::Borrowed(&data[..]))
        })
        .expect("adds");
        w.add("b", "|u1", &[2], || {
            std::iter::once(Cow::Owned(vec![7u8, 9]))
        })
        .expect("adds");
        let zip = w.finish().expect("finishes");
        // End of central directory: 2 entries.
        let end = &zip[zip.len() - 22..];
        assert_eq!(&end[..4], &0x0605_4b50u32.to_le_bytes());
        assert_eq!(u16::from_le_bytes([end[10], end[11]]), 2);
        // First member: local header, name, then a parseable .npy with our data.
        assert_eq!(&zip[..4], &0x0403_4b50u32.to_le_bytes());
        let name_len = u16::from_le_bytes([zip[26], zip[27]]) as usize;
        assert_eq!(&zip[30..30 + name_len], b"a.npy");
        let member = &zip[30 + name_len..];
        let (d, sh, off) = parse_npy_header(member, "a.npy").expect("npy header");
        assert_eq!((d.as_str(), sh), ("<f4", vec![3]));
        assert_eq!(&member[off..off + 12], &data[..]);
        let crc = u32::from_le_bytes([zip[14], zip[15], zip[16], zip[17]]);
        assert_eq!(crc, crc32(0, &member[..off + 12]));
    }

    #[test]
    fn npy_parser_rejects_bad_headers_naming_the_file() {
        let e = parse_npy_header(b"NOTNPY....", "x.npy").expect_err("bad magic");
        assert!(e.to_string().contains("x.npy"));
        let mut h = npy_header("<f4", &[2]);
        h[6] = 2;
        assert!(parse_npy_header(&h, "x.npy").is_err());
        let h = npy_header("<f4", &[2]);
        assert!(parse_npy_header(&h[..20], "x.npy").is_err());
        let bad = b"\x93NUMPY\x01\x00\x10\x00{'descr': '<f4'}";
        assert!(parse_npy_header(bad, "x.npy").is_err());
    }

    #[test]
    fn content_rules_tell_walking_sitting_and_lying_apart() {
        let rule = ContentRule::default();
        let rest = BodyModel::embedded().rest_joints;
        // Walking: the rest pose translated 1.2 m/s along y.
        let walk: Vec<Vec3> = (0..40)
            .flat_map(|f| {
                rest.iter()
                    .map(move |&p| p + Vec3::Y * (1.2 * f as f32 / 40.0))
            })
            .collect();
        let st = content_stats(&walk, 40.0, &rule);
        assert!((st.speed_mean - 1.2).abs() < 1e-3);
        assert_eq!(content_action(&st, &rule), Some(Action::Locomotion));
        // Standing still: nothing.
        let stand: Vec<Vec3> = (0..40).flat_map(|_| rest).collect();
        assert_eq!(
            content_action(&content_stats(&stand, 40.0, &rule), &rule),
            None
        );
        // Seated: thighs horizontal, pelvis at 0.5 m.
        let mut seat = rest;
        let dz = 0.5 - rest[joint::PELVIS].z;
        for p in seat.iter_mut() {
            p.z += dz;
        }
        for (h, k) in [
            (joint::LEFT_HIP, joint::LEFT_KNEE),
            (joint::RIGHT_HIP, joint::RIGHT_KNEE),
        ] {
            seat[k] = seat[h] + Vec3::new(0.0, 0.42, 0.0);
        }
        let sit: Vec<Vec3> = (0..40).flat_map(|_| seat).collect();
        assert_eq!(
            content_action(&content_stats(&sit, 40.0, &rule), &rule),
            Some(Action::Sit)
        );
        // Lying on the back: the body rotated 90 degrees about x, pelvis at 0.1 m.
        let r = glam::Mat3::from_rotation_x(-core::f32::consts::FRAC_PI_2);
        let pel = rest[joint::PELVIS];
        let lying: Vec<Vec3> = (0..40)
            .flat_map(|_| rest.map(|p| r * (p - pel) + Vec3::new(0.0, 0.0, 0.1)))
            .collect();
        assert_eq!(
            content_action(&content_stats(&lying, 40.0, &rule), &rule),
            Some(Action::Lie)
        );
        // The keyword gate.
        let kw = ActionLabels {
            locomotion: true,
            sit: false,
            lie: false,
        };
        assert_eq!(
            final_action(kw, Some(Action::Locomotion)),
            Some(Action::Locomotion)
        );
        assert_eq!(final_action(kw, Some(Action::Sit)), None);
        assert_eq!(
            final_action(ActionLabels::default(), Some(Action::Sit)),
            None
        );
    }

    #[test]
    fn camel_case_descriptions_get_their_keywords() {
        assert_eq!(split_camel_case("SlowWalk"), "Slow Walk");
        assert_eq!(split_camel_case("walk, veer left"), "walk, veer left");
        assert!(crate::mocap::index::label_actions(&split_camel_case("NormalWalk")).locomotion);
        assert!(!crate::mocap::index::label_actions("NormalWalk").locomotion);
    }

    #[test]
    fn pose_stats_use_only_selected_clips_and_floor_the_std() {
        let mut poses = vec![0.0f32; 3 * 2 * POSE_DIM];
        for (c, v) in [(0usize, 1.0f32), (1, 3.0), (2, 100.0)] {
            for f in 0..2 {
                poses[(c * 2 + f) * POSE_DIM] = v;
            }
        }
        let (m, s) = pose_stats(&poses, &[true, true, false], 1e-3);
        assert!((m[0] - 2.0).abs() < 1e-6);
        assert!((s[0] - 1.0).abs() < 1e-6);
        assert_eq!(s[1], 1e-3);
    }
}
