"""The controller: a decision loop, marginals, impossible and unobservable
observations, constraints (held and refused actions), horizons, MDPs."""

import math
import random
import sys

import numpy as np
import pytest

import sperseus
from conftest import SENSOR, TRACKER

TIGER = "spudd_models/tiger.sp"


@pytest.fixture(scope="module")
def tiger():
    m = sperseus.load(TIGER)
    return m, sperseus.solve(m, iterations=60)


def test_a_tiger_loop_tracks_the_belief(tiger):
    m, p = tiger
    c = sperseus.Controller(m, p)
    rng = random.Random(3)
    d = c.reset()
    assert isinstance(d, sperseus.Decision) and d.action in m.actions
    assert d.action_index == m.actions.index(d.action) and d.ir == {} and d.held is False
    assert abs(d.value - p.initial_value) <= 1e-9 and c.value() == d.value
    tiger_at = rng.choice(["left", "right"])
    opened = 0
    for step in range(40):
        b = c.belief()
        assert list(b) == ["tiger"] and isinstance(b["tiger"], np.ndarray)
        assert b["tiger"].shape == (2,) and abs(b["tiger"].sum() - 1) <= 1e-12
        assert c.decision() == d and c.step == step
        if d.action == "listen":
            right = rng.random() < 0.85
            heard = tiger_at if right else ("left" if tiger_at == "right" else "right")
            growl = "hearLeft" if heard == "left" else "hearRight"
        else:
            opened += 1
            tiger_at = rng.choice(["left", "right"])
            growl = rng.choice(["hearLeft", "hearRight"])
        before, listened = c.belief()["tiger"], d.action == "listen"
        d = c.observe({"growl": growl})
        after = c.belief()["tiger"]
        if listened:
            # Listening leaves the tiger: a growl on the left makes left likelier.
            assert (after[0] > before[0]) == (growl == "hearLeft")
        else:
            # Opening a door resets the tiger; its growl tells nothing.
            assert np.allclose(after, [0.5, 0.5], atol=1e-12)
    assert opened > 0  # the policy opens a door now and then
    assert c.step == 40 and not c.done and c.horizon is None


def test_marginals_follow_bayes_rule(tiger):
    m, p = tiger
    c = sperseus.Controller(m, p)
    c.reset()
    c.act("listen")
    c.observe({"growl": "hearLeft"})
    assert np.allclose(c.belief()["tiger"], [0.85, 0.15], atol=1e-12)
    c.act("listen")
    c.observe({"growl": "hearLeft"})
    post = 0.85**2 / (0.85**2 + 0.15**2)
    assert np.allclose(c.belief()["tiger"], [post, 1 - post], atol=1e-12)


def test_marginals_are_lists_without_numpy(tiger, monkeypatch):
    m, p = tiger
    c = sperseus.Controller(m, p)
    c.reset()
    monkeypatch.setitem(sys.modules, "numpy", None)  # `import numpy` fails
    b = c.belief()
    assert b == {"tiger": [0.5, 0.5]} and isinstance(b["tiger"], list)


def test_an_impossible_observation_raises_and_leaves_the_belief():
    m = sperseus.loads(SENSOR, "sensor.sp")
    p = sperseus.solve(m, iterations=20)
    c = sperseus.Controller(m, p)
    c.reset()
    c.act("look")
    c.observe({"o": "sa"})
    assert np.array_equal(c.belief()["x"], [1.0, 0.0])
    c.act("look")
    before_step, before = c.step, c.belief()["x"]
    with pytest.raises(sperseus.ImpossibleObservation) as e:
        c.observe({"o": "sb"})
    assert isinstance(e.value, sperseus.ControlError)
    assert e.value.action == "look" and e.value.observation == "o=sb"
    assert "impossible observation o=sb after action `look`" in str(e.value)
    assert np.array_equal(c.belief()["x"], before) and c.step == before_step
    assert c.decision().action == "look"
    # The controller goes on.
    c.observe({"o": "sa"})
    assert c.step == before_step + 1


