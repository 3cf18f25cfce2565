//! Reads a session back: every raw sample in log-time order, the frames' pixels and the
//! metadata records.

use std::collections::BTreeMap;
use std::path::Path;

use foxglove::Decode;
use mimic_common::FrameHeader;

use crate::writer::topics;
use crate::{AnySample, RecordingError, TopicKind, RAW_ENCODING};

/// One raw sample with its MCAP log time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordedSample {
    pub log_time: u64,
    pub sample: AnySample,
}

/// Pixels of one recorded frame.
#[derive(Debug, Clone)]
pub enum RecordedImage {
    /// foxglove.RawImage: exact.
    Raw { width: u32, height: u32, step: u32, data: Vec<u8> },
    /// foxglove.CompressedImage (JPEG): decoded on demand.
    Jpeg(Vec<u8>),
}

impl RecordedImage {
    /// RGB8 pixels, tightly packed.
    pub fn to_rgb8(&self) -> Result<(u32, u32, Vec<u8>), RecordingError> {
        match self {
            RecordedImage::Raw { width, height, step, data } => {
                let row = *width as usize * 3;
                if *step as usize == row {
                    Ok((*width, *height, data.clone()))
                } else {
                    let rows = *height as usize;
                    let packed = (0..rows).flat_map(|r| &data[r * *step as usize..][..row]).copied().collect();
                    Ok((*width, *height, packed))
                }
            }
            // libjpeg-turbo, like capture and the perception stages.
            RecordedImage::Jpeg(bytes) => std::panic::catch_unwind(|| -> std::io::Result<(u32, u32, Vec<u8>)> {
                let d = mozjpeg::Decompress::new_mem(bytes)?;
                let mut started = d.rgb()?;
                let (w, h) = (started.width() as u32, started.height() as u32);
                let data = started.read_scanlines::<u8>()?;
                started.finish()?;
                Ok((w, h, data))
            })
            .unwrap_or_else(|_| Err(std::io::Error::new(std::io::ErrorKind::InvalidData, "corrupt data")))
            .map_err(|source| RecordingError::JpegDecode { source }),
        }
    }
}

pub struct Recording {
    /// Raw samples of every topic, in log-time order (stable for equal times).
    pub samples: Vec<RecordedSample>,
    /// Frame pixels in file order.
    pub images: Vec<RecordedImage>,
    /// The capture stamp of each of `images` (its frame header's `capture_ns`): a frame whose
    /// image the recorder could not keep up with has a header and no image.
    pub image_capture_ns: Vec<u64>,
    /// Metadata records by name (e.g. "session", "recorder_stats").
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Messages per MCAP topic.
    pub channel_counts: BTreeMap<String, u64>,
}

impl Recording {
    /// Reads the whole file. A truncated or corrupt file is an error that says how far it read.
    pub fn open(path: &Path) -> Result<Self, RecordingError> {
        let p = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| RecordingError::Io { path: p.clone(), source })?;
        Self::from_bytes(&bytes, &p)
    }

    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<Self, RecordingError> {
        let path = || origin.to_string();
        let corrupt =
            |messages: usize, source: mcap::McapError| RecordingError::Corrupt { path: path(), messages, source };
        let bad = |messages: usize, reason: String| RecordingError::BadMessage { path: path(), messages, reason };
        let decode = |messages: usize, topic: &str, source: prost::DecodeError| RecordingError::Decode {
            path: path(),
            messages,
            topic: topic.to_string(),
            source,
        };
        let stream = mcap::MessageStream::new(bytes).map_err(|e| corrupt(0, e))?;
        let mut samples = Vec::new();
        let mut images = Vec::new();
        let mut image_capture_ns = Vec::new();
        let mut channel_counts: BTreeMap<String, u64> = BTreeMap::new();
        let mut read = 0usize;
        for message in stream {
            let message = message.map_err(|e| corrupt(read, e))?;
            read += 1;
            let topic = message.channel.topic.as_str();
            *channel_counts.entry(topic.to_string()).or_default() += 1;
            if message.channel.message_encoding == RAW_ENCODING {
                let kind = topic
                    .strip_prefix("/raw/")
                    .and_then(TopicKind::from_name)
                    .ok_or_else(|| bad(read, format!("unknown raw channel {topic:?}")))?;
                let sample = AnySample::from_bytes(kind, &message.data).ok_or_else(|| {
                    bad(
                        read,
                        format!(
                            "{topic}: sample of {} bytes, {} expects {} (recorded by an incompatible version?)",
                            message.data.len(),
                            kind.type_name(),
                            kind.sample_size()
                        ),
                    )
                })?;
                samples.push(RecordedSample { log_time: message.log_time, sample });
            } else if topic == topics::IMAGE {
                let schema = message.channel.schema.as_ref().map(|s| s.name.as_str()).unwrap_or("");
                let ns = |t: Option<foxglove::messages::Timestamp>| {
                    t.map(|t| t.sec() as u64 * 1_000_000_000 + t.nsec() as u64).unwrap_or(0)
                };
                let (image, stamp) = if schema == "foxglove.RawImage" {
                    let m =
                        foxglove::messages::RawImage::decode(&message.data[..]).map_err(|e| decode(read, topic, e))?;
                    let stamp = ns(m.timestamp);
                    (
                        RecordedImage::Raw { width: m.width, height: m.height, step: m.step, data: m.data.to_vec() },
                        stamp,
                    )
                } else {
                    let m = foxglove::messages::CompressedImage::decode(&message.data[..])
                        .map_err(|e| decode(read, topic, e))?;
                    let stamp = ns(m.timestamp);
                    (RecordedImage::Jpeg(m.data.to_vec()), stamp)
                };
                images.push(image);
                image_capture_ns.push(stamp);
            }
        }
        if read == 0 {
            return Err(RecordingError::Invalid { path: origin.to_string(), reason: "holds no message".into() });
        }
        samples.sort_by_key(|s| s.log_time);
        let metadata = read_metadata(bytes).unwrap_or_default();
        Ok(Self { samples, images, image_capture_ns, metadata, channel_counts })
    }

    /// Frame headers in file order, paired with their images where recorded.
    pub fn frames(&self) -> Vec<FrameHeader> {
        let mut frames: Vec<(u64, FrameHeader)> = self
            .samples
            .iter()
            .filter_map(|s| match s.sample {
                AnySample::Frame(h) => Some((s.log_time, h)),
                _ => None,
            })
            .collect();
        frames.sort_by_key(|(t, _)| *t);
        frames.into_iter().map(|(_, h)| h).collect()
    }

    /// The image recorded for a frame captured at `capture_ns`, if any.
    pub fn image_of(&self, capture_ns: u64) -> Option<&RecordedImage> {
        self.image_capture_ns.iter().position(|&t| t == capture_ns).map(|i| &self.images[i])
    }

    pub fn of_kind(&self, kind: TopicKind) -> impl Iterator<Item = &RecordedSample> {
        self.samples.iter().filter(move |s| s.sample.kind() == kind)
    }
}

