//! Typed views of the messages corridor reads, taken from decoded
//! [`Message`]s by field name, so ROS 1 and ROS 2 spellings (`K` / `k`,
//! `secs` / `sec`) and vision_msgs versions (`results[].id` / `results[].
//! hypothesis.class_id`, `center.x` / `center.position.x`) all work.

use crate::decode::{Message, Value};

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MsgError {
    #[error("{ty}: field `{field}` is missing or not of the expected type")]
    Field { ty: &'static str, field: String },
    #[error("sensor_msgs/PointCloud2: {0}")]
    Cloud(String),
}

fn missing(ty: &'static str, field: &str) -> MsgError {
    MsgError::Field {
        ty,
        field: field.to_owned(),
    }
}

/// The value at a dotted path (`header.stamp`), trying each spelling.
fn at<'a>(m: &'a Message, path: &str) -> Option<&'a Value> {
    let mut parts = path.split('.');
    let first = parts.next()?;
    let mut v = one_of(m, first)?;
    for p in parts {
        v = one_of(v.as_message()?, p)?;
    }
    Some(v)
}

/// `a|b` tries `a`, then `b`.
fn one_of<'a>(m: &'a Message, names: &str) -> Option<&'a Value> {
    names.split('|').find_map(|n| m.get(n))
}

fn f64_at(m: &Message, ty: &'static str, path: &str) -> Result<f64, MsgError> {
    at(m, path)
        .and_then(Value::as_f64)
        .ok_or_else(|| missing(ty, path))
}

fn u64_at(m: &Message, ty: &'static str, path: &str) -> Result<u64, MsgError> {
    at(m, path)
        .and_then(Value::as_u64)
        .ok_or_else(|| missing(ty, path))
}

fn str_at(m: &Message, ty: &'static str, path: &str) -> Result<String, MsgError> {
    at(m, path)
        .and_then(Value::as_str)
        .map(str::to_owned)
        .ok_or_else(|| missing(ty, path))
}

fn u32_at(m: &Message, ty: &'static str, path: &str) -> Result<u32, MsgError> {
    u32::try_from(u64_at(m, ty, path)?).map_err(|_| missing(ty, path))
}

fn fixed<const N: usize>(m: &Message, ty: &'static str, path: &str) -> Result<[f64; N], MsgError> {
    let v = at(m, path)
        .and_then(Value::as_f64s)
        .ok_or_else(|| missing(ty, path))?;
    <[f64; N]>::try_from(v).map_err(|_| missing(ty, path))
}

/// A ROS time (`sec`/`nanosec` or `secs`/`nsecs`) in ns since the Unix epoch.
#[must_use]
pub fn time_ns(v: &Value) -> Option<i64> {
    let m = v.as_message()?;
    let s = one_of(m, "sec|secs")?.as_i64()?;
    let ns = one_of(m, "nanosec|nsecs")?.as_i64()?;
    s.checked_mul(1_000_000_000)?.checked_add(ns)
}

/// `std_msgs/Header` (ROS 1's `seq` is ignored).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    pub stamp_ns: i64,
    pub frame_id: String,
}

impl Header {
    fn of(m: &Message, ty: &'static str) -> Result<Self, MsgError> {
        let h = at(m, "header")
            .and_then(Value::as_message)
            .ok_or_else(|| missing(ty, "header"))?;
        Ok(Self {
            stamp_ns: at(h, "stamp")
                .and_then(time_ns)
                .ok_or_else(|| missing(ty, "header.stamp"))?,
            frame_id: str_at(h, ty, "frame_id")?,
        })
    }
}

/// The message types corridor knows, by their `pkg/Type`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KnownType {
    PointCloud2,
    CameraInfo,
    Tf,
    Detection2DArray,
    BoundingBoxArray,
}

