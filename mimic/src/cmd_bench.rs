//! `mimic bench`: the speed of this machine in one table. The CPU and the precision each
//! landmark model runs in here; the pose and hands stages' CPU per frame, ours against
//! MediaPipe 0.10.14 Python alternating on the same frames (the bundled gesture, video mode);
//! the pipeline's capacity and its capture -> goal latency at 30 fps, against the targets that
//! MediaPipe's own time on this machine sets. Prints markdown; nothing is asserted.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use mimic_common::samples::HandData;
use mimic_hands::{HandEstimator, HandsConfig};
use mimic_pose::{PoseConfig, PoseEstimator};
use mimic_recorder::reader::Recording;
use mimic_recorder::TopicKind;
use mimic_vision::image_ops::{decode_image_file, ImageView, RgbImage};

#[derive(clap::Args)]
pub struct Args {
    /// Alternating passes of ours and MediaPipe's over the frames, per stage.
    #[arg(long, default_value_t = 2)]
    passes: usize,
    /// Plays of the bundled gesture in each pipeline run.
    #[arg(long, default_value_t = 3)]
    loop_count: u32,
    /// A Python with mediapipe==0.10.14 [default: $MIMIC_PYTHON, else .venv-reference/bin/python,
    /// which `scripts/setup.sh --reference` makes].
    #[arg(long)]
    python: Option<PathBuf>,
    /// Ours only: no MediaPipe timings, ratios or targets.
    #[arg(long)]
    no_mediapipe: bool,
    /// No pipeline runs (capacity, latency at 30 fps).
    #[arg(long)]
    no_pipeline: bool,
    /// Also write the report to this file.
    #[arg(long)]
    output: Option<PathBuf>,
}

/// Per-frame milliseconds of one stage over all passes.
#[derive(Debug, Default, Clone)]
struct Timings {
    cpu_ms: Vec<f64>,
    wall_ms: Vec<f64>,
}

impl Timings {
    fn extend(&mut self, other: Timings) {
        self.cpu_ms.extend(other.cpu_ms);
        self.wall_ms.extend(other.wall_ms);
    }
}

fn median(v: &[f64]) -> Option<f64> {
    percentile(v, 0.5)
}

/// Nearest rank, as the stage benches.
fn percentile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    Some(s[((s.len() - 1) as f64 * q).round() as usize])
}

fn process_cpu_ms() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec we pass and nothing else.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 * 1e-6
}

/// Keeps the calling thread (and what it spawns) on one CPU while it lives, as the pipeline's
/// single-threaded stages run, so that both sides' CPU per frame is one core's work.
struct OneCpu {
    previous: Option<libc::cpu_set_t>,
}

impl OneCpu {
    fn pin(cpu: usize) -> Self {
        // SAFETY: cpu_set_t is plain data; the calls read or write only the set we pass.
        unsafe {
            let mut previous: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut previous) != 0 {
                return Self { previous: None };
            }
            let mut one: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut one);
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &one) != 0 {
                return Self { previous: None };
            }
            Self { previous: Some(previous) }
        }
    }
}

impl Drop for OneCpu {
    fn drop(&mut self) {
        if let Some(set) = &self.previous {
            // SAFETY: restores the set read in `pin`.
            unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set) };
        }
    }
}

/// The first CPU this process may run on.
fn first_allowed_cpu() -> usize {
    // SAFETY: as in OneCpu::pin.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) == 0 {
            if let Some(c) = (0..libc::CPU_SETSIZE as usize).find(|&c| libc::CPU_ISSET(c, &set)) {
                return c;
            }
        }
    }
    0
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StageKind {
    Pose,
    Hands,
}

impl StageKind {
    fn name(self) -> &'static str {
        match self {
            Self::Pose => "pose",
            Self::Hands => "hands",
        }
    }
}

