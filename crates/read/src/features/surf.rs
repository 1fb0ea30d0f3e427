//! SURF, "Speeded-Up Robust Features" (Bay, Tuytelaars and Van Gool, ECCV 2006), the
//! detector and descriptor the seed paper matches templates with.
//!
//! - **Detector**: box-filter approximations `Dxx`, `Dyy`, `Dxy` of the Gaussian second
//!   derivatives on an [`IntegralImage`], at filter sizes `L` = 9, 15, 21, 27 (octave 1),
//!   15, 27, 39, 51 (octave 2), 27, 51, 75, 99 (octave 3) and 51, 99, 147, 195 (octave 4),
//!   sampled every 1, 2, 4, 8 pixels. The response is `det = Dxx Dyy - (0.9 Dxy)^2` with
//!   each filter normalised by its area `L^2`. Maxima over their 3 x 3 x 3 neighbourhood
//!   (space and scale) above [`SurfOptions::hessian_threshold`] are refined to sub-pixel
//!   and sub-scale position by fitting a 3-D quadratic. The scale of a keypoint is the
//!   Gaussian `sigma = 1.2 L / 9` (`L = 9` is `sigma = 1.2`). Box filters are not
//!   Gaussians: a Gaussian blob of `sigma = b` is detected at `s ≈ 0.75 b` (a Gaussian
//!   filter would peak at `b`); scales stay proportional, which is what matching needs.
//! - **Orientation**: Haar wavelet responses of size `4s` at the points of a grid of step
//!   `s` within radius `6s`, weighted by a Gaussian of `sigma = 2s`; the orientation is the
//!   direction of the largest sum of responses in a sliding window of `pi/3`. U-SURF (upright)
//!   skips this and uses angle 0, which is more distinctive when the views are near-upright.
//! - **Descriptor**: a `20s` square window along the orientation, 4 x 4 subregions of 5 x 5
//!   samples of Haar responses of size `2s` (taken in the image axes and rotated into the
//!   keypoint frame), Gaussian-weighted with `sigma = 3.3s`; each subregion contributes
//!   `sum dx, sum dy, sum |dx|, sum |dy|`; the 64 values are normalised to unit length. The
//!   sign of the Laplacian (`Dxx + Dyy`) is kept: bright blobs on dark ground never match
//!   dark blobs on bright ground.
//! - **Sub-pixel wavelets**: orientation and descriptor wavelets are centred at the exact
//!   (rotated, scaled) sample points with sides of exactly `4s` and `2s`, their integrals
//!   taken over the pixels as constant squares ([`IntegralImage::area_sum`]'s bilinear
//!   look-up) rather than rounded to whole pixels; this made more matches survive RANSAC.
//!
//! Image values are in `[0, 1]` and the filters are area-normalised, so the Hessian
//! threshold is on the scale of OpenSURF's (whose default is 0.0004).

use image::GrayImage;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::integral::IntegralImage;
use super::{Keypoint, mask_covers};
use crate::gray::GrayF32;

/// Weight of `Dxy` in the determinant: it balances the box filters' approximation of the
/// Gaussian derivatives (Bay et al., eq. 3: `|Lxy|F |Dxx|F / (|Lxx|F |Dxy|F) ≈ 0.9`).
const DXY_WEIGHT: f64 = 0.9;

/// Octaves the detector can scan (filter sizes up to 195 pixels).
pub const MAX_OCTAVES: usize = 4;

/// Filter sizes per octave; maxima are looked for in the middle two.
const LAYERS_PER_OCTAVE: usize = 4;

/// The Gaussian scale of a box filter of side `L`: `sigma = 1.2 L / 9`.
const SIGMA_PER_FILTER_SIZE: f64 = 1.2 / 9.0;

/// A quadratic fit moving a maximum by more than this many samples in any direction means
/// the maximum is not well localised; such candidates are dropped (as in OpenCV; a tie
/// between two samples gives exactly 0.5).
const MAX_INTERPOLATION_OFFSET: f64 = 1.0;

/// Orientation: radius of the sampled disc, in units of `s`.
const ORIENTATION_RADIUS: i64 = 6;
/// Orientation: Gaussian weight `sigma`, in units of `s`.
const ORIENTATION_SIGMA: f64 = 2.0;
/// Orientation: half the side of the Haar wavelets (side `4s`), in units of `s`.
const ORIENTATION_HAAR_HALF: f64 = 2.0;
/// Orientation: width of the sliding window, radians.
const ORIENTATION_WINDOW_RAD: f64 = std::f64::consts::FRAC_PI_3;

