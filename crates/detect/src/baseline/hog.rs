//! Histograms of oriented gradients (Dalal & Triggs, CVPR 2005), computed once per image as
//! a grid of cells and of normalised blocks, so that a sliding window only gathers blocks.
//!
//! Conventions:
//! - Images are [`RgbF32`]: channels in `[0, 1]`, `x` to the right, `y` down, pixel `(i, j)`
//!   covering the continuous square `[i, i + 1) x [j, j + 1)`.
//! - Gradients are the centred `[-1, 0, 1]` differences, taken per channel; each pixel keeps
//!   the channel with the largest gradient (Dalal & Triggs' choice for colour images). At the
//!   edge of the valid region the missing neighbour is replaced by the pixel itself.
//! - Orientation is unsigned: `theta = atan2(gy, gx)` folded into `[0, pi)` radians, measured
//!   from `+x` towards `+y` (down). Bin `b` is centred on `b * pi / bins`, so bin 0 holds
//!   horizontal gradients (vertical edges). A pixel votes its gradient magnitude, split
//!   linearly between the two nearest bins; there is no spatial interpolation, so a cell's
//!   histogram depends only on its own pixels (which makes a window's descriptor the same
//!   whether computed alone or gathered from an image-wide grid).
//! - Blocks of `block_cells x block_cells` cells, one cell apart, are normalised with L2-Hys:
//!   `v / sqrt(|v|^2 + eps^2)`, clipped at `clip`, normalised again.
//! - A window's descriptor is its blocks in row-major order (block row, then block column),
//!   each block its cells in row-major order, each cell its `bins` values.

use serde::{Deserialize, Serialize};

use crate::error::DetectError;

/// The HOG geometry and normalisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HogOptions {
    /// Side of the square detection window, pixels; a multiple of `cell_px`.
    pub window_px: usize,
    /// Side of a square cell, pixels.
    pub cell_px: usize,
    /// Number of unsigned orientation bins over `[0, pi)`.
    pub bins: usize,
    /// Side of a square block, cells; blocks step by one cell.
    pub block_cells: usize,
    /// L2-Hys clipping level of a normalised block's entries.
    pub clip: f32,
    /// The `eps` of the L2 normalisation, in summed gradient magnitude (intensity in
    /// `[0, 1]` per pixel); keeps empty blocks at zero and damps very weak ones.
    pub epsilon: f32,
}

impl Default for HogOptions {
    /// Dalal & Triggs' R-HOG: 8x8-pixel cells, 9 bins, 2x2-cell blocks, L2-Hys at 0.2, on a
    /// 64x64 window.
    fn default() -> Self {
        Self {
            window_px: 64,
            cell_px: 8,
            bins: 9,
            block_cells: 2,
            clip: 0.2,
            epsilon: 0.1,
        }
    }
}

impl HogOptions {
    /// Checks that the geometry is consistent (window a whole number of cells, at least one
    /// block per window, positive normalisation constants).
    pub fn validate(&self) -> Result<(), DetectError> {
        let bad = |reason: String| Err(DetectError::BadInput { reason });
        if self.cell_px == 0 || self.bins == 0 || self.block_cells == 0 {
            return bad(format!(
                "HOG cell_px ({}), bins ({}) and block_cells ({}) must be positive",
                self.cell_px, self.bins, self.block_cells
            ));
        }
        if !self.window_px.is_multiple_of(self.cell_px) {
            return bad(format!(
                "HOG window_px {} is not a multiple of cell_px {}",
                self.window_px, self.cell_px
            ));
        }
        if self.window_cells() < self.block_cells {
            return bad(format!(
                "HOG window of {} cells is smaller than a block of {} cells",
                self.window_cells(),
                self.block_cells
            ));
        }
        if !(self.clip > 0.0 && self.epsilon > 0.0 && self.clip.is_finite()) {
            return bad(format!(
                "HOG clip ({}) and epsilon ({}) must be positive",
                self.clip, self.epsilon
            ));
        }
        Ok(())
    }

    /// Side of the window, cells.
    pub fn window_cells(&self) -> usize {
        self.window_px / self.cell_px
    }

    /// Blocks along one side of the window.
    pub fn window_blocks(&self) -> usize {
        self.window_cells() + 1 - self.block_cells
    }

    /// Length of one block's vector.
    pub fn block_len(&self) -> usize {
        self.block_cells * self.block_cells * self.bins
    }

    /// Length of a window's descriptor (1764 for the defaults).
    pub fn descriptor_len(&self) -> usize {
        self.window_blocks() * self.window_blocks() * self.block_len()
    }
}

/// A floating-point RGB image, channels in `[0, 1]`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbF32 {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `width * height` pixels, row by row.
    pub pixels: Vec<[f32; 3]>,
}

