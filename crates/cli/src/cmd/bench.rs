//! `gaugebot bench read`: reading accuracy and speed on simulated paper conditions and on
//! every real photo in `testdata/real`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use gaugebot_gauge::GaugeSpec;
use gaugebot_gauge::spec::Template;
use gaugebot_read::{ReadOptions, Reader, Reading, Status};
use gaugebot_sim::design::random_design;
use gaugebot_sim::{
    DesignFamily, GENERIC_GAUGE_TYPE, GaugeChoice, LightingScene, Occlusion, RenderOptions,
    SceneRequest, View, render_frame,
};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use crate::args::BenchReadArgs;
use crate::cmd::bench_labels::{
    Crop, LabelConsistency, PointerMask, SAME_POINTER_IOU, label_consistency,
};

/// Accuracy of one cell of simulated conditions.
#[derive(Debug, Serialize)]
struct SimCell {
    gauge: String,
    condition: String,
    images: usize,
    mean_err_div: f64,
    p95_err_div: f64,
    max_err_div: f64,
    unread_rate: f64,
    uncertain_rate: f64,
    wrong_but_ok: usize,
    /// Share of read values whose error is within two of their standard deviations.
    within_2_sigma: f64,
}

/// Accuracy on the real water-meter crops.
#[derive(Debug, Serialize)]
struct RealDials {
    images: usize,
    mae: f64,
    within_0_2: f64,
    unread_share: f64,
    uncertain_share: f64,
    wrong_but_ok: usize,
    /// How far the labels of crops showing the same pointer position disagree.
    label_consistency: LabelConsistency,
}

/// A real psi-200 photo's reading.
#[derive(Debug, Serialize)]
struct RealPsi {
    file: String,
    /// The colour template: the drawn psi-200 face, or a photo of the same gauge.
    template: String,
    by_eye_psi: f64,
    status: Status,
    value: Option<f64>,
    uncertainty: Option<f64>,
    reason: Option<String>,
}

/// Median time per stage.
#[derive(Debug, Serialize)]
struct StageTime {
    stage: String,
    median_ms: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    sim: Vec<SimCell>,
    real_dials: Option<RealDials>,
    real_psi: Vec<RealPsi>,
    /// Median times over the simulated zoomed views (768 x 432), which the 10 ms goal is for.
    timings: Vec<StageTime>,
    /// Median times over the simulated water-meter sub-dial views (a dial located in the
    /// frame first, then read without a template).
    timings_water_meter: Vec<StageTime>,
    /// Median times over the real dial crops (92-215 px, a different and smaller task).
    timings_real_dials: Vec<StageTime>,
    /// Median times over the random designs read without a template.
    timings_unseen: Vec<StageTime>,
}

/// The water-meter sub-dial, read without a template.
const WATER_METER: &str = "water-meter-dial";

/// Random designs of every family, each read from its spec with the template taken away.
const UNSEEN_DESIGNS: &str = "unseen-designs";

/// The gauges of the simulated cells: the paper's types, the water-meter sub-dial and the
/// random designs read without a template.
pub const BENCH_TYPES: [&str; 5] = [
    "paper-type1",
    "paper-type2",
    "paper-type3",
    WATER_METER,
    UNSEEN_DESIGNS,
];

/// The built-in types of the seed paper, whose conditions the benchmark simulates.
pub const PAPER_TYPES: [&str; 3] = ["paper-type1", "paper-type2", "paper-type3"];

