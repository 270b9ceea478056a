"""The protocol schema ``phri-protocol/1``: one YAML file describes a whole experiment (see docs/protocols.md).

Two task families share one top level: ``task: pulses`` (Experiment 1, paper Sec. V.B: the device disturbs the
participant with force pulses while they hold the handle at the centre) and ``task: targets`` (Experiment 2,
Sec. V.C: the participant hits a circle of targets while the MPC holds the handle at the centre under the
condition's peak-force constraint). Units are SI and carried in the field names (``_N``, ``_s``, ``_m``...).

Unknown keys are errors everywhere (``extra="forbid"``); impossible values are errors with their field path.
Cross-file checks (questionnaire ids, the constraints file, the controller dict) happen in
:mod:`experiment.protocol.loader`, which also maps every error to the YAML line.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, field_validator, model_validator

SCHEMA = "phri-protocol/1"

WORKSPACE_HALF_M = 0.15  # the device's workspace half-range per axis (m), experiment.devices.base.DeviceSpec
DEVICE_MAX_FORCE_N = 300.0  # the device's maximum force per axis (N), experiment.devices.base.DeviceSpec
LOOP_PERIOD_S = 0.001  # the real-time loop's period (s)
VELOCITY_LIMIT_MPS = 1.5  # the supervisor's velocity fault limit (m/s), experiment.rt.supervisor.SupervisorConfig
MAX_PULSES = 1000  # pulses per condition (16 in the paper; ~50 min at the paper's 3 s interval)
MAX_CONDITIONS = 64  # conditions per protocol (3 and 4 in the paper)
MAX_TASK_S = 3600.0  # any duration of a task, a break or a timeout (s)
CAN_BITRATES = (10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000, 1_000_000)
DIRECTIONS = ("+x", "-x", "+y", "-y")

PosFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
ForceN = Annotated[float, Field(gt=0, le=DEVICE_MAX_FORCE_N, allow_inf_nan=False)]  # never above the device
Seconds = Annotated[float, Field(gt=0, le=MAX_TASK_S, allow_inf_nan=False)]
NonNegSeconds = Annotated[float, Field(ge=0, le=MAX_TASK_S, allow_inf_nan=False)]


# ------------------------------------------------------------------------------------- plausibility ranges
@dataclass(frozen=True)
class Range:
    """A closed interval ``[lo, hi]`` (``lo_open``: ``(lo, hi]``) in ``unit``, with the reason for its ends."""

    lo: float
    hi: float
    unit: str
    why: str
    lo_open: bool = False

    def problem(self, v: Any) -> str | None:
        """Why ``v`` is outside the range (None when inside)."""
        if isinstance(v, bool) or not isinstance(v, int | float):
            return f"must be a number ({self.unit}), got {v!r}"
        x = float(v)
        low_ok = x > self.lo if self.lo_open else x >= self.lo
        if not (math.isfinite(x) and low_ok and x <= self.hi):
            lo = "(" if self.lo_open else "["
            unit = f" {self.unit}" if self.unit else ""
            return f"{v!r} is outside the plausible range {lo}{self.lo:g}, {self.hi:g}]{unit} ({self.why})"
        return None


_F = DEVICE_MAX_FORCE_N
_W = WORKSPACE_HALF_M
#: controller.mpc.* and controller.mpc_axes[i].* (paper Table I; the device of experiment.devices.base)
MPC_RANGES: dict[str, Range] = {
    "dt": Range(LOOP_PERIOD_S, 0.1, "s", "a multiple of the 1 ms loop period, at most Table I's 0.1 s"),
    "N": Range(1, 200, "steps", "Table I: 30; the QP grows with N"),
    "Nc": Range(1, 200, "steps", "Table I: 20; <= N"),
    "Nm": Range(1, 200, "steps", "Table I: 2; <= N"),
    "N_s": Range(0, 10.0, "s", "prediction horizon in seconds", lo_open=True),
    "Nc_s": Range(0, 10.0, "s", "control horizon in seconds", lo_open=True),
    "Nm_s": Range(0, 10.0, "s", "minimum cost horizon in seconds", lo_open=True),
    "lam": Range(0, 1.0e3, "", "Table I: 0.3 weights du^2; above 1e3 the MPC never moves"),
    "q": Range(0, 1.0e8, "1/m^2", "experiments: 1e4", lo_open=True),
    "rho": Range(0, 1.0e8, "per unit of slack", "default 1e4", lo_open=True),
    "du_min": Range(-_F, 0, "N per MPC step", "contains 0; at most the device maximum"),
    "du_max": Range(0, _F, "N per MPC step", "contains 0; at most the device maximum"),
    "u_min": Range(-_F, 0, "N", "contains 0; the device maximum is 300 N"),
    "u_max": Range(0, _F, "N", "contains 0; the device maximum is 300 N"),
    "y_min": Range(-_W, 0, "m", "inside the 0.15 m workspace half-range"),
    "y_max": Range(0, _W, "m", "inside the 0.15 m workspace half-range"),
    "v_min": Range(-VELOCITY_LIMIT_MPS, 0, "m/s", "inside the supervisor's 1.5 m/s velocity limit"),
    "v_max": Range(0, VELOCITY_LIMIT_MPS, "m/s", "inside the supervisor's 1.5 m/s velocity limit"),
    "a_max": Range(0, 50.0, "m/s^2", "paper: 0.3 m/s^2; 50 m/s^2 is ~5 g", lo_open=True),
    "budget_us": Range(0, 1.0e6, "us", "a solve budget beyond 1 s is no budget", lo_open=True),
}
#: the MPC's model of one axis (mpc.model, mpc_axes[i].model): Table I M 40 kg, D 30 N s/m, K 10 N/m
MODEL_RANGES: dict[str, Range] = {
    "M": Range(0.1, 1000.0, "kg", "Table I: 40 kg; a model lighter than 0.1 kg is not a human arm plus handle"),
    "D": Range(0, 1.0e4, "N s/m", "Table I: 30 N s/m"),
    "K": Range(0, 1.0e4, "N/m", "Table I: 10 N/m"),
}
#: controller.admittance.{M,D,K} (or .x / .y): semi-implicit Euler at 1 ms is stable for D dt/M < 2 and
#: K dt^2/M < 4; with M >= 0.5 kg (a quarter of the 2 kg handle) the upper ends keep D dt/M <= 1, K dt^2/M <= 0.004
ADMITTANCE_RANGES: dict[str, Range] = {
    "M": Range(0.5, 1000.0, "kg", "Table I: 40 kg; below 0.5 kg (a quarter of the handle) the device chatters"),
    "D": Range(0, 500.0, "N s/m", "Table I: 30 N s/m; D dt / M <= 1 at the lightest mass"),
    "K": Range(0, 2000.0, "N/m", "Table I: 10 N/m; 2000 N/m x 0.15 m = 300 N, the device maximum"),
}
#: controller.position.*: a PD loop on the 2 kg handle at 1 kHz (defaults 4000 N/m, 120 N s/m, ~45 rad/s)
POSITION_RANGES: dict[str, Range] = {
    "kp": Range(0, 2.0e4, "N/m", "default 4000; 2e4 N/m is ~100 rad/s on 2 kg, a tenth of the 1 kHz rate"),
    "kd": Range(0, 400.0, "N s/m", "default 120; kd dt / m stays <= 0.2 on the 2 kg handle at 1 ms"),
    "handle_mass": Range(0, 20.0, "kg", "the handle's moving mass: 2 kg"),
    "handle_damping": Range(0, 100.0, "N s/m", "the handle's friction: 5 N s/m"),
}


def _range_problems(d: Mapping[str, Any], table: dict[str, Range], loc: tuple) -> Iterator[tuple[tuple, str]]:
    for key, rng in table.items():
        if key in d and d[key] is not None:
            msg = rng.problem(d[key])
            if msg is not None:
                yield (*loc, key), msg


def _mpc_problems(d: Any, loc: tuple) -> Iterator[tuple[tuple, str]]:
    if not isinstance(d, Mapping):
        return
    yield from _range_problems(d, MPC_RANGES, loc)
    dt = d.get("dt")
    if isinstance(dt, int | float) and not isinstance(dt, bool) and MPC_RANGES["dt"].problem(dt) is None:
        ratio = float(dt) / LOOP_PERIOD_S
        if abs(ratio - round(ratio)) > 1e-6:
            yield (*loc, "dt"), f"{dt!r} s is not a multiple of the {LOOP_PERIOD_S:g} s loop period"
    if isinstance(d.get("model"), Mapping):
        yield from _range_problems(d["model"], MODEL_RANGES, (*loc, "model"))


def controller_range_problems(d: Any, loc: tuple = ("controller",)) -> Iterator[tuple[tuple, str]]:
    """Every value of a controller mapping outside its plausibility range (:data:`MPC_RANGES`,
    :data:`MODEL_RANGES`, :data:`ADMITTANCE_RANGES`, :data:`POSITION_RANGES`), as (field path, message).

    The one check used by ``phri check``/``run``/``pilot`` (the loader) and ``phri replay --set``."""
    if not isinstance(d, Mapping):
        return
    yield from _mpc_problems(d.get("mpc"), (*loc, "mpc"))
    axes = d.get("mpc_axes")
    if isinstance(axes, list | tuple):
        for i, ax in enumerate(axes[:2]):
            yield from _mpc_problems(ax, (*loc, "mpc_axes", i))
    adm = d.get("admittance")
    if isinstance(adm, Mapping):
        yield from _range_problems(adm, ADMITTANCE_RANGES, (*loc, "admittance"))
        for ax in ("x", "y"):
            if isinstance(adm.get(ax), Mapping):
                yield from _range_problems(adm[ax], ADMITTANCE_RANGES, (*loc, "admittance", ax))
    if isinstance(d.get("position"), Mapping):
        yield from _range_problems(d["position"], POSITION_RANGES, (*loc, "position"))


Colour = Annotated[str, Field(pattern=r"^#[0-9a-fA-F]{6}$")]
ConditionId = Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9-]{0,15}$")]
InstrumentId = Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]*$")]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_default=True)


# ----------------------------------------------------------------------------------------------------- device
class SimSettings(_Strict):
    """The simulated device's sensor noise (std) and the offset added to the drawn device seed."""

    force_noise_N: Annotated[float, Field(ge=0, le=10.0, allow_inf_nan=False)] = 0.05  # a real F/T sensor: ~0.05 N
    pos_noise_m: Annotated[float, Field(ge=0, le=0.01, allow_inf_nan=False)] = 1e-6
    vel_noise_mps: Annotated[float, Field(ge=0, le=1.0, allow_inf_nan=False)] = 1e-4
    seed_offset: int = Field(default=0, ge=0)


