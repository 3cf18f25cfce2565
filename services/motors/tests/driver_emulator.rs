//! The driver (both protocols, every instruction it uses) against the emulator on a real
//! pseudo-terminal, and the start-up errors for a missing port, wrong baud, absent servo and
//! wrong model.
//!
//! The emulator is a thread: on a loaded machine it may answer later than the driver's
//! production reply timeout (34 ms, the SDK's), so the tests that need replies wait
//! [`REPLY_TIMEOUT`]. Tests that expect no answer at all (wrong baud or protocol) keep the
//! production timeout: a late emulator cannot turn their silence into a reply.

use std::time::Duration;

use mimic_motors::bus::{open_bus_with_timeout, BusError};
use mimic_motors::control_table::{le_value, ControlTable};
use mimic_motors::emulator::{Emulator, EmulatorConfig, Fault, ServoSpec};
use mimic_motors::{MotorController, MotorError, MotorsConfig};
use mimic_nico::{NicoConfig, Protocol, ServoModel};

/// Reply timeout where replies are expected (the absent or silent servos' timeouts cost this).
const REPLY_TIMEOUT: Duration = Duration::from_millis(500);

fn emulator(protocol: Protocol, servos: &[(u8, ServoModel)]) -> Emulator {
    let servos = servos.iter().map(|&(id, model)| ServoSpec::new(id, model, 2048)).collect();
    Emulator::start(EmulatorConfig { protocol, baud: 1_000_000, servos, model_wire_time: false }).unwrap()
}

#[test]
fn every_instruction_on_both_protocols() {
    for protocol in [Protocol::V1, Protocol::V2] {
        let emu = emulator(protocol, &[(1, ServoModel::Mx28), (2, ServoModel::Mx64), (3, ServoModel::Mx28)]);
        let t = ControlTable::for_protocol(protocol);
        let mut bus = open_bus_with_timeout(emu.port_path(), 1_000_000, protocol, REPLY_TIMEOUT).unwrap();
        assert_eq!(bus.protocol(), protocol);
        // Ping returns the model number (1.0 reads it after the ping).
        assert_eq!(bus.ping(1).unwrap(), ServoModel::Mx28.model_number(protocol));
        assert_eq!(bus.ping(2).unwrap(), ServoModel::Mx64.model_number(protocol));
        assert!(matches!(bus.ping(9), Err(BusError::Timeout { id: 9 })), "{protocol:?}");
        // Write + read.
        bus.write(1, t.goal_position.addr, &mimic_motors::control_table::le_bytes(1234, t.goal_position.size)).unwrap();
        let r = bus.read(1, t.goal_position.addr, t.goal_position.size).unwrap();
        assert_eq!(le_value(&r.data), 1234);
        assert_eq!(emu.snapshot(1).unwrap().goal_ticks, 1234);
        // Sync write to three servos in one packet.
        let items: Vec<(u8, Vec<u8>)> = [(1u8, 100u32), (2, 200), (3, 300)]
            .iter()
            .map(|&(id, v)| (id, mimic_motors::control_table::le_bytes(v, t.goal_position.size)))
            .collect();
        bus.sync_write(t.goal_position.addr, t.goal_position.size, &items).unwrap();
        // Sync read (one Read per servo on 1.0).
        let replies = bus.sync_read(&[1, 2, 3], t.goal_position.addr, t.goal_position.size).unwrap();
        let values: Vec<u32> = replies.into_iter().map(|r| le_value(&r.unwrap().data)).collect();
        assert_eq!(values, [100, 200, 300], "{protocol:?}");
        // A refused write comes back as the servo's status error.
        let err = bus.write(1, t.present_position.addr, &[0]).unwrap_err();
        assert!(matches!(err, BusError::Status { id: 1, .. }), "{protocol:?}: {err}");
        // Faults: a silent servo, then a bad checksum; the other servos are unaffected (a silent
        // servo must not make the next one's reply look wrong).
        emu.set_fault(2, Fault { no_reply: true, ..Fault::default() });
        let replies = bus.sync_read(&[1, 2, 3], t.present_position.addr, t.present_position.size).unwrap();
        assert!(replies[0].is_ok() && replies[2].is_ok(), "{protocol:?}: {replies:?}");
        assert!(matches!(replies[1], Err(BusError::Timeout { id: 2 })), "{protocol:?}: {:?}", replies[1]);
        emu.set_fault(2, Fault::default());
        emu.set_fault(3, Fault { corrupt_checksum: true, ..Fault::default() });
        let replies = bus.sync_read(&[1, 2, 3], t.present_position.addr, t.present_position.size).unwrap();
        assert!(replies[0].is_ok() && replies[1].is_ok(), "{protocol:?}: {replies:?}");
        assert!(matches!(replies[2], Err(BusError::Checksum { id: 3 })), "{protocol:?}: {:?}", replies[2]);
        emu.set_fault(3, Fault::default());
        emu.set_fault(1, Fault { hardware_error: 0x04, ..Fault::default() });
        let r = bus.read(1, t.present_position.addr, t.present_position.size).unwrap();
        assert!(r.alert);
        match protocol {
            Protocol::V1 => assert_eq!(r.hardware_error, Some(0x04)),
            Protocol::V2 => assert_eq!(bus.read(1, 70, 1).unwrap().data, [0x04]),
        }
        assert_eq!(emu.stats().rejected, 0, "the driver sends only well-formed packets");
    }
}

