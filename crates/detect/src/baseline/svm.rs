//! A linear soft-margin SVM (hinge loss, L2 regularisation) trained by dual coordinate
//! descent: Hsieh, Chang, Lin, Keerthi & Sundararajan, "A dual coordinate descent method for
//! large-scale linear SVM", ICML 2008 — liblinear's L1-loss SVC dual solver, with its
//! shrinking heuristic and its stopping rule.
//!
//! The primal problem is `min_w 1/2 |w|^2 + C sum_i max(0, 1 - y_i w . x_i)` with the bias
//! learnt as the weight of a constant extra feature `bias_feature` (so, as in liblinear, the
//! bias is regularised too). The dual is `min_a 1/2 a^T Q a - sum_i a_i` subject to
//! `0 <= a_i <= C`, with `Q_ij = y_i y_j x_i . x_j` and `w = sum_i a_i y_i x_i`.

use serde::{Deserialize, Serialize};

use crate::error::DetectError;

/// How the SVM is trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SvmOptions {
    /// Soft-margin penalty `C` of each example's hinge loss.
    pub c: f32,
    /// Stop when the projected gradient's spread `max - min` falls below this (liblinear's
    /// `eps`, default 0.1).
    pub tolerance: f32,
    /// Most passes over the data.
    pub max_epochs: usize,
    /// Value of the constant feature whose weight is the bias.
    pub bias_feature: f32,
}

impl Default for SvmOptions {
    /// `C = 0.01` as Dalal & Triggs, liblinear's tolerance.
    fn default() -> Self {
        Self {
            c: 0.01,
            tolerance: 0.1,
            max_epochs: 1000,
            bias_feature: 1.0,
        }
    }
}

/// A linear decision function `weights . x + bias`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinearSvm {
    /// One weight per feature.
    pub weights: Vec<f32>,
    /// The offset.
    pub bias: f32,
}

impl LinearSvm {
    /// `weights . x + bias`; positive on the positive side of the margin's centre.
    pub fn decision_value(&self, x: &[f32]) -> f32 {
        dot(&self.weights, x) + self.bias
    }
}

/// A trained SVM with what the solver ended with.
#[derive(Debug, Clone, PartialEq)]
pub struct SvmFit {
    /// The decision function.
    pub svm: LinearSvm,
    /// The dual variables, one per example in `[0, C]` (non-zero for support vectors);
    /// pass them back as a warm start after appending examples.
    pub alphas: Vec<f32>,
    /// Passes made over the (active) data.
    pub epochs: usize,
    /// False when `max_epochs` ran out before the tolerance was met.
    pub converged: bool,
}

