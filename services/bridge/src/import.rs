//! The import side's loop as library code, behind a small port: messages off the network in
//! ([`ImportPort::receive`]), samples for this host's topics and their receipts out
//! ([`ImportPort::publish`], [`ImportPort::publish_receipt`]). `mimic-bridge` implements the port
//! with Zenoh subscribers and the transport's publishers; the tests below implement it in
//! process.
//!
//! A message is published only when its header says it is what this build reads (header and
//! layout version, the key's type, the type's size) and its sender owns the key
//! ([`SenderGate`]); the sender's stamps are mapped onto this host's clock. Every imported
//! sample also yields a [`BridgeReceipt`] with both hosts' stamps.

use std::time::Duration;

use mimic_common::{BridgeReceipt, FrameHeader, PixelFormat, SampleMeta};

use crate::gate::{Admit, SenderGate, Throttle};
use crate::header::{ClockMapping, Header, HeaderError, SampleType};
use crate::wire::{self, TopicSample};
use crate::BridgeSummary;

/// Longest the loop waits for a message before it looks again (shutdown).
const MAX_WAIT: Duration = Duration::from_millis(200);
/// A repeated refusal is logged at most this often.
const REFUSAL_LOG_EVERY_NS: u64 = 5_000_000_000;

/// A message as the network handed it over, stamped when it arrived.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Incoming {
    /// The topic of the key it arrived on.
    pub sample_type: SampleType,
    pub message: Vec<u8>,
    /// This host's monotonic clock when it arrived.
    pub received_ns: u64,
    /// This host's wall clock when it arrived.
    pub received_real_ns: u64,
}

/// What waiting for a message ended with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Received {
    Message(Incoming),
    Timeout,
    /// The bridge is to stop (SIGINT/SIGTERM).
    Shutdown,
    /// No message will come any more.
    Closed,
}

/// A sample for one of this host's topics.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Imported {
    Sample(TopicSample),
    /// RGB8 pixels followed by the JPEG that crossed (`header.source_jpeg_len` bytes).
    Frame {
        header: FrameHeader,
        payload: Vec<u8>,
    },
}

/// What the import side takes from the network and gives to this host's pipeline.
pub trait ImportPort {
    type Error;
    /// The next message, waiting at most `timeout`.
    fn receive(&mut self, timeout: Duration) -> Result<Received, Self::Error>;
    /// Stops taking messages off the network; [`Self::receive`] then returns the messages that
    /// arrived before, then [`Received::Closed`].
    fn stop_receiving(&mut self);
    /// Publishes an imported sample on this host's topic (the publish stamps `published_ns`).
    fn publish(&mut self, imported: Imported) -> Result<(), Self::Error>;
    /// Publishes what the bridge knows of the sample it just published.
    fn publish_receipt(&mut self, receipt: &BridgeReceipt) -> Result<(), Self::Error>;
}

/// One imported key.
#[derive(Debug, Clone)]
struct Route {
    sample_type: SampleType,
    gate: SenderGate,
    refusals: Throttle,
}

/// The import side of one bridge (or of one of its import threads).
#[derive(Debug, Clone)]
pub struct ImportStage {
    routes: Vec<Route>,
    local_boot_id: [u8; 16],
    /// Largest frame payload this host's frame topic holds.
    max_frame_bytes: usize,
    summary: BridgeSummary,
}

impl ImportStage {
    /// Imports `types` on a host with boot id `local_boot_id` whose frame topic holds
    /// `max_frame_bytes`.
    pub fn new(types: &[SampleType], local_boot_id: [u8; 16], max_frame_bytes: usize) -> Self {
        let routes = types
            .iter()
            .map(|&sample_type| Route { sample_type, gate: SenderGate::default(), refusals: Throttle::default() })
            .collect();
        Self { routes, local_boot_id, max_frame_bytes, summary: BridgeSummary::default() }
    }

    /// Publishes what arrives until the port says stop, then what had arrived by then.
    pub fn run<P: ImportPort>(&mut self, port: &mut P) -> Result<BridgeSummary, P::Error> {
        loop {
            match port.receive(MAX_WAIT)? {
                Received::Message(m) => self.handle(m, port)?,
                Received::Timeout => {}
                Received::Shutdown | Received::Closed => break,
            }
        }
        port.stop_receiving();
        while let Received::Message(m) = port.receive(Duration::ZERO)? {
            self.handle(m, port)?;
        }
        Ok(self.summary.clone())
    }

