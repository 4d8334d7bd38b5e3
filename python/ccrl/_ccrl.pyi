"""Type stubs of the ``ccrl._ccrl`` extension module (written in Rust)."""

from os import PathLike
from pathlib import Path
from typing import Any, Callable, Literal, Optional, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike[str]]
_Array = npt.NDArray[np.float64]

class CcrlError(ValueError):
    """An error of ccrl itself, with the message (and line:col) the CLI prints."""

class Experiment:
    """An experiment file, read and validated as ``ccrl-cli`` reads it."""

    @staticmethod
    def load(path: _Path) -> Experiment:
        """Reads the experiment file at ``path``; ``CcrlError`` (``path:line:col: ...``)
        or ``FileNotFoundError``."""
    @staticmethod
    def from_str(text: str, origin: str = "<string>") -> Experiment:
        """Parses RON text; ``origin`` names it in messages."""
    @property
    def name(self) -> str: ...
    @property
    def seed(self) -> int: ...
    @property
    def algorithm(self) -> str:
        """The method's name as reports show it (``CCAC``, ``FWP-20``, ``MF-PD``)."""
    @property
    def horizon(self) -> int:
        """Steps of the joint chance constraint that evaluation checks."""
    @property
    def delta(self) -> float: ...
    @property
    def gamma(self) -> float: ...
    @property
    def state_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    def with_seed(self, seed: int) -> Experiment:
        """The same experiment with another seed."""
    def to_ron(self) -> str:
        """The experiment as RON text, defaults filled in."""
    def __eq__(self, other: object) -> bool: ...

class Policy:
    """A trained network ``a = pi(s)`` loaded from a run folder."""

    def __call__(self, obs: _Array, *, precision: Literal["f64", "f32"] = "f64") -> _Array:
        """Actions for one observation ``(n,)`` -> ``(m,)`` or a batch ``(B, n)`` ->
        ``(B, m)``; float64 only (``TypeError`` names another dtype), finite values
        only (``ValueError``). ``precision="f32"`` runs a batch's network passes
        in single precision, as training does (about twice as fast; actions
        within about 1e-6 of their range of f64's); one observation is always
        computed in f64."""
    @property
    def state_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def action_low(self) -> _Array: ...
    @property
    def action_high(self) -> _Array: ...
    @property
    def experiment(self) -> Experiment: ...
    @property
    def run_dir(self) -> Path: ...

class Evaluation:
    """Monte Carlo evidence about a policy, named as in ``summary.json``."""

    safe_probability: float
    safe_probability_ci: tuple[float, float]
    eval_trajectories: int
    eval_failures: int
    eval_horizon: int
    discounted_reward: float
    discounted_reward_std_error: float
    reward_steps: int
    reward_trajectories: int
    seed: int
    def to_dict(self) -> dict[str, Any]: ...

class EnvCore:
    """``num_envs`` copies of a plant stepped together (behind ``ccrl.make_env``
    and ``ccrl.make_vector_env``)."""

    def __init__(
        self,
        experiment: Optional[Experiment] = None,
        system: Optional[str] = None,
        initial: Optional[str] = None,
        horizon: Optional[int] = None,
        num_envs: int = 1,
        seed: int = 0,
        autoreset: bool = True,
        noise: str = "env",
    ) -> None: ...
    def reset(self, seed: Optional[int] = None) -> tuple[_Array, _Array]: ...
    def step(
        self, actions: _Array
    ) -> tuple[_Array, _Array, npt.NDArray[np.bool_], npt.NDArray[np.bool_], _Array, bool]: ...
    def model_jacobians(
        self, obs: _Array, action: _Array, noise: Optional[_Array] = None
    ) -> dict[str, Any]: ...
    def observations(self) -> _Array: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def horizon(self) -> int: ...
    @property
    def state_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def noise_dim(self) -> int: ...
    @property
    def action_low(self) -> _Array: ...
    @property
    def action_high(self) -> _Array: ...
    @property
    def system_name(self) -> str: ...

def train_into(experiment: Experiment, out: _Path, progress: bool = True, force: bool = False) -> None:
    """Trains ``experiment`` into ``out`` (``ccrl-cli run``), GIL released."""

def load_policy(run_dir: _Path) -> Policy:
    """The trained network of a run folder (CCAC, FWP, MF-PD)."""

def evaluate(
    policy: Union[Policy, Callable[[_Array], Any]],
    experiment: Optional[Experiment] = None,
    trajectories: Optional[int] = None,
    seed: Optional[int] = None,
) -> Evaluation:
    """The evidence of ``ccrl-cli eval`` for a loaded policy or any callable from
    states ``(B, n)`` to actions ``(B, m)`` (or ``(B,)`` when ``m = 1``), on the
    same streams; callable actions outside the bounds are clipped."""
