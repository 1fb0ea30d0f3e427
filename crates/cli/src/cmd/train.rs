//! `gaugebot train-detector`: trains the detector on simulated datasets.

use gaugebot_train::data::AugmentOptions;
use gaugebot_train::{TrainConfig, train};
use indicatif::{ProgressBar, ProgressStyle};

use crate::args::TrainDetectorArgs;

/// Trains with a progress bar showing the loss.
pub fn run(args: &TrainDetectorArgs) -> anyhow::Result<()> {
    let config = TrainConfig {
        data_dirs: args.data.clone(),
        out: args.out.clone(),
        steps: args.steps,
        batch: args.batch,
        augment: AugmentOptions {
            input_px: args.input,
            inference_long_side_px: args.inference_side,
            fill_chance: args.fill_chance,
            fill_max: args.fill_max,
            soften_chance: args.soften_chance,
            jpeg_chance: args.jpeg_chance,
            ..AugmentOptions::default()
        },
        learning_rate: args.lr,
        warmup_steps: args.warmup,
        decay_from: Some(args.decay_from.unwrap_or(args.steps * 7 / 10)),
        seed: args.seed,
        checkpoint_every_secs: args.checkpoint_minutes * 60.0,
        resume: args.resume,
        init_from: args.init.clone(),
        type_head_only: args.type_head_only,
        add_finest_head: args.add_stride8_head,
        finest_head_only: args.stride8_head_only,
        hard_negative_gain: args.hard_negative_gain,
    };
    if !(args.hard_negative_gain >= 0.0 && args.hard_negative_gain.is_finite()) {
        anyhow::bail!(
            "--hard-negative-gain must be a finite number of at least 0, not {}",
            args.hard_negative_gain
        );
    }
    if args.type_head_only && args.stride8_head_only {
        anyhow::bail!("--type-head-only and --stride8-head-only train different layers: give one");
    }
    if args.type_head_only && args.init.is_none() && !args.resume {
        anyhow::bail!(
            "--type-head-only trains the types of a trained detector: give --init WEIGHTS or --resume"
        );
    }
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(args.steps as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} step {pos}/{len} {msg} ({elapsed}, about {eta} left)",
        )
        .expect("the progress template is valid"),
    );
    bar.set_message("loading data");
    let mut smoothed: Option<f32> = None;
    let reached = train(&config, &mut |p| {
        let s = smoothed.map_or(p.loss, |s| 0.98 * s + 0.02 * p.loss);
        smoothed = Some(s);
        bar.set_position(p.step as u64);
        bar.set_message(format!(
            "loss {s:.3} (box {:.2} obj {:.2} cls {:.2}), {:.2} s/step",
            p.boxes, p.objectness, p.classes, p.step_secs
        ));
        if args.quiet && (p.checkpointed || p.step % 50 == 0) {
            eprintln!(
                "step {} loss {s:.4} box {:.3} obj {:.3} cls {:.3} {:.2}s{}",
                p.step,
                p.boxes,
                p.objectness,
                p.classes,
                p.step_secs,
                if p.checkpointed { " checkpoint" } else { "" }
            );
        }
    })?;
    bar.finish_and_clear();
    eprintln!(
        "trained to step {reached}; weights in {}",
        args.out.display()
    );
    Ok(())
}
