//! `sperseus run --json` driven as a child process.

mod common;

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use serde_json::{json, Value};
use sperseus::Model;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sperseus"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sperseus-run-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// Writes a POMDP policy with one vector per action equal to its reward.
fn reward_policy(model_path: &Path, out: &Path) {
    let model = Model::load(model_path).unwrap();
    common::reward_policy(&model).write(out).unwrap();
}

struct Session {
    child: Child,
    stdin: Option<ChildStdin>,
    stdout: BufReader<ChildStdout>,
}

impl Session {
    fn start(model: &Path, policy: &Path) -> Session {
        let mut child = bin()
            .arg("run")
            .arg(model)
            .arg(policy)
            .arg("--json")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let stdin = child.stdin.take();
        let stdout = BufReader::new(child.stdout.take().unwrap());
        Session {
            child,
            stdin,
            stdout,
        }
    }

    fn send(&mut self, line: &str) -> Value {
        let w = self.stdin.as_mut().unwrap();
        writeln!(w, "{line}").unwrap();
        w.flush().unwrap();
        let mut reply = String::new();
        self.stdout.read_line(&mut reply).unwrap();
        serde_json::from_str(&reply).unwrap_or_else(|e| panic!("bad reply {reply:?}: {e}"))
    }

    fn send_json(&mut self, v: Value) -> Value {
        self.send(&v.to_string())
    }

    fn error(&mut self, line: &str) -> String {
        let r = self.send(line);
        r["error"]
            .as_str()
            .unwrap_or_else(|| panic!("expected an error for {line}, got {r}"))
            .to_string()
    }

    fn finish(mut self) {
        drop(self.stdin.take());
        let mut rest = String::new();
        std::io::Read::read_to_string(&mut self.stdout, &mut rest).unwrap();
        assert_eq!(rest, "", "no output after EOF");
        let status = self.child.wait().unwrap();
        assert!(status.success(), "exit status {status}");
    }
}

fn is_decision(r: &Value) -> bool {
    r["action"].is_string() && r["ir"].is_object() && r["value"].is_number()
}

