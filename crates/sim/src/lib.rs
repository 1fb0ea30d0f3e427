//! The camera-and-scene simulator: what an inspection robot's pan-tilt-zoom camera sees of
//! gauges on walls, cabinets and pipe racks, with exact ground truth.
//!
//! - [`generate`]: a [`Scene`] and [`CameraRig`] from a seed and a [`SceneRequest`] (wide
//!   views for detection, zoomed views for reading, or an explicit head pose).
//! - [`render`]: a ray caster through the PTZ camera's lens model (pinhole, zoom, radial
//!   distortion), with shadows, pointer parallax, cover-glass reflection and glare.
//! - [`sensor`]: defocus and motion blur, vignetting, exposure, noise, demosaicing, white
//!   balance, JPEG.
//! - [`truth`]: bounding box, pivot, visible share and face-to-image homography per gauge.
//! - [`dataset`]: image folders with `labels.jsonl` for detection and reading.
//!
//! Everything derives from a seed; the same seed gives byte-identical images whatever the
//! number of threads.
//!
//! ```no_run
//! use gaugebot_sim::{render_frame, RenderOptions, SceneRequest};
//! let frame = render_frame(7, &SceneRequest::default(), &RenderOptions::default()).unwrap();
//! frame.image.save("scene.png").unwrap();
//! ```

pub mod dataset;
pub mod design;
pub mod error;
pub mod generate;
pub mod lighting;
pub mod noise;
pub mod radiance;
pub mod render;
pub mod rng;
pub mod scene;
pub mod sensor;
pub mod shape;
pub mod texture;
pub mod truth;

pub use design::{DesignFamily, GENERIC_GAUGE_TYPE};
pub use error::SimError;
pub use generate::{GaugeChoice, Generated, Occlusion, SceneRequest, View, generate};
pub use lighting::LightingScene;
pub use render::{CameraRig, PreparedScene, RenderOptions, render_radiance};
pub use scene::Scene;
pub use truth::{FrameTruth, GaugeTruth};

/// A rendered frame with its ground truth.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The picture.
    pub image: image::RgbImage,
    /// What is in it.
    pub truth: FrameTruth,
    /// The scene and camera that made it.
    pub generated: Generated,
}

/// Generates, renders and labels the frame for `seed`.
pub fn render_frame(
    seed: u64,
    request: &SceneRequest,
    options: &RenderOptions,
) -> Result<Frame, SimError> {
    let generated = generate(seed, request);
    let prepared = PreparedScene::new(&generated.scene, options)?;
    let radiance = render_radiance(&prepared, &generated.rig, options, seed);
    let image = sensor::capture(
        &radiance,
        &generated.rig.effects,
        rng::mix64(seed ^ 0x00ca_3e5a),
    )?;
    let truth = truth::frame_truth(&generated.scene, &prepared, &generated.rig, seed);
    Ok(Frame {
        image,
        truth,
        generated,
    })
}
