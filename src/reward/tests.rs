//! Tests of the rewards on the shipped body and analytic scenes.

use glam::{Vec2, Vec3};

use super::field::SceneField;
use super::*;
use crate::body::fk::TRANS_OFFSET;

/// Small deterministic RNG (xorshift64*), uniform in [-1, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let v = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 40;
        (v as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

/// The floor plane `z = h` and nothing else.
struct Floor(f32);
impl SceneField for Floor {
    fn sdf(&self, p: Vec3) -> f32 {
        p.z - self.0
    }
    fn sdf_grad(&self, p: Vec3) -> (f32, Vec3) {
        (p.z - self.0, Vec3::Z)
    }
    fn floor_height(&self) -> f32 {
        self.0
    }
}

/// A sphere obstacle over the floor `z = 0` (the field models only the sphere).
struct Sphere {
    c: Vec3,
    r: f32,
}
impl SceneField for Sphere {
    fn sdf(&self, p: Vec3) -> f32 {
        (p - self.c).length() - self.r
    }
    fn sdf_grad(&self, p: Vec3) -> (f32, Vec3) {
        let v = p - self.c;
        (v.length() - self.r, terms::safe_dir3(v))
    }
    fn floor_height(&self) -> f32 {
        0.0
    }
}

/// An axis-aligned box obstacle (a wall, a bed) over the floor `z = 0`.
struct BoxField {
    c: Vec3,
    half: Vec3,
}
impl SceneField for BoxField {
    fn sdf(&self, p: Vec3) -> f32 {
        self.sdf_grad(p).0
    }
    fn sdf_grad(&self, p: Vec3) -> (f32, Vec3) {
        let rel = p - self.c;
        let q = rel.abs() - self.half;
        let s = rel.signum();
        if q.max_element() > 0.0 {
            let o = q.max(Vec3::ZERO);
            (o.length(), terms::safe_dir3(o) * s)
        } else {
            // Inside: distance to the nearest face.
            let m = q.max_element();
            let g = if q.x == m {
                Vec3::X * s.x
            } else if q.y == m {
                Vec3::Y * s.y
            } else {
                Vec3::Z * s.z
            };
            (m, g)
        }
    }
    fn floor_height(&self) -> f32 {
        0.0
    }
}

fn body() -> &'static BodyModel {
    BodyModel::embedded()
}

fn rewards(weights: RewardWeights) -> Rewards {
    Rewards::new(body(), weights).expect("shipped body has the contact sets")
}

fn only(f: impl FnOnce(&mut RewardWeights)) -> RewardWeights {
    let mut w = RewardWeights::ZERO;
    f(&mut w);
    w
}

/// `frames` frames: random rotations of amplitude `scale` (fresh per frame when `noisy`, else
/// one random pose held), translation `trans(f)`.
fn clip(
    rng: &mut Rng,
    frames: usize,
    scale: f32,
    noisy: bool,
    trans: impl Fn(usize) -> Vec3,
) -> Vec<f32> {
    let mut base = [0.0f32; POSE_DIM];
    for v in base.iter_mut().take(TRANS_OFFSET) {
        *v = scale * rng.next();
    }
    let mut out = Vec::with_capacity(frames * POSE_DIM);
    for f in 0..frames {
        let t = trans(f);
        for (d, b) in base.iter().enumerate() {
            let v = if d >= TRANS_OFFSET {
                t[d - TRANS_OFFSET]
            } else if noisy {
                b + scale * rng.next()
            } else {
                *b
            };
            out.push(v);
        }
    }
    out
}

fn rest_clip(frames: usize, trans: impl Fn(usize) -> Vec3) -> Vec<f32> {
    let mut rng = Rng(1);
    clip(&mut rng, frames, 0.0, false, trans)
}

fn total<F: SceneField>(r: &Rewards, poses: &[f32], task: &RewardTask<'_>, scene: &F) -> f64 {
    let mut s = RewardScratch::new(r, poses.len() / POSE_DIM);
    r.evaluate(poses, task, scene, &mut s, None).total as f64
}

