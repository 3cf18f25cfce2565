//! The emulator against hand-built packets from the ROBOTIS protocol documents (e-manual
//! examples, byte for byte), and its strictness with malformed packets.

use std::time::Instant;

use mimic_motors::emulator::{Fault, SimBus, SimServo};
use mimic_nico::{Protocol, ServoModel};

fn bus(protocol: Protocol, servos: &[(u8, u32)]) -> SimBus {
    SimBus::new(
        protocol,
        servos.iter().map(|&(id, ticks)| SimServo::new(id, ServoModel::Mx28, protocol, ticks)).collect(),
    )
}

#[test]
fn protocol2_emanual_read_write_sync_write_sync_read() {
    let mut b = bus(Protocol::V2, &[(1, 166), (2, 0x081F)]);
    let now = Instant::now();
    // Read Present Position (132, 4 bytes) of id 1 -> 166.
    let reply = b.feed(&[0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x02, 0x84, 0x00, 0x04, 0x00, 0x1D, 0x15], now);
    assert_eq!(reply, [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x08, 0x00, 0x55, 0x00, 0xA6, 0x00, 0x00, 0x00, 0x8C, 0xC0]);
    // Sync Read of Present Position from ids 1 and 2: two status packets, in id-list order.
    let reply =
        b.feed(&[0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x09, 0x00, 0x82, 0x84, 0x00, 0x04, 0x00, 0x01, 0x02, 0xCE, 0xFA], now);
    let mut expected = vec![0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x08, 0x00, 0x55, 0x00, 0xA6, 0x00, 0x00, 0x00, 0x8C, 0xC0];
    expected.extend([0xFF, 0xFF, 0xFD, 0x00, 0x02, 0x08, 0x00, 0x55, 0x00, 0x1F, 0x08, 0x00, 0x00, 0xBA, 0xBE]);
    assert_eq!(reply, expected);
    // Write Goal Position (116) = 512 to id 1 -> the e-manual's status packet.
    let reply =
        b.feed(&[0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x09, 0x00, 0x03, 0x74, 0x00, 0x00, 0x02, 0x00, 0x00, 0xCA, 0x89], now);
    assert_eq!(reply, [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x04, 0x00, 0x55, 0x00, 0xA1, 0x0C]);
    assert_eq!(b.servo(1).unwrap().snapshot().goal_ticks, 512);
    // Sync Write Goal Position: id 1 <- 150, id 2 <- 170; broadcast, so no reply.
    let reply = b.feed(
        &[
            0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x11, 0x00, 0x83, 0x74, 0x00, 0x04, 0x00, 0x01, 0x96, 0x00, 0x00, 0x00, 0x02,
            0xAA, 0x00, 0x00, 0x00, 0x82, 0x87,
        ],
        now,
    );
    assert!(reply.is_empty());
    assert_eq!((b.servo(1).unwrap().snapshot().goal_ticks, b.servo(2).unwrap().snapshot().goal_ticks), (150, 170));
    assert_eq!(b.stats.rejected, 0);
}

#[test]
fn protocol2_ping_reports_the_mx_model_number() {
    let mut b = bus(Protocol::V2, &[(1, 2048)]);
    // The e-manual's ping instruction for id 1.
    let reply = b.feed(&[0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E], Instant::now());
    let status = mimic_motors::protocol::v2::parse_status(&reply).unwrap();
    // MX-28(2.0): model number 30, then the firmware version.
    assert_eq!((status.id, status.error, &status.params[..2]), (1, 0, &[30u8, 0][..]));
}

