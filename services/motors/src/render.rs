//! The paper's qualitative figure as a tool: the person's skeleton (from landmarks) beside
//! NICO's arm pose (forward kinematics), seen from the front, plus NICO from the side. Plain
//! line drawing on an RGB image; no fonts or system libraries.

use image::{Rgb, RgbImage};
use mimic_common::{Arm, HandLandmarks, PoseLandmarks};

use mimic_nico::kinematics::{arm_points, arm_slice, chain, ArmPoints};

pub const PANEL_PX: u32 = 480;
const BACKGROUND: Rgb<u8> = Rgb([250, 250, 250]);
const FRAME: Rgb<u8> = Rgb([200, 200, 200]);
const BODY: Rgb<u8> = Rgb([90, 90, 90]);
/// The left arm (the person's and NICO's) in blue, the right arm in orange, in every panel.
pub const LEFT_ARM: Rgb<u8> = Rgb([30, 100, 220]);
pub const RIGHT_ARM: Rgb<u8> = Rgb([235, 120, 20]);
const HAND: Rgb<u8> = Rgb([40, 160, 70]);

fn arm_color(arm: Arm) -> Rgb<u8> {
    match arm {
        Arm::Left => LEFT_ARM,
        Arm::Right => RIGHT_ARM,
    }
}

/// Draws a line `width` pixels thick (discs stamped along it), clipped to the image.
pub fn draw_line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), width: f64, color: Rgb<u8>) {
    if !(a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite()) {
        return;
    }
    let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    let steps = (len.ceil() as usize).clamp(1, 10_000);
    for k in 0..=steps {
        let t = k as f64 / steps as f64;
        draw_disc(img, (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)), width / 2.0, color);
    }
}

pub fn draw_disc(img: &mut RgbImage, c: (f64, f64), radius: f64, color: Rgb<u8>) {
    if !(c.0.is_finite() && c.1.is_finite()) {
        return;
    }
    let r = radius.max(0.5);
    let (w, h) = (img.width() as i64, img.height() as i64);
    for y in (c.1 - r).floor() as i64..=(c.1 + r).ceil() as i64 {
        for x in (c.0 - r).floor() as i64..=(c.0 + r).ceil() as i64 {
            if x >= 0 && y >= 0 && x < w && y < h && ((x as f64 - c.0).powi(2) + (y as f64 - c.1).powi(2)) <= r * r {
                img.put_pixel(x as u32, y as u32, color);
            }
        }
    }
}

/// Panel `k`'s pixel rectangle origin.
fn panel_origin(k: u32) -> (f64, f64) {
    ((k * PANEL_PX) as f64, 0.0)
}

/// The person, from image landmarks, fitted into panel 0 (the camera's view, not mirrored).
fn draw_person(img: &mut RgbImage, pose: &PoseLandmarks, hands: Option<&HandLandmarks>) {
    let (w, h) = (pose.image_width.max(1) as f64, pose.image_height.max(1) as f64);
    // Fit the image's aspect into the square panel.
    let scale = PANEL_PX as f64 / w.max(h);
    let (ox, oy) = ((PANEL_PX as f64 - w * scale) / 2.0, (PANEL_PX as f64 - h * scale) / 2.0);
    let px = |x: f32, y: f32| (ox + x as f64 * w * scale, oy + y as f64 * h * scale);
    let lm = &pose.landmarks;
    let p = |i: usize| px(lm[i].x, lm[i].y);
    for (a, b) in [(11, 12), (11, 23), (12, 24), (23, 24)] {
        draw_line(img, p(a), p(b), 4.0, BODY);
    }
    let (ls, rs) = (p(11), p(12));
    let neck = ((ls.0 + rs.0) / 2.0, (ls.1 + rs.1) / 2.0);
    let head_r = ((ls.0 - rs.0).powi(2) + (ls.1 - rs.1).powi(2)).sqrt() * 0.25;
    draw_line(img, neck, p(0), 4.0, BODY);
    draw_disc(img, p(0), head_r.max(4.0), BODY);
    // MediaPipe: 11/13/15 (+17, 19, 21) is the person's left arm.
    for (arm, chain) in [(Arm::Left, [11, 13, 15, 19]), (Arm::Right, [12, 14, 16, 20])] {
        for k in 0..3 {
            draw_line(img, p(chain[k]), p(chain[k + 1]), if k < 2 { 6.0 } else { 3.0 }, arm_color(arm));
        }
    }
    if let Some(hands) = hands {
        for hand in hands.present_hands() {
            for (a, b) in mimic_common::HAND_EDGES {
                draw_line(
                    img,
                    px(hand.landmarks[a].x, hand.landmarks[a].y),
                    px(hand.landmarks[b].x, hand.landmarks[b].y),
                    2.0,
                    HAND,
                );
            }
        }
    }
}

