//! The command line as people meet it (issue 23), through the real binaries: every mistake gets
//! an answer that names the problem and what to do, a command that did none of its work exits
//! non-zero, a launch whose inputs are wrong starts no service, and the terminal is respected.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use mimic_tests::{bin_dir, pipeline_config, repo_root, unique_domain, write_session, Proc};

const LANDMARKS: &str = "samples/gesture/mediapipe_reference_video.jsonl";

/// One real pipeline at a time (as in pipeline.rs): two cores do not run two side by side.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// `mimic ARGS` run to its end in the repository, logs uncoloured (as a redirected log).
fn mimic(args: &[&str]) -> Output {
    mimic_in(&repo_root(), args, &[])
}

fn mimic_in(dir: &Path, args: &[&str], envs: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(bin_dir().join("mimic"));
    cmd.args(args).current_dir(dir).stdin(Stdio::null()).env_remove("NO_COLOR").env_remove("CLICOLOR_FORCE");
    for (k, v) in envs {
        cmd.env(k, v);
    }
    cmd.output().expect("running mimic")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// A folder of stand-ins for the service binaries: each one, when started, leaves a file named
/// after itself in `started/` and exits 1. `mimic launch --bin-dir` on it shows which services a
/// launch started.
struct FakeServices {
    dir: tempfile::TempDir,
}

impl FakeServices {
    fn new() -> Self {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("started")).unwrap();
        for stage in ["capture", "pose", "hands", "reconstruct", "motors", "recorder", "live"] {
            let path = dir.path().join(format!("mimic-{stage}"));
            let script = format!("#!/bin/sh\ntouch '{}/started/{stage}'\nexit 1\n", dir.path().display());
            std::fs::write(&path, script).unwrap();
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
        }
        Self { dir }
    }

    fn bin_dir(&self) -> &str {
        self.dir.path().to_str().unwrap()
    }

    fn started(&self) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(self.dir.path().join("started"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }
}

/// `mimic launch` with the fake services, in its own domain, `args` appended.
fn launch_with_fakes(fakes: &FakeServices, config: &Path, args: &[&str]) -> Output {
    let mut all = vec!["launch", "--config", config.to_str().unwrap(), "--bin-dir", fakes.bin_dir()];
    all.extend_from_slice(args);
    mimic(&all)
}

/// Point 1: a launch whose inputs are wrong fails before any service starts, saying what is
/// wrong and what to do.
#[test]
fn a_launch_with_bad_inputs_starts_nothing_and_says_what_to_do() {
    let dir = tempfile::tempdir().unwrap();
    let config = pipeline_config(dir.path(), &unique_domain("cli_inputs"), |_| {});
    let fakes = FakeServices::new();
    let broken = dir.path().join("broken");
    std::fs::create_dir(&broken).unwrap();
    std::fs::write(broken.join("a.jpg"), b"random bytes, no image").unwrap();
    let record_in_nowhere = dir.path().join("no/such/folder/run.mcap");
    // An address another program listens on.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let taken_addr = taken.local_addr().unwrap().to_string();

    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (vec!["--source", "/does/not/exist"], vec!["/does/not/exist", "no such file", "give camera:N"]),
        (vec!["--source", "camera:63"], vec!["camera:63"]),
        (vec!["--rate-fps=-5", "--source", LANDMARKS], vec!["-5", ">= 0"]),
        (vec!["--rate-fps", "-5", "--source", LANDMARKS], vec!["-5", ">= 0"]),
        (vec!["--only", "pose,wrists"], vec!["\"wrists\"", "capture, pose, hands, reconstruct, motors, recorder"]),
        (vec!["--source", broken.to_str().unwrap()], vec!["a.jpg", "not a JPEG or PNG image", "cannot be read"]),
        (
            vec!["--source", LANDMARKS, "--record", record_in_nowhere.to_str().unwrap()],
            vec!["no/such/folder", "does not exist"],
        ),
        (vec!["--source", LANDMARKS, "--robot", "/dev/no-such-tty"], vec!["/dev/no-such-tty", "no such serial port"]),
        (vec!["--source", LANDMARKS, "--live-addr", "localhost"], vec!["localhost", "HOST:PORT"]),
        (
            vec!["--source", LANDMARKS, "--live-addr", &taken_addr],
            vec![&taken_addr, "cannot listen there", "another port"],
        ),
    ];
    for (args, expected) in cases {
        let o = launch_with_fakes(&fakes, &config, &args);
        let out = text(&o);
        assert!(!o.status.success(), "{args:?} succeeded: {out}");
        for e in expected {
            assert!(out.contains(e), "{args:?}: the message does not name {e:?}: {out}");
        }
        assert_eq!(fakes.started(), Vec::<String>::new(), "{args:?} started services: {out}");
    }
    // A camera that is not there: either none at all, or the list of those there are.
    let o = launch_with_fakes(&fakes, &config, &["--source", "camera:63"]);
    let out = text(&o);
    assert!(
        out.contains("no camera found")
            || out.contains("the cameras on this machine")
            || out.contains("--features camera"),
        "{out}"
    );

    // The control: with inputs that are right, the launch does start the (fake) services.
    let o = launch_with_fakes(&fakes, &config, &["--source", LANDMARKS]);
    assert!(!o.status.success(), "the fake services fail: {}", text(&o));
    assert!(!fakes.started().is_empty(), "a valid launch started nothing: {}", text(&o));
}

