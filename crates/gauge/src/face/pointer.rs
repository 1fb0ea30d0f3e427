//! The pointer, its hub cap and its shadow.

use tiny_skia::{
    GradientStop, LinearGradient, Path, PathBuilder, Pixmap, Point, RadialGradient, SpreadMode,
    Transform,
};

use super::raster::{self, View};
use crate::spec::{Color, GaugeSpec, HubPlate, PointerShape};

/// A needle's pointed end is this many widths long.
const NEEDLE_TIP_IN_WIDTHS: f64 = 2.0;
/// A bar's pointed end is this many widths long.
const BAR_TIP_IN_WIDTHS: f64 = 1.2;
/// A flared blade's width at the hub, as a fraction of its full width...
const FLARE_HUB_FRACTION: f64 = 1.0 / 3.0;
/// ...and its blunt point's length in full widths.
const FLARE_TIP_IN_WIDTHS: f64 = 0.25;
/// An arrow head is this many needle widths across...
const ARROW_HEAD_WIDTH_IN_WIDTHS: f64 = 4.0;
/// ...and this many long.
const ARROW_HEAD_LENGTH_IN_WIDTHS: f64 = 6.0;
/// Neither arrow head dimension exceeds this fraction of the pointer length.
const ARROW_HEAD_MAX_FRACTION: f64 = 0.2;
/// A tapered pointer keeps this fraction of its width at the tip, so the point stays visible.
const TAPER_TIP_FRACTION: f64 = 0.12;
/// The far end of a tail is this fraction of the tail width (tapered pointers).
const TAPER_TAIL_END_FRACTION: f64 = 0.8;

/// Shadow offset down-right per millimetre of pointer lift, millimetres.
const SHADOW_OFFSET_PER_LIFT: [f64; 2] = [0.45, 0.65];
/// Shadow blur (about one Gaussian sigma) per millimetre of lift, millimetres.
const SHADOW_BLUR_PER_LIFT: f64 = 0.3;
/// Shadow darkness (alpha of the fully shadowed dial).
const SHADOW_OPACITY: f64 = 0.38;

/// The outline of the pointer (without hub) in the pointer's own frame, millimetres: pivot
/// at the origin, tip at `(0, -length)`, tail towards `+y`, one simple polygon.
fn outline_mm(spec: &GaugeSpec) -> Vec<[f64; 2]> {
    let p = &spec.pointer;
    let (len, w) = (p.length_mm, p.width_mm);
    let hw = w / 2.0;
    // Left side from the hub up to the tip, then mirrored down the right side.
    let mut left: Vec<[f64; 2]> = match p.shape {
        PointerShape::Needle => {
            let tip = (NEEDLE_TIP_IN_WIDTHS * w).min(len / 2.0);
            vec![[-hw, 0.0], [-hw, -(len - tip)]]
        }
        PointerShape::Bar => {
            let tip = (BAR_TIP_IN_WIDTHS * w).min(len / 2.0);
            vec![[-hw, 0.0], [-hw, -(len - tip)]]
        }
        PointerShape::Tapered => {
            vec![[-hw, 0.0], [-hw * TAPER_TIP_FRACTION, -len]]
        }
        PointerShape::Flared => {
            let tip = (FLARE_TIP_IN_WIDTHS * w).min(len / 2.0);
            vec![[-hw * FLARE_HUB_FRACTION, 0.0], [-hw, -(len - tip)]]
        }
        PointerShape::Arrow => {
            let head_w = (ARROW_HEAD_WIDTH_IN_WIDTHS * w).min(ARROW_HEAD_MAX_FRACTION * len);
            let head_l = (ARROW_HEAD_LENGTH_IN_WIDTHS * w).min(ARROW_HEAD_MAX_FRACTION * len);
            let head_w = head_w.max(w);
            vec![
                [-hw, 0.0],
                [-hw, -(len - head_l)],
                [-head_w / 2.0, -(len - head_l)],
            ]
        }
    };
    let pointed = p.shape != PointerShape::Tapered;
    let mut outline = left.clone();
    if pointed {
        outline.push([0.0, -len]);
    }
    left.reverse();
    outline.extend(left.iter().map(|&[x, y]| [-x, y]));
    if p.tail_mm > 0.0 {
        let tw = if p.tail_width_mm > 0.0 {
            p.tail_width_mm
        } else {
            w
        };
        let end_w = if p.shape == PointerShape::Tapered {
            tw * TAPER_TAIL_END_FRACTION
        } else {
            tw
        };
        outline.extend([
            [tw / 2.0, 0.0],
            [end_w / 2.0, p.tail_mm],
            [-end_w / 2.0, p.tail_mm],
            [-tw / 2.0, 0.0],
        ]);
    }
    outline
}

/// Pixels from the pointer's own frame (millimetres, tip up) at `angle_deg`.
fn image_from_pointer(view: &View, angle_deg: f64) -> Transform {
    let ppm = view.px_per_mm as f32;
    // Rotating the frame clockwise by the angle (y down) turns "up" into (sin, -cos).
    Transform::from_scale(ppm, ppm)
        .post_rotate(angle_deg as f32)
        .post_translate(view.pivot_px[0] as f32, view.pivot_px[1] as f32)
}

