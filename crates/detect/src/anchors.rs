//! Anchor boxes from dimension clusters (YOLOv2/v3): k-means on the training boxes' sizes
//! with `1 - IoU` as the distance, so large and small boxes count alike.

/// IoU of two boxes of sizes `a` and `b` sharing a centre.
pub fn shape_iou(a: [f32; 2], b: [f32; 2]) -> f32 {
    let inter = a[0].min(b[0]) * a[1].min(b[1]);
    let union = a[0] * a[1] + b[0] * b[1] - inter;
    if union <= 0.0 { 0.0 } else { inter / union }
}

/// `k` anchor sizes from box sizes `[w, h]`, sorted by area, largest first. Deterministic:
/// seeded from quantiles of the areas, then Lloyd iterations with the median of each cluster
/// (robust to the few huge boxes). Returns fewer than `k` only when there are fewer boxes.
pub fn kmeans_anchors(sizes: &[[f32; 2]], k: usize, iterations: usize) -> Vec<[f32; 2]> {
    let mut sorted: Vec<[f32; 2]> = sizes
        .iter()
        .copied()
        .filter(|s| s[0] > 0.0 && s[1] > 0.0)
        .collect();
    sorted.sort_by(|a, b| (a[0] * a[1]).total_cmp(&(b[0] * b[1])));
    if sorted.len() <= k {
        sorted.reverse();
        return sorted;
    }
    let mut centres: Vec<[f32; 2]> = (0..k)
        .map(|i| sorted[((i as f32 + 0.5) / k as f32 * sorted.len() as f32) as usize])
        .collect();
    for _ in 0..iterations {
        let mut members: Vec<Vec<[f32; 2]>> = vec![Vec::new(); k];
        for s in &sorted {
            let best = (0..k)
                .max_by(|&a, &b| shape_iou(*s, centres[a]).total_cmp(&shape_iou(*s, centres[b])))
                .expect("k > 0");
            members[best].push(*s);
        }
        let mut moved = false;
        for (c, m) in centres.iter_mut().zip(&mut members) {
            if m.is_empty() {
                continue;
            }
            let median = |mut v: Vec<f32>| {
                v.sort_by(f32::total_cmp);
                v[v.len() / 2]
            };
            let new = [
                median(m.iter().map(|s| s[0]).collect()),
                median(m.iter().map(|s| s[1]).collect()),
            ];
            moved |= new != *c;
            *c = new;
        }
        if !moved {
            break;
        }
    }
    centres.sort_by(|a, b| (b[0] * b[1]).total_cmp(&(a[0] * a[1])));
    centres
}

/// Mean over boxes of the best IoU with any anchor: how well the anchors fit.
pub fn mean_best_iou(sizes: &[[f32; 2]], anchors: &[[f32; 2]]) -> f32 {
    if sizes.is_empty() {
        return 0.0;
    }
    sizes
        .iter()
        .map(|s| {
            anchors
                .iter()
                .map(|a| shape_iou(*s, *a))
                .fold(0.0, f32::max)
        })
        .sum::<f32>()
        / sizes.len() as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clusters_of_sizes_give_their_centres() {
        let mut sizes = Vec::new();
        for i in 0..50 {
            let j = (i % 5) as f32;
            sizes.push([10.0 + j * 0.2, 10.0 + j * 0.1]);
            sizes.push([40.0 + j, 42.0 - j]);
            sizes.push([150.0 + j, 150.0 + 2.0 * j]);
        }
        let anchors = kmeans_anchors(&sizes, 3, 50);
        assert_eq!(anchors.len(), 3);
        assert!((anchors[0][0] - 152.0).abs() < 3.0, "{anchors:?}");
        assert!((anchors[1][0] - 42.0).abs() < 3.0, "{anchors:?}");
        assert!((anchors[2][0] - 10.4).abs() < 1.0, "{anchors:?}");
        assert!(mean_best_iou(&sizes, &anchors) > 0.9);
        // Fewer anchors fit worse.
        assert!(mean_best_iou(&sizes, &anchors[..1]) < 0.6);
    }

    #[test]
    fn shape_iou_is_one_for_equal_sizes() {
        assert_eq!(shape_iou([3.0, 4.0], [3.0, 4.0]), 1.0);
        assert!((shape_iou([2.0, 2.0], [4.0, 4.0]) - 0.25).abs() < 1e-6);
    }
}
