//! `dip-dataset`: builds the motion-prior training set from folders of BVH files.
//!
//! ```text
//! dip-dataset --bvh-dir DIR [--bvh-dir DIR...] [--index cmu-index.tsv] --out DIR
//!             [--plots DIR] [--seed N] [--stride 20] [--test-subjects 9,14]
//!             [--val-subjects 5,6,7,8,15,16] [--metres-per-unit 0.056444] [--tpose auto|skip|keep]
//!             [--default-action loco|sit|lie] [--max-files N]
//! ```
//!
//! See `docs/dataset.md` for the pipeline, the output format and the numbers.

use std::borrow::Cow;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::fs;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use dip::body::BodyModel;
use dip::body::fk::{FkState, ForwardKinematics};
use dip::body::skeleton::{JOINT_NAMES, NUM_JOINTS, PARENTS, joint};
use dip::mocap::bvh::Bvh;
use dip::mocap::dataset::{
    self, CLIP_LEN, ContentRule, HintRule, NpzWriter, SplitMix64, action_code, content_action,
    content_stats, final_action, make_hints, mirror_joints, mirror_poses, pose_stats, reverse_clip,
    window_starts,
};
use dip::mocap::index::{Action, ActionLabels, label_actions, read_cmu_index};
use dip::mocap::resample::RotationClip;
use dip::mocap::retarget::{
    BvhPose, FOOT_JOINTS, Retargeter, fix_floor, min_foot_heights, rotation_jumps,
};
use dip::motion::canonical::RigidZ;
use dip::motion::pose::{FPS, POSE_DIM};
use dip_runtime::plot::{self, Series};
use glam::Vec3;

#[derive(Clone, Copy, Debug, PartialEq)]
enum TPose {
    Auto,
    Skip,
    Keep,
}

#[derive(Debug)]
struct Args {
    bvh_dirs: Vec<PathBuf>,
    index: Option<PathBuf>,
    out: PathBuf,
    plots: Option<PathBuf>,
    seed: u64,
    stride: usize,
    test: Vec<i32>,
    val: Vec<i32>,
    scale: f32,
    tpose: TPose,
    default_action: Option<Action>,
    max_files: Option<usize>,
}

const USAGE: &str = "usage: dip-dataset --bvh-dir DIR [--bvh-dir DIR...] [--index TSV] --out DIR \
[--plots DIR] [--seed N] [--stride N] [--test-subjects A,B] [--val-subjects A,B] \
[--metres-per-unit X] [--tpose auto|skip|keep] [--default-action loco|sit|lie] [--max-files N]";

fn subjects(s: &str) -> Result<Vec<i32>> {
    s.split(',')
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.trim()
                .parse::<i32>()
                .with_context(|| format!("subject '{t}'"))
        })
        .collect()
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        bvh_dirs: Vec::new(),
        index: None,
        out: PathBuf::new(),
        plots: None,
        seed: 0,
        stride: dataset::STRIDE,
        test: vec![9, 14],
        val: vec![5, 6, 7, 8, 15, 16],
        scale: dip::mocap::euler::CMU_METRES_PER_UNIT,
        tpose: TPose::Auto,
        default_action: None,
        max_files: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut v = || {
            it.next()
                .with_context(|| format!("{k} needs a value\n{USAGE}"))
        };
        match k.as_str() {
            "--bvh-dir" => a.bvh_dirs.push(v()?.into()),
            "--index" => a.index = Some(v()?.into()),
            "--out" => a.out = v()?.into(),
            "--plots" => a.plots = Some(v()?.into()),
            "--seed" => a.seed = v()?.parse().context("--seed")?,
            "--stride" => a.stride = v()?.parse().context("--stride")?,
            "--test-subjects" => a.test = subjects(&v()?)?,
            "--val-subjects" => a.val = subjects(&v()?)?,
            "--metres-per-unit" => a.scale = v()?.parse().context("--metres-per-unit")?,
            "--max-files" => a.max_files = Some(v()?.parse().context("--max-files")?),
            "--tpose" => {
                a.tpose = match v()?.as_str() {
                    "auto" => TPose::Auto,
                    "skip" => TPose::Skip,
                    "keep" => TPose::Keep,
                    o => bail!("--tpose {o}: expected auto, skip or keep"),
                }
            }
            "--default-action" => {
                a.default_action = Some(match v()?.as_str() {
                    "loco" => Action::Locomotion,
                    "sit" => Action::Sit,
                    "lie" => Action::Lie,
                    o => bail!("--default-action {o}: expected loco, sit or lie"),
                })
            }
            "-h" | "--help" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            o => bail!("unknown argument {o}\n{USAGE}"),
        }
    }
    if a.bvh_dirs.is_empty() || a.out.as_os_str().is_empty() {
        bail!("--bvh-dir and --out are required\n{USAGE}");
    }
    if a.stride == 0 {
        bail!("--stride must be positive");
    }
    Ok(a)
}