fn write_images(dir: &Path) -> [PathBuf; 4] {
    let jpeg = std::fs::read(repo_root().join("samples/gesture/frame_000.jpg")).unwrap();
    let [good, cut, random, missing] = ["good.jpg", "cut.jpg", "random.jpg", "missing.jpg"].map(|n| dir.join(n));
    std::fs::write(&good, &jpeg).unwrap();
    std::fs::write(&cut, &jpeg[..jpeg.len() / 2]).unwrap();
    std::fs::write(&random, (0..5000u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 11) as u8).collect::<Vec<_>>())
        .unwrap();
    [good, cut, random, missing]
}

/// Point 2: one policy for unreadable inputs: skipped with a warning naming the file and the
/// reason, counted, a failure when nothing could be read, `--strict` stops at the first; a
/// truncated JPEG is unreadable, not a frame padded with grey.
#[test]
fn unreadable_inputs_are_skipped_named_and_counted_and_nothing_readable_fails() {
    let dir = tempfile::tempdir().unwrap();
    let [good, cut, random, missing] = write_images(dir.path());
    let out_file = dir.path().join("out.jsonl");
    let p = |p: &PathBuf| p.to_str().unwrap().to_string();
    let (good, cut, random, missing) = (p(&good), p(&cut), p(&random), p(&missing));
    let lm = |inputs: &[&str], extra: &[&str]| {
        let mut args = vec!["landmarks", "--no-pose", "--no-hands"];
        args.extend_from_slice(inputs);
        args.extend_from_slice(extra);
        mimic(&args)
    };

    let o = lm(&[&good, &cut, &random, &missing], &["--output", out_file.to_str().unwrap()]);
    let log = text(&o);
    assert!(o.status.success(), "one readable image is enough: {log}");
    for (file, reason) in [
        ("cut.jpg", "Premature end of JPEG file"),
        ("random.jpg", "not a JPEG or PNG image"),
        ("missing.jpg", "No such file"),
    ] {
        let line = log.lines().find(|l| l.contains("skipped") && l.contains(file)).unwrap_or_else(|| panic!("{log}"));
        assert!(line.contains(reason), "{file}: {line}");
    }
    assert!(log.contains("3 unreadable input(s) skipped, 1 read"), "{log}");
    let records = mimic_common::landmarks_jsonl::read_records(&out_file).unwrap();
    assert_eq!(records.len(), 4);
    assert_eq!(records.iter().filter(|r| r.error.is_some()).count(), 3, "the unreadable ones' records say so");
    assert!(records[0].error.is_none() && records[0].image_size == [1280, 720]);

    let o = lm(&[&cut, &random, &missing], &[]);
    assert!(!o.status.success(), "nothing read must fail: {}", text(&o));
    assert!(text(&o).contains("none of the 3 inputs could be read"), "{}", text(&o));

    let o = lm(&[&good, &cut, &good], &["--strict"]);
    let log = text(&o);
    assert!(!o.status.success(), "--strict must stop: {log}");
    assert!(log.contains("cut.jpg") && log.contains("--strict") && log.contains("Premature end"), "{log}");
}

