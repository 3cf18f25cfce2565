//! JPEG decoding for every stage that reads JPEG files (capture, the perception commands), with
//! libjpeg-turbo (as the `mozjpeg` crate): the same decoder (islow IDCT, fancy upsampling) as
//! OpenCV's `cv2.imread`, so frames carry exactly the pixels MediaPipe's reference runs saw.
//!
//! libjpeg-turbo reports a truncated file or corrupt entropy-coded data as a *warning* and
//! fills the missing blocks with grey; here every warning that means pixels were lost or
//! guessed is an error ([`JpegError::Corrupt`]), which the input policy
//! ([`crate::inputs`]) then skips or stops on. Warnings about metadata (an unknown JFIF
//! revision, an unknown Adobe transform, a bad ICC marker, extraneous bytes between markers)
//! leave the pixels intact and stay silent.

use std::mem;
use std::os::raw::c_int;

use mozjpeg_sys::{jpeg_common_struct, jpeg_error_mgr};

#[derive(Debug, thiserror::Error)]
pub enum JpegError {
    /// libjpeg-turbo's own message (e.g. "Premature end of JPEG file").
    #[error("{0}")]
    Corrupt(String),
    /// The caller's buffer is not width x height x 3 bytes.
    #[error("is {width}x{height} ({needed} bytes RGB), the buffer has {len} bytes")]
    Size { width: u32, height: u32, needed: usize, len: usize },
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

/// Whether `bytes` start like a JPEG (SOI and the first marker).
pub fn is_jpeg(bytes: &[u8]) -> bool {
    bytes.starts_with(&[0xFF, 0xD8, 0xFF])
}

/// Whether `bytes` start like one of the two image formats the stages read (JPEG, PNG): a file
/// that does not is reported as "not a JPEG or PNG image" rather than in a decoder's words.
pub fn is_jpeg_or_png(bytes: &[u8]) -> bool {
    is_jpeg(bytes) || bytes.starts_with(b"\x89PNG\r\n\x1a\n")
}

/// What is said of a file that is neither.
pub const NOT_AN_IMAGE: &str = "not a JPEG or PNG image (its first bytes are neither's)";

/// Warnings whose pixels are intact (by libjpeg-turbo's message text: its message codes are
/// numbered differently with and without arithmetic coding).
fn is_harmless_warning(message: &str) -> bool {
    ["extraneous bytes before marker", "unknown JFIF revision", "Unknown Adobe color transform", "bad ICC marker"]
        .iter()
        .any(|m| message.contains(m))
}

fn message(cinfo: &mut jpeg_common_struct) -> String {
    // SAFETY: `err` is the error manager libjpeg is reporting through; format_message writes at
    // most JMSG_LENGTH_MAX (80) bytes, NUL-terminated, into the buffer.
    unsafe {
        let Some(err) = cinfo.err.as_ref() else { return "corrupt JPEG data".into() };
        let Some(format) = err.format_message else { return format!("libjpeg message {}", err.msg_code) };
        let buffer = [0u8; 80];
        format(cinfo, &buffer);
        let end = buffer.iter().position(|&c| c == 0).unwrap_or(buffer.len());
        String::from_utf8_lossy(&buffer[..end]).into_owned()
    }
}

/// libjpeg's fatal errors: unwind out of its C frames with the message (caught in [`decode`]).
extern "C-unwind" fn error_exit(cinfo: &mut jpeg_common_struct) {
    std::panic::resume_unwind(Box::new(message(cinfo)));
}

/// Warnings (level -1) that mean lost pixels unwind like errors; trace messages are ignored.
extern "C-unwind" fn emit_message(cinfo: &mut jpeg_common_struct, level: c_int) {
    if level < 0 {
        let text = message(cinfo);
        if !is_harmless_warning(&text) {
            std::panic::resume_unwind(Box::new(text));
        }
    }
}

fn strict_error_mgr() -> jpeg_error_mgr {
    // SAFETY: jpeg_std_error fills every field of a zeroed manager with libjpeg's defaults.
    let mut err: jpeg_error_mgr = unsafe { mem::zeroed() };
    unsafe { mozjpeg_sys::jpeg_std_error(&mut err) };
    err.error_exit = Some(error_exit);
    err.emit_message = Some(emit_message);
    err
}

/// Runs `f` on a strict decompressor of `bytes`, turning libjpeg's unwinding reports into errors.
fn decode<T>(bytes: &[u8], f: impl FnOnce(mozjpeg::Decompress<&[u8]>) -> Result<T, JpegError>) -> Result<T, JpegError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let d = mozjpeg::Decompress::builder().with_err(strict_error_mgr()).from_mem(bytes)?;
        f(d)
    }))
    .unwrap_or_else(|payload| {
        Err(JpegError::Corrupt(match payload.downcast::<String>() {
            Ok(m) => *m,
            Err(_) => "corrupt JPEG data".into(),
        }))
    })
}

