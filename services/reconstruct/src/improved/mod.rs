//! A reconstruction that beats the paper's on real detector output, returning the paper's
//! angle conventions (the same [`crate::paper`] angle functions on better 3D points, with the
//! paper's branch switches widened where the evidence cannot decide them). `Method::Improved`.
//!
//! Ingredients (each can be switched off for the ablation, [`Ingredients`]):
//! 1. **Lifted depth** ([`lift`]): MediaPipe's 2D landmarks are accurate, its depth is not.
//!    A limb's depth difference comes from its length L and image length d (sqrt(L^2 - d^2)),
//!    fused with d times the tangent of the world landmarks' angle out of the image plane by
//!    their uncertainties: the elevation of the largest joint likelihood of the limb's length and
//!    the world angle ([`lift::fused_depth_exact`]; the first rounds' inverse-variance fusion of
//!    the linearised estimates, [`lift::fused_depth`], all but ignored the length near the image
//!    plane, where sqrt(L^2 - d^2) has an unbounded slope in L). Lengths are each limb's own
//!    world length (MediaPipe's world landmarks, scaled to pixels by the torso): the exact fusion's
//!    posterior length already handles a world length shorter than the limb's projection, which
//!    a bound at the projection would pin to the image plane, and a symmetric mean would carry one
//!    arm's world error into the other (dev 15.19 -> 14.75 on our inference, 18.58 -> 17.58 on
//!    MediaPipe's landmarks, dev sequence 13.70 -> 12.81). MediaPipe's depth only gives the sign.
//!    **Shoulder pitch from the partner-bound lift** ([`Ingredients::pitch_partner_bound`]): for
//!    shoulder pitch only, the lengths are made symmetric and never shorter than their own or the
//!    partner limb's image length (MediaPipe's world upper arms are 0.83x the true length, too
//!    shallow for pitch, which depends on the depth's magnitude alone). Pitch depends on the
//!    upper arm's depth magnitude alone (neither its sign nor the torso's yaw enter it), and the
//!    partner's projection bounds the length from below (bilateral symmetry). The other angles are
//!    measured against the torso frame of the shoulder line, which has no partner, and a far arm of
//!    a turned body lifted by the nearer arm's perspective-enlarged image (or by a partner whose
//!    own depth sign is wrong) misplaces them: with the bound for every angle, perfect landmarks
//!    give 2.85 / 5.66 / 2.86 / 14.20 / 3.44 (eval/tests/true_joints.rs), with it for pitch only
//!    2.85 / 5.41 / 1.96 / 12.55 / 2.66; on MediaPipe's dev-set landmarks roll 21.87 -> 19.59,
//!    elbow 12.28 -> 10.16, pitch 6.46 either way (without the bound for pitch too: 7.32).
//! 2. **Hand depth from the hand model's 3D**: the palm's knuckles get their depth from the hand
//!    landmark model's world landmarks (metric 3D of the hand) instead of its image z.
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
//!    2D error ([`elbow_sigma_deg`]): a bend smaller than the evidence can resolve does not pick
//!    the bent-arm reference.
//! 6. **Hand chirality check** ([`lift::palmar_offset`]): a palm seen edge-on has two depth
//!    solutions with the same 2D (mirrored about the wrist's depth), and the hand model sometimes
//!    returns the mirrored one, which has the anatomy of the other hand. A matched hand whose
//!    four fingertips and thumb tip both lie on the dorsal side for the arm it is attached to
//!    (each by more than [`lift::PALMAR_OFFSET_MIN`] of the palm's length;
//!    [`PalmarCue::FingersAndThumb`]: two independent cues must agree, a flat hand or one whose
//!    cues disagree abstains) is mirrored back.
//! 7. **Elbow noise-bias correction** ([`debias_elbow`]): the deviation from a straight arm is
//!    the length of a 2D direction error, so noise alone makes every straight arm read as bent
//!    (Rice's bias: E[d^2] = d_true^2 + sigma^2). The reported deviation is
//!    sqrt(max(0, d^2 - sigma^2)) with sigma the elbow's uncertainty of ingredient 5, whose 2D
//!    part scales with the person's image size ([`LANDMARK_2D_SIGMA_TORSO_FRACTION`]). Costs a
//!    clear bend sigma^2 / (2 d) (under a degree at 90 degrees) on noise-free input.
//! 8. **Neutral wrist without a hand** ([`UNOBSERVED_WRIST_BEND_RAD`]): an arm without a
//!    matched hand (`AngleSource::PoseOnly`) has only the pose model's two knuckle points, too
//!    close to the wrist to resolve a flexion, so its wrist bend is not observed. Those arms
//!    report the joint's neutral posture (the robot's resting wrist, NICO's `neutral_deg` mapped
//!    back through its angle -> motor map), flagged by the arm's `PoseOnly` source. The same
//!    gating of forearm rotation ([`UNOBSERVED_FOREARM_ROTATION_RAD`]) is an option, off:
//!    measured, the pose-only palm's rotation is no better than the neutral on the dev set and
//!    better on the dev sequence (eval/RESULTS.md).
//! 9. **Anatomical depth signs** ([`anatomy`]): of each arm's four upper-arm / forearm depth-sign
//!    combinations (the lift's two solutions per limb), the one with the least cost: the world
//!    landmarks' evidence against it under the lift's own uncertainty, plus a capped penalty per
//!    joint outside the published ranges of motion (elbow flexion, pronation/supination, wrist
//!    flexion/extension, shoulder extension). A posture the anatomy allows both ways keeps the
//!    world's signs. **Generic viewpoint** ([`anatomy::generic_view_cost`],
//!    [`Ingredients::generic_view_signs`]): a combination bent more in 3D than the image shows
//!    also costs ln(bend_3d / bend_2d) (a bend looks straight only from the few view directions
//!    near its plane), so a straight-looking arm whose upper arm's world depth is near zero takes
//!    the forearm's side instead of a 3D bend. Dev (MediaPipe landmarks) 18.82 -> 18.58 (elbow
//!    10.16 -> 9.26, roll 19.59 -> 19.46, forearm 39.81 -> 39.45, wrist 18.11 -> 18.25); dev
//!    sequence static 15.14 -> 15.02, video 14.87 -> 14.77, with sign tracking 15.18 -> 14.19.
//! 10. **Temporal depth-sign consistency** (video only, [`reconstruct_with_prior`],
//!     [`anatomy::SignTracker`]): the same choice also weighs each limb's direction change since
//!     the previous frame.
//!
//! Options off by default: perspective lifting (`focal_px`: needs the camera's focal length;
//! exact on perfect landmarks), per-person T-pose limb calibration ([`BodyCalibration`]), the
//! knuckle line perpendicular to the forearm ([`constrain_knuckle_line`]), the palm's whole shape
//! from the hand model's 3D ([`lift::hand_shape_from_world`]); and, measured in this round and
//! left off (no consistent gain on the dev set and the dev sequence, eval/RESULTS.md): the same
//! noise-bias correction on the lift's depth magnitudes, the average of the pose palm's two
//! depth solutions for arms without a hand ([`combine_mirror_solutions`]), the hand model's
//! depth in the hand's own scale ([`lift::hand_scale`]) or lifted from its lengths
//! ([`lift::hand_depth_lifted`]), the noise-bias correction on shoulder roll near 180
//! ([`debias_about`]); the image length's own 2D error in the exact depth fusion
//! ([`LiftParams::image_length_noise`]) (lowers roll, raises pitch above the paper's), the
//! partner bound from the farther side only ([`PartnerBound::FartherOnly`]; no consistent change).
//! Likewise the arm's world lengths fused with Winter's anthropometric lengths for the torso's
//! image height ([`Ingredients::anthropometric_length`], [`lift::anthropometric_length_px`];
//! MediaPipe's world upper arm is ~0.83 of the true length relative to its torso, the
//! anthropometric one ~1.25 on the dev bodies, the fusion ~1.04): pitch 6.46 -> 6.34 but roll
//! 19.59 -> 20.56 and forearm, wrist and the dev sequence worse. Across the length choices pitch
//! and the other angles trade against each other: deeper upper arms dilute MediaPipe's 2D
//! shoulder offset (its shoulder landmark sits ~5% of the torso height above the joint centre),
//! which helps pitch, but amplify its confident depth-sign errors, which hurts roll.

