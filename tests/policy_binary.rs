//! The binary policy encoding: RON -> binary -> RON gives the same text, byte
//! for byte, for MDP and POMDP policies (stationary and finite-horizon, with
//! information rewards, with values left out, with roots in another order);
//! the same policy gives the same bytes; repeated steps are stored once; the
//! format follows the extension; and truncated, damaged or foreign files are
//! `PolicyError::Parse`, never a panic.

mod common;

use std::path::PathBuf;

use add::Add;
use sperseus::policy::binary::{Compression, HEADER_LEN, MAGIC};
use sperseus::policy::{
    AlphaVector, Format, ModelHeader, PolicyBody, PolicyError, PolicyFile, SolverInfo, FORMAT,
    VERSION,
};
use sperseus::run::controller::Controller;
use sperseus::run::simulate::{simulate, SimOptions};
use sperseus::solve::mdp::{self, MdpOptions};
use sperseus::solve::perseus::{self, PerseusOptions};
use sperseus::solve::Limits;
use sperseus::Model;

fn project(name: &str) -> Model {
    let text = std::fs::read(common::project_model(name)).unwrap();
    Model::from_bytes(&format!("spudd_models/{name}"), &text)
        .unwrap_or_else(|d| panic!("{}", d.render()))
}

fn mdp_policy(mut model: Model, opts: &MdpOptions) -> (Model, PolicyFile) {
    let sol = mdp::solve(&mut model, opts, &Limits::default(), &mut |_| {}).unwrap();
    let file = sol
        .to_policy(&model, vec![("k".into(), "v".into())])
        .unwrap();
    (model, file)
}

fn pomdp_policy(mut model: Model, opts: &PerseusOptions) -> (Model, PolicyFile) {
    let sol = perseus::solve(
        &mut model,
        opts,
        &Limits::default(),
        &mut |_| {},
        &mut |_, _| {},
    )
    .unwrap();
    let file = sol.to_policy(&model, vec![]).unwrap();
    (model, file)
}

fn tiny() -> Model {
    Model::from_bytes("tiny.spudd", common::tiny_finite(4).as_bytes()).unwrap()
}

/// A policy and how to load its model again.
struct Case {
    what: &'static str,
    load: Box<dyn Fn() -> Model>,
    policy: PolicyFile,
}

/// The policies of the project's models: every kind the body can hold.
fn policies() -> Vec<Case> {
    let mut out = Vec::new();
    let mut add =
        |what, load: Box<dyn Fn() -> Model>, policy| out.push(Case { what, load, policy });
    for name in ["machine.spudd", "courier.spudd"] {
        let (_, p) = mdp_policy(project(name), &MdpOptions::default());
        add(name, Box::new(move || project(name)), p);
    }
    let (_, p) = mdp_policy(tiny(), &MdpOptions::default());
    add("tiny finite", Box::new(tiny), p);
    // Values past the first step dropped: version 2.
    let opts = MdpOptions {
        kept_value_nodes: Some(0),
        ..Default::default()
    };
    let (_, p) = mdp_policy(tiny(), &opts);
    assert_eq!(p.version, VERSION);
    add("tiny finite without values", Box::new(tiny), p);
    let opts = PerseusOptions {
        iterations: 30,
        ..Default::default()
    };
    for name in ["tiger.sp", "patrol-ir.sp"] {
        let (_, p) = pomdp_policy(project(name), &opts);
        add(name, Box::new(move || project(name)), p);
    }
    let opts = PerseusOptions {
        horizon: Some(Some(6)),
        ..Default::default()
    };
    let (_, p) = pomdp_policy(project("tiger.sp"), &opts);
    add("tiger, horizon 6", Box::new(|| project("tiger.sp")), p);
    out
}

