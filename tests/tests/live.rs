//! The live viewer with the real pipeline: `mimic launch --live` on the bundled gesture watched by
//! real WebSocket clients speaking foxglove.websocket.v1; a client that never reads; leaving and
//! coming back; `mimic-live` alone in a domain with no pipeline, then beside one; a replay
//! watched live.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use foxglove::Decode;
use mimic_recorder::reader::Recording;
use mimic_recorder::TopicKind;
use mimic_tests::live_client::{wait_for_url, LiveClient, Received};
use mimic_tests::{pipeline_config, repo_root, unique_domain, Proc};
use serde_json::Value;

const GESTURE: &str = "samples/gesture";
const LANDMARKS: &str = "samples/gesture/mediapipe_reference_video.jsonl";

/// One pipeline at a time (see pipeline.rs): two on 2 cores would starve each other.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The channels a live client must be offered: topic, message encoding, schema name, schema
/// encoding.
const EXPECTED: [(&str, &str, &str, &str); 11] = [
    ("/camera/image", "protobuf", "foxglove.CompressedImage", "protobuf"),
    ("/pose/annotations", "protobuf", "foxglove.ImageAnnotations", "protobuf"),
    ("/hands/annotations", "protobuf", "foxglove.ImageAnnotations", "protobuf"),
    ("/pose/skeleton", "protobuf", "foxglove.SceneUpdate", "protobuf"),
    ("/hands/skeleton", "protobuf", "foxglove.SceneUpdate", "protobuf"),
    ("/robot/skeleton", "protobuf", "foxglove.SceneUpdate", "protobuf"),
    ("/robot/transforms", "protobuf", "foxglove.FrameTransforms", "protobuf"),
    ("/angles", "json", "mimic.ArmAngles", "jsonschema"),
    ("/goals", "json", "mimic.MotorGoals", "jsonschema"),
    ("/robot_state", "json", "mimic.RobotState", "jsonschema"),
    ("/pipeline/status", "json", "mimic.PipelineStatus", "jsonschema"),
];

/// `mimic launch` on `source` at 30 fps with the viewer on a free loopback port; returns the
/// process and the viewer's URL once it serves.
fn launch_live(config: &Path, source: &str, extra: &[&str], envs: &[(&str, &str)]) -> (Proc, String) {
    let mut args =
        vec!["launch", "--config", config.to_str().unwrap(), "--source", source, "--live-addr", "127.0.0.1:0"];
    args.extend_from_slice(extra);
    let mut launch = Proc::spawn("mimic", &args, envs);
    let url = wait_for_url(&mut launch);
    (launch, url)
}

/// Reads until the server closes the connection (the pipeline stopped).
fn read_to_end(client: &mut LiveClient) -> BTreeMap<String, Vec<Received>> {
    let mut by_topic: BTreeMap<String, Vec<Received>> = BTreeMap::new();
    while let Some(m) = client.next_message().expect("reading from the viewer") {
        by_topic.entry(m.topic.clone()).or_default().push(m);
    }
    by_topic
}

fn json(m: &Received) -> Value {
    serde_json::from_slice(&m.payload).unwrap_or_else(|e| panic!("{} is not JSON: {e}", m.topic))
}

fn ns(t: &foxglove::messages::Timestamp) -> u64 {
    t.sec() as u64 * 1_000_000_000 + t.nsec() as u64
}

