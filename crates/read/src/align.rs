//! Dense photometric refinement of a template-to-image homography: inverse-compositional
//! Gauss-Newton (Baker and Matthews) over the template's strongest-gradient pixels, both
//! images compared after a local contrast normalisation (so lighting that varies over the
//! face, a shadow's edge or glare matter only where they are), with Tukey weights for what
//! the template does not show (the pointer, its shadow, glare).
//!
//! The feature fit rests on a few dozen corners, each placed to about a pixel; this uses
//! a thousand or more edge pixels of the printed face. Only pixels of the dial plane are
//! used: the bezel and glass stand above it, and a homography can hold one plane only.

use gaugebot_geometry::Homography;
use nalgebra::{SMatrix, SVector};

use crate::filter::{crop, gaussian_blur};
use crate::gray::{GrayF32, sample_bilinear};

/// Settings of the refinement.
#[derive(Debug, Clone)]
pub struct AlignOptions {
    /// Blur applied to template and image alike, pixels, per level from coarse to fine: a
    /// heavy blur first widens the basin of convergence, a light one then gives precision
    /// (and evens out the sharpness of a drawn template against a camera's image).
    pub blur_px: Vec<f32>,
    /// Template and image are compared as (value - local mean) / local deviation (over
    /// about 15 px), so a shadow's edge or a glare spot changes the comparison only near
    /// it; local deviations below this (grey levels) count as this, so that flat paper is
    /// not amplified into noise.
    pub min_deviation: f32,
    /// Side of the grid cells of which each contributes its strongest-gradient pixel.
    pub cell_px: u32,
    /// A cell's best pixel must have at least this gradient (contrast-normalised units per
    /// pixel).
    pub min_gradient: f32,
    /// Gauss-Newton iterations at most.
    pub max_iterations: usize,
    /// The refinement has converged when the dial's rim moves less than this, pixels. A
    /// twentieth of a pixel at the rim is a hundredth of a degree on a 150 px dial; 180
    /// simulated paper-type views read the same to 0.0001 of a division at 0.002, 0.01, 0.03,
    /// 0.05 and 0.1, with 5.7 -> 4.6 iterations from 0.002 to 0.03.
    pub converged_px: f64,
    /// Tukey's constant in robust standard deviations.
    pub tukey_c: f64,
    /// The refinement may move the dial's rim at most this far from the start, template
    /// pixels; further means it went to another minimum, and the start is kept. Features
    /// crowd where the print is, so a feature fit can be several pixels off at a blank
    /// part of the rim (8 px on a simulated view whose lower half lay in shadow).
    pub max_shift_px: f64,
}

impl Default for AlignOptions {
    fn default() -> Self {
        AlignOptions {
            blur_px: vec![1.0],
            min_deviation: 0.05,
            cell_px: 4,
            min_gradient: 0.05,
            max_iterations: 30,
            converged_px: 0.05,
            tukey_c: 4.685,
            max_shift_px: 12.0,
        }
    }
}

/// One template pixel of the refinement.
#[derive(Debug, Clone, Copy)]
struct AlignPoint {
    /// Normalised template coordinates: `(x - centre) / scale`.
    u: f64,
    v: f64,
    /// Blurred, contrast-normalised template value.
    t: f64,
    /// Steepest-descent image: the template's gradient times the warp's Jacobian at the
    /// identity, per homography parameter.
    j: [f64; 8],
}

/// The pixels selected at one blur.
#[derive(Debug, Clone)]
struct AlignLevel {
    points: Vec<AlignPoint>,
    blur_px: f32,
}

/// A template prepared for refinement: its selected pixels in normalised coordinates, per
/// blur level.
#[derive(Debug, Clone)]
pub struct AlignTemplate {
    levels: Vec<AlignLevel>,
    /// Template pixel `p` has normalised coordinates `(p - centre) / scale`.
    centre: [f64; 2],
    scale: f64,
}

/// A refined homography.
#[derive(Debug, Clone, Copy)]
pub struct Refined {
    /// Template pixels to image pixels.
    pub image_from_template: Homography,
    /// Gauss-Newton iterations run.
    pub iterations: usize,
    /// Robust standard deviation of the residual, in the template's normalised units.
    pub residual_sigma: f64,
    /// Points used in the last iteration (inside the image, not rejected as outliers).
    pub inliers: usize,
    /// Standard deviation of the direction of a line through the centre, radians: the
    /// rotation the fit leaves uncertain, from its Gauss-Newton covariance.
    pub rotation_sigma_rad: f64,
}

