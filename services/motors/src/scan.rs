//! Finding the servos on a bus, as ROBOTIS' Dynamixel Wizard does: every id at every baud rate
//! and protocol asked for (Protocol 2.0 with one broadcast ping per rate, Protocol 1.0, which has
//! none, one ping per id), each servo's model, firmware and hardware error status, and how what
//! answered compares with `nico.toml` ([`compare`]): missing, unexpected, wrong model, wrong
//! baud rate, wrong protocol. `mimic servo scan` and `mimic doctor --port` print [`report`].

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use mimic_nico::{NicoConfig, Protocol, ServoModel};

use crate::bus::{open_bus_with_timeout, BusError, ServoBus, V2Bus};
use crate::control_table::{le_value, ControlTable};
use crate::controller::protocol_name;
use crate::servo_info::{hardware_error_names, model_name, nico_other_servo};

/// The rates a full scan tries: the MX factory setting (57600), NICO's (1 Mbps), and the other
/// standard rates both MX firmwares support.
pub const SCAN_BAUDS: [u32; 8] = [1_000_000, 57_600, 115_200, 2_000_000, 3_000_000, 4_000_000, 9_600, 4_500_000];

/// The highest id a servo can have (253 and up are reserved by the protocols).
pub const MAX_ID: u8 = 252;

#[derive(Debug, Clone, PartialEq)]
pub struct ScanOptions {
    pub protocols: Vec<Protocol>,
    pub bauds: Vec<u32>,
    /// Ids to ping one by one; `None`: every id 0..=252 (a broadcast ping on Protocol 2.0).
    pub ids: Option<Vec<u8>>,
    /// How long to wait for each ping's answer (a USB adapter's latency timer, 16 ms by default on
    /// FTDI chips, adds to the servo's own delay).
    pub reply_timeout: Duration,
}

impl ScanOptions {
    /// A full scan: both protocols, every id, `bauds` in order.
    pub fn full(bauds: Vec<u32>) -> Self {
        Self { protocols: vec![Protocol::V2, Protocol::V1], bauds, ids: None, reply_timeout: Duration::from_millis(34) }
    }
}

/// A servo that answered.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FoundServo {
    pub id: u8,
    pub protocol: Protocol,
    pub baud: u32,
    pub model_number: u16,
    /// `None`: the register could not be read.
    pub firmware: Option<u8>,
    /// Hardware error bits (`servo_info::hardware_bit`); `None`: unreadable.
    pub hardware_error: Option<u8>,
}

