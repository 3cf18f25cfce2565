//! The reconstruct stage's loop as library code, behind a small port: poses and hands in
//! ([`ReconstructPort::next_pose`], [`ReconstructPort::next_hands`]), angles and motor goals out,
//! and the person's calibration as it changes ([`ReconstructPort::calibration`]).
//! The `mimic-reconstruct` binary implements the port with the transport (subscribers, publishers,
//! the end-of-stream watch, a wait set); the tests below implement it in process.
//!
//! Per frame, in frame order ([`Joiner`]): the stream reconstruction (the improved method's
//! temporal depth-sign consistency and T-pose calibration, timed by capture stamps so that a
//! replay with shifted stamps reconstructs identically), the angle filter (`[filter]`; a
//! pass-through when off), the goal mapper (which holds each joint's previous goal).

use std::time::{Duration, Instant};

use mimic_common::clock::monotonic_ns;
use mimic_common::port::Wake;
use mimic_common::{ArmAngles, HandData, HandLandmarks, MotorGoals, PoseLandmarks};
use mimic_nico::NicoConfig;

use crate::filter::AngleFilter;
use crate::hand_carry::HandCarry;
use crate::improved::CalibrationEvent;
use crate::join::{Joined, Joiner};
use crate::mapping::{GoalMapper, MissingJoint};
use crate::{ReconstructConfig, ReconstructOptions, StreamReconstructor};

/// Longest the loop waits for input before it looks again (end of stream, shutdown).
const MAX_WAIT: Duration = Duration::from_millis(200);

/// What the reconstruct stage's loop takes from and gives to the pipeline.
pub trait ReconstructPort {
    type Error;
    /// Blocks until an input may have arrived, `timeout` passed, or the stage is to stop.
    fn wait(&mut self, timeout: Duration) -> Result<Wake, Self::Error>;
    /// The next queued hand sample, if any.
    fn next_hands(&mut self) -> Result<Option<HandLandmarks>, Self::Error>;
    /// The next queued pose, if any.
    fn next_pose(&mut self) -> Result<Option<PoseLandmarks>, Self::Error>;
    /// Publishes a frame's angles; returns their publish stamp.
    fn publish_angles(&mut self, angles: &ArmAngles) -> Result<u64, Self::Error>;
    /// Publishes a frame's motor goals.
    fn publish_goals(&mut self, goals: &MotorGoals) -> Result<(), Self::Error>;
    /// Frame `frame_id` calibrated the stream on the person's T-pose, or the calibration was
    /// forgotten (the person was gone): announced on the control topic, where the live viewer
    /// and recordings see it.
    fn calibration(&mut self, frame_id: u64, event: &CalibrationEvent) -> Result<(), Self::Error>;
    /// The outputs of frame `frame_id` are out (a finite source's last frame drains the stage).
    fn frame_done(&mut self, frame_id: u64) -> Result<(), Self::Error>;
    /// A wait timed out and no frame was ready.
    fn idle(&mut self) -> Result<(), Self::Error>;
}

/// Counts of a [`ReconstructStage::run`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StageSummary {
    /// Frames whose angles and goals were published.
    pub frames: u64,
    /// Hand samples that came after their pose had left (dropped).
    pub late_hands: u64,
    /// Published frames by the hand data behind them.
    pub hand_data: HandDataCounts,
}

/// The reconstruct stage: joiner, stream reconstruction, filter and goal mapper.
pub struct ReconstructStage {
    options: ReconstructOptions,
    stream: StreamReconstructor,
    filter: AngleFilter,
    mapper: GoalMapper,
    joiner: Joiner,
    carry: HandCarry,
    max_carried_hands_age_ns: u64,
    hand_data: HandDataCounts,
}

/// Frames by the hand data behind their angles (the freshest of either arm).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HandDataCounts {
    /// Hands measured on the frame itself.
    pub fresh: u64,
    /// Hands of an earlier frame carried forward with the pose's wrists.
    pub tracked: u64,
    /// No hands: wrist and forearm from the pose alone.
    pub none: u64,
}

