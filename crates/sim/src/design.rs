//! Random gauge designs far beyond the built-in types, so that a detector trained on
//! simulated frames finds gauges it has never seen: face and tick styles, fonts, bezels,
//! square housings, pointer shapes, colour bands, scales and sizes.
//!
//! Designs come in families; some can be held out of training to measure generalisation.

use gaugebot_gauge::GaugeSpec;
use gaugebot_gauge::spec::{
    Color, ColorBand, Face, FontFamily, Housing, HousingShape, HubPlate, Label, Pointer,
    PointerShape, Scale, SecondScale, Template, TickStyle,
};
use serde::{Deserialize, Serialize};

use crate::rng::Rng;

/// The type name of every random design: the detector's class for gauges it does not know
/// by name.
pub const GENERIC_GAUGE_TYPE: &str = "gauge";

/// A family of gauge designs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DesignFamily {
    /// Panel ammeters and voltmeters: white face, black ticks, 90-270 deg sweeps.
    PanelMeter,
    /// Square-housed panel meters with a round window.
    SquareMeter,
    /// Process pressure gauges: white face, red or green bands, chrome or black bezel.
    Pressure,
    /// Dark-faced gauges with light ticks and numerals.
    DarkFace,
    /// Bimetal thermometers: large numerals, unit in degrees, tapered pointer.
    Thermometer,
    /// Aged or coloured faces (cream, yellow, light blue) with serif fonts.
    Vintage,
    /// Printed meter dials without a bezel (the sub-dials of water and gas meters): a full
    /// turn 0-10, big numerals, a red teardrop or needle, nothing around the face but a thin
    /// printed circle or a flush edge.
    MeterDial,
}

impl DesignFamily {
    /// Every family.
    pub const ALL: [DesignFamily; 7] = [
        DesignFamily::PanelMeter,
        DesignFamily::SquareMeter,
        DesignFamily::Pressure,
        DesignFamily::DarkFace,
        DesignFamily::Thermometer,
        DesignFamily::Vintage,
        DesignFamily::MeterDial,
    ];

    /// Kebab-case name.
    pub fn name(self) -> &'static str {
        match self {
            DesignFamily::PanelMeter => "panel-meter",
            DesignFamily::SquareMeter => "square-meter",
            DesignFamily::Pressure => "pressure",
            DesignFamily::DarkFace => "dark-face",
            DesignFamily::Thermometer => "thermometer",
            DesignFamily::Vintage => "vintage",
            DesignFamily::MeterDial => "meter-dial",
        }
    }

    /// Parses a name given by [`DesignFamily::name`].
    pub fn from_name(name: &str) -> Option<DesignFamily> {
        DesignFamily::ALL.into_iter().find(|f| f.name() == name)
    }
}

fn gray(rng: &mut Rng, lo: f64, hi: f64) -> Color {
    let v = (rng.range(lo, hi) * 255.0) as u8;
    Color([v, v, v])
}

fn jitter_color(rng: &mut Rng, c: [u8; 3], amount: f64) -> Color {
    Color(c.map(|v| (v as f64 + rng.range(-amount, amount)).clamp(0.0, 255.0) as u8))
}

/// Scale ranges real gauges print: (max, minor division, major division, unit).
const RANGES: [(f64, f64, f64, &str); 12] = [
    (1.0, 0.02, 0.1, "mA"),
    (5.0, 0.1, 1.0, "A"),
    (10.0, 0.2, 1.0, "mA"),
    (16.0, 0.5, 2.0, "bar"),
    (25.0, 0.5, 5.0, "bar"),
    (60.0, 1.0, 10.0, "psi"),
    (100.0, 2.0, 10.0, "kPa"),
    (150.0, 5.0, 25.0, "V"),
    (250.0, 5.0, 50.0, "V"),
    (300.0, 10.0, 50.0, "psi"),
    (1.6, 0.05, 0.2, "MPa"),
    (4.0, 0.1, 0.5, "MPa"),
];

