//! Joining the pose and hand samples of a frame (the reconstruct stage's input side): poses
//! wait a bounded time for their frame's hands, frames leave strictly in frame order.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use mimic_common::{HandLandmarks, PoseLandmarks};

/// A frame ready for reconstruction: its pose, its hands if they came in time, and when the
/// last of them arrived.
#[derive(Debug, Clone, Copy)]
pub struct Joined {
    pub pose: PoseLandmarks,
    pub hands: Option<HandLandmarks>,
    pub received_ns: u64,
}

struct Pending {
    pose: PoseLandmarks,
    received_ns: u64,
    deadline: Instant,
}

/// Joins poses with hands by frame id. Frames leave strictly in frame order (the goal mapper
/// holds state across frames, so order matters for exact replay); a pose whose hands have not
/// come by its deadline leaves without them; hands that come after their pose left are dropped.
pub struct Joiner {
    wait: Duration,
    max_pending: usize,
    poses: BTreeMap<u64, Pending>,
    hands: BTreeMap<u64, (HandLandmarks, u64)>,
    /// Highest frame id emitted.
    emitted: Option<u64>,
    /// Frame and stride of the latest hands: the hands stage works in frame order and skips
    /// frames only forward (it takes the newest frame when busy), so a pose of an earlier frame
    /// without hands will get none and need not wait; nor one before the next frame its stride
    /// makes due (`HandLandmarks::frame_stride`: it runs on every n-th frame when the CPU is short).
    latest_hands: Option<(u64, u32)>,
    late_hands: u64,
}

impl Joiner {
    /// Poses wait at most `wait` for their hands; at most `max_pending` wait at a time.
    pub fn new(wait: Duration, max_pending: usize) -> Self {
        Self {
            wait,
            max_pending,
            poses: BTreeMap::new(),
            hands: BTreeMap::new(),
            emitted: None,
            latest_hands: None,
            late_hands: 0,
        }
    }

    fn is_past(&self, frame_id: u64) -> bool {
        self.emitted.is_some_and(|e| frame_id <= e)
    }

    /// A pose received at `received_ns` (its deadline runs from `now`).
    pub fn push_pose(&mut self, pose: PoseLandmarks, received_ns: u64, now: Instant) {
        let id = pose.meta.frame_id;
        if self.is_past(id) {
            // A restarted source starts again at frame 0: begin a new run.
            self.emitted = None;
            self.latest_hands = None;
            self.hands.retain(|k, _| *k >= id);
        }
        self.poses.insert(id, Pending { pose, received_ns, deadline: now + self.wait });
    }

    /// A hand sample received at `received_ns`.
    pub fn push_hands(&mut self, hands: HandLandmarks, received_ns: u64) {
        let id = hands.meta.frame_id;
        self.latest_hands = Some((id, hands.frame_stride.max(1)));
        if self.is_past(id) && !self.poses.contains_key(&id) {
            self.late_hands += 1;
            return;
        }
        self.hands.insert(id, (hands, received_ns));
        // Hands whose pose never comes must not pile up.
        while self.hands.len() > 4 * self.max_pending.max(1) {
            self.hands.pop_first();
        }
    }

    /// Frames that may leave now, in order.
    pub fn ready(&mut self, now: Instant) -> Vec<Joined> {
        let mut out = Vec::new();
        while let Some((&id, first)) = self.poses.first_key_value() {
            let has_hands = self.hands.contains_key(&id);
            let hands_skipped_it =
                self.latest_hands.is_some_and(|(h, stride)| h > id || (id > h && id < h + stride as u64));
            let overdue =
                now >= first.deadline || self.poses.len() > self.max_pending || self.wait.is_zero() || hands_skipped_it;
            if !has_hands && !overdue {
                break;
            }
            let (_, pending) = self.poses.pop_first().expect("first exists");
            let hands = self.hands.remove(&id);
            let received_ns = hands.map_or(pending.received_ns, |(_, t)| t.max(pending.received_ns));
            out.push(Joined { pose: pending.pose, hands: hands.map(|(h, _)| h), received_ns });
            self.emitted = Some(id);
            self.hands.retain(|k, _| *k > id);
        }
        out
    }

    /// How long poses wait for their hands.
    pub fn wait(&self) -> Duration {
        self.wait
    }

    /// Hands that came after their pose had left (dropped).
    pub fn late_hands(&self) -> u64 {
        self.late_hands
    }

    /// Poses waiting for their hands.
    pub fn waiting(&self) -> usize {
        self.poses.len()
    }

