"""The replay of a recorded session through a (changed) controller; the CLI is :mod:`experiment.protocol.cmd_replay`.

Re-drives the recorded measured human force (trace columns ``fx, fy``) through the (changed) controller and the
simulated handle, using the ``replay`` device (experiment.devices.replay), the same control chain, supervisor and
recorder as a run, in virtual time, for exactly as many ticks as were recorded. The controller mapping, the
condition's MPC limits and the task (Exp 1 pulses replace u_safe) come from the trace's column dictionary, which
``phri run`` / ``phri pilot`` fill. ``--set`` changes them: ``controller.<path>=VALUE`` (e.g.
``controller.mpc.lam=0.7``; ``controller.lambda`` is an alias of ``controller.mpc.lam``) or ``limits.<name>=VALUE``
(``force_N``, ``velocity_mps``, ``acceleration_mps2``); VALUE is read as YAML. ``--grid KEY=V1,V2,...``
(repeatable) sweeps instead: one replay per combination, as Dask tasks (``--jobs``, ``--scheduler``), written by
:mod:`experiment.protocol.replay_grid` (``grid.csv``: one row per grid point).

Writes, into ``--out`` (never replacing a file): the replayed trace per condition (same format, same name as the
recording) and ``comparison.csv`` / ``comparison.json`` (per condition and metric: recorded, replayed, difference:
peak interaction force, peak command, peak MPC force, time at the force and velocity bounds, RMS and peak position
error, hits and misses), and prints the comparison.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import yaml

from experiment.errors import UserError
from experiment.tasks.base import Task

METRICS = (
    "peak_force_N",
    "peak_command_N",
    "peak_mpc_force_N",
    "time_at_force_bound_s",
    "time_at_velocity_bound_s",
    "rms_error_m",
    "peak_disturbance_m",
    "hits",
    "misses",
)
ALIASES = {("controller", "lambda"): ("controller", "mpc", "lam"), ("controller", "lam"): ("controller", "mpc", "lam")}
LIMIT_KEYS = ("force_N", "velocity_mps", "acceleration_mps2", "position_m")


def parse_sets(items: list[str]) -> list[tuple[tuple[str, ...], Any]]:
    """``KEY=VALUE`` strings -> (key path, YAML value); UserError naming the bad one."""
    out = []
    for item in items:
        key, sep, raw = item.partition("=")
        path = tuple(k.strip() for k in key.split("."))
        if not sep or not all(path) or len(path) < 2:
            raise UserError(f"--set {item}: expected KEY=VALUE with KEY controller.<path> or limits.<name>")
        path = ALIASES.get(path, path)
        if path[0] not in ("controller", "limits"):
            raise UserError(f"--set {item}: {path[0]}: only controller.* and limits.* can be changed")
        if path[0] == "limits" and (len(path) != 2 or path[1] not in LIMIT_KEYS):
            raise UserError(f"--set {item}: limits: one of {', '.join('limits.' + k for k in LIMIT_KEYS)}")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise UserError(f"--set {item}: value {raw!r} is not valid YAML") from None
        if path[0] == "limits" and (isinstance(value, bool) or not isinstance(value, int | float) or value <= 0):
            raise UserError(f"--set {item}: a limit must be a number > 0")
        out.append((path, value))
    return out


def apply_sets(controller: dict[str, Any], limits: dict[str, Any], sets: list[tuple[tuple[str, ...], Any]]) -> None:
    """Apply parsed ``--set`` changes in place."""
    for path, value in sets:
        if path[0] == "limits":
            limits[path[1]] = float(value)
            continue
        d = controller
        for k in path[1:-1]:
            nxt = d.get(k)
            if not isinstance(nxt, dict):
                nxt = {}
                d[k] = nxt
            d = nxt
        d[path[-1]] = value


def check_ranges(controller: dict[str, Any], limits: dict[str, Any], set_text: list[str]) -> None:
    """The protocol's plausibility ranges (experiment.protocol.schema), applied to the changed controller and
    limits exactly as ``phri check`` applies them to a protocol; UserError naming the first field outside."""
    from experiment.protocol.schema import DEVICE_MAX_FORCE_N, Constraints, controller_range_problems
    from experiment.protocol.yamlpos import format_loc

    for loc, msg in controller_range_problems(controller):
        raise UserError(f"--set {' '.join(set_text) or '(none)'}: controller rejected: {format_loc(loc)}: {msg}")
    fields = Constraints.model_fields
    for key, v in limits.items():
        if v is None:
            continue
        bound = {"force_N": DEVICE_MAX_FORCE_N, "position_m": 0.15}.get(key)
        if key in fields:
            meta = [m for m in fields[key].metadata if hasattr(m, "le")]
            bound = meta[0].le if meta else bound
        if bound is not None and not (math.isfinite(float(v)) and 0 < float(v) <= bound):
            where = f"--set {' '.join(set_text) or '(none)'}"
            raise UserError(f"{where}: limits rejected: limits.{key}: {v!r} is outside (0, {bound:g}]")


def find_traces(source: Path) -> list[Path]:
    """Trace stems to replay: one trace, or every completed condition of a session folder (run order)."""
    if source.is_dir():
        sj = source / "session.json"
        if not sj.is_file():
            raise UserError(f"{source}: not a session folder (no session.json) and not a trace")
        try:
            meta = json.loads(sj.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise UserError(f"{sj}: cannot read ({exc})") from None
        stems = []
        conds = sorted(meta.get("conditions", []), key=lambda c: c.get("index", 0))
        for c in conds:
            k = c.get("completed_attempt")
            if k:
                stems.append(source / c["attempts"][k - 1]["stem"])
        if not stems:
            raise UserError(f"{sj}: conditions: no completed condition to replay")
        return stems
    stem = source.with_suffix("") if source.suffix in (".f64", ".json") else source
    if not stem.with_suffix(".json").is_file():
        raise UserError(f"{source}: no such trace (expected <stem>.json and <stem>.f64)")
    return [stem]


class Endless(Task):
    """Wraps a task so that it never ends the run (the replay runs exactly the recorded number of ticks)."""

    def __init__(self, task: Task) -> None:
        super().__init__()
        self.task = task

    def reset(self, t0: float) -> None:
        self.task.reset(t0)

    def step(self, t, p, v, r_out, u_override_out) -> bool:  # noqa: ANN001 - the loop's Task protocol
        return self.task.step(t, p, v, r_out, u_override_out)

    def drain_events(self) -> list:
        return self.task.drain_events()

    def publish(self, a, index) -> None:  # noqa: ANN001
        self.task.publish(a, index)


def configure(
    stem: Path, sets: list[tuple[tuple[str, ...], Any]], set_text: list[str]
) -> tuple[dict[str, Any], dict[str, Any], Any]:
    """The (changed) controller mapping, limits and a built ControlChain for the trace ``stem``."""
    from experiment.control.chain import ChainConfig, ControlChain
    from experiment.storage.timeseries import read_timeseries_meta

    meta = read_timeseries_meta(stem)
    if not isinstance(meta.get("controller"), dict) or not isinstance(meta.get("limits"), dict):
        raise UserError(
            f"{stem.with_suffix('.json')}: controller/limits: missing; replay needs a trace of phri run or pilot"
        )
    controller, limits = copy.deepcopy(meta["controller"]), dict(meta["limits"])
    apply_sets(controller, limits, sets)
    check_ranges(controller, limits, set_text)
    try:
        chain = ControlChain(ChainConfig.from_dict(controller), dt=1.0 / float(meta.get("rate_hz", 1000.0)))
        chain.set_limits(**limits)
    except (ValueError, TypeError, KeyError) as exc:
        raise UserError(f"--set {' '.join(set_text) or '(none)'}: controller rejected: {exc}") from None
    return controller, limits, chain


def replay_trace(
    stem: Path, out_stem: Path, sets: list[tuple[tuple[str, ...], Any]], set_text: list[str]
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """Replay one trace into ``out_stem``; returns (recorded summary, replayed summary, replay info)."""
    from experiment.devices import open_device
    from experiment.protocol.summary import json_safe, summarize_trace
    from experiment.rt.clock import VirtualClock
    from experiment.rt.recorder import Recorder
    from experiment.rt.rig import ConditionSpec, Rig, RigConfig
    from experiment.storage.timeseries import read_timeseries, read_timeseries_meta
    from experiment.tasks.base import make_task

    meta = read_timeseries_meta(stem)
    where = stem.with_suffix(".json")
    df = read_timeseries(stem)
    if len(df) == 0:
        raise UserError(f"{stem.with_suffix('.f64')}: no rows to replay")
    controller, limits, chain = configure(stem, sets, set_text)
    period = 1.0 / float(meta.get("rate_hz", 1000.0))
    dev = open_device("replay", trace=df, start_recorded=True)  # the handle starts where the recording started
    rig = Rig(RigConfig(device="replay", period_s=period), device=dev, chain=chain)
    task = None
    if meta.get("task") and isinstance(meta.get("task_params"), dict):
        task = Endless(make_task(meta["task"], meta["task_params"], where=str(where)))
    new_meta = {
        **{k: v for k, v in meta.items() if k not in ("format", "dtype", "rate_hz", "columns")},
        "replay_of": str(stem),
        "replay_set": list(set_text),
        "controller": controller,
        "limits": limits,
    }
    rec = Recorder(out_stem, new_meta, rate_hz=1.0 / period)
    # as in a run, the controller is reset at the handle's position (the loop resets the admittance at its last
    # sample; in a session that is where the previous condition left the handle): sync reads it first
    index = int(meta.get("condition_index", -1) or -1)
    rig.start(ConditionSpec(condition=index, limits=limits, envelope_N=meta.get("envelope_N"), task=task), rec, True)
    events: list = []

    def poll() -> bool:
        if task is not None:
            events.extend(task.drain_events())
        return False

    rig.run(VirtualClock(period), max_ticks=len(df), poll=poll, poll_every=100)
    if task is not None:
        events.extend(task.drain_events())
    timing = rig.stop(0)
    dev.close()
    rec_sum = summarize_trace(df, (), meta["limits"].get("force_N"), meta["limits"].get("velocity_mps"))
    new_sum = summarize_trace(read_timeseries(out_stem), events, limits.get("force_N"), limits.get("velocity_mps"))
    info = {"ticks": timing["ticks"], "fault": timing["fault"], "fault_cause": timing["fault_cause"]}
    return json_safe(rec_sum), json_safe(new_sum), info


def session_summary(stem: Path) -> dict[str, Any]:
    """hits/misses of the recorded attempt from session.json next to the trace (if there is one)."""
    sj = stem.parent / "session.json"
    try:
        meta = json.loads(sj.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return {}
    for c in meta.get("conditions", []):
        for a in c.get("attempts", []):
            if a.get("stem") == stem.name:
                return dict(a.get("summary") or {})
    return {}
