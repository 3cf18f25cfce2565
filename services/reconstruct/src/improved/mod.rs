//! A reconstruction that beats the paper's on real detector output, returning the paper's
//! angle conventions (the same [`crate::paper`] angle functions on better 3D points, with the
//! paper's branch switches widened where the evidence cannot decide them). `Method::Improved`.
//!
//! Ingredients (each can be switched off for the ablation, [`Ingredients`]; eval/RESULTS.md
//! has each one's row):
//! 1. **Lifted depth** (`lift`): MediaPipe's 2D landmarks are accurate, its depth is not. A
//!    limb's depth difference is the elevation of largest joint likelihood of its length L
//!    (each limb's own world length, MediaPipe's world landmarks scaled to pixels by the torso)
//!    given its image length d, and of the world landmarks' angle out of the image plane
//!    (`lift::fused_depth`); MediaPipe's depth gives only the sign.
//!    **Shoulder pitch from its own lift** ([`Ingredients::pitch_bilateral_lift`]): pitch depends
//!    on the upper arm's depth magnitude alone (neither its sign nor the torso's yaw), and
//!    MediaPipe's world upper arms are short relative to its image arms (too shallow for pitch),
//!    so for pitch the lengths are the two sides' mean, never shorter than the limb's or its
//!    partner's image length. The other angles are measured against the torso frame, and a far
//!    arm lifted by the nearer arm's perspective-enlarged image would misplace them, so they keep
//!    each limb's own world length.
//!    **The torso's yaw from the world landmarks** ([`Ingredients::world_torso_yaw`]): the
//!    shoulder line is lifted like a limb only for shoulder pitch (which does not depend on the
//!    yaw); for the other angles its depth difference is the world landmarks' own, at the body's
//!    scale. MediaPipe's world landmarks turn the torso less than the body turns (their shoulder
//!    line's yaw: median 2 degrees facing the camera, 14 at a true 30, 30 at 45; six bodies) and
//!    draw the arms in that frame, while the angles are measured against the torso: a yaw lifted
//!    from the shoulder width (nearer the true one at 30 and 45, but up to 22 facing the camera,
//!    where the world shoulder line is longer than the image's) puts the world's arms into a
//!    frame other than the one they were drawn in.
//! 2. **Hand depth from the hand model's 3D**: the palm's knuckles get their depth from the hand
//!    landmark model's world landmarks (metric 3D of the hand) instead of its image z.
//!    **The pose's hand points in depth from its world landmarks**
//!    ([`Ingredients::pose_hand_world_depth`]): an arm without a matched hand has the pose model's
//!    pinky, index and thumb points about 5 cm from the wrist (median world length; 34 px in the
//!    dev images), two to three times a landmark's 2D error (10-14 px), so a depth lifted from
//!    their image and world lengths is mostly noise; they keep the world landmarks' depth
//!    relative to the wrist (at the body's scale) instead.
//! 3. **Frontal band**: the paper switches shoulder roll to 360 - roll, and flips the
//!    straight-arm forearm reference, when the upper arm points even slightly behind the frontal
//!    plane. Near that plane the sign of the depth is the least certain quantity we have (a limb
//!    length error of 5% alone gives a spurious depth of sqrt(2 * 0.05) = 0.32 of the limb
//!    length), so the arm counts as behind only when its depth component exceeds that:
//!    sin(angle behind the plane) > [`FRONTAL_BAND_SIN`]. Arms truly behind by less than
//!    about 19 degrees are then reported as in front (a bounded error of twice that angle
//!    instead of a 90-180 degree flip); anatomically such arms are rare.
//! 4. **Continuous forearm reference**: the paper uses the part of V_LA orthogonal to V_LF,
//!    and for a straight arm (within 0.1 degree) V_LA x V_LRS. With measured landmarks a
//!    "straight" arm is bent by a few degrees of noise in a random plane, so the reference
//!    jumps. Here the reference blends from the straight-arm vector to the bent-arm one as the
//!    bend grows over [`STRAIGHT_BLEND_DEG`] (smoothstep): both limits are the paper's, and for
//!    an arm bending in the plane where the two agree (the forward model's twist 0) it is
//!    exactly the paper's. The same blend, over the angle between V_LA and the shoulder line,
//!    replaces the paper's switch to (0, 1, 0) when the straight arm nears the shoulder line.
//! 5. **Elbow-uncertainty band**: the straight-to-bent blend widens per arm to [1, 3] standard
//!    deviations of the elbow angle, propagated from the lift's depth uncertainty and MediaPipe's
//!    2D error (`elbow_sigma_deg`): a bend smaller than the evidence can resolve does not pick
//!    the bent-arm reference.
//! 6. **Hand chirality check** (`lift::palmar_offset`): a palm seen edge-on has two depth
//!    solutions with the same 2D (mirrored about the wrist's depth), and the hand model sometimes
//!    returns the mirrored one, which has the anatomy of the other hand. A matched hand whose
//!    four fingertips and thumb tip both lie on the dorsal side for the arm it is attached to
//!    (each by more than `lift::PALMAR_OFFSET_MIN` of the palm's length: two independent cues
//!    must agree, a flat hand or one whose cues disagree abstains) is mirrored back.
//! 7. **Elbow noise-bias correction** (`debias_elbow`): the deviation from a straight arm is
//!    the length of a 2D direction error, so noise alone makes every straight arm read as bent
//!    (Rice's bias: E[d^2] = d_true^2 + sigma^2). The reported deviation is
//!    sqrt(max(0, d^2 - sigma^2)) with sigma the elbow's uncertainty of ingredient 5, whose 2D
//!    part scales with the person's image size ([`LANDMARK_2D_SIGMA_TORSO_FRACTION`]). Costs a
//!    clear bend sigma^2 / (2 d) (under a degree at 90 degrees) on noise-free input.
//! 8. **Neutral wrist without a hand** ([`UNOBSERVED_WRIST_BEND_RAD`]): an arm without a
//!    matched hand (`AngleSource::PoseOnly`) has only the pose model's two knuckle points, too
//!    close to the wrist to resolve a flexion, so its wrist bend is not observed. Those arms
//!    report the joint's neutral posture (the robot's resting wrist, NICO's `neutral_deg` mapped
//!    back through its angle -> motor map), flagged by the arm's `PoseOnly` source.
//! 9. **Anatomical depth signs** ([`anatomy`]): of each arm's four upper-arm / forearm depth-sign
//!    combinations (the lift's two solutions per limb), the one with the least cost: the world
//!    landmarks' evidence against it under the lift's own uncertainty, plus a capped penalty per
//!    joint outside the published ranges of motion (elbow flexion, pronation/supination, wrist
//!    flexion/extension, shoulder extension). A posture the anatomy allows both ways keeps the
//!    world's signs. **Generic viewpoint** ([`Ingredients::generic_view_signs`]): a combination
//!    bent more in 3D than the image shows also costs ln(bend_3d / bend_2d) (a bend looks
//!    straight only from the few view directions near its plane), so a straight-looking arm whose
//!    upper arm's world depth is near zero takes the forearm's side instead of a 3D bend.
//! 10. **Straight-arm depth** ([`Ingredients::straight_arm_depth`],
//!     `anatomy::straighten_world_arms`): an arm whose image elbow is bent by at most 30
//!     degrees is, by the generic viewpoint, most likely straight in 3D; MediaPipe's world
//!     landmarks often put the upper arm of such an arm into the image plane while the forearm
//!     keeps its depth (straight arms pointing forward), so the upper arm takes the forearm's
//!     out-of-plane angle where the forearm leaves the image plane more.
//! 11. **Temporal depth-sign consistency** (video only, [`anatomy::SignTracker`]): the same choice
//!     also weighs each limb's direction change since the previous frame, and an arm whose hand is
//!     lost for a moment keeps the forearm rotation last measured with it, fading into the frame's
//!     own (its wrist bend is the neutral one, as without a hand in a single frame).
//!
//! The person and the camera, where known: the T-pose calibration ([`BodyCalibration`]: the
//! shoulder landmarks moved onto the joint centres) and the camera's focal length (shoulder pitch
//! of a calibrated person lifted under perspective, `lift::lift_pose_perspective`).

