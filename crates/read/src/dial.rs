//! Finding the dial: a gradient-voted circle Hough transform with sub-pixel refinement,
//! and a direct least-squares ellipse fit for dials seen at an angle.
//!
//! [`find_circles`] works in five steps:
//!
//! 1. **Edges**: Sobel gradients of the image blurred by `blur_sigma_px`; pixels whose
//!    gradient magnitude is in the top `1 - edge_threshold` of the image (and above
//!    `min_edge_magnitude`) and a local maximum along the gradient are edge points,
//!    located to sub-pixel precision by a parabola through the magnitudes across the edge.
//! 2. **Centres**: each edge point votes, along its gradient direction and against it, for
//!    the centres at every radius in `[min_radius_px, max_radius_px]`, into one 2-D
//!    accumulator of 2 px cells (concentric circles, such as a bezel's two edges and the
//!    printed scale arc, add up at their shared centre). The smoothed accumulator's
//!    strongest local maxima are the candidate centres.
//! 3. **Radii**: around each candidate centre, a radial histogram of the edge points whose
//!    gradient is radial, one per polarity (brighter inside or outside), divided by the
//!    circumference; its peaks are the candidate radii.
//! 4. **Refinement**: a geometric least-squares circle fit (Gauss-Newton, Tukey-weighted)
//!    to the edge points of that polarity within a shrinking band around the candidate,
//!    and the score: the fraction of the circumference with an edge point within
//!    [`SUPPORT_BAND_PX`] of the circle.
//! 5. **Rims seen at an angle**: when a candidate's histogram peak is wide (the distance of
//!    an elliptical rim from its centre varies between the semi-axes), a robust ellipse fit
//!    ([`fit_ellipse_robust`]) to the edge points of the peak; if the ellipse is supported
//!    along 0.1 more of its perimeter than the circle, the candidate becomes the circle
//!    with the ellipse's centre and mean semi-axis. Without this a circle fit locks onto
//!    the flattest arc of the rim, tens of pixels off centre, beyond about 20 degrees off
//!    axis; with it the centre stays within a pixel to about 33 degrees (tested).
//!
//! [`find_dial`] chooses the dial's edge among the circles; [`rim_points`] and
//! [`fit_ellipse`] (or [`fit_ellipse_robust`]) give the rim's ellipse for perspective.
//!
//! Coordinates are continuous pixel coordinates (pixel `(i, j)` covers
//! `[i, i+1) x [j, j+1)`, its centre at `(i + 0.5, j + 0.5)`), x right, y down.
//!
//! ```
//! use gaugebot_read::dial::{find_dial, CircleOptions};
//! use gaugebot_read::gray::GrayF32;
//! // A bright disc of radius 30 px centred at (50, 40) on a dark ground.
//! let image = GrayF32::from_fn(100, 80, |x, y| {
//!     let d = (x as f64 + 0.5 - 50.0).hypot(y as f64 + 0.5 - 40.0);
//!     image::Luma([(0.5 - (d - 30.0)).clamp(0.0, 1.0) as f32 * 0.6 + 0.2])
//! });
//! let options = CircleOptions { min_radius_px: 10.0, max_radius_px: 45.0, ..Default::default() };
//! let dial = find_dial(&image, &options).unwrap();
//! assert!((dial.center_px[0] - 50.0).abs() < 0.2 && (dial.center_px[1] - 40.0).abs() < 0.2);
//! assert!((dial.radius_px - 30.0).abs() < 0.2);
//! ```

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::filter::{gaussian_blur, sobel};
use crate::gray::{GrayF32, sample_bilinear};

/// Half-width of the band around a circle in which an edge point supports it, pixels
/// (edge points are sub-pixel; 1.5 px allows for JPEG and a slightly elliptical rim).
pub const SUPPORT_BAND_PX: f64 = 1.5;

/// Arc length of one sector when measuring support, pixels: an 8-connected edge has a
/// point at least every sqrt(2) px, so a 2 px sector of a complete edge is never empty.
const SUPPORT_SECTOR_PX: f64 = 2.0;

/// Cosine of the largest angle between an edge's gradient and the radial direction for the
/// edge to belong to a circle (25 degrees: centre errors of a few pixels at small radii).
const RADIAL_ALIGNMENT_COS: f64 = 0.906;

/// Bands (pixels) of the successive refinement rounds: wide enough to catch the circle
/// from a centre a few pixels off, then narrow to keep neighbouring edges out.
const REFINE_BANDS_PX: [f64; 4] = [4.0, 2.5, 1.5, 1.5];

/// Tukey biweight scale of the refinement, pixels: residuals beyond it get no weight.
const TUKEY_SCALE_PX: f64 = 1.5;

/// Options of the circle Hough transform.
#[derive(Debug, Clone, PartialEq)]
pub struct CircleOptions {
    /// Smallest radius searched, pixels.
    pub min_radius_px: f64,
    /// Largest radius searched, pixels.
    pub max_radius_px: f64,
    /// Share of the image's pixels, by gradient magnitude, that are too weak to be edges
    /// (a quantile in `[0, 1)`: 0.85 keeps the strongest 15 % before thinning).
    pub edge_threshold: f32,
    /// Absolute floor of the edge magnitude, grey levels (0..1) per pixel, so a flat noisy
    /// image yields no edges.
    pub min_edge_magnitude: f32,
    /// Standard deviation of the Gaussian blur before the gradients, pixels.
    pub blur_sigma_px: f32,
    /// Standard deviation of the blur of the centre accumulator, pixels (gradient
    /// direction errors spread a circle's votes).
    pub accumulator_sigma_px: f32,
    /// Candidate centres examined (strongest accumulator maxima).
    pub max_centers: usize,
    /// Smallest distance between two candidate centres, pixels.
    pub center_separation_px: f64,
    /// Candidate radii examined per centre and polarity.
    pub max_radii_per_center: usize,
    /// Smallest support (share of the circumference with edge points) of a returned circle.
    pub min_support: f64,
    /// Two circles of the same polarity are the same circle when both their centres and
    /// their radii differ by less than this, pixels.
    pub min_separation_px: f64,
}

impl Default for CircleOptions {
    /// Values for 768 x 432 zoomed views where the dial fills much of the frame.
    fn default() -> Self {
        CircleOptions {
            min_radius_px: 40.0,
            max_radius_px: 260.0,
            edge_threshold: 0.85,
            min_edge_magnitude: 0.01,
            blur_sigma_px: 1.0,
            accumulator_sigma_px: 2.0,
            max_centers: 6,
            center_separation_px: 8.0,
            max_radii_per_center: 6,
            min_support: 0.25,
            min_separation_px: 3.0,
        }
    }
}

/// A circle found in an image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    /// Centre, continuous image pixel coordinates.
    pub center_px: [f64; 2],
    /// Radius, pixels.
    pub radius_px: f64,
    /// Share of the circumference (in the whole circle, inside the image or not) with an
    /// edge point of the circle's polarity within [`SUPPORT_BAND_PX`], 0..1. For a rim
    /// seen at an angle (step 5 of [`find_circles`]) the share of its ellipse's perimeter,
    /// the centre being the ellipse's and the radius its mean semi-axis.
    pub support: f64,
    /// Whether the image is brighter inside the circle than outside it (a white dial face
    /// in a dark bezel), else darker inside.
    pub brighter_inside: bool,
}

/// An ellipse: a dial seen at an angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipse {
    /// Centre, continuous image pixel coordinates.
    pub center_px: [f64; 2],
    /// Semi-major axis, pixels.
    pub semi_major_px: f64,
    /// Semi-minor axis, pixels.
    pub semi_minor_px: f64,
    /// Direction of the major axis, radians from the image's +x axis towards +y (clockwise
    /// on screen, since y points down), in `(-pi/2, pi/2]`.
    pub angle_rad: f64,
}

