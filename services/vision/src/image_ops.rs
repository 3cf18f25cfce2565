//! Image -> model tensor: MediaPipe's `ImageToTensorCalculator` (CPU/OpenCV path) re-implemented.
//!
//! One operation covers both uses: the letterbox resize of the whole image into a detector
//! input ([`letterbox`]) and the rotated crop of a region of interest into a landmark-model input
//! ([`crop_to_tensor`]). Both:
//! - enlarge the ROI around its centre to the tensor's aspect ratio (`keep_aspect_ratio`) and
//!   return the [`Padding`] that was added, so detections/landmarks can be mapped back;
//! - map the ROI's corners to the tensor's corners (no half-pixel offset) and sample the RGB8
//!   image bilinearly the way OpenCV's 8-bit `warpPerspective(INTER_LINEAR)` does: source
//!   position rounded to 1/32 px, integer weights, result rounded to uint8;
//! - convert to float with `u8 * (max - min) / 255 + min` and the requested border mode.
//!
//! The hot loop allocates nothing and touches only the pixels it samples (4 per output pixel),
//! so a 1280x720 frame costs the same as any other size. With AVX2 (checked at run time) it
//! takes eight output pixels at a time, border pixels included ([`avx2`]), with the same
//! integer arithmetic and so the same bits as the one-pixel path.

use std::fmt;

#[cfg(target_arch = "x86_64")]
mod avx2;

/// Sub-pixel resolution of OpenCV's remap tables (`INTER_BITS = 5`).
const INTER_BITS: u32 = 5;
const INTER_TAB_SIZE: i32 = 1 << INTER_BITS;

// Display/Error by hand: this module needs no dependency.
#[derive(Debug, Clone, PartialEq)]
pub enum ImageError {
    BufferTooSmall {
        width: u32,
        height: u32,
        stride: usize,
        needed: usize,
        len: usize,
    },
    StrideTooSmall {
        width: u32,
        stride: usize,
    },
    Empty {
        width: u32,
        height: u32,
    },
    OutputSize {
        width: u32,
        height: u32,
        needed: usize,
        len: usize,
    },
    /// The region of interest is degenerate or not finite.
    BadRoi(NormRect),
}

impl fmt::Display for ImageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BufferTooSmall { width, height, stride, needed, len } => {
                write!(f, "image {width}x{height} with stride {stride} needs {needed} bytes, buffer has {len}")
            }
            Self::StrideTooSmall { width, stride } => {
                write!(f, "image stride {stride} is smaller than a row of {width} RGB pixels")
            }
            Self::Empty { width, height } => write!(f, "image is empty ({width}x{height})"),
            Self::OutputSize { width, height, needed, len } => {
                write!(f, "output tensor buffer has {len} floats, {width}x{height}x3 needs {needed}")
            }
            Self::BadRoi(r) => write!(f, "region of interest is degenerate or not finite: {r:?}"),
        }
    }
}

impl std::error::Error for ImageError {}

/// A borrowed 8-bit 3-channel image: `height` rows of `stride` bytes, each starting with
/// `width` pixels, RGB (or BGR, see [`ImageView::bgr`]; tensors are always RGB).
#[derive(Clone, Copy)]
pub struct ImageView<'a> {
    data: &'a [u8],
    width: u32,
    height: u32,
    stride: usize,
    bgr: bool,
}

impl fmt::Debug for ImageView<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "ImageView({}x{}, stride {}{})",
            self.width,
            self.height,
            self.stride,
            if self.bgr { ", BGR" } else { "" }
        )
    }
}

impl<'a> ImageView<'a> {
    pub fn new(data: &'a [u8], width: u32, height: u32, stride: usize) -> Result<Self, ImageError> {
        if width == 0 || height == 0 {
            return Err(ImageError::Empty { width, height });
        }
        if stride < width as usize * 3 {
            return Err(ImageError::StrideTooSmall { width, stride });
        }
        // The last row only needs its pixels, not the full stride.
        let needed = stride * (height as usize - 1) + width as usize * 3;
        if data.len() < needed {
            return Err(ImageError::BufferTooSmall { width, height, stride, needed, len: data.len() });
        }
        Ok(Self { data, width, height, stride, bgr: false })
    }

    /// The same pixels read as BGR (e.g. a camera frame in `PixelFormat::Bgr8`): the crops swap
    /// the channels into the RGB tensors the models expect, at no extra cost.
    pub fn bgr(self) -> Self {
        Self { bgr: true, ..self }
    }
    pub fn is_bgr(&self) -> bool {
        self.bgr
    }

    /// A tightly packed image (stride = 3 * width).
    pub fn packed(data: &'a [u8], width: u32, height: u32) -> Result<Self, ImageError> {
        Self::new(data, width, height, width as usize * 3)
    }

    pub fn width(&self) -> u32 {
        self.width
    }
    pub fn height(&self) -> u32 {
        self.height
    }
    pub fn stride(&self) -> usize {
        self.stride
    }
    pub fn data(&self) -> &'a [u8] {
        self.data
    }
    /// Pixel (x, y) as RGB; panics when out of range.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let o = y as usize * self.stride + x as usize * 3;
        let p = [self.data[o], self.data[o + 1], self.data[o + 2]];
        if self.bgr {
            [p[2], p[1], p[0]]
        } else {
            p
        }
    }
}

/// MediaPipe's `NormalizedRect`: centre and size as fractions of the image width/height,
/// rotation in radians, positive = clockwise on screen (y down).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct NormRect {
    pub x_center: f32,
    pub y_center: f32,
    pub width: f32,
    pub height: f32,
    pub rotation: f32,
}

impl NormRect {
    /// The whole image, unrotated.
    pub fn full_image() -> Self {
        Self { x_center: 0.5, y_center: 0.5, width: 1.0, height: 1.0, rotation: 0.0 }
    }
}

/// Padding the keep-aspect-ratio step added, as fractions of the tensor's width (left/right)
/// and height (top/bottom): MediaPipe's `LETTERBOX_PADDING` `[left, top, right, bottom]`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Padding {
    pub left: f32,
    pub top: f32,
    pub right: f32,
    pub bottom: f32,
}

