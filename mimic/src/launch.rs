//! The launcher behind `mimic launch`: starts the pipeline's service processes, prefixes their
//! logs, waits until each reports ready, starts the source, and with a finite source stops
//! everything once the stages have drained (the recording is then complete). A service that dies
//! is reported and stops the whole pipeline (nothing is restarted silently); Ctrl-C stops all.
//! It belongs to the command line: it knows every service binary and their flags, and no stage
//! library needs it. [`LiveProcess`] starts the live viewer beside a command that has no launch
//! of its own (`mimic replay --live`).
//!
//! Before anything starts, [`check_before_start`] checks what a service would otherwise only
//! find after every other one is up (motors included): the service binaries, the source (a file
//! that exists, images that can be read, a video that probes, a camera that is there, listing
//! the ones that are), each started stage's config and models, the recording's folder, the
//! serial port of a real bus, the bridge's config, the live viewer's address, and that no
//! pipeline already runs in the domain.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crate::watch::{RunSummary, RunWatch};
use anyhow::{bail, Context, Result};
use mimic_common::config::PipelineConfig;
use mimic_common::{HandLandmarks, MotorGoals, PoseLandmarks};
use mimic_transport::{Stage, StageEventKind, Transport};

#[derive(Debug, Clone)]
pub struct LaunchOptions {
    pub config_path: PathBuf,
    pub cfg: PipelineConfig,
    /// Capture source (overrides capture.source).
    pub source: Option<String>,
    /// Record the session into this file (starts the recorder).
    pub record: Option<PathBuf>,
    /// Start only these stages (default: all that the source needs).
    pub only: Option<Vec<Stage>>,
    /// Folder of the service binaries.
    pub bin_dir: PathBuf,
    /// Extra arguments for capture (e.g. `--rate-fps 30`).
    pub capture_args: Vec<String>,
    /// Extra arguments for motors (e.g. `--port /dev/ttyUSB0`).
    pub motors_args: Vec<String>,
    /// Extra arguments for reconstruct (e.g. `--nico-config FILE`).
    pub reconstruct_args: Vec<String>,
    /// Record frames losslessly.
    pub raw_images: bool,
    /// Serve the topics live to Foxglove on this `HOST:PORT` (starts `mimic-live`).
    pub live: Option<String>,
    /// Start `mimic-bridge` with this bridge config (topics to and from another host).
    pub bridge: Option<PathBuf>,
    /// `--strict`: an unreadable image of the source fails the checks (capture gets the flag
    /// in `capture_args`).
    pub strict: bool,
}

/// The address the live viewer serves on: `--live-addr` (checked), else with `--live` the
/// default `127.0.0.1:8765`; None without either.
pub fn live_addr(live: bool, live_addr: Option<&str>) -> Result<Option<String>> {
    Ok(match (live, live_addr) {
        (_, Some(addr)) => Some(mimic_live::parse_addr(addr)?.to_string()),
        (true, None) => Some(mimic_live::DEFAULT_ADDR.to_string()),
        (false, None) => None,
    })
}

/// The folder of the service binaries: beside the running executable (target/<profile>/), or
/// its parent when the executable is a test in target/<profile>/deps/.
pub fn default_bin_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the mimic executable")?;
    let dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    for candidate in [dir.clone(), dir.parent().map(Path::to_path_buf).unwrap_or_default()] {
        if candidate.join("mimic-capture").is_file() {
            return Ok(candidate);
        }
    }
    Ok(dir)
}

/// Whether a source name is a landmark file (then capture publishes landmarks in place of the
/// pose and hands stages).
pub fn is_landmark_source(source: &str) -> bool {
    source.ends_with(".jsonl") || source.ends_with(".ndjson")
}

