"""Ratings fast path: simulated ratings for thousands of participants from cached closed-loop experiences.

A full closed-loop pilot costs seconds of CPU per participant and condition; the questionnaire response model
(:mod:`experiment.humans.responses`) needs only a small summary of each condition
(:func:`experiment.humans.experience.condition_experience`: robot force, hits, misses, peak force, ...). The
fast path therefore runs the *real* loop (sim device, control chain, supervisor, recorder, task, simulated
human; :class:`experiment.protocol.runner.SessionRunner` in virtual time, exactly as ``phri pilot``) for a
modest number of participants once, caches their per-condition summaries on disk, and then draws the ratings of
any number of study participants from those summaries with the response model.

Why this is the same distribution as a full pilot: a participant's motor parameters (what the closed loop
depends on) and response-model parameters are independent draws (:mod:`experiment.humans.population`), and the
motor parameters are common to every population. A study participant is given the four (all) condition
summaries of one cached closed-loop participant (so the correlation between a participant's conditions is
kept), and answers from them with their own response parameters and their own response random stream, as in
``phri pilot``. When the study participant *is* a cached one (same id, same seed) their own summaries are used,
so the fast path reproduces ``phri pilot``'s ratings exactly (``tests/integration/test_fastpath.py`` checks
that), and for other ids the summaries are a seeded resample of the cache.

API (stable; ``phri population`` and ``phri power`` build on it):

* ``closed_loop_participant(protocol_path, overrides, seed, participant_id, data=None) -> dict``: one
  participant's closed-loop run (a plain, picklable function: a Dask task). Returns
  ``{"participant", "status", "order", "experience": {condition id: summary dict}}``. ``overrides`` are
  ``controller.<path>=VALUE`` strings as ``phri replay --set`` takes them. The session tree goes to a temporary
  folder (deleted) unless ``data`` names a pilot tree to keep.
* ``cache_key(protocol_path, overrides) -> str``: SHA-256 over the protocol text, its resolved constraints,
  the overrides, :data:`CACHE_VERSION` and the code of every module the closed loop runs (its syntax tree without
  docstrings and comments: an edited docstring keeps the cache, any change of code invalidates it).
* ``build_cache(protocol_path, overrides=(), n=CACHE_PARTICIPANTS, seed=CACHE_SEED, folder=DEFAULT_FOLDER,
  map_fn=map) -> SummaryCache``: loads ``folder/<key>-s<seed>.json`` and runs (through ``map_fn``, e.g. a Dask
  client's ``lambda f, *a: client.gather(client.map(f, *a))``) only the participants ``P01..`` it lacks, then
  writes the file atomically. ``load_cache(...)`` reads it without running anything (None when absent).
* ``simulate_ratings(cache, population, seed, participant_ids) -> pandas.DataFrame``: one row per participant x
  condition, columns ``participant, condition, position`` + one per questionnaire item (on the item's own
  orientation, NaN = missing), ``condition`` an ordered Categorical in protocol order, rows sorted by
  participant then condition -- the ``ratings`` frame of :class:`analysis.load.Study`. ``position`` is the
  condition's place in the participant's order under the protocol's order policy (``draw_order(protocol, id)``); a
  stop rule of the protocol (Exp 1 "too high") leaves the later conditions unanswered, as in a session.
  Missing answers as the population's :class:`~experiment.humans.responses.ResponseConfig` (or the protocol's
  ``simulated_participant`` block) models them.
* ``analysis.power_sim.simulate_study(cache, population, seed, participant_ids) -> analysis.load.Study``: the
  same wrapped for :func:`analysis.exp2.analyze_study` (in the analysis package: experiment never imports it).
"""

from __future__ import annotations

import ast
import hashlib
import io
import json
import os
import tempfile
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiment.errors import UserError

