//! The motor controller: opens the bus (or the in-process emulator), identifies every servo,
//! and runs one control cycle per [`MotorController::step`].

use std::path::{Path, PathBuf};

use mimic_common::{fault, robot_mode, MotorGoals, NicoJoint, RobotState, SampleMeta, ServoState};
use mimic_nico::{JointConfig, NicoConfig, Protocol};

use crate::bus::{open_bus_with_timeout, BusError, ServoBus};
use crate::config::{ExitAction, MotionMode, MotorsConfig, WatchdogAction};
use crate::control_table::{le_bytes, le_value, ControlTable};
use crate::emulator::{Emulator, EmulatorConfig, EmulatorError};
use crate::motion::{rate_limit, JointLimits, SequenceEvent, SequenceRunner, Watchdog, N};
use mimic_common::clock::monotonic_ns;

pub fn protocol_name(p: Protocol) -> &'static str {
    match p {
        Protocol::V1 => "1.0",
        Protocol::V2 => "2.0",
    }
}

#[derive(Debug, thiserror::Error)]
pub enum MotorError {
    #[error("serial port {port} does not exist (expected NICO's servo bus there; for a simulated NICO run `mimic servo-sim --link {port}` or set simulate = true in config/motors.toml)")]
    PortMissing { port: String },
    #[error("cannot open serial port {port} at {baud} baud: {source}")]
    PortOpen { port: String, baud: u32, source: std::io::Error },
    #[error("no servo answered on {port} at {baud} baud with Protocol {protocol}: expected ids {ids:?}; check the baud rate, the protocol (MX firmware 1.0 vs 2.0) and the servo power")]
    NoAnswer { port: String, baud: u32, protocol: &'static str, ids: Vec<u8> },
    #[error("servo {id} ({joint}, expected {model}) did not answer on {port}: {source}")]
    ServoAbsent { port: String, id: u8, joint: String, model: &'static str, source: BusError },
    #[error("servo {id} ({joint}) on {port} has model number {found}, expected {expected} ({model} with Protocol {protocol} firmware)")]
    WrongModel {
        port: String,
        id: u8,
        joint: String,
        found: u16,
        expected: u16,
        model: &'static str,
        protocol: &'static str,
    },
    #[error("setting up servo {id} ({joint}) on {port}: {source}")]
    Setup { port: String, id: u8, joint: String, source: BusError },
    #[error("servo bus {port} failed: {source}")]
    Bus { port: String, source: BusError },
    #[error("config/nico.toml lacks joint {0}")]
    MissingJoint(String),
    #[error("servo emulator: {0}")]
    Emulator(#[from] EmulatorError),
}

/// Per-servo bookkeeping of read failures.
#[derive(Debug, Clone, Copy, Default)]
struct Health {
    present: bool,
    consecutive_failures: u32,
    next_retry_ns: u64,
    /// Flags last logged, so a lasting fault is logged once, not every cycle.
    logged_flags: u8,
    /// The hardware error bits the servo last reported: non-zero, its joint is not commanded.
    hardware: u8,
    /// Rechecks (every `fault_retry_ms`) that still found the hardware error.
    hardware_checks: u32,
}

impl Health {
    /// Goals are sent to this servo: it answered at start and reports no hardware error.
    fn commanded(&self) -> bool {
        self.present && self.hardware == 0
    }
}

const FAILURES_BEFORE_BACKOFF: u32 = 3;

/// A joint moving at the ramp's speed at most, until it has caught up with its goal or `until_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ramp {
    speed_dps: f64,
    until_ns: u64,
}

/// A ramping joint this close to its goal has arrived there (the velocity limit lands on the
/// goal exactly): the ramp is over.
const RAMP_ARRIVED_DEG: f64 = 1e-6;
/// The slowest ramp of a timed ramp (a joint a degree away still arrives in reasonable time).
const MIN_RAMP_DPS: f64 = 2.0;

/// Drives NICO's twelve arm servos. See the crate docs for the cycle.
pub struct MotorController {
    bus: Box<dyn ServoBus>,
    table: &'static ControlTable,
    cfg: MotorsConfig,
    joints: Vec<JointConfig>,
    limits: [JointLimits; N],
    port: String,
    emulator: Option<Emulator>,
    health: [Health; N],
    commanded_deg: [f64; N],
    target_deg: [f64; N],
    target_speed_dps: [f64; N],
    /// Latest streamed goal per joint (tracking mode).
    goal_deg: [f64; N],
    watchdog: Watchdog,
    sequence: Option<SequenceRunner>,
    last_step_ns: Option<u64>,
    last_read_ns: Option<u64>,
    state: RobotState,
    /// Meta of the last accepted goals (frame id and capture stamp carried into the state).
    goal_meta: SampleMeta,
    torque_on: bool,
    shut_down: bool,
    /// Per joint: the ramp it is on (start, first goal, a cleared hardware error).
    ramp: [Option<Ramp>; N],
    /// Per joint: a ramp starts at the next cycle (its speed needs that cycle's target).
    ramp_pending: [bool; N],
    /// The motion sequence's clock (it stands still while the running group ramps).
    sequence_clock_ns: u64,
    last_sequence_ns: Option<u64>,
}

impl std::fmt::Debug for MotorController {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MotorController")
            .field("port", &self.port)
            .field("protocol", &self.table.protocol)
            .finish_non_exhaustive()
    }
}

impl MotorController {
    /// Opens the bus (or starts the emulator when `cfg.simulate`), pings and identifies every
    /// servo, sets the servo-side profiles, holds each servo where it is and enables torque.
    pub fn open(nico: &NicoConfig, cfg: &MotorsConfig) -> Result<Self, MotorError> {
        if cfg.simulate {
            let emulator = Emulator::start(EmulatorConfig::from_nico(nico))?;
            let port = emulator.port_path().to_path_buf();
            Self::open_port(nico, cfg, &port, Some(emulator))
        } else {
            Self::open_port(nico, cfg, Path::new(&nico.bus.port), None)
        }
    }

