"""The simulated Exp 1 participants against the paper's Exp 1 results: print the fit and its residuals.

    python scripts/calibrate_exp1.py [--protocol protocols/exp1.yaml] [--participants 14] [--seed 1]
                                     [--data DIR]   # an existing pilot tree of that protocol (else one is run)

Runs ``phri pilot PROTOCOL --participants N --seed S`` (virtual time, the real loop) unless ``--data`` names a
tree, then ``phri identify``'s pipeline with the paper's statistic and rule (analysis.identify) and prints, per
figure, the paper's value, ours and the relative residual: mean position disturbance per condition (144.2 /
4275 / 6595 um), the identified force (12.5 N, target +-15 %), velocity (0.6 m/s) and acceleration (0.3 m/s^2)
of the chosen condition, and the fraction rating condition 2 "high" (64 %, target +-10 points).
The model's parameters live in experiment/humans/population.py (catch_gain, catch_duration_s, tolerance_m) and
experiment/humans/responses.py (EXP1_CUTS_N); scripts/calibrate_exp1_sweep.py searches them on a plain loop;
docs/tasks-and-humans.md has the fit and explains which figures cannot be met.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from analysis.identify import identify  # noqa: E402
from experiment.cli import main as phri  # noqa: E402

PAPER = {"disturbance_um": (144.2, 4275.0, 6595.0), "force_N": 12.5, "velocity_mps": 0.6, "acceleration_mps2": 0.3}
HIGH_2 = 0.64


def report(data: Path) -> str:
    res = identify(data, include_pilot=True)
    summ = res["summary"].set_index("condition")
    dist = res["distribution"].set_index(["condition", "value"])
    lim = res["limits"]
    rows = [("figure", "paper", "ours", "residual")]
    for c, want in zip(("1", "2", "3"), PAPER["disturbance_um"], strict=True):
        got = float(summ.loc[c, "disturbance_m"]) * 1e6
        rows.append((f"mean disturbance cond {c} (um)", f"{want:g}", f"{got:.0f}", f"{(got - want) / want:+.0%}"))
    for key, label in (("force_N", "force N"), ("velocity_mps", "velocity m/s"), ("acceleration_mps2", "acc m/s^2")):
        want, got = PAPER[key], lim[key]
        rows.append(
            (f"identified {label} (cond {lim['condition']})", f"{want:g}", f"{got:.3f}", f"{(got - want) / want:+.0%}")
        )
    high = float(dist.loc[("2", 3), "fraction"])
    rows.append(("condition 2 rated high", f"{HIGH_2:.0%}", f"{high:.0%}", f"{(high - HIGH_2) * 100:+.0f} points"))
    w = [max(len(r[i]) for r in rows) for i in range(4)]
    out = ["  ".join(f"{r[i]:<{w[i]}}" if i == 0 else f"{r[i]:>{w[i]}}" for i in range(4)) for r in rows]
    out.append("ratings per condition: " + "; ".join(
        f"{r.condition}: " + " ".join(f"{k}={v}" for k, v in r.ratings.items()) for r in res["summary"].itertuples()
    ))  # fmt: skip
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--protocol", default=str(REPO / "protocols" / "exp1.yaml"))
    ap.add_argument("--participants", type=int, default=14)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--data", type=Path, help="an existing pilot tree (skips the pilot)")
    args = ap.parse_args(argv)
    if args.data is not None:
        print(report(args.data))
        return 0
    with tempfile.TemporaryDirectory(prefix="phri-calibrate-exp1-") as tmp:
        data = Path(tmp) / "pilot"
        argv_p = ["pilot", args.protocol, "--participants", str(args.participants), "--seed", str(args.seed)]
        rc = phri([*argv_p, "--data", str(data)])
        if rc != 0:
            return rc
        print(report(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
