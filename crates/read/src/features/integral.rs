//! Summed-area tables (integral images): the sum of any axis-aligned box in four look-ups,
//! the basis of SURF's box filters and of ORB's smoothed binary tests.

use crate::gray::GrayF32;

/// The summed-area table of a [`GrayF32`] image.
///
/// `box_sum(x, y, w, h)` is the sum of the pixels `(i, j)` with `x <= i < x + w` and
/// `y <= j < y + h`, i.e. of the continuous box `[x, x + w) x [y, y + h)`. Pixels outside the
/// image count as zero, so a box hanging over the border sums only its inside part.
///
/// Sums are kept in `f64`: a 768 x 432 image of values near 1 sums to 3e5, where `f32` would
/// leave only about 0.03 of precision for the difference of two large sums.
///
/// ```
/// use gaugebot_read::features::integral::IntegralImage;
/// use image::{ImageBuffer, Luma};
///
/// let image = ImageBuffer::from_fn(4, 3, |x, y| Luma([(x + 10 * y) as f32]));
/// let integral = IntegralImage::new(&image);
/// assert_eq!(integral.box_sum(1, 1, 2, 2), 11.0 + 12.0 + 21.0 + 22.0);
/// assert_eq!(integral.box_sum(-5, -5, 6, 6), 0.0); // only pixel (0, 0) is inside
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct IntegralImage {
    width: usize,
    height: usize,
    /// `(width + 1) x (height + 1)` row-major: entry `(x, y)` is the sum of `[0, x) x [0, y)`.
    sums: Vec<f64>,
}

impl IntegralImage {
    /// The table of `image`, built row by row (a running row sum added to the row above).
    pub fn new(image: &GrayF32) -> IntegralImage {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let stride = w + 1;
        let mut sums = vec![0.0f64; stride * (h + 1)];
        let samples = image.as_raw();
        for y in 0..h {
            let row = &samples[y * w..(y + 1) * w];
            let (above, below) = sums.split_at_mut((y + 1) * stride);
            let above = &above[y * stride..];
            let below = &mut below[..stride];
            let mut running = 0.0f64;
            for x in 0..w {
                running += row[x] as f64;
                below[x + 1] = above[x + 1] + running;
            }
        }
        IntegralImage {
            width: w,
            height: h,
            sums,
        }
    }

    /// The table, row-major with `width + 1` entries per row: entry `(x, y)` is the sum of
    /// the pixels in `[0, x) x [0, y)`. For fast paths that precompute corner offsets.
    pub fn table(&self) -> &[f64] {
        &self.sums
    }

    /// Entries per row of [`table`](Self::table): `width + 1`.
    pub fn stride(&self) -> usize {
        self.width + 1
    }

    /// Width of the image, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height of the image, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Sum of the pixels in `[x, x + w) x [y, y + h)` (pixel indices; zero outside the
    /// image). Empty or negative-size boxes sum to zero.
    #[inline]
    pub fn box_sum(&self, x: i64, y: i64, w: i64, h: i64) -> f64 {
        let x0 = x.clamp(0, self.width as i64) as usize;
        let y0 = y.clamp(0, self.height as i64) as usize;
        let x1 = x.saturating_add(w).clamp(0, self.width as i64) as usize;
        let y1 = y.saturating_add(h).clamp(0, self.height as i64) as usize;
        if x1 <= x0 || y1 <= y0 {
            return 0.0;
        }
        let stride = self.width + 1;
        let s = &self.sums;
        s[y1 * stride + x1] - s[y0 * stride + x1] - s[y1 * stride + x0] + s[y0 * stride + x0]
    }

    /// The integral of the image over `[0, x) x [0, y)` for continuous `x`, `y`, the image
    /// taken as constant on each pixel (and zero outside). The table's bilinear
    /// interpolation is exact for such an image.
    #[inline]
    pub fn sum_to(&self, x: f64, y: f64) -> f64 {
        let x = x.clamp(0.0, self.width as f64);
        let y = y.clamp(0.0, self.height as f64);
        // The cell holding (x, y); its far corner may be the table's last row or column.
        let i = (x as usize).min(self.width.saturating_sub(1));
        let j = (y as usize).min(self.height.saturating_sub(1));
        let (u, v) = (x - i as f64, y - j as f64);
        let stride = self.width + 1;
        let s = &self.sums;
        let i1 = (i + 1).min(self.width);
        let j1 = (j + 1).min(self.height);
        let top = s[j * stride + i] * (1.0 - u) + s[j * stride + i1] * u;
        let bottom = s[j1 * stride + i] * (1.0 - u) + s[j1 * stride + i1] * u;
        top * (1.0 - v) + bottom * v
    }

