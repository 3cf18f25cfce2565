//! Pure motion logic: goal sanitising, joint limits, per-joint velocity limits, the watchdog and
//! the paper's motion sequence. No I/O, so every safety property is tested directly.

use mimic_common::{NicoJoint, NICO_ARM_JOINT_COUNT};
use mimic_nico::JointConfig;

use crate::config::SequenceConfig;

pub const N: usize = NICO_ARM_JOINT_COUNT;

/// Limits of one joint, copied out of [`JointConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    pub min_deg: f64,
    pub max_deg: f64,
    pub max_velocity_dps: f64,
    pub neutral_deg: f64,
}

impl JointLimits {
    pub fn from_joint(j: &JointConfig) -> Self {
        Self {
            min_deg: j.limits_deg[0],
            max_deg: j.limits_deg[1],
            max_velocity_dps: j.max_velocity_dps,
            neutral_deg: j.neutral_deg,
        }
    }

    /// A goal as it arrived -> a goal inside the limits, or `None` if it is not a number.
    pub fn sanitize(&self, raw_deg: f64) -> Option<f64> {
        raw_deg.is_finite().then(|| raw_deg.clamp(self.min_deg, self.max_deg))
    }
}

/// Moves each commanded angle towards its target by at most `speed_dps * dt_s`, and keeps it
/// inside the joint limits whatever the inputs are (NaN targets or speeds leave it in place).
pub fn rate_limit(
    commanded_deg: &mut [f64; N],
    target_deg: &[f64; N],
    speed_dps: &[f64; N],
    limits: &[JointLimits; N],
    dt_s: f64,
) {
    let dt_s = if dt_s.is_finite() { dt_s.max(0.0) } else { 0.0 };
    for i in 0..N {
        let l = &limits[i];
        let current =
            if commanded_deg[i].is_finite() { commanded_deg[i].clamp(l.min_deg, l.max_deg) } else { l.neutral_deg };
        let target = if target_deg[i].is_finite() { target_deg[i].clamp(l.min_deg, l.max_deg) } else { current };
        let speed = if speed_dps[i].is_finite() { speed_dps[i].clamp(0.0, l.max_velocity_dps) } else { 0.0 };
        let max_step = speed * dt_s;
        let step = (target - current).clamp(-max_step, max_step);
        commanded_deg[i] = (current + step).clamp(l.min_deg, l.max_deg);
    }
}

/// Fires when no fresh goal arrived for `timeout_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Watchdog {
    pub timeout_ns: u64,
    last_fresh_ns: Option<u64>,
}

impl Watchdog {
    pub fn new(timeout_ns: u64) -> Self {
        Self { timeout_ns, last_fresh_ns: None }
    }
    pub fn feed(&mut self, now_ns: u64) {
        self.last_fresh_ns = Some(now_ns);
    }
    /// True once a goal has ever arrived.
    pub fn ever_fed(&self) -> bool {
        self.last_fresh_ns.is_some()
    }
    /// True when goals arrived before but none within the timeout.
    pub fn expired(&self, now_ns: u64) -> bool {
        self.last_fresh_ns.is_some_and(|t| now_ns.saturating_sub(t) > self.timeout_ns)
    }
}

#[derive(Debug, Clone, PartialEq)]
struct Group {
    name: String,
    joints: Vec<usize>,
    tolerance_deg: f64,
    timeout_ns: u64,
}

#[derive(Debug, Clone, PartialEq)]
struct ActiveSequence {
    targets_deg: [f64; N],
    group: usize,
    group_started_ns: u64,
}

/// How a sequence step ended.
#[derive(Debug, Clone, PartialEq)]
pub enum SequenceEvent {
    Started { group: String },
    Settled { group: String },
    TimedOut { group: String },
    Finished,
}

/// The paper's predefined motion sequence: each new pose is executed one joint group at a time
/// (e.g. shoulders, then elbows, then wrists); a group is done when all its joints are within
/// tolerance of their goals or its timeout passed. Poses that arrive meanwhile wait; only the
/// newest waiting one runs next.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceRunner {
    groups: Vec<Group>,
    active: Option<ActiveSequence>,
    pending: Option<[Option<f64>; N]>,
    /// The pose of the last finished (or running) sequence: joints a new pose leaves out keep it.
    last_pose_deg: [f64; N],
}

impl SequenceRunner {
    /// `start_pose_deg`: where the arm is held before the first pose.
    pub fn new(cfg: &SequenceConfig, start_pose_deg: [f64; N]) -> Self {
        let groups = cfg
            .groups
            .iter()
            .map(|g| Group {
                name: g.name.clone(),
                joints: g.joints.iter().filter_map(|n| NicoJoint::from_name(n)).map(|j| j.index()).collect(),
                tolerance_deg: g.tolerance_deg,
                timeout_ns: g.timeout_ms * 1_000_000,
            })
            .collect();
        Self { groups, active: None, pending: None, last_pose_deg: start_pose_deg }
    }

