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
/// places the tick but the binary image decides that there is one). A run of tick-like
/// columns wider than `max_width_deg` is an arc or a band, not a tick.
pub fn detect_ticks(
    polar: &PolarImage,
    contrast: PointerContrast,
    background_deg: f64,
    max_width_deg: f64,
) -> Vec<f64> {
    detect_ticks_by(
        polar,
        contrast,
        background_deg,
        max_width_deg,
        TickThreshold::Fixed,
    )
}

/// How sure a sample must be of being a tick's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickThreshold {
    /// A likeness of 0.45, as the template's rectified view is read.
    Fixed,
    /// Down to a quarter of the band's strongest marks where the face is clean enough
    /// (`faint_tick_likeness`): thin minor ticks, blurred to a fraction of their
    /// contrast, in a view read without a template.
    Faint,
}

/// [`detect_ticks`] with the tick samples told by `threshold`.
pub fn detect_ticks_by(
    polar: &PolarImage,
    contrast: PointerContrast,
    background_deg: f64,
    max_width_deg: f64,
    threshold: TickThreshold,
) -> Vec<f64> {
    TickLikeness::new(polar.clone(), contrast, background_deg).detect(max_width_deg, threshold)
}

/// How many ticks [`detect_ticks`] would find in `polar`, without placing them (no
/// thinning): for comparing bands.
pub fn count_ticks(
    polar: &PolarImage,
    contrast: PointerContrast,
    background_deg: f64,
    max_width_deg: f64,
    threshold: TickThreshold,
) -> usize {
    TickLikeness::new(polar.clone(), contrast, background_deg).count(max_width_deg, threshold)
}

/// A tick band's samples and how tick-like each is, measured once to be read at either
/// [`TickThreshold`].
pub struct TickLikeness {
    polar: PolarImage,
    contrast: PointerContrast,
    like: Vec<f32>,
    /// [`faint_tick_likeness`] of `like`, once asked for.
    faint: std::cell::OnceCell<f32>,
}

impl TickLikeness {
    /// The likeness of `polar`'s samples to ticks of `contrast` against the face within
    /// `background_deg`.
    pub fn new(polar: PolarImage, contrast: PointerContrast, background_deg: f64) -> Self {
        let like = likeness(&polar, contrast, background_deg);
        TickLikeness {
            polar,
            contrast,
            like,
            faint: std::cell::OnceCell::new(),
        }
    }

