//! Blur kernels (defocus disc, motion line) and the convolution that applies them.

use std::collections::BTreeMap;

use rayon::prelude::*;

use crate::radiance::RadianceImage;

/// Sub-samples per pixel side used to integrate how much of a pixel a disc covers; 32 gives
/// coverage in steps of 1/1024, so the kernel changes smoothly with the radius.
const DISC_SUPERSAMPLING: usize = 32;

/// Points per pixel of length used to rasterise a motion-blur line; with bilinear splatting,
/// 16 makes the kernel indistinguishable from the continuous segment.
const LINE_SAMPLES_PER_PX: f64 = 16.0;

/// Largest blur radius or length, pixels: beyond it the direct kernel gets slow, and no
/// readable gauge image is that blurred.
pub const MAX_BLUR_PX: f64 = 64.0;

/// Taps lighter than this fraction of the kernel's total weight are dropped.
const MIN_TAP_WEIGHT: f64 = 1e-7;

/// One weight of a [`Kernel`]: `output(x, y) += weight * input(x + dx, y + dy)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tap {
    /// Column offset, pixels.
    pub dx: i32,
    /// Row offset, pixels (down is positive).
    pub dy: i32,
    /// Weight; the weights of a kernel sum to 1.
    pub weight: f32,
}

/// A small normalised 2-D blur kernel (a point-spread function), stored as its non-zero taps
/// sorted by `(dy, dx)`.
///
/// It is applied in correlation form (`output(x, y) = Σ weight · input(x + dx, y + dy)`);
/// the kernels built here are point-symmetric, so this is also the convolution.
#[derive(Debug, Clone, PartialEq)]
pub struct Kernel {
    taps: Vec<Tap>,
}

impl Kernel {
    /// The kernel that changes nothing.
    pub fn identity() -> Kernel {
        Kernel {
            taps: vec![Tap {
                dx: 0,
                dy: 0,
                weight: 1.0,
            }],
        }
    }

    /// A defocus point-spread function: a uniform disc (pillbox) of `radius_px` centred on
    /// the pixel, each tap weighted by the fraction of its pixel square the disc covers, so
    /// the edge is anti-aliased. A radius of 0 (or less, or NaN) gives [`Kernel::identity`];
    /// radii above [`MAX_BLUR_PX`] are capped.
    ///
    /// ```
    /// use gaugebot_sim::sensor::Kernel;
    /// let k = Kernel::disc(2.0);
    /// let sum: f32 = k.taps().iter().map(|t| t.weight).sum();
    /// assert!((sum - 1.0).abs() < 1e-6);
    /// assert_eq!(k.reach(), 2); // pixels 3 px away start 2.5 px out: outside the disc
    /// ```
    pub fn disc(radius_px: f64) -> Kernel {
        if radius_px.is_nan() || radius_px <= 0.0 {
            return Kernel::identity();
        }
        let radius_px = radius_px.min(MAX_BLUR_PX);
        let r2 = radius_px * radius_px;
        // A pixel square reaches 0.5 px beyond its centre.
        let reach = (radius_px + 0.5).ceil() as i32;
        let s = DISC_SUPERSAMPLING;
        let mut weights = BTreeMap::new();
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                let near_x = (f64::from(dx.abs()) - 0.5).max(0.0);
                let near_y = (f64::from(dy.abs()) - 0.5).max(0.0);
                if near_x * near_x + near_y * near_y > r2 {
                    continue;
                }
                let far_x = f64::from(dx.abs()) + 0.5;
                let far_y = f64::from(dy.abs()) + 0.5;
                let coverage = if far_x * far_x + far_y * far_y <= r2 {
                    1.0
                } else {
                    // Sampled on |dx|, |dy| so that the kernel is exactly mirror-symmetric.
                    let mut inside = 0usize;
                    for j in 0..s {
                        let y = f64::from(dy.abs()) - 0.5 + (j as f64 + 0.5) / s as f64;
                        for i in 0..s {
                            let x = f64::from(dx.abs()) - 0.5 + (i as f64 + 0.5) / s as f64;
                            if x * x + y * y <= r2 {
                                inside += 1;
                            }
                        }
                    }
                    inside as f64 / (s * s) as f64
                };
                weights.insert((dy, dx), coverage);
            }
        }
        Kernel::from_weights(weights)
    }

    /// A motion-blur kernel: a uniform segment of `length_px` centred on the pixel, pointing
    /// along `direction_rad` in image coordinates (0 = along +x, to the right; positive angles
    /// turn toward +y, i.e. clockwise on screen; a direction and its opposite give the same
    /// kernel). The segment is rasterised with bilinear weights. A length of 0 (or less, or
    /// NaN) or a non-finite direction gives [`Kernel::identity`]; lengths above
    /// [`MAX_BLUR_PX`] are capped.
    ///
    /// ```
    /// use gaugebot_sim::sensor::Kernel;
    /// let k = Kernel::line(4.0, 0.0);
    /// assert!(k.taps().iter().all(|t| t.dy == 0 && t.dx.abs() <= 2));
    /// ```
    pub fn line(length_px: f64, direction_rad: f64) -> Kernel {
        if length_px.is_nan() || length_px <= 0.0 || !direction_rad.is_finite() {
            return Kernel::identity();
        }
        let length_px = length_px.min(MAX_BLUR_PX);
        let n = ((length_px * LINE_SAMPLES_PER_PX).ceil() as usize).max(1);
        let (sin, cos) = direction_rad.sin_cos();
        let mut weights = BTreeMap::new();
        for i in 0..n {
            let t = ((i as f64 + 0.5) / n as f64 - 0.5) * length_px;
            let (x, y) = (t * cos, t * sin);
            let (x0, y0) = (x.floor(), y.floor());
            let (fx, fy) = (x - x0, y - y0);
            let (x0, y0) = (x0 as i32, y0 as i32);
            for (dy, wy) in [(y0, 1.0 - fy), (y0 + 1, fy)] {
                for (dx, wx) in [(x0, 1.0 - fx), (x0 + 1, fx)] {
                    *weights.entry((dy, dx)).or_insert(0.0) += wx * wy;
                }
            }
        }
        Kernel::from_weights(weights)
    }

    /// Normalises weights keyed by `(dy, dx)` and drops negligible ones.
    fn from_weights(weights: BTreeMap<(i32, i32), f64>) -> Kernel {
        let total: f64 = weights.values().sum();
        if total <= 0.0 {
            return Kernel::identity();
        }
        let taps: Vec<Tap> = weights
            .into_iter()
            .filter(|&(_, w)| w > MIN_TAP_WEIGHT * total)
            .map(|((dy, dx), w)| Tap {
                dx,
                dy,
                weight: (w / total) as f32,
            })
            .collect();
        if taps.is_empty() {
            return Kernel::identity();
        }
        Kernel { taps }
    }

    /// The non-zero taps, sorted by `(dy, dx)`.
    pub fn taps(&self) -> &[Tap] {
        &self.taps
    }

    /// The largest `|dx|` or `|dy|` of any tap, pixels.
    pub fn reach(&self) -> u32 {
        self.taps
            .iter()
            .map(|t| t.dx.unsigned_abs().max(t.dy.unsigned_abs()))
            .max()
            .unwrap_or(0)
    }

    /// True if applying this kernel changes nothing.
    pub fn is_identity(&self) -> bool {
        self.taps.len() == 1 && self.taps[0].dx == 0 && self.taps[0].dy == 0
    }
}

