"""Loading models: every project model, `info()` against `info --json`, errors."""

import warnings

import pytest

import sperseus
from conftest import MODELS, SENSOR, TRACKER, project_models


@pytest.mark.parametrize("path", project_models(), ids=lambda p: p.name)
def test_every_project_model_loads_and_info_equals_the_cli(path, cli_json):
    rel = path.relative_to(MODELS.parent)
    m = sperseus.load(rel)
    info = m.info()
    assert info == cli_json("info", rel, "--json")
    assert m.file == str(rel)
    assert m.kind == info["kind"]
    assert list(m.state_vars) == [v["name"] for v in info["state_vars"]]
    assert list(m.observation_vars) == [v["name"] for v in info["observation_vars"]]
    assert m.actions == [a["name"] for a in info["actions"]]
    assert m.is_pomdp == bool(info["observation_vars"])
    assert m.states == info["states"] and m.fingerprint == info["fingerprint"]
    assert m.discount == info["discount"] and m.horizon == info["horizon"]
    assert repr(m).startswith(f"<sperseus.Model '{rel}': {m.kind}, ")


def test_info_reachable_equals_the_cli(cli_json):
    m = sperseus.load("spudd_models/courier.spudd")
    assert m.info(reachable=True) == cli_json("info", "spudd_models/courier.spudd", "--json", "--reachable")
    assert "reachable" in m.info(reachable=True) and "reachable" not in m.info()


def test_loads_str_and_bytes_give_the_same_model():
    a = sperseus.loads(SENSOR, "sensor.sp")
    b = sperseus.loads(SENSOR.encode(), "sensor.sp")
    assert a.fingerprint == b.fingerprint
    assert a.state_vars == {"x": ["a", "b"]} and a.observation_vars == {"o": ["sa", "sb"]}
    assert a.kind == "POMDP" and a.actions == ["look", "guessA"]


def test_a_bad_file_raises_model_error_with_line_and_column(tmp_path):
    bad = tmp_path / "bad.sp"
    bad.write_text(SENSOR.replace("observe o (eye)", "observe o (eyes)", 1))
    with pytest.raises(sperseus.ModelError) as e:
        sperseus.load(bad)
    err = e.value
    lines = bad.read_text().splitlines()
    line = next(i for i, t in enumerate(lines, 1) if "(eyes)" in t)
    assert (err.line, err.column) == (line, lines[line - 1].index("eyes") + 1)
    assert err.file == str(bad) and err.kind == "UnknownDd"
    assert isinstance(err, sperseus.SperseusError)
    # The message is the CLI's positioned diagnostic.
    text = str(err)
    assert text.startswith("error: ") and f"--> {bad}:{err.line}:{err.column}" in text
    assert err.source_line in text and "^" in text


def test_errors_of_every_dialect_are_positioned():
    with pytest.raises(sperseus.ModelError) as e:
        sperseus.loads("discount: 0.9\nstates: 2\nactions: 2\nobservations: 2\nT: 0 : 0 : 0 1.5\n", "x.pomdp")
    assert e.value.line == 5 and e.value.column > 1
    with pytest.raises(sperseus.ModelError) as e:
        sperseus.loads('<?xml version="1.0"?>\n<pomdpx version="1.0">\n  <Discount>0.9</Discount>\n  <bogus/>\n</pomdpx>\n', "x.pomdpx")
    assert e.value.line == 4


def test_a_missing_file_raises_model_error():
    with pytest.raises(sperseus.ModelError, match="cannot read file") as e:
        sperseus.load("no/such/model.sp")
    assert e.value.kind == "Io"


def test_loads_rejects_other_types():
    with pytest.raises(TypeError):
        sperseus.loads(42)


def test_warnings_of_loading_are_model_warnings():
    # A `dd` named like a predefined diagram (`xa`: x = a) hides it: a warning.
    text = SENSOR.replace("dd eye", "dd xa (0.5) enddd\ndd eye")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        m = sperseus.loads(text, "w.sp")
    assert m.warnings and [x.category for x in w] == [sperseus.ModelWarning] * len(m.warnings)
    assert str(w[0].message) == m.warnings[0] and "w.sp:" in m.warnings[0]


def test_constraints_are_listed():
    m = sperseus.loads(TRACKER, "tracker.sp")
    assert m.constraints and any("allow (scan)" in c for c in m.constraints)
    assert m.info()["constraints"] == m.constraints
