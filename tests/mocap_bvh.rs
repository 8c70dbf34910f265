//! BVH reader and BVH forward kinematics: malformed inputs (fixtures in tests/fixtures/bvh/
//! and inline strings) and the real CMU files in ../shared/data/mocap/cmu.
//!
//! The real-data tests look for `shared/data/mocap/cmu` in the ancestors of the crate root
//! (a checkout at X/dip finds X/shared/data; a worktree at X/wt/name finds it too), or in
//! `$DIP_DATA_DIR/mocap/cmu`; when it is missing they print a note and pass.

use std::path::{Path, PathBuf};
use std::time::Instant;

use dip::mocap::bvh::{Bvh, BvhError, BvhLimits, BvhReader, Channel};
use dip::mocap::euler::{
    CMU_METRES_PER_UNIT, bvh_world_end_sites, bvh_world_joints, euler_to_quat, joint_translation,
};
use glam::{Quat, Vec3};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/bvh")
        .join(name)
}

/// Parses a fixture that must fail; checks the message names the file and the line.
fn fixture_err(name: &str, line: usize) -> BvhError {
    let path = fixture(name);
    let e = Bvh::from_path(&path).expect_err("malformed fixture must not parse");
    let msg = e.to_string();
    assert!(msg.contains(name), "message does not name the file: {msg}");
    assert!(
        msg.contains(&format!(":{line}: ")),
        "message does not name line {line}: {msg}"
    );
    assert_eq!(e.line(), line, "{msg}");
    assert_eq!(e.file(), path.display().to_string());
    e
}

/// Parses an inline string that must fail; checks `<memory>:line:` is in the message.
fn inline_err(s: &str, line: usize) -> BvhError {
    let e = Bvh::from_bytes(s.as_bytes()).expect_err("malformed input must not parse");
    let msg = e.to_string();
    assert!(
        msg.starts_with(&format!("<memory>:{line}: ")),
        "expected '<memory>:{line}:' in: {msg}"
    );
    e
}

fn valid_text() -> String {
    std::fs::read_to_string(fixture("valid_small.bvh")).expect("valid fixture readable")
}

/// Replaces 1-based line `n` of the valid fixture.
fn with_line(n: usize, text: &str) -> String {
    let mut lines: Vec<String> = valid_text().lines().map(str::to_owned).collect();
    lines[n - 1] = text.to_owned();
    lines.join("\n") + "\n"
}

#[test]
fn valid_fixture_parses() {
    let b = Bvh::from_path(fixture("valid_small.bvh")).expect("valid fixture parses");
    assert_eq!(b.joints().len(), 2);
    assert_eq!(b.n_channels(), 9);
    assert_eq!(b.n_frames(), 3);
    assert_eq!(b.data().len(), 27);
    assert_eq!(b.frame(2).map(|f| f[0]), Some(0.3));
}

#[test]
fn truncated_frames_are_reported_at_the_last_line() {
    let e = fixture_err("truncated_frames.bvh", 20);
    assert!(matches!(e, BvhError::Truncated { .. }), "{e}");
    assert!(e.to_string().contains("declares 3 frames"), "{e}");
}

#[test]
fn truncated_hierarchy_is_reported() {
    let e = fixture_err("truncated_hierarchy.bvh", 9);
    assert!(matches!(e, BvhError::Truncated { .. }), "{e}");
    assert!(e.to_string().contains("unclosed"), "{e}");
    // Cut inside an OFFSET, inside CHANNELS, after MOTION.
    let t = valid_text();
    let cut = &t[..t.find("-1.7").expect("offset present")];
    assert!(matches!(inline_err(cut, 8), BvhError::Truncated { .. }));
    let cut = &t[..t
        .find("Yrotation Xrotation\n    End")
        .expect("channels present")];
    assert!(matches!(inline_err(cut, 9), BvhError::Truncated { .. }));
    let cut = &t[..t.find("Frames").expect("frames present")];
    assert!(matches!(inline_err(cut, 16), BvhError::Truncated { .. }));
    assert!(matches!(inline_err("", 1), BvhError::Truncated { .. }));
}

