//! A real ONNX Runtime session on a small YOLOv8-layout model that
//! `scripts/crosscheck/make_yolo_onnx.py` builds with the `onnx` package: its
//! correct detections are known, so letterboxing, decoding and NMS are
//! checked end to end.
//!
//! Needs `CORRIDOR_PYTHON` (with `onnx`) and `ORT_DYLIB_PATH` (the
//! `onnxruntime` wheel's library); `scripts/test` sets both. In CI a missing
//! one fails the test; elsewhere the test is skipped with a note.

use std::path::{Path, PathBuf};
use std::process::Command;

use corridor_edge_agent::detector::{Detector, DetectorBench, Image, OnnxYolo, YoloConfig};
use corridor_perception::camera_fusion::BoxKind;

fn tools() -> Option<(PathBuf, PathBuf)> {
    let python = std::env::var_os("CORRIDOR_PYTHON").map(PathBuf::from);
    let ort = std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from);
    match (python, ort) {
        (Some(p), Some(o)) => Some((p, o)),
        _ => {
            assert!(
                std::env::var_os("CI").is_none(),
                "CI must run the ONNX test: use scripts/test (sets CORRIDOR_PYTHON and ORT_DYLIB_PATH)"
            );
            eprintln!("CORRIDOR_PYTHON or ORT_DYLIB_PATH not set: ONNX test skipped");
            None
        }
    }
}

fn make_model(python: &Path, dir: &Path) -> PathBuf {
    make_model_sized(python, dir, 64)
}

fn make_model_sized(python: &Path, dir: &Path, size: u32) -> PathBuf {
    let model = dir.join(format!("test-yolo-{size}.onnx"));
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/crosscheck/make_yolo_onnx.py");
    let out = Command::new(python)
        .arg(script)
        .arg(&model)
        .args(["--size", &size.to_string()])
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    model
}

fn paint(
    img: &mut Image,
    x: std::ops::Range<usize>,
    y: std::ops::Range<usize>,
    channel: usize,
    value: u8,
) {
    for yy in y {
        for xx in x.clone() {
            img.rgb[(yy * img.width as usize + xx) * 3 + channel] = value;
        }
    }
}

#[test]
fn onnx_runtime_session_finds_the_known_boxes() {
    let Some((python, ort)) = tools() else { return };
    let dir = tempfile::tempdir().unwrap();
    let model = make_model(&python, dir.path());
    let mut det = OnnxYolo::load(Some(&ort), &model, YoloConfig::default()).expect("session");
    assert_eq!(det.input_size(), (64, 64));

    // 128 × 96 image → letterboxed at scale 0.5 with 8 px bars top and bottom.
    let mut img = Image::new(128, 96);
    // A person: red block filling one 8 × 8 cell of the network input.
    paint(&mut img, 80..96, 32..48, 0, 255);
    // A bed: blue, one full cell and a dimmer neighbour whose box overlaps
    // (IoU 0.5) and must be suppressed.
    paint(&mut img, 16..32, 64..80, 2, 255);
    paint(&mut img, 32..48, 64..80, 2, 230);
    let found = det.detect(&img).expect("inference");
    assert_eq!(found.len(), 2, "{found:#?}");
    let person = found
        .iter()
        .find(|d| d.kind == BoxKind::Person)
        .expect("a person");
    let bed = found
        .iter()
        .find(|d| d.kind == BoxKind::Bed)
        .expect("a bed");
    let close = |a: f64, b: f64| (a - b).abs() < 1e-3;
    assert!(close(person.score, 1.0));
    let b = person.bbox;
    assert!(
        close(b.x_min, 64.0)
            && close(b.y_min, 16.0)
            && close(b.x_max, 112.0)
            && close(b.y_max, 64.0),
        "{b:?}"
    );
    let b = bed.bbox;
    assert!(
        close(b.x_min, 0.0) && close(b.y_min, 48.0) && close(b.x_max, 48.0) && close(b.y_max, 96.0),
        "{b:?}"
    );

    // An empty image: nothing (the grey letterbox bars score 0 too).
    assert!(det.detect(&Image::new(128, 96)).unwrap().is_empty());
    // A class mapped to nothing is dropped.
    det.config.classes = vec![None, Some(BoxKind::Foot), Some(BoxKind::Bed)];
    let found = det.detect(&img).unwrap();
    assert_eq!(
        found.iter().map(|d| d.kind).collect::<Vec<_>>(),
        [BoxKind::Bed]
    );
}

#[test]
fn a_model_that_is_not_an_image_detector_is_refused() {
    let Some((_, ort)) = tools() else { return };
    let dir = tempfile::tempdir().unwrap();
    let bogus = dir.path().join("bogus.onnx");
    std::fs::write(&bogus, b"not a model").unwrap();
    let err = OnnxYolo::load(Some(&ort), &bogus, YoloConfig::default()).unwrap_err();
    assert!(err.to_string().contains("bogus.onnx"), "{err}");
}

#[test]
fn the_timing_harness_runs_real_detections() {
    let Some((python, ort)) = tools() else { return };
    let dir = tempfile::tempdir().unwrap();
    let model = make_model(&python, dir.path());
    let mut det = OnnxYolo::load(Some(&ort), &model, YoloConfig::default()).expect("session");
    let mut img = Image::new(128, 96);
    paint(&mut img, 80..96, 32..48, 0, 255);
    let mut seen = 0;
    let b = DetectorBench::measure(&mut det, &img, 5, |k| seen = k).unwrap();
    assert_eq!((b.runs, seen, b.detections), (5, 5, 1));
    assert!(b.total_ms[0] >= b.inference_ms[0] && b.total_ms[1] >= b.total_ms[0]);
    assert!(b.render().contains("decode+nms"));
}

#[test]
fn the_simulated_cameras_images_go_through_onnx_runtime() {
    use corridor_edge_agent::config::SimSource as SimSourceConfig;
    use corridor_edge_agent::source::SimSource;
    use corridor_sim::detector::IMAGE_PERSON_RGB;
    let Some((python, ort)) = tools() else { return };
    let dir = tempfile::tempdir().unwrap();
    let model = make_model_sized(&python, dir.path(), 640);
    let mut det = OnnxYolo::load(Some(&ort), &model, YoloConfig::default()).expect("session");
    let source = SimSource::new(&SimSourceConfig::default(), "node-a", 10.0, 0).unwrap();
    let frame = source.capture(30, source.epoch_unix_ns() + 3_000_000_000);
    let images = source.camera_images(&frame);
    assert_eq!(images.len(), frame.cameras.len());
    let mut people = 0;
    for img in &images {
        for d in det.detect(img).unwrap() {
            if d.kind != BoxKind::Person {
                continue;
            }
            people += 1;
            // the box is centred on person-coloured pixels
            let (cx, cy) = (
                (d.bbox.x_min + d.bbox.x_max) / 2.0,
                (d.bbox.y_min + d.bbox.y_max) / 2.0,
            );
            let (mut red, mut all) = (0, 0);
            for y in (cy as i64 - 6).max(0)..(cy as i64 + 6).min(i64::from(img.height)) {
                for x in (cx as i64 - 6).max(0)..(cx as i64 + 6).min(i64::from(img.width)) {
                    let i = (y as usize * img.width as usize + x as usize) * 3;
                    all += 1;
                    red += usize::from(img.rgb[i..i + 3] == IMAGE_PERSON_RGB);
                }
            }
            assert!(red * 2 >= all, "{d:?}: {red}/{all} person pixels");
        }
    }
    assert!(people >= 2, "people seen by node-a's cameras: {people}");
}
