//! ROS 2 bags in MCAP: memory-mapped, messages streamed chunk by chunk with the `mcap` crate.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{Arc, OnceLock};

use memmap2::Mmap;

use super::{Message, Recording, RecordingError, TopicInfo};

pub(crate) struct McapPart {
    pub(crate) path: String,
    map: Mmap,
    /// Per (chunk offset, channel id): the first and last packet stamp of the channel's
    /// Velodyne messages in the chunk, noted by [`McapPart::for_each_indexed`] while it reads
    /// around them; a channel with a message that did not parse has no entry.
    packet_spans: OnceLock<PacketSpans>,
    /// Bytes the message stream may read: [`sound_prefix`], found on the first stream.
    sound_len: OnceLock<usize>,
    /// The summary statistics' message count (None without one), read on the first stream.
    counted: OnceLock<Option<u64>>,
    /// Start offsets of the chunks an indexed pass read whole (every chunk of the chunk
    /// index, set once such a pass succeeded): [`sound_prefix`] need not decompress them.
    verified: OnceLock<std::collections::BTreeSet<u64>>,
}

/// Length of the file up to its first chunk holding a record longer than what is left of
/// the chunk's records (the whole file when there is none). mcap 0.26's chunk
/// reader adds such a length (up to u64::MAX) to 9 and takes it from the records left, both
/// unchecked, and panics (found by fuzz/mcap); cut there, the stream ends with an error
/// where the damage is. A chunk cut off by the end of the file is checked as far as it goes;
/// the chunks starting at `verified` offsets were read whole already and are not checked.
fn sound_prefix(map: &[u8], verified: Option<&std::collections::BTreeSet<u64>>) -> usize {
    use rayon::prelude::*;
    // The chunks (start, body) up to `cut`, checked in parallel below: a compressed one is
    // decompressed to be checked, as long as the stream takes to read it.
    let mut chunks = Vec::new();
    let mut cut = map.len();
    let mut pos = 8; // magic
    while let (Some(&opcode), Some(len)) = (map.get(pos), map.get(pos + 1..pos + 9)) {
        let len = u64::from_le_bytes(len.try_into().expect("8 bytes"));
        let end = usize::try_from(len)
            .ok()
            .and_then(|l| l.checked_add(pos + 9))
            .filter(|&e| e <= map.len());
        if opcode == mcap::records::op::ATTACHMENT
            && end.is_some_and(|e| !attachment_is_sound(&map[pos + 9..e]))
        {
            cut = pos;
            break;
        }
        if opcode == mcap::records::op::CHUNK
            && !verified.is_some_and(|v| v.contains(&(pos as u64)))
        {
            chunks.push((pos, &map[pos + 9..end.unwrap_or(map.len())]));
        }
        match end {
            Some(e) => pos = e,
            // A length that 9 + len overflows: mcap 0.26's linear reader adds it unchecked
            // (found by fuzz/mcap). Cut before it.
            None if usize::try_from(len).map_or(true, |l| l.checked_add(pos + 9).is_none()) => {
                cut = pos;
                break;
            }
            None => break, // a truncated record: the stream reports it
        }
    }
    let first_unsound = chunks
        .par_iter()
        // One buffer per worker for every compressed chunk: no page faults each.
        .map_init(Vec::new, |plain, (_, body)| chunk_is_sound(body, plain))
        .position_first(|sound| !sound);
    first_unsound.map_or(cut, |k| chunks[k].0)
}

/// False when a chunk holds a record that runs past what is left of its records (for a
/// compressed chunk: of its declared uncompressed size), or a compressed chunk declares more
/// than [`ONE_SHOT_LIMIT_BYTES`] uncompressed. mcap 0.26's chunk reader has no record length
/// limit: it reserves `9 + len` bytes before checking them against the chunk (72 PB aborted
/// the process, found by fuzz/mcap), so a compressed chunk is decompressed here once to walk
/// its record headers; the stream decompresses it again.
fn chunk_is_sound(body: &[u8], plain: &mut Vec<u8>) -> bool {
    // start, end time, uncompressed size (u64 each), CRC (u32), compression (u32 length +
    // bytes), records length (u64), records.
    let Some(name_len) = body.get(28..32) else {
        return true; // a short header: mcap reports it
    };
    let name_len = u32::from_le_bytes(name_len.try_into().expect("4 bytes")) as usize;
    let Some(records_at) = name_len.checked_add(32 + 8).filter(|&r| r <= body.len()) else {
        return true;
    };
    let records_len = u64::from_le_bytes(
        body[records_at - 8..records_at]
            .try_into()
            .expect("8 bytes"),
    );
    let records = &body[records_at..];
    if name_len == 0 {
        return records_fit(records, records_len);
    }
    let size = u64::from_le_bytes(body[16..24].try_into().expect("8 bytes"));
    if size > ONE_SHOT_LIMIT_BYTES {
        // mcap reserves the declared uncompressed size up front, unchecked (2.8e18 bytes
        // aborted the process, found by fuzz/mcap).
        return false;
    }
    let compressed = &records[..records
        .len()
        .min(usize::try_from(records_len).unwrap_or(usize::MAX))];
    plain.clear();
    plain.reserve(size as usize); // at most 1 GiB (checked above)
    let name = &body[32..32 + name_len];
    if name == b"zstd"
        && zstd::bulk::Decompressor::new()
            .and_then(|mut z| z.decompress_to_buffer(compressed, plain))
            .is_ok()
    {
        return records_fit(plain, size);
    }
    let decoder = || -> std::io::Result<Box<dyn std::io::Read + '_>> {
        Ok(match name {
            b"zstd" => Box::new(zstd::stream::read::Decoder::new(compressed)?),
            _ => Box::new(lz4::Decoder::new(compressed)?),
        })
    };
    if name != b"zstd" && name != b"lz4" {
        return true; // an unknown compression: mcap refuses the chunk
    }
    plain.clear();
    let whole = decoder()
        .and_then(|d| std::io::Read::read_to_end(&mut std::io::Read::take(d, size), plain));
    if whole.is_err() {
        // Damaged data. mcap asks its decoder for a record header, then for the record: a
        // decoder hands out what it decoded before finding the damage, which one large read
        // loses with the error. Byte by byte, everything decoded before the error is kept
        // (damaged chunks only: slow, but a superset of what the stream sees).
        plain.clear();
        if let Ok(mut d) = decoder() {
            let mut byte = [0u8; 1];
            while (plain.len() as u64) < size {
                match d.read(&mut byte) {
                    Ok(1) => plain.push(byte[0]),
                    _ => break,
                }
            }
        }
    }
    records_fit(plain, size)
}