    /// Publishes one message's sample and its receipt, unless it is refused.
    pub fn handle<P: ImportPort>(&mut self, m: Incoming, port: &mut P) -> Result<(), P::Error> {
        let Some((imported, receipt)) = self.admit(&m) else { return Ok(()) };
        port.publish(imported)?;
        *self.summary.imported.entry(m.sample_type.name().to_string()).or_default() += 1;
        port.publish_receipt(&receipt)
    }

    /// What to publish for `m` and its receipt; None when it is refused (counted in the summary,
    /// logged) or its frame does not decode.
    pub fn admit(&mut self, m: &Incoming) -> Option<(Imported, BridgeReceipt)> {
        let name = m.sample_type.name();
        let Some(route) = self.routes.iter_mut().find(|r| r.sample_type == m.sample_type) else {
            *self.summary.refused.entry(name.to_string()).or_default() += 1;
            tracing::error!(topic = name, "refused: not an imported topic");
            return None;
        };
        let summary = &mut self.summary;
        let mut refuse = |route: &mut Route, why: &dyn std::fmt::Display| {
            *summary.refused.entry(name.to_string()).or_default() += 1;
            if let Some(count) = route.refusals.due(m.received_ns, REFUSAL_LOG_EVERY_NS) {
                let sender = sender_of(&m.message);
                tracing::error!(topic = name, sender, count, "refused: {why}");
            }
        };
        let (header, payload) = match Header::decode(&m.message) {
            Ok(decoded) => decoded,
            Err(e) => {
                refuse(route, &e);
                return None;
            }
        };
        if header.sample_type != route.sample_type {
            let e = HeaderError::WrongType { what: header.sample_type.name(), expected: route.sample_type };
            refuse(route, &e);
            return None;
        }
        match route.gate.admit(header.sender_id, header.sequence, m.received_ns) {
            Admit::Accept { lost, new_sender } => {
                if new_sender {
                    tracing::info!(
                        topic = name,
                        sender = format!("{:016x}", header.sender_id),
                        "importing from a sender"
                    );
                }
                if lost > 0 {
                    *summary.lost.entry(name.to_string()).or_default() += lost;
                }
            }
            Admit::Stale => {
                refuse(route, &"not newer than the last sample of its sender");
                return None;
            }
            Admit::OtherSender { current } => {
                refuse(route, &format!("another bridge ({current:016x}) sends this topic; one sender at a time"));
                return None;
            }
        }
        let clock = ClockMapping::for_header(&header, &self.local_boot_id, m.received_ns, m.received_real_ns);
        let (imported, sent) = match header.sample_type {
            SampleType::Frame => frame(payload, &clock, self.max_frame_bytes)?,
            t => {
                let mut sample = TopicSample::from_bytes(t, payload)?;
                let sent = *sample.meta();
                let meta = sample.meta_mut();
                meta.capture_ns = clock.to_local(sent.capture_ns);
                meta.received_ns = m.received_ns;
                (Imported::Sample(sample), sent)
            }
        };
        let receipt = BridgeReceipt {
            meta: SampleMeta {
                frame_id: sent.frame_id,
                capture_ns: clock.to_local(sent.capture_ns),
                received_ns: m.received_ns,
                published_ns: 0,
                // The time in the source needs no mapping: trackers use its differences.
                media_ns: sent.media_ns,
            },
            sender_capture_ns: sent.capture_ns,
            sender_published_ns: sent.published_ns,
            sender_sent_ns: header.sent_mono_ns,
            clock_offset_ns: clock.offset_ns,
            sequence: header.sequence,
            sender_id: header.sender_id,
            sample_type: header.sample_type as u16,
            same_host: clock.same_host as u8,
            _reserved: [0; 5],
        };
        Some((imported, receipt))
    }

    /// What was imported, refused and lost so far, by topic name.
    pub fn summary(&self) -> &BridgeSummary {
        &self.summary
    }
}

/// An imported frame (its JPEG decoded, kept after the pixels) and its header as the sender had
/// it; None when it does not decode or does not fit this host's frame topic.
fn frame(payload: &[u8], clock: &ClockMapping, max_frame_bytes: usize) -> Option<(Imported, SampleMeta)> {
    let n = std::mem::size_of::<FrameHeader>();
    let sent = wire::frame_header_from_bytes(&payload[..n])?;
    let (width, height, pixels_and_jpeg) = match wire::decode_jpeg_payload(&payload[n..], max_frame_bytes) {
        Ok(decoded) => decoded,
        Err(e) => {
            tracing::warn!(frame_id = sent.frame_id, "imported frame dropped: {e}");
            return None;
        }
    };
    let header = FrameHeader {
        capture_ns: clock.to_local(sent.capture_ns),
        width,
        height,
        stride: width * 3,
        pixel_format: PixelFormat::Rgb8 as u32,
        source_jpeg_len: (payload.len() - n) as u32,
        ..sent
    };
    Some((Imported::Frame { header, payload: pixels_and_jpeg }, sent.meta()))
}

