//! The reading pipeline: dial, front view (by template and homography, or by the rim's
//! geometry), pointer, scale, value, uncertainty and status.

use std::path::Path;
use std::time::Instant;

use gaugebot_gauge::GaugeSpec;
use gaugebot_gauge::spec::Template;
use gaugebot_geometry::Homography;
use image::RgbImage;

use crate::decode::{DecodeLimits, load_rgb};
use crate::dial::{
    CircleOptions, DIAL_CANDIDATES, RimOptions, find_circles, fit_ellipse, pick_dial, rim_points,
};
use crate::error::ReadError;
use crate::gray::{GrayF32, gray_from_rgb};
use crate::locate::{DialRegion, LocateOptions, PointerFootprint, locate_by_pointer};
use crate::pointer::{
    PointerContrast, TipEnd, column_scores, depths, fit_axis, likeness_from_depths, peaks, wrap_deg,
};
use crate::polar::{FaceToImage, PolarRays, PolarSource, sample_polar};
use crate::reading::{Evidence, Reading, Status, Timings};
use crate::scale::{TickThreshold, correct_with_ticks, detect_ticks, match_ticks};
use crate::template::{PreparedTemplate, TemplateOptions, rectify_by_template};

/// Settings of the reader; `Default` holds the values the benchmark justifies.
#[derive(Debug, Clone)]
pub struct ReadOptions {
    /// Decoding limits.
    pub decode: DecodeLimits,
    /// Dial finding.
    pub circle: CircleOptions,
    /// Finding a small dial without a template in a wider view.
    pub locate: LocateOptions,
    /// Template matching and homography.
    pub template: TemplateOptions,
    /// Without a template, the dial is searched in the image reduced so that its shorter
    /// side has this many pixels (with one, [`TemplateOptions::dial_search_px`]).
    pub dial_search_px: f64,
    /// Angle step of the pointer search, degrees.
    pub pointer_step_deg: f64,
    /// Angle step of the tick search, degrees.
    pub tick_step_deg: f64,
    /// A pointer candidate needs at least this share of its length to look like pointer.
    pub min_pointer_score: f64,
    /// A second candidate scoring at least this share of the best makes the reading
    /// ambiguous.
    pub ambiguity_ratio: f64,
    /// Readings with a larger uncertainty (one standard deviation), in minor divisions, are
    /// `uncertain`: a third of a division keeps an error of a whole division at 3 sigma.
    pub max_ok_uncertainty_divisions: f64,
    /// Find the scale lines near the pointer (the paper's last step) and check the
    /// reading against them.
    pub use_ticks: bool,
    /// Also move the pointer's angle to where those scale lines put it. Off: with the
    /// photometric refinement the registered scale is the more exact of the two (40
    /// simulated views per paper type, mean error in divisions without / with the
    /// correction: 0.049 / 0.061, 0.009 / 0.013, 0.015 / 0.019), the needle standing above
    /// the ticks it is compared with.
    pub tick_correction: bool,
}

/// Scale lines that put the pointer more than this many minor divisions from the
/// registered scale make the reading `uncertain` (the simulated views disagree by 0.14 at
/// most).
const TICK_DISAGREEMENT_DIVISIONS: f64 = 0.5;

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            decode: DecodeLimits::default(),
            circle: CircleOptions::default(),
            locate: LocateOptions::default(),
            template: TemplateOptions::default(),
            dial_search_px: 180.0,
            pointer_step_deg: 0.5,
            tick_step_deg: 0.1,
            min_pointer_score: 0.35,
            ambiguity_ratio: 0.8,
            max_ok_uncertainty_divisions: 1.0 / 3.0,
            use_ticks: true,
            tick_correction: false,
        }
    }
}

/// A dial located in a wider view is read from its region reduced to this side, pixels.
const LOCATED_SIDE_PX: f64 = 200.0;

/// A tight crop of a dial without a template is read enlarged to at least this side,
/// pixels. On the real water-meter crops (92-215 px), MAE 0.0624 / 0.0654 -> 0.0599 /
/// 0.0644 on the two halves (even and odd sequence numbers); 160 and 180 read alike, for
/// more time.
const MIN_VIEW_SIDE_PX: f64 = 140.0;

/// A reader for one gauge type: prepares its template once, then reads many images.
pub struct Reader {
    spec: GaugeSpec,
    options: ReadOptions,
    template: Option<PreparedTemplate>,
    pointer_contrast: PointerContrast,
    tick_contrast: PointerContrast,
    /// Which end of a wide coloured pointer's blob is its tip.
    tip_end: TipEnd,
}

/// Scatter of a wide pointer's tip direction that neither the blob's statistics nor the
/// disagreement of its two directions show (the pivot's estimate, the tip's blurred
/// outline), degrees. Chosen on half of the real water-meter crops (even sequence numbers)
/// so that 95 % of readings fall within two standard deviations of the label (95.1 %);
/// 94.5 % of the other half do (84 % of all without it).
const TIP_SCATTER_DEG: f64 = 2.0;

/// Least reach of a wide pointer's tip from the pivot, as a share of the pointer's length,
/// for its direction to stand (`ok`). On the real water-meter crops the least is 0.73 (the
/// median 1.02); on 100 simulated meter dials read without a template, the six short of 0.6
/// (0.09-0.56) were read 0.3-12 divisions off, two of them half a turn off with `ok`, and
/// the rest reached 0.61 or more.
const MIN_TIP_REACH: f64 = 0.6;

/// Largest distance between the printed ring's centre and the rim circle's, as a share of
/// the radius, for a reading from the rim to stay `ok` (real water-meter crops with a rim
/// found: at most 0.038; 200 simulated views: readings beyond 0.15 off by 0.45-0.66 dial
/// units on average, against 0.08-0.14 within).
const MAX_RING_RIM_APART: f64 = 0.15;

/// Half the side of the closing square that tells the print from shadows, as a share of
/// the dial's radius (real water-meter crops: MAE 0.0596 / 0.0593 / 0.0597 dial units at
/// 0.04 / 0.06 / 0.1).
const THIN_PRINT_SHARE: f64 = 0.06;

/// Room beyond the ring search's samples for the blur of its coarse grid (three of its
/// largest standard deviations, 6 px) and the bilinear neighbours.
const RING_BLUR_ROOM_PX: f64 = 24.0;

impl Reader {
    /// A reader for `spec`. Drawn and photo templates are prepared here.
    pub fn new(spec: GaugeSpec, options: ReadOptions) -> Result<Reader, ReadError> {
        let template = match spec.template {
            Template::None => None,
            _ => Some(PreparedTemplate::new(&spec, &options.template)?),
        };
        let pointer_contrast = PointerContrast::from_spec(&spec);
        Ok(Reader {
            tip_end: tip_end_of(&spec, pointer_contrast),
            pointer_contrast,
            tick_contrast: PointerContrast::of_print(spec.face.tick_color, spec.face.color),
            spec,
            options,
            template,
        })
    }

    /// The gauge type read.
    pub fn spec(&self) -> &GaugeSpec {
        &self.spec
    }

    /// Reads an image file; a file that cannot be decoded gives an `unread` reading.
    pub fn read_file(&self, path: &Path) -> Reading {
        let start = Instant::now();
        match load_rgb(path, &self.options.decode) {
            Ok(image) => {
                let decode_ms = ms_since(start);
                let mut reading = self.read(&image);
                reading
                    .timings_ms
                    .0
                    .insert(0, ("decode".to_string(), decode_ms));
                reading
            }
            Err(e) => {
                let mut t = Timings::default();
                t.push("decode", ms_since(start));
                Reading::unread(&self.spec.unit, e.to_string(), t, Evidence::default())
            }
        }
    }

    /// Reads a decoded image of one gauge (a zoomed view).
    ///
    /// A dial read without a template is read from a tight crop, so where its coloured
    /// pointer shows it small in a wider view, it is located first and read in its region.
    pub fn read(&self, image: &RgbImage) -> Reading {
        if self.template.is_none()
            && self.wide_colour_pointer()
            && let PointerContrast::Chroma { direction } = self.pointer_contrast
        {
            let start = Instant::now();
            let gray = gray_from_rgb(image);
            let region = locate_by_pointer(
                image,
                &gray,
                direction,
                self.pointer_footprint(),
                &self.options.locate,
            );
            let locate_ms = ms_since(start);
            let mut reading = match region {
                Some(region) => self.read_located(image, &region),
                // The ring's radial profile and the pointer's polar samples are coarse on
                // the smallest crops (92 px): read those enlarged.
                None if image.width().max(image.height()) < MIN_VIEW_SIDE_PX as u32 => {
                    self.read_resized(image, MIN_VIEW_SIDE_PX)
                }
                None => {
                    let mut reading = self.read_view(image, gray);
                    // A dial assumed centred fits a tight square crop of it (the real
                    // crops); in a view of another shape it is a guess.
                    let (w, h) = image.dimensions();
                    let square = w.max(h) as f64 <= TIGHT_CROP_ASPECT * w.min(h) as f64;
                    if reading.evidence.method == Some("centred-crop")
                        && reading.status == Status::Ok
                        && !square
                    {
                        reading.status = Status::Uncertain;
                        reading.reason = Some(
                            "no dial found: the dial was assumed centred in a view that is \
                             not a crop of it"
                                .to_string(),
                        );
                    }
                    reading
                }
            };
            reading
                .timings_ms
                .0
                .insert(0, ("locate".to_string(), locate_ms));
            return reading;
        }
        self.read_view(image, gray_from_rgb(image))
    }