fn read_metadata(bytes: &[u8]) -> Option<BTreeMap<String, BTreeMap<String, String>>> {
    let summary = mcap::Summary::read(bytes).ok()??;
    let mut out = BTreeMap::new();
    for index in &summary.metadata_indexes {
        if let Ok(m) = mcap::read::metadata(bytes, index) {
            out.insert(m.name, m.metadata);
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::writer::{SessionWriter, WriterOptions};
    use mimic_common::config::ImageEncoding;

    /// A frame whose image the recorder dropped keeps its header; images pair with headers by
    /// capture stamp, not by position.
    #[test]
    fn frames_without_images_keep_their_headers_and_the_pairing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.mcap");
        let opts = WriterOptions { image_encoding: ImageEncoding::Raw, jpeg_quality: 80, chunk_size_bytes: 4096 };
        let mut w = SessionWriter::create(&path, opts, BTreeMap::new()).unwrap();
        let header = |id: u64| FrameHeader {
            frame_id: id,
            capture_ns: 5_000_000_000 + id * 33_000_000,
            published_ns: 6_000_000_000 + id,
            width: 2,
            height: 1,
            stride: 6,
            pixel_format: mimic_common::PixelFormat::Rgb8 as u32,
            ..FrameHeader::default()
        };
        w.write_frame(&header(0), &[0; 6]).unwrap();
        w.write_sample(&AnySample::Frame(header(1))).unwrap(); // image dropped
        w.write_frame(&header(2), &[2; 6]).unwrap();
        w.finish(BTreeMap::new()).unwrap();

        let rec = Recording::open(&path).unwrap();
        assert_eq!(rec.frames().iter().map(|h| h.frame_id).collect::<Vec<_>>(), vec![0, 1, 2]);
        assert_eq!(rec.images.len(), 2);
        assert!(rec.image_of(header(1).capture_ns).is_none());
        let (_, _, px) = rec.image_of(header(2).capture_ns).unwrap().to_rgb8().unwrap();
        assert_eq!(px, vec![2; 6]);
    }

    /// A frame's source JPEG is stored byte for byte (and decodes to what capture decoded); a
    /// frame without one is encoded; a length that disagrees with the header is an error.
    #[test]
    fn a_source_jpeg_is_recorded_as_it_is() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.mcap");
        let opts = WriterOptions { image_encoding: ImageEncoding::Jpeg, jpeg_quality: 80, chunk_size_bytes: 4096 };
        let mut w = SessionWriter::create(&path, opts, BTreeMap::new()).unwrap();
        let jpeg = std::fs::read(mimic_common::config::repo_root().join("samples/gesture/frame_000.jpg")).unwrap();
        let (width, height) = (1280, 720);
        let header = |id: u64, jpeg_len: usize| FrameHeader {
            frame_id: id,
            capture_ns: 1_000 + id,
            published_ns: 2_000 + id,
            width,
            height,
            stride: width * 3,
            pixel_format: mimic_common::PixelFormat::Rgb8 as u32,
            source_jpeg_len: jpeg_len as u32,
            ..FrameHeader::default()
        };
        w.write_source_jpeg(&header(0, jpeg.len()), jpeg.clone()).unwrap();
        let gray = vec![128u8; (width * height * 3) as usize];
        w.write_frame(&header(1, 0), &gray).unwrap();
        let err = w.write_source_jpeg(&header(2, jpeg.len() + 1), jpeg.clone()).unwrap_err().to_string();
        assert!(err.contains("frame 2") && err.contains("source JPEG"), "{err}");
        w.finish(BTreeMap::new()).unwrap();

        let rec = Recording::open(&path).unwrap();
        assert_eq!(rec.frames()[0].source_jpeg_len as usize, jpeg.len());
        match rec.image_of(header(0, 0).capture_ns).unwrap() {
            RecordedImage::Jpeg(bytes) => assert!(bytes == &jpeg, "the recorded JPEG differs from the source's"),
            other => panic!("{other:?}"),
        }
        let encoded = rec.image_of(header(1, 0).capture_ns).unwrap();
        assert!(matches!(encoded, RecordedImage::Jpeg(b) if b != &jpeg));
        let (_, _, px) = encoded.to_rgb8().unwrap();
        assert!(px.iter().all(|v| v.abs_diff(128) <= 1));
    }
}