    /// Queues a pose (per joint: sanitised goal, or `None` to keep that joint's last goal).
    pub fn submit(&mut self, pose_deg: [Option<f64>; N]) {
        let merged = match self.pending {
            Some(mut p) => {
                for i in 0..N {
                    if pose_deg[i].is_some() {
                        p[i] = pose_deg[i];
                    }
                }
                p
            }
            None => pose_deg,
        };
        self.pending = Some(merged);
    }

    pub fn is_running(&self) -> bool {
        self.active.is_some()
    }

    /// The joints (indices) of the group moving now.
    pub fn active_joints(&self) -> Option<&[usize]> {
        self.active.as_ref().map(|a| self.groups[a.group].joints.as_slice())
    }

    /// Name of the group moving now.
    pub fn active_group(&self) -> Option<&str> {
        self.active.as_ref().map(|a| self.groups[a.group].name.as_str())
    }

    /// Advances the sequence and writes the targets of every joint into `targets_deg`: joints
    /// of finished and current groups get the new pose, later groups keep the previous one.
    /// `present_deg[i]` is `None` when joint i's position is unknown (it then cannot settle
    /// before the timeout).
    pub fn step(
        &mut self,
        now_ns: u64,
        present_deg: &[Option<f64>; N],
        targets_deg: &mut [f64; N],
    ) -> Vec<SequenceEvent> {
        let mut events = Vec::new();
        if self.active.is_none() {
            if let Some(pose) = self.pending.take() {
                let mut targets = self.last_pose_deg;
                for i in 0..N {
                    if let Some(v) = pose[i] {
                        targets[i] = v;
                    }
                }
                self.active = Some(ActiveSequence { targets_deg: targets, group: 0, group_started_ns: now_ns });
                events.push(SequenceEvent::Started { group: self.groups[0].name.clone() });
            }
        }
        // Loop: a group already within tolerance passes on in the same cycle.
        while let Some(active) = &mut self.active {
            let group = &self.groups[active.group];
            let settled = group
                .joints
                .iter()
                .all(|&i| present_deg[i].is_some_and(|p| (p - active.targets_deg[i]).abs() <= group.tolerance_deg));
            let timed_out = now_ns.saturating_sub(active.group_started_ns) >= group.timeout_ns;
            if !(settled || timed_out) {
                break;
            }
            events.push(if settled {
                SequenceEvent::Settled { group: group.name.clone() }
            } else {
                SequenceEvent::TimedOut { group: group.name.clone() }
            });
            if active.group + 1 < self.groups.len() {
                active.group += 1;
                active.group_started_ns = now_ns;
                events.push(SequenceEvent::Started { group: self.groups[active.group].name.clone() });
            } else {
                self.last_pose_deg = active.targets_deg;
                self.active = None;
                events.push(SequenceEvent::Finished);
            }
        }
        // Targets: the running sequence's pose for groups up to the current one.
        *targets_deg = self.last_pose_deg;
        if let Some(active) = &self.active {
            for g in &self.groups[..=active.group] {
                for &i in &g.joints {
                    targets_deg[i] = active.targets_deg[i];
                }
            }
        }
        events
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_nico::NicoConfig;
    use proptest::prelude::*;

    fn limits() -> [JointLimits; N] {
        let nico = NicoConfig::load_default().unwrap();
        let v: Vec<JointLimits> = nico.by_index().into_iter().map(JointLimits::from_joint).collect();
        v.try_into().unwrap()
    }

    proptest! {
        // Whatever arrives (huge, NaN, infinite targets; any speed and time step), commanded
        // angles stay inside the limits and never move faster than the joint's limit.
        #[test]
        fn commanded_goals_never_leave_limits_or_exceed_velocity(
            targets in proptest::collection::vec(prop_oneof![any::<f64>(), -1e4f64..1e4, Just(f64::NAN), Just(f64::INFINITY)], N),
            speeds in proptest::collection::vec(prop_oneof![any::<f64>(), 0.0f64..1e4], N),
            dts in proptest::collection::vec(prop_oneof![0.0f64..0.5, any::<f64>()], 1..20),
        ) {
            let l = limits();
            let mut commanded = [0.0; N];
            let targets: [f64; N] = targets.try_into().unwrap();
            let speeds: [f64; N] = speeds.try_into().unwrap();
            for dt in dts {
                let before = commanded;
                rate_limit(&mut commanded, &targets, &speeds, &l, dt);
                let dt_eff = if dt.is_finite() { dt.max(0.0) } else { 0.0 };
                for i in 0..N {
                    prop_assert!(commanded[i] >= l[i].min_deg && commanded[i] <= l[i].max_deg, "joint {i}: {}", commanded[i]);
                    prop_assert!((commanded[i] - before[i]).abs() <= l[i].max_velocity_dps * dt_eff + 1e-9);
                }
            }
        }

        #[test]
        fn sanitize_clamps_or_rejects(raw in any::<f64>()) {
            let l = limits()[0];
            match l.sanitize(raw) {
                Some(v) => prop_assert!(raw.is_finite() && v >= l.min_deg && v <= l.max_deg),
                None => prop_assert!(!raw.is_finite()),
            }
        }
    }

    #[test]
    fn rate_limit_reaches_the_target_at_the_joint_speed() {
        let l = limits();
        let mut commanded = [0.0; N];
        let target = [50.0; N];
        let speed = [1000.0; N];
        rate_limit(&mut commanded, &target, &speed, &l, 0.1);
        for i in 0..N {
            let expected = (l[i].max_velocity_dps * 0.1).min(50.0f64.clamp(l[i].min_deg, l[i].max_deg));
            assert!((commanded[i] - expected).abs() < 1e-9, "joint {i}: {} vs {expected}", commanded[i]);
        }
    }

    #[test]
    fn watchdog_fires_only_after_a_silence() {
        let mut w = Watchdog::new(500_000_000);
        assert!(!w.expired(10_000_000_000), "no goal yet is not a silence");
        w.feed(1_000_000_000);
        assert!(!w.expired(1_400_000_000));
        assert!(w.expired(1_600_000_000));
        w.feed(1_700_000_000);
        assert!(!w.expired(1_800_000_000));
    }

    #[test]
    fn sequence_moves_groups_in_order_and_waits_for_settling_or_timeout() {
        let cfg = SequenceConfig::default();
        let mut seq = SequenceRunner::new(&cfg, [0.0; N]);
        let shoulder = NicoJoint::from_name("l_shoulder_y").unwrap().index();
        let elbow = NicoJoint::from_name("l_elbow_y").unwrap().index();
        let wrist = NicoJoint::from_name("l_wrist_x").unwrap().index();
        let mut pose = [None; N];
        pose[shoulder] = Some(40.0);
        pose[elbow] = Some(30.0);
        pose[wrist] = Some(20.0);
        seq.submit(pose);
        let mut present = [Some(0.0); N];
        let mut targets = [0.0; N];
        let ev = seq.step(0, &present, &mut targets);
        assert_eq!(ev, vec![SequenceEvent::Started { group: "shoulders".into() }]);
        assert_eq!((targets[shoulder], targets[elbow], targets[wrist]), (40.0, 0.0, 0.0));
        // Not settled, not timed out: still shoulders.
        seq.step(1_000_000_000, &present, &mut targets);
        assert_eq!(seq.active_group(), Some("shoulders"));
        // Shoulders arrive -> elbows start, wrists still wait.
        present[shoulder] = Some(39.0);
        let ev = seq.step(1_100_000_000, &present, &mut targets);
        assert!(ev.contains(&SequenceEvent::Settled { group: "shoulders".into() }));
        assert_eq!((targets[shoulder], targets[elbow], targets[wrist]), (40.0, 30.0, 0.0));
        // The elbow never arrives: its 1.5 s timeout moves the sequence on.
        seq.step(2_500_000_000, &present, &mut targets);
        assert_eq!(seq.active_group(), Some("elbows"));
        let ev = seq.step(2_600_000_001, &present, &mut targets);
        assert!(ev.contains(&SequenceEvent::TimedOut { group: "elbows".into() }));
        assert_eq!(targets[wrist], 20.0);
        // A pose arriving mid-sequence waits for the end.
        let mut next = [None; N];
        next[shoulder] = Some(-10.0);
        seq.submit(next);
        seq.step(2_700_000_000, &present, &mut targets);
        assert_eq!(targets[shoulder], 40.0);
        present[wrist] = Some(20.5);
        present[elbow] = Some(30.0);
        let ev = seq.step(2_800_000_000, &present, &mut targets);
        assert!(ev.contains(&SequenceEvent::Finished));
        let ev = seq.step(2_900_000_000, &present, &mut targets);
        assert_eq!(ev, vec![SequenceEvent::Started { group: "shoulders".into() }]);
        assert_eq!((targets[shoulder], targets[elbow], targets[wrist]), (-10.0, 30.0, 20.0));
    }
}
