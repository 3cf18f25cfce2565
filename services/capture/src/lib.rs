//! The capture stage of NICO Mimic: where frames come from.
//!
//! A [`Source`] yields RGB8 frames, decoding each straight into the buffer it is given (in the
//! service, a loaned slot of shared memory): a camera (nokhwa, cargo feature `camera`), a video
//! file (an `ffmpeg` subprocess, see [`video`]), an image folder or glob, or a landmark
//! JSON-lines file (MediaPipe's reference format) whose records are published as landmarks in
//! place of the pose and hands stages, with their images as frames when the paths resolve.
//! The stage's loop ([`stage`]: pacing, plays, end of stream) is written against a port; no IPC
//! here: the binary implements the port with the transport.

use std::path::{Path, PathBuf};

use mimic_common::inputs::{InputError, InputPolicy, InputTally, SkippedInput};
use mimic_common::landmarks_jsonl::{read_records, LandmarkRecord};
use mimic_common::{HandLandmarks, PoseLandmarks};

#[cfg(feature = "camera")]
mod camera;
pub mod stage;
mod video;

pub use video::{probe_video, yuv420_to_rgb8, DecodedLayout, VideoInfo, VideoSource, YuvMatrix};

#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("source {0:?}: no such file, folder or glob match")]
    NotFound(String),
    #[error("source {source_name:?}: {reason}")]
    Invalid { source_name: String, reason: String },
    #[error("source {dir:?}: cannot list folder: {source}")]
    ListFolder { dir: String, source: std::io::Error },
    #[error("image {path}: {reason}")]
    Image { path: PathBuf, reason: String },
    /// Reading an image file, or libjpeg-turbo's report on its JPEG.
    #[error("image {path}: {what}: {source}")]
    ImageIo { path: PathBuf, what: &'static str, source: std::io::Error },
    #[error("image {path}: {what}: {source}")]
    ImageFormat { path: PathBuf, what: &'static str, source: image::ImageError },
    #[error("video {path}: {reason}")]
    Video { path: PathBuf, reason: String },
    /// Starting ffprobe or ffmpeg, or reading the decoder's output.
    #[error("video {path}: {what}: {source}")]
    VideoIo { path: PathBuf, what: String, source: std::io::Error },
    #[error("camera: {0}")]
    Camera(String),
    #[error(transparent)]
    Landmarks(#[from] mimic_common::landmarks_jsonl::JsonlError),
    /// The input policy: `--strict` met an unreadable image, or none could be read.
    #[error("source {source_name:?}: {source}")]
    Input { source_name: String, source: InputError },
}

impl CaptureError {
    /// What is wrong, without the file name the variant's message starts with (for a report
    /// that names the file itself).
    pub fn reason(&self) -> String {
        match self {
            CaptureError::Image { reason, .. } | CaptureError::Video { reason, .. } => reason.clone(),
            CaptureError::Invalid { reason, .. } => reason.clone(),
            CaptureError::ImageIo { what, source, .. } => format!("{what}: {source}"),
            CaptureError::ImageFormat { what, source, .. } => format!("{what}: {source}"),
            other => other.to_string(),
        }
    }
}

pub type Result<T, E = CaptureError> = std::result::Result<T, E>;

/// What `--source` named.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceSpec {
    Camera {
        index: u32,
    },
    Video(PathBuf),
    /// Images in playing order.
    Images(Vec<PathBuf>),
    Landmarks(PathBuf),
}

const IMAGE_EXTENSIONS: [&str; 5] = ["jpg", "jpeg", "png", "JPG", "PNG"];
const LANDMARK_EXTENSIONS: [&str; 2] = ["jsonl", "ndjson"];

fn has_extension(p: &Path, exts: &[&str]) -> bool {
    p.extension().and_then(|e| e.to_str()).is_some_and(|e| exts.contains(&e))
}

/// `*` and `?` wildcard match of one file name.
pub fn wildcard_match(pattern: &str, name: &str) -> bool {
    let (p, n): (Vec<char>, Vec<char>) = (pattern.chars().collect(), name.chars().collect());
    let (mut pi, mut ni, mut star, mut mark) = (0usize, 0usize, None::<usize>, 0usize);
    while ni < n.len() {
        if pi < p.len() && (p[pi] == '?' || p[pi] == n[ni]) {
            pi += 1;
            ni += 1;
        } else if pi < p.len() && p[pi] == '*' {
            star = Some(pi);
            mark = ni;
            pi += 1;
        } else if let Some(s) = star {
            pi = s + 1;
            mark += 1;
            ni = mark;
        } else {
            return false;
        }
    }
    while pi < p.len() && p[pi] == '*' {
        pi += 1;
    }
    pi == p.len()
}

fn sorted_images(dir: &Path, pattern: Option<&str>) -> Result<Vec<PathBuf>> {
    let entries =
        std::fs::read_dir(dir).map_err(|source| CaptureError::ListFolder { dir: dir.display().to_string(), source })?;
    let mut out: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .filter(|p| match pattern {
            Some(pat) => p.file_name().and_then(|n| n.to_str()).is_some_and(|n| wildcard_match(pat, n)),
            None => has_extension(p, &IMAGE_EXTENSIONS),
        })
        .collect();
    out.sort();
    Ok(out)
}

/// A source name as the user gave it, made findable from any working directory: `camera...`
/// and paths that exist (or are absolute) as they are, other relative paths against the
/// repository root (as the config's `capture.source`, e.g. `samples/gesture`).
pub fn resolve_source_name(name: &str) -> String {
    let path = Path::new(name);
    if name.starts_with("camera") || path.is_absolute() || path.exists() {
        name.to_string()
    } else {
        mimic_common::config::resolve_in_repo(path).display().to_string()
    }
}

/// Parses a source name: `camera:N` (or `camera`), a landmark `.jsonl`, an image folder, a glob
/// in the last path component (`dir/*.jpg`), one image, or anything else as a video file.
pub fn parse_source(source: &str) -> Result<SourceSpec> {
    if let Some(rest) = source.strip_prefix("camera") {
        let index = match rest.strip_prefix(':') {
            Some(n) => n.parse().map_err(|_| CaptureError::Invalid {
                source_name: source.into(),
                reason: "camera index must be a number, e.g. camera:0".into(),
            })?,
            None if rest.is_empty() => 0,
            None => return parse_path_source(source),
        };
        return Ok(SourceSpec::Camera { index });
    }
    parse_path_source(source)
}

fn parse_path_source(source: &str) -> Result<SourceSpec> {
    let path = PathBuf::from(source);
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    if name.contains('*') || name.contains('?') {
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let images = sorted_images(dir, Some(name))?;
        if images.is_empty() {
            return Err(CaptureError::NotFound(source.into()));
        }
        return Ok(SourceSpec::Images(images));
    }
    if path.is_dir() {
        let images = sorted_images(&path, None)?;
        if images.is_empty() {
            return Err(CaptureError::Invalid {
                source_name: source.into(),
                reason: "folder holds no .jpg/.png image".into(),
            });
        }
        return Ok(SourceSpec::Images(images));
    }
    if !path.exists() {
        return Err(CaptureError::NotFound(source.into()));
    }
    if has_extension(&path, &LANDMARK_EXTENSIONS) {
        Ok(SourceSpec::Landmarks(path))
    } else if has_extension(&path, &IMAGE_EXTENSIONS) {
        Ok(SourceSpec::Images(vec![path]))
    } else {
        Ok(SourceSpec::Video(path))
    }
}

/// Landmarks of one record, published in place of the pose and hands stages.
#[derive(Debug, Clone, Copy)]
pub struct RecordedLandmarks {
    pub pose: PoseLandmarks,
    pub hands: HandLandmarks,
}

/// What a source produced for one frame.
#[derive(Debug, Clone, Copy)]
pub struct FrameInfo {
    /// Whether pixels were written (a landmark record whose image does not resolve has none).
    pub has_pixels: bool,
    pub width: u32,
    pub height: u32,
    pub landmarks: Option<RecordedLandmarks>,
}

/// A source of RGB8 frames.
pub trait Source {
    /// Largest frame this source yields, in bytes (sizes the frame topic).
    fn max_frame_bytes(&self) -> usize;
    /// Whether the source ends (files) or runs until stopped (camera).
    fn is_finite(&self) -> bool;
    /// Frames in one play, where known up front.
    fn frame_count(&self) -> Option<u64>;
    /// The frame rate the source was made at, where it has one (a video file's stream rate):
    /// its frames' media time ([`mimic_common::clock::media_ns`]) follows it. None: the play
    /// rate (`rate_fps`, else 30) sets it.
    fn nominal_fps(&self) -> Option<f64> {
        None
    }
    /// Dimensions of the next frame; None at the end of one play.
    fn peek_size(&mut self) -> Result<Option<(u32, u32)>>;
    /// The source's own JPEG of the frame the next [`Self::read_into`] decodes, where it has one
    /// (a JPEG file, an MJPEG camera buffer): the recorder stores it as it is. Called after
    /// [`Self::peek_size`], before `read_into`.
    fn next_source_jpeg(&mut self) -> Result<Option<&[u8]>> {
        Ok(None)
    }
    /// Largest JPEG [`Self::next_source_jpeg`] yields, where known up front (sizes the frame
    /// topic); 0: none, or not known (a frame whose JPEG does not fit is sent without it).
    fn max_source_jpeg_bytes(&self) -> usize {
        0
    }
    /// Decodes the next frame into `dst` (exactly width*height*3 bytes of [`Self::peek_size`]).
    fn read_into(&mut self, dst: &mut [u8]) -> Result<FrameInfo>;
    /// Landmark-only step when the frame has no pixels to write (returns the record's info).
    fn read_without_pixels(&mut self) -> Result<FrameInfo>;
    /// Whether the next frame has pixels (false: call [`Self::read_without_pixels`]).
    fn next_has_pixels(&mut self) -> bool {
        true
    }
    /// Passes over the next frame after it could not be read (an unreadable file: the next
    /// [`Self::peek_size`] is the following one). Sources that consume a frame as they read it
    /// (video, camera) need nothing here.
    fn skip_frame(&mut self) {}
    /// Starts the next play of a finite source from the beginning.
    fn rewind(&mut self) -> Result<()>;
}

/// Opens the source `spec` for `plays` plays of a finite source (0: for ever); camera settings
/// come from the pipeline config; unreadable image files are skipped or stop it by `policy`.
pub fn open_source(
    spec: &SourceSpec,
    camera: &CameraSettings,
    plays: u32,
    policy: InputPolicy,
) -> Result<Box<dyn Source>> {
    match spec {
        SourceSpec::Images(paths) => Ok(Box::new(ImageSource::open(paths.clone(), policy)?)),
        SourceSpec::Video(path) => Ok(Box::new(VideoSource::open(path, plays)?)),
        SourceSpec::Landmarks(path) => Ok(Box::new(LandmarkSource::open(path)?)),
        SourceSpec::Camera { index } => open_camera(*index, camera),
    }
}

#[derive(Debug, Clone, Copy)]
pub struct CameraSettings {
    pub width: u32,
    pub height: u32,
    pub fps: u32,
}

/// A camera found on this machine (`mimic doctor`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraListing {
    /// The `camera:N` index (nokhwa's).
    pub index: String,
    pub name: String,
    pub description: String,
    /// The formats it offers, e.g. `MJPEG 1280x720@30`; the error when they could not be read
    /// (e.g. the device is busy).
    pub formats: std::result::Result<Vec<String>, String>,
}

