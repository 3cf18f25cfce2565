//! The bridge process (the binary's side): a Zenoh session, an export thread (iceoryx2
//! subscribers -> Zenoh publishers) and import threads (Zenoh subscribers -> iceoryx2
//! publishers), each with its own iceoryx2 node (ports stay on the thread that made them), each
//! running its loop of the library through a port made of those.

use std::sync::mpsc;
use std::time::Duration;

use anyhow::anyhow;
use mimic_bridge::header::{SampleType, SenderIdentity, LAYOUT_VERSION};
use mimic_bridge::session::{is_secret, zenoh_settings};
use mimic_bridge::{BridgeConfig, BridgeSummary};
use mimic_common::config::PipelineConfig;
use mimic_transport::{request_shutdown, shutdown_requested, Stage, StageEventKind, Transport};
use zenoh::sample::SampleKind;
use zenoh::Wait;

mod export;
mod import;

/// How long one blocking wait for the threads lasts at most (the shutdown latch is read between
/// waits).
const SLICE: Duration = Duration::from_millis(200);

/// A Zenoh error with what the bridge was doing.
pub(crate) fn zenoh_err(what: impl std::fmt::Display, e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("Zenoh: {what}: {e}")
}

/// Zenoh's configuration for `cfg`: its defaults with the file's settings applied.
pub(crate) fn zenoh_config(cfg: &BridgeConfig) -> anyhow::Result<zenoh::Config> {
    let mut config = zenoh::Config::default();
    for (key, value) in zenoh_settings(cfg)? {
        if let Err(e) = config.insert_json5(&key, &value) {
            let shown = if is_secret(&key) { "\"***\"" } else { value.as_str() };
            return Err(anyhow!("Zenoh rejected {key} = {shown}: {e}"));
        }
    }
    Ok(config)
}

