//! [`PackedTable`]: the content of an [`AddTable`] in flat arrays.
//!
//! An [`AddTable`] keeps one `Vec` of children per node, which costs about 64
//! bytes per binary node in memory; a [`PackedTable`] keeps the same entries in
//! four flat arrays (about 16 bytes per binary node or leaf), checks its
//! invariants as entries are added, and serialises through serde exactly as the
//! [`AddTable`] with the same content (so a text file written from either is the
//! same, byte for byte).

use std::fmt;

use hashbrown::HashMap;
use serde::de::{self, DeserializeSeed, MapAccess, SeqAccess, Visitor};
use serde::ser::{SerializeSeq, SerializeStruct};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::{AddTable, TableNode, TableVar};
use crate::error::{AddError, AddResult};
use crate::manager::{Add, Manager};

/// `kinds` value of a leaf entry.
const LEAF_KIND: u32 = u32::MAX;

/// One entry of a [`PackedTable`], borrowed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename = "TableNode")]
pub enum TableEntry<'a> {
    /// A leaf value.
    Leaf(f64),
    /// A decision on the table's variable of this index, with one child per
    /// value (indices of earlier entries).
    Node(u32, &'a [u32]),
}

/// A set of diagrams over one shared node table, in flat arrays: the same
/// content as an [`AddTable`] (variables, entries children before parents,
/// roots), with its invariants checked as it is built. Every node's variable is
/// recorded, it has one child per value of that variable, its children are
/// earlier entries, and every root is an entry.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PackedTable {
    vars: Vec<TableVar>,
    /// Per entry: [`LEAF_KIND`], or the index of the node's variable in `vars`.
    kinds: Vec<u32>,
    /// Per entry: the leaf's index in `leaves`, or the node's first child in `kids`.
    slots: Vec<u32>,
    /// Children of every node, node after node (entry indices).
    kids: Vec<u32>,
    /// Leaf values, in entry order.
    leaves: Vec<f64>,
    /// One entry index per diagram.
    roots: Vec<u32>,
}

fn invalid(message: String) -> AddError {
    AddError::Invalid(message)
}

impl PackedTable {
    /// An empty table over `vars`.
    pub fn new(vars: Vec<TableVar>) -> PackedTable {
        PackedTable {
            vars,
            ..PackedTable::default()
        }
    }

    /// An empty table over `vars` with room for `entries` entries, `kids`
    /// children and `leaves` leaves.
    pub fn with_capacity(
        vars: Vec<TableVar>,
        entries: usize,
        kids: usize,
        leaves: usize,
    ) -> PackedTable {
        PackedTable {
            vars,
            kinds: Vec::with_capacity(entries),
            slots: Vec::with_capacity(entries),
            kids: Vec::with_capacity(kids),
            leaves: Vec::with_capacity(leaves),
            roots: Vec::new(),
        }
    }

    /// The variables used by the nodes.
    #[inline]
    pub fn vars(&self) -> &[TableVar] {
        &self.vars
    }

    /// Number of entries (leaves and nodes).
    #[inline]
    pub fn len(&self) -> usize {
        self.kinds.len()
    }

    /// Whether the table has no entries.
    pub fn is_empty(&self) -> bool {
        self.kinds.is_empty()
    }

    /// Number of leaf entries.
    pub fn leaf_count(&self) -> usize {
        self.leaves.len()
    }

    /// Total number of children over all nodes.
    pub fn kid_count(&self) -> usize {
        self.kids.len()
    }

    /// The leaf values, in entry order.
    #[inline]
    pub fn leaves(&self) -> &[f64] {
        &self.leaves
    }

    /// The roots: one entry index per diagram, in export order.
    pub fn roots(&self) -> &[u32] {
        &self.roots
    }

