//! Samples as bytes on the wire, and frames as JPEG.

use mimic_common::{
    ArmAngles, FrameHeader, HandLandmarks, MotorGoals, PixelFormat, PoseLandmarks, RobotState, SampleMeta,
};

use crate::header::SampleType;

/// A fixed-layout sample that travels as its bytes: every field an integer, a float or an array
/// of them (flags and enums are stored as integers), so any received bytes of the right size
/// are a valid value.
///
/// # Safety
/// Implement only for `#[repr(C)]` `Copy` types without pointers, `bool`s or Rust enums.
pub unsafe trait WireSample: Copy + 'static {
    const TYPE: SampleType;
}
// SAFETY: these types are defined that way in mimic_common::samples (see its module docs).
unsafe impl WireSample for PoseLandmarks {
    const TYPE: SampleType = SampleType::Pose;
}
unsafe impl WireSample for HandLandmarks {
    const TYPE: SampleType = SampleType::Hands;
}
unsafe impl WireSample for ArmAngles {
    const TYPE: SampleType = SampleType::Angles;
}
unsafe impl WireSample for MotorGoals {
    const TYPE: SampleType = SampleType::Goals;
}
unsafe impl WireSample for RobotState {
    const TYPE: SampleType = SampleType::RobotState;
}

/// A sample of one of the bridged sample topics (every topic but frames). By value: one sample
/// at a time goes through the loops, and the samples are as they are in shared memory.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TopicSample {
    Pose(PoseLandmarks),
    Hands(HandLandmarks),
    Angles(ArmAngles),
    Goals(MotorGoals),
    RobotState(RobotState),
}

impl TopicSample {
    pub fn sample_type(&self) -> SampleType {
        match self {
            TopicSample::Pose(_) => SampleType::Pose,
            TopicSample::Hands(_) => SampleType::Hands,
            TopicSample::Angles(_) => SampleType::Angles,
            TopicSample::Goals(_) => SampleType::Goals,
            TopicSample::RobotState(_) => SampleType::RobotState,
        }
    }

    pub fn meta(&self) -> &SampleMeta {
        match self {
            TopicSample::Pose(s) => &s.meta,
            TopicSample::Hands(s) => &s.meta,
            TopicSample::Angles(s) => &s.meta,
            TopicSample::Goals(s) => &s.meta,
            TopicSample::RobotState(s) => &s.meta,
        }
    }

    pub fn meta_mut(&mut self) -> &mut SampleMeta {
        match self {
            TopicSample::Pose(s) => &mut s.meta,
            TopicSample::Hands(s) => &mut s.meta,
            TopicSample::Angles(s) => &mut s.meta,
            TopicSample::Goals(s) => &mut s.meta,
            TopicSample::RobotState(s) => &mut s.meta,
        }
    }

    /// The sample's bytes, appended to `out`.
    pub fn append_bytes(&self, out: &mut Vec<u8>) {
        match self {
            TopicSample::Pose(s) => append_bytes(s, out),
            TopicSample::Hands(s) => append_bytes(s, out),
            TopicSample::Angles(s) => append_bytes(s, out),
            TopicSample::Goals(s) => append_bytes(s, out),
            TopicSample::RobotState(s) => append_bytes(s, out),
        }
    }

    /// A sample of topic `t` from its bytes; None for frames or when the size does not match.
    pub fn from_bytes(t: SampleType, bytes: &[u8]) -> Option<Self> {
        Some(match t {
            SampleType::Frame => return None,
            SampleType::Pose => TopicSample::Pose(from_bytes(bytes)?),
            SampleType::Hands => TopicSample::Hands(from_bytes(bytes)?),
            SampleType::Angles => TopicSample::Angles(from_bytes(bytes)?),
            SampleType::Goals => TopicSample::Goals(from_bytes(bytes)?),
            SampleType::RobotState => TopicSample::RobotState(from_bytes(bytes)?),
        })
    }
}

/// The bytes of a sample as they are in shared memory, appended to `out`.
pub fn append_bytes<T: WireSample>(value: &T, out: &mut Vec<u8>) {
    // SAFETY: T is plain data (WireSample); we read exactly its size from a valid reference.
    let bytes = unsafe { std::slice::from_raw_parts(value as *const T as *const u8, std::mem::size_of::<T>()) };
    out.extend_from_slice(bytes);
}

