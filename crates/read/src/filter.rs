//! Small image filters for the reading stages: Gaussian blur, Sobel gradients, grey
//! closing and resizing by a scale factor.
//!
//! Borders replicate the edge pixel. Coordinates are continuous pixel coordinates (pixel
//! `(i, j)` covers `[i, i+1) x [j, j+1)`), so resizing by `s` maps the point `(x, y)` of the
//! input to `(x * s, y * s)` of the output (per axis, with the rounded output size).

use image::{ImageBuffer, Luma};
use rayon::prelude::*;

use crate::gray::GrayF32;

/// Kernel half-width per unit of sigma: 3 sigma keeps 99.7 % of the Gaussian's mass.
const GAUSS_RADIUS_PER_SIGMA: f32 = 3.0;

/// Below this sigma a blur is the identity (the kernel's side taps are below 1e-5).
const MIN_SIGMA_PX: f32 = 0.2;

/// Normalised 1-D Gaussian kernel of standard deviation `sigma_px`, odd length.
pub fn gaussian_kernel(sigma_px: f32) -> Vec<f32> {
    let radius = (GAUSS_RADIUS_PER_SIGMA * sigma_px).ceil().max(1.0) as i32;
    let mut kernel: Vec<f32> = (-radius..=radius)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma_px * sigma_px)).exp())
        .collect();
    let sum: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= sum);
    kernel
}

/// Gaussian blur of standard deviation `sigma_px` (separable, edge pixels replicated).
/// A sigma below 0.2 px returns a copy.
pub fn gaussian_blur(image: &GrayF32, sigma_px: f32) -> GrayF32 {
    if sigma_px.is_nan() || sigma_px < MIN_SIGMA_PX {
        return image.clone();
    }
    let kernel = gaussian_kernel(sigma_px);
    let horizontal = convolve_rows(image, &kernel);
    convolve_columns(&horizontal, &kernel)
}

/// Correlates every row with `kernel` (odd length, centred), replicating edge pixels.
fn convolve_rows(image: &GrayF32, kernel: &[f32]) -> GrayF32 {
    let (w, h) = image.dimensions();
    let (w, h) = (w as usize, h as usize);
    let r = kernel.len() / 2;
    let mut out = vec![0.0f32; w * h];
    if w == 0 {
        return GrayF32::new(0, h as u32);
    }
    let src = image.as_raw();
    out.par_chunks_mut(w).enumerate().for_each(|(y, row_out)| {
        let row = &src[y * w..(y + 1) * w];
        // A padded copy of the row keeps the inner loop free of bounds logic.
        let mut padded = Vec::with_capacity(w + 2 * r);
        padded.extend(std::iter::repeat_n(row[0], r));
        padded.extend_from_slice(row);
        padded.extend(std::iter::repeat_n(row[w - 1], r));
        // One shifted view of the padded row per tap, accumulated in tap order across the
        // row, so that the loop vectorises over x.
        crate::simd::vectorized(
            #[inline(always)]
            || {
                for (j, k) in kernel.iter().enumerate() {
                    for (o, a) in row_out.iter_mut().zip(&padded[j..j + w]) {
                        *o += a * k;
                    }
                }
            },
        );
    });
    ImageBuffer::from_raw(w as u32, h as u32, out).expect("one sample per pixel")
}

/// Correlates every column with `kernel` (odd length, centred), replicating edge pixels;
/// works row by row so the inner loop runs over contiguous memory.
fn convolve_columns(image: &GrayF32, kernel: &[f32]) -> GrayF32 {
    let (w, h) = image.dimensions();
    let (w, h) = (w as usize, h as usize);
    let r = kernel.len() as isize / 2;
    let mut out = vec![0.0f32; w * h];
    if h == 0 {
        return GrayF32::new(w as u32, 0);
    }
    let src = image.as_raw();
    out.par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row_out)| {
            crate::simd::vectorized(
                #[inline(always)]
                || {
                    for (i, k) in kernel.iter().enumerate() {
                        let sy = (y as isize + i as isize - r).clamp(0, h as isize - 1) as usize;
                        let row = &src[sy * w..(sy + 1) * w];
                        row_out.iter_mut().zip(row).for_each(|(o, a)| *o += k * a);
                    }
                },
            )
        });
    ImageBuffer::from_raw(w as u32, h as u32, out).expect("one sample per pixel")
}