pub mod anatomy;
mod lift;
#[cfg(test)]
mod tests;

use mimic_common::samples::{ArmAngles, HandLandmarks, PoseLandmarks, SampleMeta};
use mimic_common::{Arm, ArmJoint};
use std::f64::consts::PI;

use crate::geom::{is_finite, is_nonzero, is_parallel, reject, Vec3};
use crate::paper::{self, PaperArmAngles};
use crate::prepare::{self, ArmPoints};
use crate::{LandmarkSource, ReconstructOptions};

pub use anatomy::StraightArmDepth;
pub use lift::Evidence;
pub use lift::{
    BodyCalibration, CalibrationEvent, TPoseCalibrator, MAX_SHOULDER_DROP_PER_TORSO, T_POSE_MAX_WORLD_YAW_DEG,
};
use lift::{Lift, LimbLengths};

/// Sine of the band behind the frontal plane within which an arm still counts as in front:
/// the spurious relative depth sqrt(2 * 0.05) that a 5% limb-length error gives (see the module
/// documentation; 5% is the typical spread of adult limb proportions, not a fitted value).
pub const FRONTAL_BAND_SIN: f64 = 0.316_227_766_016_837_94;

/// Elbow deviation from straight (degrees) over which the forearm reference blends from the
/// straight-arm to the bent-arm definition: below the lower bound the bend is within the
/// typical elbow error of MediaPipe landmarks, above the upper bound it is clearly a bend.
pub const STRAIGHT_BLEND_DEG: (f64, f64) = (10.0, 30.0);

