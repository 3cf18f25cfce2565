//! Control-table addresses and units of MX servos under both firmwares (nico.md, ROBOTIS
//! e-manual: MX-28/64 for Protocol 1.0, MX-28/64 (2.0) for Protocol 2.0).

use mimic_nico::Protocol;

/// One register: address and size in bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Register {
    pub addr: u16,
    pub size: u16,
}

const fn reg(addr: u16, size: u16) -> Register {
    Register { addr, size }
}

/// The registers the driver and the emulator use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControlTable {
    pub protocol: Protocol,
    pub model_number: Register,
    pub firmware_version: Register,
    pub id: Register,
    pub baud_rate: Register,
    pub return_delay: Register,
    /// Protocol 1.0: CW angle limit; 2.0: Min Position Limit.
    pub min_position: Register,
    /// Protocol 1.0: CCW angle limit; 2.0: Max Position Limit.
    pub max_position: Register,
    pub torque_enable: Register,
    pub led: Register,
    /// Protocol 2.0 only; Protocol 1.0 reports hardware errors in every status packet.
    pub hardware_error: Option<Register>,
    /// Protocol 1.0: Goal Acceleration; 2.0: Profile Acceleration.
    pub profile_acceleration: Register,
    /// Protocol 1.0: Moving Speed; 2.0: Profile Velocity.
    pub profile_velocity: Register,
    pub goal_position: Register,
    pub moving: Register,
    pub present_load: Register,
    pub present_velocity: Register,
    pub present_position: Register,
    pub present_voltage: Register,
    pub present_temperature: Register,
    /// The contiguous block read back every state read: load .. temperature.
    pub state_block: Register,
    /// Bytes in the emulated table.
    pub size: u16,
    /// Registers below this address are EEPROM: writable only with torque off.
    pub eeprom_end: u16,
    /// Read-only ranges [start, end).
    pub read_only: &'static [(u16, u16)],
}

pub const MX_V1: ControlTable = ControlTable {
    protocol: Protocol::V1,
    model_number: reg(0, 2),
    firmware_version: reg(2, 1),
    id: reg(3, 1),
    baud_rate: reg(4, 1),
    return_delay: reg(5, 1),
    min_position: reg(6, 2),
    max_position: reg(8, 2),
    torque_enable: reg(24, 1),
    led: reg(25, 1),
    hardware_error: None,
    profile_acceleration: reg(73, 1),
    profile_velocity: reg(32, 2),
    goal_position: reg(30, 2),
    moving: reg(46, 1),
    present_load: reg(40, 2),
    present_velocity: reg(38, 2),
    present_position: reg(36, 2),
    present_voltage: reg(42, 1),
    present_temperature: reg(43, 1),
    // 36 position, 38 speed, 40 load, 42 voltage, 43 temperature.
    state_block: reg(36, 8),
    size: 74,
    eeprom_end: 24,
    read_only: &[(0, 3), (36, 48)],
};

pub const MX_V2: ControlTable = ControlTable {
    protocol: Protocol::V2,
    model_number: reg(0, 2),
    firmware_version: reg(6, 1),
    id: reg(7, 1),
    baud_rate: reg(8, 1),
    return_delay: reg(9, 1),
    min_position: reg(52, 4),
    max_position: reg(48, 4),
    torque_enable: reg(64, 1),
    led: reg(65, 1),
    hardware_error: Some(reg(70, 1)),
    profile_acceleration: reg(108, 4),
    profile_velocity: reg(112, 4),
    goal_position: reg(116, 4),
    moving: reg(122, 1),
    present_load: reg(126, 2),
    present_velocity: reg(128, 4),
    present_position: reg(132, 4),
    present_voltage: reg(144, 2),
    present_temperature: reg(146, 1),
    // 126 load/current .. 146 temperature.
    state_block: reg(126, 21),
    size: 147,
    eeprom_end: 64,
    read_only: &[(0, 7), (70, 71), (122, 147)],
};

