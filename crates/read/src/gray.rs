//! Grey-level images in `f32`, the working type of every reading stage.

use image::{ImageBuffer, Luma, RgbImage};

/// A grey-level image with `f32` samples in `[0, 1]` (0 black, 1 white).
pub type GrayF32 = ImageBuffer<Luma<f32>, Vec<f32>>;

/// Rec. 601 luma of an 8-bit RGB image, in `[0, 1]`.
pub fn gray_from_rgb(image: &RgbImage) -> GrayF32 {
    let (w, h) = image.dimensions();
    // The weights divided by 255 up front: a multiply per channel, no division.
    const K: [f32; 3] = [0.299 / 255.0, 0.587 / 255.0, 0.114 / 255.0];
    let raw = image.as_raw();
    let mut data = vec![0.0f32; raw.len() / 3];
    // Eight pixels at a time, so that the de-interleaving vectorises.
    crate::simd::vectorized(
        #[inline(always)]
        || {
            let mut outputs = data.chunks_exact_mut(8);
            let mut inputs = raw.chunks_exact(24);
            for (out, p) in (&mut outputs).zip(&mut inputs) {
                for i in 0..8 {
                    out[i] = K[0] * p[3 * i] as f32
                        + K[1] * p[3 * i + 1] as f32
                        + K[2] * p[3 * i + 2] as f32;
                }
            }
            for (o, p) in outputs
                .into_remainder()
                .iter_mut()
                .zip(inputs.remainder().chunks_exact(3))
            {
                *o = K[0] * p[0] as f32 + K[1] * p[1] as f32 + K[2] * p[2] as f32;
            }
        },
    );
    ImageBuffer::from_raw(w, h, data).expect("one sample per pixel")
}

/// Bilinear sample at continuous pixel coordinates (pixel `(i, j)` covers
/// `[i, i+1) x [j, j+1)`, its centre at `(i + 0.5, j + 0.5)`); `None` outside the image.
pub fn sample_bilinear(image: &GrayF32, x: f64, y: f64) -> Option<f32> {
    let (w, h) = image.dimensions();
    let fx = x - 0.5;
    let fy = y - 0.5;
    if fx < 0.0 || fy < 0.0 || fx > (w - 1) as f64 || fy > (h - 1) as f64 {
        return None;
    }
    // Through `i32`: non-negative here, and a float's conversion to `usize` costs several
    // times the instructions on baseline x86-64 (no unsigned conversion there).
    let x0 = (fx as i32 as usize).min((w as usize).saturating_sub(2));
    let y0 = (fy as i32 as usize).min((h as usize).saturating_sub(2));
    let tx = (fx - x0 as f64) as f32;
    let ty = (fy - y0 as f64) as f32;
    // Straight from the raw buffer (an image one pixel wide or high repeats its edge).
    let (w, h) = (w as usize, h as usize);
    let raw = image.as_raw();
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let at = |x: usize, y: usize| raw[y * w + x];
    let top = at(x0, y0) * (1.0 - tx) + at(x1, y0) * tx;
    let bottom = at(x0, y1) * (1.0 - tx) + at(x1, y1) * tx;
    Some(top * (1.0 - ty) + bottom * ty)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn luma_matches_the_per_pixel_formula_including_the_last_partial_block() {
        // 7 x 3 = 21 pixels: two blocks of eight and five left over.
        let image = RgbImage::from_fn(7, 3, |x, y| {
            image::Rgb([
                (x * 37 + y) as u8,
                (y * 91 + x * 5) as u8,
                (x * y * 13 + 200) as u8,
            ])
        });
        let gray = gray_from_rgb(&image);
        assert_eq!(gray.dimensions(), (7, 3));
        for (x, y, p) in image.enumerate_pixels() {
            let [r, g, b] = p.0.map(|c| c as f32 / 255.0);
            let want = 0.299 * r + 0.587 * g + 0.114 * b;
            let got = gray.get_pixel(x, y)[0];
            assert!((got - want).abs() < 1e-6, "({x}, {y}): {got} vs {want}");
        }
    }
}
