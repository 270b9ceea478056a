"""The Exp 2 ratings of many simulated studies at once, as arrays (the fast path of ``phri power``).

:func:`experiment.protocol.fastpath.simulate_ratings` answers one participant and condition at a time (about
2.5 ms per participant in Python); ``phri power`` needs 10^5..10^6 of them. This module computes the *same*
response model over arrays studies S x participants n x conditions k:

* the participant's response-model parameters as :func:`experiment.humans.population.draw_participant` draws
  them (``RESPONSE_DISTRIBUTIONS`` of the population: normal or lognormal of a standard normal, clipped; then the
  protocol's / population file's fixed parameters),
* the answers as :func:`experiment.humans.responses.respond_exp2` gives them (population curves of the cached
  condition summary's robot force, miss fraction, state shared by the Godspeed items, per-answer noise, rounding,
  clipping, missing answers),
* the instrument scores as :meth:`experiment.protocol.instruments.Instrument.score` (reverse keying, mean, NaN
  when an item is missing),

from random numbers given as arrays (:class:`Draws`): which cached closed-loop participant gives a participant
their four experiences, the standard normals of their parameters, and per condition the five standard normals
and four uniforms ``respond_exp2`` draws (in its order: state; item noise, item missing for each Godspeed item;
comfort noise, comfort missing). :func:`study_draws` are ``phri power``'s streams (per study, see
:func:`study_draws`); :func:`participant_draws` replays the streams ``phri pilot`` and ``simulate_ratings`` use for
named participants, so ``tests/test_power_fast.py`` checks that this module reproduces ``simulate_ratings``
exactly. A change of the response model that is not mirrored here fails that test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from experiment.errors import UserError

#: respond_exp2's draws per condition: standard normals (state, 3 item noises, comfort noise) and uniforms
#: (3 item-missing, comfort-missing), each in the order respond_exp2 draws them.
NORMALS = 5
UNIFORMS = 4
#: Study-stream purposes (the last entry of each study generator's SeedSequence).
PICK, PARAMETERS, RESPONSE_NORMALS, RESPONSE_UNIFORMS = range(4)


@dataclass(frozen=True)
class Draws:
    """The random numbers of S studies of n participants and k conditions.

    ``pick`` (S, n) index into the cache's usable participants; ``z_params`` (S, n, P) standard normals of the
    response parameters in ``RESPONSE_DISTRIBUTIONS`` order; ``normals`` (S, n, k, 5) and ``uniforms`` (S, n, k, 4)
    respond_exp2's draws per condition (see :data:`NORMALS`, :data:`UNIFORMS`)."""

    pick: np.ndarray
    z_params: np.ndarray
    normals: np.ndarray
    uniforms: np.ndarray


def distributions(population: str) -> dict[str, tuple[str, float, float, float, float]]:
    """The response-parameter distributions of a named population (draw order)."""
    from experiment.humans.population import RESPONSE_DISTRIBUTIONS

    return RESPONSE_DISTRIBUTIONS[population]


def study_draws(study_seeds: list[int], n: int, n_usable: int, k: int, n_params: int) -> Draws:
    """``phri power``'s draws of the studies with these seeds (:func:`analysis.power_sim.study_seed`).

    Each study has one generator per purpose (:data:`PICK` ...), ``SeedSequence([study seed, purpose])``, drawn
    participant-major: participant j's numbers are row j whatever ``n``, so a study of n is the first n
    participants of a larger one (common random numbers across the sample sizes) and a study's numbers never
    depend on which other studies are drawn with it."""

    def gen(ss: int, purpose: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([int(ss), purpose]))

    return Draws(
        pick=np.stack([gen(s, PICK).integers(n_usable, size=n) for s in study_seeds]),
        z_params=np.stack([gen(s, PARAMETERS).standard_normal((n, n_params)) for s in study_seeds]),
        normals=np.stack([gen(s, RESPONSE_NORMALS).standard_normal((n, k, NORMALS)) for s in study_seeds]),
        uniforms=np.stack([gen(s, RESPONSE_UNIFORMS).random((n, k, UNIFORMS)) for s in study_seeds]),
    )


def participant_draws(seed: int, participant_ids: list[str], cids: list[str], population: str, n_usable: int) -> Draws:
    """The draws ``phri pilot`` / ``simulate_ratings`` make for these participants under ``seed`` (one study, S = 1):
    the pick and the response parameters from the participant's own streams, the answers from the per-condition
    ``(seed, participant, exp2, condition, "responses")`` stream, replayed in respond_exp2's order. (For a
    participant who is in the cache under the same seed, simulate_ratings uses their own experiences instead of
    the pick: pass ``pick`` accordingly.)"""
    from experiment.humans.population import participant_rng

    P = len(distributions(population))
    pick, zp, nor, uni = [], [], [], []
    for pid in participant_ids:
        pick.append(int(participant_rng(seed, pid, "fastpath", "pick").integers(n_usable)))
        zp.append(participant_rng(seed, pid, "response-parameters", population).standard_normal(P))
        rows_n, rows_u = [], []
        for cid in cids:
            rng = participant_rng(seed, pid, "exp2", cid, "responses")
            z = [rng.standard_normal()]
            u = []
            for _ in range(3):
                z.append(rng.standard_normal())
                u.append(rng.random())
            z.append(rng.standard_normal())
            u.append(rng.random())
            rows_n.append(z)
            rows_u.append(u)
        nor.append(rows_n)
        uni.append(rows_u)
    return Draws(np.array([pick]), np.array([zp]), np.array([nor]), np.array([uni]))


