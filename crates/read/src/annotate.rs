//! Pictures of a reading, so a person can check it at a glance: the dial found, the scale
//! region the reading used, the pointer line and the value with its status.

use gaugebot_gauge::GaugeSpec;
use gaugebot_gauge::face::text_path;
use gaugebot_gauge::spec::FontFamily;
use gaugebot_geometry::Homography;
use image::RgbImage;
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Stroke, Transform};

use crate::reading::{Reading, Status};

/// Draws `reading` over `image`.
pub fn annotate(image: &RgbImage, spec: &GaugeSpec, reading: &Reading) -> RgbImage {
    let (w, h) = image.dimensions();
    let Some(mut pixmap) = Pixmap::new(w, h) else {
        return image.clone();
    };
    for (dst, src) in pixmap.pixels_mut().iter_mut().zip(image.pixels()) {
        *dst = tiny_skia::ColorU8::from_rgba(src[0], src[1], src[2], 255).premultiply();
    }
    let line = (w.min(h) as f32 / 300.0).max(1.0);
    let ev = &reading.evidence;
    if let Some([x, y, rw, rh]) = ev.located_px {
        // The region a small dial was located in and read from.
        let [x0, y0, x1, y1] = [x, y, x + rw, y + rh].map(|v| v as f64);
        stroke_polyline(
            &mut pixmap,
            &[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]],
            Color::from_rgba8(255, 200, 40, 200),
            line,
        );
    }
    if let Some([cx, cy, r]) = ev.dial_circle_px {
        stroke_circle(
            &mut pixmap,
            cx,
            cy,
            r,
            Color::from_rgba8(40, 220, 60, 220),
            line,
        );
    }
    if let Some(rows) = ev.image_from_face_mm {
        let map = Homography::from_rows(rows);
        // The scale's arc: the region the value was read from.
        let r_scale = spec.face.scale_radius * spec.dial_diameter_mm / 2.0;
        let (a0, a1) = (
            spec.start_angle_deg().min(spec.end_angle_deg()),
            spec.start_angle_deg().max(spec.end_angle_deg()),
        );
        let steps = 90;
        let arc: Vec<[f64; 2]> = (0..=steps)
            .filter_map(|i| {
                let a = (a0 + (a1 - a0) * i as f64 / steps as f64).to_radians();
                map.apply([r_scale * a.sin(), -r_scale * a.cos()])
            })
            .collect();
        stroke_polyline(
            &mut pixmap,
            &arc,
            Color::from_rgba8(40, 140, 255, 230),
            line * 1.5,
        );
        if let Some(angle) = reading.pointer_angle_deg {
            let a = angle.to_radians();
            let len = spec.pointer.length_mm;
            let (Some(p0), Some(p1)) = (
                map.apply([0.0, 0.0]),
                map.apply([len * a.sin(), -len * a.cos()]),
            ) else {
                return to_rgb(&pixmap);
            };
            stroke_polyline(
                &mut pixmap,
                &[p0, p1],
                Color::from_rgba8(255, 40, 40, 230),
                line * 1.5,
            );
            stroke_circle(
                &mut pixmap,
                p0[0],
                p0[1],
                3.0 * line as f64,
                Color::from_rgba8(255, 40, 40, 230),
                line,
            );
        }
    }
    let (label, color) = match (reading.status, reading.value) {
        (Status::Unread, _) | (_, None) => (
            format!("UNREAD: {}", reading.reason.as_deref().unwrap_or("")),
            Color::from_rgba8(255, 60, 60, 255),
        ),
        (status, Some(v)) => (
            format!(
                "{}{v:.3} +/- {:.3} {}",
                if status == Status::Uncertain {
                    "? "
                } else {
                    ""
                },
                reading.uncertainty.unwrap_or(f64::NAN),
                reading.unit
            ),
            if status == Status::Ok {
                Color::from_rgba8(60, 255, 90, 255)
            } else {
                Color::from_rgba8(255, 200, 40, 255)
            },
        ),
    };
    // The value first, then why it is not ok, wrapped to the image's width.
    let mut text = label;
    if reading.status == Status::Uncertain
        && let Some(reason) = &reading.reason
    {
        text = format!("{text}: {reason}");
    }
    let text: String = text.chars().filter(|c| c.is_ascii()).collect();
    let cap = (h as f64 / 24.0).clamp(8.0, 40.0);
    // Bold capitals and digits run about 0.84 of the cap height apart.
    let per_line = (((w as f64 - cap) / (cap * 0.84)).floor() as usize).max(8);
    let lines: Vec<String> = wrap_words(&text, per_line)
        .into_iter()
        .take(MAX_LABEL_LINES)
        .collect();
    // One centre for every line, so that they stand as a block from the left edge.
    let longest = lines.iter().map(|l| l.len()).max().unwrap_or(0);
    let x_center = (longest as f64 * cap * 0.42 + cap * 0.5).min(w as f64 / 2.0);
    for (i, line) in lines.iter().enumerate() {
        let y = cap * 1.2 + i as f64 * cap * 1.5;
        let Some(path) = text_path(FontFamily::SansBold, line, [x_center, y], cap) else {
            continue;
        };
        let mut shadow = Paint::default();
        shadow.set_color(Color::from_rgba8(0, 0, 0, 200));
        shadow.anti_alias = true;
        let thick = Stroke {
            width: (cap * 0.25) as f32,
            ..Stroke::default()
        };
        pixmap.stroke_path(&path, &shadow, &thick, Transform::identity(), None);
        let mut paint = Paint::default();
        paint.set_color(color);
        paint.anti_alias = true;
        pixmap.fill_path(
            &path,
            &paint,
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }
    to_rgb(&pixmap)
}

