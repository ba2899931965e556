"""Solving: equal to the CLI on the same options, progress, option errors,
Ctrl-C (a real SIGINT) returning the best policy so far, the GIL released."""

import json
import re
import math
import os
import signal
import threading
import time

import pytest

import sperseus
from conftest import project_models

TIGER = "spudd_models/tiger.sp"


def cli_solve(cli, tmp_path, model, *flags):
    """The CLI's policy file (bytes) and report for `model` and `flags`."""
    out, rep = tmp_path / "cli.policy", tmp_path / "cli.json"
    cli("solve", model, "-o", out, "--report", rep, "--quiet", *flags)
    return out.read_bytes(), json.loads(rep.read_text())


def test_tiger_value_equals_the_cli_report(cli, tmp_path):
    flags = ["--seed", "7", "--iterations", "60", "--beliefs", "40", "--rounds", "3"]
    policy_bytes, report = cli_solve(cli, tmp_path, TIGER, *flags)
    p = sperseus.solve(sperseus.load(TIGER), seed=7, iterations=60, beliefs=40, rounds=3)
    assert abs(p.initial_value - report["initial_value"]) <= 1e-9
    assert p.report["iterations"] == report["iterations"] and p.vectors == report["vectors"]
    assert p.stop_reason == report["stop_reason"]
    # The same solve: the policy file is byte for byte the CLI's.
    p.save(tmp_path / "py.policy")
    assert (tmp_path / "py.policy").read_bytes() == policy_bytes
    assert p.options == {"seed": "7", "iterations": "60", "beliefs": "40", "rounds": "3"}


def test_a_cut_finite_solve_reports_the_written_policys_bounds(cli, tmp_path):
    # Tiger at horizon 8, cut after 2 steps: the written policy's exact value
    # (its tree is small) is its lower bound, surely; the selection's 95%
    # bound from its episodes lies below it.
    flags = ["--horizon", "8", "--iterations", "2"]
    _, report = cli_solve(cli, tmp_path, TIGER, *flags)
    p = sperseus.solve(sperseus.load(TIGER), horizon=8, iterations=2)
    w = p.report["written_lower_bound"]
    assert w == report["written_lower_bound"]
    assert w["kind"] == "exact" and w["confidence"] == 1.0
    assert abs(w["value"] - p.initial_value) <= 1e-12
    b = p.report["selection"]["estimate"]["lower_bound"]
    assert b["confidence"] == 0.95 and b["value"] <= w["value"]
    assert b["returns_within"][0] < b["value"]


@pytest.mark.parametrize("path", project_models(), ids=lambda p: p.name)
def test_every_project_model_solves_as_the_cli_does(path, cli, tmp_path):
    rel = str(path.relative_to(path.parents[1]))
    policy_bytes, report = cli_solve(cli, tmp_path, rel, "--iterations", "40")
    p = sperseus.solve(sperseus.load(rel), iterations=40)
    assert abs(p.initial_value - report["initial_value"]) <= 1e-9
    p.save(tmp_path / "py.policy")
    assert (tmp_path / "py.policy").read_bytes() == policy_bytes
    assert p.kind == ("POMDP" if report.get("vectors") is not None else "MDP")
    assert p.report.keys() == report.keys()


def test_mdp_options_and_horizon_match_the_cli(cli, tmp_path):
    model = "spudd_models/machine.spudd"
    _, report = cli_solve(cli, tmp_path, model, "--horizon", "7", "--discount", "0.8")
    with pytest.warns(UserWarning, match="discount 0.8 instead"):
        p = sperseus.solve(sperseus.load(model), horizon=7, discount=0.8)
    assert abs(p.initial_value - report["initial_value"]) <= 1e-9
    assert p.horizon == 7 and p.steps == 7 and p.discount == 0.8