    /// Entry `i`, if there is one.
    #[inline]
    pub fn entry(&self, i: usize) -> Option<TableEntry<'_>> {
        let kind = *self.kinds.get(i)?;
        let slot = self.slots[i] as usize;
        Some(if kind == LEAF_KIND {
            TableEntry::Leaf(self.leaves[slot])
        } else {
            let arity = self.vars[kind as usize].arity;
            TableEntry::Node(kind, &self.kids[slot..slot + arity])
        })
    }

    /// The children of entry `i` (empty for a leaf or an index out of range).
    pub fn kids_of(&self, i: usize) -> &[u32] {
        match self.entry(i) {
            Some(TableEntry::Node(_, kids)) => kids,
            _ => &[],
        }
    }

    /// Every entry, in order.
    pub fn entries(&self) -> impl ExactSizeIterator<Item = TableEntry<'_>> + '_ {
        (0..self.len()).map(|i| self.entry(i).expect("in range"))
    }

    /// Appends a leaf; returns its entry index.
    #[inline]
    pub fn push_leaf(&mut self, value: f64) -> AddResult<u32> {
        let i = self.next_index()?;
        let slot = u32::try_from(self.leaves.len())
            .map_err(|_| invalid("more than 2^32 leaves".into()))?;
        self.leaves.push(value);
        self.kinds.push(LEAF_KIND);
        self.slots.push(slot);
        Ok(i)
    }

    /// Appends a node on variable `var` (an index into [`vars`](Self::vars))
    /// with these children, which must be earlier entries, one per value of
    /// the variable; returns its entry index.
    #[inline]
    pub fn push_node(&mut self, var: u32, kids: &[u32]) -> AddResult<u32> {
        let i = self.next_index()?;
        let tv = self
            .vars
            .get(var as usize)
            .ok_or_else(|| invalid(format!("node {i}: variable {var} not recorded")))?;
        if kids.len() != tv.arity {
            return Err(invalid(format!(
                "node {i}: {} children for `{}` with {} values",
                kids.len(),
                tv.name,
                tv.arity
            )));
        }
        if let Some(k) = kids.iter().find(|&&k| k >= i) {
            return Err(invalid(format!(
                "node {i}: child {k} is not an earlier entry"
            )));
        }
        let slot = u32::try_from(self.kids.len())
            .ok()
            .filter(|s| s.checked_add(kids.len() as u32).is_some())
            .ok_or_else(|| invalid("more than 2^32 children".into()))?;
        self.kids.extend_from_slice(kids);
        self.kinds.push(var);
        self.slots.push(slot);
        Ok(i)
    }

    /// Appends a root (an entry index).
    #[inline]
    pub fn push_root(&mut self, entry: u32) -> AddResult<()> {
        if entry as usize >= self.len() {
            return Err(invalid(format!(
                "root entry {entry} out of range ({} entries)",
                self.len()
            )));
        }
        self.roots.push(entry);
        Ok(())
    }

    #[inline]
    fn next_index(&self) -> AddResult<u32> {
        u32::try_from(self.len())
            .ok()
            .filter(|&i| i != u32::MAX)
            .ok_or_else(|| invalid("more than 2^32 - 1 entries".into()))
    }

    /// The same content as an [`AddTable`].
    pub fn to_table(&self) -> AddTable {
        AddTable {
            vars: self.vars.clone(),
            nodes: self
                .entries()
                .map(|e| match e {
                    TableEntry::Leaf(x) => TableNode::Leaf(x),
                    TableEntry::Node(v, kids) => TableNode::Node(v, kids.to_vec()),
                })
                .collect(),
            roots: self.roots.clone(),
        }
    }

    /// Packs an [`AddTable`], checking it (see [`PackedTable`]).
    pub fn from_table(table: &AddTable) -> AddResult<PackedTable> {
        let kids = table
            .nodes
            .iter()
            .map(|n| match n {
                TableNode::Leaf(_) => 0,
                TableNode::Node(_, k) => k.len(),
            })
            .sum();
        let leaves = table
            .nodes
            .iter()
            .filter(|n| matches!(n, TableNode::Leaf(_)))
            .count();
        let mut p = PackedTable::with_capacity(table.vars.clone(), table.nodes.len(), kids, leaves);
        for n in &table.nodes {
            match n {
                TableNode::Leaf(x) => p.push_leaf(*x)?,
                TableNode::Node(v, kids) => p.push_node(*v, kids)?,
            };
        }
        for &r in &table.roots {
            p.push_root(r)?;
        }
        Ok(p)
    }

    /// The number of distinct entries reachable from entry `root` (nodes and
    /// leaves, as `Manager::node_count` counts them). `marks` is scratch space:
    /// reusing it across calls saves clearing or allocating one flag per entry
    /// each time.
    pub fn reachable_count(&self, root: u32, marks: &mut Marks) -> usize {
        let mut n = 0;
        self.visit(root, marks, |_, _| n += 1);
        n
    }

    /// Calls `f(index, entry)` once for every entry reachable from entry
    /// `root` (in no particular order), using `marks` as in
    /// [`reachable_count`](Self::reachable_count).
    pub fn visit(&self, root: u32, marks: &mut Marks, mut f: impl FnMut(u32, TableEntry<'_>)) {
        marks.next(self.len());
        let mut stack = std::mem::take(&mut marks.stack);
        stack.clear();
        stack.push(root);
        while let Some(i) = stack.pop() {
            if !marks.mark(i) {
                continue;
            }
            let Some(e) = self.entry(i as usize) else {
                continue;
            };
            if let TableEntry::Node(_, kids) = e {
                stack.extend_from_slice(kids);
            }
            f(i, e);
        }
        marks.stack = stack;
    }
}

