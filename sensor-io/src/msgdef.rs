//! ROS message definitions: the `.msg` text that ROS 1 bags carry in each
//! connection and ROS 2 bags carry as `ros2msg` schemas (MCAP) or in the
//! `message_definitions` table (sqlite3, rosbag2 ≥ Iron). One text holds the
//! main type, then each dependency after a line of `=` and `MSG: pkg/Type`.
//!
//! corridor decodes a message by the definition stored with it, not by a
//! compiled-in layout, so a bag made with another version of a package
//! (vision_msgs 3 vs 4, say) decodes as it was written.

use std::collections::HashMap;
use std::sync::Arc;

/// Which ROS the text comes from: it decides what `Header`, `time`, `byte`
/// and `char` mean.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dialect {
    Ros1,
    Ros2,
}

/// A built-in field type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Primitive {
    Bool,
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
    String,
    /// ROS 1 `time`: uint32 secs, uint32 nsecs.
    Time,
    /// ROS 1 `duration`: int32 secs, int32 nsecs.
    Duration,
}

impl Primitive {
    fn parse(name: &str, dialect: Dialect) -> Option<Self> {
        let base = name.split("<=").next().unwrap_or(name);
        Some(match base {
            "bool" => Self::Bool,
            "int8" => Self::I8,
            "uint8" => Self::U8,
            // ROS 1: byte is int8 and char uint8 (both deprecated); ROS 2:
            // byte is an octet and char an 8-bit character. Either way one byte.
            "byte" => match dialect {
                Dialect::Ros1 => Self::I8,
                Dialect::Ros2 => Self::U8,
            },
            "char" => Self::U8,
            "int16" => Self::I16,
            "uint16" => Self::U16,
            "int32" => Self::I32,
            "uint32" => Self::U32,
            "int64" => Self::I64,
            "uint64" => Self::U64,
            "float32" => Self::F32,
            "float64" => Self::F64,
            "string" => Self::String,
            "time" if dialect == Dialect::Ros1 => Self::Time,
            "duration" if dialect == Dialect::Ros1 => Self::Duration,
            _ => return None,
        })
    }

    /// Size on the wire of a fixed-size primitive (strings have none).
    #[must_use]
    pub fn size(self) -> Option<usize> {
        Some(match self {
            Self::Bool | Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::I64 | Self::U64 | Self::F64 | Self::Time | Self::Duration => 8,
            Self::String => return None,
        })
    }
}

/// What a field holds, before any array.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FieldType {
    Primitive(Primitive),
    /// A message type, normalized to `pkg/Type`.
    Message(String),
}

/// Whether a field is an array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Array {
    No,
    Fixed(usize),
    /// Unbounded or bounded (`[<=N]`): a length on the wire.
    Dynamic,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    pub name: Arc<str>,
    pub ty: FieldType,
    pub array: Array,
}

/// One message type's fields, in wire order (constants left out).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MsgDef {
    pub name: String,
    pub fields: Vec<Field>,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DefError {
    #[error("message definition of {ty}, line {line}: {message}")]
    Syntax {
        ty: String,
        line: usize,
        message: String,
    },
    #[error(
        "no definition of {missing} (needed by {root}); the bag does not carry it and corridor has no built-in one"
    )]
    Missing { root: String, missing: String },
}

/// `sensor_msgs/msg/PointCloud2` → `sensor_msgs/PointCloud2`.
#[must_use]
pub fn normalize_type(name: &str) -> String {
    let name = name.trim();
    match name.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_owned(),
    }
}

/// All the message types a definition text knows.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Registry {
    defs: HashMap<String, MsgDef>,
}

impl Registry {
    /// Parses a definition text whose first section is `main_type`.
    ///
    /// # Errors
    /// On a line that is not a field, a constant or a comment.
    pub fn parse(main_type: &str, text: &str, dialect: Dialect) -> Result<Self, DefError> {
        let mut reg = Self::default();
        reg.add_text(main_type, text, dialect)?;
        Ok(reg)
    }

