//! The first day with a NICO, against `mimic servo-sim` as the robot: the real `mimic` binary
//! scans the bus and calibrates joints, the real `mimic-motors` ramps from where the arms are and
//! parks them on SIGINT and SIGTERM, and a servo's hardware error stops only its own joint.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use mimic_nico::NicoConfig;
use mimic_tests::{bin_dir, repo_root, Proc};

/// `mimic servo-sim` on a link in `dir`, serving once it says so.
fn servo_sim(dir: &Path, extra: &[&str]) -> (Proc, PathBuf) {
    let link = dir.join("nico-bus");
    let mut args = vec!["servo-sim", "--link", link.to_str().unwrap()];
    args.extend_from_slice(extra);
    let mut sim = Proc::spawn_with_input("mimic", &args, &[]);
    sim.wait_for_log("serving until SIGINT/SIGTERM", Duration::from_secs(20));
    (sim, link)
}

fn mimic(args: &[&str], envs: &[(&str, &Path)]) -> Output {
    let mut cmd = Command::new(bin_dir().join("mimic"));
    cmd.args(args).current_dir(repo_root()).env("NO_COLOR", "1").env(mimic_nico::USER_CONFIG_DIR_ENV, "");
    for (k, v) in envs {
        cmd.env(k, v);
    }
    cmd.output().expect("running mimic")
}

fn text(o: &Output) -> String {
    format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn shipped() -> NicoConfig {
    NicoConfig::load_default().unwrap()
}

/// The line of `report` about `joint` in the comparison with nico.toml.
fn verdict<'a>(report: &'a str, joint: &str) -> &'a str {
    report.lines().find(|l| l.trim_start().starts_with(&format!("{joint} "))).unwrap_or_else(|| panic!("{report}"))
}

#[test]
fn scan_finds_the_configured_servos_and_tells_each_difference() {
    let dir = tempfile::tempdir().unwrap();
    // As shipped: every servo where nico.toml says, exit 0.
    let (mut sim, link) = servo_sim(dir.path(), &[]);
    let o = mimic(&["servo", "scan", "--port", link.to_str().unwrap(), "--protocol", "2.0", "--baud", "1000000"], &[]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("summary: 12 of 12 configured servos as configured"), "{}", text(&o));
    sim.stop(Duration::from_secs(10));

    // One servo missing, one unexpected, one of another model, one at another rate, one with an
    // overload: each named, and the exit status says the bus does not match.
    let (mut sim, link) = servo_sim(
        dir.path(),
        &[
            "--absent",
            "6",
            "--extra",
            "77=MX-64",
            "--model",
            "2=MX-28",
            "--servo-baud",
            "24=57600",
            "--fault",
            "26=hw:0x20",
        ],
    );
    let port = link.to_str().unwrap();
    let o = mimic(&["servo", "scan", "--port", port, "--protocol", "2.0", "--baud", "1000000,57600"], &[]);
    let report = text(&o);
    assert!(!o.status.success(), "{report}");
    assert!(verdict(&report, "l_elbow_y").contains("MISSING"), "{report}");
    assert!(verdict(&report, "l_shoulder_y").contains("WRONG MODEL: MX-28 (2.0) #30"), "{report}");
    assert!(verdict(&report, "l_wrist_z").contains("WRONG BAUD: answers at 57600 baud"), "{report}");
    assert!(verdict(&report, "l_wrist_x").contains("hardware error 0x20 overload"), "{report}");
    assert!(verdict(&report, "r_elbow_y").ends_with(" ok"), "{report}");
    assert!(report.contains("UNEXPECTED: id 77"), "{report}");
    assert!(report.contains("free the arm"), "what to do about the overload: {report}");
    sim.stop(Duration::from_secs(10));

    // Protocol 1.0 firmware (no broadcast ping: one ping per id), scanned for both protocols.
    let (mut sim, link) = servo_sim(dir.path(), &["--protocol", "1.0"]);
    let ids: Vec<String> = shipped().joints.iter().map(|j| j.servo_id.to_string()).chain(["7".into()]).collect();
    let o = mimic(
        &[
            "servo",
            "scan",
            "--port",
            link.to_str().unwrap(),
            "--baud",
            "1000000",
            "--ids",
            &ids.join(","),
            "--timeout-ms",
            "200",
        ],
        &[],
    );
    let report = text(&o);
    assert!(!o.status.success(), "nico.toml says 2.0: {report}");
    assert!(verdict(&report, "l_elbow_y").contains("WRONG PROTOCOL: answers with Protocol 1.0"), "{report}");
    assert!(report.contains("Protocol 1.0 at 1000000 baud: 12 servos"), "{report}");
    assert!(report.contains("MX-64 #310"), "{report}");
    sim.stop(Duration::from_secs(10));
}

/// Servo ticks of `joint` at NICO degrees `deg`, by the shipped map.
fn ticks(joint: &str, deg: f64) -> u32 {
    shipped().joints.iter().find(|j| j.name == joint).unwrap().deg_to_ticks(deg)
}

