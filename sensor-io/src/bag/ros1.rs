//! ROS 1 bags (format 2.0) through the `rosbag` crate: connections from the
//! index section, messages from the chunks (bz2 and lz4 decompressed there).

use std::path::Path;

use rosbag::{ChunkRecord, IndexRecord, MessageRecord, RosBag};

use super::{BagError, Connection, Visit};
use crate::msgdef::Dialect;

fn err(path: &Path, message: impl ToString) -> BagError {
    BagError::Ros1 {
        path: path.to_owned(),
        message: message.to_string(),
    }
}

/// The `rosbag` crate slices the file at the header's `index_pos` without a
/// check; a bag that was never closed (index_pos 0) or was cut short must be
/// refused here instead.
fn check_index_pos(path: &Path) -> Result<(), BagError> {
    use std::io::Read as _;
    let io = |source| BagError::Io {
        path: path.to_owned(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let file_len = file.metadata().map_err(io)?.len();
    // The header record is a few fields padded to 4 KiB.
    let mut bytes = Vec::new();
    file.take(64 * 1024).read_to_end(&mut bytes).map_err(io)?;
    let magic = super::ROS1_MAGIC.len();
    let u32_at = |at: usize| {
        bytes
            .get(at..at + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    };
    let header_len = u32_at(magic).ok_or_else(|| err(path, "file ends inside the bag header"))?;
    let header = bytes
        .get(magic + 4..magic + 4 + header_len)
        .ok_or_else(|| err(path, "file ends inside the bag header"))?;
    let data_len = u32_at(magic + 4 + header_len)
        .ok_or_else(|| err(path, "file ends inside the bag header"))?;
    let start = (magic + 8 + header_len + data_len) as u64;
    let mut at = 0;
    let mut index_pos = None;
    while at + 4 <= header.len() {
        let n = u32::from_le_bytes([header[at], header[at + 1], header[at + 2], header[at + 3]])
            as usize;
        let Some(field) = header.get(at + 4..at + 4 + n) else {
            break;
        };
        if let Some(v) = field.strip_prefix(b"index_pos=")
            && let Ok(b) = <[u8; 8]>::try_from(v)
        {
            index_pos = Some(u64::from_le_bytes(b));
        }
        at += 4 + n;
    }
    match index_pos {
        Some(p) if p >= start && p <= file_len => Ok(()),
        Some(0) => Err(err(
            path,
            "the bag was not closed (no index): run `rosbag reindex` on it first",
        )),
        Some(p) => Err(err(
            path,
            format!(
                "the index is at byte {p}, outside the file ({file_len} bytes): the bag is truncated"
            ),
        )),
        None => Err(err(path, "the bag header has no index_pos")),
    }
}

fn open(path: &Path) -> Result<RosBag, BagError> {
    check_index_pos(path)?;
    RosBag::new(path).map_err(|e| err(path, e))
}

pub(super) fn connections(path: &Path) -> Result<Vec<Connection>, BagError> {
    let bag = open(path)?;
    let mut out = Vec::new();
    for rec in bag.index_records() {
        if let IndexRecord::Connection(c) = rec.map_err(|e| err(path, e))? {
            out.push(Connection::new(
                c.id,
                c.topic,
                c.tp,
                "ros1",
                Some((c.message_definition, Dialect::Ros1)),
            ));
        }
    }
    out.sort_by_key(|c| c.id);
    Ok(out)
}

pub(super) fn for_each(path: &Path, visit: &mut Visit<'_>) -> Result<(), BagError> {
    let bag = open(path)?;
    for rec in bag.chunk_records() {
        let ChunkRecord::Chunk(chunk) = rec.map_err(|e| err(path, e))? else {
            continue;
        };
        for m in chunk.messages() {
            if let MessageRecord::MessageData(m) = m.map_err(|e| err(path, e))? {
                let t = i64::try_from(m.time).unwrap_or(i64::MAX);
                if visit(m.conn_id, t, m.data).is_break() {
                    return Ok(());
                }
            }
        }
    }
    Ok(())
}
