//! `gaugebot bench detect`: the detector on simulated test frames from seeds never trained on
//! (ROC and the paper's Table II columns, occlusion as in Table III, designs held out of
//! training), on the real photos, against the HOG-SVM baseline, and its speed.

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use gaugebot_detect::baseline::{HogSvmDetector, HogSvmOptions};
use gaugebot_detect::boxes::{BoxPx, iou};
use gaugebot_detect::eval::{
    FrameResult, GroundTruth, MATCH_IOU, Roc, counts_at, match_frame, point_at, roc,
};
use gaugebot_detect::{DetectOptions, Detection, Detector};
use gaugebot_read::decode::{DecodeLimits, load_rgb};
use gaugebot_sim::dataset::{DatasetConfig, Task, image_request};
use gaugebot_sim::{DesignFamily, GaugeTruth, Occlusion, RenderOptions, render_frame};
use image::RgbImage;
use rayon::prelude::*;
use serde::Serialize;

use super::bench::{default_data_dir, progress, quantile};
use super::detect::draw_box;
use crate::args::BenchDetectArgs;

/// Design families the committed detector was trained on; the others are held out.
pub const TRAINING_FAMILIES: [DesignFamily; 5] = [
    DesignFamily::PanelMeter,
    DesignFamily::SquareMeter,
    DesignFamily::Pressure,
    DesignFamily::DarkFace,
    DesignFamily::MeterDial,
];

/// Gauges smaller than this (pixels, shorter side) or less visible than a quarter do not
/// count either way: the servo never needs them (it zooms in first).
const MIN_COUNTED_SIDE_PX: f64 = 16.0;
const MIN_COUNTED_VISIBLE: f64 = 0.25;
/// The smallest gauge (shorter box side in the wide frame, pixels) the camera alignment is
/// specified for; the bench reports the detector on that range as well as on all gauges.
const SERVO_MIN_SIDE_PX: f32 = 40.0;
/// The paper's false positive rates of Table II.
const PAPER_FPRS: [f64; 7] = [0.005, 0.010, 0.015, 0.020, 0.025, 0.030, 0.035];

#[derive(Serialize)]
struct DetectorRow {
    name: String,
    tpr_at_fpr: Vec<(f64, f64)>,
    tpr_at_threshold: f64,
    false_positives_per_frame: f64,
    median_ms: f64,
    p95_ms: f64,
}

/// How often a found gauge gets the right type.
#[derive(Serialize)]
struct TypeRow {
    set: String,
    found: usize,
    right: usize,
    right_share: f64,
    /// Of the wrong ones, how many were called the generic `gauge` (the rest: another
    /// built-in type).
    wrong_called_generic: usize,
}

#[derive(Serialize)]
struct HitRow {
    set: String,
    gauges: usize,
    found: usize,
    hit_rate: f64,
    false_positives_per_frame: f64,
    note: String,
}

#[derive(Serialize)]
struct Report {
    frames: usize,
    gauges: usize,
    threshold: f32,
    detectors: Vec<DetectorRow>,
    hits: Vec<HitRow>,
    by_size: Vec<HitRow>,
    types: Vec<TypeRow>,
}

struct TestFrame {
    image: RgbImage,
    truths: Vec<GaugeTruth>,
}