/// The cameras on this machine (nokhwa's query).
#[cfg(feature = "camera")]
pub fn list_cameras() -> Result<Vec<CameraListing>> {
    camera::list_cameras()
}

/// The cameras on this machine: this build has no camera support.
#[cfg(not(feature = "camera"))]
pub fn list_cameras() -> Result<Vec<CameraListing>> {
    Err(CaptureError::Camera(
        "this build has no camera support (rebuild with the `camera` feature, which needs libclang-dev)".into(),
    ))
}

/// The cameras on this machine, as `camera:N (name)`, without opening them (an error without
/// camera support).
#[cfg(feature = "camera")]
pub fn camera_names() -> Result<Vec<String>> {
    camera::names()
}

/// The cameras on this machine (an error: this build has no camera support).
#[cfg(not(feature = "camera"))]
pub fn camera_names() -> Result<Vec<String>> {
    Err(no_camera_support(0))
}

#[cfg(not(feature = "camera"))]
fn no_camera_support(index: u32) -> CaptureError {
    CaptureError::Camera(format!(
        "camera:{index} requested, but this build has no camera support (rebuild mimic-capture with `--features camera`, which needs libclang-dev)"
    ))
}

#[cfg(feature = "camera")]
fn open_camera(index: u32, settings: &CameraSettings) -> Result<Box<dyn Source>> {
    Ok(Box::new(camera::CameraSource::open(index, settings)?))
}

