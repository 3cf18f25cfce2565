//! Temporal filtering of arm angles for video: a one-euro filter (Casiez, Roussel and Vogel, CHI
//! 2012) per angle. At rest its cutoff is `min_cutoff_hz` (removes jitter); the faster an angle
//! moves, the higher the cutoff (`+ beta x speed`), so fast gestures are not delayed much.
//!
//! [`AngleFilter`] runs one filter per arm and angle on [`ArmAngles`] samples, stamped by the
//! frame's capture time. Shoulder roll and forearm rotation live on [0, 360) (the paper's
//! conventions wrap them), so they are filtered on the circle: a crossing of the 0/360 seam takes
//! the short way round. An invalid angle stays invalid and restarts its filter; a gap in time
//! longer than `reset_after_ms` (or a stamp going backwards) restarts all of them, so stale state
//! never drags a new track. Off by default: static images have no time axis.

use mimic_common::config::{FieldError, Validate};
use mimic_common::samples::{ArmAngles, ARM_ANGLE_COUNT};
use mimic_common::{Arm, ArmJoint};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// `[filter]` of `config/reconstruct.toml`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterConfig {
    /// Filter angles over time (video); off for static images.
    pub enabled: bool,
    /// Cutoff at rest (Hz): lower = smoother and more lag when an angle starts moving.
    pub min_cutoff_hz: f64,
    /// Cutoff increase per degree per second of (filtered) angular speed (Hz per deg/s).
    pub beta: f64,
    /// Cutoff of the speed estimate (Hz).
    pub d_cutoff_hz: f64,
    /// Restart the filters after a gap this long between samples (ms).
    pub reset_after_ms: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        // Min cutoff and d cutoff 1 Hz as the one-euro paper starts; beta from a latency budget:
        // a 100 deg/s gesture is followed with under 20 ms (~0.5 frame at 30 fps) of lag.
        Self { enabled: false, min_cutoff_hz: 1.0, beta: 0.05, d_cutoff_hz: 1.0, reset_after_ms: 500.0 }
    }
}

impl Validate for FilterConfig {
    fn validate(&self) -> Result<(), FieldError> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.min_cutoff_hz) {
            return Err(FieldError::new(
                "filter.min_cutoff_hz",
                format!("must be a positive frequency, got {}", self.min_cutoff_hz),
            ));
        }
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return Err(FieldError::new("filter.beta", format!("must be >= 0, got {}", self.beta)));
        }
        if !positive(self.d_cutoff_hz) {
            return Err(FieldError::new(
                "filter.d_cutoff_hz",
                format!("must be a positive frequency, got {}", self.d_cutoff_hz),
            ));
        }
        if !positive(self.reset_after_ms) {
            return Err(FieldError::new(
                "filter.reset_after_ms",
                format!("must be a positive duration, got {}", self.reset_after_ms),
            ));
        }
        Ok(())
    }
}

/// Smoothing factor of a first-order low-pass with this cutoff over a step of `dt_s`.
fn alpha(cutoff_hz: f64, dt_s: f64) -> f64 {
    let tau_s = 1.0 / (2.0 * PI * cutoff_hz);
    1.0 / (1.0 + tau_s / dt_s)
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct OneEuroState {
    value: f64,
    speed_per_s: f64,
    t_ns: u64,
}

/// A one-euro filter over one scalar signal (any unit; `beta` is per unit per second).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OneEuroFilter {
    pub min_cutoff_hz: f64,
    pub beta: f64,
    pub d_cutoff_hz: f64,
    state: Option<OneEuroState>,
}

impl OneEuroFilter {
    pub fn new(min_cutoff_hz: f64, beta: f64, d_cutoff_hz: f64) -> Self {
        Self { min_cutoff_hz, beta, d_cutoff_hz, state: None }
    }

