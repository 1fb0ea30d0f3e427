//! The gauge model: [`GaugeSpec`] and its parts, parsed from TOML and validated.
//!
//! # Angle convention (the whole project uses it)
//! A pointer angle is in **degrees, clockwise from 12 o'clock, as seen facing the dial**
//! (front view, image y axis down). 0 deg points straight up, 90 deg to 3 o'clock, 180 deg
//! down, -90 deg (= 270 deg) to 9 o'clock. Scale angles are real numbers that increase or
//! decrease monotonically with the value, so a 270 deg sweep from 7:30 to 4:30 is written
//! `-135 .. 135`.
//!
//! # Face frame
//! Lengths on the face are in millimetres, measured from the pointer pivot with x to the
//! right and y down (front view). A front-view image of `size_px` pixels covers the whole
//! housing, see [`FaceFrame`].

use std::collections::BTreeSet;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::GaugeError;

/// An sRGB colour, written `"#rrggbb"` in TOML.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Color(pub [u8; 3]);

impl Color {
    /// Black.
    pub const BLACK: Color = Color([0, 0, 0]);
    /// White.
    pub const WHITE: Color = Color([255, 255, 255]);
}

impl FromStr for Color {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let hex = s
            .strip_prefix('#')
            .ok_or_else(|| format!("colour {s:?} must look like \"#rrggbb\""))?;
        if hex.len() != 6 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(format!("colour {s:?} must look like \"#rrggbb\""));
        }
        let byte = |i: usize| u8::from_str_radix(&hex[i..i + 2], 16).map_err(|e| e.to_string());
        Ok(Color([byte(0)?, byte(2)?, byte(4)?]))
    }
}

impl TryFrom<String> for Color {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<Color> for String {
    fn from(c: Color) -> String {
        c.to_string()
    }
}

impl fmt::Display for Color {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [r, g, b] = self.0;
        write!(f, "#{r:02x}{g:02x}{b:02x}")
    }
}

/// A complete description of one round pointer gauge type.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaugeSpec {
    /// Type name, e.g. `paper-type1`.
    pub name: String,
    /// Unit of the reading, e.g. `mA`, `psi`.
    pub unit: String,
    /// One line saying what this gauge is.
    #[serde(default)]
    pub description: String,
    /// Diameter of the printed dial (the face inside the bezel), millimetres.
    pub dial_diameter_mm: f64,
    /// The scale: range, value-at-angle points, divisions, numerals.
    pub scale: Scale,
    /// The pointer that indicates the value.
    pub pointer: Pointer,
    /// Face drawing: colours, tick geometry, labels.
    #[serde(default)]
    pub face: Face,
    /// Bezel and housing around the dial.
    #[serde(default)]
    pub housing: Housing,
    /// Where the front-view template for reading comes from.
    #[serde(default)]
    pub template: Template,
}

/// The scale of a gauge: value range and the mapping between value and pointer angle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scale {
    /// Lowest value on the scale.
    pub min: f64,
    /// Highest value on the scale.
    pub max: f64,
    /// Pointer angle at `min` (see the module's angle convention). Used when `points` is empty.
    #[serde(default)]
    pub min_angle_deg: Option<f64>,
    /// Pointer angle at `max`. Used when `points` is empty.
    #[serde(default)]
    pub max_angle_deg: Option<f64>,
    /// Piecewise-linear scale as `[value, angle_deg]` pairs, values increasing, first at `min`,
    /// last at `max`. Empty means linear from `min_angle_deg` to `max_angle_deg`.
    #[serde(default)]
    pub points: Vec<[f64; 2]>,
    /// Value of one minor division (the spacing of minor ticks).
    pub minor_division: f64,
    /// Value spacing of major ticks; a whole number of minor divisions.
    pub major_division: f64,
    /// Values that carry a numeral. Empty means one at every major tick.
    #[serde(default)]
    pub numerals: Vec<f64>,
    /// Decimal places printed on numerals; `None` picks the fewest that show every numeral.
    #[serde(default)]
    pub numeral_decimals: Option<usize>,
    /// Whether `max` and `min` are the same pointer position (a full-turn dial such as a
    /// water meter's sub-dial); values then wrap around.
    #[serde(default)]
    pub wraps: bool,
}

/// Shape family of a pointer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PointerShape {
    /// A thin needle of constant width.
    Needle,
    /// A pointer that tapers from `width_mm` at the hub to a point at the tip.
    Tapered,
    /// A thick bar with a pointed tip.
    Bar,
    /// A thin needle ending in an arrow head.
    Arrow,
    /// A blade that widens from a third of `width_mm` at the hub to `width_mm` at its
    /// blunt point (the wide wedges of water-meter dials).
    Flared,
}

