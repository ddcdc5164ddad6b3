"""Datasets on disk: one compressed chunk per episode and a JSON manifest, no pickle.

Layout of a dataset directory::

    manifest.json          schema, fields (dtype and shape), counts, world, seed, protocol,
                           and one entry per finished episode (file, rows, sha256)
    episode-000000.npz     that episode's arrays (numpy.savez_compressed)

Every chunk is written to a temporary file and renamed into place, then the manifest is
rewritten the same way; so a collection that is killed keeps every episode it finished, and a
reader never sees half a chunk.  Loading checks the manifest against its schema
(:class:`Manifest`), the fields, their dtypes, the row counts and each chunk's checksum, and
refuses a mismatch with a message that names the file.  A chunk is named
``episode-NNNNNN.npz`` and lies in the dataset's own folder: a manifest cannot point
elsewhere (no ``..``, no absolute path, no symbolic link out).
"""

from __future__ import annotations

import hashlib
import json
import re
import time
import zipfile
import zlib
from dataclasses import fields
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, StrictInt, ValidationError

from shoslif_sim.data import FIELD_DTYPES, SampleBatch
from shoslif_sim.io import atomic_file, short
from shoslif_sim.vocabulary import IMAGE_SHAPE

SCHEMA = "shoslif-sim/dataset-1"
MANIFEST = "manifest.json"


class DatasetError(ValueError):
    """A dataset that cannot be read as it claims to be."""


CHUNK_NAME = re.compile(r"episode-\d{6}\.npz")
TEMP_NAME = re.compile(r"\.(manifest\.json|episode-\d{6}\.npz)\..+")  # atomic_file's
MAX_MANIFEST_BYTES = 64 << 20


class _Loose(BaseModel):
    model_config = ConfigDict(extra="allow", allow_inf_nan=False)


class FieldSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    dtype: str = Field(max_length=32)
    shape: list[StrictInt] = Field(max_length=4)


class Entry(_Loose):
    """One episode: its index, its rows and (when it has rows) its chunk and checksum."""

    index: StrictInt = Field(ge=0)
    samples: StrictInt = Field(ge=0)
    file: str | None = Field(None, pattern=f"^{CHUNK_NAME.pattern}$")  # anchored: the whole name
    sha256: str | None = Field(None, pattern=r"^[0-9a-f]{64}$")


class Counts(_Loose):
    samples: StrictInt = Field(ge=0)
    episodes: StrictInt = Field(ge=0)


class Manifest(_Loose):
    """What ``manifest.json`` must hold (other keys, the collection's settings, are kept)."""

    schema_: Literal["shoslif-sim/dataset-1"] = Field(alias="schema")
    complete: bool = False
    laps: StrictInt | None = Field(None, ge=0)
    fields: dict[str, FieldSpec] | None
    counts: Counts
    episodes: list[Entry]


def _manifest_error(mpath: Path, exc: ValidationError) -> DatasetError:
    err = exc.errors()[0]
    parts = [
        str(p) if re.fullmatch(r"[\w-]{1,40}", str(p)) else repr(str(p)[:20]) for p in err["loc"]
    ]
    where = ".".join(parts) or "(top level)"
    msg = " ".join(str(err.get("msg", "invalid")).split())
    return DatasetError(f"{mpath}: {where}: {msg}; got {short(err.get('input'), 60)}")


def _atomic_write(path: Path, data: bytes) -> None:
    with atomic_file(path) as f:
        f.write(data)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _field_spec(batch: SampleBatch) -> dict[str, dict[str, Any]]:
    return {
        name: {"dtype": str(arr.dtype) if name != "world" else "str", "shape": list(arr.shape[1:])}
        for name, arr in batch.as_dict().items()
    }


