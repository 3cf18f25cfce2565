//! How the hands stage sheds work when the CPU is short: the landmark models run on every
//! `stride`-th frame, the stride chosen from the stage's measured time per frame against the
//! camera's frame period. The first step of the pipeline's degradation order (docs/speed.md, "When the
//! CPU is short"): the pose still runs on every frame it can, and reconstruct carries the last
//! hands forward with the pose's wrist on the frames between (their goals say `tracked`).
//!
//! The stride is announced in every published sample (`HandLandmarks::frame_stride`), so that
//! reconstruct knows which frames will get hands and waits only for those, never for a frame the
//! stage will not take. Deterministic for a given sequence of costs: no randomness, no clock.

/// Share of the frame period (times the stride) the stage may spend on a frame: the rest is
/// slack for the cost's jitter, so a due frame is rarely missed.
const TARGET_SHARE: f64 = 0.85;
/// A smaller stride is taken only when it would leave this margin below the target.
const STEP_DOWN_MARGIN: f64 = 0.8;
/// Weight of the newest observation in the running averages of cost and period.
const EMA_WEIGHT: f64 = 0.2;

/// The stride controller of one hands stage.
#[derive(Debug, Clone)]
pub struct FrameBudget {
    max_stride: u32,
    stride: u32,
    /// Running average of the wall time per processed frame, in ns.
    cost_ns: Option<f64>,
    /// Running average of the capture period per frame id, in ns.
    period_ns: Option<f64>,
    /// The last frame seen (id, capture stamp), for the period.
    last_seen: Option<(u64, u64)>,
    /// The first frame id that is due.
    next_due: u64,
}

fn ema(old: Option<f64>, new: f64) -> f64 {
    old.map_or(new, |o| o + EMA_WEIGHT * (new - o))
}

impl FrameBudget {
    /// `max_stride` 1 never sheds (every frame the stage receives is processed).
    pub fn new(max_stride: u32) -> Self {
        Self { max_stride: max_stride.max(1), stride: 1, cost_ns: None, period_ns: None, last_seen: None, next_due: 0 }
    }

    /// The stride in force: the landmark models run on every `stride`-th frame.
    pub fn stride(&self) -> u32 {
        self.stride
    }

    /// Whether the stage should process this frame. Every frame the stage receives passes
    /// through here (also the ones it skips), so the frame period is measured on all of them.
    pub fn is_due(&mut self, frame_id: u64, capture_ns: u64) -> bool {
        match self.last_seen {
            // A source that starts again (ids from 0): a new run, the learnt cost kept.
            Some((id, _)) if frame_id < id => {
                self.next_due = 0;
                self.period_ns = None;
            }
            Some((id, t)) if frame_id > id && capture_ns > t => {
                let per_frame = (capture_ns - t) as f64 / (frame_id - id) as f64;
                self.period_ns = Some(ema(self.period_ns, per_frame));
            }
            _ => {}
        }
        self.last_seen = Some((frame_id, capture_ns));
        frame_id >= self.next_due
    }

    /// After processing frame `frame_id` in `cost_ns` of wall time: updates the stride and the
    /// next due frame, and returns the stride.
    pub fn processed(&mut self, frame_id: u64, cost_ns: u64) -> u32 {
        let cost = ema(self.cost_ns, cost_ns as f64);
        self.cost_ns = Some(cost);
        if let Some(period) = self.period_ns.filter(|p| *p > 0.0) {
            let needed = cost / (TARGET_SHARE * period);
            if needed > self.stride as f64 {
                self.stride = (needed.ceil() as u32).min(self.max_stride);
            } else if self.stride > 1 && needed < (self.stride - 1) as f64 * STEP_DOWN_MARGIN {
                self.stride -= 1;
            }
        }
        self.next_due = frame_id + u64::from(self.stride);
        self.stride
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    /// Runs `frames` frames 33 ms apart through the budget with the given cost per processed
    /// frame; returns the processed frame ids.
    fn run(b: &mut FrameBudget, frames: std::ops::Range<u64>, cost_ms: f64) -> Vec<u64> {
        let mut done = Vec::new();
        for id in frames {
            if b.is_due(id, id * 33 * MS) {
                b.processed(id, (cost_ms * MS as f64) as u64);
                done.push(id);
            }
        }
        done
    }

    #[test]
    fn a_stage_that_keeps_up_takes_every_frame() {
        let mut b = FrameBudget::new(4);
        assert_eq!(run(&mut b, 0..60, 20.0), (0..60).collect::<Vec<_>>());
        assert_eq!(b.stride(), 1);
    }

    #[test]
    fn a_slow_stage_takes_every_second_or_third_frame_and_recovers() {
        let mut b = FrameBudget::new(4);
        // 46 ms a frame against 33 ms frames: 2 frames (66 ms) hold it with slack.
        let done = run(&mut b, 0..90, 46.0);
        assert_eq!(b.stride(), 2);
        let tail: Vec<u64> = done.iter().copied().filter(|&id| id >= 30).collect();
        assert!(tail.windows(2).all(|w| w[1] - w[0] == 2), "{tail:?}");
        // 70 ms: 3 frames (99 ms).
        run(&mut b, 90..180, 70.0);
        assert_eq!(b.stride(), 3);
        // Quick again: back to every frame, one step at a time.
        let done = run(&mut b, 180..300, 15.0);
        assert_eq!(b.stride(), 1);
        assert!(done.ends_with(&[297, 298, 299]), "{:?}", &done[done.len() - 5..]);
    }

    #[test]
    fn the_stride_is_capped_and_1_never_sheds() {
        let mut b = FrameBudget::new(3);
        run(&mut b, 0..60, 400.0);
        assert_eq!(b.stride(), 3);
        let mut never = FrameBudget::new(1);
        assert_eq!(run(&mut never, 0..30, 400.0).len(), 30);
    }

    #[test]
    fn frames_the_stage_never_saw_count_in_the_period_and_a_restart_is_due_at_once() {
        let mut b = FrameBudget::new(4);
        // Every other frame reaches the stage (its queue dropped the rest): the period is still
        // 33 ms a frame id, not 66.
        for id in (0..40).step_by(2) {
            if b.is_due(id, id * 33 * MS) {
                b.processed(id, 20 * MS);
            }
        }
        assert_eq!(b.stride(), 1);
        // The source restarts at frame 0: due at once.
        assert!(b.is_due(0, 5_000 * MS));
    }

    #[test]
    fn hysteresis_keeps_a_borderline_cost_from_flapping() {
        let mut b = FrameBudget::new(4);
        // 30 ms a frame is just above 0.85 x 33 = 28 ms: stride 2, and it stays 2 (going back
        // to 1 needs the cost below 0.8 x 28 ms).
        run(&mut b, 0..200, 30.0);
        assert_eq!(b.stride(), 2);
        run(&mut b, 200..260, 25.0);
        assert_eq!(b.stride(), 2);
        run(&mut b, 260..320, 20.0);
        assert_eq!(b.stride(), 1);
    }
}
