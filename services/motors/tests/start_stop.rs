//! Starting without a jump and stopping without the arms dropping, on the emulated servos
//! through the real driver: the start ramp (by time and by velocity, and in sequence mode),
//! parking at exit, and a servo's hardware error stopping only its own joint.

use std::time::{Duration, Instant};

use mimic_common::clock::monotonic_ns;
use mimic_common::{fault, robot_mode, MotorGoals, NicoJoint, RobotState};
use mimic_motors::emulator::{Emulator, EmulatorConfig, Fault};
use mimic_motors::{ExitAction, MotionMode, MotorController, MotorsConfig};
use mimic_nico::{NicoConfig, Protocol};

fn nico(protocol: Protocol) -> NicoConfig {
    let mut n = NicoConfig::load_default().unwrap();
    n.bus.protocol = protocol;
    n
}

fn idx(name: &str) -> usize {
    NicoJoint::from_name(name).unwrap().index()
}

fn goals(pairs: &[(&str, f32)]) -> MotorGoals {
    let mut g = MotorGoals::default();
    for (name, deg) in pairs {
        g.goals[idx(name)].goal_deg = *deg;
        g.goals[idx(name)].fresh = 1;
    }
    g
}

/// Defaults with a reply timeout that survives a loaded test machine.
fn cfg() -> MotorsConfig {
    MotorsConfig { simulate: false, reply_timeout_ms: 200, ..MotorsConfig::default() }
}

/// The emulator with `joint` powered up at `deg` (the others at neutral).
fn emulator_with(n: &NicoConfig, joint: &str, deg: f64) -> Emulator {
    let mut e = EmulatorConfig::from_nico(n);
    let j = n.joints.iter().find(|j| j.name == joint).unwrap();
    e.servos.iter_mut().find(|s| s.id == j.servo_id).unwrap().start_ticks = j.deg_to_ticks(deg);
    Emulator::start(e).unwrap()
}

/// Cycles on a clock of our own (10 ms a cycle, whatever the machine's speed), submitting `g`
/// every cycle, until `done` or `max_cycles`; the states.
fn cycles(
    c: &mut MotorController,
    clock_ns: &mut u64,
    g: Option<&MotorGoals>,
    max_cycles: usize,
    done: impl Fn(&RobotState) -> bool,
) -> Vec<RobotState> {
    let mut states = Vec::new();
    for _ in 0..max_cycles {
        *clock_ns += 10_000_000;
        if let Some(g) = g {
            c.submit_goals(g, *clock_ns);
        }
        let s = c.step(*clock_ns).unwrap();
        states.push(s);
        if done(&s) {
            break;
        }
    }
    states
}

fn largest_step(states: &[RobotState], i: usize) -> f64 {
    states
        .windows(2)
        .map(|w| (w[1].servos[i].goal_deg as f64 - w[0].servos[i].goal_deg as f64).abs())
        .fold(0.0, f64::max)
}

#[test]
fn a_joint_far_from_its_first_goal_ramps_there_over_the_configured_time() {
    for protocol in [Protocol::V1, Protocol::V2] {
        let n = nico(protocol);
        let emu = emulator_with(&n, "l_elbow_y", 90.0);
        let cfg = MotorsConfig { start_ramp_ms: 2000, ..cfg() };
        let mut c = MotorController::open_port(&n, &cfg, emu.port_path(), None).unwrap();
        let el = idx("l_elbow_y");
        let mut clock = monotonic_ns();
        let g = goals(&[("l_elbow_y", -30.0)]);
        let states = cycles(&mut c, &mut clock, Some(&g), 400, |s| s.servos[el].goal_deg <= -30.0);
        // The first goal written is where the servo is: no jump.
        assert!((states[0].servos[el].goal_deg - 90.0).abs() < 0.2, "{protocol:?}: {}", states[0].servos[el].goal_deg);
        // 120 degrees in 2 s: 60 deg/s, 0.6 degrees a cycle at most (the elbow's own limit is 150).
        let step = largest_step(&states, el);
        assert!(step > 0.5 && step <= 0.6 + 1e-3, "{protocol:?}: {step} degrees in one cycle");
        let arrived = states.len();
        assert!((199..=203).contains(&arrived), "{protocol:?}: arrived after {arrived} cycles of 10 ms");
        assert!(states.iter().all(|s| s.mode == robot_mode::TRACKING));
        // The ramp is over: the next goal moves at the joint's tracking speed.
        let g = goals(&[("l_elbow_y", 60.0)]);
        let after = cycles(&mut c, &mut clock, Some(&g), 20, |_| false);
        assert!(largest_step(&after, el) > 1.4, "{protocol:?}: {}", largest_step(&after, el));
        drop(c);
    }
}

