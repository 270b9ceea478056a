"""Simulated Exp 1 participant: hold the handle at the centre against the device's pulses.

Force on the handle (N), per axis, with ``p`` the handle position (m) and ``v`` its velocity (m/s):

    f = -K_arm p - D_arm v                       immediate arm impedance around the centre
        + a                                      delayed active correction through muscle activation
        + c(t)                                   intermittent corrective push (below)
        + noise                                  low-pass motor noise
    tau_act da/dt = -a + (-K_c p(t - T) - D_c v(t - T))

saturated in magnitude at the participant's strength. ``T`` is the reaction delay (a :class:`DelayLine`),
``tau_act`` the muscle activation time constant (~0.04 s).

Intermittent corrective push (an active, delayed voluntary corrector in the sense of intermittent control: a
ballistic response triggered by a perceived disturbance, with a refractory period): when the *delayed* handle
speed on an axis exceeds ``CATCH_TRIGGER_MPS``, the participant follows the force they feel from the arm,
``f_felt = -K_arm p(t - T) - D_arm v(t - T)``, until it stops growing (or for at most ``CATCH_WINDOW_S``), then
pushes back with ``c(t) = G f_felt_peak sin^2(pi (t - t_0) / tau_c)`` for ``tau_c`` seconds (``G`` =
``catch_gain``, ``tau_c`` = ``catch_duration_s``). A push answers a disturbance that comes out of quiet holding: an
axis triggers only when its delayed speed had stayed below the trigger for ``CATCH_QUIET_S`` before (and at least
``CATCH_REFRACTORY_S`` after its last push; at a condition start the participant first has to have held still).
The motion a push causes itself therefore never triggers the next one: without this re-arm rule an over-reacting
participant (G of about 10 and more) answered their own push's overshoot 0.8 s later with a larger one and shook
the handle in a growing oscillation (1.4 m/s after 8 s in a 12 N condition, seed 7 P33). The participant
over-reacts (G ~ 8.5): this is what makes the participant-averaged peak force at 4 N pulses
about 3.5 times the pulse, as the paper's 12.5 N at 4 N (docs/tasks-and-humans.md has the calibration). Parameters
come from :class:`experiment.humans.population.Participant` (see its ranges).
"""

from __future__ import annotations

import math

import numpy as np

from experiment.humans.arm import DelayLine, MotorNoise, saturate
from experiment.humans.population import Participant

CATCH_TRIGGER_MPS = 0.01  # delayed handle speed that counts as a disturbance (m/s)
CATCH_WINDOW_S = 0.15  # longest time the participant waits for the felt force to peak before pushing (s)
CATCH_REFRACTORY_S = 0.8  # no new push on the same axis within this time of the last one (s)
CATCH_QUIET_S = 0.2  # the delayed speed must have stayed below the trigger this long before a push can start (s)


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
        catch_gain: float = 0.0,
        catch_duration_s: float = 0.12,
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
            ("catch_gain", catch_gain),
        ):
            if not (math.isfinite(val) and val >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {val}")
        if not activation_tau_s > 0:
            raise ValueError(f"activation_tau_s must be > 0 s, got {activation_tau_s}")
        if not catch_duration_s > 0:
            raise ValueError(f"catch_duration_s must be > 0 s, got {catch_duration_s}")
        self.k_arm = float(arm_stiffness_N_per_m)
        self.d_arm = float(arm_damping_Ns_per_m)
        self.delay_s = float(reaction_delay_s)
        self.kp = float(correction_kp_N_per_m)
        self.kd = float(correction_kd_Ns_per_m)
        self.strength_N = float(strength_N)
        self.tau_act = float(activation_tau_s)
        self.catch_gain = float(catch_gain)
        self.catch_s = float(catch_duration_s)
        self.dt = float(dt)
        rng = rng if rng is not None else np.random.default_rng(0)
        self.line = DelayLine(self.delay_s, dt)
        self.noise = MotorNoise(force_noise_N, 0.05, dt, rng)
        self.active = np.zeros(2)  # muscle-activation-filtered correction force (N)
        self._n = np.zeros(2)
        self._t_last = -math.inf
        # intermittent push per axis: detection time (inf = none pending), felt peak (N), launch time, amplitude (N)
        self._detect = np.full(2, math.inf)
        self._felt = np.zeros(2)
        self._launch = np.full(2, -math.inf)
        self._amp = np.zeros(2)
        self._fast = [math.nan, math.nan]  # last time the delayed speed was above the trigger (nan: not seen yet)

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
            catch_gain=part.catch_gain,
            catch_duration_s=part.catch_duration_s,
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
        self.noise.state[0] = self.noise.state[1] = 0.0
        self._t_last = -math.inf
        self._detect[:] = math.inf
        self._felt[:] = 0.0
        self._launch[:] = -math.inf
        self._amp[:] = 0.0
        self._fast[0] = self._fast[1] = math.nan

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
                cmd = -self.kp * pd[i][ax] - self.kd * vd[i][ax]
                a[ax] += g * (cmd - a[ax])
            if self.catch_gain > 0.0:
                self._catch(t, i)
            self.noise.next(self._n)
            self._t_last = t
        amp, launch, cs = self._amp, self._launch, self.catch_s
        for ax in range(2):
            c = 0.0
            s = (t - launch[ax]) / cs
            if 0.0 <= s < 1.0:
                c = amp[ax] * math.sin(math.pi * s) ** 2
            out[ax] = -self.k_arm * p[ax] - self.d_arm * v[ax] + a[ax] + c + self._n[ax]
        saturate(out, self.strength_N)

    def _catch(self, t: float, i: int) -> None:
        """Update the intermittent push from the delayed state (row ``i`` of the delay line; once per tick)."""
        det, felt, launch, amp, fast = self._detect, self._felt, self._launch, self._amp, self._fast
        pd, vd = self.line.p, self.line.v
        for ax in range(2):
            moving = abs(vd[i][ax]) > CATCH_TRIGGER_MPS
            last_fast = fast[ax]
            if moving or math.isnan(last_fast):  # the first tick after a reset counts as not yet quiet
                fast[ax] = t
            if t - launch[ax] < CATCH_REFRACTORY_S:
                continue
            if det[ax] == math.inf:
                # a new disturbance: moving now after CATCH_QUIET_S of quiet (the quiet ended before this tick)
                if moving and t - last_fast > CATCH_QUIET_S:
                    det[ax] = t
                    felt[ax] = 0.0
                else:
                    continue
            f = -self.k_arm * pd[i][ax] - self.d_arm * vd[i][ax]
            if abs(f) > abs(felt[ax]):
                felt[ax] = f
            if abs(f) < 0.9 * abs(felt[ax]) or t - det[ax] >= CATCH_WINDOW_S:
                amp[ax] = self.catch_gain * felt[ax]
                launch[ax] = t
                det[ax] = math.inf
