//! The TERESA telepresence robot (`spudd_models/teresa.sp`, issue 16): its
//! CC-Perseus policy, the hold after unperceived events, the comparison of
//! `examples/teresa.rs` with margins, and `run --json` driving the policy.
//!
//! Both policies (with and without the constraints) are solved once per test
//! binary, with default options (about 10 s and 4 s in release builds).

use std::io::Write;
use std::process::{Command, Stdio};
use std::sync::OnceLock;

use sperseus::policy::PolicyFile;
use sperseus::run::simulate::{mean_ci, SimOptions};
use sperseus::run::Controller;
use sperseus::Model;

mod common;

#[path = "../examples/teresa.rs"]
#[allow(dead_code)]
mod teresa;

const BIN: &str = env!("CARGO_BIN_EXE_sperseus");

/// The CC-Perseus policy and the one solved without the constraints.
struct Policies {
    cc: PolicyFile,
    uc: PolicyFile,
}

fn policies() -> &'static Policies {
    static P: OnceLock<Policies> = OnceLock::new();
    P.get_or_init(|| {
        let (cc, _, _) = teresa::solve(teresa::DEFAULT_MODEL, false).unwrap();
        let (uc, _, _) = teresa::solve(teresa::DEFAULT_MODEL, true).unwrap();
        Policies { cc, uc }
    })
}

fn model() -> Model {
    Model::load(teresa::DEFAULT_MODEL.as_ref()).unwrap_or_else(|d| panic!("{}", d.render()))
}

/// FNV-1a, 64 bits: a digest of the policy text for the snapshot.
fn fnv(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The policy's summary, its action at every known state and a digest of
/// its text: any change to the solve shows here.
#[test]
fn teresa_policy_snapshot() {
    let p = policies();
    let mut c = Controller::new(model(), &p.cc).unwrap();
    let n = teresa::Names::of(&model()).unwrap();
    let grid = teresa::policy_grid(&mut c, &n).unwrap();
    // The model's path differs with the checkout's directory; nothing else
    // may.
    let relative = |s: String| s.replace(teresa::DEFAULT_MODEL, "spudd_models/teresa.sp");
    let text = format!(
        "{}\naction at each known state:\n{grid}\nRON digest {:016x}\n",
        relative(sperseus::policy::show(&p.cc)),
        fnv(relative(p.cc.to_ron()).as_bytes())
    );
    insta::assert_snapshot!("teresa_policy", text);
}

/// In every simulated step, the action after an unperceived event (`o_f`)
/// is the previous action, and the controller reports it as held.
#[test]
fn the_action_is_held_after_every_unperceived_event() {
    let mut c = Controller::new(model(), &policies().cc).unwrap();
    let opts = SimOptions {
        episodes: 30,
        steps: 100,
        seed: 7,
    };
    let unperceived = common::assert_held_after_unperceived(&mut c, &opts);
    assert!(unperceived > 200, "only {unperceived} unperceived events");
}

/// The comparison of the README (fewer episodes): with injected false
/// positives, CC-Perseus has a lower social cost than the unconstrained
/// policy run under the constraints, and fewer false-positive turn-aways
/// than the reactive controller; both by more than the two 95% confidence
/// half-widths.
#[test]
fn cc_perseus_beats_the_unconstrained_policy_and_the_reactive_controller() {
    let p = policies();
    let mut world = model();
    let n = teresa::Names::of(&world).unwrap();
    let mut agents = teresa::agents(teresa::DEFAULT_MODEL, &p.cc, &p.uc).unwrap();
    let run = teresa::Run {
        episodes: 100,
        steps: 100,
        seed: 1,
        fp_rate: 0.1,
        trace: None,
    };
    let stats: Vec<teresa::Stats> = agents
        .iter_mut()
        .map(|(_, a)| teresa::run_agent(&mut world, a, &n, run).unwrap())
        .collect();
    let (cc, uc, reactive) = (&stats[0], &stats[1], &stats[2]);
    let (cost_cc, _, h_cc) = mean_ci(&cc.cost);
    let (cost_uc, _, h_uc) = mean_ci(&uc.cost);
    println!("social cost: CC {cost_cc:.2} ± {h_cc:.2}, unconstrained {cost_uc:.2} ± {h_uc:.2}");
    assert!(
        cost_cc + h_cc < cost_uc - h_uc,
        "CC {cost_cc} ± {h_cc} vs unconstrained {cost_uc} ± {h_uc}"
    );
    let (away_cc, _, ha_cc) = mean_ci(&cc.turn_aways);
    let (away_r, _, ha_r) = mean_ci(&reactive.turn_aways);
    println!("FP turn-aways: CC {away_cc:.2} ± {ha_cc:.2}, reactive {away_r:.2} ± {ha_r:.2}");
    assert!(
        away_cc + ha_cc < away_r - ha_r,
        "CC {away_cc} ± {ha_cc} vs reactive {away_r} ± {ha_r}"
    );
    // The false positives were there to cause turn-aways.
    let (fp_r, _, _) = mean_ci(&reactive.false_positives);
    assert!(fp_r > 5.0, "{fp_r} perceived false positives per episode");
}

/// `run --json` drives the policy with events: a detection gives the next
/// decision, the false-negative symbol is refused (a robot never receives
/// it), and driving forward right after a detection in the personal zone is
/// refused.
#[test]
fn run_json_drives_the_teresa_policy() {
    let dir = std::env::temp_dir().join(format!("sperseus-teresa-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let policy = dir.join("teresa.policy");
    policies().cc.write(&policy).unwrap();
    let mut child = Command::new(BIN)
        .arg("run")
        .arg(teresa::DEFAULT_MODEL)
        .arg(&policy)
        .arg("--json")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let input = [
        r#"{"cmd":"reset"}"#,
        r#"{"cmd":"observe","observation":{"ob":"l30","od":"social"}}"#,
        r#"{"cmd":"observe","observation":{"ob":"fn","od":"fn"}}"#,
        r#"{"cmd":"observe","observation":{"ob":"ahead","od":"personal"}}"#,
        r#"{"cmd":"act","action":"forward"}"#,
        r#"{"cmd":"act","action":"backward"}"#,
        r#"{"cmd":"observe","observation":{"ob":"ahead","od":"social"}}"#,
    ];
    child
        .stdin
        .take()
        .unwrap()
        .write_all((input.join("\n") + "\n").as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 7, "{lines:?}");
    assert!(lines[0]["action"].is_string(), "{}", lines[0]);
    // Seen at 30 degrees to the left at the social distance: turn left.
    assert_eq!(lines[1]["action"], "turnLeft", "{}", lines[1]);
    let e = lines[2]["error"].as_str().unwrap();
    assert!(e.contains("unobservable online"), "{e}");
    assert!(lines[3]["action"].is_string(), "{}", lines[3]);
    assert_ne!(lines[3]["action"], "forward", "{}", lines[3]);
    let e = lines[4]["error"].as_str().unwrap();
    assert!(e.contains("not allowed"), "{e}");
    assert_eq!(lines[5]["ok"], true, "{}", lines[5]);
    assert!(lines[6]["action"].is_string(), "{}", lines[6]);
    let _ = std::fs::remove_dir_all(&dir);
}
