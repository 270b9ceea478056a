"""Line numbers of YAML field paths, so validation errors can name ``FILE:LINE: field.path``.

``line_of(node, loc)`` walks a composed YAML node graph (``yaml.compose``) along a pydantic-style ``loc``
(a tuple of mapping keys and sequence indices) and returns the 1-based line of the deepest node it reaches:
for a missing field that is the line of its parent, for a bad value the line of its key. Merge keys
(``<<: *anchor``) are followed, so a field inherited from an anchor points at the anchor's line.
"""

from __future__ import annotations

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


def parse_yaml(text: str, path: object, what: str = "file") -> object:
    """``yaml.safe_load`` of ``text`` read from ``path``; a syntax error is a UserError ``FILE:LINE: invalid YAML``.

    The one place the platform parses YAML (safe loader only: no tag can construct Python objects)."""
    from experiment.errors import UserError

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or "syntax error"
        raise UserError(f"{path}:{mark.line + 1 if mark else 1}: invalid YAML in {what}: {problem}") from None


def read_yaml(path: object, what: str = "file", mapping: bool = True) -> tuple[str, object]:
    """Read and parse a YAML (or JSON) file: returns ``(text, document)``; unreadable files, syntax errors and
    (with ``mapping``) a top level that is not a mapping are UserErrors naming the file."""
    from pathlib import Path

    from experiment.errors import UserError

    p = Path(str(path))
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise UserError(f"{p}:1: {what} is not UTF-8 text") from None
    except OSError as exc:
        raise UserError(f"{p}: cannot read {what} ({exc.strerror})") from None
    doc = parse_yaml(text, p, what)
    if mapping and not isinstance(doc, dict):
        raise UserError(f"{p}:1: (top level): {what} must be a mapping, got {type(doc).__name__}")
    return text, doc