pub mod anatomy;
pub mod lift;
#[cfg(test)]
mod tests;

use mimic_common::samples::{ArmAngles, HandLandmarks, PoseLandmarks, SampleMeta};
use mimic_common::{Arm, ArmJoint};
use std::f64::consts::PI;

#[allow(unused_imports)]
use crate::geom::ZERO_SIN_TOL;
use crate::geom::{is_finite, is_nonzero, is_parallel, reject, Vec3};
use crate::paper::{self, PaperArmAngles};
use crate::prepare::{self, ArmPoints};
use crate::{LandmarkSource, ReconstructOptions};

pub use lift::{
    BodyCalibration, CalibrationEvent, DepthMagnitude, DepthSign, HandLiftScale, LiftParams, PalmarCue, PartnerBound,
    TPoseCalibrator,
};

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
pub fn landmark_sigma_2d_px(pose: &PoseLandmarks) -> f64 {
    match lift::torso_px(pose) {
        Some(t) => LANDMARK_2D_SIGMA_TORSO_FRACTION * t,
        None => LANDMARK_2D_SIGMA_FRACTION * (pose.image_width as f64).hypot(pose.image_height as f64),
    }
}

/// Standard deviation (degrees) of an elbow angle from the depth uncertainty of its two limbs
/// (`sigma_dz_*`, pixels, NaN = unknown: 2D error only) and the 2D error `sigma_2d_px`, each limb's
/// direction error being its position error over its length.
pub fn elbow_sigma_deg(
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

/// Forearm rotation reported where the palm is not observed (no matched hand): 180 degrees, the
/// forearm's mid-position between pronation and supination in the paper's convention (palm down
/// in the T-pose, palm toward the thigh with the arm hanging), which config/nico.toml maps to
/// `l_wrist_z` / `r_wrist_z` at their `neutral_deg` 0 (analytic [90, 270] -> motor [-90, 90]).
pub const UNOBSERVED_FOREARM_ROTATION_RAD: f64 = PI;

/// Wrist bend reported where the palm is not observed: 180 degrees, the straight wrist, which
/// config/nico.toml maps to `l_wrist_x` / `r_wrist_x` at their `neutral_deg` 0 (analytic
/// [145, 230] -> motor [-35, 50]).
pub const UNOBSERVED_WRIST_BEND_RAD: f64 = PI;

/// Which ingredients are on ([`Default`]: all, the method as shipped).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ingredients {
    pub lift_depth: bool,
    /// Limb lengths symmetric and never shorter than their image projection
    /// ([`lift::lift_pose`]); off (the default): each limb's own world length. Shoulder pitch's
    /// own lift ([`Ingredients::pitch_partner_bound`]) always bounds them.
    pub length_bound: bool,
    pub depth_magnitude: DepthMagnitude,
    pub depth_sign: DepthSign,
    pub hand_world_depth: bool,
    /// The palm's whole shape from the hand model's 3D (its world landmarks, scaled by the body
    /// and placed at the image wrist), not only its depth ([`lift::hand_shape_from_world`]):
    /// image x/y and world z of a palm seen edge-on can disagree. Needs `hand_world_depth`.
    pub hand_world_shape: bool,
    /// Mirror a matched hand's 3D in depth when its chirality contradicts the arm it is
    /// attached to (the tips on the dorsal side, [`lift::palmar_offset`]); `None`: off.
    pub hand_chirality: Option<PalmarCue>,
    /// `None`: the paper's behind-the-body test (0.1 degree).
    pub frontal_band_sin: Option<f64>,
    /// `None`: the paper's straight-arm switch.
    pub straight_blend_deg: Option<(f64, f64)>,
    /// Knuckle line perpendicular to the forearm: fixes the knuckles' depth where the forearm
    /// points out of the image plane ([`constrain_knuckle_line`]).
    pub knuckle_line: bool,
    /// Widen the straight-arm blend per arm to [1, 3] standard deviations of the elbow angle
    /// propagated from the lift's depth uncertainty and MediaPipe's 2D error
    /// ([`elbow_sigma_deg`]); never narrower than `straight_blend_deg`.
    pub elbow_uncertainty_band: bool,
    /// The person's T-pose calibration ([`BodyCalibration`]): the shoulder landmarks moved onto
    /// the shoulder joint centres ([`BodyCalibration::place_shoulders`]) and, with
    /// `calibrated_lengths`, the limb proportions; `None`: uncalibrated.
    pub calibration: Option<BodyCalibration>,
    /// The calibration's limb proportions replace the world landmarks' lengths (off: the
    /// proportions of a single frame's image are noisier than the world lengths, eval/RESULTS.md).
    pub calibrated_lengths: bool,
    /// Camera focal length in pixels (its intrinsics). With a `calibration`, shoulder pitch's own
    /// lift is perspective ([`lift::lift_pose_perspective`]); uncalibrated it is not, because
    /// perspective is exact for joint centres and the uncalibrated shoulder landmark is not one
    /// (dev set 6.09 -> 5.67 but dev sequence 5.06 -> 5.93 without the calibration). `None`:
    /// scaled orthographic.
    pub focal_px: Option<f64>,
    /// With `focal_px`: every angle from the perspective lift, calibrated or not (exact on perfect
    /// landmarks; on MediaPipe's it loses the anatomical sign choice, which is scaled-orthographic).
    pub perspective_all_angles: bool,
    /// Arms without a matched hand: the palm's two depth solutions (the pose's knuckles as given
    /// and mirrored in depth about the wrist, the same 2D) both evaluated and their forearm
    /// rotations and wrist bends averaged ([`combine_mirror_solutions`]).
    pub pose_palm_mirror_average: bool,
    /// Elbow bend corrected for the noise bias of a magnitude near zero: the deviation from
    /// straight d reported as sqrt(max(0, d^2 - sigma^2)) with sigma the elbow's propagated
    /// uncertainty ([`elbow_sigma_deg`]; Rice's bias of |x| for a noisy 2D vector).
    pub elbow_noise_debias: bool,
    /// The hand model's depth scaled by the hand's own pixels per metre (its image landmarks
    /// fitted to its world landmarks, [`lift::hand_scale`]) instead of the body's.
    pub hand_own_scale: bool,
    /// The hand's depth lifted from its 2D and the hand model's 3D lengths like the arm's
    /// ([`lift::hand_depth_lifted`], in the hand's own scale); needs `hand_world_depth`.
    pub hand_lift: bool,
    /// The hand's depth lifted from its 2D and the hand model's 3D lengths with the exact fusion
    /// ([`lift::hand_depth_lifted_exact`]) at this scale; `None`: off. Needs `hand_world_depth`;
    /// takes precedence over `hand_lift`.
    pub hand_lift_exact: Option<lift::HandLiftScale>,
    /// The hand model's depth scaled by the anatomical pixels per metre at the hand
    /// ([`lift::anthropometric_hand_scale`]) instead of the body's.
    pub hand_anthropometric_scale: bool,
    /// The lift's depth magnitudes corrected for their noise bias like the elbow
    /// ([`LiftParams::depth_noise_debias`]).
    pub depth_noise_debias: bool,
    /// The exact depth fusion also weighs the image length's 2D error
    /// ([`LiftParams::image_length_noise`]).
    pub depth_image_length_noise: bool,
    /// When the length bound includes the partner limb's image length ([`LiftParams::partner_image_bound`]).
    pub partner_image_bound: PartnerBound,
    /// Shoulder pitch from its own lift: bounded lengths (symmetric, at least their projection,
    /// [`Ingredients::length_bound`]) with this partner bound ([`reconstruct_detailed`]);
    /// `None`: from the same lift as the other angles.
    pub pitch_partner_bound: Option<PartnerBound>,
    /// The arm's world lengths fused with the anthropometric lengths for the torso's image height
    /// ([`LiftParams::anthropometric_length`]).
    pub anthropometric_length: bool,
    /// Shoulder roll near 180 (the upper arm along the shoulder line's outward direction)
    /// corrected for the same noise bias as the elbow: its deviation from 180 is the angle of a
    /// noisy direction from a fixed one ([`debias_about`]), sigma the upper arm's direction
    /// uncertainty.
    pub roll_noise_debias: bool,
    /// Arms without a matched hand report the neutral wrist bend ([`UNOBSERVED_WRIST_BEND_RAD`])
    /// instead of the pose-only palm's guess; their `PoseOnly` source flags it as not observed.
    pub neutral_unobserved_wrist: bool,
    /// The same for forearm rotation ([`UNOBSERVED_FOREARM_ROTATION_RAD`]).
    pub neutral_unobserved_forearm: bool,
    /// Arms without a matched hand: of the palm's two depth solutions (as for
    /// `pose_palm_mirror_average`) the one whose forearm rotation is nearer the neutral
    /// [`UNOBSERVED_FOREARM_ROTATION_RAD`] (the least twisted posture).
    pub pose_palm_nearest_neutral: bool,
    /// Each arm's two depth signs (upper arm, forearm) chosen among their four combinations by
    /// the world landmarks' evidence plus a penalty for leaving the anatomical range of the
    /// elbow, forearm, wrist and shoulder ([`anatomy`]); off: the world landmarks' signs.
    /// Scaled-orthographic lift only.
    pub anatomical_signs: bool,
    /// In video (a prior frame given, [`reconstruct_with_prior`]): the anatomical sign choice also
    /// weighs each combination's change of limb direction since the previous frame
    /// ([`anatomy::TemporalPrior::change_cost`]). Needs `anatomical_signs`.
    pub temporal_signs: bool,
    /// The anatomical sign choice also weighs the generic viewpoint: a candidate bent more in 3D
    /// than the image shows costs ln(bend_3d / bend_2d) ([`anatomy::generic_view_cost`]). Needs
    /// `anatomical_signs`.
    pub generic_view_signs: bool,
    /// In video ([`anatomy::SignTracker`]): an arm whose hand is lost reports its last
    /// hand-measured forearm rotation and wrist bend, fading into the frame's own values over
    /// [`anatomy::HELD_PALM_DECAY_S`].
    pub hold_unobserved_palm: bool,
}

