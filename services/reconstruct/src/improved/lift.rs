//! Depth from the accurate 2D landmarks and limb lengths ("lifting").
//!
//! MediaPipe's 2D image landmarks are accurate; its depth is not. Under a scaled-orthographic
//! camera a limb of known length L (pixels) whose ends are d pixels apart in the image has a
//! depth difference of +-sqrt(L^2 - d^2). The length comes from the body's own 3D proportions
//! (MediaPipe's metric world landmarks: their bone lengths are learned body priors and stable,
//! even where their directions are not), scaled to pixels by fitting the torso's world
//! landmarks to its image landmarks. MediaPipe's depth then only picks the sign (in front of /
//! behind the parent joint), and that sign matters little exactly where it is least reliable:
//! when the limb is nearly parallel to the image plane, sqrt(L^2 - d^2) is small.

use mimic_common::samples::{Hand, Landmark, PoseLandmarks, HAND_LANDMARK_COUNT};

/// Limb chain of the arms and shoulders, parent before child: (parent, child) pose indices.
/// Depth is propagated from the left shoulder (11), which keeps its own depth of 0.
pub const ARM_CHAIN: [(usize, usize); 11] = [
    (11, 12), // shoulder line: torso yaw
    (11, 13),
    (13, 15),
    (15, 17),
    (15, 19),
    (15, 21),
    (12, 14),
    (14, 16),
    (16, 18),
    (16, 20),
    (16, 22),
];

/// One person's body as measured once on a frame where they face the camera with the arms
/// straight out sideways in the image plane (a T-pose), as ratios to their torso's image height
/// (shoulder midpoint to hip midpoint): the torso's image height barely changes with body yaw,
/// so the ratios carry over to every view and distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyCalibration {
    pub upper_arm_per_torso: f64,
    pub forearm_per_torso: f64,
    pub shoulder_width_per_torso: f64,
    /// How far the pose model's shoulder landmarks sit above the shoulder joint centres, along the
    /// torso: a straight arm's joint centres lie on one line (in any camera, lines project to
    /// lines), so in the T-pose the shoulder landmark's distance from its arm's elbow -> wrist
    /// line is that offset (both arms averaged; positive: the landmark toward the head). MediaPipe
    /// marks the top of the shoulder, not the joint the arm turns about; the offset depends on the
    /// person's build (1-5% of the torso on the dev set's two bodies, eval/RESULTS.md).
    pub shoulder_drop_per_torso: f64,
}

/// Largest shoulder offset [`BodyCalibration::from_t_pose`] accepts, either way, per torso image
/// height: several times what MediaPipe shows (1-5%); beyond it the frame is not a clean T-pose
/// (a shrug, a misplaced landmark) and would misplace every later frame's shoulders.
pub const MAX_SHOULDER_DROP_PER_TORSO: f64 = 0.15;

/// [`BodyCalibration::is_t_pose`]: smallest image angle at each elbow (a straight arm).
pub const T_POSE_MIN_ELBOW_DEG: f64 = 165.0;
/// [`BodyCalibration::is_t_pose`]: largest angle between each forearm's image line and the
/// perpendicular to the torso (arms out sideways).
pub const T_POSE_MAX_TILT_DEG: f64 = 15.0;
/// [`BodyCalibration::is_t_pose`]: largest yaw of the world landmarks' shoulder line (the person
/// faces the camera; MediaPipe's world yaw reads 18-24 degrees at a true 30-45, 0-1 facing it).
pub const T_POSE_MAX_WORLD_YAW_DEG: f64 = 10.0;
/// [`BodyCalibration::is_t_pose`]: smallest visibility of the shoulders, elbows and wrists.
pub const T_POSE_MIN_VISIBILITY: f32 = 0.5;

/// Image height of the torso in pixels (shoulder midpoint to hip midpoint).
pub fn torso_px(pose: &PoseLandmarks) -> Option<f64> {
    torso_up_px(pose).map(|(_, t)| t)
}

/// Image pixels of a pose landmark.
fn image_px(pose: &PoseLandmarks, i: usize) -> [f64; 2] {
    let l = &pose.landmarks[i];
    [l.x as f64 * pose.image_width as f64, l.y as f64 * pose.image_height as f64]
}

/// The torso's unit "up" direction in the image (hip midpoint -> shoulder midpoint) and its length
/// in pixels ([`torso_px`]).
fn torso_up_px(pose: &PoseLandmarks) -> Option<([f64; 2], f64)> {
    let (w, h) = (pose.image_width as f64, pose.image_height as f64);
    let lm = &pose.landmarks;
    if !TORSO.iter().all(|&i| finite(&lm[i])) {
        return None;
    }
    let mid = |a: usize, b: usize| [(lm[a].x + lm[b].x) as f64 * 0.5 * w, (lm[a].y + lm[b].y) as f64 * 0.5 * h];
    let (s, hp) = (mid(11, 12), mid(23, 24));
    let t = (s[0] - hp[0]).hypot(s[1] - hp[1]);
    (t > 0.0).then_some(([(s[0] - hp[0]) / t, (s[1] - hp[1]) / t], t))
}

/// Each arm as (shoulder, elbow, wrist) pose indices.
const ARMS: [[usize; 3]; 2] = [[11, 13, 15], [12, 14, 16]];

impl BodyCalibration {
    /// From a T-pose ([`BodyCalibration::is_t_pose`]): both sides' image lengths, averaged, and
    /// the shoulder landmarks' offset from the straight arms' lines; `None` for incomplete arms or
    /// an offset beyond [`MAX_SHOULDER_DROP_PER_TORSO`].
    pub fn from_t_pose(pose: &PoseLandmarks) -> Option<Self> {
        let lm = &pose.landmarks;
        let (up, torso) = torso_up_px(pose)?;
        let d = |a: usize, b: usize| {
            (finite(&lm[a]) && finite(&lm[b])).then(|| {
                let (p, q) = (image_px(pose, a), image_px(pose, b));
                (q[0] - p[0]).hypot(q[1] - p[1])
            })
        };
        let mut drop = 0.0;
        for [s, e, w] in ARMS {
            if !(finite(&lm[s]) && finite(&lm[e]) && finite(&lm[w])) {
                return None;
            }
            let (ps, pe, pw) = (image_px(pose, s), image_px(pose, e), image_px(pose, w));
            let f = [pw[0] - pe[0], pw[1] - pe[1]];
            let len = f[0].hypot(f[1]);
            if len.is_nan() || len <= 0.0 {
                return None;
            }
            // Unit normal of the forearm's line, turned toward the head.
            let mut n = [-f[1] / len, f[0] / len];
            if n[0] * up[0] + n[1] * up[1] < 0.0 {
                n = [-n[0], -n[1]];
            }
            drop += ((ps[0] - pe[0]) * n[0] + (ps[1] - pe[1]) * n[1]) / torso / 2.0;
        }
        let c = Self {
            upper_arm_per_torso: (d(11, 13)? + d(12, 14)?) / 2.0 / torso,
            forearm_per_torso: (d(13, 15)? + d(14, 16)?) / 2.0 / torso,
            shoulder_width_per_torso: d(11, 12)? / torso,
            shoulder_drop_per_torso: drop,
        };
        ([c.upper_arm_per_torso, c.forearm_per_torso, c.shoulder_width_per_torso]
            .iter()
            .all(|r| r.is_finite() && *r > 0.0)
            && c.shoulder_drop_per_torso.abs() <= MAX_SHOULDER_DROP_PER_TORSO)
            .then_some(c)
    }

