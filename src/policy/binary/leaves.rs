//! The leaf values of the node table, in entry order, in three byte columns.
//!
//! Alpha vectors rarely compress as diagrams (IPPC sysadmin's are complete
//! trees: every leaf a distinct value), so their leaves are most of a binary
//! file, and the low mantissa bits of computed values are as good as random:
//! no general-purpose compressor shrinks them. Two things do:
//! - many values are an earlier value plus a short number (in sysadmin, 13% of
//!   the leaves are another leaf of the same vector minus exactly 1: a reward),
//!   found by the low 32 bits of the mantissa, which such a sum leaves alone;
//! - the others differ from the previous leaf by an integer (of their bit
//!   patterns) whose high bytes are nearly constant, stored as byte planes
//!   (every first byte, then every second byte, ...) so that the compressor
//!   sees those high bytes together.
//!
//! Columns, one entry per leaf:
//! - `refs`: a varint, 0 for a literal, `k` for "leaf `i - k` plus a diff";
//! - `diffs`: for each such leaf the diff as an `f32` (4 bytes, little-endian;
//!   `earlier + diff as f64` must give the value's exact bits);
//! - `literals`: for each literal the zigzag of `bits(x) - bits(previous leaf)`
//!   (wrapping, as `i64`), as 8 byte planes of all the literals.
//!
//! Every bit pattern round-trips, including `-0.0`, infinities and NaNs (which
//! are only ever literals).

use hashbrown::HashMap;

use super::varint::{self, Reader};

/// The encoded leaves.
#[derive(Debug, Default, PartialEq)]
pub struct LeafColumns {
    /// 0 (literal) or the distance back to the leaf this one adds a diff to.
    pub refs: Vec<u8>,
    /// The diffs of the non-literal leaves, as `f32` bits, little-endian.
    pub diffs: Vec<u8>,
    /// The literals' zigzagged deltas, as 8 byte planes.
    pub literals: Vec<u8>,
}

fn zigzag(x: i64) -> u64 {
    ((x << 1) ^ (x >> 63)) as u64
}

fn unzigzag(x: u64) -> i64 {
    ((x >> 1) as i64) ^ -((x & 1) as i64)
}

/// The diff that takes `earlier` to `x` exactly, when it is short (an `f32`).
fn short_diff(earlier: f64, x: f64) -> Option<f32> {
    if !earlier.is_finite() || !x.is_finite() {
        return None;
    }
    let d = x - earlier;
    let f = d as f32;
    (f64::from(f) == d && (earlier + f64::from(f)).to_bits() == x.to_bits()).then_some(f)
}

/// Encodes leaves block by block; a leaf may refer to any earlier leaf.
#[derive(Default)]
pub struct Encoder {
    /// The latest leaf with each value of the low 32 bits (tables have
    /// fewer than 2^32 entries).
    latest: HashMap<u32, u32>,
    /// The bits of the last leaf encoded.
    prev: u64,
    deltas: Vec<u64>,
}

impl Encoder {
    /// Encodes `leaves[range]` into `out` (cleared first); every leaf before
    /// `range` must have been encoded, in order.
    pub fn block(&mut self, leaves: &[f64], range: std::ops::Range<usize>, out: &mut LeafColumns) {
        out.refs.clear();
        out.diffs.clear();
        out.literals.clear();
        self.deltas.clear();
        for i in range {
            let x = leaves[i];
            let bits = x.to_bits();
            let found = self
                .latest
                .insert(bits as u32, i as u32)
                .and_then(|j| short_diff(leaves[j as usize], x).map(|d| (i - j as usize, d)));
            match found {
                Some((k, d)) => {
                    varint::put(&mut out.refs, k as u64);
                    out.diffs.extend_from_slice(&d.to_bits().to_le_bytes());
                }
                None => {
                    varint::put(&mut out.refs, 0);
                    self.deltas
                        .push(zigzag(bits.wrapping_sub(self.prev) as i64));
                }
            }
            self.prev = bits;
        }
        let n = self.deltas.len();
        out.literals.resize(8 * n, 0);
        for (l, d) in self.deltas.iter().enumerate() {
            for (plane, b) in d.to_le_bytes().into_iter().enumerate() {
                out.literals[plane * n + l] = b;
            }
        }
    }
}

/// Encodes `leaves` as one block.
#[cfg(test)]
pub fn encode(leaves: &[f64]) -> LeafColumns {
    let mut out = LeafColumns::default();
    Encoder::default().block(leaves, 0..leaves.len(), &mut out);
    out
}

/// Decodes the leaves of one block, one at a time (each may refer to earlier
/// ones, of any block).
pub struct Decoder<'a> {
    refs: Reader<'a>,
    diffs: &'a [u8],
    literals: &'a [u8],
    /// Number of literals (the length of each plane).
    planes: usize,
    next_diff: usize,
    next_literal: usize,
    prev: u64,
}

