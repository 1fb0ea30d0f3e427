//! Multi-scale zero-mean normalised cross-correlation (NCC) template matching, the seed
//! paper's way of finding the gauge's scale region (its eq. 7):
//!
//! ```text
//!            sum (I - Ī)(T - T̄)
//! ncc = ---------------------------------
//!       sqrt(sum (I - Ī)^2 sum (T - T̄)^2)
//! ```
//!
//! over the window of the search image `I` under the template `T`. With a mask the sums are
//! weighted by the mask (`mask / 255`), the means `Ī` and `T̄` too, so only the pixels
//! inside the mask (say, inside the dial) count. A window or template with no variance
//! scores 0.
//!
//! [`match_template`] resizes the template by each of `NccOptions::scales`, slides it over
//! the search image at `coarse_stride_px`, refines each scale's best at stride 1 within
//! `refine_radius_px` (following the peak if it lies on the window's border), tries the
//! `refine_scale_factors` around the best scale the same way, and places the peak to
//! sub-pixel precision by a quadratic fit of the 3 x 3 scores around it.
//!
//! The fast path ([`ncc_map`]) takes the window sums of `I` and `I^2` from integral images
//! (O(1) per position) when the template has no mask; with a mask it takes them from
//! row-wise prefix sums over the mask's runs of equal weight (O(runs) per position: about 5
//! runs per row for an anti-aliased disc, so O(template height), not O(area); an arbitrary
//! mask of scattered weights degrades to O(area)). The cross term `sum(I * T')` with the
//! weighted zero-mean template `T' = m (T - T̄)` is a dot product per template row over
//! contiguous memory, skipping each row's zero-weight ends. [`ncc_plain`] and [`ncc_at`]
//! compute the same scores directly and are the test oracle.
//!
//! The cross terms by FFT (a radix-2 2-D transform written for the purpose, 7-9 ms for
//! 1024 x 512 on one core; the image once, two templates per transform) were measured and
//! left out: for a 768 x 432 search and a 348 px template at the five scales, one core,
//! 148 ms against 154 ms direct with a disc mask and 117 ms against 140 ms without. Direct
//! dot products at stride 4 run near the SIMD peak, and the rest of the work (resizing,
//! window sums, the stride-1 refinement) is the same either way.
//!
//! Positions are the window's top-left pixel `(x, y)`: the window covers the continuous
//! rectangle `[x, x + w) x [y, y + h)` of the search image.
//!
//! ```
//! use gaugebot_read::gray::GrayF32;
//! use gaugebot_read::ncc::{match_template, NccOptions};
//! let search = GrayF32::from_fn(64, 48, |x, y| {
//!     image::Luma([(((x as f32 - 30.0).powi(2) + (y as f32 - 20.0).powi(2)) / 400.0).min(1.0)])
//! });
//! let template = image::imageops::crop_imm(&search, 20, 10, 20, 20).to_image();
//! let options = NccOptions {
//!     scales: vec![1.0],
//!     refine_scale_factors: Vec::new(),
//!     ..Default::default()
//! };
//! let m = match_template(&search, &template, None, &options).unwrap();
//! assert!((m.x_px - 20.0).abs() < 0.1 && (m.y_px - 10.0).abs() < 0.1 && m.score > 0.999);
//! ```

use image::GrayImage;
use rayon::prelude::*;
use std::sync::OnceLock;

use crate::filter::{resize_to, resized_len, weights_from_mask};
use crate::gray::GrayF32;

/// A window (or template) whose weighted sum of squared deviations is at most this per
/// unit of weight is flat: its NCC is undefined and scored 0.
const FLAT_VARIANCE: f64 = 1e-10;

/// Options of [`match_template`].
#[derive(Debug, Clone, PartialEq)]
pub struct NccOptions {
    /// Factors the template is resized by for the coarse search.
    pub scales: Vec<f64>,
    /// Step between the coarse search positions, pixels.
    pub coarse_stride_px: u32,
    /// Half-width of the stride-1 refinement around the coarse best, pixels.
    pub refine_radius_px: u32,
    /// Extra factors, relative to the best coarse scale, tried in the stride-1 refinement;
    /// empty for exactly the paper's method.
    pub refine_scale_factors: Vec<f64>,
}

impl Default for NccOptions {
    /// The paper's scales 0.8 to 1.2 in steps of 0.1, stride 4 and refinement within 2 px
    /// (half the stride: the window follows a peak found on its border, so a wider one only
    /// costs time; 4 px read the 120 simulated views of the three paper types identically,
    /// for 3 times the refinement's work), plus refinement at 0.95, 0.975, 1.025 and 1.05
    /// times the best scale: on simulated
    /// zoomed views whose true scale falls between two coarse ones (5 % off), the finer
    /// scales cut the window-centre error from 5-11 px to under 2.5 px, for about 10 % more
    /// time.
    fn default() -> Self {
        NccOptions {
            scales: vec![0.8, 0.9, 1.0, 1.1, 1.2],
            coarse_stride_px: 4,
            refine_radius_px: 2,
            refine_scale_factors: vec![0.95, 0.975, 1.025, 1.05],
        }
    }
}

/// The best match of a template in a search image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NccMatch {
    /// Left edge of the matched window in the search image, pixels (sub-pixel).
    pub x_px: f64,
    /// Top edge of the matched window in the search image, pixels (sub-pixel).
    pub y_px: f64,
    /// Width of the resized template (the window), pixels.
    pub width_px: u32,
    /// Height of the resized template (the window), pixels.
    pub height_px: u32,
    /// Factor the template was resized by: `width_px / template width` (the asked scale up
    /// to the rounding of the side).
    pub scale: f64,
    /// NCC at the best stride-1 position, -1..1.
    pub score: f64,
    /// Best coarse score, over all scales, of a position at least half a window away from
    /// the match in x or in y; -1 when there is none. Close to `score` means ambiguous.
    pub second_best: f64,
}

