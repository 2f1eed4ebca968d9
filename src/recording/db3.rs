//! ROS 2 bags in sqlite3 (`.db3`): tables `topics(id, name, type, serialization_format, …)` and
//! `messages(id, topic_id, timestamp, data)`, read-only.
//!
//! Messages stream in (timestamp, id) order by keyset pages of a few rows, each page one step
//! of a cached prepared statement, so memory holds at most one page of messages whatever the
//! bag's length (a `Rows` cursor cannot live in an iterator next to its own statement).

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use rusqlite::{params, Connection, OpenFlags};

use super::{Message, RecordingError, TopicInfo};

/// Rows fetched per query: bounds memory to this many messages.
const PAGE_ROWS: usize = 16;

const PAGE_SQL: &str = "SELECT id, topic_id, timestamp, \
       CASE WHEN ?3 < 0 OR topic_id = ?3 THEN data END \
     FROM messages \
     WHERE timestamp >= ?1 AND (timestamp > ?1 OR id > ?2) \
     ORDER BY timestamp, id LIMIT ?4";

pub(crate) struct Db3Part {
    pub(crate) path: String,
    conn: Connection,
    /// topic id → (name, type); a bag has a handful of topics.
    topics: BTreeMap<i64, (Arc<str>, Arc<str>)>,
}

impl Db3Part {
    pub(crate) fn open(path: &Path) -> Result<Self, RecordingError> {
        let shown = path.display().to_string();
        let sql = |source| RecordingError::Sqlite {
            path: shown.clone(),
            source,
        };
        let conn = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(sql)?;
        let mut topics = BTreeMap::new();
        {
            let mut stmt = conn
                .prepare("SELECT id, name, type FROM topics ORDER BY id")
                .map_err(sql)?;
            let rows = stmt
                .query_map([], |r| {
                    Ok((
                        r.get::<_, i64>(0)?,
                        r.get::<_, String>(1)?,
                        r.get::<_, String>(2)?,
                    ))
                })
                .map_err(sql)?;
            for row in rows {
                let (id, name, ty) = row.map_err(sql)?;
                topics.insert(id, (Arc::from(name.as_str()), Arc::from(ty.as_str())));
            }
        }
        // Fail now, not mid-stream, when the messages table is missing or malformed.
        conn.prepare_cached(PAGE_SQL).map_err(sql)?;
        Ok(Db3Part {
            path: shown,
            conn,
            topics,
        })
    }

    pub(crate) fn channels(&self) -> Vec<(String, String)> {
        self.topics
            .values()
            .map(|(n, t)| (n.to_string(), t.to_string()))
            .collect()
    }

    /// Counts and time spans from one aggregate query (the timestamp index makes it cheap).
    pub(crate) fn topics(&self) -> Result<Vec<TopicInfo>, RecordingError> {
        let sql = |source| RecordingError::Sqlite {
            path: self.path.clone(),
            source,
        };
        let mut out: BTreeMap<i64, TopicInfo> = self
            .topics
            .iter()
            .map(|(id, (n, t))| (*id, TopicInfo::new(n, t)))
            .collect();
        let mut stmt = self
            .conn
            .prepare(
                "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) \
                 FROM messages GROUP BY topic_id",
            )
            .map_err(sql)?;
        let rows = stmt
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, i64>(2)?,
                    r.get::<_, i64>(3)?,
                ))
            })
            .map_err(sql)?;
        for row in rows {
            let (id, count, first, last) = row.map_err(sql)?;
            let t = out
                .entry(id)
                .or_insert_with(|| TopicInfo::new(&format!("<topic id {id}>"), ""));
            t.count = count as u64;
            t.first_ns = Some(first);
            t.last_ns = Some(last);
        }
        Ok(out.into_values().collect())
    }

    pub(crate) fn messages(&self, topic: Option<&str>, base_index: u64) -> Db3Messages<'_> {
        // An unknown topic id (-2) matches no row but keeps the index counting.
        let topic_id = match topic {
            None => -1,
            Some(t) => self
                .topics
                .iter()
                .find(|(_, (n, _))| &**n == t)
                .map_or(-2, |(id, _)| *id),
        };
        Db3Messages {
            part: self,
            topic_id,
            after: (i64::MIN, i64::MIN),
            page: std::collections::VecDeque::with_capacity(PAGE_ROWS),
            exhausted: false,
            base_index,
            next_index: 0,
        }
    }
}

type Row = (i64, i64, i64, Option<Vec<u8>>);

pub(crate) struct Db3Messages<'a> {
    part: &'a Db3Part,
    topic_id: i64,
    /// Keyset cursor: (timestamp, id) of the last row read.
    after: (i64, i64),
    page: std::collections::VecDeque<Row>,
    exhausted: bool,
    base_index: u64,
    next_index: u64,
}

impl Db3Messages<'_> {
    pub(crate) fn next_index(&self) -> u64 {
        self.base_index + self.next_index
    }

    fn fill(&mut self) -> Result<(), rusqlite::Error> {
        let mut stmt = self.part.conn.prepare_cached(PAGE_SQL)?;
        let rows = stmt.query_map(
            params![self.after.0, self.after.1, self.topic_id, PAGE_ROWS as i64],
            |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)),
        )?;
        for row in rows {
            self.page.push_back(row?);
        }
        if self.page.len() < PAGE_ROWS {
            self.exhausted = true;
        }
        Ok(())
    }
}

impl<'a> Iterator for Db3Messages<'a> {
    type Item = Result<Message<'a>, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if self.page.is_empty() {
                if self.exhausted {
                    return None;
                }
                if let Err(source) = self.fill() {
                    self.exhausted = true;
                    self.page.clear();
                    return Some(Err(RecordingError::Sqlite {
                        path: self.part.path.clone(),
                        source,
                    }));
                }
                if self.page.is_empty() {
                    return None;
                }
            }
            let (id, topic_id, stamp_ns, data) = self.page.pop_front()?;
            self.after = (stamp_ns, id);
            let msg_index = self.base_index + self.next_index;
            self.next_index += 1;
            let Some(data) = data else {
                continue; // another topic's row
            };
            let Some((topic, msg_type)) = self.part.topics.get(&topic_id).cloned() else {
                return Some(Err(RecordingError::Corrupt {
                    path: self.part.path.clone(),
                    msg_index,
                    message: format!(
                        "row id {id} refers to topic id {topic_id}, which the topics table \
                         lacks; skipped"
                    ),
                }));
            };
            return Some(Ok(Message {
                topic,
                msg_type,
                log_time_ns: stamp_ns,
                msg_index,
                data: Cow::Owned(data),
            }));
        }
    }
}
