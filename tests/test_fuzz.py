"""Fuzzing the three loaders of files people exchange: models, datasets and worlds.

Each case mutates a valid file (bit flips, truncation, a byte run overwritten, a field of its
JSON or YAML swapped for another value, a huge declared size) and loads it. A case passes when
the file loads as a valid object or is refused with the loader's own one-line error; any
other exception, a hang (hypothesis's per-case deadline) or a case that allocates more than
``MEMORY_CAP_BYTES`` (traced by tracemalloc) fails it. The process's address space is capped
too (``RLIMIT_AS``, ``HARD_CAP_BYTES`` above what it held before the first case), so a runaway
allocation fails its case with ``MemoryError`` instead of waking the OOM killer.

The model cases draw their file from every learner's kind (the trees and the baselines'
networks). ``make test`` runs ``FUZZ_CASES`` (700) cases of each of the six kinds (4,200 in
all). The slow-marked long run, ``pytest -m slow tests/test_fuzz.py -n 0 -s``, runs
``LONG_CASES`` of each kind (100,000 a loader) and prints the outcomes by kind.
"""

from __future__ import annotations

import json
import os
import re
import tracemalloc
import zipfile
from collections import Counter
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shoslif_sim.experiments.datasets import DatasetError, DatasetWriter, open_dataset
from shoslif_sim.io import ModelFormatError
from shoslif_sim.registry import load_agent, make_agent
from shoslif_sim.worlds import WorldSpecError
from shoslif_sim.worlds.spec import load_world_file
from tests.conftest import TINY_WORLD, random_samples

CASES = int(os.environ.get("FUZZ_CASES", "700"))  # per mutation kind and loader
LONG_CASES = 50_000  # the slow-marked run: two mutation kinds a loader, 100,000 cases
BUDGETS = [
    pytest.param(CASES, id="short"),
    pytest.param(LONG_CASES, id="long", marks=[pytest.mark.slow, pytest.mark.timeout(0)]),
]
MEMORY_CAP_BYTES = 256 << 20
HARD_CAP_BYTES = 2 << 30
MODEL_KINDS = ["shoslif-state", "shoslif-mdf", "alvinn", "robin", "elvis"]
MODEL_PARAMS = {"shoslif-state": {"leaf_size": 8}, "shoslif-mdf": {"k": 2},
                "alvinn": {"epochs": 20}, "robin": {"n_centres": 12}}  # fmt: skip
OUTCOMES: dict[str, Counter] = {"model": Counter(), "dataset": Counter(), "world": Counter()}

VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=40),
    st.lists(st.integers(-5, 10**12), max_size=4),
    st.dictionaries(st.text(max_size=8), st.integers(), max_size=3),
)


def _vm_bytes() -> int:
    """The process's virtual memory size now (Linux)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    raise OSError("no VmSize in /proc/self/status")


@pytest.fixture(scope="module", autouse=True)
def address_space_cap():
    """``RLIMIT_AS`` at ``HARD_CAP_BYTES`` above the address space held now, for this
    module's cases; the earlier limit afterwards."""
    resource = pytest.importorskip("resource")
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = _vm_bytes() + HARD_CAP_BYTES
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    yield cap
    resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


@pytest.fixture(scope="module", autouse=True)
def report_outcomes():
    """After the module's cases: their outcomes by loader and kind, printed (seen with -s) and
    written as JSON to ``$FUZZ_REPORT`` when it is set."""
    yield
    for loader, counts in OUTCOMES.items():
        if counts:  # a loader not run (-k) prints nothing
            print(f"\nfuzz {loader}: {sum(counts.values())} cases")
            for k, v in sorted(counts.items()):
                print(f"  {k}: {v}")
    out = os.environ.get("FUZZ_REPORT")
    if out:
        Path(out).write_text(json.dumps({k: dict(v) for k, v in OUTCOMES.items()}, indent=1))


def test_the_address_space_cap_is_enforced(address_space_cap):
    """An allocation past the cap fails with MemoryError (and the process lives on)."""
    with pytest.raises(MemoryError):
        import numpy as np

        np.ones(HARD_CAP_BYTES + (1 << 30), dtype=np.uint8)


def _kind(loader: str, message: str) -> str:
    """A refusal's kind, from its message: the words each loader uses."""
    if loader == "world":
        m = re.search(r": \((file|syntax|aliases)\): ", message)
        return {"file": "file (size, encoding)", "syntax": "YAML syntax",
                "aliases": "alias expansion"}[m.group(1)] if m else "world value"  # fmt: skip
    for kind, pattern in (
        ("not a zip / truncated", r"truncated or corrupted|not a zip|unreadable"),
        ("checksum", r"checksum"),
        ("size limit", r"more than the limit|larger than"),
        ("array or tree check", r"array|tree|samples|X is|y is|labels|not a tree|finite|chunk"),
        ("header or manifest field", r"header|manifest|schema|format|version|field|meta|param"),
    ):
        if re.search(pattern, message):
            return kind
    return "other refusal"


