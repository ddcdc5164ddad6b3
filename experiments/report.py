"""Writing results: tables as Markdown and CSV, numbers as JSON, atomically."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shoslif_sim.io import atomic_file


def atomic_write_text(path: str | Path, text: str) -> Path:
    with atomic_file(path, "w") as f:
        f.write(text)
    return Path(path)


def _plain(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_json(path: str | Path, data: Any) -> Path:
    return atomic_write_text(path, json.dumps(data, indent=1, default=_plain) + "\n")


def write_table(
    stem: str | Path,
    header: Sequence[str],
    rows: Sequence[Sequence[Any]],
    title: str = "",
    note: str = "",
) -> dict[str, str]:
    """``stem``.md and ``stem``.csv for one table; returns both paths."""
    stem = Path(stem)
    fmt = [str(h) for h in header]
    md = [f"### {title}", ""] if title else []
    md += ["| " + " | ".join(fmt) + " |", "|" + "---|" * len(fmt)]
    for r in rows:
        md.append("| " + " | ".join("" if v is None else str(v) for v in r) + " |")
    if note:
        md += ["", note]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(fmt)
    for r in rows:
        w.writerow(["" if v is None else v for v in r])
    md_path = atomic_write_text(stem.with_suffix(".md"), "\n".join(md) + "\n")
    csv_path = atomic_write_text(stem.with_suffix(".csv"), buf.getvalue())
    return {"markdown": str(md_path), "csv": str(csv_path)}


def pyplot():
    """matplotlib's pyplot on the Agg backend (no display needed): for every figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path, dpi: int = 100) -> str:
    import matplotlib.pyplot as plt

    path = Path(path)
    try:
        with atomic_file(path) as f:
            fig.savefig(f, dpi=dpi, format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return str(path)


def save_gif(frames, path: str | Path, fps: float) -> str:
    """An animated GIF of RGB or grey uint8 ``frames``, written atomically."""
    from PIL import Image

    images = [Image.fromarray(np.asarray(f, np.uint8)) for f in frames]
    if not images:
        raise ValueError("a GIF needs at least one frame")
    with atomic_file(path) as f:
        images[0].save(
            f,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=int(1000 / fps),
            loop=0,
        )
    return str(path)


def annotated_view(image: np.ndarray, text: str, scale: int = 4) -> np.ndarray:
    """A camera view enlarged ``scale`` times (RGB) with a line of text under it."""
    import cv2

    img = np.asarray(image, np.uint8)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    big = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    band = np.zeros((18, big.shape[1], 3), np.uint8)
    cv2.putText(band, text, (3, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 0), 1, cv2.LINE_AA)
    return np.concatenate([big, band], axis=0)
