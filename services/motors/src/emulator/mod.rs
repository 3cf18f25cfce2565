//! A simulated NICO servo bus on a pseudo-terminal. It speaks Protocol 1.0 or 2.0, keeps each
//! servo's control table, moves servos first-order towards their goals at the profile velocity,
//! injects faults, and rejects malformed packets the way a servo does (silence). The motors
//! driver talks to it through the same serial code path as to real servos.
//!
//! Baud rates are emulated too: the pty carries the client's termios settings, and a servo
//! hears only what is sent at its own rate (its Baud Rate register: a servo set to another rate
//! sees noise, as on a real bus, and stays silent).

pub mod bus;
pub mod servo;

use std::os::fd::{FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mimic_nico::{NicoConfig, Protocol, ServoModel};
use serial2::SerialPort;

pub use bus::{BusStats, SimBus};
pub use servo::{Fault, ServoSnapshot, SimServo};

#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    #[error("cannot create a pseudo-terminal: {0}")]
    Pty(std::io::Error),
    #[error("cannot configure pseudo-terminal {path}: {source}")]
    Configure { path: PathBuf, source: std::io::Error },
    #[error("cannot create the link {link}: {source}")]
    Link { link: PathBuf, source: std::io::Error },
    #[error("{link} exists and is not a symbolic link; refusing to replace it")]
    LinkOccupied { link: PathBuf },
    #[error("cannot start the emulator thread: {0}")]
    Thread(std::io::Error),
    #[error("servo {id}: MX firmware for Protocol {protocol} cannot run at {baud} baud")]
    Baud { id: u8, baud: u32, protocol: &'static str },
}

/// One emulated servo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoSpec {
    pub id: u8,
    pub model: ServoModel,
    /// Position at power-up.
    pub start_ticks: u32,
    /// The rate the servo listens at; `None`: the bus's (`EmulatorConfig::baud`).
    pub baud: Option<u32>,
}

impl ServoSpec {
    pub fn new(id: u8, model: ServoModel, start_ticks: u32) -> Self {
        Self { id, model, start_ticks, baud: None }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    pub protocol: Protocol,
    pub baud: u32,
    pub servos: Vec<ServoSpec>,
    /// Delay every answer by the time its bytes (and the request's) would take on a real wire at
    /// `baud`, so timings measured on the emulator approximate a real bus.
    pub model_wire_time: bool,
}

impl EmulatorConfig {
    /// Every servo of `config/nico.toml`, on its bus settings, starting at its neutral pose.
    pub fn from_nico(nico: &NicoConfig) -> Self {
        let servos =
            nico.joints.iter().map(|j| ServoSpec::new(j.servo_id, j.model, j.deg_to_ticks(j.neutral_deg))).collect();
        Self { protocol: nico.bus.protocol, baud: nico.bus.baud, servos, model_wire_time: false }
    }
}

/// A running emulator. Dropping it stops the thread and removes the link.
#[derive(Debug)]
pub struct Emulator {
    bus: Arc<Mutex<SimBus>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    slave_path: PathBuf,
    link: Option<PathBuf>,
}

/// Opens a pty master; returns it and the slave's path.
fn open_pty() -> std::io::Result<(OwnedFd, PathBuf)> {
    // SAFETY: plain libc calls on a descriptor we own; ptsname_r writes into our buffer.
    unsafe {
        let fd = libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC);
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let owned = OwnedFd::from_raw_fd(fd);
        if libc::grantpt(fd) != 0 || libc::unlockpt(fd) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        let mut name = [0 as libc::c_char; 128];
        if libc::ptsname_r(fd, name.as_mut_ptr(), name.len()) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        let path = std::ffi::CStr::from_ptr(name.as_ptr()).to_string_lossy().into_owned();
        Ok((owned, PathBuf::from(path)))
    }
}

/// Bits on the wire per byte (start + 8 data + stop).
const BITS_PER_BYTE: f64 = 10.0;

impl Emulator {
    /// Starts the emulator on a new pty; connect to [`Emulator::port_path`].
    pub fn start(cfg: EmulatorConfig) -> Result<Self, EmulatorError> {
        Self::start_inner(cfg, None)
    }

    /// Starts the emulator and symlinks the pty at `link` (replacing a stale link).
    pub fn start_with_link(cfg: EmulatorConfig, link: &Path) -> Result<Self, EmulatorError> {
        Self::start_inner(cfg, Some(link.to_path_buf()))
    }