    /// Whether the frame shows a T-pose facing the camera, the frame [`BodyCalibration::from_t_pose`]
    /// needs: both arms straight ([`T_POSE_MIN_ELBOW_DEG`]) and out sideways, away from the body and
    /// perpendicular to the torso ([`T_POSE_MAX_TILT_DEG`]), in the image; the world landmarks'
    /// shoulder line facing the camera ([`T_POSE_MAX_WORLD_YAW_DEG`]); the arms clearly visible.
    /// (The image alone cannot tell a T-pose from straight arms 45 degrees forward at a short
    /// camera distance, whose hands perspective spreads as far: those calibrate slightly worse.)
    pub fn is_t_pose(pose: &PoseLandmarks) -> bool {
        Self::t_pose_world_yaw_rad(pose).is_some_and(|y| y <= T_POSE_MAX_WORLD_YAW_DEG.to_radians())
    }

    /// The world landmarks' shoulder-line yaw (radians, 0 = facing the camera) of a frame whose
    /// arms pass [`BodyCalibration::is_t_pose`]'s image tests, at any yaw; `None` otherwise.
    pub fn t_pose_world_yaw_rad(pose: &PoseLandmarks) -> Option<f64> {
        let lm = &pose.landmarks;
        let wl = &pose.world_landmarks_m;
        let (up, _) = torso_up_px(pose)?;
        if !ARMS.iter().flatten().all(|&i| finite(&lm[i]) && lm[i].visibility >= T_POSE_MIN_VISIBILITY) {
            return None;
        }
        if !(finite(&wl[11]) && finite(&wl[12])) {
            return None;
        }
        let world_yaw = ((wl[11].z - wl[12].z) as f64).abs().atan2(((wl[11].x - wl[12].x) as f64).abs());
        let (l_sh, r_sh) = (image_px(pose, 11), image_px(pose, 12));
        ARMS.iter()
            .all(|&[s, e, w]| {
                let (ps, pe, pw) = (image_px(pose, s), image_px(pose, e), image_px(pose, w));
                let other = if s == 11 { r_sh } else { l_sh };
                // Outward along the shoulder line, from the other shoulder to this one.
                let out = [ps[0] - other[0], ps[1] - other[1]];
                let (a, f) = ([ps[0] - pe[0], ps[1] - pe[1]], [pw[0] - pe[0], pw[1] - pe[1]]);
                let (la, lf) = (a[0].hypot(a[1]), f[0].hypot(f[1]));
                if !(la > 0.0 && lf > 0.0) {
                    return false;
                }
                let elbow = ((a[0] * f[0] + a[1] * f[1]) / (la * lf)).clamp(-1.0, 1.0).acos();
                let tilt = ((f[0] * up[0] + f[1] * up[1]) / lf).abs().clamp(0.0, 1.0).asin();
                let outward = -(a[0] * out[0] + a[1] * out[1]) > 0.0 && f[0] * out[0] + f[1] * out[1] > 0.0;
                elbow >= T_POSE_MIN_ELBOW_DEG.to_radians() && tilt <= T_POSE_MAX_TILT_DEG.to_radians() && outward
            })
            .then_some(world_yaw)
    }

    /// The pose with its two shoulder landmarks moved onto the shoulder joint centres: down the
    /// torso by [`BodyCalibration::shoulder_drop_per_torso`] of its image height (image landmarks
    /// only; the world landmarks give lengths and depth evidence, not positions).
    pub fn place_shoulders(&self, pose: &PoseLandmarks) -> PoseLandmarks {
        let mut out = *pose;
        let Some((up, torso)) = torso_up_px(pose) else { return out };
        let (w, h) = (pose.image_width as f64, pose.image_height as f64);
        let shift = self.shoulder_drop_per_torso * torso;
        for i in [11, 12] {
            let l = &mut out.landmarks[i];
            l.x = (l.x as f64 - shift * up[0] / w) as f32;
            l.y = (l.y as f64 - shift * up[1] / h) as f32;
        }
        out
    }

    /// The mean of several calibrations (e.g. the frames of a held T-pose); `None` for none.
    pub fn mean(cals: &[Self]) -> Option<Self> {
        let n = cals.len() as f64;
        (n > 0.0).then(|| {
            let m = |f: fn(&Self) -> f64| cals.iter().map(f).sum::<f64>() / n;
            Self {
                upper_arm_per_torso: m(|c| c.upper_arm_per_torso),
                forearm_per_torso: m(|c| c.forearm_per_torso),
                shoulder_width_per_torso: m(|c| c.shoulder_width_per_torso),
                shoulder_drop_per_torso: m(|c| c.shoulder_drop_per_torso),
            }
        })
    }

    /// The calibrated length (pixels) of a limb of the arm chain, if it is one of the calibrated.
    fn length_px(&self, parent: usize, child: usize, torso_px: f64) -> Option<f64> {
        let r = match (parent, child) {
            (11, 12) => self.shoulder_width_per_torso,
            (11, 13) | (12, 14) => self.upper_arm_per_torso,
            (13, 15) | (14, 16) => self.forearm_per_torso,
            _ => return None,
        };
        Some(r * torso_px)
    }
}

/// The T-pose calibration of a video stream: the mean of [`BodyCalibration::from_t_pose`] over
/// the first `frames_needed` frames that pass [`BodyCalibration::is_t_pose`] (not necessarily
/// consecutive), then fixed. A person absent for `forget_after_ns` (someone else may come) clears
/// it and calibration starts again.
#[derive(Debug, Clone, PartialEq)]
pub struct TPoseCalibrator {
    frames_needed: usize,
    forget_after_ns: u64,
    collected: Vec<BodyCalibration>,
    calibration: Option<BodyCalibration>,
    last_seen_ns: Option<u64>,
}

/// What a frame did to a [`TPoseCalibrator`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CalibrationEvent {
    /// The frame completed the calibration.
    Calibrated(BodyCalibration),
    /// The person had been absent long enough: the calibration was cleared.
    Forgotten,
}

impl TPoseCalibrator {
    /// `frames_needed` 0 never calibrates.
    pub fn new(frames_needed: usize, forget_after_ns: u64) -> Self {
        Self { frames_needed, forget_after_ns, collected: Vec::new(), calibration: None, last_seen_ns: None }
    }

    /// Feeds the frame captured at `t_ns`.
    pub fn observe(&mut self, pose: &PoseLandmarks, t_ns: u64) -> Option<CalibrationEvent> {
        if !pose.is_present() {
            let gone = self.last_seen_ns.is_some_and(|t| t_ns.saturating_sub(t) >= self.forget_after_ns);
            if gone && (self.calibration.is_some() || !self.collected.is_empty()) {
                self.collected.clear();
                self.calibration = None;
                self.last_seen_ns = None;
                return Some(CalibrationEvent::Forgotten);
            }
            return None;
        }
        self.last_seen_ns = Some(t_ns);
        if self.calibration.is_some() || self.frames_needed == 0 || !BodyCalibration::is_t_pose(pose) {
            return None;
        }
        self.collected.push(BodyCalibration::from_t_pose(pose)?);
        if self.collected.len() < self.frames_needed {
            return None;
        }
        self.calibration = BodyCalibration::mean(&self.collected);
        self.collected.clear();
        self.calibration.map(CalibrationEvent::Calibrated)
    }

