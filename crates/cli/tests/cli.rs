//! End-to-end tests that drive the `gaugebot` binary as a user would.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly on bad fixtures

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn gaugebot(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gaugebot"))
        .args(args)
        .output()
        .expect("the gaugebot binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A fresh scratch folder for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("gaugebot-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Fails loudly if the process panicked instead of reporting an error.
fn assert_clean_failure(o: &Output) {
    assert!(
        !o.status.success(),
        "expected failure, stdout: {}",
        stdout(o)
    );
    assert_eq!(o.status.code(), Some(1), "stderr: {}", stderr(o));
    assert!(!stderr(o).contains("panicked"), "panicked: {}", stderr(o));
    assert!(stderr(o).starts_with("error: "), "stderr: {}", stderr(o));
}

#[test]
fn gauges_lists_every_builtin_in_table_and_json() {
    let o = gaugebot(&["gauges"]);
    assert!(o.status.success());
    for name in [
        "paper-type1",
        "paper-type2",
        "paper-type3",
        "water-meter-dial",
        "psi-200",
    ] {
        assert!(stdout(&o).contains(name), "{}", stdout(&o));
    }
    let o = gaugebot(&["gauges", "--json"]);
    let lines: Vec<serde_json::Value> = stdout(&o)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 5);
    let t1 = lines.iter().find(|v| v["name"] == "paper-type1").unwrap();
    assert_eq!(t1["unit"], "mA");
    assert_eq!(t1["minor_division"], 0.02);
    assert_eq!(t1["max"], 1.0);
}

#[test]
fn exported_specs_load_back_with_spec() {
    let dir = scratch("export");
    assert!(gaugebot(&["gauges", "--export", s(&dir)]).status.success());
    let spec = dir.join("psi-200.toml");
    let out = dir.join("face.png");
    let o = gaugebot(&[
        "render",
        "face",
        "--spec",
        s(&spec),
        "--value",
        "30",
        "--out",
        s(&out),
        "--size",
        "128",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(image::open(&out).unwrap().width(), 128);
}

#[test]
fn unknown_gauge_lists_the_known_ones() {
    let dir = scratch("unknown");
    let o = gaugebot(&[
        "render",
        "face",
        "--gauge",
        "nope",
        "--value",
        "1",
        "--out",
        s(&dir.join("x.png")),
    ]);
    assert_clean_failure(&o);
    assert!(
        stderr(&o).contains("paper-type1") && stderr(&o).contains("psi-200"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn bad_spec_file_names_the_field() {
    let dir = scratch("badspec");
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../gauge/specs/paper-type2.toml"
    ))
    .unwrap();
    let spec = dir.join("bad.toml");
    std::fs::write(&spec, text.replace("max = 5.0", "max = -5.0")).unwrap();
    let o = gaugebot(&[
        "render",
        "face",
        "--spec",
        s(&spec),
        "--value",
        "1",
        "--out",
        s(&dir.join("x.png")),
    ]);
    assert_clean_failure(&o);
    assert!(
        stderr(&o).contains("scale.max must exceed scale.min"),
        "{}",
        stderr(&o)
    );
    std::fs::write(
        &spec,
        text.replace("[pointer]", "[pointer]\nwidht_mm = 2.0"),
    )
    .unwrap();
    let o = gaugebot(&[
        "render",
        "face",
        "--spec",
        s(&spec),
        "--value",
        "1",
        "--out",
        s(&dir.join("x.png")),
    ]);
    assert_clean_failure(&o);
    assert!(stderr(&o).contains("widht_mm"), "{}", stderr(&o));
}

#[test]
fn value_outside_the_scale_is_an_error() {
    let dir = scratch("range");
    let o = gaugebot(&[
        "render",
        "face",
        "--gauge",
        "paper-type1",
        "--value",
        "1.5",
        "--out",
        s(&dir.join("x.png")),
    ]);
    assert_clean_failure(&o);
    assert!(stderr(&o).contains("outside the scale"), "{}", stderr(&o));
    let o = gaugebot(&[
        "render",
        "scene",
        "--gauge",
        "paper-type1",
        "--value",
        "-0.1",
        "--out",
        s(&dir.join("y.png")),
    ]);
    assert_clean_failure(&o);
}

#[test]
fn unwritable_output_is_an_error_not_a_panic() {
    let o = gaugebot(&[
        "render",
        "face",
        "--gauge",
        "paper-type1",
        "--value",
        "0.5",
        "--out",
        "/nonexistent-dir/x.png",
    ]);
    assert_clean_failure(&o);
    assert!(
        stderr(&o).contains("/nonexistent-dir/x.png"),
        "{}",
        stderr(&o)
    );
    let o = gaugebot(&[
        "render",
        "scene",
        "--seed",
        "1",
        "--width",
        "64",
        "--height",
        "36",
        "--out",
        "/nonexistent-dir/x.png",
    ]);
    assert_clean_failure(&o);
}

#[test]
fn face_renders_are_byte_identical_and_templates_differ() {
    let dir = scratch("faces");
    let a = dir.join("a.png");
    let b = dir.join("b.png");
    for p in [&a, &b] {
        let o = gaugebot(&[
            "render",
            "face",
            "--gauge",
            "paper-type3",
            "--value",
            "4.2",
            "--out",
            s(p),
            "--size",
            "256",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let lines = dir.join("lines.png");
    let o = gaugebot(&[
        "render",
        "face",
        "--gauge",
        "paper-type3",
        "--template",
        "scale-lines",
        "--out",
        s(&lines),
        "--size",
        "256",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_ne!(std::fs::read(&a).unwrap(), std::fs::read(&lines).unwrap());
}

#[test]
fn render_scene_writes_image_and_truth() {
    let dir = scratch("scene");
    let out = dir.join("s.png");
    let truth = dir.join("s.json");
    let o = gaugebot(&[
        "render",
        "scene",
        "--seed",
        "11",
        "--gauge",
        "paper-type2",
        "--value",
        "2.5",
        "--view",
        "zoomed",
        "--width",
        "192",
        "--height",
        "108",
        "--out",
        s(&out),
        "--truth",
        s(&truth),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = image::open(&out).unwrap();
    assert_eq!((img.width(), img.height()), (192, 108));
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&truth).unwrap()).unwrap();
    let g = &t["gauges"][0];
    assert_eq!(g["gauge_type"], "paper-type2");
    assert_eq!(g["value"], 2.5);
    for key in [
        "bbox_px",
        "center_px",
        "visible_fraction",
        "image_from_face",
    ] {
        assert!(!g[key].is_null(), "missing {key}");
    }
    assert!(!t["camera"]["pan_deg"].is_null());
}

#[test]
fn explicit_pose_is_used() {
    let dir = scratch("pose");
    let truth = dir.join("t.json");
    let o = gaugebot(&[
        "render",
        "scene",
        "--seed",
        "2",
        "--pan-deg",
        "3.5",
        "--tilt-deg",
        "-2",
        "--zoom",
        "4",
        "--width",
        "96",
        "--height",
        "54",
        "--out",
        s(&dir.join("p.png")),
        "--truth",
        s(&truth),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&truth).unwrap()).unwrap();
    assert!((t["camera"]["pan_deg"].as_f64().unwrap() - 3.5).abs() < 1e-9);
    assert!((t["camera"]["tilt_deg"].as_f64().unwrap() + 2.0).abs() < 1e-9);
    assert_eq!(t["camera"]["zoom"], 4.0);
}

#[test]
fn dataset_writes_images_and_labels() {
    let dir = scratch("dataset").join("set");
    let o = gaugebot(&[
        "dataset",
        "--task",
        "read",
        "--count",
        "3",
        "--seed",
        "5",
        "--out",
        s(&dir),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let labels = std::fs::read_to_string(dir.join("labels.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = labels
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    for line in &lines {
        let file = line["file"].as_str().unwrap();
        let img = image::open(dir.join(file)).unwrap();
        assert_eq!((img.width(), img.height()), (768, 432));
        let g = &line["gauges"][0];
        for key in [
            "gauge_type",
            "bbox_px",
            "center_px",
            "value",
            "visible_fraction",
            "image_from_face",
        ] {
            assert!(!g[key].is_null(), "missing {key} in {line}");
        }
    }
    // A second run into the same folder is refused rather than mixing two datasets.
    let o = gaugebot(&[
        "dataset",
        "--task",
        "read",
        "--count",
        "1",
        "--out",
        s(&dir),
        "--quiet",
    ]);
    assert_clean_failure(&o);
    assert!(stderr(&o).contains("--overwrite"), "{}", stderr(&o));
    // Round decoys are for detection frames; a read set refuses them before writing.
    let other = dir.with_file_name("decoys");
    let o = gaugebot(&[
        "dataset",
        "--task",
        "read",
        "--count",
        "1",
        "--round-decoys",
        "3",
        "--out",
        s(&other),
        "--quiet",
    ]);
    assert_clean_failure(&o);
    assert!(stderr(&o).contains("--round-decoys"), "{}", stderr(&o));
    assert!(!other.join("labels.jsonl").exists());
}

#[test]
fn read_batch_goes_on_past_bad_files() {
    let dir = scratch("readbatch");
    let good = dir.join("good.png");
    let o = gaugebot(&[
        "render",
        "scene",
        "--seed",
        "3",
        "--gauge",
        "paper-type3",
        "--value",
        "6.4",
        "--view",
        "zoomed",
        "--lighting",
        "indoor",
        "--out",
        s(&good),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let empty = dir.join("empty.jpg");
    std::fs::write(&empty, b"").unwrap();
    let text = dir.join("notes.jpg");
    std::fs::write(&text, b"this is not an image").unwrap();
    let jpeg = dir.join("whole.jpg");
    image::open(&good).unwrap().to_rgb8().save(&jpeg).unwrap();
    let bytes = std::fs::read(&jpeg).unwrap();
    let truncated = dir.join("truncated.jpg");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let missing = dir.join("missing.png");
    let annotated = dir.join("annotated");
    let o = gaugebot(&[
        "read",
        s(&empty),
        s(&good),
        s(&text),
        s(&truncated),
        s(&missing),
        "--gauge",
        "paper-type3",
        "--json",
        "--annotate",
        s(&annotated),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let lines: Vec<serde_json::Value> = stdout(&o)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 5, "{}", stdout(&o));
    for key in [
        "file",
        "status",
        "value",
        "unit",
        "uncertainty",
        "reason",
        "pointer_angle_deg",
        "center_px",
        "timings_ms",
    ] {
        assert!(lines[1].get(key).is_some(), "missing {key}: {}", lines[1]);
    }
    assert!(lines[1]["timings_ms"]["total"].as_f64().unwrap() > 0.0);
    let reason = |i: usize| lines[i]["reason"].as_str().unwrap_or("").to_string();
    assert_eq!(lines[0]["status"], "unread");
    assert!(reason(0).contains("empty"), "{}", reason(0));
    assert_eq!(lines[2]["status"], "unread");
    assert!(reason(2).contains("not an image"), "{}", reason(2));
    assert_eq!(lines[3]["status"], "unread");
    assert!(reason(3).contains("truncated"), "{}", reason(3));
    assert_eq!(lines[4]["status"], "unread");
    assert!(reason(4).contains("cannot read"), "{}", reason(4));
    // The good image is read, and read right, or honestly not ok.
    if lines[1]["status"] == "ok" {
        let v = lines[1]["value"].as_f64().unwrap();
        assert!((v - 6.4).abs() < 0.2, "read {v} for 6.4");
    }
    assert!(annotated.join("good.annotated.png").exists());
}

#[test]
fn detect_finds_the_gauge_and_goes_on_past_bad_files() {
    let dir = scratch("detectbatch");
    let good = dir.join("wide.png");
    let o = gaugebot(&[
        "render",
        "scene",
        "--seed",
        "11",
        "--gauge",
        "paper-type2",
        "--view",
        "wide",
        "--lighting",
        "indoor",
        "--out",
        s(&good),
        "--truth",
        s(&dir.join("truth.json")),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    let expected: Vec<f64> = truth["gauges"][0]["bbox_px"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let empty = dir.join("empty.jpg");
    std::fs::write(&empty, b"").unwrap();
    let text = dir.join("notes.png");
    std::fs::write(&text, b"this is not an image").unwrap();
    let annotated = dir.join("annotated");
    let o = gaugebot(&[
        "detect",
        s(&empty),
        s(&good),
        s(&text),
        s(&dir.join("missing.jpg")),
        "--json",
        "--annotate",
        s(&annotated),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let lines: Vec<serde_json::Value> = stdout(&o)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4, "{}", stdout(&o));
    for i in [0, 2, 3] {
        assert!(lines[i]["error"].is_string(), "{}", lines[i]);
        assert_eq!(lines[i]["detections"].as_array().unwrap().len(), 0);
    }
    let found = lines[1]["detections"].as_array().unwrap();
    assert!(lines[1]["time_ms"].as_f64().unwrap() > 0.0);
    let best = &found
        .first()
        .unwrap_or_else(|| panic!("no gauge found: {}", lines[1]));
    for key in ["bbox_px", "score", "gauge_type"] {
        assert!(!best[key].is_null(), "missing {key}: {best}");
    }
    assert!(best["score"].as_f64().unwrap() >= 0.5);
    let got: Vec<f64> = best["bbox_px"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let inter_w =
        ((got[0] + got[2]).min(expected[0] + expected[2]) - got[0].max(expected[0])).max(0.0);
    let inter_h =
        ((got[1] + got[3]).min(expected[1] + expected[3]) - got[1].max(expected[1])).max(0.0);
    let inter = inter_w * inter_h;
    let iou = inter / (got[2] * got[3] + expected[2] * expected[3] - inter);
    assert!(
        iou >= 0.5,
        "box {got:?} vs truth {expected:?}: IoU {iou:.2}"
    );
    assert!(annotated.join("wide.detections.png").exists());
    // A bad threshold is refused up front.
    let o = gaugebot(&["detect", s(&good), "--threshold", "1.5"]);
    assert_clean_failure(&o);
    // So is an input side the network cannot take.
    let o = gaugebot(&["detect", s(&good), "--input", "20"]);
    assert_clean_failure(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--input"));
    // And a nesting share that is not one.
    let o = gaugebot(&["detect", s(&good), "--max-inside", "2"]);
    assert_clean_failure(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--max-inside"));
    // Nor an overlap of none, more than all, or not a number.
    for iou in ["0", "1.5", "nan"] {
        let flag = format!("--nms-iou={iou}");
        let o = gaugebot(&["detect", s(&good), &flag]);
        assert_clean_failure(&o);
        assert!(
            String::from_utf8_lossy(&o.stderr).contains("--nms-iou"),
            "{iou}"
        );
    }
}

#[test]
fn train_detector_refuses_a_bad_hard_negative_gain_before_any_work() {
    let dir = scratch("bad-gain");
    let out = dir.join("w.gbdw");
    for gain in ["-1", "nan", "inf"] {
        let flag = format!("--hard-negative-gain={gain}");
        let o = gaugebot(&["train-detector", "--data", s(&dir), "--out", s(&out), &flag]);
        assert_clean_failure(&o);
        assert!(
            stderr(&o).contains("--hard-negative-gain"),
            "{}",
            stderr(&o)
        );
        assert!(!out.exists(), "nothing is written for gain {gain}");
    }
}

#[test]
fn saved_unseen_design_views_read_back_as_they_were_scored() {
    let dir = scratch("bench-views");
    let views = dir.join("views");
    let bench = |extra: &[&str]| {
        let mut args = vec![
            "bench",
            "read",
            "--sim-only",
            "--gauge",
            "unseen-designs",
            "--count",
            "1",
            "--json",
            "--quiet",
        ];
        args.extend_from_slice(extra);
        let o = gaugebot(&args);
        assert!(o.status.success(), "stderr: {}", stderr(&o));
        serde_json::from_str::<serde_json::Value>(&stdout(&o)).expect("a JSON report")
    };
    let rendered = bench(&["--save-unseen", s(&views)]);
    let saved = std::fs::read_dir(&views).unwrap().count();
    assert_eq!(saved % 3, 0, "each view with its spec and truth");
    assert!(saved >= 3, "at least one view saved");
    let reread = bench(&["--views", s(&views)]);
    let cells = |r: &serde_json::Value| -> Vec<(String, u64, String)> {
        r["sim"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| {
                (
                    c["condition"].as_str().unwrap().to_string(),
                    c["images"].as_u64().unwrap(),
                    // The error to the digits printed: the same views read the same.
                    format!("{:.6}", c["mean_err_div"].as_f64().unwrap_or(f64::NAN)),
                )
            })
            .collect()
    };
    assert_eq!(cells(&rendered), cells(&reread));
    assert_eq!(
        cells(&reread).len(),
        saved / 3,
        "one cell per family, one view each"
    );
    // A folder without saved views is an error, not an empty table.
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let o = gaugebot(&["bench", "read", "--views", s(&empty), "--quiet"]);
    assert_clean_failure(&o);
    assert!(
        stderr(&o).contains("no saved views"),
        "stderr: {}",
        stderr(&o)
    );
}
