//! Pixel plumbing shared by the drawings: the view geometry, colours, paths, layers and the
//! shadow blur.

use image::RgbaImage;
use tiny_skia::{FillRule, Mask, Paint, Path, PathBuilder, Pixmap, PixmapPaint, Shader, Transform};

use crate::spec::{Color, FaceFrame, GaugeSpec};

/// Pixel geometry of one front view: where the pivot is and how big a millimetre is.
#[derive(Debug, Clone, Copy)]
pub(super) struct View {
    /// Side of the square image, pixels.
    pub size_px: u32,
    /// Pivot, pixels.
    pub pivot_px: [f64; 2],
    /// Pixels per millimetre.
    pub px_per_mm: f64,
    /// Dial radius, pixels.
    pub dial_radius_px: f64,
}

impl View {
    pub fn new(spec: &GaugeSpec, frame: &FaceFrame) -> View {
        View {
            size_px: frame.size_px,
            pivot_px: frame.pivot_px(),
            px_per_mm: frame.px_per_mm,
            dial_radius_px: frame.dial_radius_px(spec),
        }
    }

    /// The point `radius_px` from the pivot in the direction `angle_deg` (project
    /// convention: clockwise from 12 o'clock, so the direction is `(sin, -cos)`).
    pub fn polar_px(&self, angle_deg: f64, radius_px: f64) -> [f64; 2] {
        let (sin, cos) = angle_deg.to_radians().sin_cos();
        [
            self.pivot_px[0] + radius_px * sin,
            self.pivot_px[1] - radius_px * cos,
        ]
    }

    /// A point given in millimetres from the pivot (x right, y down), pixels.
    pub fn px_from_mm(&self, x_mm: f64, y_mm: f64) -> [f64; 2] {
        [
            self.pivot_px[0] + x_mm * self.px_per_mm,
            self.pivot_px[1] + y_mm * self.px_per_mm,
        ]
    }

    /// A transparent canvas of this view's size.
    pub fn canvas(&self) -> Pixmap {
        Pixmap::new(self.size_px, self.size_px)
            .expect("the size is checked to lie in MIN_SIZE_PX..=MAX_SIZE_PX")
    }

    /// A mask that is 1 inside the circle of `radius_px` around the pivot.
    pub fn disc_mask(&self, radius_px: f64) -> Mask {
        let mut mask = Mask::new(self.size_px, self.size_px)
            .expect("the size is checked to lie in MIN_SIZE_PX..=MAX_SIZE_PX");
        if let Some(disc) = circle(self.pivot_px, radius_px) {
            mask.fill_path(&disc, FillRule::Winding, true, Transform::identity());
        }
        mask
    }
}

/// An opaque `tiny_skia` colour.
pub(super) fn opaque(c: Color) -> tiny_skia::Color {
    let [r, g, b] = c.0;
    tiny_skia::Color::from_rgba8(r, g, b, 255)
}

/// `c` moved a fraction `t` (0..1) of the way towards `toward`.
pub(super) fn mix(c: Color, toward: Color, t: f64) -> Color {
    let lerp = |a: u8, b: u8| (f64::from(a) + (f64::from(b) - f64::from(a)) * t).round() as u8;
    Color([
        lerp(c.0[0], toward.0[0]),
        lerp(c.0[1], toward.0[1]),
        lerp(c.0[2], toward.0[2]),
    ])
}

/// An anti-aliased paint with this shader.
pub(super) fn paint(shader: Shader<'_>) -> Paint<'_> {
    Paint {
        shader,
        anti_alias: true,
        ..Paint::default()
    }
}

/// An anti-aliased solid paint.
pub(super) fn solid(c: Color) -> Paint<'static> {
    paint(Shader::SolidColor(opaque(c)))
}

/// Fills `path` (non-zero rule), optionally clipped by `mask`.
pub(super) fn fill(canvas: &mut Pixmap, path: &Path, paint: &Paint<'_>, mask: Option<&Mask>) {
    canvas.fill_path(path, paint, FillRule::Winding, Transform::identity(), mask);
}

