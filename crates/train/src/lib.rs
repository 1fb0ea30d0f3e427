//! Training the gaugebot detector on simulator datasets, on the CPU.
//!
//! - [`model::YoloTinyDw`]: the network of `gaugebot_detect::arch` in burn (pure-Rust `flex`
//!   backend with autodiff), convertible to and from the detector's weight file.
//! - [`data`]: dataset folders in memory and their augmentation (crops at the inference
//!   scale, colour and white-balance shifts, noise, flips).
//! - [`loss`]: the YOLOv3 loss with anchors from dimension clusters.
//! - [`trainer::train`]: the loop, with checkpoints, a loss log and resumption.
//!
//! The runtime detector (`gaugebot-detect`) does not depend on this crate or on burn.

pub mod data;
pub mod error;
pub mod loss;
pub mod model;
pub mod trainer;

pub use error::TrainError;
pub use trainer::{TrainConfig, TrainProgress, train};
