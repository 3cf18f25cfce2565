//! Depth signs chosen with the body's anatomy ([`super::Ingredients::anatomical_signs`]).
//!
//! The lift gives each limb's depth difference up to its sign (two solutions with the same 2D
//! and the same length), and MediaPipe's world landmarks, which pick the sign, are often wrong
//! where it matters. An arm has four sign combinations (upper arm, forearm). Each is scored by
//! the evidence against it (the world landmarks' out-of-plane sine under the lift's own
//! uncertainty model, `SignEvidence::flip_cost`) plus a penalty for each joint it puts outside
//! its anatomical range (`penalty`) plus the generic viewpoint's cost of a 3D bend the image
//! does not show (`generic_view_cost`); the cheapest wins, the world's signs on a tie.
//!
//! Ranges of motion (degrees) from the American Academy of Orthopaedic Surgeons' "Joint Motion:
//! Method of Measuring and Recording" (1965), the values Norkin & White ("Measurement of Joint
//! Motion", 4th ed.) list; not fitted to any data set:
//! - elbow flexion 0-150 ([`ELBOW_FLEXION_MAX_DEG`]): interior angle at least 30;
//! - forearm pronation 80 and supination 80 from the mid-position, here 90 each
//!   ([`FOREARM_HALF_RANGE_DEG`]: the larger values other sources quote, e.g. Boone & Azen 1979,
//!   so that the penalty starts only where every source agrees the posture is out of reach);
//! - wrist flexion 80, extension 70 ([`WRIST_FLEXION_MAX_DEG`], [`WRIST_EXTENSION_MAX_DEG`]);
//! - shoulder extension 60: the upper arm points behind the frontal plane by at most that
//!   ([`SHOULDER_BEHIND_MAX_DEG`]; horizontal abduction behind the plane, 45 in Norkin & White, is
//!   within it).

use mimic_common::samples::PoseLandmarks;

use crate::geom::Vec3;
use crate::paper::PaperArmAngles;
use crate::prepare::{ArmIndices, ArmPoints};
use mimic_common::{AngleSource, Arm};

/// Elbow flexion limit (AAOS 1965): the interior angle (180 = straight) is at least 180 - this.
pub const ELBOW_FLEXION_MAX_DEG: f64 = 150.0;
/// Pronation and supination each, from the forearm's mid-position (see the module documentation).
pub const FOREARM_HALF_RANGE_DEG: f64 = 90.0;
/// In the paper's convention a bent arm's forearm rotation is the palm's angle from the elbow's
/// bending plane: the mid-position (palm facing along the hinge axis) is 90 (the goal-post pose
/// of the paper's table, palms forward).
pub const FOREARM_MID_DEG: f64 = 90.0;
/// Wrist flexion (palm toward the forearm: the paper's wrist bend below 180) limit, AAOS 1965.
pub const WRIST_FLEXION_MAX_DEG: f64 = 80.0;
/// Wrist extension (wrist bend above 180) limit, AAOS 1965.
pub const WRIST_EXTENSION_MAX_DEG: f64 = 70.0;
/// Shoulder extension (AAOS 1965): the upper arm's angle behind the frontal plane.
pub const SHOULDER_BEHIND_MAX_DEG: f64 = 60.0;
/// Spread of individual ranges about the published means (degrees): an excess of one spread
/// costs 1/2 (a Gaussian log-likelihood).
pub const RANGE_SIGMA_DEG: f64 = 10.0;
/// Most one joint's excess can cost (nats): ranges are population figures and the measured
/// angles are noisy, so no single joint vetoes strong evidence (prior odds of about 1 : 20 that a
/// posture lies outside them).
pub const RANGE_COST_CAP: f64 = 3.0;

/// Which of an arm's two lifted depth differences are flipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct SignFlip {
    pub upper_arm: bool,
    pub forearm: bool,
}

impl SignFlip {
    pub const NONE: SignFlip = SignFlip { upper_arm: false, forearm: false };
    /// The three combinations other than the lift's own.
    pub const ALTERNATIVES: [SignFlip; 3] = [
        SignFlip { upper_arm: true, forearm: false },
        SignFlip { upper_arm: false, forearm: true },
        SignFlip { upper_arm: true, forearm: true },
    ];
}

