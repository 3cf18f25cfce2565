//! The pipeline as real processes in isolated iceoryx2 domains: launch -> recording -> replay,
//! kill -9 and restart, and bad inputs.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::time::Duration;

use mimic_common::config::PipelineConfig;
use mimic_recorder::reader::Recording;
use mimic_recorder::{sample_bytes, AnySample, TopicKind};
use mimic_tests::{pipeline_config, repo_root, unique_domain, write_session, Proc};
use mimic_transport::{Stage, StageEventKind, Transport};

const LANDMARKS: &str = "samples/gesture/mediapipe_reference_video.jsonl";

/// One pipeline at a time: on a 2-core machine parallel pipelines would starve each other
/// and turn "no drops at this rate" into a race.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}
const FRAMES_IN_SAMPLE: u64 = 49;
/// Bytes of the SampleMeta every sample but the frame header starts with.
const META_LEN: usize = std::mem::size_of::<mimic_common::SampleMeta>();

/// `mimic launch` of the whole pipeline on a finite `source` at 30 fps, recording to `record`
/// (`extra` flags appended), run until it stops by itself; it must succeed.
fn launch_to_end(config: &Path, source: &Path, record: &Path, extra: &[&str]) -> Proc {
    let mut args = vec![
        "launch",
        "--config",
        config.to_str().unwrap(),
        "--source",
        source.to_str().unwrap(),
        "--record",
        record.to_str().unwrap(),
        "--rate-fps",
        "30",
    ];
    args.extend_from_slice(extra);
    let mut launch = Proc::spawn("mimic", &args, &[]);
    let status = launch.wait(Duration::from_secs(120));
    assert!(status.success(), "launch failed: {}", launch.log());
    launch
}

fn ids(rec: &Recording, kind: TopicKind) -> Vec<u64> {
    rec.of_kind(kind).map(|s| s.sample.meta().frame_id).collect()
}

