"""Simulated Exp 1 participant: hold the handle at the centre against the device's pulses.

Force on the handle (N), per axis, with ``p`` the handle position (m) and ``v`` its velocity (m/s):

    f = -K_arm p - D_arm v                       immediate arm impedance around the centre
        + a                                      delayed active correction through muscle activation
        + noise                                  low-pass motor noise
    tau_act da/dt = -a + (-K_c p(t - T) - D_c v(t - T))

saturated in magnitude at the participant's strength. ``T`` is the reaction delay (a :class:`DelayLine`),
``tau_act`` the muscle activation time constant (~0.04 s). Parameters come from
:class:`experiment.humans.population.Participant` (see its ranges).
"""

from __future__ import annotations

import math

import numpy as np

from experiment.humans.arm import DelayLine, MotorNoise, saturate
from experiment.humans.population import Participant


class Exp1Human:
    """Implements :class:`experiment.devices.base.Human`; all arguments in SI units."""

    def __init__(
        self,
        arm_stiffness_N_per_m: float = 350.0,
        arm_damping_Ns_per_m: float = 20.0,
        reaction_delay_s: float = 0.17,
        correction_kp_N_per_m: float = 200.0,
        correction_kd_Ns_per_m: float = 15.0,
        strength_N: float = 40.0,
        force_noise_N: float = 0.3,
        activation_tau_s: float = 0.04,
        dt: float = 0.001,
        rng: np.random.Generator | None = None,
    ) -> None:
        for name, val in (
            ("arm_stiffness_N_per_m", arm_stiffness_N_per_m),
            ("arm_damping_Ns_per_m", arm_damping_Ns_per_m),
            ("reaction_delay_s", reaction_delay_s),
            ("correction_kp_N_per_m", correction_kp_N_per_m),
            ("correction_kd_Ns_per_m", correction_kd_Ns_per_m),
            ("strength_N", strength_N),
            ("force_noise_N", force_noise_N),
        ):
            if not (math.isfinite(val) and val >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {val}")
        if not activation_tau_s > 0:
            raise ValueError(f"activation_tau_s must be > 0 s, got {activation_tau_s}")
        self.k_arm = float(arm_stiffness_N_per_m)
        self.d_arm = float(arm_damping_Ns_per_m)
        self.delay_s = float(reaction_delay_s)
        self.kp = float(correction_kp_N_per_m)
        self.kd = float(correction_kd_Ns_per_m)
        self.strength_N = float(strength_N)
        self.tau_act = float(activation_tau_s)
        self.dt = float(dt)
        rng = rng if rng is not None else np.random.default_rng(0)
        self.line = DelayLine(self.delay_s, dt)
        self.noise = MotorNoise(force_noise_N, 0.05, dt, rng)
        self.active = np.zeros(2)  # muscle-activation-filtered correction force (N)
        self._n = np.zeros(2)
        self._t_last = -math.inf

    @classmethod
    def from_participant(cls, part: Participant, dt: float = 0.001, rng: np.random.Generator | None = None):
        """The Exp 1 human of a drawn participant."""
        return cls(
            arm_stiffness_N_per_m=part.arm_stiffness_N_per_m,
            arm_damping_Ns_per_m=part.arm_damping_Ns_per_m,
            reaction_delay_s=part.reaction_delay_s,
            correction_kp_N_per_m=part.correction_kp_N_per_m,
            correction_kd_Ns_per_m=part.correction_kd_Ns_per_m,
            strength_N=part.strength_N,
            force_noise_N=part.force_noise_N,
            dt=dt,
            rng=rng,
        )

    def bind(self, task: object) -> None:
        """Uniform with :meth:`Exp2Human.bind`: the Exp 1 human needs no task (it resists what it feels)."""
        self.reset()

    def reset(self) -> None:
        """Forget the history (start of a condition)."""
        self.line.clear()
        self.active[:] = 0.0
        self.noise.state[:] = 0.0
        self._t_last = -math.inf

    def force(self, t: float, p: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
        new_tick = t > self._t_last
        self.line.push(t, p, v)
        i = self.line.delayed(t, self.delay_s)
        pd = self.line.p
        vd = self.line.v
        a = self.active
        if new_tick:
            h = self.dt if self._t_last == -math.inf else t - self._t_last
            g = 1.0 - math.exp(-h / self.tau_act)
            for ax in range(2):
                cmd = -self.kp * pd[i, ax] - self.kd * vd[i, ax]
                a[ax] += g * (cmd - a[ax])
            self.noise.next(self._n)
            self._t_last = t
        for ax in range(2):
            out[ax] = -self.k_arm * p[ax] - self.d_arm * v[ax] + a[ax] + self._n[ax]
        saturate(out, self.strength_N)
