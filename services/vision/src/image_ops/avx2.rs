//! The crop's sampling loop eight output pixels at a time with AVX2: source positions four f64
//! lanes at a time, the taps through gathers, the same integer arithmetic as
//! [`super::sample_pixel`] and [`super::border_pixel`] (so the same bits). A group of eight
//! with every tap inside the image takes two gathers per source row; one with a tap outside
//! clamps (or zeroes) each tap as the border mode says. Only a row's last `width % 8` pixels
//! go through `sample_pixel`. On the pipeline's crops: 2-2.6x faster than the one-pixel path
//! (`stage_profile`).

use std::arch::x86_64::*;

use super::{
    channels, fixed_position, row_start, sample_pixel, BorderMode, CropMapping, ImageView, TensorSpec,
    FIXED_POINT_LIMIT, INTER_BITS, INTER_TAB_SIZE, ROUND_TO_INTEGER,
};

/// Whether [`sample_tensor`] may run on this CPU and image: AVX2, at least one interior pixel
/// column and row, and every byte a tap reads addressable by an i32 offset.
pub(super) fn usable(image: ImageView<'_>) -> bool {
    image.width >= 2 && image.height >= 2 && image.data.len() <= i32::MAX as usize && is_x86_feature_detected!("avx2")
}

/// `pshufb` selectors per 32-bit lane: source byte `k` of the lane into byte 0 (`low`) or
/// byte 2 (`high`), every other byte zero; so `low(a) | high(b)` is the i16 pair (a, b).
/// (`pshufb` indexes within each 128-bit half.)
#[target_feature(enable = "avx2")]
unsafe fn selector(k: usize, high: bool) -> __m256i {
    let mut bytes = [0x80u8; 32];
    for lane in 0..8 {
        let target = lane * 4 + if high { 2 } else { 0 };
        bytes[target] = (lane % 4 * 4 + k) as u8;
    }
    _mm256_loadu_si256(bytes.as_ptr().cast())
}

/// [`super::fixed_point`] of `row + u * step` for four consecutive u (each its own f64
/// expression: a multiply and an add, rounded once each, as the scalar code).
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn fixed_point4(row: f64, step: f64, u: __m256d) -> __m128i {
    let p = _mm256_add_pd(_mm256_set1_pd(row), _mm256_mul_pd(u, _mm256_set1_pd(step)));
    let v = _mm256_mul_pd(p, _mm256_set1_pd(INTER_TAB_SIZE as f64));
    // The mapping is finite (`crop_mapping`), so min/max clamp exactly as f64::clamp.
    let [lo, hi] = FIXED_POINT_LIMIT.map(|l| _mm256_set1_pd(l));
    let v = _mm256_max_pd(_mm256_min_pd(v, hi), lo);
    let round = _mm256_set1_pd(ROUND_TO_INTEGER);
    let rounded = _mm256_sub_pd(_mm256_add_pd(v, round), round);
    // Integral and within i32: the truncating conversion is exact.
    _mm256_cvttpd_epi32(rounded)
}

/// What [`border_taps`] needs of the image and the border mode.
struct Edges {
    base: *const i32,
    stride: __m256i,
    last_x: __m256i,
    last_y: __m256i,
    /// The last offset a 4-byte read may start at.
    last_read: __m256i,
    zero_border: bool,
}

impl Edges {
    #[target_feature(enable = "avx2")]
    unsafe fn new(image: ImageView<'_>, border: BorderMode) -> Self {
        Self {
            base: image.data.as_ptr().cast(),
            stride: _mm256_set1_epi32(image.stride as i32),
            last_x: _mm256_set1_epi32(image.width as i32 - 1),
            last_y: _mm256_set1_epi32(image.height as i32 - 1),
            // `usable`: the image has at least 2 x 2 pixels, so more than 4 bytes.
            last_read: _mm256_set1_epi32(image.data.len() as i32 - 4),
            zero_border: border == BorderMode::Zero,
        }
    }
}