#[test]
fn launch_records_every_channel_and_replay_through_reconstruct_is_bit_identical() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let domain = unique_domain("e2e");
    let config = pipeline_config(dir.path(), &domain, |_| {});
    let first = dir.path().join("first.mcap");
    // Every frame: on a loaded machine the recorder's writer would otherwise drop images.
    launch_to_end(&config, Path::new(LANDMARKS), &first, &["--raw-images", "--every-frame"]);

    // The mcap crate reads the file and its summary.
    let bytes = std::fs::read(&first).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("finalised file has a summary");
    let topics: BTreeSet<String> = summary.channels.values().map(|c| c.topic.clone()).collect();
    let messages = mcap::MessageStream::new(&bytes).unwrap().collect::<Result<Vec<_>, _>>().unwrap().len();
    assert_eq!(summary.stats.as_ref().unwrap().message_count as usize, messages);

    let rec = Recording::open(&first).unwrap();
    for topic in [
        "/raw/frames",
        "/raw/pose",
        "/raw/hands",
        "/raw/angles",
        "/raw/goals",
        "/raw/robot_state",
        "/raw/control",
        "/camera/image",
        "/pose/annotations",
        "/hands/annotations",
        "/pose/skeleton",
        "/hands/skeleton",
        "/angles",
        "/goals",
        "/robot_state",
        "/robot/transforms",
        "/robot/skeleton",
    ] {
        assert!(topics.contains(topic), "channel {topic} missing: {topics:?}");
        assert!(rec.channel_counts.get(topic).copied().unwrap_or(0) > 0, "no message on {topic}");
    }
    // Every frame went through every stage, with the same ids, and nothing was dropped.
    let expected: Vec<u64> = (0..FRAMES_IN_SAMPLE).collect();
    for kind in [TopicKind::Frames, TopicKind::Pose, TopicKind::Hands, TopicKind::Angles, TopicKind::Goals] {
        assert_eq!(ids(&rec, kind), expected, "frame ids on {}", kind.name());
    }
    assert_eq!(rec.images.len() as u64, FRAMES_IN_SAMPLE);
    let stats = &rec.metadata["recorder_stats"];
    assert_eq!(stats["dropped_frames"], "0");
    assert!(!stats.keys().any(|k| k.starts_with("gaps.")), "gaps: {stats:?}");
    assert!(rec.metadata["session"]["pipeline_config"].contains(&domain));
    // The CPU and the arithmetic it made each landmark model run in.
    let session = &rec.metadata["session"];
    assert!(session["cpu"].contains(std::env::consts::ARCH), "{}", session["cpu"]);
    let precision = &session["landmark_precision"];
    assert!(
        precision.contains("pose: ") && precision.contains("hands: ") && precision.contains("configured"),
        "{precision}"
    );
    // Stamps are ordered along the pipeline.
    for s in rec.of_kind(TopicKind::Goals) {
        let m = s.sample.meta();
        assert!(m.capture_ns <= m.received_ns && m.received_ns <= m.published_ns, "{m:?}");
    }
    // The recorded last frame carries the end-of-stream flag.
    assert_eq!(rec.frames().last().unwrap().end_of_stream, 1);

    // Replay the recorded landmarks into a fresh reconstruct + recorder.
    let domain2 = unique_domain("replay");
    let config2 = pipeline_config(dir.path(), &domain2, |_| {});
    let second = dir.path().join("second.mcap");
    let mut services = Proc::spawn(
        "mimic",
        &[
            "launch",
            "--config",
            config2.to_str().unwrap(),
            "--only",
            "recorder,reconstruct",
            "--record",
            second.to_str().unwrap(),
        ],
        &[],
    );
    let mut replay = Proc::spawn(
        "mimic",
        &[
            "replay",
            first.to_str().unwrap(),
            "--topics",
            "pose,hands",
            "--wait-subscribers",
            "2",
            "--config",
            config2.to_str().unwrap(),
        ],
        &[],
    );
    assert!(replay.wait(Duration::from_secs(60)).success(), "replay failed: {}", replay.log());
    assert!(services.wait(Duration::from_secs(60)).success(), "replay pipeline failed: {}", services.log());

    let again = Recording::open(&second).unwrap();
    for kind in [TopicKind::Angles, TopicKind::Goals] {
        let body = |s: &AnySample| -> Vec<u8> {
            // Everything but the meta (it starts both types).
            match s {
                AnySample::Angles(a) => sample_bytes(a)[META_LEN..].to_vec(),
                AnySample::Goals(g) => sample_bytes(g)[META_LEN..].to_vec(),
                _ => unreachable!(),
            }
        };
        let a: BTreeMap<u64, Vec<u8>> =
            rec.of_kind(kind).map(|s| (s.sample.meta().frame_id, body(&s.sample))).collect();
        let b: BTreeMap<u64, Vec<u8>> =
            again.of_kind(kind).map(|s| (s.sample.meta().frame_id, body(&s.sample))).collect();
        assert_eq!(a.len() as u64, FRAMES_IN_SAMPLE);
        assert_eq!(a, b, "replayed {} differ", kind.name());
    }

    // Replayed frames carry the recorded pixels exactly.
    let seen = replay_frames(&first, &config2, FRAMES_IN_SAMPLE as usize);
    for (h, payload) in &seen {
        let (w, hgt, px) = rec.images[h.frame_id as usize].to_rgb8().unwrap();
        assert_eq!((h.width, h.height), (w, hgt));
        assert!(payload[..] == px[..], "frame {} pixels differ after replay", h.frame_id);
    }

    // The profile reads it.
    let out = std::process::Command::new(mimic_tests::bin_dir().join("mimic"))
        .args(["profile", first.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("end to end (capture -> goal)") && text.contains("reconstruct (angles)"), "{text}");
    assert!(first.with_extension("latency.svg").is_file());
}

/// A sample's bytes after its meta: what the stage computed, without stamps.
fn body(s: &AnySample) -> Vec<u8> {
    s.to_bytes()[META_LEN..].to_vec()
}