    /// The filtered value for `x` observed at `t_ns`. The first sample (after a reset), and a
    /// stamp not after the previous one, start the filter afresh at `x`.
    pub fn filter(&mut self, x: f64, t_ns: u64) -> f64 {
        let next = match self.state {
            Some(s) if t_ns > s.t_ns => {
                let dt_s = (t_ns - s.t_ns) as f64 * 1e-9;
                let raw_speed = (x - s.value) / dt_s;
                let speed_per_s = s.speed_per_s + alpha(self.d_cutoff_hz, dt_s) * (raw_speed - s.speed_per_s);
                let cutoff_hz = self.min_cutoff_hz + self.beta * speed_per_s.abs();
                let value = s.value + alpha(cutoff_hz, dt_s) * (x - s.value);
                OneEuroState { value, speed_per_s, t_ns }
            }
            _ => OneEuroState { value: x, speed_per_s: 0.0, t_ns },
        };
        self.state = Some(next);
        next.value
    }

    /// The last filtered value, if any.
    pub fn value(&self) -> Option<f64> {
        self.state.map(|s| s.value)
    }

    pub fn reset(&mut self) {
        self.state = None;
    }
}

/// The angles kept on [0, 360) by the paper's conventions, filtered on the circle.
pub fn is_circular(joint: ArmJoint) -> bool {
    matches!(joint, ArmJoint::ShoulderRoll | ArmJoint::ForearmRotation)
}

