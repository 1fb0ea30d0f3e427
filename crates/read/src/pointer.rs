//! Finding the pointer on the unwrapped dial.
//!
//! This is the paper's line Hough transform restricted to lines through the pivot (the
//! paper requires the pointer line to pass near it anyway): every sample of the polar image
//! votes for its angle with its *pointer-likeness*, and the pointer is the angle whose ray
//! is pointer-like along most of the pointer's length. Then, past the paper, the needle's
//! axis is fitted by weighted least squares to the pointer samples around that angle, which
//! gives a sub-sample angle, a residual for the uncertainty, and robustness to parallax (the
//! pointer rides above the dial, so in the dial's front view it is shifted, not turned).

use gaugebot_gauge::GaugeSpec;
use gaugebot_gauge::spec::Color;

use crate::polar::PolarImage;

/// How pointer-like a colour is, relative to the dial around it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PointerContrast {
    /// A chromatic pointer (red, yellow, blue): likeness from hue and saturation.
    Chroma {
        /// The pointer's normalised chromaticity direction (r, g, b minus grey, unit length).
        direction: [f32; 3],
    },
    /// A dark pointer on a lighter dial.
    Dark,
    /// A light pointer on a darker dial.
    Light,
}

impl PointerContrast {
    /// Whether telling this contrast needs the samples' colour (a chromatic pointer's
    /// hue), not only their brightness.
    pub fn needs_colour(self) -> bool {
        matches!(self, PointerContrast::Chroma { .. })
    }

    /// The contrast to look for, from the spec's pointer and face colours.
    pub fn from_spec(spec: &GaugeSpec) -> PointerContrast {
        PointerContrast::between(spec.pointer.color, spec.face.color)
    }

    /// The contrast of print (ticks) of colour `fg` on a face of colour `bg`: by brightness
    /// where the two differ clearly in it, else as [`Self::between`]. A red tick on a white
    /// face is darker too, and a thin one blurred into the face keeps more of its darkness
    /// than of its hue (700 unseen-design views: the scale's turn found on 1 of 35 with
    /// coloured ticks by hue).
    pub fn of_print(fg: Color, bg: Color) -> PointerContrast {
        let (p, f) = (
            fg.0.map(|c| c as f32 / 255.0),
            bg.0.map(|c| c as f32 / 255.0),
        );
        let d = luma(p) - luma(f);
        if d.abs() >= PRINT_LUMA_CONTRAST {
            if d < 0.0 {
                PointerContrast::Dark
            } else {
                PointerContrast::Light
            }
        } else {
            PointerContrast::between(fg, bg)
        }
    }

    /// The contrast of a feature of colour `fg` on a background of colour `bg`.
    pub fn between(fg: Color, bg: Color) -> PointerContrast {
        let p = fg.0.map(|c| c as f32 / 255.0);
        let f = bg.0.map(|c| c as f32 / 255.0);
        let grey = (p[0] + p[1] + p[2]) / 3.0;
        let chroma: [f32; 3] = std::array::from_fn(|i| p[i] - grey);
        let norm = chroma.iter().map(|c| c * c).sum::<f32>().sqrt();
        if norm > 0.25 {
            PointerContrast::Chroma {
                direction: chroma.map(|c| c / norm),
            }
        } else if luma(p) < luma(f) {
            PointerContrast::Dark
        } else {
            PointerContrast::Light
        }
    }
}

/// The difference in luma between print and face above which [`PointerContrast::of_print`]
/// goes by brightness.
const PRINT_LUMA_CONTRAST: f32 = 0.25;

/// How much a colour looks like a chromatic pointer of chromaticity `direction`, 0..1:
/// saturation along that hue relative to brightness, so shade does not change it.
pub fn chroma_likeness(px: [f32; 3], direction: [f32; 3]) -> f32 {
    let grey = (px[0] + px[1] + px[2]) / 3.0;
    let along: f32 = (0..3).map(|i| (px[i] - grey) * direction[i]).sum();
    (along / grey.max(0.05) * 1.2).clamp(0.0, 1.0)
}

/// Rec. 601 luma of an RGB colour in `[0, 1]`.
pub(crate) fn luma(c: [f32; 3]) -> f32 {
    0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2]
}

/// Pointer-likeness of every polar sample, in `[0, 1]` (0 where there is no sample).
///
/// Luminance contrast is measured against the background on *both* sides at the same
/// radius: the darker of the brightest sample within `background_deg` to the left and the
/// brightest within `background_deg` to the right (a valley detector, an angular top-hat
/// that needs both walls). Broad shadows and shading cancel, and so does the edge of a
/// shadow, which is dark on one side only; a pointer is dark against both sides.
pub fn likeness(polar: &PolarImage, contrast: PointerContrast, background_deg: f64) -> Vec<f32> {
    likeness_from_depths(&depths(polar, contrast, background_deg), contrast)
}

/// [`likeness`] from the [`depths`] already measured.
pub fn likeness_from_depths(depths: &[f32], contrast: PointerContrast) -> Vec<f32> {
    match contrast {
        PointerContrast::Chroma { .. } => depths.to_vec(),
        PointerContrast::Dark | PointerContrast::Light => {
            depths.iter().map(|d| (d * 2.0).clamp(0.0, 1.0)).collect()
        }
    }
}

/// The unclamped measure behind [`likeness`]: for a dark or light pointer, the valley's (or
/// ridge's) depth below its lower wall as a share of the brighter of wall and sample (a
/// pointer saturates [`likeness`], its fainter shadow does not stand out there but does
/// here); for a coloured one, the chroma likeness.
pub fn depths(polar: &PolarImage, contrast: PointerContrast, background_deg: f64) -> Vec<f32> {
    let rows = polar.rows();
    let cols = polar.columns;
    let mut out = vec![0.0f32; rows * cols];
    let half = ((background_deg / polar.step_deg).round() as usize).max(1);
    // A row covering a whole turn wraps around.
    let wraps = (cols as f64 * polar.step_deg - 360.0).abs() < polar.step_deg * 0.5;
    for r in 0..rows {
        match contrast {
            PointerContrast::Chroma { direction } => {
                for c in 0..cols {
                    if let Some(px) = polar.at(r, c) {
                        out[r * cols + c] = chroma_likeness(px, direction);
                    }
                }
            }
            PointerContrast::Dark | PointerContrast::Light => {
                let dark = contrast == PointerContrast::Dark;
                let lum = polar.luma_row(r);
                // Window `s` spans `s - half .. s`: the left wall of column `c` is window
                // `c`, its right wall window `c + 1 + half`.
                let walls =
                    sliding_extremes(&lum, -(half as isize), cols + half + 1, half, wraps, dark);
                for c in 0..cols {
                    let Some(l) = lum[c] else { continue };
                    let left = walls[c];
                    let right = walls[c + 1 + half];
                    let (Some(a), Some(b)) = (left, right) else {
                        continue;
                    };
                    // The lower wall for a dark valley, the higher floor for a light ridge.
                    let bg = if dark { a.min(b) } else { a.max(b) };
                    let d = if dark { bg - l } else { l - bg };
                    out[r * cols + c] = (d / bg.max(l).max(0.08)).max(0.0);
                }
            }
        }
    }
    out
}

