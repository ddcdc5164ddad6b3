"""Datasets: round trip, corrupt and truncated files, no pickle, interrupted collections."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from shoslif_sim.data import SampleBatch
from shoslif_sim.experiments.collect import FAN_PROTOCOL_OFFSETS_DEG, collect
from shoslif_sim.experiments.datasets import DatasetError, DatasetWriter, _sha256, open_dataset


def _batch(n=7, seed=0, episode=0):
    rng = np.random.default_rng(seed)
    return SampleBatch(
        image=rng.integers(0, 256, (n, 60, 80), dtype=np.uint8),
        prev_state=rng.integers(0, 6, n),
        state=rng.integers(0, 6, n),
        heading_correction_deg=rng.normal(0, 5, n),
        speed_mps=np.full(n, 0.4),
        pose=rng.normal(0, 3, (n, 3)),
        world=np.full(n, "tiny"),
        episode=np.full(n, episode),
        step=np.arange(n),
        t_s=np.arange(n) / 6.0,
    )


def test_round_trip(tmp_path):
    a, b = _batch(5, 1, 0), _batch(9, 2, 1)
    with DatasetWriter(tmp_path / "ds", {"world": "tiny", "seed": 3}) as w:
        w.add_episode(a, outcome="goal")
        w.add_episode(b, outcome="goal")
    ds = open_dataset(tmp_path / "ds")
    assert ds.complete and len(ds) == 14 and len(ds.episodes) == 2
    got = ds.load()
    want = SampleBatch.concatenate([a, b])
    for k, v in want.as_dict().items():
        assert np.array_equal(getattr(got, k), v), k
    assert ds.manifest["counts"]["states"] == want.state_counts()
    assert oct(os.stat(tmp_path / "ds" / "manifest.json").st_mode & 0o777) != "0o600"


def test_existing_output_is_not_overwritten_silently(tmp_path):
    with DatasetWriter(tmp_path / "ds", {}) as w:
        w.add_episode(_batch())
    with pytest.raises(FileExistsError, match="--overwrite"):
        DatasetWriter(tmp_path / "ds", {})
    (tmp_path / "ds" / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="notes.txt"):
        DatasetWriter(tmp_path / "ds", {}, overwrite=True)
    assert (tmp_path / "ds" / "episode-000000.npz").exists()  # nothing was lost


def test_corrupted_truncated_and_wrong_version_are_refused(tmp_path):
    with DatasetWriter(tmp_path / "ds", {}) as w:
        w.add_episode(_batch())
    chunk = tmp_path / "ds" / "episode-000000.npz"
    raw = bytearray(chunk.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    chunk.write_bytes(bytes(raw))
    with pytest.raises(DatasetError, match="corrupted chunk"):
        open_dataset(tmp_path / "ds").load()
    chunk.write_bytes(bytes(raw[:100]))
    with pytest.raises(DatasetError, match="corrupted chunk"):
        open_dataset(tmp_path / "ds").load()
    m = tmp_path / "ds" / "manifest.json"
    text = m.read_text()
    m.write_text(text[: len(text) // 2])
    with pytest.raises(DatasetError, match="unreadable manifest"):
        open_dataset(tmp_path / "ds")
    data = json.loads(text)
    data["schema"] = "shoslif-sim/dataset-999"
    m.write_text(json.dumps(data))
    with pytest.raises(DatasetError, match="dataset-999"):
        open_dataset(tmp_path / "ds")


def test_a_chunk_needing_pickle_is_refused(tmp_path):
    with DatasetWriter(tmp_path / "ds", {}) as w:
        w.add_episode(_batch())
    chunk = tmp_path / "ds" / "episode-000000.npz"
    arrays = dict(np.load(chunk))
    arrays["world"] = np.array([{"evil": 1}] * 7, dtype=object)
    with open(chunk, "wb") as f:
        np.savez(f, **arrays)
    ds = open_dataset(tmp_path / "ds")
    ds.manifest["episodes"][0]["sha256"] = _sha256(chunk)  # consistent, but malicious
    with pytest.raises(DatasetError, match="unreadable chunk"):
        ds.load()


def test_fan_protocol_shoots_five_headings_on_straights(tmp_path):
    res = collect("eb2_corner", 1, "fan", tmp_path / "fan", seed=4)
    assert res.collisions == 0 and res.laps == 1
    b = open_dataset(tmp_path / "fan").load()
    straight = b.state == 0
    xy = b.pose[:, :2]
    groups = 0
    i = 0
    while i + 5 <= len(b):
        if straight[i] and np.allclose(xy[i : i + 5], xy[i], atol=1e-9):
            yaw0 = b.pose[i + 2, 2]
            offs = np.degrees(b.pose[i : i + 5, 2] - yaw0)
            assert np.allclose(offs - offs[2], np.array(FAN_PROTOCOL_OFFSETS_DEG), atol=0.5)
            # corrected headings undo the offsets
            corr = b.heading_correction_deg[i : i + 5]
            assert np.allclose(np.diff(corr), -5.0, atol=1.0)
            groups += 1
            i += 5
        else:
            i += 1
    assert groups >= 15  # 2-3 m apart along ~55 m
    turn_pts = xy[~straight]
    gaps = np.hypot(*np.diff(turn_pts, axis=0).T)
    assert len(turn_pts) > 8 and np.median(gaps) < 0.5


def test_continuous_protocol_keeps_every_frame_with_teacher_labels(tmp_path):
    res = collect("eb2_corner", 1, "continuous", tmp_path / "c", seed=1)
    b = open_dataset(tmp_path / "c").load()
    assert len(b) == res.samples > 500
    assert np.all(np.diff(b.step) == 1)
    assert set(np.unique(b.state)) == {0, 1, 2}
    assert np.array_equal(b.prev_state[1:], b.state[:-1])
    # recording stops where the untrained part of the route begins
    from shoslif_sim.worlds import load_layout

    lay = load_layout("eb2_corner")
    assert all(lay.train_at(lay.centre.project(x, y).s_m) for x, y in b.pose[::25, :2])


def test_a_killed_collection_keeps_its_finished_episodes(tmp_path):
    out = tmp_path / "killed"
    code = (
        "from shoslif_sim.experiments.collect import collect\n"
        f"collect('eb2_corner', 50, 'continuous', {str(out)!r}, seed=0)\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        env={**os.environ},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.time() + 300
        while time.time() < deadline:
            m = out / "manifest.json"
            if m.exists() and json.loads(m.read_text())["counts"]["episodes"] >= 1:
                break
            time.sleep(0.2)
        else:
            pytest.fail("no episode was finished in time")
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    ds = open_dataset(out)
    assert not ds.complete
    n = len(ds.episodes)
    assert n >= 1
    batch = ds.load()  # every listed episode is whole
    assert len(batch) == sum(e["samples"] for e in ds.episodes) > 0


# ------------------------------------------------------------------ untrusted datasets
def _dataset(tmp_path, name="ds", laps=None, close=True):
    meta = {"world": "tiny", "seed": 3, **({"laps": laps} if laps is not None else {})}
    w = DatasetWriter(tmp_path / name, meta)
    w.add_episode(_batch(5, 1, 0), outcome="goal")
    if close:
        w.close()
    return tmp_path / name


def _edit_manifest(ds, change):
    m = json.loads((ds / "manifest.json").read_text())
    change(m)
    (ds / "manifest.json").write_text(json.dumps(m))


def test_a_manifest_cannot_point_outside_its_folder(tmp_path):
    ds = _dataset(tmp_path)
    outside = tmp_path / "outside"
    outside.mkdir()
    chunk = ds / "episode-000000.npz"
    (outside / "other.npz").write_bytes(chunk.read_bytes())
    for where in ("../outside/other.npz", str(outside / "other.npz")):
        _edit_manifest(ds, lambda m, w=where: m["episodes"][0].update(file=w))
        with pytest.raises(DatasetError, match="file") as e:
            open_dataset(ds).load()
        assert "\n" not in str(e.value)
    _edit_manifest(ds, lambda m: m["episodes"][0].update(file="episode-000000.npz"))
    chunk.unlink()
    chunk.symlink_to(outside / "other.npz")  # a link out of the folder
    with pytest.raises(DatasetError, match="no link"):
        open_dataset(ds).load()


@pytest.mark.parametrize(
    "change, says",
    [
        (lambda m: m.update(fields=None, episodes=[None]), "episodes.0"),
        (lambda m: m["episodes"][0].update(file=123), "episodes.0.file"),
        (lambda m: m.update(episodes="all"), "episodes"),
        (lambda m: m.update(counts={"samples": -1, "episodes": 1}), "counts.samples"),
        (lambda m: m["episodes"][0].update(sha256=None, samples=True), "episodes.0.samples"),
        (lambda m: m["fields"]["image"].update(shape="big"), "fields.image.shape"),
        (lambda m: m.update(schema="x" * 10_000), "schema"),
    ],
)
def test_a_malformed_manifest_is_one_line(tmp_path, change, says):
    ds = _dataset(tmp_path)
    _edit_manifest(ds, change)
    with pytest.raises(DatasetError, match=says) as e:
        open_dataset(ds).load()
    assert str(e.value).startswith(str(ds)) and "\n" not in str(e.value)
    assert len(str(e.value)) < 300 + len(str(ds))


def test_images_stored_as_floats_are_refused(tmp_path):
    ds = _dataset(tmp_path)
    chunk = ds / "episode-000000.npz"
    with np.load(chunk, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["image"] = arrays["image"].astype(np.float64)
    np.savez_compressed(chunk, **arrays)
    _edit_manifest(ds, lambda m: m["episodes"][0].update(sha256=_sha256(chunk)))
    with pytest.raises(DatasetError, match="image is float64"):
        open_dataset(ds).load()


def test_overwrite_only_replaces_a_dataset(tmp_path):
    """--overwrite on a folder that is not a dataset deletes nothing, dotfiles included."""
    folder = tmp_path / "mine"
    folder.mkdir()
    for name in (".env", "weights.npz", "manifest.json"):
        (folder / name).write_text("the user's")
    with pytest.raises(FileExistsError, match="not a shoslif-sim dataset"):
        DatasetWriter(folder, {}, overwrite=True)
    assert sorted(p.name for p in folder.iterdir()) == [".env", "manifest.json", "weights.npz"]
    ds = _dataset(tmp_path)
    (ds / ".env").write_text("secret")
    with pytest.raises(FileExistsError, match=".env"):
        DatasetWriter(ds, {}, overwrite=True)
    assert (ds / ".env").read_text() == "secret" and (ds / "episode-000000.npz").exists()
    (ds / ".env").unlink()
    DatasetWriter(ds, {}, overwrite=True)  # a dataset of ours is replaced
    assert not (ds / "episode-000000.npz").exists()


def test_train_refuses_an_interrupted_collection_unless_allowed(tmp_path):
    ds = _dataset(tmp_path, laps=3, close=False)  # one of three laps, never closed
    cmd = [sys.executable, "-m", "shoslif_sim.experiments.cli", "train", "--agent",
           "shoslif-mdf", "--data", str(ds), "--out", str(tmp_path / "m.shoslif")]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "episodes [1, 2] are missing" in proc.stderr
    assert not (tmp_path / "m.shoslif").exists()
    proc = subprocess.run([*cmd, "--allow-incomplete"], capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "warning" in proc.stderr and "episodes [1, 2] are missing" in proc.stderr
    assert (tmp_path / "m.shoslif").exists()
