//! Video files through an `ffmpeg` subprocess.
//!
//! A file stored as 8-bit 4:2:0 (nearly every H.264/H.265/VP9 file) is handed over as its own
//! planes, untouched by ffmpeg, and converted to RGB8 here straight into the frame slot: ffmpeg's
//! swscale conversion and the larger RGB pipe traffic cost ~1.5 ms of CPU a 1280x720 frame, more
//! than the SIMD conversion here. Any other pixel format is converted to RGB8 by ffmpeg and read
//! straight into the slot. The decoder runs at a lower priority, so that on a small machine it
//! decodes in the gaps the perception stages leave instead of preempting them; a reader thread
//! drains its pipe ahead, so a frame due never waits for the decoder to be scheduled. One ffmpeg
//! process plays the file as many times as asked (its `-stream_loop`).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::mpsc::{self, Receiver, Sender, SyncSender};

use crate::{CaptureError, FrameInfo, Result, Source};

/// Video stream facts from ffprobe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VideoInfo {
    pub width: u32,
    pub height: u32,
    /// Frames per second the file declares (0 when unknown).
    pub fps: f64,
    pub frame_count: Option<u64>,
    /// Duration the container declares, in seconds.
    pub duration_s: Option<f64>,
    /// How the decoder hands frames over.
    pub layout: DecodedLayout,
}

/// What the decoder writes per frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecodedLayout {
    /// Packed RGB8, converted by ffmpeg (pixel formats other than 8-bit 4:2:0, odd sizes).
    Rgb24,
    /// The file's own 8-bit 4:2:0 planes (Y, then U and V at half width and height), converted
    /// to RGB8 here with the stream's matrix and range, as ffmpeg's own conversion would.
    /// `yuvj`: the file's pixel format is ffmpeg's (deprecated) full-range `yuvj420p` rather than
    /// `yuv420p`; ffmpeg is asked for the file's own, so that it inserts no conversion.
    Yuv420 { full_range: bool, matrix: YuvMatrix, yuvj: bool },
}

/// YCbCr -> RGB matrices (ffprobe's `color_space`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum YuvMatrix {
    /// `bt470bg`, `smpte170m`, and unspecified (what ffmpeg assumes then).
    Bt601,
    Bt709,
    /// `bt2020nc`.
    Bt2020,
}

impl DecodedLayout {
    /// The layout for a stream's ffprobe fields: 4:2:0 where the conversion here is ffmpeg's,
    /// RGB24 from ffmpeg otherwise.
    pub fn for_stream(pix_fmt: &str, color_range: &str, color_space: &str, width: u32, height: u32) -> Self {
        let matrix = match color_space {
            "bt709" => Some(YuvMatrix::Bt709),
            "bt470bg" | "smpte170m" | "unknown" | "" => Some(YuvMatrix::Bt601),
            "bt2020nc" => Some(YuvMatrix::Bt2020),
            _ => None, // FCC, SMPTE 240M, YCgCo, constant-luminance BT.2020: ffmpeg converts
        };
        match (pix_fmt, matrix) {
            ("yuv420p" | "yuvj420p", Some(matrix)) if width.is_multiple_of(2) && height.is_multiple_of(2) => {
                let yuvj = pix_fmt == "yuvj420p";
                DecodedLayout::Yuv420 { full_range: yuvj || color_range == "pc", matrix, yuvj }
            }
            _ => DecodedLayout::Rgb24,
        }
    }

    /// The `-pix_fmt` ffmpeg is asked for (the file's own for 4:2:0: no conversion there).
    fn ffmpeg_pix_fmt(self) -> &'static str {
        match self {
            DecodedLayout::Rgb24 => "rgb24",
            DecodedLayout::Yuv420 { yuvj: true, .. } => "yuvj420p",
            DecodedLayout::Yuv420 { yuvj: false, .. } => "yuv420p",
        }
    }

    /// Bytes the decoder writes per frame.
    pub fn frame_bytes(self, width: u32, height: u32) -> usize {
        let pixels = width as usize * height as usize;
        match self {
            DecodedLayout::Rgb24 => pixels * 3,
            DecodedLayout::Yuv420 { .. } => pixels + 2 * (pixels / 4),
        }
    }
}

