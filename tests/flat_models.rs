//! The flat and XML formats on the real files of `../shared/flat-models` (Cassandra's `.pomdp`
//! examples, SARSOP's `.pomdp` and POMDPX examples; see its MANIFEST.md): every file loads (or, for
//! the malformed ones, is rejected with a positioned error), with insta snapshots of what `info
//! --json` reports; converting to the Symbolic Perseus dialect and to `.pomdp` and loading back
//! gives the same model (every transition, observation, reward and initial probability within
//! 1e-12); and `sperseus solve` with default options reaches the published exact values.
//!
//! Snapshots live in `tests/snapshots/flat/`. Regenerate with
//! `INSTA_UPDATE=always cargo test --release --test flat_models`.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use sperseus::format::ErrorKind;
use sperseus::info::Info;
use sperseus::model::export::{flatten, to_pomdp, to_sp, Flat};
use sperseus::Model;

const BIN: &str = env!("CARGO_BIN_EXE_sperseus");

/// The malformed files: SARSOP answers each with "line 3: Syntax error" (it rejects `values:
/// rewards`); pomdp-solve, like sperseus, with the missing discount.
const REJECTED: &[&str] = &[
    "cassandra/ejs4.POMDP",
    "cassandra/ejs5.POMDP",
    "cassandra/ejs6.POMDP",
    "cassandra/ejs7.POMDP",
];

fn files(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut dirs = vec![root.to_path_buf()];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).expect("readable folder").flatten() {
            let p = e.path();
            if p.is_dir() {
                dirs.push(p);
            } else {
                let ext = p
                    .extension()
                    .map(|x| x.to_string_lossy().to_ascii_lowercase());
                if matches!(ext.as_deref(), Some("pomdp" | "pomdpx")) {
                    out.push(p);
                }
            }
        }
    }
    out.sort();
    out
}

fn rel(root: &Path, p: &Path) -> String {
    p.strip_prefix(root)
        .expect("under the root")
        .to_string_lossy()
        .replace('\\', "/")
}

fn settings() -> insta::Settings {
    let mut s = insta::Settings::clone_current();
    s.set_snapshot_path("snapshots/flat");
    s.set_prepend_module_to_snapshot(false);
    s
}

#[test]
fn every_flat_file_loads_with_info_snapshots() {
    let Some(root) = common::flat_models() else {
        return;
    };
    let all = files(&root);
    assert!(all.len() >= 22, "only {} flat files", all.len());
    let settings = settings();
    let mut rejected = Vec::new();
    for p in &all {
        let r = rel(&root, p);
        let abs = p.display().to_string();
        let t0 = Instant::now();
        match Model::load(p) {
            Ok(mut m) => {
                let info = Info::of(&mut m).expect("info");
                assert!(info.kind == "POMDP", "{r}: kind {}", info.kind);
                assert!(info.discount > 0.0 && info.discount <= 1.0);
                let mut v = serde_json::to_value(&info).expect("json");
                v["file"] = serde_json::Value::String(r.clone());
                for w in v["warnings"].as_array_mut().expect("array") {
                    let s = w.as_str().expect("string").replace(&abs, &r);
                    *w = serde_json::Value::String(s);
                }
                println!("ok       {:>8.1} ms  {r}", t0.elapsed().as_secs_f64() * 1e3);
                let name = format!("info__{}", r.replace('/', "__"));
                settings.bind(|| insta::assert_json_snapshot!(name, v));
            }
            Err(d) => {
                assert!(d.is_error());
                assert!(d.line >= 1 && d.column >= 1, "{r}: no position");
                let text = d.render().replace(&abs, &r);
                assert!(text.contains(&format!(" --> {r}:{}:{}", d.line, d.column)));
                assert!(text.contains('^'), "{r}: no caret\n{text}");
                rejected.push(r.clone());
                let name = format!("error__{}", r.replace('/', "__"));
                settings.bind(|| insta::assert_snapshot!(name, text));
            }
        }
    }
    assert_eq!(rejected, REJECTED, "rejected files");
}

