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
use gaugebot_detect::arch::{ANCHORS_PER_SCALE, PAPER_SCALES, STRIDES};
use gaugebot_detect::weights::{DetectorWeights, StoredPrecision};
use gaugebot_sim::rng::{Rng, mix64};
use rayon::prelude::*;

use crate::data::{AugmentOptions, Augmented, Example, augment, load_dataset};
use crate::error::TrainError;
use crate::loss::{FINEST_MAX_SIDE_PX, LossTerms, build_targets, scale_loss, weigh_hard_negatives};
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
    /// Add the stride-8 head to the network (fresh layers and three anchors of the small
    /// training boxes); kept if the network already has it.
    pub add_finest_head: bool,
    /// A stride-8 head stage: only that head learns, so the paper's two heads give exactly
    /// what they gave ([`YoloTinyDw::with_only_finest_head_trainable`]).
    pub finest_head_only: bool,
    /// Weighs up confident false objects: a negative's objectness weight is
    /// `1 + gain * p^2` ([`weigh_hard_negatives`]); 0 is the plain YOLOv3 loss.
    pub hard_negative_gain: f32,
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
    let (mut model, mut anchors, start) = if config.resume {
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
        (
            YoloTinyDw::new(classes.len(), PAPER_SCALES, &device),
            anchors,
            0,
        )
    };
    if config.add_finest_head && model.scales() == PAPER_SCALES {
        model = model.with_finest_head(classes.len(), &device);
        anchors.extend(finest_anchors_for(&examples, &config.augment));
    }
    let scales = model.scales();
    if config.finest_head_only && scales == PAPER_SCALES {
        return Err(TrainError::BadConfig {
            reason: "a stride-8 head stage needs a network with that head: add it (--add-stride8-head) or start from weights that have it".into(),
        });
    }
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
    if config.finest_head_only {
        model = model.with_only_finest_head_trainable();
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
        let maps = model.forward(input);
        let raws: Vec<Vec<f32>> = maps.iter().map(values_of).collect();
        let raw: Vec<&[f32]> = raws.iter().map(|r| r.as_slice()).collect();
        let sides: Vec<(usize, usize)> = STRIDES[..scales]
            .iter()
            .map(|&s| (side / s, side / s))
            .collect();
        let boxes: Vec<_> = crops.iter().map(|c| c.boxes.clone()).collect();
        let mut targets =
            build_targets(&boxes, &raw, &sides, &anchors, classes.len(), [side, side]);
        weigh_hard_negatives(
            &mut targets,
            &raw,
            &sides,
            classes.len(),
            config.hard_negative_gain,
        );
        let terms: Vec<LossTerms> = maps
            .into_iter()
            .zip(&targets)
            .map(|(m, t)| scale_loss(m, t, classes.len()))
            .collect();
        let sum = |f: &dyn Fn(&LossTerms) -> f32| terms.iter().map(f).sum::<f32>();
        let (boxes_l, obj_l, cls_l) = (
            sum(&|t| t.boxes.clone().into_scalar::<f32>()),
            sum(&|t| t.objectness.clone().into_scalar::<f32>()),
            sum(&|t| t.classes.clone().into_scalar::<f32>()),
        );
        let loss = if config.type_head_only {
            terms
                .iter()
                .map(|t| t.classes.clone())
                .reduce(|a, b| a + b)
                .expect("at least two scales")
        } else if config.finest_head_only {
            terms.last().expect("the stride-8 scale").total()
        } else {
            terms
                .iter()
                .map(|t| t.total())
                .reduce(|a, b| a + b)
                .expect("at least two scales")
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
            positives: targets.iter().map(|t| t.positives).sum(),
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

/// The training boxes' sizes at the inference scale.
fn box_sizes(examples: &[Example], augment: &AugmentOptions) -> Vec<[f32; 2]> {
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
    sizes
}

/// The stride-8 head's three anchors: clusters of the training boxes it learns (under
/// [`FINEST_MAX_SIDE_PX`] at the inference scale), largest first.
fn finest_anchors_for(examples: &[Example], augment: &AugmentOptions) -> Vec<[f32; 2]> {
    let small: Vec<[f32; 2]> = box_sizes(examples, augment)
        .into_iter()
        .filter(|s| s[0].max(s[1]) < FINEST_MAX_SIDE_PX)
        .collect();
    let anchors = kmeans_anchors(&small, ANCHORS_PER_SCALE, 100);
    if anchors.len() < ANCHORS_PER_SCALE {
        return vec![[18.0, 18.0], [12.0, 12.0], [8.0, 8.0]];
    }
    anchors
}

/// Six anchors (the paper's two scales) from the training boxes at the inference scale,
/// largest first.
fn anchors_for(examples: &[Example], augment: &AugmentOptions) -> Vec<[f32; 2]> {
    let sizes = box_sizes(examples, augment);
    let anchors = kmeans_anchors(&sizes, ANCHORS_PER_SCALE * PAPER_SCALES, 100);
    debug_assert!(mean_best_iou(&sizes, &anchors) > 0.0);
    if anchors.len() < ANCHORS_PER_SCALE * PAPER_SCALES {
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
            add_finest_head: false,
            finest_head_only: false,
            hard_negative_gain: 0.0,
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
