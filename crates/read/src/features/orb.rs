//! ORB, "Oriented FAST and Rotated BRIEF" (Rublee, Rabaud, Konolige and Bradski, ICCV 2011),
//! the patent-free alternative to SURF.
//!
//! - **Pyramid**: [`OrbOptions::levels`] images, each [`OrbOptions::scale_factor`] smaller
//!   than the one before (bilinear resampling).
//! - **Detector**: FAST-9 (a contiguous arc of 9 of the 16 pixels on a radius-3 circle all
//!   brighter or all darker than the centre by [`OrbOptions::fast_threshold`]), 3 x 3
//!   non-maximum suppression on the FAST score, then the Harris corner score (7 x 7 block,
//!   `k = 0.04`) ranks the corners; each level keeps its share of
//!   [`OrbOptions::max_keypoints`], shares falling geometrically with the level's scale.
//! - **Orientation**: the intensity centroid of the radius-15 disc (`atan2(m01, m10)`).
//! - **Descriptor**: steered BRIEF, 256 binary tests comparing 5 x 5 box means at pairs of
//!   points of the 31 x 31 patch, the pattern rotated by the keypoint's angle (quantised to
//!   12 degrees, patterns precomputed). The pattern is drawn once from a fixed seed (an
//!   isotropic Gaussian of `sigma = 31/5` px, BRIEF's G II, kept within radius 13 px), so
//!   descriptors are the same in every run and build.
//!
//! A keypoint's `scale` is its level's pixel size in input pixels (`scale_factor^level`;
//! the patch covers a radius of `15 scale` input pixels); its position is the centre of the
//! corner pixel, mapped to input pixels.

use std::sync::OnceLock;

use image::{GrayImage, ImageBuffer};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::surf::sort_strongest_first;
use super::{Keypoint, SplitMix64, mask_covers};
use crate::gray::GrayF32;

/// Radius of the orientation disc and half the side of the descriptor patch, level pixels.
const HALF_PATCH_PX: i64 = 15;
/// Corners nearer a level's border than this are dropped: the patch must fit.
const EDGE_PX: usize = HALF_PATCH_PX as usize + 1;
/// Test points lie within this radius, so that rotated and with their 5 x 5 box they stay
/// within the patch.
const PATTERN_RADIUS_PX: f64 = 13.0;
/// Half the side of the box averaged at each test point (5 x 5).
const TEST_BOX_HALF_PX: i64 = 2;
/// Number of binary tests.
const TESTS: usize = 256;
/// Rotated copies of the pattern (12 degree steps, as in the ORB paper).
const ANGLE_BINS: usize = 30;
/// Seed of the sampling pattern. Changing it changes every descriptor.
const PATTERN_SEED: u64 = 0x0b21_e5ee_d000_0256;
/// Harris detector constant.
const HARRIS_K: f64 = 0.04;
/// Half the side of the Harris block (7 x 7).
const HARRIS_HALF_BLOCK: i64 = 3;
/// Offsets of the 16 pixels of the radius-3 Bresenham circle, clockwise from 12 o'clock.
const CIRCLE: [(i64, i64); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];
/// FAST-9: the arc length of a corner.
const FAST_ARC: u32 = 9;

/// ORB detector and descriptor settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct OrbOptions {
    /// Keypoints kept over all levels.
    pub max_keypoints: usize,
    /// Pyramid levels (1 = full resolution only).
    pub levels: usize,
    /// Size ratio between consecutive levels (> 1).
    pub scale_factor: f64,
    /// FAST intensity threshold, in image units (`[0, 1]`).
    pub fast_threshold: f32,
}

impl Default for OrbOptions {
    fn default() -> Self {
        OrbOptions {
            max_keypoints: 1500,
            levels: 6,
            scale_factor: 1.2,
            fast_threshold: 0.05,
        }
    }
}

/// A 256-bit steered BRIEF descriptor; bit `k` of word `k / 64` is test `k`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct OrbDescriptor(pub [u64; 4]);

