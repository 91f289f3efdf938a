//! OMG CDR (XCDR1, plain) as ROS 2 puts it in MCAP: a 4-byte encapsulation header
//! (`00 01` little-endian or `00 00` big-endian, then two option bytes), then the fields with
//! each primitive aligned to its size relative to the end of the header.
//!
//! Written by hand on purpose: the `cdr` crate allocates a sequence's declared length before
//! checking it against the bytes present, so one corrupt length prefix costs gigabytes. Here
//! every length is checked against the remaining input first, and every error says where.

/// A decoding failure at a byte offset (from the start of the message, header included).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("CDR byte {offset}: {message}")]
pub struct CdrError {
    /// Where decoding failed, in bytes from the start of the message.
    pub offset: usize,
    /// What was expected there.
    pub message: String,
}

const HEADER_LEN: usize = 4;

/// Serializes primitives little-endian with CDR alignment.
pub struct CdrWriter {
    buffer: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// An empty message with its encapsulation header (little-endian CDR).
    pub fn new() -> Self {
        Self {
            buffer: vec![0x00, 0x01, 0x00, 0x00],
        }
    }

    fn align(&mut self, size: usize) {
        let position = self.buffer.len() - HEADER_LEN;
        let padding = (size - position % size) % size;
        self.buffer.extend(std::iter::repeat_n(0u8, padding));
    }

    /// Appends a `uint32`, aligned to 4 bytes.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buffer.extend_from_slice(&v.to_le_bytes());
    }

    /// Appends an `int32`, aligned to 4 bytes.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buffer.extend_from_slice(&v.to_le_bytes());
    }

    /// Appends a `float64`, aligned to 8 bytes.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buffer.extend_from_slice(&v.to_le_bytes());
    }

    /// Appends a `string`: its length with the terminating NUL, the bytes, the NUL.
    pub fn string(&mut self, v: &str) {
        self.u32(v.len() as u32 + 1);
        self.buffer.extend_from_slice(v.as_bytes());
        self.buffer.push(0);
    }

    /// Appends a `string[]`: the count, then each string.
    pub fn strings(&mut self, v: &[String]) {
        self.u32(v.len() as u32);
        for s in v {
            self.string(s);
        }
    }

    /// Appends a `float64[]`: the count, then the values.
    pub fn f64s(&mut self, v: &[f64]) {
        self.u32(v.len() as u32);
        if !v.is_empty() {
            self.align(8);
        }
        for x in v {
            self.buffer.extend_from_slice(&x.to_le_bytes());
        }
    }

    /// Appends a `float32[]`: the count, then the values.
    pub fn f32s(&mut self, v: &[f32]) {
        self.u32(v.len() as u32);
        for x in v {
            self.buffer.extend_from_slice(&x.to_le_bytes());
        }
    }

    /// Appends an `int16[]`: the count, then the values.
    pub fn i16s(&mut self, v: &[i16]) {
        self.u32(v.len() as u32);
        for x in v {
            self.buffer.extend_from_slice(&x.to_le_bytes());
        }
    }

    /// The encoded message.
    pub fn finish(self) -> Vec<u8> {
        self.buffer
    }
}

/// Reads primitives with CDR alignment, in either byte order.
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    bytes: &'a [u8],
    position: usize,
    little_endian: bool,
}

impl<'a> CdrReader<'a> {
    /// A reader over `bytes`, after checking the encapsulation header.
    pub fn new(bytes: &'a [u8]) -> Result<Self, CdrError> {
        if bytes.len() < HEADER_LEN {
            return Err(CdrError {
                offset: 0,
                message: format!("{} bytes, shorter than the 4-byte header", bytes.len()),
            });
        }
        let little_endian = match (bytes[0], bytes[1]) {
            (0x00, 0x01) => true,
            (0x00, 0x00) => false,
            (a, b) => {
                return Err(CdrError {
                    offset: 0,
                    message: format!(
                        "encapsulation {a:02x} {b:02x} is not plain CDR (00 00 or 00 01)"
                    ),
                })
            }
        };
        Ok(Self {
            bytes,
            position: HEADER_LEN,
            little_endian,
        })
    }

    fn error(&self, message: impl Into<String>) -> CdrError {
        CdrError {
            offset: self.position,
            message: message.into(),
        }
    }

    fn align(&mut self, size: usize) -> Result<(), CdrError> {
        let relative = self.position - HEADER_LEN;
        let padding = (size - relative % size) % size;
        self.take(padding).map(|_| ())
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], CdrError> {
        if self.bytes.len() - self.position < n {
            return Err(self.error(format!(
                "needs {n} more bytes, {} remain (message truncated?)",
                self.bytes.len() - self.position
            )));
        }
        let slice = &self.bytes[self.position..self.position + n];
        self.position += n;
        Ok(slice)
    }

