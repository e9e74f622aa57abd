//! rosbag2 sqlite3 storage (`.db3`): `topics`, `messages` and — from
//! rosbag2 version 8 (Iron) on — `message_definitions`. Opened read-only;
//! messages read by timestamp in pages, so a large bag never sits in memory.
//! Split bags (`bag_0.db3`, `bag_1.db3`, …) share topic ids through the
//! (name, type, serialization) of each topic.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use rusqlite::{Connection as Db, OpenFlags, OptionalExtension as _};

use super::{BagError, ChannelSpec, Layout, Visit};

/// A file's topics (id, key) and the definitions it stores by type (encoding, text).
type Topics = (Vec<(i64, Key)>, HashMap<String, (String, String)>);
use crate::msgdef::Dialect;

fn err(path: &Path, e: impl ToString) -> BagError {
    BagError::Sqlite3 {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

fn open(path: &Path) -> Result<Db, BagError> {
    Db::open_with_flags(
        path,
        OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(|e| err(path, e))
}

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct Key {
    name: String,
    ty: String,
    serialization: String,
}

/// Per file: topic id → key; and the definitions it carries by type.
fn topics(path: &Path) -> Result<Topics, BagError> {
    let db = open(path)?;
    let mut stmt = db
        .prepare("SELECT id, name, type, serialization_format FROM topics ORDER BY id")
        .map_err(|e| err(path, e))?;
    let rows = stmt
        .query_map([], |r| {
            Ok((
                r.get::<_, i64>(0)?,
                Key {
                    name: r.get(1)?,
                    ty: r.get(2)?,
                    serialization: r.get(3)?,
                },
            ))
        })
        .map_err(|e| err(path, e))?
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| err(path, e))?;
    let has_defs: Option<String> = db
        .query_row(
            "SELECT name FROM sqlite_master WHERE type = 'table' AND name = 'message_definitions'",
            [],
            |r| r.get(0),
        )
        .optional()
        .map_err(|e| err(path, e))?;
    let mut defs = HashMap::new();
    if has_defs.is_some() {
        let mut stmt = db
            .prepare(
                "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions",
            )
            .map_err(|e| err(path, e))?;
        let rows = stmt
            .query_map([], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, String>(2)?,
                ))
            })
            .map_err(|e| err(path, e))?;
        for row in rows {
            let (ty, enc, text) = row.map_err(|e| err(path, e))?;
            defs.insert(ty, (enc, text));
        }
    }
    Ok((rows, defs))
}

pub(super) fn layout(files: &[PathBuf]) -> Result<Layout<i64>, BagError> {
    Layout::merge(files.iter().map(|path| {
        let (rows, defs) = topics(path)?;
        Ok(rows
            .into_iter()
            .map(|(tid, key)| {
                // No stored definition (rosbag2 before Iron, or IDL): the
                // built-in Humble definitions fill in (Connection::new).
                let text = defs
                    .get(&key.ty)
                    .filter(|(enc, _)| enc == "ros2msg")
                    .map_or_else(String::new, |(_, text)| text.clone());
                let spec = ChannelSpec {
                    topic: key.name,
                    msgtype: key.ty,
                    serialization: key.serialization,
                    definition: Some((text, Dialect::Ros2)),
                };
                (tid, spec)
            })
            .collect())
    }))
}

/// Rows per query page.
const PAGE_ROWS: i64 = 256;

pub(super) fn for_each(
    files: &[PathBuf],
    maps: &[HashMap<i64, u32>],
    wanted: &[u32],
    visit: &mut Visit<'_>,
) -> Result<(), BagError> {
    for (path, map) in files.iter().zip(maps) {
        let topic_ids: Vec<String> = map
            .iter()
            .filter(|(_, c)| wanted.contains(c))
            .map(|(t, _)| t.to_string())
            .collect();
        if topic_ids.is_empty() {
            continue;
        }
        let db = open(path)?;
        // Keyset pagination on (timestamp, id): each page is an index seek.
        let sql = format!(
            "SELECT id, topic_id, timestamp, data FROM messages \
             WHERE topic_id IN ({}) AND (timestamp, id) > (?1, ?2) \
             ORDER BY timestamp, id LIMIT {PAGE_ROWS}",
            topic_ids.join(",")
        );
        let mut stmt = db.prepare(&sql).map_err(|e| err(path, e))?;
        let (mut after_t, mut after_id) = (i64::MIN, i64::MIN);
        loop {
            let mut rows = stmt.query([after_t, after_id]).map_err(|e| err(path, e))?;
            let mut n = 0;
            while let Some(row) = rows.next().map_err(|e| err(path, e))? {
                n += 1;
                let id: i64 = row.get(0).map_err(|e| err(path, e))?;
                let topic: i64 = row.get(1).map_err(|e| err(path, e))?;
                let t: i64 = row.get(2).map_err(|e| err(path, e))?;
                let data = row.get_ref(3).map_err(|e| err(path, e))?;
                let data = data.as_blob().map_err(|e| err(path, e))?;
                (after_t, after_id) = (t, id);
                if let Some(&c) = map.get(&topic)
                    && visit(c, t, data).is_break()
                {
                    return Ok(());
                }
            }
            if n < PAGE_ROWS {
                break;
            }
        }
    }
    Ok(())
}
