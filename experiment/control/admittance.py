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
    """The two axes' virtual mass-spring-damper; the state ``p_d``, ``v_d``, ``a_d`` is two plain floats per
    quantity (lists of two: the per-tick item arithmetic costs a fraction of numpy's on 2-element arrays)."""

    def __init__(self, params: tuple[AxisParams, AxisParams], dt: float) -> None:
        self.M = np.array([p.M for p in params])
        self.D = np.array([p.D for p in params])
        self.K = np.array([p.K for p in params])
        self._M, self._D, self._K = self.M.tolist(), self.D.tolist(), self.K.tolist()
        self.dt = dt
        self.p_d = [0.0, 0.0]
        self.v_d = [0.0, 0.0]
        self.a_d = [0.0, 0.0]

    def reset(self, p: np.ndarray | None = None, v: np.ndarray | None = None) -> None:
        """Restart at the handle's position ``p`` (m; default the centre) and velocity ``v`` (m/s; default at
        rest) so nothing jumps: restarting at rest under a moving handle would brake it hard."""
        for i in range(2):
            self.p_d[i] = 0.0 if p is None else float(p[i])
            self.v_d[i] = 0.0 if v is None else float(v[i])
            self.a_d[i] = 0.0

    def step(self, f0: float, f1: float) -> None:
        """Advance one period under the total virtual force ``(f0, f1) = u_safe + f_h_hat`` (N, plain floats)."""
        dt, a_d, v_d, p_d, M, D, K = self.dt, self.a_d, self.v_d, self.p_d, self._M, self._D, self._K
        p, v = p_d[0], v_d[0]
        a = (f0 - D[0] * v - K[0] * p) / M[0]
        v = v + a * dt
        a_d[0], v_d[0], p_d[0] = a, v, p + v * dt
        p, v = p_d[1], v_d[1]
        a = (f1 - D[1] * v - K[1] * p) / M[1]
        v = v + a * dt
        a_d[1], v_d[1], p_d[1] = a, v, p + v * dt
