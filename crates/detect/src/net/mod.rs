//! The detector network's forward pass on the CPU, for inference.
//!
//! [`Network::from_weights`] checks every tensor of a [`DetectorWeights`] against the layer
//! table of [`crate::arch`] and folds each batch norm into its convolution
//! (`w' = w * gamma / sqrt(var + eps)`, `b' = beta - mean * gamma / sqrt(var + eps)`).
//! [`Network::forward`] then runs the layers on channel-major maps: the depthwise 3x3
//! convolutions as a direct row-wise kernel with the leaky ReLU fused in, every 1x1
//! convolution as one matrix product (weights `out x in` times the map `in x pixels`; in
//! blocks b0..b3 with the following max-pool done on the product's tiles while they are in
//! cache), the full 3x3 convolution of the coarse head as im2col and the same product, all in
//! safe Rust on rayon's threads, in buffers that the network keeps from call to call.
//!
//! [`Network::forward_reference`] is the same network written plainly from its definitions,
//! batch norm unfolded: the oracle the fast path is tested against.
//!
//! Conventions (PyTorch's, as the trainer's burn model): convolution weights
//! `[out, in / groups, kh, kw]`, 3x3 convolutions with zero padding 1 and stride 1, batch norm
//! `(x - mean) / sqrt(var + 1e-5) * gamma + beta`, leaky ReLU `max(x, 0.1 x)`, the stride-1
//! max-pool after `b5` padded at the bottom and right with minus infinity, nearest upsampling,
//! and the fine heads' concatenations with the upsampled channels first.

mod gemm;
mod kernels;
mod reference;

use std::collections::BTreeSet;
use std::sync::{Mutex, TryLockError};

use crate::arch::{
    ANCHORS_PER_SCALE, BACKBONE_CHANNELS, BN_EPSILON, HEAD13_CONV, HEAD13_REDUCE, HEAD26_CONV,
    HEAD26_REDUCE, HEAD52_CONV, HEAD52_REDUCE, INPUT_MULTIPLE, PAPER_SCALES, STRIDES,
    head_channels, scales_for_anchors,
};
use crate::error::DetectError;
use crate::letterbox::InputTensor;
use crate::weights::{DetectorWeights, WeightTensor};

use gemm::{Activation, NR, PackedWeights, gemm_bias_act, gemm_bias_leaky_pool2};
use kernels::{
    Depthwise, depthwise3x3_leaky, im2col_3x3, max_pool_2x2_stride1, max_pool_2x2_stride2,
    upsample_nearest_2x,
};

/// One output map of the network, channel-major: `values[(c * height + y) * width + x]`.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureMap {
    /// Channels: `3 * (5 + classes)` for a head output, anchor-major (anchor `a` owns
    /// channels `a * (5 + classes)..(a + 1) * (5 + classes)`).
    pub channels: usize,
    /// Rows (grid cells down).
    pub height: usize,
    /// Columns (grid cells across).
    pub width: usize,
    /// The values, `channels * height * width` of them.
    pub values: Vec<f32>,
}

impl FeatureMap {
    /// The value of `channel` at grid cell (`x`, `y`); panics outside the map.
    pub fn at(&self, channel: usize, y: usize, x: usize) -> f32 {
        assert!(
            channel < self.channels && y < self.height && x < self.width,
            "({channel}, {y}, {x}) outside a {} x {} x {} map",
            self.channels,
            self.height,
            self.width
        );
        self.values[(channel * self.height + y) * self.width + x]
    }
}

/// The raw outputs of the heads (no sigmoid or exponential applied), one map per output
/// scale in the order of [`STRIDES`]: the stride-32 output (`h13.out`, `input height / 32` x
/// `input width / 32` cells), the stride-16 one (`h26.out`) and, in a network that has it,
/// the stride-8 one (`h52.out`).
#[derive(Debug, Clone, PartialEq)]
pub struct HeadOutputs {
    /// The maps, coarsest first.
    pub maps: Vec<FeatureMap>,
}

/// A head on a finer grid than the map it starts from, folded: the stride-16 head on the
/// stride-32 map and the optional stride-8 head on the stride-16 one. The coarser map is
/// reduced, upsampled and joined (first) to a backbone block's output, then a
/// depthwise-separable block and the output layer.
#[derive(Debug, Clone)]
struct UpsampledHead {
    reduce: PackedWeights,
    dw: Depthwise,
    pw: PackedWeights,
    out: PackedWeights,
}

