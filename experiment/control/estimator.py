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
    """Per-tick estimate ``fh`` (N, two plain floats in a list) and its mean since the last ``take_mean()``
    (``mean``, an array (2,))."""

    def __init__(self, mode: EstimatorMode = "direct") -> None:
        if mode not in ("direct", "mutual"):
            raise ValueError(f"unknown estimator mode {mode!r} (use 'direct' or 'mutual')")
        self.mode = mode
        self._direct = mode == "direct"
        self.fh = [0.0, 0.0]  # plain floats: item arithmetic on them costs a fraction of numpy's
        self._sum = [0.0, 0.0]
        self._n = 0
        self.mean = np.zeros(2)

    def reset(self) -> None:
        self.fh[0] = self.fh[1] = 0.0
        self._sum[0] = self._sum[1] = 0.0
        self._n = 0
        self.mean[:] = 0.0

    def update(self, f_meas: np.ndarray, u_prev: np.ndarray) -> list[float]:
        """Estimate from this tick's measured force (N) and the u_safe applied over the last period (N)."""
        fh, acc = self.fh, self._sum
        if self._direct:
            h0, h1 = f_meas.tolist()
        else:
            h0, h1 = float(f_meas[0] - u_prev[0]), float(f_meas[1] - u_prev[1])
        fh[0] = h0
        fh[1] = h1
        acc[0] += h0
        acc[1] += h1
        self._n += 1
        return fh

    def take_mean(self) -> np.ndarray:
        """Mean estimate since the last call (what the MPC holds constant over its horizon)."""
        acc, n = self._sum, self._n
        if n:
            m = self.mean
            m[0] = acc[0] / n
            m[1] = acc[1] / n
        acc[0] = acc[1] = 0.0
        self._n = 0
        return self.mean
