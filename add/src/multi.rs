//! Many expectations under one diagram at once: `sum_s b(s) f_k(s)` for every
//! `f_k` of a list (the values of a belief under every alpha vector of a
//! policy, or every marginal of a belief).
//!
//! Each `f_k` is paired with `b` by one traversal of the pair of diagrams, and
//! the traversals of one call share a direct-mapped memo keyed by the pair of
//! node ids. The memo is lossy, like the computed table (a collision only costs
//! a recomputation; the values are exact either way), it starts small and
//! empty for every call (so node ids need no epoch) and grows with the number
//! of results stored, and it stores only results that took some work to
//! compute: recomputing a small one costs about what looking it up does. So a
//! traversal of tree-shaped operands (alpha vectors of a solved policy are
//! mostly trees below a belief, and their pairs are never met twice) keeps a
//! memo that stays in the first-level cache, while a traversal of operands
//! with much sharing still visits each pair about once.
//!
//! Pairs of leaves are evaluated inline, and a pair whose one side is a finite
//! non-zero leaf is that leaf times the sum of the other side alone (memoised
//! under a key of its own, so the mass of each subdiagram of `b` is computed
//! once for all the `f_k`). The traversal is bound by memory traffic: it reads
//! node fields directly and reports an error through a flag instead of a
//! `Result` in every frame.

use crate::error::{AddError, AddResult};
use crate::manager::{Add, Manager, Var, LEAF};

/// Second half of the memo key of a single-diagram sum (never a node id: the
/// leaf table holds fewer than `2^31 - 1` leaves).
const SOLO: u32 = u32::MAX;
/// An empty memo slot (never a key: its first half would be a leaf id).
const EMPTY: u64 = u64::MAX;
/// Memo slots of a fresh call.
const MEMO_START: usize = 1 << 8;
/// Largest memo (16 bytes a slot).
const MEMO_MAX: usize = 1 << 22;
/// A result is memoised when computing it took at least this many calls:
/// cheaper ones cost about as much to recompute as to look up, and leaving
/// them out keeps the memo small (alpha vectors are mostly trees, whose pairs
/// are never met twice).
const MEMO_WORK: u64 = 16;
/// Position of a variable that is not summed over.
const NOT_SUMMED: u32 = u32::MAX;

/// One call's state.
struct Pass<'a> {
    m: &'a Manager,
    /// Position of each level in the sorted variable set, `NOT_SUMMED` if absent.
    pos: Vec<u32>,
    /// `suffix[i]`: number of assignments of the summed variables from position
    /// `i` on.
    suffix: Vec<f64>,
    /// Number of values of the variable at each position (and 0 at `end`).
    arity: Vec<u32>,
    /// Number of summed variables (the position of a leaf).
    end: u32,
    /// Direct-mapped memo: `(key, value)`.
    memo: Vec<(u64, f64)>,
    /// Stores since the memo was last resized.
    stores: usize,
    /// Calls of `pair` and `solo` so far (the work done).
    calls: u64,
    /// A level that is not summed over, met on the way (then the result is an
    /// error).
    stray: Option<u32>,
}