    /// The ticks' angles ([`detect_ticks`]).
    pub fn detect(&self, max_width_deg: f64, threshold: TickThreshold) -> Vec<f64> {
        let polar = &self.polar;
        let binary = self.pixels(threshold);
        let skeleton = zhang_suen(&binary).column_counts();
        let mut ticks = Vec::new();
        for (start, c) in tick_runs(&binary, polar.rows(), max_columns(polar, max_width_deg)) {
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

    /// How many ticks [`Self::detect`] would find ([`count_ticks`]).
    pub fn count(&self, max_width_deg: f64, threshold: TickThreshold) -> usize {
        let binary = self.pixels(threshold);
        tick_runs(
            &binary,
            self.polar.rows(),
            max_columns(&self.polar, max_width_deg),
        )
        .len()
    }

    /// The centres of the runs [`Self::count`] counts, degrees: where ticks are, roughly.
    pub fn run_centres(&self, max_width_deg: f64, threshold: TickThreshold) -> Vec<f64> {
        let polar = &self.polar;
        let binary = self.pixels(threshold);
        tick_runs(&binary, polar.rows(), max_columns(polar, max_width_deg))
            .into_iter()
            .map(|(start, end)| polar.angle_deg((start + end - 1) as f64 / 2.0))
            .collect()
    }

    fn pixels(&self, threshold: TickThreshold) -> BinaryImage {
        let min = match (threshold, self.contrast) {
            (TickThreshold::Faint, PointerContrast::Dark | PointerContrast::Light) => {
                *self.faint.get_or_init(|| faint_tick_likeness(&self.like))
            }
            _ => TICK_LIKENESS,
        };
        BinaryImage {
            width: self.polar.columns,
            height: self.polar.rows(),
            pixels: self.like.iter().map(|&v| v > min).collect(),
        }
    }
}

/// How well marks at `detected` fall on the spec's minor ticks at the best turn within
/// `max_roll_deg`: the sum over those ticks of one minus the distance to the nearest mark
/// over `tolerance_deg` (none beyond it). Marks that are not ticks (numerals, the face's
/// grain) do not add to it as the ticks' own count does: for comparing bands.
pub fn tick_agreement(
    spec: &GaugeSpec,
    detected: &[f64],
    max_roll_deg: f64,
    tolerance_deg: f64,
) -> f64 {
    let expected: Vec<f64> = spec
        .minor_tick_values()
        .iter()
        .filter_map(|&v| spec.angle_from_value(v))
        .collect();
    let mut sorted: Vec<f64> = detected.iter().map(|&d| wrap_deg(d)).collect();
    sorted.sort_by(f64::total_cmp);
    let trial = (tolerance_deg / 4.0).max(0.02);
    let n = (max_roll_deg / trial).ceil() as i64;
    (-n..=n)
        .map(|i| {
            let roll = i as f64 * trial;
            expected
                .iter()
                .map(|&e| (1.0 - nearest_wrapped(&sorted, e + roll).abs() / tolerance_deg).max(0.0))
                .sum::<f64>()
        })
        .fold(0.0, f64::max)
}

fn max_columns(polar: &PolarImage, max_width_deg: f64) -> usize {
    (max_width_deg / polar.step_deg).round().max(1.0) as usize
}

/// The likeness a faint tick's sample must pass in a band of `like`: a share of the
/// strongest marks' (the major ticks, numerals), but well above the face's own scatter,
/// and never above [`TICK_LIKENESS`].
fn faint_tick_likeness(like: &[f32]) -> f32 {
    if like.is_empty() {
        return TICK_LIKENESS;
    }
    // Quantiles of values in [0, 1] to a 1023rd: a histogram, not a sort.
    const BINS: usize = 1024;
    let mut counts = [0u32; BINS];
    for &v in like {
        counts[(v.clamp(0.0, 1.0) * (BINS - 1) as f32).round() as usize] += 1;
    }
    let at = |q: f64| {
        let rank = ((like.len() - 1) as f64 * q).round() as u64;
        let mut seen = 0u64;
        for (i, &c) in counts.iter().enumerate() {
            seen += u64::from(c);
            if seen > rank {
                return i as f32 / (BINS - 1) as f32;
            }
        }
        1.0
    };
    let strong = at(FAINT_STRONG_QUANTILE);
    let face = at(0.5);
    (FAINT_TICK_SHARE * strong)
        .max(FAINT_NOISE_FACTOR * face)
        .clamp(FAINT_TICK_FLOOR, TICK_LIKENESS)
}

/// The likeness a tick's sample passes ([`TickThreshold::Fixed`]).
const TICK_LIKENESS: f32 = 0.45;

/// [`faint_tick_likeness`]: the strongest marks are the band's samples at this quantile ...
const FAINT_STRONG_QUANTILE: f64 = 0.99;
/// ... of which a faint tick reaches this share, ...
const FAINT_TICK_SHARE: f32 = 0.25;
/// ... and this many times the face's median, ...
const FAINT_NOISE_FACTOR: f32 = 4.0;
/// ... and at least this.
const FAINT_TICK_FLOOR: f32 = 0.15;

/// Column runs `[start, end)` where most of the band is tick-like, at most `max_columns`
/// wide.
fn tick_runs(binary: &BinaryImage, rows: usize, max_columns: usize) -> Vec<(usize, usize)> {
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
        if c - start <= max_columns {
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
    /// The spec's minor ticks matched at that turn (about the fitted offsets where a
    /// pivot's error was fitted).
    pub matched: usize,
    /// The spec's minor ticks matched at the best constant turn, which `min_share` gates.
    pub matched_constant: usize,
    /// The offsets' terms in `cos t` and `sin t` of a pivot beside the ticks' centre,
    /// degrees, where they were fitted ([`roll_beside_pivot_error`]).
    pub pivot_terms_deg: Option<[f64; 2]>,
    /// On a scale of less than half a turn: the offsets fitted as `roll_deg + stretch_deg *
    /// sin(t - mid)` about the scale's middle `mid`, with their covariance
    /// ([`Stretch`]). The offsets are then those of the ticks as seen about the pivot they
    /// were measured about, a pivot's error included: the pointer is to be taken where it
    /// crosses the ticks' ring, not by its direction.
    pub stretch: Option<Stretch>,
    /// On a scale of half a turn or more: the offsets' terms in `cos 2t` and `sin 2t`
    /// where they were fitted ([`Squeeze`]), which turn the pointer's direction as well.
    pub squeeze: Option<Squeeze>,
}

/// What a face's map squeezed along one axis does to directions: turns one at `t` by
/// `c cos 2t + d sin 2t`, ticks and pointer alike.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Squeeze {
    /// `[c, d]`, degrees.
    pub terms_deg: [f64; 2],
    /// Covariance of (turn, c, d), degrees squared.
    pub covariance: [[f64; 3]; 3],
}

/// The part of a scale's tick offsets that a pivot off along the scale's middle gives
/// (the ticks at one end seen turned one way, at the other the other way): on less than
/// half a turn only that part is told from the turn; the pivot's error across the middle
/// shifts every tick nearly alike, so it joins the turn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stretch {
    /// The term in `sin(t - mid_deg)`, degrees.
    pub stretch_deg: f64,
    /// The scale's middle, spec degrees.
    pub mid_deg: f64,
    /// Covariance of (turn, stretch), degrees squared.
    pub covariance: [[f64; 2]; 2],
}

impl Stretch {
    fn basis(&self, angle_deg: f64) -> f64 {
        wrap_deg(angle_deg - self.mid_deg).to_radians().sin()
    }
}

impl ScaleRoll {
    /// Where the ticks' own centre lies from the pivot they were measured about, face
    /// millimetres (x right, y down), for ticks on a ring of `ring_mm`: seen from a point
    /// `d` beside their centre, a tick at angle `t` shifts by `-(dx cos t + dy sin t) / r`,
    /// so the fitted terms `a cos t + b sin t` put the centre at `(a r, b r)`. `None`
    /// where no pivot's error was fitted.
    pub fn ticks_centre_mm(&self, ring_mm: f64) -> Option<[f64; 2]> {
        self.pivot_terms_deg
            .map(|terms| terms.map(|t| t.to_radians() * ring_mm))
    }

