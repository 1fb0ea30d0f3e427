//! The YOLOv3-tiny-dw network in burn, layer for layer as `gaugebot_detect::arch` describes,
//! and its conversion to and from the detector's weight file.

use burn::module::{Param, RunningState};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::TensorData;
use burn::tensor::activation::leaky_relu;
use gaugebot_detect::arch::{
    ANCHORS_PER_SCALE, BACKBONE_CHANNELS, BN_EPSILON, HEAD13_CONV, HEAD13_REDUCE, HEAD26_CONV,
    HEAD26_REDUCE, HEAD52_CONV, HEAD52_REDUCE, LEAKY_SLOPE, PAPER_SCALES, head_channels,
    values_per_anchor,
};
use gaugebot_detect::weights::{DetectorWeights, WeightTensor};

use crate::error::TrainError;

/// Initial objectness logit: ln(0.01 / 0.99).
const OBJECTNESS_PRIOR_LOGIT: f32 = -4.6;

/// A convolution followed by batch norm and a leaky ReLU.
#[derive(Module, Debug)]
pub struct ConvBn {
    conv: Conv2d,
    bn: BatchNorm,
}

impl ConvBn {
    fn new(c_in: usize, c_out: usize, kernel: usize, depthwise: bool, device: &Device) -> Self {
        let pad = kernel / 2;
        let conv = Conv2dConfig::new([c_in, c_out], [kernel, kernel])
            .with_groups(if depthwise { c_in } else { 1 })
            .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
            .with_bias(false)
            .init(device);
        let bn = BatchNormConfig::new(c_out)
            .with_epsilon(BN_EPSILON as f64)
            .with_momentum(0.03)
            .init(device);
        Self { conv, bn }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        leaky_relu(self.bn.forward(self.conv.forward(x)), LEAKY_SLOPE as f64)
    }
}

/// The optional stride-8 head (see `gaugebot_detect::arch`).
#[derive(Module, Debug)]
pub struct FinestHead {
    reduce: ConvBn,
    dw: ConvBn,
    pw: ConvBn,
    out: Conv2d,
}

/// The network. Outputs raw head maps `[batch, 3 (5 + C), H / s, W / s]` for s = 32 and 16,
/// and 8 with the stride-8 head.
#[derive(Module, Debug)]
pub struct YoloTinyDw {
    dw: Vec<ConvBn>,
    pw: Vec<ConvBn>,
    pool2: MaxPool2d,
    pool1: MaxPool2d,
    h13_reduce: ConvBn,
    h13_conv: ConvBn,
    h13_out: Conv2d,
    h26_reduce: ConvBn,
    h26_dw: ConvBn,
    h26_pw: ConvBn,
    h26_out: Conv2d,
    h52: Option<FinestHead>,
}

/// An output convolution, its objectness bias at a prior of about 1 % (as in RetinaNet and
/// YOLOv5): most cells hold no gauge, and a 50 % start drowns the first steps in false
/// positives.
fn output_layer(c_in: usize, num_classes: usize, device: &Device) -> Conv2d {
    let out = head_channels(num_classes);
    let mut conv = Conv2dConfig::new([c_in, out], [1, 1]).init(device);
    let mut bias = vec![0f32; out];
    for a in 0..ANCHORS_PER_SCALE {
        bias[a * values_per_anchor(num_classes) + 4] = OBJECTNESS_PRIOR_LOGIT;
    }
    conv.bias = Some(Param::from_tensor(Tensor::<1>::from_data(
        TensorData::new(bias, [out]),
        device,
    )));
    conv
}

impl FinestHead {
    fn new(num_classes: usize, device: &Device) -> Self {
        let cat = HEAD52_REDUCE + BACKBONE_CHANNELS[3];
        Self {
            reduce: ConvBn::new(HEAD26_CONV, HEAD52_REDUCE, 1, false, device),
            dw: ConvBn::new(cat, cat, 3, true, device),
            pw: ConvBn::new(cat, HEAD52_CONV, 1, false, device),
            out: output_layer(HEAD52_CONV, num_classes, device),
        }
    }
}