impl KnownType {
    #[must_use]
    pub fn of(msgtype: &str) -> Option<Self> {
        Some(match msgtype {
            "sensor_msgs/PointCloud2" => Self::PointCloud2,
            "sensor_msgs/CameraInfo" => Self::CameraInfo,
            "tf2_msgs/TFMessage" | "tf/tfMessage" => Self::Tf,
            "vision_msgs/Detection2DArray" => Self::Detection2DArray,
            "jsk_recognition_msgs/BoundingBoxArray" => Self::BoundingBoxArray,
            _ => return None,
        })
    }
}

// ---------------------------------------------------------------------------
// sensor_msgs/PointCloud2

/// `sensor_msgs/PointField` datatypes.
pub mod datatype {
    pub const INT8: u8 = 1;
    pub const UINT8: u8 = 2;
    pub const INT16: u8 = 3;
    pub const UINT16: u8 = 4;
    pub const INT32: u8 = 5;
    pub const UINT32: u8 = 6;
    pub const FLOAT32: u8 = 7;
    pub const FLOAT64: u8 = 8;
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PointField {
    pub name: String,
    pub offset: u32,
    pub datatype: u8,
    pub count: u32,
}

fn datatype_size(d: u8) -> Option<usize> {
    Some(match d {
        datatype::INT8 | datatype::UINT8 => 1,
        datatype::INT16 | datatype::UINT16 => 2,
        datatype::INT32 | datatype::UINT32 | datatype::FLOAT32 => 4,
        datatype::FLOAT64 => 8,
        _ => return None,
    })
}

#[derive(Debug, Clone, PartialEq)]
pub struct PointCloud2 {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub fields: Vec<PointField>,
    pub is_bigendian: bool,
    pub point_step: u32,
    pub row_step: u32,
    pub data: Vec<u8>,
    pub is_dense: bool,
}

/// One point as the cloud holds it, before corridor's ring and frame
/// conventions are applied (see [`crate::scan`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudPoint {
    pub x_m: f32,
    pub y_m: f32,
    pub z_m: f32,
    /// `intensity` (or `reflectivity`), 0 when the cloud has neither.
    pub intensity: f32,
    /// `ring` (Velodyne, RoboSense, Ouster drivers) or `channel`.
    pub ring: Option<u16>,
    /// Time of the return relative to the header stamp: `time` (float s,
    /// Velodyne), `t` (uint ns, Ouster) or `timestamp` (float s: taken as
    /// absolute and made relative when it exceeds 10⁶ s, as RoboSense and
    /// Hesai drivers write it).
    pub time_offset_s: Option<f64>,
}

const TY_CLOUD: &str = "sensor_msgs/PointCloud2";

impl PointCloud2 {
    /// # Errors
    /// When a field is missing.
    pub fn from_message(m: &Message) -> Result<Self, MsgError> {
        let fields = at(m, "fields")
            .and_then(Value::as_array)
            .ok_or_else(|| missing(TY_CLOUD, "fields"))?
            .into_iter()
            .map(|f| {
                let f = f
                    .as_message()
                    .ok_or_else(|| missing(TY_CLOUD, "fields[]"))?;
                Ok(PointField {
                    name: str_at(f, TY_CLOUD, "name")?,
                    offset: u32_at(f, TY_CLOUD, "offset")?,
                    datatype: u8::try_from(u64_at(f, TY_CLOUD, "datatype")?)
                        .map_err(|_| missing(TY_CLOUD, "fields[].datatype"))?,
                    count: u32_at(f, TY_CLOUD, "count")?,
                })
            })
            .collect::<Result<Vec<_>, MsgError>>()?;
        let data = match at(m, "data") {
            Some(Value::Bytes(b)) => b.clone(),
            _ => return Err(missing(TY_CLOUD, "data")),
        };
        Ok(Self {
            header: Header::of(m, TY_CLOUD)?,
            height: u32_at(m, TY_CLOUD, "height")?,
            width: u32_at(m, TY_CLOUD, "width")?,
            fields,
            is_bigendian: at(m, "is_bigendian")
                .and_then(Value::as_bool)
                .unwrap_or(false),
            point_step: u32_at(m, TY_CLOUD, "point_step")?,
            row_step: u32_at(m, TY_CLOUD, "row_step")?,
            data,
            is_dense: at(m, "is_dense").and_then(Value::as_bool).unwrap_or(false),
        })
    }

