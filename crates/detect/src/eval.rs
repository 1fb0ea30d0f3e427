//! Evaluation as in the seed paper (PASCAL VOC matching, ROC curves).
//!
//! A detection is a true positive when it overlaps a not-yet-matched ground-truth box by IoU
//! at least 0.5, greedily in order of score; otherwise it is a false positive. Ground truth
//! marked `difficult` (barely visible, tiny) neither counts as missed nor makes a detection
//! on it false. The false positive rate is counted per frame (false positives / frames),
//! the true positive rate per gauge (found / gauges).

use crate::boxes::{BoxPx, iou};

/// VOC's overlap for a match.
pub const MATCH_IOU: f32 = 0.5;

/// A ground-truth gauge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth {
    /// Box, pixels.
    pub bbox: BoxPx,
    /// Excluded from the counts.
    pub difficult: bool,
}

/// One frame's detections (box and score) and truth.
#[derive(Debug, Clone, Default)]
pub struct FrameResult {
    /// Detections with scores, any order.
    pub detections: Vec<(BoxPx, f32)>,
    /// Ground truth.
    pub truths: Vec<GroundTruth>,
}

/// What a frame's detections at a score floor came to.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameMatch {
    /// Matched gauges, one flag per truth.
    pub found: Vec<bool>,
    /// The false positives, box and score, by falling score.
    pub false_alarms: Vec<(BoxPx, f32)>,
}

/// Matches the detections scoring at least `min_score` to the truth.
pub fn match_frame(frame: &FrameResult, min_score: f32) -> FrameMatch {
    let mut dets: Vec<&(BoxPx, f32)> = frame
        .detections
        .iter()
        .filter(|d| d.1 >= min_score)
        .collect();
    dets.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut found = vec![false; frame.truths.len()];
    let mut false_alarms = Vec::new();
    for &(bbox, score) in dets {
        let best = frame
            .truths
            .iter()
            .enumerate()
            .filter(|(i, _)| !found[*i])
            .map(|(i, t)| (i, iou(&bbox, &t.bbox)))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((i, v)) if v >= MATCH_IOU => found[i] = true,
            _ => {
                // A box on an already-matched or difficult gauge is not a false alarm of a
                // camera aimer, but VOC counts duplicates as false; so do we, except on
                // difficult truth.
                let on_difficult = frame
                    .truths
                    .iter()
                    .any(|t| t.difficult && iou(&bbox, &t.bbox) >= MATCH_IOU);
                if !on_difficult {
                    false_alarms.push((bbox, score));
                }
            }
        }
    }
    FrameMatch {
        found,
        false_alarms,
    }
}

/// A point of the ROC curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RocPoint {
    /// Score floor.
    pub threshold: f32,
    /// Found share of the (not difficult) gauges.
    pub tpr: f64,
    /// False positives per frame.
    pub fpr: f64,
}

/// A ROC curve over a test set.
#[derive(Debug, Clone, PartialEq)]
pub struct Roc {
    /// Points by falling threshold (rising rates).
    pub points: Vec<RocPoint>,
    /// Gauges counted.
    pub positives: usize,
    /// Frames.
    pub frames: usize,
}

/// Totals over a test set at one threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Counts {
    /// Counted (not difficult) gauges found.
    pub found: usize,
    /// Counted gauges.
    pub positives: usize,
    /// False positives.
    pub false_positives: usize,
}

/// The totals of [`match_frame`] over `frames`.
pub fn counts_at(frames: &[FrameResult], threshold: f32) -> Counts {
    let mut found = 0;
    let mut positives = 0;
    let mut fp = 0;
    for f in frames {
        let m = match_frame(f, threshold);
        for (t, hit) in f.truths.iter().zip(&m.found) {
            if !t.difficult {
                positives += 1;
                found += usize::from(*hit);
            }
        }
        fp += m.false_alarms.len();
    }
    Counts {
        found,
        positives,
        false_positives: fp,
    }
}

