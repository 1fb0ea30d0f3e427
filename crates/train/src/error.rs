//! The error type of this crate.

use std::path::PathBuf;

/// What can go wrong in training.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A file could not be read or written.
    #[error("cannot access {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A dataset that cannot be used.
    #[error("training data unusable: {reason}")]
    BadData {
        /// What is wrong.
        reason: String,
    },
    /// A configuration that cannot be used.
    #[error("bad training configuration: {reason}")]
    BadConfig {
        /// What is wrong.
        reason: String,
    },
    /// Weights that cannot be used.
    #[error(transparent)]
    Detect(#[from] gaugebot_detect::DetectError),
}