    /// Adds the types of a definition text (the first section is `main_type`);
    /// types already known are kept.
    ///
    /// # Errors
    /// As [`Registry::parse`].
    pub fn add_text(
        &mut self,
        main_type: &str,
        text: &str,
        dialect: Dialect,
    ) -> Result<(), DefError> {
        let mut current = normalize_type(main_type);
        let mut fields = Vec::new();
        let mut expect_name = false;
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.starts_with("===") {
                self.insert(std::mem::take(&mut current), std::mem::take(&mut fields));
                expect_name = true;
                continue;
            }
            if expect_name {
                if line.is_empty() {
                    continue;
                }
                let Some(name) = line.strip_prefix("MSG:") else {
                    return Err(DefError::Syntax {
                        ty: main_type.to_owned(),
                        line: i + 1,
                        message: format!(
                            "expected `MSG: pkg/Type` after a separator, found `{line}`"
                        ),
                    });
                };
                current = normalize_type(name);
                expect_name = false;
                continue;
            }
            if let Some(field) =
                parse_field(line, &current, dialect).map_err(|message| DefError::Syntax {
                    ty: current.clone(),
                    line: i + 1,
                    message,
                })?
            {
                fields.push(field);
            }
        }
        if !expect_name {
            self.insert(current, fields);
        }
        Ok(())
    }

    fn insert(&mut self, name: String, fields: Vec<Field>) {
        if name.is_empty() {
            return;
        }
        self.defs
            .entry(name.clone())
            .or_insert(MsgDef { name, fields });
    }

    #[must_use]
    pub fn get(&self, name: &str) -> Option<&MsgDef> {
        self.defs.get(name)
    }

    /// Takes from `other` every type this registry lacks.
    pub fn fill_from(&mut self, other: &Self) {
        for (k, v) in &other.defs {
            self.defs.entry(k.clone()).or_insert_with(|| v.clone());
        }
    }

    /// Checks that `root` and every type it refers to are defined.
    ///
    /// # Errors
    /// Names the first missing type.
    pub fn check(&self, root: &str) -> Result<(), DefError> {
        let root = normalize_type(root);
        let mut stack = vec![root.clone()];
        let mut seen = std::collections::HashSet::new();
        while let Some(t) = stack.pop() {
            if !seen.insert(t.clone()) {
                continue;
            }
            let Some(def) = self.defs.get(&t) else {
                return Err(DefError::Missing {
                    root: root.clone(),
                    missing: t,
                });
            };
            for f in &def.fields {
                if let FieldType::Message(m) = &f.ty {
                    stack.push(m.clone());
                }
            }
        }
        Ok(())
    }
}

