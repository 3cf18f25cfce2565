//! `/pipeline/status`: what the pipeline did over the last seconds, from the samples' own stamps
//! (per stage: rate, frame-id gaps, latency in the stage and since capture; end to end capture
//! -> goal), the person's calibration, the robot's mode and servo faults, and the viewer's own
//! clients, drops, bytes and CPU.

use std::collections::{BTreeMap, VecDeque};

use mimic_common::{fault, robot_mode, FrameHeader, NicoJoint, RobotState, SampleMeta};
use mimic_recorder::AnySample;
use mimic_transport::{Stage, StageEventKind};
use serde_json::{json, Value};

use crate::hub::ClientStats;
use crate::queue::QueueCounters;

/// The status channel's topic.
pub const STATUS_TOPIC: &str = "/pipeline/status";

/// The pipeline's stages as the status names them, with the topic each is seen on.
const STAGES: [(&str, &str); 6] = [
    ("capture", "frames"),
    ("pose", "pose"),
    ("hands", "hands"),
    ("reconstruct", "goals"),
    ("motors", "robot_state"),
    ("angles", "angles"),
];

#[derive(Debug, Clone, Copy)]
struct Seen {
    at_ns: u64,
    in_stage_ns: u64,
    since_capture_ns: u64,
}

#[derive(Debug, Default)]
struct StageWindow {
    seen: VecDeque<Seen>,
    /// Frame ids missing between consecutive samples, with when the later one came.
    gaps: VecDeque<(u64, u64)>,
    last_frame_id: Option<u64>,
    total: u64,
    total_gaps: u64,
}

impl StageWindow {
    fn observe(&mut self, meta: &SampleMeta, now_ns: u64, count_gaps: bool) {
        self.total += 1;
        self.seen.push_back(Seen {
            at_ns: now_ns,
            in_stage_ns: meta.published_ns.saturating_sub(meta.received_ns),
            since_capture_ns: meta.published_ns.saturating_sub(meta.capture_ns),
        });
        if count_gaps {
            if let Some(prev) = self.last_frame_id {
                if meta.frame_id > prev + 1 {
                    let missing = meta.frame_id - prev - 1;
                    self.gaps.push_back((now_ns, missing));
                    self.total_gaps += missing;
                }
            }
            self.last_frame_id = Some(meta.frame_id);
        }
    }

    fn prune(&mut self, since_ns: u64) {
        while self.seen.front().is_some_and(|s| s.at_ns < since_ns) {
            self.seen.pop_front();
        }
        while self.gaps.front().is_some_and(|g| g.0 < since_ns) {
            self.gaps.pop_front();
        }
    }
}

/// Percentiles (nearest rank) of `ns` values, in milliseconds.
fn percentiles_ms(mut ns: Vec<u64>) -> Value {
    if ns.is_empty() {
        return Value::Null;
    }
    ns.sort_unstable();
    let at = |q: f64| ns[((ns.len() - 1) as f64 * q).round() as usize] as f64 / 1e6;
    json!({"p50": at(0.5), "p95": at(0.95), "max": at(1.0)})
}

/// The viewer's own numbers for a status message.
#[derive(Debug, Clone, Default)]
pub struct ViewerSnapshot {
    pub clients: Vec<ClientStats>,
    /// Summed over every client since the start.
    pub totals: QueueCounters,
    pub images_sent: u64,
    /// CPU time (user + system) of the viewer process since it started.
    pub cpu_ns: u64,
}

/// Aggregates what the viewer receives into status messages.
pub struct StatusTracker {
    window_ns: u64,
    stages: BTreeMap<&'static str, StageWindow>,
    end_to_end: VecDeque<(u64, u64)>,
    calibrated: Option<bool>,
    robot: Option<RobotState>,
    last_any_ns: Option<u64>,
    /// The previous snapshot's time, viewer numbers and frame count, for rates.
    previous: Option<(u64, ViewerSnapshot, u64)>,
    frames_total: u64,
}

impl StatusTracker {
    pub fn new(window_ns: u64) -> Self {
        Self {
            window_ns,
            stages: STAGES.iter().map(|(name, _)| (*name, StageWindow::default())).collect(),
            end_to_end: VecDeque::new(),
            calibrated: None,
            robot: None,
            last_any_ns: None,
            previous: None,
            frames_total: 0,
        }
    }

    fn stage(&mut self, name: &'static str) -> &mut StageWindow {
        self.stages.entry(name).or_default()
    }

    pub fn observe_frame(&mut self, header: &FrameHeader, now_ns: u64) {
        self.last_any_ns = Some(now_ns);
        self.frames_total += 1;
        // Capture's "stage" is from the capture stamp to its publish.
        let meta = SampleMeta { received_ns: header.capture_ns, ..header.meta() };
        self.stage("capture").observe(&meta, now_ns, true);
    }

