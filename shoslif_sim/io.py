"""The model file format: arrays plus a JSON header in a zip, loadable without pickle.

A model file is a zip archive with ``header.json`` (format name and version, the model's kind,
its parameters and metadata, and for every array its dtype, shape and SHA-256) and one
``.npy`` member per array, written with ``allow_pickle=False``.  Files are written to a
temporary name and renamed into place, so a crash never leaves half a model under the final
name.  Loading refuses, with a message that says which, a file that is not a zip (truncated or
corrupted), a header of another format or version, a member whose checksum does not match, or
an array that would need unpickling.

Model files are exchanged, so loading is bounded before anything is allocated: the header is
at most ``MAX_HEADER_BYTES``; an array's declared dtype must be a plain number, boolean or
string type and its declared size at most ``MAX_ARRAY_BYTES`` (all arrays together
``MAX_MODEL_BYTES``); the zip's own record of the member's size must agree with that
declaration before the member is read, and it is read in a stream that stops there (a
decompression bomb is refused from the zip's directory, not after inflating it); the
``.npy`` header inside must declare the same dtype and shape as the model's header.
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

MAX_HEADER_BYTES = 16 << 20  # header.json
MAX_ARRAY_BYTES = 1 << 30  # one array (a tree of 50,000 80 x 60 float32 samples is 0.96 GB)
MAX_MODEL_BYTES = 4 << 30  # every array of a model together
MAX_NDIM = 8
NPY_HEADER_MAX_BYTES = 1 << 16  # an .npy member's own header (numpy writes a few hundred)
ARRAY_KINDS = "biufcSU"  # booleans, integers, floats, complex, byte and unicode strings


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


def _read_member(z: zipfile.ZipFile, name: str, limit: int) -> bytes:
    """A member's bytes, refused (``ValueError``) when the zip's directory gives it more than
    ``limit`` bytes, and read in a stream that never goes past that."""
    info = z.getinfo(name)  # KeyError: missing
    if info.file_size > limit:
        raise ValueError(f"holds {info.file_size} bytes, more than the limit of {limit}")
    try:
        with z.open(info) as f:  # zipfile stops at file_size and checks the CRC there
            data = f.read(limit + 1)
    except (RuntimeError, NotImplementedError, EOFError, zlib_error()) as exc:
        # an encryption flag, an unknown compression method, a cut or corrupt stream
        raise zipfile.BadZipFile(str(exc)) from None
    return data


def _header(z: zipfile.ZipFile, path: Path, kind) -> dict[str, Any]:
    try:
        header = json.loads(_read_member(z, "header.json", MAX_HEADER_BYTES))
    except KeyError:
        raise ModelFormatError(f"{path}: no header.json; not a shoslif-sim model") from None
    except (
        zipfile.BadZipFile,
        json.JSONDecodeError,
        UnicodeDecodeError,
        ValueError,
        OSError,
        EOFError,
        RecursionError,
        zlib_error(),
    ) as exc:
        raise ModelFormatError(f"{path}: unreadable header ({short(exc)})") from None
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
            f"{path}: a {short(header.get('kind'))} model; "
            f"expected {' or '.join(map(repr, kinds))}"
        )
    for field in ("params", "meta", "arrays"):
        if not isinstance(header.get(field, {}), dict):
            raise ModelFormatError(
                f"{path}: header field {field!r} is {type(header[field]).__name__}; "
                "expected an object"
            )
    return header


def short(value: Any, n: int = 80) -> str:
    """``repr(value)`` (an exception: its message) cut to ``n`` characters, on one line: an
    error quotes a file, never floods."""
    text = " ".join(str(value).split()) if isinstance(value, BaseException) else repr(value)
    return text if len(text) <= n else text[: n - 3] + "..."


def state_array(
    arrays: dict[str, np.ndarray],
    name: str,
    shape: tuple[int | None, ...],
    kinds: str = "f",
    finite: bool = True,
) -> np.ndarray:
    """``arrays[name]`` of a loaded model, checked before an estimator uses it: present, of a
    dtype kind in ``kinds`` (``"f"`` floats, ``"iu"`` integers; integers are taken as floats
    too), with ``len(shape)`` dimensions of the given sizes (``None``: any), and finite.
    ``ValueError`` naming the array otherwise (``from_state`` turns it into a one-line
    :class:`ModelFormatError`)."""
    if name not in arrays:
        raise ValueError(f"array {name} is missing")
    a = arrays[name]
    ok_kind = a.dtype.kind in kinds or (a.dtype.kind in "iu" and "f" in kinds)
    want = "x".join("n" if s is None else str(s) for s in shape) or "a scalar"
    if (
        not ok_kind
        or a.ndim != len(shape)
        or any(s is not None and s != n for s, n in zip(shape, a.shape))
    ):
        raise ValueError(f"array {name} is {a.dtype} {list(a.shape)}; expected {want} ({kinds})")
    if finite and a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise ValueError(f"array {name} holds values that are not finite")
    return a


def _array_spec(path: Path, name: str, spec: Any) -> tuple[np.dtype, tuple[int, ...], str, int]:
    """The dtype, shape and checksum an array's header entry declares, every bound checked
    before anything is allocated."""
    where = f"{path}: array {short(name, 40)}"
    if not isinstance(spec, dict):
        raise ModelFormatError(f"{where}: its header entry is not an object")
    shape, digest = spec.get("shape"), spec.get("sha256")
    if not (
        isinstance(shape, list)
        and len(shape) <= MAX_NDIM
        and all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape)
    ):
        raise ModelFormatError(f"{where}: shape {short(shape)} is not a list of sizes")
    if not isinstance(digest, str):
        raise ModelFormatError(f"{where}: no sha256")
    try:
        dtype = np.dtype(spec.get("dtype"))
    except (TypeError, ValueError):
        raise ModelFormatError(f"{where}: dtype {short(spec.get('dtype'))} is unknown") from None
    if dtype.kind not in ARRAY_KINDS or dtype.hasobject or dtype.fields is not None:
        raise ModelFormatError(f"{where}: dtype {dtype.str} refused (needs pickle or structure)")
    if dtype.itemsize == 0:
        raise ModelFormatError(f"{where}: dtype {dtype.str} has no size")
    n = 1
    for d in shape:
        n *= d
    if n * dtype.itemsize > MAX_ARRAY_BYTES:
        raise ModelFormatError(
            f"{where}: declares {n * dtype.itemsize} bytes, more than the limit of "
            f"{MAX_ARRAY_BYTES}"
        )
    return dtype, tuple(shape), digest, n * dtype.itemsize


def _read_npy(b: bytes, dtype: np.dtype, shape: tuple[int, ...]) -> np.ndarray:
    """The array of an ``.npy`` member whose own header must declare ``dtype`` and ``shape``
    (``ValueError`` otherwise), read without pickle."""
    f = io.BytesIO(b)
    version = np.lib.format.read_magic(f)
    if version == (1, 0):
        got_shape, fortran, got_dtype = np.lib.format.read_array_header_1_0(f)
    elif version == (2, 0):
        got_shape, fortran, got_dtype = np.lib.format.read_array_header_2_0(f)
    else:
        raise ValueError(f"npy format version {version} refused")
    if got_dtype != dtype or tuple(got_shape) != shape:
        raise ValueError(
            f"its .npy header says {got_dtype.str} {list(got_shape)}, the model's header says "
            f"{dtype.str} {list(shape)}"
        )
    f.seek(0)
    return np.lib.format.read_array(f, allow_pickle=False)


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


LOAD_ERRORS = (ValueError, TypeError, KeyError, IndexError, OverflowError)


def refused(path: str | Path, exc: BaseException) -> ModelFormatError:
    """The one-line refusal of a model file whose fields a loader could not use (one of
    :data:`LOAD_ERRORS`): a missing field by its name, any other error cut short."""
    what = f"missing field {exc}" if isinstance(exc, KeyError) else short(exc, 240)
    return ModelFormatError(f"{path}: refused ({what})")


def checked_state(path: str | Path, cls, header: dict[str, Any], arrays: dict[str, np.ndarray]):
    """``cls.from_state(params, arrays, meta)`` of a loaded model, with the parameters it
    does not take, a parameter it refuses and a missing or malformed array or field each a
    one-line :class:`ModelFormatError` naming the file."""
    params = header.get("params", {})
    from_params(cls, params, path)  # unknown parameters: another version wrote it
    try:
        return cls.from_state(params, arrays, header.get("meta", {}))
    except ModelFormatError:
        raise
    except LOAD_ERRORS as exc:
        raise refused(path, exc) from None


def load_model(
    path: str | Path, kind: str | tuple[str, ...] | None = None
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(header, arrays) of a model file, every check passed."""
    path = Path(path)
    with _open(path) as z:
        header = _header(z, path, kind)
        specs = {
            name: _array_spec(path, name, spec) for name, spec in header.get("arrays", {}).items()
        }
        total = sum(spec[3] for spec in specs.values())
        if total > MAX_MODEL_BYTES:
            raise ModelFormatError(
                f"{path}: its arrays declare {total} bytes, more than the limit of "
                f"{MAX_MODEL_BYTES}"
            )
        arrays = {}
        for name, (dtype, shape, digest, nbytes) in specs.items():
            where = f"{path}: array {short(name, 40)}"
            member = f"arrays/{name}.npy"
            try:
                b = _read_member(z, member, nbytes + NPY_HEADER_MAX_BYTES)
            except KeyError:
                raise ModelFormatError(f"{where} is missing") from None
            except ValueError as exc:
                raise ModelFormatError(f"{where}: {exc} for {dtype.str} {list(shape)}") from None
            except (zipfile.BadZipFile, OSError, EOFError, zlib_error()) as exc:
                raise ModelFormatError(f"{where} is corrupted ({short(exc)})") from None
            if hashlib.sha256(b).hexdigest() != digest:
                raise ModelFormatError(f"{where} is corrupted (checksum mismatch)")
            try:
                a = _read_npy(b, dtype, shape)
            except (ValueError, EOFError, SyntaxError) as exc:
                raise ModelFormatError(f"{where} refused ({short(exc, 200)})") from None
            arrays[name] = a
    return header, arrays


def zlib_error():
    import zlib

    return zlib.error
