//! The model of a round pointer gauge, shared by the simulator and the reader.
//!
//! - [`GaugeSpec`]: one gauge type (scale, pointer, face, housing, template source), read
//!   from TOML and validated so that a bad file names its bad field.
//! - [`builtin`]: the types that ship with gaugebot (`paper-type1..3`, `water-meter-dial`,
//!   `psi-200`); their TOML files are in this crate's `specs/` folder.
//! - [`face`]: anti-aliased front views of a gauge, and the reader's colour and
//!   scale-line templates.
//!
//! Angles follow one convention everywhere: degrees clockwise from 12 o'clock, facing the
//! dial (see [`spec`]).
//!
//! ```
//! let spec = gaugebot_gauge::builtin("paper-type3").unwrap();
//! let angle = spec.angle_from_value(5.0).unwrap();
//! assert_eq!(angle, 0.0); // mid-scale points straight up on a symmetric 270 deg sweep
//! assert_eq!(spec.value_from_angle(angle), Some(5.0));
//! ```

pub mod builtin;
pub mod error;
pub mod face;
pub mod spec;

pub use builtin::{builtin, builtin_names, builtins};
pub use error::GaugeError;
pub use face::{
    TemplateKind, render_dial, render_face, render_housing, render_pointer,
    render_pointer_at_angle, render_template,
};
pub use spec::{FaceFrame, GaugeSpec};