    /// Reads the dial located in `region` of `image`, in the image's pixels.
    fn read_located(&self, image: &RgbImage, region: &DialRegion) -> Reading {
        let [x, y] = region.origin_px;
        let [w, h] = region.size_px;
        let crop = image::imageops::crop_imm(image, x, y, w, h).to_image();
        // Read at the size of the tight crops the templateless steps were made on (92-215
        // px): larger costs time and gains nothing, smaller is enlarged as those are.
        let side = (w.max(h) as f64).clamp(MIN_VIEW_SIDE_PX, LOCATED_SIDE_PX);
        let mut reading = self
            .read_resized(&crop, side)
            .from_crop([x as f64, y as f64], 1.0);
        // A crop assumed face on is how a tight crop without a rim is read; a dial located
        // in a wider view whose rim is not found in its region leans by an unknown angle
        // (200 simulated views: mean error 0.91 dial units this way, 0.21 where the rim was
        // found).
        if reading.evidence.method == Some("centred-crop") && reading.status == Status::Ok {
            reading.status = Status::Uncertain;
            reading.reason = Some(
                "the dial's rim was not found where the dial was located: its lean is unknown"
                    .to_string(),
            );
        }
        reading.evidence.located_px = Some([x, y, w, h]);
        reading
    }

    /// Reads `image` resized to a longer side of `long_side_px`, in `image`'s pixels.
    fn read_resized(&self, image: &RgbImage, long_side_px: f64) -> Reading {
        let (w, h) = image.dimensions();
        let k = long_side_px / w.max(h) as f64;
        if (k - 1.0).abs() < 1e-9 {
            return self.read_view(image, gray_from_rgb(image));
        }
        let (rw, rh) = (
            ((w as f64 * k).round() as u32).max(1),
            ((h as f64 * k).round() as u32).max(1),
        );
        let filter = if k < 1.0 {
            image::imageops::FilterType::Triangle
        } else {
            image::imageops::FilterType::CatmullRom
        };
        let resized = image::imageops::resize(image, rw, rh, filter);
        let k = rw as f64 / w as f64;
        self.read_view(&resized, gray_from_rgb(&resized))
            .from_crop([0.0, 0.0], k)
    }

    /// Reads an image that the dial fills, with its grey version `gray`.
    fn read_view(&self, image: &RgbImage, gray: GrayF32) -> Reading {
        let mut t = Timings::default();
        let mut ev = Evidence::default();
        let unit = self.spec.unit.as_str();
        let mut watch = Stopwatch::start();
        let (w, h) = image.dimensions();
        let mut circle_options = self.options.circle.clone();
        // A zoomed view: the dial fills most of the frame, so a circle under a quarter of
        // the short side is a hub, a lamp or a screw, not the dial (on the real water-meter
        // crops: 3.3 % unread with this floor, 20 % with 15 %).
        let short = w.min(h) as f64;
        // Without a template, a wide coloured pointer is read from a crop assumed centred
        // when no circle is found, its pivot then taken from the printed ring; a wrong small
        // circle costs more there than none (real crops: MAE 0.071 with a floor of 0.25,
        // 0.067 with 0.4).
        let floor = if self.template.is_none() && self.wide_colour_pointer() {
            0.4
        } else {
            0.25
        };
        circle_options.min_radius_px = short * floor;
        circle_options.max_radius_px = circle_options
            .max_radius_px
            .max(short * 0.5)
            .min(short * 0.75);
        // The Hough transform runs on a reduced image (its cost grows with pixels times
        // radii); the template match and the rim then refine at full resolution.
        let search_px = if self.template.is_some() {
            self.options.template.dial_search_px
        } else {
            self.options.dial_search_px
        };
        let k = (search_px / short).min(1.0);
        let circles: Vec<crate::dial::Circle> = if k < 1.0 {
            let small = crate::filter::resize(&gray, k);
            let mut o = circle_options.clone();
            o.min_radius_px = (o.min_radius_px * k).max(6.0);
            o.max_radius_px *= k;
            find_circles(&small, &o, DIAL_CANDIDATES)
                .into_iter()
                .map(|c| crate::dial::Circle {
                    center_px: [c.center_px[0] / k, c.center_px[1] / k],
                    radius_px: c.radius_px / k,
                    ..c
                })
                .collect()
        } else {
            find_circles(&gray, &circle_options, DIAL_CANDIDATES)
        };
        watch.lap(&mut t, "dial");
        let wide_colour_pointer = self.wide_colour_pointer();
        if self.template.is_none() && !wide_colour_pointer {
            return self.read_dial_hypotheses(image, &gray, circles, t, ev);
        }
        // With a template, the largest light-faced circle (the face inside its bezel); the
        // template match then finds the exact region. Without one, the best-supported
        // circle: on the real water-meter crops that is the printed ring (measured: 7.6 %
        // unread against 21 % with the face rule, whose choice there is often the hub).
        let picked = if self.template.is_some() {
            pick_dial(circles)
        } else {
            circles.into_iter().next()
        };
        let circle = match picked {
            Some(c) => c,
            // A wide coloured pointer's axis does not depend on the pivot's estimate, so a
            // crop of one dial can be read with the dial assumed centred in it.
            None if wide_colour_pointer && self.template.is_none() => {
                ev.method = Some("centred-crop");
                crate::dial::Circle {
                    center_px: [w as f64 / 2.0, h as f64 / 2.0],
                    radius_px: short * 0.46,
                    support: 0.0,
                    brighter_inside: true,
                }
            }
            None => return Reading::unread(unit, "no dial found (no circle in the image)", t, ev),
        };
        let rim = Rim {
            circle,
            keep_centre: false,
        };
        self.read_dial(image, &gray, &rim, t, ev, watch).reading
    }

    /// A dial read without a template and with a narrow pointer, tried about each of the
    /// best-supported circles in turn (a housing's outline, its shadow or a deep bezel can
    /// outvote the face's rim), each about its own centre too where a far printed ring
    /// moved the pivot and the reading failed, until one gives a reading whose geometry
    /// does not doubt the dial (its rim, printed ring and hub agreeing, one pointer); the
    /// first `ok`, else the first such `uncertain`, else the first `uncertain`, else the
    /// first circle's `unread` is returned, with the time of every attempt.
    fn read_dial_hypotheses(
        &self,
        image: &RgbImage,
        gray: &GrayF32,
        circles: Vec<crate::dial::Circle>,
        mut t: Timings,
        ev: Evidence,
    ) -> Reading {
        let unit = self.spec.unit.as_str();
        let mut tried: Vec<crate::dial::Circle> = Vec::new();
        let mut best: Option<(Reading, usize)> = None;
        // An `ok` reading, then one whose geometry does not doubt its dial (uncertain only
        // for the error it carries), then any reading.
        let rank = |r: &Reading, doubted: bool| match r.status {
            Status::Ok => 3,
            Status::Uncertain if !doubted => 2,
            Status::Uncertain => 1,
            Status::Unread => 0,
        };
        for circle in circles {
            if tried.len() >= DIAL_HYPOTHESES {
                break;
            }
            if tried.iter().any(|c| same_dial(c, &circle)) {
                continue;
            }
            tried.push(circle);
            // About the printed ring's centre where it lies far from the rim's, and if that
            // fails, about the rim's own: a scale printed on a sector pulls the ring's
            // search off, and a shadow's or housing's circle the rim's.
            for keep_rim_centre in [false, true] {
                let rim = Rim {
                    circle,
                    keep_centre: keep_rim_centre,
                };
                let attempt = self.read_dial(
                    image,
                    gray,
                    &rim,
                    Timings::default(),
                    ev.clone(),
                    Stopwatch::start(),
                );
                let mut reading = attempt.reading;
                reading.evidence.dial_hypothesis = Some(tried.len());
                for (stage, ms) in &reading.timings_ms.0 {
                    t.add(stage, *ms);
                }
                let r = rank(&reading, attempt.doubted);
                if best.as_ref().is_none_or(|b| r > b.1) {
                    best = Some((reading, r));
                }
                if r >= 2 || !attempt.ring_far {
                    break;
                }
            }
            if best.as_ref().is_some_and(|b| b.1 >= 2) {
                break;
            }
        }
        match best {
            Some((mut reading, _)) => {
                reading.timings_ms = t;
                reading
            }
            None => Reading::unread(unit, "no dial found (no circle in the image)", t, ev),
        }
    }