impl ReconstructStage {
    /// The stage as `cfg` (config/reconstruct.toml) and `nico` say; a pose waits at most
    /// `hands_wait` for its hands, at most `max_pending_frames` poses wait at a time.
    pub fn new(
        cfg: &ReconstructConfig,
        nico: &NicoConfig,
        hands_wait: Duration,
        max_pending_frames: usize,
    ) -> Result<Self, MissingJoint> {
        Ok(Self {
            options: cfg.options(),
            stream: StreamReconstructor::from_config(cfg),
            filter: AngleFilter::new(cfg.filter),
            mapper: GoalMapper::new(nico)?,
            joiner: Joiner::new(hands_wait, max_pending_frames),
            carry: HandCarry::new(),
            max_carried_hands_age_ns: cfg.join.max_carried_hands_age_ms * 1_000_000,
            hand_data: HandDataCounts::default(),
        })
    }

    /// How long a pose waits for its hands.
    pub fn hands_wait(&self) -> Duration {
        self.joiner.wait()
    }

    /// Runs until the port says stop ([`Wake::Shutdown`]) or fails.
    pub fn run<P: ReconstructPort>(&mut self, port: &mut P) -> Result<StageSummary, P::Error> {
        let mut frames = 0u64;
        loop {
            let timeout = self
                .joiner
                .next_deadline()
                .map(|d| d.saturating_duration_since(Instant::now()))
                .unwrap_or(MAX_WAIT)
                .min(MAX_WAIT);
            let wake = port.wait(timeout)?;
            if wake == Wake::Shutdown {
                break;
            }
            // Hands first: a pose that arrives in this same wake-up then finds its hands at once.
            while let Some(h) = port.next_hands()? {
                self.joiner.push_hands(h, monotonic_ns());
            }
            while let Some(p) = port.next_pose()? {
                self.joiner.push_pose(p, monotonic_ns(), Instant::now());
            }
            while let Some(h) = port.next_hands()? {
                self.joiner.push_hands(h, monotonic_ns());
            }
            let ready = self.joiner.ready(Instant::now());
            // Idle only with no pose waiting: a pose waiting for slow hands is work in progress.
            if ready.is_empty() && wake == Wake::Timeout && self.joiner.waiting() == 0 {
                port.idle()?;
            }
            for joined in ready {
                let goals = self.frame(&joined, port)?;
                port.publish_goals(&goals)?;
                frames += 1;
                port.frame_done(joined.pose.meta.frame_id)?;
            }
        }
        Ok(StageSummary { frames, late_hands: self.joiner.late_hands(), hand_data: self.hand_data })
    }

    /// One joined frame through the port: its calibration change (if any), its angles, then the
    /// goals to publish.
    fn frame<P: ReconstructPort>(&mut self, joined: &Joined, port: &mut P) -> Result<MotorGoals, P::Error> {
        let frame_id = joined.pose.meta.frame_id;
        let FrameOutput { mut angles, mut goals, calibration } =
            self.process_frame(&joined.pose, joined.hands.as_ref(), joined.received_ns);
        if let Some(event) = &calibration {
            port.calibration(frame_id, event)?;
        }
        angles.meta.published_ns = port.publish_angles(&angles)?;
        goals.meta.published_ns = angles.meta.published_ns;
        Ok(goals)
    }