#[test]
fn wrong_value_count_on_a_frame_line_is_reported() {
    let e = fixture_err("wrong_channel_count.bvh", 20);
    match e {
        BvhError::ChannelCount {
            frame,
            found,
            expected,
            ..
        } => assert_eq!((frame, found, expected), (1, 8, 9)),
        other => panic!("wrong variant: {other}"),
    }
    let s = with_line(21, "0.3 17.2 -2.2 2 0 0 12 -5 2 7");
    assert!(matches!(
        inline_err(&s, 21),
        BvhError::ChannelCount { found: 10, .. }
    ));
}

#[test]
fn unknown_channel_names_are_reported() {
    let e = fixture_err("unknown_channel.bvh", 9);
    match &e {
        BvhError::UnknownChannel { name, .. } => assert_eq!(name, "Wrotation"),
        other => panic!("wrong variant: {other}"),
    }
}

#[test]
fn nan_and_infinite_values_are_rejected() {
    let e = fixture_err("nan_value.bvh", 21);
    assert!(matches!(e, BvhError::NonFinite { .. }), "{e}");
    assert!(e.to_string().contains("frame 2"), "{e}");
    for bad in ["inf", "-infinity", "1e39", "NaN"] {
        let s = with_line(19, &format!("0.1 17.0 -2.0 0 {bad} 0 10 -5 2"));
        assert!(
            matches!(inline_err(&s, 19), BvhError::NonFinite { .. }),
            "{bad}"
        );
    }
    let s = with_line(8, "    OFFSET 1.5 nan 0.7");
    assert!(matches!(inline_err(&s, 8), BvhError::NonFinite { .. }));
}

#[test]
fn non_numeric_tokens_are_rejected() {
    let e = fixture_err("non_numeric.bvh", 19);
    match &e {
        BvhError::NotANumber { token, .. } => assert_eq!(token, "abc"),
        other => panic!("wrong variant: {other}"),
    }
    let s = with_line(20, "0.2 17.1 -2.1 1 0 0 11 -5 2,0");
    assert!(matches!(inline_err(&s, 20), BvhError::NotANumber { .. }));
    let s = with_line(8, "    OFFSET 1.5 x 0.7");
    assert!(matches!(inline_err(&s, 8), BvhError::NotANumber { .. }));
    let mut bytes = with_line(19, "0.1 17.0 -2.0 0 0 0 10 -5 2").into_bytes();
    let at = bytes.len() - 3;
    bytes[at] = 0xFF; // invalid UTF-8 inside the last frame's values
    let e = Bvh::from_bytes(&bytes).expect_err("invalid utf-8 must not parse");
    assert!(matches!(e, BvhError::NotANumber { line: 21, .. }), "{e}");
}

#[test]
fn bad_channels_counts_are_rejected() {
    let e = fixture_err("bad_channels_count.bvh", 5);
    assert!(matches!(e, BvhError::BadChannelCount { .. }), "{e}");
    for bad in ["-1", "three", "2.5", "99999999999999999999"] {
        let s = with_line(
            9,
            &format!("    CHANNELS {bad} Zrotation Yrotation Xrotation"),
        );
        assert!(
            matches!(inline_err(&s, 9), BvhError::BadChannelCount { .. }),
            "{bad}"
        );
    }
    // Declares more names than it lists (the next line's keyword is reached).
    let s = with_line(9, "    CHANNELS 4 Zrotation Yrotation Xrotation");
    assert!(matches!(
        inline_err(&s, 9),
        BvhError::BadChannelCount { .. }
    ));
    // Lists more names than it declares.
    let s = with_line(9, "    CHANNELS 2 Zrotation Yrotation Xrotation");
    assert!(matches!(
        inline_err(&s, 9),
        BvhError::BadChannelCount { .. }
    ));
    // A duplicate channel is a structural error on its line.
    let s = with_line(9, "    CHANNELS 3 Zrotation Yrotation Zrotation");
    assert!(matches!(inline_err(&s, 9), BvhError::Syntax { .. }));
}

#[test]
fn unbalanced_braces_are_rejected() {
    let e = fixture_err("unbalanced_braces.bvh", 16);
    assert!(matches!(e, BvhError::UnbalancedBraces { .. }), "{e}");
    // Missing '}' before MOTION.
    let t = valid_text().replacen("}\nMOTION", "MOTION", 1);
    assert!(matches!(
        inline_err(&t, 15),
        BvhError::UnbalancedBraces { .. }
    ));
    // Missing '{' after a joint name.
    let s = with_line(7, "");
    assert!(matches!(
        inline_err(&s, 8),
        BvhError::UnbalancedBraces { .. }
    ));
    // A stray '{'.
    let s = with_line(7, "  { {");
    assert!(matches!(
        inline_err(&s, 7),
        BvhError::UnbalancedBraces { .. }
    ));
}

