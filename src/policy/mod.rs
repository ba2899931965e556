//! The policy file: one versioned data model for MDP and POMDP policies, in
//! two encodings: RON text (through serde; readable, diffable) and a compact
//! binary form ([`binary`]: postcard, optionally zstd-compressed) for large
//! policies and for robots that load theirs at start-up. Which one is written
//! is chosen by a [`Format`] (by default from the file's extension); the
//! reader tells them apart by content, and converting between them loses
//! nothing (RON -> binary -> RON gives the same text, byte for byte).
//!
//! A file holds the model's variable, value and action names, the fingerprint of
//! the model it was solved for, how it was solved, one node table
//! ([`add::PackedTable`]) shared by every stored diagram, and the policy itself:
//! - MDP: per decision step (one step for a stationary policy; `H` steps for a
//!   finite horizon, `steps[0]` being the first decision, with `H` steps to go) a
//!   value diagram and a policy diagram whose leaves are action indices (the
//!   value may be left out of steps after the first, when the solver kept only
//!   so many value nodes: version 2);
//! - POMDP: per decision step a set of alpha vectors, each a diagram over current
//!   state variables tagged with its action, its information-action choices and
//!   its observation strategy (which vector of the next step each observation
//!   leads to).
//!
//! Diagrams are referenced by their root index in the shared table. Files are
//! written atomically (a temporary file in the same folder, then a rename), so a
//! reader never sees a half-written policy.

pub mod binary;
mod format;
mod show;
mod writer;

use std::io::Write;
use std::path::Path;

use add::{Add, Marks, PackedTable, TableEntry};
use serde::{Deserialize, Serialize};

use crate::model::Model;
use crate::vectors::Vector;

pub use format::Format;
pub use show::{show, write_dot};
pub use writer::{CheckpointWriter, CHECKPOINT_INTERVAL};

/// The `format` field of every policy file.
pub const FORMAT: &str = "sperseus-policy";
/// The current version of the format.
pub const VERSION: u32 = 2;

/// The oldest format version this build reads. Version 2 lets an MDP step
/// leave out its value; a file that uses no version-2 feature is written as
/// version 1, which older builds read.
pub const OLDEST_VERSION: u32 = 1;

/// A named variable with its values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NamedVar {
    /// Name as in the model file.
    pub name: String,
    /// Values as in the model file.
    pub values: Vec<String>,
}

/// What the policy was solved for.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelHeader {
    /// The model file as given to the solver.
    pub file: String,
    /// The model's fingerprint (see `Model::fingerprint`).
    pub fingerprint: String,
    /// State variables.
    pub state_vars: Vec<NamedVar>,
    /// Observation variables (empty for an MDP).
    pub obs_vars: Vec<NamedVar>,
    /// Action names; action indices in the policy refer to this list.
    pub actions: Vec<String>,
    /// Information-reward factors (POMDP-IR).
    pub ir_factors: Vec<NamedVar>,
    /// The discount used by the solver.
    pub discount: f64,
    /// The horizon used by the solver (`None`: infinite).
    pub horizon: Option<u32>,
    /// The model's action constraints, as statements of its `constraints`
    /// block (empty without constraints; a controller enforces the model's).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub constraints: Vec<String>,
}

impl ModelHeader {
    /// The header of a model, with the discount and horizon actually solved for.
    pub fn of(model: &Model, discount: f64, horizon: Option<u32>) -> ModelHeader {
        ModelHeader {
            file: model.file.clone(),
            fingerprint: model.fingerprint.clone(),
            state_vars: model
                .state_vars
                .iter()
                .map(|v| NamedVar {
                    name: v.name.clone(),
                    values: v.values.clone(),
                })
                .collect(),
            obs_vars: model
                .obs_vars
                .iter()
                .map(|v| NamedVar {
                    name: v.name.clone(),
                    values: v.values.clone(),
                })
                .collect(),
            actions: model.actions.iter().map(|a| a.name.clone()).collect(),
            ir_factors: model
                .ir_factors
                .iter()
                .map(|f| NamedVar {
                    name: f.name.clone(),
                    values: f.values.clone(),
                })
                .collect(),
            discount,
            horizon,
            constraints: model.constraint_statements(),
        }
    }
}

