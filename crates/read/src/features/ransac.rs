//! RANSAC estimation of a homography from point correspondences with outliers.
//!
//! - **Samples**: four distinct correspondences drawn with a [`SplitMix64`] generator seeded
//!   by [`RansacOptions::seed`], so the same input and seed always give the same result.
//!   A sample is skipped (it still counts as an iteration) if three of its points are
//!   nearly collinear on either side (a point within [`MIN_SAMPLE_HEIGHT_PX`] of the line
//!   through two others), or if it would mirror the plane: a camera looking at the front of
//!   a planar dial never sees it mirrored, so every triangle of the sample must keep its
//!   orientation.
//! - **Score**: MSAC, the truncated quadratic `sum min(e^2, t^2)` of the transfer errors
//!   `e = |H src - dst|` (in `dst` pixels) with `t` = [`RansacOptions::threshold_px`]; it
//!   prefers, among hypotheses with as many inliers, the one that fits them better.
//! - **Iterations**: adaptive, `ln(1 - confidence) / ln(1 - w^4)` for the best inlier
//!   share `w` so far, at most [`RansacOptions::max_iterations`].
//! - **Refinement**: least squares ([`Homography::from_correspondences`]) on all inliers,
//!   re-selection of the inliers with the refined homography, repeated while the inlier
//!   set changes (at most [`MAX_REFINEMENTS`] times).
//!
//! Hypotheses (and the result) must be plausible views of a plane at every sample point
//! (every inlier): no mirroring or folding, and a local squeeze no stronger than
//! [`MIN_SINGULAR_RATIO`]. `None` when fewer than [`RansacOptions::min_inliers`] inliers
//! remain or the result is implausible.

use gaugebot_geometry::Homography;
use serde::{Deserialize, Serialize};

use super::SplitMix64;

/// A sample point this close (pixels) to the line through two others makes it degenerate.
pub const MIN_SAMPLE_HEIGHT_PX: f64 = 2.0;

/// Smallest ratio of the Jacobian's singular values (the local squeeze) of a plausible
/// homography: a plane seen at angle `theta` from its normal is squeezed by about
/// `cos theta`; 0.2 allows 78 degrees.
pub const MIN_SINGULAR_RATIO: f64 = 0.2;

/// Rounds of least-squares refinement and inlier re-selection.
pub const MAX_REFINEMENTS: usize = 8;

/// Size of a minimal sample.
const SAMPLE_SIZE: usize = 4;

/// RANSAC settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RansacOptions {
    /// Largest transfer error of an inlier, pixels of the `dst` points.
    pub threshold_px: f64,
    /// Probability of drawing at least one all-inlier sample, for the adaptive iteration
    /// count.
    pub confidence: f64,
    /// Upper bound on the samples drawn.
    pub max_iterations: usize,
    /// Fewer inliers than this (and never fewer than 4) give no answer.
    pub min_inliers: usize,
    /// Seed of the sample generator.
    pub seed: u64,
}

impl Default for RansacOptions {
    fn default() -> Self {
        RansacOptions {
            threshold_px: 3.0,
            confidence: 0.999,
            max_iterations: 5000,
            min_inliers: 12,
            seed: 0x5a4c_0001,
        }
    }
}

/// The homography found and the correspondences it explains.
#[derive(Debug, Clone, PartialEq)]
pub struct RansacFit {
    /// Maps `src` points to `dst` points.
    pub dst_from_src: Homography,
    /// Indices of the inlier correspondences, ascending.
    pub inliers: Vec<usize>,
    /// RMS transfer error of the inliers, pixels.
    pub rms_px: f64,
    /// Samples drawn.
    pub iterations: usize,
}