impl AlignTemplate {
    /// Selects the pixels of `template` for which `inside` (template pixel centre) holds:
    /// per grid cell the one with the strongest gradient, if strong enough. `centre` and
    /// `scale` set the normalised frame (the pivot and the dial's radius keep the normal
    /// equations well conditioned).
    pub fn new(
        template: &GrayF32,
        inside: impl Fn(f64, f64) -> bool,
        centre: [f64; 2],
        scale: f64,
        options: &AlignOptions,
    ) -> AlignTemplate {
        let levels = options
            .blur_px
            .iter()
            .map(|&blur_px| AlignLevel {
                points: select_points(template, &inside, centre, scale, blur_px, options),
                blur_px,
            })
            .collect();
        AlignTemplate {
            levels,
            centre,
            scale,
        }
    }

    /// Number of template pixels the finest level uses.
    pub fn len(&self) -> usize {
        self.levels.last().map_or(0, |l| l.points.len())
    }

    /// Whether no pixel qualified (a blank template).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Refines `image_from_template` (template pixels to `image` pixels) so that the image
    /// matches the template under it, level by level. `None` when too few points fall in
    /// the image, the normal equations are singular, or the fit wandered further than
    /// [`AlignOptions::max_shift_px`]: the caller keeps its start.
    pub fn refine(
        &self,
        image: &GrayF32,
        image_from_template: &Homography,
        options: &AlignOptions,
    ) -> Option<Refined> {
        let (s, [cx, cy]) = (self.scale, self.centre);
        let template_from_normal =
            Homography::from_rows([[s, 0.0, cx], [0.0, s, cy], [0.0, 0.0, 1.0]]);
        // Only the dial's surroundings are prepared: the box around the rim where the start
        // puts it, widened for the shift allowed and the filters' reach.
        let rim: Vec<[f64; 2]> = (0..16)
            .filter_map(|k| {
                let t = k as f64 * std::f64::consts::PI / 8.0;
                image_from_template.apply([cx + s * t.cos(), cy + s * t.sin()])
            })
            .collect();
        if rim.len() < 16 {
            return None;
        }
        let reach = options.max_shift_px
            + (CONTRAST_BLOCK_PX * (CONTRAST_SPAN + 1) / 2) as f64
            + 3.0 * options.blur_px.iter().fold(0.0f32, |a, &b| a.max(b)) as f64
            + 2.0;
        let lo = rim
            .iter()
            .fold([f64::INFINITY; 2], |a, p| [a[0].min(p[0]), a[1].min(p[1])]);
        let hi = rim.iter().fold([f64::NEG_INFINITY; 2], |a, p| {
            [a[0].max(p[0]), a[1].max(p[1])]
        });
        // The region is resampled to the template's scale (image pixels per template pixel
        // from the rim's extent), so the blur and the normalisation's squares mean the
        // same on every image: on the images' own, coarser pixels the simulated views read
        // worse (paper-type3: needle direction 0.12 -> 0.19 deg).
        let zoom = ((hi[0] - lo[0]) + (hi[1] - lo[1])) / (4.0 * s);
        let reach = reach * zoom;
        let (region, [x0, y0]) = crop(
            image,
            [lo[0] - reach, lo[1] - reach],
            [hi[0] + reach, hi[1] + reach],
        )?;
        let image = crate::filter::resize(&region, 1.0 / zoom);
        let (kx, ky) = (
            region.width() as f64 / image.width() as f64,
            region.height() as f64 / image.height() as f64,
        );
        let image_from_crop = Homography::translation(x0, y0).compose(&Homography::scaling(kx, ky));
        let start = image_from_crop
            .inverse()?
            .compose(image_from_template)
            .compose(&template_from_normal);
        let mut warp = start;
        let mut iterations = 0;
        let mut last = None;
        for level in &self.levels {
            let blurred = gaussian_blur(&image, level.blur_px);
            let contrast = LocalContrast::new(&blurred, options);
            let fit = gauss_newton(&level.points, &blurred, &contrast, warp, options)?;
            iterations += fit.iterations;
            warp = fit.warp;
            last = Some(fit);
        }
        let last = last?;
        if rim_motion(&start, &warp)? > options.max_shift_px {
            return None;
        }
        Some(Refined {
            image_from_template: image_from_crop
                .compose(&warp)
                .compose(&template_from_normal.inverse()?)
                .normalized(),
            iterations,
            residual_sigma: last.sigma,
            inliers: last.inliers,
            rotation_sigma_rad: last.rotation_sigma_rad,
        })
    }
}