impl OrbDescriptor {
    /// Number of differing bits.
    #[inline]
    pub fn hamming(&self, other: &OrbDescriptor) -> u32 {
        self.0
            .iter()
            .zip(&other.0)
            .map(|(a, b)| (a ^ b).count_ones())
            .sum()
    }
}

/// One pyramid level with its test-box sums (for the binary tests).
struct Level {
    image: GrayF32,
    /// Sum of the 5 x 5 box centred on each pixel, row-major: a binary test then reads two
    /// values instead of eight integral-image corners.
    box_sums: Vec<f32>,
    /// Input pixels per level pixel, along x and y (sizes are rounded, so they differ a bit).
    scale_xy: [f64; 2],
    /// Nominal `scale_factor^level`.
    scale: f64,
}

/// The image pyramid; levels too small to hold a patch are left out.
fn pyramid(image: &GrayF32, options: &OrbOptions) -> Vec<Level> {
    let (w0, h0) = image.dimensions();
    let mut levels: Vec<Level> = Vec::new();
    let factor = options.scale_factor.max(1.0 + 1e-6);
    for k in 0..options.levels.max(1) {
        let scale = factor.powi(k as i32);
        let w = (w0 as f64 / scale).round() as u32;
        let h = (h0 as f64 / scale).round() as u32;
        if (w as usize) < 2 * EDGE_PX + 1 || (h as usize) < 2 * EDGE_PX + 1 {
            break;
        }
        let level_image = match levels.last() {
            None => image.clone(),
            Some(previous) => resize_bilinear(&previous.image, w, h),
        };
        levels.push(Level {
            box_sums: box_sums(&level_image),
            image: level_image,
            scale_xy: [w0 as f64 / w as f64, h0 as f64 / h as f64],
            scale,
        });
    }
    levels
}

/// The sum of the `(2 TEST_BOX_HALF_PX + 1)`-square box centred on each pixel, borders
/// clamped; separable, one row pass and one column pass.
fn box_sums(image: &GrayF32) -> Vec<f32> {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let src = image.as_raw();
    let r = TEST_BOX_HALF_PX;
    let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
    let mut rows = vec![0.0f32; w * h];
    rows.par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        let line = &src[y * w..(y + 1) * w];
        for (x, o) in out.iter_mut().enumerate() {
            *o = (-r..=r).map(|d| line[clamp(x as i64 + d, w)]).sum();
        }
    });
    let mut sums = vec![0.0f32; w * h];
    sums.par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        for d in -r..=r {
            let line = &rows[clamp(y as i64 + d, h) * w..][..w];
            for (o, v) in out.iter_mut().zip(line) {
                *o += v;
            }
        }
    });
    sums
}

/// Bilinear resampling to `w x h` (pixel centres mapped onto pixel centres' continuous
/// positions, borders clamped).
fn resize_bilinear(image: &GrayF32, w: u32, h: u32) -> GrayF32 {
    let (sw, sh) = image.dimensions();
    let (fx, fy) = (sw as f64 / w as f64, sh as f64 / h as f64);
    let src = image.as_raw();
    let mut data = vec![0.0f32; (w * h) as usize];
    data.par_chunks_mut(w as usize)
        .enumerate()
        .for_each(|(j, row)| {
            let y = ((j as f64 + 0.5) * fy - 0.5).clamp(0.0, (sh - 1) as f64);
            let y0 = (y.floor() as usize).min(sh as usize - 1);
            let y1 = (y0 + 1).min(sh as usize - 1);
            let ty = (y - y0 as f64) as f32;
            for (i, out) in row.iter_mut().enumerate() {
                let x = ((i as f64 + 0.5) * fx - 0.5).clamp(0.0, (sw - 1) as f64);
                let x0 = (x.floor() as usize).min(sw as usize - 1);
                let x1 = (x0 + 1).min(sw as usize - 1);
                let tx = (x - x0 as f64) as f32;
                let at = |x: usize, y: usize| src[y * sw as usize + x];
                let top = at(x0, y0) * (1.0 - tx) + at(x1, y0) * tx;
                let bottom = at(x0, y1) * (1.0 - tx) + at(x1, y1) * tx;
                *out = top * (1.0 - ty) + bottom * ty;
            }
        });
    ImageBuffer::from_raw(w, h, data).expect("one sample per pixel")
}

