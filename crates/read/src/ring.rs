//! The centre of a dial's printed ring, for dials read without a template.
//!
//! Ticks and numerals are printed at fixed radii about the pivot. Seen from the true centre,
//! the print's mean darkness at each radius (averaged over the turn) has sharp peaks, one
//! per ring of ticks or numerals; seen from a point beside it, each ring smears over a band
//! of radii and the profile flattens. The centre is where the profile's variance is
//! largest. Unlike a circle Hough this needs no continuous edge: dashed tick rings, rings
//! of numerals and dials that run past the crop's border all count (on the real water-meter
//! crops, whose dials are not centred and often have no closed circle, the centre lands
//! within a pixel or two of the printed ring's).
//!
//! The print is told from shadows by its width ([`thin_print_darkness`]): a hub's or a bezel's
//! shadow has a sharp curved edge that would otherwise be a ring about the wrong centre. A
//! dial seen at an angle has elliptical rings, sampled through the rim's shape
//! ([`RingSearch::with_ellipse`]).
//!
//! A pointer that crosses the rings is radial: about the true centre it darkens every
//! radius alike and leaves the variance nearly unchanged; a coloured pointer can also be
//! masked out by a weight image.

use crate::filter::gaussian_blur;
use crate::gray::GrayF32;

/// Where and how finely to search.
#[derive(Debug, Clone, PartialEq)]
pub struct RingSearch {
    /// Largest distance of the centre from the guess, pixels (a square window).
    pub search_radius_px: f64,
    /// Innermost radius of the profile, pixels.
    pub min_radius_px: f64,
    /// Outermost radius of the profile, pixels.
    pub max_radius_px: f64,
    /// Radii sampled between the two.
    pub radii: usize,
    /// Angles sampled over the turn.
    pub angles: usize,
    /// Candidate centres per side of the coarse grid.
    pub grid: usize,
    /// The dial's ring as seen: image offset = `radius * shape * (unit direction)`, a
    /// symmetric map whose larger stretch is 1 (so radii are along the ellipse's major
    /// axis). The identity for a dial seen face on; a dial seen at an angle has its rings
    /// as ellipses, and a circular profile about any point smears them.
    pub shape: [[f64; 2]; 2],
}

impl RingSearch {
    /// A search fitted to a dial of `radius_px` around a guessed centre that may be
    /// `search_radius_px` off.
    pub fn for_dial(radius_px: f64, search_radius_px: f64) -> RingSearch {
        RingSearch {
            search_radius_px,
            min_radius_px: radius_px * 0.3,
            max_radius_px: radius_px * 1.08,
            radii: ((radius_px * 0.8).round() as usize).clamp(16, 96),
            angles: 72,
            grid: 13,
            shape: [[1.0, 0.0], [0.0, 1.0]],
        }
    }

    /// The same search with the rings seen as ellipses of the linear map `m` (image offset
    /// per unit of face, e.g. from the rim's ellipse); `m` is scaled so that its larger
    /// stretch is 1, and a map that is not symmetric positive definite leaves the circle.
    pub fn with_ellipse(self, m: [[f64; 2]; 2]) -> RingSearch {
        let [[p, q0], [q1, r]] = m;
        let q = (q0 + q1) / 2.0;
        let largest = (p + r) / 2.0 + (((p - r) / 2.0).powi(2) + q * q).sqrt();
        let positive = p > 0.0 && r > 0.0 && p * r - q * q > 0.0;
        if !(positive && largest.is_finite()) {
            return self;
        }
        RingSearch {
            shape: [[p / largest, q / largest], [q / largest, r / largest]],
            ..self
        }
    }
}

/// The centre found and how sharp its profile is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RingCentre {
    /// Continuous pixel coordinates.
    pub center_px: [f64; 2],
    /// Variance of the radial darkness profile about the centre (weighted by coverage squared).
    pub score: f64,
    /// The same about the guess, for comparison.
    pub guess_score: f64,
}

