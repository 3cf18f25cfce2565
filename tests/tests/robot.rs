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

/// A NICO config whose l_elbow_y rests at 20 degrees (its neutral is 0), so that a park is told
/// apart from the start's move to neutral and from torque going off where the arm is.
fn nico_resting_elbow_at_20(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(NicoConfig::shipped_path()).unwrap();
    let at = text.find("name = \"l_elbow_y\"").unwrap();
    let rest = at + text[at..].find("rest_deg = 0.0").unwrap();
    let text = format!("{}rest_deg = 20.0{}", &text[..rest], &text[rest + "rest_deg = 0.0".len()..]);
    let path = dir.join("nico.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The shipped motors config (on_exit = "park") with a reply timeout for a loaded machine and
/// `fault_retry_ms`.
fn motors_config(dir: &Path, fault_retry_ms: u64) -> PathBuf {
    let text = std::fs::read_to_string(repo_root().join("config/motors.toml")).unwrap();
    assert!(text.contains("on_exit = \"park\""), "park is the shipped exit");
    let text = text
        .replace("reply_timeout_ms = 34", "reply_timeout_ms = 200")
        .replace("fault_retry_ms = 1000", &format!("fault_retry_ms = {fault_retry_ms}"));
    let path = dir.join("motors.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// `mimic-motors` on the servo-sim at `link`, ready.
fn motors(dir: &Path, domain: &str, link: &Path, nico: &Path, motors_cfg: &Path) -> Proc {
    let pipeline = mimic_tests::pipeline_config(dir, domain, |_| {});
    let mut m = Proc::spawn(
        "mimic-motors",
        &[
            "--config",
            pipeline.to_str().unwrap(),
            "--port",
            link.to_str().unwrap(),
            "--nico-config",
            nico.to_str().unwrap(),
            "--motors-config",
            motors_cfg.to_str().unwrap(),
        ],
        &[],
    );
    m.wait_for_log("motors ready", Duration::from_secs(30));
    m
}

/// The servo-sim's `state` answer for servo `id`: (position ticks, torque on).
fn servo_state(sim: &mut Proc, id: u8) -> (i64, bool) {
    let before = sim.log().matches("ok state").count();
    sim.send_line("state");
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    while sim.log().matches("ok state").count() == before {
        assert!(std::time::Instant::now() < deadline, "no state answer: {}", sim.log());
        std::thread::sleep(Duration::from_millis(20));
    }
    let log = sim.log();
    let line = log.lines().rev().find(|l| l.starts_with(&format!("servo {id}: "))).unwrap();
    let ticks: i64 = line.split("position ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    (ticks, line.ends_with("torque on"))
}

#[test]
fn the_motors_stage_parks_the_arms_on_sigint_and_on_sigterm() {
    let nico_cfg = NicoConfig::load_default().unwrap();
    let elbow = nico_cfg.joints.iter().find(|j| j.name == "l_elbow_y").unwrap();
    for (signal, name) in [(libc::SIGINT, "SIGINT"), (libc::SIGTERM, "SIGTERM")] {
        let dir = tempfile::tempdir().unwrap();
        let nico = nico_resting_elbow_at_20(dir.path());
        let start = format!("6={}", elbow.deg_to_ticks(-40.0));
        let (mut sim, link) = servo_sim(dir.path(), &["--config", nico.to_str().unwrap(), "--start", &start]);
        let domain = mimic_tests::unique_domain(&format!("park{signal}"));
        let mut m = motors(dir.path(), &domain, &link, &nico, &motors_config(dir.path(), 1000));
        std::thread::sleep(Duration::from_millis(300));
        let (ticks, torque) = servo_state(&mut sim, 6);
        assert!(torque, "{name}: holding before the stop");
        assert!(elbow.ticks_to_deg(ticks as u32) < 0.0, "{name}: still on its way from -40 to neutral");
        m.signal(signal);
        let status = m.wait(Duration::from_secs(30));
        let log = m.log();
        assert!(status.success(), "{name}: {log}");
        assert!(
            log.contains("parking the arms") && log.contains("motors: parked") && log.contains("torque off"),
            "{name}: {log}"
        );
        // At rest, torque off: parked first, not dropped where it was.
        let (ticks, torque) = servo_state(&mut sim, 6);
        let at = elbow.ticks_to_deg(ticks as u32);
        assert!(!torque, "{name}: torque off");
        assert!((at - 20.0).abs() <= 3.0, "{name}: the elbow stopped at {at} degrees, not at its rest pose (20)");
        for j in &nico_cfg.joints {
            assert!(!servo_state(&mut sim, j.servo_id).1, "{name}: {} still has torque", j.name);
        }
        sim.stop(Duration::from_secs(10));
    }
}

#[test]
fn a_hardware_error_stops_only_its_joint_with_its_meaning_in_the_log_and_on_robot_state() {
    use mimic_common::{fault, NicoJoint, RobotState};
    let dir = tempfile::tempdir().unwrap();
    let nico = NicoConfig::shipped_path();
    let (mut sim, link) = servo_sim(dir.path(), &[]);
    let domain = mimic_tests::unique_domain("hwerror");
    let mut m = motors(dir.path(), &domain, &link, &nico, &motors_config(dir.path(), 300));
    let cfg = mimic_common::config::PipelineConfig::load_with_overrides(Some(&dir.path().join("pipeline.toml")), None)
        .unwrap();
    let probe = mimic_transport::Transport::open(&cfg, "probe").unwrap();
    let states = probe.sample_subscriber::<RobotState>(&cfg.topics.robot_state, 64).unwrap();
    sim.send_line("fault 24=hw:0x20");
    m.wait_for_log("servo hardware error: l_wrist_z is no longer commanded", Duration::from_secs(10));
    assert!(m.log().contains("overload"), "{}", m.log());
    let wz = NicoJoint::from_name("l_wrist_z").unwrap().index();
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let faulted = loop {
        assert!(std::time::Instant::now() < deadline, "no state with the fault");
        if let Some(s) = states.receive_timeout(Duration::from_millis(200)).unwrap() {
            if s.servos[wz].hardware_error == 0x20 {
                break s;
            }
        }
    };
    assert_eq!(
        (faulted.servos[wz].fault_flags & fault::HARDWARE, faulted.servos[wz].torque_enabled),
        (fault::HARDWARE, 0)
    );
    assert!(faulted.servos.iter().enumerate().filter(|(i, _)| *i != wz).all(|(_, s)| s.torque_enabled == 1));
    // Three rechecks 300 ms apart later: the clear error, with what to do.
    m.wait_for_log("still reports overload after 3 checks", Duration::from_secs(10));
    assert!(m.log().contains("free the arm"), "{}", m.log());
    assert!(m.is_running(), "the stage goes on");
    sim.send_line("clear 24");
    m.wait_for_log("l_wrist_z is commanded again", Duration::from_secs(10));
    assert!(servo_state(&mut sim, 24).1, "torque back on");
    let status = m.stop(Duration::from_secs(30));
    assert!(status.success(), "{}", m.log());
    sim.stop(Duration::from_secs(10));
}

/// `mimic launch --robot PORT` drives the servos on that port (the emulated NICO in its own
/// process, as a real one would be), and when the finite source ends the launcher's stop parks
/// the arms before torque goes off.
#[test]
fn launch_with_robot_drives_the_servos_on_the_port_and_parks_them_at_the_end() {
    let dir = tempfile::tempdir().unwrap();
    let (mut sim, link) = servo_sim(dir.path(), &[]);
    let domain = mimic_tests::unique_domain("robot");
    let pipeline = mimic_tests::pipeline_config(dir.path(), &domain, |_| {});
    let motors_cfg = motors_config(dir.path(), 1000);
    let mut launch = Proc::spawn(
        "mimic",
        &[
            "launch",
            "--config",
            pipeline.to_str().unwrap(),
            "--source",
            "samples/gesture/mediapipe_reference_video.jsonl",
            "--rate-fps",
            "30",
            "--robot",
            link.to_str().unwrap(),
            "--motors-config",
            motors_cfg.to_str().unwrap(),
        ],
        &[],
    );
    let status = launch.wait(Duration::from_secs(120));
    let log = launch.log();
    assert!(status.success(), "{log}");
    assert!(log.contains("driving the real NICO") && log.contains("motors: parked"), "{log}");
    let nico = shipped();
    let l_pitch = nico.joints.iter().find(|j| j.name == "l_shoulder_y").unwrap();
    sim.send_line("state");
    sim.wait_for_log("ok state", Duration::from_secs(5));
    let state = sim.log();
    let line = state.lines().find(|l| l.starts_with(&format!("servo {}: ", l_pitch.servo_id))).unwrap();
    let writes: u64 = line.split(" writes").next().unwrap().rsplit(' ').next().unwrap().parse().unwrap();
    assert!(writes > 50, "the gesture's goals reached the servo: {line}");
    for j in &nico.joints {
        let (ticks, torque) = servo_state(&mut sim, j.servo_id);
        assert!(!torque, "{} still has torque", j.name);
        assert!((j.ticks_to_deg(ticks as u32) - j.rest_deg()).abs() <= 3.0, "{} not at rest: {ticks} ticks", j.name);
    }
    sim.stop(Duration::from_secs(10));
}

/// `mimic servo move` one joint slowly within its limits, `neutral` all, `park` all to rest and
/// torque off.
#[test]
fn servo_move_neutral_and_park_check_the_calibration_by_eye() {
    let dir = tempfile::tempdir().unwrap();
    let (mut sim, link) = servo_sim(dir.path(), &[]);
    let port = link.to_str().unwrap();
    let elbow = shipped().joints.iter().find(|j| j.name == "l_elbow_y").unwrap().clone();
    let started = std::time::Instant::now();
    let o = mimic(&["servo", "move", "l_elbow_y", "30", "--port", port, "--velocity-dps", "60"], &[]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(started.elapsed() >= Duration::from_millis(450), "30 degrees at 60 deg/s: {:?}", started.elapsed());
    let (ticks, torque) = servo_state(&mut sim, 6);
    assert!(torque && (elbow.ticks_to_deg(ticks as u32) - 30.0).abs() <= 2.0, "{ticks}");
    // Beyond its limits: the move stops at the limit (100).
    let o = mimic(&["servo", "move", "l_elbow_y", "170", "--port", port, "--velocity-dps", "200"], &[]);
    assert!(o.status.success() && text(&o).contains("goal   100.0"), "{}", text(&o));
    let o = mimic(&["servo", "neutral", "--port", port, "--velocity-dps", "200"], &[]);
    assert!(o.status.success(), "{}", text(&o));
    assert!((elbow.ticks_to_deg(servo_state(&mut sim, 6).0 as u32) - elbow.neutral_deg).abs() <= 2.0);
    let o = mimic(&["servo", "park", "--port", port], &[]);
    assert!(o.status.success() && text(&o).contains("torque off"), "{}", text(&o));
    for j in &shipped().joints {
        assert!(!servo_state(&mut sim, j.servo_id).1, "{} still has torque", j.name);
    }
    let o = mimic(&["servo", "move", "l_knee", "3", "--port", port], &[]);
    assert!(!o.status.success() && text(&o).contains("not one of NICO's arm joints"), "{}", text(&o));
    sim.stop(Duration::from_secs(10));
}

/// `mimic doctor`: one line per check; the servos on `--port` (a hardware error fails it); the
/// resources a process killed with -9 left in the domain, and `--clean` removing them.
#[test]
fn doctor_reports_each_check_the_servos_and_stale_resources() {
    let dir = tempfile::tempdir().unwrap();
    let domain = mimic_tests::unique_domain("doctor");
    let pipeline = mimic_tests::pipeline_config(dir.path(), &domain, |_| {});
    let config = pipeline.to_str().unwrap();
    let (mut sim, link) = servo_sim(dir.path(), &["--fault", "26=hw:0x04"]);
    let port = link.to_str().unwrap();
    let o = mimic(&["doctor", "--config", config, "--port", port], &[]);
    let report = text(&o);
    for check in ["config", "nico.toml", "models", "onnx", "cpu", "/dev/shm", "iceoryx2", "camera", "serial", "servos"]
    {
        assert!(
            report.lines().any(|l| (l.starts_with("ok   ") || l.starts_with("FAIL "))
                && l.get(5..).is_some_and(|r| r.starts_with(check))),
            "no {check} line: {report}"
        );
    }
    let servos = report.lines().find(|l| l.get(5..).is_some_and(|r| r.starts_with("servos"))).unwrap();
    assert!(
        servos.starts_with("FAIL") && servos.contains("12 of 12") && servos.contains("1 report a hardware error"),
        "{report}"
    );
    assert!(report.contains("l_wrist_x (id 26): hardware error overheating: let the servo cool down"), "{report}");
    assert!(!o.status.success(), "a check asked for failed: {report}");
    sim.stop(Duration::from_secs(10));

    // A stage killed with -9 leaves its node behind; doctor names it, --clean removes it.
    let mut reconstruct = Proc::spawn("mimic-reconstruct", &["--config", config], &[]);
    reconstruct.wait_for_log("reconstruct ready", Duration::from_secs(30));
    reconstruct.signal(libc::SIGKILL);
    reconstruct.wait(Duration::from_secs(10));
    let o = mimic(&["doctor", "--config", config], &[]);
    let line = |o: &Output| {
        text(o).lines().find(|l| l.get(5..).is_some_and(|r| r.starts_with("iceoryx2"))).unwrap().to_string()
    };
    assert!(
        line(&o).starts_with("FAIL") && line(&o).contains("1 dead processes") && line(&o).contains("--clean"),
        "{}",
        line(&o)
    );
    let o = mimic(&["doctor", "--config", config, "--clean"], &[]);
    assert!(line(&o).starts_with("ok") && line(&o).contains("removed what 1 of 1 dead processes left"), "{}", line(&o));
    let o = mimic(&["doctor", "--config", config], &[]);
    assert!(line(&o).starts_with("ok") && line(&o).contains("no stale resources"), "{}", line(&o));
}