/// FAST-9 score of pixel `(x, y)` (at least 3 px from the border): the sum of
/// `|I(p) - I(c)| - t` over the circle pixels beyond the threshold on the side of the
/// corner, or `None` if it is no corner.
#[inline]
fn fast_score(image: &[f32], stride: usize, x: usize, y: usize, threshold: f32) -> Option<f32> {
    let at = |dx: i64, dy: i64| image[(y as i64 + dy) as usize * stride + (x as i64 + dx) as usize];
    let c = image[y * stride + x];
    let (hi, lo) = (c + threshold, c - threshold);
    // Any 9 contiguous circle pixels include at least two of the four compass points.
    let compass = [at(0, -3), at(3, 0), at(0, 3), at(-3, 0)];
    let bright = compass.iter().filter(|&&v| v > hi).count();
    let dark = compass.iter().filter(|&&v| v < lo).count();
    if bright < 2 && dark < 2 {
        return None;
    }
    let mut bright_bits = 0u32;
    let mut dark_bits = 0u32;
    let mut bright_sum = 0.0f32;
    let mut dark_sum = 0.0f32;
    for (k, &(dx, dy)) in CIRCLE.iter().enumerate() {
        let v = at(dx, dy);
        if v > hi {
            bright_bits |= 1 << k;
            bright_sum += v - hi;
        } else if v < lo {
            dark_bits |= 1 << k;
            dark_sum += lo - v;
        }
    }
    let has_arc = |bits: u32| {
        let doubled = bits | (bits << 16);
        let mut run = doubled;
        for shift in 1..FAST_ARC {
            run &= doubled >> shift;
        }
        run != 0
    };
    match (has_arc(bright_bits), has_arc(dark_bits)) {
        (true, _) => Some(bright_sum),
        (_, true) => Some(dark_sum),
        _ => None,
    }
}

/// Harris corner measure `det M - k tr(M)^2` of the 7 x 7 block of Sobel gradients around
/// `(x, y)` (at least 4 px from the border).
fn harris_score(image: &[f32], stride: usize, x: usize, y: usize) -> f32 {
    let at = |x: i64, y: i64| image[y as usize * stride + x as usize] as f64;
    let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
    for yy in y as i64 - HARRIS_HALF_BLOCK..=y as i64 + HARRIS_HALF_BLOCK {
        for xx in x as i64 - HARRIS_HALF_BLOCK..=x as i64 + HARRIS_HALF_BLOCK {
            let ix = (at(xx + 1, yy - 1) + 2.0 * at(xx + 1, yy) + at(xx + 1, yy + 1))
                - (at(xx - 1, yy - 1) + 2.0 * at(xx - 1, yy) + at(xx - 1, yy + 1));
            let iy = (at(xx - 1, yy + 1) + 2.0 * at(xx, yy + 1) + at(xx + 1, yy + 1))
                - (at(xx - 1, yy - 1) + 2.0 * at(xx, yy - 1) + at(xx + 1, yy - 1));
            a += ix * ix;
            b += iy * iy;
            c += ix * iy;
        }
    }
    (a * b - c * c - HARRIS_K * (a + b) * (a + b)) as f32
}

/// Intensity-centroid orientation of the disc of radius [`HALF_PATCH_PX`] around `(x, y)`.
fn centroid_angle(image: &[f32], stride: usize, x: usize, y: usize) -> f64 {
    let (mut m10, mut m01) = (0.0f64, 0.0f64);
    let r = HALF_PATCH_PX;
    for dy in -r..=r {
        let row = (y as i64 + dy) as usize * stride;
        let half_width = ((r * r - dy * dy) as f64).sqrt() as i64;
        for dx in -half_width..=half_width {
            let v = image[row + (x as i64 + dx) as usize] as f64;
            m10 += dx as f64 * v;
            m01 += dy as f64 * v;
        }
    }
    m01.atan2(m10)
}

