//! 2D detection on a node's camera images.
//!
//! [`Detector`] is the one interface; [`OnnxYolo`] runs any YOLOv8-layout
//! ONNX model through ONNX Runtime (loaded at run time from
//! `ORT_DYLIB_PATH`, so nothing is downloaded at build time): letterbox
//! preprocessing, decoding of the `[1, 4 + nc, N]` head, class-wise NMS and
//! a mapping of the model's class indices to person / foot / bed / robot.
//! The simulator's detector model stands in for it by default
//! (`corridor_sim::detector`).

use std::path::{Path, PathBuf};

use corridor_perception::camera_fusion::{BoxKind, Detection, PixelBox};

/// An RGB image, 8 bits per channel, row-major, no padding.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Image {
    /// A black image.
    #[must_use]
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            rgb: vec![0; width as usize * height as usize * 3],
        }
    }
}

/// Why detection failed.
#[derive(Debug, thiserror::Error)]
pub enum DetectorError {
    #[error(
        "ONNX Runtime library not found: set ORT_DYLIB_PATH to libonnxruntime.so \
         (e.g. from `pip install onnxruntime`: site-packages/onnxruntime/capi/)"
    )]
    NoRuntime,
    #[error("ONNX Runtime: {0}")]
    Ort(String),
    #[error("model {path}: {reason}")]
    Model { path: PathBuf, reason: String },
    #[error("image: {0}")]
    Image(String),
}

impl From<ort::Error> for DetectorError {
    fn from(e: ort::Error) -> Self {
        Self::Ort(e.to_string())
    }
}

/// Anything that turns an image into boxes.
pub trait Detector {
    /// Detections in image pixels, best first.
    ///
    /// # Errors
    /// When the image or the inference is unusable.
    fn detect(&mut self, image: &Image) -> Result<Vec<Detection>, DetectorError>;
}

/// Decoding settings of a YOLOv8 head.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct YoloConfig {
    /// Keep boxes whose best class score is at least this (the paper: 0.4).
    pub confidence: f32,
    /// Class-wise non-maximum suppression IoU (the paper: 0.4).
    pub nms_iou: f32,
    /// What each model class index means; `None` = ignored.
    pub classes: Vec<Option<BoxKind>>,
    /// At most this many boxes per image.
    pub max_detections: usize,
    /// Letterbox padding value (Ultralytics uses 114).
    pub pad_value: u8,
}

impl Default for YoloConfig {
    /// The paper's custom model: person, foot, bed.
    fn default() -> Self {
        Self {
            confidence: 0.4,
            nms_iou: 0.4,
            classes: vec![
                Some(BoxKind::Person),
                Some(BoxKind::Foot),
                Some(BoxKind::Bed),
            ],
            max_detections: 300,
            pad_value: 114,
        }
    }
}

/// How an image was fitted into the network input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    pub scale: f32,
    pub pad_x: f32,
    pub pad_y: f32,
}