class DatasetWriter:
    """Writes episodes one by one; ``close()`` marks the dataset complete."""

    def __init__(self, path: str | Path, meta: dict[str, Any], overwrite: bool = False):
        self.path = Path(path)
        for child in self.check_target(self.path, overwrite):
            child.unlink()
        self.path.mkdir(parents=True, exist_ok=True)
        self.manifest: dict[str, Any] = {
            "schema": SCHEMA,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "complete": False,
            **meta,
            "fields": None,
            "counts": {"samples": 0, "episodes": 0, "states": {str(i): 0 for i in range(6)}},
            "episodes": [],
        }
        self._write_manifest()

    @staticmethod
    def check_target(path: Path, overwrite: bool = False) -> list[Path]:
        """What writing a dataset to ``path`` would delete (a ``FileExistsError`` if it would
        lose anything not of a dataset): call it before the work that makes the dataset."""
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise FileExistsError(f"{path} is a file; a dataset is a folder")
        if not (path.exists() and any(path.iterdir())):
            return []
        if not overwrite:
            raise FileExistsError(
                f"{path} exists and is not empty; choose another --out or pass --overwrite"
            )
        try:  # only a dataset this project wrote is overwritten
            Dataset(path)
        except DatasetError as exc:
            raise FileExistsError(
                f"{path} is not a shoslif-sim dataset ({exc}); refusing to overwrite it"
            ) from None
        ours = [
            c
            for c in path.iterdir()
            if c.is_file()
            and not c.is_symlink()
            and (c.name == MANIFEST or CHUNK_NAME.fullmatch(c.name) or TEMP_NAME.fullmatch(c.name))
        ]
        foreign = sorted(set(path.iterdir()) - set(ours))
        if foreign:  # check everything before deleting anything
            raise FileExistsError(
                f"{path} holds {foreign[0].name}, which is not part of a dataset; refusing to "
                "overwrite it"
            )
        return ours

    def _write_manifest(self) -> None:
        _atomic_write(
            self.path / MANIFEST, json.dumps(self.manifest, indent=1, sort_keys=False).encode()
        )

    def add_episode(self, batch: SampleBatch, **extra: Any) -> None:
        """Write one finished episode (an empty one is recorded with no chunk)."""
        m = self.manifest
        index = len(m["episodes"])
        entry: dict[str, Any] = {"index": index, "samples": len(batch), **extra}
        if len(batch):
            spec = _field_spec(batch)
            if m["fields"] is None:
                m["fields"] = spec
            elif m["fields"] != spec:
                raise DatasetError(
                    f"episode {index} has fields {spec}, the dataset has {m['fields']}"
                )
            name = f"episode-{index:06d}.npz"
            with atomic_file(self.path / name) as f:
                np.savez_compressed(f, **batch.as_dict())
            entry.update(file=name, sha256=_sha256(self.path / name))
        m["episodes"].append(entry)
        c = m["counts"]
        c["samples"] += len(batch)
        c["episodes"] += 1
        for k, v in batch.state_counts().items():
            c["states"][k] += v
        self._write_manifest()

    def close(self, **final: Any) -> dict[str, Any]:
        self.manifest.update(final)
        self.manifest["complete"] = True
        self._write_manifest()
        return self.manifest

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        return False