/// The outcome of one level's Gauss-Newton iterations.
struct LevelFit {
    /// Normalised template coordinates to image pixels.
    warp: Homography,
    iterations: usize,
    sigma: f64,
    inliers: usize,
    rotation_sigma_rad: f64,
}

/// The residuals of the points at one warp.
struct Evaluation {
    /// Per point: image minus template (NaN outside the image).
    residuals: Vec<f64>,
    /// Tukey weights of the residuals.
    weights: Vec<f64>,
    /// Sum of Tukey's loss over the points (the most for points outside the image).
    cost: f64,
}

/// Samples `image` under `warp` at `points` (contrast-normalised as the template was),
/// matches gain and offset to the template by least squares weighted by `weights`
/// (`None`: uniform), and weighs the residuals by Tukey's loss with constant `tukey`.
fn evaluate(
    points: &[AlignPoint],
    image: &GrayF32,
    contrast: &LocalContrast,
    warp: &Homography,
    weights: Option<&[f64]>,
    tukey: f64,
) -> Option<Evaluation> {
    let m = warp.to_rows();
    let mut residuals: Vec<f64> = points
        .iter()
        .map(|p| {
            let wz = m[2][0] * p.u + m[2][1] * p.v + m[2][2];
            let x = (m[0][0] * p.u + m[0][1] * p.v + m[0][2]) / wz;
            let y = (m[1][0] * p.u + m[1][1] * p.v + m[1][2]) / wz;
            sample_bilinear(image, x, y).map_or(f64::NAN, |v| contrast.normalise(x, y, v as f64))
        })
        .collect();
    if residuals.iter().filter(|r| r.is_finite()).count() < points.len() / 2 {
        return None;
    }
    // Gain and offset: i = g t + o.
    let (mut sw, mut st, mut stt, mut si, mut sit) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (k, (p, &i)) in points.iter().zip(&residuals).enumerate() {
        let w = weights.map_or(1.0, |w| w[k]);
        if !(i.is_finite() && w > 0.0) {
            continue;
        }
        sw += w;
        st += w * p.t;
        stt += w * p.t * p.t;
        si += w * i;
        sit += w * i * p.t;
    }
    let det = sw * stt - st * st;
    if det.is_nan() || det <= 1e-12 * sw * sw {
        return None;
    }
    let gain = (sw * sit - st * si) / det;
    let offset = (si - gain * st) / sw;
    if gain.is_nan() || gain <= 1e-3 {
        return None;
    }
    let cap = tukey * tukey / 6.0;
    let mut cost = 0.0;
    let mut new_weights = Vec::with_capacity(points.len());
    for (p, r) in points.iter().zip(residuals.iter_mut()) {
        // Residual in the template's units.
        *r = (*r - offset) / gain - p.t;
        let q = 1.0 - (*r / tukey).powi(2);
        // NaN (outside the image) fails the test too.
        if r.abs() < tukey {
            new_weights.push(q * q);
            cost += cap * (1.0 - q * q * q);
        } else {
            new_weights.push(0.0);
            cost += cap;
        }
    }
    Some(Evaluation {
        residuals,
        weights: new_weights,
        cost,
    })
}