/// The rates at one threshold.
pub fn point_at(frames: &[FrameResult], threshold: f32) -> RocPoint {
    let Counts {
        found,
        positives,
        false_positives: fp,
    } = counts_at(frames, threshold);
    RocPoint {
        threshold,
        tpr: if positives == 0 {
            1.0
        } else {
            found as f64 / positives as f64
        },
        fpr: fp as f64 / frames.len().max(1) as f64,
    }
}

/// The ROC curve: one point per threshold from 0.99 down to 0.01 in steps of 0.01, plus
/// the finer steps near 1 where a good detector's curve bends.
pub fn roc(frames: &[FrameResult]) -> Roc {
    let mut thresholds: Vec<f32> = (1..100).rev().map(|i| i as f32 / 100.0).collect();
    thresholds.splice(0..0, [0.9999, 0.999, 0.998, 0.995]);
    let points: Vec<RocPoint> = thresholds.iter().map(|&t| point_at(frames, t)).collect();
    let positives = frames
        .iter()
        .flat_map(|f| &f.truths)
        .filter(|t| !t.difficult)
        .count();
    Roc {
        points,
        positives,
        frames: frames.len(),
    }
}

impl Roc {
    /// The interpolated TPR at a false positive rate: the best TPR of any threshold whose
    /// rate does not exceed it (the paper's Table II).
    pub fn tpr_at_fpr(&self, fpr: f64) -> f64 {
        self.points
            .iter()
            .filter(|p| p.fpr <= fpr + 1e-12)
            .map(|p| p.tpr)
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(x: f32, y: f32, s: f32) -> BoxPx {
        BoxPx::from_xywh([x, y, s, s])
    }

    #[test]
    fn voc_matching_counts_hits_duplicates_and_misses() {
        let frame = FrameResult {
            detections: vec![
                (b(0.0, 0.0, 10.0), 0.9),
                (b(1.0, 0.0, 10.0), 0.8),   // duplicate of the first: false
                (b(100.0, 0.0, 10.0), 0.7), // on the difficult gauge: neither
                (b(51.0, 50.0, 10.0), 0.4), // hits the second gauge, below 0.5
            ],
            truths: vec![
                GroundTruth {
                    bbox: b(0.0, 0.0, 10.0),
                    difficult: false,
                },
                GroundTruth {
                    bbox: b(50.0, 50.0, 10.0),
                    difficult: false,
                },
                GroundTruth {
                    bbox: b(100.0, 0.0, 10.0),
                    difficult: true,
                },
            ],
        };
        let m = match_frame(&frame, 0.5);
        // The difficult gauge is matched (so not a false alarm) but never counted.
        assert_eq!(m.found, vec![true, false, true]);
        assert_eq!(
            m.false_alarms,
            vec![(b(1.0, 0.0, 10.0), 0.8)],
            "the duplicate is false, the box on the difficult gauge no false alarm"
        );
        let m = match_frame(&frame, 0.0);
        assert_eq!(m.found, vec![true, true, true]);
        let p = point_at(std::slice::from_ref(&frame), 0.5);
        assert_eq!(p.tpr, 0.5);
        assert_eq!(p.fpr, 1.0);
        let r = roc(&[frame]);
        assert_eq!(r.positives, 2);
        assert_eq!(r.tpr_at_fpr(1.0), 1.0);
        assert_eq!(r.tpr_at_fpr(0.5), 0.5);
    }

    #[test]
    fn a_perfect_detector_has_full_tpr_at_zero_fpr() {
        let frames: Vec<FrameResult> = (0..5)
            .map(|i| FrameResult {
                detections: vec![(b(i as f32, 0.0, 20.0), 0.99)],
                truths: vec![GroundTruth {
                    bbox: b(i as f32, 0.0, 20.0),
                    difficult: false,
                }],
            })
            .collect();
        let r = roc(&frames);
        assert_eq!(r.tpr_at_fpr(0.0), 1.0);
        // No detections: nothing found, no false positives.
        let empty: Vec<FrameResult> = frames
            .iter()
            .map(|f| FrameResult {
                detections: vec![],
                truths: f.truths.clone(),
            })
            .collect();
        assert_eq!(roc(&empty).tpr_at_fpr(0.01), 0.0);
    }
}
