//! Axis-aligned boxes, their overlap, and non-maximum suppression.

use serde::{Deserialize, Serialize};

/// A box `[x, y, w, h]` in pixels: top-left corner and size (continuous pixel coordinates).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoxPx {
    /// Left edge.
    pub x: f32,
    /// Top edge.
    pub y: f32,
    /// Width.
    pub w: f32,
    /// Height.
    pub h: f32,
}

impl BoxPx {
    /// From `[x, y, w, h]`.
    pub fn from_xywh([x, y, w, h]: [f32; 4]) -> Self {
        Self { x, y, w, h }
    }

    /// From its centre and size.
    pub fn from_center(cx: f32, cy: f32, w: f32, h: f32) -> Self {
        Self {
            x: cx - w / 2.0,
            y: cy - h / 2.0,
            w,
            h,
        }
    }

    /// `[x, y, w, h]`.
    pub fn xywh(&self) -> [f32; 4] {
        [self.x, self.y, self.w, self.h]
    }

    /// Centre.
    pub fn center(&self) -> [f32; 2] {
        [self.x + self.w / 2.0, self.y + self.h / 2.0]
    }

    /// Area (zero for degenerate boxes).
    pub fn area(&self) -> f32 {
        self.w.max(0.0) * self.h.max(0.0)
    }

    /// The part inside `[0, width) x [0, height)`.
    pub fn clipped(&self, width: f32, height: f32) -> Self {
        let x0 = self.x.clamp(0.0, width);
        let y0 = self.y.clamp(0.0, height);
        let x1 = (self.x + self.w).clamp(0.0, width);
        let y1 = (self.y + self.h).clamp(0.0, height);
        Self {
            x: x0,
            y: y0,
            w: x1 - x0,
            h: y1 - y0,
        }
    }
}

/// Area of the intersection of two boxes.
pub fn intersection(a: &BoxPx, b: &BoxPx) -> f32 {
    let iw = ((a.x + a.w).min(b.x + b.w) - a.x.max(b.x)).max(0.0);
    let ih = ((a.y + a.h).min(b.y + b.h) - a.y.max(b.y)).max(0.0);
    iw * ih
}

/// Intersection over union, 0 when either box is empty.
pub fn iou(a: &BoxPx, b: &BoxPx) -> f32 {
    let inter = intersection(a, b);
    let union = a.area() + b.area() - inter;
    if union <= 0.0 { 0.0 } else { inter / union }
}

/// Greedy non-maximum suppression: indices of the kept boxes, best score first. A box is
/// dropped when it overlaps an already kept one by more than `max_iou`.
pub fn non_maximum_suppression(boxes: &[BoxPx], scores: &[f32], max_iou: f32) -> Vec<usize> {
    assert_eq!(boxes.len(), scores.len());
    let mut order: Vec<usize> = (0..boxes.len()).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    let mut kept: Vec<usize> = Vec::new();
    for i in order {
        if kept.iter().all(|&k| iou(&boxes[k], &boxes[i]) <= max_iou) {
            kept.push(i);
        }
    }
    kept
}