impl RgbF32 {
    /// A black image.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            pixels: vec![[0.0; 3]; width * height],
        }
    }

    /// From an 8-bit image (`value / 255`).
    pub fn from_rgb8(image: &image::RgbImage) -> Self {
        let pixels = image
            .pixels()
            .map(|p| p.0.map(|c| f32::from(c) / 255.0))
            .collect();
        Self {
            width: image.width() as usize,
            height: image.height() as usize,
            pixels,
        }
    }

    /// The pixel at column `x`, row `y` (panics outside the image).
    pub fn get(&self, x: usize, y: usize) -> [f32; 3] {
        self.pixels[y * self.width + x]
    }

    /// The mirror image about the vertical axis.
    pub fn flipped_horizontally(&self) -> Self {
        let mut pixels = Vec::with_capacity(self.pixels.len());
        for row in self.pixels.chunks_exact(self.width.max(1)) {
            pixels.extend(row.iter().rev());
        }
        Self {
            width: self.width,
            height: self.height,
            pixels,
        }
    }
}

/// A pixel rectangle `[x0, x1) x [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRect {
    /// First column.
    pub x0: usize,
    /// First row.
    pub y0: usize,
    /// One past the last column.
    pub x1: usize,
    /// One past the last row.
    pub y1: usize,
}

impl PixelRect {
    /// The whole of an image.
    pub fn whole(image: &RgbF32) -> Self {
        Self {
            x0: 0,
            y0: 0,
            x1: image.width,
            y1: image.height,
        }
    }

    /// True when it holds no pixel.
    pub fn is_empty(&self) -> bool {
        self.x0 >= self.x1 || self.y0 >= self.y1
    }

    /// The same rectangle in the mirror image of an image `width` pixels wide.
    pub fn flipped_horizontally(&self, width: usize) -> Self {
        Self {
            x0: width - self.x1,
            y0: self.y0,
            x1: width - self.x0,
            y1: self.y1,
        }
    }
}

/// One output sample's source taps: `weights[k]` applies to source index `start + k`.
struct Taps {
    start: usize,
    weights: Vec<f32>,
}

/// Taps of a triangle (tent) filter whose radius is one output pixel, at least one source
/// pixel, so downsampling averages (no aliasing) and upsampling interpolates linearly. Taps
/// falling outside the source are dropped and the rest renormalised.
fn filter_taps(src_len: usize, origin: f32, scale: f32, dst_len: usize) -> Vec<Taps> {
    let radius = (1.0 / scale).max(1.0);
    let last = src_len as f32 - 1.0;
    (0..dst_len)
        .map(|u| {
            // Output pixel centre, in source pixel-index coordinates (centre of pixel i is i).
            let centre = origin + (u as f32 + 0.5) / scale - 0.5;
            let lo = (centre - radius).ceil().max(0.0);
            let hi = (centre + radius).floor().min(last);
            let mut weights = Vec::new();
            if lo <= hi {
                let start = lo as usize;
                for i in start..=hi as usize {
                    weights.push((1.0 - (i as f32 - centre).abs() / radius).max(0.0));
                }
                let sum: f32 = weights.iter().sum();
                if sum > 0.0 {
                    weights.iter_mut().for_each(|w| *w /= sum);
                    return Taps { start, weights };
                }
            }
            // Entirely outside the source: the nearest edge pixel.
            Taps {
                start: centre.round().clamp(0.0, last.max(0.0)) as usize,
                weights: vec![1.0],
            }
        })
        .collect()
}

/// Resamples `src` to a `width x height` image whose pixel `(u, v)` centre sits at source point
/// `origin_in_src + ((u + 0.5) / scale, (v + 0.5) / scale)` (continuous source pixels).
/// `scale` (positive) is output pixels per source pixel. A separable tent filter, widened
/// when downsampling. An empty source gives a black image.
pub fn resample(
    src: &RgbF32,
    origin_in_src: [f32; 2],
    scale: f32,
    width: usize,
    height: usize,
) -> RgbF32 {
    if src.width == 0 || src.height == 0 || width == 0 || height == 0 {
        return RgbF32::new(width, height);
    }
    let x_taps = filter_taps(src.width, origin_in_src[0], scale, width);
    let y_taps = filter_taps(src.height, origin_in_src[1], scale, height);
    let row_lo = y_taps.iter().map(|t| t.start).min().unwrap_or(0);
    let row_hi = y_taps
        .iter()
        .map(|t| t.start + t.weights.len())
        .max()
        .unwrap_or(0);
    // Horizontal pass over the source rows the vertical pass needs.
    let mut rows = vec![[0.0f32; 3]; (row_hi - row_lo) * width];
    for (r, out_row) in rows.chunks_exact_mut(width).enumerate() {
        let src_row = &src.pixels[(row_lo + r) * src.width..(row_lo + r + 1) * src.width];
        for (out, taps) in out_row.iter_mut().zip(&x_taps) {
            let mut acc = [0.0f32; 3];
            for (p, &w) in src_row[taps.start..].iter().zip(&taps.weights) {
                for c in 0..3 {
                    acc[c] += w * p[c];
                }
            }
            *out = acc;
        }
    }
    let mut out = RgbF32::new(width, height);
    for (out_row, taps) in out.pixels.chunks_exact_mut(width).zip(&y_taps) {
        // Rows are contiguous floats: a flat multiply-add that vectorises.
        let out_row = out_row.as_flattened_mut();
        for (k, &w) in taps.weights.iter().enumerate() {
            let r = taps.start + k - row_lo;
            let src_row = rows[r * width..(r + 1) * width].as_flattened();
            for (o, p) in out_row.iter_mut().zip(src_row) {
                *o += w * p;
            }
        }
    }
    out
}