/// Point 3: a command that did none of its work exits non-zero and says why.
#[test]
fn commands_that_did_none_of_their_work_fail_and_say_why() {
    let dir = tempfile::tempdir().unwrap();
    // A manifest whose image paths do not resolve beside it.
    let dev = std::fs::read_to_string(mimic_common::config::shared_dir().join("data/dev/manifest.jsonl")).unwrap();
    let manifest = dir.path().join("manifest.jsonl");
    std::fs::write(&manifest, dev.lines().take(2).collect::<Vec<_>>().join("\n")).unwrap();
    let out_dir = dir.path().join("eval");
    let o =
        mimic(&["eval", "--manifest", manifest.to_str().unwrap(), "--out-dir", out_dir.to_str().unwrap(), "--quiet"]);
    let log = text(&o);
    assert!(!o.status.success(), "an evaluation of nothing succeeded: {log}");
    assert!(log.contains("no person was observed") && log.contains("cannot read image"), "{log}");
    assert!(log.contains("relative to its folder"), "{log}");
    assert!(!log.contains("detected 0%"), "{log}");

    // A replay that nothing listens to.
    let session = dir.path().join("s.mcap");
    write_session(&session, 3);
    let config = pipeline_config(dir.path(), &unique_domain("cli_replay"), |_| {});
    let o = mimic(&["replay", session.to_str().unwrap(), "--config", config.to_str().unwrap(), "--topics", "pose"]);
    let log = text(&o);
    assert!(!o.status.success(), "a replay nobody received succeeded: {log}");
    assert!(
        log.contains("nothing in domain") && log.contains("subscribes to pose") && log.contains("--domain"),
        "{log}"
    );

    // A recording of a domain where no pipeline runs.
    let empty = dir.path().join("empty.mcap");
    let mut record =
        Proc::spawn("mimic", &["record", "--config", config.to_str().unwrap(), "-o", empty.to_str().unwrap()], &[]);
    record.wait_for_log("recording", Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(500));
    let status = record.stop(Duration::from_secs(30));
    let log = record.log();
    assert!(!status.success(), "a recording of nothing succeeded: {log}");
    assert!(log.contains("holds nothing") && log.contains("mimic launch") && log.contains("--domain"), "{log}");
    assert!(empty.is_file(), "the (empty) file is still finalised: {log}");

    // Angles from a landmark file without a record.
    let no_records = dir.path().join("none.jsonl");
    std::fs::write(&no_records, "").unwrap();
    let o = mimic(&["angles", "--landmarks", no_records.to_str().unwrap()]);
    let log = text(&o);
    assert!(!o.status.success(), "angles of no record succeeded: {log}");
    assert!(log.contains("holds no landmark record") && log.contains("mimic landmarks"), "{log}");
}

