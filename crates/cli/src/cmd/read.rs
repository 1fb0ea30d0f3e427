//! `gaugebot read`: read each image; a bad file gives its own unread line and the batch
//! goes on.

use std::io::Write;
use std::path::Path;

use anyhow::Context;
use gaugebot_read::{ReadOptions, Reader, Reading, annotate::annotate, decode::load_rgb};
use serde::Serialize;

use crate::args::ReadArgs;

/// One output line.
#[derive(Serialize)]
struct Line<'a> {
    file: String,
    #[serde(flatten)]
    reading: &'a Reading,
}

/// Reads every image and prints one line each.
pub fn run(args: &ReadArgs) -> anyhow::Result<()> {
    let spec = super::require_gauge(&args.source)?;
    let options = ReadOptions::default();
    let reader =
        Reader::new(spec, options.clone()).context("cannot prepare the gauge's template")?;
    if let Some(dir) = &args.annotate {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    // The batch runs on a worker of its own pool, so that the reader's parallel loops start
    // on a worker too instead of each handing its work over from this thread and waiting.
    let pool = rayon::ThreadPoolBuilder::new()
        .build()
        .context("cannot start the reading threads")?;
    pool.install(|| read_all(args, &reader, &options))
}

/// The batch itself: a line per image (and its annotated copy when asked).
fn read_all(args: &ReadArgs, reader: &Reader, options: &ReadOptions) -> anyhow::Result<()> {
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for path in &args.images {
        let reading = reader.read_file(path);
        let file = path.display().to_string();
        if args.json {
            writeln!(
                out,
                "{}",
                serde_json::to_string(&Line {
                    file,
                    reading: &reading
                })?
            )?;
        } else {
            writeln!(out, "{}", human(&file, &reading))?;
        }
        if let Some(dir) = &args.annotate {
            // The image decoded once already; an unreadable file has nothing to draw on.
            if let Ok(image) = load_rgb(path, &options.decode) {
                let drawn = annotate(&image, reader.spec(), &reading);
                let name = annotated_name(path);
                super::save_image(&drawn, &dir.join(name))?;
            }
        }
    }
    Ok(())
}

fn annotated_name(path: &Path) -> String {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "image".into());
    format!("{stem}.annotated.png")
}

fn human(file: &str, r: &Reading) -> String {
    let status = format!("{:?}", r.status).to_lowercase();
    match r.value {
        Some(v) => format!(
            "{file}\t{status}\t{v:.4} +/- {:.4} {}\t{}",
            r.uncertainty.unwrap_or(f64::NAN),
            r.unit,
            r.reason.as_deref().unwrap_or("")
        ),
        None => format!("{file}\t{status}\t-\t{}", r.reason.as_deref().unwrap_or("")),
    }
}
