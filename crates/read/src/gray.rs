//! Grey-level images in `f32`, the working type of every reading stage.

use image::{ImageBuffer, Luma, RgbImage};

/// A grey-level image with `f32` samples in `[0, 1]` (0 black, 1 white).
pub type GrayF32 = ImageBuffer<Luma<f32>, Vec<f32>>;

/// Rec. 601 luma of an 8-bit RGB image, in `[0, 1]`.
pub fn gray_from_rgb(image: &RgbImage) -> GrayF32 {
    let (w, h) = image.dimensions();
    let data = image
        .as_raw()
        .chunks_exact(3)
        .map(|p| {
            // The weights divided by 255 up front: a multiply per channel, no division.
            const K: [f32; 3] = [0.299 / 255.0, 0.587 / 255.0, 0.114 / 255.0];
            K[0] * p[0] as f32 + K[1] * p[1] as f32 + K[2] * p[2] as f32
        })
        .collect();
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
    let x0 = (fx as usize).min((w as usize).saturating_sub(2));
    let y0 = (fy as usize).min((h as usize).saturating_sub(2));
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
