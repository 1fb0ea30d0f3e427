//! Ground truth agrees with the geometry the renderer traced.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly on bad fixtures

use gaugebot_geometry::Homography;
use gaugebot_sim::generate::GaugeChoice;
use gaugebot_sim::render::PreparedScene;
use gaugebot_sim::truth::{FACE_SIZE_PX, frame_truth};
use gaugebot_sim::{Occlusion, RenderOptions, SceneRequest, View, generate};
use nalgebra::Point3;

/// Truth needs the scene's primitives but not fine textures.
const FAST: RenderOptions = RenderOptions {
    samples_per_axis: 1,
    texture_size_px: 64,
};

fn request(name: &str, view: View, occlusion: Occlusion) -> SceneRequest {
    SceneRequest {
        gauge: GaugeChoice::Spec(Box::new(gaugebot_gauge::builtin(name).unwrap())),
        view,
        occlusion: Some(occlusion),
        ..SceneRequest::default()
    }
}

#[test]
fn pivot_through_image_from_face_lands_on_center_px() {
    let mut checked = 0;
    for seed in 0..40u64 {
        for (name, view) in [
            ("paper-type1", View::Zoomed),
            ("psi-200", View::Wide),
            ("paper-type3", View::Wide),
        ] {
            let g = generate(seed, &request(name, view, Occlusion::None));
            let prepared = PreparedScene::new(&g.scene, &FAST).unwrap();
            let truth = frame_truth(&g.scene, &prepared, &g.rig, seed);
            for gt in &truth.gauges {
                let h = Homography::from_rows(gt.image_from_face);
                let c = FACE_SIZE_PX as f64 / 2.0;
                let p = h.apply([c, c]).unwrap();
                let err = (p[0] - gt.center_px[0]).hypot(p[1] - gt.center_px[1]);
                assert!(err < 0.5, "seed {seed} {name}: pivot off by {err} px");
                checked += 1;
            }
        }
    }
    assert!(checked > 60, "only {checked} gauges were in view");
}

#[test]
fn bbox_holds_the_projected_rim() {
    let mut checked = 0;
    for seed in 0..40u64 {
        let g = generate(seed, &request("paper-type2", View::Zoomed, Occlusion::None));
        let prepared = PreparedScene::new(&g.scene, &FAST).unwrap();
        let truth = frame_truth(&g.scene, &prepared, &g.rig, seed);
        let gt = &truth.gauges[0];
        if gt.visible_fraction < 0.999 {
            continue;
        }
        let camera = g.rig.camera();
        let camera_from_world = g.rig.world_from_camera().inverse();
        let frame = g.scene.gauges[0].frame();
        let r = g.scene.gauges[0].spec.dial_diameter_mm / 2.0;
        let [x, y, w, h] = gt.bbox_px;
        for k in 0..360 {
            let a = (k as f64).to_radians();
            let p: Point3<f64> = frame.world_from_face_mm(r * a.sin(), -r * a.cos(), 0.0);
            let q = camera
                .pixel_from_camera((camera_from_world * p).coords)
                .unwrap();
            let tol = 0.5;
            assert!(
                q[0] >= x - tol && q[0] <= x + w + tol,
                "seed {seed}: rim x {} outside {x}..{}",
                q[0],
                x + w
            );
            assert!(
                q[1] >= y - tol && q[1] <= y + h + tol,
                "seed {seed}: rim y {} outside {y}..{}",
                q[1],
                y + h
            );
        }
        checked += 1;
    }
    assert!(checked >= 30, "only {checked} fully visible dials");
}

#[test]
fn zoomed_views_fill_the_frame_near_its_centre() {
    for seed in 0..20u64 {
        let g = generate(seed, &request("paper-type3", View::Zoomed, Occlusion::None));
        let prepared = PreparedScene::new(&g.scene, &FAST).unwrap();
        let truth = frame_truth(&g.scene, &prepared, &g.rig, seed);
        let gt = &truth.gauges[0];
        let h = g.rig.height_px as f64;
        assert!(
            gt.bbox_px[3] > 0.4 * h && gt.bbox_px[3] <= h,
            "seed {seed}: dial {} px tall",
            gt.bbox_px[3]
        );
        let dx = gt.center_px[0] - g.rig.width_px as f64 / 2.0;
        let dy = gt.center_px[1] - h / 2.0;
        assert!(
            dx.hypot(dy) < 0.2 * h,
            "seed {seed}: pivot {dx:.0},{dy:.0} px off centre"
        );
    }
}