/// Horizontal and vertical derivatives of an image, per pixel, in grey levels per pixel.
#[derive(Debug, Clone)]
pub struct Gradients {
    /// d/dx (x to the right).
    pub dx: GrayF32,
    /// d/dy (y down).
    pub dy: GrayF32,
}

impl Gradients {
    /// Gradient magnitude at pixel `(x, y)`.
    pub fn magnitude_at(&self, x: u32, y: u32) -> f32 {
        self.dx.get_pixel(x, y)[0].hypot(self.dy.get_pixel(x, y)[0])
    }
}

/// Sobel derivatives, scaled by 1/8 so a ramp of slope 1 per pixel gives 1 (edge pixels
/// replicated).
pub fn sobel(image: &GrayF32) -> Gradients {
    let (w, h) = image.dimensions();
    let (wu, hu) = (w as usize, h as usize);
    let mut dx = vec![0.0f32; wu * hu];
    let mut dy = vec![0.0f32; wu * hu];
    if wu == 0 || hu == 0 {
        return Gradients {
            dx: GrayF32::new(w, h),
            dy: GrayF32::new(w, h),
        };
    }
    let src = image.as_raw();
    dx.par_chunks_mut(wu)
        .zip(dy.par_chunks_mut(wu))
        .enumerate()
        .for_each(|(y, (row_dx, row_dy))| {
            let up = &src[y.saturating_sub(1) * wu..][..wu];
            let mid = &src[y * wu..][..wu];
            let down = &src[(y + 1).min(hu - 1) * wu..][..wu];
            let rows = [up, mid, down];
            // The border columns clamp; the interior runs without, so that it vectorises.
            for x in [0, wu - 1] {
                (row_dx[x], row_dy[x]) =
                    sobel_at(rows, x, x.saturating_sub(1), (x + 1).min(wu - 1));
            }
            for x in 1..wu.saturating_sub(1) {
                (row_dx[x], row_dy[x]) = sobel_at(rows, x, x - 1, x + 1);
            }
        });
    Gradients {
        dx: ImageBuffer::from_raw(w, h, dx).expect("one sample per pixel"),
        dy: ImageBuffer::from_raw(w, h, dy).expect("one sample per pixel"),
    }
}

/// The Sobel derivatives at column `x` of the middle row, `l` and `r` its neighbours'
/// columns. Always inlined: called as a closure it was, in one build, left a call per pixel
/// (a sixth of the dial search's instructions).
#[inline(always)]
fn sobel_at([up, mid, down]: [&[f32]; 3], x: usize, l: usize, r: usize) -> (f32, f32) {
    let gx = (up[r] - up[l]) + 2.0 * (mid[r] - mid[l]) + (down[r] - down[l]);
    let gy = (down[l] - up[l]) + 2.0 * (down[x] - up[x]) + (down[r] - up[r]);
    (gx / 8.0, gy / 8.0)
}

/// The output side for an input side resized by `scale`: rounded, at least 1.
pub fn resized_len(len_px: u32, scale: f64) -> u32 {
    ((len_px as f64 * scale).round() as u32).max(1)
}

/// Resizes by `scale` (output sides rounded, at least 1 px): area averaging where an
/// axis shrinks, bilinear interpolation where it grows. Each axis maps exactly, with the
/// factor `out_len / in_len`.
pub fn resize(image: &GrayF32, scale: f64) -> GrayF32 {
    let (w, h) = image.dimensions();
    resize_to(image, resized_len(w, scale), resized_len(h, scale))
}