    /// Reads the dial whose rim is near `rim.circle`: its front view, pointer, value and
    /// status, and whether the geometry found doubts that the circle is the dial's rim (see
    /// [`Self::read_dial_hypotheses`]).
    fn read_dial(
        &self,
        image: &RgbImage,
        gray: &GrayF32,
        rim: &Rim,
        mut t: Timings,
        mut ev: Evidence,
        mut watch: Stopwatch,
    ) -> DialAttempt {
        let unit = self.spec.unit.as_str();
        let source = PolarSource { rgb: image, gray };
        let wide_colour_pointer = self.wide_colour_pointer();
        let circle = rim.circle;
        ev.dial_circle_px = Some([circle.center_px[0], circle.center_px[1], circle.radius_px]);
        let mut reasons: Vec<String> = Vec::new();
        // Whether the rim, ring or hub found argue against this being the dial's centre.
        let mut dial_doubted = false;
        // Whether the printed ring's centre, far from the rim's, moved the pivot.
        let mut ring_far = false;

        let mut map = match &self.template {
            Some(template) => {
                ev.method = Some("template");
                match rectify_by_template(
                    template,
                    gray,
                    &circle,
                    &self.options.template,
                    &mut t,
                    &mut ev,
                ) {
                    Ok(map) => map,
                    Err(reason) => {
                        // The design may differ from the template (a real gauge of the
                        // type): fall back to the rim's geometry, and say so.
                        ev.method = Some("rim-geometry (template failed)");
                        reasons.push(format!("{reason}; read from the dial's rim instead"));
                        let map = self.rectify_by_rim(gray, &circle);
                        watch.lap(&mut t, "rim");
                        map
                    }
                }
            }
            None => {
                if ev.method.is_none() {
                    ev.method = Some("rim-geometry");
                }
                let mut map = self.rectify_by_rim(gray, &circle);
                watch.lap(&mut t, "rim");
                // The printed ring is concentric with the dial's rim: far apart, one of the
                // two is something else (a housing's edge, a shadow's).
                let apart_from = |ring: &crate::ring::RingCentre, c: [f64; 2]| {
                    (ring.center_px[0] - c[0]).hypot(ring.center_px[1] - c[1]) / circle.radius_px
                };
                // A rim kept for its own centre is tried only after its ring was found far
                // from it (the same ring again: not sought).
                if !rim.keep_centre
                    && let Some(mut ring) = self.ring_centre(image, gray, &circle, &map)
                    // A whole, clear rim outweighs a ring centre far from it: a scale printed
                    // on a sector only (a square meter's arc) pulls the ring's search off.
                    && !(circle.support >= CLEAR_RIM_SUPPORT
                        && apart_from(&ring, circle.center_px) > MAX_RING_RIM_APART)
                {
                    let mut apart = apart_from(&ring, circle.center_px);
                    ring_far = apart > MAX_RING_RIM_APART;
                    if ev.method == Some("rim-geometry") && apart > MAX_RING_RIM_APART {
                        // The ring is the better of the two (simulated views: its centre
                        // within 0.1 of the radius, the circle's 0.16-0.55 off): seek the
                        // rim again about it, and keep what it finds if the two then agree.
                        let about_ring = crate::dial::Circle {
                            center_px: ring.center_px,
                            ..circle
                        };
                        if let Some(e) = rim_ellipse(gray, &about_ring) {
                            let refit = self.face_from_ellipse(&e);
                            if let Some(again) = self.ring_centre(image, gray, &about_ring, &refit)
                                && let now = apart_from(&again, e.center_px)
                                && now <= MAX_RING_RIM_APART
                            {
                                ev.method = Some("rim-geometry (rim sought again about the ring)");
                                ev.dial_circle_px =
                                    Some([e.center_px[0], e.center_px[1], e.semi_major_px]);
                                map = refit;
                                apart = now;
                                ring = again;
                            }
                        }
                    }
                    map = map.with_pivot_at(ring.center_px);
                    ev.ring_center_px = Some(ring.center_px);
                    if ev.method == Some("rim-geometry") && apart > MAX_RING_RIM_APART {
                        dial_doubted = true;
                        reasons.push(format!(
                            "the printed ring's centre is {:.0} % of the radius from the rim's: \
                             the circle found may not be the dial's rim",
                            apart * 100.0
                        ));
                    }
                }
                watch.lap(&mut t, "ring");
                map
            }
        };
        watch.restart();

        // Pointer.
        let spec = &self.spec;
        let p = &spec.pointer;
        let found = if wide_colour_pointer {
            self.find_pointer_blob(image, &map)
        } else if self.template.is_none() || ev.method != Some("template") {
            // Without the template's registration the pivot is the rim's (or the ring's)
            // centre, which a deep bezel, a housing's edge or a steep view moves off the
            // pointer's own; the hub, a small disc of known size, is where the pointer
            // turns. Each hub candidate's pointer search is scored and the best kept.
            let choice = self.find_pointer_band_about_hub(source, &map);
            if let Some(pivot) = choice.hub {
                map = map.with_pivot_at(pivot);
                ev.hub_center_px = Some(pivot);
            }
            if choice.found.is_ok() && !choice.has_hub {
                dial_doubted = true;
                reasons.push(
                    "no hub at the pivot the pointer was found about: the dial's centre may \
                     be wrong"
                        .into(),
                );
            }
            if let (Ok(found), Some(_)) = (&choice.found, choice.hub)
                && found.score < MOVED_PIVOT_MIN_SCORE
            {
                // A numeral's loop near a dark stroke can pass for a hub with a short
                // pointer; the hub's own pointer runs most of its length.
                dial_doubted = true;
                reasons.push(format!(
                    "the pointer found about the hub covers only {:.0} % of its length",
                    found.score * 100.0
                ));
            }
            if choice.found.is_ok() && choice.far {
                dial_doubted = true;
                reasons.push(
                    "the pointer turns about a hub far from the rim's centre: the rim found \
                     may not be the dial's"
                        .into(),
                );
            }
            choice.found
        } else {
            self.find_pointer_band(source, &map)
        };
        watch.lap(&mut t, "pointer");
        ev.image_from_face_mm = Some(map.image_from_face_mm.to_rows());
        let mut center_px = map.image_from_face_mm.apply([0.0, 0.0]);
        let found = match found {
            Ok(f) => f,
            Err(reason) => {
                return DialAttempt {
                    reading: Reading::unread(unit, reason, t, ev),
                    doubted: dial_doubted,
                    ring_far,
                };
            }
        };
        ev.pointer_scores = Some([found.score, found.second_score]);
        let mut angle = found.angle_deg;
        let mut pointer_sigma_deg = found.sigma_deg;
        let pointer_width_deg = found.width_deg;
        let step = self.options.pointer_step_deg;
        let (best_score, second, coarse) = (found.score, found.second_score, found.angle_deg);
        // Scale lines near the pointer.
        let mut scale_angle = angle;
        let mut tick_sigma_deg = 0.0;
        if self.options.use_ticks && self.template.is_some() {
            let f = &spec.face;
            let r_outer = f.scale_radius * spec.dial_diameter_mm / 2.0;
            let len = f.minor_tick_mm;
            let tick_rows = 8;
            let tick_radii: Vec<f64> = (0..tick_rows)
                .map(|i| r_outer - len * (0.15 + 0.7 * i as f64 / (tick_rows - 1) as f64))
                .collect();
            let div_deg =
                spec.sweep_deg() / ((spec.scale.max - spec.scale.min) / spec.scale.minor_division);
            let span = div_deg * 4.0;
            let tstep = self.options.tick_step_deg.min(div_deg / 8.0);
            let tcols = (2.0 * span / tstep).round() as usize;
            let tick_polar = sample_polar(
                source,
                self.tick_contrast.needs_colour(),
                &map,
                angle - span,
                tstep,
                tcols,
                &tick_radii,
            );
            let tick_width_deg = (f.minor_tick_width_mm / r_outer).to_degrees();
            let bg = (tick_width_deg * 3.0).max(div_deg * 0.4).min(div_deg * 0.8);
            let detected = detect_ticks(
                &tick_polar,
                self.tick_contrast,
                bg,
                SHARP_TICK_COLUMNS * tstep,
            );
            let fit = match_ticks(spec, &detected, 0.35);
            let corr = correct_with_ticks(
                spec,
                &fit,
                angle,
                pointer_width_deg.max(tick_width_deg) * 1.5,
                3.5,
            );
            ev.ticks = Some([detected.len(), corr.ticks_used]);
            let disagreement = wrap_deg(corr.scale_angle_deg - angle).abs();
            if corr.ticks_used >= 2 {
                if self.options.tick_correction && disagreement < div_deg * 0.6 {
                    scale_angle = corr.scale_angle_deg;
                    tick_sigma_deg = corr.residual_deg / (corr.ticks_used as f64).sqrt();
                } else if disagreement > div_deg * TICK_DISAGREEMENT_DIVISIONS {
                    reasons.push(format!(
                        "the scale lines beside the pointer put it {:.2} divisions from where \
                         the registered scale does",
                        disagreement / div_deg
                    ));
                }
            }
            watch.lap(&mut t, "scale");
        }

        // Without a homography, a round rim does not show how the gauge is turned on its
        // mount (its roll); the printed scale does where its ticks can be told apart. A wide
        // pointer's own scatter term holds its dials' (calibrated on the real crops).
        let mut roll_sigma_deg = 0.0;
        if ev.method != Some("template") && !wide_colour_pointer {
            roll_sigma_deg = MOUNTING_ROLL_SIGMA_DEG;
            if self.options.use_ticks
                && let Some((roll, recentred, ring_mm)) =
                    self.scale_roll(source, &map, angle, pointer_width_deg)
            {
                // About the ticks' own centre the pointer is measured again: its angle
                // about the pivot before carries that pivot's error, the turn does not.
                let again = recentred.map(|m| (self.find_pointer_band(source, &m), m));
                // A turn fitted with a stretch holds the ticks as seen about this pivot,
                // its error included: the pointer then counts where it crosses their ring,
                // which that error moves alike (its direction it does not).
                let (pointer, pointer_sigma) = match &again {
                    Some((Ok(f), _)) if f.score >= self.options.min_pointer_score => {
                        (f, f.sigma_deg)
                    }
                    _ => (&found, pointer_sigma_deg),
                };
                let (seen, at) = match roll.stretch {
                    Some(_) => {
                        let seen = pointer.crossing_deg(ring_mm);
                        (seen, roll.spec_angle(seen))
                    }
                    None => (pointer.angle_deg, roll.spec_direction(pointer.angle_deg)),
                };
                let take = match again {
                    Some((Ok(f), m)) if f.score >= self.options.min_pointer_score => {
                        angle = f.angle_deg;
                        pointer_sigma_deg = pointer_sigma;
                        center_px = m.image_from_face_mm.apply([0.0, 0.0]);
                        ev.image_from_face_mm = Some(m.image_from_face_mm.to_rows());
                        ev.method = Some("rim-geometry (pivot at the ticks' centre)");
                        true
                    }
                    // The pointer not found again about that centre: no turn to trust.
                    Some(_) => false,
                    None => true,
                };
                if take {
                    scale_angle = at;
                    roll_sigma_deg = if roll.stretch.is_some() {
                        roll.sigma_at(at)
                    } else {
                        roll.direction_sigma_at(at)
                    };
                    ev.scale_roll_deg = Some(seen - at);
                }
            }
            watch.lap(&mut t, "scale");
        }

        // Value, uncertainty, status.
        let value = match spec.value_from_angle(scale_angle) {
            Some(v) => v,
            None => {
                // Just past an end stop reads as that end, with doubt.
                let to_start = wrap_deg(scale_angle - spec.start_angle_deg()).abs();
                let to_end = wrap_deg(scale_angle - spec.end_angle_deg()).abs();
                if to_start.min(to_end) < 6.0 {
                    reasons.push("pointer rests beyond the end of the scale".into());
                    if to_start < to_end {
                        spec.scale.min
                    } else {
                        spec.scale.max
                    }
                } else {
                    return DialAttempt {
                        reading: Reading::unread(
                            unit,
                            format!("pointer at {scale_angle:.1} deg lies outside the scale"),
                            t,
                            ev,
                        ),
                        doubted: dial_doubted,
                        ring_far,
                    };
                }
            }
        };
        let slope = value_per_degree(spec, scale_angle);
        let homography_sigma_deg = ev
            .homography_rms_px
            .map(|rms| {
                let px_per_mm = self.template.as_ref().map(|t| t.px_per_mm).unwrap_or(1.0);
                let inliers = ev.homography_inliers.map(|i| i[1]).unwrap_or(4).max(4) as f64;
                (rms / px_per_mm / (p.length_mm * 0.6) / (inliers / 4.0).sqrt()).to_degrees()
            })
            .unwrap_or(0.0);
        // Without a homography the rim's ellipse leaves the roll and the pivot less certain,
        // and the more so the more the dial leans away: an ellipse fixes the face's map only
        // up to a rotation, and the one taken (the symmetric) turns the face by up to half
        // of one minus the axis ratio, radians, as the lean's direction goes round.
        let geometry_sigma_deg: f64 = if self.template.is_none() {
            let lean_deg = (1.0 - map.axis_ratio()).to_degrees() / 2.0 / 2f64.sqrt();
            (0.25 + lean_deg * lean_deg).sqrt()
        } else {
            0.0
        };
        let sigma_deg = (pointer_sigma_deg.powi(2)
            + tick_sigma_deg.powi(2)
            + homography_sigma_deg.powi(2)
            + geometry_sigma_deg.powi(2)
            + roll_sigma_deg.powi(2)
            + (step * 0.05).powi(2))
        .sqrt();
        let uncertainty = sigma_deg * slope;
        if let Some(doubt) = &found.doubt {
            reasons.push(doubt.clone());
        }
        if second >= self.options.ambiguity_ratio * best_score {
            // Two pointers about one pivot: no reading to prefer this circle's for.
            dial_doubted = true;
            let other = found.second_angle_deg.unwrap_or(f64::NAN);
            reasons.push(format!(
                "two pointer candidates, at {:.1} and {:.1} deg",
                wrap_deg(coarse),
                wrap_deg(other)
            ));
        }
        let max_ok = self.options.max_ok_uncertainty_divisions * spec.scale.minor_division;
        if uncertainty > max_ok {
            reasons.push(format!(
                "uncertainty {uncertainty:.3} {unit} exceeds {max_ok:.3} {unit}"
            ));
        }
        watch.lap(&mut t, "value");
        let reading = Reading {
            status: if reasons.is_empty() {
                Status::Ok
            } else {
                Status::Uncertain
            },
            value: Some(value),
            unit: unit.to_string(),
            uncertainty: Some(uncertainty),
            reason: if reasons.is_empty() {
                None
            } else {
                Some(reasons.join("; "))
            },
            pointer_angle_deg: Some(wrap_deg(angle)),
            center_px,
            timings_ms: t,
            evidence: ev,
        };
        DialAttempt {
            reading,
            doubted: dial_doubted,
            ring_far,
        }
    }