/// The buffers one [`UpsampledHead::run`] writes.
struct HeadBuffers<'a> {
    reduced: &'a mut Vec<f32>,
    dw: &'a mut Vec<f32>,
    pw: &'a mut Vec<f32>,
    packed: &'a mut Vec<[f32; NR]>,
}

impl UpsampledHead {
    /// Runs the head on `coarse` (`h x w` cells) into a `2h x 2w` output. `cat` holds the
    /// backbone block's output in its tail, after room for the upsampled channels; the
    /// block's pointwise output is left in `buffers.pw` (the next head starts from it).
    fn run(
        &self,
        coarse: &[f32],
        (h, w): (usize, usize),
        cat: &mut [f32],
        buffers: HeadBuffers<'_>,
    ) -> FeatureMap {
        let (n, n_fine) = (h * w, 4 * h * w);
        let reduced = slot(buffers.reduced, self.reduce.rows() * n);
        let leaky = Activation::Leaky;
        gemm_bias_act(&self.reduce, coarse, n, leaky, reduced, buffers.packed);
        upsample_nearest_2x(reduced, h, w, &mut cat[..self.reduce.rows() * n_fine]);
        let dw = slot(buffers.dw, cat.len());
        depthwise3x3_leaky(cat, 2 * h, 2 * w, &self.dw, dw);
        let pw = slot(buffers.pw, self.pw.rows() * n_fine);
        gemm_bias_act(&self.pw, dw, n_fine, leaky, pw, buffers.packed);
        let mut values = vec![0.0; self.out.rows() * n_fine];
        let linear = Activation::Linear;
        gemm_bias_act(&self.out, pw, n_fine, linear, &mut values, buffers.packed);
        FeatureMap {
            channels: self.out.rows(),
            height: 2 * h,
            width: 2 * w,
            values,
        }
    }
}

/// The network with its batch norms folded, ready to run.
pub struct Network {
    num_classes: usize,
    blocks: Vec<Block>,
    h13_reduce: PackedWeights,
    h13_conv: PackedWeights,
    h13_out: PackedWeights,
    h26: UpsampledHead,
    h52: Option<UpsampledHead>,
    /// Buffers for the intermediate maps, kept between calls of [`Network::forward`].
    workspace: Mutex<Workspace>,
}

impl Clone for Network {
    fn clone(&self) -> Self {
        Self {
            num_classes: self.num_classes,
            blocks: self.blocks.clone(),
            h13_reduce: self.h13_reduce.clone(),
            h13_conv: self.h13_conv.clone(),
            h13_out: self.h13_out.clone(),
            h26: self.h26.clone(),
            h52: self.h52.clone(),
            workspace: Mutex::default(),
        }
    }
}

impl std::fmt::Debug for Network {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Network")
            .field("num_classes", &self.num_classes)
            .finish_non_exhaustive()
    }
}

/// Buffers of [`Network::forward`], grown to the largest size asked and never shrunk, so a
/// second call at the same input size allocates nothing but its outputs.
#[derive(Default)]
struct Workspace {
    /// The current map (a pool's output).
    x: Vec<f32>,
    /// Depthwise outputs, then the coarse head's im2col matrix.
    dw: Vec<f32>,
    /// Pointwise outputs.
    pw: Vec<f32>,
    /// The fine head's concatenation.
    cat: Vec<f32>,
    /// The stride-8 head's concatenation.
    cat52: Vec<f32>,
    /// The output of `h13.reduce`.
    reduced: Vec<f32>,
    /// Packed columns of the matrix products.
    packed: Vec<[f32; NR]>,
}

/// The first `len` values of `buf`, growing it if needed.
fn slot(buf: &mut Vec<f32>, len: usize) -> &mut [f32] {
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
    &mut buf[..len]
}

/// A depthwise-separable backbone block.
#[derive(Debug, Clone)]
struct Block {
    dw: Depthwise,
    pw: PackedWeights,
}

impl Network {
    /// Folds the batch norms into the convolutions. Every tensor of the layer table must be
    /// there with its shape and finite values (variances not negative), and no other tensor
    /// may be; the error names the first tensor that is not right.
    pub fn from_weights(weights: &DetectorWeights) -> Result<Self, DetectError> {
        let layers = checked_layers(weights)?;
        let scales = layers
            .iter()
            .filter(|l| l.spec.name.ends_with(".out"))
            .count();
        let mut folded = layers.iter().map(fold);
        let mut next = || folded.next().expect("checked_layers follows layer_specs");

        let mut blocks = Vec::with_capacity(BACKBONE_CHANNELS.len());
        for _ in 0..BACKBONE_CHANNELS.len() {
            let dw = next().into_depthwise();
            let pw = next().into_matrix();
            blocks.push(Block { dw, pw });
        }
        Ok(Self {
            num_classes: weights.classes.len(),
            blocks,
            h13_reduce: next().into_matrix(),
            h13_conv: next().into_matrix(),
            h13_out: next().into_matrix(),
            h26: UpsampledHead {
                reduce: next().into_matrix(),
                dw: next().into_depthwise(),
                pw: next().into_matrix(),
                out: next().into_matrix(),
            },
            h52: (scales > PAPER_SCALES).then(|| UpsampledHead {
                reduce: next().into_matrix(),
                dw: next().into_depthwise(),
                pw: next().into_matrix(),
                out: next().into_matrix(),
            }),
            workspace: Mutex::default(),
        })
    }

