//! Two pipelines on one machine, in two iceoryx2 domains, bridged over tcp/127.0.0.1 by the real
//! `mimic-bridge` processes: goals cross in order and intact, robot state comes back, a killed
//! peer's goals stop (the robot's watchdog acts) and flow again after its restart, a peer of
//! another layout version or without credentials is refused, and a goals-importing bridge on
//! a non-loopback endpoint without authentication does not start.
//!
//! Every endpoint here is loopback (127.0.0.1) with multicast scouting off; the non-loopback
//! endpoint of the refusal test is only ever read from its config file. Every wait is bounded.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mimic_bridge::header::{Header, SampleType, SenderIdentity, LAYOUT_VERSION};
use mimic_common::config::PipelineConfig;
use mimic_common::{robot_mode, MotorGoals};
use mimic_recorder::reader::Recording;
use mimic_recorder::{sample_bytes, AnySample, TopicKind};
use mimic_tests::{pipeline_config, repo_root, unique_domain, Proc};
use mimic_transport::Transport;
use zenoh::Wait;

const LANDMARKS: &str = "samples/gesture/mediapipe_reference_video.jsonl";

/// One bridged pair at a time: two pipelines on two cores are load enough.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A TCP port on 127.0.0.1 that was free a moment ago.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// One side: its folder, pipeline config (a domain of its own) and bridge config (a shipped
/// example on `port`, with a key prefix of this test's own: tests run in parallel).
struct Side {
    dir: PathBuf,
    pipeline: PathBuf,
    bridge: PathBuf,
    cfg: PipelineConfig,
}

fn side(test: &str, root: &Path, name: &str, example: &str, port: u16, edit: impl FnOnce(String) -> String) -> Side {
    let dir = root.join(name);
    std::fs::create_dir_all(&dir).unwrap();
    let pipeline = pipeline_config(&dir, &unique_domain(&format!("{test}{name}")), |_| {});
    let text = std::fs::read_to_string(repo_root().join("config").join(example)).unwrap();
    let text = text
        .replace("tcp/127.0.0.1:7447", &format!("tcp/127.0.0.1:{port}"))
        .replace("key_prefix = \"mimic\"", &format!("key_prefix = \"{}\"", prefix(test)));
    let bridge = dir.join("bridge.toml");
    std::fs::write(&bridge, edit(text)).unwrap();
    let cfg = PipelineConfig::load_with_overrides(Some(&pipeline), None).unwrap();
    Side { dir, pipeline, bridge, cfg }
}

/// The Zenoh key prefix of one test.
fn prefix(test: &str) -> String {
    format!("t{}{test}", std::process::id())
}

