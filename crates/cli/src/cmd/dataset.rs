//! `gaugebot dataset`: simulated image folders with labels.

use gaugebot_gauge::spec::Template;
use gaugebot_sim::RenderOptions;
use gaugebot_sim::dataset::{DatasetConfig, Task, write_dataset};
use indicatif::{ProgressBar, ProgressStyle};

use crate::args::{DatasetArgs, TaskArg};

/// Writes the dataset with a progress bar.
pub fn run(args: &DatasetArgs) -> anyhow::Result<()> {
    let gauge = super::load_gauge(&args.source)?;
    let families = super::parse_families(&args.families)?;
    if !(1..=8).contains(&args.samples) {
        anyhow::bail!("--samples must be 1 to 8 rays per pixel axis");
    }
    if args.round_decoys > 0 && args.task != TaskArg::Detect {
        anyhow::bail!("--round-decoys is for the detect task");
    }
    if args.count == 0 {
        anyhow::bail!("--count must be at least 1");
    }
    let config = DatasetConfig {
        task: match args.task {
            TaskArg::Detect => Task::Detect,
            TaskArg::Read => Task::Read,
        },
        count: args.count,
        seed: args.seed,
        gauge,
        // The detector learns every built-in type; the reader only those with a template.
        read_types: gaugebot_gauge::builtins()
            .into_iter()
            .filter(|s| args.task == TaskArg::Detect || matches!(s.template, Template::Drawn))
            .collect(),
        families,
        round_decoys: args.round_decoys,
        render: RenderOptions {
            samples_per_axis: args.samples,
            ..RenderOptions::default()
        },
    };
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(args.count as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} images, {elapsed} elapsed, about {eta} left",
        )
        .expect("the progress template is valid"),
    );
    let written = write_dataset(&config, &args.out, args.overwrite, &|done| {
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();
    eprintln!(
        "wrote {written} images and labels.jsonl to {}",
        args.out.display()
    );
    Ok(())
}