/// Converts one 4:2:0 frame (`planes`: Y, U, V, tightly packed; even width and height) to
/// packed RGB8 in `rgb` (width*3 bytes a row).
pub fn yuv420_to_rgb8(
    planes: &[u8],
    width: u32,
    height: u32,
    full_range: bool,
    matrix: YuvMatrix,
    rgb: &mut [u8],
) -> std::result::Result<(), String> {
    let luma = width as usize * height as usize;
    let chroma = luma / 4;
    if !width.is_multiple_of(2) || !height.is_multiple_of(2) || planes.len() < luma + 2 * chroma || rgb.len() < luma * 3
    {
        return Err(format!(
            "4:2:0 frame {width}x{height}: {} plane bytes, {} RGB bytes (need even sizes, {} and {})",
            planes.len(),
            rgb.len(),
            luma + 2 * chroma,
            luma * 3
        ));
    }
    let (y_plane, rest) = planes.split_at(luma);
    let (u_plane, rest) = rest.split_at(chroma);
    let image = yuvutils_rs::YuvPlanarImage {
        y_plane,
        y_stride: width,
        u_plane,
        u_stride: width / 2,
        v_plane: &rest[..chroma],
        v_stride: width / 2,
        width,
        height,
    };
    let range = if full_range { yuvutils_rs::YuvRange::Full } else { yuvutils_rs::YuvRange::Limited };
    let matrix = match matrix {
        YuvMatrix::Bt601 => yuvutils_rs::YuvStandardMatrix::Bt601,
        YuvMatrix::Bt709 => yuvutils_rs::YuvStandardMatrix::Bt709,
        YuvMatrix::Bt2020 => yuvutils_rs::YuvStandardMatrix::Bt2020,
    };
    yuvutils_rs::yuv420_to_rgb(&image, &mut rgb[..luma * 3], width * 3, range, matrix)
        .map_err(|e| format!("4:2:0 -> RGB conversion: {e}"))
}

fn tool_error(path: &Path, tool: &str, e: std::io::Error) -> CaptureError {
    if e.kind() == std::io::ErrorKind::NotFound {
        CaptureError::Video {
            path: path.to_path_buf(),
            reason: format!("`{tool}` is not installed (apt-get install ffmpeg)"),
        }
    } else {
        CaptureError::VideoIo { path: path.to_path_buf(), what: format!("cannot run `{tool}`"), source: e }
    }
}

/// Asks ffprobe for the first video stream's size, rate, frame count and pixel format.
pub fn probe_video(path: &Path) -> Result<VideoInfo> {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-count_packets", "-show_entries"])
        .arg("stream=width,height,avg_frame_rate,nb_read_packets,pix_fmt,color_range,color_space:format=duration")
        .args(["-of", "default=noprint_wrappers=1"])
        .arg(path)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| tool_error(path, "ffprobe", e))?;
    let text = String::from_utf8_lossy(&out.stdout);
    let err_text = String::from_utf8_lossy(&out.stderr);
    let field =
        |key: &str| text.lines().find_map(|l| l.strip_prefix(&format!("{key}=")).map(str::trim).map(String::from));
    let width: u32 = field("width").and_then(|v| v.parse().ok()).unwrap_or(0);
    let height: u32 = field("height").and_then(|v| v.parse().ok()).unwrap_or(0);
    if !out.status.success() || width == 0 || height == 0 {
        let detail = err_text.lines().next().unwrap_or("no video stream").to_string();
        return Err(CaptureError::Video {
            path: path.to_path_buf(),
            reason: format!("not a readable video: {detail}"),
        });
    }
    let fps = field("avg_frame_rate")
        .and_then(|r| {
            let (n, d) = r.split_once('/')?;
            let (n, d): (f64, f64) = (n.parse().ok()?, d.parse().ok()?);
            (d > 0.0).then(|| n / d)
        })
        .unwrap_or(0.0);
    let frame_count = field("nb_read_packets").and_then(|v| v.parse().ok());
    let duration_s = field("duration").and_then(|v| v.parse::<f64>().ok()).filter(|d| d.is_finite() && *d > 0.0);
    let text_field = |key: &str| field(key).unwrap_or_default();
    let layout = DecodedLayout::for_stream(
        &text_field("pix_fmt"),
        &text_field("color_range"),
        &text_field("color_space"),
        width,
        height,
    );
    Ok(VideoInfo { width, height, fps, frame_count, duration_s, layout })
}

/// ffmpeg's complaint lines kept (the first ones; the rest are read and dropped).
const STDERR_LINES: usize = 3;

/// Nice value of the decoder process. Between frames the pose and hands stages keep both cores
/// of a small machine busy; a decoder at their priority preempts them right after each frame
/// is taken (it decodes the next one then), adding its ms to their latency. Lowered, it decodes
/// in the idle gap before the next frame is due; the pipe and the reader thread hold its frames.
const DECODER_NICE: libc::c_int = 10;

/// The decoder's pipe: one 4:2:0 1280x720 frame and more where the system allows (an
/// unprivileged process may ask for at most /proc/sys/fs/pipe-max-size, 1 MiB by default).
const PIPE_BYTES: [libc::c_int; 2] = [2 << 20, 1 << 20];

/// How long opening a video waits for the decoder's first output.
const DECODER_START_TIMEOUT_MS: i32 = 10_000;