/// `d` wrapped to (-180, 180].
fn wrap_180(d: f64) -> f64 {
    let w = (d + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 {
        180.0
    } else {
        w
    }
}

/// One-euro filters over both arms' angles (degrees inside, the sample's radians outside).
#[derive(Debug, Clone)]
pub struct AngleFilter {
    config: FilterConfig,
    filters: [[OneEuroFilter; ARM_ANGLE_COUNT]; 2],
    last_t_ns: Option<u64>,
}

impl AngleFilter {
    pub fn new(config: FilterConfig) -> Self {
        let f = OneEuroFilter::new(config.min_cutoff_hz, config.beta, config.d_cutoff_hz);
        Self { config, filters: [[f; ARM_ANGLE_COUNT]; 2], last_t_ns: None }
    }

    pub fn config(&self) -> &FilterConfig {
        &self.config
    }

    pub fn reset(&mut self) {
        self.filters.iter_mut().flatten().for_each(OneEuroFilter::reset);
        self.last_t_ns = None;
    }

    /// Filters `angles`, stamped by their `meta.media_ns`. With the filter disabled the
    /// sample passes through unchanged.
    pub fn apply(&mut self, angles: &ArmAngles) -> ArmAngles {
        self.apply_at(angles, angles.meta.media_ns)
    }

    /// The same at an explicit time (e.g. frame index x frame period when replaying a sequence).
    pub fn apply_at(&mut self, angles: &ArmAngles, t_ns: u64) -> ArmAngles {
        if !self.config.enabled {
            return *angles;
        }
        let gap_ns = (self.config.reset_after_ms * 1e6) as u64;
        if self.last_t_ns.is_some_and(|last| t_ns <= last || t_ns - last > gap_ns) {
            self.reset();
        }
        self.last_t_ns = Some(t_ns);
        let mut out = *angles;
        for arm in Arm::BOTH {
            for joint in ArmJoint::ALL {
                let filter = &mut self.filters[arm.index()][joint.index()];
                let Some(raw_deg) = angles.arm(arm).get_deg(joint) else {
                    filter.reset();
                    continue;
                };
                let filtered_deg = if is_circular(joint) {
                    // Unwrap next to the filtered value so the step across the seam is short.
                    let x = filter.value().map_or(raw_deg, |prev| prev + wrap_180(raw_deg - prev));
                    filter.filter(x, t_ns).rem_euclid(360.0)
                } else {
                    filter.filter(raw_deg, t_ns)
                };
                out.arm_mut(arm).set_rad(joint, Some(filtered_deg.to_radians()));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PERIOD_NS: u64 = 33_333_333;

    /// Fixed parameters, independent of the shipped defaults.
    fn on() -> FilterConfig {
        FilterConfig { enabled: true, min_cutoff_hz: 1.0, beta: 0.01, d_cutoff_hz: 1.0, reset_after_ms: 500.0 }
    }

    fn sample(deg: f64, forearm_deg: Option<f64>) -> ArmAngles {
        let mut a = ArmAngles::default();
        for arm in Arm::BOTH {
            for joint in ArmJoint::ALL {
                a.arm_mut(arm).set_rad(joint, Some(deg.to_radians()));
            }
            a.arm_mut(arm).set_rad(ArmJoint::ForearmRotation, forearm_deg.map(f64::to_radians));
        }
        a
    }

    #[test]
    fn constant_input_passes_through() {
        let mut f = OneEuroFilter::new(1.0, 0.01, 1.0);
        for k in 0..100 {
            assert_eq!(f.filter(42.5, k * PERIOD_NS), 42.5);
        }
        let mut a = AngleFilter::new(on());
        for k in 0..30 {
            let out = a.apply_at(&sample(123.0, Some(350.0)), k * PERIOD_NS);
            assert!((out.arm(Arm::Left).get_deg(ArmJoint::ElbowBend).unwrap() - 123.0).abs() < 1e-4);
            assert!((out.arm(Arm::Right).get_deg(ArmJoint::ForearmRotation).unwrap() - 350.0).abs() < 1e-4);
        }
    }

    #[test]
    fn step_response_lags_then_converges_and_beta_shortens_the_lag() {
        let frames_to_half = |beta: f64| {
            let mut f = OneEuroFilter::new(1.0, beta, 1.0);
            f.filter(0.0, 0);
            let mut half = None;
            let mut last = 0.0;
            for k in 1..300u64 {
                let y = f.filter(90.0, k * PERIOD_NS);
                assert!(y >= last - 1e-9 && y <= 90.0 + 1e-9, "monotone, no overshoot: {y}");
                if half.is_none() && y >= 45.0 {
                    half = Some(k);
                }
                last = y;
            }
            assert!((last - 90.0).abs() < 0.01, "converges: {last}");
            half.unwrap()
        };
        let slow = frames_to_half(0.0);
        let fast = frames_to_half(0.05);
        // beta = 0: a 1 Hz first-order low-pass, half-way after ln 2 / (2 pi 1 Hz) = 0.11 s, ~3-4 frames.
        assert!((3..=5).contains(&slow), "{slow}");
        assert!(fast < slow, "{fast} vs {slow}");
    }

    #[test]
    fn circular_angles_cross_the_seam_the_short_way() {
        // Forearm rotation stepping 350 -> 10 (20 degrees across the seam); elbow 350 -> 10 is a
        // 340-degree change of a linear angle.
        let mut fore = AngleFilter::new(on());
        fore.apply_at(&sample(350.0, Some(350.0)), 0);
        let mut seen = Vec::new();
        for k in 1..60 {
            let out = fore.apply_at(&sample(10.0, Some(10.0)), k * PERIOD_NS);
            let f = out.arm(Arm::Left).get_deg(ArmJoint::ForearmRotation).unwrap();
            assert!((0.0..360.0).contains(&f), "{f}");
            // always within the 20-degree arc through 0, never through 180
            assert!(!(10.001..349.999).contains(&f), "frame {k}: {f}");
            seen.push(f);
            let e = out.arm(Arm::Left).get_deg(ArmJoint::ElbowBend).unwrap();
            assert!((9.999..=350.001).contains(&e), "{e}");
        }
        assert!((seen.last().unwrap() - 10.0).abs() < 0.05, "{seen:?}");
        // The first step moves from 350 toward 370 (= 10): above 350, below 360.
        assert!(seen[0] > 350.0 && seen[0] < 360.0, "starts near 350: {seen:?}");
    }

    #[test]
    fn invalid_angles_stay_invalid_and_restart_their_filter() {
        let mut a = AngleFilter::new(on());
        a.apply_at(&sample(0.0, Some(0.0)), 0);
        a.apply_at(&sample(0.0, Some(0.0)), PERIOD_NS);
        let out = a.apply_at(&sample(0.0, None), 2 * PERIOD_NS);
        assert_eq!(out.arm(Arm::Left).get_deg(ArmJoint::ForearmRotation), None);
        assert_eq!(out.arm(Arm::Left).get_deg(ArmJoint::ElbowBend), Some(0.0));
        // Back after the gap: the forearm starts at the new value, the others keep smoothing.
        let out = a.apply_at(&sample(20.0, Some(20.0)), 3 * PERIOD_NS);
        assert!((out.arm(Arm::Left).get_deg(ArmJoint::ForearmRotation).unwrap() - 20.0).abs() < 1e-4);
        assert!(out.arm(Arm::Left).get_deg(ArmJoint::ElbowBend).unwrap() < 10.0);
    }

    #[test]
    fn a_gap_in_time_or_a_stamp_going_back_resets() {
        let mut a = AngleFilter::new(on());
        a.apply_at(&sample(0.0, Some(0.0)), 0);
        let smoothed = a.apply_at(&sample(20.0, Some(20.0)), PERIOD_NS);
        assert!(smoothed.arm(Arm::Right).get_deg(ArmJoint::ShoulderPitch).unwrap() < 10.0);
        // 0.6 s later (> reset_after_ms = 500): no memory of the old track.
        let later = a.apply_at(&sample(10.0, Some(10.0)), PERIOD_NS + 600_000_000);
        assert!((later.arm(Arm::Right).get_deg(ArmJoint::ShoulderPitch).unwrap() - 10.0).abs() < 1e-4);
        let back = a.apply_at(&sample(50.0, Some(50.0)), PERIOD_NS);
        assert!((back.arm(Arm::Right).get_deg(ArmJoint::ShoulderPitch).unwrap() - 50.0).abs() < 1e-4);
    }

    #[test]
    fn disabled_passes_samples_through_and_meta_is_kept() {
        let mut off = AngleFilter::new(FilterConfig::default());
        let mut s = sample(33.0, None);
        s.meta.frame_id = 7;
        assert_eq!(off.apply_at(&s, 0), s);
        assert_eq!(off.apply_at(&sample(99.0, Some(1.0)), 1), sample(99.0, Some(1.0)));
        let mut on = AngleFilter::new(on());
        assert_eq!(on.apply_at(&s, 5).meta.frame_id, 7);
    }

    #[test]
    fn config_values_are_checked() {
        assert!(FilterConfig::default().validate().is_ok());
        for (bad, field) in [
            (FilterConfig { min_cutoff_hz: 0.0, ..Default::default() }, "filter.min_cutoff_hz"),
            (FilterConfig { beta: -1.0, ..Default::default() }, "filter.beta"),
            (FilterConfig { d_cutoff_hz: f64::NAN, ..Default::default() }, "filter.d_cutoff_hz"),
            (FilterConfig { reset_after_ms: 0.0, ..Default::default() }, "filter.reset_after_ms"),
        ] {
            assert_eq!(bad.validate().unwrap_err().field, field);
        }
    }

    #[test]
    fn repository_config_has_the_defaults_and_filtering_off() {
        let cfg = crate::ReconstructConfig::load_default().unwrap();
        assert_eq!(cfg.filter, FilterConfig::default());
        assert!(!cfg.filter.enabled);
    }

    #[test]
    fn wrap_180_range() {
        assert_eq!(wrap_180(190.0), -170.0);
        assert_eq!(wrap_180(-180.0), 180.0);
        assert_eq!(wrap_180(20.0 - 380.0), 0.0);
    }
}
