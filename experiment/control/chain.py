"""The control chain of one tick (paper Fig. 2), wired in a fixed order like do-mpc wires its objects:

    estimate human force -> MPC (GPC, every ``mpc_every`` ticks) -> admittance -> position loop

The independent force limiter is *not* here: it lives in the safety supervisor (experiment.rt.supervisor), outside
the optimiser, and acts on ``out.u_c``.

Multi-rate: the loop runs at ``dt`` (1 ms); the MPC at its own period ``mpc.dt`` (an integer multiple of ``dt``),
holding u_safe in between, while admittance and position loop run every tick. At dt = 1 ms, Table I's N = 30
spans only 30 ms and the controller barely acts; the experiment protocols use ``mpc.dt = 0.01 s`` (N = 30 ->
0.3 s), chosen in docs/controller.md from the closed-loop study there.

Applying the solve (``mpc_delay_ticks``): 0 (the default) adds the MPC's increment to u_safe in the tick that
solved, from that tick's state, as the paper's controller does; 1 adds it one loop tick later (the solve still uses
the state of its own tick), which is the timing of a solver that runs beside the loop rather than inside its tick
(the real-time plan of docs/realtime.md: the 1 kHz tick no longer waits for the solve). In virtual time the delay is
applied synchronously, so a pilot or replay with ``mpc_delay_ticks: 1`` simulates that timing exactly. The solve's
status, slack and time are reported in the tick that applies it (the supervisor counts fallbacks there); a pending
increment is dropped when that tick carries an override (an Exp 1 pulse replaces u_safe) or the chain is reset.

With ``admittance.enabled = false`` the chain is the paper's Sec. IV setting: u_c = u_safe drives the plant directly
(used by ``phri simulate``).

Experiment 1 ("we predefine the force exerted by the device"): the task's pulse force ``u_override`` is what the
device exerts on the handle. With ``pulse_drive = "motor"`` (the default) it bypasses the admittance and the
position loop: ``u_c = u_override`` goes to the independent limiter and the motor unchanged, so the motor force on
the handle is the commanded pulse (docs/tasks-and-humans.md shows a trace). ``pulse_drive = "admittance"`` feeds
it to the admittance as a virtual force instead (then the handle force is whatever the position loop needs to
follow the 40 kg virtual mass, about half the pulse against a holding hand).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from experiment.control.admittance import Admittance
from experiment.control.estimator import EstimatorMode, HumanForceEstimator
from experiment.control.gpc import FALLBACK, NOT_SOLVED, SOLVED, AxisGPC, GPCParams, PlanarGPC
from experiment.control.plant import AxisParams
from experiment.control.position import PositionGains, PositionLoop

# The experiments' MPC: Table I model and weights at a 10 ms MPC period, q chosen so that centimetre errors
# matter against lambda^2 du^2 (see docs/controller.md); limits are set per condition. The du limit keeps the
# paper's force *rate*: Table I's 2 N per step at the paper's 1 ms is 2000 N/s, i.e. 20 N per 10 ms MPC step.
EXPERIMENT_MPC: dict[str, Any] = {
    "dt": 0.01,
    "N": 30,
    "Nc": 20,
    "Nm": 2,
    "lam": 0.3,
    "q": 1.0e4,
    "du_min": -20.0,
    "du_max": 20.0,
    "u_min": -12.5,
    "u_max": 12.5,
    "y_min": -0.1,
    "y_max": 0.1,
    "v_min": -0.6,
    "v_max": 0.6,
}


PULSE_DRIVES = ("motor", "admittance")


@dataclass(frozen=True)
class ChainConfig:
    """Parameters of the whole chain. ``mpc_axes`` are per-axis overrides of ``mpc`` (two decoupled axes)."""

    mpc: GPCParams = field(default_factory=lambda: GPCParams.from_dict(EXPERIMENT_MPC))
    mpc_axes: tuple[dict[str, Any], dict[str, Any]] = ({}, {})
    mpc_enabled: bool = True
    estimator: EstimatorMode = "direct"
    admittance_enabled: bool = True
    admittance: tuple[AxisParams, AxisParams] = (AxisParams(), AxisParams())
    position: PositionGains = PositionGains()
    pulse_drive: str = "motor"  # Exp 1 pulses: "motor" (u_c = pulse) or "admittance" (pulse as a virtual force)
    force_bound: str = "axis"  # "axis": |u_x|, |u_y| <= u_max (two QPs); "norm": |u| <= u_max (PlanarGPC)
    norm_sides: int = 16  # polygon sides of the norm bound
    mpc_delay_ticks: int = 0  # loop ticks between an MPC solve and the tick that applies its increment (0 or 1)

    def __post_init__(self) -> None:
        if self.force_bound not in ("axis", "norm"):
            raise ValueError(f"force_bound must be axis or norm, got {self.force_bound!r}")
        if isinstance(self.norm_sides, bool) or not isinstance(self.norm_sides, int) or not 4 <= self.norm_sides <= 64:
            raise ValueError(f"norm_sides must be an integer in 4..64, got {self.norm_sides!r}")
        d = self.mpc_delay_ticks
        if isinstance(d, bool) or d not in (0, 1):
            raise ValueError(f"mpc_delay_ticks must be 0 or 1, got {d!r}")
        if self.pulse_drive not in PULSE_DRIVES:
            raise ValueError(f"pulse_drive must be one of {', '.join(PULSE_DRIVES)}, got {self.pulse_drive!r}")

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> ChainConfig:
        """From a protocol mapping: ``{mpc: {...}, mpc_axes: [{...}, {...}], mpc_enabled, estimator,
        admittance: {enabled, M, D, K} or {enabled, x: {M, D, K}, y: {...}}, position: {kp, kd, ...},
        pulse_drive}``."""
        d = dict(d or {})
        allowed = {"mpc", "mpc_axes", "mpc_enabled", "estimator", "admittance", "position", "pulse_drive"}
        allowed |= {"force_bound", "norm_sides", "mpc_delay_ticks"}
        unknown = set(d) - allowed
        if unknown:
            raise ValueError(f"unknown controller key(s): {', '.join(sorted(unknown))}")
        kw: dict[str, Any] = {}
        kw["mpc"] = GPCParams.from_dict({**EXPERIMENT_MPC, **(d.get("mpc") or {})})
        if "mpc_axes" in d:
            axes = d["mpc_axes"]
            if not (isinstance(axes, list | tuple) and len(axes) == 2):
                raise ValueError("mpc_axes must be a list of two mappings (x, y)")
            kw["mpc_axes"] = (dict(axes[0] or {}), dict(axes[1] or {}))
        for key in ("mpc_enabled", "estimator", "pulse_drive", "force_bound", "norm_sides", "mpc_delay_ticks"):
            if key in d:
                kw[key] = d[key]
        adm = dict(d.get("admittance") or {})
        if "enabled" in adm:
            kw["admittance_enabled"] = bool(adm.pop("enabled"))
        if adm:
            if "x" in adm or "y" in adm:
                kw["admittance"] = (AxisParams(**adm.get("x", {})), AxisParams(**adm.get("y", {})))
            else:
                kw["admittance"] = (AxisParams(**adm), AxisParams(**adm))
        if "position" in d:
            kw["position"] = PositionGains(**d["position"])
        return cls(**kw)

    def axis_params(self, i: int) -> GPCParams:
        over = dict(self.mpc_axes[i])
        if not over:
            return self.mpc
        if isinstance(over.get("model"), dict):
            over["model"] = AxisParams(**over["model"])
        return replace(self.mpc, **over)


class ChainOut:
    """Outputs of the last tick (arrays (2,) are reused)."""

    __slots__ = ("fh", "u_safe", "p_d", "u_c", "solver", "slack", "solve_us", "event")

    def __init__(self) -> None:
        self.fh = np.zeros(2)  # estimated human force (N)
        self.u_safe = np.zeros(2)  # MPC output, or the override (N)
        self.p_d = np.zeros(2)  # desired position (m)
        self.u_c = np.zeros(2)  # position-loop output, before the limiter (N)
        self.solver = NOT_SOLVED
        self.slack = 0.0
        self.solve_us = 0.0
        self.event = ""


class ControlChain:
    """One tick of the chain; ``step`` never raises (an exception becomes a zero command and an event)."""

    def __init__(self, cfg: ChainConfig | None = None, dt: float = 0.001) -> None:
        self.cfg = cfg or ChainConfig()
        self.dt = dt
        ratio = self.cfg.mpc.dt / dt
        self.mpc_every = round(ratio)
        if self.mpc_every < 1 or abs(ratio - self.mpc_every) > 1e-9:
            raise ValueError(f"MPC period {self.cfg.mpc.dt} s must be an integer multiple of the loop period {dt} s")
        self.gpc = [AxisGPC(self.cfg.axis_params(i)) for i in range(2)]
        for g in self.gpc[1:]:
            if g.params.dt != self.cfg.mpc.dt:
                raise ValueError("both axes must use the same MPC period")
        norm = self.cfg.force_bound == "norm" and self.cfg.mpc_enabled
        self.planar = PlanarGPC(self.gpc[0], self.gpc[1], self.cfg.norm_sides) if norm else None
        self.estimator = HumanForceEstimator(self.cfg.estimator)
        self.admittance = Admittance(self.cfg.admittance, dt)
        self.position = PositionLoop(self.cfg.position)
        self.out = ChainOut()
        self.tick = 0
        self._r = [np.zeros(g.params.N) for g in self.gpc]
        self.solves = 0
        self.fallbacks = 0
        self._du = [0.0, 0.0]  # the last solve's increment (N) and its report, until the tick that applies it
        self._pending = False
        self._report: tuple[int, float, float, str] = (NOT_SOLVED, 0.0, 0.0, "")
        self.remote: Any = None  # the solver process (attach_solver), or None: the MPC solves in the tick
        self._seq = 0  # the last solve handed to the solver process, and the tick that handed it over
        self._seq_tick = 0
        self.late_results = 0  # results of the solver process applied later than the next tick

    def attach_solver(self, remote: Any) -> None:
        """Solve the MPC in ``remote`` (an :class:`experiment.rt.solver_process.SolverProcess` started on this
        chain's config) instead of inside the tick: the MPC tick hands its state over and the next tick applies the
        result, the timing of ``mpc_delay_ticks: 1``, which it requires. ``set_limits``, ``set_budget`` and
        ``reset`` are forwarded to it (in order with the solves); a result later than that is applied at the first
        tick it is back, one not back by the next MPC tick is a fallback; a solver process that is gone raises in
        the tick, which the chain turns into a zero command and a controller exception (the supervisor latches)."""
        if self.cfg.mpc_delay_ticks != 1:
            raise ValueError("a solver process needs controller.mpc_delay_ticks: 1 (its result is applied next tick)")
        self.remote = remote

    @property
    def horizon(self) -> int:
        return self.gpc[0].params.N

    def reset(self, p: np.ndarray | None = None, v: np.ndarray | None = None) -> None:
        """Clear every state (previous u, warm start, estimator) and restart the admittance at the handle's
        position ``p`` and velocity ``v`` so nothing jumps on restart."""
        for g in self.gpc:
            g.reset()
        if self.planar is not None:
            self.planar.reset()
        self.estimator.reset()
        self.admittance.reset(p, v)
        o = self.out
        o.fh[:] = o.u_safe[:] = o.u_c[:] = 0.0
        o.p_d[0], o.p_d[1] = self.admittance.p_d
        o.solver, o.slack, o.solve_us, o.event = NOT_SOLVED, 0.0, 0.0, ""
        self._pending = False
        self.tick = 0
        if self.remote is not None:
            self.remote.command("reset")

    def warm_up(self) -> None:
        """One MPC solve of every QP on a zero state, then :meth:`reset`. A real-time process calls it once, after
        its real-time settings and before its first condition: otherwise that condition's first solve pays the
        numerics' first-call set-up inside a tick (measured: the first matrix-vector product of ``update_vectors``
        15 ms under ``mlockall``, against 77 us without it; the solve then falls back over its budget and the loop
        skips ~15 deadlines). Nothing of it stays: the chain is reset, as every condition's start resets it."""
        zero = np.zeros(2)
        if self.planar is not None:
            self.planar.solve(zero, zero, zero, zero, (0.0, 0.0))
        for g in self.gpc:
            g.solve(0.0, 0.0, 0.0, 0.0, 0.0)
        self.reset()

    def rehearse(self) -> None:
        """The last MPC solve's QPs solved again in place, so that their data is in cache for the next solve and
        nothing the next solve sees changes (:meth:`AxisGPC.rehearse`). The MPC solver process calls it just before
        a request is due (:mod:`experiment.rt.solver_process`, warm ahead)."""
        for g in (self.planar,) if self.planar is not None else self.gpc:
            g.rehearse()

    def set_budget(self, budget_us: float | None) -> None:
        """Real time only: an MPC solve slower than ``budget_us`` (per axis) is discarded for the fallback.
        Virtual-time runs (pilot, replay, simulate) leave it None so they are deterministic."""
        for g in self.gpc:
            g.params = replace(g.params, budget_us=budget_us)
        if self.remote is not None:  # virtual time (None): the tick waits for the solver process's result
            self.remote.command("set_budget", budget_us)

    def set_limits(
        self,
        force_N: float | None = None,
        velocity_mps: float | None = None,
        acceleration_mps2: float | None = None,
        position_m: float | None = None,
    ) -> None:
        """Per-condition MPC limits (symmetric): |u| <= force_N, |v| <= velocity_mps, |a| <= acceleration_mps2
        (needs ``a_max`` enabled in the config), |y| <= position_m."""
        for g in self.gpc:
            g.set_limits(
                u_max=force_N,
                v_max=velocity_mps,
                a_max=acceleration_mps2,
                y_max=position_m,
                y_min=None if position_m is None else -position_m,
            )
        if self.remote is not None:
            self.remote.command("set_limits", force_N, velocity_mps, acceleration_mps2, position_m)

    def step(
        self,
        p: np.ndarray,
        v: np.ndarray,
        f_meas: np.ndarray,
        r: np.ndarray,
        u_override: np.ndarray | None = None,
        r_preview: np.ndarray | None = None,
    ) -> ChainOut:
        """One tick. ``p, v, f_meas, r`` (2,) in m, m/s, N, m; ``r_preview`` optional (2, N) reference over the
        horizon at the MPC period (default: ``r`` held); ``u_override`` replaces u_safe (Experiment 1 pulses)."""
        o = self.out
        try:
            self._step(p, v, f_meas, r, u_override, r_preview)
        except Exception as exc:  # never raise out of the tick: zero command, the supervisor faults on it
            o.u_c[:] = 0.0
            o.solver = FALLBACK
            o.event = f"controller exception: {type(exc).__name__}: {exc}"
        self.tick += 1
        return o

    def solve_mpc(
        self,
        p: np.ndarray,
        v: np.ndarray,
        u_safe: np.ndarray,
        fh_mean: np.ndarray,
        r: np.ndarray,
        r_preview: np.ndarray | None = None,
    ) -> tuple[float, float, int, float, float, str]:
        """One MPC solve of both axes from a state (m, m/s), the force u_safe it increments (N), the mean human
        force since the last solve (N) and the reference (``r`` (2,) held, or ``r_preview`` (2, N)). Returns
        ``(du_x, du_y, status, slack, solve_us, event)`` (N, N, worst status, largest slack, total solve time in us,
        the fallback's cause) and counts it in ``solves``/``fallbacks``. The solver process
        (:mod:`experiment.rt.solver_process`) calls exactly this."""
        worst, slack, us, event = SOLVED, 0.0, 0.0, ""
        du = [0.0, 0.0]
        if self.planar is not None:
            refs: list[float | np.ndarray] = []
            for i, g in enumerate(self.gpc):
                if r_preview is not None:
                    self._r[i][:] = r_preview[i, : g.params.N]
                    refs.append(self._r[i])
                else:
                    refs.append(float(r[i]))
            pl = self.planar
            worst = pl.solve(p, v, u_safe, fh_mean, refs)
            du = pl.du.tolist()
            if worst == FALLBACK:
                event = f"axes xy: {pl.event}"
            slack, us = pl.slack, pl.solve_us
        for i, g in enumerate(self.gpc if self.planar is None else ()):
            if r_preview is not None:
                ri = self._r[i]
                ri[:] = r_preview[i, : g.params.N]
            else:
                ri = float(r[i])  # held over the horizon: the solver's fast path
            st = g.solve(float(p[i]), float(v[i]), float(u_safe[i]), float(fh_mean[i]), ri)
            du[i] = g.du
            if st == FALLBACK:
                worst = FALLBACK
                event = f"axis {'xy'[i]}: {g.event}"
            elif worst != FALLBACK:
                worst = max(worst, st)
            slack = max(slack, g.slack)
            us += g.solve_us
        self.solves += 1
        self.fallbacks += worst == FALLBACK
        return du[0], du[1], worst, slack, us, event

    def _solve(self, p, v, r, r_preview, fh_mean) -> None:
        """This tick's MPC solve: in this process (the increment into ``_du``, its report into ``_report``, added
        by :meth:`_apply`), or handed to the attached solver process (:meth:`_apply` collects it next tick)."""
        o = self.out
        remote = self.remote
        if remote is not None:
            self._seq += 1
            self._seq_tick = self.tick
            remote.submit(self._seq, p, v, o.u_safe, fh_mean, r, r_preview)
            return
        res = self.solve_mpc(p, v, o.u_safe, fh_mean, r, r_preview)
        self._du[0], self._du[1] = res[0], res[1]
        self._report = res[2:]

    def _collect(self, last_chance: bool) -> bool:
        """The solver process's result of the last solve handed over into ``_du``/``_report``; True when there is
        one to apply. A result later than the next tick is applied at the first tick it is back (``late_results``
        counts them; u_safe is held until then); when it is not back by the next MPC tick (``last_chance``) that
        tick applies the fallback instead: the increment that decays u_safe toward zero (a ``fallbacks``)."""
        res = self.remote.collect(self._seq, self.gpc[0].params.budget_us is None)  # no budget: virtual time
        if res is None:
            if not last_chance:
                return False
            self.remote.missing()  # raises if the solver process is gone
            us = self.out.u_safe
            self._du[0], self._du[1] = self.gpc[0].safe_du(float(us[0])), self.gpc[1].safe_du(float(us[1]))
            self._report = (FALLBACK, 0.0, 0.0, "MPC result late: not back from the solver process by the next solve")
            self.solves += 1
            self.fallbacks += 1
            return True
        self._du[0], self._du[1] = res[0], res[1]
        self._report = res[2:]
        self.solves += 1
        self.fallbacks += res[2] == FALLBACK
        self.late_results += self.tick - self._seq_tick > 1
        return True

    def _apply(self) -> None:
        """The last solve's increment into u_safe and its report into the outputs (this tick)."""
        o = self.out
        us = o.u_safe
        us[0] += self._du[0]
        us[1] += self._du[1]
        o.solver, o.slack, o.solve_us, ev = self._report
        if ev:
            o.event = ev

    def _step(self, p, v, f_meas, r, u_override, r_preview) -> None:
        # the per-tick arithmetic is on plain floats (numpy item arithmetic on 2-element arrays costs ~20x more;
        # the same IEEE operations in the same order, so the values are identical); the outputs go to ``out``
        o, cfg = self.out, self.cfg
        o.event = ""
        o.solver = NOT_SOLVED
        o.solve_us = 0.0
        fh = self.estimator.update(f_meas, o.u_safe)
        ofh = o.fh
        ofh[0], ofh[1] = fh
        solving = cfg.mpc_enabled and self.tick % self.mpc_every == 0
        if self._pending:  # mpc_delay_ticks 1: the previous tick's solve enters u_safe now
            if u_override is not None:  # dropped (the solver process's result, when it comes, is skipped)
                self._pending = False
            elif self.remote is None or self._collect(last_chance=solving):
                self._pending = False
                self._apply()
        if u_override is not None:
            o.u_safe[:] = u_override
            self.estimator.take_mean()
            if cfg.pulse_drive == "motor":  # the pulse is the motor force on the handle (Exp 1)
                o.p_d[:] = p
                o.u_c[:] = u_override
                return
        elif solving:
            self._solve(p, v, r, r_preview, self.estimator.take_mean())
            if cfg.mpc_delay_ticks:
                self._pending = True
            else:
                self._apply()
        if cfg.admittance_enabled:
            adm = self.admittance
            us0, us1 = o.u_safe.tolist()
            adm.step(us0 + fh[0], us1 + fh[1])
            pd, uc = o.p_d, o.u_c
            pd[0], pd[1] = adm.p_d
            uc[0], uc[1] = self.position.step(adm.p_d, adm.v_d, adm.a_d, p.tolist(), v.tolist(), fh)
        else:
            o.p_d[:] = p
            o.u_c[:] = o.u_safe
