"""Typed interface of sperseus's native module (re-exported by ``sperseus``)."""

import os
from typing import Any, Callable, Dict, List, Literal, Optional, Tuple, Union, final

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

__version__: str

_Path = Union[str, "os.PathLike[str]"]
#: A marginal distribution: a numpy float64 array when numpy is installed,
#: else a list of floats.
_Marginal = Any

class SperseusError(Exception):
    """Base class of the errors sperseus raises."""

class ModelError(SperseusError):
    """A model file that cannot be read.

    ``str(e)`` is the positioned diagnostic (file:line:column, the source line
    and a caret under the offending text).
    """

    file: str
    line: int
    """1-based line of the error."""
    column: int
    """1-based column (in characters) of the error."""
    kind: str
    """The kind of problem, e.g. ``"UnknownVariable"``, ``"NotNormalized"``, ``"Io"``."""
    message: str
    """The headline: what was found."""
    label: str
    """What was expected (the text under the caret)."""
    notes: List[str]
    source_line: str

class PolicyError(SperseusError):
    """A policy file that cannot be read or written, or one solved for another model."""

class SolveError(SperseusError):
    """A solve that failed (a diagram operation ran out of memory or failed)."""

class ControlError(SperseusError):
    """A controller command that cannot be carried out; the controller is unchanged."""

class ImpossibleObservation(ControlError):
    """An observation of probability zero under the belief and the last action."""

    action: str
    observation: str

class UnobservableObservation(ControlError):
    """An observation the model marks unobservable online: a controller never receives it."""

class ActionNotAllowed(ControlError):
    """An action the model's constraints refuse after the last action and observation."""

    action: str
    after: str
    allowed: List[str]

class HorizonEnded(ControlError):
    """A finite-horizon policy's last decision was made and observed: reset first."""

class ModelWarning(UserWarning):
    """A warning of loading a model (the message is the positioned diagnostic)."""

@final
class Model:
    """A compiled factored MDP or POMDP (any dialect the CLI reads).

    Solving it or running a policy on it works on copies of its diagrams: a
    ``Model`` never changes and can be shared between threads.
    """

    @property
    def file(self) -> str: ...
    @property
    def kind(self) -> Literal["MDP", "POMDP", "POMDP-IR"]: ...
    @property
    def is_pomdp(self) -> bool: ...
    @property
    def state_vars(self) -> Dict[str, List[str]]:
        """State variables: name -> value names, in declaration order."""
    @property
    def observation_vars(self) -> Dict[str, List[str]]:
        """Observation variables: name -> value names (empty for an MDP)."""
    @property
    def actions(self) -> List[str]: ...
    @property
    def ir_factors(self) -> Dict[str, List[str]]:
        """Information-reward factors (POMDP-IR): name -> value names."""
    @property
    def discount(self) -> float: ...
    @property
    def horizon(self) -> Optional[int]: ...
    @property
    def tolerance(self) -> float: ...
    @property
    def fingerprint(self) -> str: ...
    @property
    def states(self) -> int: ...
    @property
    def joint_observations(self) -> int: ...
    @property
    def warnings(self) -> List[str]:
        """The warnings of loading, each the positioned diagnostic."""
    @property
    def constraints(self) -> List[str]:
        """Action constraints as statements of the model's ``constraints`` block."""
    def info(self, reachable: bool = False) -> Dict[str, Any]:
        """The summary of ``sperseus info --json`` (``--reachable`` with ``reachable=True``)."""

@final
class Policy:
    """A solved policy: a policy file's content, and the solve's report when it comes
    from :func:`solve`."""

    def save(self, path: _Path) -> None:
        """Writes the policy file atomically; ``sperseus run``/``simulate`` read it."""
    def show(self) -> str:
        """The summary of ``sperseus policy show``."""
    @property
    def kind(self) -> Literal["MDP", "POMDP"]: ...
    @property
    def model_file(self) -> str: ...
    @property
    def fingerprint(self) -> str: ...
    @property
    def actions(self) -> List[str]: ...
    @property
    def discount(self) -> float: ...
    @property
    def horizon(self) -> Optional[int]: ...
    @property
    def steps(self) -> int:
        """Decision steps stored (1: stationary)."""
    @property
    def vectors(self) -> Optional[int]:
        """POMDP policies: alpha vectors of the first step."""
    @property
    def algorithm(self) -> Literal["spudd", "perseus"]: ...
    @property
    def iterations(self) -> int: ...
    @property
    def converged(self) -> bool: ...
    @property
    def stop_reason(self) -> str:
        """E.g. ``"converged"``, ``"iteration limit reached"``, ``"interrupted"``."""
    @property
    def options(self) -> Dict[str, str]:
        """The solve's options as the policy file records them."""
    @property
    def report(self) -> Optional[Dict[str, Any]]:
        """What ``sperseus solve --report FILE`` writes; ``None`` for a loaded policy."""
    @property
    def initial_value(self) -> Optional[float]:
        """``report["initial_value"]``: V(b0); ``None`` for a loaded policy."""