#[cfg(not(feature = "camera"))]
fn open_camera(index: u32, _settings: &CameraSettings) -> Result<Box<dyn Source>> {
    Err(no_camera_support(index))
}

// ---------------------------------------------------------------------------------------------
// Images

/// Decodes a JPEG with libjpeg-turbo straight into `dst` (`mimic_common::jpeg`: the decoder of
/// `mimic_vision` and OpenCV, so the frames carry exactly the pixels the perception stages were
/// checked against; a truncated or corrupt JPEG is an error, not a frame padded with grey).
fn decode_jpeg_into(path: &Path, bytes: &[u8], dst: &mut [u8]) -> Result<(u32, u32)> {
    use mimic_common::jpeg::{decode_rgb_into, JpegError};
    decode_rgb_into(bytes, dst).map_err(|e| match e {
        JpegError::Size { width, height, needed, len } => CaptureError::Image {
            path: path.to_path_buf(),
            reason: format!("is {width}x{height} ({needed} bytes RGB), the frame slot has {len} bytes"),
        },
        JpegError::Io(source) => {
            CaptureError::ImageIo { path: path.to_path_buf(), what: "not a readable image", source }
        }
        JpegError::Corrupt(message) => {
            CaptureError::Image { path: path.to_path_buf(), reason: format!("not a readable image: {message}") }
        }
    })
}

