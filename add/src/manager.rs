//! The [`Manager`]: node store, leaf table, unique table, variables and handles.

use std::sync::atomic::{AtomicU32, Ordering};

use hashbrown::{HashMap, HashTable};

use crate::cache::Cache;
use crate::error::{AddError, AddResult};

/// Largest domain size of one variable.
pub const MAX_ARITY: usize = 1 << 16;

/// Marks a node id as a leaf: the low bits index the leaf table.
pub(crate) const LEAF: u32 = 1 << 31;
/// The leaf 0.0 (always present, always index 0).
pub(crate) const ZERO: u32 = LEAF;
/// The leaf 1.0 (always present, always index 1).
pub(crate) const ONE: u32 = LEAF | 1;
/// Level of a leaf: below every variable.
pub(crate) const LEAF_LEVEL: u32 = u32::MAX;

/// Smallest store size at which [`Manager::maybe_gc`] collects.
const GC_MIN_TRIGGER: usize = 1 << 15;

static NEXT_MANAGER_ID: AtomicU32 = AtomicU32::new(1);

/// A variable of a manager. Its index is its level: variables created first are
/// nearer the root of every diagram.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct Var(pub u32);

impl Var {
    /// The variable's index (and level).
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// A handle to a diagram owned by a [`Manager`].
///
/// Handles are plain values (`Copy`), compared by identity: two handles of one
/// manager are equal exactly when they denote the same function (hash-consing makes
/// diagrams canonical). A handle stays valid until the next garbage collection that
/// was not given it as a root; using it afterwards, or with another manager, is an
/// error value ([`AddError::StaleHandle`], [`AddError::ForeignHandle`]), never a
/// silent wrong answer. `Add` deliberately implements no ordering.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Add {
    pub(crate) id: u32,
    pub(crate) mgr: u32,
    pub(crate) epoch: u32,
}

/// One internal node. For a binary variable `kids` are the two children; for a
/// variable with more values `kids[0]` is the offset of its children in the pool.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Node {
    pub(crate) var: u32,
    pub(crate) kids: [u32; 2],
}

pub(crate) struct VarInfo {
    pub(crate) name: String,
    pub(crate) values: Vec<String>,
    pub(crate) arity: u32,
}

/// Counters describing a manager.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Stats {
    /// Internal nodes currently stored (live or garbage).
    pub nodes: usize,
    /// Leaves currently stored.
    pub leaves: usize,
    /// Largest value of `nodes + leaves` seen.
    pub peak_nodes: usize,
    /// Garbage collections run.
    pub gcs: u64,
    /// Computed-table lookups.
    pub cache_lookups: u64,
    /// Computed-table hits.
    pub cache_hits: u64,
    /// Computed-table slots.
    pub cache_slots: usize,
    /// Approximate bytes held by the manager's tables.
    pub bytes: usize,
}

/// Owns every node, leaf and variable. There is no global state: two managers are
/// independent, and a handle of one is refused by the other.
pub struct Manager {
    pub(crate) id: u32,
    pub(crate) epoch: u32,
    pub(crate) vars: Vec<VarInfo>,
    var_by_name: HashMap<String, u32>,
    pub(crate) nodes: Vec<Node>,
    pub(crate) pool: Vec<u32>,
    pub(crate) unique: HashTable<u32>,
    pub(crate) leaves: Vec<f64>,
    leaf_table: HashTable<u32>,
    pub(crate) cache: Cache,
    node_limit: usize,
    /// Smallest and largest largest-table of an elimination that
    /// [`Manager::multiply_sum_out`] runs densely ([`Manager::set_dense_range`]).
    pub(crate) dense_range: (usize, usize),
    interrupt: Option<Interrupt>,
    inserts: u64,
    /// Node and leaf constructions ([`Manager::built`]).
    built: u64,
    /// [`Manager::set_build_limit`] (`u64::MAX`: none).
    build_limit: u64,
    peak: usize,
    gcs: u64,
    /// The collection inside the running operation (`op_gc`).
    pub(crate) op_gc: crate::op_gc_state::OpGc,
    /// Its partial results, held across calls that may collect.
    pub(crate) op_roots: Vec<u32>,
    /// Store size at which it collects next (`usize::MAX`: never).
    pub(crate) op_trigger: usize,
    /// [`Manager::set_op_gc`] (`usize::MAX`: off).
    pub(crate) op_gc_min: usize,
    pub(crate) op_gcs: u64,
    /// [`Manager::maybe_gc`] collects once the store holds this many nodes.
    gc_trigger: usize,
    sets: Vec<Vec<u32>>,
    set_ids: HashMap<Vec<u32>, u32>,
    /// Scratch memo stamps for traversals (indexed by node id).
    pub(crate) stamp: Vec<u32>,
    pub(crate) stamp_gen: u32,
    /// Memo of expectations (indexed by node id, valid where the slot's
    /// generation is `memo_gen`): stamp and value side by side, one cache line.
    pub(crate) memo: Vec<MemoSlot>,
    pub(crate) memo_gen: u32,
    /// Supports of diagrams asked for since the last collection (node ids are
    /// stable until then), so that solvers that ask for the support of one big
    /// diagram once per action do not traverse it every time.
    pub(crate) supports: HashMap<u32, Vec<bool>>,
}

