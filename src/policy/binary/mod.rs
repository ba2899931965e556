//! The binary policy file: the same versioned data as the RON text, small on
//! disk and quick to load.
//!
//! Layout (integers little-endian):
//!
//! | bytes | content |
//! |---|---|
//! | 0..8 | magic `89 53 50 50 0D 0A 1A 0A` (`\x89SPP\r\n\x1a\n`: not text, and line-ending or 7-bit damage shows) |
//! | 8..12 | the policy format version (`u32`, as the text's `version`) |
//! | 12 | the binary layout (1) |
//! | 13 | compression: 0 none, 1 zstd |
//! | 14..16 | zero |
//! | 16..24 | the payload's length (`u64`, uncompressed) |
//! | 24.. | the payload, or one zstd frame of it (with zstd's content checksum) |
//!
//! The payload is postcard ([`Payload`]): the model header and solver
//! information, the table's variables, the node table as byte columns
//! ([`table`], [`leaves`]), the layout of the roots and the body ([`body`]:
//! repeated steps stored once). Nothing that is cheap to recompute is stored:
//! not the format name, not each node's number of children, not where its
//! children start, not the roots when they follow the body.
//!
//! The same policy always gives the same bytes (for one build of zstd).
//!
//! A field added to the policy data must be added here too, at the end of
//! [`Payload`] or of the record it belongs to, with a new layout number (the
//! conversions below destructure every record, so the compiler points at
//! them); postcard has no optional fields, so `#[serde(skip_serializing_if)]`
//! must not be used on the binary records.

mod body;
mod leaves;
mod table;
mod varint;

use std::io::Read;

use add::TableVar;
use serde::{Deserialize, Serialize};

use super::{ModelHeader, NamedVar, PolicyFile, SolverInfo, FORMAT};

/// The first bytes of every binary policy file.
pub const MAGIC: &[u8; 8] = b"\x89SPP\r\n\x1a\n";

/// The binary layout this build writes and reads.
pub const LAYOUT: u8 = 1;

/// Length of the fixed header before the payload.
pub const HEADER_LEN: usize = 24;

/// The zstd level: the leaf columns, most of a large policy, are nearly
/// incompressible, and higher levels gain little on them for much more time.
const ZSTD_LEVEL: i32 = 9;

/// How the payload is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Compression {
    /// As is.
    None,
    /// One zstd frame.
    Zstd,
}

/// Whether `bytes` start like a binary policy file (also when they are too
/// short to hold the whole magic).
pub fn is_binary(bytes: &[u8]) -> bool {
    let n = bytes.len().min(MAGIC.len());
    n > 0 && bytes[..n] == MAGIC[..n]
}

#[derive(Serialize, Deserialize)]
struct VarBin {
    name: String,
    values: Vec<String>,
}

#[derive(Serialize, Deserialize)]
struct HeaderBin {
    file: String,
    fingerprint: String,
    state_vars: Vec<VarBin>,
    obs_vars: Vec<VarBin>,
    actions: Vec<String>,
    ir_factors: Vec<VarBin>,
    discount: f64,
    horizon: Option<u32>,
}

#[derive(Serialize, Deserialize)]
struct SolverBin {
    algorithm: String,
    iterations: u64,
    bellman_error: Option<f64>,
    converged: bool,
    stop_reason: String,
    error_bound: Option<f64>,
    options: Vec<(String, String)>,
}

#[derive(Serialize, Deserialize)]
struct TableVarBin {
    name: String,
    arity: u64,
}

/// The payload; the byte columns borrow from the buffer when read.
#[derive(Serialize, Deserialize)]
struct Payload<'a> {
    model: HeaderBin,
    solver: SolverBin,
    vars: Vec<TableVarBin>,
    #[serde(serialize_with = "bytes")]
    kinds: &'a [u8],
    #[serde(serialize_with = "bytes")]
    kids: &'a [u8],
    #[serde(serialize_with = "bytes")]
    leaf_refs: &'a [u8],
    #[serde(serialize_with = "bytes")]
    leaf_diffs: &'a [u8],
    #[serde(serialize_with = "bytes")]
    leaf_literals: &'a [u8],
    roots: body::Roots,
    body: body::BodyBin,
}

/// Byte columns as one length and the bytes (postcard writes a `[u8]`
/// sequence the same way, one call per byte).
fn bytes<S: serde::Serializer>(b: &&[u8], s: S) -> Result<S::Ok, S::Error> {
    s.serialize_bytes(b)
}