/// Flips an arm's depth differences in place (image z, units of image width): the elbow mirrored
/// in depth about the shoulder, the wrist about the elbow; the points below each move with it
/// (a matched hand follows the pose wrist when it is substituted).
pub(crate) fn flip_arm_depth(pose: &mut PoseLandmarks, idx: ArmIndices, flip: SignFlip) {
    let lm = &mut pose.landmarks;
    // The knuckle points of this arm's pose hand: 17/19/21 (left) or 18/20/22 (right).
    let hand = [idx.pinky, idx.index, idx.index + 2];
    if flip.upper_arm {
        let delta = -2.0 * (lm[idx.elbow].z - lm[idx.shoulder].z);
        for i in [idx.elbow, idx.wrist].into_iter().chain(hand) {
            lm[i].z += delta;
        }
    }
    if flip.forearm {
        let delta = -2.0 * (lm[idx.wrist].z - lm[idx.elbow].z);
        for i in [idx.wrist].into_iter().chain(hand) {
            lm[i].z += delta;
        }
    }
}

/// The world landmarks' evidence on an arm's two depth signs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SignEvidence {
    /// Per limb (upper arm, forearm): the world landmarks' signed out-of-plane sine w and the
    /// lifted one's magnitude m.
    pub(crate) world_sine: [f64; 2],
    pub(crate) lifted_sine: [f64; 2],
}

impl SignEvidence {
    /// From the original pose's world landmarks and the lifted pose (raw landmark indices).
    pub fn of(pose: &PoseLandmarks, lifted: &PoseLandmarks, idx: ArmIndices) -> Self {
        let (w, h) = (lifted.image_width as f64, lifted.image_height as f64);
        let world = |a: usize, b: usize| {
            let (qa, qb) = (&pose.world_landmarks_m[a], &pose.world_landmarks_m[b]);
            let d = Vec3::new((qb.x - qa.x) as f64, (qb.y - qa.y) as f64, (qb.z - qa.z) as f64);
            let n = d.norm();
            if n > 0.0 && n.is_finite() {
                d.z / n
            } else {
                0.0
            }
        };
        let lift = |a: usize, b: usize| {
            let (la, lb) = (&lifted.landmarks[a], &lifted.landmarks[b]);
            let d = Vec3::new((lb.x - la.x) as f64 * w, (lb.y - la.y) as f64 * h, (lb.z - la.z) as f64 * w);
            let n = d.norm();
            if n > 0.0 && n.is_finite() {
                (d.z / n).abs()
            } else {
                0.0
            }
        };
        Self {
            world_sine: [world(idx.shoulder, idx.elbow), world(idx.elbow, idx.wrist)],
            lifted_sine: [lift(idx.shoulder, idx.elbow), lift(idx.elbow, idx.wrist)],
        }
    }

    /// Cost (nats) of flipping: the world sine w ~ N(true sine, sigma^2) with the true sine +m
    /// (the world's sign) or -m (flipped), so flipping costs ((w + m)^2 - (w - m)^2) / (2 sigma^2)
    /// = 2 |w| m / sigma^2, sigma the lift's world-angle uncertainty
    /// ([`super::Evidence::world_angle_sigma_rad`]).
    pub fn flip_cost(&self, flip: SignFlip, world_angle_sigma_rad: f64) -> f64 {
        let s2 = world_angle_sigma_rad * world_angle_sigma_rad;
        let limb = |k: usize| 2.0 * self.world_sine[k].abs() * self.lifted_sine[k] / s2;
        (if flip.upper_arm { limb(0) } else { 0.0 }) + (if flip.forearm { limb(1) } else { 0.0 })
    }
}

fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Cost (nats) of an excess over a range limit (degrees).
fn excess_cost(excess_deg: f64) -> f64 {
    if excess_deg > 0.0 {
        (0.5 * (excess_deg / RANGE_SIGMA_DEG).powi(2)).min(RANGE_COST_CAP)
    } else {
        0.0
    }
}