    pub fn calibration(&self) -> Option<BodyCalibration> {
        self.calibration
    }
}

/// How [`lift_pose`] estimates depth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiftParams {
    pub sign: DepthSign,
    /// Symmetric limb lengths, at least their image projection (`limb_length_m`).
    pub length_bound: bool,
    pub magnitude: DepthMagnitude,
    /// Calibrated shoulder/arm lengths replace the world-landmark ones.
    pub calibration: Option<BodyCalibration>,
    /// Each depth magnitude m reported as sqrt(max(0, m^2 - sigma^2)), sigma its uncertainty.
    pub depth_noise_debias: bool,
    /// [`DepthMagnitude::FusedExact`] also weighs the image length's own 2D error (two landmarks'
    /// [`super::landmark_sigma_2d_px`]); off: the image length is exact.
    pub image_length_noise: bool,
    /// With `length_bound`: when the partner limb's image length bounds the length too
    /// (bilateral symmetry).
    pub partner_image_bound: PartnerBound,
    /// With `length_bound`: the upper arm's and forearm's world length fused by their
    /// uncertainties with the anthropometric length for the torso's image height
    /// ([`anthropometric_length_px`]) before the image bounds apply.
    pub anthropometric_length: bool,
}

/// Segment lengths as fractions of body height H, Winter (2009), *Biomechanics and Motor Control
/// of Human Movement*, 4th ed., Fig. 4.1 (after Drillis & Contini 1966): upper arm 0.186 H,
/// forearm 0.146 H; the torso from shoulder height 0.818 H to hip (greater trochanter) height
/// 0.530 H, 0.288 H, which the torso's image height (shoulder midpoint to hip midpoint, [`torso_px`])
/// measures nearly independently of the body's yaw.
pub const UPPER_ARM_PER_TORSO: f64 = 0.186 / 0.288;
/// See [`UPPER_ARM_PER_TORSO`].
pub const FOREARM_PER_TORSO: f64 = 0.146 / 0.288;
/// Relative uncertainty of the anthropometric length: the spread of adult segment proportions
/// (coefficients of variation about 5%) and MediaPipe's placement of the shoulder and hip
/// landmarks against the anatomical points (a few percent of the torso each), together 10%, the
/// same as the world length's [`LENGTH_REL_SIGMA`], so the two are weighted equally.
pub const ANTHROPOMETRIC_REL_SIGMA: f64 = 0.1;

/// The anthropometric image length (pixels) of an upper arm (11-13, 12-14) or forearm (13-15,
/// 14-16) from the torso's image height; `None` for other limbs or without the torso.
pub fn anthropometric_length_px(pose: &PoseLandmarks, parent: usize, child: usize) -> Option<f64> {
    let r = match (parent, child) {
        (11, 13) | (12, 14) => UPPER_ARM_PER_TORSO,
        (13, 15) | (14, 16) => FOREARM_PER_TORSO,
        _ => return None,
    };
    torso_px(pose).map(|t| r * t)
}

/// Inverse-variance fusion of two length estimates with relative uncertainties `rel_a`, `rel_b`
/// (each estimate's standard deviation is its relative uncertainty times itself).
pub fn fuse_lengths(a: f64, rel_a: f64, b: f64, rel_b: f64) -> f64 {
    let (wa, wb) = (1.0 / (rel_a * a).powi(2), 1.0 / (rel_b * b).powi(2));
    let l = (wa * a + wb * b) / (wa + wb);
    if l.is_finite() {
        l
    } else {
        a
    }
}

/// When the partner limb's image length bounds a limb's length ([`LiftParams::partner_image_bound`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PartnerBound {
    /// Always (the first rounds'; the default's for shoulder pitch,
    /// [`super::Ingredients::pitch_partner_bound`]).
    Always,
    /// Only where the partner's shoulder is not nearer the camera than the limb's own (world
    /// landmarks' depth): under perspective the nearer side of a turned body appears larger, so
    /// its projection can exceed the farther side's length, while the farther side's projection
    /// is still a lower bound for the nearer side.
    FartherOnly,
    /// Never: the limb's own projection only (the default's for every angle but shoulder pitch).
    Never,
}

/// The same limb on the other side of the body (bilateral symmetry), for the length bound.
fn partner(i: usize) -> usize {
    match i {
        11..=22 => {
            if i % 2 == 1 {
                i + 1
            } else {
                i - 1
            }
        }
        _ => i,
    }
}

/// Limb length in metres: the two sides' world lengths averaged (bilateral symmetry), and at
/// least the longer of the two sides' image lengths (`px_per_m` converts): a limb is never
/// shorter than its own projection. MediaPipe's world arms are short relative to its image
/// arms, so the bound is what usually decides for limbs near the image plane.
fn limb_length_m(pose: &PoseLandmarks, parent: usize, child: usize, px_per_m: f64, params: &LiftParams) -> Option<f64> {
    let (bound, partner_image, anthropometric, calibration) =
        (params.length_bound, params.partner_image_bound, params.anthropometric_length, params.calibration.as_ref());
    let (w, h) = (pose.image_width as f64, pose.image_height as f64);
    let wl = &pose.world_landmarks_m;
    let lm = &pose.landmarks;
    let world = |a: usize, b: usize| {
        let (qa, qb) = (&wl[a], &wl[b]);
        (finite(qa) && finite(qb)).then(|| {
            (((qb.x - qa.x) as f64).powi(2) + ((qb.y - qa.y) as f64).powi(2) + ((qb.z - qa.z) as f64).powi(2)).sqrt()
        })
    };
    let image = |a: usize, b: usize| {
        let (la, lb) = (&lm[a], &lm[b]);
        (finite(la) && finite(lb)).then(|| (((lb.x - la.x) as f64) * w).hypot(((lb.y - la.y) as f64) * h) / px_per_m)
    };
    if let Some(c) = calibration {
        if let Some(l) = torso_px(pose).and_then(|t| c.length_px(parent, child, t)) {
            // A limb is never shorter than its own projection.
            return Some((l / px_per_m).max(image(parent, child).unwrap_or(0.0)));
        }
    }
    if !bound {
        return world(parent, child);
    }
    if parent == 11 && child == 12 {
        // The shoulder line has no partner.
        return Some(world(11, 12)?.max(image(11, 12).unwrap_or(0.0)));
    }
    let (pa, pc) = (partner(parent), partner(child));
    let sides: Vec<f64> = [world(parent, child), world(pa, pc)].into_iter().flatten().collect();
    if sides.is_empty() {
        return None;
    }
    let mean = sides.iter().sum::<f64>() / sides.len() as f64;
    let mean = match anthropometric.then(|| anthropometric_length_px(pose, parent, child)).flatten() {
        Some(a) => fuse_lengths(mean, LENGTH_REL_SIGMA, a / px_per_m, ANTHROPOMETRIC_REL_SIGMA),
        None => mean,
    };
    let shoulder = |i: usize| if i % 2 == 1 { 11 } else { 12 };
    let partner_farther = || {
        let (own, other) = (&wl[shoulder(parent)], &wl[shoulder(pa)]);
        finite(own) && finite(other) && other.z >= own.z
    };
    let partner = match partner_image {
        PartnerBound::Always => image(pa, pc),
        PartnerBound::FartherOnly if partner_farther() => image(pa, pc),
        _ => None,
    };
    Some([image(parent, child), partner].into_iter().flatten().fold(mean, f64::max))
}

