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
from typing import Annotated, Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, model_validator

SCHEMA = "phri-protocol/1"

WORKSPACE_HALF_M = 0.15  # the device's workspace half-range per axis (m), experiment.devices.base.DeviceSpec
CAN_BITRATES = (10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000, 1_000_000)
DIRECTIONS = ("+x", "-x", "+y", "-y")

PosFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Colour = Annotated[str, Field(pattern=r"^#[0-9a-fA-F]{6}$")]
ConditionId = Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9-]{0,15}$")]
InstrumentId = Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]*$")]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_default=True)


# ----------------------------------------------------------------------------------------------------- device
class SimSettings(_Strict):
    """The simulated device's sensor noise (std) and the offset added to the drawn device seed."""

    force_noise_N: NonNegFloat = 0.05
    pos_noise_m: NonNegFloat = 1e-6
    vel_noise_mps: NonNegFloat = 1e-4
    seed_offset: int = Field(default=0, ge=0)


class CanSettings(_Strict):
    """python-can bus settings of the real device (``can.Bus(interface=..., channel=..., bitrate=...)``)."""

    interface: str = Field(default="socketcan", min_length=1)
    channel: str = Field(default="can0", min_length=1)
    bitrate: int = 1_000_000

    @model_validator(mode="after")
    def _bitrate(self) -> CanSettings:
        if self.bitrate not in CAN_BITRATES:
            raise ValueError(f"bitrate must be one of {list(CAN_BITRATES)} bit/s, got {self.bitrate}")
        return self


class DeviceSettings(_Strict):
    backend: Literal["sim", "can"] = "sim"
    sim: SimSettings = SimSettings()
    can: CanSettings = CanSettings()


# ------------------------------------------------------------------------------------------------ constraints
class Constraints(_Strict):
    """Peak interaction force (N), velocity (m/s) and acceleration (m/s^2) bounds (paper: 12.5, 0.6, 0.3)."""

    force_N: PosFloat
    velocity_mps: PosFloat
    acceleration_mps2: PosFloat


class ConstraintsFile(Constraints):
    """The ``phri-constraints/1`` file written by ``phri identify``."""

    format: Literal["phri-constraints/1"]
    provenance: dict[str, Any] | str
    rule: dict[str, Any] | None = None  # how identify derived the limits (analysis.identify)
    per_condition: list[Any] | None = None


# ------------------------------------------------------------------------------------------------ procedure
class Procedure(_Strict):
    """What happens around every condition; a condition may override ``instructions``/``break_s``/questionnaires."""

    welcome: str = ""
    instructions: str = ""
    break_s: NonNegFloat = 0.0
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
    """The participant display: window or fullscreen on ``screen``, ``resolution`` in px, ``pixels_per_m``."""

    enabled: bool = True
    mode: Literal["window", "fullscreen"] = "window"
    screen: int = Field(default=0, ge=0)
    resolution: tuple[Annotated[int, Field(ge=320, le=16384)], Annotated[int, Field(ge=240, le=16384)]] = (1280, 800)
    pixels_per_m: PosFloat = 2500.0
    fps: Annotated[int, Field(ge=10, le=240)] = 60
    colours: Colours = Colours()


# --------------------------------------------------------------------------------------------- conditions
class _ConditionBase(_Strict):
    id: ConditionId
    label: str = ""
    instructions: str | None = None  # None: procedure.instructions
    break_s: NonNegFloat | None = None  # None: procedure.break_s
    questionnaires: list[InstrumentId] | None = None  # None: procedure.questionnaires


class PulseSettings(_Strict):
    """Exp 1 disturbance (the keyword arguments of ``experiment.tasks.exp1.PulseTask``): pulses of ``shape``
    lasting ``pulse_s``; pulse k starts at ``first_onset_s + k interval_s + U(-jitter_s, jitter_s)``; along
    ``directions`` (``balanced``: +x -x +y -y equally often in a shuffled order, or an explicit list);
    ``n_pulses`` pulses, or as many as fit into ``duration_s``; ``settle_s`` after the last pulse."""

    shape: Literal["half_sine", "trapezoid", "raised_cosine"] = "half_sine"
    pulse_s: PosFloat = 0.4
    ramp_s: PosFloat | None = None  # trapezoid only; default pulse_s / 4
    interval_s: PosFloat = 3.0
    jitter_s: NonNegFloat = 0.0
    first_onset_s: NonNegFloat | None = None  # default interval_s
    directions: Literal["balanced"] | list[Literal["+x", "-x", "+y", "-y"]] = "balanced"
    n_pulses: Annotated[int, Field(gt=0)] | None = None
    duration_s: PosFloat | None = None
    settle_s: NonNegFloat = 1.0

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

    peak_N: PosFloat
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
    timeout_s: PosFloat = 10.0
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

    force_scale: PosFloat | None = None
    force_N: PosFloat | None = None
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
    conditions: list[PulseCondition] = Field(min_length=1)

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
    conditions: list[TargetCondition] = Field(min_length=1)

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
