//! The paper's scale-region search and pointer reconstruction frame: the gauge type's
//! front-view colour template is found in the image by multi-scale zero-mean NCC around the
//! dial circle, then mapped onto the image exactly by a feature-matched RANSAC homography.
//! The result is the map from front-view millimetres to image pixels that the pointer and
//! scale stages sample through.

use gaugebot_gauge::GaugeSpec;
use gaugebot_gauge::face::{TemplateKind, render_template};
use gaugebot_gauge::spec::Template;
use gaugebot_geometry::Homography;
use image::{GrayImage, ImageBuffer, Luma, RgbaImage};

use crate::align::{AlignOptions, AlignTemplate};
use crate::dial::Circle;
use crate::error::ReadError;
use crate::features::orb::OrbOptions;
use crate::features::{
    HomographyFit, HomographyOptions, TemplateFeatures, estimate_image_from_template_features,
    set_extent,
};
use crate::filter::{crop, resize};
use crate::gray::GrayF32;
use crate::ncc::{NccOptions, NccTemplate};
use crate::polar::FaceToImage;
use crate::reading::{Evidence, Timings};

/// Settings of the template stages.
#[derive(Debug, Clone)]
pub struct TemplateOptions {
    /// Side of the prepared front-view template, pixels.
    pub template_size_px: u32,
    /// Dial radius at which the coarse NCC search runs, pixels (the image and template are
    /// shrunk to it; the homography then works at full resolution). The match only places
    /// the homography's window, which has a margin of an eighth of the template: at 36 px
    /// the search costs half the instructions it did at 48 and read the same on 40 simulated
    /// views per paper type.
    pub ncc_dial_radius_px: f64,
    /// With a template, the dial is searched in the image reduced so that its shorter side
    /// has this many pixels: the circle only seeds the NCC search around it.
    pub dial_search_px: f64,
    /// NCC settings (scales, stride).
    pub ncc: NccOptions,
    /// A template match scoring less is too weak to trust.
    pub min_ncc_score: f64,
    /// Feature and RANSAC settings; the template's features span `homography.orb.levels`
    /// pyramid levels.
    pub homography: HomographyOptions,
    /// The feature homography works at this share of the template's resolution: it only
    /// has to bring the photometric refinement within its reach, which then resamples the
    /// image at the template's own. On 160 simulated views per paper type, against 1.0:
    /// homography 8.5-10 -> 6-8.6 ms, mean error 0.060 / 0.007 / 0.016 -> 0.057 / 0.008 /
    /// 0.016 divisions (0.67 left two views unread).
    pub feature_scale: f64,
    /// The image's features are first taken on this many pyramid levels, then, if the fit
    /// fails, on all of them. The template match has brought the window to the template's
    /// scale (within its 0.8-1.2 steps) and the photometric refinement gives the
    /// precision, so one level serves all but steep views (40 simulated views per paper
    /// type: homography 12.5 -> 7.3 ms, mean error 0.049 / 0.009 / 0.015 divisions either
    /// way; gauges turned 30 degrees need the second level).
    pub first_orb_levels: usize,
    /// The homography may move the dial's points at most this share of its radius away from
    /// where the template match put them.
    pub max_disagreement: f64,
    /// A fit with at least this many inliers is well supported...
    pub well_supported_inliers: usize,
    /// ...and may move the dial this share of its radius.
    pub max_disagreement_well_supported: f64,
    /// Dense photometric refinement of the feature homography over the printed face;
    /// `None` keeps the feature fit.
    pub align: Option<AlignOptions>,
}

impl Default for TemplateOptions {
    fn default() -> Self {
        TemplateOptions {
            template_size_px: 384,
            ncc_dial_radius_px: 36.0,
            dial_search_px: 120.0,
            ncc: NccOptions::default(),
            min_ncc_score: 0.3,
            homography: HomographyOptions {
                // The template match has already brought the window to the template's
                // scale (within its 0.8-1.2 steps), so two pyramid levels cover what is
                // left even for a steep view; six cost twice the time and read no better.
                // The dense refinement polishes the fit, so 800 keypoints bring it within
                // reach as 1500 did (160 views of each type: the same errors to 0.001
                // division; at 400 steep views begin to fail).
                orb: OrbOptions {
                    levels: 2,
                    max_keypoints: 800,
                    ..OrbOptions::default()
                },
                ..HomographyOptions::default()
            },
            feature_scale: 0.8,
            first_orb_levels: 1,
            max_disagreement: 0.25,
            well_supported_inliers: 40,
            max_disagreement_well_supported: 0.45,
            align: Some(AlignOptions::default()),
        }
    }
}