/// Central differences (`h = 1e-3`) of the weighted total through poses -> FK -> term, on
/// every pose dimension, against the analytic gradient. Returns the breakdown at `poses`.
///
/// The terms are sums of hinges and minima, so a step of `h` can cross a kink (a hinge
/// switching on, the arg-min changing), where the central difference is not a derivative.
/// Each dimension must match to 2% (relative to the larger of its value and a tenth of the
/// RMS gradient) unless its one-sided differences disagree (a kink inside `[-h, h]`); at most
/// 1% of the dimensions may be such mismatching kinks, and the whole finite-difference
/// vector must point the analytic gradient's way (cosine > 0.999). Smaller steps drown in
/// the f32 rounding of FK (measured: at `h = 1e-4` up to a quarter of the dimensions are off).
fn check_gradient<F: SceneField>(
    r: &Rewards,
    poses: &[f32],
    task: &RewardTask<'_>,
    scene: &F,
    label: &str,
) -> RewardBreakdown {
    let mut s = RewardScratch::new(r, poses.len() / POSE_DIM);
    let mut an = vec![0.0f32; poses.len()];
    let b = r.evaluate(poses, task, scene, &mut s, Some(&mut an));
    assert!(b.total > 0.0, "{label}: term inactive ({b:?})");
    let rms = (an.iter().map(|g| (*g as f64).powi(2)).sum::<f64>() / an.len() as f64).sqrt();
    assert!(rms > 0.0, "{label}: zero gradient");
    let h = 1e-3f32;
    let hd = h as f64;
    let l0 = total(r, poses, task, scene);
    let mut p = poses.to_vec();
    let (mut bad, mut kinks) = (Vec::new(), 0usize);
    let (mut dot, mut nfd) = (0.0f64, 0.0f64);
    for i in 0..poses.len() {
        p[i] = poses[i] + h;
        let lp = total(r, &p, task, scene);
        p[i] = poses[i] - h;
        let lm = total(r, &p, task, scene);
        p[i] = poses[i];
        let fd = (lp - lm) / (2.0 * hd);
        dot += fd * an[i] as f64;
        nfd += fd * fd;
        let denom = (an[i].abs() as f64).max(0.1 * rms);
        let rel = (fd - an[i] as f64).abs() / denom;
        if rel > 2e-2 {
            if ((lp - l0) / hd - (l0 - lm) / hd).abs() > 2e-2 * denom {
                kinks += 1;
            } else {
                bad.push((i, fd, an[i], rel));
            }
        }
    }
    let cos = dot / (nfd.sqrt() * rms * (an.len() as f64).sqrt());
    assert!(
        bad.is_empty(),
        "{label}: {} of {} dims off (dim, fd, analytic, rel): {:?}",
        bad.len(),
        poses.len(),
        &bad[..bad.len().min(8)]
    );
    assert!(
        kinks * 100 <= poses.len(),
        "{label}: {kinks} of {} dims off at kinks",
        poses.len()
    );
    assert!(cos > 0.999, "{label}: cosine(fd, analytic) = {cos}");
    b
}

/// Gradient descent with halving steps; returns (initial, final) total.
fn descend<F: SceneField>(
    r: &Rewards,
    poses: &[f32],
    task: &RewardTask<'_>,
    scene: &F,
    steps: usize,
) -> (f32, f32) {
    let mut s = RewardScratch::new(r, poses.len() / POSE_DIM);
    let mut p = poses.to_vec();
    let mut g = vec![0.0f32; p.len()];
    let first = r.evaluate(&p, task, scene, &mut s, Some(&mut g)).total;
    let mut cur = first;
    let mut lr = 1e-1f32;
    for _ in 0..steps {
        r.evaluate(&p, task, scene, &mut s, Some(&mut g));
        let gn2: f32 = g.iter().map(|v| v * v).sum();
        for _ in 0..30 {
            let q: Vec<f32> = p
                .iter()
                .zip(&g)
                .map(|(x, d)| x - lr / gn2.sqrt() * d)
                .collect();
            let l = r.evaluate(&q, task, scene, &mut s, None).total;
            if l < cur {
                p = q;
                cur = l;
                break;
            }
            lr *= 0.5;
        }
    }
    (first, cur)
}

const S: usize = 10;

fn history_case() -> (Vec<f32>, Vec<Vec3>) {
    let mut rng = Rng(3);
    let poses = clip(&mut rng, S, 0.3, true, |f| {
        Vec3::new(0.0, 0.03 * f as f32, 0.0)
    });
    let other = clip(&mut rng, 4, 0.3, true, |f| {
        Vec3::new(0.1, 0.03 * f as f32, 0.05)
    });
    let r = rewards(RewardWeights::ZERO);
    let mut s = RewardScratch::new(&r, 4);
    r.fk().forward(&other, &mut s.state);
    (poses, s.state.joints().to_vec())
}

#[test]
fn history_gradient_matches_finite_differences_and_descends() {
    let (poses, hist) = history_case();
    let r = rewards(only(|w| w.history = 1.0));
    let task = RewardTask {
        action: Action::Locomotion,
        history: &hist,
        goal: Goal::None,
    };
    check_gradient(&r, &poses, &task, &Floor(0.0), "history");
    let (a, b) = descend(&r, &poses, &task, &Floor(0.0), 5);
    assert!(b < 0.9 * a, "history {a} -> {b}");
}

#[test]
fn history_is_zero_when_the_clip_starts_with_the_history() {
    let (poses, _) = history_case();
    let r = rewards(RewardWeights::for_action(Action::Locomotion));
    let mut s = RewardScratch::new(&r, S);
    r.fk().forward(&poses[..4 * POSE_DIM], &mut s.state);
    let hist = s.state.joints().to_vec();
    let task = RewardTask {
        action: Action::Locomotion,
        history: &hist,
        goal: Goal::None,
    };
    let b = r.evaluate(&poses, &task, &Floor(0.0), &mut s, None);
    assert!(b.history < 1e-10, "{b:?}");
}

#[test]
fn smoothness_gradient_matches_finite_differences_and_descends() {
    let mut rng = Rng(5);
    let poses = clip(&mut rng, S, 0.12, true, |_| Vec3::ZERO);
    let r = rewards(only(|w| w.smoothness = 1.0));
    let task = RewardTask {
        action: Action::Sit,
        history: &[],
        goal: Goal::None,
    };
    check_gradient(&r, &poses, &task, &Floor(0.0), "smoothness");
    let (a, b) = descend(&r, &poses, &task, &Floor(0.0), 5);
    assert!(b < 0.9 * a, "smoothness {a} -> {b}");
}