/// Lines of the label drawn at most; a longer reason is cut.
const MAX_LABEL_LINES: usize = 4;

/// `text` in lines of at most `width` characters, broken between words (a longer word
/// alone on its line, cut).
fn wrap_words(text: &str, width: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        let word: String = word.chars().take(width).collect();
        if !line.is_empty() && line.len() + 1 + word.len() > width {
            lines.push(std::mem::take(&mut line));
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(&word);
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

fn stroke(pixmap: &mut Pixmap, path: &tiny_skia::Path, color: Color, width: f32) {
    let mut paint = Paint::default();
    paint.set_color(color);
    paint.anti_alias = true;
    let stroke = Stroke {
        width,
        ..Stroke::default()
    };
    pixmap.stroke_path(path, &paint, &stroke, Transform::identity(), None);
}

/// Strokes the open polyline through `points` (nothing for fewer than two).
fn stroke_polyline(pixmap: &mut Pixmap, points: &[[f64; 2]], color: Color, width: f32) {
    let mut pb = PathBuilder::new();
    for (i, p) in points.iter().enumerate() {
        if i == 0 {
            pb.move_to(p[0] as f32, p[1] as f32);
        } else {
            pb.line_to(p[0] as f32, p[1] as f32);
        }
    }
    if let Some(path) = pb.finish() {
        stroke(pixmap, &path, color, width);
    }
}

fn stroke_circle(pixmap: &mut Pixmap, cx: f64, cy: f64, r: f64, color: Color, width: f32) {
    if let Some(path) = PathBuilder::from_circle(cx as f32, cy as f32, r.max(0.5) as f32) {
        stroke(pixmap, &path, color, width);
    }
}

fn to_rgb(pixmap: &Pixmap) -> RgbImage {
    let (w, h) = (pixmap.width(), pixmap.height());
    let mut out = RgbImage::new(w, h);
    for (dst, src) in out.pixels_mut().zip(pixmap.pixels()) {
        let c = src.demultiply();
        *dst = image::Rgb([c.red(), c.green(), c.blue()]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::wrap_words;

    #[test]
    fn words_wrap_within_the_width_and_nothing_is_lost() {
        let text = "UNREAD: pointer not found (best candidate covers 19 % of its length)";
        let lines = wrap_words(text, 20);
        assert!(lines.iter().all(|l| l.len() <= 20), "{lines:?}");
        assert_eq!(lines.join(" "), text);
        assert_eq!(lines[0], "UNREAD: pointer not");
    }

    #[test]
    fn a_word_longer_than_the_width_is_cut_on_its_own_line() {
        assert_eq!(wrap_words("ab abcdefgh c", 4), ["ab", "abcd", "c"]);
        assert!(wrap_words("   ", 4).is_empty());
    }
}