class CanSettings(BaseModel):
    """python-can bus settings of the real device, all optional: what is unset here (and not given with
    ``phri run --can-interface/--can-channel/--can-bitrate``) is resolved by python-can itself -- the environment
    (``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``), then its config file (``--can-config FILE``, else
    ``~/can.conf`` ...). Interface-specific keywords (PCAN ``fd``, ``timing`` ...) are allowed and passed to
    ``can.Bus`` as they are (the one block where unknown keys are not errors). The adapter is lab configuration,
    not protocol: keep it out of the protocol file so a lab moving from PCAN to Kvaser keeps the same protocol
    and hash (docs/can-bus.md)."""

    model_config = ConfigDict(extra="allow", validate_default=True)

    interface: str | None = Field(default=None, min_length=1)
    channel: str | int | None = Field(default=None)
    bitrate: int | None = None

    @field_validator("channel")
    @classmethod
    def _channel(cls, v: str | int | None) -> str | int | None:
        if isinstance(v, str) and not v:
            raise ValueError("must not be empty (leave it out to let python-can resolve it)")
        return v

    @field_validator("bitrate")
    @classmethod
    def _bitrate(cls, v: int | None) -> int | None:
        if v is not None and v not in CAN_BITRATES:
            raise ValueError(f"bitrate must be one of {list(CAN_BITRATES)} bit/s, got {v}")
        return v

    def given(self) -> dict[str, Any]:
        """The keywords set in the protocol (interface-specific ones included), for ``can.util.load_config``."""
        return {k: v for k, v in self.model_dump().items() if v is not None}


