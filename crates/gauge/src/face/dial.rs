//! The printed dial: face disc, colour bands, ticks, scale arc, numerals, labels.

use tiny_skia::{Mask, Path, PathBuilder, Pixmap};

use super::raster::{self, View};
use super::text;
use crate::spec::{Color, GaugeSpec, SecondScale, TickStyle};

/// Wedge ticks are this many times their nominal width at the outer end...
const WEDGE_OUTER_WIDTH: f64 = 1.75;
/// ...and this many times at the inner end (the mean is the nominal width).
const WEDGE_INNER_WIDTH: f64 = 0.25;
/// Dot ticks are this many minor tick widths across (capped by the minor tick length).
const DOT_DIAMETER_IN_WIDTHS: f64 = 2.5;
/// Two numerals whose angles differ by less than this are one position on the dial.
const SAME_ANGLE_DEG: f64 = 1e-6;

/// Draws the whole printed dial onto `canvas`. The face disc is `disc_extra_px` larger than
/// the dial (so a bezel drawn on top leaves no seam); everything printed on it is clipped to
/// the dial itself.
pub(super) fn draw_dial(canvas: &mut Pixmap, spec: &GaugeSpec, view: &View, disc_extra_px: f64) {
    let face = &spec.face;
    let r_dial = view.dial_radius_px;
    if let Some(disc) = raster::circle(view.pivot_px, r_dial + disc_extra_px) {
        raster::fill(canvas, &disc, &raster::solid(face.color), None);
    }
    let clip = view.disc_mask(r_dial);
    draw_bands(canvas, spec, view, &clip);
    if face.arc {
        draw_arc(canvas, spec, view, &clip);
    }
    draw_ticks(canvas, spec, view, face.tick_color, Some(&clip));
    draw_numerals(canvas, spec, view, &clip);
    if let Some(second) = &face.second_scale {
        draw_second_scale(canvas, spec, second, view, &clip);
    }
    let text_paint = raster::solid(face.text_color);
    for label in &face.labels {
        let center = view.px_from_mm(label.x_mm, label.y_mm);
        let cap = label.size_mm * view.px_per_mm;
        if let Some(path) = text::text_path(face.font, &label.text, center, cap) {
            raster::fill(canvas, &path, &text_paint, Some(&clip));
        }
    }
}

/// Radius of the ticks' outer ends, pixels.
fn scale_radius_px(spec: &GaugeSpec, view: &View) -> f64 {
    spec.face.scale_radius * view.dial_radius_px
}

/// Draws every tick (major and minor, per the tick style) in `color`.
pub(super) fn draw_ticks(
    canvas: &mut Pixmap,
    spec: &GaugeSpec,
    view: &View,
    color: Color,
    clip: Option<&Mask>,
) {
    if let Some(path) = tick_path(spec, view) {
        raster::fill(canvas, &path, &raster::solid(color), clip);
    }
}

/// All ticks as one path of non-overlapping shapes.
fn tick_path(spec: &GaugeSpec, view: &View) -> Option<Path> {
    let f = &spec.face;
    let ppm = view.px_per_mm;
    let r_out = scale_radius_px(spec, view);
    let majors = spec.major_tick_values();
    let tolerance = spec.scale.minor_division * 1e-6;
    let mut pb = PathBuilder::new();
    for &v in &majors {
        if let Some(angle) = spec.angle_from_value(v) {
            push_tick(
                &mut pb,
                view,
                f.tick_style,
                angle,
                r_out,
                f.major_tick_mm * ppm,
                f.major_tick_width_mm * ppm,
            );
        }
    }
    for v in spec.minor_tick_values() {
        if majors.iter().any(|m| (m - v).abs() < tolerance) {
            continue;
        }
        let Some(angle) = spec.angle_from_value(v) else {
            continue;
        };
        let (len, width) = (f.minor_tick_mm * ppm, f.minor_tick_width_mm * ppm);
        if f.tick_style == TickStyle::Dots {
            let diameter = (DOT_DIAMETER_IN_WIDTHS * width).min(len);
            let center = view.polar_px(angle, r_out - len / 2.0);
            pb.push_circle(center[0] as f32, center[1] as f32, (diameter / 2.0) as f32);
        } else {
            push_tick(&mut pb, view, f.tick_style, angle, r_out, len, width);
        }
    }
    pb.finish()
}