/// Runs the benchmark and prints its tables.
pub fn run(args: &BenchDetectArgs) -> anyhow::Result<()> {
    super::detect::check_input_sides(args.input, args.min_input)?;
    super::detect::check_max_inside(args.max_inside)?;
    super::detect::check_nms_iou(args.nms_iou)?;
    let detector = super::detect::load_detector(
        args.weights.as_deref(),
        DetectOptions {
            input_long_side_px: args.input,
            min_input_long_side_px: args.min_input,
            max_inside: args.max_inside,
            nms_iou: args.nms_iou,
            ..DetectOptions::default()
        },
    )?;
    let threshold = detector.options().threshold;
    let n = args.count.max(4);
    let builtins = gaugebot_gauge::builtins();
    let seen = DatasetConfig {
        task: Task::Detect,
        count: n,
        seed: args.seed,
        gauge: None,
        read_types: builtins,
        families: TRAINING_FAMILIES.to_vec(),
        round_decoys: 0,
        render: RenderOptions::default(),
    };
    let held_out: Vec<DesignFamily> = DesignFamily::ALL
        .iter()
        .copied()
        .filter(|f| !TRAINING_FAMILIES.contains(f))
        .collect();
    let unseen = DatasetConfig {
        count: n / 2,
        seed: args.seed ^ 0x5eed,
        read_types: Vec::new(),
        families: held_out.clone(),
        ..seen.clone()
    };
    let bar = progress((n + n / 2 + 2 * (n / 4)) as u64, args.quiet);
    let render = |config: &DatasetConfig, count: usize, occlusion: Option<Occlusion>, salt: u64| {
        (0..count)
            .map(|i| {
                let (seed, mut request) = image_request(config, i);
                let seed = seed ^ salt;
                if let Some(o) = occlusion {
                    request.occlusion = Some(o);
                    request.view = gaugebot_sim::View::Wide;
                    if matches!(request.gauge, gaugebot_sim::GaugeChoice::Nothing) {
                        request.gauge = gaugebot_sim::GaugeChoice::Random(config.families.clone());
                    }
                }
                let frame = render_frame(seed, &request, &config.render)?;
                bar.inc(1);
                Ok(TestFrame {
                    image: frame.image,
                    truths: frame.truth.gauges,
                })
            })
            .collect::<anyhow::Result<Vec<_>>>()
    };
    let seen_frames = render(&seen, n, None, 0)?;
    let unseen_frames = render(&unseen, n / 2, None, 0)?;
    let slight = render(&seen, n / 4, Some(Occlusion::Slight), 0x51)?;
    let serious = render(&seen, n / 4, Some(Occlusion::Serious), 0x5e)?;
    bar.finish_and_clear();

    let DetectorRun {
        results: seen_results,
        times,
        detections: seen_detections,
    } = run_detector(&detector, &seen_frames);
    let seen_roc = roc(&seen_results);
    let mut detectors = vec![row(
        "YOLOv3-tiny-dw (ours)",
        &seen_roc,
        &seen_results,
        threshold,
        &times,
    )];
    // The servo's working range starts at a 40 px gauge in the wide view (smaller ones are
    // approached first): the same frames with smaller gauges counting neither way.
    let in_range = with_min_side(&seen_results, SERVO_MIN_SIDE_PX);
    detectors.push(row(
        "YOLOv3-tiny-dw (ours), gauges >= 40 px",
        &roc(&in_range),
        &in_range,
        threshold,
        &times,
    ));
    let mut curves = vec![("YOLOv3-tiny-dw", seen_roc.clone())];

    let mut hits = Vec::new();
    let at = |results: &[FrameResult]| point_at(results, threshold);
    let p = at(&seen_results);
    hits.push(hit_row(
        "simulated, training designs",
        &seen_results,
        p.fpr,
        threshold,
        "",
    ));
    let unseen_results = run_detector(&detector, &unseen_frames).results;
    let families: Vec<&str> = held_out.iter().map(|f| f.name()).collect();
    hits.push(hit_row(
        "simulated, held-out designs",
        &unseen_results,
        at(&unseen_results).fpr,
        threshold,
        &format!("families never trained on: {}", families.join(", ")),
    ));
    for (name, frames) in [
        ("slight occlusion", &slight),
        ("serious occlusion", &serious),
    ] {
        let results = run_detector_with(&detector, frames, occluded_truths).results;
        let hidden: Vec<f64> = frames
            .iter()
            .flat_map(|f| f.truths.iter().filter(|t| t.occluded_fraction > 0.0))
            .map(|t| t.occluded_fraction)
            .collect();
        let mean_hidden = hidden.iter().sum::<f64>() / hidden.len().max(1) as f64;
        hits.push(hit_row(
            name,
            &results,
            at(&results).fpr,
            threshold,
            &format!(
                "occluded gauges only, mean hidden share {:.0} %",
                mean_hidden * 100.0
            ),
        ));
    }
    let data_dir = args.data.clone().unwrap_or_else(default_data_dir);
    hits.extend(real_rows(&detector, &data_dir, threshold)?);
    let composites = composite_frames(&data_dir, &seen, n / 4, args.quiet)?;
    let results = run_detector(&detector, &composites).results;
    if let Some(dir) = &args.failures {
        write_failures(
            dir,
            &[
                ("training-designs", &seen_frames, &seen_results),
                ("held-out-designs", &unseen_frames, &unseen_results),
                ("real-in-wide-views", &composites, &results),
            ],
            threshold,
        )?;
    }
    hits.push(hit_row(
        "real gauges in wide views",
        &results,
        at(&results).fpr,
        threshold,
        "real photos, 30-160 px, pasted (round mask) into rendered scenes without gauges",
    ));

    let by_size = size_rows(&seen_results, threshold);
    let types = type_rows(&seen_frames, &seen_detections, threshold);

    if !args.no_baseline {
        let train_config = DatasetConfig {
            count: (n / 2).max(20),
            seed: args.seed ^ 0xba5e,
            ..seen.clone()
        };
        let bar = progress(train_config.count as u64, args.quiet);
        let training: Vec<(RgbImage, Vec<BoxPx>)> = (0..train_config.count)
            .map(|i| {
                let (seed, request) = image_request(&train_config, i);
                let frame = render_frame(seed, &request, &train_config.render)?;
                bar.inc(1);
                let boxes = frame
                    .truth
                    .gauges
                    .iter()
                    .filter(|t| counted(t))
                    .map(truth_box)
                    .collect();
                Ok((frame.image, boxes))
            })
            .collect::<anyhow::Result<_>>()?;
        bar.finish_and_clear();
        let hog = HogSvmDetector::train(&training, HogSvmOptions::default(), &|msg| {
            if !args.quiet {
                eprintln!("HOG-SVM: {msg}");
            }
        })?;
        let mut results = Vec::new();
        let mut times = Vec::new();
        for f in &seen_frames {
            let began = Instant::now();
            let dets = hog.detect_scored(&f.image, -1.0);
            times.push(began.elapsed().as_secs_f64() * 1e3);
            results.push(FrameResult {
                // The SVM's margin through a logistic, so the same thresholds sweep it.
                detections: dets
                    .into_iter()
                    .map(|(b, s)| (b, 1.0 / (1.0 + (-s).exp())))
                    .collect(),
                truths: truths_of(&f.truths),
            });
        }
        let hog_roc = roc(&results);
        detectors.push(row(
            "HOG + linear SVM (baseline)",
            &hog_roc,
            &results,
            0.5,
            &times,
        ));
        curves.push(("HOG-SVM", hog_roc));
    }

    let report = Report {
        frames: seen_frames.len(),
        gauges: seen_roc.positives,
        threshold,
        detectors,
        hits,
        by_size,
        types,
    };
    if let Some(parent) = args.roc_png.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    plot::write_roc(&curves, &args.roc_png)
        .with_context(|| format!("cannot write {}", args.roc_png.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_report(&report);
        println!("\nROC curve: {}", args.roc_png.display());
    }
    Ok(())
}

/// One frame of `--failures`: what was missed and what was false.
#[derive(Serialize)]
struct FailureLine {
    file: String,
    set: String,
    frame: usize,
    missed: Vec<MissedGauge>,
    false_alarms: Vec<FalseAlarm>,
}

#[derive(Serialize)]
struct MissedGauge {
    bbox_px: [f32; 4],
    /// The best score of a detection overlapping it by IoU 0.5, if any (below the threshold).
    best_score: Option<f32>,
}

#[derive(Serialize)]
struct FalseAlarm {
    bbox_px: [f32; 4],
    score: f32,
}

/// Writes each frame of `sets` with a miss or a false positive at `threshold`, annotated,
/// and `failures.jsonl` listing them.
fn write_failures(
    dir: &Path,
    sets: &[(&str, &[TestFrame], &[FrameResult])],
    threshold: f32,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut lines = String::new();
    for &(set, frames, results) in sets {
        for (i, (frame, result)) in frames.iter().zip(results).enumerate() {
            let m = match_frame(result, threshold);
            let missed: Vec<&GroundTruth> = result
                .truths
                .iter()
                .zip(&m.found)
                .filter(|(t, hit)| !t.difficult && !**hit)
                .map(|(t, _)| t)
                .collect();
            if missed.is_empty() && m.false_alarms.is_empty() {
                continue;
            }
            let mut image = frame.image.clone();
            for (t, hit) in result.truths.iter().zip(&m.found) {
                let colour = match (t.difficult, hit) {
                    (true, _) => image::Rgb([150, 150, 150]),
                    (false, true) => image::Rgb([40, 255, 60]),
                    (false, false) => image::Rgb([255, 30, 30]),
                };
                draw_box(&mut image, &t.bbox, colour);
            }
            for (b, _) in &m.false_alarms {
                draw_box(&mut image, b, image::Rgb([255, 150, 0]));
            }
            let file = format!("{set}-{i:04}.png");
            super::save_image(&image, &dir.join(&file))?;
            let line = FailureLine {
                file,
                set: set.into(),
                frame: i,
                missed: missed
                    .iter()
                    .map(|t| MissedGauge {
                        bbox_px: t.bbox.xywh(),
                        best_score: result
                            .detections
                            .iter()
                            .filter(|(b, _)| iou(b, &t.bbox) >= MATCH_IOU)
                            .map(|d| d.1)
                            .reduce(f32::max),
                    })
                    .collect(),
                false_alarms: m
                    .false_alarms
                    .iter()
                    .map(|(b, score)| FalseAlarm {
                        bbox_px: b.xywh(),
                        score: *score,
                    })
                    .collect(),
            };
            lines.push_str(&serde_json::to_string(&line)?);
            lines.push('\n');
        }
    }
    super::write_text(&dir.join("failures.jsonl"), &lines)
}

/// The type the detector gives each counted gauge it finds at `threshold` (matched by an
/// IoU of at least 0.5, best overlap first), against the truth: built-in types by name,
/// random designs as the generic `gauge` class.
fn type_rows(frames: &[TestFrame], detections: &[Vec<Detection>], threshold: f32) -> Vec<TypeRow> {
    // (found, right, wrong and called `gauge`)
    let mut builtin = (0, 0, 0);
    let mut generic = (0, 0, 0);
    for (f, dets) in frames.iter().zip(detections) {
        let mut dets: Vec<&Detection> = dets.iter().filter(|d| d.score >= threshold).collect();
        for t in f.truths.iter().filter(|t| counted(t)) {
            let b = truth_box(t);
            let best = dets
                .iter()
                .enumerate()
                .map(|(i, d)| (i, gaugebot_detect::boxes::iou(&d.bbox_px, &b)))
                .filter(|(_, v)| *v >= gaugebot_detect::eval::MATCH_IOU)
                .max_by(|a, b| a.1.total_cmp(&b.1));
            let Some((i, _)) = best else {
                continue;
            };
            let d = dets.swap_remove(i);
            let tally = if t.gauge_type == gaugebot_sim::GENERIC_GAUGE_TYPE {
                &mut generic
            } else {
                &mut builtin
            };
            tally.0 += 1;
            if d.gauge_type == t.gauge_type {
                tally.1 += 1;
            } else if d.gauge_type == gaugebot_sim::GENERIC_GAUGE_TYPE {
                tally.2 += 1;
            }
        }
    }
    [
        ("built-in types, named", builtin),
        ("random designs, called `gauge`", generic),
    ]
    .into_iter()
    .map(|(set, (found, right, wrong_called_generic))| TypeRow {
        set: set.into(),
        found,
        right,
        right_share: right as f64 / found.max(1) as f64,
        wrong_called_generic,
    })
    .collect()
}

fn counted(t: &GaugeTruth) -> bool {
    t.visible_fraction >= MIN_COUNTED_VISIBLE
        && t.bbox_px[2].min(t.bbox_px[3]) >= MIN_COUNTED_SIDE_PX
}

fn truth_box(t: &GaugeTruth) -> BoxPx {
    BoxPx::from_xywh(t.bbox_px.map(|v| v as f32))
}

fn truths_of(truths: &[GaugeTruth]) -> Vec<GroundTruth> {
    truths
        .iter()
        .map(|t| GroundTruth {
            bbox: truth_box(t),
            difficult: !counted(t),
        })
        .collect()
}

/// In the occlusion sets only the occluded gauges count (still in frame, at least 16 px).
fn occluded_truths(truths: &[GaugeTruth]) -> Vec<GroundTruth> {
    truths
        .iter()
        .map(|t| GroundTruth {
            bbox: truth_box(t),
            difficult: !(t.occluded_fraction > 0.0
                && t.bbox_px[2].min(t.bbox_px[3]) >= MIN_COUNTED_SIDE_PX),
        })
        .collect()
}

/// The detector over a set of frames: what the evaluation needs, the time per frame, and
/// the detections themselves (with their types).
struct DetectorRun {
    results: Vec<FrameResult>,
    times: Vec<f64>,
    detections: Vec<Vec<Detection>>,
}

fn run_detector(detector: &Detector, frames: &[TestFrame]) -> DetectorRun {
    run_detector_with(detector, frames, truths_of)
}

fn run_detector_with(
    detector: &Detector,
    frames: &[TestFrame],
    truths: fn(&[GaugeTruth]) -> Vec<GroundTruth>,
) -> DetectorRun {
    let mut run = DetectorRun {
        results: Vec::new(),
        times: Vec::new(),
        detections: Vec::new(),
    };
    for f in frames {
        let began = Instant::now();
        let dets = detector.detect_scored(&f.image, 0.01);
        run.times.push(began.elapsed().as_secs_f64() * 1e3);
        run.results.push(FrameResult {
            detections: dets.iter().map(|d| (d.bbox_px, d.score)).collect(),
            truths: truths(&f.truths),
        });
        run.detections.push(dets);
    }
    run
}

fn row(
    name: &str,
    roc: &Roc,
    results: &[FrameResult],
    threshold: f32,
    times: &[f64],
) -> DetectorRow {
    let mut sorted = times.to_vec();
    sorted.sort_by(f64::total_cmp);
    let p = point_at(results, threshold);
    DetectorRow {
        name: name.into(),
        tpr_at_fpr: PAPER_FPRS.iter().map(|&f| (f, roc.tpr_at_fpr(f))).collect(),
        tpr_at_threshold: p.tpr,
        false_positives_per_frame: p.fpr,
        median_ms: quantile(&sorted, 0.5),
        p95_ms: quantile(&sorted, 0.95),
    }
}

fn hit_row(set: &str, results: &[FrameResult], fpr: f64, threshold: f32, note: &str) -> HitRow {
    let c = counts_at(results, threshold);
    let (gauges, found) = (c.positives, c.found);
    HitRow {
        set: set.into(),
        gauges,
        found,
        hit_rate: found as f64 / gauges.max(1) as f64,
        false_positives_per_frame: fpr,
        note: note.into(),
    }
}

/// `results` with the gauges whose shorter side is under `min_side_px` made difficult.
fn with_min_side(results: &[FrameResult], min_side_px: f32) -> Vec<FrameResult> {
    size_bin(results, min_side_px, f32::INFINITY)
}

/// `results` with only the gauges whose shorter side is in `[lo, hi)` counted.
fn size_bin(results: &[FrameResult], lo: f32, hi: f32) -> Vec<FrameResult> {
    results
        .iter()
        .map(|f| FrameResult {
            detections: f.detections.clone(),
            truths: f
                .truths
                .iter()
                .map(|t| {
                    let side = t.bbox.w.min(t.bbox.h);
                    GroundTruth {
                        bbox: t.bbox,
                        difficult: t.difficult || side < lo || side >= hi,
                    }
                })
                .collect(),
        })
        .collect()
}

/// Hit rates by gauge size (shorter side of the box in the 768x432 frame).
fn size_rows(results: &[FrameResult], threshold: f32) -> Vec<HitRow> {
    let bins = [
        (16.0, 40.0),
        (40.0, 100.0),
        (100.0, 200.0),
        (200.0, 10_000.0),
    ];
    bins.iter()
        .map(|&(lo, hi)| {
            let binned = size_bin(results, lo, hi);
            let label = if hi > 1000.0 {
                format!("{lo:.0} px and larger")
            } else {
                format!("{lo:.0}-{hi:.0} px")
            };
            hit_row(&label, &binned, f64::NAN, threshold, "")
        })
        .collect()
}

/// The dial boxes of the psi-200 photos, measured by eye (`labels.json`: `dial_bbox_px` per
/// image file name).
fn psi_dial_boxes(dir: &Path) -> anyhow::Result<HashMap<String, [f32; 4]>> {
    let path = dir.join("intel-psi-gauge/labels.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let labels: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))?;
    let mut boxes = HashMap::new();
    for image in labels["images"].as_array().into_iter().flatten() {
        let (Some(file), Some(bbox)) = (image["file"].as_str(), image["dial_bbox_px"].as_array())
        else {
            continue;
        };
        let values: Vec<f32> = bbox
            .iter()
            .filter_map(|v| v.as_f64())
            .map(|v| v as f32)
            .collect();
        let name = Path::new(file)
            .file_name()
            .map(|n| n.to_string_lossy().into_owned());
        if let (Ok(b), Some(name)) = (<[f32; 4]>::try_from(values), name) {
            boxes.insert(name, b);
        }
    }
    Ok(boxes)
}

/// The box by eye of the psi-200 photo named `file` among `boxes`.
fn dial_box(boxes: &HashMap<String, [f32; 4]>, file: &str) -> anyhow::Result<[f32; 4]> {
    boxes
        .get(file)
        .copied()
        .with_context(|| format!("labels.json has no dial_bbox_px for {file}"))
}

/// The real photos, close-ups of one gauge. The psi-200 photos show the gauge's housing and
/// what is around it, so their truth is the dial's box measured by eye; the water-meter
/// crops are cut tight around the dial, so theirs is the whole image.
fn real_rows(detector: &Detector, dir: &Path, threshold: f32) -> anyhow::Result<Vec<HitRow>> {
    let limits = DecodeLimits::default();
    let mut rows = Vec::new();
    let psi_boxes = psi_dial_boxes(dir)?;
    let sets = [
        (
            "real psi-200 photos",
            dir.join("intel-psi-gauge/images"),
            "gauge-",
            Some(&psi_boxes),
            "close-ups of a gauge in its surroundings (truth = the dial's box, by eye)",
        ),
        (
            "real water-meter dial crops",
            dir.join("jomjol-dials/images"),
            "",
            None,
            "close-ups: the dial fills the frame (truth = whole image)",
        ),
    ];
    for (name, folder, prefix, boxes, note) in sets {
        let mut files: Vec<_> = std::fs::read_dir(&folder)
            .with_context(|| format!("cannot list {}", folder.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let stem = p
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                stem.starts_with(prefix) && !stem.contains("calibration") && !stem.contains("lines")
            })
            .collect();
        files.sort();
        // The truth of each photo: its box by eye, or the whole image.
        let truth_of = |path: &Path, w: f32, h: f32| -> anyhow::Result<[f32; 4]> {
            let Some(boxes) = boxes else {
                return Ok([0.0, 0.0, w, h]);
            };
            let file = path.file_name().unwrap_or_default().to_string_lossy();
            dial_box(boxes, &file)
        };
        let results: Vec<FrameResult> = files
            .par_iter()
            .filter_map(|p| Some((p, load_rgb(p, &limits).ok()?)))
            .map(|(path, image)| {
                let (w, h) = (image.width() as f32, image.height() as f32);
                let dets = detector.detect_scored(&image, 0.01);
                Ok(FrameResult {
                    detections: dets.iter().map(|d| (d.bbox_px, d.score)).collect(),
                    truths: vec![GroundTruth {
                        bbox: BoxPx::from_xywh(truth_of(path, w, h)?),
                        difficult: false,
                    }],
                })
            })
            .collect::<anyhow::Result<_>>()?;
        let fpr = point_at(&results, threshold).fpr;
        rows.push(hit_row(name, &results, fpr, threshold, note));
    }
    Ok(rows)
}

/// Wide views with a real gauge in them: rendered scenes without any gauge, each with one
/// real dial (a psi-200 photo cut to its dial, or a water-meter dial crop) pasted at 30-160
/// px through a round mask. Tests that the detector knows real gauges at the sizes of a wide view.
fn composite_frames(
    dir: &Path,
    config: &DatasetConfig,
    count: usize,
    quiet: bool,
) -> anyhow::Result<Vec<TestFrame>> {
    let limits = DecodeLimits::default();
    let mut sources: Vec<RgbImage> = Vec::new();
    // The psi-200 photos cut to their dials' boxes, tight as the dial crops are, so that the
    // round paste is the dial and the truth box its own.
    let psi_boxes = psi_dial_boxes(dir)?;
    for name in ["gauge-1.jpg", "gauge-2.jpg"] {
        let photo = load_rgb(&dir.join("intel-psi-gauge/images").join(name), &limits)?;
        let [x, y, w, h] = dial_box(&psi_boxes, name)?;
        let dial =
            image::imageops::crop_imm(&photo, x as u32, y as u32, w as u32, h as u32).to_image();
        sources.push(dial);
    }
    let mut dials: Vec<_> = std::fs::read_dir(dir.join("jomjol-dials/images"))
        .context("cannot list the dial crops")?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    dials.sort();
    for p in dials.iter().step_by(25) {
        if let Ok(img) = load_rgb(p, &limits) {
            sources.push(img);
        }
    }
    let bar = progress(count as u64, quiet);
    let mut frames = Vec::new();
    for i in 0..count {
        let (seed, mut request) = image_request(config, i);
        request.gauge = gaugebot_sim::GaugeChoice::Nothing;
        request.extra_gauges = 0;
        request.view = gaugebot_sim::View::Wide;
        let frame = render_frame(seed ^ 0xc0, &request, &config.render)?;
        let mut rng = gaugebot_sim::rng::Rng::new(seed);
        let src = &sources[i % sources.len()];
        let side = rng.range(30.0, 160.0);
        let (fw, fh) = (frame.image.width() as f64, frame.image.height() as f64);
        let x0 = rng.range(0.0, fw - side);
        let y0 = rng.range(0.0, fh - side);
        let mut image = frame.image;
        paste_round(&mut image, src, [x0, y0, side]);
        let truth = GaugeTruth {
            bbox_px: [x0, y0, side, side],
            visible_fraction: 1.0,
            ..frame_truth_template()
        };
        frames.push(TestFrame {
            image,
            truths: vec![truth],
        });
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(frames)
}

/// Pastes `src`, scaled to `side` pixels, with its inscribed circle as the mask.
fn paste_round(dst: &mut RgbImage, src: &RgbImage, [x0, y0, side]: [f64; 3]) {
    let (sw, sh) = (src.width() as f64, src.height() as f64);
    let r = side / 2.0;
    let (cx, cy) = (x0 + r, y0 + r);
    for y in (y0.floor() as u32)..((y0 + side).ceil() as u32).min(dst.height()) {
        for x in (x0.floor() as u32)..((x0 + side).ceil() as u32).min(dst.width()) {
            let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
            let d = ((px - cx).powi(2) + (py - cy).powi(2)).sqrt();
            let alpha = (r - d + 0.5).clamp(0.0, 1.0);
            if alpha <= 0.0 {
                continue;
            }
            // Box-averaged sample of the source footprint.
            let (u0, v0) = ((px - 0.5 - x0) / side * sw, (py - 0.5 - y0) / side * sh);
            let (u1, v1) = ((px + 0.5 - x0) / side * sw, (py + 0.5 - y0) / side * sh);
            let mut acc = [0f64; 3];
            let mut n = 0f64;
            let (ua, ub) = (
                u0.floor().max(0.0) as u32,
                (u1.ceil() as u32).min(src.width()).max(1),
            );
            let (va, vb) = (
                v0.floor().max(0.0) as u32,
                (v1.ceil() as u32).min(src.height()).max(1),
            );
            for v in va..vb.max(va + 1).min(src.height()) {
                for u in ua..ub.max(ua + 1).min(src.width()) {
                    let p = src.get_pixel(u, v).0;
                    for c in 0..3 {
                        acc[c] += p[c] as f64;
                    }
                    n += 1.0;
                }
            }
            if n == 0.0 {
                continue;
            }
            let under = dst.get_pixel(x, y).0;
            let mut out = [0u8; 3];
            for c in 0..3 {
                out[c] = (alpha * acc[c] / n + (1.0 - alpha) * under[c] as f64).round() as u8;
            }
            dst.put_pixel(x, y, image::Rgb(out));
        }
    }
}

/// A truth record for a pasted gauge (only the box and visibility are used).
fn frame_truth_template() -> GaugeTruth {
    GaugeTruth {
        gauge_type: "gauge".into(),
        bbox_px: [0.0; 4],
        center_px: [0.0; 2],
        value: 0.0,
        visible_fraction: 1.0,
        occluded_fraction: 0.0,
        image_from_face: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        image_from_face_rms_px: 0.0,
        face_size_px: 0,
        pointer_angle_deg: 0.0,
        housing_bbox_px: [0.0; 4],
        distance_m: 0.0,
        view_angle_deg: 0.0,
    }
}

fn print_report(r: &Report) {
    println!(
        "Detection, {} simulated wide frames (768x432, seeds never trained on), {} gauges counted",
        r.frames, r.gauges
    );
    println!(
        "(false positive rate = false detections per frame; PASCAL VOC matching, IoU >= 0.5)\n"
    );
    print!("{:<40}", "TPR % at FPR");
    for f in PAPER_FPRS {
        print!(" {f:>6.3}");
    }
    println!(" | TPR@{:.1} FP/frame  median ms  p95 ms", r.threshold);
    for d in &r.detectors {
        print!("{:<40}", d.name);
        for (_, t) in &d.tpr_at_fpr {
            print!(" {:>6.2}", t * 100.0);
        }
        println!(
            " | {:>7.2} {:>8.4} {:>10.1} {:>7.1}",
            d.tpr_at_threshold * 100.0,
            d.false_positives_per_frame,
            d.median_ms,
            d.p95_ms
        );
    }
    println!("\nHit rates at score {:.1}:", r.threshold);
    println!(
        "{:<32} {:>7} {:>7} {:>8} {:>9}  note",
        "set", "gauges", "found", "hit %", "FP/frame"
    );
    for h in &r.hits {
        println!(
            "{:<32} {:>7} {:>7} {:>8.2} {:>9.4}  {}",
            h.set,
            h.gauges,
            h.found,
            h.hit_rate * 100.0,
            h.false_positives_per_frame,
            h.note
        );
    }
    println!("\nGauge types of the found gauges (training designs):");
    for t in &r.types {
        let wrong = t.found - t.right;
        println!(
            "{:<32} {:>7} found {:>7} right {:>8.2} %   wrong: {} called `gauge`, {} another type",
            t.set,
            t.found,
            t.right,
            t.right_share * 100.0,
            t.wrong_called_generic,
            wrong - t.wrong_called_generic
        );
    }
    println!("\nBy gauge size (training designs):");
    for h in &r.by_size {
        println!(
            "{:<32} {:>7} {:>7} {:>8.2}",
            h.set,
            h.gauges,
            h.found,
            h.hit_rate * 100.0
        );
    }
}

mod plot {
    //! The ROC curves as a PNG.

    use std::path::Path;

    use gaugebot_detect::eval::Roc;
    use tiny_skia::{Color, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

    /// Plot range: false positives per frame 0..0.1; TPR from the lowest any curve reaches
    /// in that range (rounded down to a tenth, at most 0.5) to 1, so that no curve is clipped.
    const FPR_MAX: f64 = 0.1;

    pub fn write_roc(curves: &[(&str, Roc)], path: &Path) -> anyhow::Result<()> {
        let lowest = curves
            .iter()
            .flat_map(|(_, roc)| roc.points.iter().filter(|p| p.fpr <= FPR_MAX))
            .map(|p| p.tpr)
            .fold(1.0f64, f64::min);
        let tpr_min = ((lowest * 10.0).floor() / 10.0).clamp(0.0, 0.5);
        let (w, h) = (640u32, 480u32);
        let (left, right, top, bottom) = (90.0f32, 20.0f32, 20.0f32, 60.0f32);
        let mut pm = Pixmap::new(w, h).ok_or_else(|| anyhow::anyhow!("pixmap"))?;
        pm.fill(Color::WHITE);
        let pw = w as f32 - left - right;
        let ph = h as f32 - top - bottom;
        let to_px = |fpr: f64, tpr: f64| {
            (
                left + (fpr / FPR_MAX).clamp(0.0, 1.0) as f32 * pw,
                top + (1.0 - ((tpr - tpr_min) / (1.0 - tpr_min)).clamp(0.0, 1.0)) as f32 * ph,
            )
        };
        let mut grid = Paint::default();
        grid.set_color_rgba8(220, 220, 220, 255);
        let mut ink = Paint::default();
        ink.set_color_rgba8(0, 0, 0, 255);
        for i in 0..=10 {
            let (x, _) = to_px(FPR_MAX * i as f64 / 10.0, 1.0);
            let (_, y) = to_px(0.0, tpr_min + (1.0 - tpr_min) * i as f64 / 10.0);
            line(&mut pm, (x, top), (x, top + ph), &grid, 1.0);
            line(&mut pm, (left, y), (left + pw, y), &grid, 1.0);
            label(
                &mut pm,
                &format!("{:.2}", FPR_MAX * i as f64 / 10.0),
                x,
                top + ph + 16.0,
            );
            label(
                &mut pm,
                &format!("{:.2}", tpr_min + (1.0 - tpr_min) * i as f64 / 10.0),
                left - 30.0,
                y,
            );
        }
        if let Some(r) = Rect::from_xywh(left, top, pw, ph) {
            let p = PathBuilder::from_rect(r);
            pm.stroke_path(
                &p,
                &ink,
                &Stroke {
                    width: 1.5,
                    ..Stroke::default()
                },
                Transform::identity(),
                None,
            );
        }
        let colours = [(200u8, 30u8, 30u8), (30, 80, 200), (30, 150, 60)];
        label(
            &mut pm,
            "false positives per frame",
            left + pw / 2.0,
            h as f32 - 18.0,
        );
        label(&mut pm, "TPR", 22.0, top + ph / 2.0);
        for (k, (name, roc)) in curves.iter().enumerate() {
            let (r, g, b) = colours[k % colours.len()];
            let mut paint = Paint::default();
            paint.set_color_rgba8(r, g, b, 255);
            paint.anti_alias = true;
            let mut pb = PathBuilder::new();
            let mut first = true;
            // The curve ends at the plot's edge: a point further right would be drawn as a
            // vertical jump at FPR_MAX (a step up that happens outside the plot).
            let mut pts: Vec<(f64, f64)> = roc
                .points
                .iter()
                .filter(|p| p.fpr <= FPR_MAX)
                .map(|p| (p.fpr, p.tpr))
                .collect();
            pts.insert(0, (0.0, pts.first().map_or(0.0, |p| p.1)));
            if let Some(&(_, last)) = pts.last() {
                pts.push((FPR_MAX, last));
            }
            for (fpr, tpr) in pts {
                let (x, y) = to_px(fpr, tpr);
                if first {
                    pb.move_to(x, y);
                    first = false;
                } else {
                    pb.line_to(x, y);
                }
            }
            if let Some(p) = pb.finish() {
                pm.stroke_path(
                    &p,
                    &paint,
                    &Stroke {
                        width: 2.5,
                        ..Stroke::default()
                    },
                    Transform::identity(),
                    None,
                );
            }
            // Legend swatch.
            let ly = top + 20.0 + 22.0 * k as f32;
            line(
                &mut pm,
                (left + pw - 190.0, ly),
                (left + pw - 160.0, ly),
                &paint,
                4.0,
            );
            label(&mut pm, name, left + pw - 85.0, ly);
        }
        pm.save_png(path)?;
        Ok(())
    }

    fn line(pm: &mut Pixmap, a: (f32, f32), b: (f32, f32), paint: &Paint, width: f32) {
        let mut pb = PathBuilder::new();
        pb.move_to(a.0, a.1);
        pb.line_to(b.0, b.1);
        if let Some(p) = pb.finish() {
            pm.stroke_path(
                &p,
                paint,
                &Stroke {
                    width,
                    ..Stroke::default()
                },
                Transform::identity(),
                None,
            );
        }
    }

    fn label(pm: &mut Pixmap, text: &str, x: f32, y: f32) {
        let mut paint = Paint::default();
        paint.set_color_rgba8(60, 60, 60, 255);
        paint.anti_alias = true;
        if let Some(p) = gaugebot_gauge::face::text_path(
            gaugebot_gauge::spec::FontFamily::Sans,
            text,
            [x as f64, y as f64],
            9.0,
        ) {
            pm.fill_path(
                &p,
                &paint,
                tiny_skia::FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gaugebot_read::{ReadOptions, Reader};

    /// The dial boxes by eye agree with the circle the reader finds in each photo: two
    /// independent measurements of the same dial.
    #[test]
    fn psi_dial_boxes_match_the_dials_the_reader_finds() {
        let dir = default_data_dir();
        let boxes = psi_dial_boxes(&dir).unwrap();
        let reader = Reader::new(
            gaugebot_gauge::builtin("psi-200").unwrap(),
            ReadOptions::default(),
        )
        .unwrap();
        for name in ["gauge-1.jpg", "gauge-2.jpg"] {
            let [x, y, w, h] = boxes[name];
            let path = dir.join("intel-psi-gauge/images").join(name);
            let image = load_rgb(&path, &DecodeLimits::default()).unwrap();
            assert!(x >= 0.0 && y >= 0.0, "{name}: box starts outside the image");
            assert!(x + w <= image.width() as f32 && y + h <= image.height() as f32);
            let found = reader.read(&image).evidence.dial_circle_px.unwrap();
            let (cx, cy, r) = (x + w / 2.0, y + h / 2.0, w / 2.0);
            let off = (found[0] as f32 - cx).hypot(found[1] as f32 - cy);
            assert!(off < 5.0, "{name}: centres {off:.1} px apart");
            assert!(
                (found[2] as f32 - r).abs() < 6.0,
                "{name}: radius {} vs {r}",
                found[2]
            );
        }
    }

    /// A frame with a missed gauge and a false alarm is written and listed, with the right
    /// boxes drawn in the right colours; a clean frame is not written.
    #[test]
    fn failures_are_drawn_and_listed() {
        let dir = std::env::temp_dir().join(format!("gaugebot-failures-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let frame = || TestFrame {
            image: RgbImage::from_pixel(100, 80, image::Rgb([0, 0, 0])),
            truths: Vec::new(),
        };
        let found = BoxPx::from_xywh([5.0, 5.0, 20.0, 20.0]);
        let missed = BoxPx::from_xywh([60.0, 40.0, 30.0, 30.0]);
        let false_box = BoxPx::from_xywh([40.0, 10.0, 10.0, 10.0]);
        let truth = |bbox| GroundTruth {
            bbox,
            difficult: false,
        };
        let failing = FrameResult {
            detections: vec![
                (found, 0.9),
                (false_box, 0.7),
                // Overlaps the missed gauge, below the threshold.
                (BoxPx::from_xywh([62.0, 41.0, 30.0, 30.0]), 0.3),
            ],
            truths: vec![truth(found), truth(missed)],
        };
        let clean = FrameResult {
            detections: vec![(found, 0.9)],
            truths: vec![truth(found)],
        };
        let frames = [frame(), frame()];
        write_failures(&dir, &[("sim", &frames, &[failing, clean])], 0.5).unwrap();
        let text = std::fs::read_to_string(dir.join("failures.jsonl")).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 1, "only the failing frame: {text}");
        assert_eq!(lines[0]["file"], "sim-0000.png");
        assert_eq!(
            lines[0]["missed"][0]["bbox_px"],
            serde_json::json!([60.0, 40.0, 30.0, 30.0])
        );
        assert!((lines[0]["missed"][0]["best_score"].as_f64().unwrap() - 0.3).abs() < 1e-6);
        assert_eq!(
            lines[0]["false_alarms"][0]["bbox_px"],
            serde_json::json!([40.0, 10.0, 10.0, 10.0])
        );
        let drawn = image::open(dir.join("sim-0000.png")).unwrap().to_rgb8();
        assert_eq!(drawn.get_pixel(5, 15).0, [40, 255, 60], "found: green");
        assert_eq!(drawn.get_pixel(60, 55).0, [255, 30, 30], "missed: red");
        assert_eq!(drawn.get_pixel(40, 15).0, [255, 150, 0], "false: orange");
        assert_eq!(drawn.get_pixel(30, 60).0, [0, 0, 0], "elsewhere untouched");
        assert!(!dir.join("sim-0001.png").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
