//! The node table as a sequence of blocks of byte columns, so that a reader
//! holds one block at a time, not the whole table twice.
//!
//! Each block covers consecutive entries (at most [`BLOCK_ENTRIES`], and at
//! most [`BLOCK_KIDS`] children unless one node has more) and is written as
//! six varints (its number of entries, then the lengths of its five columns)
//! followed by the columns:
//! - `kinds`: per entry a varint, 0 for a leaf, `v + 1` for a node on table
//!   variable `v` (the number of children is that variable's arity, so it is
//!   not stored);
//! - `kids`: per node, per child, the varint `i - k` for child entry `k` of
//!   entry `i` (at least 1; in a post-order table most are small);
//! - the leaves' `refs`, `diffs` and `literals` ([`super::leaves`]).
//!
//! Where each node's children start, and which leaf a leaf entry is, are
//! recomputed on load.

use std::io::{Read, Write};

use add::{PackedTable, TableEntry, TableVar};

use super::leaves::{self, LeafColumns};
use super::varint::{self, Reader};
use super::{read_bytes, read_varint};

/// Most entries in a block.
pub const BLOCK_ENTRIES: usize = 1 << 16;
/// Most children in a block (unless a single node has more).
pub const BLOCK_KIDS: usize = 1 << 18;

/// The counts a reader checks the blocks against.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Counts {
    /// Entries.
    pub entries: u64,
    /// Children of all nodes.
    pub kids: u64,
    /// Leaves.
    pub leaves: u64,
}

/// The counts of `t`.
pub fn counts(t: &PackedTable) -> Counts {
    Counts {
        entries: t.len() as u64,
        kids: t.kid_count() as u64,
        leaves: t.leaf_count() as u64,
    }
}

/// Writes the entries of `t` as blocks.
pub fn write(t: &PackedTable, out: &mut impl Write) -> std::io::Result<()> {
    let mut leaf_enc = leaves::Encoder::default();
    let mut leaf_cols = LeafColumns::default();
    let (mut kinds, mut kids) = (Vec::new(), Vec::new());
    let mut next_leaf = 0usize;
    let mut start = 0usize;
    while start < t.len() {
        kinds.clear();
        kids.clear();
        let (mut end, mut kid_count, mut leaf_count) = (start, 0usize, 0usize);
        while end < t.len() && end - start < BLOCK_ENTRIES {
            match t.entry(end).expect("in range") {
                TableEntry::Leaf(_) => {
                    kinds.push(0);
                    leaf_count += 1;
                }
                TableEntry::Node(v, ks) => {
                    if kid_count > 0 && kid_count + ks.len() > BLOCK_KIDS {
                        break;
                    }
                    varint::put(&mut kinds, u64::from(v) + 1);
                    for &k in ks {
                        varint::put(&mut kids, (end - k as usize) as u64);
                    }
                    kid_count += ks.len();
                }
            }
            end += 1;
        }
        leaf_enc.block(
            t.leaves(),
            next_leaf..next_leaf + leaf_count,
            &mut leaf_cols,
        );
        next_leaf += leaf_count;
        let mut head = Vec::new();
        varint::put(&mut head, (end - start) as u64);
        for col in [
            &kinds,
            &kids,
            &leaf_cols.refs,
            &leaf_cols.diffs,
            &leaf_cols.literals,
        ] {
            varint::put(&mut head, col.len() as u64);
        }
        out.write_all(&head)?;
        for col in [
            &kinds,
            &kids,
            &leaf_cols.refs,
            &leaf_cols.diffs,
            &leaf_cols.literals,
        ] {
            out.write_all(col)?;
        }
        start = end;
    }
    Ok(())
}