fn collect_bvh(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let mut entries: Vec<PathBuf> = fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            collect_bvh(&p, out)?;
        } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("bvh")) {
            out.push(p);
        }
    }
    Ok(())
}

struct Source {
    path: String,
    clip: String,
    subject: i32,
    description: String,
    keywords: ActionLabels,
    frames40: usize,
    skipped_frames: usize,
    leg_ratio: f32,
    floor_shift: f32,
    windows: usize,
    kept: usize,
}

#[derive(Default)]
struct Clips {
    poses: Vec<f32>,
    joints: Vec<Vec3>,
    action: Vec<i32>,
    subject: Vec<i32>,
    source: Vec<i32>,
    start: Vec<i32>,
    reversed: Vec<u8>,
    mirrored: Vec<u8>,
    /// World (pre-canonical) pelvis height and horizontal speed per frame, for the report.
    pelvis_h: Vec<f32>,
    speed: Vec<f32>,
    contact: Vec<f32>,
}

impl Clips {
    fn len(&self) -> usize {
        self.action.len()
    }

    /// Canonicalises and appends one window (world poses and joints, floor at 0).
    #[allow(clippy::too_many_arguments)]
    fn push(
        &mut self,
        mut poses: Vec<f32>,
        mut joints: Vec<Vec3>,
        rest_pelvis: Vec3,
        action: Action,
        subject: i32,
        source: usize,
        start: usize,
        reversed: bool,
        rest_foot: f32,
    ) -> Result<()> {
        // Report quantities from the world frame.
        for f in 0..CLIP_LEN {
            let p = joints[f * NUM_JOINTS + joint::PELVIS];
            self.pelvis_h.push(p.z);
            let q = joints
                [f.saturating_sub(1).max(if f == 0 { 1 } else { 0 }) * NUM_JOINTS + joint::PELVIS];
            self.speed.push((p - q).truncate().length() * FPS);
        }
        self.contact.push(contact_score(&joints, rest_foot));
        // Canonical frame of the first frame, translated in xy only (training/DATASET.md):
        // the floor stays at z = 0.
        let mut tf = RigidZ::from_joints(&joints[..NUM_JOINTS])?;
        tf.t.z = 0.0;
        tf.apply_clip(&mut poses, rest_pelvis);
        tf.apply_vec3s(&mut joints);
        self.poses.extend_from_slice(&poses);
        self.joints.extend_from_slice(&joints);
        self.action.push(action_code(action));
        self.subject.push(subject);
        self.source.push(source as i32);
        self.start.push(start as i32);
        self.reversed.push(u8::from(reversed));
        self.mirrored.push(0);
        Ok(())
    }
}

/// DIMOS contact score of a window: mean over frames of
/// `exp(-max(min foot speed - 0.075, 0)) * exp(-max(|min foot height| - 0.05, 0))`,
/// foot heights measured from the rest foot-joint height.
fn contact_score(joints: &[Vec3], rest_foot: f32) -> f32 {
    let s = joints.len() / NUM_JOINTS;
    let mut sum = 0.0;
    for f in 0..s {
        let g = if f + 1 < s {
            f + 1
        } else {
            f.saturating_sub(1)
        };
        let mut min_v = f32::INFINITY;
        let mut min_h = f32::INFINITY;
        for &j in &FOOT_JOINTS {
            let a = joints[f * NUM_JOINTS + j];
            let b = joints[g * NUM_JOINTS + j];
            min_v = min_v.min((a - b).length() * FPS);
            min_h = min_h.min(a.z - rest_foot);
        }
        sum += (-(min_v - 0.075).max(0.0)).exp() * (-(min_h.abs() - 0.05).max(0.0)).exp();
    }
    if s == 0 { 0.0 } else { sum / s as f32 }
}

/// Running statistics of one quantity.
#[derive(Clone, Copy, Default)]
struct Run {
    n: usize,
    sum: f64,
    max: f32,
}

impl Run {
    fn add(&mut self, v: f32) {
        self.n += 1;
        self.sum += f64::from(v);
        self.max = self.max.max(v);
    }
    fn mean(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            self.sum / self.n as f64
        }
    }
}

fn quantile(v: &mut [f32], q: f64) -> f32 {
    if v.is_empty() {
        return f32::NAN;
    }
    v.sort_by(f32::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn rt_joint_name(_src: &str, k: usize, names: &[String]) -> String {
    names.get(k).cloned().unwrap_or_else(|| format!("#{k}"))
}

fn json_str(s: &str) -> String {
    let mut o = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => o.push_str("\\\""),
            '\\' => o.push_str("\\\\"),
            '\n' => o.push_str("\\n"),
            c if (c as u32) < 0x20 => {
                let _ = write!(o, "\\u{:04x}", c as u32);
            }
            c => o.push(c),
        }
    }
    o.push('"');
    o
}

const ACTIONS: [&str; 3] = ["loco", "sit", "lie"];