impl Pass<'_> {
    /// Level of internal node `f`.
    #[inline(always)]
    fn level(&self, f: u32) -> u32 {
        self.m.nodes[f as usize].var
    }

    /// Position of the top variable of `f` (`end` for a leaf).
    #[inline(always)]
    fn position(&mut self, f: u32) -> u32 {
        if f & LEAF != 0 {
            return self.end;
        }
        let level = self.level(f);
        let p = self.pos[level as usize];
        if p == NOT_SUMMED {
            self.stray = Some(level);
            return self.end;
        }
        p
    }

    /// Child `j` of internal node `f` of a variable with `ar` values.
    #[inline(always)]
    fn kid(&self, f: u32, ar: usize, j: usize) -> u32 {
        let n = &self.m.nodes[f as usize];
        if ar == 2 {
            n.kids[j]
        } else {
            self.m.pool[n.kids[0] as usize + j]
        }
    }

    #[inline(always)]
    fn slot(&self, key: u64) -> usize {
        // Multiplicative hashing; the memo length is a power of two.
        (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40) as usize & (self.memo.len() - 1)
    }

    #[inline(always)]
    fn lookup(&self, key: u64) -> Option<f64> {
        let (k, v) = self.memo[self.slot(key)];
        (k == key).then_some(v)
    }

    #[inline(always)]
    fn store(&mut self, key: u64, value: f64) {
        self.stores += 1;
        if self.stores > self.memo.len() && self.memo.len() < MEMO_MAX {
            self.grow();
        }
        let i = self.slot(key);
        self.memo[i] = (key, value);
    }

    /// Quadruples the memo, keeping the entries that still fit their slot.
    #[cold]
    fn grow(&mut self) {
        let len = (self.memo.len() * 4).min(MEMO_MAX);
        let mut fresh: Vec<(u64, f64)> = Vec::new();
        if fresh.try_reserve_exact(len).is_err() {
            // The memo is lossy: a smaller one is only slower.
            self.stores = 0;
            return;
        }
        fresh.resize(len, (EMPTY, 0.0));
        let old = std::mem::replace(&mut self.memo, fresh);
        for (k, v) in old {
            if k != EMPTY {
                let i = self.slot(k);
                self.memo[i] = (k, v);
            }
        }
        self.stores = 0;
    }

    /// Assignments of the summed variables strictly between positions `p` and
    /// `q`, as a factor (1 when there are none).
    #[inline(always)]
    fn free(&self, p: u32, q: u32) -> f64 {
        self.suffix[p as usize + 1] / self.suffix[q as usize]
    }

    /// `sum` of `f` alone over the summed variables from `f`'s position `p` on.
    fn solo(&mut self, f: u32, p: u32) -> f64 {
        if f & LEAF != 0 {
            return self.m.leaf_value(f);
        }
        let key = u64::from(f) << 32 | u64::from(SOLO);
        if let Some(r) = self.lookup(key) {
            return r;
        }
        self.calls += 1;
        let start = self.calls;
        let ar = self.arity[p as usize] as usize;
        let mut total = 0.0;
        for j in 0..ar {
            let k = self.kid(f, ar, j);
            let q = self.position(k);
            let mut r = self.solo(k, q);
            if q > p + 1 {
                r *= self.free(p, q);
            }
            total += r;
        }
        if self.calls - start >= MEMO_WORK {
            self.store(key, total);
        }
        total
    }

    /// `sum f * b` over the summed variables from the position of the top of the
    /// pair on (`pf`, `pb`: the positions of `f` and `b`).
    #[inline(always)]
    fn term(&mut self, f: u32, pf: u32, b: u32, pb: u32) -> f64 {
        match (f & LEAF != 0, b & LEAF != 0) {
            (true, true) => {
                let (x, y) = (self.m.leaf_value(f), self.m.leaf_value(b));
                // 0 * x = 0 for every x, infinities included.
                if x == 0.0 || y == 0.0 {
                    0.0
                } else {
                    x * y
                }
            }
            (false, true) => {
                let y = self.m.leaf_value(b);
                if y == 0.0 {
                    0.0
                } else if y.is_finite() {
                    y * self.solo(f, pf)
                } else {
                    self.pair(f, pf, b, pb)
                }
            }
            (true, false) => {
                let x = self.m.leaf_value(f);
                if x == 0.0 {
                    0.0
                } else if x.is_finite() {
                    x * self.solo(b, pb)
                } else {
                    self.pair(f, pf, b, pb)
                }
            }
            (false, false) => self.pair(f, pf, b, pb),
        }
    }

    /// [`term`](Self::term) of a pair with at least one internal node.
    fn pair(&mut self, f: u32, pf: u32, b: u32, pb: u32) -> f64 {
        let key = u64::from(f) << 32 | u64::from(b);
        if let Some(r) = self.lookup(key) {
            return r;
        }
        self.calls += 1;
        let start = self.calls;
        let p = pf.min(pb);
        let ar = self.arity[p as usize] as usize;
        let (sf, sb) = (pf == p, pb == p);
        let mut total = 0.0;
        for j in 0..ar {
            let (fj, qf) = if sf {
                let k = self.kid(f, ar, j);
                (k, self.position(k))
            } else {
                (f, pf)
            };
            let (bj, qb) = if sb {
                let k = self.kid(b, ar, j);
                (k, self.position(k))
            } else {
                (b, pb)
            };
            let mut r = self.term(fj, qf, bj, qb);
            let q = qf.min(qb);
            if q > p + 1 {
                r *= self.free(p, q);
            }
            total += r;
        }
        if self.calls - start >= MEMO_WORK {
            self.store(key, total);
        }
        total
    }
}

