//! Anti-aliased front views of a gauge and the reader's templates.
//!
//! Every picture is `size_px` x `size_px` pixels in the
//! [`FaceFrame`](crate::spec::FaceFrame) of [`GaugeSpec::face_frame`]: the square covers the
//! housing's outer extent, the pointer pivot is the image centre, x right, y down, and a
//! pointer angle `theta` (degrees clockwise from 12 o'clock, see [`crate::spec`]) points
//! along `(sin theta, -cos theta)`.
//! Layers are transparent where they draw nothing, so they stack:
//!
//! | function | draws |
//! |---|---|
//! | [`render_dial`] | the printed dial: face, bands, ticks, arc, numerals, labels |
//! | [`render_pointer`], [`render_pointer_at_angle`] | pointer and hub cap |
//! | [`render_housing`] | bezel ring or square flange around the dial window |
//! | [`render_face`] | all of it, with the pointer's soft shadow on the dial |
//! | [`render_template`] | the reader's colour template or black-on-white scale lines |
//!
//! Text uses the DejaVu fonts embedded in this crate, sized by cap height. Rendering is
//! single-threaded and does not depend on time or addresses, so the same spec, value and
//! size always give byte-identical images.
//!
//! ```
//! let spec = gaugebot_gauge::builtin("paper-type3").unwrap();
//! let face = gaugebot_gauge::face::render_face(&spec, 4.2, 128).unwrap();
//! assert_eq!(face.dimensions(), (128, 128));
//! assert_eq!(face.get_pixel(0, 0)[3], 0); // transparent outside the round housing
//! assert_eq!(face.get_pixel(64, 20)[3], 255); // the dial is opaque
//! ```

mod dial;
mod housing;
mod pointer;
mod raster;
mod text;
pub use text::text_path;

use image::RgbaImage;

use crate::error::GaugeError;
use crate::spec::{Color, GaugeSpec};
use raster::View;

/// Smallest image side the renderers draw, pixels.
pub const MIN_SIZE_PX: u32 = 16;
/// Largest image side the renderers draw, pixels.
pub const MAX_SIZE_PX: u32 = 4096;

/// Which picture [`render_template`] draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TemplateKind {
    /// The front view without the pointer: housing and dial as the camera would see the
    /// gauge with its pointer removed; transparent outside the housing.
    Color,
    /// Black (0, 0, 0) tick marks on an opaque white background; nothing else (no numerals,
    /// arc, labels or bands). Edges are anti-aliased grey.
    ScaleLines,
}

/// Checks the spec and the size and returns the view geometry.
fn view_for(spec: &GaugeSpec, size_px: u32) -> Result<View, GaugeError> {
    if !(MIN_SIZE_PX..=MAX_SIZE_PX).contains(&size_px) {
        return Err(GaugeError::BadSize {
            size_px,
            min_px: MIN_SIZE_PX,
            max_px: MAX_SIZE_PX,
        });
    }
    spec.validate()?;
    Ok(View::new(spec, &spec.face_frame(size_px)))
}

/// How far the face disc reaches under the bezel when both are drawn together, pixels, so
/// the anti-aliased edges of window and disc leave no see-through seam.
fn disc_overlap_px(spec: &GaugeSpec, view: &View) -> f64 {
    (spec.housing.bezel_width_mm * view.px_per_mm).min(1.0)
}

/// The printed dial only: face disc colour, colour bands, ticks (per `face.tick_style`),
/// scale arc, numerals and labels. Transparent (alpha 0) outside the dial disc of radius
/// `dial_diameter_mm / 2`; no pointer, no bezel.
///
/// Errors: [`GaugeError::BadSize`] for `size_px` outside
/// [`MIN_SIZE_PX`]`..=`[`MAX_SIZE_PX`]; [`GaugeError::Invalid`] for a spec that does not
/// validate.
pub fn render_dial(spec: &GaugeSpec, size_px: u32) -> Result<RgbaImage, GaugeError> {
    let view = view_for(spec, size_px)?;
    let mut canvas = view.canvas();
    dial::draw_dial(&mut canvas, spec, &view, 0.0);
    Ok(raster::into_image(canvas))
}

/// Pointer and hub cap only, at the angle of `value` ([`GaugeSpec::angle_from_value`]),
/// transparent elsewhere. The outline follows `pointer.shape` (needle, tapered, bar, arrow)
/// with the tail of `tail_mm` x `tail_width_mm` behind the pivot; the hub cap is a disc of
/// `hub_diameter_mm` in `hub_color`, lightly domed.
///
/// Errors: those of [`render_dial`], and [`GaugeError::ValueOutOfScale`] for a value off
/// the scale (see [`GaugeSpec::check_value`]). On a wrapping scale both `min` and `max` are
/// allowed (they are the same pointer position).
pub fn render_pointer(spec: &GaugeSpec, value: f64, size_px: u32) -> Result<RgbaImage, GaugeError> {
    let angle_deg = angle_for(spec, value)?;
    render_pointer_at_angle(spec, angle_deg, size_px)
}