/// Darkness of thin print relative to its surroundings: `1 - grey / closing`, the closing
/// (see [`crate::filter::grey_closing`]) by a square of side `2 * half_px + 1`, clamped to
/// `[0, 1]`. Ticks and numeral strokes narrower than the square count; a shadow broader
/// than it, whose edge would otherwise be a sharp ring about the wrong centre, does not.
pub fn thin_print_darkness(gray: &GrayF32, half_px: usize) -> GrayF32 {
    let closed = crate::filter::grey_closing(gray, half_px);
    let dark = gray
        .as_raw()
        .iter()
        .zip(closed.as_raw())
        .map(|(&g, &c)| (1.0 - g / c.max(0.05)).clamp(0.0, 1.0))
        .collect();
    GrayF32::from_raw(gray.width(), gray.height(), dark).expect("one sample per pixel")
}

/// Darkness and weight, premultiplied, for sampling: in one buffer of pairs so that a
/// sample costs one set of bilinear indices for both, or, where every pixel weighs the
/// same, the darkness alone (half the memory, which the samples' scattered reads are
/// bound by; the same sums, as a bilinear mix of equal weights is that weight).
struct Weighted {
    width: usize,
    height: usize,
    /// This grid's pixels per pixel of the coordinates, along x and y (1, or about 1/2
    /// for a blurred copy kept at half resolution).
    scale: [f64; 2],
    values: WeightedValues,
}

enum WeightedValues {
    /// `(darkness * weight, weight)` per pixel, row-major.
    Pairs(Vec<[f32; 2]>),
    /// Darkness per pixel, row-major, every pixel of this weight.
    Uniform { dark: Vec<f32>, weight: f32 },
}

/// Where a bilinear sample falls: the top-left pixel's index and the fractions.
#[derive(Clone, Copy)]
struct Tap {
    i: usize,
    tx: f32,
    ty: f32,
}

impl Weighted {
    fn new(dark: &GrayF32, weight: Option<&GrayF32>) -> Weighted {
        let values = match weight {
            Some(weight) => WeightedValues::Pairs(
                dark.as_raw()
                    .iter()
                    .zip(weight.as_raw())
                    .map(|(&d, &w)| [d * w, w])
                    .collect(),
            ),
            None => WeightedValues::Uniform {
                dark: dark.as_raw().clone(),
                weight: 1.0,
            },
        };
        Weighted {
            width: dark.width() as usize,
            height: dark.height() as usize,
            scale: [1.0, 1.0],
            values,
        }
    }

    /// The bilinear tap at continuous coordinates; `None` outside.
    #[inline(always)]
    fn tap(&self, x: f64, y: f64) -> Option<Tap> {
        let (fx, fy) = (x * self.scale[0] - 0.5, y * self.scale[1] - 0.5);
        if fx < 0.0 || fy < 0.0 || fx > (self.width - 1) as f64 || fy > (self.height - 1) as f64 {
            return None;
        }
        // Through `i32`, as in `crate::gray::sample_bilinear`.
        let x0 = (fx as i32 as usize).min(self.width - 2);
        let y0 = (fy as i32 as usize).min(self.height - 2);
        let (tx, ty) = ((fx - x0 as f64) as f32, (fy - y0 as f64) as f32);
        Some(Tap {
            i: y0 * self.width + x0,
            tx,
            ty,
        })
    }
}

/// The bilinear mix of four corner values.
#[inline(always)]
fn mix(a: f32, b: f32, c: f32, d: f32, tx: f32, ty: f32) -> f32 {
    let top = a + (b - a) * tx;
    let bottom = c + (d - c) * tx;
    top + (bottom - top) * ty
}

/// The sharpness of the radial profile of `dark` about `center`: the variance over radii,
/// each weighted by the square of its coverage, of the weighted mean darkness over angles. Samples outside the image
/// do not count; `weight` (same size as `dark`, in `[0, 1]`) discounts masked pixels.
pub fn profile_sharpness(
    dark: &GrayF32,
    weight: Option<&GrayF32>,
    center: [f64; 2],
    search: &RingSearch,
) -> f64 {
    if dark.width() < 2 || dark.height() < 2 {
        return 0.0;
    }
    let image = Weighted::new(dark, weight);
    sharpness(
        &image,
        &Directions::new(search.angles, search.shape),
        center,
        search,
        1,
    )
}

