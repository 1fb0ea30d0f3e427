//! One module per subcommand.

pub mod bench;
pub mod bench_detect;
pub mod bench_labels;
pub mod dataset;
pub mod detect;
pub mod gauges;
pub mod read;
pub mod render;
pub mod train;

use std::path::Path;

use anyhow::Context;
use gaugebot_gauge::GaugeSpec;
use gaugebot_sim::DesignFamily;

use crate::args::GaugeSource;

/// The design families named by `--families`, or an error naming the known ones.
pub fn parse_families(names: &[String]) -> anyhow::Result<Vec<DesignFamily>> {
    names
        .iter()
        .map(|name| {
            DesignFamily::from_name(name).ok_or_else(|| {
                let known: Vec<&str> = DesignFamily::ALL.iter().map(|f| f.name()).collect();
                anyhow::anyhow!(
                    "unknown design family {name:?}; known: {}",
                    known.join(", ")
                )
            })
        })
        .collect()
}

/// The spec named by `--gauge NAME` or `--spec FILE`; `None` if neither was given.
pub fn load_gauge(source: &GaugeSource) -> anyhow::Result<Option<GaugeSpec>> {
    if let Some(name) = &source.gauge {
        return Ok(Some(gaugebot_gauge::builtin(name)?));
    }
    if let Some(path) = &source.spec {
        return Ok(Some(GaugeSpec::from_file(path)?));
    }
    Ok(None)
}

/// Like [`load_gauge`] but one of the two flags is required.
pub fn require_gauge(source: &GaugeSource) -> anyhow::Result<GaugeSpec> {
    load_gauge(source)?.ok_or_else(|| {
        anyhow::anyhow!(
            "give --gauge NAME or --spec FILE (built-in types: {})",
            gaugebot_gauge::builtin_names().join(", ")
        )
    })
}

/// Saves an image, naming the file in any error.
pub fn save_image<P, C>(image: &image::ImageBuffer<P, C>, path: &Path) -> anyhow::Result<()>
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    image
        .save(path)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Writes text to a file, naming the file in any error.
pub fn write_text(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}
