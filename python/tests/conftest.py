"""Shared fixtures: the repository's paths, the CLI binary and small models."""

import json
import os
import signal
import subprocess
from pathlib import Path

import pytest

# A shell that starts the tests in the background (`cmd &` without job
# control) makes them ignore SIGINT, and Python then installs no
# KeyboardInterrupt handler: the Ctrl-C tests need Python's own.
signal.signal(signal.SIGINT, signal.default_int_handler)

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "spudd_models"


def cli_path() -> Path:
    """The `sperseus` binary the tests compare with (`.ci/test` builds it)."""
    return Path(os.environ.get("SPERSEUS_BIN", ROOT / "target" / "release" / "sperseus"))


@pytest.fixture(scope="session")
def cli():
    """Runs the CLI; returns its stdout (raises when it fails)."""
    exe = cli_path()
    if not exe.exists():
        pytest.fail(f"{exe} not found: build it with `cargo build --release` (or set SPERSEUS_BIN)")

    def run(*args, check=True, input=None):
        r = subprocess.run(
            [str(exe), *map(str, args)], capture_output=True, text=True, cwd=ROOT, input=input
        )
        if check and r.returncode != 0:
            raise AssertionError(f"sperseus {' '.join(map(str, args))} failed:\n{r.stderr}")
        return r

    return run


@pytest.fixture(scope="session")
def cli_json(cli):
    """Runs the CLI and parses its JSON output."""
    return lambda *args: json.loads(cli(*args).stdout)


@pytest.fixture(autouse=True)
def in_root(monkeypatch):
    """Model paths are given relative to the repository, as the CLI gets them."""
    monkeypatch.chdir(ROOT)


def project_models():
    """Every model of spudd_models/ (new ones are picked up)."""
    return sorted(p for p in MODELS.iterdir() if p.is_file() and not p.name.startswith("."))


# A perfect sensor: after seeing `a`, `b` is impossible (the state stays).
SENSOR = """\
(variables (x a b))
(observations (o sa sb))
init (x (a (0.5)) (b (0.5)))
dd eye (x' (a (o' (sa (1.0)) (sb (0.0)))) (b (o' (sa (0.0)) (sb (1.0))))) enddd
action look
  x (SAMEx)
  observe o (eye) endobserve
  cost (0.1)
endaction
action guessA
  x (x (a (x' (a (0.5)) (b (0.5)))) (b (x' (a (0.5)) (b (0.5)))))
  observe o (eye) endobserve
  cost (x (a (-1)) (b (1)))
endaction
reward (0)
discount 0.9
"""

# The event-driven tracker of tests/event_driven.rs, with the GUARD constraints.
TRACKER = """\
(variables (pos left right))
(observations (det seenLeft seenRight fn))
init (pos (left (0.5)) (right (0.5)))
dd move (pos (left (pos' (left (0.6)) (right (0.4))))
             (right (pos' (left (0.4)) (right (0.6))))) enddd
dd sensor
  (pos (left (pos' (left (det' (seenLeft (0.7)) (seenRight (0.3)) (fn (0.0))))
                   (right (det' (seenLeft (0.0)) (seenRight (0.75)) (fn (0.25))))))
       (right (pos' (left (det' (seenLeft (0.75)) (seenRight (0.0)) (fn (0.25))))
                    (right (det' (seenLeft (0.3)) (seenRight (0.7)) (fn (0.0)))))))
enddd
action lookLeft
  pos (move)
  observe det (sensor) endobserve
  cost (pos (left (0)) (right (1)))
endaction
action lookRight
  pos (move)
  observe det (sensor) endobserve
  cost (pos (left (1)) (right (0)))
endaction
action scan
  pos (move)
  observe det (sensor) endobserve
  cost (0.55)
endaction
reward (0)
discount 0.9
constraints
  unobservable (det fn)
  after lookLeft (det seenLeft) allow (lookLeft)
  after lookLeft (det seenRight) allow (scan)
endconstraints
"""