    /// The pivot of a dial read without a template: the centre of its printed ring of ticks
    /// and numerals ([`crate::ring`]) near the circle's, a coloured pointer masked out.
    /// On the real water-meter crops this is where most of the error went: their dials are
    /// off the crops' centres by 7 % of the side on average, and the circle is often missed.
    fn ring_centre(
        &self,
        image: &RgbImage,
        gray: &crate::gray::GrayF32,
        circle: &crate::dial::Circle,
        map: &FaceToImage,
    ) -> Option<crate::ring::RingCentre> {
        let short = image.width().min(image.height()) as f64;
        let search_radius_px = short * 0.15;
        let max_radius_px =
            crate::ring::RingSearch::for_dial(circle.radius_px, search_radius_px).max_radius_px;
        // Only the part of the view the search can sample, with room for the closing's
        // window and the coarse grid's blur, is filtered: the same values there as over
        // the whole view, at a fraction of the cost when the dial is small in it.
        let margin = search_radius_px
            + max_radius_px
            + circle.radius_px * THIN_PRINT_SHARE
            + RING_BLUR_ROOM_PX;
        let c = circle.center_px;
        let (gray, [x0, y0]) = crate::filter::crop(
            gray,
            [c[0] - margin, c[1] - margin],
            [c[0] + margin, c[1] + margin],
        )?;
        // The rings are ellipses of the rim's shape when the dial is seen at an angle.
        let m = map.image_from_face_mm.0;
        let search = crate::ring::RingSearch::for_dial(circle.radius_px, search_radius_px)
            .with_ellipse([[m[(0, 0)], m[(0, 1)]], [m[(1, 0)], m[(1, 1)]]]);
        let half = ((circle.radius_px * THIN_PRINT_SHARE).round() as usize).max(1);
        let dark = crate::ring::thin_print_darkness(&gray, half);
        let weight = match self.pointer_contrast {
            PointerContrast::Chroma { direction } => {
                let (cw, ch) = (gray.width() as usize, gray.height() as usize);
                let (iw, x0) = (image.width() as usize, x0 as usize);
                let raw = image.as_raw();
                let mut weights = Vec::with_capacity(cw * ch);
                for y in y0 as usize..y0 as usize + ch {
                    let row = &raw[(y * iw + x0) * 3..(y * iw + x0 + cw) * 3];
                    weights.extend(row.chunks_exact(3).map(|p| {
                        let p = [p[0], p[1], p[2]].map(|v| v as f32 / 255.0);
                        let like = crate::pointer::chroma_likeness(p, direction);
                        if like < 0.2 { 1.0 } else { 0.0 }
                    }));
                }
                Some(
                    crate::gray::GrayF32::from_raw(cw as u32, ch as u32, weights)
                        .expect("one sample per pixel"),
                )
            }
            _ => None,
        };
        let guess = [c[0] - x0, c[1] - y0];
        crate::ring::print_ring_centre(&dark, weight.as_ref(), guess, &search).map(|r| {
            crate::ring::RingCentre {
                center_px: [r.center_px[0] + x0, r.center_px[1] + y0],
                ..r
            }
        })
    }

    /// The turn of the printed scale ([`crate::scale::scale_roll`]) about the pivot of `map`,
    /// or about the centre its ticks point to: a pivot a few pixels off leaves the tick
    /// ring off-centre in the band, which then misses the ticks over part of the turn and
    /// spreads the rest (one side's divisions wider than the other's). Where the ticks seen
    /// hold a turn beside that spread but too few of them for it to count, the band is read
    /// again about the centre the spread tells (a few times while it still moves), and the
    /// turn found there must match [`MIN_RECENTRED_TICK_SHARE`] of the ticks; the map about
    /// that centre comes with it.
    fn scale_roll(
        &self,
        source: PolarSource,
        map: &FaceToImage,
        pointer_deg: f64,
        pointer_width_deg: f64,
    ) -> Option<(crate::scale::ScaleRoll, Option<FaceToImage>, f64)> {
        // Faint ticks first: thin minor ticks then count. Where they hold no turn (more
        // marks that are not ticks, a rival turn as good), the clear ones alone may (on the
        // 700 unseen-design views of `bench read`, either order beats either alone). Both
        // are read off one sampling of the band.
        let thresholds = [TickThreshold::Faint, TickThreshold::Fixed];
        let reader = self.tick_band_reader(source, map);
        let [faint_k, fixed_k] = reader.scales(&thresholds);
        let roll_from = |threshold, band| {
            self.scale_roll_from(source, map, pointer_deg, pointer_width_deg, threshold, band)
        };
        let faint = reader.sample_band(faint_k);
        roll_from(
            TickThreshold::Faint,
            faint.ticks(TickThreshold::Faint, pointer_deg, pointer_width_deg),
        )
        .or_else(|| {
            // The same samples where the clear ticks chose the same scale.
            let fixed = if fixed_k == faint_k {
                faint
            } else {
                reader.sample_band(fixed_k)
            };
            roll_from(
                TickThreshold::Fixed,
                fixed.ticks(TickThreshold::Fixed, pointer_deg, pointer_width_deg),
            )
        })
    }

    /// [`Self::scale_roll`] from the ticks of `band`, seen about the pivot of `map` with
    /// `threshold`.
    fn scale_roll_from(
        &self,
        source: PolarSource,
        map: &FaceToImage,
        pointer_deg: f64,
        pointer_width_deg: f64,
        threshold: TickThreshold,
        band: TickBand,
    ) -> Option<(crate::scale::ScaleRoll, Option<FaceToImage>, f64)> {
        let spec = &self.spec;
        // The minor ticks' middle radius in the map's millimetres at the band's scale `k`.
        let band_mm = |k: f64| {
            k * (spec.face.scale_radius * spec.dial_diameter_mm / 2.0
                - 0.5 * spec.face.minor_tick_mm)
        };
        let k = band.k;
        let first = band.roll(spec, RECENTRE_TICK_SHARE)?;
        let minor_ticks = spec
            .minor_tick_values()
            .into_iter()
            .filter(|&v| spec.angle_from_value(v).is_some())
            .count() as f64;
        if first.matched_constant as f64 >= MIN_ROLL_TICK_SHARE * minor_ticks {
            return Some((first, None, band_mm(k)));
        }
        let ring_mm = k * spec.face.scale_radius * spec.dial_diameter_mm / 2.0;
        let mut map = *map;
        let mut centre = first.ticks_centre_mm(ring_mm)?;
        let mut found = None;
        for _ in 0..RECENTRE_ROUNDS {
            map = map.with_pivot_at(map.image_from_face_mm.apply(centre)?);
            let band = self.tick_band(source, &map, pointer_deg, pointer_width_deg, threshold);
            let Some(roll) = band.roll(spec, MIN_RECENTRED_TICK_SHARE) else {
                break;
            };
            let next = roll.ticks_centre_mm(ring_mm);
            let moved_deg = roll.pivot_terms_deg.map_or(0.0, |t| t[0].hypot(t[1]));
            found = Some((roll, Some(map), band_mm(band.k)));
            match next {
                Some(c) if moved_deg > RECENTRED_TERMS_DEG => centre = c,
                _ => break,
            }
        }
        found
    }

