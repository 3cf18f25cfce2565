//! `mimic replay`: publishes a recorded session's topics back onto the pipeline.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use mimic_common::config::PipelineConfig;
use mimic_recorder::reader::Recording;
use mimic_recorder::replay::{replay, ReplayOptions, DEFAULT_TOPICS};
use mimic_transport::Transport;

#[derive(clap::Args)]
pub struct Args {
    /// The recording (.mcap).
    session: PathBuf,
    /// Speed over the recorded pace (2 = twice as fast).
    #[arg(long, default_value_t = 1.0, conflicts_with = "as_fast_as_possible")]
    speed: f64,
    /// Publish without pauses: as fast as the slowest subscriber takes landmarks, angles, goals
    /// and robot state (none is lost); frames go out at once (pose/hands take the newest).
    #[arg(long)]
    as_fast_as_possible: bool,
    /// Topics to publish, a comma-separated list of frames, pose, hands, angles, goals,
    /// robot_state [default: frames,pose,hands].
    #[arg(long, value_name = "TOPIC,...")]
    topics: Option<String>,
    /// Wait until this many subscribers are on the first replayed topic.
    #[arg(long, default_value_t = 0)]
    wait_subscribers: usize,
    /// Pipeline config (topics, domain).
    #[arg(long, default_value_os_t = PipelineConfig::default_path())]
    config: PathBuf,
    /// iceoryx2 domain: pipelines in different domains never see each other [default: $MIMIC_DOMAIN,
    /// else ipc.domain of the pipeline config].
    #[arg(long)]
    domain: Option<String>,
    /// Watch the replay live in Foxglove: starts `mimic-live` on 127.0.0.1:8765 first.
    #[arg(long)]
    live: bool,
    /// Serve live on this HOST:PORT instead (implies --live).
    #[arg(long, value_name = "HOST:PORT")]
    live_addr: Option<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if !(args.speed.is_finite() && args.speed > 0.0) {
        anyhow::bail!("--speed must be a positive number, got {}", args.speed);
    }
    let topics = match &args.topics {
        Some(list) => mimic_recorder::parse_topics(list).map_err(anyhow::Error::msg)?,
        None => DEFAULT_TOPICS.to_vec(),
    };
    let cfg = PipelineConfig::load_with_overrides(Some(&args.config), args.domain.as_deref())?;
    // Read (and validate) the whole recording before joining the pipeline.
    let rec = Recording::open(&args.session)?;
    let transport = Transport::open(&cfg, "replay").context("joining the pipeline")?;
    let _live = match crate::launch::live_addr(args.live, args.live_addr.as_deref())? {
        Some(addr) => Some(crate::launch::LiveProcess::start(
            &crate::launch::default_bin_dir()?,
            &args.config,
            &transport,
            &addr,
            Duration::from_millis(cfg.launch.ready_timeout_ms),
        )?),
        None => None,
    };
    let opts = ReplayOptions {
        topics,
        speed: (!args.as_fast_as_possible).then_some(args.speed),
        wait_subscribers: args.wait_subscribers,
        linger: Duration::from_millis(cfg.capture.linger_after_end_ms),
        stall_timeout: Duration::from_secs(10),
    };
    let summary = replay(&transport, &rec, &opts)?;
    let published: Vec<String> = summary.published.iter().map(|(topic, n)| format!("{n} {topic}")).collect();
    let last = summary.last_frame_id.map(|f| format!(" up to frame {f}")).unwrap_or_default();
    let delivery = match summary.undelivered {
        0 => "every sample reached every subscriber".to_string(),
        n => format!("{n} sample sends missed a subscriber (one that attached late or stalled)"),
    };
    eprintln!("replayed {}{last}; {delivery}", published.join(", "));
    Ok(())
}
