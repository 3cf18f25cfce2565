//! The export side's loop as library code, behind a small port: this host's samples in
//! ([`ExportPort::next_sample`], [`ExportPort::latest_frame`]), messages for the network out
//! ([`ExportPort::send`]). `mimic-bridge` implements the port with the transport's subscribers
//! and Zenoh publishers; the tests below implement it in process.
//!
//! Sample topics go every sample, in order, unless older than `max_age_ms` (a stalled link
//! does not turn into a backlog of stale goals); frames go the newest one at most `max_fps`
//! (and always a finite source's last), as JPEG: the source's own when capture sent one, else
//! encoded here.

use std::time::Duration;

use mimic_common::clock::monotonic_ns;
use mimic_common::port::Wake;
use mimic_common::FrameHeader;

use crate::config::BridgeConfig;
use crate::header::{Header, SampleType, SenderIdentity, HEADER_LEN};
use crate::wire::{self, TopicSample};
use crate::BridgeSummary;

/// Longest the loop waits for input before it looks again (shutdown).
const MAX_WAIT: Duration = Duration::from_millis(200);

/// What the export side takes from this host's pipeline and gives to the network.
pub trait ExportPort {
    type Error;
    /// Blocks until an exported topic may have samples, `timeout` passed, or the bridge is to
    /// stop.
    fn wait(&mut self, timeout: Duration) -> Result<Wake, Self::Error>;
    /// The next queued sample of the sample topic `t`, if any.
    fn next_sample(&mut self, t: SampleType) -> Result<Option<TopicSample>, Self::Error>;
    /// Calls `f` with the newest queued frame (its header and payload) and drops the older ones;
    /// None when no frame is queued. The frame's slot goes back when `f` returns.
    fn latest_frame<R>(&mut self, f: impl FnOnce(&FrameHeader, &[u8]) -> R) -> Result<Option<R>, Self::Error>;
    /// Puts one message (header and payload) on the network key of topic `t`.
    fn send(&mut self, t: SampleType, message: Vec<u8>) -> Result<(), Self::Error>;
}

/// How the export side treats what it sends (from config/bridge.toml).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExportSettings {
    /// A sample older than this (since its stage published it) is not sent; 0 = no limit.
    pub max_age_ns: u64,
    /// Frames at most every this long; 0 = every frame the loop sees.
    pub min_frame_interval_ns: u64,
    /// JPEG quality of frames encoded here.
    pub jpeg_quality: u8,
}

impl ExportSettings {
    pub fn from_config(cfg: &BridgeConfig) -> Self {
        Self {
            max_age_ns: cfg.max_age_ms * 1_000_000,
            min_frame_interval_ns: if cfg.frames.max_fps > 0.0 { (1e9 / cfg.frames.max_fps) as u64 } else { 0 },
            jpeg_quality: cfg.frames.jpeg_quality,
        }
    }
}

/// One exported topic's numbering and counts.
#[derive(Debug, Clone)]
struct ExportKey {
    sample_type: SampleType,
    /// The next message's sequence number (consecutive per key: the receiver counts losses).
    sequence: u64,
    sent: u64,
    too_old: u64,
    last_frame_sent_ns: Option<u64>,
}

/// The export side of one bridge.
#[derive(Debug, Clone)]
pub struct ExportStage {
    identity: SenderIdentity,
    settings: ExportSettings,
    keys: Vec<ExportKey>,
}

/// One message: the header for `payload_len` bytes of `parts`, then the parts in order.
fn message(t: SampleType, sequence: u64, identity: &SenderIdentity, parts: &[&[u8]]) -> Vec<u8> {
    let payload_len: usize = parts.iter().map(|p| p.len()).sum();
    let mut message = Vec::with_capacity(HEADER_LEN + payload_len);
    message.extend_from_slice(&Header::new(t, payload_len, sequence, identity).encode());
    for p in parts {
        message.extend_from_slice(p);
    }
    message
}

impl ExportStage {
    /// Exports `types` as `identity`.
    pub fn new(types: &[SampleType], settings: ExportSettings, identity: SenderIdentity) -> Self {
        let keys = types
            .iter()
            .map(|&sample_type| ExportKey { sample_type, sequence: 0, sent: 0, too_old: 0, last_frame_sent_ns: None })
            .collect();
        Self { identity, settings, keys }
    }

    /// The exports `cfg` names, as `identity`.
    pub fn from_config(cfg: &BridgeConfig, identity: SenderIdentity) -> Self {
        Self::new(&cfg.exports(), ExportSettings::from_config(cfg), identity)
    }