fn main() -> Result<()> {
    let args = parse_args()?;
    let t0 = Instant::now();
    let body = BodyModel::embedded();
    let fk = ForwardKinematics::new(body);
    let rest_pelvis = body.rest_joints[joint::PELVIS];
    let index: BTreeMap<String, String> = match &args.index {
        Some(p) => read_cmu_index(p)?
            .into_iter()
            .map(|e| (e.clip, e.description))
            .collect(),
        None => BTreeMap::new(),
    };
    let mut files = Vec::new();
    for d in &args.bvh_dirs {
        collect_bvh(d, &mut files)?;
    }
    if let Some(m) = args.max_files {
        files.truncate(m);
    }
    let rule = ContentRule::default();
    let mut sources: Vec<Source> = Vec::new();
    let mut seen = BTreeSet::new();
    let mut clips = Clips::default();
    let mut failures: Vec<String> = Vec::new();
    let mut dropped: BTreeMap<String, usize> = BTreeMap::new();
    // Verification accumulators.
    let mut bone_err = [Run::default(); NUM_JOINTS];
    let mut pos_err = [Run::default(); NUM_JOINTS];
    let mut loco_foot: Vec<f32> = Vec::new();
    let mut loco_ankle: Vec<f32> = Vec::new();
    let mut loco_toe: Vec<f32> = Vec::new();
    let mut jumps_all: Vec<f32> = Vec::new();
    let mut jump_max = (0.0f32, String::new(), 0usize);
    let mut lr_worst = (0.0f32, String::new());
    let mut lr_sources = 0usize;
    let mut jump_joints: BTreeMap<&str, usize> = BTreeMap::new();
    let mut bvh_jump_joints: BTreeMap<String, usize> = BTreeMap::new();
    let mut jump_clips: BTreeMap<String, usize> = BTreeMap::new();
    let mut st = FkState::with_capacity(4096);
    let mut bp = BvhPose::default();
    let mut frames_total = 0usize;

    for path in &files {
        let clip_id = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        if !seen.insert(clip_id.clone()) {
            failures.push(format!(
                "{}: duplicate clip id {clip_id}, skipped",
                path.display()
            ));
            continue;
        }
        let bvh = match Bvh::from_path(path) {
            Ok(b) => b,
            Err(e) => {
                failures.push(e.to_string());
                continue;
            }
        };
        let skip = match args.tpose {
            TPose::Auto => dataset::leading_padding_frames(&bvh),
            TPose::Skip => 1,
            TPose::Keep => 0,
        };
        let src_name = path.display().to_string();
        let rt = match Retargeter::new(body, bvh.joints(), &src_name, args.scale) {
            Ok(r) => r,
            Err(e) => {
                failures.push(e.to_string());
                continue;
            }
        };
        let clip = RotationClip::from_bvh(&bvh, skip)
            .resample(1.0 / f64::from(FPS))
            .with_context(|| src_name.clone())?;
        let names: Vec<String> = bvh.joints().iter().map(|j| j.name.clone()).collect();
        drop(bvh);
        let mut poses = rt.retarget_clip(&clip)?;
        let n = clip.n_frames();
        frames_total += n;
        fk.forward(&poses, &mut st);
        let mut joints = st.joints().to_vec();
        let dz = fix_floor(&mut poses, &mut joints, rt.rest_foot_height());
        let description = index.get(&clip_id).cloned().unwrap_or_default();
        let mut keywords = label_actions(&dataset::split_camel_case(&description));
        if keywords.is_empty() {
            if let Some(a) = args.default_action {
                keywords = ActionLabels {
                    locomotion: a == Action::Locomotion,
                    sit: a == Action::Sit,
                    lie: a == Action::Lie,
                };
            }
        }
        let subject = clip_id
            .split('_')
            .next()
            .and_then(|s| s.parse::<i32>().ok())
            .unwrap_or(-1);

        // Verification: segment directions, joint offsets, left/right, foot heights, jumps.
        let ci = *rt.cmu_index();
        let nj = clip.n_joints;
        let (mut same, mut cross) = (0.0f32, 0.0f32);
        for f in 0..n {
            rt.bvh_pose(&clip.rotations[f * nj..(f + 1) * nj], clip.root[f], &mut bp);
            let jf = &joints[f * NUM_JOINTS..(f + 1) * NUM_JOINTS];
            let bpel = rt.bvh_point_dip(ci[0], &bp);
            for j in 0..NUM_JOINTS {
                // Our bone j -> its segment's end joint (leaves use skinned points: skipped).
                let end = match j {
                    joint::PELVIS => Some((joint::LEFT_HIP, joint::RIGHT_HIP)),
                    joint::LEFT_FOOT | joint::RIGHT_FOOT | joint::HEAD => None,
                    joint::LEFT_WRIST | joint::RIGHT_WRIST => None,
                    joint::SPINE3 => Some((j, joint::NECK)),
                    joint::NECK => Some((j, joint::HEAD)),
                    joint::SPINE1 => Some((j, joint::SPINE2)),
                    joint::SPINE2 => Some((j, joint::SPINE3)),
                    _ => (1..NUM_JOINTS)
                        .find(|&c| PARENTS[c] as usize == j)
                        .map(|c| (j, c)),
                };
                if let Some((a, b)) = end {
                    let want = rt.bvh_segment_direction(j, &bp);
                    let got = (jf[b] - jf[a]).normalize_or_zero();
                    bone_err[j].add(got.dot(want).clamp(-1.0, 1.0).acos().to_degrees());
                }
                let bj = rt.bvh_point_dip(ci[j], &bp) - bpel;
                pos_err[j].add(((jf[j] - jf[0]) - bj).length());
            }
            let ours = jf[joint::LEFT_ANKLE] - jf[0];
            same += (ours - (rt.bvh_point_dip(ci[joint::LEFT_ANKLE], &bp) - bpel)).length();
            cross += (ours - (rt.bvh_point_dip(ci[joint::RIGHT_ANKLE], &bp) - bpel)).length();
        }
        let loco_only = keywords.locomotion && !keywords.sit && !keywords.lie;
        let uneven = description.to_ascii_lowercase().contains("uneven");
        if loco_only && n > 0 && !uneven {
            let rest_foot = rt.rest_foot_height();
            loco_foot.extend(min_foot_heights(&joints).iter().map(|h| h - rest_foot));
            let rest = &body.rest_joints;
            for f in joints.chunks_exact(NUM_JOINTS) {
                loco_ankle.push(
                    f[joint::LEFT_ANKLE].z.min(f[joint::RIGHT_ANKLE].z) - rest[joint::LEFT_ANKLE].z,
                );
                loco_toe.push(
                    f[joint::LEFT_FOOT].z.min(f[joint::RIGHT_FOOT].z) - rest[joint::LEFT_FOOT].z,
                );
            }
            lr_sources += 1;
            let ratio = same / cross.max(1e-9);
            if ratio > lr_worst.0 {
                lr_worst = (ratio, clip_id.clone());
            }
        }
        let jumps = rotation_jumps(&poses);
        for (k, &v) in jumps.iter().enumerate() {
            if v > 30f32.to_radians() {
                *jump_joints.entry(JOINT_NAMES[k % NUM_JOINTS]).or_default() += 1;
                *jump_clips.entry(clip_id.clone()).or_default() += 1;
            }
            if v > jump_max.0 {
                jump_max = (v, clip_id.clone(), k % NUM_JOINTS);
            }
        }
        jumps_all.extend(jumps.iter().map(|v| v.to_degrees()));

        // Windows.
        let src_idx = sources.len();
        let mut kept = 0;
        let starts = window_starts(n, CLIP_LEN, args.stride);
        let get_up = {
            let d = description.to_ascii_lowercase();
            d.contains("get up") || d.contains("getting up") || d.contains("gets up")
        };
        for &s0 in &starts {
            let wj = &joints[s0 * NUM_JOINTS..(s0 + CLIP_LEN) * NUM_JOINTS];
            let cs = content_stats(wj, FPS, &rule);
            let ca = content_action(&cs, &rule);
            let Some(a) = final_action(keywords, ca) else {
                let reason = match (keywords.is_empty(), ca) {
                    (true, _) => "no keyword in the description".to_owned(),
                    (false, None) => "content shows no action".to_owned(),
                    (false, Some(c)) => format!("content {c:?} not in the keywords"),
                };
                *dropped.entry(reason).or_default() += 1;
                continue;
            };
            let wp = poses[s0 * POSE_DIM..(s0 + CLIP_LEN) * POSE_DIM].to_vec();
            clips.push(
                wp.clone(),
                wj.to_vec(),
                rest_pelvis,
                a,
                subject,
                src_idx,
                s0,
                false,
                rt.rest_foot_height(),
            )?;
            kept += 1;
            if a == Action::Lie && get_up {
                let (mut rp, mut rj) = (wp, wj.to_vec());
                reverse_clip(&mut rp, &mut rj);
                clips.push(
                    rp,
                    rj,
                    rest_pelvis,
                    a,
                    subject,
                    src_idx,
                    s0,
                    true,
                    rt.rest_foot_height(),
                )?;
            }
        }
        // Source-side check: frame-to-frame turns of the BVH's own local rotations.
        let mut src_jumps = 0usize;
        for f in 1..n {
            for k in 0..nj {
                let (a, b) = (clip.rotations[(f - 1) * nj + k], clip.rotations[f * nj + k]);
                if a.angle_between(b) > 30f32.to_radians() {
                    src_jumps += 1;
                    *bvh_jump_joints
                        .entry(rt_joint_name(&src_name, k, &names))
                        .or_default() += 1;
                }
            }
        }
        let mut mf: Vec<f32> = min_foot_heights(&joints)
            .iter()
            .map(|h| h - rt.rest_foot_height())
            .collect();
        let foot_med = quantile(&mut mf, 0.5);
        println!(
            "{clip_id}: {n} frames at 40 fps, skip {skip}, leg ratio {:.3}, floor {:+.3} m, foot median {foot_med:.3} m, BVH turns>30deg {src_jumps}, {} windows, {kept} kept, keywords {:?}",
            rt.leg_ratio(),
            dz,
            starts.len(),
            keywords.to_vec()
        );
        sources.push(Source {
            path: src_name,
            clip: clip_id,
            subject,
            description,
            keywords,
            frames40: n,
            skipped_frames: skip,
            leg_ratio: rt.leg_ratio(),
            floor_shift: dz,
            windows: starts.len(),
            kept,
        });
    }
    let t_retarget = t0.elapsed().as_secs_f64();

    // Mirror augmentation.
    let n_orig = clips.len();
    let per_p = CLIP_LEN * POSE_DIM;
    let per_j = CLIP_LEN * NUM_JOINTS;
    for c in 0..n_orig {
        let mut p = clips.poses[c * per_p..(c + 1) * per_p].to_vec();
        let mut j = clips.joints[c * per_j..(c + 1) * per_j].to_vec();
        mirror_poses(&mut p);
        mirror_joints(&mut j);
        clips.poses.extend_from_slice(&p);
        clips.joints.extend_from_slice(&j);
        for v in [
            &mut clips.action,
            &mut clips.subject,
            &mut clips.source,
            &mut clips.start,
        ] {
            v.push(v[c]);
        }
        clips.reversed.push(clips.reversed[c]);
        clips.mirrored.push(1);
        clips.contact.push(clips.contact[c]);
    }
    let n_clips = clips.len();
    // Mirror check on the written data: FK of the mirrored poses = reflected joints.
    let mut mirror_err = 0.0f32;
    for c in (0..n_orig).step_by(50.max(n_orig / 20).max(1)) {
        let m = n_orig + c;
        fk.forward(&clips.poses[m * per_p..(m + 1) * per_p], &mut st);
        for (a, b) in st
            .joints()
            .iter()
            .zip(&clips.joints[m * per_j..(m + 1) * per_j])
        {
            mirror_err = mirror_err.max((*a - *b).length());
        }
    }

    // Hints.
    let hint_rule = HintRule::default();
    let mut hint = vec![0f32; n_clips * per_j * 3];
    let mut hint_mask = vec![0u8; n_clips * per_j];
    for c in 0..n_clips {
        let mut rng = SplitMix64::new(args.seed ^ (c as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        make_hints(
            &clips.joints[c * per_j..(c + 1) * per_j],
            &hint_rule,
            &mut rng,
            &mut hint[c * per_j * 3..(c + 1) * per_j * 3],
            &mut hint_mask[c * per_j..(c + 1) * per_j],
        );
    }
    // Split by subject.
    let split: Vec<i8> = clips
        .subject
        .iter()
        .map(|s| {
            if args.test.contains(s) {
                2
            } else if args.val.contains(s) {
                1
            } else {
                0
            }
        })
        .collect();
    let keep: Vec<bool> = split.iter().map(|&s| s == 0).collect();
    let (mean, std) = pose_stats(&clips.poses, &keep, 1e-2);

    // Write: one .npz in the training helper's format (training/DATASET.md), extras included.
    let out = &args.out;
    fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let npz_path = out.join("dataset.npz");
    let f =
        fs::File::create(&npz_path).with_context(|| format!("creating {}", npz_path.display()))?;
    let mut z = NpzWriter::new(BufWriter::with_capacity(1 << 20, f));
    let f32s = |v: &[f32]| -> Vec<Cow<'static, [u8]>> {
        v.chunks(1 << 16)
            .map(|c| Cow::Owned(dataset::f32_le_bytes(c)))
            .collect()
    };
    let split_u: Vec<u8> = split.iter().map(|&s| s as u8).collect();
    let flat_j: Vec<f32> = clips.joints.iter().flat_map(|p| p.to_array()).collect();
    let wr = |z: &mut NpzWriter<_>,
              name: &str,
              descr: &str,
              shape: &[usize],
              chunks: Vec<Cow<'_, [u8]>>| {
        z.add(name, descr, shape, || {
            chunks.iter().map(|c| Cow::Borrowed(&c[..]))
        })
        .with_context(|| format!("writing {} member {name}", npz_path.display()))
    };
    wr(
        &mut z,
        "poses",
        "<f4",
        &[n_clips, CLIP_LEN, POSE_DIM],
        f32s(&clips.poses),
    )?;
    wr(
        &mut z,
        "joints",
        "<f4",
        &[n_clips, CLIP_LEN, NUM_JOINTS, 3],
        f32s(&flat_j),
    )?;
    drop(flat_j);
    wr(
        &mut z,
        "action",
        "<i4",
        &[n_clips],
        vec![Cow::Owned(dataset::i32_le_bytes(&clips.action))],
    )?;
    wr(
        &mut z,
        "subject",
        "<i4",
        &[n_clips],
        vec![Cow::Owned(dataset::i32_le_bytes(&clips.subject))],
    )?;
    wr(
        &mut z,
        "split",
        "|i1",
        &[n_clips],
        vec![Cow::Borrowed(&split_u[..])],
    )?;
    wr(&mut z, "mean", "<f4", &[POSE_DIM], f32s(&mean))?;
    wr(&mut z, "std", "<f4", &[POSE_DIM], f32s(&std))?;
    wr(
        &mut z,
        "hint",
        "<f4",
        &[n_clips, CLIP_LEN, NUM_JOINTS, 3],
        f32s(&hint),
    )?;
    wr(
        &mut z,
        "hint_mask",
        "|u1",
        &[n_clips, CLIP_LEN, NUM_JOINTS],
        vec![Cow::Borrowed(&hint_mask[..])],
    )?;
    wr(
        &mut z,
        "mirrored",
        "|u1",
        &[n_clips],
        vec![Cow::Borrowed(&clips.mirrored[..])],
    )?;
    wr(
        &mut z,
        "reversed",
        "|u1",
        &[n_clips],
        vec![Cow::Borrowed(&clips.reversed[..])],
    )?;
    wr(
        &mut z,
        "source",
        "<i4",
        &[n_clips],
        vec![Cow::Owned(dataset::i32_le_bytes(&clips.source))],
    )?;
    wr(
        &mut z,
        "start",
        "<i4",
        &[n_clips],
        vec![Cow::Owned(dataset::i32_le_bytes(&clips.start))],
    )?;
    z.finish()
        .with_context(|| format!("finishing {}", npz_path.display()))?;

    // Report numbers.
    let mut rep = String::new();
    let per_action = |f: &dyn Fn(usize) -> bool| -> [usize; 3] {
        let mut c = [0; 3];
        for i in 0..n_clips {
            if f(i) {
                c[clips.action[i] as usize] += 1;
            }
        }
        c
    };
    let orig = per_action(&|i| clips.mirrored[i] == 0 && clips.reversed[i] == 0);
    let rev = per_action(&|i| clips.mirrored[i] == 0 && clips.reversed[i] == 1);
    let _ = writeln!(
        rep,
        "files {} (failed/skipped {}), frames at 40 fps {frames_total} ({:.1} min)",
        sources.len(),
        failures.len(),
        frames_total as f64 / 40.0 / 60.0
    );
    let _ = writeln!(
        rep,
        "clips written {n_clips}: originals {n_orig} (loco/sit/lie {orig:?}, of which time-reversed {rev:?}), mirrored {}",
        n_clips - n_orig
    );
    // Unique minutes per action: frames covered by kept (non-reversed, non-mirrored) windows.
    let mut covered: BTreeMap<(i32, i32), BTreeSet<i32>> = BTreeMap::new();
    for i in 0..n_orig {
        if clips.reversed[i] == 0 {
            let e = covered
                .entry((clips.source[i], clips.action[i]))
                .or_default();
            e.extend(clips.start[i]..clips.start[i] + CLIP_LEN as i32);
        }
    }
    let mut minutes = [0f64; 3];
    for ((_, a), fr) in &covered {
        minutes[*a as usize] += fr.len() as f64 / 40.0 / 60.0;
    }
    let _ = writeln!(
        rep,
        "unique minutes covered per action (loco/sit/lie): {:.2} / {:.2} / {:.2}",
        minutes[0], minutes[1], minutes[2]
    );
    let mut split_counts = [[0usize; 3]; 3];
    for i in 0..n_clips {
        split_counts[split[i] as usize][clips.action[i] as usize] += 1;
    }
    let _ = writeln!(
        rep,
        "clips per split (train/val/test) x action (loco/sit/lie): {split_counts:?}"
    );
    let subj: BTreeSet<i32> = clips.subject.iter().copied().collect();
    let _ = writeln!(
        rep,
        "subjects with clips: {subj:?}; test {:?}, val {:?}",
        args.test, args.val
    );
    let _ = writeln!(rep, "dropped windows: {dropped:?}");
    let _ = writeln!(
        rep,
        "mirror check: max |FK(mirrored) - reflected joints| = {mirror_err:.2e} m"
    );
    let _ = writeln!(
        rep,
        "bone direction error (degrees, mean / max over all frames), per our joint's segment:"
    );
    for j in 0..NUM_JOINTS {
        if bone_err[j].n > 0 {
            let _ = writeln!(
                rep,
                "  {:15} {:.4} / {:.4}",
                JOINT_NAMES[j],
                bone_err[j].mean(),
                bone_err[j].max
            );
        }
    }
    let _ = writeln!(
        rep,
        "joint position vs leg-scaled BVH joint, pelvis-relative (m, mean / max):"
    );
    for j in 1..NUM_JOINTS {
        let _ = writeln!(
            rep,
            "  {:15} {:.3} / {:.3}",
            JOINT_NAMES[j],
            pos_err[j].mean(),
            pos_err[j].max
        );
    }
    let mut lf = loco_foot.clone();
    let qs: Vec<f32> = [0.05, 0.25, 0.5, 0.75, 0.9, 0.95, 0.99]
        .iter()
        .map(|&q| quantile(&mut lf, q))
        .collect();
    let frac_5cm =
        loco_foot.iter().filter(|&&h| h < 0.05).count() as f64 / loco_foot.len().max(1) as f64;
    let _ = writeln!(
        rep,
        "locomotion-only sources (flat ground: 'uneven terrain' excluded): per-frame lowest foot joint above its rest height (m), quantiles 5/25/50/75/90/95/99%: {qs:.3?}; frames within 5 cm: {:.1}% of {}",
        100.0 * frac_5cm,
        loco_foot.len()
    );
    for (name, v) in [("ankle", &mut loco_ankle), ("toe base", &mut loco_toe)] {
        let q: Vec<f32> = [0.05, 0.5, 0.9].iter().map(|&q| quantile(v, q)).collect();
        let _ = writeln!(
            rep,
            "  lowest {name} joint above its rest height, quantiles 5/50/90%: {q:.3?}"
        );
    }
    let _ = writeln!(
        rep,
        "left/right: worst ratio |our L ankle - BVH L foot| / |our L ankle - BVH R foot| over {lr_sources} locomotion sources: {:.3} ({})",
        lr_worst.0, lr_worst.1
    );
    let mut ja = jumps_all.clone();
    let _ = writeln!(
        rep,
        "frame-to-frame joint rotation at 40 fps (deg): median {:.2}, 99.9% {:.2}, max {:.1} ({} joint {}); pairs > 30 deg: {}",
        quantile(&mut ja, 0.5),
        quantile(&mut ja, 0.999),
        jump_max.0.to_degrees(),
        jump_max.1,
        JOINT_NAMES[jump_max.2],
        jumps_all.iter().filter(|&&d| d > 30.0).count()
    );
    let _ = writeln!(rep, "  pairs > 30 deg per joint: {jump_joints:?}");
    let _ = writeln!(rep, "  pairs > 30 deg per clip: {jump_clips:?}");
    let _ = writeln!(
        rep,
        "  the BVH's own local rotations, pairs > 30 deg per BVH joint: {bvh_jump_joints:?}"
    );
    let mut contact_by = [Vec::new(), Vec::new(), Vec::new()];
    for i in 0..n_orig {
        contact_by[clips.action[i] as usize].push(clips.contact[i]);
    }
    let _ = writeln!(
        rep,
        "DIMOS contact score per clip, mean per action (loco/sit/lie): {:.3} / {:.3} / {:.3}",
        contact_by[0].iter().sum::<f32>() / contact_by[0].len().max(1) as f32,
        contact_by[1].iter().sum::<f32>() / contact_by[1].len().max(1) as f32,
        contact_by[2].iter().sum::<f32>() / contact_by[2].len().max(1) as f32
    );
    let _ = writeln!(
        rep,
        "time: retarget + windows {t_retarget:.1} s, total {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    print!("{rep}");
    for f in &failures {
        println!("failed: {f}");
    }
    fs::write(out.join("summary.txt"), &rep).context("writing summary.txt")?;

    // meta.json
    let commit = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_else(|| "unknown".into());
    let mut m = String::new();
    let _ = writeln!(
        m,
        "{{\n  \"format\": \"dip-dataset 1\",\n  \"commit\": {},\n  \"seed\": {},\n  \"fps\": {FPS},\n  \"clip_frames\": {CLIP_LEN},\n  \"stride\": {},",
        json_str(&commit),
        args.seed,
        args.stride
    );
    let _ = writeln!(
        m,
        "  \"count\": {n_clips},\n  \"originals\": {n_orig},\n  \"actions\": [\"loco\", \"sit\", \"lie\"],\n  \"splits\": [\"train\", \"val\", \"test\"],"
    );
    let _ = writeln!(
        m,
        "  \"test_subjects\": {:?},\n  \"val_subjects\": {:?},",
        args.test, args.val
    );
    let _ = writeln!(m, "  \"clips_per_split_action\": {split_counts:?},");
    let _ = writeln!(
        m,
        "  \"hints\": {{\"min_frames\": {}, \"max_frames\": {}, \"joints_per_frame\": 1, \"rng\": \"splitmix64(seed ^ clip * 0x9E3779B97F4A7C15)\"}},",
        hint_rule.min_frames, hint_rule.max_frames
    );
    let _ = writeln!(
        m,
        "  \"std_floor\": 0.01,\n  \"canonical\": \"RigidZ of each clip's first frame, xy translation only: pelvis of frame 0 at x = y = 0, facing +y, floor at z = 0\","
    );
    let _ = writeln!(
        m,
        "  \"file\": \"dataset.npz\",\n  \"arrays\": {{\"poses\": [\"<f4\", \"N,160,69\"], \"joints\": [\"<f4\", \"N,160,22,3\"], \"action\": [\"<i4\", \"N\"], \"subject\": [\"<i4\", \"N\"], \"split\": [\"|i1\", \"N\"], \"hint\": [\"<f4\", \"N,160,22,3\"], \"hint_mask\": [\"|u1\", \"N,160,22\"], \"mean\": [\"<f4\", \"69\"], \"std\": [\"<f4\", \"69\"], \"mirrored\": [\"|u1\", \"N\"], \"reversed\": [\"|u1\", \"N\"], \"source\": [\"<i4\", \"N\"], \"start\": [\"<i4\", \"N\"]}},"
    );
    let _ = writeln!(m, "  \"sources\": [");
    for (i, s) in sources.iter().enumerate() {
        let _ = writeln!(
            m,
            "    {{\"path\": {}, \"clip\": {}, \"subject\": {}, \"description\": {}, \"keywords\": {}, \"frames_40fps\": {}, \"skipped_leading_frames\": {}, \"leg_ratio\": {:.4}, \"floor_shift_m\": {:.4}, \"windows\": {}, \"kept\": {}}}{}",
            json_str(&s.path),
            json_str(&s.clip),
            s.subject,
            json_str(&s.description),
            json_str(&format!("{:?}", s.keywords.to_vec())),
            s.frames40,
            s.skipped_frames,
            s.leg_ratio,
            s.floor_shift,
            s.windows,
            s.kept,
            if i + 1 < sources.len() { "," } else { "" }
        );
    }
    let _ = writeln!(
        m,
        "  ],\n  \"failures\": [{}]\n}}",
        failures
            .iter()
            .map(|f| json_str(f))
            .collect::<Vec<_>>()
            .join(", ")
    );
    fs::write(out.join("meta.json"), m).context("writing meta.json")?;

    // Plots.
    if let Some(pd) = &args.plots {
        fs::create_dir_all(pd)?;
        let by_action = |v: &[f32], per: usize| -> Vec<Series> {
            (0..3)
                .map(|a| Series {
                    label: ACTIONS[a].to_uppercase(),
                    values: (0..n_orig)
                        .filter(|&i| clips.action[i] as usize == a && clips.reversed[i] == 0)
                        .flat_map(|i| v[i * per..(i + 1) * per].iter().map(|&x| f64::from(x)))
                        .collect(),
                })
                .collect()
        };
        plot::bar_chart(
            "MINUTES PER ACTION (UNIQUE, BEFORE MIRRORING)",
            "MIN",
            &["LOCO", "SIT", "LIE"],
            &[Series {
                label: "MIN".into(),
                values: minutes.to_vec(),
            }],
        )
        .save_png(&pd.join("minutes_per_action.png"))?;
        plot::bar_chart(
            "CLIPS PER SPLIT (MIRRORED INCLUDED)",
            "CLIPS",
            &["TRAIN", "VAL", "TEST"],
            &(0..3)
                .map(|a| Series {
                    label: ACTIONS[a].to_uppercase(),
                    values: (0..3).map(|s| split_counts[s][a] as f64).collect(),
                })
                .collect::<Vec<_>>(),
        )
        .save_png(&pd.join("clips_per_split.png"))?;
        plot::histogram(
            "PELVIS HEIGHT PER FRAME",
            "PELVIS HEIGHT (M)",
            &by_action(&clips.pelvis_h, CLIP_LEN),
            40,
            0.0,
            1.2,
        )
        .save_png(&pd.join("pelvis_height.png"))?;
        plot::histogram(
            "PELVIS HORIZONTAL SPEED PER FRAME",
            "SPEED (M/S)",
            &by_action(&clips.speed, CLIP_LEN),
            40,
            0.0,
            3.0,
        )
        .save_png(&pd.join("pelvis_speed.png"))?;
        plot::histogram(
            "DIMOS FOOT CONTACT SCORE PER CLIP",
            "CONTACT SCORE",
            &by_action(&clips.contact, 1),
            20,
            0.0,
            1.0,
        )
        .save_png(&pd.join("foot_contact.png"))?;
        plot::histogram(
            "LOWEST FOOT JOINT ABOVE REST, FLAT WALKS",
            "HEIGHT (M)",
            &[Series {
                label: "LOCO".into(),
                values: loco_foot.iter().map(|&x| f64::from(x)).collect(),
            }],
            40,
            0.0,
            0.4,
        )
        .save_png(&pd.join("foot_height_loco.png"))?;
    }
    println!(
        "wrote {} ({n_clips} clips) in {:.1} s",
        out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
