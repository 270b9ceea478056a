"""Line numbers of YAML field paths, so validation errors can name ``FILE:LINE: field.path``.

``line_of(node, loc)`` walks a composed YAML node graph (``yaml.compose``) along a pydantic-style ``loc``
(a tuple of mapping keys and sequence indices) and returns the 1-based line of the deepest node it reaches:
for a missing field that is the line of its parent, for a bad value the line of its key. Merge keys
(``<<: *anchor``) are followed, so a field inherited from an anchor points at the anchor's line.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import yaml


def compose(text: str) -> yaml.Node | None:
    """The node graph of ``text`` (``None`` for an empty document or YAML that does not parse)."""
    try:
        return yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return None


def _lookup(node: yaml.MappingNode, key: str) -> tuple[yaml.Node, int] | None:
    """The value node and key line of ``key`` in a mapping, following ``<<`` merge keys (last key wins)."""
    found = None
    merges: list[yaml.Node] = []
    for k, v in node.value:
        if k.value == "<<":
            merges.extend(v.value if isinstance(v, yaml.SequenceNode) else [v])
        elif str(k.value) == key:
            found = (v, k.start_mark.line + 1)
    if found is None:
        for m in merges:
            if isinstance(m, yaml.MappingNode):
                found = _lookup(m, key)
                if found is not None:
                    break
    return found


def line_of(node: yaml.Node | str | None, loc: Sequence[str | int]) -> int | None:
    """Best-effort 1-based line of the field at ``loc``; ``None`` when not even the first part is found.

    ``node`` may be a composed node or the YAML text. Parts that match nothing at their level (e.g. pydantic's
    union-member tags) are skipped rather than ending the walk.
    """
    if isinstance(node, str):
        node = compose(node)
    if node is None:
        return None
    line = None
    for part in loc:
        if isinstance(node, yaml.MappingNode):
            hit = _lookup(node, str(part))
            if hit is None:
                continue
            node, line = hit
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int):
            if not 0 <= part < len(node.value):
                break
            node = node.value[part]
            line = node.start_mark.line + 1
        elif isinstance(part, int):
            break
    return line


def format_loc(loc: Sequence[str | int], skip: Sequence[str] = ()) -> str:
    """``("conditions", 2, "force_N")`` -> ``conditions[2].force_N``; pydantic's internal tags are dropped."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
            continue
        if part in skip or "[" in part or "(" in part:
            continue
        if not part.isprintable():  # a key with a newline or control character stays on one visible line
            part = ascii(part)
        out += f".{part}" if out else part
    return out or "(top level)"


#: size limits of the files the platform reads (bytes; docs/bad-inputs.md, "Size limits")
MAX_BYTES: dict[str, int] = {
    "protocol": 1 << 20,
    "answers file": 1 << 20,
    "constraints file": 1 << 20,
    "rule file": 1 << 20,
    "scenario": 1 << 20,
    "ratings": 64 << 20,
    "JSON": 64 << 20,
}
DEFAULT_MAX_BYTES = 1 << 20
#: nodes a YAML document may expand to through its aliases (a protocol has ~300; "billion laughs" has 10^9)
MAX_NODES = 100_000
_YAML12_INT = re.compile(r"[-+]?[0-9]+")
_YAML12_FLOAT = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?")


def read_bounded(path: object, what: str = "file", max_bytes: int | None = None) -> bytes:
    """The bytes of ``path``, at most ``max_bytes`` (default :data:`MAX_BYTES` of ``what``): a larger file (or an
    endless one such as ``/dev/zero``) is a one-line UserError, read no further than the limit."""
    from pathlib import Path

    from experiment.errors import UserError

    limit = max_bytes if max_bytes is not None else MAX_BYTES.get(what, DEFAULT_MAX_BYTES)
    p = Path(str(path))
    try:
        with open(p, "rb") as fh:
            data = fh.read(limit + 1)
    except OSError as exc:
        raise UserError(f"{p}: cannot read {what} ({exc.strerror or exc})") from None
    if len(data) > limit:
        raise UserError(f"{p}: {what} larger than {limit // 1024} KiB (the limit); refused")
    return data


def check_document(text: str, path: object, what: str = "file") -> None:
    """Refuse (UserError ``FILE:LINE``) a YAML document whose aliases expand to more than :data:`MAX_NODES` nodes,
    that refers to itself, or that repeats a key in one mapping (naming both lines; PyYAML lets the last win)."""
    from experiment.errors import UserError

    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return  # the parse reports it with its line
    if root is None:
        return
    sizes: dict[int, int] = {}
    busy: set[int] = set()

    def size(node: yaml.Node) -> int:
        k = id(node)
        if k in sizes:
            return sizes[k]
        if k in busy:
            raise UserError(f"{path}:{node.start_mark.line + 1}: {what}: a recursive alias (refers to itself)")
        busy.add(k)
        n = 1
        if isinstance(node, yaml.MappingNode):
            seen: dict[str, int] = {}
            for key, val in node.value:
                if isinstance(key, yaml.ScalarNode) and key.value != "<<" and key.tag != "tag:yaml.org,2002:merge":
                    line = key.start_mark.line + 1
                    if key.value in seen:
                        raise UserError(
                            f"{path}:{line}: {key.value}: duplicate key (first on line {seen[key.value]}); give it once"
                        )
                    seen[key.value] = line
                n += size(key) + size(val)
                if n > MAX_NODES:
                    break
        elif isinstance(node, yaml.SequenceNode):
            for item in node.value:
                n += size(item)
                if n > MAX_NODES:
                    break
        busy.discard(k)
        if n > MAX_NODES:
            raise UserError(
                f"{path}:{node.start_mark.line + 1}: {what}: aliases expand to more than {MAX_NODES} nodes; refused"
            )
        sizes[k] = n
        return n

    size(root)


def yaml12_scalar(raw: str) -> object:
    """A command-line value as YAML 1.2 reads it: numbers such as ``1e+6`` or ``1e6`` (strings in PyYAML's YAML
    1.1) are numbers; everything else as ``yaml.safe_load``."""
    t = raw.strip()
    if _YAML12_INT.fullmatch(t):
        return int(t)
    if _YAML12_FLOAT.fullmatch(t):
        return float(t)
    return yaml.safe_load(raw)


def parse_yaml(text: str, path: object, what: str = "file") -> object:
    """``yaml.safe_load`` of ``text`` read from ``path``; a syntax error is a UserError ``FILE:LINE: invalid YAML``.

    The one place the platform parses YAML (safe loader only: no tag can construct Python objects), after
    :func:`check_document` (alias expansion bounded, duplicate keys refused)."""
    from experiment.errors import UserError

    check_document(text, path, what)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or "syntax error"
        raise UserError(f"{path}:{mark.line + 1 if mark else 1}: invalid YAML in {what}: {problem}") from None


def read_yaml(path: object, what: str = "file", mapping: bool = True) -> tuple[str, object]:
    """Read (at most :data:`MAX_BYTES` of ``what``) and parse a YAML (or JSON) file: returns ``(text, document)``;
    unreadable or oversized files, syntax errors and (with ``mapping``) a top level that is not a mapping are
    UserErrors naming the file."""
    from pathlib import Path

    from experiment.errors import UserError

    p = Path(str(path))
    try:
        text = read_bounded(p, what).decode("utf-8")
    except UnicodeDecodeError:
        raise UserError(f"{p}:1: {what} is not UTF-8 text") from None
    doc = parse_yaml(text, p, what)
    if mapping and not isinstance(doc, dict):
        raise UserError(f"{p}:1: (top level): {what} must be a mapping, got {type(doc).__name__}")
    return text, doc