    /// How far clockwise of the spec's angle `angle_deg` its tick is seen, degrees: the
    /// turn, and the stretch where one was fitted.
    pub fn offset_at(&self, angle_deg: f64) -> f64 {
        match &self.stretch {
            Some(s) => self.roll_deg + s.stretch_deg * s.basis(angle_deg),
            None => self.roll_deg,
        }
    }

    /// Standard deviation of [`Self::offset_at`], degrees.
    pub fn sigma_at(&self, angle_deg: f64) -> f64 {
        match &self.stretch {
            Some(s) => {
                let b = s.basis(angle_deg);
                let c = &s.covariance;
                (c[0][0] + 2.0 * b * c[0][1] + b * b * c[1][1])
                    .max(0.0)
                    .sqrt()
            }
            None => self.sigma_deg,
        }
    }

    /// How far clockwise a direction at the spec's `angle_deg` is seen turned: the turn
    /// and a squeeze, not a pivot's error (which moves ticks, not directions).
    pub fn direction_offset_at(&self, angle_deg: f64) -> f64 {
        match &self.squeeze {
            Some(q) => {
                let t = 2.0 * angle_deg.to_radians();
                self.roll_deg + q.terms_deg[0] * t.cos() + q.terms_deg[1] * t.sin()
            }
            None => self.roll_deg,
        }
    }

    /// Standard deviation of [`Self::direction_offset_at`], degrees.
    pub fn direction_sigma_at(&self, angle_deg: f64) -> f64 {
        match &self.squeeze {
            Some(q) => {
                let t = 2.0 * angle_deg.to_radians();
                let x = [1.0, t.cos(), t.sin()];
                let mut v = 0.0;
                for i in 0..3 {
                    for j in 0..3 {
                        v += x[i] * q.covariance[i][j] * x[j];
                    }
                }
                v.max(0.0).sqrt()
            }
            None => self.sigma_deg,
        }
    }

    /// The spec's angle of a direction seen at `seen_deg`.
    pub fn spec_direction(&self, seen_deg: f64) -> f64 {
        let mut a = seen_deg - self.direction_offset_at(seen_deg);
        a = seen_deg - self.direction_offset_at(a);
        seen_deg - self.direction_offset_at(a)
    }