/// Resizes to `width_px` x `height_px`: area averaging where an axis shrinks, bilinear
/// interpolation where it grows (continuous coordinates scale by `out_len / in_len`).
pub fn resize_to(image: &GrayF32, width_px: u32, height_px: u32) -> GrayF32 {
    let (w, h) = image.dimensions();
    if w == 0 || h == 0 || width_px == 0 || height_px == 0 {
        return GrayF32::new(width_px, height_px);
    }
    let wx = resample_weights(w, width_px);
    let wy = resample_weights(h, height_px);
    // Both passes are linear, so either order gives the image; the vertical pass (which
    // vectorises across the row) goes first when it shrinks, so that the horizontal pass
    // (a gather per sample) runs over fewer rows.
    if height_px < h {
        let vertical = resample_columns(image.as_raw(), w as usize, &wy);
        let out = resample_rows(&vertical, w as usize, &wx);
        ImageBuffer::from_raw(width_px, height_px, out).expect("one sample per pixel")
    } else {
        let horizontal = resample_rows(image.as_raw(), w as usize, &wx);
        let out = resample_columns(&horizontal, width_px as usize, &wy);
        ImageBuffer::from_raw(width_px, height_px, out).expect("one sample per pixel")
    }
}

/// Resamples every row of the row-major `src` (rows `width` long) by the taps `wx`.
fn resample_rows(src: &[f32], width: usize, wx: &[Taps]) -> Vec<f32> {
    // The taps laid out flat, each output's padded with zero weights to the longest, so
    // that the inner loop has a fixed length (a zero weight adds an exact zero).
    let n = wx.iter().map(|t| t.weights.len()).max().unwrap_or(0);
    let starts: Vec<usize> = wx
        .iter()
        .map(|t| t.start.min(width - n.min(width)))
        .collect();
    let mut weights = vec![0.0f32; wx.len() * n];
    for ((t, &start), w) in wx
        .iter()
        .zip(&starts)
        .zip(weights.chunks_exact_mut(n.max(1)))
    {
        let shift = t.start - start;
        w[shift..shift + t.weights.len()].copy_from_slice(&t.weights);
    }
    let mut out = vec![0.0f32; src.len() / width * wx.len()];
    // A tap count known at compile time unrolls the dot product: the horizontal passes of
    // a reading (2-6 taps) took four times the instructions of the vertical ones before.
    match n {
        1 => rows_with_taps::<1>(src, width, &starts, &weights, &mut out),
        2 => rows_with_taps::<2>(src, width, &starts, &weights, &mut out),
        3 => rows_with_taps::<3>(src, width, &starts, &weights, &mut out),
        4 => rows_with_taps::<4>(src, width, &starts, &weights, &mut out),
        5 => rows_with_taps::<5>(src, width, &starts, &weights, &mut out),
        6 => rows_with_taps::<6>(src, width, &starts, &weights, &mut out),
        7 => rows_with_taps::<7>(src, width, &starts, &weights, &mut out),
        8 => rows_with_taps::<8>(src, width, &starts, &weights, &mut out),
        _ => rows_with_any_taps(src, width, n, &starts, &weights, &mut out),
    }
    out
}

/// [`resample_rows`]'s loop for `n` taps per output, `n` known at run time only.
fn rows_with_any_taps(
    src: &[f32],
    width: usize,
    n: usize,
    starts: &[usize],
    weights: &[f32],
    out: &mut [f32],
) {
    out.par_chunks_mut(starts.len().max(1))
        .zip(src.par_chunks(width))
        .for_each(|(out, row)| {
            for ((o, &start), w) in out
                .iter_mut()
                .zip(starts)
                .zip(weights.chunks_exact(n.max(1)))
            {
                let inputs = &row[start..start + n];
                *o = w.iter().zip(inputs).map(|(c, v)| c * v).sum();
            }
        });
}

