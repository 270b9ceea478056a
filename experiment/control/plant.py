"""The plant: per axis a mass-spring-damper ``M dv/dt + D v + K p = f`` with ``f = u + f_h`` (paper Sec. IV).

State ``x = (p, v)`` in (m, m/s), input force in N, sampling period ``dt`` in s.

Discretisation:
- ``"euler"`` (default, what the paper uses: Eq. 4 is forward Euler),
  ``A = [[1, dt], [-K/M dt, 1 - D/M dt]]``, ``B = [0, dt/M]^T``;
- ``"zoh"``: the exact zero-order-hold discretisation ``A = expm(Ac dt)``, ``B = int_0^dt expm(Ac s) ds Bc``.

The measurement is ``y = p + w`` with zero-mean Gaussian noise ``w`` of standard deviation ``noise_std`` (m),
Eq. 5. A 2-DOF device is two decoupled axes, each with its own parameters (:class:`Plant2D`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.linalg import expm

Discretisation = Literal["euler", "zoh"]


@dataclass(frozen=True)
class AxisParams:
    """Mass M (kg), damping D (N s/m) and stiffness K (N/m) of one axis; Table I: 40, 30, 10."""

    M: float = 40.0
    D: float = 30.0
    K: float = 10.0

    def __post_init__(self) -> None:
        if not self.M > 0:
            raise ValueError(f"M must be > 0 kg, got {self.M}")
        if self.D < 0 or self.K < 0:
            raise ValueError(f"D and K must be >= 0, got D={self.D}, K={self.K}")


def discretise(params: AxisParams, dt: float, method: Discretisation = "euler") -> tuple[np.ndarray, np.ndarray]:
    """Return ``(A, B)`` (2x2, 2x1) of one axis sampled at ``dt`` seconds; B maps the total force f = u + f_h."""
    if not dt > 0:
        raise ValueError(f"dt must be > 0 s, got {dt}")
    M, D, K = params.M, params.D, params.K
    if method == "euler":
        A = np.array([[1.0, dt], [-K / M * dt, 1.0 - D / M * dt]])
        B = np.array([[0.0], [dt / M]])
    elif method == "zoh":
        Ac = np.array([[0.0, 1.0], [-K / M, -D / M]])
        Bc = np.array([[0.0], [1.0 / M]])
        big = np.zeros((3, 3))
        big[:2, :2] = Ac * dt
        big[:2, 2:] = Bc * dt
        e = expm(big)
        A, B = e[:2, :2], e[:2, 2:]
    else:
        raise ValueError(f"unknown discretisation {method!r} (use 'euler' or 'zoh')")
    return A, B


class AxisPlant:
    """One simulated axis. ``step(u, f_h)`` advances one period; ``measure()`` returns ``y = p + w``."""

    def __init__(
        self,
        params: AxisParams,
        dt: float,
        method: Discretisation = "euler",
        noise_std: float = 0.0,
        rng: np.random.Generator | None = None,
        x0: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        self.params = params
        self.dt = dt
        self.A, self.B = discretise(params, dt, method)
        self._a = self.A.ravel().tolist()
        self._b = float(self.B[1, 0]), float(self.B[0, 0])
        self.noise_std = float(noise_std)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.p, self.v = float(x0[0]), float(x0[1])

    def step(self, u: float, f_h: float = 0.0) -> None:
        """Advance one period under motor force ``u`` and human force ``f_h`` (N)."""
        a00, a01, a10, a11 = self._a
        bv, bp = self._b
        f = u + f_h
        p, v = self.p, self.v
        self.p = a00 * p + a01 * v + bp * f
        self.v = a10 * p + a11 * v + bv * f

    def measure(self) -> float:
        """The measured position ``y = p + w`` (m)."""
        if self.noise_std > 0.0:
            return self.p + self.noise_std * float(self.rng.standard_normal())
        return self.p

    @property
    def acceleration(self) -> float:
        """Continuous-time acceleration at the current state under zero force (m/s^2); callers add f/M."""
        P = self.params
        return (-P.D * self.v - P.K * self.p) / P.M


class Plant2D:
    """Two decoupled axes (x, y), each an :class:`AxisPlant` with its own parameters."""

    def __init__(
        self,
        params: tuple[AxisParams, AxisParams],
        dt: float,
        method: Discretisation = "euler",
        noise_std: float = 0.0,
        seed: int = 0,
    ) -> None:
        rng = np.random.default_rng(seed)
        self.axes = tuple(AxisPlant(p, dt, method, noise_std, rng) for p in params)

    def step(self, u: np.ndarray, f_h: np.ndarray) -> None:
        for i, ax in enumerate(self.axes):
            ax.step(float(u[i]), float(f_h[i]))

    @property
    def p(self) -> np.ndarray:
        return np.array([ax.p for ax in self.axes])

    @property
    def v(self) -> np.ndarray:
        return np.array([ax.v for ax in self.axes])
