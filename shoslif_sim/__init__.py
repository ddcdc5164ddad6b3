"""SHOSLIF-N: the learners of the thesis, and the namespace of the whole project.

The learners (this package's own modules; numpy, numba and scikit-learn, no simulator, no
torch): the recursive partition tree ``RPTRegressor`` (chapter 2), the incremental tree
``IncrementalRPT`` (chapter 3), the stochastic tree ``SRPTRegressor`` (chapter 4), each a
scikit-learn regressor over feature vectors, and the agents built on them.  The rest of the
project lives beneath this namespace: ``shoslif_sim.worlds``, ``shoslif_sim.envs``,
``shoslif_sim.baselines`` and ``shoslif_sim.experiments``; none of the learners imports them.

The learners are loaded on first use (``from shoslif_sim import RPTRegressor``), so that
importing ``shoslif_sim.worlds`` or ``shoslif_sim.envs`` does not load numba.
"""

from __future__ import annotations

import importlib

from .data import SampleBatch
from .vocabulary import STATE_NAMES, Command, Pose2D

_LAZY = {
    "RPTRegressor": ".rpt",
    "IncrementalRPT": ".ila",
    "SRPTRegressor": ".srpt",
    "FlatSearch": ".flat",
    "Preprocessor": ".preprocess",
    "MEFAgent": ".agent",
    "MDFAgent": ".agent",
    "IncrementalAgent": ".agent",
    "StateAgent": ".state_agent",
    "make_agent": ".registry",
    "load_agent": ".registry",
    "register_agent": ".registry",
}

__all__ = ["SampleBatch", "STATE_NAMES", "Command", "Pose2D", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