impl Default for Ingredients {
    fn default() -> Self {
        Self {
            lift_depth: true,
            length_bound: false,
            depth_magnitude: DepthMagnitude::FusedExact,
            depth_sign: DepthSign::World,
            hand_world_depth: true,
            hand_world_shape: false,
            hand_chirality: Some(PalmarCue::FingersAndThumb),
            frontal_band_sin: Some(FRONTAL_BAND_SIN),
            straight_blend_deg: Some(STRAIGHT_BLEND_DEG),
            knuckle_line: false,
            elbow_uncertainty_band: true,
            calibration: None,
            calibrated_lengths: false,
            focal_px: None,
            perspective_all_angles: false,
            pose_palm_mirror_average: false,
            elbow_noise_debias: true,
            hand_own_scale: false,
            hand_lift: false,
            hand_lift_exact: None,
            hand_anthropometric_scale: false,
            depth_noise_debias: false,
            depth_image_length_noise: false,
            partner_image_bound: PartnerBound::Never,
            anthropometric_length: false,
            pitch_partner_bound: Some(PartnerBound::Always),
            roll_noise_debias: false,
            neutral_unobserved_wrist: true,
            neutral_unobserved_forearm: false,
            pose_palm_nearest_neutral: false,
            anatomical_signs: true,
            temporal_signs: true,
            generic_view_signs: true,
            hold_unobserved_palm: true,
        }
    }
}

