//! The live hands stage short of CPU, over a sequence: its models measure hands on every
//! `stride`-th frame only, and each frame between takes the last measured hands carried with
//! the pose's wrists ([`HandCarry`]), as the reconstruct service does (config/reconstruct.toml's
//! `join.max_carried_hands_age_ms`). `mimic eval --hands-every N` measures what that policy
//! costs against the full work.

use crate::evaluate::Reconstructor;
use crate::manifest::ManifestRecord;
use mimic_common::{ArmAngles, HandLandmarks, PoseLandmarks};
use mimic_reconstruct::hand_carry::HandCarry;
use std::cell::RefCell;

/// Frame `k` is manifest line `k + 1` at `k x frame_period`, as for
/// [`crate::filtered::FilteredMethod`]; the evaluation's second call of a record (hands
/// withheld, for the ablation) goes straight to the inner method.
pub struct StridedHandsMethod<'a> {
    inner: &'a dyn Reconstructor,
    stride: u64,
    frame_period_ns: u64,
    max_age_ns: u64,
    state: RefCell<(HandCarry, Option<usize>)>,
}

impl<'a> StridedHandsMethod<'a> {
    pub fn new(inner: &'a dyn Reconstructor, stride: u32, fps: f64, max_carried_hands_age_ms: u64) -> Self {
        Self {
            inner,
            stride: stride.max(1) as u64,
            frame_period_ns: (1e9 / fps).round() as u64,
            max_age_ns: max_carried_hands_age_ms * 1_000_000,
            state: RefCell::new((HandCarry::new(), None)),
        }
    }
}

impl Reconstructor for StridedHandsMethod<'_> {
    fn reconstruct(&self, pose: &PoseLandmarks, hands: &HandLandmarks) -> ArmAngles {
        // No record, no place in the sequence: every frame measured.
        self.inner.reconstruct(pose, hands)
    }

    fn reconstruct_record(&self, record: &ManifestRecord, pose: &PoseLandmarks, hands: &HandLandmarks) -> ArmAngles {
        let mut state = self.state.borrow_mut();
        let first_call = state.1 != Some(record.line);
        state.1 = Some(record.line);
        if !first_call {
            return self.inner.reconstruct_record(record, pose, hands);
        }
        let frame = record.line.saturating_sub(1) as u64;
        let stamp = |meta: &mut mimic_common::SampleMeta| {
            meta.frame_id = frame;
            meta.media_ns = frame * self.frame_period_ns;
        };
        let mut pose = *pose;
        stamp(&mut pose.meta);
        if frame.is_multiple_of(self.stride) {
            let mut measured = *hands;
            stamp(&mut measured.meta);
            state.0.measured(&measured, &pose);
            return self.inner.reconstruct_record(record, &pose, &measured);
        }
        match state.0.carry_to(&pose, self.max_age_ns) {
            Some(carried) => self.inner.reconstruct_record(record, &pose, &carried.hands),
            None => self.inner.reconstruct_record(record, &pose, &HandLandmarks::default()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::{Hand, Landmark};
    use std::cell::RefCell;

    /// Records the hand each call got: its wrist's x and its landmark 1's y (None: no hand).
    struct Spy(RefCell<Vec<Option<(f32, f32)>>>);

    impl Reconstructor for Spy {
        fn reconstruct(&self, _pose: &PoseLandmarks, hands: &HandLandmarks) -> ArmAngles {
            let hand = hands.present_hands().next().map(|h| (h.landmarks[0].x, h.landmarks[1].y));
            self.0.borrow_mut().push(hand);
            ArmAngles::default()
        }
    }

    fn record(line: usize) -> ManifestRecord {
        ManifestRecord {
            line,
            image: format!("frame_{line:03}.jpg"),
            body: "b".into(),
            pose: "1".into(),
            view_deg: None,
            truth_deg: Default::default(),
            table_deg: None,
            focal_px: None,
        }
    }

    #[test]
    fn hands_of_every_nth_frame_are_measured_and_carried_to_the_frames_between() {
        let spy = Spy(RefCell::new(Vec::new()));
        let strided = StridedHandsMethod::new(&spy, 2, 30.0, 150);
        let wrist_x = |line: usize| 0.3 + 0.01 * line as f32;
        // Landmark 1's height tells which frame measured the hand (carrying moves it sideways).
        let marker_y = |line: usize| 0.1 * line as f32;
        for line in 1..=4usize {
            // The person's left wrist moves right by 0.01 a frame; the hand sits on it.
            let mut pose = PoseLandmarks { person_present: 1, ..Default::default() };
            pose.landmarks[15] = Landmark::new(wrist_x(line), 0.5, 0.0);
            pose.landmarks[16] = Landmark::new(0.7, 0.5, 0.0);
            let mut hands = HandLandmarks { hand_count: 1, ..Default::default() };
            hands.hands[0] = Hand { present: 1, ..Hand::default() };
            hands.hands[0].landmarks[0] = Landmark::new(wrist_x(line), 0.5, 0.0);
            hands.hands[0].landmarks[1] = Landmark::new(wrist_x(line), marker_y(line), 0.0);
            strided.reconstruct_record(&record(line), &pose, &hands);
            // The evaluation's second call (hands withheld) passes straight through.
            strided.reconstruct_record(&record(line), &pose, &HandLandmarks::default());
        }
        let calls = spy.0.into_inner();
        let with_hands: Vec<(f32, f32)> = calls.iter().step_by(2).map(|h| h.expect("a hand")).collect();
        // Lines 1 and 3 (frames 0 and 2) measured; 2 and 4 carried from them with the wrist.
        for (k, measured_on) in [(0usize, 1usize), (1, 1), (2, 3), (3, 3)] {
            let (x, y) = with_hands[k];
            assert!((y - marker_y(measured_on)).abs() < 1e-6, "frame {k}: hands of line {measured_on}, got {y}");
            assert!((x - wrist_x(k + 1)).abs() < 1e-6, "frame {k}: the hand follows the wrist ({x})");
        }
        assert!(calls.iter().skip(1).step_by(2).all(Option::is_none));
    }
}