/// A temp copy of config/live.toml with `edit` applied, for $MIMIC_LIVE_CONFIG.
fn live_config(dir: &Path, edit: impl FnOnce(&mut String)) -> PathBuf {
    let mut text = std::fs::read_to_string(repo_root().join("config/live.toml")).unwrap();
    edit(&mut text);
    let path = dir.join("live.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn launch_live_serves_every_channel_as_recorded_and_a_replay_is_watched_live() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let config = pipeline_config(dir.path(), &unique_domain("live"), |_| {});
    let recording = dir.path().join("live.mcap");
    // The source starts once the client has subscribed: it sees the session from its first frame.
    let live_toml = live_config(dir.path(), |t| *t = t.replace("wait_for_clients = 0", "wait_for_clients = 1"));
    let envs = [("MIMIC_LIVE_CONFIG", live_toml.to_str().unwrap())];
    // 10 fps: the perception stages keep up even on a loaded 2-core machine, and every frame's
    // image is due (the default limit is 15 fps).
    let (mut launch, url) = launch_live(
        &config,
        GESTURE,
        &["--rate-fps", "10", "--loop-count", "2", "--record", recording.to_str().unwrap()],
        &envs,
    );
    let mut client = LiveClient::connect_until(&url, Instant::now() + Duration::from_secs(10)).unwrap();
    assert_eq!(client.server_info["name"], "mimic-live");

    // Every advertised channel, with its schema name and encodings.
    let advertised: Vec<(&str, &str, &str, &str)> = client
        .channels
        .iter()
        .map(|c| (c.topic.as_str(), c.encoding.as_str(), c.schema_name.as_str(), c.schema_encoding.as_str()))
        .collect();
    assert_eq!(advertised.iter().copied().collect::<BTreeSet<_>>(), EXPECTED.into_iter().collect::<BTreeSet<_>>());
    for c in &client.channels {
        assert!(!c.schema.is_empty(), "{} has no schema", c.topic);
        if c.schema_encoding == "jsonschema" {
            let schema: Value = serde_json::from_str(&c.schema).unwrap();
            assert_eq!(schema["title"], c.schema_name.as_str());
        }
    }
    client.subscribe_all().unwrap();
    let got = read_to_end(&mut client);
    assert!(launch.wait(Duration::from_secs(120)).success(), "launch failed:\n{}", launch.log());

    // The same channels, names and schemas as the session's recording.
    let bytes = std::fs::read(&recording).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let recorded: BTreeSet<(String, String, String, String)> = summary
        .channels
        .values()
        .filter(|c| !c.topic.starts_with("/raw/"))
        .map(|c| {
            let s = c.schema.as_ref().unwrap();
            (c.topic.clone(), c.message_encoding.clone(), s.name.clone(), s.encoding.clone())
        })
        .collect();
    let live: BTreeSet<(String, String, String, String)> = client
        .channels
        .iter()
        .filter(|c| c.topic != "/pipeline/status")
        .map(|c| (c.topic.clone(), c.encoding.clone(), c.schema_name.clone(), c.schema_encoding.clone()))
        .collect();
    assert_eq!(live, recorded);

    // Goals: increasing frame ids, for most of the frames the pipeline produced goals for.
    let rec = Recording::open(&recording).unwrap();
    let recorded_goals: Vec<u64> = rec.of_kind(TopicKind::Goals).map(|s| s.sample.meta().frame_id).collect();
    let counts: BTreeMap<&String, usize> = got.iter().map(|(t, m)| (t, m.len())).collect();
    assert!(got.contains_key("/goals"), "no goals; got {counts:?}; log:\n{}", launch.log());
    let goals: Vec<Value> = got["/goals"].iter().map(json).collect();
    let goal_ids: Vec<u64> = goals.iter().map(|g| g["frame_id"].as_u64().unwrap()).collect();
    assert!(goal_ids.windows(2).all(|w| w[0] < w[1]), "goal frame ids increase: {goal_ids:?}");
    let span = recorded_goals.len();
    assert!(span >= 10, "only {span} goals recorded");
    assert!(goal_ids.len() * 10 >= span * 9, "goals for {} of {span} frames", goal_ids.len());

    // Pose: annotations for most of those frames, identified by their capture stamp.
    let frame_of: BTreeMap<u64, u64> =
        goals.iter().map(|g| (g["capture_ns"].as_u64().unwrap(), g["frame_id"].as_u64().unwrap())).collect();
    let pose_ids: Vec<u64> = got["/pose/annotations"]
        .iter()
        .filter_map(|m| {
            let ann = foxglove::messages::ImageAnnotations::decode(&m.payload[..]).unwrap();
            let stamp = ann.points.first()?.timestamp.as_ref().map(ns)?;
            frame_of.get(&stamp).copied()
        })
        .collect();
    assert!(pose_ids.windows(2).all(|w| w[0] < w[1]), "pose frame ids increase");
    let recorded_poses = rec.of_kind(TopicKind::Pose).count();
    assert!(pose_ids.len() * 10 >= span * 9, "pose annotations for {} of {span} frames with goals", pose_ids.len());
    assert!(
        got["/pose/skeleton"].len() * 10 >= recorded_poses * 9,
        "pose skeletons for most of {recorded_poses} poses"
    );
    for topic in
        ["/pose/skeleton", "/hands/annotations", "/angles", "/robot_state", "/robot/skeleton", "/robot/transforms"]
    {
        assert!(got.get(topic).is_some_and(|m| m.len() >= 10), "few messages on {topic}");
    }

    // Images: JPEGs at the default size. (All are due at 10 fps, but the viewer runs at a lower
    // priority: on a loaded machine it skips frames, by design, so their count is not checked.)
    let images = &got["/camera/image"];
    let frames = rec.frames().len();
    for m in images {
        let img = foxglove::messages::CompressedImage::decode(&m.payload[..]).unwrap();
        assert_eq!(img.format, "jpeg");
        let pixels = image::load_from_memory_with_format(&img.data, image::ImageFormat::Jpeg).unwrap();
        assert_eq!((pixels.width(), pixels.height()), (640, 360));
    }
    assert!(images.len() <= frames && images.len() >= 5, "{} images for {frames} frames", images.len());

    // The status channel reports the stages and this client.
    let status: Vec<Value> = got["/pipeline/status"].iter().map(json).collect();
    let busy = status
        .iter()
        .find(|s| {
            s["stages"]["reconstruct"]["fps"].as_f64().unwrap_or(0.0) > 0.0 && s["viewer"]["bytes_per_s"].is_number()
        })
        .unwrap_or_else(|| panic!("no status with goals flowing: {status:?}"));
    assert_eq!(busy["pipeline"], "running");
    assert!(busy["capture_to_goal_ms"]["p50"].as_f64().unwrap() > 0.0);
    // The gesture has no T-pose (null: the viewer's subscriber came after the stage's ready event).
    assert_ne!(busy["calibrated"], true, "{busy}");
    assert_eq!(busy["robot"]["faulty_servos"], 0);
    assert_eq!(busy["viewer"]["client_count"], 1);
    assert!(busy["viewer"]["bytes_per_s"].as_f64().unwrap() > 0.0);

    // `mimic replay --live`: the recording played into a domain without services, watched.
    let config2 = pipeline_config(dir.path(), &unique_domain("livereplay"), |_| {});
    let mut replay = Proc::spawn(
        "mimic",
        &[
            "replay",
            recording.to_str().unwrap(),
            "--speed",
            "0.5",
            "--live-addr",
            "127.0.0.1:0",
            "--config",
            config2.to_str().unwrap(),
        ],
        &[],
    );
    let url = wait_for_url(&mut replay);
    let mut watcher = LiveClient::connect_until(&url, Instant::now() + Duration::from_secs(10)).unwrap();
    watcher.subscribe(&["/camera/image", "/pose/annotations"]).unwrap();
    let seen = read_to_end(&mut watcher);
    assert!(replay.wait(Duration::from_secs(120)).success(), "replay failed:\n{}", replay.log());
    assert!(seen.get("/camera/image").is_some_and(|m| m.len() >= 10), "replayed images: {:?}", seen.keys());
    assert!(seen.get("/pose/annotations").is_some_and(|m| m.len() >= 20));
}

/// Goals in a recording, and the frame ids missing between them.
fn goals_and_gaps(path: &Path) -> (usize, u64) {
    let rec = Recording::open(path).unwrap();
    let ids: Vec<u64> = rec.of_kind(TopicKind::Goals).map(|s| s.sample.meta().frame_id).collect();
    (ids.len(), ids.windows(2).map(|w| w[1] - w[0] - 1).sum())
}

/// `mimic launch` of the landmark source at 30 fps (no perception: a run whose goal count the
/// machine's load does not decide), recorded into `record`.
fn launch_landmarks(config: &Path, record: &Path, live: bool, envs: &[(&str, &str)]) -> (Proc, Option<String>) {
    let mut args = vec![
        "launch",
        "--config",
        config.to_str().unwrap(),
        "--source",
        LANDMARKS,
        "--rate-fps",
        "30",
        "--loop-count",
        "4",
        "--record",
        record.to_str().unwrap(),
    ];
    if live {
        args.extend(["--live-addr", "127.0.0.1:0"]);
    }
    let mut launch = Proc::spawn("mimic", &args, envs);
    let url = live.then(|| wait_for_url(&mut launch));
    (launch, url)
}

#[test]
fn a_client_that_never_reads_loses_its_own_messages_not_the_pipelines() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    // A short queue: the stalled client's socket and queue fill within the run.
    let live_toml = live_config(dir.path(), |t| {
        *t = t
            .replace("queue_messages = 512", "queue_messages = 64")
            .replace("period_ms = 1000", "period_ms = 250")
            .replace("wait_for_clients = 0", "wait_for_clients = 2")
    });
    let envs = [("MIMIC_LIVE_CONFIG", live_toml.to_str().unwrap())];

    // Without the viewer.
    let config = pipeline_config(dir.path(), &unique_domain("nolive"), |_| {});
    let alone = dir.path().join("alone.mcap");
    let (mut launch, _) = launch_landmarks(&config, &alone, false, &[]);
    assert!(launch.wait(Duration::from_secs(120)).success(), "{}", launch.log());

    // With it, a client that subscribes to everything and then never reads (its socket takes
    // 4 KiB), and one that reads the status only.
    let config = pipeline_config(dir.path(), &unique_domain("stalled"), |_| {});
    let watched = dir.path().join("watched.mcap");
    let (mut launch, url) = launch_landmarks(&config, &watched, true, &envs);
    let url = url.unwrap();
    let mut stalled = LiveClient::connect_with(&url, Some(4096)).unwrap();
    stalled.subscribe_all().unwrap();
    let mut watcher = LiveClient::connect(&url).unwrap();
    watcher.subscribe(&["/pipeline/status"]).unwrap();
    let statuses: Vec<Value> =
        read_to_end(&mut watcher).remove("/pipeline/status").unwrap_or_default().iter().map(json).collect();
    assert!(launch.wait(Duration::from_secs(120)).success(), "{}", launch.log());
    drop(stalled);

    let (goals_alone, gaps_alone) = goals_and_gaps(&alone);
    let (goals_watched, gaps_watched) = goals_and_gaps(&watched);
    let viewer: Vec<&Value> = statuses.iter().map(|s| &s["viewer"]).collect();
    assert!(
        goals_watched * 10 >= goals_alone * 9,
        "goals with a stalled viewer {goals_watched} (gaps {gaps_watched}), without {goals_alone} (gaps \
         {gaps_alone}); the viewer: {viewer:?}"
    );
    // The stalled client's drops are counted on the status channel; the watcher lost nothing.
    let last = statuses.last().expect("status messages");
    let clients = last["viewer"]["clients"].as_array().unwrap();
    assert_eq!(clients.len(), 2, "{last}");
    let dropped: Vec<u64> = clients.iter().map(|c| c["dropped"].as_u64().unwrap()).collect();
    let live_log: Vec<String> =
        launch.log().lines().filter(|l| l.contains("[       live]")).map(String::from).collect();
    assert!(
        dropped.iter().any(|&d| d > 0),
        "the stalled client dropped: {clients:?}; {} statuses; {live_log:#?}",
        statuses.len()
    );
    assert!(dropped.contains(&0), "the reading client dropped nothing: {clients:?}");
    assert_eq!(last["viewer"]["dropped_total"].as_u64().unwrap(), dropped.iter().sum::<u64>());
}