/// The taps of one kernel row (or of two mirror-image rows with equal taps, which are added
/// before weighting), as offsets into a row of floats.
struct RowTaps {
    dy: i32,
    mirrored: bool,
    taps: Vec<(usize, f32)>,
}

/// `acc[i] += Σ weight · src[offset + i]`, four taps per pass over `acc` so that the
/// accumulator is loaded and stored a quarter as often.
fn accumulate(acc: &mut [f32], src: &[f32], taps: &[(usize, f32)]) {
    let n = acc.len();
    for group in taps.chunks(4) {
        match *group {
            [(o0, w0), (o1, w1), (o2, w2), (o3, w3)] => {
                let s = (
                    &src[o0..o0 + n],
                    &src[o1..o1 + n],
                    &src[o2..o2 + n],
                    &src[o3..o3 + n],
                );
                for ((((a, x0), x1), x2), x3) in acc.iter_mut().zip(s.0).zip(s.1).zip(s.2).zip(s.3)
                {
                    *a += w0 * x0 + w1 * x1 + w2 * x2 + w3 * x3;
                }
            }
            [(o0, w0), (o1, w1), (o2, w2)] => {
                let s = (&src[o0..o0 + n], &src[o1..o1 + n], &src[o2..o2 + n]);
                for (((a, x0), x1), x2) in acc.iter_mut().zip(s.0).zip(s.1).zip(s.2) {
                    *a += w0 * x0 + w1 * x1 + w2 * x2;
                }
            }
            [(o0, w0), (o1, w1)] => {
                let s = (&src[o0..o0 + n], &src[o1..o1 + n]);
                for ((a, x0), x1) in acc.iter_mut().zip(s.0).zip(s.1) {
                    *a += w0 * x0 + w1 * x1;
                }
            }
            [(o0, w0)] => {
                for (a, x0) in acc.iter_mut().zip(&src[o0..o0 + n]) {
                    *a += w0 * x0;
                }
            }
            _ => unreachable!("chunks(4) yields 1 to 4 taps"),
        }
    }
}

