"""``phri bench power``: wall time of ``phri power`` (10 sample sizes x 1000 studies, fast path) and the speed-up
of ``phri pilot --jobs 2`` over ``--jobs 1`` on the same participants, in the same run (issue 16).

1. The closed-loop cache of ``--protocol`` is completed first in ``--cache`` (on ``--jobs`` Dask workers; reported,
   not timed: it is built once per protocol + controller + code and reused); then
   ``phri power PROTOCOL --n 8:44:4 --sims 1000`` runs as a subprocess with ``--jobs 1`` and with ``--jobs J``,
   each timed from start to exit (interpreter start, imports, the Dask cluster, simulation, analysis, files);
   the two ``power.csv`` are checked equal. Target < 60 s (each run).
2. ``phri pilot PILOT_PROTOCOL --participants 4 --no-traces`` with ``--jobs 1`` and with ``--jobs 2`` (fresh
   trees, same seed), each timed as a subprocess, ``--repeat`` times in alternation (best of each kept, as
   ``timeit`` does: on a shared machine the best run is the one least disturbed); the ratings of the trees are
   checked equal. Target speed-up (best ``--jobs 1`` / best ``--jobs 2``) >= 1.7.
3. The machine's own ceiling for that speed-up, in the same run, before and after the pilot runs: one
   CPU-bound pure-Python process alone, then two identical ones at once (:func:`two_process_ceiling`); the
   ceiling is ``2 x alone / the slower of the two``, the speed-up two jobs could reach if Dask cost nothing
   (2.0 on two idle physical cores; measured 1.2-1.7 on the 2-vCPU firecracker VM of issue 16, whose vCPUs
   share the host). The pilot's speed-up is printed as a share of each (a ceiling above 2 is flagged: the host's
   speed drifted during it): the 1.7x target is a figure of the machine as much as of the code, and this line
   tells the two apart. The target's verdict is unchanged.

Beside the figures: ``sum(range(1000))`` timed by :mod:`timeit` in the same run (best of 5) and the 1-minute
load average, before and after, so a figure from a loaded machine can be read against a quiet one. The last two
lines give each target as ``PASS`` or ``NOT met``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

from experiment.resources import data_dir

REPO = Path(__file__).resolve().parents[2]
POWER_TARGET_S = 60.0
SPEEDUP_TARGET = 1.7


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--protocol", type=Path, default=data_dir("protocols") / "exp2.yaml", help="phri power's protocol")
    p.add_argument("--cache", type=Path, default=REPO / "out" / "fastpath", help="closed-loop cache folder")
    p.add_argument(
        "--cache-participants", type=int, default=16, help="closed-loop participants in the cache (default 16)"
    )
    p.add_argument("--n", default="8:44:4", help="sample sizes (default 8:44:4: 10 sizes)")
    p.add_argument("--sims", type=int, default=1000, help="studies per sample size (default 1000)")
    p.add_argument("--jobs", type=int, default=2, help="Dask workers of the parallel phri power run (default 2)")
    p.add_argument("--pilot-protocol", type=Path, default=data_dir("protocols") / "exp2_pilot.yaml")
    p.add_argument("--pilot-participants", type=int, default=4)
    p.add_argument("--repeat", type=int, default=1, help="pilot runs per --jobs setting, best kept (default 1)")
    p.add_argument("--skip-pilot", action="store_true", help="only the power part")
    p.add_argument("--skip-power", action="store_true", help="only the pilot part")


def timeit_us() -> float:
    """Best of 5 of ``sum(range(1000))`` in microseconds (the figure ``python -m timeit`` prints)."""
    t = timeit.Timer("sum(range(1000))")
    number, _ = t.autorange()
    return min(t.repeat(5, number)) / number * 1e6


def baseline(when: str) -> str:
    line = f"timeit sum(range(1000)): {timeit_us():.1f} usec per loop, load average {os.getloadavg()[0]:.2f} ({when})"
    print(line, flush=True)
    return line


def timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"phri bench power: {' '.join(cmd[2:])} failed ({r.returncode}):\n{r.stderr[-2000:]}")
    return wall


#: ~1 s of pure-Python integer work on the 2-core machine (no memory traffic, no I/O, no threads)
CEILING_CODE = (
    "import time\nt = time.perf_counter()\nx = 0\nfor i in range(8_000_000):\n    x += i\n"
    "print(time.perf_counter() - t)"
)


def two_process_ceiling(repeat: int = 3) -> tuple[float, float, float]:
    """The speed-up two independent CPU-bound processes get on this machine: ``(alone_s, together_s, ceiling)``,
    ``alone_s`` the best of ``repeat`` single runs of :data:`CEILING_CODE`, ``together_s`` the best over
    ``repeat`` rounds of the slower of two started at once, ``ceiling = 2 * alone_s / together_s``. On a host
    whose speed drifts the figure is noisy (a single round has given 2.37, more than two cores can give)."""

    def start() -> subprocess.Popen[str]:
        return subprocess.Popen([sys.executable, "-c", CEILING_CODE], stdout=subprocess.PIPE, text=True)

    def seconds(proc: subprocess.Popen[str]) -> float:
        out, _ = proc.communicate()
        return float(out)

    alone, together = [], []
    for _ in range(repeat):  # interleaved: this host's speed drifts by tens of % within a minute
        alone.append(seconds(start()))
        together.append(max(seconds(p) for p in [start(), start()]))
    return min(alone), min(together), 2.0 * min(alone) / min(together)


def print_ceiling(when: str) -> float:
    """Measure :func:`two_process_ceiling`, print it as a line, return the ceiling."""
    alone, together, ceiling = two_process_ceiling()
    print(
        f"machine ceiling for 2 jobs ({when}): {ceiling:.2f}x (one CPU-bound process alone {alone:.2f} s, "
        f"two at once {together:.2f} s)",
        flush=True,
    )
    return ceiling


def phri(*args: str) -> list[str]:
    return [sys.executable, "-m", "experiment", *args]


def verdict(ok: bool) -> str:
    return "PASS" if ok else "NOT met"


def power_part(args: argparse.Namespace, tmp: Path) -> str:
    from analysis.cmd_power import UNIT_MODULES
    from analysis.power_sim import parse_n_grid
    from experiment import parallel
    from experiment.protocol import fastpath as fp

    t0 = time.perf_counter()
    cache = fp.load_cache(args.protocol, folder=args.cache)
    if cache is None or len(cache.rows) < args.cache_participants:
        with parallel.dask_client(args.jobs, None, UNIT_MODULES) as client:
            closed_loop = parallel.mapper(client=client, desc="closed loop", unit="participant")
            cache = fp.build_cache(
                args.protocol, n=args.cache_participants, folder=args.cache, map_fn=closed_loop, progress=print
            )
    print(f"closed-loop cache: {len(cache.usable)} usable participants ready in {time.perf_counter() - t0:.1f} s")
    k = len(parse_n_grid(args.n))
    walls = {}
    for jobs in dict.fromkeys((1, args.jobs)):
        cmd = phri(
            "power", str(args.protocol), "--n", args.n, "--sims", str(args.sims), "--jobs", str(jobs),
            "--cache", str(args.cache), "--cache-participants", str(args.cache_participants),
            "--out", str(tmp / f"power-j{jobs}"),
        )  # fmt: skip
        walls[jobs] = timed(cmd)
        print(f"phri power, {k} sizes x {args.sims} studies, --jobs {jobs}: {walls[jobs]:.1f} s wall", flush=True)
    tables = {j: (tmp / f"power-j{j}" / "power.csv").read_text() for j in walls}
    same = "identical" if len(set(tables.values())) == 1 else "DIFFERENT"
    best = min(walls.values())
    runs = ", ".join(f"--jobs {j} {w:.1f} s" for j, w in walls.items())
    return (
        f"TARGET phri power grid ({k} sizes x {args.sims} studies) < {POWER_TARGET_S:.0f} s: "
        f"{verdict(max(walls.values()) < POWER_TARGET_S)} ({runs}; best {best:.1f} s; power.csv {same})"
    )


def pilot_part(args: argparse.Namespace, tmp: Path) -> list[str]:
    c_before = print_ceiling("before the pilot runs")
    walls: dict[int, list[float]] = {1: [], 2: []}
    for rep in range(args.repeat):
        for jobs in (1, 2):
            data = tmp / f"pilot-j{jobs}-r{rep}"
            cmd = phri(
                "pilot", str(args.pilot_protocol), "--participants", str(args.pilot_participants),
                "--seed", "1", "--jobs", str(jobs), "--data", str(data), "--no-traces",
            )  # fmt: skip
            walls[jobs].append(timed(cmd))
            n = args.pilot_participants
            print(f"phri pilot, {n} participants, --jobs {jobs}: {walls[jobs][-1]:.1f} s wall", flush=True)
    ratings = [sorted(p.read_text() for p in (tmp / f"pilot-j{j}-r0").rglob("ratings.tsv")) for j in (1, 2)]
    same = "identical" if ratings[0] == ratings[1] and ratings[0] else "DIFFERENT"
    b1, b2 = min(walls[1]), min(walls[2])
    ratio = b1 / b2
    c_after = print_ceiling("after the pilot runs")
    shares = ", ".join(
        f"{100 * ratio / c:.0f} % of {c:.2f}x {when}{' (drifted: above 2, the host changed speed meanwhile)' * (c > 2)}"
        for when, c in (("before", c_before), ("after", c_after))
    )
    return [
        f"pilot speed-up {ratio:.2f}x against the machine's ceiling: {shares}",
        f"TARGET phri pilot --jobs 2 speed-up over --jobs 1 ({args.pilot_participants} participants) >= "
        f"{SPEEDUP_TARGET}x: {verdict(ratio >= SPEEDUP_TARGET)} ({ratio:.2f}x: {b1:.1f} s vs {b2:.1f} s, best of "
        f"{args.repeat}; ratings {same})",
    ]


def run(args: argparse.Namespace) -> int:
    before = baseline("before")
    results = []
    with tempfile.TemporaryDirectory(prefix="phri-bench-power-") as tmp:
        if not args.skip_power:
            results.append(power_part(args, Path(tmp)))
        if not args.skip_pilot:
            results += pilot_part(args, Path(tmp))
    after = baseline("after")
    print(f"same-run baseline: {before.split(': ', 1)[1]}; {after.split(': ', 1)[1]}")
    for line in results:
        print(line)
    return 0
