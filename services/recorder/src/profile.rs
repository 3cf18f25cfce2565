//! Per-stage and end-to-end latency from the stamps a recording's samples carry.
//!
//! For each stage topic: `since capture` = published - capture (what a person would feel at
//! that point of the pipeline) and `in stage` = published - received (the stage's own work).
//! End to end = the motor goal's publish - the frame's capture. Drops = frames the source
//! published that never reached the topic.
//!
//! A recording made beside `mimic-bridge` also has a network-hop row per imported topic, from
//! the bridge's receipts: `in stage` = the sender's stage publish -> this host's bridge receive
//! (both bridges and the network; the sender's stamps on this host's clock, exact on one host,
//! as good as the hosts' clock synchronisation otherwise), with its own percentiles below.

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
    /// Imported topics' network hops (bridge receipts), by topic.
    pub hops: Vec<HopProfile>,
}

/// One imported topic's trip from the sender's stage to this host's bridge.
#[derive(Debug, Clone)]
pub struct HopProfile {
    pub topic: String,
    pub count: usize,
    /// Samples of the sender's numbering that never arrived.
    pub lost: u64,
    pub latency: Option<LatencyStats>,
    /// Whether every sample came from a sender on this host (its stamps need no mapping).
    pub same_host: bool,
}

/// The bridge's wire code of a topic, as receipts carry it.
fn bridge_topic_name(code: u16) -> &'static str {
    match code {
        1 => "frames",
        2 => "pose",
        3 => "hands",
        4 => "angles",
        5 => "goals",
        6 => "robot_state",
        _ => "unknown",
    }
}

/// Network-hop rows from the bridge's receipts: as a stage whose input is the sender's publish
/// and whose output is this host's receive.
fn hops(rec: &Recording) -> (Vec<StageProfile>, Vec<HopProfile>) {
    let mut by_topic: BTreeMap<u16, Vec<mimic_common::BridgeReceipt>> = BTreeMap::new();
    for s in rec.of_kind(TopicKind::Bridge) {
        if let crate::AnySample::Bridge(r) = s.sample {
            by_topic.entry(r.sample_type).or_default().push(r);
        }
    }
    let mut rows = Vec::new();
    let mut details = Vec::new();
    for (code, receipts) in by_topic {
        let topic = bridge_topic_name(code);
        let local = |ns: u64, r: &mimic_common::BridgeReceipt| (ns as i128 + r.clock_offset_ns as i128).max(0) as u64;
        let metas: Vec<mimic_common::SampleMeta> = receipts
            .iter()
            .map(|r| mimic_common::SampleMeta {
                frame_id: r.meta.frame_id,
                capture_ns: r.meta.capture_ns,
                received_ns: local(r.sender_published_ns, r),
                media_ns: r.meta.media_ns,
                published_ns: r.meta.received_ns,
            })
            .collect();
        let hop_ns: Vec<u64> = metas.iter().map(|m| m.published_ns.saturating_sub(m.received_ns)).collect();
        // Robot state is published every control cycle for the same frame: rows count samples
        // by frame, the hop's percentiles every sample.
        rows.push(stage(&format!("network hop ({topic})"), &metas, &BTreeSet::new()));
        let mut lost = 0u64;
        for pair in receipts.windows(2) {
            if pair[0].sender_id == pair[1].sender_id && pair[1].sequence > pair[0].sequence + 1 {
                lost += pair[1].sequence - pair[0].sequence - 1;
            }
        }
        details.push(HopProfile {
            topic: topic.to_string(),
            count: receipts.len(),
            lost,
            latency: LatencyStats::from_ns(&hop_ns),
            same_host: receipts.iter().all(|r| r.same_host != 0),
        });
    }
    (rows, details)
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
    let (hop_rows, hop_details) = hops(rec);
    let imported = |topic: &str| hop_details.iter().any(|h| h.topic == topic);
    let mut stages = Vec::new();
    for (kind, name) in [
        (TopicKind::Frames, "capture (frames)"),
        (TopicKind::Pose, "pose"),
        (TopicKind::Hands, "hands"),
        (TopicKind::Angles, "reconstruct (angles)"),
        (TopicKind::Goals, "reconstruct (goals)"),
        (TopicKind::RobotState, "motors (state)"),
    ] {
        // The hop sits before the topic it delivers; that topic's row is then the bridge's import.
        if let Some(row) = hop_rows.iter().find(|r| r.name == format!("network hop ({})", kind.name())) {
            stages.push(row.clone());
        }
        let m = metas(kind);
        if !m.is_empty() {
            let name =
                if imported(kind.name()) { format!("bridge import ({})", kind.name()) } else { name.to_string() };
            stages.push(stage(&name, &m, &source_ids));
        }
    }
    let goals = metas(TopicKind::Goals);
    let end_to_end = (!goals.is_empty()).then(|| stage("end to end (capture -> goal)", &goals, &source_ids));
    Profile {
        source_frames: source_ids.len(),
        stages,
        end_to_end,
        recorder_stats: rec.metadata.get("recorder_stats").cloned().unwrap_or_default(),
        hops: hop_details,
    }
}

fn fmt_opt(v: Option<f64>, unit: &str) -> String {
    v.map(|x| format!("{x:.2}{unit}")).unwrap_or_else(|| "-".into())
}