impl ControlTable {
    pub fn for_protocol(protocol: Protocol) -> &'static ControlTable {
        match protocol {
            Protocol::V1 => &MX_V1,
            Protocol::V2 => &MX_V2,
        }
    }

    /// Degrees per second of one velocity unit (1.0: 0.114 rpm, 2.0: 0.229 rpm).
    pub fn velocity_unit_dps(&self) -> f64 {
        match self.protocol {
            Protocol::V1 => 0.114 * 6.0,
            Protocol::V2 => 0.229 * 6.0,
        }
    }

    /// Degrees per second squared of one acceleration unit (1.0: 8.583 deg/s^2, 2.0: 214.577 rev/min^2).
    pub fn acceleration_unit_dps2(&self) -> f64 {
        match self.protocol {
            Protocol::V1 => 8.583,
            Protocol::V2 => 214.577 * 360.0 / 3600.0,
        }
    }

    /// Decodes a present velocity register value to degrees per second (signed).
    pub fn decode_velocity_dps(&self, raw: u32) -> f64 {
        let units = match self.protocol {
            // 0..1023 CCW, 1024..2047 CW.
            Protocol::V1 => {
                let magnitude = (raw & 0x3FF) as f64;
                if raw & 0x400 != 0 {
                    -magnitude
                } else {
                    magnitude
                }
            }
            Protocol::V2 => raw as i32 as f64,
        };
        units * self.velocity_unit_dps()
    }

    /// Encodes a signed velocity (degrees per second) as the present velocity register.
    pub fn encode_velocity(&self, dps: f64) -> u32 {
        let units = (dps / self.velocity_unit_dps()).round();
        match self.protocol {
            Protocol::V1 => {
                let magnitude = units.abs().min(1023.0) as u32;
                if units < 0.0 {
                    magnitude | 0x400
                } else {
                    magnitude
                }
            }
            Protocol::V2 => units as i32 as u32,
        }
    }

    /// Decodes present load (1.0: 0..2047, bit 10 = direction, 0.1 %; 2.0: signed 0.1 %) to per cent.
    pub fn decode_load_pct(&self, raw: u32) -> f64 {
        match self.protocol {
            Protocol::V1 => {
                let magnitude = (raw & 0x3FF) as f64 * 0.1;
                if raw & 0x400 != 0 {
                    -magnitude
                } else {
                    magnitude
                }
            }
            Protocol::V2 => raw as u16 as i16 as f64 * 0.1,
        }
    }

    pub fn encode_load(&self, pct: f64) -> u32 {
        let units = (pct * 10.0).round();
        match self.protocol {
            Protocol::V1 => {
                let magnitude = units.abs().min(1023.0) as u32;
                if units < 0.0 {
                    magnitude | 0x400
                } else {
                    magnitude
                }
            }
            Protocol::V2 => (units.clamp(-1000.0, 1000.0) as i16 as u16) as u32,
        }
    }

    /// Volts per unit of the present voltage register (both: 0.1 V).
    pub fn voltage_v(&self, raw: u32) -> f64 {
        raw as f64 * 0.1
    }

    /// True when `[addr, addr + len)` overlaps a read-only range.
    pub fn touches_read_only(&self, addr: u16, len: u16) -> bool {
        let end = addr as u32 + len as u32;
        self.read_only.iter().any(|(s, e)| (addr as u32) < *e as u32 && end > *s as u32)
    }
}

/// Protocol 2.0 (MX(2.0) firmware) Baud Rate register values, 0..=7.
const V2_BAUDS: [u32; 8] = [9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000];

/// Protocol 1.0 MX firmware's high-speed register values (above 249 the rate is not 2 Mbps / (n + 1)).
const V1_HIGH_BAUDS: [(u32, u32); 3] = [(250, 2_250_000), (251, 2_500_000), (252, 3_000_000)];

/// Whether a servo at `servo_bps` understands a controller at `line_bps`: UARTs tolerate about
/// 3% between the two clocks (Protocol 1.0's 57142 bps register value serves a 57600 bps host).
pub fn baud_matches(servo_bps: u32, line_bps: u32) -> bool {
    (servo_bps as f64 - line_bps as f64).abs() <= 0.03 * line_bps as f64
}