    /// One frame, given in frame order: its pose and its own hands if it has them (else the
    /// last measured ones carried with the pose, within `join.max_carried_hands_age_ms`),
    /// through the stream reconstruction (T-pose calibration, sign tracking), the angle filter
    /// and the goal mapper, all in the frame's media time. What the service does with each
    /// joined frame, so that offline work on landmark records (`mimic angles --stream`) gives
    /// the pipeline's angles. `received_ns` stamps the outputs.
    pub fn process_frame(
        &mut self,
        pose: &PoseLandmarks,
        own_hands: Option<&HandLandmarks>,
        received_ns: u64,
    ) -> FrameOutput {
        let frame_id = pose.meta.frame_id;
        let (hands, hand_age_frames) = match own_hands {
            Some(h) => {
                self.carry.measured(h, pose);
                (Some(*h), 0)
            }
            None if self.max_carried_hands_age_ns > 0 => {
                match self.carry.carry_to(pose, self.max_carried_hands_age_ns) {
                    Some(c) => (Some(c.hands), c.age_frames),
                    None => (None, 0),
                }
            }
            None => (None, 0),
        };
        let (mut angles, calibration) = self.stream.reconstruct_with_events(pose, hands.as_ref(), &self.options);
        for arm in angles.arms.iter_mut() {
            arm.hand_age_frames = hand_age_frames;
        }
        match &calibration {
            Some(CalibrationEvent::Calibrated(c)) => tracing::info!(
                frame = frame_id,
                shoulder_drop_per_torso = c.shoulder_drop_per_torso,
                "calibrated on the person's T-pose"
            ),
            Some(CalibrationEvent::Forgotten) => tracing::info!(frame = frame_id, "person gone: calibration cleared"),
            None => {}
        }
        angles.meta = pose.meta;
        let mut angles = self.filter.apply(&angles);
        match angles.hand_data() {
            HandData::Fresh => self.hand_data.fresh += 1,
            HandData::Tracked => self.hand_data.tracked += 1,
            HandData::None => self.hand_data.none += 1,
        }
        angles.meta.received_ns = received_ns;
        angles.meta.published_ns = 0;
        let mut goals = self.mapper.map(&angles);
        goals.meta.received_ns = received_ns;
        FrameOutput { angles, goals, calibration }
    }

    /// Frames by the hand data behind them, so far.
    pub fn hand_data(&self) -> HandDataCounts {
        self.hand_data
    }
}

/// What the stage makes of one frame ([`ReconstructStage::process_frame`]).
#[derive(Debug, Clone)]
pub struct FrameOutput {
    pub angles: ArmAngles,
    pub goals: MotorGoals,
    /// The calibration changed on this frame (calibrated on the T-pose, or forgotten).
    pub calibration: Option<CalibrationEvent>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;

    use mimic_common::landmarks_jsonl::read_records;
    use mimic_common::{ArmJoint, SampleMeta};

    /// What the pipeline delivers at one wake-up: samples, or nothing (time passes).
    enum Step {
        Deliver(Vec<PoseLandmarks>, Vec<HandLandmarks>),
        Quiet,
    }

    /// An in-process port: each wait takes the next step of a script; the outputs are kept.
    #[derive(Default)]
    struct ScriptedPort {
        script: VecDeque<Step>,
        poses: VecDeque<PoseLandmarks>,
        hands: VecDeque<HandLandmarks>,
        angles: Vec<ArmAngles>,
        goals: Vec<MotorGoals>,
        done: Vec<u64>,
        idles: usize,
        /// (frame id, calibrated) per calibration change.
        calibrations: Vec<(u64, bool)>,
    }

    impl ReconstructPort for ScriptedPort {
        type Error = std::convert::Infallible;
        fn wait(&mut self, timeout: Duration) -> Result<Wake, Self::Error> {
            Ok(match self.script.pop_front() {
                None => Wake::Shutdown,
                Some(Step::Deliver(p, h)) => {
                    self.poses.extend(p);
                    self.hands.extend(h);
                    Wake::Notified
                }
                Some(Step::Quiet) => {
                    std::thread::sleep(timeout);
                    Wake::Timeout
                }
            })
        }
        fn next_hands(&mut self) -> Result<Option<HandLandmarks>, Self::Error> {
            Ok(self.hands.pop_front())
        }
        fn next_pose(&mut self) -> Result<Option<PoseLandmarks>, Self::Error> {
            Ok(self.poses.pop_front())
        }
        /// Stamps the sample as the transport does (the stamp is the publish time).
        fn publish_angles(&mut self, angles: &ArmAngles) -> Result<u64, Self::Error> {
            let stamp = 1_001 + self.angles.len() as u64;
            self.angles.push(ArmAngles { meta: SampleMeta { published_ns: stamp, ..angles.meta }, ..*angles });
            Ok(stamp)
        }
        fn publish_goals(&mut self, goals: &MotorGoals) -> Result<(), Self::Error> {
            self.goals.push(*goals);
            Ok(())
        }
        fn calibration(&mut self, frame_id: u64, event: &CalibrationEvent) -> Result<(), Self::Error> {
            self.calibrations.push((frame_id, matches!(event, CalibrationEvent::Calibrated(_))));
            Ok(())
        }
        fn frame_done(&mut self, frame_id: u64) -> Result<(), Self::Error> {
            self.done.push(frame_id);
            Ok(())
        }
        fn idle(&mut self) -> Result<(), Self::Error> {
            self.idles += 1;
            Ok(())
        }
    }