/// [`resample_rows`]'s loop for exactly `N` taps per output (`weights` holds `N` per
/// output), summed in the same order as the general loop.
fn rows_with_taps<const N: usize>(
    src: &[f32],
    width: usize,
    starts: &[usize],
    weights: &[f32],
    out: &mut [f32],
) {
    let (taps, _) = weights.as_chunks::<N>();
    let outputs = starts.len().max(1);
    out.par_chunks_mut(outputs)
        .zip(src.par_chunks(width))
        .for_each(|(out, row)| {
            for ((o, &start), w) in out.iter_mut().zip(starts).zip(taps) {
                let inputs: &[f32; N] = row[start..start + N]
                    .try_into()
                    .expect("a tap window lies inside its row");
                *o = w.iter().zip(inputs).map(|(c, v)| c * v).sum();
            }
        });
}

/// Resamples every column of the row-major `src` (rows `width` long) by the taps `wy`, row
/// by row so that the inner loop runs over contiguous memory.
fn resample_columns(src: &[f32], width: usize, wy: &[Taps]) -> Vec<f32> {
    let mut out = vec![0.0f32; width * wy.len()];
    out.par_chunks_mut(width.max(1))
        .zip(wy)
        .for_each(|(o, taps)| {
            crate::simd::vectorized(
                #[inline(always)]
                || {
                    for (k, c) in taps.weights.iter().enumerate() {
                        let row = &src[(taps.start + k) * width..][..width];
                        o.iter_mut().zip(row).for_each(|(o, a)| *o += c * a);
                    }
                },
            )
        });
    out
}

/// The input samples and weights that make one output sample.
#[derive(Debug, Clone)]
struct Taps {
    start: usize,
    weights: Vec<f32>,
}

/// Per-output-sample taps resampling `in_len` samples to `out_len`: box overlap (area) when
/// shrinking, a tent of one input pixel (bilinear) when growing or keeping the size.
fn resample_weights(in_len: u32, out_len: u32) -> Vec<Taps> {
    let scale = out_len as f64 / in_len as f64;
    let last = in_len as i64 - 1;
    (0..out_len)
        .map(|i| {
            if scale < 1.0 {
                // Output pixel i covers [i, i+1) / scale of the input.
                let a = i as f64 / scale;
                let b = (i + 1) as f64 / scale;
                let start = a.floor() as i64;
                let end = (b.ceil() as i64).min(in_len as i64);
                let weights: Vec<f32> = (start..end)
                    .map(|j| {
                        let overlap = (b.min((j + 1) as f64) - a.max(j as f64)).max(0.0);
                        (overlap * scale) as f32
                    })
                    .collect();
                Taps {
                    start: start as usize,
                    weights,
                }
            } else {
                // Centre of output pixel i, in input pixel-index coordinates.
                let c = (i as f64 + 0.5) / scale - 0.5;
                let j0 = c.floor() as i64;
                let t = (c - j0 as f64) as f32;
                let a = j0.clamp(0, last);
                let b = (j0 + 1).clamp(0, last);
                if a == b {
                    Taps {
                        start: a as usize,
                        weights: vec![1.0],
                    }
                } else {
                    Taps {
                        start: a as usize,
                        weights: vec![1.0 - t, t],
                    }
                }
            }
        })
        .collect()
}

/// A `u8` mask as weights in `[0, 1]` (255 is 1).
pub fn weights_from_mask(mask: &image::GrayImage) -> GrayF32 {
    let (w, h) = mask.dimensions();
    let data = mask.as_raw().iter().map(|&m| m as f32 / 255.0).collect();
    ImageBuffer::from_raw(w, h, data).expect("one sample per pixel")
}