    /// Like [`Self::open`] on an explicit port (ignores `simulate`); `emulator` is kept alive
    /// with the controller.
    pub fn open_port(
        nico: &NicoConfig,
        cfg: &MotorsConfig,
        port: &Path,
        emulator: Option<Emulator>,
    ) -> Result<Self, MotorError> {
        let port_name = port.display().to_string();
        let protocol = nico.bus.protocol;
        if !port.exists() {
            return Err(MotorError::PortMissing { port: port_name });
        }
        let timeout = std::time::Duration::from_millis(cfg.reply_timeout_ms);
        let bus = open_bus_with_timeout(port, nico.bus.baud, protocol, timeout)
            .map_err(|source| MotorError::PortOpen { port: port_name.clone(), baud: nico.bus.baud, source })?;
        let mut joints = Vec::with_capacity(N);
        for j in NicoJoint::all() {
            joints.push(nico.joint(j).cloned().ok_or_else(|| MotorError::MissingJoint(j.name()))?);
        }
        let limits: [JointLimits; N] = std::array::from_fn(|i| JointLimits::from_joint(&joints[i]));
        let neutral: [f64; N] = std::array::from_fn(|i| limits[i].neutral_deg);
        let mut c = Self {
            bus,
            table: ControlTable::for_protocol(protocol),
            cfg: cfg.clone(),
            joints,
            limits,
            port: port_name,
            emulator,
            health: [Health::default(); N],
            commanded_deg: neutral,
            target_deg: neutral,
            target_speed_dps: [cfg.neutral_velocity_dps; N],
            goal_deg: neutral,
            watchdog: Watchdog::new(cfg.watchdog_ms * 1_000_000),
            sequence: None,
            last_step_ns: None,
            last_read_ns: None,
            state: RobotState::default(),
            goal_meta: SampleMeta::default(),
            torque_on: false,
            shut_down: false,
            ramp: [None; N],
            ramp_pending: [false; N],
            sequence_clock_ns: 0,
            last_sequence_ns: None,
        };
        c.identify(nico)?;
        c.set_up()?;
        if cfg.mode == MotionMode::Sequence {
            c.sequence = Some(SequenceRunner::new(&cfg.sequence, neutral));
        }
        Ok(c)
    }

    fn identify(&mut self, nico: &NicoConfig) -> Result<(), MotorError> {
        let protocol = self.table.protocol;
        let mut absent = Vec::new();
        for (i, j) in self.joints.iter().enumerate() {
            let expected = j.model.model_number(protocol);
            match retry(|| self.bus.ping(j.servo_id)) {
                Ok(found) if found == expected => self.health[i].present = true,
                Ok(found) => {
                    return Err(MotorError::WrongModel {
                        port: self.port.clone(),
                        id: j.servo_id,
                        joint: j.name.clone(),
                        found,
                        expected,
                        model: j.model.name(),
                        protocol: protocol_name(protocol),
                    })
                }
                Err(BusError::Io(e)) => {
                    return Err(MotorError::Bus { port: self.port.clone(), source: BusError::Io(e) })
                }
                Err(e) => absent.push((i, e)),
            }
        }
        if absent.len() == self.joints.len() {
            return Err(MotorError::NoAnswer {
                port: self.port.clone(),
                baud: nico.bus.baud,
                protocol: protocol_name(protocol),
                ids: self.joints.iter().map(|j| j.servo_id).collect(),
            });
        }
        for (i, e) in absent {
            let j = &self.joints[i];
            if self.cfg.require_all_servos {
                return Err(MotorError::ServoAbsent {
                    port: self.port.clone(),
                    id: j.servo_id,
                    joint: j.name.clone(),
                    model: j.model.name(),
                    source: e,
                });
            }
            tracing::error!(port = %self.port, id = j.servo_id, joint = %j.name, error = %e, "servo absent; continuing without it");
            self.state.servos[i].fault_flags |= fault::ABSENT;
        }
        Ok(())
    }