def parameters(z: np.ndarray, population: str, fixed: dict[str, float]) -> dict[str, np.ndarray]:
    """Response parameters from their standard normals ``z`` (..., P), as draw_participant transforms them;
    ``fixed`` parameters are the same for everyone (applied after the draw, as draw_participant's overrides)."""
    out: dict[str, np.ndarray] = {}
    for j, (name, (kind, centre, spread, lo, hi)) in enumerate(distributions(population).items()):
        x = centre + spread * z[..., j] if kind == "normal" else centre * np.exp(spread * z[..., j])
        out[name] = np.clip(x, lo, hi)
    for name, val in fixed.items():
        if name in out:  # a fixed motor parameter does not enter the answers
            out[name] = np.full(z.shape[:-1], float(val))
    missing = [p for p in EXP2_PARAMETERS if p not in out]
    if missing:
        raise UserError(f"population {population}: no distribution for {', '.join(missing)}")
    return out


#: The participant parameters respond_exp2 reads.
EXP2_PARAMETERS = (
    "comfort_bias",
    "comfort_gain",
    "comfort_noise",
    "safety_bias",
    "surprise_bias",
    "state_noise",
    "answer_noise",
)


def experience_table(usable: list[dict[str, Any]], cids: list[str], where: str) -> dict[str, np.ndarray]:
    """Per cached usable participant (rows) and condition (columns) what respond_exp2 reads of the summary: the
    population curve of each measure at the robot force (``curve:<measure>``) and the miss fraction ``B``; NaN
    where the condition has no summary (its answers are missing, as in a session). ``where`` names the cache in
    errors."""
    from experiment.humans.responses import EXP2_CURVES, exp2_curve

    shape = (len(usable), len(cids))
    out = {f"curve:{m}": np.full(shape, np.nan) for m in EXP2_CURVES}
    out["B"] = np.full(shape, np.nan)
    for i, row in enumerate(usable):
        for j, cid in enumerate(cids):
            s = row["experience"].get(cid)
            if s is None:
                continue
            vals = {}
            for key in ("resist_force_N", "hits", "misses"):
                v = s.get(key)
                if v is None or not math.isfinite(float(v)):
                    raise UserError(f"{where}: {row['participant']} condition {cid}: summary {key} missing or NaN")
                vals[key] = float(v)
            F = max(vals["resist_force_N"], 1e-3)
            n = vals["hits"] + vals["misses"]
            out["B"][i, j] = vals["misses"] / n if n > 0 else 0.0
            for m in EXP2_CURVES:
                out[f"curve:{m}"][i, j] = exp2_curve(m, F)
    return out


def ratings(table: dict[str, np.ndarray], draws: Draws, params: dict[str, np.ndarray], config: Any) -> dict:
    """respond_exp2 over arrays: item id -> (S, n, k) answers on the item's own orientation (NaN = missing).

    ``table`` from :func:`experience_table`, ``params`` from :func:`parameters`, ``config`` the
    :class:`~experiment.humans.responses.ResponseConfig` (missing-answer probabilities). The arithmetic is
    respond_exp2's, term by term in its order, so the answers are the same numbers."""
    from experiment.humans.responses import EXP2_ITEMS, EXP2_MISS, exp2_curve

    def p(name: str) -> np.ndarray:
        return params[name][..., None]  # (S, n, 1): one value per participant, broadcast over conditions

    def cell(key: str) -> np.ndarray:
        return table[key][draws.pick]  # (S, n, k): the picked cached participant's conditions

    B = cell("B")
    c_ref = exp2_curve("comfort", 12.5)
    lat_c = c_ref + p("comfort_gain") * (cell("curve:comfort") - c_ref) + EXP2_MISS["comfort"] * B
    lat_c = lat_c + p("comfort_bias")
    state = p("state_noise") * draws.normals[..., 0]
    out: dict[str, np.ndarray] = {}
    for j, item in enumerate(EXP2_ITEMS):
        bias = p("surprise_bias") if item == "quiescent_surprised" else p("safety_bias")
        lat = cell(f"curve:{item}") + EXP2_MISS[item] * B + bias
        shared = -state if item == "quiescent_surprised" else state
        val = np.clip(np.round(lat + shared + p("answer_noise") * draws.normals[..., 1 + j]), 1, 5)
        out[item] = np.where(draws.uniforms[..., j] < config.missing_item_prob, np.nan, val)
    c = lat_c + p("comfort_noise") * draws.normals[..., 4]
    comfort = np.round(np.clip(c, -100.0, 100.0))
    out["comfort"] = np.where(draws.uniforms[..., 3] < config.missing_comfort_prob, np.nan, comfort)
    return out


def scores(items: dict[str, np.ndarray], instruments: dict[str, Any]) -> dict[str, np.ndarray]:
    """Items and instrument scores as :func:`analysis.scoring.add_scores` and
    :func:`analysis.scoring.measure_names` give them: measure -> array (a score equal to an item's name replaces
    it, as add_scores' column does)."""
    from analysis.scoring import measure_names

    out = dict(items)
    for inst in instruments.values():
        lo, hi = inst.bounds
        reverse = {it.id: it.reverse for it in inst.items}
        for name, sc in inst.scores.items():
            vals = [lo + hi - items[i] if reverse[i] else items[i] for i in sc.items]
            out[name] = np.mean(np.stack(vals), axis=0)  # NaN when any item is NaN
    return {m: out[m] for m in measure_names(instruments)}


def check_items(instruments: dict[str, Any], where: str) -> None:
    """UserError unless the protocol's questionnaire items are exactly the ones respond_exp2 answers."""
    from experiment.humans.responses import EXP2_ITEMS

    have = sorted(it.id for inst in instruments.values() for it in inst.items)
    want = sorted([*EXP2_ITEMS, "comfort"])
    if have != want:
        raise UserError(f"{where}: questionnaires: the Exp 2 response model answers {want}, the protocol asks {have}")