/// Descriptor: samples per side of the window (4 subregions of 5).
const DESCRIPTOR_SAMPLES: usize = 20;
/// Descriptor: samples per side of a subregion.
const SUBREGION_SAMPLES: usize = 5;
/// Descriptor: half the side of the Haar wavelets (side `2s`), in units of `s`.
const DESCRIPTOR_HAAR_HALF: f64 = 1.0;
/// Descriptor: Gaussian weight `sigma`, in units of `s`.
const DESCRIPTOR_SIGMA: f64 = 3.3;

/// Length of a SURF descriptor.
pub const DESCRIPTOR_LEN: usize = 64;

/// SURF detector settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SurfOptions {
    /// Smallest area-normalised determinant of the Hessian kept (image values in `[0, 1]`).
    pub hessian_threshold: f32,
    /// Octaves scanned, 1 to [`MAX_OCTAVES`]. Three reach filter size 99 (`sigma` ≈ 13 px).
    pub octaves: usize,
    /// U-SURF: skip the orientation assignment (every angle is 0).
    pub upright: bool,
    /// Keep at most this many keypoints, the strongest; `None` keeps all.
    pub max_keypoints: Option<usize>,
}

impl Default for SurfOptions {
    fn default() -> Self {
        SurfOptions {
            hessian_threshold: 2.0e-4,
            octaves: 3,
            upright: false,
            max_keypoints: Some(2000),
        }
    }
}

/// A 64-D SURF descriptor with the sign of the Laplacian at its keypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfDescriptor {
    /// `sum dx, sum dy, sum |dx|, sum |dy|` for each of the 4 x 4 subregions (row by row
    /// along the keypoint's axes), unit length (all zero on a flat patch).
    pub values: [f32; DESCRIPTOR_LEN],
    /// `Dxx + Dyy >= 0` at the keypoint: a dark blob on bright ground.
    pub laplacian_positive: bool,
}

impl SurfDescriptor {
    /// Squared Euclidean distance between the value vectors (signs ignored).
    #[inline]
    pub fn distance_squared(&self, other: &SurfDescriptor) -> f32 {
        // Eight independent partial sums let the compiler use SIMD lanes (a single running
        // float sum must be added in order).
        let mut lanes = [0.0f32; 8];
        for (a, b) in self
            .values
            .chunks_exact(8)
            .zip(other.values.chunks_exact(8))
        {
            for k in 0..8 {
                let d = a[k] - b[k];
                lanes[k] += d * d;
            }
        }
        lanes.iter().sum()
    }
}

/// SURF keypoints of `image`, strongest first. Keypoints whose support (a disc of radius
/// `3 sigma`) is not entirely inside `mask` (pixels >= 128 count as inside) are dropped
/// before the strongest are kept. With `options.upright` every angle is 0.
///
/// Panics if `mask` differs in size from `image`.
///
/// ```
/// use gaugebot_read::features::surf::{SurfOptions, detect_surf};
/// use image::{ImageBuffer, Luma};
///
/// // A dark Gaussian blob of sigma 4 px on a bright ground, centred at (40, 32).
/// let image = ImageBuffer::from_fn(80, 64, |x, y| {
///     let (dx, dy) = (x as f32 + 0.5 - 40.0, y as f32 + 0.5 - 32.0);
///     Luma([0.9 - 0.6 * (-(dx * dx + dy * dy) / 32.0).exp()])
/// });
/// let keypoints = detect_surf(&image, None, &SurfOptions::default());
/// let best = keypoints[0];
/// assert!((best.x - 40.0).abs() < 0.5 && (best.y - 32.0).abs() < 0.5);
/// ```
pub fn detect_surf(
    image: &GrayF32,
    mask: Option<&GrayImage>,
    options: &SurfOptions,
) -> Vec<Keypoint> {
    detect_surf_integral(&IntegralImage::new(image), mask, options)
}

/// Descriptors of `keypoints` in `image` (one per keypoint, same order), along each
/// keypoint's `angle_rad`.
pub fn describe_surf(image: &GrayF32, keypoints: &[Keypoint]) -> Vec<SurfDescriptor> {
    describe_surf_integral(&IntegralImage::new(image), keypoints)
}

/// Keypoints and their descriptors, sharing one integral image.
pub fn surf_features(
    image: &GrayF32,
    mask: Option<&GrayImage>,
    options: &SurfOptions,
) -> (Vec<Keypoint>, Vec<SurfDescriptor>) {
    let integral = IntegralImage::new(image);
    let keypoints = detect_surf_integral(&integral, mask, options);
    let descriptors = describe_surf_integral(&integral, &keypoints);
    (keypoints, descriptors)
}