#[test]
fn smoothness_is_zero_for_uniform_walking_and_positive_for_jitter() {
    let r = rewards(RewardWeights::for_action(Action::Sit));
    let task = RewardTask {
        action: Action::Sit,
        history: &[],
        goal: Goal::None,
    };
    let mut s = RewardScratch::new(&r, 40);
    let walk = rest_clip(40, |f| Vec3::new(0.0, 1.2 * f as f32 / FPS, 0.0));
    let b = r.evaluate(&walk, &task, &Floor(0.0), &mut s, None);
    assert_eq!(b.smoothness, 0.0);
    // A 5 cm pop of the whole body at one frame: |a| = 0.05 * 1600 = 80 m/s^2 on every joint.
    let pop = rest_clip(40, |f| {
        Vec3::new(0.0, 0.0, if f == 20 { 0.05 } else { 0.0 })
    });
    let b = r.evaluate(&pop, &task, &Floor(0.0), &mut s, None);
    // Frames 19, 21 see |a| = 80, frame 20 sees 160: 22 * ((80 - 50) * 2 + (160 - 50)).
    let want = 22.0 * (30.0 * 2.0 + 110.0);
    assert!(
        (b.smoothness - want).abs() < 1e-2 * want,
        "{}",
        b.smoothness
    );
}

#[test]
fn goal_reach_gradient_matches_finite_differences_and_descends() {
    let mut rng = Rng(7);
    let poses = clip(&mut rng, S, 0.3, true, |f| {
        Vec3::new(0.0, 0.02 * f as f32, 0.0)
    });
    let (_, hist) = history_case();
    let hist = &hist[..3 * NUM_JOINTS];
    let start = hist[2 * NUM_JOINTS].truncate();
    let target = start + Vec2::new(0.06, 0.08);
    let r = rewards(only(|w| w.goal = 1.0));
    let task = RewardTask {
        action: Action::Locomotion,
        history: hist,
        goal: Goal::Reach { target, speed: 1.0 },
    };
    let b = check_gradient(&r, &poses, &task, &Floor(0.0), "goal reach");
    // 0.1 m at 1 m/s and 40 fps: 4 frames after the 3 history frames.
    assert_eq!(b.goal_frame, 7);
    let (a, b) = descend(&r, &poses, &task, &Floor(0.0), 5);
    assert!(b < 0.9 * a, "goal {a} -> {b}");
}

#[test]
fn goal_interact_with_facing_gradient_matches_finite_differences_and_descends() {
    let mut rng = Rng(8);
    let poses = clip(&mut rng, S, 0.4, true, |f| {
        Vec3::new(0.0, 0.02 * f as f32, 0.0)
    });
    let r = rewards(only(|w| w.goal = 1.0));
    let task = RewardTask {
        action: Action::Lie,
        history: &[],
        goal: Goal::Interact {
            pelvis: Vec3::new(0.3, 0.6, 0.5),
            facing: Some(Vec3::new(0.0, 0.0, 2.0)),
            frames: 4,
        },
    };
    let b = check_gradient(&r, &poses, &task, &Floor(0.0), "goal interact");
    assert_eq!(b.goal_frame, S - 4);
    let (a, b) = descend(&r, &poses, &task, &Floor(0.0), 8);
    assert!(b < 0.9 * a, "goal {a} -> {b}");
}

#[test]
fn goal_frame_follows_distance_and_speed_and_clamps_to_the_clip() {
    let o = Vec2::ZERO;
    // 0.5 m at 1 m/s = 20 frames after the 10 history frames.
    assert_eq!(goal_frame(o, Vec2::new(0.3, 0.4), 1.0, 40.0, 160, 10), 30);
    assert_eq!(goal_frame(o, Vec2::new(0.3, 0.4), 2.0, 40.0, 160, 10), 20);
    assert_eq!(
        goal_frame(o, Vec2::new(1000.0, 0.0), 1.0, 40.0, 160, 10),
        159
    );
    assert_eq!(goal_frame(o, o, 1.0, 40.0, 160, 10), 10);
    assert_eq!(goal_frame(o, o, 1.0, 40.0, 160, 0), 0);
    assert_eq!(goal_frame(o, Vec2::X, 0.0, 40.0, 160, 10), 159);
    assert_eq!(goal_frame(o, Vec2::X, f32::NAN, 40.0, 160, 10), 159);
    assert_eq!(
        goal_frame(o, Vec2::splat(f32::INFINITY), 1.0, 40.0, 160, 10),
        159
    );
    assert_eq!(goal_frame(o, Vec2::X, 1.0, 40.0, 160, 400), 159);
    assert_eq!(goal_frame(o, Vec2::X, 1.0, 40.0, 0, 0), 0);
}

#[test]
fn foot_contact_gradient_matches_finite_differences_and_descends() {
    let mut rng = Rng(9);
    // Feet hovering 4-8 cm above the floor, or sunk 3-6 cm into it, frame by frame.
    let poses = clip(&mut rng, S, 0.1, true, |f| {
        Vec3::new(0.0, 0.01 * f as f32, if f % 3 == 0 { -0.05 } else { 0.06 })
    });
    let r = rewards(only(|w| w.contact = 1.0));
    let task = RewardTask {
        action: Action::Locomotion,
        history: &[],
        goal: Goal::None,
    };
    check_gradient(&r, &poses, &task, &Floor(0.0), "foot contact");
    let (a, b) = descend(&r, &poses, &task, &Floor(0.0), 8);
    assert!(b < 0.9 * a, "contact {a} -> {b}");
}

