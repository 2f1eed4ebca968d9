//! A small reader for OMG CDR (XCDR1), the serialisation ROS 2 uses on the wire and in bags.
//!
//! A message starts with a 4-byte encapsulation header (`00 00` big endian, `00 01` little
//! endian, then two option bytes); alignment of every primitive is relative to the byte after
//! that header. Reads borrow from the message buffer (zero-copy strings, byte arrays).

/// Why a CDR buffer could not be read. Offsets count from the start of the message, header
/// included, so they match a hex dump of the stored bytes.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum CdrError {
    #[error("CDR message of {len} bytes is shorter than its 4-byte encapsulation header")]
    NoHeader { len: usize },
    #[error("CDR encapsulation {found:02x?} is not plain CDR (expected 00 00 or 00 01)")]
    Encapsulation { found: [u8; 2] },
    #[error("CDR: {what} at byte {offset} needs {needed} bytes, only {available} left")]
    Short {
        what: &'static str,
        offset: usize,
        needed: usize,
        available: usize,
    },
    #[error(
        "CDR: sequence at byte {offset} claims {count} elements of at least {elem_size} bytes, \
         only {available} bytes left"
    )]
    SequenceTooLong {
        offset: usize,
        count: u32,
        elem_size: usize,
        available: usize,
    },
    #[error("CDR: string at byte {offset} {problem}")]
    BadString {
        offset: usize,
        problem: &'static str,
    },
}

/// Length of the encapsulation header in front of every CDR payload.
pub const HEADER_LEN: usize = 4;

/// Cursor over one CDR message. Cheap to copy; copies read independently.
#[derive(Debug, Clone, Copy)]
pub struct CdrReader<'a> {
    /// Payload after the encapsulation header: alignment origin.
    payload: &'a [u8],
    pos: usize,
    big_endian: bool,
}

impl<'a> CdrReader<'a> {
    /// Reader positioned at the first byte after the encapsulation header.
    pub fn new(message: &'a [u8]) -> Result<Self, CdrError> {
        if message.len() < HEADER_LEN {
            return Err(CdrError::NoHeader { len: message.len() });
        }
        let big_endian = match [message[0], message[1]] {
            [0, 0] => true,
            [0, 1] => false,
            found => return Err(CdrError::Encapsulation { found }),
        };
        Ok(CdrReader {
            payload: &message[HEADER_LEN..],
            pos: 0,
            big_endian,
        })
    }

    /// True when the encapsulation header said big endian.
    pub fn is_big_endian(&self) -> bool {
        self.big_endian
    }

    /// Position relative to the payload start (the alignment origin).
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Position relative to the message start (header included), for error messages.
    pub fn message_offset(&self) -> usize {
        self.pos + HEADER_LEN
    }

    /// Bytes left after the current position.
    pub fn remaining(&self) -> usize {
        self.payload.len().saturating_sub(self.pos)
    }

    /// Move to a payload position, e.g. one computed from a fixed layout. Positions past the
    /// end are allowed; the next read then fails with [`CdrError::Short`].
    pub fn seek(&mut self, payload_pos: usize) {
        self.pos = payload_pos;
    }

    /// Skip padding so the position is a multiple of `n` (1, 2, 4 or 8).
    pub fn align(&mut self, n: usize) -> Result<(), CdrError> {
        let pad = (n - self.pos % n) % n;
        self.take("padding", pad).map(|_| ())
    }

