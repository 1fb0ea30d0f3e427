//! Finding a small dial in a wider view before it is read.
//!
//! A dial read without a template is read from its own geometry, and those steps assume a
//! tight crop: the dial filling most of the image (the real water-meter crops). In a zoomed
//! PTZ frame a 14 mm sub-dial may fill a third of the frame, and the largest circle there is
//! the housing, or none at all. So the dial is found first: among the circles of the frame,
//! the best supported one that holds nearly all of the pointer's colour, with the pointer
//! reaching its centre (the pivot) and its tip as far out as the spec's pointer length says,
//! is the dial; the frame is then cropped to it.

use image::RgbImage;

use crate::dial::{Circle, CircleOptions, find_circles};
use crate::filter::resize;
use crate::gray::GrayF32;
use crate::pointer::chroma_likeness;

/// How to locate a dial by its coloured pointer.
#[derive(Debug, Clone)]
pub struct LocateOptions {
    /// The search runs on the image reduced so that its shorter side has this many pixels.
    pub search_px: f64,
    /// Smallest dial radius searched, as a share of the image's shorter side.
    pub min_radius: f64,
    /// A dial at least this large (radius over the shorter side) already fills the image:
    /// nothing to crop.
    pub tight_radius: f64,
    /// A pixel counts as pointer when its colour likeness reaches this share of the
    /// likeness at [`Self::likeness_quantile`] of the frame's pixels...
    pub relative_likeness: f32,
    /// ... (the pointer's own pixels: it covers more than the top 0.2 % of a frame) ...
    pub likeness_quantile: f64,
    /// ... and at least this.
    pub min_likeness: f32,
    /// The dial holds at least this share of the pointer-coloured pixels of the image.
    pub min_share_inside: f64,
    /// The pointer-coloured pixels cover at most this many times the share of the dial that
    /// the spec's pointer covers (a circle the pointer fills is its hub).
    pub max_cover_ratio: f64,
    /// The pointer reaches within this share of the radius of the dial's centre.
    pub max_pivot_gap: f64,
    /// The tip: this quantile of the pointer pixels' distances from the dial's centre.
    pub tip_quantile: f64,
    /// The tip's distance from the centre over the spec's, as a share of the radius: this
    /// range passes (a pointer pointing along the direction the dial leans away in is
    /// foreshortened).
    pub reach_range: [f64; 2],
    /// Half-side of the crop, in dial radii.
    pub margin: f64,
}

impl Default for LocateOptions {
    fn default() -> Self {
        LocateOptions {
            search_px: 180.0,
            min_radius: 0.08,
            tight_radius: 0.4,
            relative_likeness: 0.5,
            likeness_quantile: 0.998,
            min_likeness: 0.1,
            min_share_inside: 0.85,
            max_cover_ratio: 2.5,
            max_pivot_gap: 0.3,
            tip_quantile: 0.98,
            reach_range: [0.6, 1.2],
            margin: 1.1,
        }
    }
}

/// What the spec says of a pointer's place on its dial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointerFootprint {
    /// Share of the dial's area the pointer covers.
    pub cover: f64,
    /// Distance of the tip from the pivot over the dial's radius.
    pub reach: f64,
}

/// A square region of an image holding one dial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DialRegion {
    /// Left and top of the crop, pixels.
    pub origin_px: [u32; 2],
    /// Width and height of the crop, pixels (square unless clipped by the image's edge).
    pub size_px: [u32; 2],
    /// The dial's circle, in the image's pixels.
    pub circle: Circle,
}

