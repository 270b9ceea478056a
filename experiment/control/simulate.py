"""``phri simulate SCENARIO.yaml --out DIR``: closed-loop simulations of the paper's Sec. IV (Fig. 5-7).

One axis: the plant (Eq. 4, Table I) driven by u = u_safe of the GPC (the chain with the admittance off, as in
the paper's simulations) plus a scripted human force; the measured force is the mutual force u + f_h and the
estimator subtracts the last u (Sec. III). The reference is previewed over the horizon.

Human-force estimate (``human_estimate``): ``previous`` (default, the paper's "future values of f_h and u are
constant and equal to the previous step, k-1"): the solve at step k sees the mutual force of step k-1,
``u_{k-1} + f_h,k-1``, so the MPC learns of a push one step after it starts; ``current``: it sees
``u_{k-1} + f_h,k`` (the human force of the step being applied). The scenario key sets it per file,
``phri simulate --human-estimate`` for every file.

Scenario file (YAML)::

    name: fig5
    description: "..."
    duration_s: 10.0
    plant: {M: 40, D: 30, K: 10}        # the simulated axis (defaults: Table I)
    discretisation: euler               # or zoh (plant and MPC model)
    noise_std: 0.0                      # measurement noise on p (m)
    controller: {dt: 0.1, N: 30, ...}   # GPCParams; the MPC model defaults to the plant
    reference: {type: step, at_s: 0.0, from: 0.0, to: 5.0}
    human: [{start_s: 0.0, duration_s: 3.0, force_N: 1.0}]
    human_estimate: previous            # or current (see above)

Writes ``DIR/<name>.csv`` (t, r, p, v, u, du, f_h, slack, status), ``DIR/<name>.json`` (metrics) and
``DIR/<name>.png`` (plot in the style of the paper's figures).
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiment.control.chain import ChainConfig, ControlChain
from experiment.control.gpc import FALLBACK, GPCParams
from experiment.control.plant import AxisParams, AxisPlant
from experiment.errors import UserError
from experiment.protocol.yamlpos import read_yaml

SCENARIO_KEYS = {
    "name", "description", "duration_s", "plant", "discretisation", "noise_std", "controller", "reference",
    "human", "claim", "seed", "human_estimate",
}  # fmt: skip
HUMAN_ESTIMATES = ("previous", "current")


def load_scenario(path: Path) -> dict[str, Any]:
    """Read and validate a scenario file; UserError ``FILE:LINE: field: message`` for anything wrong."""
    text, d = read_yaml(path, "scenario")
    assert isinstance(d, dict)
    _validate_scenario(d, path, text)
    return d


_REFERENCE_KEYS = {"step": {"type", "at_s", "from", "to"}, "constant": {"type", "value"}}
_HUMAN_KEYS = {"start_s", "duration_s", "force_N"}
MAX_STEPS = 2_000_000  # duration_s / dt: a bound on memory and run time (200 s at 0.1 ms)


def _validate_scenario(d: dict[str, Any], path: Path, text: str) -> None:
    """Field-by-field checks of a scenario mapping (units: s, N, m); the first problem raises UserError."""
    from experiment.protocol.yamlpos import line_of

    def bad(loc: tuple[str | int, ...], msg: str) -> None:
        field = "".join(f"[{p}]" if isinstance(p, int) else (f".{p}" if i else p) for i, p in enumerate(loc))
        raise UserError(f"{path}:{line_of(text, loc) or 1}: {field}: {msg}")

    def number(loc: tuple[str | int, ...], v: object, lo: float | None = None, strict: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            bad(loc, f"must be a finite number, got {v!r}")
        if lo is not None and (v <= lo if strict else v < lo):
            bad(loc, f"must be {'>' if strict else '>='} {lo:g}, got {v!r}")
        return float(v)

    for key in d:
        if key not in SCENARIO_KEYS:
            bad((str(key),), "unknown scenario key")
    for key in ("name", "duration_s", "reference"):
        if key not in d:
            bad((key,), "required")
    name = d["name"]
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_-]{1,64}", name):
        bad(("name",), f"must be 1-64 letters, digits, '-' or '_' (it names the output files), got {name!r}")
    for key in ("description", "claim"):
        if key in d and not isinstance(d[key], str):
            bad((key,), f"must be text, got {type(d[key]).__name__}")
    duration = number(("duration_s",), d["duration_s"], 0.0, strict=True)
    if "seed" in d and (isinstance(d["seed"], bool) or not isinstance(d["seed"], int) or d["seed"] < 0):
        bad(("seed",), f"must be an integer >= 0, got {d['seed']!r}")
    if "noise_std" in d:
        number(("noise_std",), d["noise_std"], 0.0)
    if d.get("discretisation", "euler") not in ("euler", "zoh"):
        bad(("discretisation",), f"must be 'euler' or 'zoh', got {d['discretisation']!r}")
    plant = d.get("plant") or {}
    if not isinstance(plant, dict):
        bad(("plant",), "must be a mapping {M, D, K}")
    for key, v in plant.items():
        if key not in ("M", "D", "K"):
            bad(("plant", str(key)), "unknown plant parameter (M kg, D N s/m, K N/m)")
        number(("plant", key), v)
    try:
        plant_p = AxisParams(**plant)
    except ValueError as exc:
        bad(("plant",), str(exc))
    ctrl = d.get("controller") or {}
    if not isinstance(ctrl, dict):
        bad(("controller",), "must be a mapping of GPC parameters")
    ctrl = dict(ctrl)
    ctrl.setdefault("model", {"M": plant_p.M, "D": plant_p.D, "K": plant_p.K})
    ctrl.setdefault("discretisation", d.get("discretisation", "euler"))
    try:
        gp = GPCParams.from_dict(ctrl)
    except (ValueError, TypeError, KeyError) as exc:
        bad(("controller",), str(exc) or type(exc).__name__)
    if duration / gp.dt > MAX_STEPS:
        bad(("duration_s",), f"{duration:g} s is more than {MAX_STEPS} controller periods of {gp.dt:g} s")
    ref = d["reference"]
    if not isinstance(ref, dict):
        bad(("reference",), "must be a mapping {type: step|constant, ...}")
    kind = ref.get("type", "step")
    if kind not in _REFERENCE_KEYS:
        bad(("reference", "type"), f"must be one of {', '.join(_REFERENCE_KEYS)}, got {kind!r}")
    for key in ref:
        if key not in _REFERENCE_KEYS[kind]:
            bad(("reference", str(key)), f"unknown key for a {kind} reference")
    for key in _REFERENCE_KEYS[kind] - {"type"}:
        if key in ref or key in ("to", "value"):
            if key not in ref:
                bad(("reference", key), "required")
            number(("reference", key), ref[key], 0.0 if key == "at_s" else None)
    if "human_estimate" in d and d["human_estimate"] not in HUMAN_ESTIMATES:
        bad(("human_estimate",), f"must be one of {', '.join(HUMAN_ESTIMATES)}")
    human = d.get("human") or []
    if not isinstance(human, list):
        bad(("human",), "must be a list of pushes {start_s, duration_s, force_N}")
    for i, push in enumerate(human):
        if not isinstance(push, dict):
            bad(("human", i), "must be a mapping {start_s, duration_s, force_N}")
        for key in push:
            if key not in _HUMAN_KEYS:
                bad(("human", i, str(key)), "unknown key (start_s, duration_s, force_N)")
        for key in sorted(_HUMAN_KEYS):
            if key not in push:
                bad(("human", i, key), "required")
        number(("human", i, "start_s"), push["start_s"], 0.0)
        number(("human", i, "duration_s"), push["duration_s"], 0.0, strict=True)
        number(("human", i, "force_N"), push["force_N"])


def reference_at(ref: dict[str, Any], t: np.ndarray) -> np.ndarray:
    """The reference trajectory (m) at times ``t`` (s)."""
    kind = ref.get("type", "step")
    if kind == "step":
        return np.where(t >= float(ref.get("at_s", 0.0)), float(ref["to"]), float(ref.get("from", 0.0)))
    if kind == "constant":
        return np.full_like(t, float(ref["value"]))
    raise ValueError(f"unknown reference type {kind!r}")


def human_at(human: list[dict[str, Any]], t: float) -> float:
    """Scripted human force (N): a sum of rectangular pushes."""
    f = 0.0
    for push in human:
        if push["start_s"] <= t < push["start_s"] + push["duration_s"] - 1e-12:
            f += float(push["force_N"])
    return f


def simulate(sc: dict[str, Any], human_estimate: str | None = None) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Run one scenario; returns the per-tick trace and the metrics. ``human_estimate`` (previous | current)
    overrides the scenario's (default previous, see the module docstring)."""
    estimate = human_estimate or sc.get("human_estimate", "previous")
    if estimate not in HUMAN_ESTIMATES:
        raise ValueError(f"human_estimate: must be one of {', '.join(HUMAN_ESTIMATES)}, got {estimate!r}")
    plant_p = AxisParams(**(sc.get("plant") or {}))
    disc = sc.get("discretisation", "euler")
    ctrl = dict(sc.get("controller") or {})
    ctrl.setdefault("model", {"M": plant_p.M, "D": plant_p.D, "K": plant_p.K})
    ctrl.setdefault("discretisation", disc)
    gp = GPCParams.from_dict(ctrl)
    dt = gp.dt
    cfg = ChainConfig(mpc=gp, estimator="mutual", admittance_enabled=False)
    chain = ControlChain(cfg, dt=dt)
    plant = AxisPlant(plant_p, dt, disc, float(sc.get("noise_std", 0.0)), np.random.default_rng(sc.get("seed", 0)))
    n = int(round(float(sc["duration_s"]) / dt))
    t = np.arange(n) * dt
    N = gp.N
    r_all = reference_at(sc["reference"], np.arange(n + N + 1) * dt)
    human = sc.get("human") or []
    cols = {k: np.zeros(n) for k in ("t", "r", "p", "v", "u", "du", "f_h", "slack", "status")}
    preview = np.zeros((2, N))
    zeros = np.zeros(2)
    u_applied = 0.0
    fh_prev = 0.0
    for k in range(n):
        fh = human_at(human, t[k])
        y = plant.measure()
        # mutual force u_{k-1} + f_h as measured: of step k-1 (previous) or with this step's f_h (current)
        f_meas = np.array([u_applied + (fh_prev if estimate == "previous" else fh), 0.0])
        preview[0] = r_all[k + 1 : k + 1 + N]
        out = chain.step(np.array([y, 0.0]), np.array([plant.v, 0.0]), f_meas, zeros, r_preview=preview)
        u = float(out.u_safe[0])
        cols["t"][k], cols["r"][k], cols["p"][k], cols["v"][k] = t[k], r_all[k], plant.p, plant.v
        cols["u"][k], cols["du"][k], cols["f_h"][k] = u, u - u_applied, fh
        cols["slack"][k], cols["status"][k] = out.slack, out.solver
        plant.step(u, fh)
        u_applied = u
        fh_prev = fh
    df = pd.DataFrame(cols)
    m = metrics(df, chain.gpc[0].params, sc)
    m["human_estimate"] = estimate
    return df, m