/// A sample from its bytes; None when the size does not match.
pub fn from_bytes<T: WireSample>(bytes: &[u8]) -> Option<T> {
    if bytes.len() != std::mem::size_of::<T>() {
        return None;
    }
    // SAFETY: the length matches and every bit pattern is a valid T (WireSample).
    Some(unsafe { std::ptr::read_unaligned(bytes.as_ptr() as *const T) })
}

/// The frame header's bytes (plain data like the samples).
pub fn frame_header_bytes(header: &FrameHeader) -> [u8; std::mem::size_of::<FrameHeader>()] {
    let mut out = [0u8; std::mem::size_of::<FrameHeader>()];
    // SAFETY: FrameHeader is #[repr(C)] plain data of exactly this size.
    unsafe { std::ptr::copy_nonoverlapping(header as *const FrameHeader as *const u8, out.as_mut_ptr(), out.len()) };
    out
}

pub fn frame_header_from_bytes(bytes: &[u8]) -> Option<FrameHeader> {
    if bytes.len() != std::mem::size_of::<FrameHeader>() {
        return None;
    }
    // SAFETY: the length matches; every field is an integer, so any bytes are valid.
    Some(unsafe { std::ptr::read_unaligned(bytes.as_ptr() as *const FrameHeader) })
}

#[derive(Debug, thiserror::Error)]
pub enum JpegError {
    #[error("frame {frame_id}: {reason}")]
    Encode { frame_id: u64, reason: String },
    #[error("received JPEG does not decode: {0}")]
    Decode(String),
    #[error("received frame of {width}x{height} needs {needed} bytes, the frame topic holds {max}")]
    TooLarge { width: u32, height: u32, needed: usize, max: usize },
}

/// JPEG of a frame's pixels (RGB8, BGR8 or Gray8) with libjpeg-turbo at its fastest settings.
pub fn encode_jpeg(header: &FrameHeader, pixels: &[u8], quality: u8) -> Result<Vec<u8>, JpegError> {
    let err = |reason: String| JpegError::Encode { frame_id: header.frame_id, reason };
    let format = header.pixel_format().ok_or_else(|| err(format!("unknown pixel format {}", header.pixel_format)))?;
    let (width, height, stride) = (header.width as usize, header.height as usize, header.stride as usize);
    let row = width * format.bytes_per_pixel() as usize;
    if stride < row || pixels.len() < stride * height.saturating_sub(1) + row {
        return Err(err(format!("{} bytes of pixels are short of {width}x{height}", pixels.len())));
    }
    let packed: std::borrow::Cow<[u8]> = if stride == row {
        std::borrow::Cow::Borrowed(&pixels[..row * height])
    } else {
        std::borrow::Cow::Owned((0..height).flat_map(|r| &pixels[r * stride..][..row]).copied().collect())
    };
    let color = match format {
        PixelFormat::Rgb8 => mozjpeg::ColorSpace::JCS_RGB,
        PixelFormat::Bgr8 => mozjpeg::ColorSpace::JCS_EXT_BGR,
        PixelFormat::Gray8 => mozjpeg::ColorSpace::JCS_GRAYSCALE,
    };
    // libjpeg reports errors by unwinding out of its C code: catch that here.
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| -> std::io::Result<Vec<u8>> {
        let mut c = mozjpeg::Compress::new(color);
        c.set_fastest_defaults();
        c.set_size(width, height);
        c.set_quality(quality as f32);
        let mut started = c.start_compress(Vec::with_capacity(row * height / 8))?;
        started.write_scanlines(&packed)?;
        started.finish()
    }))
    .map_err(|_| err("libjpeg failed".into()))?
    .map_err(|e| err(e.to_string()))
}