/// [`window_extreme`] of every window of `len` samples starting at `first`, `first + 1`,
/// ... (`count` of them), in one pass: van Herk and Gil-Werman's running extremes forward
/// and backward within blocks of `len` (three comparisons per sample whatever the window),
/// a missing sample the extreme's identity, a window of none `None`; the same values as
/// window by window.
fn sliding_extremes(
    values: &[Option<f32>],
    first: isize,
    count: usize,
    len: usize,
    wraps: bool,
    max: bool,
) -> Vec<Option<f32>> {
    let len = len.max(1);
    // The samples the windows cover, padded with the identity to whole blocks; a wrapping
    // row's index steps round the turn instead of taking a remainder per sample.
    let row = |identity: f32| {
        let span = count + len - 1;
        let n = values.len() as isize;
        let mut padded = Vec::with_capacity(span.div_ceil(len) * len);
        if wraps && n > 0 {
            let mut i = first.rem_euclid(n) as usize;
            for _ in 0..span {
                padded.push(values[i].unwrap_or(identity));
                i += 1;
                if i == values.len() {
                    i = 0;
                }
            }
        } else {
            padded.extend((first..first + span as isize).map(|i| {
                if (0..n).contains(&i) {
                    values[i as usize].unwrap_or(identity)
                } else {
                    identity
                }
            }));
        }
        padded.resize(span.div_ceil(len) * len, identity);
        padded
    };
    // Plain comparisons rather than `f32::max`'s NaN handling: samples are never NaN.
    if max {
        block_extremes(
            row(f32::NEG_INFINITY),
            count,
            len,
            f32::NEG_INFINITY,
            |a, b| if a >= b { a } else { b },
        )
    } else {
        block_extremes(row(f32::INFINITY), count, len, f32::INFINITY, |a, b| {
            if a <= b { a } else { b }
        })
    }
}

/// The extreme (`pick`) of each window of `len` values starting at `0..count` of `forward`
/// (padded with `identity` to whole blocks of `len`): running extremes forward and backward
/// within each block, a window the backward run from its start and the forward run to its
/// end; a window of identities only is `None`.
fn block_extremes(
    mut forward: Vec<f32>,
    count: usize,
    len: usize,
    identity: f32,
    pick: impl Fn(f32, f32) -> f32,
) -> Vec<Option<f32>> {
    let len = len.max(1);
    let mut backward = forward.clone();
    for block in forward.chunks_exact_mut(len) {
        for j in 1..len {
            block[j] = pick(block[j - 1], block[j]);
        }
    }
    for block in backward.chunks_exact_mut(len) {
        for j in (0..len - 1).rev() {
            block[j] = pick(block[j + 1], block[j]);
        }
    }
    (0..count)
        .map(|s| {
            let v = pick(backward[s], forward[s + len - 1]);
            (v != identity).then_some(v)
        })
        .collect()
}

/// The sample at index `i` of a row: taken modulo the length when `wraps`, `None` off the
/// row otherwise.
#[cfg(test)]
fn sample_at(values: &[Option<f32>], i: isize, wraps: bool) -> Option<f32> {
    let n = values.len() as isize;
    if wraps && n > 0 {
        values[i.rem_euclid(n) as usize]
    } else if (0..n).contains(&i) {
        values[i as usize]
    } else {
        None
    }
}

/// Maximum (`max = true`) or minimum of the samples at indices `lo..hi`, taken modulo the
/// length when `wraps`, else clipped to the row: the definition [`sliding_extremes`]
/// computes fast.
#[cfg(test)]
fn window_extreme(
    values: &[Option<f32>],
    lo: isize,
    hi: isize,
    wraps: bool,
    max: bool,
) -> Option<f32> {
    (lo..hi)
        .filter_map(|i| sample_at(values, i, wraps))
        .reduce(|a, b| if max == (b > a) { b } else { a })
}

/// A candidate pointer direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointerCandidate {
    /// Angle, degrees (project convention).
    pub angle_deg: f64,
    /// Share of the pointer's band that looks like pointer at this angle, 0..1.
    pub score: f64,
}

/// Scores every column: the `quantile` (e.g. 0.3) of likeness over the rows, so a column
/// scores high only if most of the band (the pointer's length) is pointer-like, which
/// numerals and ticks crossing the band are not.
pub fn column_scores(likeness: &[f32], rows: usize, columns: usize, quantile: f64) -> Vec<f64> {
    let mut col = vec![0.0f32; rows];
    (0..columns)
        .map(|c| {
            for (r, v) in col.iter_mut().enumerate() {
                *v = likeness[r * columns + c];
            }
            let k = ((rows as f64 - 1.0) * quantile).round() as usize;
            // The k-th smallest alone: a selection, not a whole sort.
            let (_, v, _) = col.select_nth_unstable_by(k.min(rows - 1), f32::total_cmp);
            *v as f64
        })
        .collect()
}

/// Local maxima of `scores` (wrapping if `wraps`), best first, at least `separation`
/// columns apart, with parabolic sub-column refinement.
pub fn peaks(scores: &[f64], separation: usize, wraps: bool, max_count: usize) -> Vec<(f64, f64)> {
    let n = scores.len();
    let at = |i: isize| -> f64 {
        if wraps {
            scores[i.rem_euclid(n as isize) as usize]
        } else if i < 0 || i >= n as isize {
            f64::NEG_INFINITY
        } else {
            scores[i as usize]
        }
    };
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
    let mut found: Vec<(f64, f64)> = Vec::new();
    for i in order {
        if found.len() >= max_count {
            break;
        }
        let s = scores[i];
        if s <= 0.0 {
            break;
        }
        let far = found.iter().all(|&(c, _)| {
            let d = (c - i as f64).abs();
            let d = if wraps { d.min(n as f64 - d) } else { d };
            d >= separation as f64
        });
        if !far {
            continue;
        }
        let (l, r) = (at(i as isize - 1), at(i as isize + 1));
        let denom = l - 2.0 * s + r;
        let offset = if denom < 0.0 && l.is_finite() && r.is_finite() {
            (0.5 * (l - r) / denom).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        found.push((i as f64 + offset, s));
    }
    found
}

/// A pointer axis fitted to the samples near a candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisFit {
    /// Direction of the axis from the pivot outward, degrees (project convention).
    pub angle_deg: f64,
    /// Standard error of the angle from the fit's residuals, degrees.
    pub angle_sigma_deg: f64,
    /// Distance of the fitted axis from the pivot, millimetres.
    pub pivot_offset_mm: f64,
    /// The same, signed: positive where the axis passes clockwise of the pivot (seen
    /// along it outward), so that it crosses a circle of radius `r` about the pivot at
    /// `angle_deg + asin(line_offset_mm / r)`.
    pub line_offset_mm: f64,
    /// Effective number of samples in the fit.
    pub samples: f64,
}