class DeviceSettings(_Strict):
    backend: Literal["sim", "can"] = "sim"
    sim: SimSettings = SimSettings()
    can: CanSettings = CanSettings()


# ------------------------------------------------------------------------------------------------ constraints
class Constraints(_Strict):
    """Peak interaction force (N), velocity (m/s) and acceleration (m/s^2) bounds (paper: 12.5, 0.6, 0.3)."""

    force_N: ForceN
    velocity_mps: Annotated[float, Field(gt=0, le=VELOCITY_LIMIT_MPS, allow_inf_nan=False)]
    acceleration_mps2: Annotated[float, Field(gt=0, le=50.0, allow_inf_nan=False)]


class ConstraintsFile(Constraints):
    """The ``phri-constraints/1`` file written by ``phri identify``."""

    format: Literal["phri-constraints/1"]
    provenance: dict[str, Any] | str
    rule: dict[str, Any] | None = None  # how identify derived the limits (analysis.identify)
    per_condition: list[Any] | None = None


# -------------------------------------------------------------------------------------------------- envelope
class Envelope(_Strict):
    """The commanded-force envelope the independent limiter enforces per axis (docs/realtime.md, "Envelope").

    The motor command is not the MPC's force: to render the heavy virtual admittance the motor also works against
    the human's own push (``u_c ~ -(1 - m/M) f_h + (m/M) u_safe`` with the 2 kg handle ``m`` and the 40 kg virtual
    ``M``), so it follows the human's force, not the MPC bound. A condition's envelope is therefore its peak force
    plus ``human_N``, the largest human force the device renders at full strength (the simulated population
    pushes up to 55 N); beyond it the motor is clipped and the handle yields to the push. A condition's own
    ``envelope_N`` replaces that sum. Never above the device maximum."""

    human_N: ForceN = 60.0