/// Decodes a JPEG into RGB8 pixels followed by the JPEG itself (the frame topic's payload with
/// the source JPEG after the pixels, so a recorder here stores the very bytes that crossed).
/// Returns (width, height, payload).
pub fn decode_jpeg_payload(jpeg: &[u8], max_payload: usize) -> Result<(u32, u32, Vec<u8>), JpegError> {
    std::panic::catch_unwind(|| -> Result<(u32, u32, Vec<u8>), JpegError> {
        let d = mozjpeg::Decompress::new_mem(jpeg).map_err(|e| JpegError::Decode(e.to_string()))?;
        let mut started = d.rgb().map_err(|e| JpegError::Decode(e.to_string()))?;
        let (width, height) = (started.width() as u32, started.height() as u32);
        let pixels = width as usize * height as usize * 3;
        let needed = pixels + jpeg.len();
        if needed > max_payload {
            return Err(JpegError::TooLarge { width, height, needed, max: max_payload });
        }
        let mut payload = vec![0u8; needed];
        started.read_scanlines_into::<u8>(&mut payload[..pixels]).map_err(|e| JpegError::Decode(e.to_string()))?;
        started.finish().map_err(|e| JpegError::Decode(e.to_string()))?;
        payload[pixels..].copy_from_slice(jpeg);
        Ok((width, height, payload))
    })
    .unwrap_or_else(|_| Err(JpegError::Decode("corrupt JPEG data".into())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_round_trip_as_bytes() {
        let mut goals = MotorGoals::default();
        goals.meta.frame_id = 9;
        goals.goals[3].goal_deg = f32::from_bits(0x7fc0_0001); // a NaN payload survives
        goals.goals[3].fresh = 1;
        let mut bytes = Vec::new();
        append_bytes(&goals, &mut bytes);
        assert_eq!(bytes.len(), SampleType::Goals.sample_size());
        let back: MotorGoals = from_bytes(&bytes).unwrap();
        assert_eq!(back.meta.frame_id, 9);
        assert_eq!(back.goals[3].goal_deg.to_bits(), 0x7fc0_0001);
        assert!(from_bytes::<MotorGoals>(&bytes[1..]).is_none());
        let any = TopicSample::from_bytes(SampleType::Goals, &bytes).unwrap();
        assert_eq!((any.sample_type(), any.meta().frame_id), (SampleType::Goals, 9));
        let mut again = Vec::new();
        any.append_bytes(&mut again);
        assert_eq!(again, bytes);
        assert!(TopicSample::from_bytes(SampleType::Pose, &bytes).is_none());
        assert!(TopicSample::from_bytes(SampleType::Frame, &bytes).is_none());
        let h = FrameHeader { frame_id: 4, width: 2, height: 1, stride: 6, ..FrameHeader::default() };
        assert_eq!(frame_header_from_bytes(&frame_header_bytes(&h)), Some(h));
    }

    #[test]
    fn frames_go_as_jpeg_and_come_back_as_rgb_with_the_jpeg() {
        let (w, h) = (64u32, 48u32);
        // A padded stride: the encoder packs rows.
        let stride = w * 3 + 4;
        let mut pixels = vec![0u8; (stride * h) as usize];
        for y in 0..h as usize {
            for x in 0..w as usize {
                let p = y * stride as usize + x * 3;
                pixels[p..p + 3].copy_from_slice(&[(x * 4) as u8, (y * 5) as u8, 128]);
            }
        }
        let header = FrameHeader {
            frame_id: 1,
            width: w,
            height: h,
            stride,
            pixel_format: PixelFormat::Rgb8 as u32,
            ..FrameHeader::default()
        };
        let jpeg = encode_jpeg(&header, &pixels, 90).unwrap();
        assert!(jpeg.starts_with(&[0xFF, 0xD8]));
        let (dw, dh, payload) = decode_jpeg_payload(&jpeg, 1 << 20).unwrap();
        assert_eq!((dw, dh), (w, h));
        let n = (w * h * 3) as usize;
        assert_eq!(&payload[n..], &jpeg[..]);
        // Lossy, but close: the gradient's pixels within a few levels.
        let px = |x: usize, y: usize| &payload[(y * w as usize + x) * 3..][..3];
        assert!((px(10, 20)[0] as i32 - 40).abs() < 8 && (px(10, 20)[1] as i32 - 100).abs() < 8, "{:?}", px(10, 20));
        assert!(matches!(decode_jpeg_payload(&jpeg, 100), Err(JpegError::TooLarge { .. })));
        assert!(matches!(decode_jpeg_payload(&jpeg[..20], 1 << 20), Err(JpegError::Decode(_))));
        assert!(encode_jpeg(&header, &pixels[..100], 90).is_err());
    }
}