/// One radial tick from `r_out - len` to `r_out`: a bar for lines (and the major ticks of
/// dots), a trapezoid widening outwards for wedges.
fn push_tick(
    pb: &mut PathBuilder,
    view: &View,
    style: TickStyle,
    angle_deg: f64,
    r_out: f64,
    len: f64,
    width: f64,
) {
    let (inner_w, outer_w) = match style {
        TickStyle::Wedges => (WEDGE_INNER_WIDTH * width, WEDGE_OUTER_WIDTH * width),
        TickStyle::Lines | TickStyle::Dots => (width, width),
    };
    let (sin, cos) = angle_deg.to_radians().sin_cos();
    // Unit tangent, perpendicular to the tick's direction (sin, -cos).
    let t = [cos, sin];
    let at = |r: f64, half_w: f64| {
        let p = view.polar_px(angle_deg, r);
        [p[0] + half_w * t[0], p[1] + half_w * t[1]]
    };
    let r_in = (r_out - len).max(0.0);
    raster::push_polygon(
        pb,
        &[
            at(r_in, -inner_w / 2.0),
            at(r_out, -outer_w / 2.0),
            at(r_out, outer_w / 2.0),
            at(r_in, inner_w / 2.0),
        ],
    );
}

/// The angles covered by the scale, start to end; a wrapping scale covers the full turn.
fn scale_span_deg(spec: &GaugeSpec) -> (f64, f64) {
    (spec.start_angle_deg(), spec.end_angle_deg())
}

/// The thin arc joining the minor ticks' inner ends.
fn draw_arc(canvas: &mut Pixmap, spec: &GaugeSpec, view: &View, clip: &Mask) {
    let f = &spec.face;
    let ppm = view.px_per_mm;
    let width = f.minor_tick_width_mm * ppm;
    // The arc's inner edge meets the inner ends of the minor ticks.
    let r_in = (scale_radius_px(spec, view) - f.minor_tick_mm * ppm).max(0.0);
    let (a0, a1) = scale_span_deg(spec);
    if let Some(path) = annular_sector(view, r_in, r_in + width, a0, a1) {
        raster::fill(canvas, &path, &raster::solid(f.tick_color), Some(clip));
    }
}

/// Colour bands: strips under the minor ticks between their from and to values.
fn draw_bands(canvas: &mut Pixmap, spec: &GaugeSpec, view: &View, clip: &Mask) {
    let f = &spec.face;
    let r_out = scale_radius_px(spec, view);
    let r_in = (r_out - f.minor_tick_mm * view.px_per_mm).max(0.0);
    for band in &f.bands {
        let (Some(a0), Some(a1)) = (
            spec.angle_from_value(band.from),
            spec.angle_from_value(band.to),
        ) else {
            continue;
        };
        if let Some(path) = annular_sector(view, r_in, r_out, a0, a1) {
            raster::fill(canvas, &path, &raster::solid(band.color), Some(clip));
        }
    }
}

/// The ring sector between two radii and two angles, as one consistently oriented contour.
fn annular_sector(view: &View, r_in: f64, r_out: f64, a0: f64, a1: f64) -> Option<Path> {
    if r_out.partial_cmp(&r_in) != Some(std::cmp::Ordering::Greater) {
        return None;
    }
    let mut pb = PathBuilder::new();
    if (a1 - a0).abs() >= 360.0 - SAME_ANGLE_DEG {
        // A full ring: two circles of opposite orientation.
        raster::push_arc(&mut pb, view, r_out, a0, a0 + 360.0, true);
        pb.close();
        raster::push_arc(&mut pb, view, r_in.max(0.0), a0 + 360.0, a0, true);
        pb.close();
    } else {
        raster::push_arc(&mut pb, view, r_out, a0, a1, true);
        raster::push_arc(&mut pb, view, r_in, a1, a0, false);
        pb.close();
    }
    pb.finish()
}