/// The pointer drawn at an explicit angle in degrees (project convention: clockwise from 12
/// o'clock, facing the dial; any real angle, it need not lie on the scale). Otherwise the
/// same as [`render_pointer`].
///
/// Errors: those of [`render_dial`], and [`GaugeError::Invalid`] (field `angle_deg`) for a
/// non-finite angle.
pub fn render_pointer_at_angle(
    spec: &GaugeSpec,
    angle_deg: f64,
    size_px: u32,
) -> Result<RgbaImage, GaugeError> {
    let view = view_for(spec, size_px)?;
    check_angle(spec, angle_deg)?;
    Ok(raster::into_image(pointer::pointer_layer(
        spec, &view, angle_deg,
    )))
}

/// The housing only: a round bezel ring (outer radius `housing_extent_mm / 2`) or a square
/// flange (side `housing_extent_mm`, slightly rounded corners) with the dial's round window,
/// in `housing.color` with radial shading (a shadowed lip at the window, a lit crest) and
/// light from the upper left. Transparent inside the dial window and outside the housing.
///
/// Errors: those of [`render_dial`].
pub fn render_housing(spec: &GaugeSpec, size_px: u32) -> Result<RgbaImage, GaugeError> {
    let view = view_for(spec, size_px)?;
    let mut canvas = view.canvas();
    housing::draw_housing(&mut canvas, spec, &view, view.dial_radius_px);
    Ok(raster::into_image(canvas))
}

/// The complete front view on a transparent background: the dial, the pointer's soft shadow
/// (offset down-right in proportion to `pointer.lift_mm`), the pointer, and the housing
/// (drawn last, since the bezel stands in front of the dial and the pointer). This is what
/// `gaugebot render face` writes.
///
/// Errors: those of [`render_pointer`].
pub fn render_face(spec: &GaugeSpec, value: f64, size_px: u32) -> Result<RgbaImage, GaugeError> {
    let angle_deg = angle_for(spec, value)?;
    let view = view_for(spec, size_px)?;
    let mut canvas = view.canvas();
    dial::draw_dial(&mut canvas, spec, &view, disc_overlap_px(spec, &view));
    let layer = pointer::pointer_layer(spec, &view, angle_deg);
    pointer::draw_shadow(&mut canvas, spec, &view, &layer);
    raster::draw_layer(&mut canvas, &layer, [0.0, 0.0], None);
    housing::draw_housing(&mut canvas, spec, &view, view.dial_radius_px);
    Ok(raster::into_image(canvas))
}

/// The reader's front-view templates (the seed paper's Fig. 14).
///
/// - [`TemplateKind::Color`]: [`render_face`] without pointer and shadow.
/// - [`TemplateKind::ScaleLines`]: the tick marks only, black on opaque white.
///
/// Errors: those of [`render_dial`].
pub fn render_template(
    spec: &GaugeSpec,
    kind: TemplateKind,
    size_px: u32,
) -> Result<RgbaImage, GaugeError> {
    let view = view_for(spec, size_px)?;
    let mut canvas = view.canvas();
    match kind {
        TemplateKind::Color => {
            dial::draw_dial(&mut canvas, spec, &view, disc_overlap_px(spec, &view));
            housing::draw_housing(&mut canvas, spec, &view, view.dial_radius_px);
        }
        TemplateKind::ScaleLines => {
            canvas.fill(tiny_skia::Color::WHITE);
            let clip = view.disc_mask(view.dial_radius_px);
            dial::draw_ticks(&mut canvas, spec, &view, Color::BLACK, Some(&clip));
        }
    }
    Ok(raster::into_image(canvas))
}

/// The pointer angle of a value on the scale, or the out-of-scale error.
fn angle_for(spec: &GaugeSpec, value: f64) -> Result<f64, GaugeError> {
    spec.check_value(value)?;
    Ok(spec
        .angle_from_value(value)
        .expect("check_value and angle_from_value accept the same values"))
}

fn check_angle(spec: &GaugeSpec, angle_deg: f64) -> Result<(), GaugeError> {
    if angle_deg.is_finite() {
        Ok(())
    } else {
        Err(GaugeError::Invalid {
            gauge: spec.name.clone(),
            field: "angle_deg".to_string(),
            message: format!("a pointer angle must be a finite number of degrees, not {angle_deg}"),
        })
    }
}

#[cfg(test)]
mod tests;