/// A circle path; `None` if the radius is not positive.
pub(super) fn circle(center_px: [f64; 2], radius_px: f64) -> Option<Path> {
    if radius_px.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
        return None;
    }
    PathBuilder::from_circle(center_px[0] as f32, center_px[1] as f32, radius_px as f32)
}

pub(super) fn move_to(pb: &mut PathBuilder, p: [f64; 2]) {
    pb.move_to(p[0] as f32, p[1] as f32);
}

pub(super) fn line_to(pb: &mut PathBuilder, p: [f64; 2]) {
    pb.line_to(p[0] as f32, p[1] as f32);
}

/// Appends a closed polygon.
pub(super) fn push_polygon(pb: &mut PathBuilder, points: &[[f64; 2]]) {
    let Some((first, rest)) = points.split_first() else {
        return;
    };
    move_to(pb, *first);
    for &p in rest {
        line_to(pb, p);
    }
    pb.close();
}

/// Appends a circular arc around the pivot from `from_deg` to `to_deg` (project angle
/// convention, either direction) as cubic Béziers of at most 45 deg each. Starts with a
/// `move_to` when `start_new` and with a `line_to` otherwise.
pub(super) fn push_arc(
    pb: &mut PathBuilder,
    view: &View,
    radius_px: f64,
    from_deg: f64,
    to_deg: f64,
    start_new: bool,
) {
    let start = view.polar_px(from_deg, radius_px);
    if start_new {
        move_to(pb, start);
    } else {
        line_to(pb, start);
    }
    let sweep_deg = to_deg - from_deg;
    let pieces = (sweep_deg.abs() / 45.0).ceil().max(1.0) as usize;
    let step_deg = sweep_deg / pieces as f64;
    // Control-point distance of a cubic that best fits a circular arc of this step.
    let handle_px = 4.0 / 3.0 * (step_deg.to_radians() / 4.0).tan() * radius_px;
    // Unit tangent at angle a in the direction of increasing angle: d/da (sin a, -cos a).
    let tangent = |a_deg: f64| {
        let (sin, cos) = a_deg.to_radians().sin_cos();
        [cos, sin]
    };
    for i in 0..pieces {
        let a0 = from_deg + step_deg * i as f64;
        let a1 = if i + 1 == pieces {
            to_deg
        } else {
            from_deg + step_deg * (i + 1) as f64
        };
        let (p0, p3) = (view.polar_px(a0, radius_px), view.polar_px(a1, radius_px));
        let (t0, t1) = (tangent(a0), tangent(a1));
        pb.cubic_to(
            (p0[0] + handle_px * t0[0]) as f32,
            (p0[1] + handle_px * t0[1]) as f32,
            (p3[0] - handle_px * t1[0]) as f32,
            (p3[1] - handle_px * t1[1]) as f32,
            p3[0] as f32,
            p3[1] as f32,
        );
    }
}

/// Draws `layer` over `canvas`, shifted by a (possibly fractional) pixel offset, optionally
/// clipped by `mask`.
pub(super) fn draw_layer(
    canvas: &mut Pixmap,
    layer: &Pixmap,
    offset_px: [f64; 2],
    mask: Option<&Mask>,
) {
    let quality = if offset_px == [0.0, 0.0] {
        tiny_skia::FilterQuality::Nearest
    } else {
        tiny_skia::FilterQuality::Bilinear
    };
    canvas.draw_pixmap(
        0,
        0,
        layer.as_ref(),
        &PixmapPaint {
            quality,
            ..PixmapPaint::default()
        },
        Transform::from_translate(offset_px[0] as f32, offset_px[1] as f32),
        mask,
    );
}

