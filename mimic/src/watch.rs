//! What the launcher tells a person while the pipeline runs and when it ends: a warning when a
//! stage falls behind the source (which stage, by how much, what the shedding policy did), and
//! a summary at the end (frames in, goals out, the hand data behind the goals, calibration).
//! Pure logic over the samples the launcher takes off the pose, hands, goals and control
//! topics; the launcher does the subscribing.

use std::fmt;
use std::time::{Duration, Instant};

use mimic_common::{HandData, HandLandmarks, MotorGoals, PoseLandmarks};
use mimic_transport::{Stage, StageEvent, StageEventKind};

/// How long a window of observation is: long enough that one slow frame does not warn.
pub const WINDOW: Duration = Duration::from_secs(3);
/// A stage that produced for fewer of the source's frames than this share is behind.
const MIN_SHARE: f64 = 0.9;
/// Fewer new frames than this in a window say nothing (the source is slow or paused).
const MIN_FRAMES: u64 = 10;
/// Capture -> goal median above this is worth a warning (three frame periods at 30 fps).
const SLOW_P50_NS: u64 = 100_000_000;

#[derive(Debug, Default, Clone)]
struct Window {
    pose: u64,
    hands: u64,
    goals: u64,
    max_stride: u32,
    latency_ns: Vec<u64>,
    tracked: u64,
    none: u64,
}

/// The person's calibration as the reconstruct stage reported it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Calibration {
    /// No T-pose seen (or reconstruct not running).
    #[default]
    Never,
    Calibrated {
        frame_id: u64,
    },
    /// Calibrated, then the person left and it was cleared.
    Cleared {
        frame_id: u64,
    },
}

/// What a run did, for the closing lines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RunSummary {
    /// Frames the source published (its last frame id + 1), when known.
    pub frames_in: Option<u64>,
    pub goals_out: u64,
    pub fresh: u64,
    pub tracked: u64,
    pub none: u64,
    pub calibration: Calibration,
}

impl fmt::Display for RunSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.frames_in {
            Some(n) if n > 0 => write!(
                f,
                "{n} frames in, {} goals out ({:.0}%)",
                self.goals_out,
                100.0 * self.goals_out as f64 / n as f64
            )?,
            _ => write!(f, "{} goals out", self.goals_out)?,
        }
        write!(f, "; hand data behind the goals: {} fresh, {} tracked, {} none", self.fresh, self.tracked, self.none)?;
        match self.calibration {
            Calibration::Never => write!(f, "; not calibrated (no T-pose seen)"),
            Calibration::Calibrated { frame_id } => write!(f, "; calibrated on the T-pose at frame {frame_id}"),
            Calibration::Cleared { frame_id } => write!(f, "; calibration cleared at frame {frame_id} (person left)"),
        }
    }
}

/// Watches a run: feed it every sample taken, call [`RunWatch::tick`] often.
#[derive(Debug)]
pub struct RunWatch {
    window_start: Instant,
    /// Highest frame id seen on any topic, and where the window started counting.
    newest_frame: Option<u64>,
    window_first_frame: Option<u64>,
    window: Window,
    summary: RunSummary,
}

impl RunWatch {
    pub fn new(now: Instant) -> Self {
        Self {
            window_start: now,
            newest_frame: None,
            window_first_frame: None,
            window: Window::default(),
            summary: RunSummary::default(),
        }
    }

    fn saw_frame(&mut self, frame_id: u64) {
        self.newest_frame = Some(self.newest_frame.map_or(frame_id, |n| n.max(frame_id)));
        if self.window_first_frame.is_none() {
            self.window_first_frame = Some(frame_id);
        }
    }

    pub fn pose(&mut self, pose: &PoseLandmarks) {
        self.saw_frame(pose.meta.frame_id);
        self.window.pose += 1;
    }

    pub fn hands(&mut self, hands: &HandLandmarks) {
        self.saw_frame(hands.meta.frame_id);
        self.window.hands += 1;
        self.window.max_stride = self.window.max_stride.max(hands.frame_stride.max(1));
    }

    pub fn goals(&mut self, goals: &MotorGoals) {
        self.saw_frame(goals.meta.frame_id);
        self.window.goals += 1;
        self.window.latency_ns.push(goals.meta.published_ns.saturating_sub(goals.meta.capture_ns));
        self.summary.goals_out += 1;
        match goals.goals.iter().map(|g| g.hand_data()).max().unwrap_or(HandData::None) {
            HandData::Fresh => self.summary.fresh += 1,
            HandData::Tracked => {
                self.summary.tracked += 1;
                self.window.tracked += 1;
            }
            HandData::None => {
                self.summary.none += 1;
                self.window.none += 1;
            }
        }
    }

    pub fn control(&mut self, ev: &StageEvent) {
        let (Some(stage), Some(kind)) = (ev.stage(), ev.kind()) else { return };
        match (stage, kind) {
            (Stage::Reconstruct, StageEventKind::Calibrated) => {
                self.summary.calibration = Calibration::Calibrated { frame_id: ev.meta.frame_id }
            }
            (Stage::Reconstruct, StageEventKind::CalibrationCleared) => {
                self.summary.calibration = Calibration::Cleared { frame_id: ev.meta.frame_id }
            }
            (Stage::Capture | Stage::Replay, StageEventKind::EndOfStream) => {
                self.summary.frames_in = Some(ev.meta.frame_id + 1)
            }
            _ => {}
        }
    }

