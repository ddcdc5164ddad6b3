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


def save_figure(fig, path: str | Path, dpi: int = 100) -> str:
    import matplotlib.pyplot as plt

    path = Path(path)
    try:
        with atomic_file(path) as f:
            fig.savefig(f, dpi=dpi, format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return str(path)