    pub fn observe(&mut self, sample: &AnySample, now_ns: u64) {
        let meta = sample.meta();
        match sample {
            AnySample::Frame(h) => return self.observe_frame(h, now_ns),
            AnySample::Pose(_) => self.stage("pose").observe(&meta, now_ns, true),
            AnySample::Hands(_) => self.stage("hands").observe(&meta, now_ns, true),
            AnySample::Angles(_) => self.stage("angles").observe(&meta, now_ns, true),
            AnySample::Goals(_) => {
                self.stage("reconstruct").observe(&meta, now_ns, true);
                self.end_to_end.push_back((now_ns, meta.published_ns.saturating_sub(meta.capture_ns)));
            }
            AnySample::RobotState(s) => {
                // The robot state follows the control cycle, not frames: no gaps to count.
                self.stage("motors").observe(&meta, now_ns, false);
                self.robot = Some(*s);
            }
            AnySample::Control(ev) => {
                // The reconstruct stage starts uncalibrated and says when that changes.
                if ev.stage() == Some(Stage::Reconstruct) {
                    match ev.kind() {
                        Some(StageEventKind::Ready | StageEventKind::CalibrationCleared) => {
                            self.calibrated = Some(false)
                        }
                        Some(StageEventKind::Calibrated) => self.calibrated = Some(true),
                        _ => {}
                    }
                }
                return;
            }
            // A bridge's receipt says how an imported sample travelled; the sample itself is
            // what the status counts.
            AnySample::Bridge(_) => return,
        }
        self.last_any_ns = Some(now_ns);
    }

    /// When the last sample of any topic came (None: never).
    pub fn last_sample_ns(&self) -> Option<u64> {
        self.last_any_ns
    }

    /// The status message at `now_ns`, and the window moved on.
    pub fn snapshot(&mut self, now_ns: u64, domain: &str, waiting: bool, viewer: ViewerSnapshot) -> Value {
        let since = now_ns.saturating_sub(self.window_ns);
        let window_s = self.window_ns as f64 / 1e9;
        let mut stages = serde_json::Map::new();
        for (name, topic) in STAGES {
            let w = self.stage(name);
            w.prune(since);
            let in_stage: Vec<u64> = w.seen.iter().map(|s| s.in_stage_ns).collect();
            let since_capture: Vec<u64> = w.seen.iter().map(|s| s.since_capture_ns).collect();
            stages.insert(
                name.to_string(),
                json!({
                    "topic": topic,
                    "fps": w.seen.len() as f64 / window_s,
                    "gaps": w.gaps.iter().map(|g| g.1).sum::<u64>(),
                    "total": w.total,
                    "total_gaps": w.total_gaps,
                    "last_frame_id": w.last_frame_id,
                    "in_stage_ms": percentiles_ms(in_stage),
                    "since_capture_ms": percentiles_ms(since_capture),
                }),
            );
        }
        while self.end_to_end.front().is_some_and(|e| e.0 < since) {
            self.end_to_end.pop_front();
        }
        let end_to_end = percentiles_ms(self.end_to_end.iter().map(|e| e.1).collect());
        let robot = self.robot.as_ref().map(robot_json).unwrap_or(Value::Null);
        let viewer_json = self.viewer_json(now_ns, &viewer);
        self.previous = Some((now_ns, viewer, self.frames_total));
        json!({
            "domain": domain,
            "pipeline": if waiting { "waiting: no samples from a pipeline in this domain" } else { "running" },
            "window_s": window_s,
            "stages": stages,
            "capture_to_goal_ms": end_to_end,
            "calibrated": self.calibrated,
            "robot": robot,
            "viewer": viewer_json,
        })
    }

    fn viewer_json(&self, now_ns: u64, v: &ViewerSnapshot) -> Value {
        let (bytes_per_s, cpu_ms_per_frame, cpu_pct) = match &self.previous {
            Some((t, prev, prev_frames)) if now_ns > *t => {
                let dt_s = (now_ns - t) as f64 / 1e9;
                let cpu_ms = v.cpu_ns.saturating_sub(prev.cpu_ns) as f64 / 1e6;
                let frames = self.frames_total.saturating_sub(*prev_frames) as f64;
                (
                    Some(v.totals.sent_bytes.saturating_sub(prev.totals.sent_bytes) as f64 / dt_s),
                    (frames > 0.0).then(|| cpu_ms / frames),
                    Some(cpu_ms / 10.0 / dt_s),
                )
            }
            _ => (None, None, None),
        };
        json!({
            "clients": v.clients,
            "client_count": v.clients.len(),
            "dropped_total": v.totals.dropped,
            "sent_total": v.totals.sent,
            "sent_bytes_total": v.totals.sent_bytes,
            "bytes_per_s": bytes_per_s,
            "images_sent": v.images_sent,
            "cpu_pct": cpu_pct,
            "cpu_ms_per_frame": cpu_ms_per_frame,
        })
    }
}

