"""Draw a simulated participant's individual parameters from a study seed and a participant id.

Every parameter is drawn from a distribution with a documented plausible range (clipped to it), in SI units.
The draw is a pure function of ``(seed, participant_id)``: the same pair always gives the same participant,
and different ids are independent (``numpy.random.SeedSequence`` over the seed and a SHA-256 of the id).
:func:`participant_rng` derives further independent streams (per condition, per purpose) the same way.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np


def _id_key(participant_id: str) -> int:
    return int.from_bytes(hashlib.sha256(participant_id.encode("utf-8")).digest()[:8], "little")


def _tag_key(tag: str | int) -> int:
    if isinstance(tag, int) and tag >= 0:
        return tag
    return _id_key(f"tag:{tag}")


def participant_rng(seed: int, participant_id: str, *tags: str | int) -> np.random.Generator:
    """An independent generator for ``participant_id`` under the study ``seed`` and optional ``tags``
    (e.g. ``participant_rng(1, "P07", "exp2", 3, "human")``); deterministic across runs and machines."""
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed}")
    entropy = [int(seed), _id_key(participant_id), *(_tag_key(t) for t in tags)]
    return np.random.default_rng(np.random.SeedSequence(entropy))


@dataclass(frozen=True)
class Participant:
    """Individual parameters of one simulated participant (units in the names; ranges are the clip bounds)."""

    participant_id: str
    seed: int
    # --- arm and motor control (experiment.humans.exp1 / exp2) ---
    arm_stiffness_N_per_m: float  # passive + co-contraction end-point stiffness, 100..1000
    arm_damping_Ns_per_m: float  # end-point damping, 5..100
    reaction_delay_s: float  # delay of voluntary corrections, 0.10..0.25
    correction_kp_N_per_m: float  # Exp 1 delayed active centring stiffness, 0.1..0.4 x arm stiffness
    correction_kd_Ns_per_m: float  # Exp 1 delayed active centring damping, 0.1..0.4 x arm damping
    strength_N: float  # maximum sustained push in this posture, 20..60
    reach_kp_N_per_m: float  # Exp 2 PD gain toward the target, 150..500
    reach_kd_Ns_per_m: float  # Exp 2 PD damping, 15..50
    movement_time_s: float  # Exp 2 duration of a centre-out reach (minimum jerk), 0.35..0.9
    effort_rate_per_s: float  # Exp 2 growth of the extra push when stuck (fraction of strength per s), 0.3..1.5
    force_noise_N: float  # motor noise std, 0.05..0.3
    catch_gain: float  # Exp 1 corrective push per N of felt force (over-reaction), 3..14
    catch_duration_s: float  # Exp 1 duration of the corrective push, 0.08..0.18
    # --- questionnaire response model (experiment.humans.responses), drawn from the population's own stream ---
    comfort_bias: float  # personal offset on the comfort line (points), -45..45
    comfort_gain: float  # personal scale of the comfort change with force, 0.4..2.0
    comfort_noise: float  # per-answer noise on the comfort line (points), 10..70
    safety_bias: float  # personal offset on anxious/relaxed and agitated/calm (scale points), -1..1
    surprise_bias: float  # personal offset on quiescent/surprised (scale points), -1..1
    state_noise: float  # per-condition state shared by the Godspeed items (scale points, sd), 0..1.5
    answer_noise: float  # per-answer noise of the Godspeed items (scale points), 0.1..1.5
    force_rating_bias: float  # personal offset of the Exp 1 latent rating (log N), -0.6..0.6
    tolerance_m: float  # Exp 1 peak position disturbance felt as "not controllable", 0.04..0.15

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _lognormal(rng: np.random.Generator, median: float, sigma: float, lo: float, hi: float) -> float:
    return float(np.clip(median * np.exp(sigma * rng.standard_normal()), lo, hi))


def _normal(rng: np.random.Generator, mean: float, sd: float, lo: float, hi: float) -> float:
    return float(np.clip(mean + sd * rng.standard_normal(), lo, hi))


PARAMETER_NAMES: tuple[str, ...] = tuple(
    f.name for f in fields(Participant) if f.name not in ("participant_id", "seed")
)


#: Named populations: each names the distributions of the questionnaire response-model parameters (the motor
#: parameters, which the closed loop uses, are common to all of them, so a closed-loop cache serves every
#: population). ``paper``: calibrated to the paper's Exp 1 rating split and Exp 2 means and effect sizes.
DEFAULT_POPULATION = "paper"


def check_population(name: str) -> str:
    """``name`` if it is a known population, else ValueError listing them."""
    if name not in POPULATIONS:
        raise ValueError(f"unknown population {name!r} (one of {', '.join(POPULATIONS)})")
    return name


def draw_participant(
    seed: int,
    participant_id: str,
    overrides: Mapping[str, float] | None = None,
    population: str = DEFAULT_POPULATION,
) -> Participant:
    """Draw the individual parameters of ``participant_id`` under the study ``seed`` from ``population``.

    The draw order is fixed (changing it changes every participant): the motor parameters (arm, motor control,
    strength, reaching, noise, Exp 1 corrective push) from one stream, the response-model parameters from the
    population's own stream (:data:`RESPONSE_DISTRIBUTIONS`), so populations share every motor parameter.
    ``overrides`` fixes named parameters for everyone (e.g. ``{"strength_N": 30.0}``) after the draw, so the
    other parameters stay the same.
    """
    check_population(population)
    part = _draw(seed, participant_id, population)
    if overrides:
        for name, val in overrides.items():
            if name not in PARAMETER_NAMES:
                raise ValueError(f"{name}: not a participant parameter (one of {', '.join(PARAMETER_NAMES)})")
            if not isinstance(val, int | float) or isinstance(val, bool) or not np.isfinite(val):
                raise ValueError(f"{name}: must be a finite number, got {val!r}")
        part = replace(part, **{k: float(v) for k, v in overrides.items()})
    return part


#: Response-parameter distributions of each population: name -> parameter -> (kind, centre, spread, lo, hi),
#: kind ``normal`` (mean, sd) or ``lognormal`` (median, sigma of the log); clipped to [lo, hi]. ``paper`` is
#: fitted by ``scripts/calibrate_exp2.py`` (Exp 2 effect sizes) and ``scripts/calibrate_exp1.py`` (Exp 1).
RESPONSE_DISTRIBUTIONS: dict[str, dict[str, tuple[str, float, float, float, float]]] = {
    "paper": {
        "comfort_bias": ("normal", 0.0, 15.0, -45.0, 45.0),
        "comfort_gain": ("lognormal", 1.0, 1.064, 0.4, 2.0),
        "comfort_noise": ("normal", 40.901, 4.09, 10.0, 70.0),
        "safety_bias": ("normal", 0.0, 0.35, -1.0, 1.0),
        "surprise_bias": ("normal", 0.0, 0.3, -1.0, 1.0),
        "state_noise": ("normal", 0.847, 0.085, 0.0, 1.5),
        "answer_noise": ("normal", 0.752, 0.075, 0.1, 1.5),
        "force_rating_bias": ("normal", 0.0, 0.25, -0.6, 0.6),
        "tolerance_m": ("lognormal", 0.09, 0.3, 0.04, 0.15),
    },
}


POPULATIONS: tuple[str, ...] = tuple(RESPONSE_DISTRIBUTIONS)


def _draw(seed: int, participant_id: str, population: str = DEFAULT_POPULATION) -> Participant:
    rng = participant_rng(seed, participant_id, "participant")
    k_arm = _lognormal(rng, 400.0, 0.45, 100.0, 1000.0)
    # damping ratio ~0.4..1.0 of arm + handle (~3.5 kg together) around the arm's own stiffness
    d_arm = float(np.clip(2.0 * _normal(rng, 0.7, 0.12, 0.4, 1.0) * np.sqrt(k_arm * 3.5), 5.0, 100.0))
    delay = _normal(rng, 0.17, 0.03, 0.10, 0.25)
    # the delayed active loop stays stable only well below the arm's own stiffness: ratio 0.1..0.4
    ratio = _normal(rng, 0.25, 0.08, 0.1, 0.4)
    motor: dict[str, float] = {
        "arm_stiffness_N_per_m": k_arm,
        "arm_damping_Ns_per_m": d_arm,
        "reaction_delay_s": delay,
        "correction_kp_N_per_m": ratio * k_arm,
        "correction_kd_Ns_per_m": ratio * d_arm,
        "strength_N": _normal(rng, 42.0, 8.0, 20.0, 60.0),
        "reach_kp_N_per_m": _lognormal(rng, 260.0, 0.3, 150.0, 500.0),
        "reach_kd_Ns_per_m": _lognormal(rng, 28.0, 0.3, 15.0, 50.0),
        "movement_time_s": _lognormal(rng, 0.55, 0.2, 0.35, 0.9),
        "effort_rate_per_s": _lognormal(rng, 0.7, 0.35, 0.3, 1.5),
        "force_noise_N": _lognormal(rng, 0.12, 0.4, 0.05, 0.3),
        "catch_gain": _lognormal(rng, 8.5, 0.2, 3.0, 14.0),
        "catch_duration_s": _normal(rng, 0.12, 0.02, 0.08, 0.18),
    }
    resp: dict[str, float] = {}
    rrng = participant_rng(seed, participant_id, "response-parameters", population)
    for name, (kind, centre, spread, lo, hi) in RESPONSE_DISTRIBUTIONS[population].items():
        resp[name] = (_normal if kind == "normal" else _lognormal)(rrng, centre, spread, lo, hi)
    return Participant(participant_id=participant_id, seed=int(seed), **motor, **resp)
