"""ccrl's plants as gymnasium environments.

``make_env`` gives a ``gymnasium.Env`` of one copy and ``make_vector_env`` a
``gymnasium.vector.VectorEnv`` of many, stepped together in one Rust call.
A step draws the plant's noise, applies ``s' = f(s, a, xi)`` and returns the
reward ``r(s, a)``; ``info["h"]`` is the constraint ``h(s')`` and
``info["cost"]`` is 1 where ``h(s') >= 0`` (unsafe), else 0. No state ends an
episode (``terminated`` is always false: an unsafe step is a cost, as in the
chance constraint); episodes are truncated after ``horizon`` steps.

Actions must be float64 arrays of the action shape; finite actions outside
the bounds are **clipped** into them (``info["action_clipped"]`` says so);
NaN or infinite actions, wrong shapes and wrong dtypes raise.
"""

from __future__ import annotations

from typing import Any, Union

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ccrl import _ccrl

ExperimentOrSystem = Union[_ccrl.Experiment, str]


def _core(
    experiment_or_system: ExperimentOrSystem,
    horizon: int | None,
    seed: int | None,
    initial: str | None,
    num_envs: int,
    autoreset: bool,
    noise: str,
) -> _ccrl.EnvCore:
    if isinstance(experiment_or_system, _ccrl.Experiment):
        default_seed = experiment_or_system.seed
        kwargs: dict[str, Any] = {"experiment": experiment_or_system}
    elif isinstance(experiment_or_system, str):
        default_seed = 0
        kwargs = {"system": experiment_or_system}
    else:
        raise TypeError(
            "expected a ccrl.Experiment or a system as RON text such as 'CarFollowing(())', "
            f"got {type(experiment_or_system).__name__}"
        )
    return _ccrl.EnvCore(
        initial=initial,
        horizon=horizon,
        num_envs=num_envs,
        seed=default_seed if seed is None else seed,
        autoreset=autoreset,
        noise=noise,
        **kwargs,
    )


def _spaces(core: _ccrl.EnvCore) -> tuple[spaces.Box, spaces.Box]:
    observation = spaces.Box(-np.inf, np.inf, shape=(core.state_dim,), dtype=np.float64)
    action = spaces.Box(core.action_low, core.action_high, dtype=np.float64)
    return observation, action


class CcrlEnv(gymnasium.Env):
    """One copy of a ccrl plant as a gymnasium environment."""

    metadata = {"render_modes": []}

    def __init__(self, core: _ccrl.EnvCore) -> None:
        self._core = core
        self.observation_space, self.action_space = _spaces(core)
        self.horizon = core.horizon

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """A new episode; ``seed`` restarts the noise stream."""
        super().reset(seed=seed)
        obs, h = self._core.reset(seed)
        return obs[0], {"h": float(h[0])}

    def step(self, action: np.ndarray):
        """One step: ``(obs, reward, terminated, truncated, info)``."""
        obs, reward, terminated, truncated, h, clipped = self._core.step(action)
        info = {"h": float(h[0]), "cost": float(h[0] >= 0.0), "action_clipped": clipped}
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def model_jacobians(self, obs: np.ndarray, action: np.ndarray, noise: np.ndarray | None = None):
        """Exact ``df/ds``, ``df/da``, ``dh/ds`` (and ``dr/ds``, ``dr/da``) at
        ``(obs, action, noise)`` by dual numbers; ``noise`` is 0 by default."""
        return self._core.model_jacobians(obs, action, noise)


class CcrlVectorEnv(VectorEnv):
    """``num_envs`` copies of a ccrl plant stepped together in Rust, on one
    noise stream. Copies whose episode ended restart at the next step
    (gymnasium's next-step autoreset), with reward 0."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, core: _ccrl.EnvCore) -> None:
        self._core = core
        self.num_envs = core.num_envs
        self.single_observation_space, self.single_action_space = _spaces(core)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.horizon = core.horizon

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        """New episodes for every copy; ``seed`` (one int: one stream serves
        all copies) restarts the noise stream."""
        if isinstance(seed, (list, tuple)):
            raise ValueError("seed: one noise stream serves every copy; pass one int, not a list")
        super().reset(seed=seed)
        obs, h = self._core.reset(seed)
        return obs, {"h": h, "_h": np.ones(self.num_envs, dtype=bool)}

    def step(self, actions: np.ndarray):
        """One step of every copy: arrays of observations, rewards,
        terminated, truncated, and ``info`` with ``h`` and ``cost``."""
        obs, reward, terminated, truncated, h, clipped = self._core.step(actions)
        mask = np.ones(self.num_envs, dtype=bool)
        info = {"h": h, "cost": (h >= 0.0).astype(np.float64), "_h": mask, "_cost": mask, "action_clipped": clipped}
        return obs, reward, terminated, truncated, info

    def model_jacobians(self, obs: np.ndarray, action: np.ndarray, noise: np.ndarray | None = None):
        """Exact ``df/ds``, ``df/da``, ``dh/ds`` of one copy (see ``CcrlEnv``)."""
        return self._core.model_jacobians(obs, action, noise)


def make_env(
    experiment_or_system: ExperimentOrSystem,
    horizon: int | None = None,
    seed: int | None = None,
    *,
    initial: str | None = None,
    noise: str = "env",
) -> CcrlEnv:
    """A gymnasium environment of the plant of an experiment, or of a system
    given as RON text (``"CarFollowing(())"``, ``"LinearGaussian((...))"``;
    it then needs ``initial``, RON text such as
    ``"UniformBox(low: [4.0, 5.0, 5.0], high: [6.0, 7.0, 7.0])"``, and
    ``horizon``). ``horizon`` defaults to the experiment's evaluation
    horizon and ``seed`` to its seed. ``noise="eval_safety"`` or
    ``"eval_reward"`` replays the streams of ``ccrl.evaluate``'s first chunk."""
    return CcrlEnv(_core(experiment_or_system, horizon, seed, initial, 1, False, noise))


def make_vector_env(
    experiment_or_system: ExperimentOrSystem,
    num_envs: int,
    horizon: int | None = None,
    seed: int | None = None,
    *,
    initial: str | None = None,
    noise: str = "env",
) -> CcrlVectorEnv:
    """``num_envs`` copies as a gymnasium vector environment (arguments as
    for ``make_env``). With ``noise="eval_safety"``, ``num_envs`` at most
    the experiment's ``evaluation.chunk_size`` and the policy's actions, the
    first episode of every copy is the trajectory ``ccrl.evaluate`` simulates."""
    return CcrlVectorEnv(_core(experiment_or_system, horizon, seed, initial, num_envs, True, noise))
