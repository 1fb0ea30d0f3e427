//! The pointer, its hub cap and its shadow.

use tiny_skia::{
    GradientStop, Path, PathBuilder, Pixmap, Point, RadialGradient, SpreadMode, Transform,
};

use super::raster::{self, View};
use crate::spec::{Color, GaugeSpec, PointerShape};

/// A needle's pointed end is this many widths long.
const NEEDLE_TIP_IN_WIDTHS: f64 = 2.0;
/// A bar's pointed end is this many widths long.
const BAR_TIP_IN_WIDTHS: f64 = 1.2;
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

/// The pointer outline in pixels at `angle_deg`.
fn pointer_path(spec: &GaugeSpec, view: &View, angle_deg: f64) -> Option<Path> {
    let mut pb = PathBuilder::new();
    raster::push_polygon(&mut pb, &outline_mm(spec));
    let ppm = view.px_per_mm as f32;
    // Rotating the frame clockwise by the angle (y down) turns "up" into (sin, -cos).
    let image_from_pointer = Transform::from_scale(ppm, ppm)
        .post_rotate(angle_deg as f32)
        .post_translate(view.pivot_px[0] as f32, view.pivot_px[1] as f32);
    pb.finish()?.transform(image_from_pointer)
}

/// Draws pointer and hub cap onto `canvas`.
pub(super) fn draw_pointer(canvas: &mut Pixmap, spec: &GaugeSpec, view: &View, angle_deg: f64) {
    let p = &spec.pointer;
    if let Some(path) = pointer_path(spec, view, angle_deg) {
        raster::fill(canvas, &path, &raster::solid(p.color), None);
    }
    let hub_color = p.hub_color.unwrap_or(p.color);
    let r = p.hub_diameter_mm / 2.0 * view.px_per_mm;
    let Some(hub) = raster::circle(view.pivot_px, r) else {
        return;
    };
    // A domed cap lit from the upper left.
    let c = view.pivot_px;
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
    raster::fill(canvas, &hub, &paint, None);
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
