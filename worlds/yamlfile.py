"""Reading YAML files that a typed (pydantic) model validates, with errors that name the file,
the line and the key: the worlds' files and the experiments' configs both load this way.

``read_yaml`` parses a file into plain data and the YAML node tree (for line numbers);
``line_of`` finds the line of a location; ``loc_to_field`` writes a location as
``route.segments[3].junction.type``; ``explain`` puts one pydantic error in plain words, with
the nearest valid key for an unknown one.
"""

from __future__ import annotations

import difflib
import re
from pathlib import Path

import yaml

from shoslif_sim.io import short

MAX_BYTES = 4 * 2**20  # a configuration or world file is small; anything larger is refused
MAX_NODES = 100_000  # scalars, lists and mappings once aliases are expanded (a file's own: ~1,000)


class YamlFileError(ValueError):
    """A file that cannot be read as the YAML it should be: ``where`` (file and line),
    ``field`` and what was expected."""

    def __init__(self, source: str, field: str, message: str, line: int | None = None):
        self.source, self.field, self.line = source, field, line
        where = f"{source}:{line}" if line else source
        message = " ".join(str(message).split())  # one line, whatever the input held
        super().__init__(f"{where}: {field}: {message}")


def read_yaml(path: str | Path, error: type[YamlFileError] = YamlFileError):
    """(data, node) of a YAML file; an unreadable, oversized or malformed file is an
    ``error`` naming the file (and the line, for a syntax or decoding error). The file is
    read at most ``MAX_BYTES`` (a device such as /dev/zero too), and aliases may expand it to
    at most ``MAX_NODES`` nodes (no alias bomb, no recursive alias)."""
    path = Path(path)
    source = str(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_BYTES + 1)
    except OSError as exc:
        raise error(source, "(file)", f"cannot read it: {exc.strerror or exc}") from None
    if len(raw) > MAX_BYTES:
        raise error(source, "(file)", f"larger than {MAX_BYTES // 2**20} MiB; not a config")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        why = f"not UTF-8 text ({exc.reason} at byte {exc.start})"
        raise error(source, "(file)", why, line) from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        _check_expansion(node, source, error)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = str(getattr(exc, "problem", exc))
        problem = problem if len(problem) <= 120 else problem[:117] + "..."
        raise error(source, "(syntax)", f"not valid YAML: {problem}", line) from None
    return data, node


def _check_expansion(root: yaml.Node | None, source: str, error) -> None:
    """Refuse a node graph whose aliases expand it past ``MAX_NODES`` nodes, or loop."""
    if root is None:
        return
    sizes: dict[int, int] = {}
    open_: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:  # depth-first, iterative: no recursion limit to hit
        node, done = stack.pop()
        key = id(node)
        if done:
            open_.discard(key)
            kids = _children(node)
            sizes[key] = 1 + sum(sizes[id(k)] for k in kids)
            if sizes[key] > MAX_NODES:
                line = node.start_mark.line + 1
                raise error(source, "(aliases)", f"expand to more than {MAX_NODES} nodes", line)
            continue
        if key in sizes:
            continue
        if key in open_:
            raise error(source, "(aliases)", "an alias refers to itself", node.start_mark.line + 1)
        open_.add(key)
        stack.append((node, True))
        stack.extend((k, False) for k in _children(node) if id(k) not in sizes)


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def loc_to_field(loc: tuple) -> str:
    """A pydantic location as dotted keys and indices: ``route.segments[3].junction``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif re.fullmatch(r"[A-Za-z_][\w-]{0,63}", str(part)):
            out += ("." if out else "") + str(part)
        else:  # a key of the file's own making: quoted and cut short, on one line
            out += f"[{short(str(part), 40)}]"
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


def explain(err: dict, fields: list[str], key: str | None = None) -> str:
    """One pydantic error in plain words, with 'did you mean' (among ``fields``) for an
    unknown key (``key``, the last part of the location unless given); the offending value
    is shown cut short."""
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        key = key if key is not None else str(err["loc"][-1])
        close = difflib.get_close_matches(key, fields, n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        return f"unknown key {short(key, 60)}{hint}"
    if kind == "missing":
        return "required field is missing"
    if kind in ("literal_error", "enum"):
        return (
            f"expected {err.get('ctx', {}).get('expected', 'one of the allowed values')}; "
            f"got {short(err.get('input'), 120)}"
        )
    msg = err.get("msg", "invalid value").removeprefix("Value error, ")
    if kind in ("value_error", "assertion_error", "segment_kind"):
        return msg
    return f"{msg}; got {short(err.get('input'), 120)}"