/// The indicating pointer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pointer {
    /// Shape family.
    pub shape: PointerShape,
    /// Pointer colour.
    pub color: Color,
    /// Pivot-to-tip length, millimetres.
    pub length_mm: f64,
    /// Width at the hub, millimetres.
    pub width_mm: f64,
    /// Length of the counterweight tail behind the pivot, millimetres (0 = none).
    #[serde(default)]
    pub tail_mm: f64,
    /// Width of the tail, millimetres (0 = same as `width_mm`).
    #[serde(default)]
    pub tail_width_mm: f64,
    /// Diameter of the hub cap over the pivot, millimetres.
    pub hub_diameter_mm: f64,
    /// Hub cap colour (default: the pointer colour).
    #[serde(default)]
    pub hub_color: Option<Color>,
    /// Height of the pointer above the dial, millimetres: the source of parallax and of the
    /// pointer's shadow.
    #[serde(default = "default_pointer_lift_mm")]
    pub lift_mm: f64,
    /// A flat plate over the hub that turns with the pointer (default: none).
    #[serde(default)]
    pub hub_plate: Option<HubPlate>,
}

/// A rectangular plate fixed across a pointer's hub, above the hub cap: some water meters'
/// pointers carry a metal plate there, wider than the pointer itself.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HubPlate {
    /// Extent across the pointer, millimetres.
    pub length_mm: f64,
    /// Extent along the pointer, millimetres.
    pub width_mm: f64,
    /// How far the plate's centre sits behind the pivot, away from the tip, millimetres.
    #[serde(default)]
    pub offset_mm: f64,
    /// Plate colour; drawn with a metallic sheen.
    pub color: Color,
}

fn default_pointer_lift_mm() -> f64 {
    2.0
}

/// How ticks are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TickStyle {
    /// Radial line segments.
    #[default]
    Lines,
    /// Round dots for minor ticks, lines for major ticks.
    Dots,
    /// Radial wedges that widen outwards.
    Wedges,
}

/// Font family for numerals and labels (the fonts ship with this crate).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FontFamily {
    /// DejaVu Sans.
    #[default]
    Sans,
    /// DejaVu Sans Bold.
    SansBold,
    /// DejaVu Sans Condensed.
    Condensed,
    /// DejaVu Serif.
    Serif,
}

/// A coloured arc band on the scale (e.g. a red over-range zone).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColorBand {
    /// Value where the band starts.
    pub from: f64,
    /// Value where the band ends.
    pub to: f64,
    /// Band colour.
    pub color: Color,
}

/// A text printed on the dial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Label {
    /// The text.
    pub text: String,
    /// Centre of the text, millimetres right of the pivot.
    pub x_mm: f64,
    /// Centre of the text, millimetres below the pivot.
    pub y_mm: f64,
    /// Cap height, millimetres.
    pub size_mm: f64,
}

/// The printed dial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Face {
    /// Dial background colour.
    pub color: Color,
    /// Colour of ticks and the scale arc.
    pub tick_color: Color,
    /// Colour of numerals and labels.
    pub text_color: Color,
    /// Radius of the outer end of the ticks, as a fraction of the dial radius.
    pub scale_radius: f64,
    /// Major tick length, millimetres.
    pub major_tick_mm: f64,
    /// Minor tick length, millimetres.
    pub minor_tick_mm: f64,
    /// Major tick line width, millimetres.
    pub major_tick_width_mm: f64,
    /// Minor tick line width, millimetres.
    pub minor_tick_width_mm: f64,
    /// Tick style.
    pub tick_style: TickStyle,
    /// Whether an arc joins the ticks' inner ends.
    pub arc: bool,
    /// Radius of the numerals' centres, as a fraction of the dial radius.
    pub numeral_radius: f64,
    /// Numeral cap height, millimetres.
    pub numeral_mm: f64,
    /// Font of numerals and labels.
    pub font: FontFamily,
    /// Coloured bands on the scale.
    pub bands: Vec<ColorBand>,
    /// Extra texts: unit, maker, class mark.
    pub labels: Vec<Label>,
    /// A second scale in another unit printed inside the main one (kg/cm² inside psi).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub second_scale: Option<SecondScale>,
}

/// A second scale printed inside the main one, in another unit. It only prints: the same
/// pointer indicates on both, and readings are given in the main scale's unit. Its zero
/// lies at the main scale's zero.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SecondScale {
    /// Second-scale units per main-scale unit (0.0703 kg/cm² per psi).
    pub per_main_unit: f64,
    /// Value between neighbouring minor ticks, second-scale units.
    pub minor_division: f64,
    /// Value between major ticks (which carry numerals), second-scale units.
    pub major_division: f64,
    /// Radius of the ticks' outer ends, as a fraction of the dial radius.
    pub radius: f64,
    /// Radius of the numerals' centres, as a fraction of the dial radius.
    pub numeral_radius: f64,
    /// Major tick length, millimetres (minor ticks are half as long).
    pub tick_mm: f64,
    /// Major tick line width, millimetres (minor ticks are half as wide).
    pub tick_width_mm: f64,
    /// Numeral cap height, millimetres.
    pub numeral_mm: f64,
    /// Colour of the ticks, arc and numerals.
    pub color: Color,
}

