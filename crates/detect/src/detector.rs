//! The detector: weights loaded once, then boxes per frame.

use std::path::Path;

use image::RgbImage;

use crate::arch::{ANCHORS_PER_SCALE, STRIDES};
use crate::boxes::{BoxPx, drop_nested, non_maximum_suppression};
use crate::decode::{Candidate, decode_map};
use crate::error::DetectError;
use crate::letterbox::Letterbox;
use crate::net::Network;
use crate::weights::DetectorWeights;

/// Network input sides the detector accepts, pixels.
pub const INPUT_SIDE_RANGE_PX: std::ops::RangeInclusive<usize> = 32..=4096;

/// The network input's default longer side, pixels: 576, not the paper's 416. A 768x432
/// wide view then keeps three quarters of its resolution, and gauges of 16-40 px are found
/// far more often. On the 400 simulated test frames (`gaugebot bench detect --input N`,
/// committed weights), 416 -> 512 took the 16-40 px gauges from 73 to 81 % (earlier
/// weights); 512 -> 576 -> 640 took them 77 -> 80 -> 87 %, the gauges found at score 0.5
/// 91.2 -> 92.9 -> 94.9 %, slight occlusion 92.0 -> 96.6 -> 94.3 %, held-out designs 90.4
/// -> 92.5 -> 95.2 %, false positives per frame 0.038 -> 0.038 -> 0.048 and TPR at FPR
/// 0.005 86.7 -> 86.2 -> 82.2 %. 576 gains everywhere but the strictest rate (two gauges)
/// at about 1.35 times the time (`gaugebot detect` on 60 wide frames, one binary, two
/// cores: median 9.5 -> 12.8 ms; 640: 14.7 ms, at the 15 ms goal).
pub const DEFAULT_INPUT_LONG_SIDE_PX: usize = 576;

/// How to detect.
#[derive(Debug, Clone)]
pub struct DetectOptions {
    /// Lowest score reported (the paper's objectness threshold, 0.5).
    pub threshold: f32,
    /// Boxes overlapping a better one by more than this IoU are dropped. 0.3, not
    /// YOLOv3's 0.45: a small gauge or one cut by the frame's edge often gets a second,
    /// shifted or larger box overlapping the first by 0.3-0.45, a false positive beside a
    /// true one, while gauges side by side overlap far less (`gaugebot bench detect
    /// --nms-iou`: on 200 frames of seed 777, FP per frame at score 0.5 0.060 -> 0.045, TPR
    /// at FPR 0.005 / 0.020 83.9 / 86.0 -> 84.4 / 88.7 %, no gauge lost; then the same on
    /// the 400 test frames, where the real close-ups' false boxes fell 0.024 -> 0.003).
    pub nms_iou: f32,
    /// Longer side of the network input for an image larger than it, pixels (the shorter
    /// side is the frame's, scaled, rounded up to a multiple of 32); see
    /// [`DEFAULT_INPUT_LONG_SIDE_PX`].
    pub input_long_side_px: usize,
    /// Longer side of the network input for an image smaller than it, pixels: a small image
    /// (a close-up crop) is enlarged to this only. Between the two, images keep their size.
    /// A dial filling the input beyond this is too large for the network (1000 real dial
    /// crops of 92-215 px: 97 % found enlarged to 416, 33 % at 512, 54 % at their own size).
    /// Above [`Self::input_long_side_px`] it counts as that.
    pub min_input_long_side_px: usize,
    /// At most this many detections per frame.
    pub max_detections: usize,
    /// A box with more than this share of its area inside a better one is dropped (see
    /// [`drop_nested`]); 1 keeps them all. 0.6: on the real water-meter close-ups the
    /// committed weights' false boxes (hubs, screws, print) fall from 0.15 to 0.024 per crop,
    /// and on 400 simulated wide frames every TPR stays as it was while the false positives
    /// fall from 0.048 to 0.043 per frame (`gaugebot bench detect`; 0.8 left 0.066 per
    /// close-up).
    pub max_inside: f32,
}

impl Default for DetectOptions {
    fn default() -> Self {
        Self {
            threshold: 0.5,
            nms_iou: 0.3,
            input_long_side_px: DEFAULT_INPUT_LONG_SIDE_PX,
            min_input_long_side_px: 416,
            max_detections: 32,
            max_inside: 0.6,
        }
    }
}

impl DetectOptions {
    /// The network input's longer side for an image whose longer side is `image_long_px`:
    /// large images are shrunk to [`Self::input_long_side_px`], small ones enlarged to
    /// [`Self::min_input_long_side_px`], those between kept at their size.
    pub fn input_long_side_for(&self, image_long_px: u32) -> usize {
        (image_long_px as usize).clamp(
            self.min_input_long_side_px.min(self.input_long_side_px),
            self.input_long_side_px,
        )
    }
}