    /// Sends what the port has queued until it says stop, then what was queued when the stop
    /// came.
    pub fn run<P: ExportPort>(&mut self, port: &mut P) -> Result<BridgeSummary, P::Error> {
        loop {
            let wake = port.wait(MAX_WAIT)?;
            self.drain(port)?;
            if wake == Wake::Shutdown {
                break;
            }
        }
        self.drain(port)?;
        Ok(self.summary())
    }

    /// Sends what every exported topic has queued.
    pub fn drain<P: ExportPort>(&mut self, port: &mut P) -> Result<(), P::Error> {
        let (identity, settings) = (self.identity, self.settings);
        for key in &mut self.keys {
            match key.sample_type {
                SampleType::Frame => Self::drain_frames(key, &identity, &settings, port)?,
                t => {
                    let mut bytes = Vec::with_capacity(t.sample_size());
                    while let Some(sample) = port.next_sample(t)? {
                        let age_ns = monotonic_ns().saturating_sub(sample.meta().published_ns);
                        if settings.max_age_ns > 0 && age_ns > settings.max_age_ns {
                            key.too_old += 1;
                            continue;
                        }
                        bytes.clear();
                        sample.append_bytes(&mut bytes);
                        port.send(t, message(t, key.sequence, &identity, &[&bytes]))?;
                        key.sequence += 1;
                        key.sent += 1;
                    }
                }
            }
        }
        Ok(())
    }

    fn drain_frames<P: ExportPort>(
        key: &mut ExportKey,
        identity: &SenderIdentity,
        settings: &ExportSettings,
        port: &mut P,
    ) -> Result<(), P::Error> {
        let now = monotonic_ns();
        let due = key.last_frame_sent_ns.is_none_or(|last| now.saturating_sub(last) >= settings.min_frame_interval_ns);
        let out = port.latest_frame(|header, payload| {
            if !due && header.end_of_stream == 0 {
                return None;
            }
            let jpeg = match header.source_jpeg(payload) {
                Some(jpeg) => jpeg.to_vec(),
                None => match wire::encode_jpeg(header, payload, settings.jpeg_quality) {
                    Ok(jpeg) => jpeg,
                    Err(e) => {
                        tracing::warn!("frame not exported: {e}");
                        return None;
                    }
                },
            };
            Some((FrameHeader { source_jpeg_len: jpeg.len() as u32, ..*header }, jpeg))
        })?;
        // The frame's slot went back before the network send.
        let Some(Some((wire_header, jpeg))) = out else { return Ok(()) };
        let m = message(SampleType::Frame, key.sequence, identity, &[&wire::frame_header_bytes(&wire_header), &jpeg]);
        port.send(SampleType::Frame, m)?;
        key.sequence += 1;
        key.sent += 1;
        key.last_frame_sent_ns = Some(now);
        Ok(())
    }

    /// What was sent so far, by topic name.
    pub fn summary(&self) -> BridgeSummary {
        let mut summary = BridgeSummary::default();
        for key in &self.keys {
            let name = key.sample_type.name().to_string();
            summary.exported.insert(name.clone(), key.sent);
            if key.too_old > 0 {
                summary.too_old.insert(name, key.too_old);
            }
        }
        summary
    }
}

#[cfg(test)]
mod tests {
    use std::collections::VecDeque;

    use mimic_common::{MotorGoals, PixelFormat, SampleMeta};

    use super::*;

    /// A port of queued samples and frames; what is sent is kept.
    #[derive(Default)]
    struct Fake {
        samples: VecDeque<TopicSample>,
        frames: VecDeque<(FrameHeader, Vec<u8>)>,
        sent: Vec<(SampleType, Vec<u8>)>,
        /// Waits until the port says stop.
        waits_left: usize,
    }

    impl ExportPort for Fake {
        type Error = std::convert::Infallible;
        fn wait(&mut self, _timeout: Duration) -> Result<Wake, Self::Error> {
            if self.waits_left == 0 {
                return Ok(Wake::Shutdown);
            }
            self.waits_left -= 1;
            Ok(Wake::Notified)
        }
        fn next_sample(&mut self, t: SampleType) -> Result<Option<TopicSample>, Self::Error> {
            let at = self.samples.iter().position(|s| s.sample_type() == t);
            Ok(at.and_then(|i| self.samples.remove(i)))
        }
        fn latest_frame<R>(&mut self, f: impl FnOnce(&FrameHeader, &[u8]) -> R) -> Result<Option<R>, Self::Error> {
            let latest = self.frames.pop_back();
            self.frames.clear();
            Ok(latest.map(|(h, p)| f(&h, &p)))
        }
        fn send(&mut self, t: SampleType, message: Vec<u8>) -> Result<(), Self::Error> {
            self.sent.push((t, message));
            Ok(())
        }
    }

