"""The ``phri-constraints/1`` contract: the file ``phri identify`` writes and a protocol's ``constraints_file`` reads.

One module for both sides (the writer in :mod:`analysis.identify`, the reader in :mod:`experiment.protocol.loader`):
the format tag, the identification rule's keys and checks, :func:`load_constraints` (every check, a UserError
naming file, line and field) and :func:`write_constraints` (never replaces a file). Limits in SI units: force N,
velocity m/s, acceleration m/s^2.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml

from experiment.errors import UserError
from experiment.protocol.yamlpos import read_yaml

FORMAT = "phri-constraints/1"
#: the identification rule (docs/analysis.md): comfortable = at least ``min_fraction`` rated <= ``max_rating``;
#: the limits are the ``statistic`` over participants on ``axis`` of the highest comfortable condition
DEFAULT_RULE: dict[str, Any] = {"max_rating": 2, "min_fraction": 0.5, "statistic": "paper", "axis": "x"}
STATISTICS = ("paper", "mean", "median", "max")
AXES = ("x", "y", "max")


def validate_rule(rule: dict, source: str = "--rule") -> dict:
    """Complete ``rule`` with defaults and check it; UserError names ``source`` and the key."""
    if not isinstance(rule, dict):
        raise UserError(f"{source}: expected a mapping of rule keys")
    unknown = sorted(set(rule) - set(DEFAULT_RULE))
    if unknown:
        raise UserError(f"{source}: {unknown[0]}: unknown rule key (known: {', '.join(DEFAULT_RULE)})")
    out = {**DEFAULT_RULE, **rule}
    try:
        out["max_rating"] = int(out["max_rating"])
        out["min_fraction"] = float(out["min_fraction"])
    except (TypeError, ValueError):
        raise UserError(f"{source}: max_rating / min_fraction: must be numbers") from None
    if not 1 <= out["max_rating"] <= 4:
        raise UserError(f"{source}: max_rating: must be 1..4 (1 weak, 2 normal, 3 high, 4 too high)")
    if not 0.0 < out["min_fraction"] <= 1.0:
        raise UserError(f"{source}: min_fraction: must be in (0, 1]")
    if out["statistic"] not in STATISTICS:
        raise UserError(f"{source}: statistic: must be one of {', '.join(STATISTICS)}")
    if out["axis"] not in AXES:
        raise UserError(f"{source}: axis: must be one of {', '.join(AXES)}")
    return out


def check_plausible(doc: dict[str, Any], where: str) -> None:
    """The limits must pass the protocol's plausibility ranges (``experiment.protocol.schema.Constraints``: force
    within the device maximum, velocity within the supervisor's limit), exactly as a protocol's inline
    constraints do; UserError naming the field otherwise (nothing is written)."""
    from pydantic import ValidationError

    from experiment.protocol.schema import Constraints

    keys = ("force_N", "velocity_mps", "acceleration_mps2")
    try:
        Constraints.model_validate({k: doc.get(k) for k in keys})
    except ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(x) for x in err["loc"])
        msg = f"identified {doc.get(field)!r} is implausible ({err['msg']}); not written"
        raise UserError(f"{where}: {field}: {msg}") from None


def write_constraints(path: str | Path, doc: dict[str, Any]) -> Path:
    """Write the constraint file; never replaces an existing file."""
    path = Path(path)
    check_plausible(doc, str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    text = "# phri identify: Experiment 1 limits (force N, velocity m/s, acceleration m/s^2)\n" + yaml.safe_dump(
        doc, sort_keys=False, default_flow_style=None, width=120
    )
    try:
        with open(path, "x", encoding="utf-8") as fh:
            fh.write(text)
    except FileExistsError:
        raise UserError(f"{path}: already exists; refusing to overwrite (choose another --out)") from None
    return path


def load_constraints(path: str | Path) -> dict[str, Any]:
    """Read and validate a ``phri-constraints/1`` file; UserError names the file and the field."""
    path = Path(path)
    text, doc = read_yaml(path, "constraints file")
    assert isinstance(doc, dict)

    def line(key: str) -> int:
        for i, ln in enumerate(text.splitlines(), 1):
            if ln.startswith(f"{key}:"):
                return i
        return 1

    if doc.get("format") != FORMAT:
        raise UserError(f"{path}:{line('format')}: format: expected {FORMAT}, got {doc.get('format')!r}")
    required = ("force_N", "velocity_mps", "acceleration_mps2", "rule", "per_condition", "provenance")
    for key in required:
        if key not in doc:
            raise UserError(f"{path}:1: {key}: missing")
    unknown = sorted(set(doc) - {"format", "warnings", *required})  # warnings: plausibility, optional
    if unknown:
        raise UserError(f"{path}:{line(unknown[0])}: {unknown[0]}: unknown key")
    for key in ("force_N", "velocity_mps", "acceleration_mps2"):
        v = doc[key]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
            raise UserError(f"{path}:{line(key)}: {key}: must be a positive number, got {v!r}")
        doc[key] = float(v)
    if not isinstance(doc["rule"], dict):
        raise UserError(f"{path}:{line('rule')}: rule: expected a mapping")
    rule = {k: v for k, v in doc["rule"].items() if k != "chosen_condition"}
    validate_rule(rule, f"{path}:{line('rule')}: rule")
    if not isinstance(doc["per_condition"], list):
        raise UserError(f"{path}:{line('per_condition')}: per_condition: expected a list")
    prov = doc["provenance"]
    if not isinstance(prov, dict):
        raise UserError(f"{path}:{line('provenance')}: provenance: expected a mapping")
    for key in ("sessions", "software_version", "created", "pilot"):
        if key not in prov:
            raise UserError(f"{path}:{line('provenance')}: provenance.{key}: missing")
    if not isinstance(prov["sessions"], list):
        raise UserError(f"{path}:{line('provenance')}: provenance.sessions: expected a list")
    if not isinstance(prov["pilot"], bool):
        raise UserError(f"{path}:{line('provenance')}: provenance.pilot: expected true/false")
    return doc