/// Torso landmarks used to fit the pixels-per-metre scale: shoulders and hips.
const TORSO: [usize; 4] = [11, 12, 23, 24];

/// Which evidence gives the sign of a limb's depth difference.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DepthSign {
    /// MediaPipe's world landmarks (metric 3D model output).
    World,
    /// MediaPipe's image landmarks' z.
    Image,
}

/// Which evidence gives the magnitude of a limb's depth difference.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DepthMagnitude {
    /// sqrt(L^2 - d^2) from the limb length L and its image length d.
    Lengths,
    /// d times the world landmarks' slope out of the image plane (dz / |dxy| in metres): their
    /// directions without their lengths.
    WorldSlope,
    /// Both, weighted by their uncertainties ([`fused_depth`]).
    Fused,
    /// Both, by the same uncertainty model without its linearisation: the elevation maximising
    /// the joint likelihood of the image length (L cos(theta) against d, sigma
    /// [`LENGTH_REL_SIGMA`] L) and the world angle (sigma [`WORLD_SLOPE_SIGMA_RAD`])
    /// ([`fused_depth_exact`]).
    FusedExact,
}

/// [`fused_depth`] without linearising, and with the image length's own noise: the elevation
/// theta of largest likelihood given the image length d (d = l cos(theta) + e: the limb's length
/// l ~ N(L, ([`LENGTH_REL_SIGMA`] L)^2), e ~ N(0, sigma_d^2) from the two landmarks' 2D error,
/// so d ~ N(L cos(theta), (s L cos(theta))^2 + sigma_d^2)) and the world angle (theta_w ~
/// N(theta, [`WORLD_SLOPE_SIGMA_RAD`]^2)); the depth l_hat sin(theta) with l_hat the length's
/// posterior mean at that theta. Near the image plane sqrt(L^2 - d^2) has an unbounded slope in
/// L, so the linearised fusion all but ignores the length there and takes the world angle; the
/// exact likelihood keeps the length's bound (a limb as long in the image as its length cannot
/// point far out of the plane). `sigma_d` 0: the length's uncertainty alone.
pub fn fused_depth_exact(length: f64, d: f64, world_elevation_rad: f64, sigma_d: f64) -> f64 {
    if !(length > 0.0 && d >= 0.0 && world_elevation_rad.is_finite() && sigma_d >= 0.0) {
        return fused_depth(length, d, world_elevation_rad);
    }
    let tw = world_elevation_rad.abs().min(std::f64::consts::FRAC_PI_2);
    let sl = LENGTH_REL_SIGMA * length;
    // An exact image length, as the limit of a tiny error: keeps the limb pointing at the camera
    // (d = 0, every theta below 90 degrees equally unlikely) defined, and the truth the exact
    // minimum on noise-free input.
    let sigma_d = sigma_d.max(1e-6 * length);
    // Weighted squared residuals. Not the full negative log-likelihood: its ln(variance) term
    // would pull theta toward the camera axis, where the image length's variance is smallest,
    // and so bias even noise-free input; without it the truth is the exact minimum.
    let cost = |t: f64| {
        let c = t.cos();
        let var = (sl * c).powi(2) + sigma_d * sigma_d;
        let b = (t - tw) / WORLD_SLOPE_SIGMA_RAD;
        (d - length * c).powi(2) / var + b * b
    };
    // Grid, then golden-section refinement around the best point: the cost can have two minima
    // (one per evidence), each at least sigma_w (11 degrees) wide.
    let max = std::f64::consts::FRAC_PI_2;
    let steps = 30;
    let (mut best, mut best_c) = (0.0, f64::INFINITY);
    for k in 0..=steps {
        let t = max * k as f64 / steps as f64;
        let c = cost(t);
        if c < best_c {
            (best, best_c) = (t, c);
        }
    }
    let h = max / steps as f64;
    let (mut lo, mut hi) = ((best - h).max(0.0), (best + h).min(max));
    // Golden section, one cost per step: 40 steps shrink the 6-degree bracket to 4e-10 rad.
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut a, mut b) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut ca, mut cb) = (cost(a), cost(b));
    for _ in 0..40 {
        if ca < cb {
            (hi, b, cb) = (b, a, ca);
            a = hi - g * (hi - lo);
            ca = cost(a);
        } else {
            (lo, a, ca) = (a, b, cb);
            b = lo + g * (hi - lo);
            cb = cost(b);
        }
    }
    let t = 0.5 * (lo + hi);
    // The refinement never loses to the grid (an exact-length minimum at 90 degrees is narrower
    // than any refinement step).
    let t = if cost(t) <= best_c { t } else { best };
    let (sin, cos) = t.sin_cos();
    // Posterior mean of the length given d at this theta (prior N(L, sl^2), d = l cos + e).
    let l_hat =
        (length / (sl * sl) + d * cos / (sigma_d * sigma_d)) / (1.0 / (sl * sl) + cos * cos / (sigma_d * sigma_d));
    let m = l_hat * sin;
    if m.is_finite() {
        m
    } else {
        fused_depth(length, d, world_elevation_rad)
    }
}

/// Relative uncertainty of a limb length (adult proportions and MediaPipe's landmark placement).
pub const LENGTH_REL_SIGMA: f64 = 0.1;
/// Uncertainty of the world landmarks' slope angle out of the image plane (radians, ~11 degrees).
pub const WORLD_SLOPE_SIGMA_RAD: f64 = 0.2;

/// Inverse-variance fusion of the two depth magnitudes of a limb with image length `d`:
/// from its length (uncertain when the limb is near the image plane: dz = sqrt(L^2 - d^2) has
/// slope L / dz in L) and from the world landmarks' angle out of the image plane
/// `world_elevation_rad` in [0, pi/2] (uncertain when it points at the camera: dz = d tan(theta)
/// has slope d / cos^2(theta) in theta).
/// Standard deviations of the two depth estimates of [`fused_depth`]: (from the length, from the
/// world angle).
pub fn depth_sigmas(length: f64, d: f64, world_elevation_rad: f64) -> (f64, f64) {
    let m1 = depth_magnitude(length, d);
    let s1 = LENGTH_REL_SIGMA * length * length / m1.max(0.05 * length).max(1e-9);
    let cos = world_elevation_rad.abs().cos().max(1e-9);
    let s2 = WORLD_SLOPE_SIGMA_RAD * d.max(1e-9 * length) / (cos * cos);
    (s1, s2)
}