impl Padding {
    /// Tensor-normalised x -> ROI-normalised x (`DetectionLetterboxRemoval`/`LandmarkLetterboxRemoval`).
    pub fn remove_x(&self, x: f32) -> f32 {
        (x - self.left) / (1.0 - self.left - self.right)
    }
    pub fn remove_y(&self, y: f32) -> f32 {
        (y - self.top) / (1.0 - self.top - self.bottom)
    }
    /// Tensor-normalised width -> ROI-normalised width.
    pub fn remove_w(&self, w: f32) -> f32 {
        w / (1.0 - self.left - self.right)
    }
    pub fn remove_h(&self, h: f32) -> f32 {
        h / (1.0 - self.top - self.bottom)
    }
}

/// What lies outside the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BorderMode {
    /// Constant 0 in uint8 (so `min` of the value range).
    Zero,
    /// Nearest edge pixel (OpenCV `BORDER_REPLICATE`, MediaPipe's default).
    Replicate,
}

/// The model input tensor to produce: `height x width x 3` floats (NHWC, RGB).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TensorSpec {
    pub width: u32,
    pub height: u32,
    /// uint8 0 maps to `value_min`, 255 to `value_max`.
    pub value_min: f32,
    pub value_max: f32,
    pub border: BorderMode,
}

impl TensorSpec {
    pub fn len(&self) -> usize {
        self.width as usize * self.height as usize * 3
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// uint8 -> float: (`scale`, `offset`) of `u8 * scale + offset`.
    fn value_scale(&self) -> (f32, f32) {
        ((self.value_max - self.value_min) / 255.0, self.value_min)
    }
    /// uint8 -> float table: `u8 * scale + offset` in f32, as `cv::Mat::convertTo` computes it.
    fn value_table(&self) -> [f32; 256] {
        let (scale, offset) = self.value_scale();
        let mut t = [0.0f32; 256];
        for (i, v) in t.iter_mut().enumerate() {
            *v = i as f32 * scale + offset;
        }
        t
    }
}

/// Where the tensor's pixels come from: tensor pixel (u, v) samples the image at
/// `origin + u * du + v * dv` (pixel centres at integer coordinates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CropMapping {
    pub origin: [f64; 2],
    pub du: [f64; 2],
    pub dv: [f64; 2],
    pub padding: Padding,
}

impl CropMapping {
    /// Image position (pixels) sampled by tensor pixel (u, v).
    pub fn source_px(&self, u: f64, v: f64) -> [f64; 2] {
        [self.origin[0] + u * self.du[0] + v * self.dv[0], self.origin[1] + u * self.du[1] + v * self.dv[1]]
    }
}

/// The ROI in pixels after the keep-aspect-ratio enlargement, mapped corner to corner onto the
/// tensor the way MediaPipe builds it (f32 `cv::RotatedRect` -> `boxPoints`).
pub fn crop_mapping(
    image_width: u32,
    image_height: u32,
    roi: Option<&NormRect>,
    spec: &TensorSpec,
) -> Result<CropMapping, ImageError> {
    let (iw, ih) = (image_width as f32, image_height as f32);
    let r = roi.copied().unwrap_or_else(NormRect::full_image);
    let (cx, cy) = (r.x_center * iw, r.y_center * ih);
    let (mut w, mut h) = (r.width * iw, r.height * ih);
    if !(cx.is_finite() && cy.is_finite() && w.is_finite() && h.is_finite() && r.rotation.is_finite())
        || w <= 0.0
        || h <= 0.0
    {
        return Err(ImageError::BadRoi(r));
    }
    // PadRoi (image_to_tensor_utils.cc).
    let tensor_aspect = spec.height as f32 / spec.width as f32;
    let roi_aspect = h / w;
    let mut padding = Padding::default();
    if tensor_aspect > roi_aspect {
        let pad = (1.0 - roi_aspect / tensor_aspect) / 2.0;
        padding.top = pad;
        padding.bottom = pad;
        h = w * tensor_aspect;
    } else {
        let pad = (1.0 - tensor_aspect / roi_aspect) / 2.0;
        padding.left = pad;
        padding.right = pad;
        w = h / tensor_aspect;
    }
    // cv::RotatedRect::points with the angle in degrees, as MediaPipe passes it.
    let angle_deg = r.rotation * 180.0 / std::f32::consts::PI;
    let angle = angle_deg as f64 * std::f64::consts::PI / 180.0;
    let b = angle.cos() as f32 * 0.5;
    let a = angle.sin() as f32 * 0.5;
    let bottom_left = [cx - a * h - b * w, cy + b * h - a * w];
    let top_left = [cx + a * h - b * w, cy - b * h - a * w];
    let top_right = [2.0 * cx - bottom_left[0], 2.0 * cy - bottom_left[1]];
    let (tw, th) = (spec.width as f64, spec.height as f64);
    let tl = [top_left[0] as f64, top_left[1] as f64];
    Ok(CropMapping {
        origin: tl,
        du: [(top_right[0] as f64 - tl[0]) / tw, (top_right[1] as f64 - tl[1]) / tw],
        dv: [(bottom_left[0] as f64 - tl[0]) / th, (bottom_left[1] as f64 - tl[1]) / th],
        padding,
    })
}

/// Letterbox resize of the whole image into `out` (`spec.len()` floats, NHWC RGB). Returns the
/// padding to remove from detections.
pub fn letterbox(image: ImageView<'_>, spec: &TensorSpec, out: &mut [f32]) -> Result<Padding, ImageError> {
    crop_to_tensor(image, None, spec, out)
}

/// When a landmark model also runs on the mirror image of its crop and the two results are
/// averaged (the flip test-time augmentation of pose estimators): the models' errors are not
/// mirror-symmetric (on our development images the pose model's errors change with the direction
/// the body turns), and the mean of the two views cancels that asymmetry at twice the landmark
/// model's cost. Not in MediaPipe's graphs, so `Off` keeps the equivalence with MediaPipe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlipAverage {
    /// MediaPipe's graph: one run per crop.
    #[default]
    Off,
    /// In static-image mode only (every frame detected afresh; the cost matters less than in
    /// the live video pipeline).
    Static,
    /// In both modes.
    Always,
}

