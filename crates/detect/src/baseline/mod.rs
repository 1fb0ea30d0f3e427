//! The seed paper's classical baseline ("comparative detector III"): HOG features and a
//! linear soft-margin SVM, slid over the image.
//!
//! The paper computes HOG on 8x8 grids and detects at 48x48, 64x64 and 80x80 with a stride
//! of 8. Gauges in our 768x432 frames span about 12 to 370 pixels, so this version keeps the
//! paper's cells and stride but slides one fixed window over an image pyramid instead:
//!
//! - A 64x64 window of 8x8-pixel cells, 9 unsigned orientation bins, 2x2-cell blocks with
//!   L2-Hys normalisation (Dalal & Triggs), 1764 features; see [`hog`].
//! - The gauge fills the central [`HogSvmOptions::object_fraction`] of the window (48 of 64
//!   pixels by default), leaving a cell of context on each side, as Dalal & Triggs found a
//!   margin helps. Reported boxes are that central square (clipped to the image).
//! - Pyramid levels are the frame scaled by `object_px / size_px` for gauge sizes from
//!   [`HogSvmOptions::min_size_px`] up to the frame's shorter side, a factor
//!   [`HogSvmOptions::pyramid_step`] apart. Each level's cell grid and normalised blocks are
//!   computed once, padded by empty cells so gauges at the frame's edge can be found, and the
//!   window slides over it one cell (8 level pixels) at a time.
//! - Score `w . x + b` ([`svm`]: hinge loss, L2, dual coordinate descent); windows above a
//!   threshold go through non-maximum suppression over all levels.
//!
//! Training ([`HogSvmDetector::train`]) takes frames with their ground-truth boxes: each box,
//! made square around its centre, jittered and mirrored, is a positive; random windows away
//! from every box are negatives; rounds of hard-negative mining then add the false positives
//! the current detector makes on the training frames. Everything is seeded.
//!
//! ```no_run
//! use gaugebot_detect::baseline::{HogSvmDetector, HogSvmOptions};
//! # fn frames() -> Vec<(image::RgbImage, Vec<gaugebot_detect::boxes::BoxPx>)> { Vec::new() }
//! let examples = frames();
//! let detector = HogSvmDetector::train(&examples, HogSvmOptions::default(), &|m| eprintln!("{m}"))?;
//! std::fs::write("hog_svm.json", detector.to_json()).expect("writable");
//! for (bbox_px, score) in detector.detect(&examples[0].0) {
//!     println!("{:?} {score:.2}", bbox_px.xywh());
//! }
//! # Ok::<(), gaugebot_detect::DetectError>(())
//! ```

pub mod hog;
pub mod svm;

use std::collections::HashSet;
use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::boxes::{BoxPx, iou, non_maximum_suppression};
use crate::error::DetectError;
use hog::{BlockGrid, CellGrid, HogOptions, PixelRect, RgbF32};
use svm::{SvmOptions, train_linear_svm};

/// Negatives (random and mined) overlap every ground-truth box by less than this IoU.
const NEGATIVE_MAX_IOU: f32 = 0.3;

/// Hard negatives are mined among windows scoring above this: the SVM's margin, the windows
/// whose hinge loss is not zero.
const HARD_NEGATIVE_MIN_SCORE: f32 = -1.0;

/// Hard-negative mining suppresses only this many of a frame's best-scoring windows.
const MINING_CANDIDATES: usize = 4096;

/// Random negative windows tried per requested one before giving up on an image (crowded
/// frames may have little room away from the gauges).
const NEGATIVE_ATTEMPTS_PER_SAMPLE: usize = 20;

/// The format tag of [`HogSvmDetector::to_json`].
const MODEL_FORMAT: &str = "gaugebot-hog-svm/1";

/// How the HOG-SVM detector slides, scores and trains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HogSvmOptions {
    /// The window and its features.
    pub hog: HogOptions,
    /// Share of the window's side the gauge's (square) box fills; the rest is context.
    pub object_fraction: f32,
    /// Rings of empty cells around each pyramid level, so windows may reach past the frame.
    pub pad_cells: usize,
    /// Scale factor between pyramid levels (> 1).
    pub pyramid_step: f32,
    /// Smallest gauge side searched for, image pixels.
    pub min_size_px: f32,
    /// Largest gauge side searched for, image pixels; `None` for the frame's shorter side.
    pub max_size_px: Option<f32>,
    /// Score above which [`HogSvmDetector::detect`] reports a window (the SVM's own
    /// boundary is 0).
    pub threshold: f32,
    /// Non-maximum suppression drops a box overlapping a better one by more than this IoU.
    pub nms_iou: f32,
    /// The SVM solver.
    pub svm: SvmOptions,
    /// Positive windows per ground-truth box: the exact box, then jittered copies (by up to
    /// half a cell and half a pyramid step); each is also used mirrored.
    pub positives_per_box: usize,
    /// Random negative windows per training frame.
    pub negatives_per_image: usize,
    /// Rounds of hard-negative mining (detect on the training frames, add false positives,
    /// retrain).
    pub hard_negative_rounds: usize,
    /// Most false positives added per frame and round, the highest-scoring first.
    pub hard_negatives_per_image: usize,
    /// Seed of every random choice in training.
    pub seed: u64,
}

impl Default for HogSvmOptions {
    fn default() -> Self {
        Self {
            hog: HogOptions::default(),
            object_fraction: 0.75,
            pad_cells: 1,
            pyramid_step: 1.2,
            min_size_px: 24.0,
            max_size_px: None,
            threshold: 0.0,
            nms_iou: 0.45,
            svm: SvmOptions::default(),
            positives_per_box: 3,
            negatives_per_image: 40,
            hard_negative_rounds: 2,
            hard_negatives_per_image: 20,
            seed: 0,
        }
    }
}

