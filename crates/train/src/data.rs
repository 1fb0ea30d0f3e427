//! Training examples: simulator dataset folders (`gaugebot dataset --task detect`) loaded
//! into memory, and their augmentation into network inputs (domain randomisation).

use std::fs;
use std::path::Path;

use gaugebot_detect::boxes::BoxPx;
use gaugebot_detect::letterbox::{PAD_VALUE, resize_area};
use gaugebot_sim::dataset::LabelLine;
use image::RgbImage;
use rayon::prelude::*;

use crate::error::TrainError;
use gaugebot_sim::rng::Rng;

/// Single-precision draws, for pixel work.
trait F32Draws {
    fn rangef(&mut self, lo: f32, hi: f32) -> f32;
    fn unitf(&mut self) -> f32;
    fn normalf(&mut self) -> f32;
}

impl F32Draws for Rng {
    fn rangef(&mut self, lo: f32, hi: f32) -> f32 {
        self.range(lo as f64, hi as f64) as f32
    }
    fn unitf(&mut self) -> f32 {
        self.unit() as f32
    }
    fn normalf(&mut self) -> f32 {
        self.normal() as f32
    }
}

/// A gauge that must be visible at least this much to be a positive; less visible ones are
/// neither positives nor negatives (ignored).
pub const MIN_VISIBLE_FRACTION: f64 = 0.25;
/// Boxes smaller than this in the network input are ignored rather than learned.
pub const MIN_BOX_SIDE_PX: f32 = 4.0;

/// A box with its class, or `None` for a region to ignore.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelledBox {
    /// The box, pixels.
    pub bbox: BoxPx,
    /// Class index, `None` to ignore.
    pub class: Option<usize>,
}

/// One training frame.
#[derive(Debug, Clone)]
pub struct Example {
    /// The frame.
    pub image: RgbImage,
    /// Its gauges, image pixels.
    pub boxes: Vec<LabelledBox>,
}

/// The class of a gauge type: its own when `classes` names it, else the generic `gauge`
/// (index 0).
pub fn class_of(gauge_type: &str, classes: &[String]) -> usize {
    classes.iter().position(|c| c == gauge_type).unwrap_or(0)
}

/// Loads every image of a dataset folder with its boxes.
pub fn load_dataset(dir: &Path, classes: &[String]) -> Result<Vec<Example>, TrainError> {
    let labels_path = dir.join("labels.jsonl");
    let text = fs::read_to_string(&labels_path).map_err(|source| TrainError::Io {
        path: labels_path.clone(),
        source,
    })?;
    let lines: Vec<LabelLine> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .enumerate()
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| TrainError::BadData {
                reason: format!("{} line {}: {e}", labels_path.display(), i + 1),
            })
        })
        .collect::<Result<_, _>>()?;
    lines
        .par_iter()
        .map(|line| {
            let path = dir.join(&line.file);
            let image = image::open(&path)
                .map_err(|e| TrainError::BadData {
                    reason: format!("{}: {e}", path.display()),
                })?
                .to_rgb8();
            let boxes = line
                .gauges
                .iter()
                .map(|g| LabelledBox {
                    bbox: BoxPx::from_xywh(g.bbox_px.map(|v| v as f32)),
                    class: (g.visible_fraction >= MIN_VISIBLE_FRACTION)
                        .then(|| class_of(&g.gauge_type, classes)),
                })
                .collect();
            Ok(Example { image, boxes })
        })
        .collect()
}

/// How examples are turned into inputs.
#[derive(Debug, Clone)]
pub struct AugmentOptions {
    /// Side of the square crop fed to the network, pixels.
    pub input_px: usize,
    /// Longer side of the frame at inference, pixels (the detector's default input): crops
    /// are taken around this scale, so objects have the sizes they will have at inference.
    pub inference_long_side_px: usize,
    /// Random rescaling around the inference scale, as `[min, max]` factors.
    pub scale_range: [f32; 2],
    /// Chance that a crop is centred near a gauge rather than anywhere.
    pub gauge_crop_chance: f32,
    /// Chance that a large gauge is instead scaled to fill most of the crop (45-98 % of its
    /// side), as in the servo's last, zoomed-in steps and in close-up photos.
    pub fill_chance: f32,
    /// Largest share of the crop's side a filled gauge may take; above 1 its rim is cut by
    /// the crop's edges, as in tight close-up crops.
    pub fill_max: f32,
    /// Chance that a crop is seen through a lower resolution (shrunk 1.5-4.5 times and
    /// blown up again): a small camera crop letterboxed up to the network's input, or a
    /// defocused view.
    pub soften_chance: f32,
    /// Chance that a crop is JPEG-compressed (quality 20-85), at the lower resolution when
    /// it is softened, as a camera compresses before anything enlarges the picture.
    pub jpeg_chance: f32,
}