/// How the policy was computed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SolverInfo {
    /// `spudd` (symbolic value iteration) or `perseus` (symbolic Perseus).
    pub algorithm: String,
    /// Iterations (backups) performed.
    pub iterations: u64,
    /// The last Bellman error (sup-norm change of the value), if known.
    pub bellman_error: Option<f64>,
    /// Whether the stopping criterion was met (false: stopped by a limit or by
    /// the user; the policy is the best one so far).
    pub converged: bool,
    /// Why the solver stopped.
    pub stop_reason: String,
    /// A bound on the distance of the value to the optimum, when known.
    pub error_bound: Option<f64>,
    /// Options as given (for reproducibility), as `name=value` pairs.
    pub options: Vec<(String, String)>,
    /// POMDP: the policy's value at the initial belief (a lower bound on the
    /// optimum, see the solve report's `initial_value_meaning`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_value: Option<f64>,
    /// POMDP: an upper bound on the optimal value at the initial belief.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper_bound: Option<f64>,
    /// Which bound `upper_bound` is (`qmdp`, `qmdp_cut`, `fib`, `sawtooth`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper_bound_kind: Option<String>,
}

/// One step of an MDP policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MdpStep {
    /// Root of the value diagram (over current state variables); `None` when
    /// the solver did not keep it (the first step always has one).
    #[serde(default, skip_serializing_if = "Option::is_none", with = "bare_root")]
    pub value: Option<u32>,
    /// Root of the policy diagram (leaves: action indices).
    pub policy: u32,
}

/// One alpha vector of a POMDP policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AlphaVector {
    /// Root of the vector's diagram (over current state variables).
    pub root: u32,
    /// The action to take where this vector is maximal.
    pub action: usize,
    /// The value chosen for each information-reward factor.
    pub ir: Vec<usize>,
    /// Observation strategy: a diagram over observation variables whose leaves
    /// are indices of vectors of the next step's set (the policy graph).
    pub strategy: Option<u32>,
}

/// The policy proper.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum PolicyBody {
    /// A (possibly non-stationary) MDP policy.
    Mdp {
        /// One entry for a stationary policy; otherwise `steps[t]` is decision `t`.
        steps: Vec<MdpStep>,
    },
    /// A POMDP value function as alpha vectors.
    Pomdp {
        /// One set for a stationary policy; otherwise `steps[t]` is decision `t`.
        steps: Vec<Vec<AlphaVector>>,
    },
}

/// A policy file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyFile {
    /// Always [`FORMAT`].
    pub format: String,
    /// Format version, [`VERSION`].
    pub version: u32,
    /// The model the policy was solved for.
    pub model: ModelHeader,
    /// How it was solved.
    pub solver: SolverInfo,
    /// Every stored diagram, over one shared node table.
    pub table: PackedTable,
    /// The policy.
    pub body: PolicyBody,
}