/// Point 4 and 6: a second launch in a domain with a pipeline in it is refused before it starts
/// anything; a launch's summary is for people (no Debug formatting), the recording named once
/// at its end; `mimic render` reads that recording.
#[test]
fn a_second_pipeline_in_a_domain_is_refused_and_a_run_reads_well_and_renders_from_its_recording() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let config = pipeline_config(dir.path(), &unique_domain("cli_domain"), |_| {});
    let cfg = config.to_str().unwrap();
    let fakes = FakeServices::new();
    let mut first = Proc::spawn("mimic-reconstruct", &["--config", cfg], &[]);
    first.wait_for_log("reconstruct ready", Duration::from_secs(30));
    let o = launch_with_fakes(&fakes, &config, &["--source", LANDMARKS]);
    let log = text(&o);
    assert!(!o.status.success(), "{log}");
    assert!(log.contains("already running in domain") && log.contains("reconstruct (pid"), "{log}");
    assert!(log.contains("stop it first") && log.contains("--domain"), "{log}");
    assert_eq!(fakes.started(), Vec::<String>::new(), "{log}");
    assert!(first.is_running(), "the first pipeline must not be disturbed: {}", first.log());
    assert!(first.stop(Duration::from_secs(10)).success());

    // A whole run (the landmark source: no perception) in the now free domain.
    let recording = dir.path().join("run.mcap");
    let o = mimic(&[
        "launch",
        "--config",
        cfg,
        "--source",
        LANDMARKS,
        "--rate-fps",
        "0",
        "--record",
        recording.to_str().unwrap(),
    ]);
    let log = text(&o);
    assert!(o.status.success(), "{log}");
    assert!(!log.contains("Some(") && !log.contains("{\""), "Debug formatting reached the user: {log}");
    let summary = log.lines().find(|l| l.starts_with("stopped: ")).unwrap_or_else(|| panic!("{log}"));
    assert!(
        summary.contains("exited cleanly") && summary.ends_with(&format!("recording: {}", recording.display())),
        "{summary}"
    );
    assert!(log.matches("run.mcap").count() <= 2, "the recording is named where it starts and in the summary: {log}");

    // `mimic render --landmarks run.mcap`: the recorded pose of a frame, panels titled.
    let png = dir.path().join("fig.png");
    let o =
        mimic(&["render", "--landmarks", recording.to_str().unwrap(), "--frame", "20", "-o", png.to_str().unwrap()]);
    let out = text(&o);
    assert!(o.status.success(), "{out}");
    for joint in ["shoulder_pitch", "shoulder_roll", "elbow_bend", "forearm_rotation", "wrist_bend"] {
        assert!(out.lines().any(|l| l.starts_with(joint)), "no {joint} row: {out}");
    }
    let untitled = dir.path().join("untitled.png");
    let o = mimic(&[
        "render",
        "--landmarks",
        recording.to_str().unwrap(),
        "--frame",
        "20",
        "-o",
        untitled.to_str().unwrap(),
        "--font",
        "/nonexistent.ttf",
    ]);
    assert!(o.status.success() && text(&o).contains("without titles"), "{}", text(&o));
    let dark_in_title_strip = |path: &Path| {
        let img = image::open(path).unwrap().to_rgb8();
        (0..img.width())
            .flat_map(|x| (0..28).map(move |y| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0[0] < 60)
            .count()
    };
    assert!(dark_in_title_strip(&png) > dark_in_title_strip(&untitled) + 200, "the panels carry no titles");
    let o =
        mimic(&["render", "--landmarks", recording.to_str().unwrap(), "--frame", "999", "-o", png.to_str().unwrap()]);
    assert!(
        !o.status.success() && text(&o).contains("no pose of frame 999") && text(&o).contains("frames 0 to 48"),
        "{}",
        text(&o)
    );
}