impl Ellipse {
    /// The point of the ellipse at parameter `t` (radians; 0 is the end of the major axis
    /// at `angle_rad`).
    pub fn point_at(&self, t: f64) -> [f64; 2] {
        let (s, c) = self.angle_rad.sin_cos();
        let (u, v) = (self.semi_major_px * t.cos(), self.semi_minor_px * t.sin());
        [
            self.center_px[0] + c * u - s * v,
            self.center_px[1] + s * u + c * v,
        ]
    }

    /// Half-width and half-height of the ellipse's axis-aligned bounding box, pixels.
    pub fn half_extent_px(&self) -> [f64; 2] {
        let (s, c) = self.angle_rad.sin_cos();
        let (a, b) = (self.semi_major_px, self.semi_minor_px);
        [
            (a * a * c * c + b * b * s * s).sqrt(),
            (a * a * s * s + b * b * c * c).sqrt(),
        ]
    }
}

/// An edge point: sub-pixel position, unit gradient (pointing to the brighter side) and
/// gradient magnitude.
#[derive(Debug, Clone, Copy)]
struct Edge {
    x: f64,
    y: f64,
    nx: f64,
    ny: f64,
}

/// Edge points of `image`: thinned (local maxima along the gradient), sub-pixel.
fn edge_points(image: &GrayF32, options: &CircleOptions) -> Vec<Edge> {
    let (w, h) = image.dimensions();
    let (w, h) = (w as usize, h as usize);
    if w < 3 || h < 3 {
        return Vec::new();
    }
    let blurred = gaussian_blur(image, options.blur_sigma_px);
    let g = sobel(&blurred);
    let (dx, dy) = (g.dx.as_raw(), g.dy.as_raw());
    let magnitude: Vec<f32> = dx
        .iter()
        .zip(dy)
        .map(|(a, b)| (a * a + b * b).sqrt())
        .collect();
    let threshold = quantile(&magnitude, options.edge_threshold).max(options.min_edge_magnitude);
    // Bilinear magnitude at pixel-index coordinates (inside the image by construction).
    let mag_at = |fx: f64, fy: f64| -> f64 {
        let x0 = (fx.floor() as usize).min(w - 2);
        let y0 = (fy.floor() as usize).min(h - 2);
        let tx = fx - x0 as f64;
        let ty = fy - y0 as f64;
        let m = |x: usize, y: usize| magnitude[y * w + x] as f64;
        let top = m(x0, y0) * (1.0 - tx) + m(x0 + 1, y0) * tx;
        let bottom = m(x0, y0 + 1) * (1.0 - tx) + m(x0 + 1, y0 + 1) * tx;
        top * (1.0 - ty) + bottom * ty
    };
    (1..h - 1)
        .into_par_iter()
        .flat_map_iter(|y| {
            let mut row = Vec::new();
            for x in 1..w - 1 {
                let i = y * w + x;
                let m0 = magnitude[i];
                if m0 <= threshold {
                    continue;
                }
                let nx = (dx[i] / m0) as f64;
                let ny = (dy[i] / m0) as f64;
                let (m0, fx, fy) = (m0 as f64, x as f64, y as f64);
                let minus = mag_at(fx - nx, fy - ny);
                let plus = mag_at(fx + nx, fy + ny);
                if !(m0 >= minus && m0 > plus) {
                    continue;
                }
                let curvature = minus - 2.0 * m0 + plus;
                let offset = if curvature < 0.0 {
                    (0.5 * (minus - plus) / curvature).clamp(-0.5, 0.5)
                } else {
                    0.0
                };
                row.push(Edge {
                    x: fx + 0.5 + offset * nx,
                    y: fy + 0.5 + offset * ny,
                    nx,
                    ny,
                });
            }
            row
        })
        .collect()
}

/// The `q`-quantile of `values` (`q` in `[0, 1]`).
fn quantile(values: &[f32], q: f32) -> f32 {
    if values.is_empty() {
        return 0.0;
    }
    let mut sorted = values.to_vec();
    let k =
        ((q.clamp(0.0, 1.0) * (sorted.len() - 1) as f32).round() as usize).min(sorted.len() - 1);
    let (_, v, _) = sorted.select_nth_unstable_by(k, f32::total_cmp);
    *v
}

/// Side of a centre accumulator cell, pixels: 2 px cells keep the accumulator in cache and
/// halve the votes; the refinement recovers the centre to sub-pixel precision.
const ACC_CELL_PX: f64 = 2.0;

/// The centre accumulator (cells of [`ACC_CELL_PX`]): every edge point votes at `p +- r n`
/// for radii in range, one vote per cell step, then the accumulator is blurred.
fn center_accumulator(edges: &[Edge], w: usize, h: usize, options: &CircleOptions) -> GrayF32 {
    let (aw, ah) = (
        (w as f64 / ACC_CELL_PX).ceil() as usize,
        (h as f64 / ACC_CELL_PX).ceil() as usize,
    );
    let r_min = options.min_radius_px.max(1.0) / ACC_CELL_PX;
    let r_max = options.max_radius_px / ACC_CELL_PX;
    let steps = (r_max - r_min).max(0.0).floor() as usize + 1;
    let chunk = edges
        .len()
        .div_ceil(rayon::current_num_threads().max(1))
        .max(256);
    let votes = edges
        .par_chunks(chunk)
        .map(|chunk| {
            let mut acc = vec![0.0f32; aw * ah];
            for e in chunk {
                let (ex, ey) = (e.x / ACC_CELL_PX, e.y / ACC_CELL_PX);
                for sign in [-1.0, 1.0] {
                    let (sx, sy) = (sign * e.nx, sign * e.ny);
                    let (mut cx, mut cy) = (ex + sx * r_min, ey + sy * r_min);
                    for _ in 0..steps {
                        if cx < 0.0 || cy < 0.0 || cx >= aw as f64 || cy >= ah as f64 {
                            // Moving away along a straight line: once out, out for good.
                            break;
                        }
                        acc[cy as usize * aw + cx as usize] += 1.0;
                        cx += sx;
                        cy += sy;
                    }
                }
            }
            acc
        })
        .reduce(
            || vec![0.0f32; aw * ah],
            |mut a, b| {
                a.iter_mut().zip(&b).for_each(|(a, b)| *a += b);
                a
            },
        );
    let acc = GrayF32::from_raw(aw as u32, ah as u32, votes).expect("one sample per cell");
    gaussian_blur(&acc, options.accumulator_sigma_px / ACC_CELL_PX as f32)
}

/// The strongest local maxima of the accumulator, at least `separation` apart, as
/// continuous image coordinates (cell centres).
fn accumulator_peaks(acc: &GrayF32, count: usize, separation: f64) -> Vec<[f64; 2]> {
    let (w, h) = acc.dimensions();
    let (w, h) = (w as usize, h as usize);
    let a = acc.as_raw();
    let mut maxima: Vec<(f32, usize, usize)> = Vec::new();
    for y in 1..h.saturating_sub(1) {
        for x in 1..w - 1 {
            let v = a[y * w + x];
            if v <= 0.0 {
                continue;
            }
            let is_max = (-1i64..=1).all(|j| {
                (-1i64..=1).all(|i| {
                    let u = a[(y as i64 + j) as usize * w + (x as i64 + i) as usize];
                    (i == 0 && j == 0) || v > u || (v == u && (j, i) > (0, 0))
                })
            });
            if is_max {
                maxima.push((v, x, y));
            }
        }
    }
    maxima.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut peaks: Vec<[f64; 2]> = Vec::new();
    for (_, x, y) in maxima {
        let p = [
            (x as f64 + 0.5) * ACC_CELL_PX,
            (y as f64 + 0.5) * ACC_CELL_PX,
        ];
        if peaks
            .iter()
            .all(|q| (p[0] - q[0]).hypot(p[1] - q[1]) >= separation)
        {
            peaks.push(p);
            if peaks.len() == count {
                break;
            }
        }
    }
    peaks
}

