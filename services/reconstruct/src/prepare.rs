//! Landmark preparation shared by every method: pick image or world landmarks, undo a mirrored
//! view, match hands to arms and substitute their wrist/knuckle points, compensate torso yaw,
//! and hand out each arm's points in the left-arm frame (right arm mirrored in x).

use mimic_common::samples::{
    Hand, HandLandmarks, Handedness, Landmark, PoseLandmarks, MAX_HANDS, POSE_MIRROR_PAIRS as MIRROR_PAIRS,
};
use mimic_common::{AngleSource, Arm};

use crate::geom::{is_finite, Vec3, MIN_LENGTH_FRACTION};
use crate::{HandMatching, LandmarkSource, ReconstructOptions};

/// MediaPipe Pose indices of one arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ArmIndices {
    pub shoulder: usize,
    pub elbow: usize,
    pub wrist: usize,
    pub pinky: usize,
    pub index: usize,
    pub other_shoulder: usize,
}

impl ArmIndices {
    pub const fn of(arm: Arm) -> Self {
        match arm {
            Arm::Left => Self { shoulder: 11, elbow: 13, wrist: 15, pinky: 17, index: 19, other_shoulder: 12 },
            Arm::Right => Self { shoulder: 12, elbow: 14, wrist: 16, pinky: 18, index: 20, other_shoulder: 11 },
        }
    }
}

/// MediaPipe Hands indices substituted for the pose's wrist, pinky and index knuckles.
pub const HAND_WRIST: usize = 0;
pub const HAND_INDEX_MCP: usize = 5;
pub const HAND_PINKY_MCP: usize = 17;

/// One arm's points after preparation, in the arm's canonical frame: torso-yaw compensated
/// (shoulder line without depth), y down, z away from the camera, and for the right arm x
/// negated, so the paper's left-arm formulas apply to both arms unchanged. Missing or non-finite
/// inputs stay NaN; the angle functions turn them into invalid angles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmPoints {
    pub shoulder: Vec3,
    pub elbow: Vec3,
    pub wrist: Vec3,
    pub pinky: Vec3,
    pub index: Vec3,
    pub other_shoulder: Vec3,
    /// Where wrist/pinky/index came from.
    pub source: AngleSource,
    /// Vectors shorter than this count as zero length ([`MIN_LENGTH_FRACTION`] of the shoulder width).
    pub min_length: f64,
}

impl ArmPoints {
    /// V_LA: shoulder -> elbow.
    pub fn upper_arm(&self) -> Vec3 {
        self.elbow - self.shoulder
    }
    /// V_LF: elbow -> wrist.
    pub fn forearm(&self) -> Vec3 {
        self.wrist - self.elbow
    }
    /// V_LRS: this shoulder -> the other shoulder.
    pub fn shoulder_line(&self) -> Vec3 {
        self.other_shoulder - self.shoulder
    }
    /// V_LPN = (P17 - P15) x (P19 - P15).
    pub fn palm_normal(&self) -> Vec3 {
        (self.pinky - self.wrist).cross(&(self.index - self.wrist))
    }
}

/// Both arms of one frame, prepared.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreparedBody {
    /// Indexed by [`Arm::index`].
    pub arms: [ArmPoints; 2],
    /// Rotation about the vertical axis that was applied (see [`crate::geom::rotate_about_vertical`]).
    pub yaw_compensation_rad: f64,
    /// Which hand slot of the input was substituted into each arm.
    pub hand_slots: [Option<usize>; 2],
}

impl PreparedBody {
    pub fn arm(&self, arm: Arm) -> &ArmPoints {
        &self.arms[arm.index()]
    }
}

/// Why a frame could not be prepared at all (every angle of the frame is then invalid).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PrepareError {
    #[error("no person in the frame")]
    NoPerson,
    #[error("image landmarks need the image size, which is 0")]
    NoImageSize,
    #[error("shoulder landmarks missing or coincide horizontally: torso yaw undefined")]
    DegenerateShoulders,
}

fn nan3() -> Vec3 {
    Vec3::from_element(f64::NAN)
}

fn to_vec(l: &Landmark, scale: &Vec3) -> Vec3 {
    let v = Vec3::new(l.x as f64 * scale.x, l.y as f64 * scale.y, l.z as f64 * scale.z);
    if is_finite(&v) {
        v
    } else {
        nan3()
    }
}

/// The selected source's landmarks and the scale that takes them to its metric-like frame.
fn source_landmarks<'a>(
    pose: &'a PoseLandmarks,
    opts: &ReconstructOptions,
) -> Result<(&'a [Landmark; 33], Vec3), PrepareError> {
    Ok(match opts.landmark_source {
        LandmarkSource::Image => {
            (&pose.landmarks, image_scale(pose.image_width, pose.image_height).ok_or(PrepareError::NoImageSize)?)
        }
        LandmarkSource::World => (&pose.world_landmarks_m, Vec3::new(1.0, 1.0, 1.0)),
    })
}

