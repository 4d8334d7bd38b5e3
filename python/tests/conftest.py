"""Shared fixtures: a tiny experiment (seconds to train), its run folder,
and the CLI binary that the Python results are compared with."""

import os
import shutil
from pathlib import Path

import pytest

import ccrl

REPO = Path(__file__).resolve().parents[2]

TINY = """(
    name: "tiny",
    seed: 7,
    system: CarFollowing(()),
    initial: UniformBox(low: [4.0, 5.0, 5.0], high: [6.0, 7.0, 7.0]),
    algorithm: Ccac((
        delta: 0.1, trajectories: 128, horizon: 20, gamma: 0.98, eta: 10.0,
        weighting: Relative,
        actor: (hidden: [16, 16], activation: Relu),
        critic: (hidden: [16, 16], activation: Relu),
        actor_lr: Constant(1e-3), critic_lr: Constant(1e-3),
        stop: (max_iterations: 4),
    )),
    evaluation: (trajectories: 400, reward_steps: 60, reward_trajectories: 120, chunk_size: 1000),
)"""


@pytest.fixture(scope="session")
def tiny() -> ccrl.Experiment:
    return ccrl.Experiment.from_str(TINY, "tiny.ron")


@pytest.fixture(scope="session")
def run(tiny, tmp_path_factory) -> ccrl.Run:
    return ccrl.train(tiny, out=tmp_path_factory.mktemp("runs") / "tiny", progress=False)


@pytest.fixture(scope="session")
def cli() -> str:
    """The `ccrl-cli` binary: $CCRL_CLI, or the workspace's release build."""
    path = os.environ.get("CCRL_CLI") or str(REPO / "target" / "release" / "ccrl-cli")
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        pytest.skip(f"ccrl-cli not built at {path} (cargo build --release -p ccrl-cli)")
    return path


@pytest.fixture
def copy_of(tmp_path):
    """A copy of a run folder, so a CLI command may rewrite its files."""

    def copy(run: ccrl.Run) -> Path:
        target = tmp_path / run.path.name
        shutil.copytree(run.path, target)
        return target

    return copy