#[test]
fn seat_contact_gradient_matches_finite_differences_and_descends() {
    let mut rng = Rng(10);
    let poses = clip(&mut rng, S, 0.1, true, |f| {
        Vec3::new(0.0, 0.01 * f as f32, 0.0)
    });
    // A ball seat behind and below the pelvis, 10-20 cm from the gluteus.
    let scene = Sphere {
        c: Vec3::new(0.0, -0.45, 0.6),
        r: 0.25,
    };
    for (action, name) in [(Action::Sit, "sit contact"), (Action::Lie, "lie contact")] {
        let r = rewards(only(|w| w.contact = 1.0));
        let task = RewardTask {
            action,
            history: &[],
            goal: Goal::Interact {
                pelvis: Vec3::ZERO,
                facing: None,
                frames: 5,
            },
        };
        let b = check_gradient(&r, &poses, &task, &scene, name);
        assert!(b.contact > 0.05, "{name}: {b:?}");
        let (a, b) = descend(&r, &poses, &task, &scene, 8);
        assert!(b < 0.9 * a, "{name} {a} -> {b}");
    }
}

#[test]
fn penetration_gradient_matches_finite_differences_and_descends() {
    let mut rng = Rng(11);
    // Sunk 8 cm into the floor, with a ball through the chest.
    let poses = clip(&mut rng, S, 0.2, true, |f| {
        Vec3::new(0.0, 0.01 * f as f32, -0.08)
    });
    let scene = Sphere {
        c: Vec3::new(0.05, 0.1, 1.3),
        r: 0.25,
    };
    let r = rewards(only(|w| w.penetration = 1.0));
    let task = RewardTask {
        action: Action::Sit,
        history: &[],
        goal: Goal::None,
    };
    check_gradient(&r, &poses, &task, &scene, "penetration");
    let (a, b) = descend(&r, &poses, &task, &scene, 8);
    assert!(b < 0.9 * a, "penetration {a} -> {b}");
}

#[test]
fn skating_gradient_matches_finite_differences_and_descends() {
    let mut rng = Rng(12);
    // Gliding at 1.5 m/s with jittery limbs.
    let poses = clip(&mut rng, S, 0.05, true, |f| {
        Vec3::new(0.2 * f as f32 / FPS, 1.5 * f as f32 / FPS, 0.0)
    });
    let r = rewards(only(|w| w.skating = 1.0));
    let task = RewardTask {
        action: Action::Locomotion,
        history: &[],
        goal: Goal::None,
    };
    let b = check_gradient(&r, &poses, &task, &Floor(0.0), "skating");
    assert!(b.skating > 1.0, "{b:?}");
    let (a, b) = descend(&r, &poses, &task, &Floor(0.0), 5);
    assert!(b < 0.9 * a, "skating {a} -> {b}");
}

#[test]
fn all_terms_together_match_finite_differences_with_paper_weights() {
    let mut rng = Rng(13);
    let poses = clip(&mut rng, S, 0.1, true, |f| {
        Vec3::new(0.0, 1.0 * f as f32 / FPS, -0.05)
    });
    let (_, hist) = history_case();
    let scene = Sphere {
        c: Vec3::new(0.0, 0.2, 1.0),
        r: 0.2,
    };
    let r = rewards(RewardWeights::for_action(Action::Sit));
    let task = RewardTask {
        action: Action::Sit,
        history: &hist,
        goal: Goal::Interact {
            pelvis: Vec3::new(0.0, 0.5, 0.5),
            facing: Some(Vec3::NEG_Y),
            frames: 3,
        },
    };
    let b = check_gradient(&r, &poses, &task, &scene, "sit, all terms");
    for (name, v) in [
        ("history", b.history),
        ("smoothness", b.smoothness),
        ("goal", b.goal),
        ("contact", b.contact),
        ("penetration", b.penetration),
        ("skating", b.skating),
    ] {
        assert!(v > 0.0, "{name} inactive: {b:?}");
    }
}

#[test]
fn rest_pose_on_the_floor_has_no_penetration_contact_or_skating_loss() {
    let r = rewards(RewardWeights::for_action(Action::Locomotion));
    let task = RewardTask {
        action: Action::Locomotion,
        history: &[],
        goal: Goal::None,
    };
    let mut s = RewardScratch::new(&r, 20);
    let mut g = vec![0.0f32; 20 * POSE_DIM];
    // On the floor z = 0, and on a raised floor with the body lifted by as much.
    for floor in [0.0f32, 0.5] {
        let poses = rest_clip(20, |_| Vec3::new(0.0, 0.0, floor));
        let b = r.evaluate(&poses, &task, &Floor(floor), &mut s, Some(&mut g));
        assert_eq!(b.penetration, 0.0, "{b:?}");
        assert!(b.contact < 1e-6, "{b:?}");
        assert_eq!(b.skating, 0.0);
        assert_eq!(b.smoothness, 0.0);
        assert!(b.total < 1e-6);
        assert!(g.iter().all(|v| v.abs() < 1e-4));
    }
    // The lowest foot vertex is within eps_cont of the (raised) floor.
    let mut feet = vec![Vec3::ZERO; 20 * r.feet().len()];
    r.fk().skin_points(&s.state, r.feet(), &mut feet);
    let lowest = feet.iter().map(|p| p.z - 0.5).fold(f32::INFINITY, f32::min);
    assert!(lowest.abs() <= 0.01, "lowest foot vertex at {lowest}");
}

