//! The layers other than the matrix products, on channel-major maps (`channels x h x w`):
//! the depthwise 3x3 convolution with its folded batch norm and leaky ReLU, the two
//! max-pools, nearest upsampling, and im2col for the full 3x3 convolution.

use rayon::prelude::*;

use super::gemm::{Kernel, leaky};

/// Parallel pieces wanted per layer: enough for two cores to balance when one is busy.
const MIN_TASKS: usize = 16;

/// A depthwise 3x3 convolution (zero padding 1, stride 1) with batch norm folded in.
#[derive(Debug, Clone)]
pub(super) struct Depthwise {
    /// Per channel, the kernel row-major (`[ky * 3 + kx]`), scaled by the batch norm.
    pub(super) kernels: Vec<[f32; 9]>,
    /// Per channel, the folded batch norm's shift.
    pub(super) bias: Vec<f32>,
}

impl Depthwise {
    /// Channels in and out.
    pub(super) fn channels(&self) -> usize {
        self.kernels.len()
    }
}

/// How many bands each `h`-row plane is cut into so that `channels * bands` pieces are
/// enough to share out: the smallest divisor of `h` that is.
fn bands_per_plane(channels: usize, h: usize) -> usize {
    (1..=h)
        .find(|&d| h.is_multiple_of(d) && channels * d >= MIN_TASKS)
        .unwrap_or(h.max(1))
}

/// `out = leaky(depthwise3x3(input) + bias)`, `input` and `out` `channels x h x w`.
pub(super) fn depthwise3x3_leaky(
    input: &[f32],
    h: usize,
    w: usize,
    layer: &Depthwise,
    out: &mut [f32],
) {
    let plane = h * w;
    let channels = layer.channels();
    assert_eq!(input.len(), channels * plane, "depthwise input");
    assert_eq!(out.len(), channels * plane, "depthwise output");
    if plane == 0 {
        return;
    }
    let bands = bands_per_plane(channels, h);
    let band_rows = h / bands;
    let kernel = Kernel::best();
    out.par_chunks_mut(band_rows * w)
        .enumerate()
        .for_each(|(t, out_band)| {
            let ch = t / bands;
            let src = &input[ch * plane..(ch + 1) * plane];
            let (k, bias) = (&layer.kernels[ch], layer.bias[ch]);
            let y0 = (t % bands) * band_rows;
            kernel.vectorize(|| depthwise_band(src, h, w, k, bias, y0, out_band));
        });
}

/// Rows `y0..` of one channel's depthwise output, `out_band` a whole number of rows. Always
/// inlined, so that it compiles with the features of the caller's context.
#[inline(always)]
fn depthwise_band(
    src: &[f32],
    h: usize,
    w: usize,
    k: &[f32; 9],
    bias: f32,
    y0: usize,
    out_band: &mut [f32],
) {
    for (dy, orow) in out_band.chunks_exact_mut(w).enumerate() {
        let y = y0 + dy;
        orow.fill(bias);
        for ky in 0..3 {
            // Source row y + ky - 1; rows outside the map are zero padding.
            let Some(sy) = (y + ky).checked_sub(1).filter(|&sy| sy < h) else {
                continue;
            };
            let irow = &src[sy * w..(sy + 1) * w];
            add_row_taps(orow, irow, [k[ky * 3], k[ky * 3 + 1], k[ky * 3 + 2]]);
        }
        for v in orow.iter_mut() {
            *v = leaky(*v);
        }
    }
}

/// `orow[x] += k0 * irow[x - 1] + k1 * irow[x] + k2 * irow[x + 1]`, zero outside the row.
#[inline(always)]
fn add_row_taps(orow: &mut [f32], irow: &[f32], [k0, k1, k2]: [f32; 3]) {
    let w = orow.len();
    if w == 1 {
        orow[0] += k1 * irow[0];
        return;
    }
    // Interior without bounds checks (the zip ends them), then the two border pixels.
    for (((o, &l), &c), &r) in orow[1..w - 1]
        .iter_mut()
        .zip(irow)
        .zip(&irow[1..])
        .zip(&irow[2..])
    {
        *o += k0 * l + k1 * c + k2 * r;
    }
    orow[0] += k1 * irow[0] + k2 * irow[1];
    orow[w - 1] += k0 * irow[w - 2] + k1 * irow[w - 1];
}

/// 2x2 max-pool with stride 2: `input` `channels x h x w` (even sides) to
/// `channels x h/2 x w/2`.
pub(super) fn max_pool_2x2_stride2(input: &[f32], h: usize, w: usize, out: &mut [f32]) {
    let (oh, ow) = (h / 2, w / 2);
    assert!(
        h.is_multiple_of(2) && w.is_multiple_of(2),
        "pooling a {h} x {w} map"
    );
    assert_eq!(out.len() * 4, input.len(), "pool output");
    if out.is_empty() {
        return;
    }
    out.par_chunks_mut(ow)
        .zip(input.par_chunks(2 * w))
        .with_min_len(oh.max(1))
        .for_each(|(orow, pair)| {
            let (r0, r1) = pair.split_at(w);
            for ((o, a), b) in orow
                .iter_mut()
                .zip(r0.chunks_exact(2))
                .zip(r1.chunks_exact(2))
            {
                *o = a[0].max(a[1]).max(b[0].max(b[1]));
            }
        });
}