/// [`detect_surf`] on a prepared integral image.
pub fn detect_surf_integral(
    integral: &IntegralImage,
    mask: Option<&GrayImage>,
    options: &SurfOptions,
) -> Vec<Keypoint> {
    if let Some(mask) = mask {
        assert_eq!(
            (mask.width() as usize, mask.height() as usize),
            (integral.width(), integral.height()),
            "the mask must have the image's size"
        );
    }
    let mut keypoints = Vec::new();
    for octave in 0..options.octaves.clamp(1, MAX_OCTAVES) {
        let layers: Vec<ResponseLayer> = (0..LAYERS_PER_OCTAVE)
            .map(|layer| ResponseLayer::new(integral, octave, layer))
            .collect();
        if layers[0].width < 3 || layers[0].height < 3 {
            break;
        }
        for middle in 1..LAYERS_PER_OCTAVE - 1 {
            keypoints.extend(octave_maxima(
                integral,
                &layers[middle - 1..=middle + 1],
                options.hessian_threshold as f64,
            ));
        }
    }
    if let Some(mask) = mask {
        keypoints.retain(|k| mask_covers(mask, k.x, k.y, SUPPORT_RADIUS_IN_SIGMAS * k.scale));
    }
    sort_strongest_first(&mut keypoints);
    if let Some(max) = options.max_keypoints {
        keypoints.truncate(max);
    }
    if !options.upright {
        keypoints
            .par_iter_mut()
            .for_each(|k| k.angle_rad = orientation(integral, k.x, k.y, k.scale));
    }
    keypoints
}

/// Radius of a keypoint's support that must lie inside the mask, in units of its `sigma`
/// (the 9-px filter of `sigma = 1.2` reaches 4.5 px, about `3.75 sigma`; the descriptor
/// reaches further, but demanding all of it would lose every feature near the housing).
const SUPPORT_RADIUS_IN_SIGMAS: f64 = 3.0;

/// [`describe_surf`] on a prepared integral image.
pub fn describe_surf_integral(
    integral: &IntegralImage,
    keypoints: &[Keypoint],
) -> Vec<SurfDescriptor> {
    keypoints
        .par_iter()
        .map(|k| descriptor(integral, k))
        .collect()
}

/// Strongest first; ties broken by position so the order never depends on the input order.
pub(crate) fn sort_strongest_first(keypoints: &mut [Keypoint]) {
    keypoints.sort_by(|a, b| {
        b.response
            .total_cmp(&a.response)
            .then(a.y.total_cmp(&b.y))
            .then(a.x.total_cmp(&b.x))
            .then(a.scale.total_cmp(&b.scale))
    });
}

/// Side `L` of the box filters of `layer` (0-3) in `octave` (0-based).
fn filter_size(octave: usize, layer: usize) -> usize {
    3 * ((2usize << octave) * (layer + 1) + 1)
}

/// Area-normalised box-filter second derivatives `(Dxx, Dyy, Dxy)` centred on pixel `(x, y)`
/// for lobe size `lobe = L / 3` (odd). The filters follow Bay et al., Fig. 1: `Dxx` is three
/// `lobe x (2 lobe - 1)` lobes weighted +1, -2, +1 along x; `Dxy` four `lobe x lobe`
/// squares, +1 on the upper-left and lower-right, -1 on the others, with a one-pixel gap
/// on the axes.
#[inline]
fn hessian(integral: &IntegralImage, x: i64, y: i64, lobe: i64) -> (f64, f64, f64) {
    let size = 3 * lobe;
    let half = (size - 1) / 2;
    let inverse_area = 1.0 / (size * size) as f64;
    let long = 2 * lobe - 1;
    let dxx = integral.box_sum(x - half, y - lobe + 1, size, long)
        - 3.0 * integral.box_sum(x - lobe / 2, y - lobe + 1, lobe, long);
    let dyy = integral.box_sum(x - lobe + 1, y - half, long, size)
        - 3.0 * integral.box_sum(x - lobe + 1, y - lobe / 2, long, lobe);
    let dxy = integral.box_sum(x - lobe, y - lobe, lobe, lobe)
        + integral.box_sum(x + 1, y + 1, lobe, lobe)
        - integral.box_sum(x + 1, y - lobe, lobe, lobe)
        - integral.box_sum(x - lobe, y + 1, lobe, lobe);
    (dxx * inverse_area, dyy * inverse_area, dxy * inverse_area)
}

/// [`hessian`] for filters that lie inside the image: the corners of its eight boxes as
/// offsets into the integral table from the entry of the centre pixel, so a response is 32
/// look-ups without clamping. [`hessian`] stays the oracle and serves the border.
struct HessianKernel {
    /// `Dxx` = box 0 - 3 box 1, `Dyy` = box 2 - 3 box 3, `Dxy` = boxes 4 + 5 - 6 - 7; each box
    /// as `[lower right, upper right, lower left, upper left]` corner offsets.
    boxes: [[isize; 4]; 8],
    inverse_area: f64,
}