    /// The bytes of a sequence of `width`-byte primitives: its length, the alignment of its
    /// first element (none for an empty sequence) and its elements. Returns the count and bytes.
    fn primitive_sequence(&mut self, width: usize) -> Result<(usize, &'a [u8]), CdrError> {
        let n = self.length(width)?;
        if n > 0 {
            self.align(width)?;
        }
        Ok((n, self.take(width * n)?))
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        self.align(N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N)?);
        if !self.little_endian {
            out.reverse();
        }
        Ok(out)
    }

    /// Reads a `uint32`.
    pub fn u32(&mut self) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    /// Reads an `int32`.
    pub fn i32(&mut self) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.array()?))
    }

    /// Reads a `float64`.
    pub fn f64(&mut self) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.array()?))
    }

    /// A sequence length, refused when the remaining bytes cannot hold that many elements.
    fn length(&mut self, element_size: usize) -> Result<usize, CdrError> {
        let n = self.u32()? as usize;
        let remaining = self.bytes.len() - self.position;
        if n.saturating_mul(element_size.max(1)) > remaining {
            return Err(self.error(format!(
                "sequence of {n} elements cannot fit in the {remaining} bytes left"
            )));
        }
        Ok(n)
    }

    /// Reads a `string` (UTF-8, NUL-terminated).
    pub fn string(&mut self) -> Result<String, CdrError> {
        self.str().map(str::to_owned)
    }

    /// A string borrowed from the message (no copy): length, NUL terminator and UTF-8 checked.
    pub fn str(&mut self) -> Result<&'a str, CdrError> {
        let n = self.length(1)?;
        if n == 0 {
            return Err(
                self.error("string length 0 (a CDR string holds at least its terminating NUL)")
            );
        }
        let start = self.position;
        let raw = self.take(n)?;
        if raw[n - 1] != 0 {
            return Err(CdrError {
                offset: start,
                message: "string is not NUL-terminated".into(),
            });
        }
        std::str::from_utf8(&raw[..n - 1]).map_err(|e| CdrError {
            offset: start,
            message: format!("string is not UTF-8: {e}"),
        })
    }

    /// The length of a sequence of strings (each at least 5 bytes), as [`CdrReader::strings`]
    /// checks it; the strings follow, for [`CdrReader::str`].
    pub fn strings_len(&mut self) -> Result<usize, CdrError> {
        self.length(5)
    }

    /// [`CdrReader::f64s`] appended to `out` (no allocation once `out` has room); returns the
    /// count.
    pub fn f64s_into(&mut self, out: &mut Vec<f64>) -> Result<usize, CdrError> {
        let (n, raw) = self.primitive_sequence(8)?;
        let little = self.little_endian;
        out.extend(raw.chunks_exact(8).map(|b| {
            let b: [u8; 8] = b.try_into().expect("chunks of 8");
            if little {
                f64::from_le_bytes(b)
            } else {
                f64::from_be_bytes(b)
            }
        }));
        Ok(n)
    }

    /// Checks and skips a sequence of f64 as [`CdrReader::f64s`] would read it.
    pub fn skip_f64s(&mut self) -> Result<(), CdrError> {
        self.primitive_sequence(8).map(|_| ())
    }

    /// [`CdrReader::i16s`] as `count as f64 · scale`, appended to `out`; returns the count.
    pub fn i16s_scaled_into(&mut self, scale: f64, out: &mut Vec<f64>) -> Result<usize, CdrError> {
        let (n, raw) = self.primitive_sequence(2)?;
        let little = self.little_endian;
        out.extend(raw.chunks_exact(2).map(|b| {
            let b = [b[0], b[1]];
            let count = if little {
                i16::from_le_bytes(b)
            } else {
                i16::from_be_bytes(b)
            };
            count as f64 * scale
        }));
        Ok(n)
    }

    /// Reads a `string[]`.
    pub fn strings(&mut self) -> Result<Vec<String>, CdrError> {
        // Each string needs at least its 4-byte length and the NUL.
        let n = self.length(5)?;
        (0..n).map(|_| self.string()).collect()
    }

    /// Reads a `float64[]`.
    pub fn f64s(&mut self) -> Result<Vec<f64>, CdrError> {
        let n = self.length(8)?;
        (0..n).map(|_| self.f64()).collect()
    }

    /// Reads a `float32[]`.
    pub fn f32s(&mut self) -> Result<Vec<f32>, CdrError> {
        let n = self.length(4)?;
        (0..n)
            .map(|_| Ok(f32::from_le_bytes(self.array()?)))
            .collect()
    }

    /// Reads an `int16[]`.
    pub fn i16s(&mut self) -> Result<Vec<i16>, CdrError> {
        let n = self.length(2)?;
        (0..n)
            .map(|_| Ok(i16::from_le_bytes(self.array()?)))
            .collect()
    }
}

/// A message with a CDR form.
pub trait CdrMessage: Sized {
    /// Appends the message's fields in ROS 2 order.
    fn write_cdr(&self, w: &mut CdrWriter);
    /// Reads the message's fields in ROS 2 order.
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doubles_are_aligned_to_eight_bytes_after_the_header() {
        let mut w = CdrWriter::new();
        w.u32(7);
        w.f64(1.5);
        let bytes = w.finish();
        // header(4) u32(4) pad(4) f64(8)
        assert_eq!(bytes.len(), 20);
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.u32().unwrap(), 7);
        assert_eq!(r.f64().unwrap(), 1.5);
    }

    #[test]
    fn big_endian_input_reads_too() {
        let mut bytes = vec![0x00, 0x00, 0x00, 0x00];
        bytes.extend_from_slice(&2u32.to_be_bytes());
        bytes.extend_from_slice(&[0, 0, 0, 0]);
        bytes.extend_from_slice(&(-0.25f64).to_be_bytes());
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.u32().unwrap(), 2);
        assert_eq!(r.f64().unwrap(), -0.25);
    }

    #[test]
    fn a_huge_declared_length_fails_at_once_with_its_offset() {
        let mut bytes = vec![0x00, 0x01, 0x00, 0x00];
        bytes.extend_from_slice(&u32::MAX.to_le_bytes());
        let err = CdrReader::new(&bytes).unwrap().f64s().unwrap_err();
        assert_eq!(err.offset, 8);
        assert!(err.message.contains("cannot fit"), "{err}");
    }

    #[test]
    fn unknown_encapsulation_is_named() {
        let err = CdrReader::new(&[0x00, 0x03, 0, 0]).err().unwrap();
        assert!(err.message.contains("00 03"));
    }
}