def _load_within_limits(load, path, errors, loader: str) -> None:
    outcomes = OUTCOMES[loader]
    tracemalloc.start()
    try:
        load(path)
        outcomes["loaded"] += 1
    except errors as exc:
        msg = str(exc)
        assert "\n" not in msg and len(msg) < 1000, msg[:2000]
        outcomes[f"refused: {_kind(loader, msg)}"] += 1
    except MemoryError:  # past the address-space cap; the traceback would hold the memory
        tracemalloc.stop()
        raise AssertionError(f"{loader} case: MemoryError past the address-space cap") from None
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert peak < MEMORY_CAP_BYTES, f"{peak} bytes traced"


def _flip(data: bytes, positions: list[int], bit: int) -> bytes:
    b = bytearray(data)
    for p in positions:
        b[p % len(b)] ^= 1 << bit
    return bytes(b)


MUTATIONS = st.one_of(
    st.tuples(st.just("flip"), st.lists(st.integers(0, 2**31), min_size=1, max_size=8),
              st.integers(0, 7)),
    st.tuples(st.just("truncate"), st.floats(0, 1)),
    st.tuples(st.just("overwrite"), st.integers(0, 2**31), st.binary(min_size=1, max_size=64)),
)  # fmt: skip


def _mutate(data: bytes, m) -> bytes:
    if m[0] == "flip":
        return _flip(data, m[1], m[2])
    if m[0] == "truncate":
        return data[: int(len(data) * m[1])]
    start = m[1] % len(data)
    return data[:start] + m[2] + data[start + len(m[2]) :]


def _fuzz_settings(budget: int):
    return settings(max_examples=budget, deadline=2000, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.function_scoped_fixture])  # fmt: skip


# ------------------------------------------------------------------ the model loader
@pytest.fixture(scope="module")
def model_files(tmp_path_factory) -> dict[str, bytes]:
    """A valid model file of every learner's kind."""
    batch = random_samples(0, (60, 80), n=60)
    out = {}
    for kind in MODEL_KINDS:
        path = tmp_path_factory.mktemp("fuzz") / f"{kind}.shoslif"
        make_agent(kind, MODEL_PARAMS.get(kind, {}), seed=0).fit(batch).save(path)
        out[kind] = path.read_bytes()
    return out


def _model_header_swap(data: bytes, where: list[str], value) -> bytes:
    """The model with one field of its header replaced (the checksums left as they are)."""
    import io

    src = zipfile.ZipFile(io.BytesIO(data))
    header = json.loads(src.read("header.json"))
    node = header
    for k in where[:-1]:
        node = node.setdefault(k, {}) if isinstance(node, dict) else {}
    if isinstance(node, dict):
        node[where[-1]] = value
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        for name in src.namelist():
            body = json.dumps(header) if name == "header.json" else src.read(name)
            z.writestr(name, body)
    return out.getvalue()


HEADER_FIELDS = st.sampled_from(
    [["version"], ["kind"], ["params", "k"], ["params", "leaf_size"], ["meta", "tree_params"],
     ["meta", "image_shape"], ["meta", "seen"], ["arrays", "X", "shape"],
     ["arrays", "X", "dtype"], ["arrays", "left", "shape"], ["arrays"], ["meta"],
     ["params", "n_outputs"], ["params", "view"], ["meta", "model_params"],
     ["meta", "model_params", "hidden"], ["meta", "model_params", "sigma"],
     ["meta", "model_params", "n_components"], ["meta", "n_samples"],
     ["arrays", "model.W0", "shape"], ["arrays", "model.centres", "dtype"],
     ["arrays", "model.vectors", "shape"], ["arrays", "speed_levels", "shape"]]
)  # fmt: skip


def _fuzz_model(tmp_path, data):
    path = tmp_path / "m.shoslif"
    path.write_bytes(data)
    _load_within_limits(load_agent, path, ModelFormatError, "model")


@pytest.mark.parametrize("budget", BUDGETS)
def test_fuzz_model_bytes(model_files, tmp_path, budget):
    @_fuzz_settings(budget)
    @given(st.sampled_from(MODEL_KINDS), MUTATIONS)
    def case(kind, m):
        _fuzz_model(tmp_path, _mutate(model_files[kind], m))

    case()


