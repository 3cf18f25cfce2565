//! What the bridge costs over loopback: two real `mimic-bridge` processes carry samples from
//! domain A to domain B over tcp/127.0.0.1; this process publishes in A and receives both in A
//! (the direct iceoryx2 hop, the same publishes) and in B (through both bridges), so the added
//! latency is measured side by side in one run.
//!
//! Per scenario: latency p50/p99 direct and bridged (stamped just before the publish in A ->
//! received here; one host, one clock) and their difference; the bridges' CPU per sample, the
//! sender's and the receiver's (/proc/PID/task/*/schedstat, less what each burns idle, measured
//! over 2 s before the scenario); the bytes per second on the TCP connection from the sending
//! bridge (`ss`'s bytes_sent for it: Zenoh's framing included, TCP/IP headers not) beside the
//! messages' own bytes (bridge header + sample).
//!
//! `cargo bench -p mimic-bridge --bench hop [-- --seconds S]` (default 20 s per scenario).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use mimic_common::clock::monotonic_ns;
use mimic_common::config::PipelineConfig;
use mimic_common::{FrameHeader, HandLandmarks, MotorGoals, PixelFormat, PoseLandmarks};
use mimic_transport::{self as transport, Transport, Waiter};

struct Scenario {
    name: &'static str,
    topics: &'static [&'static str],
    rate_hz: f64,
}

const SCENARIOS: [Scenario; 4] = [
    Scenario { name: "goals only, 30 Hz", topics: &["goals"], rate_hz: 30.0 },
    Scenario { name: "goals, 200 Hz", topics: &["goals"], rate_hz: 200.0 },
    Scenario { name: "landmarks (pose + hands), 30 Hz", topics: &["pose", "hands"], rate_hz: 30.0 },
    Scenario { name: "goals + frames (source JPEGs 1280x720), 30 Hz", topics: &["goals", "frames"], rate_hz: 30.0 },
];

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn pipeline(dir: &Path, domain: &str) -> (PathBuf, PipelineConfig) {
    let text = std::fs::read_to_string(repo_root().join("config/pipeline.toml")).unwrap();
    let text = text.replace("domain = \"mimic\"", &format!("domain = \"{domain}\""));
    let path = dir.join(format!("{domain}.toml"));
    std::fs::write(&path, text).unwrap();
    let cfg = PipelineConfig::load_with_overrides(Some(&path), None).unwrap();
    (path, cfg)
}

