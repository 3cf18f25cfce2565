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
/// straight out sideways in the image plane (a T-pose), as a ratio to their torso's image height
/// (shoulder midpoint to hip midpoint): the torso's image height barely changes with body yaw,
/// so the ratio carries over to every view and distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyCalibration {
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
pub(crate) fn torso_px(pose: &PoseLandmarks) -> Option<f64> {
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
    /// From a T-pose ([`BodyCalibration::is_t_pose`]): the shoulder landmarks' offset from the
    /// straight arms' lines; `None` for incomplete or zero-length arms and shoulder line, or an
    /// offset beyond [`MAX_SHOULDER_DROP_PER_TORSO`].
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
        // The arms and the shoulder line must have a length in the image.
        let ratios =
            [(d(11, 13)? + d(12, 14)?) / 2.0 / torso, (d(13, 15)? + d(14, 16)?) / 2.0 / torso, d(11, 12)? / torso];
        (ratios.iter().all(|r| r.is_finite() && *r > 0.0) && drop.abs() <= MAX_SHOULDER_DROP_PER_TORSO)
            .then_some(Self { shoulder_drop_per_torso: drop })
    }

    /// Whether the frame shows a T-pose facing the camera, the frame [`BodyCalibration::from_t_pose`]
    /// needs: both arms straight (`T_POSE_MIN_ELBOW_DEG`) and out sideways, away from the body and
    /// perpendicular to the torso (`T_POSE_MAX_TILT_DEG`), in the image; the world landmarks'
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
            Self { shoulder_drop_per_torso: m(|c| c.shoulder_drop_per_torso) }
        })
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

/// Which limb lengths [`lift_pose`] lifts with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum LimbLengths {
    /// Each limb's own world length (every angle but shoulder pitch).
    OwnWorld,
    /// The two sides' world lengths averaged (bilateral symmetry) and never shorter than the
    /// limb's own or its partner's image length (shoulder pitch, [`super::Ingredients::pitch_bilateral_lift`]):
    /// MediaPipe's world upper arms are short relative to its image arms, too shallow for pitch,
    /// which depends on the upper arm's depth magnitude alone.
    Bilateral,
    /// Test double for a perfect length prior: the arm's limbs as these ratios to the torso's
    /// image height (the forward model's), depth magnitudes sqrt(L^2 - d^2) from the lengths alone.
    #[cfg(test)]
    Known(KnownLengths),
}

/// How far the lift trusts its two pieces of evidence on a limb's depth: its length and the world
/// landmarks' angle out of the image plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evidence {
    /// Relative uncertainty of a limb length (adult proportions and MediaPipe's landmark placement).
    pub length_rel_sigma: f64,
    /// Uncertainty of the world landmarks' angle out of the image plane (radians).
    pub world_angle_sigma_rad: f64,
}

impl Default for Evidence {
    fn default() -> Self {
        Self { length_rel_sigma: 0.1, world_angle_sigma_rad: 0.2 }
    }
}

/// What a lift lifts with: the limb lengths and the evidence's uncertainties.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Lift {
    pub lengths: LimbLengths,
    pub evidence: Evidence,
    /// The shoulder line's depth difference (the torso's yaw) straight from the world landmarks,
    /// at the body's scale, instead of lifted from its length
    /// ([`super::Ingredients::world_torso_yaw`]).
    pub world_shoulder_line: bool,
}

/// Known limb lengths per torso image height ([`LimbLengths::Known`]).
#[cfg(test)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct KnownLengths {
    pub upper_arm_per_torso: f64,
    pub forearm_per_torso: f64,
    pub shoulder_width_per_torso: f64,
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

