"""The model file format: arrays plus a JSON header in a zip, loadable without pickle.

A model file is a zip archive with ``header.json`` (format name and version, the model's kind,
its parameters and metadata, and for every array its dtype, shape and SHA-256) and one
``.npy`` member per array, written with ``allow_pickle=False``.  Files are written to a
temporary name and renamed into place, so a crash never leaves half a model under the final
name.  Loading refuses, with a message that says which, a file that is not a zip (truncated or
corrupted), a header of another format or version, a member whose checksum does not match, or
an array that would need unpickling.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "shoslif-sim/model"
VERSION = 2


class ModelFormatError(ValueError):
    """A model file that cannot be loaded as it claims to be."""


def _default_mode() -> int:
    """The mode a plain open() would give a new file (mkstemp's 0600 ignores the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextmanager
def atomic_file(path: str | Path, mode: str = "wb") -> Iterator[Any]:
    """Write to a temporary file beside ``path`` and rename it into place when done: readers
    see the old file or the whole new one, never half of it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def save_model(
    path: str | Path,
    kind: str,
    params: dict[str, Any],
    arrays: dict[str, np.ndarray],
    meta: dict[str, Any] | None = None,
) -> Path:
    """Write a model atomically; returns the path."""
    path = Path(path)
    blobs, index = {}, {}
    for name, a in arrays.items():
        a = np.asarray(a)
        if a.dtype.kind == "O":
            raise ModelFormatError(f"array {name!r} has dtype object, which needs pickle")
        b = _npy_bytes(a)
        blobs[name] = b
        index[name] = {
            "dtype": a.dtype.str,
            "shape": list(a.shape),
            "sha256": hashlib.sha256(b).hexdigest(),
        }
    header = {
        "format": FORMAT,
        "version": VERSION,
        "kind": kind,
        "params": params,
        "meta": meta or {},
        "arrays": index,
    }
    try:
        header_bytes = json.dumps(header, indent=1, sort_keys=True).encode()
    except TypeError as exc:
        raise ModelFormatError(f"model parameters must be JSON values: {exc}") from None
    with atomic_file(path) as f:
        with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
            z.writestr("header.json", header_bytes)
            for name, b in blobs.items():
                z.writestr(f"arrays/{name}.npy", b)
    return path


def _open(path: Path) -> zipfile.ZipFile:
    if not path.is_file():
        raise ModelFormatError(f"{path}: no such model file")
    try:
        return zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise ModelFormatError(
            f"{path}: not a shoslif-sim model (truncated or corrupted: {exc})"
        ) from None


def _header(z: zipfile.ZipFile, path: Path, kind) -> dict[str, Any]:
    try:
        header = json.loads(z.read("header.json"))
    except KeyError:
        raise ModelFormatError(f"{path}: no header.json; not a shoslif-sim model") from None
    except (zipfile.BadZipFile, json.JSONDecodeError, OSError, EOFError, zlib_error()) as exc:
        raise ModelFormatError(f"{path}: unreadable header ({exc})") from None
    fmt = header.get("format") if isinstance(header, dict) else None
    if fmt != FORMAT:
        raise ModelFormatError(f"{path}: format {fmt!r}; expected {FORMAT!r}")
    if header.get("version") != VERSION:
        raise ModelFormatError(
            f"{path}: model format version {header.get('version')!r}; "
            f"this version of shoslif-sim reads version {VERSION}"
        )
    kinds = (kind,) if isinstance(kind, str) else kind
    if kinds is not None and header.get("kind") not in kinds:
        raise ModelFormatError(
            f"{path}: a {header.get('kind')!r} model; expected {' or '.join(map(repr, kinds))}"
        )
    return header


def read_header(path: str | Path, kind: str | tuple[str, ...] | None = None) -> dict[str, Any]:
    """The checked header of a model file, without reading its arrays."""
    path = Path(path)
    with _open(path) as z:
        return _header(z, path, kind)


def json_values(params: dict[str, Any]) -> dict[str, Any]:
    """Parameters as JSON values for a model file's header: tuples as lists, numpy scalars as
    Python numbers (anything else that JSON cannot hold is refused when the file is written)."""
    out = {}
    for k, v in params.items():
        if isinstance(v, tuple):
            v = [w.item() if isinstance(w, np.generic) else w for w in v]
        elif isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    return out


def from_params(cls, params: dict[str, Any], path: str | Path):
    """``cls(**params)`` for the parameters in a model file's header; a parameter that
    ``cls`` does not take (a file written by another version) is a clear error."""
    import inspect

    names = set(inspect.signature(cls.__init__).parameters) - {"self"}
    unknown = sorted(set(params) - names)
    if unknown:
        raise ModelFormatError(
            f"{path}: the model's parameters {unknown} are not parameters "
            f"of {cls.__name__}; it was written by another version of "
            f"shoslif-sim"
        )
    return cls(**params)


def load_model(
    path: str | Path, kind: str | tuple[str, ...] | None = None
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(header, arrays) of a model file, every check passed."""
    path = Path(path)
    with _open(path) as z:
        header = _header(z, path, kind)
        arrays = {}
        for name, spec in header.get("arrays", {}).items():
            member = f"arrays/{name}.npy"
            try:
                b = z.read(member)
            except KeyError:
                raise ModelFormatError(f"{path}: array {name!r} is missing") from None
            except (zipfile.BadZipFile, OSError, EOFError, zlib_error()) as exc:
                raise ModelFormatError(f"{path}: array {name!r} is corrupted ({exc})") from None
            if hashlib.sha256(b).hexdigest() != spec.get("sha256"):
                raise ModelFormatError(f"{path}: array {name!r} is corrupted (checksum mismatch)")
            try:
                a = np.lib.format.read_array(io.BytesIO(b), allow_pickle=False)
            except ValueError as exc:
                raise ModelFormatError(f"{path}: array {name!r} refused ({exc})") from None
            if a.dtype.str != spec.get("dtype") or list(a.shape) != spec.get("shape"):
                raise ModelFormatError(
                    f"{path}: array {name!r} is {a.dtype.str} {list(a.shape)}, "
                    f"the header says {spec.get('dtype')} {spec.get('shape')}"
                )
            arrays[name] = a
    return header, arrays


def zlib_error():
    import zlib

    return zlib.error