    fn goals(frame_id: u64, published_ns: u64) -> TopicSample {
        let mut g = MotorGoals {
            meta: SampleMeta { frame_id, published_ns, ..SampleMeta::default() },
            ..MotorGoals::default()
        };
        g.goals[2].goal_deg = frame_id as f32;
        TopicSample::Goals(g)
    }

    const SENDER: SenderIdentity = SenderIdentity { id: 0xabc, boot_id: [3; 16] };
    const NO_LIMITS: ExportSettings = ExportSettings { max_age_ns: 0, min_frame_interval_ns: 0, jpeg_quality: 80 };

    #[test]
    fn every_sample_goes_in_order_numbered_per_key_with_its_bytes() {
        let mut port = Fake { waits_left: 1, ..Fake::default() };
        let now = monotonic_ns();
        port.samples.extend((0..5).map(|i| goals(10 + i, now)));
        let mut stage = ExportStage::new(&[SampleType::Goals], NO_LIMITS, SENDER);
        let summary = stage.run(&mut port).unwrap();
        assert_eq!(summary.exported["goals"], 5);
        for (i, (t, m)) in port.sent.iter().enumerate() {
            let (header, payload) = Header::decode(m).unwrap();
            assert_eq!(
                (*t, header.sample_type, header.sequence, header.sender_id),
                (SampleType::Goals, *t, i as u64, 0xabc)
            );
            assert_eq!(header.boot_id, [3; 16]);
            let back = TopicSample::from_bytes(SampleType::Goals, payload).unwrap();
            assert_eq!(back, goals(10 + i as u64, now));
        }
    }

    #[test]
    fn samples_older_than_max_age_stay_home() {
        let mut port = Fake::default();
        let now = monotonic_ns();
        port.samples.extend([goals(1, now.saturating_sub(5_000_000_000)), goals(2, now)]);
        let settings = ExportSettings { max_age_ns: 1_000_000_000, ..NO_LIMITS };
        let mut stage = ExportStage::new(&[SampleType::Goals], settings, SENDER);
        let summary = stage.run(&mut port).unwrap();
        assert_eq!((summary.exported["goals"], summary.too_old["goals"]), (1, 1));
        let (header, payload) = Header::decode(&port.sent[0].1).unwrap();
        assert_eq!(header.sequence, 0, "a sample not sent takes no number");
        assert_eq!(TopicSample::from_bytes(SampleType::Goals, payload).unwrap().meta().frame_id, 2);
    }

    fn frame(frame_id: u64, end_of_stream: u8) -> (FrameHeader, Vec<u8>) {
        let (w, h) = (16u32, 8u32);
        let header = FrameHeader {
            frame_id,
            width: w,
            height: h,
            stride: w * 3,
            pixel_format: PixelFormat::Rgb8 as u32,
            end_of_stream,
            ..FrameHeader::default()
        };
        (header, vec![100; (w * h * 3) as usize])
    }

    #[test]
    fn frames_go_newest_first_as_jpeg_at_most_max_fps_and_the_last_always() {
        let mut port = Fake::default();
        // An hour between frames: only the first is due, the end of stream goes anyway.
        let settings = ExportSettings { min_frame_interval_ns: 3_600_000_000_000, ..NO_LIMITS };
        let mut stage = ExportStage::new(&[SampleType::Frame], settings, SENDER);
        port.frames.extend([frame(1, 0), frame(2, 0)]);
        stage.drain(&mut port).unwrap();
        port.frames.push_back(frame(3, 0));
        stage.drain(&mut port).unwrap();
        port.frames.push_back(frame(4, 1));
        stage.drain(&mut port).unwrap();
        let ids: Vec<(u64, u64)> = port
            .sent
            .iter()
            .map(|(_, m)| {
                let (header, payload) = Header::decode(m).unwrap();
                let n = std::mem::size_of::<FrameHeader>();
                let fh = wire::frame_header_from_bytes(&payload[..n]).unwrap();
                assert_eq!(fh.source_jpeg_len as usize, payload.len() - n);
                assert!(payload[n..].starts_with(&[0xFF, 0xD8]), "JPEG after the frame header");
                (fh.frame_id, header.sequence)
            })
            .collect();
        assert_eq!(ids, vec![(2, 0), (4, 1)]);
        assert_eq!(stage.summary().exported["frames"], 2);
    }
}
