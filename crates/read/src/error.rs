//! The error type of this crate.

use std::path::PathBuf;

/// What can go wrong before a reading can even be attempted.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The image file could not be read from disk.
    #[error("cannot read {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The bytes are not a usable image.
    #[error("image unreadable: {reason}")]
    Decode {
        /// Which decode problem (empty file, unknown format, truncated JPEG, too large, ...).
        reason: String,
    },
    /// The gauge spec cannot be read with this method (e.g. its template photo is missing).
    #[error(transparent)]
    Gauge(#[from] gaugebot_gauge::GaugeError),
}
