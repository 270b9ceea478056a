"""Load a protocol: ``yaml.safe_load``, pydantic validation, then the cross-file checks.

Every problem is a :class:`~experiment.errors.UserError` ``FILE:LINE: field.path: message`` (the line found by
:func:`experiment.protocol.yamlpos.line_of`); when several fields are wrong, the one on the earliest line is
reported and the count of the others is appended. Cross-file checks: every questionnaire id exists in
``questionnaires/`` and loads; ``stop_on`` names a real item and valid values of an instrument that is
administered; ``constraints_file`` (relative to the protocol file) is a valid ``phri-constraints/1`` file;
``controller`` passes the generic sanity rules below and, once ``experiment.control.chain`` exists,
``ChainConfig.from_dict``.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import yaml
from pydantic import TypeAdapter, ValidationError

from experiment.errors import UserError
from experiment.protocol.constraints import load_constraints
from experiment.protocol.instruments import load_instrument
from experiment.protocol.schema import (
    DEVICE_MAX_FORCE_N,
    EXPERIMENT_TASK,
    SCHEMA,
    TASKS,
    ConstraintsFile,
    Protocol,
    PulsesProtocol,
    TargetsProtocol,
    controller_range_problems,
)
from experiment.protocol.yamlpos import compose, format_loc, line_of

_NUMBER_LIKE = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")
_ADAPTER: TypeAdapter = TypeAdapter(Protocol)

Loc = tuple[str | int, ...]

# generic controller sanity rules: wherever these keys appear (at any nesting level of `controller`)
_HORIZONS = ("N", "Nc", "Nm", "horizon", "control_horizon")
_PAIRS = (("u_min", "u_max"), ("du_min", "du_max"), ("y_min", "y_max"), ("v_min", "v_max"), ("a_min", "a_max"))
_POSITIVE = ("M", "dt", "dt_s", "mpc_rate_hz", "rate_hz", "kp", "mass_kg", "M_kg")
_NONNEG = ("lambda", "lam", "D", "K", "kd")


def _controller_problems(d: Mapping[str, Any], loc: Loc = ("controller",)) -> Iterator[tuple[Loc, str]]:
    """Impossible controller values: horizons <= 0, Nc > N, Nm > N, min > max pairs, negative weights, rates."""

    def num(key: str) -> float | None:
        v = d.get(key)
        if isinstance(v, bool) or not isinstance(v, int | float):
            return None
        return float(v)

    for key, val in d.items():
        if not isinstance(key, str):
            yield loc, f"keys must be strings, got {key!r}"
        elif isinstance(val, Mapping):
            yield from _controller_problems(val, (*loc, key))
        elif isinstance(val, float) and not math.isfinite(val):
            yield (*loc, key), "must be finite"
        elif isinstance(val, str) and _NUMBER_LIKE.fullmatch(val.strip()):
            yield (*loc, key), f"{val!r} is read as a string by YAML 1.1; write e.g. 1.0e+4 or 10000.0"
    for key in _HORIZONS:
        if key in d and (isinstance(d[key], bool) or not isinstance(d[key], int) or d[key] <= 0):
            yield (*loc, key), f"horizon must be an integer > 0, got {d[key]!r}"
    n, nc, nm = num("N"), num("Nc"), num("Nm")
    if n is not None and n > 0 and nc is not None and nc > n:
        yield (*loc, "Nc"), f"control horizon Nc ({nc:g}) must be <= prediction horizon N ({n:g})"
    if n is not None and n > 0 and nm is not None and nm > n:
        yield (*loc, "Nm"), f"minimum cost horizon Nm ({nm:g}) must be <= prediction horizon N ({n:g})"
    for lo, hi in _PAIRS:
        a, b = num(lo), num(hi)
        if a is not None and b is not None and a >= b:
            yield (*loc, lo), f"{lo} ({a:g}) must be < {hi} ({b:g})"
    for key in _POSITIVE:
        v = num(key)
        if key in d and (v is None or v <= 0):
            yield (*loc, key), f"must be a number > 0, got {d[key]!r}"
    for key in _NONNEG:
        v = num(key)
        if key in d and (v is None or v < 0):
            yield (*loc, key), f"must be a number >= 0, got {d[key]!r}"


def _chain_check(controller: dict[str, Any]) -> str | None:
    """Hand the controller dict to ``ChainConfig.from_dict`` when that module exists; its complaint or None."""
    try:
        from experiment.control.chain import ChainConfig  # type: ignore[import-not-found]
    except ImportError:
        return None
    try:
        ChainConfig.from_dict(controller)
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        return str(exc) or type(exc).__name__
    return None


def load_constraints_file(path: Path) -> tuple[ConstraintsFile, str]:
    """Read and validate a ``phri-constraints/1`` file (JSON or YAML) with the contract's reader
    (:func:`experiment.protocol.constraints.load_constraints`); returns it and its sha256."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise UserError(f"{path}: cannot read constraints file ({exc.strerror})") from exc
    sha = hashlib.sha256(text.encode("utf-8")).hexdigest()
    doc = load_constraints(path)  # raises UserError naming file, line and field
    keys = ("format", "force_N", "velocity_mps", "acceleration_mps2", "provenance", "rule", "per_condition")
    return ConstraintsFile.model_validate({k: doc[k] for k in keys if k in doc}), sha


