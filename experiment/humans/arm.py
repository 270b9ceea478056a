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
from collections.abc import MutableSequence, Sequence

import numpy as np


class DelayLine:
    """Ring buffer of (t, p, v) samples; ``delayed(t, delay_s)`` gives the most recent sample at or before
    ``t - delay_s`` (the oldest one while the buffer is still filling). Plain floats in preallocated lists
    (``t[i]``, ``p[i][axis]``, ``v[i][axis]``): per-tick item access on them costs a fraction of numpy's."""

    def __init__(self, max_delay_s: float, dt: float = 0.001, margin: int = 8) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be > 0 s, got {dt}")
        if max_delay_s < 0:
            raise ValueError(f"max_delay_s must be >= 0 s, got {max_delay_s}")
        self.dt = float(dt)
        self.size = int(math.ceil(max_delay_s / dt)) + margin
        self.t = [-math.inf] * self.size
        self.p = [[0.0, 0.0] for _ in range(self.size)]
        self.v = [[0.0, 0.0] for _ in range(self.size)]
        self.head = -1  # index of the newest sample
        self.count = 0

    def clear(self) -> None:
        self.t[:] = [-math.inf] * self.size
        self.head = -1
        self.count = 0

    def push(self, t: float, p: Sequence[float], v: Sequence[float]) -> None:
        """Store a sample; a repeated or earlier ``t`` overwrites the newest sample instead of adding one."""
        h = self.head
        if self.count == 0 or t > self.t[h]:
            h = self.head = (h + 1) % self.size
            if self.count < self.size:
                self.count += 1
        self.t[h] = t
        ph, vh = self.p[h], self.v[h]
        ph[0] = float(p[0])
        ph[1] = float(p[1])
        vh[0] = float(v[0])
        vh[1] = float(v[1])

    def delayed(self, t: float, delay_s: float) -> int:
        """Row index (into ``p``/``v``) of the newest sample with time <= ``t - delay_s``; -1 if empty.

        Starts at the guess ``round(delay_s / dt)`` samples back (exact for regular sampling) and corrects by
        walking along the ring, so the usual cost is O(1)."""
        n = self.count
        if n == 0:
            return -1
        target = t - delay_s + 1e-9
        size, ts, head = self.size, self.t, self.head
        back = int(round(delay_s / self.dt))
        if back > n - 1:  # min(back, n - 1)
            back = n - 1
        i = (head - back) % size
        if ts[i] > target:  # too new: walk back towards the oldest sample
            while back < n - 1 and ts[i] > target:
                back += 1
                i = (head - back) % size
            return i
        while back > 0:  # maybe a newer sample still qualifies
            j = (head - back + 1) % size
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
        self._white = memoryview(self._buf.reshape(-1))  # its items are plain floats, at a third of numpy's cost
        self._i = 2 * block
        self.state = [0.0, 0.0]  # the filter's output (N; plain floats)

    def __getstate__(self) -> dict[str, object]:
        """Picklable (a simulated participant is sent to the RT process): the memoryview is rebuilt on arrival."""
        state = self.__dict__.copy()
        del state["_white"]
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._white = memoryview(self._buf.reshape(-1))

    def next(self, out: MutableSequence[float]) -> None:
        if self.std_N == 0.0:
            out[0] = 0.0
            out[1] = 0.0
            return
        i = self._i
        if i >= 2 * self._buf.shape[0]:
            self.rng.standard_normal(out=self._buf)
            i = 0
        self._i = i + 2
        a, g, s = self.alpha, self._gain, self.state
        w = self._white
        s[0] = s0 = a * s[0] + g * w[i]
        s[1] = s1 = a * s[1] + g * w[i + 1]
        out[0] = s0
        out[1] = s1


def saturate(out: MutableSequence[float], limit_N: float) -> None:
    """Scale the 2-vector ``out`` (N) in place so its magnitude is at most ``limit_N``."""
    m = math.hypot(out[0], out[1])
    if m > limit_N > 0.0:
        s = limit_N / m
        out[0] *= s
        out[1] *= s
    elif limit_N <= 0.0:
        out[0] = 0.0
        out[1] = 0.0