CACHE_VERSION = 1
CACHE_PARTICIPANTS = 16  # closed-loop participants in a default cache
CACHE_SEED = 900001  # seed of the cached closed-loop participants (distinct from the demo's pilot seeds)
DEFAULT_FOLDER = Path("out/fastpath")
FORMAT = "phri-fastpath/1"
#: The code the cached summaries depend on (relative to the package ``experiment``): its source is hashed into the
#: key so a changed loop, controller, task or human model never reuses stale summaries. Common part, then per
#: experiment.
CLOSED_LOOP_CODE = (
    "control/admittance.py",
    "control/chain.py",
    "control/estimator.py",
    "control/gpc.py",
    "control/plant.py",
    "control/position.py",
    "tasks/base.py",
    "devices/sim.py",
    "devices/base.py",
    "rt/loop.py",
    "rt/supervisor.py",
    "rt/recorder.py",
    "humans/arm.py",
    "humans/experience.py",
    "protocol/ordering.py",
    "protocol/summary.py",
)
EXPERIMENT_CODE = {"exp1": ("tasks/exp1.py", "humans/exp1.py"), "exp2": ("tasks/exp2.py", "humans/exp2.py")}
#: Participant parameters each experiment's closed loop uses (the rest only enter the response model).
MOTOR_PARAMETERS = {
    "exp1": (
        "arm_stiffness_N_per_m",
        "arm_damping_Ns_per_m",
        "reaction_delay_s",
        "correction_kp_N_per_m",
        "correction_kd_Ns_per_m",
        "strength_N",
        "force_noise_N",
        "catch_gain",
        "catch_duration_s",
    ),
    "exp2": (
        "reaction_delay_s",
        "strength_N",
        "reach_kp_N_per_m",
        "reach_kd_Ns_per_m",
        "movement_time_s",
        "effort_rate_per_s",
        "force_noise_N",
    ),
}
_PKG = Path(__file__).resolve().parents[1]


def code_fingerprint(source: str) -> bytes:
    """The code of a module's ``source`` without its docstrings and comments (``ast.dump`` of the parse tree with
    every module / class / function docstring removed): equal for sources that differ only in those."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef) and node.body:
            first = node.body[0]
            if (
                isinstance(first, ast.Expr)
                and isinstance(first.value, ast.Constant)
                and isinstance(first.value.value, str)
            ):
                node.body = node.body[1:] or [ast.Pass()]
    return ast.dump(tree, include_attributes=False).encode()


def code_hash(experiment: str) -> str:
    """SHA-256 of the code (:func:`code_fingerprint`) of :data:`CLOSED_LOOP_CODE` and the experiment's
    :data:`EXPERIMENT_CODE`, plus the experiment's motor parameters of probe participants (so a changed
    motor-parameter draw in :mod:`experiment.humans.population` invalidates the cache too)."""
    from experiment.humans.population import draw_participant

    h = hashlib.sha256()
    for rel in (*CLOSED_LOOP_CODE, *EXPERIMENT_CODE[experiment]):
        h.update(rel.encode())
        h.update(code_fingerprint((_PKG / rel).read_text(encoding="utf-8")))
    for pid in ("P01", "P02", "P03"):
        probe = draw_participant(1, pid).as_dict()
        h.update(json.dumps({k: probe[k] for k in MOTOR_PARAMETERS[experiment]}, sort_keys=True).encode())
    return h.hexdigest()


def load_with_overrides(protocol_path: str | Path, overrides: Sequence[str] = ()) -> Any:
    """Load the protocol and apply ``controller.<path>=VALUE`` overrides (``phri replay --set`` syntax) to its
    controller mapping; UserError for a bad override or a controller the chain rejects."""
    from experiment.control.chain import ChainConfig
    from experiment.protocol.loader import load_protocol
    from experiment.protocol.replay import apply_sets, parse_sets

    proto = load_protocol(protocol_path)
    sets = parse_sets(list(overrides))
    if any(path[0] != "controller" for path, _ in sets):
        raise UserError(f"{protocol_path}: overrides: only controller.<path>=VALUE can be set")
    if sets:
        apply_sets(proto.controller, {}, sets)
        try:
            for c in proto.conditions:
                ChainConfig.from_dict(_chain(proto, c.id))
        except (TypeError, ValueError) as exc:
            raise UserError(f"{protocol_path}: overrides: {exc}") from None
    return proto


def _chain(proto: Any, cid: str) -> dict[str, Any]:
    from experiment.protocol.runner import chain_config

    return chain_config(proto, cid)


def cache_key(protocol_path: str | Path, overrides: Sequence[str] = ()) -> str:
    """The cache key of a protocol + controller overrides (hex SHA-256; see the module docstring)."""
    proto = load_with_overrides(protocol_path, overrides)
    cons = proto.resolved_constraints
    doc = {
        "version": CACHE_VERSION,
        "protocol_sha256": proto.sha256,
        "constraints": None if cons is None else cons.model_dump(),
        "controller": {c.id: _chain(proto, c.id) for c in proto.conditions},
        "overrides": list(overrides),
        "code": code_hash(proto.experiment),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def closed_loop_participant(
    protocol_path: str | Path,
    overrides: Sequence[str],
    seed: int,
    participant_id: str,
    data: str | Path | None = None,
) -> dict[str, Any]:
    """Run one simulated participant's whole session in virtual time, as ``phri pilot`` does; return what the
    response model needs (see the module docstring). Picklable inputs and output: usable as a Dask task."""
    from experiment.humans.participant import simulated
    from experiment.protocol.console import Console
    from experiment.protocol.executors import VirtualExecutor, device_settings
    from experiment.protocol.ordering import draw
    from experiment.protocol.runner import SessionRunner, chain_config
    from experiment.protocol.signals import Signals
    from experiment.storage.session import StudyTree

    proto = load_with_overrides(protocol_path, overrides)
    with tempfile.TemporaryDirectory(prefix="phri-fastpath-") as tmp:
        tree = StudyTree(Path(data) if data is not None else Path(tmp) / "pilot", pilot=True)
        draws = draw(proto, participant_id)
        dev = device_settings(proto, "sim", draws.conditions[0])
        ex = VirtualExecutor(dev["device_kw"], chain_config(proto, draws.order[0]), None)
        runner = SessionRunner(
            proto,
            tree,
            participant_id,
            ex,
            Console(out=io.StringIO(), interactive=False),
            Signals(),
            sim=simulated(proto, seed, participant_id),
            virtual=True,
            extra={"device": {"backend": "sim", **dev}, "pilot_seed": seed, "fastpath_overrides": list(overrides)},
        )
        try:
            status, _reason = runner.run()
        finally:
            ex.close()
    return {
        "participant": participant_id,
        "status": status,
        "order": list(draws.order),
        "experience": {cid: _plain(e) for cid, e in runner.experiences.items()},
    }


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    """JSON-safe copy of a summary (numpy scalars -> Python, NaN kept as None)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, float) and v != v:
            v = None
        if isinstance(v, int | float | str | bool) or v is None:
            out[k] = v
    return out