    /// When the oldest waiting pose times out.
    pub fn next_deadline(&self) -> Option<Instant> {
        self.poses.first_key_value().map(|(_, p)| p.deadline)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(id: u64) -> PoseLandmarks {
        let mut p = PoseLandmarks::default();
        p.meta.frame_id = id;
        p
    }
    fn hands(id: u64) -> HandLandmarks {
        let mut h = HandLandmarks::default();
        h.meta.frame_id = id;
        h
    }

    #[test]
    fn pose_waits_for_its_hands_then_leaves_with_them() {
        let t0 = Instant::now();
        let mut j = Joiner::new(Duration::from_millis(40), 8);
        j.push_pose(pose(1), 10, t0);
        assert!(j.ready(t0).is_empty());
        j.push_hands(hands(1), 20);
        let out = j.ready(t0);
        assert_eq!(out.len(), 1);
        assert!(out[0].hands.is_some());
        assert_eq!(out[0].received_ns, 20);
    }

    #[test]
    fn missing_hands_time_out_and_order_is_kept() {
        let t0 = Instant::now();
        let mut j = Joiner::new(Duration::from_millis(40), 8);
        j.push_pose(pose(1), 10, t0);
        j.push_pose(pose(2), 11, t0);
        // No hands yet for either: both wait until their deadline, then leave in order.
        assert!(j.ready(t0 + Duration::from_millis(39)).is_empty());
        let out = j.ready(t0 + Duration::from_millis(41));
        assert_eq!(out.iter().map(|f| f.pose.meta.frame_id).collect::<Vec<_>>(), vec![1, 2]);
        assert!(out[0].hands.is_none() && out[1].hands.is_none());
        // Hands of an emitted frame are late and dropped.
        j.push_hands(hands(1), 13);
        assert_eq!(j.late_hands(), 1);
    }

    #[test]
    fn a_pose_whose_frame_the_hands_stage_skipped_leaves_at_once() {
        let t0 = Instant::now();
        let mut j = Joiner::new(Duration::from_millis(40), 8);
        j.push_pose(pose(1), 10, t0);
        j.push_pose(pose(2), 11, t0);
        assert!(j.ready(t0).is_empty(), "both wait for their hands");
        // The hands stage skipped frame 1 (busy) and delivered frame 2: no hands will come for 1.
        j.push_hands(hands(2), 12);
        let out = j.ready(t0);
        assert_eq!(out.iter().map(|f| f.pose.meta.frame_id).collect::<Vec<_>>(), vec![1, 2]);
        assert!(out[0].hands.is_none() && out[1].hands.is_some());
        // A restarted source (ids from 0 again) waits for its hands again.
        j.push_pose(pose(0), 20, t0);
        assert!(j.ready(t0).is_empty());
    }

    #[test]
    fn poses_between_the_hands_stages_strided_frames_do_not_wait() {
        let t0 = Instant::now();
        let mut j = Joiner::new(Duration::from_millis(40), 8);
        let mut h = hands(3);
        h.frame_stride = 3; // frames 4 and 5 are not due; 6 is
        j.push_hands(h, 10);
        j.push_pose(pose(3), 11, t0);
        for id in [4, 5, 6] {
            j.push_pose(pose(id), 12, t0);
        }
        let out = j.ready(t0);
        assert_eq!(out.iter().map(|f| f.pose.meta.frame_id).collect::<Vec<_>>(), vec![3, 4, 5], "6 waits");
        assert!(out[0].hands.is_some() && out[1].hands.is_none() && out[2].hands.is_none());
        assert!(j.ready(t0 + Duration::from_millis(39)).is_empty());
        j.push_hands(hands(6), 13);
        assert_eq!(j.ready(t0)[0].hands.map(|h| h.meta.frame_id), Some(6));
    }

    #[test]
    fn bounded_backlog_and_restarted_source() {
        let t0 = Instant::now();
        let mut j = Joiner::new(Duration::from_secs(10), 2);
        for id in 0..3 {
            j.push_pose(pose(id), 0, t0);
        }
        assert_eq!(j.ready(t0).len(), 1, "beyond max_pending the oldest leaves at once");
        let mut j = Joiner::new(Duration::ZERO, 2);
        j.push_pose(pose(5), 0, t0);
        assert_eq!(j.ready(t0).len(), 1);
        j.push_pose(pose(0), 0, t0); // source restarted at 0
        assert_eq!(j.ready(t0).len(), 1);
    }
}
