//! Tests of the face renderers, at small sizes to stay fast.

#![allow(clippy::unwrap_used, reason = "a failed unwrap is a failed test")]

use super::*;
use crate::builtin::{builtin, builtins};
use crate::spec::{Color, ColorBand, HousingShape, HubPlate, PointerShape, TickStyle};

fn alpha(img: &RgbaImage, p: [f64; 2]) -> u8 {
    img.get_pixel(p[0] as u32, p[1] as u32)[3]
}

/// The pixel of `img` at `p` and its 8 neighbours.
fn around(img: &RgbaImage, p: [f64; 2]) -> Vec<image::Rgba<u8>> {
    let (x, y) = (p[0].floor() as i64, p[1].floor() as i64);
    let mut out = Vec::new();
    for dy in -1..=1 {
        for dx in -1..=1 {
            let (xx, yy) = (x + dx, y + dy);
            if xx >= 0 && yy >= 0 && (xx as u32) < img.width() && (yy as u32) < img.height() {
                out.push(*img.get_pixel(xx as u32, yy as u32));
            }
        }
    }
    out
}

fn view(spec: &GaugeSpec, size_px: u32) -> View {
    View::new(spec, &spec.face_frame(size_px))
}

#[test]
fn renders_are_byte_identical_across_runs() {
    for spec in builtins() {
        let v = (spec.scale.min + spec.scale.max) * 0.37;
        assert_eq!(
            render_face(&spec, v, 96).unwrap(),
            render_face(&spec, v, 96).unwrap()
        );
        assert_eq!(
            render_template(&spec, TemplateKind::ScaleLines, 96).unwrap(),
            render_template(&spec, TemplateKind::ScaleLines, 96).unwrap()
        );
    }
}

#[test]
fn pointer_lies_along_its_angle_and_not_behind_the_tail() {
    for mut spec in builtins() {
        for shape in [
            PointerShape::Needle,
            PointerShape::Tapered,
            PointerShape::Bar,
            PointerShape::Arrow,
            PointerShape::Flared,
        ] {
            spec.pointer.shape = shape;
            let value = spec.scale.min + 0.3 * (spec.scale.max - spec.scale.min);
            let angle = spec.angle_from_value(value).unwrap();
            let p = &spec.pointer;
            // Big enough that the pointer is about 3 px wide at 0.6 of its length.
            let width_mm = match shape {
                PointerShape::Tapered => p.width_mm * 0.45,
                _ => p.width_mm,
            };
            let size = ((3.0 * spec.housing_extent_mm() / width_mm).ceil() as u32).clamp(64, 1024);
            let img = render_pointer(&spec, value, size).unwrap();
            let v = view(&spec, size);
            let on_ray = v.polar_px(angle, 0.6 * p.length_mm * v.px_per_mm);
            let best = around(&img, on_ray)
                .into_iter()
                .max_by_key(|px| px[3])
                .unwrap();
            assert!(best[3] >= 230, "{} {shape:?}: alpha {best:?}", spec.name);
            for c in 0..3 {
                let d = (i32::from(best[c]) - i32::from(p.color.0[c])).abs();
                assert!(d <= 12, "{} {shape:?}: colour {best:?}", spec.name);
            }
            // Behind the pivot, past the tail and the hub, nothing is drawn.
            let behind_mm = p.tail_mm.max(p.hub_diameter_mm / 2.0) + 0.8;
            for k in 0..8 {
                let r_mm = behind_mm + k as f64 * 0.5;
                let q = v.polar_px(angle + 180.0, r_mm * v.px_per_mm);
                assert_eq!(alpha(&img, q), 0, "{} {shape:?} at -{r_mm} mm", spec.name);
            }
            // And a quarter turn away there is no pointer either.
            let side = v.polar_px(angle + 90.0, 0.6 * p.length_mm * v.px_per_mm);
            assert_eq!(alpha(&img, side), 0, "{} {shape:?}", spec.name);
        }
    }
}