/// A random gauge design of `family`; `name` becomes the spec's name.
pub fn random_design(family: DesignFamily, rng: &mut Rng, name: &str) -> GaugeSpec {
    if family == DesignFamily::MeterDial {
        return random_meter_dial(rng, name);
    }
    let (max, minor, major, unit) = *rng.pick(&RANGES);
    let (max, minor, major, unit) = if family == DesignFamily::Thermometer {
        let (m, mi, ma) = *rng.pick(&[(120.0, 2.0, 20.0), (50.0, 1.0, 10.0), (200.0, 5.0, 50.0)]);
        (m, mi, ma, "\u{b0}C")
    } else {
        (max, minor, major, unit)
    };
    let sweep = match family {
        DesignFamily::PanelMeter => *rng.pick(&[90.0, 100.0, 240.0, 270.0]),
        DesignFamily::SquareMeter => *rng.pick(&[90.0, 100.0, 240.0]),
        _ => *rng.pick(&[240.0, 270.0, 270.0, 300.0]),
    };
    let start = -sweep / 2.0 + rng.range(-5.0, 5.0);
    let dial_diameter_mm = match family {
        DesignFamily::Thermometer => rng.range(80.0, 150.0),
        DesignFamily::SquareMeter => rng.range(60.0, 110.0),
        _ => rng.range(50.0, 160.0),
    };
    let r = dial_diameter_mm / 2.0;
    let dark = family == DesignFamily::DarkFace;
    let face_color = match family {
        DesignFamily::DarkFace => gray(rng, 0.05, 0.2),
        DesignFamily::Vintage => *rng.pick(&[
            Color([236, 226, 196]),
            Color([240, 230, 170]),
            Color([205, 222, 235]),
            Color([228, 214, 190]),
        ]),
        _ => jitter_color(rng, [246, 246, 242], 8.0),
    };
    let ink = if dark {
        gray(rng, 0.85, 1.0)
    } else {
        gray(rng, 0.0, 0.15)
    };
    let tick_color = if family == DesignFamily::Pressure && rng.chance(0.3) {
        Color([190, 30, 30])
    } else {
        ink
    };
    let mut bands = Vec::new();
    if matches!(family, DesignFamily::Pressure | DesignFamily::Thermometer) && rng.chance(0.6) {
        let from = (max * rng.range(0.7, 0.85) / minor).round() * minor;
        bands.push(ColorBand {
            from,
            to: max,
            color: Color([200, 30, 30]),
        });
        if rng.chance(0.4) {
            bands.push(ColorBand {
                from: 0.0,
                to: (from * 0.8 / minor).round() * minor,
                color: Color([40, 160, 60]),
            });
        }
    }
    let font = *rng.pick(&match family {
        DesignFamily::Vintage => [FontFamily::Serif, FontFamily::Serif, FontFamily::Sans],
        DesignFamily::Thermometer => [
            FontFamily::SansBold,
            FontFamily::Sans,
            FontFamily::Condensed,
        ],
        _ => [
            FontFamily::Sans,
            FontFamily::SansBold,
            FontFamily::Condensed,
        ],
    });
    let tick_style = *rng.pick(&[
        TickStyle::Lines,
        TickStyle::Lines,
        TickStyle::Lines,
        TickStyle::Dots,
        TickStyle::Wedges,
    ]);
    let shape = match family {
        DesignFamily::Thermometer => PointerShape::Tapered,
        DesignFamily::PanelMeter | DesignFamily::SquareMeter => *rng.pick(&[
            PointerShape::Needle,
            PointerShape::Needle,
            PointerShape::Arrow,
            PointerShape::Bar,
        ]),
        _ => *rng.pick(&[
            PointerShape::Tapered,
            PointerShape::Needle,
            PointerShape::Bar,
            PointerShape::Arrow,
        ]),
    };
    let pointer_color = if dark {
        *rng.pick(&[
            Color([240, 240, 240]),
            Color([250, 200, 40]),
            Color([230, 60, 40]),
        ])
    } else {
        *rng.pick(&[
            Color([15, 15, 15]),
            Color([15, 15, 15]),
            Color([200, 25, 25]),
            Color([30, 30, 90]),
        ])
    };
    let length_mm = r * rng.range(0.78, 0.93);
    let width_mm = match shape {
        PointerShape::Needle | PointerShape::Arrow => r * rng.range(0.012, 0.03),
        PointerShape::Tapered | PointerShape::Flared => r * rng.range(0.05, 0.1),
        PointerShape::Bar => r * rng.range(0.04, 0.07),
    };
    let mut labels = vec![Label {
        text: unit.to_string(),
        x_mm: 0.0,
        y_mm: r * rng.range(0.25, 0.45) * if sweep > 180.0 { 1.0 } else { -1.0 },
        size_mm: r * rng.range(0.08, 0.14),
    }];
    if rng.chance(0.5) {
        labels.push(Label {
            text: rng
                .pick(&["CL 1.5", "CLASS 1.6", "EN 837-1", "DC", "AC", "1.0", "IP65"])
                .to_string(),
            x_mm: r * rng.range(-0.3, 0.3),
            y_mm: r * rng.range(0.5, 0.6),
            size_mm: r * rng.range(0.05, 0.08),
        });
    }
    let numeral_step = if (max / major) > 12.0 {
        major * 2.0
    } else {
        major
    };
    let n_numerals = (max / numeral_step).round() as usize;
    let numerals = (0..=n_numerals).map(|i| i as f64 * numeral_step).collect();
    let housing_shape = if family == DesignFamily::SquareMeter {
        HousingShape::Square
    } else {
        HousingShape::Round
    };
    let housing_color = *rng.pick(&[
        Color([30, 30, 32]),
        Color([200, 200, 205]),
        Color([170, 170, 175]),
        Color([60, 60, 65]),
        Color([120, 20, 20]),
        Color([235, 235, 230]),
    ]);
    let mut spec = GaugeSpec {
        name: name.to_string(),
        unit: unit.to_string(),
        description: format!("random {} design", family.name()),
        dial_diameter_mm,
        scale: Scale {
            min: 0.0,
            max,
            min_angle_deg: Some(start),
            max_angle_deg: Some(start + sweep),
            points: Vec::new(),
            minor_division: minor,
            major_division: major,
            numerals,
            numeral_decimals: None,
            wraps: false,
        },
        pointer: Pointer {
            shape,
            color: pointer_color,
            length_mm,
            width_mm,
            tail_mm: if rng.chance(0.6) {
                r * rng.range(0.1, 0.3)
            } else {
                0.0
            },
            tail_width_mm: width_mm * rng.range(1.0, 2.5),
            hub_diameter_mm: r * rng.range(0.08, 0.18),
            hub_color: if rng.chance(0.3) {
                Some(gray(rng, 0.1, 0.7))
            } else {
                None
            },
            lift_mm: r * rng.range(0.03, 0.08),
            hub_plate: None,
        },
        face: Face {
            color: face_color,
            tick_color,
            text_color: ink,
            scale_radius: rng.range(0.82, 0.94),
            major_tick_mm: r * rng.range(0.1, 0.16),
            minor_tick_mm: r * rng.range(0.05, 0.09),
            major_tick_width_mm: r * rng.range(0.012, 0.025),
            minor_tick_width_mm: r * rng.range(0.006, 0.012),
            tick_style,
            arc: rng.chance(0.6),
            numeral_radius: rng.range(0.58, 0.7),
            numeral_mm: r * rng.range(0.09, 0.15),
            font,
            bands,
            labels,
            second_scale: None,
        },
        housing: Housing {
            shape: housing_shape,
            color: housing_color,
            bezel_width_mm: r * rng.range(0.06, 0.22),
            depth_mm: r * rng.range(0.12, 0.3),
        },
        template: Template::Drawn,
    };
    // Drawn last so that families without second scales keep their designs for a seed.
    let second_scale_chance = match family {
        DesignFamily::Pressure => 0.45,
        DesignFamily::Vintage => 0.2,
        DesignFamily::PanelMeter => 0.15,
        _ => 0.0,
    };
    if second_scale_chance > 0.0 && rng.chance(second_scale_chance) {
        let color = if rng.chance(0.5) { ink } else { tick_color };
        spec.face.second_scale = random_second_scale(rng, &spec, color);
    }
    spec
}

