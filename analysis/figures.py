"""Figures 8 and 9 of the paper (matplotlib, Agg backend: headless, no display needed).

PDFs embed TrueType (Type 42) fonts, not Type 3 (publishers such as IEEE reject Type 3); condition ticks show the
force with 3 significant digits; every panel states its n and the figure's caption line says what the error bars
(or bands) are; a figure from pilot data carries a "PILOT" mark.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
matplotlib.rcParams["pdf.fonttype"] = 42  # TrueType in the PDF (Type 3 is refused by IEEE and most publishers)
matplotlib.rcParams["ps.fonttype"] = 42
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

GODSPEED_ITEMS = ("anxious_relaxed", "agitated_calm", "quiescent_surprised")


def _save(fig: plt.Figure, stem: Path) -> list[Path]:
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".pdf")]
    fig.savefig(paths[0], dpi=150, bbox_inches="tight")
    fig.savefig(paths[1], bbox_inches="tight")
    plt.close(fig)
    return paths


def cond_ticks(conditions: list[dict]) -> list[str]:
    out = []
    for c in conditions:
        force = c.get("force_N", c.get("peak_N"))
        out.append(f"({c['id']})" + (f"\n{float(force):.3g} N" if force is not None else ""))
    return out


def _caption(fig: plt.Figure, text: str, pilot: bool) -> None:
    """The caption line under the panels (what the error bars are), and the PILOT mark."""
    fig.text(0.5, -0.02, text, ha="center", va="top", fontsize=8, wrap=True)
    if pilot:
        fig.text(0.01, 0.99, "PILOT (simulated participants)", ha="left", va="top", fontsize=9, color="tab:orange",
                 fontweight="bold")  # fmt: skip


def _n_text(d: pd.DataFrame) -> str:
    ns = sorted({int(v) for v in d["n"].dropna()})
    return "n = " + ("-".join(str(v) for v in (ns[0], ns[-1])) if len(ns) > 1 else str(ns[0] if ns else 0))


def fig9(
    descriptives: pd.DataFrame, labels: dict[str, str], stem: Path, conditions: list[dict], pilot: bool = False
) -> list[Path]:
    """Fig. 9: Godspeed V item means and perceived safety (dashed) per condition (left); comfort (right).

    Error bars: standard error of the mean over the listwise-complete participants of each measure (said in the
    caption line; each panel's title gives its n).
    ``descriptives``: columns ``measure, condition, n, mean, sem``. Writes ``stem.png`` and ``stem.pdf``.
    """
    ids = [str(c["id"]) for c in conditions]
    x = np.arange(len(ids))
    fig, (left, right) = plt.subplots(1, 2, figsize=(9.0, 3.6))

    def series(m: str) -> pd.DataFrame:
        return descriptives[descriptives["measure"] == m].set_index("condition").reindex(ids)

    for i, m in enumerate(GODSPEED_ITEMS):
        if m in set(descriptives["measure"]):
            d = series(m)
            left.errorbar(x + (i - 1) * 0.06, d["mean"], yerr=d["sem"], marker="os^"[i], capsize=3, label=labels[m])
    if "perceived_safety" in set(descriptives["measure"]):
        d = series("perceived_safety")
        left.errorbar(x, d["mean"], yerr=d["sem"], ls="--", color="k", capsize=3, label=labels["perceived_safety"])
    left.set(xticks=x, xticklabels=cond_ticks(conditions), ylim=(1, 5), ylabel="rating (1..5)")
    gs = descriptives[descriptives["measure"].isin([*GODSPEED_ITEMS, "perceived_safety"])]
    left.set_title(f"Godspeed V ({_n_text(gs)})", fontsize=10)
    left.legend(fontsize=7, loc="lower left")
    if "comfort" in set(descriptives["measure"]):
        d = series("comfort")
        right.bar(x, d["mean"], yerr=d["sem"], capsize=4, color="0.6")
        right.set_title(f"Comfort ({_n_text(d)})", fontsize=10)
    right.axhline(0, color="k", lw=0.8)
    right.set(xticks=x, xticklabels=cond_ticks(conditions), ylim=(-100, 100), ylabel="comfort (-100..100)")
    fig.tight_layout()
    _caption(fig, "Means; error bars: +-1 standard error of the mean over the participants complete for each "
             "measure (n in each panel's title).", pilot)  # fmt: skip
    return _save(fig, stem)


def fig8(force: pd.DataFrame, stem: Path, conditions: list[dict], pilot: bool = False) -> list[Path]:
    """Fig. 8: measured interaction force averaged over participants, mean +- SD band, per condition and axis.

    ``force``: columns ``condition, t`` (s), ``n``, ``fx_mean, fx_sd, fy_mean, fy_sd`` (N), as returned by
    :func:`analysis.identify.force_average`. Writes ``stem.png`` and ``stem.pdf``.
    """
    ids = [str(c["id"]) for c in conditions]
    fig, axes = plt.subplots(len(ids), 1, figsize=(7.0, 1.9 * len(ids) + 0.4), sharex=True, squeeze=False)
    for ax, c, cid in zip(axes[:, 0], conditions, ids, strict=True):
        d = force[force["condition"] == cid]
        for axis, color in (("x", "C0"), ("y", "C1")):
            m, s = d[f"f{axis}_mean"].to_numpy(), d[f"f{axis}_sd"].to_numpy()
            ax.plot(d["t"], m, color=color, lw=0.8, label=f"F{axis}")
            ax.fill_between(d["t"], m - s, m + s, color=color, alpha=0.25, lw=0)
        n = int(d["n"].iloc[0]) if len(d) else 0
        peak = c.get("peak_N")
        ax.set_title(
            f"condition {cid}" + (f" ({peak:g} N peaks)" if peak is not None else "") + f", n = {n}", fontsize=9
        )
        ax.set_ylabel("force (N)")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    _caption(fig, "Lines: mean over participants of the measured interaction force per axis; shaded band: "
             "+-1 SD across participants at each time.", pilot)  # fmt: skip
    return _save(fig, stem)