/// Corners of one level: FAST-9 with 3 x 3 non-maximum suppression, as `(x, y, FAST score)`
/// in level pixels.
fn fast_corners(level: &Level, threshold: f32) -> Vec<(usize, usize, f32)> {
    let (w, h) = (level.image.width() as usize, level.image.height() as usize);
    let image = level.image.as_raw();
    let mut scores = vec![0.0f32; w * h];
    scores.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        if y < EDGE_PX - 1 || y + EDGE_PX > h {
            return;
        }
        for (x, score) in row
            .iter_mut()
            .enumerate()
            .take(w + 1 - EDGE_PX)
            .skip(EDGE_PX - 1)
        {
            // Zero means "no corner": a corner's score is positive.
            *score =
                fast_score(image, w, x, y, threshold).map_or(0.0, |s| s.max(f32::MIN_POSITIVE));
        }
    });
    (EDGE_PX..h - EDGE_PX)
        .into_par_iter()
        .flat_map_iter(|y| {
            let scores = &scores;
            (EDGE_PX..w - EDGE_PX).filter_map(move |x| {
                let s = scores[y * w + x];
                if s <= 0.0 {
                    return None;
                }
                // Ties go to the first in raster order.
                for (k, (dx, dy)) in [
                    (-1, -1),
                    (0, -1),
                    (1, -1),
                    (-1, 0),
                    (1, 0),
                    (-1, 1),
                    (0, 1),
                    (1, 1),
                ]
                .into_iter()
                .enumerate()
                {
                    let n = scores[(y as i64 + dy) as usize * w + (x as i64 + dx) as usize];
                    if n > s || (k < 4 && n == s) {
                        return None;
                    }
                }
                Some((x, y, s))
            })
        })
        .collect()
}

/// How many keypoints each level keeps: geometric shares of `total` (ratio
/// `1 / scale_factor`), the rest to the last level.
fn level_quotas(total: usize, levels: usize, scale_factor: f64) -> Vec<usize> {
    let ratio = 1.0 / scale_factor;
    let first = total as f64 * (1.0 - ratio) / (1.0 - ratio.powi(levels as i32));
    let mut quotas = Vec::with_capacity(levels);
    let mut left = total;
    for k in 0..levels {
        let q = if k + 1 == levels {
            left
        } else {
            ((first * ratio.powi(k as i32)).round() as usize).min(left)
        };
        quotas.push(q);
        left -= q;
    }
    quotas
}

/// ORB keypoints of `image`, strongest (Harris score) first within each level, levels in
/// order. Keypoints whose patch (radius `15 scale`) is not entirely inside `mask` (pixels >=
/// 128) are dropped before the strongest are kept.
///
/// Panics if `mask` differs in size from `image`.
pub fn detect_orb(
    image: &GrayF32,
    mask: Option<&GrayImage>,
    options: &OrbOptions,
) -> Vec<Keypoint> {
    detect_on_pyramid(&pyramid(image, options), mask, options)
}

fn detect_on_pyramid(
    levels: &[Level],
    mask: Option<&GrayImage>,
    options: &OrbOptions,
) -> Vec<Keypoint> {
    if let (Some(mask), Some(first)) = (mask, levels.first()) {
        assert_eq!(
            mask.dimensions(),
            first.image.dimensions(),
            "the mask must have the image's size"
        );
    }
    let quotas = level_quotas(options.max_keypoints, levels.len(), options.scale_factor);
    let mut keypoints = Vec::new();
    for (level, quota) in levels.iter().zip(quotas) {
        let w = level.image.width() as usize;
        let image = level.image.as_raw();
        let mut found: Vec<Keypoint> = fast_corners(level, options.fast_threshold)
            .into_iter()
            .map(|(x, y, fast)| Keypoint {
                x: (x as f64 + 0.5) * level.scale_xy[0],
                y: (y as f64 + 0.5) * level.scale_xy[1],
                scale: level.scale,
                angle_rad: 0.0,
                response: fast,
            })
            .collect();
        if let Some(mask) = mask {
            found.retain(|k| mask_covers(mask, k.x, k.y, HALF_PATCH_PX as f64 * k.scale));
        }
        // As in OpenCV's ORB: only the strongest FAST corners, twice the quota, are ranked by
        // the costlier Harris measure (a textured face has tens of thousands of corners).
        sort_strongest_first(&mut found);
        found.truncate(quota.saturating_mul(2));
        found.par_iter_mut().for_each(|k| {
            let (x, y) = level_pixel(level, k);
            k.response = harris_score(image, w, x, y);
        });
        sort_strongest_first(&mut found);
        found.truncate(quota);
        found.par_iter_mut().for_each(|k| {
            let (x, y) = level_pixel(level, k);
            k.angle_rad = centroid_angle(image, w, x, y);
        });
        keypoints.extend(found);
    }
    keypoints
}

