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
//! The payload is a varint length and that many bytes of postcard
//! ([`Prefix`]: the model header, the solver information, the table's
//! variables and counts, the layout of the roots and the body, whose repeated
//! steps are stored once: [`body`]), then the node table in blocks of byte
//! columns ([`table`], [`leaves`]). A reader holds one block at a time, so
//! loading needs little more memory than the loaded policy.
//!
//! Nothing that is cheap to recompute is stored: not the format name, not each
//! node's number of children or where they start, not the roots when they
//! follow the body. The same policy always gives the same bytes (for one build
//! of zstd).
//!
//! A field added to the policy data must be added here too, at the end of
//! [`Prefix`] or of the record it belongs to, with a new layout number (the
//! conversions below destructure every record, so the compiler points at
//! them); postcard has no optional fields, so `#[serde(skip_serializing_if)]`
//! must not be used on the binary records.

mod body;
mod leaves;
mod table;
mod varint;

use std::io::{BufRead, Read, Write};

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
    constraints: Vec<String>,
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
    initial_value: Option<f64>,
    upper_bound: Option<f64>,
    upper_bound_kind: Option<String>,
}

#[derive(Serialize, Deserialize)]
struct TableVarBin {
    name: String,
    arity: u64,
}

/// The first part of the payload.
#[derive(Serialize, Deserialize)]
struct Prefix {
    model: HeaderBin,
    solver: SolverBin,
    vars: Vec<TableVarBin>,
    counts: table::Counts,
    roots: body::Roots,
    body: body::BodyBin,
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
        constraints,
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
        constraints: constraints.clone(),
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
        constraints: h.constraints,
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
        initial_value,
        upper_bound,
        upper_bound_kind,
    } = s;
    SolverBin {
        algorithm: algorithm.clone(),
        iterations: *iterations,
        bellman_error: *bellman_error,
        converged: *converged,
        stop_reason: stop_reason.clone(),
        error_bound: *error_bound,
        options: options.clone(),
        initial_value: *initial_value,
        upper_bound: *upper_bound,
        upper_bound_kind: upper_bound_kind.clone(),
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
        initial_value: s.initial_value,
        upper_bound: s.upper_bound,
        upper_bound_kind: s.upper_bound_kind,
    }
}

/// Counts the bytes that pass through.
struct Counting<T> {
    inner: T,
    count: u64,
}

impl<T: Write> Write for Counting<T> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.count += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<T: Read> Read for Counting<T> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count += n as u64;
        Ok(n)
    }
}

/// Writes the payload of `p`.
fn write_payload(p: &PolicyFile, out: &mut impl Write) -> std::io::Result<()> {
    let PolicyFile {
        format: _,
        version: _,
        model,
        solver,
        table,
        body,
    } = p;
    let (roots, body) = body::encode(body, table.roots());
    let prefix = Prefix {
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
        counts: table::counts(table),
        roots,
        body,
    };
    let bytes = postcard::to_allocvec(&prefix).expect("a policy serialises");
    let mut len = Vec::new();
    varint::put(&mut len, bytes.len() as u64);
    out.write_all(&len)?;
    out.write_all(&bytes)?;
    table::write(table, out)
}

/// Encodes `p` (which should be valid: see [`PolicyFile::validate`]).
pub fn encode(p: &PolicyFile, compression: Compression) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&p.version.to_le_bytes());
    out.push(LAYOUT);
    out.push(match compression {
        Compression::None => 0,
        Compression::Zstd => 1,
    });
    out.extend_from_slice(&[0; 10]);
    let io = "writing to memory";
    let (mut out, len) = match compression {
        Compression::None => {
            let mut w = Counting {
                inner: out,
                count: 0,
            };
            write_payload(p, &mut w).expect(io);
            (w.inner, w.count)
        }
        Compression::Zstd => {
            let mut enc = zstd::stream::Encoder::new(out, ZSTD_LEVEL).expect("a zstd encoder");
            enc.include_checksum(true).expect("zstd checksums");
            let mut w = Counting {
                inner: enc,
                count: 0,
            };
            write_payload(p, &mut w).expect(io);
            (w.inner.finish().expect(io), w.count)
        }
    };
    out[16..24].copy_from_slice(&len.to_le_bytes());
    out
}

/// What the fixed header says.
struct Header {
    version: u32,
    compression: Compression,
    payload_len: u64,
}

