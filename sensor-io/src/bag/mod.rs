//! Bags: ROS 1 `.bag` files and ROS 2 bags in MCAP or sqlite3 storage, behind
//! one reader. [`Bag::open`] takes a file or a rosbag2 directory and tells
//! the format from the bytes, not the name.
//!
//! Messages are visited in storage order (the order they were written,
//! which is arrival order for `rosbag record` / `ros2 bag record`; sqlite3
//! bags are read by timestamp). Each connection carries its decoded message
//! definitions, so [`Bag::decode`] needs no compiled-in types; ROS 2 bags
//! older than Iron carry none, and for the types corridor reads a built-in
//! copy of the Humble definitions fills in ([`crate::builtin`]).

mod mcap_bag;
mod ros1;
mod sqlite3;

use std::collections::BTreeMap;
use std::fmt;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::decode::{self, DecodeError, Encoding, Message};
use crate::msgdef::{DefError, Dialect, Registry, normalize_type};

/// What a storage backend calls per message: connection id, log time (ns),
/// serialized bytes.
type Visit<'a> = dyn FnMut(u32, i64, &[u8]) -> ControlFlow<()> + 'a;

/// The bag's connections, and per storage file its own channel ids (MCAP
/// channel, sqlite3 topic id) mapped to them.
#[derive(Debug)]
struct Layout<K> {
    connections: Vec<Connection>,
    per_file: Vec<std::collections::HashMap<K, u32>>,
}

/// Per storage format, what reading needs beyond the connections.
#[derive(Debug)]
enum Storage {
    Ros1,
    Mcap(Vec<std::collections::HashMap<u16, u32>>),
    Sqlite3(Vec<std::collections::HashMap<i64, u32>>),
}

/// A channel as one storage file declares it.
#[derive(Debug, Clone)]
struct ChannelSpec {
    topic: String,
    msgtype: String,
    serialization: String,
    /// The stored definition text and its dialect, if any.
    definition: Option<(String, Dialect)>,
}

impl<K: Eq + std::hash::Hash> Layout<K> {
    /// Merges the files' channels: a split bag numbers them per file, so the
    /// same (topic, type, serialization) in any file is one connection.
    fn merge(
        files: impl IntoIterator<Item = Result<Vec<(K, ChannelSpec)>, BagError>>,
    ) -> Result<Self, BagError> {
        let mut ids = std::collections::HashMap::new();
        let mut connections = Vec::new();
        let mut per_file = Vec::new();
        for chans in files {
            let mut map = std::collections::HashMap::new();
            for (local, c) in chans? {
                let key = (c.topic.clone(), c.msgtype.clone(), c.serialization.clone());
                let next = u32::try_from(connections.len()).unwrap_or(u32::MAX);
                let id = *ids.entry(key).or_insert_with(|| {
                    let def = c.definition.as_ref().map(|(t, d)| (t.as_str(), *d));
                    connections.push(Connection::new(
                        next,
                        &c.topic,
                        &c.msgtype,
                        &c.serialization,
                        def,
                    ));
                    next
                });
                map.insert(local, id);
            }
            per_file.push(map);
        }
        Ok(Self {
            connections,
            per_file,
        })
    }
}

/// How a bag is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// ROS 1 bag, version 2.0.
    Ros1,
    /// MCAP (ROS 2's default storage since Iron; also any MCAP file).
    Mcap,
    /// rosbag2 sqlite3 storage (`.db3`).
    Sqlite3,
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Ros1 => "ROS 1 bag (v2.0)",
            Self::Mcap => "MCAP",
            Self::Sqlite3 => "rosbag2 sqlite3",
        })
    }
}

/// One topic's channel in a bag.
#[derive(Debug, Clone)]
pub struct Connection {
    /// Id within the bag (ROS 1 connection id, MCAP channel id, sqlite3 topic id).
    pub id: u32,
    pub topic: String,
    /// Message type as `pkg/Type` (`/msg/` removed).
    pub msgtype: String,
    /// The serialization as the bag names it (`ros1`, `cdr`, `protobuf`, …).
    pub serialization: String,
    /// The definitions to decode it with, or why there are none.
    pub definitions: Result<Arc<Registry>, DefError>,
}

