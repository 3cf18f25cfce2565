//! The hands service's view of the pose stage, for hands from the pose: the newest pose
//! landmarks received, and which of them may seed a given hands frame.
//!
//! Pose and hands run in parallel on the same frames, so the pose of the frame the hands stage
//! is processing usually arrives a little before or after it; the service waits for it at most
//! `from_pose.max_pose_wait_ms` ([`PoseFeed::covers`] says when to stop waiting). A pose of an
//! earlier frame still seeds when it is recent ([`MAX_POSE_AGE_NS`]): the re-crop model
//! re-centres the ROI on the hand, and the seeded ROI is only tried on the next frame.

use mimic_common::samples::PoseLandmarks;

/// How old (capture time) a pose may be and still seed a frame: two frame periods at 30 fps.
/// A hand moving at 1 m/s moves about 7 cm in that time, within the ROI from the pose (2.7 x
/// twice the wrist-to-middle-finger distance, about 40 cm for an adult hand) that the re-crop
/// model searches.
pub const MAX_POSE_AGE_NS: u64 = 66_666_667;

#[derive(Debug, Default)]
pub struct PoseFeed {
    newest: Option<PoseLandmarks>,
}

impl PoseFeed {
    pub fn new() -> Self {
        Self::default()
    }

    /// Keeps `pose` if it is newer (by frame id) than the one held.
    pub fn offer(&mut self, pose: PoseLandmarks) {
        if self.newest.as_ref().is_none_or(|p| pose.meta.frame_id >= p.meta.frame_id) {
            self.newest = Some(pose);
        }
    }

    /// Whether the pose of frame `frame_id` (or of a later one) has been received: no need to
    /// wait longer.
    pub fn covers(&self, frame_id: u64) -> bool {
        self.newest.as_ref().is_some_and(|p| p.meta.frame_id >= frame_id)
    }

    /// The pose to seed the frame taken at `capture_ns` with: the newest, if it holds a person
    /// and is not older than [`MAX_POSE_AGE_NS`] before that frame.
    pub fn for_frame(&self, capture_ns: u64) -> Option<&PoseLandmarks> {
        self.newest
            .as_ref()
            .filter(|p| p.is_present() && p.meta.capture_ns.saturating_add(MAX_POSE_AGE_NS) >= capture_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(frame_id: u64, capture_ns: u64) -> PoseLandmarks {
        let mut p = PoseLandmarks { person_present: 1, ..Default::default() };
        p.meta.frame_id = frame_id;
        p.meta.capture_ns = capture_ns;
        p
    }

    #[test]
    fn keeps_the_newest_and_rejects_stale_poses() {
        let mut feed = PoseFeed::new();
        assert!(!feed.covers(0) && feed.for_frame(0).is_none());
        feed.offer(pose(5, 5_000_000_000));
        feed.offer(pose(3, 4_900_000_000)); // out of order: ignored
        assert!(feed.covers(5) && !feed.covers(6));
        assert_eq!(feed.for_frame(5_000_000_000).map(|p| p.meta.frame_id), Some(5));
        // Frame 7, 2 frames later at 30 fps: still recent enough; 3 frames later: stale.
        assert!(feed.for_frame(5_000_000_000 + 66_000_000).is_some());
        assert!(feed.for_frame(5_000_000_000 + 100_000_000).is_none());
        // No person: never seeds.
        let mut empty = pose(8, 6_000_000_000);
        empty.person_present = 0;
        feed.offer(empty);
        assert!(feed.covers(8) && feed.for_frame(6_000_000_000).is_none());
    }
}