#[test]
fn missing_motion_is_rejected() {
    let e = fixture_err("missing_motion.bvh", 15);
    assert!(matches!(e, BvhError::MissingMotion { .. }), "{e}");
    let s = valid_text().replace("MOTION", "MOTIONS");
    assert!(matches!(inline_err(&s, 16), BvhError::MissingMotion { .. }));
}

#[test]
fn zero_and_negative_frame_times_are_rejected() {
    let e = fixture_err("zero_frame_time.bvh", 18);
    assert!(matches!(e, BvhError::BadFrameTime { .. }), "{e}");
    let s = with_line(18, "Frame Time: -0.01");
    assert!(matches!(inline_err(&s, 18), BvhError::BadFrameTime { .. }));
    let s = with_line(18, "Frame Time: inf");
    assert!(matches!(inline_err(&s, 18), BvhError::NonFinite { .. }));
    let s = with_line(17, "Frames: -3");
    assert!(matches!(inline_err(&s, 17), BvhError::BadFrameCount { .. }));
}

#[test]
fn absurd_sizes_are_capped_before_allocation() {
    let e = fixture_err("absurd_frames.bvh", 17);
    assert!(matches!(e, BvhError::TooLarge { .. }), "{e}");
    // Frames x channels over the value cap.
    let lim = BvhLimits {
        max_values: 20,
        ..BvhLimits::default()
    };
    let e = Bvh::from_reader_with_limits(valid_text().as_bytes(), "lim.bvh", lim)
        .expect_err("27 values > 20");
    assert!(matches!(e, BvhError::TooLarge { line: 17, .. }), "{e}");
    // A hostile hierarchy of 2000 nested joints hits the default joint cap (1024).
    let mut s = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n");
    for i in 0..2000 {
        s.push_str(&format!("JOINT j{i}\n{{\nOFFSET 0 1 0\n"));
    }
    let e = Bvh::from_bytes(s.as_bytes()).expect_err("too many joints");
    assert!(matches!(e, BvhError::TooLarge { .. }), "{e}");
    assert!(e.to_string().starts_with("<memory>:"), "{e}");
    // A huge declared frame count within the cap on a tiny input: truncated, no OOM.
    let s = with_line(17, "Frames: 1000000");
    assert!(matches!(inline_err(&s, 21), BvhError::Truncated { .. }));
}

#[test]
fn data_after_the_declared_frames_is_rejected() {
    let s = valid_text() + "\n0.4 17.3 -2.3 3 0 0 13 -5 2\n";
    assert!(matches!(inline_err(&s, 23), BvhError::TrailingData { .. }));
}

#[test]
fn missing_file_error_names_the_path() {
    let e = Bvh::from_path(fixture("no_such_file.bvh")).expect_err("missing file");
    assert!(matches!(e, BvhError::Io { .. }));
    assert!(e.to_string().contains("no_such_file.bvh"), "{e}");
}

// ---------------------------------------------------------------- real CMU data

fn cmu_dir() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("DIP_DATA_DIR") {
        let p = PathBuf::from(d).join("mocap/cmu");
        if p.is_dir() {
            return Some(p);
        }
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for anc in root.ancestors().skip(1) {
        let p = anc.join("shared/data/mocap/cmu");
        if p.is_dir() {
            return Some(p);
        }
    }
    println!("note: shared/data/mocap/cmu not found above {root:?}; real-data test skipped");
    None
}

fn all_bvh_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            all_bvh_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "bvh") {
            out.push(p);
        }
    }
}

/// The CMU skeleton: 31 joints, 96 channels, root XYZ position + ZYX rotation, ZYX elsewhere.
fn assert_cmu_skeleton(b: &Bvh) {
    use Channel::*;
    assert_eq!(b.joints().len(), 31, "{}", b.source());
    assert_eq!(b.n_channels(), 96, "{}", b.source());
    assert_eq!(b.data().len(), b.n_frames() * 96);
    let names: Vec<&str> = b.joints()[..4].iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, ["Hips", "LHipJoint", "LeftUpLeg", "LeftLeg"]);
    assert_eq!(
        b.joints()[0].channels,
        [
            Xposition, Yposition, Zposition, Zrotation, Yrotation, Xrotation
        ]
    );
    for j in &b.joints()[1..] {
        assert_eq!(j.channels, [Zrotation, Yrotation, Xrotation], "{}", j.name);
        assert!(
            j.parent
                .is_some_and(|p| p < b.joint_index(&j.name).unwrap_or(0))
        );
    }
}