pub fn fused_depth(length: f64, d: f64, world_elevation_rad: f64) -> f64 {
    let m1 = depth_magnitude(length, d);
    let (sin, cos) = world_elevation_rad.abs().sin_cos();
    let cos = cos.max(1e-9);
    let m2 = d * sin / cos;
    let (s1, s2) = depth_sigmas(length, d, world_elevation_rad);
    let (w1, w2) = (1.0 / (s1 * s1).max(1e-30), 1.0 / (s2 * s2).max(1e-30));
    let m = (w1 * m1 + w2 * m2) / (w1 + w2);
    if m.is_finite() {
        m
    } else {
        m1
    }
}

/// Scale s minimising sum |(p_i - p_mean) - s (q_i - q_mean)|^2 over paired 2D points, i.e. the
/// least-squares similarity scale without rotation (both frames are camera aligned).
pub fn fit_scale(image_px: &[[f64; 2]], world_m: &[[f64; 2]]) -> Option<f64> {
    let n = image_px.len();
    if n < 2 || world_m.len() != n {
        return None;
    }
    let mean = |v: &[[f64; 2]]| {
        let s = v.iter().fold([0.0, 0.0], |a, p| [a[0] + p[0], a[1] + p[1]]);
        [s[0] / n as f64, s[1] / n as f64]
    };
    let (pm, qm) = (mean(image_px), mean(world_m));
    let (mut num, mut den) = (0.0, 0.0);
    for (p, q) in image_px.iter().zip(world_m) {
        let (dp, dq) = ([p[0] - pm[0], p[1] - pm[1]], [q[0] - qm[0], q[1] - qm[1]]);
        num += dp[0] * dq[0] + dp[1] * dq[1];
        den += dq[0] * dq[0] + dq[1] * dq[1];
    }
    let s = num / den;
    (s.is_finite() && s > 0.0).then_some(s)
}

fn finite(l: &Landmark) -> bool {
    l.is_finite()
}

/// |dz| of a limb of length `length` whose ends are `d` apart in the image (0 when the image
/// distance already exceeds the length: the limb lies in the image plane).
pub fn depth_magnitude(length: f64, d: f64) -> f64 {
    (length * length - d * d).max(0.0).sqrt()
}

fn sign(x: f64) -> f64 {
    if x < 0.0 {
        -1.0
    } else {
        1.0
    }
}

/// The pose with the arm chain's image z (units of image width, relative to the left shoulder)
/// replaced by lifted depth (`length_bound`: symmetric lengths at least the image lengths, see
/// `limb_length_m`; otherwise each limb's own world length). `None` when the world landmarks are missing or degenerate (the
/// caller then keeps MediaPipe's depth).
pub fn lift_pose(pose: &PoseLandmarks, params: &LiftParams) -> Option<PoseLandmarks> {
    lift_pose_with_sigma(pose, params).map(|(p, _)| p)
}

/// [`lift_pose`], and for each lifted child landmark the standard deviation (pixels) of its
/// depth difference to its parent, from the uncertainty model of [`fused_depth`] (NaN where not
/// lifted).
pub fn lift_pose_with_sigma(pose: &PoseLandmarks, params: &LiftParams) -> Option<(PoseLandmarks, [f64; 33])> {
    lift_chain(pose, params, &ARM_CHAIN)
}

/// The shoulder line and the two upper arms of [`lift_pose`] only (the same depths; the other
/// landmarks keep their z): all that shoulder pitch needs, at a quarter of the cost.
pub fn lift_upper_arms(pose: &PoseLandmarks, params: &LiftParams) -> Option<PoseLandmarks> {
    lift_chain(pose, params, &[ARM_CHAIN[0], ARM_CHAIN[1], ARM_CHAIN[6]]).map(|(p, _)| p)
}

/// [`lift_pose_with_sigma`] over the limbs `chain` (parents before children).
fn lift_chain(
    pose: &PoseLandmarks,
    params: &LiftParams,
    chain: &[(usize, usize)],
) -> Option<(PoseLandmarks, [f64; 33])> {
    let (sign_source, magnitude) = (params.sign, params.magnitude);
    let mut sigma_px = [f64::NAN; 33];
    let (w, h) = (pose.image_width as f64, pose.image_height as f64);
    if !(w > 0.0 && h > 0.0) {
        return None;
    }
    let px = |l: &Landmark| [l.x as f64 * w, l.y as f64 * h];
    let wv = |l: &Landmark| [l.x as f64, l.y as f64, l.z as f64];
    let lm = &pose.landmarks;
    let wl = &pose.world_landmarks_m;
    if !TORSO.iter().all(|&i| finite(&lm[i]) && finite(&wl[i])) {
        return None;
    }
    let image: Vec<[f64; 2]> = TORSO.iter().map(|&i| px(&lm[i])).collect();
    let world: Vec<[f64; 2]> = TORSO.iter().map(|&i| [wl[i].x as f64, wl[i].y as f64]).collect();
    let s = fit_scale(&image, &world)?;

    let mut out = *pose;
    let mut z_px = [f64::NAN; 33];
    z_px[11] = 0.0;
    // The image length's error: the difference of two landmarks' 2D errors.
    let sigma_d_px =
        if params.image_length_noise { std::f64::consts::SQRT_2 * super::landmark_sigma_2d_px(pose) } else { 0.0 };
    for &(parent, child) in chain {
        let (a, b) = (&lm[parent], &lm[child]);
        if !(finite(a) && finite(b) && finite(&wl[parent]) && finite(&wl[child]) && z_px[parent].is_finite()) {
            continue;
        }
        let (qa, qb) = (wv(&wl[parent]), wv(&wl[child]));
        let Some(length_m) = limb_length_m(pose, parent, child, s, params) else {
            continue;
        };
        let length_px = s * length_m;
        let (pa, pb) = (px(a), px(b));
        let d = (pb[0] - pa[0]).hypot(pb[1] - pa[1]);
        let dz_sign = match sign_source {
            DepthSign::World => sign(qb[2] - qa[2]),
            DepthSign::Image => sign((b.z - a.z) as f64),
        };
        // World angle out of the image plane.
        let elevation = (qb[2] - qa[2]).abs().atan2((qb[0] - qa[0]).hypot(qb[1] - qa[1]));
        let m = match magnitude {
            DepthMagnitude::Lengths => depth_magnitude(length_px, d),
            // Capped at 10 x d for a limb pointing straight at the camera.
            DepthMagnitude::WorldSlope => d * elevation.tan().min(10.0),
            DepthMagnitude::Fused => fused_depth(length_px, d, elevation),
            DepthMagnitude::FusedExact => fused_depth_exact(length_px, d, elevation, sigma_d_px),
        };
        let (s1, s2) = depth_sigmas(length_px, d, elevation);
        sigma_px[child] = match magnitude {
            DepthMagnitude::Lengths => s1,
            DepthMagnitude::WorldSlope => s2,
            DepthMagnitude::Fused | DepthMagnitude::FusedExact => {
                1.0 / (1.0 / (s1 * s1).max(1e-30) + 1.0 / (s2 * s2).max(1e-30)).sqrt()
            }
        };
        // The same noise bias as the elbow's: a magnitude estimated from noisy evidence is biased
        // away from zero (a limb in the image plane always gets some depth).
        let m = if params.depth_noise_debias { (m * m - sigma_px[child] * sigma_px[child]).max(0.0).sqrt() } else { m };
        z_px[child] = z_px[parent] + dz_sign * m;
    }
    for (i, z) in z_px.iter().enumerate() {
        if z.is_finite() {
            out.landmarks[i].z = (z / w) as f32;
        }
    }
    Some((out, sigma_px))
}