/// Applies `kernel` to `image`; pixels beyond the border repeat the nearest edge pixel, so a
/// flat field stays flat. Rows are computed in parallel; the result does not depend on the
/// thread count. Agrees with [`convolve_reference`] to float rounding.
///
/// # Panics
///
/// If `image.pixels.len()` is not `width * height`.
pub fn convolve(image: &RadianceImage, kernel: &Kernel) -> RadianceImage {
    let (w, h) = (image.width as usize, image.height as usize);
    assert_eq!(image.pixels.len(), w * h, "RadianceImage size mismatch");
    if kernel.is_identity() || w == 0 || h == 0 {
        return image.clone();
    }
    let reach_x = kernel
        .taps
        .iter()
        .map(|t| t.dx.unsigned_abs() as usize)
        .max()
        .unwrap_or(0);
    // Output columns `reach_x .. w - reach_x` need no clamping: there each tap is a plain
    // multiply-add over two contiguous slices, which the compiler vectorises. The few columns
    // near the left and right borders are computed one by one.
    let interior = reach_x..w.saturating_sub(reach_x).max(reach_x);
    let interior_len = 3 * interior.len();
    // Taps grouped by row offset, as offsets into a source row shifted by the interior's
    // start; a row whose mirror image (-dy) has the same taps is folded with it, which
    // halves the work for a disc.
    let mut by_row: Vec<(i32, Vec<(usize, f32)>)> = Vec::new();
    for t in &kernel.taps {
        let offset = (t.dx + reach_x as i32) as usize * 3;
        match by_row.last_mut() {
            Some((dy, taps)) if *dy == t.dy => taps.push((offset, t.weight)),
            _ => by_row.push((t.dy, vec![(offset, t.weight)])),
        }
    }
    let mut rows: Vec<RowTaps> = Vec::new();
    for (dy, taps) in &by_row {
        let mirror = by_row.iter().find(|(other, _)| *other == -dy);
        let mirrored = matches!(mirror, Some((_, other)) if *dy != 0 && other == taps);
        if mirrored && *dy > 0 {
            continue; // folded into -dy
        }
        rows.push(RowTaps {
            dy: *dy,
            mirrored,
            taps: taps.clone(),
        });
    }
    let flat = image.pixels.as_flattened();
    let row_at = |y: usize, dy: i32| {
        let sy = (y as i64 + i64::from(dy)).clamp(0, h as i64 - 1) as usize;
        &flat[sy * 3 * w..(sy + 1) * 3 * w]
    };
    let mut out = RadianceImage::new(image.width, image.height);
    out.pixels.par_chunks_mut(w).enumerate().for_each_init(
        || vec![0.0f32; 3 * w],
        |folded, (y, out_row)| {
            if interior_len > 0 {
                let acc = out_row[interior.clone()].as_flattened_mut();
                for row in &rows {
                    if row.mirrored {
                        let (a, b) = (row_at(y, row.dy), row_at(y, -row.dy));
                        for ((f, a), b) in folded.iter_mut().zip(a).zip(b) {
                            *f = a + b;
                        }
                        accumulate(acc, folded, &row.taps);
                    } else {
                        accumulate(acc, row_at(y, row.dy), &row.taps);
                    }
                }
            }
            let border = (0..interior.start.min(w)).chain(interior.end.min(w)..w);
            for x in border {
                out_row[x] = clamped_pixel(image, kernel, x, y);
            }
        },
    );
    out
}

/// One output pixel of the kernel with edge clamping: the border case of [`convolve`] and
/// the body of [`convolve_reference`].
fn clamped_pixel(image: &RadianceImage, kernel: &Kernel, x: usize, y: usize) -> [f32; 3] {
    let (w, h) = (image.width as i64, image.height as i64);
    let mut acc = [0.0f32; 3];
    for t in &kernel.taps {
        let sx = (x as i64 + i64::from(t.dx)).clamp(0, w - 1);
        let sy = (y as i64 + i64::from(t.dy)).clamp(0, h - 1);
        let p = image.pixels[(sy * w + sx) as usize];
        for c in 0..3 {
            acc[c] += t.weight * p[c];
        }
    }
    acc
}

/// The plain per-pixel version of [`convolve`], kept as its test oracle.
pub fn convolve_reference(image: &RadianceImage, kernel: &Kernel) -> RadianceImage {
    let mut out = RadianceImage::new(image.width, image.height);
    for y in 0..image.height as usize {
        for x in 0..image.width as usize {
            out.pixels[y * image.width as usize + x] = clamped_pixel(image, kernel, x, y);
        }
    }
    out
}