/// False when a record among `records` (the bytes at hand of a chunk's `left` declared
/// bytes) is longer than what is declared left of them.
fn records_fit(mut rest: &[u8], mut left: u64) -> bool {
    while rest.len() >= 9 && left > 0 {
        let len = u64::from_le_bytes(rest[1..9].try_into().expect("8 bytes"));
        match len.checked_add(9) {
            Some(e) if e <= left => {
                left -= e;
                match usize::try_from(e).ok().and_then(|e| rest.get(e..)) {
                    Some(r) => {
                        if rest[0] == mcap::records::op::ATTACHMENT
                            && !attachment_is_sound(&rest[9..e as usize])
                        {
                            return false;
                        }
                        rest = r;
                    }
                    None => break, // the file ends inside the record: the stream reports it
                }
            }
            _ => return false,
        }
    }
    true
}

/// False when an attachment record's body ends before its CRC although its header parses:
/// mcap 0.26 slices `body[header..len - 4]` unchecked and panics (found by fuzz/mcap). A
/// header that does not parse is left to mcap, which reports it.
fn attachment_is_sound(body: &[u8]) -> bool {
    // log time, create time (u64 each), name, media type (u32 length + UTF-8 each), data
    // length (u64), data, CRC (u32).
    let mut at = 16;
    for _ in 0..2 {
        let Some(n) = body.get(at..at + 4) else {
            return true;
        };
        let n = u32::from_le_bytes(n.try_into().expect("4 bytes")) as usize;
        let Some(text) = at.checked_add(4 + n).and_then(|e| body.get(at + 4..e)) else {
            return true;
        };
        if std::str::from_utf8(text).is_err() {
            return true;
        }
        at += 4 + n;
    }
    body.len() < at + 8 || body.len() >= at + 8 + 4
}

type PacketSpans = BTreeMap<(u64, u16), (i64, i64)>;

impl McapPart {
    pub(crate) fn open(path: &Path, file: std::fs::File) -> Result<Self, RecordingError> {
        let shown = path.display().to_string();
        let map = crate::platform::map_readonly(&file).map_err(|source| RecordingError::Io {
            path: shown.clone(),
            source,
        })?;
        mcap::MessageStream::new(&map).map_err(|source| RecordingError::Mcap {
            path: shown.clone(),
            msg_index: 0,
            source,
        })?;
        Ok(McapPart {
            path: shown,
            map,
            packet_spans: OnceLock::new(),
            sound_len: OnceLock::new(),
            counted: OnceLock::new(),
            verified: OnceLock::new(),
        })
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

    /// (first, last) message log time from the summary's statistics, ns.
    pub(crate) fn summary_time_span_ns(&self) -> Option<(i64, i64)> {
        let summary = mcap::Summary::read(&self.map).ok()??;
        let st = summary.stats.as_ref()?;
        if st.message_count == 0 {
            return None;
        }
        Some((
            i64::try_from(st.message_start_time).ok()?,
            i64::try_from(st.message_end_time).ok()?,
        ))
    }

    /// Topics with counts and stamps: from the chunk index (chunks read in parallel, records
    /// borrowed) when every chunk reads and the summary's count agrees, else one streaming
    /// pass over the messages, which reports the damage.
    pub(crate) fn topics(&self) -> Result<Vec<TopicInfo>, RecordingError> {
        let mut topics: BTreeMap<String, TopicInfo> = self
            .summary_channels()
            .into_iter()
            .map(|(t, ty)| (t.clone(), TopicInfo::new(&t, &ty)))
            .collect();
        if let Some(indexed) = self.topics_indexed() {
            for t in indexed {
                topics
                    .entry(t.name.clone())
                    .or_insert_with(|| TopicInfo::new(&t.name, &t.msg_type))
                    .merge(&t);
            }
            return Ok(topics.into_values().collect());
        }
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
        let sound = *self
            .sound_len
            .get_or_init(|| sound_prefix(&self.map, self.verified.get()));
        McapMessages {
            path: &self.path,
            // The indexed passes check every chunk's CRC; so must the stream they fall back
            // to when one fails, or a corrupt chunk would be read as if it were sound.
            stream: mcap::MessageStream::new_with_options(
                &self.map[..sound],
                mcap::read::Options::ValidateChunkCrcs.into(),
            )
            .ok(),
            topic: topic.map(str::to_string),
            base_index,
            next_index: 0,
            names: BTreeMap::new(),
            // Once per file: a summary's chunk index is parsed whole, and every pass streams.
            counted: *self.counted.get_or_init(|| {
                mcap::Summary::read(&self.map)
                    .ok()
                    .flatten()
                    .and_then(|s| s.stats.map(|st| st.message_count))
            }),
        }
    }
}

impl McapPart {
    /// Per channel of the summary: its topic with the count and stamps of its messages, read
    /// from every chunk of the chunk index in parallel; None when the file has no chunk
    /// index or statistics, a chunk fails, a record names an unknown channel or the
    /// statistics count other than the chunks hold.
    fn topics_indexed(&self) -> Option<Vec<TopicInfo>> {
        use rayon::prelude::*;
        let summary = mcap::Summary::read(&self.map).ok()??;
        let total = summary.stats.as_ref()?.message_count;
        if summary.chunk_indexes.is_empty() {
            return None;
        }
        let per_channel = |summary: &mcap::Summary, index: &mcap::records::ChunkIndex| {
            let mut seen = BTreeMap::<u16, TopicInfo>::new();
            let mut ok = true;
            let read = for_each_chunk_message(summary, &self.map, index, &mut |m| {
                let (Some(channel), Ok(stamp_ns)) = (
                    summary.channels.get(&m.channel_id),
                    i64::try_from(m.log_time),
                ) else {
                    ok = false;
                    return false;
                };
                seen.entry(m.channel_id)
                    .or_insert_with(|| TopicInfo::new(&channel.topic, &schema_name(channel)))
                    .add(stamp_ns);
                true
            });
            (read.is_ok() && ok).then_some(seen)
        };
        let seen = summary
            .chunk_indexes
            .par_iter()
            .map(|index| per_channel(&summary, index))
            .try_reduce(BTreeMap::new, |mut a, b| {
                for (channel, t) in b {
                    match a.entry(channel) {
                        std::collections::btree_map::Entry::Occupied(mut e) => {
                            e.get_mut().merge(&t)
                        }
                        std::collections::btree_map::Entry::Vacant(e) => {
                            e.insert(t);
                        }
                    }
                }
                Some(a)
            })?;
        let read: u64 = seen.values().map(|t| t.count).sum();
        if read != total {
            return None;
        }
        self.note_verified(&summary);
        Some(seen.into_values().collect())
    }