fn is_jpeg(bytes: &[u8]) -> bool {
    mimic_common::jpeg::is_jpeg(bytes)
}

fn read_image_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|source| CaptureError::ImageIo {
        path: path.to_path_buf(),
        what: "cannot open",
        source,
    })
}

/// Decodes the image file `path`, read into `bytes`, as RGB8 into `dst` (which must be
/// width*height*3 bytes of the image). JPEGs and RGB8 files decode straight into `dst`; other
/// layouts are converted.
fn decode_image_bytes(path: &Path, bytes: &[u8], dst: &mut [u8]) -> Result<(u32, u32)> {
    use image::ImageDecoder;
    let err = |reason: String| CaptureError::Image { path: path.to_path_buf(), reason };
    let format =
        |what: &'static str| move |source| CaptureError::ImageFormat { path: path.to_path_buf(), what, source };
    if is_jpeg(bytes) {
        return decode_jpeg_into(path, bytes, dst);
    }
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|source| CaptureError::ImageIo { path: path.to_path_buf(), what: "cannot read", source })?;
    let decoder = reader.into_decoder().map_err(format("not a readable image"))?;
    let (w, h) = decoder.dimensions();
    let needed = w as usize * h as usize * 3;
    if dst.len() != needed {
        return Err(err(format!("is {w}x{h} ({needed} bytes RGB), the frame slot has {} bytes", dst.len())));
    }
    if decoder.color_type() == image::ColorType::Rgb8 {
        decoder.read_image(dst).map_err(format("decode failed"))?;
    } else {
        let img = image::DynamicImage::from_decoder(decoder).map_err(format("decode failed"))?;
        dst.copy_from_slice(img.to_rgb8().as_raw());
    }
    Ok((w, h))
}

/// An image file's dimensions from its header, and its length in bytes when it is a JPEG (what
/// its frame would carry as its source JPEG; 0 otherwise).
fn image_file_info(path: &Path) -> Result<((u32, u32), usize)> {
    use std::io::Read;
    let mut start = [0u8; 8];
    let read = std::fs::File::open(path)
        .and_then(|mut f| f.read(&mut start))
        .map_err(|source| CaptureError::ImageIo { path: path.to_path_buf(), what: "cannot open", source })?;
    if !mimic_common::jpeg::is_jpeg_or_png(&start[..read]) {
        return Err(CaptureError::Image { path: path.to_path_buf(), reason: mimic_common::jpeg::NOT_AN_IMAGE.into() });
    }
    let reader = image::ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(|source| CaptureError::ImageIo { path: path.to_path_buf(), what: "cannot open", source })?;
    let jpeg = reader.format() == Some(image::ImageFormat::Jpeg);
    let size = reader.into_dimensions().map_err(|source| CaptureError::ImageFormat {
        path: path.to_path_buf(),
        what: "not a readable image",
        source,
    })?;
    let jpeg_len = if jpeg { std::fs::metadata(path).map_or(0, |m| m.len() as usize) } else { 0 };
    Ok((size, jpeg_len))
}

/// The next image file's bytes, read once: its JPEG goes out with the frame and its pixels are
/// decoded from the same bytes.
#[derive(Default)]
struct FileCache {
    index: Option<usize>,
    bytes: Vec<u8>,
}

impl FileCache {
    fn load(&mut self, index: usize, path: &Path) -> Result<&[u8]> {
        if self.index != Some(index) {
            self.index = None;
            self.bytes = read_image_file(path)?;
            self.index = Some(index);
        }
        Ok(&self.bytes)
    }

    /// The file's JPEG, if it is one.
    fn jpeg(&mut self, index: usize, path: &Path) -> Result<Option<&[u8]>> {
        let bytes = self.load(index, path)?;
        Ok(is_jpeg(bytes).then_some(bytes))
    }

    /// Decodes file `index` into `dst` from the cached bytes (read now if not cached).
    fn decode(&mut self, index: usize, path: &Path, dst: &mut [u8]) -> Result<(u32, u32)> {
        self.load(index, path)?;
        decode_image_bytes(path, &self.bytes, dst)
    }
}