/// Perspective version of [`lift_pose`] for a camera of focal length `focal_px` (principal point
/// at the image centre), by iterated weak perspective: lift under scaled orthography, give each
/// arm point its depth Z_i = Z0 + z_i / s (Z0 = f / s, the torso's distance), move its image
/// position to where it would appear at Z0 (offset from the principal point times Z_i / Z0),
/// and lift again; three rounds converge for arms within a metre of the torso. Keeps the
/// scaled-orthographic lift's conditioning (an exact ray-sphere intersection does not: it is
/// tangent exactly where limbs lie in the image plane).
pub fn lift_pose_perspective(pose: &PoseLandmarks, params: &LiftParams, focal_px: f64) -> Option<PerspectiveLift> {
    let (w, h) = (pose.image_width as f64, pose.image_height as f64);
    if focal_px.is_nan() || focal_px <= 0.0 {
        return None;
    }
    let (cx, cy) = (w / 2.0, h / 2.0);
    let wl = &pose.world_landmarks_m;
    // The left shoulder's depth relative to the torso's mean (world landmarks).
    let torso_z = TORSO.iter().map(|&i| wl[i].z as f64).sum::<f64>() / TORSO.len() as f64;
    let shoulder_dz_m = wl[11].z as f64 - torso_z;
    let mut corrected = *pose;
    let mut lifted = lift_pose(pose, params)?;
    let mut depth_m = [f64::NAN; 33];
    let mut s = torso_scale(&corrected)?;
    for _ in 0..3 {
        s = torso_scale(&corrected)?;
        let z0 = focal_px / s;
        corrected = *pose;
        for (i, depth) in depth_m.iter_mut().enumerate().take(23).skip(11) {
            let z_i = z0 + shoulder_dz_m + lifted.landmarks[i].z as f64 * w / s;
            *depth = z_i;
            if !(z_i.is_finite() && z_i > 0.1 * z0) {
                continue;
            }
            let k = z_i / z0;
            let l = &mut corrected.landmarks[i];
            l.x = ((cx + (l.x as f64 * w - cx) * k) / w) as f32;
            l.y = ((cy + (l.y as f64 * h - cy) * k) / h) as f32;
        }
        lifted = lift_pose(&corrected, params)?;
    }
    Some(PerspectiveLift { pose: lifted, px_per_m: s, torso_depth_m: focal_px / s, depth_m })
}

/// What [`lift_pose_perspective`] found.
#[derive(Debug, Clone, Copy)]
pub struct PerspectiveLift {
    /// Arm points moved to their appearance at the torso's depth, with lifted z.
    pub pose: PoseLandmarks,
    pub px_per_m: f64,
    /// Z0 = f / s.
    pub torso_depth_m: f64,
    /// Camera depth of each arm landmark (11..=22; NaN elsewhere).
    pub depth_m: [f64; 33],
}

/// A hand's image landmarks moved to their appearance at the torso's depth Z0, like the arm's
/// in [`lift_pose_perspective`]: each landmark's depth is the wrist's (from the lifted arm) plus
/// the hand model's metric depth offset; z becomes that offset in the torso's pixels. A hand
/// beside the optical axis and farther than the wrist otherwise shows its knuckles shifted toward
/// the image centre by as much as the palm is wide, which tilts the palm normal.
pub fn hand_perspective(
    hand: &Hand,
    image_width: u32,
    image_height: u32,
    focal_px: f64,
    lift: &PerspectiveLift,
    wrist_depth_m: f64,
) -> Option<Hand> {
    let (w, h) = (image_width as f64, image_height as f64);
    if !(w > 0.0
        && h > 0.0
        && focal_px > 0.0
        && wrist_depth_m > 0.0
        && hand.landmarks.iter().chain(hand.world_landmarks_m.iter()).all(finite))
    {
        return None;
    }
    let (cx, cy) = (w / 2.0, h / 2.0);
    let z0 = lift.torso_depth_m;
    let wz0 = hand.world_landmarks_m[0].z as f64;
    let mut out = *hand;
    for i in 0..HAND_LANDMARK_COUNT {
        let dz = hand.world_landmarks_m[i].z as f64 - wz0;
        let k = (wrist_depth_m + dz) / z0;
        let l = &mut out.landmarks[i];
        l.x = ((cx + (hand.landmarks[i].x as f64 * w - cx) * k) / w) as f32;
        l.y = ((cy + (hand.landmarks[i].y as f64 * h - cy) * k) / h) as f32;
        l.z = (lift.px_per_m * dz / w) as f32;
    }
    Some(out)
}

/// Pixels per metre at the body: the torso's image landmarks fitted to its world landmarks.
pub fn torso_scale(pose: &PoseLandmarks) -> Option<f64> {
    let (w, h) = (pose.image_width as f64, pose.image_height as f64);
    let (lm, wl) = (&pose.landmarks, &pose.world_landmarks_m);
    if !(w > 0.0 && h > 0.0 && TORSO.iter().all(|&i| finite(&lm[i]) && finite(&wl[i]))) {
        return None;
    }
    let image: Vec<[f64; 2]> = TORSO.iter().map(|&i| [lm[i].x as f64 * w, lm[i].y as f64 * h]).collect();
    let world: Vec<[f64; 2]> = TORSO.iter().map(|&i| [wl[i].x as f64, wl[i].y as f64]).collect();
    fit_scale(&image, &world)
}

/// Pixels per metre at the hand: its 21 image landmarks fitted to its world landmarks (x, y).
/// MediaPipe's hand world landmarks are metric at the hand model's own scale, which is not the
/// body's (the pose model's world torso is short relative to its image torso).
pub fn hand_scale(hand: &Hand, image_width: u32, image_height: u32) -> Option<f64> {
    let (w, h) = (image_width as f64, image_height as f64);
    if !(w > 0.0 && h > 0.0 && hand.landmarks.iter().chain(hand.world_landmarks_m.iter()).all(finite)) {
        return None;
    }
    let image: Vec<[f64; 2]> = hand.landmarks.iter().map(|l| [l.x as f64 * w, l.y as f64 * h]).collect();
    let world: Vec<[f64; 2]> = hand.world_landmarks_m.iter().map(|l| [l.x as f64, l.y as f64]).collect();
    fit_scale(&image, &world)
}

/// The hand's depth lifted like the arm's ([`lift_pose`]): each landmark's depth difference to
/// the wrist from its 2D distance d (accurate) and its 3D distance L from the hand model's world
/// landmarks (a stable hand shape) in the hand's own pixels per metre ([`hand_scale`]), fused
/// with d times the tangent of the world landmarks' angle out of the image plane
/// ([`fused_depth`]); the sign from the world landmarks. A palm seen edge-on, whose knuckle line
/// points into the image, then gets the depth its width requires rather than the hand model's
/// (often shallower) depth. 2D unchanged; z relative to the wrist in image widths.
pub fn hand_depth_lifted(hand: &Hand, image_width: u32, image_height: u32, px_per_m: f64) -> Option<Hand> {
    lift_hand_depth(hand, image_width, image_height, px_per_m, fused_depth)
}

