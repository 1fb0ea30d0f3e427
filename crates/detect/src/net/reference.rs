//! The plain forward pass, the test oracle of the fused one: each layer written out from its
//! definition (PyTorch's conventions), batch norm applied as a separate step, nothing folded
//! or fused, no threads.

use crate::arch::{BACKBONE_CHANNELS, BN_EPSILON, LEAKY_SLOPE};
use crate::error::DetectError;
use crate::letterbox::InputTensor;
use crate::weights::{DetectorWeights, WeightTensor};

use super::{FeatureMap, HeadOutputs, LayerTensors, check_input, checked_layers};

/// The whole network on `input`, see [`super::Network::forward_reference`].
pub(super) fn forward(
    weights: &DetectorWeights,
    input: &InputTensor,
) -> Result<HeadOutputs, DetectError> {
    check_input(input).map_err(|reason| DetectError::BadInput { reason })?;
    let layers = checked_layers(weights)?;
    let layer = |name: &str| -> &LayerTensors<'_> {
        layers
            .iter()
            .find(|l| l.spec.name == name)
            .expect("checked_layers has every layer of the table")
    };

    let mut x = FeatureMap {
        channels: 3,
        height: input.height,
        width: input.width,
        values: input.values.clone(),
    };
    let mut route = None;
    let mut route8 = None;
    for i in 0..BACKBONE_CHANNELS.len() {
        x = conv_layer(&x, layer(&format!("b{i}.dw")));
        x = conv_layer(&x, layer(&format!("b{i}.pw")));
        if i == 3 {
            route8 = Some(x.clone());
        }
        if i == 4 {
            route = Some(x.clone());
        }
        if i < 5 {
            x = max_pool_2x2(&x, 2, 0);
        } else if i == 5 {
            x = max_pool_2x2(&x, 1, 1);
        }
    }
    let route = route.expect("the backbone has a fifth block");

    let reduced = conv_layer(&x, layer("h13.reduce"));
    let coarse = conv_layer(&conv_layer(&reduced, layer("h13.conv")), layer("h13.out"));

    let up = upsample_nearest_2x(&conv_layer(&reduced, layer("h26.reduce")));
    let cat = concat(&up, &route);
    let pw26 = conv_layer(&conv_layer(&cat, layer("h26.dw")), layer("h26.pw"));
    let fine = conv_layer(&pw26, layer("h26.out"));
    let mut maps = vec![coarse, fine];
    if layers.iter().any(|l| l.spec.name == "h52.out") {
        let route8 = route8.expect("the backbone has a fourth block");
        let up = upsample_nearest_2x(&conv_layer(&pw26, layer("h52.reduce")));
        let cat = concat(&up, &route8);
        maps.push(conv_layer(
            &conv_layer(&conv_layer(&cat, layer("h52.dw")), layer("h52.pw")),
            layer("h52.out"),
        ));
    }
    Ok(HeadOutputs { maps })
}

/// A convolution with its bias, then its batch norm and leaky ReLU if it has one.
fn conv_layer(x: &FeatureMap, layer: &LayerTensors<'_>) -> FeatureMap {
    let groups = layer.spec.groups;
    let pad = layer.spec.kernel / 2;
    let mut y = conv2d(x, layer.weight, layer.bias, groups, pad);
    if let Some([gamma, beta, mean, var]) = layer.norm {
        batch_norm(&mut y, gamma, beta, mean, var);
        for v in &mut y.values {
            if *v < 0.0 {
                *v *= LEAKY_SLOPE;
            }
        }
    }
    y
}