/// The homography mapping `src[i]` to `dst[i]` for as many `i` as possible; errors are
/// measured in `dst` coordinates. See the [module docs](self) for the method.
///
/// ```
/// use gaugebot_geometry::Homography;
/// use gaugebot_read::features::ransac::{RansacOptions, ransac_homography};
///
/// let truth = Homography::from_rows([[1.1, 0.1, 5.0], [-0.05, 0.9, 8.0], [1e-4, 2e-4, 1.0]]);
/// let src: Vec<[f64; 2]> = (0..40).map(|i| [(i % 8) as f64 * 20.0, (i / 8) as f64 * 25.0]).collect();
/// let mut dst: Vec<[f64; 2]> = src.iter().map(|&p| truth.apply(p).unwrap()).collect();
/// dst[3] = [500.0, 2.0]; // an outlier
/// let fit = ransac_homography(&src, &dst, &RansacOptions::default()).unwrap();
/// assert_eq!(fit.inliers.len(), 39);
/// assert!(!fit.inliers.contains(&3));
/// ```
///
/// Panics if `src` and `dst` differ in length.
pub fn ransac_homography(
    src: &[[f64; 2]],
    dst: &[[f64; 2]],
    options: &RansacOptions,
) -> Option<RansacFit> {
    assert_eq!(src.len(), dst.len(), "one dst point per src point");
    let n = src.len();
    let min_inliers = options.min_inliers.max(SAMPLE_SIZE);
    if n < min_inliers {
        return None;
    }
    let t2 = options.threshold_px * options.threshold_px;
    let mut rng = SplitMix64::new(options.seed);
    let mut best: Option<(f64, usize, Homography)> = None;
    let mut needed = options.max_iterations;
    let mut iterations = 0;
    let mut sample_src = [[0.0; 2]; SAMPLE_SIZE];
    let mut sample_dst = [[0.0; 2]; SAMPLE_SIZE];
    while iterations < needed.min(options.max_iterations) {
        iterations += 1;
        let indices = draw_sample(&mut rng, n);
        for (k, &i) in indices.iter().enumerate() {
            sample_src[k] = src[i];
            sample_dst[k] = dst[i];
        }
        if !sample_is_usable(&sample_src, &sample_dst) {
            continue;
        }
        let Some(h) = Homography::from_correspondences(&sample_src, &sample_dst) else {
            continue;
        };
        if !sample_src.iter().all(|&p| plausible_at(&h, p)) {
            continue;
        }
        let (cost, count) = msac_cost(&h, src, dst, t2);
        if best.as_ref().is_none_or(|b| cost < b.0) {
            best = Some((cost, count, h));
            needed = adaptive_iterations(count, n, options.confidence);
        }
    }
    let (_, _, mut h) = best?;
    let mut inliers = select_inliers(&h, src, dst, t2);
    for _ in 0..MAX_REFINEMENTS {
        if inliers.len() < SAMPLE_SIZE {
            break;
        }
        let (s, d): (Vec<[f64; 2]>, Vec<[f64; 2]>) =
            inliers.iter().map(|&i| (src[i], dst[i])).unzip();
        let Some(refined) = Homography::from_correspondences(&s, &d) else {
            break;
        };
        let reselected = select_inliers(&refined, src, dst, t2);
        if reselected.len() < inliers.len() {
            break;
        }
        let unchanged = reselected == inliers;
        h = refined;
        inliers = reselected;
        if unchanged {
            break;
        }
    }
    if inliers.len() < min_inliers || !inliers.iter().all(|&i| plausible_at(&h, src[i])) {
        return None;
    }
    let sum2: f64 = inliers
        .iter()
        .map(|&i| transfer_error2(&h, src[i], dst[i]).unwrap_or(t2))
        .sum();
    Some(RansacFit {
        dst_from_src: h,
        rms_px: (sum2 / inliers.len() as f64).sqrt(),
        inliers,
        iterations,
    })
}

/// Four distinct indices below `n` (`n >= 4`).
fn draw_sample(rng: &mut SplitMix64, n: usize) -> [usize; SAMPLE_SIZE] {
    let mut indices = [0usize; SAMPLE_SIZE];
    let mut k = 0;
    while k < SAMPLE_SIZE {
        let i = rng.below(n);
        if !indices[..k].contains(&i) {
            indices[k] = i;
            k += 1;
        }
    }
    indices
}