@final
class Decision:
    """What to do now."""

    @property
    def action(self) -> str: ...
    @property
    def action_index(self) -> int: ...
    @property
    def ir(self) -> Dict[str, str]:
        """Information-reward choices (POMDP-IR): factor -> value."""
    @property
    def value(self) -> float:
        """The policy's value of the belief (NaN when unknown)."""
    @property
    def held(self) -> bool:
        """The model's constraints allow only the previous action now."""

@final
class Controller:
    """A policy run step by step on its model, with belief tracking.

    ``belief`` is ``"exact"`` (the joint belief), ``"factored"`` (a product of
    marginals, approximate, for large models) or ``"auto"`` (exact on small
    models, factored on large ones).

    ``reset()`` returns the first decision; ``observe({"var": "value"})``
    reports what the action led to and returns the next decision (``None`` once
    a finite horizon has ended). MDP policies observe the next state. A failed
    command raises and leaves the controller unchanged.
    """

    def __new__(
        cls,
        model: Model,
        policy: Policy,
        belief: Literal["exact", "factored", "auto"] = "auto",
    ) -> "Controller": ...
    def reset(self, state: Optional[Dict[str, str]] = None) -> Decision:
        """Starts an episode (at ``state``, for every state variable, if given)."""
    def observe(self, observation: Dict[str, str]) -> Optional[Decision]:
        """Updates the belief; raises ImpossibleObservation (belief unchanged)."""
    def act(self, action: str) -> Decision:
        """Overrides this step's action; raises ActionNotAllowed if constraints refuse it."""
    def decision(self) -> Decision:
        """The current step's decision."""
    def value(self) -> float:
        """The policy's value of the current belief."""
    def belief(self) -> Dict[str, _Marginal]:
        """Every state variable's marginal, in the order of its values."""
    def allowed_actions(self) -> List[str]: ...
    @property
    def step(self) -> int: ...
    @property
    def done(self) -> bool: ...
    @property
    def horizon(self) -> Optional[int]: ...
    @property
    def is_mdp(self) -> bool: ...

def load(path: _Path) -> Model:
    """Reads a model file (SPUDD, Symbolic Perseus, ``.pomdp``, POMDPX); raises ModelError."""

def loads(text: Union[str, bytes], name: str = "<string>") -> Model:
    """Reads a model from a string; ``name`` names it in diagnostics and picks the dialect
    by its extension."""

def load_policy(path: _Path) -> Policy:
    """Reads a policy file; raises PolicyError."""

def solve(
    model: Model,
    *,
    progress: Optional[Callable[[int, float, float], Optional[bool]]] = None,
    checkpoint: Optional[_Path] = None,
    time_limit: Optional[float] = None,
    max_memory: Optional[Union[int, str]] = None,
    iterations: Optional[int] = None,
    tolerance: Optional[float] = None,
    discount: Optional[float] = None,
    horizon: Optional[int] = None,
    max_error: Optional[float] = None,
    merge_inside: bool = False,
    reachable: bool = False,
    seed: int = 1,
    rounds: Optional[int] = None,
    beliefs: Optional[int] = None,
    max_vectors: Optional[int] = None,
    episode_length: Optional[int] = None,
    explore: Optional[float] = None,
    trials: Optional[int] = None,
    keep_points: Optional[bool] = None,
    complete_cut: Optional[bool] = None,
    select_fill: Optional[bool] = None,
    threads: Optional[int] = None,
    resume: Optional[Union[Policy, _Path]] = None,
    strategy_search: Literal["exact", "predictive", "tables", "auto"] = "auto",
    max_nodes: int = 60_000_000,
    target_gap: Optional[Union[float, str]] = None,
    backups: Literal["auto", "diagrams", "dense"] = "auto",
    ignore_constraints: bool = False,
    **options: Any,
) -> Policy:
    """Solves the model as ``sperseus solve`` does (the CLI's options as keywords).

    ``progress(iteration, value, seconds)`` runs on the calling thread after each
    iteration (``value``: V(b0) of the current iterate, NaN when unknown) and may
    return False to stop. Ctrl-C stops the solve and returns the best policy so far
    (``stop_reason == "interrupted"``); so does ``max_memory`` (bytes, or ``"4G"``,
    ``"512M"``) once the process's resident memory exceeds it
    (``stop_reason == "memory limit reached"``). POMDPs: ``target_gap`` (``0.5``, or
    ``"1%"`` relative) stops once the upper bound at the initial belief is that close to
    the lower bound.
    """

def solve_options() -> List[Tuple[str, bool, str]]:
    """The keyword options of :func:`solve`: ``(name, is_flag, help)``."""

def simulate(
    model: Model,
    policy: Policy,
    episodes: int = 1000,
    steps: int = 100,
    seed: int = 1,
    *,
    trace: Optional[_Path] = None,
    belief: Literal["exact", "factored", "auto"] = "auto",
) -> Dict[str, Any]:
    """``sperseus simulate --json``: mean discounted return, CI, action counts, ..."""