#[test]
fn body_sunk_into_the_floor_penetrates_and_loses_contact() {
    let r = rewards(RewardWeights::for_action(Action::Sit));
    let sunk = rest_clip(5, |_| Vec3::new(0.0, 0.0, -0.1));
    let task = RewardTask {
        action: Action::Locomotion,
        history: &[],
        goal: Goal::None,
    };
    let mut s = RewardScratch::new(&r, 5);
    let b = r.evaluate(&sunk, &task, &Floor(0.0), &mut s, None);
    assert!(b.penetration > 0.0, "{b:?}");
    // Contact: per frame, the foot vertex closest to the floor, less eps_cont.
    let expect = |dz: f32| {
        let h = r
            .feet_vertices()
            .map(|v| (body().vertices[v as usize].z + dz).abs())
            .fold(f32::INFINITY, f32::min);
        5.0 * (h - 0.01).max(0.0)
    };
    let want = expect(-0.1);
    assert!(
        want > 0.3 && (b.contact - want).abs() < 1e-4,
        "{b:?} vs {want}"
    );
    // Floating 10 cm: no penetration, contact loss from the lowest foot vertex.
    let up = rest_clip(5, |_| Vec3::new(0.0, 0.0, 0.1));
    let b = r.evaluate(&up, &task, &Floor(0.0), &mut s, None);
    assert_eq!(b.penetration, 0.0);
    let want = expect(0.1);
    assert!(
        (b.contact - want).abs() < 1e-4 && want > 0.4,
        "{b:?} vs {want}"
    );
}

#[test]
fn extreme_inputs_give_finite_losses_and_gradients() {
    let r = rewards(RewardWeights::for_action(Action::Sit));
    let mut s = RewardScratch::new(&r, 12);
    let mut g = vec![0.0f32; 12 * POSE_DIM];
    let finite = |b: &RewardBreakdown, g: &[f32], what: &str| {
        assert!(
            [
                b.history,
                b.smoothness,
                b.goal,
                b.contact,
                b.penetration,
                b.skating,
                b.total
            ]
            .iter()
            .all(|v| v.is_finite()),
            "{what}: {b:?}"
        );
        assert!(g.iter().all(|v| v.is_finite()), "{what}: gradient");
    };
    let mut rng = Rng(14);
    let poses = clip(&mut rng, 12, 0.3, true, |_| Vec3::ZERO);
    // A goal 1 km away.
    let far = RewardTask {
        action: Action::Locomotion,
        history: &[],
        goal: Goal::Reach {
            target: Vec2::new(1000.0, 0.0),
            speed: 1.0,
        },
    };
    let b = r.evaluate(&poses, &far, &Floor(0.0), &mut s, Some(&mut g));
    finite(&b, &g, "far goal");
    assert!((b.goal - 1000.0).abs() < 2.0 && b.goal_frame == 11);
    // The body inside a wall 1 m thick.
    let wall = BoxField {
        c: Vec3::new(0.0, 0.0, 1.0),
        half: Vec3::new(2.0, 0.5, 2.0),
    };
    let sit = RewardTask {
        action: Action::Sit,
        history: &[],
        goal: Goal::Interact {
            pelvis: Vec3::new(0.0, 3.0, 0.5),
            facing: Some(Vec3::Y),
            frames: 12,
        },
    };
    let b = r.evaluate(&poses, &sit, &wall, &mut s, Some(&mut g));
    finite(&b, &g, "inside a wall");
    assert!(b.penetration > 12.0 * 67.0 * 0.1, "{b:?}");
    // Zero-length vectors everywhere: static rest pose, zero thresholds, goal at the pelvis,
    // zero facing vector.
    let mut zr = rewards(RewardWeights {
        history: 1.0,
        smoothness: 1.0,
        goal: 1.0,
        contact: 1.0,
        penetration: 1.0,
        skating: 1.0,
    });
    zr.params.eps_acc = 0.0;
    zr.params.eps_vel = 0.0;
    let still = rest_clip(12, |_| Vec3::ZERO);
    let pelvis = body().rest_joints[0];
    for goal in [
        Goal::Interact {
            pelvis,
            facing: Some(Vec3::ZERO),
            frames: 3,
        },
        Goal::Reach {
            target: pelvis.truncate(),
            speed: 1.0,
        },
    ] {
        let task = RewardTask {
            action: Action::Lie,
            history: &[],
            goal,
        };
        let b = zr.evaluate(&still, &task, &Floor(0.0), &mut s, Some(&mut g));
        finite(&b, &g, "zero-length");
        assert!(
            b.goal < 1e-6 && b.skating == 0.0 && b.smoothness < 1e-3,
            "{b:?}"
        );
    }
    // Huge rotations and translations.
    let wild: Vec<f32> = (0..12 * POSE_DIM)
        .map(|i| 1e3 * ((i * 7919) % 13) as f32 - 6e3)
        .collect();
    let b = r.evaluate(&wild, &sit, &wall, &mut s, Some(&mut g));
    finite(&b, &g, "wild poses");
}

