"""Baselines of the thesis's comparisons (sections 2.4.6, 2.7, 4.6): an ALVINN-style MLP, a
ROBIN-style RBF network and ELVIS, as agents of DESIGN.md (``alvinn``, ``robin``, ``elvis``,
registered through the ``shoslif_sim.agents`` entry points), and their models over feature
vectors.  torch is imported only when a perceptron is trained.
"""

from __future__ import annotations

from .agents import ALVINNAgent, BaselineAgent, ELVISAgent, ROBINAgent
from .coding import GaussianCode
from .elvis import ELVIS
from .mlp import MLPStateClassifier, Perceptron
from .rbf import RBFNetwork, RBFStateClassifier, ols_select

__all__ = [
    "ALVINNAgent",
    "ROBINAgent",
    "ELVISAgent",
    "BaselineAgent",
    "GaussianCode",
    "Perceptron",
    "MLPStateClassifier",
    "RBFNetwork",
    "RBFStateClassifier",
    "ELVIS",
    "ols_select",
]
