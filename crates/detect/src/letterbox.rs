//! Fitting a camera frame into the network's input: scale to fit, pad the rest, and undo
//! it for the boxes found.

use image::RgbImage;

use crate::arch::INPUT_MULTIPLE;
use crate::boxes::BoxPx;

/// Grey level of the padding, in 0..1 (darknet's).
pub const PAD_VALUE: f32 = 0.5;

/// How an image sits in the network input: `input = image * scale + pad`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    /// Input pixels per image pixel.
    pub scale: f32,
    /// Padding left of the image, input pixels.
    pub pad_x_px: f32,
    /// Padding above the image, input pixels.
    pub pad_y_px: f32,
    /// Input width, a multiple of 32.
    pub input_width: usize,
    /// Input height, a multiple of 32.
    pub input_height: usize,
}

/// A network input: planar RGB in 0..1, `3 x height x width`.
#[derive(Debug, Clone, PartialEq)]
pub struct InputTensor {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// Values, channel-major (all R, then G, then B).
    pub values: Vec<f32>,
}

impl Letterbox {
    /// The smallest input whose longer side is `long_side_px` (rounded up to a multiple of 32)
    /// and whose shorter side is the image's, scaled, rounded up to a multiple of 32: a
    /// 768x432 frame at 416 becomes 416x256, not a 416x416 square of which 45 % is padding.
    pub fn fit(image_width: u32, image_height: u32, long_side_px: usize) -> Self {
        let long = round_up(long_side_px.max(INPUT_MULTIPLE));
        let (w, h) = (image_width.max(1) as f32, image_height.max(1) as f32);
        let scale = long as f32 / w.max(h);
        let input_width = round_up((w * scale).round() as usize);
        let input_height = round_up((h * scale).round() as usize);
        Self::centred(w, h, scale, input_width, input_height)
    }

    /// A `side x side` square input (the trainer's and the paper's 416x416).
    pub fn square(image_width: u32, image_height: u32, side_px: usize) -> Self {
        let side = round_up(side_px.max(INPUT_MULTIPLE));
        let (w, h) = (image_width.max(1) as f32, image_height.max(1) as f32);
        let scale = side as f32 / w.max(h);
        Self::centred(w, h, scale, side, side)
    }

    fn centred(w: f32, h: f32, scale: f32, input_width: usize, input_height: usize) -> Self {
        // In whole pixels, from the resized image's own (rounded) size as `apply` makes it.
        let pad = |input: usize, side: f32| {
            (input.saturating_sub((side * scale).round() as usize) / 2) as f32
        };
        Self {
            scale,
            pad_x_px: pad(input_width, w),
            pad_y_px: pad(input_height, h),
            input_width,
            input_height,
        }
    }

    /// A box in image pixels, in input pixels.
    pub fn input_from_image(&self, b: &BoxPx) -> BoxPx {
        BoxPx {
            x: b.x * self.scale + self.pad_x_px,
            y: b.y * self.scale + self.pad_y_px,
            w: b.w * self.scale,
            h: b.h * self.scale,
        }
    }

    /// A box in input pixels, in image pixels.
    pub fn image_from_input(&self, b: &BoxPx) -> BoxPx {
        BoxPx {
            x: (b.x - self.pad_x_px) / self.scale,
            y: (b.y - self.pad_y_px) / self.scale,
            w: b.w / self.scale,
            h: b.h / self.scale,
        }
    }

    /// The network input for `image`: resized with an area-averaging filter (no aliasing
    /// when shrinking), padded with [`PAD_VALUE`].
    pub fn apply(&self, image: &RgbImage) -> InputTensor {
        let (iw, ih) = (self.input_width, self.input_height);
        let mut values = vec![PAD_VALUE; 3 * iw * ih];
        let tw = ((image.width() as f32 * self.scale).round() as usize).clamp(1, iw);
        let th = ((image.height() as f32 * self.scale).round() as usize).clamp(1, ih);
        let resized = resize_area(image, tw, th);
        let (px, py) = (self.pad_x_px as usize, self.pad_y_px as usize);
        for y in 0..th.min(ih - py) {
            for x in 0..tw.min(iw - px) {
                for c in 0..3 {
                    values[c * iw * ih + (y + py) * iw + x + px] = resized[(y * tw + x) * 3 + c];
                }
            }
        }
        InputTensor {
            width: iw,
            height: ih,
            values,
        }
    }
}

fn round_up(v: usize) -> usize {
    v.div_ceil(INPUT_MULTIPLE).max(1) * INPUT_MULTIPLE
}