    /// The spec's angle of a mark seen at `seen_deg` about the same pivot as the ticks.
    pub fn spec_angle(&self, seen_deg: f64) -> f64 {
        // The offset varies slowly with the angle: two rounds of `a + offset(a) = seen`.
        let mut a = seen_deg - self.offset_at(seen_deg);
        a = seen_deg - self.offset_at(a);
        seen_deg - self.offset_at(a)
    }
}

/// The turn within `max_roll_deg` either way that best brings the spec's minor ticks onto
/// the `minor` ticks detected and its major ticks onto the `major` ones (ticks detected
/// reaching as far as a major tick's length), each within a fifth of a division (at most
/// [`MAX_TOLERANCE_DEG`]), refined
/// by the mean offset of the minor ticks matched. A scale is periodic: turned by a whole
/// division it still matches all but an end tick, and only its major ticks tell the two
/// turns apart. `None` unless the best turn matches at least `min_share` of the spec's
/// minor ticks, lies inside the search (not at its end) and every turn a third of a
/// division or more away scores at most `UNIQUE_SHARE` of it, or the scale's ends tell the
/// two apart ([`ends_decide`]).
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
    if expected.len() < MIN_ROLL_TICKS || minor.is_empty() {
        return None;
    }
    let sweep_deg = spec.sweep_deg();
    let step = sweep_deg / (expected.len() - 1) as f64;
    let tolerance = (step * 0.2).min(MAX_TOLERANCE_DEG);
    let sorted = |detected: &[f64]| {
        let mut v: Vec<f64> = detected.iter().map(|&d| wrap_deg(d)).collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let (minor, major) = (&sorted(minor)[..], &sorted(major)[..]);
    let nearest = |detected: &[f64], a: f64| nearest_wrapped(detected, a);
    // The scale's middle and each tick's term of a stretch about it, where the scale spans
    // less than half a turn; the stretch sought in steps that move the end ticks by half
    // the tolerance.
    let stretch_mid = (sweep_deg < 180.0 && expected.len() >= 2)
        .then(|| expected[0] + wrap_deg(expected[expected.len() - 1] - expected[0]) / 2.0);
    let basis = |e: f64| stretch_mid.map_or(0.0, |m| wrap_deg(e - m).to_radians().sin());
    let stretches: Vec<f64> = match stretch_mid {
        Some(_) => {
            let end = (sweep_deg / 2.0).to_radians().sin().max(0.1);
            let step = tolerance / 2.0 / end;
            let k = (MAX_STRETCH_DEG / step).ceil() as i64;
            (-k..=k).map(|i| i as f64 * step).collect()
        }
        None => vec![0.0],
    };
    let with_basis =
        |angles: &[f64]| -> Vec<(f64, f64)> { angles.iter().map(|&e| (e, basis(e))).collect() };
    let (minor_terms, major_terms) = (with_basis(&expected), with_basis(&expected_major));
    let matches = |expected: &[(f64, f64)], detected: &[f64], roll: f64, stretch: f64| {
        expected
            .iter()
            .filter(|&&(e, b)| nearest(detected, e + roll + stretch * b).abs() <= tolerance)
            .count()
    };
    // Each tick counts by how near its detected one is (1 on it, 0 at the tolerance), so
    // the score peaks at the turn rather than holding level across the tolerance.
    let closeness = |expected: &[(f64, f64)], detected: &[f64], roll: f64, stretch: f64| {
        expected
            .iter()
            .map(|&(e, b)| {
                (1.0 - nearest(detected, e + roll + stretch * b).abs() / tolerance).max(0.0)
            })
            .sum::<f64>()
    };
    let trial = (tolerance / 4.0).max(0.02);
    let n = (max_roll_deg / trial).ceil() as i64;
    // (turn, score, stretch): the best stretch at each turn.
    let scores: Vec<(f64, f64, f64)> = (-n..=n)
        .map(|i| {
            let roll = i as f64 * trial;
            stretches
                .iter()
                .map(|&stretch| {
                    let score = closeness(&minor_terms, minor, roll, stretch)
                        + MAJOR_WEIGHT * closeness(&major_terms, major, roll, stretch);
                    (roll, score, stretch)
                })
                // The least stretch among equals.
                .fold((roll, f64::NEG_INFINITY, 0.0f64), |a, c| {
                    if c.1 > a.1 || (c.1 == a.1 && c.2.abs() < a.2.abs()) {
                        c
                    } else {
                        a
                    }
                })
        })
        .collect();
    let &(best_roll, best, best_stretch) = scores.iter().max_by(|a, b| a.1.total_cmp(&b.1))?;
    // A best turn at the end of the search is no peak: the scale may be turned further.
    if best_roll.abs() >= n as f64 * trial - trial * 0.5 {
        return None;
    }
    let matched = matches(&minor_terms, minor, best_roll, best_stretch);
    if matched < MIN_ROLL_TICKS || (matched as f64) < min_share * expected.len() as f64 {
        return None;
    }
    let (rival_roll, rival) = scores
        .iter()
        .filter(|c| (c.0 - best_roll).abs() >= step / 3.0)
        .fold(
            (f64::NAN, 0.0),
            |r, c| if c.1 > r.1 { (c.0, c.1) } else { r },
        );
    if rival > UNIQUE_SHARE * best
        && !ends_decide(&expected, minor, step, tolerance, best_roll, rival_roll)
    {
        return None;
    }
    // (spec angle, offset) of each tick matched about the offsets `model` expects.
    let matched_about = |model: &dyn Fn(f64) -> f64| -> Vec<(f64, f64)> {
        expected
            .iter()
            .map(|&e| (e, model(e)))
            .map(|(e, m)| (e, nearest(minor, e + m) + m, m))
            .filter(|(_, o, m)| (o - m).abs() <= tolerance)
            .map(|(e, o, _)| (e, o))
            .collect()
    };
    let offsets = matched_about(&|e| best_roll + best_stretch * basis(e));
    let matched_constant = offsets.len();
    if let Some(mid_deg) = stretch_mid {
        // Matched again about the fitted line, as for a pivot's error below.
        let mut fit = fit_stretch(&offsets, mid_deg);
        let mut used = offsets.len();
        for _ in 0..PIVOT_FIT_ROUNDS {
            let Some(f) = fit else { break };
            let around = matched_about(&|e| f.0 + f.1.stretch_deg * f.1.basis(e));
            if around.len() < MIN_ROLL_TICKS {
                break;
            }
            fit = fit_stretch(&around, mid_deg);
            used = around.len();
        }
        let (roll_deg, stretch) = fit?;
        return Some(ScaleRoll {
            roll_deg,
            sigma_deg: stretch.covariance[0][0].sqrt(),
            matched: used,
            matched_constant,
            pivot_terms_deg: None,
            stretch: Some(stretch),
            squeeze: None,
        });
    }
    let mut squeezed = None;
    let (roll_deg, sigma_deg, matched, pivot_terms_deg) =
        if sweep_deg >= 180.0 && offsets.len() >= 8 {
            // Matched again about the fitted curve: ticks the pivot's error moved beyond the
            // tolerance of a constant turn join the fit.
            let squeeze = |n: usize| n >= MIN_SQUEEZE_TICKS;
            let mut fit = roll_beside_pivot_error(&offsets, squeeze(offsets.len()));
            let mut used = offsets.len();
            for _ in 0..PIVOT_FIT_ROUNDS {
                let around = matched_about(&|e| fit.at(e));
                if around.len() < 8 {
                    break;
                }
                fit = roll_beside_pivot_error(&around, squeeze(around.len()));
                used = around.len();
            }
            squeezed = fit.squeeze;
            (
                fit.roll_deg,
                fit.sigma_deg,
                used,
                Some([fit.cos_deg, fit.sin_deg]),
            )
        } else {
            let m = offsets.len() as f64;
            let mean = offsets.iter().map(|o| o.1).sum::<f64>() / m;
            let spread = (offsets.iter().map(|o| (o.1 - mean).powi(2)).sum::<f64>() / m).sqrt();
            (mean, spread / m.sqrt(), offsets.len(), None)
        };
    Some(ScaleRoll {
        roll_deg,
        sigma_deg,
        matched,
        matched_constant,
        pivot_terms_deg,
        stretch: None,
        squeeze: squeezed.map(|(terms_deg, covariance)| Squeeze {
            terms_deg,
            covariance,
        }),
    })
}

/// The fewest ticks a squeeze of the face's map is fitted from (five terms).
const MIN_SQUEEZE_TICKS: usize = 12;

/// The detected angle in `sorted` (wrapped, ascending) nearest `a`, as its offset from
/// `a`, degrees; infinite for none.
fn nearest_wrapped(sorted: &[f64], a: f64) -> f64 {
    let Some((&first, &last)) = sorted.first().zip(sorted.last()) else {
        return f64::INFINITY;
    };
    let a = wrap_near(a);
    let i = sorted.partition_point(|&d| d < a);
    // Either neighbour, and across the wrap the two ends.
    [
        sorted.get(i.wrapping_sub(1)),
        sorted.get(i),
        Some(&first),
        Some(&last),
    ]
    .into_iter()
    .flatten()
    .map(|&d| wrap_near(d - a))
    .min_by(|x, y| x.abs().total_cmp(&y.abs()))
    .unwrap_or(f64::INFINITY)
}

/// [`wrap_deg`] for an angle within one turn of its range, without a division.
fn wrap_near(a: f64) -> f64 {
    if a > 180.0 {
        a - 360.0
    } else if a <= -180.0 {
        a + 360.0
    } else {
        a
    }
}

/// The `(angle, offset)` pairs fitted as `roll + stretch sin(t - mid)` by least squares,
/// with the covariance from the residuals (at least [`MIN_ROLL_TICKS`] pairs).
fn fit_stretch(offsets: &[(f64, f64)], mid_deg: f64) -> Option<(f64, Stretch)> {
    let m = offsets.len();
    if m < MIN_ROLL_TICKS {
        return None;
    }
    let b = |t: f64| wrap_deg(t - mid_deg).to_radians().sin();
    let (mut s1, mut sb, mut sbb, mut so, mut sbo) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(t, o) in offsets {
        let x = b(t);
        s1 += 1.0;
        sb += x;
        sbb += x * x;
        so += o;
        sbo += x * o;
    }
    let det = s1 * sbb - sb * sb;
    if det <= 1e-12 {
        return None;
    }
    let roll = (sbb * so - sb * sbo) / det;
    let stretch = (s1 * sbo - sb * so) / det;
    let rss: f64 = offsets
        .iter()
        .map(|&(t, o)| (o - roll - stretch * b(t)).powi(2))
        .sum();
    let var = rss / (m as f64 - 2.0);
    Some((
        roll,
        Stretch {
            stretch_deg: stretch,
            mid_deg,
            covariance: [
                [var * sbb / det, -var * sb / det],
                [-var * sb / det, var * s1 / det],
            ],
        },
    ))
}

/// The largest stretch term sought, degrees (a tick's shift a quarter turn from the
/// scale's middle; at its ends the shift is this times the sine of half the sweep): a
/// pivot off by 5 % of the ticks' radius along the scale's middle.
const MAX_STRETCH_DEG: f64 = 3.0;

/// Whether the scale's ends tell `best` from `rival` (`expected` spaced `step_deg` apart),
/// turns a whole division or so apart that match the same ticks but one: at the right turn
/// both end ticks are seen and no tick a division beyond either end, while the wrong turn
/// puts one of its ticks beyond an end onto a real end tick. A scale all round has no ends.
fn ends_decide(
    expected: &[f64],
    detected: &[f64],
    step_deg: f64,
    tolerance: f64,
    best: f64,
    rival: f64,
) -> bool {
    let n = expected.len();
    if n < 2 || !rival.is_finite() || step_deg * (n - 1) as f64 > 360.0 - 1.5 * step_deg {
        return false;
    }
    let seen = |a: f64| detected.iter().any(|&d| wrap_deg(d - a).abs() <= tolerance);
    let (first, last) = (expected[0], expected[n - 1]);
    let before = first - (expected[1] - first);
    let beyond = last + (last - expected[n - 2]);
    let ends_seen = seen(first + best) && seen(last + best);
    let beyond_empty = !seen(before + best) && !seen(beyond + best);
    let rival_beyond = seen(before + rival) || seen(beyond + rival);
    ends_seen && beyond_empty && rival_beyond
}

/// Tick offsets fitted as a turn, a pivot's error and, where asked, a squeeze of the
/// face's map ([`roll_beside_pivot_error`]).
struct PivotFit {
    roll_deg: f64,
    sigma_deg: f64,
    cos_deg: f64,
    sin_deg: f64,
    /// The terms in `cos 2t` and `sin 2t`, and the covariance of (turn, those two).
    squeeze: Option<([f64; 2], [[f64; 3]; 3])>,
}

impl PivotFit {
    /// The fitted offset of a tick at `angle_deg`.
    fn at(&self, angle_deg: f64) -> f64 {
        let t = angle_deg.to_radians();
        let second = self.squeeze.map_or(0.0, |(c, _)| {
            c[0] * (2.0 * t).cos() + c[1] * (2.0 * t).sin()
        });
        self.roll_deg + self.cos_deg * t.cos() + self.sin_deg * t.sin() + second
    }
}

/// The turn common to all the `(angle, offset)` pairs when the pivot they were measured
/// about is off: a pivot `d` from the true one shifts a tick at angle `t` on a ring of
/// radius `r` by about `d/r sin(t - phi)`, so the offsets are fitted as `roll + a cos t +
/// b sin t` by least squares (the pointer's direction, fitted along its length, does not
/// carry that term). With `squeeze`, also `c cos 2t + d sin 2t`: a face's map that squeezes
/// it along one axis (a rim ellipse a little off the face's) turns every direction by that
/// much, the pointer's with the ticks'. The roll's standard error is from the residuals.
fn roll_beside_pivot_error(offsets: &[(f64, f64)], squeeze: bool) -> PivotFit {
    use nalgebra::{DMatrix, DVector};
    let n = if squeeze { 5 } else { 3 };
    let row = |t: f64| {
        let t = t.to_radians();
        let all = [1.0, t.cos(), t.sin(), (2.0 * t).cos(), (2.0 * t).sin()];
        DVector::from_iterator(n, all.into_iter().take(n))
    };
    let mut normal = DMatrix::zeros(n, n);
    let mut rhs = DVector::zeros(n);
    for &(t, o) in offsets {
        let x = row(t);
        normal += &x * x.transpose();
        rhs += &x * o;
    }
    let m = offsets.len() as f64;
    let inverse = match normal.try_inverse() {
        Some(inverse) if m > n as f64 => inverse,
        _ => {
            return PivotFit {
                roll_deg: offsets.iter().map(|o| o.1).sum::<f64>() / m,
                sigma_deg: f64::INFINITY,
                cos_deg: 0.0,
                sin_deg: 0.0,
                squeeze: None,
            };
        }
    };
    let coef = &inverse * rhs;
    let rss: f64 = offsets
        .iter()
        .map(|&(t, o)| (o - row(t).dot(&coef)).powi(2))
        .sum();
    let var = rss / (m - n as f64);
    let cov = |i: usize, j: usize| var * inverse[(i, j)];
    PivotFit {
        roll_deg: coef[0],
        sigma_deg: cov(0, 0).sqrt(),
        cos_deg: coef[1],
        sin_deg: coef[2],
        squeeze: squeeze.then(|| {
            let k = [0, 3, 4];
            (
                [coef[3], coef[4]],
                std::array::from_fn(|i| std::array::from_fn(|j| cov(k[i], k[j]))),
            )
        }),
    }
}

/// How many times the ticks are matched again about the fitted offsets.
const PIVOT_FIT_ROUNDS: usize = 2;

/// The farthest a detected tick may lie from a spec tick (turned) and still match it, in
/// [`scale_roll`]: a tick is found to a few tenths of a degree, and on a scale of wide
/// divisions a fifth of one would let marks that are not ticks (numerals, the pointer's
/// hub) match by chance.
const MAX_TOLERANCE_DEG: f64 = 1.5;

/// The fewest ticks a turn is found from.
const MIN_ROLL_TICKS: usize = 4;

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

