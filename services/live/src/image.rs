//! The live camera image: a frame scaled down by a whole factor (pixel averages) to fit the
//! configured size, JPEG-encoded with the recorder's encoder, at most so many times a second.

use foxglove::messages::CompressedImage;
use mimic_common::{FrameHeader, PixelFormat};
use mimic_recorder::views;

use crate::config::ImageConfig;

/// Why a frame gives no live image.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    #[error("frame {frame_id}: payload shorter than its header")]
    ShortPayload { frame_id: u64 },
    #[error("frame {frame_id}: {width}x{height} pixel format {pixel_format} cannot be scaled")]
    Unscalable { frame_id: u64, width: u32, height: u32, pixel_format: u32 },
    #[error("frame {frame_id}: JPEG encoding: {source}")]
    Encode { frame_id: u64, source: std::io::Error },
}

/// The whole factor that brings `width x height` within `max_width x max_height` (1 = as it is).
pub fn scale_factor(width: u32, height: u32, max_width: u32, max_height: u32) -> u32 {
    width.div_ceil(max_width.max(1)).max(height.div_ceil(max_height.max(1))).max(1)
}

/// RGB8 pixels of `pixels` (any [`PixelFormat`], rows of `header.stride` bytes) averaged over
/// `factor x factor` blocks into `out` (tightly packed); returns the scaled width and height.
/// Edge pixels that do not fill a whole block are left out.
pub fn downscale_rgb(header: &FrameHeader, pixels: &[u8], factor: u32, out: &mut Vec<u8>) -> Option<(u32, u32)> {
    let format = header.pixel_format()?;
    let f = factor.max(1) as usize;
    let (w, h) = (header.width as usize / f, header.height as usize / f);
    let bpp = format.bytes_per_pixel() as usize;
    let stride = header.stride as usize;
    if w == 0 || h == 0 || stride < header.width as usize * bpp || pixels.len() < stride * header.height as usize {
        return None;
    }
    // RGB channel order of the source's bytes (gray: the one byte three times).
    let order: [usize; 3] = match format {
        PixelFormat::Rgb8 => [0, 1, 2],
        PixelFormat::Bgr8 => [2, 1, 0],
        PixelFormat::Gray8 => [0, 0, 0],
    };
    out.clear();
    out.resize(w * h * 3, 0);
    let mut sums = vec![0u32; w * bpp];
    let area = (f * f) as u32;
    for oy in 0..h {
        sums.fill(0);
        for dy in 0..f {
            let row = &pixels[(oy * f + dy) * stride..][..w * f * bpp];
            for (ox, block) in row.chunks_exact(f * bpp).enumerate() {
                let sum = &mut sums[ox * bpp..][..bpp];
                for px in block.chunks_exact(bpp) {
                    sum.iter_mut().zip(px).for_each(|(s, &v)| *s += v as u32);
                }
            }
        }
        let dst = &mut out[oy * w * 3..][..w * 3];
        for ox in 0..w {
            for c in 0..3 {
                dst[ox * 3 + c] = ((sums[ox * bpp + order[c]] + area / 2) / area) as u8;
            }
        }
    }
    Some((w as u32, h as u32))
}

/// The live image of a frame: its source JPEG as it is when that already fits, else its pixels
/// scaled to fit and encoded at the configured quality. `scratch` holds the scaled pixels.
pub fn live_image(
    header: &FrameHeader,
    payload: &[u8],
    cfg: &ImageConfig,
    scratch: &mut Vec<u8>,
) -> Result<CompressedImage, ImageError> {
    let fits = header.width <= cfg.max_width && header.height <= cfg.max_height;
    if let Some(jpeg) = header.source_jpeg(payload).filter(|_| fits) {
        return Ok(views::jpeg_image(header, jpeg.to_vec()));
    }
    let scaled = scaled_frame(header, payload, cfg, scratch)?;
    encode_scaled(&scaled, scratch, cfg.jpeg_quality)
}

/// JPEG-encodes the pixels [`scaled_frame`] left in `scratch` (`scaled` describes them).
pub fn encode_scaled(scaled: &FrameHeader, scratch: &[u8], quality: u8) -> Result<CompressedImage, ImageError> {
    views::compressed_image(scaled, scratch, quality)
        .map_err(|source| ImageError::Encode { frame_id: scaled.frame_id, source })
}

/// Scales a frame's pixels into `scratch` (RGB8); the header of what is there. Separate from the
/// encoding so that the caller can return the frame's shared-memory slot before encoding.
pub fn scaled_frame(
    header: &FrameHeader,
    payload: &[u8],
    cfg: &ImageConfig,
    scratch: &mut Vec<u8>,
) -> Result<FrameHeader, ImageError> {
    let pixels = header.pixels(payload).ok_or(ImageError::ShortPayload { frame_id: header.frame_id })?;
    let factor = scale_factor(header.width, header.height, cfg.max_width, cfg.max_height);
    let (w, h) = downscale_rgb(header, pixels, factor, scratch).ok_or(ImageError::Unscalable {
        frame_id: header.frame_id,
        width: header.width,
        height: header.height,
        pixel_format: header.pixel_format,
    })?;
    Ok(FrameHeader {
        width: w,
        height: h,
        stride: w * 3,
        pixel_format: PixelFormat::Rgb8 as u32,
        source_jpeg_len: 0,
        ..*header
    })
}