    /// How the printed scale's tick band is read about the pivot of `map` ([`TickBandReader`]).
    fn tick_band_reader<'a>(
        &'a self,
        source: PolarSource<'a>,
        map: &'a FaceToImage,
    ) -> TickBandReader<'a> {
        let spec = &self.spec;
        let f = &spec.face;
        let r_outer = f.scale_radius * spec.dial_diameter_mm / 2.0;
        let div_deg =
            spec.sweep_deg() / ((spec.scale.max - spec.scale.min) / spec.scale.minor_division);
        let tick_width_deg = (f.minor_tick_width_mm / r_outer).to_degrees();
        // A tick is as wide as the spec draws it plus the blur of a lens and a sensor; a
        // wider run is an arc, a band or a numeral (and never more than half a division).
        let px_per_mm = map.px_per_mm();
        let widest_px = f.major_tick_width_mm.max(f.minor_tick_width_mm) * px_per_mm;
        let widest_deg = ((widest_px + TICK_BLUR_PX) / (r_outer * px_per_mm).max(1.0)).to_degrees();
        TickBandReader {
            spec,
            source,
            map,
            contrast: self.tick_contrast,
            step_deg: self.options.tick_step_deg,
            r_outer,
            div_deg,
            tick_width_deg,
            background_deg: (tick_width_deg * 3.0).max(div_deg * 0.4).min(div_deg * 0.8),
            widest_deg: widest_deg.min(div_deg * 0.5),
        }
    }

    /// The ticks seen about the pivot of `map` with `threshold` at the band's scale that
    /// suits it best ([`TickBandReader`]).
    fn tick_band(
        &self,
        source: PolarSource,
        map: &FaceToImage,
        pointer_deg: f64,
        pointer_width_deg: f64,
        threshold: TickThreshold,
    ) -> TickBand {
        let reader = self.tick_band_reader(source, map);
        let [k] = reader.scales(&[threshold]);
        reader
            .sample_band(k)
            .ticks(threshold, pointer_deg, pointer_width_deg)
    }

    /// The pointer's share of the dial's area (hub and blade, the blade as a wedge) and
    /// its tip's distance from the pivot over the dial's radius.
    fn pointer_footprint(&self) -> PointerFootprint {
        let p = &self.spec.pointer;
        let hub_r = p.hub_diameter_mm / 2.0;
        let blade = (p.length_mm - hub_r).max(0.0) * p.width_mm / 2.0;
        let dial_r = self.spec.dial_diameter_mm / 2.0;
        PointerFootprint {
            cover: (std::f64::consts::PI * hub_r * hub_r + blade)
                / (std::f64::consts::PI * dial_r * dial_r),
            reach: p.length_mm / dial_r,
        }
    }

    /// Whether the pointer is a wide coloured wedge or teardrop, found as a blob.
    fn wide_colour_pointer(&self) -> bool {
        let p = &self.spec.pointer;
        matches!(self.pointer_contrast, PointerContrast::Chroma { .. })
            && p.width_mm > 0.3 * p.length_mm
    }

    /// A wide coloured pointer: the principal axis of its blob over the dial.
    fn find_pointer_blob(
        &self,
        image: &RgbImage,
        map: &FaceToImage,
    ) -> Result<PointerFound, String> {
        let PointerContrast::Chroma { direction } = self.pointer_contrast else {
            return Err("pointer not found (the blob method needs a coloured pointer)".into());
        };
        let blob = pointer_blob(&self.spec, direction, self.tip_end, |face_mm| {
            map.image_from_face_mm
                .apply(face_mm)
                .and_then(|q| crate::polar::bilinear_rgb(image, q))
        })
        .ok_or("pointer not found (no pointer-coloured area on the dial)")?;
        let p = &self.spec.pointer;
        // The blob should be about the pointer's size: far smaller or larger is something else.
        let expected_mm2 = p.length_mm * p.width_mm * 0.5
            + std::f64::consts::PI * (p.hub_diameter_mm / 2.0).powi(2);
        if blob.area_mm2 < expected_mm2 * 0.25 || blob.area_mm2 > expected_mm2 * 4.0 {
            return Err(format!(
                "pointer not found (the coloured area is {:.0} % of the pointer's)",
                blob.area_mm2 / expected_mm2 * 100.0
            ));
        }
        if blob.elongation < 1.15 {
            return Err("pointer not found (the coloured area has no clear axis)".into());
        }
        // Two estimates of the direction: the blob's axis (free of the pivot, but pulled
        // by an uneven outline or a lit side of a raised pointer) and the direction from
        // the pointer's own pivot to its tip. The tip's is the reading (real crops: MAE
        // 0.064; the mean of the two, taken while the tip's pivot was the printed ring's
        // centre, 0.067); their disagreement is a measure of its error.
        let disagreement = wrap_deg(blob.tip_angle_deg - blob.angle_deg);
        let angle = if disagreement.is_finite() {
            blob.tip_angle_deg
        } else {
            blob.angle_deg
        };
        let sigma = (blob.angle_sigma_deg.powi(2)
            + (disagreement.abs() / 2.0).powi(2)
            + TIP_SCATTER_DEG.powi(2))
        .sqrt();
        // The tip found must lie about the pointer's length from the pivot: far short of
        // it, the pivot sits along the blade or the ends were taken the wrong way round
        // (a hub hidden under a plate, a dial assumed centred in its crop), and the
        // direction may be half a turn off.
        let doubt = (blob.tip_reach_mm < MIN_TIP_REACH * p.length_mm).then(|| {
            format!(
                "the pointer's tip lies {:.0} % of its length from the pivot: its ends or its pivot are in doubt",
                blob.tip_reach_mm / p.length_mm * 100.0
            )
        });
        // Ends in doubt: the truth may lie half a turn away, and a 50/50 choice between two
        // directions 180 degrees apart has a standard deviation of 90.
        let sigma = if doubt.is_some() {
            sigma.max(90.0)
        } else {
            sigma
        };
        Ok(PointerFound {
            angle_deg: angle,
            sigma_deg: if sigma.is_finite() { sigma } else { 90.0 },
            score: 1.0,
            second_score: 0.0,
            second_angle_deg: None,
            width_deg: (p.width_mm / (p.length_mm * 0.6)).to_degrees(),
            // The tip's direction from the pivot: a line through it.
            line_offset_mm: 0.0,
            doubt,
        })
    }

    /// [`Self::find_pointer_band`] about the map's pivot and about each hub candidate near
    /// it ([`hub_candidates`]): a pivot with the hub's disc at it beats one without, then
    /// the pointer that covers more of its length, the map's own pivot on a tie. Hubs
    /// farther than a third of the pointer's length are tried only when no pointer with a
    /// hub turned up nearer, and only one with a hub at it is taken from there.
    fn find_pointer_band_about_hub(&self, source: PolarSource, map: &FaceToImage) -> PivotChoice {
        let (image, gray) = (source.rgb, source.gray);
        let p = &self.spec.pointer;
        let near_mm = p.length_mm / 3.0;
        let reach_mm = near_mm.max(self.spec.dial_diameter_mm / 2.0 * HUB_REACH);
        let hubs = hub_candidates(gray, map, p.hub_diameter_mm / 2.0, reach_mm);
        let px_per_mm = map.px_per_mm();
        let centre = map
            .image_from_face_mm
            .apply([0.0, 0.0])
            .unwrap_or([0.0, 0.0]);
        let is_far = |h: &HubCandidate| {
            (h.center_px[0] - centre[0]).hypot(h.center_px[1] - centre[1]) > near_mm * px_per_mm
        };
        let score = |r: &Result<PointerFound, String>| r.as_ref().map_or(0.0, |f| f.score);
        // A coloured pointer under tinted light (or a camera's white balance) can lose its
        // hue; one that is also much lighter or darker than the face is then sought by its
        // brightness.
        let mut contrasts = vec![self.pointer_contrast];
        if let Some(by_light) = self.luminance_fallback() {
            contrasts.push(by_light);
        }
        let mut best = PivotChoice {
            found: Err("pointer not found".to_string()),
            hub: None,
            has_hub: false,
            far: false,
        };
        let consider = |best: &mut PivotChoice,
                        found: Result<PointerFound, String>,
                        hub: Option<&HubCandidate>,
                        m: &FaceToImage| {
            let pivot = m.image_from_face_mm.apply([0.0, 0.0]);
            let clear = pivot.is_some_and(|p| hubs.iter().any(|h| h.is_clear() && h.covers(p)));
            // The rim's own centre is confirmed by either sign of a hub; a pivot moved
            // onto a candidate needs both, a clear circle of the hub's colour (a numeral's
            // dark stroke or a glyph's loop alone has misled it).
            let has_hub = found.is_ok()
                && match hub {
                    None => clear || self.hub_at(image, m),
                    Some(h) => {
                        h.is_clear() && (h.support >= WHOLE_HUB_SUPPORT || self.hub_at(image, m))
                    }
                };
            let far = hub.is_some_and(is_far);
            let better = match (&best.found, has_hub, best.has_hub) {
                _ if far && !has_hub => false,
                (Err(_), _, _) => found.is_ok() || hub.is_none(),
                (Ok(_), true, false) => found.is_ok(),
                (Ok(_), false, true) => false,
                (Ok(_), _, _) => score(&found) > score(&best.found) + HUB_MARGIN,
            };
            if better {
                *best = PivotChoice {
                    found,
                    hub: hub.map(|h| h.center_px),
                    has_hub,
                    far,
                };
            }
        };
        for far in [false, true] {
            for &contrast in &contrasts {
                if !far {
                    let found = self.find_pointer_band_by(source, map, contrast);
                    consider(&mut best, found, None, map);
                }
                for hub in hubs.iter().filter(|h| is_far(h) == far) {
                    let moved = (*map).with_pivot_at(hub.center_px);
                    let found = self.find_pointer_band_by(source, &moved, contrast);
                    consider(&mut best, found, Some(hub), &moved);
                }
                if best.found.is_ok() && best.has_hub {
                    return best;
                }
            }
        }
        best
    }

    /// Whether the pivot of `map` sits on a disc of the hub's size that stands out from
    /// the face as the spec's hub colour does (the pointer's colour when it names none):
    /// a pointer turns about its hub, and a pivot put on the blade (a wrong rim) has none.
    fn hub_at(&self, image: &RgbImage, map: &FaceToImage) -> bool {
        let p = &self.spec.pointer;
        let hub_color = p.hub_color.unwrap_or(p.color);
        let contrast = PointerContrast::between(hub_color, self.spec.face.color);
        let hub_r = p.hub_diameter_mm / 2.0;
        let sample = |r_mm: f64, n: usize| -> Vec<[f32; 3]> {
            (0..n)
                .filter_map(|k| {
                    let a = k as f64 / n as f64 * std::f64::consts::TAU;
                    let q = map
                        .image_from_face_mm
                        .apply([r_mm * a.cos(), r_mm * a.sin()])?;
                    crate::polar::bilinear_rgb(image, q)
                })
                .collect()
        };
        let mut inside = sample(0.0, 1);
        inside.extend(sample(hub_r * 0.35, 6));
        inside.extend(sample(hub_r * 0.65, 12));
        let mut outside = sample(hub_r * 1.8, 24);
        outside.extend(sample(hub_r * 2.4, 24));
        if inside.len() < 10 || outside.len() < 24 {
            return false;
        }
        let measure = |px: &[f32; 3]| match contrast {
            PointerContrast::Chroma { direction } => {
                crate::pointer::chroma_likeness(*px, direction)
            }
            _ => crate::pointer::luma(*px),
        };
        let median = |v: &[[f32; 3]]| {
            let mut m: Vec<f32> = v.iter().map(measure).collect();
            m.sort_by(|a, b| a.total_cmp(b));
            m[m.len() / 2]
        };
        let (i, o) = (median(&inside), median(&outside));
        match contrast {
            PointerContrast::Dark => i < o - HUB_CONTRAST,
            PointerContrast::Light => i > o + HUB_CONTRAST,
            PointerContrast::Chroma { .. } => i > o + 2.0 * HUB_CONTRAST,
        }
    }

    /// For a chromatic pointer much lighter or darker than the face (a quarter of the grey
    /// range), the luminance contrast that also tells it apart.
    fn luminance_fallback(&self) -> Option<PointerContrast> {
        if !matches!(self.pointer_contrast, PointerContrast::Chroma { .. }) {
            return None;
        }
        let luma =
            |c: gaugebot_gauge::spec::Color| crate::pointer::luma(c.0.map(|v| v as f32 / 255.0));
        let (pointer, face) = (luma(self.spec.pointer.color), luma(self.spec.face.color));
        ((pointer - face).abs() >= 0.25).then_some(if pointer < face {
            PointerContrast::Dark
        } else {
            PointerContrast::Light
        })
    }

    /// A needle or narrow pointer: the pivot-constrained Hough of its likeness, then the
    /// least-squares axis.
    fn find_pointer_band(
        &self,
        source: PolarSource,
        map: &FaceToImage,
    ) -> Result<PointerFound, String> {
        self.find_pointer_band_by(source, map, self.pointer_contrast)
    }

    /// [`Self::find_pointer_band`] with the pointer told from the face by `contrast`.
    fn find_pointer_band_by(
        &self,
        source: PolarSource,
        map: &FaceToImage,
        contrast: PointerContrast,
    ) -> Result<PointerFound, String> {
        let spec = &self.spec;
        let p = &spec.pointer;
        let r_in = (p.hub_diameter_mm * 0.5 * 1.2)
            .max(p.length_mm * 0.3)
            .max(p.tail_mm * 1.1);
        let r_out = p.length_mm * 0.88;
        let r_in = r_in.min(r_out * 0.7);
        let rows = 24;
        let radii: Vec<f64> = (0..rows)
            .map(|i| r_in + (r_out - r_in) * i as f64 / (rows - 1) as f64)
            .collect();
        let step = self.options.pointer_step_deg;
        let columns = (360.0 / step).round() as usize;
        let polar = sample_polar(
            source,
            contrast.needs_colour(),
            map,
            0.0,
            step,
            columns,
            &radii,
        );
        // Background window: a few pointer widths of arc at mid-band.
        let mid = (r_in + r_out) / 2.0;
        let pointer_width_deg = (p.width_mm.max(0.3) / mid).to_degrees();
        let background_deg = (pointer_width_deg * 3.0 + (1.0 / mid).to_degrees() * 2.0).max(3.0);
        let depth = depths(&polar, contrast, background_deg);
        let like = likeness_from_depths(&depth, contrast);
        let scores = column_scores(&like, rows, columns, 0.3);
        let separation = ((pointer_width_deg * 4.0).max(6.0) / step).round() as usize;
        let candidates = peaks(&scores, separation, true, 2);
        let Some(&(best_col, best_score)) = candidates.first() else {
            return Err("pointer not found".into());
        };
        let second = candidates.get(1).copied();
        if best_score < self.options.min_pointer_score {
            return Err(format!(
                "pointer not found (best candidate covers {:.0} % of its length)",
                best_score * 100.0
            ));
        }
        let coarse = polar.angle_deg(best_col);
        // A strip a pointer width and a sample to either side of the coarse ray.
        let half_width_mm = p.width_mm.max(0.3) + mid * step.to_radians();
        let axis = fit_axis(&polar, &like, &depth, coarse, half_width_mm, 0.3)
            .ok_or("pointer not found (too few pointer pixels to fit its axis)")?;
        let pivot_tolerance_mm = (p.width_mm * 2.0).max(spec.dial_diameter_mm * 0.03);
        if axis.pivot_offset_mm > pivot_tolerance_mm {
            return Err(format!(
                "pointer line misses the pivot by {:.1} mm",
                axis.pivot_offset_mm
            ));
        }
        Ok(PointerFound {
            angle_deg: axis.angle_deg,
            sigma_deg: axis.angle_sigma_deg,
            score: best_score,
            second_score: second.map(|c| c.1).unwrap_or(0.0),
            second_angle_deg: second.map(|c| polar.angle_deg(c.0)),
            width_deg: pointer_width_deg,
            line_offset_mm: axis.line_offset_mm,
            doubt: None,
        })
    }

    /// Front view from the dial's rim: the ellipse a circle makes when seen at an angle,
    /// undone by the affine map that turns it back into the dial's circle (roll assumed 0);
    /// the circle itself, taken face on, where no fitting ellipse is found.
    fn rectify_by_rim(
        &self,
        gray: &crate::gray::GrayF32,
        circle: &crate::dial::Circle,
    ) -> FaceToImage {
        match rim_ellipse(gray, circle) {
            Some(e) => self.face_from_ellipse(&e),
            None => self.face_from_ellipse(&crate::dial::Ellipse {
                center_px: circle.center_px,
                semi_major_px: circle.radius_px,
                semi_minor_px: circle.radius_px,
                angle_rad: 0.0,
            }),
        }
    }

    /// The affine map taking the dial's face (millimetres about the pivot) onto `e`.
    fn face_from_ellipse(&self, e: &crate::dial::Ellipse) -> FaceToImage {
        let radius_mm = self.spec.dial_diameter_mm / 2.0;
        let (c, a, b, phi) = (e.center_px, e.semi_major_px, e.semi_minor_px, e.angle_rad);
        // image = c + R(phi) diag(a, b) R(-phi) * (face_mm / radius_mm)
        let (s, co) = phi.sin_cos();
        let r = nalgebra::Matrix2::new(co, -s, s, co);
        let m = r * nalgebra::Matrix2::new(a / radius_mm, 0.0, 0.0, b / radius_mm) * r.transpose();
        let h = nalgebra::Matrix3::new(
            m[(0, 0)],
            m[(0, 1)],
            c[0],
            m[(1, 0)],
            m[(1, 1)],
            c[1],
            0.0,
            0.0,
            1.0,
        );
        FaceToImage {
            image_from_face_mm: Homography(h),
        }
    }
}