#[test]
fn batch_picks_the_lowest_total_and_matches_single_evaluation() {
    let r = rewards(RewardWeights::for_action(Action::Locomotion));
    let mut rng = Rng(15);
    let frames = 8;
    let task = RewardTask {
        action: Action::Locomotion,
        history: &[],
        goal: Goal::Reach {
            target: Vec2::new(0.0, 0.5),
            speed: 1.0,
        },
    };
    // Candidate 1 floats the least; all share the walk.
    let mut poses = Vec::new();
    for z in [0.2f32, 0.0, 0.1] {
        poses.extend(clip(&mut rng, frames, 0.05, false, |f| {
            Vec3::new(0.0, 0.01 * f as f32, z)
        }));
    }
    let mut s = RewardScratch::new(&r, frames);
    let mut out = [RewardBreakdown::default(); 3];
    let mut grads = vec![0.0f32; poses.len()];
    let best = r.evaluate_batch(
        &poses,
        frames,
        &task,
        &Floor(0.0),
        &mut s,
        Some(&mut grads),
        &mut out,
    );
    assert_eq!(best, Some(1), "{out:?}");
    let clip_len = frames * POSE_DIM;
    for (i, o) in out.iter().enumerate() {
        let mut g = vec![0.0f32; clip_len];
        let b = r.evaluate(
            &poses[i * clip_len..(i + 1) * clip_len],
            &task,
            &Floor(0.0),
            &mut s,
            Some(&mut g),
        );
        assert_eq!(b, *o);
        assert_eq!(g, grads[i * clip_len..(i + 1) * clip_len]);
    }
    // A trait object works as the scene too.
    let dyn_floor: &dyn SceneField = &Floor(0.0);
    let b = r.evaluate(&poses[..clip_len], &task, dyn_floor, &mut s, None);
    assert_eq!(b, out[0]);
    let empty = r.evaluate_batch(&[], frames, &task, &Floor(0.0), &mut s, None, &mut []);
    assert_eq!(empty, None);
}

#[test]
fn evaluation_does_not_reallocate_once_sized() {
    let r = rewards(RewardWeights::for_action(Action::Sit));
    let frames = 160;
    let mut rng = Rng(16);
    let poses = clip(&mut rng, frames, 0.2, true, |_| Vec3::ZERO);
    let scene = Sphere {
        c: Vec3::new(0.0, 0.0, 0.5),
        r: 0.3,
    };
    let task = RewardTask {
        action: Action::Sit,
        history: &[],
        goal: Goal::Interact {
            pelvis: Vec3::ZERO,
            facing: None,
            frames: 20,
        },
    };
    let mut s = RewardScratch::new(&r, frames);
    let mut g = vec![0.0f32; poses.len()];
    let ptrs = |s: &RewardScratch| {
        [
            s.d_joints.as_ptr() as usize,
            s.markers.as_ptr() as usize,
            s.d_markers.as_ptr() as usize,
            s.seat.as_ptr() as usize,
            s.sdf_d.as_ptr() as usize,
            s.sdf_g.as_ptr() as usize,
            s.seat_sdf_d.as_ptr() as usize,
            s.seat_sdf_g.as_ptr() as usize,
            s.px.as_ptr() as usize,
            s.py.as_ptr() as usize,
            s.pz.as_ptr() as usize,
            s.coords[0].as_ptr() as usize,
            s.coords[1].as_ptr() as usize,
            s.coords[2].as_ptr() as usize,
            s.feet_grads.as_ptr() as usize,
            s.seat_grads.as_ptr() as usize,
            s.minima.buffer_ptrs()[0],
            s.minima.buffer_ptrs()[1],
            s.minima.buffer_ptrs()[2],
            s.minima.buffer_ptrs()[3],
            s.state.joints().as_ptr() as usize,
        ]
    };
    let before = ptrs(&s);
    for action in [Action::Sit, Action::Lie, Action::Locomotion] {
        let t = RewardTask { action, ..task };
        r.evaluate(&poses, &t, &scene, &mut s, Some(&mut g));
    }
    // Everything, the FK state included, is sized up front.
    assert_eq!(before, ptrs(&s));
    let mut value_and_profile = RewardPhases::default();
    r.evaluate(&poses, &task, &scene, &mut s, None);
    r.evaluate_profiled(
        &poses,
        &task,
        &scene,
        &mut s,
        Some(&mut g),
        &mut value_and_profile,
    );
    assert_eq!(before, ptrs(&s));
    assert_eq!(value_and_profile.calls, 1);
}

#[test]
fn missing_contact_set_is_a_clear_error() {
    let mut b = body().clone();
    b.vertex_sets.retain(|s| s.name != "gluteus");
    let e = Rewards::new(&b, RewardWeights::ZERO).expect_err("gluteus removed");
    assert_eq!(e, RewardError::MissingVertexSet("gluteus".into()));
    assert!(e.to_string().contains("gluteus"));
}

#[test]
fn paper_weights_per_action() {
    let l = RewardWeights::for_action(Action::Locomotion);
    assert_eq!(
        (l.history, l.goal, l.contact, l.skating),
        (1.0, 1.0, 0.1, 1e-3)
    );
    assert_eq!((l.penetration, l.smoothness), (0.0, 0.0));
    let s = RewardWeights::for_action(Action::Sit);
    assert_eq!(
        (s.contact, s.skating, s.penetration, s.smoothness),
        (0.1, 3e-4, 0.1, 1e-3)
    );
    let lie = RewardWeights::for_action(Action::Lie);
    assert_eq!(
        (lie.contact, lie.skating, lie.penetration, lie.smoothness),
        (0.1, 0.0, 3e-2, 1e-3)
    );
}