impl NccMatch {
    /// Centre of the matched window, continuous search-image coordinates.
    pub fn center_px(&self) -> [f64; 2] {
        [
            self.x_px + self.width_px as f64 / 2.0,
            self.y_px + self.height_px as f64 / 2.0,
        ]
    }
}

/// NCC scores on a grid of window positions: position `(i, j)` is the window whose
/// top-left pixel is `(i * stride_px, j * stride_px)`.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreMap {
    /// Positions per row.
    pub columns: u32,
    /// Rows of positions.
    pub rows: u32,
    /// Step between positions, pixels.
    pub stride_px: u32,
    /// Scores, row by row, -1..1.
    pub scores: Vec<f32>,
}

impl ScoreMap {
    /// Score at grid position `(i, j)`.
    pub fn get(&self, i: u32, j: u32) -> f32 {
        self.scores[(j * self.columns + i) as usize]
    }

    /// Grid position and score of the maximum (the first one on ties); `None` if empty.
    pub fn argmax(&self) -> Option<(u32, u32, f32)> {
        let (k, &s) = self
            .scores
            .iter()
            .enumerate()
            .reduce(|a, b| if b.1 > a.1 { b } else { a })?;
        Some((k as u32 % self.columns, k as u32 / self.columns, s))
    }
}

/// Mask weights in `[0, 1]` for `template`, all ones without a mask.
fn template_weights(template: &GrayF32, mask: Option<&GrayImage>) -> Vec<f64> {
    match mask {
        Some(m) => {
            assert_eq!(
                m.dimensions(),
                template.dimensions(),
                "mask and template sizes differ"
            );
            m.as_raw().iter().map(|&v| v as f64 / 255.0).collect()
        }
        None => vec![1.0; template.as_raw().len()],
    }
}

/// Zero-mean NCC of the template (weighted by the mask) with the window of `search` at
/// `(x, y)` (its top-left pixel), computed directly in two passes: the oracle of the fast
/// path. Panics if the window does not fit in the search image.
pub fn ncc_at(
    search: &GrayF32,
    template: &GrayF32,
    mask: Option<&GrayImage>,
    x: u32,
    y: u32,
) -> f64 {
    let weights = template_weights(template, mask);
    ncc_at_weighted(search, template, &weights, x, y)
}

fn ncc_at_weighted(search: &GrayF32, template: &GrayF32, weights: &[f64], x: u32, y: u32) -> f64 {
    let (tw, th) = template.dimensions();
    let (sw, sh) = search.dimensions();
    assert!(
        x + tw <= sw && y + th <= sh,
        "window ({x}, {y}) + {tw}x{th} outside the {sw}x{sh} search image"
    );
    let pixel = |u: u32, v: u32| {
        let k = (v * tw + u) as usize;
        (
            weights[k],
            search.get_pixel(x + u, y + v)[0] as f64,
            template.as_raw()[k] as f64,
        )
    };
    let (mut sum_w, mut sum_i, mut sum_t) = (0.0, 0.0, 0.0);
    for v in 0..th {
        for u in 0..tw {
            let (m, i, t) = pixel(u, v);
            sum_w += m;
            sum_i += m * i;
            sum_t += m * t;
        }
    }
    if sum_w <= 0.0 {
        return 0.0;
    }
    let (mean_i, mean_t) = (sum_i / sum_w, sum_t / sum_w);
    let (mut cross, mut var_i, mut var_t) = (0.0, 0.0, 0.0);
    for v in 0..th {
        for u in 0..tw {
            let (m, i, t) = pixel(u, v);
            cross += m * (i - mean_i) * (t - mean_t);
            var_i += m * (i - mean_i) * (i - mean_i);
            var_t += m * (t - mean_t) * (t - mean_t);
        }
    }
    score_from_sums(cross, var_i, var_t, sum_w)
}

/// The NCC from the cross term and the two sums of squared deviations; 0 when either side
/// is flat.
fn score_from_sums(cross: f64, var_i: f64, var_t: f64, sum_w: f64) -> f64 {
    let flat = FLAT_VARIANCE * sum_w;
    if var_i <= flat || var_t <= flat {
        return 0.0;
    }
    (cross / (var_i * var_t).sqrt()).clamp(-1.0, 1.0)
}

/// Number of window positions along an axis at a stride (0 if the template is longer).
fn positions(search_len: u32, template_len: u32, stride: u32) -> u32 {
    if template_len == 0 || template_len > search_len {
        0
    } else {
        (search_len - template_len) / stride.max(1) + 1
    }
}

/// NCC at every window position on a grid of `stride_px`, by [`ncc_at`]: the plain
/// version of [`ncc_map`].
pub fn ncc_plain(
    search: &GrayF32,
    template: &GrayF32,
    mask: Option<&GrayImage>,
    stride_px: u32,
) -> ScoreMap {
    let stride = stride_px.max(1);
    let weights = template_weights(template, mask);
    let columns = positions(search.width(), template.width(), stride);
    let rows = positions(search.height(), template.height(), stride);
    let mut scores = Vec::with_capacity((columns * rows) as usize);
    for j in 0..rows {
        for i in 0..columns {
            scores.push(ncc_at_weighted(search, template, &weights, i * stride, j * stride) as f32);
        }
    }
    ScoreMap {
        columns,
        rows,
        stride_px: stride,
        scores,
    }
}

