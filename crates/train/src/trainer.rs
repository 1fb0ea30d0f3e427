//! The training loop: Adam on augmented crops, a checkpoint every few minutes (weights in
//! single precision and the step reached), the exported half-precision weights beside it,
//! and a CSV loss log; `resume` continues from the checkpoint.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::TensorData;
use gaugebot_detect::anchors::{kmeans_anchors, mean_best_iou};
use gaugebot_detect::arch::{ANCHORS_PER_SCALE, STRIDES};
use gaugebot_detect::weights::{DetectorWeights, StoredPrecision};
use gaugebot_sim::rng::{Rng, mix64};
use rayon::prelude::*;

use crate::data::{AugmentOptions, Augmented, Example, augment, load_dataset};
use crate::error::TrainError;
use crate::loss::{build_targets, scale_loss};
use crate::model::YoloTinyDw;

/// How to train.
#[derive(Debug, Clone)]
pub struct TrainConfig {
    /// Dataset folders (`gaugebot dataset --task detect`).
    pub data_dirs: Vec<PathBuf>,
    /// Where the exported weights go; the checkpoint is `<out>.ckpt`, the log `<out>.log.csv`.
    pub out: PathBuf,
    /// Step to stop at (counted from the first run, across resumptions).
    pub steps: usize,
    /// Crops per step.
    pub batch: usize,
    /// Augmentation, including the crop size.
    pub augment: AugmentOptions,
    /// Adam's learning rate after warm-up.
    pub learning_rate: f64,
    /// Steps of linear warm-up from a tenth of the rate.
    pub warmup_steps: usize,
    /// Step from which the rate falls along a cosine to [`FINAL_RATE_FRACTION`] of itself at
    /// `steps`; `None` keeps it constant.
    pub decay_from: Option<usize>,
    /// Seed of the crops' draws.
    pub seed: u64,
    /// Seconds between checkpoints.
    pub checkpoint_every_secs: f64,
    /// Continue from `<out>.ckpt`.
    pub resume: bool,
    /// Start from these weights (a new stage, e.g. larger crops) instead of from scratch.
    pub init_from: Option<PathBuf>,
    /// A type-head stage: only the output convolutions learn, from the class term alone
    /// and without weight decay, so boxes and objectness stay exactly as they were
    /// ([`YoloTinyDw::with_only_outputs_trainable`]).
    pub type_head_only: bool,
}

/// Where the cosine decay ends, as a fraction of the learning rate.
pub const FINAL_RATE_FRACTION: f64 = 0.05;

/// The learning rate's multiplier at `step` of a run that began (or resumed) at `start`:
/// warm-up from a tenth over the first `warmup_steps` of the run (Adam's moments restart on
/// resumption, so each run warms up again), then the optional cosine decay.
pub fn rate_factor(step: usize, start: usize, config: &TrainConfig) -> f64 {
    let since_start = step.saturating_sub(start);
    let warm = if since_start < config.warmup_steps {
        0.1 + 0.9 * since_start as f64 / config.warmup_steps as f64
    } else {
        1.0
    };
    let decay = match config.decay_from {
        Some(from) if step >= from && config.steps > from => {
            let t = ((step - from) as f64 / (config.steps - from) as f64).min(1.0);
            FINAL_RATE_FRACTION
                + (1.0 - FINAL_RATE_FRACTION) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
        }
        _ => 1.0,
    };
    warm * decay
}

/// What the loop reports after each step.
#[derive(Debug, Clone, Copy)]
pub struct TrainProgress {
    /// Steps done.
    pub step: usize,
    /// Steps to reach.
    pub steps: usize,
    /// Total loss of the step.
    pub loss: f32,
    /// Box term.
    pub boxes: f32,
    /// Objectness term.
    pub objectness: f32,
    /// Class term.
    pub classes: f32,
    /// Gauges learned from in this step.
    pub positives: usize,
    /// Seconds the step took.
    pub step_secs: f64,
    /// A checkpoint was written after this step.
    pub checkpointed: bool,
}

/// The class names: the generic `gauge` first, then every built-in type.
pub fn class_names() -> Vec<String> {
    let mut classes = vec![gaugebot_sim::GENERIC_GAUGE_TYPE.to_string()];
    classes.extend(gaugebot_gauge::builtins().into_iter().map(|s| s.name));
    classes
}

