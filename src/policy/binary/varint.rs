//! LEB128 variable-length integers (7 bits per byte, low bits first), as
//! postcard writes its integers, for the byte columns of the node table.

/// Appends `x` to `out`.
pub fn put(out: &mut Vec<u8>, mut x: u64) {
    while x >= 0x80 {
        out.push((x as u8) | 0x80);
        x >>= 7;
    }
    out.push(x as u8);
}

/// Reads integers from a byte column; every failure names the column.
pub struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> Reader<'a> {
    /// A reader over `bytes`, the column called `what` in error messages.
    pub fn new(bytes: &'a [u8], what: &'static str) -> Reader<'a> {
        Reader {
            bytes,
            pos: 0,
            what,
        }
    }

    /// The next integer.
    #[inline]
    pub fn next(&mut self) -> Result<u64, String> {
        match self.bytes.get(self.pos) {
            Some(&b) if b < 0x80 => {
                self.pos += 1;
                Ok(u64::from(b))
            }
            _ => self.next_long(),
        }
    }

    /// [`next`](Self::next) for integers of more than one byte (and errors).
    fn next_long(&mut self) -> Result<u64, String> {
        let mut x: u64 = 0;
        for shift in (0..64).step_by(7) {
            let Some(&b) = self.bytes.get(self.pos) else {
                return Err(format!("the {} column ends early", self.what));
            };
            self.pos += 1;
            let low = u64::from(b & 0x7f);
            if shift == 63 && low > 1 {
                break;
            }
            x |= low << shift;
            if b & 0x80 == 0 {
                return Ok(x);
            }
        }
        Err(format!(
            "an integer out of range in the {} column",
            self.what
        ))
    }

    /// Whether every byte has been read.
    pub fn is_done(&self) -> bool {
        self.pos == self.bytes.len()
    }

    /// Fails unless every byte has been read.
    pub fn finish(&self) -> Result<(), String> {
        if self.is_done() {
            Ok(())
        } else {
            Err(format!(
                "{} stray bytes at the end of the {} column",
                self.bytes.len() - self.pos,
                self.what
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let xs = [0, 1, 127, 128, 300, u32::MAX as u64, u64::MAX - 1, u64::MAX];
        let mut out = Vec::new();
        for &x in &xs {
            put(&mut out, x);
        }
        let mut r = Reader::new(&out, "test");
        for &x in &xs {
            assert_eq!(r.next().unwrap(), x);
        }
        r.finish().unwrap();
        assert!(r.next().unwrap_err().contains("ends early"));
        // Ten bytes of continuation: more than 64 bits.
        let mut r = Reader::new(&[0xff; 11], "test");
        assert!(r.next().unwrap_err().contains("out of range"));
        // The tenth byte may only carry the top bit.
        let mut r = Reader::new(
            &[0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x02],
            "t",
        );
        assert!(r.next().is_err());
        let r = Reader::new(&[0], "t");
        assert!(r.finish().unwrap_err().contains("stray"));
    }
}