impl FlipAverage {
    /// Whether it applies in a stage running in video (`true`) or static-image mode.
    pub fn applies(self, video: bool) -> bool {
        match self {
            Self::Off => false,
            Self::Static => !video,
            Self::Always => true,
        }
    }
}

/// The horizontal mirror image of an NHWC RGB tensor of `spec`'s size (`src` as
/// [`crop_to_tensor`] writes it) into `dst`: each row's pixels in reverse order.
pub fn mirror_tensor(src: &[f32], spec: &TensorSpec, dst: &mut Vec<f32>) {
    let row = spec.width as usize * 3;
    dst.clear();
    dst.reserve(src.len());
    for r in src.chunks_exact(row) {
        for px in r.chunks_exact(3).rev() {
            dst.extend_from_slice(px);
        }
    }
}

/// Rotated crop of `roi` (None = the whole image) into `out` (`spec.len()` floats, NHWC RGB).
/// Returns the keep-aspect-ratio padding.
pub fn crop_to_tensor(
    image: ImageView<'_>,
    roi: Option<&NormRect>,
    spec: &TensorSpec,
    out: &mut [f32],
) -> Result<Padding, ImageError> {
    if out.len() != spec.len() {
        return Err(ImageError::OutputSize {
            width: spec.width,
            height: spec.height,
            needed: spec.len(),
            len: out.len(),
        });
    }
    let map = crop_mapping(image.width, image.height, roi, spec)?;
    // Channel order as a constant: the inner loop then reads fixed byte offsets.
    if image.bgr {
        sample_tensor::<true>(image, &map, spec, out);
    } else {
        sample_tensor::<false>(image, &map, spec, out);
    }
    Ok(map.padding)
}

/// Added and subtracted, rounds an f64 below 2^51 to an integer, half to even (1.5 * 2^52).
const ROUND_TO_INTEGER: f64 = 6_755_399_441_055_744.0;
/// The fixed-point coordinate range: OpenCV stores the integer part as a short.
const FIXED_POINT_LIMIT: [f64; 2] = [i16::MIN as f64 * INTER_TAB_SIZE as f64, i16::MAX as f64 * INTER_TAB_SIZE as f64];

/// `saturate_cast<int>(p * 32)` (round half to even), then OpenCV stores the integer part as a
/// short. Clamp first, then round with the 1.5 * 2^52 trick: exact for |v| < 2^51 and, unlike
/// `round_ties_even` without SSE4.1, not a libm call per coordinate (and it vectorises).
#[inline(always)]
fn fixed_point(p: f64) -> i32 {
    let v = (p * INTER_TAB_SIZE as f64).clamp(FIXED_POINT_LIMIT[0], FIXED_POINT_LIMIT[1]);
    ((v + ROUND_TO_INTEGER) - ROUND_TO_INTEGER) as i32
}

/// Image position of tensor row `v`'s first pixel: each row its own f64 expression, no
/// accumulated steps (both sampling paths start their rows here).
#[inline(always)]
fn row_start(map: &CropMapping, v: usize) -> [f64; 2] {
    let vf = v as f64;
    [map.origin[0] + vf * map.dv[0], map.origin[1] + vf * map.dv[1]]
}

/// Fixed-point source position of pixel `u` of the row starting at `row` ([`row_start`]).
#[inline(always)]
fn fixed_position(map: &CropMapping, row: [f64; 2], u: usize) -> (i32, i32) {
    let uf = u as f64;
    (fixed_point(row[0] + uf * map.du[0]), fixed_point(row[1] + uf * map.du[1]))
}

/// The sampling loop of [`crop_to_tensor`]: with AVX2 eight output pixels at a time
/// ([`avx2`]), else one by one; both give the same bits.
fn sample_tensor<const BGR: bool>(image: ImageView<'_>, map: &CropMapping, spec: &TensorSpec, out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if avx2::usable(image) {
        // SAFETY: `usable` checked that this CPU has AVX2 and that every tap's byte offset fits
        // the gathers' i32 indices.
        unsafe { avx2::sample_tensor::<BGR>(image, map, spec, out) };
        return;
    }
    sample_tensor_scalar::<BGR>(image, map, spec, out);
}

/// The sampling loop one pixel after the other (where AVX2 is missing). Per run of output
/// pixels: first each pixel's fixed-point source position (in a loop the compiler vectorises),
/// then the bilinear taps ([`sample_run`]).
fn sample_tensor_scalar<const BGR: bool>(image: ImageView<'_>, map: &CropMapping, spec: &TensorSpec, out: &mut [f32]) {
    let table = spec.value_table();
    let tw = spec.width as usize;
    // Source positions of a run of output pixels, on the stack (the loop allocates nothing).
    const RUN: usize = 64;
    let (mut xs, mut ys) = ([0i32; RUN], [0i32; RUN]);
    for (v, out_row) in out.chunks_exact_mut(tw * 3).enumerate() {
        let row = row_start(map, v);
        for (run_index, out_run) in out_row.chunks_mut(RUN * 3).enumerate() {
            let n = out_run.len() / 3;
            for (i, (x, y)) in xs[..n].iter_mut().zip(ys[..n].iter_mut()).enumerate() {
                (*x, *y) = fixed_position(map, row, run_index * RUN + i);
            }
            sample_run::<BGR>(image, spec.border, &table, &xs[..n], &ys[..n], out_run);
        }
    }
}

/// The bilinear taps of one run of output pixels, one pixel after the other.
fn sample_run<const BGR: bool>(
    image: ImageView<'_>,
    border: BorderMode,
    table: &[f32; 256],
    xs: &[i32],
    ys: &[i32],
    out_run: &mut [f32],
) {
    for ((px, &xi), &yi) in out_run.chunks_exact_mut(3).zip(xs).zip(ys) {
        sample_pixel::<BGR>(image, border, table, xi, yi, px);
    }
}

/// Output channel c reads source channel `channels::<BGR>()[c]`.
#[inline(always)]
const fn channels<const BGR: bool>() -> [usize; 3] {
    if BGR {
        [2, 1, 0]
    } else {
        [0, 1, 2]
    }
}