    /// The minor and major ticks of `spec` as a detector would see them: `seen(i, angle)`
    /// gives where the `i`-th tick at the spec's `angle` is seen, or `None` if it is hidden.
    fn ticks_seen(
        spec: &GaugeSpec,
        seen: impl Fn(usize, f64) -> Option<f64>,
    ) -> (Vec<f64>, Vec<f64>) {
        let at = |values: Vec<f64>| -> Vec<f64> {
            values
                .iter()
                .enumerate()
                .filter_map(|(i, &v)| seen(i, spec.angle_from_value(v).unwrap()))
                .collect()
        };
        (at(spec.minor_tick_values()), at(spec.major_tick_values()))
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
        // A third of the ticks hidden, the rest seen 2.3 deg clockwise with jitter.
        let (mut minor, major) = ticks_seen(&spec, |i, t| {
            (i % 3 != 1).then_some(t + 2.3 + 0.05 * ((i % 5) as f64 - 2.0))
        });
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

    /// A tick band of `rows` radii with dark ticks `width_deg` wide at `centres`, on a
    /// light face, sampled every `step_deg` over the whole turn.
    fn band(centres: &[f64], width_deg: f64, step_deg: f64) -> PolarImage {
        let marks: Vec<(f64, f32)> = centres.iter().map(|&c| (c, 0.1)).collect();
        band_of(&marks, width_deg, step_deg)
    }

    #[test]
    fn ticks_blurred_wider_than_a_fixed_column_count_are_found_by_their_angle() {
        // 3 deg wide ticks every 10 deg, sampled at 0.1 deg: 31 columns each.
        let centres: Vec<f64> = (0..36).map(|i| -175.0 + 10.0 * i as f64).collect();
        let polar = band(&centres, 3.0, 0.1);
        let found = detect_ticks(&polar, PointerContrast::Dark, 4.0, 4.0);
        assert_eq!(found.len(), 36);
        for (f, c) in found.iter().zip(&centres) {
            assert!(wrap_deg(f - c).abs() < 0.1, "{f} vs {c}");
        }
        assert_eq!(
            count_ticks(
                &polar,
                PointerContrast::Dark,
                4.0,
                4.0,
                TickThreshold::Fixed
            ),
            36
        );
        // The same marks are bands, not ticks, where a tick may be 1.2 deg wide at most.
        assert!(detect_ticks(&polar, PointerContrast::Dark, 4.0, 1.2).is_empty());
    }

    #[test]
    fn a_turn_at_the_end_of_the_search_is_refused() {
        let spec = spec();
        let (minor, major) = ticks_seen(&spec, |_, t| Some(t + 4.0));
        let roll = scale_roll(&spec, &minor, &major, 5.0, 0.3).expect("a turn");
        assert!((roll.roll_deg - 4.0).abs() < 1e-9, "{roll:?}");
        // Searched within 3.5 deg, the best turn is the search's end, not a peak.
        assert_eq!(scale_roll(&spec, &minor, &major, 3.5, 0.3), None);
    }

    #[test]
    fn the_turn_is_told_from_a_pivot_error() {
        // paper-type3's scale sweeps 270 deg. Its ticks are seen turned by 1.2 deg and
        // measured about a pivot off the true one, which adds 0.9 sin(t - 40 deg).
        let spec = spec();
        let (minor, major) = ticks_seen(&spec, |_, t| {
            Some(t + 1.2 + 0.9 * (t - 40.0).to_radians().sin())
        });
        let roll = scale_roll(&spec, &minor, &major, 5.0, 0.3).expect("a turn");
        assert!((roll.roll_deg - 1.2).abs() < 0.02, "{roll:?}");
        assert!(roll.matched >= 45, "{roll:?}");
    }

    #[test]
    fn the_ticks_tell_where_their_centre_is() {
        // Ticks on a ring of 40 mm, turned by 0.8 deg, measured about a pivot 0.4 mm right
        // of and 0.3 mm above their centre (face millimetres, y down): a shift of up to 0.7
        // deg, more than the matching's tolerance on paper-type3's 2.7-degree divisions.
        let spec = spec();
        let (r, d) = (40.0, [0.4, -0.3]);
        let (minor, major) = ticks_seen(&spec, |_, t: f64| {
            let t = (t + 0.8).to_radians();
            let (x, y) = (r * t.sin() - d[0], -r * t.cos() - d[1]);
            Some(x.atan2(-y).to_degrees())
        });
        let roll = scale_roll(&spec, &minor, &major, 5.0, 0.3).expect("a turn");
        let centre = roll.ticks_centre_mm(r).expect("a pivot's error fitted");
        assert!((roll.roll_deg - 0.8).abs() < 0.05, "{roll:?}");
        for (c, d) in centre.iter().zip(d) {
            assert!((c + d).abs() < 0.02, "{centre:?}");
        }
    }

    #[test]
    fn the_scale_ends_tell_a_turn_from_one_a_division_off() {
        // Every minor tick seen, no major one told apart: turned by 1.35 deg, or by a
        // division (5.4 deg) less, all but one tick match either way.
        let spec = spec();
        let (mut detected, _) = ticks_seen(&spec, |_, t| Some(t + 1.35));
        let roll = scale_roll(&spec, &detected, &[], 5.0, 0.3).expect("a turn");
        assert!((roll.roll_deg - 1.35).abs() < 1e-9, "{roll:?}");
        // With the last tick hidden (under the pointer), the ends cannot tell.
        detected.pop();
        assert_eq!(scale_roll(&spec, &detected, &[], 5.0, 0.3), None);
    }

    /// paper-type3's ticks on a scale of 90 degrees about the top.
    fn narrow_spec() -> GaugeSpec {
        let mut spec = spec();
        spec.scale.min_angle_deg = Some(-45.0);
        spec.scale.max_angle_deg = Some(45.0);
        spec.scale.points.clear();
        spec
    }

    #[test]
    fn a_narrow_scale_seen_about_a_pivot_off_its_middle_is_stretched() {
        // Turned by 1.0 deg and seen about a pivot below the ticks' centre: the ends
        // spread by 1.5 deg each way, beyond the matching's tolerance of a constant turn.
        let spec = narrow_spec();
        let seen = |t: f64| t + 1.0 + 1.5 * t.to_radians().sin();
        let (minor, major) = ticks_seen(&spec, |_, t| Some(seen(t)));
        let roll = scale_roll(&spec, &minor, &major, 5.0, 0.3).expect("a turn");
        let stretch = roll.stretch.expect("a stretch fitted");
        assert!((roll.roll_deg - 1.0).abs() < 0.01, "{roll:?}");
        assert!((stretch.stretch_deg - 1.5).abs() < 0.01, "{roll:?}");
        assert!(roll.matched >= 50, "{roll:?}");
        // A pointer crossing the ticks' ring where the spec's 30 deg is seen reads 30.
        assert!((roll.spec_angle(seen(30.0)) - 30.0).abs() < 0.01);
        assert!(roll.sigma_at(30.0) < 0.01, "{roll:?}");
    }

    #[test]
    fn a_squeezed_face_turns_the_pointer_with_the_ticks() {
        // paper-type3 (270 deg) through a map squeezed along one axis, and a pivot error.
        let spec = spec();
        let squeeze =
            |t: f64| 0.6 * (2.0 * t).to_radians().cos() + 0.4 * (2.0 * t).to_radians().sin();
        let (minor, major) = ticks_seen(&spec, |_, t| {
            Some(t + 0.5 + squeeze(t) + 0.7 * (t - 40.0).to_radians().sin())
        });
        let roll = scale_roll(&spec, &minor, &major, 5.0, 0.3).expect("a turn");
        assert!(roll.squeeze.is_some(), "{roll:?}");
        for t in [-100.0, 0.0, 75.0] {
            let off = roll.direction_offset_at(t);
            assert!((off - 0.5 - squeeze(t)).abs() < 0.02, "{t}: {off} {roll:?}");
            // The pointer's direction carries the squeeze but not the pivot's error.
            let seen = t + 0.5 + squeeze(t);
            assert!((roll.spec_direction(seen) - t).abs() < 0.02, "{t}");
        }
    }

    /// A tick band with dark marks at `marks` (angle, grey) on a face of 0.9.
    fn band_of(marks: &[(f64, f32)], width_deg: f64, step_deg: f64) -> PolarImage {
        let columns = (360.0 / step_deg).round() as usize;
        let rows = 6;
        let mut samples = Vec::with_capacity(rows * columns);
        for _ in 0..rows {
            for c in 0..columns {
                let a = -180.0 + c as f64 * step_deg;
                let v = marks
                    .iter()
                    .find(|m| wrap_deg(a - m.0).abs() <= width_deg / 2.0)
                    .map_or(0.9, |m| m.1);
                samples.push(Some([v; 3]));
            }
        }
        PolarImage {
            start_deg: -180.0,
            step_deg,
            columns,
            radii_mm: (0..rows).map(|r| 20.0 - r as f64 * 0.2).collect(),
            samples: crate::polar::PolarSamples::Rgb(samples),
        }
    }

    #[test]
    fn faint_minor_ticks_count_beside_strong_major_ones() {
        // Black major ticks every 50 deg, grey minor ones of `minor` every 5 deg between.
        let ticks_found = |minor: f32, threshold| {
            let marks: Vec<(f64, f32)> = (0..72)
                .map(|i| {
                    (
                        -177.5 + 5.0 * i as f64,
                        if i % 10 == 0 { 0.1 } else { minor },
                    )
                })
                .collect();
            let polar = band_of(&marks, 0.8, 0.1);
            detect_ticks_by(&polar, PointerContrast::Dark, 3.0, 2.0, threshold).len()
        };
        assert_eq!(ticks_found(0.75, TickThreshold::Fixed), 8);
        assert_eq!(ticks_found(0.75, TickThreshold::Faint), 72);
        // Marks a twentieth as deep as the major ticks are the face's grain, not ticks.
        assert_eq!(ticks_found(0.86, TickThreshold::Faint), 8);
    }

    #[test]
    fn the_band_of_the_specs_ticks_agrees_better_than_one_of_more_marks() {
        let spec = spec();
        let (ticks, _) = ticks_seen(&spec, |i, t| (i % 4 != 0).then_some(t + 1.3));
        // Twice as many marks, evenly spread (a band of numerals' strokes and grain).
        let grain: Vec<f64> = (0..2 * ticks.len())
            .map(|i| -180.0 + 360.0 * i as f64 / (2 * ticks.len()) as f64)
            .collect();
        let tolerance = 0.3 * 5.4;
        let on_ticks = tick_agreement(&spec, &ticks, 5.0, tolerance);
        let on_grain = tick_agreement(&spec, &grain, 5.0, tolerance);
        // (The turns tried lie a tenth of the tolerance apart.)
        assert!(on_ticks > 0.9 * ticks.len() as f64, "{on_ticks}");
        assert!(on_ticks > 1.5 * on_grain, "{on_ticks} vs {on_grain}");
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
