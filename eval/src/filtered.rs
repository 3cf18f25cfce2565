//! Evaluation of a sequence (video) with temporal filtering: a [`Reconstructor`] that runs the
//! reconstruction's one-euro [`AngleFilter`] over the records in manifest order, taken as
//! consecutive frames at a fixed rate, and the filter's lag measured against its own input.

use crate::evaluate::Reconstructor;
use crate::manifest::ManifestRecord;
use crate::metrics::JOINTS;
use crate::EvalError;
use mimic_common::{Arm, ArmAngles, ArmJoint, HandLandmarks, PoseLandmarks};
use mimic_reconstruct::filter::{is_circular, AngleFilter, FilterConfig};
use mimic_reconstruct::improved::anatomy::SignTracker;
use std::cell::RefCell;
use std::path::Path;

struct State {
    with_hands: AngleFilter,
    pose_only: AngleFilter,
    /// The manifest line of the last call, and whether its first (with hands) call was made.
    last_line: Option<usize>,
    /// With-hands angles per call, before and after the filter (for the lag).
    raw: Vec<(usize, ArmAngles)>,
    filtered: Vec<(usize, ArmAngles)>,
}

/// `inner` with the angle filter over time. Frame `k` of the sequence is manifest line `k + 1`,
/// at `k x frame_period_ns`; a record without a detection leaves a gap (the filter resets after
/// its `reset_after_ms`). The evaluation calls each record twice (with hands, then with hands
/// withheld for the ablation): each of the two runs has its own filter.
pub struct FilteredMethod<'a> {
    inner: &'a dyn Reconstructor,
    config: FilterConfig,
    fps: f64,
    frame_period_ns: u64,
    state: RefCell<State>,
}

impl<'a> FilteredMethod<'a> {
    pub fn new(inner: &'a dyn Reconstructor, config: FilterConfig, fps: f64) -> Self {
        let config = FilterConfig { enabled: true, ..config };
        Self {
            inner,
            config,
            fps,
            frame_period_ns: (1e9 / fps).round() as u64,
            state: RefCell::new(State {
                with_hands: AngleFilter::new(config),
                pose_only: AngleFilter::new(config),
                last_line: None,
                raw: Vec::new(),
                filtered: Vec::new(),
            }),
        }
    }

    /// Per evaluated joint (both arms pooled), the filter's delay relative to its input in
    /// frames: the shift of the input that best matches the output (see [`lag_frames`]).
    pub fn lag_frames_per_joint(&self) -> [Option<f64>; 5] {
        let s = self.state.borrow();
        JOINTS.map(|joint| {
            let series = |v: &[(usize, ArmAngles)], arm: Arm| -> Series {
                v.iter().map(|(line, a)| (*line, a.arm(arm).get_deg(joint))).collect()
            };
            let pairs: Vec<_> =
                Arm::BOTH.into_iter().map(|arm| (series(&s.raw, arm), series(&s.filtered, arm))).collect();
            lag_frames(&pairs, is_circular(joint))
        })
    }
}