/// A view of NICO: maps a torso-frame point (m) to panel pixels.
#[derive(Clone, Copy)]
enum View {
    /// Looking at NICO from the front: its left arm on the viewer's right.
    Front,
    /// From NICO's right side: forward (+x) to the viewer's right... mirrored so forward is right.
    Side,
}

fn project(view: View, panel: u32, p: [f64; 3]) -> (f64, f64) {
    let (ox, oy) = panel_origin(panel);
    let scale = PANEL_PX as f64 / 0.9; // 0.9 m across the panel
    let centre_z = 0.62; // around the shoulders
    let horizontal = match view {
        View::Front => p[1],
        View::Side => p[0],
    };
    (ox + PANEL_PX as f64 / 2.0 + horizontal * scale, oy + PANEL_PX as f64 / 2.0 - (p[2] - centre_z) * scale)
}

fn draw_nico(img: &mut RgbImage, view: View, panel: u32, robot_deg: &[f64; 12]) {
    let arms: Vec<(Arm, ArmPoints)> = Arm::BOTH.iter().map(|&a| (a, arm_points(a, &arm_slice(robot_deg, a)))).collect();
    let pr = |p: [f64; 3]| project(view, panel, p);
    // Torso: the shoulder_z joints and a hip line 0.25 m below.
    let base: Vec<[f64; 3]> = Arm::BOTH.iter().map(|&a| chain(a)[0].xyz_m).collect();
    let hips: Vec<[f64; 3]> = base.iter().map(|b| [b[0], b[1] * 0.8, b[2] - 0.25]).collect();
    draw_line(img, pr(base[0]), pr(base[1]), 5.0, BODY);
    draw_line(img, pr(hips[0]), pr(hips[1]), 5.0, BODY);
    for k in 0..2 {
        draw_line(img, pr(base[k]), pr(hips[k]), 5.0, BODY);
    }
    let neck = [(base[0][0] + base[1][0]) / 2.0, 0.0, base[0][2] + 0.06];
    draw_disc(img, pr([neck[0], neck[1], neck[2] + 0.07]), 0.06 * PANEL_PX as f64 / 0.9, BODY);
    for (arm, p) in &arms {
        let c = arm_color(*arm);
        let root = chain(*arm)[0].xyz_m;
        draw_line(img, pr(root), pr(p.shoulder), 5.0, BODY);
        draw_line(img, pr(p.shoulder), pr(p.elbow), 7.0, c);
        draw_line(img, pr(p.elbow), pr(p.wrist), 6.0, c);
        draw_line(img, pr(p.wrist), pr(p.hand), 3.0, HAND);
        for q in [p.shoulder, p.elbow, p.wrist] {
            draw_disc(img, pr(q), 5.0, BODY);
        }
    }
}