impl HessianKernel {
    fn new(lobe: i64, stride: usize) -> HessianKernel {
        let stride = stride as i64;
        let size = 3 * lobe;
        let half = (size - 1) / 2;
        let long = 2 * lobe - 1;
        let corners = |x: i64, y: i64, w: i64, h: i64| {
            [
                ((y + h) * stride + x + w) as isize,
                (y * stride + x + w) as isize,
                ((y + h) * stride + x) as isize,
                (y * stride + x) as isize,
            ]
        };
        HessianKernel {
            // The same boxes as `hessian`, relative to the centre pixel.
            boxes: [
                corners(-half, -lobe + 1, size, long),
                corners(-lobe / 2, -lobe + 1, lobe, long),
                corners(-lobe + 1, -half, long, size),
                corners(-lobe + 1, -lobe / 2, long, lobe),
                corners(-lobe, -lobe, lobe, lobe),
                corners(1, 1, lobe, lobe),
                corners(1, -lobe, lobe, lobe),
                corners(-lobe, 1, lobe, lobe),
            ],
            inverse_area: 1.0 / (size * size) as f64,
        }
    }

    /// `(Dxx, Dyy, Dxy)` at the pixel whose table entry is `base`.
    #[inline]
    fn apply(&self, table: &[f64], base: usize) -> (f64, f64, f64) {
        let b = |k: usize| {
            let [a, b, c, d] = self.boxes[k];
            let at = |o: isize| table[base.wrapping_add_signed(o)];
            at(a) - at(b) - at(c) + at(d)
        };
        let dxx = b(0) - 3.0 * b(1);
        let dyy = b(2) - 3.0 * b(3);
        let dxy = b(4) + b(5) - b(6) - b(7);
        (
            dxx * self.inverse_area,
            dyy * self.inverse_area,
            dxy * self.inverse_area,
        )
    }
}

/// The determinant-of-Hessian responses of one filter size, sampled every `step` pixels:
/// sample `(i, j)` is centred on pixel `(i step, j step)`.
struct ResponseLayer {
    width: usize,
    height: usize,
    step: usize,
    filter_size: usize,
    responses: Vec<f32>,
}

impl ResponseLayer {
    fn new(integral: &IntegralImage, octave: usize, layer: usize) -> ResponseLayer {
        let step = 1usize << octave;
        let filter_size = filter_size(octave, layer);
        let lobe = (filter_size / 3) as i64;
        let width = integral.width().div_ceil(step);
        let height = integral.height().div_ceil(step);
        let mut responses = vec![0.0f32; width * height];
        if width > 0 {
            let kernel = HessianKernel::new(lobe, integral.stride());
            let half = (filter_size - 1) / 2;
            let (w_px, h_px) = (integral.width(), integral.height());
            let inside = |v: usize, extent: usize| v >= half && v + half < extent;
            responses
                .par_chunks_mut(width)
                .enumerate()
                .for_each(|(j, row)| {
                    let y = j * step;
                    for (i, r) in row.iter_mut().enumerate() {
                        let x = i * step;
                        let (dxx, dyy, dxy) = if inside(x, w_px) && inside(y, h_px) {
                            kernel.apply(integral.table(), y * integral.stride() + x)
                        } else {
                            hessian(integral, x as i64, y as i64, lobe)
                        };
                        *r = (dxx * dyy - (DXY_WEIGHT * dxy).powi(2)) as f32;
                    }
                });
        }
        ResponseLayer {
            width,
            height,
            step,
            filter_size,
            responses,
        }
    }

    #[inline]
    fn at(&self, i: usize, j: usize) -> f64 {
        self.responses[j * self.width + i] as f64
    }
}

/// Local maxima of the middle of three layers of one octave, refined and thresholded.
fn octave_maxima(
    integral: &IntegralImage,
    layers: &[ResponseLayer],
    threshold: f64,
) -> Vec<Keypoint> {
    let [below, middle, above] = layers else {
        unreachable!("three layers")
    };
    let step = middle.step;
    // The largest filter, centred on a neighbour of the candidate, must fit in the image:
    // near the border the box sums see zeros and the responses are biased.
    let reach = (above.filter_size - 1) / 2 + step;
    let (w_px, h_px) = (integral.width(), integral.height());
    let fits = |n: usize, extent: usize| n * step >= reach && n * step + reach < extent;
    (1..middle.height.saturating_sub(1))
        .into_par_iter()
        .filter(|&j| fits(j, h_px))
        .flat_map_iter(|j| {
            (1..middle.width - 1).filter_map(move |i| {
                if !fits(i, w_px) {
                    return None;
                }
                let v = middle.at(i, j);
                if v < threshold || !is_maximum(layers, i, j, v) {
                    return None;
                }
                refine(below, middle, above, i, j)
            })
        })
        .collect()
}