impl FilteredMethod<'_> {
    /// Per evaluated joint (both arms pooled), the jitter of the unfiltered and the filtered
    /// angles: mean |second difference| between consecutive frames (degrees per frame^2).
    pub fn jitter_deg_per_joint(&self) -> [(Option<f64>, Option<f64>); 5] {
        let s = self.state.borrow();
        JOINTS.map(|joint| {
            let jitter = |v: &[(usize, ArmAngles)]| {
                let (mut sum, mut n) = (0.0, 0usize);
                for arm in Arm::BOTH {
                    for w in v.windows(3) {
                        if w[1].0 != w[0].0 + 1 || w[2].0 != w[1].0 + 1 {
                            continue;
                        }
                        let g = |k: usize| w[k].1.arm(arm).get_deg(joint);
                        let (Some(a), Some(b), Some(c)) = (g(0), g(1), g(2)) else { continue };
                        let (d1, d2) = if is_circular(joint) {
                            let w = |d: f64| (d + 180.0).rem_euclid(360.0) - 180.0;
                            (w(b - a), w(c - b))
                        } else {
                            (b - a, c - b)
                        };
                        sum += (d2 - d1).abs();
                        n += 1;
                    }
                }
                (n > 0).then(|| sum / n as f64)
            };
            (jitter(&s.raw), jitter(&s.filtered))
        })
    }

    /// Writes `filter.json` to `out_dir` (the lag on the sequence per joint, and on clean
    /// signals: a 100 deg/s ramp, a 30 degree step) and returns the same as text.
    pub fn write_lag_report(&self, out_dir: &Path) -> Result<String, EvalError> {
        let frame_ms = 1000.0 / self.fps;
        let lags = self.lag_frames_per_joint();
        let jitter = self.jitter_deg_per_joint();
        let (ramp_frames, step_half, step_90) = synthetic_lag(self.config, self.fps, 100.0, 30.0);
        let mut text = format!(
            "one-euro filter at {} fps (frame {frame_ms:.1} ms); lag = shift of the unfiltered angles best matching the filtered:\n",
            self.fps
        );
        let mut per_joint = serde_json::Map::new();
        for (k, j) in JOINTS.iter().enumerate() {
            let f = |x: Option<f64>| x.map(|v| format!("{v:5.1}")).unwrap_or_else(|| "    -".into());
            text += &format!(
                "  {:<18} lag {} frames {} ms; jitter (mean |2nd difference|) {} -> {} deg\n",
                j.name(),
                f(lags[k]),
                f(lags[k].map(|l| l * frame_ms)),
                f(jitter[k].0),
                f(jitter[k].1)
            );
            per_joint.insert(
                j.name().to_string(),
                serde_json::json!({"lag_frames": lags[k], "jitter_unfiltered_deg": jitter[k].0, "jitter_filtered_deg": jitter[k].1}),
            );
        }
        text += &format!(
            "  clean 100 deg/s ramp: {ramp_frames:.2} frames ({:.1} ms); clean 30 deg step: 50% after {step_half}, 90% after {step_90} frames\n",
            ramp_frames * frame_ms
        );
        let json = serde_json::json!({
            "fps": self.fps,
            "config": self.config,
            "on_sequence": per_joint,
            "ramp_100_deg_s_lag_frames": ramp_frames,
            "ramp_100_deg_s_lag_ms": ramp_frames * frame_ms,
            "step_30_deg_frames_to_50pct": step_half,
            "step_30_deg_frames_to_90pct": step_90,
        });
        let path = out_dir.join("filter.json");
        let body = serde_json::to_string_pretty(&json).expect("JSON values always serialise");
        std::fs::write(&path, body).map_err(|source| EvalError::Io { path: path.display().to_string(), source })?;
        Ok(text)
    }
}

impl Reconstructor for FilteredMethod<'_> {
    fn reconstruct(&self, pose: &PoseLandmarks, hands: &HandLandmarks) -> ArmAngles {
        // No record, no time axis: unfiltered.
        self.inner.reconstruct(pose, hands)
    }

    fn reconstruct_record(&self, record: &ManifestRecord, pose: &PoseLandmarks, hands: &HandLandmarks) -> ArmAngles {
        let raw = self.inner.reconstruct_record(record, pose, hands);
        let t_ns = record.line.saturating_sub(1) as u64 * self.frame_period_ns;
        let mut s = self.state.borrow_mut();
        let first_call = s.last_line != Some(record.line);
        s.last_line = Some(record.line);
        if first_call {
            let out = s.with_hands.apply_at(&raw, t_ns);
            s.raw.push((record.line, raw));
            s.filtered.push((record.line, out));
            out
        } else {
            s.pose_only.apply_at(&raw, t_ns)
        }
    }
}

/// The improved method over a sequence with temporal depth-sign consistency
/// ([`mimic_reconstruct::improved::anatomy::SignTracker`]): frame `k` is manifest line `k + 1` at
/// `k x frame_period`, as for [`FilteredMethod`]; the two runs of each record (with hands, hands
/// withheld) have their own trackers. Each record's ingredients are the variant's for it (its
/// body's calibration, its camera's focal length).
pub struct SignTrackedMethod {
    variant: crate::variant::ImprovedVariant,
    frame_period_ns: u64,
    state: RefCell<(SignTracker, SignTracker, Option<usize>)>,
}

