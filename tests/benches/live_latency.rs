//! What the live viewer costs the pipeline: capture -> goal latency of `mimic launch` on the
//! bundled gesture at 30 fps (recorded, read from the recording's goals) without the viewer,
//! with it and one reading client subscribed to every channel, and with it and one client that
//! never reads, the three alternating; plus the viewer's CPU per frame and bytes per second on
//! the wire at the default image settings (from its /pipeline/status).
//!
//! `cargo bench -p mimic-tests --bench live_latency` (release binaries; LIVE_BENCH_RUNS rounds,
//! default 3; LIVE_BENCH_LOOPS plays of the gesture per run, default 4).

use std::path::Path;
use std::time::{Duration, Instant};

use mimic_recorder::reader::Recording;
use mimic_recorder::TopicKind;
use mimic_tests::live_client::{wait_for_url, LiveClient};
use mimic_tests::{pipeline_config, unique_domain, Proc};

#[derive(Clone, Copy, PartialEq, Debug)]
enum Mode {
    NoViewer,
    ReadingClient,
    StalledClient,
}

struct Run {
    goals: usize,
    p50_ms: f64,
    p95_ms: f64,
    /// From the last busy status of a reading client: bytes per second and CPU ms per frame.
    bytes_per_s: Option<f64>,
    cpu_ms_per_frame: Option<f64>,
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn run(mode: Mode, dir: &Path, round: usize, loops: &str, live_toml: &Path) -> Run {
    let config = pipeline_config(dir, &unique_domain(&format!("bench{round}{mode:?}")), |_| {});
    let record = dir.join(format!("{mode:?}-{round}.mcap"));
    let mut args = vec![
        "launch",
        "--config",
        config.to_str().unwrap(),
        "--source",
        "samples/gesture",
        "--rate-fps",
        "30",
        "--loop-count",
        loops,
        "--record",
        record.to_str().unwrap(),
    ];
    if mode != Mode::NoViewer {
        args.extend(["--live-addr", "127.0.0.1:0"]);
    }
    // The viewer reports ready once its client has subscribed: every run covers the same frames.
    let mut launch = Proc::spawn("mimic", &args, &[("MIMIC_LIVE_CONFIG", live_toml.to_str().unwrap())]);
    let mut statuses = Vec::new();
    let mut _stalled = None;
    if mode != Mode::NoViewer {
        let url = wait_for_url(&mut launch);
        let mut client = LiveClient::connect_until(&url, Instant::now() + Duration::from_secs(10)).unwrap();
        client.subscribe_all().unwrap();
        if mode == Mode::ReadingClient {
            while let Some(m) = client.next_message().unwrap() {
                if m.topic == "/pipeline/status" {
                    statuses.push(serde_json::from_slice::<serde_json::Value>(&m.payload).unwrap());
                }
            }
        } else {
            _stalled = Some(client);
        }
    }
    assert!(launch.wait(Duration::from_secs(300)).success(), "{}", launch.log());
    let rec = Recording::open(&record).unwrap();
    let mut lat: Vec<f64> = rec
        .of_kind(TopicKind::Goals)
        .map(|s| {
            let m = s.sample.meta();
            (m.published_ns - m.capture_ns) as f64 / 1e6
        })
        .collect();
    lat.sort_by(f64::total_cmp);
    // Statuses while frames flowed (a rate needs the previous status too).
    let busy: Vec<&serde_json::Value> = statuses
        .iter()
        .filter(|s| {
            s["stages"]["capture"]["fps"].as_f64().unwrap_or(0.0) > 0.0 && s["viewer"]["bytes_per_s"].is_number()
        })
        .collect();
    let mean = |key: &str| {
        let v: Vec<f64> = busy.iter().filter_map(|s| s["viewer"][key].as_f64()).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    Run {
        goals: lat.len(),
        p50_ms: percentile(&lat, 0.5),
        p95_ms: percentile(&lat, 0.95),
        bytes_per_s: mean("bytes_per_s"),
        cpu_ms_per_frame: mean("cpu_ms_per_frame"),
    }
}

fn main() {
    let rounds: usize = std::env::var("LIVE_BENCH_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(3);
    let loops = std::env::var("LIVE_BENCH_LOOPS").unwrap_or_else(|_| "4".into());
    let dir = tempfile::tempdir().unwrap();
    let live_toml = dir.path().join("live.toml");
    let shipped = std::fs::read_to_string(mimic_tests::repo_root().join("config/live.toml")).unwrap();
    std::fs::write(&live_toml, shipped.replace("wait_for_clients = 0", "wait_for_clients = 1")).unwrap();
    mimic_tests::bin_dir();
    println!("mode              round  goals  capture->goal p50 ms  p95 ms  viewer bytes/s  viewer CPU ms/frame");
    let mut p50: Vec<(Mode, f64)> = Vec::new();
    for round in 0..rounds {
        for mode in [Mode::NoViewer, Mode::ReadingClient, Mode::StalledClient] {
            let r = run(mode, dir.path(), round, &loops, &live_toml);
            let opt = |v: Option<f64>, d: usize| v.map_or("-".to_string(), |v| format!("{v:.d$}"));
            println!(
                "{:<17} {round:>5}  {:>5}  {:>20.1}  {:>6.1}  {:>14}  {:>19}",
                format!("{mode:?}"),
                r.goals,
                r.p50_ms,
                r.p95_ms,
                opt(r.bytes_per_s, 0),
                opt(r.cpu_ms_per_frame, 2)
            );
            p50.push((mode, r.p50_ms));
        }
    }
    for mode in [Mode::ReadingClient, Mode::StalledClient] {
        let ratios: Vec<String> =
            (0..rounds).map(|round| format!("{:.2}", p50[round * 3 + mode as usize].1 / p50[round * 3].1)).collect();
        println!("p50 {mode:?} / NoViewer per round: {}", ratios.join(", "));
    }
}
