"""sperseus: solve, run and inspect factored POMDP and MDP policies.

A native package (Rust, PyO3) over the sperseus solver: symbolic Perseus for
POMDPs and SPUDD value iteration for MDPs on algebraic decision diagrams.

    import sperseus
    model = sperseus.load("tiger.sp")         # SPUDD, Symbolic Perseus, .pomdp, POMDPX
    policy = sperseus.solve(model, seed=1)    # the CLI's `solve` options as keywords
    policy.save("tiger.policy")               # the file `sperseus run` reads
    ctrl = sperseus.Controller(model, policy)
    d = ctrl.reset()                          # Decision(action='listen', ...)
    d = ctrl.observe({"growl": "hearLeft"})
    print(d.action, ctrl.belief())            # marginals per state variable

Belief marginals are numpy arrays when numpy is installed (``pip install
sperseus[numpy]``), lists otherwise.
"""

from ._sperseus import (
    ActionNotAllowed,
    ControlError,
    Controller,
    Decision,
    HorizonEnded,
    ImpossibleObservation,
    Model,
    ModelError,
    ModelWarning,
    Policy,
    PolicyError,
    SolveError,
    SperseusError,
    UnobservableObservation,
    __version__,
    load,
    load_policy,
    loads,
    simulate,
    solve,
    solve_options,
)

__all__ = [
    "ActionNotAllowed",
    "ControlError",
    "Controller",
    "Decision",
    "HorizonEnded",
    "ImpossibleObservation",
    "Model",
    "ModelError",
    "ModelWarning",
    "Policy",
    "PolicyError",
    "SolveError",
    "SperseusError",
    "UnobservableObservation",
    "__version__",
    "load",
    "load_policy",
    "loads",
    "simulate",
    "solve",
    "solve_options",
]