/// Penalty (nats) for an arm's angles leaving the anatomical ranges. Forearm rotation is a
/// pronation only for a bent arm (weight rising over the straight-arm blend `straight_blend_deg`
/// of the elbow's deviation from straight); forearm and wrist count only where the palm comes from
/// a matched hand (the pose's own knuckles do not resolve it).
pub(crate) fn penalty(a: &PaperArmAngles, points: &ArmPoints, straight_blend_deg: (f64, f64)) -> f64 {
    let mut cost = 0.0;
    let v_la = points.upper_arm();
    let n = v_la.norm();
    if n > 0.0 && v_la.z > 0.0 {
        let behind_deg = (v_la.z / n).clamp(-1.0, 1.0).asin().to_degrees();
        cost += excess_cost(behind_deg - SHOULDER_BEHIND_MAX_DEG);
    }
    let Some(elbow_deg) = a.elbow_bend.map(f64::to_degrees) else { return cost };
    cost += excess_cost((180.0 - ELBOW_FLEXION_MAX_DEG) - elbow_deg);
    if points.source != AngleSource::HandSubstituted {
        return cost;
    }
    if let Some(r) = a.forearm_rotation.map(f64::to_degrees) {
        let (lo, hi) = straight_blend_deg;
        let bent = smoothstep(((180.0 - elbow_deg) - lo) / (hi - lo).max(1e-9));
        let off = ((r - FOREARM_MID_DEG + 180.0).rem_euclid(360.0) - 180.0).abs();
        cost += bent * excess_cost(off - FOREARM_HALF_RANGE_DEG);
    }
    if let Some(w) = a.wrist_bend.map(f64::to_degrees) {
        cost += excess_cost((180.0 - WRIST_FLEXION_MAX_DEG) - w) + excess_cost(w - (180.0 + WRIST_EXTENSION_MAX_DEG));
    }
    cost
}

/// Cost (nats) of a candidate whose elbow deviates from straight by `bend3_deg` in 3D while the
/// image shows a deviation of `bend2_deg`, under the generic viewpoint assumption (Freeman 1994,
/// "The generic viewpoint assumption in a framework for visual perception", Nature 368): for a
/// camera direction uniform relative to the arm, a bend of b projects to a near-straight image
/// only when the view lies within about the image's resolvable deviation s of the bend plane, a
/// fraction of order s / b of the directions. The cost is ln(max(b3, s) / max(b2, s)), at least 0
/// and capped at [`RANGE_COST_CAP`]; `sigma_deg` s is the elbow's 2D uncertainty
/// ([`super::elbow_sigma_deg`]). A straight-looking arm then prefers the depth signs that keep it
/// straight in 3D (the same sign for both limbs) unless the evidence says otherwise.
pub(crate) fn generic_view_cost(bend3_deg: f64, bend2_deg: f64, sigma_deg: f64) -> f64 {
    if !(bend3_deg.is_finite() && bend2_deg.is_finite() && sigma_deg > 0.0) {
        return 0.0;
    }
    (bend3_deg.max(sigma_deg) / bend2_deg.max(sigma_deg)).ln().clamp(0.0, RANGE_COST_CAP)
}

/// How `straighten_world_arms` makes a straight-looking arm straight in depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StraightArmDepth {
    /// Not at all: each limb keeps its own world angle.
    Off,
    /// The upper arm takes the forearm's out-of-plane angle where the forearm leaves the image
    /// plane more (MediaPipe's world landmarks flatten the upper arm of a straight arm pointing
    /// forward; eval/RESULTS.md).
    UpperArm,
    /// Both limbs take the angle of the one that leaves the image plane more.
    BothLimbs,
}