/// A black shadow of `layer`: its alpha blurred (three box passes each way, close to a
/// Gaussian of sigma ~ `radius_px`) and scaled by `opacity`.
pub(super) fn shadow_of(layer: &Pixmap, radius_px: usize, opacity: f64) -> Pixmap {
    let (w, h) = (layer.width() as usize, layer.height() as usize);
    let mut shadow = Pixmap::new(layer.width(), layer.height())
        .expect("a shadow has the size of an existing layer");
    // Only the pointer's bounding box, grown by the blur's reach, can become non-zero; the
    // blur treats samples outside the image as zero, so cropping changes nothing.
    let pixels = layer.pixels();
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
    for (i, p) in pixels.iter().enumerate() {
        if p.alpha() > 0 {
            let (x, y) = (i % w, i / w);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1));
        }
    }
    if x0 >= x1 {
        return shadow;
    }
    let reach = 3 * radius_px;
    let (x0, y0) = (x0.saturating_sub(reach), y0.saturating_sub(reach));
    let (x1, y1) = ((x1 + reach).min(w), (y1 + reach).min(h));
    let (rw, rh) = (x1 - x0, y1 - y0);
    let mut alpha: Vec<u32> = (y0..y1)
        .flat_map(|y| {
            pixels[y * w + x0..y * w + x1]
                .iter()
                .map(|p| u32::from(p.alpha()))
        })
        .collect();
    if radius_px > 0 {
        let mut line = Vec::new();
        for _ in 0..3 {
            for y in 0..rh {
                box_blur_line(&mut alpha, y * rw, 1, rw, radius_px, &mut line);
            }
            for x in 0..rw {
                box_blur_line(&mut alpha, x, rw, rh, radius_px, &mut line);
            }
        }
    }
    let scale = opacity.clamp(0.0, 1.0);
    let out = shadow.pixels_mut();
    for (j, row) in alpha.chunks_exact(rw).enumerate() {
        let start = (y0 + j) * w + x0;
        for (o, a) in out[start..start + rw].iter_mut().zip(row) {
            let a = (f64::from(*a) * scale).round().min(255.0) as u8;
            *o = tiny_skia::PremultipliedColorU8::from_rgba(0, 0, 0, a)
                .expect("black is a valid premultiplied colour at any alpha");
        }
    }
    shadow
}

/// One box-filter pass over `len` samples of `data` starting at `start` with `stride`;
/// samples beyond the ends count as zero. `scratch` is reused between calls.
fn box_blur_line(
    data: &mut [u32],
    start: usize,
    stride: usize,
    len: usize,
    radius: usize,
    scratch: &mut Vec<u32>,
) {
    scratch.clear();
    scratch.extend((0..len).map(|i| data[start + i * stride]));
    let width = (2 * radius + 1) as u32;
    let mut sum: u32 = scratch.iter().take(radius + 1).sum();
    for i in 0..len {
        data[start + i * stride] = (sum + width / 2) / width;
        if i + radius + 1 < len {
            sum += scratch[i + radius + 1];
        }
        if i >= radius {
            sum -= scratch[i - radius];
        }
    }
}

/// The pixmap as a straight-alpha RGBA image.
pub(super) fn into_image(canvas: Pixmap) -> RgbaImage {
    let (w, h) = (canvas.width(), canvas.height());
    RgbaImage::from_raw(w, h, canvas.take_demultiplied())
        .expect("a pixmap holds exactly width * height RGBA pixels")
}

#[cfg(test)]
#[allow(clippy::unwrap_used, reason = "a failed unwrap is a failed test")]
mod tests {
    use super::*;

    #[test]
    fn box_blur_keeps_mass_away_from_edges() {
        let mut data = vec![0u32; 21];
        data[10] = 210;
        let mut scratch = Vec::new();
        box_blur_line(&mut data, 0, 1, 21, 3, &mut scratch);
        assert_eq!(data.iter().sum::<u32>(), 210);
        assert_eq!(&data[7..14], &[30; 7]);
    }
}