impl SecondScale {
    /// Its tick values that lie on the main scale, second-scale units, each with whether it
    /// is a major tick.
    pub fn tick_values(&self, main: &Scale) -> Vec<(f64, bool)> {
        let per_major = (self.major_division / self.minor_division).round().max(1.0) as i64;
        let lo = (main.min.max(0.0) * self.per_main_unit / self.minor_division - 1e-9).ceil();
        let hi = (main.max * self.per_main_unit / self.minor_division + 1e-9).floor();
        (lo as i64..=hi as i64)
            .map(|i| (i as f64 * self.minor_division, i % per_major == 0))
            .collect()
    }

    /// The main-scale value at which a second-scale value prints.
    pub fn main_value(&self, value: f64) -> f64 {
        value / self.per_main_unit
    }
}

impl Default for Face {
    fn default() -> Self {
        Face {
            color: Color([246, 246, 240]),
            tick_color: Color([20, 20, 20]),
            text_color: Color([20, 20, 20]),
            scale_radius: 0.86,
            major_tick_mm: 6.0,
            minor_tick_mm: 3.5,
            major_tick_width_mm: 0.9,
            minor_tick_width_mm: 0.45,
            tick_style: TickStyle::Lines,
            arc: true,
            numeral_radius: 0.62,
            numeral_mm: 5.0,
            font: FontFamily::Sans,
            bands: Vec::new(),
            labels: Vec::new(),
            second_scale: None,
        }
    }
}

/// Outline of the housing around the dial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HousingShape {
    /// A round bezel ring.
    #[default]
    Round,
    /// A square flange with a round window (panel meters).
    Square,
}

/// The bezel and housing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Housing {
    /// Outline shape.
    pub shape: HousingShape,
    /// Bezel colour.
    pub color: Color,
    /// Width of the bezel ring (round) or the margin around the window (square), millimetres.
    pub bezel_width_mm: f64,
    /// How far the bezel stands in front of the dial, millimetres (casts the rim shadow).
    pub depth_mm: f64,
}

impl Default for Housing {
    fn default() -> Self {
        Housing {
            shape: HousingShape::Round,
            color: Color([40, 40, 44]),
            bezel_width_mm: 8.0,
            depth_mm: 12.0,
        }
    }
}

/// Where the reader's front-view template comes from.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "kebab-case")]
pub enum Template {
    /// Drawn from this spec (the built-in types).
    #[default]
    Drawn,
    /// A front-view photo of the user's own gauge.
    Photo {
        /// Image file, relative to the spec file's folder.
        path: PathBuf,
        /// Pixel position of the pointer pivot in the photo.
        pivot_px: [f64; 2],
        /// Radius of the dial (the face inside the bezel) in the photo, pixels.
        dial_radius_px: f64,
    },
    /// No template: the gauge is read from the dial's geometry alone (printed designs vary).
    None,
}

/// Front-view pixel frame of a gauge drawn `size_px` pixels square: the square covers the
/// housing's outer extent, the pivot sits at its centre, x right, y down.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaceFrame {
    /// Side of the square image, pixels.
    pub size_px: u32,
    /// Pixels per millimetre on the dial.
    pub px_per_mm: f64,
}

impl FaceFrame {
    /// Pixel position of a point given in millimetres from the pivot (x right, y down).
    pub fn px_from_mm(&self, x_mm: f64, y_mm: f64) -> [f64; 2] {
        let c = self.size_px as f64 / 2.0;
        [c + x_mm * self.px_per_mm, c + y_mm * self.px_per_mm]
    }

    /// Pivot position, pixels (the centre of the image).
    pub fn pivot_px(&self) -> [f64; 2] {
        self.px_from_mm(0.0, 0.0)
    }

    /// Dial radius in this frame, pixels.
    pub fn dial_radius_px(&self, spec: &GaugeSpec) -> f64 {
        spec.dial_diameter_mm / 2.0 * self.px_per_mm
    }
}

impl GaugeSpec {
    /// Parses and validates a spec from TOML text. `origin` names the text in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<GaugeSpec, GaugeError> {
        let spec: GaugeSpec = toml::from_str(text).map_err(|e| GaugeError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        spec.validate()?;
        Ok(spec)
    }