#[test]
fn parses_a_few_real_cmu_files() {
    let Some(dir) = cmu_dir() else { return };
    for (rel, frames, fps) in [
        ("bvh/02/02_01.bvh", 344, 120.0),
        ("bvh_from_amc/105/105_31.bvh", 1992, 120.0),
        ("bvh_30fps/13_01.bvh", 579, 30.0),
    ] {
        let b = Bvh::from_path(dir.join(rel)).expect("real file parses");
        assert_cmu_skeleton(&b);
        assert_eq!(b.n_frames(), frames, "{rel}");
        assert!((1.0 / b.frame_time() - fps).abs() < 0.01, "{rel}");
        assert!(b.data().iter().all(|v| v.is_finite()));
        // Streaming gives the same frames as the whole-file reader.
        let f = std::fs::File::open(dir.join(rel)).expect("open");
        let mut r = BvhReader::new(std::io::BufReader::new(f), rel).expect("header");
        let mut i = 0;
        while let Some(fr) = r.next_frame().expect("frame") {
            assert_eq!(Some(fr), b.frame(i));
            i += 1;
        }
        assert_eq!(i, frames);
    }
}

/// Every real file (about 180 files, 126 MB). Prints the count, MB and time.
#[test]
fn parses_every_real_cmu_file() {
    let Some(dir) = cmu_dir() else { return };
    let mut files = Vec::new();
    for sub in ["bvh", "bvh_from_amc", "bvh_30fps"] {
        all_bvh_files(&dir.join(sub), &mut files);
    }
    assert!(files.len() > 100, "only {} files found", files.len());
    let t0 = Instant::now();
    let (mut bytes, mut frames) = (0u64, 0usize);
    for p in &files {
        let b = Bvh::from_path(p).unwrap_or_else(|e| panic!("{e}"));
        assert_cmu_skeleton(&b);
        // cgspeed files (bvh/, bvh_30fps/) start with the added T-pose; AMC conversions don't.
        let cgspeed = !p.to_string_lossy().contains("bvh_from_amc");
        assert_eq!(
            b.leading_tpose_frames(),
            usize::from(cgspeed),
            "{}",
            p.display()
        );
        assert!(!b.is_cgspeed_tpose(1), "{}", p.display());
        bytes += std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
        frames += b.n_frames();
    }
    let s = t0.elapsed().as_secs_f64();
    println!(
        "parsed {} files, {frames} frames, {:.1} MB in {s:.2} s ({:.1} MB/s)",
        files.len(),
        bytes as f64 / 1e6,
        bytes as f64 / 1e6 / s
    );
}

/// World joints of a frame in metres.
fn joints_m(b: &Bvh, f: usize) -> Vec<Vec3> {
    bvh_world_joints(b, f)
        .expect("frame in range")
        .into_iter()
        .map(|p| p * CMU_METRES_PER_UNIT)
        .collect()
}

fn idx(b: &Bvh, name: &str) -> usize {
    b.joint_index(name)
        .unwrap_or_else(|| panic!("joint {name} missing"))
}