impl SignTrackedMethod {
    pub fn new(variant: crate::variant::ImprovedVariant, fps: f64) -> Self {
        Self {
            variant,
            frame_period_ns: (1e9 / fps).round() as u64,
            state: RefCell::new((SignTracker::new(), SignTracker::new(), None)),
        }
    }
}

impl Reconstructor for SignTrackedMethod {
    fn reconstruct(&self, pose: &PoseLandmarks, hands: &HandLandmarks) -> ArmAngles {
        // No record, no time axis: a single frame.
        let v = &self.variant;
        mimic_reconstruct::improved::reconstruct_with(pose, Some(hands), &v.opts, &v.ingredients)
    }

    fn reconstruct_record(&self, record: &ManifestRecord, pose: &PoseLandmarks, hands: &HandLandmarks) -> ArmAngles {
        let t_ns = record.line.saturating_sub(1) as u64 * self.frame_period_ns;
        let mut s = self.state.borrow_mut();
        let first_call = s.2 != Some(record.line);
        s.2 = Some(record.line);
        let tracker = if first_call { &mut s.0 } else { &mut s.1 };
        tracker.reconstruct(pose, Some(hands), &self.variant.opts, &self.variant.ingredients_for(record), t_ns)
    }
}

/// (frame, angle in degrees or `None` where invalid), in frame order.
pub type Series = Vec<(usize, Option<f64>)>;

fn difference_deg(a: f64, b: f64, circular: bool) -> f64 {
    let d = a - b;
    if circular {
        let w = d.rem_euclid(360.0);
        w.min(360.0 - w)
    } else {
        d.abs()
    }
}

/// The delay (frames, 0.1-frame resolution, at most 10) of each `filtered` series relative to
/// its `raw` series: the shift `s` minimising the mean |filtered(t) - raw(t - s)|, with raw
/// interpolated linearly between frames (on the circle for circular angles). Series are
/// (frame, value) in frame order; frames without a value on either side are skipped. `None`
/// when no pair overlaps.
pub fn lag_frames(pairs: &[(Series, Series)], circular: bool) -> Option<f64> {
    let mut best: Option<(f64, f64)> = None;
    for step in 0..=100 {
        let shift = step as f64 * 0.1;
        let (mut sum, mut n) = (0.0, 0usize);
        for (raw, filtered) in pairs {
            let raw_at = |frame: f64| -> Option<f64> {
                let lo = frame.floor() as i64;
                let find = |f: i64| raw.iter().find(|(l, _)| *l as i64 == f).and_then(|(_, v)| *v);
                let (a, b) = (find(lo)?, find(lo + 1).or_else(|| (frame.fract() == 0.0).then(|| find(lo)).flatten())?);
                let frac = frame - lo as f64;
                let step = if circular { (b - a + 180.0).rem_euclid(360.0) - 180.0 } else { b - a };
                Some(a + frac * step)
            };
            for (line, value) in filtered {
                let (Some(y), Some(x)) = (*value, raw_at(*line as f64 - shift)) else { continue };
                sum += difference_deg(y, x, circular);
                n += 1;
            }
        }
        if n > 0 {
            let mean = sum / n as f64;
            if best.is_none_or(|(_, m)| mean < m - 1e-12) {
                best = Some((shift, mean));
            }
        }
    }
    best.map(|(s, _)| s)
}