/// A `[0, 1]` weight image as a `u8` mask (rounded).
pub fn mask_from_weights(weights: &GrayF32) -> image::GrayImage {
    let (w, h) = weights.dimensions();
    let data = weights
        .as_raw()
        .iter()
        .map(|&m| (m.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    ImageBuffer::<Luma<u8>, Vec<u8>>::from_raw(w, h, data).expect("one sample per pixel")
}

/// The part of `gray` between the corners `min` and `max` (pixels, clamped to the image and
/// rounded outward) with its top-left corner; `None` if less than 8 px remain on a side.
pub fn crop(gray: &GrayF32, min: [f64; 2], max: [f64; 2]) -> Option<(GrayF32, [f64; 2])> {
    let (w, h) = gray.dimensions();
    let x0 = min[0].max(0.0).floor();
    let y0 = min[1].max(0.0).floor();
    let x1 = max[0].min(w as f64).ceil();
    let y1 = max[1].min(h as f64).ceil();
    if x1 - x0 < 8.0 || y1 - y0 < 8.0 {
        return None;
    }
    let (cw, ch) = ((x1 - x0) as usize, (y1 - y0) as usize);
    // Whole rows copied at once (the image crate's sub-image copies pixel by pixel).
    let src = gray.as_raw();
    let mut data = Vec::with_capacity(cw * ch);
    for y in y0 as usize..y0 as usize + ch {
        let start = y * w as usize + x0 as usize;
        data.extend_from_slice(&src[start..start + cw]);
    }
    let crop = ImageBuffer::from_raw(cw as u32, ch as u32, data).expect("one sample per pixel");
    Some((crop, [x0, y0]))
}

/// Grey closing by a square of side `2 * half_px + 1` (maximum, then minimum, each
/// separable; the window is cut at the borders): dark details narrower than the square are
/// filled with their surroundings, broader dark areas (shadows) stay.
pub fn grey_closing(image: &GrayF32, half_px: usize) -> GrayF32 {
    // Plain comparisons rather than `f32::max`'s NaN handling (grey levels are never
    // NaN): one instruction per pick in the serial row passes instead of several.
    let max = |a: f32, b: f32| if a >= b { a } else { b };
    let min = |a: f32, b: f32| if a <= b { a } else { b };
    let dilated = window_extreme(
        &window_extreme(image, half_px, true, max, f32::NEG_INFINITY),
        half_px,
        false,
        max,
        f32::NEG_INFINITY,
    );
    window_extreme(
        &window_extreme(&dilated, half_px, true, min, f32::INFINITY),
        half_px,
        false,
        min,
        f32::INFINITY,
    )
}

/// The extreme (`pick` of two, whose identity is `identity`) of each pixel's window of
/// `2 * half + 1` pixels along rows (`along_rows`) or columns, the window cut at the
/// borders. Van Herk and Gil-Werman's method: three picks per pixel whatever the window.
fn window_extreme(
    image: &GrayF32,
    half: usize,
    along_rows: bool,
    pick: impl Fn(f32, f32) -> f32,
    identity: f32,
) -> GrayF32 {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let src = image.as_raw();
    let k = 2 * half + 1;
    if !along_rows {
        let out = column_extremes(src, w, half, pick, identity);
        return ImageBuffer::from_raw(w as u32, h as u32, out).expect("one sample per pixel");
    }
    // The line padded by `half` identities on either side, to whole blocks of `k`.
    let padded_len = (w + 2 * half).div_ceil(k) * k;
    let mut line_buf = vec![identity; padded_len];
    let mut forward = vec![identity; padded_len];
    let mut backward = vec![identity; padded_len];
    let mut out = vec![0.0f32; w * h];
    for (line, out) in src.chunks_exact(w).zip(out.chunks_exact_mut(w)) {
        line_buf.fill(identity);
        line_buf[half..half + w].copy_from_slice(line);
        for (block, (f, b)) in line_buf.chunks_exact(k).zip(
            forward
                .chunks_exact_mut(k)
                .zip(backward.chunks_exact_mut(k)),
        ) {
            let mut acc = identity;
            for (v, f) in block.iter().zip(f.iter_mut()) {
                acc = pick(acc, *v);
                *f = acc;
            }
            acc = identity;
            for (v, b) in block.iter().zip(b.iter_mut()).rev() {
                acc = pick(acc, *v);
                *b = acc;
            }
        }
        // Output i's window is padded [i, i + k - 1]: the backward run from its start
        // and the forward run to its end.
        for (i, o) in out.iter_mut().enumerate() {
            *o = pick(backward[i], forward[i + k - 1]);
        }
    }
    ImageBuffer::from_raw(w as u32, h as u32, out).expect("one sample per pixel")
}

/// [`window_extreme`] down the columns of the row-major `src` (rows of `width`), all
/// columns at once a whole row per step: the same picks in the same order as column by
/// column, on contiguous rows (a column walk misses the cache at every pixel and does not
/// vectorise). The columns padded by `half` identities at either end to whole blocks of
/// `k = 2 * half + 1` rows, running extremes forward and backward within each block, and
/// row `i`'s window the backward run from its start and the forward run to its end.
fn column_extremes(
    src: &[f32],
    width: usize,
    half: usize,
    pick: impl Fn(f32, f32) -> f32,
    identity: f32,
) -> Vec<f32> {
    let height = src.len() / width;
    let k = 2 * half + 1;
    let padded = (height + 2 * half).div_ceil(k) * k;
    let mut values = vec![identity; padded * width];
    values[half * width..(half + height) * width].copy_from_slice(src);
    let mut forward = values.clone();
    let mut backward = values.clone();
    for block in (0..padded).step_by(k) {
        for j in block + 1..block + k {
            let (done, rest) = forward.split_at_mut(j * width);
            for (f, &p) in rest[..width].iter_mut().zip(&done[(j - 1) * width..]) {
                *f = pick(p, *f);
            }
        }
        for j in (block..block + k - 1).rev() {
            let (head, done) = backward.split_at_mut((j + 1) * width);
            for (b, &n) in head[j * width..].iter_mut().zip(&done[..width]) {
                *b = pick(n, *b);
            }
        }
    }
    let mut out = vec![0.0f32; height * width];
    for (i, out) in out.chunks_exact_mut(width).enumerate() {
        let b = &backward[i * width..(i + 1) * width];
        let f = &forward[(i + k - 1) * width..(i + k) * width];
        for ((o, &b), &f) in out.iter_mut().zip(b).zip(f) {
            *o = pick(b, f);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image_from(w: u32, h: u32, f: impl Fn(u32, u32) -> f32) -> GrayF32 {
        ImageBuffer::from_fn(w, h, |x, y| Luma([f(x, y)]))
    }

    #[test]
    fn closing_fills_thin_dark_lines_and_keeps_broad_shadows() {
        // A bright face with a 2 px dark line and a 12 px dark band.
        let img = image_from(40, 20, |x, _| match x {
            10..=11 => 0.1,
            24..=35 => 0.3,
            _ => 0.9,
        });
        let closed = grey_closing(&img, 2);
        for y in 0..20 {
            assert!((closed.get_pixel(10, y)[0] - 0.9).abs() < 1e-6);
            assert!((closed.get_pixel(11, y)[0] - 0.9).abs() < 1e-6);
            assert!((closed.get_pixel(30, y)[0] - 0.3).abs() < 1e-6);
            assert!((closed.get_pixel(3, y)[0] - 0.9).abs() < 1e-6);
        }
        // Against a brute-force closing on noise: max over the square, then min over it.
        let noise = image_from(23, 17, |x, y| ((x * 37 + y * 91) % 17) as f32 / 17.0);
        let at = |im: &GrayF32, x: i64, y: i64, r: i64, f: fn(f32, f32) -> f32| {
            let mut v: Option<f32> = None;
            for j in (y - r).max(0)..=(y + r).min(im.height() as i64 - 1) {
                for i in (x - r).max(0)..=(x + r).min(im.width() as i64 - 1) {
                    let p = im.get_pixel(i as u32, j as u32)[0];
                    v = Some(v.map_or(p, |v| f(v, p)));
                }
            }
            v.unwrap()
        };
        // Windows within a line, across blocks, and longer than a line.
        for r in [0i64, 1, 2, 5, 12, 30] {
            let dilated = image_from(23, 17, |x, y| at(&noise, x as i64, y as i64, r, f32::max));
            let expected = image_from(23, 17, |x, y| at(&dilated, x as i64, y as i64, r, f32::min));
            assert_eq!(
                grey_closing(&noise, r as usize).as_raw(),
                expected.as_raw(),
                "half {r}"
            );
        }
    }

    #[test]
    fn blur_keeps_constants_and_mass() {
        let flat = image_from(17, 9, |_, _| 0.25);
        let blurred = gaussian_blur(&flat, 1.5);
        assert!(blurred.as_raw().iter().all(|v| (v - 0.25).abs() < 1e-6));
        // A centred impulse spreads into a symmetric bump of unit mass.
        let impulse = image_from(31, 31, |x, y| if x == 15 && y == 15 { 1.0 } else { 0.0 });
        let b = gaussian_blur(&impulse, 2.0);
        let sum: f32 = b.as_raw().iter().sum();
        assert!((sum - 1.0).abs() < 1e-5, "{sum}");
        assert!((b.get_pixel(13, 15)[0] - b.get_pixel(17, 15)[0]).abs() < 1e-7);
        assert!((b.get_pixel(15, 12)[0] - b.get_pixel(12, 15)[0]).abs() < 1e-7);
    }

    #[test]
    fn sobel_of_a_ramp_is_its_slope() {
        let ramp = image_from(12, 10, |x, y| 0.1 * x as f32 - 0.05 * y as f32);
        let g = sobel(&ramp);
        for y in 1..9 {
            for x in 1..11 {
                assert!((g.dx.get_pixel(x, y)[0] - 0.1).abs() < 1e-5);
                assert!((g.dy.get_pixel(x, y)[0] + 0.05).abs() < 1e-5);
            }
        }
        assert!((g.magnitude_at(5, 5) - 0.1f32.hypot(0.05)).abs() < 1e-5);
    }

    #[test]
    fn fixed_tap_counts_sum_as_the_general_loop_does() {
        fn check<const N: usize>() {
            let width = 37;
            let src: Vec<f32> = (0..width * 5)
                .map(|i| ((i * 7919) % 101) as f32 / 101.0)
                .collect();
            let starts: Vec<usize> = (0..11).map(|j| (j * 3) % (width - N + 1)).collect();
            let weights: Vec<f32> = (0..starts.len() * N)
                .map(|i| ((i * 31) % 17) as f32 / 17.0)
                .collect();
            let mut fixed = vec![0.0f32; 5 * starts.len()];
            let mut general = fixed.clone();
            rows_with_taps::<N>(&src, width, &starts, &weights, &mut fixed);
            rows_with_any_taps(&src, width, N, &starts, &weights, &mut general);
            assert_eq!(fixed, general, "{N} taps");
            assert!(fixed.iter().any(|&v| v != 0.0));
        }
        check::<1>();
        check::<2>();
        check::<3>();
        check::<4>();
        check::<5>();
        check::<6>();
        check::<7>();
        check::<8>();
    }

    #[test]
    fn resize_keeps_means_and_maps_coordinates() {
        let img = image_from(40, 30, |x, y| ((x * 7 + y * 3) % 11) as f32 / 10.0);
        let mean = |i: &GrayF32| i.as_raw().iter().sum::<f32>() / i.as_raw().len() as f32;
        let half = resize(&img, 0.5);
        assert_eq!(half.dimensions(), (20, 15));
        assert!((mean(&half) - mean(&img)).abs() < 1e-5);
        // A 2x2 block averages exactly.
        let block = (img.get_pixel(2, 4)[0]
            + img.get_pixel(3, 4)[0]
            + img.get_pixel(2, 5)[0]
            + img.get_pixel(3, 5)[0])
            / 4.0;
        assert!((half.get_pixel(1, 2)[0] - block).abs() < 1e-6);
        // Growing a linear ramp keeps it linear at the mapped coordinates.
        let ramp = image_from(20, 10, |x, _| x as f32 + 0.5);
        let big = resize(&ramp, 1.5);
        assert_eq!(big.dimensions(), (30, 15));
        for x in 2..28 {
            let expected = (x as f32 + 0.5) / 1.5;
            assert!((big.get_pixel(x, 7)[0] - expected).abs() < 1e-4);
        }
        // Odd shrink factors keep the mean too.
        let small = resize(&img, 0.77);
        assert_eq!(small.dimensions(), (31, 23));
        assert!((mean(&small) - mean(&img)).abs() < 0.02);
        assert_eq!(resize(&img, 1.0).as_raw(), img.as_raw());
    }

    /// Every filter against a plain per-pixel evaluation of its definition, on sizes that
    /// shrink, grow, keep or mix the axes, and on odd widths (vector tails, clamped borders).
    #[test]
    fn filters_agree_with_plain_per_pixel_loops() {
        let img = image_from(23, 17, |x, y| ((x * 13 + y * 7) % 19) as f32 / 18.0);
        let at = |x: i64, y: i64| img.get_pixel(x.clamp(0, 22) as u32, y.clamp(0, 16) as u32)[0];
        for (w, h) in [(11, 8), (40, 30), (23, 17), (9, 29), (31, 5), (1, 1)] {
            let fast = resize_to(&img, w, h);
            let (wx, wy) = (resample_weights(23, w), resample_weights(17, h));
            for y in 0..h {
                for x in 0..w {
                    let (tx, ty) = (&wx[x as usize], &wy[y as usize]);
                    let mut plain = 0.0f32;
                    for (j, cy) in ty.weights.iter().enumerate() {
                        for (i, cx) in tx.weights.iter().enumerate() {
                            plain += cy * cx * at((tx.start + i) as i64, (ty.start + j) as i64);
                        }
                    }
                    let got = fast.get_pixel(x, y)[0];
                    assert!(
                        (got - plain).abs() < 1e-5,
                        "{w}x{h} at ({x}, {y}): {got} vs {plain}"
                    );
                }
            }
        }
        let kernel = gaussian_kernel(1.3);
        let r = kernel.len() as i64 / 2;
        let blurred = gaussian_blur(&img, 1.3);
        let gradients = sobel(&img);
        for y in 0..17i64 {
            for x in 0..23i64 {
                let plain: f32 = (0..kernel.len() as i64)
                    .map(|j| {
                        let row: f32 = (0..kernel.len() as i64)
                            .map(|i| kernel[i as usize] * at(x + i - r, y + j - r))
                            .sum();
                        kernel[j as usize] * row
                    })
                    .sum();
                let got = blurred.get_pixel(x as u32, y as u32)[0];
                assert!(
                    (got - plain).abs() < 1e-5,
                    "blur at ({x}, {y}): {got} vs {plain}"
                );
                let gx = (at(x + 1, y - 1) + 2.0 * at(x + 1, y) + at(x + 1, y + 1)
                    - at(x - 1, y - 1)
                    - 2.0 * at(x - 1, y)
                    - at(x - 1, y + 1))
                    / 8.0;
                let gy = (at(x - 1, y + 1) + 2.0 * at(x, y + 1) + at(x + 1, y + 1)
                    - at(x - 1, y - 1)
                    - 2.0 * at(x, y - 1)
                    - at(x + 1, y - 1))
                    / 8.0;
                let (dx, dy) = (
                    gradients.dx.get_pixel(x as u32, y as u32)[0],
                    gradients.dy.get_pixel(x as u32, y as u32)[0],
                );
                assert!(
                    (dx - gx).abs() < 1e-6 && (dy - gy).abs() < 1e-6,
                    "sobel at ({x}, {y})"
                );
            }
        }
    }

    #[test]
    fn masks_round_trip() {
        let mask = image::GrayImage::from_fn(5, 4, |x, y| Luma([(x * 50 + y) as u8]));
        assert_eq!(mask_from_weights(&weights_from_mask(&mask)), mask);
    }
}
