//! Hands carried forward between the frames the hands stage measures.
//!
//! When the CPU is short, the hands stage runs its landmark models on every n-th frame
//! (`HandLandmarks::frame_stride`, see the hands crate's `frame_budget`); the pose still comes
//! for every frame. For a frame without its own hands, the last measured hands are moved with
//! the pose: each hand by the image displacement of the pose wrist it belongs to between the
//! hands' frame and this one. What the hand adds to the angles (the palm's direction for wrist
//! flexion and forearm rotation) keeps its last measured orientation; its position follows the
//! arm. The angles of such a frame say so (`ArmAngleSet::hand_age_frames` > 0, `tracked`).

use mimic_common::samples::{HandLandmarks, PoseLandmarks};
use mimic_common::Arm;

use crate::prepare::{ArmIndices, HAND_WRIST};

/// The last measured hands and the pose of their frame.
#[derive(Debug, Clone, Default)]
pub struct HandCarry {
    last: Option<(HandLandmarks, PoseLandmarks)>,
}

/// Hands carried to a frame, and how many frames they are old.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarriedHands {
    pub hands: HandLandmarks,
    pub age_frames: u8,
}

impl HandCarry {
    pub fn new() -> Self {
        Self::default()
    }

    /// A frame's own hands, joined with its pose: what later frames are carried from.
    pub fn measured(&mut self, hands: &HandLandmarks, pose: &PoseLandmarks) {
        self.last = Some((*hands, *pose));
    }

    /// Forgets the hands (a restarted source, the person gone).
    pub fn clear(&mut self) {
        self.last = None;
    }