/// Each hand landmark's depth difference to the wrist from its 2D distance d, its 3D distance L
/// at `px_per_m` and the world angle out of the image plane, by `fuse(L, d, elevation)`; the sign
/// from the world landmarks; z in image widths.
fn lift_hand_depth(
    hand: &Hand,
    image_width: u32,
    image_height: u32,
    px_per_m: f64,
    fuse: impl Fn(f64, f64, f64) -> f64,
) -> Option<Hand> {
    let (w, h) = (image_width as f64, image_height as f64);
    let mut out = hand_depth_from_world(hand, image_width, px_per_m)?;
    if h.is_nan() || h <= 0.0 {
        return None;
    }
    let (l0, q0) = (&hand.landmarks[0], &hand.world_landmarks_m[0]);
    for i in 1..HAND_LANDMARK_COUNT {
        let (l, q) = (&hand.landmarks[i], &hand.world_landmarks_m[i]);
        let d = ((l.x - l0.x) as f64 * w).hypot((l.y - l0.y) as f64 * h);
        let (dx, dy, dz) = ((q.x - q0.x) as f64, (q.y - q0.y) as f64, (q.z - q0.z) as f64);
        let length = px_per_m * (dx * dx + dy * dy + dz * dz).sqrt();
        let elevation = dz.abs().atan2(dx.hypot(dy));
        let m = fuse(length, d, elevation);
        if m.is_finite() {
            out.landmarks[i].z = (sign(dz) * m / w) as f32;
        }
    }
    Some(out)
}

/// Which scale turns the hand model's metric 3D lengths into pixels for [`hand_depth_lifted_exact`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HandLiftScale {
    /// The body's pixels per metre ([`torso_scale`]): independent of the hand's orientation.
    Body,
    /// The hand's own ([`hand_scale`]): its image x/y fitted to its world x/y, which shrinks with
    /// the world's own foreshortening of the palm.
    Hand,
    /// The anthropometric hand length for the torso's image height over the hand model's own
    /// (flexion-invariant) hand length ([`anthropometric_hand_scale`]).
    Anthropometric,
}

/// Hand length (wrist axis to the tip of the middle finger) per torso height, Winter (2009)
/// Fig. 4.1: hand 0.108 H, torso 0.288 H (see [`UPPER_ARM_PER_TORSO`]).
pub const HAND_PER_TORSO: f64 = 0.108 / 0.288;

/// Pixels per metre at the hand from anatomy: the anthropometric hand length for the torso's
/// image height (`torso_px`, [`HAND_PER_TORSO`]) over the hand model's own hand length, the sum
/// of its middle finger chain's bone lengths in its world landmarks (wrist, middle MCP, PIP, DIP,
/// tip: 0-9-10-11-12), which flexing the fingers does not change. Independent of the hand's and
/// the body's orientation, and of the pose model's world scale.
pub fn anthropometric_hand_scale(hand: &Hand, torso_px: f64) -> Option<f64> {
    let q = &hand.world_landmarks_m;
    if !(torso_px > 0.0 && [0, 9, 10, 11, 12].iter().all(|&i| finite(&q[i]))) {
        return None;
    }
    let bone = |a: usize, b: usize| {
        (((q[b].x - q[a].x) as f64).powi(2) + ((q[b].y - q[a].y) as f64).powi(2) + ((q[b].z - q[a].z) as f64).powi(2))
            .sqrt()
    };
    let chain_m = bone(0, 9) + bone(9, 10) + bone(10, 11) + bone(11, 12);
    let s = HAND_PER_TORSO * torso_px / chain_m;
    (s.is_finite() && s > 0.0).then_some(s)
}

/// The hand's depth lifted like the arm's with the exact fusion ([`fused_depth_exact`]): each
/// landmark's depth difference to the wrist from its 2D distance d and its 3D distance L in the
/// hand model's world landmarks (metric; the palm's wrist-to-knuckle distances are rigid
/// metacarpals) at `px_per_m`, fused with the world landmarks' angle out of the image plane by the
/// same uncertainties as the arm's (length [`LENGTH_REL_SIGMA`], angle [`WORLD_SLOPE_SIGMA_RAD`]);
/// the sign from the world landmarks. The exact fusion keeps the length's bound near the image
/// plane, where the linearised one of [`hand_depth_lifted`] takes the (shallow) world angle.
/// 2D unchanged; z relative to the wrist in image widths.
pub fn hand_depth_lifted_exact(hand: &Hand, image_width: u32, image_height: u32, px_per_m: f64) -> Option<Hand> {
    lift_hand_depth(hand, image_width, image_height, px_per_m, |length, d, elevation| {
        fused_depth_exact(length, d, elevation, 0.0)
    })
}

/// The hand with its image z (relative to the wrist, units of image width) replaced by the
/// hand model's own metric 3D (world landmarks) times `px_per_m`. The scale is the body's
/// ([`torso_scale`]), not one fitted to the hand: a hand's image and world landmarks often
/// disagree in 2D shape (a palm seen edge-on in one, face-on in the other), which makes a
/// per-hand fit unreliable, while the hand is at about the body's distance. The 2D positions
/// stay the image's.
pub fn hand_depth_from_world(hand: &Hand, image_width: u32, px_per_m: f64) -> Option<Hand> {
    let w = image_width as f64;
    if !(w > 0.0 && px_per_m > 0.0 && hand.landmarks.iter().chain(hand.world_landmarks_m.iter()).all(finite)) {
        return None;
    }
    // A source without hand world landmarks leaves them all zero: keep the image depth then.
    let w0 = &hand.world_landmarks_m[0];
    let spread = hand
        .world_landmarks_m
        .iter()
        .map(|l| (l.x - w0.x).abs().max((l.y - w0.y).abs()).max((l.z - w0.z).abs()))
        .fold(0.0f32, f32::max);
    if spread < 1e-6 {
        return None;
    }
    let mut out = *hand;
    let z0 = hand.world_landmarks_m[0].z as f64;
    for i in 0..HAND_LANDMARK_COUNT {
        out.landmarks[i].z = (px_per_m * (hand.world_landmarks_m[i].z as f64 - z0) / w) as f32;
    }
    Some(out)
}

/// Which tips tell the palm's side for [`palmar_offset`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PalmarCue {
    /// The thumb tip and the four fingertips, equally: a relaxed hand curls them palmar.
    AllTips,
    /// The thumb tip only (it rests in front of the palm).
    Thumb,
    /// Two independent anatomical cues that must agree: the four fingertips (fingers flex
    /// palmar; their MCP joints hyperextend little) and the thumb tip (the thumb opposes
    /// palmar). An open hand can hold either in the palm's plane or slightly dorsal of it, but
    /// rarely both, so a hand is called mirrored only where both say dorsal: the offset is the
    /// weaker of the two when their signs agree, 0 (abstain) when they disagree.
    FingersAndThumb,
}