/// The unsigned orientation of the gradient `(gx, gy)`: `atan2(gy, gx)` folded into
/// `[0, pi]` radians (from `+x` towards `+y`), within 1e-5 rad. An octant reduction and
/// Abramowitz & Stegun's polynomial 4.4.49 for `atan` on `[0, 1]`, several times faster than
/// `f32::atan2` in the per-pixel loop.
#[inline]
pub fn unsigned_orientation_rad(gx: f32, gy: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, PI};
    // Fold into the upper half-plane: (gx, gy) and (-gx, -gy) have the same orientation.
    // Written with selects rather than branches so the pixel loop vectorises.
    let gx = if gy < 0.0 { -gx } else { gx };
    let gy = gy.abs();
    let ax = gx.abs();
    let (num, den) = (ax.min(gy), ax.max(gy));
    let a = if den > 0.0 { num / den } else { 0.0 };
    let a2 = a * a;
    let atan = a
        * (0.999_866
            + a2 * (-0.330_299_5 + a2 * (0.180_141 + a2 * (-0.085_133 + a2 * 0.020_835_1))));
    let first_quadrant = if ax >= gy { atan } else { FRAC_PI_2 - atan };
    if gx < 0.0 {
        PI - first_quadrant
    } else {
        first_quadrant
    }
}

/// One image row's worth of planar buffers for [`CellGrid::compute_region`].
struct GradientRows {
    /// Per channel, `n + 2` values: the row's `n` pixels with a neighbour on each side.
    centre: [Vec<f32>; 3],
    /// Per channel, the `n` pixels above.
    up: [Vec<f32>; 3],
    /// Per channel, the `n` pixels below.
    down: [Vec<f32>; 3],
    /// Gradient magnitude of the strongest channel.
    magnitude: Vec<f32>,
    /// Its orientation in bins, `[0, bins]`.
    position: Vec<f32>,
}

impl GradientRows {
    fn new(n: usize) -> Self {
        Self {
            centre: std::array::from_fn(|_| vec![0.0; n + 2]),
            up: std::array::from_fn(|_| vec![0.0; n]),
            down: std::array::from_fn(|_| vec![0.0; n]),
            magnitude: vec![0.0; n],
            position: vec![0.0; n],
        }
    }

    /// Fills `magnitude` and `position` from the row buffers; branch-free so it vectorises.
    fn gradients(&mut self, bins_per_rad: f32) {
        let n = self.magnitude.len();
        let [c0, c1, c2] = &self.centre;
        let (c0, c1, c2) = (&c0[..n + 2], &c1[..n + 2], &c2[..n + 2]);
        let [u0, u1, u2] = &self.up;
        let (u0, u1, u2) = (&u0[..n], &u1[..n], &u2[..n]);
        let [d0, d1, d2] = &self.down;
        let (d0, d1, d2) = (&d0[..n], &d1[..n], &d2[..n]);
        let position = &mut self.position[..n];
        for (i, m) in self.magnitude.iter_mut().enumerate() {
            let (gx0, gy0) = (c0[i + 2] - c0[i], d0[i] - u0[i]);
            let (gx1, gy1) = (c1[i + 2] - c1[i], d1[i] - u1[i]);
            let (gx2, gy2) = (c2[i + 2] - c2[i], d2[i] - u2[i]);
            let (m0, m1, m2) = (
                gx0 * gx0 + gy0 * gy0,
                gx1 * gx1 + gy1 * gy1,
                gx2 * gx2 + gy2 * gy2,
            );
            // The first channel of largest magnitude.
            let take1 = m1 > m0;
            let (gx, gy, best) = (
                if take1 { gx1 } else { gx0 },
                if take1 { gy1 } else { gy0 },
                if take1 { m1 } else { m0 },
            );
            let take2 = m2 > best;
            let (gx, gy, best) = (
                if take2 { gx2 } else { gx },
                if take2 { gy2 } else { gy },
                if take2 { m2 } else { best },
            );
            *m = best.sqrt();
            position[i] = unsigned_orientation_rad(gx, gy) * bins_per_rad;
        }
    }
}

/// Orientation histograms of square cells, row-major, `bins` values each.
#[derive(Debug, Clone, PartialEq)]
pub struct CellGrid {
    /// Cells per row.
    pub cols: usize,
    /// Cell rows.
    pub rows: usize,
    /// Bins per cell.
    pub bins: usize,
    /// `rows * cols * bins` summed gradient magnitudes.
    pub hist: Vec<f32>,
}

impl CellGrid {
    /// The histograms of the `floor(width / cell_px) x floor(height / cell_px)` cells tiling
    /// `image` from its top-left corner. Only pixels inside `valid` vote, and gradients
    /// only look at neighbours inside `valid` (the rest of the image is treated as absent).
    pub fn compute(image: &RgbF32, valid: PixelRect, options: &HogOptions) -> Self {
        Self::compute_region(image, valid, PixelRect::whole(image), options)
    }