#[test]
fn with_a_ramp_velocity_every_joint_moves_at_most_at_it() {
    let n = nico(Protocol::V2);
    let emu = emulator_with(&n, "r_shoulder_y", 100.0);
    let cfg = MotorsConfig { start_ramp_ms: 0, start_ramp_velocity_dps: 25.0, ..cfg() };
    let mut c = MotorController::open_port(&n, &cfg, emu.port_path(), None).unwrap();
    let (sh, el) = (idx("r_shoulder_y"), idx("r_elbow_y"));
    let mut clock = monotonic_ns();
    let g = goals(&[("r_shoulder_y", 10.0), ("r_elbow_y", -60.0)]);
    let states =
        cycles(&mut c, &mut clock, Some(&g), 600, |s| s.servos[sh].goal_deg <= 10.0 && s.servos[el].goal_deg <= -60.0);
    for i in [sh, el] {
        let step = largest_step(&states, i);
        assert!(step > 0.2 && step <= 0.25 + 1e-3, "{i}: {step} degrees in one cycle");
    }
    // 90 degrees at 25 deg/s: 3.6 s.
    assert!((359..=363).contains(&states.len()), "{} cycles", states.len());
}

#[test]
fn parking_brings_the_arms_to_rest_slowly_before_torque_goes_off() {
    let n = nico(Protocol::V2);
    let emu = emulator_with(&n, "l_elbow_y", 60.0);
    let cfg = MotorsConfig { on_exit: ExitAction::Park, park_velocity_dps: 40.0, ..cfg() };
    let mut c = MotorController::open_port(&n, &cfg, emu.port_path(), None).unwrap();
    c.step(monotonic_ns()).unwrap();
    let started = Instant::now();
    c.shutdown().unwrap();
    let took = started.elapsed();
    let elbow = n.joints.iter().find(|j| j.name == "l_elbow_y").unwrap();
    let at = emu.snapshot(elbow.servo_id).unwrap().position_ticks;
    let at_deg = elbow.ticks_to_deg(at.round() as u32);
    assert!((at_deg - elbow.rest_deg()).abs() <= cfg.park_tolerance_deg, "parked at {at_deg}");
    // 60 degrees at 40 deg/s take 1.5 s.
    assert!(took >= Duration::from_millis(1300), "too fast for a slow park: {took:?}");
    assert!(n.joints.iter().all(|j| !emu.snapshot(j.servo_id).unwrap().torque_enabled), "torque off after parking");
    assert_eq!(c.step(monotonic_ns()).unwrap().mode, robot_mode::STOPPED);

    // A park that cannot finish in time ends at its timeout, and torque goes off anyway.
    let emu = emulator_with(&n, "l_elbow_y", 90.0);
    let cfg = MotorsConfig { park_velocity_dps: 5.0, park_timeout_ms: 300, ..cfg };
    let mut c = MotorController::open_port(&n, &cfg, emu.port_path(), None).unwrap();
    c.step(monotonic_ns()).unwrap();
    let started = Instant::now();
    drop(c); // dropping parks too (a fatal error path)
    assert!(started.elapsed() < Duration::from_secs(3), "{:?}", started.elapsed());
    let at = emu.snapshot(elbow.servo_id).unwrap().position_ticks;
    assert!(elbow.ticks_to_deg(at.round() as u32) > 80.0, "not at rest: the timeout ended the park");
    assert!(n.joints.iter().all(|j| !emu.snapshot(j.servo_id).unwrap().torque_enabled));
}

#[test]
fn in_sequence_mode_ramping_does_not_count_against_a_groups_timeout() {
    let n = nico(Protocol::V2);
    let emu = Emulator::start(EmulatorConfig::from_nico(&n)).unwrap();
    let mut cfg = MotorsConfig { mode: MotionMode::Sequence, start_ramp_ms: 1500, ..cfg() };
    for g in &mut cfg.sequence.groups {
        g.timeout_ms = 300;
        g.tolerance_deg = 2.0;
    }
    let mut c = MotorController::open_port(&n, &cfg, emu.port_path(), None).unwrap();
    let (sh, el) = (idx("l_shoulder_y"), idx("l_elbow_y"));
    let pose = goals(&[("l_shoulder_y", -45.0), ("l_elbow_y", 60.0)]);
    c.submit_goals(&pose, monotonic_ns());
    let mut states = Vec::new();
    let end = Instant::now() + Duration::from_secs(12);
    while Instant::now() < end
        && (states.last().map_or(1.0, |s: &RobotState| s.servos[el].present_position_deg) - 60.0).abs() > 2.0
    {
        std::thread::sleep(Duration::from_millis(10));
        states.push(c.step(monotonic_ns()).unwrap());
    }
    let started = |i: usize| states.iter().position(|s| s.servos[i].goal_deg.abs() > 0.5).expect("never moved");
    // The elbow waited for the shoulder to settle, although the shoulder's ramp outlasted the
    // group's 300 ms timeout.
    let shoulder_when_elbow_started = states[started(el)].servos[sh].present_position_deg;
    assert!((shoulder_when_elbow_started + 45.0).abs() <= 3.0, "shoulder at {shoulder_when_elbow_started}");
    assert!(largest_step(&states, sh) <= 45.0 / 1.5 * 0.1 + 1e-3);
    assert!((states.last().unwrap().servos[el].present_position_deg - 60.0).abs() <= 2.0);
}

