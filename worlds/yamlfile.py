"""Reading YAML files that a typed (pydantic) model validates, with errors that name the file,
the line and the key: the worlds' files and the experiments' configs both load this way.

``read_yaml`` parses a file into plain data and the YAML node tree (for line numbers);
``line_of`` finds the line of a location; ``loc_to_field`` writes a location as
``route.segments[3].junction.type``; ``explain`` puts one pydantic error in plain words, with
the nearest valid key for an unknown one.
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Any

import yaml

MAX_BYTES = 4 * 2**20  # a configuration or world file is small; anything larger is refused


class YamlFileError(ValueError):
    """A file that cannot be read as the YAML it should be: ``where`` (file and line),
    ``field`` and what was expected."""

    def __init__(self, source: str, field: str, message: str, line: int | None = None):
        self.source, self.field, self.line = source, field, line
        where = f"{source}:{line}" if line else source
        super().__init__(f"{where}: {field}: {message}")


def read_yaml(path: str | Path, error: type[YamlFileError] = YamlFileError):
    """(data, node) of a YAML file; an unreadable, oversized or malformed file is an
    ``error`` naming the file (and the line, for a syntax error)."""
    path = Path(path)
    source = str(path)
    try:
        if path.stat().st_size > MAX_BYTES:
            raise error(source, "(file)", f"larger than {MAX_BYTES // 2**20} MiB; not a config")
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(source, "(file)", f"cannot read it: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        why = f"not UTF-8 text ({exc.reason} at byte {exc.start})"
        raise error(source, "(file)", why) from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        raise error(
            source, "(syntax)", f"not valid YAML: {getattr(exc, 'problem', exc)}", line
        ) from None
    return data, node


def loc_to_field(loc: tuple) -> str:
    """A pydantic location as dotted keys and indices: ``route.segments[3].junction``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def line_of(node: yaml.Node | None, loc: tuple) -> int | None:
    """Line (1-based) of the YAML node at ``loc``, or of its deepest existing parent."""
    line = node.start_mark.line + 1 if node is not None else None
    for part in loc:
        if node is None:
            break
        nxt = None
        if isinstance(node, yaml.MappingNode) and isinstance(part, str):
            for k, v in node.value:
                if getattr(k, "value", None) == part:
                    nxt = v
                    line = k.start_mark.line + 1
                    break
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int):
            if 0 <= part < len(node.value):
                nxt = node.value[part]
                line = nxt.start_mark.line + 1
        node = nxt
    return line


def _short(value: Any, limit: int = 120) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def explain(err: dict, fields: list[str], key: str | None = None) -> str:
    """One pydantic error in plain words, with 'did you mean' (among ``fields``) for an
    unknown key (``key``, the last part of the location unless given); the offending value
    is shown cut short."""
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        key = key if key is not None else str(err["loc"][-1])
        close = difflib.get_close_matches(key, fields, n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        return f"unknown key {key!r}{hint}"
    if kind == "missing":
        return "required field is missing"
    if kind in ("literal_error", "enum"):
        return (
            f"expected {err.get('ctx', {}).get('expected', 'one of the allowed values')}; "
            f"got {_short(err.get('input'))}"
        )
    msg = err.get("msg", "invalid value").removeprefix("Value error, ")
    if kind in ("value_error", "assertion_error", "segment_kind"):
        return msg
    return f"{msg}; got {_short(err.get('input'))}"
