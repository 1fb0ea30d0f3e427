//! Accuracy bounds on fixed seeded simulator sets and on the real photos. The margins sit
//! just outside what the reader achieves today, so a regression breaks them.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly on bad fixtures

use std::path::Path;

use gaugebot_read::{ReadOptions, Reader, Status};
use gaugebot_sim::{
    GaugeChoice, LightingScene, Occlusion, RenderOptions, SceneRequest, View, render_frame,
};

struct Tally {
    errors_div: Vec<f64>,
    unread: usize,
    wrong_but_ok: usize,
}

fn read_simulated(
    name: &str,
    seeds: impl IntoIterator<Item = u64>,
    lighting: Option<LightingScene>,
    gauge_height_m: Option<f64>,
) -> Tally {
    let spec = gaugebot_gauge::builtin(name).unwrap();
    let reader = Reader::new(spec.clone(), ReadOptions::default()).unwrap();
    let mut t = Tally {
        errors_div: Vec::new(),
        unread: 0,
        wrong_but_ok: 0,
    };
    for seed in seeds {
        let request = SceneRequest {
            gauge: GaugeChoice::Spec(Box::new(spec.clone())),
            view: View::Zoomed,
            lighting,
            occlusion: Some(Occlusion::None),
            distance_m: Some(2.5),
            gauge_height_m,
            ..SceneRequest::default()
        };
        let frame = render_frame(seed, &request, &RenderOptions::default()).unwrap();
        let truth = frame.truth.gauges[0].value;
        let r = reader.read(&frame.image);
        match (r.status, r.value) {
            (Status::Unread, _) | (_, None) => t.unread += 1,
            (status, Some(v)) => {
                let e = (v - truth).abs() / spec.scale.minor_division;
                if status == Status::Ok && e > 1.0 {
                    t.wrong_but_ok += 1;
                }
                t.errors_div.push(e);
            }
        }
    }
    t
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

#[test]
fn simulated_paper_types_read_within_a_fraction_of_a_division() {
    // Measured on these seeds: mean 0.025 / 0.006 / 0.020 divisions, max 0.08 / 0.02 / 0.09,
    // none unread (before the photometric refinement: 0.039 / 0.006 / 0.029).
    for (name, mean_bound) in [
        ("paper-type1", 0.05),
        ("paper-type2", 0.02),
        ("paper-type3", 0.045),
    ] {
        let t = read_simulated(name, 100..112, None, None);
        assert_eq!(t.wrong_but_ok, 0, "{name}: a wrong reading was reported ok");
        assert!(t.unread <= 1, "{name}: {} of 12 unread", t.unread);
        let m = mean(&t.errors_div);
        assert!(m < mean_bound, "{name}: mean error {m:.3} divisions");
        let max = t.errors_div.iter().copied().fold(0.0, f64::max);
        assert!(max < 0.2, "{name}: max error {max:.3} divisions");
    }
}

#[test]
fn real_water_meter_dials_read_near_their_labels() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../testdata/real/jomjol-dials");
    let labels = std::fs::read_to_string(dir.join("labels.csv")).unwrap();
    let reader = Reader::new(
        gaugebot_gauge::builtin("water-meter-dial").unwrap(),
        ReadOptions::default(),
    )
    .unwrap();
    let (mut sum, mut n, mut unread, mut wrong_ok, mut within) = (0.0, 0, 0, 0, 0);
    // Every tenth crop: 100 images over all values and designs.
    for line in labels.lines().skip(1).step_by(10) {
        let mut f = line.split(',');
        let file = f.next().unwrap();
        let truth: f64 = f.next().unwrap().parse().unwrap();
        let r = reader.read_file(&dir.join("images").join(file));
        match (r.status, r.value) {
            (Status::Unread, _) | (_, None) => unread += 1,
            (status, Some(v)) => {
                let d = (v - truth).rem_euclid(10.0);
                let e = d.min(10.0 - d);
                if status == Status::Ok && e > 0.5 {
                    wrong_ok += 1;
                }
                sum += e;
                n += 1;
                if e <= 0.2 {
                    within += 1;
                }
            }
        }
    }
    // Measured on this subset: MAE 0.059, 98 within 0.2, none unread, none wrong but ok.
    let mae = sum / n.max(1) as f64;
    assert!(unread <= 3, "{unread} of 100 unread");
    assert!(mae < 0.08, "MAE {mae:.3} dial units");
    assert!(within >= 94, "{within} of 100 within 0.2 dial units");
    assert_eq!(wrong_ok, 0, "{wrong_ok} wrong readings reported ok");
}