def test_progress_is_called_on_the_calling_thread_with_the_value():
    calls = []
    me = threading.get_ident()

    def progress(iteration, value, seconds):
        calls.append((iteration, value, seconds, threading.get_ident()))

    p = sperseus.solve(sperseus.load(TIGER), iterations=30, progress=progress)
    assert [c[0] for c in calls] == list(range(1, 31))
    assert all(c[3] == me for c in calls)
    assert all(b[2] >= a[2] >= 0 for a, b in zip(calls, calls[1:]))
    # Tiger, a small model, ends with the phase on exact joint beliefs, which
    # can only raise V(b0) after the last iteration.
    assert p.initial_value >= calls[-1][1] - 1e-9
    # Without it (IR models skip it), the last iteration's value is the V(b0) reported.
    ir = []
    q = sperseus.solve(sperseus.load("spudd_models/patrol-ir.sp"), iterations=10,
                       progress=lambda i, v, s: ir.append(v))
    assert len(ir) == 10 and abs(ir[-1] - q.initial_value) <= 1e-9
    # MDPs: E_b0[V] of each iterate, the last one the report's.
    mdp = []
    q = sperseus.solve(sperseus.load("spudd_models/machine.spudd"), progress=lambda i, v, s: mdp.append(v))
    assert mdp and all(math.isfinite(v) for v in mdp)
    assert abs(mdp[-1] - q.initial_value) <= 1e-9


def test_progress_returning_false_stops_the_solve():
    seen = []
    p = sperseus.solve(sperseus.load(TIGER), progress=lambda i, v, s: (seen.append(i), i < 5)[1])
    assert p.stop_reason == "interrupted" and not p.converged
    # The callback runs before the solver goes on: it stops right there.
    assert p.iterations == 5 and seen == [1, 2, 3, 4, 5]


def test_an_exception_in_progress_stops_the_solve_and_is_raised():
    def progress(i, v, s):
        if i == 3:
            raise RuntimeError("enough")

    t = time.monotonic()
    with pytest.raises(RuntimeError, match="enough"):
        sperseus.solve(sperseus.load(TIGER), iterations=100000, tolerance=0, progress=progress)
    # (Without the stop it would run for minutes; the bound is loose for loaded machines.)
    assert time.monotonic() - t < 60


def test_option_errors():
    m = sperseus.load(TIGER)
    with pytest.raises(TypeError, match="unexpected keyword argument 'iteration'"):
        sperseus.solve(m, iteration=3)
    with pytest.raises(TypeError, match="not True or False"):
        sperseus.solve(m, seed=True)
    # An option that takes true or false takes a Python bool.
    p = sperseus.solve(m, iterations=3, keep_points=False)
    assert p.options["keep_points"] == "false"
    with pytest.raises(TypeError, match="flag"):
        sperseus.solve(m, ignore_constraints=1)
    with pytest.raises(ValueError, match="strategy-search"):
        sperseus.solve(m, strategy_search="bogus")
    with pytest.raises(ValueError, match="seed"):
        sperseus.solve(m, seed=-1)
    with pytest.raises(ValueError, match="`max_error` applies to MDPs only"):
        sperseus.solve(m, max_error=0.1)
    with pytest.raises(ValueError, match="discount"):
        sperseus.solve(m, discount=1.5)
    mdp = sperseus.load("spudd_models/machine.spudd")
    with pytest.raises(ValueError, match="max-error"):
        sperseus.solve(mdp, merge_inside=True)
    # None is the default; False leaves a flag off.
    p = sperseus.solve(mdp, time_limit=None, reachable=False)
    assert p.options == {"seed": "1"}
    with pytest.raises(ValueError, match="not a byte count"):
        sperseus.solve(mdp, max_memory="lots")
    # A cap below any process's size stops at the first check, with a policy.
    p = sperseus.solve(m, max_memory="100K")
    assert p.stop_reason == "memory limit reached" and not p.converged
    assert p.options["max_memory"] == str(100 * 1024)
    assert sperseus.solve(mdp, max_memory=4 << 30).options["max_memory"] == str(4 << 30)


def test_every_cli_option_is_a_keyword(cli):
    names = {n for n, _, _ in sperseus.solve_options()}
    help_text = cli("solve", "--help").stdout
    flags = {m.replace("-", "_") for m in re.findall(r"(?m)^\s+(?:-\w, )?--([a-z-]+)", help_text)}
    assert "time_limit" in flags and "strategy_search" in flags
    # `format` is how the CLI writes its output; Policy.save picks it by extension.
    assert names == flags - {"output", "format", "report", "quiet", "help"}
    with pytest.raises(TypeError, match="format"):
        sperseus.solve(sperseus.load(TIGER), format="ron")


