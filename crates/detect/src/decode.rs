//! From raw head outputs to candidate boxes (YOLOv3's box parametrisation).

use crate::arch::{ANCHORS_PER_SCALE, values_per_anchor};
use crate::boxes::BoxPx;

/// One prediction above the score floor, in network-input pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Box, input pixels.
    pub bbox: BoxPx,
    /// Objectness, 0..1: the detection score.
    pub score: f32,
    /// Most probable class.
    pub class: usize,
    /// Its probability among the classes (softmax).
    pub class_probability: f32,
}

/// Logistic function.
pub fn sigmoid(v: f32) -> f32 {
    1.0 / (1.0 + (-v).exp())
}

/// Decodes one output map (`3 (5 + C) x h x w`, channel-major) with its three anchors:
/// centre `(sigmoid(tx) + x) * stride`, size `anchor * exp(tw)`, score `sigmoid(objectness)`.
pub fn decode_map(
    values: &[f32],
    (h, w): (usize, usize),
    stride: f32,
    anchors_px: &[[f32; 2]],
    num_classes: usize,
    min_score: f32,
) -> Vec<Candidate> {
    let vpa = values_per_anchor(num_classes);
    assert_eq!(values.len(), ANCHORS_PER_SCALE * vpa * h * w);
    assert_eq!(anchors_px.len(), ANCHORS_PER_SCALE);
    // Objectness is compared as a logit so that most cells cost one comparison.
    let min_logit = if min_score <= 0.0 {
        f32::NEG_INFINITY
    } else if min_score >= 1.0 {
        f32::INFINITY
    } else {
        (min_score / (1.0 - min_score)).ln()
    };
    let plane = h * w;
    let mut out = Vec::new();
    for (a, anchor) in anchors_px.iter().enumerate() {
        let base = a * vpa * plane;
        for y in 0..h {
            for x in 0..w {
                let at = |k: usize| values[base + k * plane + y * w + x];
                let obj = at(4);
                if obj < min_logit {
                    continue;
                }
                let cx = (sigmoid(at(0)) + x as f32) * stride;
                let cy = (sigmoid(at(1)) + y as f32) * stride;
                // Clamped so a wild logit cannot make an infinite box.
                let bw = anchor[0] * at(2).clamp(-8.0, 8.0).exp();
                let bh = anchor[1] * at(3).clamp(-8.0, 8.0).exp();
                let logits: Vec<f32> = (0..num_classes).map(|c| at(5 + c)).collect();
                let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let sum: f32 = logits.iter().map(|l| (l - max).exp()).sum();
                let (class, best) = logits
                    .iter()
                    .enumerate()
                    .max_by(|p, q| p.1.total_cmp(q.1))
                    .map(|(i, l)| (i, *l))
                    .unwrap_or((0, 0.0));
                out.push(Candidate {
                    bbox: BoxPx::from_center(cx, cy, bw, bh),
                    score: sigmoid(obj),
                    class,
                    class_probability: (best - max).exp() / sum,
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_confident_cell_decodes_to_its_box() {
        let (h, w, c) = (2, 3, 2);
        let vpa = values_per_anchor(c);
        let mut v = vec![-9.0f32; 3 * vpa * h * w];
        let plane = h * w;
        // Anchor 1, cell (x 2, y 1): centre offsets 0.5, size exp(0.5) x anchor, class 1.
        let base = vpa * plane;
        let cell = w + 2;
        v[base + cell] = 0.0;
        v[base + plane + cell] = 0.0;
        v[base + 2 * plane + cell] = 0.5;
        v[base + 3 * plane + cell] = 0.0;
        v[base + 4 * plane + cell] = 3.0;
        v[base + 5 * plane + cell] = 0.0;
        v[base + 6 * plane + cell] = 2.0;
        let anchors = [[10.0, 10.0], [20.0, 30.0], [40.0, 40.0]];
        let found = decode_map(&v, (h, w), 32.0, &anchors, c, 0.5);
        assert_eq!(found.len(), 1);
        let d = found[0];
        let [cx, cy] = d.bbox.center();
        assert!((cx - 2.5 * 32.0).abs() < 1e-4 && (cy - 1.5 * 32.0).abs() < 1e-4);
        assert!((d.bbox.w - 20.0 * 0.5f32.exp()).abs() < 1e-3);
        assert!((d.bbox.h - 30.0).abs() < 1e-3);
        assert_eq!(d.class, 1);
        assert!((d.score - sigmoid(3.0)).abs() < 1e-6);
        assert!((d.class_probability - 1.0 / (1.0 + (-2.0f32).exp())).abs() < 1e-5);
        // With no floor every prediction comes back.
        assert_eq!(decode_map(&v, (h, w), 32.0, &anchors, c, 0.0).len(), 18);
    }
}