    fn setup_error(&self, i: usize, source: BusError) -> MotorError {
        MotorError::Setup {
            port: self.port.clone(),
            id: self.joints[i].servo_id,
            joint: self.joints[i].name.clone(),
            source,
        }
    }

    fn set_up(&mut self) -> Result<(), MotorError> {
        let t = self.table;
        let velocity_raw = (self.cfg.profile_velocity_dps / t.velocity_unit_dps())
            .round()
            .max(if self.cfg.profile_velocity_dps > 0.0 { 1.0 } else { 0.0 });
        let velocity_raw = velocity_raw.min(match t.protocol {
            Protocol::V1 => 1023.0,
            Protocol::V2 => 32767.0,
        }) as u32;
        let accel_raw = (self.cfg.profile_acceleration_dps2 / t.acceleration_unit_dps2()).round();
        let accel_raw = accel_raw.min(match t.protocol {
            Protocol::V1 => 254.0,
            Protocol::V2 => 32767.0,
        }) as u32;
        for i in 0..N {
            if !self.health[i].present {
                continue;
            }
            let id = self.joints[i].servo_id;
            let bus = &mut self.bus;
            let r = (|| -> Result<(u32, u8), BusError> {
                retry(|| bus.write(id, t.profile_velocity.addr, &le_bytes(velocity_raw, t.profile_velocity.size)))?;
                retry(|| {
                    bus.write(id, t.profile_acceleration.addr, &le_bytes(accel_raw, t.profile_acceleration.size))
                })?;
                // Hold where the servo is: enabling torque must not jump to a stale goal.
                let present = retry(|| bus.read(id, t.present_position.addr, t.present_position.size))?;
                let ticks = le_value(&present.data);
                // A servo in a hardware error shutdown refuses torque: it starts uncommanded.
                let hardware = match (present.hardware_error, t.hardware_error) {
                    (Some(bits), _) => bits,
                    (None, Some(reg)) => retry(|| bus.read(id, reg.addr, reg.size))?.data[0],
                    (None, None) => 0,
                };
                if hardware == 0 {
                    retry(|| bus.write(id, t.goal_position.addr, &le_bytes(ticks, t.goal_position.size)))?;
                    retry(|| bus.write(id, t.torque_enable.addr, &[1]))?;
                }
                Ok((ticks, hardware))
            })();
            match r {
                Ok((ticks, hardware)) => {
                    let deg = self.joints[i].ticks_to_deg(ticks);
                    let (min, max) = (self.limits[i].min_deg, self.limits[i].max_deg);
                    if !(min..=max).contains(&deg) {
                        tracing::warn!(joint = %self.joints[i].name, present_deg = deg, limits_deg = ?[min, max], "the joint starts outside its limits: its first goal is the nearest limit");
                    }
                    self.commanded_deg[i] = deg.clamp(min, max);
                    self.ramp_pending[i] = true;
                    if hardware != 0 {
                        self.on_hardware_error(i, hardware, monotonic_ns());
                    }
                }
                Err(e @ BusError::Io(_)) => return Err(self.setup_error(i, e)),
                Err(e) if self.cfg.require_all_servos => return Err(self.setup_error(i, e)),
                Err(e) => {
                    tracing::error!(port = %self.port, id, error = %e, "servo set-up failed; continuing without it");
                    self.health[i].present = false;
                    self.state.servos[i].fault_flags |= e.fault_bit() | fault::ABSENT;
                }
            }
        }
        self.torque_on = true;
        Ok(())
    }

    /// Seconds between cycles at `cycle_hz`, in ns.
    pub fn cycle_period_ns(&self) -> u64 {
        (1e9 / self.cfg.cycle_hz).round() as u64
    }

    /// The port the driver talks to (the emulator's pty when simulating).
    pub fn port(&self) -> &str {
        &self.port
    }

    /// The in-process emulator, when `simulate` is on (for tests and fault injection).
    pub fn emulator(&self) -> Option<&Emulator> {
        self.emulator.as_ref()
    }