/// Defocus blur: [`convolve`] with [`Kernel::disc`] of `radius_px` (the circle of confusion's
/// radius on the sensor, in pixels; 0 = sharp).
pub fn blur_disc(image: &RadianceImage, radius_px: f64) -> RadianceImage {
    convolve(image, &Kernel::disc(radius_px))
}

/// Motion blur: [`convolve`] with [`Kernel::line`] of `length_px` along `direction_rad`
/// (0 = along +x, positive toward +y).
pub fn blur_motion(image: &RadianceImage, length_px: f64, direction_rad: f64) -> RadianceImage {
    convolve(image, &Kernel::line(length_px, direction_rad))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn random_image(width: u32, height: u32, seed: u64) -> RadianceImage {
        let mut rng = Rng::new(seed);
        let mut image = RadianceImage::new(width, height);
        for p in &mut image.pixels {
            *p = [
                rng.unit() as f32,
                rng.unit() as f32,
                3.0 * rng.unit() as f32,
            ];
        }
        image
    }

    fn dot(size: u32) -> RadianceImage {
        let mut image = RadianceImage::new(size, size);
        *image.get_mut(size / 2, size / 2) = [1.0, 2.0, 4.0];
        image
    }

    #[test]
    fn fast_convolution_matches_reference() {
        for (w, h) in [(37, 23), (5, 4), (9, 1), (1, 6)] {
            compare_with_reference(&random_image(w, h, 3));
        }
    }

    fn compare_with_reference(image: &RadianceImage) {
        let kernels = [
            Kernel::disc(0.3),
            Kernel::disc(1.0),
            Kernel::disc(2.7),
            Kernel::disc(6.0),
            Kernel::line(5.0, 0.4),
            Kernel::line(3.0, -1.9),
        ];
        for k in &kernels {
            let fast = convolve(image, k);
            let slow = convolve_reference(image, k);
            for (a, b) in fast.pixels.iter().zip(&slow.pixels) {
                for c in 0..3 {
                    assert!((a[c] - b[c]).abs() <= 1e-5 * b[c].abs().max(1.0), "{k:?}");
                }
            }
        }
    }

    #[test]
    fn blur_keeps_a_flat_field_flat() {
        let mut image = RadianceImage::new(40, 30);
        image.pixels.fill([0.37, 0.5, 2.0]);
        for out in [blur_disc(&image, 2.5), blur_motion(&image, 7.0, 0.8)] {
            for p in &out.pixels {
                assert!(
                    (p[0] - 0.37).abs() < 1e-5 && (p[2] - 2.0).abs() < 1e-5,
                    "{p:?}"
                );
            }
        }
    }

    #[test]
    fn zero_blur_is_identity() {
        let image = random_image(9, 7, 1);
        assert_eq!(blur_disc(&image, 0.0), image);
        assert_eq!(blur_motion(&image, 0.0, 1.0), image);
        assert!(Kernel::disc(f64::NAN).is_identity());
    }

    #[test]
    fn dot_spreads_over_a_disc_of_the_radius() {
        let radius = 3.0;
        let out = blur_disc(&dot(21), radius);
        let (mut sum, mut second_moment) = (0.0f64, 0.0f64);
        for y in 0..21u32 {
            for x in 0..21u32 {
                let v = f64::from(out.get(x, y)[0]);
                let d = f64::from((x as i32 - 10).pow(2) + (y as i32 - 10).pow(2)).sqrt();
                sum += v;
                second_moment += v * d * d;
                if d <= radius - 0.75 {
                    // Fully covered pixels hold 1 / (disc area).
                    let expected = 1.0 / (std::f64::consts::PI * radius * radius);
                    assert!((v - expected).abs() < 0.02 * expected, "{x} {y} {v}");
                } else if d >= radius + 0.75 {
                    assert_eq!(v, 0.0, "{x} {y}");
                }
            }
        }
        assert!((sum - 1.0).abs() < 1e-5);
        // The weights sample the disc convolved with the pixel square, whose second moment
        // is the disc's r²/2 plus the square's 2 · 1/12.
        let expected = radius * radius / 2.0 + 1.0 / 6.0;
        assert!(
            (second_moment - expected).abs() < 0.02 * expected,
            "{second_moment}"
        );
    }

    #[test]
    fn motion_blur_smears_along_its_direction() {
        let out = blur_motion(&dot(21), 6.0, std::f64::consts::FRAC_PI_2);
        let column: f32 = (0..21).map(|y| out.get(10, y)[0]).sum();
        assert!((column - 1.0).abs() < 1e-5, "all light stays in the column");
        for y in 8..=12 {
            assert!((out.get(10, y)[0] - 1.0 / 6.0).abs() < 0.01, "{y}");
        }
        assert_eq!(out.get(10, 5)[0], 0.0);
    }
}