/// Runs the benchmark on one core and prints the table (or JSON).
pub fn read(args: &BenchReadArgs) -> anyhow::Result<()> {
    if let Some(dir) = &args.views {
        // Before any rendering: a wrong folder fails at once.
        anyhow::ensure!(
            saved_view_count(dir) > 0,
            "no saved views (FAMILY-NNN.png with .toml and .json) in {}",
            dir.display()
        );
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .context("cannot start the benchmark's thread pool")?;
    // Kept apart: the small real crops read in a third of a zoomed view's time, and mixed
    // in they would pull the median below what a zoomed view takes.
    let mut sim_timings: Vec<Reading> = Vec::new();
    let mut dial_timings: Vec<Reading> = Vec::new();
    let mut water_meter_timings: Vec<Reading> = Vec::new();
    let mut unseen_timings: Vec<Reading> = Vec::new();
    let mut report = Report {
        sim: Vec::new(),
        real_dials: None,
        real_psi: Vec::new(),
        timings: Vec::new(),
        timings_water_meter: Vec::new(),
        timings_real_dials: Vec::new(),
        timings_unseen: Vec::new(),
    };
    if !args.real_only {
        // Saved views stand for the unseen designs; the other cells then run only when
        // named.
        let wanted = |name: &str| {
            if args.gauges.is_empty() {
                args.views.is_none()
            } else {
                args.gauges.iter().any(|g| g == name)
            }
        };
        // Seeds follow each type's place among all three, so a cell's views are the same
        // whether or not `--gauge` picks it out.
        let types: Vec<(usize, &str)> = PAPER_TYPES
            .into_iter()
            .enumerate()
            .filter(|(_, t)| wanted(t))
            .collect();
        let mut cells: Vec<(String, Option<LightingScene>, f64)> = Vec::new();
        for l in LightingScene::ALL {
            cells.push((format!("{} 1.3 m", l.name()), Some(l), 1.3));
        }
        for h in [1.1, 1.5] {
            cells.push((format!("indoor {h} m"), Some(LightingScene::Indoor), h));
        }
        let families = if wanted(UNSEEN_DESIGNS) && args.views.is_none() {
            DesignFamily::ALL.len()
        } else {
            0
        };
        // Each view counts twice on the bar: once rendered, once read; the water-meter
        // sub-dial's views and the unseen designs come last.
        let saved = args.views.as_deref().map_or(0, saved_view_count);
        let total = 2 * (types.len() * cells.len() + 1 + families) * args.count + saved;
        let bar = progress(total as u64, args.quiet);
        for &(t_idx, name) in &types {
            let spec = gaugebot_gauge::builtin(name)?;
            let reader = Reader::new(spec.clone(), ReadOptions::default())?;
            for (c_idx, (label, lighting, height)) in cells.iter().enumerate() {
                // The cell's frames are rendered first and then read back to back, as
                // frames come from a camera: a frame rendered just before each reading
                // left the caches full of the renderer's scene and timed a cold reader
                // (360 views: median 11.6 ms that way, 10.3 ms back to back).
                let frames = (0..args.count)
                    .map(|i| {
                        let seed =
                            args.seed ^ ((t_idx as u64) << 40 | (c_idx as u64) << 32 | i as u64);
                        let request = SceneRequest {
                            gauge: GaugeChoice::Spec(Box::new(spec.clone())),
                            lighting: *lighting,
                            occlusion: Some(Occlusion::None),
                            view: View::Zoomed,
                            distance_m: Some(2.5),
                            gauge_height_m: Some(*height),
                            ..SceneRequest::default()
                        };
                        // Rendering uses both cores; reading is timed on one.
                        let frame = render_frame(seed, &request, &RenderOptions::default());
                        bar.inc(1);
                        frame
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                let cell = read_cell(&reader, name, label, &frames, &pool, &bar, &mut sim_timings);
                report.sim.push(cell);
            }
        }
        if wanted(WATER_METER) {
            // A dial without a template in PTZ zoomed views: at the distances and angles
            // the dataset draws (the dial filling a third of the frame, up to steep views),
            // located in the frame before it is read.
            let spec = gaugebot_gauge::builtin(WATER_METER)?;
            let reader = Reader::new(spec.clone(), ReadOptions::default())?;
            let frames = (0..args.count)
                .map(|i| {
                    let request = SceneRequest {
                        gauge: GaugeChoice::Spec(Box::new(spec.clone())),
                        occlusion: Some(Occlusion::None),
                        view: View::Zoomed,
                        ..SceneRequest::default()
                    };
                    let frame = render_frame(
                        args.seed ^ (7 << 40 | i as u64),
                        &request,
                        &RenderOptions::default(),
                    );
                    bar.inc(1);
                    frame
                })
                .collect::<Result<Vec<_>, _>>()?;
            // A view the simulated alignment left without the gauge has nothing to read.
            let frames: Vec<_> = frames
                .into_iter()
                .filter(|f| !f.truth.gauges.is_empty())
                .collect();
            let label = "any distance and angle";
            let cell = read_cell(
                &reader,
                WATER_METER,
                label,
                &frames,
                &pool,
                &bar,
                &mut water_meter_timings,
            );
            report.sim.push(cell);
        }
        if let Some(dir) = &args.views {
            report
                .sim
                .extend(saved_unseen_cells(dir, &pool, &bar, &mut unseen_timings)?);
        } else if wanted(UNSEEN_DESIGNS) {
            for (f_idx, family) in DesignFamily::ALL.into_iter().enumerate() {
                let cell =
                    unseen_design_cell(family, f_idx, args, &pool, &bar, &mut unseen_timings)?;
                report.sim.push(cell);
            }
        }
        bar.finish_and_clear();
    }
    if !args.sim_only {
        let root = args.data.clone().unwrap_or_else(default_data_dir);
        let dials = root.join("jomjol-dials");
        if dials.join("labels.csv").exists() {
            report.real_dials = Some(real_dials(&dials, &pool, &mut dial_timings, args.quiet)?);
        }
        let psi = root.join("intel-psi-gauge/images");
        if psi.exists() {
            let drawn = Reader::new(gaugebot_gauge::builtin("psi-200")?, ReadOptions::default())?;
            // A user's spec for this gauge with the first photo as its template: read the
            // second photo with it (reading the template's own photo would prove nothing).
            let photo_spec = root.join("intel-psi-gauge/psi-200-photo.toml");
            let photo = if photo_spec.exists() {
                let spec = gaugebot_gauge::GaugeSpec::from_file(&photo_spec)?;
                Some(Reader::new(spec, ReadOptions::default())?)
            } else {
                None
            };
            let mut runs = vec![
                ("gauge-1.jpg", 20.0, &drawn, "drawn"),
                ("gauge-2.jpg", 30.0, &drawn, "drawn"),
            ];
            if let Some(photo) = &photo {
                runs.push(("gauge-2.jpg", 30.0, photo, "photo gauge-1.jpg"));
            }
            for (file, eye, reader, template) in runs {
                let r = pool.install(|| reader.read_file(&psi.join(file)));
                report.real_psi.push(RealPsi {
                    file: file.into(),
                    template: template.into(),
                    by_eye_psi: eye,
                    status: r.status,
                    value: r.value,
                    uncertainty: r.uncertainty,
                    reason: r.reason.clone(),
                });
            }
        }
    }
    report.timings = median_timings(&sim_timings);
    report.timings_water_meter = median_timings(&water_meter_timings);
    report.timings_real_dials = median_timings(&dial_timings);
    report.timings_unseen = median_timings(&unseen_timings);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_report(&report);
    }
    Ok(())
}

/// One family's random designs, each read from its own spec with `kind = "none"`: the path
/// a user's gauge of a design never drawn takes (the rim's ellipse, the pivot, the pointer,
/// the spec's scale). Zoomed views at 2.5 m, every lighting scene and height the paper
/// conditions draw from; one design per view, so the cell spans the family.
fn unseen_design_cell(
    family: DesignFamily,
    f_idx: usize,
    args: &BenchReadArgs,
    pool: &rayon::ThreadPool,
    bar: &ProgressBar,
    timings: &mut Vec<Reading>,
) -> anyhow::Result<SimCell> {
    let mut views = Vec::with_capacity(args.count);
    for i in 0..args.count {
        let seed = args.seed ^ (8 << 40 | (f_idx as u64) << 32 | i as u64);
        let mut rng = gaugebot_sim::rng::Rng::new(seed);
        let mut spec = random_design(family, &mut rng, GENERIC_GAUGE_TYPE);
        let request = SceneRequest {
            gauge: GaugeChoice::Spec(Box::new(spec.clone())),
            occlusion: Some(Occlusion::None),
            view: View::Zoomed,
            distance_m: Some(2.5),
            ..SceneRequest::default()
        };
        let frame = render_frame(seed, &request, &RenderOptions::default())?;
        bar.inc(1);
        spec.template = Template::None;
        let reader = Reader::new(spec, ReadOptions::default())?;
        views.push((reader, frame));
    }
    let views: Vec<_> = views
        .into_iter()
        .filter(|(_, f)| !f.truth.gauges.is_empty())
        .collect();
    let mut cell = CellScore::default();
    for (i, (reader, frame)) in views.iter().enumerate() {
        let reading = cell.read(reader, frame, pool);
        if let Some(dir) = &args.save_unseen {
            save_unseen_view(dir, family, i, reader.spec(), frame, &reading)?;
        }
        timings.push(reading);
        bar.inc(1);
    }
    Ok(cell.summary(UNSEEN_DESIGNS, family.name(), views.len()))
}

/// How many images `dir` holds (0 when it cannot be listed).
fn saved_view_count(dir: &Path) -> usize {
    std::fs::read_dir(dir).map_or(0, |entries| {
        entries
            .filter_map(|e| e.ok())
            .filter(|e| e.path().extension().is_some_and(|x| x == "png"))
            .count()
    })
}

/// The unseen-design cells of the views [`save_unseen_view`] wrote into `dir`: each
/// family's `FAMILY-NNN.png` read with its `.toml` spec and scored against the truth in its
/// `.json`, one cell per family found.
fn saved_unseen_cells(
    dir: &Path,
    pool: &rayon::ThreadPool,
    bar: &ProgressBar,
    timings: &mut Vec<Reading>,
) -> anyhow::Result<Vec<SimCell>> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot list {}", dir.display()))?
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.ends_with(".png"))
        .collect();
    names.sort();
    let mut cells = Vec::new();
    for family in DesignFamily::ALL {
        let prefix = format!("{}-", family.name());
        let stems: Vec<PathBuf> = names
            .iter()
            .filter(|n| {
                n.strip_prefix(&prefix).is_some_and(|rest| {
                    rest.trim_end_matches(".png")
                        .bytes()
                        .all(|b| b.is_ascii_digit())
                })
            })
            .map(|n| dir.join(n).with_extension(""))
            .collect();
        if stems.is_empty() {
            continue;
        }
        let mut cell = CellScore::default();
        for stem in &stems {
            let path = |ext: &str| stem.with_extension(ext);
            let spec = GaugeSpec::from_file(&path("toml"))?;
            let record: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(path("json"))
                    .with_context(|| format!("cannot read {}", path("json").display()))?,
            )
            .with_context(|| format!("{} is not JSON", path("json").display()))?;
            let truth = record["truth"].as_f64();
            let image = image::open(path("png"))
                .with_context(|| format!("cannot decode {}", path("png").display()))?
                .to_rgb8();
            let reader = Reader::new(spec, ReadOptions::default())?;
            timings.push(cell.read_image(&reader, &image, truth, pool));
            bar.inc(1);
        }
        cells.push(cell.summary(UNSEEN_DESIGNS, family.name(), stems.len()));
    }
    anyhow::ensure!(
        !cells.is_empty(),
        "no saved views (FAMILY-NNN.png with .toml and .json) in {}",
        dir.display()
    );
    Ok(cells)
}

