"""Questionnaire response model of the simulated participants (used by ``phri pilot``).

After each condition the runner condenses what the participant experienced into a small summary
(:func:`summarize_exp1`, :func:`summarize_exp2`) and asks for the answers (:func:`respond_exp1`,
:func:`respond_exp2`). Answers are ``{instrument: {item: value or None}}`` on each item's own orientation as
defined in ``questionnaires/*.yaml`` (e.g. ``quiescent_surprised`` 5 = surprised); ``None`` is a missing answer.

Exp 2 (Godspeed V and comfort). What the participant feels is the device *pushing back*: ``F`` is
``resist_force_N``, the largest per-axis magnitude of the robot's own force (the MPC output ``u_safe``, trace
columns ``usx, usy``), which is what the condition's (per-axis) force limit bounds (at 250 N the robot resists
with whatever the participant pushes). ``B`` is the fraction of targets missed (the device felt like a solid
body). Per measure a population curve ``mu(F)`` interpolates :data:`EXP2_CURVES` linearly in ``ln F`` between
the anchor forces :data:`EXP2_ANCHORS_N` (constant beyond them); with participant parameters from
:class:`~experiment.humans.population.Participant`:

    comfort   = mu_c(12.5) + comfort_gain (mu_c(F) - mu_c(12.5)) + m_c B + comfort_bias + N(0, comfort_noise)
    relaxed   = mu_r(F) + m_r B + safety_bias  + s + N(0, answer_noise)      anxious(1)..relaxed(5)
    calm      = mu_k(F) + m_k B + safety_bias  + s + N(0, answer_noise)      agitated(1)..calm(5)
    surprised = mu_q(F) + m_q B + surprise_bias - s + N(0, answer_noise)     quiescent(1)..surprised(5)

``s ~ N(0, state_noise)`` is the participant's state after this condition, shared by the three Godspeed items
(a tense participant is less relaxed, less calm and more surprised at once; it is what makes perceived safety,
their mean, vary as much as the paper's F values imply). Comfort is rounded and clipped to -100..100, each
Godspeed item rounded and clipped to 1..5. The curves and the noise levels are fitted by
``scripts/calibrate_exp2.py`` to the paper's condition means (comfort 27.00, -0.64, -56.43, -80.07; perceived
safety 3.46, 3.38, 3.00, ~2.43) and effect sizes (|d_z| = sqrt(F / n) of every Table II cell) over the closed
loop's experiences; docs/tasks-and-humans.md prints the fit.

Exp 1 (force rating 1 weak, 2 normal, 3 high, 4 too high): a latent ``L = ln F + force_rating_bias + N(0, 0.2)``
(``F`` the peak interaction force, which the simulated participants' own corrective push makes 4-5 times the
pulse) is cut at :data:`EXP1_CUTS_N`; a peak position disturbance above the participant's ``tolerance_m``
(the handle was not controllable) makes the answer 4. Fitted with ``scripts/calibrate_exp1_sweep.py`` and
checked by ``scripts/calibrate_exp1.py`` so that about 64 % rate the 8 N condition "high" and most rate the 4 N
one weak or normal, as in the paper.

Missing answers (:class:`ResponseConfig`, the population's default from :func:`population_config`): the
``paper`` population loses a comfort answer with probability 0.033 per condition, so that 1 - (1 - 0.033)^4 =
1/8 of the participants miss at least one and the comfort analysis keeps 14 of 16 (the paper's F(3,39) and
F(1,13)), and no Godspeed item (its columns have n = 16). All draws come from the ``rng`` the caller passes,
in a fixed order.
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

EXP1_CUTS_N = (10.0, 29.0, 60.0)  # weak | normal | high | too high boundaries of the latent peak force (N)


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


#: Anchor forces (N) of the Exp 2 population curves (interpolated linearly in ln F).
EXP2_ANCHORS_N = (6.25, 12.5, 25.0, 50.0)
#: Population curves: latent mean of each measure at the anchor forces (fitted by scripts/calibrate_exp2.py).
EXP2_CURVES: dict[str, tuple[float, float, float, float]] = {
    "comfort": (25.174, -1.739, -54.652, -151.355),
    "anxious_relaxed": (4.995, 4.108, 3.608, 3.336),
    "agitated_calm": (3.094, 2.975, 2.848, 1.58),
    "quiescent_surprised": (3.262, 2.859, 3.297, 4.345),
}
#: Effect of the miss fraction B (0..1) on each latent (points per unit B).
EXP2_MISS = {"comfort": -10.0, "anxious_relaxed": 0.0, "agitated_calm": -0.3, "quiescent_surprised": 0.3}
EXP2_ITEMS = ("anxious_relaxed", "agitated_calm", "quiescent_surprised")
_LOG_ANCHORS = np.log(EXP2_ANCHORS_N)


def exp2_curve(measure: str, F: float) -> float:
    """The population curve ``mu(F)`` of ``measure`` at robot force ``F`` (N)."""
    return float(np.interp(math.log(max(F, 1e-3)), _LOG_ANCHORS, EXP2_CURVES[measure]))


def exp2_latents(summary: Mapping[str, Any], part: Participant) -> dict[str, float]:
    """Noise-free latent answers of :func:`respond_exp2` (before the state, noise, rounding, clipping and
    missingness)."""
    F = max(_need(summary, "resist_force_N"), 1e-3)
    n = _need(summary, "hits") + _need(summary, "misses")
    B = _need(summary, "misses") / n if n > 0 else 0.0
    c_ref = exp2_curve("comfort", 12.5)
    out = {"comfort": c_ref + part.comfort_gain * (exp2_curve("comfort", F) - c_ref) + EXP2_MISS["comfort"] * B}
    out["comfort"] += part.comfort_bias
    for item in EXP2_ITEMS:
        bias = part.surprise_bias if item == "quiescent_surprised" else part.safety_bias
        out[item] = exp2_curve(item, F) + EXP2_MISS[item] * B + bias
    return out


def respond_exp2(
    summary: Mapping[str, Any], part: Participant, rng: np.random.Generator, config: ResponseConfig | None = None
) -> Answers:
    """Godspeed V items (1..5) and the comfort continuum (-100..100) after an Exp 2 condition."""
    cfg = config or ResponseConfig()
    lat = exp2_latents(summary, part)
    state = part.state_noise * rng.standard_normal()
    godspeed: dict[str, float | int | None] = {}
    for item in EXP2_ITEMS:
        shared = -state if item == "quiescent_surprised" else state
        val = int(min(5, max(1, round(lat[item] + shared + part.answer_noise * rng.standard_normal()))))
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


#: Missing-answer probabilities of each population (see the module docstring).
POPULATION_CONFIGS = {"paper": ResponseConfig(missing_item_prob=0.0, missing_comfort_prob=0.033)}


def population_config(population: str) -> ResponseConfig:
    """The missing-answer probabilities of a named population."""
    check_population(population)
    return POPULATION_CONFIGS[population]