#[test]
fn protocol1_emanual_ping_read_write_sync_write() {
    let mut b = bus(Protocol::V1, &[(1, 2048), (2, 2048)]);
    let now = Instant::now();
    assert_eq!(b.feed(&[0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB], now), [0xFF, 0xFF, 0x01, 0x02, 0x00, 0xFC]);
    // Read the temperature (43, 1 byte): the e-manual's servo is at 32 C.
    b.servo_mut(1).unwrap().memory[43] = 32;
    assert_eq!(
        b.feed(&[0xFF, 0xFF, 0x01, 0x04, 0x02, 0x2B, 0x01, 0xCC], now),
        [0xFF, 0xFF, 0x01, 0x03, 0x00, 0x20, 0xDB]
    );
    // Sync write goal position + moving speed (30, 4 bytes) to ids 0..3 (ids 1 and 2 exist here).
    let sync = [
        0xFF, 0xFF, 0xFE, 0x18, 0x83, 0x1E, 0x04, 0x00, 0x10, 0x00, 0x50, 0x01, 0x01, 0x20, 0x02, 0x60, 0x03, 0x02,
        0x30, 0x00, 0x70, 0x01, 0x03, 0x20, 0x02, 0x80, 0x03, 0x12,
    ];
    assert!(b.feed(&sync, now).is_empty());
    assert_eq!(b.servo(1).unwrap().snapshot().goal_ticks, 0x0220);
    assert_eq!(b.servo(1).unwrap().snapshot().profile_velocity_raw, 0x0360);
    assert_eq!(b.servo(2).unwrap().snapshot().goal_ticks, 0x0030);
    // Write id 1's ID register (3) to 0: the status comes from the new id.
    assert_eq!(b.feed(&[0xFF, 0xFF, 0x01, 0x04, 0x03, 0x03, 0x00, 0xF4], now), [0xFF, 0xFF, 0x00, 0x02, 0x00, 0xFD]);
    assert!(b.servo(0).is_some());
}

#[test]
fn malformed_packets_get_no_reply_and_the_bus_recovers() {
    for protocol in [Protocol::V1, Protocol::V2] {
        let mut b = bus(protocol, &[(1, 2048)]);
        let now = Instant::now();
        let ping = match protocol {
            Protocol::V1 => mimic_motors::protocol::v1::encode_instruction(1, 0x01, &[]),
            Protocol::V2 => mimic_motors::protocol::v2::encode_instruction(1, 0x01, &[]),
        };
        let mut bad = ping.clone();
        *bad.last_mut().unwrap() ^= 0x01;
        assert!(b.feed(&bad, now).is_empty(), "{protocol:?}: bad checksum must get silence");
        assert_eq!(b.stats.rejected, 1);
        // Noise, then a packet split across two reads: the servo still answers it.
        let mut stream = vec![0x00, 0x42, 0xFF];
        stream.extend_from_slice(&ping[..4]);
        assert!(b.feed(&stream, now).is_empty());
        assert!(!b.feed(&ping[4..], now).is_empty(), "{protocol:?}: split packet after noise");
    }
}

#[test]
fn instruction_and_access_errors_are_reported_like_a_servo() {
    use mimic_motors::protocol::{v1, v2};
    let mut b = bus(Protocol::V2, &[(1, 2048)]);
    let now = Instant::now();
    // Unknown instruction -> Instruction Error.
    let r = v2::parse_status(&b.feed(&v2::encode_instruction(1, 0x7A, &[]), now)).unwrap();
    assert_eq!(r.error, v2::error_code::INSTRUCTION);
    // Write to Present Position (read-only) -> Access Error.
    let r = v2::parse_status(&b.feed(&v2::encode_instruction(1, 0x03, &[132, 0, 1, 0, 0, 0]), now)).unwrap();
    assert_eq!(r.error, v2::error_code::ACCESS);
    // EEPROM (Max Position Limit, 48) is locked while torque is on.
    b.feed(&v2::encode_instruction(1, 0x03, &[64, 0, 1]), now);
    let r = v2::parse_status(&b.feed(&v2::encode_instruction(1, 0x03, &[48, 0, 0, 8, 0, 0]), now)).unwrap();
    assert_eq!(r.error, v2::error_code::ACCESS);
    // Read beyond the table.
    let r = v2::parse_status(&b.feed(&v2::encode_instruction(1, 0x02, &[200, 0, 4, 0]), now)).unwrap();
    assert_eq!(r.error, v2::error_code::ACCESS);

    let mut b = bus(Protocol::V1, &[(1, 2048)]);
    let r = v1::parse_status(&b.feed(&v1::encode_instruction(1, 0x7A, &[]), now)).unwrap();
    assert_eq!(r.error, v1::error_bit::INSTRUCTION);
    // Goal beyond the CCW angle limit -> Angle Limit error bit.
    b.feed(&v1::encode_instruction(1, 0x03, &[8, 0x00, 0x08]), now); // CCW limit = 2048
    let r = v1::parse_status(&b.feed(&v1::encode_instruction(1, 0x03, &[30, 0x00, 0x0C]), now)).unwrap();
    assert_eq!(r.error, v1::error_bit::ANGLE_LIMIT);
}