/// Writes an unseen design's view (`FAMILY-NNN.png`), its spec without the template
/// (`.toml`, to read the view again with `gaugebot read --spec`) and the truth beside the
/// reading (`.json`).
fn save_unseen_view(
    dir: &Path,
    family: DesignFamily,
    i: usize,
    spec: &GaugeSpec,
    frame: &gaugebot_sim::Frame,
    reading: &Reading,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let stem = dir.join(format!("{}-{i:03}", family.name()));
    let path = |ext: &str| stem.with_extension(ext);
    frame
        .image
        .save(path("png"))
        .with_context(|| format!("cannot write {}", path("png").display()))?;
    std::fs::write(path("toml"), spec.to_toml_string())?;
    let record = serde_json::json!({
        "truth": frame.truth.gauges.first().map(|g| g.value),
        "gauge_truth": frame.truth.gauges.first(),
        "reading": reading,
    });
    std::fs::write(path("json"), serde_json::to_string_pretty(&record)?)?;
    Ok(())
}

/// Reads a cell's frames back to back on the one-core `pool`: its accuracy, and each
/// reading kept for the stage times.
fn read_cell(
    reader: &Reader,
    gauge: &str,
    label: &str,
    frames: &[gaugebot_sim::Frame],
    pool: &rayon::ThreadPool,
    bar: &ProgressBar,
    timings: &mut Vec<Reading>,
) -> SimCell {
    let mut cell = CellScore::default();
    for frame in frames {
        timings.push(cell.read(reader, frame, pool));
        bar.inc(1);
    }
    cell.summary(gauge, label, frames.len())
}