/// MediaPipe's 2D landmark error as a fraction of the image diagonal (median 10-14 px on
/// 1280 x 720 images, i.e. about 1%): the fallback when the torso is not seen.
pub const LANDMARK_2D_SIGMA_FRACTION: f64 = 0.01;

/// MediaPipe's 2D landmark error as a fraction of the torso's image height: the same 10-14 px
/// median on bodies whose torso is about 215 px high. The pose model runs on a crop around the
/// person, so its pixel error scales with the person's image size, not the image's; this keeps
/// the uncertainty (and the angles) independent of the distance to the camera.
pub const LANDMARK_2D_SIGMA_TORSO_FRACTION: f64 = 0.06;

/// The 2D landmark error in pixels for this pose ([`LANDMARK_2D_SIGMA_TORSO_FRACTION`]).
fn landmark_sigma_2d_px(pose: &PoseLandmarks) -> f64 {
    match lift::torso_px(pose) {
        Some(t) => LANDMARK_2D_SIGMA_TORSO_FRACTION * t,
        None => LANDMARK_2D_SIGMA_FRACTION * (pose.image_width as f64).hypot(pose.image_height as f64),
    }
}

/// Standard deviation (degrees) of an elbow angle from the depth uncertainty of its two limbs
/// (`sigma_dz_*`, pixels, NaN = unknown: 2D error only) and the 2D error `sigma_2d_px`, each limb's
/// direction error being its position error over its length.
fn elbow_sigma_deg(
    upper_arm_px: f64,
    forearm_px: f64,
    sigma_dz_upper_px: f64,
    sigma_dz_forearm_px: f64,
    sigma_2d_px: f64,
) -> Option<f64> {
    let limb = |len: f64, sdz: f64| {
        let sdz = if sdz.is_finite() { sdz } else { 0.0 };
        (len > 0.0).then(|| sdz.hypot(sigma_2d_px) / len)
    };
    let s = limb(upper_arm_px, sigma_dz_upper_px)?.hypot(limb(forearm_px, sigma_dz_forearm_px)?);
    s.is_finite().then(|| s.min(1.0).to_degrees())
}

/// Wrist bend reported where the palm is not observed: 180 degrees, the straight wrist, which
/// config/nico.toml maps to `l_wrist_x` / `r_wrist_x` at their `neutral_deg` 0 (analytic
/// [145, 230] -> motor [-35, 50]).
pub const UNOBSERVED_WRIST_BEND_RAD: f64 = PI;

