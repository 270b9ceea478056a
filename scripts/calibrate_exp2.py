"""Fit the Exp 2 response model (experiment.humans.responses) to the paper's means and effect sizes; print the fit.

    python scripts/calibrate_exp2.py [--protocol protocols/exp2.yaml] [--participants 4000] [--fit]

The experiences (robot force, misses per condition) come from the fast-path cache of the protocol
(experiment.protocol.fastpath; built with the real closed loop if missing). Without ``--fit`` it prints, for the
response model as it is in the code, the population's condition means and |d_z| per measure and contrast beside
the paper's (d_z = mean paired difference / SD of the difference; the paper's |d_z| = sqrt(F / n), n = 16 for the
Godspeed columns, 14 for comfort), through the real fast path (simulate_ratings + the analysis' scoring).

With ``--fit`` it first fits the population curves (EXP2_CURVES) and the noise levels of the ``paper``
population by least squares on a vectorised copy of the model (common random numbers), prints the constants to
paste into responses.py / population.py, then the check above with them patched in.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from analysis.effects import PAPER_SIGNS  # noqa: E402
from analysis.paper_notes import CONTRASTS, MEASURES, PRINTED  # noqa: E402
from experiment.humans import population as pop  # noqa: E402
from experiment.humans import responses as rs  # noqa: E402
from experiment.protocol import fastpath as fp  # noqa: E402

COND = ("a", "b", "c", "d")
MEANS = {"comfort": (27.00, -0.64, -56.43, -80.07), "perceived_safety": (3.46, 3.38, 3.00, None)}
SIGNS = PAPER_SIGNS  # the paper's directions (analysis.effects)


def paper_dz() -> dict[str, np.ndarray]:
    """The paper-implied signed d_z per measure (contrast order of CONTRASTS)."""
    out = {}
    for i, m in enumerate(MEASURES):
        n = 14 if m == "comfort" else 16
        out[m] = np.array([s * math.sqrt(PRINTED[c][i][0] / n) for c, s in zip(CONTRASTS, SIGNS[m], strict=True)])
    return out


def implied_ps_d() -> float:
    """Perceived-safety mean of (d) implied by its F against (a), (b), (c) (analysis.paper_notes)."""
    from analysis.paper_notes import implied_mean_d

    return implied_mean_d()


def experiences(cache: fp.SummaryCache) -> np.ndarray:
    """(rows, 4 conditions, 2) array of (robot force F, miss fraction B) of the cached participants."""
    rows = []
    for r in cache.usable:
        e = r["experience"]
        rows.append([[e[c]["resist_force_N"], e[c]["misses"] / max(1, e[c]["hits"] + e[c]["misses"])] for c in COND])
    return np.array(rows, dtype=float)


def stats(scores: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Condition means and signed d_z per measure from (participants, 4) score arrays (NaN = missing)."""
    means, dz = {}, {}
    for m, x in scores.items():
        means[m] = np.nanmean(x, axis=0)
        vals = []
        for c in CONTRASTS:
            i, j = COND.index(c[0]), COND.index(c[2])
            d = x[:, i] - x[:, j]
            d = d[np.isfinite(d)]
            vals.append(d.mean() / d.std(ddof=1))
        dz[m] = np.array(vals)
    return means, dz