/// The sender id of a message whose header was refused, when its bytes reach that far.
fn sender_of(message: &[u8]) -> String {
    match message.get(24..32) {
        Some(b) => format!("{:016x}", u64::from_le_bytes(b.try_into().expect("8 bytes"))),
        None => "?".into(),
    }
}

#[cfg(test)]
mod tests {
    use std::collections::VecDeque;

    use mimic_common::MotorGoals;

    use super::*;
    use crate::gate::TAKEOVER_AFTER_NS;
    use crate::header::{SenderIdentity, LAYOUT_VERSION};

    /// A port of queued messages; what is published is kept.
    #[derive(Default)]
    struct Fake {
        queue: VecDeque<Incoming>,
        /// Messages that arrive after the stop came and before the network side closed.
        after_stop: VecDeque<Incoming>,
        stopped: bool,
        published: Vec<Imported>,
        receipts: Vec<BridgeReceipt>,
    }

    impl ImportPort for Fake {
        type Error = std::convert::Infallible;
        fn receive(&mut self, _timeout: Duration) -> Result<Received, Self::Error> {
            if let Some(m) = self.queue.pop_front() {
                return Ok(Received::Message(m));
            }
            if !self.stopped {
                self.queue.append(&mut self.after_stop);
                return Ok(Received::Shutdown);
            }
            Ok(Received::Closed)
        }
        fn stop_receiving(&mut self) {
            self.stopped = true;
        }
        fn publish(&mut self, imported: Imported) -> Result<(), Self::Error> {
            self.published.push(imported);
            Ok(())
        }
        fn publish_receipt(&mut self, receipt: &BridgeReceipt) -> Result<(), Self::Error> {
            self.receipts.push(*receipt);
            Ok(())
        }
    }

    const SENDER: SenderIdentity = SenderIdentity { id: 0x51, boot_id: [9; 16] };

    fn goals_message(frame_id: u64, sequence: u64, sender: &SenderIdentity) -> Vec<u8> {
        let mut goals = MotorGoals {
            meta: SampleMeta { frame_id, capture_ns: 1_000, received_ns: 2_000, published_ns: 3_000, media_ns: 1_000 },
            ..MotorGoals::default()
        };
        goals.goals[0].goal_deg = 12.5;
        let mut bytes = Vec::new();
        wire::append_bytes(&goals, &mut bytes);
        let mut m = Header::new(SampleType::Goals, bytes.len(), sequence, sender).encode().to_vec();
        m.extend_from_slice(&bytes);
        m
    }

    fn incoming(message: Vec<u8>, received_ns: u64) -> Incoming {
        Incoming { sample_type: SampleType::Goals, message, received_ns, received_real_ns: 0 }
    }

    fn goals_of(port: &Fake) -> Vec<MotorGoals> {
        port.published
            .iter()
            .map(|p| match p {
                Imported::Sample(TopicSample::Goals(g)) => *g,
                other => panic!("{other:?}"),
            })
            .collect()
    }

    #[test]
    fn goals_from_one_host_keep_their_stamps_and_get_receipts() {
        let mut port = Fake::default();
        port.queue.extend((0..3).map(|i| incoming(goals_message(40 + i, i, &SENDER), 5_000 + i)));
        // The last one arrives while the bridge stops: it is still published.
        port.after_stop.push_back(incoming(goals_message(43, 3, &SENDER), 5_003));
        let mut stage = ImportStage::new(&[SampleType::Goals], [9; 16], 1 << 20);
        let summary = stage.run(&mut port).unwrap();
        assert_eq!(summary.imported["goals"], 4);
        let goals = goals_of(&port);
        assert_eq!(goals.iter().map(|g| g.meta.frame_id).collect::<Vec<_>>(), vec![40, 41, 42, 43]);
        for (i, (g, r)) in goals.iter().zip(&port.receipts).enumerate() {
            // Same boot: the capture stamp as it was, this side's receive time.
            assert_eq!((g.meta.capture_ns, g.meta.received_ns, g.goals[0].goal_deg), (1_000, 5_000 + i as u64, 12.5));
            assert_eq!(
                (r.meta.frame_id, r.meta.received_ns, r.sequence, r.sender_id),
                (g.meta.frame_id, 5_000 + i as u64, i as u64, 0x51)
            );
            assert_eq!(
                (r.sender_capture_ns, r.sender_published_ns, r.same_host, r.clock_offset_ns),
                (1_000, 3_000, 1, 0)
            );
            assert_eq!(r.sample_type, SampleType::Goals as u16);
        }
    }