fn calibrate(port: &str, joint: &str, script: &Path, user: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["servo", "calibrate", joint, "--port", port, "--script", script.to_str().unwrap()];
    args.extend_from_slice(extra);
    mimic(&args, &[(mimic_nico::USER_CONFIG_DIR_ENV, user)])
}

#[test]
fn calibration_from_a_script_writes_the_users_nico_toml_and_refuses_an_inversion() {
    let dir = tempfile::tempdir().unwrap();
    let user = dir.path().join("user-config");
    let script = dir.path().join("answers.txt");
    // Enter (torque off), Enter (pose 1), Enter (pose 2), y (write).
    std::fs::write(&script, "# l_elbow_y\n\n\n\ny\n").unwrap();
    let hand = format!("6={},{}", ticks("l_elbow_y", 91.3), ticks("l_elbow_y", 3.0));
    let (mut sim, link) = servo_sim(dir.path(), &["--hand", &hand]);
    let port = link.to_str().unwrap().to_string();
    let o =
        calibrate(&port, "l_elbow_y", &script, &user, &["--pictures", dir.path().join("pictures").to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let written = user.join("nico.toml");
    let cfg = NicoConfig::load(&written).unwrap();
    let elbow = cfg.joints.iter().find(|j| j.name == "l_elbow_y").unwrap();
    assert!(
        (elbow.motor_deg[0] - 91.3).abs() <= 0.1 && (elbow.motor_deg[1] - 3.0).abs() <= 0.1,
        "{:?}",
        elbow.motor_deg
    );
    // Comments kept: the written file differs from the shipped one in that line only.
    let shipped_text = std::fs::read_to_string(NicoConfig::shipped_path()).unwrap();
    let new_text = std::fs::read_to_string(&written).unwrap();
    let changed: Vec<_> = shipped_text.lines().zip(new_text.lines()).filter(|(a, b)| a != b).collect();
    assert_eq!(changed.len(), 1, "{changed:?}");
    assert_eq!(shipped_text.lines().count(), new_text.lines().count());
    for k in 1..=2 {
        assert!(dir.path().join(format!("pictures/l_elbow_y-pose{k}.png")).is_file());
    }
    // The joint holds where the hand left it, torque on.
    sim.send_line("state");
    sim.wait_for_log("ok state", Duration::from_secs(5));
    assert!(sim.log().contains(&format!("servo 6: position {} ticks", ticks("l_elbow_y", 3.0))), "{}", sim.log());
    assert!(sim.log().lines().any(|l| l.starts_with("servo 6:") && l.ends_with("torque on")), "{}", sim.log());
    // The programs now read the user's file.
    let o = mimic(&["doctor"], &[(mimic_nico::USER_CONFIG_DIR_ENV, &user)]);
    assert!(text(&o).contains("(your calibration; it overrides"), "{}", text(&o));
    sim.stop(Duration::from_secs(10));

    // The poses the other way round would invert the joint: refused, the file untouched...
    let reversed = format!("6={},{}", ticks("l_elbow_y", 5.0), ticks("l_elbow_y", 95.0));
    let (mut sim, link) = servo_sim(dir.path(), &["--hand", &reversed]);
    let port = link.to_str().unwrap().to_string();
    let o = calibrate(&port, "l_elbow_y", &script, &user, &[]);
    assert!(!o.status.success());
    assert!(text(&o).contains("--allow-reverse") && text(&o).contains("inverts the joint's sense"), "{}", text(&o));
    assert_eq!(std::fs::read_to_string(&written).unwrap(), new_text);
    assert!(text(&o).contains("torque on: l_elbow_y holds where it is"), "{}", text(&o));
    sim.stop(Duration::from_secs(10));
    // ... unless allowed; the previous file is kept as a backup beside it.
    let (mut sim, link) = servo_sim(dir.path(), &["--hand", &reversed]);
    let port = link.to_str().unwrap().to_string();
    let o = calibrate(&port, "l_elbow_y", &script, &user, &["--allow-reverse"]);
    assert!(o.status.success(), "{}", text(&o));
    let cfg = NicoConfig::load(&written).unwrap();
    assert_eq!(cfg.joints.iter().find(|j| j.name == "l_elbow_y").unwrap().motor_deg, [5.0, 95.0]);
    let backups: Vec<PathBuf> = std::fs::read_dir(&user)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("nico.toml.bak-"))
        .collect();
    assert_eq!(backups.len(), 1, "{backups:?}");
    assert_eq!(std::fs::read_to_string(&backups[0]).unwrap(), new_text);
    sim.stop(Duration::from_secs(10));

    // A script that ends early is an error naming the prompt; nothing is written.
    std::fs::write(&script, "\n").unwrap();
    let (mut sim, link) = servo_sim(dir.path(), &[]);
    let before = std::fs::read_to_string(&written).unwrap();
    let o = calibrate(link.to_str().unwrap(), "l_elbow_y", &script, &user, &[]);
    assert!(!o.status.success() && text(&o).contains("ended at the prompt"), "{}", text(&o));
    assert_eq!(std::fs::read_to_string(&written).unwrap(), before);
    sim.stop(Duration::from_secs(10));
}
