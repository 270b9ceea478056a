"""``phri bench power``: wall time of ``phri power`` (10 sample sizes x 1000 studies, fast path) and the speed-up
of ``phri pilot --jobs 2`` over ``--jobs 1`` on the same participants, in the same run (issue 16).

1. The closed-loop cache of ``--protocol`` is completed first in ``--cache`` (on ``--jobs`` Dask workers; reported,
   not timed: it is built once per protocol + controller + code and reused); then
   ``phri power PROTOCOL --n 8:44:4 --sims 1000 --jobs J`` runs as a subprocess, timed from start to exit
   (imports, the Dask cluster, simulation, analysis, files). Target < 60 s.
2. ``phri pilot PILOT_PROTOCOL --participants 4`` with ``--jobs 1`` and with ``--jobs 2`` (fresh trees, same seed),
   each timed as a subprocess; the ratings of the two trees are checked equal. Target speed-up >= 1.7.

Beside the figures: ``sum(range(1000))`` timed by :mod:`timeit` in the same run (best of 5), so a figure from a
loaded machine can be read against a quiet one.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

from experiment.resources import data_dir

REPO = Path(__file__).resolve().parents[2]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--protocol", type=Path, default=data_dir("protocols") / "exp2.yaml", help="phri power's protocol")
    p.add_argument("--cache", type=Path, default=REPO / "out" / "fastpath", help="closed-loop cache folder")
    p.add_argument("--cache-participants", type=int, default=40, help="closed-loop participants in the cache")
    p.add_argument("--n", default="8:44:4", help="sample sizes (default 8:44:4: 10 sizes)")
    p.add_argument("--sims", type=int, default=1000, help="studies per sample size (default 1000)")
    p.add_argument("--jobs", type=int, default=2, help="Dask workers of phri power (default 2)")
    p.add_argument("--pilot-protocol", type=Path, default=data_dir("protocols") / "exp2_pilot.yaml")
    p.add_argument("--pilot-participants", type=int, default=4)
    p.add_argument("--skip-pilot", action="store_true", help="only the power part")
    p.add_argument("--skip-power", action="store_true", help="only the pilot part")


def timeit_us() -> float:
    """Best of 5 of ``sum(range(1000))`` in microseconds (the figure ``python -m timeit`` prints)."""
    t = timeit.Timer("sum(range(1000))")
    number, _ = t.autorange()
    return min(t.repeat(5, number)) / number * 1e6


def timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"phri bench power: {' '.join(cmd[2:])} failed ({r.returncode}):\n{r.stderr[-2000:]}")
    return wall


def phri(*args: str) -> list[str]:
    return [sys.executable, "-m", "experiment", *args]


def run(args: argparse.Namespace) -> int:
    print(f"timeit sum(range(1000)): {timeit_us():.1f} usec per loop (this run's baseline)")
    with tempfile.TemporaryDirectory(prefix="phri-bench-power-") as tmp:
        if not args.skip_power:
            from analysis.cmd_power import UNIT_MODULES
            from analysis.power_sim import parse_n_grid
            from experiment import parallel
            from experiment.humans import fastpath as fp

            t0 = time.perf_counter()
            with parallel.dask_client(args.jobs, None, UNIT_MODULES) as client:
                closed_loop = parallel.mapper(client=client, desc="closed loop", unit="participant")
                cache = fp.build_cache(
                    args.protocol, n=args.cache_participants, folder=args.cache, map_fn=closed_loop, progress=print
                )
            print(f"closed-loop cache: {len(cache.usable)} participants ready in {time.perf_counter() - t0:.1f} s")
            cmd = phri(
                "power", str(args.protocol), "--n", args.n, "--sims", str(args.sims), "--jobs", str(args.jobs),
                "--cache", str(args.cache), "--cache-participants", str(args.cache_participants),
                "--out", str(Path(tmp) / "power"),
            )  # fmt: skip
            wall = timed(cmd)
            k = len(parse_n_grid(args.n))
            verdict = "meets" if wall < 60.0 else "misses"
            print(
                f"phri power: {k} sample sizes x {args.sims} studies (--jobs {args.jobs}) in {wall:.1f} s wall "
                f"(target < 60 s: {verdict})"
            )
        if not args.skip_pilot:
            walls = {}
            for jobs in (1, 2):
                data = Path(tmp) / f"pilot-j{jobs}"
                cmd = phri(
                    "pilot", str(args.pilot_protocol), "--participants", str(args.pilot_participants),
                    "--seed", "1", "--jobs", str(jobs), "--data", str(data), "--no-traces",
                )  # fmt: skip
                walls[jobs] = timed(cmd)
            a, b = (sorted(p.read_text() for p in (Path(tmp) / f"pilot-j{j}").rglob("ratings.tsv")) for j in (1, 2))
            same = "identical" if a == b else "DIFFERENT"
            ratio = walls[1] / walls[2]
            print(
                f"phri pilot, {args.pilot_participants} participants: --jobs 1 {walls[1]:.1f} s, --jobs 2 "
                f"{walls[2]:.1f} s: speed-up {ratio:.2f}x (target >= 1.7: {'meets' if ratio >= 1.7 else 'misses'}); "
                f"ratings {same}"
            )
    print(f"timeit sum(range(1000)): {timeit_us():.1f} usec per loop (again, after the runs)")
    return 0