    /// Notes that every chunk of `summary`'s chunk index was read whole.
    fn note_verified(&self, summary: &mcap::Summary) {
        let _ = self.verified.set(
            summary
                .chunk_indexes
                .iter()
                .map(|c| c.chunk_start_offset)
                .collect(),
        );
    }

    /// Passes the messages `keep(topic, type)` accepts to `f`, in chunk order, with their
    /// stream index counted from `base_index`. Chunks are decompressed in parallel, a batch of
    /// [`CHUNKS_PER_BATCH`] at a time, and a batch is handed on only once all of it read: what
    /// is held at once does not grow with the recording. On the way it notes each chunk's
    /// Velodyne packet stamps (see `packet_spans`).
    pub(crate) fn for_each_indexed(
        &self,
        keep: &(dyn Fn(&str, &str) -> bool + Sync),
        base_index: u64,
        f: &mut dyn FnMut(Message<'static>),
    ) -> IndexedRead {
        self.for_each_indexed_in(keep, base_index, CHUNKS_PER_BATCH, f)
    }

    /// [`McapPart::for_each_indexed`] with `batch` chunks decompressed at a time.
    fn for_each_indexed_in(
        &self,
        keep: &(dyn Fn(&str, &str) -> bool + Sync),
        base_index: u64,
        batch: usize,
        f: &mut dyn FnMut(Message<'static>),
    ) -> IndexedRead {
        use rayon::prelude::*;
        let Ok(Some(summary)) = mcap::Summary::read(&self.map) else {
            return IndexedRead::Unindexed;
        };
        let Some(total) = summary.stats.as_ref().map(|s| s.message_count) else {
            return IndexedRead::Unindexed;
        };
        let mut chunks = summary.chunk_indexes.clone();
        if chunks.is_empty() {
            return IndexedRead::Unindexed;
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
        // Per chunk: its message count, the kept messages with their index in the chunk and
        // the packet-stamp spans of its Velodyne channels (None: one did not parse).
        type Kept = Vec<(u64, Message<'static>)>;
        type Spans = BTreeMap<u16, Option<(i64, i64)>>;
        let read_chunk = |index: &mcap::records::ChunkIndex| -> Option<(u64, Kept, Spans)> {
            let mut count = 0u64;
            let mut kept = Vec::new();
            let mut spans = Spans::new();
            let mut ok = true;
            let read = for_each_chunk_message(&summary, &self.map, index, &mut |m| {
                let Some((topic, msg_type, wanted)) = names.get(&m.channel_id) else {
                    ok = false;
                    return false;
                };
                if !*wanted && Recording::is_lidar_type(msg_type) {
                    let span = super::packet_stamp_span(msg_type, m.data);
                    let entry = spans.entry(m.channel_id).or_insert(span);
                    *entry = entry.zip(span).map(|(a, b)| super::span_union(a, b));
                }
                if *wanted {
                    let Ok(log_time_ns) = i64::try_from(m.log_time) else {
                        ok = false;
                        return false;
                    };
                    kept.push((
                        count,
                        Message {
                            topic: topic.clone(),
                            msg_type: msg_type.clone(),
                            log_time_ns,
                            msg_index: 0,
                            data: Cow::Owned(m.data.to_vec()),
                        },
                    ));
                }
                count += 1;
                true
            });
            (read.is_ok() && ok).then_some((count, kept, spans))
        };
        let mut spans = PacketSpans::new();
        let mut read = 0u64;
        let mut rest = &chunks[..];
        while !rest.is_empty() {
            // Up to `batch` chunks, fewer when their records pass BATCH_BYTES.
            let mut n = 0;
            let mut bytes = 0u64;
            while n < rest.len() && n < batch.max(1) && (n == 0 || bytes < BATCH_BYTES) {
                bytes = bytes.saturating_add(rest[n].uncompressed_size);
                n += 1;
            }
            let (batch, tail) = rest.split_at(n);
            rest = tail;
            let Some(per_chunk) = batch.par_iter().map(read_chunk).collect::<Option<Vec<_>>>()
            else {
                return IndexedRead::Failed { read };
            };
            for (index, (count, kept, chunk_spans)) in batch.iter().zip(per_chunk) {
                spans.extend(chunk_spans.into_iter().filter_map(|(channel, span)| {
                    span.map(|s| ((index.chunk_start_offset, channel), s))
                }));
                for (k, mut m) in kept {
                    m.msg_index = base_index + read + k;
                    f(m);
                }
                read += count;
            }
        }
        if read == total {
            // A second call reads the same file to the same spans.
            let _ = self.packet_spans.set(spans);
            self.note_verified(&summary);
        }
        IndexedRead::Done { read, total }
    }
}

/// Chunks decompressed in parallel before their messages are handed on: enough to keep
/// every core busy, few enough that the kept messages of a batch stay small.
const CHUNKS_PER_BATCH: usize = 64;
/// A batch also ends once its chunks hold this many bytes uncompressed (a bag of only small
/// topics keeps most of what it reads).
const BATCH_BYTES: u64 = 32 << 20;

/// How [`McapPart::for_each_indexed`] ended.
pub(crate) enum IndexedRead {
    /// No usable summary or chunk index: nothing was handed on.
    Unindexed,
    /// Every chunk read, `read` messages in all (kept or not); the summary counts `total`.
    Done { read: u64, total: u64 },
    /// A chunk failed to read after the first `read` messages of the part (kept or not) were
    /// handed on: the rest must be streamed.
    Failed { read: u64 },
}

/// Largest chunk decompressed in one buffer; larger ones (or a corrupt size) stream.
const ONE_SHOT_LIMIT_BYTES: u64 = 1 << 30;

/// One message record of a chunk: its channel id (unchecked), header fields and payload.
struct ChunkMessage<'b> {
    channel_id: u16,
    sequence: u32,
    log_time: u64,
    data: &'b [u8],
}

/// Calls `f` with each message record of the chunk `index` points at, in record order, until
/// it returns false. zstd and uncompressed chunks are decompressed in one call into one
/// buffer and their records borrowed from it: `Summary::stream_chunk` feeds zstd through a
/// small window and copies every record out, which made decompression a fifth of a labelling
/// run's CPU. Other compressions (lz4) go through `stream_chunk`. The uncompressed CRC is
/// checked when the chunk has one, as `stream_chunk` does. Records of unknown channels are
/// passed on: the caller names them.
fn for_each_chunk_message(
    summary: &mcap::Summary,
    map: &[u8],
    index: &mcap::records::ChunkIndex,
    f: &mut dyn FnMut(ChunkMessage<'_>) -> bool,
) -> mcap::McapResult<()> {
    use mcap::records::{op, Record};
    use mcap::McapError;
    let start = usize::try_from(index.chunk_start_offset).map_err(|_| McapError::BadIndex)?;
    let end = index
        .chunk_start_offset
        .checked_add(index.chunk_length)
        .and_then(|e| usize::try_from(e).ok())
        .filter(|&e| e <= map.len() && start.saturating_add(9) <= e)
        .ok_or(McapError::BadIndex)?;
    // The record's own opcode and length must agree with the index: a damaged record
    // prefix is damage, even where the index alone could still read the chunk.
    let declared_len = u64::from_le_bytes(map[start + 1..start + 9].try_into().expect("8 bytes"));
    if map[start] != op::CHUNK || declared_len != (end - start - 9) as u64 {
        return Err(McapError::BadIndex);
    }
    let (header, data) = match mcap::parse_record(op::CHUNK, &map[start + 9..end])? {
        Record::Chunk { header, data } => (header, data),
        _ => return Err(McapError::BadIndex),
    };
    let owned;
    let records: &[u8] = match header.compression.as_str() {
        "" => &data,
        "zstd" if header.uncompressed_size <= ONE_SHOT_LIMIT_BYTES => {
            // At most 1 GiB (the guard above): fits any usize.
            owned = zstd::bulk::decompress(&data, header.uncompressed_size as usize)
                .map_err(|e| McapError::DecompressionError(e.to_string()))?;
            &owned
        }
        _ => {
            // mcap's chunk reader reserves a record's declared length unchecked.
            if !chunk_is_sound(&map[start + 9..end], &mut Vec::new()) {
                return Err(McapError::DecompressionError(
                    "a record runs past the chunk's uncompressed size".into(),
                ));
            }
            for m in summary.stream_chunk(map, index)? {
                let cm = match &m {
                    Ok(m) => ChunkMessage {
                        channel_id: m.channel.id,
                        sequence: m.sequence,
                        log_time: m.log_time,
                        data: &m.data,
                    },
                    Err(McapError::UnknownChannel(sequence, channel_id)) => ChunkMessage {
                        channel_id: *channel_id,
                        sequence: *sequence,
                        log_time: 0,
                        data: &[],
                    },
                    Err(_) => return m.map(|_| ()),
                };
                if !f(cm) {
                    break;
                }
            }
            return Ok(());
        }
    };
    if records.len() as u64 != header.uncompressed_size {
        return Err(McapError::DecompressionError(format!(
            "chunk holds {} bytes, its header says {}",
            records.len(),
            header.uncompressed_size
        )));
    }
    if header.uncompressed_crc != 0 {
        let calculated = crc32fast::hash(records);
        if calculated != header.uncompressed_crc {
            return Err(McapError::BadChunkCrc {
                saved: header.uncompressed_crc,
                calculated,
            });
        }
    }
    let mut rest = records;
    while !rest.is_empty() {
        if rest.len() < 9 {
            return Err(McapError::UnexpectedEoc);
        }
        let opcode = rest[0];
        let len = u64::from_le_bytes(rest[1..9].try_into().expect("8 bytes"));
        let body_end = usize::try_from(len)
            .ok()
            .and_then(|l| l.checked_add(9))
            .filter(|&e| e <= rest.len())
            .ok_or(McapError::UnexpectedEoc)?;
        let body = &rest[9..body_end];
        rest = &rest[body_end..];
        if opcode == op::ATTACHMENT && !attachment_is_sound(body) {
            // The stream would panic on it (see `attachment_is_sound`): a chunk read here
            // whole must be one the stream can read.
            return Err(McapError::UnexpectedEoc);
        }
        if opcode != op::MESSAGE {
            continue;
        }
        let Record::Message { header, data } = mcap::parse_record(op::MESSAGE, body)? else {
            return Err(McapError::UnexpectedEoc);
        };
        let Cow::Borrowed(data) = data else {
            return Err(McapError::UnexpectedEoc);
        };
        let go_on = f(ChunkMessage {
            channel_id: header.channel_id,
            sequence: header.sequence,
            log_time: header.log_time,
            data,
        });
        if !go_on {
            break;
        }
    }
    Ok(())
}

/// One chunk of an indexed MCAP file, from its chunk index and message indexes.
struct PlannedChunk {
    index: mcap::records::ChunkIndex,
    /// Messages in the chunk (all channels).
    messages: u64,
    /// Messages of the selected topic in the chunk.
    selected: u64,
    /// First and last packet stamp of those messages, when every one of them parsed.
    span: Option<(i64, i64)>,
}

/// The first and last packet stamp of a chunk's Velodyne messages → true when none of its
/// packets is needed.
pub type SkipSpan<'a> = dyn Fn(i64, i64) -> bool + 'a;

impl McapPart {
    /// The Velodyne messages of `topic` chunk by chunk from the summary's chunk index, in
    /// stream order, without decompressing the chunks whose packet-stamp span `skip` rejects
    /// (asked as each chunk is reached). The spans are those [`McapPart::messages_indexed`]
    /// noted; a chunk without one is read. None when there are none yet, when the file has
    /// no message indexes, or when these do not account for every message the statistics
    /// count: the caller then streams.
    pub(crate) fn messages_skipping<'a>(
        &'a self,
        topic: &str,
        base_index: u64,
        skip: &'a SkipSpan<'a>,
    ) -> Option<SkippingMessages<'a>> {
        let spans = self.packet_spans.get()?;
        let mut summary = mcap::Summary::read(&self.map).ok()??;
        let total = summary.stats.as_ref()?.message_count;
        // Moved into the plan (held for the whole pass, a few hundred bytes a chunk), their
        // message index offsets dropped once read.
        let indexes = std::mem::take(&mut summary.chunk_indexes);
        let mut chunks = Vec::with_capacity(indexes.len());
        for mut index in indexes {
            let per_channel = summary.read_message_indexes(&self.map, &index).ok()?;
            let mut messages = 0u64;
            let mut selected = 0u64;
            let mut span: Option<Option<(i64, i64)>> = None;
            for (channel, entries) in &per_channel {
                messages += entries.len() as u64;
                if channel.topic == topic && !entries.is_empty() {
                    selected += entries.len() as u64;
                    let s = spans.get(&(index.chunk_start_offset, channel.id)).copied();
                    span = Some(match span {
                        None => s,
                        Some(t) => t.zip(s).map(|(a, b)| super::span_union(a, b)),
                    });
                }
            }
            index.message_index_offsets.clear();
            chunks.push(PlannedChunk {
                index,
                messages,
                selected,
                span: span.flatten(),
            });
        }
        if chunks.is_empty() || chunks.iter().map(|c| c.messages).sum::<u64>() != total {
            return None;
        }
        chunks.sort_by_key(|c| c.index.chunk_start_offset);
        let names = summary
            .channels
            .values()
            .map(|c| (c.id, (c.topic.as_str().into(), schema_name(c).into())))
            .collect();
        Some(SkippingMessages {
            part: self,
            summary,
            chunks,
            next_chunk: 0,
            topic: topic.to_string(),
            names,
            first_index: base_index,
            pending: std::collections::VecDeque::new(),
            skip,
            skipped: 0,
            done: false,
            end_index: base_index + total,
        })
    }
}

/// [`McapPart::messages_skipping`]: holds one decompressed chunk's selected messages.
pub(crate) struct SkippingMessages<'a> {
    part: &'a McapPart,
    summary: mcap::Summary,
    chunks: Vec<PlannedChunk>,
    next_chunk: usize,
    topic: String,
    names: BTreeMap<u16, (Arc<str>, Arc<str>)>,
    /// Stream index of the first message of chunk `next_chunk`.
    first_index: u64,
    pending: std::collections::VecDeque<Result<Message<'static>, RecordingError>>,
    skip: &'a SkipSpan<'a>,
    skipped: u64,
    done: bool,
    end_index: u64,
}

impl SkippingMessages<'_> {
    /// Stream index after this part: the chunks account for every message.
    pub(crate) fn next_index(&self) -> u64 {
        self.end_index
    }

