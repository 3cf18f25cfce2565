//! The emulated bus: a byte-stream processor that parses instruction packets strictly and
//! answers like the servos on the bus would. Pure (no I/O): the pty runner feeds it bytes.

use std::time::Instant;

use mimic_nico::Protocol;

use super::servo::SimServo;
use crate::protocol::{instruction as inst, v1, v2, InstructionPacket, Scan, BROADCAST_ID};

/// Counters of what the bus saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusStats {
    pub packets: u64,
    /// Byte runs dropped as malformed (bad header, length, checksum, stuffing).
    pub rejected: u64,
    pub replies: u64,
    /// Bytes no servo heard: sent at a rate none of them listens at.
    pub baud_mismatch_bytes: u64,
}

#[derive(Debug)]
pub struct SimBus {
    pub protocol: Protocol,
    pub servos: Vec<SimServo>,
    rx: Vec<u8>,
    pub stats: BusStats,
    last_advance: Option<Instant>,
    /// The bit rate the controller sends at: only servos at (about) this rate hear it. `None`:
    /// every servo hears everything (a test feeding bytes directly).
    line_baud: Option<u32>,
}

impl SimBus {
    pub fn new(protocol: Protocol, servos: Vec<SimServo>) -> Self {
        Self { protocol, servos, rx: Vec::new(), stats: BusStats::default(), last_advance: None, line_baud: None }
    }

    pub fn servo_mut(&mut self, id: u8) -> Option<&mut SimServo> {
        self.servos.iter_mut().find(|s| s.id() == id)
    }

    pub fn servo(&self, id: u8) -> Option<&SimServo> {
        self.servos.iter().find(|s| s.id() == id)
    }

    /// Moves every servo on to `now`.
    pub fn advance_to(&mut self, now: Instant) {
        if let Some(last) = self.last_advance {
            let dt = now.saturating_duration_since(last).as_secs_f64();
            for s in &mut self.servos {
                s.advance(dt);
            }
        }
        self.last_advance = Some(now);
    }

    /// The controller's bit rate, as the pty's line settings say; see [`Self::hears`].
    pub fn set_line_baud(&mut self, baud: Option<u32>) {
        self.line_baud = baud;
    }

    /// Whether servo `i` understands what is sent at the line's rate (a servo at another rate
    /// sees noise, as on a real bus) and is plugged in.
    fn hears(&self, i: usize) -> bool {
        let s = &self.servos[i];
        let rate_ok = match self.line_baud {
            None => true,
            Some(line) => s.baud_bps().is_some_and(|own| crate::control_table::baud_matches(own, line)),
        };
        rate_ok && !s.fault.no_reply
    }

    /// Whether any servo listens at the line's rate (else the bytes are noise to all of them).
    pub fn anyone_hears(&self) -> bool {
        (0..self.servos.len()).any(|i| self.hears(i))
    }

    /// Drops any partial packet (e.g. after a baud mismatch).
    pub fn clear_input(&mut self) {
        self.rx.clear();
    }

    /// Feeds received bytes; returns the bytes the servos send back, in bus order.
    pub fn feed(&mut self, bytes: &[u8], now: Instant) -> Vec<u8> {
        self.advance_to(now);
        self.rx.extend_from_slice(bytes);
        let mut out = Vec::new();
        loop {
            let scan = match self.protocol {
                Protocol::V1 => v1::scan_instruction(&self.rx),
                Protocol::V2 => v2::scan_instruction(&self.rx),
            };
            match scan {
                Scan::Incomplete => break,
                Scan::Garbage { consumed, reason } => {
                    tracing::debug!(%reason, consumed, "emulator: dropping malformed bytes");
                    self.stats.rejected += 1;
                    self.rx.drain(..consumed);
                }
                Scan::Packet { packet, consumed } => {
                    self.rx.drain(..consumed);
                    self.stats.packets += 1;
                    let before = out.len();
                    self.handle(&packet, &mut out);
                    if out.len() > before {
                        self.stats.replies += 1;
                    }
                }
            }
        }
        out
    }

    fn status(&self, servo: &SimServo, error: u8, params: &[u8], out: &mut Vec<u8>) {
        if servo.fault.no_reply {
            return;
        }
        let error = error | servo.status_error();
        let mut packet = match self.protocol {
            Protocol::V1 => v1::encode_status(servo.id(), error, params),
            Protocol::V2 => v2::encode_status(servo.id(), error, params),
        };
        if servo.fault.corrupt_checksum {
            if let Some(last) = packet.last_mut() {
                *last ^= 0x5A;
            }
        }
        out.extend_from_slice(&packet);
    }

    fn instruction_error(&self) -> u8 {
        match self.protocol {
            Protocol::V1 => v1::error_bit::INSTRUCTION,
            Protocol::V2 => v2::error_code::INSTRUCTION,
        }
    }

