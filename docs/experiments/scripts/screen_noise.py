"""How noisy a yardstick screen is (any_floor.md, "How much a screen can tell").

Reads the cells of ``shoslif-sim run`` result directories (``RUN_DIR/cells/*.json``, any
settings, any worlds) and prints, over the cells driven on 5 drive seeds:

* the failures per cell (of 25 laps), their mean and variance: a Poisson count has variance
  equal to its mean;
* the share of each cell's failures at its most failed place (failures within 1 m of arc
  length of each other are one place), over all cells;
* the residual variance of the failures per cell once an additive effect of each run (its
  setting) and of each world and teaching seed is fitted (least squares), and from it the
  standard deviation of the difference between two settings' totals over n cells each.

    .venv/bin/python docs/experiments/scripts/screen_noise.py results/NAME/RUN ...
"""

import glob
import json
import math
import sys
from pathlib import Path

import numpy as np

PLACE_M = 1.0


def cells(run_dirs):
    for d in run_dirs:
        run = Path(d).parent.name  # results/<experiment>/<run id>
        for f in sorted(glob.glob(str(Path(d) / "cells" / "*.json"))):
            cell = json.loads(Path(f).read_text())
            r = cell["result"]["drives"]["randomised"]
            if len(r["by_drive_seed"]) != 5:
                continue
            world, _, seed = Path(f).stem.split("__")
            yield run, world, seed, [x["s_m"] for x in r["failures"]]


def most_failed_place(s_m) -> int:
    """How many failures lie at the cell's most failed place (chains within PLACE_M)."""
    best = run = 0
    last = -math.inf
    for s in sorted(s_m):
        run = run + 1 if s - last <= PLACE_M else 1
        best, last = max(best, run), s
    return best


def main(run_dirs) -> None:
    rows = list(cells(run_dirs))
    n = np.array([len(s) for *_, s in rows], float)
    top = sum(most_failed_place(s) for *_, s in rows)
    runs = sorted({r[0] for r in rows})
    places = sorted({(r[1], r[2]) for r in rows})
    X = np.zeros((len(rows), len(runs) + len(places)))
    for i, (run, world, seed, _) in enumerate(rows):
        X[i, runs.index(run)] = X[i, len(runs) + places.index((world, seed))] = 1
    coef, _, rank, _ = np.linalg.lstsq(X, n, rcond=None)
    resid = float(((n - X @ coef) ** 2).sum() / (len(n) - rank))
    print(f"cells {len(rows)} (runs {len(runs)}, world and teaching seed pairs {len(places)})")
    print(f"failures per cell: mean {n.mean():.2f}, variance {n.var(ddof=1):.1f}")
    print(f"  sorted: {sorted(int(v) for v in n)}")
    print(f"at each cell's most failed place: {top} of {int(n.sum())} ({top / n.sum():.0%})")
    print(f"residual variance per cell (run and world-seed effects fitted): {resid:.1f}")
    for k in (3, 6, 9, 20):
        print(f"  sd of a difference of two {k}-cell totals: {math.sqrt(2 * k * resid):.1f} laps")


if __name__ == "__main__":
    main(sys.argv[1:])