/// Inverse-compositional Gauss-Newton of `warp` (normalised template coordinates to pixels
/// of `image`, which is blurred as the points' template was), with step halving whenever
/// a step would raise the robust cost: shadows and glare the normalisation cannot follow
/// must not walk the fit away.
///
/// A camera's image is blurrier than a drawn template, so its residuals grow more slowly
/// with misalignment than the template's gradients predict and plain steps fall short by
/// a steady factor; that factor is measured from each accepted step (the residuals'
/// change against the change predicted) and divided out of the next.
fn gauss_newton(
    points: &[AlignPoint],
    image: &GrayF32,
    contrast: &LocalContrast,
    mut warp: Homography,
    options: &AlignOptions,
) -> Option<LevelFit> {
    if points.len() < 32 {
        return None;
    }
    // Tukey's constant from a first, unweighted look; the weights it gives then fix the
    // photometric match of the start.
    let first = evaluate(points, image, contrast, &warp, None, f64::INFINITY)?;
    let tukey = options.tukey_c * robust_sigma(&first.residuals)?;
    let mut state = evaluate(points, image, contrast, &warp, None, tukey)?;
    state = evaluate(points, image, contrast, &warp, Some(&state.weights), tukey)?;
    let mut iterations = 0;
    let mut hessian;
    let mut boost: f64 = 1.0;
    loop {
        iterations += 1;
        // The normal equations' upper triangle only (the Hessian is symmetric), each
        // product rounded as `(w j) j^T` would round it.
        let mut upper = [[0.0f64; 8]; 8];
        let mut gradient = SVector::<f64, 8>::zeros();
        for ((p, &w), &r) in points.iter().zip(&state.weights).zip(&state.residuals) {
            if w <= 0.0 {
                continue;
            }
            for (a, (row, &ja)) in upper.iter_mut().zip(&p.j).enumerate() {
                let wj = w * ja;
                for (h, &jb) in row[a..].iter_mut().zip(&p.j[a..]) {
                    *h += wj * jb;
                }
                gradient[a] += w * r * ja;
            }
        }
        hessian = SMatrix::<f64, 8, 8>::from_fn(|a, b| upper[a.min(b)][a.max(b)]);
        let step = hessian.cholesky()?.solve(&gradient);
        let mut accepted = None;
        let mut lambda = boost;
        while lambda > boost / 16.0 {
            let d = (step * lambda).data.0[0];
            let delta = Homography::from_rows([
                [1.0 + d[0], d[1], d[2]],
                [d[3], 1.0 + d[4], d[5]],
                [d[6], d[7], 1.0],
            ]);
            let next = warp.compose(&delta.inverse()?);
            if let Some(e) = evaluate(points, image, contrast, &next, Some(&state.weights), tukey)
                && e.cost <= state.cost
            {
                accepted = Some((next, e, lambda));
                break;
            }
            lambda *= 0.5;
        }
        let Some((next, e, lambda)) = accepted else {
            break;
        };
        // How much of the predicted change of the residuals the step achieved.
        let (mut achieved, mut predicted) = (0.0, 0.0);
        for (k, p) in points.iter().enumerate() {
            let (w, r0, r1) = (state.weights[k], state.residuals[k], e.residuals[k]);
            if w <= 0.0 || !r1.is_finite() {
                continue;
            }
            let jd: f64 = p.j.iter().zip(step.iter()).map(|(a, b)| a * b).sum::<f64>() * lambda;
            achieved += w * (r0 - r1) * jd;
            predicted += w * jd * jd;
        }
        if predicted > 0.0 && achieved > 0.0 {
            boost = (lambda * predicted / achieved).clamp(1.0, 4.0);
        }
        let moved = rim_motion(&warp, &next)?;
        warp = next;
        state = e;
        if moved < options.converged_px || iterations >= options.max_iterations {
            break;
        }
    }
    // Parameter covariance sigma^2 H^-1. A small rotation about the centre by `a` sets
    // parameter 1 to -a and parameter 3 to a (x' = x - a y, y' = a x + y), so its variance
    // is that of (p3 - p1) / 2.
    let sigma = robust_sigma(&state.residuals)?;
    let covariance = hessian.try_inverse()? * sigma * sigma;
    let rotation_var = (covariance[(3, 3)] + covariance[(1, 1)] - 2.0 * covariance[(1, 3)]) / 4.0;
    Some(LevelFit {
        warp,
        iterations,
        sigma,
        inliers: state.weights.iter().filter(|&&w| w > 0.0).count(),
        rotation_sigma_rad: rotation_var.max(0.0).sqrt(),
    })
}

/// Local means and deviations of an image, on a grid of nodes [`CONTRAST_BLOCK_PX`] apart
/// (each over the square of [`CONTRAST_SPAN`] blocks around it), bilinearly interpolated
/// between the nodes: both vary slowly, and the refinement needs them only where its
/// points fall.
struct LocalContrast {
    /// Per node: the local mean and the inverse local deviation.
    nodes: Vec<[f64; 2]>,
    columns: usize,
    rows: usize,
}