impl Default for AugmentOptions {
    fn default() -> Self {
        Self {
            input_px: 224,
            inference_long_side_px: gaugebot_detect::DetectOptions::default().input_long_side_px,
            scale_range: [0.55, 1.9],
            gauge_crop_chance: 0.75,
            fill_chance: 0.2,
            fill_max: 1.08,
            soften_chance: 0.25,
            jpeg_chance: 0.3,
        }
    }
}

/// A network input with its boxes in input pixels.
#[derive(Debug, Clone)]
pub struct Augmented {
    /// Planar RGB in 0..1, `3 x side x side`.
    pub values: Vec<f32>,
    /// Boxes, input pixels.
    pub boxes: Vec<LabelledBox>,
}

/// One augmented crop of `example`: rescaled around the inference scale with the detector's
/// own area filter, cropped (near a gauge or anywhere), flipped, with colour, white-balance,
/// exposure, grey-scale and noise changes.
pub fn augment(example: &Example, options: &AugmentOptions, rng: &mut Rng) -> Augmented {
    let (w, h) = (example.image.width() as f32, example.image.height() as f32);
    let side = options.input_px;
    let base = options.inference_long_side_px as f32 / w.max(h);
    let [lo, hi] = options.scale_range;
    let positives: Vec<&LabelledBox> = example.boxes.iter().filter(|b| b.class.is_some()).collect();
    // Only gauges that are large in the frame are blown up, so that a filled crop stays sharp.
    let large: Vec<&LabelledBox> = positives
        .iter()
        .copied()
        .filter(|b| b.bbox.w.min(b.bbox.h) >= 60.0)
        .collect();
    let fill = (!large.is_empty() && rng.unitf() < options.fill_chance)
        .then(|| large[rng.below(large.len())]);
    let scale = match fill {
        Some(b) => rng.rangef(0.45, options.fill_max) * side as f32 / b.bbox.w.max(b.bbox.h),
        None => base * rng.rangef(lo.ln(), hi.ln()).exp(),
    };
    let (sw, sh) = (
        ((w * scale).round() as usize).max(1),
        ((h * scale).round() as usize).max(1),
    );
    let scaled = resize_area(&example.image, sw, sh);
    // Crop origin in scaled pixels (may be negative or beyond: padding).
    let (ox, oy) = if let Some(b) = fill {
        let [cx, cy] = b.bbox.center();
        let (bw, bh) = (b.bbox.w * scale, b.bbox.h * scale);
        // Anywhere inside the crop; a gauge larger than the crop is cut on random sides.
        let mut origin = |centre: f32, extent: f32| {
            let slack = side as f32 - extent;
            let left = centre * scale - extent / 2.0;
            if slack >= 0.0 {
                left - rng.rangef(0.0, slack)
            } else {
                left + rng.rangef(0.0, -slack)
            }
        };
        (origin(cx, bw), origin(cy, bh))
    } else if !positives.is_empty() && rng.unitf() < options.gauge_crop_chance {
        let b = positives[rng.below(positives.len())];
        let [cx, cy] = b.bbox.center();
        let (cx, cy) = (cx * scale, cy * scale);
        let margin = side as f32 * 0.1;
        (
            cx - rng.rangef(margin, side as f32 - margin),
            cy - rng.rangef(margin, side as f32 - margin),
        )
    } else {
        (
            rng.rangef(-0.1 * side as f32, (sw as f32 - 0.9 * side as f32).max(0.0)),
            rng.rangef(-0.1 * side as f32, (sh as f32 - 0.9 * side as f32).max(0.0)),
        )
    };
    let (ox, oy) = (ox.round() as i64, oy.round() as i64);
    let flip = rng.unitf() < 0.5;
    let mut values = vec![PAD_VALUE; 3 * side * side];
    for v in 0..side {
        let sy = v as i64 + oy;
        if sy < 0 || sy >= sh as i64 {
            continue;
        }
        for u in 0..side {
            let sx = u as i64 + ox;
            if sx < 0 || sx >= sw as i64 {
                continue;
            }
            let dst_u = if flip { side - 1 - u } else { u };
            let src = (sy as usize * sw + sx as usize) * 3;
            for c in 0..3 {
                values[c * side * side + v * side + dst_u] = scaled[src + c];
            }
        }
    }
    recolour(&mut values, side * side, rng);
    degrade(&mut values, side, options, rng);
    let boxes = example
        .boxes
        .iter()
        .filter_map(|b| {
            let moved = BoxPx {
                x: b.bbox.x * scale - ox as f32,
                y: b.bbox.y * scale - oy as f32,
                w: b.bbox.w * scale,
                h: b.bbox.h * scale,
            };
            let clipped = moved.clipped(side as f32, side as f32);
            if clipped.area() <= 0.0 {
                return None;
            }
            let clipped = if flip {
                BoxPx {
                    x: side as f32 - clipped.x - clipped.w,
                    ..clipped
                }
            } else {
                clipped
            };
            // A gauge cut by the crop border is learned only when most of it is inside.
            let mostly_inside = clipped.area() >= 0.6 * moved.area();
            let big_enough = clipped.w >= MIN_BOX_SIDE_PX && clipped.h >= MIN_BOX_SIDE_PX;
            Some(LabelledBox {
                bbox: clipped,
                class: b.class.filter(|_| mostly_inside && big_enough),
            })
        })
        .collect();
    Augmented { values, boxes }
}

