//! Error values returned by every fallible operation of the engine.

use thiserror::Error;

/// What can go wrong in an ADD operation.
///
/// Every operation that may allocate returns [`AddResult`]; a failure leaves the
/// manager in a consistent state (partially built nodes are simply garbage that the
/// next [`Manager::gc`](crate::Manager::gc) reclaims), so a caller may collect garbage
/// and retry.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum AddError {
    /// The configured node limit would be exceeded.
    #[error("node limit of {limit} nodes reached (collect garbage or raise the limit)")]
    NodeLimit {
        /// The limit in force.
        limit: usize,
    },
    /// The deadline passed or the stop flag was set during an operation (see
    /// [`Manager::set_interrupt`](crate::Manager::set_interrupt)).
    #[error("interrupted (deadline passed or stop requested)")]
    Interrupted,
    /// The build limit passed during an operation (see
    /// [`Manager::set_build_limit`](crate::Manager::set_build_limit)).
    #[error("limit of {limit} node constructions reached")]
    BuildLimit {
        /// The limit in force (a count of [`Manager::built`](crate::Manager::built)).
        limit: u64,
    },
    /// The allocator refused to grow a table.
    #[error("out of memory while growing the {what} table")]
    OutOfMemory {
        /// Which table failed to grow.
        what: &'static str,
    },
    /// A NaN was given as a leaf value or produced by an operation (e.g. `0/0`).
    #[error("NaN is not a valid ADD leaf value")]
    NaN,
    /// A handle of another manager was passed to this one.
    #[error("ADD handle belongs to another manager")]
    ForeignHandle,
    /// A handle from before the last garbage collection was used.
    #[error("stale ADD handle: it was not a root of the last garbage collection")]
    StaleHandle,
    /// A variable index that this manager does not know.
    #[error("unknown variable index {0}")]
    UnknownVar(u32),
    /// A value index outside a variable's domain.
    #[error("value {value} out of range for variable `{var}` with {arity} values")]
    ValueOutOfRange {
        /// Variable name.
        var: String,
        /// The offending value index.
        value: usize,
        /// The domain size.
        arity: usize,
    },
    /// A variable was declared with fewer than two values or too many.
    #[error("variable `{name}` must have between 2 and {max} values, not {arity}")]
    BadArity {
        /// Variable name.
        name: String,
        /// Requested domain size.
        arity: usize,
        /// Largest supported domain size.
        max: usize,
    },
    /// Two variables with the same name.
    #[error("duplicate variable name `{0}`")]
    DuplicateVar(String),
    /// A call's arguments do not fit together (e.g. wrong number of children).
    #[error("invalid argument: {0}")]
    Invalid(String),
}

/// Result of an ADD operation.
pub type AddResult<T> = Result<T, AddError>;