#[test]
fn occlusion_hides_the_share_asked_for() {
    for (level, lo, hi) in [
        (Occlusion::Slight, 0.02, 0.32),
        (Occlusion::Serious, 0.3, 0.9),
    ] {
        let mut shares = Vec::new();
        for seed in 0..20u64 {
            let g = generate(seed, &request("paper-type1", View::Zoomed, level));
            let prepared = PreparedScene::new(&g.scene, &FAST).unwrap();
            let truth = frame_truth(&g.scene, &prepared, &g.rig, seed);
            let Some(gt) = truth.gauges.first() else {
                continue;
            };
            shares.push(gt.occluded_fraction);
            assert!(gt.visible_fraction + gt.occluded_fraction <= 1.0 + 1e-9);
        }
        let mean = shares.iter().sum::<f64>() / shares.len() as f64;
        assert!(
            mean > lo && mean < hi,
            "{level:?}: mean hidden share {mean}"
        );
        let none = generate(1, &request("paper-type1", View::Zoomed, Occlusion::None));
        let prepared = PreparedScene::new(&none.scene, &FAST).unwrap();
        assert_eq!(
            frame_truth(&none.scene, &prepared, &none.rig, 1).gauges[0].occluded_fraction,
            0.0
        );
    }
}

#[test]
fn negatives_have_no_gauge() {
    let req = SceneRequest {
        gauge: GaugeChoice::Nothing,
        ..SceneRequest::default()
    };
    let g = generate(3, &req);
    let prepared = PreparedScene::new(&g.scene, &FAST).unwrap();
    assert!(
        frame_truth(&g.scene, &prepared, &g.rig, 3)
            .gauges
            .is_empty()
    );
}

#[test]
fn a_pointer_flat_on_the_dial_renders_like_a_lifted_one() {
    // A spec may put the pointer on the dial (lift 0): the needle must still show, and the
    // dial must not go dark, as with a small lift.
    let render = |lift_mm: f64| {
        let mut spec = gaugebot_gauge::builtin("paper-type1").unwrap();
        spec.pointer.lift_mm = lift_mm;
        let request = SceneRequest {
            gauge: GaugeChoice::Spec(Box::new(spec)),
            view: View::Zoomed,
            occlusion: Some(Occlusion::None),
            ..SceneRequest::default()
        };
        // Textures fine enough to hold a 0.7 mm needle.
        let options = RenderOptions {
            samples_per_axis: 1,
            texture_size_px: 512,
        };
        let frame = gaugebot_sim::render_frame(3, &request, &options).unwrap();
        let gt = frame.truth.gauges[0].clone();
        (frame.image, gt)
    };
    let (lifted, gt) = render(0.5);
    for lift in [0.0, 0.01] {
        let (flat, _) = render(lift);
        // Mean grey over the dial's box, and the darkest sample along the needle.
        let [x, y, w, h] = gt.bbox_px.map(|v| v.max(0.0) as u32);
        let mean = |img: &image::RgbImage| {
            let mut sum = 0.0;
            for yy in y..(y + h).min(img.height()) {
                for xx in x..(x + w).min(img.width()) {
                    sum += img
                        .get_pixel(xx, yy)
                        .0
                        .iter()
                        .map(|&v| v as f64)
                        .sum::<f64>()
                        / 3.0;
                }
            }
            sum / (w * h) as f64
        };
        let (a, b) = (mean(&lifted), mean(&flat));
        assert!(
            (a - b).abs() < 0.05 * a,
            "lift {lift}: dial mean {b:.1} vs {a:.1}"
        );
        let h_face = Homography::from_rows(gt.image_from_face);
        let c = FACE_SIZE_PX as f64 / 2.0;
        let ppm = gaugebot_gauge::builtin("paper-type1")
            .unwrap()
            .face_frame(FACE_SIZE_PX)
            .px_per_mm;
        let angle = gt.pointer_angle_deg.to_radians();
        let darkest = (10..30)
            .map(|mm| {
                let r = mm as f64 * ppm;
                let p = h_face
                    .apply([c + r * angle.sin(), c - r * angle.cos()])
                    .unwrap();
                let px = flat.get_pixel(p[0].round() as u32, p[1].round() as u32);
                px.0.iter().map(|&v| v as f64).sum::<f64>() / 3.0
            })
            .fold(f64::INFINITY, f64::min);
        assert!(
            darkest < 0.5 * b,
            "lift {lift}: needle at most {darkest:.0} on a dial of {b:.0}"
        );
    }
}