/// Runs the bridge until SIGINT/SIGTERM (or an error), then drains what it holds and closes the
/// session (Zenoh writes its queued messages before it closes the links).
pub fn run(cfg: &BridgeConfig, pipeline: &PipelineConfig) -> anyhow::Result<BridgeSummary> {
    let identity = SenderIdentity::this_process();
    let zcfg = zenoh_config(cfg)?;
    let control_transport = Transport::open(pipeline, "bridge")?;
    let control = control_transport.control_publisher(Stage::Bridge)?;
    let session = zenoh::open(zcfg).wait().map_err(|e| zenoh_err("opening the session", e))?;
    tracing::info!(
        zid = %session.zid(),
        sender = format!("{:016x}", identity.id),
        listen = ?cfg.zenoh.listen,
        connect = ?cfg.zenoh.connect,
        "Zenoh session open"
    );
    let own_key = cfg.liveliness_key(LAYOUT_VERSION, identity.id);
    let _token = session
        .liveliness()
        .declare_token(own_key.clone())
        .wait()
        .map_err(|e| zenoh_err("declaring the liveliness token", e))?;
    let _peers = session
        .liveliness()
        .declare_subscriber(cfg.liveliness_pattern())
        .history(true)
        .callback(move |sample| {
            let key = sample.key_expr().as_str();
            if key != own_key {
                report_peer(key, sample.kind());
            }
        })
        .wait()
        .map_err(|e| zenoh_err("watching for peer bridges", e))?;

    let (ready_tx, ready_rx) = mpsc::channel::<&'static str>();
    let mut threads = Vec::new();
    // Frames (a JPEG decode each, milliseconds) are imported on a thread of their own, so that
    // goals and state never wait behind a decode.
    let (frames, samples): (Vec<SampleType>, Vec<SampleType>) =
        cfg.imports().into_iter().partition(|t| *t == SampleType::Frame);
    for (name, node, types) in [("import", "bridge-import", samples), ("import-frames", "bridge-import-frames", frames)]
    {
        if types.is_empty() {
            continue;
        }
        let (cfg, pipeline, session, ready) = (cfg.clone(), pipeline.clone(), session.clone(), ready_tx.clone());
        threads.push((
            name,
            std::thread::Builder::new()
                .name(name.into())
                .spawn(move || guarded(import::run(&cfg, &pipeline, &session, &types, node, &ready)))
                .map_err(|e| anyhow!("starting the {name} thread: {e}"))?,
        ));
    }
    if !cfg.exports().is_empty() {
        let (cfg, pipeline, session, ready) = (cfg.clone(), pipeline.clone(), session.clone(), ready_tx.clone());
        threads.push((
            "export",
            std::thread::Builder::new()
                .name("export".into())
                .spawn(move || guarded(export::run(&cfg, &pipeline, &session, identity, &ready)))
                .map_err(|e| anyhow!("starting the export thread: {e}"))?,
        ));
    }
    drop(ready_tx);
    // Ready once every thread has its ports (and the export side its peer, if asked to wait).
    let mut waiting = threads.len();
    while waiting > 0 && !shutdown_requested() {
        match ready_rx.recv_timeout(SLICE) {
            Ok(which) => {
                tracing::debug!(thread = which, "ready");
                waiting -= 1;
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            // A thread ended before it was ready: its error is reported below.
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
    }
    if waiting == 0 {
        control.send(StageEventKind::Ready, 0)?;
        tracing::info!(export = ?cfg.export, import = ?cfg.import, key_prefix = %cfg.zenoh.key_prefix, domain = %pipeline.ipc.domain, "bridge ready");
    }

    let mut summary = BridgeSummary::default();
    let mut first_error = None;
    for (name, handle) in threads {
        let result = handle.join().unwrap_or_else(|_| Err(anyhow!("the {name} thread panicked")));
        match result {
            Ok(part) => summary.merge(part),
            Err(e) => {
                // The other thread stops too: one bridge, one fate.
                request_shutdown();
                first_error.get_or_insert(e);
            }
        }
    }
    if let Err(e) = session.close().wait() {
        tracing::warn!("closing the Zenoh session: {e}");
    }
    match first_error {
        Some(e) => Err(e),
        None => Ok(summary),
    }
}

/// A thread's result; an error also stops the other thread.
fn guarded(r: anyhow::Result<BridgeSummary>) -> anyhow::Result<BridgeSummary> {
    if r.is_err() {
        request_shutdown();
    }
    r
}

/// Logs a peer bridge appearing or going, by its liveliness key
/// (`<prefix>/bridges/layout<version>/<sender id>`).
fn report_peer(key: &str, kind: SampleKind) {
    let mut parts = key.rsplit('/');
    let sender = parts.next().unwrap_or("?");
    let layout = parts.next().and_then(|l| l.strip_prefix("layout")).and_then(|v| v.parse::<u16>().ok());
    match (kind, layout) {
        (SampleKind::Put, Some(v)) if v != LAYOUT_VERSION => tracing::error!(
            peer = sender,
            "peer bridge connected, but its samples have layout version {v} and this bridge's have layout version \
             {LAYOUT_VERSION}: everything it sends is refused; run the same mimic version on both hosts"
        ),
        (SampleKind::Put, _) => tracing::info!(peer = sender, "peer bridge connected"),
        (SampleKind::Delete, _) => tracing::warn!(peer = sender, "peer bridge gone (stopped, or the link is down)"),
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use mimic_common::config::parse_toml;

    use super::*;

    #[test]
    fn zenoh_takes_the_settings_explicit_endpoints_and_no_scouting() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/bridge-robot.toml");
        let cfg: BridgeConfig = parse_toml(&std::fs::read_to_string(&path).unwrap(), &path).unwrap();
        let z = zenoh_config(&cfg).unwrap();
        assert_eq!(z.get_json("mode").unwrap(), "\"peer\"");
        assert_eq!(z.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(z.get_json("scouting/gossip/enabled").unwrap(), "false");
        assert!(z.get_json("listen/endpoints").unwrap().contains("tcp/127.0.0.1:7447"));
        let connect = z.get_json("connect/endpoints").unwrap();
        assert!(!connect.contains("tcp/"), "{connect}");
    }
}