/// Resizes `image` (bilinear, aspect kept) into a `width × height` network
/// input padded with `pad`, as planar RGB floats in [0, 1] (NCHW, N = 1).
///
/// # Errors
/// For an empty image or a buffer of the wrong size.
pub fn letterbox(
    image: &Image,
    width: usize,
    height: usize,
    pad: u8,
) -> Result<(Vec<f32>, Letterbox), DetectorError> {
    let (iw, ih) = (image.width as usize, image.height as usize);
    if iw == 0 || ih == 0 || image.rgb.len() != iw * ih * 3 {
        return Err(DetectorError::Image(format!(
            "{iw}x{ih} image with {} bytes (need width*height*3 > 0)",
            image.rgb.len()
        )));
    }
    let scale = (width as f32 / iw as f32).min(height as f32 / ih as f32);
    let (nw, nh) = (
        (iw as f32 * scale).round() as usize,
        (ih as f32 * scale).round() as usize,
    );
    let (px, py) = ((width - nw) / 2, (height - nh) / 2);
    let mut out = vec![f32::from(pad) / 255.0; 3 * width * height];
    // Source columns and weights, once per image rather than once per row.
    let columns: Vec<(usize, usize, f32)> = (0..nw)
        .map(|x| {
            let sx = ((x as f32 + 0.5) / scale - 0.5).clamp(0.0, (iw - 1) as f32);
            let x0 = sx.floor() as usize;
            (3 * x0, 3 * (x0 + 1).min(iw - 1), sx - sx.floor())
        })
        .collect();
    let plane = width * height;
    let (r_plane, rest) = out.split_at_mut(plane);
    let (g_plane, b_plane) = rest.split_at_mut(plane);
    for y in 0..nh {
        let sy = ((y as f32 + 0.5) / scale - 0.5).clamp(0.0, (ih - 1) as f32);
        let (y0, fy) = (sy.floor() as usize, sy - sy.floor());
        let y1 = (y0 + 1).min(ih - 1);
        let row0 = &image.rgb[y0 * iw * 3..(y0 + 1) * iw * 3];
        let row1 = &image.rgb[y1 * iw * 3..(y1 + 1) * iw * 3];
        let at = (y + py) * width + px;
        let planes = [
            &mut r_plane[at..at + nw],
            &mut g_plane[at..at + nw],
            &mut b_plane[at..at + nw],
        ];
        for (c, dst) in planes.into_iter().enumerate() {
            for (d, &(a, b, fx)) in dst.iter_mut().zip(&columns) {
                let top = f32::from(row0[a + c]) * (1.0 - fx) + f32::from(row0[b + c]) * fx;
                let bottom = f32::from(row1[a + c]) * (1.0 - fx) + f32::from(row1[b + c]) * fx;
                *d = (top * (1.0 - fy) + bottom * fy) * (1.0 / 255.0);
            }
        }
    }
    Ok((
        out,
        Letterbox {
            scale,
            pad_x: px as f32,
            pad_y: py as f32,
        },
    ))
}

/// Decodes a YOLOv8 head `[1, 4 + nc, n]` (row-major) into boxes in the
/// original image, then applies class-wise NMS.
///
/// # Errors
/// When the shape is not `[1, 4 + nc, n]` with nc ≥ 1.
pub fn decode(
    output: &[f32],
    shape: &[i64],
    lb: Letterbox,
    image: &Image,
    cfg: &YoloConfig,
) -> Result<Vec<Detection>, DetectorError> {
    let bad = || {
        DetectorError::Ort(format!(
            "output shape {shape:?} is not [1, 4 + classes, boxes]"
        ))
    };
    let [1, rows, n] = *shape else {
        return Err(bad());
    };
    let (rows, n) = (
        usize::try_from(rows).map_err(|_| bad())?,
        usize::try_from(n).map_err(|_| bad())?,
    );
    if rows < 5 || output.len() != rows * n {
        return Err(bad());
    }
    let nc = rows - 4;
    let at = |r: usize, k: usize| output[r * n + k];
    let (w, h) = (image.width as f64, image.height as f64);
    let mut cands: Vec<(usize, Detection)> = Vec::new();
    for k in 0..n {
        let (mut best, mut class) = (f32::NEG_INFINITY, 0);
        for c in 0..nc {
            let s = at(4 + c, k);
            if s > best {
                best = s;
                class = c;
            }
        }
        if best.is_nan() || best < cfg.confidence {
            continue;
        }
        let Some(Some(kind)) = cfg.classes.get(class) else {
            continue;
        };
        let (cx, cy, bw, bh) = (at(0, k), at(1, k), at(2, k), at(3, k));
        if ![cx, cy, bw, bh].iter().all(|v| v.is_finite()) || bw <= 0.0 || bh <= 0.0 {
            continue;
        }
        let un = |v: f32, pad: f32| f64::from((v - pad) / lb.scale);
        let b = PixelBox {
            x_min: un(cx - bw / 2.0, lb.pad_x).clamp(0.0, w),
            y_min: un(cy - bh / 2.0, lb.pad_y).clamp(0.0, h),
            x_max: un(cx + bw / 2.0, lb.pad_x).clamp(0.0, w),
            y_max: un(cy + bh / 2.0, lb.pad_y).clamp(0.0, h),
        };
        if b.is_valid() {
            cands.push((
                class,
                Detection {
                    kind: *kind,
                    score: f64::from(best),
                    bbox: b,
                },
            ));
        }
    }
    Ok(nms(cands, f64::from(cfg.nms_iou), cfg.max_detections))
}

