"""SHOSLIF-N: the learners of the thesis (numpy only; no simulator, no torch)."""

from .data import STATE_NAMES, SampleBatch

__all__ = ["SampleBatch", "STATE_NAMES"]