/// A candidate circle from the Hough transform: a centre, a radius and a polarity, with
/// the lobe of the radial histogram around the radius (wide for a rim seen at an angle).
#[derive(Debug, Clone, Copy)]
struct Candidate {
    center: [f64; 2],
    radius: f64,
    brighter_inside: bool,
    /// Radii where the histogram density stays above [`LOBE_LEVEL`] of the peak's.
    lobe: [f64; 2],
}

/// Smallest radial histogram density of a candidate radius, as a share of `min_support`:
/// a blurred edge spreads over several 1 px bins, so a peak's density is well below the
/// circle's support.
const PEAK_DENSITY_SHARE: f64 = 0.3;

/// Share of a radial histogram peak's density that bounds its lobe.
const LOBE_LEVEL: f64 = 0.3;

/// Candidate radii around `center` per polarity: peaks of the radial histogram of radially
/// aligned edge points divided by the circumference.
fn candidate_radii(edges: &[Edge], center: [f64; 2], options: &CircleOptions) -> Vec<Candidate> {
    let r_lo = options.min_radius_px.max(1.0);
    let r_hi = options.max_radius_px;
    let bins = (r_hi.ceil() as usize) + 3;
    // hist[0]: darker inside (gradient points outward), hist[1]: brighter inside.
    let mut hist = [vec![0.0f64; bins], vec![0.0f64; bins]];
    for e in edges {
        let (ux, uy) = (e.x - center[0], e.y - center[1]);
        // A square root, not `hypot`: per edge and centre, and libm's `hypot` costs
        // several times as much for a guard against overflow these pixel sizes never need.
        let rho = (ux * ux + uy * uy).sqrt();
        if rho < r_lo - 2.0 || rho > r_hi + 2.0 || rho < 1.0 {
            continue;
        }
        let cos = (ux * e.nx + uy * e.ny) / rho;
        if cos.abs() < RADIAL_ALIGNMENT_COS {
            continue;
        }
        let k = rho.floor() as usize;
        let t = rho - k as f64;
        let hist = &mut hist[usize::from(cos < 0.0)];
        if k + 1 < bins {
            hist[k] += 1.0 - t;
            hist[k + 1] += t;
        }
    }
    let mut out = Vec::new();
    for (polarity, hist) in hist.iter().enumerate() {
        let density: Vec<f64> = (0..bins)
            .map(|k| {
                let at = |i: usize| hist[i.min(bins - 1)];
                let smooth = (at(k.saturating_sub(1)) + 2.0 * at(k) + at(k + 1)) / 4.0;
                smooth / (std::f64::consts::TAU * (k as f64).max(1.0))
            })
            .collect();
        let mut peaks: Vec<(f64, usize)> = (r_lo.floor() as usize
            ..=(r_hi.ceil() as usize).min(bins - 1))
            .filter(|&k| {
                let lo = k.saturating_sub(2);
                let hi = (k + 2).min(bins - 1);
                density[k] >= PEAK_DENSITY_SHARE * options.min_support
                    && (lo..=hi).all(|i| {
                        density[k] > density[i] || (i == k) || (density[k] == density[i] && i > k)
                    })
            })
            .map(|k| (density[k], k))
            .collect();
        peaks.sort_by(|a, b| b.0.total_cmp(&a.0));
        for &(d, k) in peaks.iter().take(options.max_radii_per_center) {
            let floor = LOBE_LEVEL * d;
            let mut lo = k;
            while lo > 1 && density[lo - 1] >= floor && density[lo - 1] <= density[lo] {
                lo -= 1;
            }
            let mut hi = k;
            while hi + 1 < bins && density[hi + 1] >= floor && density[hi + 1] <= density[hi] {
                hi += 1;
            }
            out.push(Candidate {
                center,
                radius: k as f64,
                brighter_inside: polarity == 1,
                lobe: [lo as f64, hi as f64],
            });
        }
    }
    out
}

/// Whether an edge point is radial to `center` with the polarity asked for; returns its
/// distance from the centre.
fn radial_distance(e: &Edge, center: [f64; 2], brighter_inside: bool) -> Option<f64> {
    let (ux, uy) = (e.x - center[0], e.y - center[1]);
    // Per edge, candidate and iteration: a plain square root (see `candidate_radii`).
    let rho = (ux * ux + uy * uy).sqrt();
    if rho < 1.0 {
        return None;
    }
    let cos = (ux * e.nx + uy * e.ny) / rho;
    let signed = if brighter_inside { -cos } else { cos };
    (signed >= RADIAL_ALIGNMENT_COS).then_some(rho)
}

/// Geometric least-squares circle through weighted points: Gauss-Newton from `start`.
/// Returns `None` when the normal equations are singular.
fn fit_circle_weighted(
    points: &[([f64; 2], f64)],
    start: ([f64; 2], f64),
) -> Option<([f64; 2], f64)> {
    let (mut c, mut r) = start;
    for _ in 0..10 {
        let mut jtj = Matrix3::<f64>::zeros();
        let mut jte = Vector3::<f64>::zeros();
        for &(p, wgt) in points {
            let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
            let d = (dx * dx + dy * dy).sqrt();
            if d < 1e-9 {
                continue;
            }
            let e = d - r;
            let j = Vector3::new(-dx / d, -dy / d, -1.0);
            jtj += wgt * j * j.transpose();
            jte += wgt * e * j;
        }
        let step = jtj.lu().solve(&(-jte))?;
        c = [c[0] + step[0], c[1] + step[1]];
        r += step[2];
        if step.norm() < 1e-6 {
            break;
        }
    }
    (r.is_finite() && r > 0.0).then_some((c, r))
}

/// Refines a candidate circle on the edge points of its polarity; `None` if it loses its
/// support or leaves the radius range.
fn refine_circle(
    edges: &[Edge],
    center: [f64; 2],
    radius: f64,
    brighter_inside: bool,
    options: &CircleOptions,
) -> Option<Circle> {
    let (mut c, mut r) = (center, radius);
    for band in REFINE_BANDS_PX {
        let points: Vec<([f64; 2], f64)> = edges
            .iter()
            .filter_map(|e| {
                let rho = radial_distance(e, c, brighter_inside)?;
                let residual = rho - r;
                if residual.abs() > band {
                    return None;
                }
                let u = residual / TUKEY_SCALE_PX.max(band / 2.0);
                let weight = if u.abs() < 1.0 {
                    (1.0 - u * u).powi(2)
                } else {
                    0.0
                };
                (weight > 0.0).then_some(([e.x, e.y], weight))
            })
            .collect();
        if points.len() < 8 {
            return None;
        }
        (c, r) = fit_circle_weighted(&points, (c, r))?;
    }
    let margin = SUPPORT_BAND_PX + 1.0;
    if r < options.min_radius_px - margin
        || r > options.max_radius_px + margin
        || (c[0] - center[0]).hypot(c[1] - center[1]) > 0.25 * radius + 6.0
    {
        return None;
    }
    let support = circle_support(edges, c, r, brighter_inside);
    Some(Circle {
        center_px: c,
        radius_px: r,
        support,
        brighter_inside,
    })
}

/// A radial histogram lobe wider than this (pixels) may be a rim seen at an angle, whose
/// distance from the centre varies between the ellipse's semi-axes.
const ELLIPSE_LOBE_MIN_PX: f64 = 4.0;