/// A gauge found in a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// Box in the frame's pixels, clipped to the frame.
    pub bbox_px: BoxPx,
    /// Score, 0..1.
    pub score: f32,
    /// Gauge type: a built-in type's name, or `gauge` for a design the detector does not
    /// know by name.
    pub gauge_type: String,
    /// Probability of that type among the detector's classes.
    pub type_probability: f32,
}

/// The YOLOv3-tiny-dw detector.
pub struct Detector {
    net: Network,
    classes: Vec<String>,
    anchors_px: Vec<[f32; 2]>,
    options: DetectOptions,
}

impl Detector {
    /// A detector of these weights.
    pub fn new(weights: &DetectorWeights, options: DetectOptions) -> Result<Self, DetectError> {
        for (name, side) in [
            ("input side", options.input_long_side_px),
            ("smallest input side", options.min_input_long_side_px),
        ] {
            if !INPUT_SIDE_RANGE_PX.contains(&side) {
                let (lo, hi) = INPUT_SIDE_RANGE_PX.into_inner();
                return Err(DetectError::BadInput {
                    reason: format!("{name} {side} px: must be {lo} to {hi}"),
                });
            }
        }
        Ok(Self {
            net: Network::from_weights(weights)?,
            classes: weights.classes.clone(),
            anchors_px: weights.anchors_px.clone(),
            options,
        })
    }

    /// Loads a weight file.
    pub fn load(path: &Path, options: DetectOptions) -> Result<Self, DetectError> {
        Self::new(&DetectorWeights::load(path)?, options)
    }

    /// The class names.
    pub fn classes(&self) -> &[String] {
        &self.classes
    }

    /// The options.
    pub fn options(&self) -> &DetectOptions {
        &self.options
    }

    /// Gauges in `frame` scoring at least the options' threshold, best first.
    pub fn detect(&self, frame: &RgbImage) -> Vec<Detection> {
        self.detect_scored(frame, self.options.threshold)
    }

    /// Gauges scoring at least `min_score` (for ROC curves), best first, after NMS.
    pub fn detect_scored(&self, frame: &RgbImage, min_score: f32) -> Vec<Detection> {
        if frame.width() == 0 || frame.height() == 0 {
            return Vec::new();
        }
        let long_side = self
            .options
            .input_long_side_for(frame.width().max(frame.height()));
        let letterbox = Letterbox::fit(frame.width(), frame.height(), long_side);
        let input = letterbox.apply(frame);
        let heads = self.net.forward(&input);
        let num_classes = self.classes.len();
        let mut candidates: Vec<Candidate> = Vec::new();
        for (s, map) in heads.maps.iter().enumerate() {
            candidates.extend(decode_map(
                &map.values,
                (map.height, map.width),
                STRIDES[s] as f32,
                &self.anchors_px[s * ANCHORS_PER_SCALE..(s + 1) * ANCHORS_PER_SCALE],
                num_classes,
                min_score,
            ));
        }
        let boxes: Vec<BoxPx> = candidates.iter().map(|c| c.bbox).collect();
        let scores: Vec<f32> = candidates.iter().map(|c| c.score).collect();
        let (fw, fh) = (frame.width() as f32, frame.height() as f32);
        let kept = non_maximum_suppression(&boxes, &scores, self.options.nms_iou);
        drop_nested(&kept, &boxes, self.options.max_inside)
            .into_iter()
            .take(self.options.max_detections)
            .filter_map(|i| {
                let c = &candidates[i];
                let bbox = letterbox.image_from_input(&c.bbox).clipped(fw, fh);
                (bbox.area() > 0.0).then(|| Detection {
                    bbox_px: bbox,
                    score: c.score,
                    gauge_type: self.classes[c.class].clone(),
                    type_probability: c.class_probability,
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wide_views_shrink_to_the_input_and_small_crops_enlarge_only_to_the_floor() {
        let o = DetectOptions::default();
        assert_eq!(o.input_long_side_for(768), 576);
        assert_eq!(o.input_long_side_for(4000), 576);
        assert_eq!(o.input_long_side_for(150), 416);
        assert_eq!(o.input_long_side_for(450), 450);
        let small = DetectOptions {
            input_long_side_px: 320,
            ..DetectOptions::default()
        };
        assert_eq!(small.input_long_side_for(150), 320);
        assert_eq!(small.input_long_side_for(768), 320);
        let lb = Letterbox::fit(768, 432, o.input_long_side_for(768));
        assert_eq!((lb.input_width, lb.input_height), (576, 352));
    }
}