/// Whether `v = middle(i, j)` is the maximum of its 3 x 3 x 3 neighbourhood in space and
/// scale. Of equal values the first in (layer, row, column) order wins, so a maximum
/// shared by two samples (a blob centred on a pixel corner) is found once.
#[inline]
fn is_maximum(layers: &[ResponseLayer], i: usize, j: usize, v: f64) -> bool {
    for (l, layer) in layers.iter().enumerate() {
        for jj in j - 1..=j + 1 {
            for ii in i - 1..=i + 1 {
                let n = layer.at(ii, jj);
                let before = (l, jj, ii) < (1, j, i);
                if n > v || (before && n == v) {
                    return false;
                }
            }
        }
    }
    true
}

/// Sub-sample position and scale of the maximum at `(i, j)` of `middle` by a quadratic fit
/// `offset = -H^-1 g` over the 3 x 3 x 3 neighbourhood; `None` if it moves half a sample or
/// more (the maximum is not where the samples say) or the fit is singular.
fn refine(
    below: &ResponseLayer,
    middle: &ResponseLayer,
    above: &ResponseLayer,
    i: usize,
    j: usize,
) -> Option<Keypoint> {
    let v = |di: isize, dj: isize, ds: isize| {
        let layer = match ds {
            -1 => below,
            0 => middle,
            _ => above,
        };
        layer.at(i.wrapping_add_signed(di), j.wrapping_add_signed(dj))
    };
    let c = v(0, 0, 0);
    let gradient = Vector3::new(
        (v(1, 0, 0) - v(-1, 0, 0)) / 2.0,
        (v(0, 1, 0) - v(0, -1, 0)) / 2.0,
        (v(0, 0, 1) - v(0, 0, -1)) / 2.0,
    );
    let dxx = v(1, 0, 0) + v(-1, 0, 0) - 2.0 * c;
    let dyy = v(0, 1, 0) + v(0, -1, 0) - 2.0 * c;
    let dss = v(0, 0, 1) + v(0, 0, -1) - 2.0 * c;
    let dxy = (v(1, 1, 0) - v(-1, 1, 0) - v(1, -1, 0) + v(-1, -1, 0)) / 4.0;
    let dxs = (v(1, 0, 1) - v(-1, 0, 1) - v(1, 0, -1) + v(-1, 0, -1)) / 4.0;
    let dys = (v(0, 1, 1) - v(0, -1, 1) - v(0, 1, -1) + v(0, -1, -1)) / 4.0;
    let hessian = Matrix3::new(dxx, dxy, dxs, dxy, dyy, dys, dxs, dys, dss);
    let offset = -(hessian.try_inverse()? * gradient);
    // (NaN offsets fail this too.)
    if !offset.iter().all(|o| o.abs() <= MAX_INTERPOLATION_OFFSET) {
        return None;
    }
    let step = middle.step as f64;
    let filter_step = (above.filter_size - middle.filter_size) as f64;
    let filter_size = middle.filter_size as f64 + offset[2] * filter_step;
    Some(Keypoint {
        x: (i as f64 + offset[0]) * step + 0.5,
        y: (j as f64 + offset[1]) * step + 0.5,
        scale: SIGMA_PER_FILTER_SIZE * filter_size,
        angle_rad: 0.0,
        response: (c + 0.5 * gradient.dot(&offset)) as f32,
    })
}

/// Haar wavelet responses `(along x, along y)` of side `2 half` centred on the continuous
/// point `(x, y)`: the right half's integral minus the left half's, and the lower half's
/// minus the upper half's. Nine interpolated look-ups on the 3 x 3 grid of box corners give
/// both, exactly for the pixels as constant squares, so the wavelets move and grow smoothly
/// with the keypoint's position and scale.
#[inline]
fn haar(integral: &IntegralImage, x: f64, y: f64, half: f64) -> (f64, f64) {
    let xs = [x - half, x, x + half];
    let ys = [y - half, y, y + half];
    let s = |a: usize, b: usize| integral.sum_to(xs[a], ys[b]);
    let (s00, s10, s20) = (s(0, 0), s(1, 0), s(2, 0));
    let (s01, s21) = (s(0, 1), s(2, 1));
    let (s02, s12, s22) = (s(0, 2), s(1, 2), s(2, 2));
    let dx = (s22 - s12 - s20 + s10) - (s12 - s02 - s10 + s00);
    let dy = (s22 - s02 - s21 + s01) - (s21 - s01 - s20 + s00);
    (dx, dy)
}

