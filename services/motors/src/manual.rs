//! Some of NICO's joints by hand, outside the pipeline: what `mimic servo move`, `neutral`, `park`
//! and `calibrate` do with the servos. A [`JointBus`] opens the bus, checks that each chosen
//! joint's servo answers with its configured model, and then reads positions, switches torque
//! and moves joints slowly (never outside their limits, at most at the speed asked for).

use std::path::Path;
use std::time::{Duration, Instant};

use mimic_common::NicoJoint;
use mimic_nico::{JointConfig, NicoConfig};

use crate::bus::{open_bus_with_timeout, BusError, ServoBus};
use crate::control_table::{le_bytes, le_value, ControlTable};
use crate::controller::{protocol_name, retry};
use crate::motion::JointLimits;
use crate::servo_info::hardware_error_names;

#[derive(Debug, thiserror::Error)]
pub enum ManualError {
    #[error("serial port {port} does not exist (`mimic doctor` lists the serial ports it finds)")]
    PortMissing { port: String },
    #[error("cannot open serial port {port} at {baud} baud")]
    PortOpen {
        port: String,
        baud: u32,
        #[source]
        source: std::io::Error,
    },
    #[error("the NICO config has no joint {0}")]
    MissingJoint(String),
    #[error("servo {id} ({joint}) does not answer on {port} at {baud} baud with Protocol {protocol} (`mimic servo scan --port {port}` shows what answers)")]
    Absent {
        port: String,
        id: u8,
        joint: String,
        baud: u32,
        protocol: &'static str,
        #[source]
        source: BusError,
    },
    #[error("servo {id} ({joint}) on {port} is model {found}, the NICO config expects {model} ({expected})")]
    WrongModel { port: String, id: u8, joint: String, found: u16, expected: u16, model: &'static str },
    #[error("servo {id} ({joint}) reports a hardware error: {meaning}")]
    Hardware { id: u8, joint: String, meaning: String },
    #[error("servo {id} ({joint}) on {port}")]
    Servo {
        port: String,
        id: u8,
        joint: String,
        #[source]
        source: BusError,
    },
}

/// Where a slow move ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveOutcome {
    pub joint: NicoJoint,
    pub target_deg: f64,
    pub present_deg: f64,
    /// The joint reached its target within the tolerance before the timeout.
    pub settled: bool,
}

/// The bus with some of NICO's joints on it, identified.
pub struct JointBus {
    bus: Box<dyn ServoBus>,
    table: &'static ControlTable,
    port: String,
    joints: Vec<(NicoJoint, JointConfig)>,
}

impl std::fmt::Debug for JointBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JointBus").field("port", &self.port).finish_non_exhaustive()
    }
}

/// Time between two goals of a slow move.
const MOVE_PERIOD: Duration = Duration::from_millis(10);

impl JointBus {
    /// Opens `port` with `nico`'s bus settings and checks that each of `joints` answers with its
    /// configured model.
    pub fn open(
        nico: &NicoConfig,
        port: &Path,
        reply_timeout: Duration,
        joints: &[NicoJoint],
    ) -> Result<Self, ManualError> {
        let port_name = port.display().to_string();
        if !port.exists() {
            return Err(ManualError::PortMissing { port: port_name });
        }
        let (baud, protocol) = (nico.bus.baud, nico.bus.protocol);
        let bus = open_bus_with_timeout(port, baud, protocol, reply_timeout)
            .map_err(|source| ManualError::PortOpen { port: port_name.clone(), baud, source })?;
        let mut chosen = Vec::with_capacity(joints.len());
        for &j in joints {
            let cfg = nico.joint(j).cloned().ok_or_else(|| ManualError::MissingJoint(j.name()))?;
            chosen.push((j, cfg));
        }
        let mut this = Self { bus, table: ControlTable::for_protocol(protocol), port: port_name, joints: chosen };
        for k in 0..this.joints.len() {
            let (_, cfg) = &this.joints[k];
            let (id, name, model) = (cfg.servo_id, cfg.name.clone(), cfg.model);
            let expected = model.model_number(protocol);
            let found = retry(|| this.bus.ping(id)).map_err(|source| ManualError::Absent {
                port: this.port.clone(),
                id,
                joint: name.clone(),
                baud,
                protocol: protocol_name(protocol),
                source,
            })?;
            if found != expected {
                return Err(ManualError::WrongModel {
                    port: this.port.clone(),
                    id,
                    joint: name,
                    found,
                    expected,
                    model: model.name(),
                });
            }
        }
        Ok(this)
    }

    pub fn port(&self) -> &str {
        &self.port
    }

    fn config(&self, joint: NicoJoint) -> Result<&JointConfig, ManualError> {
        self.joints
            .iter()
            .find(|(j, _)| *j == joint)
            .map(|(_, c)| c)
            .ok_or_else(|| ManualError::MissingJoint(joint.name()))
    }

    fn servo_error(&self, cfg: &JointConfig, source: BusError) -> ManualError {
        ManualError::Servo { port: self.port.clone(), id: cfg.servo_id, joint: cfg.name.clone(), source }
    }