/// Paper type 1 under the noon and the afternoon sun (the first 12 views of `gaugebot bench
/// read`'s cells): the bezel shades part of the needle and the needle's shadow runs beside
/// the rest, which turned the needle's fit (mean 0.052 / 0.043 divisions on these views
/// before each row's centre came from its edges and each light from its own offset; 0.034
/// / 0.023 now).
#[test]
fn type1_reads_under_the_sun_within_a_small_fraction_of_a_division() {
    for (cell, lighting) in [(2u64, LightingScene::Noon), (3, LightingScene::Afternoon)] {
        let seeds = (0..12).map(|i| 2026 ^ (cell << 32 | i));
        let t = read_simulated("paper-type1", seeds, Some(lighting), Some(1.3));
        assert_eq!(
            t.wrong_but_ok, 0,
            "{lighting:?}: a wrong reading was reported ok"
        );
        assert_eq!(t.unread, 0, "{lighting:?}: {} of 12 unread", t.unread);
        let m = mean(&t.errors_div);
        assert!(m < 0.04, "{lighting:?}: mean error {m:.3} divisions");
        let max = t.errors_div.iter().copied().fold(0.0, f64::max);
        assert!(max < 0.15, "{lighting:?}: max error {max:.3} divisions");
    }
}

/// Gauges turned 30 degrees away from the camera: the template match (a similarity) misses
/// the foreshortening, the feature homography finds it, and the reading keeps its template
/// precision instead of falling back to the rim.
#[test]
fn steeply_viewed_gauges_keep_the_homography() {
    let spec = gaugebot_gauge::builtin("paper-type3").unwrap();
    let reader = Reader::new(spec.clone(), ReadOptions::default()).unwrap();
    let mut by_template = 0;
    for seed in 300..306 {
        let request = SceneRequest {
            gauge: GaugeChoice::Spec(Box::new(spec.clone())),
            view: View::Zoomed,
            lighting: Some(LightingScene::Indoor),
            occlusion: Some(Occlusion::None),
            distance_m: Some(2.0),
            yaw_deg: Some(if seed % 2 == 0 { 30.0 } else { -30.0 }),
            ..SceneRequest::default()
        };
        let frame = render_frame(seed, &request, &RenderOptions::default()).unwrap();
        let truth = frame.truth.gauges[0].value;
        let r = reader.read(&frame.image);
        let e = r
            .value
            .map(|v| (v - truth).abs() / spec.scale.minor_division);
        if r.evidence.method == Some("template") {
            by_template += 1;
            let e = e.unwrap();
            assert!(
                e < 0.5,
                "seed {seed}: error {e:.2} divisions through the template"
            );
        }
        if r.status == Status::Ok {
            assert!(e.unwrap() < 1.0, "seed {seed}: wrong reading reported ok");
        }
    }
    assert!(
        by_template >= 5,
        "only {by_template} of 6 kept the homography"
    );
}

/// Reads simulated zoomed views of the water-meter sub-dial (no template) with each of
/// `options`: per options, the views read `ok`, their mean error in dial units, and those
/// wrong by more than a minor division yet `ok`.
fn read_water_meter_views(
    options: &[ReadOptions],
    seeds: std::ops::Range<u64>,
) -> Vec<(usize, f64, usize)> {
    let spec = gaugebot_gauge::builtin("water-meter-dial").unwrap();
    let readers: Vec<Reader> = options
        .iter()
        .map(|o| Reader::new(spec.clone(), o.clone()).unwrap())
        .collect();
    let mut out = vec![(0, 0.0, 0); readers.len()];
    for seed in seeds {
        let request = SceneRequest {
            gauge: GaugeChoice::Spec(Box::new(spec.clone())),
            view: View::Zoomed,
            occlusion: Some(Occlusion::None),
            ..SceneRequest::default()
        };
        let frame = render_frame(seed, &request, &RenderOptions::default()).unwrap();
        // A view may miss the gauge (the simulated alignment's residual): nothing to read.
        let Some(g) = frame.truth.gauges.first() else {
            continue;
        };
        for (reader, (ok, sum, wrong_ok)) in readers.iter().zip(out.iter_mut()) {
            let r = reader.read(&frame.image);
            if let (Status::Ok, Some(v)) = (r.status, r.value) {
                let d = (v - g.value).rem_euclid(10.0);
                let e = d.min(10.0 - d);
                *ok += 1;
                *sum += e;
                if e > spec.scale.minor_division {
                    *wrong_ok += 1;
                    eprintln!(
                        "seed {seed}: {v:.2} for {:.2}, {:.0} deg off axis",
                        g.value, g.view_angle_deg
                    );
                }
            }
        }
    }
    for (ok, sum, _) in out.iter_mut() {
        *sum /= (*ok).max(1) as f64;
    }
    out
}