/// 2x2 max-pool with stride 1, padded by one row at the bottom and one column at the right
/// with minus infinity, so the size stays `channels x h x w` (darknet's stride-1 pool).
pub(super) fn max_pool_2x2_stride1(input: &[f32], h: usize, w: usize, out: &mut [f32]) {
    let plane = h * w;
    assert_eq!(input.len(), out.len(), "pool output");
    if plane == 0 {
        return;
    }
    out.par_chunks_mut(plane)
        .zip(input.par_chunks(plane))
        .for_each(|(o, src)| {
            for y in 0..h {
                let r0 = &src[y * w..(y + 1) * w];
                // Below the last row is padding: pooling over the last row alone.
                let r1 = if y + 1 < h {
                    &src[(y + 1) * w..(y + 2) * w]
                } else {
                    r0
                };
                let orow = &mut o[y * w..(y + 1) * w];
                for x in 0..w {
                    let x1 = (x + 1).min(w - 1);
                    orow[x] = r0[x].max(r0[x1]).max(r1[x].max(r1[x1]));
                }
            }
        });
}

/// Nearest 2x upsampling: `input` `channels x h x w` to `channels x 2h x 2w`.
pub(super) fn upsample_nearest_2x(input: &[f32], h: usize, w: usize, out: &mut [f32]) {
    assert_eq!(out.len(), input.len() * 4, "upsampling output");
    if input.is_empty() {
        return;
    }
    out.par_chunks_mut(4 * w)
        .zip(input.par_chunks(w))
        .with_min_len(h.max(1))
        .for_each(|(opair, irow)| {
            let (top, bottom) = opair.split_at_mut(2 * w);
            for (o, &v) in top.chunks_exact_mut(2).zip(irow) {
                o.fill(v);
            }
            bottom.copy_from_slice(top);
        });
}

/// The input of a 3x3 convolution (zero padding 1) as a `(channels * 9) x (h * w)` matrix:
/// row `c * 9 + ky * 3 + kx` holds channel `c` shifted by `(ky - 1, kx - 1)`, matching the
/// row-major order of a `[out, channels, 3, 3]` weight.
pub(super) fn im2col_3x3(input: &[f32], h: usize, w: usize, out: &mut [f32]) {
    let plane = h * w;
    assert_eq!(out.len(), input.len() * 9, "im2col output");
    if plane == 0 {
        return;
    }
    out.par_chunks_mut(plane)
        .enumerate()
        .with_min_len(9)
        .for_each(|(row, dst)| {
            let (ch, ky, kx) = (row / 9, (row % 9) / 3, row % 3);
            let src = &input[ch * plane..(ch + 1) * plane];
            for (y, drow) in dst.chunks_exact_mut(w).enumerate() {
                drow.fill(0.0);
                let Some(sy) = (y + ky).checked_sub(1).filter(|&sy| sy < h) else {
                    continue;
                };
                let srow = &src[sy * w..(sy + 1) * w];
                // Destination x reads source x + kx - 1.
                match kx {
                    0 => drow[1..].copy_from_slice(&srow[..w - 1]),
                    1 => drow.copy_from_slice(srow),
                    _ => drow[..w - 1].copy_from_slice(&srow[1..]),
                }
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::test_rng::SplitMix64;

    #[test]
    fn depthwise_matches_the_definition_on_thin_maps() {
        let mut rng = SplitMix64::new(3);
        for &(channels, h, w) in &[(3, 1, 1), (2, 1, 5), (5, 4, 1), (3, 2, 2), (17, 6, 9)] {
            let layer = Depthwise {
                kernels: (0..channels)
                    .map(|_| {
                        let v = rng.uniform_vec(9, -1.0, 1.0);
                        std::array::from_fn(|i| v[i])
                    })
                    .collect(),
                bias: rng.uniform_vec(channels, -1.0, 1.0),
            };
            let input = rng.uniform_vec(channels * h * w, -1.0, 1.0);
            let mut out = vec![f32::NAN; input.len()];
            depthwise3x3_leaky(&input, h, w, &layer, &mut out);
            for c in 0..channels {
                for y in 0..h {
                    for x in 0..w {
                        let mut s = layer.bias[c];
                        for ky in 0..3 {
                            for kx in 0..3 {
                                let (sy, sx) = (y as isize + ky - 1, x as isize + kx - 1);
                                if sy >= 0 && sx >= 0 && (sy as usize) < h && (sx as usize) < w {
                                    s += layer.kernels[c][(ky * 3 + kx) as usize]
                                        * input[(c * h + sy as usize) * w + sx as usize];
                                }
                            }
                        }
                        let got = out[(c * h + y) * w + x];
                        assert!(
                            (got - leaky(s)).abs() < 1e-5,
                            "{channels}x{h}x{w} at {c},{y},{x}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_stride_one_pool_pads_with_minus_infinity() {
        // All negative: a zero padding would show up in the last row and column.
        let input = [-5.0, -1.0, -3.0, -4.0, -2.0, -6.0];
        let mut out = [0.0; 6];
        max_pool_2x2_stride1(&input, 2, 3, &mut out);
        assert_eq!(out, [-1.0, -1.0, -3.0, -2.0, -2.0, -6.0]);
        let mut halved = [0.0; 1];
        max_pool_2x2_stride2(&[-5.0, -1.0, -4.0, -2.0], 2, 2, &mut halved);
        assert_eq!(halved, [-1.0]);
    }

    #[test]
    fn upsampling_repeats_and_im2col_shifts() {
        let mut up = [0.0; 8];
        upsample_nearest_2x(&[1.0, 2.0], 1, 2, &mut up);
        assert_eq!(up, [1.0, 1.0, 2.0, 2.0, 1.0, 1.0, 2.0, 2.0]);
        // A 2x2 map: the (ky, kx) = (0, 0) row reads up and left.
        let mut cols = [0.0; 36];
        im2col_3x3(&[1.0, 2.0, 3.0, 4.0], 2, 2, &mut cols);
        assert_eq!(cols[..4], [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(cols[16..20], [1.0, 2.0, 3.0, 4.0]);
        assert_eq!(cols[32..], [4.0, 0.0, 0.0, 0.0]);
    }
}
