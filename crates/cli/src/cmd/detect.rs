//! `gaugebot detect`: find gauges in each image; a bad file gives its own error line and the
//! batch goes on.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use gaugebot_detect::boxes::BoxPx;
use gaugebot_detect::{DetectOptions, Detection, Detector, INPUT_SIDE_RANGE_PX};
use gaugebot_read::decode::{DecodeLimits, load_rgb};
use serde::Serialize;

use crate::args::DetectArgs;

/// Where the committed weights are: `$GAUGEBOT_DETECTOR`, else `models/detector.gbdw` in the
/// working directory, else in the source tree this binary was built from.
pub fn default_weights() -> PathBuf {
    if let Some(p) = std::env::var_os("GAUGEBOT_DETECTOR") {
        return PathBuf::from(p);
    }
    let local = PathBuf::from("models/detector.gbdw");
    if local.exists() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/detector.gbdw")
}

/// Loads the detector of `--weights` or the default.
pub fn load_detector(weights: Option<&Path>, options: DetectOptions) -> anyhow::Result<Detector> {
    let path = weights
        .map(Path::to_path_buf)
        .unwrap_or_else(default_weights);
    Detector::load(&path, options)
        .with_context(|| format!("cannot load the detector from {}", path.display()))
}

#[derive(Serialize)]
struct JsonDetection {
    bbox_px: [f32; 4],
    score: f32,
    gauge_type: String,
    type_probability: f32,
}

#[derive(Serialize)]
struct Line {
    file: String,
    detections: Vec<JsonDetection>,
    time_ms: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
}

/// Detects in every image and prints one line each.
pub fn run(args: &DetectArgs) -> anyhow::Result<()> {
    if !(0.0..=1.0).contains(&args.threshold) {
        anyhow::bail!("--threshold must be within 0..1");
    }
    check_input_sides(args.input, args.min_input)?;
    check_max_inside(args.max_inside)?;
    check_nms_iou(args.nms_iou)?;
    let detector = load_detector(
        args.weights.as_deref(),
        DetectOptions {
            threshold: args.threshold,
            input_long_side_px: args.input,
            min_input_long_side_px: args.min_input,
            max_inside: args.max_inside,
            nms_iou: args.nms_iou,
            ..DetectOptions::default()
        },
    )?;
    if let Some(dir) = &args.annotate {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let limits = DecodeLimits::default();
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for path in &args.images {
        let file = path.display().to_string();
        let line = match load_rgb(path, &limits) {
            Err(e) => Line {
                file,
                detections: Vec::new(),
                time_ms: 0.0,
                error: Some(format!("{e:#}")),
            },
            Ok(image) => {
                let began = Instant::now();
                let found = detector.detect(&image);
                let time_ms = began.elapsed().as_secs_f64() * 1e3;
                if let Some(dir) = &args.annotate {
                    let drawn = draw(&image, &found);
                    let stem = path
                        .file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_else(|| "image".into());
                    super::save_image(&drawn, &dir.join(format!("{stem}.detections.png")))?;
                }
                Line {
                    file,
                    detections: found.iter().map(json_of).collect(),
                    time_ms,
                    error: None,
                }
            }
        };
        if args.json {
            writeln!(out, "{}", serde_json::to_string(&line)?)?;
        } else if let Some(e) = &line.error {
            writeln!(out, "{}\terror\t{e}", line.file)?;
        } else {
            let boxes: Vec<String> = line
                .detections
                .iter()
                .map(|d| {
                    let [x, y, w, h] = d.bbox_px;
                    format!(
                        "{} {:.2} [{x:.0} {y:.0} {w:.0} {h:.0}]",
                        d.gauge_type, d.score
                    )
                })
                .collect();
            writeln!(
                out,
                "{}\t{} found\t{:.1} ms\t{}",
                line.file,
                line.detections.len(),
                line.time_ms,
                boxes.join("; ")
            )?;
        }
    }
    Ok(())
}

fn json_of(d: &Detection) -> JsonDetection {
    JsonDetection {
        bbox_px: d.bbox_px.xywh().map(|v| (v * 10.0).round() / 10.0),
        score: (d.score * 1e4).round() / 1e4,
        gauge_type: d.gauge_type.clone(),
        type_probability: (d.type_probability * 1e4).round() / 1e4,
    }
}

/// The image with each detection's box drawn.
pub fn draw(image: &image::RgbImage, found: &[Detection]) -> image::RgbImage {
    let mut out = image.clone();
    for d in found {
        draw_box(&mut out, &d.bbox_px, image::Rgb([40, 255, 60]));
    }
    out
}

/// Draws a box's outline, two pixels wide, clipped to the image.
pub fn draw_box(out: &mut image::RgbImage, b: &BoxPx, colour: image::Rgb<u8>) {
    if out.width() == 0 || out.height() == 0 {
        return;
    }
    let (x_max, y_max) = (out.width() - 1, out.height() - 1);
    // A box wholly outside leaves the ranges empty.
    let (x0, y0) = (b.x.max(0.0) as u32, b.y.max(0.0) as u32);
    let (x1, y1) = (
        ((b.x + b.w) as u32).min(x_max),
        ((b.y + b.h) as u32).min(y_max),
    );
    for t in 0..2u32 {
        for x in x0..=x1 {
            for y in [y0.saturating_add(t).min(y1), y1.saturating_sub(t).max(y0)] {
                out.put_pixel(x, y, colour);
            }
        }
        for y in y0..=y1 {
            for x in [x0.saturating_add(t).min(x1), x1.saturating_sub(t).max(x0)] {
                out.put_pixel(x, y, colour);
            }
        }
    }
}

/// `--max-inside` must be a share.
pub fn check_max_inside(share: f32) -> anyhow::Result<()> {
    if !(0.0..=1.0).contains(&share) {
        anyhow::bail!("--max-inside must be within 0..1");
    }
    Ok(())
}

/// `--nms-iou` must be an overlap above 0 (at 0 every box would suppress its neighbours
/// however far apart) and at most 1.
pub fn check_nms_iou(iou: f32) -> anyhow::Result<()> {
    if !(iou > 0.0 && iou <= 1.0) {
        anyhow::bail!("--nms-iou must be above 0 and at most 1");
    }
    Ok(())
}

/// `--input` and `--min-input` as the detector accepts them.
pub fn check_input_sides(input: usize, min_input: usize) -> anyhow::Result<()> {
    for (flag, side) in [("--input", input), ("--min-input", min_input)] {
        if !INPUT_SIDE_RANGE_PX.contains(&side) {
            let (lo, hi) = INPUT_SIDE_RANGE_PX.into_inner();
            anyhow::bail!("{flag} must be {lo} to {hi} px (got {side})");
        }
    }
    Ok(())
}
