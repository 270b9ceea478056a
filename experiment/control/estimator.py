"""Human-force estimation (paper Sec. III): the human force is unknown; it is estimated from the measured force.

Modes:
- ``"direct"``: the F/T sensor sits between hand and handle (JR3 at the grasp, Sec. V.A), so it measures the
  human's force itself: ``f_h_hat = f_meas``.
- ``"mutual"``: the sensor measures the mutual force ``f = u + f_h`` (the paper's wording in Sec. III), so
  ``f_h_hat = f_meas - u_prev`` with ``u_prev`` the last applied u_safe.

The estimate is averaged over the ticks since the last MPC solve (the MPC runs slower than the 1 kHz loop) and
held constant over the horizon, as the paper assumes.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

EstimatorMode = Literal["direct", "mutual"]


class HumanForceEstimator:
    """Per-tick estimate ``fh`` (N, shape (2,)) and its mean since the last ``take_mean()``."""

    def __init__(self, mode: EstimatorMode = "direct") -> None:
        if mode not in ("direct", "mutual"):
            raise ValueError(f"unknown estimator mode {mode!r} (use 'direct' or 'mutual')")
        self.mode = mode
        self.fh = np.zeros(2)
        self._sum = np.zeros(2)
        self._n = 0
        self.mean = np.zeros(2)

    def reset(self) -> None:
        self.fh[:] = 0.0
        self._sum[:] = 0.0
        self._n = 0
        self.mean[:] = 0.0

    def update(self, f_meas: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """Estimate from this tick's measured force (N) and the u_safe applied over the last period (N)."""
        fh, acc, direct = self.fh, self._sum, self.mode == "direct"
        for i in range(2):
            fh[i] = f_meas[i] if direct else f_meas[i] - u_prev[i]
            acc[i] += fh[i]
        self._n += 1
        return fh

    def take_mean(self) -> np.ndarray:
        """Mean estimate since the last call (what the MPC holds constant over its horizon)."""
        if self._n:
            np.divide(self._sum, self._n, out=self.mean)
        self._sum[:] = 0.0
        self._n = 0
        return self.mean