/// A gauge type's template, prepared once for many readings.
pub struct PreparedTemplate {
    /// Grey front view, the pivot at its centre.
    pub gray: GrayF32,
    /// Pixels that belong to the gauge (255) in the front view.
    pub mask: GrayImage,
    /// Template pixels per dial millimetre.
    pub px_per_mm: f64,
    /// Dial radius in the template, pixels.
    pub dial_radius_px: f64,
    /// Keypoints and descriptors of the template at [`Self::feature_scale`] of its size.
    pub features: TemplateFeatures,
    /// Side of the features' template over the template's side.
    pub feature_scale: f64,
    /// The template shrunk to the NCC's working size (its dial radius
    /// [`TemplateOptions::ncc_dial_radius_px`]) and prepared at the coarse scales: the same
    /// for every view whose dial is at least that large.
    pub ncc: NccTemplate,
    /// Where the image's features are looked for, in the features' template pixels offset by
    /// [`SEARCH_PAD`] of its side: the housing widened by [`SEARCH_SLACK`] of its half-side
    /// (the template match is a similarity; a steep view or a coarse match scale puts the
    /// housing's edge up to about a tenth off it). Outside it the image holds only
    /// surroundings, whose corners cost time and can only make false matches.
    pub search_mask: GrayImage,
    /// The printed face's edge pixels for the photometric refinement, when the options
    /// ask for it.
    pub align: Option<AlignTemplate>,
}

/// Share of the dial's radius within which template pixels serve the photometric
/// refinement: the printed face, clear of the bezel's inner edge (which stands above the
/// dial plane).
const ALIGN_FACE_SHARE: f64 = 0.97;

/// The window cut around the template match for the homography: this share of the
/// template's side on each side of it.
const SEARCH_PAD: f64 = 0.12;

/// How far beyond the housing (a share of the template's half-side) image features count.
const SEARCH_SLACK: f64 = 0.15;

impl PreparedTemplate {
    /// Prepares the colour template of `spec`: drawn from the spec, or from the user's photo.
    pub fn new(spec: &GaugeSpec, options: &TemplateOptions) -> Result<PreparedTemplate, ReadError> {
        let size = options.template_size_px;
        let frame = spec.face_frame(size);
        let rgba = match &spec.template {
            Template::Drawn => render_template(spec, TemplateKind::Color, size)?,
            Template::Photo {
                path,
                pivot_px,
                dial_radius_px,
            } => photo_template(spec, path, *pivot_px, *dial_radius_px, size)?,
            Template::None => {
                return Err(ReadError::Gauge(gaugebot_gauge::GaugeError::NoTemplate {
                    gauge: spec.name.clone(),
                    reason: "its template kind is \"none\"".into(),
                }));
            }
        };
        let gray: GrayF32 = ImageBuffer::from_fn(size, size, |x, y| {
            let p = rgba.get_pixel(x, y);
            // Composite onto mid grey: outside the housing carries no information.
            let a = p[3] as f32 / 255.0;
            let l = (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32) / 255.0;
            Luma([l * a + 0.5 * (1.0 - a)])
        });
        let mask: GrayImage = ImageBuffer::from_fn(size, size, |x, y| {
            Luma([if rgba.get_pixel(x, y)[3] > 128 {
                255
            } else {
                0
            }])
        });
        let feature_gray = resize(&gray, options.feature_scale);
        let feature_side = feature_gray.width();
        let feature_mask = resize_mask(&mask, feature_side, feature_gray.height());
        let features =
            TemplateFeatures::new(&feature_gray, Some(&feature_mask), &options.homography);
        let dial_radius_px = frame.dial_radius_px(spec);
        let ncc = ncc_template(
            &gray,
            &mask,
            options.ncc_dial_radius_px / dial_radius_px,
            &options.ncc,
        );
        let pad = (feature_side as f64 * SEARCH_PAD).round() as u32;
        let search_mask =
            padded_dilation(&feature_mask, pad, SEARCH_SLACK * feature_side as f64 / 2.0);
        let c = size as f64 / 2.0;
        let face_r = dial_radius_px * ALIGN_FACE_SHARE;
        let align = options.align.as_ref().map(|align| {
            AlignTemplate::new(
                &gray,
                |x, y| (x - c).hypot(y - c) < face_r,
                [c, c],
                dial_radius_px,
                align,
            )
        });
        Ok(PreparedTemplate {
            gray,
            mask,
            px_per_mm: frame.px_per_mm,
            dial_radius_px,
            features,
            feature_scale: feature_side as f64 / size as f64,
            ncc,
            search_mask,
            align,
        })
    }