def test_resume_from_a_policy_or_its_file(tmp_path):
    m = sperseus.load(TIGER)
    first = sperseus.solve(m, iterations=20)
    first.save(tmp_path / "a.policy")
    again = sperseus.solve(m, iterations=20, resume=first)
    from_file = sperseus.solve(m, iterations=20, resume=tmp_path / "a.policy")
    assert again.initial_value == from_file.initial_value >= first.initial_value - 1e-9
    with pytest.raises(sperseus.PolicyError):
        sperseus.solve(m, resume=tmp_path / "missing.policy")


def test_checkpoint_file_is_the_final_policy(tmp_path):
    m = sperseus.load(TIGER)
    p = sperseus.solve(m, iterations=25, checkpoint=tmp_path / "c.policy")
    p.save(tmp_path / "p.policy")
    assert (tmp_path / "c.policy").read_bytes() == (tmp_path / "p.policy").read_bytes()


def interrupt_after(seconds):
    """Sends SIGINT to this process from another thread after `seconds`."""
    t = threading.Timer(seconds, lambda: os.kill(os.getpid(), signal.SIGINT))
    t.start()
    return t


@pytest.mark.parametrize("model", [TIGER, "spudd_models/patrol-ir.sp"])
def test_sigint_stops_a_long_solve_and_returns_the_best_policy(model, cli, tmp_path):
    m = sperseus.load(model)
    values = []
    # The clock starts before the timer, so the interrupt comes at least 1.5 s
    # after it (with the timer first, CI once measured 1.498 s).
    start = time.monotonic()
    timer = interrupt_after(1.5)
    try:
        # Without the interrupt this runs for 120 s.
        p = sperseus.solve(
            m, iterations=10**9, rounds=10**6, tolerance=0, time_limit=120,
            progress=lambda i, v, s: values.append(v),
        )
    finally:
        timer.cancel()
    took = time.monotonic() - start
    # Well below the 120 s limit: the interrupt stopped it (loose for loaded machines).
    assert 1.5 <= took < 100
    assert p.stop_reason == "interrupted" and not p.converged and p.iterations > 0
    # The best policy so far: that of the last iteration reported, or of one
    # more that the interrupt cut before its report (Perseus never lowers
    # V(b0) here: the initial belief, a product, is a belief point of every round).
    assert values and len(values) <= p.iterations <= len(values) + 1
    assert p.initial_value >= values[-1] - 1e-9
    if p.iterations == len(values):
        assert abs(p.initial_value - values[-1]) <= 1e-9
    # A valid policy: the controller and the CLI use it.
    sperseus.Controller(m, p).reset()
    p.save(tmp_path / "i.policy")
    assert "interrupted" in cli("policy", "show", tmp_path / "i.policy").stdout


def test_sigint_during_an_mdp_solve():
    # The courier has discount 1 and a short horizon: ask for a long one.
    m = sperseus.load("spudd_models/courier.spudd")
    timer = interrupt_after(1.0)
    start = time.monotonic()
    try:
        p = sperseus.solve(m, horizon=100_000, time_limit=120)
    finally:
        timer.cancel()
    assert time.monotonic() - start < 100
    assert p.stop_reason == "interrupted" and 0 < p.iterations < 100_000
    assert p.horizon == 100_000 and p.steps == 100_000


def test_sigint_outside_a_solve_is_a_keyboard_interrupt():
    # The solve's handling does not swallow a Ctrl-C that comes later.
    p = sperseus.solve(sperseus.load(TIGER), iterations=5)
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5)
    assert p.stop_reason == "iteration limit reached"


def test_the_gil_is_released_while_solving():
    ticks = []
    stop = threading.Event()

    def ticker():
        while not stop.is_set():
            ticks.append(time.monotonic())
            time.sleep(0.01)

    t = threading.Thread(target=ticker)
    t.start()
    try:
        start = time.monotonic()
        sperseus.solve(sperseus.load(TIGER), iterations=10**9, tolerance=0, time_limit=1.0)
        end = time.monotonic()
    finally:
        stop.set()
        t.join()
    during = [x for x in ticks if start < x < end]
    # A 10 ms ticker ran about 100 times during the 1 s solve; under load, fewer.
    assert len(during) > 10
