//! ROS 2 bags in MCAP: memory-mapped, messages streamed chunk by chunk with the `mcap` crate.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use memmap2::Mmap;

use super::{Message, RecordingError, TopicInfo};

pub(crate) struct McapPart {
    pub(crate) path: String,
    map: Mmap,
}

impl McapPart {
    pub(crate) fn open(path: &Path, file: std::fs::File) -> Result<Self, RecordingError> {
        let shown = path.display().to_string();
        // SAFETY: read-only map; a file changed underneath us by another process is outside
        // what this tool supports.
        let map = unsafe { Mmap::map(&file) }.map_err(|source| RecordingError::Io {
            path: shown.clone(),
            source,
        })?;
        mcap::MessageStream::new(&map).map_err(|source| RecordingError::Mcap {
            path: shown.clone(),
            msg_index: 0,
            source,
        })?;
        Ok(McapPart { path: shown, map })
    }

    /// Channels (topic, schema name) from the summary section when the file has one.
    fn summary_channels(&self) -> Vec<(String, String)> {
        match mcap::Summary::read(&self.map) {
            Ok(Some(summary)) => {
                let mut by_id: Vec<_> = summary.channels.values().cloned().collect();
                by_id.sort_by_key(|c| c.id);
                by_id
                    .iter()
                    .map(|c| (c.topic.clone(), schema_name(c)))
                    .collect()
            }
            // No or unreadable summary: the streaming pass still finds every used channel.
            _ => Vec::new(),
        }
    }

    /// (topic, type) of every channel: from the summary when there is one, else from the
    /// channels of the messages that can be read (a truncated file still lists them; its
    /// stream reports where it breaks).
    pub(crate) fn channels(&self) -> Vec<(String, String)> {
        let from_summary = self.summary_channels();
        if !from_summary.is_empty() {
            return from_summary;
        }
        let mut out: Vec<(String, String)> = Vec::new();
        for m in self.messages(None, 0) {
            let Ok(m) = m else { continue };
            if !out.iter().any(|(t, _)| *t == *m.topic) {
                out.push((m.topic.to_string(), m.msg_type.to_string()));
            }
        }
        out
    }

    /// Topics with counts and stamps: one streaming pass over the messages.
    pub(crate) fn topics(&self) -> Result<Vec<TopicInfo>, RecordingError> {
        let mut topics: BTreeMap<String, TopicInfo> = self
            .summary_channels()
            .into_iter()
            .map(|(t, ty)| (t.clone(), TopicInfo::new(&t, &ty)))
            .collect();
        for m in self.messages(None, 0) {
            let m = match m {
                Ok(m) => m,
                Err(e) if e.is_fatal() => return Err(e),
                Err(_) => continue,
            };
            topics
                .entry(m.topic.to_string())
                .or_insert_with(|| TopicInfo::new(&m.topic, &m.msg_type))
                .add(m.log_time_ns);
        }
        Ok(topics.into_values().collect())
    }

    pub(crate) fn messages(&self, topic: Option<&str>, base_index: u64) -> McapMessages<'_> {
        McapMessages {
            path: &self.path,
            stream: mcap::MessageStream::new(&self.map).ok(),
            topic: topic.map(str::to_string),
            base_index,
            next_index: 0,
            names: BTreeMap::new(),
        }
    }
}

