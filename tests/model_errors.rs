//! Semantic errors found when a parsed model is compiled to diagrams (src/model/compile.rs):
//! unnormalised CPTs and observation functions, all-zero rows under `unnormalized`, cyclic synchronic
//! arcs, an initial belief of total 0, negative computed probabilities, recursive diagrams; and the
//! exit code and caret line of `sperseus info` on a bad file. Rendered diagnostics are snapshotted
//! (`tests/snapshots/model_errors__*.snap`).

use sperseus::format::{Diagnostic, ErrorKind, Severity};
use sperseus::Model;

/// Loads `text` as `test.sp` and returns the error (panics if it loads).
fn error_of(text: &str) -> Diagnostic {
    match Model::from_bytes("test.sp", text.as_bytes()) {
        Ok(_) => panic!("expected an error, but the model loaded:\n{text}"),
        Err(d) => {
            assert_eq!(d.severity, Severity::Error);
            assert_eq!(&*d.file, "test.sp");
            assert!(d.line >= 1 && d.column >= 1);
            d
        }
    }
}

/// The line of `text` (1-based) holding the first occurrence of `needle`.
fn line_of(text: &str, needle: &str) -> u32 {
    let at = text
        .find(needle)
        .unwrap_or_else(|| panic!("`{needle}` not in the text"));
    text[..at].matches('\n').count() as u32 + 1
}

/// The caret line of a rendering (the last line made of `|`, spaces and `^`).
fn has_caret_line(rendered: &str) -> bool {
    rendered.lines().any(|l| {
        let t = l.trim_start();
        t.starts_with('|') && t.contains('^')
    })
}

const MDP_TAIL: &str = "reward (a (yes (1.0)) (no (0.0)))\ndiscount 0.9\n";

