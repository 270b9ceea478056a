"""The simulated device (the default backend): the physical handle, its F/T sensor, and a simulated human.

Physics per axis: the handle (carriage + grasp) is the plant of :mod:`experiment.control.plant` with the
device's own mass and viscous friction and no spring (``K = 0``), discretised exactly (ZOH) at the device period:
``m dv/dt + d v = u_motor + f_h``. The controller chain renders the paper's virtual mass-spring-damper on top of
it (admittance + high-gain position loop, Fig. 2).

Sensor model: position with encoder noise ``pos_noise_m`` (m, std), velocity from the state with
``vel_noise_mps``, interaction force = the human's force on the handle plus ``force_noise_N`` (N, std), as a
grasp-mounted F/T sensor (JR3 in the paper) measures it. Deterministic under ``seed``.

Timing: ``read()`` samples the state at the current device time and asks the human for its force there;
``command()`` holds the motor force for one period and advances the physics by one period. In real time the
loop calls them once per tick; in virtual time the same calls run as fast as the machine allows.
"""

from __future__ import annotations

import numpy as np

from experiment.control.plant import AxisParams, AxisPlant
from experiment.devices.base import ST_ENABLED, Device, DeviceSpec, DeviceState, Human, Sample

HANDLE = AxisParams(M=2.0, D=5.0, K=0.0)


class HandleSim:
    """The two-axis handle physics plus sensor noise and the human; shared by the sim device and the CAN
    firmware emulator so both behave the same."""

    def __init__(
        self,
        human: Human | None = None,
        params: tuple[AxisParams, AxisParams] = (HANDLE, HANDLE),
        dt: float = 0.001,
        max_force_N: float = 300.0,
        force_noise_N: float = 0.05,
        pos_noise_m: float = 1e-6,
        vel_noise_mps: float = 1e-4,
        seed: int = 0,
    ) -> None:
        self.dt = dt
        self.max_force_N = max_force_N
        self.rng = np.random.default_rng(seed)
        self.axes = tuple(AxisPlant(p, dt, "zoh") for p in params)
        self.human = human
        self.noise = (pos_noise_m, vel_noise_mps, force_noise_N)
        self.t = 0.0
        self.seq = 0
        self.f_h = [0.0, 0.0]  # true human force at the current sample (N; plain floats)
        self.u = np.zeros(2)  # motor force applied over the last period (N)
        self._p = [0.0, 0.0]  # the true state handed to the human (m, m/s; plain floats)
        self._v = [0.0, 0.0]
        self._noise_block = np.zeros((1024, 6))  # drawn 1024 samples at a time (same stream as per-sample draws)
        self._noise = [0.0] * (6 * 1024)  # the block as one flat list of floats (refilled in place)
        self._noise_i = 6 * 1024

    def sample(self, out: Sample) -> None:
        """Fill ``out`` with the noisy measurement at the current time (the human force is evaluated here)."""
        a0, a1 = self.axes
        p0, p1, v0, v1 = a0.p, a1.p, a0.v, a1.v  # plain floats (numpy item arithmetic costs several times more)
        tp, tv, fh = self._p, self._v, self.f_h
        tp[0], tp[1], tv[0], tv[1] = p0, p1, v0, v1
        if self.human is not None:
            self.human.force(self.t, tp, tv, fh)
            fh[0], fh[1] = float(fh[0]), float(fh[1])  # a human may write numpy scalars
        i = self._noise_i
        if i == 6 * 1024:
            self.rng.standard_normal(out=self._noise_block)
            self._noise[:] = self._noise_block.ravel().tolist()
            i = 0
        nz = self._noise
        self._noise_i = i + 6
        sp, sv, sf = self.noise
        f0, f1 = fh
        op, ov, of = out.p, out.v, out.f
        op[0], op[1] = p0 + sp * nz[i], p1 + sp * nz[i + 1]
        ov[0], ov[1] = v0 + sv * nz[i + 2], v1 + sv * nz[i + 3]
        of[0], of[1] = f0 + sf * nz[i + 4], f1 + sf * nz[i + 5]
        out.t = self.t
        out.seq = self.seq

    def advance(self, fx: float, fy: float) -> None:
        """Apply motor force (saturated at the hardware maximum) plus the human force for one period."""
        m = self.max_force_N
        lo = -m
        # min(max(f, -m), m) spelled out (the builtins cost ~10x more on two floats; the same choice for every
        # input, NaN included: max/min keep their first argument unless the other one compares greater/less)
        u0 = float(fx)
        u0 = lo if lo > u0 else u0
        u0 = m if m < u0 else u0
        u1 = float(fy)
        u1 = lo if lo > u1 else u1
        u1 = m if m < u1 else u1
        u, f = self.u, self.f_h
        u[0] = u0
        u[1] = u1
        a0, a1 = self.axes
        a0.step(u0, f[0])
        a1.step(u1, f[1])
        self.t += self.dt
        self.seq += 1

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """True position (m) and velocity (m/s), without noise (for tests and recording the ground truth)."""
        return np.array([a.p for a in self.axes]), np.array([a.v for a in self.axes])


class SimDevice(Device):
    """Simulated 2-DOF device; forces are applied only while enabled and without a fault.

    The simulated world advances one period per :meth:`command`: a deadline the loop skipped is time that did not
    pass for the handle (the task's clock counts deadlines and moves on), so on the wall clock under load a
    condition gives the handle fewer periods than its duration; in virtual time every period is run. Between
    conditions nothing advances: the handle starts a condition in the state the last one left it."""

    def __init__(self, human: Human | None = None, seed: int = 0, spec: DeviceSpec | None = None, **physics) -> None:
        self.spec = spec or DeviceSpec(name="sim")
        self.sim = HandleSim(
            human=human, dt=self.spec.period_s, max_force_N=self.spec.max_force_N, seed=seed, **physics
        )
        self._sample = Sample()
        self.enabled = False
        self.opened = False

    @property
    def human(self) -> Human | None:
        return self.sim.human

    @human.setter
    def human(self, human: Human | None) -> None:
        self.sim.human = human

    @property
    def state(self) -> DeviceState:
        if self.enabled:
            return DeviceState.ACTIVE
        return DeviceState.INACTIVE if self.opened else DeviceState.UNCONFIGURED

    def attach_human(self, human: Human | None) -> bool:
        self.sim.human = human
        return True

    def open(self) -> None:
        self.opened = True

    def enable(self) -> None:
        if not self.opened:
            raise RuntimeError("open() the device before enable()")
        self.enabled = True

    def disable(self) -> None:
        self.enabled = False

    def close(self) -> None:
        self.enabled = False
        self.opened = False

    def read(self) -> Sample:
        s = self._sample
        self.sim.sample(s)
        s.status = ST_ENABLED if self.enabled else 0
        return s

    def command(self, fx: float, fy: float) -> None:
        if self.enabled:
            self.sim.advance(fx, fy)
        else:
            self.sim.advance(0.0, 0.0)
