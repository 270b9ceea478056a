"""The MPC solver in its own process, beside the 1 kHz loop, as multi-rate robot controllers run their optimiser.

:class:`SolverProcess` runs a :class:`~experiment.control.chain.ControlChain` built on the RT process's chain
config in a spawned process and answers its solves (:meth:`ControlChain.solve_mpc`); the RT process's chain
(:meth:`ControlChain.attach_solver`) hands each MPC tick's state over (:meth:`submit`) and applies the result in
the next loop tick (:meth:`collect`): the timing of ``controller.mpc_delay_ticks: 1``, which virtual-time runs
(pilot, replay) simulate exactly. The tick no longer contains the solve, and the solve no longer shares the RT
process's interpreter (its GIL, its garbage, its cache).

Across the pipe (one :func:`multiprocessing.Pipe`, byte messages, in order):

=================  ==================================================================================
RT -> solver       ``S`` + seq, p, v, u_safe, mean human force, r (float64) [+ the (2, N) preview]
solver -> RT       ``R`` + seq, du (2), status, slack, solve time (us) + the event text
RT -> solver       ``C`` + a pickled ``(method, args)``: ``set_limits``, ``set_budget``, ``reset``
solver -> RT       ``A`` (done) or ``E`` + the error, for every ``C``
=================  ==================================================================================

Conventions, decided here:

* A result is matched by its sequence number; one not back when the next tick collects it is that tick's
  fallback (the chain decays u_safe toward zero within the du limits, the supervisor counts it) and is discarded
  when it arrives. In virtual time (no budget) :meth:`collect` waits for it, so the run is deterministic.
* The solver process's state advances with every solve it makes, a late one included (its warm start): a late
  result changes what the next solves start from, not what the device receives.
* Its death (killed, crashed) or a silence of :data:`LOST_AFTER_S` while waiting raises :class:`SolverLost` in
  the tick: the chain's exception path (zero command, ``CONTROLLER_EXCEPTION`` latched by the supervisor). A lost
  solver is not restarted: ``reset`` raises again, so the fault stays latched; the RT process must be started
  anew (the protocol process ends the session as for any fault that cannot be reset).
* The protocol process starts it (:class:`~experiment.rt.process.RTProcess`: a daemonic RT process may have no
  children) and hands its pipe end to the RT process (:meth:`release`, :meth:`over`); it dies with the RT
  process: end-of-file on its pipe ends it.
* Real time: SCHED_FIFO one below the loop (the emulated device's priority), on the CPUs the loop is not pinned
  to, memory locked, the numerics warmed up before ``ready`` (the placement as measured in docs/realtime.md).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import pickle
import signal
import struct
from typing import Any

import numpy as np

REQ = struct.Struct("<q10d")  # seq, p (2), v (2), u_safe (2), mean human force (2), r (2)
RES = struct.Struct("<q2dqdd")  # seq, du (2), status, slack, solve_us
LOST_AFTER_S = 5.0  # waiting this long for an answer (virtual time, commands) means the solver process is lost


class SolverLost(RuntimeError):
    """The solver process is gone (or silent): the tick that needed it fails closed."""


def _solver_main(conn: Any, chain_cfg: Any, dt: float, priority: int | None, cpus: set[int] | None) -> None:
    """Entry point of the solver process: build the chain, apply the real-time settings, warm up, serve."""
    from experiment.control.chain import ControlChain
    from experiment.rt.realtime import apply_realtime

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the whole group: the RT process decides
    try:
        chain = ControlChain(chain_cfg, dt)
        rep = apply_realtime(priority, cpus, lock_memory=priority is not None)
        chain.warm_up()
    except Exception as exc:  # noqa: BLE001 - reported to the RT process, which raises
        conn.send_bytes(b"E" + f"{type(exc).__name__}: {exc}".encode())
        return
    conn.send_bytes(b"A" + pickle.dumps({"pid": os.getpid(), "applied": rep.applied, "failed": rep.failed}))
    p, v, u, f, r = (np.zeros(2) for _ in range(5))
    head = REQ.size + 1
    while True:
        try:
            msg = conn.recv_bytes()
        except (EOFError, OSError):
            return  # the RT process is gone
        tag = msg[:1]
        if tag == b"S":
            (seq, p[0], p[1], v[0], v[1], u[0], u[1], f[0], f[1], r[0], r[1]) = REQ.unpack_from(msg, 1)
            preview = None
            if len(msg) > head:
                preview = np.frombuffer(msg, dtype="<f8", offset=head).reshape(2, -1)
            du0, du1, status, slack, us, event = chain.solve_mpc(p, v, u, f, r, preview)
            out = b"R" + RES.pack(seq, du0, du1, status, slack, us) + event.encode()
        elif tag == b"C":
            name, args = pickle.loads(msg[1:])
            try:
                getattr(chain, name)(*args)
                out = b"A"
            except Exception as exc:  # noqa: BLE001 - answered, the RT process raises it
                out = b"E" + f"{type(exc).__name__}: {exc}".encode()
        else:
            out = b"E" + f"unknown message {tag!r}".encode()
        try:
            conn.send_bytes(out)
        except (OSError, EOFError):
            return


class SolverProcess:
    """The RT process's handle of its solver process (see the module doc).

    ``chain_cfg``/``dt``: the :class:`~experiment.control.chain.ChainConfig` and loop period (s) of the chain it
    serves; ``priority``: SCHED_FIFO priority (None: ordinary scheduling, no memory lock); ``cpus``: the CPUs it
    may run on (None: all). Start it before the caller's own real-time settings: a spawned process inherits
    SCHED_FIFO and the CPU mask through ``exec``.
    """

    METHODS = ("set_limits", "set_budget", "reset")

    def __init__(self, chain_cfg: Any, dt: float, priority: int | None = None, cpus: set[int] | None = None) -> None:
        self.chain_cfg = chain_cfg
        self.dt = dt
        self.priority = priority
        self.cpus = set(cpus) if cpus else None
        self.proc: Any = None
        self.conn: Any = None
        self.info: dict[str, Any] = {}
        self.lost: str | None = None
        self._pid: int | None = None
        self._req = bytearray(1 + REQ.size)
        self._req[0:1] = b"S"

    def start(self, timeout: float = 60.0) -> SolverProcess:
        """Spawn the process and wait until it has built and warmed up its chain; :class:`SolverLost` if not."""
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe(duplex=True)
        args = (child, self.chain_cfg, self.dt, self.priority, self.cpus)
        self.proc = ctx.Process(target=_solver_main, args=args, name="phri-solver", daemon=True)
        self.proc.start()
        child.close()
        self.conn = parent
        msg = self._answer(timeout)
        if msg[:1] != b"A":
            self.stop()
            raise SolverLost(f"MPC solver process did not start: {msg[1:].decode(errors='replace')}")
        self.info = pickle.loads(msg[1:])
        return self

    @classmethod
    def over(cls, conn: Any, pid: int) -> SolverProcess:
        """The handle, in another process, of a solver process started elsewhere (its pipe end handed over: the RT
        process's, its protocol process having started it)."""
        self = cls.__new__(cls)
        cls.__init__(self, None, 0.0)
        self.conn, self._pid = conn, pid
        return self

    def release(self) -> Any:
        """Give the pipe end up (to hand it to another process): this handle keeps the process itself (its exit
        code, :meth:`stop`), the other end's holder talks to it; the solver process ends when that end closes."""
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
        """The next message that is not a solve result (those are stale here: a command runs between ticks)."""
        try:
            while self.conn.poll(timeout):
                msg = self.conn.recv_bytes()
                if msg[:1] != b"R":
                    return msg
            raise self._lose(f"no answer within {timeout:g} s")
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
        """Hand one solve over (SI units as :meth:`ControlChain.solve_mpc`); returns at once."""
        if self.lost is not None:
            raise SolverLost(self.lost)
        p0, p1 = p.tolist()
        v0, v1 = v.tolist()
        u0, u1 = u_safe.tolist()
        f0, f1 = fh_mean
        REQ.pack_into(self._req, 1, seq, p0, p1, v0, v1, u0, u1, float(f0), float(f1), float(r[0]), float(r[1]))
        msg = self._req if r_preview is None else self._req + np.ascontiguousarray(r_preview, "<f8").tobytes()
        try:
            self.conn.send_bytes(msg)
        except (OSError, EOFError) as exc:
            raise self._lose(type(exc).__name__) from exc

    def collect(self, seq: int, wait: bool = False) -> tuple[float, float, int, float, float, str] | None:
        """The result of solve ``seq`` as :meth:`ControlChain.solve_mpc` returns it, or None if it is not back
        (``wait``: wait for it, up to :data:`LOST_AFTER_S`). Older results still queued are discarded."""
        if self.lost is not None:
            raise SolverLost(self.lost)
        conn = self.conn
        try:
            while conn.poll(LOST_AFTER_S if wait else 0):
                msg = conn.recv_bytes()
                got, du0, du1, status, slack, us = RES.unpack_from(msg, 1)
                if got == seq:
                    return du0, du1, status, slack, us, msg[1 + RES.size :].decode()
        except (EOFError, OSError) as exc:
            raise self._lose(type(exc).__name__) from exc
        if wait:
            raise self._lose(f"no result within {LOST_AFTER_S:g} s")
        return None

    def command(self, name: str, *args: Any) -> None:
        """Run ``ControlChain.<name>(*args)`` in the solver process, after every solve handed over before it."""
        if name not in self.METHODS:
            raise ValueError(f"not a solver command: {name!r}")
        if self.lost is not None:
            raise SolverLost(self.lost)
        try:
            self.conn.send_bytes(b"C" + pickle.dumps((name, args)))
        except (OSError, EOFError) as exc:
            raise self._lose(type(exc).__name__) from exc
        msg = self._answer(LOST_AFTER_S)
        if msg[:1] != b"A":
            raise ValueError(f"solver process: {name}: {msg[1:].decode(errors='replace')}")

    def stop(self, timeout: float = 5.0) -> None:
        """Close this pipe end; then, where the process was started, wait for it to end (killed if it does not:
        it ends when the last end closes)."""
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

    def __enter__(self) -> SolverProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