# ------------------------------------------------------------------------------------------------ procedure
class Procedure(_Strict):
    """What happens around every condition; a condition may override ``instructions``/``break_s``/questionnaires."""

    welcome: str = ""
    instructions: str = ""
    break_s: NonNegSeconds = 0.0
    questionnaires: list[InstrumentId] = []
    wait_for_experimenter: bool = True


class StopRule(_Strict):
    """End the experiment when ``instrument.item`` is answered with one of ``values`` (Exp 1: "too high")."""

    instrument: InstrumentId
    item: str
    values: list[float] = Field(min_length=1)
    action: Literal["end_experiment"] = "end_experiment"


class OrderPolicy(_Strict):
    """``fixed`` (``sequence`` or the listed order), ``random`` (seeded), ``latin_square`` (Williams design)."""

    policy: Literal["fixed", "random", "latin_square"] = "fixed"
    sequence: list[ConditionId] | None = None

    @model_validator(mode="after")
    def _sequence_only_fixed(self) -> OrderPolicy:
        if self.sequence is not None and self.policy != "fixed":
            raise ValueError("sequence is only allowed with policy: fixed")
        return self


class Colours(_Strict):
    background: Colour = "#202020"
    text: Colour = "#f0f0f0"
    cursor: Colour = "#ffffff"
    start: Colour = "#1f77b4"  # the blue centre circle of Fig. 10
    target: Colour = "#d62728"  # red target circles
    active_target: Colour = "#ffdd00"
    hit: Colour = "#2ca02c"
    missed: Colour = "#7f7f7f"