/// One output pixel at fixed-point source position (`xi`, `yi`). Interior pixels (all four
/// taps inside the image: nearly all of them) take a branch-light path with one bounds check
/// per source row; the rest go to [`border_pixel`].
#[inline(always)]
fn sample_pixel<const BGR: bool>(
    image: ImageView<'_>,
    border: BorderMode,
    table: &[f32; 256],
    xi: i32,
    yi: i32,
    px: &mut [f32],
) {
    let (stride, data) = (image.stride, image.data);
    let chan = channels::<BGR>();
    // Interior: 0 <= sx < w - 1 and 0 <= sy < h - 1, as one unsigned compare each.
    let x_limit = (image.width as i32 - 1).max(0) as u32;
    let y_limit = (image.height as i32 - 1).max(0) as u32;
    let (sx, sy) = (xi >> INTER_BITS, yi >> INTER_BITS);
    let (fx, fy) = (xi & (INTER_TAB_SIZE - 1), yi & (INTER_TAB_SIZE - 1));
    // Integer bilinear weights (sum 1024; OpenCV's are these times 32, same rounding).
    let w00 = (INTER_TAB_SIZE - fx) * (INTER_TAB_SIZE - fy);
    let w01 = fx * (INTER_TAB_SIZE - fy);
    let w10 = (INTER_TAB_SIZE - fx) * fy;
    let w11 = fx * fy;
    if (sx as u32) < x_limit && (sy as u32) < y_limit {
        let o0 = sy as usize * stride + sx as usize * 3;
        let o1 = o0 + stride;
        if let (Some(r0), Some(r1)) = (data.get(o0..o0 + 6), data.get(o1..o1 + 6)) {
            // The weights sum to 1024, so the rounded level is at most 255: the mask only
            // lets the compiler drop the table's bounds check.
            let mix = |k: usize| -> usize {
                let s = r0[k] as i32 * w00 + r0[k + 3] as i32 * w01 + r1[k] as i32 * w10 + r1[k + 3] as i32 * w11;
                ((s + 512) >> 10) as usize & 0xFF
            };
            px[0] = table[mix(chan[0])];
            px[1] = table[mix(chan[1])];
            px[2] = table[mix(chan[2])];
            return;
        }
    }
    border_pixel(image, border, table, chan, BorderTaps { sx, sy, weights: [w00, w01, w10, w11] }, px);
}

/// A pixel whose bilinear taps are not all inside the image.
#[derive(Clone, Copy)]
struct BorderTaps {
    sx: i32,
    sy: i32,
    /// w00, w01, w10, w11.
    weights: [i32; 4],
}

#[cold]
#[inline(never)]
fn border_pixel(
    image: ImageView<'_>,
    border: BorderMode,
    table: &[f32; 256],
    chan: [usize; 3],
    t: BorderTaps,
    px: &mut [f32],
) {
    let (w, h) = (image.width as i32, image.height as i32);
    let (stride, data) = (image.stride, image.data);
    let (sx, sy) = (t.sx, t.sy);
    let [w00, w01, w10, w11] = t.weights;
    match border {
        BorderMode::Zero => {
            if sx >= w || sx + 1 < 0 || sy >= h || sy + 1 < 0 {
                px.fill(table[0]);
                return;
            }
            let fetch = |x: i32, y: i32, c: usize| -> i32 {
                if x >= 0 && y >= 0 && x < w && y < h {
                    data[y as usize * stride + x as usize * 3 + c] as i32
                } else {
                    0
                }
            };
            for (c, &k) in chan.iter().enumerate() {
                let s = fetch(sx, sy, k) * w00
                    + fetch(sx + 1, sy, k) * w01
                    + fetch(sx, sy + 1, k) * w10
                    + fetch(sx + 1, sy + 1, k) * w11;
                px[c] = table[((s + 512) >> 10) as usize];
            }
        }
        BorderMode::Replicate => {
            let x0 = sx.clamp(0, w - 1) as usize * 3;
            let x1 = (sx + 1).clamp(0, w - 1) as usize * 3;
            let y0 = sy.clamp(0, h - 1) as usize * stride;
            let y1 = (sy + 1).clamp(0, h - 1) as usize * stride;
            for (c, &k) in chan.iter().enumerate() {
                let s = data[y0 + x0 + k] as i32 * w00
                    + data[y0 + x1 + k] as i32 * w01
                    + data[y1 + x0 + k] as i32 * w10
                    + data[y1 + x1 + k] as i32 * w11;
                px[c] = table[((s + 512) >> 10) as usize];
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Image files.

/// An owned, tightly packed RGB8 image.
#[derive(Clone, PartialEq, Eq)]
pub struct RgbImage {
    pub data: Vec<u8>,
    pub width: u32,
    pub height: u32,
}

impl fmt::Debug for RgbImage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "RgbImage({}x{})", self.width, self.height)
    }
}

impl RgbImage {
    pub fn view(&self) -> ImageView<'_> {
        ImageView {
            data: &self.data,
            width: self.width,
            height: self.height,
            stride: self.width as usize * 3,
            bgr: false,
        }
    }
}

/// An image file that cannot be read or decoded.
#[derive(Debug, thiserror::Error)]
#[error("cannot decode image {path}: {source}")]
pub struct DecodeError {
    pub path: String,
    pub source: ImageDecodeError,
}

/// Why image bytes do not decode.
#[derive(Debug, thiserror::Error)]
pub enum ImageDecodeError {
    /// Reading the file, or libjpeg-turbo's report on the JPEG.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Image(#[from] image::ImageError),
    #[error("{}", mimic_common::jpeg::NOT_AN_IMAGE)]
    NotAnImage,
    /// libjpeg-turbo's message; a truncated file is one (`mimic_common::jpeg`).
    #[error("corrupt JPEG data: {0}")]
    CorruptJpeg(String),
    #[error("decoded {len} bytes for {width}x{height} RGB")]
    Size { len: usize, width: u32, height: u32 },
}