    /// Next `n` bytes, unaligned (the element type of a byte array).
    pub fn bytes(&mut self, n: usize) -> Result<&'a [u8], CdrError> {
        self.take("byte array", n)
    }

    /// A fixed-size byte array such as `uint8[1206]`, borrowed.
    pub fn byte_array<const N: usize>(&mut self) -> Result<&'a [u8; N], CdrError> {
        let s = self.take("fixed byte array", N)?;
        // take returned exactly N bytes
        s.try_into().map_err(|_| CdrError::Short {
            what: "fixed byte array",
            offset: self.message_offset(),
            needed: N,
            available: s.len(),
        })
    }

    /// Length prefix of a sequence, checked against the bytes left: each element takes at
    /// least `min_elem_size` bytes, so a corrupt count cannot make the caller loop or allocate
    /// far past the buffer.
    pub fn sequence_len(&mut self, min_elem_size: usize) -> Result<usize, CdrError> {
        let offset = self.aligned_offset(4);
        let count = self.u32()?;
        let available = self.remaining();
        if (count as usize).saturating_mul(min_elem_size) > available {
            return Err(CdrError::SequenceTooLong {
                offset,
                count,
                elem_size: min_elem_size,
                available,
            });
        }
        Ok(count as usize)
    }

    /// `sequence<uint8>` / `uint8[]`, borrowed.
    pub fn byte_sequence(&mut self) -> Result<&'a [u8], CdrError> {
        let n = self.sequence_len(1)?;
        self.bytes(n)
    }

    /// A CDR string: u32 length including the terminating NUL, then the bytes. Must be UTF-8.
    pub fn string(&mut self) -> Result<&'a str, CdrError> {
        let offset = self.aligned_offset(4);
        let n = self.sequence_len(1)?;
        let raw = self.bytes(n)?;
        let Some((&last, text)) = raw.split_last() else {
            return Err(CdrError::BadString {
                offset,
                problem: "has length 0 (no NUL terminator)",
            });
        };
        if last != 0 {
            return Err(CdrError::BadString {
                offset,
                problem: "is not NUL-terminated",
            });
        }
        std::str::from_utf8(text).map_err(|_| CdrError::BadString {
            offset,
            problem: "is not valid UTF-8",
        })
    }

    /// `builtin_interfaces/Time` (int32 sec, uint32 nanosec) as ns since the epoch.
    pub fn ros_time_ns(&mut self) -> Result<i64, CdrError> {
        let sec = self.i32()?;
        let nanosec = self.u32()?;
        Ok(i64::from(sec) * 1_000_000_000 + i64::from(nanosec))
    }

    /// A fixed array of `f64`, e.g. a 3×3 covariance `float64[9]`.
    pub fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64()?;
        }
        Ok(out)
    }

    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take("uint8", 1)?[0])
    }

    pub fn i8(&mut self) -> Result<i8, CdrError> {
        Ok(self.u8()? as i8)
    }

    /// CDR booleans are one byte; any non-zero value reads as true.
    pub fn bool(&mut self) -> Result<bool, CdrError> {
        Ok(self.u8()? != 0)
    }

    pub fn u16(&mut self) -> Result<u16, CdrError> {
        self.prim("uint16", u16::from_le_bytes, u16::from_be_bytes)
    }

    pub fn i16(&mut self) -> Result<i16, CdrError> {
        self.prim("int16", i16::from_le_bytes, i16::from_be_bytes)
    }

    pub fn u32(&mut self) -> Result<u32, CdrError> {
        self.prim("uint32", u32::from_le_bytes, u32::from_be_bytes)
    }

    pub fn i32(&mut self) -> Result<i32, CdrError> {
        self.prim("int32", i32::from_le_bytes, i32::from_be_bytes)
    }

    pub fn u64(&mut self) -> Result<u64, CdrError> {
        self.prim("uint64", u64::from_le_bytes, u64::from_be_bytes)
    }

    pub fn i64(&mut self) -> Result<i64, CdrError> {
        self.prim("int64", i64::from_le_bytes, i64::from_be_bytes)
    }

    pub fn f32(&mut self) -> Result<f32, CdrError> {
        self.prim("float32", f32::from_le_bytes, f32::from_be_bytes)
    }

    pub fn f64(&mut self) -> Result<f64, CdrError> {
        self.prim("float64", f64::from_le_bytes, f64::from_be_bytes)
    }

    /// Aligned read of an N-byte primitive (CDR aligns a primitive to its own size).
    fn prim<T, const N: usize>(
        &mut self,
        what: &'static str,
        le: fn([u8; N]) -> T,
        be: fn([u8; N]) -> T,
    ) -> Result<T, CdrError> {
        self.align(N)?;
        let s = self.take(what, N)?;
        let mut b = [0u8; N];
        b.copy_from_slice(s);
        Ok(if self.big_endian { be(b) } else { le(b) })
    }

    fn aligned_offset(&self, n: usize) -> usize {
        self.pos.div_ceil(n) * n + HEADER_LEN
    }

    fn take(&mut self, what: &'static str, n: usize) -> Result<&'a [u8], CdrError> {
        let available = self.remaining();
        if n > available {
            return Err(CdrError::Short {
                what,
                offset: self.message_offset(),
                needed: n,
                available,
            });
        }
        // `get`, not indexing: after a seek past the end even a 0-byte read must fail, not panic.
        let Some(s) = self.payload.get(self.pos..).and_then(|rest| rest.get(..n)) else {
            return Err(CdrError::Short {
                what,
                offset: self.message_offset(),
                needed: n,
                available,
            });
        };
        self.pos += n;
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_is_relative_to_payload_start() {
        // u8 at payload 0, u32 padded to payload 4 (message offset 8), little endian.
        let msg = [0, 1, 0, 0, 7, 0xAA, 0xAA, 0xAA, 1, 2, 3, 4];
        let mut r = CdrReader::new(&msg).unwrap();
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.u32().unwrap(), 0x0403_0201);
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn big_endian_header_switches_byte_order() {
        // u32 at payload 0, u64 padded to payload 8.
        let msg = [0, 0, 0, 0, 1, 2, 3, 4, 9, 9, 9, 9, 0, 0, 0, 0, 0, 0, 0, 5];
        let mut r = CdrReader::new(&msg).unwrap();
        assert!(r.is_big_endian());
        assert_eq!(r.u32().unwrap(), 0x0102_0304);
        assert_eq!(r.u64().unwrap(), 5);
    }

    #[test]
    fn string_needs_nul_and_fits() {
        let msg = [0, 1, 0, 0, 3, 0, 0, 0, b'a', b'b', 0];
        assert_eq!(CdrReader::new(&msg).unwrap().string().unwrap(), "ab");
        let no_nul = [0, 1, 0, 0, 2, 0, 0, 0, b'a', b'b'];
        let e = CdrReader::new(&no_nul).unwrap().string().unwrap_err();
        assert!(matches!(e, CdrError::BadString { offset: 4, .. }), "{e}");
        let long = [0, 1, 0, 0, 200, 0, 0, 0, b'a', 0];
        let e = CdrReader::new(&long).unwrap().string().unwrap_err();
        assert_eq!(
            e,
            CdrError::SequenceTooLong {
                offset: 4,
                count: 200,
                elem_size: 1,
                available: 2
            }
        );
        assert!(e.to_string().contains("200"), "{e}");
    }

    #[test]
    fn short_buffer_names_offset_and_sizes() {
        let msg = [0, 1, 0, 0, 1, 2];
        let e = CdrReader::new(&msg).unwrap().u32().unwrap_err();
        assert_eq!(
            e,
            CdrError::Short {
                what: "uint32",
                offset: 4,
                needed: 4,
                available: 2
            }
        );
    }

    #[test]
    fn rejects_unknown_encapsulation_and_missing_header() {
        let e = CdrReader::new(&[0, 3, 0, 0]).unwrap_err();
        assert_eq!(e, CdrError::Encapsulation { found: [0, 3] });
        assert_eq!(
            CdrReader::new(&[0, 1]).unwrap_err(),
            CdrError::NoHeader { len: 2 }
        );
    }

    proptest::proptest! {
        /// Any op sequence over any bytes returns values or errors, never panics, and never
        /// moves past the end.
        #[test]
        fn random_reads_never_panic(
            bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..64),
            ops in proptest::collection::vec(0u8..12, 0..24),
        ) {
            let Ok(mut r) = CdrReader::new(&bytes) else { return Ok(()) };
            for op in ops {
                let _ = match op {
                    0 => r.u8().map(|_| ()),
                    1 => r.u16().map(|_| ()),
                    2 => r.u32().map(|_| ()),
                    3 => r.u64().map(|_| ()),
                    4 => r.f32().map(|_| ()),
                    5 => r.f64().map(|_| ()),
                    6 => r.string().map(|_| ()),
                    7 => r.byte_sequence().map(|_| ()),
                    8 => r.sequence_len(8).map(|_| ()),
                    9 => r.byte_array::<5>().map(|_| ()),
                    10 => r.ros_time_ns().map(|_| ()),
                    _ => r.f64_array::<2>().map(|_| ()),
                };
                proptest::prop_assert!(r.position() <= bytes.len() - HEADER_LEN);
            }
        }
    }
}