#[test]
fn cgspeed_tpose_frame_has_sideways_arms_vertical_legs_and_adult_size() {
    let Some(dir) = cmu_dir() else { return };
    let b = Bvh::from_path(dir.join("bvh/02/02_01.bvh")).expect("parses");
    let p = joints_m(&b, 0);
    let ends = bvh_world_end_sites(&b, 0).expect("frame 0");
    let (la, lh) = (idx(&b, "LeftArm"), idx(&b, "LeftHand"));
    let (ra, rh) = (idx(&b, "RightArm"), idx(&b, "RightHand"));
    // cgspeed "T-pose" frame: LeftArm Zrotation -8, RightArm +8, every other arm angle 0,
    // and the forearm/hand offsets lie along the bone's x axis: each arm points out
    // sideways, 8 degrees below horizontal (hand-computed from the frame's channels).
    for (arm, hand, side) in [(la, lh, 1.0f32), (ra, rh, -1.0)] {
        let d = p[hand] - p[arm];
        let elev = d.y.atan2(d.x.hypot(d.z)).to_degrees();
        assert!((elev + 8.0).abs() < 0.05, "arm elevation {elev}");
        assert!(
            d.x * side > 0.9 * d.length(),
            "arm points along {side} x: {d}"
        );
    }
    // LeftUpLeg/RightUpLeg Zrotation -21/+21 bring the splayed rest legs near vertical.
    for (up, foot) in [("LeftUpLeg", "LeftFoot"), ("RightUpLeg", "RightFoot")] {
        let d = p[idx(&b, foot)] - p[idx(&b, up)];
        let tilt = d.x.hypot(d.z).atan2(-d.y).to_degrees();
        assert!(tilt < 3.0, "{up} tilt {tilt}");
    }
    // Size: with 0.056444 m per unit the leg (hip to ankle: thigh + shank offsets) is an
    // adult's; Drillis & Contini's proportions (thigh 0.245 H, shank 0.246 H) give the
    // stature. The CMU Head End Site sits below the top of the head, so the floor-to-head-end
    // span is shorter than the stature; it is checked for a plausible range and printed.
    let leg = (p[idx(&b, "LeftLeg")] - p[idx(&b, "LeftUpLeg")]).length()
        + (p[idx(&b, "LeftFoot")] - p[idx(&b, "LeftLeg")]).length();
    let stature = leg / 0.491;
    let head = ends[idx(&b, "Head")].expect("head end site") * CMU_METRES_PER_UNIT;
    let toe_l = ends[idx(&b, "LeftToeBase")].expect("toe") * CMU_METRES_PER_UNIT;
    let toe_r = ends[idx(&b, "RightToeBase")].expect("toe") * CMU_METRES_PER_UNIT;
    let floor = toe_l.y.min(toe_r.y).min(p[idx(&b, "LeftFoot")].y);
    let span = head.y - floor;
    println!(
        "02_01 T-pose: hip-ankle leg {leg:.3} m, stature from leg {stature:.2} m, \
         floor to Head End Site {span:.3} m"
    );
    assert!((1.6..1.85).contains(&stature), "stature {stature}");
    assert!((1.35..1.65).contains(&span), "head end height {span}");
}

/// FK with the rotation channels composed in listed order (`reverse = false`, the BVH
/// convention) or in reversed order, written independently of `bvh_world_joints`.
fn fk(b: &Bvh, f: usize, reverse: bool) -> Vec<Vec3> {
    let vals = b.frame(f).expect("frame");
    let mut world: Vec<(Quat, Vec3)> = Vec::new();
    for j in b.joints() {
        let v = &vals[j.first_channel..j.first_channel + j.channels.len()];
        let (mut ch, mut vv) = (j.channels.clone(), v.to_vec());
        if reverse {
            ch.reverse();
            vv.reverse();
        }
        let r = euler_to_quat(&ch, &vv);
        let t = joint_translation(j, v);
        let (pr, pt) = j.parent.map_or((Quat::IDENTITY, Vec3::ZERO), |p| world[p]);
        world.push((pr * r, pt + pr * t));
    }
    world
        .into_iter()
        .map(|(_, p)| p * CMU_METRES_PER_UNIT)
        .collect()
}

/// Median horizontal speed (m/s) of the ankles over frame pairs where the ankle is within
/// 2 cm of its lowest height in the clip (stance): near zero when the FK is right.
fn stance_foot_speed(b: &Bvh, reverse: bool) -> f32 {
    let feet = [idx(b, "LeftFoot"), idx(b, "RightFoot")];
    let frames: Vec<Vec<Vec3>> = (1..b.n_frames()).map(|f| fk(b, f, reverse)).collect();
    let mut speeds = Vec::new();
    for &foot in &feet {
        let low = frames
            .iter()
            .map(|p| p[foot].y)
            .fold(f32::INFINITY, f32::min);
        for w in frames.windows(2) {
            if w[0][foot].y < low + 0.02 && w[1][foot].y < low + 0.02 {
                let d = w[1][foot] - w[0][foot];
                speeds.push(Vec3::new(d.x, 0.0, d.z).length() / b.frame_time());
            }
        }
    }
    speeds.sort_by(f32::total_cmp);
    speeds
        .get(speeds.len() / 2)
        .copied()
        .unwrap_or(f32::INFINITY)
}

