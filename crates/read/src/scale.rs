//! From pointer angle to value, through the scale lines actually seen (the paper's last
//! step): the tick band is unwrapped, binarised, thinned, and each tick located by its
//! column of skeleton pixels. The pointer's value is then interpolated between the ticks
//! seen on either side of it, which absorbs small errors of the homography or pivot that a
//! purely geometric value-from-angle would carry.

use gaugebot_gauge::GaugeSpec;

use crate::pointer::{PointerContrast, likeness, wrap_deg};
use crate::polar::PolarImage;
use crate::thin::{BinaryImage, zhang_suen};

/// Ticks found in the unwrapped tick band.
#[derive(Debug, Clone, PartialEq)]
pub struct TickFit {
    /// Angles of the detected ticks, degrees, sorted.
    pub detected_deg: Vec<f64>,
    /// `(expected, detected)` angle pairs matched to the spec's minor ticks.
    pub matched: Vec<(f64, f64)>,
}

/// Locates tick marks in `polar`, which samples the tick band: columns where most of the
/// band is tick-like form a tick; its position is the mean column of its Zhang-Suen
/// skeleton (thinning shortens a stroke by about its width at the ends, so the skeleton
/// places the tick but the binary image decides that there is one).
pub fn detect_ticks(
    polar: &PolarImage,
    contrast: PointerContrast,
    background_deg: f64,
) -> Vec<f64> {
    let binary = tick_pixels(polar, contrast, background_deg);
    let skeleton = zhang_suen(&binary).column_counts();
    let mut ticks = Vec::new();
    for (start, c) in tick_runs(&binary, polar.rows()) {
        let (mut weight, mut sum) = (0.0, 0.0);
        for (col, &n) in skeleton.iter().enumerate().take(c).skip(start) {
            weight += n as f64;
            sum += n as f64 * col as f64;
        }
        let centre = if weight > 0.0 {
            sum / weight
        } else {
            (start + c - 1) as f64 / 2.0
        };
        // Column k samples the angle at its own position.
        ticks.push(polar.angle_deg(centre));
    }
    ticks
}

/// How many ticks [`detect_ticks`] would find in `polar`, without placing them (no
/// thinning): for comparing bands.
pub fn count_ticks(polar: &PolarImage, contrast: PointerContrast, background_deg: f64) -> usize {
    tick_runs(&tick_pixels(polar, contrast, background_deg), polar.rows()).len()
}

fn tick_pixels(polar: &PolarImage, contrast: PointerContrast, background_deg: f64) -> BinaryImage {
    let like = likeness(polar, contrast, background_deg);
    BinaryImage {
        width: polar.columns,
        height: polar.rows(),
        pixels: like.iter().map(|&v| v > 0.45).collect(),
    }
}

/// Column runs `[start, end)` where most of the band is tick-like, narrow enough to be a
/// tick (a long run is an arc or band).
fn tick_runs(binary: &BinaryImage, rows: usize) -> Vec<(usize, usize)> {
    let counts = binary.column_counts();
    let need = (rows as f64 * 0.6).ceil() as usize;
    let mut runs = Vec::new();
    let mut c = 0;
    while c < counts.len() {
        if counts[c] < need {
            c += 1;
            continue;
        }
        let start = c;
        while c < counts.len() && counts[c] >= need {
            c += 1;
        }
        if c - start <= 12 {
            runs.push((start, c));
        }
    }
    runs
}

/// Matches detected ticks to the spec's minor ticks: each expected tick takes the nearest
/// detected one within `tolerance` of a division.
pub fn match_ticks(spec: &GaugeSpec, detected: &[f64], tolerance: f64) -> TickFit {
    let mut matched = Vec::new();
    for v in spec.minor_tick_values() {
        let Some(expected) = spec.angle_from_value(v) else {
            continue;
        };
        let step = division_deg(spec, v);
        if let Some(&d) = detected.iter().min_by(|a, b| {
            wrap_deg(**a - expected)
                .abs()
                .total_cmp(&wrap_deg(**b - expected).abs())
        }) && wrap_deg(d - expected).abs() <= tolerance * step
        {
            matched.push((expected, expected + wrap_deg(d - expected)));
        }
    }
    TickFit {
        detected_deg: detected.to_vec(),
        matched,
    }
}