def _as_user_error(path: Path, text: str, exc: ValidationError, strip_tag: bool = False) -> UserError:
    node = compose(text)
    found: list[tuple[int, str]] = []
    for err in exc.errors():
        loc = tuple(err["loc"])
        if strip_tag and loc and loc[0] in TASKS:
            loc = loc[1:]
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown key (not in the schema)"
        elif err["type"] in ("less_than_equal", "less_than") and loc and isinstance(loc[-1], str):
            msg += _unit_note(loc[-1])
        found.append((line_of(node, loc) or 1, -len(loc), f"{format_loc(loc)}: {msg}"))
    found.sort(key=lambda x: (x[0], x[1]))  # earliest line; on a line, the deepest field (most specific)
    line, _, msg = found[0]
    more = f" (and {len(found) - 1} more problem{'s' if len(found) > 2 else ''})" if len(found) > 1 else ""
    return UserError(f"{path}:{line}: {msg}{more}")


def _unit_note(field: str) -> str:
    """The unit (and, for forces, the device maximum) a range error about ``field`` is in (docs/protocols.md)."""
    for suffix, unit in (("_N", " N (the device maximum is 300 N)"), ("_s", " s"), ("_m", " m"), ("_mps", " m/s")):
        if field.endswith(suffix):
            return unit
    return {"acceleration_mps2": " m/s^2"}.get(field, "")


def _raise_at(path: Path, text: str, loc: Loc, msg: str) -> None:
    raise UserError(f"{path}:{line_of(text, loc) or 1}: {format_loc(loc)}: {msg}")


def parse_protocol(text: str, path: Path | str = "<protocol>") -> PulsesProtocol | TargetsProtocol:
    """Validate protocol ``text`` (as read from ``path``, used for messages and relative paths)."""
    path = Path(path)
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise UserError(f"{path}:{mark.line + 1 if mark else 1}: invalid YAML: {problem}") from exc
    if not isinstance(raw, dict):
        raise UserError(f"{path}:1: (top level): a protocol must be a mapping, got {type(raw).__name__}")
    if raw.get("schema") != SCHEMA:
        _raise_at(path, text, ("schema",), f"must be {SCHEMA!r}, got {raw.get('schema')!r}")
    if not isinstance(raw.get("task"), str) or raw["task"] not in TASKS:
        _raise_at(path, text, ("task",), f"must be one of {sorted(TASKS)}, got {raw.get('task')!r}")
    exp = raw.get("experiment")
    want = EXPERIMENT_TASK.get(exp) if isinstance(exp, str) else None  # a non-string is refused by the schema
    if want is not None and raw["task"] != want:
        _raise_at(path, text, ("task",), f"experiment {raw['experiment']} is task {want!r}, not {raw['task']!r}")
    try:
        proto = _ADAPTER.validate_python(raw)
    except ValidationError as exc:
        raise _as_user_error(path, text, exc, strip_tag=True) from exc
    proto._path, proto._text = str(path), text

    _check_cross_fields(proto, path, text)
    problems = list(_controller_problems(proto.controller)) or list(controller_range_problems(proto.controller))
    if problems:
        (loc, msg), *rest = problems
        more = f" (and {len(rest)} more)" if rest else ""
        _raise_at(path, text, loc, msg + more)
    chain_msg = _chain_check(proto.controller)
    if chain_msg is not None:
        _raise_at(path, text, ("controller",), f"rejected by ChainConfig.from_dict: {chain_msg}")

    _check_questionnaires(proto, path, text)
    _resolve_constraints(proto, path, text)
    _check_resolved_forces(proto, path, text)
    return proto