impl YoloTinyDw {
    /// A freshly initialised network for `num_classes` classes and `scales` output scales
    /// (2, the paper's, or 3 with the stride-8 head).
    pub fn new(num_classes: usize, scales: usize, device: &Device) -> Self {
        let mut dw = Vec::new();
        let mut pw = Vec::new();
        let mut c_in = 3;
        for &c_out in &BACKBONE_CHANNELS {
            dw.push(ConvBn::new(c_in, c_in, 3, true, device));
            pw.push(ConvBn::new(c_in, c_out, 1, false, device));
            c_in = c_out;
        }
        let b4 = BACKBONE_CHANNELS[4];
        let cat = HEAD26_REDUCE + b4;
        let out_layer = |c_in: usize| output_layer(c_in, num_classes, device);
        Self {
            dw,
            pw,
            pool2: MaxPool2dConfig::new([2, 2]).init(),
            // Stride 1, padded by one at the bottom and right (burn's `Same` for even kernels).
            pool1: MaxPool2dConfig::new([2, 2])
                .with_strides([1, 1])
                .with_padding(PaddingConfig2d::Same)
                .init(),
            h13_reduce: ConvBn::new(c_in, HEAD13_REDUCE, 1, false, device),
            h13_conv: ConvBn::new(HEAD13_REDUCE, HEAD13_CONV, 3, false, device),
            h13_out: out_layer(HEAD13_CONV),
            h26_reduce: ConvBn::new(HEAD13_REDUCE, HEAD26_REDUCE, 1, false, device),
            h26_dw: ConvBn::new(cat, cat, 3, true, device),
            h26_pw: ConvBn::new(cat, HEAD26_CONV, 1, false, device),
            h26_out: out_layer(HEAD26_CONV),
            h52: (scales > PAPER_SCALES).then(|| FinestHead::new(num_classes, device)),
        }
    }

    /// Output scales: 2, or 3 with the stride-8 head.
    pub fn scales(&self) -> usize {
        if self.h52.is_some() {
            PAPER_SCALES + 1
        } else {
            PAPER_SCALES
        }
    }

    /// This network with a freshly initialised stride-8 head added (kept if it has one).
    pub fn with_finest_head(mut self, num_classes: usize, device: &Device) -> Self {
        if self.h52.is_none() {
            self.h52 = Some(FinestHead::new(num_classes, device));
        }
        self
    }

    /// The head outputs, coarsest first: stride 32, stride 16, then stride 8 if the network
    /// has that head.
    pub fn forward(&self, x: Tensor<4>) -> Vec<Tensor<4>> {
        let mut x = x;
        let mut route26 = None;
        let mut route52 = None;
        for i in 0..BACKBONE_CHANNELS.len() {
            x = self.pw[i].forward(self.dw[i].forward(x));
            if i == 3 && self.h52.is_some() {
                route52 = Some(x.clone());
            }
            if i == 4 {
                route26 = Some(x.clone());
            }
            x = match i {
                0..=4 => self.pool2.forward(x),
                5 => self.pool1.forward(x),
                _ => x,
            };
        }
        let reduced = self.h13_reduce.forward(x);
        let coarse = self.h13_out.forward(self.h13_conv.forward(reduced.clone()));
        let up = upsample2(self.h26_reduce.forward(reduced));
        let cat = Tensor::cat(vec![up, route26.expect("block 4 ran")], 1);
        let pw26 = self.h26_pw.forward(self.h26_dw.forward(cat));
        let fine = self.h26_out.forward(pw26.clone());
        let mut maps = vec![coarse, fine];
        if let Some(h52) = &self.h52 {
            let up = upsample2(h52.reduce.forward(pw26));
            let cat = Tensor::cat(vec![up, route52.expect("block 3 ran")], 1);
            maps.push(h52.out.forward(h52.pw.forward(h52.dw.forward(cat))));
        }
        maps
    }