impl Ingredients {
    /// Everything off: the paper's method (on the same landmark source).
    pub fn none() -> Self {
        Self {
            lift_depth: false,
            length_bound: false,
            depth_magnitude: DepthMagnitude::Lengths,
            depth_sign: DepthSign::World,
            hand_world_depth: false,
            hand_world_shape: false,
            hand_chirality: None,
            frontal_band_sin: None,
            straight_blend_deg: None,
            knuckle_line: false,
            elbow_uncertainty_band: false,
            calibration: None,
            calibrated_lengths: false,
            focal_px: None,
            perspective_all_angles: false,
            pose_palm_mirror_average: false,
            elbow_noise_debias: false,
            hand_own_scale: false,
            hand_lift: false,
            hand_lift_exact: None,
            hand_anthropometric_scale: false,
            depth_noise_debias: false,
            depth_image_length_noise: false,
            partner_image_bound: PartnerBound::Always,
            anthropometric_length: false,
            pitch_partner_bound: None,
            roll_noise_debias: false,
            neutral_unobserved_wrist: false,
            neutral_unobserved_forearm: false,
            pose_palm_nearest_neutral: false,
            anatomical_signs: false,
            temporal_signs: false,
            generic_view_signs: false,
            hold_unobserved_palm: false,
        }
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
/// `ing.straight_blend_deg`).
fn rotation_base(
    v_la: &Vec3,
    v_lf: &Vec3,
    v_lrs: &Vec3,
    ing: &Ingredients,
    elbow_band_deg: Option<(f64, f64)>,
) -> Option<Vec3> {
    let Some((lo, hi)) = ing.straight_blend_deg else {
        // Paper's switch, but its behind test widened by the band.
        return paper::rotation_base(&frontal(v_la, ing.frontal_band_sin), v_lf, v_lrs);
    };
    if !(is_nonzero(v_la, 0.0) && is_nonzero(v_lf, 0.0) && is_finite(v_lrs)) {
        return None;
    }
    // The straight-arm reference V_LA x V_LRS loses its direction as the arm nears the
    // shoulder line (T-pose), where the paper switches to (0, 1, 0): blend over the same band,
    // measured as the angle between V_LA and the shoulder line.
    let cross = if v_lrs.norm() > 0.0 { v_la.cross(v_lrs) / (v_la.norm() * v_lrs.norm()) } else { Vec3::zeros() };
    let cross = if behind(v_la, ing.frontal_band_sin) { -cross } else { cross };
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

/// The six angles of one prepared arm under `ing`'s formulations.
pub fn arm_angles(points: &ArmPoints, ing: &Ingredients) -> PaperArmAngles {
    arm_angles_with_elbow_band(points, ing, ing.straight_blend_deg)
}

/// [`arm_angles`] with the straight-to-bent blend over `elbow_band_deg` instead of
/// `ing.straight_blend_deg`.
pub fn arm_angles_with_elbow_band(
    points: &ArmPoints,
    ing: &Ingredients,
    elbow_band_deg: Option<(f64, f64)>,
) -> PaperArmAngles {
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
    let shoulder_roll = arm_ok.then(|| paper::shoulder_roll(&frontal(&v_la, ing.frontal_band_sin))).flatten();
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

/// Depth of the knuckle line u = index - pinky from the anatomical constraint u . f = 0 (the
/// MCP line is perpendicular to the forearm f; wrist flexion turns about an axis parallel to it,
/// so flexion keeps it). With u's image components known, u_z = -(u_x f_x + u_y f_y) / f_z. The
/// constraint is informative in proportion to how far the forearm points out of the image
/// plane, where the hand model's own knuckle depth is least reliable (the palm seen
/// edge-on), so the two are blended with weight (f_z / |f|)^2. Points are (x, y, z) in pixels;
/// the knuckles' mean depth is kept.
pub fn constrain_knuckle_line(forearm: [f64; 3], index: &mut [f64; 3], pinky: &mut [f64; 3]) {
    let norm = (forearm[0].powi(2) + forearm[1].powi(2) + forearm[2].powi(2)).sqrt();
    let u = [index[0] - pinky[0], index[1] - pinky[1], index[2] - pinky[2]];
    if norm.is_nan() || norm <= 0.0 || !u.iter().all(|c| c.is_finite()) {
        return;
    }
    let w = (forearm[2] / norm).powi(2);
    if w < 1e-6 {
        return;
    }
    let u_xy = u[0].hypot(u[1]);
    let constrained = (-(u[0] * forearm[0] + u[1] * forearm[1]) / forearm[2]).clamp(-3.0 * u_xy, 3.0 * u_xy);
    let u_z = w * constrained + (1.0 - w) * u[2];
    let mid = 0.5 * (index[2] + pinky[2]);
    index[2] = mid + 0.5 * u_z;
    pinky[2] = mid - 0.5 * u_z;
}

/// [`constrain_knuckle_line`] on each arm's knuckles: the matched hand's 5/17 and the pose's own
/// index/pinky landmarks, with the (refined) pose's forearm.
fn constrain_knuckles(pose: &mut PoseLandmarks, hands: Option<&mut HandLandmarks>, opts: &ReconstructOptions) {
    let (w, h) = (pose.image_width as f64, pose.image_height as f64);
    if !(w > 0.0 && h > 0.0) {
        return;
    }
    let to_px = |l: &mimic_common::Landmark| [l.x as f64 * w, l.y as f64 * h, l.z as f64 * w];
    let slots = match &hands {
        Some(hs) => prepare::match_hands(pose, hs, opts),
        None => [None; 2],
    };
    let mut hands = hands;
    for arm in Arm::BOTH {
        // Raw landmark indices of this (subject's) arm: a mirrored view labels it as the other.
        let raw_arm = if opts.image_mirrored { other_arm(arm) } else { arm };
        let idx = prepare::ArmIndices::of(raw_arm);
        let (e, wr) = (to_px(&pose.landmarks[idx.elbow]), to_px(&pose.landmarks[idx.wrist]));
        let f = [wr[0] - e[0], wr[1] - e[1], wr[2] - e[2]];
        if !f.iter().all(|c| c.is_finite()) {
            continue;
        }
        let (mut i, mut p) = (to_px(&pose.landmarks[idx.index]), to_px(&pose.landmarks[idx.pinky]));
        constrain_knuckle_line(f, &mut i, &mut p);
        pose.landmarks[idx.index].z = (i[2] / w) as f32;
        pose.landmarks[idx.pinky].z = (p[2] / w) as f32;
        if let (Some(hs), Some(slot)) = (hands.as_deref_mut(), slots[arm.index()]) {
            let hand = &mut hs.hands[slot];
            let (mut i, mut p) =
                (to_px(&hand.landmarks[prepare::HAND_INDEX_MCP]), to_px(&hand.landmarks[prepare::HAND_PINKY_MCP]));
            constrain_knuckle_line(f, &mut i, &mut p);
            hand.landmarks[prepare::HAND_INDEX_MCP].z = (i[2] / w) as f32;
            hand.landmarks[prepare::HAND_PINKY_MCP].z = (p[2] / w) as f32;
        }
    }
}

/// The landmarks the geometry sees under `ing`: lifted pose depth, hand depth from the hand
/// model's 3D. Returns the options to prepare them with (lifting works in the image frame).
pub fn refine_landmarks(
    pose: &PoseLandmarks,
    hands: Option<&HandLandmarks>,
    opts: &ReconstructOptions,
    ing: &Ingredients,
) -> (PoseLandmarks, Option<HandLandmarks>, ReconstructOptions, [f64; 33]) {
    let mut sigma_px = [f64::NAN; 33];
    let mut opts = *opts;
    let mut pose_out = *pose;
    let mut perspective = None;
    if ing.lift_depth {
        let params = ing.lift_params();
        let lifted = match ing.full_perspective_focal_px() {
            Some(f) => {
                // Depth uncertainty as for the scaled-orthographic lift (the same limbs and evidence).
                if let Some((_, sig)) = lift::lift_pose_with_sigma(pose, &params) {
                    sigma_px = sig;
                }
                perspective = lift::lift_pose_perspective(pose, &params, f);
                perspective.map(|p| p.pose)
            }
            None => lift::lift_pose_with_sigma(pose, &params).map(|(p, sig)| {
                sigma_px = sig;
                p
            }),
        };
        if let Some(lifted) = lifted {
            pose_out = lifted;
            opts.landmark_source = LandmarkSource::Image;
        }
    }
    let hands_out = hands.map(|h| {
        let mut h = *h;
        if let Some(cue) = ing.hand_chirality {
            let slots = prepare::match_hands(pose, &h, &opts);
            for arm in Arm::BOTH {
                let Some(slot) = slots[arm.index()] else { continue };
                // The side as it appears in the image (a mirrored view shows the other hand).
                let raw_arm = if opts.image_mirrored { other_arm(arm) } else { arm };
                let expected = if raw_arm == Arm::Right { 1.0 } else { -1.0 };
                let offset = lift::hand_palmar_offset(&h.hands[slot], pose.image_width, pose.image_height, cue);
                if offset.is_some_and(|s| s * expected < -lift::PALMAR_OFFSET_MIN) {
                    h.hands[slot] = lift::mirror_hand_depth(&h.hands[slot]);
                }
            }
        }
        if let (Some(p), Some(f)) = (&perspective, ing.full_perspective_focal_px()) {
            // Perspective: each matched hand moved to the torso's depth with the hand model's depth.
            let slots = prepare::match_hands(pose, &h, &opts);
            for arm in Arm::BOTH {
                let Some(slot) = slots[arm.index()] else { continue };
                let raw_arm = if opts.image_mirrored { other_arm(arm) } else { arm };
                let wrist_depth = p.depth_m[prepare::ArmIndices::of(raw_arm).wrist];
                if let Some(moved) =
                    lift::hand_perspective(&h.hands[slot], pose.image_width, pose.image_height, f, p, wrist_depth)
                {
                    h.hands[slot] = moved;
                }
            }
        } else if ing.hand_world_depth && opts.landmark_source == LandmarkSource::Image {
            if let Some(px_per_m) = lift::torso_scale(pose) {
                for hand in h.hands.iter_mut().filter(|x| x.is_present()) {
                    let px_per_m = if ing.hand_anthropometric_scale {
                        lift::torso_px(pose).and_then(|t| lift::anthropometric_hand_scale(hand, t)).unwrap_or(px_per_m)
                    } else if ing.hand_own_scale {
                        lift::hand_scale(hand, pose.image_width, pose.image_height).unwrap_or(px_per_m)
                    } else {
                        px_per_m
                    };
                    let refined = if let Some(scale) = ing.hand_lift_exact {
                        let scale = match scale {
                            lift::HandLiftScale::Body => px_per_m,
                            lift::HandLiftScale::Hand => {
                                lift::hand_scale(hand, pose.image_width, pose.image_height).unwrap_or(px_per_m)
                            }
                            lift::HandLiftScale::Anthropometric => lift::torso_px(pose)
                                .and_then(|t| lift::anthropometric_hand_scale(hand, t))
                                .unwrap_or(px_per_m),
                        };
                        lift::hand_depth_lifted_exact(hand, pose.image_width, pose.image_height, scale)
                    } else if ing.hand_lift {
                        let scale = lift::hand_scale(hand, pose.image_width, pose.image_height).unwrap_or(px_per_m);
                        lift::hand_depth_lifted(hand, pose.image_width, pose.image_height, scale)
                    } else if ing.hand_world_shape {
                        lift::hand_shape_from_world(hand, pose.image_width, pose.image_height, px_per_m)
                    } else {
                        lift::hand_depth_from_world(hand, pose.image_width, px_per_m)
                    };
                    if let Some(refined) = refined {
                        *hand = refined;
                    }
                }
            }
        }
        h
    });
    let mut hands_out = hands_out;
    if ing.knuckle_line && opts.landmark_source == LandmarkSource::Image {
        constrain_knuckles(&mut pose_out, hands_out.as_mut(), &opts);
    }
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
pub fn reconstruct_with_prior(
    pose: &PoseLandmarks,
    hands: Option<&HandLandmarks>,
    opts: &ReconstructOptions,
    ing: &Ingredients,
    prior: Option<&anatomy::TemporalPrior>,
) -> (ArmAngles, [anatomy::ArmDirections; 2]) {
    let d = reconstruct_detailed(pose, hands, opts, ing, prior);
    (d.angles, d.directions)
}

/// What [`reconstruct_detailed`] found: the angles, each arm's chosen limb directions (the next
/// frame's prior), and the points the angles were computed from (for diagnostics).
#[derive(Debug, Clone, Copy)]
pub struct Detailed {
    pub angles: ArmAngles,
    pub directions: [anatomy::ArmDirections; 2],
    /// Each arm's final points (prepared frame, [`prepare::ArmPoints`]); `None` where the frame
    /// could not be prepared.
    pub points: [Option<ArmPoints>; 2],
    /// The torso-yaw rotation of the prepared frame ([`prepare::PreparedBody::yaw_compensation_rad`]).
    pub yaw_compensation_rad: f64,
    /// Each arm's straight-to-bent blend band (degrees) after the elbow-uncertainty widening.
    pub elbow_band_deg: [Option<(f64, f64)>; 2],
}

/// [`reconstruct_with_prior`] with the points behind the angles.
pub fn reconstruct_detailed(
    pose: &PoseLandmarks,
    hands: Option<&HandLandmarks>,
    opts: &ReconstructOptions,
    ing: &Ingredients,
    prior: Option<&anatomy::TemporalPrior>,
) -> Detailed {
    let placed;
    let pose = match &ing.calibration {
        Some(c) => {
            placed = c.place_shoulders(pose);
            &placed
        }
        None => pose,
    };
    let (mut angles, directions, points, yaw, bands) = reconstruct_inner(pose, hands, opts, ing, prior);
    let pitch_lift_differs = |b: &PartnerBound| *b != ing.partner_image_bound || !ing.length_bound;
    if let Some(bound) = ing.pitch_partner_bound.filter(|b| pitch_lift_differs(b) && ing.lift_depth) {
        let pitch = pitch_with_partner_bound(pose, hands, opts, ing, bound, prior);
        for arm in Arm::BOTH {
            if let (Some(p), Some(_)) = (pitch[arm.index()], angles.arm(arm).get_rad(ArmJoint::ShoulderPitch)) {
                angles.arm_mut(arm).set_rad(ArmJoint::ShoulderPitch, Some(p));
            }
        }
    }
    Detailed { angles, directions, points, yaw_compensation_rad: yaw, elbow_band_deg: bands }
}

/// Each arm's shoulder pitch (radians) from the lift with bounded lengths and the partner bound
/// `bound` ([`Ingredients::pitch_partner_bound`]); `None` where that lift gives none (the caller keeps its
/// own). Pitch depends only on the upper arm's depth magnitude: not its sign, nor the torso's yaw
/// (a rotation about the vertical), nor the mirroring of the right arm, so under scaled
/// orthography it comes straight from the lifted shoulder and elbow (the paper's formula in the
/// image frame, y down); under perspective ([`Ingredients::focal_px`]) the whole method runs again.
fn pitch_with_partner_bound(
    pose: &PoseLandmarks,
    hands: Option<&HandLandmarks>,
    opts: &ReconstructOptions,
    ing: &Ingredients,
    bound: PartnerBound,
    prior: Option<&anatomy::TemporalPrior>,
) -> [Option<f64>; 2] {
    let pitch_ing = Ingredients { partner_image_bound: bound, pitch_partner_bound: None, length_bound: true, ..*ing };
    if ing.focal_px.is_some() && (ing.calibration.is_some() || ing.perspective_all_angles) {
        let pitch_ing = Ingredients { perspective_all_angles: true, ..pitch_ing };
        let (with_bound, ..) = reconstruct_inner(pose, hands, opts, &pitch_ing, prior);
        return Arm::BOTH.map(|arm| with_bound.arm(arm).get_rad(ArmJoint::ShoulderPitch).map(f64::from));
    }
    let Some(lifted) = lift::lift_upper_arms(pose, &pitch_ing.lift_params()) else { return [None, None] };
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

impl Ingredients {
    /// The focal length when every angle is lifted under perspective.
    fn full_perspective_focal_px(&self) -> Option<f64> {
        self.focal_px.filter(|_| self.perspective_all_angles)
    }

    /// The depth lift's parameters under these ingredients ([`lift::lift_pose`]).
    pub fn lift_params(&self) -> LiftParams {
        LiftParams {
            sign: self.depth_sign,
            length_bound: self.length_bound,
            magnitude: self.depth_magnitude,
            calibration: if self.calibrated_lengths { self.calibration } else { None },
            depth_noise_debias: self.depth_noise_debias,
            image_length_noise: self.depth_image_length_noise,
            partner_image_bound: self.partner_image_bound,
            anthropometric_length: self.anthropometric_length,
        }
    }
}

type Inner = (ArmAngles, [anatomy::ArmDirections; 2], [Option<ArmPoints>; 2], f64, [Option<(f64, f64)>; 2]);

fn reconstruct_inner(
    pose: &PoseLandmarks,
    hands: Option<&HandLandmarks>,
    opts: &ReconstructOptions,
    ing: &Ingredients,
    prior: Option<&anatomy::TemporalPrior>,
) -> Inner {
    let mut chosen = [None; 2];
    let mut bands = [None; 2];
    let meta = SampleMeta { received_ns: 0, published_ns: 0, ..pose.meta };
    let mut out = ArmAngles { meta, ..Default::default() };
    let mut directions = [anatomy::ArmDirections::default(); 2];
    if !pose.is_present() {
        return (out, directions, chosen, 0.0, bands);
    }
    let (pose_r, hands_r, opts_r, sigma_px) = refine_landmarks(pose, hands, opts, ing);
    let Ok(body) = prepare::prepare(&pose_r, hands_r.as_ref(), &opts_r) else {
        return (out, directions, chosen, 0.0, bands);
    };
    // The palm's other depth solution for arms without a hand (same 2D, knuckles mirrored in
    // depth about the wrist).
    let mirrored_body = (ing.pose_palm_mirror_average || ing.pose_palm_nearest_neutral)
        .then(|| prepare::prepare(&mirror_pose_knuckle_depth(&pose_r), hands_r.as_ref(), &opts_r).ok())
        .flatten();
    let sigma_2d = landmark_sigma_2d_px(pose);
    // The other three depth-sign combinations of every arm (upper arm, forearm flipped), for the
    // anatomical choice.
    let flipped_bodies: Vec<(anatomy::SignFlip, prepare::PreparedBody)> = if ing.anatomical_signs
        && ing.lift_depth
        && ing.full_perspective_focal_px().is_none()
        && opts_r.landmark_source == LandmarkSource::Image
    {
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
                let a = arm_angles_with_elbow_band(pts, ing, ing.straight_blend_deg);
                let temporal = match (ing.temporal_signs, prior) {
                    (true, Some(p)) => p.change_cost(arm, pts),
                    _ => 0.0,
                };
                evidence.flip_cost(f)
                    + anatomy::penalty(&a, pts, ing.straight_blend_deg.unwrap_or(STRAIGHT_BLEND_DEG))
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
        let mut elbow_band = ing.straight_blend_deg;
        if let (true, Some((lo, hi)), Some(sd)) = (ing.elbow_uncertainty_band, ing.straight_blend_deg, sigma_deg) {
            elbow_band = Some((lo.max(sd), hi.max(3.0 * sd)));
        }
        let mut angles = arm_angles_with_elbow_band(points, ing, elbow_band);
        if let Some(mb) = &mirrored_body {
            let other = mb.arm(arm);
            if points.source == mimic_common::AngleSource::PoseOnly && other.source == points.source {
                let other = arm_angles_with_elbow_band(other, ing, elbow_band);
                angles = if ing.pose_palm_nearest_neutral {
                    nearest_neutral_solution(&angles, &other)
                } else {
                    combine_mirror_solutions(&angles, &other)
                };
            }
        }
        if ing.roll_noise_debias {
            let len = points.upper_arm().norm();
            let sdz = if sigma_px[raw.elbow].is_finite() { sigma_px[raw.elbow] } else { 0.0 };
            if len > 0.0 {
                let s = (sdz.hypot(sigma_2d) / len).min(1.0);
                angles.shoulder_roll = angles.shoulder_roll.map(|r| debias_about(r, PI, s));
            }
        }
        if let (true, Some(sd)) = (ing.elbow_noise_debias, sigma_deg) {
            angles.elbow_bend = angles.elbow_bend.map(|e| debias_elbow(e, sd.to_radians()));
        }
        if points.source == mimic_common::AngleSource::PoseOnly {
            angles = gate_unobserved_palm(&angles, ing.neutral_unobserved_forearm, ing.neutral_unobserved_wrist);
        }
        *out.arm_mut(arm) = angles.to_sample(points.source);
        directions[arm.index()] = anatomy::ArmDirections::of(points);
        chosen[arm.index()] = Some(*points);
        bands[arm.index()] = elbow_band;
    }
    (out, directions, chosen, body.yaw_compensation_rad, bands)
}

/// The angles of an arm whose palm is not observed: forearm rotation (`forearm`) and wrist bend
/// (`wrist`) at their neutral values wherever the forearm itself is known (the elbow bend is
/// valid), the other angles unchanged.
pub fn gate_unobserved_palm(a: &PaperArmAngles, forearm: bool, wrist: bool) -> PaperArmAngles {
    let known = a.elbow_bend.is_some();
    PaperArmAngles {
        forearm_rotation: if forearm { known.then_some(UNOBSERVED_FOREARM_ROTATION_RAD) } else { a.forearm_rotation },
        wrist_bend: if wrist { known.then_some(UNOBSERVED_WRIST_BEND_RAD) } else { a.wrist_bend },
        ..*a
    }
}

/// Of two palm solutions, the one whose forearm rotation is nearer the neutral
/// [`UNOBSERVED_FOREARM_ROTATION_RAD`] (circular distance; `a` on a tie or when either is unknown).
pub fn nearest_neutral_solution(a: &PaperArmAngles, b: &PaperArmAngles) -> PaperArmAngles {
    let dist = |r: f64| ((r - UNOBSERVED_FOREARM_ROTATION_RAD + PI).rem_euclid(2.0 * PI) - PI).abs();
    match (a.forearm_rotation, b.forearm_rotation) {
        (Some(x), Some(y)) if dist(y) < dist(x) => {
            PaperArmAngles { forearm_rotation: Some(y), wrist_bend: b.wrist_bend, ..*a }
        }
        _ => *a,
    }
}

/// The pose with each arm's pose knuckles (17/19, 18/20) mirrored in depth about their wrist:
/// the palm's other solution with the same 2D.
pub fn mirror_pose_knuckle_depth(pose: &PoseLandmarks) -> PoseLandmarks {
    let mut out = *pose;
    for (wrist, knuckles) in [(15, [17, 19]), (16, [18, 20])] {
        let zw = pose.landmarks[wrist].z;
        for k in knuckles {
            out.landmarks[k].z = 2.0 * zw - pose.landmarks[k].z;
        }
    }
    out
}

/// The angles of two equally likely palm solutions combined: forearm rotation at the midpoint of
/// the shorter arc between them (when they are opposite, the midpoint nearer the forearm's
/// neutral 90 degrees: the middle of its anatomical range in the paper's convention), wrist bend
/// averaged; the angles that do not depend on the palm are `a`'s.
pub fn combine_mirror_solutions(a: &PaperArmAngles, b: &PaperArmAngles) -> PaperArmAngles {
    let forearm_rotation = match (a.forearm_rotation, b.forearm_rotation) {
        (Some(x), Some(y)) => {
            let d = (y - x + PI).rem_euclid(2.0 * PI) - PI;
            let m1 = crate::geom::wrap_two_pi(x + d / 2.0);
            let m2 = crate::geom::wrap_two_pi(m1 + PI);
            let neutral = PI / 2.0;
            let dist = |m: f64| ((m - neutral + PI).rem_euclid(2.0 * PI) - PI).abs();
            // Opposite within a degree: the midpoint is undetermined by the arc; take the neutral side.
            Some(if (d.abs() - PI).abs() < 1f64.to_radians() && dist(m2) < dist(m1) { m2 } else { m1 })
        }
        (x, y) => x.or(y),
    };
    let wrist_bend = match (a.wrist_bend, b.wrist_bend) {
        (Some(x), Some(y)) => Some(0.5 * (x + y)),
        (x, y) => x.or(y),
    };
    PaperArmAngles { forearm_rotation, wrist_bend, ..*a }
}

/// An angle `a` (radians) whose distance d from `centre` is the angle of a noisy direction from
/// a fixed one, with d reported as sqrt(max(0, d^2 - sigma^2)) on the same side of `centre`.
pub fn debias_about(a: f64, centre: f64, sigma_rad: f64) -> f64 {
    let d = a - centre;
    centre + d.signum() * (d * d - sigma_rad * sigma_rad).max(0.0).sqrt()
}

/// Elbow bend (radians, pi = straight) with the deviation from straight d corrected for its noise
/// bias: sqrt(max(0, d^2 - sigma^2)).
pub fn debias_elbow(elbow_rad: f64, sigma_rad: f64) -> f64 {
    let d = PI - elbow_rad;
    PI - (d * d - sigma_rad * sigma_rad).max(0.0).sqrt()
}

/// The method as shipped (all ingredients).
pub fn reconstruct(pose: &PoseLandmarks, hands: Option<&HandLandmarks>, opts: &ReconstructOptions) -> ArmAngles {
    reconstruct_with(pose, hands, opts, &Ingredients::default())
}