/// Colour changes of real cameras: white balance, exposure, contrast, saturation, gamma,
/// sometimes grey-scale, and sensor noise.
fn recolour(values: &mut [f32], plane: usize, rng: &mut Rng) {
    let gains = [
        rng.rangef(0.8, 1.2),
        rng.rangef(0.9, 1.1),
        rng.rangef(0.8, 1.2),
    ];
    let exposure = rng.rangef(0.55, 1.45);
    let contrast = rng.rangef(0.65, 1.3);
    let saturation = if rng.unitf() < 0.1 {
        0.0
    } else {
        rng.rangef(0.5, 1.4)
    };
    let gamma = rng.rangef(0.75, 1.35);
    let noise = if rng.unitf() < 0.5 {
        rng.rangef(0.0, 0.04)
    } else {
        0.0
    };
    let (r, rest) = values.split_at_mut(plane);
    let (g, b) = rest.split_at_mut(plane);
    for i in 0..plane {
        let mut px = [r[i] * gains[0], g[i] * gains[1], b[i] * gains[2]];
        let grey = 0.299 * px[0] + 0.587 * px[1] + 0.114 * px[2];
        for p in &mut px {
            let mut v = grey + (*p - grey) * saturation;
            v = (v * exposure - 0.5) * contrast + 0.5;
            v = v.clamp(0.0, 1.0).powf(gamma);
            if noise > 0.0 {
                v += noise * rng.normalf();
            }
            *p = v.clamp(0.0, 1.0);
        }
        r[i] = px[0];
        g[i] = px[1];
        b[i] = px[2];
    }
}