/// Twice the signed area of the triangle `a b c` (positive when it turns from x toward y).
fn cross(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

/// The smallest height of the triangle `a b c` (distance of a vertex to the opposite side).
fn min_height(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let longest = [(a, b), (b, c), (c, a)]
        .iter()
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
        .fold(0.0, f64::max);
    if longest == 0.0 {
        return 0.0;
    }
    cross(a, b, c).abs() / longest
}

/// Whether a minimal sample is neither nearly collinear nor mirrored.
fn sample_is_usable(src: &[[f64; 2]; SAMPLE_SIZE], dst: &[[f64; 2]; SAMPLE_SIZE]) -> bool {
    const TRIPLES: [[usize; 3]; 4] = [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]];
    TRIPLES.iter().all(|&[i, j, k]| {
        min_height(src[i], src[j], src[k]) >= MIN_SAMPLE_HEIGHT_PX
            && min_height(dst[i], dst[j], dst[k]) >= MIN_SAMPLE_HEIGHT_PX
            && cross(src[i], src[j], src[k]).signum() == cross(dst[i], dst[j], dst[k]).signum()
    })
}

/// Squared transfer error, `None` if `p` maps to infinity.
#[inline]
fn transfer_error2(h: &Homography, p: [f64; 2], q: [f64; 2]) -> Option<f64> {
    let m = h.apply(p)?;
    Some((m[0] - q[0]).powi(2) + (m[1] - q[1]).powi(2))
}

/// MSAC cost and inlier count.
fn msac_cost(h: &Homography, src: &[[f64; 2]], dst: &[[f64; 2]], t2: f64) -> (f64, usize) {
    let mut cost = 0.0;
    let mut count = 0;
    for (&p, &q) in src.iter().zip(dst) {
        let e2 = transfer_error2(h, p, q).unwrap_or(t2);
        if e2 < t2 {
            count += 1;
            cost += e2;
        } else {
            cost += t2;
        }
    }
    (cost, count)
}

fn select_inliers(h: &Homography, src: &[[f64; 2]], dst: &[[f64; 2]], t2: f64) -> Vec<usize> {
    (0..src.len())
        .filter(|&i| transfer_error2(h, src[i], dst[i]).is_some_and(|e2| e2 < t2))
        .collect()
}

/// Samples needed to draw an all-inlier sample with probability `confidence` when
/// `inliers` of `n` correspondences are inliers.
fn adaptive_iterations(inliers: usize, n: usize, confidence: f64) -> usize {
    let w = inliers as f64 / n as f64;
    let all_inlier = w.powi(SAMPLE_SIZE as i32);
    if all_inlier >= 1.0 {
        return 1;
    }
    if all_inlier <= 0.0 {
        return usize::MAX;
    }
    let k = (1.0 - confidence).ln() / (1.0 - all_inlier).ln();
    if k.is_finite() {
        k.ceil().max(1.0) as usize
    } else {
        usize::MAX
    }
}

/// Whether `h` is a plausible view of the plane near `p`: it neither mirrors nor folds it
/// (positive Jacobian determinant) and squeezes it at most to [`MIN_SINGULAR_RATIO`] in one
/// direction (the plane seen less obliquely than about 78 degrees). Nearly rank-one
/// homographies, which map a spread of template points onto an image line (the pointer, an
/// edge) and gather spurious inliers along it, fail this.
fn plausible_at(h: &Homography, p: [f64; 2]) -> bool {
    h.squeeze_at(p)
        .is_some_and(|(squeeze, det)| det > 0.0 && squeeze >= MIN_SINGULAR_RATIO)
}