/// The stages a launch starts, in start order (consumers first, the source last); the bridge,
/// when asked for, with the consumers whatever `only` says.
pub fn plan(source: &str, only: Option<&[Stage]>, record: bool, bridge: bool) -> Vec<Stage> {
    let mut stages = vec![];
    if record {
        stages.push(Stage::Recorder);
    }
    stages.push(Stage::Motors);
    stages.push(Stage::Reconstruct);
    if !is_landmark_source(source) {
        stages.push(Stage::Pose);
        stages.push(Stage::Hands);
    }
    stages.push(Stage::Capture);
    let mut stages: Vec<Stage> = match only {
        Some(only) => stages.into_iter().filter(|s| only.contains(s)).collect(),
        None => stages,
    };
    if bridge {
        let at = stages.iter().position(|s| *s == Stage::Capture).unwrap_or(stages.len());
        stages.insert(at, Stage::Bridge);
    }
    stages
}

// ---------------------------------------------------------------------------------------------
// Checks before anything starts

/// Everything a launch needs that can be checked without starting a process; the first
/// problem found is the error, worded as what is wrong and what to do.
pub fn check_before_start(opts: &LaunchOptions, source: &str, stages: &[Stage]) -> Result<()> {
    check_binaries(&opts.bin_dir, stages)?;
    if stages.contains(&Stage::Capture) {
        check_source(source, opts.strict, opts.cfg.ipc.every_frame)?;
    }
    check_stage_configs(opts, stages)?;
    if let Some(path) = &opts.record {
        check_record_path(path)?;
    }
    if let Some(bridge) = &opts.bridge {
        check_bridge_config(opts, bridge)?;
    }
    if let Some(addr) = &opts.live {
        check_live_addr(addr)?;
    }
    check_domain_free(&opts.cfg.ipc.domain, stages)
}

/// The live viewer's address must be free to listen on (a second viewer, or another program,
/// would otherwise only fail once every stage is up).
fn check_live_addr(addr: &str) -> Result<()> {
    match std::net::TcpListener::bind(addr) {
        Ok(_) => Ok(()),
        Err(e) => bail!(
            "--live-addr {addr}: cannot listen there ({e}); another viewer or program may hold it: stop it, or pass \
             --live-addr with another port"
        ),
    }
}

fn check_binaries(bin_dir: &Path, stages: &[Stage]) -> Result<()> {
    let missing: Vec<String> = stages.iter().map(|s| binary_name(*s)).filter(|b| !bin_dir.join(b).is_file()).collect();
    if !missing.is_empty() {
        bail!(
            "{} not found in {} (build the services: `cargo build --bins`, or point --bin-dir at them)",
            missing.join(", "),
            bin_dir.display()
        );
    }
    Ok(())
}

/// What `--source` (or `capture.source`) names must be there and readable, and a file when
/// every frame is asked for.
fn check_source(source: &str, strict: bool, every_frame: bool) -> Result<()> {
    use mimic_capture::{parse_source, resolve_source_name, CaptureError, SourceSpec};
    const KINDS: &str =
        "give camera:N, a video file, an image folder, a glob such as 'dir/*.jpg', or a landmark .jsonl";
    let spec = match parse_source(&resolve_source_name(source)) {
        Ok(spec) => spec,
        Err(CaptureError::NotFound(_)) => bail!("--source {source}: no such file, folder or glob match ({KINDS})"),
        Err(e) => bail!("--source {source}: {} ({KINDS})", e.reason()),
    };
    match spec {
        SourceSpec::Camera { .. } if every_frame => bail!(
            "--every-frame needs a file source (a video, an image folder or glob): a camera cannot \
             wait for a slow stage; {source} runs with the newest-frame policy without --every-frame"
        ),
        SourceSpec::Camera { index } => {
            let cameras = mimic_capture::camera_names().map_err(|e| anyhow::anyhow!("--source {source}: {e}"))?;
            let name = format!("camera:{index}");
            if cameras.is_empty() {
                bail!(
                    "--source {source}: no camera found on this machine (none under /dev/video*); plug one in, or give \
                     a video file or an image folder as --source"
                );
            }
            if !cameras.iter().any(|c| c.split(' ').next() == Some(name.as_str())) {
                bail!("--source {source}: no such camera; the cameras on this machine: {}", cameras.join(", "));
            }
        }
        SourceSpec::Images(paths) => {
            let unreadable = mimic_capture::unreadable_images(&paths);
            let first = unreadable.first();
            if let Some(bad) = first.filter(|_| strict || unreadable.len() == paths.len()) {
                bail!(
                    "--source {source}: {} of {} images cannot be read; the first, {}: {}{}",
                    unreadable.len(),
                    paths.len(),
                    bad.path,
                    bad.reason,
                    if strict { " (without --strict, unreadable images are skipped with a warning)" } else { "" }
                );
            }
        }
        SourceSpec::Video(path) => {
            mimic_capture::probe_video(&path).map_err(|e| anyhow::anyhow!("--source {source}: {}", e.reason()))?;
        }
        SourceSpec::Landmarks(path) => {
            mimic_capture::LandmarkSource::open(&path).map_err(|e| anyhow::anyhow!("--source {source}: {e}"))?;
        }
    }
    Ok(())
}