/// The pose with each straight-looking arm's world depth made straight: an arm whose image
/// shows its elbow bent by at most `max_image_bend_deg` is, by the generic viewpoint (see
/// `generic_view_cost`), most likely straight in 3D, so its two limbs share one angle out of
/// the image plane. MediaPipe's world landmarks often put one limb of such an arm into the image
/// plane while the other keeps its depth (straight arms pointing forward: the upper arm's world
/// sine ~0 against a true 0.6, the forearm's 0.45 against 0.5; eval/RESULTS.md), so the flattened
/// limb takes the other's out-of-plane angle (with its sign), as `how` says; each limb keeps its
/// world direction in the image plane. The hand points (17, 19, 21 / 18, 20, 22) move with the
/// wrist. Image landmarks unchanged.
pub(crate) fn straighten_world_arms(
    pose: &PoseLandmarks,
    max_image_bend_deg: f64,
    how: StraightArmDepth,
) -> PoseLandmarks {
    let mut out = *pose;
    if how == StraightArmDepth::Off {
        return out;
    }
    let (w, h) = (pose.image_width as f64, pose.image_height as f64);
    for raw in Arm::BOTH {
        let idx = ArmIndices::of(raw);
        let hand = [idx.pinky, idx.index, idx.index + 2];
        let px = |i: usize| Vec3::new(pose.landmarks[i].x as f64 * w, pose.landmarks[i].y as f64 * h, 0.0);
        let (u2, f2) = (px(idx.elbow) - px(idx.shoulder), px(idx.wrist) - px(idx.elbow));
        let Some(bend) = crate::geom::unsigned_angle(&u2, &f2) else { continue };
        if bend.to_degrees() > max_image_bend_deg {
            continue;
        }
        let wl = &mut out.world_landmarks_m;
        let v = |a: usize, b: usize, wl: &[mimic_common::samples::Landmark; 33]| {
            Vec3::new((wl[b].x - wl[a].x) as f64, (wl[b].y - wl[a].y) as f64, (wl[b].z - wl[a].z) as f64)
        };
        let (vu, vf) = (v(idx.shoulder, idx.elbow, wl), v(idx.elbow, idx.wrist, wl));
        let (hu, hf) = (vu.x.hypot(vu.y), vf.x.hypot(vf.y));
        if !(vu.norm() > 0.0 && vf.norm() > 0.0 && hu > 0.0 && hf > 0.0 && vu.z.is_finite() && vf.z.is_finite()) {
            continue;
        }
        let (su, sf) = (vu.z / vu.norm(), vf.z / vf.norm());
        if su.abs() >= sf.abs() && how == StraightArmDepth::UpperArm {
            continue;
        }
        let sine = if su.abs() >= sf.abs() { su } else { sf };
        let tan = sine / (1.0 - sine * sine).max(1e-12).sqrt();
        let old_wrist = wl[idx.wrist].z;
        wl[idx.elbow].z = (wl[idx.shoulder].z as f64 + tan * hu) as f32;
        wl[idx.wrist].z = (wl[idx.elbow].z as f64 + tan * hf) as f32;
        let shift = wl[idx.wrist].z - old_wrist;
        for i in hand {
            wl[i].z += shift;
        }
    }
    out
}

/// Angular speed of a limb that one frame's direction change is measured against (degrees per
/// second): a full turn per second, the order of the peak upper-arm and forearm speeds of fast
/// gestures and reaching (a few hundred degrees per second); not fitted.
pub const LIMB_SPEED_SIGMA_DPS: f64 = 360.0;

/// Longest gap (seconds) over which the previous frame's directions still constrain the next.
pub const TEMPORAL_PRIOR_MAX_GAP_S: f64 = 0.5;

/// An arm's chosen limb directions (prepared frame: torso yaw removed, right arm mirrored), unit.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct ArmDirections {
    pub upper_arm: Option<Vec3>,
    pub forearm: Option<Vec3>,
}

impl ArmDirections {
    pub fn of(points: &ArmPoints) -> Self {
        let unit = |v: Vec3| {
            let n = v.norm();
            (n > points.min_length && n.is_finite()).then(|| v / n)
        };
        Self { upper_arm: unit(points.upper_arm()), forearm: unit(points.forearm()) }
    }
}

/// The previous frame's directions and the time since it, for [`super::reconstruct_with_prior`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TemporalPrior {
    /// Indexed by [`Arm::index`].
    pub previous: [ArmDirections; 2],
    pub dt_s: f64,
}

impl TemporalPrior {
    /// Cost (nats) of an arm's candidate points: per limb, the direction change since the
    /// previous frame against [`LIMB_SPEED_SIGMA_DPS`] x dt, a Gaussian log-likelihood capped at
    /// [`RANGE_COST_CAP`] (the previous choice may itself have been wrong). Nothing after a gap
    /// longer than [`TEMPORAL_PRIOR_MAX_GAP_S`].
    pub fn change_cost(&self, arm: Arm, points: &ArmPoints) -> f64 {
        if !(self.dt_s > 0.0 && self.dt_s <= TEMPORAL_PRIOR_MAX_GAP_S) {
            return 0.0;
        }
        let sigma_deg = LIMB_SPEED_SIGMA_DPS * self.dt_s;
        let prev = self.previous[arm.index()];
        let now = ArmDirections::of(points);
        let limb = |a: Option<Vec3>, b: Option<Vec3>| match (a, b) {
            (Some(a), Some(b)) => {
                let deg = a.dot(&b).clamp(-1.0, 1.0).acos().to_degrees();
                (0.5 * (deg / sigma_deg).powi(2)).min(RANGE_COST_CAP)
            }
            _ => 0.0,
        };
        limb(prev.upper_arm, now.upper_arm) + limb(prev.forearm, now.forearm)
    }
}