/// Side of the blocks whose sums make the local contrast's grid, pixels.
const CONTRAST_BLOCK_PX: usize = 3;

const _: () = assert!(
    CONTRAST_BLOCK_PX == 3,
    "LocalContrast::new sums blocks of three pixels"
);

/// Blocks on the side of the square over which a node's mean and deviation are taken
/// (odd): 5 blocks of 3 px, a 15 px square, a few tick pitches of a dial. A larger square
/// spreads a shadow's edge over more points; a smaller one read the simulated views no
/// better.
const CONTRAST_SPAN: usize = 5;

impl LocalContrast {
    fn new(image: &GrayF32, options: &AlignOptions) -> LocalContrast {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let b = CONTRAST_BLOCK_PX;
        let (columns, rows) = (w.div_ceil(b).max(2), h.div_ceil(b).max(2));
        // Per block: pixel count, sum and sum of squares, summed along each row of pixels
        // first (in single precision: a block row holds three values).
        // Kept as three planes, each pass over a row a loop of its own, so that they
        // vectorise (the sums are taken in the same order as pixel by pixel).
        let mut counts = vec![0.0f64; columns * rows];
        let mut sums = vec![0.0f64; columns * rows];
        let mut squares = vec![0.0f64; columns * rows];
        let full = w / b;
        let (mut s, mut q) = (vec![0.0f32; columns], vec![0.0f32; columns]);
        for (y, row) in image.as_raw().chunks_exact(w.max(1)).enumerate() {
            let at = (y / b) * columns;
            crate::simd::vectorized(
                #[inline(always)]
                || {
                    for (k, chunk) in row.chunks_exact(b).enumerate().take(full) {
                        let (v0, v1, v2) = (chunk[0], chunk[1], chunk[2]);
                        s[k] = v0 + v1 + v2;
                        q[k] = v0 * v0 + v1 * v1 + v2 * v2;
                    }
                },
            );
            let mut used = full;
            if full < columns {
                // The row's last, partial block.
                let tail = &row[full * b..];
                let (mut ts, mut tq) = (0.0f32, 0.0f32);
                for &v in tail {
                    ts += v;
                    tq += v * v;
                }
                (s[full], q[full]) = (ts, tq);
                counts[at + full] += tail.len() as f64;
                used = full + 1;
            }
            crate::simd::vectorized(
                #[inline(always)]
                || {
                    let (c, sum, sq) = (
                        &mut counts[at..at + full],
                        &mut sums[at..at + used],
                        &mut squares[at..at + used],
                    );
                    for v in c {
                        *v += b as f64;
                    }
                    for (o, &v) in sum.iter_mut().zip(&s[..used]) {
                        *o += v as f64;
                    }
                    for (o, &v) in sq.iter_mut().zip(&q[..used]) {
                        *o += v as f64;
                    }
                },
            );
        }
        let blocks = |k: usize| [counts[k], sums[k], squares[k]];
        // Each node's square of blocks from a summed-area table over the blocks: four
        // look-ups instead of a sum over the square.
        let stride = columns + 1;
        let mut table = vec![[0.0f64; 3]; stride * (rows + 1)];
        for j in 0..rows {
            let mut run = [0.0f64; 3];
            for i in 0..columns {
                let block = blocks(j * columns + i);
                let above = table[j * stride + i + 1];
                for c in 0..3 {
                    run[c] += block[c];
                    table[(j + 1) * stride + i + 1][c] = above[c] + run[c];
                }
            }
        }
        let floor = (options.min_deviation as f64).powi(2);
        let reach = CONTRAST_SPAN / 2;
        let mut nodes = Vec::with_capacity(columns * rows);
        for j in 0..rows {
            let (j0, j1) = (j.saturating_sub(reach), (j + reach + 1).min(rows));
            for i in 0..columns {
                let (i0, i1) = (i.saturating_sub(reach), (i + reach + 1).min(columns));
                let at = |i: usize, j: usize| table[j * stride + i];
                let (a, bb, c, d) = (at(i1, j1), at(i0, j1), at(i1, j0), at(i0, j0));
                let acc: [f64; 3] = std::array::from_fn(|k| a[k] - bb[k] - c[k] + d[k]);
                let n = acc[0].max(1.0);
                let (mean, mean_sq) = (acc[1] / n, acc[2] / n);
                nodes.push([mean, 1.0 / (mean_sq - mean * mean).max(floor).sqrt()]);
            }
        }
        LocalContrast {
            nodes,
            columns,
            rows,
        }
    }

