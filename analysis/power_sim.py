"""The simulated studies of ``phri power``: populations, study seeds and the per-chunk Dask unit.

A *study* ``s`` (0-based) of the simulation has the study seed :func:`study_seed` ``(seed, s)`` and participants
``P01..P<n_max>``; its ratings come from the vectorised fast path (:mod:`analysis.power_fast`): each participant
takes all condition experiences of one cached closed-loop participant, their own response-model parameters drawn
from the population, their own response noise and missing answers as the population models them. The study of
size n is its first n participants (the Latin-square rows a real study of n would use), so the sample sizes share
participants (common random numbers: the power curve is smooth in n and each point is an unbiased estimate).
Each study's numbers come from generators seeded by its study seed only, never by how the studies are chunked or
where the chunk runs, so ``--jobs 1``, ``--jobs N`` and ``--scheduler`` give identical tables.

Population file (YAML, ``format: phri-population/1``), every key but ``format`` optional::

    format: phri-population/1
    base: paper                  # a named population (experiment.humans.population.POPULATIONS)
    missing:                     # probabilities 0..1 that an answer is missing
      missing_item_prob: 0.02    #   each Godspeed item
      missing_comfort_prob: 0.125  # the comfort line (the paper's comfort n = 14 of 16)
    parameters:                  # response-model parameters fixed for every participant (units in the names)
      comfort_noise: 12.0

Motor parameters (what a closed loop depends on, :data:`experiment.protocol.fastpath.MOTOR_PARAMETERS`) cannot be
set there: the cached closed-loop experiences were run with the population's own motor draws.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from analysis.power import grid_stats
from experiment.errors import UserError

POPULATION_FORMAT = "phri-population/1"
MISSING_KEYS = ("missing_item_prob", "missing_comfort_prob", "missing_force_prob")


@dataclass(frozen=True)
class Population:
    """A named population, optionally with fixed response parameters and missing-answer probabilities."""

    name: str  # the name or file the user gave
    base: str  # the named population the draws come from
    settings: dict[str, float] = field(default_factory=dict)  # simulated_participant keys (missing, parameters)


def load_population(name_or_file: str) -> Population:
    """``--population``: a name of :data:`experiment.humans.population.POPULATIONS` or a population file (see the
    module docstring); UserError naming the file and field otherwise."""
    from experiment.humans.population import PARAMETER_NAMES, POPULATIONS
    from experiment.protocol.fastpath import MOTOR_PARAMETERS

    if name_or_file in POPULATIONS:
        return Population(name_or_file, name_or_file)
    path = Path(name_or_file)
    if path.suffix not in (".yaml", ".yml", ".json"):
        raise UserError(f"--population {name_or_file}: not a population (one of {', '.join(POPULATIONS)}) or a file")
    import yaml

    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise UserError(f"{path}:{mark.line + 1 if mark else 1}: not valid YAML") from None
    if not isinstance(doc, dict):
        raise UserError(f"{path}:1: expected a mapping with format: {POPULATION_FORMAT}")
    unknown = sorted(set(doc) - {"format", "base", "missing", "parameters"})
    if unknown:
        raise UserError(f"{path}: {unknown[0]}: unknown key (format, base, missing, parameters)")
    if doc.get("format") != POPULATION_FORMAT:
        raise UserError(f"{path}: format: expected {POPULATION_FORMAT!r}, got {doc.get('format')!r}")
    base = doc.get("base", "paper")
    if base not in POPULATIONS:
        raise UserError(f"{path}: base: {base!r} is not a population (one of {', '.join(POPULATIONS)})")
    settings: dict[str, float] = {}
    for section, allowed in (("missing", MISSING_KEYS), ("parameters", PARAMETER_NAMES)):
        block = doc.get(section) or {}
        if not isinstance(block, dict):
            raise UserError(f"{path}: {section}: expected a mapping")
        for key, val in block.items():
            where = f"{path}: {section}.{key}"
            if key not in allowed:
                raise UserError(f"{where}: unknown (one of {', '.join(allowed)})")
            if section == "parameters" and any(key in names for names in MOTOR_PARAMETERS.values()):
                raise UserError(f"{where}: a motor parameter (the closed-loop cache fixes those)")
            if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val):
                raise UserError(f"{where}: must be a finite number, got {val!r}")
            if section == "missing" and not 0.0 <= val <= 1.0:
                raise UserError(f"{where}: a probability must be in 0..1, got {val}")
            settings[key] = float(val)
    return Population(str(path), base, settings)


def study_seed(seed: int, study: int) -> int:
    """The seed study ``study`` draws its participants under (a pure function of ``(seed, study)``)."""
    return int(np.random.SeedSequence([int(seed), int(study), 0x9E3779B9]).generate_state(1, dtype=np.uint32)[0])


def simulate_chunk(
    protocol_path: str,
    overrides: list[str],
    cache: Any,
    population: Population,
    seed: int,
    studies: list[int],
    n_max: int,
    ns: list[int],
) -> dict[str, dict[str, np.ndarray]]:
    """Simulate ``studies`` (each of ``n_max`` participants) and analyse the first n participants of each for every
    n of ``ns`` (a Dask unit). Returns :func:`analysis.power.grid_stats` per measure."""
    arrays = study_measures(protocol_path, overrides, cache, population, seed, studies, n_max)
    return grid_stats(arrays, ns)


def study_measures(
    protocol_path: str,
    overrides: list[str],
    cache: Any,
    population: Population,
    seed: int,
    studies: list[int],
    n_max: int,
) -> dict[str, np.ndarray]:
    """The scored ratings of ``studies`` (:mod:`analysis.power_fast`): measure -> array studies x ``n_max``
    participants x conditions (protocol order; NaN = missing), measures as :func:`analysis.scoring.measure_names`."""
    from analysis import power_fast as pf
    from experiment.humans.responses import simulated_participant
    from experiment.protocol.fastpath import load_with_overrides
    from experiment.protocol.instruments import load_instrument

    proto = load_with_overrides(protocol_path, overrides)
    settings = {**proto.simulated_participant, **population.settings}
    # validates the block and gives the missing-answer probabilities; the other keys are fixed parameters
    _part, config = simulated_participant(settings, seed, "P01", where=proto.path, population=population.base)
    fixed = {k: float(v) for k, v in settings.items() if k not in MISSING_KEYS and k != "population"}
    cids = [c.id for c in proto.conditions]
    instruments = {qid: load_instrument(qid) for qid in proto.questionnaires(cids[0])}
    pf.check_items(instruments, protocol_path)
    usable = cache.usable
    table = pf.experience_table(usable, cids, f"fast-path cache {cache.key[:12]}")
    seeds = [study_seed(seed, s) for s in studies]
    draws = pf.study_draws(seeds, n_max, len(usable), len(cids), len(pf.distributions(population.base)))
    params = pf.parameters(draws.z_params, population.base, fixed)
    return pf.scores(pf.ratings(table, draws, params, config), instruments)


def merge_chunks(chunks: list[dict[str, dict[str, np.ndarray]]]) -> dict[str, dict[str, np.ndarray]]:
    """Chunks (in study order) -> one result, studies concatenated (axis 1)."""
    first = chunks[0]
    return {m: {k: np.concatenate([c[m][k] for c in chunks], axis=1) for k in first[m]} for m in first}


def parse_n_grid(text: str) -> list[int]:
    """``--n``: ``START:STOP:STEP`` (inclusive of STOP when on the grid), ``a,b,c`` or one number; n >= 3."""
    try:
        if ":" in text:
            parts = [int(x) for x in text.split(":")]
            if len(parts) != 3 or parts[2] <= 0:
                raise ValueError
            ns = list(range(parts[0], parts[1] + 1, parts[2]))
        else:
            ns = [int(x) for x in text.split(",")]
    except ValueError:
        raise UserError(f"--n {text}: expected START:STOP:STEP (e.g. 8:40:4) or a comma list of sizes") from None
    if not ns or min(ns) < 3 or max(ns) > 9999 or sorted(set(ns)) != ns:
        raise UserError(f"--n {text}: sample sizes must be increasing integers in 3..9999")
    return ns


def simulate_study(cache: Any, population: str, seed: int, participant_ids: Sequence[str], protocol: Any = None) -> Any:
    """:func:`experiment.protocol.fastpath.simulate_ratings` as an :class:`analysis.load.Study` (pilot, source
    ``fastpath:<key>``)."""
    from analysis.load import Study
    from experiment.protocol.fastpath import load_with_overrides, simulate_ratings
    from experiment.protocol.instruments import load_instrument

    proto = protocol if protocol is not None else load_with_overrides(cache.protocol_path, cache.overrides)
    df = simulate_ratings(cache, population, seed, participant_ids, proto)
    cids = [c.id for c in proto.conditions]
    insts = {qid: load_instrument(qid) for qid in proto.questionnaires(cids[0])}
    key = "force_N" if proto.task == "targets" else "peak_N"
    conditions = [{"id": c.id, key: proto.peak_force_N(c.id)} for c in proto.conditions]
    return Study(
        experiment=proto.experiment,
        ratings=df,
        conditions=conditions,
        items=[it.id for inst in insts.values() for it in inst.items],
        instruments=insts,
        pilot=True,
        source=f"fastpath:{cache.key[:12]}",
    )