/// Fits the pointer's axis by weighted least squares to the samples within `half_width_mm`
/// of the ray at `angle_deg` whose likeness exceeds `min_likeness` and whose depth
/// ([`depths`]) exceeds half the deepest of their row in the strip, in the unbroken run of
/// such samples around that deepest one. The window is a strip of
/// constant width, not an angular wedge, so a feature running parallel to the pointer (its
/// shadow) enters it equally at every radius and cannot turn the fit. The principal axis
/// of those samples is then refined through their rows (`refine_by_rows`), each row's
/// centre the midpoint of its run's two half-depth edges (found in a strip twice as wide),
/// with an offset of its own for each part of the pointer in a different light
/// ([`lighting_groups`]). Paper type 1 under the noon sun, whose bezel shades the upper
/// part of the needle and whose needle's shadow runs beside the rest (100 views per
/// cell): mean error 0.056 -> 0.040 of a division.
pub fn fit_axis(
    polar: &PolarImage,
    likeness: &[f32],
    depth: &[f32],
    angle_deg: f64,
    half_width_mm: f64,
    min_likeness: f32,
) -> Option<AxisFit> {
    let cols = polar.columns;
    let mut sw = 0.0;
    let mut sx = 0.0;
    let mut sy = 0.0;
    let mut pts: Vec<(f64, f64, f64, usize)> = Vec::new();
    let mut mids: Vec<(f64, f64, f64, usize)> = Vec::new();
    let mut light = vec![f32::NAN; polar.radii_mm.len()];
    // The columns within a quarter turn of the ray, with the sine of their angle from it:
    // the same for every row, so the strip's test per row is one multiplication.
    let mut ahead: Vec<(usize, f64)> = (0..cols)
        .filter_map(|c| {
            let d = wrap_deg(polar.angle_deg(c as f64) - angle_deg).to_radians();
            (d.abs() <= std::f64::consts::FRAC_PI_2).then_some((c, d.sin()))
        })
        .collect();
    // In order across the ray (the columns wrap at 0 degrees).
    ahead.sort_by(|a, b| a.1.total_cmp(&b.1));
    let mut strip: Vec<usize> = Vec::with_capacity(ahead.len());
    for (r_idx, &r) in polar.radii_mm.iter().enumerate() {
        let like = &likeness[r_idx * cols..][..cols];
        let row = &depth[r_idx * cols..][..cols];
        // Twice as wide as the strip fitted, so that the run's edges can be found beyond it;
        // the fitted strip is `n_lo..n_hi` of it (`ahead` is in order across the ray).
        let wide_lo = ahead.partition_point(|&(_, sin)| r * sin < -2.0 * half_width_mm);
        let wide_hi = ahead.partition_point(|&(_, sin)| r * sin <= 2.0 * half_width_mm);
        let wide = &ahead[wide_lo..wide_hi.max(wide_lo)];
        let n_lo = wide.partition_point(|&(_, sin)| r * sin < -half_width_mm);
        let n_hi = wide.partition_point(|&(_, sin)| r * sin <= half_width_mm);
        strip.clear();
        strip.extend(wide.iter().map(|&(c, _)| c));
        // The face's light beside the pointer: the brighter end of the wide strip.
        let ends = [strip.first(), strip.last()]
            .into_iter()
            .flatten()
            .filter_map(|&c| polar.luma_at(r_idx, c))
            .fold(f32::NAN, f32::max);
        if ends.is_finite() {
            light[r_idx] = ends;
        }
        // Each row counts what stands above half its deepest sample (the pointer's width
        // at half its contrast): a pointer's shadow, fainter than the pointer and beside
        // it, is left out instead of pulling the axis its way.
        // Only the run of samples around the deepest that stands above the half: a shadow
        // or a tick beside the pointer, even one as deep, is another run and stays out (160
        // simulated views per type: mean error 0.059 / 0.008 / 0.016 -> 0.057 / 0.007 /
        // 0.015 divisions, type 3's p95 0.069 -> 0.055).
        let Some(deepest) = (n_lo..n_hi).max_by(|&a, &b| row[strip[a]].total_cmp(&row[strip[b]]))
        else {
            continue;
        };
        let half = 0.5 * row[strip[deepest]].max(0.0);
        let mut lo = deepest;
        while lo > 0 && row[strip[lo - 1]] > half {
            lo -= 1;
        }
        let mut hi = deepest + 1;
        while hi < strip.len() && row[strip[hi]] > half {
            hi += 1;
        }
        let fitted = pts.len();
        for &c in &strip[lo.max(n_lo)..hi.min(n_hi)] {
            if like[c] < min_likeness {
                continue;
            }
            let w = row[c];
            if w <= half {
                continue;
            }
            let a = polar.angle_deg(c as f64);
            let ar = a.to_radians();
            let (x, y) = (r * ar.sin(), -r * ar.cos());
            // Weighted by the depth beyond the half: the edges, half covered, count little.
            let w = (w - half) as f64;
            sw += w;
            sx += w * x;
            sy += w * y;
            pts.push((x, y, w, r_idx));
        }
        // The run's two edges where the depth crosses the half, to a fraction of a sample:
        // their midpoint is where a shadow translated beside the needle (a parallel band,
        // merged with it at this resolution) moves the row's centre as much at every
        // radius, whatever its darkness, so it cannot turn the axis.
        if pts.len() > fitted && lo > 0 && hi < strip.len() {
            let cross = |below: usize, above: usize| {
                let (db, da) = (row[strip[below]], row[strip[above]]);
                let t = ((half - db) / (da - db)).clamp(0.0, 1.0) as f64;
                let ab = polar.angle_deg(strip[below] as f64);
                let aa = polar.angle_deg(strip[above] as f64);
                ab + t * wrap_deg(aa - ab)
            };
            let left = cross(lo - 1, lo);
            let right = cross(hi, hi - 1);
            let mid = (left + 0.5 * wrap_deg(right - left)).to_radians();
            mids.push((r * mid.sin(), -r * mid.cos(), 1.0, r_idx));
        }
    }
    if pts.len() < 6 || sw <= 0.0 {
        return None;
    }
    let (mx, my) = (sx / sw, sy / sw);
    let (mut cxx, mut cxy, mut cyy) = (0.0, 0.0, 0.0);
    for &(x, y, w, _) in &pts {
        cxx += w * (x - mx) * (x - mx);
        cxy += w * (x - mx) * (y - my);
        cyy += w * (y - my) * (y - my);
    }
    // Principal axis of the weighted scatter.
    let theta = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
    let (dx, dy) = (theta.cos(), theta.sin());
    // Orient outward: toward the samples' centroid from the pivot.
    let (dx, dy) = if dx * mx + dy * my < 0.0 {
        (-dx, -dy)
    } else {
        (dx, dy)
    };
    // The rows' centres: the midpoints of their edges where there are enough, else the
    // depth-weighted centroids.
    let centres = if mids.len() >= 6 { &mids } else { &pts };
    let groups = lighting_groups(&light);
    let ((mx, my), (dx, dy)) =
        refine_by_rows(centres, polar.radii_mm.len(), (mx, my), (dx, dy), &groups);
    let mut resid2 = 0.0;
    let mut spread2 = 0.0;
    for &(x, y, w, _) in &pts {
        let perp = (x - mx) * (-dy) + (y - my) * dx;
        let along = (x - mx) * dx + (y - my) * dy;
        resid2 += w * perp * perp;
        spread2 += w * along * along;
    }
    let n_eff = sw * sw / pts.iter().map(|p| p.2 * p.2).sum::<f64>();
    let sigma_perp = (resid2 / sw).sqrt();
    let spread = (spread2 / sw).sqrt().max(1e-9);
    // Angle standard error of a line fit: sigma_perp / (spread * sqrt(n)).
    let angle_sigma = (sigma_perp / (spread * n_eff.max(1.0).sqrt())).to_degrees();
    let line_offset = mx * (-dy) + my * dx;
    let pivot_offset = line_offset.abs();
    // Project convention: angle clockwise from up; up is -y.
    let angle = dx.atan2(-dy).to_degrees();
    Some(AxisFit {
        angle_deg: angle,
        angle_sigma_deg: angle_sigma,
        pivot_offset_mm: pivot_offset,
        line_offset_mm: line_offset,
        samples: n_eff,
    })
}