/// The level holding a keypoint of `scale`.
fn level_index(levels: &[Level], scale: f64) -> usize {
    levels
        .iter()
        .enumerate()
        .min_by(|a, b| {
            (a.1.scale.ln() - scale.ln())
                .abs()
                .total_cmp(&(b.1.scale.ln() - scale.ln()).abs())
        })
        .map_or(0, |(i, _)| i)
}

/// The level pixel of a keypoint, clamped inside the patch margin.
fn level_pixel(level: &Level, keypoint: &Keypoint) -> (usize, usize) {
    let (w, h) = (level.image.width() as i64, level.image.height() as i64);
    let x = (keypoint.x / level.scale_xy[0]).floor() as i64;
    let y = (keypoint.y / level.scale_xy[1]).floor() as i64;
    let edge = EDGE_PX as i64;
    (
        x.clamp(edge, (w - 1 - edge).max(edge)) as usize,
        y.clamp(edge, (h - 1 - edge).max(edge)) as usize,
    )
}

/// One binary test: offsets of its two points from the keypoint, level pixels.
type Test = [i8; 4];

/// The sampling pattern rotated to each of [`ANGLE_BINS`] angles (built once).
fn rotated_patterns() -> &'static Vec<[Test; TESTS]> {
    static PATTERNS: OnceLock<Vec<[Test; TESTS]>> = OnceLock::new();
    PATTERNS.get_or_init(|| {
        let base = base_pattern();
        (0..ANGLE_BINS)
            .map(|bin| {
                let (sin, cos) = (bin as f64 * std::f64::consts::TAU / ANGLE_BINS as f64).sin_cos();
                let turn = |x: f64, y: f64| {
                    [
                        (x * cos - y * sin).round() as i8,
                        (x * sin + y * cos).round() as i8,
                    ]
                };
                let mut tests = [[0i8; 4]; TESTS];
                for (test, &[x1, y1, x2, y2]) in tests.iter_mut().zip(&base) {
                    let [a, b] = turn(x1, y1);
                    let [c, d] = turn(x2, y2);
                    *test = [a, b, c, d];
                }
                tests
            })
            .collect()
    })
}

/// The unrotated pattern: pairs of points from an isotropic Gaussian of `sigma = 31/5` px
/// within radius [`PATTERN_RADIUS_PX`], drawn from [`PATTERN_SEED`]; the two points of a pair
/// differ by at least one pixel.
fn base_pattern() -> Vec<[f64; 4]> {
    let sigma = (2 * HALF_PATCH_PX + 1) as f64 / 5.0;
    let mut rng = SplitMix64::new(PATTERN_SEED);
    let mut point = || loop {
        // Box-Muller.
        let u1 = rng.next_f64().max(f64::MIN_POSITIVE);
        let u2 = rng.next_f64();
        let r = sigma * (-2.0 * u1.ln()).sqrt();
        let (sin, cos) = (std::f64::consts::TAU * u2).sin_cos();
        let (x, y) = ((r * cos).round(), (r * sin).round());
        if x.hypot(y) <= PATTERN_RADIUS_PX {
            return (x, y);
        }
    };
    let mut tests = Vec::with_capacity(TESTS);
    while tests.len() < TESTS {
        let (a, b) = (point(), point());
        if a != b {
            tests.push([a.0, a.1, b.0, b.1]);
        }
    }
    tests
}