impl HogSvmOptions {
    /// Checks the options are usable.
    pub fn validate(&self) -> Result<(), DetectError> {
        self.hog.validate()?;
        let bad = |reason: String| Err(DetectError::BadInput { reason });
        if !(self.object_fraction > 0.0 && self.object_fraction <= 1.0) {
            return bad(format!(
                "object_fraction {} is not in (0, 1]",
                self.object_fraction
            ));
        }
        if !(self.pyramid_step > 1.0 && self.pyramid_step.is_finite()) {
            return bad(format!(
                "pyramid_step {} must be above 1",
                self.pyramid_step
            ));
        }
        if !(self.min_size_px > 0.0 && self.min_size_px.is_finite()) {
            return bad(format!("min_size_px {} must be positive", self.min_size_px));
        }
        if let Some(max) = self.max_size_px
            && !(max >= self.min_size_px && max.is_finite())
        {
            return bad(format!(
                "max_size_px {max} is below min_size_px {}",
                self.min_size_px
            ));
        }
        if !self.threshold.is_finite() {
            return bad(format!("threshold {} is not finite", self.threshold));
        }
        if !(0.0..=1.0).contains(&self.nms_iou) {
            return bad(format!("nms_iou {} is not in [0, 1]", self.nms_iou));
        }
        if !(self.svm.c > 0.0 && self.svm.tolerance > 0.0 && self.svm.bias_feature.is_finite()) {
            return bad(format!(
                "SVM c ({}) and tolerance ({}) must be positive",
                self.svm.c, self.svm.tolerance
            ));
        }
        Ok(())
    }

    /// Side of the gauge's box inside the window, window pixels (48 by default).
    pub fn object_px(&self) -> f32 {
        self.hog.window_px as f32 * self.object_fraction
    }

    /// The pyramid's scales (level pixels per image pixel) for a `width x height` frame,
    /// largest first: `object_px / min_size_px`, divided by `pyramid_step` until the
    /// largest gauge size is covered.
    pub fn pyramid_scales(&self, width: usize, height: usize) -> Vec<f32> {
        let max_size = self
            .max_size_px
            .unwrap_or(width.min(height) as f32)
            .max(self.min_size_px);
        let first = self.object_px() / self.min_size_px;
        let ratio = max_size / self.min_size_px;
        // Levels until the scale reaches object_px / max_size (a little slack so an exact
        // power of the step does not add a level).
        let steps = (ratio.ln() / self.pyramid_step.ln() - 1e-3).ceil().max(0.0) as usize;
        (0..=steps)
            .map(|k| first / self.pyramid_step.powi(k as i32))
            .collect()
    }

    /// The square window (image pixels) that holds `object` as its central
    /// `object_fraction`: same centre, side `max(w, h) / object_fraction`.
    pub fn window_from_object(&self, object: &BoxPx) -> BoxPx {
        let [cx, cy] = object.center();
        let side = object.w.max(object.h) / self.object_fraction;
        BoxPx::from_center(cx, cy, side, side)
    }

    /// The gauge's box inside a `window` (image pixels): the central `object_fraction`.
    pub fn object_from_window(&self, window: &BoxPx) -> BoxPx {
        let [cx, cy] = window.center();
        BoxPx::from_center(
            cx,
            cy,
            window.w * self.object_fraction,
            window.h * self.object_fraction,
        )
    }
}

/// A window found by the sliding scan: where it is (image pixels) and its score.
#[derive(Debug, Clone, Copy)]
struct ScoredWindow {
    window: BoxPx,
    score: f32,
}

/// The HOG + linear SVM gauge detector.
#[derive(Debug, Clone, PartialEq)]
pub struct HogSvmDetector {
    options: HogSvmOptions,
    weights: Vec<f32>,
    bias: f32,
}

/// What [`HogSvmDetector::to_json`] writes.
#[derive(Serialize, Deserialize)]
struct ModelFile {
    format: String,
    options: HogSvmOptions,
    weights: Vec<f32>,
    bias: f32,
}

impl HogSvmDetector {
    /// A detector from its parts; `weights` must have one entry per HOG feature
    /// ([`HogOptions::descriptor_len`]) and all values must be finite.
    pub fn new(options: HogSvmOptions, weights: Vec<f32>, bias: f32) -> Result<Self, DetectError> {
        options.validate()?;
        let expected = options.hog.descriptor_len();
        if weights.len() != expected {
            return Err(DetectError::BadInput {
                reason: format!("{} SVM weights for {expected} HOG features", weights.len()),
            });
        }
        if !bias.is_finite() || weights.iter().any(|w| !w.is_finite()) {
            return Err(DetectError::BadInput {
                reason: "SVM weights or bias not finite".into(),
            });
        }
        Ok(Self {
            options,
            weights,
            bias,
        })
    }

    /// The options it was built with.
    pub fn options(&self) -> &HogSvmOptions {
        &self.options
    }

    /// Replaces the search options (threshold, size range, suppression, ...) after
    /// training; the HOG geometry must stay the one the weights were trained for.
    pub fn set_options(&mut self, options: HogSvmOptions) -> Result<(), DetectError> {
        options.validate()?;
        if options.hog != self.options.hog {
            return Err(DetectError::BadInput {
                reason: "the HOG options differ from the ones the SVM was trained with".into(),
            });
        }
        self.options = options;
        Ok(())
    }

    /// The SVM's weights, in descriptor order (see [`hog`]).
    pub fn weights(&self) -> &[f32] {
        &self.weights
    }