#[test]
fn penetration_through_the_scene_box_room_wall_matches_finite_differences_and_descends() {
    use super::field::BoxRoomField;
    // The room's +y wall at y = 0: the chest and toes (y > 0.03 in the rest pose) are in it.
    let room = BoxRoomField {
        min: Vec3::new(-2.0, -2.0, 0.0),
        max: Vec3::new(2.0, 0.0, 2.6),
    };
    let mut rng = Rng(17);
    let poses = clip(&mut rng, S, 0.1, true, |f| {
        Vec3::new(0.0, 0.005 * f as f32, 0.0)
    });
    let r = rewards(only(|w| w.penetration = 1.0));
    let task = RewardTask {
        action: Action::Sit,
        history: &[],
        goal: Goal::None,
    };
    let b = check_gradient(&r, &poses, &task, &room, "box room wall");
    assert!(b.penetration > 0.1, "{b:?}");
    let (a, b) = descend(&r, &poses, &task, &room, 8);
    assert!(b < 0.9 * a, "wall {a} -> {b}");
    // Standing in the middle of the room: nothing penetrates.
    let mid = rest_clip(3, |_| Vec3::new(0.0, -1.0, 0.0));
    let mut s = RewardScratch::new(&r, 3);
    assert_eq!(
        r.evaluate(&mid, &task, &room, &mut s, None).penetration,
        0.0
    );
}

/// Scenes and tasks for the fast-vs-reference checks: every action on a floor, in a sphere
/// and inside a box (penetration active), paper weights and all-ones weights.
fn reference_cases() -> Vec<(RewardWeights, Vec<f32>, Action, Goal)> {
    let mut rng = Rng(77);
    let mut out = Vec::new();
    let ones = RewardWeights {
        history: 1.0,
        smoothness: 1.0,
        goal: 1.0,
        contact: 1.0,
        penetration: 1.0,
        skating: 1.0,
    };
    for (k, action) in Action::ALL.into_iter().enumerate() {
        for weights in [RewardWeights::for_action(action), ones] {
            let frames = [12, 31, 8][k];
            let poses = clip(&mut rng, frames, 0.4, true, |f| {
                Vec3::new(0.1, 1.2 * f as f32 / FPS, -0.04)
            });
            let goal = match action {
                Action::Locomotion => Goal::Reach {
                    target: Vec2::new(0.5, 1.0),
                    speed: 1.0,
                },
                _ => Goal::Interact {
                    pelvis: Vec3::new(0.0, 0.3, 0.5),
                    facing: Some(Vec3::NEG_Y),
                    frames: 5,
                },
            };
            out.push((weights, poses, action, goal));
        }
    }
    out
}

#[test]
fn evaluate_matches_the_dense_reference_values_bit_for_bit_and_gradients_closely() {
    let (_, hist) = history_case();
    let sphere = Sphere {
        c: Vec3::new(0.0, 0.2, 0.9),
        r: 0.35,
    };
    let wall = BoxField {
        c: Vec3::new(0.0, 0.0, 1.0),
        half: Vec3::new(2.0, 0.15, 2.0),
    };
    let mut culled = 0;
    for (weights, poses, action, goal) in reference_cases() {
        let r = rewards(weights);
        let task = RewardTask {
            action,
            history: &hist,
            goal,
        };
        let frames = poses.len() / POSE_DIM;
        let mut s = RewardScratch::new(&r, frames);
        let label = format!("{action:?} {weights:?}");
        let scenes: [&dyn SceneField; 3] = [&Floor(0.0), &sphere, &wall];
        for (k, scene) in scenes.into_iter().enumerate() {
            // Values: the same positions, minima and sums, so the same bits.
            let fast = r.evaluate(&poses, &task, scene, &mut s, None);
            let dense = r.evaluate_reference(&poses, &task, scene, &mut s, None, None);
            assert_eq!(fast, dense, "{label}, scene {k}: values");
            // Gradients: the same subgradients summed in another order.
            let mut gf = vec![0.0f32; poses.len()];
            let mut gd = vec![1.0f32; poses.len()];
            let bf = r.evaluate(&poses, &task, scene, &mut s, Some(&mut gf));
            culled += s.feet_culled().0;
            let bd = r.evaluate_reference(&poses, &task, scene, &mut s, Some(&mut gd), None);
            assert!(
                (bf.total - bd.total).abs() <= 1e-6 * bd.total.abs(),
                "{label}, scene {k}: total {} vs {}",
                bf.total,
                bd.total
            );
            let scale = gd.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            assert!(scale > 0.0, "{label}, scene {k}: zero gradient");
            for (i, (a, b)) in gf.iter().zip(&gd).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-5 * scale,
                    "{label}, scene {k}, dim {i}: {a} vs {b}"
                );
            }
        }
    }
    assert!(
        culled > 0,
        "the foot culling never triggered: the check proves nothing"
    );
}

/// A walk-like clip: the left leg still (its foot planted), the right leg swinging, the
/// pelvis gliding forward, so the exact foot culling skips most of the right foot.
fn planted_swing_clip(frames: usize) -> Vec<f32> {
    use crate::body::skeleton::joint;
    let mut out = vec![0.0f32; frames * POSE_DIM];
    for f in 0..frames {
        let p = &mut out[f * POSE_DIM..(f + 1) * POSE_DIM];
        let t = f as f32 / FPS;
        p[3 * joint::RIGHT_HIP] = 0.6 * (6.0 * t).sin();
        p[3 * joint::RIGHT_KNEE] = 0.5 + 0.4 * (6.0 * t + 1.0).sin();
        p[TRANS_OFFSET + 1] = 0.002 * f as f32;
    }
    out
}

