//! Finding gauges in wide camera views, for camera alignment: the seed paper's YOLOv3-tiny-dw
//! detector (Table I), run by a fused CPU inference path on weights trained here and
//! committed in the repo, with the paper's evaluation protocol and its classical baseline.
//!
//! - [`Detector`]: loads [`weights::DetectorWeights`], then [`Detector::detect`] per frame
//!   gives [`Detection`]s (box in image pixels, score, gauge type).
//! - [`arch`]: the network's layers as data, shared with the trainer.
//! - [`net`]: the fused forward pass (batch norm folded, direct depthwise kernels, 1x1
//!   convolutions as matrix products), with a plain version as its test oracle.
//! - [`boxes`] (IoU, non-maximum suppression), [`letterbox`], [`anchors`] (k-means on box
//!   sizes), [`eval`] (PASCAL VOC matching, ROC), [`baseline`] (HOG + linear SVM).
//!
//! This crate knows nothing of robots, networks, storage or the simulator.
//!
//! ```no_run
//! use gaugebot_detect::{Detector, DetectOptions};
//! let detector = Detector::load(std::path::Path::new("models/detector.gbdw"), DetectOptions::default()).unwrap();
//! let frame = image::open("wide.jpg").unwrap().to_rgb8();
//! for d in detector.detect(&frame) {
//!     println!("{} at {:?} ({:.2})", d.gauge_type, d.bbox_px.xywh(), d.score);
//! }
//! ```

pub mod anchors;
pub mod arch;
pub mod baseline;
pub mod boxes;
pub mod decode;
pub mod detector;
pub mod error;
pub mod eval;
pub mod letterbox;
pub mod net;
pub mod weights;

pub use detector::{
    DEFAULT_INPUT_LONG_SIDE_PX, DetectOptions, Detection, Detector, INPUT_SIDE_RANGE_PX,
};
pub use error::DetectError;