/// Scratch marks for [`PackedTable::visit`]: one bit per entry and the list
/// of entries marked, so that a traversal costs what it visits, not the size
/// of the table, and repeated traversals allocate nothing.
#[derive(Clone, Debug, Default)]
pub struct Marks {
    bits: Vec<u64>,
    touched: Vec<u32>,
    stack: Vec<u32>,
}

impl Marks {
    /// Starts a new traversal over `len` entries.
    fn next(&mut self, len: usize) {
        for &i in &self.touched {
            self.bits[i as usize / 64] &= !(1 << (i % 64));
        }
        self.touched.clear();
        let words = len.div_ceil(64);
        if self.bits.len() < words {
            self.bits.resize(words, 0);
        }
    }

    /// Marks entry `i`; false if it was already marked (or is out of range).
    #[inline]
    fn mark(&mut self, i: u32) -> bool {
        let (w, b) = (i as usize / 64, i % 64);
        match self.bits.get_mut(w) {
            Some(word) if *word & (1 << b) == 0 => {
                *word |= 1 << b;
                self.touched.push(i);
                true
            }
            _ => false,
        }
    }
}

impl Manager {
    /// Exports `fs` into one [`PackedTable`] whose nodes they share (the same
    /// entries, in the same order, as [`Manager::export`]).
    pub fn export_packed(&self, fs: &[Add]) -> AddResult<PackedTable> {
        let roots_raw = fs
            .iter()
            .map(|&f| self.raw(f))
            .collect::<AddResult<Vec<_>>>()?;
        let mut index: HashMap<u32, u32> = HashMap::new();
        let mut var_index: HashMap<u32, u32> = HashMap::new();
        let mut table = PackedTable::default();
        let mut kids: Vec<u32> = Vec::new();
        for &r in &roots_raw {
            // Iterative post-order.
            let mut stack: Vec<(u32, bool)> = vec![(r, false)];
            while let Some((x, expanded)) = stack.pop() {
                if index.contains_key(&x) {
                    continue;
                }
                if Self::is_leaf(x) {
                    let i = table.push_leaf(self.leaf_value(x))?;
                    index.insert(x, i);
                    continue;
                }
                if !expanded {
                    stack.push((x, true));
                    for &k in self.kids(x).iter().rev() {
                        if !index.contains_key(&k) {
                            stack.push((k, false));
                        }
                    }
                    continue;
                }
                let v = self.level(x);
                let vi = *var_index.entry(v).or_insert_with(|| {
                    table.vars.push(TableVar {
                        name: self.vars[v as usize].name.clone(),
                        arity: self.vars[v as usize].arity as usize,
                    });
                    (table.vars.len() - 1) as u32
                });
                kids.clear();
                kids.extend(self.kids(x).iter().map(|k| index[k]));
                let i = table.push_node(vi, &kids)?;
                index.insert(x, i);
            }
            table.push_root(index[&r])?;
        }
        Ok(table)
    }

    /// Imports a [`PackedTable`]: variables are matched by name (and must have
    /// the recorded domain size). Returns one handle per root.
    pub fn import_packed(&mut self, table: &PackedTable) -> AddResult<Vec<Add>> {
        let ids = self.import_entries(table, None)?;
        Ok(table
            .roots
            .iter()
            .map(|&r| self.wrap(ids[r as usize]))
            .collect())
    }

