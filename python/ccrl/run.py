"""Run folders: what ``ccrl.train`` (and ``ccrl-cli run``) writes, read back."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any, Union

import numpy as np

from ccrl import _ccrl

PathLike = Union[str, "os.PathLike[str]"]


class Run:
    """A run folder: ``summary.json``, ``metrics.csv``, ``policy.json``,
    ``experiment.ron`` and the plots, as ``ccrl-cli run`` writes them."""

    def __init__(self, path: PathLike) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise FileNotFoundError(f"run folder {self.path} does not exist")

    @property
    def summary(self) -> dict[str, Any]:
        """``summary.json``: evaluated safe probability, interval, reward, notes."""
        return json.loads((self.path / "summary.json").read_text())

    @property
    def metrics(self) -> Any:
        """``metrics.csv``, one row per iteration: a pandas DataFrame when
        pandas is installed, else a dict of numpy arrays by column."""
        columns = _read_columns(self.path / "metrics.csv")
        try:
            import pandas
        except ImportError:
            return columns
        return pandas.DataFrame(columns)

    @property
    def experiment(self) -> _ccrl.Experiment:
        """The experiment as the run saved it, defaults filled in."""
        return _ccrl.Experiment.load(str(self.path / "experiment.ron"))

    def policy(self) -> _ccrl.Policy:
        """The trained policy (``ccrl.load_policy`` of this folder)."""
        return _ccrl.load_policy(str(self.path))

    def __repr__(self) -> str:
        return f"Run({str(self.path)!r})"


def _read_columns(path: Path) -> dict[str, np.ndarray]:
    """The columns of a CSV file as float arrays (empty cells are NaN)."""
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = list(reader)
    values = np.full((len(rows), len(header)), np.nan)
    for i, row in enumerate(rows):
        for j, cell in enumerate(row):
            if cell != "":
                values[i, j] = float(cell)
    return {name: values[:, j].copy() for j, name in enumerate(header)}


def train(
    experiment: _ccrl.Experiment,
    out: PathLike | None = None,
    progress: bool = True,
    force: bool = False,
) -> Run:
    """Trains ``experiment`` (or evaluates an online controller) and writes
    the same folder as ``ccrl-cli run``: ``out``, by default
    ``results/<name>/``. Refuses a folder holding a run unless ``force``.
    The GIL is released while it trains."""
    folder = Path(out) if out is not None else Path("results") / experiment.name
    _ccrl.train_into(experiment, str(folder), progress=progress, force=force)
    return Run(folder)
