//! Per-stage and end-to-end latency from the stamps a recording's samples carry.
//!
//! For each stage topic: `since capture` = published - capture (what a person would feel at
//! that point of the pipeline) and `in stage` = published - received (the stage's own work).
//! End to end = the motor goal's publish - the frame's capture. Drops = frames the source
//! published that never reached the topic.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

use crate::reader::Recording;
use crate::TopicKind;

#[derive(Debug, Clone, PartialEq)]
pub struct LatencyStats {
    pub count: usize,
    pub p50_ms: f64,
    pub p95_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl LatencyStats {
    pub fn from_ns(values: &[u64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_unstable();
        // Nearest-rank percentile.
        let pick = |q: f64| {
            let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
            v[rank - 1] as f64 / 1e6
        };
        Some(Self {
            count: v.len(),
            p50_ms: pick(0.50),
            p95_ms: pick(0.95),
            p99_ms: pick(0.99),
            max_ms: *v.last()? as f64 / 1e6,
        })
    }
}

#[derive(Debug, Clone)]
pub struct StageProfile {
    pub name: String,
    pub count: usize,
    pub drops: usize,
    pub since_capture: Option<LatencyStats>,
    pub in_stage: Option<LatencyStats>,
    pub throughput_fps: Option<f64>,
    /// (frame id, since-capture latency ns) for the plot.
    pub series: Vec<(u64, u64)>,
}

#[derive(Debug, Clone)]
pub struct Profile {
    /// Frames the source published (frame topic, else pose topic).
    pub source_frames: usize,
    pub stages: Vec<StageProfile>,
    /// Capture -> motor goal.
    pub end_to_end: Option<StageProfile>,
    /// The recorder's own counts (drops, gaps), from its metadata.
    pub recorder_stats: BTreeMap<String, String>,
}

fn throughput(stamps: &[u64]) -> Option<f64> {
    let (min, max) = (stamps.iter().min()?, stamps.iter().max()?);
    (stamps.len() >= 2 && max > min).then(|| (stamps.len() - 1) as f64 / ((max - min) as f64 / 1e9))
}

fn stage(name: &str, metas: &[mimic_common::SampleMeta], source_ids: &BTreeSet<u64>) -> StageProfile {
    // One sample per frame counts (a stage publishing twice for a frame would be a bug elsewhere).
    let mut by_frame: BTreeMap<u64, mimic_common::SampleMeta> = BTreeMap::new();
    for m in metas {
        by_frame.entry(m.frame_id).or_insert(*m);
    }
    let since: Vec<u64> = by_frame.values().map(|m| m.published_ns.saturating_sub(m.capture_ns)).collect();
    let within: Vec<u64> =
        by_frame.values().filter(|m| m.received_ns > 0).map(|m| m.published_ns.saturating_sub(m.received_ns)).collect();
    let stamps: Vec<u64> = by_frame.values().map(|m| m.published_ns).collect();
    let drops = source_ids.iter().filter(|id| !by_frame.contains_key(id)).count();
    StageProfile {
        name: name.to_string(),
        count: by_frame.len(),
        drops,
        since_capture: LatencyStats::from_ns(&since),
        in_stage: LatencyStats::from_ns(&within),
        throughput_fps: throughput(&stamps),
        series: by_frame.iter().map(|(id, m)| (*id, m.published_ns.saturating_sub(m.capture_ns))).collect(),
    }
}

pub fn profile(rec: &Recording) -> Profile {
    let metas =
        |kind: TopicKind| -> Vec<mimic_common::SampleMeta> { rec.of_kind(kind).map(|s| s.sample.meta()).collect() };
    let frames = metas(TopicKind::Frames);
    let source_ids: BTreeSet<u64> = if frames.is_empty() {
        metas(TopicKind::Pose).iter().map(|m| m.frame_id).collect()
    } else {
        frames.iter().map(|m| m.frame_id).collect()
    };
    let mut stages = Vec::new();
    for (kind, name) in [
        (TopicKind::Frames, "capture (frames)"),
        (TopicKind::Pose, "pose"),
        (TopicKind::Hands, "hands"),
        (TopicKind::Angles, "reconstruct (angles)"),
        (TopicKind::Goals, "reconstruct (goals)"),
        (TopicKind::RobotState, "motors (state)"),
    ] {
        let m = metas(kind);
        if !m.is_empty() {
            stages.push(stage(name, &m, &source_ids));
        }
    }
    let goals = metas(TopicKind::Goals);
    let end_to_end = (!goals.is_empty()).then(|| stage("end to end (capture -> goal)", &goals, &source_ids));
    Profile {
        source_frames: source_ids.len(),
        stages,
        end_to_end,
        recorder_stats: rec.metadata.get("recorder_stats").cloned().unwrap_or_default(),
    }
}

fn fmt_opt(v: Option<f64>, unit: &str) -> String {
    v.map(|x| format!("{x:.2}{unit}")).unwrap_or_else(|| "-".into())
}

impl Profile {
    /// The table `mimic profile` prints.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "source frames: {}", self.source_frames);
        let _ = writeln!(
            s,
            "{:<30} {:>6} {:>6} {:>9} {:>9} {:>9} {:>9} {:>10} {:>9}",
            "stage (latency since capture)",
            "count",
            "drops",
            "p50 ms",
            "p95 ms",
            "p99 ms",
            "max ms",
            "in-stage",
            "fps"
        );
        for st in self.stages.iter().chain(self.end_to_end.iter()) {
            let l = st.since_capture.as_ref();
            let _ = writeln!(
                s,
                "{:<30} {:>6} {:>6} {:>9} {:>9} {:>9} {:>9} {:>10} {:>9}",
                st.name,
                st.count,
                st.drops,
                fmt_opt(l.map(|l| l.p50_ms), ""),
                fmt_opt(l.map(|l| l.p95_ms), ""),
                fmt_opt(l.map(|l| l.p99_ms), ""),
                fmt_opt(l.map(|l| l.max_ms), ""),
                fmt_opt(st.in_stage.as_ref().map(|l| l.p50_ms), " p50"),
                fmt_opt(st.throughput_fps, ""),
            );
        }
        let drops: Vec<String> = self
            .recorder_stats
            .iter()
            .filter(|(k, _)| k.starts_with("gaps.") || k.as_str() == "dropped_frames")
            .map(|(k, v)| format!("{k}={v}"))
            .collect();
        if !drops.is_empty() {
            let _ = writeln!(s, "recorder: {}", drops.join(" "));
        }
        s
    }

    /// Latency since capture per frame for every stage, as an SVG line plot.
    pub fn svg(&self) -> String {
        let series: Vec<&StageProfile> = self.stages.iter().filter(|s| !s.series.is_empty()).collect();
        let (w, h, left, right, top, bottom) = (900.0, 480.0, 70.0, 220.0, 30.0, 50.0);
        let max_id = series.iter().flat_map(|s| s.series.iter().map(|p| p.0)).max().unwrap_or(1).max(1) as f64;
        let min_id = series.iter().flat_map(|s| s.series.iter().map(|p| p.0)).min().unwrap_or(0) as f64;
        let max_ms =
            series.iter().flat_map(|s| s.series.iter().map(|p| p.1 as f64 / 1e6)).fold(0.0f64, f64::max).max(0.001)
                * 1.1;
        let span = (max_id - min_id).max(1.0);
        let x = |id: f64| left + (id - min_id) / span * (w - left - right);
        let y = |ms: f64| top + (1.0 - ms / max_ms) * (h - top - bottom);
        let colors = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2"];
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
        let _ = writeln!(s, r#"<text x="{}" y="18" font-size="14">Latency since capture per frame</text>"#, left);
        // Axes and grid.
        let _ = writeln!(
            s,
            r#"<line x1="{left}" y1="{}" x2="{}" y2="{}" stroke="black"/>"#,
            h - bottom,
            w - right,
            h - bottom
        );
        let _ = writeln!(s, r#"<line x1="{left}" y1="{top}" x2="{left}" y2="{}" stroke="black"/>"#, h - bottom);
        for i in 0..=5 {
            let ms = max_ms * i as f64 / 5.0;
            let _ = writeln!(
                s,
                r##"<line x1="{left}" y1="{y:.1}" x2="{}" y2="{y:.1}" stroke="#ddd"/><text x="{}" y="{:.1}" text-anchor="end">{ms:.2}</text>"##,
                w - right,
                left - 6.0,
                y(ms) + 4.0,
                y = y(ms)
            );
            let id = min_id + span * i as f64 / 5.0;
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{}" text-anchor="middle">{:.0}</text>"#,
                x(id),
                h - bottom + 18.0,
                id
            );
        }
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">frame id</text>"#,
            (left + w - right) / 2.0,
            h - 10.0
        );
        let _ = writeln!(
            s,
            r#"<text x="16" y="{}" transform="rotate(-90 16 {})" text-anchor="middle">ms</text>"#,
            h / 2.0,
            h / 2.0
        );
        for (i, st) in series.iter().enumerate() {
            let c = colors[i % colors.len()];
            let pts: Vec<String> =
                st.series.iter().map(|(id, ns)| format!("{:.1},{:.1}", x(*id as f64), y(*ns as f64 / 1e6))).collect();
            let _ =
                writeln!(s, r#"<polyline fill="none" stroke="{c}" stroke-width="1.5" points="{}"/>"#, pts.join(" "));
            let ly = top + 20.0 + 18.0 * i as f64;
            let _ = writeln!(
                s,
                r#"<line x1="{}" y1="{ly}" x2="{}" y2="{ly}" stroke="{c}" stroke-width="3"/><text x="{}" y="{}">{}</text>"#,
                w - right + 10.0,
                w - right + 30.0,
                w - right + 36.0,
                ly + 4.0,
                st.name
            );
        }
        let _ = writeln!(s, "</svg>");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<u64> = (1..=100).map(|i| i * 1_000_000).collect();
        let s = LatencyStats::from_ns(&v).unwrap();
        assert_eq!(s.count, 100);
        assert_eq!(s.p50_ms, 50.0);
        assert_eq!(s.p95_ms, 95.0);
        assert_eq!(s.p99_ms, 99.0);
        assert_eq!(s.max_ms, 100.0);
        assert!(LatencyStats::from_ns(&[]).is_none());
    }

    #[test]
    fn stage_counts_drops_against_source_frames() {
        let meta = |id: u64| mimic_common::SampleMeta {
            frame_id: id,
            capture_ns: 1_000,
            received_ns: 2_000,
            published_ns: 3_000 + id,
            media_ns: 0,
        };
        let src: BTreeSet<u64> = (0..5).collect();
        let st = stage("x", &[meta(0), meta(1), meta(3)], &src);
        assert_eq!(st.count, 3);
        assert_eq!(st.drops, 2);
        assert_eq!(st.in_stage.unwrap().p50_ms, (1_000 + 1) as f64 / 1e6);
    }
}