fn iou(a: &PixelBox, b: &PixelBox) -> f64 {
    let w = (a.x_max.min(b.x_max) - a.x_min.max(b.x_min)).max(0.0);
    let h = (a.y_max.min(b.y_max) - a.y_min.max(b.y_min)).max(0.0);
    let inter = w * h;
    let union = a.area() + b.area() - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// Class-wise greedy NMS: best score first (ties: lower index first).
fn nms(mut cands: Vec<(usize, Detection)>, iou_max: f64, max: usize) -> Vec<Detection> {
    cands.sort_by(|a, b| b.1.score.total_cmp(&a.1.score));
    let mut kept: Vec<(usize, Detection)> = Vec::new();
    for (class, d) in cands {
        if kept.len() >= max {
            break;
        }
        if kept
            .iter()
            .all(|(c, k)| *c != class || iou(&k.bbox, &d.bbox) <= iou_max)
        {
            kept.push((class, d));
        }
    }
    kept.into_iter().map(|(_, d)| d).collect()
}

/// ONNX Runtime allows one environment per process: the first library
/// loaded serves every session.
static ENVIRONMENT: std::sync::Mutex<Option<(PathBuf, ort::environment::Environment)>> =
    std::sync::Mutex::new(None);

fn environment(dylib: &Path) -> Result<ort::environment::Environment, DetectorError> {
    let mut slot = ENVIRONMENT
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some((path, env)) = slot.as_ref() {
        if path != dylib {
            return Err(DetectorError::Ort(format!(
                "ONNX Runtime is already loaded from {}; one library per process",
                path.display()
            )));
        }
        return Ok(env.clone());
    }
    let env = ort::init_from(dylib)
        .map_err(|e| DetectorError::Ort(format!("loading {}: {e}", dylib.display())))?
        .with_name("corridor")
        .build()?;
    *slot = Some((dylib.to_path_buf(), env.clone()));
    Ok(env)
}

/// A YOLOv8-layout ONNX model in an ONNX Runtime session.
#[derive(Debug)]
pub struct OnnxYolo {
    session: ort::session::Session,
    _environment: ort::environment::Environment,
    input_name: String,
    input_width: usize,
    input_height: usize,
    pub config: YoloConfig,
}

impl OnnxYolo {
    /// Loads ONNX Runtime from `dylib` (or `ORT_DYLIB_PATH`) and the model.
    /// The input must be `[1, 3, H, W]` with fixed H and W.
    ///
    /// # Errors
    /// When the runtime or the model cannot be loaded, or the model's input
    /// is not a fixed-size image.
    pub fn load(
        dylib: Option<&Path>,
        model: &Path,
        config: YoloConfig,
    ) -> Result<Self, DetectorError> {
        let dylib = match dylib {
            Some(p) => p.to_path_buf(),
            None => std::env::var_os("ORT_DYLIB_PATH")
                .map(PathBuf::from)
                .ok_or(DetectorError::NoRuntime)?,
        };
        if !dylib.exists() {
            return Err(DetectorError::NoRuntime);
        }
        let environment = environment(&dylib)?;
        let model_err = |reason: String| DetectorError::Model {
            path: model.to_path_buf(),
            reason,
        };
        let session = ort::session::Session::builder(&environment)?
            .commit_from_file(model)
            .map_err(|e| model_err(e.to_string()))?;
        let input = session
            .inputs()
            .first()
            .ok_or_else(|| model_err("no input".into()))?;
        let dims: Vec<i64> = input
            .dtype()
            .tensor_shape()
            .map(|s| s.iter().copied().collect())
            .ok_or_else(|| model_err("the input is not a tensor".into()))?;
        let [_, 3, h, w] = dims[..] else {
            return Err(model_err(format!(
                "input shape {dims:?} is not [1, 3, H, W]"
            )));
        };
        if h <= 0 || w <= 0 {
            return Err(model_err(format!(
                "input shape {dims:?} needs a fixed H and W"
            )));
        }
        Ok(Self {
            input_name: input.name().to_owned(),
            input_width: w as usize,
            input_height: h as usize,
            session,
            _environment: environment,
            config,
        })
    }

    /// Network input size (width, height).
    #[must_use]
    pub fn input_size(&self) -> (usize, usize) {
        (self.input_width, self.input_height)
    }
}

/// Where the time of one [`OnnxYolo`] detection went.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DetectTimings {
    /// Resize, pad and normalise into the input tensor.
    pub letterbox_s: f64,
    /// ONNX Runtime's `run`.
    pub inference_s: f64,
    /// Head decoding and NMS.
    pub decode_s: f64,
}

