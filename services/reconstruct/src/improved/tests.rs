//! The improved method on synthetic landmark sets from the forward model: exact round trip on
//! noise-free input (where MediaPipe's depth is even replaced by garbage: only its sign is
//! used), and graceful degradation with 2D noise.

use super::*;
use crate::forward::{synthesize, ArmTarget, BodyModel, Placement};
use mimic_common::{ArmJoint, HandLandmarks, PoseLandmarks};

const JOINTS: [ArmJoint; 5] = ArmJoint::EVALUATED;

fn circ(j: ArmJoint, a: f64, b: f64) -> f64 {
    let d = (a - b).abs();
    if j.is_circular() {
        let d = d.rem_euclid(360.0);
        d.min(360.0 - d)
    } else {
        d
    }
}

/// Reachable targets: the table's reachable rows, and arms with a bend out of the canonical
/// plane, up, forward, across.
fn targets() -> Vec<ArmTarget> {
    let mut t: Vec<ArmTarget> = [1, 2, 3, 4, 6, 7, 8, 11].iter().map(|&r| ArmTarget::table_row(r).unwrap()).collect();
    t.push(ArmTarget::new(45.0, 135.0, 180.0, 0.0, 240.0)); // row 9 with the reachable roll
    t.push(ArmTarget::new(45.0, 135.0, 45.0, 180.0, 180.0)); // row 5 with the reachable roll
    t.push(ArmTarget::new(150.0, 100.0, 120.0, 60.0, 200.0));
    t.push(ArmTarget::new(30.0, 110.0, 100.0, 300.0, 150.0));
    t.push(ArmTarget::new(80.0, 70.0, 140.0, 200.0, 170.0));
    t.push(ArmTarget::new(100.0, 250.0, 90.0, 90.0, 180.0)); // clearly behind the body
    t
}

/// The geometric ingredients only: without the elbow's noise-bias correction, which by design
/// shrinks a measured bend by up to its uncertainty (exact only on straight arms), and without
/// the straight-arm depth, which by design straightens a bent arm seen from an accidental view
/// (its bend in a plane through the camera, e.g. an arm raised forward at yaw 0).
fn exact() -> Ingredients {
    Ingredients { elbow_noise_debias: false, straight_arm_depth: StraightArmDepth::Off, ..Ingredients::default() }
}

/// The forward model's limb lengths per torso height, as its T-pose image shows them (both sides'
/// image lengths averaged): a perfect length prior.
fn known() -> lift::KnownLengths {
    let (pose, _) = frame(&ArmTarget::table_row(1).unwrap(), 0.0, false);
    let (w, h) = (pose.image_width as f64, pose.image_height as f64);
    let p = |i: usize| [pose.landmarks[i].x as f64 * w, pose.landmarks[i].y as f64 * h];
    let d = |a: usize, b: usize| (p(b)[0] - p(a)[0]).hypot(p(b)[1] - p(a)[1]);
    let mid = |a: usize, b: usize| [(p(a)[0] + p(b)[0]) / 2.0, (p(a)[1] + p(b)[1]) / 2.0];
    let (s, hp) = (mid(11, 12), mid(23, 24));
    let torso = (s[0] - hp[0]).hypot(s[1] - hp[1]);
    lift::KnownLengths {
        upper_arm_per_torso: (d(11, 13) + d(12, 14)) / 2.0 / torso,
        forearm_per_torso: (d(13, 15) + d(14, 16)) / 2.0 / torso,
        shoulder_width_per_torso: d(11, 12) / torso,
    }
}

fn frame(t: &ArmTarget, yaw_deg: f64, mirrored: bool) -> (PoseLandmarks, HandLandmarks) {
    let placement = Placement { yaw_deg, mirrored, ..Placement::default() };
    let f = synthesize(t, t, &BodyModel::default(), &placement).unwrap();
    (f.pose, f.hands)
}

fn errors(angles: &ArmAngles, t: &ArmTarget) -> Vec<f64> {
    let want = t.evaluated_deg();
    let mut out = Vec::new();
    for arm in Arm::BOTH {
        for (k, j) in JOINTS.iter().enumerate() {
            let got = angles.arm(arm).get_deg(*j).unwrap_or_else(|| panic!("{arm} {j} invalid for {t:?}"));
            out.push(circ(*j, got, want[k]));
        }
    }
    out
}

/// Replaces MediaPipe's image depth by a wrong-but-same-sign value: the method must not use its
/// magnitude.
fn scramble_image_depth(pose: &mut PoseLandmarks) {
    for (i, l) in pose.landmarks.iter_mut().enumerate() {
        l.z *= 0.3 + 0.1 * (i % 7) as f32;
    }
}

#[test]
fn exact_round_trip_on_noise_free_landmarks() {
    for t in targets() {
        for yaw in [0.0, 30.0, 45.0, -20.0] {
            for mirrored in [false, true] {
                let (mut pose, hands) = frame(&t, yaw, mirrored);
                scramble_image_depth(&mut pose);
                let opts = ReconstructOptions { image_mirrored: mirrored, ..ReconstructOptions::default() };
                let a = reconstruct_with(&pose, Some(&hands), &opts, &exact());
                let e = errors(&a, &t);
                let worst = e.iter().cloned().fold(0.0, f64::max);
                // Not 1e-6: landmarks are f32, and sqrt(L^2 - d^2) amplifies their rounding for
                // limbs in the image plane (relative 1e-7 -> depth 4e-4 L -> a few hundredths
                // of a degree).
                assert!(worst < 0.1, "target {t:?} yaw {yaw} mirrored {mirrored}: errors {e:?}");
                assert!(Arm::BOTH.iter().all(|&arm| a.arm(arm).source() == mimic_common::AngleSource::HandSubstituted));
            }
        }
    }
}

/// The wrist formula's reference and sign on the dev set's two non-neutral wrists (rows 9 and 10:
/// 60 degrees of extension = 240, 80 of flexion = 100, forearm rotation 0) at their reachable
/// roll: the forward model's palm (normal along +f for extension: the back of the hand toward the
/// forearm; along -f for flexion) comes back exactly through the paper's formulas and the
/// improved method, at every view; and the two bends are told apart (mirroring the hand's depth,
/// the monocular ambiguity, changes the reading).
#[test]
fn wrist_extension_and_flexion_round_trip_with_forearm_zero() {
    for wrist in [240.0, 100.0] {
        let t = ArmTarget::new(45.0, 135.0, 180.0, 0.0, wrist);
        for (yaw, mirrored) in [(0.0, false), (30.0, false), (45.0, false), (30.0, true)] {
            let (pose, hands) = frame(&t, yaw, mirrored);
            let opts = ReconstructOptions { image_mirrored: mirrored, ..ReconstructOptions::default() };
            for ing in [exact(), Ingredients::none()] {
                let a = reconstruct_with(&pose, Some(&hands), &opts, &ing);
                let e = errors(&a, &t);
                assert!(e.iter().all(|x| *x < 0.1), "wrist {wrist} yaw {yaw} mirrored {mirrored}: {e:?}");
            }
            let mut flipped = hands;
            for h in flipped.hands.iter_mut() {
                *h = lift::mirror_hand_depth(h);
            }
            // The forward model's hands are flat: the chirality check abstains, the mirror stays.
            let a = reconstruct_with(&pose, Some(&flipped), &opts, &exact());
            for arm in Arm::BOTH {
                let w = a.arm(arm).get_deg(ArmJoint::WristBend).unwrap();
                assert!((w - wrist).abs() > 10.0, "wrist {wrist} yaw {yaw}: mirrored hand reads {w}");
            }
        }
    }
}

#[test]
fn pose_only_round_trip_uses_the_pose_knuckles() {
    let t = ArmTarget::table_row(3).unwrap();
    let (pose, _) = frame(&t, 30.0, false);
    let ing = Ingredients { neutral_unobserved_wrist: false, ..exact() };
    let a = reconstruct_with(&pose, None, &ReconstructOptions::default(), &ing);
    assert!(errors(&a, &t).iter().all(|e| *e < 0.1));
}