fn mode_name(mode: u8) -> &'static str {
    match mode {
        robot_mode::IDLE => "idle",
        robot_mode::TRACKING => "tracking",
        robot_mode::SEQUENCE => "sequence",
        robot_mode::WATCHDOG_HOLD => "watchdog_hold",
        robot_mode::STOPPED => "stopped",
        _ => "unknown",
    }
}

fn fault_names(flags: u8) -> Vec<&'static str> {
    [
        (fault::TIMEOUT, "timeout"),
        (fault::CHECKSUM, "checksum"),
        (fault::HARDWARE, "hardware"),
        (fault::ABSENT, "absent"),
        (fault::OTHER, "other"),
    ]
    .into_iter()
    .filter(|(bit, _)| flags & bit != 0)
    .map(|(_, name)| name)
    .collect()
}

fn robot_json(s: &RobotState) -> Value {
    let faults: Vec<Value> = NicoJoint::all()
        .filter_map(|joint| {
            let servo = &s.servos[joint.index()];
            (servo.fault_flags != 0 || servo.hardware_error != 0).then(|| {
                json!({
                    "joint": joint.name(),
                    "servo_id": servo.servo_id,
                    "faults": fault_names(servo.fault_flags),
                    "hardware_error": servo.hardware_error,
                })
            })
        })
        .collect();
    json!({"mode": mode_name(s.mode), "faulty_servos": faults.len(), "faults": faults})
}

