//! The YOLOv3 loss: each gauge is assigned to the anchor (of six, over the paper's two
//! scales) whose shape fits it best and to the cell holding its centre; that prediction
//! learns the box (logistic centre offsets, log-size ratios) and the class; every other
//! prediction learns "no object", except those already overlapping a gauge by IoU 0.5
//! (ignored, as in YOLOv3). With the stride-8 head, a gauge under [`FINEST_MAX_SIDE_PX`] is
//! also assigned to the best of that head's three anchors: the paper's heads learn what they
//! learnt before, and the new head learns the small gauges beside them (non-maximum
//! suppression merges the two boxes at inference).

use burn::prelude::*;
use burn::tensor::TensorData;
use burn::tensor::activation::{log_sigmoid, log_softmax};
use gaugebot_detect::anchors::shape_iou;
use gaugebot_detect::arch::{ANCHORS_PER_SCALE, PAPER_SCALES, STRIDES, values_per_anchor};
use gaugebot_detect::boxes::{BoxPx, intersection, iou};

use crate::data::LabelledBox;

/// A prediction overlapping a gauge by more than this is not punished as a false one.
pub const IGNORE_IOU: f32 = 0.5;

/// Gauges whose longer side is under this many input pixels are the stride-8 head's too
/// (three of its cells; the 16-40 px gauges of a wide view are 11-27 px at a 512 px input).
pub const FINEST_MAX_SIDE_PX: f32 = 24.0;

/// Targets of one output scale, flattened in the network's `[batch, anchor, y, x]` order.
#[derive(Debug, Clone, Default)]
pub struct ScaleTargets {
    /// Objectness target, 0 or 1.
    pub objectness: Vec<f32>,
    /// Weight of the objectness term (0 where ignored).
    pub objectness_weight: Vec<f32>,
    /// Box targets tx, ty (offsets in the cell, 0..1), tw, th (log size ratios).
    pub box_targets: [Vec<f32>; 4],
    /// Weight of the box terms: `2 - relative area` at assigned predictions, 0 elsewhere.
    pub box_weight: Vec<f32>,
    /// One-hot classes, `[batch, anchor, class, y, x]`.
    pub class_one_hot: Vec<f32>,
    /// Number of assigned predictions.
    pub positives: usize,
    /// Predictions whose box touches a gauge's or an ignored region's (any overlap) or
    /// whose centre lies in one: not false objects for [`weigh_hard_negatives`], however
    /// confident (a gauge's neighbouring cells and anchors).
    pub near_gauge: Vec<bool>,
}

/// The loss terms of a batch, summed over predictions and divided by the batch size.
pub struct LossTerms {
    /// Box regression.
    pub boxes: Tensor<1>,
    /// Objectness.
    pub objectness: Tensor<1>,
    /// Classification.
    pub classes: Tensor<1>,
}

impl LossTerms {
    /// Their sum.
    pub fn total(&self) -> Tensor<1> {
        self.boxes.clone() + self.objectness.clone() + self.classes.clone()
    }
}