impl<'a> Decoder<'a> {
    /// A decoder over one block's columns; `prev` is the bits of the last
    /// leaf of the blocks before (0 for the first).
    pub fn new(
        refs: &'a [u8],
        diffs: &'a [u8],
        literals: &'a [u8],
        prev: u64,
    ) -> Result<Decoder<'a>, String> {
        if diffs.len() % 4 != 0 || literals.len() % 8 != 0 {
            return Err("the leaf columns have a partial value".into());
        }
        Ok(Decoder {
            refs: Reader::new(refs, "leaf reference"),
            diffs,
            literals,
            planes: literals.len() / 8,
            next_diff: 0,
            next_literal: 0,
            prev,
        })
    }

    /// The bits of the last leaf decoded (for the next block).
    pub fn prev(&self) -> u64 {
        self.prev
    }

    /// The next leaf; `earlier` holds every leaf decoded so far, in order.
    #[inline]
    pub fn next(&mut self, earlier: &[f64]) -> Result<f64, String> {
        let k = self.refs.next()?;
        let bits = if k == 0 {
            let l = self.next_literal;
            if l >= self.planes {
                return Err("more literal leaves than the literal column holds".into());
            }
            self.next_literal += 1;
            let mut b = [0u8; 8];
            for (plane, byte) in b.iter_mut().enumerate() {
                *byte = self.literals[plane * self.planes + l];
            }
            self.prev
                .wrapping_add(unzigzag(u64::from_le_bytes(b)) as u64)
        } else {
            let i = earlier.len() as u64;
            let Some(j) = i.checked_sub(k) else {
                return Err(format!("leaf {i} refers to leaf {k} places back"));
            };
            let at = self.next_diff * 4;
            let Some(d) = self.diffs.get(at..at + 4) else {
                return Err("more diffs than the diff column holds".into());
            };
            self.next_diff += 1;
            let d = f32::from_bits(u32::from_le_bytes(d.try_into().expect("4 bytes")));
            (earlier[j as usize] + f64::from(d)).to_bits()
        };
        self.prev = bits;
        Ok(f64::from_bits(bits))
    }

    /// Fails unless every column has been read to its end.
    pub fn finish(&self) -> Result<(), String> {
        self.refs.finish()?;
        if self.next_diff * 4 != self.diffs.len() || self.next_literal != self.planes {
            return Err("stray values at the end of the leaf columns".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip(leaves: &[f64]) -> LeafColumns {
        let cols = encode(leaves);
        let mut d = Decoder::new(&cols.refs, &cols.diffs, &cols.literals, 0).unwrap();
        let mut out = Vec::new();
        for _ in leaves {
            let x = d.next(&out).unwrap();
            out.push(x);
        }
        d.finish().unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&out), bits(leaves));
        cols
    }

    #[test]
    fn every_bit_pattern_round_trips() {
        let odd = [
            0.0,
            -0.0,
            1.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -f64::NAN,
            f64::from_bits(0x7ff0_0000_0000_0001),
            f64::MIN_POSITIVE,
            f64::MAX,
            f64::MIN,
            5e-324,
            -1.0,
        ];
        round_trip(&odd);
        round_trip(&[]);
        let mut x = 0.1f64;
        let many: Vec<f64> = (0..5000)
            .map(|i| {
                x = x * 1.000_123 + 0.37;
                if i % 7 == 3 {
                    x - 1.0
                } else {
                    x
                }
            })
            .collect();
        round_trip(&many);
    }

    #[test]
    fn values_one_apart_are_diffs() {
        // Every second value is the one before minus 1: exact, short.
        let mut v = Vec::new();
        let mut x = 150.123_456_789_012_34_f64;
        for _ in 0..100 {
            v.push(x);
            v.push(x - 1.0);
            x += 0.297_531_864_2;
        }
        let cols = round_trip(&v);
        assert_eq!(cols.diffs.len(), 4 * 100, "one diff per pair");
        assert_eq!(cols.literals.len(), 8 * 100);
    }

    #[test]
    fn blocks_refer_to_earlier_blocks() {
        let mut v: Vec<f64> = Vec::new();
        for i in 0..150 {
            // Values with unrelated low bits, each followed by itself minus 1.
            let x = 130.0 + (f64::from(i) * 0.618_033_988_749_895).fract() * 50.0;
            v.extend([x, x - 1.0]);
        }
        let mut enc = Encoder::default();
        let mut out = Vec::new();
        let mut prev = 0;
        let mut diffs = 0;
        // Blocks that split every pair: the second of a pair refers back
        // into the block before.
        for r in [0..1, 1..101, 101..299, 299..300] {
            let mut cols = LeafColumns::default();
            enc.block(&v, r.clone(), &mut cols);
            diffs += cols.diffs.len() / 4;
            let mut d = Decoder::new(&cols.refs, &cols.diffs, &cols.literals, prev).unwrap();
            for _ in r {
                let x = d.next(&out).unwrap();
                out.push(x);
            }
            d.finish().unwrap();
            prev = d.prev();
        }
        assert_eq!(out, v);
        assert_eq!(diffs, 150);
    }

    #[test]
    fn corrupt_columns_are_errors() {
        let cols = encode(&[1.5, 0.5, 2.25]);
        // A reference before the first leaf.
        let mut d = Decoder::new(&[3], &[0; 4], &[], 0).unwrap();
        assert!(d.next(&[]).is_err());
        // A literal the literal column does not hold.
        let mut d = Decoder::new(&[0], &[], &[], 0).unwrap();
        assert!(d.next(&[]).is_err());
        // A diff the diff column does not hold.
        let mut d = Decoder::new(&[1], &[], &[], 0).unwrap();
        assert!(d.next(&[1.0]).is_err());
        // Partial values, stray values.
        assert!(Decoder::new(&cols.refs, &cols.diffs, &cols.literals[1..], 0).is_err());
        assert!(Decoder::new(&cols.refs, &[0; 3], &cols.literals, 0).is_err());
        let mut d = Decoder::new(&cols.refs, &cols.diffs, &cols.literals, 0).unwrap();
        let mut out = vec![];
        for _ in 0..2 {
            let x = d.next(&out).unwrap();
            out.push(x);
        }
        assert!(d.finish().is_err(), "one leaf left");
    }
}