/// A 14 mm sub-dial in a PTZ zoomed view fills a third of the frame; without a template it
/// is read only once located in the frame (the reader's steps assume a tight crop).
#[test]
fn a_small_dial_without_template_is_located_in_a_zoomed_view() {
    let mut unlocated = ReadOptions::default();
    unlocated.locate.tight_radius = 0.0;
    let r = read_water_meter_views(&[ReadOptions::default(), unlocated], 700..730);
    let [(ok, mae, wrong_ok), (ok_before, mae_before, wrong_before)] = r[..] else {
        unreachable!()
    };
    // Measured on these 30 views: 17 read ok with a mean error of 0.094 dial units, none
    // wrong; not located, 11 ok with 0.140 and one wrong by more than a division. Before
    // the rim was sought again about the printed ring where the two disagree: 12 ok with
    // 0.057 located, 5 ok with 0.129 not located (and before the ring's centre was sought
    // through the rim's ellipse on thin print only: 14 ok with 0.120 located).
    let summary = format!(
        "located: {ok} ok, MAE {mae:.3}, {wrong_ok} wrong; \
         not located: {ok_before} ok, MAE {mae_before:.3}, {wrong_before} wrong"
    );
    eprintln!("{summary}");
    assert!(ok >= 15, "{summary}");
    assert!(ok >= ok_before + 4, "{summary}");
    assert!(mae < 0.11, "{summary}");
    assert_eq!(wrong_ok, 0, "{summary}");
}

/// View `i` of `family` in `gaugebot bench read`'s unseen-design cells (seed 2026): the
/// random design's spec with its template taken away (read from the dial's geometry, as a
/// user's gauge no template fits) and the zoomed frame at 2.5 m.
fn unseen_view(
    family: gaugebot_sim::DesignFamily,
    i: u64,
) -> (gaugebot_gauge::GaugeSpec, gaugebot_sim::Frame) {
    use gaugebot_sim::DesignFamily;
    let f_idx = DesignFamily::ALL.iter().position(|f| *f == family).unwrap() as u64;
    let seed = 2026 ^ (8 << 40 | f_idx << 32 | i);
    let mut rng = gaugebot_sim::rng::Rng::new(seed);
    let mut spec = gaugebot_sim::design::random_design(family, &mut rng, "gauge");
    let request = SceneRequest {
        gauge: GaugeChoice::Spec(Box::new(spec.clone())),
        view: View::Zoomed,
        occlusion: Some(Occlusion::None),
        distance_m: Some(2.5),
        ..SceneRequest::default()
    };
    let frame = render_frame(seed, &request, &RenderOptions::default()).unwrap();
    spec.template = gaugebot_gauge::spec::Template::None;
    (spec, frame)
}