class Display(_Strict):
    """The participant display: window or fullscreen on ``screen`` (an index, or ``last``: the highest-numbered
    screen), ``resolution`` in px (fullscreen scales it to the screen, letterboxed), ``pixels_per_m``. Screen,
    mode and resolution may be overridden per machine (experiment.ui.lab_config) without changing the hash."""

    enabled: bool = True
    mode: Literal["window", "fullscreen"] = "window"
    screen: Annotated[int, Field(ge=0)] | Literal["last"] = 0
    resolution: tuple[Annotated[int, Field(ge=320, le=16384)], Annotated[int, Field(ge=240, le=16384)]] = (1280, 800)
    pixels_per_m: PosFloat = 2500.0
    fps: Annotated[int, Field(ge=10, le=240)] = 60
    colours: Colours = Colours()


class Lsl(_Strict):
    """Lab Streaming Layer (optional extra ``[lsl]``): with ``enabled`` the RT process publishes the 1 kHz state and
    a marker stream (experiment.rt.lsl)."""

    enabled: bool = False


# --------------------------------------------------------------------------------------------- conditions
class _ConditionBase(_Strict):
    id: ConditionId
    label: str = ""
    instructions: str | None = None  # None: procedure.instructions
    break_s: NonNegSeconds | None = None  # None: procedure.break_s
    questionnaires: list[InstrumentId] | None = None  # None: procedure.questionnaires
    envelope_N: ForceN | None = None  # None: peak force + envelope.human_N (Envelope)


class PulseSettings(_Strict):
    """Exp 1 disturbance (the keyword arguments of ``experiment.tasks.exp1.PulseTask``): pulses of ``shape``
    lasting ``pulse_s``; pulse k starts at ``first_onset_s + k interval_s + U(-jitter_s, jitter_s)``; along
    ``directions`` (``balanced``: +x -x +y -y equally often in a shuffled order, or an explicit list);
    ``n_pulses`` pulses, or as many as fit into ``duration_s``; ``settle_s`` after the last pulse."""

    shape: Literal["half_sine", "trapezoid", "raised_cosine"] = "half_sine"
    pulse_s: Annotated[float, Field(ge=0.01, le=10.0, allow_inf_nan=False)] = 0.4
    ramp_s: PosFloat | None = None  # trapezoid only; default pulse_s / 4
    interval_s: Annotated[float, Field(gt=0, le=600.0, allow_inf_nan=False)] = 3.0
    jitter_s: NonNegFloat = 0.0
    first_onset_s: NonNegSeconds | None = None  # default interval_s
    directions: Literal["balanced"] | Annotated[list[Literal["+x", "-x", "+y", "-y"]], Field(max_length=MAX_PULSES)] = (
        "balanced"
    )
    n_pulses: Annotated[int, Field(gt=0, le=MAX_PULSES)] | None = None
    duration_s: Seconds | None = None
    settle_s: NonNegSeconds = 1.0

    @model_validator(mode="after")
    def _consistent(self) -> PulseSettings:
        explicit = isinstance(self.directions, list)
        if explicit and not self.directions:
            raise ValueError("directions list must not be empty")
        if explicit and self.n_pulses is not None and self.n_pulses != len(self.directions):
            raise ValueError(f"n_pulses {self.n_pulses} disagrees with the {len(self.directions)} listed directions")
        if not explicit and self.n_pulses is None and self.duration_s is None:
            raise ValueError("give n_pulses, duration_s (s) or an explicit directions list")
        if self.ramp_s is not None:
            if self.shape != "trapezoid":
                raise ValueError(f"ramp_s only applies to shape: trapezoid (shape is {self.shape})")
            if self.ramp_s > self.pulse_s / 2:
                raise ValueError(f"ramp_s ({self.ramp_s:g} s) must be <= pulse_s/2 ({self.pulse_s / 2:g} s)")
        if self.interval_s - 2 * self.jitter_s < self.pulse_s:
            raise ValueError(
                f"interval_s - 2*jitter_s ({self.interval_s - 2 * self.jitter_s:g} s) must be >= pulse_s "
                f"({self.pulse_s:g} s) so pulses can never overlap"
            )
        if self.onset_s < self.jitter_s:
            raise ValueError(f"first_onset_s ({self.onset_s:g} s) must be >= jitter_s ({self.jitter_s:g} s)")
        if self.duration_s is not None and self.pulse_count() < 1:
            raise ValueError(f"duration_s ({self.duration_s:g} s) is too short for one pulse")
        if self.duration_s is not None and self.pulse_count() > MAX_PULSES:
            raise ValueError(f"duration_s ({self.duration_s:g} s) holds more than {MAX_PULSES} pulses")
        return self

    @property
    def onset_s(self) -> float:
        """Nominal onset of the first pulse (s after the condition starts)."""
        return self.interval_s if self.first_onset_s is None else self.first_onset_s

    def pulse_count(self) -> int:
        """Number of pulses (the listed directions, ``n_pulses``, or as many as surely fit into ``duration_s``)."""
        if isinstance(self.directions, list):
            return len(self.directions)
        if self.n_pulses is not None:
            return self.n_pulses
        assert self.duration_s is not None
        return int(math.floor((self.duration_s - self.onset_s - self.jitter_s - self.pulse_s) / self.interval_s)) + 1

    def task_params(self, peak_N: float) -> dict[str, Any]:
        """Keyword arguments for ``experiment.tasks.exp1.PulseTask`` (the seed is added by the caller)."""
        out: dict[str, Any] = {
            "peak_N": peak_N,
            "shape": self.shape,
            "pulse_s": self.pulse_s,
            "interval_s": self.interval_s,
            "jitter_s": self.jitter_s,
            "settle_s": self.settle_s,
            "first_onset_s": self.onset_s,
        }
        if isinstance(self.directions, list):
            out["sequence"] = list(self.directions)
        elif self.n_pulses is not None:
            out["n_pulses"] = self.n_pulses
        if self.duration_s is not None:
            out["duration_s"] = self.duration_s
        if self.ramp_s is not None:
            out["ramp_s"] = self.ramp_s
        return out