    fn length_error(&self) -> u8 {
        match self.protocol {
            Protocol::V1 => v1::error_bit::INSTRUCTION,
            Protocol::V2 => v2::error_code::DATA_LENGTH,
        }
    }

    fn range_error(&self) -> u8 {
        match self.protocol {
            Protocol::V1 => v1::error_bit::RANGE,
            Protocol::V2 => v2::error_code::ACCESS,
        }
    }

    /// Splits address/length fields: one byte each in 1.0, two in 2.0.
    fn field_width(&self) -> usize {
        match self.protocol {
            Protocol::V1 => 1,
            Protocol::V2 => 2,
        }
    }

    fn field(&self, bytes: &[u8]) -> u16 {
        match self.protocol {
            Protocol::V1 => bytes[0] as u16,
            Protocol::V2 => u16::from_le_bytes([bytes[0], bytes[1]]),
        }
    }

    fn handle(&mut self, p: &InstructionPacket, out: &mut Vec<u8>) {
        let w = self.field_width();
        let targets: Vec<usize> = if p.id == BROADCAST_ID {
            (0..self.servos.len()).collect()
        } else {
            self.servos.iter().position(|s| s.id() == p.id).into_iter().collect()
        };
        // An unplugged (no-reply) servo, or one at another baud rate, neither executes nor answers.
        let targets: Vec<usize> = targets.into_iter().filter(|&i| self.hears(i)).collect();
        let reply = p.id != BROADCAST_ID;
        match p.instruction {
            inst::PING => {
                if p.id == BROADCAST_ID && self.protocol == Protocol::V1 {
                    return; // Protocol 1.0 has no broadcast ping.
                }
                for i in targets {
                    let s = &self.servos[i];
                    let params = match self.protocol {
                        Protocol::V1 => vec![],
                        Protocol::V2 => {
                            let t = s.table();
                            let model = s.get(t.model_number) as u16;
                            let fw = s.get(t.firmware_version) as u8;
                            vec![model as u8, (model >> 8) as u8, fw]
                        }
                    };
                    self.status(s, 0, &params, out);
                }
            }
            inst::READ => {
                if !reply {
                    return;
                }
                for i in targets {
                    if p.params.len() != 2 * w {
                        let e = self.length_error();
                        self.status(&self.servos[i], e, &[], out);
                        continue;
                    }
                    let addr = self.field(&p.params[..w]);
                    let len = self.field(&p.params[w..]);
                    match self.servos[i].read(addr, len) {
                        Some(data) => self.status(&self.servos[i], 0, &data, out),
                        None => {
                            let e = self.range_error();
                            self.status(&self.servos[i], e, &[], out)
                        }
                    }
                }
            }
            inst::WRITE => {
                for i in targets {
                    let error = if p.params.len() <= w {
                        self.length_error()
                    } else {
                        let addr = self.field(&p.params[..w]);
                        match self.servos[i].write(addr, &p.params[w..]) {
                            Ok(()) => 0,
                            Err(refusal) => refusal.error_byte(self.protocol),
                        }
                    };
                    if reply {
                        self.status(&self.servos[i], error, &[], out);
                    }
                }
            }
            inst::SYNC_WRITE if p.id == BROADCAST_ID => {
                if p.params.len() < 2 * w {
                    return;
                }
                let addr = self.field(&p.params[..w]);
                let len = self.field(&p.params[w..2 * w]) as usize;
                let body = &p.params[2 * w..];
                if len == 0 || !body.len().is_multiple_of(len + 1) {
                    tracing::debug!(len, body = body.len(), "emulator: sync write with a ragged body ignored");
                    return;
                }
                for chunk in body.chunks(len + 1) {
                    let Some(i) = (0..self.servos.len()).find(|&i| self.servos[i].id() == chunk[0]) else { continue };
                    if self.hears(i) {
                        if let Err(refusal) = self.servos[i].write(addr, &chunk[1..]) {
                            tracing::debug!(id = chunk[0], ?refusal, "emulator: sync write refused");
                        }
                    }
                }
            }
            inst::SYNC_READ if p.id == BROADCAST_ID && self.protocol == Protocol::V2 => {
                if p.params.len() < 4 {
                    return;
                }
                let addr = self.field(&p.params[..2]);
                let len = self.field(&p.params[2..4]);
                for &id in &p.params[4..] {
                    let Some(i) = self.servos.iter().position(|s| s.id() == id).filter(|&i| self.hears(i)) else {
                        continue;
                    };
                    match self.servos[i].read(addr, len) {
                        Some(data) => self.status(&self.servos[i], 0, &data, out),
                        None => {
                            let e = self.range_error();
                            self.status(&self.servos[i], e, &[], out)
                        }
                    }
                }
            }
            _ => {
                if reply {
                    let e = self.instruction_error();
                    for i in targets {
                        self.status(&self.servos[i], e, &[], out);
                    }
                }
            }
        }
    }
}
