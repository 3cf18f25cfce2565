//! One emulated MX servo: its control table, first-order motion towards the goal limited by the
//! profile velocity, and injected faults.

use std::collections::VecDeque;

use mimic_nico::{Protocol, ServoModel};

use crate::control_table::{le_bytes, le_value, ControlTable, Register};

/// Faults a test (or `mimic servo-sim`) can inject into one servo.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Fault {
    /// The servo stays silent (as if unplugged).
    pub no_reply: bool,
    /// Replies carry a wrong checksum / CRC.
    pub corrupt_checksum: bool,
    /// Hardware error bits (Protocol 2.0 Hardware Error Status layout: 0x01 input voltage,
    /// 0x04 overheating, 0x08 encoder, 0x10 electrical shock, 0x20 overload). Non-zero bits
    /// shut the servo down like the firmware does: torque off, the alert flag on every reply.
    pub hardware_error: u8,
}

impl Fault {
    /// Parses `ID=KIND[,KIND...]` with KIND one of `no-reply`, `checksum`, `hw:BITS` (BITS
    /// decimal or 0x-hex, Hardware Error Status layout), e.g. `6=no-reply`, `24=hw:0x20`.
    pub fn parse_spec(spec: &str) -> Result<(u8, Fault), String> {
        let (id, kinds) = spec.split_once('=').ok_or_else(|| format!("fault `{spec}`: expected ID=KIND"))?;
        let id: u8 = id.trim().parse().map_err(|_| format!("fault `{spec}`: `{id}` is not a servo id"))?;
        let mut fault = Fault::default();
        for kind in kinds.split(',').map(str::trim) {
            match kind {
                "no-reply" => fault.no_reply = true,
                "checksum" => fault.corrupt_checksum = true,
                _ => {
                    let bits = kind.strip_prefix("hw:").ok_or_else(|| {
                        format!("fault `{spec}`: unknown kind `{kind}` (no-reply, checksum, hw:BITS)")
                    })?;
                    let parsed = match bits.strip_prefix("0x") {
                        Some(hex) => u8::from_str_radix(hex, 16),
                        None => bits.parse(),
                    };
                    fault.hardware_error = parsed.map_err(|_| format!("fault `{spec}`: `{bits}` is not a byte"))?;
                }
            }
        }
        Ok((id, fault))
    }
}

/// What a test can observe of an emulated servo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoSnapshot {
    pub id: u8,
    pub position_ticks: f64,
    pub goal_ticks: u32,
    pub torque_enabled: bool,
    pub profile_velocity_raw: u32,
    pub writes_received: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_specs_parse() {
        assert_eq!(Fault::parse_spec("6=no-reply"), Ok((6, Fault { no_reply: true, ..Fault::default() })));
        assert_eq!(
            Fault::parse_spec("24=hw:0x24,checksum"),
            Ok((24, Fault { hardware_error: 0x24, corrupt_checksum: true, ..Fault::default() }))
        );
        assert!(Fault::parse_spec("x=no-reply").is_err());
        assert!(Fault::parse_spec("3=melt").unwrap_err().contains("melt"));
    }
}

/// Time constant of the first-order position response (s).
const RESPONSE_TIME_CONSTANT_S: f64 = 0.05;
const TICKS_PER_DEG: f64 = 4096.0 / 360.0;

#[derive(Debug, Clone)]
pub struct SimServo {
    pub model: ServoModel,
    pub protocol: Protocol,
    table: &'static ControlTable,
    /// The control table bytes (present values are refreshed before every read).
    pub memory: Vec<u8>,
    position_ticks: f64,
    velocity_dps: f64,
    pub fault: Fault,
    pub writes_received: u64,
    /// Where a hand puts the limp servo: each read of the present position while torque is off
    /// finds it at the next of these ticks (a person moving the arm between two looks).
    hand_ticks: VecDeque<u32>,
}

impl SimServo {
    pub fn new(id: u8, model: ServoModel, protocol: Protocol, start_ticks: u32) -> Self {
        let table = ControlTable::for_protocol(protocol);
        let mut s = Self {
            model,
            protocol,
            table,
            memory: vec![0; table.size as usize],
            position_ticks: start_ticks as f64,
            velocity_dps: 0.0,
            fault: Fault::default(),
            writes_received: 0,
            hand_ticks: VecDeque::new(),
        };
        s.set(table.model_number, model.model_number(protocol) as u32);
        s.set(
            table.firmware_version,
            match protocol {
                Protocol::V1 => 36,
                Protocol::V2 => 41,
            },
        );
        s.set(table.id, id as u32);
        // NICO's bus runs at 1 Mbps (1.0 register value 1, 2.0 value 3).
        let one_mbps = table.register_for_baud(1_000_000).expect("MX firmwares run at 1 Mbps");
        s.set(table.baud_rate, one_mbps);
        s.set(table.return_delay, 0);
        s.set(table.min_position, 0);
        s.set(table.max_position, 4095);
        s.set(table.goal_position, start_ticks);
        s.set(
            table.present_voltage,
            match protocol {
                Protocol::V1 => 120,
                Protocol::V2 => 120,
            },
        );
        s.set(table.present_temperature, 35);
        s.refresh_present();
        s
    }

