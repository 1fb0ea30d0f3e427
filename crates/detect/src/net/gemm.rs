//! The matrix product behind every 1x1 convolution (and the im2col'd 3x3 one):
//! `out = act(W x + bias)` with `W` a `rows x depth` weight matrix, `x` a `depth x cols`
//! activation (channels x pixels, as the maps are stored) and `out` `rows x cols`.
//!
//! Safe Rust in the BLIS layout: `W` is packed once at load time into groups of [`MR`] rows
//! interleaved by depth, `x` is packed per call into panels of [`NR`] columns, and a register
//! tile of `MR x NR` accumulators runs over a depth block of [`KC`] with fixed-size arrays that
//! LLVM keeps in vector registers. Threads (rayon) take tiles of `out` (blocks of columns, and
//! of rows too when the columns are few), each tile its own segment of every row it covers.
//!
//! The register tile runs in one of two kernels, chosen once at run time ([`Kernel::best`]):
//! on a CPU with AVX2 and FMA (detected by `pulp`, which then runs the tile with those
//! features enabled, so the same safe loops compile to 8-lane fused multiply-adds) a `6 x 16`
//! tile; elsewhere two `6 x 8` half tiles in the build's baseline SIMD (SSE2 on x86-64).

use std::cell::RefCell;

use rayon::prelude::*;

use crate::arch::LEAKY_SLOPE;

/// Rows of the register tile: six rows of two AVX vectors are twelve accumulators, with
/// the panel row and a broadcast weight 15 of the 16 registers, and enough independent
/// fused multiply-adds to hide their latency, which the eight of a 4-row tile did not
/// (`RAYON_NUM_THREADS=1 gaugebot detect --input 640` on 180 wide frames: 5.5 -> 4.7 s of
/// CPU time, decoding included).
pub(super) const MR: usize = 6;
/// Columns of a packed panel and of the wide register tile: two AVX vectors, so that
/// `MR x NR` accumulators and a panel row fill the 16 vector registers without spilling.
pub(super) const NR: usize = 16;
/// Columns of the baseline kernel's half tile: two SSE vectors.
const HALF: usize = NR / 2;
/// Depth block: an `MR x KC` weight slab (6 KiB) and a `KC x NR` activation panel (8 or
/// 16 KiB) sit in L1 while a register tile accumulates.
const KC: usize = 256;
/// Columns of a tile: its packed columns of a depth block (`KC x NC` values, 256 KiB) stay in
/// L2 while its row groups pass over them.
const NC: usize = 256;
/// Tiles wanted per thread: a few, so that a core slowed by other work is compensated.
const TASKS_PER_THREAD: usize = 4;

/// What follows the product and the bias.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Activation {
    /// Nothing (the output layers).
    Linear,
    /// Leaky ReLU with [`LEAKY_SLOPE`].
    Leaky,
}

/// Which register-tile kernel runs.
#[derive(Debug, Clone, Copy)]
pub(super) enum Kernel {
    /// Two `MR x 8` half tiles in the build's baseline SIMD.
    Baseline,
    /// One `MR x 16` tile with AVX2 and FMA enabled (x86-64 CPUs that have them).
    #[cfg(target_arch = "x86_64")]
    Avx2Fma(pulp::x86::V3),
}

impl Kernel {
    /// The fastest kernel this CPU runs, detected once.
    pub(super) fn best() -> Kernel {
        static BEST: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();
        *BEST.get_or_init(|| {
            #[cfg(target_arch = "x86_64")]
            if let Some(v3) = pulp::x86::V3::try_new() {
                return Kernel::Avx2Fma(v3);
            }
            Kernel::Baseline
        })
    }

    /// Runs `f` with this kernel's instruction set enabled: loops inlined into `f` (with
    /// no closure of their own) compile to 8-lane AVX2 where the CPU has it.
    #[inline(always)]
    pub(super) fn vectorize<R>(self, f: impl FnOnce() -> R) -> R {
        match self {
            Kernel::Baseline => f(),
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2Fma(v3) => v3.vectorize(f),
        }
    }