/// `--every-frame` on the bundled gesture's images, twice, through the real pose, hands,
/// reconstruct, motors and recorder: every frame reaches every stage and the recording, both
/// runs compute the same landmarks, angles and goals bit for bit, and the angles are those of
/// `mimic landmarks --mode video` on the same images followed by `mimic angles
/// --stream` (the reconstruct stage's code on the records; equal within the landmark file's
/// 7 decimals).
#[test]
fn every_frame_runs_are_identical_and_equal_the_offline_landmarks_and_reconstruction() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let config = pipeline_config(dir.path(), &unique_domain("every"), |_| {});
    let images = repo_root().join("samples/gesture");
    let runs: Vec<Recording> = ["a.mcap", "b.mcap"]
        .iter()
        .map(|name| {
            let path = dir.path().join(name);
            launch_to_end(&config, &images, &path, &["--every-frame"]);
            Recording::open(&path).unwrap()
        })
        .collect();
    let expected: Vec<u64> = (0..FRAMES_IN_SAMPLE).collect();
    for rec in &runs {
        for kind in [TopicKind::Frames, TopicKind::Pose, TopicKind::Hands, TopicKind::Angles, TopicKind::Goals] {
            assert_eq!(ids(rec, kind), expected, "frame ids on {}", kind.name());
        }
        assert_eq!(rec.images.len() as u64, FRAMES_IN_SAMPLE);
        assert_eq!(rec.metadata["recorder_stats"]["dropped_frames"], "0");
    }
    for kind in [TopicKind::Pose, TopicKind::Hands, TopicKind::Angles, TopicKind::Goals] {
        let of = |rec: &Recording| rec.of_kind(kind).map(|s| body(&s.sample)).collect::<Vec<_>>();
        assert!(of(&runs[0]) == of(&runs[1]), "{} differ between two runs", kind.name());
    }
    let hands_found = runs[0]
        .of_kind(TopicKind::Hands)
        .filter(|s| matches!(s.sample, AnySample::Hands(h) if h.present_hands().next().is_some()))
        .count();
    assert!(hands_found > 40, "hands on {hands_found} of 49 frames");

    // Offline: the landmarks of the same images in video mode, then the stream reconstruction.
    let records = dir.path().join("offline.jsonl");
    // (The hands service finds hands from the pose in video mode only with from_pose.in_video,
    // off as shipped: the plain video mode is its offline equal.)
    let mut args = vec!["landmarks".to_string(), "--mode".into(), "video".into()];
    args.extend(["--out".into(), records.display().to_string()]);
    let mut frames: Vec<_> = std::fs::read_dir(&images)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .collect();
    frames.sort();
    args.extend(frames.iter().map(|p| p.display().to_string()));
    let (ok, log) = run_to_end("mimic", &args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok, "mimic landmarks failed: {log}");
    // The landmarks first: the same within the file's 7 decimals, frame by frame.
    let offline_records = mimic_common::landmarks_jsonl::read_records(&records).unwrap();
    assert_eq!(offline_records.len() as u64, FRAMES_IN_SAMPLE);
    let near = |a: &mimic_common::Landmark, b: &mimic_common::Landmark| {
        (a.x - b.x).abs() < 1e-5 && (a.y - b.y).abs() < 1e-5 && (a.z - b.z).abs() < 1e-5
    };
    for ((p, h), rec) in runs[0].of_kind(TopicKind::Pose).zip(runs[0].of_kind(TopicKind::Hands)).zip(&offline_records) {
        let (AnySample::Pose(p), AnySample::Hands(h)) = (p.sample, h.sample) else { unreachable!() };
        let frame = p.meta.frame_id;
        let (want_p, want_h) = (rec.pose_landmarks().unwrap(), rec.hand_landmarks().unwrap());
        assert_eq!(p.is_present(), want_p.is_present(), "frame {frame}: person");
        assert!(p.landmarks.iter().zip(&want_p.landmarks).all(|(a, b)| near(a, b)), "frame {frame}: pose landmarks");
        let hands = |h: &mimic_common::HandLandmarks| {
            h.present_hands().map(|x| (x.handedness, x.landmarks)).collect::<Vec<_>>()
        };
        let (got, want) = (hands(&h), hands(&want_h));
        assert_eq!(got.len(), want.len(), "frame {frame}: hands found");
        for ((gh, gl), (wh, wl)) in got.iter().zip(&want) {
            assert_eq!(gh, wh, "frame {frame}: handedness");
            assert!(gl.iter().zip(wl).all(|(a, b)| near(a, b)), "frame {frame}: hand landmarks");
        }
    }
    let out = std::process::Command::new(mimic_tests::bin_dir().join("mimic"))
        .args(["angles", "--stream", "--landmarks", records.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "mimic angles failed: {}", String::from_utf8_lossy(&out.stderr));
    let offline: Vec<serde_json::Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(offline.len() as u64, FRAMES_IN_SAMPLE);
    use mimic_common::ArmJoint;
    let joints = [
        (ArmJoint::ShoulderPitch, "shoulder_pitch"),
        (ArmJoint::ShoulderRoll, "shoulder_roll"),
        (ArmJoint::ElbowBend, "elbow_bend"),
        (ArmJoint::ForearmRotation, "forearm_rotation"),
        (ArmJoint::WristBend, "wrist_bend"),
    ];
    let mut compared = 0;
    for (s, want) in runs[0].of_kind(TopicKind::Angles).zip(&offline) {
        let AnySample::Angles(a) = s.sample else { unreachable!() };
        for (arm, side) in [(mimic_common::Arm::Left, "left"), (mimic_common::Arm::Right, "right")] {
            for (joint, name) in joints {
                let got = a.arm(arm).get_deg(joint);
                let want = want[side][name].as_f64();
                match (got, want) {
                    (Some(g), Some(w)) => {
                        // Forearm rotation is an angle on the circle.
                        let d = (g - w).rem_euclid(360.0);
                        assert!(d.min(360.0 - d) < 0.01, "frame {} {side} {name}: {g} vs {w}", a.meta.frame_id);
                        compared += 1;
                    }
                    (g, w) => assert_eq!(g.is_some(), w.is_some(), "frame {} {side} {name}", a.meta.frame_id),
                }
            }
        }
    }
    assert!(compared > 400, "{compared} angles compared");
}