#[test]
fn walking_feet_stay_near_the_floor() {
    let Some(dir) = cmu_dir() else { return };
    let b = Bvh::from_path(dir.join("bvh/02/02_01.bvh")).expect("parses");
    let (lf, rf) = (idx(&b, "LeftToeBase"), idx(&b, "RightToeBase"));
    let (mut lows, mut hips) = (Vec::new(), Vec::new());
    for f in 1..b.n_frames() {
        // frame 0 is the cgspeed T-pose
        let p = joints_m(&b, f);
        let q = fk(&b, f, false);
        assert!(
            p.iter().zip(&q).all(|(a, b)| (*a - *b).length() < 1e-5),
            "independent FK agrees"
        );
        lows.push(p[lf].y.min(p[rf].y));
        hips.push(p[0].y);
    }
    lows.sort_by(f32::total_cmp);
    let q = |v: &[f32], x: f32| v[((v.len() - 1) as f32 * x) as usize];
    println!(
        "02_01 lowest toe height (m): min {:.3} p5 {:.3} median {:.3} p95 {:.3} max {:.3}",
        lows[0],
        q(&lows, 0.05),
        q(&lows, 0.5),
        q(&lows, 0.95),
        lows[lows.len() - 1]
    );
    // One foot is always on the floor while walking: the lower toe stays within a few cm.
    assert!(q(&lows, 0.95) - q(&lows, 0.05) < 0.06);
    assert!(lows[lows.len() - 1] - lows[0] < 0.10);
    // The pelvis is far above the feet (~0.9-1.0 m).
    let hip = hips.iter().sum::<f32>() / hips.len() as f32;
    let floor = q(&lows, 0.5);
    assert!(
        (0.8..1.1).contains(&(hip - floor)),
        "pelvis height {}",
        hip - floor
    );
}

#[test]
fn listed_order_keeps_walking_feet_still_reversed_does_not() {
    let Some(dir) = cmu_dir() else { return };
    // A cgspeed walk (frame 0 skipped inside fk users) and an AMC-converted clip whose root
    // rotations sit near 180 degrees.
    for rel in ["bvh/02/02_01.bvh", "bvh_from_amc/105/105_31.bvh"] {
        let b = Bvh::from_path(dir.join(rel)).expect("parses");
        let listed = stance_foot_speed(&b, false);
        let reversed = stance_foot_speed(&b, true);
        println!(
            "{rel} median stance ankle speed: listed order {listed:.3} m/s, reversed {reversed:.3} m/s"
        );
        assert!(listed < 0.2, "{rel}: listed {listed}");
        assert!(
            listed < 0.5 * reversed,
            "{rel}: listed {listed} reversed {reversed}"
        );
    }
}

/// Parse speed from memory on the largest cgspeed file (prints MB/s; timing is reported,
/// not asserted). Run: `cargo test -p dip --test mocap_bvh --release -- --ignored --nocapture speed`.
#[test]
#[ignore = "timing report, not a check"]
fn bvh_parse_speed_on_a_real_file() {
    let Some(dir) = cmu_dir() else { return };
    let path = dir.join("bvh/01/01_06.bvh");
    let bytes = std::fs::read(&path).expect("read");
    let reps = 5;
    let t0 = Instant::now();
    let mut frames = 0;
    for _ in 0..reps {
        frames += Bvh::from_bytes(&bytes).expect("parses").n_frames();
    }
    let s = t0.elapsed().as_secs_f64() / reps as f64;
    println!(
        "01_06.bvh: {:.2} MB, {} frames, {:.1} ms per parse, {:.1} MB/s",
        bytes.len() as f64 / 1e6,
        frames / reps,
        s * 1e3,
        bytes.len() as f64 / 1e6 / s
    );
}

// ---------------------------------------------------------------- index and resampling

use dip::mocap::index::{Action, read_clips_csv, read_cmu_index};
use dip::mocap::resample::RotationClip;