/// Each started stage's settings load and validate (the error names the file and the field),
/// and the perception stages' models are there; a real servo bus's serial port exists (the
/// NICO and motors configs the stages get: `--nico-config`, `--motors-config`; `--robot` is
/// checked where it is parsed).
fn check_stage_configs(opts: &LaunchOptions, stages: &[Stage]) -> Result<()> {
    if stages.contains(&Stage::Pose) {
        let pose = mimic_pose::PoseConfig::load_default()?;
        mimic_pose::models::landmark_model_bytes(&pose).context("the pose stage's models")?;
    }
    if stages.contains(&Stage::Hands) {
        let hands = mimic_hands::HandsConfig::load_default()?;
        mimic_hands::models::landmark_model_bytes(&hands).context("the hands stage's models")?;
    }
    if stages.contains(&Stage::Reconstruct) {
        mimic_reconstruct::ReconstructConfig::load_default()?;
    }
    if !stages.contains(&Stage::Motors) || flag_value(&opts.motors_args, "--port").is_some() {
        return Ok(());
    }
    let motors = match flag_value(&opts.motors_args, "--motors-config") {
        Some(path) => mimic_motors::MotorsConfig::load(Path::new(path))?,
        None => mimic_motors::MotorsConfig::load_default()?,
    };
    if motors.simulate {
        return Ok(());
    }
    let nico_path = flag_value(&opts.motors_args, "--nico-config")
        .map(PathBuf::from)
        .unwrap_or_else(mimic_nico::NicoConfig::in_effect_path);
    let port = mimic_nico::NicoConfig::load(&nico_path)?.bus.port;
    if !Path::new(&port).exists() {
        bail!(
            "the servo bus {port} (bus.port of {}) does not exist; {}; or pass --robot PORT, start `mimic servo-sim \
             --link {port}`, or set simulate = true in the motors config",
            nico_path.display(),
            serial_ports_found()
        );
    }
    Ok(())
}

/// The value after `flag` in a service's argument list.
fn flag_value<'a>(args: &'a [String], flag: &str) -> Option<&'a str> {
    args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1)).map(String::as_str)
}

/// The serial ports on this machine, for a message about one that is not there.
pub fn serial_ports_found() -> String {
    let ports = mimic_motors::bus::serial_ports();
    if ports.is_empty() {
        "no serial port found on this machine (is NICO's USB cable plugged in?)".to_string()
    } else {
        format!("the serial ports on this machine: {}", ports.join(", "))
    }
}

fn check_record_path(path: &Path) -> Result<()> {
    if path.is_dir() {
        bail!(
            "--record {}: is a folder; give a file name, e.g. {}",
            path.display(),
            path.join("session.mcap").display()
        );
    }
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !dir.is_dir() {
        bail!("--record {}: the folder {} does not exist (create it first)", path.display(), dir.display());
    }
    Ok(())
}