/// A 2D convolution, stride 1, zero padding `pad`, weight `[out, in / groups, kh, kw]`.
fn conv2d(
    x: &FeatureMap,
    weight: &WeightTensor,
    bias: Option<&WeightTensor>,
    groups: usize,
    pad: usize,
) -> FeatureMap {
    let [c_out, c_in_group, kh, kw] = weight.shape[..] else {
        panic!("a convolution weight has four dimensions, checked at load");
    };
    let (h, w) = (x.height, x.width);
    let (oh, ow) = (h + 2 * pad + 1 - kh, w + 2 * pad + 1 - kw);
    let out_per_group = c_out / groups;
    let mut values = vec![0.0; c_out * oh * ow];
    for o in 0..c_out {
        let g = o / out_per_group;
        for oy in 0..oh {
            for ox in 0..ow {
                let mut s = bias.map_or(0.0, |b| b.values[o]);
                for ci in 0..c_in_group {
                    let c = g * c_in_group + ci;
                    for ky in 0..kh {
                        for kx in 0..kw {
                            let (iy, ix) = (oy + ky, ox + kx);
                            if iy < pad || ix < pad || iy - pad >= h || ix - pad >= w {
                                continue;
                            }
                            let v = x.values[(c * h + iy - pad) * w + ix - pad];
                            s += weight.values[((o * c_in_group + ci) * kh + ky) * kw + kx] * v;
                        }
                    }
                }
                values[(o * oh + oy) * ow + ox] = s;
            }
        }
    }
    FeatureMap {
        channels: c_out,
        height: oh,
        width: ow,
        values,
    }
}

/// Inference batch norm: `(x - mean) / sqrt(var + eps) * gamma + beta` per channel.
fn batch_norm(
    x: &mut FeatureMap,
    gamma: &WeightTensor,
    beta: &WeightTensor,
    mean: &WeightTensor,
    var: &WeightTensor,
) {
    let plane = x.height * x.width;
    for c in 0..x.channels {
        for v in &mut x.values[c * plane..(c + 1) * plane] {
            *v = (*v - mean.values[c]) / (var.values[c] + BN_EPSILON).sqrt() * gamma.values[c]
                + beta.values[c];
        }
    }
}

/// 2x2 max-pool with `stride`, padded by `pad_end` rows at the bottom and columns at the
/// right that count as minus infinity.
fn max_pool_2x2(x: &FeatureMap, stride: usize, pad_end: usize) -> FeatureMap {
    let (h, w) = (x.height, x.width);
    let (oh, ow) = (
        (h + pad_end - 2) / stride + 1,
        (w + pad_end - 2) / stride + 1,
    );
    let mut values = vec![0.0; x.channels * oh * ow];
    for c in 0..x.channels {
        for oy in 0..oh {
            for ox in 0..ow {
                let mut m = f32::NEG_INFINITY;
                for dy in 0..2 {
                    for dx in 0..2 {
                        let (iy, ix) = (oy * stride + dy, ox * stride + dx);
                        if iy < h && ix < w {
                            m = m.max(x.values[(c * h + iy) * w + ix]);
                        }
                    }
                }
                values[(c * oh + oy) * ow + ox] = m;
            }
        }
    }
    FeatureMap {
        channels: x.channels,
        height: oh,
        width: ow,
        values,
    }
}

/// Nearest-neighbour 2x upsampling.
fn upsample_nearest_2x(x: &FeatureMap) -> FeatureMap {
    let (oh, ow) = (2 * x.height, 2 * x.width);
    let mut values = vec![0.0; x.channels * oh * ow];
    for c in 0..x.channels {
        for oy in 0..oh {
            for ox in 0..ow {
                values[(c * oh + oy) * ow + ox] =
                    x.values[(c * x.height + oy / 2) * x.width + ox / 2];
            }
        }
    }
    FeatureMap {
        channels: x.channels,
        height: oh,
        width: ow,
        values,
    }
}

/// Channel concatenation, `a`'s channels first.
fn concat(a: &FeatureMap, b: &FeatureMap) -> FeatureMap {
    assert_eq!(
        (a.height, a.width),
        (b.height, b.width),
        "concatenated maps"
    );
    let mut values = a.values.clone();
    values.extend_from_slice(&b.values);
    FeatureMap {
        channels: a.channels + b.channels,
        height: a.height,
        width: a.width,
        values,
    }
}