#[test]
fn cpt_not_summing_to_one() {
    let text = format!(
        "(variables (a yes no) (b yes no))
action go
  a (a (yes (a' (yes (0.9)) (no (0.1))))
       (no  (a' (yes (0.25)) (no (0.5)))))
  b (SAMEb)
endaction
{MDP_TAIL}"
    );
    let d = error_of(&text);
    assert_eq!(d.kind, ErrorKind::NotNormalized);
    assert_eq!(d.line, line_of(&text, "a (a (yes"));
    let m = &*d.message;
    assert!(m.contains("`go`"), "names the action: {m}");
    assert!(m.contains("`a`"), "names the variable: {m}");
    assert!(m.contains("a=no"), "names the offending assignment: {m}");
    assert!(m.contains("sums to 0.75 "), "gives the sum: {m}");
    assert!(!m.contains("a=yes"), "a=yes sums to 1: {m}");
    insta::assert_snapshot!(d.render());
}

#[test]
fn cpt_summing_to_one_within_tolerance_loads() {
    // 1e-7 off: within format.md's 1e-6.
    let text = format!(
        "(variables (a yes no))
action go
  a (a' (yes (0.3)) (no (0.7000001)))
endaction
{MDP_TAIL}"
    );
    Model::from_bytes("test.sp", text.as_bytes()).unwrap_or_else(|d| panic!("{}", d.render()));
    // 1e-5 off: outside.
    let d = error_of(&text.replace("0.7000001", "0.70001"));
    assert_eq!(d.kind, ErrorKind::NotNormalized);
}

#[test]
fn cpt_over_one_mentions_the_large_probability() {
    let text = format!(
        "(variables (a yes no))
action go
  a (a' (yes (1.5)) (no (0.25)))
endaction
{MDP_TAIL}"
    );
    let d = error_of(&text);
    assert_eq!(d.kind, ErrorKind::NotNormalized);
    assert!(d.message.contains("1.75"), "{}", d.message);
    assert!(d.message.contains("1.5 > 1"), "{}", d.message);
    insta::assert_snapshot!(d.render());
}

#[test]
fn observation_function_not_summing_to_one() {
    let text = "(variables (s left right))
(observations (o hearLeft hearRight))
action listen
  s (SAMEs)
  observe
    o (s' (left (o' (hearLeft (0.85)) (hearRight (0.15))))
          (right (o' (hearLeft (0.15)) (hearRight (0.75)))))
  endobserve
endaction
reward (0)
discount 0.95
";
    let d = error_of(text);
    assert_eq!(d.kind, ErrorKind::NotNormalized);
    assert_eq!(d.line, line_of(text, "o (s' (left"));
    let m = &*d.message;
    assert!(m.contains("observation function"), "{m}");
    assert!(m.contains("`o`") && m.contains("`listen`"), "{m}");
    assert!(m.contains("s'=right"), "{m}");
    assert!(m.contains("0.9"), "{m}");
    insta::assert_snapshot!(d.render());
}

#[test]
fn unnormalized_cpt_with_an_all_zero_row_loads_with_a_warning() {
    let text = format!(
        "(variables (a yes no) (b yes no))
unnormalized
action go
  a (a (yes (a' (yes (2.0)) (no (1.0))))
       (no  (0.0)))
  b (b (yes (b' (yes (3.0)) (no (1.0)))) (no (b' (yes (0.0)) (no (5.0)))))
endaction
{MDP_TAIL}"
    );
    let mut m =
        Model::from_bytes("test.sp", text.as_bytes()).unwrap_or_else(|d| panic!("{}", d.render()));
    assert_eq!(m.warnings.len(), 1, "{:?}", m.warnings);
    let w = &m.warnings[0];
    assert_eq!(w.severity, Severity::Warning);
    assert_eq!(w.kind, ErrorKind::NotNormalized);
    assert_eq!(w.line, line_of(&text, "a (a (yes"));
    assert!(w.message.contains("a=no"), "{}", w.message);
    assert!(w.message.contains("`go`"), "{}", w.message);
    insta::assert_snapshot!(w.render());

    // The zero row became uniform, the others were divided by their sums.
    // Manager order: a, a', b, b'.
    let cpt_a = m.actions[0].cpts[0];
    let cpt_b = m.actions[0].cpts[1];
    let p = |m: &mut Model, f, asg: [usize; 4]| m.mgr.eval(f, &asg).unwrap();
    let close = |x: f64, y: f64| (x - y).abs() < 1e-12;
    assert!(close(p(&mut m, cpt_a, [0, 0, 0, 0]), 2.0 / 3.0));
    assert!(close(p(&mut m, cpt_a, [0, 1, 0, 0]), 1.0 / 3.0));
    assert!(close(p(&mut m, cpt_a, [1, 0, 0, 0]), 0.5));
    assert!(close(p(&mut m, cpt_a, [1, 1, 0, 0]), 0.5));
    assert!(close(p(&mut m, cpt_b, [0, 0, 0, 0]), 0.75));
    assert!(close(p(&mut m, cpt_b, [0, 0, 1, 1]), 1.0));
    assert!(close(p(&mut m, cpt_b, [0, 0, 1, 0]), 0.0));
}

#[test]
fn cyclic_synchronic_arcs() {
    let text = format!(
        "(variables (a yes no) (b yes no))
action go
  a (b' (yes (a' (yes (1.0)) (no (0.0)))) (no (a' (yes (0.0)) (no (1.0)))))
  b (a' (yes (b' (yes (1.0)) (no (0.0)))) (no (b' (yes (0.0)) (no (1.0)))))
endaction
{MDP_TAIL}"
    );
    let d = error_of(&text);
    assert_eq!(d.kind, ErrorKind::Semantic);
    assert!(d.message.contains("`go`"), "{}", d.message);
    assert!(
        d.message.contains("`a`") && d.message.contains("`b`"),
        "{}",
        d.message
    );
    assert!(d.label.contains("cycle"), "{}", d.label);
    insta::assert_snapshot!(d.render());
}

#[test]
fn acyclic_synchronic_arcs_load() {
    // b' depends on a' (SPUDD coffee3 style): fine.
    let text = format!(
        "(variables (a yes no) (b yes no))
action go
  a (a' (yes (0.5)) (no (0.5)))
  b (a' (yes (b' (yes (1.0)) (no (0.0)))) (no (b' (yes (0.0)) (no (1.0)))))
endaction
{MDP_TAIL}"
    );
    Model::from_bytes("test.sp", text.as_bytes()).unwrap_or_else(|d| panic!("{}", d.render()));
}

#[test]
fn longer_synchronic_cycle() {
    // a' <- b', b' <- c', c' <- a'.
    let cpt = |me: &str, parent: &str| {
        format!(
            "  {me} ({parent}' (yes ({me}' (yes (1.0)) (no (0.0)))) (no ({me}' (yes (0.0)) (no (1.0)))))\n"
        )
    };
    let text = format!(
        "(variables (a yes no) (b yes no) (c yes no))\naction go\n{}{}{}endaction\n{MDP_TAIL}",
        cpt("a", "b"),
        cpt("b", "c"),
        cpt("c", "a")
    );
    let d = error_of(&text);
    assert_eq!(d.kind, ErrorKind::Semantic);
    assert!(d.label.contains("cycle"), "{}", d.label);
}

#[test]
fn initial_belief_summing_to_zero() {
    let text = format!(
        "(variables (a yes no))
init (a (yes (0.0)) (no (0.0)))
action go
  a (SAMEa)
endaction
{MDP_TAIL}"
    );
    let d = error_of(&text);
    assert_eq!(d.kind, ErrorKind::NotNormalized);
    assert_eq!(d.line, line_of(&text, "init"));
    assert!(d.message.contains("initial belief"), "{}", d.message);
    assert!(d.message.contains("sums to 0"), "{}", d.message);
    insta::assert_snapshot!(d.render());
}

#[test]
fn negative_computed_probability() {
    // Each leaf is a sum, so the parser's check of negative constants does not see it; the
    // distribution sums to 1 but has -0.5 at a'=no.
    let text = format!(
        "(variables (a yes no))
action go
  a (a' (yes [+ (1.0) (0.5)]) (no [+ (0.5) (-1.0)]))
endaction
{MDP_TAIL}"
    );
    let d = error_of(&text);
    assert_eq!(d.kind, ErrorKind::NegativeProbability);
    assert!(d.message.contains("-0.5"), "{}", d.message);
    assert!(d.message.contains("a'=no"), "{}", d.message);
    assert!(d.message.contains("`go`"), "{}", d.message);
    insta::assert_snapshot!(d.render());
}

#[test]
fn negative_computed_observation_probability() {
    let text = "(variables (s left right))
(observations (o l r))
action listen
  s (SAMEs)
  observe o (o' (l [- (0.5) (1.0)]) (r (1.5))) endobserve
endaction
reward (0)
discount 0.95
";
    let d = error_of(text);
    assert_eq!(d.kind, ErrorKind::NegativeProbability);
    assert!(d.message.contains("observation function"), "{}", d.message);
    insta::assert_snapshot!(d.render());
}

#[test]
fn recursive_dd_reference() {
    // A dd may refer only to diagrams defined before it, so the parser rejects self-reference
    // before the compiler's own recursion check is reached.
    let text = format!(
        "(variables (a yes no))
dd loop (a (yes (loop)) (no (0.5))) enddd
action go
  a (SAMEa)
endaction
{MDP_TAIL}"
    );
    let d = error_of(&text);
    assert_eq!(d.kind, ErrorKind::UnknownDd);
    assert_eq!(d.line, 2);
    assert!(d.message.contains("loop"), "{}", d.message);
    insta::assert_snapshot!(d.render());
}

#[test]
fn mutually_recursive_dd_references() {
    let text = format!(
        "(variables (a yes no))
dd x (a (yes (y)) (no (0.5))) enddd
dd y (a (yes (x)) (no (0.5))) enddd
action go
  a (SAMEa)
endaction
{MDP_TAIL}"
    );
    let d = error_of(&text);
    assert_eq!(d.kind, ErrorKind::UnknownDd);
    assert_eq!(d.line, 2);
}

/// A unique temporary file, removed on drop.
struct TempFile(std::path::PathBuf);

impl TempFile {
    fn new(tag: &str, text: &str) -> TempFile {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        let p = std::env::temp_dir().join(format!(
            "sperseus-model-errors-{}-{tag}-{nanos}.sp",
            std::process::id()
        ));
        std::fs::write(&p, text).expect("write temp file");
        TempFile(p)
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn run_info(path: &std::path::Path, json: bool) -> std::process::Output {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_sperseus"));
    cmd.arg("info").arg(path);
    if json {
        cmd.arg("--json");
    }
    cmd.output().expect("run sperseus")
}

#[test]
fn cli_info_on_a_bad_file_exits_2_with_a_caret_line() {
    let text = format!(
        "(variables (a yes no))
action go
  a (a' (yes (0.25)) (no (0.5)))
endaction
{MDP_TAIL}"
    );
    let f = TempFile::new("bad", &text);
    for json in [false, true] {
        let out = run_info(&f.0, json);
        assert_eq!(out.status.code(), Some(2), "json={json}: {out:?}");
        assert!(out.stdout.is_empty(), "json={json}: nothing on stdout");
        let err = String::from_utf8(out.stderr).unwrap();
        assert!(
            err.starts_with(
                "error: the CPT of `a` in action `go` sums to 0.75 over `a'` at every assignment"
            ),
            "{err}"
        );
        assert!(
            err.contains(&format!(" --> {}:3:5", f.0.display())),
            "{err}"
        );
        assert!(
            err.contains("3 |   a (a' (yes (0.25)) (no (0.5)))"),
            "{err}"
        );
        assert!(has_caret_line(&err), "{err}");
        assert!(err.ends_with('\n'));
    }
}

#[test]
fn cli_info_on_a_missing_file_exits_2() {
    let p = std::env::temp_dir().join(format!(
        "sperseus-model-errors-{}-does-not-exist.sp",
        std::process::id()
    ));
    let out = run_info(&p, false);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("cannot read file"), "{err}");
}

#[test]
fn cli_info_on_a_good_file_exits_0_and_prints_warnings_and_json() {
    let text = format!(
        "(variables (a yes no))
unnormalized
action go
  a (a (yes (a' (yes (2.0)) (no (1.0)))) (no (0.0)))
endaction
{MDP_TAIL}"
    );
    let f = TempFile::new("good", &text);
    let out = run_info(&f.0, false);
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.starts_with("warning: "), "{err}");
    assert!(has_caret_line(&err), "{err}");
    let text_out = String::from_utf8(out.stdout).unwrap();
    assert!(text_out.contains("(MDP)"), "{text_out}");
    assert!(text_out.contains("warnings: 1"), "{text_out}");

    let out = run_info(&f.0, true);
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    assert!(out.stderr.is_empty(), "--json prints no warnings on stderr");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(v["kind"], "MDP");
    assert_eq!(v["states"], 2);
    assert_eq!(v["warnings"].as_array().unwrap().len(), 1);
}

#[test]
fn cpt_depending_on_an_observation_variable() {
    let text = "(variables (s l r))\n(observations (o y n))\naction a\n  s (o' (y (s' (l (1.0)) (r (0.0)))) (n (s' (l (0.0)) (r (1.0)))))\n  observe o (o' (y (0.5)) (n (0.5))) endobserve\nendaction\nreward (0)\ndiscount 0.9\n";
    let d = error_of(text);
    assert_eq!(d.kind, ErrorKind::Semantic);
    assert_eq!(d.line, line_of(text, "s (o'"));
    assert!(
        d.message.contains("observation variable `o`"),
        "{}",
        d.message
    );
    insta::assert_snapshot!(d.render());
}

#[test]
fn observation_functions_depending_on_each_other() {
    let text = "(variables (s l r))\n(observations (o1 y n) (o2 y n))\naction a\n  s (s' (l (0.5)) (r (0.5)))\n  observe\n    o1 (o2' (y (o1' (y (1.0)) (n (0.0)))) (n (o1' (y (0.0)) (n (1.0)))))\n    o2 (o1' (y (o2' (y (0.0)) (n (1.0)))) (n (o2' (y (1.0)) (n (0.0)))))\n  endobserve\nendaction\nreward (0)\ndiscount 0.9\n";
    let d = error_of(text);
    assert_eq!(d.kind, ErrorKind::Semantic);
    assert!(d.message.contains("depend on each other"), "{}", d.message);
    insta::assert_snapshot!(d.render());
    // An acyclic dependency (o2 depends on o1 only) is a valid joint observation model.
    let ok = text.replace(
        "o1 (o2' (y (o1' (y (1.0)) (n (0.0)))) (n (o1' (y (0.0)) (n (1.0)))))",
        "o1 (o1' (y (0.5)) (n (0.5)))",
    );
    assert!(Model::from_bytes("test.sp", ok.as_bytes()).is_ok());
}
