"""Benchmark of the Python package, in one run, medians of repeated timings:

1. vector-env throughput at 4096 copies: ``ccrl.make_vector_env`` against a
   pure-Python gymnasium implementation of the same car-following plant
   (below, written for this benchmark) in ``gymnasium.vector.SyncVectorEnv``;
2. batched policy inference from Python at 8192 states;
3. single-observation ``policy(obs)``.

The policy is a 2x64 ReLU actor, the paper's size, from a run folder
(``--run DIR``) or from a one-iteration run trained here. No numbers are
asserted; they are printed.

    python python/benchmarks/bench.py [--run DIR] [--envs 4096] [--batch 8192]
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from pathlib import Path

import gymnasium
import numpy as np
from gymnasium import spaces

import ccrl

REPO = Path(__file__).resolve().parents[2]


class PyCarFollowing(gymnasium.Env):
    """The stochastic car-following plant of the CCAC paper in plain Python:
    ``s = [v_e, v_f, eps]``, ``s' = A s + B a + D xi`` with T = 0.1, noise
    ``xi ~ N(0, 1)`` truncated to (-5, 5), reward ``0.2 v_e - 0.05 eps``,
    ``h(s) = 2 - eps``, the same spaces and episode length as ccrl's."""

    metadata = {"render_modes": []}

    def __init__(self, horizon: int = 80) -> None:
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float64)
        self.action_space = spaces.Box(np.array([-4.0]), np.array([3.0]), dtype=np.float64)
        self.horizon = horizon
        self.dt = 0.1

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.np_random.uniform([4.0, 5.0, 5.0], [6.0, 7.0, 7.0])
        self.t = 0
        return self.state.copy(), {"h": 2.0 - self.state[2]}

    def _noise(self) -> float:
        while True:
            x = self.np_random.standard_normal()
            if -5.0 < x < 5.0:
                return x

    def step(self, action):
        a = min(max(float(action[0]), -4.0), 3.0)
        v_e, v_f, gap = self.state
        reward = 0.2 * v_e - 0.05 * gap
        xi = self._noise()
        self.state = np.array([v_e + a * self.dt, v_f, gap + (v_f - v_e) * self.dt + xi * self.dt])
        self.t += 1
        h = 2.0 - self.state[2]
        info = {"h": h, "cost": float(h >= 0.0)}
        return self.state.copy(), reward, False, self.t >= self.horizon, info


def median_seconds(fn, repeats: int, inner: int = 1, clock=time.perf_counter) -> float:
    """Median over ``repeats`` timings of ``inner`` calls of ``fn``, per call,
    on ``clock`` (wall time by default)."""
    times = []
    for _ in range(repeats):
        start = clock()
        for _ in range(inner):
            fn()
        times.append((clock() - start) / inner)
    return statistics.median(times)


def vector_env_steps_per_second(env, num_envs: int, repeats: int) -> float:
    env.reset(seed=0)
    actions = np.zeros((num_envs, 1))
    env.step(actions)
    return num_envs / median_seconds(lambda: env.step(actions), repeats)


def benchmark_policy(run_dir: Path | None) -> ccrl.Policy:
    if run_dir is not None:
        return ccrl.load_policy(run_dir)
    experiment = ccrl.Experiment.load(str(REPO / "experiments" / "car_following_ccac_90.ron"))
    text = experiment.to_ron()
    text = text.replace("max_iterations: 1000", "max_iterations: 1").replace("trajectories: 8192", "trajectories: 256")
    text = text.replace("trajectories: 100000", "trajectories: 1000").replace("reward_trajectories: 10000", "reward_trajectories: 100")
    out = Path(tempfile.mkdtemp()) / "bench_policy"
    ccrl.train(ccrl.Experiment.from_str(text, "bench"), out=out, progress=False)
    return ccrl.load_policy(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, help="a run folder whose policy to time")
    parser.add_argument("--envs", type=int, default=4096)
    parser.add_argument("--batch", type=int, default=8192)
    args = parser.parse_args()

    experiment = ccrl.Experiment.load(str(REPO / "experiments" / "car_following_ccac_90.ron"))
    rust_env = ccrl.make_vector_env(experiment, args.envs, seed=0)
    rust = vector_env_steps_per_second(rust_env, args.envs, repeats=200)
    python_env = gymnasium.vector.SyncVectorEnv([lambda: PyCarFollowing() for _ in range(args.envs)])
    python = vector_env_steps_per_second(python_env, args.envs, repeats=15)

    policy = benchmark_policy(args.run)
    states = np.random.default_rng(0).uniform([4.0, 5.0, 5.0], [6.0, 7.0, 7.0], size=(args.batch, 3))
    policy(states)
    batch = median_seconds(lambda: policy(states), repeats=101)
    # CPU time of all threads: what the batch costs when the host is shared
    # and wall time waits for a core.
    batch_cpu = median_seconds(lambda: policy(states), repeats=101, clock=time.process_time)
    policy(states, precision="f32")
    batch32 = median_seconds(lambda: policy(states, precision="f32"), repeats=101)
    one = states[0].copy()
    single = median_seconds(lambda: policy(one), repeats=31, inner=10_000)

    print(f"vector env, {args.envs} copies: ccrl {rust / 1e6:.2f} M steps/s, pure Python {python / 1e3:.1f} k steps/s, "
          f"ratio {rust / python:.0f}x (target >= 50x)")
    print(f"batched policy({args.batch} states): median {batch * 1e3:.3f} ms wall, {batch_cpu * 1e3:.3f} ms CPU "
          f"over all threads (target <= 1 ms wall)")
    print(f"batched policy({args.batch} states, precision=\"f32\"): median {batch32 * 1e3:.3f} ms wall")
    print(f"single policy(obs): median {single * 1e6:.2f} us (target <= 5 us)")
    if not math.isfinite(rust / python):
        raise SystemExit("timing failed")


if __name__ == "__main__":
    main()
