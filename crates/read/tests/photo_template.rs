//! A user's own front-view photo as the template: the reader works as with a drawn one.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly on bad fixtures

use gaugebot_gauge::GaugeSpec;
use gaugebot_gauge::face::render_face;
use gaugebot_gauge::spec::Template;
use gaugebot_read::{ReadOptions, Reader, Status};
use gaugebot_sim::{
    GaugeChoice, LightingScene, Occlusion, RenderOptions, SceneRequest, View, render_frame,
};

#[test]
fn a_front_view_photo_serves_as_template() {
    let dir = std::env::temp_dir().join(format!("gaugebot-photo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut spec = gaugebot_gauge::builtin("paper-type2").unwrap();
    // The "photo": a front view taken at some other value, 600 px, pivot at its centre,
    // with a grey background as a real photo would have.
    let size = 600;
    let face = render_face(&spec, 4.0, size).unwrap();
    let photo = image::RgbImage::from_fn(size, size, |x, y| {
        let p = face.get_pixel(x, y);
        let a = p[3] as f32 / 255.0;
        image::Rgb([0, 1, 2].map(|i| (p[i] as f32 * a + 120.0 * (1.0 - a)) as u8))
    });
    let photo_path = dir.join("front.png");
    photo.save(&photo_path).unwrap();
    let frame = spec.face_frame(size);
    spec.template = Template::Photo {
        path: "front.png".into(),
        pivot_px: [size as f64 / 2.0, size as f64 / 2.0],
        dial_radius_px: frame.dial_radius_px(&spec),
    };
    let spec_path = dir.join("mine.toml");
    std::fs::write(&spec_path, spec.to_toml_string()).unwrap();
    let spec = GaugeSpec::from_file(&spec_path).unwrap();
    let reader = Reader::new(spec.clone(), ReadOptions::default()).unwrap();
    let mut read_ok = 0;
    for seed in 40..46 {
        let request = SceneRequest {
            gauge: GaugeChoice::Spec(Box::new(gaugebot_gauge::builtin("paper-type2").unwrap())),
            view: View::Zoomed,
            lighting: Some(LightingScene::Indoor),
            occlusion: Some(Occlusion::None),
            distance_m: Some(2.5),
            ..SceneRequest::default()
        };
        let f = render_frame(seed, &request, &RenderOptions::default()).unwrap();
        let r = reader.read(&f.image);
        if r.status == Status::Ok {
            let e = (r.value.unwrap() - f.truth.gauges[0].value).abs() / spec.scale.minor_division;
            assert!(
                e < 0.5,
                "seed {seed}: error {e:.2} divisions with status ok"
            );
            read_ok += 1;
        }
    }
    assert!(read_ok >= 4, "only {read_ok} of 6 read ok");
}

/// The real psi-200 gauge read with a spec whose template is the first of its two photos:
/// the second photo (about 30 psi by eye; its needle crosses the inner scale near
/// 2 kg/cm², 28.4 psi) reads close to that with status ok, where the drawn template finds
/// too few feature matches on the real face.
#[test]
fn a_real_photo_template_reads_another_photo_of_the_same_gauge() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../testdata/real/intel-psi-gauge");
    let spec = GaugeSpec::from_file(&dir.join("psi-200-photo.toml")).unwrap();
    let reader = Reader::new(spec, ReadOptions::default()).unwrap();
    let r = reader.read_file(&dir.join("images/gauge-2.jpg"));
    assert_eq!(r.status, Status::Ok, "{:?}", r.reason);
    let value = r.value.unwrap();
    assert!((27.0..=32.0).contains(&value), "read {value:.1} psi");
    let inliers = r.evidence.homography_inliers.unwrap();
    assert!(inliers[1] >= 100, "only {} inliers", inliers[1]);
}