#[test]
fn a_client_that_leaves_and_comes_back_mid_run_gets_the_channels_again() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let config = pipeline_config(dir.path(), &unique_domain("reconnect"), |_| {});
    let (mut launch, url) = launch_live(&config, LANDMARKS, &["--rate-fps", "30", "--loop-count", "4"], &[]);
    let goal_ids = |client: &mut LiveClient, n: usize| -> Vec<u64> {
        let mut ids = Vec::new();
        while ids.len() < n {
            let m = client.next_message().unwrap().expect("the run is still going");
            ids.push(json(&m)["frame_id"].as_u64().unwrap());
        }
        ids
    };
    let mut first = LiveClient::connect_until(&url, Instant::now() + Duration::from_secs(10)).unwrap();
    first.subscribe(&["/goals"]).unwrap();
    let before = goal_ids(&mut first, 10);
    let channels = first.channels.clone();
    first.close();

    let mut second = LiveClient::connect(&url).unwrap();
    assert_eq!(second.channels, channels, "the same advertisement again");
    second.subscribe(&["/goals"]).unwrap();
    let after = goal_ids(&mut second, 10);
    assert!(after[0] > *before.last().unwrap(), "{before:?} then {after:?}");
    drop(second);
    assert!(launch.wait(Duration::from_secs(120)).success(), "{}", launch.log());
}