    /// The SVM's bias.
    pub fn bias(&self) -> f32 {
        self.bias
    }

    /// Trains on `examples`, frames with their ground-truth gauge boxes (image pixels).
    ///
    /// Positives: each box made square around its centre, `positives_per_box` times (exact,
    /// then jittered) and mirrored, resampled into the window; boxes too small or too large
    /// for the pyramid (beyond half a step outside `min_size_px..max_size_px`) are left out.
    /// Negatives: `negatives_per_image` random windows per frame with IoU below 0.3 to
    /// every box. Then `hard_negative_rounds` rounds each run the detector on the training
    /// frames and add up to `hard_negatives_per_image` new false positives (score above -1,
    /// IoU below 0.3 to every box) per frame, retraining from the previous solution.
    /// `progress` receives one line per stage. Deterministic for a given seed.
    pub fn train(
        examples: &[(image::RgbImage, Vec<BoxPx>)],
        options: HogSvmOptions,
        progress: &dyn Fn(&str),
    ) -> Result<Self, DetectError> {
        options.validate()?;
        if examples.is_empty() {
            return Err(DetectError::BadInput {
                reason: "no training frames".into(),
            });
        }
        for (k, (_, boxes)) in examples.iter().enumerate() {
            if let Some(b) = boxes
                .iter()
                .find(|b| b.xywh().iter().any(|v| !v.is_finite()))
            {
                return Err(DetectError::BadInput {
                    reason: format!("frame {k} has a non-finite box {:?}", b.xywh()),
                });
            }
        }
        let dim = options.hog.descriptor_len();
        progress(&format!(
            "sampling windows from {} frames ({dim} HOG features per window)",
            examples.len()
        ));
        let sampled: Vec<(Vec<f32>, Vec<f32>)> = examples
            .par_iter()
            .enumerate()
            .map(|(k, (image, boxes))| sample_windows(&options, k, image, boxes))
            .collect();
        let mut features = Vec::new();
        let mut labels = Vec::new();
        for (positives, _) in &sampled {
            features.extend_from_slice(positives);
            labels.extend(std::iter::repeat_n(true, positives.len() / dim));
        }
        let n_positive = labels.len();
        for (_, negatives) in &sampled {
            features.extend_from_slice(negatives);
            labels.extend(std::iter::repeat_n(false, negatives.len() / dim));
        }
        drop(sampled);
        if n_positive == 0 {
            return Err(DetectError::BadInput {
                reason: format!(
                    "no ground-truth box within the detector's size range ({} px and up)",
                    options.min_size_px
                ),
            });
        }
        if n_positive == labels.len() {
            return Err(DetectError::BadInput {
                reason: "no room for negative windows in the training frames".into(),
            });
        }
        let fit = train_linear_svm(&features, &labels, &options.svm, options.seed, None)?;
        progress(&format!(
            "SVM on {n_positive} positives and {} negatives: {} epochs{}",
            labels.len() - n_positive,
            fit.epochs,
            if fit.converged {
                ""
            } else {
                " (not converged)"
            }
        ));
        let mut alphas = fit.alphas;
        let mut detector = Self {
            weights: fit.svm.weights,
            bias: fit.svm.bias,
            options,
        };
        let mut mined: Vec<HashSet<[u32; 3]>> = vec![HashSet::new(); examples.len()];
        for round in 0..detector.options.hard_negative_rounds {
            let hard: Vec<Vec<([u32; 3], Vec<f32>)>> = examples
                .par_iter()
                .zip(&mined)
                .map(|((image, boxes), seen)| detector.hard_negatives(image, boxes, seen))
                .collect();
            let mut added = 0;
            for (seen, found) in mined.iter_mut().zip(hard) {
                for (key, descriptor) in found {
                    seen.insert(key);
                    features.extend_from_slice(&descriptor);
                    labels.push(false);
                    added += 1;
                }
            }
            if added == 0 {
                progress(&format!(
                    "hard-negative round {}: no new false positives",
                    round + 1
                ));
                break;
            }
            let seed = detector.options.seed.wrapping_add(round as u64 + 1);
            let fit = train_linear_svm(
                &features,
                &labels,
                &detector.options.svm,
                seed,
                Some(&alphas),
            )?;
            progress(&format!(
                "hard-negative round {}: {added} false positives added, {} negatives, {} epochs{}",
                round + 1,
                labels.len() - n_positive,
                fit.epochs,
                if fit.converged {
                    ""
                } else {
                    " (not converged)"
                }
            ));
            alphas = fit.alphas;
            detector.weights = fit.svm.weights;
            detector.bias = fit.svm.bias;
        }
        Ok(detector)
    }

    /// Gauge boxes (image pixels, clipped to the frame) scoring above the options'
    /// threshold, after non-maximum suppression, best first.
    pub fn detect(&self, image: &image::RgbImage) -> Vec<(BoxPx, f32)> {
        self.detect_scored(image, self.options.threshold)
    }

    /// Like [`HogSvmDetector::detect`] with the threshold `min_score` instead (for
    /// sweeping it). A very low `min_score` keeps every window of the pyramid, which makes
    /// the suppression slow; -1 (the margin) is low enough for ROC curves in practice.
    pub fn detect_scored(&self, image: &image::RgbImage, min_score: f32) -> Vec<(BoxPx, f32)> {
        let frame = RgbF32::from_rgb8(image);
        let windows = self.scan(&frame, min_score);
        let (boxes, scores) = self.suppressed_boxes(&frame, &windows);
        boxes.into_iter().zip(scores).collect()
    }