/// A second pipeline in a domain would share its topics (and fail on their publisher limits
/// after taking the first one's frames): the processes of the domain that would collide with
/// the stages about to start are an error. Consumers that sit beside any pipeline (the live
/// viewer alone, `mimic record` when this launch records nothing) are not.
fn check_domain_free(domain: &str, stages: &[Stage]) -> Result<()> {
    let nodes = mimic_transport::live_nodes(domain).context("listing the processes in the domain")?;
    let colliding: Vec<String> = nodes.iter().filter(|n| collides(&n.name, stages)).map(ToString::to_string).collect();
    if !colliding.is_empty() {
        bail!(
            "a pipeline is already running in domain {domain:?} ({}); stop it first (Ctrl-C in its terminal), or \
             run this one beside it with --domain OTHER_NAME",
            colliding.join(", ")
        );
    }
    Ok(())
}

/// Whether a running process (by its node's name) collides with a launch of `stages`: another
/// launcher, a process of a stage this launch starts, or a replay (it publishes the stages'
/// topics) when this launch starts a stage that publishes.
fn collides(node: &str, stages: &[Stage]) -> bool {
    let publishes = stages.iter().any(|s| !matches!(s, Stage::Recorder | Stage::Live));
    match node {
        "launch" => true,
        "replay" => publishes,
        // A viewer only subscribes (a second one on the same address is --live-addr's check).
        "live" => false,
        n if n.starts_with("bridge") => stages.contains(&Stage::Bridge),
        n => stages.iter().any(|s| s.name() == n),
    }
}

// ---------------------------------------------------------------------------------------------
// Running the services

struct Service {
    stage: Stage,
    child: Child,
    exited: Option<ExitStatus>,
}

fn binary_name(stage: Stage) -> String {
    format!("mimic-{}", stage.name())
}

fn spawn(stage: Stage, opts: &LaunchOptions, source: &str) -> Result<Service> {
    let bin = opts.bin_dir.join(binary_name(stage));
    let mut cmd = Command::new(&bin);
    cmd.arg("--config").arg(&opts.config_path).arg("--domain").arg(&opts.cfg.ipc.domain);
    cmd.env(mimic_common::config::DOMAIN_ENV, &opts.cfg.ipc.domain);
    if opts.cfg.ipc.every_frame {
        cmd.arg("--every-frame");
    }
    // The services' logs are relayed to this process's stderr: coloured only if it is.
    if mimic_transport::service::stderr_colour() {
        cmd.env(mimic_transport::service::FORCE_COLOUR_ENV, "1");
    } else {
        cmd.env_remove(mimic_transport::service::FORCE_COLOUR_ENV);
    }
    match stage {
        Stage::Capture => {
            cmd.arg("--source").arg(source);
            cmd.args(&opts.capture_args);
        }
        Stage::Live => {
            if let Some(addr) = &opts.live {
                cmd.arg("--addr").arg(addr);
            }
        }
        Stage::Bridge => {
            if let Some(path) = &opts.bridge {
                cmd.arg("--bridge-config").arg(path);
            }
        }
        Stage::Motors => {
            cmd.args(&opts.motors_args);
        }
        Stage::Reconstruct => {
            cmd.args(&opts.reconstruct_args);
        }
        Stage::Recorder => {
            if let Some(path) = &opts.record {
                cmd.arg("--output").arg(path);
            }
            if opts.raw_images {
                cmd.arg("--raw-images");
            }
        }
        _ => {}
    }
    cmd.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut child = cmd.spawn().with_context(|| format!("starting {}", bin.display()))?;
    let name = stage.name();
    for stream in [
        child.stdout.take().map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
        child.stderr.take().map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
    ]
    .into_iter()
    .flatten()
    {
        std::thread::spawn(move || {
            for line in BufReader::new(stream).lines().map_while(|l| l.ok()) {
                let _ = writeln!(std::io::stderr().lock(), "[{name:>11}] {line}");
            }
        });
    }
    Ok(Service { stage, child, exited: None })
}