/// Which ingredients are on ([`Default`]: all, the method as shipped; [`Ingredients::none`]: the
/// paper's method), and what is known of the person and the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ingredients {
    /// Depth lifted from the limb lengths and the world landmarks' angles (`lift::lift_pose`);
    /// off: MediaPipe's image depth.
    pub lift_depth: bool,
    /// Shoulder pitch from its own lift with bilateral lengths (see the module documentation);
    /// off: from the same lift as the other angles. Needs `lift_depth`.
    pub pitch_bilateral_lift: bool,
    /// The torso's yaw (the shoulder line's depth) from the world landmarks at the body's scale
    /// instead of lifted from the shoulder width (see the module documentation). Needs
    /// `lift_depth`.
    pub world_torso_yaw: bool,
    /// The palm's depth from the hand model's world landmarks at the body's scale.
    pub hand_world_depth: bool,
    /// The pose's own hand points (an arm without a matched hand) placed in depth by the world
    /// landmarks relative to the wrist instead of the lift (`pose_hand_depth_from_world`). Needs
    /// `lift_depth`.
    pub pose_hand_world_depth: bool,
    /// Mirror a matched hand's 3D in depth when its chirality contradicts the arm it is attached
    /// to (`lift::palmar_offset`).
    pub hand_chirality: bool,
    /// The frontal band ([`FRONTAL_BAND_SIN`]); off: the paper's behind-the-body test (0.1 degree).
    pub frontal_band: bool,
    /// The continuous forearm reference ([`STRAIGHT_BLEND_DEG`]); off: the paper's straight-arm
    /// switch.
    pub continuous_reference: bool,
    /// Widen the straight-arm blend per arm to [1, 3] standard deviations of the elbow angle
    /// propagated from the lift's depth uncertainty and MediaPipe's 2D error
    /// (`elbow_sigma_deg`); never narrower than [`STRAIGHT_BLEND_DEG`]. Needs
    /// `continuous_reference`.
    pub elbow_uncertainty_band: bool,
    /// Elbow bend corrected for the noise bias of a magnitude near zero (`debias_elbow`).
    pub elbow_noise_debias: bool,
    /// Arms without a matched hand report the neutral wrist bend ([`UNOBSERVED_WRIST_BEND_RAD`])
    /// instead of the pose-only palm's guess; their `PoseOnly` source flags it as not observed.
    pub neutral_unobserved_wrist: bool,
    /// Each arm's two depth signs chosen among their four combinations by the world landmarks'
    /// evidence plus a penalty for leaving the anatomical ranges ([`anatomy`]); off: the world
    /// landmarks' signs. Needs `lift_depth`.
    pub anatomical_signs: bool,
    /// Straight-looking arms straight in depth (`anatomy::straighten_world_arms`): an arm whose
    /// image elbow is bent by at most `straight_arm_max_image_bend_deg` gives its flattened limb
    /// the other's out-of-plane angle. Needs `lift_depth`.
    pub straight_arm_depth: StraightArmDepth,
    /// The largest image bend of a straight-looking arm (degrees): the upper bound of
    /// [`STRAIGHT_BLEND_DEG`], beyond which a bend is clearly one.
    pub straight_arm_max_image_bend_deg: f64,
    /// The anatomical sign choice also weighs the generic viewpoint (`anatomy::generic_view_cost`).
    /// Needs `anatomical_signs`.
    pub generic_view_signs: bool,
    /// In video ([`anatomy::SignTracker`]): the anatomical sign choice also weighs each
    /// combination's change of limb direction since the previous frame. Needs `anatomical_signs`.
    pub temporal_signs: bool,
    /// In video ([`anatomy::SignTracker`]): an arm whose hand is lost reports its last
    /// hand-measured forearm rotation, fading into the frame's own over
    /// [`anatomy::HELD_PALM_DECAY_S`] (its wrist bend stays the neutral one).
    pub hold_unobserved_palm: bool,
    /// The person's T-pose calibration ([`BodyCalibration`]): the shoulder landmarks moved onto
    /// the shoulder joint centres ([`BodyCalibration::place_shoulders`]); `None`: uncalibrated.
    pub calibration: Option<BodyCalibration>,
    /// The lift's uncertainties (its length and world-angle evidence), which also weigh the world
    /// landmarks' evidence in the anatomical sign choice.
    pub evidence: Evidence,
    /// Camera focal length in pixels (its intrinsics). With a `calibration`, shoulder pitch's own
    /// lift is perspective (`lift::lift_pose_perspective`); uncalibrated it is not, because
    /// perspective is exact for joint centres and the uncalibrated shoulder landmark is not one.
    /// `None`: scaled orthographic.
    pub focal_px: Option<f64>,
    /// Test double: the forward model's limb lengths, depth magnitudes from them alone.
    #[cfg(test)]
    pub(crate) known_lengths: Option<lift::KnownLengths>,
}

impl Default for Ingredients {
    fn default() -> Self {
        Self {
            lift_depth: true,
            pitch_bilateral_lift: true,
            world_torso_yaw: true,
            hand_world_depth: true,
            pose_hand_world_depth: true,
            hand_chirality: true,
            frontal_band: true,
            continuous_reference: true,
            elbow_uncertainty_band: true,
            elbow_noise_debias: true,
            neutral_unobserved_wrist: true,
            anatomical_signs: true,
            generic_view_signs: true,
            straight_arm_depth: StraightArmDepth::UpperArm,
            straight_arm_max_image_bend_deg: STRAIGHT_BLEND_DEG.1,
            temporal_signs: true,
            hold_unobserved_palm: true,
            calibration: None,
            evidence: Evidence::default(),
            focal_px: None,
            #[cfg(test)]
            known_lengths: None,
        }
    }
}

impl Ingredients {
    /// Everything off: the paper's method (on the same landmark source).
    pub fn none() -> Self {
        Self {
            lift_depth: false,
            pitch_bilateral_lift: false,
            world_torso_yaw: false,
            hand_world_depth: false,
            pose_hand_world_depth: false,
            hand_chirality: false,
            frontal_band: false,
            continuous_reference: false,
            elbow_uncertainty_band: false,
            elbow_noise_debias: false,
            neutral_unobserved_wrist: false,
            anatomical_signs: false,
            generic_view_signs: false,
            straight_arm_depth: StraightArmDepth::Off,
            temporal_signs: false,
            hold_unobserved_palm: false,
            ..Self::default()
        }
    }

    fn frontal_band_sin(&self) -> Option<f64> {
        self.frontal_band.then_some(FRONTAL_BAND_SIN)
    }

    fn straight_blend_deg(&self) -> Option<(f64, f64)> {
        self.continuous_reference.then_some(STRAIGHT_BLEND_DEG)
    }

    /// The lift behind every angle but (with `pitch_bilateral_lift`) pitch.
    fn lift(&self) -> Lift {
        Lift { world_shoulder_line: self.world_torso_yaw, ..self.lift_with(LimbLengths::OwnWorld) }
    }

    /// Shoulder pitch's own lift (pitch does not depend on the torso's yaw).
    fn pitch_lift(&self) -> Lift {
        self.lift_with(LimbLengths::Bilateral)
    }

