//! How far the real water-meter crops' own labels disagree: crops that show the pointer in
//! the same place (their red pointer masks coincide) should carry the same label, so the
//! spread of their labels is a floor under any reader's error against them, and the spread
//! of the readings on the same pairs is the reader's own scatter.

use std::collections::HashMap;

use image::RgbImage;
use serde::Serialize;

/// Crops whose pointer masks overlap by at least this IoU count as the same pointer
/// position. The labels' spread stops falling as the threshold rises while the readings'
/// goes on (pairs' mean differences, labels / readings: 0.093 / 0.059 at 0.9, 0.063 /
/// 0.020 at 0.95, 0.059 / 0.012 at 0.97), so at 0.97 the pairs' pointers are in the
/// same place to well within a label's resolution.
pub const SAME_POINTER_IOU: f64 = 0.97;

/// A crop: its design and size (pairs are only sought within one), label, reading, mask.
pub struct Crop {
    pub group: String,
    pub label: f64,
    pub reading: Option<f64>,
    pub mask: PointerMask,
}

/// The crop's strongly red pixels (red above green and blue by more than 60 of 255), one
/// bit each: the pointer, with no help from the reader.
pub struct PointerMask {
    width: u32,
    height: u32,
    bits: Vec<u64>,
}

impl PointerMask {
    pub fn of(image: &RgbImage) -> PointerMask {
        let (width, height) = image.dimensions();
        let n = (width * height) as usize;
        let mut bits = vec![0u64; n.div_ceil(64)];
        for (i, p) in image.pixels().enumerate() {
            let [r, g, b] = p.0;
            if r as i32 - g.max(b) as i32 > 60 {
                bits[i / 64] |= 1 << (i % 64);
            }
        }
        PointerMask {
            width,
            height,
            bits,
        }
    }

    /// Intersection over union with `other`; `None` for masks of different sizes or two
    /// empty ones.
    pub fn iou(&self, other: &PointerMask) -> Option<f64> {
        if (self.width, self.height) != (other.width, other.height) {
            return None;
        }
        let (mut inter, mut union) = (0u32, 0u32);
        for (a, b) in self.bits.iter().zip(&other.bits) {
            inter += (a & b).count_ones();
            union += (a | b).count_ones();
        }
        (union > 0).then(|| inter as f64 / union as f64)
    }
}

/// The labels' and the readings' disagreement over pairs of crops showing the same pointer.
#[derive(Debug, Serialize, PartialEq)]
pub struct LabelConsistency {
    /// Pairs of crops (same design and size) whose pointer masks overlap by the IoU below.
    pub pairs: usize,
    pub crops: usize,
    pub mask_iou: f64,
    /// Mean absolute and root-mean-square difference of the pairs' labels, dial units.
    pub label_diff_mean_abs: f64,
    pub label_diff_rms: f64,
    /// Share of the pairs whose labels differ by 0.2 or more.
    pub label_diff_0_2_share: f64,
    /// The same for the readings, over the pairs where both crops were read.
    pub reading_diff_mean_abs: f64,
    pub reading_diff_rms: f64,
}

/// Difference on the dial, wrapping at 10.
fn dial_diff(a: f64, b: f64) -> f64 {
    (a - b + 5.0).rem_euclid(10.0) - 5.0
}

/// Mean absolute and root-mean-square value of differences. The RMS is about zero, not
/// about the differences' mean: the order within a pair is arbitrary.
fn spread(diffs: &[f64]) -> (f64, f64) {
    let n = diffs.len().max(1) as f64;
    let mean_abs = diffs.iter().map(|d| d.abs()).sum::<f64>() / n;
    let rms = (diffs.iter().map(|d| d * d).sum::<f64>() / n).sqrt();
    (mean_abs, rms)
}

pub fn label_consistency(crops: &[Crop], min_iou: f64) -> LabelConsistency {
    let mut groups: HashMap<&str, Vec<usize>> = HashMap::new();
    for (i, c) in crops.iter().enumerate() {
        groups.entry(&c.group).or_default().push(i);
    }
    let (mut labels, mut readings) = (Vec::new(), Vec::new());
    let mut used = vec![false; crops.len()];
    for members in groups.values() {
        for (k, &i) in members.iter().enumerate() {
            for &j in &members[k + 1..] {
                let (a, b) = (&crops[i], &crops[j]);
                if a.mask.iou(&b.mask).is_none_or(|iou| iou < min_iou) {
                    continue;
                }
                used[i] = true;
                used[j] = true;
                labels.push(dial_diff(a.label, b.label));
                if let (Some(x), Some(y)) = (a.reading, b.reading) {
                    readings.push(dial_diff(x, y));
                }
            }
        }
    }
    let (label_diff_mean_abs, label_diff_rms) = spread(&labels);
    let (reading_diff_mean_abs, reading_diff_rms) = spread(&readings);
    LabelConsistency {
        pairs: labels.len(),
        crops: used.iter().filter(|&&u| u).count(),
        mask_iou: min_iou,
        label_diff_mean_abs,
        label_diff_rms,
        // Labels are tenths: a difference of 0.2 may come out as 0.19999.
        label_diff_0_2_share: labels.iter().filter(|d| d.abs() > 0.2 - 1e-6).count() as f64
            / labels.len().max(1) as f64,
        reading_diff_mean_abs,
        reading_diff_rms,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A white crop with a red bar from column `x0` to `x1`.
    fn crop(x0: u32, x1: u32) -> RgbImage {
        RgbImage::from_fn(40, 30, |x, y| {
            if (x0..x1).contains(&x) && (10..20).contains(&y) {
                image::Rgb([220, 30, 20])
            } else {
                image::Rgb([240, 240, 236])
            }
        })
    }

    fn at(group: &str, label: f64, reading: f64, bar: (u32, u32)) -> Crop {
        Crop {
            group: group.into(),
            label,
            reading: Some(reading),
            mask: PointerMask::of(&crop(bar.0, bar.1)),
        }
    }

    #[test]
    fn masks_overlap_by_their_shared_red_pixels() {
        let a = PointerMask::of(&crop(0, 20));
        let b = PointerMask::of(&crop(10, 30));
        // 10 shared columns of 30 covered.
        assert!((a.iou(&b).unwrap() - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(a.iou(&a), Some(1.0));
        let blank = PointerMask::of(&crop(0, 0));
        assert_eq!(blank.iou(&blank), None);
        let other_size = PointerMask::of(&RgbImage::new(30, 30));
        assert_eq!(a.iou(&other_size), None);
    }

    #[test]
    fn only_pairs_of_one_group_showing_the_same_pointer_count() {
        let crops = vec![
            // The same pointer labelled 9.9 and 0.2: 0.3 apart across the wrap.
            at("a", 9.9, 0.05, (5, 25)),
            at("a", 0.2, 0.0, (5, 25)),
            // Another place in the same group, and the same place in another group.
            at("a", 4.0, 4.0, (15, 35)),
            at("b", 5.0, 5.0, (5, 25)),
        ];
        let c = label_consistency(&crops, SAME_POINTER_IOU);
        assert_eq!((c.pairs, c.crops), (1, 2));
        assert!((c.label_diff_mean_abs - 0.3).abs() < 1e-9, "{c:?}");
        assert!((c.label_diff_rms - 0.3).abs() < 1e-9, "{c:?}");
        assert!((c.reading_diff_mean_abs - 0.05).abs() < 1e-9, "{c:?}");
        assert_eq!(c.label_diff_0_2_share, 1.0);
    }
}