/// Decodes an image file to RGB8. JPEGs go through libjpeg-turbo's decoder (islow IDCT, fancy
/// upsampling), which gives exactly the pixels of OpenCV's `cv2.imread` that MediaPipe's
/// reference runs saw; other formats (PNG, ...) through the `image` crate.
pub fn decode_image_file(path: &std::path::Path) -> Result<RgbImage, DecodeError> {
    let error = |source: ImageDecodeError| DecodeError { path: path.display().to_string(), source };
    let bytes = std::fs::read(path).map_err(|e| error(e.into()))?;
    decode_image_bytes(&bytes).map_err(error)
}

/// [`decode_image_file`] on bytes in memory.
pub fn decode_image_bytes(bytes: &[u8]) -> Result<RgbImage, ImageDecodeError> {
    if mimic_common::jpeg::is_jpeg(bytes) {
        return decode_jpeg(bytes);
    }
    if !mimic_common::jpeg::is_jpeg_or_png(bytes) {
        return Err(ImageDecodeError::NotAnImage);
    }
    let img = image::load_from_memory(bytes)?.to_rgb8();
    let (width, height) = img.dimensions();
    Ok(RgbImage { data: img.into_raw(), width, height })
}

fn decode_jpeg(bytes: &[u8]) -> Result<RgbImage, ImageDecodeError> {
    use mimic_common::jpeg::{decode_rgb, JpegError};
    match decode_rgb(bytes) {
        Ok((data, width, height)) => Ok(RgbImage { data, width, height }),
        Err(JpegError::Io(e)) => Err(e.into()),
        Err(JpegError::Size { width, height, len, .. }) => Err(ImageDecodeError::Size { len, width, height }),
        Err(JpegError::Corrupt(message)) => Err(ImageDecodeError::CorruptJpeg(message)),
    }
}

// ---------------------------------------------------------------------------------------------
// ROI geometry shared by pose and hands (DetectionsToRects / AlignmentPointsRects /
// RectTransformation calculators). f32 like MediaPipe.

/// `NormalizeRadians`: into [-pi, pi).
pub fn normalize_radians(a: f32) -> f32 {
    use std::f32::consts::PI;
    a - 2.0 * PI * ((a - (-PI)) / (2.0 * PI)).floor()
}

/// Rotation that makes the vector p0 -> p1 (normalised points, measured in pixels) point up
/// after the crop: `NormalizeRadians(pi/2 - atan2(-(y1 - y0), x1 - x0))`.
pub fn rotation_from_points(p0: [f32; 2], p1: [f32; 2], image_width: u32, image_height: u32) -> f32 {
    let (w, h) = (image_width as f32, image_height as f32);
    let (x0, y0) = (p0[0] * w, p0[1] * h);
    let (x1, y1) = (p1[0] * w, p1[1] * h);
    normalize_radians(std::f32::consts::FRAC_PI_2 - (-(y1 - y0)).atan2(x1 - x0))
}

/// `AlignmentPointsRectsCalculator`: centre = `center`, side = 2 |scale_point - center| in
/// pixels, rotation center -> scale_point.
pub fn alignment_points_rect(center: [f32; 2], scale_point: [f32; 2], image_width: u32, image_height: u32) -> NormRect {
    let (w, h) = (image_width as f32, image_height as f32);
    let (xc, yc) = (center[0] * w, center[1] * h);
    let (xs, ys) = (scale_point[0] * w, scale_point[1] * h);
    let box_size = ((xs - xc) * (xs - xc) + (ys - yc) * (ys - yc)).sqrt() * 2.0;
    NormRect {
        x_center: xc / w,
        y_center: yc / h,
        width: box_size / w,
        height: box_size / h,
        rotation: rotation_from_points(center, scale_point, image_width, image_height),
    }
}

/// `RectTransformationCalculator` options used by the pose and hand graphs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RectTransform {
    pub scale_x: f32,
    pub scale_y: f32,
    pub shift_x: f32,
    pub shift_y: f32,
    pub square_long: bool,
}

impl RectTransform {
    /// Shift along the rect's own rotated axes (in pixels), square on the long side, scale.
    pub fn apply(&self, r: &NormRect, image_width: u32, image_height: u32) -> NormRect {
        let (iw, ih) = (image_width as f32, image_height as f32);
        let (mut w, mut h) = (r.width, r.height);
        let rot = r.rotation;
        let mut out = *r;
        if rot == 0.0 {
            out.x_center += w * self.shift_x;
            out.y_center += h * self.shift_y;
        } else {
            let x_shift = (iw * w * self.shift_x * rot.cos() - ih * h * self.shift_y * rot.sin()) / iw;
            let y_shift = (iw * w * self.shift_x * rot.sin() + ih * h * self.shift_y * rot.cos()) / ih;
            out.x_center += x_shift;
            out.y_center += y_shift;
        }
        if self.square_long {
            let long_side = (w * iw).max(h * ih);
            w = long_side / iw;
            h = long_side / ih;
        }
        out.width = w * self.scale_x;
        out.height = h * self.scale_y;
        out
    }
}