    /// `(v - mean) / deviation` at `(x, y)`.
    fn normalise(&self, x: f64, y: f64, v: f64) -> f64 {
        // Node (i, j) sits at the centre of block (i, j).
        let b = CONTRAST_BLOCK_PX as f64;
        let gx = (x / b - 0.5).clamp(0.0, (self.columns - 1) as f64);
        let gy = (y / b - 0.5).clamp(0.0, (self.rows - 1) as f64);
        let (i, j) = (
            (gx as usize).min(self.columns - 2),
            (gy as usize).min(self.rows - 2),
        );
        let (tx, ty) = (gx - i as f64, gy - j as f64);
        let at = |i: usize, j: usize| self.nodes[j * self.columns + i];
        let lerp =
            |a: [f64; 2], b: [f64; 2], t: f64| [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t];
        let top = lerp(at(i, j), at(i + 1, j), tx);
        let bottom = lerp(at(i, j + 1), at(i + 1, j + 1), tx);
        let [mean, inv_dev] = lerp(top, bottom, ty);
        (v - mean) * inv_dev
    }
}

/// 1.4826 times the median absolute residual (the finite ones).
fn robust_sigma(residuals: &[f64]) -> Option<f64> {
    let mut abs: Vec<f64> = residuals
        .iter()
        .filter(|r| r.is_finite())
        .map(|r| r.abs())
        .collect();
    if abs.is_empty() {
        return None;
    }
    let mid = abs.len() / 2;
    let (_, median, _) = abs.select_nth_unstable_by(mid, f64::total_cmp);
    Some((*median * 1.4826).max(1e-6))
}

/// Largest distance between where `a` and `b` put the unit circle's points (the dial's
/// rim in normalised coordinates), pixels.
fn rim_motion(a: &Homography, b: &Homography) -> Option<f64> {
    let mut worst: f64 = 0.0;
    for k in 0..8 {
        let t = k as f64 * std::f64::consts::FRAC_PI_4;
        let p = [t.cos(), t.sin()];
        let (pa, pb) = (a.apply(p)?, b.apply(p)?);
        worst = worst.max((pa[0] - pb[0]).hypot(pa[1] - pb[1]));
    }
    Some(worst)
}

