//! End-to-end tests on simulated zoomed views of the seed paper's type-2 ammeter, and the
//! measurement behind [`HomographyOptions::default`] (an ignored test; run it in release:
//! `cargo test --release -p gaugebot-read features -- --ignored --nocapture`).

use std::time::Instant;

use gaugebot_gauge::{GaugeSpec, TemplateKind, builtin, face::render_template};
use gaugebot_sim::{GaugeChoice, Occlusion, RenderOptions, SceneRequest, View, render_frame};
use image::{DynamicImage, Luma};

use super::*;
use crate::gray::gray_from_rgb;

/// Side of the front-view template, pixels (the simulator's face frame).
const TEMPLATE_SIZE_PX: u32 = 512;

/// The colour template in grey, its opaque mask, and the dial radius in template pixels.
fn template(spec: &GaugeSpec) -> (GrayF32, GrayImage, f64) {
    let rgba = render_template(spec, TemplateKind::Color, TEMPLATE_SIZE_PX).expect("a template");
    let mask = GrayImage::from_fn(rgba.width(), rgba.height(), |x, y| {
        Luma([if rgba.get_pixel(x, y)[3] > 0 { 255 } else { 0 }])
    });
    let gray = gray_from_rgb(&DynamicImage::ImageRgba8(rgba).to_rgb8());
    let dial_radius_px =
        spec.dial_diameter_mm / 2.0 * TEMPLATE_SIZE_PX as f64 / spec.housing_extent_mm();
    (gray, mask, dial_radius_px)
}

/// A zoomed view of the gauge: grey image, true `image_from_face`, true pivot.
fn frame(spec: &GaugeSpec, seed: u64) -> (GrayF32, Homography, [f64; 2]) {
    views(spec, seed..seed + 1, None).remove(0)
}

/// Pivot error and the largest error of 24 points on the dial rim, pixels.
fn errors(
    fit: &HomographyFit,
    truth: &Homography,
    center_px: [f64; 2],
    rim_radius_px: f64,
) -> (f64, f64) {
    let distance = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    let c = TEMPLATE_SIZE_PX as f64 / 2.0;
    let pivot = fit
        .image_from_template
        .apply([c, c])
        .map_or(f64::INFINITY, |p| distance(p, center_px));
    let rim = (0..24)
        .map(|k| {
            let (sin, cos) = (k as f64 * std::f64::consts::TAU / 24.0).sin_cos();
            let p = [c + rim_radius_px * cos, c + rim_radius_px * sin];
            match (fit.image_from_template.apply(p), truth.apply(p)) {
                (Some(a), Some(b)) => distance(a, b),
                _ => f64::INFINITY,
            }
        })
        .fold(0.0, f64::max);
    (pivot, rim)
}

fn check_kind(kind: FeatureKind, seeds: &[u64]) {
    let spec = builtin("paper-type2").expect("a builtin");
    let (template, mask, rim_radius_px) = template(&spec);
    let options = HomographyOptions::for_kind(kind);
    let features = TemplateFeatures::new(&template, Some(&mask), &options);
    assert!(
        features.keypoints().len() > 50,
        "{kind:?}: {} template keypoints",
        features.keypoints().len()
    );
    for &seed in seeds {
        let (image, truth, center_px) = frame(&spec, seed);
        let fit = estimate_image_from_template_features(&features, &image, None, &options)
            .unwrap_or_else(|| panic!("{kind:?} seed {seed}: no homography"));
        let (pivot, rim) = errors(&fit, &truth, center_px, rim_radius_px);
        assert!(
            pivot < 2.0 && rim < 3.0,
            "{kind:?} seed {seed}: pivot {pivot:.2} px, rim {rim:.2} px ({} of {} inliers)",
            fit.inliers,
            fit.matches
        );
        assert!(fit.inliers >= options.min_inliers && fit.rms_px < options.ransac_threshold_px);
        assert_eq!(fit.inlier_pairs.len(), fit.inliers);
    }
}

#[test]
fn upright_surf_maps_the_dial_onto_the_simulated_view() {
    check_kind(FeatureKind::UprightSurf, &[1, 2, 3, 4]);
}

#[test]
fn surf_maps_the_dial_onto_the_simulated_view() {
    check_kind(FeatureKind::Surf, &[5, 6]);
}

#[test]
fn orb_maps_the_dial_onto_the_simulated_view() {
    check_kind(FeatureKind::Orb, &[7, 8]);
}