    /// Messages of the selected topic in the chunks skipped so far.
    pub(crate) fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Decompress chunk `k` into `pending`; false on a fatal error (also queued).
    fn load(&mut self, k: usize) -> bool {
        let chunk = &self.chunks[k];
        let path = &self.part.path;
        let (first_index, topic, names) = (self.first_index, &self.topic, &self.names);
        let pending = &mut self.pending;
        let mut i = 0u64;
        let read = for_each_chunk_message(&self.summary, &self.part.map, &chunk.index, &mut |m| {
            let msg_index = first_index + i;
            i += 1;
            let Some((t, msg_type)) = names.get(&m.channel_id) else {
                pending.push_back(Err(unknown_channel(
                    path,
                    msg_index,
                    m.sequence,
                    m.channel_id,
                )));
                return true;
            };
            if **t != **topic {
                return true;
            }
            pending.push_back(log_time_ns(path, msg_index, m.log_time).map(|log_time_ns| {
                Message {
                    topic: t.clone(),
                    msg_type: msg_type.clone(),
                    log_time_ns,
                    msg_index,
                    data: Cow::Owned(m.data.to_vec()),
                }
            }));
            true
        });
        match read {
            Ok(()) => true,
            Err(source) => {
                pending.push_back(Err(RecordingError::Mcap {
                    path: path.clone(),
                    msg_index: first_index + i,
                    source,
                }));
                false
            }
        }
    }
}

impl Iterator for SkippingMessages<'_> {
    type Item = Result<Message<'static>, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(m) = self.pending.pop_front() {
                return Some(m);
            }
            if self.done || self.next_chunk >= self.chunks.len() {
                return None;
            }
            let k = self.next_chunk;
            let c = &self.chunks[k];
            let unneeded = c.span.is_some_and(|(a, b)| (self.skip)(a, b));
            let needed = c.selected > 0 && !unneeded;
            if c.selected > 0 && unneeded {
                self.skipped += c.selected;
            }
            if needed && !self.load(k) {
                self.done = true;
            }
            self.first_index += self.chunks[k].messages;
            self.next_chunk += 1;
        }
    }
}