def test_bad_names_and_order_of_commands(tiger):
    m, p = tiger
    c = sperseus.Controller(m, p)
    with pytest.raises(sperseus.ControlError, match="reset first"):
        c.observe({"growl": "hearLeft"})
    with pytest.raises(sperseus.ControlError, match="reset first"):
        c.belief()
    c.reset()
    with pytest.raises(ValueError, match="unknown observation variable `grwl`"):
        c.observe({"grwl": "hearLeft"})
    with pytest.raises(ValueError, match="unknown value `hearUp` of `growl`"):
        c.observe({"growl": "hearUp"})
    with pytest.raises(ValueError, match="missing observation variable"):
        c.observe({})
    with pytest.raises(TypeError):
        c.observe({"growl": 1})
    with pytest.raises(ValueError, match="unknown action `jump`"):
        c.act("jump")
    assert c.step == 0


def test_a_policy_of_another_model_is_refused(tiger):
    _, p = tiger
    with pytest.raises(sperseus.PolicyError, match="solved for model"):
        sperseus.Controller(sperseus.loads(SENSOR, "sensor.sp"), p)


def test_act_overrides_the_decision(tiger):
    m, p = tiger
    c = sperseus.Controller(m, p)
    c.reset()
    d = c.act("openLeft")
    assert d.action == "openLeft" and c.decision() == d
    assert math.isnan(d.value) or d.value <= p.initial_value + 1e-9


def test_a_finite_horizon_ends():
    m = sperseus.load(TIGER)
    p = sperseus.solve(m, horizon=3, iterations=30)
    assert p.horizon == 3 and p.steps == 3
    c = sperseus.Controller(m, p)
    assert c.horizon == 3
    d = c.reset()
    for _ in range(2):
        d = c.observe({"growl": "hearLeft"})
        assert d is not None
    assert c.observe({"growl": "hearLeft"}) is None and c.done
    with pytest.raises(sperseus.HorizonEnded):
        c.decision()
    assert c.reset() is not None and not c.done


def test_event_driven_constraints_hold_and_refuse_actions():
    m = sperseus.loads(TRACKER, "tracker.sp")
    p = sperseus.solve(m, iterations=30)
    c = sperseus.Controller(m, p)
    c.reset()
    assert c.allowed_actions() == m.actions
    c.act("lookLeft")
    d = c.observe({"det": "seenLeft"})
    # After lookLeft and seenLeft only lookLeft is allowed: the action is held.
    assert d.action == "lookLeft" and d.held and c.allowed_actions() == ["lookLeft"]
    c.observe({"det": "seenRight"})
    assert c.allowed_actions() == ["scan"]
    with pytest.raises(sperseus.ActionNotAllowed) as e:
        c.act("lookRight")
    assert e.value.action == "lookRight" and e.value.after == "lookLeft"
    assert e.value.allowed == ["scan"]
    assert c.decision().action == "scan" and not c.decision().held
    with pytest.raises(sperseus.UnobservableObservation):
        c.observe({"det": "fn"})


def test_an_mdp_policy_observes_the_next_state():
    m = sperseus.load("spudd_models/machine.spudd")
    p = sperseus.solve(m)
    c = sperseus.Controller(m, p)
    assert c.is_mdp
    start = {v: vals[0] for v, vals in m.state_vars.items()}
    d = c.reset(state=start)
    assert d.action in m.actions and math.isfinite(d.value)
    b = c.belief()
    for v, vals in m.state_vars.items():
        assert list(b[v]) == [1.0 if x == start[v] else 0.0 for x in vals]
    with pytest.raises(ValueError, match="missing state variable"):
        c.observe({})
    d2 = c.observe(start)
    assert d2 is not None and c.step == 1
    assert repr(d2).startswith(f"Decision(action='{d2.action}', value=")


def test_controllers_are_independent(tiger):
    m, p = tiger
    a, b = sperseus.Controller(m, p), sperseus.Controller(m, p)
    a.reset()
    b.reset()
    a.act("listen")
    a.observe({"growl": "hearLeft"})
    assert np.allclose(b.belief()["tiger"], [0.5, 0.5]) and a.step == 1 and b.step == 0