/// Refines a pointer axis through `point` along `direction` by its rows: each radius's
/// samples give one centroid across the axis, and a line is fitted to the centroids
/// robustly, so that a row where a numeral or tick meets the pointer (its centroid
/// pulled aside) counts less instead of turning the axis.
fn refine_by_rows(
    pts: &[(f64, f64, f64, usize)],
    rows: usize,
    point: (f64, f64),
    direction: (f64, f64),
    groups: &[u8],
) -> ((f64, f64), (f64, f64)) {
    let (mx, my) = point;
    let (dx, dy) = direction;
    // Per row: sum of weights, of weight * along, of weight * across.
    let mut sums = vec![[0.0f64; 3]; rows];
    for &(x, y, w, row) in pts.iter() {
        let along = (x - mx) * dx + (y - my) * dy;
        let across = (x - mx) * (-dy) + (y - my) * dx;
        let s = &mut sums[row];
        s[0] += w;
        s[1] += w * along;
        s[2] += w * across;
    }
    // (along, across, weight, lighting group) per row.
    let centroids: Vec<(f64, f64, f64, u8)> = sums
        .iter()
        .enumerate()
        .filter(|(_, s)| s[0] > 0.0)
        .map(|(r, s)| {
            (
                s[1] / s[0],
                s[2] / s[0],
                s[0],
                groups.get(r).copied().unwrap_or(0),
            )
        })
        .collect();
    if centroids.len() < 4 {
        return (point, direction);
    }
    let n_groups = centroids
        .iter()
        .map(|p| p.3 as usize + 1)
        .max()
        .unwrap_or(1);
    // across = c0[group] + c1 * along: one direction, an offset per lighting group (a
    // pointer's shadow shifts its rows where the sun reaches the face and not where the
    // bezel shades it). Siegel's repeated median first (it ignores up to half the rows,
    // where least squares would bend toward a numeral), pairs within a group, then
    // weighted least squares with Tukey's biweight about it.
    // NaN for no values, and NaNs are left out.
    let median = |v: Vec<f64>| {
        let mut v: Vec<f64> = v.into_iter().filter(|x| !x.is_nan()).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let mut c1 = median(
        centroids
            .iter()
            .map(|&(ai, ci, _, gi)| {
                median(
                    centroids
                        .iter()
                        .filter(|&&(aj, _, _, gj)| gj == gi && (aj - ai).abs() > 1e-9)
                        .map(|&(aj, cj, _, _)| (cj - ci) / (aj - ai))
                        .collect(),
                )
            })
            .collect(),
    );
    let mut c0 = vec![0.0f64; n_groups];
    for (g, c0g) in c0.iter_mut().enumerate() {
        *c0g = median(
            centroids
                .iter()
                .filter(|p| p.3 as usize == g)
                .map(|&(a, c, _, _)| c - c1 * a)
                .collect(),
        );
        if c0g.is_nan() {
            *c0g = 0.0;
        }
    }
    if !(c0.iter().all(|v| v.is_finite()) && c1.is_finite()) {
        return (point, direction);
    }
    // The scale from the robust start (1.4826 MAD), kept fixed: re-estimated about a
    // bent fit it grows and lets the numeral back in. Floored so that an exact fit does
    // not reject sub-pixel noise.
    let residual = |c0: &[f64], c1: f64, &(a, c, _, g): &(f64, f64, f64, u8)| {
        (c - c0[g as usize] - c1 * a).abs()
    };
    let scale =
        (1.4826 * median(centroids.iter().map(|p| residual(&c0, c1, p)).collect())).max(0.02);
    let cut = 4.685 * scale;
    let mut tukey = vec![1.0f64; centroids.len()];
    for _ in 0..4 {
        for (t, p) in tukey.iter_mut().zip(&centroids) {
            let u = residual(&c0, c1, p) / cut;
            *t = if u < 1.0 { (1.0 - u * u).powi(2) } else { 0.0 };
        }
        // Per group: sums of weight, along, across, along^2, along * across.
        let mut sums = vec![[0.0f64; 5]; n_groups];
        for (&(a, c, w, g), &t) in centroids.iter().zip(&tukey) {
            let w = w * t;
            let s = &mut sums[g as usize];
            s[0] += w;
            s[1] += w * a;
            s[2] += w * c;
            s[3] += w * a * a;
            s[4] += w * a * c;
        }
        // The slope from the within-group scatter, each group about its own means.
        let (mut num, mut den) = (0.0, 0.0);
        for s in sums.iter().filter(|s| s[0] > 0.0) {
            num += s[4] - s[1] * s[2] / s[0];
            den += s[3] - s[1] * s[1] / s[0];
        }
        if den.abs() < 1e-12 {
            return (point, direction);
        }
        c1 = num / den;
        for (c0g, s) in c0.iter_mut().zip(&sums) {
            if s[0] > 0.0 {
                *c0g = (s[2] - c1 * s[1]) / s[0];
            }
        }
    }
    // The line's point: the offset of the group with the most weight.
    let main = (0..n_groups)
        .max_by(|&a, &b| {
            let w = |g: usize| {
                centroids
                    .iter()
                    .filter(|p| p.3 as usize == g)
                    .map(|p| p.2)
                    .sum::<f64>()
            };
            w(a).total_cmp(&w(b))
        })
        .unwrap_or(0);
    let c0 = c0[main];
    let norm = (1.0 + c1 * c1).sqrt();
    // The new direction turns by atan(c1) toward the across axis (-dy, dx).
    let (ndx, ndy) = ((dx - c1 * dy) / norm, (dy + c1 * dx) / norm);
    let (nmx, nmy) = (mx - c0 * dy, my + c0 * dx);
    ((nmx, nmy), (ndx, ndy))
}

/// Splits the rows by the light on the face beside the pointer: two groups when a shadow's
/// edge (the bezel's, under a low sun) crosses the pointer, so that its brighter and darker
/// rows differ by more than a quarter, else one. NaN rows go to group 0.
fn lighting_groups(light: &[f32]) -> Vec<u8> {
    let values: Vec<f32> = light.iter().copied().filter(|v| v.is_finite()).collect();
    let mut groups = vec![0u8; light.len()];
    if values.len() < 8 {
        return groups;
    }
    let cut = otsu_threshold(&values);
    let (mut lo, mut nlo, mut hi, mut nhi) = (0.0f32, 0usize, 0.0f32, 0usize);
    for &v in &values {
        if v > cut {
            hi += v;
            nhi += 1;
        } else {
            lo += v;
            nlo += 1;
        }
    }
    if nlo < 3 || nhi < 3 {
        return groups;
    }
    let (lo, hi) = (lo / nlo as f32, hi / nhi as f32);
    if hi < 1.25 * lo.max(1e-3) {
        return groups;
    }
    for (g, &v) in groups.iter_mut().zip(light) {
        if v.is_finite() && v > cut {
            *g = 1;
        }
    }
    groups
}

/// An angle difference wrapped to `(-180, 180]`.
pub fn wrap_deg(a: f64) -> f64 {
    let w = (a + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 { 180.0 } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::polar::{PolarImage, PolarSamples};

    #[test]
    fn print_goes_by_brightness_where_it_differs_from_the_face() {
        let c = |hex: &str| hex.parse::<Color>().unwrap();
        let white = c("#f4f2ee");
        // A red tick on a white face is darker; as a pointer it is told by its hue.
        assert_eq!(
            PointerContrast::of_print(c("#be1e1e"), white),
            PointerContrast::Dark
        );
        assert!(matches!(
            PointerContrast::between(c("#be1e1e"), white),
            PointerContrast::Chroma { .. }
        ));
        // White print on a black face; a yellow tick about as bright as a cream face keeps
        // its hue.
        assert_eq!(
            PointerContrast::of_print(white, c("#141414")),
            PointerContrast::Light
        );
        assert!(matches!(
            PointerContrast::of_print(c("#f0d020"), c("#f0ead8")),
            PointerContrast::Chroma { .. }
        ));
    }

    #[test]
    fn sliding_extremes_are_the_windows_extremes() {
        // Gaps (samples off the image), ties and a row shorter than the window.
        let values: Vec<Option<f32>> = (0..37)
            .map(|i| (i % 7 != 3).then_some(((i * 11) % 13) as f32))
            .collect();
        for row in [&values[..], &values[..4], &values[..0]] {
            for len in [1, 3, 8] {
                for wraps in [false, true] {
                    for max in [false, true] {
                        let first = -(len as isize) - 2;
                        let count = row.len() + 2 * len + 3;
                        let fast = sliding_extremes(row, first, count, len, wraps, max);
                        let plain: Vec<Option<f32>> = (0..count as isize)
                            .map(|k| {
                                window_extreme(row, first + k, first + k + len as isize, wraps, max)
                            })
                            .collect();
                        assert_eq!(
                            fast,
                            plain,
                            "len {len}, wraps {wraps}, max {max}, n {}",
                            row.len()
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn otsu_cuts_between_two_clusters_and_defaults_without_two() {
        // A pale pointer (likeness about 0.35) on a face (about 0.03).
        let mut values = vec![0.03f32; 300];
        values.extend(std::iter::repeat_n(0.35f32, 60));
        values.extend([0.0, 0.06, 0.3, 0.4]);
        let cut = otsu_threshold(&values);
        assert!(cut > 0.06 && cut <= 0.3, "cut {cut}");
        assert_eq!(otsu_threshold(&[]), 0.5);
        assert_eq!(otsu_threshold(&[0.2; 10]), 0.5);
    }

    /// A synthetic polar image: white dial, a dark pointer of `width_deg` at `angle`.
    fn synthetic(angle: f64, width_deg: f64) -> PolarImage {
        let columns = 720;
        let radii: Vec<f64> = (0..20).map(|i| 10.0 + i as f64 * 1.5).collect();
        let mut samples = Vec::new();
        for _ in &radii {
            for c in 0..columns {
                let a = c as f64 * 0.5;
                let v = if wrap_deg(a - angle).abs() < width_deg / 2.0 {
                    0.1
                } else {
                    0.9
                };
                samples.push(Some([v, v, v]));
            }
        }
        PolarImage {
            start_deg: 0.0,
            step_deg: 0.5,
            columns,
            radii_mm: radii,
            samples: PolarSamples::Rgb(samples),
        }
    }

    #[test]
    fn finds_a_dark_pointer_and_fits_its_axis() {
        for angle in [0.0, 37.3, 181.0, 359.0] {
            let polar = synthetic(angle, 2.0);
            let like = likeness(&polar, PointerContrast::Dark, 6.0);
            let depth = depths(&polar, PointerContrast::Dark, 6.0);
            let scores = column_scores(&like, polar.rows(), polar.columns, 0.3);
            let best = peaks(&scores, 10, true, 2);
            let a = polar.angle_deg(best[0].0);
            assert!(wrap_deg(a - angle).abs() < 0.6, "{angle}: peak at {a}");
            let fit = fit_axis(&polar, &like, &depth, a, 1.0, 0.3).unwrap();
            assert!(
                wrap_deg(fit.angle_deg - angle).abs() < 0.3,
                "{angle}: fit {}",
                fit.angle_deg
            );
            assert!(fit.pivot_offset_mm < 0.5);
        }
    }

    /// A polar image sampled every 0.1 deg at `radii` of a face whose grey at radius `r`
    /// is `grey(r, along, across)`, in millimetres along and across the ray at `angle`.
    fn face_about(angle: f64, radii: Vec<f64>, grey: impl Fn(f64, f64, f64) -> f32) -> PolarImage {
        let step = 0.1;
        let columns = (360.0 / step) as usize;
        let (s, c) = angle.to_radians().sin_cos();
        let mut samples = Vec::new();
        for &r in &radii {
            for col in 0..columns {
                let a = (col as f64 * step).to_radians();
                let (x, y) = (r * a.sin(), -r * a.cos());
                let v = grey(r, x * s - y * c, x * c + y * s);
                samples.push(Some([v, v, v]));
            }
        }
        PolarImage {
            start_deg: 0.0,
            step_deg: step,
            columns,
            radii_mm: radii,
            samples: PolarSamples::Rgb(samples),
        }
    }

    /// A needle 0.6 mm wide at `angle`, and beside it at radii 24-29 mm a dark patch (a
    /// numeral) that touches it on one side, sampled finely as the reader does.
    fn needle_beside_a_numeral(angle: f64) -> PolarImage {
        let radii = (0..40).map(|i| 12.0 + i as f64 * 0.5).collect();
        face_about(angle, radii, |r, along, across| {
            let needle = along > 0.0 && across.abs() < 0.3;
            let numeral = (24.0..29.0).contains(&r) && (0.3..1.5).contains(&across);
            if needle || numeral { 0.1 } else { 0.9 }
        })
    }

    #[test]
    fn a_numeral_beside_the_needle_does_not_turn_its_axis() {
        for angle in [20.0, 200.0] {
            let polar = needle_beside_a_numeral(angle);
            let like = likeness(&polar, PointerContrast::Dark, 6.0);
            let depth = depths(&polar, PointerContrast::Dark, 6.0);
            let fit = fit_axis(&polar, &like, &depth, angle, 1.0, 0.3).unwrap();
            let err = wrap_deg(fit.angle_deg - angle).abs();
            assert!(err < 0.1, "{angle}: axis off by {err:.3} deg");
        }
    }

    #[test]
    fn the_axis_tells_which_side_of_the_pivot_it_passes() {
        // A needle whose line passes 0.8 mm clockwise of the pivot, then anticlockwise.
        for offset in [0.8, -0.8] {
            let radii = (0..30).map(|i| 12.0 + i as f64 * 0.5).collect();
            let polar = face_about(30.0, radii, |_, along, across| {
                if along > 0.0 && (across - offset).abs() < 0.3 {
                    0.1
                } else {
                    0.9
                }
            });
            let like = likeness(&polar, PointerContrast::Dark, 6.0);
            let depth = depths(&polar, PointerContrast::Dark, 6.0);
            let fit = fit_axis(&polar, &like, &depth, 30.0, 1.5, 0.3).unwrap();
            assert!(
                (fit.line_offset_mm - offset).abs() < 0.1,
                "{offset}: {fit:?}"
            );
            assert!((fit.pivot_offset_mm - offset.abs()).abs() < 0.1, "{fit:?}");
            assert!(wrap_deg(fit.angle_deg - 30.0).abs() < 0.2, "{fit:?}");
        }
    }

    /// A needle 0.6 mm wide at `angle` and its shadow, as dark as `shadow` of the needle's
    /// contrast, 0.6 mm wide and centred 0.9 mm to its clockwise side.
    fn needle_with_shadow(angle: f64, shadow: f32) -> PolarImage {
        let radii = (0..24).map(|i| 14.0 + i as f64 * 1.0).collect();
        face_about(angle, radii, |_, along, across| {
            if along > 0.0 && across.abs() < 0.3 {
                0.1
            } else if along > 0.0 && (across - 0.9).abs() < 0.3 {
                0.9 - 0.8 * shadow
            } else {
                0.9
            }
        })
    }

    #[test]
    fn a_fainter_shadow_beside_the_needle_does_not_turn_its_axis() {
        // The coarse ray a little off the needle, so the strip takes in more of the shadow
        // at one end than at the other.
        for (angle, coarse_off) in [(10.0, 0.4), (130.0, -0.4), (250.0, 0.3)] {
            for shadow in [0.3, 0.45] {
                let polar = needle_with_shadow(angle, shadow);
                let like = likeness(&polar, PointerContrast::Dark, 6.0);
                let depth = depths(&polar, PointerContrast::Dark, 6.0);
                let fit = fit_axis(&polar, &like, &depth, angle + coarse_off, 1.0, 0.3).unwrap();
                let err = wrap_deg(fit.angle_deg - angle).abs();
                assert!(
                    err < 0.05,
                    "{angle}, shadow {shadow}: axis off by {err:.3} deg"
                );
            }
        }
    }

    #[test]
    fn a_deep_shadow_apart_from_the_needle_does_not_turn_its_axis() {
        // A sharp shadow under direct sun, above half the needle's contrast: it stands
        // above the depth cut, but a strip of face separates it from the needle.
        for (angle, coarse_off) in [(10.0, 0.4), (130.0, -0.4), (250.0, 0.3)] {
            let polar = needle_with_shadow(angle, 0.75);
            let like = likeness(&polar, PointerContrast::Dark, 6.0);
            let depth = depths(&polar, PointerContrast::Dark, 6.0);
            let fit = fit_axis(&polar, &like, &depth, angle + coarse_off, 1.0, 0.3).unwrap();
            let err = wrap_deg(fit.angle_deg - angle).abs();
            assert!(err < 0.05, "{angle}: axis off by {err:.3} deg");
        }
    }

    /// A needle 0.6 mm wide at `angle` that runs out of the sun into the bezel's shadow at
    /// 28 mm: where the sun reaches the face, the needle's own shadow touches it on its
    /// clockwise side (0.5 mm wide, deeper than half the needle's contrast, so one dark
    /// band with it); in the bezel's shadow the face is darker and the needle casts none.
    fn needle_into_the_bezels_shadow(angle: f64) -> PolarImage {
        let radii = (0..24).map(|i| 14.0 + i as f64 * 1.0).collect();
        face_about(angle, radii, |r, along, across| {
            let lit = r <= 28.0;
            if along > 0.0 && across.abs() < 0.3 {
                0.1
            } else if lit && along > 0.0 && (0.3..0.8).contains(&across) {
                0.4
            } else if lit {
                0.9
            } else {
                0.35
            }
        })
    }

    #[test]
    fn a_shadow_on_part_of_the_needle_does_not_turn_its_axis() {
        for (angle, coarse_off) in [(10.0, 0.4), (130.0, -0.4), (250.0, 0.3)] {
            let polar = needle_into_the_bezels_shadow(angle);
            let like = likeness(&polar, PointerContrast::Dark, 6.0);
            let depth = depths(&polar, PointerContrast::Dark, 6.0);
            let fit = fit_axis(&polar, &like, &depth, angle + coarse_off, 1.0, 0.3).unwrap();
            let err = wrap_deg(fit.angle_deg - angle).abs();
            assert!(err < 0.05, "{angle}: axis off by {err:.3} deg");
        }
    }

    #[test]
    fn rows_split_by_light_only_when_it_differs() {
        let even = [0.8f32, 0.82, 0.79, 0.81, 0.8, 0.78, 0.83, 0.8, 0.8, 0.79];
        assert!(lighting_groups(&even).iter().all(|&g| g == 0));
        let mut split = vec![0.85f32; 8];
        split.extend([0.3f32; 6]);
        split.push(f32::NAN);
        let g = lighting_groups(&split);
        assert_eq!(&g[..8], &[1; 8], "the sunlit rows");
        assert_eq!(
            &g[8..],
            &[0; 7],
            "the shaded rows, and the row without light"
        );
        // Too few rows to tell.
        assert!(lighting_groups(&split[4..10]).iter().all(|&g| g == 0));
    }

    #[test]
    fn a_broad_shadow_is_not_a_pointer() {
        // A shadow 60 deg wide and a thin pointer elsewhere: the top-hat keeps the pointer.
        let mut polar = synthetic(200.0, 1.5);
        let PolarSamples::Rgb(samples) = &mut polar.samples else {
            unreachable!("sampled in colour")
        };
        for (i, s) in samples.iter_mut().enumerate() {
            let a = (i % 720) as f64 * 0.5;
            if (30.0..90.0).contains(&a) {
                *s = s.map(|p| p.map(|v| v * 0.4));
            }
        }
        let like = likeness(&polar, PointerContrast::Dark, 6.0);
        let scores = column_scores(&like, polar.rows(), polar.columns, 0.3);
        let best = peaks(&scores, 10, true, 1);
        assert!(wrap_deg(polar.angle_deg(best[0].0) - 200.0).abs() < 1.0);
    }

    #[test]
    fn wrap_is_symmetric() {
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(-190.0), 170.0);
        assert_eq!(wrap_deg(180.0), 180.0);
    }
}

/// A wide coloured pointer (a water meter's wedge or teardrop) found as a blob.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlobAxis {
    /// Direction from the blob's pivot end to its tip, degrees (project convention).
    pub angle_deg: f64,
    /// Direction from the pointer's own pivot to the centroid of the tip, degrees: the
    /// pivot is the origin moved sideways onto the centre line of the pointer's hub end
    /// (see [`HUB_REACH`]).
    pub tip_angle_deg: f64,
    /// How far sideways the pointer's hub end sits from the origin, millimetres (positive:
    /// clockwise of the tip direction, seen facing the dial).
    pub hub_offset_mm: f64,
    /// Standard error of the direction, degrees.
    pub angle_sigma_deg: f64,
    /// Blob area, square millimetres.
    pub area_mm2: f64,
    /// Elongation: major over minor standard deviation.
    pub elongation: f64,
    /// How far the blob reaches from the pivot toward the tip, millimetres (its 98th
    /// percentile along the axis).
    pub tip_reach_mm: f64,
}

/// Otsu's threshold of values in `[0, 1]`: the cut that maximises the between-class
/// variance of a 64-bin histogram; 0.5 for fewer than two distinct values.
pub fn otsu_threshold(values: &[f32]) -> f32 {
    const BINS: usize = 64;
    let mut histogram = [0usize; BINS];
    for &v in values {
        histogram[((v.clamp(0.0, 1.0) * BINS as f32) as usize).min(BINS - 1)] += 1;
    }
    let total = values.len() as f64;
    let centre = |i: usize| (i as f64 + 0.5) / BINS as f64;
    let sum_all: f64 = histogram
        .iter()
        .enumerate()
        .map(|(i, &n)| n as f64 * centre(i))
        .sum();
    let (mut below, mut sum_below) = (0.0f64, 0.0f64);
    let mut best: Option<(f64, usize)> = None;
    for (i, &n) in histogram.iter().enumerate().take(BINS - 1) {
        below += n as f64;
        sum_below += n as f64 * centre(i);
        let above = total - below;
        if below == 0.0 || above == 0.0 {
            continue;
        }
        let (m0, m1) = (sum_below / below, (sum_all - sum_below) / above);
        let between = below * above * (m0 - m1).powi(2);
        if best.is_none_or(|(b, _)| between > b) {
            best = Some((between, i));
        }
    }
    best.map(|(_, i)| (i + 1) as f32 / BINS as f32)
        .unwrap_or(0.5)
}

/// The part of a wide pointer, out to this share of its reach from the origin, whose
/// sideways centre is taken as the pointer's own pivot. The pointer rides above the face, so
/// seen at an angle it is shifted against the printed ring from which the origin comes
/// (water-meter sub-dials: a 14 mm dial, the pointer about 1 mm up; at 20 degrees off axis
/// the shift is about 5 % of the radius, several degrees at the tip). The hub end is
/// symmetric about the pointer's axis, so its sideways centre moves the pivot toward the
/// pointer's. 0.45 was chosen on half of the real water-meter crops (even sequence numbers;
/// MAE of the tip direction 0.068 dial units uncorrected, 0.063 / 0.060 / 0.061 / 0.070
/// at 0.35 / 0.45 / 0.5 / 0.6) and checked on the other half (0.072 -> 0.065).
pub const HUB_REACH: f64 = 0.45;

/// Which end of a wide pointer's blob is its tip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TipEnd {
    /// The narrower end: needles, wedges and teardrops, whose round hub is wider than the
    /// point, and pointers with a heavy counterweight.
    Narrower,
    /// The wider end: blades that flare from a slim root to a broad point.
    Wider,
}

/// The axis of a wide pointer from the pointer-like samples of a grid over the dial:
/// `points` are `(x_mm, y_mm, likeness)`. The principal axis of the blob passes through
/// pivot and tip whatever the pivot's estimate; the tip is the end that `tip` names
/// (widths measured from the pivot, the origin of `points`) or, when both ends are about
/// as wide, the end of the long tail, since a wedge's or teardrop's mass gathers at the
/// pivot end.
pub fn blob_axis(
    points: &[(f64, f64, f32)],
    min_likeness: f32,
    cell_mm2: f64,
    tip: TipEnd,
) -> Option<BlobAxis> {
    let kept: Vec<(f64, f64, f64)> = points
        .iter()
        .filter(|p| p.2 >= min_likeness)
        .map(|&(x, y, w)| (x, y, w as f64))
        .collect();
    if kept.len() < 12 {
        return None;
    }
    let sw: f64 = kept.iter().map(|p| p.2).sum();
    let mx = kept.iter().map(|p| p.0 * p.2).sum::<f64>() / sw;
    let my = kept.iter().map(|p| p.1 * p.2).sum::<f64>() / sw;
    let (mut cxx, mut cxy, mut cyy) = (0.0, 0.0, 0.0);
    for &(x, y, w) in &kept {
        cxx += w * (x - mx) * (x - mx);
        cxy += w * (x - mx) * (y - my);
        cyy += w * (y - my) * (y - my);
    }
    let (cxx, cxy, cyy) = (cxx / sw, cxy / sw, cyy / sw);
    let theta = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
    let (dx, dy) = (theta.cos(), theta.sin());
    let tr = cxx + cyy;
    let det = cxx * cyy - cxy * cxy;
    let disc = (tr * tr / 4.0 - det).max(0.0).sqrt();
    let (l1, l2) = (tr / 2.0 + disc, (tr / 2.0 - disc).max(1e-12));
    // Third moment along the axis: positive means the long tail (the tip) lies at +axis.
    let skew: f64 = kept
        .iter()
        .map(|&(x, y, w)| w * ((x - mx) * dx + (y - my) * dy).powi(3))
        .sum::<f64>()
        / sw;
    // Ends are measured from the pivot (the origin); when both are about as wide, the tip
    // is the end of the long tail.
    let along_across: Vec<(f64, f64)> = kept
        .iter()
        .map(|&(x, y, _)| (x * dx + y * dy, (x * -dy + y * dx).abs()))
        .collect();
    let mut t: Vec<f64> = along_across.iter().map(|p| p.0).collect();
    t.sort_by(|a, b| a.total_cmp(b));
    let lo = -t[(t.len() as f64 * 0.02) as usize];
    let hi = t[((t.len() as f64 * 0.98) as usize).min(t.len() - 1)];
    let end_width = |forward: bool| -> Option<f64> {
        let w: Vec<f64> = along_across
            .iter()
            .filter(|p| {
                if forward {
                    p.0 >= 0.6 * hi && hi > 0.0
                } else {
                    p.0 <= -0.6 * lo && lo > 0.0
                }
            })
            .map(|p| p.1)
            .collect();
        (w.len() >= 3).then(|| w.iter().sum::<f64>() / w.len() as f64)
    };
    let forward = match (end_width(true), end_width(false)) {
        (Some(f), Some(b)) if f < b * 0.9 => tip == TipEnd::Narrower,
        (Some(f), Some(b)) if b < f * 0.9 => tip == TipEnd::Wider,
        (Some(_), None) => true,
        (None, Some(_)) => false,
        _ => skew >= 0.0,
    };
    let (dx, dy) = if forward { (dx, dy) } else { (-dx, -dy) };
    let n = kept.len() as f64;
    // The tip: the outermost samples along the axis, as seen from the pivot.
    let reach = if forward { hi } else { lo };
    let tip: Vec<(f64, f64)> = kept
        .iter()
        .filter(|&&(x, y, _)| x * dx + y * dy >= 0.8 * reach)
        .map(|&(x, y, _)| (x, y))
        .collect();
    let (tip_angle_deg, hub_offset_mm) = if tip.is_empty() {
        (f64::NAN, 0.0)
    } else {
        let tx = tip.iter().map(|p| p.0).sum::<f64>() / tip.len() as f64;
        let ty = tip.iter().map(|p| p.1).sum::<f64>() / tip.len() as f64;
        // Sideways (clockwise of the tip) centre of the hub end, likeness-weighted.
        let length = tx.hypot(ty).max(1e-9);
        let (nx, ny) = (-ty / length, tx / length);
        // The hub end is taken around the origin, which cuts a shifted hub unevenly and
        // so corrects only part of the shift (a damped estimate). Centring the region again
        // on the pivot found did worse on the real crops (the half used for `HUB_REACH`: MAE
        // 0.062 / 0.064 / 0.066 dial units after one / two / three passes): there the shift is smaller than the
        // unevenness of the hub ends.
        let (mut sum, mut weight) = (0.0, 0.0);
        for &(x, y, w) in &kept {
            if x.hypot(y) < HUB_REACH * reach {
                sum += w * (x * nx + y * ny);
                weight += w;
            }
        }
        let offset = if weight > 0.0 { sum / weight } else { 0.0 };
        let (px, py) = (offset * nx, offset * ny);
        ((tx - px).atan2(-(ty - py)).to_degrees(), offset)
    };
    // Axis direction error of a scatter: about sqrt(l2 / l1 / n) radians.
    let sigma = (l2 / l1 / n).sqrt().to_degrees();
    Some(BlobAxis {
        angle_deg: dx.atan2(-dy).to_degrees(),
        tip_angle_deg,
        hub_offset_mm,
        angle_sigma_deg: sigma,
        area_mm2: n * cell_mm2,
        elongation: (l1 / l2).sqrt(),
        tip_reach_mm: reach,
    })
}

#[cfg(test)]
mod blob_tests {
    use super::*;

    /// A 16 mm square grid of 0.1 mm cells about the pivot: likeness 1 on a round hub of
    /// `hub_r` mm and where `blade(along, across)` holds for a pointer at `angle_deg`.
    fn pointer_points(
        angle_deg: f64,
        hub_r: f64,
        blade: impl Fn(f64, f64) -> bool,
    ) -> Vec<(f64, f64, f32)> {
        let a = angle_deg.to_radians();
        let (ux, uy) = (a.sin(), -a.cos());
        let mut pts = Vec::new();
        for i in -80..80 {
            for j in -80..80 {
                let (x, y) = (i as f64 * 0.1, j as f64 * 0.1);
                let along = x * ux + y * uy;
                let across = (x * -uy + y * ux).abs();
                let inside = blade(along, across) || x.hypot(y) < hub_r;
                pts.push((x, y, if inside { 1.0 } else { 0.0 }));
            }
        }
        pts
    }

    #[test]
    fn a_wedge_points_at_its_narrow_end() {
        for angle in [10.0f64, 100.0, 200.0, 300.0] {
            // Wide (1.8 mm) at the pivot, a point at 5 mm.
            let pts = pointer_points(angle, 1.5, |along, across| {
                (0.0..5.0).contains(&along) && across < 1.8 * (1.0 - along / 5.0)
            });
            let b = blob_axis(&pts, 0.5, 0.01, TipEnd::Narrower).unwrap();
            assert!(
                wrap_deg(b.angle_deg - angle).abs() < 1.0,
                "{angle}: {}",
                b.angle_deg
            );
        }
    }

    /// A blade slim at the hub and broad at its blunt point points at its wide end when
    /// told so, and the other way when not.
    #[test]
    fn a_flared_blade_points_at_its_wide_end() {
        for angle in [10.0f64, 100.0, 200.0, 300.0] {
            // 0.6 mm wide at the pivot, 1.8 mm at 6 mm out.
            let pts = pointer_points(angle, 0.6, |along, across| {
                (0.0..6.0).contains(&along) && across < 0.3 + 0.2 * along
            });
            let wide = blob_axis(&pts, 0.5, 0.01, TipEnd::Wider).unwrap();
            assert!(
                wrap_deg(wide.angle_deg - angle).abs() < 1.0,
                "{angle}: {}",
                wide.angle_deg
            );
            let narrow = blob_axis(&pts, 0.5, 0.01, TipEnd::Narrower).unwrap();
            assert!(
                wrap_deg(narrow.angle_deg - angle - 180.0).abs() < 1.0,
                "{angle}: {}",
                narrow.angle_deg
            );
        }
    }

    /// A pointer riding above the face, seen at an angle, sits beside the printed ring's
    /// centre (the origin): the tip direction is taken from the pointer's own hub end.
    #[test]
    fn the_tip_direction_starts_from_the_pointers_own_pivot() {
        for angle in [30.0f64, 140.0, 250.0] {
            let a = angle.to_radians();
            let (ux, uy) = (a.sin(), -a.cos());
            // Sideways (clockwise of the pointer) by 0.6 mm.
            let (px, py) = (0.6 * -uy, 0.6 * ux);
            let mut pts = Vec::new();
            for i in -80..80 {
                for j in -80..80 {
                    let (x, y) = (i as f64 * 0.1 - px, j as f64 * 0.1 - py);
                    let along = x * ux + y * uy;
                    let across = (x * -uy + y * ux).abs();
                    let inside = (0.0..5.0).contains(&along) && across < 1.8 * (1.0 - along / 5.0);
                    let hub = x.hypot(y) < 1.5;
                    pts.push((x + px, y + py, if inside || hub { 1.0 } else { 0.0 }));
                }
            }
            let b = blob_axis(&pts, 0.5, 0.01, TipEnd::Narrower).unwrap();
            // From the origin, the tip (its centroid about 4.5 mm out) is 7-8 degrees off;
            // one pass about the origin takes away more than half of that.
            let seen_from_origin = (px + 4.5 * ux).atan2(-(py + 4.5 * uy)).to_degrees();
            let uncorrected = wrap_deg(seen_from_origin - angle).abs();
            let error = wrap_deg(b.tip_angle_deg - angle).abs();
            assert!(uncorrected > 6.0, "{angle}: {uncorrected}");
            assert!(
                error < 0.5 * uncorrected,
                "{angle}: tip direction {}",
                b.tip_angle_deg
            );
            assert!(
                (0.25..0.65).contains(&b.hub_offset_mm),
                "offset {}",
                b.hub_offset_mm
            );
        }
    }
}