class PulseCondition(_ConditionBase):
    """One Exp 1 condition: the peak force (N) of the disturbance pulses; ``pulses`` replaces the default block."""

    peak_N: ForceN
    pulses: PulseSettings | None = None  # None: the protocol's pulses block


class TargetSettings(_Strict):
    """Exp 2 target circle (Fig. 10; the parameters of ``experiment.tasks.exp2.TargetTask``): ``n_targets``
    circles of radius ``target_radius_m`` on a circle of radius ``radius_m`` around the centre start circle
    (``centre_radius_m``); target k sits at angle 2 pi k / n from +x, counter-clockwise. A target not hit within
    ``timeout_s`` is a miss. ``first_target`` and ``direction`` (cw | ccw) are drawn per condition when
    ``random``."""

    n_targets: Annotated[int, Field(ge=2, le=64)] = 8
    radius_m: PosFloat = 0.06
    target_radius_m: PosFloat = 0.0075
    centre_radius_m: PosFloat = 0.006
    timeout_s: Annotated[float, Field(gt=0, le=600.0, allow_inf_nan=False)] = 10.0
    first_target: Literal["random"] | Annotated[int, Field(ge=0)] = "random"
    direction: Literal["random", "cw", "ccw"] = "random"
    return_to_centre: bool = True

    @model_validator(mode="after")
    def _geometry(self) -> TargetSettings:
        if isinstance(self.first_target, int) and self.first_target >= self.n_targets:
            raise ValueError(f"first_target {self.first_target} is not a target index 0..{self.n_targets - 1}")
        if self.radius_m + self.target_radius_m > WORKSPACE_HALF_M:
            raise ValueError(
                f"radius_m + target_radius_m = {self.radius_m + self.target_radius_m:g} m exceeds the workspace "
                f"half-range {WORKSPACE_HALF_M} m"
            )
        if self.radius_m - self.target_radius_m <= self.centre_radius_m:
            raise ValueError("targets overlap the centre circle: need radius_m - target_radius_m > centre_radius_m")
        chord = 2 * self.radius_m * math.sin(math.pi / self.n_targets)
        if chord <= 2 * self.target_radius_m:
            raise ValueError(
                f"neighbouring targets overlap: spacing {chord:g} m <= 2*target_radius_m {2 * self.target_radius_m:g} m"
            )
        return self

    def max_duration_s(self) -> float:
        """Upper bound of the condition duration without waiting at the centre (s): every target timing out."""
        return self.n_targets * self.timeout_s

    def task_params(self, first_target: int, direction: int) -> dict[str, Any]:
        """Keyword arguments for ``experiment.tasks.exp2.TargetTask`` given the drawn first target and direction
        (+1 counter-clockwise, -1 clockwise)."""
        return {
            "n_targets": self.n_targets,
            "radius_m": self.radius_m,
            "target_radius_m": self.target_radius_m,
            "centre_radius_m": self.centre_radius_m,
            "first_target": first_target,
            "direction": direction,
            "timeout_s": self.timeout_s,
            "return_to_centre": self.return_to_centre,
        }