/// Runs one frame through a stage at a timestamp (ns).
type StageRun = Box<dyn FnMut(ImageView<'_>, u64) -> Result<()>>;

/// One pass of our stage over the frames in video mode, as the service runs it (its shipped
/// config, one thread): a warm-up frame, a blank frame that loses the track (as MediaPipe's
/// side does), then every frame timed.
fn our_pass(stage: StageKind, frames: &[RgbImage]) -> Result<Timings> {
    let blank = RgbImage { width: frames[0].width, height: frames[0].height, data: vec![0; frames[0].data.len()] };
    let frame_ns = 33_333_333u64;
    let mut run: StageRun = match stage {
        StageKind::Pose => {
            let cfg = PoseConfig { mode: mimic_pose::RunMode::Video, ..PoseConfig::load_default()? };
            let mut e = PoseEstimator::new(&cfg).context("loading the pose models (run scripts/setup.sh)")?;
            Box::new(move |v, t| e.process(v, t).map(|_| ()).map_err(Into::into))
        }
        StageKind::Hands => {
            let cfg = HandsConfig { mode: mimic_hands::RunMode::Video, ..HandsConfig::load_default()? };
            let mut e = HandEstimator::new(&cfg).context("loading the hand models (run scripts/setup.sh)")?;
            Box::new(move |v, t| e.process(v, t).map(|_| ()).map_err(Into::into))
        }
    };
    run(frames[0].view(), 0)?;
    run(blank.view(), frame_ns)?;
    let mut t = Timings::default();
    for (i, f) in frames.iter().enumerate() {
        let (c0, w0) = (process_cpu_ms(), std::time::Instant::now());
        run(f.view(), (i as u64 + 2) * frame_ns)?;
        t.cpu_ms.push(process_cpu_ms() - c0);
        t.wall_ms.push(w0.elapsed().as_secs_f64() * 1e3);
    }
    Ok(t)
}

#[derive(serde::Deserialize)]
struct MediaPipeLine {
    wall_ms: Vec<f64>,
    cpu_ms: Vec<f64>,
}

/// One pass of MediaPipe's legacy stage (services/pose/benches/mediapipe_bench.py) on the same
/// frames, on the same CPU as ours.
fn mediapipe_pass(python: &Path, stage: StageKind, frames_dir: &Path, cpu: usize) -> Result<Timings> {
    use std::os::unix::process::CommandExt;
    let script = mimic_common::config::repo_root().join("services/pose/benches/mediapipe_bench.py");
    let mut cmd = Command::new(python);
    cmd.arg(&script)
        .args(["--stage", stage.name(), "--repeats", "1", "--json", "--frames"])
        .arg(frames_dir)
        .env("MIMIC_SHARED_DIR", mimic_common::config::shared_dir());
    // SAFETY: sched_setaffinity is async-signal-safe and touches only the set we pass.
    unsafe {
        cmd.pre_exec(move || {
            let mut one: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut one);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &one);
            Ok(())
        });
    }
    let out = cmd.output().with_context(|| format!("running {} {}", python.display(), script.display()))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let tail: Vec<&str> = err.lines().rev().take(5).collect();
        bail!(
            "MediaPipe's {} bench failed ({}): {}",
            stage.name(),
            out.status,
            tail.into_iter().rev().collect::<Vec<_>>().join(" | ")
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().rev().find(|l| l.starts_with('{')).context("MediaPipe's bench printed no JSON line")?;
    let m: MediaPipeLine = serde_json::from_str(line).context("MediaPipe's bench output")?;
    Ok(Timings { cpu_ms: m.cpu_ms, wall_ms: m.wall_ms })
}

/// The Python that has MediaPipe 0.10.14: --python, $MIMIC_PYTHON, .venv-reference.
fn reference_python(explicit: Option<PathBuf>) -> Result<PathBuf> {
    let p = explicit
        .or_else(|| std::env::var_os("MIMIC_PYTHON").map(PathBuf::from).filter(|p| !p.as_os_str().is_empty()))
        .unwrap_or_else(|| mimic_common::config::repo_root().join(".venv-reference/bin/python"));
    let ok = Command::new(&p).args(["-c", "import mediapipe"]).output().is_ok_and(|o| o.status.success());
    if !ok {
        bail!(
            "{} has no mediapipe: run `scripts/setup.sh --reference` (makes .venv-reference with mediapipe 0.10.14), \
             pass --python, or --no-mediapipe for our figures alone",
            p.display()
        );
    }
    Ok(p)
}

/// What one pipeline run on the bundled gesture gave.
#[derive(Debug, Clone)]
struct PipelineRun {
    frames: usize,
    goals: usize,
    goals_fps: f64,
    hands_fresh: usize,
    hands_tracked: usize,
    p50_ms: Option<f64>,
    p95_ms: Option<f64>,
}