/// Builds the targets of every scale. `raw` are the head outputs as plain values (for the
/// ignore rule), `[batch, 3 (5 + C), h, w]` each, coarsest first, `sides` their `(h, w)`;
/// `anchors_px` has three per scale.
pub fn build_targets(
    boxes: &[Vec<LabelledBox>],
    raw: &[&[f32]],
    sides: &[(usize, usize)],
    anchors_px: &[[f32; 2]],
    num_classes: usize,
    input_px: [usize; 2],
) -> Vec<ScaleTargets> {
    assert_eq!(raw.len(), sides.len(), "one raw output per scale");
    assert_eq!(
        anchors_px.len(),
        ANCHORS_PER_SCALE * sides.len(),
        "three anchors per scale"
    );
    let batch = boxes.len();
    let vpa = values_per_anchor(num_classes);
    let mut out: Vec<ScaleTargets> = vec![ScaleTargets::default(); sides.len()];
    for (s, t) in out.iter_mut().enumerate() {
        let (h, w) = sides[s];
        let n = batch * ANCHORS_PER_SCALE * h * w;
        t.objectness = vec![0.0; n];
        t.objectness_weight = vec![1.0; n];
        t.box_targets = [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        t.box_weight = vec![0.0; n];
        t.class_one_hot = vec![0.0; n * num_classes];
        t.near_gauge = vec![false; n];
        // Ignore predictions that already sit on a gauge (or on an ignored region).
        let stride = STRIDES[s] as f32;
        for (b, gts) in boxes.iter().enumerate() {
            if gts.is_empty() {
                continue;
            }
            for a in 0..ANCHORS_PER_SCALE {
                let anchor = anchors_px[s * ANCHORS_PER_SCALE + a];
                for y in 0..h {
                    for x in 0..w {
                        let at = |k: usize| {
                            raw[s][(((b * ANCHORS_PER_SCALE + a) * vpa + k) * h + y) * w + x]
                        };
                        let cx = (sigmoid(at(0)) + x as f32) * stride;
                        let cy = (sigmoid(at(1)) + y as f32) * stride;
                        let bw = anchor[0] * at(2).min(6.0).exp();
                        let bh = anchor[1] * at(3).min(6.0).exp();
                        let pred = BoxPx::from_center(cx, cy, bw, bh);
                        let centre_in_ignored = gts
                            .iter()
                            .any(|g| g.class.is_none() && contains(&g.bbox, cx, cy));
                        let i = ((b * ANCHORS_PER_SCALE + a) * h + y) * w + x;
                        if centre_in_ignored || gts.iter().any(|g| iou(&g.bbox, &pred) > IGNORE_IOU)
                        {
                            t.objectness_weight[i] = 0.0;
                        }
                        t.near_gauge[i] = gts.iter().any(|g| {
                            contains(&g.bbox, cx, cy) || intersection(&g.bbox, &pred) > 0.0
                        });
                    }
                }
            }
        }
    }
    let area = (input_px[0] * input_px[1]) as f32;
    let best_of = |size: [f32; 2], range: std::ops::Range<usize>| {
        range
            .max_by(|&i, &j| {
                shape_iou(size, anchors_px[i]).total_cmp(&shape_iou(size, anchors_px[j]))
            })
            .expect("there are anchors")
    };
    let paper = 0..ANCHORS_PER_SCALE * PAPER_SCALES.min(sides.len());
    let finest = ANCHORS_PER_SCALE * PAPER_SCALES..anchors_px.len();
    for (b, gts) in boxes.iter().enumerate() {
        for g in gts {
            let Some(class) = g.class else { continue };
            let size = [g.bbox.w, g.bbox.h];
            let mut assigned = vec![best_of(size, paper.clone())];
            if !finest.is_empty() && size[0].max(size[1]) < FINEST_MAX_SIDE_PX {
                assigned.push(best_of(size, finest.clone()));
            }
            for best in assigned {
                let (s, a) = (best / ANCHORS_PER_SCALE, best % ANCHORS_PER_SCALE);
                let (h, w) = sides[s];
                let stride = STRIDES[s] as f32;
                let [cx, cy] = g.bbox.center();
                let gx = ((cx / stride) as usize).min(w - 1);
                let gy = ((cy / stride) as usize).min(h - 1);
                let t = &mut out[s];
                let i = ((b * ANCHORS_PER_SCALE + a) * h + gy) * w + gx;
                t.objectness[i] = 1.0;
                t.objectness_weight[i] = 1.0;
                t.box_targets[0][i] = (cx / stride - gx as f32).clamp(0.0, 1.0);
                t.box_targets[1][i] = (cy / stride - gy as f32).clamp(0.0, 1.0);
                t.box_targets[2][i] = (g.bbox.w / anchors_px[best][0]).ln();
                t.box_targets[3][i] = (g.bbox.h / anchors_px[best][1]).ln();
                t.box_weight[i] = 2.0 - g.bbox.area() / area;
                let plane = h * w;
                let base = (b * ANCHORS_PER_SCALE + a) * num_classes * plane + gy * w + gx;
                for c in 0..num_classes {
                    t.class_one_hot[base + c * plane] = if c == class { 1.0 } else { 0.0 };
                }
                t.positives += 1;
            }
        }
    }
    out
}

/// Weighs up the "no object" term where the network is confident of an object that is not
/// there: each unignored negative's weight becomes `1 + gain * p^2`, `p` its predicted
/// objectness (focal loss's modulation, on the negatives alone). The few round things that
/// look most like a gauge (a sign with a bar, a striped vent, a lamp in a box) decide the
/// detector's false positives at a low rate, and among thousands of easy negatives their
/// plain cross-entropy hardly moves it. Predictions near a gauge ([`ScaleTargets::near_gauge`])
/// keep their weight: weighed up, they taught the network to doubt gauges too (400 test
/// frames: TPR at score 0.5 91.2 -> 89.6 %, held-out designs 90.4 -> 85.6 %, at a gain of 4).
/// Kept out of the committed weights: neither form, at a gain of 4, found more gauges or
/// fewer false ones (README, Detection), so training defaults to a gain of 0. `raw` as for
/// [`build_targets`]; a gain of 0 leaves the weights as they are.
pub fn weigh_hard_negatives(
    targets: &mut [ScaleTargets],
    raw: &[&[f32]],
    sides: &[(usize, usize)],
    num_classes: usize,
    gain: f32,
) {
    if gain == 0.0 {
        return;
    }
    let vpa = values_per_anchor(num_classes);
    for (s, t) in targets.iter_mut().enumerate() {
        let (h, w) = sides[s];
        let plane = h * w;
        for (i, weight) in t.objectness_weight.iter_mut().enumerate() {
            if t.objectness[i] != 0.0 || *weight == 0.0 || t.near_gauge.get(i) == Some(&true) {
                continue;
            }
            // i = (ba * h + y) * w + x with ba = b * anchors + a; raw has vpa planes per ba.
            let (ba, cell) = (i / plane, i % plane);
            let p = sigmoid(raw[s][(ba * vpa + 4) * plane + cell]);
            *weight *= 1.0 + gain * p * p;
        }
    }
}

/// The loss of one scale's output `[batch, 3 (5 + C), h, w]` against its targets.
pub fn scale_loss(output: Tensor<4>, t: &ScaleTargets, num_classes: usize) -> LossTerms {
    let [b, _, h, w] = output.dims();
    let device = output.device();
    let n = b * ANCHORS_PER_SCALE * h * w;
    let p = output.reshape([b, ANCHORS_PER_SCALE, values_per_anchor(num_classes), h, w]);
    let field = |k: usize| p.clone().narrow(2, k, 1).reshape([n]);
    let constant = |v: &[f32]| Tensor::<1>::from_data(TensorData::new(v.to_vec(), [n]), &device);
    let box_weight = constant(&t.box_weight);
    let mut boxes = Tensor::<1>::zeros([1], &device);
    for k in 0..2 {
        let target = constant(&t.box_targets[k]);
        boxes = boxes
            + (bce_with_logits(field(k), target) * box_weight.clone())
                .sum()
                .reshape([1]);
    }
    for k in 2..4 {
        let diff = field(k) - constant(&t.box_targets[k]);
        boxes = boxes
            + (diff.clone() * diff * box_weight.clone())
                .sum()
                .reshape([1]);
    }
    let objectness = (bce_with_logits(field(4), constant(&t.objectness))
        * constant(&t.objectness_weight))
    .sum()
    .reshape([1]);
    let log_p = log_softmax(p.narrow(2, 5, num_classes), 2);
    let one_hot = Tensor::<5>::from_data(
        TensorData::new(
            t.class_one_hot.clone(),
            [b, ANCHORS_PER_SCALE, num_classes, h, w],
        ),
        &device,
    );
    let classes = (log_p * one_hot).sum().neg().reshape([1]);
    let per_image = 1.0 / b as f64;
    LossTerms {
        boxes: boxes.mul_scalar(per_image),
        objectness: objectness.mul_scalar(per_image),
        classes: classes.mul_scalar(per_image),
    }
}

/// Binary cross-entropy of logits `x` against targets `t` in 0..1, elementwise.
fn bce_with_logits(x: Tensor<1>, t: Tensor<1>) -> Tensor<1> {
    let pos = log_sigmoid(x.clone());
    let neg = log_sigmoid(x.neg());
    (t.clone() * pos + (t.neg() + 1.0) * neg).neg()
}

fn sigmoid(v: f32) -> f32 {
    1.0 / (1.0 + (-v).exp())
}

fn contains(b: &BoxPx, x: f32, y: f32) -> bool {
    x >= b.x && x < b.x + b.w && y >= b.y && y < b.y + b.h
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Anchors of the paper's two scales, largest first.
    const PAPER_ANCHORS: [[f32; 2]; 6] = [
        [200.0, 200.0],
        [120.0, 120.0],
        [80.0, 80.0],
        [40.0, 40.0],
        [20.0, 20.0],
        [10.0, 10.0],
    ];

    #[test]
    fn a_gauge_is_assigned_to_its_best_anchor_and_cell() {
        let anchors = PAPER_ANCHORS;
        let boxes = vec![vec![LabelledBox {
            bbox: BoxPx::from_center(100.0, 60.0, 42.0, 38.0),
            class: Some(1),
        }]];
        let c = 2;
        let sides = [(4, 7), (8, 14)];
        let raw0 = vec![-10.0; 3 * (5 + c) * 4 * 7];
        let raw1 = vec![-10.0; 3 * (5 + c) * 8 * 14];
        let t = build_targets(&boxes, &[&raw0, &raw1], &sides, &anchors, c, [224, 128]);
        assert_eq!(t[0].positives, 0);
        assert_eq!(t[1].positives, 1);
        // Anchor 3 is the first of the fine scale; cell (100 / 16, 60 / 16) = (6, 3).
        let i = 3 * 14 + 6;
        assert_eq!(t[1].objectness[i], 1.0);
        assert!((t[1].box_targets[0][i] - (100.0 / 16.0 - 6.0)).abs() < 1e-6);
        assert!((t[1].box_targets[2][i] - (42.0f32 / 40.0).ln()).abs() < 1e-6);
        let plane = 8 * 14;
        assert_eq!(t[1].class_one_hot[plane + i], 1.0);
        assert_eq!(t[1].class_one_hot[i], 0.0);
        // Near the gauge (box 79-121 x 41-79 px): predictions whose centre falls in it (at
        // these logits, a cell's top-left corner), at any anchor; far: the grid's corner.
        assert!(t[1].near_gauge[i], "the assigned prediction");
        assert!(
            t[1].near_gauge[(2 * 8 + 3) * 14 + 5],
            "cell (5, 3), anchor 2"
        );
        assert!(
            t[0].near_gauge[(4 + 2) * 7 + 3],
            "the coarse cell (3, 2), anchor 1"
        );
        assert!(!t[1].near_gauge[0], "the stride-16 grid's corner");
        assert!(
            !t[1].near_gauge[(2 * 8 + 3) * 14 + 8],
            "cell (8, 3), right of the box"
        );
    }

    #[test]
    fn a_small_gauge_is_also_the_stride_8_head_s_and_a_large_one_is_not() {
        let mut anchors = PAPER_ANCHORS.to_vec();
        anchors.extend([[18.0, 18.0], [12.0, 12.0], [7.0, 7.0]]);
        let c = 1;
        let sides = [(4, 7), (8, 14), (16, 28)];
        let raws: Vec<Vec<f32>> = sides
            .iter()
            .map(|&(h, w)| vec![-10.0; 3 * (5 + c) * h * w])
            .collect();
        let raw: Vec<&[f32]> = raws.iter().map(|r| r.as_slice()).collect();
        let targets = |w: f32| {
            let boxes = vec![vec![LabelledBox {
                bbox: BoxPx::from_center(100.0, 60.0, w, w),
                class: Some(0),
            }]];
            build_targets(&boxes, &raw, &sides, &anchors, c, [224, 128])
        };
        let small = targets(13.0);
        assert_eq!(
            small.iter().map(|t| t.positives).collect::<Vec<_>>(),
            [0, 1, 1]
        );
        // On the stride-8 grid: anchor 1 (12 px) of that scale, cell (100 / 8, 60 / 8).
        let i = (28 * 16) + 7 * 28 + 12;
        assert_eq!(small[2].objectness[i], 1.0);
        assert!((small[2].box_targets[2][i] - (13.0f32 / 12.0).ln()).abs() < 1e-6);
        // The paper's scales learn it as before: the 10 px anchor of the stride-16 grid.
        assert_eq!(small[1].objectness[(2 * 8 + 3) * 14 + 6], 1.0);
        let large = targets(40.0);
        assert_eq!(
            large.iter().map(|t| t.positives).collect::<Vec<_>>(),
            [0, 1, 0]
        );
    }

    #[test]
    fn confident_false_objects_weigh_more_and_gauges_and_ignored_ones_do_not() {
        let c = 1;
        let sides = [(2, 2)];
        let mut raw = vec![-10.0f32; 3 * (5 + c) * 4];
        // anchor 0: cell 0 confident (p = 0.9), cell 1 unsure (p = 0.5), cell 2 confident.
        raw[4 * 4] = (0.9f32 / 0.1).ln();
        raw[4 * 4 + 2] = (0.9f32 / 0.1).ln();
        raw[4 * 4 + 1] = 0.0;
        let plain = ScaleTargets {
            objectness: vec![0.0; 12],
            objectness_weight: vec![1.0; 12],
            positives: 1,
            ..ScaleTargets::default()
        };
        // anchor 1, cell 1 (flat index 5): confident, but beside a gauge.
        raw[(6 + 4) * 4 + 1] = (0.9f32 / 0.1).ln();
        let mut t = vec![plain.clone()];
        t[0].near_gauge = vec![false; 12];
        t[0].near_gauge[5] = true;
        t[0].objectness[2] = 1.0; // a gauge's prediction
        t[0].objectness_weight[3] = 0.0; // ignored
        weigh_hard_negatives(&mut t, &[&raw], &sides, c, 4.0);
        let w = &t[0].objectness_weight;
        assert_eq!(
            w[5], 1.0,
            "a confident prediction beside a gauge keeps its weight"
        );
        assert!((w[0] - (1.0 + 4.0 * 0.81)).abs() < 1e-4, "{}", w[0]);
        assert!((w[1] - 2.0).abs() < 1e-4, "{}", w[1]);
        assert_eq!(w[2], 1.0, "a gauge's weight is its own");
        assert_eq!(w[3], 0.0, "an ignored prediction stays ignored");
        assert!(
            w[4] < 1.0 + 1e-6 && w[4] >= 1.0,
            "an easy negative keeps about 1"
        );
        let mut unchanged = vec![plain.clone()];
        weigh_hard_negatives(&mut unchanged, &[&raw], &sides, c, 0.0);
        assert_eq!(unchanged[0].objectness_weight, plain.objectness_weight);
    }

    #[test]
    fn the_loss_falls_when_the_prediction_approaches_the_target() {
        let device = Device::flex();
        let c = 1;
        let (h, w) = (2, 2);
        let mut t = ScaleTargets {
            objectness: vec![0.0; 12],
            objectness_weight: vec![1.0; 12],
            box_targets: [vec![0.0; 12], vec![0.0; 12], vec![0.0; 12], vec![0.0; 12]],
            box_weight: vec![0.0; 12],
            class_one_hot: vec![0.0; 12],
            positives: 1,
            near_gauge: vec![false; 12],
        };
        t.objectness[5] = 1.0;
        t.box_weight[5] = 1.0;
        t.box_targets[0][5] = 0.5;
        t.box_targets[2][5] = 0.3;
        t.class_one_hot[5] = 1.0;
        let loss_of = |obj: f32, tw: f32| {
            let mut v = vec![0f32; 3 * 6 * h * w];
            // anchor 1, cell 1: flat index 5 = a 1, y 0, x 1.
            v[(6 + 4) * 4 + 1] = obj;
            v[(6 + 2) * 4 + 1] = tw;
            for a in 0..3 {
                for cell in 0..4 {
                    if !(a == 1 && cell == 1) {
                        v[(a * 6 + 4) * 4 + cell] = -obj;
                    }
                }
            }
            let out = Tensor::<4>::from_data(TensorData::new(v, [1, 18, h, w]), &device);
            let terms = scale_loss(out, &t, c);
            terms.total().into_scalar::<f32>()
        };
        assert!(loss_of(3.0, 0.3) < loss_of(0.0, 0.3));
        assert!(loss_of(3.0, 0.3) < loss_of(3.0, 1.0));
    }
}