/// Limb length in metres under `lengths` (`px_per_m` converts image lengths).
fn limb_length_m(
    pose: &PoseLandmarks,
    parent: usize,
    child: usize,
    px_per_m: f64,
    lengths: LimbLengths,
) -> Option<f64> {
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
    match lengths {
        LimbLengths::OwnWorld => world(parent, child),
        #[cfg(test)]
        LimbLengths::Known(k) => {
            let r = match (parent, child) {
                (11, 12) => Some(k.shoulder_width_per_torso),
                (11, 13) | (12, 14) => Some(k.upper_arm_per_torso),
                (13, 15) | (14, 16) => Some(k.forearm_per_torso),
                _ => None,
            };
            match r.zip(torso_px(pose)) {
                // A limb is never shorter than its own projection.
                Some((r, t)) => Some((r * t / px_per_m).max(image(parent, child).unwrap_or(0.0))),
                None => world(parent, child),
            }
        }
        LimbLengths::Bilateral => {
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
            Some([image(parent, child), image(pa, pc)].into_iter().flatten().fold(mean, f64::max))
        }
    }
}

/// Torso landmarks used to fit the pixels-per-metre scale: shoulders and hips.
const TORSO: [usize; 4] = [11, 12, 23, 24];

/// A limb's depth magnitude from its length L and image length d, both pixels, and the world
/// landmarks' angle out of the image plane: the elevation theta of largest likelihood given the
/// image length (d = l cos(theta), the limb's length l ~ N(L, (s_L L)^2)) and the world angle
/// (theta_w ~ N(theta, s_w^2)), s_L and s_w the [`Evidence`]'s; the depth is l_hat sin(theta)
/// with l_hat the length's posterior mean at that theta. The length bounds how far a limb can
/// leave the image plane (a limb as long in the image as its length cannot point far out of it),
/// which a linearised fusion of sqrt(L^2 - d^2) with d tan(theta_w) loses near the plane, where
/// sqrt(L^2 - d^2) has an unbounded slope in L. A limb without length has no depth.
pub(crate) fn fused_depth(length: f64, d: f64, world_elevation_rad: f64, evidence: Evidence) -> f64 {
    if !(length > 0.0 && d >= 0.0 && world_elevation_rad.is_finite()) {
        return depth_magnitude(length, d);
    }
    let tw = world_elevation_rad.abs().min(std::f64::consts::FRAC_PI_2);
    let sl = evidence.length_rel_sigma * length;
    // An exact image length, as the limit of a tiny error: keeps the limb pointing at the camera
    // (d = 0, every theta below 90 degrees equally unlikely) defined, and the truth the exact
    // minimum on noise-free input.
    let sigma_d = 1e-6 * length;
    // Weighted squared residuals. Not the full negative log-likelihood: its ln(variance) term
    // would pull theta toward the camera axis, where the image length's variance is smallest,
    // and so bias even noise-free input; without it the truth is the exact minimum.
    let cost = |t: f64| {
        let c = t.cos();
        let var = (sl * c).powi(2) + sigma_d * sigma_d;
        let b = (t - tw) / evidence.world_angle_sigma_rad;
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
        depth_magnitude(length, d)
    }
}

/// Standard deviations (pixels) of a limb's two depth estimates: from its length (uncertain when
/// the limb is near the image plane: dz = sqrt(L^2 - d^2) has slope L / dz in L) and from the
/// world landmarks' angle out of the image plane (uncertain when it points at the camera:
/// dz = d tan(theta) has slope d / cos^2(theta) in theta).
fn depth_sigmas(length: f64, d: f64, world_elevation_rad: f64, evidence: Evidence) -> (f64, f64) {
    let m1 = depth_magnitude(length, d);
    let s1 = evidence.length_rel_sigma * length * length / m1.max(0.05 * length).max(1e-9);
    let cos = world_elevation_rad.abs().cos().max(1e-9);
    let s2 = evidence.world_angle_sigma_rad * d.max(1e-9 * length) / (cos * cos);
    (s1, s2)
}

