"""``phri bench crash --kills N --seed S``: kill headless ``phri run`` sessions with SIGKILL and prove no data is lost.

The harness (issue 7, "Crash and kill") drives the real path: ``phri run`` in a subprocess with the simulated
device, the simulated participant and a scripted answers file (its own short Exp 1 protocol, written into the work
folder), the RT process, the recorder and the session storage. It kills the run at a seeded random moment, either

- ``group``: the whole process group (protocol process, RT process, resource tracker) at once, the harshest case
  for the data: the recorder's block in memory is lost; or
- ``protocol``: the protocol process only; the orphaned RT process must notice, zero the force, flush and exit; or
- ``rt``: the RT process only (after it is up); the protocol process must notice (pipe EOF), end the session
  ``faulted`` with the cause and exit on its own within ``RT_NOTICE_S``,

then checks, after every kill:

1. nothing outside the session folder changed (sha256 of every other file of the study tree before and after;
   ``participants.tsv`` may only have gained this participant's row);
2. ``session.json`` parses and its statuses agree with the files: a completed condition has its trace with
   ``rows = timing.rows`` and ``rows + skipped deadlines = duration x 1 kHz`` (last tick index), its events
   (``condition_start``, one ``pulse`` per pulse, questionnaire start/end, ``condition_end``) and its ratings (the
   scripted values); a pending condition has no trace and no ratings; the interrupted condition's trace reads up
   to its last flushed block;
3. the samples lost in the interrupted condition: the last tick the RT loop published in shared memory (read from
   the block after the kill) minus the last tick on disk; must be <= 1000 (1 s of 1 kHz data);
4. files written before are unchanged (traces byte-identical, TSVs only grown, completed conditions kept);
5. ``analysis.load.load_sessions(tree, "exp1")`` reads the tree (it is a real, non-pilot tree);

6. no shared-memory block (``/dev/shm/phri_*``: the loop's shared state, and with ``--device can`` the emulated
   device's status and fault switches) of a harness run is left at the end: the survivor or the next start released
   it (:func:`experiment.shm.release_stale`); and no process of the run outlives it (the emulated device's process
   only until its watchdog has switched the forces off);

and the next run is ``--resume``: it must continue at the first unfinished condition with the stored order. Each
session is killed up to ``per_session`` times, then resumed to the end and checked complete (every condition
completed, ratings loadable with the scripted values). A kill that lands after the process ended on its own does
not count. ``run_harness`` returns a :class:`HarnessReport` with kills survived / tried and samples lost at most.

A run that no kill touched (the calibration, a run that ended before its kill moment, the run to the end) may still
end ``faulted`` on its own: the product's fail-closed answer to a host that could not keep up (a stall, late
ticks, the emulated firmware's watchdog on a shared CI machine). That is the product working, not this harness's
subject, so such a run is resumed again (the calibration: run again as the next bystander, ``P98``, ``P97``), at
most :data:`SPONTANEOUS_RETRIES` times per session (counted over all its unkilled runs); each is logged with the
fault the session recorded and listed in :attr:`HarnessReport.spontaneous`. A run that exits otherwise, or keeps
faulting, is a problem as before.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import experiment
from experiment.errors import UserError
from experiment.rt.clock import PERIOD_S
from experiment.rt.recorder import MAX_LOST_S
from experiment.rt.shared_state import FIELDS, INDEX
from experiment.rt.supervisor import Fault
from experiment.shm import pid_alive, proc_stat
from experiment.storage.layout import Layout

#: the folder the ``experiment`` package under test was imported from: the children import the same code
PRODUCT_ROOT = Path(experiment.__file__).resolve().parent.parent
EXPERIMENT = "exp1"
SESSION_PREFIX = f"ses-{EXPERIMENT}/"
RATE_HZ = 1.0 / PERIOD_S
MAX_LOST_SAMPLES = round(MAX_LOST_S * RATE_HZ)  # the storage contract (experiment.rt.recorder.MAX_LOST_S)
SPONTANEOUS_RETRIES = 2  # resumes of a session whose unkilled run faulted on its own (module docstring)
CALIBRATION_PIDS = ("P99", "P98", "P97")  # the bystander session; the next one if it faulted on its own
RT_NOTICE_S = 5.0  # an RT-process kill: the protocol process ends the session and exits within this (s)
TARGETS = ("group", "protocol", "rt")
DEVICES = ("sim", "can")
#: ``--device can``: the emulated device in its own process on python-can's udp_multicast bus, inside the RT
#: process's private loopback-only network namespace (as ``phri run --device can`` against the emulator runs)
CAN_ARGS = ("--device", "can", "--can-interface", "udp_multicast")

PROTOCOL = """\
schema: phri-protocol/1
experiment: exp1
task: pulses
version: 1
seed: 7
pilot: false
controller: {{mpc_enabled: false}}
order: {{policy: fixed}}
pulses: {{shape: half_sine, pulse_s: 0.2, interval_s: {interval_s}, jitter_s: 0.05, first_onset_s: 0.3,
          n_pulses: {n_pulses}, settle_s: 0.3}}
