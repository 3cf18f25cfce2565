//! Writes one session's MCAP file.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use foxglove::Encode;
use mcap::records::{MessageHeader, Metadata};
use mimic_common::config::ImageEncoding;
use mimic_common::FrameHeader;

use crate::view_channels::{view_channels, SampleViews, ViewMessage};
use crate::views;
use crate::{AnySample, RecordingError, TopicKind, MCAP_PROFILE, RAW_ENCODING};

#[derive(Debug, Clone)]
pub struct WriterOptions {
    pub image_encoding: ImageEncoding,
    pub jpeg_quality: u8,
    pub chunk_size_bytes: u64,
}

pub use crate::view_channels::topics;

pub struct SessionWriter {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    opts: WriterOptions,
    raw: HashMap<TopicKind, u16>,
    views: HashMap<&'static str, u16>,
    sequence: u32,
    written: BTreeMap<String, u64>,
    buf: Vec<u8>,
    sample_views: SampleViews,
    view_messages: Vec<ViewMessage>,
}

impl SessionWriter {
    /// Creates `path` with every channel declared up front and `metadata` as the "session" record.
    pub fn create(
        path: &Path,
        opts: WriterOptions,
        metadata: BTreeMap<String, String>,
    ) -> Result<Self, RecordingError> {
        let name = || path.display().to_string();
        let err = |source: mcap::McapError| RecordingError::Write { path: name(), source };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| RecordingError::CreateDir {
                path: name(),
                dir: dir.display().to_string(),
                source,
            })?;
        }
        let file = File::create(path).map_err(|source| RecordingError::Create { path: name(), source })?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(opts.chunk_size_bytes))
            .profile(MCAP_PROFILE)
            .library(format!("mimic-recorder {}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(err)?;

        let mut raw = HashMap::new();
        for kind in TopicKind::ALL {
            let schema = writer.add_schema(kind.type_name(), "", &[]).map_err(err)?;
            let meta = BTreeMap::from([
                ("type_name".to_string(), kind.type_name().to_string()),
                ("size".to_string(), kind.sample_size().to_string()),
                ("layout".to_string(), "repr(C), little endian, as in shared memory".to_string()),
            ]);
            let id = writer.add_channel(schema, &kind.raw_channel(), RAW_ENCODING, &meta).map_err(err)?;
            raw.insert(kind, id);
        }

        let mut views_ch = HashMap::new();
        let view = |source| RecordingError::View { path: name(), source };
        for channel in view_channels(opts.image_encoding).map_err(view)? {
            let schema = &channel.schema;
            let sid = writer.add_schema(&schema.name, &schema.encoding, &schema.data).map_err(err)?;
            let cid =
                writer.add_channel(sid, channel.topic, &channel.message_encoding, &BTreeMap::new()).map_err(err)?;
            views_ch.insert(channel.topic, cid);
        }
        writer.write_metadata(&Metadata { name: "session".into(), metadata }).map_err(err)?;
        Ok(Self {
            path: path.to_path_buf(),
            writer,
            opts,
            raw,
            views: views_ch,
            sequence: 0,
            written: BTreeMap::new(),
            buf: Vec::with_capacity(64 << 10),
            sample_views: SampleViews::default(),
            view_messages: Vec::new(),
        })
    }

    fn name(&self) -> String {
        self.path.display().to_string()
    }

    fn err(&self, source: mcap::McapError) -> RecordingError {
        RecordingError::Write { path: self.name(), source }
    }

    fn rejected(&self, reason: String) -> RecordingError {
        RecordingError::Rejected { path: self.name(), reason }
    }

    fn put(&mut self, channel_id: u16, log_time: u64, data: &[u8], counter: &str) -> Result<(), RecordingError> {
        self.sequence = self.sequence.wrapping_add(1);
        let header = MessageHeader { channel_id, sequence: self.sequence, log_time, publish_time: log_time };
        self.writer.write_to_known_channel(&header, data).map_err(|e| self.err(e))?;
        *self.written.entry(counter.to_string()).or_default() += 1;
        Ok(())
    }

    fn put_foxglove<M: Encode<Error = prost::EncodeError>>(
        &mut self,
        topic: &'static str,
        log_time: u64,
        msg: &M,
    ) -> Result<(), RecordingError> {
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        msg.encode(&mut buf).map_err(|source| RecordingError::Encode { path: self.name(), topic, source })?;
        let id = self.views[topic];
        let r = self.put(id, log_time, &buf, topic);
        self.buf = buf;
        r
    }

    /// Writes a sample's raw bytes and its Foxglove views. Log time = its publish stamp.
    pub fn write_sample(&mut self, sample: &AnySample) -> Result<(), RecordingError> {
        let kind = sample.kind();
        let log_time = sample.meta().published_ns;
        let raw_id = self.raw[&kind];
        self.put(raw_id, log_time, &sample.to_bytes(), &kind.raw_channel())?;
        let mut messages = std::mem::take(&mut self.view_messages);
        messages.clear();
        let r = self.sample_views.views(sample, &|_| true, &mut messages);
        let r = r.map_err(|source| RecordingError::View { path: self.name(), source }).and_then(|()| {
            messages.iter().try_for_each(|m| self.put(self.views[m.topic], m.log_time_ns, &m.data, m.topic))
        });
        self.view_messages = messages;
        r
    }

    /// Writes a frame: its header on the raw channel, its pixels as an image.
    pub fn write_frame(&mut self, header: &FrameHeader, pixels: &[u8]) -> Result<(), RecordingError> {
        if pixels.len() < header.pixels_len() {
            return Err(self.rejected(format!(
                "frame {} has {} bytes of pixels, its header says {}",
                header.frame_id,
                pixels.len(),
                header.pixels_len()
            )));
        }
        self.write_sample(&AnySample::Frame(*header))?;
        let log_time = header.published_ns;
        match self.opts.image_encoding {
            ImageEncoding::Raw => self.put_foxglove(topics::IMAGE, log_time, &views::raw_image(header, pixels)),
            ImageEncoding::Jpeg => {
                let img = views::compressed_image(header, pixels, self.opts.jpeg_quality).map_err(|source| {
                    RecordingError::JpegEncode { path: self.name(), frame_id: header.frame_id, source }
                })?;
                self.put_foxglove(topics::IMAGE, log_time, &img)
            }
        }
    }

    /// Writes a frame whose source JPEG came with it (`header.source_jpeg_len` bytes): its header
    /// on the raw channel, the JPEG as it is as the image, whatever `image_encoding` says (the
    /// recorder sends only JPEG-mode frames here).
    pub fn write_source_jpeg(&mut self, header: &FrameHeader, jpeg: Vec<u8>) -> Result<(), RecordingError> {
        if jpeg.len() != header.source_jpeg_len as usize {
            return Err(self.rejected(format!(
                "frame {} has {} bytes of source JPEG, its header says {}",
                header.frame_id,
                jpeg.len(),
                header.source_jpeg_len
            )));
        }
        self.write_sample(&AnySample::Frame(*header))?;
        self.put_foxglove(topics::IMAGE, header.published_ns, &views::jpeg_image(header, jpeg))
    }

    /// Messages written so far per channel.
    pub fn written(&self) -> &BTreeMap<String, u64> {
        &self.written
    }

    /// Writes `stats` as the "recorder_stats" metadata record and finalises the file (summary,
    /// indexes, footer).
    pub fn finish(mut self, stats: BTreeMap<String, String>) -> Result<PathBuf, RecordingError> {
        self.writer
            .write_metadata(&Metadata { name: "recorder_stats".into(), metadata: stats })
            .map_err(|e| self.err(e))?;
        self.writer.finish().map_err(|e| self.err(e))?;
        let path = self.path;
        let flush = |source: std::io::Error| RecordingError::Flush { path: path.display().to_string(), source };
        let file = self.writer.into_inner().into_inner().map_err(|e| flush(e.into_error()))?;
        file.sync_all().map_err(flush)?;
        Ok(path)
    }
}