    /// Reads, parses and validates a spec file. A photo template's path is made absolute
    /// relative to the file's folder.
    pub fn from_file(path: &Path) -> Result<GaugeSpec, GaugeError> {
        let text = std::fs::read_to_string(path).map_err(|source| GaugeError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut spec = GaugeSpec::from_toml_str(&text, &path.display().to_string())?;
        if let Template::Photo { path: photo, .. } = &mut spec.template
            && photo.is_relative()
            && let Some(dir) = path.parent()
        {
            *photo = dir.join(&*photo);
        }
        Ok(spec)
    }

    /// The spec as TOML text (round-trips through [`GaugeSpec::from_toml_str`]).
    pub fn to_toml_string(&self) -> String {
        // Serialising plain data with string keys cannot fail.
        toml::to_string_pretty(self).expect("a GaugeSpec always serialises to TOML")
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), GaugeError> {
        let bad = |field: &str, message: String| {
            Err(GaugeError::Invalid {
                gauge: self.name.clone(),
                field: field.to_string(),
                message,
            })
        };
        if self.name.trim().is_empty() {
            return bad("name", "name must not be empty".into());
        }
        if !(self.dial_diameter_mm.is_finite() && self.dial_diameter_mm > 0.0) {
            return bad(
                "dial_diameter_mm",
                "dial_diameter_mm must be a positive number".into(),
            );
        }
        let positive = |fields: &[(&str, f64)]| {
            for &(field, v) in fields {
                if !(v.is_finite() && v > 0.0) {
                    return bad(field, format!("{field} must be positive"));
                }
            }
            Ok(())
        };
        let fraction = |fields: &[(&str, f64)]| {
            for &(field, v) in fields {
                if !(v.is_finite() && v > 0.0 && v <= 1.0) {
                    return bad(field, format!("{field} must lie in (0, 1]"));
                }
            }
            Ok(())
        };
        let s = &self.scale;
        if !(s.min.is_finite() && s.max.is_finite()) {
            return bad("scale.min", "scale.min and scale.max must be finite".into());
        }
        if s.max <= s.min {
            return bad("scale.max", "scale.max must exceed scale.min".into());
        }
        if s.points.is_empty() {
            let (Some(a0), Some(a1)) = (s.min_angle_deg, s.max_angle_deg) else {
                return bad(
                    "scale.points",
                    "give scale.points or both scale.min_angle_deg and scale.max_angle_deg".into(),
                );
            };
            if !(a0.is_finite() && a1.is_finite()) || a0 == a1 {
                return bad(
                    "scale.max_angle_deg",
                    "scale.max_angle_deg must differ from scale.min_angle_deg".into(),
                );
            }
        } else {
            if s.min_angle_deg.is_some() || s.max_angle_deg.is_some() {
                return bad(
                    "scale.points",
                    "give either scale.points or scale.min_angle_deg/max_angle_deg, not both"
                        .into(),
                );
            }
            if s.points.len() < 2 {
                return bad(
                    "scale.points",
                    "scale.points needs at least two points".into(),
                );
            }
            if s.points.iter().flatten().any(|x| !x.is_finite()) {
                return bad("scale.points", "scale.points must be finite numbers".into());
            }
            let first = s.points[0];
            let last = s.points[s.points.len() - 1];
            if (first[0] - s.min).abs() > 1e-9 || (last[0] - s.max).abs() > 1e-9 {
                return bad(
                    "scale.points",
                    "scale.points must start at scale.min and end at scale.max".into(),
                );
            }
            let rising = last[1] > first[1];
            for w in s.points.windows(2) {
                if w[1][0] <= w[0][0] {
                    return bad(
                        "scale.points",
                        "scale.points values must strictly increase".into(),
                    );
                }
                if (w[1][1] > w[0][1]) != rising || w[1][1] == w[0][1] {
                    return bad(
                        "scale.points",
                        "scale.points angles must change monotonically".into(),
                    );
                }
            }
        }
        let sweep = self.sweep_deg();
        if sweep > 360.0 + 1e-9 {
            return bad(
                "scale.max_angle_deg",
                format!("the scale sweeps {sweep:.1} deg; at most 360 deg fits on a dial"),
            );
        }
        if s.wraps && (sweep - 360.0).abs() > 1e-6 {
            return bad(
                "scale.wraps",
                "scale.wraps needs a scale sweeping exactly 360 deg".into(),
            );
        }
        let range = s.max - s.min;
        if !(s.minor_division.is_finite() && s.minor_division > 0.0) {
            return bad(
                "scale.minor_division",
                "scale.minor_division must be positive".into(),
            );
        }
        if !is_whole(range / s.minor_division) {
            return bad(
                "scale.minor_division",
                "scale.minor_division must divide the range evenly".into(),
            );
        }
        if range / s.minor_division > 1000.0 {
            return bad(
                "scale.minor_division",
                "scale.minor_division gives more than 1000 ticks".into(),
            );
        }
        if !(s.major_division.is_finite()
            && s.major_division >= s.minor_division
            && is_whole(s.major_division / s.minor_division))
        {
            return bad(
                "scale.major_division",
                "scale.major_division must be a whole number of minor divisions".into(),
            );
        }
        for &n in &s.numerals {
            if !(n >= s.min - 1e-9 && n <= s.max + 1e-9) {
                return bad(
                    "scale.numerals",
                    format!("numeral {n} lies outside the scale"),
                );
            }
        }
        let p = &self.pointer;
        let radius = self.dial_diameter_mm / 2.0;
        positive(&[
            ("pointer.length_mm", p.length_mm),
            ("pointer.width_mm", p.width_mm),
            ("pointer.hub_diameter_mm", p.hub_diameter_mm),
        ])?;
        if p.length_mm > radius * 1.05 {
            return bad(
                "pointer.length_mm",
                "pointer.length_mm must not reach past the dial".into(),
            );
        }
        for (field, v) in [
            ("pointer.tail_mm", p.tail_mm),
            ("pointer.tail_width_mm", p.tail_width_mm),
            ("pointer.lift_mm", p.lift_mm),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("{field} must not be negative"));
            }
        }
        if let Some(plate) = &p.hub_plate {
            positive(&[
                ("pointer.hub_plate.length_mm", plate.length_mm),
                ("pointer.hub_plate.width_mm", plate.width_mm),
            ])?;
            // A NaN offset fails the check too.
            let reach = plate.offset_mm.abs() + plate.length_mm.max(plate.width_mm) / 2.0;
            if reach.is_nan() || reach > radius {
                return bad(
                    "pointer.hub_plate",
                    "pointer.hub_plate must lie within the dial".into(),
                );
            }
        }
        let f = &self.face;
        fraction(&[
            ("face.scale_radius", f.scale_radius),
            ("face.numeral_radius", f.numeral_radius),
        ])?;
        positive(&[
            ("face.major_tick_mm", f.major_tick_mm),
            ("face.minor_tick_mm", f.minor_tick_mm),
            ("face.major_tick_width_mm", f.major_tick_width_mm),
            ("face.minor_tick_width_mm", f.minor_tick_width_mm),
            ("face.numeral_mm", f.numeral_mm),
        ])?;
        for b in &f.bands {
            if !(b.from < b.to && b.from >= s.min - 1e-9 && b.to <= s.max + 1e-9) {
                return bad(
                    "face.bands",
                    "each band needs scale.min <= from < to <= scale.max".into(),
                );
            }
        }
        for l in &f.labels {
            if !(l.size_mm.is_finite() && l.size_mm > 0.0) {
                return bad("face.labels", "label size_mm must be positive".into());
            }
        }
        if let Some(second) = &f.second_scale {
            positive(&[
                ("face.second_scale.per_main_unit", second.per_main_unit),
                ("face.second_scale.minor_division", second.minor_division),
                ("face.second_scale.tick_mm", second.tick_mm),
                ("face.second_scale.tick_width_mm", second.tick_width_mm),
                ("face.second_scale.numeral_mm", second.numeral_mm),
            ])?;
            fraction(&[
                ("face.second_scale.radius", second.radius),
                ("face.second_scale.numeral_radius", second.numeral_radius),
            ])?;
            if !(second.major_division.is_finite()
                && second.major_division >= second.minor_division
                && is_whole(second.major_division / second.minor_division))
            {
                return bad(
                    "face.second_scale.major_division",
                    "face.second_scale.major_division must be a whole number of minor divisions"
                        .into(),
                );
            }
            if (s.max - s.min.max(0.0)) * second.per_main_unit / second.minor_division > 1000.0 {
                return bad(
                    "face.second_scale.minor_division",
                    "face.second_scale.minor_division gives more than 1000 ticks".into(),
                );
            }
        }
        let h = &self.housing;
        if !(h.bezel_width_mm.is_finite() && h.bezel_width_mm >= 0.0) {
            return bad(
                "housing.bezel_width_mm",
                "housing.bezel_width_mm must not be negative".into(),
            );
        }
        if !(h.depth_mm.is_finite() && h.depth_mm >= 0.0) {
            return bad(
                "housing.depth_mm",
                "housing.depth_mm must not be negative".into(),
            );
        }
        if let Template::Photo {
            pivot_px,
            dial_radius_px,
            ..
        } = &self.template
        {
            if pivot_px.iter().any(|v| !v.is_finite() || *v < 0.0) {
                return bad(
                    "template.pivot_px",
                    "template.pivot_px must be two non-negative pixel coordinates".into(),
                );
            }
            if !(dial_radius_px.is_finite() && *dial_radius_px > 0.0) {
                return bad(
                    "template.dial_radius_px",
                    "template.dial_radius_px must be positive".into(),
                );
            }
        }
        Ok(())
    }

    /// The scale as `[value, angle_deg]` knots, at least two, values increasing.
    pub fn scale_knots(&self) -> Vec<[f64; 2]> {
        let s = &self.scale;
        if s.points.is_empty() {
            vec![
                [s.min, s.min_angle_deg.unwrap_or(0.0)],
                [s.max, s.max_angle_deg.unwrap_or(0.0)],
            ]
        } else {
            s.points.clone()
        }
    }

    /// Pointer angle at the scale's minimum, degrees.
    pub fn start_angle_deg(&self) -> f64 {
        self.scale_knots()[0][1]
    }

    /// Pointer angle at the scale's maximum, degrees.
    pub fn end_angle_deg(&self) -> f64 {
        let k = self.scale_knots();
        k[k.len() - 1][1]
    }

    /// Angle swept from minimum to maximum, degrees, always positive.
    pub fn sweep_deg(&self) -> f64 {
        (self.end_angle_deg() - self.start_angle_deg()).abs()
    }

    /// Whether the pointer turns clockwise as the value rises.
    pub fn is_clockwise(&self) -> bool {
        self.end_angle_deg() > self.start_angle_deg()
    }

    /// Pointer angle for a value, degrees in the scale's own range (between the start and
    /// end angles). `None` if the value lies outside the scale.
    pub fn angle_from_value(&self, value: f64) -> Option<f64> {
        let s = &self.scale;
        if !(value >= s.min && value <= s.max) {
            return None;
        }
        let k = self.scale_knots();
        let i = k
            .windows(2)
            .position(|w| value <= w[1][0])
            .unwrap_or(k.len() - 2);
        let (a, b) = (k[i], k[i + 1]);
        let t = (value - a[0]) / (b[0] - a[0]);
        Some(a[1] + t * (b[1] - a[1]))
    }

    /// Value shown by a pointer at `angle_deg` (any real angle; it is taken modulo 360).
    /// `None` if the angle points into the part of the dial the scale does not cover. On a
    /// wrapping scale the value is in `[min, max)`.
    pub fn value_from_angle(&self, angle_deg: f64) -> Option<f64> {
        if !angle_deg.is_finite() {
            return None;
        }
        let k = self.scale_knots();
        let start = k[0][1];
        // Distance travelled from the start angle in the scale's direction, in [0, 360).
        let dir = if self.is_clockwise() { 1.0 } else { -1.0 };
        let mut travel = ((angle_deg - start) * dir).rem_euclid(360.0);
        let sweep = self.sweep_deg();
        if self.scale.wraps && travel >= sweep {
            travel = 0.0;
        }
        if travel > sweep + ANGLE_TOLERANCE_DEG {
            // Close to the start from below counts as the start (rounding at 0 vs 360).
            if 360.0 - travel <= ANGLE_TOLERANCE_DEG {
                travel = 0.0;
            } else {
                return None;
            }
        }
        let travel = travel.min(sweep);
        let angle = start + dir * travel;
        let i = k
            .windows(2)
            .position(|w| (angle - w[1][1]) * dir <= 0.0)
            .unwrap_or(k.len() - 2);
        let (a, b) = (k[i], k[i + 1]);
        let t = (angle - a[1]) / (b[1] - a[1]);
        let value = a[0] + t * (b[0] - a[0]);
        if self.scale.wraps && value >= self.scale.max {
            return Some(self.scale.min);
        }
        Some(value)
    }

    /// Values of every minor tick, `min` to `max` inclusive (on a wrapping scale the tick at
    /// `max` coincides with `min` and is left out).
    pub fn minor_tick_values(&self) -> Vec<f64> {
        self.tick_values(self.scale.minor_division)
    }

    /// Values of every major tick.
    pub fn major_tick_values(&self) -> Vec<f64> {
        self.tick_values(self.scale.major_division)
    }

    fn tick_values(&self, step: f64) -> Vec<f64> {
        let s = &self.scale;
        let n = ((s.max - s.min) / step).round() as usize;
        let last = if s.wraps { n.saturating_sub(1) } else { n };
        (0..=last).map(|i| s.min + step * i as f64).collect()
    }

    /// Values that carry a numeral.
    pub fn numeral_values(&self) -> Vec<f64> {
        if self.scale.numerals.is_empty() {
            self.major_tick_values()
        } else {
            self.scale.numerals.clone()
        }
    }

    /// The numeral printed for a value.
    pub fn numeral_text(&self, value: f64) -> String {
        let decimals = self
            .scale
            .numeral_decimals
            .unwrap_or_else(|| fewest_decimals(&self.numeral_values()));
        format!("{value:.decimals$}")
    }

    /// Checks that a value lies on the scale.
    pub fn check_value(&self, value: f64) -> Result<(), GaugeError> {
        let s = &self.scale;
        if value.is_finite() && value >= s.min && value <= s.max {
            Ok(())
        } else {
            Err(GaugeError::ValueOutOfScale {
                gauge: self.name.clone(),
                value,
                min: s.min,
                max: s.max,
                unit: self.unit.clone(),
            })
        }
    }

    /// Outer diameter of the housing (round) or side of the flange (square), millimetres.
    pub fn housing_extent_mm(&self) -> f64 {
        self.dial_diameter_mm + 2.0 * self.housing.bezel_width_mm
    }

    /// The pixel frame of a front view drawn `size_px` pixels square.
    pub fn face_frame(&self, size_px: u32) -> FaceFrame {
        FaceFrame {
            size_px,
            px_per_mm: size_px as f64 / self.housing_extent_mm(),
        }
    }

    /// Every distinct character on the face (numerals and labels).
    pub fn face_characters(&self) -> BTreeSet<char> {
        let mut chars: BTreeSet<char> = self
            .numeral_values()
            .iter()
            .flat_map(|&v| self.numeral_text(v).chars().collect::<Vec<_>>())
            .collect();
        for l in &self.face.labels {
            chars.extend(l.text.chars());
        }
        chars
    }
}