#[test]
fn hub_plate_lies_across_the_pointer_and_turns_with_it() {
    let mut spec = builtin("paper-type1").unwrap();
    let r = spec.dial_diameter_mm / 2.0;
    let plate = HubPlate {
        length_mm: 0.6 * r,
        width_mm: 0.2 * r,
        offset_mm: 0.0,
        color: Color([200, 170, 90]),
    };
    spec.pointer.hub_plate = Some(plate);
    let size = 256;
    let v = view(&spec, size);
    for angle in [0.0, 70.0, 200.0] {
        let img = render_pointer_at_angle(&spec, angle, size).unwrap();
        // Across the pointer, inside the plate's half length: the plate's gold.
        for side in [90.0, -90.0] {
            let on_plate = v.polar_px(angle + side, 0.4 * plate.length_mm * v.px_per_mm);
            let px = img.get_pixel(on_plate[0] as u32, on_plate[1] as u32);
            assert_eq!(px[3], 255, "{angle} {side}: {px:?}");
            assert!(
                px[0] > px[2] + 40 && px[1] > px[2] + 20,
                "{angle} {side}: {px:?}"
            );
            // Past its end, nothing.
            let past = v.polar_px(angle + side, (plate.length_mm / 2.0 + 1.0) * v.px_per_mm);
            assert_eq!(alpha(&img, past), 0, "{angle} {side}");
        }
    }
}

#[test]
fn scale_lines_are_black_ticks_on_white() {
    for spec in builtins() {
        let size = 384;
        let img = render_template(&spec, TemplateKind::ScaleLines, size).unwrap();
        let mut black = 0usize;
        for px in img.pixels() {
            assert_eq!(px[3], 255, "{}: opaque", spec.name);
            assert!(
                px[0] == px[1] && px[1] == px[2],
                "{}: grey {px:?}",
                spec.name
            );
            black += usize::from(px[0] == 0);
        }
        assert!(black > 0, "{}", spec.name);
        // Mostly white: ticks cover a small part of the picture.
        let white = img.pixels().filter(|p| p[0] == 255).count();
        assert!(white * 10 > img.pixels().len() * 8, "{}", spec.name);
        let v = view(&spec, size);
        let f = &spec.face;
        let r_out = f.scale_radius * v.dial_radius_px;
        for value in spec.minor_tick_values() {
            let angle = spec.angle_from_value(value).unwrap();
            let on_tick = v.polar_px(angle, r_out - 0.5 * f.minor_tick_mm * v.px_per_mm);
            let darkest = around(&img, on_tick).iter().map(|p| p[0]).min().unwrap();
            assert!(darkest < 90, "{}: tick at {value}: {darkest}", spec.name);
        }
        // The pivot and the image corner carry no ink.
        assert_eq!(img.get_pixel(size / 2, size / 2)[0], 255);
        assert_eq!(img.get_pixel(0, 0)[0], 255);
    }
}

#[test]
fn dial_is_transparent_outside_the_disc_and_opaque_inside() {
    for spec in builtins() {
        let size = 64;
        let img = render_dial(&spec, size).unwrap();
        for (x, y) in [(0, 0), (size - 1, 0), (0, size - 1), (size - 1, size - 1)] {
            assert_eq!(img.get_pixel(x, y)[3], 0, "{} corner", spec.name);
        }
        assert_eq!(img.get_pixel(size / 2, size / 2)[3], 255, "{}", spec.name);
        let v = view(&spec, size);
        let beyond = v.polar_px(30.0, v.dial_radius_px + 1.5);
        assert_eq!(alpha(&img, beyond), 0, "{}", spec.name);
    }
}

#[test]
fn housing_is_a_ring_or_a_flange_with_a_window() {
    let mut spec = builtin("paper-type2").unwrap();
    let size = 128;
    let v = view(&spec, size);
    let bezel_px = spec.housing.bezel_width_mm * v.px_per_mm;
    let mid_rim = v.polar_px(200.0, v.dial_radius_px + bezel_px / 2.0);
    let img = render_housing(&spec, size).unwrap();
    assert_eq!(img.get_pixel(0, 0)[3], 0);
    assert_eq!(img.get_pixel(size / 2, size / 2)[3], 0);
    assert_eq!(alpha(&img, v.polar_px(45.0, v.dial_radius_px - 2.0)), 0);
    assert_eq!(alpha(&img, mid_rim), 255);
    spec.housing.shape = HousingShape::Square;
    let img = render_housing(&spec, size).unwrap();
    assert_eq!(img.get_pixel(size / 2, size / 2)[3], 0);
    assert_eq!(img.get_pixel(4, 4)[3], 255);
    assert_eq!(alpha(&img, mid_rim), 255);
}