    fn field(&self, names: &[&str]) -> Result<Option<(usize, u8)>, MsgError> {
        let Some(f) = names
            .iter()
            .find_map(|n| self.fields.iter().find(|f| f.name == *n))
        else {
            return Ok(None);
        };
        let size = datatype_size(f.datatype).ok_or_else(|| {
            MsgError::Cloud(format!(
                "field `{}` has unknown datatype {}",
                f.name, f.datatype
            ))
        })?;
        if f.offset as usize + size > self.point_step as usize {
            return Err(MsgError::Cloud(format!(
                "field `{}` (offset {}, {} bytes) lies outside point_step {}",
                f.name, f.offset, size, self.point_step
            )));
        }
        Ok(Some((f.offset as usize, f.datatype)))
    }

    fn read(&self, point: &[u8], (offset, dt): (usize, u8)) -> f64 {
        let size = datatype_size(dt).unwrap_or(1);
        let mut b = [0_u8; 8];
        b[..size].copy_from_slice(&point[offset..offset + size]);
        if self.is_bigendian {
            b[..size].reverse();
        }
        let b4 = [b[0], b[1], b[2], b[3]];
        match dt {
            datatype::INT8 => f64::from(b[0] as i8),
            datatype::UINT8 => f64::from(b[0]),
            datatype::INT16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            datatype::UINT16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            datatype::INT32 => f64::from(i32::from_le_bytes(b4)),
            datatype::UINT32 => f64::from(u32::from_le_bytes(b4)),
            datatype::FLOAT32 => f64::from(f32::from_le_bytes(b4)),
            _ => f64::from_le_bytes(b),
        }
    }

    /// Every point of the cloud in storage order (row by row), NaN points
    /// of an organized cloud included.
    ///
    /// # Errors
    /// When x, y or z is missing, or the sizes disagree with the data.
    pub fn points(&self) -> Result<Vec<CloudPoint>, MsgError> {
        let need = |names: &[&str]| {
            self.field(names)?
                .ok_or_else(|| MsgError::Cloud(format!("no field `{}`", names[0])))
        };
        let (x, y, z) = (need(&["x"])?, need(&["y"])?, need(&["z"])?);
        let intensity = self.field(&["intensity", "reflectivity", "i"])?;
        let ring = self.field(&["ring", "channel"])?;
        let time_s = self.field(&["time"])?;
        let t_ns = self.field(&["t"])?;
        let timestamp = self.field(&["timestamp"])?;
        let (step, row) = (self.point_step as usize, self.row_step as usize);
        let (w, h) = (self.width as usize, self.height as usize);
        if step == 0 && w * h > 0 {
            return Err(MsgError::Cloud("point_step is 0".into()));
        }
        if row < w.saturating_mul(step) {
            return Err(MsgError::Cloud(format!(
                "row_step {row} is less than width {w} × point_step {step}"
            )));
        }
        if self.data.len() < h.saturating_mul(row) {
            return Err(MsgError::Cloud(format!(
                "data has {} bytes, height {h} × row_step {row} needs {}",
                self.data.len(),
                h.saturating_mul(row)
            )));
        }
        let stamp_s = self.header.stamp_ns as f64 * 1e-9;
        let mut out = Vec::with_capacity(w * h);
        for r in 0..h {
            for c in 0..w {
                let p = &self.data[r * row + c * step..r * row + (c + 1) * step];
                let time_offset_s = if let Some(f) = time_s {
                    Some(self.read(p, f))
                } else if let Some(f) = t_ns {
                    Some(self.read(p, f) * 1e-9)
                } else {
                    timestamp.map(|f| {
                        let v = self.read(p, f);
                        if v > 1e6 { v - stamp_s } else { v }
                    })
                };
                out.push(CloudPoint {
                    x_m: self.read(p, x) as f32,
                    y_m: self.read(p, y) as f32,
                    z_m: self.read(p, z) as f32,
                    intensity: intensity.map_or(0.0, |f| self.read(p, f) as f32),
                    ring: ring.map(|f| self.read(p, f) as u16),
                    time_offset_s,
                });
            }
        }
        Ok(out)
    }
}