/// Resizes to `w x h` by averaging each output pixel's footprint (with bilinear weights
/// when enlarging); interleaved RGB in 0..1.
pub fn resize_area(image: &RgbImage, w: usize, h: usize) -> Vec<f32> {
    let (sw, sh) = (image.width() as usize, image.height() as usize);
    let cols = axis_weights(sw, w);
    let rows = axis_weights(sh, h);
    let src = image.as_raw();
    // Horizontal pass into `tmp` (sh x w x 3), then vertical.
    let mut tmp = vec![0f32; sh * w * 3];
    for y in 0..sh {
        let row = &src[y * sw * 3..(y + 1) * sw * 3];
        let out = &mut tmp[y * w * 3..(y + 1) * w * 3];
        for (x, taps) in cols.iter().enumerate() {
            let mut acc = [0f32; 3];
            for &(i, wt) in taps {
                acc[0] += row[i * 3] as f32 * wt;
                acc[1] += row[i * 3 + 1] as f32 * wt;
                acc[2] += row[i * 3 + 2] as f32 * wt;
            }
            out[x * 3..x * 3 + 3].copy_from_slice(&acc);
        }
    }
    let mut out = vec![0f32; h * w * 3];
    for (y, taps) in rows.iter().enumerate() {
        let dst = &mut out[y * w * 3..(y + 1) * w * 3];
        for &(i, wt) in taps {
            let srow = &tmp[i * w * 3..(i + 1) * w * 3];
            for (d, s) in dst.iter_mut().zip(srow) {
                *d += s * wt;
            }
        }
        for d in dst.iter_mut() {
            *d /= 255.0;
        }
    }
    out
}

/// For each output index, the source indices and weights (summing to 1).
fn axis_weights(src: usize, dst: usize) -> Vec<Vec<(usize, f32)>> {
    let ratio = src as f32 / dst as f32;
    (0..dst)
        .map(|o| {
            let mut taps = Vec::new();
            if ratio > 1.0 {
                // Box filter over the footprint [o, o+1) * ratio, partial pixels weighted.
                let a = o as f32 * ratio;
                let b = a + ratio;
                let mut i = a.floor() as usize;
                while (i as f32) < b && i < src {
                    let lo = (i as f32).max(a);
                    let hi = ((i + 1) as f32).min(b);
                    if hi > lo {
                        taps.push((i, (hi - lo) / ratio));
                    }
                    i += 1;
                }
            } else {
                let c = ((o as f32 + 0.5) * ratio - 0.5).max(0.0);
                let i0 = (c.floor() as usize).min(src - 1);
                let i1 = (i0 + 1).min(src - 1);
                let t = c - i0 as f32;
                taps.push((i0, 1.0 - t));
                taps.push((i1, t));
            }
            let sum: f32 = taps.iter().map(|t| t.1).sum();
            for t in &mut taps {
                t.1 /= sum;
            }
            taps
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wide_frame_gets_a_short_input() {
        let lb = Letterbox::fit(768, 432, 416);
        assert_eq!((lb.input_width, lb.input_height), (416, 256));
        assert!((lb.scale - 416.0 / 768.0).abs() < 1e-6);
        assert_eq!(lb.pad_x_px, 0.0);
        assert_eq!(lb.pad_y_px, 11.0);
        let sq = Letterbox::square(768, 432, 416);
        assert_eq!((sq.input_width, sq.input_height), (416, 416));
    }

    #[test]
    fn boxes_round_trip_through_the_letterbox() {
        for lb in [
            Letterbox::fit(768, 432, 416),
            Letterbox::square(200, 640, 320),
            Letterbox::fit(97, 131, 416),
        ] {
            let b = BoxPx::from_xywh([12.5, 40.0, 33.0, 21.0]);
            let back = lb.image_from_input(&lb.input_from_image(&b));
            for (u, v) in b.xywh().iter().zip(back.xywh()) {
                assert!((u - v).abs() < 1e-3, "{lb:?}");
            }
        }
    }

    #[test]
    fn the_image_lands_where_the_letterbox_says() {
        // A white square on black: its place in the input matches input_from_image.
        let mut img = RgbImage::new(200, 100);
        for y in 40..60 {
            for x in 120..160 {
                img.put_pixel(x, y, image::Rgb([255, 255, 255]));
            }
        }
        let lb = Letterbox::square(200, 100, 128);
        let t = lb.apply(&img);
        let b = lb.input_from_image(&BoxPx::from_xywh([120.0, 40.0, 40.0, 20.0]));
        let at = |x: f32, y: f32| t.values[(y as usize) * t.width + x as usize];
        let [cx, cy] = b.center();
        assert!(at(cx, cy) > 0.99);
        assert!(at(b.x - 2.0, cy) < 0.01);
        assert_eq!(at(1.0, 1.0), PAD_VALUE);
        // A flat image stays flat through the area filter.
        let grey = RgbImage::from_pixel(77, 53, image::Rgb([100, 100, 100]));
        for v in resize_area(&grey, 40, 29) {
            assert!((v - 100.0 / 255.0).abs() < 1e-4);
        }
    }
}