/// How far the tips lie on the side of the normal n = (index MCP - wrist) x (pinky MCP - wrist)
/// of the palm, in units of the palm's length (wrist to middle MCP), for points in image axes
/// (x right, y down, z away from the camera). A right hand's palmar side is +n (seen palm-on,
/// its thumb is on the image's right: n points at the camera), a left hand's -n: a hand whose
/// 3D is mirrored in depth (the monocular ambiguity of a palm seen edge-on) has the other sign.
pub fn palmar_offset(points: &[[f64; 3]; HAND_LANDMARK_COUNT], cue: PalmarCue) -> Option<f64> {
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let w = points[0];
    let (i, p) = (sub(points[5], w), sub(points[17], w));
    let n = [i[1] * p[2] - i[2] * p[1], i[2] * p[0] - i[0] * p[2], i[0] * p[1] - i[1] * p[0]];
    let (n_len, palm_len) = (dot(n, n).sqrt(), dot(sub(points[9], w), sub(points[9], w)).sqrt());
    if !(n_len > 0.0 && palm_len > 0.0) {
        return None;
    }
    let offset = |tips: &[usize]| {
        tips.iter().map(|&t| dot(sub(points[t], w), n)).sum::<f64>() / (tips.len() as f64 * n_len * palm_len)
    };
    let s = match cue {
        PalmarCue::AllTips => offset(&[4, 8, 12, 16, 20]),
        PalmarCue::Thumb => offset(&[4]),
        PalmarCue::FingersAndThumb => {
            let (fingers, thumb) = (offset(&[8, 12, 16, 20]), offset(&[4]));
            if fingers * thumb > 0.0 {
                fingers.signum() * fingers.abs().min(thumb.abs())
            } else {
                0.0
            }
        }
    };
    s.is_finite().then_some(s)
}

/// Smallest |palmar offset| that tells a side: tips within 5% of the palm's length of its plane
/// (a flat hand) say nothing, and the hand is left as the model gave it.
pub const PALMAR_OFFSET_MIN: f64 = 0.05;

/// The hand with its 3D mirrored in depth about the wrist (world and image z), 2D unchanged.
pub fn mirror_hand_depth(hand: &Hand) -> Hand {
    let mut out = *hand;
    let (z0, wz0) = (hand.landmarks[0].z, hand.world_landmarks_m[0].z);
    for i in 0..HAND_LANDMARK_COUNT {
        out.landmarks[i].z = 2.0 * z0 - hand.landmarks[i].z;
        out.world_landmarks_m[i].z = 2.0 * wz0 - hand.world_landmarks_m[i].z;
    }
    out
}

/// A hand's palmar offset from its world landmarks (metric 3D), or from its image landmarks
/// (pixels) when the source has no world landmarks.
pub fn hand_palmar_offset(hand: &Hand, image_width: u32, image_height: u32, cue: PalmarCue) -> Option<f64> {
    let (w, h) = (image_width as f64, image_height as f64);
    let w0 = &hand.world_landmarks_m[0];
    let has_world =
        hand.world_landmarks_m.iter().any(|l| (l.x - w0.x).abs() + (l.y - w0.y).abs() + (l.z - w0.z).abs() > 1e-6);
    let pts: [[f64; 3]; HAND_LANDMARK_COUNT] = std::array::from_fn(|i| {
        if has_world {
            let q = &hand.world_landmarks_m[i];
            [q.x as f64, q.y as f64, q.z as f64]
        } else {
            let l = &hand.landmarks[i];
            [l.x as f64 * w, l.y as f64 * h, l.z as f64 * w]
        }
    });
    palmar_offset(&pts, cue)
}

/// The hand's landmarks from the hand model's own metric 3D alone (world landmarks: camera-
/// aligned axes, x right, y down), scaled by the body's `px_per_m` and placed at the image's
/// wrist; z relative to the wrist as in [`hand_depth_from_world`]. The palm's orientation is
/// then the hand model's, not a mix of its image x/y with its world z.
pub fn hand_shape_from_world(hand: &Hand, image_width: u32, image_height: u32, px_per_m: f64) -> Option<Hand> {
    let (w, h) = (image_width as f64, image_height as f64);
    let mut out = hand_depth_from_world(hand, image_width, px_per_m)?;
    if h.is_nan() || h <= 0.0 {
        return None;
    }
    let (w0, l0) = (&hand.world_landmarks_m[0], &hand.landmarks[0]);
    for i in 0..HAND_LANDMARK_COUNT {
        let q = &hand.world_landmarks_m[i];
        out.landmarks[i].x = (l0.x as f64 + px_per_m * (q.x - w0.x) as f64 / w) as f32;
        out.landmarks[i].y = (l0.y as f64 + px_per_m * (q.y - w0.y) as f64 / h) as f32;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_fit_and_depth_by_hand() {
        let image = [[100.0, 100.0], [300.0, 100.0], [100.0, 500.0]];
        let world = [[0.0, 0.0], [0.5, 0.0], [0.0, 1.0]];
        assert!((fit_scale(&image, &world).unwrap() - 400.0).abs() < 1e-9);
        assert_eq!(fit_scale(&image[..1], &world[..1]), None);
        assert_eq!(fit_scale(&image, &[[0.0, 0.0]; 3]), None);
        assert!((depth_magnitude(5.0, 3.0) - 4.0).abs() < 1e-12);
        assert_eq!(depth_magnitude(5.0, 6.0), 0.0);
    }

    #[test]
    fn hand_shape_from_world_keeps_the_image_wrist_and_takes_the_world_shape() {
        let mut hand = Hand { present: 1, ..Default::default() };
        for i in 0..HAND_LANDMARK_COUNT {
            let k = i as f32;
            // Image: a tiny 2D shape; world: 1 cm steps along x, 0.5 cm along y, 0.2 cm in depth.
            hand.landmarks[i] = Landmark { x: 0.5 + 0.001 * k, y: 0.25, z: 0.0, visibility: 1.0, presence: 1.0 };
            hand.world_landmarks_m[i] =
                Landmark { x: 0.01 * k, y: 0.005 * k, z: 0.002 * k, visibility: 1.0, presence: 1.0 };
        }
        let (w, h, px_per_m) = (1000u32, 500u32, 2000.0);
        let out = hand_shape_from_world(&hand, w, h, px_per_m).unwrap();
        assert_eq!((out.landmarks[0].x, out.landmarks[0].y), (0.5, 0.25));
        let px = |l: &Landmark| [l.x as f64 * w as f64, l.y as f64 * h as f64, l.z as f64 * w as f64];
        let (a, b) = (px(&out.landmarks[0]), px(&out.landmarks[5]));
        let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let want = [0.05 * px_per_m, 0.025 * px_per_m, 0.01 * px_per_m];
        for k in 0..3 {
            assert!((d[k] - want[k]).abs() < 1e-2, "{d:?} vs {want:?}");
        }
        // Without world landmarks there is no shape to take.
        let flat = Hand { world_landmarks_m: [Landmark::default(); HAND_LANDMARK_COUNT], ..hand };
        assert!(hand_shape_from_world(&flat, w, h, px_per_m).is_none());
    }
}