/// A printed meter dial: one turn 0-10 from 12 o'clock, numerals 0-9, a red pointer (a
/// broad teardrop on a large hub, a wedge under a metal plate, a flared blade, or a
/// needle), and no bezel (or a hairline flush edge), so that nothing but the printed face
/// tells it from the panel.
fn random_meter_dial(rng: &mut Rng, name: &str) -> GaugeSpec {
    let dial_diameter_mm = rng.range(40.0, 130.0);
    let r = dial_diameter_mm / 2.0;
    let face_color = if rng.chance(0.2) {
        *rng.pick(&[
            Color([214, 234, 232]),
            Color([236, 232, 214]),
            Color([222, 226, 232]),
        ])
    } else {
        jitter_color(rng, [244, 244, 240], 10.0)
    };
    let ink = gray(rng, 0.0, 0.25);
    let red = *rng.pick(&[
        Color([224, 32, 16]),
        Color([200, 25, 25]),
        Color([232, 64, 40]),
    ]);
    // The real meters' pointers: a broad teardrop grown out of a large hub, often as wide
    // as the hub; a long wedge, darker, mostly under a metal plate across its hub; a blade
    // that flares out to a blunt end; or a thin needle.
    let style = rng.range(0.0, 1.0);
    let pointer = if style < 0.45 {
        let hub_diameter_mm = r * rng.range(0.45, 0.8);
        let width_mm = hub_diameter_mm * rng.range(0.6, 1.0);
        Pointer {
            shape: PointerShape::Tapered,
            color: red,
            length_mm: r * rng.range(0.6, 0.85),
            width_mm,
            tail_mm: 0.0,
            tail_width_mm: width_mm,
            hub_diameter_mm,
            hub_color: Some(red),
            lift_mm: r * rng.range(0.02, 0.06),
            hub_plate: None,
        }
    } else if style < 0.7 {
        let width_mm = r * rng.range(0.6, 0.95);
        let color = jitter_color(rng, [196, 26, 22], 16.0);
        let hub_plate = rng.chance(0.75).then(|| HubPlate {
            length_mm: r * rng.range(0.55, 0.8),
            width_mm: r * rng.range(0.28, 0.42),
            offset_mm: r * rng.range(0.0, 0.15),
            color: if rng.chance(0.7) {
                jitter_color(rng, [200, 170, 90], 20.0)
            } else {
                jitter_color(rng, [196, 196, 188], 16.0)
            },
        });
        Pointer {
            shape: PointerShape::Tapered,
            color,
            length_mm: r * rng.range(0.8, 0.98),
            width_mm,
            tail_mm: 0.0,
            tail_width_mm: width_mm,
            hub_diameter_mm: r * rng.range(0.5, 0.75),
            hub_color: Some(color),
            lift_mm: r * rng.range(0.02, 0.06),
            hub_plate,
        }
    } else if style < 0.85 {
        let width_mm = r * rng.range(0.3, 0.55);
        Pointer {
            shape: PointerShape::Flared,
            color: red,
            length_mm: r * rng.range(0.65, 0.85),
            width_mm,
            tail_mm: 0.0,
            tail_width_mm: width_mm,
            hub_diameter_mm: r * rng.range(0.2, 0.4),
            hub_color: Some(red),
            lift_mm: r * rng.range(0.02, 0.06),
            hub_plate: None,
        }
    } else {
        let width_mm = r * rng.range(0.03, 0.07);
        Pointer {
            shape: *rng.pick(&[
                PointerShape::Tapered,
                PointerShape::Needle,
                PointerShape::Bar,
            ]),
            color: red,
            length_mm: r * rng.range(0.7, 0.9),
            width_mm,
            tail_mm: r * rng.range(0.0, 0.25),
            tail_width_mm: width_mm * rng.range(1.0, 2.0),
            hub_diameter_mm: r * rng.range(0.1, 0.22),
            hub_color: Some(if rng.chance(0.5) { ink } else { red }),
            lift_mm: r * rng.range(0.02, 0.06),
            hub_plate: None,
        }
    };
    let mut labels = Vec::new();
    if rng.chance(0.5) {
        let text = rng.pick(&["x0.1", "x0.01", "x0.001", "x0.0001", "x10", "x1"]);
        labels.push(Label {
            text: text.to_string(),
            x_mm: r * rng.range(-0.1, 0.1),
            y_mm: r * rng.range(0.3, 0.4) * if rng.chance(0.5) { 1.0 } else { -1.0 },
            size_mm: r * rng.range(0.1, 0.15),
        });
    }
    let minor_division = *rng.pick(&[0.2, 0.5, 0.5, 1.0]);
    // Without a bezel the housing is only the flush body's side; with one, a hairline edge
    // in the panel's colour or the ink's.
    let bezel_width_mm = if rng.chance(0.5) {
        0.0
    } else {
        r * rng.range(0.01, 0.05)
    };
    let housing_color = if rng.chance(0.6) {
        jitter_color(rng, [225, 225, 222], 25.0)
    } else {
        *rng.pick(&[
            Color([30, 30, 32]),
            Color([60, 60, 65]),
            Color([40, 60, 110]),
        ])
    };
    GaugeSpec {
        name: name.to_string(),
        unit: "dial units".to_string(),
        description: format!("random {} design", DesignFamily::MeterDial.name()),
        dial_diameter_mm,
        scale: Scale {
            min: 0.0,
            max: 10.0,
            min_angle_deg: Some(0.0),
            max_angle_deg: Some(360.0),
            points: Vec::new(),
            minor_division,
            major_division: 1.0,
            numerals: (0..10).map(f64::from).collect(),
            numeral_decimals: None,
            wraps: true,
        },
        pointer,
        face: Face {
            color: face_color,
            tick_color: ink,
            text_color: ink,
            scale_radius: rng.range(0.9, 0.98),
            major_tick_mm: r * rng.range(0.08, 0.16),
            minor_tick_mm: r * rng.range(0.04, 0.08),
            major_tick_width_mm: r * rng.range(0.02, 0.04),
            minor_tick_width_mm: r * rng.range(0.01, 0.02),
            tick_style: *rng.pick(&[
                TickStyle::Lines,
                TickStyle::Lines,
                TickStyle::Wedges,
                TickStyle::Dots,
            ]),
            arc: rng.chance(0.7),
            numeral_radius: rng.range(0.6, 0.74),
            numeral_mm: r * rng.range(0.2, 0.36),
            font: *rng.pick(&[
                FontFamily::Sans,
                FontFamily::SansBold,
                FontFamily::Condensed,
            ]),
            bands: Vec::new(),
            labels,
            second_scale: None,
        },
        housing: Housing {
            shape: HousingShape::Round,
            color: housing_color,
            bezel_width_mm,
            depth_mm: if bezel_width_mm > 0.0 {
                r * rng.range(0.02, 0.06)
            } else {
                0.0
            },
        },
        template: Template::Drawn,
    }
}

