//! Camera input through nokhwa (cargo feature `camera`): the device's frames decoded to RGB8
//! straight into the frame slot; an MJPEG frame's own JPEG also goes out with it, for the
//! recorder to store as it is.

use nokhwa::pixel_format::RgbFormat;
use nokhwa::utils::{CameraFormat, CameraIndex, FrameFormat, RequestedFormat, RequestedFormatType, Resolution};
use nokhwa::{Buffer, Camera};

use crate::{CameraSettings, CaptureError, FrameInfo, Result, Source};

pub struct CameraSource {
    camera: Camera,
    width: u32,
    height: u32,
    /// The frame taken for `next_source_jpeg`, decoded by the next `read_into`.
    held: Option<Buffer>,
}

/// The cameras nokhwa finds on this machine, each with the formats it offers (`mimic doctor`).
pub fn list_cameras() -> Result<Vec<crate::CameraListing>> {
    let devices = nokhwa::query(nokhwa::utils::ApiBackend::Auto)
        .map_err(|e| CaptureError::Camera(format!("listing cameras: {e}")))?;
    let mut out = Vec::with_capacity(devices.len());
    for info in devices {
        // Opening without asking for a format reads the device's capabilities; no frame is taken.
        let any = RequestedFormat::new::<RgbFormat>(RequestedFormatType::None);
        let formats = match Camera::new(info.index().clone(), any).and_then(|mut c| c.compatible_camera_formats()) {
            Ok(mut formats) => {
                formats.sort_by_key(|f| {
                    (f.format().to_string(), std::cmp::Reverse(f.width() * f.height()), f.frame_rate())
                });
                Ok(formats
                    .iter()
                    .map(|f| format!("{} {}x{}@{}", f.format(), f.width(), f.height(), f.frame_rate()))
                    .collect())
            }
            Err(e) => Err(e.to_string()),
        };
        out.push(crate::CameraListing {
            index: info.index().to_string(),
            name: info.human_name(),
            description: info.description().to_string(),
            formats,
        });
    }
    Ok(out)
}

/// The cameras on this machine, as `camera:N (name)`, without opening them (the launcher's
/// check before anything starts).
pub fn names() -> Result<Vec<String>> {
    let devices = nokhwa::query(nokhwa::utils::ApiBackend::Auto)
        .map_err(|e| CaptureError::Camera(format!("listing cameras: {e}")))?;
    Ok(devices.iter().map(|d| format!("{} ({})", index_name(d.index()), d.human_name())).collect())
}

fn index_name(index: &CameraIndex) -> String {
    match index {
        CameraIndex::Index(n) => format!("camera:{n}"),
        CameraIndex::String(s) => s.clone(),
    }
}

impl CameraSource {
    pub fn open(index: u32, settings: &CameraSettings) -> Result<Self> {
        let devices = names()?;
        if devices.is_empty() {
            return Err(CaptureError::Camera(format!(
                "camera:{index}: no camera found on this machine (none under /dev/video*; plug one in, or pass a \
                 video file or an image folder as --source)"
            )));
        }
        let wanted =
            CameraFormat::new(Resolution::new(settings.width, settings.height), FrameFormat::MJPEG, settings.fps);
        let format = RequestedFormat::new::<RgbFormat>(RequestedFormatType::Closest(wanted));
        let mut camera = Camera::new(CameraIndex::Index(index), format).map_err(|e| {
            CaptureError::Camera(format!(
                "camera:{index} cannot be opened ({e}); the cameras on this machine: {}",
                devices.join(", ")
            ))
        })?;
        camera
            .open_stream()
            .map_err(|e| CaptureError::Camera(format!("camera:{index}: cannot start streaming: {e}")))?;
        let res = camera.resolution();
        Ok(Self { camera, width: res.width(), height: res.height(), held: None })
    }

    fn device_frame(&mut self) -> Result<Buffer> {
        let frame = self.camera.frame().map_err(|e| CaptureError::Camera(format!("reading a frame: {e}")))?;
        let res = frame.resolution();
        if (res.width(), res.height()) != (self.width, self.height) {
            return Err(CaptureError::Camera(format!(
                "the camera changed resolution to {}x{} (started at {}x{})",
                res.width(),
                res.height(),
                self.width,
                self.height
            )));
        }
        Ok(frame)
    }

    /// The next frame, held until `read_into` takes it.
    fn next_frame(&mut self) -> Result<Buffer> {
        match self.held.take() {
            Some(frame) => Ok(frame),
            None => self.device_frame(),
        }
    }
}

impl Source for CameraSource {
    fn max_frame_bytes(&self) -> usize {
        self.width as usize * self.height as usize * 3
    }
    fn is_finite(&self) -> bool {
        false
    }
    fn frame_count(&self) -> Option<u64> {
        None
    }
    fn peek_size(&mut self) -> Result<Option<(u32, u32)>> {
        Ok(Some((self.width, self.height)))
    }
    fn next_source_jpeg(&mut self) -> Result<Option<&[u8]>> {
        let frame = self.next_frame()?;
        let frame = self.held.insert(frame);
        Ok((frame.source_frame_format() == FrameFormat::MJPEG).then(|| frame.buffer()))
    }
    /// A camera's JPEG sizes are not known up front: room for a quarter of the pixels' bytes
    /// (a 1280x720 MJPEG frame is typically 0.1-0.3 MB of the 0.69 MB this gives).
    fn max_source_jpeg_bytes(&self) -> usize {
        self.max_frame_bytes() / 4
    }
    fn read_into(&mut self, dst: &mut [u8]) -> Result<FrameInfo> {
        let frame = self.next_frame()?;
        frame
            .decode_image_to_buffer::<RgbFormat>(dst)
            .map_err(|e| CaptureError::Camera(format!("decoding a frame: {e}")))?;
        Ok(FrameInfo { has_pixels: true, width: self.width, height: self.height, landmarks: None })
    }
    fn read_without_pixels(&mut self) -> Result<FrameInfo> {
        Err(CaptureError::Camera("every camera frame has pixels".into()))
    }
    fn rewind(&mut self) -> Result<()> {
        Ok(())
    }
}