    /// Imports only the diagrams of some roots of a [`PackedTable`] (`roots`
    /// indexes [`PackedTable::roots`]), and only the entries they reach: a
    /// reader that needs one step of a large policy now pays for that step.
    /// Returns one handle per element of `roots`; the handles are the ones
    /// [`import_packed`](Self::import_packed) gives for those roots.
    pub fn import_packed_roots(
        &mut self,
        table: &PackedTable,
        roots: &[u32],
    ) -> AddResult<Vec<Add>> {
        let entries = roots
            .iter()
            .map(|&r| {
                table.roots.get(r as usize).copied().ok_or_else(|| {
                    AddError::Invalid(format!(
                        "root {r} out of range ({} roots)",
                        table.roots.len()
                    ))
                })
            })
            .collect::<AddResult<Vec<u32>>>()?;
        let mut wanted = vec![false; table.len()];
        let mut stack = entries.clone();
        while let Some(i) = stack.pop() {
            if !std::mem::replace(&mut wanted[i as usize], true) {
                stack.extend_from_slice(table.kids_of(i as usize));
            }
        }
        let ids = self.import_entries(table, Some(&wanted))?;
        Ok(entries
            .iter()
            .map(|&e| self.wrap(ids[e as usize]))
            .collect())
    }

    /// The manager's id of every entry of `table` (of the `wanted` ones; the
    /// others are left as 0).
    fn import_entries(
        &mut self,
        table: &PackedTable,
        wanted: Option<&[bool]>,
    ) -> AddResult<Vec<u32>> {
        let mut vars = Vec::with_capacity(table.vars.len());
        for tv in &table.vars {
            let v = self.find_var(&tv.name).ok_or_else(|| {
                AddError::Invalid(format!("unknown variable `{}` in table", tv.name))
            })?;
            if self.arity(v) != tv.arity {
                return Err(AddError::Invalid(format!(
                    "variable `{}` has {} values, the table says {}",
                    tv.name,
                    self.arity(v),
                    tv.arity
                )));
            }
            vars.push(v.0);
        }
        let mut ids: Vec<u32> = Vec::with_capacity(table.len());
        let mut ks: Vec<u32> = Vec::new();
        for (i, e) in table.entries().enumerate() {
            if wanted.is_some_and(|w| !w[i]) {
                ids.push(0);
                continue;
            }
            let id = match e {
                TableEntry::Leaf(x) => self.leaf(x)?,
                TableEntry::Node(vi, kids) => {
                    ks.clear();
                    // Children are earlier entries (a table invariant), and
                    // wanted when their parent is.
                    ks.extend(kids.iter().map(|&k| ids[k as usize]));
                    self.mux_rec(vars[vi as usize], &ks)?
                }
            };
            ids.push(id);
        }
        Ok(ids)
    }
}

// ----- serde: the same as `AddTable` ---------------------------------------------

/// The entries as a sequence of `TableNode`s.
struct EntriesSer<'a>(&'a PackedTable);

impl Serialize for EntriesSer<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(self.0.len()))?;
        for e in self.0.entries() {
            seq.serialize_element(&e)?;
        }
        seq.end()
    }
}

impl Serialize for PackedTable {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut st = s.serialize_struct("AddTable", 3)?;
        st.serialize_field("vars", &self.vars)?;
        st.serialize_field("nodes", &EntriesSer(self))?;
        st.serialize_field("roots", &self.roots)?;
        st.end()
    }
}

/// Entries as read, before the variables are known (a text file may list its
/// fields in any order); checked by [`Unchecked::check`].
#[derive(Default)]
struct Unchecked {
    kinds: Vec<u32>,
    slots: Vec<u32>,
    kids: Vec<u32>,
    leaves: Vec<f64>,
}

impl Unchecked {
    fn push<E: de::Error>(&mut self, n: TableNode) -> Result<(), E> {
        let too_many = || E::custom("too many table entries");
        if self.kinds.len() >= (u32::MAX - 1) as usize {
            return Err(too_many());
        }
        match n {
            TableNode::Leaf(x) => {
                self.kinds.push(LEAF_KIND);
                self.slots
                    .push(u32::try_from(self.leaves.len()).map_err(|_| too_many())?);
                self.leaves.push(x);
            }
            TableNode::Node(v, k) => {
                if v == LEAF_KIND {
                    return Err(E::custom(format!(
                        "node {}: variable {v} not recorded",
                        self.kinds.len()
                    )));
                }
                self.kinds.push(v);
                self.slots
                    .push(u32::try_from(self.kids.len()).map_err(|_| too_many())?);
                self.kids.extend_from_slice(&k);
                if self.kids.len() > u32::MAX as usize {
                    return Err(too_many());
                }
            }
        }
        Ok(())
    }

