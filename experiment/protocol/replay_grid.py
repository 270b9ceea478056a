"""``phri replay SOURCE --grid KEY=V1,V2,... [--grid ...] [--set ...] [--jobs N | --scheduler ADDR] --out DIR``.

A controller sweep over one recording. The grid points are the combinations of the ``--grid`` values (first key
slowest, last fastest), each on top of the ``--set`` changes. Point ``k`` replays every trace of SOURCE (as
``phri replay`` does, :func:`experiment.protocol.cmd_replay.replay_trace`) into ``OUT/point-KK/``: its own folder,
so the points run as independent Dask units (:mod:`experiment.parallel`) that never share a file; the replay is
deterministic, so the tables are the same for every ``--jobs``. Then this process writes:

* ``grid.csv``: one row per grid point: ``point``, one column per grid key (its value), and for every metric of
  :data:`~experiment.protocol.cmd_replay.METRICS` the mean over the replayed conditions of the replayed value
  (``<metric>``) and of its difference from the recording (``<metric>_diff``; empty where no condition has it);
* ``grid_conditions.csv``: the long table ``point, <keys>, trace, metric, recorded, replayed, difference``;
* ``grid.json``: source, sets, grid and per point its changes, folder and per-condition replay info;
* ``grid.png``: peak interaction force, time at the force bound, RMS error and misses against the first key, one
  line per combination of the other keys.

Nothing is replaced: an existing output file or point folder is refused before anything runs.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
from pathlib import Path
from typing import Any

from experiment.errors import UserError

MAX_POINTS = 1000
FIGURE_METRICS = ("peak_force_N", "time_at_force_bound_s", "rms_error_m", "misses")


def parse_grid(items: list[str]) -> list[tuple[str, list[str]]]:
    """``KEY=V1,V2`` strings -> [(key, [raw values])]; each value checked as a ``--set`` would be."""
    from experiment.protocol.replay import parse_sets

    grid: list[tuple[str, list[str]]] = []
    for item in items:
        key, sep, raw = item.partition("=")
        values = [v.strip() for v in raw.split(",")]
        if not sep or not key.strip() or not all(values):
            raise UserError(f"--grid {item}: expected KEY=V1,V2,... (e.g. controller.mpc.lam=0.3,0.5,0.7)")
        key = key.strip()
        if key in (k for k, _ in grid):
            raise UserError(f"--grid {item}: {key} given twice")
        if len(set(values)) != len(values):
            raise UserError(f"--grid {item}: a value is repeated")
        for v in values:
            parse_sets([f"{key}={v}"])
        grid.append((key, values))
    n = math.prod(len(v) for _, v in grid)
    if n > MAX_POINTS:
        raise UserError(f"--grid: {n} grid points; at most {MAX_POINTS}")
    return grid


def grid_points(grid: list[tuple[str, list[str]]]) -> list[dict[str, str]]:
    """Every combination as ``{key: raw value}`` (first key slowest)."""
    keys = [k for k, _ in grid]
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(v for _, v in grid))]


def replay_point(stems: list[str], set_text: list[str], out_dir: str) -> list[dict[str, Any]]:
    """Replay every trace with ``set_text`` into ``out_dir`` (a Dask unit); per trace its recorded and replayed
    summaries (recorded hits/misses from the session) and the replay info."""
    from experiment.protocol.replay import parse_sets, replay_trace, session_summary

    sets = parse_sets(set_text)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=False)
    conds = []
    for s in stems:
        stem = Path(s)
        rec, new, info = replay_trace(stem, out / stem.name, sets, set_text)
        recorded_events = session_summary(stem)
        for k in ("hits", "misses"):
            rec[k] = recorded_events.get(k, rec.get(k))
        conds.append({"trace": stem.name, "replayed": str(out / stem.name), "recorded": rec, "replay": new, **info})
    return conds


def mean_of(values: list[Any]) -> float | None:
    nums = [float(v) for v in values if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)]
    return sum(nums) / len(nums) if nums else None


def tables(
    points: list[dict[str, str]], results: list[list[dict[str, Any]]]
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(grid rows, long condition rows) from the per-point results."""
    from experiment.protocol.replay import METRICS

    grid_rows, long_rows = [], []
    for k, (pt, conds) in enumerate(zip(points, results, strict=True), start=1):
        row: dict[str, Any] = {"point": k, **pt}
        for m in METRICS:
            reps, diffs = [], []
            for c in conds:
                a, b = c["recorded"].get(m), c["replay"].get(m)
                d = b - a if isinstance(a, int | float) and isinstance(b, int | float) else None
                reps.append(b)
                diffs.append(d)
                long_rows.append(
                    {"point": k, **pt, "trace": c["trace"], "metric": m, "recorded": a, "replayed": b, "difference": d}
                )
            row[m] = mean_of(reps)
            row[f"{m}_diff"] = mean_of(diffs)
        grid_rows.append(row)
    return grid_rows, long_rows