/// Upright numerals centred on the numeral radius.
fn draw_numerals(canvas: &mut Pixmap, spec: &GaugeSpec, view: &View, clip: &Mask) {
    let f = &spec.face;
    let radius = f.numeral_radius * view.dial_radius_px;
    let paint = raster::solid(f.text_color);
    let mut drawn_angles: Vec<f64> = Vec::new();
    for value in spec.numeral_values() {
        let Some(angle) = spec.angle_from_value(value) else {
            continue;
        };
        // On a full-turn scale the numerals at min and max would print on top of each other.
        let turn = angle.rem_euclid(360.0);
        if drawn_angles.iter().any(|a| {
            let d = (a - turn).rem_euclid(360.0);
            d < SAME_ANGLE_DEG || 360.0 - d < SAME_ANGLE_DEG
        }) {
            continue;
        }
        drawn_angles.push(turn);
        let center = view.polar_px(angle, radius);
        let text = spec.numeral_text(value);
        if let Some(path) = text::text_path(f.font, &text, center, f.numeral_mm * view.px_per_mm) {
            raster::fill(canvas, &path, &paint, Some(clip));
        }
    }
}

/// The second scale: line ticks pointing inwards from its radius, an arc along their outer
/// ends, and upright numerals on its major ticks, all in its colour.
fn draw_second_scale(
    canvas: &mut Pixmap,
    spec: &GaugeSpec,
    second: &SecondScale,
    view: &View,
    clip: &Mask,
) {
    let ppm = view.px_per_mm;
    let r_out = second.radius * view.dial_radius_px;
    let (major_len, major_w) = (second.tick_mm * ppm, second.tick_width_mm * ppm);
    let ticks: Vec<(f64, bool, f64)> = second
        .tick_values(&spec.scale)
        .into_iter()
        .filter_map(|(v, major)| {
            spec.angle_from_value(second.main_value(v))
                .map(|angle| (v, major, angle))
        })
        .collect();
    let Some(&(_, _, first)) = ticks.first() else {
        return;
    };
    let last = ticks[ticks.len() - 1].2;
    let paint = raster::solid(second.color);
    let mut pb = PathBuilder::new();
    for &(_, major, angle) in &ticks {
        let (len, width) = if major {
            (major_len, major_w)
        } else {
            (major_len / 2.0, major_w / 2.0)
        };
        push_tick(&mut pb, view, TickStyle::Lines, angle, r_out, len, width);
    }
    if let Some(path) = pb.finish() {
        raster::fill(canvas, &path, &paint, Some(clip));
    }
    let (a0, a1) = if first <= last {
        (first, last)
    } else {
        (last, first)
    };
    if let Some(path) = annular_sector(view, r_out - major_w / 2.0, r_out, a0, a1) {
        raster::fill(canvas, &path, &paint, Some(clip));
    }
    let radius = second.numeral_radius * view.dial_radius_px;
    let majors: Vec<f64> = ticks.iter().filter(|t| t.1).map(|t| t.0).collect();
    let decimals = crate::spec::fewest_decimals(&majors);
    for &(value, _, angle) in ticks.iter().filter(|t| t.1) {
        let text = format!("{value:.decimals$}");
        let center = view.polar_px(angle, radius);
        if let Some(path) = text::text_path(spec.face.font, &text, center, second.numeral_mm * ppm)
        {
            raster::fill(canvas, &path, &paint, Some(clip));
        }
    }
}