    /// The network for a type-head stage: everything frozen (batch norm on its running
    /// statistics) except the two output convolutions. Trained on the class term alone,
    /// only their class rows receive a gradient, so the boxes and objectness stay exactly
    /// as they were while the types are learnt.
    pub fn with_only_outputs_trainable(self) -> Self {
        let mut net = self.freeze();
        net.h13_out = net.h13_out.set_require_grad(true);
        net.h26_out = net.h26_out.set_require_grad(true);
        if let Some(h52) = net.h52.as_mut() {
            h52.out = h52.out.clone().set_require_grad(true);
        }
        net
    }

    /// The network for a stride-8 head stage: everything but that head frozen (batch norm on
    /// its running statistics), so the paper's two heads give exactly what they gave while
    /// the new one learns the small gauges. The head's own batch norms train.
    pub fn with_only_finest_head_trainable(self) -> Self {
        let Self {
            dw,
            pw,
            pool2,
            pool1,
            h13_reduce,
            h13_conv,
            h13_out,
            h26_reduce,
            h26_dw,
            h26_pw,
            h26_out,
            h52,
        } = self;
        Self {
            dw: dw.into_iter().map(|l| l.freeze()).collect(),
            pw: pw.into_iter().map(|l| l.freeze()).collect(),
            pool2,
            pool1,
            h13_reduce: h13_reduce.freeze(),
            h13_conv: h13_conv.freeze(),
            h13_out: h13_out.freeze(),
            h26_reduce: h26_reduce.freeze(),
            h26_dw: h26_dw.freeze(),
            h26_pw: h26_pw.freeze(),
            h26_out: h26_out.freeze(),
            h52,
        }
    }

    /// Every tensor, named as `gaugebot_detect::arch` says.
    pub fn to_weights(&self, classes: &[String], anchors_px: &[[f32; 2]]) -> DetectorWeights {
        let mut tensors = std::collections::BTreeMap::new();
        let mut put = |name: String, t: WeightTensor| {
            tensors.insert(name, t);
        };
        for (name, layer) in self.normalised() {
            put(
                format!("{name}.weight"),
                tensor_of(&layer.conv.weight.val()),
            );
            put(format!("{name}.bn.gamma"), tensor_of(&layer.bn.gamma.val()));
            put(format!("{name}.bn.beta"), tensor_of(&layer.bn.beta.val()));
            put(
                format!("{name}.bn.mean"),
                tensor_of(&layer.bn.running_mean.value()),
            );
            put(
                format!("{name}.bn.var"),
                tensor_of(&layer.bn.running_var.value()),
            );
        }
        let mut outputs = vec![("h13.out", &self.h13_out), ("h26.out", &self.h26_out)];
        if let Some(h52) = &self.h52 {
            outputs.push(("h52.out", &h52.out));
        }
        for (name, conv) in outputs {
            put(format!("{name}.weight"), tensor_of(&conv.weight.val()));
            let bias = conv.bias.as_ref().expect("output layers have a bias");
            put(format!("{name}.bias"), tensor_of(&bias.val()));
        }
        DetectorWeights {
            classes: classes.to_vec(),
            anchors_px: anchors_px.to_vec(),
            tensors,
            training: serde_json::Value::Null,
        }
    }

