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
//! | `h52.reduce` | 1x1 conv 256 -> 64 + BN + leaky on `h26.pw`, then 2x nearest upsampling | stride 8 (optional) |
//! | concat with `b3.pw` (128, before its pool) | | 192 channels |
//! | `h52.dw`, `h52.pw` | 3x3 depthwise + BN + leaky, 1x1 192 -> 128 + BN + leaky | |
//! | `h52.out` | 1x1 conv 128 -> A(5+C), bias, linear | |
//!
//! Table I gives the backbone and the stride-32 head; the stride-16 head follows YOLOv3-tiny,
//! with its 3x3 convolution made depthwise-separable as well (at 26x26 a full 3x3 conv
//! 384 -> 256 would cost more than the rest of the network together). The stride-8 head is
//! ours, after YOLOv3-tiny-3l: gauges of 16-40 px in a wide view are 11-27 px at the input,
//! one or two cells of the stride-16 grid. A weight file has it or not (nine anchors or
//! six); without it the network is the paper's.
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

/// Channels of the stride-8 head's reducing 1x1 convolution (before upsampling).
pub const HEAD52_REDUCE: usize = 64;
/// Channels of the stride-8 head's depthwise-separable block.
pub const HEAD52_CONV: usize = 128;

/// Anchors per output scale.
pub const ANCHORS_PER_SCALE: usize = 3;
/// Strides of the output scales: the coarse (13x13 at 416), the fine (26x26) and, in a
/// network that has it, the finest (52x52).
pub const STRIDES: [usize; 3] = [32, 16, 8];
/// Output scales of the paper's network (no stride-8 head).
pub const PAPER_SCALES: usize = 2;

/// Output scales of a network with `anchors` anchors (three per scale), if it is one of
/// ours: the paper's two, or three with the stride-8 head.
pub fn scales_for_anchors(anchors: usize) -> Option<usize> {
    match anchors {
        n if n == ANCHORS_PER_SCALE * PAPER_SCALES => Some(PAPER_SCALES),
        n if n == ANCHORS_PER_SCALE * STRIDES.len() => Some(STRIDES.len()),
        _ => None,
    }
}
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

/// Names of every layer that has a batch norm, in forward order, for a network of `scales`
/// output scales.
pub fn normalised_layers(scales: usize) -> Vec<String> {
    let mut names = Vec::new();
    for i in 0..BACKBONE_CHANNELS.len() {
        names.push(format!("b{i}.dw"));
        names.push(format!("b{i}.pw"));
    }
    for name in ["h13.reduce", "h13.conv", "h26.reduce", "h26.dw", "h26.pw"] {
        names.push(name.to_string());
    }
    if scales > PAPER_SCALES {
        for name in ["h52.reduce", "h52.dw", "h52.pw"] {
            names.push(name.to_string());
        }
    }
    names
}

/// Multiply-accumulate operations of one forward pass at `width` x `height`, for reports.
pub fn macs(width: usize, height: usize, num_classes: usize, scales: usize) -> u64 {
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
    if scales > PAPER_SCALES {
        total += px26 * (HEAD26_CONV * HEAD52_REDUCE) as u64;
        let px52 = px26 * 4;
        let cat = (HEAD52_REDUCE + BACKBONE_CHANNELS[3]) as u64;
        total += px52 * cat * 9 + px52 * cat * HEAD52_CONV as u64 + px52 * HEAD52_CONV as u64 * out;
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn macs_at_416_are_those_of_a_small_network() {
        // The full YOLOv3-tiny costs about 2.8 G multiply-adds at 416; the depthwise version
        // must be a fraction of it.
        let m = macs(416, 416, 6, PAPER_SCALES);
        assert!(m > 300_000_000 && m < 900_000_000, "{m}");
        // The stride-8 head adds a sixth or so.
        let with = macs(416, 416, 6, 3);
        assert!(with > m + m / 10 && with < m + m / 4, "{m} -> {with}");
    }

    #[test]
    fn every_block_has_two_normalised_layers() {
        assert_eq!(normalised_layers(2).len(), 2 * BACKBONE_CHANNELS.len() + 5);
        assert_eq!(normalised_layers(3).len(), 2 * BACKBONE_CHANNELS.len() + 8);
        assert_eq!(head_channels(6), 33);
    }

    #[test]
    fn six_anchors_are_the_paper_s_two_scales_and_nine_add_the_stride_8_head() {
        assert_eq!(scales_for_anchors(6), Some(2));
        assert_eq!(scales_for_anchors(9), Some(3));
        assert_eq!(scales_for_anchors(3), None);
        assert_eq!(scales_for_anchors(12), None);
    }
}