/// Frames the reader thread holds ahead of the one being converted.
const READ_AHEAD_FRAMES: usize = 1;

/// Waits until `pipe` has data (or EOF) or `timeout_ms` passes; whether it has.
fn wait_readable(pipe: &ChildStdout, timeout_ms: i32) -> bool {
    use std::os::fd::AsRawFd;
    let mut fds = libc::pollfd { fd: pipe.as_raw_fd(), events: libc::POLLIN, revents: 0 };
    // SAFETY: poll on one valid descriptor we own, for the duration of the call.
    unsafe { libc::poll(&mut fds, 1, timeout_ms) > 0 }
}

/// Reads exactly `dst.len()` bytes or reports how many came before EOF.
fn read_full(r: &mut impl Read, dst: &mut [u8]) -> std::io::Result<usize> {
    let mut filled = 0;
    while filled < dst.len() {
        match r.read(&mut dst[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}

/// One frame from the reader thread: the buffer and how many of its bytes came (fewer than a
/// frame: the decoder stopped there).
type ReadFrame = std::io::Result<(Vec<u8>, usize)>;

/// A thread draining the decoder's pipe a frame ahead into reused buffers.
struct ReadAhead {
    frames: Receiver<ReadFrame>,
    spare: Sender<Vec<u8>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ReadAhead {
    fn start(mut stdout: ChildStdout, frame_bytes: usize) -> std::io::Result<Self> {
        let (frame_tx, frames): (SyncSender<ReadFrame>, _) = mpsc::sync_channel(READ_AHEAD_FRAMES);
        let (spare, spare_rx) = mpsc::channel::<Vec<u8>>();
        let thread = std::thread::Builder::new().name("video-read".into()).spawn(move || loop {
            // At most READ_AHEAD_FRAMES + 2 buffers exist: queued, being read, being converted.
            let mut buf = spare_rx.try_recv().unwrap_or_default();
            buf.resize(frame_bytes, 0);
            let more = match read_full(&mut stdout, &mut buf) {
                Ok(0) => false, // end of the stream: the channel closes
                Ok(n) => frame_tx.send(Ok((buf, n))).is_ok() && n == frame_bytes,
                Err(e) => {
                    let _ = frame_tx.send(Err(e));
                    false
                }
            };
            if !more {
                return;
            }
        })?;
        Ok(Self { frames, spare, thread: Some(thread) })
    }
}

impl Drop for ReadAhead {
    fn drop(&mut self) {
        // The channel's end goes first, so a thread blocked on sending stops; one blocked on
        // the pipe stops when the decoder is killed or ends.
        let (_, dead) = mpsc::sync_channel(0);
        drop(std::mem::replace(&mut self.frames, dead));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Where a decoder's frames are read from.
enum DecoderOutput {
    /// RGB8, read straight into the frame slot.
    Direct(ChildStdout),
    /// 4:2:0 planes, read ahead into buffers and converted into the frame slot.
    Yuv420 { reader: ReadAhead, full_range: bool, matrix: YuvMatrix },
}

/// One ffmpeg process decoding the file from its start, for every play left (its own
/// `-stream_loop`: a new process for each play of a short looped file would cost ~90 ms of CPU
/// in start-up, ~1.8 ms a frame for the 49-frame sample).
struct Decoder {
    child: Child,
    output: DecoderOutput,
    /// Drains ffmpeg's stderr as it comes (a full pipe would stop it, e.g. one complaint per
    /// play of a looped file with a bad packet) and keeps the first lines.
    stderr: Option<std::thread::JoinHandle<String>>,
    /// The value of `plays_done` at which its last play ends (None: it plays for ever).
    last_play: Option<u32>,
}

impl Decoder {
    /// Kills and reaps the process (no zombie is left), then stops its reader.
    fn stop(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = self.stderr_text();
    }

    /// ffmpeg's complaint after it stopped (a truncated or corrupt file); waits for its end.
    fn stderr_text(&mut self) -> String {
        self.stderr.take().and_then(|t| t.join().ok()).unwrap_or_default()
    }
}

/// Keeps the first [`STDERR_LINES`] lines of `stderr`, reading it to its end.
fn drain_stderr(stderr: std::process::ChildStderr) -> std::io::Result<std::thread::JoinHandle<String>> {
    use std::io::BufRead;
    std::thread::Builder::new().name("video-stderr".into()).spawn(move || {
        let mut kept = Vec::new();
        for line in std::io::BufReader::new(stderr).lines() {
            match line {
                Ok(l) if kept.len() < STDERR_LINES && !l.trim().is_empty() => kept.push(l),
                Ok(_) => {}
                Err(_) => break,
            }
        }
        kept.join("; ")
    })
}

pub struct VideoSource {
    path: PathBuf,
    info: VideoInfo,
    decoder: Option<Decoder>,
    /// Plays asked for (0: for ever), and plays finished.
    plays: u32,
    plays_done: u32,
    frames_read: u64,
    ended: bool,
}

impl VideoSource {
    /// Probes the file and starts its decoder for `plays` plays (0: for ever), returning once
    /// the first frame is on its way (so that the first frame published does not wait for
    /// ffmpeg's start-up).
    pub fn open(path: &Path, plays: u32) -> Result<Self> {
        let info = probe_video(path)?;
        let mut s =
            Self { path: path.to_path_buf(), info, decoder: None, plays, plays_done: 0, frames_read: 0, ended: false };
        s.decoder = Some(s.spawn_decoder(plays, true)?);
        Ok(s)
    }

    pub fn info(&self) -> VideoInfo {
        self.info
    }

    /// The ffmpeg process running now (one serves every play).
    #[cfg(test)]
    fn decoder_pid(&self) -> Option<u32> {
        self.decoder.as_ref().map(|d| d.child.id())
    }

    /// Whether the running decoder still has the next play to give.
    fn decoder_has_next_play(&self) -> bool {
        self.decoder.as_ref().is_some_and(|d| d.last_play.is_none_or(|last| self.plays_done < last))
    }

    /// Starts the next play: the running decoder goes on into it, or a new one starts for the
    /// plays left.
    fn spawn(&mut self) -> Result<()> {
        if !self.decoder_has_next_play() {
            if let Some(d) = self.decoder.take() {
                d.stop();
            }
            let left = if self.plays == 0 { 0 } else { self.plays.saturating_sub(self.plays_done).max(1) };
            self.decoder = Some(self.spawn_decoder(left, false)?);
        }
        self.frames_read = 0;
        self.ended = false;
        Ok(())
    }

    /// Starts ffmpeg for `plays` plays from the next one (0: for ever); with `wait_first`,
    /// returns once its first output is there.
    fn spawn_decoder(&self, plays: u32, wait_first: bool) -> Result<Decoder> {
        use std::os::fd::AsRawFd;
        use std::os::unix::process::CommandExt;
        let layout = self.info.layout;
        let mut command = Command::new("ffmpeg");
        let loops = if plays == 0 { -1 } else { plays as i64 - 1 };
        command
            .args(["-nostdin", "-loglevel", "error", "-stream_loop", &loops.to_string(), "-i"])
            .arg(&self.path)
            .args(["-map", "0:v:0", "-f", "rawvideo", "-pix_fmt", layout.ffmpeg_pix_fmt(), "-"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        // SAFETY: setpriority is async-signal-safe and touches no memory of the parent; a
        // failure leaves the decoder at normal priority, which is only slower.
        unsafe {
            command.pre_exec(|| {
                libc::setpriority(libc::PRIO_PROCESS, 0, DECODER_NICE);
                Ok(())
            });
        }
        let mut child = command.spawn().map_err(|e| tool_error(&self.path, "ffmpeg", e))?;
        let failed = |child: &mut Child, reason: String| {
            let _ = child.kill();
            let _ = child.wait();
            CaptureError::Video { path: self.path.clone(), reason }
        };
        let (Some(stdout), Some(stderr)) = (child.stdout.take(), child.stderr.take()) else {
            return Err(failed(&mut child, "ffmpeg has no stdout or stderr".into()));
        };
        let stderr = match drain_stderr(stderr) {
            Ok(t) => t,
            Err(e) => return Err(failed(&mut child, format!("cannot start the stderr thread: {e}"))),
        };
        for bytes in PIPE_BYTES {
            // SAFETY: fcntl on a pipe descriptor we own; a refusal leaves the size as it was.
            if unsafe { libc::fcntl(stdout.as_raw_fd(), libc::F_SETPIPE_SZ, bytes) } >= 0 {
                break;
            }
        }
        if wait_first {
            wait_readable(&stdout, DECODER_START_TIMEOUT_MS);
        }
        let output = match layout {
            DecodedLayout::Rgb24 => DecoderOutput::Direct(stdout),
            DecodedLayout::Yuv420 { full_range, matrix, .. } => {
                let frame_bytes = layout.frame_bytes(self.info.width, self.info.height);
                match ReadAhead::start(stdout, frame_bytes) {
                    Ok(reader) => DecoderOutput::Yuv420 { reader, full_range, matrix },
                    Err(e) => return Err(failed(&mut child, format!("cannot start the reader thread: {e}"))),
                }
            }
        };
        let last_play = (plays != 0).then(|| self.plays_done + plays);
        Ok(Decoder { child, output, stderr: Some(stderr), last_play })
    }

    /// After a play's last frame: the frames must cover the duration the container declares
    /// (a file cut short still has its full duration in the header, but fewer packets).
    fn check_duration(&self) -> Result<()> {
        if let (Some(d), true) = (self.info.duration_s, self.info.fps > 0.0) {
            let expected = (d * self.info.fps).round() as u64;
            if self.frames_read + 1 < expected {
                return Err(CaptureError::Video {
                    path: self.path.clone(),
                    reason: format!(
                        "truncated or corrupt: {} frames decoded, the container declares {d:.2} s at {:.2} fps (~{expected} frames)",
                        self.frames_read, self.info.fps
                    ),
                });
            }
        }
        Ok(())
    }

    /// After the decoder's last play: it must end cleanly, and the play be complete.
    fn check_complete(&mut self) -> Result<()> {
        let path = self.path.clone();
        let mut status = None;
        let mut detail = String::new();
        if let Some(mut decoder) = self.decoder.take() {
            // What the decoder still writes (more frames than ffprobe counted) is read and
            // dropped, up to 64 MiB, so that it can exit; beyond that it is stopped.
            const LIMIT: usize = 64 << 20;
            let drained = match &mut decoder.output {
                DecoderOutput::Direct(stdout) => {
                    std::io::copy(&mut stdout.take(LIMIT as u64), &mut std::io::sink()).is_ok_and(|n| n < LIMIT as u64)
                }
                DecoderOutput::Yuv420 { reader, .. } => {
                    let mut left = LIMIT;
                    while let Ok(Ok((buf, n))) = reader.frames.recv() {
                        left = left.saturating_sub(n);
                        let _ = reader.spare.send(buf);
                        if left == 0 {
                            break;
                        }
                    }
                    left > 0
                }
            };
            if drained {
                status = decoder.child.wait().ok();
            } else {
                let _ = decoder.child.kill(); // or reading its stderr would wait for ever
            }
            detail = decoder.stderr_text();
            decoder.stop();
        }
        if status.is_some_and(|s| !s.success()) || !detail.is_empty() {
            return Err(CaptureError::Video {
                path,
                reason: format!(
                    "truncated or corrupt: decoding stopped after {} frames (ffmpeg: {detail})",
                    self.frames_read
                ),
            });
        }
        self.check_duration()
    }

    /// The error for a frame the decoder did not finish (`filled` of its bytes came).
    fn short_frame(&mut self, filled: usize) -> CaptureError {
        self.ended = true;
        let detail = self.decoder.as_mut().map(Decoder::stderr_text).unwrap_or_default();
        let reason = if filled == 0 && detail.is_empty() {
            format!("ended after {} frames (ffprobe counted {:?})", self.frames_read, self.info.frame_count)
        } else {
            format!(
                "truncated or corrupt: decoding stopped after {} frames{}",
                self.frames_read,
                if detail.is_empty() { String::new() } else { format!(" (ffmpeg: {detail})") }
            )
        };
        CaptureError::Video { path: self.path.clone(), reason }
    }
}

impl Drop for VideoSource {
    fn drop(&mut self) {
        if let Some(decoder) = self.decoder.take() {
            decoder.stop();
        }
    }
}

impl Source for VideoSource {
    fn max_frame_bytes(&self) -> usize {
        self.info.width as usize * self.info.height as usize * 3
    }
    fn is_finite(&self) -> bool {
        true
    }
    fn frame_count(&self) -> Option<u64> {
        self.info.frame_count
    }
    fn nominal_fps(&self) -> Option<f64> {
        (self.info.fps > 0.0).then_some(self.info.fps)
    }
    fn peek_size(&mut self) -> Result<Option<(u32, u32)>> {
        if self.ended {
            return Ok(None);
        }
        if self.info.frame_count.is_some_and(|n| self.frames_read >= n) {
            self.ended = true;
            self.plays_done += 1;
            // The decoder's last play ends with the process; the others go on into the next.
            if self.decoder_has_next_play() {
                self.check_duration()?;
            } else {
                self.check_complete()?;
            }
            return Ok(None);
        }
        Ok(Some((self.info.width, self.info.height)))
    }
    fn read_into(&mut self, dst: &mut [u8]) -> Result<FrameInfo> {
        let path = self.path.clone();
        let read_error = |source: std::io::Error| CaptureError::VideoIo {
            path: path.clone(),
            what: "reading ffmpeg output".into(),
            source,
        };
        let decoder = self
            .decoder
            .as_mut()
            .ok_or_else(|| CaptureError::Video { path: path.clone(), reason: "decoder not running".into() })?;
        let (width, height) = (self.info.width, self.info.height);
        match &mut decoder.output {
            DecoderOutput::Direct(stdout) => {
                let filled = read_full(stdout, dst).map_err(read_error)?;
                if filled < dst.len() {
                    return Err(self.short_frame(filled));
                }
            }
            DecoderOutput::Yuv420 { reader, full_range, matrix } => {
                let (full_range, matrix) = (*full_range, *matrix);
                let (planes, filled) = match reader.frames.recv() {
                    Ok(frame) => frame.map_err(read_error)?,
                    Err(_) => (Vec::new(), 0), // the reader saw the end
                };
                if filled < self.info.layout.frame_bytes(width, height) {
                    return Err(self.short_frame(filled));
                }
                let converted = yuv420_to_rgb8(&planes, width, height, full_range, matrix, dst);
                let _ = reader.spare.send(planes);
                converted.map_err(|reason| CaptureError::Video { path: path.clone(), reason })?;
            }
        }
        self.frames_read += 1;
        Ok(FrameInfo { has_pixels: true, width, height, landmarks: None })
    }
    fn read_without_pixels(&mut self) -> Result<FrameInfo> {
        Err(CaptureError::Video { path: self.path.clone(), reason: "every video frame has pixels".into() })
    }
    fn rewind(&mut self) -> Result<()> {
        self.spawn()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn make_video(dir: &Path, name: &str, input: &str, frames: u32, codec_args: &[&str]) -> PathBuf {
        let video = dir.join(name);
        let status = Command::new("ffmpeg")
            .args(["-nostdin", "-loglevel", "error", "-f", "lavfi", "-i", input])
            .args(["-frames:v", &frames.to_string()])
            .args(codec_args)
            .arg(&video)
            .status()
            .expect("ffmpeg runs (apt-get install ffmpeg)");
        assert!(status.success());
        video
    }

    /// A looped video plays the same frames every time, all from one ffmpeg process (no
    /// start-up at the loop); asked for more plays than it was opened for, it starts another.
    #[test]
    fn a_looped_video_replays_its_frames_from_one_decoder() {
        let dir = tempfile::tempdir().unwrap();
        for (name, args) in [
            ("three.mkv", ["-c:v", "ffv1", "-pix_fmt", "yuv444p"]),
            ("three-420.mkv", ["-c:v", "ffv1", "-pix_fmt", "yuv420p"]),
        ] {
            let video = make_video(dir.path(), name, "testsrc=size=64x48:rate=10", 3, &args);
            let mut src = VideoSource::open(&video, 3).unwrap();
            let pid = src.decoder_pid();
            let is_420 = matches!(src.info().layout, DecodedLayout::Yuv420 { .. });
            assert_eq!(is_420, name.contains("420"), "{name}: {:?}", src.info().layout);
            assert_eq!(src.frame_count(), Some(3));
            let play = |src: &mut VideoSource| {
                let mut frames = Vec::new();
                while let Some((w, h)) = src.peek_size().unwrap() {
                    let mut px = vec![0u8; w as usize * h as usize * 3];
                    src.read_into(&mut px).unwrap();
                    frames.push(px);
                }
                src.rewind().unwrap();
                frames
            };
            let first = play(&mut src);
            assert_eq!(first.len(), 3);
            assert_ne!(first[0], first[2], "testsrc moves");
            assert_eq!(play(&mut src), first);
            assert_eq!(src.decoder_pid(), pid, "{name}: the second play came from the same decoder");
            assert_eq!(play(&mut src), first);
            // The third play was the decoder's last: it ended with it, and the rewind after it
            // started another for a fourth.
            assert!(src.decoder_pid().is_some_and(|p| Some(p) != pid), "{name}");
            assert_eq!(play(&mut src), first);
        }
    }

    /// The exact conversion of one 4:2:0 frame (nearest chroma, as ffmpeg's default and the
    /// conversion here both take it), in floating point from the matrix's kr/kb.
    fn float_reference(planes: &[u8], w: usize, h: usize, full_range: bool, matrix: YuvMatrix) -> Vec<u8> {
        let (kr, kb) = match matrix {
            YuvMatrix::Bt601 => (0.299, 0.114),
            YuvMatrix::Bt709 => (0.2126, 0.0722),
            YuvMatrix::Bt2020 => (0.2627, 0.0593),
        };
        let kg = 1.0 - kr - kb;
        let (y0, y_scale, c_scale) = if full_range { (0.0, 1.0, 1.0) } else { (16.0, 255.0 / 219.0, 255.0 / 224.0) };
        let (u_plane, v_plane) = planes[w * h..].split_at(w * h / 4);
        let mut out = Vec::with_capacity(w * h * 3);
        for row in 0..h {
            for col in 0..w {
                let c = (row / 2) * (w / 2) + col / 2;
                let y = (planes[row * w + col] as f64 - y0) * y_scale;
                let (u, v) = ((u_plane[c] as f64 - 128.0) * c_scale, (v_plane[c] as f64 - 128.0) * c_scale);
                let r = y + 2.0 * (1.0 - kr) * v;
                let b = y + 2.0 * (1.0 - kb) * u;
                let g = y - (2.0 * (1.0 - kb) * kb * u + 2.0 * (1.0 - kr) * kr * v) / kg;
                out.extend([r, g, b].map(|x| x.round().clamp(0.0, 255.0) as u8));
            }
        }
        out
    }

    /// The file's planes and ffmpeg's own RGB24 frames, for comparison.
    fn ffmpeg_output(video: &Path, pix_fmt: &str) -> Vec<u8> {
        let out = Command::new("ffmpeg")
            .args(["-nostdin", "-loglevel", "error", "-i"])
            .arg(video)
            .args(["-f", "rawvideo", "-pix_fmt", pix_fmt, "-"])
            .output()
            .unwrap();
        assert!(out.status.success());
        out.stdout
    }

    /// (max, mean) absolute difference in levels.
    fn difference(a: &[u8], b: &[u8]) -> (u8, f64) {
        let max = a.iter().zip(b).map(|(x, y)| x.abs_diff(*y)).max().unwrap_or(0);
        let sum: u64 = a.iter().zip(b).map(|(x, y)| x.abs_diff(*y) as u64).sum();
        (max, sum as f64 / a.len() as f64)
    }

    /// The 4:2:0 frames converted here are the exact conversion to within rounding, for the
    /// matrices and ranges a file can declare, and as close to ffmpeg's own RGB24 as ffmpeg's
    /// fixed-point conversion is to the exact one. The wrong matrix or range would be several times
    /// farther off (checked: 1-15 levels on average, against 0.15-0.55).
    #[test]
    fn yuv420_frames_are_converted_as_ffmpeg_converts_them() {
        let dir = tempfile::tempdir().unwrap();
        let cases: [(&str, &[&str], DecodedLayout); 5] = [
            (
                "601-tv.mkv",
                &["-pix_fmt", "yuv420p"],
                DecodedLayout::Yuv420 { full_range: false, matrix: YuvMatrix::Bt601, yuvj: false },
            ),
            (
                "709-tv.mkv",
                &["-pix_fmt", "yuv420p", "-colorspace", "bt709", "-color_range", "tv"],
                DecodedLayout::Yuv420 { full_range: false, matrix: YuvMatrix::Bt709, yuvj: false },
            ),
            (
                "601-pc.mkv",
                &["-pix_fmt", "yuv420p", "-color_range", "pc"],
                DecodedLayout::Yuv420 { full_range: true, matrix: YuvMatrix::Bt601, yuvj: false },
            ),
            // A camera's MJPEG: full-range planes of their own pixel format.
            (
                "mjpeg.avi",
                &["-c:v", "mjpeg", "-pix_fmt", "yuvj420p"],
                DecodedLayout::Yuv420 { full_range: true, matrix: YuvMatrix::Bt601, yuvj: true },
            ),
            (
                "2020-tv.mkv",
                &["-pix_fmt", "yuv420p", "-colorspace", "bt2020nc", "-color_range", "tv"],
                DecodedLayout::Yuv420 { full_range: false, matrix: YuvMatrix::Bt2020, yuvj: false },
            ),
        ];
        let (w, h) = (320usize, 240usize);
        let frame_bytes = w * h * 3;
        for (name, args, layout) in cases {
            let mut codec = vec!["-c:v", "ffv1"];
            codec.extend_from_slice(args);
            let video = make_video(dir.path(), name, "testsrc2=size=320x240:rate=10", 2, &codec);
            let mut src = VideoSource::open(&video, 1).unwrap();
            assert_eq!(src.info().layout, layout, "{name}");
            let DecodedLayout::Yuv420 { full_range, matrix, .. } = layout else { unreachable!() };
            let planes = ffmpeg_output(&video, layout.ffmpeg_pix_fmt());
            let ffmpeg_rgb = ffmpeg_output(&video, "rgb24");
            assert_eq!(ffmpeg_rgb.len(), 2 * frame_bytes, "{name}");
            for (i, (frame_planes, ffmpeg_frame)) in
                planes.chunks(layout.frame_bytes(w as u32, h as u32)).zip(ffmpeg_rgb.chunks(frame_bytes)).enumerate()
            {
                assert!(src.peek_size().unwrap().is_some());
                let mut got = vec![0u8; frame_bytes];
                src.read_into(&mut got).unwrap();
                let exact = float_reference(frame_planes, w, h, full_range, matrix);
                let (max, mean) = difference(&got, &exact);
                assert!(
                    max <= 2 && mean < 0.6,
                    "{name} frame {i}: max {max}, mean {mean:.3} levels from the exact conversion"
                );
                let other_matrix = if matrix == YuvMatrix::Bt709 { YuvMatrix::Bt601 } else { YuvMatrix::Bt709 };
                for (what, wrong) in [
                    ("range", float_reference(frame_planes, w, h, !full_range, matrix)),
                    ("matrix", float_reference(frame_planes, w, h, full_range, other_matrix)),
                ] {
                    let (wrong_max, wrong_mean) = difference(&got, &wrong);
                    assert!(
                        wrong_mean > 4.0 * mean.max(0.1),
                        "{name}: the wrong {what} is only {wrong_max} / {wrong_mean:.3} levels off (the right one {mean:.3})"
                    );
                }
                let (ffmpeg_max, ffmpeg_mean) = difference(ffmpeg_frame, &exact);
                let (max, mean) = difference(&got, ffmpeg_frame);
                assert!(
                    max <= ffmpeg_max + 2 && mean <= ffmpeg_mean + 0.5,
                    "{name} frame {i}: max {max}, mean {mean:.3} levels from ffmpeg's RGB, which is {ffmpeg_max} / {ffmpeg_mean:.3} from the exact one"
                );
            }
            assert!(src.peek_size().unwrap().is_none(), "{name}: two frames");
        }
    }

    /// A 4:2:0 file cut in half (read ahead on the reader thread) ends in the same clear error
    /// as an RGB one, after the frames that decoded.
    #[test]
    fn a_truncated_yuv420_video_is_a_clear_error_after_its_good_frames() {
        let dir = tempfile::tempdir().unwrap();
        let video = make_video(
            dir.path(),
            "whole.mkv",
            "testsrc2=size=320x240:rate=10",
            20,
            &["-c:v", "ffv1", "-pix_fmt", "yuv420p"],
        );
        let bytes = std::fs::read(&video).unwrap();
        let cut = dir.path().join("cut.mkv");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let mut src = match VideoSource::open(&cut, 2) {
            Ok(s) => s,
            Err(e) => return assert!(e.to_string().contains("not a readable video"), "{e}"),
        };
        assert!(matches!(src.info().layout, DecodedLayout::Yuv420 { .. }));
        let mut frames = 0;
        let error = loop {
            match src.peek_size() {
                Ok(Some((w, h))) => {
                    let mut px = vec![0u8; w as usize * h as usize * 3];
                    match src.read_into(&mut px) {
                        Ok(_) => frames += 1,
                        Err(e) => break e.to_string(),
                    }
                }
                Ok(None) => panic!("a cut file played to its end ({frames} frames)"),
                Err(e) => break e.to_string(),
            }
        };
        assert!(error.contains("cut.mkv") && error.contains("truncated or corrupt"), "{error}");
        assert!((1..20).contains(&frames), "{frames} frames before the error: {error}");
    }

    #[test]
    fn layouts_follow_the_stream() {
        use DecodedLayout::*;
        let l = |f, r, c, w, h| DecodedLayout::for_stream(f, r, c, w, h);
        assert_eq!(
            l("yuv420p", "tv", "bt470bg", 1280, 720),
            Yuv420 { full_range: false, matrix: YuvMatrix::Bt601, yuvj: false }
        );
        assert_eq!(
            l("yuv420p", "unknown", "unknown", 1280, 720),
            Yuv420 { full_range: false, matrix: YuvMatrix::Bt601, yuvj: false }
        );
        assert_eq!(
            l("yuv420p", "pc", "bt709", 1280, 720),
            Yuv420 { full_range: true, matrix: YuvMatrix::Bt709, yuvj: false }
        );
        assert_eq!(l("yuvj420p", "", "", 640, 480), Yuv420 { full_range: true, matrix: YuvMatrix::Bt601, yuvj: true });
        assert_eq!(l("yuv420p", "tv", "bt709", 1279, 720), Rgb24, "odd width");
        assert_eq!(l("yuv420p", "tv", "smpte240m", 1280, 720), Rgb24, "a matrix left to ffmpeg");
        assert_eq!(l("yuv444p", "tv", "bt709", 1280, 720), Rgb24);
        assert_eq!(l("yuv420p10le", "tv", "bt709", 1280, 720), Rgb24);
        assert_eq!(
            Yuv420 { full_range: false, matrix: YuvMatrix::Bt601, yuvj: false }.frame_bytes(1280, 720),
            1280 * 720 * 3 / 2
        );
    }

    #[test]
    fn a_bad_plane_buffer_is_an_error_not_a_panic() {
        let mut rgb = vec![0u8; 4 * 4 * 3];
        assert!(yuv420_to_rgb8(&[0u8; 10], 4, 4, false, YuvMatrix::Bt601, &mut rgb).is_err());
        assert!(yuv420_to_rgb8(&[0u8; 24], 4, 4, false, YuvMatrix::Bt601, &mut rgb[..10]).is_err());
        assert!(yuv420_to_rgb8(&[0u8; 24], 3, 4, false, YuvMatrix::Bt601, &mut rgb).is_err());
        assert!(yuv420_to_rgb8(&[128u8; 24], 4, 4, false, YuvMatrix::Bt601, &mut rgb).is_ok());
    }
}