/// One template row prepared for the fast path.
#[derive(Debug, Clone)]
struct TemplateRow {
    /// First column with a non-zero weight.
    start: usize,
    /// Weighted zero-mean template `m (T - T̄)` over the row's non-zero span.
    values: Vec<f32>,
    /// Runs of equal non-zero weight: `(start, end, weight)`, columns `[start, end)`.
    runs: Vec<(usize, usize, f64)>,
}

/// A template prepared for the fast path: zero-mean, weighted, with its mask's runs.
#[derive(Debug, Clone)]
struct PreparedTemplate {
    width: u32,
    height: u32,
    rows: Vec<TemplateRow>,
    /// Sum of the weights.
    sum_w: f64,
    /// Weighted sum of squared deviations of the template.
    var_t: f64,
    /// Every weight is 1: window sums come from the 2-D integral images.
    unmasked: bool,
}

impl PreparedTemplate {
    fn new(template: &GrayF32, weights: &[f64]) -> PreparedTemplate {
        let (w, h) = template.dimensions();
        let t = template.as_raw();
        let sum_w: f64 = weights.iter().sum();
        let sum_t: f64 = weights.iter().zip(t).map(|(m, &v)| m * v as f64).sum();
        let mean_t = if sum_w > 0.0 { sum_t / sum_w } else { 0.0 };
        let var_t: f64 = weights
            .iter()
            .zip(t)
            .map(|(m, &v)| m * (v as f64 - mean_t).powi(2))
            .sum();
        let unmasked = weights.iter().all(|&m| m == 1.0);
        let rows = (0..h as usize)
            .map(|v| {
                let row_w = &weights[v * w as usize..(v + 1) * w as usize];
                let row_t = &t[v * w as usize..(v + 1) * w as usize];
                let start = row_w.iter().position(|&m| m != 0.0).unwrap_or(0);
                let end = row_w.iter().rposition(|&m| m != 0.0).map_or(0, |e| e + 1);
                let values = (start..end)
                    .map(|u| (row_w[u] * (row_t[u] as f64 - mean_t)) as f32)
                    .collect();
                let mut runs: Vec<(usize, usize, f64)> = Vec::new();
                for (u, &m) in row_w.iter().enumerate().take(end).skip(start) {
                    match runs.last_mut() {
                        Some(run) if run.1 == u && run.2 == m => run.1 = u + 1,
                        _ if m == 0.0 => {}
                        _ => runs.push((u, u + 1, m)),
                    }
                }
                TemplateRow {
                    start,
                    values,
                    runs,
                }
            })
            .collect();
        PreparedTemplate {
            width: w,
            height: h,
            rows,
            sum_w,
            var_t,
            unmasked,
        }
    }
}

/// Prefix sums of the search image and its square: 2-D integral images (for unmasked
/// templates) and per-row prefix sums (for masked ones), in `f64`.
#[derive(Debug, Clone)]
struct SearchSums<'a> {
    image: &'a GrayF32,
    /// `(w + 1) x (h + 1)` integral of I.
    integral: Vec<f64>,
    /// `(w + 1) x (h + 1)` integral of I^2.
    integral_sq: Vec<f64>,
    /// Per row, `w + 1` prefix sums of I.
    row_prefix: Vec<f64>,
    /// Per row, `w + 1` prefix sums of I^2.
    row_prefix_sq: Vec<f64>,
}