impl OnnxYolo {
    /// [`Detector::detect`], with the time of each phase.
    ///
    /// # Errors
    /// As [`Detector::detect`].
    pub fn detect_timed(
        &mut self,
        image: &Image,
    ) -> Result<(Vec<Detection>, DetectTimings), DetectorError> {
        let t0 = std::time::Instant::now();
        let (w, h) = (self.input_width, self.input_height);
        let (data, lb) = letterbox(image, w, h, self.config.pad_value)?;
        let tensor = ort::value::Tensor::from_array(([1_usize, 3, h, w], data.into_boxed_slice()))?;
        let t1 = std::time::Instant::now();
        let outputs = self
            .session
            .run(ort::inputs![self.input_name.as_str() => tensor])?;
        let t2 = std::time::Instant::now();
        let (shape, values) = outputs[0].try_extract_tensor::<f32>()?;
        let shape: Vec<i64> = shape.iter().copied().collect();
        let found = decode(values, &shape, lb, image, &self.config)?;
        let t3 = std::time::Instant::now();
        Ok((
            found,
            DetectTimings {
                letterbox_s: (t1 - t0).as_secs_f64(),
                inference_s: (t2 - t1).as_secs_f64(),
                decode_s: (t3 - t2).as_secs_f64(),
            },
        ))
    }
}

/// Median and p99 of each phase over repeated detections of one image.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DetectorBench {
    pub runs: usize,
    pub image_width: u32,
    pub image_height: u32,
    pub input_width: usize,
    pub input_height: usize,
    pub letterbox_ms: [f64; 2],
    pub inference_ms: [f64; 2],
    pub decode_ms: [f64; 2],
    pub total_ms: [f64; 2],
    pub detections: usize,
}

