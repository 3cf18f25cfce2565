//! `mimic-ipc-bench`: one-way IPC latency between two processes with blocking waits, for a
//! landmark sample (PoseLandmarks, 2.7 KB) and a 1280x720 RGB frame (2.76 MB, written in
//! place), through the pipeline's own transport (the services' `Waiter::wait_for` loop).
//!
//! Latency is from the publisher's `published_ns` stamp (taken after the frame is filled, right
//! before `send`) to the moment the subscriber process holds the sample. Also printed: the
//! publisher's own cost of send + notify, and two floors without iceoryx2: the same wake-up
//! through a bare Unix datagram socket between two processes (iceoryx2's event mechanism), and
//! through a futex on a counter in shared memory (FUTEX_WAIT / FUTEX_WAKE, the cheapest
//! blocking wake-up Linux has). Both floors show what any blocking design can reach on this
//! machine at the given rate: the gap between samples decides how deeply the idle core sleeps.
//! Every process of the bench holds the pipeline's CPU wake-up latency request
//! (`ipc.cpu_dma_latency_us`, `--cpu-dma-latency-us -1` for none); the first line says which
//! applied. Prints p50/p95/p99/max; asserts nothing.
//!   target/release/mimic-ipc-bench --rate-hz 200 ; target/release/mimic-ipc-bench --rate-hz 2000

use std::os::unix::net::UnixDatagram;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Parser;
use mimic_common::clock::monotonic_ns;
use mimic_common::config::PipelineConfig;
use mimic_common::{FrameHeader, PixelFormat, PoseLandmarks};
use mimic_transport::cpu_latency;
use mimic_transport::{Transport, Waiter, Wake};

#[derive(Parser)]
#[command(name = "mimic-ipc-bench", about = "One-way IPC latency of a landmark sample and a 1280x720 frame")]
struct Args {
    /// Samples per kind.
    #[arg(long, default_value_t = 2000)]
    samples: usize,
    /// Publishing rate (the subscriber sleeps in its wait between samples, like the pipeline).
    #[arg(long, default_value_t = 200.0)]
    rate_hz: f64,
    /// How the subscriber blocks: `waitset` (the services' Waiter) or `listener` (the event
    /// listener's own timed wait, one input only).
    #[arg(long, default_value = "waitset")]
    wait: String,
    /// Kinds to measure, comma separated: pose, frame, socket (the bare-socket floor), futex
    /// (the shared-memory futex floor).
    #[arg(long, default_value = "pose,frame,socket,futex")]
    kinds: String,
    /// The samples are taken in this many rounds that cycle through the kinds, so that every
    /// kind sees the same machine load (on a shared machine the load changes within seconds).
    #[arg(long, default_value_t = 8)]
    rounds: usize,
    /// The PM QoS wake-up latency request every process of the bench holds (what
    /// `ipc.cpu_dma_latency_us` in config/pipeline.toml asks of the pipeline; -1 = none, to
    /// measure the kernel's own idle policy). Default: the config's value.
    #[arg(long, allow_negative_numbers = true)]
    cpu_dma_latency_us: Option<i32>,
    /// Internal: run as the subscriber of `kind` in `domain`.
    #[arg(long, hide = true)]
    subscriber: Option<String>,
    #[arg(long, hide = true)]
    domain: Option<String>,
}

/// A subscriber that got samples and then none for this long reports what it got.
const SILENCE: Duration = Duration::from_secs(1);

/// Samples each subscriber process takes before its figures count.
const WARMUP_SAMPLES: usize = 10;

fn config(domain: &str, cpu_dma_latency_us: Option<i32>) -> Result<PipelineConfig> {
    let mut cfg = PipelineConfig::load_with_overrides(None, Some(domain))?;
    cfg.capture.max_frame_bytes = cfg.capture.max_frame_bytes.max(1280 * 720 * 3);
    if let Some(us) = cpu_dma_latency_us {
        cfg.ipc.cpu_dma_latency_us = us;
    }
    Ok(cfg)
}

fn percentile(sorted: &[u64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1] as f64 / 1000.0
}

fn summary(what: &str, mut ns: Vec<u64>) -> String {
    ns.sort_unstable();
    format!(
        "{what}: n={} p50={:.1} us p95={:.1} us p99={:.1} us max={:.1} us",
        ns.len(),
        percentile(&ns, 0.5),
        percentile(&ns, 0.95),
        percentile(&ns, 0.99),
        *ns.last().unwrap_or(&0) as f64 / 1000.0
    )
}

fn socket_path(domain: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("{domain}-floor.sock"))
}

fn futex_path(domain: &str) -> std::path::PathBuf {
    std::path::Path::new("/dev/shm").join(format!("{domain}-floor.futex"))
}