/// The four taps of eight pixels of which some lie outside the image, as
/// [`super::border_pixel`] takes them: coordinates clamped into the image (`Replicate`), or a
/// tap outside read as 0 (`Zero`). Channel k of each tap is byte k of its lane.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn border_taps(e: &Edges, sx: __m256i, sy: __m256i) -> [__m256i; 4] {
    let zero = _mm256_setzero_si256();
    let one = _mm256_set1_epi32(1);
    let clamp = |v: __m256i, last: __m256i| _mm256_min_epi32(_mm256_max_epi32(v, zero), last);
    let (x1, y1) = (_mm256_add_epi32(sx, one), _mm256_add_epi32(sy, one));
    let (cx0, cx1) = (clamp(sx, e.last_x), clamp(x1, e.last_x));
    let (cy0, cy1) = (clamp(sy, e.last_y), clamp(y1, e.last_y));
    let row0 = _mm256_mullo_epi32(cy0, e.stride);
    let row1 = _mm256_mullo_epi32(cy1, e.stride);
    let col0 = _mm256_add_epi32(cx0, _mm256_add_epi32(cx0, cx0));
    let col1 = _mm256_add_epi32(cx1, _mm256_add_epi32(cx1, cx1));
    // A pixel's 3 bytes end within the image; the 4-byte read starts at most one byte early,
    // at the image's last 4 bytes, and the shift drops that byte.
    let read = |o: __m256i| {
        let at = _mm256_min_epi32(o, e.last_read);
        let shift = _mm256_slli_epi32::<3>(_mm256_sub_epi32(o, at));
        _mm256_srlv_epi32(_mm256_i32gather_epi32::<1>(e.base, at), shift)
    };
    let mut taps = [
        read(_mm256_add_epi32(row0, col0)),
        read(_mm256_add_epi32(row0, col1)),
        read(_mm256_add_epi32(row1, col0)),
        read(_mm256_add_epi32(row1, col1)),
    ];
    if e.zero_border {
        // Inside where clamping changed nothing.
        let (in_x0, in_x1) = (_mm256_cmpeq_epi32(cx0, sx), _mm256_cmpeq_epi32(cx1, x1));
        let (in_y0, in_y1) = (_mm256_cmpeq_epi32(cy0, sy), _mm256_cmpeq_epi32(cy1, y1));
        taps[0] = _mm256_and_si256(taps[0], _mm256_and_si256(in_x0, in_y0));
        taps[1] = _mm256_and_si256(taps[1], _mm256_and_si256(in_x1, in_y0));
        taps[2] = _mm256_and_si256(taps[2], _mm256_and_si256(in_x0, in_y1));
        taps[3] = _mm256_and_si256(taps[3], _mm256_and_si256(in_x1, in_y1));
    }
    taps
}