/// Second-scale units per main unit for the units that come in pairs on real dials.
fn second_unit_factor(rng: &mut Rng, unit: &str) -> f64 {
    match unit {
        "psi" => 0.0703,
        "bar" => 14.5038,
        "kPa" => 0.145,
        "MPa" => *rng.pick(&[10.0, 145.038]),
        _ => *rng.pick(&[0.5, 2.0, 0.1, 10.0]),
    }
}

/// The smallest of 1, 2 and 5 times a power of ten at least `x`.
fn nice_step(x: f64) -> f64 {
    let p = 10f64.powf(x.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|&s| s >= x * (1.0 - 1e-9))
        .unwrap_or(10.0 * p)
}

/// A second scale inside the main numerals (kg/cm² inside psi), or `None` when the dial
/// leaves no room for one.
fn random_second_scale(rng: &mut Rng, spec: &GaugeSpec, color: Color) -> Option<SecondScale> {
    let r_mm = spec.dial_diameter_mm / 2.0;
    let per_main_unit = second_unit_factor(rng, &spec.unit);
    let major_division = nice_step(spec.scale.max * per_main_unit / rng.range(5.0, 9.0));
    let minor_division = major_division / *rng.pick(&[2.0, 4.0, 5.0, 10.0]);
    let tick_mm = r_mm * rng.range(0.05, 0.09);
    let numeral_mm = r_mm * rng.range(0.06, 0.1);
    // Outer tick ends just inside the main numerals, numerals inside the ticks.
    let radius = spec.face.numeral_radius - (0.8 * spec.face.numeral_mm + 0.02 * r_mm) / r_mm;
    let numeral_radius = radius - (tick_mm + 0.9 * numeral_mm) / r_mm;
    (numeral_radius > 0.25).then_some(SecondScale {
        per_main_unit,
        minor_division,
        major_division,
        radius,
        numeral_radius,
        tick_mm,
        tick_width_mm: r_mm * rng.range(0.01, 0.02),
        numeral_mm,
        color,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_designs_are_valid_specs() {
        let mut rng = Rng::new(5);
        for i in 0..300 {
            let family = DesignFamily::ALL[i % DesignFamily::ALL.len()];
            let spec = random_design(family, &mut rng, "random");
            if let Err(e) = spec.validate() {
                panic!(
                    "{family:?} design {i} invalid: {e}\n{}",
                    spec.to_toml_string()
                );
            }
        }
    }

    #[test]
    fn some_pressure_designs_have_a_second_scale() {
        let mut rng = Rng::new(9);
        let with_second = (0..100)
            .filter(|_| {
                let spec = random_design(DesignFamily::Pressure, &mut rng, "p");
                spec.face.second_scale.is_some()
            })
            .count();
        assert!((20..=60).contains(&with_second), "{with_second}");
        let dark = random_design(DesignFamily::DarkFace, &mut rng, "d");
        assert!(dark.face.second_scale.is_none());
    }

    #[test]
    fn meter_dials_turn_once_with_a_broad_red_pointer_and_mostly_no_bezel() {
        let mut rng = Rng::new(21);
        let designs: Vec<GaugeSpec> = (0..100)
            .map(|_| random_design(DesignFamily::MeterDial, &mut rng, "m"))
            .collect();
        for d in &designs {
            assert!(
                d.scale.wraps && d.scale.max == 10.0,
                "{}",
                d.to_toml_string()
            );
            let [r, g, b] = d.pointer.color.0;
            assert!(r > 160 && g < 80 && b < 60, "{:?}", d.pointer.color);
            assert!(d.housing.bezel_width_mm <= d.dial_diameter_mm * 0.025);
        }
        let bare = designs
            .iter()
            .filter(|d| d.housing.bezel_width_mm == 0.0)
            .count();
        assert!((30..=70).contains(&bare), "{bare}");
        // Most pointers are as broad as the real meters' (a third of the radius or more).
        let broad = designs
            .iter()
            .filter(|d| d.pointer.width_mm >= 0.3 * d.dial_diameter_mm / 2.0)
            .count();
        assert!((70..=95).contains(&broad), "{broad}");
        let flared = designs
            .iter()
            .filter(|d| d.pointer.shape == PointerShape::Flared)
            .count();
        assert!((5..=30).contains(&flared), "{flared}");
        let plated = designs
            .iter()
            .filter(|d| d.pointer.hub_plate.is_some())
            .count();
        assert!((8..=30).contains(&plated), "{plated}");
    }

    #[test]
    fn nice_steps_are_one_two_or_five_times_a_power_of_ten() {
        assert_eq!(nice_step(0.3), 0.5);
        assert_eq!(nice_step(1.0), 1.0);
        assert_eq!(nice_step(1.4), 2.0);
        assert!((nice_step(14.06 / 7.0) - 5.0).abs() < 1e-12);
        assert!((nice_step(0.07) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn families_round_trip_by_name() {
        for f in DesignFamily::ALL {
            assert_eq!(DesignFamily::from_name(f.name()), Some(f));
        }
    }
}