#[test]
fn protocol2_replies_needing_byte_stuffing_are_read_correctly() {
    // Profile Velocity (112) = FF FF FF FF followed by Goal Position (116) = 0x07FD puts
    // FF FF FF FF FD on the wire: both sides must stuff and unstuff it (the case `dynamixel2`
    // 0.9.1 gets wrong in both directions, see bus.rs; the strict emulator drops such a packet
    // sent unstuffed, as a servo would).
    let emu = emulator(Protocol::V2, &[(1, ServoModel::Mx28), (2, ServoModel::Mx28)]);
    let mut bus = open_bus_with_timeout(emu.port_path(), 1_000_000, Protocol::V2, REPLY_TIMEOUT).unwrap();
    let expected = [0xFF, 0xFF, 0xFF, 0xFF, 0xFD, 0x07, 0x00, 0x00];
    for id in [1, 2] {
        bus.write(id, 112, &expected).unwrap();
    }
    assert_eq!(bus.read(1, 112, 8).unwrap().data, expected);
    // Sync write of the same bytes (needs stuffing too).
    bus.sync_write(112, 8, &[(1, expected.to_vec()), (2, expected.to_vec())]).unwrap();
    assert_eq!(emu.stats().rejected, 0);
    let replies = bus.sync_read(&[1, 2], 112, 8).unwrap();
    for r in replies {
        assert_eq!(r.unwrap().data, expected);
    }
}

fn nico(protocol: Protocol) -> NicoConfig {
    let mut n = NicoConfig::load_default().unwrap();
    n.bus.protocol = protocol;
    n
}

/// The real driver on the test's port, with the production reply timeout: for the tests that
/// expect no answer.
fn real_bus_cfg() -> MotorsConfig {
    MotorsConfig { simulate: false, ..MotorsConfig::default() }
}

/// The same, waiting [`REPLY_TIMEOUT`]: for the tests that need the servos' replies.
fn answering_bus_cfg() -> MotorsConfig {
    MotorsConfig { reply_timeout_ms: REPLY_TIMEOUT.as_millis() as u64, ..real_bus_cfg() }
}

#[test]
fn missing_port_names_the_port() {
    let mut n = nico(Protocol::V2);
    n.bus.port = "/tmp/mimic-motors-test-no-such-port".into();
    let err = MotorController::open(&n, &real_bus_cfg()).unwrap_err();
    assert!(matches!(err, MotorError::PortMissing { .. }));
    assert!(err.to_string().contains("/tmp/mimic-motors-test-no-such-port"), "{err}");
}

#[test]
fn wrong_baud_gets_no_answer_and_says_what_was_expected() {
    let n = nico(Protocol::V2);
    let emu = Emulator::start(EmulatorConfig::from_nico(&n)).unwrap();
    let mut wrong = n.clone();
    wrong.bus.baud = 57_600;
    let err = MotorController::open_port(&wrong, &real_bus_cfg(), emu.port_path(), None).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, MotorError::NoAnswer { .. }), "{text}");
    assert!(
        text.contains("57600") && text.contains(&emu.port_path().display().to_string()) && text.contains("22"),
        "{text}"
    );
    assert!(emu.stats().baud_mismatch_bytes > 0);
}

#[test]
fn wrong_protocol_gets_no_answer() {
    let n = nico(Protocol::V2);
    let emu = Emulator::start(EmulatorConfig::from_nico(&n)).unwrap();
    let v1 = nico(Protocol::V1);
    let err = MotorController::open_port(&v1, &real_bus_cfg(), emu.port_path(), None).unwrap_err();
    assert!(matches!(err, MotorError::NoAnswer { protocol: "1.0", .. }), "{err}");
}