impl DetectorBench {
    /// Times `runs` detections of `image` after two warm-up runs.
    ///
    /// # Errors
    /// When a detection fails.
    pub fn measure(
        det: &mut OnnxYolo,
        image: &Image,
        runs: usize,
        mut progress: impl FnMut(usize),
    ) -> Result<Self, DetectorError> {
        for _ in 0..2 {
            det.detect_timed(image)?;
        }
        let mut phases: [Vec<f64>; 4] = Default::default();
        let mut detections = 0;
        for k in 0..runs.max(1) {
            let (found, t) = det.detect_timed(image)?;
            detections = found.len();
            let total = t.letterbox_s + t.inference_s + t.decode_s;
            for (v, x) in phases
                .iter_mut()
                .zip([t.letterbox_s, t.inference_s, t.decode_s, total])
            {
                v.push(x * 1e3);
            }
            progress(k + 1);
        }
        let stats = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
            [at(0.5), at(0.99)]
        };
        let [a, b, c, d] = &mut phases;
        let (input_width, input_height) = det.input_size();
        Ok(Self {
            runs: runs.max(1),
            image_width: image.width,
            image_height: image.height,
            input_width,
            input_height,
            letterbox_ms: stats(a),
            inference_ms: stats(b),
            decode_ms: stats(c),
            total_ms: stats(d),
            detections,
        })
    }

    /// A small table: phase, median, p99.
    #[must_use]
    pub fn render(&self) -> String {
        let mut out = format!(
            "{} runs, {}x{} image -> {}x{} input, {} detections\n{:<10} {:>10} {:>10}\n",
            self.runs,
            self.image_width,
            self.image_height,
            self.input_width,
            self.input_height,
            self.detections,
            "phase",
            "median ms",
            "p99 ms"
        );
        for (name, [m, p]) in [
            ("letterbox", self.letterbox_ms),
            ("inference", self.inference_ms),
            ("decode+nms", self.decode_ms),
            ("total", self.total_ms),
        ] {
            out += &format!("{name:<10} {m:>10.2} {p:>10.2}\n");
        }
        out
    }
}

impl Detector for OnnxYolo {
    fn detect(&mut self, image: &Image) -> Result<Vec<Detection>, DetectorError> {
        self.detect_timed(image).map(|(found, _)| found)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn letterbox_keeps_aspect_and_pads_evenly() {
        let mut img = Image::new(128, 96);
        for p in img.rgb.chunks_exact_mut(3) {
            p[0] = 255;
        }
        let (data, lb) = letterbox(&img, 64, 64, 114).unwrap();
        assert!(
            (lb.scale - 0.5).abs() < 1e-6 && lb.pad_x.abs() < 1e-6 && (lb.pad_y - 8.0).abs() < 1e-6
        );
        assert!((data[0] - 114.0 / 255.0).abs() < 1e-6, "top pad row");
        assert!((data[8 * 64] - 1.0).abs() < 1e-6, "first image row, red");
        assert!(
            letterbox(
                &Image {
                    width: 2,
                    height: 2,
                    rgb: vec![0; 3]
                },
                64,
                64,
                114
            )
            .is_err()
        );
    }

    #[test]
    fn decode_maps_back_and_nms_is_class_wise() {
        let img = Image::new(128, 96);
        let lb = Letterbox {
            scale: 0.5,
            pad_x: 0.0,
            pad_y: 8.0,
        };
        // three boxes: two overlapping persons (IoU 0.6) and a bed on top of them
        let n = 3;
        let mut out = vec![0.0_f32; 7 * n];
        let set = |o: &mut Vec<f32>, k: usize, v: [f32; 7]| {
            for (r, x) in v.iter().enumerate() {
                o[r * n + k] = *x;
            }
        };
        set(&mut out, 0, [20.0, 30.0, 10.0, 10.0, 0.9, 0.0, 0.0]);
        set(&mut out, 1, [22.0, 30.0, 10.0, 10.0, 0.8, 0.0, 0.0]);
        set(&mut out, 2, [21.0, 30.0, 10.0, 10.0, 0.0, 0.0, 0.7]);
        let d = decode(&out, &[1, 7, 3], lb, &img, &YoloConfig::default()).unwrap();
        assert_eq!(d.len(), 2);
        assert_eq!((d[0].kind, d[1].kind), (BoxKind::Person, BoxKind::Bed));
        assert!((d[0].bbox.x_min - 30.0).abs() < 1e-9 && (d[0].bbox.y_min - 34.0).abs() < 1e-9);
        assert!(decode(&out, &[1, 3, 7], lb, &img, &YoloConfig::default()).is_err());
    }

    #[test]
    fn missing_runtime_is_a_clear_error() {
        let err = OnnxYolo::load(
            Some(Path::new("/nonexistent/libonnxruntime.so")),
            Path::new("m.onnx"),
            YoloConfig::default(),
        )
        .unwrap_err();
        assert!(err.to_string().contains("ORT_DYLIB_PATH"), "{err}");
    }
}