#[test]
fn unrelated_image_gives_no_homography() {
    let spec = builtin("paper-type2").expect("a builtin");
    let (template, mask, _) = template(&spec);
    // Smooth noise-free gradients: hardly any features, none like the dial's.
    let image = GrayF32::from_fn(320, 240, |x, y| {
        Luma([((x as f32 * 0.05).sin() * 0.2 + 0.5 + y as f32 * 0.001).min(1.0)])
    });
    for kind in [FeatureKind::UprightSurf, FeatureKind::Orb] {
        assert!(
            estimate_image_from_template(
                &template,
                Some(&mask),
                &image,
                &HomographyOptions::for_kind(kind)
            )
            .is_none()
        );
    }
}

#[test]
fn estimate_is_deterministic() {
    let spec = builtin("paper-type2").expect("a builtin");
    let (template, mask, _) = template(&spec);
    let (image, _, _) = frame(&spec, 11);
    let options = HomographyOptions::default();
    let a = estimate_image_from_template(&template, Some(&mask), &image, &options);
    let single = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a pool");
    let b =
        single.install(|| estimate_image_from_template(&template, Some(&mask), &image, &options));
    assert!(a.is_some());
    assert_eq!(a, b);
}

/// Zoomed views of the gauge (grey image, true `image_from_face`, true pivot) at the
/// simulator's own yaw (views 3-18 degrees off axis for these seeds) or at +-`yaw_deg`,
/// alternating.
fn views(
    spec: &GaugeSpec,
    seeds: std::ops::Range<u64>,
    yaw_deg: Option<f64>,
) -> Vec<(GrayF32, Homography, [f64; 2])> {
    seeds
        .map(|seed| {
            let request = SceneRequest {
                gauge: GaugeChoice::Spec(Box::new(spec.clone())),
                view: View::Zoomed,
                occlusion: Some(Occlusion::None),
                yaw_deg: yaw_deg.map(|y| if seed % 2 == 0 { y } else { -y }),
                ..Default::default()
            };
            let frame = render_frame(seed, &request, &RenderOptions::default()).expect("a frame");
            let truth = &frame.truth.gauges[0];
            (
                gray_from_rgb(&frame.image),
                Homography::from_rows(truth.image_from_face),
                truth.center_px,
            )
        })
        .collect()
}

/// Accuracy and time per call of each feature kind on simulated zoomed views (the
/// measurement behind [`HomographyOptions::default`]). A failure is no answer, or a pivot
/// more than 2 px or a rim point more than 3 px from the truth.
#[test]
#[ignore = "measurement; run in release with --ignored --nocapture"]
fn measure_feature_kinds() {
    let spec = builtin("paper-type2").expect("a builtin");
    let (template, mask, rim_radius_px) = template(&spec);
    for (condition, yaw_deg) in [
        ("zoomed views, yaw from the seed", None),
        ("zoomed views, yaw +-30 deg", Some(30.0)),
    ] {
        let frames = views(&spec, 100..130, yaw_deg);
        println!(
            "\npaper-type2, {} {condition} (768 x 432), 512 px template",
            frames.len()
        );
        println!(
            "kind          template_ms  call_ms  failures  pivot_med  pivot_p90  rim_med  rim_p90  inliers_med"
        );
        for kind in [
            FeatureKind::Surf,
            FeatureKind::UprightSurf,
            FeatureKind::Orb,
        ] {
            let options = HomographyOptions::for_kind(kind);
            let start = Instant::now();
            let features = TemplateFeatures::new(&template, Some(&mask), &options);
            let template_ms = start.elapsed().as_secs_f64() * 1e3;
            let (mut pivots, mut rims, mut inliers) = (Vec::new(), Vec::new(), Vec::new());
            let mut failures = 0;
            let start = Instant::now();
            for (image, truth, center_px) in &frames {
                match estimate_image_from_template_features(&features, image, None, &options) {
                    Some(fit) => {
                        let (pivot, rim) = errors(&fit, truth, *center_px, rim_radius_px);
                        failures += usize::from(pivot >= 2.0 || rim >= 3.0);
                        pivots.push(pivot);
                        rims.push(rim);
                        inliers.push(fit.inliers as f64);
                    }
                    None => failures += 1,
                }
            }
            let call_ms = start.elapsed().as_secs_f64() * 1e3 / frames.len() as f64;
            let quantile = |v: &mut Vec<f64>, q: f64| {
                v.sort_by(f64::total_cmp);
                v.get(((v.len() as f64 - 1.0) * q).round() as usize)
                    .copied()
                    .unwrap_or(f64::NAN)
            };
            println!(
                "{:<13} {:>11.1} {:>8.1} {:>9} {:>10.2} {:>10.2} {:>8.2} {:>8.2} {:>12.0}",
                format!("{kind:?}"),
                template_ms,
                call_ms,
                failures,
                quantile(&mut pivots, 0.5),
                quantile(&mut pivots, 0.9),
                quantile(&mut rims, 0.5),
                quantile(&mut rims, 0.9),
                quantile(&mut inliers, 0.5),
            );
        }
    }
}