#[test]
fn absent_servo_names_its_id_and_joint() {
    let n = nico(Protocol::V2);
    let mut cfg = EmulatorConfig::from_nico(&n);
    cfg.servos.retain(|s| s.id != 6);
    let emu = Emulator::start(cfg).unwrap();
    let err = MotorController::open_port(&n, &answering_bus_cfg(), emu.port_path(), None).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, MotorError::ServoAbsent { id: 6, .. }), "{text}");
    assert!(text.contains("l_elbow_y") && text.contains("MX-64"), "{text}");
    // With require_all_servos = false it starts, reports the servo absent and drives the rest.
    let cfg = MotorsConfig { require_all_servos: false, ..answering_bus_cfg() };
    let mut c = MotorController::open_port(&n, &cfg, emu.port_path(), None).unwrap();
    let state = c.step(mimic_common::clock::monotonic_ns()).unwrap();
    let elbow = mimic_common::NicoJoint::from_name("l_elbow_y").unwrap().index();
    assert_ne!(state.servos[elbow].fault_flags & mimic_common::fault::ABSENT, 0);
    assert_eq!(state.servos.iter().filter(|s| s.fresh == 1).count(), 11);
}

#[test]
fn wrong_model_is_refused() {
    let n = nico(Protocol::V1);
    let mut cfg = EmulatorConfig::from_nico(&n);
    for s in &mut cfg.servos {
        if s.id == 2 {
            s.model = ServoModel::Mx28;
        }
    }
    let emu = Emulator::start(cfg).unwrap();
    let err = MotorController::open_port(&n, &answering_bus_cfg(), emu.port_path(), None).unwrap_err();
    assert!(matches!(err, MotorError::WrongModel { id: 2, found: 29, expected: 310, .. }), "{err}");
    assert!(err.to_string().contains("l_shoulder_y"));
}

/// A servo hears only its own rate, as on a real bus: one set to 57600 stays silent at 1 Mbps and
/// answers at 57600; writing its Baud Rate register moves it (after the reply) to the new rate.
#[test]
fn each_servo_answers_at_its_own_baud_rate_only() {
    for protocol in [Protocol::V1, Protocol::V2] {
        let mut slow = ServoSpec::new(2, ServoModel::Mx64, 2048);
        slow.baud = Some(57_600);
        let cfg = EmulatorConfig {
            protocol,
            baud: 1_000_000,
            servos: vec![ServoSpec::new(1, ServoModel::Mx28, 2048), slow],
            model_wire_time: false,
        };
        let emu = Emulator::start(cfg).unwrap();
        let t = ControlTable::for_protocol(protocol);
        let mut fast = open_bus_with_timeout(emu.port_path(), 1_000_000, protocol, REPLY_TIMEOUT).unwrap();
        assert_eq!(fast.ping(1).unwrap(), ServoModel::Mx28.model_number(protocol), "{protocol:?}");
        assert!(matches!(fast.ping(2), Err(BusError::Timeout { id: 2 })), "{protocol:?}");
        drop(fast);
        let mut at_57600 = open_bus_with_timeout(emu.port_path(), 57_600, protocol, REPLY_TIMEOUT).unwrap();
        assert_eq!(at_57600.ping(2).unwrap(), ServoModel::Mx64.model_number(protocol), "{protocol:?}");
        assert!(matches!(at_57600.ping(1), Err(BusError::Timeout { id: 1 })), "{protocol:?}");
        // Move servo 2 to 1 Mbps (EEPROM: torque is off): it answers the write, then only there.
        let value = t.register_for_baud(1_000_000).unwrap();
        at_57600.write(2, t.baud_rate.addr, &[value as u8]).unwrap();
        assert!(at_57600.ping(2).is_err(), "{protocol:?}");
        drop(at_57600);
        let mut fast = open_bus_with_timeout(emu.port_path(), 1_000_000, protocol, REPLY_TIMEOUT).unwrap();
        assert_eq!(fast.ping(2).unwrap(), ServoModel::Mx64.model_number(protocol), "{protocol:?}");
    }
}

/// The test double of a person moving a limp arm: each position read with torque off finds the
/// servo at the next queued position; with torque on it pulls back to its goal.
#[test]
fn a_hand_moves_the_limp_servo_between_reads() {
    let emu = emulator(Protocol::V2, &[(6, ServoModel::Mx64)]);
    let t = ControlTable::for_protocol(Protocol::V2);
    let mut bus = open_bus_with_timeout(emu.port_path(), 1_000_000, Protocol::V2, REPLY_TIMEOUT).unwrap();
    assert!(emu.queue_hand_positions(6, &[3000, 1000]));
    let read = |bus: &mut Box<dyn mimic_motors::bus::ServoBus>| {
        le_value(&bus.read(6, t.present_position.addr, t.present_position.size).unwrap().data)
    };
    assert_eq!(read(&mut bus), 3000);
    assert_eq!(read(&mut bus), 1000);
    assert_eq!(read(&mut bus), 1000, "the last position stays");
    bus.write(6, t.goal_position.addr, &1000u32.to_le_bytes()).unwrap();
    bus.write(6, t.torque_enable.addr, &[1]).unwrap();
    assert!(emu.set_position(6, 1500));
    std::thread::sleep(Duration::from_millis(600));
    let back = read(&mut bus);
    assert!(back.abs_diff(1000) <= 2, "with torque on it returns to its goal: {back}");
}