/// The futex floor's shared page: a sequence counter the subscriber sleeps on and the
/// publisher's stamp of the latest sample. Both processes map the same file (MAP_SHARED), so
/// the futex is a shared (not FUTEX_PRIVATE) one, keyed by the page.
struct FutexPage {
    ptr: *mut libc::c_void,
}

#[repr(C)]
struct FutexLayout {
    seq: std::sync::atomic::AtomicU32,
    _pad: u32,
    stamp_ns: std::sync::atomic::AtomicU64,
}

const FUTEX_PAGE_BYTES: usize = 4096;

impl FutexPage {
    /// Maps `path`, creating it (zeroed, one page) when `create`.
    fn map(path: &std::path::Path, create: bool) -> Result<Self> {
        use std::os::fd::AsRawFd;
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(create)
            .truncate(create)
            .open(path)
            .with_context(|| format!("opening {}", path.display()))?;
        if create {
            file.set_len(FUTEX_PAGE_BYTES as u64)?;
        }
        // SAFETY: maps one page of a file we hold open; the mapping outlives the fd (allowed)
        // and is unmapped in Drop; nothing else aliases it in this process.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                FUTEX_PAGE_BYTES,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            bail!("mmap of {}: {}", path.display(), std::io::Error::last_os_error());
        }
        Ok(Self { ptr })
    }

    fn layout(&self) -> &FutexLayout {
        // SAFETY: the page is at least size_of::<FutexLayout>() bytes, page aligned, zero
        // initialised (a valid FutexLayout), and only accessed through atomics.
        unsafe { &*(self.ptr as *const FutexLayout) }
    }

    /// FUTEX_WAIT while the counter still reads `seen`, at most `timeout`.
    fn wait(&self, seen: u32, timeout: Duration) {
        let ts = libc::timespec { tv_sec: timeout.as_secs() as libc::time_t, tv_nsec: timeout.subsec_nanos() as _ };
        // SAFETY: the futex word is a live u32 in our mapping; the timespec outlives the call.
        // EAGAIN (the value moved on), EINTR and ETIMEDOUT all mean "look again".
        unsafe {
            libc::syscall(libc::SYS_futex, &self.layout().seq as *const _ as *const u32, libc::FUTEX_WAIT, seen, &ts);
        }
    }

    /// Stamps, bumps the counter and wakes one waiter.
    fn post(&self, stamp_ns: u64) {
        use std::sync::atomic::Ordering;
        let l = self.layout();
        l.stamp_ns.store(stamp_ns, Ordering::Relaxed);
        l.seq.fetch_add(1, Ordering::Release);
        // SAFETY: as in `wait`; FUTEX_WAKE reads no memory besides the futex word's key.
        unsafe {
            libc::syscall(libc::SYS_futex, &l.seq as *const _ as *const u32, libc::FUTEX_WAKE, 1);
        }
    }
}

impl Drop for FutexPage {
    fn drop(&mut self) {
        // SAFETY: unmaps the page mapped in `map`, which no reference outlives.
        unsafe { libc::munmap(self.ptr, FUTEX_PAGE_BYTES) };
    }
}

