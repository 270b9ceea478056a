"""The MPC solver in its own process, beside the 1 kHz loop, as multi-rate robot controllers run their optimiser.

:class:`SolverProcess` runs a :class:`~experiment.control.chain.ControlChain` built on the RT process's chain
config in a spawned process and answers its solves (:meth:`ControlChain.solve_mpc`); the RT process's chain
(:meth:`ControlChain.attach_solver`) hands each MPC tick's state over (:meth:`submit`) and applies the result in
the next loop tick (:meth:`collect`): the timing of ``controller.mpc_delay_ticks: 1``, which virtual-time runs
(pilot, replay) simulate exactly. The tick no longer contains the solve, and the solve no longer shares the RT
process's interpreter (its GIL, its garbage, its cache).

The hot path is a shared-memory block (``phri_<pid>_*``, :mod:`experiment.shm`) with two slots, each under a
:class:`~experiment.rt.seqlock.Seqlock`, so
that a tick makes no system call for it (a pipe write that wakes a process on another CPU was measured at
~65 us per message on this VM, p99 ~180-470 us):

* the request, written by the RT process: solve number, p, v, u_safe, mean human force, r (2 each), the
  optional (2, N) reference preview;
* the result, written by the solver process: solve number, du (2), status, slack, solve time (us), the requests
  the shadow warmed for so far (below), event text.

The solver process looks for a new request every :data:`POLL_S` (and at its pipe, which carries the commands
``set_limits``, ``set_budget`` and ``reset`` as JSON ``[method, args]`` (numbers and nulls: nothing is unpickled),
each answered ``A`` or ``E`` + the error). A command is run after any request written before it (the solver takes
the request slot first).

Conventions, decided here:

* A result is matched by its solve number. One back later than the next tick is applied at the first tick it
  is back (u_safe held until then); one not back by the next MPC tick is that tick's fallback (the chain decays
  u_safe toward zero within the du limits, the supervisor counts it) and is skipped when it comes. In virtual
  time (no budget) :meth:`collect` waits for it, so the run is deterministic.
* The solver process's state advances with every solve it makes, a late one included (its warm start): a late
  result changes what the next solves start from, not what the device receives.
* Its death (killed, crashed) is found when a result is missing at the next MPC tick (its pipe is at
  end-of-file) or at a command, and a wait of :data:`LOST_AFTER_S` without an answer is the same: it raises
  :class:`SolverLost` in the tick, the chain's exception path (zero command, ``CONTROLLER_EXCEPTION`` latched by
  the supervisor), at most one MPC period plus a tick after the death, u_safe held in between. A lost solver is
  not restarted: ``reset`` raises again, so the fault stays latched; the RT process must be started anew.
* The protocol process starts it (:class:`~experiment.rt.process.RTProcess`: a daemonic RT process may have no
  children) and hands its pipe end to the RT process (:meth:`release`, :meth:`over`); it dies with the RT
  process: end-of-file on its pipe ends it.
* Real time: SCHED_FIFO one below the loop (the emulated device's priority), on the CPUs the loop is not pinned
  to, the pages it touches locked (``MCL_ONFAULT``), the numerics warmed up before ``ready`` (the placement as
  measured in docs/realtime.md).
* Warm ahead: a solve after 10 ms of sleep finds cold caches and costs ~3-4x a back-to-back one on this VM
  (docs/realtime.md). With ``warm_ahead_s`` (default :data:`WARM_AHEAD_S`) the solver process keeps a second
  chain of the same configuration (a shadow: same limits, resets, budget; never read) and, ``warm_ahead_s`` before
  the next request is due (one MPC period after the last one was due, :func:`next_due`), solves the last request
  again on it, and again every :data:`WARM_EVERY_S` until the request is in (at most one loop period after it was
  due), so the real solve runs on warm code paths: one shadow solve alone left the caches cold again by the time the
  request came (the solve p50 in ``phri bench loop`` 55-58 us against 41-43 us with the repeats,
  docs/controller.md). The schedule counts from when the last request was due, not from when it was found: counted
  from a request found late, the next one came before its first shadow solve, and those unwarmed solves were the
  slowest in the loop (docs/controller.md). The shadow shares no state with the chain whose results go back (the
  results are bit for bit the same with and without it: ``tests/integration/test_solver_process.py``). After each
  shadow solve the chain itself solves its last QPs again in place (:meth:`ControlChain.rehearse`: the same QP
  from its own optimal working set, which changes nothing), so that the real solve finds its own data in cache,
  not only the shadow's. It costs one more solve and two one-iteration daqp solves per 0.25 ms of the wait on the
  solver's CPU. None: no shadow and no rehearsal.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing as mp
import os
import signal
import time
from typing import Any

import numpy as np

from experiment.rt.seqlock import Seqlock
from experiment.shm import open_block, unlink_block

LOST_AFTER_S = 5.0  # waiting this long for an answer (virtual time, commands) means the solver process is lost
POLL_S = 2e-4  # the solver process looks for a new request this often (s)
EVENT_BYTES = 248  # the longest event text carried back (UTF-8, cut there)
WARM_AHEAD_S = 0.4e-3  # the first shadow solve this long before the next request is due (s); see the module doc
WARM_EVERY_S = 0.25e-3  # then the shadow solves again this often until the request is in (s)
# request slot: [seqlock, solve number, p (2), v (2), u_safe (2), mean human force (2), r (2), preview length]
# + preview (2 N); result slot: [seqlock, solve number, du (2), status, slack, solve_us, requests the shadow
# warmed for, event length] + event
_REQ_N = 13
_RES_N = 9


class SolverLost(RuntimeError):
    """The solver process is gone (or silent): the tick that needed it fails closed."""


class _Slots:
    """The two seqlocked slots over one shared block (created by the starter, attached to by the others)."""

    def __init__(self, name: str | None, horizon: int) -> None:
        self.horizon = horizon
        n = _REQ_N + 2 * horizon + _RES_N
        size = 8 * n + EVENT_BYTES
        self.shm = open_block(name, size)
        self.a = np.ndarray((n,), dtype=np.float64, buffer=self.shm.buf)
        self.res0 = _REQ_N + 2 * horizon
        self.ev0 = 8 * n
        if name is None:
            self.a[:] = 0.0
        self.req = Seqlock(self.a[: self.res0])  # written by the RT process
        self.res = Seqlock(self.a[self.res0 :])  # written by the solver process (+ the event text after the array)

    def close(self, unlink: bool = False) -> None:
        del self.a, self.req, self.res  # the block's exports, before it closes
        self.shm.close()
        if unlink:
            unlink_block(self.shm.name)


def _take_request(slots: _Slots, last: float, x: np.ndarray) -> tuple[float, int, int]:
    """A new consistent request into ``x`` (the 11 values after the seqlock); (seqlock value, solve number,
    preview length), or (last, -1, 0) when there is none (or it is being written: taken at the next look)."""
    if slots.req.counter == last:
        return last, -1, 0

    def copy(a: memoryview) -> int:
        x[:11] = a[1:12]
        n = int(a[12])
        if n:
            x[11 : 11 + 2 * n] = a[_REQ_N : _REQ_N + 2 * n]
        return n

    got = slots.req.read(copy, retries=1)
    if got is None:
        return last, -1, 0
    return got[0], int(x[0]), got[1]


def next_due(due: float | None, found: float, period: float, dt: float) -> float:
    """When the request after the one found at ``found`` is due (s, ``time.perf_counter``): one MPC ``period`` after
    this one was due. The schedule is phase-locked to the loop's: a request found up to one loop tick ``dt`` after it
    was ``due`` was written on time and found late (the poll, or the CPU held by the emulated device or an
    interrupt), so the schedule stays; one found earlier moves it there; one found later than that (the loop skipped
    ticks, or paused) starts it anew from ``found``."""
    if due is not None and found <= due + dt:
        found = min(found, due)
    return found + period


def _solver_main(
    conn: Any,
    chain_cfg: Any,
    dt: float,
    priority: int | None,
    cpus: set[int] | None,
    block: str,
    warm_ahead_s: float | None,
) -> None:
    """Entry point of the solver process: build the chain (and its shadow), apply the real-time settings, warm up,
    serve."""
    from experiment.control.chain import ControlChain
    from experiment.rt.realtime import apply_realtime

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the whole group: the RT process decides
    try:
        chain = ControlChain(chain_cfg, dt)
        period = chain.mpc_every * dt
        # the shadow only where the MPC period leaves room to warm ahead
        shadow = ControlChain(chain_cfg, dt) if warm_ahead_s is not None and period > 2 * warm_ahead_s else None
        slots = _Slots(block, chain.horizon)
        rep = apply_realtime(priority, cpus, lock_memory=priority is not None, lock_on_fault=True)
        chain.warm_up()
        if shadow is not None:
            shadow.warm_up()
    except Exception as exc:  # noqa: BLE001 - reported to the starter, which raises
        conn.send_bytes(b"E" + f"{type(exc).__name__}: {exc}".encode())
        return
    conn.send_bytes(b"A" + json.dumps({"pid": os.getpid(), "applied": rep.applied, "failed": rep.failed}).encode())
    ev = slots.shm.buf[slots.ev0 : slots.ev0 + EVENT_BYTES]
    x = np.zeros(11 + 2 * chain.horizon)
    p, v, u, f, r = x[1:3], x[3:5], x[5:7], x[7:9], x[9:11]
    last = 0.0
    warm_at = due = None  # when the shadow solves the last request again next, and when the next request is due
    preview = None  # the last request's reference preview (a view into x)
    warmed, warming = 0, False  # the requests the shadow warmed for; whether it has for the one now due
    try:
        while True:
            try:  # the pipe's own timeout is in whole milliseconds (poll(2)): a short sleep, then a look
                msg = conn.recv_bytes() if conn.poll(0) else None
            except (EOFError, OSError):
                return  # the RT process is gone
            if msg is None:
                time.sleep(POLL_S)
            if warm_at is not None:
                now = time.perf_counter()
                if now >= due + dt:
                    warm_at = None  # the request is a tick late: no more shadow solves for it
                elif now >= warm_at:  # x still holds the last request
                    shadow.solve_mpc(p, v, u, f, r, preview)  # the code paths, the shadow's data
                    chain.rehearse()  # then the chain's own data (its last QPs again: nothing changes)
                    warm_at = now + WARM_EVERY_S  # and again until the request is in
                    if not warming:
                        warming, warmed = True, warmed + 1
            last, seq, n = _take_request(slots, last, x)  # before a command: it came after this request
            if seq >= 0:
                if shadow is not None:
                    due = next_due(due, time.perf_counter(), period, dt)
                    warm_at, warming = due - warm_ahead_s, False
                preview = x[11 : 11 + 2 * n].reshape(2, n) if n else None
                du0, du1, status, slack, us, event = chain.solve_mpc(p, v, u, f, r, preview)
                text = event.encode()[:EVENT_BYTES]
                b = slots.res.begin()
                b[1], b[2], b[3], b[4], b[5], b[6], b[7], b[8] = seq, du0, du1, status, slack, us, warmed, len(text)
                ev[: len(text)] = text
                slots.res.end()
            if msg is None:
                continue
            if msg[:1] == b"C":
                name, args = json.loads(msg[1:])
                try:
                    if name not in SolverProcess.METHODS:
                        raise ValueError(f"not a solver command: {name!r}")
                    getattr(chain, name)(*args)
                    if shadow is not None:
                        getattr(shadow, name)(*args)
                    out = b"A"
                except Exception as exc:  # noqa: BLE001 - answered, the RT process raises it
                    out = b"E" + f"{type(exc).__name__}: {exc}".encode()
            else:
                out = b"E" + f"unknown message {msg[:1]!r}".encode()
            try:
                conn.send_bytes(out)
            except (OSError, EOFError):
                return
    finally:
        del ev  # the block's export, before it closes
        slots.close()


class SolverProcess:
    """The handle of a solver process (see the module doc).

    ``chain_cfg``/``dt``: the :class:`~experiment.control.chain.ChainConfig` and loop period (s) of the chain it
    serves; ``priority``: SCHED_FIFO priority (None: ordinary scheduling, no memory lock); ``cpus``: the CPUs it
    may run on (None: all); ``warm_ahead_s`` (s): the shadow solve this long before a request is due (None: none;
    see the module doc). The starter owns the shared block (unlinked by :meth:`stop`).
    """

    METHODS = ("set_limits", "set_budget", "reset")

    def __init__(
        self,
        chain_cfg: Any,
        dt: float,
        priority: int | None = None,
        cpus: set[int] | None = None,
        warm_ahead_s: float | None = WARM_AHEAD_S,
    ) -> None:
        if warm_ahead_s is not None and not warm_ahead_s > 0:
            raise ValueError(f"warm_ahead_s must be > 0 s or None, got {warm_ahead_s}")
        self.chain_cfg = chain_cfg
        self.dt = dt
        self.warm_ahead_s = warm_ahead_s
        self.warm_solves = 0  # the requests the shadow had warmed for (warm ahead), as of the last result collected
        self.priority = priority
        self.cpus = set(cpus) if cpus else None
        self.proc: Any = None
        self.conn: Any = None
        self.info: dict[str, Any] = {}
        self.lost: str | None = None
        self.slots: _Slots | None = None
        self._pid: int | None = None
        self._owner = False

    def start(self, timeout: float = 60.0) -> SolverProcess:
        """Spawn the process and wait until it has built and warmed up its chain; :class:`SolverLost` if not."""
        from experiment.control.chain import ControlChain

        horizon = ControlChain(self.chain_cfg, self.dt).horizon
        self.slots, self._owner = _Slots(None, horizon), True
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe(duplex=True)
        args = (child, self.chain_cfg, self.dt, self.priority, self.cpus, self.slots.shm.name, self.warm_ahead_s)
        self.proc = ctx.Process(target=_solver_main, args=args, name="phri-solver", daemon=True)
        self.proc.start()
        child.close()
        self.conn = parent
        try:
            msg = self._answer(timeout)
        except SolverLost:
            self.stop()
            raise
        if msg[:1] != b"A":
            self.stop()
            raise SolverLost(f"MPC solver process did not start: {msg[1:].decode(errors='replace')}")
        self.info = json.loads(msg[1:])
        return self

    @property
    def handover(self) -> tuple[Any, int, str, int]:
        """What another process needs to use this solver process (:meth:`over`): pipe end, pid, block, horizon."""
        assert self.slots is not None
        return self.conn, self.pid, self.slots.shm.name, self.slots.horizon

    @classmethod
    def over(cls, conn: Any, pid: int, block: str, horizon: int) -> SolverProcess:
        """The handle, in another process, of a solver process started elsewhere (:attr:`handover`: the RT
        process's, its protocol process having started it)."""
        self = cls(None, 0.0)
        self.conn, self._pid, self.slots = conn, pid, _Slots(block, horizon)
        return self

    def release(self) -> Any:
        """Give the pipe end up (to hand it to another process): this handle keeps the process itself (its exit
        code, :meth:`stop`) and the block; the solver process ends when the other end's holder closes it."""
        conn, self.conn = self.conn, None
        return conn

    @property
    def pid(self) -> int | None:
        return self._pid if self.proc is None else self.proc.pid

    def _lose(self, why: str) -> SolverLost:
        if self.lost is None:
            code = "" if self.proc is None else f"; exit code {self.proc.exitcode}"
            self.lost = f"MPC solver process {self.pid} lost ({why}{code})"
        return SolverLost(self.lost)

    def _answer(self, timeout: float) -> bytes:
        """The solver process's answer to a command (or its start)."""
        try:
            if self.conn.poll(timeout):
                return self.conn.recv_bytes()
        except (EOFError, OSError) as exc:
            raise self._lose(type(exc).__name__) from exc
        raise self._lose(f"no answer within {timeout:g} s")

    def _check_alive(self) -> None:
        """Raise :class:`SolverLost` if the solver process's pipe is at end-of-file (it is gone)."""
        try:
            if self.conn.poll(0):
                self.conn.recv_bytes()  # nothing is due now: end-of-file raises
        except (EOFError, OSError) as exc:
            raise self._lose(type(exc).__name__) from exc

    def submit(
        self,
        seq: int,
        p: np.ndarray,
        v: np.ndarray,
        u_safe: np.ndarray,
        fh_mean: np.ndarray,
        r: np.ndarray,
        r_preview: np.ndarray | None = None,
    ) -> None:
        """Hand solve ``seq`` over (SI units as :meth:`ControlChain.solve_mpc`); no system call, returns at once."""
        if self.lost is not None:
            raise SolverLost(self.lost)
        lock = self.slots.req
        a = lock.begin()
        a[1] = seq
        a[2], a[3] = p.tolist()
        a[4], a[5] = v.tolist()
        a[6], a[7] = u_safe.tolist()
        a[8], a[9] = float(fh_mean[0]), float(fh_mean[1])
        a[10], a[11] = float(r[0]), float(r[1])
        if r_preview is None:
            a[12] = 0.0
        else:
            n = min(r_preview.shape[1], self.slots.horizon)
            a[12] = n
            self.slots.a[_REQ_N : _REQ_N + 2 * n] = r_preview[:, :n].ravel()  # the slot's numpy view
        lock.end()

    def collect(self, seq: int, wait: bool = False) -> tuple[float, float, int, float, float, str] | None:
        """The result of solve ``seq`` as :meth:`ControlChain.solve_mpc` returns it, or None if it is not back
        (``wait``: wait for it, up to :data:`LOST_AFTER_S`)."""
        if self.lost is not None:
            raise SolverLost(self.lost)
        slots = self.slots
        buf, ev0 = slots.shm.buf, slots.ev0

        def copy(b: memoryview) -> tuple[list[float], bytes] | None:
            if b[1] != seq:
                return None
            vals = b[2:9].tolist()  # du (2), status, slack, solve_us, requests warmed for, event length
            n = int(vals[6])
            return vals, bytes(buf[ev0 : ev0 + n]) if n else b""

        end = None
        while True:
            got = slots.res.read(copy)
            if got is not None and got[1] is not None:
                (du0, du1, status, slack, us, warmed, _), text = got[1]
                self.warm_solves = int(warmed)
                return du0, du1, int(status), slack, us, text.decode(errors="replace")
            if not wait:
                return None
            now = time.monotonic()
            end = end or now + LOST_AFTER_S
            if now > end:
                raise self._lose(f"no result within {LOST_AFTER_S:g} s")
            self._check_alive()
            time.sleep(POLL_S / 4)

    def missing(self) -> None:
        """A result was not back in time: :class:`SolverLost` if that is because the process is gone."""
        self._check_alive()

    def command(self, name: str, *args: Any) -> None:
        """Run ``ControlChain.<name>(*args)`` in the solver process, after every solve handed over before it."""
        if name not in self.METHODS:
            raise ValueError(f"not a solver command: {name!r}")
        if self.lost is not None:
            raise SolverLost(self.lost)
        try:
            self.conn.send_bytes(b"C" + json.dumps([name, list(args)]).encode())
        except (OSError, EOFError) as exc:
            raise self._lose(type(exc).__name__) from exc
        msg = self._answer(LOST_AFTER_S)
        if msg[:1] != b"A":
            raise ValueError(f"solver process: {name}: {msg[1:].decode(errors='replace')}")

    def stop(self, timeout: float = 5.0) -> None:
        """Close this pipe end and the block; where the process was started, wait for it to end (killed if it
        does not: it ends when the last pipe end closes) and unlink the block."""
        if self.conn is not None:
            with contextlib.suppress(OSError):
                self.conn.close()
            self.conn = None
        if self.proc is not None:
            self.proc.join(timeout)
            if self.proc.is_alive():
                self.proc.kill()
                self.proc.join(timeout)
            self.proc = None
        if self.slots is not None:
            self.slots.close(unlink=self._owner)
            self.slots = None

    def __enter__(self) -> SolverProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