    /// The score of one gauge box (image pixels) of `image`: its square window resampled on
    /// its own (the training path), without the pyramid's quantisation.
    pub fn score_object(&self, image: &image::RgbImage, object: &BoxPx) -> f32 {
        let frame = RgbF32::from_rgb8(image);
        let window = self.options.window_from_object(object);
        svm::dot(
            &self.weights,
            &window_features(&self.options, &frame, &window),
        ) + self.bias
    }

    /// The model as JSON (format tag, options, weights, bias).
    pub fn to_json(&self) -> String {
        let file = ModelFile {
            format: MODEL_FORMAT.into(),
            options: self.options.clone(),
            weights: self.weights.clone(),
            bias: self.bias,
        };
        // Plain numbers and strings (all finite, checked at construction): cannot fail.
        serde_json::to_string(&file).expect("a HOG-SVM model serialises")
    }

    /// Reads a model written by [`HogSvmDetector::to_json`].
    pub fn from_json(json: &str) -> Result<Self, DetectError> {
        let bad = |reason: String| DetectError::BadWeights { reason };
        let file: ModelFile =
            serde_json::from_str(json).map_err(|e| bad(format!("HOG-SVM model: {e}")))?;
        if file.format != MODEL_FORMAT {
            return Err(bad(format!(
                "format {:?}, expected {MODEL_FORMAT:?}",
                file.format
            )));
        }
        Self::new(file.options, file.weights, file.bias).map_err(|e| match e {
            DetectError::BadInput { reason } => bad(reason),
            other => other,
        })
    }