impl<'a> SearchSums<'a> {
    fn new(image: &'a GrayF32) -> SearchSums<'a> {
        let (w, h) = image.dimensions();
        let (w, h) = (w as usize, h as usize);
        let data = image.as_raw();
        let stride = w + 1;
        let mut row_prefix = vec![0.0; h * stride];
        let mut row_prefix_sq = vec![0.0; h * stride];
        for y in 0..h {
            let (mut s, mut s2) = (0.0, 0.0);
            for x in 0..w {
                let v = data[y * w + x] as f64;
                s += v;
                s2 += v * v;
                row_prefix[y * stride + x + 1] = s;
                row_prefix_sq[y * stride + x + 1] = s2;
            }
        }
        let mut integral = vec![0.0; (h + 1) * stride];
        let mut integral_sq = vec![0.0; (h + 1) * stride];
        for y in 0..h {
            for x in 0..=w {
                integral[(y + 1) * stride + x] =
                    integral[y * stride + x] + row_prefix[y * stride + x];
                integral_sq[(y + 1) * stride + x] =
                    integral_sq[y * stride + x] + row_prefix_sq[y * stride + x];
            }
        }
        SearchSums {
            image,
            integral,
            integral_sq,
            row_prefix,
            row_prefix_sq,
        }
    }

    /// Weighted sums of I and I^2 over the window at `(x, y)`.
    fn window_sums(&self, t: &PreparedTemplate, x: usize, y: usize) -> (f64, f64) {
        let stride = self.image.width() as usize + 1;
        if t.unmasked {
            let (tw, th) = (t.width as usize, t.height as usize);
            let rect = |a: &[f64]| {
                a[(y + th) * stride + x + tw] - a[y * stride + x + tw] - a[(y + th) * stride + x]
                    + a[y * stride + x]
            };
            (rect(&self.integral), rect(&self.integral_sq))
        } else {
            let (mut s, mut s2) = (0.0, 0.0);
            for (v, row) in t.rows.iter().enumerate() {
                let base = (y + v) * stride + x;
                let p = &self.row_prefix[base..];
                let p2 = &self.row_prefix_sq[base..];
                for &(a, b, m) in &row.runs {
                    s += m * (p[b] - p[a]);
                    s2 += m * (p2[b] - p2[a]);
                }
            }
            (s, s2)
        }
    }

    /// The NCC from the cross term and the window sums at `(x, y)`.
    fn score_with_cross(&self, t: &PreparedTemplate, cross: f64, x: usize, y: usize) -> f64 {
        let (sum_i, sum_sq) = self.window_sums(t, x, y);
        self.score_from(t, cross, sum_i, sum_sq)
    }

    /// [`SearchSums::window_sums`] for the row of windows at `y`, `x = i * stride` for
    /// `i < columns`: template rows and runs outside, positions inside, so each image row's
    /// prefix sums are read from the L1 cache.
    fn window_sums_row(
        &self,
        t: &PreparedTemplate,
        y: usize,
        stride: usize,
        columns: usize,
    ) -> (Vec<f64>, Vec<f64>) {
        if t.unmasked {
            return (0..columns)
                .map(|i| self.window_sums(t, i * stride, y))
                .unzip();
        }
        let row_len = self.image.width() as usize + 1;
        let mut s = vec![0.0; columns];
        let mut s2 = vec![0.0; columns];
        for (v, row) in t.rows.iter().enumerate() {
            let p = &self.row_prefix[(y + v) * row_len..][..row_len];
            let p2 = &self.row_prefix_sq[(y + v) * row_len..][..row_len];
            for &(a, b, m) in &row.runs {
                for (i, (s, s2)) in s.iter_mut().zip(s2.iter_mut()).enumerate() {
                    let x = i * stride;
                    *s += m * (p[x + b] - p[x + a]);
                    *s2 += m * (p2[x + b] - p2[x + a]);
                }
            }
        }
        (s, s2)
    }

    /// The NCC from the cross term and the window sums.
    fn score_from(&self, t: &PreparedTemplate, cross: f64, sum_i: f64, sum_sq: f64) -> f64 {
        let var_i = sum_sq - sum_i * sum_i / t.sum_w.max(f64::MIN_POSITIVE);
        score_from_sums(cross, var_i, t.var_t, t.sum_w)
    }

    /// NCC of the prepared template at window `(x, y)`.
    fn score_at(&self, t: &PreparedTemplate, x: usize, y: usize) -> f64 {
        let w = self.image.width() as usize;
        let data = self.image.as_raw();
        let cross = crate::simd::vectorized(
            #[inline(always)]
            || {
                let mut cross = 0.0f64;
                for (v, row) in t.rows.iter().enumerate() {
                    let start = (y + v) * w + x + row.start;
                    cross += dot(&data[start..start + row.values.len()], &row.values) as f64;
                }
                cross
            },
        );
        self.score_with_cross(t, cross, x, y)
    }

    /// Scores on a grid of `stride` positions; rows of positions in parallel. Within a row
    /// of positions the template row is the outer loop, so one template row and one image
    /// row serve every position from the L1 cache.
    fn map(&self, t: &PreparedTemplate, stride: u32) -> ScoreMap {
        let stride = stride.max(1);
        let columns = positions(self.image.width(), t.width, stride);
        let rows = positions(self.image.height(), t.height, stride);
        let mut scores = vec![0.0f32; (columns * rows) as usize];
        let w = self.image.width() as usize;
        let data = self.image.as_raw();
        if columns > 0 {
            scores
                .par_chunks_mut(columns as usize)
                .enumerate()
                .for_each(|(j, out)| {
                    let y = j * stride as usize;
                    let mut cross = vec![0.0f64; out.len()];
                    crate::simd::vectorized(
                        #[inline(always)]
                        || {
                            for (v, row) in t.rows.iter().enumerate() {
                                let image_row = &data[(y + v) * w + row.start..];
                                for (i, c) in cross.iter_mut().enumerate() {
                                    let x = i * stride as usize;
                                    *c += dot(&image_row[x..x + row.values.len()], &row.values)
                                        as f64;
                                }
                            }
                        },
                    );
                    let (sums, sums_sq) = self.window_sums_row(t, y, stride as usize, out.len());
                    for (i, (s, c)) in out.iter_mut().zip(&cross).enumerate() {
                        *s = self.score_from(t, *c, sums[i], sums_sq[i]) as f32;
                    }
                });
        }
        ScoreMap {
            columns,
            rows,
            stride_px: stride,
            scores,
        }
    }
}

/// Lanes of the dot product's accumulators, so the compiler can vectorise the sum.
const DOT_LANES: usize = 8;

/// Dot product of two equally long slices. Eight lanes of separate products and sums, no
/// fused multiply-add: the same result in SSE2 and in one AVX2 register.
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; DOT_LANES];
    let ca = a.chunks_exact(DOT_LANES);
    let cb = b.chunks_exact(DOT_LANES);
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..DOT_LANES {
            acc[k] += x[k] * y[k];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// NCC at every window position on a grid of `stride_px`: the fast path (see the module
/// docs), equal to [`ncc_plain`] up to rounding.
pub fn ncc_map(
    search: &GrayF32,
    template: &GrayF32,
    mask: Option<&GrayImage>,
    stride_px: u32,
) -> ScoreMap {
    let weights = template_weights(template, mask);
    let prepared = PreparedTemplate::new(template, &weights);
    SearchSums::new(search).map(&prepared, stride_px)
}

/// Offset of the maximum of the quadratic fitted to 3 x 3 scores (`scores[row][column]`,
/// the centre being the discrete maximum), each coordinate in `[-0.5, 0.5]`: the 2-D
/// least-squares quadratic when it has a maximum there, else per-axis parabolas.
pub fn subpixel_peak(scores: [[f64; 3]; 3]) -> [f64; 2] {
    let s = |dx: i32, dy: i32| scores[(dy + 1) as usize][(dx + 1) as usize];
    // Least-squares quadratic a + b x + c y + d x^2 + e x y + f y^2 over the 3 x 3 grid.
    let (mut b, mut c, mut d, mut e, mut f) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for dy in -1..=1 {
        for dx in -1..=1 {
            let v = s(dx, dy);
            b += dx as f64 * v / 6.0;
            c += dy as f64 * v / 6.0;
            e += (dx * dy) as f64 * v / 4.0;
        }
    }
    for dy in -1..=1 {
        for dx in -1..=1 {
            let v = s(dx, dy);
            d += ((dx * dx) as f64 - 2.0 / 3.0) * v / 2.0;
            f += ((dy * dy) as f64 - 2.0 / 3.0) * v / 2.0;
        }
    }
    let det = 4.0 * d * f - e * e;
    if d < 0.0 && det > 0.0 {
        let ox = (-2.0 * f * b + e * c) / det;
        let oy = (-2.0 * d * c + e * b) / det;
        if ox.abs() <= 0.5 && oy.abs() <= 0.5 {
            return [ox, oy];
        }
    }
    let parabola = |m: f64, z: f64, p: f64| {
        let curvature = m - 2.0 * z + p;
        if curvature < 0.0 {
            (0.5 * (m - p) / curvature).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    [
        parabola(s(-1, 0), s(0, 0), s(1, 0)),
        parabola(s(0, -1), s(0, 0), s(0, 1)),
    ]
}

/// A template resized by `scale` with its weights, prepared.
fn scaled_template(template: &GrayF32, weights: &GrayF32, scale: f64) -> PreparedTemplate {
    let (w, h) = template.dimensions();
    let (sw, sh) = (resized_len(w, scale), resized_len(h, scale));
    let t = resize_to(template, sw, sh);
    let m: Vec<f64> = resize_to(weights, sw, sh)
        .as_raw()
        .iter()
        .map(|&v| {
            // Resampling keeps exact 0 and 1 where the mask is flat; snap rounding noise.
            let v = v.clamp(0.0, 1.0) as f64;
            if v > 1.0 - 1e-6 {
                1.0
            } else if v < 1e-6 {
                0.0
            } else {
                v
            }
        })
        .collect();
    PreparedTemplate::new(&t, &m)
}

/// Finds `template` (weighted by `mask`, same size, if given) in `search` by multi-scale
/// zero-mean NCC; `None` when the template fits the search image at no scale or has no
/// variance. To search many images for one template, prepare it once with
/// [`NccTemplate::new`].
pub fn match_template(
    search: &GrayF32,
    template: &GrayF32,
    mask: Option<&GrayImage>,
    options: &NccOptions,
) -> Option<NccMatch> {
    NccTemplate::new(template, mask, options).find(search, options)
}

/// A template with its weights and its coarse scales ([`NccOptions::scales`]) resized and
/// prepared, for searching many images: only the finer scales around each image's best
/// are made per search.
#[derive(Debug, Clone)]
pub struct NccTemplate {
    template: GrayF32,
    weights: GrayF32,
    /// The options' coarse scales, each prepared.
    coarse: Vec<PreparedTemplate>,
    /// The scales `coarse` was made for.
    scales: Vec<f64>,
    /// Per coarse scale, the finer scales around it, made the first time a search needs
    /// them (with the factors they were made for): resizing them for every image took as
    /// long as a tenth of the reading.
    finer: Vec<OnceLock<(Vec<f64>, Vec<PreparedTemplate>)>>,
}

impl NccTemplate {
    /// Prepares `template` (weighted by `mask`, same size, if given) at `options.scales`.
    ///
    /// Panics if `mask` differs in size from `template`.
    pub fn new(template: &GrayF32, mask: Option<&GrayImage>, options: &NccOptions) -> Self {
        let weights = match mask {
            Some(m) => {
                assert_eq!(
                    m.dimensions(),
                    template.dimensions(),
                    "mask and template sizes differ"
                );
                weights_from_mask(m)
            }
            None => GrayF32::from_pixel(template.width(), template.height(), image::Luma([1.0])),
        };
        let coarse = options
            .scales
            .iter()
            .map(|&s| scaled_template(template, &weights, s))
            .collect();
        NccTemplate {
            template: template.clone(),
            weights,
            coarse,
            scales: options.scales.clone(),
            finer: options.scales.iter().map(|_| OnceLock::new()).collect(),
        }
    }

    /// The template's size, pixels.
    pub fn dimensions(&self) -> (u32, u32) {
        self.template.dimensions()
    }

    /// The best match in `search` (see [`match_template`]). The coarse scales are those the
    /// template was prepared with; `options` gives the rest.
    pub fn find(&self, search: &GrayF32, options: &NccOptions) -> Option<NccMatch> {
        debug_assert_eq!(self.scales, options.scales, "prepared for other scales");
        find_prepared(self, search, options)
    }
}

fn find_prepared(
    prepared: &NccTemplate,
    search: &GrayF32,
    options: &NccOptions,
) -> Option<NccMatch> {
    let (template, weights) = (&prepared.template, &prepared.weights);
    let sums = SearchSums::new(search);
    let stride = options.coarse_stride_px.max(1);
    // Coarse: every scale at the coarse stride.
    let coarse: Vec<(usize, &PreparedTemplate, ScoreMap)> = prepared
        .coarse
        .iter()
        .enumerate()
        .filter(|(_, t)| fits(t, search))
        .map(|(k, t)| {
            let map = sums.map(t, stride);
            (k, t, map)
        })
        .collect();
    // Refine every scale's coarse best at stride 1 (a coarse grid can favour the wrong
    // scale by sampling its sharper peak off-centre), then try the finer scales around the
    // best, centred on the same window centre.
    let radius = options.refine_radius_px;
    let (mut k_best, mut x, mut y, mut score) = coarse
        .iter()
        .enumerate()
        .filter_map(|(k, (_, t, map))| {
            let (i, j, _) = map.argmax()?;
            let start = [(i * stride) as i64, (j * stride) as i64];
            let (x, y, s) = refine_near(&sums, t, start, radius)?;
            Some((k, x, y, s))
        })
        .reduce(|a, b| if b.3 > a.3 { b } else { a })?;
    let (best_index, best_t) = (coarse[k_best].0, coarse[k_best].1);
    let made_finer = || {
        let best_scale = template_scale(best_t, template);
        options
            .refine_scale_factors
            .iter()
            .map(|f| scaled_template(template, weights, best_scale * f))
            .collect::<Vec<_>>()
    };
    let cached = prepared.finer[best_index]
        .get_or_init(|| (options.refine_scale_factors.clone(), made_finer()));
    let fresh;
    let finer_all: &[PreparedTemplate] = if cached.0 == options.refine_scale_factors {
        &cached.1
    } else {
        fresh = made_finer();
        &fresh
    };
    let finer: Vec<&PreparedTemplate> = finer_all.iter().filter(|f| fits(f, search)).collect();
    let (x1, y1, w1, h1) = (
        x as i64,
        y as i64,
        best_t.width as i64,
        best_t.height as i64,
    );
    // `k_best` indexes `coarse`, or is `coarse.len() + k` for `finer[k]`.
    for (k, f) in finer.iter().enumerate() {
        let start = [
            x1 + (w1 - f.width as i64) / 2,
            y1 + (h1 - f.height as i64) / 2,
        ];
        if let Some((fx, fy, fs)) = refine_near(&sums, f, start, radius)
            && fs > score
        {
            (k_best, x, y, score) = (coarse.len() + k, fx, fy, fs);
        }
    }
    let t = if k_best < coarse.len() {
        coarse[k_best].1
    } else {
        finer[k_best - coarse.len()]
    };

    // Sub-pixel peak from the 3 x 3 stride-1 scores (where all of them exist).
    let max_x = search.width() - t.width;
    let max_y = search.height() - t.height;
    let offset = if x >= 1 && y >= 1 && x < max_x && y < max_y {
        let mut grid = [[0.0; 3]; 3];
        for (dy, row) in grid.iter_mut().enumerate() {
            for (dx, v) in row.iter_mut().enumerate() {
                *v = sums.score_at(t, x as usize + dx - 1, y as usize + dy - 1);
            }
        }
        subpixel_peak(grid)
    } else {
        [0.0, 0.0]
    };

    // Second best: the best coarse score, at any scale, of a window whose centre is at
    // least half a window from the match's centre in x or in y.
    let (half_w, half_h) = (t.width as f64 / 2.0, t.height as f64 / 2.0);
    let center = [x as f64 + half_w, y as f64 + half_h];
    let second_best = coarse
        .iter()
        .flat_map(|(_, ct, map)| {
            let (cw, ch) = (ct.width as f64 / 2.0, ct.height as f64 / 2.0);
            (0..map.rows).flat_map(move |j| {
                (0..map.columns).map(move |i| {
                    let c = [(i * stride) as f64 + cw, (j * stride) as f64 + ch];
                    (c, map.get(i, j))
                })
            })
        })
        .filter(|&(c, _)| (c[0] - center[0]).abs() >= half_w || (c[1] - center[1]).abs() >= half_h)
        .map(|(_, s)| s as f64)
        .fold(-1.0f64, f64::max);
    Some(NccMatch {
        x_px: x as f64 + offset[0],
        y_px: y as f64 + offset[1],
        width_px: t.width,
        height_px: t.height,
        scale: template_scale(t, template),
        score,
        second_best,
    })
}

/// Whether a prepared template has variance and fits in the search image.
fn fits(t: &PreparedTemplate, search: &GrayF32) -> bool {
    t.var_t > FLAT_VARIANCE * t.sum_w && t.width <= search.width() && t.height <= search.height()
}

/// Most re-centrings of [`refine_near`]'s window: enough to climb from a coarse best at a
/// neighbouring scale (several strides away) to the peak.
const MAX_REFINE_STEPS: usize = 8;

/// The best stride-1 position within `radius` of `start` (clipped to the image), with its
/// score; when the best is on the window's border, the window moves there and the search
/// repeats (at most [`MAX_REFINE_STEPS`] times). Ties go to the first in row order.
fn refine_near(
    sums: &SearchSums,
    t: &PreparedTemplate,
    start: [i64; 2],
    radius: u32,
) -> Option<(u32, u32, f64)> {
    let r = radius as i64;
    let max_x = (sums.image.width() - t.width) as i64;
    let max_y = (sums.image.height() - t.height) as i64;
    let mut center = [start[0].clamp(0, max_x), start[1].clamp(0, max_y)];
    let mut best = None;
    for _ in 0..MAX_REFINE_STEPS {
        let candidates: Vec<(u32, u32)> = (center[1] - r..=center[1] + r)
            .filter(|y| (0..=max_y).contains(y))
            .flat_map(|y| {
                (center[0] - r..=center[0] + r)
                    .filter(|x| (0..=max_x).contains(x))
                    .map(move |x| (x as u32, y as u32))
            })
            .collect();
        let found = candidates
            .par_iter()
            .map(|&(x, y)| (x, y, sums.score_at(t, x as usize, y as usize)))
            .reduce_with(|a, b| {
                if b.2 > a.2 || (b.2 == a.2 && (b.1, b.0) < (a.1, a.0)) {
                    b
                } else {
                    a
                }
            })?;
        best = Some(found);
        let (x, y) = (found.0 as i64, found.1 as i64);
        let on_border = |v: i64, c: i64, max: i64| (v == c - r && v > 0) || (v == c + r && v < max);
        if r == 0 || !(on_border(x, center[0], max_x) || on_border(y, center[1], max_y)) {
            break;
        }
        center = [x, y];
    }
    best
}

/// The factor a prepared template was resized by (its width over the original's).
fn template_scale(t: &PreparedTemplate, template: &GrayF32) -> f64 {
    t.width as f64 / template.width() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::test_support::timed;
    use image::Luma;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngSeed};

    fn config() -> Config {
        Config {
            cases: 64,
            rng_seed: RngSeed::Fixed(0x6e63_6300),
            failure_persistence: None,
            ..Config::default()
        }
    }

    /// A search image, a template and an optional mask, with random values.
    fn case() -> impl Strategy<Value = (GrayF32, GrayF32, Option<GrayImage>, u32)> {
        (6u32..20, 6u32..20, 1u32..7, 1u32..7, 0u8..3, 1u32..4).prop_flat_map(
            |(sw, sh, tw, th, mask_kind, stride)| {
                let (tw, th) = (tw.min(sw), th.min(sh));
                (
                    proptest::collection::vec(0.0f32..1.0, (sw * sh) as usize),
                    proptest::collection::vec(0.0f32..1.0, (tw * th) as usize),
                    proptest::collection::vec(0u8..=255, (tw * th) as usize),
                )
                    .prop_map(move |(s, t, m)| {
                        let search = GrayF32::from_raw(sw, sh, s).unwrap();
                        let template = GrayF32::from_raw(tw, th, t).unwrap();
                        let mask = match mask_kind {
                            0 => None,
                            // Binary: runs of 0 and 255.
                            1 => Some(
                                GrayImage::from_raw(
                                    tw,
                                    th,
                                    m.iter().map(|&v| if v > 100 { 255 } else { 0 }).collect(),
                                )
                                .unwrap(),
                            ),
                            _ => Some(GrayImage::from_raw(tw, th, m).unwrap()),
                        };
                        (search, template, mask, stride)
                    })
            },
        )
    }

    proptest! {
        #![proptest_config(config())]
        #[test]
        fn fast_map_equals_the_plain_oracle((search, template, mask, stride) in case()) {
            let plain = ncc_plain(&search, &template, mask.as_ref(), stride);
            let fast = ncc_map(&search, &template, mask.as_ref(), stride);
            prop_assert_eq!((fast.columns, fast.rows), (plain.columns, plain.rows));
            for (a, b) in fast.scores.iter().zip(&plain.scores) {
                prop_assert!((a - b).abs() < 1e-4, "{} vs {}", a, b);
                prop_assert!((-1.0..=1.0).contains(a));
            }
        }
    }

    /// A smooth test pattern with structure at several scales.
    fn pattern(w: u32, h: u32, shift: [f64; 2]) -> GrayF32 {
        GrayF32::from_fn(w, h, |x, y| {
            let (u, v) = (x as f64 + 0.5 - shift[0], y as f64 + 0.5 - shift[1]);
            let value = 0.5
                + 0.2 * (u * 0.21).sin() * (v * 0.17).cos()
                + 0.15 * ((u + 2.0 * v) * 0.05).sin()
                + 0.1 * ((u * u + v * v).sqrt() * 0.3).cos();
            Luma([value as f32])
        })
    }

    #[test]
    fn finds_a_shifted_crop_to_sub_pixel_precision() {
        // The template is the pattern at the origin; the search image holds it shifted by a
        // fractional offset.
        let shift = [37.3, 21.6];
        let search = pattern(120, 90, shift);
        let template = pattern(40, 36, [0.0, 0.0]);
        let options = NccOptions {
            scales: vec![1.0],
            refine_scale_factors: Vec::new(),
            ..Default::default()
        };
        let m = match_template(&search, &template, None, &options).unwrap();
        // The 3 x 3 quadratic fit leaves up to about 0.2 px of bias (the score surface is
        // not quadratic over +-1 px).
        assert!(
            (m.x_px - shift[0]).abs() < 0.25 && (m.y_px - shift[1]).abs() < 0.25,
            "{m:?}"
        );
        assert!(m.score > 0.99 && m.second_best < m.score, "{m:?}");
        assert_eq!((m.width_px, m.height_px, m.scale), (40, 36, 1.0));
    }

    #[test]
    fn finds_the_scale_of_a_masked_disc_template() {
        // A disc-masked template matched against the same pattern drawn 1.1 times larger.
        let big = GrayF32::from_fn(160, 120, |x, y| {
            let p = pattern(
                1,
                1,
                [-(x as f64 + 0.5) / 1.1 + 0.5, -(y as f64 + 0.5) / 1.1 + 0.5],
            );
            *p.get_pixel(0, 0)
        });
        // Template: the pattern over [20, 70) x [15, 65) in unscaled units.
        let template = pattern(50, 50, [-20.0, -15.0]);
        let mask = GrayImage::from_fn(50, 50, |x, y| {
            let d = (x as f64 + 0.5 - 25.0).hypot(y as f64 + 0.5 - 25.0);
            Luma([((25.0 - d).clamp(0.0, 1.0) * 255.0) as u8])
        });
        let m = match_template(&big, &template, Some(&mask), &NccOptions::default()).unwrap();
        assert!((m.scale - 1.1).abs() < 1e-9, "{m:?}");
        // The template's centre (45, 40) lands at 1.1 times that.
        let c = m.center_px();
        assert!(
            (c[0] - 49.5).abs() < 0.5 && (c[1] - 44.0).abs() < 0.5,
            "{m:?} {c:?}"
        );
        assert!(m.score > 0.98, "{m:?}");
    }

    #[test]
    fn no_match_for_flat_or_oversized_templates() {
        let search = pattern(30, 30, [0.0, 0.0]);
        let flat = GrayF32::from_pixel(8, 8, Luma([0.5]));
        assert!(match_template(&search, &flat, None, &NccOptions::default()).is_none());
        let big = pattern(40, 20, [0.0, 0.0]);
        let options = NccOptions {
            scales: vec![1.0],
            ..Default::default()
        };
        assert!(match_template(&search, &big, None, &options).is_none());
        let empty = GrayImage::new(8, 8);
        let t = pattern(8, 8, [3.0, 3.0]);
        assert!(match_template(&search, &t, Some(&empty), &NccOptions::default()).is_none());
    }

    #[test]
    fn subpixel_peak_of_a_sampled_quadratic() {
        let peak = [0.3, -0.2];
        let mut grid = [[0.0; 3]; 3];
        for (j, row) in grid.iter_mut().enumerate() {
            for (i, v) in row.iter_mut().enumerate() {
                let (dx, dy) = (i as f64 - 1.0 - peak[0], j as f64 - 1.0 - peak[1]);
                *v = 1.0 - 0.3 * dx * dx - 0.2 * dy * dy - 0.05 * dx * dy;
            }
        }
        let p = subpixel_peak(grid);
        assert!(
            (p[0] - peak[0]).abs() < 1e-9 && (p[1] - peak[1]).abs() < 1e-9,
            "{p:?}"
        );
        assert_eq!(subpixel_peak([[1.0; 3]; 3]), [0.0, 0.0]);
    }

    fn sim_frame(seed: u64) -> (gaugebot_sim::Frame, gaugebot_gauge::GaugeSpec) {
        let spec = gaugebot_gauge::builtin("paper-type2").unwrap();
        let request = gaugebot_sim::SceneRequest {
            gauge: gaugebot_sim::GaugeChoice::Spec(Box::new(spec.clone())),
            view: gaugebot_sim::View::Zoomed,
            occlusion: Some(gaugebot_sim::Occlusion::None),
            ..Default::default()
        };
        let frame =
            gaugebot_sim::render_frame(seed, &request, &gaugebot_sim::RenderOptions::default())
                .unwrap();
        (frame, spec)
    }

    /// The colour template of `spec` as grey levels and its alpha as the mask, resized so
    /// the dial has radius `dial_radius_px`.
    fn template_for(spec: &gaugebot_gauge::GaugeSpec, dial_radius_px: f64) -> (GrayF32, GrayImage) {
        use gaugebot_gauge::face::{TemplateKind, render_template};
        let size = 512;
        let rgba = render_template(spec, TemplateKind::Color, size).unwrap();
        let gray = GrayF32::from_fn(size, size, |x, y| {
            let p = rgba.get_pixel(x, y);
            Luma([(0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32) / 255.0])
        });
        let alpha = GrayImage::from_fn(size, size, |x, y| Luma([rgba.get_pixel(x, y)[3]]));
        let template_dial_radius_px =
            spec.dial_diameter_mm / 2.0 * size as f64 / spec.housing_extent_mm();
        let k = dial_radius_px / template_dial_radius_px;
        let gray = crate::filter::resize(&gray, k);
        let mask =
            crate::filter::mask_from_weights(&crate::filter::resize(&weights_from_mask(&alpha), k));
        (gray, mask)
    }

    #[test]
    fn finds_the_gauge_in_simulated_zoomed_views() {
        for seed in [1, 2, 3, 4] {
            let (frame, spec) = sim_frame(seed);
            let truth = &frame.truth.gauges[0];
            let search = crate::gray::gray_from_rgb(&frame.image);
            // A template whose dial is 5 % smaller than the truth: between two coarse scales,
            // found by the finer ones.
            let (template, mask) = template_for(&spec, 0.95 * truth.bbox_px[2] / 2.0);
            let m =
                match_template(&search, &template, Some(&mask), &NccOptions::default()).unwrap();
            let c = m.center_px();
            let error_px = (c[0] - truth.center_px[0]).hypot(c[1] - truth.center_px[1]);
            assert!(
                error_px < 4.0,
                "seed {seed}: {m:?} centre {c:?} truth {:?}",
                truth.center_px
            );
            assert!((m.scale - 1.0 / 0.95).abs() < 0.015, "seed {seed}: {m:?}");
            assert!(
                m.score > 0.8 && m.second_best < m.score - 0.3,
                "seed {seed}: {m:?}"
            );
            // The paper's method alone, with the true scale on its grid.
            if seed == 1 {
                let (template, mask) = template_for(&spec, truth.bbox_px[2] / 2.0 / 1.1);
                let paper = NccOptions {
                    refine_scale_factors: Vec::new(),
                    ..Default::default()
                };
                let m = match_template(&search, &template, Some(&mask), &paper).unwrap();
                let c = m.center_px();
                let error_px = (c[0] - truth.center_px[0]).hypot(c[1] - truth.center_px[1]);
                assert!(
                    error_px < 4.0 && (m.scale - 1.1).abs() < 0.005,
                    "{m:?} {c:?}"
                );
            }
        }
    }

    /// `cargo test --release -p gaugebot-read -- --ignored --nocapture timing`
    #[test]
    #[ignore]
    fn timing_match_template_on_a_zoomed_frame() {
        let (frame, spec) = sim_frame(2);
        let truth = &frame.truth.gauges[0];
        let search = crate::gray::gray_from_rgb(&frame.image);
        let (template, mask) = template_for(&spec, truth.bbox_px[2] / 2.0);
        for (label, mask) in [("masked", Some(&mask)), ("unmasked", None)] {
            let (fastest, median, m) = timed(5, || {
                match_template(&search, &template, mask, &NccOptions::default())
            });
            println!(
                "match_template ({label}, {} threads) {}x{} template on {}x{}: fastest {fastest:.1} ms, median {median:.1} ms, {m:?}",
                rayon::current_num_threads(),
                template.width(),
                template.height(),
                search.width(),
                search.height(),
            );
        }
    }
}