/// A cell's readings scored against the truth as they come.
#[derive(Default)]
struct CellScore {
    /// Errors of the read values, minor divisions.
    errs: Vec<f64>,
    /// Read values within two of their standard deviations.
    calibrated: usize,
    unread: usize,
    uncertain: usize,
    wrong_ok: usize,
}

impl CellScore {
    /// Reads `frame` on the one-core `pool` and scores the reading against its truth.
    fn read(
        &mut self,
        reader: &Reader,
        frame: &gaugebot_sim::Frame,
        pool: &rayon::ThreadPool,
    ) -> Reading {
        let truth = frame.truth.gauges.first().map(|g| g.value);
        self.read_image(reader, &frame.image, truth, pool)
    }

    /// Reads `image` on the one-core `pool` and scores the reading against `truth`.
    fn read_image(
        &mut self,
        reader: &Reader,
        image: &image::RgbImage,
        truth: Option<f64>,
        pool: &rayon::ThreadPool,
    ) -> Reading {
        let reading = pool.install(|| reader.read(image));
        self.add(reader.spec(), &reading, truth);
        reading
    }

    fn add(&mut self, spec: &GaugeSpec, reading: &Reading, truth: Option<f64>) {
        match (reading.status, reading.value, truth) {
            (Status::Unread, _, _) | (_, None, _) | (_, _, None) => self.unread += 1,
            (status, Some(v), Some(t)) => {
                let mut d = (v - t).abs();
                if spec.scale.wraps {
                    let span = spec.scale.max - spec.scale.min;
                    d = d.rem_euclid(span).min(span - d.rem_euclid(span));
                }
                let e = d / spec.scale.minor_division;
                self.errs.push(e);
                if d <= 2.0 * reading.uncertainty.unwrap_or(0.0) {
                    self.calibrated += 1;
                }
                if status == Status::Uncertain {
                    self.uncertain += 1;
                } else if e > 1.0 {
                    self.wrong_ok += 1;
                }
            }
        }
    }

