"""Policy files between Python and the CLI, and simulation."""

import json

import pytest

import sperseus

TIGER = "spudd_models/tiger.sp"


@pytest.fixture(scope="module")
def tiger():
    m = sperseus.load(TIGER)
    return m, sperseus.solve(m, iterations=50, seed=2)


def test_a_policy_saved_in_python_runs_in_the_cli_and_back(tiger, cli, cli_json, tmp_path):
    m, p = tiger
    path = tmp_path / "tiger.policy"
    p.save(path)
    shown = cli("policy", "show", path).stdout
    assert shown == p.show() and "perseus" in shown
    # The CLI simulates it as Python does.
    ours = sperseus.simulate(m, p, 300, 40, 5)
    assert ours == cli_json("simulate", TIGER, path, "--episodes", "300", "--steps", "40", "--seed", "5", "--json")
    assert ours["episodes"] == 300 and ours["seed"] == 5 and sum(ours["action_counts"].values()) == 300 * 40
    # And back: the file loads in Python with the same content.
    q = sperseus.load_policy(path)
    q.save(tmp_path / "again.policy")
    assert (tmp_path / "again.policy").read_bytes() == path.read_bytes()
    assert q.report is None and q.initial_value is None
    assert (q.kind, q.vectors, q.iterations, q.stop_reason) == (p.kind, p.vectors, p.iterations, p.stop_reason)
    assert sperseus.simulate(m, q, 300, 40, 5) == ours


def test_a_cli_policy_drives_a_python_controller(cli, tmp_path):
    path = tmp_path / "cli.policy"
    cli("solve", TIGER, "-o", path, "--quiet", "--iterations", "40")
    m = sperseus.load(TIGER)
    p = sperseus.load_policy(path)
    assert p.model_file == TIGER and p.fingerprint == m.fingerprint and p.actions == m.actions
    assert p.options == {"seed": "1", "iterations": "40"} and p.algorithm == "perseus"
    c = sperseus.Controller(m, p)
    # The controller's decisions are those of `sperseus run --json`.
    commands = [
        {"cmd": "reset"},
        {"cmd": "observe", "observation": {"growl": "hearLeft"}},
        {"cmd": "observe", "observation": {"growl": "hearLeft"}},
    ]
    out = cli("run", TIGER, path, "--json", input="".join(json.dumps(x) + "\n" for x in commands))
    replies = [json.loads(x) for x in out.stdout.splitlines()]
    ds = [c.reset(), c.observe({"growl": "hearLeft"}), c.observe({"growl": "hearLeft"})]
    assert len(replies) == 3 and [d.action for d in ds] == [x["action"] for x in replies]
    assert all(abs(d.value - x["value"]) <= 1e-12 for d, x in zip(ds, replies))


def test_mdp_policies_and_simulate(cli_json, tmp_path):
    m = sperseus.load("spudd_models/machine.spudd")
    p = sperseus.solve(m)
    assert p.kind == "MDP" and p.vectors is None and p.steps == 1 and p.algorithm == "spudd"
    p.save(tmp_path / "m.policy")
    ours = sperseus.simulate(m, p, episodes=100, steps=30, seed=9, trace=tmp_path / "t.csv")
    assert ours == cli_json("simulate", "spudd_models/machine.spudd", tmp_path / "m.policy",
                            "--episodes", "100", "--steps", "30", "--seed", "9", "--json")
    rows = (tmp_path / "t.csv").read_text().splitlines()
    assert len(rows) == 1 + 100 * 30


def test_simulate_an_ir_model_like_the_cli(cli_json, tmp_path):
    # POMDP-IR: the CLI adds per-episode counts of actions and IR choices; so does Python.
    model = "spudd_models/patrol-ir.sp"
    m = sperseus.load(model)
    p = sperseus.solve(m, iterations=20)
    p.save(tmp_path / "ir.policy")
    ours = sperseus.simulate(m, p, episodes=20, steps=10, seed=3)
    assert "per_episode" in ours
    assert ours == cli_json("simulate", model, tmp_path / "ir.policy",
                            "--episodes", "20", "--steps", "10", "--seed", "3", "--json")


def test_bad_policy_files_raise_policy_error(tmp_path):
    with pytest.raises(sperseus.PolicyError, match="missing.policy"):
        sperseus.load_policy(tmp_path / "missing.policy")
    (tmp_path / "junk.policy").write_text("(format: \"nope\")")
    with pytest.raises(sperseus.PolicyError, match="not a valid sperseus policy file"):
        sperseus.load_policy(tmp_path / "junk.policy")


def test_save_into_a_missing_folder_raises_policy_error(tiger, tmp_path):
    _, p = tiger
    with pytest.raises(sperseus.PolicyError):
        p.save(tmp_path / "no" / "such" / "dir" / "x.policy")


def test_policy_repr_and_report(tiger):
    _, p = tiger
    assert repr(p).startswith(f"<sperseus.Policy POMDP for '{TIGER}': {p.vectors} vectors, ")
    r = p.report
    assert r["initial_value"] == p.initial_value and r["vectors"] == p.vectors
    assert r["iterations"] == p.iterations == 50 and r["stop_reason"] == p.stop_reason