    /// [`compute_tile`] with this kernel.
    #[allow(clippy::too_many_arguments)]
    fn run(
        self,
        w: &PackedWeights,
        first_group: usize,
        source: Columns<'_>,
        cols: usize,
        col0: usize,
        rows: &mut [&mut [f32]],
        act: Activation,
    ) {
        // The scratch panels leave the thread-local cell for the call, so that the tile
        // (inlined into the feature-enabled closure) has no closure of its own.
        let mut scratch = TILE_PANELS.with_borrow_mut(std::mem::take);
        match self {
            Kernel::Baseline => {
                compute_tile::<false>(w, first_group, source, cols, col0, rows, act, &mut scratch)
            }
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2Fma(v3) => v3.vectorize(|| {
                compute_tile::<true>(w, first_group, source, cols, col0, rows, act, &mut scratch)
            }),
        }
        TILE_PANELS.with_borrow_mut(|cell| *cell = scratch);
    }
}

/// A weight matrix packed for [`gemm_bias_act`], with its bias.
#[derive(Debug, Clone)]
pub(super) struct PackedWeights {
    rows: usize,
    depth: usize,
    /// `rows.div_ceil(MR)` groups of `depth` entries: entry `k` of group `g` holds
    /// `W[g * MR + i][k]` for `i` in `0..MR`, zero past the last row.
    groups: Vec<[f32; MR]>,
    bias: Vec<f32>,
}

impl PackedWeights {
    /// Packs the row-major `rows x depth` matrix `weights`.
    pub(super) fn new(rows: usize, depth: usize, weights: &[f32], bias: Vec<f32>) -> Self {
        assert_eq!(
            weights.len(),
            rows * depth,
            "weights of a {rows} x {depth} matrix"
        );
        assert_eq!(bias.len(), rows, "bias of a {rows}-row matrix");
        let mut groups = vec![[0.0; MR]; rows.div_ceil(MR) * depth];
        for (r, row) in weights.chunks_exact(depth.max(1)).enumerate() {
            let group = &mut groups[(r / MR) * depth..(r / MR + 1) * depth];
            for (entry, &v) in group.iter_mut().zip(row) {
                entry[r % MR] = v;
            }
        }
        Self {
            rows,
            depth,
            groups,
            bias,
        }
    }

    /// Output rows (channels).
    pub(super) fn rows(&self) -> usize {
        self.rows
    }
}

/// `out = act(W x + bias)`: `x` is `depth x cols` row-major, `out` is `W.rows() x cols`
/// row-major. `packed_x` is scratch space, reused between calls.
pub(super) fn gemm_bias_act(
    w: &PackedWeights,
    x: &[f32],
    cols: usize,
    act: Activation,
    out: &mut [f32],
    packed_x: &mut Vec<[f32; NR]>,
) {
    gemm_bias_act_with(Kernel::best(), w, x, cols, act, out, packed_x);
}