/// Random designs of three families, each read from its own spec with the template taken
/// away (the path of a user's gauge that no template fits): light pointers on dark faces
/// (5 of these 10 were unread before pointers were also sought by brightness and about
/// their hubs), thermometers (8 of 10 read before) and square meters (a scale printed on a
/// sector, often under the bezel's shadow). Read or said unread, never wrong with `ok`. The views are those of `gaugebot bench read`'s unseen-designs cells.
#[test]
fn unseen_designs_without_template_are_read_or_said_unread() {
    use gaugebot_sim::DesignFamily;
    // (family, fewest read, fewest `ok`): `ok` needs the scale's turn, found from its ticks
    // (dark-face and thermometer: 3 and 2 `ok` before ticks blurred wider than a sharp
    // template's were found, 5 and 4 with them); 2 of the square meters were unread before
    // the rim's own centre was tried where the printed ring's pulled the pivot off.
    for (family, min_read, min_ok) in [
        (DesignFamily::DarkFace, 9, 4),
        (DesignFamily::Thermometer, 9, 3),
        (DesignFamily::SquareMeter, 9, 4),
    ] {
        let mut t = Tally {
            errors_div: Vec::new(),
            unread: 0,
            wrong_but_ok: 0,
        };
        let mut within_two_sigma = 0;
        let mut ok = 0;
        for i in 0..10u64 {
            let (spec, frame) = unseen_view(family, i);
            let Some(truth) = frame.truth.gauges.first().map(|g| g.value) else {
                continue;
            };
            let division = spec.scale.minor_division;
            let r = Reader::new(spec, ReadOptions::default())
                .unwrap()
                .read(&frame.image);
            match (r.status, r.value) {
                (Status::Unread, _) | (_, None) => t.unread += 1,
                (status, Some(v)) => {
                    let e = (v - truth).abs() / division;
                    if status == Status::Ok && e > 1.0 {
                        t.wrong_but_ok += 1;
                    }
                    if status == Status::Ok {
                        ok += 1;
                    }
                    if (v - truth).abs() <= 2.0 * r.uncertainty.unwrap_or(0.0) {
                        within_two_sigma += 1;
                    }
                    t.errors_div.push(e);
                }
            }
        }
        // The mount's roll, which the rim cannot show, is in the uncertainty (6 of the 10
        // dark-face views within two sigma without it).
        assert!(
            within_two_sigma >= 8,
            "{}: {within_two_sigma} within two sigma",
            family.name()
        );
        eprintln!(
            "{}: {} read ({ok} ok), {} unread, mean error {:.3} divisions, {within_two_sigma} within two sigma",
            family.name(),
            t.errors_div.len(),
            t.unread,
            mean(&t.errors_div)
        );
        assert_eq!(t.wrong_but_ok, 0, "{}", family.name());
        assert!(
            t.errors_div.len() >= min_read,
            "{}: {} read",
            family.name(),
            t.errors_div.len()
        );
        assert!(mean(&t.errors_div) < 0.6, "{}", family.name());
        assert!(ok >= min_ok, "{}: {ok} ok", family.name());
    }
}

/// Two unseen-design views of `gaugebot bench read` (thermometer 18, square meter 59) whose
/// pivot, found from the printed ring, leaves the tick ring off-centre. On the thermometer's
/// 300-degree scale the ticks matched about it hold a pivot's sinusoid but too few match for
/// the scale's turn to count, so the pivot moves to the ticks' centre, where the turn is
/// found. The square meter's 90 degrees cannot tell that sinusoid from a turn; there the
/// ticks are fitted with a stretch about the scale's middle and the pointer taken where it
/// crosses their ring. Both readings are `ok` within a tenth of a division (before either:
/// the thermometer `ok` but 0.2 divisions off, the square meter `uncertain` by the mount's
/// unknown turn and 0.6 off).
#[test]
fn a_pivot_beside_the_tick_ring_is_undone_by_its_ticks() {
    use gaugebot_sim::DesignFamily;
    for (family, i, method) in [
        (
            DesignFamily::Thermometer,
            18,
            "rim-geometry (pivot at the ticks' centre)",
        ),
        (DesignFamily::SquareMeter, 59, "rim-geometry"),
    ] {
        let (spec, frame) = unseen_view(family, i);
        let truth = frame.truth.gauges[0].value;
        let division = spec.scale.minor_division;
        let r = Reader::new(spec, ReadOptions::default())
            .unwrap()
            .read(&frame.image);
        let name = family.name();
        assert_eq!(r.evidence.method, Some(method), "{name}: {r:?}");
        assert!(r.evidence.scale_roll_deg.is_some(), "{name}: {r:?}");
        assert_eq!(r.status, Status::Ok, "{name}: {r:?}");
        let error = (r.value.unwrap() - truth).abs();
        assert!(error < 0.1 * division, "{name}: {error} off");
        assert!(error <= 2.0 * r.uncertainty.unwrap(), "{name}: {r:?}");
    }
}

