"""SHOSLIF-N (chapter 2): features, the tree, retrieval and approximators, against references."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.linalg

from shoslif_sim import preprocess as pp
from shoslif_sim.base import NotFittedError
from shoslif_sim.features import (
    bin_labels,
    choose_m,
    det_ratio,
    dkl,
    fisher_ratio,
    hierarchical_labels,
    kmeans,
    mef,
    scatter_matrices,
)
from shoslif_sim.flat import FlatSearch, mef_basis
from shoslif_sim.io import VERSION, ModelFormatError
from shoslif_sim.rpt import RPTRegressor, kndb_weights


@pytest.fixture(scope="module")
def corridor():
    """Real simulator images: a teacher drive of eb2_corner, preprocessed (d = 1200)."""
    import tempfile

    from shoslif_sim.experiments.collect import collect
    from shoslif_sim.experiments.datasets import open_dataset

    with tempfile.TemporaryDirectory() as d:
        collect("eb2_corner", 1, "continuous", f"{d}/ds", seed=7, spacing_m=0.1)
        b = open_dataset(f"{d}/ds").load()
    X = pp.Preprocessor("global", "zscore").transform(b.image)
    return b, X


# ------------------------------------------------------------------ preprocessing
def test_global_view_is_two_by_two_averaging():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (60, 80)).astype(np.uint8)
    g = pp.global_view(img)[0]
    ref = np.array(
        [[img[2 * r : 2 * r + 2, 2 * c : 2 * c + 2].mean() for c in range(40)] for r in range(30)]
    )
    assert g.shape == (30, 40) and np.allclose(g, ref)


def test_attention_windows_take_the_right_pixels():
    img = np.arange(60 * 80, dtype=np.float32).reshape(60, 80)
    left, right = pp.attention_windows(img)
    assert left.shape == right.shape == (1, 30, 40)
    assert np.array_equal(left[0], img[0:30, 2:42])  # centred at (15, 22)
    assert np.array_equal(right[0], img[0:30, 35:75])  # centred at (15, 55)
    with pytest.raises(ValueError, match="does not fit"):
        pp.window(img, (5, 5))


def test_normalisations():
    rng = np.random.default_rng(1)
    v = rng.normal(3, 5, (4, 1200))
    z = pp.normalise(v, "zscore")
    assert np.allclose(z.mean(1), 0, atol=1e-5) and np.allclose(z.std(1), 1, atol=1e-4)
    l2 = pp.normalise(v, "l2")
    assert np.allclose(l2.mean(1), 0, atol=1e-6) and np.allclose(np.linalg.norm(l2, axis=1), 1)
    # brightness and contrast changes disappear (the point of section 3.5)
    assert np.allclose(pp.normalise(2 * v + 7, "zscore"), z, atol=1e-5)
    smooth = pp.downsample(rng.normal(size=(60, 80)), 2, smooth_sigma=1.0)
    assert smooth.shape == (1, 30, 40) and smooth.std() < 1.0 / 2


# ------------------------------------------------------------------ features
def test_gram_mef_equals_eigh_of_the_covariance():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(40, 300)) @ np.diag(np.linspace(3, 0.1, 300))  # n < d
    e = mef(X, 5, method="gram")
    C = np.cov(X.T, bias=True)
    vals, vecs = np.linalg.eigh(C)
    vals, vecs = vals[::-1][:5], vecs[:, ::-1][:, :5]
    assert np.allclose(e.values, vals, rtol=1e-8)
    assert np.allclose(np.abs((e.vectors * vecs).sum(0)), 1.0, atol=1e-8)  # up to sign
    assert np.allclose(mef(X, 5, method="cov").values, vals, rtol=1e-8)


def test_variation_criterion_picks_m():
    vals = np.array([50.0, 30, 10, 5, 3, 2])
    total = vals.sum()
    assert choose_m(vals, total, 0.05, 1, 6) == 4  # residual (3 + 2) / 100 = 5 %
    assert choose_m(vals, total, 0.20, 1, 6) == 2
    assert choose_m(vals, total, 0.05, 5, 6) == 5  # clipped into [c, s - c]
    assert choose_m(vals, total, 0.05, 1, 3) == 3


def test_dkl_maximises_the_criterion_on_data_with_a_known_answer():
    """Two classes differ along a low-variance axis (Fig. 2.4): the MDF finds that axis, the
    MEF does not, and no other direction scores higher on criterion (2.9)."""
    rng = np.random.default_rng(3)
    n, d = 400, 6
    scales = np.array([10.0, 6.0, 4.0, 3.0, 2.0, 1.0])
    X = rng.normal(size=(n, d)) * scales
    y = np.repeat([0, 1], n // 2)
    X[y == 1, 5] += 4.0  # separated along the smallest axis
    D = dkl(X, y, tau=0.0)
    w = D.directions[:, 0]
    # independent reference: the generalised eigenproblem S_b w = lambda S_w w (scipy)
    Sw, Sb = scatter_matrices(X, y)
    lam, vecs = scipy.linalg.eigh(Sb, Sw)
    ref = vecs[:, -1] / np.linalg.norm(vecs[:, -1])
    assert abs(w @ ref) > 0.999
    assert abs(w[5]) > 0.9  # the discriminating axis
    best = det_ratio(w[:, None], Sw, Sb)
    for _ in range(300):
        r = rng.normal(size=(d, 1))
        assert det_ratio(r, Sw, Sb) <= best * (1 + 1e-9)
    e = mef(X, 1)
    assert abs(e.vectors[5, 0]) < 0.1  # the MEF is the big-variance axis
    assert fisher_ratio(X @ w, y) > 10 * fisher_ratio(X @ e.vectors[:, 0], y)


def test_dkl_in_high_dimension_uses_the_mef_space(corridor):
    b, X = corridor
    cls = bin_labels(b.heading_correction_deg[:300])
    D = dkl(X[:300], cls)
    c = len(np.unique(cls))
    assert c <= D.m <= 300 - c
    Z = (X[:300] - D.mean) @ D.directions
    E = (X[:300] - D.mean) @ mef(X[:300], Z.shape[1]).vectors
    assert fisher_ratio(Z, cls) > fisher_ratio(E, cls)
    assert dkl(X[:5], np.zeros(5)) is None  # one class: no MDF


def test_labels():
    assert bin_labels(np.array([-10.2, -5, -2.4, 0, 2.6, 5, 10])).tolist() == [
        -2,
        -1,
        0,
        0,
        1,
        1,
        2,
    ]
    rng = np.random.default_rng(4)
    centres = np.array([[-20.0], [0.0], [25.0]])
    Y = np.concatenate([c + rng.normal(0, 1, (50, 1)) for c in centres])
    lab = kmeans(Y, 3, seed=0)
    assert len(np.unique(lab)) == 3
    assert all(len(np.unique(lab[i * 50 : (i + 1) * 50])) == 1 for i in range(3))
    assert hierarchical_labels(np.array(["1.3", "0.2", "1"])).tolist() == [[1, 3], [0, 2], [1, 1]]


# ------------------------------------------------------------------ the tree
@pytest.mark.parametrize(
    "params",
    [
        dict(feature="mef"),
        dict(feature="mdf"),
        dict(feature="mef", root_feature="mdf"),
        dict(feature="mef", threshold="median", q=16),
    ],
)
def test_a_tree_retrieves_each_learned_sample_exactly(corridor, params):
    b, X = corridor
    y = b.heading_correction_deg.astype(np.float64)
    t = RPTRegressor(**params, k=1).fit(X, y)  # the single path reaches the sample's leaf
    for i, x in enumerate(X):
        idx, dist = t.retrieve(x)
        assert idx[0] == i and dist[0] == 0.0
    assert np.allclose(t.predict(X), y)
    # the 8 competitive paths of the default keep to the nodes whose centres are nearest,
    # which need not include the sample's own path (Definition 5): nearly always they do
    t8 = RPTRegressor(**params).fit(X, y)
    found = np.mean([t8.retrieve(x)[1][0] == 0.0 for x in X])
    assert t8.k == 8 and found >= 0.9, found


def test_tree_shapes_and_statistics(corridor):
    b, X = corridor
    n = len(X)
    mef_tree = RPTRegressor(feature="mef").fit(X, b.heading_correction_deg)
    st = mef_tree.tree_.stats()
    assert st["leaves"] == n and st["nodes"] == 2 * n - 1  # one sample per leaf
    assert sum(st["nodes_per_level"]) == st["nodes"] and st["nodes_per_level"][0] == 1
    assert sum(st["leaves_per_level"]) == st["leaves"] and st["memory_bytes"] > X.nbytes
    mdf_tree = RPTRegressor(feature="mdf").fit(X, b.heading_correction_deg)
    lab = mdf_tree.class_labels_[:, -1]
    t = mdf_tree.tree_
    for lf in range(t.n_leaves):  # one label per leaf
        members = t.leaf_samples[t.leaf_start[lf] : t.leaf_start[lf] + t.leaf_count[lf]]
        assert len(np.unique(lab[members])) == 1
    assert mdf_tree.tree_.stats()["nodes"] < st["nodes"] / 3  # MDF trees are smaller
    # a median split at the root halves the samples
    med = RPTRegressor(threshold="median", q=10_000).fit(X, b.heading_correction_deg).tree_
    assert abs(med.size[med.left[0]] - med.size[med.right[0]]) <= 1


def test_kcdb_with_k_equal_n_is_kndb(corridor):
    b, X = corridor
    X, y = X[:120], b.heading_correction_deg[:120].astype(np.float64)
    n = len(X)
    tree = RPTRegressor(k=n, search="tree").fit(X, y)
    flat = RPTRegressor(k=n, search="exact").fit(X, y)
    rng = np.random.default_rng(5)
    Q = X[rng.choice(n, 30)] + rng.normal(0, 0.3, (30, X.shape[1])).astype(np.float32)
    assert np.allclose(tree.predict(Q), flat.predict(Q), atol=1e-9)
    d, i = tree.kneighbors(Q[:3])
    assert sorted(i[0]) == list(range(n))


def test_exact_search_is_the_brute_force_nearest_neighbours(corridor):
    from sklearn.neighbors import NearestNeighbors

    b, X = corridor
    est = RPTRegressor(search="exact", k=5).fit(X, b.heading_correction_deg)
    rng = np.random.default_rng(6)
    Q = X[rng.choice(len(X), 20)] + rng.normal(0, 0.5, (20, X.shape[1])).astype(np.float32)
    d, i = est.kneighbors(Q)
    d_ref, i_ref = NearestNeighbors(n_neighbors=5).fit(X).kneighbors(Q)
    assert np.array_equal(i, i_ref) and np.allclose(d, d_ref, rtol=1e-3)
    flat = FlatSearch(X)
    assert [flat.query(q) for q in Q] == i_ref[:, 0].tolist()
    mu, V, m = mef_basis(X, tau=0.0, max_m=50)
    assert m == 50 and FlatSearch(X, V, mu).batch(Q).shape == (20,)


def test_competitive_paths_find_more_true_neighbours_than_one_path(corridor):
    b, X = corridor
    tree = RPTRegressor(feature="mef").fit(X[::2], b.heading_correction_deg[::2])
    Q = X[1::2]
    exact = FlatSearch(X[::2]).batch(Q)
    hits = {
        k: np.mean([tree.retrieve(q, k=k)[0][0] == e for q, e in zip(Q, exact)])
        for k in (1, 4, 16)
    }
    assert hits[1] < hits[4] <= hits[16] and hits[16] > 0.8


def test_kndb_weights_follow_definition_3():
    d = np.array([1.0, 2.0, 3.0])
    w = kndb_weights(d, 10.0, 0.0)
    ref = 10.0 ** (-d / d[0])
    assert np.allclose(w / w.sum(), ref / ref.sum())
    assert w[1] / w[0] == pytest.approx(0.1)  # twice as far: a tenth of the weight
    assert np.all(np.isfinite(kndb_weights(np.array([0.0, 1.0]), 10.0, 1e-6)))


def test_deterministic_given_random_state(corridor):
    b, X = corridor
    y = b.heading_correction_deg
    a = RPTRegressor(q=8, random_state=3).fit(X, y).tree_
    c = RPTRegressor(q=8, random_state=3).fit(X, y).tree_
    e = RPTRegressor(q=8, random_state=4).fit(X, y).tree_
    assert all(np.array_equal(getattr(a, f), getattr(c, f)) for f in a.ARRAYS)
    assert not np.array_equal(a.proj, e.proj)  # other subsets, other features


def test_check_estimator():
    from sklearn.utils.estimator_checks import check_estimator

    for est in (
        RPTRegressor(),
        RPTRegressor(feature="mdf", k=3),
        RPTRegressor(root_feature="mdf", labels="cluster", k=4),
        RPTRegressor(search="exact", k=4),
    ):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            results = check_estimator(est, on_fail=None)
        failed = [r["check_name"] for r in results if r["status"] == "failed"]
        assert failed == [], (est, failed)


def test_predict_before_fit_and_bad_params():
    with pytest.raises(NotFittedError):
        RPTRegressor().predict(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="feature"):
        RPTRegressor(feature="pca").fit(np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="kndb_alpha"):
        RPTRegressor(kndb_alpha=0.5).fit(np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="features"):
        RPTRegressor().fit(np.eye(3), np.zeros(3)).predict(np.zeros((1, 4)))


# ------------------------------------------------------------------ the model file
def test_save_load_round_trip_and_refused_files(tmp_path, corridor):
    b, X = corridor
    t = RPTRegressor(root_feature="mdf", k=4).fit(
        X, np.stack([b.heading_correction_deg, b.speed_mps], 1)
    )
    path = tmp_path / "tree.shoslif"
    t.save(path)
    u = RPTRegressor.load(path)
    Q = X[::7] + 0.01
    assert np.array_equal(t.predict(Q), u.predict(Q))
    assert u.get_params() == t.get_params()
    raw = path.read_bytes()
    (tmp_path / "trunc.shoslif").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ModelFormatError, match="truncated or corrupted"):
        RPTRegressor.load(tmp_path / "trunc.shoslif")
    import json
    import zipfile

    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}

    def rewrite(name, members):
        with zipfile.ZipFile(tmp_path / name, "w") as z:
            for k, v in members.items():
                z.writestr(k, v)
        return tmp_path / name

    bad = dict(members)
    key = "arrays/X.npy"
    blob = bytearray(bad[key])
    blob[-10] ^= 0x55
    bad[key] = bytes(blob)
    with pytest.raises(ModelFormatError, match="checksum"):
        RPTRegressor.load(rewrite("flip.shoslif", bad))
    hdr = json.loads(members["header.json"])
    hdr["version"] = 99
    with pytest.raises(ModelFormatError, match="version 99"):
        RPTRegressor.load(
            rewrite("v99.shoslif", {**members, "header.json": json.dumps(hdr).encode()})
        )
    hdr["version"], hdr["kind"] = VERSION, "something-else"
    with pytest.raises(ModelFormatError, match="something-else"):
        RPTRegressor.load(
            rewrite("kind.shoslif", {**members, "header.json": json.dumps(hdr).encode()})
        )
    import io as _io

    evil = _io.BytesIO()
    np.lib.format.write_array(evil, np.array([{"x": 1}], dtype=object), allow_pickle=True)
    hdr = json.loads(members["header.json"])
    import hashlib

    hdr["arrays"]["y"] = {
        "dtype": "|O",
        "shape": [1],
        "sha256": hashlib.sha256(evil.getvalue()).hexdigest(),
    }
    with pytest.raises(ModelFormatError, match="refused"):
        RPTRegressor.load(
            rewrite(
                "evil.shoslif",
                {
                    **members,
                    "arrays/y.npy": evil.getvalue(),
                    "header.json": json.dumps(hdr).encode(),
                },
            )
        )


def test_model_loading_is_bounded_before_anything_is_read(tmp_path, corridor):
    """A hostile model is refused from its headers: a huge declared array, a decompression
    bomb (a member far larger than its declared array; the zip's directory says so), an
    .npy whose own header disagrees with the model's, a header of the wrong shape, a field
    that would flood the error line."""
    import hashlib
    import json
    import tracemalloc
    import zipfile

    b, X = corridor
    path = tmp_path / "tree.shoslif"
    RPTRegressor(root_feature="mdf", k=4).fit(X, b.heading_correction_deg).save(path)
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    hdr0 = json.loads(members["header.json"])

    def rewrite(name, arrays=None, **fields):
        hdr = json.loads(json.dumps(hdr0))
        hdr.update(fields)
        out = dict(members)
        for key, (blob, spec) in (arrays or {}).items():
            out[f"arrays/{key}.npy"] = blob
            hdr["arrays"][key] = {**spec, "sha256": hashlib.sha256(blob).hexdigest()}
        out["header.json"] = json.dumps(hdr).encode()
        with zipfile.ZipFile(tmp_path / name, "w", compression=zipfile.ZIP_DEFLATED) as z:
            for k, v in out.items():
                z.writestr(k, v)
        return tmp_path / name

    def refused(p, match):
        with pytest.raises(ModelFormatError, match=match) as e:
            RPTRegressor.load(p)
        assert "\n" not in str(e.value) and len(str(e.value)) < 400 + len(str(p))

    small = _npy(np.zeros(10, np.float32))
    refused(rewrite("huge.shoslif", {"X": (small, {"dtype": "<f4", "shape": [10**12]})}),
            "more than the limit")  # fmt: skip
    # 64 MiB of zeros (64 KiB compressed) where ten floats are declared
    bomb = _npy(np.zeros(16 << 20, np.float32))
    bomb_file = rewrite("bomb.shoslif", {"X": (bomb, {"dtype": "<f4", "shape": [10]})})
    assert bomb_file.stat().st_size < len(bomb) / 10
    tracemalloc.start()
    refused(bomb_file, "more than the limit")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 4 << 20  # refused before inflating it
    refused(rewrite("npy.shoslif", {"X": (_npy(np.zeros(10, np.float64)),
                                          {"dtype": "<f4", "shape": [20]})}),
            "npy header says <f8")  # fmt: skip
    refused(rewrite("void.shoslif", {"X": (small, {"dtype": "V8", "shape": [5]})}), "refused")
    refused(rewrite("shape.shoslif", {"X": (small, {"dtype": "<f4", "shape": [-1]})}),
            "not a list of sizes")  # fmt: skip
    refused(rewrite("arrays.shoslif", arrays=None, meta=[1, 2]), "'meta' is list")
    refused(rewrite("kind.shoslif", kind="k" * 100_000), r"a 'kkkk.*\.\.\. model")


def _npy(a: np.ndarray) -> bytes:
    import io as _io

    buf = _io.BytesIO()
    np.lib.format.write_array(buf, a, allow_pickle=False)
    return buf.getvalue()


# ------------------------------------------------------------------ the agents
@pytest.mark.parametrize("name", ["shoslif-mef", "shoslif-mdf"])
def test_agents_act_save_and_load(tmp_path, corridor, name):
    from shoslif_sim.protocols import Agent
    from shoslif_sim.registry import load_agent, make_agent
    from shoslif_sim.vocabulary import Command

    b, _ = corridor
    agent = make_agent(name, {"k": 4})
    with pytest.raises(NotFittedError):
        agent.act(b.image[0])
    agent.fit(b[np.arange(0, len(b), 2)])
    assert isinstance(agent, Agent)
    held_out = b[np.arange(1, len(b), 2)]
    cmds = [agent.act(img) for img in held_out.image[:60]]
    assert all(isinstance(c, Command) and c.speed_mps >= 0 for c in cmds)
    err = np.mean(
        [
            abs(c.heading_correction_deg - h)
            for c, h in zip(cmds, held_out.heading_correction_deg[:60])
        ]
    )
    assert err < 4.0  # neighbours in time look alike
    agent.save(tmp_path / "a.shoslif")
    again = load_agent(tmp_path / "a.shoslif")
    assert [again.act(img) for img in held_out.image[:60]] == cmds
    grown = again.partial_fit(held_out)  # batch tree: rebuilt with more
    assert len(grown.tree_.X_) == len(b) and grown.act(held_out.image[0]).speed_mps >= 0


def test_the_learners_defaults_are_about_as_accurate_as_exact_8_nn(seed=0):
    """On scikit-learn's make_friedman1, each learner with its default parameters (8
    competitive paths, interpolated by distance) beats exact 1-NN and reaches 90 % of exact
    8-NN's R^2 (the reference: scikit-learn's KNeighborsRegressor)."""
    from sklearn.datasets import make_friedman1
    from sklearn.neighbors import KNeighborsRegressor

    from shoslif_sim import IncrementalRPT, SRPTRegressor

    X, y = make_friedman1(n_samples=1200, noise=1.0, random_state=seed)
    Xtr, ytr, Xte, yte = X[:1000], y[:1000], X[1000:], y[1000:]
    nn1 = KNeighborsRegressor(1).fit(Xtr, ytr).score(Xte, yte)
    nn8 = KNeighborsRegressor(8).fit(Xtr, ytr).score(Xte, yte)
    for cls in (RPTRegressor, IncrementalRPT, SRPTRegressor):
        r2 = cls().fit(Xtr, ytr).score(Xte, yte)
        assert r2 > nn1 and r2 >= 0.9 * nn8, (cls.__name__, r2, nn1, nn8)
        single = cls(k=1, interpolation="nearest").fit(Xtr, ytr).score(Xte, yte)
        assert single < r2  # the single path stays available, and is worse
