"""High-gain position loop (paper Fig. 2): makes the physical handle follow the admittance's ``p_d``.

``u_c = kp (p_d - p) + kd (v_d - v) + ff`` with, when ``feedforward`` is on, ``ff = m a_d + d v_d - f_h_hat``
(the handle's own mass ``m`` and friction ``d`` and the estimated human force), so the tracking error obeys
``m e'' + (d + kd) e' + kp e = 0``. Gains in N/m and N s/m; defaults give ~45 rad/s, damping ~0.7 on a 2 kg handle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PositionGains:
    kp: float = 4000.0  # N/m
    kd: float = 120.0  # N s/m
    feedforward: bool = True
    handle_mass: float = 2.0  # kg, the device's moving mass (see experiment.devices.sim.HANDLE)
    handle_damping: float = 5.0  # N s/m

    def __post_init__(self) -> None:
        if self.kp < 0 or self.kd < 0 or self.handle_mass < 0 or self.handle_damping < 0:
            raise ValueError("position-loop gains and handle parameters must be >= 0")


class PositionLoop:
    def __init__(self, gains: PositionGains) -> None:
        self.g = gains
        self.u_c = np.zeros(2)

    def step(
        self, p_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray, p: np.ndarray, v: np.ndarray, fh: np.ndarray
    ) -> np.ndarray:
        g, u = self.g, self.u_c
        kp, kd, m, d = g.kp, g.kd, g.handle_mass, g.handle_damping
        for i in range(2):  # plain floats: ~20x cheaper than numpy calls on 2-element arrays
            ui = kp * (p_d[i] - p[i]) + kd * (v_d[i] - v[i])
            if g.feedforward:
                ui += m * a_d[i] + d * v_d[i] - fh[i]
            u[i] = ui
        return u