/// Has `mimic-bridge --check` validate the bridge config (its endpoints and authentication rule)
/// before any stage starts, so that a refused file starts nothing.
fn check_bridge_config(opts: &LaunchOptions, bridge: &Path) -> Result<()> {
    let bin = opts.bin_dir.join(binary_name(Stage::Bridge));
    if !bin.is_file() {
        bail!(
            "{} not found in {} (build it: cargo build -p mimic-bridge)",
            binary_name(Stage::Bridge),
            opts.bin_dir.display()
        );
    }
    let out = Command::new(&bin)
        .arg("--config")
        .arg(&opts.config_path)
        .arg("--bridge-config")
        .arg(bridge)
        .arg("--check")
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .output()
        .with_context(|| format!("starting {}", bin.display()))?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        bail!("bridge config {} refused, nothing started:\n{}", bridge.display(), stderr.trim_end());
    }
    Ok(())
}

/// How long the recorder may take to finish its file after SIGTERM.
const RECORDER_STOP_TIMEOUT: Duration = Duration::from_secs(120);
/// How long the motors stage may take to park the arms after SIGTERM (motors.toml's
/// `park_timeout_ms` is at most 20 s, and torque off follows it).
const MOTORS_STOP_TIMEOUT: Duration = Duration::from_secs(30);

fn signal(child: &Child, sig: libc::c_int) {
    // SAFETY: kill(2) on the pid of a child we spawned and have not reaped.
    unsafe {
        libc::kill(child.id() as libc::pid_t, sig);
    }
}

/// Sends SIGTERM to each service (in the given order, waiting for each), SIGKILL after the timeout.
fn stop_all(services: &mut [Service], order: &[Stage], timeout: Duration) {
    for stage in order {
        for s in services.iter_mut().filter(|s| s.stage == *stage && s.exited.is_none()) {
            signal(&s.child, libc::SIGTERM);
            // The recorder may still be encoding and writing what it took, the motors stage parking
            // the arms: they get longer.
            let timeout = match s.stage {
                Stage::Recorder => timeout.max(RECORDER_STOP_TIMEOUT),
                Stage::Motors => timeout.max(MOTORS_STOP_TIMEOUT),
                _ => timeout,
            };
            let deadline = Instant::now() + timeout;
            loop {
                match s.child.try_wait() {
                    Ok(Some(st)) => {
                        s.exited = Some(st);
                        break;
                    }
                    Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
                    _ => {
                        tracing::warn!(service = s.stage.name(), "did not stop in time: killed");
                        let _ = s.child.kill();
                        s.exited = s.child.wait().ok();
                        break;
                    }
                }
            }
        }
    }
}

/// What a launch ended with.
#[derive(Debug, Clone)]
pub struct LaunchOutcome {
    /// Each started service's exit code, by stage name (None: ended by a signal).
    pub exit_codes: BTreeMap<String, Option<i32>>,
    /// Frames in, goals out, the hand data behind them, the calibration.
    pub summary: RunSummary,
    /// The recording, when one was made.
    pub recording: Option<PathBuf>,
}

impl LaunchOutcome {
    /// For people: which services exited how, and the recording.
    pub fn describe(&self) -> String {
        let clean: Vec<&str> =
            self.exit_codes.iter().filter(|(_, c)| **c == Some(0)).map(|(name, _)| name.as_str()).collect();
        let mut parts = Vec::new();
        if !clean.is_empty() {
            parts.push(format!("{} exited cleanly", clean.join(", ")));
        }
        for (name, code) in self.exit_codes.iter().filter(|(_, c)| **c != Some(0)) {
            parts.push(match code {
                Some(code) => format!("{name} exited with status {code}"),
                None => format!("{name} was ended by a signal"),
            });
        }
        if parts.is_empty() {
            parts.push("no service was started".into());
        }
        if let Some(path) = &self.recording {
            parts.push(format!("recording: {}", path.display()));
        }
        parts.join("; ")
    }
}