#[test]
fn exact_foot_culling_skips_the_swing_foot_and_changes_nothing() {
    let frames = 40;
    let poses = planted_swing_clip(frames);
    // Culling runs where skating alone reads the feet (sit); locomotion takes the plain path.
    for action in [Action::Sit, Action::Locomotion] {
        let r = rewards(RewardWeights::for_action(action));
        let plain = rewards(RewardWeights::for_action(action)).without_foot_culling();
        let task = RewardTask {
            action,
            history: &[],
            goal: Goal::None,
        };
        let mut s = RewardScratch::new(&r, frames);
        let mut sp = RewardScratch::new(&plain, frames);
        for floor in [0.0f32, 0.004, -0.02] {
            let scene = Floor(floor);
            let a = r.evaluate(&poses, &task, &scene, &mut s, None);
            let b = plain.evaluate(&poses, &task, &scene, &mut sp, None);
            assert_eq!(a, b, "{action:?} floor {floor}: values");
            let dense = r.evaluate_reference(&poses, &task, &scene, &mut sp, None, None);
            assert_eq!(a, dense, "{action:?} floor {floor}: reference");
            let (mut ga, mut gb) = (vec![0.0; poses.len()], vec![0.0; poses.len()]);
            r.evaluate(&poses, &task, &scene, &mut s, Some(&mut ga));
            plain.evaluate(&poses, &task, &scene, &mut sp, Some(&mut gb));
            assert_eq!(ga, gb, "{action:?} floor {floor}: gradients");
            let (culled, all) = s.feet_culled();
            if action == Action::Sit {
                assert!(
                    4 * culled > all,
                    "{action:?}: only {culled} of {all} culled"
                );
            } else {
                assert_eq!(
                    (culled, all),
                    (0, 0),
                    "locomotion evaluates every foot point"
                );
            }
        }
    }
}

#[test]
fn zero_weight_terms_cost_nothing_with_a_gradient_and_leave_it_unchanged() {
    let mut rng = Rng(78);
    let poses = clip(&mut rng, 10, 0.3, true, |f| {
        Vec3::new(0.0, 1.5 * f as f32 / FPS, -0.05)
    });
    let inside = Sphere {
        c: Vec3::new(0.0, 0.1, 0.9),
        r: 0.4,
    };
    // Locomotion: penetration weight 0, so no markers are skinned and no SDF is read.
    let r = rewards(RewardWeights::for_action(Action::Locomotion));
    let task = RewardTask {
        action: Action::Locomotion,
        history: &[],
        goal: Goal::None,
    };
    let mut s = RewardScratch::new(&r, 10);
    let mut g = vec![0.0f32; poses.len()];
    let full = r.evaluate(&poses, &task, &inside, &mut s, None);
    assert!(
        full.penetration > 0.0 && s.markers().len() == 10 * 67,
        "{full:?}"
    );
    let b = r.evaluate(&poses, &task, &inside, &mut s, Some(&mut g));
    assert!(s.markers().is_empty());
    assert_eq!((b.penetration, b.smoothness), (0.0, 0.0));
    assert!((b.total - full.total).abs() <= 1e-6 * full.total);
    let mut gd = vec![0.0f32; poses.len()];
    r.evaluate_reference(&poses, &task, &inside, &mut s, Some(&mut gd), None);
    let scale = gd.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(
        g.iter()
            .zip(&gd)
            .all(|(a, b)| (a - b).abs() <= 1e-5 * scale)
    );
    // Lie: skating weight 0 and the contact on the back set, so no foot point is skinned.
    let r = rewards(RewardWeights::for_action(Action::Lie));
    let lie = RewardTask {
        action: Action::Lie,
        history: &[],
        goal: Goal::Interact {
            pelvis: Vec3::new(0.0, 0.0, 0.3),
            facing: Some(Vec3::Z),
            frames: 4,
        },
    };
    let full = r.evaluate(&poses, &lie, &inside, &mut s, None);
    assert!(full.skating > 0.0, "{full:?}");
    s.px.clear();
    let b = r.evaluate(&poses, &lie, &inside, &mut s, Some(&mut g));
    assert!(s.px.is_empty(), "foot trajectories were computed");
    assert_eq!(b.skating, 0.0);
    assert!(b.contact == full.contact && b.penetration == full.penetration);
}

#[test]
fn profiled_evaluation_gives_the_same_result_and_times_every_part() {
    let mut rng = Rng(79);
    let poses = clip(&mut rng, 16, 0.3, true, |f| {
        Vec3::new(0.0, 1.5 * f as f32 / FPS, 0.0)
    });
    let r = rewards(RewardWeights::for_action(Action::Sit));
    let task = RewardTask {
        action: Action::Sit,
        history: &[],
        goal: Goal::Interact {
            pelvis: Vec3::new(0.0, 0.3, 0.5),
            facing: None,
            frames: 4,
        },
    };
    let scene = Sphere {
        c: Vec3::new(0.0, 0.2, 0.9),
        r: 0.3,
    };
    let mut s = RewardScratch::new(&r, 16);
    let (mut g0, mut g1) = (vec![0.0f32; poses.len()], vec![0.0f32; poses.len()]);
    let a = r.evaluate(&poses, &task, &scene, &mut s, Some(&mut g0));
    let mut ph = RewardPhases::default();
    let b = r.evaluate_profiled(&poses, &task, &scene, &mut s, Some(&mut g1), &mut ph);
    assert_eq!(a, b);
    assert_eq!(g0, g1);
    assert_eq!(ph.calls, 1);
    assert!(ph.fk > Duration::ZERO && ph.terms > Duration::ZERO && ph.vjp > Duration::ZERO);
}