impl Connection {
    /// The serialization, when corridor can decode it.
    #[must_use]
    pub fn encoding(&self) -> Option<Encoding> {
        match self.serialization.as_str() {
            "ros1" => Some(Encoding::Ros1),
            "cdr" => Some(Encoding::Cdr),
            _ => None,
        }
    }

    fn new(
        id: u32,
        topic: &str,
        msgtype: &str,
        serialization: &str,
        definition: Option<(&str, Dialect)>,
    ) -> Self {
        let msgtype = normalize_type(msgtype);
        let definitions = build_registry(&msgtype, definition);
        Self {
            id,
            topic: topic.to_owned(),
            msgtype,
            serialization: serialization.to_owned(),
            definitions,
        }
    }
}

fn build_registry(
    msgtype: &str,
    definition: Option<(&str, Dialect)>,
) -> Result<Arc<Registry>, DefError> {
    let dialect = definition.map_or(Dialect::Ros2, |(_, d)| d);
    let mut reg = match definition {
        Some((text, dialect)) if !text.trim().is_empty() => {
            Registry::parse(msgtype, text, dialect)?
        }
        _ => Registry::default(),
    };
    if dialect == Dialect::Ros2 {
        reg.fill_from(crate::builtin::ros2());
    }
    reg.check(msgtype)?;
    Ok(Arc::new(reg))
}

#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "{path}: not a bag corridor can read (a ROS 1 .bag, an MCAP file, a rosbag2 .db3 or a rosbag2 directory)"
    )]
    UnknownFormat { path: PathBuf },
    #[error("{path}: ROS 1 bag: {message}")]
    Ros1 { path: PathBuf, message: String },
    #[error("{path}: MCAP: {message}")]
    Mcap { path: PathBuf, message: String },
    #[error("{path}: sqlite3: {message}")]
    Sqlite3 { path: PathBuf, message: String },
    #[error("topic {topic}: {source}")]
    Definition {
        topic: String,
        #[source]
        source: DefError,
    },
    #[error("topic {topic}: {source}")]
    Decode {
        topic: String,
        #[source]
        source: DecodeError,
    },
    #[error("topic {topic}: corridor cannot decode the {serialization} serialization")]
    Serialization {
        topic: String,
        serialization: String,
    },
}

/// An opened bag: its connections, ready to be read.
#[derive(Debug)]
pub struct Bag {
    pub format: Format,
    pub path: PathBuf,
    pub connections: Vec<Connection>,
    /// The storage files, in reading order (one unless a rosbag2 bag was split).
    files: Vec<PathBuf>,
    /// Each file's own channel ids → connection ids (read once, at open).
    storage: Storage,
}

const ROS1_MAGIC: &[u8] = b"#ROSBAG V2.0\n";
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";

fn sniff(path: &Path) -> Result<Option<Format>, BagError> {
    use std::io::Read as _;
    let io = |source| BagError::Io {
        path: path.to_owned(),
        source,
    };
    let mut head = [0_u8; 16];
    let mut f = std::fs::File::open(path).map_err(io)?;
    let mut n = 0;
    while n < head.len() {
        let k = f.read(&mut head[n..]).map_err(io)?;
        if k == 0 {
            break;
        }
        n += k;
    }
    let head = &head[..n];
    Ok(if head.starts_with(ROS1_MAGIC) {
        Some(Format::Ros1)
    } else if head.starts_with(MCAP_MAGIC) {
        Some(Format::Mcap)
    } else if head.starts_with(SQLITE_MAGIC) {
        Some(Format::Sqlite3)
    } else {
        None
    })
}

/// Storage files of a rosbag2 directory, split files in their numeric order
/// (`bag_0.db3`, `bag_1.db3`, …, `bag_10.db3`).
fn storage_files(dir: &Path) -> Result<Vec<PathBuf>, BagError> {
    let io = |source| BagError::Io {
        path: dir.to_owned(),
        source,
    };
    let mut files = Vec::new();
    for e in std::fs::read_dir(dir).map_err(io)? {
        let p = e.map_err(io)?.path();
        if matches!(p.extension().and_then(|e| e.to_str()), Some("mcap" | "db3")) {
            files.push(p);
        }
    }
    let key = |p: &PathBuf| {
        let stem = p
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_owned();
        let digits = stem.chars().rev().take_while(char::is_ascii_digit).count();
        let (head, num) = stem.split_at(stem.len() - digits);
        (head.to_owned(), num.parse::<u64>().unwrap_or(0))
    };
    files.sort_by_key(key);
    Ok(files)
}