/// Facts of the files that the snapshots would not make obvious.
#[test]
fn flat_file_facts() {
    let Some(root) = common::flat_models() else {
        return;
    };
    let load = |r: &str| Model::load(&root.join(r)).unwrap_or_else(|d| panic!("{}", d.render()));
    // Costs are negated: ejs3 gives costs 4 and -4 for action 0.
    let m = load("cassandra/ejs3.POMDP");
    let r0 = m.actions[0].reward;
    let v: Vec<f64> = m.mgr.to_dense(r0, &[m.state_vars[0].var]).unwrap();
    assert_eq!(
        v,
        vec![-4.0, 4.0],
        "ejs3 rewards of action 0 (costs negated)"
    );
    // Discount 1 loads, with a warning that says what solve needs.
    for r in ["cassandra/concert.POMDP", "cassandra/ejs1.POMDP"] {
        let m = load(r);
        assert_eq!(m.discount, 1.0);
        assert_eq!(m.horizon, None);
        assert!(
            m.warnings
                .iter()
                .any(|w| w.kind == ErrorKind::UndiscountedWithoutHorizon),
            "{r}: no discount-1 warning"
        );
    }
    // ejs7's real defect (besides the missing discount): its O row sums to 1.1.
    let text = std::fs::read_to_string(root.join("cassandra/ejs7.POMDP")).unwrap();
    let fixed = format!(
        "discount: 0.95\n{}",
        text.replace("values: rewards", "values: reward")
    );
    let d = Model::from_bytes("ejs7-with-discount.pomdp", fixed.as_bytes())
        .err()
        .expect("ejs7 must be rejected");
    assert_eq!(d.kind, ErrorKind::NotNormalized, "{}", d.render());
    assert!(d.render().contains("sums to 1.1"), "{}", d.render());
    // POMDPX: RockSample keeps its 9 variables, the robot's position becomes an observation.
    let m = load("sarsop/pomdpx/RockSample_7_8.pomdpx");
    assert_eq!(m.state_vars.len(), 9);
    assert_eq!(m.state_count(), 50 * 256);
    assert_eq!(m.obs_vars.len(), 2);
    assert_eq!(m.obs_vars[1].name, "robot_1");
    assert_eq!(m.actions.len(), 13);
    // The same Tiger in both formats is the same model, up to the variables' names.
    let mut a = load("sarsop/pomdp/Tiger.pomdp");
    let mut b = load("sarsop/pomdpx/Tiger.pomdpx");
    let (fa, fb) = (flatten(&mut a).unwrap(), flatten(&mut b).unwrap());
    assert_same(&fa, &fb, "Tiger.pomdp vs Tiger.pomdpx");
}

/// Asserts two flattened models are equal within 1e-12.
pub fn assert_same(a: &Flat, b: &Flat, what: &str) {
    assert_eq!(a.states, b.states, "{what}: states");
    assert_eq!(a.actions, b.actions, "{what}: actions");
    assert_eq!(a.observations, b.observations, "{what}: observations");
    assert!((a.discount - b.discount).abs() <= 1e-12, "{what}: discount");
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-12;
    assert!(
        a.start.iter().zip(&b.start).all(|(x, y)| close(*x, *y)),
        "{what}: start"
    );
    let rows = |x: &[Vec<Vec<(u32, f64)>>], y: &[Vec<Vec<(u32, f64)>>], name: &str| {
        assert_eq!(x.len(), y.len(), "{what}: {name}");
        for (a, (ra, rb)) in x.iter().zip(y).enumerate() {
            for (s, (p, q)) in ra.iter().zip(rb).enumerate() {
                let mut dp = std::collections::BTreeMap::new();
                for &(j, v) in p {
                    dp.insert(j, v);
                }
                for &(j, v) in q {
                    let u = dp.remove(&j).unwrap_or(0.0);
                    assert!(close(u, v), "{what}: {name}[{a}][{s}][{j}] {u} vs {v}");
                }
                for (j, u) in dp {
                    assert!(close(u, 0.0), "{what}: {name}[{a}][{s}][{j}] {u} vs 0");
                }
            }
        }
    };
    rows(&a.transitions, &b.transitions, "T");
    rows(&a.observation_rows, &b.observation_rows, "O");
    for (x, y) in a.rewards.iter().zip(&b.rewards) {
        assert!(
            x.iter().zip(y).all(|(p, q)| close(*p, *q)),
            "{what}: rewards"
        );
    }
}