    /// The histograms of the cells tiling `region` of `image` from its top-left corner
    /// (`floor(region width / cell_px)` by `floor(region height / cell_px)` cells). Only
    /// pixels inside both `region` and `valid` vote; gradients look at neighbours inside
    /// `valid`, which may lie outside `region`.
    pub fn compute_region(
        image: &RgbF32,
        valid: PixelRect,
        region: PixelRect,
        options: &HogOptions,
    ) -> Self {
        let cell = options.cell_px;
        let bins = options.bins;
        let region = PixelRect {
            x0: region.x0,
            y0: region.y0,
            x1: region.x1.min(image.width).max(region.x0),
            y1: region.y1.min(image.height).max(region.y0),
        };
        let valid = PixelRect {
            x0: valid.x0,
            y0: valid.y0,
            x1: valid.x1.min(image.width),
            y1: valid.y1.min(image.height),
        };
        let cols = (region.x1 - region.x0) / cell;
        let rows = (region.y1 - region.y0) / cell;
        let mut hist = vec![0.0f32; cols * rows * bins];
        let x_start = valid.x0.max(region.x0);
        let y_start = valid.y0.max(region.y0);
        let x_end = valid.x1.min(region.x0 + cols * cell);
        let y_end = valid.y1.min(region.y0 + rows * cell);
        let bins_per_rad = bins as f32 / std::f32::consts::PI;
        let w = image.width;
        let px = &image.pixels;
        let n = x_end.saturating_sub(x_start);
        if n == 0 {
            return Self {
                cols,
                rows,
                bins,
                hist,
            };
        }
        // Row buffers, channel by channel: the row with its neighbour on each side (clamped
        // to `valid`), the rows above and below; then each pixel's gradient magnitude and
        // bin position. Splitting the branch-free gradient pass from the histogram votes
        // lets the former vectorise.
        let mut rows_buf = GradientRows::new(n);
        let left = if x_start > valid.x0 {
            x_start - 1
        } else {
            x_start
        };
        let right = if x_end < valid.x1 { x_end } else { x_end - 1 };
        for y in y_start..y_end {
            let y_up = if y > valid.y0 { y - 1 } else { y };
            let y_down = if y + 1 < valid.y1 { y + 1 } else { y };
            let row = &px[y * w..(y + 1) * w];
            let row_up = &px[y_up * w + x_start..y_up * w + x_end];
            let row_down = &px[y_down * w + x_start..y_down * w + x_end];
            for (buf, (l, r)) in rows_buf
                .centre
                .iter_mut()
                .zip(row[left].iter().zip(&row[right]))
            {
                buf[0] = *l;
                buf[n + 1] = *r;
            }
            for (i, ((p, pu), pd)) in row[x_start..x_end]
                .iter()
                .zip(row_up)
                .zip(row_down)
                .enumerate()
            {
                for c in 0..3 {
                    rows_buf.centre[c][i + 1] = p[c];
                    rows_buf.up[c][i] = pu[c];
                    rows_buf.down[c][i] = pd[c];
                }
            }
            rows_buf.gradients(bins_per_rad);
            let cell_row = (y - region.y0) / cell;
            let row_hist = &mut hist[cell_row * cols * bins..(cell_row + 1) * cols * bins];
            for (col, h) in row_hist.chunks_exact_mut(bins).enumerate() {
                let xa = x_start.max(region.x0 + col * cell);
                let xb = x_end.min(region.x0 + (col + 1) * cell);
                if xa >= xb {
                    continue;
                }
                let range = xa - x_start..xb - x_start;
                for (&m, &t) in rows_buf.magnitude[range.clone()]
                    .iter()
                    .zip(&rows_buf.position[range])
                {
                    // t in [0, bins]; t == bins only at pi, the same orientation as 0.
                    let lower = t as usize;
                    let frac = t - lower as f32;
                    let b0 = if lower >= bins { 0 } else { lower };
                    let b1 = if b0 + 1 == bins { 0 } else { b0 + 1 };
                    h[b0] += (1.0 - frac) * m;
                    h[b1] += frac * m;
                }
            }
        }
        Self {
            cols,
            rows,
            bins,
            hist,
        }
    }

    /// The histogram of the cell in column `col`, row `row`.
    pub fn cell(&self, col: usize, row: usize) -> &[f32] {
        let i = (row * self.cols + col) * self.bins;
        &self.hist[i..i + self.bins]
    }

    /// The grid surrounded by `pad_cells` rings of empty cells, so windows may reach past
    /// the image's edge (as if the image continued with no gradient there).
    pub fn padded(&self, pad_cells: usize) -> Self {
        let cols = self.cols + 2 * pad_cells;
        let rows = self.rows + 2 * pad_cells;
        let mut hist = vec![0.0f32; cols * rows * self.bins];
        for row in 0..self.rows {
            let dst = ((row + pad_cells) * cols + pad_cells) * self.bins;
            let src = row * self.cols * self.bins;
            let n = self.cols * self.bins;
            hist[dst..dst + n].copy_from_slice(&self.hist[src..src + n]);
        }
        Self {
            cols,
            rows,
            bins: self.bins,
            hist,
        }
    }
}