#[cfg(test)]
#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> Homography {
        Homography::from_rows([
            [0.8, 0.12, 30.0],
            [-0.07, 0.95, 12.0],
            [4.0e-4, -2.5e-4, 1.0],
        ])
    }

    /// `n` correspondences on a 400 x 400 template, `outlier_share` of them random.
    fn correspondences(
        n: usize,
        outlier_share: f64,
        noise_px: f64,
        seed: u64,
    ) -> (Vec<[f64; 2]>, Vec<[f64; 2]>, Vec<bool>) {
        let h = truth();
        let mut rng = SplitMix64::new(seed);
        let mut src = Vec::new();
        let mut dst = Vec::new();
        let mut is_inlier = Vec::new();
        for _ in 0..n {
            let p = [rng.next_f64() * 400.0, rng.next_f64() * 400.0];
            let outlier = rng.next_f64() < outlier_share;
            let q = if outlier {
                [rng.next_f64() * 450.0, rng.next_f64() * 450.0]
            } else {
                let q = h.apply(p).expect("finite");
                [
                    q[0] + noise_px * (2.0 * rng.next_f64() - 1.0),
                    q[1] + noise_px * (2.0 * rng.next_f64() - 1.0),
                ]
            };
            src.push(p);
            dst.push(q);
            is_inlier.push(!outlier);
        }
        (src, dst, is_inlier)
    }

    #[test]
    fn recovers_homography_with_half_outliers() {
        for seed in 0..5 {
            let (src, dst, is_inlier) = correspondences(200, 0.5, 1.0, seed);
            let fit = ransac_homography(
                &src,
                &dst,
                &RansacOptions {
                    seed,
                    ..RansacOptions::default()
                },
            )
            .expect("a fit");
            let h = truth();
            for p in [
                [0.0, 0.0],
                [400.0, 0.0],
                [400.0, 400.0],
                [0.0, 400.0],
                [200.0, 200.0],
            ] {
                let (a, b) = (
                    fit.dst_from_src.apply(p).expect("finite"),
                    h.apply(p).expect("finite"),
                );
                assert!(
                    (a[0] - b[0]).hypot(a[1] - b[1]) < 1.0,
                    "seed {seed}: {a:?} vs {b:?}"
                );
            }
            let true_inliers = is_inlier.iter().filter(|&&b| b).count();
            let wrong = fit.inliers.iter().filter(|&&i| !is_inlier[i]).count();
            assert!(
                fit.inliers.len() >= true_inliers * 95 / 100,
                "seed {seed}: {} of {true_inliers}",
                fit.inliers.len()
            );
            // Random points can fall within 3 px of the truth by chance, but rarely.
            assert!(wrong <= 3, "seed {seed}: {wrong} outliers accepted");
            assert!(fit.rms_px < 1.0, "seed {seed}: rms {}", fit.rms_px);
            assert!(
                fit.iterations < 400,
                "seed {seed}: {} iterations",
                fit.iterations
            );
        }
    }

    #[test]
    fn same_seed_same_result() {
        let (src, dst, _) = correspondences(120, 0.6, 0.5, 9);
        let options = RansacOptions::default();
        assert_eq!(
            ransac_homography(&src, &dst, &options),
            ransac_homography(&src, &dst, &options)
        );
    }

    #[test]
    fn pure_outliers_or_too_few_points_give_none() {
        let (src, dst, _) = correspondences(100, 1.0, 0.0, 3);
        assert!(ransac_homography(&src, &dst, &RansacOptions::default()).is_none());
        let (src, dst, _) = correspondences(11, 0.0, 0.0, 3);
        assert!(ransac_homography(&src, &dst, &RansacOptions::default()).is_none());
    }

    #[test]
    fn collinear_points_give_none() {
        let src: Vec<[f64; 2]> = (0..30).map(|i| [i as f64 * 10.0, i as f64 * 5.0]).collect();
        let dst: Vec<[f64; 2]> = src.iter().map(|p| [p[0] + 3.0, p[1] - 1.0]).collect();
        assert!(ransac_homography(&src, &dst, &RansacOptions::default()).is_none());
    }

    #[test]
    fn mirrored_correspondences_give_none() {
        let (src, _, _) = correspondences(60, 0.0, 0.0, 4);
        let dst: Vec<[f64; 2]> = src.iter().map(|p| [400.0 - p[0], p[1]]).collect();
        assert!(ransac_homography(&src, &dst, &RansacOptions::default()).is_none());
    }

    #[test]
    fn iteration_count_formula() {
        assert_eq!(adaptive_iterations(10, 10, 0.999), 1);
        // w = 0.5: ln(0.001) / ln(1 - 1/16) = 107.03.
        assert_eq!(adaptive_iterations(50, 100, 0.999), 108);
        assert_eq!(adaptive_iterations(0, 100, 0.999), usize::MAX);
    }
}