fn descriptor(level: &Level, keypoint: &Keypoint) -> OrbDescriptor {
    let (x, y) = level_pixel(level, keypoint);
    let bin = (keypoint.angle_rad / std::f64::consts::TAU * ANGLE_BINS as f64).round() as i64;
    let tests = &rotated_patterns()[bin.rem_euclid(ANGLE_BINS as i64) as usize];
    let stride = level.image.width() as i64;
    let center = y as i64 * stride + x as i64;
    // The patch margin keeps every test box inside the level.
    let mean = |dx: i8, dy: i8| level.box_sums[(center + dy as i64 * stride + dx as i64) as usize];
    let mut words = [0u64; 4];
    for (k, &[x1, y1, x2, y2]) in tests.iter().enumerate() {
        if mean(x1, y1) < mean(x2, y2) {
            words[k / 64] |= 1 << (k % 64);
        }
    }
    OrbDescriptor(words)
}

/// Steered BRIEF descriptors of `keypoints` (one per keypoint, same order), each computed on
/// the pyramid level nearest its `scale` and rotated by its `angle_rad`.
pub fn describe_orb(
    image: &GrayF32,
    keypoints: &[Keypoint],
    options: &OrbOptions,
) -> Vec<OrbDescriptor> {
    describe_on_pyramid(&pyramid(image, options), keypoints)
}

fn describe_on_pyramid(levels: &[Level], keypoints: &[Keypoint]) -> Vec<OrbDescriptor> {
    if levels.is_empty() {
        return vec![OrbDescriptor([0; 4]); keypoints.len()];
    }
    keypoints
        .par_iter()
        .map(|k| descriptor(&levels[level_index(levels, k.scale)], k))
        .collect()
}

