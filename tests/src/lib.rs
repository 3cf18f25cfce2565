//! Helpers for the cross-process integration tests in tests/tests/: find (and if needed build)
//! the service binaries, spawn them in an isolated iceoryx2 domain, stop them, read their logs.

pub mod live_client;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The binaries the tests run; each is its package's name.
pub const BINARIES: [&str; 8] = [
    "mimic",
    "mimic-capture",
    "mimic-recorder",
    "mimic-reconstruct",
    "mimic-motors",
    "mimic-pose",
    "mimic-hands",
    "mimic-live",
];

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ has a parent").to_path_buf()
}

/// target/<profile>/ of this test executable (it lives in target/<profile>/deps/).
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    let deps = exe.parent().expect("exe dir");
    if deps.file_name().is_some_and(|n| n == "deps") {
        deps.parent().expect("profile dir").to_path_buf()
    } else {
        deps.to_path_buf()
    }
}

/// The folder holding the service binaries, building them first (once per test process) with
/// the same cargo, target folder and profile as this test: `cargo test -p mimic-tests` alone
/// does not build other packages' binaries, and a stale binary would test old code.
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = profile_dir();
        let target = dir.parent().expect("target dir").to_path_buf();
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.arg("build").arg("--bins").arg("--quiet").arg("--target-dir").arg(&target).current_dir(repo_root());
        for p in BINARIES {
            cmd.arg("-p").arg(p);
        }
        if dir.file_name().is_some_and(|n| n == "release") {
            cmd.arg("--release");
        }
        let status = cmd.status().expect("running cargo build for the service binaries");
        assert!(status.success(), "building the service binaries failed");
        for b in BINARIES {
            assert!(dir.join(b).is_file(), "{b} missing in {}", dir.display());
        }
        dir
    })
}

/// A domain no other test (or test run) uses.
pub fn unique_domain(tag: &str) -> String {
    format!("it{}_{tag}", std::process::id())
}

/// The pipeline config with `domain`, written to a temp folder (so tests can change fields).
pub fn pipeline_config(dir: &Path, domain: &str, edit: impl FnOnce(&mut String)) -> PathBuf {
    let mut text = std::fs::read_to_string(repo_root().join("config/pipeline.toml")).expect("config/pipeline.toml");
    text = text.replace("domain = \"mimic\"", &format!("domain = \"{domain}\""));
    edit(&mut text);
    let path = dir.join("pipeline.toml");
    std::fs::write(&path, text).expect("write config");
    path
}

/// A spawned service whose stderr is collected.
pub struct Proc {
    pub name: String,
    pub child: Child,
    log: std::sync::Arc<std::sync::Mutex<String>>,
    stdin: Option<std::process::ChildStdin>,
}

impl Proc {
    pub fn spawn(bin: &str, args: &[&str], envs: &[(&str, &str)]) -> Proc {
        Self::start(bin, args, envs, false)
    }

    /// Like [`Self::spawn`], with a pipe to its standard input ([`Self::send_line`]).
    pub fn spawn_with_input(bin: &str, args: &[&str], envs: &[(&str, &str)]) -> Proc {
        Self::start(bin, args, envs, true)
    }

    /// Writes one line to the process's standard input (see [`Self::spawn_with_input`]).
    pub fn send_line(&mut self, line: &str) {
        use std::io::Write;
        let stdin = self.stdin.as_mut().expect("spawned with spawn_with_input");
        writeln!(stdin, "{line}").and_then(|_| stdin.flush()).expect("writing to the process");
    }

    fn start(bin: &str, args: &[&str], envs: &[(&str, &str)], input: bool) -> Proc {
        let mut cmd = Command::new(bin_dir().join(bin));
        let stdin = if input { Stdio::piped() } else { Stdio::null() };
        cmd.args(args).current_dir(repo_root()).stdin(stdin).stdout(Stdio::piped()).stderr(Stdio::piped());
        cmd.env("NO_COLOR", "1").env("RUST_LOG", "info");
        // No user config folder unless a test names one: a calibration on this machine must
        // not change what the tests check.
        cmd.env(mimic_nico::USER_CONFIG_DIR_ENV, "");
        for (k, v) in envs {
            cmd.env(k, v);
        }
        let mut child = cmd.spawn().unwrap_or_else(|e| panic!("spawning {bin}: {e}"));
        let stdin = child.stdin.take();
        let log = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        for mut stream in [
            child.stdout.take().map(|s| Box::new(s) as Box<dyn Read + Send>),
            child.stderr.take().map(|s| Box::new(s) as Box<dyn Read + Send>),
        ]
        .into_iter()
        .flatten()
        {
            let log = log.clone();
            std::thread::spawn(move || {
                let mut buf = [0u8; 4096];
                while let Ok(n) = stream.read(&mut buf) {
                    if n == 0 {
                        break;
                    }
                    log.lock().unwrap().push_str(&String::from_utf8_lossy(&buf[..n]));
                }
            });
        }
        Proc { name: bin.to_string(), child, log, stdin }
    }

    pub fn log(&self) -> String {
        self.log.lock().unwrap().clone()
    }

    pub fn signal(&self, sig: libc::c_int) {
        // SAFETY: kill(2) on our own, not yet reaped child.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, sig);
        }
    }

    /// Waits for exit; panics with the log after `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(st) = self.child.try_wait().expect("try_wait") {
                // Let the log threads catch the last lines.
                std::thread::sleep(Duration::from_millis(50));
                return st;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("{} did not exit within {timeout:?}; log:\n{}", self.name, self.log());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn is_running(&mut self) -> bool {
        self.child.try_wait().expect("try_wait").is_none()
    }

    /// SIGTERM, then wait.
    pub fn stop(&mut self, timeout: Duration) -> ExitStatus {
        self.signal(libc::SIGTERM);
        self.wait(timeout)
    }

    /// Waits until the log contains `needle`.
    pub fn wait_for_log(&mut self, needle: &str, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        while !self.log().contains(needle) {
            if Instant::now() > deadline || !self.is_running() {
                panic!("{} never logged {needle:?}; log:\n{}", self.name, self.log());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A recording of `poses` pose samples (frames 0.., a person present), nothing else.
pub fn write_session(path: &Path, poses: u64) {
    use mimic_recorder::writer::{SessionWriter, WriterOptions};
    let opts = WriterOptions {
        image_encoding: mimic_common::config::ImageEncoding::Raw,
        jpeg_quality: 80,
        chunk_size_bytes: 1024,
    };
    let mut w = SessionWriter::create(path, opts, std::collections::BTreeMap::new()).unwrap();
    for id in 0..poses {
        let mut pose = mimic_common::PoseLandmarks { person_present: 1, ..Default::default() };
        pose.meta = mimic_common::SampleMeta {
            frame_id: id,
            capture_ns: 1_000 + id,
            received_ns: 2_000 + id,
            published_ns: 3_000 + id,
            media_ns: 4_000 + id,
        };
        w.write_sample(&mimic_recorder::AnySample::Pose(pose)).unwrap();
    }
    w.finish(std::collections::BTreeMap::new()).unwrap();
}