/// Support an ellipse must add over the best circle to replace it.
const ELLIPSE_GAIN: f64 = 0.1;

/// Smallest axis ratio (minor over major) of a rim taken as an ellipse (a dial seen up to
/// about 50 degrees off its axis).
const MIN_ELLIPSE_AXIS_RATIO: f64 = 0.65;

/// A rim seen at an angle: when the candidate's histogram lobe is wide, a robust ellipse
/// fit to the edge points of its polarity in the lobe; as a [`Circle`] with the ellipse's
/// centre, its mean semi-axis as the radius and the share of the ellipse's perimeter with
/// support. `None` when the lobe is narrow or no plausible ellipse fits.
fn elliptical_rim(edges: &[Edge], k: &Candidate, options: &CircleOptions) -> Option<Circle> {
    if k.lobe[1] - k.lobe[0] < ELLIPSE_LOBE_MIN_PX {
        return None;
    }
    let (lo, hi) = (k.lobe[0] - 2.0, k.lobe[1] + 2.0);
    let points: Vec<[f64; 2]> = edges
        .iter()
        .filter(|e| {
            radial_distance(e, k.center, k.brighter_inside)
                .is_some_and(|rho| rho >= lo && rho <= hi)
        })
        .map(|e| [e.x, e.y])
        .collect();
    let e = fit_ellipse_robust(&points)?;
    let radius = (e.semi_major_px + e.semi_minor_px) / 2.0;
    let plausible = e.semi_minor_px / e.semi_major_px >= MIN_ELLIPSE_AXIS_RATIO
        && (e.center_px[0] - k.center[0]).hypot(e.center_px[1] - k.center[1]) < 0.25 * radius + 6.0
        && radius >= options.min_radius_px - SUPPORT_BAND_PX
        && radius <= options.max_radius_px + SUPPORT_BAND_PX;
    if !plausible {
        return None;
    }
    Some(Circle {
        center_px: e.center_px,
        radius_px: radius,
        support: ellipse_support(edges, &e, k.brighter_inside),
        brighter_inside: k.brighter_inside,
    })
}

/// Approximate signed distance from `p` to the ellipse (negative inside) and the unit
/// outward normal of the ellipse's level set at `p`.
fn ellipse_distance(e: &Ellipse, p: [f64; 2]) -> (f64, [f64; 2]) {
    let (s, c) = e.angle_rad.sin_cos();
    let (dx, dy) = (p[0] - e.center_px[0], p[1] - e.center_px[1]);
    let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
    let (a, b) = (e.semi_major_px, e.semi_minor_px);
    let q = (u / a).hypot(v / b);
    if q < 1e-9 {
        return (-b, [1.0, 0.0]);
    }
    // Gradient of q = sqrt((u/a)^2 + (v/b)^2) in ellipse axes, then in the image.
    let (gu, gv) = (u / (a * a * q), v / (b * b * q));
    let g = gu.hypot(gv);
    let normal = [(c * gu - s * gv) / g, (s * gu + c * gv) / g];
    ((q - 1.0) / g, normal)
}

/// Share of the ellipse's perimeter (sectors of about [`SUPPORT_SECTOR_PX`] in its
/// parameter) with an edge point of the polarity within [`SUPPORT_BAND_PX`].
fn ellipse_support(edges: &[Edge], e: &Ellipse, brighter_inside: bool) -> f64 {
    let (a, b) = (e.semi_major_px, e.semi_minor_px);
    // Ramanujan's perimeter.
    let perimeter = std::f64::consts::PI * (3.0 * (a + b) - ((3.0 * a + b) * (a + 3.0 * b)).sqrt());
    let sectors = ((perimeter / SUPPORT_SECTOR_PX).round() as usize).clamp(16, 4096);
    let mut covered = vec![false; sectors];
    let (s, c) = e.angle_rad.sin_cos();
    for edge in edges {
        let (d, normal) = ellipse_distance(e, [edge.x, edge.y]);
        if d.abs() > SUPPORT_BAND_PX {
            continue;
        }
        let cos = normal[0] * edge.nx + normal[1] * edge.ny;
        let signed = if brighter_inside { -cos } else { cos };
        if signed < RADIAL_ALIGNMENT_COS {
            continue;
        }
        let (dx, dy) = (edge.x - e.center_px[0], edge.y - e.center_px[1]);
        let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
        let t = (v / b).atan2(u / a).rem_euclid(std::f64::consts::TAU);
        let k = ((t / std::f64::consts::TAU * sectors as f64) as usize).min(sectors - 1);
        covered[k] = true;
    }
    covered.iter().filter(|&&c| c).count() as f64 / sectors as f64
}

/// Share of the circle's circumference with an edge point of its polarity within
/// [`SUPPORT_BAND_PX`].
fn circle_support(edges: &[Edge], c: [f64; 2], r: f64, brighter_inside: bool) -> f64 {
    let sectors =
        ((std::f64::consts::TAU * r / SUPPORT_SECTOR_PX).round() as usize).clamp(16, 4096);
    let mut covered = vec![false; sectors];
    for e in edges {
        let Some(rho) = radial_distance(e, c, brighter_inside) else {
            continue;
        };
        if (rho - r).abs() > SUPPORT_BAND_PX {
            continue;
        }
        let angle = (e.y - c[1])
            .atan2(e.x - c[0])
            .rem_euclid(std::f64::consts::TAU);
        let k = ((angle / std::f64::consts::TAU * sectors as f64) as usize).min(sectors - 1);
        covered[k] = true;
    }
    covered.iter().filter(|&&c| c).count() as f64 / sectors as f64
}

/// Circles in `image`, best supported first, at most `max_count`, with support at least
/// `options.min_support`. Duplicates are removed: of two circles of the same polarity whose
/// centres and radii both differ by less than `min_separation_px`, the better supported one
/// stays. Concentric circles (a bezel's outer and inner edge, the printed scale arc) are
/// all returned, so a caller can choose; see [`find_dial`] for the usual choice.
pub fn find_circles(image: &GrayF32, options: &CircleOptions, max_count: usize) -> Vec<Circle> {
    let (w, h) = image.dimensions();
    if w < 3 || h < 3 || max_count == 0 || options.max_radius_px < options.min_radius_px {
        return Vec::new();
    }
    let edges = edge_points(image, options);
    if edges.is_empty() {
        return Vec::new();
    }
    let acc = center_accumulator(&edges, w as usize, h as usize, options);
    let centers = accumulator_peaks(&acc, options.max_centers, options.center_separation_px);
    let candidates: Vec<Candidate> = centers
        .iter()
        .flat_map(|&c| candidate_radii(&edges, c, options))
        .collect();
    let mut circles: Vec<Circle> = candidates
        .par_iter()
        .filter_map(|k| {
            let circle = refine_circle(&edges, k.center, k.radius, k.brighter_inside, options);
            match (circle, elliptical_rim(&edges, k, options)) {
                (Some(c), Some(e)) if e.support > c.support + ELLIPSE_GAIN => Some(e),
                (None, Some(e)) => Some(e),
                (c, _) => c,
            }
        })
        .filter(|c| c.support >= options.min_support)
        .collect();
    circles.sort_by(|a, b| b.support.total_cmp(&a.support));
    let mut kept: Vec<Circle> = Vec::new();
    for c in circles {
        let duplicate = kept.iter().any(|k| {
            k.brighter_inside == c.brighter_inside
                && (k.center_px[0] - c.center_px[0]).hypot(k.center_px[1] - c.center_px[1])
                    < options.min_separation_px
                && (k.radius_px - c.radius_px).abs() < options.min_separation_px
        });
        if !duplicate {
            kept.push(c);
            if kept.len() == max_count {
                break;
            }
        }
    }
    kept
}