fn var_bin(v: &NamedVar) -> VarBin {
    let NamedVar { name, values } = v;
    VarBin {
        name: name.clone(),
        values: values.clone(),
    }
}

fn var_of(v: VarBin) -> NamedVar {
    NamedVar {
        name: v.name,
        values: v.values,
    }
}

fn header_bin(h: &ModelHeader) -> HeaderBin {
    let ModelHeader {
        file,
        fingerprint,
        state_vars,
        obs_vars,
        actions,
        ir_factors,
        discount,
        horizon,
    } = h;
    HeaderBin {
        file: file.clone(),
        fingerprint: fingerprint.clone(),
        state_vars: state_vars.iter().map(var_bin).collect(),
        obs_vars: obs_vars.iter().map(var_bin).collect(),
        actions: actions.clone(),
        ir_factors: ir_factors.iter().map(var_bin).collect(),
        discount: *discount,
        horizon: *horizon,
    }
}

fn header_of(h: HeaderBin) -> ModelHeader {
    ModelHeader {
        file: h.file,
        fingerprint: h.fingerprint,
        state_vars: h.state_vars.into_iter().map(var_of).collect(),
        obs_vars: h.obs_vars.into_iter().map(var_of).collect(),
        actions: h.actions,
        ir_factors: h.ir_factors.into_iter().map(var_of).collect(),
        discount: h.discount,
        horizon: h.horizon,
    }
}

fn solver_bin(s: &SolverInfo) -> SolverBin {
    let SolverInfo {
        algorithm,
        iterations,
        bellman_error,
        converged,
        stop_reason,
        error_bound,
        options,
    } = s;
    SolverBin {
        algorithm: algorithm.clone(),
        iterations: *iterations,
        bellman_error: *bellman_error,
        converged: *converged,
        stop_reason: stop_reason.clone(),
        error_bound: *error_bound,
        options: options.clone(),
    }
}

fn solver_of(s: SolverBin) -> SolverInfo {
    SolverInfo {
        algorithm: s.algorithm,
        iterations: s.iterations,
        bellman_error: s.bellman_error,
        converged: s.converged,
        stop_reason: s.stop_reason,
        error_bound: s.error_bound,
        options: s.options,
    }
}

/// Encodes `p` (which should be valid: see [`PolicyFile::validate`]).
pub fn encode(p: &PolicyFile, compression: Compression) -> Vec<u8> {
    let PolicyFile {
        format: _,
        version,
        model,
        solver,
        table,
        body,
    } = p;
    let columns = table::encode(table);
    let (roots, body) = body::encode(body, table.roots());
    let payload = Payload {
        model: header_bin(model),
        solver: solver_bin(solver),
        vars: table
            .vars()
            .iter()
            .map(|v| TableVarBin {
                name: v.name.clone(),
                arity: v.arity as u64,
            })
            .collect(),
        kinds: &columns.kinds,
        kids: &columns.kids,
        leaf_refs: &columns.leaves.refs,
        leaf_diffs: &columns.leaves.diffs,
        leaf_literals: &columns.leaves.literals,
        roots,
        body,
    };
    let raw = postcard::to_allocvec(&payload).expect("a policy serialises");
    drop(columns);
    let mut out = Vec::with_capacity(HEADER_LEN + raw.len() / 2);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&version.to_le_bytes());
    out.push(LAYOUT);
    out.push(match compression {
        Compression::None => 0,
        Compression::Zstd => 1,
    });
    out.extend_from_slice(&[0, 0]);
    out.extend_from_slice(&(raw.len() as u64).to_le_bytes());
    match compression {
        Compression::None => out.extend_from_slice(&raw),
        Compression::Zstd => {
            let mut enc = zstd::stream::Encoder::new(out, ZSTD_LEVEL).expect("a zstd encoder");
            enc.include_checksum(true).expect("zstd checksums");
            enc.set_pledged_src_size(Some(raw.len() as u64))
                .expect("a zstd size");
            std::io::Write::write_all(&mut enc, &raw).expect("writing to memory");
            out = enc.finish().expect("compressing in memory");
        }
    }
    out
}

/// What the fixed header says.
struct Header {
    version: u32,
    compression: Compression,
    payload_len: u64,
}