    /// The joint's present position, NICO degrees (and the servo's ticks).
    pub fn present(&mut self, joint: NicoJoint) -> Result<(f64, u32), ManualError> {
        let cfg = self.config(joint)?.clone();
        let r = self.table.present_position;
        let reply = retry(|| self.bus.read(cfg.servo_id, r.addr, r.size)).map_err(|e| self.servo_error(&cfg, e))?;
        let ticks = le_value(&reply.data);
        Ok((cfg.ticks_to_deg(ticks), ticks))
    }

    /// Hardware error bits of the joint's servo (0: none).
    pub fn hardware_error(&mut self, joint: NicoJoint) -> Result<u8, ManualError> {
        let cfg = self.config(joint)?.clone();
        let t = self.table;
        let reply = match t.hardware_error {
            Some(reg) => retry(|| self.bus.read(cfg.servo_id, reg.addr, reg.size)),
            None => retry(|| self.bus.read(cfg.servo_id, t.present_temperature.addr, 1)),
        }
        .map_err(|e| self.servo_error(&cfg, e))?;
        Ok(reply.hardware_error.unwrap_or_else(|| if t.hardware_error.is_some() { reply.data[0] } else { 0 }))
    }

    /// Switches the joint's torque off (it goes limp: the arm falls unless held) or on; on
    /// holds it where it is (the goal is set to the present position first).
    pub fn set_torque(&mut self, joint: NicoJoint, on: bool) -> Result<(), ManualError> {
        let cfg = self.config(joint)?.clone();
        let t = self.table;
        let id = cfg.servo_id;
        let bus = &mut self.bus;
        let r = (|| -> Result<(), BusError> {
            if on {
                let present = retry(|| bus.read(id, t.present_position.addr, t.present_position.size))?;
                retry(|| bus.write(id, t.goal_position.addr, &present.data))?;
            }
            retry(|| bus.write(id, t.torque_enable.addr, &[on as u8]))?;
            Ok(())
        })();
        r.map_err(|e| self.servo_error(&cfg, e))
    }

    /// Moves each joint from where it is to its target (clamped to its limits) at no more than
    /// `velocity_dps` (nor its `max_velocity_dps`), holding torque, until every joint is within
    /// `tolerance_deg` of its target or `timeout` passed. Torque stays on afterwards.
    pub fn move_slowly(
        &mut self,
        targets: &[(NicoJoint, f64)],
        velocity_dps: f64,
        tolerance_deg: f64,
        timeout: Duration,
    ) -> Result<Vec<MoveOutcome>, ManualError> {
        let t = self.table;
        let mut moving = Vec::with_capacity(targets.len());
        for &(joint, target) in targets {
            let cfg = self.config(joint)?.clone();
            let hardware = self.hardware_error(joint)?;
            if hardware != 0 {
                return Err(ManualError::Hardware {
                    id: cfg.servo_id,
                    joint: cfg.name.clone(),
                    meaning: hardware_error_names(hardware),
                });
            }
            self.set_torque(joint, true)?;
            let (present, _) = self.present(joint)?;
            let limits = JointLimits::from_joint(&cfg);
            let target = target.clamp(limits.min_deg, limits.max_deg);
            let speed = velocity_dps.min(limits.max_velocity_dps).max(0.0);
            moving.push((joint, cfg, limits, present.clamp(limits.min_deg, limits.max_deg), target, speed));
        }
        let start = Instant::now();
        let mut last = start;
        loop {
            let now = Instant::now();
            let dt_s = now.duration_since(last).as_secs_f64().min(0.1);
            last = now;
            let mut items = Vec::with_capacity(moving.len());
            for (_, cfg, limits, commanded, target, speed) in &mut moving {
                let step = (*target - *commanded).clamp(-*speed * dt_s, *speed * dt_s);
                *commanded = (*commanded + step).clamp(limits.min_deg, limits.max_deg);
                items.push((cfg.servo_id, le_bytes(cfg.deg_to_ticks(*commanded), t.goal_position.size)));
            }
            self.bus
                .sync_write(t.goal_position.addr, t.goal_position.size, &items)
                .map_err(|e| self.servo_error(&moving[0].1, e))?;
            let all_commanded = moving.iter().all(|m| m.3 == m.4);
            if all_commanded || now.duration_since(start) > timeout {
                let mut outcomes = Vec::with_capacity(moving.len());
                let mut settled_all = true;
                for (joint, _, _, _, target, _) in &moving {
                    let (present, _) = self.present(*joint)?;
                    let settled = (present - *target).abs() <= tolerance_deg;
                    settled_all &= settled;
                    outcomes.push(MoveOutcome { joint: *joint, target_deg: *target, present_deg: present, settled });
                }
                if settled_all || now.duration_since(start) > timeout {
                    return Ok(outcomes);
                }
            }
            std::thread::sleep(MOVE_PERIOD);
        }
    }
}