    fn start_inner(cfg: EmulatorConfig, link: Option<PathBuf>) -> Result<Self, EmulatorError> {
        let (master_fd, slave_path) = open_pty().map_err(EmulatorError::Pty)?;
        // Hold the slave open ourselves: the master then never sees a hang-up between clients,
        // and the line is raw at the bus's baud rate before any client connects.
        let keeper = SerialPort::open(&slave_path, cfg.baud)
            .map_err(|source| EmulatorError::Configure { path: slave_path.clone(), source })?;
        let mut master = SerialPort::from(master_fd);
        master
            .set_read_timeout(Duration::from_millis(20))
            .map_err(|source| EmulatorError::Configure { path: slave_path.clone(), source })?;
        if let Some(link) = &link {
            match std::fs::symlink_metadata(link) {
                Ok(meta) if meta.file_type().is_symlink() => {
                    std::fs::remove_file(link).map_err(|source| EmulatorError::Link { link: link.clone(), source })?
                }
                Ok(_) => return Err(EmulatorError::LinkOccupied { link: link.clone() }),
                Err(_) => {}
            }
            std::os::unix::fs::symlink(&slave_path, link)
                .map_err(|source| EmulatorError::Link { link: link.clone(), source })?;
        }
        let mut servos = Vec::with_capacity(cfg.servos.len());
        for spec in &cfg.servos {
            let mut servo = SimServo::new(spec.id, spec.model, cfg.protocol, spec.start_ticks);
            let baud = spec.baud.unwrap_or(cfg.baud);
            if !servo.set_baud(baud) {
                let protocol = crate::controller::protocol_name(cfg.protocol);
                return Err(EmulatorError::Baud { id: spec.id, baud, protocol });
            }
            servos.push(servo);
        }
        let bus = Arc::new(Mutex::new(SimBus::new(cfg.protocol, servos)));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let bus = bus.clone();
            let stop = stop.clone();
            std::thread::Builder::new()
                .name("servo-emulator".into())
                .spawn(move || serve(master, keeper, bus, stop, cfg.baud, cfg.model_wire_time))
                .map_err(EmulatorError::Thread)?
        };
        Ok(Self { bus, stop, thread: Some(thread), slave_path, link })
    }

    /// The path a client opens: the link if one was made, else the pty slave.
    pub fn port_path(&self) -> &Path {
        self.link.as_deref().unwrap_or(&self.slave_path)
    }

    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    fn lock(&self) -> MutexGuard<'_, SimBus> {
        // A panic in the emulator thread must not hide the state from a test.
        self.bus.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Injects (or clears, with `Fault::default()`) a fault; false if no such servo.
    pub fn set_fault(&self, id: u8, fault: Fault) -> bool {
        match self.lock().servo_mut(id) {
            Some(s) => {
                s.set_fault(fault);
                true
            }
            None => false,
        }
    }

    /// A hand moves servo `id` to `ticks` (with torque on it pulls back to its goal); false if
    /// no such servo.
    pub fn set_position(&self, id: u8, ticks: u32) -> bool {
        self.lock().servo_mut(id).map(|s| s.set_position(ticks)).is_some()
    }

    /// Queues where a hand moves limp servo `id` before each of its next present-position reads
    /// (see [`SimServo::queue_hand_positions`]); false if no such servo.
    pub fn queue_hand_positions(&self, id: u8, ticks: &[u32]) -> bool {
        self.lock().servo_mut(id).map(|s| s.queue_hand_positions(ticks.iter().copied())).is_some()
    }

    /// The ids of the emulated servos.
    pub fn ids(&self) -> Vec<u8> {
        self.lock().servos.iter().map(SimServo::id).collect()
    }

    pub fn snapshot(&self, id: u8) -> Option<ServoSnapshot> {
        self.lock().servo(id).map(SimServo::snapshot)
    }

    pub fn stats(&self) -> BusStats {
        self.lock().stats
    }

    /// Stops serving and removes the link.
    pub fn stop(mut self) {
        self.shutdown();
    }

    /// Stops serving and removes the link through a shared handle (the serving thread ends at
    /// its next read timeout; dropping the emulator later joins it).
    pub fn stop_serving(&self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(link) = &self.link {
            if std::fs::symlink_metadata(link).map(|m| m.file_type().is_symlink()).unwrap_or(false) {
                let _ = std::fs::remove_file(link);
            }
        }
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some(link) = self.link.take() {
            if std::fs::symlink_metadata(&link).map(|m| m.file_type().is_symlink()).unwrap_or(false) {
                let _ = std::fs::remove_file(&link);
            }
        }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn serve(
    master: SerialPort,
    keeper: SerialPort,
    bus: Arc<Mutex<SimBus>>,
    stop: Arc<AtomicBool>,
    baud: u32,
    model_wire_time: bool,
) {
    let mut buf = [0u8; 1024];
    while !stop.load(Ordering::SeqCst) {
        let n = match master.read(&mut buf) {
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock | std::io::ErrorKind::Interrupted
                ) =>
            {
                // Idle: keep the motion going so a later read sees time pass.
                bus.lock().unwrap_or_else(|e| e.into_inner()).advance_to(Instant::now());
                continue;
            }
            Err(e) => {
                tracing::warn!(error = %e, "emulator: pty read failed; retrying");
                std::thread::sleep(Duration::from_millis(20));
                continue;
            }
        };
        if n == 0 {
            continue;
        }
        // The master sees the client's line settings (the slave's termios).
        let client_baud = keeper.get_configuration().and_then(|c| c.get_baud_rate()).unwrap_or(baud);
        let started = Instant::now();
        let reply = {
            let mut bus = bus.lock().unwrap_or_else(|e| e.into_inner());
            bus.set_line_baud(Some(client_baud));
            if !bus.anyone_hears() {
                bus.stats.baud_mismatch_bytes += n as u64;
                bus.clear_input();
                continue;
            }
            bus.feed(&buf[..n], started)
        };
        if model_wire_time {
            let secs = (n + reply.len()) as f64 * BITS_PER_BYTE / baud as f64;
            let until = started + Duration::from_secs_f64(secs);
            while Instant::now() < until {
                std::hint::spin_loop();
            }
        }
        if !reply.is_empty() {
            if let Err(e) = master.write_all(&reply) {
                tracing::warn!(error = %e, "emulator: pty write failed");
            }
        }
    }
}