/// `mimic launch --source samples/gesture --rate-fps RATE --loop-count N --record`, in a domain
/// of its own, then the recording's counts and latencies.
fn pipeline_run(frames_dir: &Path, rate_fps: f64, loop_count: u32, tag: &str) -> Result<PipelineRun> {
    let dir = tempfile::tempdir().context("temporary folder")?;
    let rec_path = dir.path().join(format!("bench-{tag}.mcap"));
    let domain = format!("bench{}{tag}", std::process::id());
    let exe = std::env::current_exe().context("locating the mimic executable")?;
    let out = Command::new(&exe)
        .arg("launch")
        .arg("--source")
        .arg(frames_dir)
        .args(["--rate-fps", &rate_fps.to_string(), "--loop-count", &loop_count.to_string(), "--domain", &domain])
        .arg("--record")
        .arg(&rec_path)
        .output()
        .context("running mimic launch")?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let tail: Vec<&str> = err.lines().rev().take(8).collect();
        bail!("mimic launch failed ({}): {}", out.status, tail.into_iter().rev().collect::<Vec<_>>().join("\n"));
    }
    let rec = Recording::open(&rec_path)?;
    let profile = mimic_recorder::profile::profile(&rec);
    let e2e = profile.end_to_end.as_ref();
    let goals: Vec<_> = rec.of_kind(TopicKind::Angles).collect();
    let (mut fresh, mut tracked) = (0, 0);
    for s in &goals {
        if let mimic_recorder::AnySample::Angles(a) = &s.sample {
            match a.hand_data() {
                HandData::Fresh => fresh += 1,
                HandData::Tracked => tracked += 1,
                HandData::None => {}
            }
        }
    }
    let first_capture = rec.of_kind(TopicKind::Goals).map(|s| s.sample.meta().capture_ns).min();
    let last_goal = rec.of_kind(TopicKind::Goals).map(|s| s.sample.meta().published_ns).max();
    let n_goals = e2e.map_or(0, |s| s.count);
    let goals_fps = match (first_capture, last_goal) {
        (Some(a), Some(b)) if b > a && n_goals > 1 => n_goals as f64 / ((b - a) as f64 / 1e9),
        _ => 0.0,
    };
    Ok(PipelineRun {
        frames: profile.source_frames,
        goals: n_goals,
        goals_fps,
        hands_fresh: fresh,
        hands_tracked: tracked,
        p50_ms: e2e.and_then(|s| s.since_capture.as_ref()).map(|l| l.p50_ms),
        p95_ms: e2e.and_then(|s| s.since_capture.as_ref()).map(|l| l.p95_ms),
    })
}

fn fmt(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.1}"))
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