/// A message naming a channel the file never defines: skipped, not fatal.
fn unknown_channel(path: &str, msg_index: u64, seq: u32, channel: u16) -> RecordingError {
    RecordingError::Corrupt {
        path: path.to_string(),
        msg_index,
        message: format!(
            "message (sequence {seq}) refers to channel {channel}, which the file never \
             defines; skipped"
        ),
    }
}

/// A message's log time as signed ns since the epoch.
fn log_time_ns(path: &str, msg_index: u64, log_time: u64) -> Result<i64, RecordingError> {
    i64::try_from(log_time).map_err(|_| RecordingError::Corrupt {
        path: path.to_string(),
        msg_index,
        message: format!("log time {log_time} ns is past year 2262"),
    })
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
    /// The summary statistics' message count, compared once the stream ends: a record the
    /// linear reader cannot take for a chunk or a message (a damaged opcode reads as a
    /// record of a later MCAP version, which readers must skip) hides its messages.
    counted: Option<u64>,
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
            let Some(next) = stream.next() else {
                self.stream = None;
                let counted = self.counted.filter(|&n| n > self.next_index)?;
                return Some(Err(RecordingError::Corrupt {
                    path: self.path.to_string(),
                    msg_index,
                    message: format!(
                        "the summary counts {counted} messages, the file's records hold {}: \
                         {} lost in records that do not read as chunks or messages",
                        self.next_index,
                        counted - self.next_index
                    ),
                }));
            };
            let m = match next {
                Ok(m) => m,
                Err(mcap::McapError::UnknownChannel(seq, channel)) => {
                    self.next_index += 1;
                    return Some(Err(unknown_channel(self.path, msg_index, seq, channel)));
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
            let log_time_ns = match log_time_ns(self.path, msg_index, m.log_time) {
                Ok(t) => t,
                Err(e) => return Some(Err(e)),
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

#[cfg(test)]
mod tests {
    use super::super::{velodyne_msgs, PACKET_TYPE};
    use super::*;

    const MS: i64 = 1_000_000;

    /// VelodynePacket messages on /a every 10 ms (stamped 5 ms before their log time) and
    /// other messages on /b every 25 ms, over 2 s, in chunks of about 4 KB.
    fn small_chunks(indexes: bool) -> (tempfile::NamedTempFile, McapPart) {
        small_chunks_with(mcap::WriteOptions::new().emit_message_indexes(indexes))
    }

    fn small_chunks_with(options: mcap::WriteOptions) -> (tempfile::NamedTempFile, McapPart) {
        let tmp = tempfile::NamedTempFile::new().unwrap();
        let mut w = options
            .chunk_size(Some(4000))
            .create(std::io::BufWriter::new(tmp.reopen().unwrap()))
            .unwrap();
        let lidar = w.add_schema(PACKET_TYPE, "ros2msg", b"").unwrap();
        let other = w.add_schema("t/msg/X", "ros2msg", b"").unwrap();
        let a = w.add_channel(lidar, "/a", "cdr", &BTreeMap::new()).unwrap();
        let b = w.add_channel(other, "/b", "cdr", &BTreeMap::new()).unwrap();
        let mut events: Vec<(i64, u16)> = (0..200).map(|i| (i * 10 * MS, a)).collect();
        events.extend((0..80).map(|i| (i * 25 * MS + 1, b)));
        events.sort();
        for (seq, (t, ch)) in events.into_iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: seq as u32,
                log_time: t as u64,
                publish_time: t as u64,
            };
            let mut data = vec![0u8, 1, 0, 0];
            let stamp = t - 5 * MS;
            data.extend((stamp.div_euclid(1_000_000_000) as i32).to_le_bytes());
            data.extend((stamp.rem_euclid(1_000_000_000) as u32).to_le_bytes());
            let mut payload = [0u8; 1206];
            payload[..4].copy_from_slice(&(seq as u32).to_le_bytes());
            data.extend(payload);
            w.write_to_known_channel(&header, &data).unwrap();
        }
        w.finish().unwrap();
        drop(w);
        let part = McapPart::open(tmp.path(), tmp.reopen().unwrap()).unwrap();
        (tmp, part)
    }

    /// (stream index, packet stamp, payload).
    type Row = (u64, i64, Vec<u8>);
    fn rows<'a>(it: impl Iterator<Item = Result<Message<'a>, RecordingError>>) -> Vec<Row> {
        it.map(|m| {
            let m = m.unwrap();
            assert_eq!(&*m.topic, "/a");
            let (stamp, _) = velodyne_msgs::parse_packet(&m.data).unwrap();
            (m.msg_index, stamp, m.data.to_vec())
        })
        .collect()
    }

    fn inputs_pass(part: &McapPart) {
        let keep = |_: &str, ty: &str| !Recording::is_lidar_type(ty);
        let mut kept = 0;
        let read = part.for_each_indexed(&keep, 0, &mut |_| kept += 1);
        assert!(matches!(
            read,
            IndexedRead::Done {
                read: 280,
                total: 280
            }
        ));
        assert_eq!(kept, 80);
    }

    /// Topics read from the chunk index equal those of one streaming pass, zstd and lz4, and
    /// mark every chunk read whole, which the stream's soundness check then skips.
    #[test]
    fn indexed_topics_equal_the_stream() {
        for compression in [
            Some(mcap::Compression::Zstd),
            Some(mcap::Compression::Lz4),
            None,
        ] {
            let (_tmp, part) =
                small_chunks_with(mcap::WriteOptions::new().compression(compression));
            let mut streamed: BTreeMap<String, TopicInfo> = BTreeMap::new();
            for m in part.messages(None, 0) {
                let m = m.unwrap();
                streamed
                    .entry(m.topic.to_string())
                    .or_insert_with(|| TopicInfo::new(&m.topic, &m.msg_type))
                    .add(m.log_time_ns);
            }
            assert!(part.verified.get().is_none());
            let indexed = part.topics_indexed().expect("indexed");
            let as_rows = |t: &TopicInfo| {
                (
                    t.name.clone(),
                    t.msg_type.clone(),
                    t.count,
                    t.first_ns,
                    t.last_ns,
                )
            };
            assert_eq!(
                indexed.iter().map(as_rows).collect::<Vec<_>>(),
                streamed.values().map(as_rows).collect::<Vec<_>>(),
                "{compression:?}"
            );
            assert_eq!(indexed.iter().map(|t| t.count).sum::<u64>(), 280);
            let verified = part.verified.get().expect("noted");
            assert!(verified.len() > 10, "{}", verified.len());
            assert_eq!(sound_prefix(&part.map, Some(verified)), part.map.len());
        }
    }

    /// (stream index, topic, payload) of what `for_each_indexed_in` hands on.
    fn indexed(part: &McapPart, batch: usize) -> (Vec<(u64, String, Vec<u8>)>, IndexedRead) {
        let keep = |t: &str, _: &str| t == "/b";
        let mut got = Vec::new();
        let read = part.for_each_indexed_in(&keep, 5, batch, &mut |m| {
            got.push((m.msg_index, m.topic.to_string(), m.data.to_vec()))
        });
        (got, read)
    }

    /// The part's chunk indexes in file order.
    fn chunks_in_order(part: &McapPart) -> Vec<mcap::records::ChunkIndex> {
        let mut chunks = mcap::Summary::read(&part.map)
            .unwrap()
            .unwrap()
            .chunk_indexes;
        chunks.sort_by_key(|c| c.chunk_start_offset);
        chunks
    }

    /// The stream's /b messages (the oracle of the indexed reads), indexes from 5.
    fn streamed_b(part: &McapPart) -> Vec<(u64, String, Vec<u8>)> {
        part.messages(None, 5)
            .map(|m| m.unwrap())
            .filter(|m| &*m.topic == "/b")
            .map(|m| (m.msg_index, m.topic.to_string(), m.data.to_vec()))
            .collect()
    }

    #[test]
    fn batched_indexed_reads_hand_on_what_the_stream_holds_in_its_order() {
        let (_tmp, part) = small_chunks(true);
        let chunks = mcap::Summary::read(&part.map)
            .unwrap()
            .unwrap()
            .chunk_indexes
            .len();
        assert!(chunks > 40, "{chunks} chunks");
        let streamed = streamed_b(&part);
        assert_eq!(streamed.len(), 80);
        for batch in [1, 3, 7, 64, chunks, 10 * chunks] {
            let (got, read) = indexed(&part, batch);
            assert_eq!(got, streamed, "batch {batch}");
            assert!(matches!(
                read,
                IndexedRead::Done {
                    read: 280,
                    total: 280
                }
            ));
        }
    }

    #[test]
    fn a_recording_damaged_past_the_first_batch_reads_as_its_stream() {
        let (tmp, part) = small_chunks(true);
        let chunks = chunks_in_order(&part);
        assert!(
            chunks.len() > CHUNKS_PER_BATCH + 2,
            "{} chunks",
            chunks.len()
        );
        drop(part);
        let mut bytes = std::fs::read(tmp.path()).unwrap();
        let c = &chunks[CHUNKS_PER_BATCH + 1];
        let mid = (c.chunk_start_offset + c.chunk_length / 2) as usize;
        bytes[mid] ^= 0x5a;
        bytes[mid + 1] ^= 0x5a;
        let path = tmp.path().with_extension("mcap");
        std::fs::write(&path, &bytes).unwrap();
        let rec = crate::recording::open(&path).unwrap();
        type Item = Result<(u64, String, Vec<u8>), String>;
        let row = |m: Result<Message<'_>, RecordingError>| -> Item {
            m.map(|m| (m.msg_index, m.topic.to_string(), m.data.to_vec()))
                .map_err(|e| e.to_string())
        };
        let keep = |t: &str, _: &str| t == "/b";
        let mut got: Vec<Item> = Vec::new();
        let indexed = rec.for_each_kept(&keep, &mut |m| got.push(row(m)));
        assert!(!indexed, "the damaged part must have been streamed");
        // The oracle: the whole stream, filtered; the damage shows as its errors.
        let want: Vec<Item> = rec
            .messages(None)
            .unwrap()
            .filter(|m| m.as_ref().map_or(true, |m| &*m.topic == "/b"))
            .map(row)
            .collect();
        assert!(want.iter().any(Result::is_err));
        assert_eq!(got, want);
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn a_chunk_hidden_by_a_damaged_opcode_is_counted_by_the_stream() {
        let (tmp, part) = small_chunks(true);
        let chunks = chunks_in_order(&part);
        let sound = part.messages(None, 0).count();
        assert_eq!(sound, 280, "a sound file ends without an error");
        drop(part);
        let mut bytes = std::fs::read(tmp.path()).unwrap();
        // Opcode 0x7f is no record this MCAP version defines: linear readers skip it.
        bytes[chunks[10].chunk_start_offset as usize] = 0x7f;
        std::fs::write(tmp.path(), &bytes).unwrap();
        let part = McapPart::open(tmp.path(), tmp.reopen().unwrap()).unwrap();
        let items: Vec<_> = part.messages(None, 0).collect();
        let read = items.iter().filter(|m| m.is_ok()).count();
        assert!(read < 280, "the hidden chunk's messages are not read");
        let errors: Vec<String> = items
            .iter()
            .filter_map(|m| m.as_ref().err().map(|e| e.to_string()))
            .collect();
        assert_eq!(errors.len(), 1, "{errors:?}");
        assert!(
            errors[0].contains(&format!("{} lost", 280 - read)),
            "{}",
            errors[0]
        );
    }

    #[test]
    fn a_damaged_chunk_stops_the_batches_after_the_last_whole_batch() {
        let (tmp, part) = small_chunks(true);
        let chunks = chunks_in_order(&part);
        let streamed = streamed_b(&part);
        drop(part);
        // Chunk 25's opcode no longer says "chunk": batches of 10 read chunks 0–19 only.
        let mut bytes = std::fs::read(tmp.path()).unwrap();
        bytes[chunks[25].chunk_start_offset as usize] = 0x7f;
        std::fs::write(tmp.path(), &bytes).unwrap();
        let part = McapPart::open(tmp.path(), tmp.reopen().unwrap()).unwrap();
        let (got, read) = indexed(&part, 10);
        let IndexedRead::Failed { read } = read else {
            panic!("the damaged chunk was not noticed");
        };
        // What was handed on is the stream's prefix up to the first message of chunk 20.
        assert!(read > 0);
        let prefix: Vec<_> = streamed
            .iter()
            .filter(|r| r.0 < 5 + read)
            .cloned()
            .collect();
        assert_eq!(got, prefix);
        assert!(got.len() < streamed.len());
    }

    #[test]
    fn skipped_chunks_leave_the_rest_of_the_stream_as_streamed() {
        let (_tmp, part) = small_chunks(true);
        // Needed: packets stamped up to 0.5 s and from 1.2 s on.
        let skip = |a: i64, b: i64| a > 500 * MS && b < 1200 * MS;
        // No spans before the inputs pass noted them: the caller streams.
        assert!(part.messages_skipping("/a", 7, &skip).is_none());
        inputs_pass(&part);
        let streamed = rows(part.messages(Some("/a"), 7));
        assert_eq!(streamed.len(), 200);
        let mut it = part.messages_skipping("/a", 7, &skip).unwrap();
        let got = rows(&mut it);
        // Every needed packet is there with its stream index; nothing else is invented.
        assert!(streamed
            .iter()
            .filter(|r| !skip(r.1, r.1))
            .all(|r| got.contains(r)));
        assert!(got.iter().all(|r| streamed.contains(r)));
        // What is missing lies in the skipped span, in whole chunks, counted.
        let missing: Vec<&Row> = streamed.iter().filter(|r| !got.contains(r)).collect();
        assert!(missing.iter().all(|r| skip(r.1, r.1)));
        assert!(missing.len() > 30, "{} skipped", missing.len());
        assert_eq!(it.skipped(), missing.len() as u64);
        assert_eq!(it.next_index(), 7 + 280);
        // A filter that skips nothing reads everything.
        let all = rows(part.messages_skipping("/a", 7, &|_, _| false).unwrap());
        assert_eq!(all, streamed);
    }

    /// (channel, sequence, log time, payload) of every message of every chunk, through
    /// `for_each_chunk_message` and through mcap's `stream_chunk` (the oracle).
    type Record = (u16, u32, u64, Vec<u8>);
    fn both_readers(part: &McapPart) -> (Vec<Record>, Vec<Record>) {
        let summary = mcap::Summary::read(&part.map).unwrap().unwrap();
        let (mut ours, mut theirs) = (Vec::new(), Vec::new());
        for index in &summary.chunk_indexes {
            for_each_chunk_message(&summary, &part.map, index, &mut |m| {
                ours.push((m.channel_id, m.sequence, m.log_time, m.data.to_vec()));
                true
            })
            .unwrap();
            for m in summary.stream_chunk(&part.map, index).unwrap() {
                let m = m.unwrap();
                theirs.push((m.channel.id, m.sequence, m.log_time, m.data.to_vec()));
            }
        }
        (ours, theirs)
    }

    #[test]
    fn one_shot_chunks_hold_what_streamed_chunks_hold() {
        use mcap::Compression;
        for compression in [Some(Compression::Zstd), None, Some(Compression::Lz4)] {
            let (_tmp, part) =
                small_chunks_with(mcap::WriteOptions::new().compression(compression));
            let (ours, theirs) = both_readers(&part);
            assert_eq!(ours.len(), 280, "{compression:?}");
            assert_eq!(ours, theirs, "{compression:?}");
        }
    }

    /// Offset of the first record inside the first chunk of an uncompressed file (the chunk
    /// header: 3 × u64, u32 CRC, empty compression string, u64 records length).
    fn first_record(part: &McapPart) -> (mcap::Summary, usize) {
        let summary = mcap::Summary::read(&part.map).unwrap().unwrap();
        let start = summary
            .chunk_indexes
            .iter()
            .map(|c| c.chunk_start_offset)
            .min()
            .unwrap() as usize;
        (summary, start + 9 + 8 * 3 + 4 + 4 + 8)
    }

    fn first_chunk_error(summary: &mcap::Summary, map: &[u8]) -> mcap::McapError {
        let index = summary
            .chunk_indexes
            .iter()
            .min_by_key(|c| c.chunk_start_offset)
            .unwrap();
        for_each_chunk_message(summary, map, index, &mut |_| true).unwrap_err()
    }

    #[test]
    fn corrupt_chunks_are_errors_not_garbage() {
        // A flipped payload byte fails the chunk CRC.
        let (_tmp, part) = small_chunks_with(mcap::WriteOptions::new().compression(None));
        let (summary, at) = first_record(&part);
        let mut bytes = part.map.to_vec();
        let last = at + 9 + 22 + 100;
        bytes[last] ^= 0xff;
        assert!(matches!(
            first_chunk_error(&summary, &bytes),
            mcap::McapError::BadChunkCrc { .. }
        ));
        // Without a CRC, a record length past the chunk's end is a truncated chunk.
        let (_tmp, part) = small_chunks_with(
            mcap::WriteOptions::new()
                .compression(None)
                .calculate_chunk_crcs(false),
        );
        let (summary, at) = first_record(&part);
        let mut bytes = part.map.to_vec();
        use mcap::records::op;
        assert!([op::SCHEMA, op::CHANNEL, op::MESSAGE].contains(&bytes[at]));
        bytes[at + 1..at + 9].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(matches!(
            first_chunk_error(&summary, &bytes),
            mcap::McapError::UnexpectedEoc
        ));
        // Damaged zstd data is an error too.
        let (_tmp, part) = small_chunks(true);
        let summary = mcap::Summary::read(&part.map).unwrap().unwrap();
        let index = summary
            .chunk_indexes
            .iter()
            .min_by_key(|c| c.chunk_start_offset)
            .unwrap();
        let mut bytes = part.map.to_vec();
        let mid = (index.chunk_start_offset + index.chunk_length / 2) as usize;
        for b in &mut bytes[mid..mid + 64] {
            *b ^= 0x5a;
        }
        assert!(for_each_chunk_message(&summary, &bytes, index, &mut |_| true).is_err());
    }

    #[test]
    fn without_message_indexes_the_caller_streams() {
        let (_tmp, part) = small_chunks(false);
        inputs_pass(&part);
        assert!(part.messages_skipping("/a", 0, &|_, _| true).is_none());
    }
}