/// [`gemm_bias_act`] with a given kernel.
fn gemm_bias_act_with(
    kernel: Kernel,
    w: &PackedWeights,
    x: &[f32],
    cols: usize,
    act: Activation,
    out: &mut [f32],
    packed_x: &mut Vec<[f32; NR]>,
) {
    let (rows, depth) = (w.rows, w.depth);
    assert_eq!(x.len(), depth * cols, "input of a {depth} x {cols} product");
    assert_eq!(
        out.len(),
        rows * cols,
        "output of a {rows} x {cols} product"
    );
    if rows == 0 || cols == 0 {
        return;
    }
    if depth == 0 {
        for (row, &b) in out.chunks_exact_mut(cols).zip(&w.bias) {
            row.fill(activate(b, act));
        }
        return;
    }

    // Tiles of NC columns; when there are too few of them for the threads, the rows are
    // split as well.
    let tasks = rayon::current_num_threads() * TASKS_PER_THREAD;
    let col_blocks = cols.div_ceil(NC);
    let groups = rows.div_ceil(MR);
    let block_rows = groups.div_ceil(tasks.div_ceil(col_blocks).min(groups)) * MR;
    let row_blocks = rows.div_ceil(block_rows);

    // Several row blocks read the same columns: pack them once for all. A single row block
    // packs its columns itself, a depth block at a time, while they are in cache.
    let source = if row_blocks > 1 {
        pack_columns(x, depth, cols, packed_x);
        Columns::Packed(&packed_x[..])
    } else {
        Columns::Raw(x)
    };

    let mut tiles: Vec<TileTask<'_>> = (0..row_blocks * col_blocks)
        .map(|t| TileTask {
            first_group: (t / col_blocks) * block_rows / MR,
            col0: (t % col_blocks) * NC,
            rows: Vec::with_capacity(block_rows),
        })
        .collect();
    for (r, row) in out.chunks_exact_mut(cols).enumerate() {
        let mut rest = row;
        for tile in &mut tiles[(r / block_rows) * col_blocks..][..col_blocks] {
            let (segment, tail) = rest.split_at_mut(NC.min(rest.len()));
            tile.rows.push(segment);
            rest = tail;
        }
    }
    tiles.into_par_iter().for_each(|mut tile| {
        kernel.run(
            w,
            tile.first_group,
            source,
            cols,
            tile.col0,
            &mut tile.rows,
            act,
        );
    });
}

/// `out = maxpool_2x2_stride2(leaky(W x + bias))` for `x` a `depth x (height * width)` map:
/// the product and the pool of the early blocks in one pass, so that their large
/// full-resolution outputs never leave the cache. `out` is
/// `W.rows() x (height / 2) x (width / 2)`; the sides must be even.
pub(super) fn gemm_bias_leaky_pool2(
    w: &PackedWeights,
    x: &[f32],
    height: usize,
    width: usize,
    out: &mut [f32],
) {
    gemm_bias_leaky_pool2_with(Kernel::best(), w, x, height, width, out);
}

/// [`gemm_bias_leaky_pool2`] with a given kernel.
fn gemm_bias_leaky_pool2_with(
    kernel: Kernel,
    w: &PackedWeights,
    x: &[f32],
    height: usize,
    width: usize,
    out: &mut [f32],
) {
    let (rows, depth) = (w.rows, w.depth);
    let (oh, ow) = (height / 2, width / 2);
    assert!(
        height.is_multiple_of(2) && width.is_multiple_of(2),
        "pooling a {height} x {width} map"
    );
    assert_eq!(
        x.len(),
        depth * height * width,
        "input of the pooled product"
    );
    assert_eq!(out.len(), rows * oh * ow, "output of the pooled product");
    if out.is_empty() {
        return;
    }
    // One task per output row: its two input rows, all channels.
    let mut tasks: Vec<Vec<&mut [f32]>> = (0..oh).map(|_| Vec::with_capacity(rows)).collect();
    for (i, segment) in out.chunks_exact_mut(ow).enumerate() {
        tasks[i % oh].push(segment);
    }
    let cols = 2 * width;
    tasks
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut pooled)| {
            TILE_OUT.with_borrow_mut(|buf| {
                if buf.len() < rows * cols {
                    buf.resize(rows * cols, 0.0);
                }
                let mut full: Vec<&mut [f32]> = buf[..rows * cols].chunks_exact_mut(cols).collect();
                let source = Columns::Raw(x);
                kernel.run(
                    w,
                    0,
                    source,
                    height * width,
                    y * cols,
                    &mut full,
                    Activation::Leaky,
                );
                for (two_rows, dst) in full.iter().zip(pooled.iter_mut()) {
                    let (top, bottom) = two_rows.split_at(width);
                    for ((o, a), b) in dst
                        .iter_mut()
                        .zip(top.chunks_exact(2))
                        .zip(bottom.chunks_exact(2))
                    {
                        *o = a[0].max(a[1]).max(b[0].max(b[1]));
                    }
                }
            });
        });
}