    /// The last measured hands moved to `pose`'s frame, if they were measured at most
    /// `max_age_ns` of media time before it, on an earlier frame, and hold a hand.
    pub fn carry_to(&self, pose: &PoseLandmarks, max_age_ns: u64) -> Option<CarriedHands> {
        let (hands, then) = self.last.as_ref()?;
        let (from, to) = (hands.meta.frame_id, pose.meta.frame_id);
        if to <= from || pose.meta.media_ns.saturating_sub(hands.meta.media_ns) > max_age_ns {
            return None;
        }
        if hands.present_hands().next().is_none() || !pose.is_present() || !then.is_present() {
            return None;
        }
        let mut moved = *hands;
        let count = hands.hand_count.min(moved.hands.len() as u32) as usize;
        for hand in moved.hands.iter_mut().take(count).filter(|h| h.is_present()) {
            let wrist = hand.landmarks[HAND_WRIST];
            // The pose wrist this hand belongs to: the nearer one on the hands' own frame.
            let dist = |arm: Arm| {
                let w = then.landmarks[ArmIndices::of(arm).wrist];
                (w.x - wrist.x).hypot(w.y - wrist.y)
            };
            let arm = if dist(Arm::Left) <= dist(Arm::Right) { Arm::Left } else { Arm::Right };
            let i = ArmIndices::of(arm).wrist;
            let (a, b) = (then.landmarks[i], pose.landmarks[i]);
            let (dx, dy) = (b.x - a.x, b.y - a.y);
            if !(dx.is_finite() && dy.is_finite()) {
                return None;
            }
            for l in hand.landmarks.iter_mut() {
                l.x += dx;
                l.y += dy;
            }
        }
        moved.meta = pose.meta;
        Some(CarriedHands { hands: moved, age_frames: u8::try_from(to - from).unwrap_or(u8::MAX) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::samples::{Hand, Landmark};

    const MS: u64 = 1_000_000;

    fn pose(id: u64, left_wrist: (f32, f32), right_wrist: (f32, f32)) -> PoseLandmarks {
        let mut p = PoseLandmarks::default();
        p.meta.frame_id = id;
        p.meta.media_ns = id * 33 * MS;
        p.person_present = 1;
        p.landmarks[15] = Landmark::new(left_wrist.0, left_wrist.1, 0.0);
        p.landmarks[16] = Landmark::new(right_wrist.0, right_wrist.1, 0.0);
        p
    }

    fn hands_at(id: u64, wrists: &[(f32, f32)]) -> HandLandmarks {
        let mut h = HandLandmarks::default();
        h.meta.frame_id = id;
        h.meta.media_ns = id * 33 * MS;
        for (slot, &(x, y)) in h.hands.iter_mut().zip(wrists) {
            *slot = Hand { present: 1, ..Hand::default() };
            for (k, l) in slot.landmarks.iter_mut().enumerate() {
                *l = Landmark::new(x + 0.01 * k as f32, y - 0.01 * k as f32, -0.02);
            }
            slot.world_landmarks_m[5] = Landmark::new(0.01, 0.02, 0.03);
        }
        h.hand_count = wrists.len() as u32;
        h
    }

    #[test]
    fn each_hand_follows_its_own_pose_wrist_and_keeps_its_shape() {
        let mut c = HandCarry::new();
        let then = pose(10, (0.6, 0.5), (0.4, 0.5));
        c.measured(&hands_at(10, &[(0.61, 0.5), (0.39, 0.52)]), &then);
        // Two frames later the left wrist moved right and up, the right one down.
        let now = pose(12, (0.65, 0.45), (0.4, 0.6));
        let got = c.carry_to(&now, 200 * MS).expect("carried");
        assert_eq!(got.age_frames, 2);
        assert_eq!(got.hands.meta, now.meta, "stamped as this frame's input");
        let (l, r) = (&got.hands.hands[0], &got.hands.hands[1]);
        assert!((l.landmarks[0].x - 0.66).abs() < 1e-6 && (l.landmarks[0].y - 0.45).abs() < 1e-6);
        assert!((r.landmarks[0].x - 0.39).abs() < 1e-6 && (r.landmarks[0].y - 0.62).abs() < 1e-6);
        // The hand's own shape (landmarks relative to its wrist), depth and 3D are unchanged.
        let rel = |h: &Hand, k: usize| (h.landmarks[k].x - h.landmarks[0].x, h.landmarks[k].y - h.landmarks[0].y);
        let (a, b) = (rel(l, 8), (0.08, -0.08));
        assert!((a.0 - b.0).abs() < 1e-6 && (a.1 - b.1).abs() < 1e-6, "{a:?}");
        assert_eq!(l.landmarks[3].z, -0.02);
        assert_eq!(l.world_landmarks_m[5], Landmark::new(0.01, 0.02, 0.03));
    }

    #[test]
    fn nothing_is_carried_too_far_backwards_or_without_a_hand() {
        let mut c = HandCarry::new();
        let then = pose(10, (0.6, 0.5), (0.4, 0.5));
        assert!(c.carry_to(&pose(11, (0.6, 0.5), (0.4, 0.5)), 200 * MS).is_none(), "nothing measured yet");
        c.measured(&hands_at(10, &[(0.6, 0.5)]), &then);
        assert!(c.carry_to(&pose(20, (0.6, 0.5), (0.4, 0.5)), 200 * MS).is_none(), "330 ms old");
        assert!(c.carry_to(&pose(10, (0.6, 0.5), (0.4, 0.5)), 200 * MS).is_none(), "its own frame");
        assert!(c.carry_to(&pose(9, (0.6, 0.5), (0.4, 0.5)), 200 * MS).is_none(), "an earlier frame");
        let mut gone = pose(11, (0.6, 0.5), (0.4, 0.5));
        gone.person_present = 0;
        assert!(c.carry_to(&gone, 200 * MS).is_none(), "no person");
        c.measured(&hands_at(10, &[]), &then);
        assert!(c.carry_to(&pose(11, (0.6, 0.5), (0.4, 0.5)), 200 * MS).is_none(), "no hand measured");
        c.measured(&hands_at(10, &[(0.6, 0.5)]), &then);
        c.clear();
        assert!(c.carry_to(&pose(11, (0.6, 0.5), (0.4, 0.5)), 200 * MS).is_none(), "cleared");
    }
}
