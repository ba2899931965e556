"""The type stub matches the module (mypy's stubtest) and types the example."""

import subprocess
import sys

import pytest

from conftest import ROOT

pytest.importorskip("mypy", reason="mypy is installed by .ci/test")


def mypy(*args):
    r = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


def test_the_stub_matches_the_native_module():
    # (PEP 800 disjoint bases are not marked: they need typing_extensions.)
    assert "Success" in mypy("mypy.stubtest", "--ignore-disjoint-bases", "sperseus")


def test_the_example_type_checks_strictly():
    assert "Success" in mypy("mypy", "--strict", "--no-incremental", "examples/robot_loop.py")