/// Pose points in the selected source's metric-like frame: image (x W, y H, z W) or world
/// metres; x negated and left/right swapped when the view is mirrored, so that everything
/// downstream sees a non-mirrored view.
pub fn pose_points(pose: &PoseLandmarks, opts: &ReconstructOptions) -> Result<[Vec3; 33], PrepareError> {
    let (src, scale) = source_landmarks(pose, opts)?;
    let mut pts = [Vec3::zeros(); 33];
    for (p, l) in pts.iter_mut().zip(src.iter()) {
        *p = to_vec(l, &scale);
    }
    if opts.image_mirrored {
        unmirror(&mut pts);
    }
    Ok(pts)
}

/// The same as [`pose_points`] for indices 11..=20 (shoulders to knuckles, all the paper uses);
/// the others stay zero. Converting only these keeps a frame well under a microsecond.
fn arm_region_points(pose: &PoseLandmarks, opts: &ReconstructOptions) -> Result<[Vec3; 33], PrepareError> {
    let (src, scale) = source_landmarks(pose, opts)?;
    let mut pts = [Vec3::zeros(); 33];
    for (i, p) in pts.iter_mut().enumerate().take(21).skip(11) {
        if opts.image_mirrored {
            // 11..=20 pair up as (odd, odd + 1): the subject's side of a mirrored view
            let j = if i % 2 == 1 { i + 1 } else { i - 1 };
            *p = to_vec(&src[j], &scale);
            p.x = -p.x;
        } else {
            *p = to_vec(&src[i], &scale);
        }
    }
    Ok(pts)
}

/// Image landmarks -> pixels-like frame: (x W, y H, z W).
fn image_scale(width: u32, height: u32) -> Option<Vec3> {
    (width > 0 && height > 0).then(|| Vec3::new(width as f64, height as f64, width as f64))
}

/// A mirrored view shows a mirror-image person: MediaPipe Pose labels the sides as they appear,
/// so the subject's real left arm carries the "right" indices and sits at the mirrored x.
/// Negating x and swapping the pairs gives the non-mirrored view of the same person.
fn unmirror(pts: &mut [Vec3; 33]) {
    for p in pts.iter_mut() {
        p.x = -p.x;
    }
    for (a, b) in MIRROR_PAIRS {
        pts.swap(a, b);
    }
}

/// The arm a hand belongs to by its handedness label, in a non-mirrored view. The legacy
/// MediaPipe Hands graph labels hands as if the image were mirrored: "Left" is the subject's
/// right hand on a non-mirrored image, and the subject's left hand on a mirrored one.
pub fn arm_of_label(label: Handedness, image_mirrored: bool) -> Arm {
    let anatomical = if image_mirrored { label } else { label.flipped() };
    match anatomical {
        Handedness::Left => Arm::Left,
        Handedness::Right => Arm::Right,
    }
}

/// Pixel position (x W, y H) of a landmark, x negated for mirrored views (consistent with
/// [`pose_points`]' mirroring, so distances are those of the image).
fn pixel(l: &Landmark, width: f64, height: f64, mirrored: bool) -> Option<(f64, f64)> {
    let x = l.x as f64 * width;
    let y = l.y as f64 * height;
    (x.is_finite() && y.is_finite()).then_some((if mirrored { -x } else { x }, y))
}

/// Matches detected hands to arms: nearest wrist in image pixels first, each hand and each arm
/// used at most once, only within `opts.hand_match_radius` times the larger image side, and
/// with [`HandMatching::NearestWristSameLabel`] only where the handedness label names that arm.
/// Returns the hand slot per arm (indexed by [`Arm::index`]).
pub fn match_hands(pose: &PoseLandmarks, hands: &HandLandmarks, opts: &ReconstructOptions) -> [Option<usize>; 2] {
    let mut out = [None; 2];
    let (w, h) = (pose.image_width as f64, pose.image_height as f64);
    let radius = opts.hand_match_radius * w.max(h);
    if radius.is_nan() || radius <= 0.0 || !pose.is_present() {
        return out;
    }
    // After unmirroring, the pose's "left" wrist is the subject's left wrist.
    let wrist_landmark = |arm: Arm| {
        let idx = ArmIndices::of(arm).wrist;
        let idx = if opts.image_mirrored { ArmIndices::of(other(arm)).wrist } else { idx };
        &pose.landmarks[idx]
    };
    // At most 2 hands x 2 arms: a fixed array, no allocation per frame.
    let mut candidates = [(f64::INFINITY, 0usize, Arm::Left); 2 * MAX_HANDS];
    let mut n = 0;
    let count = hands.hand_count.min(MAX_HANDS as u32) as usize;
    for (slot, hand) in hands.hands.iter().enumerate().take(count) {
        if !hand.is_present() || !hand_points_finite(hand, opts.landmark_source) {
            continue;
        }
        let Some((hx, hy)) = pixel(&hand.landmarks[HAND_WRIST], w, h, opts.image_mirrored) else { continue };
        for arm in Arm::BOTH {
            if opts.hand_matching == HandMatching::NearestWristSameLabel {
                match hand.handedness() {
                    Some(label) if arm_of_label(label, opts.image_mirrored) == arm => {}
                    _ => continue,
                }
            }
            let Some((px, py)) = pixel(wrist_landmark(arm), w, h, opts.image_mirrored) else { continue };
            let d = (hx - px).hypot(hy - py);
            if d <= radius {
                candidates[n] = (d, slot, arm);
                n += 1;
            }
        }
    }
    let candidates = &mut candidates[..n];
    candidates.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut hand_used = [false; MAX_HANDS];
    for &(_, slot, arm) in candidates.iter() {
        if out[arm.index()].is_none() && !hand_used[slot] {
            out[arm.index()] = Some(slot);
            hand_used[slot] = true;
        }
    }
    out
}

