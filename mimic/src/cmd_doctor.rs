//! `mimic doctor`: what is wrong with this machine, one line per check, `ok` or `FAIL` with the
//! fix: config files, models and their pinned sha256, ONNX Runtime, the CPU and the precision
//! each landmark model runs in, /dev/shm against what the topics need, stale iceoryx2 resources,
//! cameras, serial ports and (given `--port`) a quick scan of the servo bus. The exit status is
//! non-zero when a check the main job (`scripts/demo.sh`) needs fails, or one asked for (`--port`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Result;
use mimic_common::config::PipelineConfig;
use mimic_nico::NicoConfig;

#[derive(clap::Args)]
pub struct Args {
    /// Pipeline config (topics, domain, queues).
    #[arg(long, default_value_os_t = PipelineConfig::default_path())]
    config: PathBuf,
    /// iceoryx2 domain: pipelines in different domains never see each other [default: $MIMIC_DOMAIN,
    /// else ipc.domain of the pipeline config].
    #[arg(long)]
    domain: Option<String>,
    /// Also ping the servos of the NICO config on this serial port.
    #[arg(long)]
    port: Option<PathBuf>,
    /// Remove the stale iceoryx2 resources of the domain (what processes killed with -9 left).
    #[arg(long)]
    clean: bool,
}

/// One check's outcome.
struct Check {
    name: &'static str,
    ok: bool,
    /// What was found (ok) or what is wrong and the fix (FAIL).
    text: String,
    /// Lines under it (cameras, ports, servos).
    details: Vec<String>,
    /// The main job needs it (or the user asked for it): a failure makes the exit status non-zero.
    required: bool,
}

impl Check {
    fn new(name: &'static str, required: bool, result: Result<String, String>) -> Self {
        let (ok, text) = match result {
            Ok(t) => (true, t),
            Err(t) => (false, t),
        };
        Self { name, ok, text, details: Vec::new(), required }
    }
}

pub fn run(args: Args) -> Result<()> {
    let mut checks = Vec::new();
    let pipeline = PipelineConfig::load_with_overrides(Some(&args.config), args.domain.as_deref());
    checks.push(config_check(&args.config, &pipeline));
    checks.push(nico_check());
    checks.push(models_check());
    checks.push(ort_check());
    checks.push(cpu_check());
    if let Ok(cfg) = &pipeline {
        checks.push(shm_check(cfg));
        checks.push(iceoryx_check(&cfg.ipc.domain, args.clean));
    }
    checks.push(camera_check());
    checks.push(serial_check());
    if let Some(port) = &args.port {
        checks.push(bus_check(port));
    }
    let mut failed_required = Vec::new();
    let mut failed_optional = Vec::new();
    for c in &checks {
        println!("{:<4} {:<10} {}", if c.ok { "ok" } else { "FAIL" }, c.name, c.text);
        for d in &c.details {
            println!("{:<15} {d}", "");
        }
        if !c.ok {
            if c.required {
                failed_required.push(c.name)
            } else {
                failed_optional.push(c.name)
            };
        }
    }
    if !failed_optional.is_empty() {
        println!(
            "\n{} failed but the main job does not need {}: {}",
            failed_optional.len(),
            if failed_optional.len() == 1 { "it" } else { "them" },
            failed_optional.join(", ")
        );
    }
    anyhow::ensure!(
        failed_required.is_empty(),
        "{} check(s) failed: {}",
        failed_required.len(),
        failed_required.join(", ")
    );
    Ok(())
}

