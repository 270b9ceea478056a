"""Table II and the omnibus table: tidy CSVs plus Markdown / LaTeX / plain-text layouts like the paper's.

p is printed as the paper prints it: ``< 0.001``, ``< 0.01``, ``< 0.05``, ``= 0.0x`` for trends (0.05 <= p < 0.10,
two decimals) and ``n.s.`` otherwise. The contrast columns are headed with their true df, F(1, n-1); the paper's
printed headers F(3,45) / F(3,39) over the Perceived Safety and Comfort contrast columns are the omnibus df, a
labelling error, and every layout says so in a footnote.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from analysis.rm_anova import OMNIBUS_COLUMNS
from experiment.errors import UserError
from experiment.protocol.instruments import Instrument

FOOTNOTE = (
    "Planned comparisons are paired t-tests on the participants complete for that measure, reported as "
    "F(1, n-1) = t^2; p uncorrected, two-sided. The paper's printed Table II heads the Perceived Safety and "
    "Comfort columns F(3,45) and F(3,39): those are the omnibus df, a labelling error (a pairwise contrast has "
    "df1 = 1); the df2 they reveal (45 = 3 x 15, 39 = 3 x 13) imply n = 16 and n = 14."
)


def format_p(p: float) -> str:
    """The paper's p notation: ``< 0.001``, ``< 0.01``, ``< 0.05``, ``= 0.0x`` (trend, p < 0.10), ``n.s.``."""
    if p < 0.001:
        return "< 0.001"
    if p < 0.01:
        return "< 0.01"
    if p < 0.05:
        return "< 0.05"
    if p < 0.10:
        return f"= {p:.2f}"
    return "n.s."


def format_F(F: float) -> str:
    """F with two decimals (three below 0.1, as the paper prints 0.041)."""
    return f"{F:.3f}" if abs(F) < 0.1 else f"{F:.2f}"


def measure_labels(instruments: dict[str, Instrument], measures: list[str]) -> dict[str, str]:
    """Display names: ``Left-Right`` for items of multi-item scales, else the title-cased score name."""
    labels: dict[str, str] = {}
    for inst in instruments.values():
        if len(inst.items) > 1:
            for it in inst.items:
                labels[it.id] = f"{it.left}-{it.right}"
    return {m: labels.get(m, m.replace("_", " ").title()) for m in measures}


def _layout(table2: pd.DataFrame, measures: list[str], labels: dict[str, str], pcol: str) -> tuple[list, list]:
    """Header cells and body rows (strings) of Table II with p from column ``pcol``."""
    header = ["Force"]
    for m in measures:
        sub = table2[table2["measure"] == m]
        header += [f"{labels[m]} F(1,{int(sub['df2'].iloc[0])})", "p"]
    contrasts = list(dict.fromkeys(table2["contrast"]))
    body = []
    for c in contrasts:
        row = ["(" + ")-(".join(c.split("-")) + ")"]
        for m in measures:
            r = table2[(table2["measure"] == m) & (table2["contrast"] == c)].iloc[0]
            row += [format_F(r["F"]), format_p(r[pcol])]
        body.append(row)
    return header, body


def _md(header: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines)


def _text(header: list[str], body: list[list[str]]) -> str:
    widths = [max(len(x) for x in col) for col in zip(header, *body, strict=True)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*header), fmt.format(*("-" * w for w in widths))] + [fmt.format(*r) for r in body])