/// A camera cannot wait for a slow stage: `--every-frame` with one is refused by the launcher
/// before any process starts, and by the capture service itself.
#[test]
fn every_frame_with_a_camera_is_refused_before_anything_starts() {
    let domain = unique_domain("camera");
    let (ok, log) = run_to_end("mimic", &["launch", "--source", "camera:0", "--every-frame", "--domain", &domain]);
    assert!(!ok, "{log}");
    assert!(log.contains("--every-frame needs a file source"), "{log}");
    assert!(!log.contains(" ready"), "a service started: {log}");
    let (ok, log) = run_to_end("mimic-capture", &["--source", "camera:0", "--every-frame", "--domain", &domain]);
    assert!(!ok, "{log}");
    assert!(log.contains("every-frame mode needs a file source"), "{log}");
}

/// Frames as a polling probe takes them off the frame topic: header and whole payload.
fn take_frames(frames: &mimic_transport::FrameSubscriber, count: usize) -> Vec<(mimic_common::FrameHeader, Vec<u8>)> {
    let mut seen = Vec::new();
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while seen.len() < count && std::time::Instant::now() < deadline {
        frames.clear_notifications().unwrap();
        match frames.receive().unwrap() {
            Some(f) => seen.push((*f.user_header(), f.payload().to_vec())),
            None => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    seen
}

/// `mimic replay` of `recording`'s frames into the pipeline of `config`: the `count` frames a
/// probe takes off the frame topic (the replay must succeed).
fn replay_frames(recording: &Path, config: &Path, count: usize) -> Vec<(mimic_common::FrameHeader, Vec<u8>)> {
    let cfg = PipelineConfig::load_with_overrides(Some(config), None).unwrap();
    let probe = Transport::open(&cfg, "probe").unwrap();
    let frames = probe.frame_subscriber(4).unwrap();
    let mut replay = Proc::spawn(
        "mimic",
        &[
            "replay",
            recording.to_str().unwrap(),
            "--topics",
            "frames",
            // Frames keep the newest-frame policy on replay: at half speed this polling reader's
            // 4-frame queue lasts 267 ms, not 133, when a loaded machine deschedules it.
            "--speed",
            "0.5",
            "--wait-subscribers",
            "1",
            "--config",
            config.to_str().unwrap(),
        ],
        &[],
    );
    // The reader only copies each frame out of its queue (a memcpy) and compares afterwards:
    // decoding and comparing 2.7 MB in the loop (a debug build) outlasted the queue under load.
    let seen = take_frames(&frames, count);
    assert_eq!(seen.len(), count, "{}", replay.log());
    assert!(replay.wait(Duration::from_secs(30)).success(), "{}", replay.log());
    seen
}

/// JPEG files are recorded byte for byte (capture sends each file's JPEG with its pixels, the
/// recorder stores it without encoding), a PNG beside them is encoded; replaying the recording
/// sends exactly the pixels capture decoded, and the same JPEG with them.
#[test]
fn jpeg_sources_are_recorded_as_they_are_and_replay_exactly() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("images");
    std::fs::create_dir(&images).unwrap();
    let mut files = Vec::new();
    for k in 0..3 {
        let path = images.join(format!("a{k}.jpg"));
        std::fs::copy(repo_root().join(format!("samples/gesture/frame_00{k}.jpg")), &path).unwrap();
        files.push(std::fs::read(&path).unwrap());
    }
    let png = image::open(repo_root().join("samples/gesture/frame_003.jpg")).unwrap().to_rgb8();
    png.save(images.join("b.png")).unwrap();

    let domain = unique_domain("jpeg");
    let config = pipeline_config(dir.path(), &domain, |_| {});
    let cfg = PipelineConfig::load_with_overrides(Some(&config), None).unwrap();
    let probe = Transport::open(&cfg, "probe").unwrap();
    let live = probe.frame_subscriber(4).unwrap();
    let rec_path = dir.path().join("jpeg.mcap");
    let mut launch = Proc::spawn(
        "mimic",
        &[
            "launch",
            "--config",
            config.to_str().unwrap(),
            "--only",
            "capture,recorder",
            "--source",
            images.to_str().unwrap(),
            "--record",
            rec_path.to_str().unwrap(),
            "--rate-fps",
            "10",
        ],
        &[],
    );
    let captured = take_frames(&live, 4);
    assert!(launch.wait(Duration::from_secs(60)).success(), "launch failed: {}", launch.log());
    assert_eq!(captured.len(), 4, "{}", launch.log());

    let rec = Recording::open(&rec_path).unwrap();
    let headers = rec.frames();
    assert_eq!(headers.len(), 4);
    for (k, h) in headers.iter().enumerate() {
        let image = rec.image_of(h.capture_ns).unwrap();
        let mimic_recorder::reader::RecordedImage::Jpeg(bytes) = image else { panic!("frame {k}: {image:?}") };
        match files.get(k) {
            Some(file) => {
                assert_eq!(h.source_jpeg_len as usize, file.len(), "frame {k}");
                assert!(bytes == file, "frame {k}: the recorded JPEG is not the file's");
            }
            None => {
                assert_eq!(h.source_jpeg_len, 0, "a PNG has no source JPEG");
                let (_, _, px) = image.to_rgb8().unwrap();
                let far = px.iter().zip(png.as_raw()).filter(|(a, b)| a.abs_diff(**b) > 24).count();
                assert!(far < px.len() / 100, "the encoded PNG frame: {far} bytes far off");
            }
        }
        // What capture sent: its pixels, then the file's JPEG.
        let (ch, payload) = &captured[k];
        assert_eq!(ch.frame_id, h.frame_id);
        assert_eq!(ch.source_jpeg(payload).map(<[u8]>::to_vec), files.get(k).cloned(), "frame {k}");
    }

    let config2 = pipeline_config(dir.path(), &unique_domain("jpegreplay"), |_| {});
    let replayed = replay_frames(&rec_path, &config2, 4);
    for ((live_h, live_payload), (h, payload)) in captured.iter().zip(&replayed) {
        assert_eq!(h.frame_id, live_h.frame_id);
        if live_h.source_jpeg_len > 0 {
            assert!(h.pixels(payload) == live_h.pixels(live_payload), "frame {}: replayed pixels differ", h.frame_id);
            assert_eq!(h.source_jpeg(payload), live_h.source_jpeg(live_payload), "frame {}", h.frame_id);
        }
    }
}

/// Waits for Ready events from every (stage, pid) on the control topic.
fn wait_ready(control: &mimic_transport::SampleSubscriber<mimic_transport::StageEvent>, wanted: &[(Stage, u32)]) {
    let mut missing: BTreeSet<(Stage, u32)> = wanted.iter().copied().collect();
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while !missing.is_empty() && std::time::Instant::now() < deadline {
        if let Some(ev) = control.receive_timeout(Duration::from_millis(200)).unwrap() {
            if ev.kind() == Some(StageEventKind::Ready) {
                if let Some(stage) = ev.stage() {
                    missing.remove(&(stage, ev.pid));
                }
            }
        }
    }
    assert!(missing.is_empty(), "never reported ready: {missing:?}");
}

#[test]
fn kill_minus_9_and_restart_resumes_without_cleanup() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let domain = unique_domain("kill");
    let config = pipeline_config(dir.path(), &domain, |_| {});
    let cfg = PipelineConfig::load_with_overrides(Some(&config), None).unwrap();
    let probe = Transport::open(&cfg, "probe").unwrap();
    let control = probe.control_subscriber().unwrap();
    let frames = probe.frame_subscriber(4).unwrap();
    let goals = probe.sample_subscriber::<mimic_common::MotorGoals>(&cfg.topics.goals, 64).unwrap();
    let pose_pub = probe.sample_publisher::<mimic_common::PoseLandmarks>(&cfg.topics.pose).unwrap();
    let records = mimic_common::landmarks_jsonl::read_records(&repo_root().join(LANDMARKS)).unwrap();
    let cfg_arg = config.to_str().unwrap();

    // The frame topic allows one publisher and the others two: three kill -9 / restart rounds
    // only work when each new process cleans up after the dead one.
    let mut frame_id = 0u64;
    for round in 0..3 {
        let mut capture = Proc::spawn(
            "mimic-capture",
            &["--config", cfg_arg, "--source", "samples/gesture", "--rate-fps", "20", "--loop-count", "0"],
            &[],
        );
        let mut reconstruct = Proc::spawn("mimic-reconstruct", &["--config", cfg_arg, "--hands-wait-ms", "0"], &[]);
        wait_ready(&control, &[(Stage::Capture, capture.child.id()), (Stage::Reconstruct, reconstruct.child.id())]);

        // Frames flow from the (restarted) capture.
        let mut got_frames = 0;
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        while got_frames < 3 && std::time::Instant::now() < deadline {
            frames.clear_notifications().unwrap();
            if frames.receive().unwrap().is_some() {
                got_frames += 1;
            } else {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        assert_eq!(got_frames, 3, "round {round}: no frames from the restarted capture; log:\n{}", capture.log());

        // Poses in, goals out of the (restarted) reconstruct.
        let mut seen = BTreeSet::new();
        for rec in records.iter().take(5) {
            let mut pose = rec.pose_landmarks().unwrap();
            pose.meta.frame_id = frame_id;
            pose.meta.capture_ns = mimic_common::clock::monotonic_ns();
            pose_pub.publish(&pose).unwrap();
            frame_id += 1;
        }
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        while seen.len() < 5 && std::time::Instant::now() < deadline {
            if let Some(g) = goals.receive_timeout(Duration::from_millis(200)).unwrap() {
                seen.insert(g.meta.frame_id);
            }
        }
        assert_eq!(seen.len(), 5, "round {round}: goals {seen:?}; reconstruct log:\n{}", reconstruct.log());

        capture.signal(libc::SIGKILL);
        reconstruct.signal(libc::SIGKILL);
        capture.wait(Duration::from_secs(10));
        reconstruct.wait(Duration::from_secs(10));
    }
}

fn run_to_end(bin: &str, args: &[&str]) -> (bool, String) {
    let mut p = Proc::spawn(bin, args, &[]);
    let status = p.wait(Duration::from_secs(60));
    (status.success(), p.log())
}

fn ffmpeg(args: &[&str]) {
    let out = std::process::Command::new("ffmpeg")
        .args(["-nostdin", "-loglevel", "error", "-y"])
        .args(args)
        .output()
        .expect("ffmpeg is required by this test (apt-get install ffmpeg)");
    assert!(out.status.success(), "ffmpeg failed: {}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn bad_inputs_fail_clearly_and_other_processes_live_on() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let domain = unique_domain("bad");
    let config = pipeline_config(dir.path(), &domain, |_| {});
    let cfg_arg = config.to_str().unwrap();
    let mut bystander = Proc::spawn("mimic-reconstruct", &["--config", cfg_arg], &[]);
    bystander.wait_for_log("reconstruct ready", Duration::from_secs(30));

    // An unreadable image is skipped with a warning naming it; --strict stops at it.
    let images = dir.path().join("images");
    std::fs::create_dir(&images).unwrap();
    std::fs::copy(repo_root().join("samples/gesture/frame_000.jpg"), images.join("a.jpg")).unwrap();
    std::fs::write(images.join("b.jpg"), b"\xFF\xD8\xFF this is no jpeg").unwrap();
    let source = images.to_str().unwrap();
    let (ok, log) = run_to_end("mimic-capture", &["--config", cfg_arg, "--source", source, "--rate-fps", "0"]);
    assert!(ok, "one readable image is enough: {log}");
    assert!(log.contains("skipped") && log.contains("b.jpg") && log.contains("not a readable image"), "{log}");
    let (ok, log) = run_to_end("mimic-capture", &["--config", cfg_arg, "--source", source, "--strict"]);
    assert!(!ok, "--strict must stop at a broken image: {log}");
    assert!(log.contains("b.jpg") && log.contains("--strict"), "{log}");

    // A whole video plays; a truncated one fails with a clear error.
    let video = dir.path().join("clip.mkv");
    ffmpeg(&[
        "-framerate",
        "30",
        "-i",
        &format!("{}/samples/gesture/frame_%03d.jpg", repo_root().display()),
        "-frames:v",
        "12",
        "-vf",
        "scale=320:180",
        "-c:v",
        "mjpeg",
        video.to_str().unwrap(),
    ]);
    let cfg = PipelineConfig::load_with_overrides(Some(&config), None).unwrap();
    let probe = Transport::open(&cfg, "probe").unwrap();
    let frames = probe.frame_subscriber(4).unwrap();
    let mut capture = Proc::spawn(
        "mimic-capture",
        &["--config", cfg_arg, "--source", video.to_str().unwrap(), "--rate-fps", "30"],
        &[],
    );
    let mut got = Vec::new();
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while got.last().map(|h: &mimic_common::FrameHeader| h.end_of_stream) != Some(1)
        && std::time::Instant::now() < deadline
    {
        frames.clear_notifications().unwrap();
        match frames.receive().unwrap() {
            Some(f) => {
                assert_eq!(f.payload().len(), 320 * 180 * 3);
                got.push(*f.user_header());
            }
            None => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    assert!(capture.wait(Duration::from_secs(30)).success(), "{}", capture.log());
    assert_eq!(got.iter().map(|h| h.frame_id).collect::<Vec<_>>(), (0..12).collect::<Vec<_>>(), "{}", capture.log());
    assert_eq!((got[0].width, got[0].height), (320, 180));

    let bytes = std::fs::read(&video).unwrap();
    let truncated = dir.path().join("truncated.mkv");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    // A truncated video plays up to the break, with a warning naming it; --strict fails there.
    let cut = truncated.to_str().unwrap();
    let (ok, log) = run_to_end("mimic-capture", &["--config", cfg_arg, "--source", cut, "--rate-fps", "0"]);
    assert!(
        log.contains("truncated.mkv") && (log.contains("truncated or corrupt") || log.contains("not a readable video")),
        "{log}"
    );
    assert!(ok == log.contains("skipped the rest of the source"), "the frames before the break play: {log}");
    let (ok, log) = run_to_end("mimic-capture", &["--config", cfg_arg, "--source", cut, "--rate-fps", "0", "--strict"]);
    assert!(!ok, "--strict must stop at a truncated video: {log}");
    assert!(log.contains("truncated.mkv"), "{log}");

    // Corrupt and truncated recordings.
    let session = dir.path().join("s.mcap");
    write_small_session(&session);
    let good = Recording::open(&session).unwrap();
    assert_eq!(good.of_kind(TopicKind::Pose).count(), 3);
    let bytes = std::fs::read(&session).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, b"definitely not an mcap file").unwrap();
    for (file, expect) in [(&cut, "truncated or corrupt"), (&garbage, "truncated or corrupt")] {
        let (ok, log) =
            run_to_end("mimic", &["replay", file.to_str().unwrap(), "--config", cfg_arg, "--topics", "pose"]);
        assert!(!ok, "replay of {} must fail: {log}", file.display());
        assert!(log.contains(expect) && log.contains(file.file_name().unwrap().to_str().unwrap()), "{log}");
    }
    let (ok, log) =
        run_to_end("mimic", &["replay", dir.path().join("missing.mcap").to_str().unwrap(), "--config", cfg_arg]);
    assert!(!ok && log.contains("cannot open recording"), "{log}");

    // The bystander lived through all of it and still stops cleanly.
    assert!(bystander.is_running(), "reconstruct died: {}", bystander.log());
    assert!(bystander.stop(Duration::from_secs(10)).success(), "{}", bystander.log());
}

#[test]
fn replay_as_fast_as_possible_loses_nothing_for_a_slow_subscriber() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let domain = unique_domain("lossless");
    let config = pipeline_config(dir.path(), &domain, |_| {});
    let cfg = PipelineConfig::load_with_overrides(Some(&config), None).unwrap();
    let session = dir.path().join("many.mcap");
    const SAMPLES: u64 = 200;
    write_session(&session, SAMPLES);
    let probe = Transport::open(&cfg, "slow-reader").unwrap();
    // A queue of 2 and ~1 ms per sample: without back-pressure nearly all would be overwritten.
    let pose = probe.sample_subscriber::<mimic_common::PoseLandmarks>(&cfg.topics.pose, 2).unwrap();
    let mut replay = Proc::spawn(
        "mimic",
        &[
            "replay",
            session.to_str().unwrap(),
            "--as-fast-as-possible",
            "--topics",
            "pose",
            "--wait-subscribers",
            "1",
            "--config",
            config.to_str().unwrap(),
        ],
        &[],
    );
    let mut ids = Vec::new();
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while (ids.len() as u64) < SAMPLES && std::time::Instant::now() < deadline {
        match pose.receive_timeout(Duration::from_millis(200)).unwrap() {
            Some(p) => {
                ids.push(p.meta.frame_id);
                std::thread::sleep(Duration::from_millis(1));
            }
            None if !replay.is_running() => break,
            None => {}
        }
    }
    assert!(replay.wait(Duration::from_secs(30)).success(), "{}", replay.log());
    assert_eq!(ids, (0..SAMPLES).collect::<Vec<_>>(), "replay log:\n{}", replay.log());
    assert!(replay.log().contains("every sample reached every subscriber"), "{}", replay.log());
}

fn write_small_session(path: &Path) {
    write_session(path, 3)
}

/// The reconstruct service calibrates on the person's T-pose: a landmark stream that starts with
/// ten frames of MediaPipe's landmarks for a frontal T-pose (the dev set's f168 pose 1) and goes on
/// with a goal-post pose. The service logs the calibration, and the goal-post frames' angles are
/// the library's calibrated ones (the stream reconstructor on the same records).
#[test]
fn reconstruct_service_calibrates_on_a_t_pose() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let reference = mimic_common::config::shared_dir().join("data/dev/mediapipe_reference.jsonl");
    let records: Vec<serde_json::Value> =
        std::fs::read_to_string(&reference).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let by_image = |name: &str| records.iter().find(|r| r["source"].as_str().unwrap().ends_with(name)).unwrap().clone();
    let (t_pose, goal_post) = (by_image("f168_p01_v00.jpg"), by_image("f168_p03_v00.jpg"));
    let source = dir.path().join("t_pose_then_goal_post.jsonl");
    let mut text = String::new();
    for k in 0..14u64 {
        let mut r = if k < 10 { t_pose.clone() } else { goal_post.clone() };
        r["frame"] = k.into();
        r["timestamp_us"] = (33_333 * (k + 1)).into();
        text.push_str(&r.to_string());
        text.push('\n');
    }
    std::fs::write(&source, text).unwrap();
    let domain = unique_domain("calib");
    let config = pipeline_config(dir.path(), &domain, |_| {});
    let rec_path = dir.path().join("calib.mcap");
    let log = launch_to_end(&config, &source, &rec_path, &[]).log();
    let line = log.lines().find(|l| l.contains("calibrated on the person's T-pose")).unwrap_or_else(|| panic!("{log}"));
    assert!(line.contains("frame") && line.contains("shoulder_drop_per_torso"), "{line}");

    // The recorded angles of the goal-post frames equal the library's on the recorded poses.
    let rec = Recording::open(&rec_path).unwrap();
    let poses: Vec<_> = rec
        .of_kind(TopicKind::Pose)
        .filter_map(|s| if let AnySample::Pose(p) = s.sample { Some(p) } else { None })
        .collect();
    let hands: BTreeMap<u64, _> = rec
        .of_kind(TopicKind::Hands)
        .filter_map(|s| if let AnySample::Hands(h) = s.sample { Some((h.meta.frame_id, h)) } else { None })
        .collect();
    let angles: BTreeMap<u64, _> = rec
        .of_kind(TopicKind::Angles)
        .filter_map(|s| if let AnySample::Angles(a) = s.sample { Some((a.meta.frame_id, a)) } else { None })
        .collect();
    assert_eq!(poses.len(), 14);
    let cfg = mimic_reconstruct::ReconstructConfig::load_default().unwrap();
    let mut stream = mimic_reconstruct::StreamReconstructor::from_config(&cfg);
    let mut uncalibrated = mimic_reconstruct::StreamReconstructor::with_calibration(
        &mimic_reconstruct::config::CalibrationConfig { t_pose_frames: 0, ..cfg.calibration.clone() },
        None,
    );
    let opts = cfg.options();
    let mut differs = false;
    for p in &poses {
        let got = &angles[&p.meta.frame_id];
        // The service's hands for this frame, unless they came after its wait (then none).
        let joined =
            mimic_common::Arm::BOTH.iter().any(|a| got.arm(*a).source() == mimic_common::AngleSource::HandSubstituted);
        let h = if joined { hands.get(&p.meta.frame_id) } else { None };
        let want = stream.reconstruct(p, h, &opts);
        let plain = uncalibrated.reconstruct(p, h, &opts);
        for arm in mimic_common::Arm::BOTH {
            for j in mimic_common::ArmJoint::EVALUATED {
                assert_eq!(got.arm(arm).get_rad(j), want.arm(arm).get_rad(j), "frame {} {arm} {j}", p.meta.frame_id);
                differs |= p.meta.frame_id >= 10 && got.arm(arm).get_rad(j) != plain.arm(arm).get_rad(j);
            }
        }
    }
    assert!(stream.calibration().is_some());
    assert!(differs, "the calibration changed no goal-post angle");
}