#[test]
fn the_viewer_alone_waits_for_a_pipeline_and_says_so_then_serves_it() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let domain = unique_domain("alone");
    let config = pipeline_config(dir.path(), &domain, |_| {});
    let live_toml = live_config(dir.path(), |t| {
        *t = t.replace("idle_warning_ms = 3000", "idle_warning_ms = 300").replace("period_ms = 1000", "period_ms = 200")
    });
    let mut viewer = Proc::spawn(
        "mimic-live",
        &["--config", config.to_str().unwrap(), "--addr", "127.0.0.1:0", "--live-config", live_toml.to_str().unwrap()],
        &[],
    );
    let url = wait_for_url(&mut viewer);
    let mut client = LiveClient::connect(&url).unwrap();
    client.subscribe(&["/pipeline/status", "/goals"]).unwrap();
    viewer.wait_for_log("no samples from a pipeline", Duration::from_secs(20));
    let waiting = loop {
        let m = client.next_message().unwrap().expect("the viewer keeps serving");
        let s = json(&m);
        if m.topic == "/pipeline/status" && s["pipeline"].as_str().unwrap().starts_with("waiting") {
            break s;
        }
    };
    assert_eq!(waiting["stages"]["reconstruct"]["total"], 0);
    assert!(client.texts.iter().any(|t| t["op"] == "status" && t["level"] == 1), "a warning: {:?}", client.texts);

    // A pipeline in the domain: its goals arrive, the warning goes.
    let mut launch = Proc::spawn(
        "mimic",
        &["launch", "--config", config.to_str().unwrap(), "--source", LANDMARKS, "--rate-fps", "60"],
        &[],
    );
    let mut goals = 0;
    while goals < 20 || !client.texts.iter().any(|t| t["op"] == "removeStatus") {
        let m = client.next_message().unwrap().expect("served");
        goals += (m.topic == "/goals") as usize;
    }
    assert!(launch.wait(Duration::from_secs(120)).success(), "{}", launch.log());
    assert!(viewer.is_running(), "the viewer outlives the pipeline");
    assert!(viewer.stop(Duration::from_secs(10)).success(), "{}", viewer.log());
}