class Dataset:
    """A dataset directory, checked on opening; ``load()`` gives a :class:`SampleBatch`."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        mpath = self.path / MANIFEST
        if not mpath.is_file():
            raise DatasetError(f"{self.path}: no {MANIFEST}; not a shoslif-sim dataset")
        try:
            with open(mpath, "rb") as f:
                raw = f.read(MAX_MANIFEST_BYTES + 1)
            if len(raw) > MAX_MANIFEST_BYTES:
                raise DatasetError(f"{mpath}: larger than {MAX_MANIFEST_BYTES >> 20} MiB")
            self.manifest = json.loads(raw)
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            raise DatasetError(f"{mpath}: unreadable manifest ({exc})") from None
        if not isinstance(self.manifest, dict) or self.manifest.get("schema") != SCHEMA:
            got = self.manifest.get("schema") if isinstance(self.manifest, dict) else None
            raise DatasetError(f"{mpath}: schema {short(got, 60)}; this version reads {SCHEMA!r}")
        try:
            Manifest.model_validate(self.manifest)
        except ValidationError as exc:
            raise _manifest_error(mpath, exc) from None
        flds = self.manifest["fields"]
        if flds is not None and set(flds) != set(FIELD_DTYPES):
            raise DatasetError(f"{mpath}: fields {sorted(flds)}; expected {sorted(FIELD_DTYPES)}")
        if flds is None and any(e.get("file") for e in self.manifest["episodes"]):
            raise DatasetError(f"{mpath}: fields: null, yet episodes have chunks")

    def missing_episodes(self) -> list[int]:
        """The episodes a collection set out to record (its ``laps``) and did not finish."""
        planned = self.manifest.get("laps")
        done = {int(e["index"]) for e in self.manifest["episodes"]}
        return [i for i in range(int(planned or 0)) if i not in done]

    @property
    def complete(self) -> bool:
        return bool(self.manifest.get("complete"))

    @property
    def episodes(self) -> list[dict[str, Any]]:
        return list(self.manifest["episodes"])

    def __len__(self) -> int:
        return int(self.manifest["counts"]["samples"])

    def load_episode(self, entry: dict[str, Any]) -> SampleBatch:
        if not entry.get("file"):
            return SampleBatch.empty(
                tuple(self.manifest["fields"]["image"]["shape"])
                if self.manifest["fields"]
                else IMAGE_SHAPE
            )
        path = self.path / entry["file"]
        if path.is_symlink():  # the name is the schema's (episode-NNNNNN.npz, nothing else)
            raise DatasetError(
                f"{self.path / MANIFEST}: chunk {str(entry['file'])[:60]!r} is not a chunk of "
                "this folder (episode-NNNNNN.npz, no link)"
            )
        if not path.is_file():
            raise DatasetError(f"{path}: chunk listed in the manifest is missing")
        if _sha256(path) != entry.get("sha256"):
            raise DatasetError(f"{path}: corrupted chunk (checksum does not match the manifest)")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (
            ValueError,
            OSError,
            zipfile.BadZipFile,
            EOFError,
            RuntimeError,  # an encryption flag
            NotImplementedError,  # an unknown compression method
            zlib.error,
        ) as exc:
            raise DatasetError(f"{path}: unreadable chunk ({short(exc, 160)})") from None
        missing = set(FIELD_DTYPES) - set(arrays)
        if missing:
            raise DatasetError(f"{path}: chunk lacks fields {sorted(missing)}")
        for name, want in FIELD_DTYPES.items():
            got = arrays[name].dtype
            if (got.kind != "U") if want is np.str_ else (got != np.dtype(want)):
                raise DatasetError(
                    f"{path}: field {name} is {got}; a dataset stores {want.__name__}"
                )
        spec = self.manifest["fields"]
        for name, arr in arrays.items():
            if name in spec and list(arr.shape[1:]) != spec[name]["shape"]:
                raise DatasetError(
                    f"{path}: field {name} has shape {arr.shape[1:]}, the "
                    f"manifest says {spec[name]['shape']}"
                )
        try:
            batch = SampleBatch(**{f.name: arrays[f.name] for f in fields(SampleBatch)})
        except ValueError as exc:
            raise DatasetError(f"{path}: {exc}") from None
        if len(batch) != entry["samples"]:
            raise DatasetError(f"{path}: {len(batch)} rows, the manifest says {entry['samples']}")
        return batch

    def load(self, episodes: list[int] | None = None) -> SampleBatch:
        entries = self.episodes if episodes is None else [self.episodes[i] for i in episodes]
        batches = [self.load_episode(e) for e in entries]
        batches = [b for b in batches if len(b)]
        if not batches:
            shape = (
                tuple(self.manifest["fields"]["image"]["shape"])
                if self.manifest["fields"]
                else IMAGE_SHAPE
            )
            return SampleBatch.empty(shape)
        return SampleBatch.concatenate(batches)


def open_dataset(path: str | Path) -> Dataset:
    return Dataset(path)


def load_samples(path: str | Path) -> SampleBatch:
    return Dataset(path).load()