fn subscriber(kind: &str, domain: &str, samples: usize, use_listener: bool, latency_us: Option<i32>) -> Result<()> {
    let cfg = config(domain, latency_us)?;
    let t = Transport::open(&cfg, "bench-sub")?;
    let waiter = Waiter::new()?;
    let mut lat = Vec::with_capacity(samples);
    let mut last_sample = std::time::Instant::now();
    let label = match kind {
        "pose" => {
            let sub = t.sample_subscriber::<PoseLandmarks>(&cfg.topics.pose, 4)?;
            let _g = waiter.attach(sub.listener())?;
            println!("ready");
            while lat.len() < samples {
                if use_listener {
                    match sub.receive_timeout(Duration::from_secs(1))? {
                        Some(s) => lat.push(monotonic_ns().saturating_sub(s.meta.published_ns)),
                        None if !lat.is_empty() => break, // the rest were lost: reported
                        None => bail!("no sample for 1 s"),
                    }
                    continue;
                }
                // Like the services: block unless something is queued, then drain.
                if waiter.wait_for(&[&sub], Duration::from_millis(200))? == Wake::Shutdown {
                    bail!("interrupted");
                }
                while let Some(s) = sub.receive()? {
                    lat.push(monotonic_ns().saturating_sub(s.meta.published_ns));
                    last_sample = std::time::Instant::now();
                }
                if last_sample.elapsed() > SILENCE {
                    if lat.is_empty() {
                        bail!("no sample for {SILENCE:?}");
                    }
                    break; // the rest were lost: reported
                }
            }
            "pose landmarks (2.7 KB)"
        }
        "frame" => {
            let sub = t.frame_subscriber(2)?;
            let _g = waiter.attach(sub.listener())?;
            println!("ready");
            while lat.len() < samples {
                if waiter.wait_for(&[&sub], Duration::from_millis(200))? == Wake::Shutdown {
                    bail!("interrupted");
                }
                while let Some(f) = sub.receive()? {
                    last_sample = std::time::Instant::now();
                    let now = monotonic_ns();
                    // Touch the pixels so the frame is really there.
                    std::hint::black_box(f.payload()[f.payload().len() / 2]);
                    lat.push(now.saturating_sub(f.user_header().published_ns));
                }
                if last_sample.elapsed() > SILENCE {
                    if lat.is_empty() {
                        bail!("no frame for {SILENCE:?}");
                    }
                    break; // the rest were lost: reported
                }
            }
            "1280x720 RGB frame (2.76 MB)"
        }
        "socket" => {
            let path = socket_path(domain);
            let _ = std::fs::remove_file(&path);
            let socket = UnixDatagram::bind(&path).context("binding the floor socket")?;
            socket.set_read_timeout(Some(Duration::from_secs(10)))?;
            println!("ready");
            let mut buf = [0u8; 8];
            while lat.len() < samples {
                let n = socket.recv(&mut buf).context("no datagram for 10 s")?;
                if n == 8 {
                    lat.push(monotonic_ns().saturating_sub(u64::from_ne_bytes(buf)));
                }
            }
            let _ = std::fs::remove_file(&path);
            "floor: bare unix datagram wake-up, no iceoryx2"
        }
        "futex" => {
            use std::sync::atomic::Ordering;
            let page = FutexPage::map(&futex_path(domain), false)?;
            let mut seen = page.layout().seq.load(Ordering::Acquire);
            println!("ready");
            while lat.len() < samples {
                let now_seq = page.layout().seq.load(Ordering::Acquire);
                if now_seq == seen {
                    page.wait(seen, Duration::from_millis(200));
                    if !lat.is_empty() && last_sample.elapsed() > SILENCE {
                        break; // the rest were lost (two posts between two looks): reported
                    }
                    if last_sample.elapsed() > Duration::from_secs(10) {
                        bail!("no futex wake-up for 10 s");
                    }
                    continue;
                }
                let now = monotonic_ns();
                lat.push(now.saturating_sub(page.layout().stamp_ns.load(Ordering::Relaxed)));
                last_sample = std::time::Instant::now();
                seen = now_seq;
            }
            "floor: futex wake-up on a shared-memory counter, no iceoryx2"
        }
        other => bail!("unknown kind {other}"),
    };
    // Raw values for the parent, which pools the rounds; the first samples of a fresh process
    // (first touches of its mappings) are warm-up.
    let values: Vec<String> = lat.iter().skip(WARMUP_SAMPLES).map(u64::to_string).collect();
    println!("{label}\t{}", values.join(" "));
    Ok(())
}

