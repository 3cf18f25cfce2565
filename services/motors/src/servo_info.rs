//! What a Dynamixel servo says about itself, in words: model numbers as names, and the hardware
//! error bits with what each means and what to do about it (ROBOTIS e-manual: Model Number and
//! Hardware Error Status of each model; Protocol 1.0 reports the same bits in its status byte).

/// Hardware error bits (Protocol 2.0's Hardware Error Status layout; Protocol 1.0's status error
/// byte has input voltage, overheating and overload at the same positions).
pub mod hardware_bit {
    pub const INPUT_VOLTAGE: u8 = 0x01;
    pub const OVERHEATING: u8 = 0x04;
    pub const MOTOR_ENCODER: u8 = 0x08;
    pub const ELECTRICAL_SHOCK: u8 = 0x10;
    pub const OVERLOAD: u8 = 0x20;
    /// Not a servo bit: the driver could not read the status (set in the robot state then).
    pub const UNREADABLE: u8 = 0x80;
}

/// Each bit's name and what the user can do about it.
const HARDWARE_BITS: [(u8, &str, &str); 6] = [
    (
        hardware_bit::INPUT_VOLTAGE,
        "input voltage",
        "the supply is outside the servo's range: check the power supply and its cable (NICO's MX servos run at 12 V)",
    ),
    (
        hardware_bit::OVERHEATING,
        "overheating",
        "let the servo cool down and lower its load (a joint pushing against something)",
    ),
    (hardware_bit::MOTOR_ENCODER, "motor encoder", "the position sensor fails: the servo needs repair"),
    (
        hardware_bit::ELECTRICAL_SHOCK,
        "electrical shock",
        "an electrical fault or a short: switch the power off and check the wiring",
    ),
    (
        hardware_bit::OVERLOAD,
        "overload",
        "the joint was held or blocked beyond the servo's torque: free the arm, then power the servo off and on",
    ),
    (hardware_bit::UNREADABLE, "unreadable", "the servo's error status could not be read: check its cable"),
];

/// Names of the set bits of a hardware error byte, e.g. `overheating, overload` (`none` for 0).
pub fn hardware_error_names(bits: u8) -> String {
    let v: Vec<&str> = HARDWARE_BITS.iter().filter(|(b, _, _)| bits & b != 0).map(|(_, n, _)| *n).collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

/// What to do about each set bit, one sentence each (empty for 0).
pub fn hardware_error_advice(bits: u8) -> String {
    HARDWARE_BITS
        .iter()
        .filter(|(b, _, _)| bits & b != 0)
        .map(|(_, n, advice)| format!("{n}: {advice}"))
        .collect::<Vec<_>>()
        .join("; ")
}

/// Dynamixel model numbers and names: NICO's MX servos under both firmwares, and common models
/// a lab bus may also carry.
const MODELS: [(u16, &str); 20] = [
    (12, "AX-12A"),
    (18, "AX-18A"),
    (300, "AX-12W"),
    (24, "RX-24F"),
    (28, "RX-28"),
    (64, "RX-64"),
    (29, "MX-28"),
    (30, "MX-28 (2.0)"),
    (310, "MX-64"),
    (311, "MX-64 (2.0)"),
    (320, "MX-106"),
    (321, "MX-106 (2.0)"),
    (360, "MX-12W"),
    (350, "XL-320"),
    (1060, "XL430-W250"),
    (1020, "XM430-W350"),
    (1030, "XM430-W210"),
    (1000, "XH430-W210"),
    (1010, "XH430-W350"),
    (1120, "XM540-W270"),
];

/// The model's name for a model number, e.g. 311 -> `MX-64 (2.0)`.
pub fn model_name(model_number: u16) -> Option<&'static str> {
    MODELS.iter().find(|(n, _)| *n == model_number).map(|(_, name)| *name)
}

/// NICO's servos outside the arms (they share the arms' bus and answer pings; this project does
/// not drive them): NICO-software's json/nico_humanoid_upper.json.
pub fn nico_other_servo(id: u8) -> Option<&'static str> {
    match id {
        19 => Some("head_z"),
        20 => Some("head_y"),
        27 => Some("r_indexfingers_x"),
        28 => Some("l_indexfingers_x"),
        29 => Some("r_thumb_x"),
        30 => Some("l_thumb_x"),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bits_are_named_with_advice_and_models_by_number() {
        assert_eq!(hardware_error_names(0), "none");
        assert_eq!(hardware_error_names(0x24), "overheating, overload");
        let advice = hardware_error_advice(0x21);
        assert!(advice.starts_with("input voltage: ") && advice.contains("; overload: "), "{advice}");
        assert_eq!(hardware_error_advice(0), "");
        assert_eq!(model_name(311), Some("MX-64 (2.0)"));
        assert_eq!(model_name(29), Some("MX-28"));
        assert_eq!(model_name(4242), None);
        assert_eq!(nico_other_servo(19), Some("head_z"));
        assert_eq!(nico_other_servo(2), None);
    }
}