/// Decodes a JPEG to RGB8 into `dst`, which must hold exactly width x height x 3 bytes of the
/// image; returns (width, height).
pub fn decode_rgb_into(bytes: &[u8], dst: &mut [u8]) -> Result<(u32, u32), JpegError> {
    decode(bytes, |d| {
        let mut started = d.rgb()?;
        let (width, height) = (started.width() as u32, started.height() as u32);
        let needed = width as usize * height as usize * 3;
        if dst.len() != needed {
            return Err(JpegError::Size { width, height, needed, len: dst.len() });
        }
        started.read_scanlines_into::<u8>(dst)?;
        started.finish()?;
        Ok((width, height))
    })
}

/// Decodes a JPEG to RGB8: (pixels, width, height).
pub fn decode_rgb(bytes: &[u8]) -> Result<(Vec<u8>, u32, u32), JpegError> {
    decode(bytes, |d| {
        let mut started = d.rgb()?;
        let (width, height) = (started.width() as u32, started.height() as u32);
        let data = started.read_scanlines::<u8>()?;
        started.finish()?;
        let needed = width as usize * height as usize * 3;
        if data.len() != needed {
            return Err(JpegError::Size { width, height, needed, len: data.len() });
        }
        Ok((data, width, height))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<u8> {
        std::fs::read(crate::config::repo_root().join("samples/gesture/frame_000.jpg")).unwrap()
    }

    #[test]
    fn a_whole_jpeg_decodes_and_a_truncated_one_is_an_error_naming_the_premature_end() {
        let bytes = sample();
        let (data, w, h) = decode_rgb(&bytes).unwrap();
        assert_eq!(data.len(), w as usize * h as usize * 3);
        let mut slot = vec![0u8; data.len()];
        assert_eq!(decode_rgb_into(&bytes, &mut slot).unwrap(), (w, h));
        assert_eq!(slot, data);

        // libjpeg-turbo alone decodes this as a full frame, its lower part grey.
        let cut = &bytes[..bytes.len() * 2 / 3];
        let e = decode_rgb(cut).unwrap_err().to_string();
        assert!(e.contains("Premature end of JPEG file"), "{e}");
        let e = decode_rgb_into(cut, &mut slot).unwrap_err().to_string();
        assert!(e.contains("Premature end"), "{e}");
    }

    #[test]
    fn random_bytes_after_a_jpeg_marker_are_an_error_and_a_wrong_buffer_is_named() {
        let mut bytes = vec![0xFF, 0xD8, 0xFF];
        bytes.extend((0..2000u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8));
        assert!(is_jpeg(&bytes));
        assert!(matches!(decode_rgb(&bytes), Err(JpegError::Corrupt(_))));
        let mut small = vec![0u8; 12];
        let e = decode_rgb_into(&sample(), &mut small).unwrap_err();
        assert!(matches!(e, JpegError::Size { len: 12, .. }), "{e}");
    }
}