/// p50, p95, p99 and max of `l` as table cells.
fn percentile_cells(l: Option<&LatencyStats>) -> [String; 4] {
    [l.map(|l| l.p50_ms), l.map(|l| l.p95_ms), l.map(|l| l.p99_ms), l.map(|l| l.max_ms)].map(|v| fmt_opt(v, ""))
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
            let [p50, p95, p99, max] = percentile_cells(st.since_capture.as_ref());
            let _ = writeln!(
                s,
                "{:<30} {:>6} {:>6} {:>9} {:>9} {:>9} {:>9} {:>10} {:>9}",
                st.name,
                st.count,
                st.drops,
                p50,
                p95,
                p99,
                max,
                fmt_opt(st.in_stage.as_ref().map(|l| l.p50_ms), " p50"),
                fmt_opt(st.throughput_fps, ""),
            );
        }
        let _ = writeln!(
            s,
            "columns: count = frames the stage published; drops = source frames it has no output for \
             (in a live run by design: a busy stage takes the newest frame, the hands stage may run on \
             every n-th frame; none with --every-frame); p50..max = capture -> that stage's \
             publish; in-stage = its receive -> publish (reconstruct's is its wait for the frame's hands, \
             not compute); fps = its output rate"
        );
        let drops: Vec<String> = self
            .recorder_stats
            .iter()
            .filter(|(k, _)| k.starts_with("gaps.") || k.as_str() == "dropped_frames")
            .map(|(k, v)| format!("{k}={v}"))
            .collect();
        if !drops.is_empty() {
            let _ = writeln!(s, "recorder: {}", drops.join(" "));
        }
        if !self.hops.is_empty() {
            let _ = writeln!(
                s,
                "network hop: the sender's stage publish -> this host's bridge receive, every imported sample"
            );
            let _ = writeln!(
                s,
                "{:<30} {:>6} {:>6} {:>9} {:>9} {:>9} {:>9}  clocks",
                "topic", "count", "lost", "p50 ms", "p95 ms", "p99 ms", "max ms"
            );
            for h in &self.hops {
                let [p50, p95, p99, max] = percentile_cells(h.latency.as_ref());
                let _ = writeln!(
                    s,
                    "{:<30} {:>6} {:>6} {:>9} {:>9} {:>9} {:>9}  {}",
                    h.topic,
                    h.count,
                    h.lost,
                    p50,
                    p95,
                    p99,
                    max,
                    if h.same_host { "one host (exact)" } else { "two hosts (mapped by their wall clocks)" }
                );
            }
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

    /// A robot side's recording: goals the bridge imported, with their receipts. The hop is the
    /// sender's publish -> this side's receive, on this host's clock (the offset applied).
    #[test]
    fn bridge_receipts_make_a_network_hop_row() {
        use crate::writer::{SessionWriter, WriterOptions};
        use crate::AnySample;
        use mimic_common::{BridgeReceipt, MotorGoals, SampleMeta};
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("robot.mcap");
        let opts = WriterOptions {
            image_encoding: mimic_common::config::ImageEncoding::Jpeg,
            jpeg_quality: 80,
            chunk_size_bytes: 4096,
        };
        let mut w = SessionWriter::create(&path, opts, BTreeMap::new()).unwrap();
        const MS: u64 = 1_000_000;
        let offset_ns: i64 = 5_000 * MS as i64; // the sender's clock is 5 s behind this host's
        for (i, id) in [0u64, 1, 3].into_iter().enumerate() {
            let capture = 1_000 * MS + id * 33 * MS; // this host's clock
            let received = capture + 20 * MS + i as u64 * MS; // hops of 2, 3, 4 ms
            let goals = MotorGoals {
                meta: SampleMeta {
                    frame_id: id,
                    capture_ns: capture,
                    received_ns: received,
                    published_ns: received + 10_000,
                    media_ns: capture,
                },
                ..MotorGoals::default()
            };
            w.write_sample(&AnySample::Goals(goals)).unwrap();
            let sender = |local: u64| (local as i64 - offset_ns) as u64;
            let receipt = BridgeReceipt {
                meta: SampleMeta {
                    frame_id: id,
                    capture_ns: capture,
                    received_ns: received,
                    published_ns: received + 20_000,
                    media_ns: capture,
                },
                sender_capture_ns: sender(capture),
                sender_published_ns: sender(received - (2 + i as u64) * MS),
                sender_sent_ns: sender(received - MS),
                clock_offset_ns: offset_ns,
                sequence: id,
                sender_id: 42,
                sample_type: 5,
                same_host: 0,
                _reserved: [0; 5],
            };
            w.write_sample(&AnySample::Bridge(receipt)).unwrap();
        }
        w.finish(BTreeMap::new()).unwrap();
        let p = profile(&Recording::open(&path).unwrap());
        let names: Vec<&str> = p.stages.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, vec!["network hop (goals)", "bridge import (goals)"]);
        let hop = &p.stages[0];
        assert_eq!(hop.count, 3);
        assert_eq!(hop.in_stage.as_ref().unwrap().p50_ms, 3.0);
        assert_eq!(p.hops.len(), 1);
        let h = &p.hops[0];
        assert_eq!((h.topic.as_str(), h.count, h.lost, h.same_host), ("goals", 3, 1, false));
        let l = h.latency.as_ref().unwrap();
        assert_eq!((l.p50_ms, l.max_ms), (3.0, 4.0));
        let table = p.table();
        assert!(table.contains("network hop (goals)") && table.contains("two hosts"), "{table}");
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