impl Bag {
    /// Opens a bag file or a rosbag2 directory and reads its connections.
    ///
    /// # Errors
    /// When the path cannot be read or holds no bag corridor knows.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, BagError> {
        let path = path.as_ref().to_owned();
        let files = if path.is_dir() {
            storage_files(&path)?
        } else {
            vec![path.clone()]
        };
        let Some(first) = files.first() else {
            return Err(BagError::UnknownFormat { path });
        };
        let Some(format) = sniff(first)? else {
            return Err(BagError::UnknownFormat { path });
        };
        for f in &files[1..] {
            if sniff(f)? != Some(format) {
                return Err(BagError::UnknownFormat { path: f.clone() });
            }
        }
        let (connections, storage) = match format {
            Format::Ros1 => (ros1::connections(first)?, Storage::Ros1),
            Format::Mcap => {
                let l = mcap_bag::layout(&files)?;
                (l.connections, Storage::Mcap(l.per_file))
            }
            Format::Sqlite3 => {
                let l = sqlite3::layout(&files)?;
                (l.connections, Storage::Sqlite3(l.per_file))
            }
        };
        Ok(Self {
            format,
            path,
            connections,
            files,
            storage,
        })
    }

    /// The connections on `topic`.
    pub fn on_topic<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a Connection> + 'a {
        self.connections.iter().filter(move |c| c.topic == topic)
    }

    /// Visits every message whose connection `want` accepts, in storage
    /// order, with its log time (ns since the Unix epoch) and serialized
    /// bytes; `f` may stop early with `ControlFlow::Break`.
    ///
    /// # Errors
    /// When the storage cannot be read.
    pub fn for_each(
        &self,
        want: impl Fn(&Connection) -> bool,
        mut f: impl FnMut(&Connection, i64, &[u8]) -> ControlFlow<()>,
    ) -> Result<(), BagError> {
        let wanted: BTreeMap<u32, &Connection> = self
            .connections
            .iter()
            .filter(|c| want(c))
            .map(|c| (c.id, c))
            .collect();
        if wanted.is_empty() {
            return Ok(());
        }
        let mut visit = |id: u32, t: i64, data: &[u8]| match wanted.get(&id) {
            Some(c) => f(c, t, data),
            None => ControlFlow::Continue(()),
        };
        match &self.storage {
            Storage::Ros1 => ros1::for_each(&self.files[0], &mut visit),
            Storage::Mcap(maps) => mcap_bag::for_each(&self.files, maps, &mut visit),
            Storage::Sqlite3(maps) => {
                let ids: Vec<u32> = wanted.keys().copied().collect();
                sqlite3::for_each(&self.files, maps, &ids, &mut visit)
            }
        }
    }

    /// Decodes one message of `conn`.
    ///
    /// # Errors
    /// When the connection has no usable definition or serialization, or the
    /// bytes do not match it.
    pub fn decode(conn: &Connection, data: &[u8]) -> Result<Message, BagError> {
        Self::decode_head(conn, data, usize::MAX)
    }

    /// Decodes only the first `fields` fields of a message of `conn` (a
    /// header without the point data behind it, say).
    ///
    /// # Errors
    /// As [`Bag::decode`].
    pub fn decode_head(conn: &Connection, data: &[u8], fields: usize) -> Result<Message, BagError> {
        let Some(enc) = conn.encoding() else {
            return Err(BagError::Serialization {
                topic: conn.topic.clone(),
                serialization: conn.serialization.clone(),
            });
        };
        let reg = conn
            .definitions
            .as_ref()
            .map_err(|e| BagError::Definition {
                topic: conn.topic.clone(),
                source: e.clone(),
            })?;
        decode::decode_head(reg, &conn.msgtype, enc, data, fields).map_err(|source| {
            BagError::Decode {
                topic: conn.topic.clone(),
                source,
            }
        })
    }

    /// Counts and time span of every topic (reads the whole bag).
    ///
    /// # Errors
    /// When the storage cannot be read.
    pub fn info(&self) -> Result<BagInfo, BagError> {
        let mut topics: BTreeMap<String, TopicInfo> = BTreeMap::new();
        for c in &self.connections {
            let t = topics.entry(c.topic.clone()).or_insert_with(|| TopicInfo {
                topic: c.topic.clone(),
                msgtype: c.msgtype.clone(),
                serialization: c.serialization.clone(),
                count: 0,
                first_ns: i64::MAX,
                last_ns: i64::MIN,
            });
            if t.msgtype != c.msgtype {
                t.msgtype = format!("{} | {}", t.msgtype, c.msgtype);
            }
        }
        self.for_each(
            |_| true,
            |c, t_ns, _| {
                if let Some(t) = topics.get_mut(&c.topic) {
                    t.count += 1;
                    t.first_ns = t.first_ns.min(t_ns);
                    t.last_ns = t.last_ns.max(t_ns);
                }
                ControlFlow::Continue(())
            },
        )?;
        Ok(BagInfo {
            format: self.format,
            path: self.path.clone(),
            files: self.files.len(),
            topics: topics.into_values().collect(),
        })
    }
}

