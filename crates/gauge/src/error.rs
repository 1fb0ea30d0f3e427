//! The error type of this crate.

use std::path::PathBuf;

/// What can go wrong with gauge specs and face drawing.
#[derive(Debug, thiserror::Error)]
pub enum GaugeError {
    /// A spec file could not be read.
    #[error("cannot read {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A spec is not valid TOML or has unknown or mistyped keys.
    #[error("{origin}: {message}")]
    Parse {
        /// File or name the text came from.
        origin: String,
        /// The parser's message, which names the key and line.
        message: String,
    },
    /// A spec parsed but a field's value is wrong.
    #[error("gauge {gauge:?}: {field}: {message}")]
    Invalid {
        /// The spec's name.
        gauge: String,
        /// Dotted path of the bad field, e.g. `scale.max`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// No built-in gauge type has this name.
    #[error("unknown gauge type {name:?}; known types: {}", known.join(", "))]
    UnknownGauge {
        /// The name asked for.
        name: String,
        /// The built-in names.
        known: Vec<String>,
    },
    /// A value outside the gauge's scale.
    #[error("value {value} is outside the scale of {gauge:?} ({min} .. {max} {unit})")]
    ValueOutOfScale {
        /// The spec's name.
        gauge: String,
        /// The value asked for.
        value: f64,
        /// Scale minimum.
        min: f64,
        /// Scale maximum.
        max: f64,
        /// Unit.
        unit: String,
    },
    /// A drawing size the renderer refuses.
    #[error("image size {size_px} px is outside {min_px} .. {max_px} px")]
    BadSize {
        /// Size asked for.
        size_px: u32,
        /// Smallest allowed.
        min_px: u32,
        /// Largest allowed.
        max_px: u32,
    },
    /// A photo template could not be loaded.
    #[error("cannot load template photo {path}: {message}")]
    TemplatePhoto {
        /// The photo.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A spec asks for a template kind this operation cannot provide.
    #[error("gauge {gauge:?} has no front-view template ({reason})")]
    NoTemplate {
        /// The spec's name.
        gauge: String,
        /// Why.
        reason: String,
    },
}