    /// A network holding `weights` (shapes checked against a fresh network; the number of
    /// anchors says whether it has the stride-8 head).
    pub fn from_weights(weights: &DetectorWeights, device: &Device) -> Result<Self, TrainError> {
        let scales = weights.scales().ok_or_else(|| {
            TrainError::Detect(gaugebot_detect::DetectError::BadWeights {
                reason: format!(
                    "{} anchors, expected 6 or 9 (three per output scale)",
                    weights.anchors_px.len()
                ),
            })
        })?;
        let mut net = Self::new(weights.classes.len(), scales, device);
        let load = |name: &str, like: &[usize]| -> Result<Tensor<1>, TrainError> {
            let t = weights.tensor_shaped(name, like)?;
            Ok(Tensor::<1>::from_data(
                TensorData::new(t.values.clone(), [t.values.len()]),
                device,
            ))
        };
        let names: Vec<String> = net.normalised().into_iter().map(|(n, _)| n).collect();
        for (name, layer) in names.iter().zip(net.normalised_mut()) {
            let shape = layer.conv.weight.val().dims().to_vec();
            let w = load(&format!("{name}.weight"), &shape)?;
            layer.conv.weight = Param::from_tensor(w.reshape(shape4(&shape)));
            let n = [shape[0]];
            layer.bn.gamma = Param::from_tensor(load(&format!("{name}.bn.gamma"), &n)?);
            layer.bn.beta = Param::from_tensor(load(&format!("{name}.bn.beta"), &n)?);
            layer.bn.running_mean = RunningState::new(load(&format!("{name}.bn.mean"), &n)?);
            layer.bn.running_var = RunningState::new(load(&format!("{name}.bn.var"), &n)?);
        }
        let mut outputs = vec![("h13.out", &mut net.h13_out), ("h26.out", &mut net.h26_out)];
        if let Some(h52) = net.h52.as_mut() {
            outputs.push(("h52.out", &mut h52.out));
        }
        for (name, conv) in outputs {
            let shape = conv.weight.val().dims().to_vec();
            let w = load(&format!("{name}.weight"), &shape)?;
            conv.weight = Param::from_tensor(w.reshape(shape4(&shape)));
            conv.bias = Some(Param::from_tensor(load(
                &format!("{name}.bias"),
                &[shape[0]],
            )?));
        }
        Ok(net)
    }

    fn normalised(&self) -> Vec<(String, &ConvBn)> {
        let mut out = Vec::new();
        for i in 0..self.dw.len() {
            out.push((format!("b{i}.dw"), &self.dw[i]));
            out.push((format!("b{i}.pw"), &self.pw[i]));
        }
        out.push(("h13.reduce".into(), &self.h13_reduce));
        out.push(("h13.conv".into(), &self.h13_conv));
        out.push(("h26.reduce".into(), &self.h26_reduce));
        out.push(("h26.dw".into(), &self.h26_dw));
        out.push(("h26.pw".into(), &self.h26_pw));
        if let Some(h52) = &self.h52 {
            out.push(("h52.reduce".into(), &h52.reduce));
            out.push(("h52.dw".into(), &h52.dw));
            out.push(("h52.pw".into(), &h52.pw));
        }
        out
    }

    fn normalised_mut(&mut self) -> Vec<&mut ConvBn> {
        let mut out = Vec::new();
        for (dw, pw) in self.dw.iter_mut().zip(self.pw.iter_mut()) {
            out.push(dw);
            out.push(pw);
        }
        out.push(&mut self.h13_reduce);
        out.push(&mut self.h13_conv);
        out.push(&mut self.h26_reduce);
        out.push(&mut self.h26_dw);
        out.push(&mut self.h26_pw);
        if let Some(h52) = self.h52.as_mut() {
            out.push(&mut h52.reduce);
            out.push(&mut h52.dw);
            out.push(&mut h52.pw);
        }
        out
    }
}

/// Nearest-neighbour 2x upsampling by repeating rows and columns.
fn upsample2(x: Tensor<4>) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    x.reshape([b, c, h, 1, w, 1])
        .repeat_dim(3, 2)
        .repeat_dim(5, 2)
        .reshape([b, c, 2 * h, 2 * w])
}

fn shape4(shape: &[usize]) -> [usize; 4] {
    [shape[0], shape[1], shape[2], shape[3]]
}

fn tensor_of<const D: usize>(t: &Tensor<D>) -> WeightTensor {
    let shape = t.dims().to_vec();
    let values = t
        .to_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("float tensors convert to f32");
    WeightTensor::new(shape, values)
}

#[cfg(test)]
mod tests {
    use super::*;
    use gaugebot_detect::letterbox::InputTensor;
    use gaugebot_detect::net::Network;

    fn classes() -> Vec<String> {
        ["gauge", "a", "b"].iter().map(|s| s.to_string()).collect()
    }

    /// Weights with non-trivial batch-norm statistics, so folding is exercised.
    fn trained_looking_weights(device: &Device) -> DetectorWeights {
        trained_looking_weights_with(device, PAPER_SCALES)
    }