    fn lift_with(&self, lengths: LimbLengths) -> Lift {
        #[cfg(test)]
        if let Some(k) = self.known_lengths {
            return Lift { lengths: LimbLengths::Known(k), evidence: self.evidence, world_shoulder_line: false };
        }
        Lift { lengths, evidence: self.evidence, world_shoulder_line: false }
    }
}

fn other_arm(arm: Arm) -> Arm {
    match arm {
        Arm::Left => Arm::Right,
        Arm::Right => Arm::Left,
    }
}

fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Behind the body beyond the band (or the paper's test without a band).
fn behind(v_la: &Vec3, band_sin: Option<f64>) -> bool {
    match band_sin {
        Some(b) => v_la.z > b * v_la.norm(),
        None => paper::is_behind(v_la),
    }
}

/// Upper arm as the roll formula should see it: inside the band, mirrored to the front.
fn frontal(v_la: &Vec3, band_sin: Option<f64>) -> Vec3 {
    if v_la.z > 0.0 && !behind(v_la, band_sin) && band_sin.is_some() {
        Vec3::new(v_la.x, v_la.y, -v_la.z)
    } else {
        *v_la
    }
}

/// The forearm rotation's reference with the frontal band and the continuous blend.
/// `elbow_band_deg`: the straight-to-bent blend's band (the shoulder-line blend keeps
/// [`STRAIGHT_BLEND_DEG`]).
fn rotation_base(
    v_la: &Vec3,
    v_lf: &Vec3,
    v_lrs: &Vec3,
    ing: &Ingredients,
    elbow_band_deg: Option<(f64, f64)>,
) -> Option<Vec3> {
    let Some((lo, hi)) = ing.straight_blend_deg() else {
        // Paper's switch, but its behind test widened by the band.
        return paper::rotation_base(&frontal(v_la, ing.frontal_band_sin()), v_lf, v_lrs);
    };
    if !(is_nonzero(v_la, 0.0) && is_nonzero(v_lf, 0.0) && is_finite(v_lrs)) {
        return None;
    }
    // The straight-arm reference V_LA x V_LRS loses its direction as the arm nears the
    // shoulder line (T-pose), where the paper switches to (0, 1, 0): blend over the same band,
    // measured as the angle between V_LA and the shoulder line.
    let cross = if v_lrs.norm() > 0.0 { v_la.cross(v_lrs) / (v_la.norm() * v_lrs.norm()) } else { Vec3::zeros() };
    let cross = if behind(v_la, ing.frontal_band_sin()) { -cross } else { cross };
    let w_cross = smoothstep((cross.norm().asin().to_degrees() - lo) / (hi - lo).max(1e-9));
    let mut straight = (1.0 - w_cross) * Vec3::y();
    if cross.norm() > 0.0 {
        straight += w_cross * cross.normalize();
    }
    let straight = if straight.norm() > 1e-9 { straight } else { Vec3::y() };
    let bent = reject(v_la, v_lf);
    let deviation_deg = 180.0 - paper::elbow_bend(v_la, v_lf)?.to_degrees();
    let (elo, ehi) = elbow_band_deg.unwrap_or((lo, hi));
    let w = smoothstep((deviation_deg - elo) / (ehi - elo).max(1e-9));
    let mut base = (1.0 - w) * straight.normalize();
    if bent.norm() > 0.0 {
        base += w * bent.normalize();
    }
    if base.norm() > 1e-9 {
        Some(base)
    } else if bent.norm() > 0.0 {
        Some(bent)
    } else {
        Some(straight)
    }
}

/// The six angles of one prepared arm under `ing`'s formulations, with the straight-to-bent blend
/// over `elbow_band_deg`.
fn arm_angles(points: &ArmPoints, ing: &Ingredients, elbow_band_deg: Option<(f64, f64)>) -> PaperArmAngles {
    let min = points.min_length;
    let ok = |v: &Vec3| is_nonzero(v, min);
    let v_la = points.upper_arm();
    let v_lf = points.forearm();
    let v_lrs = points.shoulder_line();
    let v_lpn = points.palm_normal();
    let arm_ok = ok(&v_la);
    let forearm_ok = ok(&v_lf);
    let (to_pinky, to_index) = (points.pinky - points.wrist, points.index - points.wrist);
    let palm_ok = ok(&to_pinky) && ok(&to_index) && !is_parallel(&to_pinky, &to_index) && is_finite(&v_lpn);

    let shoulder_pitch = arm_ok.then(|| paper::shoulder_pitch(&v_la)).flatten();
    let shoulder_roll = arm_ok.then(|| paper::shoulder_roll(&frontal(&v_la, ing.frontal_band_sin()))).flatten();
    let elbow_bend = (arm_ok && forearm_ok).then(|| paper::elbow_bend(&v_la, &v_lf)).flatten();
    let wrist_bend = (forearm_ok && palm_ok).then(|| paper::wrist_bend(&v_lf, &v_lpn)).flatten();
    let forearm_rotation = (arm_ok && forearm_ok && palm_ok && ok(&v_lrs))
        .then(|| {
            let base = rotation_base(&v_la, &v_lf, &v_lrs, ing, elbow_band_deg)?;
            let palm = paper::palm_orientation(points, wrist_bend?)?;
            paper::forearm_rotation(&base, &palm, &v_lf)
        })
        .flatten();
    debug_assert!(shoulder_roll.is_none_or(|r| (0.0..2.0 * PI).contains(&r)));
    PaperArmAngles { shoulder_pitch, shoulder_roll, shoulder_yaw: Some(0.0), elbow_bend, forearm_rotation, wrist_bend }
}

/// The pose's own hand points of both arms (pinky, index, thumb: 17/19/21, 18/20/22) placed in
/// depth by the world landmarks relative to their wrist, at the body's scale
/// ([`Ingredients::pose_hand_world_depth`]); `lifted` keeps its lift where the torso's scale is
/// unknown.
fn pose_hand_depth_from_world(pose: &PoseLandmarks, lifted: &mut PoseLandmarks) {
    let Some(px_per_m) = lift::torso_scale(pose) else { return };
    let (w, wl) = (pose.image_width as f64, &pose.world_landmarks_m);
    for raw_arm in Arm::BOTH {
        let idx = prepare::ArmIndices::of(raw_arm);
        for i in [idx.pinky, idx.index, idx.index + 2] {
            let dz_px = (wl[i].z - wl[idx.wrist].z) as f64 * px_per_m;
            if dz_px.is_finite() {
                lifted.landmarks[i].z = (lifted.landmarks[idx.wrist].z as f64 + dz_px / w) as f32;
            }
        }
    }
}

/// The landmarks the geometry sees under `ing`: lifted pose depth, matched hands' chirality
/// checked, hand depth from the hand model's 3D. Returns the options to prepare them with
/// (lifting works in the image frame) and each pose landmark's lifted depth uncertainty (pixels,
/// NaN where not lifted).
fn refine_landmarks(
    pose: &PoseLandmarks,
    hands: Option<&HandLandmarks>,
    opts: &ReconstructOptions,
    ing: &Ingredients,
) -> (PoseLandmarks, Option<HandLandmarks>, ReconstructOptions, [f64; 33]) {
    let mut sigma_px = [f64::NAN; 33];
    let mut opts = *opts;
    let mut pose_out = *pose;
    if ing.lift_depth {
        if let Some((lifted, sig)) = lift::lift_pose_with_sigma(pose, ing.lift()) {
            sigma_px = sig;
            pose_out = lifted;
            opts.landmark_source = LandmarkSource::Image;
            if ing.pose_hand_world_depth {
                pose_hand_depth_from_world(pose, &mut pose_out);
            }
        }
    }
    let hands_out = hands.map(|h| {
        let mut h = *h;
        if ing.hand_chirality {
            let slots = prepare::match_hands(pose, &h, &opts);
            for arm in Arm::BOTH {
                let Some(slot) = slots[arm.index()] else { continue };
                // The side as it appears in the image (a mirrored view shows the other hand).
                let raw_arm = if opts.image_mirrored { other_arm(arm) } else { arm };
                let expected = if raw_arm == Arm::Right { 1.0 } else { -1.0 };
                let offset = lift::hand_palmar_offset(&h.hands[slot], pose.image_width, pose.image_height);
                if offset.is_some_and(|s| s * expected < -lift::PALMAR_OFFSET_MIN) {
                    h.hands[slot] = lift::mirror_hand_depth(&h.hands[slot]);
                }
            }
        }
        if ing.hand_world_depth && opts.landmark_source == LandmarkSource::Image {
            if let Some(px_per_m) = lift::torso_scale(pose) {
                for hand in h.hands.iter_mut().filter(|x| x.is_present()) {
                    if let Some(refined) = lift::hand_depth_from_world(hand, pose.image_width, px_per_m) {
                        *hand = refined;
                    }
                }
            }
        }
        h
    });
    (pose_out, hands_out, opts, sigma_px)
}

/// Both arms' angles with the given ingredients (invalid flags as [`crate::reconstruct`]).
pub fn reconstruct_with(
    pose: &PoseLandmarks,
    hands: Option<&HandLandmarks>,
    opts: &ReconstructOptions,
    ing: &Ingredients,
) -> ArmAngles {
    reconstruct_with_prior(pose, hands, opts, ing, None).0
}

/// [`reconstruct_with`] in video: the anatomical sign choice also weighs each combination's
/// change of limb direction since the previous frame (`prior`, [`anatomy::TemporalPrior`]).
/// Returns the angles and each arm's chosen limb directions, the next frame's prior.
fn reconstruct_with_prior(
    pose: &PoseLandmarks,
    hands: Option<&HandLandmarks>,
    opts: &ReconstructOptions,
    ing: &Ingredients,
    prior: Option<&anatomy::TemporalPrior>,
) -> (ArmAngles, [anatomy::ArmDirections; 2]) {
    let placed;
    let pose = match &ing.calibration {
        Some(c) => {
            placed = c.place_shoulders(pose);
            &placed
        }
        None => pose,
    };
    let straightened;
    let pose = if ing.straight_arm_depth != StraightArmDepth::Off && ing.lift_depth {
        straightened =
            anatomy::straighten_world_arms(pose, ing.straight_arm_max_image_bend_deg, ing.straight_arm_depth);
        &straightened
    } else {
        pose
    };
    let (mut angles, directions) = reconstruct_inner(pose, hands, opts, ing, prior);
    if ing.pitch_bilateral_lift && ing.lift_depth {
        let pitch = pitch_from_bilateral_lift(pose, opts, ing);
        for arm in Arm::BOTH {
            if let (Some(p), Some(_)) = (pitch[arm.index()], angles.arm(arm).get_rad(ArmJoint::ShoulderPitch)) {
                angles.arm_mut(arm).set_rad(ArmJoint::ShoulderPitch, Some(p));
            }
        }
    }
    (angles, directions)
}

/// Each arm's shoulder pitch (radians) from the lift with bilateral lengths
/// ([`Ingredients::pitch_bilateral_lift`]); `None` where that lift gives none (the caller keeps its
/// own). Pitch depends only on the upper arm's depth magnitude: not its sign, nor the torso's yaw
/// (a rotation about the vertical), nor the mirroring of the right arm, so under scaled
/// orthography it comes straight from the lifted shoulder and elbow (the paper's formula in the
/// image frame, y down); for a calibrated person with the camera's focal length, from the
/// perspective lift (`lift::lift_pose_perspective`) in the prepared frame.
fn pitch_from_bilateral_lift(pose: &PoseLandmarks, opts: &ReconstructOptions, ing: &Ingredients) -> [Option<f64>; 2] {
    if let (Some(f), Some(_)) = (ing.focal_px, ing.calibration) {
        let Some(lifted) = lift::lift_pose_perspective(pose, ing.pitch_lift(), f) else { return [None, None] };
        let opts = ReconstructOptions { landmark_source: LandmarkSource::Image, ..*opts };
        let Ok(body) = prepare::prepare(&lifted, None, &opts) else { return [None, None] };
        return Arm::BOTH.map(|arm| {
            let points = body.arm(arm);
            let v = points.upper_arm();
            is_nonzero(&v, points.min_length).then(|| paper::shoulder_pitch(&v)).flatten()
        });
    }
    let Some(lifted) = lift::lift_upper_arms(pose, ing.pitch_lift()) else { return [None, None] };
    let (w, h) = (pose.image_width as f64, pose.image_height as f64);
    let px = |i: usize| {
        let l = &lifted.landmarks[i];
        Vec3::new(l.x as f64 * w, l.y as f64 * h, l.z as f64 * w)
    };
    Arm::BOTH.map(|arm| {
        let raw_arm = if opts.image_mirrored { other_arm(arm) } else { arm };
        let idx = prepare::ArmIndices::of(raw_arm);
        let v = px(idx.elbow) - px(idx.shoulder);
        is_finite(&v).then(|| paper::shoulder_pitch(&v)).flatten()
    })
}

fn reconstruct_inner(
    pose: &PoseLandmarks,
    hands: Option<&HandLandmarks>,
    opts: &ReconstructOptions,
    ing: &Ingredients,
    prior: Option<&anatomy::TemporalPrior>,
) -> (ArmAngles, [anatomy::ArmDirections; 2]) {
    let meta = SampleMeta { received_ns: 0, published_ns: 0, ..pose.meta };
    let mut out = ArmAngles { meta, ..Default::default() };
    let mut directions = [anatomy::ArmDirections::default(); 2];
    if !pose.is_present() {
        return (out, directions);
    }
    let (pose_r, hands_r, opts_r, sigma_px) = refine_landmarks(pose, hands, opts, ing);
    let Ok(body) = prepare::prepare(&pose_r, hands_r.as_ref(), &opts_r) else {
        return (out, directions);
    };
    let sigma_2d = landmark_sigma_2d_px(pose);
    let straight_blend_deg = ing.straight_blend_deg();
    // The other three depth-sign combinations of every arm (upper arm, forearm flipped), for the
    // anatomical choice.
    let flipped_bodies: Vec<(anatomy::SignFlip, prepare::PreparedBody)> =
        if ing.anatomical_signs && ing.lift_depth && opts_r.landmark_source == LandmarkSource::Image {
            anatomy::SignFlip::ALTERNATIVES
                .iter()
                .filter_map(|f| {
                    let mut p = pose_r;
                    for raw_arm in Arm::BOTH {
                        anatomy::flip_arm_depth(&mut p, prepare::ArmIndices::of(raw_arm), *f);
                    }
                    prepare::prepare(&p, hands_r.as_ref(), &opts_r).ok().map(|b| (*f, b))
                })
                .collect()
        } else {
            Vec::new()
        };
    for arm in Arm::BOTH {
        let raw = prepare::ArmIndices::of(if opts.image_mirrored { other_arm(arm) } else { arm });
        let mut points = body.arm(arm);
        if !flipped_bodies.is_empty() {
            let evidence = anatomy::SignEvidence::of(pose, &pose_r, raw);
            // The image's elbow deviation from straight and its 2D uncertainty (degrees).
            let image_bend = ing.generic_view_signs.then(|| {
                let (w, h) = (pose.image_width as f64, pose.image_height as f64);
                let p = |i: usize| Vec3::new(pose.landmarks[i].x as f64 * w, pose.landmarks[i].y as f64 * h, 0.0);
                let (u, f) = (p(raw.elbow) - p(raw.shoulder), p(raw.wrist) - p(raw.elbow));
                let bend = (u.dot(&f) / (u.norm() * f.norm())).clamp(-1.0, 1.0).acos().to_degrees();
                (bend, elbow_sigma_deg(u.norm(), f.norm(), f64::NAN, f64::NAN, sigma_2d).unwrap_or(f64::NAN))
            });
            let cost = |pts: &ArmPoints, f: anatomy::SignFlip| {
                let generic = match image_bend {
                    Some((b2, s)) => {
                        let (u, f) = (pts.upper_arm(), pts.forearm());
                        let b3 = (u.dot(&f) / (u.norm() * f.norm())).clamp(-1.0, 1.0).acos().to_degrees();
                        anatomy::generic_view_cost(b3, b2, s)
                    }
                    None => 0.0,
                };
                let a = arm_angles(pts, ing, straight_blend_deg);
                let temporal = match (ing.temporal_signs, prior) {
                    (true, Some(p)) => p.change_cost(arm, pts),
                    _ => 0.0,
                };
                evidence.flip_cost(f, ing.evidence.world_angle_sigma_rad)
                    + anatomy::penalty(&a, pts, straight_blend_deg.unwrap_or(STRAIGHT_BLEND_DEG))
                    + temporal
                    + generic
            };
            let mut best = cost(points, anatomy::SignFlip::NONE);
            for (f, b) in &flipped_bodies {
                let c = cost(b.arm(arm), *f);
                if c < best {
                    best = c;
                    points = b.arm(arm);
                }
            }
        }
        let sigma_deg = elbow_sigma_deg(
            points.upper_arm().norm(),
            points.forearm().norm(),
            sigma_px[raw.elbow],
            sigma_px[raw.wrist],
            sigma_2d,
        );
        let mut elbow_band = straight_blend_deg;
        if let (true, Some((lo, hi)), Some(sd)) = (ing.elbow_uncertainty_band, straight_blend_deg, sigma_deg) {
            elbow_band = Some((lo.max(sd), hi.max(3.0 * sd)));
        }
        let mut angles = arm_angles(points, ing, elbow_band);
        if let (true, Some(sd)) = (ing.elbow_noise_debias, sigma_deg) {
            angles.elbow_bend = angles.elbow_bend.map(|e| debias_elbow(e, sd.to_radians()));
        }
        if points.source == mimic_common::AngleSource::PoseOnly && ing.neutral_unobserved_wrist {
            angles = gate_unobserved_wrist(&angles);
        }
        *out.arm_mut(arm) = angles.to_sample(points.source);
        directions[arm.index()] = anatomy::ArmDirections::of(points);
    }
    (out, directions)
}

/// The angles of an arm whose palm is not observed: wrist bend at its neutral wherever the
/// forearm itself is known (the elbow bend is valid), the other angles unchanged.
fn gate_unobserved_wrist(a: &PaperArmAngles) -> PaperArmAngles {
    let known = a.elbow_bend.is_some();
    PaperArmAngles { wrist_bend: known.then_some(UNOBSERVED_WRIST_BEND_RAD), ..*a }
}

/// Elbow bend (radians, pi = straight) with the deviation from straight d corrected for its noise
/// bias: sqrt(max(0, d^2 - sigma^2)).
fn debias_elbow(elbow_rad: f64, sigma_rad: f64) -> f64 {
    let d = PI - elbow_rad;
    PI - (d * d - sigma_rad * sigma_rad).max(0.0).sqrt()
}

/// The method as shipped (all ingredients).
pub fn reconstruct(pose: &PoseLandmarks, hands: Option<&HandLandmarks>, opts: &ReconstructOptions) -> ArmAngles {
    reconstruct_with(pose, hands, opts, &Ingredients::default())
}