impl Manager {
    /// `sum_{vars} b * f_k` for every diagram `f_k` of `fs`, as numbers, without
    /// building any diagram: the same values as one
    /// [`sum_of_product`](Self::sum_of_product) per `f_k` (up to the
    /// reassociation of floating-point sums), computed by pair traversals that
    /// share one memo, so that the work on `b` alone (the mass of each of its
    /// subdiagrams) and on subdiagrams common to several `f_k` is done once.
    /// Used for the values `E_b[alpha_k]` of a belief under every alpha vector
    /// of a policy.
    ///
    /// `vars` must include every variable `b` or an `f_k` depends on; a listed
    /// variable that neither tests on a path counts its number of values.
    /// Products follow the engine's convention `0 * x = 0`.
    pub fn sum_of_products(&self, b: Add, fs: &[Add], vars: &[Var]) -> AddResult<Vec<f64>> {
        let rb = self.raw(b)?;
        let rfs: Vec<u32> = fs.iter().map(|&f| self.raw(f)).collect::<AddResult<_>>()?;
        let mut sorted: Vec<u32> = Vec::with_capacity(vars.len());
        for &v in vars {
            self.check_var(v)?;
            sorted.push(v.0);
        }
        sorted.sort_unstable();
        sorted.dedup();
        let mut pos = vec![NOT_SUMMED; self.var_count()];
        for (i, &v) in sorted.iter().enumerate() {
            pos[v as usize] = i as u32;
        }
        let mut suffix = vec![1.0; sorted.len() + 1];
        for i in (0..sorted.len()).rev() {
            suffix[i] = suffix[i + 1] * self.arity_of_level(sorted[i]) as f64;
        }
        let mut arity: Vec<u32> = sorted
            .iter()
            .map(|&v| self.vars[v as usize].arity)
            .collect();
        arity.push(0);
        let mut memo = Vec::new();
        memo.try_reserve_exact(MEMO_START)
            .map_err(|_| AddError::OutOfMemory { what: "memo" })?;
        memo.resize(MEMO_START, (EMPTY, 0.0));
        let mut pass = Pass {
            m: self,
            pos,
            suffix,
            arity,
            end: sorted.len() as u32,
            memo,
            stores: 0,
            calls: 0,
            stray: None,
        };
        let pb = pass.position(rb);
        let mut out = Vec::with_capacity(rfs.len());
        for f in rfs {
            let pf = pass.position(f);
            let p = pf.min(pb);
            let mut r = pass.term(f, pf, rb, pb);
            if p > 0 {
                r *= pass.suffix[0] / pass.suffix[p as usize];
            }
            out.push(r);
        }
        if let Some(level) = pass.stray {
            return Err(AddError::Invalid(format!(
                "the diagram depends on `{}`, which is not summed over",
                self.vars[level as usize].name
            )));
        }
        Ok(out)
    }
}