    /// Closes the window once [`WINDOW`] has passed: what fell behind in it, one line each.
    pub fn tick(&mut self, now: Instant) -> Vec<String> {
        if now.duration_since(self.window_start) < WINDOW {
            return Vec::new();
        }
        let window = std::mem::take(&mut self.window);
        let secs = now.duration_since(self.window_start).as_secs_f64();
        self.window_start = now;
        let (Some(first), Some(newest)) = (self.window_first_frame, self.newest_frame) else { return Vec::new() };
        self.window_first_frame = None;
        let frames = newest - first + 1;
        if frames < MIN_FRAMES {
            return Vec::new();
        }
        let mut out = Vec::new();
        let share = |n: u64| n as f64 / frames as f64;
        let behind = |stage: &str, n: u64, what: &str| {
            format!("{stage} is behind: {what} for {n} of the source's {frames} frames in the last {secs:.0} s")
        };
        if window.pose > 0 && share(window.pose) < MIN_SHARE {
            out.push(behind("pose", window.pose, "landmarks") + " (it takes the newest frame when busy)");
        }
        if window.max_stride > 1 {
            out.push(format!(
                "hands is short of CPU: its models ran on every {} frame (hands.toml max_frame_stride); \
                 {} of {} goals used hands carried from an earlier frame",
                nth(window.max_stride),
                window.tracked,
                window.goals
            ));
        } else if window.hands > 0 && share(window.hands) < MIN_SHARE {
            out.push(behind("hands", window.hands, "hands"));
        }
        if window.goals > 0 && share(window.goals) < MIN_SHARE {
            out.push(behind("the pipeline", window.goals, "goals"));
        }
        let mut latency = window.latency_ns;
        latency.sort_unstable();
        if let Some(&p50) = latency.get(latency.len() / 2) {
            if p50 > SLOW_P50_NS {
                out.push(format!(
                    "capture -> goal p50 {:.0} ms in the last {secs:.0} s: the goals lag the camera",
                    p50 as f64 / 1e6
                ));
            }
        }
        out
    }

    pub fn summary(&self) -> RunSummary {
        let mut s = self.summary;
        if s.frames_in.is_none() {
            s.frames_in = self.newest_frame.map(|n| n + 1);
        }
        s
    }
}

/// "2nd", "3rd", "4th" ...
fn nth(n: u32) -> String {
    match n {
        2 => "2nd".into(),
        3 => "3rd".into(),
        n => format!("{n}th"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::{MotorGoal, SampleMeta};

    const FRAME_NS: u64 = 33_333_333;

    fn meta(frame_id: u64, latency_ms: u64) -> SampleMeta {
        let capture_ns = frame_id * FRAME_NS;
        SampleMeta { frame_id, capture_ns, published_ns: capture_ns + latency_ms * 1_000_000, ..Default::default() }
    }

    fn goals(frame_id: u64, hand_data: HandData, latency_ms: u64) -> MotorGoals {
        let goal = MotorGoal { hand_data: hand_data as u8, ..Default::default() };
        MotorGoals { meta: meta(frame_id, latency_ms), goals: [goal; 12] }
    }

    #[test]
    fn a_run_that_keeps_up_warns_of_nothing_and_sums_up() {
        let t0 = Instant::now();
        let mut w = RunWatch::new(t0);
        for id in 0..90 {
            w.pose(&PoseLandmarks { meta: meta(id, 10), ..Default::default() });
            w.hands(&HandLandmarks { meta: meta(id, 12), frame_stride: 1, ..Default::default() });
            w.goals(&goals(id, if id < 80 { HandData::Fresh } else { HandData::None }, 20));
        }
        assert!(w.tick(t0 + Duration::from_secs(1)).is_empty(), "the window is still open");
        assert!(w.tick(t0 + WINDOW).is_empty());
        w.control(&StageEvent::new(Stage::Reconstruct, StageEventKind::Calibrated, 12));
        let s = w.summary();
        assert_eq!((s.frames_in, s.goals_out, s.fresh, s.tracked, s.none), (Some(90), 90, 80, 0, 10));
        assert_eq!(
            s.to_string(),
            "90 frames in, 90 goals out (100%); hand data behind the goals: 80 fresh, 0 tracked, 10 none; \
             calibrated on the T-pose at frame 12"
        );
    }

    #[test]
    fn a_stage_that_falls_behind_is_named_with_its_share_and_the_policy() {
        let t0 = Instant::now();
        let mut w = RunWatch::new(t0);
        for id in 0..90 {
            if id % 2 == 0 {
                w.pose(&PoseLandmarks { meta: meta(id, 40), ..Default::default() });
            }
            if id % 3 == 0 {
                w.hands(&HandLandmarks { meta: meta(id, 50), frame_stride: 3, ..Default::default() });
            }
            if id % 2 == 0 {
                let data = if id % 3 == 0 { HandData::Fresh } else { HandData::Tracked };
                w.goals(&goals(id, data, 140));
            }
        }
        let warnings = w.tick(t0 + WINDOW);
        assert_eq!(warnings.len(), 4, "{warnings:?}");
        assert!(warnings[0].starts_with("pose is behind: landmarks for 45 of the source's 89 frames"), "{warnings:?}");
        assert!(warnings[1].contains("every 3rd frame (") && warnings[1].contains("30 of 45 goals"), "{warnings:?}");
        assert!(warnings[2].contains("goals for 45 of the source's 89 frames"), "{warnings:?}");
        assert!(warnings[3].contains("p50 140 ms"), "{warnings:?}");
        w.control(&StageEvent::new(Stage::Capture, StageEventKind::EndOfStream, 99));
        assert!(w.summary().to_string().starts_with("100 frames in, 45 goals out (45%)"));
        assert!(w.summary().to_string().ends_with("not calibrated (no T-pose seen)"));
    }
}
