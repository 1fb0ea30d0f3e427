//! The built-in gauge types, shipped as TOML files in this crate's `specs/` folder.

use crate::error::GaugeError;
use crate::spec::GaugeSpec;

/// Name and TOML text of every built-in type, in listing order.
pub const BUILTIN_SPECS: [(&str, &str); 5] = [
    ("paper-type1", include_str!("../specs/paper-type1.toml")),
    ("paper-type2", include_str!("../specs/paper-type2.toml")),
    ("paper-type3", include_str!("../specs/paper-type3.toml")),
    (
        "water-meter-dial",
        include_str!("../specs/water-meter-dial.toml"),
    ),
    ("psi-200", include_str!("../specs/psi-200.toml")),
];

/// Names of the built-in types.
pub fn builtin_names() -> Vec<String> {
    BUILTIN_SPECS.iter().map(|(n, _)| n.to_string()).collect()
}

/// The built-in type with this name; the error lists the known names.
pub fn builtin(name: &str) -> Result<GaugeSpec, GaugeError> {
    let (_, text) = BUILTIN_SPECS
        .iter()
        .find(|(n, _)| *n == name)
        .ok_or_else(|| GaugeError::UnknownGauge {
            name: name.to_string(),
            known: builtin_names(),
        })?;
    GaugeSpec::from_toml_str(text, name)
}

/// Every built-in type, in listing order.
pub fn builtins() -> Vec<GaugeSpec> {
    BUILTIN_SPECS
        .iter()
        .map(|(n, _)| builtin(n).expect("built-in specs are valid (tested)"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_parses_and_is_named_as_listed() {
        for (name, _) in BUILTIN_SPECS {
            let spec = builtin(name).unwrap();
            assert_eq!(spec.name, name);
        }
    }

    #[test]
    fn unknown_name_lists_the_known_ones() {
        let err = builtin("paper-type9").unwrap_err().to_string();
        assert!(err.contains("paper-type9"), "{err}");
        for (name, _) in BUILTIN_SPECS {
            assert!(err.contains(name), "{err}");
        }
    }

    #[test]
    fn paper_types_have_the_papers_divisions() {
        let div = |n: &str| builtin(n).unwrap().scale.minor_division;
        assert_eq!(div("paper-type1"), 0.02);
        assert_eq!(div("paper-type2"), 0.2);
        assert_eq!(div("paper-type3"), 0.2);
        let t3 = builtin("paper-type3").unwrap();
        assert_eq!((t3.scale.min, t3.scale.max), (0.0, 10.0));
    }

    #[test]
    fn psi_200_converts_the_published_calibration() {
        // Published: 0 psi at 45 deg, 200 psi at 315 deg, clockwise from straight down.
        let spec = builtin("psi-200").unwrap();
        let ours = |from_down_deg: f64| from_down_deg + 180.0;
        let a0 = spec.angle_from_value(0.0).unwrap();
        let a1 = spec.angle_from_value(200.0).unwrap();
        assert!(((ours(45.0) - a0).rem_euclid(360.0)).abs() < 1e-9);
        assert!(((ours(315.0) - a1).rem_euclid(360.0)).abs() < 1e-9);
    }
}