impl FoundServo {
    /// The model's name, e.g. `MX-64 (2.0)`, or `model 4242` for one this table does not know.
    pub fn model_label(&self) -> String {
        match model_name(self.model_number) {
            Some(name) => format!("{name} #{}", self.model_number),
            None => format!("model {}", self.model_number),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ScanError {
    #[error("serial port {port} does not exist")]
    PortMissing { port: PathBuf },
    #[error("cannot open serial port {port} at {baud} baud")]
    PortOpen {
        port: PathBuf,
        baud: u32,
        #[source]
        source: std::io::Error,
    },
    #[error("serial port {port} failed during the scan")]
    Port {
        port: PathBuf,
        #[source]
        source: BusError,
    },
}

/// Window of a broadcast ping: ROBOTIS' SDK waits 3 ms for each possible id, plus margin.
fn broadcast_window(reply_timeout: Duration) -> Duration {
    Duration::from_millis(3 * (MAX_ID as u64 + 1) + 16).max(reply_timeout)
}

/// Scans `port` for each protocol and rate of `opts` (in that order); `progress` is told each
/// protocol and rate when it is done, with what answered there.
pub fn scan(
    port: &Path,
    opts: &ScanOptions,
    mut progress: impl FnMut(Protocol, u32, &[FoundServo]),
) -> Result<Vec<FoundServo>, ScanError> {
    if !port.exists() {
        return Err(ScanError::PortMissing { port: port.to_path_buf() });
    }
    let port_error = |source| ScanError::Port { port: port.to_path_buf(), source };
    let mut found = Vec::new();
    for &protocol in &opts.protocols {
        for &baud in &opts.bauds {
            let open_error = |source| ScanError::PortOpen { port: port.to_path_buf(), baud, source };
            let here = match (protocol, &opts.ids) {
                (Protocol::V2, None) => {
                    let mut bus = V2Bus::open(port, baud).map_err(open_error)?;
                    bus.reply_timeout = opts.reply_timeout;
                    let replies = bus.broadcast_ping(broadcast_window(opts.reply_timeout)).map_err(port_error)?;
                    let mut here = Vec::new();
                    for r in replies {
                        let hardware_error = read_hardware_error(&mut bus, r.id).map_err(port_error)?;
                        here.push(FoundServo {
                            id: r.id,
                            protocol,
                            baud,
                            model_number: r.model_number,
                            firmware: Some(r.firmware),
                            hardware_error,
                        });
                    }
                    here
                }
                (_, ids) => {
                    let mut bus =
                        open_bus_with_timeout(port, baud, protocol, opts.reply_timeout).map_err(open_error)?;
                    let all: Vec<u8> = (0..=MAX_ID).collect();
                    let ids = ids.as_deref().unwrap_or(&all);
                    let mut here = Vec::new();
                    for &id in ids {
                        match bus.ping(id) {
                            Ok(model_number) => {
                                let firmware = read_firmware(bus.as_mut(), id).map_err(port_error)?;
                                let hardware_error = read_hardware_error(bus.as_mut(), id).map_err(port_error)?;
                                here.push(FoundServo { id, protocol, baud, model_number, firmware, hardware_error });
                            }
                            Err(e @ BusError::Io(_)) => return Err(port_error(e)),
                            Err(_) => {}
                        }
                    }
                    here
                }
            };
            progress(protocol, baud, &here);
            found.extend(here);
        }
    }
    Ok(found)
}

/// Reads a register, `Ok(None)` when the servo does not answer it (only port failures are errors).
fn read_register(bus: &mut dyn ServoBus, id: u8, addr: u16, len: u16) -> Result<Option<crate::bus::Reply>, BusError> {
    match bus.read(id, addr, len) {
        Ok(r) => Ok(Some(r)),
        Err(e @ BusError::Io(_)) => Err(e),
        Err(_) => Ok(None),
    }
}

fn read_firmware(bus: &mut dyn ServoBus, id: u8) -> Result<Option<u8>, BusError> {
    let reg = ControlTable::for_protocol(bus.protocol()).firmware_version;
    Ok(read_register(bus, id, reg.addr, reg.size)?.map(|r| le_value(&r.data) as u8))
}

/// Protocol 2.0: the Hardware Error Status register; 1.0: the hardware bits of a status packet.
fn read_hardware_error(bus: &mut dyn ServoBus, id: u8) -> Result<Option<u8>, BusError> {
    let t = ControlTable::for_protocol(bus.protocol());
    Ok(match t.hardware_error {
        Some(reg) => read_register(bus, id, reg.addr, reg.size)?.map(|r| r.data[0]),
        None => read_register(bus, id, t.present_temperature.addr, 1)?.and_then(|r| r.hardware_error),
    })
}

/// How one configured joint's servo was found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// At its id, with the configured protocol, rate and model.
    AsConfigured,
    /// At its id with the configured protocol and rate, but another model number.
    WrongModel { found: u16, expected: u16 },
    /// At its id with the configured protocol, only at other rates.
    WrongBaud { found: Vec<u32> },
    /// At its id, only with the other protocol (its firmware is the other one).
    WrongProtocol { found: Protocol, baud: u32 },
    /// Not found at its id.
    Missing,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JointCheck {
    pub joint: String,
    pub id: u8,
    pub model: ServoModel,
    pub verdict: Verdict,
    /// What answered at the joint's id with the configured protocol and rate, if anything.
    pub servo: Option<FoundServo>,
}

/// The scan against `nico.toml`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Comparison {
    pub port: String,
    pub protocol: Protocol,
    pub baud: u32,
    pub joints: Vec<JointCheck>,
    /// Answers at ids no joint has and that are not NICO's other servos.
    pub unexpected: Vec<FoundServo>,
    /// NICO's head and finger servos (on the same bus, not driven here).
    pub nico_other: Vec<(FoundServo, &'static str)>,
}

impl Comparison {
    pub fn all_as_configured(&self) -> bool {
        self.joints.iter().all(|j| j.verdict == Verdict::AsConfigured)
    }

    /// Configured servos reporting a hardware error.
    pub fn with_hardware_error(&self) -> impl Iterator<Item = &JointCheck> {
        self.joints.iter().filter(|j| j.servo.as_ref().and_then(|s| s.hardware_error).is_some_and(|h| h != 0))
    }
}

/// Compares what answered with the joints of `nico` (their ids and models, on its bus settings).
pub fn compare(found: &[FoundServo], nico: &NicoConfig) -> Comparison {
    let (protocol, baud) = (nico.bus.protocol, nico.bus.baud);
    let same_line = |f: &FoundServo| f.protocol == protocol && f.baud == baud;
    let joints = nico
        .joints
        .iter()
        .map(|j| {
            let at_id: Vec<&FoundServo> = found.iter().filter(|f| f.id == j.servo_id).collect();
            let here = at_id.iter().find(|f| same_line(f)).copied().cloned();
            let expected = j.model.model_number(protocol);
            let verdict = match &here {
                Some(f) if f.model_number == expected => Verdict::AsConfigured,
                Some(f) => Verdict::WrongModel { found: f.model_number, expected },
                None => {
                    let other_rates: Vec<u32> =
                        at_id.iter().filter(|f| f.protocol == protocol).map(|f| f.baud).collect();
                    match at_id.iter().find(|f| f.protocol != protocol) {
                        _ if !other_rates.is_empty() => Verdict::WrongBaud { found: other_rates },
                        Some(f) => Verdict::WrongProtocol { found: f.protocol, baud: f.baud },
                        None => Verdict::Missing,
                    }
                }
            };
            JointCheck { joint: j.name.clone(), id: j.servo_id, model: j.model, verdict, servo: here }
        })
        .collect();
    let mut unexpected = Vec::new();
    let mut nico_other = Vec::new();
    for f in found {
        if nico.joints.iter().any(|j| j.servo_id == f.id) {
            continue;
        }
        match nico_other_servo(f.id) {
            Some(name) => nico_other.push((f.clone(), name)),
            None => unexpected.push(f.clone()),
        }
    }
    Comparison { port: nico.bus.port.clone(), protocol, baud, joints, unexpected, nico_other }
}

fn hardware_text(h: Option<u8>) -> String {
    match h {
        None => "unreadable".into(),
        Some(0) => "none".into(),
        Some(bits) => format!("{bits:#04x} {}", hardware_error_names(bits)),
    }
}

/// The scan as a table (one line per servo found) and the comparison with the config, one line
/// per configured joint and a summary line.
pub fn report(found: &[FoundServo], cmp: &Comparison) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:>3}  {:<18} {:>8}  {:<8} {:>8}  {:<28} nico.toml",
        "id", "model", "firmware", "protocol", "baud", "hardware error"
    );
    for f in found {
        let role = match cmp.joints.iter().find(|j| j.id == f.id) {
            Some(j) => j.joint.clone(),
            None => match nico_other_servo(f.id) {
                Some(name) => format!("({name}, not driven)"),
                None => "(unexpected)".into(),
            },
        };
        let firmware = f.firmware.map(|v| v.to_string()).unwrap_or_else(|| "?".into());
        let _ = writeln!(
            out,
            "{:>3}  {:<18} {:>8}  {:<8} {:>8}  {:<28} {role}",
            f.id,
            f.model_label(),
            firmware,
            protocol_name(f.protocol),
            f.baud,
            hardware_text(f.hardware_error)
        );
    }
    let _ = writeln!(out, "\nagainst nico.toml (Protocol {}, {} baud):", protocol_name(cmp.protocol), cmp.baud);
    for j in &cmp.joints {
        let what = verdict_text(j, cmp.baud);
        let hw = match j.servo.as_ref().and_then(|s| s.hardware_error) {
            Some(bits) if bits != 0 => format!("; hardware error {}", hardware_text(Some(bits))),
            _ => String::new(),
        };
        let _ = writeln!(out, "  {:<13} id {:>3} {:<6} {what}{hw}", j.joint, j.id, j.model.name());
    }
    for f in &cmp.unexpected {
        let _ = writeln!(
            out,
            "  UNEXPECTED: id {} ({}) at {} baud, Protocol {}: no joint of nico.toml has this id",
            f.id,
            f.model_label(),
            f.baud,
            protocol_name(f.protocol)
        );
    }
    let count = |pred: fn(&Verdict) -> bool| cmp.joints.iter().filter(|j| pred(&j.verdict)).count();
    let _ = writeln!(
        out,
        "summary: {} of {} configured servos as configured; missing {}, wrong model {}, wrong baud {}, wrong protocol {}, unexpected {}, hardware errors {}",
        count(|v| *v == Verdict::AsConfigured),
        cmp.joints.len(),
        count(|v| *v == Verdict::Missing),
        count(|v| matches!(v, Verdict::WrongModel { .. })),
        count(|v| matches!(v, Verdict::WrongBaud { .. })),
        count(|v| matches!(v, Verdict::WrongProtocol { .. })),
        cmp.unexpected.len(),
        cmp.with_hardware_error().count()
    );
    out
}