#[test]
fn mdp_protocol() {
    let model = common::project_model("machine.spudd");
    let pol = tmp("machine.policy");
    let o = bin()
        .arg("solve")
        .arg(&model)
        .arg("-o")
        .arg(&pol)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut s = Session::start(&model, &pol);
    // Bad lines before any episode.
    assert!(s
        .error(r#"{"cmd":"observe","state":{"wear":"new","oiled":"yes"}}"#)
        .contains("reset"));
    assert!(s.error("{not json").contains("malformed"));
    assert!(s.error(r#"{"cmd":"dance"}"#).contains("unknown command"));
    assert!(s.error(r#"[1,2]"#).contains("object"));
    // An uncertain start (uniform init): the action maximises E_b[Q].
    let r = s.send(r#"{"cmd":"reset"}"#);
    assert!(is_decision(&r), "{r}");
    // A known start.
    let r = s.send(r#"{"cmd":"reset","state":{"wear":"broken","oiled":"no"}}"#);
    assert_eq!(r["action"], "repair", "{r}");
    let v = r["value"].as_f64().unwrap();
    assert!(v > 10.0 && v < 17.0, "{r}");
    let b = s.send(r#"{"cmd":"belief"}"#);
    assert_eq!(b["marginals"]["wear"]["broken"], 1.0, "{b}");
    assert_eq!(b["marginals"]["oiled"]["no"], 1.0, "{b}");
    // repair makes the machine new: broken next is impossible.
    let e = s.error(r#"{"cmd":"observe","state":{"wear":"broken","oiled":"no"}}"#);
    assert!(e.contains("impossible"), "{e}");
    assert!(s
        .error(r#"{"cmd":"observe","state":{"wear":"shiny","oiled":"no"}}"#)
        .contains("unknown value"));
    assert!(s
        .error(r#"{"cmd":"observe","state":{"wear":"new"}}"#)
        .contains("missing"));
    assert!(s
        .error(r#"{"cmd":"observe","state":{"wear":"new","oiled":"no","x":"y"}}"#)
        .contains("unknown state variable"));
    assert!(s
        .error(r#"{"cmd":"observe","observation":{"wear":"new"}}"#)
        .contains("MDP"));
    let r = s.send(r#"{"cmd":"observe","state":{"wear":"new","oiled":"no"}}"#);
    assert!(is_decision(&r), "{r}");
    // Override the action, then observe its outcome.
    assert!(s
        .error(r#"{"cmd":"act","action":"fly"}"#)
        .contains("unknown action"));
    let r = s.send(r#"{"cmd":"act","action":"oil"}"#);
    assert_eq!(r, json!({"ok": true, "action": "oil", "ir": {}}));
    // oil makes it oiled: oiled=no is impossible now.
    assert!(s
        .error(r#"{"cmd":"observe","state":{"wear":"new","oiled":"no"}}"#)
        .contains("impossible"));
    let r = s.send(r#"{"cmd":"observe","state":{"wear":"new","oiled":"yes"}}"#);
    assert!(is_decision(&r), "{r}");
    s.finish();
}

#[test]
fn pomdp_protocol() {
    let model = common::project_model("tiger.sp");
    let pol = tmp("tiger-reward.policy");
    reward_policy(&model, &pol);
    let mut s = Session::start(&model, &pol);
    assert!(s
        .error(r#"{"cmd":"observe","observation":{"growl":"hearLeft"}}"#)
        .contains("reset"));
    assert!(s.error(r#"{"cmd":"belief"}"#).contains("reset"));
    assert!(s
        .error(r#"{"cmd":"act","action":"listen"}"#)
        .contains("reset"));
    let r = s.send_json(json!({"cmd": "reset"}));
    assert_eq!(r, json!({"action": "listen", "ir": {}, "value": -1.0}));
    let b = s.send(r#"{"cmd":"belief"}"#);
    assert_eq!(
        b,
        json!({"marginals": {"tiger": {"left": 0.5, "right": 0.5}}})
    );
    assert!(s
        .error(r#"{"cmd":"observe","observation":{"growl":"purr"}}"#)
        .contains("unknown value"));
    assert!(s
        .error(r#"{"cmd":"observe","observation":{"roar":"hearLeft"}}"#)
        .contains("unknown observation variable"));
    assert!(s.error(r#"{"cmd":"observe"}"#).contains("observation"));
    assert!(s.error("garbage").contains("malformed"));
    let r = s.send(r#"{"cmd":"observe","observation":{"growl":"hearLeft"}}"#);
    assert_eq!(r["action"], "listen");
    let b = s.send(r#"{"cmd":"belief"}"#);
    let p = b["marginals"]["tiger"]["left"].as_f64().unwrap();
    assert!((p - 0.85).abs() < 1e-12, "{b}");
    let r = s.send(r#"{"cmd":"observe","observation":{"growl":"hearLeft"}}"#);
    // P(left) = 0.9698: openRight is worth 10 * 0.97 - 100 * 0.03 > -1.
    assert_eq!(r["action"], "openRight", "{r}");
    let r = s.send(r#"{"cmd":"act","action":"openLeft"}"#);
    assert_eq!(r["ok"], true);
    assert_eq!(r["action"], "openLeft");
    // openLeft resets the tiger: the belief is uniform again.
    let r = s.send(r#"{"cmd":"observe","observation":{"growl":"hearRight"}}"#);
    assert_eq!(r["action"], "listen");
    let b = s.send(r#"{"cmd":"belief"}"#);
    assert_eq!(b["marginals"]["tiger"]["left"], 0.5, "{b}");
    s.finish();
}

const DETERMINISTIC: &str = "
(variables (s a b))
(observations (o x y))
init (s (a (1.0)) (b (0.0)))
action stay
  s (SAMEs)
  observe o (s' (a (o' (x (1.0)) (y (0.0)))) (b (o' (x (0.0)) (y (1.0))))) endobserve
endaction
reward (0)
discount 0.9
";

#[test]
fn impossible_observation_gets_an_error_reply() {
    let model = tmp("deterministic.sp");
    std::fs::write(&model, DETERMINISTIC).unwrap();
    let pol = tmp("deterministic.policy");
    reward_policy(&model, &pol);
    let mut s = Session::start(&model, &pol);
    let r = s.send(r#"{"cmd":"reset"}"#);
    assert_eq!(r["action"], "stay");
    let e = s.error(r#"{"cmd":"observe","observation":{"o":"y"}}"#);
    assert!(e.contains("impossible observation o=y"), "{e}");
    // The belief is unchanged and the loop goes on.
    let r = s.send(r#"{"cmd":"observe","observation":{"o":"x"}}"#);
    assert_eq!(r["action"], "stay");
    s.finish();
}

#[test]
fn text_prompt() {
    let model = common::project_model("tiger.sp");
    let pol = tmp("tiger-text.policy");
    reward_policy(&model, &pol);
    let mut child = bin()
        .arg("run")
        .arg(&model)
        .arg(&pol)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"observe growl=hearLeft\nreset\nbelief\nobserve growl=hearLeft\nobserve growl=meow\nbogus\nact openLeft\nhelp\nquit\nbelief\n")
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines[0].starts_with("error:"), "{text}");
    assert!(lines[1].contains("do listen"), "{text}");
    assert_eq!(lines[2], "tiger: left 0.500000, right 0.500000");
    assert!(lines[3].contains("step 1: do listen"), "{text}");
    assert!(
        lines[4].starts_with("error:") && lines[4].contains("meow"),
        "{text}"
    );
    assert!(lines[5].starts_with("error: unknown command"), "{text}");
    assert!(lines[6].contains("action set to openLeft"), "{text}");
    assert!(text.contains("commands:"));
    // Nothing after quit.
    assert!(!text.contains("left 0.85"));
}