fn other(arm: Arm) -> Arm {
    match arm {
        Arm::Left => Arm::Right,
        Arm::Right => Arm::Left,
    }
}

fn hand_points_finite(hand: &Hand, source: LandmarkSource) -> bool {
    let lms = match source {
        LandmarkSource::Image => &hand.landmarks,
        LandmarkSource::World => &hand.world_landmarks_m,
    };
    [HAND_WRIST, HAND_INDEX_MCP, HAND_PINKY_MCP].iter().all(|&i| lms[i].is_finite())
}

/// Wrist, pinky MCP and index MCP of a hand in the selected source's frame (x negated for
/// mirrored views).
fn hand_points(hand: &Hand, pose: &PoseLandmarks, opts: &ReconstructOptions) -> Option<[Vec3; 3]> {
    let (scale, lms) = match opts.landmark_source {
        LandmarkSource::Image => (image_scale(pose.image_width, pose.image_height)?, &hand.landmarks),
        LandmarkSource::World => (Vec3::new(1.0, 1.0, 1.0), &hand.world_landmarks_m),
    };
    let mut out = [HAND_WRIST, HAND_PINKY_MCP, HAND_INDEX_MCP].map(|i| to_vec(&lms[i], &scale));
    if opts.image_mirrored {
        for p in out.iter_mut() {
            p.x = -p.x;
        }
    }
    out.iter().all(is_finite).then_some(out)
}