def omnibus_rows(omnibus: pd.DataFrame, labels: dict[str, str]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the omnibus table (strings)."""
    header = ["Measure", "n", "F(df1,df2)", "p", "np2", "ges", "Mauchly W (p)", "eps GG", "p GG", "eps HF", "p HF"]
    body = []
    for _, r in omnibus.iterrows():
        body.append(
            [
                labels[r["measure"]],
                str(int(r["n"])),
                f"F({int(r['df1'])},{int(r['df2'])}) = {r['F']:.2f}",
                f"{r['p']:.4g}",
                f"{r['np2']:.3f}",
                f"{r['ges']:.3f}",
                f"{r['mauchly_W']:.3f} ({r['mauchly_p']:.3g})",
                f"{r['eps_gg']:.3f}",
                f"{r['p_gg']:.4g}",
                f"{r['eps_hf']:.3f}",
                f"{r['p_hf']:.4g}",
            ]
        )
    return header, body


def table2_text(table2: pd.DataFrame, measures: list[str], labels: dict[str, str], pcol: str = "p") -> str:
    """Plain-text Table II for the terminal."""
    return _text(*_layout(table2, measures, labels, pcol))


def omnibus_text(omnibus: pd.DataFrame, labels: dict[str, str]) -> str:
    """Plain-text omnibus table for the terminal."""
    return _text(*omnibus_rows(omnibus, labels))


def table2_markdown(table2: pd.DataFrame, omnibus: pd.DataFrame, measures: list[str], labels: dict[str, str]) -> str:
    """Table II (uncorrected and Holm-adjusted p) and the omnibus table, as Markdown."""
    parts = [
        "# Table II: planned comparisons",
        "",
        _md(*_layout(table2, measures, labels, "p")),
        "",
        f"Note. {FOOTNOTE}",
        "",
        "## The same contrasts with Holm-adjusted p (six contrasts per measure)",
        "",
        _md(*_layout(table2, measures, labels, "p_holm")),
        "",
        "## Omnibus one-way RM-ANOVA (listwise deletion per measure)",
        "",
        _md(*omnibus_rows(omnibus, labels)),
        "",
    ]
    return "\n".join(parts)


def _tex_escape(s: str) -> str:
    return s.replace("&", r"\&").replace("%", r"\%").replace("_", r"\_")


def table2_latex(table2: pd.DataFrame, measures: list[str], labels: dict[str, str]) -> str:
    """Table II as a LaTeX ``table`` (booktabs) with the df-labelling footnote."""
    header, body = _layout(table2, measures, labels, "p")
    ncol = len(header)
    top = ["Force"] + [rf"\multicolumn{{2}}{{c}}{{{_tex_escape(labels[m])}}}" for m in measures]
    second = [""]
    for m in measures:
        df2 = int(table2.loc[table2["measure"] == m, "df2"].iloc[0])
        second += [f"$F(1,{df2})$", "$p$"]

    def cell(x: str) -> str:
        if x == "n.s.":
            return r"\textit{n.s.}"
        if x.startswith(("<", "=")):
            return f"${x}$"
        return x

    lines = [
        r"\begin{table}[t]",
        r"\centering",
        r"\caption{Planned comparisons}",
        r"\label{tab:table2}",
        r"\begin{tabular}{l" + "rl" * len(measures) + "}",
        r"\toprule",
        " & ".join(top) + r" \\",
        " & ".join(second) + r"$^{\dagger}$ \\",
        r"\midrule",
    ]
    lines += [" & ".join(cell(x) if i else x.replace("-", "--") for i, x in enumerate(r)) + r" \\" for r in body]
    lines += [
        r"\bottomrule",
        rf"\multicolumn{{{ncol}}}{{p{{0.95\linewidth}}}}{{\footnotesize $^{{\dagger}}$ {_tex_escape(FOOTNOTE)}}} \\",
        r"\end{tabular}",
        r"\end{table}",
        "",
    ]
    return "\n".join(lines)


def check_writable(paths: list[Path], overwrite: bool) -> None:
    """Refuse to replace existing output files unless ``overwrite``."""
    if overwrite:
        return
    existing = [p for p in paths if p.exists()]
    if existing:
        raise UserError(f"{existing[0]}: already exists; choose another --out or pass --force")


PILOT_MARK = "PILOT DATA (simulated participants): not results"


def write_tables(
    out: Path,
    results: dict[str, pd.DataFrame],
    measures: list[str],
    labels: dict[str, str],
    overwrite: bool = False,
    pilot: bool = False,
) -> list[Path]:
    """Write table2.csv, omnibus.csv, descriptives.csv, alpha.csv, table2.md and table2.tex into ``out`` (Table II
    and the omnibus table for ``measures``: those tested). From a pilot tree every CSV gets a ``pilot`` column
    and the Markdown / LaTeX tables a first line :data:`PILOT_MARK`."""
    out.mkdir(parents=True, exist_ok=True)
    if pilot:
        results = {k: (v.assign(pilot=True) if isinstance(v, pd.DataFrame) else v) for k, v in results.items()}
    mark_md = f"**{PILOT_MARK}**\n\n" if pilot else ""
    mark_tex = f"% {PILOT_MARK}\n" if pilot else ""
    cols = ["pilot"] if pilot else []
    files = {
        "table2.csv": lambda p: results["table2"][
            ["measure", "contrast", "n", "df1", "df2", "F", "p", "p_holm", *cols]
        ].to_csv(p, index=False),
        "omnibus.csv": lambda p: results["omnibus"][["measure", *OMNIBUS_COLUMNS, *cols]].to_csv(p, index=False),
        "descriptives.csv": lambda p: results["descriptives"].to_csv(p, index=False),
        "alpha.csv": lambda p: results["alpha"].to_csv(p, index=False),
        "table2.md": lambda p: p.write_text(
            mark_md + table2_markdown(results["table2"], results["omnibus"], measures, labels), encoding="utf-8"
        ),
        "table2.tex": lambda p: p.write_text(
            mark_tex + table2_latex(results["table2"], measures, labels), encoding="utf-8"
        ),
    }
    paths = [out / name for name in files]
    check_writable(paths, overwrite)
    for path, (_name, write) in zip(paths, files.items(), strict=True):
        write(path)
    return paths
