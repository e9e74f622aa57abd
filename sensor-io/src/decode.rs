//! Decoding of serialized ROS messages by their definition, into [`Value`]s:
//! the ROS 1 serialization (little-endian, no alignment, u32 lengths) and
//! CDR as ROS 2 writes it (a 4-byte encapsulation header, then XCDR1 or
//! XCDR2, little- or big-endian, primitives aligned to their size — 8-byte
//! ones to 4 in XCDR2 — counted from the end of the header).
//!
//! Every length is checked against the bytes left, so a corrupt or hostile
//! message gives an error, never a huge allocation or a panic.

use std::sync::Arc;

use crate::msgdef::{Array, FieldType, Primitive, Registry};

/// How a message is serialized.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// ROS 1 (`.bag`).
    Ros1,
    /// ROS 2 (`cdr`).
    Cdr,
}

/// A decoded field.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Bool(bool),
    Int(i64),
    UInt(u64),
    Float(f64),
    String(String),
    /// `uint8[]`, `byte[]` and `char[]` arrays (point data, images).
    Bytes(Vec<u8>),
    Array(Vec<Value>),
    Message(Message),
}

/// A decoded message: its fields in wire order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Message {
    pub fields: Vec<(Arc<str>, Value)>,
}

impl Message {
    #[must_use]
    pub fn get(&self, name: &str) -> Option<&Value> {
        self.fields
            .iter()
            .find(|(n, _)| &**n == name)
            .map(|(_, v)| v)
    }
}

impl Value {
    /// The number as f64 (integers converted).
    #[must_use]
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Self::Float(v) => Some(v),
            Self::Int(v) => Some(v as f64),
            Self::UInt(v) => Some(v as f64),
            _ => None,
        }
    }

    #[must_use]
    pub fn as_i64(&self) -> Option<i64> {
        match *self {
            Self::Int(v) => Some(v),
            Self::UInt(v) => i64::try_from(v).ok(),
            _ => None,
        }
    }

    #[must_use]
    pub fn as_u64(&self) -> Option<u64> {
        match *self {
            Self::UInt(v) => Some(v),
            Self::Int(v) => u64::try_from(v).ok(),
            _ => None,
        }
    }

    #[must_use]
    pub fn as_bool(&self) -> Option<bool> {
        match *self {
            Self::Bool(v) => Some(v),
            _ => None,
        }
    }

    #[must_use]
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Self::String(s) => Some(s),
            _ => None,
        }
    }

    #[must_use]
    pub fn as_message(&self) -> Option<&Message> {
        match self {
            Self::Message(m) => Some(m),
            _ => None,
        }
    }

    /// Elements of an array (byte arrays as unsigned integers).
    #[must_use]
    pub fn as_array(&self) -> Option<Vec<&Self>> {
        match self {
            Self::Array(v) => Some(v.iter().collect()),
            _ => None,
        }
    }

    /// A numeric array as f64s.
    #[must_use]
    pub fn as_f64s(&self) -> Option<Vec<f64>> {
        match self {
            Self::Array(v) => v.iter().map(Self::as_f64).collect(),
            Self::Bytes(b) => Some(b.iter().map(|&x| f64::from(x)).collect()),
            _ => None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("{ty}: the message ends at byte {at} but {field} needs {need} more")]
    Truncated {
        ty: String,
        field: String,
        at: usize,
        need: usize,
    },
    #[error("{ty}: {field} claims {count} elements, more than the {left} bytes left")]
    BadLength {
        ty: String,
        field: String,
        count: usize,
        left: usize,
    },
    #[error("unknown message type {0} (not in the definition)")]
    UnknownType(String),
    #[error("unsupported CDR encapsulation {0:#06x} (plain CDR or XCDR2, either byte order)")]
    Encapsulation(u16),
    #[error("{ty}: nested deeper than {MAX_DEPTH} messages")]
    TooDeep { ty: String },
}

const MAX_DEPTH: usize = 32;

/// Decodes `data`, a message of type `ty` (`pkg/Type`) defined in `reg`.
///
/// # Errors
/// On a truncated or inconsistent message, or a type the registry lacks.
pub fn decode(
    reg: &Registry,
    ty: &str,
    encoding: Encoding,
    data: &[u8],
) -> Result<Message, DecodeError> {
    decode_head(reg, ty, encoding, data, usize::MAX)
}