pub fn run(args: Args) -> Result<()> {
    if args.passes == 0 {
        bail!("--passes must be at least 1");
    }
    let cpu = mimic_vision::cpu::host();
    let python = if args.no_mediapipe { None } else { Some(reference_python(args.python.clone())?) };
    let frames_dir = mimic_common::config::resolve_in_repo(Path::new("samples/gesture"));
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&frames_dir)
        .with_context(|| format!("cannot read the bundled sample {}", frames_dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("jpg")))
        .collect();
    paths.sort();
    let frames: Vec<RgbImage> =
        paths.iter().map(|p| decode_image_file(p).with_context(|| p.display().to_string())).collect::<Result<_>>()?;
    if frames.is_empty() {
        bail!("no .jpg frames in {}", frames_dir.display());
    }
    let pose_cfg = PoseConfig::load_default()?;
    let hands_cfg = HandsConfig::load_default()?;
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());

    let mut report = String::new();
    let _ = writeln!(report, "### {} ({}, {cpus} CPUs)\n", cpu.model, cpu.arch);
    let _ = writeln!(report, "- features: {}; int8 arithmetic: {}", cpu.features_text(), cpu.int8.name());
    let _ = writeln!(
        report,
        "- landmark models in video mode: pose {}, hands {}",
        pose_cfg.landmark_precision.describe(true),
        hands_cfg.landmark_precision.describe(true)
    );
    let _ = writeln!(
        report,
        "- command: `mimic bench --passes {} --loop-count {}`; load average before: {}\n",
        args.passes,
        args.loop_count,
        load_average()
    );
    eprintln!("bench: {}", cpu.summary());

    // Stages: ours and MediaPipe's alternating, each pass on the same CPU.
    let core = first_allowed_cpu();
    let mut ours = [Timings::default(), Timings::default()];
    let mut theirs = [Timings::default(), Timings::default()];
    for pass in 1..=args.passes {
        for (i, stage) in [StageKind::Pose, StageKind::Hands].into_iter().enumerate() {
            eprintln!("bench: pass {pass}/{}: {} (ours)", args.passes, stage.name());
            {
                let _pin = OneCpu::pin(core);
                ours[i].extend(our_pass(stage, &frames)?);
            }
            if let Some(py) = &python {
                eprintln!("bench: pass {pass}/{}: {} (MediaPipe 0.10.14)", args.passes, stage.name());
                theirs[i].extend(mediapipe_pass(py, stage, &frames_dir, core)?);
            }
        }
    }
    let _ = writeln!(
        report,
        "| stage, video mode, {} frames x {} passes, one CPU | ours CPU ms p50 (p95) | MediaPipe 0.10.14 CPU ms p50 (p95) | MediaPipe / ours |",
        frames.len(),
        args.passes
    );
    let _ = writeln!(report, "|---|---:|---:|---:|");
    let mut sums = [0.0f64; 2];
    let mut sums_ok = true;
    for (i, stage) in [StageKind::Pose, StageKind::Hands].into_iter().enumerate() {
        let (o, t) = (median(&ours[i].cpu_ms), median(&theirs[i].cpu_ms));
        sums[0] += o.unwrap_or(0.0);
        match t {
            Some(t) => sums[1] += t,
            None => sums_ok = false,
        }
        let ratio = match (o, t) {
            (Some(o), Some(t)) if o > 0.0 => format!("{:.2}x", t / o),
            _ => "-".into(),
        };
        let _ = writeln!(
            report,
            "| {} | {} ({}) | {} ({}) | {ratio} |",
            stage.name(),
            fmt(o),
            fmt(percentile(&ours[i].cpu_ms, 0.95)),
            fmt(t),
            fmt(percentile(&theirs[i].cpu_ms, 0.95))
        );
    }
    let t_mp = (sums_ok && python.is_some()).then_some(sums[1]);
    let _ = writeln!(
        report,
        "| pose + hands | {:.1} | {} | {} |\n",
        sums[0],
        t_mp.map_or("-".into(), |t| format!("{t:.1} (= T_mp)")),
        t_mp.map_or("-".into(), |t| format!("{:.2}x", t / sums[0].max(1e-9)))
    );

    if !args.no_pipeline {
        eprintln!("bench: pipeline capacity (--rate-fps 0)");
        let capacity = pipeline_run(&frames_dir, 0.0, args.loop_count, "cap")?;
        eprintln!("bench: pipeline at 30 fps");
        let live = pipeline_run(&frames_dir, 30.0, args.loop_count, "30")?;
        let pct = |n: usize| if live.goals > 0 { 100.0 * n as f64 / live.goals as f64 } else { 0.0 };
        let _ = writeln!(
            report,
            "| pipeline, samples/gesture x {}, 1280x720, shipped config | measured | target (T_mp = MediaPipe's pose + hands) |",
            args.loop_count
        );
        let _ = writeln!(report, "|---|---:|---|");
        let _ = writeln!(
            report,
            "| capacity (`--rate-fps 0`): goals / frames, goals FPS | {} / {}, {:.1} | |",
            capacity.goals, capacity.frames, capacity.goals_fps
        );
        let goal_target = t_mp.map(|t| (30.0f64).min(2.5 / (t / 1e3)));
        let _ = writeln!(
            report,
            "| at 30 fps: goals / frames, goals FPS | {} / {}, {:.1} | {} |",
            live.goals,
            live.frames,
            live.goals_fps,
            goal_target.map_or("-".into(), |g| format!(">= min(30, 2.5 / T_mp) = {g:.1} FPS"))
        );
        let _ = writeln!(
            report,
            "| at 30 fps: goals with hand data (fresh + tracked) | {:.1}% ({:.1}% + {:.1}%) | >= 90% |",
            pct(live.hands_fresh + live.hands_tracked),
            pct(live.hands_fresh),
            pct(live.hands_tracked)
        );
        let _ = writeln!(
            report,
            "| at 30 fps: capture -> goal p50 / p95 ms | {} / {} | {} |",
            fmt(live.p50_ms),
            fmt(live.p95_ms),
            t_mp.map_or("-".into(), |t| format!("p50 <= 0.6 T_mp = {:.1} ms", 0.6 * t))
        );
        let _ = writeln!(report, "\nload average after: {}", load_average());
    }
    print!("{report}");
    if let Some(path) = &args.output {
        std::fs::write(path, &report).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let v = [5.0, 1.0, 3.0, 2.0, 4.0];
        assert_eq!(median(&v), Some(3.0));
        assert_eq!(percentile(&v, 0.95), Some(5.0));
        assert_eq!(percentile(&v, 0.0), Some(1.0));
        assert_eq!(median(&[]), None);
    }
}