/// Per grid cell of `template` blurred by `blur_px`, the pixel inside the region with the
/// strongest gradient, if strong enough.
fn select_points(
    template: &GrayF32,
    inside: &impl Fn(f64, f64) -> bool,
    centre: [f64; 2],
    scale: f64,
    blur_px: f32,
    options: &AlignOptions,
) -> Vec<AlignPoint> {
    let smooth = gaussian_blur(template, blur_px);
    let contrast = LocalContrast::new(&smooth, options);
    let blurred: GrayF32 = image::ImageBuffer::from_fn(smooth.width(), smooth.height(), |x, y| {
        let (cx, cy) = (x as f64 + 0.5, y as f64 + 0.5);
        image::Luma([contrast.normalise(cx, cy, smooth.get_pixel(x, y)[0] as f64) as f32])
    });
    let (w, h) = blurred.dimensions();
    let data = blurred.as_raw();
    let at = |x: u32, y: u32| data[(y * w + x) as usize] as f64;
    let cell = options.cell_px.max(1);
    let mut points = Vec::new();
    for cy in (1..h.saturating_sub(1)).step_by(cell as usize) {
        for cx in (1..w.saturating_sub(1)).step_by(cell as usize) {
            let mut best: Option<(f64, u32, u32, f64, f64)> = None;
            for y in cy..(cy + cell).min(h - 1) {
                for x in cx..(cx + cell).min(w - 1) {
                    let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                    if !inside(px, py) {
                        continue;
                    }
                    let gx = 0.5 * (at(x + 1, y) - at(x - 1, y));
                    let gy = 0.5 * (at(x, y + 1) - at(x, y - 1));
                    let g = gx.hypot(gy);
                    if best.is_none_or(|b| g > b.0) {
                        best = Some((g, x, y, gx, gy));
                    }
                }
            }
            let Some((g, x, y, gx, gy)) = best else {
                continue;
            };
            if g < options.min_gradient as f64 {
                continue;
            }
            let u = (x as f64 + 0.5 - centre[0]) / scale;
            let v = (y as f64 + 0.5 - centre[1]) / scale;
            // Gradient per normalised unit.
            let (gu, gv) = (gx * scale, gy * scale);
            let radial = gu * u + gv * v;
            points.push(AlignPoint {
                u,
                v,
                t: at(x, y),
                j: [
                    gu * u,
                    gu * v,
                    gu,
                    gv * u,
                    gv * v,
                    gv,
                    -u * radial,
                    -v * radial,
                ],
            });
        }
    }
    points
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{ImageBuffer, Luma};

    /// A dial-like face: dark ticks on a ring and a few dark blobs on a light ground.
    fn face(size: u32) -> GrayF32 {
        let c = size as f64 / 2.0;
        ImageBuffer::from_fn(size, size, |x, y| {
            let (dx, dy) = (x as f64 + 0.5 - c, y as f64 + 0.5 - c);
            let r = dx.hypot(dy) / c;
            let a = dy.atan2(dx).to_degrees();
            let tick = (0.7..0.85).contains(&r) && (a.rem_euclid(9.0) < 1.5);
            let blob = ((dx - 0.3 * c).hypot(dy + 0.2 * c) < 0.08 * c)
                || ((dx + 0.25 * c).hypot(dy - 0.35 * c) < 0.05 * c);
            Luma([if tick || blob { 0.15 } else { 0.9 }])
        })
    }

    /// The template seen through `image_from_template`, each image pixel the template's
    /// grey level under it put through `light` (position in the image, grey level).
    fn view(
        template: &GrayF32,
        image_from_template: &Homography,
        light: impl Fn(f64, f64, f32) -> f32,
    ) -> GrayF32 {
        let back = image_from_template.inverse().unwrap();
        let (w, h) = template.dimensions();
        ImageBuffer::from_fn(w, h, |x, y| {
            let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
            let p = back.apply([px, py]).unwrap();
            Luma([light(
                px,
                py,
                sample_bilinear(template, p[0], p[1]).unwrap_or(0.9),
            )])
        })
    }

    /// A small rotation, shear and perspective with a shift of about 1.5 px.
    fn small_warp() -> Homography {
        let a = 0.6f64.to_radians();
        Homography::from_rows([
            [a.cos() * 1.01, -a.sin(), 1.3],
            [a.sin(), a.cos() * 0.995, -0.8],
            [2e-5, -1e-5, 1.0],
        ])
    }

    /// Largest distance between where two maps put the rim at 0.9 of the face's radius.
    fn rim_error(a: &Homography, b: &Homography, c: f64) -> f64 {
        let rim = Homography::from_rows([[0.9 * c, 0.0, c], [0.0, 0.9 * c, c], [0.0, 0.0, 1.0]]);
        rim_motion(&a.compose(&rim), &b.compose(&rim)).unwrap()
    }

    fn prepared(template: &GrayF32, c: f64) -> AlignTemplate {
        let options = AlignOptions::default();
        AlignTemplate::new(
            template,
            |x, y| (x - c).hypot(y - c) < 0.95 * c,
            [c, c],
            c,
            &options,
        )
    }

    #[test]
    fn local_contrast_matches_its_direct_sums() {
        // Odd sizes, so the last blocks are partial.
        let image: GrayF32 = ImageBuffer::from_fn(47, 31, |x, y| {
            Luma([((x * 7 + y * 13) % 17) as f32 / 17.0 + (x as f32 * 0.05).sin()])
        });
        let options = AlignOptions::default();
        let contrast = LocalContrast::new(&image, &options);
        let b = CONTRAST_BLOCK_PX;
        let reach = (CONTRAST_SPAN / 2 * b) as i64;
        let floor = (options.min_deviation as f64).powi(2);
        for j in 0..contrast.rows {
            for i in 0..contrast.columns {
                // The node's square: its block and `reach` pixels of blocks on each side.
                let (x0, y0) = ((i * b) as i64 - reach, (j * b) as i64 - reach);
                let (x1, y1) = (
                    x0 + (CONTRAST_SPAN * b) as i64,
                    y0 + (CONTRAST_SPAN * b) as i64,
                );
                let (mut n, mut s, mut q) = (0.0, 0.0, 0.0);
                for y in y0.max(0)..y1.min(31) {
                    for x in x0.max(0)..x1.min(47) {
                        let v = image.get_pixel(x as u32, y as u32)[0] as f64;
                        (n, s, q) = (n + 1.0, s + v, q + v * v);
                    }
                }
                let mean = s / n;
                let inv_dev = 1.0 / (q / n - mean * mean).max(floor).sqrt();
                let node = contrast.nodes[j * contrast.columns + i];
                assert!((node[0] - mean).abs() < 1e-5, "node {i},{j}");
                assert!((node[1] - inv_dev).abs() < 1e-4 * inv_dev, "node {i},{j}");
            }
        }
    }

    #[test]
    fn recovers_a_small_warp_under_changed_gain_and_offset() {
        let (size, c) = (200, 100.0);
        let template = crate::filter::gaussian_blur(&face(size), 1.5);
        let truth = small_warp();
        let image = view(&template, &truth, |_, _, v| v * 0.7 + 0.12);
        let align = prepared(&template, c);
        assert!(align.len() > 200, "{} points", align.len());
        let start = Homography::identity();
        assert!(rim_error(&start, &truth, c) > 1.5);
        let refined = align
            .refine(&image, &start, &AlignOptions::default())
            .unwrap();
        let err = rim_error(&refined.image_from_template, &truth, c);
        // Measured 0.014 px.
        assert!(
            err < 0.05,
            "rim error {err:.3} px after {} iterations",
            refined.iterations
        );
        assert!(refined.rotation_sigma_rad > 0.0 && refined.rotation_sigma_rad < 1e-3);
    }

    #[test]
    fn a_needle_and_a_hard_shadow_do_not_pull_the_fit() {
        let (size, c) = (200, 100.0);
        let template = crate::filter::gaussian_blur(&face(size), 1.5);
        let truth = small_warp();
        // A dark needle from the centre toward the upper right, and the left third of the
        // face in a shadow of half the light, with a sharp edge.
        let image = view(&template, &truth, |x, y, v| {
            let (dx, dy) = (x - c, y - c);
            let along = (dx - dy) / 2f64.sqrt();
            let across = (dx + dy) / 2f64.sqrt();
            let needle = (0.0..0.8 * c).contains(&along) && across.abs() < 2.0;
            let lit = if x < 0.66 * c { 0.5 } else { 1.0 };
            if needle { 0.1 } else { v * lit }
        });
        let refined = prepared(&template, c)
            .refine(&image, &Homography::identity(), &AlignOptions::default())
            .unwrap();
        let err = rim_error(&refined.image_from_template, &truth, c);
        // Measured 0.072 px: the normalisation is off within a few pixels of the shadow's
        // edge (0.175 px with a 20 px normalisation square, 0.107 with 12 px).
        assert!(
            err < 0.15,
            "rim error {err:.3} px after {} iterations",
            refined.iterations
        );
    }

    #[test]
    fn a_rotation_of_3_px_at_the_rim_converges() {
        let (size, c) = (200, 100.0);
        let template = crate::filter::gaussian_blur(&face(size), 1.5);
        // The image turned by 2 degrees about the centre: the ticks (1.5 degrees wide, 9
        // apart) 3 px from where the start puts them. This is the basin's edge for a turn:
        // at 3 and 5 degrees the fit is refused, at 10 it can stop in a wrong minimum
        // within the shift allowed. Feature fits are off by less in turn; their larger
        // errors (up to 8 px on the simulated views) are in perspective, where the face's
        // broad shapes guide the fit.
        let a = 2f64.to_radians();
        let turn = Homography::translation(c, c)
            .compose(&Homography::from_rows([
                [a.cos(), -a.sin(), 0.0],
                [a.sin(), a.cos(), 0.0],
                [0.0, 0.0, 1.0],
            ]))
            .compose(&Homography::translation(-c, -c));
        assert!(rim_error(&Homography::identity(), &turn, c) > 3.0);
        let image = view(&template, &turn, |_, _, v| v);
        let refined = prepared(&template, c)
            .refine(&image, &Homography::identity(), &AlignOptions::default())
            .expect("within the shift allowed");
        let err = rim_error(&refined.image_from_template, &turn, c);
        assert!(
            err < 0.1,
            "rim error {err:.3} px after {} iterations",
            refined.iterations
        );
    }
}