    /// Output scales: 2 (the paper's heads) or 3 (with the stride-8 head).
    pub fn scales(&self) -> usize {
        if self.h52.is_some() {
            STRIDES.len()
        } else {
            PAPER_SCALES
        }
    }

    /// Classes the heads score (the weights' class list); head outputs have
    /// `3 * (5 + num_classes)` channels.
    pub fn num_classes(&self) -> usize {
        self.num_classes
    }

    /// The raw head outputs for `input` (`3 x H x W`, `H` and `W` positive multiples of 32).
    ///
    /// Intermediate maps live in buffers kept by the network and reused from call to call
    /// (a call made while another is running uses buffers of its own).
    ///
    /// Panics if the input does not have that shape: [`crate::letterbox::Letterbox`] makes
    /// only such inputs, so another is a bug of the caller.
    pub fn forward(&self, input: &InputTensor) -> HeadOutputs {
        if let Err(reason) = check_input(input) {
            panic!("{reason}");
        }
        match self.workspace.try_lock() {
            Ok(mut ws) => self.forward_in(input, &mut ws),
            // The buffers hold no invariant (every value is written before it is read), so
            // a panic in an earlier call leaves them usable.
            Err(TryLockError::Poisoned(poisoned)) => {
                self.forward_in(input, &mut poisoned.into_inner())
            }
            Err(TryLockError::WouldBlock) => self.forward_in(input, &mut Workspace::default()),
        }
    }