    /// Goals the controller sends this cycle (after limits and velocity limits), NICO degrees.
    pub fn commanded_deg(&self) -> &[f64; N] {
        &self.commanded_deg
    }

    pub fn joints(&self) -> &[JointConfig] {
        &self.joints
    }

    /// Accepts new goals. Entries with `fresh == 0`, a non-finite angle or a servo id that is
    /// not the joint's (0 = unspecified) are ignored; the rest are clamped to the joint limits.
    /// Any fresh entry feeds the watchdog. `goal_ticks` is ignored: ticks are computed from
    /// the clamped degrees, so the limits are enforced in one place.
    pub fn submit_goals(&mut self, goals: &MotorGoals, now_ns: u64) {
        let mut pose = [None; N];
        for (i, g) in goals.goals.iter().enumerate() {
            if g.fresh == 0 {
                continue;
            }
            let j = &self.joints[i];
            if g.servo_id != 0 && g.servo_id != j.servo_id {
                tracing::warn!(joint = %j.name, expected = j.servo_id, got = g.servo_id, "goal for the wrong servo id ignored");
                continue;
            }
            pose[i] = self.limits[i].sanitize(g.goal_deg as f64);
        }
        if pose.iter().all(Option::is_none) {
            return;
        }
        self.watchdog.feed(now_ns);
        self.goal_meta = SampleMeta::derived(&goals.meta, now_ns);
        for (goal, new) in self.goal_deg.iter_mut().zip(pose) {
            if let Some(v) = new {
                *goal = v;
            }
        }
        if let Some(seq) = &mut self.sequence {
            seq.submit(pose);
        }
    }

    /// One control cycle: choose targets (mode, watchdog), apply limits and velocity limits,
    /// sync-write all goals, and read the servos back when the read period is due. Servo
    /// faults are reported in the returned state; only a failure of the port itself is an error.
    pub fn step(&mut self, now_ns: u64) -> Result<RobotState, MotorError> {
        let dt_s = match self.last_step_ns {
            // Cap dt: after a stall the arm must not jump by a long interval's worth of motion.
            Some(last) => (now_ns.saturating_sub(last) as f64 * 1e-9).min(0.1),
            None => 0.0,
        };
        self.last_step_ns = Some(now_ns);
        let mode = self.choose_targets(now_ns);
        let was_waiting = matches!(self.state.mode, robot_mode::IDLE | robot_mode::WATCHDOG_HOLD);
        if was_waiting && matches!(mode, robot_mode::TRACKING | robot_mode::SEQUENCE) {
            // The first goal (or the first after the watchdog fired): every joint ramps from
            // where it is to it.
            self.ramp_pending = [true; N];
        }
        let speeds = self.ramped_speeds(now_ns);
        let before = self.commanded_deg;
        rate_limit(&mut self.commanded_deg, &self.target_deg, &speeds, &self.limits, dt_s);
        // A joint that is not commanded (its servo absent or in a hardware error) stays where
        // it was last sent: its goal in the state is not a move that never happens.
        for i in (0..N).filter(|&i| !self.health[i].commanded()) {
            self.commanded_deg[i] = before[i];
        }
        self.end_arrived_ramps();

        if self.torque_on {
            let t = self.table;
            let items: Vec<(u8, Vec<u8>)> = (0..N)
                .filter(|&i| self.health[i].commanded())
                .map(|i| {
                    (
                        self.joints[i].servo_id,
                        le_bytes(self.joints[i].deg_to_ticks(self.commanded_deg[i]), t.goal_position.size),
                    )
                })
                .collect();
            if !items.is_empty() {
                self.bus
                    .sync_write(t.goal_position.addr, t.goal_position.size, &items)
                    .map_err(|source| MotorError::Bus { port: self.port.clone(), source })?;
            }
        }

        let read_due = self
            .last_read_ns
            .is_none_or(|last| now_ns.saturating_sub(last) >= self.cfg.state_read_period_ms * 1_000_000);
        if read_due {
            self.last_read_ns = Some(now_ns);
            self.read_states(now_ns)?;
        } else {
            for s in &mut self.state.servos {
                s.fresh = 0;
            }
        }
        for i in 0..N {
            let s = &mut self.state.servos[i];
            s.servo_id = self.joints[i].servo_id;
            s.goal_deg = self.commanded_deg[i] as f32;
            s.torque_enabled = (self.torque_on && self.health[i].commanded()) as u8;
        }
        self.state.mode = mode;
        // The state derives from the goals it executes: their frame id and capture stamp, and
        // when they arrived here (the service sets published_ns).
        self.state.meta = self.goal_meta;
        Ok(self.state)
    }