/// Most circles [`find_dial`] chooses among.
pub const DIAL_CANDIDATES: usize = 16;

/// Share of the best face-like support a larger face-like circle needs to be the dial.
const DIAL_SUPPORT_SHARE: f64 = 0.8;

/// The dial's edge among the circles of [`find_circles`], or `None` if no circle reaches
/// `options.min_support`.
///
/// Preferred: the **largest** circle that is brighter inside (a light face in a darker
/// bezel) with at least 0.8 of the support of the best such circle; without any circle
/// brighter inside, the best supported one. Edges inside the face (the printed arc, the
/// bezel's shadow on the face) are also brighter inside but smaller, hence "largest"; the
/// housing's outer edge against a lighter wall is darker inside, and as complete as the
/// face's, hence "brighter inside". Measured on 24 simulated zoomed views (`paper-type2`,
/// seeds 0-23): this rule picks the printed face's edge in all of them (centre within
/// 2.2 px of the pivot and radius within 1.3 % in the 22 views less than 14 degrees off
/// axis; 3.7 px and 10 px at 15 and 23 degrees); the best supported circle would be the
/// housing's outer edge (17 % too large) in 3 of them, the largest well-supported circle of
/// either polarity in 6. On the real photos it is the white face's edge inside the black
/// bezel (Intel gauge) or the inner edge of the printed ring (water-meter dials).
pub fn find_dial(image: &GrayF32, options: &CircleOptions) -> Option<Circle> {
    pick_dial(find_circles(image, options, DIAL_CANDIDATES))
}

/// The dial among circles found by [`find_circles`], by the rule of [`find_dial`].
pub fn pick_dial(circles: Vec<Circle>) -> Option<Circle> {
    let best_face = circles
        .iter()
        .filter(|c| c.brighter_inside)
        .map(|c| c.support)
        .fold(None, |a: Option<f64>, s| Some(a.map_or(s, |a| a.max(s))));
    match best_face {
        Some(best) => circles
            .into_iter()
            .filter(|c| c.brighter_inside && c.support >= DIAL_SUPPORT_SHARE * best)
            .max_by(|a, b| a.radius_px.total_cmp(&b.radius_px)),
        None => circles.into_iter().next(),
    }
}

/// Options of [`rim_points`].
#[derive(Debug, Clone, PartialEq)]
pub struct RimOptions {
    /// Rays cast from the circle's centre, evenly spaced.
    pub ray_count: usize,
    /// Half-width of the search band around the circle along each ray, as a share of the
    /// radius (0.12 covers a dial seen up to about 30 degrees off its axis).
    pub band_fraction: f64,
    /// Standard deviation of the blur before sampling, pixels.
    pub blur_sigma_px: f32,
    /// A ray's edge is kept only if its contrast is at least this share of the median
    /// contrast over all rays (rays through an occluder or a glare spot find none).
    pub min_relative_contrast: f64,
}

impl Default for RimOptions {
    fn default() -> Self {
        RimOptions {
            ray_count: 180,
            band_fraction: 0.12,
            blur_sigma_px: 1.0,
            min_relative_contrast: 0.4,
        }
    }
}

/// Radial sampling step along a ray, pixels.
const RIM_STEP_PX: f64 = 0.5;

/// The rim of the dial: along each of `options.ray_count` rays from the circle's centre,
/// the strongest edge of the circle's polarity within the band around the circle, to
/// sub-pixel precision; rays that find no edge of at least `min_relative_contrast` of the
/// median contrast are left out. Input for [`fit_ellipse`] or [`fit_ellipse_robust`] when
/// the dial is seen at an angle.
pub fn rim_points(image: &GrayF32, circle: &Circle, options: &RimOptions) -> Vec<[f64; 2]> {
    let blurred = gaussian_blur(image, options.blur_sigma_px);
    let band = (options.band_fraction * circle.radius_px).max(2.0 * RIM_STEP_PX + 1.0);
    let steps = (2.0 * band / RIM_STEP_PX).ceil() as usize;
    let rho0 = circle.radius_px - band;
    // Intensity should fall outward for a dial brighter inside.
    let sign = if circle.brighter_inside { -1.0 } else { 1.0 };
    let found: Vec<Option<([f64; 2], f64)>> = (0..options.ray_count)
        .into_par_iter()
        .map(|k| {
            let angle = std::f64::consts::TAU * k as f64 / options.ray_count as f64;
            let (s, c) = angle.sin_cos();
            let at = |rho: f64| {
                sample_bilinear(
                    &blurred,
                    circle.center_px[0] + c * rho,
                    circle.center_px[1] + s * rho,
                )
                .map(f64::from)
            };
            let samples: Vec<Option<f64>> = (0..=steps + 2)
                .map(|i| at(rho0 + (i as f64 - 1.0) * RIM_STEP_PX))
                .collect();
            // Central difference at sample i (1..=steps+1), signed so the wanted edge is
            // positive.
            let derivative = |i: usize| -> Option<f64> {
                Some(sign * (samples[i + 1]? - samples[i - 1]?) / (2.0 * RIM_STEP_PX))
            };
            let ders: Vec<Option<f64>> = (1..=steps + 1).map(derivative).collect();
            let (best, value) = ders
                .iter()
                .enumerate()
                .filter_map(|(i, d)| d.map(|d| (i, d)))
                .max_by(|a, b| a.1.total_cmp(&b.1))?;
            if value <= 0.0 {
                return None;
            }
            let mut offset = 0.0;
            if best > 0
                && best + 1 < ders.len()
                && let (Some(m), Some(p)) = (ders[best - 1], ders[best + 1])
            {
                let curvature = m - 2.0 * value + p;
                if curvature < 0.0 {
                    offset = (0.5 * (m - p) / curvature).clamp(-0.5, 0.5);
                }
            }
            let rho = rho0 + (best as f64 + offset) * RIM_STEP_PX;
            Some((
                [circle.center_px[0] + c * rho, circle.center_px[1] + s * rho],
                value,
            ))
        })
        .collect();
    let mut contrasts: Vec<f64> = found.iter().flatten().map(|(_, v)| *v).collect();
    if contrasts.is_empty() {
        return Vec::new();
    }
    let mid = contrasts.len() / 2;
    let (_, median, _) = contrasts.select_nth_unstable_by(mid, f64::total_cmp);
    let floor = options.min_relative_contrast * *median;
    found
        .into_iter()
        .flatten()
        .filter(|(_, v)| *v >= floor)
        .map(|(p, _)| p)
        .collect()
}

/// Direct least-squares ellipse fit (Fitzgibbon, Pilu and Fisher 1999, in the numerically
/// stable form of Halir and Flusser 1998) to at least 5 points. `None` when the points do
/// not determine an ellipse (too few, collinear, or best fitted by another conic).
pub fn fit_ellipse(points: &[[f64; 2]]) -> Option<Ellipse> {
    fit_ellipse_weighted(points, &vec![1.0; points.len()])
}

/// Tukey biweight constant for a 95 % efficient M-estimate, in units of the residuals'
/// robust standard deviation.
const TUKEY_EFFICIENT: f64 = 4.685;

/// Smallest robust standard deviation of the ellipse residuals, pixels (edge points are
/// not more precise than this).
const MIN_ELLIPSE_SIGMA_PX: f64 = 0.3;