impl McapPart {
    /// The messages `keep(topic, type)` accepts, in stream order with their stream indexes
    /// (from `base_index`), read from the summary's chunk index with the chunks decompressed
    /// in parallel (rayon). None when the file has no chunk index, when its chunks do not hold
    /// every message the statistics count, or when anything fails: the caller then streams,
    /// which reports errors where they are.
    pub(crate) fn messages_indexed(
        &self,
        keep: &(dyn Fn(&str, &str) -> bool + Sync),
        base_index: u64,
    ) -> Option<Vec<Message<'static>>> {
        use rayon::prelude::*;
        let summary = mcap::Summary::read(&self.map).ok()??;
        let total = summary.stats.as_ref()?.message_count;
        let mut chunks = summary.chunk_indexes.clone();
        if chunks.is_empty() {
            return None;
        }
        chunks.sort_by_key(|c| c.chunk_start_offset);
        let names: BTreeMap<u16, (Arc<str>, Arc<str>, bool)> = summary
            .channels
            .values()
            .map(|c| {
                let ty = schema_name(c);
                let kept = keep(&c.topic, &ty);
                (c.id, (c.topic.as_str().into(), ty.into(), kept))
            })
            .collect();
        // Per chunk: its message count and the kept messages with their index in the chunk.
        type Kept = Vec<(u64, Message<'static>)>;
        let per_chunk: Vec<(u64, Kept)> = chunks
            .par_iter()
            .map(|index| -> Option<(u64, Kept)> {
                let mut count = 0u64;
                let mut kept = Vec::new();
                for m in summary.stream_chunk(&self.map, index).ok()? {
                    let m = m.ok()?;
                    let (topic, msg_type, wanted) = names.get(&m.channel.id)?;
                    if *wanted {
                        let log_time_ns = i64::try_from(m.log_time).ok()?;
                        kept.push((
                            count,
                            Message {
                                topic: topic.clone(),
                                msg_type: msg_type.clone(),
                                log_time_ns,
                                msg_index: 0,
                                data: Cow::Owned(m.data.into_owned()),
                            },
                        ));
                    }
                    count += 1;
                }
                Some((count, kept))
            })
            .collect::<Option<Vec<_>>>()?;
        if per_chunk.iter().map(|(n, _)| n).sum::<u64>() != total {
            return None;
        }
        let mut out = Vec::new();
        let mut first = base_index;
        for (count, kept) in per_chunk {
            out.extend(kept.into_iter().map(|(k, mut m)| {
                m.msg_index = first + k;
                m
            }));
            first += count;
        }
        Some(out)
    }
}

fn schema_name(c: &mcap::Channel<'_>) -> String {
    c.schema
        .as_ref()
        .map(|s| s.name.clone())
        .unwrap_or_default()
}

pub(crate) struct McapMessages<'a> {
    path: &'a str,
    /// None once a fatal error was reported (or the header was unreadable).
    stream: Option<mcap::MessageStream<'a>>,
    topic: Option<String>,
    base_index: u64,
    next_index: u64,
    /// Interned (topic, type) per channel id: bounded by the number of channels.
    names: BTreeMap<u16, (Arc<str>, Arc<str>)>,
}

impl McapMessages<'_> {
    pub(crate) fn next_index(&self) -> u64 {
        self.base_index + self.next_index
    }
}

impl<'a> Iterator for McapMessages<'a> {
    type Item = Result<Message<'a>, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let stream = self.stream.as_mut()?;
            let msg_index = self.base_index + self.next_index;
            let m = match stream.next()? {
                Ok(m) => m,
                Err(mcap::McapError::UnknownChannel(seq, channel)) => {
                    self.next_index += 1;
                    return Some(Err(RecordingError::Corrupt {
                        path: self.path.to_string(),
                        msg_index,
                        message: format!(
                            "message (sequence {seq}) refers to channel {channel}, which the \
                             file never defines; skipped"
                        ),
                    }));
                }
                Err(source) => {
                    self.stream = None;
                    return Some(Err(RecordingError::Mcap {
                        path: self.path.to_string(),
                        msg_index,
                        source,
                    }));
                }
            };
            self.next_index += 1;
            if self.topic.as_deref().is_some_and(|t| t != m.channel.topic) {
                continue;
            }
            let (topic, msg_type) = self
                .names
                .entry(m.channel.id)
                .or_insert_with(|| {
                    (
                        m.channel.topic.as_str().into(),
                        schema_name(&m.channel).into(),
                    )
                })
                .clone();
            let Ok(log_time_ns) = i64::try_from(m.log_time) else {
                return Some(Err(RecordingError::Corrupt {
                    path: self.path.to_string(),
                    msg_index,
                    message: format!("log time {} ns is past year 2262", m.log_time),
                }));
            };
            // MessageStream hands out owned data (decompressed chunk or copy), one at a time.
            return Some(Ok(Message {
                topic,
                msg_type,
                log_time_ns,
                msg_index,
                data: Cow::Owned(m.data.into_owned()),
            }));
        }
    }
}
