"""Baselines of the thesis's comparisons (sections 2.4.6, 2.7, 4.6): an ALVINN-style MLP, a
ROBIN-style RBF network and ELVIS, as agents of DESIGN.md.

``AGENTS`` maps an agent name to a factory (``factory(**params)`` -> an unfitted agent with
``set_params``); ``LOADERS`` maps a model file's kind to the class whose ``load`` reads it.
torch is imported only when a perceptron is trained.
"""

from __future__ import annotations

from .agents import ALVINNAgent, BaselineAgent, ELVISAgent, ROBINAgent
from .coding import GaussianCode
from .elvis import ELVIS
from .mlp import MLPStateClassifier, Perceptron
from .rbf import RBFNetwork, RBFStateClassifier, ols_select

AGENTS = {
    "alvinn": lambda **p: ALVINNAgent(**p),
    "robin": lambda **p: ROBINAgent(**p),
    "elvis": lambda **p: ELVISAgent(**p),
}
LOADERS = {"agent/alvinn": ALVINNAgent, "agent/robin": ROBINAgent, "agent/elvis": ELVISAgent}

__all__ = [
    "AGENTS",
    "LOADERS",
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