/// Angle of one minor division near value `v`, degrees (positive).
fn division_deg(spec: &GaugeSpec, v: f64) -> f64 {
    let d = spec.scale.minor_division;
    let lo = spec.angle_from_value((v - d).max(spec.scale.min));
    let hi = spec.angle_from_value((v + d).min(spec.scale.max));
    match (lo, hi) {
        (Some(a), Some(b)) => ((b - a).abs()
            / if v - d < spec.scale.min || v + d > spec.scale.max {
                1.0
            } else {
                2.0
            })
        .max(1e-6),
        _ => spec.sweep_deg() / ((spec.scale.max - spec.scale.min) / d),
    }
}

/// The pointer's angle in the scale's own terms: corrected by the ticks seen near it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaleCorrection {
    /// Angle on the spec's scale equivalent to the pointer's, degrees.
    pub scale_angle_deg: f64,
    /// Ticks used for the correction.
    pub ticks_used: usize,
    /// RMS residual of the ticks about the local fit, degrees.
    pub residual_deg: f64,
}

/// Corrects `pointer_deg` with the matched ticks within `window_divisions` of it: a local
/// fit `detected = a + b * expected` (only an offset when the ticks are on one side), then
/// the pointer's expected-equivalent angle. Ticks under the pointer itself (within
/// `pointer_halfwidth_deg`) are skipped, since the pointer hides or mimics them.
pub fn correct_with_ticks(
    spec: &GaugeSpec,
    fit: &TickFit,
    pointer_deg: f64,
    pointer_halfwidth_deg: f64,
    window_divisions: f64,
) -> ScaleCorrection {
    let step = spec.sweep_deg() / ((spec.scale.max - spec.scale.min) / spec.scale.minor_division);
    let near: Vec<(f64, f64)> = fit
        .matched
        .iter()
        .copied()
        .filter(|&(e, d)| {
            let off = wrap_deg(d - pointer_deg).abs();
            off > pointer_halfwidth_deg
                && wrap_deg(e - pointer_deg).abs() <= window_divisions * step
        })
        .collect();
    let uncorrected = ScaleCorrection {
        scale_angle_deg: pointer_deg,
        ticks_used: 0,
        residual_deg: 0.0,
    };
    if near.is_empty() {
        return uncorrected;
    }
    // Expected and detected relative to the pointer, so wrap-around does not matter.
    let e: Vec<f64> = near.iter().map(|p| wrap_deg(p.0 - pointer_deg)).collect();
    let d: Vec<f64> = near.iter().map(|p| wrap_deg(p.1 - pointer_deg)).collect();
    let n = e.len() as f64;
    let both_sides = e.iter().any(|&x| x < 0.0) && e.iter().any(|&x| x > 0.0);
    let (a, b) = if both_sides && near.len() >= 3 {
        let me = e.iter().sum::<f64>() / n;
        let md = d.iter().sum::<f64>() / n;
        let see: f64 = e.iter().map(|x| (x - me).powi(2)).sum();
        let sed: f64 = e.iter().zip(&d).map(|(x, y)| (x - me) * (y - md)).sum();
        let b = if see > 1e-9 {
            (sed / see).clamp(0.8, 1.25)
        } else {
            1.0
        };
        (md - b * me, b)
    } else {
        let offset = d.iter().zip(&e).map(|(y, x)| y - x).sum::<f64>() / n;
        (offset, 1.0)
    };
    let residual = (e
        .iter()
        .zip(&d)
        .map(|(x, y)| (y - (a + b * x)).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    // The pointer sits at 0 in these relative terms: detected 0 = a + b * expected.
    ScaleCorrection {
        scale_angle_deg: pointer_deg + (0.0 - a) / b,
        ticks_used: near.len(),
        residual_deg: residual,
    }
}

/// The turn of the printed scale against the spec's, found from all the ticks seen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaleRoll {
    /// Detected ticks lie this far clockwise of the spec's angles, degrees.
    pub roll_deg: f64,
    /// Standard deviation of `roll_deg` from the matched ticks' scatter, degrees.
    pub sigma_deg: f64,
    /// The spec's minor ticks matched at that turn.
    pub matched: usize,
}

/// The turn within `max_roll_deg` either way that best brings the spec's minor ticks onto
/// the `minor` ticks detected and its major ticks onto the `major` ones (ticks detected
/// reaching as far as a major tick's length), each within a fifth of a division, refined
/// by the mean offset of the minor ticks matched. A scale is periodic: turned by a whole
/// division it still matches all but an end tick, and only its major ticks tell the two
/// turns apart. `None` unless the best turn matches at least `min_share` of the spec's
/// minor ticks and every turn a third of a division or more away scores at most
/// `UNIQUE_SHARE` of it.
pub fn scale_roll(
    spec: &GaugeSpec,
    minor: &[f64],
    major: &[f64],
    max_roll_deg: f64,
    min_share: f64,
) -> Option<ScaleRoll> {
    let angles = |values: Vec<f64>| -> Vec<f64> {
        values
            .iter()
            .filter_map(|&v| spec.angle_from_value(v))
            .collect()
    };
    let expected = angles(spec.minor_tick_values());
    let expected_major = angles(spec.major_tick_values());
    if expected.len() < 3 || minor.is_empty() {
        return None;
    }
    let step = spec.sweep_deg() / (expected.len() - 1).max(1) as f64;
    let tolerance = step * 0.2;
    let nearest = |detected: &[f64], a: f64| {
        detected
            .iter()
            .map(|&d| wrap_deg(d - a))
            .min_by(|x, y| x.abs().total_cmp(&y.abs()))
            .unwrap_or(f64::INFINITY)
    };
    let matches = |expected: &[f64], detected: &[f64], roll: f64| {
        expected
            .iter()
            .filter(|&&e| nearest(detected, e + roll).abs() <= tolerance)
            .count()
    };
    // Each tick counts by how near its detected one is (1 on it, 0 at the tolerance), so
    // the score peaks at the turn rather than holding level across the tolerance.
    let closeness = |expected: &[f64], detected: &[f64], roll: f64| {
        expected
            .iter()
            .map(|&e| (1.0 - nearest(detected, e + roll).abs() / tolerance).max(0.0))
            .sum::<f64>()
    };
    let trial = (tolerance / 4.0).max(0.02);
    let n = (max_roll_deg / trial).ceil() as i64;
    // (turn, score)
    let scores: Vec<(f64, f64)> = (-n..=n)
        .map(|i| {
            let roll = i as f64 * trial;
            let score = closeness(&expected, minor, roll)
                + MAJOR_WEIGHT * closeness(&expected_major, major, roll);
            (roll, score)
        })
        .collect();
    let &(best_roll, best) = scores.iter().max_by(|a, b| a.1.total_cmp(&b.1))?;
    if (matches(&expected, minor, best_roll) as f64) < min_share * expected.len() as f64 {
        return None;
    }
    let rival = scores
        .iter()
        .filter(|c| (c.0 - best_roll).abs() >= step / 3.0)
        .map(|c| c.1)
        .fold(0.0, f64::max);
    if rival > UNIQUE_SHARE * best {
        return None;
    }
    let offsets: Vec<f64> = expected
        .iter()
        .map(|&e| nearest(minor, e + best_roll) + best_roll)
        .filter(|o| (o - best_roll).abs() <= tolerance)
        .collect();
    let m = offsets.len() as f64;
    let mean = offsets.iter().sum::<f64>() / m;
    let spread = (offsets.iter().map(|o| (o - mean).powi(2)).sum::<f64>() / m).sqrt();
    Some(ScaleRoll {
        roll_deg: mean,
        sigma_deg: spread / m.sqrt(),
        matched: offsets.len(),
    })
}

/// Weight of a matched major tick against a minor one in [`scale_roll`].
const MAJOR_WEIGHT: f64 = 3.0;

/// A rival turn of the scale may match at most this share of the best one's ticks.
const UNIQUE_SHARE: f64 = 0.85;

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> GaugeSpec {
        gaugebot_gauge::builtin("paper-type3").unwrap()
    }

    #[test]
    fn a_rotated_scale_is_corrected_by_its_ticks() {
        let spec = spec();
        // Every tick seen 0.8 deg clockwise of where the spec puts it (a small rotation).
        let detected: Vec<f64> = spec
            .minor_tick_values()
            .iter()
            .map(|&v| spec.angle_from_value(v).unwrap() + 0.8)
            .collect();
        let fit = match_ticks(&spec, &detected, 0.4);
        assert_eq!(fit.matched.len(), 51);
        let true_value = 4.3;
        let pointer = spec.angle_from_value(true_value).unwrap() + 0.8;
        let c = correct_with_ticks(&spec, &fit, pointer, 0.5, 3.0);
        let v = spec.value_from_angle(c.scale_angle_deg).unwrap();
        assert!((v - true_value).abs() < 1e-9, "{v}");
        assert!(c.ticks_used >= 4);
    }

    #[test]
    fn the_scale_turn_is_found_from_its_ticks_among_stray_marks() {
        let spec = spec();
        let seen = |values: Vec<f64>| -> Vec<f64> {
            values
                .iter()
                .enumerate()
                // A third of the ticks hidden, the rest seen 2.3 deg clockwise with jitter.
                .filter(|(i, _)| i % 3 != 1)
                .map(|(i, &v)| {
                    spec.angle_from_value(v).unwrap() + 2.3 + 0.05 * ((i % 5) as f64 - 2.0)
                })
                .collect()
        };
        let mut minor = seen(spec.minor_tick_values());
        let major = seen(spec.major_tick_values());
        // Numerals and a label's strokes taken for ticks.
        minor.extend([-150.0, -100.3, 12.7, 33.1, 170.0]);
        let roll = scale_roll(&spec, &minor, &major, 5.0, 0.3).expect("a turn");
        assert!((roll.roll_deg - 2.3).abs() < 0.1, "{roll:?}");
        assert!(roll.matched >= 30, "{roll:?}");
        assert!(roll.sigma_deg < 0.05, "{roll:?}");
    }

    #[test]
    fn a_scale_of_identical_divisions_all_round_has_no_turn() {
        // (A major tick every sixth division, none of them seen long.)
        // Ticks every 10 deg all the way round: any turn by a division fits as well.
        let mut spec = spec();
        spec.scale.min = 0.0;
        spec.scale.max = 36.0;
        spec.scale.min_angle_deg = Some(-180.0);
        spec.scale.max_angle_deg = Some(180.0);
        spec.scale.minor_division = 1.0;
        spec.scale.major_division = 6.0;
        spec.scale.points.clear();
        let detected: Vec<f64> = (0..36).map(|i| -180.0 + 10.0 * i as f64 + 1.0).collect();
        assert_eq!(scale_roll(&spec, &detected, &[], 15.0, 0.3), None);
        // Within a third of a division the turn is unique again.
        let roll = scale_roll(&spec, &detected, &[], 3.0, 0.3).expect("a turn");
        assert!((roll.roll_deg - 1.0).abs() < 1e-9, "{roll:?}");
    }

    #[test]
    fn no_ticks_means_no_correction() {
        let spec = spec();
        let fit = match_ticks(&spec, &[], 0.4);
        let c = correct_with_ticks(&spec, &fit, 12.0, 0.5, 3.0);
        assert_eq!(c.scale_angle_deg, 12.0);
        assert_eq!(c.ticks_used, 0);
    }
}
