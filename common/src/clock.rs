//! The one clock of the pipeline: CLOCK_MONOTONIC in nanoseconds. Every process reads the same
//! kernel clock, so stamps taken in different processes can be subtracted directly.

/// Nanoseconds of CLOCK_MONOTONIC (not affected by wall-clock jumps; shared by all processes).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0);
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

/// The frame interval of a file source played at `fps` (30 when not positive: a file paced by
/// the pipeline, or one without a rate), in whole microseconds.
pub fn frame_interval_us(fps: f64) -> u64 {
    let fps = if fps.is_finite() && fps > 0.0 { fps } else { 30.0 };
    (1e6 / fps).round() as u64
}

/// The media time of a file's frame `index` (from 0) at `fps`: `(index + 1)` frame intervals,
/// as `mimic landmarks` stamps its records, so that a file reconstructs the same through the
/// pipeline and offline.
pub fn media_ns(index: u64, fps: f64) -> u64 {
    (index + 1) * frame_interval_us(fps) * 1000
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_files_frames_are_whole_microsecond_intervals_apart() {
        assert_eq!(frame_interval_us(30.0), 33_333);
        assert_eq!(frame_interval_us(0.0), 33_333);
        assert_eq!(frame_interval_us(25.0), 40_000);
        assert_eq!(media_ns(0, 30.0), 33_333_000);
        assert_eq!(media_ns(48, 30.0), 49 * 33_333_000);
    }

    #[test]
    fn monotonic_never_goes_back() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(b >= a);
        assert!(a > 0);
    }
}
