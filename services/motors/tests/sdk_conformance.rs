//! The conformance test nobody here wrote: ROBOTIS' DynamixelSDK (`pip install dynamixel-sdk`)
//! drives the emulator through a pty link, exactly as `mimic servo-sim` serves it: ping (model
//! numbers), read, write, sync write, and sync read on Protocol 2.0.
//! The Python is `$MIMIC_PYTHON` (scripts/test.sh points it at the set-up's venv) or `python3`.
//! Skips (with a message) only when the package is not importable outside CI; under CI (`CI` set)
//! a missing SDK fails the test, so a broken set-up cannot pass silently.

use std::process::Command;

use mimic_motors::emulator::{Emulator, EmulatorConfig};
use mimic_nico::{NicoConfig, Protocol};

fn python() -> String {
    std::env::var("MIMIC_PYTHON").ok().filter(|p| !p.is_empty()).unwrap_or_else(|| "python3".to_string())
}

fn sdk_available() -> bool {
    Command::new(python()).args(["-c", "import dynamixel_sdk"]).output().map(|o| o.status.success()).unwrap_or(false)
}

#[test]
fn dynamixel_sdk_talks_to_the_emulator() {
    if !sdk_available() {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI: {} cannot import dynamixel_sdk; scripts/setup.sh --test installs it",
            python()
        );
        eprintln!("SKIPPED: python3 cannot import dynamixel_sdk; run `pip install dynamixel-sdk` to run the DynamixelSDK conformance test");
        return;
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/dynamixel_sdk_conformance.py");
    let dir = tempfile::tempdir().unwrap();
    for protocol in [Protocol::V2, Protocol::V1] {
        let mut nico = NicoConfig::load_default().unwrap();
        nico.bus.protocol = protocol;
        let link = dir.path().join(format!("servo-sim-{protocol:?}"));
        let emu = Emulator::start_with_link(EmulatorConfig::from_nico(&nico), &link).unwrap();
        let mut cmd = Command::new(python());
        cmd.arg(script)
            .arg(&link)
            .arg(if protocol == Protocol::V2 { "2.0" } else { "1.0" })
            .arg(nico.bus.baud.to_string());
        for j in &nico.joints {
            cmd.arg(format!("{}:{}", j.servo_id, j.model.model_number(protocol)));
        }
        let out = cmd.output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success() && stdout.contains("CONFORMANT"),
            "{protocol:?}:\n{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(emu.stats().rejected, 0, "{protocol:?}: the SDK's packets must all parse");
        emu.stop();
        assert!(!link.exists(), "the link is removed on stop");
    }
}
