//! Draws `docs/sim-vs-real.png`: simulated zoomed views beside the real photos in
//! `testdata/real`, so a person can judge what the simulator still gets wrong.
//!
//! Rows, top to bottom: six real water-meter dials; six simulated `water-meter-dial`
//! views; six random `meter-dial` designs (the detector's stand-in for the real dials); the
//! two real `psi-200` photos and four simulated `psi-200` views; six simulated zoomed views
//! of the paper's types in the four lighting scenes.
//!
//! Run: `cargo run --release --example sim_vs_real` (from the repository root).

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly on bad fixtures

use std::path::Path;

use gaugebot_sim::{
    GaugeChoice, LightingScene, Occlusion, RenderOptions, SceneRequest, View, render_frame,
};
use image::{RgbImage, imageops};

const TILE_PX: u32 = 200;
const GAP_PX: u32 = 4;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let real = root.join("testdata/real");
    // One real dial per value, each from a different meter design.
    let picks = [
        ("0.0", "analog1"),
        ("2.3", "zeiger1"),
        ("4.7", "analog3"),
        ("6.1", "zeigeru"),
        ("8.4", "analog2"),
        ("9.6", "zeiger3"),
    ];
    let mut rows: Vec<Vec<RgbImage>> = Vec::new();
    let labels = std::fs::read_to_string(real.join("jomjol-dials/labels.csv"))?;
    let mut row = Vec::new();
    for (value, design) in picks {
        let file = labels
            .lines()
            .skip(1)
            .filter_map(|l| l.split(',').next())
            .find(|f| f.starts_with(&format!("{value}_")) && f.contains(design))
            .or_else(|| {
                labels
                    .lines()
                    .skip(1)
                    .filter_map(|l| l.split(',').next())
                    .find(|f| f.starts_with(&format!("{value}_")))
            })
            .ok_or_else(|| format!("no real dial with value {value}"))?;
        row.push(tile(&open_any(
            &real.join("jomjol-dials/images").join(file),
        )?));
    }
    rows.push(row);
    rows.push(simulated("water-meter-dial", &[1, 2, 3, 4, 5, 6])?);
    rows.push(
        [9, 10, 11, 13, 14, 16]
            .iter()
            .map(|&s| {
                let families = vec![gaugebot_sim::DesignFamily::MeterDial];
                zoomed_choice(GaugeChoice::Random(families), s, None, true)
            })
            .collect::<Result<_, _>>()?,
    );
    let mut psi = vec![
        tile(&open_any(&real.join("intel-psi-gauge/images/gauge-1.jpg"))?),
        tile(&open_any(&real.join("intel-psi-gauge/images/gauge-2.jpg"))?),
    ];
    psi.extend(simulated("psi-200", &[11, 12, 13, 14])?);
    rows.push(psi);
    let mut paper = Vec::new();
    for (i, (name, light)) in [
        ("paper-type1", LightingScene::Indoor),
        ("paper-type2", LightingScene::Morning),
        ("paper-type3", LightingScene::Noon),
        ("paper-type1", LightingScene::Afternoon),
        ("paper-type2", LightingScene::Indoor),
        ("paper-type3", LightingScene::Afternoon),
    ]
    .into_iter()
    .enumerate()
    {
        paper.push(zoomed(name, 21 + i as u64, Some(light), false)?);
    }
    rows.push(paper);
    let cols = 6;
    let width = cols * TILE_PX + (cols + 1) * GAP_PX;
    let height = rows.len() as u32 * TILE_PX + (rows.len() as u32 + 1) * GAP_PX;
    let mut sheet = RgbImage::from_pixel(width, height, image::Rgb([255, 255, 255]));
    for (r, row) in rows.iter().enumerate() {
        for (c, t) in row.iter().enumerate() {
            let x = GAP_PX + c as u32 * (TILE_PX + GAP_PX);
            let y = GAP_PX + r as u32 * (TILE_PX + GAP_PX);
            imageops::overlay(&mut sheet, t, x as i64, y as i64);
        }
    }
    let out = root.join("docs/sim-vs-real.png");
    sheet.save(&out)?;
    eprintln!("wrote {}", out.display());
    Ok(())
}

/// Simulated zoomed views of `name`, cropped to the housing as the real crops are.
fn simulated(name: &str, seeds: &[u64]) -> Result<Vec<RgbImage>, Box<dyn std::error::Error>> {
    seeds.iter().map(|&s| zoomed(name, s, None, true)).collect()
}

fn zoomed(
    name: &str,
    seed: u64,
    lighting: Option<LightingScene>,
    crop: bool,
) -> Result<RgbImage, Box<dyn std::error::Error>> {
    let spec = gaugebot_gauge::builtin(name)?;
    zoomed_choice(GaugeChoice::Spec(Box::new(spec)), seed, lighting, crop)
}

fn zoomed_choice(
    gauge: GaugeChoice,
    seed: u64,
    lighting: Option<LightingScene>,
    crop: bool,
) -> Result<RgbImage, Box<dyn std::error::Error>> {
    let request = SceneRequest {
        gauge,
        view: View::Zoomed,
        lighting,
        occlusion: Some(Occlusion::None),
        ..SceneRequest::default()
    };
    let frame = render_frame(seed, &request, &RenderOptions::default())?;
    let image = if crop {
        let g = frame
            .truth
            .gauges
            .first()
            .ok_or("the gauge is out of view")?;
        let [x, y, w, h] = g.housing_bbox_px;
        let side = w.max(h) * 1.02;
        let (cx, cy) = (x + w / 2.0, y + h / 2.0);
        let x0 = (cx - side / 2.0).max(0.0) as u32;
        let y0 = (cy - side / 2.0).max(0.0) as u32;
        let side = (side as u32)
            .min(frame.image.width() - x0)
            .min(frame.image.height() - y0);
        imageops::crop_imm(&frame.image, x0, y0, side, side).to_image()
    } else {
        // Centre square of the frame.
        let (w, h) = frame.image.dimensions();
        imageops::crop_imm(&frame.image, (w - h) / 2, 0, h, h).to_image()
    };
    Ok(tile(&image))
}

fn tile(image: &RgbImage) -> RgbImage {
    imageops::resize(image, TILE_PX, TILE_PX, imageops::FilterType::Triangle)
}

/// Opens an image by its content, not its name: some of the real `.jpg` crops are BMPs.
fn open_any(path: &Path) -> Result<RgbImage, Box<dyn std::error::Error>> {
    Ok(image::ImageReader::open(path)?
        .with_guessed_format()?
        .decode()?
        .to_rgb8())
}