    /// [`trained_looking_weights`] of a network with `scales` output scales.
    fn trained_looking_weights_with(device: &Device, scales: usize) -> DetectorWeights {
        let net = YoloTinyDw::new(3, scales, device);
        let mut w = net.to_weights(&classes(), &vec![[10.0, 10.0]; 3 * scales]);
        let mut state = 0x1234_5678_u64;
        let mut next = move || {
            state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
        };
        for (name, t) in w.tensors.iter_mut() {
            for v in t.values.iter_mut() {
                if name.ends_with(".bn.var") {
                    *v = 0.5 + next();
                } else if name.ends_with(".bn.mean") || name.ends_with(".bn.beta") {
                    *v = next() - 0.5;
                } else if name.ends_with(".bn.gamma") {
                    *v = 0.8 + 0.4 * next();
                }
            }
        }
        w
    }

    /// A fixed `1 x 3 x side x side` input.
    fn test_input(side: usize, device: &Device) -> Tensor<4> {
        let values: Vec<f32> = (0..3 * side * side)
            .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
            .collect();
        Tensor::<4>::from_data(TensorData::new(values, [1, 3, side, side]), device)
    }

    fn values_of_maps(maps: &[Tensor<4>]) -> Vec<Vec<f32>> {
        maps.iter().map(|m| tensor_of(m).values).collect()
    }

    #[test]
    fn a_type_head_step_moves_the_class_outputs_only() {
        use crate::data::LabelledBox;
        use crate::loss::{build_targets, scale_loss};
        use burn::optim::{AdamConfig, GradientsParams};
        use gaugebot_detect::arch::STRIDES;
        use gaugebot_detect::boxes::BoxPx;

        let device = Device::flex().autodiff();
        let w = trained_looking_weights(&device);
        let net = YoloTinyDw::from_weights(&w, &device)
            .unwrap()
            .with_only_outputs_trainable();
        let side = 64;
        let input = || test_input(side, &device);
        let maps = net.forward(input());
        let before = values_of_maps(&maps);
        let boxes = vec![vec![LabelledBox {
            bbox: BoxPx::from_center(30.0, 34.0, 20.0, 20.0),
            class: Some(2),
        }]];
        let raw: Vec<&[f32]> = before.iter().map(|r| r.as_slice()).collect();
        let sides = [
            (side / STRIDES[0], side / STRIDES[0]),
            (side / STRIDES[1], side / STRIDES[1]),
        ];
        let targets = build_targets(&boxes, &raw, &sides, &w.anchors_px, 3, [side, side]);
        let mut maps = maps.into_iter();
        let (coarse, fine) = (maps.next().unwrap(), maps.next().unwrap());
        let loss =
            scale_loss(coarse, &targets[0], 3).classes + scale_loss(fine, &targets[1], 3).classes;
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        let mut optimizer = AdamConfig::new().init();
        let net = optimizer.step(1e-2, net, grads);
        let after = values_of_maps(&net.forward(input()));
        let vpa = gaugebot_detect::arch::values_per_anchor(3);
        let mut class_moved = 0.0f32;
        for s in 0..2 {
            let cells = sides[s].0 * sides[s].1;
            for (i, (a, b)) in before[s].iter().zip(&after[s]).enumerate() {
                if (i / cells) % vpa < 5 {
                    assert_eq!(a, b, "scale {s}: box or objectness value {i} moved");
                } else {
                    class_moved = class_moved.max((a - b).abs());
                }
            }
        }
        assert!(
            class_moved > 1e-3,
            "the class outputs did not learn ({class_moved})"
        );
        // The frozen layers are untouched.
        let back = net.to_weights(&w.classes, &w.anchors_px);
        for (name, t) in &back.tensors {
            if !name.contains(".out.") {
                assert_eq!(t, &w.tensors[name], "{name} moved");
            }
        }
    }