    /// [`Network::forward`] on a checked input, in the buffers of `ws`.
    fn forward_in(&self, input: &InputTensor, ws: &mut Workspace) -> HeadOutputs {
        let (mut h, mut w) = (input.height, input.width);
        // The live length of `ws.x`, the current map.
        let mut x_len = input.values.len();
        // The fine head's concatenation: upsampled h26.reduce first, then b4.pw's output.
        let cat_head = self.h26.reduce.rows();
        let cat52_head = self.h52.as_ref().map_or(0, |h52| h52.reduce.rows());
        let (mut h16, mut w16) = (0, 0);
        let (mut h8, mut w8) = (0, 0);

        for (i, block) in self.blocks.iter().enumerate() {
            let n = h * w;
            let src: &[f32] = if i == 0 {
                &input.values
            } else {
                &ws.x[..x_len]
            };
            let dw = slot(&mut ws.dw, src.len());
            depthwise3x3_leaky(src, h, w, &block.dw, dw);
            let c_out = block.pw.rows();
            if i == 3 && self.h52.is_some() {
                // b3.pw writes into the tail of the stride-8 head's concatenation; its pool
                // follows on its own.
                (h8, w8) = (h, w);
                let pw = &mut slot(&mut ws.cat52, (cat52_head + c_out) * n)[cat52_head * n..];
                gemm_bias_act(&block.pw, dw, n, Activation::Leaky, pw, &mut ws.packed);
                x_len = pw.len() / 4;
                max_pool_2x2_stride2(pw, h, w, slot(&mut ws.x, x_len));
                (h, w) = (h / 2, w / 2);
                continue;
            }
            if i < 4 {
                x_len = c_out * n / 4;
                gemm_bias_leaky_pool2(&block.pw, dw, h, w, slot(&mut ws.x, x_len));
                (h, w) = (h / 2, w / 2);
                continue;
            }
            let pw = if i == 4 {
                // b4.pw writes straight into the tail of the concatenation.
                (h16, w16) = (h, w);
                &mut slot(&mut ws.cat, (cat_head + c_out) * n)[cat_head * n..]
            } else {
                slot(&mut ws.pw, c_out * n)
            };
            gemm_bias_act(&block.pw, dw, n, Activation::Leaky, pw, &mut ws.packed);
            if i == 4 {
                x_len = pw.len() / 4;
                max_pool_2x2_stride2(pw, h, w, slot(&mut ws.x, x_len));
                (h, w) = (h / 2, w / 2);
            } else if i == 5 {
                x_len = pw.len();
                max_pool_2x2_stride1(pw, h, w, slot(&mut ws.x, x_len));
            } else {
                x_len = pw.len();
                std::mem::swap(&mut ws.x, &mut ws.pw);
            }
        }

        let n32 = h * w;
        let x = &ws.x[..x_len];
        let reduced = slot(&mut ws.reduced, self.h13_reduce.rows() * n32);
        gemm_bias_act(
            &self.h13_reduce,
            x,
            n32,
            Activation::Leaky,
            reduced,
            &mut ws.packed,
        );
        let columns = slot(&mut ws.dw, reduced.len() * 9);
        im2col_3x3(reduced, h, w, columns);
        let conv13 = slot(&mut ws.pw, self.h13_conv.rows() * n32);
        gemm_bias_act(
            &self.h13_conv,
            columns,
            n32,
            Activation::Leaky,
            conv13,
            &mut ws.packed,
        );
        let mut coarse = vec![0.0; self.h13_out.rows() * n32];
        let linear = Activation::Linear;
        gemm_bias_act(
            &self.h13_out,
            conv13,
            n32,
            linear,
            &mut coarse,
            &mut ws.packed,
        );

        let cat = &mut ws.cat[..(cat_head + self.blocks[4].pw.rows()) * h16 * w16];
        let reduced = &ws.reduced[..self.h13_reduce.rows() * n32];
        let fine = self.h26.run(
            reduced,
            (h, w),
            cat,
            HeadBuffers {
                reduced: &mut ws.x,
                dw: &mut ws.dw,
                pw: &mut ws.pw,
                packed: &mut ws.packed,
            },
        );
        let head = self.h13_out.rows();
        let mut maps = vec![
            FeatureMap {
                channels: head,
                height: h,
                width: w,
                values: coarse,
            },
            fine,
        ];
        if let Some(h52) = &self.h52 {
            let cat = &mut ws.cat52[..(cat52_head + self.blocks[3].pw.rows()) * h8 * w8];
            let pw26 = &ws.pw[..self.h26.pw.rows() * h16 * w16];
            maps.push(h52.run(
                pw26,
                (h16, w16),
                cat,
                HeadBuffers {
                    reduced: &mut ws.reduced,
                    dw: &mut ws.dw,
                    pw: &mut ws.x,
                    packed: &mut ws.packed,
                },
            ));
        }
        HeadOutputs { maps }
    }

    /// The same outputs computed plainly from the definitions, batch norm applied unfolded
    /// as `(x - mean) / sqrt(var + eps) * gamma + beta`: the test oracle of
    /// [`Network::forward`], slow. Checks the weights as [`Network::from_weights`] does, and
    /// the input's shape.
    pub fn forward_reference(
        weights: &DetectorWeights,
        input: &InputTensor,
    ) -> Result<HeadOutputs, DetectError> {
        reference::forward(weights, input)
    }
}

/// Why `input` is not `3 x H x W` with `H`, `W` positive multiples of [`INPUT_MULTIPLE`].
fn check_input(input: &InputTensor) -> Result<(), String> {
    let (w, h) = (input.width, input.height);
    if w == 0 || h == 0 || !w.is_multiple_of(INPUT_MULTIPLE) || !h.is_multiple_of(INPUT_MULTIPLE) {
        return Err(format!(
            "network input {w} x {h}: the sides must be positive multiples of {INPUT_MULTIPLE}"
        ));
    }
    if Some(input.values.len()) != w.checked_mul(h).and_then(|p| p.checked_mul(3)) {
        return Err(format!(
            "network input {w} x {h} has {} values, expected 3 x {w} x {h}",
            input.values.len()
        ));
    }
    Ok(())
}

/// One convolution of the layer table.
#[derive(Debug, Clone, PartialEq)]
struct LayerSpec {
    /// `b0.dw`, `h13.out`, ...
    name: String,
    /// Output channels.
    out: usize,
    /// Input channels per group.
    in_per_group: usize,
    /// Kernel side (1 or 3; 3 has padding 1).
    kernel: usize,
    /// Groups (the channels, for a depthwise convolution).
    groups: usize,
    /// Batch norm and leaky ReLU follow (no conv bias); otherwise a bias and nothing else.
    norm: bool,
}