/// Scale s minimising sum |(p_i - p_mean) - s (q_i - q_mean)|^2 over paired 2D points, i.e. the
/// least-squares similarity scale without rotation (both frames are camera aligned).
fn fit_scale(image_px: &[[f64; 2]], world_m: &[[f64; 2]]) -> Option<f64> {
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
pub(crate) fn depth_magnitude(length: f64, d: f64) -> f64 {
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
/// replaced by lifted depth ([`fused_depth`] with `lengths`, the sign from the world landmarks).
/// `None` when the world landmarks are missing or degenerate (the caller then keeps MediaPipe's
/// depth).
pub(crate) fn lift_pose(pose: &PoseLandmarks, lift: Lift) -> Option<PoseLandmarks> {
    lift_pose_with_sigma(pose, lift).map(|(p, _)| p)
}

/// [`lift_pose`], and for each lifted child landmark the standard deviation (pixels) of its
/// depth difference to its parent: the two estimates' of [`depth_sigmas`] combined (NaN where not
/// lifted).
pub(crate) fn lift_pose_with_sigma(pose: &PoseLandmarks, lift: Lift) -> Option<(PoseLandmarks, [f64; 33])> {
    lift_chain(pose, lift, &ARM_CHAIN)
}

/// The shoulder line and the two upper arms of [`lift_pose`] only (the same depths; the other
/// landmarks keep their z): all that shoulder pitch needs, at a quarter of the cost.
pub(crate) fn lift_upper_arms(pose: &PoseLandmarks, lift: Lift) -> Option<PoseLandmarks> {
    lift_chain(pose, lift, &[ARM_CHAIN[0], ARM_CHAIN[1], ARM_CHAIN[6]]).map(|(p, _)| p)
}

/// [`lift_pose_with_sigma`] over the limbs `chain` (parents before children).
fn lift_chain(pose: &PoseLandmarks, lift: Lift, chain: &[(usize, usize)]) -> Option<(PoseLandmarks, [f64; 33])> {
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
    for &(parent, child) in chain {
        let (a, b) = (&lm[parent], &lm[child]);
        if !(finite(a) && finite(b) && finite(&wl[parent]) && finite(&wl[child]) && z_px[parent].is_finite()) {
            continue;
        }
        let (qa, qb) = (wv(&wl[parent]), wv(&wl[child]));
        let Some(length_m) = limb_length_m(pose, parent, child, s, lift.lengths) else {
            continue;
        };
        let length_px = s * length_m;
        let (pa, pb) = (px(a), px(b));
        let d = (pb[0] - pa[0]).hypot(pb[1] - pa[1]);
        let dz_sign = sign(qb[2] - qa[2]);
        // World angle out of the image plane.
        let elevation = (qb[2] - qa[2]).abs().atan2((qb[0] - qa[0]).hypot(qb[1] - qa[1]));
        let (s1, s2) = depth_sigmas(length_px, d, elevation, lift.evidence);
        let m = match lift.lengths {
            #[cfg(test)]
            LimbLengths::Known(_) => {
                sigma_px[child] = s1;
                depth_magnitude(length_px, d)
            }
            _ => {
                sigma_px[child] = 1.0 / (1.0 / (s1 * s1).max(1e-30) + 1.0 / (s2 * s2).max(1e-30)).sqrt();
                fused_depth(length_px, d, elevation, lift.evidence)
            }
        };
        // The world landmarks' own torso yaw: their arms' depths are drawn in that frame.
        let m = if lift.world_shoulder_line && (parent, child) == (11, 12) { (qb[2] - qa[2]).abs() * s } else { m };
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
/// tangent exactly where limbs lie in the image plane). Returns the arm points moved to their
/// appearance at the torso's depth, with lifted z.
pub(crate) fn lift_pose_perspective(pose: &PoseLandmarks, lift: Lift, focal_px: f64) -> Option<PoseLandmarks> {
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
    let mut lifted = lift_pose(pose, lift)?;
    for _ in 0..3 {
        let s = torso_scale(&corrected)?;
        let z0 = focal_px / s;
        corrected = *pose;
        for i in 11..23 {
            let z_i = z0 + shoulder_dz_m + lifted.landmarks[i].z as f64 * w / s;
            if !(z_i.is_finite() && z_i > 0.1 * z0) {
                continue;
            }
            let k = z_i / z0;
            let l = &mut corrected.landmarks[i];
            l.x = ((cx + (l.x as f64 * w - cx) * k) / w) as f32;
            l.y = ((cy + (l.y as f64 * h - cy) * k) / h) as f32;
        }
        lifted = lift_pose(&corrected, lift)?;
    }
    Some(lifted)
}

/// Pixels per metre at the body: the torso's image landmarks fitted to its world landmarks.
pub(crate) fn torso_scale(pose: &PoseLandmarks) -> Option<f64> {
    let (w, h) = (pose.image_width as f64, pose.image_height as f64);
    let (lm, wl) = (&pose.landmarks, &pose.world_landmarks_m);
    if !(w > 0.0 && h > 0.0 && TORSO.iter().all(|&i| finite(&lm[i]) && finite(&wl[i]))) {
        return None;
    }
    let image: Vec<[f64; 2]> = TORSO.iter().map(|&i| [lm[i].x as f64 * w, lm[i].y as f64 * h]).collect();
    let world: Vec<[f64; 2]> = TORSO.iter().map(|&i| [wl[i].x as f64, wl[i].y as f64]).collect();
    fit_scale(&image, &world)
}

/// The hand with its image z (relative to the wrist, units of image width) replaced by the
/// hand model's own metric 3D (world landmarks) times `px_per_m`. The scale is the body's
/// ([`torso_scale`]), not one fitted to the hand: a hand's image and world landmarks often
/// disagree in 2D shape (a palm seen edge-on in one, face-on in the other), which makes a
/// per-hand fit unreliable, while the hand is at about the body's distance. The 2D positions
/// stay the image's.
pub(crate) fn hand_depth_from_world(hand: &Hand, image_width: u32, px_per_m: f64) -> Option<Hand> {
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

/// How far the tips lie on the palmar side of the palm, in units of the palm's length (wrist to
/// middle MCP), for points in image axes (x right, y down, z away from the camera), by two
/// independent anatomical cues that must agree: the four fingertips (fingers flex palmar; their
/// MCP joints hyperextend little) and the thumb tip (the thumb opposes palmar). An open hand can
/// hold either in the palm's plane or slightly dorsal of it, but rarely both, so the offset is the
/// weaker of the two when their signs agree and 0 (abstain) when they disagree. The side is that
/// of the normal n = (index MCP - wrist) x (pinky MCP - wrist): a right hand's palmar side is +n
/// (seen palm-on, its thumb is on the image's right: n points at the camera), a left hand's -n; a
/// hand whose 3D is mirrored in depth (the monocular ambiguity of a palm seen edge-on) has the
/// other sign.
pub(crate) fn palmar_offset(points: &[[f64; 3]; HAND_LANDMARK_COUNT]) -> Option<f64> {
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
    let (fingers, thumb) = (offset(&[8, 12, 16, 20]), offset(&[4]));
    let s = if fingers * thumb > 0.0 { fingers.signum() * fingers.abs().min(thumb.abs()) } else { 0.0 };
    s.is_finite().then_some(s)
}

/// Smallest |palmar offset| that tells a side: tips within 5% of the palm's length of its plane
/// (a flat hand) say nothing, and the hand is left as the model gave it.
pub(crate) const PALMAR_OFFSET_MIN: f64 = 0.05;

/// The hand with its 3D mirrored in depth about the wrist (world and image z), 2D unchanged.
pub(crate) fn mirror_hand_depth(hand: &Hand) -> Hand {
    let mut out = *hand;
    let (z0, wz0) = (hand.landmarks[0].z, hand.world_landmarks_m[0].z);
    for i in 0..HAND_LANDMARK_COUNT {
        out.landmarks[i].z = 2.0 * z0 - hand.landmarks[i].z;
        out.world_landmarks_m[i].z = 2.0 * wz0 - hand.world_landmarks_m[i].z;
    }
    out
}

/// A hand's palmar offset ([`palmar_offset`]) from its world landmarks (metric 3D), or from its
/// image landmarks (pixels) when the source has no world landmarks.
pub(crate) fn hand_palmar_offset(hand: &Hand, image_width: u32, image_height: u32) -> Option<f64> {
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
    palmar_offset(&pts)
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
}