/// One line of a section: `Ok(None)` for blanks, comments and constants.
fn parse_field(line: &str, package_of: &str, dialect: Dialect) -> Result<Option<Field>, String> {
    let line = line.split('#').next().unwrap_or("").trim();
    if line.is_empty() {
        return Ok(None);
    }
    let mut tokens = line.split_whitespace();
    let ty = tokens.next().unwrap_or_default();
    let Some(name) = tokens.next() else {
        return Err(format!("`{line}` has a type but no name"));
    };
    // `TYPE NAME=VALUE` or `TYPE NAME = VALUE` is a constant: not on the wire.
    if name.contains('=') || tokens.next().is_some_and(|t| t.starts_with('=')) {
        return Ok(None);
    }
    let (base, array) = match ty.find('[') {
        None => (ty, Array::No),
        Some(open) => {
            let inner = ty[open + 1..]
                .strip_suffix(']')
                .ok_or_else(|| format!("unclosed array in `{ty}`"))?;
            let array = if inner.is_empty() || inner.starts_with("<=") {
                Array::Dynamic
            } else {
                Array::Fixed(
                    inner
                        .parse()
                        .map_err(|_| format!("array size `{inner}` is not a number"))?,
                )
            };
            (&ty[..open], array)
        }
    };
    let ty = if let Some(p) = Primitive::parse(base, dialect) {
        FieldType::Primitive(p)
    } else if base == "wstring" || base.starts_with("wstring<=") {
        return Err("wstring fields are not supported".to_owned());
    } else if base == "Header" {
        FieldType::Message("std_msgs/Header".to_owned())
    } else if base.contains('/') {
        FieldType::Message(normalize_type(base))
    } else {
        let pkg = package_of.split('/').next().unwrap_or_default();
        FieldType::Message(format!("{pkg}/{base}"))
    };
    Ok(Some(Field {
        name: name.into(),
        ty,
        array,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    const POINTCLOUD2_ROS1: &str = "Header header\nuint32 height\nuint32 width\nPointField[] fields\nbool    is_bigendian # comment\nuint32  point_step\nuint32  row_step\nuint8[] data\nbool is_dense\n\n================================================================================\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n\n================================================================================\nMSG: sensor_msgs/PointField\nuint8 INT8    = 1\nuint8 FLOAT32 = 7\nstring name\nuint32 offset\nuint8  datatype\nuint32 count\n";

    #[test]
    fn parses_a_ros1_definition_with_dependencies_and_constants() {
        let reg =
            Registry::parse("sensor_msgs/PointCloud2", POINTCLOUD2_ROS1, Dialect::Ros1).unwrap();
        reg.check("sensor_msgs/PointCloud2").unwrap();
        let pc = reg.get("sensor_msgs/PointCloud2").unwrap();
        let names: Vec<&str> = pc.fields.iter().map(|f| &*f.name).collect();
        assert_eq!(
            names,
            [
                "header",
                "height",
                "width",
                "fields",
                "is_bigendian",
                "point_step",
                "row_step",
                "data",
                "is_dense"
            ]
        );
        assert_eq!(
            pc.fields[0].ty,
            FieldType::Message("std_msgs/Header".into())
        );
        assert_eq!(pc.fields[3].array, Array::Dynamic);
        assert_eq!(
            pc.fields[3].ty,
            FieldType::Message("sensor_msgs/PointField".into())
        );
        let header = reg.get("std_msgs/Header").unwrap();
        assert_eq!(header.fields[1].ty, FieldType::Primitive(Primitive::Time));
        let pf = reg.get("sensor_msgs/PointField").unwrap();
        assert_eq!(pf.fields.len(), 4, "constants are not fields");
    }

    #[test]
    fn ros2_arrays_bounds_defaults_and_missing_types() {
        let text = "float64[9] k\nstring<=8 name\nint32[<=4] small\nuint8 level 3\nfloat32 x 1.5 # default\nbuiltin_interfaces/Time stamp\nstring TEXT=\"a # b\"\n";
        let reg = Registry::parse("pkg/msg/Thing", text, Dialect::Ros2).unwrap();
        let d = reg.get("pkg/Thing").unwrap();
        assert_eq!(d.fields.len(), 6);
        assert_eq!(d.fields[0].array, Array::Fixed(9));
        assert_eq!(d.fields[1].ty, FieldType::Primitive(Primitive::String));
        assert_eq!(d.fields[2].array, Array::Dynamic);
        assert_eq!(&*d.fields[3].name, "level");
        assert_eq!(
            reg.check("pkg/Thing"),
            Err(DefError::Missing {
                root: "pkg/Thing".into(),
                missing: "builtin_interfaces/Time".into()
            })
        );
        assert!(Registry::parse("a/B", "float64[x] bad", Dialect::Ros2).is_err());
        assert!(Registry::parse("a/B", "float64", Dialect::Ros2).is_err());
    }

    #[test]
    fn relative_types_resolve_in_the_package_of_their_section() {
        let text = "Point position\n===\nMSG: geometry_msgs/Point\nfloat64 x\n";
        let reg = Registry::parse("geometry_msgs/Pose", text, Dialect::Ros1).unwrap();
        assert_eq!(
            reg.get("geometry_msgs/Pose").unwrap().fields[0].ty,
            FieldType::Message("geometry_msgs/Point".into())
        );
        reg.check("geometry_msgs/Pose").unwrap();
    }
}
