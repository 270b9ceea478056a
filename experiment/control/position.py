"""High-gain position loop (paper Fig. 2): makes the physical handle follow the admittance's ``p_d``.

``u_c = kp (p_d - p) + kd (v_d - v) + ff`` with, when ``feedforward`` is on, ``ff = m a_d + d v_d - f_h_hat``
(the handle's own mass ``m`` and friction ``d`` and the estimated human force), so the tracking error obeys
``m e'' + (d + kd) e' + kp e = 0``. Gains in N/m and N s/m; defaults give ~45 rad/s, damping ~0.7 on a 2 kg handle.
"""

from __future__ import annotations

from dataclasses import dataclass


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
        self.u_c = [0.0, 0.0]

    def step(
        self, p_d: list[float], v_d: list[float], a_d: list[float], p: list[float], v: list[float], fh: list[float]
    ) -> list[float]:
        """``u_c`` (N, two plain floats) from the admittance state, the handle's position ``p`` (m) and velocity
        ``v`` (m/s) and the human-force estimate ``fh`` (N), all plain floats (~20x cheaper than numpy items)."""
        g, u = self.g, self.u_c
        kp, kd = g.kp, g.kd
        u0 = kp * (p_d[0] - p[0]) + kd * (v_d[0] - v[0])
        u1 = kp * (p_d[1] - p[1]) + kd * (v_d[1] - v[1])
        if g.feedforward:
            m, d = g.handle_mass, g.handle_damping
            u0 += m * a_d[0] + d * v_d[0] - fh[0]
            u1 += m * a_d[1] + d * v_d[1] - fh[1]
        u[0] = u0
        u[1] = u1
        return u