/// Two unseen-design views of `gaugebot bench read` (meter dials 1 and 3) whose pointer is
/// a flared blade, slim at its hub and broad at its point: its tip is the blob's wider end,
/// which the spec's own pointer shows. Both were read half a turn off with `ok` while the
/// narrower end was taken for the tip whatever the shape.
#[test]
fn a_flared_blade_points_with_its_broad_end() {
    use gaugebot_sim::DesignFamily;
    for i in [1, 3] {
        let (spec, frame) = unseen_view(DesignFamily::MeterDial, i);
        assert_eq!(
            spec.pointer.shape,
            gaugebot_gauge::spec::PointerShape::Flared
        );
        let truth = frame.truth.gauges[0].value;
        let r = Reader::new(spec, ReadOptions::default())
            .unwrap()
            .read(&frame.image);
        assert_ne!(r.status, Status::Unread, "{i}: {r:?}");
        let error = (r.value.unwrap() - truth).abs();
        assert!(error < 0.15, "{i}: {error} dial units off: {r:?}");
    }
}

/// Two unseen-design views of `gaugebot bench read` (meter dials 19 and 45) whose wide
/// pointer's ends were taken the wrong way round, read half a turn off with `ok`: a flared
/// blade in a view where no rim was found and the dial was assumed centred (the pivot
/// along the blade), and a wedge whose broad root is hidden under a metal plate. The tip
/// found lies far short of the pointer's length from the pivot, so neither is `ok` now.
#[test]
fn a_tip_short_of_the_pointers_length_is_not_ok() {
    use gaugebot_sim::DesignFamily;
    for i in [19, 45] {
        let (spec, frame) = unseen_view(DesignFamily::MeterDial, i);
        let truth = frame.truth.gauges[0].value;
        let r = Reader::new(spec, ReadOptions::default())
            .unwrap()
            .read(&frame.image);
        assert_ne!(r.status, Status::Ok, "{i}: {r:?}");
        // Its uncertainty holds the half turn: 2.5 dial units, the standard deviation of
        // a choice between two directions half a turn apart.
        let error = (r.value.unwrap() - truth).abs();
        let error = error.min(10.0 - error);
        assert!(error <= 2.0 * r.uncertainty.unwrap(), "{i}: {r:?}");
        let reason = r.reason.unwrap_or_default();
        assert!(reason.contains("in doubt"), "{i}: {reason}");
    }
}

/// A meter dial of the benchmark's unseen-design views (number 95) whose rim is not found
/// in the 768x432 zoomed view: the dial is then assumed centred, as in a tight crop, which
/// this view is not, so the reading is `uncertain` with that reason (on the 420 views of
/// seed 7171 one such reading was 2.7 dial units off with `ok`). A square crop of the same
/// view about the dial is read as a crop.
#[test]
fn a_dial_assumed_centred_in_a_view_that_is_no_crop_is_doubted() {
    use gaugebot_sim::DesignFamily;
    let (spec, frame) = unseen_view(DesignFamily::MeterDial, 95);
    let reader = Reader::new(spec, ReadOptions::default()).unwrap();
    let r = reader.read(&frame.image);
    assert_eq!(r.evidence.method, Some("centred-crop"), "{r:?}");
    assert_eq!(r.status, Status::Uncertain, "{r:?}");
    assert!(
        r.reason
            .as_deref()
            .unwrap_or("")
            .contains("not a crop of it"),
        "{r:?}"
    );
    // The same view cropped square about the dial's truth box is no longer doubted so.
    let [x, y, w, h] = frame.truth.gauges[0].bbox_px;
    let side = w.max(h) * 1.1;
    let (cx, cy) = (x + w / 2.0, y + h / 2.0);
    let crop = image::imageops::crop_imm(
        &frame.image,
        (cx - side / 2.0).max(0.0) as u32,
        (cy - side / 2.0).max(0.0) as u32,
        side as u32,
        side as u32,
    )
    .to_image();
    let r = reader.read(&crop);
    assert!(
        !r.reason
            .as_deref()
            .unwrap_or("")
            .contains("not a crop of it"),
        "{r:?}"
    );
}