#[test]
fn face_and_colour_template_differ_only_by_the_pointer() {
    let spec = builtin("paper-type1").unwrap();
    let size = 384;
    let face = render_face(&spec, 0.5, size).unwrap();
    let template = render_template(&spec, TemplateKind::Color, size).unwrap();
    assert_eq!(face.get_pixel(0, 0), template.get_pixel(0, 0));
    assert_ne!(face, template);
    // The pointer at 0.5 mA points straight up: above the pivot the face is dark.
    let v = view(&spec, size);
    let on_pointer = v.polar_px(0.0, 25.0 * v.px_per_mm);
    let dark = around(&face, on_pointer)
        .iter()
        .map(|p| p[0])
        .min()
        .unwrap();
    let light = around(&template, on_pointer)
        .iter()
        .map(|p| p[0])
        .min()
        .unwrap();
    assert!(dark < 80 && light > 200, "{dark} {light}");
    // The shadow darkens the dial down-right of the pointer, not up-left.
    let below_right = v.px_from_mm(1.5, -25.0);
    let above_left = v.px_from_mm(-1.5, -25.0);
    let lum = |img: &RgbaImage, p: [f64; 2]| img.get_pixel(p[0] as u32, p[1] as u32)[0];
    assert!(lum(&face, below_right) < lum(&template, below_right));
    assert_eq!(lum(&face, above_left), lum(&template, above_left));
}

#[test]
fn sizes_outside_the_limits_are_refused() {
    let spec = builtin("psi-200").unwrap();
    for size in [0, 15, 4097] {
        let bad = |r: Result<RgbaImage, GaugeError>| match r {
            Err(GaugeError::BadSize { size_px, .. }) => size_px == size,
            _ => false,
        };
        assert!(bad(render_dial(&spec, size)));
        assert!(bad(render_pointer(&spec, 10.0, size)));
        assert!(bad(render_pointer_at_angle(&spec, 10.0, size)));
        assert!(bad(render_housing(&spec, size)));
        assert!(bad(render_face(&spec, 10.0, size)));
        assert!(bad(render_template(&spec, TemplateKind::Color, size)));
    }
    assert!(render_face(&spec, 10.0, MIN_SIZE_PX).is_ok());
}

#[test]
fn values_off_the_scale_are_refused() {
    let spec = builtin("paper-type3").unwrap();
    for value in [-0.01, 10.01, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            render_pointer(&spec, value, 32),
            Err(GaugeError::ValueOutOfScale { .. })
        ));
        assert!(matches!(
            render_face(&spec, value, 32),
            Err(GaugeError::ValueOutOfScale { .. })
        ));
    }
    assert!(matches!(
        render_pointer_at_angle(&spec, f64::NAN, 32),
        Err(GaugeError::Invalid { .. })
    ));
}

#[test]
fn a_wrapping_scale_renders_its_whole_range() {
    let spec = builtin("water-meter-dial").unwrap();
    let at_min = render_pointer(&spec, 0.0, 64).unwrap();
    let at_max = render_pointer(&spec, 10.0, 64).unwrap();
    let differing = at_min
        .pixels()
        .zip(at_max.pixels())
        .filter(|(a, b)| a[3].abs_diff(b[3]) > 2)
        .count();
    assert_eq!(differing, 0);
    assert!(render_face(&spec, 9.99, 64).is_ok());
}

#[test]
fn styles_and_bands_draw() {
    let mut spec = builtin("paper-type2").unwrap();
    spec.face.bands = vec![ColorBand {
        from: 4.0,
        to: 5.0,
        color: Color([220, 20, 20]),
    }];
    let size = 256;
    let v = view(&spec, size);
    let r_out = spec.face.scale_radius * v.dial_radius_px;
    // Between two minor ticks, inside the band strip.
    let angle = spec.angle_from_value(4.5).unwrap() + 2.0;
    let in_band = v.polar_px(angle, r_out - 0.5 * spec.face.minor_tick_mm * v.px_per_mm);
    let img = render_dial(&spec, size).unwrap();
    let px = img.get_pixel(in_band[0] as u32, in_band[1] as u32);
    assert!(px[0] > 150 && px[1] < 90, "{px:?}");
    for style in [TickStyle::Dots, TickStyle::Wedges] {
        spec.face.tick_style = style;
        let lines = render_template(&spec, TemplateKind::ScaleLines, size).unwrap();
        let major = v.polar_px(
            spec.angle_from_value(2.0).unwrap(),
            r_out - 0.5 * spec.face.major_tick_mm * v.px_per_mm,
        );
        let darkest = around(&lines, major).iter().map(|p| p[0]).min().unwrap();
        assert!(darkest < 60, "{style:?}");
    }
}

