//! The controller end to end on the emulator (simulate = true: real driver, real pty): both
//! motion modes, joint and velocity limits under fuzzed goals, the watchdog, fault reporting
//! and the exit action.

use std::time::Duration;

use mimic_common::clock::monotonic_ns;
use mimic_common::{fault, robot_mode, MotorGoals, NicoJoint, RobotState};
use mimic_motors::emulator::Fault;
use mimic_motors::{ExitAction, MotionMode, MotorController, MotorsConfig, WatchdogAction};
use mimic_nico::{NicoConfig, Protocol};

fn nico(protocol: Protocol) -> NicoConfig {
    let mut n = NicoConfig::load_default().unwrap();
    n.bus.protocol = protocol;
    n
}

/// Defaults, with a reply timeout that survives a loaded test machine; for the tests of other
/// things than starting and stopping, no start ramp (it would only slow them) and torque off at
/// exit.
fn base() -> MotorsConfig {
    MotorsConfig {
        reply_timeout_ms: 200,
        start_ramp_ms: 0,
        start_ramp_velocity_dps: 1000.0,
        on_exit: ExitAction::TorqueOff,
        ..MotorsConfig::default()
    }
}

fn idx(name: &str) -> usize {
    NicoJoint::from_name(name).unwrap().index()
}

fn goals(pairs: &[(&str, f32)]) -> MotorGoals {
    let mut g = MotorGoals::default();
    for (name, deg) in pairs {
        let i = idx(name);
        g.goals[i].goal_deg = *deg;
        g.goals[i].fresh = 1;
    }
    g
}

/// Runs cycles every 10 ms for `ms`, submitting `g` each cycle when given; returns the states.
fn run(c: &mut MotorController, g: Option<&MotorGoals>, ms: u64) -> Vec<RobotState> {
    let mut states = Vec::new();
    let end = monotonic_ns() + ms * 1_000_000;
    while monotonic_ns() < end {
        let now = monotonic_ns();
        if let Some(g) = g {
            c.submit_goals(g, now);
        }
        states.push(c.step(now).unwrap());
        std::thread::sleep(Duration::from_millis(10));
    }
    states
}