fn config_check(pipeline_path: &Path, pipeline: &Result<PipelineConfig, mimic_common::config::ConfigError>) -> Check {
    let mut errors = Vec::new();
    let mut files = Vec::new();
    let mut note = |name: String, r: Result<(), String>| match r {
        Ok(()) => files.push(name),
        Err(e) => errors.push(e),
    };
    note(pipeline_path.display().to_string(), pipeline.as_ref().map(|_| ()).map_err(|e| e.to_string()));
    note("models.toml".into(), mimic_vision::ModelCatalog::load_default().map(|_| ()).map_err(|e| e.to_string()));
    note("nico.toml".into(), NicoConfig::load_default().map(|_| ()).map_err(|e| e.to_string()));
    if let Some(user) = NicoConfig::user_path().filter(|p| p.is_file()) {
        note(user.display().to_string(), NicoConfig::load(&user).map(|_| ()).map_err(|e| e.to_string()));
    }
    note("motors.toml".into(), mimic_motors::MotorsConfig::load_default().map(|_| ()).map_err(|e| e.to_string()));
    note(
        "reconstruct.toml".into(),
        mimic_reconstruct::ReconstructConfig::load_default().map(|_| ()).map_err(|e| e.to_string()),
    );
    note("pose.toml".into(), mimic_pose::PoseConfig::load_default().map(|_| ()).map_err(|e| e.to_string()));
    note("hands.toml".into(), mimic_hands::HandsConfig::load_default().map(|_| ()).map_err(|e| e.to_string()));
    let dir = mimic_common::config::config_dir();
    if errors.is_empty() {
        Check::new("config", true, Ok(format!("{} files valid ({})", files.len(), dir.display())))
    } else {
        let mut c = Check::new("config", true, Err(format!("{} file(s) invalid: fix the field named", errors.len())));
        c.details = errors;
        c
    }
}

fn nico_check() -> Check {
    let in_effect = NicoConfig::in_effect_path();
    let text = if in_effect == NicoConfig::shipped_path() {
        let user = NicoConfig::user_path()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "no user config folder: set $HOME or $XDG_CONFIG_HOME".into());
        format!(
            "{} (shipped, uncalibrated; `mimic servo calibrate --port PORT` writes your own to {user})",
            in_effect.display()
        )
    } else {
        format!("{} (your calibration; it overrides {})", in_effect.display(), NicoConfig::shipped_path().display())
    };
    Check::new("nico.toml", false, Ok(text))
}

fn models_check() -> Check {
    let catalog = match mimic_vision::ModelCatalog::load_default() {
        Ok(c) => c,
        Err(e) => return Check::new("models", true, Err(format!("{e}"))),
    };
    let fix = "run scripts/fetch-models.sh (or `mimic models fetch`)";
    let mut bad = Vec::new();
    let mut good = 0;
    for name in catalog.names().map(str::to_string).collect::<Vec<_>>() {
        let Ok(entry) = catalog.entry(&name) else { continue };
        let Ok(path) = catalog.path(&name) else { continue };
        match (std::fs::read(&path), &entry.sha256) {
            (Err(_), _) => bad.push(format!("{name}: {} missing", path.display())),
            (Ok(bytes), Some(want)) if mimic_vision::runtime::sha256_hex(&bytes) != *want => {
                bad.push(format!("{name}: {} does not match its pinned sha256", path.display()))
            }
            _ => good += 1,
        }
    }
    if bad.is_empty() {
        Check::new("models", true, Ok(format!("{good} models present, matching config/models.toml's sha256")))
    } else {
        let mut c = Check::new(
            "models",
            true,
            Err(format!("{} of {} models missing or wrong: {fix}", bad.len(), bad.len() + good)),
        );
        c.details = bad;
        c
    }
}