    /// The integral of the image over the continuous box `[x0, x1) x [y0, y1)` (pixels as
    /// constant squares, zero outside); for whole-pixel corners it equals
    /// [`box_sum`](Self::box_sum). Empty boxes give zero.
    ///
    /// ```
    /// use gaugebot_read::features::integral::IntegralImage;
    /// use image::{ImageBuffer, Luma};
    ///
    /// let image = ImageBuffer::from_fn(2, 1, |x, _| Luma([if x == 0 { 1.0f32 } else { 3.0 }]));
    /// let integral = IntegralImage::new(&image);
    /// // Half of pixel 0 and a quarter of pixel 1.
    /// assert!((integral.area_sum(0.5, 0.0, 1.25, 1.0) - (0.5 + 0.75)).abs() < 1e-12);
    /// ```
    #[inline]
    pub fn area_sum(&self, x0: f64, y0: f64, x1: f64, y1: f64) -> f64 {
        if !(x1 > x0 && y1 > y0) {
            return 0.0;
        }
        self.sum_to(x1, y1) - self.sum_to(x0, y1) - self.sum_to(x1, y0) + self.sum_to(x0, y0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{ImageBuffer, Luma};
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngSeed};

    /// The oracle: a plain double loop over the pixels of the box that are in the image.
    fn plain_box_sum(image: &GrayF32, x: i64, y: i64, w: i64, h: i64) -> f64 {
        let mut sum = 0.0;
        for j in y..y + h {
            for i in x..x + w {
                if i >= 0 && j >= 0 && (i as u32) < image.width() && (j as u32) < image.height() {
                    sum += image.get_pixel(i as u32, j as u32)[0] as f64;
                }
            }
        }
        sum
    }

    fn config() -> Config {
        Config {
            cases: 256,
            rng_seed: RngSeed::Fixed(0x01a7_e6a1),
            failure_persistence: None,
            ..Config::default()
        }
    }

    fn image_strategy() -> impl Strategy<Value = GrayF32> {
        (1u32..24, 1u32..24).prop_flat_map(|(w, h)| {
            prop::collection::vec(0.0f32..1.0, (w * h) as usize).prop_map(move |data| {
                ImageBuffer::<Luma<f32>, Vec<f32>>::from_raw(w, h, data)
                    .expect("one sample per pixel")
            })
        })
    }

    proptest! {
        #![proptest_config(config())]

        #[test]
        fn box_sums_match_plain_sums(
            image in image_strategy(),
            x in -8i64..32, y in -8i64..32, w in -2i64..32, h in -2i64..32,
        ) {
            let integral = IntegralImage::new(&image);
            let fast = integral.box_sum(x, y, w, h);
            let plain = plain_box_sum(&image, x, y, w, h);
            prop_assert!((fast - plain).abs() < 1e-9 * (1.0 + plain.abs()), "{fast} vs {plain}");
        }
    }

    /// The oracle for continuous boxes: each pixel's overlap with the box times its value.
    fn plain_area_sum(image: &GrayF32, x0: f64, y0: f64, x1: f64, y1: f64) -> f64 {
        let mut sum = 0.0;
        for (i, j, p) in image.enumerate_pixels() {
            let (i, j) = (i as f64, j as f64);
            let overlap_x = (x1.min(i + 1.0) - x0.max(i)).max(0.0);
            let overlap_y = (y1.min(j + 1.0) - y0.max(j)).max(0.0);
            sum += overlap_x * overlap_y * p[0] as f64;
        }
        sum
    }

    proptest! {
        #![proptest_config(config())]

        #[test]
        fn area_sums_match_pixel_overlaps(
            image in image_strategy(),
            x0 in -5.0f64..30.0, y0 in -5.0f64..30.0, w in 0.0f64..20.0, h in 0.0f64..20.0,
        ) {
            let integral = IntegralImage::new(&image);
            let fast = integral.area_sum(x0, y0, x0 + w, y0 + h);
            let plain = plain_area_sum(&image, x0, y0, x0 + w, y0 + h);
            prop_assert!((fast - plain).abs() < 1e-9 * (1.0 + plain.abs()), "{fast} vs {plain}");
        }

        #[test]
        fn area_sums_agree_with_box_sums_on_whole_pixels(
            image in image_strategy(),
            x in -8i64..32, y in -8i64..32, w in 0i64..32, h in 0i64..32,
        ) {
            let integral = IntegralImage::new(&image);
            let (xf, yf) = (x as f64, y as f64);
            let area = integral.area_sum(xf, yf, xf + w as f64, yf + h as f64);
            let boxed = integral.box_sum(x, y, w, h);
            prop_assert!((area - boxed).abs() < 1e-9 * (1.0 + boxed.abs()));
        }
    }

    #[test]
    fn whole_image_and_empty_boxes() {
        let image = ImageBuffer::from_fn(5, 4, |x, y| Luma([(x * y) as f32 * 0.1]));
        let integral = IntegralImage::new(&image);
        let total = plain_box_sum(&image, 0, 0, 5, 4);
        assert!((integral.box_sum(0, 0, 5, 4) - total).abs() < 1e-12);
        assert!((integral.box_sum(-100, -100, 1000, 1000) - total).abs() < 1e-12);
        assert_eq!(integral.box_sum(2, 2, 0, 3), 0.0);
        assert_eq!(integral.box_sum(5, 0, 3, 3), 0.0);
        assert_eq!(integral.box_sum(i64::MAX - 1, 0, i64::MAX, 1), 0.0);
    }
}