    /// Homography from face millimetres to template pixels.
    pub fn template_from_face_mm(&self) -> Homography {
        let c = self.gray.width() as f64 / 2.0;
        Homography::translation(c, c).compose(&Homography::scaling(self.px_per_mm, self.px_per_mm))
    }
}

/// The grey template and its mask resized by `scale` and prepared for the NCC search.
fn ncc_template(gray: &GrayF32, mask: &GrayImage, scale: f64, options: &NccOptions) -> NccTemplate {
    let small = resize(gray, scale);
    let small_mask = resize_mask(mask, small.width(), small.height());
    NccTemplate::new(&small, Some(&small_mask), options)
}

/// A template from a user's front-view photo: scaled and shifted so that the pivot is at
/// the centre and the dial has the spec's size in the face frame.
fn photo_template(
    spec: &GaugeSpec,
    path: &std::path::Path,
    pivot_px: [f64; 2],
    dial_radius_px: f64,
    size: u32,
) -> Result<RgbaImage, ReadError> {
    let photo =
        crate::decode::load_rgb(path, &crate::decode::DecodeLimits::default()).map_err(|e| {
            ReadError::Gauge(gaugebot_gauge::GaugeError::TemplatePhoto {
                path: path.to_path_buf(),
                message: e.to_string(),
            })
        })?;
    let frame = spec.face_frame(size);
    let k = dial_radius_px / frame.dial_radius_px(spec);
    let housing_r = size as f64 / 2.0;
    let c = size as f64 / 2.0;
    Ok(ImageBuffer::from_fn(size, size, |x, y| {
        let dx = x as f64 + 0.5 - c;
        let dy = y as f64 + 0.5 - c;
        if dx.hypot(dy) > housing_r {
            return image::Rgba([0, 0, 0, 0]);
        }
        let p = [pivot_px[0] + dx * k, pivot_px[1] + dy * k];
        match crate::polar::bilinear_rgb(&photo, p) {
            Some(rgb) => image::Rgba([
                (rgb[0] * 255.0) as u8,
                (rgb[1] * 255.0) as u8,
                (rgb[2] * 255.0) as u8,
                255,
            ]),
            None => image::Rgba([0, 0, 0, 0]),
        }
    }))
}