/// Gaussian-weighted Haar responses `(angle, dx, dy)` on the orientation disc.
fn orientation_samples(
    integral: &IntegralImage,
    x: f64,
    y: f64,
    scale: f64,
) -> Vec<(f64, f64, f64)> {
    let mut responses = Vec::with_capacity(113);
    let r = ORIENTATION_RADIUS;
    for j in -r..=r {
        for i in -r..=r {
            let d2 = i * i + j * j;
            if d2 >= r * r {
                continue;
            }
            let weight = (-(d2 as f64) / (2.0 * ORIENTATION_SIGMA * ORIENTATION_SIGMA)).exp();
            let (px, py) = (x + i as f64 * scale, y + j as f64 * scale);
            let (hx, hy) = haar(integral, px, py, ORIENTATION_HAAR_HALF * scale);
            let (rx, ry) = (weight * hx, weight * hy);
            if rx != 0.0 || ry != 0.0 {
                responses.push((ry.atan2(rx), rx, ry));
            }
        }
    }
    responses
}

/// Dominant orientation at `(x, y)` of scale `scale`, radians in `(-pi, pi]` (0 along +x,
/// positive toward +y): the direction of the largest sum of responses in a window of
/// `pi/3`, over windows starting at each response's angle (the best window is one of them).
/// Responses are sorted by angle and the window slides over them once.
fn orientation(integral: &IntegralImage, x: f64, y: f64, scale: f64) -> f64 {
    let mut responses = orientation_samples(integral, x, y, scale);
    if responses.is_empty() {
        return 0.0;
    }
    responses.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = responses.len();
    let at = |k: usize| {
        let (angle, rx, ry) = responses[k % n];
        (
            if k >= n {
                angle + std::f64::consts::TAU
            } else {
                angle
            },
            rx,
            ry,
        )
    };
    let mut best = (0.0, 0.0, 0.0);
    let (mut sx, mut sy) = (0.0, 0.0);
    let mut end = 0;
    for (start, &(_, first_x, first_y)) in responses.iter().enumerate() {
        let (a0, _, _) = at(start);
        while end < start + n && at(end).0 < a0 + ORIENTATION_WINDOW_RAD {
            sx += at(end).1;
            sy += at(end).2;
            end += 1;
        }
        let norm = sx * sx + sy * sy;
        if norm > best.0 {
            best = (norm, sx, sy);
        }
        // Drop the window's first response before the next start.
        sx -= first_x;
        sy -= first_y;
    }
    best.2.atan2(best.1)
}

/// The sign of the Laplacian at a keypoint, from the box filter nearest its scale.
fn laplacian_positive(integral: &IntegralImage, keypoint: &Keypoint) -> bool {
    let lobe_size = keypoint.scale / SIGMA_PER_FILTER_SIZE / 3.0;
    let lobe = (((lobe_size - 1.0) / 2.0).round() as i64 * 2 + 1).max(3);
    let (dxx, dyy, _) = hessian(
        integral,
        keypoint.x.floor() as i64,
        keypoint.y.floor() as i64,
        lobe,
    );
    dxx + dyy >= 0.0
}