/// Axis-aligned IoU of two rects from centre/size, rotation ignored (`AssociationNormRectCalculator`).
pub fn rect_iou(a: &NormRect, b: &NormRect) -> f32 {
    let (ax0, ay0) = (a.x_center - a.width / 2.0, a.y_center - a.height / 2.0);
    let (bx0, by0) = (b.x_center - b.width / 2.0, b.y_center - b.height / 2.0);
    let ix0 = ax0.max(bx0);
    let iy0 = ay0.max(by0);
    let ix1 = (ax0 + a.width).min(bx0 + b.width);
    let iy1 = (ay0 + a.height).min(by0 + b.height);
    if ix1 < ix0 || iy1 < iy0 {
        return 0.0;
    }
    let inter = (ix1 - ix0) * (iy1 - iy0);
    let union = a.width * a.height + b.width * b.height - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// Crop-normalised point -> image-normalised point (`LandmarkLetterboxRemoval` +
/// `LandmarkProjection`); z is scaled like x. Returns (x, y, z).
pub fn project_from_crop(x: f32, y: f32, z: f32, pad: &Padding, rect: &NormRect) -> [f32; 3] {
    let dx = pad.remove_x(x) - 0.5;
    let dy = pad.remove_y(y) - 0.5;
    let z = pad.remove_w(z);
    let (s, c) = rect.rotation.sin_cos();
    [(c * dx - s * dy) * rect.width + rect.x_center, (s * dx + c * dy) * rect.height + rect.y_center, z * rect.width]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mirror_tensor_reverses_each_row_and_twice_is_identity() {
        let spec = TensorSpec { width: 3, height: 2, value_min: 0.0, value_max: 1.0, border: BorderMode::Zero };
        let src: Vec<f32> = (0..spec.len()).map(|i| i as f32).collect();
        let mut m = Vec::new();
        mirror_tensor(&src, &spec, &mut m);
        // Row 0 pixels (0,1,2)(3,4,5)(6,7,8) -> (6,7,8)(3,4,5)(0,1,2); channels keep their order.
        assert_eq!(&m[..9], &[6.0, 7.0, 8.0, 3.0, 4.0, 5.0, 0.0, 1.0, 2.0]);
        assert_eq!(&m[9..12], &[15.0, 16.0, 17.0]);
        let mut back = Vec::new();
        mirror_tensor(&m, &spec, &mut back);
        assert_eq!(back, src);
    }

    /// Deterministic pseudo-random RGB image (xorshift), with a stride wider than the row.
    fn test_image(height: u32, stride: usize, seed: u64) -> Vec<u8> {
        let mut s = seed | 1;
        (0..stride * height as usize)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 24) as u8
            })
            .collect()
    }

    /// Straightforward reference: each output pixel on its own, every neighbour through one
    /// border-aware fetch, same fixed-point rule (OpenCV's `remapBilinear` on 8-bit data).
    fn reference_crop(image: ImageView<'_>, roi: Option<&NormRect>, spec: &TensorSpec) -> Vec<f32> {
        let map = crop_mapping(image.width(), image.height(), roi, spec).unwrap();
        let (w, h) = (image.width() as i64, image.height() as i64);
        let get = |x: i64, y: i64, c: usize| -> i64 {
            let (x, y) = match spec.border {
                BorderMode::Replicate => (x.clamp(0, w - 1), y.clamp(0, h - 1)),
                BorderMode::Zero => {
                    if x < 0 || y < 0 || x >= w || y >= h {
                        return 0;
                    }
                    (x, y)
                }
            };
            image.pixel(x as u32, y as u32)[c] as i64
        };
        let mut out = Vec::new();
        for v in 0..spec.height {
            for u in 0..spec.width {
                let [x, y] = map.source_px(u as f64, v as f64);
                let xi = (x * 32.0).round_ties_even() as i64;
                let yi = (y * 32.0).round_ties_even() as i64;
                let (sx, sy, fx, fy) = (xi.div_euclid(32), yi.div_euclid(32), xi.rem_euclid(32), yi.rem_euclid(32));
                for c in 0..3 {
                    let s = get(sx, sy, c) * (32 - fx) * (32 - fy)
                        + get(sx + 1, sy, c) * fx * (32 - fy)
                        + get(sx, sy + 1, c) * (32 - fx) * fy
                        + get(sx + 1, sy + 1, c) * fx * fy;
                    let level = (s + 512) >> 10;
                    out.push(level as f32 * ((spec.value_max - spec.value_min) / 255.0) + spec.value_min);
                }
            }
        }
        out
    }

    /// Exact-arithmetic bilinear sampling (no 1/32 quantization, no uint8 rounding), in levels.
    fn ideal_bilinear(image: ImageView<'_>, x: f64, y: f64, c: usize) -> f64 {
        let (w, h) = (image.width() as i64, image.height() as i64);
        let get = |x: i64, y: i64| image.pixel(x.clamp(0, w - 1) as u32, y.clamp(0, h - 1) as u32)[c] as f64;
        let (x0, y0) = (x.floor(), y.floor());
        let (ax, ay) = (x - x0, y - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        get(x0, y0) * (1.0 - ax) * (1.0 - ay)
            + get(x0 + 1, y0) * ax * (1.0 - ay)
            + get(x0, y0 + 1) * (1.0 - ax) * ay
            + get(x0 + 1, y0 + 1) * ax * ay
    }

    fn spec(size: u32, lo: f32, hi: f32, border: BorderMode) -> TensorSpec {
        TensorSpec { width: size, height: size, value_min: lo, value_max: hi, border }
    }

    #[test]
    fn fast_crop_equals_reference_for_rotated_rois_and_both_borders() {
        let (w, h, stride) = (97u32, 61u32, 97 * 3 + 5);
        let data = test_image(h, stride, 7);
        let img = ImageView::new(&data, w, h, stride).unwrap();
        let rois = [
            NormRect { x_center: 0.5, y_center: 0.5, width: 0.6, height: 0.9, rotation: 0.3 },
            NormRect { x_center: 0.1, y_center: 0.95, width: 2.5, height: 1.7, rotation: -2.8 },
            NormRect { x_center: 0.7, y_center: 0.2, width: 0.05, height: 0.08, rotation: 1.5707964 },
            NormRect { x_center: 3.0, y_center: -2.0, width: 0.5, height: 0.5, rotation: 0.0 },
        ];
        for border in [BorderMode::Zero, BorderMode::Replicate] {
            for roi in &rois {
                let s = spec(40, -1.0, 1.0, border);
                let mut out = vec![0.0; s.len()];
                crop_to_tensor(img, Some(roi), &s, &mut out).unwrap();
                let reference = reference_crop(img, Some(roi), &s);
                let worst = out.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
                assert!(worst < 1e-6, "{border:?} {roi:?}: max diff {worst}");
            }
        }
    }

    #[test]
    fn crop_equals_reference_bit_for_bit_over_random_rois_sizes_and_layouts() {
        let mut s = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..60 {
            let (w, h) = (8 + (next() * 150.0) as u32, 8 + (next() * 110.0) as u32);
            let stride = w as usize * 3 + (next() * 7.0) as usize;
            let data = test_image(h, stride, case + 1);
            let img = ImageView::new(&data, w, h, stride).unwrap();
            let img = if case % 3 == 0 { img.bgr() } else { img };
            // ROIs inside, across the border and outside; any rotation; tensors of odd sizes
            // and longer than one sampling run.
            let roi = NormRect {
                x_center: next() as f32 * 1.4 - 0.2,
                y_center: next() as f32 * 1.4 - 0.2,
                width: 0.02 + next() as f32 * 1.5,
                height: 0.02 + next() as f32 * 1.5,
                rotation: (next() as f32 - 0.5) * 7.0,
            };
            let size = 1 + (next() * 150.0) as u32;
            let border = if case % 2 == 0 { BorderMode::Zero } else { BorderMode::Replicate };
            let s = TensorSpec { width: size, height: size + case as u32 % 5, value_min: -1.0, value_max: 1.0, border };
            let mut out = vec![0.0; s.len()];
            let roi = (case % 7 != 0).then_some(roi);
            crop_to_tensor(img, roi.as_ref(), &s, &mut out).unwrap();
            let reference = reference_crop(img, roi.as_ref(), &s);
            let same = out.iter().zip(&reference).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "case {case}: {w}x{h} stride {stride} {roi:?} {s:?}");
        }
    }

    /// The SIMD path (where this CPU has it) against the one-pixel-at-a-time path, on
    /// camera-sized images where nearly every group of eight pixels is interior: same bits.
    #[test]
    fn simd_and_scalar_sampling_give_the_same_bits() {
        let (w, h) = (1280u32, 720u32);
        for (case, stride) in [(0u64, w as usize * 3), (1, w as usize * 3 + 7)] {
            // Exactly as long as `ImageView::new` requires: a tap past the last pixel would read
            // out of the buffer.
            let mut data = test_image(h, stride, case + 11);
            data.truncate(stride * (h as usize - 1) + w as usize * 3);
            let img = ImageView::new(&data, w, h, stride).unwrap();
            #[cfg(target_arch = "x86_64")]
            if is_x86_feature_detected!("avx2") {
                assert!(avx2::usable(img));
            }
            let rois = [
                // A hand crop, rotated; a pose crop reaching past the bottom right corner; the
                // whole image (letterbox); a crop ending on the last row and column.
                NormRect { x_center: 0.4, y_center: 0.5, width: 0.15, height: 0.27, rotation: 0.7 },
                NormRect { x_center: 0.9, y_center: 0.85, width: 0.5, height: 0.9, rotation: -0.2 },
                NormRect::full_image(),
                NormRect { x_center: 0.9, y_center: 0.9, width: 0.2, height: 0.2, rotation: 0.0 },
            ];
            for (i, roi) in rois.iter().enumerate() {
                for bgr in [false, true] {
                    let img = if bgr { img.bgr() } else { img };
                    let border = if i % 2 == 0 { BorderMode::Zero } else { BorderMode::Replicate };
                    let s = TensorSpec { width: 224, height: 224 + i as u32, value_min: 0.0, value_max: 1.0, border };
                    let map = crop_mapping(w, h, Some(roi), &s).unwrap();
                    let (mut fast, mut scalar) = (vec![0.0; s.len()], vec![0.0; s.len()]);
                    crop_to_tensor(img, Some(roi), &s, &mut fast).unwrap();
                    if bgr {
                        sample_tensor_scalar::<true>(img, &map, &s, &mut scalar);
                    } else {
                        sample_tensor_scalar::<false>(img, &map, &s, &mut scalar);
                    }
                    let same = fast.iter().zip(&scalar).all(|(a, b)| a.to_bits() == b.to_bits());
                    assert!(same, "stride {stride} roi {roi:?} bgr {bgr}");
                    // Not all one value: the crop saw the image.
                    assert!(fast.iter().any(|v| *v != fast[0]));
                }
            }
        }
    }

    #[test]
    fn crop_is_close_to_exact_bilinear_and_maps_corners_to_corners() {
        let (w, h) = (64u32, 48u32);
        let data = test_image(h, w as usize * 3, 3);
        let img = ImageView::packed(&data, w, h).unwrap();
        let roi = NormRect { x_center: 0.45, y_center: 0.55, width: 0.5, height: 0.5 * 64.0 / 48.0, rotation: 0.4 };
        let s = spec(32, 0.0, 255.0, BorderMode::Replicate);
        let map = crop_mapping(w, h, Some(&roi), &s).unwrap();
        // The ROI is square in pixels: no padding; tensor (0,0) is the rotated top-left corner.
        assert!(map.padding.left.abs() < 1e-6 && map.padding.top.abs() < 1e-6);
        let half = 0.5 * 0.5 * 64.0;
        let (c, sn) = (0.4f64.cos(), 0.4f64.sin());
        let expect_tl = [0.45 * 64.0 + (c * -half - sn * -half), 0.55 * 48.0 + (sn * -half + c * -half)];
        assert!((map.origin[0] - expect_tl[0]).abs() < 1e-3 && (map.origin[1] - expect_tl[1]).abs() < 1e-3, "{map:?}");
        let mut out = vec![0.0; s.len()];
        crop_to_tensor(img, Some(&roi), &s, &mut out).unwrap();
        let mut total = 0.0;
        for v in 0..32 {
            for u in 0..32 {
                let [x, y] = map.source_px(u as f64, v as f64);
                for ch in 0..3 {
                    let d = (out[(v * 32 + u) * 3 + ch] as f64 - ideal_bilinear(img, x, y, ch)).abs();
                    // 1/64 px position error on a gradient of at most 255 levels/px, plus rounding.
                    assert!(d <= 255.0 / 32.0 + 0.5, "pixel ({u},{v}) channel {ch}: {d}");
                    total += d;
                }
            }
        }
        let mean = total / (32.0 * 32.0 * 3.0);
        assert!(mean < 1.5, "mean |diff| {mean} levels");
    }

    #[test]
    fn letterbox_pads_the_short_side_with_the_border_value() {
        // 40 wide x 20 high into 16x16: rows 0..4 and 12..16 are padding.
        let (w, h) = (40u32, 20u32);
        let data = vec![200u8; (w * h * 3) as usize];
        let img = ImageView::packed(&data, w, h).unwrap();
        let s = spec(16, -1.0, 1.0, BorderMode::Zero);
        let mut out = vec![0.0; s.len()];
        let pad = letterbox(img, &s, &mut out).unwrap();
        assert_eq!(pad, Padding { left: 0.0, top: 0.25, right: 0.0, bottom: 0.25 });
        let at = |u: usize, v: usize| out[(v * 16 + u) * 3];
        assert_eq!(at(8, 0), -1.0);
        assert_eq!(at(8, 15), -1.0);
        let level200 = 200.0 * (2.0f32 / 255.0) - 1.0;
        assert!((at(8, 8) - level200).abs() < 1e-6);
        assert!((at(0, 5) - level200).abs() < 1e-6);
        // Removing the padding maps the tensor's image band back onto [0, 1].
        assert!((pad.remove_y(0.25) - 0.0).abs() < 1e-6 && (pad.remove_y(0.75) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn rejects_bad_buffers() {
        let data = vec![0u8; 10];
        assert!(matches!(ImageView::packed(&data, 2, 2), Err(ImageError::BufferTooSmall { .. })));
        assert!(matches!(ImageView::new(&data, 4, 1, 5), Err(ImageError::StrideTooSmall { .. })));
        let data = vec![0u8; 12];
        let img = ImageView::packed(&data, 2, 2).unwrap();
        let s = spec(4, 0.0, 1.0, BorderMode::Zero);
        let mut out = vec![0.0; 5];
        assert!(matches!(crop_to_tensor(img, None, &s, &mut out), Err(ImageError::OutputSize { .. })));
        let mut out = vec![0.0; s.len()];
        let bad = NormRect { width: 0.0, ..NormRect::full_image() };
        assert!(matches!(crop_to_tensor(img, Some(&bad), &s, &mut out), Err(ImageError::BadRoi(_))));
    }

    #[test]
    fn roi_geometry_follows_mediapipe_conventions() {
        use std::f32::consts::{FRAC_PI_2, PI};
        assert!((normalize_radians(3.0 * PI / 2.0) + FRAC_PI_2).abs() < 1e-6);
        assert!((normalize_radians(PI) + PI).abs() < 1e-6);
        // p1 straight above p0: no rotation; p1 to the right: +90 deg (clockwise on screen).
        assert!(rotation_from_points([0.5, 0.5], [0.5, 0.2], 100, 100).abs() < 1e-6);
        assert!((rotation_from_points([0.5, 0.5], [0.8, 0.5], 100, 100) - FRAC_PI_2).abs() < 1e-6);
        let r = alignment_points_rect([0.5, 0.5], [0.5, 0.25], 200, 100);
        assert!((r.width - 0.25).abs() < 1e-6 && (r.height - 0.5).abs() < 1e-6);
        let t = RectTransform { scale_x: 2.0, scale_y: 2.0, shift_x: 0.0, shift_y: -0.5, square_long: true };
        let unrotated = NormRect { x_center: 0.5, y_center: 0.5, width: 0.2, height: 0.1, rotation: 0.0 };
        let o = t.apply(&unrotated, 100, 100);
        assert!((o.y_center - 0.45).abs() < 1e-6 && (o.width - 0.4).abs() < 1e-6 && (o.height - 0.4).abs() < 1e-6);
        // Rotated by 90 deg clockwise, "up" in the rect is +x on screen.
        let rotated = NormRect { rotation: FRAC_PI_2, ..unrotated };
        let o = t.apply(&rotated, 100, 100);
        assert!((o.x_center - 0.55).abs() < 1e-6 && (o.y_center - 0.5).abs() < 1e-6, "{o:?}");
        // Projection: crop centre -> rect centre; crop top-left corner rotated with the rect.
        let rect = NormRect { x_center: 0.4, y_center: 0.6, width: 0.2, height: 0.2, rotation: FRAC_PI_2 };
        let p = project_from_crop(0.5, 0.5, 0.1, &Padding::default(), &rect);
        assert!((p[0] - 0.4).abs() < 1e-6 && (p[1] - 0.6).abs() < 1e-6 && (p[2] - 0.02).abs() < 1e-6);
        let p = project_from_crop(0.0, 0.0, 0.0, &Padding::default(), &rect);
        assert!((p[0] - 0.5).abs() < 1e-6 && (p[1] - 0.5).abs() < 1e-6, "{p:?}");
        let a = NormRect { x_center: 0.5, y_center: 0.5, width: 0.2, height: 0.2, rotation: 1.0 };
        let b = NormRect { x_center: 0.6, ..a };
        assert!((rect_iou(&a, &b) - 0.02 / 0.06).abs() < 1e-5);
    }

    #[test]
    fn decodes_png_and_jpeg_and_reports_corrupt_files() {
        let dir = mimic_common::config::shared_dir();
        let png = decode_image_file(&dir.join("golden/models/images/synth_hand_480.png")).unwrap();
        assert_eq!((png.width, png.height, png.data.len()), (480, 480, 480 * 480 * 3));
        let jpg = decode_image_file(&dir.join("data/dev-sequence/frame_000.jpg")).unwrap();
        assert_eq!((jpg.width, jpg.height), (1280, 720));
        assert!(jpg.data.iter().any(|&v| v > 0));
        assert!(decode_image_bytes(&[0xFF, 0xD8, 0xFF, 0x00, 0x01]).is_err());
        assert!(decode_image_bytes(b"not an image").is_err());
    }

    #[test]
    fn bgr_view_gives_the_same_rgb_tensor() {
        let (w, h) = (33u32, 21u32);
        let rgb = test_image(h, w as usize * 3, 11);
        let bgr: Vec<u8> = rgb.chunks(3).flat_map(|p| [p[2], p[1], p[0]]).collect();
        let roi = NormRect { x_center: 0.4, y_center: 0.6, width: 1.4, height: 0.7, rotation: 0.9 };
        for border in [BorderMode::Zero, BorderMode::Replicate] {
            let s = spec(24, 0.0, 1.0, border);
            let (mut a, mut b) = (vec![0.0; s.len()], vec![0.0; s.len()]);
            crop_to_tensor(ImageView::packed(&rgb, w, h).unwrap(), Some(&roi), &s, &mut a).unwrap();
            crop_to_tensor(ImageView::packed(&bgr, w, h).unwrap().bgr(), Some(&roi), &s, &mut b).unwrap();
            assert_eq!(a, b);
        }
    }
}