    #[test]
    fn a_stride_8_head_step_leaves_the_paper_s_heads_alone() {
        use crate::data::LabelledBox;
        use crate::loss::{build_targets, scale_loss};
        use burn::optim::{AdamConfig, GradientsParams};
        use gaugebot_detect::arch::STRIDES;
        use gaugebot_detect::boxes::BoxPx;

        let device = Device::flex().autodiff();
        let w = trained_looking_weights(&device);
        let mut anchors = w.anchors_px.clone();
        anchors.extend([[18.0, 18.0], [12.0, 12.0], [8.0, 8.0]]);
        let net = YoloTinyDw::from_weights(&w, &device)
            .unwrap()
            .with_finest_head(3, &device)
            .with_only_finest_head_trainable();
        assert_eq!(net.scales(), 3);
        let side = 64;
        let input = || test_input(side, &device);
        let maps = net.forward(input());
        let before = values_of_maps(&maps);
        let boxes = vec![vec![LabelledBox {
            bbox: BoxPx::from_center(30.0, 34.0, 12.0, 12.0),
            class: Some(0),
        }]];
        let raw: Vec<&[f32]> = before.iter().map(|r| r.as_slice()).collect();
        let sides: Vec<(usize, usize)> = STRIDES.iter().map(|&s| (side / s, side / s)).collect();
        let targets = build_targets(&boxes, &raw, &sides, &anchors, 3, [side, side]);
        assert_eq!(targets[2].positives, 1);
        let finest = maps.into_iter().last().unwrap();
        let loss = scale_loss(finest, &targets[2], 3).total();
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        let mut optimizer = AdamConfig::new().init();
        let net = optimizer.step(1e-2, net, grads);
        let after = values_of_maps(&net.forward(input()));
        assert_eq!(after[..2], before[..2], "the paper's heads moved");
        let moved = before[2]
            .iter()
            .zip(&after[2])
            .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(moved > 1e-3, "the stride-8 head did not learn ({moved})");
        // Every tensor of the paper's network is untouched.
        let back = net.to_weights(&w.classes, &anchors);
        for (name, t) in &w.tensors {
            assert_eq!(&back.tensors[name], t, "{name} moved");
        }
        assert!(back.tensors.contains_key("h52.out.weight"));
    }

    #[test]
    fn weights_round_trip_through_the_burn_model() {
        let device = Device::flex();
        for scales in [2, 3] {
            let w = trained_looking_weights_with(&device, scales);
            let net = YoloTinyDw::from_weights(&w, &device).unwrap();
            assert_eq!(net.scales(), scales);
            let back = net.to_weights(&w.classes, &w.anchors_px);
            assert_eq!(back.tensors, w.tensors);
        }
    }

    #[test]
    fn fused_inference_matches_burn_on_the_same_weights() {
        let device = Device::flex();
        for scales in [2, 3] {
            fused_inference_matches_burn(&device, scales);
        }
    }

    fn fused_inference_matches_burn(device: &Device, scales: usize) {
        let w = trained_looking_weights_with(device, scales);
        let net = YoloTinyDw::from_weights(&w, device).unwrap();
        let (width, height) = (96, 64);
        let values: Vec<f32> = (0..3 * width * height)
            .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
            .collect();
        let input = Tensor::<4>::from_data(
            TensorData::new(values.clone(), [1, 3, height, width]),
            device,
        );
        let maps = net.forward(input);
        let fused = Network::from_weights(&w).unwrap().forward(&InputTensor {
            width,
            height,
            values,
        });
        assert_eq!(maps.len(), scales);
        assert_eq!(fused.maps.len(), scales);
        for (burn_map, ours) in maps.into_iter().zip(&fused.maps) {
            let dims = burn_map.dims();
            assert_eq!(
                [dims[1], dims[2], dims[3]],
                [ours.channels, ours.height, ours.width]
            );
            let theirs = tensor_of(&burn_map).values;
            let scale = theirs.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-3);
            for (a, b) in theirs.iter().zip(&ours.values) {
                assert!((a - b).abs() <= 1e-3 * scale, "{a} vs {b} (scale {scale})");
            }
        }
    }
}
