//! The error type of this crate.

use std::path::PathBuf;

/// What can go wrong in detection.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    /// A file could not be read or written.
    #[error("cannot access {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The weight file is not usable.
    #[error("detector weights unusable: {reason}")]
    BadWeights {
        /// What is wrong.
        reason: String,
    },
    /// An image or an argument that cannot be used.
    #[error("bad input: {reason}")]
    BadInput {
        /// What is wrong.
        reason: String,
    },
}