pub struct ImageSource {
    paths: Vec<PathBuf>,
    sizes: Vec<(u32, u32)>,
    max_jpeg_bytes: usize,
    file: FileCache,
    next: usize,
}

/// The image files of `paths` whose header cannot be read (missing, not an image), each with
/// the reason: what [`ImageSource::open`] skips. Nothing is logged (the launcher checks a source
/// with it before starting anything).
pub fn unreadable_images(paths: &[PathBuf]) -> Vec<SkippedInput> {
    paths
        .iter()
        .filter_map(|p| {
            image_file_info(p).err().map(|e| SkippedInput { path: p.display().to_string(), reason: e.reason() })
        })
        .collect()
}

impl ImageSource {
    /// Reads every image's header up front so that the frame topic is sized for the largest;
    /// a file whose header cannot be read is skipped with a warning (or, `policy.strict`, is an
    /// error), and no readable file at all is an error. (A file whose data is truncated or
    /// corrupt is found when it is decoded, and skipped then.)
    pub fn open(paths: Vec<PathBuf>, policy: InputPolicy) -> Result<Self> {
        let source_name = |paths: &[PathBuf]| match paths {
            [one] => one.display().to_string(),
            _ => format!("{} image files", paths.len()),
        };
        let input_error = |source| CaptureError::Input { source_name: source_name(&paths), source };
        let mut tally = InputTally::new(policy);
        let mut kept = Vec::with_capacity(paths.len());
        let mut infos = Vec::with_capacity(paths.len());
        for path in &paths {
            match image_file_info(path) {
                Ok(info) => {
                    tally.read_one();
                    kept.push(path.clone());
                    infos.push(info);
                }
                Err(e) => tally.skip(path.display(), e.reason()).map_err(input_error)?,
            }
        }
        tally.finish().map_err(input_error)?;
        let max_jpeg_bytes = infos.iter().map(|(_, jpeg_len)| *jpeg_len).max().unwrap_or(0);
        let sizes = infos.into_iter().map(|(size, _)| size).collect();
        Ok(Self { paths: kept, sizes, max_jpeg_bytes, file: FileCache::default(), next: 0 })
    }
}