#[test]
fn a_second_scale_prints_on_the_face_but_not_among_the_scale_lines() {
    let spec = builtin("psi-200").unwrap();
    let second = spec.face.second_scale.clone().unwrap();
    let size = 400;
    let v = view(&spec, size);
    // Middle of the 6 kg/cm² major tick.
    let angle = spec.angle_from_value(second.main_value(6.0)).unwrap();
    let tick = v.polar_px(
        angle,
        (second.radius * v.dial_radius_px) - 0.5 * second.tick_mm * v.px_per_mm,
    );
    let dial = render_dial(&spec, size).unwrap();
    let darkest = around(&dial, tick).iter().map(|p| p[0]).min().unwrap();
    assert!(darkest < 80, "second-scale tick missing: {darkest}");
    let mut plain = spec.clone();
    plain.face.second_scale = None;
    let without = render_dial(&plain, size).unwrap();
    let darkest = around(&without, tick).iter().map(|p| p[0]).min().unwrap();
    assert!(darkest > 200, "something else printed there: {darkest}");
    // The scale-line template holds the main scale alone.
    let lines = render_template(&spec, TemplateKind::ScaleLines, size).unwrap();
    let plain_lines = render_template(&plain, TemplateKind::ScaleLines, size).unwrap();
    assert_eq!(lines, plain_lines);
}

/// Writes every built-in's pictures to `$GAUGEBOT_FACE_PREVIEW_DIR` (default /tmp) for a
/// look: `cargo test -p gaugebot-gauge write_previews -- --ignored`.
#[test]
#[ignore = "writes PNG files for a visual check"]
fn write_previews() {
    let dir = std::env::var("GAUGEBOT_FACE_PREVIEW_DIR").unwrap_or_else(|_| "/tmp".into());
    for spec in builtins() {
        let value = spec.scale.min + 0.62 * (spec.scale.max - spec.scale.min);
        let n = &spec.name;
        let save = |img: RgbaImage, what: &str| {
            img.save(format!("{dir}/face-{n}-{what}.png")).unwrap();
        };
        save(render_face(&spec, value, 512).unwrap(), "face");
        save(render_dial(&spec, 512).unwrap(), "dial");
        save(render_pointer(&spec, value, 512).unwrap(), "pointer");
        save(render_housing(&spec, 512).unwrap(), "housing");
        save(
            render_template(&spec, TemplateKind::Color, 512).unwrap(),
            "template-color",
        );
        save(
            render_template(&spec, TemplateKind::ScaleLines, 512).unwrap(),
            "template-lines",
        );
        // The top of the scale, four times enlarged, to judge edges and text.
        let face = render_face(&spec, value, 512).unwrap();
        let crop = image::imageops::crop_imm(&face, 176, 40, 160, 120).to_image();
        let zoom = image::imageops::resize(&crop, 640, 480, image::imageops::FilterType::Nearest);
        save(zoom, "zoom");
    }
    let started = std::time::Instant::now();
    let big = render_face(&builtin("psi-200").unwrap(), 150.0, MAX_SIZE_PX).unwrap();
    println!("{MAX_SIZE_PX} px face in {:?}", started.elapsed());
    drop(big);
    // Styles no built-in uses.
    let mut spec = builtin("paper-type2").unwrap();
    spec.housing.shape = HousingShape::Square;
    spec.housing.color = Color([90, 92, 98]);
    spec.pointer.shape = PointerShape::Arrow;
    spec.face.tick_style = TickStyle::Wedges;
    spec.face.bands = vec![ColorBand {
        from: 4.0,
        to: 5.0,
        color: Color([220, 40, 30]),
    }];
    spec.face.font = crate::spec::FontFamily::Serif;
    render_face(&spec, 3.3, 512)
        .unwrap()
        .save(format!("{dir}/face-variant-a.png"))
        .unwrap();
    let mut spec = builtin("psi-200").unwrap();
    spec.pointer.shape = PointerShape::Bar;
    spec.face.tick_style = TickStyle::Dots;
    spec.face.font = crate::spec::FontFamily::Condensed;
    spec.face.bands = vec![ColorBand {
        from: 0.0,
        to: 60.0,
        color: Color([40, 170, 60]),
    }];
    render_face(&spec, 150.0, 512)
        .unwrap()
        .save(format!("{dir}/face-variant-b.png"))
        .unwrap();
}