    /// The bundled gesture's first `n` records as the pose and hands stages would publish them.
    fn gesture(n: usize) -> Vec<(PoseLandmarks, HandLandmarks)> {
        let path = mimic_common::config::repo_root().join("samples/gesture/mediapipe_reference_video.jsonl");
        read_records(&path)
            .unwrap()
            .iter()
            .take(n)
            .enumerate()
            .map(|(i, r)| {
                let (mut p, mut h) = (r.pose_landmarks().unwrap(), r.hand_landmarks().unwrap());
                for meta in [&mut p.meta, &mut h.meta] {
                    meta.frame_id = i as u64;
                    meta.capture_ns = 1_000_000_000 + i as u64 * 33_333_333;
                    meta.media_ns = meta.capture_ns;
                }
                (p, h)
            })
            .collect()
    }

    fn stage(hands_wait: Duration) -> ReconstructStage {
        let cfg = ReconstructConfig::load_default().unwrap();
        ReconstructStage::new(&cfg, &NicoConfig::load_default().unwrap(), hands_wait, 8).unwrap()
    }

    /// Every angle of a sample as bits (NaN = invalid compares equal to itself).
    fn bits(a: &ArmAngles) -> Vec<Option<u32>> {
        a.arms.iter().flat_map(|arm| ArmJoint::ALL.map(|j| arm.get_rad(j).map(f32::to_bits))).collect()
    }

    #[test]
    fn frames_leave_in_order_with_their_hands_as_the_library_reconstructs_them() {
        let frames = gesture(4);
        let (p, h): (Vec<_>, Vec<_>) = frames.iter().copied().unzip();
        // Frame 0 complete; frame 1's pose before its hands; frame 2's hands never come (the
        // hands stage skipped it: frame 3's hands let it go at once); frame 3 last.
        let script = VecDeque::from([
            Step::Deliver(vec![p[0]], vec![h[0]]),
            Step::Deliver(vec![p[1]], vec![]),
            Step::Deliver(vec![], vec![h[1]]),
            Step::Deliver(vec![p[2]], vec![]),
            Step::Deliver(vec![p[3]], vec![h[3]]),
        ]);
        let mut port = ScriptedPort { script, ..ScriptedPort::default() };
        let summary = stage(Duration::from_secs(10)).run(&mut port).unwrap();
        let hand_data = HandDataCounts { fresh: 3, tracked: 1, none: 0 };
        assert_eq!(summary, StageSummary { frames: 4, late_hands: 0, hand_data });
        assert_eq!(port.done, vec![0, 1, 2, 3]);

        // The same frames through the library directly: the same angles and goals, bit for bit.
        // Frame 2 takes frame 1's hands carried with its pose, one frame old.
        let cfg = ReconstructConfig::load_default().unwrap();
        let mut carry = HandCarry::new();
        carry.measured(&h[1], &p[1]);
        let carried = carry.carry_to(&p[2], cfg.join.max_carried_hands_age_ms * 1_000_000).unwrap();
        assert_eq!(carried.age_frames, 1);
        let mut stream = StreamReconstructor::from_config(&cfg);
        let mut filter = AngleFilter::new(cfg.filter);
        let mut mapper = GoalMapper::new(&NicoConfig::load_default().unwrap()).unwrap();
        let joined = [(p[0], h[0], 0), (p[1], h[1], 0), (p[2], carried.hands, 1), (p[3], h[3], 0)];
        for (k, (pose, hands, age)) in joined.iter().enumerate() {
            let mut want = stream.reconstruct(pose, Some(hands), &cfg.options());
            want.meta = pose.meta;
            for arm in want.arms.iter_mut() {
                arm.hand_age_frames = *age;
            }
            let want = filter.apply(&want);
            let got = &port.angles[k];
            assert_eq!(bits(got), bits(&want), "frame {k}");
            assert_eq!(got.hand_data(), if *age == 0 { HandData::Fresh } else { HandData::Tracked }, "frame {k}");
            assert_eq!(got.meta.frame_id, k as u64);
            assert_eq!(got.meta.capture_ns, pose.meta.capture_ns);
            let goals = mapper.map(&want);
            assert_eq!(port.goals[k].goals, goals.goals, "frame {k}");
            assert_eq!(port.goals[k].meta.frame_id, k as u64);
        }
        // Without carrying, frame 2 would have used the pose alone: other angles.
        assert_ne!(bits(&port.angles[2]), bits(&stream.reconstruct(&p[2], None, &cfg.options())));
    }

