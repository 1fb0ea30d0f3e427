//! The `gaugebot` command. `main` parses the arguments and calls [`run`]; each subcommand
//! lives in [`cmd`] and maps to library calls.

mod args;
mod cmd;

use std::process::ExitCode;

use clap::Parser;

/// mimalloc keeps freed pages for reuse; the system allocator hands every large image
/// buffer back to the kernel and takes the page faults again on the next image.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let cli = args::Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

/// Runs one parsed command line.
fn run(cli: args::Cli) -> anyhow::Result<()> {
    match cli.command {
        args::Command::Gauges(a) => cmd::gauges::run(&a),
        args::Command::Render(a) => match a.what {
            args::RenderWhat::Face(f) => cmd::render::face(&f),
            args::RenderWhat::Scene(s) => cmd::render::scene(&s),
        },
        args::Command::Dataset(a) => cmd::dataset::run(&a),
        args::Command::Read(a) => cmd::read::run(&a),
        args::Command::Detect(a) => cmd::detect::run(&a),
        args::Command::TrainDetector(a) => cmd::train::run(&a),
        args::Command::Bench(a) => match a.what {
            args::BenchWhat::Read(b) => cmd::bench::read(&b),
            args::BenchWhat::Detect(b) => cmd::bench_detect::run(&b),
        },
    }
}