/// Where a tile's columns come from.
#[derive(Clone, Copy)]
enum Columns<'a> {
    /// Already packed by [`pack_columns`].
    Packed(&'a [[f32; NR]]),
    /// The plain `depth x cols` matrix, for the tile to pack.
    Raw(&'a [f32]),
}

/// Packs `x` (`depth x cols`) into `cols.div_ceil(NR)` panels of `depth` entries, entry `k` of
/// panel `p` holding `x[k][p * NR + j]` for `j` in `0..NR` (zero past the last column).
fn pack_columns(x: &[f32], depth: usize, cols: usize, packed: &mut Vec<[f32; NR]>) {
    let panels = cols.div_ceil(NR);
    packed.clear();
    packed.resize(panels * depth, [0.0; NR]);
    packed
        .par_chunks_mut(depth)
        .enumerate()
        .with_min_len(4)
        .for_each(|(p, panel)| {
            let c0 = p * NR;
            let width = NR.min(cols - c0);
            for (entry, row) in panel.iter_mut().zip(x.chunks_exact(cols)) {
                entry[..width].copy_from_slice(&row[c0..c0 + width]);
            }
        });
}

thread_local! {
    /// A tile's packed columns of one depth block, reused by the tiles a thread runs.
    static TILE_PANELS: RefCell<Vec<[f32; NR]>> = const { RefCell::new(Vec::new()) };
    /// A pooled product's full-resolution tile, reused likewise.
    static TILE_OUT: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// One tile of `out`: some row groups by up to `NC` columns.
struct TileTask<'a> {
    /// The weight group of the first row.
    first_group: usize,
    /// The first column.
    col0: usize,
    /// The tile's segment of each of its rows.
    rows: Vec<&'a mut [f32]>,
}

/// Computes `rows` (segments of `cols`-long output rows starting at column `col0`, the first
/// in weight group `first_group`) as `act(W x + bias)`, with the wide kernel or the two half
/// tiles. Always inlined, so that it compiles with the features of the caller's context.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn compute_tile<const WIDE: bool>(
    w: &PackedWeights,
    first_group: usize,
    source: Columns<'_>,
    cols: usize,
    col0: usize,
    rows: &mut [&mut [f32]],
    act: Activation,
    scratch: &mut Vec<[f32; NR]>,
) {
    let depth = w.depth;
    let ncols = rows.first().map_or(0, |r| r.len());
    let panels = ncols.div_ceil(NR);
    let nrows = rows.len();
    let groups = nrows.div_ceil(MR);
    {
        for k0 in (0..depth).step_by(KC) {
            let kc = KC.min(depth - k0);
            let (first, last) = (k0 == 0, k0 + kc == depth);
            if let Columns::Raw(x) = source {
                if scratch.len() < panels * kc {
                    scratch.resize(panels * kc, [0.0; NR]);
                }
                for (k, row) in x.chunks_exact(cols).skip(k0).take(kc).enumerate() {
                    let (full, rest) = row[col0..col0 + ncols].as_chunks::<NR>();
                    for (p, chunk) in full.iter().enumerate() {
                        scratch[p * kc + k] = *chunk;
                    }
                    if !rest.is_empty() {
                        // The last panel, zero past the last column.
                        let entry = &mut scratch[full.len() * kc + k];
                        *entry = [0.0; NR];
                        entry[..rest.len()].copy_from_slice(rest);
                    }
                }
            }
            for p in 0..panels {
                let b = match source {
                    Columns::Packed(packed) => {
                        let panel = col0 / NR + p;
                        &packed[panel * depth + k0..panel * depth + k0 + kc]
                    }
                    Columns::Raw(_) => &scratch[p * kc..(p + 1) * kc],
                };
                let (c0, nc) = (p * NR, NR.min(ncols - p * NR));
                for g in 0..groups {
                    let group = first_group + g;
                    let a = &w.groups[group * depth + k0..group * depth + k0 + kc];
                    let tile_rows = &mut rows[g * MR..nrows.min((g + 1) * MR)];
                    let mut acc = [[0.0; NR]; MR];
                    if first {
                        for (i, row) in acc.iter_mut().enumerate().take(tile_rows.len()) {
                            *row = [w.bias[group * MR + i]; NR];
                        }
                    } else {
                        for (row, seg) in acc.iter_mut().zip(tile_rows.iter()) {
                            copy_cols(row, &seg[c0..c0 + nc]);
                        }
                    }
                    acc = if WIDE {
                        kernel_fma(a, b, acc)
                    } else {
                        kernel_halves(a, b, acc)
                    };
                    if last && act == Activation::Leaky {
                        for row in &mut acc {
                            for v in row {
                                *v = leaky(*v);
                            }
                        }
                    }
                    for (row, seg) in acc.iter_mut().zip(tile_rows.iter_mut()) {
                        copy_cols(&mut seg[c0..c0 + nc], row);
                    }
                }
            }
        }
    }
}

