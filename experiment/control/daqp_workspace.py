"""One daqp QP workspace driven through daqp's C API (``setup_daqp``, ``daqp_update_ldp``, ``daqp_solve``).

Why not ``daqp.Model``: its Python wrapper costs more per solve than a GPC axis needs. Each ``update`` parses
keywords and re-acquires a buffer per array; each ``solve`` builds an info dict and copies the solution and all
the multipliers (163 for a GPC axis) into new arrays; both release the GIL around a few microseconds of C. Here
the problem struct points once at the caller's arrays (the QP's ``f`` and bounds are rewritten in place before
each solve), and a solve is two foreign calls that write into preallocated ``x`` and ``lam``. The C calls and
their arguments are those ``daqp.Model`` makes (same workspace set-up, update mask f + bounds, the working set
kept between solves as the warm start), so the solutions are bit-identical
(``tests/unit/test_control_daqp_workspace.py``).

The calls hold the GIL (``ctypes.PyDLL``): a solve is ~10 us of C, and releasing the GIL there would let another
Python thread of the RT process (the recorder's writer) take it mid-tick, the loop then waiting up to the GIL switch
interval (``sys.getswitchinterval()``) to get it back.

The C structs are those of daqp 0.11.0, the version pinned in ``pyproject.toml`` (``DAQPProblem`` 80 bytes,
``DAQPResult`` 64 bytes, ``DAQPWorkspace`` 328 bytes, read from the installed binary); another version is refused
at construction rather than risked.
"""

from __future__ import annotations

import ctypes
import weakref
from importlib.metadata import version
from typing import Any

import numpy as np

VERIFIED_VERSIONS = ("0.11.0",)  # daqp versions whose C struct layouts below were checked against the binary
UPDATE_F_AND_BOUNDS = 4 | 8  # DAQP_UPDATE_v | DAQP_UPDATE_d: the mask daqp.Model.update(f=, bupper=, blower=) uses
EXIT_OPTIMAL = 1
_WORKSPACE_BYTES = 1024  # >= sizeof(DAQPWorkspace) (328 in 0.11.0); zeroed, as calloc leaves it for setup_daqp

_ptr = ctypes.c_void_p


class _Problem(ctypes.Structure):  # DAQPProblem (include/types.h)
    _fields_ = [
        ("n", ctypes.c_int),
        ("m", ctypes.c_int),
        ("ms", ctypes.c_int),
        ("H", _ptr),
        ("f", _ptr),
        ("A", _ptr),
        ("bupper", _ptr),
        ("blower", _ptr),
        ("sense", _ptr),
        ("break_points", _ptr),
        ("nh", ctypes.c_int),
        ("problem_type", ctypes.c_int),
    ]


class _Result(ctypes.Structure):  # DAQPResult (include/api.h)
    _fields_ = [
        ("x", _ptr),
        ("lam", _ptr),
        ("fval", ctypes.c_double),
        ("soft_slack", ctypes.c_double),
        ("exitflag", ctypes.c_int),
        ("iter", ctypes.c_int),
        ("nodes", ctypes.c_int),
        ("solve_time", ctypes.c_double),
        ("setup_time", ctypes.c_double),
    ]


def _load() -> tuple[Any, str]:
    """The C functions of the installed daqp extension module, or None and why not. Run once at import, so that
    no set-up in a real-time process (the RT process opens the device before it builds the chain) pays for it."""
    try:
        import daqp
    except ImportError as exc:
        return None, f"daqp is not installed ({exc})"
    have = version("daqp")
    if have not in VERIFIED_VERSIONS:
        return None, (
            f"daqp {have}: the C struct layouts in {__name__} were verified for {', '.join(VERIFIED_VERSIONS)} "
            "only (pyproject.toml pins it); check them against the new version's headers before allowing it"
        )
    assert ctypes.sizeof(_Problem) == 80 and ctypes.sizeof(_Result) == 64
    lib = ctypes.PyDLL(daqp.__file__)
    lib.setup_daqp.argtypes, lib.setup_daqp.restype = [_ptr, _ptr, _ptr], ctypes.c_int
    # the per-solve calls carry no argtypes (converting arguments through them costs ~0.3 us a call here):
    # they are always called with c_void_p objects built once and a Python int (passed as a C int)
    lib.daqp_update_ldp.restype = ctypes.c_int
    lib.daqp_solve.restype = None
    lib.free_daqp_workspace.argtypes, lib.free_daqp_workspace.restype = [_ptr], None
    lib.free_daqp_ldp.argtypes, lib.free_daqp_ldp.restype = [_ptr], None
    return lib, ""


_LIB, _LIB_ERROR = _load()


