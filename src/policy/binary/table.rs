//! The node table in byte columns: what each entry is, the nodes' children,
//! and the leaves ([`super::leaves`]).
//!
//! - `kinds`: per entry a varint, 0 for a leaf, `v + 1` for a node on table
//!   variable `v` (the number of children is that variable's arity, so it is
//!   not stored);
//! - `kids`: per node, per child, the varint `i - k` for child entry `k` of
//!   entry `i` (at least 1; in a post-order table most are small).
//!
//! Where each node's children start (and which leaf a leaf entry is) is
//! recomputed on load.

use add::{PackedTable, TableEntry, TableVar};

use super::leaves::{self, LeafColumns};
use super::varint::{self, Reader};

/// The encoded table (without its roots, which the body's layout gives).
#[derive(Debug, Default, PartialEq)]
pub struct TableColumns {
    /// One varint per entry.
    pub kinds: Vec<u8>,
    /// One varint per child.
    pub kids: Vec<u8>,
    /// The leaves.
    pub leaves: LeafColumns,
}

/// Encodes the entries of `t`.
pub fn encode(t: &PackedTable) -> TableColumns {
    let mut kinds = Vec::with_capacity(t.len());
    let mut kids = Vec::with_capacity(t.kid_count());
    for (i, e) in t.entries().enumerate() {
        match e {
            TableEntry::Leaf(_) => kinds.push(0),
            TableEntry::Node(v, ks) => {
                varint::put(&mut kinds, u64::from(v) + 1);
                for &k in ks {
                    varint::put(&mut kids, (i - k as usize) as u64);
                }
            }
        }
    }
    TableColumns {
        kinds,
        kids,
        leaves: leaves::encode(t.leaves()),
    }
}

/// The column slices of an encoded table, as read from a file.
pub struct TableSlices<'a> {
    /// See [`TableColumns::kinds`].
    pub kinds: &'a [u8],
    /// See [`TableColumns::kids`].
    pub kids: &'a [u8],
    /// See [`LeafColumns::refs`].
    pub leaf_refs: &'a [u8],
    /// See [`LeafColumns::diffs`].
    pub leaf_diffs: &'a [u8],
    /// See [`LeafColumns::literals`].
    pub leaf_literals: &'a [u8],
}

/// Decodes a table over `vars` (roots are added by the caller). Every
/// failure is a message; nothing is allocated beyond what the columns hold.
pub fn decode(vars: Vec<TableVar>, c: &TableSlices<'_>) -> Result<PackedTable, String> {
    // Each entry, child and leaf takes at least one byte of its column, which
    // bounds what to reserve (pages reserved but never filled cost nothing).
    let mut t = PackedTable::with_capacity(vars, c.kinds.len(), c.kids.len(), c.leaf_refs.len());
    let mut kinds = Reader::new(c.kinds, "entry kind");
    let mut kids = Reader::new(c.kids, "child");
    let mut leaves = leaves::Decoder::new(c.leaf_refs, c.leaf_diffs, c.leaf_literals)?;
    let mut buf: Vec<u32> = Vec::new();
    let mut i = 0u64;
    while !kinds.is_done() {
        let k = kinds.next()?;
        if k == 0 {
            let x = leaves.next(t.leaves())?;
            t.push_leaf(x).map_err(|e| e.to_string())?;
            i += 1;
            continue;
        }
        let v = u32::try_from(k - 1)
            .map_err(|_| format!("entry {i}: variable {} not recorded", k - 1))?;
        let Some(var) = t.vars().get(v as usize) else {
            return Err(format!("entry {i}: variable {v} not recorded"));
        };
        buf.clear();
        for _ in 0..var.arity {
            let d = kids.next()?;
            match i.checked_sub(d) {
                Some(kid) if d > 0 => buf.push(kid as u32),
                _ => return Err(format!("node {i}: a child {d} entries back")),
            }
        }
        t.push_node(v, &buf).map_err(|e| e.to_string())?;
        i += 1;
    }
    kids.finish()?;
    leaves.finish()?;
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

    fn slices(c: &TableColumns) -> TableSlices<'_> {
        TableSlices {
            kinds: &c.kinds,
            kids: &c.kids,
            leaf_refs: &c.leaves.refs,
            leaf_diffs: &c.leaves.diffs,
            leaf_literals: &c.leaves.literals,
        }
    }

    #[test]
    fn round_trip() {
        let t = sample();
        let c = encode(&t);
        assert_eq!(c.kinds, [0, 0, 1, 0, 2]);
        assert_eq!(c.kids, [2, 1, 2, 1, 4]);
        let back = decode(t.vars().to_vec(), &slices(&c)).unwrap();
        assert_eq!(back, t);
    }

    #[test]
    fn corrupt_columns_are_errors() {
        let t = sample();
        let c = encode(&t);
        let vars = t.vars().to_vec();
        let mut bad = |f: &dyn Fn(&mut TableColumns)| {
            let mut c2 = encode(&t);
            f(&mut c2);
            let r = decode(vars.clone(), &slices(&c2));
            assert!(r.is_err(), "{c2:?} was accepted");
        };
        bad(&|c| c.kinds[4] = 9); // variable 8 not recorded
        bad(&|c| c.kinds.push(0)); // one leaf too many
        bad(&|c| c.kinds.push(0x80)); // a varint cut short
        bad(&|c| c.kids[0] = 0); // a node its own child
        bad(&|c| c.kids[0] = 3); // before the first entry
        bad(&|c| {
            c.kids.pop();
        });
        bad(&|c| c.kids.push(1));
        bad(&|c| c.leaves.refs.push(0));
        assert!(decode(vec![var("x", 2)], &slices(&c)).is_err());
    }
}