/// Normalised blocks of a [`CellGrid`]: block `(col, row)` covers cells
/// `col..col + block_cells` by `row..row + block_cells`.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockGrid {
    /// Blocks per row.
    pub cols: usize,
    /// Block rows.
    pub rows: usize,
    /// Length of one block vector.
    pub block_len: usize,
    /// `rows * cols * block_len` values, block by block in row-major order.
    pub values: Vec<f32>,
}

impl BlockGrid {
    /// Gathers and normalises every block of `cells` (an empty grid when it is smaller than
    /// a block).
    pub fn from_cells(cells: &CellGrid, options: &HogOptions) -> Self {
        let bc = options.block_cells;
        let block_len = options.block_len();
        let cols = (cells.cols + 1).saturating_sub(bc);
        let rows = (cells.rows + 1).saturating_sub(bc);
        let mut values = vec![0.0f32; cols * rows * block_len];
        for (i, block) in values.chunks_exact_mut(block_len).enumerate() {
            let (col, row) = (i % cols, i / cols);
            for dy in 0..bc {
                for dx in 0..bc {
                    let k = (dy * bc + dx) * cells.bins;
                    block[k..k + cells.bins].copy_from_slice(cells.cell(col + dx, row + dy));
                }
            }
            l2_hys(block, options.clip, options.epsilon);
        }
        Self {
            cols,
            rows,
            block_len,
            values,
        }
    }

    /// Number of window positions `(columns, rows)` for a window of `window_blocks` blocks.
    pub fn window_positions(&self, window_blocks: usize) -> (usize, usize) {
        (
            (self.cols + 1).saturating_sub(window_blocks),
            (self.rows + 1).saturating_sub(window_blocks),
        )
    }

    /// Appends the descriptor of the window whose top-left block is `(col, row)` to `out`.
    pub fn window_descriptor_into(
        &self,
        col: usize,
        row: usize,
        window_blocks: usize,
        out: &mut Vec<f32>,
    ) {
        for i in 0..window_blocks {
            let start = ((row + i) * self.cols + col) * self.block_len;
            out.extend_from_slice(&self.values[start..start + window_blocks * self.block_len]);
        }
    }

    /// `weights . descriptor` of the window whose top-left block is `(col, row)`, without
    /// building the descriptor (a window's block row is contiguous in the grid).
    pub fn window_dot(&self, col: usize, row: usize, window_blocks: usize, weights: &[f32]) -> f32 {
        let row_len = window_blocks * self.block_len;
        let mut sum = 0.0;
        for (i, w_row) in weights
            .chunks_exact(row_len)
            .take(window_blocks)
            .enumerate()
        {
            let start = ((row + i) * self.cols + col) * self.block_len;
            sum += super::svm::dot(w_row, &self.values[start..start + row_len]);
        }
        sum
    }
}

/// L2-Hys normalisation of one block vector in place: `v / sqrt(|v|^2 + epsilon^2)`, entries
/// clipped at `clip`, then normalised the same way again. An empty block stays zero.
pub fn l2_hys(block: &mut [f32], clip: f32, epsilon: f32) {
    let scale = |block: &mut [f32]| {
        let norm2: f32 = block.iter().map(|v| v * v).sum();
        let inv = 1.0 / (norm2 + epsilon * epsilon).sqrt();
        block.iter_mut().for_each(|v| *v *= inv);
    };
    scale(block);
    block.iter_mut().for_each(|v| *v = v.min(clip));
    scale(block);
}

