"""Experiment 1 (paper Sec. V.B): force pulses on the two axes while the participant holds the handle centred.

The device's output during a condition is the predefined disturbance force only ("we predefine the force
exerted by the device"), so ``step`` returns True on every tick and ``u_override_out`` is the pulse force in N
(zero between pulses); the reference ``r_out`` is the centre (0, 0).

Schedule (drawn once at construction from the seed, so it is "non-predictable" for the participant but
reproducible): pulse ``k`` (k = 0..n-1) starts at ``first_onset_s + k * interval_s + U(-jitter_s, +jitter_s)``
after ``reset(t0)``, lasts ``pulse_s`` and pushes along one axis in one direction. Without an explicit
``sequence`` the directions (+x, -x, +y, -y) are used equally often (balanced blocks of 4, truncated to n) in a
shuffled order. Random draws, in this order: the direction shuffle, then the n jitters.

Shapes (phase ``s = (t - onset) / pulse_s`` in [0, 1)): ``half_sine`` ``sin(pi s)``; ``trapezoid`` linear
ramps of ``ramp_s`` (default pulse_s / 4) up and down around a flat top; ``raised_cosine``
``(1 - cos(2 pi s)) / 2``. All peak at ``peak_N``.
"""

from __future__ import annotations

import math
from collections.abc import MutableSequence, Sequence
from typing import Any

import numpy as np

from experiment.tasks.base import Task

SHAPES = ("half_sine", "trapezoid", "raised_cosine")
DIRECTIONS: dict[str, tuple[int, float]] = {"+x": (0, 1.0), "-x": (0, -1.0), "+y": (1, 1.0), "-y": (1, -1.0)}
AXIS_NAMES = ("x", "y")


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ValueError(msg)