    fn summary(self, gauge: &str, label: &str, images: usize) -> SimCell {
        let within_2_sigma = self.calibrated as f64 / self.errs.len().max(1) as f64;
        let mut cell = summarise(
            gauge,
            label,
            images,
            self.errs,
            self.unread,
            self.uncertain,
            self.wrong_ok,
        );
        cell.within_2_sigma = within_2_sigma;
        cell
    }
}

fn summarise(
    gauge: &str,
    condition: &str,
    images: usize,
    mut errs: Vec<f64>,
    unread: usize,
    uncertain: usize,
    wrong_but_ok: usize,
) -> SimCell {
    errs.sort_by(|a, b| a.total_cmp(b));
    let n = errs.len().max(1) as f64;
    SimCell {
        gauge: gauge.into(),
        condition: condition.into(),
        images,
        mean_err_div: errs.iter().sum::<f64>() / n,
        p95_err_div: quantile(&errs, 0.95),
        max_err_div: errs.last().copied().unwrap_or(f64::NAN),
        unread_rate: unread as f64 / images.max(1) as f64,
        uncertain_rate: uncertain as f64 / images.max(1) as f64,
        wrong_but_ok,
        within_2_sigma: f64::NAN,
    }
}

pub(crate) fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn real_dials(
    dir: &Path,
    pool: &rayon::ThreadPool,
    timings: &mut Vec<Reading>,
    quiet: bool,
) -> anyhow::Result<RealDials> {
    let labels =
        std::fs::read_to_string(dir.join("labels.csv")).context("cannot read labels.csv")?;
    let reader = Reader::new(
        gaugebot_gauge::builtin("water-meter-dial")?,
        ReadOptions::default(),
    )?;
    let rows: Vec<(String, f64, String)> = labels
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut f = l.split(',');
            Some((
                f.next()?.to_string(),
                f.next()?.parse().ok()?,
                f.next()?.to_string(),
            ))
        })
        .collect();
    let bar = progress(rows.len() as u64, quiet);
    let (mut sum, mut within, mut unread, mut uncertain, mut wrong_ok, mut n) =
        (0.0, 0usize, 0usize, 0usize, 0usize, 0usize);
    let mut crops = Vec::with_capacity(rows.len());
    for (file, truth, dial_type) in &rows {
        let path = dir.join("images").join(file);
        let r = pool.install(|| reader.read_file(&path));
        let image = gaugebot_read::decode::load_rgb(&path, &Default::default())
            .with_context(|| format!("cannot decode {}", path.display()))?;
        crops.push(Crop {
            group: format!("{dial_type} {}x{}", image.width(), image.height()),
            label: *truth,
            reading: r.value,
            mask: PointerMask::of(&image),
        });
        match (r.status, r.value) {
            (Status::Unread, _) | (_, None) => unread += 1,
            (status, Some(v)) => {
                let d = (v - truth).rem_euclid(10.0);
                let e = d.min(10.0 - d);
                sum += e;
                n += 1;
                if e <= 0.2 {
                    within += 1;
                }
                if status == Status::Uncertain {
                    uncertain += 1;
                } else if e > 0.5 {
                    wrong_ok += 1;
                }
            }
        }
        timings.push(r);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(RealDials {
        images: rows.len(),
        mae: sum / n.max(1) as f64,
        within_0_2: within as f64 / rows.len().max(1) as f64,
        unread_share: unread as f64 / rows.len().max(1) as f64,
        uncertain_share: uncertain as f64 / rows.len().max(1) as f64,
        wrong_but_ok: wrong_ok,
        label_consistency: label_consistency(&crops, SAME_POINTER_IOU),
    })
}