def _check_resolved_forces(proto: PulsesProtocol | TargetsProtocol, path: Path, text: str) -> None:
    """Exp 2: ``force_scale`` x the identified force must stay within the device maximum (docs/protocols.md)."""
    if not isinstance(proto, TargetsProtocol) or proto.resolved_constraints is None:
        return
    for i, c in enumerate(proto.conditions):
        f = proto.peak_force_N(c.id)
        if f > DEVICE_MAX_FORCE_N:
            _raise_at(
                path,
                text,
                ("conditions", i, "force_scale"),
                f"{c.force_scale:g} x {proto.resolved_constraints.force_N:g} N = {f:g} N exceeds the device maximum "
                f"{DEVICE_MAX_FORCE_N:g} N",
            )


def load_protocol(path: Path | str) -> PulsesProtocol | TargetsProtocol:
    """Load and validate the protocol file at ``path``; raises UserError ``FILE:LINE: field: message``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(f"{path}: not UTF-8 text") from exc
    except OSError as exc:
        raise UserError(f"{path}: cannot read protocol ({exc.strerror})") from exc
    return parse_protocol(text, path)


def _check_cross_fields(proto: PulsesProtocol | TargetsProtocol, path: Path, text: str) -> None:
    """Checks that span several fields, each reported at the field that has to change."""
    if proto.constraints is not None and proto.constraints_file is not None:
        _raise_at(path, text, ("constraints_file",), "give either constraints (inline) or constraints_file, not both")
    if isinstance(proto, TargetsProtocol) and proto.constraints is None and proto.constraints_file is None:
        _raise_at(
            path,
            text,
            ("task",),
            "task targets needs constraints {force_N, velocity_mps, acceleration_mps2} or constraints_file",
        )
    ids: list[str] = []
    for i, c in enumerate(proto.conditions):
        if c.id in ids:
            _raise_at(
                path, text, ("conditions", i, "id"), f"condition id {c.id!r} repeats conditions[{ids.index(c.id)}]"
            )
        ids.append(c.id)
    seq = proto.order.sequence
    if seq is not None and sorted(seq) != sorted(ids):
        _raise_at(path, text, ("order", "sequence"), f"{seq} is not a permutation of the condition ids {ids}")


def _check_questionnaires(proto: PulsesProtocol | TargetsProtocol, path: Path, text: str) -> None:
    def check(ids: list[str], loc: Loc) -> None:
        for i, qid in enumerate(ids):
            try:
                load_instrument(qid)
            except UserError as exc:
                _raise_at(path, text, (*loc, i), f"questionnaire {qid!r}: {exc}")

    check(proto.procedure.questionnaires, ("procedure", "questionnaires"))
    for ci, c in enumerate(proto.conditions):
        if c.questionnaires is not None:
            check(c.questionnaires, ("conditions", ci, "questionnaires"))
    used = proto.all_questionnaires()
    for ri, rule in enumerate(proto.stop_on):
        loc: Loc = ("stop_on", ri)
        if rule.instrument not in used:
            _raise_at(path, text, (*loc, "instrument"), f"{rule.instrument!r} is not administered in any condition")
        inst = load_instrument(rule.instrument)
        if rule.item not in {it.id for it in inst.items}:
            _raise_at(path, text, (*loc, "item"), f"{rule.instrument} has no item {rule.item!r}")
        for vi, v in enumerate(rule.values):
            if not inst.valid(v):
                _raise_at(path, text, (*loc, "values", vi), f"{v:g} is not a valid answer of {rule.instrument}")


def _resolve_constraints(proto: PulsesProtocol | TargetsProtocol, path: Path, text: str) -> None:
    if proto.constraints_file is None:
        return
    cpath = (path.parent / proto.constraints_file).resolve()
    if not cpath.is_file():
        _raise_at(path, text, ("constraints_file",), f"{cpath}: no such constraints file (run `phri identify`)")
    try:
        cons, sha = load_constraints_file(cpath)
    except UserError as exc:
        _raise_at(path, text, ("constraints_file",), str(exc))
    proto._resolved = cons
    prov = cons.provenance if isinstance(cons.provenance, dict) else {"note": cons.provenance}
    proto._constraints_source = {"file": str(cpath), "sha256": sha, "provenance": prov}
