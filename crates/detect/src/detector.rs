//! The detector: weights loaded once, then boxes per frame.

use std::path::Path;

use image::RgbImage;

use crate::arch::{ANCHORS_PER_SCALE, STRIDES};
use crate::boxes::{BoxPx, non_maximum_suppression};
use crate::decode::{Candidate, decode_map};
use crate::error::DetectError;
use crate::letterbox::Letterbox;
use crate::net::Network;
use crate::weights::DetectorWeights;

/// How to detect.
#[derive(Debug, Clone)]
pub struct DetectOptions {
    /// Lowest score reported (the paper's objectness threshold, 0.5).
    pub threshold: f32,
    /// Boxes overlapping a better one by more than this IoU are dropped.
    pub nms_iou: f32,
    /// Longer side of the network input, pixels (416 as in the paper; the shorter side is
    /// the frame's, scaled, rounded up to a multiple of 32).
    pub input_long_side_px: usize,
    /// At most this many detections per frame.
    pub max_detections: usize,
}

impl Default for DetectOptions {
    fn default() -> Self {
        Self {
            threshold: 0.5,
            nms_iou: 0.45,
            input_long_side_px: 416,
            max_detections: 32,
        }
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
        if options.input_long_side_px < 32 || options.input_long_side_px > 4096 {
            return Err(DetectError::BadInput {
                reason: format!(
                    "input side {} px: must be 32 to 4096",
                    options.input_long_side_px
                ),
            });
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
        let letterbox = Letterbox::fit(
            frame.width(),
            frame.height(),
            self.options.input_long_side_px,
        );
        let input = letterbox.apply(frame);
        let heads = self.net.forward(&input);
        let num_classes = self.classes.len();
        let mut candidates: Vec<Candidate> = Vec::new();
        for (s, map) in [&heads.coarse, &heads.fine].into_iter().enumerate() {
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
        non_maximum_suppression(&boxes, &scores, self.options.nms_iou)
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