/// Angles this close to the end of a sweep still count as on the scale, degrees.
const ANGLE_TOLERANCE_DEG: f64 = 1e-9;

fn is_whole(x: f64) -> bool {
    (x - x.round()).abs() < 1e-6
}

/// The fewest decimals (up to 4) that print every one of `values` exactly; 2 if none do.
pub(crate) fn fewest_decimals(values: &[f64]) -> usize {
    (0..=4)
        .find(|&d| {
            let m = 10f64.powi(d as i32);
            values.iter().all(|v| is_whole(v * m))
        })
        .unwrap_or(2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::builtin::{builtin, builtins};
    use proptest::prelude::*;

    fn field_of(err: GaugeError) -> String {
        match err {
            GaugeError::Invalid { field, .. } => field,
            other => panic!("expected an Invalid error, got {other}"),
        }
    }

    fn type1_with(edit: impl FnOnce(&mut GaugeSpec)) -> Result<(), GaugeError> {
        let mut spec = builtin("paper-type1").unwrap();
        edit(&mut spec);
        spec.validate()
    }

    #[test]
    fn max_below_min_names_scale_max() {
        let err = type1_with(|s| s.scale.max = -1.0).unwrap_err();
        assert!(
            err.to_string().contains("scale.max must exceed scale.min"),
            "{err}"
        );
        assert_eq!(field_of(err), "scale.max");
    }

    #[test]
    fn bad_fields_are_named() {
        type Edit = Box<dyn FnOnce(&mut GaugeSpec)>;
        let cases: Vec<(&str, Edit)> = vec![
            ("dial_diameter_mm", Box::new(|s| s.dial_diameter_mm = 0.0)),
            (
                "scale.minor_division",
                Box::new(|s| s.scale.minor_division = 0.03),
            ),
            (
                "scale.major_division",
                Box::new(|s| s.scale.major_division = 0.05),
            ),
            ("scale.numerals", Box::new(|s| s.scale.numerals = vec![2.0])),
            (
                "pointer.length_mm",
                Box::new(|s| s.pointer.length_mm = 80.0),
            ),
            ("pointer.lift_mm", Box::new(|s| s.pointer.lift_mm = -1.0)),
            (
                "pointer.hub_plate.width_mm",
                Box::new(|s| {
                    s.pointer.hub_plate = Some(HubPlate {
                        length_mm: 10.0,
                        width_mm: 0.0,
                        offset_mm: 0.0,
                        color: Color([200, 170, 90]),
                    })
                }),
            ),
            (
                "pointer.hub_plate",
                Box::new(|s| {
                    s.pointer.hub_plate = Some(HubPlate {
                        length_mm: 10.0,
                        width_mm: 5.0,
                        offset_mm: 500.0,
                        color: Color([200, 170, 90]),
                    })
                }),
            ),
            ("face.scale_radius", Box::new(|s| s.face.scale_radius = 1.5)),
            (
                "scale.max_angle_deg",
                Box::new(|s| s.scale.max_angle_deg = Some(400.0)),
            ),
            ("scale.wraps", Box::new(|s| s.scale.wraps = true)),
            (
                "scale.points",
                Box::new(|s| {
                    s.scale.min_angle_deg = None;
                    s.scale.max_angle_deg = None;
                    s.scale.points = vec![[0.0, -45.0], [0.6, 10.0], [0.5, 20.0], [1.0, 45.0]];
                }),
            ),
        ];
        for (field, edit) in cases {
            let err = type1_with(edit).expect_err(field);
            assert_eq!(field_of(err), field);
        }
    }

    #[test]
    fn bad_second_scales_are_named() {
        let psi = builtin("psi-200").unwrap();
        let with = |edit: fn(&mut SecondScale)| {
            let mut spec = psi.clone();
            if let Some(second) = spec.face.second_scale.as_mut() {
                edit(second);
            }
            spec.validate()
        };
        assert!(with(|_| {}).is_ok());
        type Edit = fn(&mut SecondScale);
        let cases: [(&str, Edit); 4] = [
            ("face.second_scale.per_main_unit", |s| s.per_main_unit = 0.0),
            ("face.second_scale.radius", |s| s.radius = 1.2),
            ("face.second_scale.major_division", |s| {
                s.major_division = 0.7
            }),
            ("face.second_scale.minor_division", |s| {
                s.minor_division = 0.001
            }),
        ];
        for (field, edit) in cases {
            assert_eq!(field_of(with(edit).expect_err(field)), field);
        }
    }

    #[test]
    fn second_scale_ticks_cover_the_main_range_from_zero() {
        let psi = builtin("psi-200").unwrap();
        let second = psi.face.second_scale.clone().unwrap();
        let ticks = second.tick_values(&psi.scale);
        // 200 psi is 14.06 kg/cm²: ticks 0, 0.5, ..., 14, majors every 2.
        assert_eq!(ticks.len(), 29);
        assert_eq!(ticks[0], (0.0, true));
        assert_eq!(ticks[1], (0.5, false));
        assert_eq!(ticks[28], (14.0, true));
        assert!((second.main_value(14.0) - 199.15).abs() < 0.01);
    }

    #[test]
    fn unknown_keys_are_refused() {
        let text =
            builtin_text("paper-type2").replace("unit = \"mA\"", "unit = \"mA\"\ncolour = 3");
        let err = GaugeSpec::from_toml_str(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("colour"), "{err}");
        let text = builtin_text("paper-type2").replace("minor_division", "minor_divison");
        let err = GaugeSpec::from_toml_str(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("minor_divison"), "{err}");
    }

    #[test]
    fn bad_colour_is_explained() {
        let text = builtin_text("paper-type2").replace("#fbfbf7", "white");
        let err = GaugeSpec::from_toml_str(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("#rrggbb"), "{err}");
    }

    #[test]
    fn toml_round_trips() {
        for spec in builtins() {
            let again = GaugeSpec::from_toml_str(&spec.to_toml_string(), "again").unwrap();
            assert_eq!(again, spec);
        }
    }

    #[test]
    fn angles_outside_the_sweep_have_no_value() {
        let t1 = builtin("paper-type1").unwrap();
        assert_eq!(t1.value_from_angle(180.0), None);
        assert_eq!(t1.value_from_angle(-45.0), Some(0.0));
        assert_eq!(t1.value_from_angle(315.0), Some(0.0));
        assert!((t1.value_from_angle(22.5).unwrap() - 0.75).abs() < 1e-12);
        assert_eq!(t1.angle_from_value(1.5), None);
    }

    #[test]
    fn wrapping_dial_reads_modulo_a_turn() {
        let w = builtin("water-meter-dial").unwrap();
        assert_eq!(w.value_from_angle(0.0), Some(0.0));
        assert_eq!(w.value_from_angle(360.0), Some(0.0));
        assert!((w.value_from_angle(-36.0).unwrap() - 9.0).abs() < 1e-12);
        assert!((w.value_from_angle(90.0).unwrap() - 2.5).abs() < 1e-12);
        assert_eq!(w.minor_tick_values().len(), 20);
    }

    #[test]
    fn ticks_and_numerals_follow_the_scale() {
        let t3 = builtin("paper-type3").unwrap();
        assert_eq!(t3.minor_tick_values().len(), 51);
        assert_eq!(t3.major_tick_values().len(), 11);
        assert_eq!(t3.numeral_text(4.0), "4");
        let t1 = builtin("paper-type1").unwrap();
        assert_eq!(t1.numeral_text(0.4), "0.4");
    }

    fn builtin_text(name: &str) -> String {
        crate::builtin::BUILTIN_SPECS
            .iter()
            .find(|(n, _)| *n == name)
            .unwrap()
            .1
            .to_string()
    }

    fn piecewise() -> GaugeSpec {
        let mut s = builtin("paper-type3").unwrap();
        s.scale.min_angle_deg = None;
        s.scale.max_angle_deg = None;
        // A compressed low end, as on many AC ammeters.
        s.scale.points = vec![[0.0, -135.0], [2.0, -110.0], [6.0, 20.0], [10.0, 135.0]];
        s.validate().unwrap();
        s
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 512, rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..ProptestConfig::default() })]

        #[test]
        fn value_angle_round_trip(t in 0.0f64..=1.0, which in 0usize..6) {
            let spec = if which == 5 { piecewise() } else { builtins()[which].clone() };
            let v = spec.scale.min + t * (spec.scale.max - spec.scale.min);
            let a = spec.angle_from_value(v).unwrap();
            let back = spec.value_from_angle(a).unwrap();
            let close = (back - v).abs() < 1e-9
                || (spec.scale.wraps && (back - v).abs() > spec.scale.max - spec.scale.min - 1e-9);
            prop_assert!(close, "{} {v} -> {a} -> {back}", spec.name);
        }

        #[test]
        fn angle_value_round_trip(t in 0.0f64..1.0, which in 0usize..6, turns in -2i32..3) {
            let spec = if which == 5 { piecewise() } else { builtins()[which].clone() };
            let a = spec.start_angle_deg() + t * (spec.end_angle_deg() - spec.start_angle_deg());
            let shifted = a + 360.0 * turns as f64;
            let v = spec.value_from_angle(shifted).unwrap();
            let back = spec.angle_from_value(v).unwrap();
            prop_assert!((back - a).abs() < 1e-7, "{} {a} -> {v} -> {back}", spec.name);
        }
    }
}
