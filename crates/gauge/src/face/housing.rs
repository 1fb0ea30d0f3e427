//! The housing: a round bezel ring or a square flange around the dial window.

use tiny_skia::{
    FillRule, GradientStop, LinearGradient, Path, PathBuilder, Pixmap, Point, RadialGradient,
    SpreadMode, Transform,
};

use super::raster::{self, View};
use crate::spec::{Color, GaugeSpec, HousingShape};

/// Corner radius of a square flange as a fraction of its side (capped by the bezel width).
const FLANGE_CORNER_FRACTION: f64 = 0.06;
/// Width of the darker lip around the window, as a fraction of the bezel width.
const LIP_FRACTION: f64 = 0.14;
/// Strength of the top-left light / bottom-right shade over the whole housing (alpha).
const LIGHT_ALPHA: f32 = 0.16;
/// Strength of the bottom-right shade.
const SHADE_ALPHA: f32 = 0.22;

/// Draws the housing onto `canvas`, leaving a round window of `window_radius_px`.
pub(super) fn draw_housing(
    canvas: &mut Pixmap,
    spec: &GaugeSpec,
    view: &View,
    window_radius_px: f64,
) {
    let h = &spec.housing;
    let half_px = spec.housing_extent_mm() / 2.0 * view.px_per_mm;
    let bezel_px = h.bezel_width_mm * view.px_per_mm;
    if !(bezel_px > 0.0 && half_px > window_radius_px) {
        return;
    }
    let c = view.pivot_px;
    let mut pb = PathBuilder::new();
    let outer_reach_px = match h.shape {
        HousingShape::Round => {
            pb.push_circle(c[0] as f32, c[1] as f32, half_px as f32);
            half_px
        }
        HousingShape::Square => {
            let corner = (FLANGE_CORNER_FRACTION * 2.0 * half_px).min(bezel_px);
            push_rounded_square(&mut pb, c, half_px, corner);
            // Distance from the pivot to the farthest point of the rounded square.
            (half_px - corner) * std::f64::consts::SQRT_2 + corner
        }
    };
    pb.push_circle(c[0] as f32, c[1] as f32, window_radius_px as f32);
    let Some(path) = pb.finish() else {
        return;
    };
    let base = h.color;
    // Radial profile across the rim, from the window outwards: a shadowed lip, a bright
    // rounded crest, and a darker outer edge (a round bezel) or a flat flange (square).
    let lip_end = window_radius_px + LIP_FRACTION * (half_px - window_radius_px);
    let at = |r: f64| (r / outer_reach_px) as f32;
    let stops = match h.shape {
        HousingShape::Round => {
            let width = half_px - window_radius_px;
            vec![
                GradientStop::new(at(window_radius_px), rim(base, Color::BLACK, 0.55)),
                GradientStop::new(at(lip_end), rim(base, Color::BLACK, 0.1)),
                GradientStop::new(
                    at(window_radius_px + 0.42 * width),
                    rim(base, Color::WHITE, 0.3),
                ),
                GradientStop::new(at(window_radius_px + 0.78 * width), rim(base, base, 0.0)),
                GradientStop::new(1.0, rim(base, Color::BLACK, 0.4)),
            ]
        }
        HousingShape::Square => vec![
            GradientStop::new(at(window_radius_px), rim(base, Color::BLACK, 0.55)),
            GradientStop::new(at(lip_end), rim(base, Color::WHITE, 0.22)),
            GradientStop::new(at(lip_end + 0.2 * bezel_px), rim(base, base, 0.0)),
            GradientStop::new(1.0, rim(base, Color::BLACK, 0.12)),
        ],
    };
    let center = Point::from_xy(c[0] as f32, c[1] as f32);
    let paint = RadialGradient::new(
        center,
        0.0,
        center,
        outer_reach_px as f32,
        stops,
        SpreadMode::Pad,
        Transform::identity(),
    )
    .map(raster::paint)
    .unwrap_or_else(|| raster::solid(base));
    fill_even_odd(canvas, &path, &paint);
    // Light from the upper left over the whole housing.
    let light = LinearGradient::new(
        Point::from_xy((c[0] - half_px) as f32, (c[1] - half_px) as f32),
        Point::from_xy((c[0] + half_px) as f32, (c[1] + half_px) as f32),
        vec![
            GradientStop::new(
                0.0,
                tiny_skia::Color::from_rgba(1.0, 1.0, 1.0, LIGHT_ALPHA)
                    .unwrap_or(tiny_skia::Color::TRANSPARENT),
            ),
            GradientStop::new(0.5, tiny_skia::Color::TRANSPARENT),
            GradientStop::new(
                1.0,
                tiny_skia::Color::from_rgba(0.0, 0.0, 0.0, SHADE_ALPHA)
                    .unwrap_or(tiny_skia::Color::TRANSPARENT),
            ),
        ],
        SpreadMode::Pad,
        Transform::identity(),
    );
    if let Some(shader) = light {
        fill_even_odd(canvas, &path, &raster::paint(shader));
    }
}

/// `base` moved a fraction `t` towards `toward`, as an opaque gradient colour.
fn rim(base: Color, toward: Color, t: f64) -> tiny_skia::Color {
    raster::opaque(raster::mix(base, toward, t))
}

fn fill_even_odd(canvas: &mut Pixmap, path: &Path, paint: &tiny_skia::Paint<'_>) {
    canvas.fill_path(path, paint, FillRule::EvenOdd, Transform::identity(), None);
}

/// Appends a square of half-side `half` centred on `c` with corners rounded by `corner`.
fn push_rounded_square(pb: &mut PathBuilder, c: [f64; 2], half: f64, corner: f64) {
    let (l, t, r, b) = (c[0] - half, c[1] - half, c[0] + half, c[1] + half);
    let k = corner * (1.0 - 0.552_284_749_8); // cubic handle for a quarter circle
    let f = |v: f64| v as f32;
    pb.move_to(f(l + corner), f(t));
    pb.line_to(f(r - corner), f(t));
    pb.cubic_to(f(r - k), f(t), f(r), f(t + k), f(r), f(t + corner));
    pb.line_to(f(r), f(b - corner));
    pb.cubic_to(f(r), f(b - k), f(r - k), f(b), f(r - corner), f(b));
    pb.line_to(f(l + corner), f(b));
    pb.cubic_to(f(l + k), f(b), f(l), f(b - k), f(l), f(b - corner));
    pb.line_to(f(l), f(t + corner));
    pb.cubic_to(f(l), f(t + k), f(l + k), f(t), f(l + corner), f(t));
    pb.close();
}