/// The pointer outline in pixels at `angle_deg`.
fn pointer_path(spec: &GaugeSpec, view: &View, angle_deg: f64) -> Option<Path> {
    let mut pb = PathBuilder::new();
    raster::push_polygon(&mut pb, &outline_mm(spec));
    pb.finish()?.transform(image_from_pointer(view, angle_deg))
}

/// Draws the hub plate, if the pointer has one: a rectangle across the hub with a
/// brushed-metal sheen that runs along its length.
fn draw_hub_plate(canvas: &mut Pixmap, plate: &HubPlate, view: &View, angle_deg: f64) {
    let (hl, hw, off) = (plate.length_mm / 2.0, plate.width_mm / 2.0, plate.offset_mm);
    let corners = [
        [-hl, off - hw],
        [hl, off - hw],
        [hl, off + hw],
        [-hl, off + hw],
    ];
    let mut pb = PathBuilder::new();
    raster::push_polygon(&mut pb, &corners);
    let to_image = image_from_pointer(view, angle_deg);
    let Some(path) = pb.finish().and_then(|p| p.transform(to_image)) else {
        return;
    };
    let mut ends = [
        Point::from_xy(-hl as f32, off as f32),
        Point::from_xy(hl as f32, off as f32),
    ];
    to_image.map_points(&mut ends);
    let c = plate.color;
    let stops = vec![
        GradientStop::new(0.0, raster::opaque(raster::mix(c, Color::BLACK, 0.3))),
        GradientStop::new(0.35, raster::opaque(raster::mix(c, Color::WHITE, 0.45))),
        GradientStop::new(0.6, raster::opaque(c)),
        GradientStop::new(1.0, raster::opaque(raster::mix(c, Color::BLACK, 0.4))),
    ];
    let paint = match LinearGradient::new(
        ends[0],
        ends[1],
        stops,
        SpreadMode::Pad,
        Transform::identity(),
    ) {
        Some(shader) => raster::paint(shader),
        None => raster::solid(c),
    };
    raster::fill(canvas, &path, &paint, None);
}

/// Draws pointer and hub cap onto `canvas`.
pub(super) fn draw_pointer(canvas: &mut Pixmap, spec: &GaugeSpec, view: &View, angle_deg: f64) {
    let p = &spec.pointer;
    if let Some(path) = pointer_path(spec, view, angle_deg) {
        raster::fill(canvas, &path, &raster::solid(p.color), None);
    }
    let hub_color = p.hub_color.unwrap_or(p.color);
    let r = p.hub_diameter_mm / 2.0 * view.px_per_mm;
    if let Some(hub) = raster::circle(view.pivot_px, r) {
        draw_hub_cap(canvas, &hub, hub_color, view.pivot_px, r);
    }
    if let Some(plate) = &p.hub_plate {
        draw_hub_plate(canvas, plate, view, angle_deg);
    }
}

/// A domed cap lit from the upper left.
fn draw_hub_cap(canvas: &mut Pixmap, hub: &Path, hub_color: Color, c: [f64; 2], r: f64) {
    let light = Point::from_xy((c[0] - 0.35 * r) as f32, (c[1] - 0.35 * r) as f32);
    let stops = vec![
        GradientStop::new(
            0.0,
            raster::opaque(raster::mix(hub_color, Color::WHITE, 0.35)),
        ),
        GradientStop::new(0.55, raster::opaque(hub_color)),
        GradientStop::new(
            1.0,
            raster::opaque(raster::mix(hub_color, Color::BLACK, 0.35)),
        ),
    ];
    let shader = RadialGradient::new(
        light,
        0.0,
        light,
        (1.35 * r) as f32,
        stops,
        SpreadMode::Pad,
        Transform::identity(),
    );
    let paint = match shader {
        Some(shader) => raster::paint(shader),
        None => raster::solid(hub_color),
    };
    raster::fill(canvas, hub, &paint, None);
}

/// Pointer and hub on a transparent layer.
pub(super) fn pointer_layer(spec: &GaugeSpec, view: &View, angle_deg: f64) -> Pixmap {
    let mut layer = view.canvas();
    draw_pointer(&mut layer, spec, view, angle_deg);
    layer
}

/// Draws the soft shadow of a pointer layer onto `canvas`, offset down-right by an amount
/// that grows with the pointer's lift above the dial.
pub(super) fn draw_shadow(canvas: &mut Pixmap, spec: &GaugeSpec, view: &View, layer: &Pixmap) {
    let lift = spec.pointer.lift_mm;
    let blur_px = (SHADOW_BLUR_PER_LIFT * lift * view.px_per_mm).round() as usize;
    let shadow = raster::shadow_of(layer, blur_px, SHADOW_OPACITY);
    let offset = [
        SHADOW_OFFSET_PER_LIFT[0] * lift * view.px_per_mm,
        SHADOW_OFFSET_PER_LIFT[1] * lift * view.px_per_mm,
    ];
    // The shadow falls on the dial only.
    let dial = view.disc_mask(view.dial_radius_px);
    raster::draw_layer(canvas, &shadow, offset, Some(&dial));
}
