//! OMG CDR (XCDR1) as ROS 2 serializes messages: a 4-byte encapsulation header naming the byte
//! order, then each primitive aligned to its own size from the end of that header; strings and
//! sequences are a 4-byte count, then their elements.

/// Why a message does not decode.
pub type CdrError = String;

/// A cursor over one CDR-encoded message.
pub struct CdrReader<'a> {
    body: &'a [u8],
    at: usize,
    little_endian: bool,
}

/// The most elements a sequence in one message may claim: more than any image's bytes.
const MOST_SEQUENCE_ELEMENTS: usize = 1 << 30;

impl<'a> CdrReader<'a> {
    /// A reader over `message`, its encapsulation header checked.
    pub fn new(message: &'a [u8]) -> Result<Self, CdrError> {
        let (header, body) = message
            .split_at_checked(4)
            .ok_or_else(|| format!("{} bytes, shorter than CDR's 4-byte header", message.len()))?;
        let little_endian = match [header[0], header[1]] {
            [0x00, 0x01] => true,
            [0x00, 0x00] => false,
            other => {
                return Err(format!(
                    "encapsulation {other:02x?} is not plain CDR (big- or little-endian); XCDR2 and parameter lists are not read"
                ))
            }
        };
        Ok(Self {
            body,
            at: 0,
            little_endian,
        })
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], CdrError> {
        let end = self.at.checked_add(n).filter(|end| *end <= self.body.len());
        let Some(end) = end else {
            return Err(format!(
                "the message ends inside {what} (byte {} of {})",
                self.at + 4,
                self.body.len() + 4
            ));
        };
        let bytes = &self.body[self.at..end];
        self.at = end;
        Ok(bytes)
    }

    fn align(&mut self, size: usize) {
        self.at = self.at.div_ceil(size) * size;
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], CdrError> {
        self.align(N);
        let bytes = self.take(N, what)?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        if !self.little_endian {
            out.reverse();
        }
        Ok(out)
    }

    /// An octet.
    pub fn u8(&mut self, what: &str) -> Result<u8, CdrError> {
        Ok(self.take(1, what)?[0])
    }

    /// An unsigned 16-bit integer.
    pub fn u16(&mut self, what: &str) -> Result<u16, CdrError> {
        Ok(u16::from_le_bytes(self.array(what)?))
    }

    /// An unsigned 32-bit integer.
    pub fn u32(&mut self, what: &str) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    /// A signed 32-bit integer.
    pub fn i32(&mut self, what: &str) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }

    /// A double.
    pub fn f64(&mut self, what: &str) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }

    /// `N` doubles.
    pub fn f64s<const N: usize>(&mut self, what: &str) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for value in &mut out {
            *value = self.f64(what)?;
        }
        Ok(out)
    }

    /// A sequence's element count.
    pub fn count(&mut self, what: &str) -> Result<usize, CdrError> {
        let n = self.u32(what)? as usize;
        match n <= MOST_SEQUENCE_ELEMENTS {
            true => Ok(n),
            false => Err(format!("{what} claims {n} elements")),
        }
    }

    /// A string: its length with the terminating NUL, its bytes, the NUL.
    pub fn string(&mut self, what: &str) -> Result<String, CdrError> {
        let n = self.count(what)?;
        let bytes = self.take(n, what)?;
        let text = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        String::from_utf8(text.to_vec()).map_err(|_| format!("{what} is not UTF-8"))
    }

    /// A sequence of octets, borrowed.
    pub fn bytes(&mut self, what: &str) -> Result<&'a [u8], CdrError> {
        let n = self.count(what)?;
        self.take(n, what)
    }

    /// A sequence of doubles.
    pub fn f64_sequence(&mut self, what: &str) -> Result<Vec<f64>, CdrError> {
        let n = self.count(what)?;
        if n > self.body.len() / 8 + 1 {
            return Err(format!(
                "{what} claims {n} doubles in a {}-byte message",
                self.body.len()
            ));
        }
        (0..n).map(|_| self.f64(what)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_align_from_the_end_of_the_header() {
        // u8 1, pad 3, u32 7, f64 at offset 8: 2.5; string "ab".
        let mut message = vec![0x00, 0x01, 0, 0, 1, 0, 0, 0, 7, 0, 0, 0];
        message.extend(2.5f64.to_le_bytes());
        message.extend([3, 0, 0, 0, b'a', b'b', 0]);
        let mut reader = CdrReader::new(&message).expect("header");
        assert_eq!(reader.u8("a").expect("u8"), 1);
        assert_eq!(reader.u32("b").expect("u32"), 7);
        assert_eq!(reader.f64("c").expect("f64"), 2.5);
        assert_eq!(reader.string("d").expect("string"), "ab");
        let err = reader.u32("e").expect_err("past the end");
        assert!(err.contains("ends inside e"), "{err}");
        let err = CdrReader::new(&[0x00, 0x07, 0, 0]).err().expect("XCDR2");
        assert!(err.contains("not plain CDR"), "{err}");
    }
}
