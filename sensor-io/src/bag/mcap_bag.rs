//! MCAP storage (ROS 2 bags since Iron, and any MCAP file) through the
//! `mcap` crate's sans-io readers: the summary for the channels, one linear
//! pass for the messages, reading the file piece by piece (never whole).
//!
//! A split rosbag2 bag numbers channels per file, so channels are matched
//! across files by (topic, type, encoding) to one connection id.

use std::collections::HashMap;
use std::io::{Read, Seek};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::{
    LinearReadEvent, LinearReader, SummaryReadEvent, SummaryReader, SummaryReaderOptions,
};

use super::{BagError, ChannelSpec, Layout, Visit};
use crate::msgdef::Dialect;

fn err(path: &Path, message: impl ToString) -> BagError {
    BagError::Mcap {
        path: path.to_owned(),
        message: message.to_string(),
    }
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> BagError + '_ {
    move |source| BagError::Io {
        path: path.to_owned(),
        source,
    }
}

/// A channel as written in one file.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct Key {
    topic: String,
    schema_name: String,
    message_encoding: String,
}

#[derive(Debug, Clone)]
struct ChannelDef {
    key: Key,
    schema_encoding: String,
    schema: Vec<u8>,
}

/// Channels from the summary section, or `None` when the file has none
/// (an unfinished recording).
fn summary_channels(path: &Path) -> Result<Option<HashMap<u16, ChannelDef>>, BagError> {
    let mut file = std::fs::File::open(path).map_err(io(path))?;
    let size = file.metadata().map_err(io(path))?.len();
    let mut reader =
        SummaryReader::new_with_options(SummaryReaderOptions::default().with_file_size(size));
    while let Some(ev) = reader.next_event() {
        match ev.map_err(|e| err(path, e))? {
            SummaryReadEvent::ReadRequest(n) => {
                let got = file.read(reader.insert(n)).map_err(io(path))?;
                reader.notify_read(got);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to).map_err(io(path))?;
                reader.notify_seeked(pos);
            }
        }
    }
    let Some(summary) = reader.finish() else {
        return Ok(None);
    };
    Ok(Some(
        summary
            .channels
            .values()
            .map(|c| {
                let (schema_name, schema_encoding, schema) = c.schema.as_ref().map_or_else(
                    || (String::new(), String::new(), Vec::new()),
                    |s| (s.name.clone(), s.encoding.clone(), s.data.to_vec()),
                );
                (
                    c.id,
                    ChannelDef {
                        key: Key {
                            topic: c.topic.clone(),
                            schema_name,
                            message_encoding: c.message_encoding.clone(),
                        },
                        schema_encoding,
                        schema,
                    },
                )
            })
            .collect(),
    ))
}

/// Reads every record of a file in order.
fn linear(
    path: &Path,
    visit: &mut dyn FnMut(Record<'_>) -> ControlFlow<()>,
) -> Result<(), BagError> {
    let mut file = std::fs::File::open(path).map_err(io(path))?;
    let mut reader = LinearReader::new();
    while let Some(ev) = reader.next_event() {
        match ev.map_err(|e| err(path, e))? {
            LinearReadEvent::ReadRequest(n) => {
                let got = file.read(reader.insert(n)).map_err(io(path))?;
                reader.notify_read(got);
            }
            LinearReadEvent::Record { opcode, data } => {
                let rec = mcap::parse_record(opcode, data).map_err(|e| err(path, e))?;
                if visit(rec).is_break() {
                    return Ok(());
                }
            }
        }
    }
    Ok(())
}

/// Channels by a linear pass (files without a summary).
fn scanned_channels(path: &Path) -> Result<HashMap<u16, ChannelDef>, BagError> {
    let mut schemas: HashMap<u16, (String, String, Vec<u8>)> = HashMap::new();
    let mut channels = HashMap::new();
    linear(path, &mut |rec| {
        match rec {
            Record::Schema { header, data } => {
                schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            Record::Channel(c) => {
                let (schema_name, schema_encoding, schema) =
                    schemas.get(&c.schema_id).cloned().unwrap_or_default();
                channels.insert(
                    c.id,
                    ChannelDef {
                        key: Key {
                            topic: c.topic,
                            schema_name,
                            message_encoding: c.message_encoding,
                        },
                        schema_encoding,
                        schema,
                    },
                );
            }
            _ => {}
        }
        ControlFlow::Continue(())
    })?;
    Ok(channels)
}

fn file_channels(path: &Path) -> Result<HashMap<u16, ChannelDef>, BagError> {
    match summary_channels(path)? {
        Some(c) => Ok(c),
        None => scanned_channels(path),
    }
}

/// Per file: its channel ids → connection ids.
pub(super) fn layout(files: &[PathBuf]) -> Result<Layout<u16>, BagError> {
    Layout::merge(files.iter().map(|path| {
        let mut chans: Vec<(u16, ChannelDef)> = file_channels(path)?.into_iter().collect();
        chans.sort_by_key(|(id, _)| *id);
        Ok(chans
            .into_iter()
            .map(|(cid, def)| {
                let dialect = match def.schema_encoding.as_str() {
                    "ros1msg" => Some(Dialect::Ros1),
                    "ros2msg" => Some(Dialect::Ros2),
                    _ => None,
                };
                let text = String::from_utf8_lossy(&def.schema).into_owned();
                let spec = ChannelSpec {
                    topic: def.key.topic,
                    msgtype: def.key.schema_name,
                    serialization: def.key.message_encoding,
                    definition: dialect.map(|d| (text, d)),
                };
                (cid, spec)
            })
            .collect())
    }))
}

pub(super) fn for_each(
    files: &[PathBuf],
    maps: &[HashMap<u16, u32>],
    visit: &mut Visit<'_>,
) -> Result<(), BagError> {
    for (path, map) in files.iter().zip(maps) {
        let mut stopped = false;
        linear(path, &mut |rec| {
            if let Record::Message { header, data } = rec
                && let Some(&id) = map.get(&header.channel_id)
            {
                let t = i64::try_from(header.log_time).unwrap_or(i64::MAX);
                if visit(id, t, &data).is_break() {
                    stopped = true;
                    return ControlFlow::Break(());
                }
            }
            ControlFlow::Continue(())
        })?;
        if stopped {
            break;
        }
    }
    Ok(())
}