/// Image offsets of the sampled angles at unit radius: `(dx, dy)`, through the ring's shape.
struct Directions(Vec<(f64, f64)>);

impl Directions {
    fn new(angles: usize, shape: [[f64; 2]; 2]) -> Directions {
        let angles = angles.max(4);
        Directions(
            (0..angles)
                .map(|a| {
                    let (s, c) = (std::f64::consts::TAU * a as f64 / angles as f64).sin_cos();
                    (
                        shape[0][0] * s - shape[0][1] * c,
                        shape[1][0] * s - shape[1][1] * c,
                    )
                })
                .collect(),
        )
    }
}

/// [`profile_sharpness`] on a prepared image, along `directions` (all of the search's, or
/// every other one for the coarse grid's cheaper look) and at every `thin`-th radius.
fn sharpness(
    image: &Weighted,
    directions: &Directions,
    center: [f64; 2],
    search: &RingSearch,
    thin: usize,
) -> f64 {
    let radii = (search.radii.max(2) / thin).max(2);
    let angles = directions.0.len();
    let mut profile = [0.0f64; 96];
    let mut coverage = [0.0f64; 96];
    let radii = radii.min(profile.len());
    let w = image.width;
    for k in 0..radii {
        let r = search.min_radius_px
            + (search.max_radius_px - search.min_radius_px) * k as f64 / (radii - 1) as f64;
        let taps = directions
            .0
            .iter()
            .filter_map(|&(dx, dy)| image.tap(center[0] + r * dx, center[1] + r * dy));
        let (mut sum, mut weights) = (0.0f32, 0.0f32);
        match &image.values {
            WeightedValues::Pairs(pairs) => {
                for Tap { i, tx, ty } in taps {
                    let (a, b, c, d) = (pairs[i], pairs[i + 1], pairs[i + w], pairs[i + w + 1]);
                    sum += mix(a[0], b[0], c[0], d[0], tx, ty);
                    weights += mix(a[1], b[1], c[1], d[1], tx, ty);
                }
            }
            WeightedValues::Uniform { dark, weight } => {
                for Tap { i, tx, ty } in taps {
                    let (a, b, c, d) = (dark[i], dark[i + 1], dark[i + w], dark[i + w + 1]);
                    sum += mix(a, b, c, d, tx, ty);
                    weights += weight;
                }
            }
        }
        profile[k] = if weights > 0.0 {
            (sum / weights) as f64
        } else {
            0.0
        };
        coverage[k] = weights as f64 / angles as f64;
    }
    let mean = profile[..radii].iter().sum::<f64>() / radii as f64;
    profile[..radii]
        .iter()
        .zip(&coverage[..radii])
        // Each radius by the square of its coverage: a radius seen over few samples (most
        // of it masked pointer or off the image) has a noisy mean, and a wide pointer's dark
        // fringe there must not outweigh the rings (real water-meter crops: MAE 0.0619 ->
        // 0.0604 dial units, 0.0602 / 0.0644 -> 0.0584 / 0.0629 on the two halves, against
        // 0.0610 at the power 1.5 and 0.0606 at 3).
        .map(|(p, c)| (p - mean).powi(2) * c * c)
        .sum()
}