#[test]
fn a_hardware_error_stops_only_its_joint_which_ramps_back_once_it_clears() {
    for protocol in [Protocol::V1, Protocol::V2] {
        let n = nico(protocol);
        let emu = Emulator::start(EmulatorConfig::from_nico(&n)).unwrap();
        let cfg = MotorsConfig { fault_retry_ms: 200, start_ramp_ms: 500, ..cfg() };
        let mut c = MotorController::open_port(&n, &cfg, emu.port_path(), None).unwrap();
        let (wz, sh) = (idx("l_wrist_z"), idx("r_shoulder_y"));
        let mut clock = monotonic_ns();
        let g = goals(&[("l_wrist_z", 30.0), ("r_shoulder_y", 20.0)]);
        // Until the wrist is there (the emulated servo moves in real time).
        let there = |s: &RobotState| s.servos[wz].fresh == 1 && (s.servos[wz].present_position_deg - 30.0).abs() < 0.5;
        let mut s = *cycles(&mut c, &mut clock, Some(&g), 100, |_| false).last().unwrap();
        let deadline = Instant::now() + Duration::from_secs(5);
        while !there(&s) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
            s = *cycles(&mut c, &mut clock, Some(&g), 1, |_| false).last().unwrap();
        }
        assert!(there(&s), "{protocol:?}: the wrist at {}", s.servos[wz].present_position_deg);
        // Overload on the wrist (id 24): the firmware drops its torque; the controller reports
        // it and sends it no more goals.
        emu.set_fault(24, Fault { hardware_error: 0x20, ..Fault::default() });
        let states = cycles(&mut c, &mut clock, Some(&g), 30, |_| false);
        let s = states.last().unwrap();
        assert_eq!((s.servos[wz].hardware_error, s.servos[wz].fault_flags), (0x20, fault::HARDWARE), "{protocol:?}");
        assert_eq!(s.servos[wz].torque_enabled, 0);
        let writes = emu.snapshot(24).unwrap().writes_received;
        let other_writes = emu.snapshot(1).unwrap().writes_received;
        let g2 = goals(&[("l_wrist_z", -30.0), ("r_shoulder_y", 40.0)]);
        let states = cycles(&mut c, &mut clock, Some(&g2), 50, |_| false);
        assert_eq!(emu.snapshot(24).unwrap().writes_received, writes, "{protocol:?}: the faulty servo gets no goals");
        assert!(emu.snapshot(1).unwrap().writes_received > other_writes, "the others go on");
        assert!(states.last().unwrap().servos[sh].goal_deg > 20.0, "{protocol:?}: the shoulder follows its new goal");
        // The error clears: torque comes back where the wrist is, and it ramps to its goal.
        emu.set_fault(24, Fault::default());
        std::thread::sleep(Duration::from_millis(250)); // the recheck is due after fault_retry_ms
        let states = cycles(&mut c, &mut clock, Some(&g2), 120, |s| s.servos[wz].goal_deg <= -30.0);
        assert!(emu.snapshot(24).unwrap().torque_enabled, "{protocol:?}: torque back on");
        let resumed = states.iter().position(|s| s.servos[wz].torque_enabled == 1).expect("resumed");
        assert_eq!(states[resumed].servos[wz].hardware_error, 0);
        // 60 degrees over the 0.5 s ramp: 1.2 degrees a cycle at most (its limit is 1.8).
        let step = largest_step(&states[resumed..], wz);
        assert!(step > 1.0 && step <= 1.2 + 1e-3, "{protocol:?}: {step}");
        assert!(states.last().unwrap().servos[wz].goal_deg <= -30.0);
        c.shutdown().unwrap();
    }
}

#[test]
fn a_servo_in_a_hardware_error_at_start_is_reported_and_the_others_start() {
    let n = nico(Protocol::V2);
    let emu = Emulator::start(EmulatorConfig::from_nico(&n)).unwrap();
    emu.set_fault(6, Fault { hardware_error: 0x04, ..Fault::default() }); // l_elbow_y overheating
    let mut c = MotorController::open_port(&n, &cfg(), emu.port_path(), None).unwrap();
    let s = c.step(monotonic_ns()).unwrap();
    let el = idx("l_elbow_y");
    assert_eq!((s.servos[el].hardware_error, s.servos[el].torque_enabled), (0x04, 0));
    assert!(s
        .servos
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != el)
        .all(|(_, s)| s.torque_enabled == 1 && s.fault_flags == 0));
    assert!(!emu.snapshot(6).unwrap().torque_enabled);
}