def _free(lib: Any, work: ctypes.Array, _referenced: object) -> None:
    lib.free_daqp_workspace(ctypes.addressof(work))  # the order of daqp.Model's dealloc
    lib.free_daqp_ldp(ctypes.addressof(work))


def _array(a: np.ndarray, dtype: type, name: str) -> np.ndarray:
    if a.dtype != dtype or not a.flags.c_contiguous:
        raise ValueError(f"{name} must be a C-contiguous {np.dtype(dtype).name} array (it is read in place)")
    return a


class DaqpWorkspace:
    """The QP ``min 0.5 z'Hz + f'z`` s.t. ``blower <= [z_simple; A z] <= bupper`` (daqp's convention: the first
    ``len(bupper) - A.shape[0]`` bounds are simple bounds on z), set up once on the caller's arrays.

    ``solve()`` re-reads ``f``, ``bupper`` and ``blower`` in place (fill them, then solve), leaves the solution in
    :attr:`x` and the multipliers in :attr:`lam` (both overwritten by the next solve) and returns
    ``(exitflag, iterations)``; ``exitflag == EXIT_OPTIMAL`` is an optimal solution. ``H``, ``A`` and ``sense``
    are read at set-up. The arrays must stay alive and in place for the life of the workspace (it keeps
    references to them). A failed set-up (``setup_flag < 0``, e.g. a lower bound above its upper bound) does not
    raise: every solve then returns that flag, as a failed update returns its own.
    """

    def __init__(
        self, H: np.ndarray, f: np.ndarray, A: np.ndarray, bupper: np.ndarray, blower: np.ndarray, sense: np.ndarray
    ) -> None:
        if _LIB is None:
            raise RuntimeError(_LIB_ERROR)
        lib = _LIB
        n, m, m_a = f.shape[0], bupper.shape[0], A.shape[0]
        if H.shape != (n, n) or A.shape[1] != n or blower.shape != (m,) or sense.shape != (m,) or m < m_a:
            raise ValueError(f"inconsistent QP shapes: H {H.shape}, f {f.shape}, A {A.shape}, bounds {m}")
        self._arrays = tuple(
            _array(a, t, k)
            for a, t, k in (
                (H, np.float64, "H"),
                (f, np.float64, "f"),
                (A, np.float64, "A"),
                (bupper, np.float64, "bupper"),
                (blower, np.float64, "blower"),
                (sense, np.intc, "sense"),
            )
        )
        self._qp = _Problem(n, m, m - m_a, *(a.ctypes.data for a in self._arrays), None, 0, 0)
        self._work = ctypes.create_string_buffer(_WORKSPACE_BYTES)
        setup_time = ctypes.c_double(0.0)
        self.setup_flag = int(
            lib.setup_daqp(ctypes.addressof(self._qp), ctypes.addressof(self._work), ctypes.addressof(setup_time))
        )
        # the workspace points at the problem struct and the arrays: keep them alive until it is freed
        self._finalizer = weakref.finalize(self, _free, lib, self._work, (self._qp, self._arrays))
        self.x = np.zeros(n)
        self.lam = np.zeros(m)
        self.optimal = False  # the last solve ended optimal (what :meth:`rehearse` needs)
        self._res = _Result(self.x.ctypes.data, self.lam.ctypes.data)
        self._work_p, self._qp_p, self._res_p = (_ptr(ctypes.addressof(o)) for o in (self._work, self._qp, self._res))
        self._update, self._solve = lib.daqp_update_ldp, lib.daqp_solve

    def solve(self) -> tuple[int, int]:
        """Update the LDP from the current f and bounds and solve it, warm started from the last working set."""
        self.optimal = False
        if self.setup_flag < 0:
            return self.setup_flag, 0
        flag = self._update(UPDATE_F_AND_BOUNDS, self._work_p, self._qp_p)
        if flag < 0:  # e.g. a lower bound above its upper bound
            return flag, 0
        self._solve(self._res_p, self._work_p)
        res = self._res
        self.optimal = res.exitflag == EXIT_OPTIMAL
        return res.exitflag, res.iter

    def rehearse(self) -> bool:
        """Solve the last QP again, so that this workspace's data is in cache for the next solve (the MPC solver
        process does it just before a request is due). From that QP's own optimal working set the solve ends in one
        iteration with the same working set, solution and multipliers, bit for bit
        (``tests/unit/test_control_daqp_workspace.py``): the next solve sees nothing of it. Only after an optimal
        solve, and the caller must not have rewritten ``f`` or the bounds since (the GPC writes them only right
        before a solve); returns whether it solved."""
        if not self.optimal:
            return False
        self._update(UPDATE_F_AND_BOUNDS, self._work_p, self._qp_p)
        self._solve(self._res_p, self._work_p)
        return True

    def close(self) -> None:
        """Free the C workspace now (otherwise when the object is collected)."""
        self._finalizer()