/// Asserts two models with the same variables, in the same order, have the same diagrams
/// (compared in one manager: the largest difference of any two leaves over every assignment
/// is at most 1e-12).
fn assert_same_diagrams(a: &mut Model, b: &mut Model, what: &str) {
    let names = |m: &Model| -> Vec<(String, Vec<String>)> {
        m.state_vars
            .iter()
            .map(|v| (v.name.clone(), v.values.clone()))
            .chain(
                m.obs_vars
                    .iter()
                    .map(|v| (v.name.clone(), v.values.clone())),
            )
            .collect()
    };
    assert_eq!(names(a), names(b), "{what}: variables");
    let acts = |m: &Model| m.actions.iter().map(|x| x.name.clone()).collect::<Vec<_>>();
    assert_eq!(acts(a), acts(b), "{what}: actions");
    assert_eq!(a.discount, b.discount, "{what}: discount");
    let roots = |m: &Model| {
        let mut r = vec![m.init];
        for x in &m.actions {
            r.extend_from_slice(&x.cpts);
            r.extend_from_slice(&x.obs);
            r.push(x.reward);
        }
        r
    };
    let (ra, rb) = (roots(a), roots(b));
    let table = a.mgr.export(&ra).unwrap();
    let moved = b.mgr.import(&table).unwrap();
    for (k, (x, y)) in moved.into_iter().zip(rb).enumerate() {
        let d = b.mgr.max_abs_difference(x, y).unwrap();
        assert!(d <= 1e-12, "{what}: diagram {k} differs by {d}");
    }
}

#[test]
fn convert_round_trips_on_every_flat_file() {
    let Some(root) = common::flat_models() else {
        return;
    };
    let mut same_fingerprint = 0;
    let mut checked = 0;
    for p in files(&root) {
        let r = rel(&root, &p);
        if REJECTED.contains(&r.as_str()) {
            continue;
        }
        let t0 = Instant::now();
        let mut m = Model::load(&p).unwrap_or_else(|d| panic!("{}", d.render()));
        if m.discount >= 1.0 {
            // The SP dialect needs a horizon with discount 1.
            m.horizon = Some(10);
        }
        let sp = to_sp(&mut m).unwrap_or_else(|e| panic!("{r}: {e}"));
        let mut back = Model::from_bytes(&format!("{r}.sp"), sp.as_bytes())
            .unwrap_or_else(|d| panic!("{r}: the SP text does not load:\n{}", d.render()));
        assert_eq!(back.horizon, m.horizon, "{r}: horizon");
        assert_same_diagrams(&mut m, &mut back, &format!("{r} -> sp"));
        if back.fingerprint == m.fingerprint {
            same_fingerprint += 1;
        }
        m.horizon = None;
        match to_pomdp(&mut m) {
            Ok(text) => {
                let flat = flatten(&mut m).expect("flatten");
                let mut back = Model::from_bytes(&format!("{r}.pomdp"), text.as_bytes())
                    .unwrap_or_else(|d| {
                        panic!("{r}: the .pomdp text does not load:\n{}", d.render())
                    });
                assert_same(
                    &flat,
                    &flatten(&mut back).unwrap(),
                    &format!("{r} -> pomdp"),
                );
                checked += 1;
            }
            Err(e) => {
                // Only RockSample_7_8 (12,800 states) is above the .pomdp writer's limit.
                assert!(r.ends_with("RockSample_7_8.pomdpx"), "{r}: {e}");
                assert!(e.to_string().contains("at most 8192"), "{e}");
            }
        }
        println!("{r}: round trips in {:.2?}", t0.elapsed());
    }
    assert!(checked >= 17, "{checked} .pomdp round trips");
    println!("{same_fingerprint} SP round trips kept the fingerprint");
    assert!(same_fingerprint >= 8, "{same_fingerprint}");
}