/// How much more of its length a pointer found about a hub candidate must cover than the
/// one found about the rim's centre for the hub to be taken.
const HUB_MARGIN: f64 = 0.05;

/// How much the hub's disc must stand out from the face around it: grey levels (0..1),
/// twice as much chroma likeness for a coloured hub.
const HUB_CONTRAST: f32 = 0.08;

/// The blob of a wide coloured pointer of chromaticity `direction` over the dial, its
/// colours sampled at face millimetres (pivot at the origin, `+y` down) by `sample`.
fn pointer_blob(
    spec: &GaugeSpec,
    direction: [f32; 3],
    tip: TipEnd,
    sample: impl Fn([f64; 2]) -> Option<[f32; 3]>,
) -> Option<crate::pointer::BlobAxis> {
    let r = spec.dial_diameter_mm / 2.0;
    let n = 72;
    let cell = 2.0 * r / n as f64;
    let mut pts = Vec::with_capacity(n * n);
    for j in 0..n {
        for i in 0..n {
            let x = -r + (i as f64 + 0.5) * cell;
            let y = -r + (j as f64 + 0.5) * cell;
            if x.hypot(y) > r * 0.92 {
                continue;
            }
            let like = sample([x, y])
                .map(|px| crate::pointer::chroma_likeness(px, direction))
                .unwrap_or(0.0);
            pts.push((x, y, like));
        }
    }
    // A faded or pale pointer is less saturated than a fresh one: the cut between
    // pointer and face is Otsu's on the likeness over the dial, kept within [0.2, 0.5]
    // (real crops: 3.5 % unread and MAE 0.074 with a fixed 0.5, 0.1 % and 0.067 with it).
    let likenesses: Vec<f32> = pts.iter().map(|p| p.2).collect();
    let cut = crate::pointer::otsu_threshold(&likenesses).clamp(0.2, 0.5);
    crate::pointer::blob_axis(&pts, cut, cell * cell, tip)
}