    /// Where joint `i`'s ramp leads: its latest goal once goals arrive, else its target (the
    /// neutral pose before the first goal).
    fn ramp_goal_deg(&self, i: usize) -> f64 {
        if self.watchdog.ever_fed() {
            self.goal_deg[i]
        } else {
            self.target_deg[i]
        }
    }

    /// Starts the pending ramps and ends those that ran out; the cycle's speeds, each ramping
    /// joint at most at its ramp's speed.
    fn ramped_speeds(&mut self, now_ns: u64) -> [f64; N] {
        let mut speeds = self.target_speed_dps;
        for (i, speed) in speeds.iter_mut().enumerate() {
            let distance = (self.ramp_goal_deg(i) - self.commanded_deg[i]).abs();
            if std::mem::take(&mut self.ramp_pending[i]) {
                let (speed_dps, duration_s) = if self.cfg.start_ramp_ms > 0 {
                    let secs = self.cfg.start_ramp_ms as f64 / 1000.0;
                    ((distance / secs).max(MIN_RAMP_DPS), secs)
                } else {
                    let v = self.cfg.start_ramp_velocity_dps;
                    (v, distance / v)
                };
                // A ramp that cannot catch a goal moving on (a person who keeps moving) ends
                // anyway: after twice its time, plus the motion sequence's groups that may come
                // first.
                let sequence_s: f64 = match self.cfg.mode {
                    MotionMode::Sequence => self.cfg.sequence.groups.iter().map(|g| g.timeout_ms as f64 / 1000.0).sum(),
                    MotionMode::Tracking => 0.0,
                };
                let until_ns = now_ns + ((2.0 * duration_s + sequence_s + 1.0) * 1e9) as u64;
                self.ramp[i] = Some(Ramp { speed_dps, until_ns });
            }
            if let Some(r) = self.ramp[i] {
                if now_ns >= r.until_ns {
                    self.ramp[i] = None;
                } else {
                    *speed = speed.min(r.speed_dps);
                }
            }
        }
        speeds
    }

    /// Ends the ramps of the joints that arrived at their goal this cycle.
    fn end_arrived_ramps(&mut self) {
        for i in 0..N {
            if self.ramp[i].is_some() && (self.ramp_goal_deg(i) - self.commanded_deg[i]).abs() < RAMP_ARRIVED_DEG {
                self.ramp[i] = None;
            }
        }
    }

    /// Whether joint `i` is on its ramp (start, first goal, a cleared hardware error).
    pub fn ramping(&self, i: usize) -> bool {
        self.ramp_pending[i] || self.ramp[i].is_some()
    }

    fn choose_targets(&mut self, now_ns: u64) -> u8 {
        if !self.torque_on {
            return robot_mode::STOPPED;
        }
        let neutral: [f64; N] = std::array::from_fn(|i| self.limits[i].neutral_deg);
        let neutral_speed: [f64; N] =
            std::array::from_fn(|i| self.cfg.neutral_velocity_dps.min(self.limits[i].max_velocity_dps));
        let tracking_speed: [f64; N] = std::array::from_fn(|i| self.limits[i].max_velocity_dps);
        let expired = self.watchdog.expired(now_ns);
        // The sequence's clock: time a group's joints spend on their ramp is planned slowness,
        // not a joint failing to settle, so it does not count against the group's timeout.
        let elapsed_ns = self.last_sequence_ns.map_or(0, |last| now_ns.saturating_sub(last));
        self.last_sequence_ns = Some(now_ns);
        let group_ramping = self
            .sequence
            .as_ref()
            .and_then(|seq| seq.active_joints())
            .is_some_and(|joints| joints.iter().any(|&i| self.ramp[i].is_some() || self.ramp_pending[i]));
        if !group_ramping {
            self.sequence_clock_ns += elapsed_ns;
        }
        let sequence_now_ns = self.sequence_clock_ns;
        if let Some(seq) = &mut self.sequence {
            let present = {
                let s = &self.state.servos;
                std::array::from_fn(|i| (s[i].fresh != 0).then_some(s[i].present_position_deg as f64))
            };
            let mut targets = self.target_deg;
            let running_before = seq.is_running();
            for ev in seq.step(sequence_now_ns, &present, &mut targets) {
                match ev {
                    SequenceEvent::TimedOut { group } => {
                        tracing::warn!(%group, "motion sequence: group did not settle before its timeout")
                    }
                    ev => tracing::debug!(?ev, "motion sequence"),
                }
            }
            if !self.watchdog.ever_fed() {
                self.target_deg = neutral;
                self.target_speed_dps = neutral_speed;
                return robot_mode::IDLE;
            }
            if !running_before && !seq.is_running() && expired {
                return self.watchdog_targets(neutral, neutral_speed);
            }
            self.target_deg = targets;
            self.target_speed_dps = tracking_speed;
            return robot_mode::SEQUENCE;
        }
        if !self.watchdog.ever_fed() {
            self.target_deg = neutral;
            self.target_speed_dps = neutral_speed;
            return robot_mode::IDLE;
        }
        if expired {
            return self.watchdog_targets(neutral, neutral_speed);
        }
        self.target_deg = self.goal_deg;
        self.target_speed_dps = tracking_speed;
        robot_mode::TRACKING
    }