/// Finds the template in `gray` near the dial `circle` and returns the face-to-image map,
/// or the reason it could not.
pub fn rectify_by_template(
    template: &PreparedTemplate,
    gray: &GrayF32,
    circle: &Circle,
    options: &TemplateOptions,
    timings: &mut Timings,
    evidence: &mut Evidence,
) -> Result<FaceToImage, String> {
    let mut clock = std::time::Instant::now();
    // Nominal scale: the circle is the dial's edge (the bezel's is within the NCC's range).
    let s0 = circle.radius_px / template.dial_radius_px;
    let k = (options.ncc_dial_radius_px / circle.radius_px).min(1.0);
    let t_side = template.gray.width() as f64;
    let half = t_side * s0 * 1.25 * 0.5 * 1.2;
    let Some((region, [x0, y0])) = crop(
        gray,
        [circle.center_px[0] - half, circle.center_px[1] - half],
        [circle.center_px[0] + half, circle.center_px[1] + half],
    ) else {
        return Err("no dial found (circle outside the image)".into());
    };
    let small = resize(&region, k);
    // A dial at least the NCC's working size is shrunk to it, and the template prepared at
    // that size serves; a smaller one is searched at its own size.
    let (t_scale, found) = if k < 1.0 {
        let t_scale = options.ncc_dial_radius_px / template.dial_radius_px;
        (t_scale, template.ncc.find(&small, &options.ncc))
    } else {
        let t_scale = s0;
        let ncc = ncc_template(&template.gray, &template.mask, t_scale, &options.ncc);
        (t_scale, ncc.find(&small, &options.ncc))
    };
    timings.push("match", clock.elapsed().as_secs_f64() * 1000.0);
    clock = std::time::Instant::now();
    let Some(m) = found else {
        return Err(
            "template match too weak (the template does not fit in the dial region)".into(),
        );
    };
    evidence.template_score = Some(m.score);
    if m.score < options.min_ncc_score {
        return Err(format!("template match too weak (NCC {:.2})", m.score));
    }
    // Template pixel -> image pixel by the match: a similarity.
    let scale = t_scale * m.scale / k;
    let origin = [x0 + m.x_px / k, y0 + m.y_px / k];
    let by_match =
        Homography::translation(origin[0], origin[1]).compose(&Homography::scaling(scale, scale));

    // Homography at the template's resolution: cut the matched window (with a margin) out of
    // the image and scale it so the template and image features have the same size.
    let margin = t_side * SEARCH_PAD;
    let Some((window, [wx0, wy0])) = crop(
        gray,
        [origin[0] - margin * scale, origin[1] - margin * scale],
        [
            origin[0] + (t_side + margin) * scale,
            origin[1] + (t_side + margin) * scale,
        ],
    ) else {
        return Err("template match lies outside the image".into());
    };
    // Image pixels per pixel of the features' template.
    let f = template.feature_scale;
    let feature_px = scale / f;
    let window = resize(&window, 1.0 / feature_px);
    // Window pixel p shows features' template pixel p - offset, search-mask pixel
    // p - offset + pad.
    let pad = (t_side * f * SEARCH_PAD).round();
    let mask = window_mask(
        &template.search_mask,
        [
            pad - (origin[0] - wx0) / feature_px,
            pad - (origin[1] - wy0) / feature_px,
        ],
        window.dimensions(),
    );
    let image_from_window =
        Homography::translation(wx0, wy0).compose(&Homography::scaling(feature_px, feature_px));
    let features_from_template = Homography::scaling(f, f);
    // The homography must agree with the match on where the dial is.
    let agrees = |fit: &HomographyFit| -> Result<(), String> {
        let image_from_template = image_from_window
            .compose(&fit.image_from_template)
            .compose(&features_from_template);
        let c = t_side / 2.0;
        let r = template.dial_radius_px;
        let mut worst: f64 = 0.0;
        for i in 0..9 {
            let p = if i == 8 {
                [c, c]
            } else {
                let a = i as f64 * std::f64::consts::FRAC_PI_4;
                [c + r * a.cos(), c + r * a.sin()]
            };
            let (Some(a), Some(b)) = (image_from_template.apply(p), by_match.apply(p)) else {
                return Err("homography degenerate (maps the dial to infinity)".into());
            };
            worst = worst.max((a[0] - b[0]).hypot(a[1] - b[1]));
        }
        // The match is a similarity; a steep view foreshortens the dial away from it, and a
        // fit that many features agree on may then move it further.
        let allowed = if fit.inliers >= options.well_supported_inliers {
            options.max_disagreement_well_supported
        } else {
            options.max_disagreement
        };
        if worst > allowed * r * scale {
            return Err(format!(
                "homography degenerate (moves the dial {worst:.0} px from the template match)"
            ));
        }
        Ok(())
    };
    // Features at the window's own scale first; a steep view, foreshortened beyond what
    // they match across, takes the template's whole pyramid.
    let mut attempt = |levels: usize| -> Result<HomographyFit, String> {
        let homography = HomographyOptions {
            image_orb_levels: Some(levels),
            ..options.homography
        };
        let fit = estimate_image_from_template_features(
            &template.features,
            &window,
            Some(&mask),
            &homography,
        )
        .ok_or_else(|| "homography: too few feature inliers".to_string())?;
        evidence.homography_inliers = Some([fit.matches, fit.inliers]);
        evidence.homography_rms_px = Some(fit.rms_px / f);
        agrees(&fit)?;
        Ok(fit)
    };
    let fit = attempt(options.first_orb_levels).or_else(|first| {
        if options.homography.orb.levels > options.first_orb_levels {
            attempt(options.homography.orb.levels)
        } else {
            Err(first)
        }
    });
    timings.push("homography", clock.elapsed().as_secs_f64() * 1000.0);
    let fit = fit?;
    let mut image_from_template = image_from_window
        .compose(&fit.image_from_template)
        .compose(&features_from_template);
    if let (Some(align), Some(prepared)) = (&options.align, &template.align) {
        clock = std::time::Instant::now();
        if let Some(refined) = prepared.refine(gray, &image_from_template, align) {
            image_from_template = refined.image_from_template;
            evidence.align_iterations = Some(refined.iterations);
            evidence.align_rotation_sigma_deg = Some(refined.rotation_sigma_rad.to_degrees());
        }
        timings.push("align", clock.elapsed().as_secs_f64() * 1000.0);
    }
    Ok(FaceToImage {
        image_from_face_mm: image_from_template.compose(&template.template_from_face_mm()),
    })
}

