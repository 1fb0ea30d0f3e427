//! Text as filled paths: the embedded DejaVu fonts, glyph outlines turned into
//! `tiny_skia` paths, sized by cap height.

use ab_glyph::{Font, FontRef, GlyphId, Outline, OutlineCurve};
use tiny_skia::{Path, PathBuilder, Transform};

use crate::spec::FontFamily;

static SANS: &[u8] = include_bytes!("../../fonts/DejaVuSans.ttf");
static SANS_BOLD: &[u8] = include_bytes!("../../fonts/DejaVuSans-Bold.ttf");
static CONDENSED: &[u8] = include_bytes!("../../fonts/DejaVuSansCondensed.ttf");
static SERIF: &[u8] = include_bytes!("../../fonts/DejaVuSerif.ttf");

/// The embedded font of a family.
pub(super) fn font(family: FontFamily) -> FontRef<'static> {
    let data = match family {
        FontFamily::Sans => SANS,
        FontFamily::SansBold => SANS_BOLD,
        FontFamily::Condensed => CONDENSED,
        FontFamily::Serif => SERIF,
    };
    FontRef::try_from_slice(data).expect("the embedded DejaVu fonts are valid TrueType (tested)")
}

/// Height of a capital `H` above the baseline, font units.
fn cap_height_units(font: &FontRef<'_>) -> f32 {
    font.outline(font.glyph_id('H'))
        // ab_glyph's outline bounds keep y_max in `min.y` and y_min in `max.y`.
        .map(|o| o.bounds.min.y.max(o.bounds.max.y))
        .filter(|h| *h > 0.0)
        .unwrap_or_else(|| 0.72 * font.ascent_unscaled())
}

/// Appends a glyph outline to `pb`, shifted right by `pen_x` font units and flipped so y
/// points down.
fn push_outline(pb: &mut PathBuilder, outline: &Outline, pen_x: f32) {
    let mut last: Option<ab_glyph::Point> = None;
    for curve in &outline.curves {
        let (start, end) = match *curve {
            OutlineCurve::Line(a, b) => (a, b),
            OutlineCurve::Quad(a, _, b) => (a, b),
            OutlineCurve::Cubic(a, _, _, b) => (a, b),
        };
        if last != Some(start) {
            if last.is_some() {
                pb.close();
            }
            pb.move_to(pen_x + start.x, -start.y);
        }
        match *curve {
            OutlineCurve::Line(_, b) => pb.line_to(pen_x + b.x, -b.y),
            OutlineCurve::Quad(_, c, b) => pb.quad_to(pen_x + c.x, -c.y, pen_x + b.x, -b.y),
            OutlineCurve::Cubic(_, c0, c1, b) => {
                pb.cubic_to(pen_x + c0.x, -c0.y, pen_x + c1.x, -c1.y, pen_x + b.x, -b.y)
            }
        }
        last = Some(end);
    }
    if last.is_some() {
        pb.close();
    }
}

/// The outline of `text` in pixels: one line, kerned, scaled so that a capital `H` is
/// `cap_height_px` tall, its bounding box centred on `center_px`. Fill it with the
/// non-zero rule. `None` when the text has no visible glyphs (empty or only spaces).
pub fn text_path(
    family: FontFamily,
    text: &str,
    center_px: [f64; 2],
    cap_height_px: f64,
) -> Option<Path> {
    let font = font(family);
    let mut pb = PathBuilder::new();
    let mut pen_x = 0.0f32;
    let mut previous: Option<GlyphId> = None;
    for c in text.chars() {
        let id = font.glyph_id(c);
        if let Some(p) = previous {
            pen_x += font.kern_unscaled(p, id);
        }
        if let Some(outline) = font.outline(id) {
            push_outline(&mut pb, &outline, pen_x);
        }
        pen_x += font.h_advance_unscaled(id);
        previous = Some(id);
    }
    let path = pb.finish()?;
    let bounds = path.compute_tight_bounds()?;
    let scale = (cap_height_px / f64::from(cap_height_units(&font))) as f32;
    let mid_x = (bounds.left() + bounds.right()) / 2.0;
    let mid_y = (bounds.top() + bounds.bottom()) / 2.0;
    let px_from_units = Transform::from_row(
        scale,
        0.0,
        0.0,
        scale,
        center_px[0] as f32 - scale * mid_x,
        center_px[1] as f32 - scale * mid_y,
    );
    path.transform(px_from_units)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, reason = "a failed unwrap is a failed test")]
mod tests {
    use super::*;

    #[test]
    fn every_font_parses_and_has_digits() {
        for family in [
            FontFamily::Sans,
            FontFamily::SansBold,
            FontFamily::Condensed,
            FontFamily::Serif,
        ] {
            let f = font(family);
            for c in "0123456789.-H".chars() {
                assert!(f.outline(f.glyph_id(c)).is_some(), "{family:?} {c:?}");
            }
        }
    }

    #[test]
    fn capital_h_is_as_tall_as_asked_and_centred() {
        let path = text_path(FontFamily::Sans, "H", [50.0, 40.0], 20.0).unwrap();
        let b = path.compute_tight_bounds().unwrap();
        assert!((b.height() - 20.0).abs() < 0.05, "{b:?}");
        assert!(((b.left() + b.right()) / 2.0 - 50.0).abs() < 0.01, "{b:?}");
        assert!(((b.top() + b.bottom()) / 2.0 - 40.0).abs() < 0.01, "{b:?}");
    }

    #[test]
    fn blank_text_has_no_path() {
        assert!(text_path(FontFamily::Sans, "", [0.0, 0.0], 10.0).is_none());
        assert!(text_path(FontFamily::Sans, "  ", [0.0, 0.0], 10.0).is_none());
    }
}
