"""Samples of teacher drives (DESIGN.md, Sample), as arrays: the learners' input format.

A :class:`SampleBatch` holds one row per frame: the raw camera image, the previous and
current state labels (codes of the six-state model, thesis Fig. 4.4 / Table B.1), the
teacher's corrected heading and speed, the pose, and where the frame came from.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, fields

import numpy as np

from .vocabulary import IMAGE_SHAPE, N_STATES

FIELD_DTYPES = {
    "image": np.uint8,
    "prev_state": np.int8,
    "state": np.int8,
    "heading_correction_deg": np.float32,
    "speed_mps": np.float32,
    "pose": np.float64,
    "world": np.str_,
    "episode": np.int32,
    "step": np.int32,
    "t_s": np.float64,
}


@dataclass
class SampleBatch:
    image: np.ndarray  # (n, rows, cols) or (n, rows, cols, 3) uint8
    prev_state: np.ndarray  # (n,) int8
    state: np.ndarray  # (n,) int8
    heading_correction_deg: np.ndarray  # (n,) float32
    speed_mps: np.ndarray  # (n,) float32
    pose: np.ndarray  # (n, 3) float64: x_m, y_m, yaw_rad
    world: np.ndarray  # (n,) str
    episode: np.ndarray  # (n,) int32
    step: np.ndarray  # (n,) int32
    t_s: np.ndarray  # (n,) float64

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            dt = FIELD_DTYPES[f.name]
            arr = np.asarray(v, dtype=dt) if dt is not np.str_ else np.asarray(v).astype(str)
            setattr(self, f.name, arr)
        self.validate()

    def validate(self) -> None:
        """Refuse inconsistent batches with a message naming the field."""
        n = len(self.image)
        if self.image.ndim not in (3, 4):
            raise ValueError(f"image: expected (n, rows, cols[, 3]); got shape {self.image.shape}")
        for f in fields(self):
            v = getattr(self, f.name)
            if len(v) != n:
                raise ValueError(f"{f.name}: {len(v)} rows but image has {n}")
        if self.pose.shape != (n, 3):
            raise ValueError(f"pose: expected shape ({n}, 3); got {self.pose.shape}")
        for name in ("prev_state", "state"):
            v = getattr(self, name)
            if n and (v.min() < 0 or v.max() >= N_STATES):
                raise ValueError(f"{name}: state codes must be in 0..5; got {v.min()}..{v.max()}")
        for name in ("heading_correction_deg", "speed_mps", "pose", "t_s"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"{name}: contains NaN or infinite values")

    def __len__(self) -> int:
        return len(self.image)

    def __getitem__(self, idx) -> SampleBatch:
        idx = np.arange(len(self))[idx] if not isinstance(idx, np.ndarray) else idx
        return SampleBatch(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    def as_dict(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def image_shape(self) -> tuple[int, ...]:
        return tuple(self.image.shape[1:])

    @staticmethod
    def concatenate(batches: Iterable[SampleBatch]) -> SampleBatch:
        batches = list(batches)
        if not batches:
            raise ValueError("nothing to concatenate")
        return SampleBatch(
            **{
                f.name: np.concatenate([getattr(b, f.name) for b in batches])
                for f in fields(SampleBatch)
            }
        )

    @staticmethod
    def empty(image_shape: tuple[int, ...] = IMAGE_SHAPE) -> SampleBatch:
        n = 0
        return SampleBatch(
            np.zeros((n, *image_shape), np.uint8),
            np.zeros(n),
            np.zeros(n),
            np.zeros(n),
            np.zeros(n),
            np.zeros((n, 3)),
            np.zeros(n, str),
            np.zeros(n),
            np.zeros(n),
            np.zeros(n),
        )

    def state_counts(self) -> dict[str, int]:
        c = np.bincount(self.state.astype(int), minlength=N_STATES)
        return {str(i): int(c[i]) for i in range(N_STATES)}


def draw_per_class(labels, per_class: int, rng: np.random.Generator, n_classes: int) -> np.ndarray:
    """Indices of ``per_class`` samples of each class 0..n_classes-1 drawn without replacement
    (all of a class that has fewer), each class's in increasing order, class by class: the
    thesis's sets of so many images a heading class (section 2.7's Set 1, Set 3)."""
    labels = np.asarray(labels)
    parts = []
    for k in range(n_classes):
        members = np.nonzero(labels == k)[0]
        parts.append(np.sort(rng.choice(members, min(per_class, len(members)), replace=False)))
    return np.concatenate(parts).astype(np.int64)