/// The convolutions of [`crate::arch`]'s table for a network of `scales` output scales, in
/// forward order.
fn layer_specs(num_classes: usize, scales: usize) -> Vec<LayerSpec> {
    let conv = |name: String, out, in_per_group, kernel, groups, norm| LayerSpec {
        name,
        out,
        in_per_group,
        kernel,
        groups,
        norm,
    };
    let mut specs = Vec::new();
    let mut c_in = 3;
    for (i, &c_out) in BACKBONE_CHANNELS.iter().enumerate() {
        specs.push(conv(format!("b{i}.dw"), c_in, 1, 3, c_in, true));
        specs.push(conv(format!("b{i}.pw"), c_out, c_in, 1, 1, true));
        c_in = c_out;
    }
    let head = head_channels(num_classes);
    let cat = HEAD26_REDUCE + BACKBONE_CHANNELS[4];
    specs.extend([
        conv("h13.reduce".into(), HEAD13_REDUCE, c_in, 1, 1, true),
        conv("h13.conv".into(), HEAD13_CONV, HEAD13_REDUCE, 3, 1, true),
        conv("h13.out".into(), head, HEAD13_CONV, 1, 1, false),
        conv(
            "h26.reduce".into(),
            HEAD26_REDUCE,
            HEAD13_REDUCE,
            1,
            1,
            true,
        ),
        conv("h26.dw".into(), cat, 1, 3, cat, true),
        conv("h26.pw".into(), HEAD26_CONV, cat, 1, 1, true),
        conv("h26.out".into(), head, HEAD26_CONV, 1, 1, false),
    ]);
    if scales > PAPER_SCALES {
        let cat = HEAD52_REDUCE + BACKBONE_CHANNELS[3];
        specs.extend([
            conv("h52.reduce".into(), HEAD52_REDUCE, HEAD26_CONV, 1, 1, true),
            conv("h52.dw".into(), cat, 1, 3, cat, true),
            conv("h52.pw".into(), HEAD52_CONV, cat, 1, 1, true),
            conv("h52.out".into(), head, HEAD52_CONV, 1, 1, false),
        ]);
    }
    specs
}

/// A layer's tensors, checked against its spec.
#[derive(Debug)]
struct LayerTensors<'a> {
    spec: LayerSpec,
    weight: &'a WeightTensor,
    /// The convolution's bias (layers without batch norm).
    bias: Option<&'a WeightTensor>,
    /// Batch norm `[gamma, beta, mean, var]`.
    norm: Option<[&'a WeightTensor; 4]>,
}

/// Every layer's tensors in forward order, each checked for its shape and finite values;
/// an error names the first tensor that is missing, misshapen or unexpected.
fn checked_layers(weights: &DetectorWeights) -> Result<Vec<LayerTensors<'_>>, DetectError> {
    let bad = |reason: String| DetectError::BadWeights { reason };
    let Some(scales) = scales_for_anchors(weights.anchors_px.len()) else {
        return Err(bad(format!(
            "{} anchors, expected {} or {} ({ANCHORS_PER_SCALE} per output scale)",
            weights.anchors_px.len(),
            ANCHORS_PER_SCALE * PAPER_SCALES,
            ANCHORS_PER_SCALE * STRIDES.len()
        )));
    };
    let mut expected = BTreeSet::new();
    let mut layers = Vec::new();
    for spec in layer_specs(weights.classes.len(), scales) {
        let name = &spec.name;
        let shape = [spec.out, spec.in_per_group, spec.kernel, spec.kernel];
        let mut fetch = |suffix: &str, shape: &[usize]| {
            let full = format!("{name}.{suffix}");
            let t = weights.tensor_shaped(&full, shape)?;
            if let Some(i) = t.values.iter().position(|v| !v.is_finite()) {
                return Err(bad(format!(
                    "tensor {full} has the non-finite value {} at index {i}",
                    t.values[i]
                )));
            }
            expected.insert(full);
            Ok(t)
        };
        let weight = fetch("weight", &shape)?;
        let (bias, norm) = if spec.norm {
            let norm = [
                fetch("bn.gamma", &[spec.out])?,
                fetch("bn.beta", &[spec.out])?,
                fetch("bn.mean", &[spec.out])?,
                fetch("bn.var", &[spec.out])?,
            ];
            if let Some(i) = norm[3].values.iter().position(|&v| v < 0.0) {
                return Err(bad(format!(
                    "tensor {name}.bn.var has the negative variance {} at index {i}",
                    norm[3].values[i]
                )));
            }
            (None, Some(norm))
        } else {
            (Some(fetch("bias", &[spec.out])?), None)
        };
        layers.push(LayerTensors {
            spec,
            weight,
            bias,
            norm,
        });
    }
    if let Some(extra) = weights.tensors.keys().find(|k| !expected.contains(*k)) {
        let normalised = |layer: &str| expected.contains(&format!("{layer}.bn.gamma"));
        let why = if extra.strip_suffix(".bias").is_some_and(normalised) {
            " (layers with batch norm have no convolution bias)"
        } else {
            ""
        };
        return Err(bad(format!("unexpected tensor {extra}{why}")));
    }
    Ok(layers)
}