/// Ellipse fit robust to outliers (edges of the pointer, ticks, glare in `rim_points`):
/// [`fit_ellipse`], then iteratively reweighted fits with Tukey weights of each point's
/// distance to the ellipse, scaled by the residuals' median absolute deviation. `None` as
/// for [`fit_ellipse`].
pub fn fit_ellipse_robust(points: &[[f64; 2]]) -> Option<Ellipse> {
    let mut e = fit_ellipse(points)?;
    let mut weights = vec![1.0; points.len()];
    for _ in 0..12 {
        let residuals: Vec<f64> = points.iter().map(|&p| ellipse_distance(&e, p).0).collect();
        let mut abs: Vec<f64> = residuals.iter().map(|r| r.abs()).collect();
        let mid = abs.len() / 2;
        let (_, median, _) = abs.select_nth_unstable_by(mid, f64::total_cmp);
        let sigma = (1.4826 * *median).max(MIN_ELLIPSE_SIGMA_PX);
        let c = TUKEY_EFFICIENT * sigma;
        for (w, r) in weights.iter_mut().zip(&residuals) {
            let u = r / c;
            *w = if u.abs() < 1.0 {
                (1.0 - u * u).powi(2)
            } else {
                0.0
            };
        }
        let next = fit_ellipse_weighted(points, &weights)?;
        let moved = (next.center_px[0] - e.center_px[0]).hypot(next.center_px[1] - e.center_px[1])
            + (next.semi_major_px - e.semi_major_px).abs()
            + (next.semi_minor_px - e.semi_minor_px).abs();
        e = next;
        if moved < 1e-3 {
            break;
        }
    }
    Some(e)
}

/// [`fit_ellipse`] with a non-negative weight per point.
fn fit_ellipse_weighted(points: &[[f64; 2]], weights: &[f64]) -> Option<Ellipse> {
    if weights.iter().filter(|&&w| w > 0.0).count() < 5 {
        return None;
    }
    // Normalise: weighted centroid at the origin, mean distance sqrt(2), for conditioning.
    let n: f64 = weights.iter().sum();
    let mx = points
        .iter()
        .zip(weights)
        .map(|(p, w)| w * p[0])
        .sum::<f64>()
        / n;
    let my = points
        .iter()
        .zip(weights)
        .map(|(p, w)| w * p[1])
        .sum::<f64>()
        / n;
    let spread = points
        .iter()
        .zip(weights)
        .map(|(p, w)| w * (p[0] - mx).hypot(p[1] - my))
        .sum::<f64>()
        / n;
    if !(spread > 0.0 && spread.is_finite()) {
        return None;
    }
    let scale = std::f64::consts::SQRT_2 / spread;
    let mut s1 = Matrix3::<f64>::zeros();
    let mut s2 = Matrix3::<f64>::zeros();
    let mut s3 = Matrix3::<f64>::zeros();
    for (p, &w) in points.iter().zip(weights) {
        if w <= 0.0 {
            continue;
        }
        let (x, y) = ((p[0] - mx) * scale, (p[1] - my) * scale);
        let d1 = Vector3::new(x * x, x * y, y * y);
        let d2 = Vector3::new(x, y, 1.0);
        s1 += w * d1 * d1.transpose();
        s2 += w * d1 * d2.transpose();
        s3 += w * d2 * d2.transpose();
    }
    let t = -s3.try_inverse()? * s2.transpose();
    let m = s1 + s2 * t;
    // Premultiply by the inverse of the constraint matrix C1 = [[0,0,2],[0,-1,0],[2,0,0]].
    let reduced = Matrix3::from_rows(&[
        (m.row(2) / 2.0).into_owned(),
        (-m.row(1)).into_owned(),
        (m.row(0) / 2.0).into_owned(),
    ]);
    let eigenvalues = reduced.complex_eigenvalues();
    let mut best: Option<Vector3<f64>> = None;
    for lambda in eigenvalues.iter() {
        if lambda.im.abs() > 1e-9 * (1.0 + lambda.re.abs()) {
            continue;
        }
        let a1 = null_vector(&(reduced - Matrix3::identity() * lambda.re))?;
        // The ellipse is the eigenvector with 4ac - b^2 > 0.
        if 4.0 * a1[0] * a1[2] - a1[1] * a1[1] > 0.0 {
            best = Some(a1);
        }
    }
    let a1 = best?;
    let a2 = t * a1;
    let conic = [a1[0], a1[1], a1[2], a2[0], a2[1], a2[2]];
    let e = ellipse_from_conic(conic)?;
    Some(Ellipse {
        center_px: [e.center_px[0] / scale + mx, e.center_px[1] / scale + my],
        semi_major_px: e.semi_major_px / scale,
        semi_minor_px: e.semi_minor_px / scale,
        angle_rad: e.angle_rad,
    })
}

/// A unit vector spanning the null space of a (numerically) rank-2 matrix: the largest
/// cross product of two of its rows.
fn null_vector(m: &Matrix3<f64>) -> Option<Vector3<f64>> {
    let rows = [
        m.row(0).transpose(),
        m.row(1).transpose(),
        m.row(2).transpose(),
    ];
    let best = [
        rows[0].cross(&rows[1]),
        rows[0].cross(&rows[2]),
        rows[1].cross(&rows[2]),
    ]
    .into_iter()
    .max_by(|a, b| a.norm_squared().total_cmp(&b.norm_squared()))?;
    let norm = best.norm();
    (norm > 0.0 && norm.is_finite()).then(|| best / norm)
}