#[test]
fn real_cmu_index_labels_known_clips() {
    let Some(dir) = cmu_dir() else { return };
    let idx = read_cmu_index(dir.join("cmu-index.tsv")).expect("index parses");
    assert!(idx.len() > 2000, "{} entries", idx.len());
    let find = |c: &str| {
        idx.iter()
            .find(|e| e.clip == c)
            .unwrap_or_else(|| panic!("{c} missing"))
    };
    assert_eq!(find("02_01").actions().to_vec(), [Action::Locomotion]);
    assert_eq!(find("111_06").actions().to_vec(), [Action::Lie]); // Get up from floor
    assert!(find("77_16").actions().contains(Action::Lie)); // laying down, getting up
    assert!(find("79_17").actions().is_empty()); // playing violin
    let count = |a: Action| idx.iter().filter(|e| e.actions().contains(a)).count();
    println!(
        "cmu-index.tsv: {} clips; locomotion {}, sit {}, lie {}, unlabelled {}",
        idx.len(),
        count(Action::Locomotion),
        count(Action::Sit),
        count(Action::Lie),
        idx.iter().filter(|e| e.actions().is_empty()).count()
    );
}

#[test]
fn clips_tables_match_the_bvh_headers() {
    let Some(dir) = cmu_dir() else { return };
    let mut rows = read_clips_csv(dir.join("clips.csv")).expect("clips.csv parses");
    let n120 = rows.len();
    rows.extend(read_clips_csv(dir.join("bvh_30fps/clips.csv")).expect("30fps table parses"));
    assert!(n120 > 100 && rows.len() > n120);
    for r in &rows {
        let f = std::fs::File::open(dir.join(&r.path)).expect("listed file exists");
        let rd = BvhReader::new(std::io::BufReader::new(f), &r.path).expect("header parses");
        assert_eq!(rd.header().n_frames(), r.frames, "{}", r.path);
        assert!(
            (rd.header().frame_time() - r.frame_time).abs() < 1e-6,
            "{}",
            r.path
        );
    }
}

/// bvh_30fps/77_08: LeftArm Xrotation wraps by ~347 degrees between two frames, a small
/// real rotation; resampled 30 -> 40 fps through quaternions, no step is larger than the
/// largest source step (an Euler lerp would swing the arm through ~170 degrees).
#[test]
fn resampling_a_30fps_clip_to_40fps_has_no_euler_wrap_jump() {
    let Some(dir) = cmu_dir() else { return };
    let b = Bvh::from_path(dir.join("bvh_30fps/77_08.bvh")).expect("parses");
    let arm = idx(&b, "LeftArm");
    let xc = b.joints()[arm].first_channel + 2; // Zrotation Yrotation Xrotation
    let euler_jump = (2..b.n_frames())
        .map(|f| (b.data()[f * 96 + xc] - b.data()[(f - 1) * 96 + xc]).abs())
        .fold(0.0f32, f32::max);
    assert!(euler_jump > 300.0, "the clip's wrap is gone: {euler_jump}");
    let src = RotationClip::from_bvh(&b, 1); // frame 0 is the T-pose
    assert_eq!(src.n_frames(), b.n_frames() - 1);
    let step = |c: &RotationClip, j: usize| {
        (1..c.n_frames())
            .map(|f| {
                let (a, q) = (
                    c.rotations[(f - 1) * c.n_joints + j],
                    c.rotations[f * c.n_joints + j],
                );
                2.0 * a.dot(q).abs().min(1.0).acos().to_degrees()
            })
            .fold(0.0f32, f32::max)
    };
    let src_step = step(&src, arm);
    let out = src.resample(1.0 / 40.0).expect("resamples");
    let expect = ((src.n_frames() - 1) as f64 * src.frame_time * 40.0 + 1e-6).floor() as usize + 1;
    assert_eq!(out.n_frames(), expect);
    let out_step = step(&out, arm);
    println!(
        "77_08 LeftArm: Euler jump {euler_jump:.1} deg; largest quaternion step {src_step:.1} deg at 30 fps, {out_step:.1} deg at 40 fps"
    );
    assert!(src_step < 40.0, "{src_step}");
    assert!(out_step <= src_step + 1e-3);
    // Every 4th output frame (multiples of 0.1 s) lands on a source frame (3 frames at 30 fps).
    for k in (0..out.n_frames()).step_by(4) {
        let s = k / 4 * 3;
        for j in 0..b.joints().len() {
            let (a, q) = (out.rotations[k * 31 + j], src.rotations[s * 31 + j]);
            assert!(
                (a - q).length().min((a + q).length()) < 1e-4,
                "frame {k} joint {j}"
            );
        }
    }
}