/// Copies the first `min(a.len(), b.len())` values between a tile row and an output
/// segment, with a fixed-size copy (a few vector moves, not a `memcpy` call) for a full row.
#[inline(always)]
fn copy_cols(dst: &mut [f32], src: &[f32]) {
    if dst.len() == NR && src.len() == NR {
        dst[..NR].copy_from_slice(&src[..NR]);
    } else {
        let n = dst.len().min(src.len());
        dst[..n].copy_from_slice(&src[..n]);
    }
}

/// The register tile with fused multiply-adds: `c[i][j] + sum_k a[k][i] * b[k][j]`. Only
/// for a context with FMA enabled (elsewhere `mul_add` would be a library call).
#[inline(always)]
fn kernel_fma(a: &[[f32; MR]], b: &[[f32; NR]], mut c: [[f32; NR]; MR]) -> [[f32; NR]; MR] {
    for (av, bv) in a.iter().zip(b) {
        for i in 0..MR {
            for j in 0..NR {
                c[i][j] = av[i].mul_add(bv[j], c[i][j]);
            }
        }
    }
    c
}

/// The same tile as two `MR x 8` halves, each a full pass over the depth block, so that a
/// half's accumulators fit the 16 SSE registers.
#[inline(always)]
fn kernel_halves(a: &[[f32; MR]], b: &[[f32; NR]], c: [[f32; NR]; MR]) -> [[f32; NR]; MR] {
    let mut out = c;
    for half in 0..2 {
        let mut acc = [[0.0f32; HALF]; MR];
        for (row, full) in acc.iter_mut().zip(&c) {
            row.copy_from_slice(&full[half * HALF..(half + 1) * HALF]);
        }
        for (av, bv) in a.iter().zip(b) {
            let bh: &[f32; HALF] = bv[half * HALF..(half + 1) * HALF]
                .try_into()
                .expect("half a panel row");
            for i in 0..MR {
                for j in 0..HALF {
                    acc[i][j] += av[i] * bh[j];
                }
            }
        }
        for (full, row) in out.iter_mut().zip(&acc) {
            full[half * HALF..(half + 1) * HALF].copy_from_slice(row);
        }
    }
    out
}

/// The activation of one value.
#[inline(always)]
pub(super) fn activate(v: f32, act: Activation) -> f32 {
    match act {
        Activation::Linear => v,
        Activation::Leaky => leaky(v),
    }
}