/// What `corridor bag info` prints.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BagInfo {
    #[serde(serialize_with = "ser_display")]
    pub format: Format,
    pub path: PathBuf,
    pub files: usize,
    pub topics: Vec<TopicInfo>,
}

fn ser_display<S: serde::Serializer>(v: &Format, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(v)
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TopicInfo {
    pub topic: String,
    pub msgtype: String,
    pub serialization: String,
    pub count: u64,
    /// Log time of the first and last message (ns since the Unix epoch).
    pub first_ns: i64,
    pub last_ns: i64,
}

impl TopicInfo {
    /// Mean message rate over the topic's span; `None` below two messages.
    #[must_use]
    pub fn rate_hz(&self) -> Option<f64> {
        (self.count >= 2 && self.last_ns > self.first_ns)
            .then(|| (self.count - 1) as f64 / ((self.last_ns - self.first_ns) as f64 * 1e-9))
    }
}

impl BagInfo {
    /// Start and end over all topics (ns), when any message exists.
    #[must_use]
    pub fn span_ns(&self) -> Option<(i64, i64)> {
        let with = self.topics.iter().filter(|t| t.count > 0);
        let start = with.clone().map(|t| t.first_ns).min()?;
        let end = with.map(|t| t.last_ns).max()?;
        Some((start, end))
    }
}

impl fmt::Display for BagInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "path:     {}", self.path.display())?;
        writeln!(
            f,
            "format:   {}{}",
            self.format,
            if self.files > 1 {
                format!(", {} files", self.files)
            } else {
                String::new()
            }
        )?;
        let total: u64 = self.topics.iter().map(|t| t.count).sum();
        match self.span_ns() {
            Some((a, b)) => writeln!(
                f,
                "duration: {:.3} s ({} .. {} ns since the Unix epoch)",
                (b - a) as f64 * 1e-9,
                a,
                b
            )?,
            None => writeln!(f, "duration: — (no messages)")?,
        }
        writeln!(f, "messages: {total}")?;
        let w_topic = self
            .topics
            .iter()
            .map(|t| t.topic.len())
            .max()
            .unwrap_or(5)
            .max(5);
        let w_type = self
            .topics
            .iter()
            .map(|t| t.msgtype.len())
            .max()
            .unwrap_or(4)
            .max(4);
        writeln!(
            f,
            "{:<w_topic$}  {:<w_type$}  {:>8}  {:>9}  encoding",
            "topic", "type", "count", "rate"
        )?;
        for t in &self.topics {
            let rate = t
                .rate_hz()
                .map_or_else(|| "—".to_owned(), |r| format!("{r:.2} Hz"));
            writeln!(
                f,
                "{:<w_topic$}  {:<w_type$}  {:>8}  {:>9}  {}",
                t.topic, t.msgtype, t.count, rate, t.serialization
            )?;
        }
        Ok(())
    }
}