/// Which end of the spec's wide coloured pointer is its tip, as its blob shows it: the
/// spec's own pointer, drawn pointing up on its face colour, is looked at as a photo's
/// would be, and if the narrower end is the hub (a blade that flares toward its point),
/// the wider end is the tip. The spec's pointer shapes all have one end clearly wider.
fn tip_end_of(spec: &GaugeSpec, contrast: PointerContrast) -> TipEnd {
    let PointerContrast::Chroma { direction } = contrast else {
        return TipEnd::Narrower;
    };
    const SIZE_PX: u32 = 240;
    let Ok(layer) = gaugebot_gauge::face::render_pointer_at_angle(spec, 0.0, SIZE_PX) else {
        return TipEnd::Narrower;
    };
    let face = spec.face.color.0.map(f32::from);
    let drawn = RgbImage::from_fn(SIZE_PX, SIZE_PX, |x, y| {
        let px = layer.get_pixel(x, y).0;
        let a = f32::from(px[3]) / 255.0;
        image::Rgb(std::array::from_fn(|i| {
            (f32::from(px[i]) * a + face[i] * (1.0 - a)).round() as u8
        }))
    });
    let frame = spec.face_frame(SIZE_PX);
    let (pivot, ppm) = (frame.pivot_px(), frame.px_per_mm);
    let seen = pointer_blob(spec, direction, TipEnd::Narrower, |[x, y]| {
        crate::polar::bilinear_rgb(&drawn, [pivot[0] + x * ppm, pivot[1] + y * ppm])
    });
    match seen {
        Some(b) if wrap_deg(b.angle_deg).abs() > 90.0 => TipEnd::Wider,
        _ => TipEnd::Narrower,
    }
}

/// Hub candidates: small circles (the hub's radius, in the map's scale, within a factor of
/// two either way) near the map's pivot, within `reach_mm` of it.
fn hub_candidates(
    gray: &GrayF32,
    map: &FaceToImage,
    hub_radius_mm: f64,
    reach_mm: f64,
) -> Vec<HubCandidate> {
    let Some(pivot) = map.image_from_face_mm.apply([0.0, 0.0]) else {
        return Vec::new();
    };
    let px_per_mm = map.px_per_mm();
    let hub_px = hub_radius_mm * px_per_mm;
    let reach = reach_mm * px_per_mm;
    let options = crate::dial::CircleOptions {
        min_radius_px: (hub_px * 0.5).max(2.0),
        max_radius_px: hub_px * 2.0 + 2.0,
        min_support: 0.6,
        center_separation_px: (hub_px * 0.5).max(2.0),
        max_centers: 16,
        ..crate::dial::CircleOptions::default()
    };
    let half = reach + options.max_radius_px * 1.5;
    let Some((region, [x0, y0])) = crate::filter::crop(
        gray,
        [pivot[0] - half, pivot[1] - half],
        [pivot[0] + half, pivot[1] + half],
    ) else {
        return Vec::new();
    };
    find_circles(&region, &options, HUB_CANDIDATES)
        .into_iter()
        .map(|c| HubCandidate {
            center_px: [c.center_px[0] + x0, c.center_px[1] + y0],
            radius_px: c.radius_px,
            support: c.support,
        })
        .filter(|c| (c.center_px[0] - pivot[0]).hypot(c.center_px[1] - pivot[1]) <= reach)
        .collect()
}

/// A circle taken for the dial's rim ([`Reader::read_dial`]).
struct Rim {
    circle: crate::dial::Circle,
    /// Keep the circle's centre for the pivot even where the printed ring's lies far off.
    keep_centre: bool,
}

/// One reading of a dial about one rim circle ([`Reader::read_dial`]).
struct DialAttempt {
    reading: Reading,
    /// The rim, printed ring or hub found argue against the circle being the dial's rim.
    doubted: bool,
    /// The printed ring's centre, far from the rim's, moved the pivot.
    ring_far: bool,
}

/// The pointer found about the best of the pivots tried.
struct PivotChoice {
    found: Result<PointerFound, String>,
    /// The hub candidate taken as the pivot; `None`: the map's own pivot.
    hub: Option<[f64; 2]>,
    /// Whether a hub is at the pivot taken.
    has_hub: bool,
    /// Whether that hub is farther from the rim's centre than a third of the pointer.
    far: bool,
}

/// A small circle that may be the pointer's hub.
#[derive(Debug, Clone, Copy)]
struct HubCandidate {
    center_px: [f64; 2],
    radius_px: f64,
    /// Share of its circumference with edges ([`crate::dial::Circle::support`]).
    support: f64,
}

impl HubCandidate {
    /// A whole, clear circle: a hub whatever its colour (a chrome cap on a black needle).
    fn is_clear(&self) -> bool {
        self.support >= CLEAR_HUB_SUPPORT
    }

    fn covers(&self, p: [f64; 2]) -> bool {
        (self.center_px[0] - p[0]).hypot(self.center_px[1] - p[1]) <= self.radius_px * 0.5
    }
}

/// Share of its length a pointer found about a hub candidate (not the rim's centre) must
/// cover for an `ok` reading (on 700 unseen-design views the one wrong `ok` left covered
/// 0.38; 4 right ones fell below 0.45 too).
const MOVED_PIVOT_MIN_SCORE: f64 = 0.45;

/// Support of a hub candidate whole enough to be taken as the pivot whatever its colour
/// (the real psi gauge's chrome cap on a black needle).
const WHOLE_HUB_SUPPORT: f64 = 0.95;

/// Support from which a hub candidate counts as a hub without its colour.
const CLEAR_HUB_SUPPORT: f64 = 0.8;

/// Share of the dial's radius around the rim's centre where hubs are sought (a deep bezel
/// or a housing's shadow can put the circle found that far off the face's).
const HUB_REACH: f64 = 0.45;

/// Standard deviation of a gauge's turn on its mount about the dial's axis, degrees: a
/// gauge mounted up to 3 degrees off level either way (as the simulator places them),
/// uniform. Read from the rim alone it is an error of the pointer's angle; on 700 unseen-
/// design views read without a template it was the largest one left (median error 1.5
/// degrees with the pivot within a pixel; 60 % of the errors within two standard
/// deviations without it, 95.5 % with it and the scale's turn where its ticks gave it).
const MOUNTING_ROLL_SIGMA_DEG: f64 = 1.73;

/// The widest tick, in polar columns, of a sharp view sampled at the fine step (a view
/// rectified onto the template); a blurred one's ticks may be wider (`TICK_BLUR_PX`).
const SHARP_TICK_COLUMNS: f64 = 12.0;

/// What a lens and a sensor add to a tick's drawn width, pixels.
const TICK_BLUR_PX: f64 = 3.0;

/// The scale's turn is sought within this many degrees either way: a mount's roll (up to
/// 3) and what the rim's ellipse leaves of the view's.
const MAX_SCALE_ROLL_DEG: f64 = 5.0;

/// Share of the spec's minor ticks that must be matched for the scale's turn to count.
const MIN_ROLL_TICK_SHARE: f64 = 0.4;

/// Share of the spec's minor ticks whose spread may move the pivot the scale's turn is
/// sought about again (the turn found there must then match
/// [`MIN_RECENTRED_TICK_SHARE`]).
const RECENTRE_TICK_SHARE: f64 = 0.15;

/// Share of the spec's minor ticks the turn found about a pivot moved to the ticks'
/// centre must match: more than about the pivot first found, since the move was chosen to
/// match them.
const MIN_RECENTRED_TICK_SHARE: f64 = 0.5;

/// Times the pivot is moved to the centre the ticks tell, at most ...
const RECENTRE_ROUNDS: usize = 3;

/// ... while their offsets still hold a pivot's terms larger than this, degrees.
const RECENTRED_TERMS_DEG: f64 = 0.3;

/// The tick band is sought at these scales of the map's (the face's true size over the
/// one its rim implies): from a bezel's outer edge taken for the rim (about 0.8) to a rim
/// found a little inside the face's.
const TICK_BAND_SCALE_MIN: f64 = 0.72;
const TICK_BAND_SCALE_STEP: f64 = 0.03;
const TICK_BAND_SCALES: usize = 14;

/// A mark within this many divisions of a spec tick counts toward its band
/// ([`crate::scale::tick_agreement`]).
const BAND_AGREEMENT_DIVISIONS: f64 = 0.3;

/// Major ticks are told from minor ones by length only when longer by this factor.
const MAJOR_TICK_LONGER: f64 = 1.3;

/// Support of a rim circle whole and clear enough to be kept against a printed ring's
/// centre far from it.
const CLEAR_RIM_SUPPORT: f64 = 0.9;

/// A view whose sides differ by more than this factor is not a tight crop of one dial.
const TIGHT_CROP_ASPECT: f64 = 1.2;

/// Circles tried as the dial's rim for a narrow pointer read without a template.
const DIAL_HYPOTHESES: usize = 4;

/// Ticks seen in the printed scale's band ([`TickBandReader::ticks`]), angles about the pivot
/// of the map they were read with, the pointer's own marks left out.
struct TickBand {
    /// The ring's radius over the spec's, in the map's millimetres.
    k: f64,
    minor: Vec<f64>,
    /// Marks reaching beyond the minor ticks, where only major ticks reach.
    major: Vec<f64>,
}

/// The printed scale's tick band about the pivot of `map` ([`Reader::tick_band_reader`]):
/// unwrapped over the whole turn at a scale `k` of the spec's radius (the face's true size
/// over the map's, for a rim that is not the face's own: a bezel's outer edge makes the
/// map's millimetres too large by a fifth), and again beyond the minor ticks' length where
/// only major ticks reach.
struct TickBandReader<'a> {
    spec: &'a GaugeSpec,
    source: PolarSource<'a>,
    map: &'a FaceToImage,
    contrast: PointerContrast,
    step_deg: f64,
    r_outer: f64,
    div_deg: f64,
    tick_width_deg: f64,
    background_deg: f64,
    /// The widest a tick may be seen beside the columns of a sharp view, degrees.
    widest_deg: f64,
}