@pytest.mark.parametrize("budget", BUDGETS)
def test_fuzz_model_header_fields(model_files, tmp_path, budget):
    @_fuzz_settings(budget)
    @given(st.sampled_from(MODEL_KINDS), HEADER_FIELDS, VALUES)
    def case(kind, where, value):
        _fuzz_model(tmp_path, _model_header_swap(model_files[kind], where, value))

    case()


# ------------------------------------------------------------------ the dataset loader
@pytest.fixture(scope="module")
def dataset_files(tmp_path_factory) -> tuple[bytes, bytes]:
    batch = random_samples(1, (6, 8), n=8)
    path = tmp_path_factory.mktemp("fuzz") / "ds"
    with DatasetWriter(path, {"world": "w", "seed": 0, "laps": 1}) as w:
        w.add_episode(batch)
    return (path / "manifest.json").read_bytes(), (path / "episode-000000.npz").read_bytes()


def _fuzz_dataset(tmp_path, manifest: bytes, chunk: bytes) -> None:
    ds = tmp_path / "ds"
    ds.mkdir(exist_ok=True)
    (ds / "manifest.json").write_bytes(manifest)
    (ds / "episode-000000.npz").write_bytes(chunk)
    _load_within_limits(lambda p: open_dataset(p).load(), ds, DatasetError, "dataset")


@pytest.mark.parametrize("budget", BUDGETS)
def test_fuzz_dataset_bytes(dataset_files, tmp_path, budget):
    manifest, chunk = dataset_files

    @_fuzz_settings(budget)
    @given(st.booleans(), MUTATIONS)
    def case(in_manifest, m):
        if in_manifest:
            _fuzz_dataset(tmp_path, _mutate(manifest, m), chunk)
        else:
            _fuzz_dataset(tmp_path, manifest, _mutate(chunk, m))

    case()


MANIFEST_FIELDS = st.sampled_from(
    [["schema"], ["fields"], ["counts"], ["episodes"], ["laps"], ["complete"],
     ["counts", "samples"], ["episodes", 0], ["episodes", 0, "file"], ["episodes", 0, "sha256"],
     ["episodes", 0, "samples"], ["fields", "image"], ["fields", "image", "shape"],
     ["fields", "image", "dtype"]]
)  # fmt: skip


@pytest.mark.parametrize("budget", BUDGETS)
def test_fuzz_dataset_manifest_fields(dataset_files, tmp_path, budget):
    manifest, chunk = dataset_files

    @_fuzz_settings(budget)
    @given(MANIFEST_FIELDS, VALUES)
    def case(where, value):
        m = json.loads(manifest)
        node = m
        for k in where[:-1]:
            node = node[k]
        node[where[-1]] = value
        _fuzz_dataset(tmp_path, json.dumps(m).encode(), chunk)

    case()


# ------------------------------------------------------------------ the world loader
WORLD_TEXT = yaml.safe_dump(TINY_WORLD, sort_keys=False).encode()
WORLD_FIELDS = st.sampled_from(
    [["name"], ["seed"], ["schema"], ["start", "x_m"], ["start", "yaw_deg"], ["route", "closed"],
     ["route", "segments"], ["route", "segments", 0, "corridor", "length_m"],
     ["route", "segments", 0, "corridor", "width_m"], ["route", "segments", 1, "junction"],
     ["route", "segments", 1, "junction", "type"], ["route", "approach_m"], ["appearance"],
     ["lighting"], ["passers_by"], ["colour"]]
)  # fmt: skip


def _fuzz_world(tmp_path, text: bytes) -> None:
    path = tmp_path / "w.yaml"
    path.write_bytes(text)
    _load_within_limits(load_world_file, path, WorldSpecError, "world")


@pytest.mark.parametrize("budget", BUDGETS)
def test_fuzz_world_bytes(tmp_path, budget):
    @_fuzz_settings(budget)
    @given(MUTATIONS)
    def case(m):
        _fuzz_world(tmp_path, _mutate(WORLD_TEXT, m))

    case()


@pytest.mark.parametrize("budget", BUDGETS)
def test_fuzz_world_fields(tmp_path, budget):
    @_fuzz_settings(budget)
    @given(WORLD_FIELDS, VALUES)
    def case(where, value):
        data = json.loads(json.dumps(TINY_WORLD))
        node = data
        for k in where[:-1]:
            node = node[k]
        node[where[-1]] = value
        _fuzz_world(tmp_path, yaml.safe_dump(data, sort_keys=False).encode())

    case()