/// Resolution and compression losses of real cameras: with some chance the crop is shrunk
/// and enlarged again (bilinear), and JPEG-compressed, at the shrunk size when shrunk.
fn degrade(values: &mut [f32], side: usize, options: &AugmentOptions, rng: &mut Rng) {
    let soften = rng.unitf() < options.soften_chance;
    let jpeg = rng.unitf() < options.jpeg_chance;
    if !soften && !jpeg {
        return;
    }
    let plane = side * side;
    let mut image = RgbImage::from_fn(side as u32, side as u32, |x, y| {
        let i = y as usize * side + x as usize;
        image::Rgb(
            [0, 1, 2].map(|c| (values[c * plane + i] * 255.0).round().clamp(0.0, 255.0) as u8),
        )
    });
    let small_side = if soften {
        let factor = rng.rangef(1.5f32.ln(), 4.5f32.ln()).exp();
        ((side as f32 / factor).round() as u32).max(8)
    } else {
        side as u32
    };
    if soften {
        let reduced = resize_area(&image, small_side as usize, small_side as usize);
        image = RgbImage::from_fn(small_side, small_side, |x, y| {
            let i = (y * small_side + x) as usize * 3;
            image::Rgb([0, 1, 2].map(|c| (reduced[i + c] * 255.0).round().clamp(0.0, 255.0) as u8))
        });
    }
    if jpeg {
        let quality = rng.rangef(20.0, 85.0).round() as u8;
        let mut bytes = Vec::new();
        let encoded = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
            .encode_image(&image)
            .is_ok();
        if let Some(decoded) = encoded
            .then(|| image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg).ok())
            .flatten()
        {
            image = decoded.to_rgb8();
        }
    }
    // Enlarged (or copied) back with the letterbox's own filter, as at inference.
    let back = resize_area(&image, side, side);
    for i in 0..plane {
        for c in 0..3 {
            values[c * plane + i] = back[i * 3 + c];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn example() -> Example {
        let mut image = RgbImage::from_pixel(768, 432, image::Rgb([40, 40, 40]));
        for y in 200..260 {
            for x in 300..360 {
                image.put_pixel(x, y, image::Rgb([250, 250, 250]));
            }
        }
        Example {
            image,
            boxes: vec![LabelledBox {
                bbox: BoxPx::from_xywh([300.0, 200.0, 60.0, 60.0]),
                class: Some(0),
            }],
        }
    }

    #[test]
    fn augmented_boxes_follow_the_pixels() {
        let ex = example();
        let options = AugmentOptions::default();
        for seed in 0..20 {
            let mut rng = Rng::new(seed);
            let a = augment(&ex, &options, &mut rng);
            let side = options.input_px;
            for b in a.boxes.iter().filter(|b| b.class.is_some()) {
                let [cx, cy] = b.bbox.center();
                let lum = |x: f32, y: f32| {
                    let i = (y as usize).min(side - 1) * side + (x as usize).min(side - 1);
                    (a.values[i] + a.values[side * side + i] + a.values[2 * side * side + i]) / 3.0
                };
                let inside = lum(cx, cy);
                let outside = lum((b.bbox.x - 3.0).max(0.0), cy);
                assert!(
                    inside > outside + 0.1 || b.bbox.x < 3.0,
                    "seed {seed}: {inside} vs {outside} at {:?}",
                    b.bbox
                );
            }
        }
    }

    #[test]
    fn softened_crops_lose_fine_detail() {
        // A one-pixel checkerboard: shrinking averages it to grey.
        let side = 64;
        let plane = side * side;
        let board: Vec<f32> = (0..3 * plane)
            .map(|i| ((i % side + (i / side) % side) % 2) as f32)
            .collect();
        let detail = |v: &[f32]| {
            v[..plane]
                .windows(2)
                .map(|w| (w[1] - w[0]).abs())
                .sum::<f32>()
                / plane as f32
        };
        let options = AugmentOptions {
            soften_chance: 1.0,
            jpeg_chance: 0.0,
            ..AugmentOptions::default()
        };
        let mut values = board.clone();
        degrade(&mut values, side, &options, &mut Rng::new(3));
        assert!(detail(&board) > 0.9);
        assert!(detail(&values) < 0.2, "{}", detail(&values));
        // JPEG alone keeps the picture: a smooth ramp comes back within a few levels.
        let ramp: Vec<f32> = (0..3 * plane)
            .map(|i| (i % side) as f32 / side as f32)
            .collect();
        let options = AugmentOptions {
            soften_chance: 0.0,
            jpeg_chance: 1.0,
            ..AugmentOptions::default()
        };
        let mut values = ramp.clone();
        degrade(&mut values, side, &options, &mut Rng::new(4));
        let worst = ramp
            .iter()
            .zip(&values)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 0.06, "{worst}");
        assert!(values != ramp, "the crop was not compressed at all");
    }

    #[test]
    fn gauge_types_map_to_their_class_or_the_generic_one() {
        let classes: Vec<String> = ["gauge", "paper-type1"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(class_of("paper-type1", &classes), 1);
        assert_eq!(class_of("something-else", &classes), 0);
    }
}