fn path_with(out: &Path, suffix: &str) -> PathBuf {
    let mut s = out.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

/// Trains, calling `progress` after every step. Returns the step reached.
pub fn train(
    config: &TrainConfig,
    progress: &mut dyn FnMut(&TrainProgress),
) -> Result<usize, TrainError> {
    if config.batch == 0 || config.steps == 0 {
        return Err(TrainError::BadConfig {
            reason: "batch and steps must be positive".into(),
        });
    }
    if !config.augment.input_px.is_multiple_of(32) || config.augment.input_px < 64 {
        return Err(TrainError::BadConfig {
            reason: format!(
                "input {} px: must be a multiple of 32, at least 64",
                config.augment.input_px
            ),
        });
    }
    let classes = class_names();
    let mut examples: Vec<Example> = Vec::new();
    for dir in &config.data_dirs {
        examples.extend(load_dataset(dir, &classes)?);
    }
    if examples.is_empty() {
        return Err(TrainError::BadData {
            reason: "no training images".into(),
        });
    }
    let ckpt_path = path_with(&config.out, ".ckpt");
    let log_path = path_with(&config.out, ".log.csv");
    let device = Device::flex().autodiff();
    let (mut model, anchors, start) = if config.resume {
        let w = DetectorWeights::load(&ckpt_path)?;
        let step = w.training.get("step").and_then(|v| v.as_u64()).unwrap_or(0) as usize;
        (
            YoloTinyDw::from_weights(&w, &device)?,
            w.anchors_px.clone(),
            step,
        )
    } else if let Some(init) = &config.init_from {
        let w = DetectorWeights::load(init)?;
        (
            YoloTinyDw::from_weights(&w, &device)?,
            w.anchors_px.clone(),
            0,
        )
    } else {
        let anchors = anchors_for(&examples, &config.augment);
        (YoloTinyDw::new(classes.len(), &device), anchors, 0)
    };
    let mut log = fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(|source| TrainError::Io {
            path: log_path.clone(),
            source,
        })?;
    if start == 0 {
        writeln!(
            log,
            "step,loss,boxes,objectness,classes,positives,step_secs"
        )
        .map_err(|source| TrainError::Io {
            path: log_path.clone(),
            source,
        })?;
    }
    if config.type_head_only {
        model = model.with_only_outputs_trainable();
    }
    // Adam's moments start afresh on resumption (only the weights are checkpointed); the
    // warm-up below smooths that restart. A type-head stage has no weight decay: it would
    // shrink the box and objectness rows of the output layers it must leave alone.
    let mut optimizer = AdamConfig::new()
        .with_weight_decay((!config.type_head_only).then(|| WeightDecayConfig::new(5e-4)))
        .init();
    let side = config.augment.input_px;
    let mut last_checkpoint = Instant::now();
    let save = |model: &YoloTinyDw, step: usize| -> Result<(), TrainError> {
        let mut w = model.to_weights(&classes, &anchors);
        w.training = serde_json::json!({
            "step": step,
            "batch": config.batch,
            "input_px": side,
            "learning_rate": config.learning_rate,
            "seed": config.seed,
            "data": config.data_dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>(),
            "images": examples.len(),
        });
        w.save(&ckpt_path, StoredPrecision::F32)?;
        w.save(&config.out, StoredPrecision::F16)?;
        Ok(())
    };
    for step in start..config.steps {
        let began = Instant::now();
        let crops: Vec<Augmented> = (0..config.batch)
            .into_par_iter()
            .map(|i| {
                let mut rng = Rng::derive(mix64(config.seed ^ mix64(step as u64)), i as u64);
                let ex = &examples[rng.below(examples.len())];
                augment(ex, &config.augment, &mut rng)
            })
            .collect();
        let mut flat = Vec::with_capacity(config.batch * 3 * side * side);
        for c in &crops {
            flat.extend_from_slice(&c.values);
        }
        let input = Tensor::<4>::from_data(
            TensorData::new(flat, [config.batch, 3, side, side]),
            &device,
        );
        let (coarse, fine) = model.forward(input);
        let raw_coarse = values_of(&coarse);
        let raw_fine = values_of(&fine);
        let sides = [
            (side / STRIDES[0], side / STRIDES[0]),
            (side / STRIDES[1], side / STRIDES[1]),
        ];
        let boxes: Vec<_> = crops.iter().map(|c| c.boxes.clone()).collect();
        let targets = build_targets(
            &boxes,
            [&raw_coarse, &raw_fine],
            sides,
            &anchors,
            classes.len(),
            [side, side],
        );
        let t0 = scale_loss(coarse, &targets[0], classes.len());
        let t1 = scale_loss(fine, &targets[1], classes.len());
        let scalar = |a: &Tensor<1>, b: &Tensor<1>| (a.clone() + b.clone()).into_scalar::<f32>();
        let (boxes_l, obj_l, cls_l) = (
            scalar(&t0.boxes, &t1.boxes),
            scalar(&t0.objectness, &t1.objectness),
            scalar(&t0.classes, &t1.classes),
        );
        let loss = if config.type_head_only {
            t0.classes.clone() + t1.classes.clone()
        } else {
            t0.total() + t1.total()
        };
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let rate = config.learning_rate * rate_factor(step, start, config);
        model = optimizer.step(rate, model, grads);
        let done = step + 1;
        let checkpointed = last_checkpoint.elapsed().as_secs_f64() >= config.checkpoint_every_secs
            || done == config.steps;
        if checkpointed {
            save(&model, done)?;
            last_checkpoint = Instant::now();
        }
        let report = TrainProgress {
            step: done,
            steps: config.steps,
            loss: boxes_l + obj_l + cls_l,
            boxes: boxes_l,
            objectness: obj_l,
            classes: cls_l,
            positives: targets[0].positives + targets[1].positives,
            step_secs: began.elapsed().as_secs_f64(),
            checkpointed,
        };
        writeln!(
            log,
            "{},{:.5},{:.5},{:.5},{:.5},{},{:.3}",
            report.step,
            report.loss,
            report.boxes,
            report.objectness,
            report.classes,
            report.positives,
            report.step_secs
        )
        .map_err(|source| TrainError::Io {
            path: log_path.clone(),
            source,
        })?;
        progress(&report);
    }
    Ok(config.steps.max(start))
}

/// Six anchors from the training boxes at the inference scale, largest first.
fn anchors_for(examples: &[Example], augment: &AugmentOptions) -> Vec<[f32; 2]> {
    let mut sizes = Vec::new();
    for ex in examples {
        let s =
            augment.inference_long_side_px as f32 / ex.image.width().max(ex.image.height()) as f32;
        for b in &ex.boxes {
            if b.class.is_some() {
                sizes.push([b.bbox.w * s, b.bbox.h * s]);
            }
        }
    }
    let anchors = kmeans_anchors(&sizes, ANCHORS_PER_SCALE * STRIDES.len(), 100);
    debug_assert!(mean_best_iou(&sizes, &anchors) > 0.0);
    if anchors.len() < ANCHORS_PER_SCALE * STRIDES.len() {
        // Too few boxes to cluster (tiny test sets): spread fixed sizes instead.
        return vec![
            [160.0, 160.0],
            [80.0, 80.0],
            [48.0, 48.0],
            [28.0, 28.0],
            [16.0, 16.0],
            [8.0, 8.0],
        ];
    }
    anchors
}

fn values_of(t: &Tensor<4>) -> Vec<f32> {
    t.to_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("float tensors convert to f32")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(decay_from: Option<usize>) -> TrainConfig {
        TrainConfig {
            data_dirs: Vec::new(),
            out: PathBuf::from("w.gbdw"),
            steps: 1000,
            batch: 8,
            augment: AugmentOptions::default(),
            learning_rate: 1e-3,
            warmup_steps: 100,
            decay_from,
            seed: 1,
            checkpoint_every_secs: 60.0,
            resume: false,
            init_from: None,
            type_head_only: false,
        }
    }

    #[test]
    fn rate_warms_up_then_holds_without_decay() {
        let c = config(None);
        assert!((rate_factor(0, 0, &c) - 0.1).abs() < 1e-12);
        assert!((rate_factor(50, 0, &c) - 0.55).abs() < 1e-12);
        assert_eq!(rate_factor(100, 0, &c), 1.0);
        assert_eq!(rate_factor(999, 0, &c), 1.0);
        // A resumed run warms up again from where it resumed.
        assert!((rate_factor(500, 500, &c) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn rate_decays_along_a_cosine_to_the_final_fraction() {
        let c = config(Some(600));
        assert_eq!(rate_factor(599, 0, &c), 1.0);
        assert_eq!(rate_factor(600, 0, &c), 1.0);
        let mid = FINAL_RATE_FRACTION + (1.0 - FINAL_RATE_FRACTION) * 0.5;
        assert!((rate_factor(800, 0, &c) - mid).abs() < 1e-12);
        assert!((rate_factor(1000, 0, &c) - FINAL_RATE_FRACTION).abs() < 1e-12);
        let mut last = 1.0;
        for step in 600..1000 {
            let f = rate_factor(step, 0, &c);
            assert!(f <= last, "the decay never rises (step {step})");
            last = f;
        }
    }
}