fn ort_check() -> Check {
    let opts = mimic_vision::RuntimeOptions::default();
    let path = match mimic_vision::runtime::resolve_ort_dylib(&opts) {
        Ok(p) => p,
        Err(e) => return Check::new("onnx", true, Err(e.to_string())),
    };
    let pinned = mimic_vision::ModelCatalog::load_default().ok().and_then(|c| c.config.runtime.ort_sha256.clone());
    if let (Ok(bytes), Some(want)) = (std::fs::read(&path), pinned) {
        if mimic_vision::runtime::sha256_hex(&bytes) != want && std::env::var_os("ORT_DYLIB_PATH").is_none() {
            return Check::new(
                "onnx",
                true,
                Err(format!("{} does not match its pinned sha256: run scripts/fetch-models.sh", path.display())),
            );
        }
    }
    match mimic_vision::runtime::environment(&opts) {
        Ok(_) => Check::new("onnx", true, Ok(format!("ONNX Runtime loads from {}", path.display()))),
        Err(e) => Check::new("onnx", true, Err(format!("{e}: run scripts/fetch-models.sh"))),
    }
}

fn cpu_check() -> Check {
    let cpu = mimic_common::cpu::host();
    let mut c = Check::new(
        "cpu",
        false,
        Ok(format!("{} ({}, {} CPUs); features: {}", cpu.model, cpu.arch, cpus(), cpu.features_text())),
    );
    let stages = [
        mimic_pose::PoseConfig::load_default()
            .map(|p| ("pose", p.landmark_precision, p.mode == mimic_pose::RunMode::Video))
            .ok(),
        mimic_hands::HandsConfig::load_default()
            .map(|h| ("hands", h.landmark_precision, h.mode == mimic_hands::RunMode::Video))
            .ok(),
    ];
    for (stage, precision, video) in stages.into_iter().flatten() {
        c.details.push(format!(
            "{stage} landmark model: {} in {} mode (int8 arithmetic here: {})",
            precision.describe(video),
            if video { "video" } else { "static" },
            cpu.int8.name()
        ));
    }
    c
}

fn cpus() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

fn mib(bytes: u64) -> String {
    format!("{:.0} MiB", bytes as f64 / (1024.0 * 1024.0))
}

/// Free bytes of the file system at `path`.
fn free_bytes(path: &Path) -> Option<u64> {
    let c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()).ok()?;
    // SAFETY: statvfs fills the zeroed struct we pass; the path is NUL-terminated.
    unsafe {
        let mut s: libc::statvfs = std::mem::zeroed();
        (libc::statvfs(c.as_ptr(), &mut s) == 0).then(|| s.f_bavail as u64 * s.f_frsize as u64)
    }
}

fn shm_check(cfg: &PipelineConfig) -> Check {
    let shm = Path::new("/dev/shm");
    let need: u64 = mimic_transport::shm::pipeline_shm(cfg).iter().map(|t| t.bytes).sum();
    let held: u64 = mimic_transport::shm::domain_files(shm, &cfg.ipc.domain).iter().map(|(_, n)| n).sum();
    let Some(free) = free_bytes(shm) else {
        return Check::new("/dev/shm", true, Err("/dev/shm is not there: iceoryx2 needs it (a tmpfs)".into()));
    };
    // What the domain holds already is reused when the pipeline starts again.
    let text = format!(
        "{} free, the topics need {} (frames of {} bytes: capture.max_frame_bytes){}",
        mib(free),
        mib(need),
        cfg.capture.max_frame_bytes,
        if held > 0 { format!("; domain {:?} holds {} now", cfg.ipc.domain, mib(held)) } else { String::new() }
    );
    if free + held >= need {
        Check::new("/dev/shm", true, Ok(text))
    } else {
        Check::new(
            "/dev/shm",
            true,
            Err(format!(
                "{text}: too little; enlarge it (`sudo mount -o remount,size=1G /dev/shm`; in Docker `--shm-size=1g`) or lower capture.max_frame_bytes / ipc.max_subscribers in config/pipeline.toml"
            )),
        )
    }
}