procedure: {{break_s: 0, questionnaires: [exp1_force_rating], wait_for_experimenter: false}}
conditions: [{{id: "1", peak_N: 2}}, {{id: "2", peak_N: 4}}, {{id: "3", peak_N: 6}}]
display: {{enabled: false}}
"""
# The pulses are half the study's (4, 8, 12 N): the harness's subject is what storage keeps under kills, and a
# participant of the calibrated population drawn with a high corrective gain answers a 12 N pulse with a push that
# takes the handle past the 1.5 m/s velocity limit (seen: 1.507 m/s, a VELOCITY fault, as designed), which would
# end a session the harness must resume to completion.
#: scripted force ratings per condition (1 weak .. 3 high; never 4, which would end the experiment)
ANSWER_VALUES = {"1": 1.0, "2": 2.0, "3": 3.0}


# ------------------------------------------------------------------------------------------------ inputs
@dataclass
class HarnessConfig:
    """Settings of one harness run (times in s)."""

    kills: int = 20
    seed: int = 1
    workdir: Path | None = None  # None: a temporary folder, removed at the end unless keep
    keep: bool = False
    mode: str = "mixed"  # group | protocol | rt | mixed (seeded, one of the three per kill)
    per_session: int = 4  # kills per session before it is resumed to the end
    n_pulses: int = 2
    interval_s: float = 0.5
    startup_fraction: float = 0.1  # share of kills aimed at the start-up (before the RT process is up)
    timeout_s: float = 120.0  # one phri run
    python: str = sys.executable
    device: str = "sim"  # sim | can (DEVICES)
    supervisor: dict[str, float] | None = None  # the children's supervisor overrides (None: HARNESS_SUPERVISOR)


@dataclass
class Inputs:
    protocol: Path
    answers: Path
    data: Path
    logs: Path


def write_inputs(workdir: Path, cfg: HarnessConfig) -> Inputs:
    """The harness's protocol and answers files, and the study tree's path, under ``workdir``."""
    workdir.mkdir(parents=True, exist_ok=True)
    proto = workdir / "crash_exp1.yaml"
    proto.write_text(PROTOCOL.format(n_pulses=cfg.n_pulses, interval_s=cfg.interval_s), encoding="utf-8")
    answers = workdir / "crash_answers.yaml"
    conds = ", ".join(f'"{c}": {{exp1_force_rating: {{force: {v:g}}}}}' for c, v in ANSWER_VALUES.items())
    answers.write_text(
        f"format: phri-answers/1\ndefault: {{exp1_force_rating: {{force: 2}}}}\nconditions: {{{conds}}}\n",
        encoding="utf-8",
    )
    logs = workdir / "logs"
    logs.mkdir(exist_ok=True)
    return Inputs(proto, answers, workdir / "data", logs)


#: the children's supervisor overrides (``PHRI_SIM_SUPERVISOR``): overrun-tolerant, every other limit as deployed
HARNESS_SUPERVISOR: dict[str, float] = {"max_overruns": 1_000_000, "max_stall_s": 5.0}


def child_env(device: str = "sim", supervisor: dict[str, float] | None = None) -> dict[str, str]:
    """Environment of the ``phri run`` children: no display, overrun-tolerant simulated supervisor (the shared CI
    machine cannot keep 1 kHz deadlines; the fail-closed paths are unchanged), and with the ``sim`` device no
    SCHED_FIFO. With ``can`` the RT process and the emulated device keep their real-time settings, as deployed:
    the emulated firmware's own watchdog (50 ms without a command) is not relaxed, and without SCHED_FIFO a
    loaded machine trips it (a correct fault, but not this harness's subject). ``supervisor``: the overrides
    (default :data:`HARNESS_SUPERVISOR`)."""
    env = {
        **os.environ,
        **({"PHRI_RT_REALTIME": "0"} if device == "sim" else {}),
        "PHRI_SIM_SUPERVISOR": json.dumps(HARNESS_SUPERVISOR if supervisor is None else supervisor),
        "PYTHONPATH": str(PRODUCT_ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
    }
    for k in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        env.pop(k, None)
    return env


def phri_run_argv(inp: Inputs, pid: str, resume: bool, python: str = sys.executable, device: str = "sim") -> list[str]:
    """``phri run`` headless and scripted for participant ``pid`` on the ``sim`` device or (``can``) the emulated
    device in its own process (:data:`CAN_ARGS`)."""
    argv = [python, "-m", "experiment", "run", str(inp.protocol), "--participant", pid, "--data", str(inp.data)]
    argv += [*(CAN_ARGS if device == "can" else ("--device", "sim"))]
    argv += ["--no-display", "--answers", str(inp.answers), "--simulate-participant"]
    return argv + (["--resume"] if resume else [])


# ------------------------------------------------------------------------------------------------ process
class PhriProcess:
    """A ``phri run`` child in its own process group; stderr is read by a thread (console lines: the RT pid)."""

    def __init__(self, argv: list[str], env: dict[str, str], log: Path, timeout_s: float) -> None:
        self.log_path = log
        self.timeout_s = timeout_s
        self.t0 = time.monotonic()
        self.proc = subprocess.Popen(
            argv,
            env=env,
            cwd=log.parent,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            start_new_session=True,
        )
        self.rt_pid: int | None = None
        self.rt_up_at: float | None = None  # monotonic time the RT process reported ready
        self.shm: np.ndarray | None = None
        self.shm_path: Path | None = None
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def _read(self) -> None:
        assert self.proc.stderr is not None
        with open(self.log_path, "ab") as log:
            for raw in iter(self.proc.stderr.readline, b""):
                log.write(raw)
                line = raw.decode("utf-8", "replace").rstrip("\r\n")
                self.lines.append(line)
                if self.rt_pid is None and line.startswith("RT process "):
                    with contextlib.suppress(ValueError):
                        self.rt_pid = int(line.split()[2].rstrip(":"))
                    self._map_shared_state()
                    self.rt_up_at = time.monotonic()

    def _map_shared_state(self) -> None:
        """Map the RT process's shared-state block (read-only) while it exists, to read its last tick after a kill
        (the ``/dev/shm/phri_*`` of the loop's size named in ``/proc/<pid>/maps``; mapped directly, not registered
        anywhere)."""
        with contextlib.suppress(OSError):
            for line in Path(f"/proc/{self.pid}/maps").read_text().splitlines():
                if "/dev/shm/phri_" not in line:
                    continue
                path = Path(line.split()[-1])
                # the loop's shared state, not one of the emulated device's blocks (also ``phri_*``, smaller)
                if path.stat().st_size == 8 * len(FIELDS):
                    self.shm_path = path
                    self.shm = np.memmap(self.shm_path, dtype="<f8", mode="r", shape=(len(FIELDS),))
                    return

    def shared_state(self) -> dict[str, float] | None:
        """A consistent copy (seqlock) of tick, running and condition, or None if the block was never mapped."""
        a = self.shm
        if a is None:
            return None
        for _ in range(1000):
            s1 = float(a[INDEX["seq"]])
            c = np.array(a)
            if int(s1) % 2 == 0 and float(a[INDEX["seq"]]) == s1:
                return {
                    "tick": float(c[INDEX["tick"]]),
                    "running": float(c[INDEX["running"]]),
                    "condition": float(c[INDEX["condition"]]),
                }
        return None

    def kill(self, target: str) -> None:
        """SIGKILL the protocol process only (``protocol``), the RT process only (``rt``) or the whole process group
        (``group``)."""
        with contextlib.suppress(ProcessLookupError):
            if target == "group":
                os.killpg(self.pid, signal.SIGKILL)
            elif target == "rt":
                if self.rt_pid is not None:
                    os.kill(self.rt_pid, signal.SIGKILL)
            else:
                os.kill(self.pid, signal.SIGKILL)

    def wait_all(self, timeout_s: float = 20.0) -> list[str]:
        """Wait for the protocol process and the RT process to be gone; returns problems (e.g. an orphan left)."""
        problems: list[str] = []
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            problems.append(f"phri run {self.pid} did not exit within {timeout_s} s")
            self.kill("group")
            self.proc.wait(10)
        self._thread.join(5)
        if self.rt_pid is not None:
            end = time.monotonic() + timeout_s
            while pid_alive(self.rt_pid) and time.monotonic() < end:
                time.sleep(0.02)
            if pid_alive(self.rt_pid):
                problems.append(f"orphaned RT process {self.rt_pid} still alive {timeout_s} s after the kill")
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.rt_pid, signal.SIGKILL)
        # anything else the run started (the emulated device's process, the resource tracker) must end too: the
        # emulator outlives its host only until its watchdog has switched the forces off (PARENT_GRACE_S)
        end = time.monotonic() + timeout_s
        while group_members(self.pid) and time.monotonic() < end:
            time.sleep(0.02)
        for pid, cmd in group_members(self.pid).items():
            problems.append(f"orphaned process {pid} ({cmd}) still alive {timeout_s} s after the kill")
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        return problems

    def cleanup(self) -> None:
        """Drop the harness's read-only mapping. The block itself is left to the platform: the survivor unlinks it,
        or the next start does (counted as leaked by :func:`leaked_blocks` otherwise)."""
        self.shm = None


def leaked_blocks(pids: set[int], shm_dir: Path = Path("/dev/shm")) -> list[str]:
    """Shared-state blocks (``phri_<pid>_*``) still present whose creator is one of ``pids``."""
    from experiment.shm import creator_pid

    with contextlib.suppress(OSError):
        return sorted(p.name for p in shm_dir.iterdir() if creator_pid(p.name) in pids)
    return []


def group_members(pgid: int) -> dict[int, str]:
    """Live processes (zombies excluded) of process group ``pgid``: pid -> command line (first 80 characters)."""
    out: dict[int, str] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = proc_stat(int(d.name))
            if fields is None or fields[0] in ("Z", "X") or int(fields[2]) != pgid:
                continue
            out[int(d.name)] = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode("utf-8", "replace")[:80]
        except (OSError, IndexError, ValueError):
            continue
    return out


# ------------------------------------------------------------------------------------------------ checks
def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def tree_fingerprint(tree: Path, exclude: Path | None) -> dict[str, str]:
    """sha256 of every file of ``tree`` outside ``exclude`` (the session folder); ``.lock`` files skipped."""
    out: dict[str, str] = {}
    if not tree.exists():
        return out
    ex = None if exclude is None else exclude.resolve()
    for p in sorted(tree.rglob("*")):
        if not p.is_file() or p.name == ".lock":
            continue
        rp = p.resolve()
        if ex is not None and rp.is_relative_to(ex):
            continue
        out[str(p.relative_to(tree))] = sha256_file(p)
    return out


def compare_outside(before: dict[str, str], after: dict[str, str], tree: Path, pid: str) -> list[str]:
    """Problems if anything outside the session changed (participants.tsv may only gain ``pid``'s row; the
    generated dataset metadata -- dataset_description.json, README, participants.json, .bidsignore -- may be
    created or refreshed; the BIDS files of ``pid``'s session may be created, never changed)."""
    from experiment.storage.layout import BIDSIGNORE, DATASET_DESCRIPTION, PARTICIPANTS_JSON, README, subject

    problems = []
    for name in sorted(set(before) | set(after)):
        if before.get(name) == after.get(name):
            continue
        if name == "participants.tsv":
            lines = (tree / name).read_text(encoding="utf-8").splitlines()
            rows = [ln.split("\t")[0] for ln in lines[1:]]
            sub = subject(pid)
            if rows.count(sub) == 1 and rows[-1] == sub and len(set(rows)) == len(rows):
                continue
            problems.append(f"{name}: changed beyond adding {sub}: {rows}")
        elif name in (DATASET_DESCRIPTION, README, PARTICIPANTS_JSON, BIDSIGNORE) and name in after:
            continue
        elif name.startswith(f"{subject(pid)}/{SESSION_PREFIX}") and name not in before:
            continue  # the BIDS files of a condition completed in this session
        elif name.startswith(f"sub-{pid}/") and name not in before:
            problems.append(f"{name}: created outside the session folder")
        else:
            problems.append(f"{name}: {'created' if name not in before else 'changed or removed'} outside the session")
    return problems


@dataclass
class Expectation:
    """What a complete session of the harness protocol contains."""

    order: list[str]
    index: dict[str, int]  # condition id -> 1-based position
    last_tick: dict[str, int]  # condition id -> last tick index of a full condition (ceil(duration x 1 kHz))
    n_pulses: int
    ratings: dict[str, float]


def expectation(protocol_path: Path, pid: str) -> Expectation:
    """The expected order and per-condition sizes, computed from the protocol (not from the recording)."""
    from experiment.protocol.loader import load_protocol
    from experiment.protocol.ordering import draw, task_params
    from experiment.tasks.exp1 import PulseTask

    p = load_protocol(protocol_path)
    d = draw(p, pid)
    last = {}
    for cd in d.conditions:
        dur = PulseTask(**task_params(p, cd)).duration_s
        last[cd.condition] = math.ceil(dur * RATE_HZ - 1e-9)  # the first tick with t >= duration ends it
    n = p.pulses.n_pulses
    return Expectation(list(d.order), {cd.condition: cd.index for cd in d.conditions}, last, n, dict(ANSWER_VALUES))


@dataclass
class Snapshot:
    """What a check saw, to compare against at the next check (files never rewritten, TSVs only grown)."""

    frozen: dict[str, str] = field(default_factory=dict)  # trace file -> sha256 (attempts no longer running)
    tsv: dict[str, bytes] = field(default_factory=dict)
    completed: dict[str, dict[str, Any]] = field(default_factory=dict)  # condition id -> its record
    first_unfinished: str | None = None
    resumes: int = 0
    exists: bool = False


@dataclass
class Check:
    problems: list[str]
    lost_samples: int | None  # samples of the interrupted condition not on disk (None: no condition running)
    interrupted: str | None  # the stem of the attempt running at the kill
    snapshot: Snapshot
    status: str | None  # session status in session.json (None: no session)


def _events_of(events: list[dict[str, str]], cid: str, attempt: int) -> list[str]:
    return [e["type"] for e in events if e["condition"] == cid and e["attempt"] == str(attempt)]


def fault_codes(events: list[dict[str, str]], cid: str, attempt: int) -> set[int]:
    """Fault codes of the ``fault`` events recorded for condition ``cid``, attempt ``attempt``."""
    out = set()
    for e in events:
        if e["type"] == "fault" and e["condition"] == cid and e["attempt"] == str(attempt):
            with contextlib.suppress(json.JSONDecodeError, KeyError, TypeError, ValueError):
                out.add(int(json.loads(e["details"])["code"]))
    return out


def check_session(
    sdir: Path,
    exp: Expectation,
    prev: Snapshot,
    state: dict[str, float] | None,
    kill_target: str | None,
    final: bool = False,
) -> Check:
    """Check one session folder after a kill (or, ``final``, after the run to the end); see the module doc."""
    from experiment.storage.session import EVENT_COLUMNS, RATING_COLUMNS, read_tsv
    from experiment.storage.timeseries import read_timeseries

    problems: list[str] = []
    snap = Snapshot()
    if not sdir.exists():
        if prev.exists:
            problems.append(f"{sdir}: session folder vanished")
        return Check(problems, None, None, snap, None)
    snap.exists = True
    sj = sdir / "session.json"
    if not sj.exists():
        left = sorted(p.name for p in sdir.iterdir())
        problems.append(f"{sj}: missing in an existing session folder (holds {left}); neither run nor --resume works")
        return Check(problems, None, None, snap, None)
    try:
        meta = json.loads(sj.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        problems.append(f"{sj}: does not parse ({exc})")
        return Check(problems, None, None, snap, None)
    try:
        events = read_tsv(sdir / "events.tsv", EVENT_COLUMNS)
        ratings = read_tsv(sdir / "ratings.tsv", RATING_COLUMNS)
    except UserError as exc:
        problems.append(str(exc))
        return Check(problems, None, None, snap, meta.get("status"))
    if meta.get("order") != exp.order:
        problems.append(f"{sj}: order {meta.get('order')} is not the drawn order {exp.order}")
    status = meta.get("status")
    conds = {c["id"]: c for c in meta.get("conditions", [])}
    if sorted(conds) != sorted(exp.order):
        problems.append(f"{sj}: conditions {sorted(conds)} differ from the protocol's {sorted(exp.order)}")
        return Check(problems, None, None, snap, status)
    if final and status != "completed":
        problems.append(f"{sj}: status {status!r} after the run to the end (expected completed)")
    running = [cid for cid, c in conds.items() if c["status"] == "running"]
    if status in ("completed", "aborted", "faulted") and running:
        problems.append(f"{sj}: session {status} with condition(s) {running} still running")
    if len(running) > 1:
        problems.append(f"{sj}: more than one condition running: {running}")

    lost: int | None = None
    interrupted: str | None = None
    for cid in exp.order:
        c = conds[cid]
        where = f"{sj}: condition {cid}"
        if c.get("index") != exp.index[cid]:
            problems.append(f"{where}: index {c.get('index')} != {exp.index[cid]}")
        atts = c.get("attempts", [])
        if [a.get("attempt") for a in atts] != list(range(1, len(atts) + 1)):
            problems.append(f"{where}: attempts not numbered 1..n: {[a.get('attempt') for a in atts]}")
        st = c["status"]
        if final and st != "completed":
            problems.append(f"{where}: {st} after the run to the end")
        if st == "pending":
            if atts or list(sdir.glob(f"cond-{exp.index[cid]:02d}_*")):
                problems.append(f"{where}: pending but has attempts or trace files")
            if any(r["condition"] == cid for r in ratings):
                problems.append(f"{where}: pending but has ratings")
            continue
        if not atts:
            problems.append(f"{where}: {st} without any attempt")
            continue
        for a in atts:  # every attempt's own status agrees with the files
            stem = sdir / a["stem"]
            has_trace = stem.with_suffix(".json").exists()
            if a["status"] == "running" or not has_trace:
                continue
            snap.frozen[a["stem"] + ".f64"] = (
                sha256_file(stem.with_suffix(".f64")) if stem.with_suffix(".f64").exists() else ""
            )
            snap.frozen[a["stem"] + ".json"] = sha256_file(stem.with_suffix(".json"))
        if st == "completed":
            ca = c.get("completed_attempt")
            if not isinstance(ca, int) or not 1 <= ca <= len(atts) or atts[ca - 1]["status"] != "completed":
                problems.append(f"{where}: completed_attempt {ca!r} is not a completed attempt")
                continue
            a = atts[ca - 1]
            try:
                df = read_timeseries(sdir / a["stem"])
            except UserError as exc:
                problems.append(f"{where}: {exc}")
                continue
            timing = a.get("timing", {})
            n = len(df)
            if n != timing.get("rows") or n != timing.get("ticks"):
                problems.append(f"{where}: trace has {n} rows, session.json says {timing.get('rows')}")
            elif n < 2 or not int(df["tick"].iloc[-2]) < exp.last_tick[cid] <= int(df["tick"].iloc[-1]):
                # the first tick at t >= duration ends it (a stall right then skips past the nominal last tick)
                ticks = df["tick"].iloc[-2:].astype(int).tolist()
                problems.append(f"{where}: last ticks {ticks}, expected the end at {exp.last_tick[cid]} (duration)")
            elif n + int(timing.get("skipped", 0)) != int(df["tick"].iloc[-1]) + 1:
                problems.append(
                    f"{where}: rows {n} + skipped deadlines {timing.get('skipped')} != {int(df['tick'].iloc[-1]) + 1}"
                )
            elif not np.all(np.diff(df["tick"].to_numpy()) >= 1):
                problems.append(f"{where}: tick column not increasing")
            kinds = _events_of(events, cid, ca)
            for k, want in (("condition_start", 1), ("pulse", exp.n_pulses), ("questionnaire_start", 1)):
                if kinds.count(k) != want:
                    problems.append(f"{where}: attempt {ca} has {kinds.count(k)} {k} events, expected {want}")
            if kinds.count("condition_end") != 1 or kinds.count("questionnaire_end") != 1:
                problems.append(f"{where}: attempt {ca} events incomplete: {kinds}")
            got = [r for r in ratings if r["condition"] == cid and r["attempt"] == str(ca)]
            if [(r["instrument"], r["item"], float(r["value"])) for r in got] != [
                ("exp1_force_rating", "force", exp.ratings[cid])
            ]:
                problems.append(f"{where}: ratings of attempt {ca}: {[(r['item'], r['value']) for r in got]}")
            snap.completed[cid] = {"completed_attempt": ca, "attempt": {k: a.get(k) for k in ("stem", "timing")}}
        elif st == "running":
            a = atts[-1]
            if a["status"] != "running":
                problems.append(f"{where}: running but its last attempt is {a['status']}")
            stem = sdir / a["stem"]
            interrupted = a["stem"]
            if stem.with_suffix(".json").exists():
                try:
                    df = read_timeseries(stem)
                except UserError as exc:
                    problems.append(f"{where}: interrupted trace unreadable: {exc}")
                    continue
                last = int(df["tick"].iloc[-1]) if len(df) else -1
                if len(df) and not np.all(np.diff(df["tick"].to_numpy()) >= 1):
                    problems.append(f"{where}: interrupted trace's tick column not increasing")
            elif stem.with_suffix(".f64").exists():
                problems.append(f"{where}: {stem.name}.f64 without its column dictionary")
                continue
            else:
                last, df = -1, None
            if state is not None and state["running"] == 1.0 and int(state["condition"]) == exp.index[cid]:
                lost = max(0, int(state["tick"]) - last)
                if kill_target == "protocol" and df is not None and len(df) and last < exp.last_tick[cid]:
                    row = df.iloc[-1]  # the orphaned RT process failed closed: its last tick sent zero force
                    # ... on noticing its parent's death, or on a fault the session recorded before the kill
                    # (a stale sensor on a loaded machine, the protocol process killed before it ended the condition)
                    ok_faults = {int(Fault.PARENT_LOST), *fault_codes(events, cid, a.get("attempt", 0))}
                    if not (row["cmdx"] == 0.0 and row["cmdy"] == 0.0 and int(row["fault"]) in ok_faults):
                        problems.append(
                            f"{where}: last recorded row after the protocol process died: cmd "
                            f"({row['cmdx']:.3g}, {row['cmdy']:.3g}) N, fault {int(row['fault'])} (expected 0, 0, "
                            f"{int(Fault.PARENT_LOST)} {Fault.PARENT_LOST.name} or a fault recorded before the kill)"
                        )
            elif state is not None and state["running"] == 1.0 and int(state["condition"]) != exp.index[cid]:
                pass  # the RT process was still on a previous condition's tick: nothing of this one recorded
            if lost is not None and lost > MAX_LOST_SAMPLES:
                problems.append(f"{where}: {lost} samples lost (> {MAX_LOST_SAMPLES})")
        elif st in ("interrupted", "aborted", "faulted"):
            if atts[-1]["status"] != st:
                problems.append(f"{where}: {st} but its last attempt is {atts[-1]['status']}")
            stem = sdir / atts[-1]["stem"]
            if (
                kill_target == "rt"
                and st == "faulted"
                and state is not None
                and state["running"] == 1.0
                and int(state["condition"]) == exp.index[cid]
            ):  # the RT process died mid-condition: its unflushed block is what is lost, as in a group kill
                interrupted = atts[-1]["stem"]
                try:
                    df = read_timeseries(stem) if stem.with_suffix(".json").exists() else None
                except UserError as exc:
                    problems.append(f"{where}: trace of the killed RT process unreadable: {exc}")
                    continue
                last = int(df["tick"].iloc[-1]) if df is not None and len(df) else -1
                lost = max(0, int(state["tick"]) - last)
                if lost > MAX_LOST_SAMPLES:
                    problems.append(f"{where}: {lost} samples lost (> {MAX_LOST_SAMPLES})")
        elif st == "skipped":
            problems.append(f"{where}: skipped (no stop rule can fire with the harness's answers)")
        # a condition once completed stays completed with the same attempt and timing
        if cid in prev.completed and snap.completed.get(cid) != prev.completed[cid]:
            problems.append(f"{where}: completed record changed since the previous check")
    # files recorded before are never rewritten; TSVs only grow
    for name, digest in prev.frozen.items():
        p = sdir / name
        now = sha256_file(p) if p.exists() else None
        if digest and now != digest:
            problems.append(f"{p}: rewritten or removed after it was recorded")
    for name in ("events.tsv", "ratings.tsv"):
        data = (sdir / name).read_bytes()
        snap.tsv[name] = data
        if name in prev.tsv and not data.startswith(prev.tsv[name]):
            problems.append(f"{sdir / name}: earlier rows changed (not append-only)")
    # the resume continued at the first unfinished condition (of the previous check)
    resumes = [i for i, e in enumerate(events) if e["type"] == "session_resume"]
    snap.resumes = len(resumes)
    if prev.exists and len(resumes) > prev.resumes:
        first = next((e for e in events[resumes[prev.resumes] :] if e["type"] == "condition_start"), None)
        if first is not None and prev.first_unfinished is not None and first["condition"] != prev.first_unfinished:
            problems.append(
                f"{sdir / 'events.tsv'}: the resume started condition {first['condition']}, "
                f"expected the first unfinished one {prev.first_unfinished}"
            )
        details = json.loads(events[resumes[prev.resumes]]["details"])
        want = exp.order.index(prev.first_unfinished) + 1 if prev.first_unfinished else None
        if details.get("next_condition") != want:
            problems.append(f"{sdir / 'events.tsv'}: session_resume next_condition {details} (expected {want})")
    snap.first_unfinished = next(
        (cid for cid in exp.order if conds[cid]["status"] not in ("completed", "skipped")), None
    )
    return Check(problems, lost, interrupted, snap, status)


def check_analysis(data: Path, pid: str, final: bool, exp: Expectation) -> list[str]:
    """The analysis reads the tree; after the run to the end ``pid`` has every scripted rating."""
    from analysis.load import load_sessions

    try:
        study = load_sessions(data, EXPERIMENT, include_pilot=False, include_simulated=True)  # simulated handle
    except UserError as exc:
        return [f"analysis.load.load_sessions: {exc}"]
    if not final:
        return []
    df = study.ratings[study.ratings["participant"] == pid]
    got = {str(r["condition"]): float(r["force"]) for _, r in df.iterrows() if not math.isnan(r["force"])}
    if got != exp.ratings:
        return [f"analysis.load.load_sessions: {pid} ratings {got}, expected {exp.ratings}"]
    return []


# ------------------------------------------------------------------------------------------------ harness
@dataclass
class KillRecord:
    n: int
    participant: str
    resume: bool
    target: str  # group | protocol | rt
    at_s: float  # after the process start
    phase: str  # where the kill landed: startup | condition <stem> | between conditions
    status: str | None
    lost_samples: int | None
    problems: list[str]
    exit_s: float | None = None  # rt kills: time from the kill until the protocol process exited on its own

    @property
    def survived(self) -> bool:
        return not self.problems


@dataclass
class HarnessReport:
    kills: list[KillRecord] = field(default_factory=list)
    sessions: int = 0
    sessions_completed: int = 0
    final_problems: list[str] = field(default_factory=list)
    finished_before_kill: int = 0
    wall_s: float = 0.0
    calibration: dict[str, float] = field(default_factory=dict)
    leaked: list[str] = field(default_factory=list)  # shared-state blocks left at the end (none expected)
    pids: set[int] = field(default_factory=set)  # every protocol process started (the creator of every block)
    spontaneous: list[str] = field(default_factory=list)  # unkilled runs that ended faulted on their own: why

    @property
    def tried(self) -> int:
        return len(self.kills)

    @property
    def survived(self) -> int:
        return sum(k.survived for k in self.kills)

    @property
    def max_lost(self) -> int:
        return max((k.lost_samples for k in self.kills if k.lost_samples is not None), default=0)

    @property
    def mid_condition(self) -> int:
        return sum(k.lost_samples is not None for k in self.kills)

    @property
    def ok(self) -> bool:
        return self.survived == self.tried and not self.final_problems and not self.leaked

    @property
    def max_exit_s(self) -> float:
        """The longest time an RT-process kill took to end ``phri run`` (s)."""
        return max((k.exit_s for k in self.kills if k.exit_s is not None), default=0.0)

    def summary(self) -> str:
        lost = [k.lost_samples for k in self.kills if k.lost_samples is not None]
        by = {t: [k for k in self.kills if k.target == t] for t in TARGETS}
        per = ", ".join(f"{t} {sum(k.survived for k in ks)}/{len(ks)}" for t, ks in by.items())
        return (
            f"kills survived {self.survived}/{self.tried} ({per}); "
            f"{self.mid_condition} during a condition, samples lost at most {self.max_lost} "
            f"(mean {np.mean(lost) if lost else 0:.0f}); rt kill to exit at most {self.max_exit_s:.2f} s; "
            f"shared-memory blocks leaked {len(self.leaked)}; sessions resumed to the end complete "
            f"{self.sessions_completed}/{self.sessions}; runs faulted on their own {len(self.spontaneous)}; "
            f"wall {self.wall_s:.0f} s"
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "tried": self.tried,
            "survived": self.survived,
            "max_lost_samples": self.max_lost,
            "mid_condition": self.mid_condition,
            "sessions": self.sessions,
            "sessions_completed": self.sessions_completed,
            "final_problems": self.final_problems,
            "finished_before_kill": self.finished_before_kill,
            "wall_s": self.wall_s,
            "calibration": self.calibration,
            "leaked_blocks": self.leaked,
            "max_rt_exit_s": self.max_exit_s,
            "spontaneous_faults": self.spontaneous,
            "kills": [asdict(k) for k in self.kills],
        }


def _phase(state: dict[str, float] | None, chk: Check, proc: PhriProcess) -> str:
    if proc.rt_pid is None:
        return "startup"
    if chk.lost_samples is not None and chk.interrupted:
        return f"condition {chk.interrupted}"
    if chk.interrupted:
        return f"condition {chk.interrupted} (before its first tick)"
    return "between conditions" if chk.status == "running" else f"session {chk.status or 'not created'}"


def run_harness(cfg: HarnessConfig, log: Callable[[str], None] = print) -> HarnessReport:
    """Kill ``cfg.kills`` seeded ``phri run`` sessions and check each (module docstring); returns the figures."""
    if cfg.kills < 1:
        raise UserError(f"--kills: must be >= 1, got {cfg.kills}")
    if cfg.mode not in (*TARGETS, "mixed"):
        raise UserError(f"--mode: must be group, protocol, rt or mixed, got {cfg.mode!r}")
    if cfg.device not in DEVICES:
        raise UserError(f"--device: must be sim or can, got {cfg.device!r}")
    rng = random.Random(cfg.seed)
    tmp = None
    if cfg.workdir is None:
        tmp = Path(tempfile.mkdtemp(prefix="phri-crash-"))
        workdir = tmp
    else:
        workdir = Path(cfg.workdir)
        if (workdir / "data").exists():
            raise UserError(f"{workdir / 'data'}: exists; the harness needs a fresh work folder")
    inp = write_inputs(workdir, cfg)
    env = child_env(cfg.device, cfg.supervisor)
    report = HarnessReport()
    t_start = time.monotonic()
    try:
        # calibration: one uninterrupted session (a bystander whose files must never change afterwards)
        for cal in CALIBRATION_PIDS:
            proc = PhriProcess(
                phri_run_argv(inp, cal, False, cfg.python, cfg.device), env, inp.logs / f"{cal}.log", cfg.timeout_s
            )
            report.pids.add(proc.pid)
            rc = proc.proc.wait(cfg.timeout_s)
            proc.wait_all()
            total = time.monotonic() - proc.t0
            up = (proc.rt_up_at or proc.t0) - proc.t0
            cal_dir = Layout(inp.data).source_session(cal, EXPERIMENT)
            why = _faulted_on_its_own(rc, cal_dir)
            if why is None or cal == CALIBRATION_PIDS[-1]:
                break
            report.spontaneous.append(f"{cal} (calibration): {why}")
            log(f"calibration {cal}: faulted on its own ({why}); the next bystander")
        if rc != 0:
            raise RuntimeError(f"calibration run failed (exit {rc}){_log_tail(proc)}")
        bad = check_session(
            Layout(inp.data).source_session(cal, EXPERIMENT),
            expectation(inp.protocol, cal),
            Snapshot(),
            None,
            None,
            True,
        )
        if bad.problems:
            raise RuntimeError(f"calibration session is not complete: {bad.problems}")
        report.calibration = {"start_up_s": up, "total_s": total}
        log(f"calibration: RT up after {up:.1f} s, session done after {total:.1f} s")
        pnum = 0
        while len(report.kills) < cfg.kills:
            pnum += 1
            pid = f"P{pnum:02d}"
            _run_session(cfg, inp, env, rng, pid, report, log, up, total - up)
        report.wall_s = time.monotonic() - t_start
        report.leaked = leaked_blocks(report.pids)
    finally:
        if tmp is not None and not cfg.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    return report


def _run_session(
    cfg: HarnessConfig,
    inp: Inputs,
    env: dict[str, str],
    rng: random.Random,
    pid: str,
    report: HarnessReport,
    log: Callable[[str], None],
    up_s: float,
    body_s: float,
) -> None:
    """Kill one participant's session up to ``per_session`` times, then resume it to the end and check it."""
    sdir = Layout(inp.data).source_session(pid, EXPERIMENT)
    exp = expectation(inp.protocol, pid)
    prev = Snapshot()
    report.sessions += 1
    kills_here = 0
    spontaneous = 0  # this session's unkilled runs that faulted on their own (at most SPONTANEOUS_RETRIES resumed)
    while kills_here < cfg.per_session and len(report.kills) < cfg.kills:
        if _status(sdir) == "completed":  # killed after the session closed: nothing left to resume
            break
        resume = (sdir / "session.json").exists()
        if sdir.exists() and not resume:
            break  # left unusable by a kill: already reported
        before = tree_fingerprint(inp.data, sdir)
        unfinished = len(exp.order) if not resume else max(1, len(_unfinished(sdir)))
        target = cfg.mode if cfg.mode != "mixed" else rng.choice(TARGETS)
        startup = rng.random() < cfg.startup_fraction and target != "rt"  # the RT process must exist to be killed
        proc = PhriProcess(
            phri_run_argv(inp, pid, resume, cfg.python, cfg.device), env, inp.logs / f"{pid}.log", cfg.timeout_s
        )
        report.pids.add(proc.pid)
        if startup:
            at = rng.uniform(0.0, up_s)
            _sleep_until(proc, proc.t0 + at)
        else:
            span = body_s * unfinished / len(exp.order)
            delay = rng.uniform(0.0, span)
            end = time.monotonic() + cfg.timeout_s
            while proc.rt_up_at is None and proc.proc.poll() is None and time.monotonic() < end:
                time.sleep(0.005)
            _sleep_until(proc, (proc.rt_up_at or time.monotonic()) + delay)
        if proc.proc.poll() is not None:  # ended on its own before the kill moment
            proc.wait_all()
            report.finished_before_kill += 1
            rc = proc.proc.returncode
            chk = check_session(sdir, exp, prev, None, None, final=(rc == 0))
            extra = check_analysis(inp.data, pid, rc == 0, exp)
            why = _faulted_on_its_own(rc, sdir)
            if why is not None and not (chk.problems or extra) and spontaneous < SPONTANEOUS_RETRIES:
                spontaneous += 1
                report.spontaneous.append(f"{pid}: {why}")
                log(f"{pid}: run faulted on its own before the kill moment ({why}); resumed")
            elif rc != 0 or chk.problems or extra:
                report.final_problems += [
                    f"{pid}: run ended with exit {rc} before its kill{_log_tail(proc)}",
                    *chk.problems,
                    *extra,
                ]
            log(f"{pid}: run ended (exit {rc}) before the kill moment; {'ok' if not chk.problems else chk.problems}")
            if rc == 0:
                report.sessions_completed += 0 if chk.problems or extra else 1
                return
            prev = chk.snapshot
            continue
        at_s = time.monotonic() - proc.t0
        pre = proc.shared_state()  # the RT loop's last published tick at the kill
        proc.kill(target)
        t_kill = time.monotonic()
        exit_s = None
        problems = []
        if target == "rt":  # the protocol process must notice, close the session and exit by itself
            try:
                rc = proc.proc.wait(RT_NOTICE_S)
                exit_s = time.monotonic() - t_kill
                if rc != 1 and rc != 0:
                    problems.append(f"phri run exited {rc} after its RT process was killed (expected 1, faulted)")
            except subprocess.TimeoutExpired:
                problems.append(f"phri run still running {RT_NOTICE_S:g} s after its RT process was killed (hang)")
        problems += proc.wait_all()
        # group / rt: the loop died with the kill, its final tick is in the block; protocol: the orphaned loop goes
        # on recording until it notices (then publishes idle), so everything up to the tick at the kill must be on disk
        state = pre if target == "protocol" else proc.shared_state()
        proc.cleanup()
        kills_here += 1
        after = tree_fingerprint(inp.data, sdir)
        problems += compare_outside(before, after, inp.data, pid)
        chk = check_session(sdir, exp, prev, state, target)
        problems += chk.problems
        problems += check_analysis(inp.data, pid, False, exp) if chk.status is not None else []
        if target == "rt" and chk.status not in ("faulted", "completed"):
            problems.append(f"{sdir}: session {chk.status!r} after its RT process was killed (expected faulted)")
        rec = KillRecord(
            len(report.kills) + 1, pid, resume, target, round(at_s, 3), _phase(state, chk, proc), chk.status,
            chk.lost_samples, problems, None if exit_s is None else round(exit_s, 3),
        )  # fmt: skip
        report.kills.append(rec)
        lost = "-" if rec.lost_samples is None else str(rec.lost_samples)
        log(
            f"kill {rec.n:3d} {pid} {'resume' if resume else 'fresh '} {target:8s} at {at_s:5.2f} s  "
            f"{rec.phase:40s} lost {lost:>4s}  {'ok' if rec.survived else 'FAIL: ' + '; '.join(problems)}"
        )
        prev = chk.snapshot
    # the run to the end
    if _status(sdir) == "completed":
        chk = check_session(sdir, exp, prev, None, None, final=True)
        problems = chk.problems + check_analysis(inp.data, pid, True, exp)
        report.final_problems += problems
        report.sessions_completed += 0 if problems else 1
        log(f"{pid}: completed before its last kill: {'complete' if not problems else problems}")
        return
    if not (sdir / "session.json").exists():
        if sdir.exists():
            report.final_problems.append(f"{sdir}: cannot be resumed (no session.json)")
            return
        resume = False
    else:
        resume = True
    while True:
        before = tree_fingerprint(inp.data, sdir)
        proc = PhriProcess(
            phri_run_argv(inp, pid, resume, cfg.python, cfg.device), env, inp.logs / f"{pid}.log", cfg.timeout_s
        )
        report.pids.add(proc.pid)
        try:
            rc = proc.proc.wait(cfg.timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill("group")
            rc = -1
        problems = proc.wait_all()
        proc.cleanup()
        problems += compare_outside(before, tree_fingerprint(inp.data, sdir), inp.data, pid)
        why = _faulted_on_its_own(rc, sdir)
        if why is not None and spontaneous < SPONTANEOUS_RETRIES:
            chk = check_session(sdir, exp, prev, None, None, final=False)
            if not (problems or chk.problems):
                spontaneous += 1
                report.spontaneous.append(f"{pid}: {why}")
                log(f"{pid}: the run to the end faulted on its own ({why}); resumed again")
                prev, resume = chk.snapshot, True
                continue
        break
    if rc != 0:
        problems.append(f"{pid}: the run to the end exited {rc}{_log_tail(proc)}")
    chk = check_session(sdir, exp, prev, None, None, final=True)
    problems += chk.problems + check_analysis(inp.data, pid, True, exp)
    report.final_problems += problems
    report.sessions_completed += 0 if problems else 1
    log(f"{pid}: {'resumed' if resume else 'run'} to the end: {'complete' if not problems else problems}")


def _faulted_on_its_own(rc: int | None, sdir: Path) -> str | None:
    """Why an unkilled run ended ``faulted`` (exit 1, the session ``faulted``): the reason its last faulted attempt
    recorded; None if it did not end so."""
    meta = _session_meta(sdir) if rc == 1 else {}
    if meta.get("status") != "faulted":
        return None
    faulted = [a for c in meta.get("conditions", []) for a in c.get("attempts", []) if a.get("status") == "faulted"]
    last = max(faulted, key=lambda a: a.get("started") or "", default=None)
    return f"{last.get('stem')}: {last.get('reason')}" if last else str(meta.get("reason"))


def _log_tail(proc: PhriProcess, lines: int = 6) -> str:
    """The last console lines of a ``phri run`` child, for a problem's message."""
    tail = " | ".join(s for s in proc.lines[-lines:] if s.strip())
    return f" (see {proc.log_path}; last lines: {tail})"


def _session_meta(sdir: Path) -> dict[str, Any]:
    """``session.json`` of ``sdir`` as stored; empty if it is missing or unreadable (a kill can leave either)."""
    try:
        return json.loads((sdir / "session.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return {}


def _status(sdir: Path) -> str | None:
    return _session_meta(sdir).get("status")


def _unfinished(sdir: Path) -> list[str]:
    meta = _session_meta(sdir)
    return [c["id"] for c in meta.get("conditions", []) if c.get("status") not in ("completed", "skipped")]


def _sleep_until(proc: PhriProcess, t: float) -> None:
    while time.monotonic() < t and proc.proc.poll() is None:
        time.sleep(min(0.005, max(0.0, t - time.monotonic())))


# ------------------------------------------------------------------------------------------------ CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--kills", type=int, default=20, metavar="N", help="SIGKILLs to deliver (default 20)")
    parser.add_argument("--seed", type=int, default=1, metavar="S", help="seed of the kill moments and targets")
    parser.add_argument(
        "--mode",
        choices=("mixed", *TARGETS),
        default="mixed",
        help="kill the whole process group, the protocol process only, the RT process only, or any (seeded; default)",
    )
    parser.add_argument(
        "--device",
        choices=DEVICES,
        default="sim",
        help="sim (default) or can: the emulated device in its own process on udp_multicast (private netns, root)",
    )
    parser.add_argument("--per-session", type=int, default=4, metavar="K", help="kills per session (default 4)")
    parser.add_argument("--pulses", type=int, default=2, help="pulses per condition of the harness protocol")
    parser.add_argument("--workdir", type=Path, help="keep the study tree and logs here (a new folder)")
    parser.add_argument("--report", type=Path, metavar="FILE", help="write the figures and every kill as JSON")


def run(args: argparse.Namespace) -> int:
    if args.per_session < 1:
        raise UserError(f"--per-session: must be >= 1, got {args.per_session}")
    if args.pulses < 1:
        raise UserError(f"--pulses: must be >= 1, got {args.pulses}")
    if args.report is not None and args.report.exists():
        raise UserError(f"{args.report}: exists; refusing to overwrite")
    cfg = HarnessConfig(
        kills=args.kills,
        seed=args.seed,
        workdir=args.workdir,
        keep=args.workdir is not None,
        mode=args.mode,
        per_session=args.per_session,
        n_pulses=args.pulses,
        device=args.device,
    )
    report = run_harness(cfg, log=lambda s: print(s, flush=True))
    print(report.summary())
    for p in report.final_problems:
        print(f"FINAL: {p}")
    if args.report is not None:
        args.report.write_text(json.dumps(report.as_dict(), indent=2) + "\n", encoding="utf-8")
    return 0 if report.ok else 1