/// The torso's yaw from the world landmarks: the lifted shoulder line's depth difference is the
/// world's at the body's scale. A frontal T-pose whose world shoulder line is 30% wider than the
/// image's (MediaPipe's wide world shoulders) and turned by 2 degrees keeps its arms out sideways
/// (roll 180) within about that yaw; lifted from the shoulder width, the frame turns further and
/// the arms' roll follows it.
#[test]
fn torso_yaw_from_the_world_landmarks_ignores_a_wrong_shoulder_width() {
    let t = ArmTarget::table_row(1).unwrap();
    let (mut pose, hands) = frame(&t, 0.0, false);
    let wl = &mut pose.world_landmarks_m;
    let mid_x = (wl[11].x + wl[12].x) / 2.0;
    for i in [11, 13, 15, 17, 19, 21, 12, 14, 16, 18, 20, 22] {
        // The arms move out with their shoulder: only the shoulder line is wider.
        let shoulder = if i % 2 == 1 { 11 } else { 12 };
        wl[i].x += 0.3 * (wl[shoulder].x - mid_x);
    }
    let width = (wl[11].x - wl[12].x).abs();
    for i in [12, 14, 16, 18, 20, 22] {
        wl[i].z += width * 2f32.to_radians().tan();
    }
    let with = exact();
    let without = Ingredients { world_torso_yaw: false, ..with };
    let w = pose.image_width as f64;
    let s = lift::torso_scale(&pose).unwrap();
    let dz_px = |ing: &Ingredients| {
        let l = lift::lift_pose(&pose, ing.lift()).unwrap();
        (l.landmarks[12].z - l.landmarks[11].z) as f64 * w
    };
    let world_dz_px = (pose.world_landmarks_m[12].z - pose.world_landmarks_m[11].z) as f64 * s;
    assert!((dz_px(&with) - world_dz_px).abs() < 1e-3 * world_dz_px.abs(), "{} vs {world_dz_px}", dz_px(&with));
    assert!(dz_px(&without) > 1.5 * world_dz_px, "lifted {} vs world {world_dz_px}", dz_px(&without));
    let roll_error = |ing: &Ingredients| {
        let a = reconstruct_with(&pose, Some(&hands), &ReconstructOptions::default(), ing);
        Arm::BOTH
            .iter()
            .map(|&arm| circ(ArmJoint::ShoulderRoll, a.arm(arm).get_deg(ArmJoint::ShoulderRoll).unwrap(), 180.0))
            .fold(0.0, f64::max)
    };
    let (e_with, e_without) = (roll_error(&with), roll_error(&without));
    assert!(e_with < 3.0, "roll off by {e_with} with the world's yaw");
    assert!(e_without > 4.0, "roll off by only {e_without} with the lifted yaw");
}

/// An arm without a hand: the pose's hand points a few pixels from the wrist get their depth from
/// the world landmarks, not from lifting their image length (2D noise of a few pixels on a short
/// segment makes that depth noise): exact on noise-free landmarks with or without it, and its
/// forearm rotation nearer the truth under 2D noise on those points.
#[test]
fn pose_hand_points_take_the_world_depth() {
    let with = Ingredients { neutral_unobserved_wrist: false, ..exact() };
    let without = Ingredients { pose_hand_world_depth: false, ..with };
    let mut rng = Lcg(11);
    let (mut err_with, mut err_without) = (0.0, 0.0);
    for t in targets() {
        for yaw in [0.0, 30.0, 45.0] {
            let (mut pose, _) = frame(&t, yaw, false);
            scramble_image_depth(&mut pose);
            for ing in [with, without] {
                let a = reconstruct_with(&pose, None, &ReconstructOptions::default(), &ing);
                assert!(errors(&a, &t).iter().all(|e| *e < 0.1), "{t:?} yaw {yaw}: {:?}", errors(&a, &t));
            }
            let (w, h) = (pose.image_width as f64, pose.image_height as f64);
            for i in 17..=22 {
                pose.landmarks[i].x += (4.0 * rng.next() / w) as f32;
                pose.landmarks[i].y += (4.0 * rng.next() / h) as f32;
            }
            for (ing, sum) in [(with, &mut err_with), (without, &mut err_without)] {
                let a = reconstruct_with(&pose, None, &ReconstructOptions::default(), &ing);
                for arm in Arm::BOTH {
                    let got = a.arm(arm).get_deg(ArmJoint::ForearmRotation).unwrap();
                    *sum += circ(ArmJoint::ForearmRotation, got, t.evaluated_deg()[3]);
                }
            }
        }
    }
    assert!(err_with < err_without, "forearm error with the world depth {err_with}, lifted {err_without}");
}

/// Without a hand the wrist bend is the neutral 180 (a flexed wrist is not seen) and flagged by
/// the arm's PoseOnly source; forearm rotation keeps the pose palm's estimate; with the hand the
/// flexion is measured exactly.
#[test]
fn unobserved_wrist_reports_neutral_and_observed_wrist_is_exact() {
    let t = ArmTarget::new(45.0, 135.0, 180.0, 0.0, 240.0);
    let (pose, hands) = frame(&t, 30.0, false);
    let opts = ReconstructOptions::default();
    let a = reconstruct_with(&pose, None, &opts, &exact());
    for arm in Arm::BOTH {
        let set = a.arm(arm);
        assert_eq!(set.source(), mimic_common::AngleSource::PoseOnly);
        assert!((set.get_deg(ArmJoint::WristBend).unwrap() - 180.0).abs() < 1e-4);
        // The other angles are the pose's own (exact here: the pose knuckles are noise-free).
        assert!(circ(ArmJoint::ForearmRotation, set.get_deg(ArmJoint::ForearmRotation).unwrap(), 0.0) < 0.1);
        assert!((set.get_deg(ArmJoint::ElbowBend).unwrap() - 180.0).abs() < 0.1);
    }
    let with_hands = reconstruct_with(&pose, Some(&hands), &opts, &exact());
    assert!(errors(&with_hands, &t).iter().all(|e| *e < 0.1));
    // No forearm, no neutral: the gating never invents an arm.
    let none =
        PaperArmAngles { elbow_bend: None, forearm_rotation: Some(1.0), wrist_bend: Some(2.0), ..Default::default() };
    let g = gate_unobserved_wrist(&none);
    assert_eq!((g.forearm_rotation, g.wrist_bend), (Some(1.0), None));
}

/// The neutral wrist bend is the robot's resting wrist: config/nico.toml maps it onto each wrist
/// joint's `neutral_deg`.
#[test]
fn unobserved_neutral_angles_map_to_nicos_neutral_wrist() {
    let nico = mimic_nico::NicoConfig::load_default().expect("config/nico.toml");
    for (name, neutral_rad) in [("l_wrist_x", UNOBSERVED_WRIST_BEND_RAD), ("r_wrist_x", UNOBSERVED_WRIST_BEND_RAD)] {
        let joint = nico.joints.iter().find(|j| j.name == name).expect(name);
        let motor = crate::mapping::linear_map_deg(joint, neutral_rad.to_degrees());
        assert!((motor - joint.neutral_deg).abs() < 1e-9, "{name}: {motor} vs {}", joint.neutral_deg);
    }
}

#[test]
fn frontal_band_keeps_near_frontal_arms_in_front() {
    // Row 9/10 arms lie exactly in the frontal plane: with a small depth error behind it the
    // paper reports 225 instead of 135; the band keeps 135.
    let mut v = Vec3::new(1.0, 1.0, 0.0).normalize();
    v.z = 0.05;
    assert!(behind(&v, None));
    assert!(!behind(&v, Some(FRONTAL_BAND_SIN)));
    let roll_paper = paper::shoulder_roll(&v).unwrap().to_degrees();
    let roll_band = paper::shoulder_roll(&frontal(&v, Some(FRONTAL_BAND_SIN))).unwrap().to_degrees();
    assert!(roll_paper > 220.0 && (roll_band - 135.0).abs() < 0.2, "{roll_paper} {roll_band}");
    // Clearly behind (z = 0.5 of the length) is still behind.
    let w = Vec3::new(0.6, 0.62, 0.5);
    assert!(paper::shoulder_roll(&frontal(&w, Some(FRONTAL_BAND_SIN))).unwrap().to_degrees() > 180.0);
}

#[test]
fn forearm_reference_is_continuous_through_straight() {
    // A nearly straight T-pose arm bent by 3 degrees backwards (a noise-like bend out of the
    // canonical plane): the paper's reference follows the tiny bend and swings by 90 degrees,
    // the blended one stays on the straight-arm reference.
    let la = Vec3::new(1.0, 0.0, 0.0);
    let lrs = Vec3::new(-1.0, 0.0, 0.0);
    let lf = Vec3::new(1.0, 0.0, (3f64).to_radians().tan());
    let paper_base = paper::rotation_base(&la, &lf, &lrs).unwrap().normalize();
    let ing = Ingredients::default();
    let ours = rotation_base(&la, &lf, &lrs, &ing, None).unwrap().normalize();
    assert!((ours - Vec3::y()).norm() < 1e-9, "{ours:?}");
    assert!(paper_base.dot(&Vec3::y()).abs() < 0.1, "{paper_base:?}");
    // Clearly bent (60 degrees): the paper's bent-arm reference.
    let lf = Vec3::new(0.5, -(60f64).to_radians().sin(), 0.0);
    let ours = rotation_base(&la, &lf, &lrs, &ing, None).unwrap().normalize();
    let paper_base = paper::rotation_base(&la, &lf, &lrs).unwrap().normalize();
    assert!((ours - paper_base).norm() < 1e-9);
}

/// A small deterministic generator (no dependency): uniform in [-1, 1].
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