fn bridge_config(dir: &Path, name: &str, port: u16, export: &[&str], import: &[&str], listen: bool) -> PathBuf {
    let list = |l: &[&str]| format!("[{}]", l.iter().map(|t| format!("\"{t}\"")).collect::<Vec<_>>().join(", "));
    let endpoint = format!("[\"tcp/127.0.0.1:{port}\"]");
    let text = format!(
        r#"export = {}
import = {}
max_age_ms = 500
[zenoh]
mode = "peer"
listen = {}
connect = {}
key_prefix = "bench{}"
wait_for_peer_ms = {}
allow_unauthenticated = false
[zenoh.auth]
user = ""
password_file = ""
dictionary_file = ""
[zenoh.tls]
root_ca_certificate = ""
listen_certificate = ""
listen_private_key = ""
connect_certificate = ""
connect_private_key = ""
enable_mtls = false
[frames]
jpeg_quality = 80
max_fps = 0.0
"#,
        list(export),
        list(import),
        if listen { endpoint.clone() } else { "[]".into() },
        if listen { "[]".into() } else { endpoint },
        std::process::id(),
        if listen { 0 } else { 10000 },
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn spawn_bridge(pipeline: &Path, bridge: &Path) -> Child {
    let mut child = Command::new(env!("CARGO_BIN_EXE_mimic-bridge"))
        .arg("--config")
        .arg(pipeline)
        .arg("--bridge-config")
        .arg(bridge)
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Ready when it says so (bounded).
    use std::io::BufRead;
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr).lines().map_while(|l| l.ok()) {
            if line.contains("bridge ready") {
                let _ = tx.send(());
            }
            if line.contains("ERROR") || line.contains("WARN") {
                eprintln!("[bridge] {line}");
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(60)).expect("bridge ready");
    child
}

/// CPU time of every thread of `pid`, ns.
fn cpu_ns(pid: u32) -> u64 {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else { return 0 };
    tasks
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .sum()
}

/// Bytes sent so far on the established TCP connection to 127.0.0.1:`port` (the sending
/// bridge connects to the receiving one), from `ss -ti`.
fn tcp_bytes_sent(port: u16) -> u64 {
    let out = Command::new("ss")
        .args(["-tinH", "state", "established", "dst", &format!("127.0.0.1:{port}")])
        .output()
        .expect("ss (iproute2) for the byte counts");
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .filter_map(|w| w.strip_prefix("bytes_sent:")?.parse::<u64>().ok())
        .sum()
}

fn percentile(v: &mut [u64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_unstable();
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1] as f64 / 1e3
}

/// The bundled gesture's frames as the frame topic carries them: RGB pixels, then the JPEG.
fn gesture_frames() -> Vec<(u32, u32, Vec<u8>, u32)> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(repo_root().join("samples/gesture"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "jpg"))
        .collect();
    files.sort();
    files
        .iter()
        .take(10)
        .map(|f| {
            let jpeg = std::fs::read(f).unwrap();
            let (w, h, payload) = mimic_bridge::wire::decode_jpeg_payload(&jpeg, 64 << 20).unwrap();
            (w, h, payload, jpeg.len() as u32)
        })
        .collect()
}

fn publisher_thread(
    cfg: PipelineConfig,
    topics: Vec<&'static str>,
    rate_hz: f64,
    seconds: f64,
) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let t = Transport::open(&cfg, "bench-pub").unwrap();
        let goals = t.sample_publisher::<MotorGoals>(&cfg.topics.goals).unwrap();
        let pose = t.sample_publisher::<PoseLandmarks>(&cfg.topics.pose).unwrap();
        let hands = t.sample_publisher::<HandLandmarks>(&cfg.topics.hands).unwrap();
        let frames = topics
            .contains(&"frames")
            .then(|| (t.frame_publisher(cfg.capture.max_frame_bytes).unwrap(), gesture_frames()));
        std::thread::sleep(Duration::from_millis(500)); // subscribers attach
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let start = Instant::now();
        let mut sent = 0u64;
        while start.elapsed().as_secs_f64() < seconds && !transport::shutdown_requested() {
            let due = start + period * sent as u32;
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            let meta = mimic_common::SampleMeta { frame_id: sent, capture_ns: monotonic_ns(), ..Default::default() };
            if let Some((fp, images)) = &frames {
                let (w, h, payload, jpeg_len) = &images[sent as usize % images.len()];
                let header = FrameHeader {
                    frame_id: sent,
                    capture_ns: meta.capture_ns,
                    width: *w,
                    height: *h,
                    stride: w * 3,
                    pixel_format: PixelFormat::Rgb8 as u32,
                    source_jpeg_len: *jpeg_len,
                    ..FrameHeader::default()
                };
                fp.publish_copy(header, payload).unwrap();
            }
            if topics.contains(&"goals") {
                goals.publish(&MotorGoals { meta, ..MotorGoals::default() }).unwrap();
            }
            if topics.contains(&"pose") {
                pose.publish(&PoseLandmarks { meta, person_present: 1, ..PoseLandmarks::default() }).unwrap();
            }
            if topics.contains(&"hands") {
                hands.publish(&HandLandmarks { meta, hand_count: 2, ..HandLandmarks::default() }).unwrap();
            }
            sent += 1;
        }
        std::thread::sleep(Duration::from_millis(500)); // the last ones arrive
        sent
    })
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seconds: f64 =
        args.iter().position(|a| a == "--seconds").and_then(|i| args.get(i + 1)?.parse().ok()).unwrap_or(20.0);
    mimic_transport::service::init_logging();
    let tmp = tempfile::tempdir().unwrap();
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines().find_map(|l| l.strip_prefix("model name")?.split(':').nth(1).map(|m| m.trim().to_string()))
        })
        .unwrap_or_default();
    println!("CPU: {cpu}; {seconds} s per scenario; latency in us, publish in A -> receive here");
    println!(
        "{:<52} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>6} {:>6} {:>5} {:>10} {:>10}",
        "scenario (topic)",
        "count",
        "dir p50",
        "dir p99",
        "brg p50",
        "brg p99",
        "add p50",
        "add p99",
        "tx us",
        "rx us",
        "lost",
        "tcp B/s",
        "msg B/s"
    );
    println!("(dir: the direct iceoryx2 hop, brg: through both bridges, add: brg - dir; tx us, rx us: the");
    println!(" sending and the receiving bridge's CPU per sample, idle cost removed; tcp B/s: bytes on the");
    println!(" connection, msg B/s: the messages' own bytes)");
    for (i, sc) in SCENARIOS.iter().enumerate() {
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let (pa, ca) = pipeline(tmp.path(), &format!("bh{}a{i}", std::process::id()));
        let (pb, cb) = pipeline(tmp.path(), &format!("bh{}b{i}", std::process::id()));
        let receiver = spawn_bridge(&pb, &bridge_config(tmp.path(), &format!("rx{i}"), port, &[], sc.topics, true));
        let sender = spawn_bridge(&pa, &bridge_config(tmp.path(), &format!("tx{i}"), port, sc.topics, &[], false));

        let ta = Transport::open(&ca, "bench-direct").unwrap();
        let tb = Transport::open(&cb, "bench-bridged").unwrap();
        let q = 256;
        let direct_goals = ta.sample_subscriber::<MotorGoals>(&ca.topics.goals, q).unwrap();
        let direct_pose = ta.sample_subscriber::<PoseLandmarks>(&ca.topics.pose, q).unwrap();
        let direct_hands = ta.sample_subscriber::<HandLandmarks>(&ca.topics.hands, q).unwrap();
        let bridged_goals = tb.sample_subscriber::<MotorGoals>(&cb.topics.goals, q).unwrap();
        let bridged_pose = tb.sample_subscriber::<PoseLandmarks>(&cb.topics.pose, q).unwrap();
        let bridged_hands = tb.sample_subscriber::<HandLandmarks>(&cb.topics.hands, q).unwrap();
        let bridged_frames = tb.frame_subscriber(4).unwrap();
        let direct_frames = ta.frame_subscriber(4).unwrap();
        let waiter = Waiter::new().unwrap();
        let _g = [
            waiter.attach(direct_goals.listener()).unwrap(),
            waiter.attach(direct_pose.listener()).unwrap(),
            waiter.attach(direct_hands.listener()).unwrap(),
            waiter.attach(bridged_goals.listener()).unwrap(),
            waiter.attach(bridged_pose.listener()).unwrap(),
            waiter.attach(bridged_hands.listener()).unwrap(),
            waiter.attach(bridged_frames.listener()).unwrap(),
            waiter.attach(direct_frames.listener()).unwrap(),
        ];
        // What each bridge burns with nothing to carry (Zenoh's keep-alives, our waits).
        let idle = Duration::from_secs(2);
        let (tx0, rx0) = (cpu_ns(sender.id()), cpu_ns(receiver.id()));
        std::thread::sleep(idle);
        let idle_ns_per_s = |before: u64, pid: u32| (cpu_ns(pid) - before) as f64 / idle.as_secs_f64();
        let (tx_idle, rx_idle) = (idle_ns_per_s(tx0, sender.id()), idle_ns_per_s(rx0, receiver.id()));
        let (tx0, rx0, bytes0) = (cpu_ns(sender.id()), cpu_ns(receiver.id()), tcp_bytes_sent(port));
        let t0 = Instant::now();
        let publishing = publisher_thread(ca.clone(), sc.topics.to_vec(), sc.rate_hz, seconds);
        let mut lat: std::collections::BTreeMap<(&str, bool), Vec<u64>> = Default::default();
        let mut frame_bytes = 0u64;
        let deadline = Instant::now() + Duration::from_secs_f64(seconds + 5.0);
        while Instant::now() < deadline && !(publishing.is_finished() && t0.elapsed().as_secs_f64() > seconds + 1.0) {
            let _ = waiter.wait(Duration::from_millis(100)).unwrap();
            let now = || monotonic_ns();
            macro_rules! take {
                ($sub:expr, $name:expr, $bridged:expr) => {
                    $sub.clear_notifications().unwrap();
                    while let Some(s) = $sub.receive().unwrap() {
                        // Bridged samples carry the sender's capture stamp (one host: exact);
                        // the publish stamp is the local bridge's, so latency is from capture.
                        lat.entry(($name, $bridged)).or_default().push(now() - s.meta.capture_ns);
                    }
                };
            }
            take!(direct_goals, "goals", false);
            take!(direct_pose, "pose", false);
            take!(direct_hands, "hands", false);
            take!(bridged_goals, "goals", true);
            take!(bridged_pose, "pose", true);
            take!(bridged_hands, "hands", true);
            for (sub, bridged) in [(&direct_frames, false), (&bridged_frames, true)] {
                sub.clear_notifications().unwrap();
                while let Some(f) = sub.receive().unwrap() {
                    lat.entry(("frames", bridged)).or_default().push(now() - f.user_header().capture_ns);
                    frame_bytes += bridged as u64 * f.user_header().source_jpeg_len as u64;
                }
            }
        }
        let sent = publishing.join().unwrap();
        let elapsed = t0.elapsed().as_secs_f64();
        let (tx1, rx1, bytes1) = (cpu_ns(sender.id()), cpu_ns(receiver.id()), tcp_bytes_sent(port));
        let samples = (sent * sc.topics.len() as u64).max(1) as f64;
        let per_sample_us = |busy: u64, idle_per_s: f64| (busy as f64 - idle_per_s * elapsed).max(0.0) / 1e3 / samples;
        let (tx_us, rx_us) = (per_sample_us(tx1 - tx0, tx_idle), per_sample_us(rx1 - rx0, rx_idle));
        let bytes_per_s = (bytes1 - bytes0) as f64 / elapsed;
        // The messages' own bytes: header + sample (frames: + frame header + JPEG).
        let size = |t: &str| match t {
            "goals" => std::mem::size_of::<MotorGoals>(),
            "pose" => std::mem::size_of::<PoseLandmarks>(),
            "hands" => std::mem::size_of::<HandLandmarks>(),
            _ => std::mem::size_of::<FrameHeader>(),
        } as u64
            + mimic_bridge::header::HEADER_LEN as u64;
        let message_bytes: u64 = sc.topics.iter().map(|t| size(t) * sent).sum::<u64>() + frame_bytes;
        for topic in sc.topics {
            let mut direct = lat.remove(&(*topic, false)).unwrap_or_default();
            let mut bridged = lat.remove(&(*topic, true)).unwrap_or_default();
            let (d50, d99) = (percentile(&mut direct, 0.5), percentile(&mut direct, 0.99));
            let (b50, b99) = (percentile(&mut bridged, 0.5), percentile(&mut bridged, 0.99));
            println!(
                "{:<52} {:>6} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>6.1} {:>6.1} {:>5} {:>10.0} {:>10.0}",
                format!("{} ({topic})", sc.name),
                bridged.len(),
                d50,
                d99,
                b50,
                b99,
                b50 - d50,
                b99 - d99,
                tx_us,
                rx_us,
                sent as i64 - bridged.len() as i64,
                bytes_per_s,
                message_bytes as f64 / elapsed
            );
        }
        for mut child in [sender, receiver] {
            // SAFETY: kill(2) on our own child.
            unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
            let _ = child.wait();
        }
    }
}