class PulseTask(Task):
    """Seeded pulse disturbances (Exp 1).

    Args:
        peak_N: pulse peak force (N), > 0 (paper: 4, 8, 12).
        shape: one of ``SHAPES``.
        pulse_s: duration of one pulse (s).
        interval_s: nominal onset-to-onset interval (s).
        jitter_s: half-width of the uniform onset jitter (s); ``interval_s - 2 jitter_s >= pulse_s`` so pulses
            never overlap.
        sequence: explicit directions, each one of "+x", "-x", "+y", "-y"; or None to draw them.
        n_pulses: number of pulses when ``sequence`` is None (default: as many as fit into ``duration_s``).
        rng, seed: the random source (``rng`` wins); ``seed`` defaults to 0.
        duration_s: condition length (s); default: end of the last pulse plus ``settle_s``.
        first_onset_s: nominal onset of the first pulse after ``reset`` (s); default ``interval_s``.
        ramp_s: trapezoid ramp time (s); default ``pulse_s / 4``.
        settle_s: time after the last pulse before ``done`` when ``duration_s`` is not given (s).
    """

    def __init__(
        self,
        peak_N: float,
        shape: str = "half_sine",
        pulse_s: float = 0.3,
        interval_s: float = 3.0,
        jitter_s: float = 0.75,
        sequence: Sequence[str] | None = None,
        n_pulses: int | None = None,
        rng: np.random.Generator | None = None,
        seed: int | None = None,
        duration_s: float | None = None,
        first_onset_s: float | None = None,
        ramp_s: float | None = None,
        settle_s: float = 1.0,
    ) -> None:
        super().__init__()
        _check(math.isfinite(peak_N) and peak_N > 0, f"peak_N: must be > 0 N, got {peak_N}")
        _check(shape in SHAPES, f"shape: must be one of {', '.join(SHAPES)}, got {shape!r}")
        _check(pulse_s > 0, f"pulse_s: must be > 0 s, got {pulse_s}")
        _check(jitter_s >= 0, f"jitter_s: must be >= 0 s, got {jitter_s}")
        _check(
            interval_s - 2.0 * jitter_s >= pulse_s,
            f"interval_s: interval_s - 2*jitter_s must be >= pulse_s so pulses cannot overlap "
            f"(got interval_s={interval_s}, jitter_s={jitter_s}, pulse_s={pulse_s})",
        )
        first = interval_s if first_onset_s is None else float(first_onset_s)
        _check(first - jitter_s >= 0, f"first_onset_s: must be >= jitter_s ({jitter_s} s), got {first}")
        ramp = pulse_s / 4.0 if ramp_s is None else float(ramp_s)
        _check(0 < ramp <= pulse_s / 2.0, f"ramp_s: must be in (0, pulse_s/2], got {ramp}")
        _check(settle_s >= 0, f"settle_s: must be >= 0 s, got {settle_s}")
        self.peak_N = float(peak_N)
        self.shape = shape
        self.pulse_s = float(pulse_s)
        self.interval_s = float(interval_s)
        self.jitter_s = float(jitter_s)
        self.ramp_s = ramp
        self._ramp_frac = ramp / self.pulse_s
        self._shape_code = SHAPES.index(shape)
        rng = rng if rng is not None else np.random.default_rng(0 if seed is None else seed)

        if sequence is not None:
            seq = list(sequence)
            _check(len(seq) > 0, "sequence: must not be empty")
            for i, d in enumerate(seq):
                _check(d in DIRECTIONS, f"sequence[{i}]: must be one of +x, -x, +y, -y, got {d!r}")
            _check(
                n_pulses is None or n_pulses == len(seq),
                f"n_pulses: {n_pulses} disagrees with the {len(seq)} entries of sequence",
            )
            n = len(seq)
        else:
            if n_pulses is None:
                _check(duration_s is not None, "n_pulses: give n_pulses, sequence or duration_s")
                n = int(math.floor((float(duration_s) - first - jitter_s - pulse_s) / interval_s)) + 1
                _check(n >= 1, f"duration_s: {duration_s} s is too short for one pulse")
            else:
                _check(
                    int(n_pulses) == n_pulses and n_pulses >= 1, f"n_pulses: must be an integer >= 1, got {n_pulses}"
                )
                n = int(n_pulses)
            names = list(DIRECTIONS)
            block = [names[i % 4] for i in range((n + 3) // 4 * 4)]
            order = rng.permutation(len(block))
            seq = [block[i] for i in order[:n]]
        self.sequence: list[str] = seq
        self.n_pulses = n
        jit = rng.uniform(-jitter_s, jitter_s, size=n) if jitter_s > 0 else np.zeros(n)
        self.onsets = first + interval_s * np.arange(n) + jit  # s after reset
        self.axis = np.array([DIRECTIONS[d][0] for d in seq], dtype=np.int64)
        self.sign = np.array([DIRECTIONS[d][1] for d in seq])
        last_end = float(self.onsets[-1]) + self.pulse_s
        if duration_s is None:
            self.duration_s = last_end + float(settle_s)
        else:
            _check(
                float(duration_s) >= last_end,
                f"duration_s: {duration_s} s ends before the last pulse does ({last_end:.3f} s)",
            )
            self.duration_s = float(duration_s)
        self._onsets = self.onsets.tolist()
        self._axis = self.axis.tolist()
        self._sign = self.sign.tolist()
        self.t0 = 0.0
        self._k = 0  # pulse currently running or next to run
        self._e = 0  # next pulse whose onset event is still to be emitted

    def schedule(self) -> list[dict[str, Any]]:
        """The drawn pulses (onset in s after reset) for the run sheet."""
        return [
            {"index": k, "onset_s": self._onsets[k], "direction": self.sequence[k], "peak_N": self.peak_N}
            for k in range(self.n_pulses)
        ]

    def reset(self, t0: float) -> None:
        self.t0 = float(t0)
        self._k = 0
        self._e = 0
        self.done = False
        self._events = []

    def shape_value(self, s: float) -> float:
        """Normalised pulse shape (0..1) at phase ``s`` in [0, 1); 0 outside."""
        if s < 0.0 or s >= 1.0:
            return 0.0
        code = self._shape_code
        if code == 0:
            return math.sin(math.pi * s)
        if code == 1:
            r = self._ramp_frac
            if s < r:
                return s / r
            if s > 1.0 - r:
                return (1.0 - s) / r
            return 1.0
        return 0.5 * (1.0 - math.cos(2.0 * math.pi * s))

    def step(
        self,
        t: float,
        p: np.ndarray,
        v: np.ndarray,
        r_out: MutableSequence[float],
        u_override_out: MutableSequence[float],
    ) -> bool:
        tr = t - self.t0
        r_out[0] = 0.0
        r_out[1] = 0.0
        u_override_out[0] = 0.0
        u_override_out[1] = 0.0
        n = self.n_pulses
        onsets = self._onsets
        while self._e < n and tr >= onsets[self._e]:
            k = self._e
            self._emit(
                self.t0 + onsets[k],
                self.pulse_s,
                "pulse",
                {
                    "index": k,
                    "axis": AXIS_NAMES[self._axis[k]],
                    "direction": int(self._sign[k]),
                    "peak_N": self.peak_N,
                    "shape": self.shape,
                },
            )
            self._e += 1
        while self._k < n and tr >= onsets[self._k] + self.pulse_s:
            self._k += 1
        k = self._k
        if k < n and tr >= onsets[k]:
            u_override_out[self._axis[k]] = (
                self._sign[k] * self.peak_N * self.shape_value((tr - onsets[k]) / self.pulse_s)
            )
        if tr >= self.duration_s:
            self.done = True
        return True