fn median_timings(readings: &[Reading]) -> Vec<StageTime> {
    if readings.is_empty() {
        return Vec::new();
    }
    let mut stages: Vec<String> = Vec::new();
    for r in readings {
        for (s, _) in &r.timings_ms.0 {
            if !stages.contains(s) {
                stages.push(s.clone());
            }
        }
    }
    stages.push("total".into());
    stages
        .into_iter()
        .map(|stage| {
            let mut v: Vec<f64> = readings
                .iter()
                .filter_map(|r| {
                    if stage == "total" {
                        Some(r.timings_ms.total_ms())
                    } else {
                        r.timings_ms.get(&stage)
                    }
                })
                .collect();
            v.sort_by(|a, b| a.total_cmp(b));
            StageTime {
                median_ms: quantile(&v, 0.5),
                stage,
            }
        })
        .collect()
}

fn print_report(r: &Report) {
    if !r.sim.is_empty() {
        println!(
            "Simulated zoomed views: the paper types at 2.5 m, the water-meter sub-dial at any distance, random designs of each family at 2.5 m read without a template (unseen-designs)\n(errors in minor divisions; 'wrong ok' = error > 1 division with status ok)"
        );
        println!(
            "{:<16} {:<22} {:>6} {:>8} {:>8} {:>8} {:>8} {:>10} {:>9} {:>8}",
            "gauge",
            "condition",
            "images",
            "mean",
            "p95",
            "max",
            "unread",
            "uncertain",
            "wrong ok",
            "<2 sigma"
        );
        for c in &r.sim {
            println!(
                "{:<16} {:<22} {:>6} {:>8.3} {:>8.3} {:>8.3} {:>7.1}% {:>9.1}% {:>9} {:>7.0}%",
                c.gauge,
                c.condition,
                c.images,
                c.mean_err_div,
                c.p95_err_div,
                c.max_err_div,
                c.unread_rate * 100.0,
                c.uncertain_rate * 100.0,
                c.wrong_but_ok,
                c.within_2_sigma * 100.0
            );
        }
        println!();
    }
    if let Some(d) = &r.real_dials {
        println!(
            "Real water-meter dials: {} images, MAE {:.3} dial units, {:.1}% within 0.2, {:.1}% unread, {:.1}% uncertain, {} wrong but ok (> 0.5)",
            d.images,
            d.mae,
            d.within_0_2 * 100.0,
            d.unread_share * 100.0,
            d.uncertain_share * 100.0,
            d.wrong_but_ok
        );
        let c = &d.label_consistency;
        println!(
            "  the labels' own spread: {} pairs of {} crops show the pointer in the same place (red-mask IoU >= {}); their labels differ by {:.3} on average (RMS {:.3}, {:.1}% by 0.2 or more), the readings by {:.3} (RMS {:.3})",
            c.pairs,
            c.crops,
            c.mask_iou,
            c.label_diff_mean_abs,
            c.label_diff_rms,
            c.label_diff_0_2_share * 100.0,
            c.reading_diff_mean_abs,
            c.reading_diff_rms
        );
    }
    for p in &r.real_psi {
        println!(
            "Real psi-200 {} ({} template): by eye {} psi, read {:?} {} +/- {} {}",
            p.file,
            p.template,
            p.by_eye_psi,
            p.status,
            p.value.map(|v| format!("{v:.1}")).unwrap_or("-".into()),
            p.uncertainty
                .map(|v| format!("{v:.1}"))
                .unwrap_or("-".into()),
            p.reason.as_deref().unwrap_or("")
        );
    }
    println!();
    println!("Median time per stage, one core:");
    let columns: [(&str, &[StageTime]); 4] = [
        ("zoomed views", &r.timings),
        ("water-meter views", &r.timings_water_meter),
        ("real dial crops", &r.timings_real_dials),
        ("unseen designs", &r.timings_unseen),
    ];
    let columns: Vec<_> = columns.into_iter().filter(|c| !c.1.is_empty()).collect();
    // Every column's stages in the order they ran, the total last.
    let mut stages: Vec<&str> = Vec::new();
    for (_, times) in &columns {
        for t in times.iter() {
            if !stages.contains(&t.stage.as_str()) {
                let at = if stages.last() == Some(&"total") {
                    stages.len() - 1
                } else {
                    stages.len()
                };
                stages.insert(at, &t.stage);
            }
        }
    }
    let cell = |times: &[StageTime], stage: &str| {
        times
            .iter()
            .find(|t| t.stage == stage)
            .map_or("-".to_string(), |t| format!("{:.2} ms", t.median_ms))
    };
    print!("  {:<12}", "stage");
    for (title, _) in &columns {
        print!(" {title:>18}");
    }
    println!();
    for stage in stages {
        print!("  {stage:<12}");
        for (_, times) in &columns {
            print!(" {:>18}", cell(times, stage));
        }
        println!();
    }
}

pub(crate) fn progress(n: u64, quiet: bool) -> ProgressBar {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(n)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} {elapsed} elapsed, about {eta} left")
            .expect("the progress template is valid"),
    );
    bar
}

/// `testdata/real` of the source tree this binary was built from.
pub(crate) fn default_data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../testdata/real")
}