/// The dial whose pointer has chromaticity `direction` and the `footprint` on it, when it
/// is small in `image` (a radius under [`LocateOptions::tight_radius`] of the shorter
/// side); `None` when no circle holds the pointer or the dial already fills the image.
pub fn locate_by_pointer(
    image: &RgbImage,
    gray: &GrayF32,
    direction: [f32; 3],
    footprint: PointerFootprint,
    options: &LocateOptions,
) -> Option<DialRegion> {
    let (w, h) = image.dimensions();
    let short = w.min(h) as f64;
    if short < 8.0 {
        return None;
    }
    let k = (options.search_px / short).min(1.0);
    let small = resize(gray, k);
    let (sw, sh) = small.dimensions();
    // Pointer colour sampled at the reduced image's pixel centres. Coloured light and haze
    // take much of a pointer's saturation, so the cut is relative to the most pointer-like
    // pixels of the frame.
    let samples: Vec<([f64; 2], f32)> = (0..sh)
        .flat_map(|y| (0..sw).map(move |x| (x, y)))
        .map(|(x, y)| {
            let fx = (((x as f64 + 0.5) / k) as u32).min(w - 1);
            let fy = (((y as f64 + 0.5) / k) as u32).min(h - 1);
            let p = image.get_pixel(fx, fy).0.map(|v| v as f32 / 255.0);
            (
                [x as f64 + 0.5, y as f64 + 0.5],
                chroma_likeness(p, direction),
            )
        })
        .collect();
    let mut values: Vec<f32> = samples.iter().map(|s| s.1).collect();
    let at = ((values.len() - 1) as f64 * options.likeness_quantile) as usize;
    let (_, top, _) = values.select_nth_unstable_by(at, f32::total_cmp);
    let cut = (*top * options.relative_likeness).max(options.min_likeness);
    let mask: Vec<[f64; 2]> = samples
        .into_iter()
        .filter_map(|(p, like)| (like >= cut).then_some(p))
        .collect();
    if mask.len() < 12 {
        return None;
    }
    let circle_options = CircleOptions {
        min_radius_px: (short * options.min_radius * k).max(6.0),
        max_radius_px: short * 0.75 * k,
        ..CircleOptions::default()
    };
    let circles = find_circles(&small, &circle_options, 24);
    // The dial holds the pointer, whose hub is at its centre, and the pointer's tip reaches
    // the share of its radius the spec says: that tells the dial from the hub, from the ring
    // of numerals the tip touches, and from the housing around it. Seen at an angle the tip
    // reaches less far (down to the cosine of the angle), hence the range.
    let fits = |c: &Circle| {
        let r2 = c.radius_px * c.radius_px;
        let gap2 = (c.radius_px * options.max_pivot_gap).powi(2);
        let mut inside: Vec<f64> = mask
            .iter()
            .map(|p| (p[0] - c.center_px[0]).powi(2) + (p[1] - c.center_px[1]).powi(2))
            .filter(|&d2| d2 <= r2)
            .collect();
        if inside.len() < 12 || (inside.len() as f64) < options.min_share_inside * mask.len() as f64
        {
            return false;
        }
        let cover = inside.len() as f64 / (std::f64::consts::PI * r2);
        let at = ((inside.len() - 1) as f64 * options.tip_quantile) as usize;
        let (_, tip2, _) = inside.select_nth_unstable_by(at, f64::total_cmp);
        let reach = tip2.sqrt() / c.radius_px / footprint.reach;
        let reaches_centre = inside.iter().any(|&d2| d2 <= gap2);
        reaches_centre
            && cover <= options.max_cover_ratio * footprint.cover
            && (options.reach_range[0]..=options.reach_range[1]).contains(&reach)
    };
    let dial = circles
        .into_iter()
        .filter(fits)
        .max_by(|a, b| a.support.total_cmp(&b.support))?;
    let circle = Circle {
        center_px: [dial.center_px[0] / k, dial.center_px[1] / k],
        radius_px: dial.radius_px / k,
        ..dial
    };
    if circle.radius_px >= options.tight_radius * short {
        return None;
    }
    let half = circle.radius_px * options.margin;
    let x0 = (circle.center_px[0] - half).floor().max(0.0) as u32;
    let y0 = (circle.center_px[1] - half).floor().max(0.0) as u32;
    let x1 = ((circle.center_px[0] + half).ceil() as u32).min(w);
    let y1 = ((circle.center_px[1] + half).ceil() as u32).min(h);
    (x1 > x0 + 8 && y1 > y0 + 8).then_some(DialRegion {
        origin_px: [x0, y0],
        size_px: [x1 - x0, y1 - y0],
        circle,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gray::gray_from_rgb;
    use image::Rgb;

    const RED: [f32; 3] = [0.8, -0.3, -0.5];

    fn direction() -> [f32; 3] {
        let n = RED.iter().map(|v| v * v).sum::<f32>().sqrt();
        RED.map(|v| v / n)
    }

    /// A light dial of radius `r` at `c` with a dark rim, in a housing ring, and a red
    /// teardrop pointer (hub at the centre, tip at 0.7 r to the right), on a grey frame.
    fn scene(w: u32, h: u32, c: [f64; 2], r: f64) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            let (dx, dy) = (x as f64 + 0.5 - c[0], y as f64 + 0.5 - c[1]);
            let d = dx.hypot(dy);
            let hub = d < 0.3 * r;
            let blade = dx > 0.0 && dx < 0.7 * r && dy.abs() < 0.12 * r * (1.0 - dx / (0.7 * r));
            if hub || blade {
                Rgb([220, 40, 30])
            } else if d < r {
                Rgb([240, 240, 235])
            } else if d < 1.25 * r {
                Rgb([150, 150, 150])
            } else {
                Rgb([90, 100, 95])
            }
        })
    }

    fn footprint() -> PointerFootprint {
        PointerFootprint {
            cover: 0.12,
            reach: 0.7,
        }
    }

    #[test]
    fn a_small_dial_is_found_by_the_circle_that_holds_its_pointer() {
        let img = scene(768, 432, [300.0, 250.0], 70.0);
        let region = locate_by_pointer(
            &img,
            &gray_from_rgb(&img),
            direction(),
            footprint(),
            &LocateOptions::default(),
        )
        .expect("located");
        let c = region.circle;
        // The dial's rim, not the housing (87 px) nor the hub (21 px).
        assert!((c.radius_px - 70.0).abs() < 6.0, "{c:?}");
        assert!((c.center_px[0] - 300.0).abs() < 4.0 && (c.center_px[1] - 250.0).abs() < 4.0);
        let [x, y] = region.origin_px;
        let [w, h] = region.size_px;
        assert!(
            x <= 230 && y <= 180 && x + w >= 370 && y + h >= 320,
            "{region:?}"
        );
        assert!(w < 170 && h < 170, "a tight crop: {region:?}");
    }

    #[test]
    fn a_dial_that_fills_the_image_is_left_as_it_is() {
        let img = scene(200, 200, [100.0, 100.0], 90.0);
        let gray = gray_from_rgb(&img);
        let o = LocateOptions::default();
        assert_eq!(
            locate_by_pointer(&img, &gray, direction(), footprint(), &o),
            None
        );
    }

    #[test]
    fn no_pointer_colour_means_no_dial() {
        let mut img = scene(768, 432, [300.0, 250.0], 70.0);
        for p in img.pixels_mut() {
            let g = ((p.0[0] as u32 + p.0[1] as u32 + p.0[2] as u32) / 3) as u8;
            *p = Rgb([g, g, g]);
        }
        let gray = gray_from_rgb(&img);
        let o = LocateOptions::default();
        assert_eq!(
            locate_by_pointer(&img, &gray, direction(), footprint(), &o),
            None
        );
    }
}
