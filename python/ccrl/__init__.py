"""ccrl from Python: train chance-constrained policies, load and evaluate
them (or any Python callable) with ccrl's Monte Carlo evidence, and use
ccrl's plants as gymnasium environments.

Everything runs in ccrl's Rust library crates through the ``ccrl._ccrl``
extension; this package adds the gymnasium classes and run folders.
"""

from ccrl._ccrl import (
    CcrlError,
    Evaluation,
    Experiment,
    Policy,
    evaluate,
    load_policy,
)
from ccrl.env import CcrlEnv, CcrlVectorEnv, make_env, make_vector_env
from ccrl.run import Run, train

__all__ = [
    "CcrlEnv",
    "CcrlError",
    "CcrlVectorEnv",
    "Evaluation",
    "Experiment",
    "Policy",
    "Run",
    "evaluate",
    "load_policy",
    "make_env",
    "make_vector_env",
    "train",
]
