//! Little-endian XCDR1 ("CDR") encoding of the recording messages, as ROS 2 and Foxglove read
//! them with a `ros2msg` schema: a 4-byte encapsulation header `00 01 00 00`, then fields in
//! order, each primitive aligned to its size (at most 8) counted from the end of the header;
//! strings as a u32 length including the terminating NUL, the bytes, and the NUL; sequences as
//! a u32 count then the elements.

/// Appends CDR fields to a buffer.
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    pub fn new() -> Self {
        CdrWriter {
            buf: vec![0x00, 0x01, 0x00, 0x00],
        }
    }
    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u64(&mut self, v: u64) {
        self.align(8);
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
    pub fn f32_seq(&mut self, v: &[f32]) {
        self.u32(v.len() as u32);
        self.buf.reserve(v.len() * 4);
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    }
    pub fn u64_seq(&mut self, v: &[u64]) {
        self.u32(v.len() as u32);
        if !v.is_empty() {
            self.align(8);
        }
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    }
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// Errors decoding a CDR message: what was being read and at which byte.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CdrError {
    #[error("not little-endian CDR (encapsulation header {0:02x?})")]
    Header(Vec<u8>),
    #[error("message ends at byte {at} while reading {what}")]
    Truncated { what: &'static str, at: usize },
    #[error("{what} at byte {at} is not valid UTF-8 with a terminating NUL")]
    BadString { what: &'static str, at: usize },
}

/// Reads CDR fields in order.
pub struct CdrReader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    pub fn new(buf: &'a [u8]) -> Result<Self, CdrError> {
        if buf.len() < 4 || buf[..2] != [0x00, 0x01] {
            return Err(CdrError::Header(buf[..buf.len().min(4)].to_vec()));
        }
        Ok(CdrReader { buf, pos: 4 })
    }
    fn align(&mut self, n: usize) {
        while !(self.pos - 4).is_multiple_of(n) {
            self.pos += 1;
        }
    }
    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], CdrError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or(CdrError::Truncated { what, at: self.pos })?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    pub fn u32(&mut self, what: &'static str) -> Result<u32, CdrError> {
        self.align(4);
        Ok(u32::from_le_bytes(self.take(4, what)?.try_into().unwrap()))
    }
    pub fn u64(&mut self, what: &'static str) -> Result<u64, CdrError> {
        self.align(8);
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().unwrap()))
    }
    pub fn f64(&mut self, what: &'static str) -> Result<f64, CdrError> {
        self.align(8);
        Ok(f64::from_le_bytes(self.take(8, what)?.try_into().unwrap()))
    }
    pub fn string(&mut self, what: &'static str) -> Result<String, CdrError> {
        let len = self.u32(what)? as usize;
        let at = self.pos;
        let bytes = self.take(len, what)?;
        match bytes.split_last() {
            Some((0, s)) => {
                String::from_utf8(s.to_vec()).map_err(|_| CdrError::BadString { what, at })
            }
            _ => Err(CdrError::BadString { what, at }),
        }
    }
    pub fn f32_seq(&mut self, what: &'static str) -> Result<Vec<f32>, CdrError> {
        let n = self.u32(what)? as usize;
        let bytes = self.take(
            n.checked_mul(4)
                .ok_or(CdrError::Truncated { what, at: self.pos })?,
            what,
        )?;
        Ok(bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect())
    }
    pub fn u64_seq(&mut self, what: &'static str) -> Result<Vec<u64>, CdrError> {
        let n = self.u32(what)? as usize;
        if n > 0 {
            self.align(8);
        }
        let bytes = self.take(
            n.checked_mul(8)
                .ok_or(CdrError::Truncated { what, at: self.pos })?,
            what,
        )?;
        Ok(bytes
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().unwrap()))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_alignment() {
        let mut w = CdrWriter::new();
        w.u64(7);
        w.string("ab");
        w.f64(2.5);
        w.f32_seq(&[1.0, -2.0]);
        w.u64_seq(&[9, 10]);
        let b = w.finish();
        // header, u64 at 4, "ab\0" len at 12, f64 aligned to 24 (offset 20 from header end).
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(b[12..16], 3u32.to_le_bytes());
        let mut r = CdrReader::new(&b).unwrap();
        assert_eq!(r.u64("a").unwrap(), 7);
        assert_eq!(r.string("b").unwrap(), "ab");
        assert_eq!(r.f64("c").unwrap(), 2.5);
        assert_eq!(r.f32_seq("d").unwrap(), vec![1.0, -2.0]);
        assert_eq!(r.u64_seq("e").unwrap(), vec![9, 10]);
        assert!(matches!(
            r.u32("f"),
            Err(CdrError::Truncated { what: "f", .. })
        ));
        assert!(matches!(
            CdrReader::new(&[1, 0, 0, 0]),
            Err(CdrError::Header(_))
        ));
    }
}