fn mean_error(noise_px: f64, depth_noise: f32, ing: Option<&Ingredients>) -> f64 {
    let mut rng = Lcg(7);
    let (mut sum, mut n) = (0.0, 0usize);
    for t in targets() {
        for yaw in [0.0, 30.0, 45.0] {
            let (mut pose, mut hands) = frame(&t, yaw, false);
            let (w, h) = (pose.image_width as f64, pose.image_height as f64);
            for l in pose.landmarks.iter_mut() {
                l.x += (noise_px * rng.next() / w) as f32;
                l.y += (noise_px * rng.next() / h) as f32;
                l.z += depth_noise * rng.next() as f32;
            }
            for hand in hands.hands.iter_mut() {
                for l in hand.landmarks.iter_mut() {
                    l.x += (0.3 * noise_px * rng.next() / w) as f32;
                    l.y += (0.3 * noise_px * rng.next() / h) as f32;
                    l.z += depth_noise * rng.next() as f32;
                }
            }
            let opts = ReconstructOptions::paper();
            let a = match ing {
                Some(ing) => reconstruct_with(&pose, Some(&hands), &opts, ing),
                None => crate::reconstruct(&pose, Some(&hands), &opts),
            };
            let want = t.evaluated_deg();
            for arm in Arm::BOTH {
                for (k, j) in JOINTS.iter().enumerate() {
                    if let Some(got) = a.arm(arm).get_deg(*j) {
                        sum += circ(*j, got, want[k]);
                        n += 1;
                    }
                }
            }
        }
    }
    sum / n as f64
}

#[test]
fn degrades_gracefully_with_noise_and_beats_the_paper_under_depth_noise() {
    // Without the straight-arm depth, which straightens one target's accidental view (see exact()).
    let ours = Ingredients { straight_arm_depth: StraightArmDepth::Off, ..Ingredients::default() };
    assert!(mean_error(0.0, 0.0, Some(&exact())) < 0.1);
    let clean = mean_error(0.0, 0.0, Some(&ours));
    let small = mean_error(2.0, 0.0, Some(&ours));
    let larger = mean_error(6.0, 0.0, Some(&ours));
    // The elbow's bias correction costs a fraction of a degree on noise-free bent arms.
    assert!(clean < 1.0, "{clean}");
    // Errors grow with the noise, and stay bounded: a few degrees for a few pixels.
    assert!(small > clean && larger > small, "{clean} {small} {larger}");
    assert!(small < 5.0 && larger < 12.0, "{small} {larger}");
    // MediaPipe-like depth noise (0.05 of the image width, ~64 px) hurts the paper's method
    // (which uses depth magnitudes) far more than ours (which only uses its sign).
    let ours_z = mean_error(2.0, 0.05, Some(&Ingredients::default()));
    let paper_z = mean_error(2.0, 0.05, None);
    assert!(ours_z < 0.6 * paper_z, "ours {ours_z} paper {paper_z}");
}

/// The depth fusion: agreeing noise-free evidence gives its depth; near the image plane the
/// length's bound holds against a world angle that says the limb points out of it; it is the
/// minimum of its cost, found against a dense search; a limb pointing at the camera gets its
/// length, a limb without length no depth.
#[test]
fn depth_fusion_keeps_the_length_bound_near_the_image_plane() {
    let e = Evidence::default();
    let (length_rel_sigma, world_angle_sigma_rad) = (e.length_rel_sigma, e.world_angle_sigma_rad);
    let fused_depth = |l: f64, d: f64, w: f64| lift::fused_depth(l, d, w, e);
    let (l, t) = (100.0, 40f64.to_radians());
    let d = l * t.cos();
    assert!((fused_depth(l, d, t) - d * t.tan()).abs() < 1e-6);
    // As long in the image as its length, the world says 30 degrees out of the plane.
    let w = 30f64.to_radians();
    assert!(fused_depth(l, l, w) < 0.8 * l * w.tan(), "{}", fused_depth(l, l, w));
    let sd = 1e-6 * l;
    let cost = |t: f64, d: f64, w: f64| {
        let var = (length_rel_sigma * l * t.cos()).powi(2) + sd * sd;
        (d - l * t.cos()).powi(2) / var + ((t - w) / world_angle_sigma_rad).powi(2)
    };
    for (d, w_deg) in [(100.0, 30.0), (60.0, 0.0), (99.0, 60.0), (20.0, 85.0), (80.0, 10.0), (105.0, 20.0)] {
        let w = f64::to_radians(w_deg);
        let m = fused_depth(l, d, w);
        // The elevation it chose, from its depth and its length estimate's projection.
        let best = (0..=90_000).map(|k| (k as f64 * 1e-3).to_radians()).map(|t| cost(t, d, w)).fold(f64::MAX, f64::min);
        let chosen = (0..=90_000)
            .map(|k| (k as f64 * 1e-3).to_radians())
            .filter(|t| {
                let (s, c) = t.sin_cos();
                let sl = length_rel_sigma * l;
                let lh = (l / (sl * sl) + d * c / (sd * sd)) / (1.0 / (sl * sl) + c * c / (sd * sd));
                (lh * s - m).abs() < 0.05
            })
            .map(|t| cost(t, d, w))
            .fold(f64::MAX, f64::min);
        assert!(chosen <= best + 1e-3, "d {d} w {w_deg}: {chosen} vs {best}");
    }
    assert!((fused_depth(l, 0.0, 1.5) - l).abs() < 1e-3);
    assert_eq!(fused_depth(0.0, 10.0, 0.3), 0.0);
}

/// The known-lengths test double the sign tests use: with the forward model's lengths the round
/// trip is exact although the world landmarks' forearms are 20% short.
#[test]
fn known_lengths_lift_exactly_without_the_world_lengths() {
    let ing = Ingredients { known_lengths: Some(known()), ..exact() };
    for t in targets() {
        for yaw in [0.0, 30.0, 45.0] {
            let (mut pose, hands) = frame(&t, yaw, false);
            for l in pose.world_landmarks_m.iter_mut().skip(13).take(4) {
                l.x *= 0.8;
                l.y *= 0.8;
                l.z *= 0.8;
            }
            let a = reconstruct_with(&pose, Some(&hands), &ReconstructOptions::default(), &ing);
            let e = errors(&a, &t);
            assert!(e.iter().all(|x| *x < 0.1), "{t:?} yaw {yaw}: {e:?}");
        }
    }
}

#[test]
fn elbow_sigma_by_hand() {
    // 2D error only: 3 px on 100 px limbs -> sqrt(2) * 0.03 rad.
    let s = elbow_sigma_deg(100.0, 100.0, f64::NAN, f64::NAN, 3.0).unwrap();
    assert!((s - (2f64.sqrt() * 0.03).to_degrees()).abs() < 1e-9, "{s}");
    // Depth uncertainty 4 px on the upper arm: its direction error 5 px / 100 px.
    let s = elbow_sigma_deg(100.0, 100.0, 4.0, 0.0, 3.0).unwrap();
    assert!((s - (0.05f64.hypot(0.03)).to_degrees()).abs() < 1e-9, "{s}");
    assert_eq!(elbow_sigma_deg(0.0, 100.0, 1.0, 1.0, 1.0), None);
}

#[test]
fn without_world_landmarks_it_falls_back_to_image_depth() {
    // A landmark source without world landmarks (all zero): no lifting, no hand-model depth, the
    // image depth as the paper uses it; still the exact round trip on noise-free landmarks.
    for t in [ArmTarget::table_row(3).unwrap(), ArmTarget::table_row(7).unwrap()] {
        let (mut pose, mut hands) = frame(&t, 30.0, false);
        pose.world_landmarks_m = [mimic_common::Landmark::default(); 33];
        for h in hands.hands.iter_mut() {
            h.world_landmarks_m = [mimic_common::Landmark::default(); 21];
        }
        let a = reconstruct_with(&pose, Some(&hands), &ReconstructOptions::default(), &exact());
        let e = errors(&a, &t);
        assert!(e.iter().all(|x| *x < 0.1), "{t:?}: {e:?}");
    }
}

#[test]
fn improved_is_the_default_and_paper_stays_selectable() {
    assert_eq!(crate::Method::default(), crate::Method::Improved);
    assert_eq!(ReconstructOptions::default().method, crate::Method::Improved);
    assert_eq!(ReconstructOptions::paper().method, crate::Method::Paper);
    let cfg = crate::ReconstructConfig::load_default().unwrap();
    assert_eq!(cfg.method, crate::Method::Improved, "config/reconstruct.toml");
    assert_eq!("paper".parse::<crate::Method>().unwrap(), crate::Method::Paper);
}

