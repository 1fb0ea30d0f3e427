//! Local features and the template-to-image homography: the seed paper maps a camera image
//! of a gauge onto its front-view template by matching SURF features and fitting a
//! homography with RANSAC.
//!
//! | module | what |
//! |---|---|
//! | [`integral`] | summed-area tables (box sums in four look-ups) |
//! | [`surf`] | SURF detector, orientation and 64-D descriptor (and upright U-SURF) |
//! | [`orb`] | ORB: FAST-9 on a pyramid, Harris ranking, steered BRIEF (patent-free) |
//! | [`matching`] | brute-force matching, Lowe's ratio test, cross-check |
//! | [`ransac`] | seeded RANSAC homography with least-squares refinement |
//!
//! The entry point is [`estimate_image_from_template`], or, to describe a template once and
//! read many images of that gauge type, [`TemplateFeatures`] with
//! [`estimate_image_from_template_features`].
//!
//! # Conventions
//!
//! - Positions are continuous pixel coordinates (pixel `(i, j)` covers
//!   `[i, i+1) x [j, j+1)`), x right, y down.
//! - Keypoint angles are radians in `(-pi, pi]`, 0 along +x, positive toward +y (clockwise
//!   on the screen).
//! - Everything is deterministic: rayon is used only where each item is computed on its
//!   own and collected in order, and RANSAC draws from a seeded generator, so results do not
//!   depend on the number of threads.
//!
//! # Example
//!
//! ```no_run
//! use gaugebot_read::features::{HomographyOptions, TemplateFeatures, estimate_image_from_template_features};
//! # fn load() -> (gaugebot_read::gray::GrayF32, image::GrayImage, Vec<gaugebot_read::gray::GrayF32>) { unimplemented!() }
//! let (template, mask, crops) = load();
//! let options = HomographyOptions::default();
//! let features = TemplateFeatures::new(&template, Some(&mask), &options);
//! for crop in &crops {
//!     // No search mask: keypoints anywhere in the crop count.
//!     if let Some(fit) = estimate_image_from_template_features(&features, crop, None, &options) {
//!         let pivot_in_image = fit.image_from_template.apply([256.0, 256.0]);
//!         println!("{pivot_in_image:?}: {} inliers, {:.2} px rms", fit.inliers, fit.rms_px);
//!     }
//! }
//! ```

pub mod integral;
pub mod matching;
pub mod orb;
pub mod ransac;
pub mod surf;

use gaugebot_geometry::Homography;
use image::GrayImage;
use serde::{Deserialize, Serialize};

use crate::gray::GrayF32;
use matching::{MatchOptions, match_orb, match_surf};
use orb::{OrbDescriptor, OrbOptions, orb_features};
use ransac::{RansacOptions, ransac_homography};
use surf::{SurfDescriptor, SurfOptions, surf_features};

/// A detected interest point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Keypoint {
    /// Position, x (continuous pixel coordinates of the image it was found in).
    pub x: f64,
    /// Position, y.
    pub y: f64,
    /// Scale, pixels: SURF's Gaussian `sigma = 1.2 L / 9` of filter size `L`; ORB's pyramid
    /// level pixel size (`1.2^level`, the patch radius is `15 scale`).
    pub scale: f64,
    /// Orientation, radians in `(-pi, pi]` (0 along +x, positive toward +y); 0 for U-SURF.
    pub angle_rad: f64,
    /// Detector strength: SURF's determinant of the Hessian, ORB's Harris score.
    pub response: f32,
}

/// Which features to match.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FeatureKind {
    /// SURF with orientation assignment (rotation invariant), as in the seed paper.
    Surf,
    /// U-SURF: SURF without orientation, for near-upright views.
    UprightSurf,
    /// ORB (FAST + steered BRIEF, Hamming matching), patent-free.
    Orb,
}

/// Settings of [`estimate_image_from_template`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HomographyOptions {
    /// Features to use.
    pub kind: FeatureKind,
    /// Lowe's ratio for matching (see [`MatchOptions::ratio`]).
    pub ratio: f32,
    /// Keep only mutual nearest neighbours (measured: it helps SURF and U-SURF, and only
    /// costs ORB inliers).
    pub cross_check: bool,
    /// RANSAC inlier threshold: largest reprojection error in the image, pixels.
    pub ransac_threshold_px: f64,
    /// RANSAC confidence for the adaptive iteration count.
    pub confidence: f64,
    /// Fewer inliers than this give no answer.
    pub min_inliers: usize,
    /// Upper bound on RANSAC samples.
    pub max_iterations: usize,
    /// Seed of the RANSAC sampler.
    pub seed: u64,
    /// SURF detector settings (for [`FeatureKind::Surf`] and [`FeatureKind::UprightSurf`],
    /// whose choice overrides `upright`).
    pub surf: SurfOptions,
    /// ORB settings.
    pub orb: OrbOptions,
    /// Pyramid levels of the image's ORB features when they differ from the template's
    /// (`None`: the same).
    pub image_orb_levels: Option<usize>,
}