/// Everything above, in order: source selection and unmirroring, hand matching and
/// substitution (hand translated so its landmark 0 sits on the pose wrist), torso-yaw
/// compensation (rotation about the vertical axis that removes the depth of P11 -> P12, turning
/// it to -x, i.e. the subject facing the camera), and the right arm mirrored in x.
pub fn prepare(
    pose: &PoseLandmarks,
    hands: Option<&HandLandmarks>,
    opts: &ReconstructOptions,
) -> Result<PreparedBody, PrepareError> {
    if !pose.is_present() {
        return Err(PrepareError::NoPerson);
    }
    let mut pts = arm_region_points(pose, opts)?;

    let hand_slots = match hands {
        Some(h) if opts.use_hands => match_hands(pose, h, opts),
        _ => [None; 2],
    };
    let mut sources = [AngleSource::PoseOnly; 2];
    if let Some(h) = hands {
        for arm in Arm::BOTH {
            let Some(slot) = hand_slots[arm.index()] else { continue };
            let Some([h_wrist, h_pinky, h_index]) = hand_points(&h.hands[slot], pose, opts) else { continue };
            let idx = ArmIndices::of(arm);
            let shift = pts[idx.wrist] - h_wrist;
            pts[idx.pinky] = h_pinky + shift;
            pts[idx.index] = h_index + shift;
            sources[arm.index()] = AngleSource::HandSubstituted;
        }
    }

    let (l_sh, r_sh) = (pts[11], pts[12]);
    let d = r_sh - l_sh;
    let horizontal = d.x.hypot(d.z);
    let magnitude = l_sh.norm().max(r_sh.norm());
    if !(is_finite(&d) && horizontal > 1e-12 * magnitude && horizontal > 0.0) {
        return Err(PrepareError::DegenerateShoulders);
    }
    // Rotate so that d becomes (-horizontal, d.y, 0): angle phi with cos = -d.x/h, sin = d.z/h
    // in rotate_about_vertical's sense (x' = c x - s z, z' = s x + c z).
    let yaw = (d.z).atan2(-d.x);
    let (s, c) = (d.z / horizontal, -d.x / horizontal);
    let rotate = |v: &Vec3| Vec3::new(c * v.x - s * v.z, v.y, s * v.x + c * v.z);
    let min_length = MIN_LENGTH_FRACTION * d.norm();

    let arm_points = |arm: Arm| {
        let idx = ArmIndices::of(arm);
        let mirror = |v: Vec3| if arm == Arm::Right { Vec3::new(-v.x, v.y, v.z) } else { v };
        let p = |i: usize| mirror(rotate(&pts[i]));
        ArmPoints {
            shoulder: p(idx.shoulder),
            elbow: p(idx.elbow),
            wrist: p(idx.wrist),
            pinky: p(idx.pinky),
            index: p(idx.index),
            other_shoulder: p(idx.other_shoulder),
            source: sources[arm.index()],
            min_length,
        }
    };
    Ok(PreparedBody { arms: [arm_points(Arm::Left), arm_points(Arm::Right)], yaw_compensation_rad: yaw, hand_slots })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn legacy_labels_name_the_other_hand_on_a_plain_camera() {
        assert_eq!(arm_of_label(Handedness::Left, false), Arm::Right);
        assert_eq!(arm_of_label(Handedness::Right, false), Arm::Left);
        assert_eq!(arm_of_label(Handedness::Left, true), Arm::Left);
    }

    #[test]
    fn yaw_compensation_removes_shoulder_depth() {
        let mut pose = PoseLandmarks { person_present: 1, image_width: 100, image_height: 100, ..Default::default() };
        pose.landmarks[11] = Landmark::new(0.6, 0.5, 0.1);
        pose.landmarks[12] = Landmark::new(0.4, 0.5, -0.1);
        let body = prepare(&pose, None, &ReconstructOptions::default()).unwrap();
        let l = body.arm(Arm::Left);
        let d = l.shoulder_line();
        assert!(d.z.abs() < 1e-12 && d.x < 0.0, "{d:?}");
        // 20 px wide, 20 px deep: 45 degrees of yaw
        assert!((body.yaw_compensation_rad.abs() - std::f64::consts::FRAC_PI_4).abs() < 1e-6);
        // the right arm's frame is mirrored: its shoulder line also points to -x
        assert!(body.arm(Arm::Right).shoulder_line().x < 0.0);
    }

    #[test]
    fn rotation_is_proper_and_keeps_lengths() {
        let mut pose = PoseLandmarks { person_present: 1, image_width: 640, image_height: 480, ..Default::default() };
        pose.landmarks[11] = Landmark::new(0.6, 0.5, 0.3);
        pose.landmarks[12] = Landmark::new(0.45, 0.52, -0.2);
        pose.landmarks[13] = Landmark::new(0.7, 0.6, 0.1);
        let body = prepare(&pose, None, &ReconstructOptions::default()).unwrap();
        let raw = pose_points(&pose, &ReconstructOptions::default()).unwrap();
        let l = body.arm(Arm::Left);
        assert!(((raw[13] - raw[11]).norm() - l.upper_arm().norm()).abs() < 1e-9);
        // a proper rotation keeps the handedness of a triple
        let before = (raw[12] - raw[11]).cross(&(raw[13] - raw[11])).y;
        let after = l.shoulder_line().cross(&l.upper_arm()).y;
        assert!((before - after).abs() < 1e-6 * before.abs().max(1.0));
    }

    #[test]
    fn arm_region_points_agree_with_pose_points() {
        let mut pose = PoseLandmarks { person_present: 1, image_width: 640, image_height: 480, ..Default::default() };
        for (i, l) in pose.landmarks.iter_mut().enumerate() {
            *l = Landmark::new(i as f32 * 0.01, 0.5 - i as f32 * 0.003, i as f32 * 0.002);
        }
        for l in pose.world_landmarks_m.iter_mut() {
            l.x = -l.y;
        }
        for image_mirrored in [false, true] {
            for landmark_source in [LandmarkSource::Image, LandmarkSource::World] {
                let opts = ReconstructOptions { image_mirrored, landmark_source, ..Default::default() };
                let all = pose_points(&pose, &opts).unwrap();
                let some = arm_region_points(&pose, &opts).unwrap();
                assert_eq!(all[11..21], some[11..21]);
            }
        }
    }

    #[test]
    fn missing_person_and_degenerate_shoulders_are_errors() {
        let opts = ReconstructOptions::default();
        let pose = PoseLandmarks::default();
        assert_eq!(prepare(&pose, None, &opts), Err(PrepareError::NoPerson));
        let pose = PoseLandmarks { person_present: 1, image_width: 10, image_height: 10, ..Default::default() };
        assert_eq!(prepare(&pose, None, &opts), Err(PrepareError::DegenerateShoulders));
        let mut pose = PoseLandmarks { person_present: 1, ..Default::default() };
        pose.landmarks[11].x = 1.0;
        assert_eq!(prepare(&pose, None, &opts), Err(PrepareError::NoImageSize));
    }
}