    pub fn id(&self) -> u8 {
        self.get(self.table.id) as u8
    }

    pub fn table(&self) -> &'static ControlTable {
        self.table
    }

    pub fn get(&self, r: Register) -> u32 {
        le_value(&self.memory[r.addr as usize..(r.addr + r.size) as usize])
    }

    fn set(&mut self, r: Register, value: u32) {
        let bytes = le_bytes(value, r.size);
        self.memory[r.addr as usize..(r.addr + r.size) as usize].copy_from_slice(&bytes);
    }

    /// The bit rate the servo listens at (its Baud Rate register); `None` for a register value
    /// the firmware does not define (such a servo answers nobody).
    pub fn baud_bps(&self) -> Option<u32> {
        self.table.baud_from_register(self.get(self.table.baud_rate))
    }

    /// Sets the Baud Rate register for `bps`; false when this firmware cannot run at it.
    pub fn set_baud(&mut self, bps: u32) -> bool {
        match self.table.register_for_baud(bps) {
            Some(value) => {
                self.set(self.table.baud_rate, value);
                true
            }
            None => false,
        }
    }

    /// A hand puts the servo at `ticks` (with torque on it pulls back to its goal).
    pub fn set_position(&mut self, ticks: u32) {
        self.position_ticks = ticks.min(4095) as f64;
    }

    /// Queues where a hand moves the limp servo before each of the next present-position reads.
    pub fn queue_hand_positions(&mut self, ticks: impl IntoIterator<Item = u32>) {
        self.hand_ticks.extend(ticks);
    }

    pub fn torque_enabled(&self) -> bool {
        self.get(self.table.torque_enable) != 0
    }

    /// Maximum speed when the velocity register says 0 ("as fast as possible"): no-load speeds
    /// at 12 V (MX-28: 55 rpm, MX-64: 63 rpm).
    fn max_speed_dps(&self) -> f64 {
        match self.model {
            ServoModel::Mx28 => 55.0 * 6.0,
            ServoModel::Mx64 => 63.0 * 6.0,
        }
    }

    fn speed_limit_dps(&self) -> f64 {
        let raw = self.get(self.table.profile_velocity);
        if raw == 0 {
            self.max_speed_dps()
        } else {
            (raw as f64 * self.table.velocity_unit_dps()).min(self.max_speed_dps())
        }
    }

    /// Advances the motion by `dt_s`.
    pub fn advance(&mut self, dt_s: f64) {
        if dt_s <= 0.0 {
            return;
        }
        if !self.torque_enabled() {
            self.velocity_dps = 0.0;
            return;
        }
        let goal = self.get(self.table.goal_position) as f64;
        let error_deg = (goal - self.position_ticks) / TICKS_PER_DEG;
        let limit = self.speed_limit_dps();
        let wanted_dps = (error_deg / RESPONSE_TIME_CONSTANT_S).clamp(-limit, limit);
        let mut step_deg = wanted_dps * dt_s;
        // Never overshoot within one step.
        if step_deg.abs() > error_deg.abs() {
            step_deg = error_deg;
        }
        self.position_ticks += step_deg * TICKS_PER_DEG;
        self.velocity_dps = step_deg / dt_s;
    }

    fn refresh_present(&mut self) {
        let t = self.table;
        let ticks = self.position_ticks.round().clamp(0.0, 4095.0) as u32;
        self.set(t.present_position, ticks);
        self.set(t.present_velocity, t.encode_velocity(self.velocity_dps));
        // Load grows with speed: a plausible stand-in for the real torque.
        let load =
            if self.torque_enabled() { 5.0 + 20.0 * self.velocity_dps.abs() / self.max_speed_dps() } else { 0.0 };
        self.set(t.present_load, t.encode_load(load.copysign(self.velocity_dps.signum())));
        let moving = (self.get(t.goal_position) as f64 - self.position_ticks).abs() > 1.0 && self.torque_enabled();
        self.set(t.moving, moving as u32);
        if let Some(hw) = t.hardware_error {
            self.set(hw, self.fault.hardware_error as u32);
        }
    }

    /// Bytes `[addr, addr + len)` with present values refreshed; `None` beyond the table.
    pub fn read(&mut self, addr: u16, len: u16) -> Option<Vec<u8>> {
        let end = addr as usize + len as usize;
        if len == 0 || end > self.memory.len() {
            return None;
        }
        let p = self.table.present_position;
        let reads_position = addr < p.addr + p.size && end as u16 > p.addr;
        if reads_position && !self.torque_enabled() {
            if let Some(ticks) = self.hand_ticks.pop_front() {
                self.set_position(ticks);
            }
        }
        self.refresh_present();
        Some(self.memory[addr as usize..end].to_vec())
    }

    /// Applies a write. Errors are the reason a servo would refuse it.
    pub fn write(&mut self, addr: u16, data: &[u8]) -> Result<(), WriteRefusal> {
        let end = addr as usize + data.len();
        if data.is_empty() || end > self.memory.len() {
            return Err(WriteRefusal::OutOfTable);
        }
        if self.table.touches_read_only(addr, data.len() as u16) {
            return Err(WriteRefusal::ReadOnly);
        }
        if addr < self.table.eeprom_end && self.torque_enabled() {
            return Err(WriteRefusal::EepromLocked);
        }
        let mut next = self.memory.clone();
        next[addr as usize..end].copy_from_slice(data);
        let t = self.table;
        let range = |r: Register| addr < r.addr + r.size && end as u16 > r.addr;
        if range(t.goal_position) {
            let goal =
                le_value(&next[t.goal_position.addr as usize..(t.goal_position.addr + t.goal_position.size) as usize]);
            let min = self.get(t.min_position);
            let max = self.get(t.max_position);
            if goal < min || goal > max {
                return Err(WriteRefusal::Limit);
            }
        }
        if range(t.torque_enable) && next[t.torque_enable.addr as usize] > 1 {
            return Err(WriteRefusal::Range);
        }
        if range(t.torque_enable) && next[t.torque_enable.addr as usize] == 1 && self.fault.hardware_error != 0 {
            // A shut-down servo refuses torque until rebooted.
            return Err(WriteRefusal::Shutdown);
        }
        self.memory = next;
        self.writes_received += 1;
        Ok(())
    }

    pub fn set_fault(&mut self, fault: Fault) {
        self.fault = fault;
        if fault.hardware_error != 0 {
            self.set(self.table.torque_enable, 0);
        }
    }

    pub fn snapshot(&self) -> ServoSnapshot {
        ServoSnapshot {
            id: self.id(),
            position_ticks: self.position_ticks,
            goal_ticks: self.get(self.table.goal_position),
            torque_enabled: self.torque_enabled(),
            profile_velocity_raw: self.get(self.table.profile_velocity),
            writes_received: self.writes_received,
        }
    }

    /// Status error byte for a successful instruction: hardware condition bits.
    pub fn status_error(&self) -> u8 {
        match self.protocol {
            // Protocol 1.0 bits 0, 2, 5 sit where 2.0's hardware error bits do.
            Protocol::V1 => self.fault.hardware_error & crate::protocol::v1::error_bit::HARDWARE_MASK,
            Protocol::V2 => {
                if self.fault.hardware_error != 0 {
                    crate::protocol::v2::error_code::ALERT_BIT
                } else {
                    0
                }
            }
        }
    }
}

/// Why a servo refuses a write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WriteRefusal {
    OutOfTable,
    ReadOnly,
    EepromLocked,
    Limit,
    Range,
    Shutdown,
}

impl WriteRefusal {
    /// The status error byte a servo answers with.
    pub fn error_byte(self, protocol: Protocol) -> u8 {
        use crate::protocol::{v1::error_bit as e1, v2::error_code as e2};
        match protocol {
            Protocol::V1 => match self {
                WriteRefusal::Limit => e1::ANGLE_LIMIT,
                WriteRefusal::Shutdown => e1::INSTRUCTION,
                _ => e1::RANGE,
            },
            Protocol::V2 => match self {
                WriteRefusal::OutOfTable | WriteRefusal::ReadOnly | WriteRefusal::EepromLocked => e2::ACCESS,
                WriteRefusal::Limit => e2::DATA_LIMIT,
                WriteRefusal::Range => e2::DATA_RANGE,
                WriteRefusal::Shutdown => e2::RESULT_FAIL,
            },
        }
    }
}