    fn watchdog_targets(&mut self, neutral: [f64; N], neutral_speed: [f64; N]) -> u8 {
        if self.state.mode != robot_mode::WATCHDOG_HOLD {
            tracing::warn!(watchdog_ms = self.cfg.watchdog_ms, action = ?self.cfg.watchdog_action, "no fresh goal: watchdog fired");
        }
        match self.cfg.watchdog_action {
            WatchdogAction::Hold => {
                self.target_deg = self.commanded_deg;
                self.target_speed_dps = [0.0; N];
            }
            WatchdogAction::Neutral => {
                self.target_deg = neutral;
                self.target_speed_dps = neutral_speed;
            }
        }
        robot_mode::WATCHDOG_HOLD
    }

    fn read_states(&mut self, now_ns: u64) -> Result<(), MotorError> {
        let t = self.table;
        let block = t.state_block;
        let due: Vec<usize> =
            (0..N).filter(|&i| self.health[i].present && now_ns >= self.health[i].next_retry_ns).collect();
        for s in &mut self.state.servos {
            s.fresh = 0;
        }
        if due.is_empty() {
            return Ok(());
        }
        let ids: Vec<u8> = due.iter().map(|&i| self.joints[i].servo_id).collect();
        let results = self
            .bus
            .sync_read(&ids, block.addr, block.size)
            .map_err(|source| MotorError::Bus { port: self.port.clone(), source })?;
        for (&i, result) in due.iter().zip(results) {
            match result {
                Ok(reply) => {
                    let hardware = match reply.hardware_error {
                        Some(h) => h,
                        None if reply.alert => match t.hardware_error {
                            Some(reg) => match self.bus.read(reply.id, reg.addr, reg.size) {
                                Ok(r) => r.data[0],
                                Err(e) => {
                                    tracing::warn!(id = reply.id, error = %e, "reading the hardware error status failed");
                                    0xFF
                                }
                            },
                            None => 0,
                        },
                        None => 0,
                    };
                    self.decode_state(i, &reply.data, hardware);
                    self.health[i].consecutive_failures = 0;
                    self.on_hardware_error(i, hardware, now_ns);
                }
                Err(e) => self.record_failure(i, &e, now_ns),
            }
            self.log_fault_changes(i);
        }
        Ok(())
    }

    fn decode_state(&mut self, i: usize, data: &[u8], hardware_error: u8) {
        let t = self.table;
        let field = |r: crate::control_table::Register| {
            let at = (r.addr - t.state_block.addr) as usize;
            le_value(&data[at..at + r.size as usize])
        };
        let j = &self.joints[i];
        let ticks = field(t.present_position);
        let s = &mut self.state.servos[i];
        s.present_ticks = ticks;
        s.present_position_deg = j.ticks_to_deg(ticks) as f32;
        s.present_velocity_dps = (j.orientation.sign() * t.decode_velocity_dps(field(t.present_velocity))) as f32;
        s.present_load_pct = t.decode_load_pct(field(t.present_load)) as f32;
        s.voltage_v = t.voltage_v(field(t.present_voltage)) as f32;
        s.temperature_c = field(t.present_temperature) as u8;
        s.hardware_error = hardware_error;
        s.fault_flags = if hardware_error != 0 { fault::HARDWARE } else { 0 };
        s.fresh = 1;
    }