    #[test]
    fn another_hosts_stamps_are_mapped_by_the_wall_clocks() {
        let mut stage = ImportStage::new(&[SampleType::Goals], [1; 16], 1 << 20);
        let mut m = goals_message(1, 0, &SENDER);
        // Sender: monotonic 10 s at wall 100 s; here: monotonic 50 s at wall 100 s (+ transit).
        m[32..40].copy_from_slice(&10_000_000_000u64.to_le_bytes());
        m[40..48].copy_from_slice(&100_000_000_000u64.to_le_bytes());
        let m = Incoming { received_ns: 50_001_000_000, received_real_ns: 100_001_000_000, ..incoming(m, 0) };
        let (imported, receipt) = stage.admit(&m).unwrap();
        assert_eq!((receipt.same_host, receipt.clock_offset_ns), (0, 40_000_000_000));
        let Imported::Sample(s) = imported else { panic!() };
        assert_eq!(s.meta().capture_ns, 40_000_001_000);
    }

    #[test]
    fn refused_another_layout_version_another_type_a_stale_or_a_second_sender() {
        let mut port = Fake::default();
        let mut stage = ImportStage::new(&[SampleType::Goals], [9; 16], 1 << 20);
        let mut newer = goals_message(1, 0, &SENDER);
        newer[6..8].copy_from_slice(&(LAYOUT_VERSION + 1).to_le_bytes());
        let e = Header::decode(&newer).unwrap_err().to_string();
        assert!(
            e.contains(&format!("layout version {}", LAYOUT_VERSION + 1))
                && e.contains(&format!("layout version {LAYOUT_VERSION}")),
            "{e}"
        );
        let mut pose_on_goals = goals_message(1, 0, &SENDER);
        pose_on_goals[8..10].copy_from_slice(&(SampleType::Angles as u16).to_le_bytes());
        let other = SenderIdentity { id: 0x52, ..SENDER };
        for (m, at) in [
            (newer, 0),
            (pose_on_goals, 1),
            (goals_message(7, 5, &SENDER), 2),
            (goals_message(8, 5, &SENDER), 3),
            (goals_message(9, 0, &other), 4),
            (goals_message(10, 6, &SENDER), 5),
        ] {
            stage.handle(incoming(m, at), &mut port).unwrap();
        }
        // The killed sender's successor takes over once the first has been silent long enough.
        stage.handle(incoming(goals_message(11, 0, &other), 5 + TAKEOVER_AFTER_NS), &mut port).unwrap();
        let ids: Vec<u64> = goals_of(&port).iter().map(|g| g.meta.frame_id).collect();
        assert_eq!(ids, vec![7, 10, 11]);
        let s = stage.summary();
        assert_eq!((s.imported["goals"], s.refused["goals"], s.lost.get("goals")), (3, 4, None));
        assert_eq!(port.receipts.len(), 3);
    }

    #[test]
    fn a_frame_crosses_as_its_jpeg_and_comes_out_as_rgb_with_it() {
        let (w, h) = (32u32, 16u32);
        let sent = FrameHeader {
            frame_id: 3,
            capture_ns: 777,
            width: w,
            height: h,
            stride: w * 3,
            pixel_format: PixelFormat::Rgb8 as u32,
            ..FrameHeader::default()
        };
        let jpeg = wire::encode_jpeg(&sent, &vec![60u8; (w * h * 3) as usize], 90).unwrap();
        let wire_header = FrameHeader { source_jpeg_len: jpeg.len() as u32, ..sent };
        let payload_len = std::mem::size_of::<FrameHeader>() + jpeg.len();
        let mut m = Header::new(SampleType::Frame, payload_len, 0, &SENDER).encode().to_vec();
        m.extend_from_slice(&wire::frame_header_bytes(&wire_header));
        m.extend_from_slice(&jpeg);
        let m = Incoming { sample_type: SampleType::Frame, message: m, received_ns: 900, received_real_ns: 0 };
        let mut stage = ImportStage::new(&[SampleType::Frame], [9; 16], 1 << 20);
        let (imported, receipt) = stage.admit(&m).unwrap();
        let Imported::Frame { header, payload } = imported else { panic!() };
        assert_eq!((header.frame_id, header.capture_ns, header.width, header.height), (3, 777, w, h));
        assert_eq!(header.source_jpeg(&payload), Some(&jpeg[..]));
        assert_eq!((receipt.meta.frame_id, receipt.sample_type), (3, SampleType::Frame as u16));
        // A frame too large for this host's frame topic is dropped, not published.
        let mut small = ImportStage::new(&[SampleType::Frame], [9; 16], 100);
        assert!(small.admit(&m).is_none());
    }
}