#[test]
fn palmar_offset_tells_a_right_hand_from_its_depth_mirror() {
    // A right hand seen palm-on (image axes: x right, y down, z away): wrist low, fingers up,
    // thumb on the image's right, the tips curled toward the camera (-z, the palmar side).
    let mut p = [[0.0; 3]; mimic_common::samples::HAND_LANDMARK_COUNT];
    p[5] = [20.0, -80.0, 0.0]; // index MCP
    p[9] = [0.0, -85.0, 0.0];
    p[17] = [-35.0, -70.0, 0.0]; // pinky MCP
    p[4] = [55.0, -60.0, -15.0]; // thumb tip
    for (tip, x) in [(8, 20.0), (12, 0.0), (16, -18.0), (20, -35.0)] {
        p[tip] = [x, -140.0, -25.0];
    }
    let right = lift::palmar_offset(&p).unwrap();
    // The weaker of the two cues when they agree: the thumb's 15 of an 85-long palm (the
    // fingertips' 25); the palm's normal here is along -z times its length.
    let palm = 85f64;
    assert!((right - 15.0 / palm).abs() < 1e-9, "{right}");
    let mirrored = p.map(|q| [q[0], q[1], -q[2]]);
    assert!((lift::palmar_offset(&mirrored).unwrap() + right).abs() < 1e-12);
    // The left hand is the right one mirrored in x: the other sign.
    let left = p.map(|q| [-q[0], q[1], q[2]]);
    assert!(lift::palmar_offset(&left).unwrap() < -0.1);
    // Degenerate palm: no normal.
    assert_eq!(lift::palmar_offset(&[[0.0; 3]; 21]), None);
    // Fingers curled palmar with the thumb swung dorsal of the palm: the cues disagree, abstain.
    let mut disagree = p;
    disagree[4][2] = 15.0;
    assert_eq!(lift::palmar_offset(&disagree), Some(0.0));
}