/// Reads the blocks of a table over `vars` with `counts` (the roots are added
/// by the caller). Every failure is a message; what is reserved in advance is
/// at most `reserve_cap` entries, whatever the counts claim.
pub fn read(
    vars: Vec<TableVar>,
    counts: Counts,
    input: &mut impl Read,
    reserve_cap: u64,
) -> Result<PackedTable, String> {
    let cap = |n: u64| n.min(reserve_cap) as usize;
    let mut t = PackedTable::with_capacity(
        vars,
        cap(counts.entries),
        cap(counts.kids),
        cap(counts.leaves),
    );
    let mut cols: [Vec<u8>; 5] = Default::default();
    let mut prev_leaf = 0u64;
    let mut buf: Vec<u32> = Vec::new();
    let mut i = 0u64;
    while i < counts.entries {
        let n = read_varint(input)?;
        if n == 0 || n > BLOCK_ENTRIES as u64 || n > counts.entries - i {
            return Err(format!("a block of {n} entries at entry {i}"));
        }
        let mut lens = [0u64; 5];
        for l in &mut lens {
            *l = read_varint(input)?;
        }
        for (col, &len) in cols.iter_mut().zip(&lens) {
            read_bytes(input, len, col)?;
        }
        let [kinds, kids, refs, diffs, literals] = &cols;
        let mut kinds = Reader::new(kinds, "entry kind");
        let mut kids = Reader::new(kids, "child");
        let mut leaves = leaves::Decoder::new(refs, diffs, literals, prev_leaf)?;
        for _ in 0..n {
            let k = kinds.next()?;
            if k == 0 {
                let x = leaves.next(t.leaves())?;
                t.push_leaf(x).map_err(|e| e.to_string())?;
            } else {
                let var = usize::try_from(k - 1)
                    .ok()
                    .and_then(|v| t.vars().get(v))
                    .ok_or_else(|| format!("entry {i}: variable {} not recorded", k - 1))?;
                buf.clear();
                for _ in 0..var.arity {
                    let d = kids.next()?;
                    match i.checked_sub(d) {
                        Some(kid) if d > 0 => buf.push(kid as u32),
                        _ => return Err(format!("node {i}: a child {d} entries back")),
                    }
                }
                t.push_node((k - 1) as u32, &buf)
                    .map_err(|e| e.to_string())?;
            }
            i += 1;
        }
        kinds.finish()?;
        kids.finish()?;
        leaves.finish()?;
        prev_leaf = leaves.prev();
    }
    if (t.kid_count() as u64, t.leaf_count() as u64) != (counts.kids, counts.leaves) {
        return Err(format!(
            "the table has {} children and {} leaves, its header says {} and {}",
            t.kid_count(),
            t.leaf_count(),
            counts.kids,
            counts.leaves
        ));
    }
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn var(name: &str, arity: usize) -> TableVar {
        TableVar {
            name: name.into(),
            arity,
        }
    }

    fn sample() -> PackedTable {
        let mut t = PackedTable::new(vec![var("x", 2), var("y", 3)]);
        let a = t.push_leaf(1.5).unwrap();
        let b = t.push_leaf(-2.0).unwrap();
        let n = t.push_node(0, &[a, b]).unwrap();
        let c = t.push_leaf(0.0).unwrap();
        t.push_node(1, &[n, c, a]).unwrap();
        t
    }

    fn back(t: &PackedTable, bytes: &[u8]) -> Result<PackedTable, String> {
        read(t.vars().to_vec(), counts(t), &mut &bytes[..], 1 << 20)
    }

    #[test]
    fn round_trip() {
        let t = sample();
        let mut bytes = Vec::new();
        write(&t, &mut bytes).unwrap();
        // One block: 5 entries, the column lengths (kinds, kids, leaf
        // references: -2 is 1.5 - 3.5, 0 is -2 + 2), then the columns.
        assert_eq!(bytes[..6], [5, 5, 5, 3, 8, 8]);
        assert_eq!(bytes[6..16], [0, 0, 1, 0, 2, 2, 1, 2, 1, 4]);
        assert_eq!(back(&t, &bytes).unwrap(), t);
    }

    /// A table of many blocks, with children and leaf references across them.
    #[test]
    fn many_blocks() {
        let mut t = PackedTable::new(vec![var("x", 2), var("w", 300)]);
        let mut prev = t.push_leaf(0.25).unwrap();
        for i in 0..(3 * BLOCK_ENTRIES as u32) {
            let l = t.push_leaf(130.0 + f64::from(i) / 3.0).unwrap();
            t.push_leaf(129.0 + f64::from(i) / 3.0).unwrap();
            prev = t.push_node(0, &[prev, l]).unwrap();
        }
        // Wide nodes: the children limit splits blocks too.
        for _ in 0..2000 {
            let kids = vec![prev; 300];
            prev = t.push_node(1, &kids).unwrap();
        }
        let mut bytes = Vec::new();
        write(&t, &mut bytes).unwrap();
        assert_eq!(back(&t, &bytes).unwrap(), t);
    }

    #[test]
    fn corrupt_blocks_are_errors() {
        let t = sample();
        let mut good = Vec::new();
        write(&t, &mut good).unwrap();
        let bad = |f: &dyn Fn(&mut Vec<u8>)| {
            let mut b = good.clone();
            f(&mut b);
            assert!(back(&t, &b).is_err(), "{b:?} was accepted");
        };
        bad(&|b| b[0] = 0); // an empty block
        bad(&|b| b[0] = 6); // more entries than the table
        bad(&|b| b[1] = 4); // a kinds column that ends early
        bad(&|b| b[10] = 9); // variable 8 not recorded
        bad(&|b| b[11] = 0); // a node its own child
        bad(&|b| b[11] = 3); // before the first entry
        bad(&|b| {
            b.pop();
        }); // truncated
        bad(&|b| b.truncate(3));
        bad(&|b| b.clear());
        assert!(read(vec![var("x", 2)], counts(&t), &mut &good[..], 99).is_err());
        let wrong = Counts {
            leaves: 4,
            ..counts(&t)
        };
        assert!(read(t.vars().to_vec(), wrong, &mut &good[..], 99).is_err());
    }
}