impl Default for HomographyOptions {
    /// [`HomographyOptions::for_kind`]`(`[`FeatureKind::Orb`]`)`: ORB was the most accurate
    /// and the fastest on simulated zoomed views (the ignored test
    /// `features::tests::measure_feature_kinds`).
    fn default() -> Self {
        HomographyOptions::for_kind(FeatureKind::Orb)
    }
}

impl HomographyOptions {
    /// The best measured settings for `kind`: ratio 0.75, a 3 px RANSAC threshold, at least
    /// 12 inliers, and cross-checked matches for SURF and U-SURF (it removed most of their
    /// wrong fits) but not for ORB (where it only lost inliers).
    pub fn for_kind(kind: FeatureKind) -> HomographyOptions {
        let ransac = RansacOptions::default();
        HomographyOptions {
            kind,
            ratio: MatchOptions::default().ratio,
            cross_check: kind != FeatureKind::Orb,
            ransac_threshold_px: ransac.threshold_px,
            confidence: ransac.confidence,
            min_inliers: ransac.min_inliers,
            max_iterations: ransac.max_iterations,
            seed: ransac.seed,
            surf: SurfOptions::default(),
            orb: OrbOptions::default(),
            image_orb_levels: None,
        }
    }

    /// The SURF settings with `upright` set by `kind`.
    fn surf_options(&self) -> SurfOptions {
        SurfOptions {
            upright: self.kind == FeatureKind::UprightSurf,
            ..self.surf
        }
    }

    fn match_options(&self) -> MatchOptions {
        MatchOptions {
            ratio: self.ratio,
            cross_check: self.cross_check,
        }
    }

    fn ransac_options(&self) -> RansacOptions {
        RansacOptions {
            threshold_px: self.ransac_threshold_px,
            confidence: self.confidence,
            max_iterations: self.max_iterations,
            min_inliers: self.min_inliers,
            seed: self.seed,
        }
    }
}

/// A template-to-image homography and how well the matches support it.
#[derive(Debug, Clone, PartialEq)]
pub struct HomographyFit {
    /// Maps template pixels to image pixels.
    pub image_from_template: Homography,
    /// RANSAC inliers.
    pub inliers: usize,
    /// Matches that passed the ratio test (and cross-check).
    pub matches: usize,
    /// `inliers / matches`.
    pub inlier_ratio: f64,
    /// RMS reprojection error of the inliers in the image, pixels.
    pub rms_px: f64,
    /// The inlier correspondences, `(point in template, point in image)`.
    pub inlier_pairs: Vec<([f64; 2], [f64; 2])>,
}

/// Descriptors of one kind.
#[derive(Debug, Clone)]
enum Descriptors {
    Surf(Vec<SurfDescriptor>),
    Orb(Vec<OrbDescriptor>),
}

/// A template's keypoints and descriptors, computed once and reused for every image of the
/// gauge type. Holds the feature kind and detector settings it was built with; images are
/// described with the same ones.
#[derive(Debug, Clone)]
pub struct TemplateFeatures {
    kind: FeatureKind,
    surf: SurfOptions,
    orb: OrbOptions,
    keypoints: Vec<Keypoint>,
    descriptors: Descriptors,
}

impl TemplateFeatures {
    /// Detects and describes `template` with `options.kind` and its detector settings.
    /// Only keypoints whose support lies inside `mask` (pixels >= 128, e.g. 255 where the
    /// template is opaque) are kept.
    ///
    /// Panics if `mask` differs in size from `template`.
    pub fn new(
        template: &GrayF32,
        mask: Option<&GrayImage>,
        options: &HomographyOptions,
    ) -> TemplateFeatures {
        let surf = options.surf_options();
        let (keypoints, descriptors) = match options.kind {
            FeatureKind::Surf | FeatureKind::UprightSurf => {
                let (k, d) = surf_features(template, mask, &surf);
                (k, Descriptors::Surf(d))
            }
            FeatureKind::Orb => {
                let (k, d) = orb_features(template, mask, &options.orb);
                (k, Descriptors::Orb(d))
            }
        };
        TemplateFeatures {
            kind: options.kind,
            surf,
            orb: options.orb,
            keypoints,
            descriptors,
        }
    }

    /// The feature kind.
    pub fn kind(&self) -> FeatureKind {
        self.kind
    }

    /// The template's keypoints (template pixels).
    pub fn keypoints(&self) -> &[Keypoint] {
        &self.keypoints
    }
}

