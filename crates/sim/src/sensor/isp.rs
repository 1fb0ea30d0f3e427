//! The camera's image signal processor: demosaicing, white balance and tone curve,
//! sharpening, and JPEG compression.

use std::sync::OnceLock;

use image::codecs::jpeg::JpegEncoder;
use image::{ImageFormat, RgbImage};
use rayon::prelude::*;

use crate::error::SimError;
use crate::radiance::{RadianceImage, srgb_from_linear};

/// Entries of the linear-to-sRGB table. The sRGB curve is steepest at black (12.92), so
/// 65536 entries put table steps below 0.06 of an 8-bit level everywhere.
const SRGB_TABLE_LEN: usize = 1 << 16;

/// The colour of the RGGB Bayer filter over pixel `(x, y)`: 0 red, 1 green, 2 blue.
fn bayer_channel(x: usize, y: usize) -> usize {
    (y & 1) + (x & 1)
}

/// Simulates an RGGB colour-filter array and bilinear demosaicing: each pixel keeps only the
/// channel its filter passes (red at even row and even column, blue at odd row and odd
/// column, green elsewhere), and the two missing channels are averaged from the nearest
/// neighbours that sampled them (at the borders, from those that exist). Sharp colour edges
/// get the zipper and fringe artefacts of a real camera; flat areas are unchanged.
///
/// # Panics
///
/// If `image.pixels.len()` is not `width * height`.
pub fn demosaic_bayer(image: &RadianceImage) -> RadianceImage {
    let (w, h) = (image.width as usize, image.height as usize);
    assert_eq!(image.pixels.len(), w * h, "RadianceImage size mismatch");
    let mut out = RadianceImage::new(image.width, image.height);
    if w == 0 {
        return out;
    }
    let px = &image.pixels;
    out.pixels
        .par_chunks_mut(w)
        .enumerate()
        .for_each(|(y, row)| {
            if y == 0 || y + 1 == h || w < 3 {
                for (x, p) in row.iter_mut().enumerate() {
                    *p = demosaic_pixel(image, x, y);
                }
                return;
            }
            let (up, mid, down) = (
                &px[(y - 1) * w..][..w],
                &px[y * w..][..w],
                &px[(y + 1) * w..][..w],
            );
            row[0] = demosaic_pixel(image, 0, y);
            row[w - 1] = demosaic_pixel(image, w - 1, y);
            for x in 1..w - 1 {
                let cross =
                    |c: usize| 0.25 * (mid[x - 1][c] + mid[x + 1][c] + up[x][c] + down[x][c]);
                let diagonal = |c: usize| {
                    0.25 * (up[x - 1][c] + up[x + 1][c] + down[x - 1][c] + down[x + 1][c])
                };
                let across = |c: usize| 0.5 * (mid[x - 1][c] + mid[x + 1][c]);
                let vertical = |c: usize| 0.5 * (up[x][c] + down[x][c]);
                row[x] = match (y & 1, x & 1) {
                    (0, 0) => [mid[x][0], cross(1), diagonal(2)],
                    (0, _) => [across(0), mid[x][1], vertical(2)],
                    (_, 0) => [vertical(0), mid[x][1], across(2)],
                    _ => [diagonal(0), cross(1), mid[x][2]],
                };
            }
        });
    out
}

/// Bilinear demosaicing of one pixel in the plain general form (any position, borders
/// included): the fast path's border case and test oracle.
fn demosaic_pixel(image: &RadianceImage, x: usize, y: usize) -> [f32; 3] {
    let (w, h) = (image.width as usize, image.height as usize);
    let own = bayer_channel(x, y);
    let mut sum = [0.0f32; 3];
    let mut weight = [0.0f32; 3];
    for ny in y.saturating_sub(1)..(y + 2).min(h) {
        for nx in x.saturating_sub(1)..(x + 2).min(w) {
            let c = bayer_channel(nx, ny);
            // Bilinear weights: 2 for edge neighbours, 1 for diagonal ones.
            let wt = if nx == x || ny == y { 2.0 } else { 1.0 };
            sum[c] += wt * image.pixels[ny * w + nx][c];
            weight[c] += wt;
        }
    }
    let centre = image.pixels[y * w + x];
    std::array::from_fn(|c| {
        if c == own {
            centre[c]
        } else if weight[c] > 0.0 {
            sum[c] / weight[c]
        } else {
            // A 1-pixel-wide image has no neighbour of this colour.
            centre[own]
        }
    })
}

