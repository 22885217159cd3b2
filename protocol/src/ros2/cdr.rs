//! Plain CDR (OMG CDR as DDS and ROS 2 write it; XCDR1 "PLAIN_CDR", little-endian), for the
//! fixed set of ROS 2 messages in [`super::msgs`].
//!
//! A payload is the 4-byte encapsulation header `00 01 00 00` (CDR, little-endian) and the
//! body. In the body every primitive is aligned to its own size (8 for `float64`), counted
//! from the first byte after the header; a string is a `u32` length that counts its
//! terminating NUL, the bytes, and the NUL; a sequence is a `u32` element count and the
//! elements; a fixed array (`float64[36]`) is its elements alone; nested messages are
//! inlined. This is what Fast-CDR writes for rmw_zenoh and what an MCAP `cdr` channel holds
//! (docs/ROS2.md, "Payloads").

/// The encapsulation header of a little-endian plain-CDR payload.
pub const ENCAPSULATION_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Longest string or sequence the reader accepts, elements (a bound against hostile counts:
/// a count is checked against the bytes left before anything is allocated, this caps the
/// rest).
pub const MAX_SEQUENCE_LEN: u32 = 1 << 20;

/// Why a CDR payload was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// The payload does not start with the little-endian plain-CDR header.
    #[error("CDR encapsulation {0:02x?}: expected 00 01 00 00 (plain CDR, little-endian)")]
    Encapsulation([u8; 4]),
    /// The payload ends inside a field.
    #[error("CDR payload cut short: {field} needs {needed} bytes at offset {offset}, {left} left")]
    Truncated {
        /// The field being read.
        field: &'static str,
        /// Its byte offset in the body.
        offset: usize,
        /// Bytes it needs.
        needed: usize,
        /// Bytes left.
        left: usize,
    },
    /// A string without its NUL, or not UTF-8.
    #[error("CDR string {field}: {why}")]
    BadString {
        /// The field.
        field: &'static str,
        /// What is wrong.
        why: &'static str,
    },
    /// A sequence or string longer than the payload could hold or than [`MAX_SEQUENCE_LEN`].
    #[error("CDR {field}: length {len} is more than the payload can hold")]
    BadLength {
        /// The field.
        field: &'static str,
        /// The length read.
        len: u32,
    },
    /// Bytes left over after the message.
    #[error("CDR payload has {0} bytes after the message")]
    Trailing(usize),
}