    /// Checks the entries against `vars` and `roots`.
    fn check(self, vars: Vec<TableVar>, roots: Vec<u32>) -> Result<PackedTable, String> {
        let n = self.kinds.len();
        // A node's children run up to the next node's first child.
        let check_node = |i: usize, end: usize| -> Result<(), String> {
            let kind = self.kinds[i];
            let start = self.slots[i] as usize;
            let count = end - start;
            let tv = vars
                .get(kind as usize)
                .ok_or_else(|| format!("node {i}: variable {kind} not recorded"))?;
            if count != tv.arity {
                return Err(format!(
                    "node {i}: {count} children for `{}` with {} values",
                    tv.name, tv.arity
                ));
            }
            if let Some(k) = self.kids[start..end].iter().find(|&&k| k as usize >= i) {
                return Err(format!("node {i}: child {k} is not an earlier entry"));
            }
            Ok(())
        };
        let mut prev = None;
        for i in (0..n).filter(|&i| self.kinds[i] != LEAF_KIND) {
            if let Some(p) = prev {
                check_node(p, self.slots[i] as usize)?;
            }
            prev = Some(i);
        }
        if let Some(p) = prev {
            check_node(p, self.kids.len())?;
        }
        if let Some(r) = roots.iter().find(|&&r| r as usize >= n) {
            return Err(format!("root entry {r} out of range ({n} entries)"));
        }
        Ok(PackedTable {
            vars,
            kinds: self.kinds,
            slots: self.slots,
            kids: self.kids,
            leaves: self.leaves,
            roots,
        })
    }
}

struct EntriesSeed<'a>(&'a mut Unchecked);

impl<'de> DeserializeSeed<'de> for EntriesSeed<'_> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for EntriesSeed<'_> {
    type Value = ();
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a list of table nodes")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        while let Some(n) = seq.next_element::<TableNode>()? {
            self.0.push(n)?;
        }
        Ok(())
    }
}

const FIELDS: &[&str] = &["vars", "nodes", "roots"];

struct TableVisitor;

impl<'de> Visitor<'de> for TableVisitor {
    type Value = PackedTable;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a node table (vars, nodes, roots)")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<PackedTable, A::Error> {
        let vars: Vec<TableVar> = seq
            .next_element()?
            .ok_or_else(|| de::Error::invalid_length(0, &self))?;
        let mut entries = Unchecked::default();
        seq.next_element_seed(EntriesSeed(&mut entries))?
            .ok_or_else(|| de::Error::invalid_length(1, &self))?;
        let roots: Vec<u32> = seq
            .next_element()?
            .ok_or_else(|| de::Error::invalid_length(2, &self))?;
        entries.check(vars, roots).map_err(de::Error::custom)
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<PackedTable, A::Error> {
        let mut vars: Option<Vec<TableVar>> = None;
        let mut entries: Option<Unchecked> = None;
        let mut roots: Option<Vec<u32>> = None;
        while let Some(key) = map.next_key::<Field>()? {
            match key {
                Field::Vars => {
                    if vars.is_some() {
                        return Err(de::Error::duplicate_field("vars"));
                    }
                    vars = Some(map.next_value()?);
                }
                Field::Nodes => {
                    if entries.is_some() {
                        return Err(de::Error::duplicate_field("nodes"));
                    }
                    let mut e = Unchecked::default();
                    map.next_value_seed(EntriesSeed(&mut e))?;
                    entries = Some(e);
                }
                Field::Roots => {
                    if roots.is_some() {
                        return Err(de::Error::duplicate_field("roots"));
                    }
                    roots = Some(map.next_value()?);
                }
            }
        }
        let vars = vars.ok_or_else(|| de::Error::missing_field("vars"))?;
        let entries = entries.ok_or_else(|| de::Error::missing_field("nodes"))?;
        let roots = roots.ok_or_else(|| de::Error::missing_field("roots"))?;
        entries.check(vars, roots).map_err(de::Error::custom)
    }
}

enum Field {
    Vars,
    Nodes,
    Roots,
}

impl<'de> Deserialize<'de> for Field {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Field, D::Error> {
        struct FieldVisitor;
        impl Visitor<'_> for FieldVisitor {
            type Value = Field;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("`vars`, `nodes` or `roots`")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Field, E> {
                match v {
                    "vars" => Ok(Field::Vars),
                    "nodes" => Ok(Field::Nodes),
                    "roots" => Ok(Field::Roots),
                    _ => Err(de::Error::unknown_field(v, FIELDS)),
                }
            }
        }
        d.deserialize_identifier(FieldVisitor)
    }
}

impl<'de> Deserialize<'de> for PackedTable {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<PackedTable, D::Error> {
        d.deserialize_struct("AddTable", FIELDS, TableVisitor)
    }
}
