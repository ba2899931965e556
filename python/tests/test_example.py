"""examples/robot_loop.py runs and its bookkeeping adds up."""

import re
import subprocess
import sys

from conftest import ROOT

EXAMPLE = ROOT / "examples" / "robot_loop.py"


def run(*args):
    r = subprocess.run([sys.executable, str(EXAMPLE), *map(str, args)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout


def check(out, steps):
    rows = re.findall(r"^\s+(\d+)\s+([\d.]+)\s+(\w+)\s+(-?[\d.]+)\s+(hear\w+)\s+([+-]\d+)$", out, re.M)
    assert [int(r[0]) for r in rows] == list(range(steps))
    total = int(re.search(r"total reward ([+-]\d+) in (\d+) steps", out).group(1))
    assert total == sum(int(r[5]) for r in rows)
    # Listening after a reset starts from the uniform belief.
    assert float(rows[0][1]) == 0.5
    return rows


def test_robot_loop_solves_and_runs():
    out = run("--steps", "25", "--seed", "3")
    assert "<sperseus.Policy POMDP" in out
    rows = check(out, 25)
    assert {r[2] for r in rows} >= {"listen"}


def test_robot_loop_runs_a_cli_policy(cli, tmp_path):
    cli("solve", "spudd_models/tiger.sp", "-o", tmp_path / "t.policy", "--quiet", "--iterations", "60")
    check(run("--policy", tmp_path / "t.policy", "--steps", "10"), 10)