/// Writes one little-endian plain-CDR payload.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// A payload holding the encapsulation header.
    pub fn new() -> Self {
        let mut buf = Vec::with_capacity(256);
        buf.extend_from_slice(&ENCAPSULATION_LE);
        CdrWriter { buf }
    }

    fn align(&mut self, n: usize) {
        let body = self.buf.len() - ENCAPSULATION_LE.len();
        let pad = (n - body % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// A `uint32` (also a sequence count or a string length).
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// An `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `string` (ROS 2 strings hold no NUL; one inside `s` would end it for a C reader, so
    /// the message builders never pass one: names come from validated identifiers).
    pub fn string(&mut self, s: &str) {
        let len = u32::try_from(s.len() + 1).unwrap_or(u32::MAX);
        self.u32(len);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// A sequence count.
    pub fn count(&mut self, n: usize) {
        self.u32(u32::try_from(n).unwrap_or(u32::MAX));
    }

    /// A `float64[]` sequence.
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.count(v.len());
        for x in v {
            self.f64(*x);
        }
    }

    /// The payload.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// Reads one little-endian plain-CDR payload, refusing anything malformed with a
/// [`CdrError`] (never a panic).
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    body: &'a [u8],
    at: usize,
}

impl<'a> CdrReader<'a> {
    /// A reader of `payload`, after checking its encapsulation header.
    pub fn new(payload: &'a [u8]) -> Result<Self, CdrError> {
        let (head, body) = payload
            .split_first_chunk::<4>()
            .ok_or(CdrError::Truncated {
                field: "encapsulation",
                offset: 0,
                needed: 4,
                left: payload.len(),
            })?;
        if *head != ENCAPSULATION_LE {
            return Err(CdrError::Encapsulation(*head));
        }
        Ok(CdrReader { body, at: 0 })
    }

    fn take(&mut self, field: &'static str, align: usize, n: usize) -> Result<&'a [u8], CdrError> {
        let start = self.at + (align - self.at % align) % align;
        let left = self.body.len().saturating_sub(start);
        if left < n {
            return Err(CdrError::Truncated {
                field,
                offset: start,
                needed: n,
                left,
            });
        }
        self.at = start + n;
        Ok(&self.body[start..start + n])
    }

    /// A `uint32`.
    pub fn u32(&mut self, field: &'static str) -> Result<u32, CdrError> {
        let b = self.take(field, 4, 4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// An `int32`.
    pub fn i32(&mut self, field: &'static str) -> Result<i32, CdrError> {
        let b = self.take(field, 4, 4)?;
        Ok(i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// A `float64`.
    pub fn f64(&mut self, field: &'static str) -> Result<f64, CdrError> {
        let b = self.take(field, 8, 8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(f64::from_le_bytes(a))
    }

    /// A sequence count, checked against the bytes left (each element is at least
    /// `min_element_bytes` long).
    pub fn count(
        &mut self,
        field: &'static str,
        min_element_bytes: usize,
    ) -> Result<usize, CdrError> {
        let n = self.u32(field)?;
        let left = self.body.len() - self.at;
        if n > MAX_SEQUENCE_LEN || (n as usize).saturating_mul(min_element_bytes) > left {
            return Err(CdrError::BadLength { field, len: n });
        }
        Ok(n as usize)
    }

    /// A `string`.
    pub fn string(&mut self, field: &'static str) -> Result<String, CdrError> {
        let n = self.count(field, 1)?;
        if n == 0 {
            // No room for the NUL: Fast-CDR reads this as the empty string, and so do we.
            return Ok(String::new());
        }
        let b = self.take(field, 1, n)?;
        let (nul, text) = b.split_last().ok_or(CdrError::BadString {
            field,
            why: "empty",
        })?;
        if *nul != 0 {
            return Err(CdrError::BadString {
                field,
                why: "not NUL-terminated",
            });
        }
        String::from_utf8(text.to_vec()).map_err(|_| CdrError::BadString {
            field,
            why: "not UTF-8",
        })
    }

    /// A `float64[]` sequence.
    pub fn f64_seq(&mut self, field: &'static str) -> Result<Vec<f64>, CdrError> {
        let n = self.count(field, 8)?;
        (0..n).map(|_| self.f64(field)).collect()
    }

    /// Checks that the whole body was read.
    pub fn finish(self) -> Result<(), CdrError> {
        match self.body.len() - self.at {
            0 => Ok(()),
            n => Err(CdrError::Trailing(n)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_counts_from_after_the_header() {
        let mut w = CdrWriter::new();
        w.u32(7);
        w.f64(1.0);
        let p = w.finish();
        // 4 header + 4 u32 + 4 pad (body offset 4 → 8) + 8.
        assert_eq!(p.len(), 20);
        assert_eq!(&p[4..12], &[7, 0, 0, 0, 0, 0, 0, 0]);
        let mut w = CdrWriter::new();
        w.string("ab");
        w.f64(1.0);
        let p = w.finish();
        // body: 4 len + "ab\0" (3) = 7, pad 1, 8 double.
        assert_eq!(&p[4..12], &[3, 0, 0, 0, b'a', b'b', 0, 0]);
        assert_eq!(p.len(), 4 + 16);
    }

    #[test]
    fn the_reader_refuses_every_malformed_payload_without_panicking() {
        assert!(matches!(
            CdrReader::new(&[0, 0, 0, 0]),
            Err(CdrError::Encapsulation(_))
        ));
        assert!(matches!(
            CdrReader::new(&[0, 1]),
            Err(CdrError::Truncated { .. })
        ));
        // A string claiming 4 GiB.
        let mut p = ENCAPSULATION_LE.to_vec();
        p.extend_from_slice(&u32::MAX.to_le_bytes());
        let mut r = CdrReader::new(&p).unwrap();
        assert!(matches!(r.string("s"), Err(CdrError::BadLength { .. })));
        // A string without its NUL.
        let mut p = ENCAPSULATION_LE.to_vec();
        p.extend_from_slice(&[2, 0, 0, 0, b'a', b'b']);
        let mut r = CdrReader::new(&p).unwrap();
        assert!(matches!(r.string("s"), Err(CdrError::BadString { .. })));
        // Trailing bytes.
        let mut p = ENCAPSULATION_LE.to_vec();
        p.extend_from_slice(&[1, 0, 0, 0, 9]);
        let mut r = CdrReader::new(&p).unwrap();
        assert_eq!(r.u32("n").unwrap(), 1);
        assert_eq!(r.finish(), Err(CdrError::Trailing(1)));
        // Every prefix of a valid payload is refused, none panics.
        let mut w = CdrWriter::new();
        w.string("base_link");
        w.f64_seq(&[1.0, 2.0]);
        let p = w.finish();
        for cut in 0..p.len() {
            let r = CdrReader::new(&p[..cut]).and_then(|mut r| {
                r.string("s")?;
                r.f64_seq("v")?;
                r.finish()
            });
            assert!(r.is_err(), "prefix of {cut} bytes accepted");
        }
    }
}