    /// A servo's hardware error status, as just read: a new error stops its joint being
    /// commanded (the others go on); while it lasts it is rechecked every `fault_retry_ms`, with a
    /// clear error after 3 rechecks; once it clears, torque comes back holding where the servo
    /// is and the joint ramps back to its goal.
    fn on_hardware_error(&mut self, i: usize, bits: u8, now_ns: u64) {
        use crate::servo_info::{hardware_error_advice, hardware_error_names};
        let retry_ms = self.cfg.fault_retry_ms;
        let joint = self.joints[i].name.clone();
        let id = self.joints[i].servo_id;
        let h = &mut self.health[i];
        match (h.hardware, bits) {
            (0, 0) => {}
            (0, _) => {
                h.hardware = bits;
                h.hardware_checks = 0;
                h.next_retry_ns = now_ns + retry_ms * 1_000_000;
                let s = &mut self.state.servos[i];
                s.hardware_error = bits;
                s.fault_flags |= fault::HARDWARE;
                tracing::error!(
                    %joint,
                    id,
                    hardware_error = format!("{bits:#04x}"),
                    meaning = %hardware_error_names(bits),
                    "servo hardware error: {joint} is no longer commanded (the other joints go on); rechecked every {retry_ms} ms"
                );
            }
            (_, 0) => {
                let t = self.table;
                let ticks = self.state.servos[i].present_ticks;
                let bus = &mut self.bus;
                let resumed = retry(|| bus.write(id, t.goal_position.addr, &le_bytes(ticks, t.goal_position.size)))
                    .and_then(|_| retry(|| bus.write(id, t.torque_enable.addr, &[1])));
                match resumed {
                    Ok(_) => {
                        let h = &mut self.health[i];
                        h.hardware = 0;
                        h.hardware_checks = 0;
                        let l = &self.limits[i];
                        self.commanded_deg[i] = self.joints[i].ticks_to_deg(ticks).clamp(l.min_deg, l.max_deg);
                        self.ramp_pending[i] = true;
                        tracing::info!(%joint, id, "servo hardware error cleared: {joint} is commanded again, ramping from where it is");
                    }
                    Err(e) => {
                        self.health[i].next_retry_ns = now_ns + retry_ms * 1_000_000;
                        tracing::warn!(%joint, id, error = %e, "servo hardware error cleared, but torque does not come back; retrying");
                    }
                }
            }
            (_, _) => {
                h.hardware = bits;
                h.hardware_checks += 1;
                h.next_retry_ns = now_ns + retry_ms * 1_000_000;
                if h.hardware_checks == FAILURES_BEFORE_BACKOFF {
                    tracing::error!(
                        %joint,
                        id,
                        hardware_error = format!("{bits:#04x}"),
                        "servo {id} ({joint}) still reports {} after {FAILURES_BEFORE_BACKOFF} checks {retry_ms} ms apart: \
                         the joint stays uncommanded until the error clears. {}",
                        hardware_error_names(bits),
                        hardware_error_advice(bits)
                    );
                }
            }
        }
    }

    fn record_failure(&mut self, i: usize, e: &BusError, now_ns: u64) {
        let h = &mut self.health[i];
        h.consecutive_failures += 1;
        if h.consecutive_failures >= FAILURES_BEFORE_BACKOFF {
            h.next_retry_ns = now_ns + self.cfg.fault_retry_ms * 1_000_000;
        }
        let s = &mut self.state.servos[i];
        s.fault_flags = e.fault_bit() | (s.fault_flags & fault::HARDWARE);
        s.fresh = 0;
        if h.consecutive_failures == 1 || h.consecutive_failures == FAILURES_BEFORE_BACKOFF {
            tracing::warn!(port = %self.port, joint = %self.joints[i].name, error = %e, failures = h.consecutive_failures, "servo read failed");
        }
    }

    /// Logs a servo answering again (hardware errors: [`Self::on_hardware_error`]).
    fn log_fault_changes(&mut self, i: usize) {
        let s = self.state.servos[i];
        let h = &mut self.health[i];
        if s.fault_flags == 0 && h.logged_flags != 0 {
            tracing::info!(joint = %self.joints[i].name, "servo answers again");
        }
        h.logged_flags = s.fault_flags;
    }

    /// Torque off or hold, per `on_exit`. Idempotent; also run on drop.
    pub fn shutdown(&mut self) -> Result<(), MotorError> {
        if self.shut_down {
            return Ok(());
        }
        self.shut_down = true;
        match self.cfg.on_exit {
            ExitAction::Hold => {
                tracing::info!("motors: exit with torque held");
                Ok(())
            }
            ExitAction::Park => {
                if let Err(e) = self.park() {
                    tracing::error!(error = %e, "motors: parking failed; turning torque off where the arms are");
                }
                self.torque_off()
            }
            ExitAction::TorqueOff => self.torque_off(),
        }
    }