/// Leaky ReLU.
#[inline(always)]
pub(super) fn leaky(v: f32) -> f32 {
    if v >= 0.0 { v } else { v * LEAKY_SLOPE }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::test_rng::SplitMix64;

    fn naive(
        rows: usize,
        depth: usize,
        cols: usize,
        w: &[f32],
        bias: &[f32],
        x: &[f32],
        act: Activation,
    ) -> Vec<f32> {
        let mut out = vec![0.0; rows * cols];
        for r in 0..rows {
            for c in 0..cols {
                let mut s = bias[r] as f64;
                for k in 0..depth {
                    s += w[r * depth + k] as f64 * x[k * cols + c] as f64;
                }
                out[r * cols + c] = activate(s as f32, act);
            }
        }
        out
    }

    /// Every kernel this CPU can run.
    fn kernels() -> Vec<Kernel> {
        let mut all = vec![Kernel::Baseline];
        if !matches!(Kernel::best(), Kernel::Baseline) {
            all.push(Kernel::best());
        }
        all
    }

    #[test]
    fn the_product_matches_the_definition_at_awkward_sizes() {
        for kernel in kernels() {
            product_matches_the_definition(kernel);
        }
    }

    fn product_matches_the_definition(kernel: Kernel) {
        let mut rng = SplitMix64::new(7);
        let mut scratch = Vec::new();
        // Rows and columns off the tile sizes, depth across a block boundary, more columns
        // than one column block, and the degenerate sizes.
        for &(rows, depth, cols) in &[
            (1, 1, 1),
            (3, 2, 5),
            (16, 3, 37),
            (33, 300, 13),
            (37, 513, 9),
            (8, 17, 200),
            (5, 0, 4),
            (0, 4, 4),
            (4, 4, 0),
        ] {
            let w = rng.uniform_vec(rows * depth, -1.0, 1.0);
            let bias = rng.uniform_vec(rows, -1.0, 1.0);
            let x = rng.uniform_vec(depth * cols, -1.0, 1.0);
            let packed = PackedWeights::new(rows, depth, &w, bias.clone());
            for act in [Activation::Linear, Activation::Leaky] {
                let mut out = vec![f32::NAN; rows * cols];
                gemm_bias_act_with(kernel, &packed, &x, cols, act, &mut out, &mut scratch);
                let want = naive(rows, depth, cols, &w, &bias, &x, act);
                for (i, (a, b)) in out.iter().zip(&want).enumerate() {
                    let tol = 1e-5 * (depth as f32).sqrt().max(1.0) * b.abs().max(1.0);
                    assert!(
                        (a - b).abs() <= tol,
                        "{kernel:?} {rows}x{depth}x{cols} {act:?} at {i}: {a} vs {b}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_pooled_product_is_the_product_then_the_pool() {
        for kernel in kernels() {
            pooled_product_is_the_product_then_the_pool(kernel);
        }
    }

    fn pooled_product_is_the_product_then_the_pool(kernel: Kernel) {
        let mut rng = SplitMix64::new(11);
        let mut scratch = Vec::new();
        for &(rows, depth, h, w) in &[
            (5, 3, 4, 6),
            (16, 17, 2, 2),
            (33, 300, 6, 10),
            (4, 1, 8, 34),
        ] {
            let weights = rng.uniform_vec(rows * depth, -1.0, 1.0);
            let bias = rng.uniform_vec(rows, -1.0, 1.0);
            let x = rng.uniform_vec(depth * h * w, -1.0, 1.0);
            let packed = PackedWeights::new(rows, depth, &weights, bias);
            let mut full = vec![0.0; rows * h * w];
            gemm_bias_act_with(
                kernel,
                &packed,
                &x,
                h * w,
                Activation::Leaky,
                &mut full,
                &mut scratch,
            );
            let mut pooled = vec![f32::NAN; rows * h * w / 4];
            gemm_bias_leaky_pool2_with(kernel, &packed, &x, h, w, &mut pooled);
            for r in 0..rows {
                for y in 0..h / 2 {
                    for c in 0..w / 2 {
                        let at = |dy: usize, dx: usize| full[(r * h + 2 * y + dy) * w + 2 * c + dx];
                        let want = at(0, 0).max(at(0, 1)).max(at(1, 0)).max(at(1, 1));
                        let got = pooled[(r * (h / 2) + y) * (w / 2) + c];
                        assert_eq!(
                            got, want,
                            "{kernel:?} {rows}x{depth} on {h}x{w} at {r},{y},{c}"
                        );
                    }
                }
            }
        }
    }
}