def metrics(df: pd.DataFrame, gp: GPCParams, sc: dict[str, Any]) -> dict[str, Any]:
    u, p, t = df["u"].to_numpy(), df["p"].to_numpy(), df["t"].to_numpy()
    tol = 1e-9
    at_bound = (u >= gp.u_max - tol) | (u <= gp.u_min + tol)
    final = float(p[-1])
    ref = sc["reference"]
    step_at = float(ref.get("at_s", 0.0))
    span = max(abs(float(ref.get("to", 0.0)) - float(ref.get("from", 0.0))), 1e-9)
    # settling: time after the step until p stays within 2 % of the step size around its final value
    outside = np.nonzero(np.abs(p - final) > 0.02 * span)[0]
    settle = float(t[outside[-1]] + (t[1] - t[0]) - step_at) if outside.size else 0.0
    # rise: time after the step until p first covers 90 % of the way from the start to the final value
    p0 = float(ref.get("from", 0.0))
    reached = np.nonzero((p - p0) * np.sign(final - p0) >= 0.9 * abs(final - p0))[0]
    rise = float(t[reached[0]] - step_at) if reached.size and abs(final - p0) > 1e-9 else math.nan
    return {
        "name": sc["name"],
        "peak_abs_u": float(np.max(np.abs(u))),
        "steps_u_at_bound": int(at_bound.sum()),
        "min_p": float(p.min()),
        "max_p": float(p.max()),
        "final_p": final,
        "settling_time_s": settle,
        "rise_time_s": rise,
        "max_input_bound_violation": float(max(np.max(u - gp.u_max), np.max(gp.u_min - u), 0.0)),
        "max_du_bound_violation": float(max(np.max(df["du"] - gp.du_max), np.max(gp.du_min - df["du"]), 0.0)),
        "max_slack": float(df["slack"].max()),
        "steps_with_violation": int((df["slack"] > 1e-9).sum()),
        "fallbacks": int((df["status"] == FALLBACK).sum()),
        "controller": {k: v for k, v in gp.describe().items() if k not in ("osqp", "model")},
    }