fn iceoryx_check(domain: &str, clean: bool) -> Check {
    let census = match mimic_transport::node_census(domain) {
        Ok(c) => c,
        Err(e) => {
            return Check::new("iceoryx2", false, Err(format!("cannot list the nodes of domain {domain:?}: {e}")))
        }
    };
    let mut cleaned = None;
    if clean && !census.dead.is_empty() {
        cleaned = Some(mimic_transport::cleanup_dead_nodes(domain));
    }
    let running = if census.alive.is_empty() {
        "no process in it now".to_string()
    } else {
        format!("running now: {}", census.alive.join(", "))
    };
    match (census.dead.len(), cleaned) {
        (0, _) => Check::new("iceoryx2", false, Ok(format!("domain {domain:?}: no stale resources; {running}"))),
        (n, Some(Ok(removed))) => Check::new(
            "iceoryx2",
            false,
            Ok(format!("domain {domain:?}: removed what {removed} of {n} dead processes left; {running}")),
        ),
        (n, Some(Err(e))) => Check::new("iceoryx2", false, Err(format!("domain {domain:?}: cleaning {n} dead nodes failed: {e}"))),
        (n, None) => Check::new(
            "iceoryx2",
            false,
            Err(format!(
                "domain {domain:?}: {n} dead processes left resources behind ({}); `mimic doctor --clean` removes them (every pipeline process also does at start); {running}",
                census.dead.join(", ")
            )),
        ),
    }
}

fn camera_check() -> Check {
    match mimic_capture::list_cameras() {
        Ok(cams) if cams.is_empty() => Check::new(
            "camera",
            false,
            Err("no camera found (plug in a webcam; the main job and video files need none)".into()),
        ),
        Ok(cams) => {
            let mut c = Check::new("camera", false, Ok(format!("{} found (`--source camera:N`)", cams.len())));
            for cam in cams {
                let formats = match &cam.formats {
                    Ok(f) if f.is_empty() => "no formats reported".to_string(),
                    Ok(f) => {
                        let shown: Vec<&str> = f.iter().take(6).map(String::as_str).collect();
                        let more = if f.len() > shown.len() {
                            format!(" and {} more", f.len() - shown.len())
                        } else {
                            String::new()
                        };
                        format!("{}{more}", shown.join(", "))
                    }
                    Err(e) => format!("formats unreadable: {e}"),
                };
                c.details.push(format!("camera:{} {} ({}): {formats}", cam.index, cam.name, cam.description));
            }
            c
        }
        Err(e) => Check::new("camera", false, Err(format!("{e}"))),
    }
}

/// The serial devices a USB2Dynamixel or U2D2 shows up as.
fn serial_ports() -> Vec<PathBuf> {
    let mut ports: Vec<PathBuf> = std::fs::read_dir("/dev")
        .map(|d| {
            d.filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| {
                    let n = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                    n.starts_with("ttyUSB") || n.starts_with("ttyACM")
                })
                .collect()
        })
        .unwrap_or_default();
    ports.sort();
    ports
}

fn group_name(gid: u32) -> String {
    std::fs::read_to_string("/etc/group")
        .ok()
        .and_then(|t| {
            t.lines().find_map(|l| {
                let f: Vec<&str> = l.split(':').collect();
                (f.len() > 2 && f[2].parse::<u32>().ok() == Some(gid)).then(|| f[0].to_string())
            })
        })
        .unwrap_or_else(|| gid.to_string())
}

fn may_open(path: &Path) -> bool {
    let Ok(c) = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()) else { return false };
    // SAFETY: access(2) on a NUL-terminated path.
    unsafe { libc::access(c.as_ptr(), libc::R_OK | libc::W_OK) == 0 }
}