/// A forward-model hand with its fingertips and thumb tip curled toward the palmar side of the
/// arm it belongs to (`by`: fraction of the palm's length), in the image and the world landmarks
/// alike; 0, 5, 9 and 17 (all the angles use) unchanged.
fn curl_tips(hand: &mut mimic_common::samples::Hand, palmar_sign: f64, by: f64, w: f64, h: f64) {
    let pts =
        |l: &mimic_common::samples::Landmark, s: [f64; 3]| [l.x as f64 * s[0], l.y as f64 * s[1], l.z as f64 * s[2]];
    for (world, s) in [(false, [w, h, w]), (true, [1.0, 1.0, 1.0])] {
        let lms = if world { &mut hand.world_landmarks_m } else { &mut hand.landmarks };
        let p: Vec<[f64; 3]> = lms.iter().map(|l| pts(l, s)).collect();
        let sub = |a: [f64; 3], b: [f64; 3]| Vec3::new(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
        let n = sub(p[5], p[0]).cross(&sub(p[17], p[0])).normalize() * palmar_sign;
        let palm = sub(p[9], p[0]).norm();
        for tip in [4, 8, 12, 16, 20] {
            let q = Vec3::new(p[tip][0], p[tip][1], p[tip][2]) + n * (by * palm);
            lms[tip].x = (q.x / s[0]) as f32;
            lms[tip].y = (q.y / s[1]) as f32;
            lms[tip].z = (q.z / s[2]) as f32;
        }
    }
}

/// The combined fingers-and-thumb check on hands with curled tips: a correct hand is kept (exact
/// round trip), its depth mirror (the other hand's anatomy, as the hand model sometimes returns
/// it) is repaired to the exact angles, and with depth noise on the hand's 3D a correct hand is
/// still never mirrored while the mirrored one is still repaired.
#[test]
fn fingers_and_thumb_check_repairs_a_mirrored_curled_hand_and_keeps_a_correct_one() {
    let ing = exact();
    let mut rng = Lcg(11);
    for t in targets() {
        for (yaw, mirrored) in [(0.0, false), (30.0, false), (45.0, true)] {
            let (pose, mut hands) = frame(&t, yaw, mirrored);
            let (w, h) = (pose.image_width as f64, pose.image_height as f64);
            for slot in 0..2 {
                // Slot 0 is the subject's left hand (palmar side -n in image axes), 1 the right
                // (+n); a mirrored view shows each as the other.
                let right = (slot == 1) != mirrored;
                curl_tips(&mut hands.hands[slot], if right { 1.0 } else { -1.0 }, 0.3, w, h);
            }
            let opts = ReconstructOptions { image_mirrored: mirrored, ..ReconstructOptions::default() };
            let a = reconstruct_with(&pose, Some(&hands), &opts, &ing);
            assert!(errors(&a, &t).iter().all(|x| *x < 0.1), "{t:?} yaw {yaw}: {:?}", errors(&a, &t));
            let mut flipped = hands;
            for slot in 0..2 {
                flipped.hands[slot] = lift::mirror_hand_depth(&hands.hands[slot]);
            }
            let a = reconstruct_with(&pose, Some(&flipped), &opts, &ing);
            assert!(errors(&a, &t).iter().all(|x| *x < 0.1), "mirrored {t:?} yaw {yaw}: {:?}", errors(&a, &t));
            // Depth noise of 10% of the palm's length on every hand landmark (world and image).
            for (src, must_mirror) in [(hands, false), (flipped, true)] {
                let mut noisy = src;
                for hand in noisy.hands.iter_mut() {
                    for k in 0..21 {
                        let dz = 0.1 * rng.next();
                        hand.world_landmarks_m[k].z += (dz * 0.09) as f32;
                        hand.landmarks[k].z += (dz * 0.09 * 700.0 / w) as f32;
                    }
                }
                for (slot, arm) in [(0usize, Arm::Left), (1, Arm::Right)] {
                    let raw_arm = if mirrored { other_arm(arm) } else { arm };
                    let expected = if raw_arm == Arm::Right { 1.0 } else { -1.0 };
                    let off = lift::hand_palmar_offset(&noisy.hands[slot], w as u32, h as u32).unwrap() * expected;
                    assert_eq!(off < -lift::PALMAR_OFFSET_MIN, must_mirror, "{t:?} yaw {yaw} slot {slot}: {off}");
                }
            }
        }
    }
}

#[test]
fn mirroring_a_hand_twice_is_the_identity_and_keeps_its_2d() {
    let t = ArmTarget::table_row(3).unwrap();
    let (_, hands) = frame(&t, 30.0, false);
    let h = hands.hands[0];
    let m = lift::mirror_hand_depth(&h);
    assert!(h.landmarks.iter().zip(m.landmarks.iter()).all(|(a, b)| a.x == b.x && a.y == b.y));
    let back = lift::mirror_hand_depth(&m);
    for i in 0..21 {
        assert!((back.landmarks[i].z - h.landmarks[i].z).abs() < 1e-6);
        assert!((back.world_landmarks_m[i].z - h.world_landmarks_m[i].z).abs() < 1e-6);
    }
}

/// The forward model's hands are flat (tips in the palm plane): the check must abstain.
#[test]
fn hand_chirality_check_keeps_the_exact_round_trip() {
    for t in targets() {
        for (yaw, mirrored) in [(0.0, false), (30.0, false), (45.0, true)] {
            let (pose, hands) = frame(&t, yaw, mirrored);
            let opts = ReconstructOptions { image_mirrored: mirrored, ..ReconstructOptions::default() };
            let a = reconstruct_with(&pose, Some(&hands), &opts, &exact());
            let e = errors(&a, &t);
            assert!(e.iter().all(|x| *x < 0.1), "{t:?} yaw {yaw} mirrored {mirrored}: {e:?}");
        }
    }
}

/// Placement invariance of the improved method on the forward model's bodies (as the paper's
/// property test, over the views the method is meant for): moving, scaling and turning the body
/// changes no angle.
#[test]
fn moving_scaling_and_turning_the_body_changes_nothing() {
    let body = BodyModel::default();
    let mut worst = (0.0f64, String::new());
    for t in targets() {
        // Targets outside the forearm's anatomical range (a bent arm's rotation beyond 90 +- 90)
        // may, by design, get the in-range solution where the world's evidence is weak (a limb
        // near the image plane at 60 degrees of yaw): the pure geometry is checked on them.
        let bent = t.elbow_bend_deg < 150.0;
        let out_of_range = bent && ((t.forearm_rotation_deg - 90.0 + 180.0).rem_euclid(360.0) - 180.0).abs() > 90.0;
        let exact = || if out_of_range { Ingredients { anatomical_signs: false, ..exact() } } else { exact() };
        let reference = synthesize(&t, &t, &body, &Placement::default()).unwrap();
        let opts = ReconstructOptions::default();
        let a = reconstruct_with(&reference.pose, Some(&reference.hands), &opts, &exact());
        // With the elbow's bias correction (its uncertainty depends on the view, not on the
        // distance or position): invariant to scale and position.
        let a_default = reconstruct(&reference.pose, Some(&reference.hands), &opts);
        for yaw in [-60.0, -30.0, 0.0, 30.0, 60.0] {
            for (scale, neck) in [(300.0, [200.0, 100.0]), (1500.0, [900.0, 400.0])] {
                let moved = synthesize(
                    &t,
                    &t,
                    &body,
                    &Placement { yaw_deg: yaw, scale_px_per_m: scale, neck_px: neck, ..Default::default() },
                )
                .unwrap();
                let b = reconstruct_with(&moved.pose, Some(&moved.hands), &opts, &exact());
                let mut pairs = vec![(a, b)];
                if yaw == 0.0 && !out_of_range {
                    pairs.push((a_default, reconstruct(&moved.pose, Some(&moved.hands), &opts)));
                }
                for (arm, (a, b)) in Arm::BOTH.iter().flat_map(|&arm| pairs.iter().map(move |p| (arm, p))) {
                    for j in JOINTS {
                        let (x, y) = (a.arm(arm).get_deg(j).unwrap(), b.arm(arm).get_deg(j).unwrap());
                        let d = circ(j, x, y);
                        if d > worst.0 {
                            worst = (d, format!("{t:?} yaw {yaw} scale {scale} {arm} {j}: {x} vs {y}"));
                        }
                    }
                }
            }
        }
    }
    assert!(worst.0 < 0.1, "{}", worst.1);
}

#[test]
fn elbow_debias_by_hand() {
    let (pi, s) = (PI, 10f64.to_radians());
    // No uncertainty: unchanged.
    assert_eq!(debias_elbow(1.0, 0.0), 1.0);
    // Straight stays straight; a deviation within the noise reads as straight.
    assert_eq!(debias_elbow(pi, s), pi);
    assert_eq!(debias_elbow(pi - 0.5 * s, s), pi);
    // A clear bend loses sigma^2 / (2 d) to first order: 90 degrees with sigma 10 -> 89.44.
    let e = debias_elbow(std::f64::consts::FRAC_PI_2, s).to_degrees();
    assert!((e - (180.0 - (90f64.powi(2) - 100.0).sqrt())).abs() < 1e-9, "{e}");
    // Monotonic: a larger measured bend stays a larger corrected bend.
    assert!(debias_elbow(2.0, s) < debias_elbow(2.5, s));
}

/// Straight and bent arms under MediaPipe-like 2D noise (6 px, 0.05 image-width depth noise):
/// the correction removes most of the straight arms' noise bias (a noisy straight arm always
/// reads as bent) and costs the bent arms little.
#[test]
fn elbow_debias_lowers_the_straight_arm_bias_under_noise() {
    let straight =
        [ArmTarget::table_row(1).unwrap(), ArmTarget::table_row(7).unwrap(), ArmTarget::table_row(2).unwrap()];
    let bent = [
        ArmTarget::table_row(3).unwrap(),
        ArmTarget::table_row(11).unwrap(),
        ArmTarget::new(45.0, 135.0, 45.0, 180.0, 180.0),
    ];
    let elbow_error = |targets: &[ArmTarget], ing: &Ingredients| {
        let mut rng = Lcg(11);
        let (mut sum, mut n) = (0.0, 0);
        for t in targets {
            for yaw in [0.0, 30.0, 45.0] {
                for _ in 0..8 {
                    let (mut pose, hands) = frame(t, yaw, false);
                    let (w, h) = (pose.image_width as f64, pose.image_height as f64);
                    for l in pose.landmarks.iter_mut() {
                        l.x += (6.0 * rng.next() / w) as f32;
                        l.y += (6.0 * rng.next() / h) as f32;
                        l.z += 0.05 * rng.next() as f32;
                    }
                    let a = reconstruct_with(&pose, Some(&hands), &ReconstructOptions::default(), ing);
                    for arm in Arm::BOTH {
                        sum += (a.arm(arm).get_deg(ArmJoint::ElbowBend).unwrap() - t.elbow_bend_deg).abs();
                        n += 1;
                    }
                }
            }
        }
        sum / n as f64
    };
    let (on, off) = (Ingredients::default(), exact());
    let (straight_on, straight_off) = (elbow_error(&straight, &on), elbow_error(&straight, &off));
    let (bent_on, bent_off) = (elbow_error(&bent, &on), elbow_error(&bent, &off));
    eprintln!("straight {straight_on:.2} vs {straight_off:.2}, bent {bent_on:.2} vs {bent_off:.2}");
    assert!(straight_on < 0.7 * straight_off, "straight arms: {straight_on} with vs {straight_off} without");
    assert!(bent_on < bent_off + 1.5, "bent arms: {bent_on} with vs {bent_off} without");
}

/// Weak, wrong-signed world evidence on one limb (its world depth difference reversed and cut to a
/// quarter, as MediaPipe's often reads an arm out of the image plane) with exact lengths (the
/// known-lengths test double, depth magnitudes from the lengths): the world's sign puts the forearm outside its
/// pronation range, the anatomical choice recovers the posture exactly.
#[test]
fn anatomical_signs_repair_weak_wrong_world_signs() {
    let base = Ingredients { known_lengths: Some(known()), ..exact() };
    let opts = ReconstructOptions::default();
    let cases = [
        (ArmTarget::new(30.0, 100.0, 60.0, 60.0, 180.0), anatomy::SignFlip { upper_arm: false, forearm: true }),
        (ArmTarget::new(90.0, 160.0, 90.0, 170.0, 180.0), anatomy::SignFlip { upper_arm: true, forearm: false }),
    ];
    for (t, flip) in cases {
        let (mut pose, hands) = frame(&t, 0.0, false);
        for raw in Arm::BOTH {
            let idx = prepare::ArmIndices::of(raw);
            let wl = &mut pose.world_landmarks_m;
            let hand = [idx.pinky, idx.index, idx.index + 2];
            // -1.25 x the depth difference: reversed and a quarter of its size.
            if flip.upper_arm {
                let d = -1.25 * (wl[idx.elbow].z - wl[idx.shoulder].z);
                for i in [idx.elbow, idx.wrist].into_iter().chain(hand) {
                    wl[i].z += d;
                }
            }
            if flip.forearm {
                let d = -1.25 * (wl[idx.wrist].z - wl[idx.elbow].z);
                for i in [idx.wrist].into_iter().chain(hand) {
                    wl[i].z += d;
                }
            }
        }
        let on = errors(&reconstruct_with(&pose, Some(&hands), &opts, &base), &t);
        assert!(on.iter().all(|e| *e < 0.1), "{t:?} {flip:?}: {on:?}");
        let off =
            errors(&reconstruct_with(&pose, Some(&hands), &opts, &Ingredients { anatomical_signs: false, ..base }), &t);
        assert!(off.iter().any(|e| *e > 30.0), "{t:?} {flip:?}: the world's sign alone should fail: {off:?}");
    }
}

#[test]
fn flipping_an_arms_depth_twice_is_the_identity_and_keeps_the_2d() {
    let t = ArmTarget::new(120.0, 140.0, 90.0, 60.0, 200.0);
    let (pose, _) = frame(&t, 30.0, false);
    let idx = prepare::ArmIndices::of(Arm::Left);
    for flip in anatomy::SignFlip::ALTERNATIVES {
        let mut p = pose;
        anatomy::flip_arm_depth(&mut p, idx, flip);
        for (a, b) in p.landmarks.iter().zip(pose.landmarks.iter()) {
            assert_eq!((a.x, a.y), (b.x, b.y));
        }
        // The elbow mirrored about the shoulder in depth, the wrist about the elbow.
        let lm = &pose.landmarks;
        let (dz_u, dz_f) = (lm[13].z - lm[11].z, lm[15].z - lm[13].z);
        let (fu, ff) = (p.landmarks[13].z - p.landmarks[11].z, p.landmarks[15].z - p.landmarks[13].z);
        assert!((fu - if flip.upper_arm { -dz_u } else { dz_u }).abs() < 1e-6);
        assert!((ff - if flip.forearm { -dz_f } else { dz_f }).abs() < 1e-6);
        // The other arm is untouched.
        for i in [12, 14, 16, 18, 20, 22] {
            assert_eq!(p.landmarks[i], pose.landmarks[i]);
        }
        anatomy::flip_arm_depth(&mut p, idx, flip);
        for (a, b) in p.landmarks.iter().zip(pose.landmarks.iter()) {
            assert!((a.z - b.z).abs() < 1e-6);
        }
    }
}

#[test]
fn anatomical_penalty_and_evidence_by_hand() {
    use anatomy::*;
    let (t, _) = frame(&ArmTarget::new(90.0, 180.0, 90.0, 90.0, 180.0), 0.0, false);
    let body = prepare::prepare(&t, None, &ReconstructOptions::default()).unwrap();
    let mut points = *body.arm(Arm::Left);
    points.source = mimic_common::AngleSource::HandSubstituted;
    let deg = |d: f64| Some(d.to_radians());
    let angles = |elbow: f64, fr: f64, wrist: f64| PaperArmAngles {
        elbow_bend: deg(elbow),
        forearm_rotation: deg(fr),
        wrist_bend: deg(wrist),
        ..Default::default()
    };
    let band = STRAIGHT_BLEND_DEG;
    // Inside every range: free.
    assert_eq!(penalty(&angles(90.0, 170.0, 110.0), &points, band), 0.0);
    // Pronation 10 beyond its range: 1/2; far beyond: capped.
    assert!((penalty(&angles(90.0, 190.0, 180.0), &points, band) - 0.5).abs() < 1e-9);
    assert!((penalty(&angles(90.0, 300.0, 180.0), &points, band) - RANGE_COST_CAP).abs() < 1e-9);
    // A straight arm has no pronation to limit; a pose-only palm is not judged.
    assert_eq!(penalty(&angles(180.0, 300.0, 180.0), &points, band), 0.0);
    let mut pose_only = points;
    pose_only.source = mimic_common::AngleSource::PoseOnly;
    assert_eq!(penalty(&angles(90.0, 300.0, 300.0), &pose_only, band), 0.0);
    // Elbow flexed past 150 (interior 20): 10 beyond; wrist extended 80 (limit 70): 10 beyond.
    assert!((penalty(&angles(20.0, 90.0, 180.0), &points, band) - 0.5).abs() < 1e-9);
    assert!((penalty(&angles(90.0, 90.0, 260.0), &points, band) - 0.5).abs() < 1e-9);
    // Evidence: flipping a limb costs 2 |w| m / sigma^2, nothing for a limb in the image plane.
    let e = SignEvidence { world_sine: [-0.2, 0.5], lifted_sine: [0.3, 0.0] };
    let sigma = Evidence::default().world_angle_sigma_rad;
    let s2 = sigma.powi(2);
    assert_eq!(e.flip_cost(SignFlip::NONE, sigma), 0.0);
    assert!((e.flip_cost(SignFlip { upper_arm: true, forearm: false }, sigma) - 2.0 * 0.2 * 0.3 / s2).abs() < 1e-12);
    assert_eq!(e.flip_cost(SignFlip { upper_arm: false, forearm: true }, sigma), 0.0);
}

/// Reverses an arm's world depth differences (both limbs) and cuts them to a tenth: weak,
/// wrong-signed evidence.
fn reverse_world_depth(pose: &mut PoseLandmarks, raw: Arm) {
    let idx = prepare::ArmIndices::of(raw);
    let wl = &mut pose.world_landmarks_m;
    let hand = [idx.pinky, idx.index, idx.index + 2];
    let d = -1.1 * (wl[idx.elbow].z - wl[idx.shoulder].z);
    for i in [idx.elbow, idx.wrist].into_iter().chain(hand) {
        wl[i].z += d;
    }
    let d = -1.1 * (wl[idx.wrist].z - wl[idx.elbow].z);
    for i in [idx.wrist].into_iter().chain(hand) {
        wl[i].z += d;
    }
}

/// A straight arm 30 degrees in front of the frontal plane: both depth solutions are anatomical
/// (30 degrees behind is within the shoulder's extension), so only time can tell them apart. After
/// a frame with the right evidence, a frame with weak wrong-signed world depth keeps the previous
/// frame's side; alone, or after a long gap, it takes the world's (wrong) side.
#[test]
fn sign_tracker_keeps_the_previous_frames_side_against_weak_evidence() {
    let t = ArmTarget::new(90.0, 150.0, 180.0, 180.0, 180.0);
    let ing = Ingredients { known_lengths: Some(known()), ..exact() };
    let opts = ReconstructOptions::default();
    let (good, hands) = frame(&t, 0.0, false);
    let mut bad = good;
    for raw in Arm::BOTH {
        reverse_world_depth(&mut bad, raw);
    }
    let alone = errors(&reconstruct_with(&bad, Some(&hands), &opts, &ing), &t);
    assert!(alone.iter().any(|e| *e > 30.0), "the wrong evidence alone should mislead: {alone:?}");
    let mut tracker = anatomy::SignTracker::new();
    let first = errors(&tracker.reconstruct(&good, Some(&hands), &opts, &ing, 0), &t);
    assert!(first.iter().all(|e| *e < 0.1), "{first:?}");
    let next = errors(&tracker.reconstruct(&bad, Some(&hands), &opts, &ing, 33_333_333), &t);
    assert!(next.iter().all(|e| *e < 0.1), "{next:?}");
    // A gap longer than the prior's reach: the frame stands alone.
    let mut tracker = anatomy::SignTracker::new();
    tracker.reconstruct(&good, Some(&hands), &opts, &ing, 0);
    let late = errors(&tracker.reconstruct(&bad, Some(&hands), &opts, &ing, 2_000_000_000), &t);
    assert_eq!(late, alone);
    // Off: the tracker is the stateless method.
    let off = Ingredients { temporal_signs: false, ..ing };
    let mut tracker = anatomy::SignTracker::new();
    tracker.reconstruct(&good, Some(&hands), &opts, &off, 0);
    assert_eq!(errors(&tracker.reconstruct(&bad, Some(&hands), &opts, &off, 33_333_333), &t), alone);
}

/// The stream reconstructor on noise-free consecutive frames of anatomical postures gives every
/// frame's own answer (the previous frame agrees with it), and the paper's method unchanged.
#[test]
fn stream_reconstructor_on_consecutive_noise_free_frames_is_exact() {
    let mut stream = crate::StreamReconstructor::new();
    let opts = ReconstructOptions::default();
    let paper_opts = ReconstructOptions { method: crate::Method::Paper, ..ReconstructOptions::default() };
    let mut paper_stream = crate::StreamReconstructor::new();
    for (k, row) in [1, 3, 4, 7, 8, 11].into_iter().enumerate() {
        let t = ArmTarget::table_row(row).unwrap();
        let (mut pose, hands) = frame(&t, 30.0, false);
        pose.meta.media_ns = k as u64 * 33_333_333;
        let a = stream.reconstruct(&pose, Some(&hands), &opts);
        assert_eq!(a, reconstruct(&pose, Some(&hands), &opts), "row {row}");
        assert_eq!(
            paper_stream.reconstruct(&pose, Some(&hands), &paper_opts),
            crate::reconstruct(&pose, Some(&hands), &paper_opts)
        );
    }
}

/// In video, a hand lost for a frame: the forearm rotation last measured with the hand fades into
/// the pose palm's with [`anatomy::HELD_PALM_DECAY_S`]; after a long gap only the pose palm's is
/// left; off, the frame alone. The wrist bend is the neutral one throughout.
#[test]
fn sign_tracker_holds_a_lost_hands_palm_and_fades_it() {
    let t = ArmTarget::new(90.0, 180.0, 90.0, 90.0, 210.0);
    let (pose, hands) = frame(&t, 0.0, false);
    // Without the hand the pose's own palm reads another forearm rotation: its index point
    // 3 cm nearer the camera in the world landmarks.
    let mut lost_pose = pose;
    lost_pose.world_landmarks_m[19].z -= 0.03;
    let opts = ReconstructOptions::default();
    let angle = |a: &ArmAngles, j: ArmJoint| a.arm(Arm::Left).get_deg(j).unwrap();
    let own = angle(&reconstruct_with(&lost_pose, None, &opts, &exact()), ArmJoint::ForearmRotation);
    assert!(circ(ArmJoint::ForearmRotation, own, 90.0) > 10.0, "the pose palm reads {own}");
    for (dt_ns, ing) in [
        (33_333_333u64, exact()),
        (5_000_000_000, exact()),
        (33_333_333, Ingredients { hold_unobserved_palm: false, ..exact() }),
    ] {
        let mut tracker = anatomy::SignTracker::new();
        let seen = tracker.reconstruct(&pose, Some(&hands), &opts, &ing, 0);
        assert!((angle(&seen, ArmJoint::WristBend) - 210.0).abs() < 0.1);
        let lost = tracker.reconstruct(&lost_pose, None, &opts, &ing, dt_ns);
        let w =
            if ing.hold_unobserved_palm { (-(dt_ns as f64 * 1e-9) / anatomy::HELD_PALM_DECAY_S).exp() } else { 0.0 };
        // The held forearm rotation along the shorter arc from the pose palm's.
        let d = (90.0 - own + 180.0f64).rem_euclid(360.0) - 180.0;
        let want = (own + w * d).rem_euclid(360.0);
        let fr = angle(&lost, ArmJoint::ForearmRotation);
        assert!(circ(ArmJoint::ForearmRotation, fr, want) < 0.1, "dt {dt_ns}: {fr} vs {want}");
        // The wrist is not held: the neutral one of an arm without a hand.
        assert!((angle(&lost, ArmJoint::WristBend) - 180.0).abs() < 1e-3, "dt {dt_ns}");
        assert_eq!(lost.arm(Arm::Left).source(), mimic_common::AngleSource::PoseOnly);
    }
}

/// The world landmarks' arms shortened by `k` about their shoulders (MediaPipe's world upper arm
/// is about 0.8 of the true length relative to its torso), image landmarks unchanged.
fn shorten_world_arms(pose: &mut PoseLandmarks, k: f32) {
    for arm in Arm::BOTH {
        shorten_world_arm(pose, arm, k);
    }
}

/// One arm's world landmarks scaled by `k` about its shoulder.
fn shorten_world_arm(pose: &mut PoseLandmarks, arm: Arm, k: f32) {
    let (s, chain) = match arm {
        Arm::Left => (11usize, [13usize, 15, 17, 19, 21]),
        Arm::Right => (12, [14, 16, 18, 20, 22]),
    };
    let o = pose.world_landmarks_m[s];
    for i in chain {
        let l = &mut pose.world_landmarks_m[i];
        (l.x, l.y, l.z) = (o.x + k * (l.x - o.x), o.y + k * (l.y - o.y), o.z + k * (l.z - o.z));
    }
}

/// Shoulder pitch from the lift with bilateral lengths, every other angle from the own world
/// lengths (the default): on noisy landmarks of a turned body with short world arms (MediaPipe's)
/// and the right arm in the image plane (its image length bounds the left's), pitch is the
/// bilateral lift's and every other angle the own lift's (without the option, pitch too).
#[test]
fn pitch_takes_the_bilateral_lift_and_the_other_angles_the_own_one() {
    let split = Ingredients { straight_arm_depth: StraightArmDepth::Off, ..Ingredients::default() };
    let own = Ingredients { pitch_bilateral_lift: false, ..split };
    let mut rng = Lcg(5);
    let mut pitch_differs = false;
    for mirrored in [false, true] {
        let opts = ReconstructOptions { image_mirrored: mirrored, ..ReconstructOptions::default() };
        for t in targets() {
            for yaw in [0.0, 30.0, 45.0] {
                let placement = Placement { yaw_deg: yaw, mirrored, ..Placement::default() };
                let f = synthesize(&t, &ArmTarget::table_row(1).unwrap(), &BodyModel::default(), &placement).unwrap();
                let (mut pose, hands) = (f.pose, f.hands);
                shorten_world_arms(&mut pose, 0.8);
                for l in pose.landmarks.iter_mut() {
                    l.x += (4.0 * rng.next() / pose.image_width as f64) as f32;
                    l.y += (4.0 * rng.next() / pose.image_height as f64) as f32;
                }
                let (s, n) = (
                    reconstruct_with(&pose, Some(&hands), &opts, &split),
                    reconstruct_with(&pose, Some(&hands), &opts, &own),
                );
                // Pitch from the bilateral lift's points directly.
                let lifted = lift::lift_pose(
                    &pose,
                    lift::Lift {
                        lengths: lift::LimbLengths::Bilateral,
                        evidence: Evidence::default(),
                        world_shoulder_line: false,
                    },
                )
                .unwrap();
                let body = prepare::prepare(&lifted, None, &opts).unwrap();
                for arm in Arm::BOTH {
                    for j in JOINTS {
                        let (got, other) = (s.arm(arm).get_rad(j), n.arm(arm).get_rad(j));
                        if j != ArmJoint::ShoulderPitch {
                            assert_eq!(got, other, "{t:?} yaw {yaw} {arm} {j}");
                            continue;
                        }
                        let want = paper::shoulder_pitch(&body.arm(arm).upper_arm()).unwrap() as f32;
                        assert!((got.unwrap() - want).abs() < 1e-5, "{t:?} yaw {yaw} {arm}: {got:?} vs {want}");
                        pitch_differs |= (want - other.unwrap()).abs() > 1e-3;
                    }
                }
            }
        }
    }
    // The two lifts do differ somewhere (the test can fail).
    assert!(pitch_differs);
}

#[test]
fn generic_view_cost_by_hand() {
    // A 90-degree bend that looks straight (within s = 10): ln(90 / 10).
    assert!((anatomy::generic_view_cost(90.0, 2.0, 10.0) - 9f64.ln()).abs() < 1e-12);
    // Seen as bent as it is, or bent less in 3D than in the image: free.
    assert_eq!(anatomy::generic_view_cost(60.0, 60.0, 10.0), 0.0);
    assert_eq!(anatomy::generic_view_cost(20.0, 50.0, 10.0), 0.0);
    // Within the image's resolution either way: free; capped; undefined input: free.
    assert_eq!(anatomy::generic_view_cost(8.0, 1.0, 10.0), 0.0);
    assert_eq!(anatomy::generic_view_cost(179.0, 0.0, 1.0), anatomy::RANGE_COST_CAP);
    assert_eq!(anatomy::generic_view_cost(f64::NAN, 0.0, 10.0), 0.0);
}

/// A straight arm 30 degrees in front of the frontal plane whose upper arm alone has weak,
/// wrong-signed world depth (reversed, a tenth of its size; the forearm's is right), the dev set's
/// commonest confident sign error: the world's signs bend it by 60 degrees in 3D, which both
/// depth solutions of the upper arm allow anatomically, while the image shows it straight. The
/// generic viewpoint picks the straight arm, exactly; without it the bend stays. Without a hand,
/// so that no palm range decides it.
#[test]
fn generic_viewpoint_keeps_a_straight_looking_arm_straight() {
    let t = ArmTarget::new(90.0, 150.0, 180.0, 180.0, 180.0);
    let base = Ingredients { known_lengths: Some(known()), ..exact() };
    let opts = ReconstructOptions::default();
    let (mut pose, _) = frame(&t, 0.0, false);
    for raw in Arm::BOTH {
        let idx = prepare::ArmIndices::of(raw);
        let wl = &mut pose.world_landmarks_m;
        let hand = [idx.pinky, idx.index, idx.index + 2];
        let d = -1.1 * (wl[idx.elbow].z - wl[idx.shoulder].z);
        for i in [idx.elbow, idx.wrist].into_iter().chain(hand) {
            wl[i].z += d;
        }
    }
    let on = errors(&reconstruct_with(&pose, None, &opts, &base), &t);
    assert!(on.iter().all(|e| *e < 0.1), "{on:?}");
    let off = errors(&reconstruct_with(&pose, None, &opts, &Ingredients { generic_view_signs: false, ..base }), &t);
    assert!(off[2] > 30.0 && off[7] > 30.0, "the world's signs alone should bend both elbows: {off:?}");
}

/// Every angle but shoulder pitch lifts each limb with its own world length (the default): a
/// left arm whose world limbs alone are short changes the left arm's angles and no right-arm
/// angle but pitch (whose lift's bilateral lengths couple the arms, as its lifted right elbow
/// shows).
#[test]
fn own_world_lengths_keep_one_arms_length_error_out_of_the_other_arm() {
    let body = BodyModel::default();
    let (left, right) = (ArmTarget::table_row(7).unwrap(), ArmTarget::table_row(4).unwrap());
    let f = synthesize(&left, &right, &body, &Placement { yaw_deg: 30.0, ..Placement::default() }).unwrap();
    let mut short_left = f.pose;
    shorten_world_arm(&mut short_left, Arm::Left, 0.8);
    let opts = ReconstructOptions::default();
    let (a, b) = (reconstruct(&f.pose, Some(&f.hands), &opts), reconstruct(&short_left, Some(&f.hands), &opts));
    let moved = |arm: Arm, j: ArmJoint| (a.arm(arm).get_rad(j).unwrap() - b.arm(arm).get_rad(j).unwrap()).abs() > 1e-4;
    assert!(JOINTS.iter().any(|j| moved(Arm::Left, *j)), "left arm unchanged");
    let right_moved: Vec<ArmJoint> =
        JOINTS.iter().copied().filter(|j| *j != ArmJoint::ShoulderPitch && moved(Arm::Right, *j)).collect();
    assert!(right_moved.is_empty(), "right arm's {right_moved:?}");
    let elbow_dz = |p: &PoseLandmarks, lengths| {
        let l = lift::lift_pose(p, lift::Lift { lengths, evidence: Evidence::default(), world_shoulder_line: false })
            .unwrap();
        l.landmarks[14].z - l.landmarks[12].z
    };
    let bilateral = lift::LimbLengths::Bilateral;
    assert!((elbow_dz(&f.pose, bilateral) - elbow_dz(&short_left, bilateral)).abs() > 1e-4);
    let own = lift::LimbLengths::OwnWorld;
    assert_eq!(elbow_dz(&f.pose, own), elbow_dz(&short_left, own));
}

/// Both shoulder landmarks raised along the torso by `fraction` of the torso's unbiased image
/// height: the pose model marking the top of the shoulder instead of the joint centre.
fn raise_shoulders(pose: &mut PoseLandmarks, fraction: f64) {
    let (w, h) = (pose.image_width as f64, pose.image_height as f64);
    let lm = &pose.landmarks;
    let mid = |a: usize, b: usize| [(lm[a].x + lm[b].x) as f64 * 0.5 * w, (lm[a].y + lm[b].y) as f64 * 0.5 * h];
    let (s, hp) = (mid(11, 12), mid(23, 24));
    let up = [s[0] - hp[0], s[1] - hp[1]];
    for i in [11, 12] {
        pose.landmarks[i].x += (fraction * up[0] / w) as f32;
        pose.landmarks[i].y += (fraction * up[1] / h) as f32;
    }
}

#[test]
fn t_pose_calibration_puts_raised_shoulder_landmarks_back_on_the_joints() {
    const RAISE: f64 = 0.04;
    let (mut t_pose, _) = frame(&ArmTarget::table_row(1).unwrap(), 0.0, false);
    raise_shoulders(&mut t_pose, RAISE);
    assert!(BodyCalibration::is_t_pose(&t_pose));
    let c = BodyCalibration::from_t_pose(&t_pose).unwrap();
    // Measured on the raised torso, which is (1 + RAISE) times the true one.
    assert!((c.shoulder_drop_per_torso - RAISE / (1.0 + RAISE)).abs() < 1e-4, "{c:?}");
    let calibrated = Ingredients { calibration: Some(c), ..exact() };
    let mut worst_uncalibrated = 0.0f64;
    for t in targets() {
        for yaw in [0.0, 30.0, 45.0] {
            for mirrored in [false, true] {
                let (mut pose, hands) = frame(&t, yaw, mirrored);
                raise_shoulders(&mut pose, RAISE);
                let opts = ReconstructOptions { image_mirrored: mirrored, ..ReconstructOptions::default() };
                let e = errors(&reconstruct_with(&pose, Some(&hands), &opts, &calibrated), &t);
                assert!(e.iter().all(|x| *x < 0.1), "{t:?} yaw {yaw} mirrored {mirrored}: {e:?}");
                let e = errors(&reconstruct_with(&pose, Some(&hands), &opts, &exact()), &t);
                worst_uncalibrated = e.iter().fold(worst_uncalibrated, |m, x| m.max(*x));
            }
        }
    }
    // Uncalibrated, the raised shoulders tilt the upper arms.
    assert!(worst_uncalibrated > 2.0, "{worst_uncalibrated}");
    // A shoulder far off its arms' lines is no clean T-pose: no calibration from it.
    let (mut shrug, _) = frame(&ArmTarget::table_row(1).unwrap(), 0.0, false);
    raise_shoulders(&mut shrug, 0.2);
    assert!(BodyCalibration::from_t_pose(&shrug).is_none());
    // A calibration without offset changes nothing.
    let (pose, hands) = frame(&ArmTarget::table_row(3).unwrap(), 30.0, false);
    let zero = BodyCalibration { shoulder_drop_per_torso: 0.0 };
    assert_eq!(
        reconstruct_with(
            &pose,
            Some(&hands),
            &ReconstructOptions::default(),
            &Ingredients { calibration: Some(zero), ..exact() }
        ),
        reconstruct_with(&pose, Some(&hands), &ReconstructOptions::default(), &exact())
    );
}

#[test]
fn t_pose_detector_wants_straight_arms_out_sideways_facing_the_camera() {
    let t_pose = ArmTarget::table_row(1).unwrap();
    assert!(BodyCalibration::is_t_pose(&frame(&t_pose, 0.0, false).0));
    assert!(BodyCalibration::is_t_pose(&frame(&t_pose, 0.0, true).0));
    // Turned away from the camera: the world shoulder line shows it.
    assert!(!BodyCalibration::is_t_pose(&frame(&t_pose, 30.0, false).0));
    // Bent, lowered or raised arms.
    for row in [2, 3, 4, 11] {
        let t = ArmTarget::table_row(row).unwrap();
        assert!(!BodyCalibration::is_t_pose(&frame(&t, 0.0, false).0), "row {row}");
    }
    assert!(!BodyCalibration::is_t_pose(&frame(&ArmTarget::new(150.0, 120.0, 180.0, 180.0, 180.0), 0.0, false).0));
    // An arm the model cannot see.
    let (mut pose, _) = frame(&t_pose, 0.0, false);
    pose.landmarks[15].visibility = 0.2;
    assert!(!BodyCalibration::is_t_pose(&pose));
    // Straight horizontal arms pointing across the body (each arm's elbow and wrist reflected
    // about its own shoulder in the image): not outward.
    let (mut pose, _) = frame(&t_pose, 0.0, false);
    for (i, shoulder) in [(13, 11), (15, 11), (14, 12), (16, 12)] {
        pose.landmarks[i].x = 2.0 * pose.landmarks[shoulder].x - pose.landmarks[i].x;
    }
    assert!(!BodyCalibration::is_t_pose(&pose));
    // Mean of calibrations.
    let c = BodyCalibration::from_t_pose(&frame(&t_pose, 0.0, false).0).unwrap();
    let c2 = BodyCalibration { shoulder_drop_per_torso: c.shoulder_drop_per_torso + 0.02 };
    let m = BodyCalibration::mean(&[c, c2]).unwrap();
    assert!((m.shoulder_drop_per_torso - c.shoulder_drop_per_torso - 0.01).abs() < 1e-12);
    assert!(BodyCalibration::mean(&[]).is_none());
}

/// A stream calibrates on the person's first T-pose frames, reconstructs exactly from then on
/// despite raised shoulder landmarks, forgets the person after an absence, and never calibrates
/// with `t_pose_frames = 0`.
#[test]
fn stream_calibrates_on_the_t_pose_and_forgets_an_absent_person() {
    const RAISE: f64 = 0.04;
    const FRAME_NS: u64 = 33_333_333;
    let opts = ReconstructOptions::default();
    let cfg = crate::config::CalibrationConfig { t_pose_frames: 3, forget_after_s: 1.0 };
    let mut stream = crate::StreamReconstructor::with_calibration(&cfg, None);
    let mut never = crate::StreamReconstructor::with_calibration(
        &crate::config::CalibrationConfig { t_pose_frames: 0, ..cfg.clone() },
        None,
    );
    let mut t_ns = 0u64;
    let feed = |stream: &mut crate::StreamReconstructor, t: &ArmTarget, t_ns: u64| {
        let (mut pose, hands) = frame(t, 0.0, false);
        raise_shoulders(&mut pose, RAISE);
        pose.meta.media_ns = t_ns;
        stream.reconstruct_with_events(&pose, Some(&hands), &opts)
    };
    let t_pose = ArmTarget::table_row(1).unwrap();
    let goal_post = ArmTarget::table_row(3).unwrap();
    // A goal post before the T-pose: uncalibrated, the raised shoulders show.
    let (a, event) = feed(&mut stream, &goal_post, t_ns);
    assert!(event.is_none() && stream.calibration().is_none());
    let before = errors(&a, &goal_post);
    for k in 0..3 {
        t_ns += FRAME_NS;
        let (_, event) = feed(&mut stream, &t_pose, t_ns);
        feed(&mut never, &t_pose, t_ns);
        match (k, event) {
            (2, Some(CalibrationEvent::Calibrated(c))) => {
                assert!((c.shoulder_drop_per_torso - RAISE / (1.0 + RAISE)).abs() < 1e-4, "{c:?}")
            }
            (0 | 1, None) => {}
            other => panic!("T-pose frame {k}: {other:?}"),
        }
    }
    assert!(never.calibration().is_none());
    t_ns += FRAME_NS;
    let (a, _) = feed(&mut stream, &goal_post, t_ns);
    // As the true shoulders give (the shipped ingredients: the elbow's noise-bias correction
    // shrinks the bend of noise-free input a little, calibrated or not).
    let (truth_pose, hands) = frame(&goal_post, 0.0, false);
    let want = errors(&reconstruct(&truth_pose, Some(&hands), &opts), &goal_post);
    let after = errors(&a, &goal_post);
    assert!(after.iter().zip(&want).all(|(a, w)| (a - w).abs() < 0.01), "{after:?} vs {want:?}");
    assert!(before.iter().zip(&want).any(|(b, w)| (b - w).abs() > 1.0), "{before:?} vs {want:?}");
    // Nobody for less than forget_after_s keeps the calibration; longer clears it.
    let absent =
        PoseLandmarks { meta: SampleMeta { media_ns: t_ns + 500_000_000, ..Default::default() }, ..Default::default() };
    assert!(!absent.is_present());
    assert!(stream.reconstruct_with_events(&absent, None, &opts).1.is_none());
    assert!(stream.calibration().is_some());
    let absent = PoseLandmarks {
        meta: SampleMeta { media_ns: t_ns + 1_000_000_000, ..Default::default() },
        ..Default::default()
    };
    assert_eq!(stream.reconstruct_with_events(&absent, None, &opts).1, Some(CalibrationEvent::Forgotten));
    assert!(stream.calibration().is_none());
}

/// A straight arm pointing 45 degrees forward whose world landmarks put the upper arm into the
/// image plane (the forearm keeps its true direction), as MediaPipe's do: with the straight-arm
/// depth both limbs take the forearm's angle and the round trip is exact; without it the arm is
/// read far toward the frontal plane. A bent arm (the goal post) is not touched.
#[test]
fn straight_arm_depth_repairs_a_flattened_upper_arm() {
    let t = ArmTarget::table_row(7).unwrap();
    let (mut pose, hands) = frame(&t, 0.0, false);
    for raw in Arm::BOTH {
        let idx = prepare::ArmIndices::of(raw);
        let wl = &mut pose.world_landmarks_m;
        let dz = wl[idx.elbow].z - wl[idx.shoulder].z;
        for i in [idx.elbow, idx.wrist, idx.pinky, idx.index, idx.index + 2] {
            wl[i].z -= dz;
        }
    }
    let opts = ReconstructOptions::default();
    let straight = Ingredients { straight_arm_depth: StraightArmDepth::UpperArm, ..exact() };
    let on = errors(&reconstruct_with(&pose, Some(&hands), &opts, &straight), &t);
    assert!(on.iter().all(|e| *e < 0.1), "{on:?}");
    let off = errors(&reconstruct_with(&pose, Some(&hands), &opts, &exact()), &t);
    assert!(off[1] > 20.0 && off[6] > 20.0, "the flattened upper arms should pull roll toward 180: {off:?}");
    let goal_post = ArmTarget::table_row(3).unwrap();
    let (pose, hands) = frame(&goal_post, 30.0, false);
    assert_eq!(
        reconstruct_with(&pose, Some(&hands), &opts, &straight),
        reconstruct_with(&pose, Some(&hands), &opts, &exact())
    );
}