    #[test]
    fn a_pose_whose_hands_never_come_leaves_after_the_wait_and_quiet_waits_report_idle() {
        let frames = gesture(2);
        let script = VecDeque::from([
            Step::Deliver(vec![frames[0].0], vec![]),
            Step::Quiet,                              // the wait runs out: frame 0 leaves without hands
            Step::Quiet,                              // nothing pending: idle
            Step::Deliver(vec![], vec![frames[0].1]), // too late: dropped
        ]);
        let mut port = ScriptedPort { script, ..ScriptedPort::default() };
        let summary = stage(Duration::from_millis(20)).run(&mut port).unwrap();
        let hand_data = HandDataCounts { fresh: 0, tracked: 0, none: 1 };
        assert_eq!(summary, StageSummary { frames: 1, late_hands: 1, hand_data });
        assert_eq!(port.done, vec![0]);
        assert_eq!(port.idles, 1);
        let (angles, goals) = (&port.angles[0].meta, &port.goals[0].meta);
        assert_eq!((angles.frame_id, angles.published_ns), (0, 1_001));
        // The goals derive from the angles: same frame, capture and received stamps.
        assert_eq!((goals.frame_id, goals.capture_ns, goals.received_ns), (0, angles.capture_ns, angles.received_ns));
        assert!(angles.received_ns > 0);
    }

    /// Three T-pose frames calibrate the stream, a person gone for `forget_after_s` clears it:
    /// both changes leave through the port at the frame that made them, once each, and every
    /// frame still gets its angles and goals.
    #[test]
    fn calibration_changes_leave_through_the_port_at_their_frame() {
        use crate::config::CalibrationConfig;
        use crate::forward::{synthesize, ArmTarget, BodyModel, Placement};
        const FRAME_NS: u64 = 33_333_333;
        let mut cfg = ReconstructConfig::load_default().unwrap();
        cfg.calibration = CalibrationConfig { t_pose_frames: 3, forget_after_s: 1.0 };
        let t_pose = ArmTarget::table_row(1).unwrap();
        let person = synthesize(&t_pose, &t_pose, &BodyModel::default(), &Placement::default()).unwrap();
        let stamped = |frame_id: u64, capture_ns: u64| SampleMeta {
            frame_id,
            capture_ns,
            media_ns: capture_ns,
            ..SampleMeta::default()
        };
        // Frames 0-3 show the T-pose; then nobody, half a second (4) and a second (5) after the
        // last sighting.
        let mut script = VecDeque::new();
        for i in 0..6u64 {
            let capture_ns = match i {
                0..=3 => i * FRAME_NS,
                4 => 3 * FRAME_NS + 500_000_000,
                _ => 3 * FRAME_NS + 1_000_000_000,
            };
            let (mut pose, mut hands) =
                if i < 4 { (person.pose, person.hands) } else { (PoseLandmarks::default(), HandLandmarks::default()) };
            pose.meta = stamped(i, capture_ns);
            hands.meta = stamped(i, capture_ns);
            script.push_back(Step::Deliver(vec![pose], vec![hands]));
        }
        let mut port = ScriptedPort { script, ..ScriptedPort::default() };
        let mut stage =
            ReconstructStage::new(&cfg, &NicoConfig::load_default().unwrap(), Duration::from_secs(10), 8).unwrap();
        let summary = stage.run(&mut port).unwrap();
        assert_eq!(summary.frames, 6);
        assert_eq!(port.calibrations, vec![(2, true), (5, false)]);
        assert_eq!(port.goals.iter().map(|g| g.meta.frame_id).collect::<Vec<_>>(), vec![0, 1, 2, 3, 4, 5]);
    }
}
