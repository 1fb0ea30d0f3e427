//! `gaugebot gauges`: the built-in gauge types.

use anyhow::Context;
use serde::Serialize;

use crate::args::GaugesArgs;

/// One row of the listing.
#[derive(Serialize)]
struct Row {
    name: String,
    unit: String,
    min: f64,
    max: f64,
    minor_division: f64,
    sweep_deg: f64,
    template: &'static str,
    description: String,
}

/// Prints the table (or JSON lines) and optionally exports the TOML files.
pub fn run(args: &GaugesArgs) -> anyhow::Result<()> {
    let rows: Vec<Row> = gaugebot_gauge::builtins()
        .into_iter()
        .map(|s| Row {
            template: match s.template {
                gaugebot_gauge::spec::Template::Drawn => "drawn",
                gaugebot_gauge::spec::Template::Photo { .. } => "photo",
                gaugebot_gauge::spec::Template::None => "none",
            },
            sweep_deg: s.sweep_deg(),
            name: s.name,
            unit: s.unit,
            min: s.scale.min,
            max: s.scale.max,
            minor_division: s.scale.minor_division,
            description: s.description,
        })
        .collect();
    if args.json {
        for row in &rows {
            println!("{}", serde_json::to_string(row)?);
        }
    } else {
        println!(
            "{:<18} {:<11} {:>12} {:>9} {:>7} {:<8} description",
            "name", "unit", "range", "minor div", "sweep", "template"
        );
        for r in &rows {
            println!(
                "{:<18} {:<11} {:>12} {:>9} {:>6}\u{b0} {:<8} {}",
                r.name,
                r.unit,
                format!("{}..{}", r.min, r.max),
                r.minor_division,
                r.sweep_deg,
                r.template,
                r.description
            );
        }
    }
    if let Some(dir) = &args.export {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        for (name, text) in gaugebot_gauge::builtin::BUILTIN_SPECS {
            super::write_text(&dir.join(format!("{name}.toml")), text)?;
        }
        eprintln!("wrote {} spec files to {}", rows.len(), dir.display());
    }
    Ok(())
}