/// One entry of [`Manager::memo`].
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct MemoSlot {
    pub(crate) gen: u32,
    pub(crate) value: f64,
}

impl Default for Manager {
    fn default() -> Self {
        Self::new()
    }
}

#[inline]
fn mix(a: u64, b: u64) -> u64 {
    let x = (a ^ b.rotate_left(32)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    x ^ (x >> 29)
}

#[inline]
fn hash_node(var: u32, kids: &[u32]) -> u64 {
    let mut h = u64::from(var).wrapping_mul(0xD6E8_FEB8_6659_FD93);
    for pair in kids.chunks(2) {
        let w = u64::from(pair[0]) << 32 | u64::from(*pair.get(1).unwrap_or(&0));
        h = mix(h, w);
    }
    h
}

#[inline]
fn hash_leaf(bits: u64) -> u64 {
    mix(bits, 0x51_7CC1_B727_220A)
}

impl Manager {
    /// An empty manager with no variables and the default tables.
    pub fn new() -> Self {
        let mut m = Manager {
            id: NEXT_MANAGER_ID.fetch_add(1, Ordering::Relaxed),
            epoch: 0,
            vars: Vec::new(),
            var_by_name: HashMap::new(),
            nodes: Vec::new(),
            pool: Vec::new(),
            unique: HashTable::new(),
            leaves: Vec::new(),
            leaf_table: HashTable::new(),
            cache: Cache::new(1 << 16, 1 << 23),
            node_limit: usize::MAX,
            dense_range: (
                crate::thresholds::DENSE_TABLE_MIN,
                crate::thresholds::DENSE_TABLE_LIMIT,
            ),
            interrupt: None,
            built: 0,
            build_limit: u64::MAX,
            inserts: 0,
            peak: 0,
            gcs: 0,
            op_gc: crate::op_gc_state::OpGc::default(),
            op_roots: Vec::new(),
            op_trigger: usize::MAX,
            op_gc_min: crate::op_gc_state::OP_GC_MIN,
            op_gcs: 0,
            gc_trigger: GC_MIN_TRIGGER,
            sets: Vec::new(),
            set_ids: HashMap::new(),
            stamp: Vec::new(),
            stamp_gen: 0,
            memo: Vec::new(),
            memo_gen: 0,
            supports: HashMap::new(),
        };
        // Leaves 0.0 and 1.0 live at fixed indices 0 and 1.
        m.leaf_raw(0.0).expect("fresh manager");
        m.leaf_raw(1.0).expect("fresh manager");
        m
    }

    // ----- variables -------------------------------------------------------------

    /// Declares a variable with `arity` values named `0`, `1`, ... . Variables are
    /// ordered by creation: the first is the root level.
    pub fn new_var(&mut self, name: &str, arity: usize) -> AddResult<Var> {
        let values: Vec<String> = (0..arity).map(|i| i.to_string()).collect();
        let refs: Vec<&str> = values.iter().map(String::as_str).collect();
        self.new_var_with_values(name, &refs)
    }

    /// Declares a variable whose values have names (used by DOT export and
    /// serialisation).
    pub fn new_var_with_values(&mut self, name: &str, values: &[&str]) -> AddResult<Var> {
        if values.len() < 2 || values.len() > MAX_ARITY {
            return Err(AddError::BadArity {
                name: name.to_string(),
                arity: values.len(),
                max: MAX_ARITY,
            });
        }
        if self.var_by_name.contains_key(name) {
            return Err(AddError::DuplicateVar(name.to_string()));
        }
        if self.vars.len() >= (LEAF_LEVEL - 1) as usize {
            return Err(AddError::Invalid("too many variables".into()));
        }
        let v = self.vars.len() as u32;
        self.vars.push(VarInfo {
            name: name.to_string(),
            values: values.iter().map(|s| s.to_string()).collect(),
            arity: values.len() as u32,
        });
        self.var_by_name.insert(name.to_string(), v);
        self.supports.clear();
        Ok(Var(v))
    }

    /// Number of declared variables.
    pub fn var_count(&self) -> usize {
        self.vars.len()
    }

    /// The variable called `name`, if any.
    pub fn find_var(&self, name: &str) -> Option<Var> {
        self.var_by_name.get(name).map(|&v| Var(v))
    }

    /// Name of a variable.
    pub fn var_name(&self, v: Var) -> &str {
        &self.vars[v.index()].name
    }

    /// Value names of a variable.
    pub fn var_values(&self, v: Var) -> &[String] {
        &self.vars[v.index()].values
    }

    /// Domain size of a variable.
    pub fn arity(&self, v: Var) -> usize {
        self.vars[v.index()].arity as usize
    }

    pub(crate) fn check_var(&self, v: Var) -> AddResult<()> {
        if v.index() < self.vars.len() {
            Ok(())
        } else {
            Err(AddError::UnknownVar(v.0))
        }
    }

    pub(crate) fn check_value(&self, v: Var, value: usize) -> AddResult<()> {
        self.check_var(v)?;
        let arity = self.arity(v);
        if value < arity {
            Ok(())
        } else {
            Err(AddError::ValueOutOfRange {
                var: self.var_name(v).to_string(),
                value,
                arity,
            })
        }
    }

    // ----- handles ---------------------------------------------------------------

    #[inline]
    pub(crate) fn wrap(&self, id: u32) -> Add {
        Add {
            id,
            mgr: self.id,
            epoch: self.epoch,
        }
    }

    #[inline]
    pub(crate) fn raw(&self, f: Add) -> AddResult<u32> {
        if f.mgr != self.id {
            Err(AddError::ForeignHandle)
        } else if f.epoch != self.epoch {
            Err(AddError::StaleHandle)
        } else {
            Ok(f.id)
        }
    }

    /// Whether `f` may be used with this manager now.
    pub fn is_valid(&self, f: Add) -> bool {
        self.raw(f).is_ok()
    }

    // ----- node access -----------------------------------------------------------

    #[inline]
    pub(crate) fn is_leaf(id: u32) -> bool {
        id & LEAF != 0
    }

    #[inline]
    pub(crate) fn leaf_value(&self, id: u32) -> f64 {
        self.leaves[(id & !LEAF) as usize]
    }

    #[inline]
    pub(crate) fn level(&self, id: u32) -> u32 {
        if Self::is_leaf(id) {
            LEAF_LEVEL
        } else {
            self.nodes[id as usize].var
        }
    }

    #[inline]
    pub(crate) fn arity_of_level(&self, var: u32) -> usize {
        self.vars[var as usize].arity as usize
    }

    /// Children of internal node `id`.
    #[inline]
    pub(crate) fn kids(&self, id: u32) -> &[u32] {
        let n = &self.nodes[id as usize];
        let ar = self.vars[n.var as usize].arity as usize;
        if ar == 2 {
            &n.kids
        } else {
            let off = n.kids[0] as usize;
            &self.pool[off..off + ar]
        }
    }

    /// Child `j` of `id` if `id` is labelled `var`, else `id` itself (the cofactor at
    /// the top level).
    #[inline]
    pub(crate) fn cof(&self, id: u32, var: u32, j: usize) -> u32 {
        if Self::is_leaf(id) {
            return id;
        }
        let n = &self.nodes[id as usize];
        if n.var != var {
            return id;
        }
        let ar = self.vars[var as usize].arity as usize;
        if ar == 2 {
            n.kids[j]
        } else {
            self.pool[n.kids[0] as usize + j]
        }
    }

    // ----- leaves ----------------------------------------------------------------

    fn leaf_raw(&mut self, value: f64) -> AddResult<u32> {
        if value.is_nan() {
            return Err(AddError::NaN);
        }
        let value = if value == 0.0 { 0.0 } else { value };
        let bits = value.to_bits();
        let h = hash_leaf(bits);
        let leaves = &self.leaves;
        if let Some(&i) = self
            .leaf_table
            .find(h, |&i| leaves[i as usize].to_bits() == bits)
        {
            return Ok(LEAF | i);
        }
        if self.leaves.len() + self.nodes.len() >= self.node_limit {
            return Err(AddError::NodeLimit {
                limit: self.node_limit,
            });
        }
        self.inserts = self.inserts.wrapping_add(1);
        self.built = self.built.wrapping_add(1);
        if self.inserts % 4096 == 0 {
            self.check_limits()?;
        }
        if self.leaves.len() >= (LEAF - 1) as usize {
            return Err(AddError::OutOfMemory { what: "leaf" });
        }
        if self.leaves.len() == self.leaves.capacity() {
            self.leaves
                .try_reserve(self.leaves.len().max(64))
                .map_err(|_| AddError::OutOfMemory { what: "leaf" })?;
        }
        let leaves = &self.leaves;
        self.leaf_table
            .try_reserve(1, |&i| hash_leaf(leaves[i as usize].to_bits()))
            .map_err(|_| AddError::OutOfMemory { what: "leaf" })?;
        let i = self.leaves.len() as u32;
        self.leaves.push(value);
        let leaves = &self.leaves;
        self.leaf_table
            .insert_unique(h, i, |&i| hash_leaf(leaves[i as usize].to_bits()));
        self.note_peak();
        Ok(LEAF | i)
    }

    #[inline]
    pub(crate) fn leaf(&mut self, value: f64) -> AddResult<u32> {
        if value == 0.0 {
            return if value.is_nan() {
                Err(AddError::NaN)
            } else {
                Ok(ZERO)
            };
        }
        if value == 1.0 {
            return Ok(ONE);
        }
        self.leaf_raw(value)
    }

    fn note_peak(&mut self) {
        let n = self.nodes.len() + self.leaves.len();
        if n > self.peak {
            self.peak = n;
        }
    }

    // ----- unique table ----------------------------------------------------------

    /// The reduced, hash-consed node `var(kids...)`. Children must be below `var`.
    #[inline]
    pub(crate) fn mk(&mut self, var: u32, kids: &[u32]) -> AddResult<u32> {
        debug_assert_eq!(kids.len(), self.arity_of_level(var));
        debug_assert!(kids.iter().all(|&k| self.level(k) > var));
        let first = kids[0];
        if kids[1..].iter().all(|&k| k == first) {
            return Ok(first);
        }
        self.inserts = self.inserts.wrapping_add(1);
        self.built = self.built.wrapping_add(1);
        if self.inserts % 8192 == 0 {
            self.check_limits()?;
        }
        let h = hash_node(var, kids);
        let binary = kids.len() == 2;
        let (nodes, pool) = (&self.nodes, &self.pool);
        let found = self.unique.find(h, |&id| {
            let n = &nodes[id as usize];
            if n.var != var {
                return false;
            }
            if binary {
                n.kids[0] == kids[0] && n.kids[1] == kids[1]
            } else {
                let off = n.kids[0] as usize;
                pool[off..off + kids.len()] == *kids
            }
        });
        if let Some(&id) = found {
            return Ok(id);
        }
        self.insert_node(var, kids, h)
    }

    /// Shorthand for binary variables.
    #[inline]
    pub(crate) fn mk2(&mut self, var: u32, lo: u32, hi: u32) -> AddResult<u32> {
        self.mk(var, &[lo, hi])
    }

    pub(crate) fn node_hash(nodes: &[Node], pool: &[u32], vars: &[VarInfo], id: u32) -> u64 {
        let n = &nodes[id as usize];
        let ar = vars[n.var as usize].arity as usize;
        if ar == 2 {
            hash_node(n.var, &n.kids)
        } else {
            let off = n.kids[0] as usize;
            hash_node(n.var, &pool[off..off + ar])
        }
    }

    fn insert_node(&mut self, var: u32, kids: &[u32], h: u64) -> AddResult<u32> {
        if self.leaves.len() + self.nodes.len() >= self.node_limit {
            return Err(AddError::NodeLimit {
                limit: self.node_limit,
            });
        }
        if self.nodes.len() >= (LEAF - 1) as usize {
            return Err(AddError::OutOfMemory { what: "node" });
        }
        if self.nodes.len() == self.nodes.capacity() {
            self.nodes
                .try_reserve(self.nodes.len().max(1024))
                .map_err(|_| AddError::OutOfMemory { what: "node" })?;
        }
        let node = if kids.len() == 2 {
            Node {
                var,
                kids: [kids[0], kids[1]],
            }
        } else {
            if self.pool.len() + kids.len() > self.pool.capacity() {
                self.pool
                    .try_reserve(self.pool.len().max(kids.len() * 64))
                    .map_err(|_| AddError::OutOfMemory { what: "node" })?;
            }
            let off = self.pool.len() as u32;
            self.pool.extend_from_slice(kids);
            Node {
                var,
                kids: [off, 0],
            }
        };
        {
            let (nodes, pool, vars) = (&self.nodes, &self.pool, &self.vars);
            self.unique
                .try_reserve(1, |&id| Self::node_hash(nodes, pool, vars, id))
                .map_err(|_| AddError::OutOfMemory { what: "unique" })?;
        }
        let id = self.nodes.len() as u32;
        self.nodes.push(node);
        let (nodes, pool, vars) = (&self.nodes, &self.pool, &self.vars);
        self.unique
            .insert_unique(h, id, |&id| Self::node_hash(nodes, pool, vars, id));
        self.note_peak();
        if self.nodes.len() > self.cache.len() {
            self.cache.grow();
        }
        Ok(id)
    }

    // ----- variable sets (interned for computed-table keys) ---------------------------

    /// Interns a sorted, deduplicated set of variables; returns its id.
    pub(crate) fn intern_set(&mut self, vars: &[Var]) -> AddResult<(u32, Vec<u32>)> {
        let mut v: Vec<u32> = Vec::with_capacity(vars.len());
        for &x in vars {
            self.check_var(x)?;
            v.push(x.0);
        }
        v.sort_unstable();
        v.dedup();
        if let Some(&id) = self.set_ids.get(&v) {
            return Ok((id, v));
        }
        let id = self.sets.len() as u32;
        self.sets.push(v.clone());
        self.set_ids.insert(v.clone(), id);
        Ok((id, v))
    }

    // ----- scratch stamps for traversals --------------------------------------------

    /// Starts a new traversal: afterwards `visit(id)` returns true once per node.
    pub(crate) fn new_visit(&mut self) {
        if self.stamp.len() < self.nodes.len() {
            self.stamp.resize(self.nodes.len(), 0);
        }
        self.stamp_gen = self.stamp_gen.wrapping_add(1);
        if self.stamp_gen == 0 {
            self.stamp.fill(0);
            self.stamp_gen = 1;
        }
    }

    /// Marks an internal node visited; true if it was not yet.
    #[inline]
    pub(crate) fn visit(&mut self, id: u32) -> bool {
        let s = &mut self.stamp[id as usize];
        if *s == self.stamp_gen {
            false
        } else {
            *s = self.stamp_gen;
            true
        }
    }

    /// Starts a memoised expectation pass: sizes [`Self::memo`] and returns the
    /// generation that marks its valid slots.
    pub(crate) fn new_memo(&mut self) -> u32 {
        if self.memo.len() < self.nodes.len() {
            self.memo.resize(self.nodes.len(), MemoSlot::default());
        }
        self.memo_gen = self.memo_gen.wrapping_add(1);
        if self.memo_gen == 0 {
            self.memo.fill(MemoSlot::default());
            self.memo_gen = 1;
        }
        self.memo_gen
    }

    // ----- limits and statistics ----------------------------------------------------

    /// Limits the number of stored nodes plus leaves; an operation that would go past
    /// it fails with [`AddError::NodeLimit`]. `None` removes the limit.
    pub fn set_node_limit(&mut self, limit: Option<usize>) {
        self.node_limit = limit.unwrap_or(usize::MAX);
    }

    /// Makes long operations interruptible: every few thousand node creations the
    /// manager checks `deadline` and `stop`, and once either says so operations
    /// fail with [`AddError::Interrupted`] (the manager stays consistent; clear
    /// the interrupt with `set_interrupt(None, None)` to go on using it).
    pub fn set_interrupt(
        &mut self,
        deadline: Option<std::time::Instant>,
        stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    ) {
        self.interrupt =
            (deadline.is_some() || stop.is_some()).then_some(Interrupt { deadline, stop });
    }

    /// The interrupt set by [`set_interrupt`](Self::set_interrupt): its
    /// deadline and stop flag (both `None` when there is none), so a caller
    /// can tighten it for a while and put it back.
    pub fn interrupt(
        &self,
    ) -> (
        Option<std::time::Instant>,
        Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    ) {
        match &self.interrupt {
            Some(i) => (i.deadline, i.stop.clone()),
            None => (None, None),
        }
    }

    /// Node and leaf constructions so far (lookups that were not trivially
    /// reduced), plus the table entries dense eliminations write: a measure of work
    /// that, unlike a clock, is the same on every run.
    pub fn work(&self) -> u64 {
        self.inserts
    }

    /// Counts `n` units of work, checking the interrupt when that passes a
    /// multiple of 4096.
    pub(crate) fn add_work(&mut self, n: u64) -> AddResult<()> {
        let before = self.inserts;
        self.inserts = self.inserts.wrapping_add(n);
        if before / 4096 != self.inserts / 4096 {
            self.check_limits()?;
        }
        Ok(())
    }

    /// The periodic check of the interrupt and the build limit.
    #[cold]
    fn check_limits(&self) -> AddResult<()> {
        if self.built > self.build_limit {
            return Err(AddError::BuildLimit {
                limit: self.build_limit,
            });
        }
        if let Some(i) = &self.interrupt {
            if i.due() {
                return Err(AddError::Interrupted);
            }
        }
        Ok(())
    }

    /// Node and leaf constructions so far (lookups that were not trivially
    /// reduced): [`work`](Self::work) without the entries of dense
    /// eliminations, which cost far less each.
    pub fn built(&self) -> u64 {
        self.built
    }

    /// Operations fail with [`AddError::BuildLimit`] once [`built`](Self::built)
    /// passes `limit` (checked every few thousand constructions, like the
    /// interrupt); `None` removes the limit. For trying a computation within a
    /// budget, as `set_build_limit(Some(mgr.built() + budget))`: the manager
    /// stays consistent when it fails.
    pub fn set_build_limit(&mut self, limit: Option<u64>) {
        self.build_limit = limit.unwrap_or(u64::MAX);
    }

    /// [`multiply_sum_out`](Self::multiply_sum_out) eliminates on dense arrays
    /// when the largest table of the elimination has from `min` to `max`
    /// entries (default [`DENSE_TABLE_MIN`](crate::DENSE_TABLE_MIN) to
    /// [`DENSE_TABLE_LIMIT`](crate::DENSE_TABLE_LIMIT)), else on diagrams.
    /// `max = 0` keeps every elimination on diagrams; results agree up to
    /// rounding.
    pub fn set_dense_range(&mut self, min: usize, max: usize) {
        self.dense_range = (min, max);
    }

    /// The node limit in force, if any.
    pub fn node_limit(&self) -> Option<usize> {
        (self.node_limit != usize::MAX).then_some(self.node_limit)
    }

    /// Sets the largest number of computed-table slots (rounded to a power of two).
    pub fn set_cache_max(&mut self, slots: usize) {
        let cur = self.cache.len();
        self.cache = Cache::new(cur.min(slots.max(1024)), slots.max(1024));
    }

    /// Counters: nodes, leaves, peak, cache behaviour, memory.
    pub fn stats(&self) -> Stats {
        Stats {
            nodes: self.nodes.len(),
            leaves: self.leaves.len(),
            peak_nodes: self.peak,
            gcs: self.gcs,
            cache_lookups: self.cache.lookups,
            cache_hits: self.cache.hits,
            cache_slots: self.cache.len(),
            bytes: self.bytes(),
        }
    }

    /// Resets the peak counter to the current size.
    pub fn reset_peak(&mut self) {
        self.peak = self.nodes.len() + self.leaves.len();
    }

    fn bytes(&self) -> usize {
        self.nodes.capacity() * std::mem::size_of::<Node>()
            + self.pool.capacity() * 4
            + self.unique.capacity() * 5
            + self.leaves.capacity() * 8
            + self.leaf_table.capacity() * 5
            + self.cache.bytes()
            + self.stamp.capacity() * 4
            + self.memo.capacity() * std::mem::size_of::<MemoSlot>()
            + self.op_gc_bytes()
    }

    // ----- garbage collection -------------------------------------------------------

    /// Collects garbage like [`gc`](Self::gc), but only when the node store has
    /// grown enough since the last collection to be worth it (twice the nodes
    /// that survived it, and at least a few thousand): a safe point for loops that
    /// build many short-lived diagrams. The cost of collecting is then proportional
    /// to the nodes built since, so calling it after every step is cheap. Returns
    /// what the collection did, or `None` (and renumbers nothing) when it did not
    /// collect. As with `gc`, handles not in `roots` must not be used afterwards
    /// when it collected.
    pub fn maybe_gc(&mut self, roots: &mut dyn Roots) -> AddResult<Option<GcStats>> {
        if self.nodes.len() < self.gc_trigger {
            return Ok(None);
        }
        self.gc(roots).map(Some)
    }

    /// Collects garbage: keeps exactly the diagrams reachable from `roots`, compacts
    /// the node store (renumbering nodes, so memory does not grow without bound over
    /// a long solve), and updates the handles in `roots`. Every handle not passed
    /// becomes stale and is refused afterwards. Before anything changes, every root
    /// is checked; a foreign or stale root is an error and nothing is collected.
    pub fn gc(&mut self, roots: &mut dyn Roots) -> AddResult<GcStats> {
        let mut bad = None;
        let mut stack: Vec<u32> = Vec::new();
        roots.for_each_root(&mut |f: &mut Add| {
            match self.raw(*f) {
                Ok(id) => stack.push(id),
                Err(e) => bad = Some(e),
            };
        });
        if let Some(e) = bad {
            return Err(e);
        }
        let before_nodes = self.nodes.len();
        let before_leaves = self.leaves.len();
        self.supports.clear();
        // Mark.
        let mut live = vec![false; self.nodes.len()];
        let mut live_leaf = vec![false; self.leaves.len()];
        live_leaf[0] = true;
        live_leaf[1] = true;
        while let Some(id) = stack.pop() {
            if Self::is_leaf(id) {
                live_leaf[(id & !LEAF) as usize] = true;
                continue;
            }
            if live[id as usize] {
                continue;
            }
            live[id as usize] = true;
            stack.extend_from_slice(self.kids(id));
        }
        // New leaf ids, in old order.
        let mut leaf_map = vec![u32::MAX; self.leaves.len()];
        let mut new_leaves = Vec::new();
        for (i, &keep) in live_leaf.iter().enumerate() {
            if keep {
                leaf_map[i] = new_leaves.len() as u32;
                new_leaves.push(self.leaves[i]);
            }
        }
        // New node ids: children precede parents, so one forward pass suffices.
        let mut node_map = vec![u32::MAX; self.nodes.len()];
        // Keep room for about what the last cycle used, and for what the store
        // may reach before `maybe_gc` collects again (twice the live nodes), so
        // that the next cycle does not regrow (and rehash) its tables. Room that
        // is never used costs address space, hardly resident memory: the node
        // array's pages are touched only when written, the unique table's when
        // its control bytes are (one byte a slot).
        let live_count = live.iter().filter(|&&b| b).count();
        let room = live_count.max(self.nodes.len() / 2).max(2 * live_count);
        let mut new_nodes: Vec<Node> = Vec::new();
        new_nodes
            .try_reserve(room)
            .map_err(|_| AddError::OutOfMemory { what: "node" })?;
        let mut new_pool: Vec<u32> = Vec::new();
        let remap = |id: u32, node_map: &[u32]| -> u32 {
            if Self::is_leaf(id) {
                LEAF | leaf_map[(id & !LEAF) as usize]
            } else {
                node_map[id as usize]
            }
        };
        for (i, &keep) in live.iter().enumerate() {
            if !keep {
                continue;
            }
            let n = self.nodes[i];
            let ar = self.arity_of_level(n.var);
            let node = if ar == 2 {
                Node {
                    var: n.var,
                    kids: [remap(n.kids[0], &node_map), remap(n.kids[1], &node_map)],
                }
            } else {
                let off = new_pool.len() as u32;
                for j in 0..ar {
                    let k = self.pool[n.kids[0] as usize + j];
                    new_pool.push(remap(k, &node_map));
                }
                Node {
                    var: n.var,
                    kids: [off, 0],
                }
            };
            node_map[i] = new_nodes.len() as u32;
            new_nodes.push(node);
        }
        // Rebuild the tables.
        let mut unique = HashTable::new();
        unique
            .try_reserve(room, |&x| {
                Self::node_hash(&new_nodes, &new_pool, &self.vars, x)
            })
            .map_err(|_| AddError::OutOfMemory { what: "unique" })?;
        for id in 0..new_nodes.len() as u32 {
            let h = Self::node_hash(&new_nodes, &new_pool, &self.vars, id);
            unique.insert_unique(h, id, |&x| {
                Self::node_hash(&new_nodes, &new_pool, &self.vars, x)
            });
        }
        let leaf_room = new_leaves.len().max(self.leaves.len() / 2);
        let mut leaf_table = HashTable::new();
        {
            let nl = &new_leaves;
            leaf_table
                .try_reserve(leaf_room, |&x: &u32| hash_leaf(nl[x as usize].to_bits()))
                .map_err(|_| AddError::OutOfMemory { what: "leaf" })?;
        }
        new_leaves.reserve(leaf_room.saturating_sub(new_leaves.len()));
        for (i, v) in new_leaves.iter().enumerate() {
            let leaves = &new_leaves;
            leaf_table.insert_unique(hash_leaf(v.to_bits()), i as u32, |&x| {
                hash_leaf(leaves[x as usize].to_bits())
            });
        }
        self.nodes = new_nodes;
        self.pool = new_pool;
        self.unique = unique;
        self.leaves = new_leaves;
        self.leaf_table = leaf_table;
        self.cache.reset(self.nodes.len());
        self.stamp = Vec::new();
        self.memo = Vec::new();
        self.epoch = self.epoch.wrapping_add(1);
        self.gcs += 1;
        self.gc_trigger = (self.nodes.len() * 2).max(GC_MIN_TRIGGER);
        let (mgr, epoch) = (self.id, self.epoch);
        roots.for_each_root(&mut |f: &mut Add| {
            f.id = remap(f.id, &node_map);
            f.mgr = mgr;
            f.epoch = epoch;
        });
        Ok(GcStats {
            nodes_before: before_nodes,
            nodes_after: self.nodes.len(),
            leaves_before: before_leaves,
            leaves_after: self.leaves.len(),
        })
    }
}

struct Interrupt {
    deadline: Option<std::time::Instant>,
    stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

impl Interrupt {
    fn due(&self) -> bool {
        self.stop
            .as_ref()
            .is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed))
            || self
                .deadline
                .is_some_and(|d| std::time::Instant::now() >= d)
    }
}

