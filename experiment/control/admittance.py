"""Admittance block (paper Fig. 2): turns the safe force into a desired position.

Per axis it integrates the virtual mass-spring-damper ``M a_d + D v_d + K p_d = u_safe + f_h_hat`` (the same
model the MPC predicts with; Table I: M = 40 kg, D = 30 N s/m, K = 10 N/m) with semi-implicit Euler at the loop
period, giving ``p_d`` (m), ``v_d`` (m/s) and ``a_d`` (m/s^2). A softer virtual model makes the device more
compliant; the high-gain position loop then makes the handle follow ``p_d``.
"""

from __future__ import annotations

import numpy as np

from experiment.control.plant import AxisParams


class Admittance:
    def __init__(self, params: tuple[AxisParams, AxisParams], dt: float) -> None:
        self.M = np.array([p.M for p in params])
        self.D = np.array([p.D for p in params])
        self.K = np.array([p.K for p in params])
        self._M, self._D, self._K = self.M.tolist(), self.D.tolist(), self.K.tolist()
        self.dt = dt
        self.p_d = np.zeros(2)
        self.v_d = np.zeros(2)
        self.a_d = np.zeros(2)

    def reset(self, p: np.ndarray | None = None, v: np.ndarray | None = None) -> None:
        """Restart at the handle's position ``p`` (m; default the centre) and velocity ``v`` (m/s; default at
        rest) so nothing jumps: restarting at rest under a moving handle would brake it hard."""
        self.p_d[:] = 0.0 if p is None else p
        self.v_d[:] = 0.0 if v is None else v
        self.a_d[:] = 0.0

    def step(self, f: np.ndarray) -> None:
        """Advance one period under the total virtual force ``f = u_safe + f_h_hat`` (N)."""
        dt, a_d, v_d, p_d = self.dt, self.a_d, self.v_d, self.p_d
        for i in range(2):  # two scalars: plain floats cost ~20x less than numpy calls on 2-element arrays
            a = (float(f[i]) - self._D[i] * v_d[i] - self._K[i] * p_d[i]) / self._M[i]
            v = v_d[i] + a * dt
            a_d[i], v_d[i], p_d[i] = a, v, p_d[i] + v * dt