/// The homography mapping `template` pixels to `image` pixels, from matched features and
/// RANSAC; `None` if too few matches agree (see [`HomographyOptions::min_inliers`]) or the
/// fit is degenerate. `template_mask` (255 = use, same size as the template) keeps features
/// off the template's transparent surround.
///
/// Matches go from each template descriptor to its nearest image descriptors (the ratio
/// test is on the image side), so image features with no counterpart in the template (the
/// pointer, which the colour template lacks) only compete, and RANSAC rejects what slips
/// through.
///
/// Panics if `template_mask` differs in size from `template`.
pub fn estimate_image_from_template(
    template: &GrayF32,
    template_mask: Option<&GrayImage>,
    image: &GrayF32,
    options: &HomographyOptions,
) -> Option<HomographyFit> {
    let features = TemplateFeatures::new(template, template_mask, options);
    estimate_image_from_template_features(&features, image, None, options)
}

/// [`estimate_image_from_template`] with a template described beforehand. The feature kind
/// and detector settings are those `features` was built with (but for
/// [`HomographyOptions::image_orb_levels`]); `options` supplies the matching and RANSAC
/// settings. Image keypoints whose support is not inside `mask` (when
/// given) are not used.
///
/// Panics if `mask` differs in size from `image`.
pub fn estimate_image_from_template_features(
    features: &TemplateFeatures,
    image: &GrayF32,
    mask: Option<&GrayImage>,
    options: &HomographyOptions,
) -> Option<HomographyFit> {
    let (image_keypoints, matches) = match &features.descriptors {
        Descriptors::Surf(template_descriptors) => {
            let (k, d) = surf_features(image, mask, &features.surf);
            (
                k,
                match_surf(template_descriptors, &d, &options.match_options()),
            )
        }
        Descriptors::Orb(template_descriptors) => {
            let orb = OrbOptions {
                levels: options.image_orb_levels.unwrap_or(features.orb.levels),
                ..features.orb
            };
            let (k, d) = orb_features(image, mask, &orb);
            (
                k,
                match_orb(template_descriptors, &d, &options.match_options()),
            )
        }
    };
    let point = |k: &Keypoint| [k.x, k.y];
    let (in_template, in_image): (Vec<[f64; 2]>, Vec<[f64; 2]>) = matches
        .iter()
        .map(|m| {
            (
                point(&features.keypoints[m.query]),
                point(&image_keypoints[m.train]),
            )
        })
        .unzip();
    let fit = ransac_homography(&in_template, &in_image, &options.ransac_options())?;
    Some(HomographyFit {
        image_from_template: fit.dst_from_src,
        inliers: fit.inliers.len(),
        matches: matches.len(),
        inlier_ratio: fit.inliers.len() as f64 / matches.len() as f64,
        rms_px: fit.rms_px,
        inlier_pairs: fit
            .inliers
            .iter()
            .map(|&i| (in_template[i], in_image[i]))
            .collect(),
    })
}

/// The columns `[first, last + 1)` between the first and the last set pixel (>= 128) of a
/// mask row; `None` if none is set.
pub(crate) fn set_extent(row: &[u8]) -> Option<(usize, usize)> {
    let first = row.iter().position(|&v| v >= 128)?;
    let last = row.iter().rposition(|&v| v >= 128)?;
    Some((first, last + 1))
}

/// Whether `mask` is set (>= 128) at `(x, y)` and at eight points on the circle of `radius`
/// around it; points outside the mask's image count as unset.
pub(crate) fn mask_covers(mask: &GrayImage, x: f64, y: f64, radius: f64) -> bool {
    let set = |px: f64, py: f64| {
        px >= 0.0
            && py >= 0.0
            && (px as u32) < mask.width()
            && (py as u32) < mask.height()
            && mask.get_pixel(px as u32, py as u32)[0] >= 128
    };
    const DIAGONAL: f64 = std::f64::consts::FRAC_1_SQRT_2;
    let ring = [
        (1.0, 0.0),
        (DIAGONAL, DIAGONAL),
        (0.0, 1.0),
        (-DIAGONAL, DIAGONAL),
        (-1.0, 0.0),
        (-DIAGONAL, -DIAGONAL),
        (0.0, -1.0),
        (DIAGONAL, -DIAGONAL),
    ];
    set(x, y)
        && ring
            .iter()
            .all(|(dx, dy)| set(x + radius * dx, y + radius * dy))
}

/// SplitMix64 (Steele, Lea and Flood 2014): a tiny, fast, seedable generator for RANSAC
/// samples and the BRIEF pattern (so the crate needs no `rand`).
#[derive(Debug, Clone)]
pub(crate) struct SplitMix64(u64);

impl SplitMix64 {
    pub(crate) fn new(seed: u64) -> SplitMix64 {
        SplitMix64(seed)
    }

    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub(crate) fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in `0..n` (`n > 0`), by rejection so that it is unbiased.
    pub(crate) fn below(&mut self, n: usize) -> usize {
        let n = n as u64;
        let zone = u64::MAX - u64::MAX % n;
        loop {
            let v = self.next_u64();
            if v < zone {
                return (v % n) as usize;
            }
        }
    }
}

#[cfg(test)]
mod tests;