impl Source for ImageSource {
    fn max_frame_bytes(&self) -> usize {
        self.sizes.iter().map(|(w, h)| *w as usize * *h as usize * 3).max().unwrap_or(0)
    }
    fn is_finite(&self) -> bool {
        true
    }
    fn frame_count(&self) -> Option<u64> {
        Some(self.paths.len() as u64)
    }
    fn peek_size(&mut self) -> Result<Option<(u32, u32)>> {
        Ok(self.sizes.get(self.next).copied())
    }
    fn next_source_jpeg(&mut self) -> Result<Option<&[u8]>> {
        match self.paths.get(self.next) {
            Some(path) => self.file.jpeg(self.next, path),
            None => Ok(None),
        }
    }
    fn max_source_jpeg_bytes(&self) -> usize {
        self.max_jpeg_bytes
    }
    fn read_into(&mut self, dst: &mut [u8]) -> Result<FrameInfo> {
        let path = self.paths.get(self.next).ok_or_else(|| CaptureError::Invalid {
            source_name: "images".into(),
            reason: "read past the last image".into(),
        })?;
        let (width, height) = self.file.decode(self.next, path, dst)?;
        self.next += 1;
        Ok(FrameInfo { has_pixels: true, width, height, landmarks: None })
    }
    fn read_without_pixels(&mut self) -> Result<FrameInfo> {
        Err(CaptureError::Invalid { source_name: "images".into(), reason: "every image frame has pixels".into() })
    }
    fn skip_frame(&mut self) {
        self.next = (self.next + 1).min(self.paths.len());
    }
    fn rewind(&mut self) -> Result<()> {
        self.next = 0;
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Landmark records

pub struct LandmarkSource {
    records: Vec<LandmarkRecord>,
    /// The image of each record where its `source` resolves (relative to the file's folder).
    images: Vec<Option<(PathBuf, (u32, u32))>>,
    max_jpeg_bytes: usize,
    file: FileCache,
    next: usize,
}

impl LandmarkSource {
    pub fn open(path: &Path) -> Result<Self> {
        let records: Vec<LandmarkRecord> = read_records(path)?.into_iter().filter(|r| r.error.is_none()).collect();
        if records.is_empty() {
            return Err(CaptureError::Invalid {
                source_name: path.display().to_string(),
                reason: "holds no landmark record".into(),
            });
        }
        let base = path.parent().unwrap_or(Path::new("."));
        let mut max_jpeg_bytes = 0;
        let images = records
            .iter()
            .map(|r| {
                let p = Path::new(&r.source);
                let p = if p.is_absolute() { p.to_path_buf() } else { base.join(p) };
                if !(p.is_file() && has_extension(&p, &IMAGE_EXTENSIONS)) {
                    return None;
                }
                let (size, jpeg_len) = image_file_info(&p).ok()?;
                max_jpeg_bytes = max_jpeg_bytes.max(jpeg_len);
                Some((p, size))
            })
            .collect();
        Ok(Self { records, images, max_jpeg_bytes, file: FileCache::default(), next: 0 })
    }

    /// How many records have an image that will be published as a frame.
    pub fn frames_with_images(&self) -> usize {
        self.images.iter().filter(|i| i.is_some()).count()
    }

    fn take_landmarks(&mut self) -> Result<RecordedLandmarks> {
        let rec = self.records.get(self.next).ok_or_else(|| CaptureError::Invalid {
            source_name: "landmarks".into(),
            reason: "read past the last record".into(),
        })?;
        let bad = |(field, reason): (String, String)| CaptureError::Invalid {
            source_name: format!("record of frame {}", rec.frame),
            reason: format!("{field}: {reason}"),
        };
        let pose = rec.pose_landmarks().map_err(bad)?;
        let hands = rec.hand_landmarks().map_err(bad)?;
        Ok(RecordedLandmarks { pose, hands })
    }
}

impl Source for LandmarkSource {
    fn max_frame_bytes(&self) -> usize {
        self.images.iter().flatten().map(|(_, (w, h))| *w as usize * *h as usize * 3).max().unwrap_or(0)
    }
    fn is_finite(&self) -> bool {
        true
    }
    fn frame_count(&self) -> Option<u64> {
        Some(self.records.len() as u64)
    }
    fn peek_size(&mut self) -> Result<Option<(u32, u32)>> {
        Ok(self.records.get(self.next).map(|r| match &self.images[self.next] {
            Some((_, size)) => *size,
            None => (r.image_size[0], r.image_size[1]),
        }))
    }
    fn next_has_pixels(&mut self) -> bool {
        self.images.get(self.next).is_some_and(|i| i.is_some())
    }
    fn next_source_jpeg(&mut self) -> Result<Option<&[u8]>> {
        match self.images.get(self.next) {
            Some(Some((path, _))) => self.file.jpeg(self.next, path),
            _ => Ok(None),
        }
    }
    fn max_source_jpeg_bytes(&self) -> usize {
        self.max_jpeg_bytes
    }
    fn read_into(&mut self, dst: &mut [u8]) -> Result<FrameInfo> {
        let landmarks = self.take_landmarks()?;
        let Some(Some((path, _))) = self.images.get(self.next) else {
            return Err(CaptureError::Invalid {
                source_name: "landmarks".into(),
                reason: "record has no image".into(),
            });
        };
        let (width, height) = self.file.decode(self.next, path, dst)?;
        self.next += 1;
        Ok(FrameInfo { has_pixels: true, width, height, landmarks: Some(landmarks) })
    }
    fn read_without_pixels(&mut self) -> Result<FrameInfo> {
        let landmarks = self.take_landmarks()?;
        let rec = &self.records[self.next];
        let (width, height) = (rec.image_size[0], rec.image_size[1]);
        self.next += 1;
        Ok(FrameInfo { has_pixels: false, width, height, landmarks: Some(landmarks) })
    }
    fn skip_frame(&mut self) {
        self.next = (self.next + 1).min(self.records.len());
    }
    fn rewind(&mut self) -> Result<()> {
        self.next = 0;
        Ok(())
    }
}

/// Paces frames at a fixed rate: `next_deadline` advances by one period per frame and never
/// runs ahead of real time by more than one period after a stall.
#[derive(Debug, Clone)]
pub struct RatePacer {
    period_ns: u64,
    next_ns: Option<u64>,
}

impl RatePacer {
    /// `fps` = 0: no pacing.
    pub fn new(fps: f64) -> Self {
        let period_ns = if fps > 0.0 { (1e9 / fps) as u64 } else { 0 };
        Self { period_ns, next_ns: None }
    }
    /// How long to wait before the frame due now may be taken (at `now_ns`).
    pub fn wait_ns(&mut self, now_ns: u64) -> u64 {
        if self.period_ns == 0 {
            return 0;
        }
        let due = *self.next_ns.get_or_insert(now_ns);
        // After a stall, restart the schedule instead of bursting to catch up.
        let due = if now_ns > due + self.period_ns { now_ns } else { due };
        self.next_ns = Some(due + self.period_ns);
        due.saturating_sub(now_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Without a camera (or with the `camera` feature off) asking for one is a clear error that
    /// names the device; index 63 so that a machine with cameras gives the same answer.
    #[test]
    fn a_missing_camera_is_a_clear_error_naming_the_device() {
        let spec = parse_source("camera:63").unwrap();
        let settings = CameraSettings { width: 1280, height: 720, fps: 30 };
        let error = match open_source(&spec, &settings, 1, InputPolicy::SKIP) {
            Ok(_) => panic!("camera:63 opened"),
            Err(e) => e.to_string(),
        };
        assert!(error.contains("camera:63"), "{error}");
        if cfg!(feature = "camera") {
            assert!(error.contains("no camera found") || error.contains("cannot be opened"), "{error}");
        } else {
            assert!(error.contains("--features camera"), "{error}");
        }
    }

    #[test]
    fn wildcards() {
        assert!(wildcard_match("*.jpg", "frame_000.jpg"));
        assert!(wildcard_match("frame_0?1.*", "frame_001.png"));
        assert!(!wildcard_match("*.jpg", "frame.png"));
        assert!(wildcard_match("*", ""));
        assert!(!wildcard_match("a*b", "acd"));
    }

    fn write_rgb_png(path: &Path, w: u32, h: u32, seed: u8) {
        let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([x as u8 ^ seed, y as u8, seed]));
        img.save(path).unwrap();
    }

    #[test]
    fn folder_and_glob_sources_play_sorted_and_decode_in_place() {
        let dir = tempfile::tempdir().unwrap();
        write_rgb_png(&dir.path().join("b.png"), 8, 4, 2);
        write_rgb_png(&dir.path().join("a.png"), 8, 4, 1);
        std::fs::write(dir.path().join("notes.txt"), "x").unwrap();
        let spec = parse_source(dir.path().to_str().unwrap()).unwrap();
        let SourceSpec::Images(paths) = &spec else { panic!("{spec:?}") };
        assert_eq!(paths.len(), 2);
        assert!(paths[0].ends_with("a.png"));
        let glob = format!("{}/b*.png", dir.path().display());
        assert_eq!(parse_source(&glob).unwrap(), SourceSpec::Images(vec![dir.path().join("b.png")]));

        let mut src =
            open_source(&spec, &CameraSettings { width: 1, height: 1, fps: 1 }, 1, InputPolicy::SKIP).unwrap();
        assert_eq!(src.max_frame_bytes(), 8 * 4 * 3);
        let mut buf = vec![0u8; 8 * 4 * 3];
        assert_eq!(src.peek_size().unwrap(), Some((8, 4)));
        src.read_into(&mut buf).unwrap();
        assert_eq!(&buf[0..3], &[1, 0, 1]); // pixel (0,0) of a.png
        src.read_into(&mut buf).unwrap();
        assert_eq!(&buf[3..6], &[1 ^ 2, 0, 2]); // pixel (1,0) of b.png
        assert_eq!(src.peek_size().unwrap(), None);
        src.rewind().unwrap();
        assert_eq!(src.peek_size().unwrap(), Some((8, 4)));
    }

    /// A JPEG file's frame carries the file's bytes as its source JPEG, decoded from the same
    /// bytes; a PNG's carries none. The topic is sized for the largest JPEG.
    #[test]
    fn jpeg_files_yield_their_own_bytes_as_source_jpeg() {
        let dir = tempfile::tempdir().unwrap();
        let jpeg_path = dir.path().join("a.jpg");
        std::fs::copy(mimic_common::config::repo_root().join("samples/gesture/frame_000.jpg"), &jpeg_path).unwrap();
        let jpeg = std::fs::read(&jpeg_path).unwrap();
        let ((w, h), jpeg_len) = image_file_info(&jpeg_path).unwrap();
        assert_eq!(jpeg_len, jpeg.len());
        write_rgb_png(&dir.path().join("b.png"), w, h, 3);
        let mut src = ImageSource::open(vec![jpeg_path.clone(), dir.path().join("b.png")], InputPolicy::SKIP).unwrap();
        assert_eq!(src.max_source_jpeg_bytes(), jpeg.len());

        assert_eq!(src.peek_size().unwrap(), Some((w, h)));
        assert_eq!(src.next_source_jpeg().unwrap(), Some(&jpeg[..]));
        let mut pixels = vec![0u8; w as usize * h as usize * 3];
        src.read_into(&mut pixels).unwrap();
        let expected = image::load_from_memory(&jpeg).unwrap().to_rgb8();
        // The same decoder as the perception stages' (libjpeg-turbo); image's differs slightly.
        let mut again = vec![0u8; pixels.len()];
        decode_jpeg_into(&jpeg_path, &jpeg, &mut again).unwrap();
        assert_eq!(pixels, again);
        let close = pixels.iter().zip(expected.as_raw()).filter(|(a, b)| a.abs_diff(**b) > 8).count();
        assert!(close < pixels.len() / 100, "{close} of {} bytes far from another decoder's", pixels.len());

        assert_eq!(src.next_source_jpeg().unwrap(), None, "a PNG has no source JPEG");
        src.read_into(&mut pixels).unwrap();
        assert_eq!(&pixels[0..3], &[3, 0, 3]);
        assert_eq!(src.next_source_jpeg().unwrap(), None, "past the end");
    }

    #[test]
    fn unreadable_images_are_skipped_and_none_readable_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("broken.jpg");
        std::fs::write(&bad, b"not a jpeg at all").unwrap();
        let good = dir.path().join("good.png");
        write_rgb_png(&good, 4, 2, 0);
        let camera = CameraSettings { width: 1, height: 1, fps: 1 };
        let err = match open_source(&SourceSpec::Images(vec![bad.clone()]), &camera, 1, InputPolicy::SKIP) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("a broken image must not open"),
        };
        assert!(err.contains("broken.jpg") && err.contains("not a JPEG or PNG image"), "{err}");
        assert!(err.contains("none of the 1 inputs could be read"), "{err}");
        let both = vec![bad.clone(), good.clone(), dir.path().join("missing.png")];
        let src = open_source(&SourceSpec::Images(both.clone()), &camera, 1, InputPolicy::SKIP).unwrap();
        assert_eq!(src.frame_count(), Some(1));
        let unreadable = unreadable_images(&both);
        assert_eq!(unreadable.len(), 2);
        assert!(unreadable[0].path.ends_with("broken.jpg") && unreadable[0].reason.contains("not a JPEG or PNG"));
        assert!(unreadable[1].path.ends_with("missing.png") && unreadable[1].reason.contains("cannot open"));
        let err = match open_source(&SourceSpec::Images(both), &camera, 1, InputPolicy::STRICT) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("--strict opened a folder with a broken image"),
        };
        assert!(err.contains("broken.jpg") && err.contains("--strict"), "{err}");
        assert!(matches!(parse_source("/nonexistent/x.mp4"), Err(CaptureError::NotFound(_))));
    }