/// JSON schema of the status message.
pub fn status_schema() -> Value {
    let ms = json!({"type": ["object", "null"], "properties": {
        "p50": {"type": "number"}, "p95": {"type": "number"}, "max": {"type": "number"}}});
    let stage = json!({"type": "object", "properties": {
        "topic": {"type": "string"},
        "fps": {"type": "number", "description": "samples per second over the window"},
        "gaps": {"type": "integer", "description": "frame ids missing between consecutive samples in the window (frames the stage skipped or lost, or the viewer itself missed)"},
        "total": {"type": "integer"}, "total_gaps": {"type": "integer"},
        "last_frame_id": {"type": ["integer", "null"]},
        "in_stage_ms": ms, "since_capture_ms": ms}});
    let mut stages = serde_json::Map::new();
    for (name, _) in STAGES {
        stages.insert(name.into(), stage.clone());
    }
    json!({
        "title": "mimic.PipelineStatus",
        "type": "object",
        "properties": {
            "domain": {"type": "string"},
            "pipeline": {"type": "string"},
            "window_s": {"type": "number"},
            "stages": {"type": "object", "properties": stages},
            "capture_to_goal_ms": ms,
            "calibrated": {"type": ["boolean", "null"], "description": "the person's T-pose calibration is in use (null: unknown, the viewer started after the reconstruct stage and no calibration event came since)"},
            "robot": {"type": ["object", "null"], "properties": {
                "mode": {"type": "string"}, "faulty_servos": {"type": "integer"},
                "faults": {"type": "array", "items": {"type": "object", "properties": {
                    "joint": {"type": "string"}, "servo_id": {"type": "integer"},
                    "faults": {"type": "array", "items": {"type": "string"}}, "hardware_error": {"type": "integer"}}}}}},
            "viewer": {"type": "object", "properties": {
                "clients": {"type": "array", "items": {"type": "object", "properties": {
                    "id": {"type": "integer"}, "addr": {"type": "string"}, "subscriptions": {"type": "integer"},
                    "queued": {"type": "integer"}, "dropped": {"type": "integer"}, "sent": {"type": "integer"},
                    "sent_bytes": {"type": "integer"}, "backlog_messages": {"type": "integer"}, "backlog_bytes": {"type": "integer"}}}},
                "client_count": {"type": "integer"},
                "dropped_total": {"type": "integer", "description": "messages dropped from full client queues, oldest first"},
                "sent_total": {"type": "integer"}, "sent_bytes_total": {"type": "integer"},
                "bytes_per_s": {"type": ["number", "null"]}, "images_sent": {"type": "integer"},
                "cpu_pct": {"type": ["number", "null"], "description": "the viewer's CPU, per cent of one core"},
                "cpu_ms_per_frame": {"type": ["number", "null"]}}},
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::{Arm, ArmJoint, MotorGoals};
    use mimic_transport::StageEvent;

    const MS: u64 = 1_000_000;

    fn goals(frame_id: u64, capture_ms: u64, latency_ms: u64) -> AnySample {
        let meta = SampleMeta {
            frame_id,
            capture_ns: capture_ms * MS,
            received_ns: (capture_ms + latency_ms - 1) * MS,
            published_ns: (capture_ms + latency_ms) * MS,
            media_ns: capture_ms * MS,
        };
        AnySample::Goals(MotorGoals { meta, ..Default::default() })
    }

    #[test]
    fn rates_gaps_and_latency_cover_the_window_only() {
        let mut t = StatusTracker::new(1000 * MS);
        // 30 goals in the first second (latency 10 ms), frame 10 missing...
        for i in (0..31u64).filter(|&i| i != 10) {
            t.observe(&goals(i, i * 33, 10), i * 33 * MS + 10 * MS);
        }
        let s = t.snapshot(1000 * MS, "d", false, ViewerSnapshot::default());
        let r = &s["stages"]["reconstruct"];
        assert_eq!(
            (r["gaps"].as_u64(), r["total"].as_u64(), r["last_frame_id"].as_u64()),
            (Some(1), Some(30), Some(30))
        );
        assert!((r["fps"].as_f64().unwrap() - 30.0).abs() < 1.5, "{r}");
        assert_eq!(s["capture_to_goal_ms"]["p50"].as_f64(), Some(10.0));
        assert_eq!(r["in_stage_ms"]["p50"].as_f64(), Some(1.0));
        assert!(s["calibrated"].is_null() && s["robot"].is_null());
        // ... then one slow goal in the next second: the window holds it alone.
        t.observe(&goals(31, 1900, 50), 1950 * MS);
        let s = t.snapshot(2100 * MS, "d", false, ViewerSnapshot::default());
        assert_eq!(s["stages"]["reconstruct"]["gaps"].as_u64(), Some(0));
        assert_eq!(s["stages"]["reconstruct"]["total_gaps"].as_u64(), Some(1));
        assert_eq!(s["capture_to_goal_ms"]["p50"].as_f64(), Some(50.0));
        assert!(s["stages"]["pose"]["in_stage_ms"].is_null());
    }

    #[test]
    fn calibration_faults_and_viewer_rates_are_reported() {
        let mut t = StatusTracker::new(1000 * MS);
        t.observe(&AnySample::Control(StageEvent::new(Stage::Reconstruct, StageEventKind::Ready, 0)), MS);
        t.observe(&AnySample::Control(StageEvent::new(Stage::Pose, StageEventKind::Calibrated, 0)), MS);
        assert_eq!(t.calibrated, Some(false), "only the reconstruct stage's events count");
        t.observe(&AnySample::Control(StageEvent::new(Stage::Reconstruct, StageEventKind::Calibrated, 7)), MS);
        let mut state = RobotState { mode: robot_mode::TRACKING, ..Default::default() };
        let elbow = NicoJoint::new(Arm::Right, ArmJoint::ElbowBend);
        state.servos[elbow.index()].fault_flags = fault::TIMEOUT | fault::HARDWARE;
        state.servos[elbow.index()].hardware_error = 4;
        t.observe(&AnySample::RobotState(state), 2 * MS);
        let frame = FrameHeader { frame_id: 0, capture_ns: 0, published_ns: MS, ..Default::default() };
        t.observe_frame(&frame, 3 * MS);
        let viewer = |bytes, cpu_ms| ViewerSnapshot {
            totals: QueueCounters { sent_bytes: bytes, ..Default::default() },
            cpu_ns: cpu_ms * MS,
            ..Default::default()
        };
        let s = t.snapshot(500 * MS, "d", true, viewer(1000, 10));
        assert_eq!(s["calibrated"], true);
        assert_eq!(s["robot"]["mode"], "tracking");
        assert_eq!(s["robot"]["faulty_servos"], 1);
        assert_eq!(s["robot"]["faults"][0]["joint"], elbow.name());
        assert_eq!(s["robot"]["faults"][0]["faults"], json!(["timeout", "hardware"]));
        assert!(s["pipeline"].as_str().unwrap().starts_with("waiting"));
        assert!(s["viewer"]["bytes_per_s"].is_null(), "no rate before a second snapshot");
        let s = t.snapshot(1000 * MS, "d", false, viewer(3000, 30));
        assert_eq!(s["viewer"]["bytes_per_s"].as_f64(), Some(4000.0));
        assert_eq!(s["viewer"]["cpu_pct"].as_f64(), Some(4.0));
        assert_eq!(s["stages"]["capture"]["in_stage_ms"]["p50"].as_f64(), Some(1.0));
        assert!(status_schema()["properties"]["viewer"]["properties"]["dropped_total"].is_object());
    }
}