/// The SURF descriptor of one keypoint.
fn descriptor(integral: &IntegralImage, keypoint: &Keypoint) -> SurfDescriptor {
    let s = keypoint.scale;
    let (sin, cos) = keypoint.angle_rad.sin_cos();
    let inverse_two_sigma2 = 1.0 / (2.0 * (DESCRIPTOR_SIGMA * s).powi(2));
    let center = (DESCRIPTOR_SAMPLES as f64 - 1.0) / 2.0;
    let mut sums = [0.0f64; DESCRIPTOR_LEN];
    for kb in 0..DESCRIPTOR_SAMPLES {
        let b = (kb as f64 - center) * s;
        for ka in 0..DESCRIPTOR_SAMPLES {
            let a = (ka as f64 - center) * s;
            // Sample (a, b) of the keypoint frame: u = (cos, sin) along a, v = (-sin, cos).
            let px = keypoint.x + a * cos - b * sin;
            let py = keypoint.y + a * sin + b * cos;
            let (hx, hy) = haar(integral, px, py, DESCRIPTOR_HAAR_HALF * s);
            let weight = (-(a * a + b * b) * inverse_two_sigma2).exp();
            let dx = weight * (hx * cos + hy * sin);
            let dy = weight * (-hx * sin + hy * cos);
            let sub = (kb / SUBREGION_SAMPLES) * 4 + ka / SUBREGION_SAMPLES;
            let cell = &mut sums[4 * sub..4 * sub + 4];
            cell[0] += dx;
            cell[1] += dy;
            cell[2] += dx.abs();
            cell[3] += dy.abs();
        }
    }
    let norm = sums.iter().map(|v| v * v).sum::<f64>().sqrt();
    let mut values = [0.0f32; DESCRIPTOR_LEN];
    if norm > 0.0 {
        for (out, v) in values.iter_mut().zip(&sums) {
            *out = (v / norm) as f32;
        }
    }
    SurfDescriptor {
        values,
        laplacian_positive: laplacian_positive(integral, keypoint),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{ImageBuffer, Luma};

    /// Bright ground with dark Gaussian blobs `(x, y, sigma, depth)`.
    fn blobs(width: u32, height: u32, blobs: &[(f64, f64, f64, f64)]) -> GrayF32 {
        ImageBuffer::from_fn(width, height, |x, y| {
            let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
            let mut v = 0.9;
            for &(bx, by, sigma, depth) in blobs {
                let d2 = (px - bx).powi(2) + (py - by).powi(2);
                v -= depth * (-d2 / (2.0 * sigma * sigma)).exp();
            }
            Luma([v as f32])
        })
    }

    #[test]
    fn filter_sizes_follow_bay() {
        let sizes: Vec<Vec<usize>> = (0..4)
            .map(|o| (0..4).map(|l| filter_size(o, l)).collect())
            .collect();
        assert_eq!(sizes[0], [9, 15, 21, 27]);
        assert_eq!(sizes[1], [15, 27, 39, 51]);
        assert_eq!(sizes[2], [27, 51, 75, 99]);
        assert_eq!(sizes[3], [51, 99, 147, 195]);
    }

    #[test]
    fn finds_a_blob_at_its_position_and_scale() {
        // Sizes chosen so the blobs land in different octaves. The box filters peak on a
        // Gaussian blob of sigma b at s = 1.2 L / 9 ≈ 0.75 b (a Gaussian filter would peak
        // at b): the scale is covariant, with this constant factor.
        let mut ratios = Vec::new();
        for (sigma, cx, cy) in [
            (2.5, 60.3, 50.7),
            (5.0, 81.0, 77.5),
            (9.0, 100.5, 90.2),
            (14.0, 110.2, 100.0),
        ] {
            let image = blobs(220, 200, &[(cx, cy, sigma, 0.6)]);
            let keypoints = detect_surf(&image, None, &SurfOptions::default());
            let best = keypoints.first().expect("a keypoint");
            assert!(
                (best.x - cx).abs() < 0.1 * sigma && (best.y - cy).abs() < 0.1 * sigma,
                "sigma {sigma}: {best:?}"
            );
            ratios.push(best.scale / sigma);
            let descriptor = describe_surf(&image, &keypoints[..1]);
            assert!(descriptor[0].laplacian_positive, "a dark blob");
        }
        println!("scale / blob sigma: {ratios:?}");
        for r in &ratios {
            assert!((r / 0.75 - 1.0).abs() < 0.1, "{ratios:?}");
        }
    }

    #[test]
    fn flat_image_has_no_keypoints() {
        let image = ImageBuffer::from_pixel(64, 48, Luma([0.5f32]));
        assert!(detect_surf(&image, None, &SurfOptions::default()).is_empty());
        let tiny = ImageBuffer::from_pixel(2, 2, Luma([0.5f32]));
        assert!(detect_surf(&tiny, None, &SurfOptions::default()).is_empty());
    }

    /// A textured test card: blobs of several sizes and an asymmetric bright bar.
    fn card() -> GrayF32 {
        let mut spots = Vec::new();
        let mut rng = super::super::SplitMix64::new(5);
        for _ in 0..40 {
            spots.push((
                16.0 + rng.next_f64() * 128.0,
                16.0 + rng.next_f64() * 108.0,
                1.5 + rng.next_f64() * 3.5,
                if rng.next_f64() < 0.5 { 0.5 } else { -0.3 },
            ));
        }
        blobs(160, 140, &spots)
    }

    #[test]
    fn descriptor_matches_under_quarter_turn() {
        let image = card();
        let rotated = image::imageops::rotate90(&image);
        let h = image.height() as f64;
        // rotate90 turns clockwise on screen: (x, y) goes to (h - y, x), angles gain pi/2.
        let rotated_from_image = |x: f64, y: f64| (h - y, x);
        let options = SurfOptions::default();
        let (keypoints, descriptors) = surf_features(&image, None, &options);
        let (keypoints_r, descriptors_r) = surf_features(&rotated, None, &options);
        assert!(keypoints.len() >= 10, "{} keypoints", keypoints.len());
        let mut found = 0;
        let mut matched = 0;
        for (k, d) in keypoints.iter().zip(&descriptors).take(20) {
            let (xr, yr) = rotated_from_image(k.x, k.y);
            let Some(same) = keypoints_r.iter().position(|q| {
                (q.x - xr).hypot(q.y - yr) < 1.0 && (q.scale / k.scale - 1.0).abs() < 0.1
            }) else {
                continue;
            };
            found += 1;
            let turn = (keypoints_r[same].angle_rad - k.angle_rad - std::f64::consts::FRAC_PI_2)
                .rem_euclid(std::f64::consts::TAU);
            let turn_error = turn.min(std::f64::consts::TAU - turn);
            let nearest = descriptors_r
                .iter()
                .enumerate()
                .filter(|(_, q)| q.laplacian_positive == d.laplacian_positive)
                .min_by(|a, b| a.1.distance_squared(d).total_cmp(&b.1.distance_squared(d)))
                .map(|(i, _)| i);
            if nearest == Some(same) && turn_error < 0.1 {
                matched += 1;
            }
        }
        assert!(found >= 15, "only {found} of 20 keypoints found again");
        assert!(matched >= found * 9 / 10, "{matched} of {found} matched");
    }

    /// The oracle of [`orientation`]: every window sums all responses afresh.
    fn plain_orientation(integral: &IntegralImage, x: f64, y: f64, scale: f64) -> f64 {
        let responses = orientation_samples(integral, x, y, scale);
        let mut best = (0.0, 0.0, 0.0);
        for &(start, _, _) in &responses {
            let (mut sx, mut sy) = (0.0, 0.0);
            for &(angle, rx, ry) in &responses {
                if (angle - start).rem_euclid(std::f64::consts::TAU) < ORIENTATION_WINDOW_RAD {
                    sx += rx;
                    sy += ry;
                }
            }
            if sx * sx + sy * sy > best.0 {
                best = (sx * sx + sy * sy, sx, sy);
            }
        }
        best.2.atan2(best.1)
    }

    #[test]
    fn response_layers_agree_with_plain_hessian() {
        let image = card();
        let integral = IntegralImage::new(&image);
        for octave in 0..3 {
            for layer in 0..LAYERS_PER_OCTAVE {
                let fast = ResponseLayer::new(&integral, octave, layer);
                let lobe = (fast.filter_size / 3) as i64;
                for j in 0..fast.height {
                    for i in 0..fast.width {
                        let (x, y) = ((i * fast.step) as i64, (j * fast.step) as i64);
                        let (dxx, dyy, dxy) = hessian(&integral, x, y, lobe);
                        let plain = dxx * dyy - (DXY_WEIGHT * dxy).powi(2);
                        assert!(
                            (fast.at(i, j) - plain).abs() <= 1e-6 * plain.abs().max(1e-3),
                            "({x}, {y}) L {}",
                            fast.filter_size
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn sliding_window_orientation_agrees_with_plain_windows() {
        let image = card();
        let integral = IntegralImage::new(&image);
        let mut rng = super::super::SplitMix64::new(8);
        for _ in 0..200 {
            let (x, y, scale) = (
                20.0 + rng.next_f64() * 120.0,
                20.0 + rng.next_f64() * 100.0,
                1.2 + rng.next_f64() * 3.0,
            );
            let fast = orientation(&integral, x, y, scale);
            let plain = plain_orientation(&integral, x, y, scale);
            let d = (fast - plain).rem_euclid(std::f64::consts::TAU);
            assert!(
                d.min(std::f64::consts::TAU - d) < 1e-6,
                "{fast} vs {plain} at ({x}, {y}, {scale})"
            );
        }
    }

    #[test]
    fn distance_is_the_plain_sum_of_squares() {
        let mut rng = super::super::SplitMix64::new(9);
        let mut random = || {
            let mut values = [0.0f32; DESCRIPTOR_LEN];
            values
                .iter_mut()
                .for_each(|v| *v = rng.next_f64() as f32 - 0.5);
            SurfDescriptor {
                values,
                laplacian_positive: true,
            }
        };
        let (a, b) = (random(), random());
        let plain: f32 = a
            .values
            .iter()
            .zip(&b.values)
            .map(|(p, q)| (p - q) * (p - q))
            .sum();
        assert!((a.distance_squared(&b) - plain).abs() < 1e-5 * plain);
    }

    #[test]
    fn mask_drops_keypoints_outside() {
        let image = blobs(120, 100, &[(30.0, 50.0, 3.0, 0.6), (90.0, 50.0, 3.0, 0.6)]);
        let mask = GrayImage::from_fn(120, 100, |x, _| Luma([if x < 60 { 255 } else { 0 }]));
        let all = detect_surf(&image, None, &SurfOptions::default());
        let masked = detect_surf(&image, Some(&mask), &SurfOptions::default());
        assert!(all.iter().any(|k| k.x > 60.0));
        assert!(!masked.is_empty() && masked.iter().all(|k| k.x < 60.0));
    }

    #[test]
    fn upright_angles_are_zero() {
        let options = SurfOptions {
            upright: true,
            ..SurfOptions::default()
        };
        let keypoints = detect_surf(&card(), None, &options);
        assert!(!keypoints.is_empty());
        assert!(keypoints.iter().all(|k| k.angle_rad == 0.0));
    }
}