/// The improved method over a video: each frame's sign choice weighs the previous frame's limb
/// directions (`TemporalPrior`). Frames must be consecutive in time; a missing person or a gap
/// longer than [`TEMPORAL_PRIOR_MAX_GAP_S`] starts afresh.
#[derive(Debug, Clone, Default)]
pub struct SignTracker {
    last: Option<(u64, [ArmDirections; 2])>,
    /// Per arm: the last frame with a matched hand (time, forearm rotation in radians).
    held_palm: [Option<(u64, f64)>; 2],
}

/// Time constant (seconds) over which a forearm rotation last measured with a hand fades, once the
/// hand is lost, into what the frame alone reports (the pose palm's): the temporal prior's own
/// reach, [`TEMPORAL_PRIOR_MAX_GAP_S`].
pub const HELD_PALM_DECAY_S: f64 = TEMPORAL_PRIOR_MAX_GAP_S;

/// `held` blended into `now` with weight `w` on `held`, along the shorter arc (radians).
fn blend_circular(held: f64, now: f64, w: f64) -> f64 {
    let tau = 2.0 * std::f64::consts::PI;
    let d = (held - now + std::f64::consts::PI).rem_euclid(tau) - std::f64::consts::PI;
    (now + w * d).rem_euclid(tau)
}

impl SignTracker {
    pub fn new() -> Self {
        Self::default()
    }

    /// The angles of the frame captured at `t_ns`.
    pub fn reconstruct(
        &mut self,
        pose: &PoseLandmarks,
        hands: Option<&mimic_common::samples::HandLandmarks>,
        opts: &crate::ReconstructOptions,
        ing: &super::Ingredients,
        t_ns: u64,
    ) -> mimic_common::samples::ArmAngles {
        let prior = self.last.and_then(|(t0, previous)| {
            (t_ns > t0).then(|| TemporalPrior { previous, dt_s: (t_ns - t0) as f64 * 1e-9 })
        });
        let (mut angles, dirs) = super::reconstruct_with_prior(pose, hands, opts, ing, prior.as_ref());
        self.last = pose.is_present().then_some((t_ns, dirs));
        if ing.hold_unobserved_palm {
            self.hold_palm(&mut angles, t_ns);
        }
        angles
    }

    /// Arms with a hand refresh their held forearm rotation; arms without one (a hand lost for a
    /// moment) report it fading with [`HELD_PALM_DECAY_S`] into the frame's own value. Their wrist
    /// bend stays the frame's own (the neutral wrist of an arm without a hand, whose `PoseOnly`
    /// source flags it as not observed): a wrist held from the last hand costs the dev sequence,
    /// whose wrists are all neutral, 1.7 degrees (eval/RESULTS.md).
    fn hold_palm(&mut self, angles: &mut mimic_common::samples::ArmAngles, t_ns: u64) {
        use mimic_common::ArmJoint;
        for arm in Arm::BOTH {
            let set = angles.arm_mut(arm);
            let fr = set.get_rad(ArmJoint::ForearmRotation);
            let slot = &mut self.held_palm[arm.index()];
            match (set.source(), fr) {
                (AngleSource::HandSubstituted, Some(fr)) => *slot = Some((t_ns, fr as f64)),
                (AngleSource::PoseOnly, Some(fr)) => {
                    let Some((t0, hf)) = *slot else { continue };
                    if t_ns < t0 {
                        *slot = None;
                        continue;
                    }
                    let w = (-((t_ns - t0) as f64 * 1e-9) / HELD_PALM_DECAY_S).exp();
                    set.set_rad(ArmJoint::ForearmRotation, Some(blend_circular(hf, fr as f64, w)));
                }
                _ => {}
            }
        }
    }
}