/// Of `kept` (indices into `boxes`, best first, as from [`non_maximum_suppression`]), those
/// not nested in a better one: a box is dropped when more than `max_inside` of its own
/// area lies inside a better kept box. Gauges do not sit inside one another; a part of a
/// gauge (its hub, a screw, a sub-dial's print) scored as one does.
pub fn drop_nested(kept: &[usize], boxes: &[BoxPx], max_inside: f32) -> Vec<usize> {
    let mut out: Vec<usize> = Vec::with_capacity(kept.len());
    for &i in kept {
        let b = &boxes[i];
        let nested = out
            .iter()
            .any(|&k| b.area() > 0.0 && intersection(&boxes[k], b) > max_inside * b.area());
        if !nested {
            out.push(i);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn nested_boxes_are_dropped_and_neighbours_kept() {
        let boxes = [
            BoxPx::from_xywh([0.0, 0.0, 100.0, 100.0]),
            // Inside the first: a hub.
            BoxPx::from_xywh([40.0, 40.0, 10.0, 10.0]),
            // Half outside: a neighbour overlapping the first's edge.
            BoxPx::from_xywh([90.0, 10.0, 20.0, 20.0]),
            // Larger than the first and around it: not nested in it.
            BoxPx::from_xywh([-10.0, -10.0, 130.0, 130.0]),
        ];
        assert_eq!(drop_nested(&[0, 1, 2, 3], &boxes, 0.8), vec![0, 2, 3]);
        // Only a better (earlier) box can make one nested.
        assert_eq!(drop_nested(&[1, 0], &boxes, 0.8), vec![1, 0]);
        assert_eq!(drop_nested(&[0, 1, 2, 3], &boxes, 1.0), vec![0, 1, 2, 3]);
    }

    #[test]
    fn iou_of_known_boxes() {
        let a = BoxPx::from_xywh([0.0, 0.0, 10.0, 10.0]);
        let b = BoxPx::from_xywh([5.0, 0.0, 10.0, 10.0]);
        assert!((iou(&a, &b) - 50.0 / 150.0).abs() < 1e-6);
        assert_eq!(iou(&a, &a), 1.0);
        let far = BoxPx::from_xywh([20.0, 20.0, 5.0, 5.0]);
        assert_eq!(iou(&a, &far), 0.0);
        let empty = BoxPx::from_xywh([0.0, 0.0, 0.0, 5.0]);
        assert_eq!(iou(&empty, &empty), 0.0);
    }

    #[test]
    fn nms_keeps_the_best_of_a_cluster_and_separate_boxes() {
        let boxes = [
            BoxPx::from_xywh([0.0, 0.0, 10.0, 10.0]),
            BoxPx::from_xywh([1.0, 1.0, 10.0, 10.0]),
            BoxPx::from_xywh([50.0, 50.0, 10.0, 10.0]),
            BoxPx::from_xywh([0.5, 0.0, 10.0, 10.0]),
        ];
        let scores = [0.8, 0.9, 0.3, 0.7];
        assert_eq!(non_maximum_suppression(&boxes, &scores, 0.5), vec![1, 2]);
        // With a permissive threshold nothing is dropped.
        assert_eq!(non_maximum_suppression(&boxes, &scores, 1.0).len(), 4);
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 200, rng_seed: proptest::test_runner::RngSeed::Fixed(7), ..ProptestConfig::default() })]
        #[test]
        fn iou_is_symmetric_and_bounded(ax in 0f32..100.0, ay in 0f32..100.0, aw in 0.1f32..50.0, ah in 0.1f32..50.0,
                                        bx in 0f32..100.0, by in 0f32..100.0, bw in 0.1f32..50.0, bh in 0.1f32..50.0) {
            let a = BoxPx::from_xywh([ax, ay, aw, ah]);
            let b = BoxPx::from_xywh([bx, by, bw, bh]);
            let v = iou(&a, &b);
            prop_assert!((0.0..=1.0 + 1e-6).contains(&v));
            prop_assert!((v - iou(&b, &a)).abs() < 1e-6);
        }

        #[test]
        fn kept_boxes_never_overlap_beyond_the_threshold(raw in proptest::collection::vec((0f32..80.0, 0f32..80.0, 1f32..30.0, 1f32..30.0, 0f32..1.0), 0..30)) {
            let boxes: Vec<BoxPx> = raw.iter().map(|r| BoxPx::from_xywh([r.0, r.1, r.2, r.3])).collect();
            let scores: Vec<f32> = raw.iter().map(|r| r.4).collect();
            let kept = non_maximum_suppression(&boxes, &scores, 0.45);
            for (i, &a) in kept.iter().enumerate() {
                for &b in &kept[i + 1..] {
                    prop_assert!(iou(&boxes[a], &boxes[b]) <= 0.45);
                }
            }
            // Every dropped box is covered by a kept one with a score at least as high.
            for i in 0..boxes.len() {
                if !kept.contains(&i) {
                    prop_assert!(kept.iter().any(|&k| scores[k] >= scores[i] && iou(&boxes[k], &boxes[i]) > 0.45));
                }
            }
        }
    }
}