/// Centre, axes and angle of the conic `a x^2 + b xy + c y^2 + d x + e y + f = 0`, if it
/// is a real ellipse.
fn ellipse_from_conic([a, b, c, d, e, f]: [f64; 6]) -> Option<Ellipse> {
    let det = 4.0 * a * c - b * b;
    if det <= 0.0 {
        return None;
    }
    let x0 = (b * e - 2.0 * c * d) / det;
    let y0 = (b * d - 2.0 * a * e) / det;
    let f0 = f + (d * x0 + e * y0) / 2.0;
    // Eigenvalues of [[a, b/2], [b/2, c]].
    let mean = (a + c) / 2.0;
    let diff = ((a - c) / 2.0).hypot(b / 2.0);
    let (l1, l2) = (mean - diff, mean + diff); // l1 <= l2: l1 is the major axis
    let major2 = -f0 / l1;
    let minor2 = -f0 / l2;
    if !(major2 > 0.0 && minor2 > 0.0) {
        return None;
    }
    // Eigenvector of l1: (b/2, l1 - a) or (l1 - c, b/2), whichever is longer (both
    // vanish for a circle, whose angle is then 0).
    let v1 = (b / 2.0, l1 - a);
    let v2 = (l1 - c, b / 2.0);
    let (vx, vy) = if v1.0.hypot(v1.1) >= v2.0.hypot(v2.1) {
        v1
    } else {
        v2
    };
    let mut angle = if vx == 0.0 && vy == 0.0 {
        0.0
    } else {
        vy.atan2(vx)
    };
    let half_pi = std::f64::consts::FRAC_PI_2;
    while angle > half_pi {
        angle -= std::f64::consts::PI;
    }
    while angle <= -half_pi {
        angle += std::f64::consts::PI;
    }
    Some(Ellipse {
        center_px: [x0, y0],
        semi_major_px: major2.sqrt(),
        semi_minor_px: minor2.sqrt(),
        angle_rad: angle,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::test_support::timed;
    use image::Luma;

    /// A seeded generator of uniform and Gaussian numbers (splitmix64).
    struct Rng(u64);

    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }
        fn uniform(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        }
        fn gauss(&mut self) -> f64 {
            let u = self.uniform().max(1e-300);
            let v = self.uniform();
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        }
    }

    /// Coverage of a pixel by the disc of radius `r` (anti-aliased by the signed distance of
    /// the pixel centre).
    fn coverage(x: u32, y: u32, c: [f64; 2], r: f64) -> f64 {
        let d = (x as f64 + 0.5 - c[0]).hypot(y as f64 + 0.5 - c[1]);
        (0.5 - (d - r)).clamp(0.0, 1.0)
    }

    /// A dark ring (inner radius `r_in`, outer `r_out`) on a light ground with noise.
    fn ring_image(
        w: u32,
        h: u32,
        c: [f64; 2],
        r_in: f64,
        r_out: f64,
        noise: f64,
        seed: u64,
    ) -> GrayF32 {
        let mut rng = Rng(seed);
        GrayF32::from_fn(w, h, |x, y| {
            let ring = coverage(x, y, c, r_out) - coverage(x, y, c, r_in);
            Luma([(0.8 - 0.6 * ring + noise * rng.gauss()) as f32])
        })
    }

    fn close_to(c: &Circle, center: [f64; 2], r: f64, tol_px: f64) -> bool {
        (c.center_px[0] - center[0]).abs() < tol_px
            && (c.center_px[1] - center[1]).abs() < tol_px
            && (c.radius_px - r).abs() < tol_px
    }

    #[test]
    fn finds_both_edges_of_noisy_rings_to_a_third_of_a_pixel() {
        let mut rng = Rng(11);
        for seed in 0..4 {
            let c = [150.0 + 40.0 * rng.uniform(), 100.0 + 30.0 * rng.uniform()];
            let r_in = 45.0 + 40.0 * rng.uniform();
            let r_out = r_in + 6.0;
            let image = ring_image(320, 240, c, r_in, r_out, 0.05, seed);
            let options = CircleOptions {
                max_radius_px: 110.0,
                ..Default::default()
            };
            let circles = find_circles(&image, &options, 8);
            // The ring's inner edge is brighter inside, its outer edge darker inside.
            let inner = circles
                .iter()
                .find(|k| k.brighter_inside && close_to(k, c, r_in, 0.3));
            let outer = circles
                .iter()
                .find(|k| !k.brighter_inside && close_to(k, c, r_out, 0.3));
            assert!(
                inner.is_some() && outer.is_some(),
                "seed {seed}: {c:?} {r_in} {circles:#?}"
            );
            assert!(inner.unwrap().support > 0.95 && outer.unwrap().support > 0.95);
        }
    }

    #[test]
    fn finds_a_noisy_disc_to_a_third_of_a_pixel() {
        let mut rng = Rng(5);
        for seed in 0..4 {
            let c = [120.0 + 50.0 * rng.uniform(), 90.0 + 30.0 * rng.uniform()];
            let r = 40.0 + 45.0 * rng.uniform();
            let mut noise = Rng(100 + seed);
            let image = GrayF32::from_fn(300, 200, |x, y| {
                Luma([(0.3 + 0.4 * coverage(x, y, c, r) + 0.05 * noise.gauss()) as f32])
            });
            let dial = find_dial(&image, &CircleOptions::default()).unwrap();
            assert!(
                close_to(&dial, c, r, 0.3),
                "seed {seed}: {c:?} {r} {dial:?}"
            );
            assert!(dial.brighter_inside);
        }
    }

    #[test]
    fn flat_and_tiny_images_have_no_circles() {
        let mut rng = Rng(3);
        let noise = GrayF32::from_fn(200, 150, |_, _| Luma([(0.5 + 0.002 * rng.gauss()) as f32]));
        assert!(find_dial(&noise, &CircleOptions::default()).is_none());
        assert!(find_circles(&GrayF32::new(2, 2), &CircleOptions::default(), 3).is_empty());
    }

    #[test]
    fn ellipse_fit_recovers_a_noisy_ellipse() {
        let truth = Ellipse {
            center_px: [312.5, 201.25],
            semi_major_px: 140.0,
            semi_minor_px: 95.0,
            angle_rad: 0.6,
        };
        let mut rng = Rng(9);
        let points: Vec<[f64; 2]> = (0..200)
            .map(|k| {
                let p = truth.point_at(k as f64 * 0.031 + 0.2);
                [p[0] + 0.2 * rng.gauss(), p[1] + 0.2 * rng.gauss()]
            })
            .collect();
        let e = fit_ellipse(&points).unwrap();
        assert!((e.center_px[0] - truth.center_px[0]).abs() < 0.2, "{e:?}");
        assert!((e.center_px[1] - truth.center_px[1]).abs() < 0.2, "{e:?}");
        assert!((e.semi_major_px - truth.semi_major_px).abs() < 0.3, "{e:?}");
        assert!((e.semi_minor_px - truth.semi_minor_px).abs() < 0.3, "{e:?}");
        assert!((e.angle_rad - truth.angle_rad).abs() < 0.01, "{e:?}");
        // A circle has equal axes; collinear points are no ellipse.
        let circle: Vec<[f64; 2]> = (0..12)
            .map(|k| {
                let t = k as f64 * 0.5;
                [10.0 + 5.0 * t.cos(), -3.0 + 5.0 * t.sin()]
            })
            .collect();
        let e = fit_ellipse(&circle).unwrap();
        assert!((e.semi_major_px - 5.0).abs() < 1e-9 && (e.semi_minor_px - 5.0).abs() < 1e-9);
        let line: Vec<[f64; 2]> = (0..10).map(|k| [k as f64, 2.0 * k as f64]).collect();
        assert!(fit_ellipse(&line).is_none());
        assert!(fit_ellipse(&circle[..4]).is_none());
    }

    #[test]
    fn robust_ellipse_fit_ignores_outliers() {
        let truth = Ellipse {
            center_px: [100.0, 80.0],
            semi_major_px: 60.0,
            semi_minor_px: 45.0,
            angle_rad: 1.2,
        };
        let mut rng = Rng(17);
        let mut points: Vec<[f64; 2]> = (0..180)
            .map(|k| {
                let p = truth.point_at(k as f64 * std::f64::consts::TAU / 180.0);
                [p[0] + 0.3 * rng.gauss(), p[1] + 0.3 * rng.gauss()]
            })
            .collect();
        // A quarter as many outliers: the pointer's edge and scattered clutter.
        points.extend((0..30).map(|k| [100.0 + k as f64, 80.0 - 0.5 * k as f64]));
        points
            .extend((0..15).map(|_| [40.0 + 120.0 * rng.uniform(), 30.0 + 100.0 * rng.uniform()]));
        let plain = fit_ellipse(&points).unwrap();
        let robust = fit_ellipse_robust(&points).unwrap();
        let error = |e: &Ellipse| {
            (e.center_px[0] - 100.0).hypot(e.center_px[1] - 80.0)
                + (e.semi_major_px - 60.0).abs()
                + (e.semi_minor_px - 45.0).abs()
        };
        assert!(error(&robust) < 0.5, "{robust:?}");
        assert!(error(&plain) > 2.0, "{plain:?}");
        assert!((robust.angle_rad - 1.2).abs() < 0.02, "{robust:?}");
    }

    #[test]
    fn rim_points_and_ellipse_fit_recover_a_drawn_ellipse() {
        let truth = Ellipse {
            center_px: [160.3, 120.7],
            semi_major_px: 90.0,
            semi_minor_px: 76.0,
            angle_rad: -0.4,
        };
        let (s, c) = truth.angle_rad.sin_cos();
        let mut rng = Rng(21);
        let image = GrayF32::from_fn(320, 240, |x, y| {
            let (dx, dy) = (
                x as f64 + 0.5 - truth.center_px[0],
                y as f64 + 0.5 - truth.center_px[1],
            );
            let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
            // Approximate signed distance to the rim: the level set scaled by the gradient.
            let q = (u / truth.semi_major_px).hypot(v / truth.semi_minor_px);
            let grad = ((u / truth.semi_major_px.powi(2)).hypot(v / truth.semi_minor_px.powi(2))
                / q.max(1e-9))
            .max(1e-9);
            let d = (q - 1.0) / grad;
            let inside = (0.5 - d).clamp(0.0, 1.0);
            Luma([(0.2 + 0.6 * inside + 0.03 * rng.gauss()) as f32])
        });
        let options = CircleOptions {
            max_radius_px: 110.0,
            ..Default::default()
        };
        let dial = find_dial(&image, &options).unwrap();
        // About 33 degrees off axis: the circle has the ellipse's centre (step 5).
        assert!(
            (dial.center_px[0] - truth.center_px[0]).hypot(dial.center_px[1] - truth.center_px[1])
                < 1.0,
            "{dial:?}"
        );
        let rim = rim_points(&image, &dial, &RimOptions::default());
        assert!(rim.len() > 150, "{} {dial:?}", rim.len());
        let e = fit_ellipse(&rim).unwrap();
        assert!((e.center_px[0] - truth.center_px[0]).abs() < 0.3, "{e:?}");
        assert!((e.center_px[1] - truth.center_px[1]).abs() < 0.3, "{e:?}");
        assert!((e.semi_major_px - truth.semi_major_px).abs() < 0.4, "{e:?}");
        assert!((e.semi_minor_px - truth.semi_minor_px).abs() < 0.4, "{e:?}");
        assert!((e.angle_rad - truth.angle_rad).abs() < 0.02, "{e:?}");
    }

    fn sim_frame(seed: u64) -> gaugebot_sim::Frame {
        let spec = gaugebot_gauge::builtin("paper-type2").unwrap();
        let request = gaugebot_sim::SceneRequest {
            gauge: gaugebot_sim::GaugeChoice::Spec(Box::new(spec)),
            view: gaugebot_sim::View::Zoomed,
            occlusion: Some(gaugebot_sim::Occlusion::None),
            ..Default::default()
        };
        gaugebot_sim::render_frame(seed, &request, &gaugebot_sim::RenderOptions::default()).unwrap()
    }

    /// The radius range and options for a roughly centred crop of one dial.
    fn crop_options(image: &GrayF32) -> CircleOptions {
        let short = image.width().min(image.height()) as f64;
        CircleOptions {
            min_radius_px: 0.2 * short,
            max_radius_px: 0.6 * short,
            ..Default::default()
        }
    }

    #[test]
    fn finds_the_dial_in_simulated_zoomed_views() {
        // Seeds with the dial seen less than 12 degrees off its axis (seed 0 is 23 degrees
        // off, seed 7 15 degrees: 3.0 px off).
        for seed in [1, 2, 3, 4, 5, 8, 9] {
            let frame = sim_frame(seed);
            let truth = &frame.truth.gauges[0];
            let image = crate::gray::gray_from_rgb(&frame.image);
            let dial = find_dial(&image, &CircleOptions::default()).unwrap();
            let radius_px = truth.bbox_px[2] / 2.0;
            let error_px = (dial.center_px[0] - truth.center_px[0])
                .hypot(dial.center_px[1] - truth.center_px[1]);
            assert!(
                error_px < 3.0,
                "seed {seed}: {dial:?} truth {:?}",
                truth.center_px
            );
            assert!(
                (dial.radius_px / radius_px - 1.0).abs() < 0.04,
                "seed {seed}: {dial:?} truth {radius_px}"
            );
            assert!(
                dial.brighter_inside && dial.support > 0.75,
                "seed {seed}: {dial:?}"
            );
        }
    }

    fn real_photo(path: &str) -> GrayF32 {
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../../testdata/real/");
        // Some of the .jpg files are BMPs.
        let image = image::ImageReader::open(format!("{root}{path}"))
            .unwrap()
            .with_guessed_format()
            .unwrap()
            .decode()
            .unwrap();
        crate::gray::gray_from_rgb(&image.to_rgb8())
    }

    #[test]
    fn finds_the_dial_in_real_crops() {
        let files = [
            "intel-psi-gauge/images/gauge-1.jpg",
            "intel-psi-gauge/images/gauge-2.jpg",
            "jomjol-dials/images/3.7.jpg",
            "jomjol-dials/images/0.3_0142_zeiger3_2019-06-03T051009.jpg",
            "jomjol-dials/images/0.7_0246_zeiger2_2019-06-05T044009.jpg",
            "jomjol-dials/images/1.8_0808_zeiger2_2020-04-29_13-44-02.jpg",
            "jomjol-dials/images/2.2_1052_zeiger1_2019-06-01T173017.jpg",
            "jomjol-dials/images/2.5_1233_zeiger4_2020-04-29_12-30-02.jpg",
            "jomjol-dials/images/7.0_3507_zeiger1_2020-06-16_16-27-00.jpg",
            "jomjol-dials/images/9.9_4976_zeiger3_2020-04-29_12-40-02.jpg",
        ];
        for file in files {
            let image = real_photo(file);
            let (w, h) = image.dimensions();
            let dial = find_dial(&image, &crop_options(&image)).unwrap_or_else(|| panic!("{file}"));
            let off =
                (dial.center_px[0] - w as f64 / 2.0).hypot(dial.center_px[1] - h as f64 / 2.0);
            assert!(off < 0.12 * w.min(h) as f64, "{file}: {dial:?}");
            assert!(dial.radius_px > 0.35 * w.min(h) as f64, "{file}: {dial:?}");
        }
        // The Intel gauge's white face inside its black bezel, measured by eye: centre
        // (126, 135), radius 96.
        let dial = find_dial(&real_photo(files[0]), &crop_options(&real_photo(files[0]))).unwrap();
        assert!(
            (dial.center_px[0] - 126.0).abs() < 2.0 && (dial.center_px[1] - 135.0).abs() < 2.0,
            "{dial:?}"
        );
        assert!((dial.radius_px - 96.0).abs() < 3.0, "{dial:?}");
    }

    /// `cargo test --release -p gaugebot-read -- --ignored --nocapture timing`
    #[test]
    #[ignore]
    fn timing_find_dial_on_a_zoomed_frame() {
        let frame = sim_frame(2);
        let image = crate::gray::gray_from_rgb(&frame.image);
        let (fastest, median, dial) = timed(15, || find_dial(&image, &CircleOptions::default()));
        println!(
            "find_dial on {}x{} ({} threads): fastest {fastest:.1} ms, median {median:.1} ms, {dial:?}",
            image.width(),
            image.height(),
            rayon::current_num_threads()
        );
    }

    /// Which circle each rule would pick on the simulator (run by hand).
    #[test]
    #[ignore]
    fn explore_dial_choice_on_the_simulator() {
        for seed in 0..24 {
            let frame = sim_frame(seed);
            let g = &frame.truth.gauges[0];
            let image = crate::gray::gray_from_rgb(&frame.image);
            let circles = find_circles(&image, &CircleOptions::default(), 16);
            let dial = find_dial(&image, &CircleOptions::default());
            let best = circles.first().copied();
            let top = circles.iter().map(|c| c.support).fold(0.0, f64::max);
            let largest_strong = circles
                .iter()
                .filter(|c| c.support >= 0.8 * top)
                .max_by(|a, b| a.radius_px.total_cmp(&b.radius_px))
                .copied();
            let best_face = circles.iter().find(|c| c.brighter_inside).copied();
            let r_truth = g.bbox_px[2] / 2.0;
            let describe = |c: Option<Circle>| match c {
                Some(c) => format!(
                    "{:5.1}px {:+5.1}%",
                    (c.center_px[0] - g.center_px[0]).hypot(c.center_px[1] - g.center_px[1]),
                    100.0 * (c.radius_px / r_truth - 1.0)
                ),
                None => "none".into(),
            };
            println!(
                "seed {seed:2} view {:4.1}: rule {} | best {} | largest-strong {} | best-face {}",
                g.view_angle_deg,
                describe(dial),
                describe(best),
                describe(largest_strong),
                describe(best_face)
            );
        }
    }
}