/// RON -> binary -> RON, both binary forms, and back to the same bytes.
fn assert_round_trips(what: &str, p: &PolicyFile) {
    let ron = p.to_ron();
    let from_text = PolicyFile::from_ron(what, &ron).unwrap();
    for format in [Format::Bin, Format::Zst] {
        let bytes = from_text.to_bytes(format);
        assert!(bytes.starts_with(MAGIC), "{what} {format}");
        let back = PolicyFile::from_bytes(what, bytes.clone())
            .unwrap_or_else(|e| panic!("{what} {format}: {e}"));
        assert_eq!(&back, p, "{what} {format}");
        assert_eq!(
            back.to_ron(),
            ron,
            "{what} {format}: RON -> {format} -> RON"
        );
        assert_eq!(
            back.to_bytes(format),
            bytes,
            "{what} {format}: the same bytes"
        );
        assert!(
            bytes.len() < ron.len(),
            "{what} {format}: {} bytes, RON {}",
            bytes.len(),
            ron.len()
        );
    }
}

#[test]
fn project_policies_round_trip() {
    for c in policies() {
        assert_round_trips(c.what, &c.policy);
    }
}

/// Simulations from the RON and the binary file of a policy agree exactly.
#[test]
fn simulations_agree() {
    let dir = temp_dir("simulate");
    for c in policies() {
        let ron = dir.join("p.ron");
        let zst = dir.join("p.policy");
        c.policy.write(&ron).unwrap();
        c.policy.write(&zst).unwrap();
        assert!(
            std::fs::read(&zst).unwrap().starts_with(MAGIC),
            "{}: binary by default",
            c.what
        );
        let run = |path: &PathBuf| {
            let file = PolicyFile::read(path).unwrap();
            let mut ctl = Controller::new((c.load)(), &file).unwrap();
            let opts = SimOptions {
                episodes: 20,
                steps: 12,
                seed: 3,
            };
            simulate(&mut ctl, &opts, None).unwrap()
        };
        assert_eq!(run(&ron), run(&zst), "{}", c.what);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn temp_dir(test: &str) -> PathBuf {
    common::temp_dir("binary", test)
}

/// A POMDP policy over `vectors` (diagram, action) repeated for `steps`
/// steps, its roots as the writers make them.
fn hand_policy(model: &Model, vectors: &[(Add, usize)], steps: usize) -> PolicyFile {
    let mut roots = Vec::new();
    let mut body = Vec::new();
    for _ in 0..steps {
        let mut set = Vec::new();
        for &(f, a) in vectors {
            roots.push(f);
            set.push(AlphaVector {
                root: (roots.len() - 1) as u32,
                action: a,
                ir: vec![],
                strategy: None,
            });
        }
        body.push(set);
    }
    PolicyFile {
        format: FORMAT.to_string(),
        version: VERSION,
        model: ModelHeader {
            // Carried as text; the round trips must keep it.
            constraints: vec!["hold after * when o = a".into()],
            ..ModelHeader::of(model, model.discount, Some(steps as u32))
        },
        solver: SolverInfo {
            algorithm: "hand".into(),
            iterations: 0,
            bellman_error: None,
            converged: false,
            stop_reason: "hand-made".into(),
            error_bound: Some(0.5),
            options: vec![],
            initial_value: Some(-1.25),
            upper_bound: Some(3.5),
            upper_bound_kind: Some("sawtooth".into()),
        },
        table: model.mgr.export_packed(&roots).unwrap(),
        body: PolicyBody::Pomdp { steps: body },
    }
}

/// Forty identical steps cost little more than one.
#[test]
fn repeated_steps_are_stored_once() {
    let model = project("tiger.sp");
    let vectors: Vec<(Add, usize)> = model
        .actions
        .iter()
        .enumerate()
        .map(|(a, x)| (x.reward, a))
        .collect();
    let one = hand_policy(&model, &vectors, 1);
    let forty = hand_policy(&model, &vectors, 40);
    assert_round_trips("forty", &forty);
    let (b1, b40) = (
        one.to_bytes(Format::Bin).len(),
        forty.to_bytes(Format::Bin).len(),
    );
    // Per repeated step: its tag and the number of the step it repeats.
    assert!(b40 <= b1 + 39 * 2 + 8, "one step {b1} bytes, forty {b40}");
    let (t1, t40) = (one.to_ron().len(), forty.to_ron().len());
    assert!(
        t40 - t1 > 39 * 100,
        "the text repeats every step: {t1}, {t40}"
    );
}

/// A body whose roots are not one per reference in order keeps its roots.
#[test]
fn other_root_orders_round_trip() {
    let model = project("tiger.sp");
    let vectors: Vec<(Add, usize)> = model
        .actions
        .iter()
        .enumerate()
        .map(|(a, x)| (x.reward, a))
        .collect();
    let mut p = hand_policy(&model, &vectors, 2);
    let PolicyBody::Pomdp { steps } = &mut p.body else {
        unreachable!()
    };
    // Both steps use the first step's roots, in reverse: four roots unused.
    let n = steps[0].len() as u32;
    for (k, v) in steps[1].iter_mut().enumerate() {
        v.root = n - 1 - k as u32;
    }
    p.validate().unwrap();
    assert_round_trips("shared roots", &p);
}

fn expect_parse_error(what: &str, bytes: Vec<u8>) -> String {
    match std::panic::catch_unwind(|| PolicyFile::from_bytes(what, bytes)) {
        Ok(Err(PolicyError::Parse { path, message })) => {
            assert_eq!(path, what);
            assert!(!message.is_empty());
            message
        }
        Ok(Err(e)) => panic!("{what}: expected PolicyError::Parse, got {e:?}"),
        Ok(Ok(_)) => panic!("{what}: accepted"),
        Err(_) => panic!("{what}: panicked"),
    }
}

/// Every truncation of a binary file is an error that says so (or names the
/// damage), for both binary forms.
#[test]
fn truncated_files_are_errors() {
    let (_, p) = pomdp_policy(
        project("tiger.sp"),
        &PerseusOptions {
            horizon: Some(Some(4)),
            ..Default::default()
        },
    );
    for format in [Format::Bin, Format::Zst] {
        let bytes = p.to_bytes(format);
        for cut in 1..bytes.len() {
            let m = expect_parse_error(&format!("{format} cut at {cut}"), bytes[..cut].to_vec());
            if format == Format::Bin && cut >= HEADER_LEN {
                assert!(m.contains("truncated"), "{format} cut at {cut}: {m}");
            }
        }
        // One byte too many.
        let mut longer = bytes.clone();
        longer.push(0);
        let m = expect_parse_error(&format!("{format} + 1"), longer);
        assert!(m.contains("stray"), "{m}");
    }
}

/// Every single-byte change of a compressed file is an error or leaves the
/// policy as it was (zstd's checksum covers the payload; some bits of its
/// frame header, such as the window size, do not change the content; the
/// file's header is checked field by field); an uncompressed file may decode
/// to another valid policy, but never panics.
#[test]
fn damaged_files_are_errors_or_valid() {
    let (_, p) = pomdp_policy(
        project("tiger.sp"),
        &PerseusOptions {
            horizon: Some(Some(3)),
            ..Default::default()
        },
    );
    let zst = p.to_bytes(Format::Zst);
    let mut same = 0;
    for i in 0..zst.len() {
        for x in [0x01, 0x80, 0xff] {
            let mut b = zst.clone();
            b[i] ^= x;
            let what = format!("zst byte {i} ^ {x:#x}");
            match std::panic::catch_unwind(|| PolicyFile::from_bytes(&what, b)) {
                Ok(Ok(q)) => {
                    assert_eq!(q, p, "{what}: accepted as another policy");
                    same += 1;
                }
                Ok(Err(PolicyError::Parse { .. })) => {}
                Ok(Err(e)) => panic!("{what}: {e:?}"),
                Err(_) => panic!("{what}: panicked"),
            }
        }
    }
    // zstd's checksum (the frame's last 4 bytes) is checked.
    for i in zst.len() - 4..zst.len() {
        let mut b = zst.clone();
        b[i] ^= 0x01;
        let m = expect_parse_error(&format!("checksum byte {i}"), b);
        assert!(m.contains("checksum"), "{m}");
    }
    assert!(
        same * 20 < 3 * zst.len(),
        "{same} of {} changes left the policy as it was",
        3 * zst.len()
    );
    let bin = p.to_bytes(Format::Bin);
    let mut accepted = 0;
    for i in 0..bin.len() {
        for x in [0x01, 0x80, 0xff] {
            let mut b = bin.clone();
            b[i] ^= x;
            let r = std::panic::catch_unwind(|| PolicyFile::from_bytes("bin", b));
            match r {
                Ok(Ok(q)) => {
                    q.validate().unwrap();
                    accepted += 1;
                }
                Ok(Err(PolicyError::Parse { .. })) => {}
                Ok(Err(e)) => panic!("bin byte {i}: {e:?}"),
                Err(_) => panic!("bin byte {i} ^ {x:#x}: panicked"),
            }
        }
    }
    // Leaf values and names change without breaking the structure.
    assert!(accepted > 0 && accepted < 3 * bin.len(), "{accepted}");
}

#[test]
fn header_errors_are_clear() {
    let (_, p) = mdp_policy(project("machine.spudd"), &MdpOptions::default());
    let good = p.to_bytes(Format::Zst);
    let with = |at: usize, b: &[u8]| {
        let mut x = good.clone();
        x[at..at + b.len()].copy_from_slice(b);
        x
    };
    let m = expect_parse_error("v3", with(8, &3u32.to_le_bytes()));
    assert!(m.contains("version 3 is not supported"), "{m}");
    let m = expect_parse_error("v0", with(8, &0u32.to_le_bytes()));
    assert!(m.contains("version 0"), "{m}");
    let m = expect_parse_error("layout", with(12, &[2]));
    assert!(m.contains("layout 2"), "{m}");
    let m = expect_parse_error("compression", with(13, &[7]));
    assert!(m.contains("compression 7"), "{m}");
    let m = expect_parse_error("reserved", with(14, &[1]));
    assert!(m.contains("reserved"), "{m}");
    let m = expect_parse_error("length", with(16, &1u64.to_le_bytes()));
    assert!(m.contains("header says 1"), "{m}");
    let m = expect_parse_error("huge length", with(16, &u64::MAX.to_le_bytes()));
    assert!(m.contains("header says"), "{m}");
    let m = expect_parse_error("short", good[..10].to_vec());
    assert!(m.contains("truncated"), "{m}");
}

#[test]
fn foreign_files_are_errors() {
    let (_, p) = mdp_policy(project("machine.spudd"), &MdpOptions::default());
    let ron = p.to_ron();
    let m = expect_parse_error("empty", vec![]);
    assert!(!m.is_empty());
    let m = expect_parse_error("png", b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR".to_vec());
    assert!(m.contains("not UTF-8"), "{m}");
    let m = expect_parse_error("bare zstd", zstd::encode_all(ron.as_bytes(), 3).unwrap());
    assert!(m.contains("zstd"), "{m}");
    let m = expect_parse_error("magic then text", [&MAGIC[..], ron.as_bytes()].concat());
    assert!(!m.is_empty());
    expect_parse_error("json", br#"{"format": "sperseus-policy"}"#.to_vec());
    expect_parse_error("magic only", MAGIC.to_vec());
    expect_parse_error("magic prefix", MAGIC[..3].to_vec());
    // The binary form of another policy's header with this one's payload is
    // still checked: a body that points past the table.
    let mut q = p.clone();
    let PolicyBody::Mdp { steps } = &mut q.body else {
        unreachable!()
    };
    steps[0].policy = 99;
    let m = expect_parse_error("bad step", q.to_binary(Compression::Zstd));
    assert!(m.contains("diagram 99"), "{m}");
}

/// `write` picks the format by extension, `read` by content.
#[test]
fn formats_by_extension_and_content() {
    let (_, p) = mdp_policy(project("machine.spudd"), &MdpOptions::default());
    let dir = temp_dir("formats");
    for (name, format) in [
        ("a.ron", Format::Ron),
        ("a.RON", Format::Ron),
        ("a.bin", Format::Bin),
        ("a.zst", Format::Zst),
        ("a.policy", Format::Zst),
        ("a", Format::Zst),
    ] {
        let path = dir.join(name);
        p.write(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes, p.to_bytes(format), "{name}");
        assert_eq!(PolicyFile::read(&path).unwrap(), p, "{name}");
        // Named against its content: still read by content.
        let other = dir.join("wrong.ron");
        p.write_as(&other, format).unwrap();
        assert_eq!(PolicyFile::read(&other).unwrap(), p, "{name}");
    }
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        7,
        "no temporary files left"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Fuzzing regression (the first find of the `policy` target): a binary file
/// may hold a NaN of any bit pattern in the solver information, which it
/// keeps exactly; RON writes every NaN alike, and RON -> binary -> RON stays
/// exact.
#[test]
fn nan_in_the_solver_information() {
    let (_, mut p) = mdp_policy(project("machine.spudd"), &MdpOptions::default());
    p.solver.bellman_error = Some(f64::from_bits(0xffff_ffff_ffff_fffe));
    p.solver.error_bound = Some(f64::NAN);
    let bin = p.to_bytes(Format::Bin);
    let back = PolicyFile::from_bytes("nan", bin.clone()).unwrap();
    assert_eq!(
        back.solver.bellman_error.map(f64::to_bits),
        Some(0xffff_ffff_ffff_fffe)
    );
    assert_eq!(back.to_bytes(Format::Bin), bin);
    let ron = p.to_ron();
    let from_text = PolicyFile::from_ron("nan", &ron).unwrap();
    for format in [Format::Bin, Format::Zst] {
        let b = PolicyFile::from_bytes("nan", from_text.to_bytes(format)).unwrap();
        assert_eq!(b.to_ron(), ron);
    }
}

/// A NaN leaf is refused by both readers (no diagram can hold one).
#[test]
fn nan_leaves_are_refused() {
    let (_, p) = mdp_policy(project("machine.spudd"), &MdpOptions::default());
    let ron = p.to_ron();
    let leaf = "Leaf(0.0)";
    assert!(ron.contains(leaf), "{ron}");
    let bad = ron.replacen(leaf, "Leaf(NaN)", 1);
    match PolicyFile::from_ron("nan", &bad) {
        Err(PolicyError::Parse { message, .. }) => assert!(message.contains("NaN"), "{message}"),
        other => panic!("{other:?}"),
    }
}

/// What the `policy` fuzz target checks of an input (see
/// `fuzz/fuzz_targets/policy.rs`): no panic; an accepted file summarises,
/// re-encodes to the same bytes, and its RON text goes through both binary
/// forms unchanged. Returns whether the input was accepted.
fn fuzz_property(data: &[u8]) -> bool {
    let Ok(p) = PolicyFile::from_bytes("fuzz.policy", data.to_vec()) else {
        return false;
    };
    let _ = sperseus::policy::show(&p);
    let bin = p.to_bytes(Format::Bin);
    let again = PolicyFile::from_bytes("again", bin.clone()).unwrap();
    assert_eq!(again.to_bytes(Format::Bin), bin);
    let ron = p.to_ron();
    let back = PolicyFile::from_bytes("ron", ron.clone().into_bytes()).unwrap();
    assert_eq!(back.to_ron(), ron);
    for f in [Format::Bin, Format::Zst] {
        let b = PolicyFile::from_bytes("via", back.to_bytes(f)).unwrap();
        assert_eq!(b.to_ron(), ron);
    }
    true
}

/// The inputs the fuzz target found (`tests/fuzz_regressions/policy-*`):
/// a NaN of another bit pattern in the solver information (accepted; RON
/// writes every NaN alike, which the target first took for a difference), and
/// a header claiming a payload of 2^64 - 1 bytes, whose repeated steps were
/// then given a budget computed with an overflowing sum (a panic in debug
/// builds; now the claim is checked against the bytes read first).
#[test]
fn fuzz_regressions() {
    let dir = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fuzz_regressions"
    ));
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("policy-")
        })
        .collect();
    files.sort();
    assert!(files.len() >= 2);
    for f in files {
        let data = std::fs::read(&f).unwrap();
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        let accepted = std::panic::catch_unwind(|| fuzz_property(&data))
            .unwrap_or_else(|_| panic!("{name}: panicked"));
        assert_eq!(accepted, name.contains("nan"), "{name}");
        if !accepted {
            let m = expect_parse_error(&name, data);
            assert!(m.contains("header says"), "{name}: {m}");
        }
    }
}