class TargetCondition(_ConditionBase):
    """One Exp 2 condition: the MPC's peak-force bound, ``force_scale`` x identified force or ``force_N``."""

    force_scale: Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False)] | None = None
    force_N: ForceN | None = None
    targets: TargetSettings | None = None  # None: the protocol's targets block

    @model_validator(mode="after")
    def _one_force(self) -> TargetCondition:
        if (self.force_scale is None) == (self.force_N is None):
            raise ValueError("give exactly one of force_scale (x identified force) or force_N (absolute, N)")
        return self


# ----------------------------------------------------------------------------------------------- protocol
class _ProtocolBase(_Strict):
    schema_: Literal["phri-protocol/1"] = Field(alias="schema")
    experiment: str = Field(pattern=r"^[a-z][a-z0-9]{0,31}$")  # the BIDS session/task label (docs/data-layout.md)
    version: Annotated[int, Field(ge=1)]
    title: str = ""
    description: str = ""
    seed: Annotated[int, Field(ge=0, lt=2**63)]
    pilot: bool = False
    device: DeviceSettings = DeviceSettings()
    controller: dict[str, Any] = {}
    constraints: Constraints | None = None
    constraints_file: str | None = None
    order: OrderPolicy = OrderPolicy()
    procedure: Procedure = Procedure()
    stop_on: list[StopRule] = []
    display: Display = Display()
    lsl: Lsl = Lsl()
    envelope: Envelope = Envelope()
    simulated_participant: dict[str, Any] = {}  # handed to experiment.humans by `phri pilot`

    # set by the loader: the file, its text and the constraints actually in force (with provenance)
    _path: str = PrivateAttr(default="")
    _text: str = PrivateAttr(default="")
    _resolved: Constraints | None = PrivateAttr(default=None)
    _constraints_source: dict[str, Any] = PrivateAttr(default_factory=dict)

    # -- resolved views (what the runner uses) -------------------------------------------------------------
    @property
    def path(self) -> str:
        """The file this protocol was loaded from ("" when built in code)."""
        return self._path

    @property
    def text(self) -> str:
        """The exact YAML text (stored in session.json as the protocol copy)."""
        return self._text

    @property
    def sha256(self) -> str:
        """SHA-256 (hex) of the exact YAML text."""
        import hashlib

        return hashlib.sha256(self._text.encode("utf-8")).hexdigest()

    @property
    def resolved_constraints(self) -> Constraints | None:
        """Inline constraints, or those read from ``constraints_file`` by the loader."""
        return self._resolved if self._resolved is not None else self.constraints

    @property
    def constraints_source(self) -> dict[str, Any]:
        """Where the constraints came from: ``{"inline": true}`` or file path, sha256 and provenance."""
        return self._constraints_source or ({"inline": True} if self.constraints is not None else {})

    def condition(self, cid: str) -> PulseCondition | TargetCondition:
        """The condition with id ``cid``."""
        for c in self.conditions:  # type: ignore[attr-defined]
            if c.id == cid:
                return c
        raise KeyError(cid)

    def envelope_N(self, cid: str) -> float:
        """The condition's commanded-force envelope per axis (N): its ``envelope_N``, else ``min(device maximum,
        peak force + envelope.human_N)`` (:class:`Envelope`)."""
        c = self.condition(cid)
        if c.envelope_N is not None:
            return float(c.envelope_N)
        peak = float(self.peak_force_N(cid))  # type: ignore[attr-defined]
        return min(DEVICE_MAX_FORCE_N, peak + self.envelope.human_N)

    def instructions(self, cid: str) -> str:
        c = self.condition(cid)
        return self.procedure.instructions if c.instructions is None else c.instructions

    def break_s(self, cid: str) -> float:
        c = self.condition(cid)
        return self.procedure.break_s if c.break_s is None else c.break_s

    def questionnaires(self, cid: str) -> list[str]:
        c = self.condition(cid)
        return list(self.procedure.questionnaires if c.questionnaires is None else c.questionnaires)

    def all_questionnaires(self) -> list[str]:
        """Every instrument id used by some condition, in first-use order."""
        out: list[str] = []
        for c in self.conditions:  # type: ignore[attr-defined]
            for q in self.questionnaires(c.id):
                if q not in out:
                    out.append(q)
        return out