impl TickBandReader<'_> {
    fn rays(&self, step: f64) -> PolarRays {
        PolarRays::new(self.map, -180.0, step, (360.0 / step).round() as usize)
    }

    fn max_width(&self, step: f64) -> f64 {
        (SHARP_TICK_COLUMNS * step).max(self.widest_deg)
    }

    /// The band from `from_mm` to `to_mm` inside the scale's outer radius, at scale `k`.
    fn sample(
        &self,
        rays: &PolarRays,
        k: f64,
        from_mm: f64,
        to_mm: f64,
    ) -> crate::polar::PolarImage {
        let rows = 8;
        let radii: Vec<f64> = (0..rows)
            .map(|i| {
                k * (self.r_outer - (from_mm + (to_mm - from_mm) * i as f64 / (rows - 1) as f64))
            })
            .collect();
        if self.contrast.needs_colour() {
            rays.sample(self.source.rgb, &radii)
        } else {
            rays.sample_luma(self.source.gray, &radii)
        }
    }

    /// For each of `thresholds`, the band's scale where the ticks show best, sought
    /// coarsely in angle: the most clear ticks; with faint ones, the band that holds the
    /// spec's ticks best at some turn (a count alone then favours the face's grain). One
    /// sampling serves them all.
    fn scales<const N: usize>(&self, thresholds: &[TickThreshold; N]) -> [f64; N] {
        let minor_len = self.spec.face.minor_tick_mm;
        let coarse = (self.step_deg * 2.5).max(0.25);
        let rays = self.rays(coarse);
        let mut best = [(1.0, f64::NEG_INFINITY); N];
        for i in 0..TICK_BAND_SCALES {
            let k = TICK_BAND_SCALE_MIN + TICK_BAND_SCALE_STEP * i as f64;
            let polar = self.sample(&rays, k, minor_len * 0.15, minor_len * 0.85);
            let like = crate::scale::TickLikeness::new(polar, self.contrast, self.background_deg);
            for (b, &threshold) in best.iter_mut().zip(thresholds) {
                let score = match threshold {
                    TickThreshold::Fixed => like.count(self.max_width(coarse), threshold) as f64,
                    TickThreshold::Faint => crate::scale::tick_agreement(
                        self.spec,
                        &like.run_centres(self.max_width(coarse), threshold),
                        MAX_SCALE_ROLL_DEG,
                        self.div_deg * BAND_AGREEMENT_DIVISIONS,
                    ),
                };
                if score > b.1 {
                    *b = (k, score);
                }
            }
        }
        best.map(|b| b.0)
    }

    /// The band sampled at scale `k`, to be read at either threshold ([`SampledBand`]).
    fn sample_band(&self, k: f64) -> SampledBand {
        let f = &self.spec.face;
        let minor_len = f.minor_tick_mm;
        let rays = self.rays(self.step_deg);
        let like = |from_mm: f64, to_mm: f64| {
            let polar = self.sample(&rays, k, from_mm, to_mm);
            crate::scale::TickLikeness::new(polar, self.contrast, self.background_deg)
        };
        SampledBand {
            k,
            minor: like(minor_len * 0.15, minor_len * 0.85),
            major: (f.major_tick_mm > minor_len * MAJOR_TICK_LONGER)
                .then(|| like(minor_len * 1.15, f.major_tick_mm * 0.85)),
            max_width_deg: self.max_width(self.step_deg),
            tick_width_deg: self.tick_width_deg,
            tail: self.spec.pointer.tail_mm > 0.0,
        }
    }
}

/// The tick band sampled at one scale ([`TickBandReader::sample_band`]).
struct SampledBand {
    k: f64,
    minor: crate::scale::TickLikeness,
    major: Option<crate::scale::TickLikeness>,
    max_width_deg: f64,
    tick_width_deg: f64,
    tail: bool,
}

impl SampledBand {
    /// The ticks with `threshold`, those under the pointer at `pointer_deg` (and its
    /// tail) left out.
    fn ticks(
        &self,
        threshold: TickThreshold,
        pointer_deg: f64,
        pointer_width_deg: f64,
    ) -> TickBand {
        let hidden = pointer_width_deg.max(self.tick_width_deg) * 1.5;
        let read = |like: &crate::scale::TickLikeness| -> Vec<f64> {
            like.detect(self.max_width_deg, threshold)
                .into_iter()
                .filter(|&a| {
                    wrap_deg(a - pointer_deg).abs() > hidden
                        && (!self.tail || wrap_deg(a - pointer_deg - 180.0).abs() > hidden)
                })
                .collect()
        };
        TickBand {
            k: self.k,
            minor: read(&self.minor),
            major: self.major.as_ref().map(read).unwrap_or_default(),
        }
    }
}

impl TickBand {
    /// The scale's turn these ticks hold ([`crate::scale::scale_roll`]), at least
    /// `min_share` of the spec's minor ticks matched.
    fn roll(&self, spec: &GaugeSpec, min_share: f64) -> Option<crate::scale::ScaleRoll> {
        crate::scale::scale_roll(
            spec,
            &self.minor,
            &self.major,
            MAX_SCALE_ROLL_DEG,
            min_share,
        )
    }
}

/// Whether two circles are one dial hypothesis: centres within a tenth of the radius and
/// radii within a tenth of each other.
fn same_dial(a: &crate::dial::Circle, b: &crate::dial::Circle) -> bool {
    let r = a.radius_px.max(b.radius_px);
    (a.center_px[0] - b.center_px[0]).hypot(a.center_px[1] - b.center_px[1]) < 0.1 * r
        && (a.radius_px - b.radius_px).abs() < 0.1 * r
}

/// Hub candidates tried for a pointer read without a template.
const HUB_CANDIDATES: usize = 8;

/// The ellipse of the dial's rim near `circle`: edges along rays from its centre
/// ([`rim_points`]), fitted, and kept only if it is near the circle in place, size and
/// shape (a circle seen within about 50 degrees of its axis).
fn rim_ellipse(
    gray: &crate::gray::GrayF32,
    circle: &crate::dial::Circle,
) -> Option<crate::dial::Ellipse> {
    let rim = rim_points(gray, circle, &RimOptions::default());
    fit_ellipse(&rim).filter(|e| {
        let ratio = e.semi_minor_px / e.semi_major_px;
        let shift =
            (e.center_px[0] - circle.center_px[0]).hypot(e.center_px[1] - circle.center_px[1]);
        ratio > 0.6
            && shift < circle.radius_px * 0.2
            && (e.semi_major_px / circle.radius_px - 1.0).abs() < 0.25
    })
}

/// A pointer direction with its evidence.
struct PointerFound {
    angle_deg: f64,
    sigma_deg: f64,
    score: f64,
    second_score: f64,
    second_angle_deg: Option<f64>,
    /// Apparent angular width of the pointer, degrees.
    width_deg: f64,
    /// How far the pointer's line passes clockwise of the pivot, millimetres
    /// ([`crate::pointer::AxisFit::line_offset_mm`]).
    line_offset_mm: f64,
    /// Why the direction found may be wrong though the pointer was found.
    doubt: Option<String>,
}

impl PointerFound {
    /// Where the pointer's line crosses a circle of `radius_mm` about the pivot, degrees.
    fn crossing_deg(&self, radius_mm: f64) -> f64 {
        let ratio = (self.line_offset_mm / radius_mm.max(1e-9)).clamp(-1.0, 1.0);
        self.angle_deg + ratio.asin().to_degrees()
    }
}

/// Change of value per degree of pointer travel at `angle_deg`, in the gauge's unit.
fn value_per_degree(spec: &GaugeSpec, angle_deg: f64) -> f64 {
    let d = 0.5;
    match (
        spec.value_from_angle(angle_deg - d),
        spec.value_from_angle(angle_deg + d),
    ) {
        (Some(a), Some(b)) if (b - a).abs() < (spec.scale.max - spec.scale.min) / 2.0 => {
            (b - a).abs() / (2.0 * d)
        }
        _ => (spec.scale.max - spec.scale.min) / spec.sweep_deg(),
    }
}

/// Times consecutive stages.
struct Stopwatch {
    last: Instant,
}

impl Stopwatch {
    fn start() -> Stopwatch {
        Stopwatch {
            last: Instant::now(),
        }
    }

    fn restart(&mut self) {
        self.last = Instant::now();
    }

    /// Records the time since the last lap as `stage`.
    fn lap(&mut self, t: &mut Timings, stage: &str) {
        t.add(stage, ms_since(self.last));
        self.last = Instant::now();
    }
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use gaugebot_gauge::spec::PointerShape;

    /// The tip end comes from the spec's own pointer: the water-meter sub-dial's teardrop
    /// (a round hub wider than its point) points with its narrow end; the same dial with a
    /// flared blade on a slim hub with its broad one.
    #[test]
    fn the_tip_end_is_read_off_the_specs_own_pointer() {
        let spec = gaugebot_gauge::builtin("water-meter-dial").unwrap();
        let contrast = PointerContrast::from_spec(&spec);
        assert!(matches!(contrast, PointerContrast::Chroma { .. }));
        assert_eq!(tip_end_of(&spec, contrast), TipEnd::Narrower);
        let mut flared = spec.clone();
        flared.pointer.shape = PointerShape::Flared;
        flared.pointer.width_mm = flared.pointer.length_mm * 0.6;
        flared.pointer.hub_diameter_mm = flared.pointer.width_mm * 0.5;
        assert_eq!(tip_end_of(&flared, contrast), TipEnd::Wider);
        // A dark needle is not read as a blob at all.
        let needle = gaugebot_gauge::builtin("paper-type1").unwrap();
        let dark = PointerContrast::from_spec(&needle);
        assert_eq!(tip_end_of(&needle, dark), TipEnd::Narrower);
    }
}