/// The figure: person (panel 0), NICO from the front (panel 1) and from its right side
/// (panel 2), for NICO joint angles `robot_deg` indexed by [`mimic_common::NicoJoint::index`].
pub fn render_figure(pose: Option<&PoseLandmarks>, hands: Option<&HandLandmarks>, robot_deg: &[f64; 12]) -> RgbImage {
    let mut img = RgbImage::from_pixel(PANEL_PX * 3, PANEL_PX, BACKGROUND);
    for k in 1..3 {
        let x = (k * PANEL_PX) as f64;
        draw_line(&mut img, (x, 0.0), (x, PANEL_PX as f64), 2.0, FRAME);
    }
    if let Some(pose) = pose.filter(|p| p.is_present()) {
        draw_person(&mut img, pose, hands);
    }
    draw_nico(&mut img, View::Front, 1, robot_deg);
    draw_nico(&mut img, View::Side, 2, robot_deg);
    img
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::{ArmJoint, Landmark, NicoJoint};

    fn count(img: &RgbImage, color: Rgb<u8>, x0: u32, x1: u32, y0: u32, y1: u32) -> usize {
        (y0..y1).flat_map(|y| (x0..x1).map(move |x| (x, y))).filter(|&(x, y)| *img.get_pixel(x, y) == color).count()
    }

    #[test]
    fn person_arms_land_where_the_landmarks_are() {
        let mut pose = PoseLandmarks { image_width: 100, image_height: 100, person_present: 1, ..Default::default() };
        let mut set = |i: usize, x: f32, y: f32| pose.landmarks[i] = Landmark::new(x, y, 0.0);
        set(0, 0.5, 0.2);
        set(11, 0.6, 0.35);
        set(12, 0.4, 0.35);
        set(23, 0.58, 0.7);
        set(24, 0.42, 0.7);
        // Left arm raised up (upper half), right arm hanging down (lower half).
        set(13, 0.7, 0.2);
        set(15, 0.75, 0.05);
        set(19, 0.76, 0.02);
        set(14, 0.35, 0.55);
        set(16, 0.33, 0.75);
        set(20, 0.33, 0.8);
        let img = render_figure(Some(&pose), None, &[0.0; 12]);
        let half = PANEL_PX / 2;
        assert!(count(&img, LEFT_ARM, half, PANEL_PX, 0, half / 2) > 100, "left arm up, on the image's right");
        assert_eq!(count(&img, LEFT_ARM, 0, PANEL_PX, half, PANEL_PX), 0);
        assert!(count(&img, RIGHT_ARM, 0, half, half, PANEL_PX) > 100, "right arm down");
    }

    #[test]
    fn nico_panels_follow_the_joint_angles() {
        let mut deg = [0.0; 12];
        let half = PANEL_PX / 2;
        // At zero both arms hang: no arm colour in the upper part of the front view.
        let img = render_figure(None, None, &deg);
        assert_eq!(count(&img, LEFT_ARM, PANEL_PX, 2 * PANEL_PX, 0, half - 110), 0, "nothing above the shoulders");
        assert!(
            count(&img, LEFT_ARM, PANEL_PX + half, 2 * PANEL_PX, half, PANEL_PX) > 100,
            "NICO's left arm on the viewer's right"
        );
        assert!(count(&img, RIGHT_ARM, PANEL_PX, PANEL_PX + half, half, PANEL_PX) > 100);
        // Right shoulder pitch forward 90 deg: in the side view the right arm reaches forward (right half).
        deg[NicoJoint::new(Arm::Right, ArmJoint::ShoulderPitch).index()] = 90.0;
        let img = render_figure(None, None, &deg);
        // ... and in the front view it rises to shoulder height, pointing at the viewer.
        assert!(count(&img, RIGHT_ARM, PANEL_PX, PANEL_PX + half, half, PANEL_PX) < 50);
        let forward = count(&img, RIGHT_ARM, 2 * PANEL_PX + half + 120, 3 * PANEL_PX, 0, PANEL_PX);
        assert!(forward > 100, "{forward}");
        let before = render_figure(None, None, &[0.0; 12]);
        assert_eq!(count(&before, RIGHT_ARM, 2 * PANEL_PX + half + 120, 3 * PANEL_PX, 0, PANEL_PX), 0);
    }
}