/// `mask` on a canvas `pad` pixels larger on every side, each set pixel widened to a disc of
/// `radius`: per row, the hull of the discs' chords (the housings are convex along rows).
fn padded_dilation(mask: &GrayImage, pad: u32, radius: f64) -> GrayImage {
    let (w, h) = mask.dimensions();
    let (pw, ph) = (w + 2 * pad, h + 2 * pad);
    let mut hulls: Vec<Option<(f64, f64)>> = vec![None; ph as usize];
    let reach = radius.floor() as i64;
    for (v, row) in mask.as_raw().chunks_exact(w as usize).enumerate() {
        let Some((first, end)) = set_extent(row) else {
            continue;
        };
        let last = end - 1;
        for dv in -reach..=reach {
            let y = v as i64 + dv + pad as i64;
            if y < 0 || y >= ph as i64 {
                continue;
            }
            let half = (radius * radius - (dv * dv) as f64).sqrt();
            let a = first as f64 + pad as f64 - half;
            let b = last as f64 + pad as f64 + half;
            let hull = &mut hulls[y as usize];
            *hull = Some(hull.map_or((a, b), |(ha, hb)| (ha.min(a), hb.max(b))));
        }
    }
    ImageBuffer::from_fn(pw, ph, |x, y| {
        let inside = hulls[y as usize].is_some_and(|(a, b)| x as f64 >= a && x as f64 <= b);
        Luma([if inside { 255 } else { 0 }])
    })
}

/// The part of `search_mask` a window of `size` shows, the window's pixel `p` being the
/// mask's `p + offset` (rounded); unset where the window reaches past the mask.
fn window_mask(search_mask: &GrayImage, offset: [f64; 2], size: (u32, u32)) -> GrayImage {
    let (mw, mh) = (search_mask.width() as i64, search_mask.height() as i64);
    let (dx, dy) = (offset[0].round() as i64, offset[1].round() as i64);
    let (w, h) = (size.0 as i64, size.1 as i64);
    let mut out = GrayImage::new(size.0, size.1);
    // The window's columns that fall on the mask, copied row by row.
    let (x0, x1) = ((-dx).clamp(0, w), (mw - dx).clamp(0, w));
    for y in 0..h {
        let my = y + dy;
        if my < 0 || my >= mh || x0 >= x1 {
            continue;
        }
        let src = &search_mask.as_raw()[(my * mw + x0 + dx) as usize..][..(x1 - x0) as usize];
        out.as_mut()[(y * w + x0) as usize..][..(x1 - x0) as usize].copy_from_slice(src);
    }
    out
}

/// Nearest-neighbour resize of a mask to `w x h`.
fn resize_mask(mask: &GrayImage, w: u32, h: u32) -> GrayImage {
    let (mw, mh) = mask.dimensions();
    ImageBuffer::from_fn(w, h, |x, y| {
        let sx = ((x as f64 + 0.5) * mw as f64 / w as f64) as u32;
        let sy = ((y as f64 + 0.5) * mh as f64 / h as f64) as u32;
        *mask.get_pixel(sx.min(mw - 1), sy.min(mh - 1))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_search_mask_is_the_housing_widened_and_follows_the_window() {
        // A disc housing of radius 40 in a 100 px template, padded by 12 and widened by 6.
        let mask: GrayImage = ImageBuffer::from_fn(100, 100, |x, y| {
            let r = (x as f64 + 0.5 - 50.0).hypot(y as f64 + 0.5 - 50.0);
            Luma([if r < 40.0 { 255 } else { 0 }])
        });
        let search = padded_dilation(&mask, 12, 6.0);
        assert_eq!(search.dimensions(), (124, 124));
        let set = |m: &GrayImage, x: u32, y: u32| m.get_pixel(x, y)[0] >= 128;
        // The centre row reaches 40 + 6 px either side of the centre (62, 62), no further.
        assert!(set(&search, 62 + 45, 62) && set(&search, 62 - 45, 62));
        assert!(!set(&search, 62 + 48, 62) && !set(&search, 62 - 48, 62));
        // Rows beyond the widened disc are empty.
        assert!((0..124).all(|x| !set(&search, x, 62 - 48)));
        assert!(set(&search, 62, 62 - 45));
        // A window whose pixel p shows search-mask pixel p + (20, -10): the centre moves.
        let window = window_mask(&search, [20.0, -10.0], (90, 80));
        assert!(set(&window, 42, 72));
        assert!(!set(&window, 42 + 47, 72) && !set(&window, 0, 0));
        for y in 0..80u32 {
            for x in 0..90u32 {
                let (mx, my) = (x as i64 + 20, y as i64 - 10);
                let expected = (0..124).contains(&mx)
                    && (0..124).contains(&my)
                    && set(&search, mx as u32, my as u32);
                assert_eq!(set(&window, x, y), expected, "({x}, {y})");
            }
        }
    }
}