fn header(bytes: &[u8]) -> Result<Header, String> {
    if bytes.len() < HEADER_LEN {
        return Err(format!(
            "truncated: {} bytes, but a binary policy's header alone is {HEADER_LEN}",
            bytes.len()
        ));
    }
    if &bytes[..8] != MAGIC {
        return Err("not a binary sperseus policy (wrong magic bytes)".into());
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if !(super::OLDEST_VERSION..=super::VERSION).contains(&version) {
        return Err(super::unsupported_version(version));
    }
    if bytes[12] != LAYOUT {
        return Err(format!(
            "binary layout {} is not supported (this build reads layout {LAYOUT})",
            bytes[12]
        ));
    }
    let compression = match bytes[13] {
        0 => Compression::None,
        1 => Compression::Zstd,
        c => return Err(format!("unknown compression {c}")),
    };
    if bytes[14..16] != [0, 0] {
        return Err("reserved header bytes are not zero".into());
    }
    let payload_len = u64::from_le_bytes(bytes[16..24].try_into().expect("8 bytes"));
    Ok(Header {
        version,
        compression,
        payload_len,
    })
}

/// A payload in a buffer, from `start` on.
struct Raw {
    bytes: Vec<u8>,
    start: usize,
}

/// The payload, decompressed and checked against the header.
fn payload(bytes: Vec<u8>, h: &Header) -> Result<Raw, String> {
    let body = &bytes[HEADER_LEN..];
    match h.compression {
        Compression::None => {
            let have = body.len() as u64;
            if have < h.payload_len {
                return Err(format!(
                    "truncated: {have} of the payload's {} bytes",
                    h.payload_len
                ));
            }
            if have > h.payload_len {
                return Err(format!(
                    "{} stray bytes after the payload",
                    have - h.payload_len
                ));
            }
            // The payload stays where it is: no copy.
            Ok(Raw {
                bytes,
                start: HEADER_LEN,
            })
        }
        Compression::Zstd => {
            let zerr =
                |e: std::io::Error| format!("compressed payload: {e} (truncated or damaged?)");
            let mut dec = zstd::stream::read::Decoder::with_buffer(body).map_err(zerr)?;
            dec = dec.single_frame();
            // Reserve what the header promises, within reason for the input.
            let likely = (body.len() as u64)
                .saturating_mul(16)
                .saturating_add(1 << 20);
            let mut out = Vec::with_capacity(h.payload_len.min(likely) as usize);
            // Never more than the header promises (and one byte to notice).
            (&mut dec)
                .take(h.payload_len.saturating_add(1))
                .read_to_end(&mut out)
                .map_err(zerr)?;
            if out.len() as u64 != h.payload_len {
                return Err(format!(
                    "the payload is {} bytes, the header says {}",
                    out.len(),
                    h.payload_len
                ));
            }
            let rest = dec.finish();
            if !rest.is_empty() {
                return Err(format!("{} stray bytes after the payload", rest.len()));
            }
            Ok(Raw {
                bytes: out,
                start: 0,
            })
        }
    }
}

/// Decodes a binary policy file. Every failure is a message (the caller adds
/// the path); nothing here panics on any input.
pub fn decode(bytes: Vec<u8>) -> Result<PolicyFile, String> {
    let h = header(&bytes)?;
    let raw = payload(bytes, &h)?;
    let raw = &raw.bytes[raw.start..];
    let (p, rest) =
        postcard::take_from_bytes::<Payload>(raw).map_err(|e| format!("payload: {e}"))?;
    if !rest.is_empty() {
        return Err(format!(
            "{} stray bytes at the end of the payload",
            rest.len()
        ));
    }
    let vars = p
        .vars
        .into_iter()
        .map(|v| {
            Ok(TableVar {
                name: v.name,
                arity: usize::try_from(v.arity)
                    .map_err(|_| format!("variable arity {} out of range", v.arity))?,
            })
        })
        .collect::<Result<Vec<_>, String>>()?;
    let mut t = table::decode(
        vars,
        &table::TableSlices {
            kinds: p.kinds,
            kids: p.kids,
            leaf_refs: p.leaf_refs,
            leaf_diffs: p.leaf_diffs,
            leaf_literals: p.leaf_literals,
        },
    )?;
    let budget = body::expansion_budget(raw.len());
    let body = body::decode(p.roots, p.body, &mut t, budget)?;
    Ok(PolicyFile {
        format: FORMAT.to_string(),
        version: h.version,
        model: header_of(p.model),
        solver: solver_of(p.solver),
        table: t,
        body,
    })
}
