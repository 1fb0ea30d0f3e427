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
use super::{Keypoint, SplitMix64, mask_covers, set_extent};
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
const _: () = assert!(
    TEST_BOX_HALF_PX == 2,
    "box_sums' row pass sums five columns"
);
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
/// clamped; separable, one row pass and one column pass, each a plain sum of five
/// neighbours (the interior without clamping, so that it vectorises).
fn box_sums(image: &GrayF32) -> Vec<f32> {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let src = image.as_raw();
    let r = TEST_BOX_HALF_PX as usize;
    let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
    let mut rows = vec![0.0f32; w * h];
    crate::simd::vectorized(|| {
        for (line, out) in src.chunks_exact(w).zip(rows.chunks_exact_mut(w)) {
            let clamped_sum = |x: usize| -> f32 {
                (-(r as i64)..=r as i64)
                    .map(|d| line[clamp(x as i64 + d, w)])
                    .sum()
            };
            if w <= 2 * r {
                for (x, o) in out.iter_mut().enumerate() {
                    *o = clamped_sum(x);
                }
                continue;
            }
            for x in (0..r).chain(w - r..w) {
                out[x] = clamped_sum(x);
            }
            // Five shifted views of the row, summed in the order `sum()` would.
            let n = w - 2 * r;
            let (a, b, c, d, e) = (
                &line[..n],
                &line[1..n + 1],
                &line[2..n + 2],
                &line[3..n + 3],
                &line[4..n + 4],
            );
            for (i, o) in out[r..w - r].iter_mut().enumerate() {
                *o = a[i] + b[i] + c[i] + d[i] + e[i];
            }
        }
    });
    let mut sums = vec![0.0f32; w * h];
    crate::simd::vectorized(|| {
        for (y, out) in sums.chunks_exact_mut(w).enumerate() {
            for d in -(r as i64)..=r as i64 {
                let line = &rows[clamp(y as i64 + d, h) * w..][..w];
                for (o, v) in out.iter_mut().zip(line) {
                    *o += v;
                }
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
    // The two source columns and the weight of the second, the same for every row.
    let taps = |i: u32, f: f64, n: u32| {
        let x = ((i as f64 + 0.5) * f - 0.5).clamp(0.0, (n - 1) as f64);
        let x0 = (x.floor() as usize).min(n as usize - 1);
        (x0, (x0 + 1).min(n as usize - 1), (x - x0 as f64) as f32)
    };
    let columns: Vec<(usize, usize, f32)> = (0..w).map(|i| taps(i, fx, sw)).collect();
    let mut data = vec![0.0f32; (w * h) as usize];
    data.par_chunks_mut(w as usize)
        .enumerate()
        .for_each(|(j, row)| {
            let (y0, y1, ty) = taps(j as u32, fy, sh);
            let top = &src[y0 * sw as usize..][..sw as usize];
            let bottom = &src[y1 * sw as usize..][..sw as usize];
            for (out, &(x0, x1, tx)) in row.iter_mut().zip(&columns) {
                let upper = top[x0] * (1.0 - tx) + top[x1] * tx;
                let lower = bottom[x0] * (1.0 - tx) + bottom[x1] * tx;
                *out = upper * (1.0 - ty) + lower * ty;
            }
        });
    ImageBuffer::from_raw(w, h, data).expect("one sample per pixel")
}

/// The offsets of [`CIRCLE`]'s pixels from the centre in a row-major image of `stride`.
fn circle_offsets(stride: usize) -> [isize; 16] {
    CIRCLE.map(|(dx, dy)| dy as isize * stride as isize + dx as isize)
}

/// FAST-9 score of the pixel at index `centre` (at least 3 px from the border), its circle
/// at `offsets` ([`circle_offsets`]): the sum of `|I(p) - I(c)| - t` over the circle pixels
/// beyond the threshold on the side of the corner, or `None` if it is no corner.
#[inline]
fn fast_score(image: &[f32], offsets: &[isize; 16], centre: usize, threshold: f32) -> Option<f32> {
    let circle: [f32; 16] = offsets.map(|o| image[centre.wrapping_add_signed(o)]);
    let c = image[centre];
    let (hi, lo) = (c + threshold, c - threshold);
    // Any 9 contiguous circle pixels include at least two of the four compass points
    // (12, 3, 6 and 9 o'clock: every fourth).
    let compass = [circle[0], circle[4], circle[8], circle[12]];
    let bright = compass.iter().filter(|&&v| v > hi).count();
    let dark = compass.iter().filter(|&&v| v < lo).count();
    if bright < 2 && dark < 2 {
        return None;
    }
    let mut bright_bits = 0u32;
    let mut dark_bits = 0u32;
    let mut bright_sum = 0.0f32;
    let mut dark_sum = 0.0f32;
    for (k, &v) in circle.iter().enumerate() {
        if v > hi {
            bright_bits |= 1 << k;
            bright_sum += v - hi;
        } else if v < lo {
            dark_bits |= 1 << k;
            dark_sum += lo - v;
        }
    }
    match (has_arc(bright_bits), has_arc(dark_bits)) {
        (true, _) => Some(bright_sum),
        (_, true) => Some(dark_sum),
        _ => None,
    }
}

/// Whether the 16 circle bits (bit `k`: circle pixel `k` beyond the threshold) hold a
/// contiguous arc of [`FAST_ARC`], wrapping around.
#[inline(always)]
fn has_arc(bits: u32) -> bool {
    let doubled = bits | (bits << 16);
    let mut run = doubled;
    for shift in 1..FAST_ARC {
        run &= doubled >> shift;
    }
    run != 0
}

/// Harris corner measure `det M - k tr(M)^2` of the 7 x 7 block of Sobel gradients around
/// `(x, y)` (at least 4 px from the border).
fn harris_score(image: &[f32], stride: usize, x: usize, y: usize) -> f32 {
    const SIDE: usize = 2 * HARRIS_HALF_BLOCK as usize + 3;
    // The block and its one-pixel Sobel margin, copied once.
    let mut patch = [[0.0f64; SIDE]; SIDE];
    let (x0, y0) = (x - SIDE / 2, y - SIDE / 2);
    for (r, patch_row) in patch.iter_mut().enumerate() {
        let row = &image[(y0 + r) * stride + x0..][..SIDE];
        for (p, &v) in patch_row.iter_mut().zip(row) {
            *p = v as f64;
        }
    }
    let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
    for r in 1..SIDE - 1 {
        let (above, here, below) = (&patch[r - 1], &patch[r], &patch[r + 1]);
        for k in 1..SIDE - 1 {
            let ix = (above[k + 1] + 2.0 * here[k + 1] + below[k + 1])
                - (above[k - 1] + 2.0 * here[k - 1] + below[k - 1]);
            let iy = (below[k - 1] + 2.0 * below[k] + below[k + 1])
                - (above[k - 1] + 2.0 * above[k] + above[k + 1]);
            a += ix * ix;
            b += iy * iy;
            c += ix * iy;
        }
    }
    (a * b - c * c - HARRIS_K * (a + b) * (a + b)) as f32
}

/// `-HALF_PATCH_PX ..= HALF_PATCH_PX` as floats: the x offsets of a patch row's pixels.
const CENTRED_OFFSETS: [f32; 2 * HALF_PATCH_PX as usize + 1] = {
    let mut offsets = [0.0; 2 * HALF_PATCH_PX as usize + 1];
    let mut k = 0;
    while k < offsets.len() {
        offsets[k] = k as f32 - HALF_PATCH_PX as f32;
        k += 1;
    }
    offsets
};

/// Intensity-centroid orientation of the disc of radius [`HALF_PATCH_PX`] around `(x, y)`.
/// Each row's sum and first moment are summed in `f32` (at most 31 pixels), the rows in
/// `f64`.
fn centroid_angle(image: &[f32], stride: usize, x: usize, y: usize) -> f64 {
    let (mut m10, mut m01) = (0.0f64, 0.0f64);
    let r = HALF_PATCH_PX;
    for dy in -r..=r {
        let half_width = ((r * r - dy * dy) as f64).sqrt() as usize;
        let centre = (y as i64 + dy) as usize * stride + x;
        let line = &image[centre - half_width..=centre + half_width];
        let offsets = &CENTRED_OFFSETS[HALF_PATCH_PX as usize - half_width..][..line.len()];
        let (mut sum, mut moment) = (0.0f32, 0.0f32);
        for (&d, &v) in offsets.iter().zip(line) {
            sum += v;
            moment += d * v;
        }
        m10 += moment as f64;
        m01 += dy as f64 * sum as f64;
    }
    m01.atan2(m10)
}

/// Marks the FAST-9 corners of one row: `flags[i]` for the pixel at `first + i` of row `y`
/// (at least 3 px from every border) of a row-major `image` of `width`. Each of the 16
/// circle pixels is compared with every centre of the row at once, the comparisons
/// collected as bits, and the 9-arc searched in the bits: branch-free over equally long
/// slices, so that it vectorises. Marks exactly the pixels [`fast_score`] calls corners.
#[inline(always)]
fn mark_corners(
    image: &[f32],
    width: usize,
    (first, y): (usize, usize),
    threshold: f32,
    bright: &mut [u32],
    dark: &mut [u32],
    flags: &mut [bool],
) {
    let n = flags.len();
    let (bright, dark) = (&mut bright[..n], &mut dark[..n]);
    let centre = &image[y * width + first..][..n];
    bright.fill(0);
    dark.fill(0);
    for (k, &(dx, dy)) in CIRCLE.iter().enumerate() {
        let start = (y as i64 + dy) as usize * width + (first as i64 + dx) as usize;
        let circle = &image[start..][..n];
        for i in 0..n {
            let c = centre[i];
            bright[i] |= u32::from(circle[i] > c + threshold) << k;
            dark[i] |= u32::from(circle[i] < c - threshold) << k;
        }
    }
    for i in 0..n {
        flags[i] = has_arc(bright[i]) | has_arc(dark[i]);
    }
}

/// Corners of one level: FAST-9 with 3 x 3 non-maximum suppression, as `(x, y, FAST score)`
/// in level pixels.
fn fast_corners(
    level: &Level,
    threshold: f32,
    mask: Option<&GrayImage>,
) -> Vec<(usize, usize, f32)> {
    let (w, h) = (level.image.width() as usize, level.image.height() as usize);
    let image = level.image.as_raw();
    let mut scores = vec![0.0f32; w * h];
    let (x_first, x_end) = (EDGE_PX - 1, w + 1 - EDGE_PX);
    let offsets = circle_offsets(w);
    let spans = mask.map(|m| mask_spans(m, level.scale_xy, w, h));
    scores
        .par_chunks_mut(w)
        .enumerate()
        .for_each(|(y, row_scores)| {
            if y < EDGE_PX - 1 || y + EDGE_PX > h {
                return;
            }
            let (x_first, x_end) = within_span(spans.as_deref(), y, x_first, x_end);
            if x_first >= x_end {
                return;
            }
            let n = x_end - x_first;
            let mut candidates = vec![false; n];
            let (mut bright, mut dark) = (vec![0u32; n], vec![0u32; n]);
            crate::simd::vectorized(
                #[inline(always)]
                || {
                    mark_corners(
                        image,
                        w,
                        (x_first, y),
                        threshold,
                        &mut bright,
                        &mut dark,
                        &mut candidates,
                    )
                },
            );
            for x in (x_first..x_end).filter(|x| candidates[x - x_first]) {
                // Zero means "no corner": a corner's score is positive.
                row_scores[x] = fast_score(image, &offsets, y * w + x, threshold)
                    .map_or(0.0, |s| s.max(f32::MIN_POSITIVE));
            }
        });
    (EDGE_PX..h - EDGE_PX)
        .into_par_iter()
        .flat_map_iter(|y| {
            let scores = &scores;
            // Outside the spans every score is zero.
            let (start, end) = within_span(spans.as_deref(), y, EDGE_PX, w - EDGE_PX);
            (start..end.max(start)).filter_map(move |x| {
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

/// The columns `[start, end)` of row `y` within both `[lo, hi)` and the row's span (all of
/// it without spans; empty, `start >= end`, for a row without one).
fn within_span(
    spans: Option<&[Option<(usize, usize)>]>,
    y: usize,
    lo: usize,
    hi: usize,
) -> (usize, usize) {
    match spans {
        None => (lo, hi),
        Some(spans) => spans[y].map_or((lo, lo), |(a, b)| (a.max(lo), b.min(hi))),
    }
}

/// Per row of a pyramid level, the columns `[start, end)` worth a FAST test under `mask`
/// (given at the input's size): the hull of the mask's set pixels over the input rows the
/// level row and its neighbours cover, widened by two level pixels. A corner outside it
/// could not keep its patch inside the mask, and the margin leaves the non-maximum
/// suppression of those inside unchanged, so masked detection finds exactly what
/// unmasked detection followed by the mask test finds, without testing the rest.
fn mask_spans(
    mask: &GrayImage,
    scale_xy: [f64; 2],
    w: usize,
    h: usize,
) -> Vec<Option<(usize, usize)>> {
    let (mw, mh) = (mask.width() as usize, mask.height() as usize);
    let raw = mask.as_raw();
    let input_rows: Vec<Option<(usize, usize)>> = raw.chunks_exact(mw).map(set_extent).collect();
    (0..h)
        .map(|y| {
            let top = ((y as f64 - 1.0) * scale_xy[1]).floor().max(0.0) as usize;
            let bottom = (((y + 2) as f64 * scale_xy[1]).ceil() as usize).min(mh);
            let (a, b) = input_rows[top.min(mh)..bottom].iter().flatten().fold(
                None,
                |hull: Option<(usize, usize)>, &(a, b)| {
                    Some(hull.map_or((a, b), |(ha, hb)| (ha.min(a), hb.max(b))))
                },
            )?;
            let start = (a as f64 / scale_xy[0]).floor() as usize;
            let end = (b as f64 / scale_xy[0]).ceil() as usize;
            Some((start.saturating_sub(2), (end + 2).min(w)))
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
        let mut found: Vec<Keypoint> = fast_corners(level, options.fast_threshold, mask)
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

/// Side of a keypoint's patch, level pixels.
const PATCH_SIDE: usize = 2 * HALF_PATCH_PX as usize + 1;

/// [`rotated_patterns`] as indices of the two points of each test in a keypoint's patch,
/// row-major with side [`PATCH_SIDE`] and the keypoint at its centre (built once).
fn pattern_indices() -> &'static Vec<[[u16; 2]; TESTS]> {
    static INDICES: OnceLock<Vec<[[u16; 2]; TESTS]>> = OnceLock::new();
    INDICES.get_or_init(|| {
        let index = |dx: i8, dy: i8| {
            let (x, y) = (dx as i64 + HALF_PATCH_PX, dy as i64 + HALF_PATCH_PX);
            u16::try_from(y * PATCH_SIDE as i64 + x).expect("test points lie inside the patch")
        };
        rotated_patterns()
            .iter()
            .map(|tests| tests.map(|[x1, y1, x2, y2]| [index(x1, y1), index(x2, y2)]))
            .collect()
    })
}

fn descriptor(level: &Level, keypoint: &Keypoint) -> OrbDescriptor {
    let (x, y) = level_pixel(level, keypoint);
    let bin = (keypoint.angle_rad / std::f64::consts::TAU * ANGLE_BINS as f64).round() as i64;
    let tests = &pattern_indices()[bin.rem_euclid(ANGLE_BINS as i64) as usize];
    // The patch's box sums copied out first (the patch margin keeps it inside the level):
    // the tests then read a few kilobytes in cache instead of 31 rows of the level.
    let stride = level.image.width() as usize;
    let r = HALF_PATCH_PX as usize;
    let mut patch = [0.0f32; PATCH_SIDE * PATCH_SIDE];
    for (dy, out) in patch.chunks_exact_mut(PATCH_SIDE).enumerate() {
        let start = (y - r + dy) * stride + x - r;
        out.copy_from_slice(&level.box_sums[start..][..PATCH_SIDE]);
    }
    let mut words = [0u64; 4];
    for (word, tests) in words.iter_mut().zip(tests.chunks_exact(64)) {
        for (bit, &[a, b]) in tests.iter().enumerate() {
            *word |= u64::from(patch[a as usize] < patch[b as usize]) << bit;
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

    /// The row-wise corner search, Harris and orientation against plain per-pixel
    /// evaluations of their definitions.
    #[test]
    fn masked_detection_tests_only_the_masked_rows_and_finds_the_same_corners() {
        // A disc mask over part of the image, on both pyramid levels: restricting FAST to
        // the mask's rows and columns must not change which corners survive the mask test.
        let image = shapes(160, 120);
        let mask: GrayImage = ImageBuffer::from_fn(160, 120, |x, y| {
            let (dx, dy) = (x as f64 - 90.0, y as f64 - 55.0);
            Luma([if dx.hypot(dy) < 50.0 { 255 } else { 0 }])
        });
        let options = OrbOptions {
            levels: 2,
            ..OrbOptions::default()
        };
        for level in pyramid(&image, &options) {
            let keep = |corners: Vec<(usize, usize, f32)>| -> Vec<(usize, usize, f32)> {
                corners
                    .into_iter()
                    .filter(|&(x, y, _)| {
                        let kx = (x as f64 + 0.5) * level.scale_xy[0];
                        let ky = (y as f64 + 0.5) * level.scale_xy[1];
                        mask_covers(&mask, kx, ky, HALF_PATCH_PX as f64 * level.scale)
                    })
                    .collect()
            };
            let everywhere = fast_corners(&level, options.fast_threshold, None);
            let masked = fast_corners(&level, options.fast_threshold, Some(&mask));
            assert!(
                masked.len() < everywhere.len(),
                "the mask tests fewer pixels"
            );
            let expected = keep(everywhere);
            assert!(expected.len() > 3, "{} corners in the mask", expected.len());
            assert_eq!(keep(masked), expected);
        }
    }

    #[test]
    fn corner_measures_agree_with_plain_loops() {
        let image = shapes(90, 70);
        let options = OrbOptions::default();
        let level = &pyramid(&image, &options)[0];
        let (w, h) = (90usize, 70usize);
        let raw = image.as_raw();
        let at = |x: i64, y: i64| raw[y as usize * w + x as usize];
        // FAST: every pixel scored on its own, then the same 3 x 3 suppression.
        let mut scores = vec![0.0f32; w * h];
        let offsets = circle_offsets(w);
        for y in EDGE_PX - 1..=h - EDGE_PX {
            for x in EDGE_PX - 1..=w - EDGE_PX {
                scores[y * w + x] = fast_score(raw, &offsets, y * w + x, options.fast_threshold)
                    .map_or(0.0, |s| s.max(f32::MIN_POSITIVE));
            }
        }
        let mut plain = Vec::new();
        for y in EDGE_PX..h - EDGE_PX {
            for x in EDGE_PX..w - EDGE_PX {
                let s = scores[y * w + x];
                let beaten = (0..9).filter(|&k| k != 4).any(|k| {
                    let n = scores[(y + k / 3 - 1) * w + x + k % 3 - 1];
                    n > s || (k < 4 && n == s)
                });
                if s > 0.0 && !beaten {
                    plain.push((x, y, s));
                }
            }
        }
        let corners = fast_corners(level, options.fast_threshold, None);
        assert!(corners.len() > 20, "{} corners", corners.len());
        assert_eq!(corners, plain);
        for &(x, y, _) in corners.iter().take(40) {
            // Harris: Sobel at every pixel of the 7 x 7 block.
            let (mut a, mut b, mut c) = (0.0f64, 0.0, 0.0);
            for yy in y as i64 - 3..=y as i64 + 3 {
                for xx in x as i64 - 3..=x as i64 + 3 {
                    let v = |dx: i64, dy: i64| at(xx + dx, yy + dy) as f64;
                    let ix =
                        v(1, -1) + 2.0 * v(1, 0) + v(1, 1) - v(-1, -1) - 2.0 * v(-1, 0) - v(-1, 1);
                    let iy =
                        v(-1, 1) + 2.0 * v(0, 1) + v(1, 1) - v(-1, -1) - 2.0 * v(0, -1) - v(1, -1);
                    a += ix * ix;
                    b += iy * iy;
                    c += ix * iy;
                }
            }
            let harris = (a * b - c * c - HARRIS_K * (a + b) * (a + b)) as f32;
            let got = harris_score(raw, w, x, y);
            assert!(
                (got - harris).abs() <= 1e-4 * harris.abs().max(1.0),
                "{got} vs {harris}"
            );
            // Orientation: the disc's intensity centroid, pixel by pixel.
            let (mut m10, mut m01) = (0.0f64, 0.0f64);
            for dy in -HALF_PATCH_PX..=HALF_PATCH_PX {
                let half = ((HALF_PATCH_PX.pow(2) - dy * dy) as f64).sqrt() as i64;
                for dx in -half..=half {
                    m10 += dx as f64 * at(x as i64 + dx, y as i64 + dy) as f64;
                    m01 += dy as f64 * at(x as i64 + dx, y as i64 + dy) as f64;
                }
            }
            let angle = centroid_angle(raw, w, x, y);
            assert!(
                (angle - m01.atan2(m10)).abs() < 1e-4,
                "{angle} vs {}",
                m01.atan2(m10)
            );
        }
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
    fn descriptors_agree_with_the_rotated_pattern_read_in_place() {
        let image = shapes(200, 160);
        let options = OrbOptions::default();
        let levels = pyramid(&image, &options);
        let (keypoints, descriptors) = orb_features(&image, None, &options);
        assert!(keypoints.len() > 20, "{} keypoints", keypoints.len());
        for (k, d) in keypoints.iter().zip(&descriptors) {
            let level = &levels[level_index(&levels, k.scale)];
            let (x, y) = level_pixel(level, k);
            let w = level.image.width() as i64;
            let bin = (k.angle_rad / std::f64::consts::TAU * ANGLE_BINS as f64).round() as i64;
            let tests = &rotated_patterns()[bin.rem_euclid(ANGLE_BINS as i64) as usize];
            let sum = |dx: i8, dy: i8| {
                level.box_sums[((y as i64 + dy as i64) * w + x as i64 + dx as i64) as usize]
            };
            let mut words = [0u64; 4];
            for (t, &[x1, y1, x2, y2]) in tests.iter().enumerate() {
                if sum(x1, y1) < sum(x2, y2) {
                    words[t / 64] |= 1 << (t % 64);
                }
            }
            assert_eq!(*d, OrbDescriptor(words), "{k:?}");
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