/// [`super::sample_tensor`] with AVX2.
///
/// # Safety
/// [`usable`] returned true for `image`.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn sample_tensor<const BGR: bool>(
    image: ImageView<'_>,
    map: &CropMapping,
    spec: &TensorSpec,
    out: &mut [f32],
) {
    let table = spec.value_table();
    let border = spec.border;
    let chan = channels::<BGR>();
    let tw = spec.width as usize;
    // Interior: 0 <= sx <= w - 2 and 0 <= sy <= h - 2 (`usable`: w, h >= 2), unsigned.
    let x_last = _mm256_set1_epi32(image.width as i32 - 2);
    let y_last = _mm256_set1_epi32(image.height as i32 - 2);
    let frac_mask = _mm256_set1_epi32(INTER_TAB_SIZE - 1);
    let one = _mm256_set1_epi32(INTER_TAB_SIZE);
    let half = _mm256_set1_epi32(512);
    let two = _mm256_set1_epi32(2);
    // Each tap's channel k is byte k of its lane: pairs (tap x, tap x + 1) as i16.
    let low = [selector(0, false), selector(1, false), selector(2, false)];
    let high = [selector(0, true), selector(1, true), selector(2, true)];
    let edges = Edges::new(image, border);
    let (base, stride) = (edges.base, edges.stride);
    // The table's own arithmetic (`level * scale + offset` in f32, one rounding each): the same
    // floats as a table lookup, without gathers.
    let (scale, offset) = spec.value_scale();
    let (scale, offset) = (_mm256_set1_ps(scale), _mm256_set1_ps(offset));
    let lane_u = _mm256_set_pd(3.0, 2.0, 1.0, 0.0);
    let mut values = [[0.0f32; 8]; 3];
    for (v, out_row) in out.chunks_exact_mut(tw * 3).enumerate() {
        let row = row_start(map, v);
        let groups = tw / 8;
        for g in 0..groups {
            let u0 = _mm256_add_pd(lane_u, _mm256_set1_pd((g * 8) as f64));
            let u1 = _mm256_add_pd(u0, _mm256_set1_pd(4.0));
            let xi = _mm256_set_m128i(fixed_point4(row[0], map.du[0], u1), fixed_point4(row[0], map.du[0], u0));
            let yi = _mm256_set_m128i(fixed_point4(row[1], map.du[1], u1), fixed_point4(row[1], map.du[1], u0));
            let sx = _mm256_srai_epi32::<{ INTER_BITS as i32 }>(xi);
            let sy = _mm256_srai_epi32::<{ INTER_BITS as i32 }>(yi);
            let inside = _mm256_and_si256(
                _mm256_cmpeq_epi32(_mm256_min_epu32(sx, x_last), sx),
                _mm256_cmpeq_epi32(_mm256_min_epu32(sy, y_last), sy),
            );
            let out_group = &mut out_row[g * 24..g * 24 + 24];
            let taps = if _mm256_movemask_epi8(inside) == -1 {
                // Every lane is interior: its taps' bytes lie at most (h - 1) * stride + 3 * w
                // into the image (within `data`, by `ImageView::new`) and below i32::MAX
                // (`usable`). Tap (x + 1) is read two bytes on, its channels one byte up (a
                // 4-byte read at the last pixel itself would pass the image's end).
                let o0 =
                    _mm256_add_epi32(_mm256_mullo_epi32(sy, stride), _mm256_add_epi32(sx, _mm256_add_epi32(sx, sx)));
                let o1 = _mm256_add_epi32(o0, stride);
                [
                    _mm256_i32gather_epi32::<1>(base, o0),
                    _mm256_srli_epi32::<8>(_mm256_i32gather_epi32::<1>(base, _mm256_add_epi32(o0, two))),
                    _mm256_i32gather_epi32::<1>(base, o1),
                    _mm256_srli_epi32::<8>(_mm256_i32gather_epi32::<1>(base, _mm256_add_epi32(o1, two))),
                ]
            } else {
                border_taps(&edges, sx, sy)
            };
            let [t00, t01, t10, t11] = taps;
            let fx = _mm256_and_si256(xi, frac_mask);
            let fy = _mm256_and_si256(yi, frac_mask);
            let (gx, gy) = (_mm256_sub_epi32(one, fx), _mm256_sub_epi32(one, fy));
            // Weights <= 1024 each: the i16 products are exact and the upper halves stay zero.
            let w00 = _mm256_mullo_epi16(gx, gy);
            let w01 = _mm256_mullo_epi16(fx, gy);
            let w10 = _mm256_mullo_epi16(gx, fy);
            let w11 = _mm256_mullo_epi16(fx, fy);
            let w_top = _mm256_or_si256(w00, _mm256_slli_epi32::<16>(w01));
            let w_bottom = _mm256_or_si256(w10, _mm256_slli_epi32::<16>(w11));
            for k in 0..3 {
                let top = _mm256_or_si256(_mm256_shuffle_epi8(t00, low[k]), _mm256_shuffle_epi8(t01, high[k]));
                let bottom = _mm256_or_si256(_mm256_shuffle_epi8(t10, low[k]), _mm256_shuffle_epi8(t11, high[k]));
                let sum = _mm256_add_epi32(_mm256_madd_epi16(top, w_top), _mm256_madd_epi16(bottom, w_bottom));
                let level = _mm256_srli_epi32::<10>(_mm256_add_epi32(sum, half));
                let value = _mm256_add_ps(_mm256_mul_ps(_mm256_cvtepi32_ps(level), scale), offset);
                _mm256_storeu_ps(values[k].as_mut_ptr(), value);
            }
            for (p, px) in out_group.chunks_exact_mut(3).enumerate() {
                px[0] = values[chan[0]][p];
                px[1] = values[chan[1]][p];
                px[2] = values[chan[2]][p];
            }
        }
        for (u, px) in out_row.chunks_exact_mut(3).enumerate().skip(groups * 8) {
            let (xi, yi) = fixed_position(map, row, u);
            sample_pixel::<BGR>(image, border, &table, xi, yi, px);
        }
    }
}