fn header(bytes: &[u8]) -> Result<Header, String> {
    if !is_binary(bytes) {
        return Err("not a binary sperseus policy (wrong magic bytes)".into());
    }
    if bytes.len() < HEADER_LEN {
        return Err(format!(
            "truncated: {} bytes, but a binary policy's header alone is {HEADER_LEN}",
            bytes.len()
        ));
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

/// An I/O error while reading the payload: most likely a truncated file.
fn io_error(e: std::io::Error) -> String {
    if e.kind() == std::io::ErrorKind::UnexpectedEof {
        "truncated: the payload ends early".into()
    } else {
        format!("truncated or damaged: {e}")
    }
}

/// Reads a varint from a stream.
fn read_varint(r: &mut impl Read) -> Result<u64, String> {
    let mut x = 0u64;
    for shift in (0..64).step_by(7) {
        let mut b = [0u8];
        r.read_exact(&mut b).map_err(io_error)?;
        let low = u64::from(b[0] & 0x7f);
        if shift == 63 && low > 1 {
            break;
        }
        x |= low << shift;
        if b[0] & 0x80 == 0 {
            return Ok(x);
        }
    }
    Err("an integer out of range".into())
}

/// Reads exactly `len` bytes into `buf` (replacing its content), allocating
/// only as the bytes arrive, whatever `len` claims.
fn read_bytes(r: &mut impl Read, len: u64, buf: &mut Vec<u8>) -> Result<(), String> {
    buf.clear();
    r.take(len).read_to_end(buf).map_err(io_error)?;
    if (buf.len() as u64) < len {
        return Err("truncated: the payload ends early".into());
    }
    Ok(())
}

/// Reads the payload and checks that the stream ends with it, after as many
/// bytes as the header says.
fn read_payload<R: Read>(
    r: &mut Counting<R>,
    h: &Header,
    reserve_cap: u64,
) -> Result<PolicyFile, String> {
    let len = read_varint(r)?;
    let mut bytes = Vec::new();
    read_bytes(r, len, &mut bytes)?;
    let (p, rest) =
        postcard::take_from_bytes::<Prefix>(&bytes).map_err(|e| format!("payload: {e}"))?;
    if !rest.is_empty() {
        return Err(format!(
            "{} stray bytes in the payload's header",
            rest.len()
        ));
    }
    drop(bytes);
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
    let mut t = table::read(vars, p.counts, r, reserve_cap)?;
    let mut extra = [0u8];
    if r.read(&mut extra).map_err(io_error)? != 0 {
        return Err("stray bytes after the payload".into());
    }
    if r.count != h.payload_len {
        return Err(format!(
            "the payload is {} bytes, the header says {}",
            r.count, h.payload_len
        ));
    }
    // (The bytes read, not what the header claims, bound the expansion.)
    let budget = body::expansion_budget(usize::try_from(r.count).unwrap_or(usize::MAX));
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

/// Decodes a binary policy file from `input`, whose length, when known, is
/// `len` (it bounds what is reserved in advance). Every failure is a message
/// (the caller adds the path); nothing here panics on any input.
pub fn decode(mut input: impl BufRead, len: Option<u64>) -> Result<PolicyFile, String> {
    let mut head = Vec::with_capacity(HEADER_LEN);
    (&mut input)
        .take(HEADER_LEN as u64)
        .read_to_end(&mut head)
        .map_err(io_error)?;
    let h = header(&head)?;
    // Entries reserved in advance (about 20 bytes each). Every entry takes
    // at least a byte of the uncompressed payload, and the compressed one may
    // be smaller than that by any factor, so the reservation is bounded by the
    // claim and by a small multiple of the input's real size (beyond it, the
    // tables grow as the data arrive): a short file claiming a huge table
    // reserves little.
    let per_input_byte = match h.compression {
        Compression::None => 1,
        Compression::Zstd => 4,
    };
    let reserve_cap = h.payload_len.min(
        len.unwrap_or(1 << 20)
            .saturating_mul(per_input_byte)
            .saturating_add(1 << 16),
    );
    let p = match h.compression {
        Compression::None => {
            let mut r = Counting {
                inner: input,
                count: 0,
            };
            read_payload(&mut r, &h, reserve_cap)?
        }
        Compression::Zstd => {
            let zerr = |e: std::io::Error| format!("compressed payload: {e}");
            let dec = zstd::stream::read::Decoder::with_buffer(input)
                .map_err(zerr)?
                .single_frame();
            // Decompression stops one byte past the length the header
            // claims (which read_payload then refuses), so a stream that
            // inflates beyond its claim is not inflated further.
            let mut r = Counting {
                inner: dec.take(h.payload_len.saturating_add(1)),
                count: 0,
            };
            // The frame's end (where zstd checks its checksum) is read too.
            let p = read_payload(&mut r, &h, reserve_cap).map_err(|e| {
                if r.count > h.payload_len {
                    format!(
                        "the payload is more than {} bytes, the header says {}",
                        h.payload_len, h.payload_len
                    )
                } else {
                    e
                }
            })?;
            let mut rest = r.inner.into_inner().finish();
            if !rest.fill_buf().map_err(io_error)?.is_empty() {
                return Err("stray bytes after the compressed payload".into());
            }
            p
        }
    };
    Ok(p)
}