/// The descriptor of the window whose top-left pixel is `window_in_image`, only the pixels
/// inside `valid` taken as present (gradients at the window's edge use the pixels just
/// outside it when they are valid). Used for training samples. Panics when the window does
/// not fit in `image`.
pub fn window_descriptor(
    image: &RgbF32,
    valid: PixelRect,
    window_in_image: [usize; 2],
    options: &HogOptions,
) -> Vec<f32> {
    let n = options.window_px;
    let region = PixelRect {
        x0: window_in_image[0],
        y0: window_in_image[1],
        x1: window_in_image[0] + n,
        y1: window_in_image[1] + n,
    };
    assert!(
        region.x1 <= image.width && region.y1 <= image.height,
        "window at {window_in_image:?} does not fit a {}x{} image",
        image.width,
        image.height
    );
    let cells = CellGrid::compute_region(image, valid, region, options);
    let blocks = BlockGrid::from_cells(&cells, options);
    let mut out = Vec::with_capacity(options.descriptor_len());
    blocks.window_descriptor_into(0, 0, options.window_blocks(), &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image_from_fn(width: usize, height: usize, f: impl Fn(usize, usize) -> f32) -> RgbF32 {
        let mut img = RgbF32::new(width, height);
        for y in 0..height {
            for x in 0..width {
                let v = f(x, y);
                img.pixels[y * width + x] = [v, v, v];
            }
        }
        img
    }

    fn bin_totals(cells: &CellGrid) -> Vec<f32> {
        let mut totals = vec![0.0; cells.bins];
        for h in cells.hist.chunks_exact(cells.bins) {
            for (t, v) in totals.iter_mut().zip(h) {
                *t += v;
            }
        }
        totals
    }

    #[test]
    fn a_flat_image_has_no_gradient_and_zero_blocks() {
        let opts = HogOptions::default();
        let img = image_from_fn(64, 64, |_, _| 0.4);
        let cells = CellGrid::compute(&img, PixelRect::whole(&img), &opts);
        assert_eq!((cells.cols, cells.rows), (8, 8));
        assert!(cells.hist.iter().all(|&v| v == 0.0));
        let d = window_descriptor(&img, PixelRect::whole(&img), [0, 0], &opts);
        assert_eq!(d.len(), 1764);
        assert!(d.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn a_vertical_step_edge_votes_into_the_horizontal_gradient_bin() {
        let opts = HogOptions::default();
        let img = image_from_fn(16, 16, |x, _| if x < 8 { 0.0 } else { 1.0 });
        let cells = CellGrid::compute(&img, PixelRect::whole(&img), &opts);
        let totals = bin_totals(&cells);
        // Columns 7 and 8 see a difference of 1 on each of 16 rows.
        assert!((totals[0] - 32.0).abs() < 1e-4, "{totals:?}");
        assert!(totals[1..].iter().all(|&v| v == 0.0), "{totals:?}");
        // Column 7 is in cell column 0, column 8 in cell column 1.
        assert!((cells.cell(0, 0)[0] - 8.0).abs() < 1e-5);
        assert!((cells.cell(1, 1)[0] - 8.0).abs() < 1e-5);
    }

    #[test]
    fn horizontal_and_diagonal_edges_split_between_neighbouring_bins() {
        let opts = HogOptions::default();
        // Vertical gradient: theta = pi/2 = 4.5 bins, split evenly between bins 4 and 5.
        let img = image_from_fn(16, 16, |_, y| if y < 8 { 0.0 } else { 1.0 });
        let t = bin_totals(&CellGrid::compute(&img, PixelRect::whole(&img), &opts));
        assert!(
            (t[4] - 16.0).abs() < 1e-3 && (t[5] - 16.0).abs() < 1e-3,
            "{t:?}"
        );
        // A ramp along (1, 1): theta = pi/4 = 2.25 bins, 3/4 in bin 2 and 1/4 in bin 3.
        let img = image_from_fn(24, 24, |x, y| (x + y) as f32 / 48.0);
        let cells = CellGrid::compute(&img, PixelRect::whole(&img), &opts);
        let h = cells.cell(1, 1);
        let m = h[2] + h[3];
        assert!(
            (h[2] / m - 0.75).abs() < 1e-4 && (h[3] / m - 0.25).abs() < 1e-4,
            "{h:?}"
        );
        assert!(
            h.iter()
                .enumerate()
                .all(|(b, &v)| b == 2 || b == 3 || v == 0.0)
        );
    }

    #[test]
    fn the_strongest_channel_gives_the_gradient() {
        let opts = HogOptions::default();
        let mut img = RgbF32::new(16, 16);
        for y in 0..16 {
            for x in 0..16 {
                // Red steps weakly along x, blue strongly along y.
                let r = if x < 8 { 0.4 } else { 0.5 };
                let b = if y < 8 { 0.0 } else { 0.9 };
                img.pixels[y * 16 + x] = [r, 0.0, b];
            }
        }
        let t = bin_totals(&CellGrid::compute(&img, PixelRect::whole(&img), &opts));
        assert!(t[4] > 10.0 && t[5] > 10.0 && t[0] > 0.0);
        // Pixels on the blue edge (rows 7, 8) all chose blue: only at the crossing of both
        // edges does red compete, and blue is stronger there too.
        assert!((t[4] + t[5] - 2.0 * 16.0 * 0.9).abs() < 1e-3, "{t:?}");
    }

    #[test]
    fn the_fast_orientation_matches_atan2() {
        let mut worst = 0.0f64;
        for k in 0..3600 {
            let a = f64::from(k) * std::f64::consts::TAU / 3600.0 + 1e-3;
            for r in [1e-3f64, 0.5, 2.0] {
                let (gx, gy) = ((a.cos() * r) as f32, (a.sin() * r) as f32);
                let exact = f64::from(gy)
                    .atan2(f64::from(gx))
                    .rem_euclid(std::f64::consts::PI);
                let fast = f64::from(unsigned_orientation_rad(gx, gy));
                // Near 0 and pi the two are the same orientation.
                let d = (fast - exact).abs();
                worst = worst.max(d.min(std::f64::consts::PI - d));
            }
        }
        assert!(worst < 2e-5, "{worst}");
        assert_eq!(unsigned_orientation_rad(1.0, 0.0), 0.0);
        assert_eq!(unsigned_orientation_rad(0.0, 0.0), 0.0);
        assert!((unsigned_orientation_rad(0.0, -1.0) - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert!((unsigned_orientation_rad(-1.0, 1.0) - 0.75 * std::f32::consts::PI).abs() < 2e-5);
    }

    #[test]
    fn l2_hys_blocks_are_bounded() {
        let mut block: Vec<f32> = (0..36)
            .map(|i| if i == 3 { 100.0 } else { i as f32 * 0.1 })
            .collect();
        let block_before = block.clone();
        l2_hys(&mut block, 0.2, 0.1);
        let norm: f32 = block.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!(norm <= 1.0 + 1e-5 && norm > 0.9, "{norm}");
        assert!(block.iter().all(|&v| v >= 0.0));
        // The dominant entry was clipped to 0.2 before renormalising: without the clip it
        // would be 0.997 and 285 times the last entry, with it far less.
        let n1 = (block_before.iter().map(|v| v * v).sum::<f32>() + 0.01).sqrt();
        let ratio = 0.2 / (block_before[35] / n1);
        assert!(block[3] < 0.8, "{}", block[3]);
        assert!(
            (block[3] / block[35] - ratio).abs() < 1e-3 * ratio,
            "{block:?}"
        );
        let mut zero = vec![0.0f32; 36];
        l2_hys(&mut zero, 0.2, 0.1);
        assert!(zero.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn flipping_mirrors_the_orientation_bins() {
        let opts = HogOptions::default();
        let img = image_from_fn(64, 64, |x, y| {
            ((x * 7 + y * 3) % 11) as f32 / 11.0 * (x as f32 / 64.0)
        });
        let valid = PixelRect {
            x0: 5,
            y0: 0,
            x1: 60,
            y1: 64,
        };
        let a = CellGrid::compute(&img, valid, &opts);
        let b = CellGrid::compute(
            &img.flipped_horizontally(),
            valid.flipped_horizontally(64),
            &opts,
        );
        for row in 0..8 {
            for col in 0..8 {
                let ha = a.cell(col, row);
                let hb = b.cell(7 - col, row);
                for bin in 0..9 {
                    let diff = (ha[bin] - hb[(9 - bin) % 9]).abs();
                    assert!(
                        diff < 1e-3,
                        "cell ({col}, {row}) bin {bin}: {ha:?} vs {hb:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn resampling_preserves_flat_images_and_averages_when_shrinking() {
        let img = image_from_fn(40, 30, |_, _| 0.3);
        let small = resample(&img, [0.0, 0.0], 0.25, 10, 7);
        assert!(small.pixels.iter().all(|p| (p[0] - 0.3).abs() < 1e-5));
        let big = resample(&img, [-5.0, 3.0], 2.5, 50, 20);
        assert!(big.pixels.iter().all(|p| (p[1] - 0.3).abs() < 1e-5));
        // A one-pixel checkerboard shrunk by 4 is close to its mean (no aliasing).
        let checker = image_from_fn(64, 64, |x, y| ((x + y) % 2) as f32);
        let s = resample(&checker, [0.0, 0.0], 0.25, 16, 16);
        assert!(s.pixels.iter().all(|p| (p[0] - 0.5).abs() < 0.05));
        // Scale 1 with an integer origin copies pixels.
        let ramp = image_from_fn(20, 20, |x, y| (x * 20 + y) as f32 / 400.0);
        let c = resample(&ramp, [3.0, 2.0], 1.0, 10, 10);
        assert!((c.get(4, 5)[0] - ramp.get(7, 7)[0]).abs() < 1e-6);
    }

    /// A plain, per-window HOG computed from scratch in `f64`: the oracle for the grid path.
    /// `window_in_image` is the window's top-left pixel (may lie outside the image).
    pub(crate) fn window_descriptor_reference(
        image: &RgbF32,
        valid: PixelRect,
        window_in_image: [isize; 2],
        options: &HogOptions,
    ) -> Vec<f64> {
        let inside = |x: isize, y: isize| {
            x >= valid.x0 as isize
                && x < valid.x1 as isize
                && y >= valid.y0 as isize
                && y < valid.y1 as isize
        };
        let value = |x: isize, y: isize, c: usize| f64::from(image.get(x as usize, y as usize)[c]);
        let cell_hist = |cx: usize, cy: usize| -> Vec<f64> {
            let mut h = vec![0.0f64; options.bins];
            for j in 0..options.cell_px {
                for i in 0..options.cell_px {
                    let x = window_in_image[0] + (cx * options.cell_px + i) as isize;
                    let y = window_in_image[1] + (cy * options.cell_px + j) as isize;
                    if !inside(x, y) {
                        continue;
                    }
                    let nb = |dx: isize, dy: isize| {
                        if inside(x + dx, y + dy) {
                            (x + dx, y + dy)
                        } else {
                            (x, y)
                        }
                    };
                    let (mut gx, mut gy, mut m2) = (0.0f64, 0.0f64, 0.0f64);
                    for c in 0..3 {
                        let (r, l, d, u) = (nb(1, 0), nb(-1, 0), nb(0, 1), nb(0, -1));
                        let ax = value(r.0, r.1, c) - value(l.0, l.1, c);
                        let ay = value(d.0, d.1, c) - value(u.0, u.1, c);
                        if ax * ax + ay * ay > m2 {
                            (gx, gy, m2) = (ax, ay, ax * ax + ay * ay);
                        }
                    }
                    if m2 == 0.0 {
                        continue;
                    }
                    let theta = gy.atan2(gx).rem_euclid(std::f64::consts::PI);
                    let t = theta / std::f64::consts::PI * options.bins as f64;
                    let lower = t.floor();
                    let b0 = lower as usize % options.bins;
                    h[b0] += (1.0 - (t - lower)) * m2.sqrt();
                    h[(b0 + 1) % options.bins] += (t - lower) * m2.sqrt();
                }
            }
            h
        };
        let mut out = Vec::new();
        for by in 0..options.window_blocks() {
            for bx in 0..options.window_blocks() {
                let mut block = Vec::new();
                for dy in 0..options.block_cells {
                    for dx in 0..options.block_cells {
                        block.extend(cell_hist(bx + dx, by + dy));
                    }
                }
                let eps2 = f64::from(options.epsilon).powi(2);
                let n = (block.iter().map(|v| v * v).sum::<f64>() + eps2).sqrt();
                let clipped: Vec<f64> = block
                    .iter()
                    .map(|v| (v / n).min(f64::from(options.clip)))
                    .collect();
                let n = (clipped.iter().map(|v| v * v).sum::<f64>() + eps2).sqrt();
                out.extend(clipped.iter().map(|v| v / n));
            }
        }
        out
    }

    #[test]
    fn sliding_over_the_padded_grid_equals_each_window_from_scratch() {
        let opts = HogOptions::default();
        let mut rng = crate::baseline::SplitMix64::new(11);
        // Smooth blobs plus noise, 83 x 67 so the right and bottom pixels fall outside the
        // cell tiling (they must not vote).
        let img = {
            let mut img = RgbF32::new(83, 67);
            let blobs: Vec<[f32; 4]> = (0..12)
                .map(|_| {
                    [
                        rng.next_f32() * 83.0,
                        rng.next_f32() * 67.0,
                        3.0 + rng.next_f32() * 12.0,
                        rng.next_f32(),
                    ]
                })
                .collect();
            for y in 0..67 {
                for x in 0..83 {
                    let mut v = [0.2f32, 0.5, 0.1];
                    for (k, b) in blobs.iter().enumerate() {
                        let d2 = (x as f32 - b[0]).powi(2) + (y as f32 - b[1]).powi(2);
                        if d2 < b[2] * b[2] {
                            v[k % 3] = b[3];
                        }
                    }
                    let n = rng.next_f32() * 0.05;
                    img.pixels[y * 83 + x] = v.map(|c| c + n);
                }
            }
            img
        };
        let pad = 1;
        let cells = CellGrid::compute(
            &img,
            PixelRect {
                x0: 0,
                y0: 0,
                x1: 80,
                y1: 64,
            },
            &opts,
        )
        .padded(pad);
        assert_eq!((cells.cols, cells.rows), (12, 10));
        let blocks = BlockGrid::from_cells(&cells, &opts);
        let nb = opts.window_blocks();
        let (nx, ny) = blocks.window_positions(nb);
        assert_eq!((nx, ny), (5, 3));
        let weights: Vec<f32> = (0..opts.descriptor_len())
            .map(|_| rng.next_f32() - 0.5)
            .collect();
        let valid = PixelRect {
            x0: 0,
            y0: 0,
            x1: 80,
            y1: 64,
        };
        for row in 0..ny {
            for col in 0..nx {
                let mut fast = Vec::new();
                blocks.window_descriptor_into(col, row, nb, &mut fast);
                let origin = [
                    (col as isize - pad as isize) * opts.cell_px as isize,
                    (row as isize - pad as isize) * opts.cell_px as isize,
                ];
                let slow = window_descriptor_reference(&img, valid, origin, &opts);
                assert_eq!(fast.len(), slow.len());
                for (k, (a, b)) in fast.iter().zip(&slow).enumerate() {
                    assert!(
                        (f64::from(*a) - b).abs() < 1e-4,
                        "window ({col}, {row}) entry {k}: {a} vs {b}"
                    );
                }
                let dot_fast = blocks.window_dot(col, row, nb, &weights);
                let dot_slow: f64 = weights
                    .iter()
                    .zip(&slow)
                    .map(|(w, v)| f64::from(*w) * v)
                    .sum();
                assert!(
                    (f64::from(dot_fast) - dot_slow).abs() < 1e-3,
                    "{dot_fast} vs {dot_slow}"
                );
            }
        }
        // A single window with a partial valid region agrees with the oracle too, its edge
        // gradients using the valid pixels around it.
        let valid = PixelRect {
            x0: 3,
            y0: 0,
            x1: 80,
            y1: 50,
        };
        let fast = window_descriptor(&img, valid, [1, 0], &opts);
        let slow = window_descriptor_reference(&img, valid, [1, 0], &opts);
        assert!(
            fast.iter()
                .zip(&slow)
                .all(|(a, b)| (f64::from(*a) - b).abs() < 1e-4)
        );
    }
}