/// A convolution with its batch norm folded in: `weights` row-major
/// `[out][in_per_group * k * k]`, `bias` per output channel.
struct Folded {
    out: usize,
    weights: Vec<f32>,
    bias: Vec<f32>,
}

/// Folds a layer's batch norm (if any) into its weights and bias.
fn fold(layer: &LayerTensors<'_>) -> Folded {
    let out = layer.spec.out;
    let mut weights = layer.weight.values.clone();
    let bias = match (layer.norm, layer.bias) {
        (Some([gamma, beta, mean, var]), _) => {
            let per_out = weights.len() / out;
            let mut bias = Vec::with_capacity(out);
            for (o, row) in weights.chunks_exact_mut(per_out).enumerate() {
                let scale = f64::from(gamma.values[o])
                    / (f64::from(var.values[o]) + f64::from(BN_EPSILON)).sqrt();
                for v in row.iter_mut() {
                    *v = (f64::from(*v) * scale) as f32;
                }
                bias.push((f64::from(beta.values[o]) - f64::from(mean.values[o]) * scale) as f32);
            }
            bias
        }
        (None, Some(bias)) => bias.values.clone(),
        (None, None) => vec![0.0; out],
    };
    Folded { out, weights, bias }
}

impl Folded {
    /// A depthwise 3x3 layer.
    fn into_depthwise(self) -> Depthwise {
        let kernels = self
            .weights
            .chunks_exact(9)
            .map(|k| std::array::from_fn(|i| k[i]))
            .collect();
        Depthwise {
            kernels,
            bias: self.bias,
        }
    }

    /// A 1x1 (or im2col'd 3x3) layer as a packed matrix.
    fn into_matrix(self) -> PackedWeights {
        let depth = self.weights.len() / self.out;
        PackedWeights::new(self.out, depth, &self.weights, self.bias)
    }
}

/// A seeded generator for the tests.
#[cfg(test)]
pub(crate) mod test_rng {
    /// The crate's seeded generator, with float draws for test weights.
    pub(crate) struct SplitMix64(crate::baseline::SplitMix64);

    impl SplitMix64 {
        pub(crate) fn new(seed: u64) -> Self {
            Self(crate::baseline::SplitMix64::new(seed))
        }

        /// Uniform in `[lo, hi)`.
        pub(crate) fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
            lo + (hi - lo) * self.0.next_f32()
        }