/// Decodes only the first `fields` top-level fields of `data` (the bytes
/// after them are not looked at).
///
/// # Errors
/// As [`decode`], for the fields decoded.
pub fn decode_head(
    reg: &Registry,
    ty: &str,
    encoding: Encoding,
    data: &[u8],
    fields: usize,
) -> Result<Message, DecodeError> {
    let mut r = match encoding {
        Encoding::Ros1 => Reader {
            data,
            pos: 0,
            origin: 0,
            big_endian: false,
            max_align: 1,
            ty,
        },
        Encoding::Cdr => {
            let Some(head) = data.get(..4) else {
                return Err(DecodeError::Truncated {
                    ty: ty.to_owned(),
                    field: "the CDR header".into(),
                    at: 0,
                    need: 4,
                });
            };
            let kind = u16::from_be_bytes([head[0], head[1]]);
            let (big_endian, max_align) = match kind {
                0x0000 => (true, 8),
                0x0001 => (false, 8),
                0x0006 | 0x0010 => (true, 4),
                0x0007 | 0x0011 => (false, 4),
                other => return Err(DecodeError::Encapsulation(other)),
            };
            Reader {
                data,
                pos: 4,
                origin: 4,
                big_endian,
                max_align,
                ty,
            }
        }
    };
    r.message(reg, ty, 0, fields)
}

struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
    origin: usize,
    big_endian: bool,
    /// 1 for ROS 1 (no alignment).
    max_align: usize,
    ty: &'a str,
}

impl<'a> Reader<'a> {
    fn left(&self) -> usize {
        self.data.len() - self.pos
    }

    fn align(&mut self, size: usize, field: &str) -> Result<(), DecodeError> {
        let a = size.min(self.max_align);
        if a > 1 {
            let pad = (a - (self.pos - self.origin) % a) % a;
            self.take(pad, field)?;
        }
        Ok(())
    }