pub fn launch(opts: &LaunchOptions) -> Result<LaunchOutcome> {
    let cfg = &opts.cfg;
    let source = opts.source.clone().unwrap_or_else(|| cfg.capture.source.clone());
    let mut stages = plan(&source, opts.only.as_deref(), opts.record.is_some(), opts.bridge.is_some());
    if opts.live.is_some() {
        stages.insert(0, Stage::Live);
    }
    if stages.is_empty() {
        bail!(
            "nothing to launch: none of the stages in --only runs for source {source} (a landmark .jsonl source \
             replaces pose and hands)"
        );
    }
    check_before_start(opts, &source, &stages)?;
    let transport = Transport::open(cfg, "launch").context("joining the pipeline")?;
    let control = transport.control_subscriber()?;
    // What the stages produce, for the warnings while it runs and the summary at the end.
    let q = cfg.ipc.sample_queue;
    let pose = transport.sample_subscriber::<PoseLandmarks>(&cfg.topics.pose, q)?;
    let hands = transport.sample_subscriber::<HandLandmarks>(&cfg.topics.hands, q)?;
    let goals = transport.sample_subscriber::<MotorGoals>(&cfg.topics.goals, q)?;
    let mut watch = RunWatch::new(Instant::now());
    let names: Vec<&str> = stages.iter().map(|s| s.name()).collect();
    tracing::info!("launching {} in domain {:?} on source {source}", names.join(", "), cfg.ipc.domain);

    let mut services: Vec<Service> = Vec::new();
    let mut ready: BTreeSet<Stage> = BTreeSet::new();
    let mut drained: BTreeSet<Stage> = BTreeSet::new();
    let mut end_frame: Option<u64> = None;
    let mut end_seen_at: Option<Instant> = None;
    let consumers: Vec<Stage> = stages.iter().copied().filter(|s| *s != Stage::Capture).collect();
    let must_drain: BTreeSet<Stage> = consumers
        .iter()
        .copied()
        .filter(|s| matches!(s, Stage::Pose | Stage::Hands | Stage::Reconstruct | Stage::Motors))
        .collect();
    // Stop order: the source, the processing stages, the bridge (it sends what they published
    // before it closes), the live viewer, the recorder last (it drains what they sent).
    let stop_order = [
        Stage::Capture,
        Stage::Pose,
        Stage::Hands,
        Stage::Reconstruct,
        Stage::Bridge,
        Stage::Motors,
        Stage::Live,
        Stage::Recorder,
    ];

    let result = (|| -> Result<()> {
        for stage in &consumers {
            services.push(spawn(*stage, opts, &source)?);
        }
        let mut capture_started = false;
        let ready_deadline = Instant::now() + Duration::from_millis(cfg.launch.ready_timeout_ms);
        loop {
            if mimic_transport::shutdown_requested() {
                tracing::info!("stopping on request");
                return Ok(());
            }
            // Short waits: with ipc.every_frame the stages' publishers wait for these queues.
            if let Some(ev) = control.receive_timeout(Duration::from_millis(20))? {
                handle_event(&ev, &mut ready, &mut drained, &mut end_frame, &mut end_seen_at);
                watch.control(&ev);
            }
            while let Some(ev) = control.receive()? {
                handle_event(&ev, &mut ready, &mut drained, &mut end_frame, &mut end_seen_at);
                watch.control(&ev);
            }
            while let Some(p) = pose.receive()? {
                watch.pose(&p);
            }
            while let Some(h) = hands.receive()? {
                watch.hands(&h);
            }
            while let Some(g) = goals.receive()? {
                watch.goals(&g);
            }
            for warning in watch.tick(Instant::now()) {
                tracing::warn!("{warning}");
            }
            // A service that exits is either the finite source ending well, or a failure.
            for s in services.iter_mut().filter(|s| s.exited.is_none()) {
                if let Some(status) = s.child.try_wait()? {
                    s.exited = Some(status);
                    let fine = s.stage == Stage::Capture && status.success();
                    if !fine {
                        bail!(
                            "{} exited unexpectedly ({status}); stopping the pipeline (see its log above)",
                            binary_name(s.stage)
                        );
                    }
                }
            }
            if !capture_started {
                let missing: Vec<&str> = consumers.iter().filter(|s| !ready.contains(s)).map(|s| s.name()).collect();
                if missing.is_empty() {
                    if stages.contains(&Stage::Capture) {
                        services.push(spawn(Stage::Capture, opts, &source)?);
                    }
                    capture_started = true;
                } else if Instant::now() > ready_deadline {
                    bail!(
                        "{} not ready within {} ms (launch.ready_timeout_ms of the pipeline config; see their logs above)",
                        missing.join(", "),
                        cfg.launch.ready_timeout_ms
                    );
                }
                continue;
            }
            if let (Some(end), Some(seen)) = (end_frame, end_seen_at) {
                let pending: Vec<&str> = must_drain.iter().filter(|s| !drained.contains(s)).map(|s| s.name()).collect();
                if pending.is_empty() {
                    tracing::info!(last_frame = end, "source ended and every stage drained; stopping");
                    return Ok(());
                }
                if seen.elapsed() > Duration::from_millis(cfg.launch.drain_timeout_ms) {
                    tracing::warn!(
                        last_frame = end,
                        "stages did not report drained in time: {}; stopping anyway",
                        pending.join(", ")
                    );
                    return Ok(());
                }
            }
            if !stages.contains(&Stage::Capture) && services.iter().all(|s| s.exited.is_some()) {
                return Ok(());
            }
        }
    })();
    stop_all(&mut services, &stop_order, Duration::from_millis(cfg.launch.stop_timeout_ms));
    let exit_codes = services.iter().map(|s| (s.stage.name().to_string(), s.exited.and_then(|e| e.code()))).collect();
    result?;
    let failed: Vec<String> = services
        .iter()
        .filter(|s| s.exited.is_some_and(|e| !e.success() && e.code().is_some()))
        .map(|s| format!("{} ({})", binary_name(s.stage), s.exited.map(|e| e.to_string()).unwrap_or_default()))
        .collect();
    if !failed.is_empty() {
        bail!("services failed while stopping: {}", failed.join(", "));
    }
    Ok(LaunchOutcome { exit_codes, summary: watch.summary(), recording: opts.record.clone() })
}