/// `sperseus solve model -o P --quiet --report R extra...`, and the report.
fn solve_report(model: &Path, extra: &[&str]) -> serde_json::Value {
    let dir = std::env::temp_dir().join(format!("sperseus-flat-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let stem = model.file_name().unwrap().to_string_lossy().to_string();
    let policy = dir.join(format!("{stem}.policy"));
    let report = dir.join(format!("{stem}.json"));
    let out = Command::new(BIN)
        .arg("solve")
        .arg(model)
        .arg("-o")
        .arg(&policy)
        .arg("--quiet")
        .arg("--report")
        .arg(&report)
        .args(extra)
        .output()
        .expect("run sperseus");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap()
}

fn solve_value(model: &Path, extra: &[&str]) -> (f64, f64) {
    let v = solve_report(model, extra);
    (
        v["initial_value"].as_f64().expect("initial_value"),
        v["seconds"].as_f64().expect("seconds"),
    )
}

/// The exact values of MANIFEST.md, with `sperseus solve`'s default options.
#[test]
fn exact_values_with_default_options() {
    let Some(root) = common::flat_models() else {
        return;
    };
    for (file, exact) in [
        ("cassandra/tiger.95.POMDP", 19.3714),
        ("cassandra/cheese.95.POMDP", 3.4862),
        ("cassandra/parr95.95.POMDP", 7.2010),
        ("cassandra/shuttle.95.POMDP", 32.8897),
        ("cassandra/1d.POMDP", 1.2603),
        ("sarsop/pomdp/Tiger.pomdp", 19.3714),
        ("sarsop/pomdpx/Tiger.pomdpx", 19.3714),
    ] {
        let (v, secs) = solve_value(&root.join(file), &[]);
        println!("{file}: V(b0) = {v} in {secs:.2} s (exact {exact})");
        assert!(
            (v - exact).abs() <= 0.005 * exact.abs(),
            "{file}: V(b0) {v}, expected {exact} within 0.5%"
        );
        // A lower bound of a maximising solver: never (noticeably) above the optimum.
        assert!(v <= exact + 1e-3 * exact.abs(), "{file}: {v} above {exact}");
    }
}

/// Discount 1 without a horizon: `solve` says what to do; with `--horizon` it solves.
#[test]
fn discount_one_needs_a_horizon() {
    let Some(root) = common::flat_models() else {
        return;
    };
    let concert = root.join("cassandra/concert.POMDP");
    let dir = std::env::temp_dir().join(format!("sperseus-flat-d1-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = Command::new(BIN)
        .arg("solve")
        .arg(&concert)
        .arg("-o")
        .arg(dir.join("c.policy"))
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--horizon"), "{err}");
    // Concert's best is to do nothing (reward 0; every other action costs): V = 0 at any horizon.
    let (v, _) = solve_value(&concert, &["--horizon", "5"]);
    assert!(v.abs() < 1e-9, "concert V(b0) {v}");
    // ejs1 with horizon 1: the best immediate reward at the uniform start.
    let (v, _) = solve_value(&root.join("cassandra/ejs1.POMDP"), &["--horizon", "1"]);
    // Manufacture: (1 + 0.5 + 0.25)/3 after the transition's mixing; computed independently:
    let m = Model::load(&root.join("cassandra/ejs1.POMDP")).unwrap();
    let mut m = m;
    let best = (0..m.actions.len())
        .map(|a| {
            let r = m.actions[a].reward;
            let init = m.init;
            let pr = m.mgr.times(r, init).unwrap();
            let t = m.mgr.sum_out(pr, &[m.state_vars[0].var]).unwrap();
            m.mgr.constant_value(t).unwrap().unwrap()
        })
        .fold(f64::NEG_INFINITY, f64::max);
    assert!((v - best).abs() < 1e-9, "ejs1 horizon 1: {v} vs {best}");
}

/// TagAvoid (870 states, 870 joint observations in POMDPX) is too large for dense flat tables
/// (870^3 entries per action) but sparse (about 2 successor-observation pairs per state and
/// action): it gets the sawtooth bound over FIB corners and bound-guided trials, which add
/// belief points beyond the random walks' 100 (as many as `--trials` allows). The bound holds SARSOP's lower bound (-5.959
/// after 60 s, MANIFEST.md) and the solve's own value.
#[test]
fn sparse_large_flat_model_gets_a_sawtooth_bound_and_trials() {
    let Some(root) = common::flat_models() else {
        return;
    };
    let model = root.join("sarsop/pomdpx/TagAvoid.pomdpx");
    let solve = |extra: &[&str]| {
        let mut args = vec!["--rounds", "1", "--iterations", "3"];
        args.extend_from_slice(extra);
        solve_report(&model, &args)
    };
    // `--trials 0`: the random walks' points only.
    let none = solve(&["--trials", "0"]);
    assert!(none["belief_points"].as_u64().unwrap() <= 100, "{none}");
    let v = solve(&[]);
    let kind = v["upper_bound_kind"].as_str().expect("an upper bound");
    assert!(kind == "sawtooth" || kind == "fib", "{kind}");
    let upper = v["upper_bound"].as_f64().unwrap();
    let lower = v["initial_value"].as_f64().unwrap();
    println!("TagAvoid.pomdpx: V(b0) {lower}, {kind} bound {upper}");
    assert!(upper >= -5.959 && upper >= lower, "{upper} {lower}");
    let points = v["belief_points"].as_u64().unwrap();
    assert!(points > 100, "only the random walks' points: {points}");
    // `--trials N` sets how many trials may add (a quarter of the 100 beliefs by default).
    let more = solve(&["--trials", "60"]);
    let more_points = more["belief_points"].as_u64().unwrap();
    assert!(
        more_points > points && more_points <= 160,
        "{points} {more_points}"
    );
}

/// Table backups (`--strategy-search tables`, and auto on a sparse `.pomdp`
/// model such as TagAvoid's) find the strategies and vectors of the predictive
/// tree on a one-variable model, keep V(b0) a lower bound below the upper
/// bound on a factored one, and are refused where there are no flat tables.
#[test]
fn table_backups_match_predictive_trees_and_keep_the_bounds() {
    let Some(root) = common::flat_models() else {
        return;
    };
    let short = ["--rounds", "1", "--iterations", "3"];
    fn with<'a>(short: &[&'a str], extra: &[&'a str]) -> Vec<&'a str> {
        let mut args = short.to_vec();
        args.extend_from_slice(extra);
        args
    }
    let flat = root.join("sarsop/pomdp/TagAvoid.pomdp");
    let auto = solve_report(&flat, &short);
    let tree = solve_report(&flat, &with(&short, &["--strategy-search", "predictive"]));
    let (a, p) = (
        auto["initial_value"].as_f64().unwrap(),
        tree["initial_value"].as_f64().unwrap(),
    );
    println!("TagAvoid.pomdp, 3 iterations: tables {a}, predictive {p}");
    assert!((a - p).abs() <= 1e-9 * p.abs().max(1.0), "{a} vs {p}");
    assert_eq!(auto["vectors"], tree["vectors"]);
    let factored = root.join("sarsop/pomdpx/TagAvoid.pomdpx");
    let v = solve_report(&factored, &with(&short, &["--strategy-search", "tables"]));
    let (lower, upper) = (
        v["initial_value"].as_f64().unwrap(),
        v["upper_bound"].as_f64().unwrap(),
    );
    println!("TagAvoid.pomdpx, 3 iterations with tables: V(b0) {lower}, upper {upper}");
    assert!(lower <= upper && upper >= -5.959, "{lower} {upper}");
    assert!(lower > -20.0, "no better than the worst constant: {lower}");
    let dir = std::env::temp_dir().join(format!("sperseus-flat-tables-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = Command::new(BIN)
        .arg("solve")
        .arg(root.join("cassandra/tiger.95.POMDP"))
        .args(["-o", dir.join("t.policy").to_str().unwrap(), "--quiet"])
        .args(["--horizon", "5", "--strategy-search", "tables"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--strategy-search tables needs"), "{err}");
}