impl ControlTable {
    /// The bit rate a Baud Rate register value sets (e-manual: 1.0 `2 Mbps / (value + 1)`, and
    /// 250..=252 for 2.25, 2.5, 3 Mbps; 2.0 a table of eight rates). `None`: not a valid value.
    pub fn baud_from_register(&self, value: u32) -> Option<u32> {
        match self.protocol {
            Protocol::V1 => match V1_HIGH_BAUDS.iter().find(|(v, _)| *v == value) {
                Some((_, bps)) => Some(*bps),
                None if value <= 249 => Some(2_000_000 / (value + 1)),
                None => None,
            },
            Protocol::V2 => V2_BAUDS.get(value as usize).copied(),
        }
    }

    /// The Baud Rate register value for `bps` (the value whose rate [`baud_matches`] it);
    /// `None` when this firmware cannot run at that rate.
    pub fn register_for_baud(&self, bps: u32) -> Option<u32> {
        match self.protocol {
            Protocol::V1 => {
                if let Some((v, _)) = V1_HIGH_BAUDS.iter().find(|(_, b)| *b == bps) {
                    return Some(*v);
                }
                let value = (2_000_000.0 / bps as f64 - 1.0).round();
                (0.0..=249.0)
                    .contains(&value)
                    .then_some(value as u32)
                    .filter(|v| baud_matches(2_000_000 / (v + 1), bps))
            }
            Protocol::V2 => V2_BAUDS.iter().position(|b| *b == bps).map(|i| i as u32),
        }
    }
}

/// Little-endian value of `bytes` (1, 2 or 4 of them).
pub fn le_value(bytes: &[u8]) -> u32 {
    bytes.iter().rev().fold(0u32, |acc, b| (acc << 8) | *b as u32)
}

/// Little-endian bytes of `value`, `size` of them.
pub fn le_bytes(value: u32, size: u16) -> Vec<u8> {
    value.to_le_bytes()[..size as usize].to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn velocity_and_load_encodings_round_trip_with_sign() {
        for table in [&MX_V1, &MX_V2] {
            for dps in [-100.0, -6.84, 0.0, 13.7, 200.0] {
                let back = table.decode_velocity_dps(table.encode_velocity(dps));
                assert!(
                    (back - dps).abs() <= table.velocity_unit_dps() / 2.0 + 1e-9,
                    "{:?} {dps} -> {back}",
                    table.protocol
                );
            }
            for pct in [-55.5, 0.0, 12.3] {
                assert!((table.decode_load_pct(table.encode_load(pct)) - pct).abs() < 0.051);
            }
        }
        assert_eq!(MX_V1.encode_velocity(-0.684), 0x401);
    }

    #[test]
    fn baud_registers_follow_the_emanual() {
        assert_eq!(MX_V1.register_for_baud(1_000_000), Some(1));
        assert_eq!(MX_V1.register_for_baud(57_600), Some(34));
        assert_eq!(MX_V1.baud_from_register(34), Some(57_142));
        assert_eq!(MX_V1.register_for_baud(9_600), Some(207));
        assert_eq!(MX_V1.register_for_baud(3_000_000), Some(252));
        assert_eq!(MX_V2.register_for_baud(1_000_000), Some(3));
        assert_eq!(MX_V2.register_for_baud(57_600), Some(1));
        assert_eq!(MX_V2.baud_from_register(7), Some(4_500_000));
        assert_eq!(MX_V2.baud_from_register(8), None);
        assert_eq!(MX_V2.register_for_baud(500_000), None);
        for t in [&MX_V1, &MX_V2] {
            for bps in [9_600, 57_600, 115_200, 1_000_000] {
                let value = t.register_for_baud(bps).unwrap();
                assert!(baud_matches(t.baud_from_register(value).unwrap(), bps), "{:?} {bps}", t.protocol);
            }
        }
        assert!(!baud_matches(1_000_000, 57_600));
    }

    #[test]
    fn state_block_covers_the_present_registers() {
        for t in [&MX_V1, &MX_V2] {
            for r in [t.present_load, t.present_velocity, t.present_position, t.present_voltage, t.present_temperature]
            {
                assert!(r.addr >= t.state_block.addr && r.addr + r.size <= t.state_block.addr + t.state_block.size);
            }
            assert!(t.touches_read_only(t.present_position.addr, 1));
            assert!(!t.touches_read_only(t.goal_position.addr, t.goal_position.size));
        }
    }
}
