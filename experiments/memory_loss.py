"""Memory loss, the thesis's "flexibility problem" (section 4.6, Table 4.3): after learning
one floor, does learning another spoil the first?

A cell is one (agent, seed) of a :class:`MemoryLossConfig`: the agent learns world A (taught
on line, or trained on two teacher laps), then world B the same way on top: an on-line
learner is taught on B; a batch learner is given B's laps with ``partial_fit`` (the MLP goes
on back-propagating on B alone, the RBF network re-fits its output weights, or with
``grow_centres`` adds B's centres and re-fits on B, the batch tree rebuilds over both).
Before and after learning B, its heading error is measured on a held-out teacher lap of
each world (every frame in driving order, the mean |command - teacher's correction|).
Retention is A's error after over A's error before: 1 keeps A, more is forgetting.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .closed_loop import _fmt, interval
from .config import MemoryLossConfig, resolved
from .report import write_json, write_table

HELD_OUT_SEED = 500  # the held-out laps' seed is the cell's seed + this
HELD_OUT_SPACING_M = 0.5


def cells(config: MemoryLossConfig) -> list[dict]:
    data = resolved(config)
    return [
        {"id": f"{a.key}__s{seed}", "config": data, "agent": i, "seed": int(seed)}
        for i, a in enumerate(config.agents)
        for seed in config.seeds
    ]


def heading_error(agent, batch) -> float:
    """Mean |heading command - the teacher's correction| over a lap's frames, in order."""
    agent.reset_state()
    cmds = np.array([agent.act(img).heading_correction_deg for img in batch.image])
    return float(np.mean(np.abs(cmds - batch.heading_correction_deg.astype(np.float64))))


def _learn(agent, entry, config: MemoryLossConfig, world: str, seed: int, first: bool) -> dict:
    from shoslif_sim.envs.config import EnvConfig
    from shoslif_sim.protocols import CameraAware

    from .collect import cached_collection
    from .teach import teach

    t0 = time.perf_counter()
    if entry.how == "teach":
        teach(agent, world, config.teaching_for(entry), seed=seed, env_config=config.env)
        info = {"samples": agent.n_learned}
    else:
        d = config.data
        batch = cached_collection(world, d.laps, d.protocol, seed, d.spacing_m, False,
                                  config.env).load()  # fmt: skip
        (agent.fit if first else agent.partial_fit)(batch)
        if isinstance(agent, CameraAware):
            agent.remember_camera(EnvConfig.from_overrides(config.env).camera.model_dump())
        info = {"samples": len(batch)}
    info["seconds"] = round(time.perf_counter() - t0, 2)
    return info


def run_cell(cell: dict) -> dict:
    from shoslif_sim.registry import make_agent

    from .collect import cached_collection

    config = MemoryLossConfig.model_validate(cell["config"])
    entry, seed = config.agents[cell["agent"]], cell["seed"]
    held_out = {
        w: cached_collection(w, 1, "continuous", seed + HELD_OUT_SEED, HELD_OUT_SPACING_M,
                             False, config.env).load()
        for w in (config.world_a, config.world_b)
    }  # fmt: skip
    agent = make_agent(entry.name, entry.params, seed=seed)
    learned_a = _learn(agent, entry, config, config.world_a, seed, first=True)
    before = {w: heading_error(agent, b) for w, b in held_out.items()}
    learned_b = _learn(agent, entry, config, config.world_b, seed, first=False)
    after = {w: heading_error(agent, b) for w, b in held_out.items()}
    a, b = config.world_a, config.world_b
    return {
        "agent": entry.key,
        "seed": seed,
        "learned": {"a": learned_a, "b": learned_b},
        "a_before": before[a],
        "a_after": after[a],
        "retention": after[a] / before[a] if before[a] > 0 else None,
        "b_before": before[b],
        "b_after": after[b],
        "held_out_frames": {w: len(v) for w, v in held_out.items()},
    }


FIGURES = {
    "a_before": "A's error, A learned (deg)",
    "a_after": "A's error, then B learned (deg)",
    "retention": "retention (A after / before)",
    "b_before": "B's error before B (deg)",
    "b_after": "B's error, B learned (deg)",
}


def results(run: Path, config: MemoryLossConfig, outcomes: list[dict], wall_s: float) -> dict:
    done = [o["result"] for o in outcomes if o["status"] == "done"]
    table = []
    for a in (e.key for e in config.agents):
        mine = [r for r in done if r["agent"] == a]
        table.append({"agent": a, "seeds": len(mine),
                      **{k: interval([r[k] for r in mine]) for k in FIGURES}})  # fmt: skip
    rows = [[r["agent"], r["seeds"], *(_fmt(r[k]) for k in FIGURES)] for r in table]
    files = write_table(
        run / "memory_loss", ["agent", "seeds", *FIGURES.values()], rows,
        title=f"{config.experiment}: learn {config.world_a} (A), then {config.world_b} (B)",
        note="Mean heading error on a held-out teacher lap of each world; mean ± standard "
        f"deviation [95 % interval] over the seeds {config.seeds}.",
    )  # fmt: skip
    write_json(run / "figures.json", {"table": table})
    ret = {r["agent"]: r["retention"]["mean"] for r in table}
    head = "; ".join(f"{a} {v:.2f}" for a, v in ret.items() if v is not None) + " (retention)"
    return {"table": table, "files": files, "headline": head,
            "table_markdown": (run / "memory_loss.md").read_text()}  # fmt: skip
