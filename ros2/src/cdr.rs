//! CDR as rmw_zenoh writes it: Fast-CDR's XCDR1 (`DDS_CDR`), little endian, behind the
//! 4-byte encapsulation header `00 01 00 00`.
//!
//! Alignment counts from the byte after the header; each primitive is aligned to its own
//! size. A string is a `u32` length counting the terminating NUL, the bytes and the NUL;
//! a sequence is a `u32` count and its elements; a fixed array is its elements alone.

use thiserror::Error;

/// The encapsulation header: CDR, little endian, no options.
pub const HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a payload could not be read.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CdrError {
    #[error("the payload ends after {0} bytes, inside a field")]
    Short(usize),
    #[error("the encapsulation header is {0:02x?}; only little-endian CDR (00 01) is read")]
    Header([u8; 2]),
    #[error("a string is not NUL-terminated UTF-8")]
    BadString,
    #[error("a sequence of {0} elements is longer than the payload")]
    TooLong(u32),
}

/// Writes one message.
#[derive(Debug, Clone)]
pub struct Writer {
    buf: Vec<u8>,
}

impl Default for Writer {
    fn default() -> Self {
        Self::with_capacity(64)
    }
}

impl Writer {
    pub fn with_capacity(n: usize) -> Self {
        let mut buf = Vec::with_capacity(n + HEADER.len());
        buf.extend_from_slice(&HEADER);
        Writer { buf }
    }

    fn align(&mut self, n: usize) {
        let off = self.buf.len() - HEADER.len();
        let pad = (n - off % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// A sequence's length; the caller writes the elements.
    pub fn seq_len(&mut self, n: usize) {
        self.u32(n as u32);
    }

    pub fn f32s(&mut self, v: &[f32]) {
        self.seq_len(v.len());
        self.buf.reserve(4 * v.len());
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    }

    /// The serialized message (no end padding, as rmw_zenoh publishes it).
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// Reads one message.
#[derive(Debug, Clone)]
pub struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    pub fn new(buf: &'a [u8]) -> Result<Self, CdrError> {
        if buf.len() < HEADER.len() {
            return Err(CdrError::Short(buf.len()));
        }
        if buf[..2] != HEADER[..2] {
            return Err(CdrError::Header([buf[0], buf[1]]));
        }
        Ok(Reader {
            buf,
            at: HEADER.len(),
        })
    }

    fn take(&mut self, size: usize, align: usize) -> Result<&'a [u8], CdrError> {
        let off = self.at - HEADER.len();
        let start = self.at + (align - off % align) % align;
        let end = start
            .checked_add(size)
            .ok_or(CdrError::Short(self.buf.len()))?;
        let bytes = self
            .buf
            .get(start..end)
            .ok_or(CdrError::Short(self.buf.len()))?;
        self.at = end;
        Ok(bytes)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        let b = self.take(N, N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(b);
        Ok(out)
    }

    pub fn u32(&mut self) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    pub fn i32(&mut self) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.array()?))
    }

    pub fn f32(&mut self) -> Result<f32, CdrError> {
        Ok(f32::from_le_bytes(self.array()?))
    }

    pub fn f64(&mut self) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.array()?))
    }

    pub fn string(&mut self) -> Result<String, CdrError> {
        let n = self.u32()?;
        if n == 0 {
            return Ok(String::new()); // Fast-CDR reads a zero length as ""
        }
        let bytes = self.take(n as usize, 1)?;
        match bytes.split_last() {
            Some((0, text)) => std::str::from_utf8(text)
                .map(str::to_string)
                .map_err(|_| CdrError::BadString),
            _ => Err(CdrError::BadString),
        }
    }

    /// A sequence's length, checked against what is left (each element at least
    /// `min_size` bytes).
    pub fn seq_len(&mut self, min_size: usize) -> Result<usize, CdrError> {
        let n = self.u32()?;
        if (n as usize).saturating_mul(min_size) > self.buf.len() - self.at {
            return Err(CdrError::TooLong(n));
        }
        Ok(n as usize)
    }

    pub fn f32s(&mut self) -> Result<Vec<f32>, CdrError> {
        let n = self.seq_len(4)?;
        (0..n).map(|_| self.f32()).collect()
    }
}