class PulsesProtocol(_ProtocolBase):
    """Experiment 1 (Sec. V.B): disturbance pulses, the participant keeps the handle at the centre."""

    task: Literal["pulses"]
    task_name: ClassVar[str] = "exp1"  # the ``experiment`` argument of experiment.tasks.base.make_task
    pulses: PulseSettings
    conditions: list[PulseCondition] = Field(min_length=1, max_length=MAX_CONDITIONS)

    def pulses_for(self, cid: str) -> PulseSettings:
        c = self.condition(cid)
        assert isinstance(c, PulseCondition)
        return c.pulses or self.pulses

    def peak_force_N(self, cid: str) -> float:
        c = self.condition(cid)
        assert isinstance(c, PulseCondition)
        return c.peak_N


class TargetsProtocol(_ProtocolBase):
    """Experiment 2 (Sec. V.C): the target-circle game under the MPC with the condition's peak-force bound."""

    task: Literal["targets"]
    task_name: ClassVar[str] = "exp2"  # the ``experiment`` argument of experiment.tasks.base.make_task
    targets: TargetSettings
    conditions: list[TargetCondition] = Field(min_length=1, max_length=MAX_CONDITIONS)

    def targets_for(self, cid: str) -> TargetSettings:
        c = self.condition(cid)
        assert isinstance(c, TargetCondition)
        return c.targets or self.targets

    def peak_force_N(self, cid: str) -> float:
        """The condition's peak-force bound (N): ``force_N`` or ``force_scale`` x the identified force."""
        c = self.condition(cid)
        assert isinstance(c, TargetCondition)
        if c.force_N is not None:
            return c.force_N
        cons = self.resolved_constraints
        if cons is None:  # only before the loader resolved constraints_file
            raise ValueError("constraints not resolved yet (load the protocol with load_protocol)")
        assert c.force_scale is not None
        return c.force_scale * cons.force_N

    def controller_for(self, cid: str) -> dict[str, Any]:
        """The controller mapping for condition ``cid`` (for ``ChainConfig.from_dict``): the protocol's
        ``controller`` with the MPC bounds set from the condition's peak force (``u_min/u_max = -/+ F``) and
        the constraints' velocity (``v_min/v_max``) and acceleration (``a_max``)."""
        import copy

        out = copy.deepcopy(self.controller)
        cons = self.resolved_constraints
        assert cons is not None
        f = self.peak_force_N(cid)
        mpc = dict(out.get("mpc") or {})
        mpc.update(u_min=-f, u_max=f, v_min=-cons.velocity_mps, v_max=cons.velocity_mps, a_max=cons.acceleration_mps2)
        out["mpc"] = mpc
        return out


Protocol = Annotated[PulsesProtocol | TargetsProtocol, Field(discriminator="task")]
TASKS = {"pulses": PulsesProtocol, "targets": TargetsProtocol}
EXPERIMENT_TASK = {"exp1": "pulses", "exp2": "targets"}  # the paper's experiments and their task
