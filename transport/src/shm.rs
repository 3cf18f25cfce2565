//! How much of /dev/shm a running pipeline's topics take, from the pipeline config: each
//! publisher owns one data segment of `max_subscribers * (subscriber queue + borrowed) + loaned`
//! samples (iceoryx2's `required_amount_of_samples_per_data_segment`), sized as [`node`]'s
//! services and ports are built. `mimic doctor` compares it with the free space.
//!
//! [`node`]: crate::node

use mimic_common::config::PipelineConfig;
use mimic_common::{ArmAngles, HandLandmarks, MotorGoals, PoseLandmarks, RobotState};

use crate::control::StageEvent;

/// Samples a subscriber may hold while it takes the next (`subscriber_max_borrowed_samples`).
const BORROWED: u64 = 2;
/// Samples a sample publisher may loan at once; a frame publisher loans one.
const SAMPLE_LOANED: u64 = 2;
const FRAME_LOANED: u64 = 1;
/// iceoryx2's bookkeeping beside each chunk, with alignment (an allowance: the test below checks
/// the estimate against what a publisher really maps).
const CHUNK_OVERHEAD: u64 = 64;
/// Processes that publish life-cycle events in a full pipeline: six stages and the launcher.
const CONTROL_PUBLISHERS: u64 = 7;
/// The control topic's port limit (node.rs `CONTROL_MAX_PORTS`).
const CONTROL_SUBSCRIBERS: u64 = 16;

/// One topic's share.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicShm {
    pub topic: String,
    pub bytes: u64,
}

fn segment(subscribers: u64, queue: u64, loaned: u64, sample_bytes: u64) -> u64 {
    (subscribers * (queue + BORROWED) + loaned) * (sample_bytes + CHUNK_OVERHEAD)
}

/// What each topic of a pipeline with this config maps in /dev/shm (one publisher per topic,
/// the frame slots at `capture.max_frame_bytes`).
pub fn pipeline_shm(cfg: &PipelineConfig) -> Vec<TopicShm> {
    let ipc = &cfg.ipc;
    let subscribers = ipc.max_subscribers as u64;
    let sample_queue = ipc.sample_queue.max(ipc.recorder_sample_queue) as u64;
    let frame_queue = ipc.frame_queue.max(ipc.recorder_frame_queue) as u64;
    let sample = |topic: &str, size: usize| TopicShm {
        topic: topic.to_string(),
        bytes: segment(subscribers, sample_queue, SAMPLE_LOANED, size as u64),
    };
    let t = &cfg.topics;
    vec![
        TopicShm {
            topic: t.frames.clone(),
            bytes: segment(
                subscribers,
                frame_queue,
                FRAME_LOANED,
                (cfg.capture.max_frame_bytes + std::mem::size_of::<mimic_common::FrameHeader>()) as u64,
            ),
        },
        sample(&t.pose, std::mem::size_of::<PoseLandmarks>()),
        sample(&t.hands, std::mem::size_of::<HandLandmarks>()),
        sample(&t.angles, std::mem::size_of::<ArmAngles>()),
        sample(&t.goals, std::mem::size_of::<MotorGoals>()),
        sample(&t.robot_state, std::mem::size_of::<RobotState>()),
        TopicShm {
            topic: t.control.clone(),
            bytes: CONTROL_PUBLISHERS
                * segment(
                    CONTROL_SUBSCRIBERS,
                    ipc.recorder_sample_queue as u64,
                    SAMPLE_LOANED,
                    std::mem::size_of::<StageEvent>() as u64,
                ),
        },
    ]
}

/// The files of `domain` in `dir` (iceoryx2 names every resource `<domain>_...`) and their sizes.
pub fn domain_files(dir: &std::path::Path, domain: &str) -> Vec<(std::path::PathBuf, u64)> {
    let prefix = format!("{domain}_");
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    entries
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .filter_map(|e| Some((e.path(), e.metadata().ok()?.len())))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Transport;

    /// A frame publisher maps what the estimate says it does (within the allowance for
    /// iceoryx2's management segments), so doctor's figure is the real one.
    #[test]
    fn the_frame_topics_estimate_matches_what_a_publisher_maps() {
        let mut cfg = PipelineConfig::load_with_overrides(None, None).unwrap();
        cfg.ipc.domain = format!("shmtest{}", std::process::id());
        cfg.ipc.cpu_dma_latency_us = -1;
        cfg.capture.max_frame_bytes = 1280 * 720 * 3;
        let shm = std::path::Path::new("/dev/shm");
        let before: u64 = domain_files(shm, &cfg.ipc.domain).iter().map(|(_, n)| n).sum();
        assert_eq!(before, 0);
        let transport = Transport::open(&cfg, "shmtest").unwrap();
        let publisher = transport.frame_publisher(cfg.capture.max_frame_bytes).unwrap();
        let mapped: u64 = domain_files(shm, &cfg.ipc.domain).iter().map(|(_, n)| n).sum();
        let estimate = pipeline_shm(&cfg).iter().find(|t| t.topic == cfg.topics.frames).unwrap().bytes;
        drop(publisher);
        drop(transport);
        assert!(
            mapped >= estimate * 95 / 100 && mapped <= estimate * 110 / 100,
            "mapped {mapped}, estimated {estimate}"
        );
    }
}