    fn take(&mut self, n: usize, field: &str) -> Result<&'a [u8], DecodeError> {
        if n > self.left() {
            return Err(DecodeError::Truncated {
                ty: self.ty.to_owned(),
                field: field.to_owned(),
                at: self.pos,
                need: n - self.left(),
            });
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn fixed<const N: usize>(&mut self, field: &str) -> Result<[u8; N], DecodeError> {
        self.align(N, field)?;
        let s = self.take(N, field)?;
        let mut b = [0_u8; N];
        b.copy_from_slice(s);
        if self.big_endian {
            b.reverse();
        }
        Ok(b) // little-endian order from here on
    }

    fn u32(&mut self, field: &str) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.fixed::<4>(field)?))
    }

    fn length(&mut self, field: &str, min_elem_size: usize) -> Result<usize, DecodeError> {
        let count = self.u32(field)? as usize;
        let left = self.left();
        if count.saturating_mul(min_elem_size.max(1)) > left
            && (min_elem_size > 0 || count > 1 << 20)
        {
            return Err(DecodeError::BadLength {
                ty: self.ty.to_owned(),
                field: field.to_owned(),
                count,
                left,
            });
        }
        Ok(count)
    }

    fn string(&mut self, field: &str) -> Result<String, DecodeError> {
        let n = self.length(field, 1)?;
        let mut bytes = self.take(n, field)?;
        if self.max_align > 1 {
            // CDR counts the terminating NUL.
            if let [rest @ .., 0] = bytes {
                bytes = rest;
            }
        }
        Ok(String::from_utf8_lossy(bytes).into_owned())
    }

    fn primitive(&mut self, p: Primitive, field: &str) -> Result<Value, DecodeError> {
        Ok(match p {
            Primitive::Bool => Value::Bool(self.take(1, field)?[0] != 0),
            Primitive::I8 => Value::Int(i64::from(i8::from_le_bytes(self.fixed::<1>(field)?))),
            Primitive::U8 => Value::UInt(u64::from(self.take(1, field)?[0])),
            Primitive::I16 => Value::Int(i64::from(i16::from_le_bytes(self.fixed::<2>(field)?))),
            Primitive::U16 => Value::UInt(u64::from(u16::from_le_bytes(self.fixed::<2>(field)?))),
            Primitive::I32 => Value::Int(i64::from(i32::from_le_bytes(self.fixed::<4>(field)?))),
            Primitive::U32 => Value::UInt(u64::from(self.u32(field)?)),
            Primitive::I64 => Value::Int(i64::from_le_bytes(self.fixed::<8>(field)?)),
            Primitive::U64 => Value::UInt(u64::from_le_bytes(self.fixed::<8>(field)?)),
            Primitive::F32 => Value::Float(f64::from(f32::from_le_bytes(self.fixed::<4>(field)?))),
            Primitive::F64 => Value::Float(f64::from_le_bytes(self.fixed::<8>(field)?)),
            Primitive::String => Value::String(self.string(field)?),
            Primitive::Time => {
                let secs = self.u32(field)?;
                let nsecs = self.u32(field)?;
                Value::Message(Message {
                    fields: vec![
                        ("secs".into(), Value::UInt(u64::from(secs))),
                        ("nsecs".into(), Value::UInt(u64::from(nsecs))),
                    ],
                })
            }
            Primitive::Duration => {
                let secs = i32::from_le_bytes(self.fixed::<4>(field)?);
                let nsecs = i32::from_le_bytes(self.fixed::<4>(field)?);
                Value::Message(Message {
                    fields: vec![
                        ("secs".into(), Value::Int(i64::from(secs))),
                        ("nsecs".into(), Value::Int(i64::from(nsecs))),
                    ],
                })
            }
        })
    }

    fn element(
        &mut self,
        reg: &Registry,
        ty: &FieldType,
        field: &str,
        depth: usize,
    ) -> Result<Value, DecodeError> {
        match ty {
            FieldType::Primitive(p) => self.primitive(*p, field),
            FieldType::Message(m) => Ok(Value::Message(self.message(
                reg,
                m,
                depth + 1,
                usize::MAX,
            )?)),
        }
    }

    fn message(
        &mut self,
        reg: &Registry,
        ty: &str,
        depth: usize,
        max_fields: usize,
    ) -> Result<Message, DecodeError> {
        if depth > MAX_DEPTH {
            return Err(DecodeError::TooDeep { ty: ty.to_owned() });
        }
        let def = reg
            .get(ty)
            .ok_or_else(|| DecodeError::UnknownType(ty.to_owned()))?;
        let mut fields = Vec::with_capacity(def.fields.len());
        for f in def.fields.iter().take(max_fields) {
            let name = &*f.name;
            let is_bytes = matches!(f.ty, FieldType::Primitive(Primitive::U8 | Primitive::I8));
            let elem_size = match &f.ty {
                FieldType::Primitive(p) => p.size().unwrap_or(4),
                FieldType::Message(m) => {
                    usize::from(reg.get(m).is_some_and(|d| !d.fields.is_empty()))
                }
            };
            let value = match f.array {
                Array::No => self.element(reg, &f.ty, name, depth)?,
                Array::Fixed(_) | Array::Dynamic if is_bytes => {
                    let n = match f.array {
                        Array::Fixed(n) => n,
                        _ => self.length(name, 1)?,
                    };
                    Value::Bytes(self.take(n, name)?.to_vec())
                }
                Array::Fixed(_) | Array::Dynamic => {
                    let n = match f.array {
                        Array::Fixed(n) => {
                            if n.saturating_mul(elem_size) > self.left() {
                                return Err(DecodeError::BadLength {
                                    ty: self.ty.to_owned(),
                                    field: name.to_owned(),
                                    count: n,
                                    left: self.left(),
                                });
                            }
                            n
                        }
                        _ => self.length(name, elem_size)?,
                    };
                    let mut items = Vec::with_capacity(n.min(self.left() + 1));
                    for _ in 0..n {
                        items.push(self.element(reg, &f.ty, name, depth)?);
                    }
                    Value::Array(items)
                }
            };
            fields.push((f.name.clone(), value));
        }
        Ok(Message { fields })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgdef::Dialect;

    fn reg(text: &str, dialect: Dialect) -> Registry {
        Registry::parse("t/T", text, dialect).unwrap()
    }

    #[test]
    fn ros1_strings_arrays_and_time() {
        let r = reg(
            "string name\nuint8[] data\nfloat64[2] xy\ntime stamp\nint16 n",
            Dialect::Ros1,
        );
        let mut b = Vec::new();
        b.extend(3_u32.to_le_bytes());
        b.extend(b"abc");
        b.extend(2_u32.to_le_bytes());
        b.extend([7, 9]);
        b.extend(1.5_f64.to_le_bytes());
        b.extend((-2.0_f64).to_le_bytes());
        b.extend(10_u32.to_le_bytes());
        b.extend(20_u32.to_le_bytes());
        b.extend((-3_i16).to_le_bytes());
        let m = decode(&r, "t/T", Encoding::Ros1, &b).unwrap();
        assert_eq!(m.get("name").unwrap().as_str(), Some("abc"));
        assert_eq!(m.get("data"), Some(&Value::Bytes(vec![7, 9])));
        assert_eq!(m.get("xy").unwrap().as_f64s(), Some(vec![1.5, -2.0]));
        let t = m.get("stamp").unwrap().as_message().unwrap();
        assert_eq!(t.get("nsecs").unwrap().as_u64(), Some(20));
        assert_eq!(m.get("n").unwrap().as_i64(), Some(-3));
        // Every truncation is an error, never a panic.
        for cut in 0..b.len() {
            assert!(
                decode(&r, "t/T", Encoding::Ros1, &b[..cut]).is_err(),
                "cut at {cut}"
            );
        }
    }

    #[test]
    fn cdr_aligns_from_the_end_of_the_header_in_both_byte_orders() {
        let r = reg(
            "uint8 a\nfloat64 b\nstring s\nuint16 c\nint32[] v",
            Dialect::Ros2,
        );
        // Little-endian XCDR1: a @0, pad to 8, b @8, s len @16 (+"hi\0"), pad to 22 → c @22? c aligns to 2:
        // s ends at 16 + 4 + 3 = 23 → c @24, v len @28 (aligned 4), elements @32.
        let mut le = vec![0, 1, 0, 0, 5, 0, 0, 0, 0, 0, 0, 0];
        le.extend(2.25_f64.to_le_bytes());
        le.extend(3_u32.to_le_bytes());
        le.extend(b"hi\0");
        le.push(0);
        le.extend(513_u16.to_le_bytes());
        le.extend([0, 0]);
        le.extend(2_u32.to_le_bytes());
        le.extend((-1_i32).to_le_bytes());
        le.extend(7_i32.to_le_bytes());
        let m = decode(&r, "t/T", Encoding::Cdr, &le).unwrap();
        assert_eq!(m.get("a").unwrap().as_u64(), Some(5));
        assert_eq!(m.get("b").unwrap().as_f64(), Some(2.25));
        assert_eq!(m.get("s").unwrap().as_str(), Some("hi"));
        assert_eq!(m.get("c").unwrap().as_u64(), Some(513));
        assert_eq!(m.get("v").unwrap().as_f64s(), Some(vec![-1.0, 7.0]));

        let mut be = vec![0, 0, 0, 0, 5, 0, 0, 0, 0, 0, 0, 0];
        be.extend(2.25_f64.to_be_bytes());
        be.extend(3_u32.to_be_bytes());
        be.extend(b"hi\0");
        be.push(0);
        be.extend(513_u16.to_be_bytes());
        be.extend([0, 0]);
        be.extend(2_u32.to_be_bytes());
        be.extend((-1_i32).to_be_bytes());
        be.extend(7_i32.to_be_bytes());
        assert_eq!(decode(&r, "t/T", Encoding::Cdr, &be).unwrap(), m);
    }

    proptest::proptest! {
        /// Any bytes, as any of the messages corridor reads, in either
        /// serialization: an error or a message, never a panic.
        #[test]
        fn arbitrary_bytes_never_panic(data in proptest::collection::vec(proptest::num::u8::ANY, 0..600), cdr in proptest::bool::ANY) {
            let reg = crate::builtin::ros2();
            let enc = if cdr { Encoding::Cdr } else { Encoding::Ros1 };
            for ty in ["sensor_msgs/PointCloud2", "sensor_msgs/CameraInfo", "tf2_msgs/TFMessage", "vision_msgs/Detection2DArray"] {
                if let Ok(m) = decode(reg, ty, enc, &data)
                    && ty == "sensor_msgs/PointCloud2"
                    && let Ok(c) = crate::msgs::PointCloud2::from_message(&m)
                {
                    let _ = c.points();
                }
            }
        }
    }

    #[test]
    fn decode_head_stops_before_the_rest() {
        let r = reg("uint32 a\nfloat64[] big", Dialect::Ros1);
        // `big` claims more elements than there are bytes: only a full decode sees it.
        let mut b = 7_u32.to_le_bytes().to_vec();
        b.extend(1000_u32.to_le_bytes());
        assert!(decode(&r, "t/T", Encoding::Ros1, &b).is_err());
        let head = decode_head(&r, "t/T", Encoding::Ros1, &b, 1).unwrap();
        assert_eq!(head.fields.len(), 1);
        assert_eq!(head.get("a").unwrap().as_u64(), Some(7));
    }

    #[test]
    fn hostile_lengths_are_errors_not_allocations() {
        let r = reg("float64[] v\nuint8[] d", Dialect::Ros2);
        let mut b = vec![0, 1, 0, 0];
        b.extend(u32::MAX.to_le_bytes());
        assert!(matches!(
            decode(&r, "t/T", Encoding::Cdr, &b),
            Err(DecodeError::BadLength { .. })
        ));
        assert!(matches!(
            decode(&r, "t/T", Encoding::Cdr, &[0, 0x42, 0, 0]),
            Err(DecodeError::Encapsulation(0x42))
        ));
        assert!(matches!(
            decode(&r, "x/Y", Encoding::Cdr, &[0, 1, 0, 0]),
            Err(DecodeError::UnknownType(_))
        ));
        // A type that contains itself stops at the depth limit.
        let deep = reg("t/T inner", Dialect::Ros2);
        assert!(matches!(
            decode(&deep, "t/T", Encoding::Cdr, &[0, 1, 0, 0]),
            Err(DecodeError::TooDeep { .. })
        ));
    }
}