/// The 8-bit sRGB code of linear values `i / (SRGB_TABLE_LEN - 1)`.
fn srgb_table() -> &'static [u8] {
    static TABLE: OnceLock<Vec<u8>> = OnceLock::new();
    TABLE.get_or_init(|| {
        (0..SRGB_TABLE_LEN)
            .map(|i| {
                let v = i as f32 / (SRGB_TABLE_LEN - 1) as f32;
                (srgb_from_linear(v) * 255.0).round() as u8
            })
            .collect()
    })
}

/// The camera's tone stage: multiplies linear light by the per-channel `white_balance` gains,
/// clips to `[0, 1]`, applies the sRGB transfer curve and rounds to 8 bits.
///
/// # Panics
///
/// If `image.pixels.len()` is not `width * height`.
pub fn rgb8_from_radiance(image: &RadianceImage, white_balance: [f64; 3]) -> RgbImage {
    let (w, h) = (image.width as usize, image.height as usize);
    assert_eq!(image.pixels.len(), w * h, "RadianceImage size mismatch");
    let mut out = RgbImage::new(image.width, image.height);
    if w == 0 || h == 0 {
        return out;
    }
    let table = srgb_table();
    let top = (SRGB_TABLE_LEN - 1) as f32;
    let gains = white_balance.map(|g| g as f32 * top);
    out.par_chunks_mut(w * 3)
        .zip(image.pixels.par_chunks(w))
        .for_each(|(dst, src)| {
            for (d, p) in dst.chunks_exact_mut(3).zip(src) {
                for c in 0..3 {
                    // `clamp` keeps NaN, and `as usize` maps NaN to 0.
                    let i = (p[c] * gains[c] + 0.5).clamp(0.0, top) as usize;
                    d[c] = table[i];
                }
            }
        });
    out
}

/// An unsharp mask on luma, as camera ISPs apply: each pixel's three channels move by
/// `amount · (Y − blur(Y))`, where `Y` is Rec. 601 luma and `blur` the 3 × 3 binomial filter
/// (edges repeated). Sharpening luma only leaves colours alone; `amount` 0 returns a copy.
pub fn sharpen(image: &RgbImage, amount: f64) -> RgbImage {
    let (w, h) = (image.width() as usize, image.height() as usize);
    if amount.is_nan() || amount <= 0.0 || w == 0 || h == 0 {
        return image.clone();
    }
    let mut luma = vec![0.0f32; w * h];
    luma.par_chunks_mut(w)
        .zip(image.par_chunks(w * 3))
        .for_each(|(dst, src)| {
            for (l, p) in dst.iter_mut().zip(src.chunks_exact(3)) {
                *l = 0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2]);
            }
        });
    let amount = amount as f32;
    let mut out = RgbImage::new(image.width(), image.height());
    out.par_chunks_mut(w * 3)
        .zip(image.par_chunks(w * 3))
        .enumerate()
        .for_each_init(
            || vec![0.0f32; w],
            |column_sums, (y, (dst, src))| {
                let up = &luma[y.saturating_sub(1) * w..][..w];
                let mid = &luma[y * w..][..w];
                let down = &luma[(y + 1).min(h - 1) * w..][..w];
                // Vertical [1 2 1] pass, then horizontal [1 2 1] below: the binomial 3 × 3.
                for (((s, u), m), d) in column_sums.iter_mut().zip(up).zip(mid).zip(down) {
                    *s = u + 2.0 * m + d;
                }
                for x in 0..w {
                    let left = column_sums[x.saturating_sub(1)];
                    let right = column_sums[(x + 1).min(w - 1)];
                    let blurred = (left + 2.0 * column_sums[x] + right) * (1.0 / 16.0);
                    let delta = amount * (mid[x] - blurred);
                    for c in 0..3 {
                        // `+ 0.5` then truncation rounds (`f32::round` is a slow library call).
                        let v = f32::from(src[3 * x + c]) + delta;
                        dst[3 * x + c] = (v.clamp(0.0, 255.0) + 0.5) as u8;
                    }
                }
            },
        );
    out
}

