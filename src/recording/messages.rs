//! The generic message stream over a recording's parts.

use super::{db3, mcap_file, pcap, Message, Part, Recording, RecordingError, SkipSpan};

/// What [`Recording::messages_kept`] read.
#[derive(Debug)]
pub struct KeptMessages {
    /// The kept messages and the stream's errors, in stream order.
    pub messages: Vec<Result<Message<'static>, RecordingError>>,
    /// True when every part was read from its MCAP chunk index (in parallel), false when
    /// some were streamed.
    pub indexed: bool,
}

/// Counters of a stream so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StreamStats {
    /// Messages (frames) of the selected topic(s) read.
    pub messages: u64,
    /// `Err` items yielded (skipped messages, plus a fatal error if one ended the stream).
    pub errors: u64,
    /// True when a fatal error ended the stream early.
    pub truncated: bool,
    /// Messages of the selected topic(s) in MCAP chunks left compressed because the caller's
    /// span filter needed none of them.
    pub skipped: u64,
}

pub(super) enum PartMessages<'a> {
    Mcap(Box<mcap_file::McapMessages<'a>>),
    McapSkipping(Box<mcap_file::SkippingMessages<'a>>),
    Db3(db3::Db3Messages<'a>),
    Pcap(pcap::UdpMessages<'a>),
}

impl PartMessages<'_> {
    pub(super) fn next_index(&self) -> u64 {
        match self {
            PartMessages::Mcap(m) => m.next_index(),
            PartMessages::McapSkipping(m) => m.next_index(),
            PartMessages::Db3(m) => m.next_index(),
            PartMessages::Pcap(m) => m.next_index(),
        }
    }
}

/// Generic message stream over all parts of a recording. State: one part's cursor.
pub struct Messages<'a> {
    pub(super) rec: &'a Recording,
    pub(super) topic: Option<String>,
    pub(super) part: usize,
    pub(super) current: Option<PartMessages<'a>>,
    pub(super) base_index: u64,
    pub(super) done: bool,
    pub(super) stats: StreamStats,
    pub(super) skip: Option<&'a SkipSpan<'a>>,
    /// Parts from `end_part` on are not read.
    pub(super) end_part: usize,
}

impl<'a> Messages<'a> {
    pub(super) fn new(rec: &'a Recording, topic: Option<&str>) -> Self {
        Messages {
            rec,
            topic: topic.map(str::to_string),
            part: 0,
            current: None,
            base_index: 0,
            done: false,
            stats: StreamStats::default(),
            skip: None,
            end_part: rec.parts.len(),
        }
    }

    pub fn stats(&self) -> StreamStats {
        let mut s = self.stats;
        if let Some(PartMessages::McapSkipping(m)) = &self.current {
            s.skipped += m.skipped();
        }
        s
    }

    pub(super) fn open_part(&self, i: usize) -> PartMessages<'a> {
        let topic = self.topic.as_deref();
        match &self.rec.parts[i] {
            Part::Mcap(p) => match self
                .skip
                .zip(topic)
                .and_then(|(skip, t)| p.messages_skipping(t, self.base_index, skip))
            {
                Some(m) => PartMessages::McapSkipping(Box::new(m)),
                None => PartMessages::Mcap(Box::new(p.messages(topic, self.base_index))),
            },
            Part::Db3(p) => PartMessages::Db3(p.messages(topic, self.base_index)),
            Part::Pcap(p) => {
                let port = topic.and_then(|t| t.strip_prefix("udp/")?.parse::<u16>().ok());
                PartMessages::Pcap(p.messages(port, self.rec.ports, self.base_index))
            }
        }
    }
}

impl<'a> Iterator for Messages<'a> {
    type Item = Result<Message<'a>, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            if self.current.is_none() {
                if self.part >= self.end_part {
                    self.done = true;
                    return None;
                }
                self.current = Some(self.open_part(self.part));
            }
            let cur = self.current.as_mut()?;
            let item = match cur {
                PartMessages::Mcap(m) => m.next(),
                PartMessages::McapSkipping(m) => m.next(),
                PartMessages::Db3(m) => m.next(),
                PartMessages::Pcap(m) => m.next(),
            };
            match item {
                Some(Ok(m)) => {
                    self.stats.messages += 1;
                    return Some(Ok(m));
                }
                Some(Err(e)) => {
                    self.stats.errors += 1;
                    if e.is_fatal() {
                        self.stats.truncated = true;
                        self.done = true;
                    }
                    return Some(Err(e));
                }
                None => {
                    if let PartMessages::McapSkipping(m) = cur {
                        self.stats.skipped += m.skipped();
                    }
                    self.base_index = cur.next_index();
                    self.current = None;
                    self.part += 1;
                }
            }
        }
        None
    }
}

impl std::fmt::Debug for Messages<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Messages")
            .field("topic", &self.topic)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}