def figure(grid: list[tuple[str, list[str]]], rows: list[dict[str, Any]], path: Path) -> None:
    """Selected metrics against the first grid key, a line per combination of the others."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import yaml

    first, rest = grid[0][0], [k for k, _ in grid[1:]]
    fig, axes = plt.subplots(1, len(FIGURE_METRICS), figsize=(3.3 * len(FIGURE_METRICS), 3.0), squeeze=False)
    groups: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in rest), []).append(r)
    for ax, m in zip(axes[0], FIGURE_METRICS, strict=True):
        for combo, rs in groups.items():
            xs = [yaml.safe_load(r[first]) for r in rs]
            numeric = all(isinstance(x, int | float) and not isinstance(x, bool) for x in xs)
            x = xs if numeric else list(range(len(xs)))
            y = [math.nan if r[m] is None else r[m] for r in rs]
            label = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in zip(rest, combo, strict=True)) or None
            ax.plot(x, y, "-o", ms=3, label=label)
            if not numeric:
                ax.set_xticks(x, [r[first] for r in rs])
        ax.set_xlabel(first)
        ax.set_title(f"{m} (mean over conditions)", fontsize=8)
    if rest:
        axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    with open(path, "x", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def run_grid(args: argparse.Namespace) -> int:
    from experiment import parallel
    from experiment.protocol.replay import configure, find_traces, parse_sets

    parallel.check_jobs(args.jobs, args.scheduler)
    base = parse_sets(args.set)
    grid = parse_grid(args.grid)
    grid_keys = {parse_sets([f"{k}={v[0]}"])[0][0] for k, v in grid}  # key paths after aliases
    if any(path in grid_keys for path, _ in base):
        raise UserError("--set and --grid change the same key; give it in one of them")
    points = grid_points(grid)
    stems = find_traces(args.source)
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: not a directory")
    names = ["grid.csv", "grid_conditions.csv", "grid.json", "grid.png"]
    folders = [out / f"point-{k:0{max(2, len(str(len(points))))}d}" for k in range(1, len(points) + 1)]
    for t in [out / n for n in names] + folders:
        if t.exists():
            raise UserError(f"{t}: exists; refusing to overwrite (choose another --out)")
    set_texts = [list(args.set) + [f"{k}={v}" for k, v in pt.items()] for pt in points]
    for text in set_texts:  # every point's controller is checked before anything runs
        sets = parse_sets(text)
        for stem in stems:
            configure(stem, sets, text)
    out.mkdir(parents=True, exist_ok=True)
    units = [([str(s) for s in stems], text, str(f)) for text, f in zip(set_texts, folders, strict=True)]
    results = parallel.run_units(
        replay_point,
        units,
        jobs=args.jobs,
        scheduler=args.scheduler,
        desc="replay grid",
        unit="point",
        line=lambda i, r, d: f"replay: point {i + 1} ({' '.join(set_texts[i])}) done ({d}/{len(units)})",
    )
    grid_rows, long_rows = tables(points, results)
    write_csv(out / "grid.csv", grid_rows)
    write_csv(out / "grid_conditions.csv", long_rows)
    doc = {
        "source": str(args.source),
        "set": list(args.set),
        "grid": [{"key": k, "values": v} for k, v in grid],
        "points": [
            {"point": k, "values": pt, "set": text, "folder": str(f), "conditions": conds}
            for k, (pt, text, f, conds) in enumerate(zip(points, set_texts, folders, results, strict=True), start=1)
        ],
    }
    with open(out / "grid.json", "x", encoding="utf-8") as fh:
        json.dump(doc, fh, indent=1)
        fh.write("\n")
    figure(grid, grid_rows, out / "grid.png")
    keys = [k for k, _ in grid]
    head = ["point", *keys, "peak_force_N", "time_at_force_bound_s", "rms_error_m", "misses"]
    print(f"replay grid over {args.source}: {len(points)} point(s) x {len(stems)} condition(s)")
    print("  ".join(f"{h.split('.')[-1]:>12}" for h in head))
    for r in grid_rows:
        cells = [r[h] for h in head]
        print("  ".join(f"{'-' if c is None else (f'{c:.4g}' if isinstance(c, float) else c):>12}" for c in cells))
    print(f"wrote {out / 'grid.csv'}, {out / 'grid_conditions.csv'}, {out / 'grid.json'}, {out / 'grid.png'}")
    return 0