/// Encodes `image` as a baseline JPEG at `quality` (1 = worst, 100 = best; out-of-range
/// values are clamped by the encoder).
///
/// # Errors
///
/// [`SimError::Encode`] if the encoder refuses the image (e.g. a side of 0 or above 65535).
pub fn encode_jpeg(image: &RgbImage, quality: u8) -> Result<Vec<u8>, SimError> {
    let mut bytes = Vec::new();
    JpegEncoder::new_with_quality(&mut bytes, quality)
        .encode_image(image)
        .map_err(|e| SimError::Encode {
            message: e.to_string(),
        })?;
    Ok(bytes)
}

/// Decodes JPEG `bytes` to an 8-bit RGB image.
///
/// # Errors
///
/// [`SimError::Encode`] if the bytes are not a JPEG the decoder can read.
pub fn decode_jpeg(bytes: &[u8]) -> Result<RgbImage, SimError> {
    image::load_from_memory_with_format(bytes, ImageFormat::Jpeg)
        .map(|d| d.into_rgb8())
        .map_err(|e| SimError::Encode {
            message: e.to_string(),
        })
}

/// [`encode_jpeg`] then [`decode_jpeg`]: the picture with the camera's compression artefacts.
///
/// # Errors
///
/// [`SimError::Encode`] as the two steps.
pub fn encode_jpeg_roundtrip(image: &RgbImage, quality: u8) -> Result<RgbImage, SimError> {
    decode_jpeg(&encode_jpeg(image, quality)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channel_mean(image: &RgbImage, c: usize) -> f64 {
        image.pixels().map(|p| f64::from(p[c])).sum::<f64>()
            / f64::from(image.width() * image.height())
    }

    fn textured(width: u32, height: u32) -> RgbImage {
        RgbImage::from_fn(width, height, |x, y| {
            let check = if (x / 4 + y / 4) % 2 == 0 { 60 } else { 0 };
            image::Rgb([
                (x * 2 % 200 + check) as u8,
                (y * 3 % 190) as u8,
                128 + check as u8,
            ])
        })
    }

    #[test]
    fn demosaic_fast_path_matches_the_general_form() {
        let mut rng = crate::rng::Rng::new(4);
        for (w, h) in [(9, 7), (2, 5), (1, 1), (10, 2)] {
            let mut image = RadianceImage::new(w, h);
            for p in &mut image.pixels {
                *p = [rng.unit() as f32, rng.unit() as f32, rng.unit() as f32];
            }
            let fast = demosaic_bayer(&image);
            for y in 0..h as usize {
                for x in 0..w as usize {
                    let (a, b) = (
                        fast.pixels[y * w as usize + x],
                        demosaic_pixel(&image, x, y),
                    );
                    assert!((0..3).all(|c| (a[c] - b[c]).abs() < 1e-6), "{x} {y}");
                }
            }
        }
    }

    #[test]
    fn demosaic_keeps_flat_colour_and_fringes_edges() {
        let mut image = RadianceImage::new(12, 10);
        image.pixels.fill([0.2, 0.5, 0.9]);
        let flat = demosaic_bayer(&image);
        for (a, b) in flat.pixels.iter().zip(&image.pixels) {
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() < 1e-6);
            }
        }
        // A vertical white/black edge between columns 5 and 6: the ideal image is grey
        // everywhere; demosaicing leaves coloured pixels next to the edge.
        for y in 0..10 {
            for x in 0..12 {
                *image.get_mut(x, y) = if x < 6 { [1.0; 3] } else { [0.0; 3] };
            }
        }
        let out = demosaic_bayer(&image);
        let coloured = (0..10)
            .flat_map(|y| (4..8).map(move |x| (x, y)))
            .any(|(x, y)| {
                let p = out.get(x, y);
                (p[0] - p[1]).abs() > 0.1 || (p[1] - p[2]).abs() > 0.1
            });
        assert!(coloured);
        assert_eq!(out.get(0, 0), [1.0; 3]);
        assert_eq!(out.get(11, 9), [0.0; 3]);
    }

    #[test]
    fn tone_applies_white_balance_and_srgb() {
        let mut image = RadianceImage::new(4, 1);
        image.pixels = vec![[0.0; 3], [0.2, 0.2, 0.2], [1.0; 3], [5.0, f32::NAN, -1.0]];
        let out = rgb8_from_radiance(&image, [1.0, 1.0, 0.5]);
        assert_eq!(out.get_pixel(0, 0).0, [0, 0, 0]);
        let grey = (srgb_from_linear(0.2) * 255.0).round() as u8;
        let half = (srgb_from_linear(0.1) * 255.0).round() as u8;
        assert_eq!(out.get_pixel(1, 0).0, [grey, grey, half]);
        let blue = (srgb_from_linear(0.5) * 255.0).round() as u8;
        assert_eq!(out.get_pixel(2, 0).0, [255, 255, blue]);
        assert_eq!(out.get_pixel(3, 0).0, [255, 0, 0]);
        // The table agrees with the exact curve to within one level.
        for i in 0..=1000 {
            let v = i as f32 / 1000.0;
            let mut one = RadianceImage::new(1, 1);
            one.pixels[0] = [v; 3];
            let got = rgb8_from_radiance(&one, [1.0; 3]).get_pixel(0, 0)[0];
            let exact = srgb_from_linear(v) * 255.0;
            assert!((f32::from(got) - exact).abs() <= 0.51, "{v}");
        }
    }

    #[test]
    fn sharpen_boosts_edges_and_keeps_flat_areas() {
        let image = RgbImage::from_fn(10, 6, |x, _| {
            if x < 5 {
                image::Rgb([50; 3])
            } else {
                image::Rgb([150; 3])
            }
        });
        let out = sharpen(&image, 1.0);
        assert_eq!(out.get_pixel(0, 3), image.get_pixel(0, 3));
        assert_eq!(out.get_pixel(9, 3), image.get_pixel(9, 3));
        assert!(out.get_pixel(4, 3)[0] < 50 && out.get_pixel(5, 3)[0] > 150);
        assert_eq!(sharpen(&image, 0.0), image);
    }

    #[test]
    fn jpeg_at_quality_30_changes_pixels_but_keeps_the_mean() {
        let image = textured(64, 48);
        let out = encode_jpeg_roundtrip(&image, 30).expect("encodes");
        assert_eq!(out.dimensions(), image.dimensions());
        assert_ne!(out, image);
        for c in 0..3 {
            let (a, b) = (channel_mean(&image, c), channel_mean(&out, c));
            assert!((a - b).abs() < 1.5, "channel {c}: {a} vs {b}");
        }
        let fine = encode_jpeg_roundtrip(&image, 95).expect("encodes");
        let err = |o: &RgbImage| -> u64 {
            o.as_raw()
                .iter()
                .zip(image.as_raw())
                .map(|(&a, &b)| u64::from(a.abs_diff(b)))
                .sum()
        };
        assert!(err(&fine) < err(&out));
    }

    #[test]
    fn jpeg_failures_are_errors() {
        assert!(matches!(
            encode_jpeg(&RgbImage::new(0, 0), 90),
            Err(SimError::Encode { .. })
        ));
        assert!(matches!(
            decode_jpeg(b"not a jpeg"),
            Err(SimError::Encode { .. })
        ));
    }
}
