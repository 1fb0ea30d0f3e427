//! The network's shape: the seed paper's Table I (YOLOv3-tiny with depthwise-separable
//! convolutions) and the YOLOv3-tiny heads, as data that the trainer and the fused inference
//! path both follow, so the two cannot drift apart.
//!
//! Layout, input `3 x H x W` (RGB in 0..1, `H` and `W` multiples of 32):
//!
//! | name | layer | output |
//! |---|---|---|
//! | `b{i}.dw`, `b{i}.pw` for i in 0..7 | 3x3 depthwise conv + BN + leaky, 1x1 conv + BN + leaky | `BACKBONE_CHANNELS[i]` |
//! | max-pool after b0..b5 | 2x2; stride 2 after b0..b4, stride 1 after b5 (padded at the end) | |
//! | `h13.reduce` | 1x1 conv 1024 -> 256 + BN + leaky | stride 32 |
//! | `h13.conv` | 3x3 conv 256 -> 512 + BN + leaky | |
//! | `h13.out` | 1x1 conv 512 -> A(5+C), bias, linear | |
//! | `h26.reduce` | 1x1 conv 256 -> 128 + BN + leaky on `h13.reduce`, then 2x nearest upsampling | stride 16 |
//! | concat with `b4.pw` (256) | | 384 channels |
//! | `h26.dw`, `h26.pw` | 3x3 depthwise + BN + leaky, 1x1 384 -> 256 + BN + leaky | |
//! | `h26.out` | 1x1 conv 256 -> A(5+C), bias, linear | |
//!
//! Table I gives the backbone and the stride-32 head; the stride-16 head follows YOLOv3-tiny,
//! with its 3x3 convolution made depthwise-separable as well (at 26x26 a full 3x3 conv
//! 384 -> 256 would cost more than the rest of the network together).
//!
//! Weight tensors are named `<layer>.weight` (`[out, in / groups, k, k]`), `<layer>.bias`,
//! and for batch norm `<layer>.bn.gamma|beta|mean|var`.

/// Output channels of the seven depthwise-separable backbone blocks (Table I).
pub const BACKBONE_CHANNELS: [usize; 7] = [16, 32, 64, 128, 256, 512, 1024];

/// Channels of the stride-32 head's reducing 1x1 convolution.
pub const HEAD13_REDUCE: usize = 256;
/// Channels of the stride-32 head's 3x3 convolution.
pub const HEAD13_CONV: usize = 512;
/// Channels of the stride-16 head's reducing 1x1 convolution (before upsampling).
pub const HEAD26_REDUCE: usize = 128;
/// Channels of the stride-16 head's depthwise-separable block.
pub const HEAD26_CONV: usize = 256;

/// Anchors per output scale.
pub const ANCHORS_PER_SCALE: usize = 3;
/// Strides of the two output scales: the coarse (13x13 at 416) then the fine (26x26).
pub const STRIDES: [usize; 2] = [32, 16];
/// The input sides must be multiples of this.
pub const INPUT_MULTIPLE: usize = 32;

/// Negative slope of the leaky ReLU (darknet's 0.1).
pub const LEAKY_SLOPE: f32 = 0.1;
/// Batch norm's epsilon.
pub const BN_EPSILON: f32 = 1e-5;

/// Values per anchor in an output map: box (tx, ty, tw, th), objectness, class logits.
pub fn values_per_anchor(num_classes: usize) -> usize {
    5 + num_classes
}

/// Output channels of a head.
pub fn head_channels(num_classes: usize) -> usize {
    ANCHORS_PER_SCALE * values_per_anchor(num_classes)
}

/// Names of every layer that has a batch norm, in forward order.
pub fn normalised_layers() -> Vec<String> {
    let mut names = Vec::new();
    for i in 0..BACKBONE_CHANNELS.len() {
        names.push(format!("b{i}.dw"));
        names.push(format!("b{i}.pw"));
    }
    for name in ["h13.reduce", "h13.conv", "h26.reduce", "h26.dw", "h26.pw"] {
        names.push(name.to_string());
    }
    names
}

/// Multiply-accumulate operations of one forward pass at `width` x `height`, for reports.
pub fn macs(width: usize, height: usize, num_classes: usize) -> u64 {
    let mut total = 0u64;
    let mut c_in = 3usize;
    let (mut w, mut h) = (width, height);
    let mut b4 = 0;
    for (i, &c_out) in BACKBONE_CHANNELS.iter().enumerate() {
        let px = (w * h) as u64;
        total += px * (c_in as u64) * 9 + px * (c_in * c_out) as u64;
        if i == 4 {
            b4 = c_out;
        }
        if i < 5 {
            w /= 2;
            h /= 2;
        }
        c_in = c_out;
    }
    let px13 = (w * h) as u64;
    let out = head_channels(num_classes) as u64;
    total += px13 * (c_in * HEAD13_REDUCE) as u64;
    total += px13 * (HEAD13_REDUCE * HEAD13_CONV * 9) as u64;
    total += px13 * HEAD13_CONV as u64 * out;
    total += px13 * (HEAD13_REDUCE * HEAD26_REDUCE) as u64;
    let px26 = px13 * 4;
    let cat = (HEAD26_REDUCE + b4) as u64;
    total += px26 * cat * 9 + px26 * cat * HEAD26_CONV as u64 + px26 * HEAD26_CONV as u64 * out;
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn macs_at_416_are_those_of_a_small_network() {
        // The full YOLOv3-tiny costs about 2.8 G multiply-adds at 416; the depthwise version
        // must be a fraction of it.
        let m = macs(416, 416, 6);
        assert!(m > 300_000_000 && m < 900_000_000, "{m}");
    }

    #[test]
    fn every_block_has_two_normalised_layers() {
        assert_eq!(normalised_layers().len(), 2 * BACKBONE_CHANNELS.len() + 5);
        assert_eq!(head_channels(6), 33);
    }
}
