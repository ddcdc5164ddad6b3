"""Thesis chapter 3 (on-line incremental learning): Table 3.1, Fig. 3.5 and Fig. 3.8.

* Table 3.1: macro and micro nodes per level after learning about 180 accepted images of a
  teaching drive (P1 = 50, P2 = 10).
* Fig. 3.5: heading errors on a disjoint test set of straight and corner images: the single
  path, P competitive paths, and a linear search over all accepted images.
* Fig. 3.8 (and 3.4): the learning time of each accepted sample for ILA0, ILA1 and ILA2 when
  400 samples are always accepted (P1 = 150, P2 = 30), from ``bench_incremental``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from shoslif_sim.agent import IncrementalAgent
from shoslif_sim.envs import CorridorEnv, Driver
from shoslif_sim.ila import IncrementalRPT
from shoslif_sim.preprocess import Preprocessor

from .report import save_figure, write_json, write_table

THESIS = {
    "table_3_1": {
        "macro_per_level": [1, 2, 4, 2, 0, 0, 0],
        "micro_per_level": [0, 0, 0, 6, 16, 20, 4],
        "accepted": 180,
        "macro": 9,
        "micro": 46,
        "nodes": 55,
        "levels": 7,
    },
    "fig_3_8": {
        "ila0_max_s": 7.3,
        "ila1_max_s": 1.1,
        "ila2_max_s": 0.9,
        "machine": "SPARC-20/model61",
        "P1": 150,
        "P2": 30,
        "n": 400,
    },
    "fig_3_5": {"test_images": 328, "straight": 195, "corner": 133, "accepted": 180},
}
ARTEFACTS = ("table-3.1", "fig-3.5", "fig-3.8")


def teaching_drive(
    world: str,
    target: int,
    seed: int,
    tolerance_deg: float = 3.0,
    P1: int = 50,
    P2: int = 10,
    max_laps: int = 6,
) -> IncrementalAgent:
    """Teacher drives, every frame learned or rejected, until ``target`` are accepted."""
    agent = IncrementalAgent(P1=P1, P2=P2, tolerance_deg=tolerance_deg, random_state=seed)
    env = CorridorEnv(world)
    try:
        for lap in range(max_laps):
            obs, info = env.reset(seed=seed + lap)
            drv = Driver(
                env.teacher, np.random.default_rng(seed + lap), 1.0 / env.config.physics.control_hz
            )
            while True:
                agent.learn(obs, info["teacher_correction_deg"], info["teacher_speed_mps"])
                if agent.tree_.n_ >= target:
                    return agent
                a = drv.command(info["teacher_correction_deg"], info["teacher_speed_mps"])
                obs, _, term, trunc, info = env.step(np.array(a, np.float32))
                if term or trunc:
                    break
    finally:
        env.close()
    return agent


def test_images(world: str, seed: int, n_straight: int, n_corner: int):
    """Frames of another teacher drive: (images, headings, is_corner)."""
    env = CorridorEnv(world)
    imgs, heads, corner = [], [], []
    try:
        obs, info = env.reset(seed=seed)
        drv = Driver(env.teacher, np.random.default_rng(seed), 1.0 / env.config.physics.control_hz)
        while True:
            imgs.append(obs.copy())
            heads.append(info["teacher_correction_deg"])
            corner.append(info["state"] != 0)
            a = drv.command(info["teacher_correction_deg"], info["teacher_speed_mps"])
            obs, _, term, trunc, info = env.step(np.array(a, np.float32))
            if term or trunc:
                break
    finally:
        env.close()
    imgs, heads, corner = np.array(imgs), np.array(heads), np.array(corner)
    rng = np.random.default_rng(seed)
    s_idx = rng.choice(np.nonzero(~corner)[0], min(n_straight, int((~corner).sum())), False)
    c_idx = rng.choice(np.nonzero(corner)[0], min(n_corner, int(corner.sum())), False)
    idx = np.sort(np.concatenate([s_idx, c_idx]))
    return imgs[idx], heads[idx], corner[idx]


def table_3_1(agent: IncrementalAgent, out: Path) -> dict[str, Any]:
    st = agent.tree_.stats()
    th = THESIS["table_3_1"]
    n = max(st["levels"], th["levels"])

    def at(lst, i):
        return lst[i] if i < len(lst) else 0

    rows = [
        [
            i,
            at(st["macro_per_level"], i),
            at(st["micro_per_level"], i),
            at(st["nodes_per_level"], i),
            at(th["macro_per_level"], i),
            at(th["micro_per_level"], i),
            at(th["macro_per_level"], i) + at(th["micro_per_level"], i),
        ]
        for i in range(n)
    ]
    rows.append(
        ["total", st["macro"], st["micro"], st["nodes"], th["macro"], th["micro"], th["nodes"]]
    )
    files = write_table(
        out / "table_3_1",
        [
            "level",
            "macro (ours)",
            "micro (ours)",
            "nodes (ours)",
            "macro (thesis)",
            "micro (thesis)",
            "nodes (thesis)",
        ],
        rows,
        title=f"Table 3.1: the incremental tree after {st['accepted']} "
        f"accepted images (of {st['seen']} seen), P1 = "
        f"{agent.P1}, P2 = {agent.P2}",
    )
    res = {"ours": st, "thesis": th, "files": files}
    write_json(out / "table_3_1.json", res)
    return res


def fig_3_5(
    agent: IncrementalAgent, out: Path, world: str, seed: int, P: int = 4, quick: bool = False
) -> dict[str, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    th = THESIS["fig_3_5"]
    scale = 0.5 if quick else 1.0
    imgs, truth, corner = test_images(
        world, seed + 5000, int(th["straight"] * scale), int(th["corner"] * scale)
    )
    X = Preprocessor(agent.view, agent.normalize).transform(imgs)
    t = agent.tree_
    # the heading of the best match: down one path, among P competitive leaves, or among all
    preds = {
        "single path": [t.y_[t.retrieve(x, k=1)[0][0], 0] for x in X],
        f"{P} competitive paths": [t.y_[t.retrieve(x, k=P)[0][0], 0] for x in X],
        "linear search (all accepted)": [t.y_[t.retrieve(x, linear=True)[0][0], 0] for x in X],
    }
    bins = np.arange(0, 32.5, 2.5)
    fig, axs = plt.subplots(1, 3, figsize=(12, 3.6), sharey=True)
    res = {}
    for ax, (name, p) in zip(axs, preds.items()):
        e = np.abs(np.array(p) - truth)
        ax.hist(np.minimum(e, bins[-1] - 1e-6), bins=bins, color="#4a7bb7", edgecolor="k")
        ax.set_title(f"{name}\nmean {e.mean():.2f} deg", fontsize=9)
        ax.set_xlabel("|heading error| (deg)")
        res[name] = {
            "mean_deg": round(float(e.mean()), 3),
            "median_deg": round(float(np.median(e)), 3),
            "within_5_deg": round(float(np.mean(e <= 5)), 3),
        }
    axs[0].set_ylabel("test images")
    fig.suptitle(
        f"Fig. 3.5: {len(truth)} test images ({int((~corner).sum())} straight, "
        f"{int(corner.sum())} corner), tree of {t.n_} accepted images",
        fontsize=9,
    )
    fig.tight_layout()
    result = {
        "errors": res,
        "test_images": int(len(truth)),
        "straight": int((~corner).sum()),
        "corner": int(corner.sum()),
        "png": save_figure(fig, out / "fig_3_5.png"),
        "thesis": "P competitive paths do better than the single path; linear search "
        "over all accepted images best (Fig. 3.5, qualitative)",
    }
    write_json(out / "fig_3_5.json", result)
    return result


def bench_incremental(
    n: int = 400,
    P1: int = 150,
    P2: int = 30,
    n_large: int = 10_000,
    repeats: int = 3,
    seed: int = 0,
    figure: str | Path | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """The timing experiment of section 3.5 (Fig. 3.8): samples always accepted."""
    from .imagebank import corridor_images

    bank = corridor_images(max(n, n_large), seed=seed, progress=progress)
    X = Preprocessor("global", "zscore").transform(bank.image).astype(np.float64)
    y = np.arange(len(X), dtype=np.float64)  # distinct outputs: every sample accepted
    records = {}
    for variant in ("ila0", "ila1", "ila2"):
        runs = []
        for _ in range(repeats):
            m = IncrementalRPT(P1=P1, P2=P2, variant=variant, tolerance=0.5, random_state=seed)
            m.fit(X[:n], y[:n])
            assert m.n_ == n, "every sample must be accepted"
            runs.append(np.array(m.times_ms_))
        records[variant] = np.min(runs, axis=0)  # per sample, the least-disturbed run
    t0 = time.perf_counter()
    big = IncrementalRPT(P1=P1, P2=P2, variant="ila2", tolerance=0.5, random_state=seed)
    big.fit(X[:n_large], y[:n_large])
    big_s = time.perf_counter() - t0
    large = np.array(big.times_ms_)
    out = {"n": n, "P1": P1, "P2": P2, "repeats": repeats, "d": int(X.shape[1])}
    for v, rec in records.items():
        out[f"{v}_max_ms"] = round(float(rec.max()), 3)
        out[f"{v}_median_ms"] = round(float(np.median(rec)), 3)
        out[f"{v}_argmax"] = int(rec.argmax())
    out.update(
        n_large=int(big.n_),
        ila2_median_ms_large=round(float(np.median(large)), 3),
        ila2_max_ms_large=round(float(large.max()), 3),
        ila2_p99_ms_large=round(float(np.percentile(large, 99)), 3),
        ila2_large_total_s=round(big_s, 2),
        thesis=THESIS["fig_3_8"],
    )
    if figure:
        out["figure"] = plot_times(records, large, figure, P1, P2)
    return out


def plot_times(records, large, path, P1, P2) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 4, figsize=(16, 3.6))
    for ax, (v, rec) in zip(axs, records.items()):
        ax.plot(np.arange(1, len(rec) + 1), rec, lw=0.7)
        ax.set_title(
            f"{v.upper()}: max {rec.max():.1f} ms, median {np.median(rec):.2f} ms", fontsize=9
        )
        ax.set_xlabel("accepted sample")
        ax.set_ylabel("learning time (ms)")
    axs[3].plot(np.arange(1, len(large) + 1), large, lw=0.3)
    axs[3].set_title(f"ILA2, {len(large)} samples: median {np.median(large):.2f} ms", fontsize=9)
    axs[3].set_xlabel("accepted sample")
    fig.suptitle(
        f"Fig. 3.8: time to learn each accepted sample (P1 = {P1}, P2 = {P2})", fontsize=9
    )
    fig.tight_layout()
    return save_figure(fig, path)


def reproduce_chapter3(
    out: str | Path,
    artefacts=ARTEFACTS,
    seed: int = 0,
    quick: bool = False,
    world: str = "eb2_corner",
) -> dict[str, Any]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    res: dict[str, Any] = {}
    agent = None
    if "table-3.1" in artefacts or "fig-3.5" in artefacts:
        agent = teaching_drive(world, 90 if quick else 180, seed)
    if "table-3.1" in artefacts:
        res["table-3.1"] = table_3_1(agent, out)
    if "fig-3.5" in artefacts:
        res["fig-3.5"] = fig_3_5(agent, out, world, seed, quick=quick)
    if "fig-3.8" in artefacts:
        b = bench_incremental(
            n=200 if quick else 400,
            P1=75 if quick else 150,
            P2=15 if quick else 30,
            n_large=1000 if quick else 10_000,
            repeats=1 if quick else 3,
            seed=seed,
            figure=out / "fig_3_8.png",
        )
        write_json(out / "fig_3_8.json", b)
        res["fig-3.8"] = b
    write_json(out / "results.json", res)
    return res