/// The centre near `guess` whose radial profile of `dark` is sharpest: a coarse grid over
/// the search window (every other angle and radius), then a pattern search at halving
/// steps at full sampling. `None` for an image under 2x2 pixels or an empty band of radii.
pub fn print_ring_centre(
    dark: &GrayF32,
    weight: Option<&GrayF32>,
    guess: [f64; 2],
    search: &RingSearch,
) -> Option<RingCentre> {
    if dark.width() < 2 || dark.height() < 2 || search.max_radius_px <= search.min_radius_px {
        return None;
    }
    let image = Weighted::new(dark, weight);
    let directions = Directions::new(search.angles, search.shape);
    let score = |c: [f64; 2]| sharpness(&image, &directions, c, search, 1);
    let grid = search.grid.max(1);
    let step = if grid > 1 {
        2.0 * search.search_radius_px / (grid - 1) as f64
    } else {
        search.search_radius_px.max(0.5)
    };
    // The coarse grid looks at a blurred copy, at every other angle and radius: thin rings
    // then spread over a grid step, so the best cell is near the true centre rather than
    // wherever the grid happens to hit a ring (and sparse angles do not alias with ticks).
    let sigma = (step / 2.0).clamp(1.0, 6.0) as f32;
    // Blurred over three pixels or more, the copy loses nothing at half resolution, where
    // the blur takes an eighth of the work and the samples a quarter of the memory.
    fn half(g: &GrayF32, shrink: bool) -> std::borrow::Cow<'_, GrayF32> {
        if shrink {
            std::borrow::Cow::Owned(crate::filter::resize(g, 0.5))
        } else {
            std::borrow::Cow::Borrowed(g)
        }
    }
    let shrink = sigma >= 3.0;
    let small = half(dark, shrink);
    let scale = [
        small.width() as f64 / dark.width() as f64,
        small.height() as f64 / dark.height() as f64,
    ];
    let small_sigma = sigma * scale[0] as f32;
    let blurred = match weight {
        Some(weights) => {
            let weights = half(weights, shrink);
            let premultiplied = small
                .as_raw()
                .iter()
                .zip(weights.as_raw())
                .map(|(&d, &w)| d * w)
                .collect();
            let premultiplied = GrayF32::from_raw(small.width(), small.height(), premultiplied)
                .expect("one sample per pixel");
            let (p, w) = (
                gaussian_blur(&premultiplied, small_sigma),
                gaussian_blur(&weights, small_sigma),
            );
            WeightedValues::Pairs(
                p.as_raw()
                    .iter()
                    .zip(w.as_raw())
                    .map(|(&p, &w)| [p, w])
                    .collect(),
            )
        }
        // No mask: the blurred weight is the same everywhere, the blur of a constant (one
        // pixel of it takes the same products in the same order as every pixel of a whole
        // image, edges replicated).
        None => {
            let one = gaussian_blur(&GrayF32::from_pixel(1, 1, image::Luma([1.0])), small_sigma);
            WeightedValues::Uniform {
                dark: gaussian_blur(&small, small_sigma).into_raw(),
                weight: one.get_pixel(0, 0)[0],
            }
        }
    };
    let blurred = Weighted {
        width: small.width() as usize,
        height: small.height() as usize,
        scale,
        values: blurred,
    };
    // Every other direction, as a plain list once (a stepping iterator in the inner loop
    // costs more than the samples' arithmetic).
    let every_other = Directions(directions.0.iter().step_by(2).copied().collect());
    // Every other radius, or every fourth where the blur spans that spacing anyway (a
    // large dial's wide search: half the coarse grid's samples for the same profile).
    let spacing = |thin: usize| {
        let n = (search.radii.max(2) / thin).max(2);
        (search.max_radius_px - search.min_radius_px) / (n - 1) as f64
    };
    let thin = if spacing(4) <= 1.5 * sigma as f64 {
        4
    } else {
        2
    };
    let coarse = |c: [f64; 2]| sharpness(&blurred, &every_other, c, search, thin);
    let mut start = (coarse(guess), guess);
    for j in 0..grid {
        for i in 0..grid {
            let c = [
                guess[0] - search.search_radius_px + i as f64 * step,
                guess[1] - search.search_radius_px + j as f64 * step,
            ];
            let s = coarse(c);
            if s > start.0 {
                start = (s, c);
            }
        }
    }
    let guess_score = score(guess);
    let mut best = (score(start.1), start.1);
    if guess_score > best.0 {
        best = (guess_score, guess);
    }
    // Pattern search: move to the best of the four neighbours until none is better, then
    // halve the step; down to a tenth of a pixel. A move comes back to where it came
    // from as a neighbour; those scores are kept rather than computed again.
    let mut seen: Vec<([u64; 2], f64)> = Vec::new();
    let mut score_once = |c: [f64; 2]| {
        let key = [c[0].to_bits(), c[1].to_bits()];
        if let Some(&(_, s)) = seen.iter().find(|(k, _)| *k == key) {
            return s;
        }
        let s = score(c);
        seen.push((key, s));
        s
    };
    let mut step = step / 2.0;
    while step >= 0.1 {
        loop {
            let mut moved = false;
            for (dx, dy) in [(0.0, -1.0), (-1.0, 0.0), (1.0, 0.0), (0.0, 1.0)] {
                let c = [best.1[0] + dx * step, best.1[1] + dy * step];
                let s = score_once(c);
                if s > best.0 {
                    best = (s, c);
                    moved = true;
                }
            }
            if !moved {
                break;
            }
        }
        step /= 2.0;
    }
    Some(RingCentre {
        center_px: best.1,
        score: best.0,
        guess_score,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A face with a dashed tick ring and a ring of blobs (numerals) about `center`, a
    /// radial pointer, and nothing else; the image is larger on one side so that the crop's
    /// centre is not the dial's.
    fn dial(center: [f64; 2], w: u32, h: u32) -> GrayF32 {
        dial_seen(center, w, h, [[1.0, 0.0], [0.0, 1.0]])
    }

    /// [`dial`] seen through `shape` (image offset = shape * face offset).
    fn dial_seen(center: [f64; 2], w: u32, h: u32, shape: [[f64; 2]; 2]) -> GrayF32 {
        let [[a, b], [c, d]] = shape;
        let det = a * d - b * c;
        GrayF32::from_fn(w, h, |x, y| {
            let (ix, iy) = (x as f64 + 0.5 - center[0], y as f64 + 0.5 - center[1]);
            let (dx, dy) = ((d * ix - b * iy) / det, (-c * ix + a * iy) / det);
            let r = dx.hypot(dy);
            let a = dx.atan2(-dy).to_degrees().rem_euclid(360.0);
            let tick = (r - 40.0).abs() < 3.0 && (a % 9.0) < 3.0;
            let numeral = (r - 30.0).abs() < 3.0 && (a % 36.0) < 10.0;
            let pointer = r < 34.0 && (wrap(a - 123.0)).abs() * r.to_radians() < 1.5;
            let v = if tick || numeral || pointer { 0.2 } else { 0.9 };
            image::Luma([v as f32])
        })
    }

    fn wrap(a: f64) -> f64 {
        (a + 180.0).rem_euclid(360.0) - 180.0
    }

    #[test]
    fn finds_an_off_centre_ring_to_a_fraction_of_a_pixel() {
        let truth = [52.3, 47.6];
        let image = dial(truth, 100, 96);
        let dark = thin_print_darkness(&image, 3);
        let guess = [50.0 + 8.0, 48.0 - 6.0];
        let found = print_ring_centre(&dark, None, guess, &RingSearch::for_dial(42.0, 14.0))
            .expect("a search");
        let err = (found.center_px[0] - truth[0]).hypot(found.center_px[1] - truth[1]);
        assert!(err < 0.5, "centre {:?} is {err:.2} px off", found.center_px);
        assert!(found.score > found.guess_score * 2.0);
    }

    #[test]
    fn a_dial_seen_at_an_angle_is_found_through_its_ellipse() {
        // Rings squeezed to 0.75 across an axis at 30 degrees, as a dial seen 41 degrees off.
        let (s, c) = 30f64.to_radians().sin_cos();
        let q = 0.75;
        let shape = [
            [c * c + q * s * s, (1.0 - q) * s * c],
            [(1.0 - q) * s * c, s * s + q * c * c],
        ];
        let truth = [55.2, 50.7];
        let image = dial_seen(truth, 110, 104, shape);
        let dark = thin_print_darkness(&image, 3);
        let search =
            RingSearch::for_dial(42.0, 12.0).with_ellipse(shape.map(|r| r.map(|v| v * 3.0)));
        assert!(
            (search.shape[0][0] - shape[0][0]).abs() < 1e-12,
            "scaled to a stretch of 1"
        );
        let found = print_ring_centre(&dark, None, [61.0, 45.0], &search).expect("a search");
        let err = (found.center_px[0] - truth[0]).hypot(found.center_px[1] - truth[1]);
        assert!(err < 0.5, "centre {:?} is {err:.2} px off", found.center_px);
        // A map that is not a stretch (a reflection) leaves the search circular.
        let flipped = RingSearch::for_dial(42.0, 12.0).with_ellipse([[1.0, 0.0], [0.0, -1.0]]);
        assert_eq!(flipped.shape, [[1.0, 0.0], [0.0, 1.0]]);
    }

    #[test]
    fn a_broad_shadow_across_the_dial_does_not_move_the_centre() {
        // A disc's shadow, broader than any print, with its sharp edge about another centre.
        let truth = [52.3, 47.6];
        let lit = dial(truth, 100, 96);
        let shadow_centre = [truth[0] + 9.0, truth[1] + 7.0];
        let image = GrayF32::from_fn(100, 96, |x, y| {
            let (dx, dy) = (
                x as f64 + 0.5 - shadow_centre[0],
                y as f64 + 0.5 - shadow_centre[1],
            );
            let k = if dx.hypot(dy) < 36.0 { 0.5 } else { 1.0 };
            image::Luma([lit.get_pixel(x, y)[0] * k])
        });
        let dark = thin_print_darkness(&image, 3);
        let found = print_ring_centre(&dark, None, [56.0, 44.0], &RingSearch::for_dial(42.0, 14.0))
            .expect("a search");
        let err = (found.center_px[0] - truth[0]).hypot(found.center_px[1] - truth[1]);
        assert!(err < 0.7, "centre {:?} is {err:.2} px off", found.center_px);
    }

    #[test]
    fn a_ring_cut_by_the_border_still_counts() {
        // The dial's centre sits near the bottom-right; half the tick ring is off the image.
        let truth = [70.5, 62.0];
        let image = dial(truth, 96, 90);
        let dark = thin_print_darkness(&image, 3);
        let found = print_ring_centre(&dark, None, [48.0, 45.0], &RingSearch::for_dial(42.0, 26.0))
            .expect("a search");
        let err = (found.center_px[0] - truth[0]).hypot(found.center_px[1] - truth[1]);
        assert!(err < 1.0, "centre {:?} is {err:.2} px off", found.center_px);
    }

    #[test]
    fn a_masked_pointer_is_ignored_and_a_blank_image_gives_no_preference() {
        let image = GrayF32::from_pixel(60, 60, image::Luma([0.8]));
        let dark = thin_print_darkness(&image, 3);
        let found = print_ring_centre(&dark, None, [30.0, 30.0], &RingSearch::for_dial(25.0, 5.0))
            .expect("a search");
        assert_eq!(found.center_px, [30.0, 30.0], "no sharper profile anywhere");
        assert_eq!(found.score, 0.0);
        let empty = GrayF32::new(0, 0);
        assert!(
            print_ring_centre(&empty, None, [0.0, 0.0], &RingSearch::for_dial(5.0, 1.0)).is_none()
        );
        // A weight of zero everywhere leaves no sample: no profile, no score.
        let zero = GrayF32::from_pixel(60, 60, image::Luma([0.0]));
        let masked = dial([30.0, 30.0], 60, 60);
        let s = profile_sharpness(
            &thin_print_darkness(&masked, 3),
            Some(&zero),
            [30.0, 30.0],
            &RingSearch::for_dial(25.0, 5.0),
        );
        assert_eq!(s, 0.0);
    }
}