    #[test]
    fn a_truncated_jpeg_is_not_played_as_a_whole_frame() {
        let dir = tempfile::tempdir().unwrap();
        let bytes = std::fs::read(mimic_common::config::repo_root().join("samples/gesture/frame_000.jpg")).unwrap();
        let cut = dir.path().join("cut.jpg");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        // The header is whole: the file opens; its data is found short when decoded.
        let mut src = ImageSource::open(vec![cut], InputPolicy::SKIP).unwrap();
        let (w, h) = src.peek_size().unwrap().unwrap();
        let mut pixels = vec![0u8; w as usize * h as usize * 3];
        let err = src.read_into(&mut pixels).unwrap_err().to_string();
        assert!(err.contains("cut.jpg") && err.contains("Premature end of JPEG file"), "{err}");
    }

    #[test]
    fn landmark_records_resolve_their_images() {
        let path = mimic_common::config::repo_root().join("samples/gesture/mediapipe_reference_video.jsonl");
        let mut src = LandmarkSource::open(&path).unwrap();
        assert_eq!(src.frame_count(), Some(49));
        assert_eq!(src.frames_with_images(), 49);
        assert!(src.next_has_pixels());
        let (w, h) = src.peek_size().unwrap().unwrap();
        let mut buf = vec![0u8; w as usize * h as usize * 3];
        let info = src.read_into(&mut buf).unwrap();
        let lm = info.landmarks.unwrap();
        assert!(lm.pose.is_present());
        assert_eq!(lm.pose.meta.frame_id, 0);
        assert!(buf.iter().any(|b| *b != 0));
    }

    #[test]
    fn pacer_spaces_frames_and_does_not_burst_after_a_stall() {
        let mut p = RatePacer::new(10.0);
        assert_eq!(p.wait_ns(1_000), 0);
        assert_eq!(p.wait_ns(1_000), 100_000_000);
        // A long stall: the next frame goes at once, then the period applies again.
        assert_eq!(p.wait_ns(2_000_000_000), 0);
        assert_eq!(p.wait_ns(2_000_000_000), 100_000_000);
        assert_eq!(RatePacer::new(0.0).wait_ns(5), 0);
    }
}
