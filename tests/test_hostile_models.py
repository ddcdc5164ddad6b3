"""Crafted model files, their checksums fixed to match, are refused with one line naming the
file (issue: untrusted files). Each case would otherwise crash the process in a kernel
(indices out of range), drive on garbage (NaN samples, a wrong width) or end in a traceback
(a missing field, a bad parameter)."""

from __future__ import annotations

import hashlib
import io
import json
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from shoslif_sim.io import ModelFormatError
from shoslif_sim.registry import load_agent, make_agent
from tests.conftest import random_samples


@pytest.fixture(scope="module")
def mdf_model(tmp_path_factory):
    batch = random_samples(0, (12, 16))
    img = batch.image
    agent = make_agent("shoslif-mdf", {"k": 4}, seed=0).fit(batch)
    path = tmp_path_factory.mktemp("models") / "mdf.shoslif"
    agent.save(path)
    return path, img


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def tamper(src, dst, change):
    """``dst``: ``src`` with ``change(header, arrays)`` applied and every checksum fixed."""
    with zipfile.ZipFile(src) as z:
        header = json.loads(z.read("header.json"))
        arrays = {
            n[len("arrays/") : -len(".npy")]: np.load(io.BytesIO(z.read(n)), allow_pickle=False)
            for n in z.namelist()
            if n.startswith("arrays/")
        }
    change(header, arrays)
    header["arrays"] = {}
    blobs = {}
    for name, a in arrays.items():
        blobs[name] = _npy(a)
        header["arrays"][name] = {"dtype": a.dtype.str, "shape": list(a.shape),
                                  "sha256": hashlib.sha256(blobs[name]).hexdigest()}  # fmt: skip
    with zipfile.ZipFile(dst, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("header.json", json.dumps(header))
        for name, b in blobs.items():
            z.writestr(f"arrays/{name}.npy", b)
    return dst


def _set(key, fn):
    def change(header, arrays):
        arrays[key] = fn(arrays[key])

    return change


def _children_far(a):
    a = a.copy()
    a[a >= 0] = 10**9
    return a


def _params(**kw):
    def change(header, arrays):
        header["meta"]["tree_params"].update(kw)

    return change


def _drop_meta(key):
    def change(header, arrays):
        del header["meta"][key]

    return change


CASES = {
    "child indices 10^9": (_set("tree.tree.left", _children_far), "tree.left"),
    "right child 10^9": (_set("tree.tree.right", _children_far), "tree.right"),
    "a cycle": (_set("tree.tree.left", lambda a: np.where(a >= 0, 0, a)), "tree.left"),
    "leaf samples 10^9": (_set("tree.tree.leaf_samples", lambda a: a + 10**9), "leaf_samples"),
    "leaf start 10^9": (_set("tree.tree.leaf_start", lambda a: a + 10**9), "leaf_start"),
    "node leaf 10^9": (
        _set("tree.tree.node_leaf", lambda a: np.where(a >= 0, 10**9, a)),
        "node_leaf",
    ),
    "projection row 10^9": (
        _set("tree.tree.proj_row", lambda a: np.where(a >= 0, 10**9, a)),
        "proj_row",
    ),  # fmt: skip
    "X with a column too few": (_set("tree.X", lambda a: a[:, :-1]), "features|centers"),
    "all-NaN X": (_set("tree.X", lambda a: np.full_like(a, np.nan)), "finite"),
    "NaN thresholds": (_set("tree.tree.thr", lambda a: np.full_like(a, np.nan)), "tree.thr"),
    "y of the wrong length": (_set("tree.y", lambda a: a[:-3]), "y is"),
    "labels of the wrong length": (_set("labels", lambda a: a[:-3]), "labels"),
    "q = -5": (_params(q=-5), "q >= 2"),
    "k = 0": (_params(k=0), "k must be"),
    "an unknown tree parameter": (_params(colour=1), "colour"),
    "meta.tree_params deleted": (_drop_meta("tree_params"), "tree_params"),
    "meta.single_output deleted": (_drop_meta("single_output"), "single_output"),
    "tree.left deleted": (lambda h, a: a.pop("tree.tree.left"), "tree.left"),
}


def assert_refused(path, tmp_path, change, match) -> None:
    """The model ``path`` tampered with by ``change`` is refused in one line naming it."""
    bad = tamper(path, tmp_path / "bad.shoslif", change)
    with pytest.raises(ModelFormatError, match=match) as e:
        load_agent(bad)
    msg = str(e.value)
    assert msg.startswith(str(bad)) and "\n" not in msg and len(msg) < 400


def assert_untampered_copy_acts_alike(path, images, tmp_path) -> None:
    """The tampering helper itself changes nothing when it changes nothing."""
    same = tamper(path, tmp_path / "same.shoslif", lambda h, a: None)
    a, b = load_agent(path), load_agent(same)
    assert [a.act(i) for i in images[:10]] == [b.act(i) for i in images[:10]]


@pytest.mark.parametrize("case", list(CASES))
def test_a_crafted_model_is_refused_in_one_line(mdf_model, tmp_path, case):
    assert_refused(mdf_model[0], tmp_path, *CASES[case])


def test_the_untampered_copy_loads_and_acts_alike(mdf_model, tmp_path):
    assert_untampered_copy_acts_alike(*mdf_model, tmp_path)


def test_drive_refuses_indices_out_of_range_without_crashing(mdf_model, tmp_path):
    """The crafted file that made ``drive`` die with a segmentation fault (exit 139) is a
    one-line error with exit code 2."""
    path, _ = mdf_model
    bad = tamper(path, tmp_path / "segv.shoslif", _set("tree.tree.left", _children_far))
    proc = subprocess.run(
        [sys.executable, "-m", "shoslif_sim.experiments.cli", "drive", "--model", str(bad),
         "--world", "eb2_corner", "--laps", "1"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr[-1000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "tree.left" in lines[0] and "Traceback" not in proc.stderr


# ------------------------------------------------------------------ the on-line trees
@pytest.fixture(scope="module", params=["shoslif-incremental", "shoslif-state"])
def online_model(request, tmp_path_factory):
    batch = random_samples(1, (60, 80))
    params = {"k": 2} if request.param == "shoslif-incremental" else {"leaf_size": 8}
    agent = make_agent(request.param, params, seed=0).fit(batch)
    path = tmp_path_factory.mktemp("models") / f"{request.param}.shoslif"
    agent.save(path)
    assert not agent.tree_.root_.is_leaf  # the cases below tamper with a real tree
    return path, batch.image


ONLINE_CASES = {
    "a child 10^9": (_set("left", _children_far), "not a tree"),
    "a cycle to the root": (_set("right", lambda a: np.where(a >= 0, 0, a)), "not a tree"),
    "a shared child": (_set("right", lambda a: np.where(a >= 0, a.max(), a)), "not a tree"),
    "one child": (_set("right", lambda a: np.full_like(a, -1)), "one child"),
    "a sample 10^9": (_set("samples", lambda a: a + 10**9), "samples"),
    "counts that do not add up": (_set("samples", lambda a: a[:-1]), "add up"),
    "all-NaN X": (_set("X", lambda a: np.full_like(a, np.nan)), "finite"),
    "X with a column too few": (_set("X", lambda a: a[:, :-1]), "expected finite|features"),
    "y of the wrong length": (_set("y", lambda a: a[:-1]), "y is"),
    "k = 0": (_params(k=0), ">= 1"),
    "meta.tree_params deleted": (_drop_meta("tree_params"), "tree_params"),
    "meta.seen deleted": (_drop_meta("seen"), "seen"),
    "a huge image shape": (
        lambda h, a: h["meta"].update(image_shape=[10**5, 10**5]),
        "image_shape",
    ),  # fmt: skip
    "left deleted": (lambda h, a: a.pop("left"), "left"),
}


@pytest.mark.parametrize("case", list(ONLINE_CASES))
def test_a_crafted_online_tree_is_refused_in_one_line(online_model, tmp_path, case):
    assert_refused(online_model[0], tmp_path, *ONLINE_CASES[case])


def test_an_untampered_online_tree_loads_and_acts_alike(online_model, tmp_path):
    assert_untampered_copy_acts_alike(*online_model, tmp_path)


# ------------------------------------------------------------------ the baselines' networks
BASELINE_PARAMS = {"alvinn": {"epochs": 20}, "robin": {"n_centres": 12}, "elvis": {}}


@pytest.fixture(scope="module")
def baseline_models(tmp_path_factory):
    """kind -> (kind, model path, images), each network fitted once, when first asked for."""
    built = {}

    def get(kind):
        if kind not in built:
            batch = random_samples(2, (60, 80), n=60)
            agent = make_agent(kind, BASELINE_PARAMS[kind], seed=0).fit(batch)
            path = tmp_path_factory.mktemp("models") / f"{kind}.shoslif"
            agent.save(path)
            built[kind] = (kind, path, batch.image)
        return built[kind]

    return get


def _model_params(**kw):
    def change(header, arrays):
        header["meta"]["model_params"].update(kw)

    return change


def _agent_params(**kw):
    def change(header, arrays):
        header["params"].update(kw)

    return change


def _nan(a):
    a = a.astype(np.float64)
    a.flat[len(a.flat) // 2] = np.nan
    return a


BASELINE_CASES = {
    "any": {
        "a NaN speed level": (_set("speed_levels", _nan), "speed_levels.*not finite"),
        "no speed levels": (_set("speed_levels", lambda a: a[:0]), "speed_levels"),
        "n_outputs that the network does not have": (_agent_params(n_outputs=5), "outputs"),
        "n_outputs = 10^12 (allocated 23 GB)": (_agent_params(n_outputs=10**12), "outputs"),
        "meta.n_samples deleted": (_drop_meta("n_samples"), "n_samples"),
        "meta.model_params deleted": (_drop_meta("model_params"), "model_params"),
        "an unknown network parameter": (_model_params(colour=1), "colour"),
    },
    "alvinn": {
        "a NaN weight": (_set("model.W0", _nan), "W0 holds values that are not finite"),
        "an infinite bias": (_set("model.b1", lambda a: a + np.inf), "b1"),
        "a hidden layer narrower than its weights": (_set("model.b0", lambda a: a[:-1]), "b0"),
        "an output layer of the wrong fan-in": (_set("model.W1", lambda a: a[:-1]), "W1"),
        "inputs narrower than the images": (_set("model.W0", lambda a: a[:-5]), "inputs"),
        "an extra layer": (lambda h, a: a.update({"model.W2": a["model.W1"]}), "W2"),
        "W1 deleted": (lambda h, a: a.pop("model.W1"), "W1 is missing"),
        "hidden = 0": (_model_params(hidden=[0]), "hidden"),
        "hidden = [4, 3] for one layer": (_model_params(hidden=[4, 3]), "W1|W2"),
        "lr = -1": (_model_params(lr=-1), "'lr' parameter"),
        "dtype = float16": (_model_params(dtype="float16"), "'dtype' parameter"),
    },
    "robin": {
        "a NaN centre": (_set("model.centres", _nan), "centres holds"),
        "weights for a centre too few": (_set("model.weights", lambda a: a[:-1]), "weights"),
        "sigma = 0": (_set("model.sigma", lambda a: a * 0), "sigma"),
        "sigma = 1e-300": (_set("model.sigma", lambda a: a * 0 + 1e-300), "sigma"),
        "a gram matrix of the wrong size": (_set("model.gram", lambda a: a[:-1]), "gram"),
        "centres = 'magic'": (_model_params(centres="magic"), "'centres' parameter"),
        "ridge = -1": (_model_params(ridge=-1.0), "'ridge' parameter"),
    },
    "elvis": {
        "a NaN eigenvector": (_set("model.vectors", _nan), "vectors holds"),
        "a negative eigenvalue": (_set("model.values", lambda a: a - a.max() - 1), "eigenvalues"),
        "a mean of the wrong length": (_set("model.mean", lambda a: a[:-1]), "mean"),
        "a declared width that disagrees": (_set("model.shape", lambda a: a + 1), "mean"),
        "more eigenvectors than n_components": (_model_params(n_components=1), "n_components"),
        "n_components = 0": (_model_params(n_components=0), "'n_components' parameter"),
        "output weight 0": (_set("model.weight", lambda a: a * 0), "output weight"),
    },
}
BASELINE_IDS = [(kind, case) for kind in BASELINE_PARAMS for case in
                [*BASELINE_CASES["any"], *BASELINE_CASES[kind]]]  # fmt: skip


@pytest.mark.parametrize("kind, case", BASELINE_IDS, ids=[f"{k}-{c}" for k, c in BASELINE_IDS])
def test_a_crafted_baseline_network_is_refused_in_one_line(baseline_models, tmp_path, kind, case):
    _, path, _ = baseline_models(kind)
    assert_refused(path, tmp_path, *{**BASELINE_CASES["any"], **BASELINE_CASES[kind]}[case])


@pytest.mark.parametrize("kind", list(BASELINE_PARAMS))
def test_an_untampered_baseline_network_loads_and_acts_alike(baseline_models, tmp_path, kind):
    assert_untampered_copy_acts_alike(*baseline_models(kind)[1:], tmp_path)