/// Trains a linear SVM on `labels.len()` examples whose features are the consecutive rows of
/// `features` (row length `features.len() / labels.len()`); `true` is the positive class.
///
/// `warm_alphas`, when given, are the dual variables of the first examples (from an earlier
/// [`SvmFit`] on a prefix of this data); the rest start at zero. The visiting order is
/// shuffled with a SplitMix64 stream seeded by `seed`, so a run is reproducible.
pub fn train_linear_svm(
    features: &[f32],
    labels: &[bool],
    options: &SvmOptions,
    seed: u64,
    warm_alphas: Option<&[f32]>,
) -> Result<SvmFit, DetectError> {
    let n = labels.len();
    let bad = |reason: String| Err(DetectError::BadInput { reason });
    if n == 0 || !features.len().is_multiple_of(n) {
        return bad(format!(
            "SVM needs examples: {} features for {n} labels",
            features.len()
        ));
    }
    if !(options.c > 0.0 && options.tolerance > 0.0) {
        return bad(format!(
            "SVM c ({}) and tolerance ({}) must be positive",
            options.c, options.tolerance
        ));
    }
    if features.iter().any(|v| !v.is_finite()) {
        return bad("SVM features hold a non-finite value".into());
    }
    let dim = features.len() / n;
    let row = |i: usize| &features[i * dim..(i + 1) * dim];
    let c = options.c;
    let b_feat = options.bias_feature;
    let y: Vec<f32> = labels.iter().map(|&l| if l { 1.0 } else { -1.0 }).collect();

    let mut alpha = vec![0.0f32; n];
    if let Some(warm) = warm_alphas {
        for (a, &w) in alpha.iter_mut().zip(warm) {
            *a = w.clamp(0.0, c);
        }
    }
    let mut w = vec![0.0f32; dim];
    let mut w_bias = 0.0f32;
    for i in 0..n {
        if alpha[i] > 0.0 {
            axpy(alpha[i] * y[i], row(i), &mut w);
            w_bias += alpha[i] * y[i] * b_feat;
        }
    }
    let qd: Vec<f32> = (0..n)
        .map(|i| dot(row(i), row(i)) + b_feat * b_feat)
        .collect();

    let mut index: Vec<usize> = (0..n).collect();
    let mut active = n;
    let mut pg_max_old = f32::INFINITY;
    let mut pg_min_old = f32::NEG_INFINITY;
    let mut rng = super::SplitMix64::new(seed);
    let mut epochs = 0;
    let mut converged = false;
    while epochs < options.max_epochs {
        epochs += 1;
        let mut pg_max_new = f32::NEG_INFINITY;
        let mut pg_min_new = f32::INFINITY;
        for s in 0..active {
            let j = s + rng.below(active - s);
            index.swap(s, j);
        }
        let mut s = 0;
        while s < active {
            let i = index[s];
            let xi = row(i);
            let g = y[i] * (dot(&w, xi) + w_bias * b_feat) - 1.0;
            let mut pg = 0.0;
            if alpha[i] == 0.0 {
                if g > pg_max_old {
                    // Stays at the lower bound: set aside until the final check.
                    active -= 1;
                    index.swap(s, active);
                    continue;
                } else if g < 0.0 {
                    pg = g;
                }
            } else if alpha[i] == c {
                if g < pg_min_old {
                    active -= 1;
                    index.swap(s, active);
                    continue;
                } else if g > 0.0 {
                    pg = g;
                }
            } else {
                pg = g;
            }
            pg_max_new = pg_max_new.max(pg);
            pg_min_new = pg_min_new.min(pg);
            if pg.abs() > 1e-12 && qd[i] > 0.0 {
                let old = alpha[i];
                alpha[i] = (old - g / qd[i]).clamp(0.0, c);
                let delta = (alpha[i] - old) * y[i];
                axpy(delta, xi, &mut w);
                w_bias += delta * b_feat;
            }
            s += 1;
        }
        if pg_max_new - pg_min_new <= options.tolerance {
            if active == n {
                converged = true;
                break;
            }
            // Converged on the active set: check everything once more without shrinking.
            active = n;
            pg_max_old = f32::INFINITY;
            pg_min_old = f32::NEG_INFINITY;
            continue;
        }
        pg_max_old = if pg_max_new <= 0.0 {
            f32::INFINITY
        } else {
            pg_max_new
        };
        pg_min_old = if pg_min_new >= 0.0 {
            f32::NEG_INFINITY
        } else {
            pg_min_new
        };
    }
    Ok(SvmFit {
        svm: LinearSvm {
            weights: w,
            bias: w_bias * b_feat,
        },
        alphas: alpha,
        epochs,
        converged,
    })
}

/// Number of independent partial sums in [`dot`], so the loop vectorises.
const DOT_LANES: usize = 8;