/// The delay of the filter itself on clean signals at `fps` (frames): the steady-state lag of
/// a ramp at `speed_deg_s`, and the frames a step of `step_deg` takes to reach 50% and 90%.
pub fn synthetic_lag(config: FilterConfig, fps: f64, speed_deg_s: f64, step_deg: f64) -> (f64, usize, usize) {
    let period_ns = (1e9 / fps).round() as u64;
    let config = FilterConfig { enabled: true, ..config };
    let at = |deg: f64| {
        let mut a = ArmAngles::default();
        a.arm_mut(Arm::Left).set_rad(ArmJoint::ElbowBend, Some(deg.to_radians()));
        a
    };
    let read = |a: &ArmAngles| a.arm(Arm::Left).get_deg(ArmJoint::ElbowBend).unwrap_or(f64::NAN);
    // Ramp: 3 s, then the lag is (input - output) / speed.
    let mut f = AngleFilter::new(config);
    let frames = (3.0 * fps) as u64;
    let mut lag_s = 0.0;
    for k in 0..=frames {
        let x = speed_deg_s * k as f64 / fps;
        let y = read(&f.apply_at(&at(x), k * period_ns));
        lag_s = (x - y) / speed_deg_s;
    }
    let mut f = AngleFilter::new(config);
    f.apply_at(&at(0.0), 0);
    let (mut half, mut ninety) = (None, None);
    for k in 1..=(10.0 * fps) as u64 {
        let y = read(&f.apply_at(&at(step_deg), k * period_ns));
        if half.is_none() && y >= 0.5 * step_deg {
            half = Some(k as usize);
        }
        if ninety.is_none() && y >= 0.9 * step_deg {
            ninety = Some(k as usize);
            break;
        }
    }
    (lag_s * fps, half.unwrap_or(usize::MAX), ninety.unwrap_or(usize::MAX))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lag_of_a_shifted_copy_is_the_shift() {
        let raw: Vec<_> = (1..=60).map(|l| (l, Some((l as f64 * 0.3).sin() * 40.0))).collect();
        let delayed: Vec<_> = (1..=60).map(|l| (l, if l > 2 { raw[l - 3].1 } else { None })).collect();
        assert_eq!(lag_frames(&[(raw.clone(), raw.clone())], false), Some(0.0));
        assert!((lag_frames(&[(raw, delayed)], false).unwrap() - 2.0).abs() < 1e-9);
    }

    #[test]
    fn lag_on_the_circle_follows_the_short_way() {
        // A rotation crossing the seam, delayed by one frame.
        let raw: Vec<_> = (1..=40).map(|l| (l, Some((340.0 + 2.0 * l as f64).rem_euclid(360.0)))).collect();
        let delayed: Vec<_> = (1..=40).map(|l| (l, if l > 1 { raw[l - 2].1 } else { None })).collect();
        assert!((lag_frames(&[(raw, delayed)], true).unwrap() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn filtering_a_noisy_sequence_lowers_its_jitter() {
        struct Noisy;
        impl Reconstructor for Noisy {
            fn reconstruct(&self, _: &PoseLandmarks, _: &HandLandmarks) -> ArmAngles {
                ArmAngles::default()
            }
            fn reconstruct_record(&self, r: &ManifestRecord, _: &PoseLandmarks, _: &HandLandmarks) -> ArmAngles {
                let mut a = ArmAngles::default();
                let noise = if r.line.is_multiple_of(2) { 3.0 } else { -3.0 };
                for j in ArmJoint::ALL {
                    a.arm_mut(Arm::Left).set_rad(j, Some((90.0 + noise + r.line as f64).to_radians()));
                }
                a
            }
        }
        let m = FilteredMethod::new(&Noisy, FilterConfig::default(), 30.0);
        for line in 1..=60 {
            let rec = ManifestRecord {
                line,
                image: format!("{line}"),
                body: "b".into(),
                pose: "p".into(),
                view_deg: None,
                truth_deg: [[None; 5]; 2],
                table_deg: None,
                focal_px: None,
            };
            m.reconstruct_record(&rec, &PoseLandmarks::default(), &HandLandmarks::default());
            m.reconstruct_record(&rec, &PoseLandmarks::default(), &HandLandmarks::default());
        }
        for (raw, filtered) in m.jitter_deg_per_joint() {
            let (raw, filtered) = (raw.unwrap(), filtered.unwrap());
            assert!((raw - 12.0).abs() < 1e-3, "{raw}");
            assert!(filtered < 0.5 * raw, "{filtered} vs {raw}");
        }
        assert!(m.lag_frames_per_joint().iter().all(|l| l.unwrap() > 0.0));
    }

    #[test]
    fn synthetic_lag_is_positive_and_beta_reduces_it() {
        let base = FilterConfig::default();
        let (ramp, half, ninety) = synthetic_lag(base, 30.0, 100.0, 30.0);
        assert!(ramp > 0.0 && half >= 1 && ninety > half, "{ramp} {half} {ninety}");
        let (ramp_fast, _, _) = synthetic_lag(FilterConfig { beta: 0.1, ..base }, 30.0, 100.0, 30.0);
        assert!(ramp_fast < ramp, "{ramp_fast} vs {ramp}");
    }
}
