//! Datasets: folders of rendered images with one `labels.jsonl` line per image.
//!
//! - `detect`: wide 768x432 views from 1-5 m (a tenth zoomed in), gauges of random designs
//!   (and a quarter built-in types), negatives without any gauge, slight and serious
//!   occlusion, extra gauges.
//! - `read`: zoomed views after camera alignment, the dial filling most of the frame.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use gaugebot_gauge::GaugeSpec;
use serde::{Deserialize, Serialize};

use crate::design::DesignFamily;
use crate::error::SimError;
use crate::generate::{GaugeChoice, Occlusion, SceneRequest, View};
use crate::lighting::LightingScene;
use crate::render::RenderOptions;
use crate::rng::{Rng, mix64};
use crate::truth::{CameraTruth, GaugeTruth};

/// What a dataset is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Task {
    /// Wide views for the detector.
    Detect,
    /// Zoomed views for the reader.
    Read,
}

/// How to make a dataset.
#[derive(Debug, Clone)]
pub struct DatasetConfig {
    /// Task.
    pub task: Task,
    /// Number of images.
    pub count: usize,
    /// Seed of the whole set.
    pub seed: u64,
    /// Gauge type for every image; `None` draws them (see the module docs).
    pub gauge: Option<GaugeSpec>,
    /// Gauge types the read task cycles through when `gauge` is `None`.
    pub read_types: Vec<GaugeSpec>,
    /// Families of random designs for the detect task (empty = all).
    pub families: Vec<DesignFamily>,
    /// Round non-gauge objects added to every detect frame beyond the usual clutter
    /// (hard negatives; see [`SceneRequest::round_decoys`]). 0 leaves the frames as they were.
    pub round_decoys: usize,
    /// Renderer quality.
    pub render: RenderOptions,
}

/// One line of `labels.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelLine {
    /// Image file name, relative to the dataset folder.
    pub file: String,
    /// Seed of this image (`gaugebot render scene --seed` with the same request redraws it).
    pub seed: u64,
    /// Lighting scene.
    pub lighting: LightingScene,
    /// Occlusion level asked of the generator.
    pub occlusion: Occlusion,
    /// Camera state.
    pub camera: CameraTruth,
    /// Every gauge with a visible part.
    pub gauges: Vec<GaugeTruth>,
}

/// The seed and scene request of image `index` of a dataset.
pub fn image_request(config: &DatasetConfig, index: usize) -> (u64, SceneRequest) {
    let seed = mix64(config.seed ^ mix64(index as u64 + 1));
    let mut rng = Rng::derive(seed, 0xda7a);
    let mut request = SceneRequest::default();
    match config.task {
        Task::Detect => {
            // Mostly wide views; some zoomed ones so the detector also knows a gauge that
            // fills the frame, as the servo meets it on its last steps.
            request.view = if rng.chance(0.1) {
                View::Zoomed
            } else {
                View::Wide
            };
            request.gauge = match &config.gauge {
                Some(spec) => GaugeChoice::Spec(Box::new(spec.clone())),
                None if rng.chance(0.12) => GaugeChoice::Nothing,
                None if rng.chance(0.25) && !config.read_types.is_empty() => {
                    GaugeChoice::Spec(Box::new(rng.pick(&config.read_types).clone()))
                }
                None => GaugeChoice::Random(config.families.clone()),
            };
            let u = rng.unit();
            request.occlusion = Some(if u < 0.7 {
                Occlusion::None
            } else if u < 0.9 {
                Occlusion::Slight
            } else {
                Occlusion::Serious
            });
            request.extra_gauges = if rng.chance(0.15) {
                1 + rng.below(2)
            } else {
                0
            };
            request.extra_families = config.families.clone();
            request.round_decoys = config.round_decoys;
        }
        Task::Read => {
            request.view = View::Zoomed;
            let spec = match &config.gauge {
                Some(spec) => spec.clone(),
                None => config.read_types[index % config.read_types.len().max(1)].clone(),
            };
            request.gauge = GaugeChoice::Spec(Box::new(spec));
            request.occlusion = Some(Occlusion::None);
        }
    }
    (seed, request)
}

/// Renders the dataset into `out`, calling `progress(done)` after each image. Refuses to
/// write into a folder that already holds `labels.jsonl` unless `overwrite`.
pub fn write_dataset(
    config: &DatasetConfig,
    out: &Path,
    overwrite: bool,
    progress: &dyn Fn(usize),
) -> Result<usize, SimError> {
    if config.task == Task::Read && config.gauge.is_none() && config.read_types.is_empty() {
        return Err(SimError::BadRequest(
            "the read task needs at least one gauge type".into(),
        ));
    }
    let io = |path: &Path| {
        let path: PathBuf = path.to_path_buf();
        move |source| SimError::Io { path, source }
    };
    fs::create_dir_all(out).map_err(io(out))?;
    let labels_path = out.join("labels.jsonl");
    if labels_path.exists() && !overwrite {
        return Err(SimError::BadRequest(format!(
            "{} already exists; pass --overwrite to replace the dataset",
            labels_path.display()
        )));
    }
    let mut labels = fs::File::create(&labels_path).map_err(io(&labels_path))?;
    let digits = config.count.max(1).to_string().len().max(5);
    for index in 0..config.count {
        let (seed, request) = image_request(config, index);
        let frame = crate::render_frame(seed, &request, &config.render)?;
        let file = format!("{index:0digits$}.jpg");
        let path = out.join(&file);
        save_jpeg(&frame.image, &path)?;
        let line = LabelLine {
            file,
            seed,
            lighting: frame.truth.lighting,
            occlusion: request.occlusion.unwrap_or(Occlusion::None),
            camera: frame.truth.camera,
            gauges: frame.truth.gauges,
        };
        let text = serde_json::to_string(&line).expect("labels serialise to JSON");
        writeln!(labels, "{text}").map_err(io(&labels_path))?;
        progress(index + 1);
    }
    labels.flush().map_err(io(&labels_path))?;
    Ok(config.count)
}

/// Saves an image as a high-quality JPEG. The camera model already applied its own JPEG
/// compression; this second pass at quality 98 changes little.
fn save_jpeg(image: &image::RgbImage, path: &Path) -> Result<(), SimError> {
    let file = fs::File::create(path).map_err(|source| SimError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut writer = std::io::BufWriter::new(file);
    let encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut writer, 98);
    image
        .write_with_encoder(encoder)
        .map_err(|e| SimError::Encode {
            message: e.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detect_frames_draw_every_gauge_from_the_dataset_families() {
        let config = DatasetConfig {
            task: Task::Detect,
            count: 200,
            seed: 3,
            gauge: None,
            read_types: Vec::new(),
            families: vec![DesignFamily::PanelMeter, DesignFamily::MeterDial],
            round_decoys: 0,
            render: RenderOptions::default(),
        };
        let mut with_extras = 0;
        for i in 0..config.count {
            let (seed, request) = image_request(&config, i);
            let scene = crate::generate(seed, &request).scene;
            with_extras += usize::from(request.extra_gauges > 0);
            for g in &scene.gauges {
                assert!(
                    g.spec.description == "random panel-meter design"
                        || g.spec.description == "random meter-dial design",
                    "image {i}: {}",
                    g.spec.description
                );
            }
        }
        assert!(with_extras > 10, "{with_extras} images with extra gauges");
    }
}
