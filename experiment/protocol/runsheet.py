"""The run sheet of one participant: what will happen, condition by condition, with every drawn value.

Exp 1 rows carry the exact pulse schedule (built by ``experiment.tasks.exp1.PulseTask`` from the drawn seed),
so the printed durations are those the run will have; Exp 2 rows carry the first target, the direction and the
longest possible duration (every target timing out).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from experiment.errors import UserError
from experiment.protocol.ordering import Draws, draw, task_params
from experiment.protocol.schema import PulsesProtocol, TargetsProtocol


@dataclass
class SheetRow:
    index: int
    condition: str
    label: str
    peak_force_N: float
    duration_s: float  # Exp 1: exact; Exp 2: upper bound
    break_s: float  # the break after this condition (s): the next condition's break_s; 0 after the last
    questionnaires: list[str]
    instructions: str
    n_pulses: int | None = None
    directions: list[str] = field(default_factory=list)
    first_target: int | None = None
    direction: str | None = None
    n_targets: int | None = None
    timeout_s: float | None = None


@dataclass
class RunSheet:
    protocol: str
    sha256: str
    experiment: str
    participant: str
    pilot: bool
    policy: str
    order: list[str]
    rows: list[SheetRow]
    stop_on: list[str]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def total_s(self) -> float:
        """Condition time plus breaks (s), excluding questionnaires and instructions."""
        return sum(r.duration_s + r.break_s for r in self.rows)


def build_runsheet(
    protocol: PulsesProtocol | TargetsProtocol, participant: str, draws: Draws | None = None
) -> RunSheet:
    """The run sheet of ``participant`` (``draws`` default to :func:`experiment.protocol.ordering.draw`)."""
    from experiment.tasks.base import make_task

    draws = draws or draw(protocol, participant)
    rows = []
    for k, cd in enumerate(draws.conditions):
        cid = cd.condition
        nxt = draws.conditions[k + 1].condition if k + 1 < len(draws.conditions) else None
        c = protocol.condition(cid)
        where = f"{protocol.path}: conditions[{[x.id for x in protocol.conditions].index(cid)}]"
        row = SheetRow(
            index=cd.index,
            condition=cid,
            label=c.label,
            peak_force_N=cd.peak_force_N,
            duration_s=0.0,
            break_s=0.0 if nxt is None else protocol.break_s(nxt),  # the runner breaks before all but the first
            questionnaires=[q.instrument for q in cd.questionnaires],
            instructions=protocol.instructions(cid),
        )
        task = make_task(protocol.task_name, task_params(protocol, cd), where=where)
        if isinstance(protocol, PulsesProtocol):
            sched = task.schedule()  # type: ignore[attr-defined]
            row.n_pulses = len(sched)
            row.directions = [p["direction"] for p in sched]
            row.duration_s = float(task.duration_s)  # type: ignore[attr-defined]
        else:
            t = protocol.targets_for(cid)
            row.first_target, row.direction = cd.first_target, cd.direction
            row.n_targets, row.timeout_s = t.n_targets, t.timeout_s
            row.duration_s = t.max_duration_s()
        rows.append(row)
    stop = [f"{r.instrument}.{r.item} in {[f'{v:g}' for v in r.values]} -> {r.action}" for r in protocol.stop_on]
    return RunSheet(
        protocol=protocol.path,
        sha256=protocol.sha256,
        experiment=protocol.experiment,
        participant=participant,
        pilot=protocol.pilot,
        policy=draws.policy,
        order=list(draws.order),
        rows=rows,
        stop_on=stop,
    )


def format_runsheet(sheet: RunSheet) -> str:
    """Plain-text run sheet for the experimenter."""
    head = [
        f"run sheet  {sheet.experiment}  participant {sheet.participant}{'  [PILOT]' if sheet.pilot else ''}",
        f"protocol   {sheet.protocol}  sha256 {sheet.sha256[:16]}",
        f"order      {' '.join(sheet.order)}  ({sheet.policy})",
    ]
    if sheet.stop_on:
        head.append(f"stop on    {'; '.join(sheet.stop_on)}")
    lines = [*head, ""]
    for r in sheet.rows:
        label = f" ({r.label})" if r.label else ""
        lines.append(f"{r.index:2d}. condition {r.condition}{label}: peak force {r.peak_force_N:g} N")
        if r.n_pulses is not None:
            seq = " ".join(r.directions[:8]) + (" ..." if len(r.directions) > 8 else "")
            lines.append(f"    {r.n_pulses} pulses, {r.duration_s:.1f} s; directions {seq}")
        else:
            way = {"cw": "clockwise", "ccw": "counter-clockwise"}.get(r.direction or "", "?")
            lines.append(
                f"    {r.n_targets} targets, first target {r.first_target}, {way}; timeout {r.timeout_s:g} s "
                f"(<= {r.duration_s:.0f} s)"
            )
        q = ", ".join(r.questionnaires) or "none"
        after = f"break {r.break_s:g} s" if r.index < len(sheet.rows) else "end of the session"
        lines.append(f"    then: questionnaires {q}; {after}")
    lines += ["", f"total      {sheet.total_s / 60:.1f} min of conditions and breaks (+ questionnaires)"]
    return "\n".join(lines)


def brief(row: SheetRow) -> str:
    """One line to tell the participant and the experimenter what comes next: label, force, first target and
    direction (Exp 2) or pulse count (Exp 1)."""
    label = f" ({row.label})" if row.label else ""
    text = f"condition {row.condition}{label}, peak force {row.peak_force_N:g} N"
    if row.first_target is not None:
        way = {"cw": "clockwise", "ccw": "counter-clockwise"}.get(row.direction or "", "?")
        return f"{text}, first target {row.first_target}, {way}"
    return f"{text}, {row.n_pulses} pulses"


def check_runsheet(protocol: PulsesProtocol | TargetsProtocol, participant: str) -> RunSheet:
    """Build the run sheet, turning a task's complaint into a UserError naming the protocol."""
    try:
        return build_runsheet(protocol, participant)
    except (ValueError, TypeError) as exc:
        raise UserError(f"{protocol.path}: {exc}") from exc