    /// Moves every commanded joint to its rest pose at `park_velocity_dps` (never faster than
    /// the joint's own limit), one control cycle at a time, until each is within
    /// `park_tolerance_deg` of it or `park_timeout_ms` passed.
    fn park(&mut self) -> Result<(), MotorError> {
        if !self.torque_on {
            return Ok(());
        }
        let rest: [f64; N] = std::array::from_fn(|i| self.joints[i].rest_deg());
        let speed: [f64; N] = std::array::from_fn(|i| self.cfg.park_velocity_dps.min(self.limits[i].max_velocity_dps));
        let period = std::time::Duration::from_nanos(self.cycle_period_ns().max(1_000_000));
        let started_ns = monotonic_ns();
        let deadline_ns = started_ns + self.cfg.park_timeout_ms * 1_000_000;
        tracing::info!(
            velocity_dps = self.cfg.park_velocity_dps,
            timeout_ms = self.cfg.park_timeout_ms,
            "motors: parking the arms at their rest pose"
        );
        let t = self.table;
        let mut last_ns = started_ns;
        loop {
            let now_ns = monotonic_ns();
            let dt_s = (now_ns.saturating_sub(last_ns) as f64 * 1e-9).min(0.1);
            last_ns = now_ns;
            rate_limit(&mut self.commanded_deg, &rest, &speed, &self.limits, dt_s);
            let items: Vec<(u8, Vec<u8>)> = (0..N)
                .filter(|&i| self.health[i].commanded())
                .map(|i| {
                    let ticks = self.joints[i].deg_to_ticks(self.commanded_deg[i]);
                    (self.joints[i].servo_id, le_bytes(ticks, t.goal_position.size))
                })
                .collect();
            if !items.is_empty() {
                self.bus
                    .sync_write(t.goal_position.addr, t.goal_position.size, &items)
                    .map_err(|source| MotorError::Bus { port: self.port.clone(), source })?;
            }
            self.read_states(now_ns)?;
            let away: Vec<&str> = (0..N)
                .filter(|&i| self.health[i].commanded())
                .filter(|&i| {
                    let s = &self.state.servos[i];
                    s.fresh == 0 || (s.present_position_deg as f64 - rest[i]).abs() > self.cfg.park_tolerance_deg
                })
                .map(|i| self.joints[i].name.as_str())
                .collect();
            if away.is_empty() {
                tracing::info!(elapsed_ms = (now_ns - started_ns) / 1_000_000, "motors: parked");
                return Ok(());
            }
            if now_ns >= deadline_ns {
                tracing::warn!(timeout_ms = self.cfg.park_timeout_ms, not_at_rest = ?away, "motors: the arms did not settle at their rest pose in time");
                return Ok(());
            }
            std::thread::sleep(period);
        }
    }

    /// Disables torque on every servo: one broadcast, then an acknowledged write to each.
    fn torque_off(&mut self) -> Result<(), MotorError> {
        self.torque_on = false;
        let t = self.table;
        let items: Vec<(u8, Vec<u8>)> =
            (0..N).filter(|&i| self.health[i].present).map(|i| (self.joints[i].servo_id, vec![0])).collect();
        // One broadcast reaches every servo even if one of them stopped answering...
        self.bus
            .sync_write(t.torque_enable.addr, 1, &items)
            .map_err(|source| MotorError::Bus { port: self.port.clone(), source })?;
        // ... then an acknowledged write to each servo that answers, to be sure.
        let mut unconfirmed = Vec::new();
        for i in (0..N).filter(|&i| self.health[i].present && self.health[i].consecutive_failures == 0) {
            let id = self.joints[i].servo_id;
            if let Err(e) = self.bus.write(id, t.torque_enable.addr, &[0]) {
                unconfirmed.push((id, e.to_string()));
            }
        }
        if unconfirmed.is_empty() {
            tracing::info!("motors: torque off");
        } else {
            tracing::warn!(?unconfirmed, "motors: torque off broadcast, not confirmed by some servos");
        }
        Ok(())
    }

    /// Where the driver's port lives (for logs).
    pub fn port_path(&self) -> PathBuf {
        PathBuf::from(&self.port)
    }
}

impl Drop for MotorController {
    fn drop(&mut self) {
        if let Err(e) = self.shutdown() {
            tracing::error!(error = %e, "motors: shutdown on drop failed");
        }
    }
}

/// Start-up transactions are retried (3 tries) on a lost or damaged reply: one glitch must not
/// fail the start, and a servo that is really absent costs only two more timeouts.
pub(crate) fn retry<T>(mut f: impl FnMut() -> Result<T, BusError>) -> Result<T, BusError> {
    let mut last = None;
    for _ in 0..3 {
        match f() {
            Err(e @ (BusError::Timeout { .. } | BusError::Checksum { .. })) => last = Some(e),
            r => return r,
        }
    }
    Err(last.expect("three tries"))
}

pub use crate::servo_info::hardware_error_names;

/// A joint's state as the robot view uses it.
pub fn present_positions_deg(state: &RobotState) -> [f64; N] {
    std::array::from_fn(|i| {
        let s: &ServoState = &state.servos[i];
        s.present_position_deg as f64
    })
}