/// Lets through at most one event per period on average, on the events' own clock (capture or
/// publish stamps): an event up to a quarter period early counts as on time, so a 30 fps stream
/// limited to 15 fps keeps every second frame despite jitter.
#[derive(Debug, Clone)]
pub struct RateLimiter {
    period_ns: u64,
    next_due_ns: Option<u64>,
}

impl RateLimiter {
    /// At most `rate_hz` a second; 0 = everything.
    pub fn new(rate_hz: f64) -> Self {
        let period_ns = if rate_hz > 0.0 { (1e9 / rate_hz) as u64 } else { 0 };
        Self { period_ns, next_due_ns: None }
    }

    pub fn admit(&mut self, t_ns: u64) -> bool {
        if self.period_ns == 0 {
            return true;
        }
        let p = self.period_ns;
        match self.next_due_ns {
            Some(due) if t_ns + p / 4 < due => false,
            Some(due) if t_ns <= due + p => {
                self.next_due_ns = Some(due + p);
                true
            }
            // The first event, or one after a pause: the schedule starts again from it.
            _ => {
                self.next_due_ns = Some(t_ns + p);
                true
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(w: u32, h: u32, format: PixelFormat, stride_pad: u32) -> (FrameHeader, Vec<u8>) {
        let bpp = format.bytes_per_pixel();
        let stride = w * bpp + stride_pad;
        let header =
            FrameHeader { frame_id: 1, width: w, height: h, stride, pixel_format: format as u32, ..Default::default() };
        let mut px = vec![0u8; (stride * h) as usize];
        for y in 0..h as usize {
            for x in 0..w as usize {
                for c in 0..bpp as usize {
                    // A value per pixel and channel: x + 2y + 50c.
                    px[y * stride as usize + x * bpp as usize + c] = (x + 2 * y + 50 * c) as u8;
                }
            }
        }
        (header, px)
    }

    #[test]
    fn the_factor_fits_both_sides() {
        assert_eq!(scale_factor(1280, 720, 640, 360), 2);
        assert_eq!(scale_factor(1920, 1080, 640, 360), 3);
        assert_eq!(scale_factor(1280, 720, 640, 480), 2);
        assert_eq!(scale_factor(640, 480, 640, 360), 2, "the height decides");
        assert_eq!(scale_factor(320, 240, 640, 360), 1);
    }

    #[test]
    fn blocks_average_and_channels_come_out_rgb() {
        let (header, px) = frame(4, 4, PixelFormat::Rgb8, 5);
        let mut out = Vec::new();
        assert_eq!(downscale_rgb(&header, &px, 2, &mut out), Some((2, 2)));
        // Block (0,0): x in 0..2, y in 0..2 -> mean of x + 2y = 0.5 + 1 = 1.5 -> 2 (rounded).
        assert_eq!(&out[..3], &[2, 52, 102]);
        // Block (1,1): x in 2..4, y in 2..4 -> 2.5 + 5 = 7.5 -> 8.
        assert_eq!(&out[9..], &[8, 58, 108]);
        let (header, px) = frame(4, 2, PixelFormat::Bgr8, 0);
        downscale_rgb(&header, &px, 1, &mut out).unwrap();
        assert_eq!(&out[..3], &[100, 50, 0], "BGR bytes come out as RGB");
        let (header, px) = frame(3, 3, PixelFormat::Gray8, 1);
        assert_eq!(downscale_rgb(&header, &px, 2, &mut out), Some((1, 1)), "a partial edge block is left out");
        assert_eq!(out, [2, 2, 2]);
        assert!(downscale_rgb(&header, &px[..4], 1, &mut out).is_none(), "short payload");
    }

    #[test]
    fn a_large_frame_becomes_a_small_jpeg_and_a_fitting_source_jpeg_passes_as_it_is() {
        let cfg = ImageConfig { max_width: 64, max_height: 36, max_rate_fps: 15.0, jpeg_quality: 70 };
        let (header, px) = frame(128, 72, PixelFormat::Rgb8, 0);
        let mut scratch = Vec::new();
        let img = live_image(&header, &px, &cfg, &mut scratch).unwrap();
        assert_eq!(img.format, "jpeg");
        let d = mozjpeg::Decompress::new_mem(&img.data).unwrap();
        assert_eq!((d.width(), d.height()), (64, 36));

        let (mut small, mut payload) = frame(32, 18, PixelFormat::Rgb8, 0);
        let jpeg = b"\xff\xd8 not really a jpeg \xff\xd9".to_vec();
        small.source_jpeg_len = jpeg.len() as u32;
        payload.extend_from_slice(&jpeg);
        assert_eq!(live_image(&small, &payload, &cfg, &mut scratch).unwrap().data.as_ref(), &jpeg[..]);
    }

    #[test]
    fn the_limiter_halves_a_jittery_30_fps_stream_to_15() {
        let mut limiter = RateLimiter::new(15.0);
        let period = 33_333_333u64;
        // 300 frames with +-3 ms jitter.
        let admitted = (0..300u64)
            .filter(|&i| {
                let jitter = [0i64, 3_000_000, -3_000_000, 1_000_000][i as usize % 4];
                limiter.admit((1_000_000_000 + i as i64 * period as i64 + jitter) as u64)
            })
            .count();
        assert_eq!(admitted, 150);
        // After a pause the next event passes and the schedule restarts from it.
        assert!(limiter.admit(100_000_000_000));
        assert!(!limiter.admit(100_000_000_000 + period));
        assert!(RateLimiter::new(0.0).admit(5));
    }
}