// ---------------------------------------------------------------------------
// sensor_msgs/CameraInfo

#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    pub header: Header,
    pub width: u32,
    pub height: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    /// Intrinsics, row-major 3×3.
    pub k: [f64; 9],
    pub r: [f64; 9],
    /// Projection, row-major 3×4.
    pub p: [f64; 12],
}

const TY_INFO: &str = "sensor_msgs/CameraInfo";

impl CameraInfo {
    /// # Errors
    /// When a field is missing.
    pub fn from_message(m: &Message) -> Result<Self, MsgError> {
        Ok(Self {
            header: Header::of(m, TY_INFO)?,
            width: u32_at(m, TY_INFO, "width")?,
            height: u32_at(m, TY_INFO, "height")?,
            distortion_model: str_at(m, TY_INFO, "distortion_model")?,
            d: at(m, "d|D")
                .and_then(Value::as_f64s)
                .ok_or_else(|| missing(TY_INFO, "d"))?,
            k: fixed(m, TY_INFO, "k|K")?,
            r: fixed(m, TY_INFO, "r|R")?,
            p: fixed(m, TY_INFO, "p|P")?,
        })
    }
}

// ---------------------------------------------------------------------------
// tf2_msgs/TFMessage

/// `geometry_msgs/TransformStamped`: p_parent = R(q)·p_child + t.
#[derive(Debug, Clone, PartialEq)]
pub struct Transform {
    pub stamp_ns: i64,
    /// `header.frame_id`.
    pub parent: String,
    pub child: String,
    pub translation_m: [f64; 3],
    /// Quaternion x, y, z, w.
    pub rotation: [f64; 4],
}

const TY_TF: &str = "tf2_msgs/TFMessage";

/// The transforms of one `/tf` or `/tf_static` message.
///
/// # Errors
/// When a field is missing.
pub fn transforms(m: &Message) -> Result<Vec<Transform>, MsgError> {
    at(m, "transforms")
        .and_then(Value::as_array)
        .ok_or_else(|| missing(TY_TF, "transforms"))?
        .into_iter()
        .map(|t| {
            let t = t
                .as_message()
                .ok_or_else(|| missing(TY_TF, "transforms[]"))?;
            let h = Header::of(t, TY_TF)?;
            Ok(Transform {
                stamp_ns: h.stamp_ns,
                parent: h.frame_id,
                child: str_at(t, TY_TF, "child_frame_id")?,
                translation_m: [
                    f64_at(t, TY_TF, "transform.translation.x")?,
                    f64_at(t, TY_TF, "transform.translation.y")?,
                    f64_at(t, TY_TF, "transform.translation.z")?,
                ],
                rotation: [
                    f64_at(t, TY_TF, "transform.rotation.x")?,
                    f64_at(t, TY_TF, "transform.rotation.y")?,
                    f64_at(t, TY_TF, "transform.rotation.z")?,
                    f64_at(t, TY_TF, "transform.rotation.w")?,
                ],
            })
        })
        .collect()
}

// ---------------------------------------------------------------------------
// 2D detections

/// One detected box in image pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Box2D {
    /// The detector's class: vision_msgs' `class_id` (or ROS 1's integer
    /// `id`), jsk's integer `label`; empty when the box has no hypothesis.
    pub label: String,
    /// Score of that class (the best hypothesis); 1 when none is given.
    pub score: f64,
    /// x_min, y_min, x_max, y_max.
    pub box_px: [f64; 4],
}