/// What a garbage collection did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GcStats {
    /// Internal nodes before.
    pub nodes_before: usize,
    /// Internal nodes after.
    pub nodes_after: usize,
    /// Leaves before.
    pub leaves_before: usize,
    /// Leaves after.
    pub leaves_after: usize,
}

/// Anything that holds diagrams that must survive a garbage collection.
///
/// [`Manager::gc`] calls `for_each_root` twice: once to read the roots, once to
/// renumber them. Implementations must visit the same handles both times.
pub trait Roots {
    /// Calls `f` on every handle held.
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add));
}

impl Roots for Add {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        f(self)
    }
}

impl<T: Roots> Roots for [T] {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        for x in self {
            x.for_each_root(f)
        }
    }
}

impl<T: Roots> Roots for Vec<T> {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        self.as_mut_slice().for_each_root(f)
    }
}

impl<T: Roots> Roots for Option<T> {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        if let Some(x) = self {
            x.for_each_root(f)
        }
    }
}

impl<T: Roots + ?Sized> Roots for &mut T {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        (**self).for_each_root(f)
    }
}

impl<T: Roots + ?Sized> Roots for Box<T> {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        (**self).for_each_root(f)
    }
}

impl<T: Roots, const N: usize> Roots for [T; N] {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        self.as_mut_slice().for_each_root(f)
    }
}

impl Roots for () {
    fn for_each_root(&mut self, _f: &mut dyn FnMut(&mut Add)) {}
}

macro_rules! tuple_roots {
    ($($t:ident $i:tt),+) => {
        impl<$($t: Roots),+> Roots for ($($t,)+) {
            fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
                $(self.$i.for_each_root(f);)+
            }
        }
    };
}
tuple_roots!(A 0);
tuple_roots!(A 0, B 1);
tuple_roots!(A 0, B 1, C 2);
tuple_roots!(A 0, B 1, C 2, D 3);
tuple_roots!(A 0, B 1, C 2, D 3, E 4);
tuple_roots!(A 0, B 1, C 2, D 3, E 4, F 5);
