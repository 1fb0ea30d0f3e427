//! The error type of this crate.

/// What can go wrong while simulating scenes and cameras.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// Encoding or decoding an image (e.g. the JPEG round trip of a capture) failed.
    #[error("image encoding failed: {message}")]
    Encode {
        /// The codec's message.
        message: String,
    },
    /// A camera-effects parameter is out of its valid range.
    #[error("sensor effects: {field}: {message}")]
    InvalidEffects {
        /// Name of the bad field of `SensorEffects`, e.g. `full_well_e`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// An image's pixel buffer does not match its width and height.
    #[error("image buffer holds {got} pixels, its size needs {expected}")]
    SizeMismatch {
        /// `width * height`.
        expected: usize,
        /// Pixels in the buffer.
        got: usize,
    },
    /// A gauge spec or face drawing failed.
    #[error(transparent)]
    Gauge(#[from] gaugebot_gauge::GaugeError),
    /// Writing a dataset failed.
    #[error("cannot write {path}")]
    Io {
        /// The file or folder.
        path: std::path::PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A request the generator cannot satisfy.
    #[error("{0}")]
    BadRequest(String),
}