#[derive(Debug, Clone, PartialEq)]
pub struct Detections {
    pub header: Header,
    pub boxes: Vec<Box2D>,
}

const TY_DET: &str = "vision_msgs/Detection2DArray";
const TY_JSK: &str = "jsk_recognition_msgs/BoundingBoxArray";

impl Detections {
    /// From a `vision_msgs/Detection2DArray` (box centre and size).
    ///
    /// # Errors
    /// When a field is missing.
    pub fn from_detection2d_array(m: &Message) -> Result<Self, MsgError> {
        let boxes = at(m, "detections")
            .and_then(Value::as_array)
            .ok_or_else(|| missing(TY_DET, "detections"))?
            .into_iter()
            .map(|d| {
                let d = d
                    .as_message()
                    .ok_or_else(|| missing(TY_DET, "detections[]"))?;
                let cx = f64_at(d, TY_DET, "bbox.center.position.x")
                    .or_else(|_| f64_at(d, TY_DET, "bbox.center.x"))?;
                let cy = f64_at(d, TY_DET, "bbox.center.position.y")
                    .or_else(|_| f64_at(d, TY_DET, "bbox.center.y"))?;
                let w = f64_at(d, TY_DET, "bbox.size_x")?;
                let h = f64_at(d, TY_DET, "bbox.size_y")?;
                let mut best: Option<(String, f64)> = None;
                for r in at(d, "results")
                    .and_then(Value::as_array)
                    .unwrap_or_default()
                {
                    let Some(r) = r.as_message() else { continue };
                    let (label, score) =
                        if let Some(hyp) = at(r, "hypothesis").and_then(Value::as_message) {
                            (
                                at(hyp, "class_id").map(label_of),
                                at(hyp, "score").and_then(Value::as_f64),
                            )
                        } else {
                            (
                                at(r, "id|class_id").map(label_of),
                                at(r, "score").and_then(Value::as_f64),
                            )
                        };
                    let (Some(label), Some(score)) = (label, score) else {
                        continue;
                    };
                    if best.as_ref().is_none_or(|(_, s)| score > *s) {
                        best = Some((label, score));
                    }
                }
                let (label, score) = best.unwrap_or_else(|| (String::new(), 1.0));
                Ok(Box2D {
                    label,
                    score,
                    box_px: [cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0],
                })
            })
            .collect::<Result<Vec<_>, MsgError>>()?;
        Ok(Self {
            header: Header::of(m, TY_DET)?,
            boxes,
        })
    }

    /// From a `jsk_recognition_msgs/BoundingBoxArray` as YOLO ROS nodes fill
    /// it for images: `pose.position` is the top-left pixel, `dimensions`
    /// x/y the width/height, `label` the class, `value` the score.
    ///
    /// # Errors
    /// When a field is missing.
    pub fn from_bounding_box_array(m: &Message) -> Result<Self, MsgError> {
        let boxes = at(m, "boxes")
            .and_then(Value::as_array)
            .ok_or_else(|| missing(TY_JSK, "boxes"))?
            .into_iter()
            .map(|b| {
                let b = b.as_message().ok_or_else(|| missing(TY_JSK, "boxes[]"))?;
                let x = f64_at(b, TY_JSK, "pose.position.x")?;
                let y = f64_at(b, TY_JSK, "pose.position.y")?;
                let w = f64_at(b, TY_JSK, "dimensions.x")?;
                let h = f64_at(b, TY_JSK, "dimensions.y")?;
                Ok(Box2D {
                    label: u64_at(b, TY_JSK, "label")?.to_string(),
                    score: f64_at(b, TY_JSK, "value")?,
                    box_px: [x, y, x + w, y + h],
                })
            })
            .collect::<Result<Vec<_>, MsgError>>()?;
        Ok(Self {
            header: Header::of(m, TY_JSK)?,
            boxes,
        })
    }
}

fn label_of(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.as_i64().map_or_else(String::new, |i| i.to_string()),
    }
}