def plot(df: pd.DataFrame, m: dict[str, Any], sc: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gp = m["controller"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6.5, 5.0), sharex=True)
    ax1.plot(df["t"], df["r"], "k--", lw=1, label="reference r")
    ax1.plot(df["t"], df["p"], "b", lw=1.5, label="position p")
    for b in (gp["y_min"], gp["y_max"]):
        ax1.axhline(b, color="r", ls=":", lw=1)
    ax1.set_ylabel("position [m]")
    ax1.legend(loc="best", fontsize=8)
    ax1.set_title(sc.get("description", sc["name"]), fontsize=9)
    ax2.step(df["t"], df["u"], "g", where="post", lw=1.5, label="u (MPC)")
    ax2.step(df["t"], df["f_h"], "m", where="post", lw=1, label="human f_h")
    for b in (gp["u_min"], gp["u_max"]):
        ax2.axhline(b, color="r", ls=":", lw=1)
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("force [N]")
    ax2.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_file(path: Path, out: Path, human_estimate: str | None = None) -> dict[str, Any]:
    sc = load_scenario(path)
    try:
        df, m = simulate(sc, human_estimate)
    except (ValueError, TypeError, KeyError) as exc:
        raise UserError(f"{path}: {exc}") from exc
    out.mkdir(parents=True, exist_ok=True)
    name = sc["name"]
    df.to_csv(out / f"{name}.csv", index=False)
    (out / f"{name}.json").write_text(json.dumps(m, indent=2) + "\n", encoding="utf-8")
    plot(df, m, sc, out / f"{name}.png")
    return m


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenarios", nargs="+", type=Path, help="scenario YAML files (protocols/simulations/*.yaml)")
    p.add_argument("--out", type=Path, default=Path("out/simulations"), help="output folder")
    p.add_argument(
        "--human-estimate",
        choices=HUMAN_ESTIMATES,
        help="the MPC's human force: of the previous step (the paper, default) or of the current one; "
        "overrides the scenarios' human_estimate",
    )


def run(args: argparse.Namespace) -> int:
    for path in args.scenarios:  # every scenario is checked before anything is written
        load_scenario(path)
    for path in args.scenarios:
        m = run_file(path, args.out, args.human_estimate)
        print(
            f"{m['name']:<10} peak|u| {m['peak_abs_u']:6.2f} N  at bound {m['steps_u_at_bound']:3d} steps  "
            f"p in [{m['min_p']:6.3f}, {m['max_p']:6.3f}] m  final {m['final_p']:6.3f} m  "
            f"rise {m['rise_time_s']:4.1f} s  settle {m['settling_time_s']:5.1f} s  "
            f"max slack {m['max_slack']:.3g}  -> {args.out / m['name']}.*"
        )
    return 0