@dataclass
class SummaryCache:
    """Cached closed-loop summaries of one protocol + overrides: ``rows`` by participant id (insertion order)."""

    key: str
    protocol_path: str
    overrides: list[str]
    seed: int
    rows: dict[str, dict[str, Any]] = field(default_factory=dict)
    experiment: str = ""

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "key": self.key,
            "protocol": self.protocol_path,
            "overrides": self.overrides,
            "seed": self.seed,
            "experiment": self.experiment,
            "participants": list(self.rows.values()),
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> SummaryCache:
        if doc.get("format") != FORMAT:
            raise ValueError(f"format: expected {FORMAT}, got {doc.get('format')!r}")
        rows = {r["participant"]: r for r in doc["participants"]}
        return cls(doc["key"], doc["protocol"], list(doc["overrides"]), int(doc["seed"]), rows, doc["experiment"])

    @property
    def usable(self) -> list[dict[str, Any]]:
        """Rows of participants whose session completed every condition it ran (faulted ones are left out)."""
        return [r for r in self.rows.values() if r["status"] == "completed" and r["experience"]]


def cache_path(folder: str | Path, key: str, seed: int) -> Path:
    return Path(folder) / f"{key}-s{seed}.json"


def load_cache(
    protocol_path: str | Path,
    overrides: Sequence[str] = (),
    seed: int = CACHE_SEED,
    folder: str | Path = DEFAULT_FOLDER,
) -> SummaryCache | None:
    """The cache file of this protocol + overrides + seed in ``folder``, or None when there is none."""
    key = cache_key(protocol_path, overrides)
    path = cache_path(folder, key, seed)
    if not path.exists():
        return None
    try:
        cache = SummaryCache.from_json(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UserError(f"{path}: unreadable fast-path cache ({exc}); delete it to rebuild") from None
    if cache.key != key:
        raise UserError(f"{path}: key: {cache.key} does not match the file name; delete it to rebuild")
    cache.protocol_path = str(protocol_path)
    return cache


def build_cache(
    protocol_path: str | Path,
    overrides: Sequence[str] = (),
    n: int = CACHE_PARTICIPANTS,
    seed: int = CACHE_SEED,
    folder: str | Path = DEFAULT_FOLDER,
    map_fn: Callable[..., Iterable[dict[str, Any]]] = map,
    progress: Callable[[str], None] | None = None,
) -> SummaryCache:
    """Load the cache and complete it to the participants ``P01..`` (``n`` of them) with closed-loop runs through
    ``map_fn(closed_loop_participant, paths, overrides, seeds, ids)``; write it back atomically.

    Returns the cache of exactly those ``n`` participants: a cache file that holds more (built earlier with a larger
    ``n``) keeps them on disk, but the studies draw only from ``P01..``, so the same command gives the same result
    whatever the cache's history."""
    from experiment.protocol.cmd_pilot import participant_ids

    if n < 1:
        raise UserError(f"fast path: the cache needs >= 1 closed-loop participant, got {n}")
    overrides = list(overrides)
    key = cache_key(protocol_path, overrides)
    cache = load_cache(protocol_path, overrides, seed, folder) or SummaryCache(key, str(protocol_path), overrides, seed)
    cache.experiment = load_with_overrides(protocol_path, overrides).experiment
    todo = [pid for pid in participant_ids(n) if pid not in cache.rows]
    if todo:
        if progress is not None:
            progress(f"fast path: {len(todo)} closed-loop participant(s) to run for cache {key[:12]}")
        k = len(todo)
        path = cache_path(folder, key, seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        for row in map_fn(closed_loop_participant, [str(protocol_path)] * k, [overrides] * k, [seed] * k, todo):
            cache.rows[row["participant"]] = row
            cache.rows = dict(sorted(cache.rows.items()))
            tmp = path.with_suffix(f".tmp{os.getpid()}")  # written after every participant: an interrupted build
            tmp.write_text(json.dumps(cache.to_json(), indent=1), encoding="utf-8")  # keeps what it ran
            os.replace(tmp, path)
    wanted = replace(cache, rows={pid: cache.rows[pid] for pid in participant_ids(n)})
    if not wanted.usable:
        raise UserError(f"fast path: no completed closed-loop participant in cache {key[:12]}")
    return wanted


def _respond(experiment: str) -> Callable[..., dict[str, dict[str, Any]]]:
    from experiment.humans.responses import respond_exp1, respond_exp2

    return respond_exp1 if experiment == "exp1" else respond_exp2


def simulate_ratings(
    cache: SummaryCache, population: str, seed: int, participant_ids: Sequence[str], protocol: Any = None
) -> pd.DataFrame:
    """The simulated ratings of ``participant_ids`` under study ``seed`` and ``population`` (see the module
    docstring); ``protocol`` defaults to the cache's (loaded once, with its overrides)."""
    import math

    from experiment.humans.population import participant_rng
    from experiment.humans.responses import simulated_participant
    from experiment.protocol.instruments import load_instrument
    from experiment.protocol.ordering import draw_order

    proto = protocol if protocol is not None else load_with_overrides(cache.protocol_path, cache.overrides)
    exp = proto.experiment
    respond = _respond(exp)
    cids = [c.id for c in proto.conditions]
    insts = {qid: load_instrument(qid) for qid in proto.questionnaires(cids[0])}
    items = [it.id for inst in insts.values() for it in inst.items]
    usable = cache.usable
    own = cache.seed == seed
    records = []
    for pid in participant_ids:
        row = cache.rows.get(pid) if own else None
        if row is None or row["status"] != "completed" or not row["experience"]:
            pick = participant_rng(seed, pid, "fastpath", "pick")
            row = usable[int(pick.integers(len(usable)))]
        part, cfg = simulated_participant(
            proto.simulated_participant, seed, pid, where=proto.path, population=population
        )
        order = draw_order(proto, pid)  # only the order: draw() costs ~10x the rest
        stopped = False
        for pos, cid in enumerate(order, 1):
            rec: dict[str, Any] = {"participant": pid, "condition": cid, "position": pos}
            summary = row["experience"].get(cid)
            if stopped or summary is None:  # not run (stop rule) or not completed: no answers, as in a session
                rec.update({"position": math.nan, **{it: math.nan for it in items}})
                records.append(rec)
                continue
            rng = participant_rng(seed, pid, exp, cid, "responses")
            answers = respond({k: (math.nan if v is None else v) for k, v in summary.items()}, part, rng, cfg)
            for inst in answers.values():
                for it, v in inst.items():
                    rec[it] = math.nan if v is None else float(v)
            records.append(rec)
            for rule in proto.stop_on:
                v = answers.get(rule.instrument, {}).get(rule.item)
                if v is not None and any(math.isclose(v, x) for x in rule.values):
                    stopped = True
    df = pd.DataFrame.from_records(records, columns=["participant", "condition", "position", *items])
    df["condition"] = pd.Categorical(df["condition"], categories=cids, ordered=True)
    df = df.sort_values(["participant", "condition"], kind="stable").reset_index(drop=True)
    for it in items:
        df[it] = df[it].astype(float)
    return df