/// Errors reading or writing policies.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not a valid policy file.
    #[error("{path}: not a valid sperseus policy file: {message}")]
    Parse {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A policy about to be written failed validation (a bug in the writer);
    /// nothing was written.
    #[error("{path}: refusing to write an invalid policy (nothing written): {message}")]
    Invalid {
        /// The file that was not written.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// The policy was solved for another model.
    #[error("the policy was solved for model {expected} ({file}), not for this model ({actual})")]
    WrongModel {
        /// Fingerprint in the policy.
        expected: String,
        /// The policy's model file.
        file: String,
        /// Fingerprint of the given model.
        actual: String,
    },
    /// A diagram could not be rebuilt.
    #[error("policy diagram: {0}")]
    Add(#[from] add::AddError),
}

/// The message for a version this build does not read.
fn unsupported_version(v: u32) -> String {
    format!(
        "version {v} is not supported (this build reads versions {OLDEST_VERSION} to {VERSION})"
    )
}

impl PolicyFile {
    /// Serialises to RON text (the node table one node per line).
    pub fn to_ron(&self) -> String {
        let cfg = ron::ser::PrettyConfig::new()
            .depth_limit(3)
            .indentor(" ".to_string());
        ron::ser::to_string_pretty(self, cfg).expect("policy files are serialisable")
    }

    /// Serialises to the binary form ([`binary`]), compressed or not.
    pub fn to_binary(&self, compression: binary::Compression) -> Vec<u8> {
        binary::encode(self, compression)
    }

    /// The file's bytes in `format`.
    pub fn to_bytes(&self, format: Format) -> Vec<u8> {
        match format {
            Format::Ron => self.to_ron().into_bytes(),
            Format::Bin => self.to_binary(binary::Compression::None),
            Format::Zst => self.to_binary(binary::Compression::Zstd),
        }
    }

    /// Parses RON text.
    pub fn from_ron(path: &str, text: &str) -> Result<PolicyFile, PolicyError> {
        let parse = |message: String| PolicyError::Parse {
            path: path.to_string(),
            message,
        };
        let p: PolicyFile = ron::from_str(text).map_err(|e| parse(e.to_string()))?;
        if p.format != FORMAT {
            return Err(parse(format!(
                "format is `{}`, expected `{FORMAT}`",
                p.format
            )));
        }
        if !(OLDEST_VERSION..=VERSION).contains(&p.version) {
            return Err(parse(unsupported_version(p.version)));
        }
        p.validate().map_err(parse)?;
        Ok(p)
    }

    /// Parses a binary file ([`binary`]), validating it as
    /// [`from_ron`](Self::from_ron) does.
    pub fn from_binary(path: &str, bytes: &[u8]) -> Result<PolicyFile, PolicyError> {
        Self::binary_from(path, bytes, Some(bytes.len() as u64))
    }

    fn binary_from(
        path: &str,
        input: impl std::io::BufRead,
        len: Option<u64>,
    ) -> Result<PolicyFile, PolicyError> {
        let parse = |message: String| PolicyError::Parse {
            path: path.to_string(),
            message,
        };
        let p = binary::decode(input, len).map_err(parse)?;
        p.validate().map_err(parse)?;
        Ok(p)
    }

    /// Parses a policy file in either encoding, told apart by its content: a
    /// binary file starts with [`binary::MAGIC`], anything else must be RON
    /// text.
    pub fn from_bytes(path: &str, bytes: Vec<u8>) -> Result<PolicyFile, PolicyError> {
        if binary::is_binary(&bytes) {
            return Self::from_binary(path, &bytes);
        }
        Self::from_text_bytes(path, bytes)
    }

    fn from_text_bytes(path: &str, bytes: Vec<u8>) -> Result<PolicyFile, PolicyError> {
        match String::from_utf8(bytes) {
            Ok(text) => Self::from_ron(path, &text),
            Err(e) => {
                let what = if e.as_bytes().starts_with(&[0x28, 0xb5, 0x2f, 0xfd]) {
                    "a bare zstd stream, not a policy file (policies are compressed inside \
                     their binary form)"
                } else {
                    "neither a binary policy (no sperseus magic bytes) nor RON text (not UTF-8)"
                };
                Err(PolicyError::Parse {
                    path: path.to_string(),
                    message: what.to_string(),
                })
            }
        }
    }

    /// Reads a policy file (RON or binary, by content). A binary file is
    /// decoded as it is read, without a copy of the whole file in memory.
    pub fn read(path: &Path) -> Result<PolicyFile, PolicyError> {
        use std::io::{BufRead, Read};
        let shown = path.display().to_string();
        let io = |source| PolicyError::Io {
            path: shown.clone(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        let len = file.metadata().ok().map(|m| m.len());
        let mut r = std::io::BufReader::with_capacity(1 << 16, file);
        if binary::is_binary(r.fill_buf().map_err(io)?) {
            return Self::binary_from(&shown, r, len);
        }
        let mut bytes = Vec::with_capacity(len.unwrap_or(0).min(1 << 32) as usize);
        r.read_to_end(&mut bytes).map_err(io)?;
        Self::from_text_bytes(&shown, bytes)
    }

    /// Writes the file atomically, in the format its extension names
    /// ([`Format::for_path`]: `.ron`, `.bin`, `.zst`, else compressed binary):
    /// see [`write_as`](Self::write_as).
    pub fn write(&self, path: &Path) -> Result<(), PolicyError> {
        self.write_as(path, Format::for_path(path))
    }

    /// Writes the file atomically in `format`: to a temporary file in the same
    /// folder, synced, then renamed over `path`. A policy that fails
    /// [`validate`](Self::validate) is refused ([`PolicyError::Invalid`]) and
    /// `path` is left as it was: no file sperseus writes fails its own reader.
    pub fn write_as(&self, path: &Path, format: Format) -> Result<(), PolicyError> {
        self.refuse_invalid(path)?;
        write_atomic(path, &self.to_bytes(format))
    }

    /// Like [`write_as`](Self::write_as) but without syncing to disk: still
    /// atomic for readers and against the process being stopped (used after
    /// every solver iteration, where a sync per iteration would dominate small
    /// solves).
    pub fn write_unsynced_as(&self, path: &Path, format: Format) -> Result<(), PolicyError> {
        self.refuse_invalid(path)?;
        write_atomic_with(path, &self.to_bytes(format), false)
    }

    /// [`write_unsynced_as`](Self::write_unsynced_as) in the format of the
    /// path's extension.
    pub fn write_unsynced(&self, path: &Path) -> Result<(), PolicyError> {
        self.write_unsynced_as(path, Format::for_path(path))
    }

    fn refuse_invalid(&self, path: &Path) -> Result<(), PolicyError> {
        self.validate().map_err(|message| PolicyError::Invalid {
            path: path.display().to_string(),
            message,
        })
    }

    /// Checks that the policy was solved for `model`.
    pub fn check_model(&self, model: &Model) -> Result<(), PolicyError> {
        if self.model.fingerprint != model.fingerprint {
            return Err(PolicyError::WrongModel {
                expected: self.model.fingerprint.clone(),
                file: self.model.file.clone(),
                actual: model.fingerprint.clone(),
            });
        }
        Ok(())
    }

    /// Rebuilds every stored diagram in `model`'s manager, in table-root order.
    pub fn diagrams(&self, model: &mut Model) -> Result<Vec<Add>, PolicyError> {
        Ok(model.mgr.import_packed(&self.table)?)
    }

    /// Rebuilds only the diagrams of these roots (indices into the table's
    /// roots, as the body holds them), importing only the nodes they reach:
    /// the same handles as [`diagrams`](Self::diagrams) gives for them, at the
    /// cost of what they need (one step of a large finite-horizon policy,
    /// say, instead of every step).
    pub fn diagrams_of(&self, model: &mut Model, roots: &[u32]) -> Result<Vec<Add>, PolicyError> {
        Ok(model.mgr.import_packed_roots(&self.table, roots)?)
    }
}

/// Writes `bytes` to `path` atomically (synced to disk before the rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PolicyError> {
    write_atomic_with(path, bytes, true)
}

fn write_atomic_with(path: &Path, bytes: &[u8], sync: bool) -> Result<(), PolicyError> {
    let io = |source| PolicyError::Io {
        path: path.display().to_string(),
        source,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "policy".into());
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    {
        let mut f = std::fs::File::create(&tmp).map_err(io)?;
        f.write_all(bytes).map_err(io)?;
        if sync {
            f.sync_all().map_err(io)?;
        }
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(e)
    })
}

impl PolicyFile {
    /// The policy file of an MDP solution: per decision step its value (when
    /// kept) and its policy diagram (leaves: action indices).
    pub fn for_mdp(
        model: &Model,
        steps_in: &[(Option<Add>, Add)],
        (discount, horizon): (f64, Option<u32>),
        solver: SolverInfo,
    ) -> Result<PolicyFile, PolicyError> {
        let mut roots = Vec::with_capacity(steps_in.len() * 2);
        let mut steps = Vec::with_capacity(steps_in.len());
        for &(v, p) in steps_in {
            let value = v.map(|v: Add| {
                roots.push(v);
                (roots.len() - 1) as u32
            });
            roots.push(p);
            steps.push(MdpStep {
                value,
                policy: (roots.len() - 1) as u32,
            });
        }
        let table = model.mgr.export_packed(&roots)?;
        let all_values = steps.iter().all(|s| s.value.is_some());
        Ok(PolicyFile {
            format: FORMAT.to_string(),
            version: if all_values { OLDEST_VERSION } else { VERSION },
            model: ModelHeader::of(model, discount, horizon),
            solver,
            table,
            body: PolicyBody::Mdp { steps },
        })
    }

    /// The policy file of a POMDP solution: per decision step a set of alpha
    /// vectors (one set for a stationary policy).
    pub fn for_vectors(
        model: &Model,
        sets: &[Vec<Vector>],
        (discount, horizon): (f64, Option<u32>),
        solver: SolverInfo,
    ) -> Result<PolicyFile, PolicyError> {
        let mut roots: Vec<Add> = Vec::new();
        let mut steps = Vec::with_capacity(sets.len());
        for set in sets {
            let mut out = Vec::with_capacity(set.len());
            for v in set {
                roots.push(v.alpha);
                let root = (roots.len() - 1) as u32;
                let strategy = v.strategy.map(|s| {
                    roots.push(s);
                    (roots.len() - 1) as u32
                });
                out.push(AlphaVector {
                    root,
                    action: v.action,
                    ir: v.ir.clone(),
                    strategy,
                });
            }
            steps.push(out);
        }
        let table = model.mgr.export_packed(&roots)?;
        Ok(PolicyFile {
            format: FORMAT.to_string(),
            // Nothing of version 2 (MDP steps without values) is used.
            version: OLDEST_VERSION,
            model: ModelHeader::of(model, discount, horizon),
            solver,
            table,
            body: PolicyBody::Pomdp { steps },
        })
    }

    /// The alpha vectors of a stationary POMDP policy, re-imported into `model`
    /// (to resume a solve). Checks the fingerprint.
    pub fn vectors(&self, model: &mut Model) -> Result<Vec<Vector>, PolicyError> {
        self.check_model(model)?;
        let PolicyBody::Pomdp { steps } = &self.body else {
            return Err(PolicyError::Parse {
                path: self.model.file.clone(),
                message: "not a POMDP policy".into(),
            });
        };
        if steps.len() != 1 {
            return Err(PolicyError::Parse {
                path: self.model.file.clone(),
                message: "a finite-horizon policy cannot be resumed".into(),
            });
        }
        let ds = self.diagrams(model)?;
        let get = |i: u32| {
            ds.get(i as usize)
                .copied()
                .ok_or_else(|| PolicyError::Parse {
                    path: self.model.file.clone(),
                    message: format!("diagram index {i} out of range"),
                })
        };
        steps[0]
            .iter()
            .map(|v| {
                Ok(Vector {
                    alpha: get(v.root)?,
                    action: v.action,
                    ir: v.ir.clone(),
                    strategy: v.strategy.map(get).transpose()?,
                })
            })
            .collect()
    }
}

impl PolicyFile {
    /// Checks the structure: no leaf is NaN, roots and step references are in range, MDP
    /// policy leaves are action indices, vectors name valid actions and IR
    /// values, and strategies point into the next step's set. (That table
    /// entries refer only to earlier entries and to recorded variables with
    /// the recorded number of children is an invariant of [`PackedTable`].)
    pub fn validate(&self) -> Result<(), String> {
        let t = &self.table;
        let root = |i: u32, what: &str| -> Result<u32, String> {
            t.roots().get(i as usize).copied().ok_or_else(|| {
                format!(
                    "{what} refers to diagram {i}, but the table holds {}",
                    t.roots().len()
                )
            })
        };
        // One scratch mark per entry, shared by every traversal.
        let mut marks = Marks::default();
        let mut bad_leaf = |entry: u32, ok: &dyn Fn(f64) -> bool| -> Option<f64> {
            let mut bad = None;
            t.visit(entry, &mut marks, |_, e| {
                if let TableEntry::Leaf(x) = e {
                    if bad.is_none() && !ok(x) {
                        bad = Some(x);
                    }
                }
            });
            bad
        };
        // No diagram can hold a NaN (the engine refuses them).
        if let Some(i) = t.leaves().iter().position(|x| x.is_nan()) {
            return Err(format!("leaf {i} of the table is NaN"));
        }
        let is_index = |x: f64, n: usize| x >= 0.0 && x.fract() == 0.0 && (x as usize) < n;
        let na = self.model.actions.len();
        match &self.body {
            PolicyBody::Mdp { steps } => {
                if steps.is_empty() {
                    return Err("no policy steps".into());
                }
                for (s, st) in steps.iter().enumerate() {
                    match st.value {
                        Some(v) => {
                            root(v, &format!("step {s} value"))?;
                        }
                        None if s == 0 => return Err("step 0 has no value".into()),
                        None => {}
                    }
                    let p = root(st.policy, &format!("step {s} policy"))?;
                    if let Some(x) = bad_leaf(p, &|x| is_index(x, na)) {
                        return Err(format!(
                            "step {s}: policy leaf {x} is not an action index (0..{na})"
                        ));
                    }
                }
            }
            PolicyBody::Pomdp { steps } => {
                if steps.is_empty() || steps.iter().any(Vec::is_empty) {
                    return Err("empty vector set".into());
                }
                for (s, set) in steps.iter().enumerate() {
                    let next_len = steps.get(s + 1).map_or(set.len(), Vec::len);
                    for (k, v) in set.iter().enumerate() {
                        root(v.root, &format!("step {s} vector {k}"))?;
                        if v.action >= na {
                            return Err(format!(
                                "step {s} vector {k}: action {} out of range",
                                v.action
                            ));
                        }
                        if v.ir.len() != self.model.ir_factors.len()
                            || v.ir
                                .iter()
                                .zip(&self.model.ir_factors)
                                .any(|(&x, f)| x >= f.values.len())
                        {
                            return Err(format!("step {s} vector {k}: bad IR choices {:?}", v.ir));
                        }
                        if let Some(st) = v.strategy {
                            let e = root(st, &format!("step {s} vector {k} strategy"))?;
                            if let Some(x) = bad_leaf(e, &|x| is_index(x, next_len)) {
                                return Err(format!(
                                    "step {s} vector {k}: strategy leaf {x} is not a vector index"
                                ));
                            }
                        }
                    }
                }
            }
        }
        Ok(())
    }
}

/// Serde of [`MdpStep::value`]: a bare root index (as version 1 wrote it),
/// the field absent when there is none.
mod bare_root {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &Option<u32>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(x) => s.serialize_u32(*x),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<u32>, D::Error> {
        u32::deserialize(d).map(Some)
    }
}
