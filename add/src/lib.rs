//! # add: hash-consed algebraic decision diagrams
//!
//! An ADD represents a function from assignments of finite-domain variables to
//! real numbers as a reduced, ordered, shared decision graph. This crate is the
//! engine under `sperseus`; it knows nothing about POMDPs.
//!
//! ```
//! use add::Manager;
//! let mut m = Manager::new();
//! let x = m.new_var("x", 2).unwrap();
//! let y = m.new_var("y", 3).unwrap();
//! let fx = m.var_table(x, &[1.0, 2.0]).unwrap();
//! let fy = m.var_table(y, &[10.0, 20.0, 30.0]).unwrap();
//! let s = m.plus(fx, fy).unwrap();
//! assert_eq!(m.eval(s, &[1, 2]).unwrap(), 32.0);
//! let total = m.sum_out(s, &[x, y]).unwrap();
//! assert_eq!(m.constant_value(total).unwrap(), Some(129.0));
//! ```
//!
//! ## Design
//! - **Store.** Internal nodes live in one arena indexed by `u32`; leaves live in
//!   their own table, hash-consed by the bits of their `f64` value (`-0.0` and `0.0`
//!   are one leaf; NaN is refused with [`AddError::NaN`]). A node id with the top bit
//!   set names a leaf. The unique table is a `hashbrown::HashTable` of node ids.
//! - **Computed table.** A direct-mapped lossy cache whose key holds the operation
//!   code, the operands and every extra parameter (the interned variable set of an
//!   abstraction, the leaf id of a scalar). Commutative operands are normalised.
//! - **Multi-valued variables are native.** A node of a variable with `n` values has
//!   `n` children (binary nodes keep theirs inline; others in a child pool). We chose
//!   this over CUDD/SPUDD's binary encoding (ceil(log2 n) bits per variable) because
//!   the solver's hot operations are per model variable: the expectation under a
//!   product of per-variable marginals is one weighted sum per node; restricting or
//!   summing out a variable is one level; and there are no unused codes to mask when
//!   `n` is not a power of two (a binary encoding must give them a value, and a sum
//!   over the encoding bits would count them). Binary variables, the common case,
//!   pay nothing for this: their nodes are as small as in a binary-only engine.
//! - **Memory.** Garbage collection is explicit: [`Manager::gc`] keeps what is
//!   reachable from the roots it is given (anything implementing [`Roots`]),
//!   compacts the arena and renumbers the roots. Handles carry the manager's id and
//!   its GC epoch, so a handle that was not a root, or that belongs to another
//!   manager, is refused with an error instead of silently denoting another
//!   function. There is no user-visible reference counting. [`Manager::maybe_gc`]
//!   is the same collection at a safe point of a loop, run only once the store
//!   has doubled since the last one (so calling it after every step costs a
//!   constant per node built). Long eliminations ([`Manager::mul_sum_out`], the
//!   abstractions) also collect **inside the operation**, with no roots from the
//!   caller: the nodes the operation itself built that its partial results and
//!   shared subproblems no longer reach are reclaimed at safe points of its
//!   recursion, and no handle changes ([`Manager::set_op_gc`]; the module
//!   `op_gc` explains why this is safe). Tables grow with
//!   `try_reserve`; a failed allocation or the configurable node limit
//!   ([`Manager::set_node_limit`]) is an error value, never an abort. After such an
//!   error the manager is consistent: collect garbage and retry.
//! - **Arithmetic.** Leaves are IEEE doubles; infinities are allowed, NaN never.
//!   Products follow the measure-theory convention `0 * x = 0` for every `x`
//!   (infinities included), both at leaves and in the zero shortcut of products and
//!   of the fused multiply-and-sum-out, so results never depend on which path an
//!   operation takes. Every other NaN (`inf - inf`, `0 / 0`) is an error.
//! - **Scratch memory.** Recursions keep binary children in registers and
//!   multi-valued ones in a short `Vec`; the dense kernels keep one arena per
//!   thread between runs. We measured `bumpalo` for the rest (the per-run and
//!   per-step scratch vectors of [`DenseEliminator::run`]): 1.1% fewer
//!   instructions under callgrind, no measurable change in time, at the cost of
//!   an arena threaded through every kernel. The allocator's share of the
//!   reference workloads is 0.03-0.3% of their instructions (after W5's matrix
//!   construction lost its per-node `Vec`s), so there is nothing left for an
//!   arena to win, and the crate does not use one.
//! - **No hidden state.** A [`Manager`] owns everything; there are no locks and no
//!   globals (except a counter that gives each manager its id).
//!
//! ## Operations
//! Pointwise [`BinOp`]s (+ - * / max min) and [`UnaryOp`]s (scalar ops,
//! thresholds), [`Manager::ite`], [`Manager::restrict`], abstraction
//! ([`AbstractOp`]: sum / max / min / product over a variable set), the fused
//! [`Manager::mul_sum_out`] and [`Manager::multiply_sum_out`] (a list of factors
//! and an elimination order), [`Manager::rename`], [`Manager::eval`],
//! [`Manager::expectation`] under a product of marginals,
//! [`Manager::sum_of_products`] (`sum_s b(s) f_k(s)` for many `f_k` at once, as
//! numbers: a belief's value under every alpha vector), leaf statistics, node
//! counts, [`Manager::approximate`] (merging leaves within epsilon), DOT export and
//! serde serialisation of node-sharing sets ([`AddTable`]).
//!
//! ## Dense tables for small supports
//! A function whose values are nearly all distinct barely compresses, and its
//! diagram operations pay a hash lookup per entry. `multiply_sum_out` therefore
//! eliminates on arrays when every table of the elimination has from
//! [`DENSE_TABLE_MIN`] to [`DENSE_TABLE_LIMIT`] entries
//! ([`Manager::set_dense_range`]) and builds only the result's diagram; a
//! [`DenseEliminator`] ([`Manager::dense_eliminator`]) compiles such an
//! elimination once for many input tables, singly or in batches.
#![forbid(unsafe_code)]
#![warn(missing_docs)]

mod abstraction;
mod apply;
mod argmax;
mod cache;
mod care;
mod combine;
mod dense;
mod dot;
mod error;
mod flat;
mod manager;
mod multi;
mod op_gc;
mod op_gc_state;
mod plan;
mod query;
mod restrict;
mod serial;
mod thresholds;
pub mod workloads;

pub use abstraction::AbstractOp;
pub use apply::{BinOp, UnaryOp};
pub use combine::FrontierPlan;
pub use dense::DenseEliminator;
pub use error::{AddError, AddResult};
pub use flat::{FlatSet, NearScratch};
pub use manager::{Add, GcStats, Manager, Roots, Stats, Var, MAX_ARITY};
pub use serial::{AddTable, Marks, PackedTable, TableEntry, TableNode, TableVar};
pub use thresholds::{DENSE_TABLE_LIMIT, DENSE_TABLE_MIN};