/// Runs until `done(state)` or `max_ms`; returns the last state.
fn run_until(
    c: &mut MotorController,
    g: Option<&MotorGoals>,
    max_ms: u64,
    done: impl Fn(&RobotState) -> bool,
) -> RobotState {
    let end = monotonic_ns() + max_ms * 1_000_000;
    loop {
        let now = monotonic_ns();
        if let Some(g) = g {
            c.submit_goals(g, now);
        }
        let s = c.step(now).unwrap();
        if done(&s) || now > end {
            return s;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn tracking_follows_goals_inside_limits_at_the_velocity_limit() {
    for protocol in [Protocol::V1, Protocol::V2] {
        let n = nico(protocol);
        let mut c = MotorController::open(&n, &base()).unwrap();
        let (sh, el) = (idx("l_shoulder_y"), idx("l_elbow_y"));
        let first = c.step(monotonic_ns()).unwrap();
        assert_eq!(first.mode, robot_mode::IDLE, "no goal yet");
        assert!(first.servos.iter().all(|s| s.fresh == 1 && s.fault_flags == 0), "{protocol:?}: {:?}", first.servos);
        // The elbow goal is far beyond its +100 deg limit.
        let mut g = goals(&[("l_shoulder_y", 30.0), ("l_elbow_y", 500.0)]);
        g.meta.frame_id = 77;
        g.meta.capture_ns = 123;
        let states = run(&mut c, Some(&g), 300);
        assert!(
            states.iter().all(|s| s.meta.frame_id == 77 && s.meta.capture_ns == 123 && s.meta.received_ns > 0),
            "state carries the goals' frame"
        );
        assert!(states.iter().all(|s| s.mode == robot_mode::TRACKING));
        // Velocity limit on the commanded goal between consecutive cycles (max_velocity_dps 150 for the elbow).
        let max_step = states
            .windows(2)
            .map(|w| (w[1].servos[el].goal_deg - w[0].servos[el].goal_deg).abs())
            .fold(0.0f32, f32::max);
        assert!(
            max_step > 0.0 && max_step <= 150.0 * 0.1 + 1e-3,
            "{protocol:?}: elbow moved {max_step} deg in one cycle"
        );
        let s = run_until(&mut c, Some(&g), 4000, |s| {
            (s.servos[sh].present_position_deg - 30.0).abs() < 1.0 && s.servos[el].goal_deg >= 100.0
        });
        assert!(
            (s.servos[sh].present_position_deg - 30.0).abs() < 1.0,
            "{protocol:?}: shoulder at {}",
            s.servos[sh].present_position_deg
        );
        assert_eq!(s.servos[el].goal_deg, 100.0, "{protocol:?}: elbow goal clamped to its limit");
        let elbow = &n.joints.iter().find(|j| j.name == "l_elbow_y").unwrap();
        assert_eq!(c.emulator().unwrap().snapshot(6).unwrap().goal_ticks, elbow.deg_to_ticks(100.0));
        assert!(s.servos[sh].voltage_v > 10.0 && s.servos[sh].temperature_c > 0, "{protocol:?}: state block decoded");
    }
}

mod fuzz {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
        // Whatever goals arrive, the goals written to the servos stay inside the joint limits.
        #[test]
        fn servo_goals_never_leave_joint_limits(
            raw in proptest::collection::vec(prop_oneof![any::<f32>(), -400.0f32..400.0, Just(f32::NAN), Just(f32::NEG_INFINITY)], 12),
            fresh in proptest::collection::vec(any::<bool>(), 12),
            ids in proptest::collection::vec(prop_oneof![Just(0u8), any::<u8>()], 12),
        ) {
            let n = nico(Protocol::V2);
            let cfg = base();
            let mut c = MotorController::open(&n, &cfg).unwrap();
            let mut g = MotorGoals::default();
            for i in 0..12 {
                g.goals[i].goal_deg = raw[i];
                g.goals[i].fresh = fresh[i] as u8;
                g.goals[i].servo_id = ids[i];
            }
            let t0 = monotonic_ns();
            // Jump the clock by up to 0.5 s per cycle: the dt cap must still hold the velocity limit.
            for k in 0..5u64 {
                let now = t0 + k * 500_000_000;
                c.submit_goals(&g, now);
                let s = c.step(now).unwrap();
                for (i, j) in c.joints().iter().enumerate() {
                    let goal = s.servos[i].goal_deg as f64;
                    prop_assert!(goal >= j.limits_deg[0] && goal <= j.limits_deg[1], "{}: {goal}", j.name);
                    let ticks = c.emulator().unwrap().snapshot(j.servo_id).unwrap().goal_ticks;
                    let (a, b) = (j.deg_to_ticks(j.limits_deg[0]), j.deg_to_ticks(j.limits_deg[1]));
                    prop_assert!(ticks >= a.min(b) && ticks <= a.max(b), "{}: {ticks} ticks", j.name);
                }
            }
        }
    }
}

#[test]
fn watchdog_holds_where_the_arm_is() {
    let cfg = MotorsConfig { watchdog_ms: 200, watchdog_action: WatchdogAction::Hold, ..base() };
    let mut c = MotorController::open(&nico(Protocol::V2), &cfg).unwrap();
    let sh = idx("r_shoulder_y");
    // Far goal: the arm is still moving when goals stop.
    run(&mut c, Some(&goals(&[("r_shoulder_y", 120.0)])), 150);
    let states = run(&mut c, None, 500);
    let fired: Vec<&RobotState> = states.iter().filter(|s| s.mode == robot_mode::WATCHDOG_HOLD).collect();
    assert!(!fired.is_empty(), "watchdog never fired");
    assert_ne!(states[0].mode, robot_mode::WATCHDOG_HOLD, "fired too early");
    let held = fired[0].servos[sh].goal_deg;
    assert!(held > 5.0 && held < 120.0);
    assert!(fired.iter().all(|s| s.servos[sh].goal_deg == held), "hold means the goal stops changing");
    // Fresh goals resume tracking.
    let s = run(&mut c, Some(&goals(&[("r_shoulder_y", 120.0)])), 50);
    assert_eq!(s.last().unwrap().mode, robot_mode::TRACKING);
}

#[test]
fn watchdog_goes_slowly_to_neutral() {
    let cfg = MotorsConfig {
        watchdog_ms: 150,
        watchdog_action: WatchdogAction::Neutral,
        neutral_velocity_dps: 20.0,
        ..base()
    };
    let mut c = MotorController::open(&nico(Protocol::V2), &cfg).unwrap();
    let sh = idx("l_shoulder_y");
    run_until(&mut c, Some(&goals(&[("l_shoulder_y", 40.0)])), 3000, |s| s.servos[sh].goal_deg >= 40.0);
    let states = run(&mut c, None, 700);
    let fired: Vec<&RobotState> = states.iter().filter(|s| s.mode == robot_mode::WATCHDOG_HOLD).collect();
    assert!(fired.len() > 10);
    let (first, last) = (fired[0].servos[sh].goal_deg, fired.last().unwrap().servos[sh].goal_deg);
    assert!(last < first, "moves towards neutral (0): {first} -> {last}");
    let max_step =
        fired.windows(2).map(|w| (w[1].servos[sh].goal_deg - w[0].servos[sh].goal_deg).abs()).fold(0.0f32, f32::max);
    assert!(max_step <= 20.0 * 0.1 + 1e-3, "slowly: {max_step} deg per cycle");
}

#[test]
fn servo_faults_are_reported_and_do_not_stop_the_others() {
    for protocol in [Protocol::V1, Protocol::V2] {
        let cfg = MotorsConfig { fault_retry_ms: 200, ..base() };
        let mut c = MotorController::open(&nico(protocol), &cfg).unwrap();
        let emu = c.emulator().unwrap();
        emu.set_fault(6, Fault { no_reply: true, ..Fault::default() }); // l_elbow_y
        emu.set_fault(4, Fault { corrupt_checksum: true, ..Fault::default() }); // l_arm_x
        emu.set_fault(24, Fault { hardware_error: 0x20 | 0x04, ..Fault::default() }); // l_wrist_z: overload + overheating
        let g = goals(&[("r_shoulder_y", 25.0)]);
        let sh = idx("r_shoulder_y");
        let s = run_until(&mut c, Some(&g), 4000, |s| (s.servos[sh].present_position_deg - 25.0).abs() < 1.0);
        assert!((s.servos[sh].present_position_deg - 25.0).abs() < 1.0, "{protocol:?}: healthy servo keeps following");
        let (el, ax, wz) = (idx("l_elbow_y"), idx("l_arm_x"), idx("l_wrist_z"));
        assert_eq!(s.servos[el].fault_flags & fault::TIMEOUT, fault::TIMEOUT, "{protocol:?}: {:?}", s.servos[el]);
        assert_eq!(s.servos[ax].fault_flags & fault::CHECKSUM, fault::CHECKSUM, "{protocol:?}: {:?}", s.servos[ax]);
        assert_eq!(s.servos[wz].fault_flags, fault::HARDWARE, "{protocol:?}");
        assert_eq!(s.servos[wz].hardware_error, 0x24);
        assert_eq!(s.servos[wz].torque_enabled, 0);
        let healthy =
            s.servos.iter().enumerate().filter(|(i, _)| ![el, ax, wz].contains(i)).all(|(_, s)| s.fault_flags == 0);
        assert!(healthy, "{protocol:?}: only the faulty servos are flagged");
        // Faults cleared -> the servos report healthy again (after the retry back-off).
        let emu = c.emulator().unwrap();
        emu.set_fault(6, Fault::default());
        emu.set_fault(4, Fault::default());
        let s = run_until(&mut c, Some(&g), 3000, |s| s.servos[el].fault_flags == 0 && s.servos[ax].fault_flags == 0);
        assert_eq!((s.servos[el].fault_flags, s.servos[ax].fault_flags), (0, 0), "{protocol:?}");
    }
}

#[test]
fn exit_action_turns_torque_off_or_holds() {
    let n = nico(Protocol::V2);
    let mut c = MotorController::open(&n, &MotorsConfig { on_exit: ExitAction::TorqueOff, ..base() }).unwrap();
    c.step(monotonic_ns()).unwrap();
    assert!(n.joints.iter().all(|j| c.emulator().unwrap().snapshot(j.servo_id).unwrap().torque_enabled));
    c.shutdown().unwrap();
    assert!(n.joints.iter().all(|j| !c.emulator().unwrap().snapshot(j.servo_id).unwrap().torque_enabled));
    assert_eq!(c.step(monotonic_ns()).unwrap().mode, robot_mode::STOPPED);

    // Dropping the controller (a panic, a fatal error path) also applies the exit action.
    let emu = mimic_motors::emulator::Emulator::start(mimic_motors::emulator::EmulatorConfig::from_nico(&n)).unwrap();
    let real = MotorsConfig { simulate: false, ..base() };
    let mut c = MotorController::open_port(&n, &real, emu.port_path(), None).unwrap();
    c.step(monotonic_ns()).unwrap();
    assert!(emu.snapshot(2).unwrap().torque_enabled);
    drop(c);
    assert!(n.joints.iter().all(|j| !emu.snapshot(j.servo_id).unwrap().torque_enabled));

    let mut c = MotorController::open(&n, &MotorsConfig { on_exit: ExitAction::Hold, ..base() }).unwrap();
    c.step(monotonic_ns()).unwrap();
    c.shutdown().unwrap();
    assert!(n.joints.iter().all(|j| c.emulator().unwrap().snapshot(j.servo_id).unwrap().torque_enabled));
}

#[test]
fn sequence_mode_moves_shoulders_then_elbows_then_wrists() {
    let mut cfg = MotorsConfig { mode: MotionMode::Sequence, ..base() };
    for g in &mut cfg.sequence.groups {
        g.tolerance_deg = 2.0;
    }
    let mut c = MotorController::open(&nico(Protocol::V2), &cfg).unwrap();
    let (sh, el, wr) = (idx("l_shoulder_y"), idx("l_elbow_y"), idx("l_wrist_x"));
    let pose = goals(&[("l_shoulder_y", 30.0), ("l_elbow_y", 40.0), ("l_wrist_x", 20.0)]);
    let now = monotonic_ns();
    c.submit_goals(&pose, now);
    let mut states = vec![c.step(now).unwrap()];
    let end = monotonic_ns() + 6_000_000_000;
    while monotonic_ns() < end && (states.last().unwrap().servos[wr].present_position_deg - 20.0).abs() >= 2.0 {
        std::thread::sleep(Duration::from_millis(10));
        states.push(c.step(monotonic_ns()).unwrap());
    }
    let s = *states.last().unwrap();
    assert!(states.iter().all(|s| s.mode == robot_mode::SEQUENCE));
    // The first moment each joint's goal moves away from neutral.
    let start = |i: usize| {
        states
            .iter()
            .position(|s| (s.servos[i].goal_deg - states[0].servos[i].goal_deg).abs() > 0.5)
            .expect("joint never moved")
    };
    assert!(start(sh) < start(el) && start(el) < start(wr), "order: {} {} {}", start(sh), start(el), start(wr));
    // When the elbow started, the shoulder had settled within tolerance.
    assert!((states[start(el)].servos[sh].present_position_deg - 30.0).abs() <= 2.0 + 1.0);
    assert!(
        (s.servos[el].present_position_deg - 40.0).abs() < 2.5
            && (s.servos[wr].present_position_deg - 20.0).abs() < 2.0
    );
}