        pub(crate) fn uniform_vec(&mut self, n: usize, lo: f32, hi: f32) -> Vec<f32> {
            (0..n).map(|_| self.uniform(lo, hi)).collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::test_rng::SplitMix64;
    use super::*;

    const CLASSES: usize = 6;

    /// Weights with He-uniform convolutions and batch norms near identity, so activations
    /// keep their scale through the network and the heads are not just their biases.
    fn random_weights(num_classes: usize, seed: u64) -> DetectorWeights {
        random_weights_with(num_classes, seed, PAPER_SCALES)
    }

    /// [`random_weights`] of a network with `scales` output scales.
    fn random_weights_with(num_classes: usize, seed: u64, scales: usize) -> DetectorWeights {
        let mut rng = SplitMix64::new(seed);
        let mut tensors = BTreeMap::new();
        for spec in layer_specs(num_classes, scales) {
            let fan_in = spec.in_per_group * spec.kernel * spec.kernel;
            let bound = (6.0 / fan_in as f32).sqrt();
            let shape = vec![spec.out, spec.in_per_group, spec.kernel, spec.kernel];
            let n = shape.iter().product();
            let mut put = |suffix: &str, shape: Vec<usize>, values: Vec<f32>| {
                tensors.insert(
                    format!("{}.{suffix}", spec.name),
                    WeightTensor::new(shape, values),
                );
            };
            put("weight", shape, rng.uniform_vec(n, -bound, bound));
            let o = spec.out;
            if spec.norm {
                put("bn.gamma", vec![o], rng.uniform_vec(o, 0.8, 1.2));
                put("bn.beta", vec![o], rng.uniform_vec(o, -0.1, 0.1));
                put("bn.mean", vec![o], rng.uniform_vec(o, -0.1, 0.1));
                put("bn.var", vec![o], rng.uniform_vec(o, 0.5, 1.5));
            } else {
                put("bias", vec![o], rng.uniform_vec(o, -0.1, 0.1));
            }
        }
        DetectorWeights {
            classes: (0..num_classes).map(|i| format!("type{i}")).collect(),
            anchors_px: vec![[20.0, 20.0]; ANCHORS_PER_SCALE * scales],
            tensors,
            training: serde_json::Value::Null,
        }
    }

    fn random_input(width: usize, height: usize, seed: u64) -> InputTensor {
        InputTensor {
            width,
            height,
            values: SplitMix64::new(seed).uniform_vec(3 * width * height, 0.0, 1.0),
        }
    }

    /// Every value within `rel` of the oracle's, relative to the larger of the value and the
    /// map's RMS (a value near zero is the sum of terms of the map's size).
    fn assert_close(got: &FeatureMap, want: &FeatureMap, rel: f32, what: &str) {
        assert_eq!(
            (got.channels, got.height, got.width),
            (want.channels, want.height, want.width),
            "{what}: shape"
        );
        let rms =
            (want.values.iter().map(|v| v * v).sum::<f32>() / want.values.len() as f32).sqrt();
        assert!(rms > 0.05, "{what}: RMS {rms}, the test would be weak");
        for (i, (a, b)) in got.values.iter().zip(&want.values).enumerate() {
            assert!(
                (a - b).abs() <= rel * b.abs().max(rms),
                "{what} at {i}: {a} vs {b} (RMS {rms})"
            );
        }
    }

    #[test]
    fn the_fused_pass_matches_the_reference() {
        for scales in [PAPER_SCALES, STRIDES.len()] {
            let weights = random_weights_with(CLASSES, 1, scales);
            let net = Network::from_weights(&weights).unwrap();
            assert_eq!(net.num_classes(), CLASSES);
            assert_eq!(net.scales(), scales);
            // 96 x 64 and the smallest input, whose deepest maps are a single pixel.
            for (w, h) in [(96, 64), (32, 32)] {
                let input = random_input(w, h, 2);
                let fast = net.forward(&input);
                let slow = Network::forward_reference(&weights, &input).unwrap();
                assert_eq!(fast.maps.len(), scales);
                assert_eq!(slow.maps.len(), scales);
                for (s, (a, b)) in fast.maps.iter().zip(&slow.maps).enumerate() {
                    assert_close(a, b, 1e-3, &format!("{w}x{h} scale {s}"));
                    assert_eq!((a.height, a.width), (h / STRIDES[s], w / STRIDES[s]));
                }
            }
        }
    }

    #[test]
    fn the_stride_8_head_leaves_the_paper_s_heads_as_they_were() {
        let with = random_weights_with(CLASSES, 7, STRIDES.len());
        let mut without = with.clone();
        without
            .anchors_px
            .truncate(ANCHORS_PER_SCALE * PAPER_SCALES);
        without.tensors.retain(|name, _| !name.starts_with("h52."));
        let input = random_input(96, 64, 3);
        let a = Network::from_weights(&with).unwrap().forward(&input);
        let b = Network::from_weights(&without).unwrap().forward(&input);
        assert_eq!(a.maps[..PAPER_SCALES], b.maps[..]);
    }

    #[test]
    fn buffers_are_reused_and_calls_may_overlap() {
        let (big, small) = (random_input(96, 64, 1), random_input(32, 64, 2));
        let net = Network::from_weights(&random_weights_with(CLASSES, 4, STRIDES.len())).unwrap();
        let big_out = net.forward(&big);
        let small_out = net.forward(&small);
        // Buffers longer than the maps in them, then shorter ones grown.
        assert_eq!(net.forward(&big), big_out);
        std::thread::scope(|s| {
            let a = s.spawn(|| net.forward(&small));
            let b = s.spawn(|| net.forward(&big));
            assert_eq!(a.join().unwrap(), small_out);
            assert_eq!(b.join().unwrap(), big_out);
        });
        assert_eq!(net.clone().forward(&small), small_out);
    }

    #[test]
    fn output_shapes_at_416_by_256() {
        let net = Network::from_weights(&random_weights_with(CLASSES, 5, 3)).unwrap();
        let out = net.forward(&random_input(416, 256, 6));
        let shape = |m: &FeatureMap| (m.channels, m.height, m.width);
        assert_eq!(shape(&out.maps[0]), (33, 8, 13));
        assert_eq!(shape(&out.maps[1]), (33, 16, 26));
        assert_eq!(shape(&out.maps[2]), (33, 32, 52));
        assert_eq!(out.maps[0].values.len(), 33 * 8 * 13);
        assert!(
            out.maps
                .iter()
                .all(|m| m.values.iter().all(|v| v.is_finite()))
        );
    }

    #[test]
    fn a_bad_tensor_is_named() {
        let good = random_weights(CLASSES, 9);
        let input = random_input(32, 32, 1);
        let expect_error = |weights: &DetectorWeights, needle: &str| {
            for result in [
                Network::from_weights(weights).map(|_| ()),
                Network::forward_reference(weights, &input).map(|_| ()),
            ] {
                let Err(e) = result else {
                    panic!("weights with a bad {needle} accepted");
                };
                assert!(
                    matches!(e, DetectError::BadWeights { .. }) && e.to_string().contains(needle),
                    "{e}"
                );
            }
        };

        let mut missing = good.clone();
        missing.tensors.remove("h26.dw.bn.var");
        expect_error(&missing, "h26.dw.bn.var");

        let mut misshapen = good.clone();
        misshapen.tensors.insert(
            "b3.pw.weight".into(),
            WeightTensor::new(vec![128, 64], vec![0.0; 128 * 64]),
        );
        expect_error(&misshapen, "b3.pw.weight");

        // A class list that does not match the heads: the output weight is misshapen.
        let mut fewer_classes = good.clone();
        fewer_classes.classes.pop();
        expect_error(&fewer_classes, "h13.out.weight");

        let mut biased = good.clone();
        biased.tensors.insert(
            "b0.dw.bias".into(),
            WeightTensor::new(vec![3], vec![0.0; 3]),
        );
        expect_error(&biased, "b0.dw.bias");

        let mut not_finite = good.clone();
        if let Some(t) = not_finite.tensors.get_mut("h13.conv.weight") {
            t.values[17] = f32::NAN;
        }
        expect_error(&not_finite, "h13.conv.weight");

        let mut negative = good.clone();
        if let Some(t) = negative.tensors.get_mut("b2.pw.bn.var") {
            t.values[0] = -1.0;
        }
        expect_error(&negative, "b2.pw.bn.var");

        // Nine anchors ask for the stride-8 head, which these weights lack.
        let mut more_anchors = good.clone();
        more_anchors.anchors_px = vec![[20.0, 20.0]; 9];
        expect_error(&more_anchors, "h52.reduce.weight");

        // The stride-8 head's tensors with six anchors are not expected.
        let mut stray = good;
        let finest = random_weights_with(CLASSES, 9, 3);
        stray.tensors.extend(
            finest
                .tensors
                .into_iter()
                .filter(|(name, _)| name.starts_with("h52.")),
        );
        expect_error(&stray, "unexpected tensor h52.");

        let mut odd_anchors = random_weights(CLASSES, 9);
        odd_anchors.anchors_px.pop();
        expect_error(&odd_anchors, "5 anchors");
    }

    #[test]
    fn the_table_has_arch_s_normalised_layers() {
        for scales in [PAPER_SCALES, STRIDES.len()] {
            let normalised: Vec<String> = layer_specs(CLASSES, scales)
                .into_iter()
                .filter(|s| s.norm)
                .map(|s| s.name)
                .collect();
            assert_eq!(normalised, crate::arch::normalised_layers(scales));
        }
    }

    #[test]
    fn a_bad_input_is_refused_by_the_reference() {
        let weights = random_weights(CLASSES, 3);
        let mut input = random_input(32, 32, 1);
        input.width = 48;
        assert!(matches!(
            Network::forward_reference(&weights, &input),
            Err(DetectError::BadInput { .. })
        ));
    }

    /// Run with `cargo test --release -p gaugebot-detect --lib net -- --ignored --nocapture`.
    #[test]
    #[ignore = "timing, meaningful in release builds only"]
    fn time_forward_at_416_by_256() {
        let net = Network::from_weights(&random_weights(CLASSES, 5)).unwrap();
        let input = random_input(416, 256, 6);
        let _ = net.forward(&input);
        let runs = 20;
        let mut times = Vec::new();
        for _ in 0..runs {
            let start = std::time::Instant::now();
            std::hint::black_box(net.forward(std::hint::black_box(&input)));
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
        times.sort_by(f64::total_cmp);
        let macs = crate::arch::macs(416, 256, CLASSES, PAPER_SCALES) as f64;
        println!(
            "forward 416x256 on {} threads: median {:.2} ms, min {:.2} ms, max {:.2} ms ({:.1} GMAC/s at the median)",
            rayon::current_num_threads(),
            times[runs / 2],
            times[0],
            times[runs - 1],
            macs / times[runs / 2] / 1e6
        );
    }
}