fn main() -> Result<()> {
    let args = Args::parse();
    if let (Some(kind), Some(domain)) = (&args.subscriber, &args.domain) {
        return subscriber(kind, domain, args.samples, args.wait == "listener", args.cpu_dma_latency_us);
    }
    let domain = format!("bench{}", std::process::id());
    let cfg = config(&domain, args.cpu_dma_latency_us)?;
    // Its request lasts the whole run, so the floors (no transport of their own) see it too.
    let t = Transport::open(&cfg, "bench-pub")?;
    let effective = cpu_latency::effective_us().map_or("unreadable".to_string(), |us| format!("{us} us"));
    match t.cpu_latency_request_us() {
        Some(us) => println!("CPU wake-up latency: holding a request for {us} us (effective {effective})"),
        None => println!(
            "CPU wake-up latency: no request held (ipc.cpu_dma_latency_us = {}; effective {effective})",
            cfg.ipc.cpu_dma_latency_us
        ),
    }
    let period = Duration::from_secs_f64(1.0 / args.rate_hz);
    let rounds = args.rounds.clamp(1, args.samples.max(1));
    let per_round = args.samples.div_ceil(rounds);
    println!(
        "{} samples per kind at {} Hz in {rounds} rounds, subscriber waits on {}",
        per_round * rounds,
        args.rate_hz,
        args.wait
    );
    let kinds: Vec<&str> = args.kinds.split(',').map(str::trim).filter(|k| !k.is_empty()).collect();
    // Per kind: (label, latencies, publisher's send + notify).
    let mut pooled: Vec<(String, Vec<u64>, Vec<u64>)> = vec![(String::new(), Vec::new(), Vec::new()); kinds.len()];
    // The publishers outlive the rounds: samples still queued when a publisher goes away are
    // lost with it (each round's subscriber exits before the next one starts).
    let pose_pub =
        kinds.contains(&"pose").then(|| t.sample_publisher::<PoseLandmarks>(&cfg.topics.pose)).transpose()?;
    let frame_pub = kinds.contains(&"frame").then(|| t.frame_publisher(1280 * 720 * 3)).transpose()?;
    let futex_page = kinds.contains(&"futex").then(|| FutexPage::map(&futex_path(&domain), true)).transpose()?;
    for round in 0..rounds * kinds.len() {
        let (slot, kind) = (round % kinds.len(), kinds[round % kinds.len()]);
        let samples = per_round + WARMUP_SAMPLES;
        let mut child = std::process::Command::new(std::env::current_exe()?)
            .args(["--subscriber", kind, "--domain", &domain, "--samples", &samples.to_string(), "--wait", &args.wait])
            .arg(format!("--cpu-dma-latency-us={}", cfg.ipc.cpu_dma_latency_us))
            .stdout(std::process::Stdio::piped())
            .spawn()
            .context("spawning the subscriber process")?;
        let mut out = std::io::BufReader::new(child.stdout.take().context("child stdout")?);
        let mut line = String::new();
        std::io::BufRead::read_line(&mut out, &mut line)?;
        if line.trim() != "ready" {
            bail!("subscriber did not start: {line}");
        }
        // The publisher's own time in send + notify (the subscriber cannot see the sample sooner).
        let mut publish_cost = Vec::with_capacity(samples);
        match kind {
            "pose" => {
                let p = pose_pub.as_ref().context("pose publisher")?;
                while p.subscriber_count() == 0 {
                    std::thread::sleep(Duration::from_millis(1));
                }
                let mut pose = PoseLandmarks { person_present: 1, ..Default::default() };
                for i in 0..samples {
                    pose.meta.frame_id = i as u64;
                    let stamp = p.publish(&pose)?;
                    publish_cost.push(monotonic_ns().saturating_sub(stamp));
                    std::thread::sleep(period);
                }
            }
            "frame" => {
                let p = frame_pub.as_ref().context("frame publisher")?;
                while p.subscriber_count() == 0 {
                    std::thread::sleep(Duration::from_millis(1));
                }
                for i in 0..samples {
                    let header = FrameHeader {
                        frame_id: i as u64,
                        width: 1280,
                        height: 720,
                        stride: 1280 * 3,
                        pixel_format: PixelFormat::Rgb8 as u32,
                        ..FrameHeader::default()
                    };
                    // A decoder writes the slot in place; here one byte per row stands in for it
                    // (before the stamp: filling is not part of the latency).
                    let sent = p
                        .publish_with(header, |px| {
                            for row in px.chunks_mut(1280 * 3) {
                                row[0] = i as u8;
                            }
                            Ok::<(), ()>(())
                        })?
                        .map_err(|_| anyhow::anyhow!("fill failed"))?;
                    publish_cost.push(monotonic_ns().saturating_sub(sent.published_ns));
                    std::thread::sleep(period);
                }
            }
            "socket" => {
                let socket = UnixDatagram::unbound()?;
                let path = socket_path(&domain);
                for _ in 0..samples {
                    let stamp = monotonic_ns();
                    socket.send_to(&stamp.to_ne_bytes(), &path).context("sending to the floor socket")?;
                    publish_cost.push(monotonic_ns().saturating_sub(stamp));
                    std::thread::sleep(period);
                }
            }
            "futex" => {
                let page = futex_page.as_ref().context("futex page")?;
                for _ in 0..samples {
                    let stamp = monotonic_ns();
                    page.post(stamp);
                    publish_cost.push(monotonic_ns().saturating_sub(stamp));
                    std::thread::sleep(period);
                }
            }
            other => bail!("unknown kind {other}"),
        }
        let mut rest = String::new();
        std::io::Read::read_to_string(&mut out, &mut rest)?;
        if !child.wait()?.success() {
            bail!("the {kind} subscriber failed: {rest}");
        }
        let (label, values) = rest.trim_end().split_once('\t').context("subscriber printed no figures")?;
        let entry = &mut pooled[slot];
        entry.0 = label.to_string();
        entry.1.extend(values.split_whitespace().filter_map(|v| v.parse::<u64>().ok()));
        entry.2.extend(publish_cost.into_iter().skip(WARMUP_SAMPLES));
    }
    if futex_page.is_some() {
        let _ = std::fs::remove_file(futex_path(&domain));
    }
    for (label, latencies, publish_cost) in pooled {
        let lost = publish_cost.len().saturating_sub(latencies.len());
        println!("{}{}", summary(&label, latencies), if lost > 0 { format!(" LOST {lost}") } else { String::new() });
        println!("  {}", summary("publisher's send + notify", publish_cost));
    }
    Ok(())
}
