//! The committed detector on fixed simulator scenes and on real photos.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly on bad fixtures

use std::path::{Path, PathBuf};

use gaugebot_detect::boxes::{BoxPx, iou};
use gaugebot_detect::weights::DetectorWeights;
use gaugebot_detect::{DetectOptions, Detector};
use gaugebot_sim::{GaugeChoice, LightingScene, RenderOptions, SceneRequest, View, render_frame};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn detector() -> Detector {
    Detector::load(
        &repo().join("models/detector.gbdw"),
        DetectOptions::default(),
    )
    .unwrap()
}

#[test]
fn the_committed_weights_load_with_every_builtin_type_as_a_class() {
    let w = DetectorWeights::load(&repo().join("models/detector.gbdw")).unwrap();
    assert_eq!(w.classes[0], "gauge");
    for name in gaugebot_gauge::builtin_names() {
        assert!(w.classes.contains(&name), "no class {name}");
    }
    let d = detector();
    assert_eq!(d.classes(), &w.classes[..]);
}

/// Fixed wide views, one gauge each, of the kinds camera alignment starts from.
#[test]
fn fixed_wide_scenes_give_the_gauge_box() {
    let d = detector();
    let cases: [(u64, &str, f64, LightingScene); 6] = [
        (101, "paper-type1", 1.5, LightingScene::Indoor),
        (102, "paper-type2", 2.5, LightingScene::Morning),
        (103, "paper-type3", 3.0, LightingScene::Noon),
        (104, "psi-200", 2.0, LightingScene::Afternoon),
        (105, "paper-type2", 1.2, LightingScene::Indoor),
        (106, "paper-type3", 2.0, LightingScene::Morning),
    ];
    let mut failures = Vec::new();
    let mut false_alarms_total = 0;
    for (seed, gauge, distance_m, lighting) in cases {
        let request = SceneRequest {
            gauge: GaugeChoice::Spec(Box::new(gaugebot_gauge::builtin(gauge).unwrap())),
            lighting: Some(lighting),
            view: View::Wide,
            distance_m: Some(distance_m),
            ..SceneRequest::default()
        };
        let frame = render_frame(seed, &request, &RenderOptions::default()).unwrap();
        let truth = &frame.truth.gauges[0];
        let expected = BoxPx::from_xywh(truth.bbox_px.map(|v| v as f32));
        let found = d.detect(&frame.image);
        let best = found
            .iter()
            .map(|f| iou(&f.bbox_px, &expected))
            .fold(0.0, f32::max);
        let false_alarms = found
            .iter()
            .filter(|f| iou(&f.bbox_px, &expected) < 0.5)
            .count();
        false_alarms_total += false_alarms;
        if best < 0.5 {
            failures.push(format!(
                "seed {seed} {gauge}: truth {:?}, found {:?}",
                expected.xywh(),
                found
                    .iter()
                    .map(|f| (f.bbox_px.xywh(), f.score))
                    .collect::<Vec<_>>()
            ));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
    // Unfinished: the committed weights still take the blank round dummy (a white disc in a
    // black bezel, about 30 px) of seed 103 for a gauge. More false alarms are a regression.
    assert!(false_alarms_total <= 1, "{false_alarms_total} false alarms");
}

/// Real close-ups of a gauge in its surroundings: the dial's box (measured by eye, in the
/// photos' `labels.json`) is found.
#[test]
fn real_psi_gauge_photos_are_found() {
    let d = detector();
    let dir = repo().join("testdata/real/intel-psi-gauge");
    let labels: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("labels.json")).unwrap()).unwrap();
    let images = labels["images"].as_array().unwrap();
    assert_eq!(images.len(), 2);
    for entry in images {
        let file = entry["file"].as_str().unwrap();
        let b: Vec<f32> = entry["dial_bbox_px"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        let dial = BoxPx::from_xywh([b[0], b[1], b[2], b[3]]);
        let image = image::open(dir.join(file)).unwrap().to_rgb8();
        let found = d.detect(&image);
        let best = found
            .iter()
            .map(|f| iou(&f.bbox_px, &dial))
            .fold(0.0, f32::max);
        assert!(best >= 0.5, "{file}: {found:?}");
    }
}

/// Real water-meter close-ups (every tenth of the 1,000 crops): the dial fills the crop.
/// Found: all 100 with the committed weights (all 1,000 in `gaugebot bench detect`); this
/// bound keeps what was gained from slipping back.
#[test]
fn real_water_meter_close_ups_are_found_in_part() {
    let d = detector();
    let dir = repo().join("testdata/real/jomjol-dials");
    let labels = std::fs::read_to_string(dir.join("labels.csv")).unwrap();
    let (mut n, mut found) = (0, 0);
    for line in labels.lines().skip(1).step_by(10) {
        let file = line.split(',').next().unwrap();
        let image = image::open(dir.join("images").join(file))
            .unwrap()
            .to_rgb8();
        let whole = BoxPx::from_xywh([0.0, 0.0, image.width() as f32, image.height() as f32]);
        n += 1;
        if d.detect(&image)
            .iter()
            .any(|f| iou(&f.bbox_px, &whole) >= 0.5)
        {
            found += 1;
        }
    }
    assert_eq!(n, 100);
    assert!(found >= 97, "{found} of {n} close-ups found");
}