/// `a . b` over the shorter of the two, with [`DOT_LANES`] partial sums.
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; DOT_LANES];
    let (ca, cb) = (a.chunks_exact(DOT_LANES), b.chunks_exact(DOT_LANES));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (xa, xb) in ca.zip(cb) {
        for k in 0..DOT_LANES {
            acc[k] += xa[k] * xb[k];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// `y += a x`.
fn axpy(a: f32, x: &[f32], y: &mut [f32]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two uniform clouds of half-width `spread` around `(2, 1)` and `(-2, -1)`, alternating
    /// positive and negative; separable when `spread` is below 1.
    fn toy(seed: u64, n: usize, spread: f32) -> (Vec<f32>, Vec<bool>) {
        let mut rng = crate::baseline::SplitMix64::new(seed);
        let mut features = Vec::new();
        let mut labels = Vec::new();
        for i in 0..n {
            let positive = i % 2 == 0;
            let (cx, cy) = if positive { (2.0, 1.0) } else { (-2.0, -1.0) };
            features.push(cx + (rng.next_f32() - 0.5) * 2.0 * spread);
            features.push(cy + (rng.next_f32() - 0.5) * 2.0 * spread);
            labels.push(positive);
        }
        (features, labels)
    }

    fn primal_and_dual(features: &[f32], labels: &[bool], fit: &SvmFit, c: f32) -> (f64, f64) {
        let dim = fit.svm.weights.len();
        let w2: f64 = fit
            .svm
            .weights
            .iter()
            .map(|&v| f64::from(v).powi(2))
            .sum::<f64>()
            + f64::from(fit.svm.bias).powi(2);
        let mut hinge = 0.0;
        for (i, &l) in labels.iter().enumerate() {
            let y = if l { 1.0 } else { -1.0 };
            let f = f64::from(fit.svm.decision_value(&features[i * dim..(i + 1) * dim]));
            hinge += (1.0 - y * f).max(0.0);
        }
        let primal = 0.5 * w2 + f64::from(c) * hinge;
        let dual = fit.alphas.iter().map(|&a| f64::from(a)).sum::<f64>() - 0.5 * w2;
        (primal, dual)
    }

    #[test]
    fn separates_a_separable_toy_set_with_the_right_signs() {
        let (x, y) = toy(3, 200, 0.9);
        let opts = SvmOptions {
            c: 1.0,
            tolerance: 1e-3,
            ..SvmOptions::default()
        };
        let fit = train_linear_svm(&x, &y, &opts, 5, None).unwrap();
        assert!(fit.converged);
        for (i, &l) in y.iter().enumerate() {
            let f = fit.svm.decision_value(&x[2 * i..2 * i + 2]);
            assert_eq!(f > 0.0, l, "example {i}: {f}");
        }
        // Points on the far side of each cloud are confidently classified.
        assert!(fit.svm.decision_value(&[4.0, 2.0]) > 1.0);
        assert!(fit.svm.decision_value(&[-4.0, -2.0]) < -1.0);
        // Few support vectors; all alphas inside the box.
        let support = fit.alphas.iter().filter(|&&a| a > 0.0).count();
        assert!((2..40).contains(&support), "{support}");
        assert!(fit.alphas.iter().all(|&a| (0.0..=1.0).contains(&a)));
        // At the optimum the duality gap closes.
        let (p, d) = primal_and_dual(&x, &y, &fit, opts.c);
        assert!(
            p - d >= -1e-4 && (p - d) < 0.01 * p.abs().max(1.0),
            "{p} vs {d}"
        );
    }

    #[test]
    fn soft_margin_tolerates_overlap_and_warm_start_agrees() {
        // Overlapping clouds: no separator, the soft margin still finds the axis.
        let (x, y) = toy(9, 300, 3.0);
        let opts = SvmOptions {
            c: 0.5,
            tolerance: 1e-3,
            ..SvmOptions::default()
        };
        let cold = train_linear_svm(&x, &y, &opts, 1, None).unwrap();
        assert!(cold.converged);
        let (p, d) = primal_and_dual(&x, &y, &cold, opts.c);
        assert!((p - d) < 0.01 * p.abs().max(1.0), "{p} vs {d}");
        let correct = y
            .iter()
            .enumerate()
            .filter(|&(i, &l)| (cold.svm.decision_value(&x[2 * i..2 * i + 2]) > 0.0) == l)
            .count();
        assert!(correct > 210, "{correct}");
        // Fit on the first half, then warm-start on all: same optimum as the cold fit.
        let half = train_linear_svm(&x[..300], &y[..150], &opts, 1, None).unwrap();
        let warm = train_linear_svm(&x, &y, &opts, 2, Some(&half.alphas)).unwrap();
        let (pw, _) = primal_and_dual(&x, &y, &warm, opts.c);
        assert!((pw - p).abs() < 0.01 * p, "{pw} vs {p}");
        // Same seed, same result.
        let again = train_linear_svm(&x, &y, &opts, 1, None).unwrap();
        assert_eq!(again, cold);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let opts = SvmOptions::default();
        assert!(train_linear_svm(&[], &[], &opts, 0, None).is_err());
        assert!(train_linear_svm(&[1.0, 2.0, 3.0], &[true, false], &opts, 0, None).is_err());
        assert!(train_linear_svm(&[f32::NAN, 1.0], &[true, false], &opts, 0, None).is_err());
    }

    #[test]
    fn dot_matches_a_plain_sum() {
        let a: Vec<f32> = (0..37).map(|i| i as f32 * 0.25 - 3.0).collect();
        let b: Vec<f32> = (0..37).map(|i| (i as f32).sin()).collect();
        let plain: f32 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        assert!((dot(&a, &b) - plain).abs() < 1e-4);
    }
}