/// What the scan found of joint `j`'s servo, for people (`ok`, or what is wrong and what to do);
/// `baud` is the configured rate.
pub fn verdict_text(j: &JointCheck, baud: u32) -> String {
    match &j.verdict {
        Verdict::AsConfigured => "ok".to_string(),
        Verdict::WrongModel { found, expected } => format!(
            "WRONG MODEL: {} answers, nico.toml expects {} #{expected}",
            model_name(*found).map(|n| format!("{n} #{found}")).unwrap_or_else(|| format!("model {found}")),
            j.model.name()
        ),
        Verdict::WrongBaud { found } => format!(
            "WRONG BAUD: answers at {} baud, not {} (set the servo's rate with Dynamixel Wizard, or bus.baud)",
            found.iter().map(u32::to_string).collect::<Vec<_>>().join(", "),
            baud
        ),
        Verdict::WrongProtocol { found, baud } => format!(
            "WRONG PROTOCOL: answers with Protocol {} at {baud} baud (set bus.protocol, or flash the firmware)",
            protocol_name(*found)
        ),
        Verdict::Missing => format!("MISSING: no {} answers at id {}", j.model.name(), j.id),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn servo(id: u8, protocol: Protocol, baud: u32, model_number: u16) -> FoundServo {
        FoundServo { id, protocol, baud, model_number, firmware: Some(41), hardware_error: Some(0) }
    }

    #[test]
    fn comparison_tells_each_difference_apart() {
        let nico = NicoConfig::load_default().unwrap();
        let v2 = Protocol::V2;
        let mut found: Vec<FoundServo> = nico
            .joints
            .iter()
            .filter(|j| ![6, 2, 24, 26].contains(&j.servo_id))
            .map(|j| servo(j.servo_id, v2, 1_000_000, j.model.model_number(v2)))
            .collect();
        found.push(servo(2, v2, 1_000_000, 30)); // l_shoulder_y is an MX-64: an MX-28 answers
        found.push(servo(24, v2, 57_600, 30)); // l_wrist_z at the factory rate
        found.push(servo(26, Protocol::V1, 1_000_000, 29)); // l_wrist_x with the 1.0 firmware
        found.push(servo(77, v2, 1_000_000, 311)); // not NICO's
        found.push(servo(19, v2, 1_000_000, 311)); // NICO's head
        let cmp = compare(&found, &nico);
        let verdict = |name: &str| cmp.joints.iter().find(|j| j.joint == name).unwrap().verdict.clone();
        assert_eq!(verdict("l_elbow_y"), Verdict::Missing);
        assert_eq!(verdict("l_shoulder_y"), Verdict::WrongModel { found: 30, expected: 311 });
        assert_eq!(verdict("l_wrist_z"), Verdict::WrongBaud { found: vec![57_600] });
        assert_eq!(verdict("l_wrist_x"), Verdict::WrongProtocol { found: Protocol::V1, baud: 1_000_000 });
        assert_eq!(verdict("r_elbow_y"), Verdict::AsConfigured);
        assert_eq!(cmp.unexpected.iter().map(|f| f.id).collect::<Vec<_>>(), [77]);
        assert_eq!(cmp.nico_other.iter().map(|(f, n)| (f.id, *n)).collect::<Vec<_>>(), [(19, "head_z")]);
        assert!(!cmp.all_as_configured());
        let text = report(&found, &cmp);
        assert!(text.contains("summary: 8 of 12 configured servos as configured; missing 1, wrong model 1, wrong baud 1, wrong protocol 1, unexpected 1"), "{text}");
    }
}