/// Point 5: the renamed options' old spellings still work, and the help gives every default.
#[test]
fn old_spellings_still_work_and_the_help_gives_the_defaults() {
    let dir = tempfile::tempdir().unwrap();
    let [good, ..] = write_images(dir.path());
    let out_file = dir.path().join("old.jsonl");
    let o =
        mimic(&["landmarks", "--no-pose", "--no-hands", good.to_str().unwrap(), "--out", out_file.to_str().unwrap()]);
    assert!(o.status.success() && out_file.is_file(), "{}", text(&o));
    let o = mimic(&["angles", "--landmarks", LANDMARKS, "--config", "config/reconstruct.toml", "--format", "table"]);
    assert!(o.status.success(), "{}", text(&o));

    let help = |cmd: &[&str]| {
        let mut args = cmd.to_vec();
        args.push("--help");
        let o = mimic(&args);
        assert!(o.status.success());
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let h = help(&["servo-sim"]);
    assert!(h.contains("--nico-config") && h.contains("[default: bus.port of the NICO config"), "{h}");
    let h = help(&["launch"]);
    assert!(
        h.contains("comma-separated list") && h.contains("[default: capture.rate_fps of the pipeline config]"),
        "{h}"
    );
    let h = help(&["landmarks"]);
    assert!(h.contains("-o, --output") && h.contains("[default: stdout]") && h.contains("--strict"), "{h}");
    assert!(!h.contains("--out "), "the old spelling is hidden: {h}");
}

/// Point 6: logs carry colour codes only on a terminal (a redirected log is plain, NO_COLOR
/// wins over everything); a data command whose reader goes away ends quietly; MIMIC_CONFIG_DIR
/// moves the config files and nothing else.
#[test]
fn colour_only_on_terminals_quiet_broken_pipes_and_a_config_folder_of_ones_own() {
    let dir = tempfile::tempdir().unwrap();
    let [_, cut, ..] = write_images(dir.path());
    let warn = ["landmarks", "--no-pose", "--no-hands", cut.to_str().unwrap()];
    let o = mimic(&warn);
    let plain = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(plain.contains("skipped") && !plain.contains('\u{1b}'), "a redirected log has colour codes: {plain:?}");
    let forced = mimic_in(&repo_root(), &warn, &[("CLICOLOR_FORCE", "1")]);
    assert!(String::from_utf8_lossy(&forced.stderr).contains('\u{1b}'), "CLICOLOR_FORCE gives no colour");
    let no_color = mimic_in(&repo_root(), &warn, &[("CLICOLOR_FORCE", "1"), ("NO_COLOR", "1")]);
    assert!(!String::from_utf8_lossy(&no_color.stderr).contains('\u{1b}'), "NO_COLOR is not respected");

    // `mimic angles | head -1` on a file too large for the pipe's buffer.
    let one = std::fs::read_to_string(repo_root().join(LANDMARKS)).unwrap();
    let many = dir.path().join("many.jsonl");
    std::fs::write(&many, one.repeat(40)).unwrap();
    let mut child = Command::new(bin_dir().join("mimic"))
        .args(["angles", "--landmarks", many.to_str().unwrap()])
        .current_dir(repo_root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut first).unwrap();
    assert!(first.starts_with("{\"frame\":0"), "{first}");
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    use std::os::unix::process::ExitStatusExt;
    assert!(o.status.success() || o.status.signal() == Some(libc::SIGPIPE), "{:?}: {stderr}", o.status);
    assert!(!stderr.contains("Broken pipe") && !stderr.contains("error"), "{stderr}");

    // A config folder elsewhere: its files are read, the models still found where the set-up put them.
    let own = dir.path().join("my-config");
    std::fs::create_dir(&own).unwrap();
    for entry in std::fs::read_dir(repo_root().join("config")).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), own.join(entry.file_name())).unwrap();
    }
    let elsewhere = tempfile::tempdir().unwrap();
    let env = [("MIMIC_CONFIG_DIR", own.to_str().unwrap())];
    let o = mimic_in(elsewhere.path(), &["models", "info", "pose_detection"], &env);
    assert!(o.status.success(), "the models were not found: {}", text(&o));
    std::fs::write(own.join("hands.toml"), "no_such_field = 1\n").unwrap();
    let o = mimic_in(elsewhere.path(), &["models", "info"], &env);
    assert!(!o.status.success() && text(&o).contains("my-config/hands.toml"), "{}", text(&o));
}