# ------------------------------------------------------------------------------------------ vectorised model
def simulate_vec(theta: np.ndarray, exp: np.ndarray, n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """The response model of responses.respond_exp2 vectorised over ``n`` participants (experiences resampled
    from ``exp``), with the curves and noise centres in ``theta`` (see unpack)."""
    curves, c_noise, g_sigma, s_noise, a_noise = unpack(theta)
    rng = np.random.default_rng(seed)
    e = exp[rng.integers(len(exp), size=n)]  # (n, 4, 2)
    F, B = e[:, :, 0], e[:, :, 1]
    lf = np.log(np.maximum(F, 1e-3))
    la = np.log(rs.EXP2_ANCHORS_N)
    dist = pop.RESPONSE_DISTRIBUTIONS["paper"]

    def draw(name: str, centre: float | None = None) -> np.ndarray:
        kind, c0, spread, lo, hi = dist[name]
        c0 = c0 if centre is None else centre
        z = rng.standard_normal(n)
        v = c0 + spread * z if kind == "normal" else c0 * np.exp(spread * z)
        return np.clip(v, lo, hi)[:, None]

    cb, cn = draw("comfort_bias"), draw("comfort_noise", c_noise)
    kind, _, _, lo, hi = dist["comfort_gain"]
    gain = np.clip(np.exp(g_sigma * rng.standard_normal(n)), lo, hi)[:, None]
    sb, qb = draw("safety_bias"), draw("surprise_bias")
    sn, an = draw("state_noise", s_noise), draw("answer_noise", a_noise)
    mu = {m: np.interp(lf, la, curves[m]) for m in curves}
    c_ref = np.interp(math.log(12.5), la, curves["comfort"])
    comfort = c_ref + gain * (mu["comfort"] - c_ref) + rs.EXP2_MISS["comfort"] * B + cb
    comfort = np.clip(np.round(comfort + cn * rng.standard_normal((n, 4))), -100, 100)
    state = sn * rng.standard_normal((n, 4))
    items = {}
    for it in rs.EXP2_ITEMS:
        bias = qb if it == "quiescent_surprised" else sb
        shared = -state if it == "quiescent_surprised" else state
        lat = mu[it] + rs.EXP2_MISS[it] * B + bias + shared + an * rng.standard_normal((n, 4))
        items[it] = np.clip(np.round(lat), 1, 5)
    missing = rng.random((n, 4)) < rs.POPULATION_CONFIGS["paper"].missing_comfort_prob
    comfort[missing] = np.nan
    ps = (items["anxious_relaxed"] + items["agitated_calm"] + 6 - items["quiescent_surprised"]) / 3
    return {**items, "perceived_safety": ps, "comfort": comfort}


NAMES = ["comfort", *rs.EXP2_ITEMS]


def pack() -> np.ndarray:
    d = pop.RESPONSE_DISTRIBUTIONS["paper"]
    th = [v for m in NAMES for v in rs.EXP2_CURVES[m]]
    return np.array([*th, d["comfort_noise"][1], d["comfort_gain"][2], d["state_noise"][1], d["answer_noise"][1]])


def unpack(theta: np.ndarray) -> tuple[dict[str, np.ndarray], float, float, float, float]:
    curves = {m: np.asarray(theta[4 * i : 4 * i + 4]) for i, m in enumerate(NAMES)}
    return curves, float(theta[16]), float(theta[17]), float(theta[18]), float(theta[19])


def residuals(theta: np.ndarray, exp: np.ndarray, n: int, target_dz, ps_d: float) -> np.ndarray:
    s = simulate_vec(theta, exp, n)
    means, dz = stats(s)
    r = [(dz[m] - target_dz[m]) / 0.05 for m in MEASURES]
    r.append((means["comfort"] - np.array(MEANS["comfort"])) / 1.0)
    r.append((means["perceived_safety"] - np.array([3.46, 3.38, 3.00, ps_d])) / 0.03)
    return np.concatenate(r)


def apply(theta: np.ndarray) -> None:
    """Patch the fitted constants into the imported modules (for the real-path check)."""
    curves, c_noise, g_sigma, s_noise, a_noise = unpack(theta)
    for m in NAMES:
        rs.EXP2_CURVES[m] = tuple(round(float(v), 3) for v in curves[m])
    d = pop.RESPONSE_DISTRIBUTIONS["paper"]
    for name, centre in (("comfort_noise", c_noise), ("state_noise", s_noise), ("answer_noise", a_noise)):
        kind, _c, spread, lo, hi = d[name]
        d[name] = (kind, round(centre, 3), round(0.1 * centre, 3), lo, hi)
    kind, c0, _s, lo, hi = d["comfort_gain"]
    d["comfort_gain"] = (kind, c0, round(g_sigma, 3), lo, hi)


# ------------------------------------------------------------------------------------------------- the check
def check(cache: fp.SummaryCache, n: int, seed: int) -> int:
    """The population's means and |d_z| through the real fast path beside the paper's; returns cells within 0.15."""
    from analysis.scoring import add_scores

    study = fp.simulate_study(cache, "paper", seed, [f"P{k:04d}" for k in range(1, n + 1)])
    scored = add_scores(study.ratings, study.instruments)
    wide = {
        m: scored.pivot(index="participant", columns="condition", values=m)[list(COND)].to_numpy() for m in MEASURES
    }
    means, dz = stats(wide)
    target = paper_dz()
    ps_d = implied_ps_d()
    ok = 0
    print(f"{'measure':<22}{'contrast':>9}{'dz pop':>9}{'dz paper':>10}{'diff':>8}")
    for m in MEASURES:
        for k, c in enumerate(CONTRASTS):
            diff = abs(dz[m][k]) - abs(target[m][k])
            good = abs(diff) <= 0.15 and np.sign(dz[m][k]) == np.sign(target[m][k])
            ok += bool(good)
            print(f"{m:<22}{c:>9}{abs(dz[m][k]):9.3f}{abs(target[m][k]):10.3f}{diff:8.3f}{'' if good else '  <-'}")
    print(f"|d_z| within 0.15 of the paper's (and the same direction): {ok} of 30 cells")
    pm = {"comfort": MEANS["comfort"], "perceived_safety": (3.46, 3.38, 3.00, ps_d)}
    for m in ("comfort", "perceived_safety"):
        got = " ".join(f"{v:8.2f}" for v in means[m])
        want = " ".join(f"{v:8.2f}" for v in pm[m])
        print(f"means {m:<17} population {got}   paper {want}")
    comfort_n = np.isfinite(wide["comfort"]).all(axis=1).mean()
    print(f"participants with all four comfort answers: {comfort_n:.3f} (paper 14/16 = {14 / 16:.3f})")
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--protocol", default=str(REPO / "protocols" / "exp2.yaml"))
    ap.add_argument("--participants", type=int, default=4000)
    ap.add_argument("--cache-participants", type=int, default=16)
    ap.add_argument("--folder", default=str(fp.DEFAULT_FOLDER))
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--fit", action="store_true")
    args = ap.parse_args(argv)
    cache = fp.build_cache(args.protocol, n=args.cache_participants, folder=args.folder, progress=print)
    exp = experiences(cache)
    print(
        f"{len(exp)} closed-loop participants; mean robot force per condition (N):",
        np.round(exp[:, :, 0].mean(0), 2),
        "miss fraction:",
        np.round(exp[:, :, 1].mean(0), 2),
    )
    if args.fit:
        from scipy.optimize import least_squares

        target, ps_d = paper_dz(), implied_ps_d()
        res = least_squares(
            residuals, pack(), args=(exp, args.participants, target, ps_d), diff_step=0.02, max_nfev=60, verbose=1
        )
        apply(res.x)
        print("EXP2_CURVES =", {m: rs.EXP2_CURVES[m] for m in NAMES})
        print("RESPONSE_DISTRIBUTIONS['paper'] =", {k: v for k, v in pop.RESPONSE_DISTRIBUTIONS["paper"].items()})
    check(cache, args.participants, args.seed)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
