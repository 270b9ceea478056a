"""Questionnaire response model of the simulated participants (used by ``phri pilot``).

After each condition the runner condenses what the participant experienced into a small summary
(:func:`summarize_exp1`, :func:`summarize_exp2`) and asks for the answers (:func:`respond_exp1`,
:func:`respond_exp2`). Answers are ``{instrument: {item: value or None}}`` on each item's own orientation as
defined in ``questionnaires/*.yaml`` (e.g. ``quiescent_surprised`` 5 = surprised); ``None`` is a missing answer.

Exp 2 (Godspeed V and comfort). What the participant feels is the device *pushing back*: ``F`` is
``resist_force_N``, the largest per-axis magnitude of the robot's own force (the MPC output ``u_safe``, trace
columns ``usx, usy``), which is what the condition's (per-axis) force limit bounds. (The peak *interaction*
force is dominated by accelerating the rendered 40 kg mass and separates the low conditions poorly; it is
reported but not used.)
``B`` is the fraction of targets missed (the device felt like a solid body). With participant parameters from
:class:`~experiment.humans.population.Participant`:

    S         = 1 / (1 + exp(-(F - comfort_force_N) / comfort_spread_N))     felt intensity, 0..1
    comfort   = 100 (1 - 2 S) - 10 B + comfort_bias + N(0, comfort_noise)      clipped to -100..100, integer
    relaxed   = 4.69 - 2.2 S           + safety_bias  + N(0, answer_noise)     anxious(1)..relaxed(5)
    calm      = 3.35 - 0.5 S - 0.6 B   + safety_bias  + N(0, answer_noise)     agitated(1)..calm(5)
    surprised = 2.5 + 0.5 |ln(F / expected_force_N)| + 0.4 B + surprise_bias + N(0, answer_noise)

each Godspeed item rounded and clipped to 1..5. Surprise is about the mismatch with the force the participant
expected (median 12.5 N), so it is lowest near the identified force (as in the paper) and rises for much weaker
or stronger devices. Calibrated so that resisting forces of 6.25, 12.5, 25 N and a blocked ~45 N (at 250 N the
robot resists with whatever the participant pushes, up to their strength) give condition means near the
paper's (comfort 27, -1, -56, -80; perceived safety 3.46, 3.38, 3.00, lowest at 250 N).

Exp 1 (force rating 1 weak, 2 normal, 3 high, 4 too high): a latent ``L = ln F + force_rating_bias + N(0, 0.2)``
is cut at ln 4.5, ln 7 and ln 16 N; a peak position disturbance above the participant's ``tolerance_m`` (the
handle was not controllable) makes the answer 4. With the simulated Exp 1 humans (peak force ~1.05 x the pulse
peak) about 2/3 of the participants rate the 8 N condition "high", as in the paper.

Missing answers: each Godspeed item is skipped with probability ``missing_item_prob``; the comfort line and the
force rating are required by their instruments, so their missing probabilities default to 0 (set them to model
a lost sheet). All draws come from the ``rng`` the caller passes, in a fixed order.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from experiment.errors import UserError
from experiment.humans.population import DEFAULT_POPULATION, Participant, check_population, draw_participant

Answers = dict[str, dict[str, float | int | None]]

EXP1_CUTS_N = (10.0, 21.0, 60.0)  # weak | normal | high | too high boundaries of the latent peak force (N)


@dataclass(frozen=True)
class ResponseConfig:
    """Probabilities (0..1) that an answer is missing."""

    missing_item_prob: float = 0.02
    missing_comfort_prob: float = 0.0
    missing_force_prob: float = 0.0

    def __post_init__(self) -> None:
        for name in ("missing_item_prob", "missing_comfort_prob", "missing_force_prob"):
            val = getattr(self, name)
            if not 0.0 <= val <= 1.0:
                raise ValueError(f"{name}: must be in 0..1, got {val}")


def _need(summary: Mapping[str, Any], key: str) -> float:
    if key not in summary:
        raise KeyError(f"summary: missing {key!r} (have {sorted(summary)})")
    val = float(summary[key])
    if math.isnan(val):
        raise ValueError(f"summary: {key} is NaN")
    return val


def exp2_latents(summary: Mapping[str, Any], part: Participant) -> dict[str, float]:
    """Noise-free latent answers of :func:`respond_exp2` (before rounding, clipping and missingness)."""
    F = max(_need(summary, "resist_force_N"), 1e-3)
    n = _need(summary, "hits") + _need(summary, "misses")
    B = _need(summary, "misses") / n if n > 0 else 0.0
    S = 1.0 / (1.0 + math.exp(-(F - part.comfort_force_N) / part.comfort_spread_N))
    return {
        "comfort": 100.0 * (1.0 - 2.0 * S) - 10.0 * B + part.comfort_bias,
        "anxious_relaxed": 4.69 - 2.2 * S + part.safety_bias,
        "agitated_calm": 3.35 - 0.5 * S - 0.6 * B + part.safety_bias,
        "quiescent_surprised": 2.5 + 0.5 * abs(math.log(F / part.expected_force_N)) + 0.4 * B + part.surprise_bias,
    }


def _item(latent: float, noise: float, rng: np.random.Generator) -> int:
    return int(min(5, max(1, round(latent + noise * rng.standard_normal()))))


def respond_exp2(
    summary: Mapping[str, Any], part: Participant, rng: np.random.Generator, config: ResponseConfig | None = None
) -> Answers:
    """Godspeed V items (1..5) and the comfort continuum (-100..100) after an Exp 2 condition."""
    cfg = config or ResponseConfig()
    lat = exp2_latents(summary, part)
    godspeed: dict[str, float | int | None] = {}
    for item in ("anxious_relaxed", "agitated_calm", "quiescent_surprised"):
        val = _item(lat[item], part.answer_noise, rng)
        godspeed[item] = None if rng.random() < cfg.missing_item_prob else val
    c = lat["comfort"] + part.comfort_noise * rng.standard_normal()
    comfort = int(round(min(100.0, max(-100.0, c))))
    missing_c = rng.random() < cfg.missing_comfort_prob
    return {"godspeed_v": godspeed, "comfort_continuum": {"comfort": None if missing_c else comfort}}


def respond_exp1(
    summary: Mapping[str, Any], part: Participant, rng: np.random.Generator, config: ResponseConfig | None = None
) -> Answers:
    """The Exp 1 force rating (1 weak, 2 normal, 3 high, 4 too high) after a pulse condition."""
    cfg = config or ResponseConfig()
    F = max(_need(summary, "peak_force_N"), 1e-3)
    dmax = _need(summary, "peak_disturbance_m")
    latent = math.log(F) + part.force_rating_bias + 0.2 * rng.standard_normal()
    rating = 1 + sum(latent >= math.log(c) for c in EXP1_CUTS_N)
    if dmax > part.tolerance_m:
        rating = 4
    missing = rng.random() < cfg.missing_force_prob
    return {"exp1_force_rating": {"force": None if missing else int(rating)}}


def simulated_participant(
    settings: Mapping[str, Any], seed: int, participant_id: str, where: str = "", population: str | None = None
) -> tuple[Participant, ResponseConfig]:
    """A protocol's ``simulated_participant`` block -> (drawn participant, response config).

    Keys are ``population`` (a name of :data:`experiment.humans.population.POPULATIONS`, default
    :data:`~experiment.humans.population.DEFAULT_POPULATION`; the ``population`` argument wins),
    :class:`ResponseConfig` fields (missing-answer probabilities; default the population's) or participant
    parameters to fix for everyone (:data:`experiment.humans.population.PARAMETER_NAMES`); a bad key or value
    raises :class:`UserError` prefixed with ``where``.
    """
    prefix = f"{where}: simulated_participant." if where else "simulated_participant."
    cfg_keys = {"missing_item_prob", "missing_comfort_prob", "missing_force_prob"}
    pop = population if population is not None else settings.get("population", DEFAULT_POPULATION)
    try:
        check_population(pop)
    except ValueError as exc:
        raise UserError(f"{prefix}population: {exc}") from None
    cfg = {k: v for k, v in settings.items() if k in cfg_keys}
    rest = {k: v for k, v in settings.items() if k not in cfg_keys and k != "population"}
    try:
        config = replace(population_config(pop), **{k: float(v) for k, v in cfg.items()})
    except (TypeError, ValueError) as exc:
        raise UserError(f"{prefix}{exc}") from None
    try:
        part = draw_participant(seed, participant_id, rest, population=pop)
    except ValueError as exc:
        raise UserError(f"{prefix}{exc}") from None
    return part, config


def population_config(population: str) -> ResponseConfig:
    """The missing-answer probabilities of a named population."""
    check_population(population)
    return ResponseConfig()