/// Keypoints and descriptors, sharing one pyramid.
pub fn orb_features(
    image: &GrayF32,
    mask: Option<&GrayImage>,
    options: &OrbOptions,
) -> (Vec<Keypoint>, Vec<OrbDescriptor>) {
    let levels = pyramid(image, options);
    let keypoints = detect_on_pyramid(&levels, mask, options);
    let descriptors = describe_on_pyramid(&levels, &keypoints);
    (keypoints, descriptors)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    /// Dark rectangles and a triangle on a bright ground: plenty of corners.
    fn shapes(width: u32, height: u32) -> GrayF32 {
        let mut rng = SplitMix64::new(11);
        let rects: Vec<[f64; 5]> = (0..25)
            .map(|_| {
                let x = rng.next_f64() * width as f64;
                let y = rng.next_f64() * height as f64;
                [
                    x,
                    y,
                    x + 6.0 + 20.0 * rng.next_f64(),
                    y + 6.0 + 20.0 * rng.next_f64(),
                    rng.next_f64(),
                ]
            })
            .collect();
        ImageBuffer::from_fn(width, height, |x, y| {
            let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
            let mut v = 0.85;
            for r in &rects {
                if px >= r[0] && px < r[2] && py >= r[1] && py < r[3] {
                    v = 0.1 + 0.5 * r[4];
                }
            }
            if py > 30.0 && px > 30.0 && py - 30.0 < (px - 30.0) * 0.6 && px < 90.0 {
                v = 0.3;
            }
            Luma([v as f32])
        })
    }

    #[test]
    fn box_sums_agree_with_the_integral_image_inside() {
        let image = shapes(70, 50);
        let sums = box_sums(&image);
        let integral = super::super::integral::IntegralImage::new(&image);
        let r = TEST_BOX_HALF_PX;
        for y in r..50 - r {
            for x in r..70 - r {
                let expected = integral.box_sum(x - r, y - r, 2 * r + 1, 2 * r + 1);
                let got = sums[(y * 70 + x) as usize] as f64;
                assert!(
                    (got - expected).abs() < 1e-4,
                    "({x}, {y}): {got} vs {expected}"
                );
            }
        }
        // At the border the box is clamped, not cut: the corner's sum counts its pixel 9 times.
        let corner: f64 = (0..=r)
            .flat_map(|dy| (0..=r).map(move |dx| (dx, dy)))
            .map(|(dx, dy)| {
                let weight = if dx == 0 { 3.0 } else { 1.0 } * if dy == 0 { 3.0 } else { 1.0 };
                weight * image.get_pixel(dx as u32, dy as u32)[0] as f64
            })
            .sum();
        assert!((sums[0] as f64 - corner).abs() < 1e-4);
    }

    #[test]
    fn fast_finds_the_corner_of_a_square() {
        let image: GrayF32 = ImageBuffer::from_fn(64, 64, |x, y| {
            Luma([if x >= 32 && y >= 32 { 0.9 } else { 0.1 }])
        });
        let options = OrbOptions {
            levels: 1,
            ..OrbOptions::default()
        };
        let keypoints = detect_orb(&image, None, &options);
        assert!(!keypoints.is_empty());
        let best = keypoints[0];
        assert!(
            (best.x - 32.5).abs() <= 1.5 && (best.y - 32.5).abs() <= 1.5,
            "{best:?}"
        );
        // The bright quadrant lies down-right: the centroid points at +45 degrees.
        assert!(
            (best.angle_rad - std::f64::consts::FRAC_PI_4).abs() < 0.2,
            "{best:?}"
        );
    }

    #[test]
    fn level_quotas_sum_to_total() {
        let q = level_quotas(1000, 6, 1.2);
        assert_eq!(q.iter().sum::<usize>(), 1000);
        assert!(q.windows(2).all(|w| w[0] >= w[1]), "{q:?}");
    }

    #[test]
    fn pattern_is_fixed_and_inside_the_patch() {
        let a = base_pattern();
        let b = base_pattern();
        assert_eq!(a, b);
        assert_eq!(a.len(), TESTS);
        for pattern in rotated_patterns() {
            for t in pattern {
                for p in [[t[0], t[1]], [t[2], t[3]]] {
                    let r = (p[0] as f64).hypot(p[1] as f64);
                    assert!(
                        r + TEST_BOX_HALF_PX as f64 * std::f64::consts::SQRT_2
                            <= HALF_PATCH_PX as f64 + 1.5
                    );
                }
            }
        }
    }

    #[test]
    fn deterministic_across_thread_counts() {
        let image = shapes(200, 160);
        let options = OrbOptions::default();
        let (k1, d1) = orb_features(&image, None, &options);
        let single = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("a pool");
        let (k2, d2) = single.install(|| orb_features(&image, None, &options));
        assert!(k1.len() > 20, "{} keypoints", k1.len());
        assert_eq!(k1, k2);
        assert_eq!(d1, d2);
        assert_eq!(describe_orb(&image, &k1, &options), d1);
    }

    #[test]
    fn descriptor_matches_under_quarter_turn() {
        let image = shapes(180, 180);
        let rotated = image::imageops::rotate90(&image);
        let h = image.height() as f64;
        let options = OrbOptions {
            levels: 1,
            ..OrbOptions::default()
        };
        let (k1, d1) = orb_features(&image, None, &options);
        let (k2, d2) = orb_features(&rotated, None, &options);
        let mut found = 0;
        let mut matched = 0;
        for (k, d) in k1.iter().zip(&d1).take(30) {
            // rotate90 turns clockwise on screen: (x, y) goes to (h - y, x).
            let (xr, yr) = (h - k.y, k.x);
            let Some(same) = k2
                .iter()
                .position(|q| (q.x - xr).abs() < 0.1 && (q.y - yr).abs() < 0.1)
            else {
                continue;
            };
            found += 1;
            let nearest = d2
                .iter()
                .enumerate()
                .min_by_key(|(_, q)| q.hamming(d))
                .map(|(i, _)| i);
            if nearest == Some(same) {
                matched += 1;
            }
        }
        assert!(found >= 10, "found {found}");
        assert!(matched * 10 >= found * 8, "{matched} of {found}");
    }
}