    /// Writes [`HogSvmDetector::to_json`] to `path`.
    pub fn save(&self, path: &Path) -> Result<(), DetectError> {
        std::fs::write(path, self.to_json()).map_err(|source| DetectError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Reads a model saved by [`HogSvmDetector::save`].
    pub fn load(path: &Path) -> Result<Self, DetectError> {
        let json = std::fs::read_to_string(path).map_err(|source| DetectError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json(&json)
    }

    /// Every window of the pyramid scoring at least `min_score`, levels in parallel.
    fn scan(&self, frame: &RgbF32, min_score: f32) -> Vec<ScoredWindow> {
        let scales = self.options.pyramid_scales(frame.width, frame.height);
        scales
            .par_iter()
            .map(|&scale| self.scan_level(frame, scale, min_score))
            .collect::<Vec<_>>()
            .concat()
    }

    /// One pyramid level: resample, compute the cell grid and blocks once, slide.
    fn scan_level(&self, frame: &RgbF32, scale: f32, min_score: f32) -> Vec<ScoredWindow> {
        let hog = &self.options.hog;
        let cell = hog.cell_px;
        let pad = self.options.pad_cells;
        let cells_wide = (frame.width as f32 * scale / cell as f32).floor() as usize;
        let cells_high = (frame.height as f32 * scale / cell as f32).floor() as usize;
        if cells_wide == 0
            || cells_high == 0
            || cells_wide + 2 * pad < hog.window_cells()
            || cells_high + 2 * pad < hog.window_cells()
        {
            return Vec::new();
        }
        let level = hog::resample(
            frame,
            [0.0, 0.0],
            scale,
            cells_wide * cell,
            cells_high * cell,
        );
        let cells = CellGrid::compute(&level, PixelRect::whole(&level), hog).padded(pad);
        let blocks = BlockGrid::from_cells(&cells, hog);
        let window_blocks = hog.window_blocks();
        let (cols, rows) = blocks.window_positions(window_blocks);
        let side = hog.window_px as f32 / scale;
        let mut found = Vec::new();
        for row in 0..rows {
            for col in 0..cols {
                let score = blocks.window_dot(col, row, window_blocks, &self.weights) + self.bias;
                if score >= min_score {
                    let x = (col as f32 - pad as f32) * cell as f32 / scale;
                    let y = (row as f32 - pad as f32) * cell as f32 / scale;
                    found.push(ScoredWindow {
                        window: BoxPx::from_xywh([x, y, side, side]),
                        score,
                    });
                }
            }
        }
        found
    }

    /// The object boxes of `windows`, clipped to the frame, after non-maximum suppression,
    /// best first (with their scores).
    fn suppressed_boxes(&self, frame: &RgbF32, windows: &[ScoredWindow]) -> (Vec<BoxPx>, Vec<f32>) {
        let (width, height) = (frame.width as f32, frame.height as f32);
        let boxes: Vec<BoxPx> = windows
            .iter()
            .map(|w| {
                self.options
                    .object_from_window(&w.window)
                    .clipped(width, height)
            })
            .collect();
        let scores: Vec<f32> = windows.iter().map(|w| w.score).collect();
        non_maximum_suppression(&boxes, &scores, self.options.nms_iou)
            .into_iter()
            .filter(|&i| boxes[i].area() > 0.0)
            .map(|i| (boxes[i], scores[i]))
            .unzip()
    }

    /// New false positives on a training frame: windows above the margin, after
    /// suppression, overlapping no ground-truth box, not mined before (`seen` holds window
    /// keys), best first, with their descriptors.
    fn hard_negatives(
        &self,
        image: &image::RgbImage,
        truth: &[BoxPx],
        seen: &HashSet<[u32; 3]>,
    ) -> Vec<([u32; 3], Vec<f32>)> {
        let frame = RgbF32::from_rgb8(image);
        let mut windows = self.scan(&frame, HARD_NEGATIVE_MIN_SCORE);
        // An early model may pass a large share of the pyramid; suppression only needs the
        // best of them (stable sort: ties keep scan order, so mining stays deterministic).
        windows.sort_by(|a, b| b.score.total_cmp(&a.score));
        windows.truncate(MINING_CANDIDATES);
        let (width, height) = (frame.width as f32, frame.height as f32);
        let boxes: Vec<BoxPx> = windows
            .iter()
            .map(|w| {
                self.options
                    .object_from_window(&w.window)
                    .clipped(width, height)
            })
            .collect();
        let scores: Vec<f32> = windows.iter().map(|w| w.score).collect();
        non_maximum_suppression(&boxes, &scores, self.options.nms_iou)
            .into_iter()
            .filter(|&i| truth.iter().all(|t| iou(&boxes[i], t) < NEGATIVE_MAX_IOU))
            .map(|i| {
                let w = windows[i].window;
                (i, [w.x.to_bits(), w.y.to_bits(), w.w.to_bits()])
            })
            .filter(|(_, key)| !seen.contains(key))
            .take(self.options.hard_negatives_per_image)
            .map(|(i, key)| {
                (
                    key,
                    window_features(&self.options, &frame, &windows[i].window),
                )
            })
            .collect()
    }
}

/// The descriptor of a square `window` (image pixels) of `frame`: the window resampled to
/// `window_px` square with the same filter as the pyramid (plus a pixel all round for the
/// gradients at its edge), the part outside the frame treated as absent (as the pyramid's
/// padding cells are).
fn window_features(options: &HogSvmOptions, frame: &RgbF32, window: &BoxPx) -> Vec<f32> {
    let (crop, valid) = crop_window(options, frame, window);
    hog::window_descriptor(&crop, valid, [1, 1], &options.hog)
}

/// `window` (square, image pixels) resampled to the HOG window with a one-pixel margin
/// (`window_px + 2` square, the window at `[1, 1]`), and the part of it inside the frame.
fn crop_window(options: &HogSvmOptions, frame: &RgbF32, window: &BoxPx) -> (RgbF32, PixelRect) {
    let n = options.hog.window_px + 2;
    let scale = options.hog.window_px as f32 / window.w;
    let origin = [window.x - 1.0 / scale, window.y - 1.0 / scale];
    let crop = hog::resample(frame, origin, scale, n, n);
    // Output pixel u's centre maps to origin + (u + 0.5) / scale; keep those in [0, W).
    let range = |origin: f32, len: usize| {
        let lo = (-origin * scale - 0.5).ceil().clamp(0.0, n as f32) as usize;
        let hi = ((len as f32 - origin) * scale - 0.5)
            .ceil()
            .clamp(0.0, n as f32) as usize;
        (lo, hi.max(lo))
    };
    let (x0, x1) = range(origin[0], frame.width);
    let (y0, y1) = range(origin[1], frame.height);
    (crop, PixelRect { x0, y0, x1, y1 })
}

/// Positive and negative descriptors (concatenated rows) sampled from training frame `k`.
fn sample_windows(
    options: &HogSvmOptions,
    k: usize,
    image: &image::RgbImage,
    truth: &[BoxPx],
) -> (Vec<f32>, Vec<f32>) {
    let mut rng = SplitMix64::new(options.seed ^ SplitMix64::new(k as u64).next_u64());
    let frame = RgbF32::from_rgb8(image);
    let max_size = options
        .max_size_px
        .unwrap_or(frame.width.min(frame.height) as f32)
        .max(options.min_size_px);
    let half_step = options.pyramid_step.sqrt();
    // Jitter of the centre: up to half a cell of the window, in object sides.
    let shift = 0.5 * options.hog.cell_px as f32 / options.object_px();
    let mut positives = Vec::new();
    for b in truth {
        let side = b.w.max(b.h);
        if side < options.min_size_px / half_step || side > max_size * half_step {
            continue;
        }
        let [cx, cy] = b.center();
        for j in 0..options.positives_per_box {
            let (dx, dy, s) = if j == 0 {
                (0.0, 0.0, side)
            } else {
                let dx = (rng.next_f32() * 2.0 - 1.0) * shift * side;
                let dy = (rng.next_f32() * 2.0 - 1.0) * shift * side;
                let s = side * half_step.powf(rng.next_f32() * 2.0 - 1.0);
                (dx, dy, s)
            };
            let object = BoxPx::from_center(cx + dx, cy + dy, s, s);
            let window = options.window_from_object(&object);
            let (crop, valid) = crop_window(options, &frame, &window);
            positives.extend(hog::window_descriptor(&crop, valid, [1, 1], &options.hog));
            // The margin is symmetric, so the mirrored window is still at [1, 1].
            let mirrored = crop.flipped_horizontally();
            let valid = valid.flipped_horizontally(crop.width);
            positives.extend(hog::window_descriptor(
                &mirrored,
                valid,
                [1, 1],
                &options.hog,
            ));
        }
    }
    let mut negatives = Vec::new();
    let (width, height) = (frame.width as f32, frame.height as f32);
    let log_range = (max_size / options.min_size_px).ln();
    let mut found = 0;
    for _ in 0..options.negatives_per_image * NEGATIVE_ATTEMPTS_PER_SAMPLE {
        if found == options.negatives_per_image {
            break;
        }
        let side = options.min_size_px * (rng.next_f32() * log_range).exp();
        let cx = side / 2.0 + rng.next_f32() * (width - side).max(0.0);
        let cy = side / 2.0 + rng.next_f32() * (height - side).max(0.0);
        let object = BoxPx::from_center(cx, cy, side, side);
        if truth.iter().any(|t| iou(&object, t) >= NEGATIVE_MAX_IOU) {
            continue;
        }
        negatives.extend(window_features(
            options,
            &frame,
            &options.window_from_object(&object),
        ));
        found += 1;
    }
    (positives, negatives)
}

/// SplitMix64 (Steele, Lea & Flood 2014): a tiny seeded generator for sampling.
#[derive(Debug, Clone)]
pub(crate) struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator seeded with `seed`.
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next 64 random bits.
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub(crate) fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in `0..n` (`n > 0`).
    pub(crate) fn below(&mut self, n: usize) -> usize {
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    /// Distance from `p` to the segment `a`-`b`.
    fn segment_distance(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = (dx * dx + dy * dy).max(1e-12);
        let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0);
        ((p[0] - a[0] - t * dx).powi(2) + (p[1] - a[1] - t * dy).powi(2)).sqrt()
    }

    /// A seeded synthetic frame: a textured, cluttered background (waves, rectangles,
    /// outlines, thick lines, noise) with one to three round gauges of radius
    /// `radius_px.0..radius_px.1` (bright face, dark rim, ticks over 270 degrees, needle,
    /// hub), and the gauges' boxes.
    fn synthetic_frame(
        seed: u64,
        width: usize,
        height: usize,
        radius_px: (f32, f32),
    ) -> (image::RgbImage, Vec<BoxPx>) {
        let mut rng = SplitMix64::new(seed);
        let mut px = vec![[0.0f32; 3]; width * height];
        let base: [f32; 3] = std::array::from_fn(|_| 0.25 + 0.4 * rng.next_f32());
        let waves: Vec<[f32; 4]> = (0..3)
            .map(|_| {
                let f = 0.02 + 0.3 * rng.next_f32();
                let a = rng.next_f32() * std::f32::consts::TAU;
                [
                    f * a.cos(),
                    f * a.sin(),
                    rng.next_f32() * 6.0,
                    0.03 + 0.07 * rng.next_f32(),
                ]
            })
            .collect();
        for y in 0..height {
            for x in 0..width {
                let t: f32 = waves
                    .iter()
                    .map(|w| w[3] * (w[0] * x as f32 + w[1] * y as f32 + w[2]).sin())
                    .sum();
                px[y * width + x] = base.map(|c| c + t);
            }
        }
        let colour = |rng: &mut SplitMix64| -> [f32; 3] { std::array::from_fn(|_| rng.next_f32()) };
        for _ in 0..10 {
            let (rw, rh) = (8 + rng.below(70), 8 + rng.below(70));
            let (x0, y0) = (rng.below(width), rng.below(height));
            let c = colour(&mut rng);
            let outline = rng.below(2) == 0;
            for y in y0..(y0 + rh).min(height) {
                for x in x0..(x0 + rw).min(width) {
                    let edge = x < x0 + 3 || y < y0 + 3 || x + 3 >= x0 + rw || y + 3 >= y0 + rh;
                    if !outline || edge {
                        px[y * width + x] = c;
                    }
                }
            }
        }
        for _ in 0..4 {
            let a = [
                rng.next_f32() * width as f32,
                rng.next_f32() * height as f32,
            ];
            let b = [
                rng.next_f32() * width as f32,
                rng.next_f32() * height as f32,
            ];
            let (thick, c) = (1.0 + 3.0 * rng.next_f32(), colour(&mut rng));
            for y in 0..height {
                for x in 0..width {
                    if segment_distance([x as f32, y as f32], a, b) < thick {
                        px[y * width + x] = c;
                    }
                }
            }
        }
        let wanted = 1 + rng.below(3);
        let mut gauges: Vec<[f32; 3]> = Vec::new();
        for _ in 0..wanted * 20 {
            if gauges.len() == wanted {
                break;
            }
            let r = radius_px.0 + rng.next_f32() * (radius_px.1 - radius_px.0);
            let cx = r + 1.0 + rng.next_f32() * (width as f32 - 2.0 * r - 2.0);
            let cy = r + 1.0 + rng.next_f32() * (height as f32 - 2.0 * r - 2.0);
            if gauges
                .iter()
                .all(|g| (g[0] - cx).hypot(g[1] - cy) > g[2] + r + 6.0)
            {
                gauges.push([cx, cy, r]);
            }
        }
        for &[cx, cy, r] in &gauges {
            let face: [f32; 3] = std::array::from_fn(|_| 0.8 + 0.17 * rng.next_f32());
            let rim: [f32; 3] = std::array::from_fn(|_| 0.05 + 0.2 * rng.next_f32());
            let rim_width = 0.12 + 0.06 * rng.next_f32();
            let needle_rad =
                0.75 * std::f32::consts::PI + rng.next_f32() * 1.5 * std::f32::consts::PI;
            let tip = [
                cx + 0.7 * r * needle_rad.cos(),
                cy + 0.7 * r * needle_rad.sin(),
            ];
            let ticks: Vec<[f32; 2]> = (0..11)
                .map(|k| {
                    let a = 0.75 * std::f32::consts::PI + k as f32 * 0.15 * std::f32::consts::PI;
                    [a.cos(), a.sin()]
                })
                .collect();
            for y in (cy - r).floor().max(0.0) as usize..((cy + r).ceil() as usize).min(height) {
                for x in (cx - r).floor().max(0.0) as usize..((cx + r).ceil() as usize).min(width) {
                    let p = [x as f32 + 0.5, y as f32 + 0.5];
                    let d = (p[0] - cx).hypot(p[1] - cy);
                    if d > r {
                        continue;
                    }
                    let mut c = if d > r * (1.0 - rim_width) { rim } else { face };
                    let on_tick = d > 0.66 * r
                        && d < 0.8 * r
                        && ticks.iter().any(|t| {
                            ((p[0] - cx) * t[1] - (p[1] - cy) * t[0]).abs() < 0.7 + 0.02 * r
                                && (p[0] - cx) * t[0] + (p[1] - cy) * t[1] > 0.0
                        });
                    if on_tick
                        || d < 0.08 * r
                        || segment_distance(p, [cx, cy], tip) < 0.8 + 0.03 * r
                    {
                        c = rim;
                    }
                    px[y * width + x] = c;
                }
            }
        }
        let mut img = image::RgbImage::new(width as u32, height as u32);
        for (out, p) in img.pixels_mut().zip(&px) {
            out.0 = p.map(|c| {
                ((c + 0.1 * (rng.next_f32() - 0.5)).clamp(0.0, 1.0) * 255.0).round() as u8
            });
        }
        let boxes = gauges
            .iter()
            .map(|&[cx, cy, r]| BoxPx::from_center(cx, cy, 2.0 * r, 2.0 * r))
            .collect();
        (img, boxes)
    }

    /// The end-to-end test's training options: 320x180 frames, gauges 30 to 100 pixels.
    fn small_frame_options() -> HogSvmOptions {
        HogSvmOptions {
            min_size_px: 28.0,
            max_size_px: Some(110.0),
            seed: 3,
            ..HogSvmOptions::default()
        }
    }

    fn frames(first_seed: u64, n: u64) -> Vec<(image::RgbImage, Vec<BoxPx>)> {
        (first_seed..first_seed + n)
            .map(|s| synthetic_frame(s, 320, 180, (15.0, 50.0)))
            .collect()
    }

    #[test]
    fn finds_every_synthetic_gauge_in_unseen_frames() {
        let train = frames(1000, 20);
        let test = frames(5000, 8);
        let started = Instant::now();
        let detector =
            HogSvmDetector::train(&train, small_frame_options(), &|m| eprintln!("{m}")).unwrap();
        let train_secs = started.elapsed().as_secs_f32();
        let started = Instant::now();
        let mut misses = Vec::new();
        let mut false_positives = 0;
        let mut ious = Vec::new();
        for (k, (image, truth)) in test.iter().enumerate() {
            let found = detector.detect(image);
            for t in truth {
                let best = found.iter().map(|(b, _)| iou(b, t)).fold(0.0, f32::max);
                ious.push(best);
                if best < 0.5 {
                    misses.push((k, t.xywh(), best));
                }
            }
            false_positives += found
                .iter()
                .filter(|(b, _)| truth.iter().all(|t| iou(b, t) < 0.5))
                .count();
        }
        let detect_ms = started.elapsed().as_secs_f32() * 1000.0 / test.len() as f32;
        let gauges: usize = test.iter().map(|(_, t)| t.len()).sum();
        eprintln!(
            "train {train_secs:.2} s; {gauges} gauges, {} missed, {false_positives} false positives, \
             mean best IoU {:.3}; {detect_ms:.1} ms per 320x180 frame",
            misses.len(),
            ious.iter().sum::<f32>() / ious.len() as f32
        );
        assert!(misses.is_empty(), "missed {misses:?}");
        assert!(false_positives <= 5, "{false_positives} false positives");
    }

    #[test]
    fn training_is_deterministic_and_the_model_round_trips_through_json() {
        let train = frames(77, 4);
        let options = HogSvmOptions {
            negatives_per_image: 15,
            hard_negative_rounds: 1,
            ..small_frame_options()
        };
        let quiet = |_: &str| {};
        let a = HogSvmDetector::train(&train, options.clone(), &quiet).unwrap();
        let b = HogSvmDetector::train(&train, options, &quiet).unwrap();
        assert_eq!(a, b);
        let back = HogSvmDetector::from_json(&a.to_json()).unwrap();
        assert_eq!(back, a);
        let image = &train[0].0;
        assert_eq!(
            back.detect_scored(image, -0.5),
            a.detect_scored(image, -0.5)
        );
        // Detections are best first, above the threshold, inside the frame, and no two
        // overlap beyond the suppression threshold.
        let found = a.detect_scored(image, -0.5);
        assert!(found.windows(2).all(|w| w[0].1 >= w[1].1));
        for (i, (bi, si)) in found.iter().enumerate() {
            assert!(*si >= -0.5);
            assert!(bi.x >= 0.0 && bi.y >= 0.0 && bi.x + bi.w <= 320.0 && bi.y + bi.h <= 180.0);
            assert!(found[i + 1..].iter().all(|(bj, _)| iou(bi, bj) <= 0.45));
        }
    }

    #[test]
    fn bad_inputs_are_errors_and_tiny_frames_have_no_detections() {
        let quiet = |_: &str| {};
        assert!(HogSvmDetector::train(&[], HogSvmOptions::default(), &quiet).is_err());
        let empty_truth = vec![(image::RgbImage::new(100, 100), Vec::new())];
        assert!(HogSvmDetector::train(&empty_truth, HogSvmOptions::default(), &quiet).is_err());
        let bad_step = HogSvmOptions {
            pyramid_step: 1.0,
            ..HogSvmOptions::default()
        };
        assert!(bad_step.validate().is_err());
        let bad_window = HogSvmOptions {
            hog: HogOptions {
                window_px: 60,
                ..HogOptions::default()
            },
            ..HogSvmOptions::default()
        };
        assert!(bad_window.validate().is_err());
        assert!(HogSvmDetector::new(HogSvmOptions::default(), vec![0.0; 10], 0.0).is_err());
        assert!(matches!(
            HogSvmDetector::from_json(
                "{\"format\": \"gaugebot-hog-svm/1\", \"weights\": [1.0], \"bias\": 0.0, \"options\": {}}"
            ),
            Err(DetectError::BadWeights { .. })
        ));
        assert!(matches!(
            HogSvmDetector::from_json("not json"),
            Err(DetectError::BadWeights { .. })
        ));
        let mut detector =
            HogSvmDetector::new(HogSvmOptions::default(), vec![0.01; 1764], 1.0).unwrap();
        assert!(detector.detect(&image::RgbImage::new(0, 0)).is_empty());
        assert!(detector.detect(&image::RgbImage::new(20, 9)).is_empty());
        // A frame of exactly one window at the coarsest level gives boxes inside it.
        let found = detector.detect(&image::RgbImage::new(48, 48));
        assert!(!found.is_empty() && found.iter().all(|(b, _)| b.x >= 0.0 && b.x + b.w <= 48.0));
        let changed_hog = HogSvmOptions {
            hog: HogOptions {
                bins: 8,
                ..HogOptions::default()
            },
            ..HogSvmOptions::default()
        };
        assert!(detector.set_options(changed_hog).is_err());
    }

    #[test]
    fn the_pyramid_covers_the_size_range_and_windows_map_back_to_boxes() {
        let options = HogSvmOptions::default();
        let scales = options.pyramid_scales(768, 432);
        assert!((scales[0] - 2.0).abs() < 1e-6);
        let last = scales[scales.len() - 1];
        assert!(
            last <= 48.0 / 432.0 && last * 1.2 > 48.0 / 432.0,
            "{scales:?}"
        );
        assert!(scales.windows(2).all(|w| (w[0] / w[1] - 1.2).abs() < 1e-4));
        let object = BoxPx::from_xywh([10.0, 20.0, 30.0, 40.0]);
        let window = options.window_from_object(&object);
        assert_eq!(window.center(), object.center());
        assert!((window.w - 40.0 / 0.75).abs() < 1e-4 && window.w == window.h);
        let back = options.object_from_window(&window);
        assert!((back.w - 40.0).abs() < 1e-4);
        // The crop path's valid region (66 square, the window at [1, 1]): a window hanging
        // 8 pixels over the left and top edges (scale 1) keeps crop columns and rows 9.. .
        let frame = RgbF32::new(100, 80);
        let (_, valid) = crop_window(
            &options,
            &frame,
            &BoxPx::from_xywh([-8.0, -8.0, 64.0, 64.0]),
        );
        assert_eq!(
            valid,
            PixelRect {
                x0: 9,
                y0: 9,
                x1: 66,
                y1: 66
            }
        );
        let (_, valid) = crop_window(
            &options,
            &frame,
            &BoxPx::from_xywh([60.0, 50.0, 64.0, 64.0]),
        );
        assert_eq!(
            valid,
            PixelRect {
                x0: 0,
                y0: 0,
                x1: 41,
                y1: 31
            }
        );
    }

    #[test]
    fn the_crop_path_matches_the_pyramid_for_an_aligned_window() {
        // A window taken at a level's scale and cell-aligned position has the same
        // descriptor through the training crop as through the level's grid.
        let (image, _) = synthetic_frame(9, 160, 120, (15.0, 30.0));
        let frame = RgbF32::from_rgb8(&image);
        let weights: Vec<f32> = {
            let mut rng = SplitMix64::new(1);
            (0..1764).map(|_| rng.next_f32() - 0.5).collect()
        };
        let options = HogSvmOptions {
            min_size_px: 30.0,
            ..HogSvmOptions::default()
        };
        let detector = HogSvmDetector::new(options.clone(), weights.clone(), 0.25).unwrap();
        let scale = options.pyramid_scales(160, 120)[2];
        let windows = detector.scan_level(&frame, scale, f32::NEG_INFINITY);
        assert!(!windows.is_empty());
        let mut checked = 0;
        for w in windows.iter().step_by(7) {
            let crop = window_features(&options, &frame, &w.window);
            let score = svm::dot(&weights, &crop) + 0.25;
            // Windows over the padding agree too; only at the right and bottom, where the
            // level drops the pixels beyond its last whole cell and the crop keeps them,
            // they differ, so those are left out.
            let inner = w.window.x + w.window.w + 1.0 / scale
                <= (160.0 * scale / 8.0).floor() * 8.0 / scale
                && w.window.y + w.window.h + 1.0 / scale
                    <= (120.0 * scale / 8.0).floor() * 8.0 / scale;
            if inner {
                checked += 1;
                assert!(
                    (score - w.score).abs() < 2e-3,
                    "{score} vs {} at {:?}",
                    w.score,
                    w.window
                );
            }
        }
        assert!(checked > 5, "{checked}");
    }

    /// Time per 768x432 frame with the default search (24 px to the frame height); run with
    /// `cargo test --release -p gaugebot-detect --lib baseline::tests::time -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn time_per_wide_frame() {
        let train = frames(1000, 10);
        let options = HogSvmOptions {
            hard_negative_rounds: 1,
            ..small_frame_options()
        };
        let mut detector = HogSvmDetector::train(&train, options, &|_| {}).unwrap();
        detector.set_options(HogSvmOptions::default()).unwrap();
        let wide: Vec<_> = (0..5)
            .map(|s| synthetic_frame(s, 768, 432, (12.0, 180.0)))
            .collect();
        let _ = detector.detect(&wide[0].0);
        let started = Instant::now();
        let mut n = 0;
        for (image, _) in &wide {
            n += detector.detect(image).len();
        }
        let ms = started.elapsed().as_secs_f32() * 1000.0 / wide.len() as f32;
        eprintln!(
            "{ms:.1} ms per 768x432 frame ({} levels, {n} boxes)",
            HogSvmOptions::default().pyramid_scales(768, 432).len()
        );
    }
}
