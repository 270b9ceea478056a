"""Shared machinery of the simulated participants: a reaction-delay line, the arm impedance and motor noise.

Model of a hand on the handle (per axis, SI units):

* **Arm impedance** (immediate, no delay): ``f_imp = -K_arm (p - p_eq) - D_arm v`` with the arm's stiffness
  ``K_arm`` (N/m; co-contracted human arm end-point stiffness is roughly 100..1000 N/m) and damping ``D_arm``
  (N s/m, roughly 5..100) around the equilibrium point ``p_eq`` the participant holds.
* **Reaction delay** (s; voluntary corrections start ~0.1..0.25 s after a stimulus): the active part of the
  force only sees the state ``delay_s`` ago. :class:`DelayLine` keeps the last samples in a preallocated ring
  buffer (no allocation per tick) and returns the sample closest to ``t - delay_s``.
* **Motor noise**: first-order low-pass filtered Gaussian force noise (N, std) with time constant ``tau_s``,
  drawn in preallocated blocks.
* **Strength**: the total force magnitude is saturated at ``strength_N`` (N; ~20..60 N for a standing
  participant pushing a handle at hip height).
"""

from __future__ import annotations

import math

import numpy as np


class DelayLine:
    """Ring buffer of (t, p, v) samples; ``delayed(t, delay_s)`` gives the most recent sample at or before
    ``t - delay_s`` (the oldest one while the buffer is still filling)."""

    def __init__(self, max_delay_s: float, dt: float = 0.001, margin: int = 8) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be > 0 s, got {dt}")
        if max_delay_s < 0:
            raise ValueError(f"max_delay_s must be >= 0 s, got {max_delay_s}")
        self.dt = float(dt)
        self.size = int(math.ceil(max_delay_s / dt)) + margin
        self.t = np.full(self.size, -math.inf)
        self.p = np.zeros((self.size, 2))
        self.v = np.zeros((self.size, 2))
        self.head = -1  # index of the newest sample
        self.count = 0

    def clear(self) -> None:
        self.t[:] = -math.inf
        self.head = -1
        self.count = 0

    def push(self, t: float, p: np.ndarray, v: np.ndarray) -> None:
        """Store a sample; a repeated or earlier ``t`` overwrites the newest sample instead of adding one."""
        if self.count == 0 or t > self.t[self.head]:
            self.head = (self.head + 1) % self.size
            if self.count < self.size:
                self.count += 1
        h = self.head
        self.t[h] = t
        self.p[h, 0] = p[0]
        self.p[h, 1] = p[1]
        self.v[h, 0] = v[0]
        self.v[h, 1] = v[1]

    def delayed(self, t: float, delay_s: float) -> int:
        """Row index (into ``p``/``v``) of the newest sample with time <= ``t - delay_s``; -1 if empty.

        Starts at the guess ``round(delay_s / dt)`` samples back (exact for regular sampling) and corrects by
        walking along the ring, so the usual cost is O(1)."""
        n = self.count
        if n == 0:
            return -1
        target = t - delay_s + 1e-9
        size, ts = self.size, self.t
        back = min(int(round(delay_s / self.dt)), n - 1)
        i = (self.head - back) % size
        if ts[i] > target:  # too new: walk back towards the oldest sample
            while back < n - 1 and ts[i] > target:
                back += 1
                i = (self.head - back) % size
            return i
        while back > 0:  # maybe a newer sample still qualifies
            j = (self.head - back + 1) % size
            if ts[j] > target:
                break
            back -= 1
            i = j
        return i


class MotorNoise:
    """Low-pass filtered Gaussian force noise on two axes (N); ``next(out)`` fills ``out`` (2,)."""

    def __init__(self, std_N: float, tau_s: float, dt: float, rng: np.random.Generator, block: int = 1024) -> None:
        if std_N < 0 or tau_s <= 0:
            raise ValueError(f"noise std must be >= 0 N and tau > 0 s, got {std_N}, {tau_s}")
        self.std_N = float(std_N)
        self.alpha = math.exp(-dt / tau_s)
        # scale the white input so the filtered output has standard deviation std_N
        self._gain = self.std_N * math.sqrt(1.0 - self.alpha**2)
        self.rng = rng
        self._buf = np.zeros((block, 2))
        self._i = block
        self.state = np.zeros(2)

    def next(self, out: np.ndarray) -> None:
        if self.std_N == 0.0:
            out[0] = 0.0
            out[1] = 0.0
            return
        if self._i >= self._buf.shape[0]:
            self.rng.standard_normal(out=self._buf)
            self._i = 0
        i = self._i
        self._i += 1
        a, g, s = self.alpha, self._gain, self.state
        s[0] = a * s[0] + g * self._buf[i, 0]
        s[1] = a * s[1] + g * self._buf[i, 1]
        out[0] = s[0]
        out[1] = s[1]


def saturate(out: np.ndarray, limit_N: float) -> None:
    """Scale the 2-vector ``out`` (N) in place so its magnitude is at most ``limit_N``."""
    m = math.hypot(out[0], out[1])
    if m > limit_N > 0.0:
        s = limit_N / m
        out[0] *= s
        out[1] *= s
    elif limit_N <= 0.0:
        out[0] = 0.0
        out[1] = 0.0
