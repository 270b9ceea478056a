"""The session walker shared by ``phri run`` and ``phri pilot``.

Per participant (:class:`SessionRunner`):

1. open the study tree (pilot or real, refusing the other kind) and create the session, or ``--resume`` it
   (stored order and draws, protocol hash checked); the draws are written to ``session.json`` before the first
   condition;
2. for each condition in the drawn order that is not completed: instructions / break / wait for the
   experimenter, then the condition itself on an *executor*: the real-time process
   (:class:`RTExecutor`, ``phri run``) or the same objects in virtual time in this process
   (:class:`VirtualExecutor`, ``phri pilot``). The task's events and the supervisor's faults are appended to
   ``events.tsv`` as they arrive (onsets shifted to session time);
3. the experience summary from the recorded trace (:func:`experiment.protocol.summary.summarize_trace`),
   the questionnaires (screen, terminal, a scripted answers file or the simulated participant's response
   model), the ratings appended, then ``finish_condition`` (fsync of events and ratings, timing statistics
   and summary into ``session.json``);
4. the stop rules (Exp 1: "too high" ends the experiment, remaining conditions ``skipped``).

A condition stays ``running`` in ``session.json`` until its ratings are written, so a kill at any moment
before that makes it ``interrupted`` on resume and it is run again as a new attempt (new trace file). SIGINT and
SIGTERM latch the e-stop (zero force on the next tick), the condition ends ``aborted`` with the reason and the
session is closed ``aborted`` (the caller exits 130 / 143). A supervisor fault ends the condition and the
session ``faulted`` with the cause (exit 1); ``--resume`` continues.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from experiment.errors import UserError
from experiment.humans.participant import BoundTask, Participant, make_human
from experiment.protocol.answers_file import ScriptedAnswers, answers_from_values, presentation_of
from experiment.protocol.console import Console
from experiment.protocol.executors import Sink
from experiment.protocol.instruments import Instrument, load_instrument
from experiment.protocol.ordering import ConditionDraw, Draws, draw, task_params
from experiment.protocol.plausibility import protocol_warnings, trace_warnings
from experiment.protocol.runsheet import brief, build_runsheet, format_runsheet
from experiment.protocol.schema import PulsesProtocol, TargetsProtocol
from experiment.protocol.signals import Interrupted, Signals
from experiment.protocol.summary import json_safe, summarize_trace
from experiment.rt.clock import PERIOD_S
from experiment.rt.process import RTError
from experiment.rt.rig import ConditionSpec
from experiment.rt.supervisor import fault_name
from experiment.storage.session import Session, StudyTree
from experiment.storage.timeseries import read_timeseries
from experiment.ui.answers import Answer, Presentation
from experiment.ui.render import END_MESSAGE, PAUSE, READY_FOOTER, STOP_MESSAGE, WELCOME_TITLE, block_title

AnyProtocol = PulsesProtocol | TargetsProtocol
Event = tuple[float, float, str, dict[str, Any]]


# ------------------------------------------------------------------------------------------------ runner
def condition_limits(protocol: AnyProtocol, cd: ConditionDraw) -> dict[str, float]:
    """``ControlChain.set_limits`` keywords of a condition (Exp 2: force, velocity, acceleration bounds)."""
    if isinstance(protocol, TargetsProtocol):
        cons = protocol.resolved_constraints
        if cons is None:
            raise UserError(f"{protocol.path}: constraints: not resolved (need constraints or constraints_file)")
        return {
            "force_N": float(cd.peak_force_N),
            "velocity_mps": float(cons.velocity_mps),
            "acceleration_mps2": float(cons.acceleration_mps2),
        }
    return {}


def chain_config(protocol: AnyProtocol, cid: str) -> dict[str, Any]:
    """The controller mapping for ``ChainConfig.from_dict`` (Exp 2 with the condition's MPC bounds)."""
    if isinstance(protocol, TargetsProtocol):
        return protocol.controller_for(cid)
    return dict(protocol.controller)


def duration_cap_s(protocol: AnyProtocol, task_params_: dict[str, Any]) -> float:
    """Safety cap on a condition's length (s): the task normally ends it much earlier."""
    if isinstance(protocol, PulsesProtocol):
        from experiment.tasks.exp1 import PulseTask

        return PulseTask(**task_params_).duration_s + 5.0
    n, timeout = task_params_["n_targets"], task_params_["timeout_s"]
    return 2.0 * n * timeout + 30.0


class SessionRunner:
    """Walk one participant's session (see the module docstring). ``executor`` is an :class:`RTExecutor` or a
    :class:`VirtualExecutor`; ``answer`` decides who answers the questionnaires."""

    def __init__(
        self,
        protocol: AnyProtocol,
        tree: StudyTree,
        participant: str,
        executor: Any,
        console: Console,
        signals: Signals,
        resume: bool = False,
        scripted: ScriptedAnswers | None = None,
        sim: Participant | None = None,
        display: Any = None,
        virtual: bool = False,
        extra: Mapping[str, Any] | None = None,
        stdin: Any = None,
        stdout: Any = None,
        sim_handle: bool = True,
        sim_answers: bool = True,
        demographics: Mapping[str, Any] | None = None,
    ) -> None:
        self.p, self.tree, self.pid = protocol, tree, participant
        self.sim_handle = sim is not None and sim_handle  # the simulated human pushes the handle
        self.sim_answers = sim is not None and sim_answers  # the response model answers (unless scripted)
        self.kind = participant_kind(self.sim_handle, scripted is not None or self.sim_answers)
        self.demographics = dict(demographics or {})
        self.executor, self.console, self.signals = executor, console, signals
        self.resume, self.scripted, self.sim, self.display = resume, scripted, sim, display
        self.virtual = virtual
        self.extra = dict(extra or {})
        self.stdin, self.stdout = stdin, stdout
        self.session: Session = None  # type: ignore[assignment]
        self.sheet: dict[str, Any] = {}  # condition id -> its run sheet row
        self.vt = 0.0  # virtual session time (s), pilot only
        self.running_cid: str | None = None
        self.on_condition: Callable[[str, str], None] | None = None  # (condition id, status) after each one
        self.experiences: dict[str, dict[str, Any]] = {}  # simulated participant: what the responses answered from

    # -- helpers ---------------------------------------------------------------------------------------------
    def clock(self) -> float:
        return self.vt if self.virtual else self.session.clock()

    def stop_request(self) -> str | None:
        return self.signals.reason

    def _open(self) -> Draws:
        p = self.p
        if self.resume:
            self.session = Session.resume(self.tree, self.pid, p.experiment, protocol_sha256=p.sha256, kind=self.kind)
            draws = Draws.from_dict(self.session.draws)
            self.sheet = {r.condition: r for r in build_runsheet(p, self.pid, draws).rows}
            self.console.say(
                f"resuming {self.session.dir}: next condition {self.session.next_condition} of {len(draws.order)} "
                f"(order {' '.join(draws.order)})"
            )
            return draws
        draws = draw(p, self.pid)
        controllers = {c.id: chain_config(p, c.id) for c in p.conditions}
        limits = {cd.condition: condition_limits(p, cd) for cd in draws.conditions}
        extra = {
            "mode": "pilot" if self.virtual else "run",
            "constraints": (
                None
                if p.resolved_constraints is None
                else {**p.resolved_constraints.model_dump(), "source": p.constraints_source}
            ),
            "controller": controllers,
            "limits": limits,
            "envelope_N": {c.id: p.envelope_N(c.id) for c in p.conditions},
            "period_s": PERIOD_S,
            **self.extra,
        }
        if self.sim is not None:
            extra["simulated_participant"] = {
                "seed": self.sim.seed,
                "handle": self.sim_handle,
                "answers": self.sim_answers and self.scripted is None,
                **self.sim.params.as_dict(),
            }
        # the listed conditions with their resolved peak force (Exp 2: force_scale x the identified force), which the
        # analysis and the figures read (docs/data-layout.md)
        key = "force_N" if p.task == "targets" else "peak_N"
        conditions = [{**c.model_dump(exclude_none=True), "id": c.id, key: p.peak_force_N(c.id)} for c in p.conditions]
        self.session = Session.create(
            self.tree,
            self.pid,
            p.experiment,
            p.text,
            p.sha256,
            draws.to_dict(),
            conditions=conditions,
            extra=extra,
            kind=self.kind,
            demographics=self.demographics,
        )
        self.sheet = {r.condition: r for r in build_runsheet(p, self.pid, draws).rows}
        if self.virtual:
            self.session.clock = self.clock  # type: ignore[method-assign]  # session time = simulated time
        return draws

    # -- the walk --------------------------------------------------------------------------------------------
    def run(self) -> tuple[str, str | None]:
        """Run the session; returns (status, reason): completed | aborted | faulted. However it ends, the
        participant's screen then says so (:data:`STOP_MESSAGE` / :data:`END_MESSAGE`, an event records it)."""
        draws = self._open()
        s = self.session
        try:
            if not self.resume:
                for w in protocol_warnings(self.p):
                    self.warn(w)
            if not self.resume and self.p.procedure.welcome and not self.virtual:
                # a neutral title: the protocol's title names the study's aim, which the participant must not read
                self._screen("instructions", title=WELCOME_TITLE, text=self.p.procedure.welcome, footer=READY_FOOTER)
                with self.signals.interruptible():
                    self.console.wait_for_experimenter("welcome shown")
            first = True
            for cid in draws.order:
                c = s.condition(cid)
                if c["status"] in ("completed", "skipped"):
                    continue
                cd = draws.for_condition(cid)
                self.signals.check()
                self._before(cd, first)
                first = False
                status, reason = self._condition(cd)
                if self.on_condition is not None:
                    self.on_condition(cid, status)
                if status != "completed":
                    self._end(status, reason)
                    return status, reason
                stop = self._stop_rule(cid)
                if stop is not None:
                    s.event("stop_rule", condition_id=cid, details={"rule": stop})
                    s.skip_remaining(stop)
                    self._end("completed", stop)
                    return "completed", stop
            self._end("completed", None)
            return "completed", None
        except Interrupted as exc:
            self._abort(exc.reason)
            return "aborted", exc.reason
        except RTError as exc:  # the RT process died or stopped answering: it fails closed on its own
            reason = f"RT process: {exc}"
            self._abort(reason, status="faulted")
            return "faulted", reason
        except BaseException as exc:
            reason = f"{type(exc).__name__}: {exc}"
            self._abort(reason, status="faulted")
            raise

    def _abort(self, reason: str, status: str = "aborted") -> None:
        s = self.session
        if s is None or not s.writable:
            return
        s.release_reserve()  # a full disk (the usual cause here) still takes the closing "faulted" session.json
        if self.running_cid is not None:
            with contextlib.suppress(Exception):
                s.finish_condition(self.running_cid, status, reason=reason, onset_s=self.clock())
        with contextlib.suppress(Exception):
            self._end(status, reason)

    def _end(self, status: str, reason: str | None) -> None:
        """Close the session; first the participant's screen says it ended (a fault, an abort, the e-stop or a
        stop rule: :data:`STOP_MESSAGE`; all conditions done: :data:`END_MESSAGE`), recorded in events.tsv."""
        if not self.virtual:
            text = END_MESSAGE if status == "completed" and reason is None else STOP_MESSAGE
            self._screen("text", title="", text=text)
            self.session.event("participant_message", details={"text": text, "display": self.display is not None})
        self.session.close(status, reason)

    def _screen(self, screen: str, **fields: Any) -> None:
        if self.display is not None:
            self.display.show(screen, **fields)

    def _before(self, cd: ConditionDraw, first: bool) -> None:
        p, cid, s = self.p, cd.condition, self.session
        pause = p.break_s(cid)
        attempt = len(s.condition(cid)["attempts"]) + 1  # the attempt the break precedes
        if not first and pause > 0:
            onset = self.clock()
            if self.virtual:
                self.vt += pause
                waited = pause
            else:
                self._screen("pause", **PAUSE)
                with self.signals.interruptible():
                    waited = self.console.countdown(pause)
            s.event(
                "break",
                onset_s=onset,
                duration_s=waited,
                condition_id=cid,
                attempt=attempt,
                details={"planned_s": pause, "ended_early": waited < pause - 0.5},
            )
        text = p.instructions(cid)
        self._screen("instructions", title=block_title(cd.index, len(p.conditions)), text=text, footer=READY_FOOTER)
        row = self.sheet[cid]
        if not self.virtual:
            self.console.say(f"next [{cd.index}/{len(p.conditions)}]: {brief(row)} (attempt {attempt})")
        if p.procedure.wait_for_experimenter and not self.virtual:
            with self.signals.interruptible():
                self.console.wait_for_experimenter("participant ready?")

    def _spec(self, cd: ConditionDraw, stem: Path, attempt: int) -> ConditionSpec:
        p, cid = self.p, cd.condition
        params = task_params(p, cd)
        human = make_human(p, self.sim, cid, PERIOD_S) if self.sim_handle else None
        where = f"{p.path}: conditions[{[c.id for c in p.conditions].index(cid)}]"
        limits = condition_limits(p, cd)
        meta = {
            **self.session.trace_meta(cid),
            "attempt": attempt,
            "protocol_sha256": p.sha256,
            "task": p.task_name,
            "task_params": params,
            "controller": chain_config(p, cid),
            "limits": limits,
            "envelope_N": p.envelope_N(cid),
            "device": self.extra.get("device", {}),
        }
        return ConditionSpec(
            condition=cd.index,
            name=cid,
            trace=str(stem),
            meta=meta,
            limits=dict(limits),
            envelope_N=p.envelope_N(cid),
            task=BoundTask(p.task_name, params, human, where),
            human=human,
            duration_s=duration_cap_s(p, params),
            virtual=self.virtual,
        )

    def _condition(self, cd: ConditionDraw) -> tuple[str, str | None]:
        """Run one condition, its questionnaires and ratings; returns (status, reason) of the condition."""
        p, s, cid = self.p, self.session, cd.condition
        stem = s.start_condition(cid, onset_s=self.clock())
        self.running_cid = cid
        attempt = len(s.condition(cid)["attempts"])
        spec = self._spec(cd, stem, attempt)
        sink = Sink(self, cid)
        label = f"[{cd.index}/{len(p.conditions)}] {cid}"
        self.console.say(f"{label}: running (peak force {cd.peak_force_N:g} N) -> {stem.name}")
        if isinstance(p, TargetsProtocol):
            t = p.targets_for(cid)
            geo = {k: getattr(t, k) for k in ("n_targets", "radius_m", "target_radius_m", "centre_radius_m")}
            self._screen("game", geometry=geo, caption="")
        else:
            self._screen("exp1", caption="")
        if self.virtual:
            run = self.executor.run_condition(spec, sink, self.vt)
            self.vt += run.summary["ticks"] * PERIOD_S
        else:
            run = self.executor.run_condition(spec, sink, label, s.clock)
        self._screen("blank")
        timing = {k: v for k, v in run.summary.items() if k != "events"}
        trace = read_timeseries(stem)
        self._trace, self._events = trace, run.events
        limits = spec.limits
        summary = json_safe(
            summarize_trace(trace, run.events, limits.get("force_N"), limits.get("velocity_mps"))
            if len(trace)
            else {"samples": 0}
        )
        end = self.clock()
        if run.stop_cause is not None:
            reason = run.stop_cause
            status = "aborted"
            s.finish_condition(cid, status, timing=timing, reason=reason, summary=summary, onset_s=end)
            self.running_cid = None
            if self.signals.reason is None:  # the experimenter's e-stop, not a signal
                return status, reason
            raise Interrupted(reason, self.signals.signum)
        if timing.get("fault"):
            reason = f"fault {fault_name(int(timing['fault']))}: {timing.get('fault_cause', '')}"
            s.finish_condition(cid, "faulted", timing=timing, reason=reason, summary=summary, onset_s=end)
            self.running_cid = None
            self.console.say(f"{label}: FAULT - {reason}")
            return "faulted", reason
        self.console.say(
            f"{label}: done in {summary.get('duration_s', 0):.1f} s; peak |f| {summary.get('peak_force_N', 0):.1f} N"
            + (f", hits {summary['hits']}, misses {summary['misses']}" if isinstance(p, TargetsProtocol) else "")
        )
        for w in trace_warnings(trace, run.events):
            self.warn(w, cid)
        answers = self._questionnaires(cd, summary)
        self._echo(label, cid, answers)
        for a in answers:
            shown = dict(a.shown)
            if a.history:
                shown["history"] = [[round(t, 4), v] for t, v in a.history]
            s.rating(cid, a.instrument, a.item, a.value, shown=shown, rt_s=a.rt_s)
        s.finish_condition(cid, "completed", timing=timing, summary=summary, onset_s=self.clock())
        self.running_cid = None
        self._last_answers = {(a.instrument, a.item): a.value for a in answers}
        return "completed", None

    def warn(self, text: str, cid: str | None = None) -> None:
        """A plausibility warning: shown to the experimenter and recorded (``plausibility`` event)."""
        self.console.say(f"WARNING: {text}")
        self.session.event("plausibility", condition_id=cid, details={"warning": text})

    def _echo(self, label: str, cid: str, answers: list[Answer]) -> None:
        """Tell the experimenter every answer (the stop rule depends on them) and record skipped items."""
        by: dict[str, list[Answer]] = {}
        for a in answers:
            by.setdefault(a.instrument, []).append(a)
        for qid, items in by.items():
            vals = " ".join(f"{a.item}={'skipped' if a.value is None else f'{a.value:g}'}" for a in items)
            self.console.say(f"{label}: {qid}: {vals}")
            skipped = [a.item for a in items if a.value is None]
            if skipped:
                self.session.event("items_skipped", condition_id=cid, details={"instrument": qid, "items": skipped})

    def _questionnaires(self, cd: ConditionDraw, summary: Mapping[str, Any]) -> list[Answer]:
        """Collect every questionnaire's answers of the condition (written only when all are in)."""
        p, s, cid = self.p, self.session, cd.condition
        out: list[Answer] = []
        model: dict[str, dict[str, Any]] | None = None
        for qid in p.questionnaires(cid):
            inst = load_instrument(qid)
            pres = presentation_of(cd, qid, inst)
            s.event("questionnaire_start", onset_s=self.clock(), condition_id=cid, details={"instrument": qid})
            if self.scripted is not None:
                out += answers_from_values(inst, pres, self.scripted.values(self.pid, cid, inst), "scripted")
            elif self.sim_answers:
                if model is None:
                    model = self._model_answers(cd, summary)
                out += answers_from_values(inst, pres, model.get(qid, {}), "simulated")
            else:
                out += self._ask(inst, pres)
            s.event("questionnaire_end", onset_s=self.clock(), condition_id=cid, details={"instrument": qid})
        return out

    def _model_answers(self, cd: ConditionDraw, summary: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
        from experiment.humans.experience import condition_experience
        from experiment.humans.population import participant_rng
        from experiment.humans.responses import respond_exp1, respond_exp2

        sp = self.sim
        assert sp is not None
        rng = participant_rng(sp.seed, self.pid, self.p.experiment, cd.condition, "responses")
        exp = condition_experience(self.p.experiment, summary, self._trace, self._events)
        self.experiences[cd.condition] = exp
        respond = respond_exp1 if isinstance(self.p, PulsesProtocol) else respond_exp2
        return respond(exp, sp.params, rng, sp.config)

    def _ask(self, inst: Instrument, pres: Presentation) -> list[Answer]:
        from experiment.ui.terminal import ask_terminal

        with self.signals.interruptible():
            if self.display is not None:
                got = self.display.ask(inst, pres)
                if got is not None:
                    return list(got["answers"])
                for e in self.display.events:
                    self.session.event("display_died", details=e)
                self.display.events.clear()
                self.console.say("display process died: questionnaire on the terminal")
                self.display = None
            return ask_terminal(inst, pres, stdin=self.stdin, stdout=self.stdout)

    def _stop_rule(self, cid: str) -> str | None:
        answers = getattr(self, "_last_answers", {})
        for r in self.p.stop_on:
            v = answers.get((r.instrument, r.item))
            if v is not None and any(math.isclose(v, x) for x in r.values):
                return f"stop rule: {r.instrument}.{r.item} = {v:g} in condition {cid} -> {r.action}"
        return None


def participant_kind(simulated_handle: bool, simulated_answers: bool) -> str:
    """``person`` | ``simulated_handle`` | ``simulated_answers`` | ``simulated`` (both): who held the handle and
    who answered (scripted answers count as simulated: no person answered)."""
    if simulated_handle and simulated_answers:
        return "simulated"
    if simulated_handle:
        return "simulated_handle"
    return "simulated_answers" if simulated_answers else "person"


def runsheet_text(protocol: AnyProtocol, participant: str, draws: Draws | None = None) -> str:
    """The run sheet the console shows before the first condition."""
    return format_runsheet(build_runsheet(protocol, participant, draws))


def jsonable(obj: Any) -> Any:
    """Round-trip through JSON (numpy scalars to floats) for session.json extras."""
    return json.loads(json.dumps(obj, default=lambda o: o.item() if isinstance(o, np.generic) else str(o)))