fn arg(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The robot side as the README runs it: motors (simulated servos) and recorder, with the bridge.
fn launch_robot(robot: &Side, record: &Path) -> Proc {
    let mut p = Proc::spawn(
        "mimic",
        &[
            "launch",
            "--config",
            arg(&robot.pipeline),
            "--only",
            "motors,recorder",
            "--bridge",
            arg(&robot.bridge),
            "--record",
            arg(record),
        ],
        &[],
    );
    p.wait_for_log("bridge ready", Duration::from_secs(60));
    p
}

/// Ctrl-C, as a person stops the robot side; it must finish its recording and exit 0.
fn stop(mut p: Proc) -> String {
    p.signal(libc::SIGINT);
    let status = p.wait(Duration::from_secs(120));
    assert!(status.success(), "{} failed on Ctrl-C: {}", p.name, p.log());
    p.log()
}

fn goals_of(rec: &Recording) -> Vec<MotorGoals> {
    rec.of_kind(TopicKind::Goals)
        .filter_map(|s| match s.sample {
            AnySample::Goals(g) => Some(g),
            _ => None,
        })
        .collect()
}

fn receipts_of(rec: &Recording, t: SampleType) -> Vec<mimic_common::BridgeReceipt> {
    rec.of_kind(TopicKind::Bridge)
        .filter_map(|s| match s.sample {
            AnySample::Bridge(r) if r.sample_type == t as u16 => Some(r),
            _ => None,
        })
        .collect()
}

#[test]
fn goals_cross_in_order_and_intact_and_robot_state_comes_back() {
    let _one = serial();
    let tmp = tempfile::tempdir().unwrap();
    let port = free_port();
    // Frames cross too (optional, as JPEG): the source's own JPEGs, at most frames.max_fps.
    let robot = side("cross", tmp.path(), "robot", "bridge-robot.toml", port, |t| {
        t.replace("import = [\"goals\"]", "import = [\"goals\", \"frames\"]")
    });
    let perception = side("cross", tmp.path(), "perception", "bridge-perception.toml", port, |t| {
        t.replace("export = [\"angles\", \"goals\"]", "export = [\"angles\", \"goals\", \"frames\"]")
    });
    let robot_mcap = robot.dir.join("robot.mcap");
    let perception_mcap = perception.dir.join("perception.mcap");

    let robot_launch = launch_robot(&robot, &robot_mcap);
    // The perception side on the bundled gesture, recorded too so that both sides can be compared.
    let mut perception_launch = Proc::spawn(
        "mimic",
        &[
            "launch",
            "--config",
            arg(&perception.pipeline),
            "--only",
            "capture,pose,hands,reconstruct,recorder",
            "--bridge",
            arg(&perception.bridge),
            "--source",
            "samples/gesture",
            "--rate-fps",
            "30",
            "--record",
            arg(&perception_mcap),
        ],
        &[],
    );
    let status = perception_launch.wait(Duration::from_secs(240));
    assert!(status.success(), "perception side failed: {}", perception_launch.log());
    // The robot side has had the last goals for a while by now (the perception bridge flushed
    // them before it closed); robot state for them was sent back before it stopped.
    let robot_log = stop(robot_launch);

    let sent = goals_of(&Recording::open(&perception_mcap).unwrap());
    let robot_rec = Recording::open(&robot_mcap).unwrap();
    let received = goals_of(&robot_rec);
    assert!(sent.len() >= 10, "the perception side published only {} goals", sent.len());
    // Every goal, in order, the same bytes past the stamps; on one host the capture stamp too.
    let ids = |g: &[MotorGoals]| g.iter().map(|g| g.meta.frame_id).collect::<Vec<_>>();
    assert_eq!(ids(&received), ids(&sent), "robot log:\n{robot_log}");
    for (r, s) in received.iter().zip(&sent) {
        assert_eq!(sample_bytes(r)[32..], sample_bytes(s)[32..], "goal of frame {} differs", s.meta.frame_id);
        assert_eq!(r.meta.capture_ns, s.meta.capture_ns, "frame {}", s.meta.frame_id);
        assert!(r.meta.received_ns >= s.meta.published_ns, "received before it was sent: {:?} {:?}", r.meta, s.meta);
    }
    // The robot side's recording has a receipt per goal: the sender's stamps and this side's
    // receive time, from one sender, numbered without gaps.
    let receipts = receipts_of(&robot_rec, SampleType::Goals);
    assert_eq!(receipts.len(), received.len());
    for (r, g) in receipts.iter().zip(&received) {
        assert_eq!((r.meta.frame_id, r.meta.received_ns, r.same_host), (g.meta.frame_id, g.meta.received_ns, 1));
        assert_eq!(r.clock_offset_ns, 0);
    }
    assert_eq!(receipts.iter().map(|r| r.sender_id).collect::<BTreeSet<_>>().len(), 1);
    assert!(receipts.windows(2).all(|w| w[1].sequence == w[0].sequence + 1));
    // The imported goals drove the (simulated) servos.
    let tracking = robot_rec
        .of_kind(TopicKind::RobotState)
        .filter(|s| matches!(s.sample, AnySample::RobotState(st) if st.mode == robot_mode::TRACKING))
        .count();
    assert!(tracking > 0, "the robot never tracked the imported goals");

    // Robot state came back to the perception side, for frames whose goals it sent.
    let perception_rec = Recording::open(&perception_mcap).unwrap();
    let states: Vec<u64> = perception_rec.of_kind(TopicKind::RobotState).map(|s| s.sample.meta().frame_id).collect();
    assert!(!states.is_empty(), "no robot state came back");
    let sent_ids: BTreeSet<u64> = ids(&sent).into_iter().collect();
    assert!(states.iter().any(|id| sent_ids.contains(id)), "robot state for none of the sent frames: {states:?}");
    assert_eq!(receipts_of(&perception_rec, SampleType::RobotState).len(), states.len());

    // Frames arrived as the very JPEG files capture read (nothing re-encoded on the way).
    assert!(!robot_rec.images.is_empty(), "no frame crossed");
    let jpegs: Vec<Vec<u8>> = (0..49)
        .map(|i| std::fs::read(repo_root().join(format!("samples/gesture/frame_{i:03}.jpg"))).unwrap())
        .collect();
    for header in robot_rec.frames() {
        let id = header.frame_id as usize;
        match robot_rec.image_of(header.capture_ns).expect("each crossed frame's image is recorded") {
            mimic_recorder::reader::RecordedImage::Jpeg(bytes) => {
                assert!(jpegs.get(id) == Some(bytes), "frame {id}: the JPEG changed on the way")
            }
            other => panic!("frame {id} recorded as {other:?}"),
        }
    }
    assert_eq!(receipts_of(&robot_rec, SampleType::Frame).len(), robot_rec.frames().len());

    // `mimic profile` shows the hop as its own row.
    let profile = Proc::spawn("mimic", &["profile", arg(&robot_mcap)], &[]);
    let mut profile = profile;
    assert!(profile.wait(Duration::from_secs(60)).success(), "{}", profile.log());
    let table = profile.log();
    assert!(table.contains("network hop (goals)") && table.contains("one host (exact)"), "{table}");
}

#[test]
fn a_killed_peer_trips_the_watchdog_and_its_restart_resumes_the_goals() {
    let _one = serial();
    let tmp = tempfile::tempdir().unwrap();
    let port = free_port();
    let robot = side("kill", tmp.path(), "robot", "bridge-robot.toml", port, |t| t);
    let perception = side("kill", tmp.path(), "perception", "bridge-perception.toml", port, |t| t);
    let robot_mcap = robot.dir.join("robot.mcap");
    let watchdog_ms = shipped_watchdog_ms();

    let robot_launch = launch_robot(&robot, &robot_mcap);
    // A perception side that runs until stopped (landmark file looped, no models: cheap).
    let mut source = Proc::spawn(
        "mimic",
        &[
            "launch",
            "--config",
            arg(&perception.pipeline),
            "--only",
            "capture,reconstruct",
            "--source",
            LANDMARKS,
            "--rate-fps",
            "30",
            "--loop-count",
            "0",
        ],
        &[],
    );
    let bridge_args = ["--config", arg(&perception.pipeline), "--bridge-config", arg(&perception.bridge)];
    let mut bridge = Proc::spawn("mimic-bridge", &bridge_args, &[]);
    bridge.wait_for_log("bridge ready", Duration::from_secs(60));
    let probe = Transport::open(&robot.cfg, "probe").unwrap();
    let goals = probe.sample_subscriber::<MotorGoals>(&robot.cfg.topics.goals, 64).unwrap();
    let wait_goals = |n: usize, what: &str| {
        let mut got = 0;
        let deadline = Instant::now() + Duration::from_secs(30);
        while got < n && Instant::now() < deadline {
            if goals.receive_timeout(Duration::from_millis(200)).unwrap().is_some() {
                got += 1;
            }
        }
        assert_eq!(got, n, "{what}");
    };
    wait_goals(20, "goals before the kill");

    bridge.signal(libc::SIGKILL);
    bridge.wait(Duration::from_secs(10));
    let killed_at = Instant::now();
    // Longer than the watchdog and the takeover of a new sender.
    std::thread::sleep(Duration::from_millis(watchdog_ms + 1500));
    while goals.receive().unwrap().is_some() {}
    assert!(goals.receive_timeout(Duration::from_millis(300)).unwrap().is_none(), "goals without a bridge");

    let mut bridge = Proc::spawn("mimic-bridge", &bridge_args, &[]);
    bridge.wait_for_log("bridge ready", Duration::from_secs(60));
    wait_goals(20, "goals after the restart");
    let restarted_after = killed_at.elapsed();
    bridge.stop(Duration::from_secs(30));
    source.stop(Duration::from_secs(60));
    let robot_log = stop(robot_launch);

    // The robot side's own record of it (one recording: it never restarted).
    let rec = Recording::open(&robot_mcap).unwrap();
    let senders: Vec<u64> = receipts_of(&rec, SampleType::Goals).iter().map(|r| r.sender_id).collect();
    let distinct: BTreeSet<u64> = senders.iter().copied().collect();
    assert_eq!(distinct.len(), 2, "goals from the first and the restarted bridge; log:\n{robot_log}");
    let first_sender = senders[0];
    let last_goal_ns = rec
        .of_kind(TopicKind::Bridge)
        .filter_map(|s| match s.sample {
            AnySample::Bridge(r) if r.sender_id == first_sender => Some(r.meta.published_ns),
            _ => None,
        })
        .max()
        .unwrap();
    let states: Vec<(u64, u8)> = rec
        .of_kind(TopicKind::RobotState)
        .filter_map(|s| match s.sample {
            AnySample::RobotState(st) => Some((st.meta.published_ns, st.mode)),
            _ => None,
        })
        .collect();
    let held_at = states
        .iter()
        .find(|(t, mode)| *t > last_goal_ns && *mode == robot_mode::WATCHDOG_HOLD)
        .map(|(t, _)| *t)
        .unwrap_or_else(|| panic!("the watchdog never acted after the kill; log:\n{robot_log}"));
    let reaction_ms = (held_at - last_goal_ns) as f64 / 1e6;
    // The watchdog fires at its timeout, in the first control cycle after it (10 ms at 100 Hz);
    // the margin is for scheduling on a loaded machine, not a speed figure.
    assert!(reaction_ms >= watchdog_ms as f64 - 1.0, "fired early: {reaction_ms} ms");
    assert!(reaction_ms <= watchdog_ms as f64 + 300.0, "fired {reaction_ms} ms after the last goal");
    // Tracking again after the restart, without restarting the robot side.
    let tracking_again = states.iter().any(|(t, mode)| *t > held_at && *mode == robot_mode::TRACKING);
    assert!(tracking_again, "no tracking after the restart ({restarted_after:?} after the kill)");
}

/// The shipped watchdog timeout (config/motors.toml), which the robot side's motors stage runs.
fn shipped_watchdog_ms() -> u64 {
    let text = std::fs::read_to_string(repo_root().join("config/motors.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    table["watchdog_ms"].as_integer().unwrap() as u64
}

/// A Zenoh peer of this test, on loopback, multicast scouting and gossip off.
fn test_peer(port: u16, auth: Option<(&str, &str)>) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", "[]".to_string()),
        ("connect/endpoints", format!("[\"tcp/127.0.0.1:{port}\"]")),
        ("scouting/multicast/enabled", "false".to_string()),
        ("scouting/gossip/enabled", "false".to_string()),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    if let Some((user, password)) = auth {
        c.insert_json5("transport/auth/usrpwd/user", &format!("\"{user}\"")).unwrap();
        c.insert_json5("transport/auth/usrpwd/password", &format!("\"{password}\"")).unwrap();
    }
    zenoh::open(c).wait().unwrap()
}

/// A goals message as a bridge of `layout_version` would send it.
fn goals_message(frame_id: u64, sequence: u64, layout_version: u16, sender: &SenderIdentity) -> Vec<u8> {
    let goals = MotorGoals {
        meta: mimic_common::SampleMeta { frame_id, capture_ns: 1, received_ns: 2, published_ns: 3, media_ns: 1 },
        ..MotorGoals::default()
    };
    let size = std::mem::size_of::<MotorGoals>();
    let mut header = Header::new(SampleType::Goals, size, sequence, sender);
    header.layout_version = layout_version;
    let mut m = header.encode().to_vec();
    mimic_bridge::wire::append_bytes(&goals, &mut m);
    m
}

/// Puts `message` on `key` until the bridge's subscriber is matched (bounded), then once more.
fn put_when_matched(session: &zenoh::Session, key: &str, messages: &[Vec<u8>]) -> bool {
    let publisher = session.declare_publisher(key.to_string()).wait().unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while !publisher.matching_status().wait().unwrap().matching() {
        if Instant::now() > deadline {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    for m in messages {
        publisher.put(m.clone()).wait().unwrap();
    }
    true
}

#[test]
fn a_peer_of_another_layout_version_is_refused_naming_both_versions() {
    let tmp = tempfile::tempdir().unwrap();
    let port = free_port();
    let robot = side("layout", tmp.path(), "robot", "bridge-robot.toml", port, |t| t);
    let probe = Transport::open(&robot.cfg, "probe").unwrap();
    let goals = probe.sample_subscriber::<MotorGoals>(&robot.cfg.topics.goals, 16).unwrap();
    let mut bridge =
        Proc::spawn("mimic-bridge", &["--config", arg(&robot.pipeline), "--bridge-config", arg(&robot.bridge)], &[]);
    bridge.wait_for_log("bridge ready", Duration::from_secs(60));

    let prefix = prefix("layout");
    let peer = test_peer(port, None);
    let newer = LAYOUT_VERSION + 1;
    let sender = SenderIdentity { id: 0xfeed, boot_id: [0; 16] };
    // Announced as a bridge of another version ...
    let _token =
        peer.liveliness().declare_token(format!("{prefix}/bridges/layout{newer}/{:016x}", sender.id)).wait().unwrap();
    // ... and sending such goals: refused. Then one of this version from another sender (after the
    // first one's takeover time) arrives: the path works, the refused one never came through.
    assert!(put_when_matched(&peer, &format!("{prefix}/goals"), &[goals_message(666, 0, newer, &sender)]));
    bridge.wait_for_log(&format!("layout version {newer}"), Duration::from_secs(20));
    let log = bridge.log();
    let refusal = log
        .lines()
        .find(|l| l.contains("refused") && l.contains(&format!("layout version {newer}")))
        .unwrap_or_else(|| panic!("{log}"));
    assert!(refusal.contains(&format!("layout version {LAYOUT_VERSION}")), "{refusal}");
    assert!(log.contains(&format!("its samples have layout version {newer}")), "liveliness announcement: {log}");
    let same = SenderIdentity { id: 0xbeef, boot_id: [0; 16] };
    assert!(put_when_matched(&peer, &format!("{prefix}/goals"), &[goals_message(777, 0, LAYOUT_VERSION, &same)]));
    let got = goals.receive_timeout(Duration::from_secs(20)).unwrap().expect("the good goal");
    assert_eq!(got.meta.frame_id, 777);
    assert!(goals.receive_timeout(Duration::from_millis(300)).unwrap().is_none());
    drop(peer);
    assert!(bridge.stop(Duration::from_secs(30)).success(), "{}", bridge.log());
}

#[test]
fn only_peers_in_the_dictionary_may_send_goals() {
    let tmp = tempfile::tempdir().unwrap();
    let port = free_port();
    let users = tmp.path().join("users.txt");
    std::fs::write(&users, "perception:right-password\n").unwrap();
    let robot = side("auth", tmp.path(), "robot", "bridge-robot.toml", port, |t| {
        t.replace("dictionary_file = \"\"", &format!("dictionary_file = {:?}", users.to_str().unwrap()))
    });
    let probe = Transport::open(&robot.cfg, "probe").unwrap();
    let goals = probe.sample_subscriber::<MotorGoals>(&robot.cfg.topics.goals, 16).unwrap();
    let mut bridge =
        Proc::spawn("mimic-bridge", &["--config", arg(&robot.pipeline), "--bridge-config", arg(&robot.bridge)], &[]);
    bridge.wait_for_log("bridge ready", Duration::from_secs(60));
    let key = format!("{}/goals", prefix("auth"));
    let sender = SenderIdentity::this_process();

    for (auth, what) in [(None, "no credentials"), (Some(("perception", "wrong-password")), "a wrong password")] {
        let peer = test_peer(port, auth);
        // The session never reaches the bridge: nobody ever subscribes for this peer.
        let publisher = peer.declare_publisher(key.clone()).wait().unwrap();
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            assert!(!publisher.matching_status().wait().unwrap().matching(), "{what}: the bridge accepted the session");
            publisher.put(goals_message(1, 0, LAYOUT_VERSION, &sender)).wait().unwrap();
            std::thread::sleep(Duration::from_millis(100));
        }
        assert!(goals.receive().unwrap().is_none(), "{what}: a goal arrived");
    }
    let peer = test_peer(port, Some(("perception", "right-password")));
    assert!(
        put_when_matched(&peer, &key, &[goals_message(5, 0, LAYOUT_VERSION, &sender)]),
        "the right user was refused"
    );
    let got = goals.receive_timeout(Duration::from_secs(20)).unwrap().expect("the authenticated goal");
    assert_eq!(got.meta.frame_id, 5);
    drop(peer);
    assert!(bridge.stop(Duration::from_secs(30)).success(), "{}", bridge.log());
}

#[test]
fn a_goals_importing_bridge_off_loopback_without_authentication_does_not_start() {
    let tmp = tempfile::tempdir().unwrap();
    let port = free_port();
    // Only the config ever names the non-loopback address: the check refuses it before any socket.
    let robot = side("open", tmp.path(), "robot", "bridge-robot.toml", port, |t| {
        t.replace(&format!("listen = [\"tcp/127.0.0.1:{port}\"]"), &format!("listen = [\"tcp/0.0.0.0:{port}\"]"))
    });
    let text = std::fs::read_to_string(&robot.bridge).unwrap();
    assert!(text.contains("tcp/0.0.0.0"), "the edit did not apply");
    let mut bridge =
        Proc::spawn("mimic-bridge", &["--config", arg(&robot.pipeline), "--bridge-config", arg(&robot.bridge)], &[]);
    let status = bridge.wait(Duration::from_secs(30));
    let log = bridge.log();
    assert!(!status.success(), "{log}");
    assert!(log.contains("zenoh.listen") && log.contains("allow_unauthenticated"), "{log}");
    assert!(log.contains(&robot.bridge.display().to_string()), "the error names the file: {log}");
    assert!(!log.contains("Zenoh session open"), "a session was opened: {log}");
    // The launcher checks the bridge config before it starts any stage.
    let mut launch = Proc::spawn(
        "mimic",
        &["launch", "--config", arg(&robot.pipeline), "--only", "motors", "--bridge", arg(&robot.bridge)],
        &[],
    );
    let status = launch.wait(Duration::from_secs(60));
    let log = launch.log();
    assert!(!status.success() && log.contains("allow_unauthenticated"), "{log}");
    assert!(!log.contains("motors ready"), "a stage was started: {log}");
}