#[test]
fn injected_faults_show_on_the_wire() {
    use mimic_motors::protocol::{v1, v2, PacketError};
    let now = Instant::now();
    let mut b = bus(Protocol::V2, &[(1, 2048), (2, 2048)]);
    b.servo_mut(1).unwrap().set_fault(Fault { no_reply: true, ..Fault::default() });
    assert!(b.feed(&v2::encode_instruction(1, 0x01, &[]), now).is_empty());
    b.servo_mut(2).unwrap().set_fault(Fault { corrupt_checksum: true, ..Fault::default() });
    let reply = b.feed(&v2::encode_instruction(2, 0x01, &[]), now);
    assert!(matches!(v2::parse_status(&reply), Err(PacketError::Checksum { .. })));
    b.servo_mut(2).unwrap().set_fault(Fault { hardware_error: 0x20, ..Fault::default() });
    let r = v2::parse_status(&b.feed(&v2::encode_instruction(2, 0x02, &[70, 0, 1, 0]), now)).unwrap();
    assert_eq!((r.error, r.params[0]), (v2::error_code::ALERT_BIT, 0x20));

    let mut b = bus(Protocol::V1, &[(1, 2048)]);
    b.servo_mut(1).unwrap().set_fault(Fault { hardware_error: 0x04 | 0x20, ..Fault::default() });
    let r = v1::parse_status(&b.feed(&v1::encode_instruction(1, 0x01, &[]), now)).unwrap();
    assert_eq!(r.error, v1::error_bit::OVERHEATING | v1::error_bit::OVERLOAD);
}

#[test]
fn servos_move_first_order_at_the_profile_velocity() {
    use mimic_motors::protocol::v2;
    let mut b = bus(Protocol::V2, &[(1, 1000)]);
    let t0 = Instant::now();
    // Profile velocity 100 units = 22.9 rpm = 137.4 deg/s; torque on; goal 3000 ticks (176 deg away).
    b.feed(&v2::encode_instruction(1, 0x03, &[112, 0, 100, 0, 0, 0]), t0);
    b.feed(&v2::encode_instruction(1, 0x03, &[64, 0, 1]), t0);
    b.feed(&v2::encode_instruction(1, 0x03, &[116, 0, 0xB8, 0x0B, 0, 0]), t0);
    let mut t = t0;
    for _ in 0..50 {
        t += std::time::Duration::from_millis(10);
        b.advance_to(t);
    }
    let moved_deg = (b.servo(1).unwrap().snapshot().position_ticks - 1000.0) * 360.0 / 4096.0;
    assert!((moved_deg - 137.4 * 0.5).abs() < 1.0, "moved {moved_deg} deg in 0.5 s");
    for _ in 0..300 {
        t += std::time::Duration::from_millis(10);
        b.advance_to(t);
    }
    assert!((b.servo(1).unwrap().snapshot().position_ticks - 3000.0).abs() < 1.0, "settles on the goal");
}