fn serial_check() -> Check {
    use std::os::unix::fs::MetadataExt;
    let ports = serial_ports();
    if ports.is_empty() {
        return Check::new(
            "serial",
            false,
            Err("no serial port (/dev/ttyUSB*, /dev/ttyACM*): plug in NICO's USB2Dynamixel adapter (the simulated NICO needs none)".into()),
        );
    }
    let mut denied = Vec::new();
    let mut details = Vec::new();
    for p in &ports {
        let group = std::fs::metadata(p).map(|m| group_name(m.gid())).unwrap_or_else(|_| "?".into());
        let ok = may_open(p);
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        // FTDI adapters (USB2Dynamixel) hold replies up to their latency timer, 16 ms by default.
        let latency = std::fs::read_to_string(format!("/sys/bus/usb-serial/devices/{name}/latency_timer"))
            .ok()
            .and_then(|t| t.trim().parse::<u32>().ok());
        let latency_note = match latency {
            Some(ms) if ms > 1 => format!(
                "; USB latency timer {ms} ms delays every reply (`echo 1 | sudo tee /sys/bus/usb-serial/devices/{name}/latency_timer`)"
            ),
            _ => String::new(),
        };
        details.push(format!(
            "{} (group {group}): {}{latency_note}",
            p.display(),
            if ok { "this user may open it" } else { "this user may NOT open it" }
        ));
        if !ok {
            denied.push(group);
        }
    }
    let mut c = if denied.is_empty() {
        Check::new("serial", false, Ok(format!("{} port(s)", ports.len())))
    } else {
        Check::new(
            "serial",
            false,
            Err(format!(
                "this user may not open {} of {} port(s): `sudo usermod -aG {} $USER`, then log out and in",
                denied.len(),
                ports.len(),
                denied[0]
            )),
        )
    };
    c.details = details;
    c
}

fn bus_check(port: &Path) -> Check {
    let nico_path = NicoConfig::in_effect_path();
    let mut nico = match NicoConfig::load(&nico_path) {
        Ok(n) => n,
        Err(e) => return Check::new("servos", true, Err(e.to_string())),
    };
    nico.bus.port = port.display().to_string();
    let opts = mimic_motors::scan::ScanOptions {
        protocols: vec![nico.bus.protocol],
        bauds: vec![nico.bus.baud],
        ids: Some(nico.joints.iter().map(|j| j.servo_id).collect()),
        reply_timeout: Duration::from_millis(50),
    };
    let found = match mimic_motors::scan::scan(port, &opts, |_, _, _| {}) {
        Ok(f) => f,
        Err(e) => {
            let report = mimic_transport::service::error_report(&e);
            return Check::new("servos", true, Err(report));
        }
    };
    let cmp = mimic_motors::scan::compare(&found, &nico);
    let line = format!(
        "{}: Protocol {} at {} baud",
        port.display(),
        mimic_motors::controller::protocol_name(nico.bus.protocol),
        nico.bus.baud
    );
    let mut details = Vec::new();
    for j in &cmp.joints {
        if j.verdict != mimic_motors::scan::Verdict::AsConfigured {
            details.push(format!("{} (id {}): {}", j.joint, j.id, mimic_motors::scan::verdict_text(j, nico.bus.baud)));
        }
    }
    for j in cmp.with_hardware_error() {
        let bits = j.servo.as_ref().and_then(|s| s.hardware_error).unwrap_or(0);
        details.push(format!(
            "{} (id {}): hardware error {}",
            j.joint,
            j.id,
            mimic_motors::servo_info::hardware_error_advice(bits)
        ));
    }
    let answering = cmp.joints.iter().filter(|j| j.verdict == mimic_motors::scan::Verdict::AsConfigured).count();
    let mut text = String::new();
    let _ = write!(
        text,
        "{line}: {answering} of {} servos of {} answer as configured",
        cmp.joints.len(),
        nico_path.display()
    );
    let faulty = cmp.with_hardware_error().count();
    if faulty > 0 {
        let _ = write!(text, ", {faulty} report a hardware error");
    }
    let mut c = if answering == cmp.joints.len() && faulty == 0 {
        Check::new("servos", true, Ok(text))
    } else {
        Check::new(
            "servos",
            true,
            Err(format!("{text}; `mimic servo scan --port {}` shows what answers where", port.display())),
        )
    };
    c.details = details;
    c
}