fn handle_event(
    ev: &mimic_transport::StageEvent,
    ready: &mut BTreeSet<Stage>,
    drained: &mut BTreeSet<Stage>,
    end_frame: &mut Option<u64>,
    end_seen_at: &mut Option<Instant>,
) {
    let (Some(stage), Some(kind)) = (ev.stage(), ev.kind()) else { return };
    match kind {
        StageEventKind::Ready => {
            ready.insert(stage);
        }
        StageEventKind::EndOfStream if matches!(stage, Stage::Capture | Stage::Replay) => {
            *end_frame = Some(ev.meta.frame_id);
            *end_seen_at = Some(Instant::now());
            tracing::info!(last_frame = ev.meta.frame_id, "source ended");
        }
        StageEventKind::Drained => {
            drained.insert(stage);
        }
        _ => {}
    }
}

/// A `mimic-live` process started beside a command that has no launcher of its own
/// (`mimic replay --live`): started, waited for until it serves, stopped.
pub struct LiveProcess {
    child: Child,
}

impl LiveProcess {
    /// Starts `<bin_dir>/mimic-live` on `addr` in `transport`'s domain (its log goes to this
    /// process's stderr) and waits until it reports ready on the control topic.
    pub fn start(bin_dir: &Path, config: &Path, transport: &Transport, addr: &str, timeout: Duration) -> Result<Self> {
        let bin = bin_dir.join(binary_name(Stage::Live));
        if !bin.is_file() {
            bail!("mimic-live not found in {} (build it: cargo build --bins)", bin_dir.display());
        }
        let control = transport.control_subscriber()?;
        let domain = &transport.config().ipc.domain;
        let child = Command::new(&bin)
            .arg("--config")
            .arg(config)
            .arg("--domain")
            .arg(domain)
            .arg("--addr")
            .arg(addr)
            .stdin(Stdio::null())
            .spawn()
            .with_context(|| format!("starting {}", bin.display()))?;
        let mut process = Self { child };
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(ev) = control.receive_timeout(Duration::from_millis(50))? {
                if ev.stage() == Some(Stage::Live)
                    && ev.kind() == Some(StageEventKind::Ready)
                    && ev.pid == process.child.id()
                {
                    return Ok(process);
                }
            }
            if let Some(status) = process.child.try_wait()? {
                bail!("mimic-live exited ({status}) before it was ready (see its log above)");
            }
            if Instant::now() > deadline {
                process.stop();
                bail!("mimic-live was not ready within {} ms", timeout.as_millis());
            }
        }
    }

    /// SIGTERM, then SIGKILL after 5 s.
    pub fn stop(&mut self) {
        signal(&self.child, libc::SIGTERM);
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        tracing::warn!("mimic-live did not stop in time: killed");
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for LiveProcess {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.stop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_running_process_collides_when_it_would_share_a_started_stages_topics() {
        let perception = [Stage::Capture, Stage::Pose, Stage::Hands, Stage::Reconstruct, Stage::Motors];
        assert!(collides("reconstruct", &perception) && collides("launch", &perception));
        assert!(collides("replay", &perception) && !collides("replay", &[Stage::Recorder]));
        assert!(!collides("live", &perception), "a viewer sits beside any pipeline");
        assert!(!collides("recorder", &perception), "mimic record beside a launch that does not record");
        assert!(collides("recorder", &[Stage::Capture, Stage::Recorder]));
        assert!(!collides("bridge-import", &perception) && collides("bridge", &[Stage::Motors, Stage::Bridge]));
    }

    #[test]
    fn plan_skips_perception_for_landmark_sources_and_honours_only() {
        let p = plan("samples/gesture/mediapipe_reference_video.jsonl", None, true, false);
        assert_eq!(p, vec![Stage::Recorder, Stage::Motors, Stage::Reconstruct, Stage::Capture]);
        let p = plan("samples/gesture", None, false, false);
        assert!(p.contains(&Stage::Pose) && p.contains(&Stage::Hands) && !p.contains(&Stage::Recorder));
        assert_eq!(*p.last().unwrap(), Stage::Capture, "the source starts last");
        let p = plan("video.mp4", Some(&[Stage::Capture, Stage::Reconstruct]), false, false);
        assert_eq!(p, vec![Stage::Reconstruct, Stage::Capture]);
        // The bridge is a consumer: ready before the source starts, whatever --only says.
        let p = plan("samples/gesture", Some(&[Stage::Capture, Stage::Reconstruct]), false, true);
        assert_eq!(p, vec![Stage::Reconstruct, Stage::Bridge, Stage::Capture]);
        let p = plan("samples/gesture", Some(&[Stage::Motors, Stage::Recorder]), true, true);
        assert_eq!(p, vec![Stage::Recorder, Stage::Motors, Stage::Bridge]);
    }

    #[test]
    fn the_live_address_is_the_default_the_given_one_checked_or_none() {
        assert_eq!(live_addr(false, None).unwrap(), None);
        assert_eq!(live_addr(true, None).unwrap().as_deref(), Some(mimic_live::DEFAULT_ADDR));
        assert_eq!(live_addr(false, Some("[::1]:9000")).unwrap().as_deref(), Some("[::1]:9000"));
        let e = live_addr(true, Some("8765")).unwrap_err().to_string();
        assert!(e.contains("HOST:PORT"), "{e}");
    }
}
