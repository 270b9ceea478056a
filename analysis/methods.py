"""The participants paragraph of a methods section, from the demographics in ``participants.tsv``.

``phri run`` asks age, sex and handedness at a participant's first session (all optional, never a name) and
stores them only in the tree's ``participants.tsv`` (columns ``participant_id, pilot, created, kind, age, sex,
handedness``; docs/data-layout.md). The paragraph counts the participants analysed in one experiment: n, age
mean and range (of those who gave it), sex counts, handedness counts, and says how many did not give each.
"""

from __future__ import annotations

import csv
from pathlib import Path


def read_demographics(tree: Path) -> dict[str, dict[str, str]]:
    """participant id (without a ``sub-`` prefix) -> its participants.tsv row; empty when there is no file."""
    path = Path(tree) / "participants.tsv"
    if not path.is_file():
        return {}
    with path.open(encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh, delimiter="\t"))
    return {str(r.get("participant_id", "")).removeprefix("sub-"): r for r in rows}


def methods_paragraph(tree: Path | None, participants: list[str], experiment_title: str) -> str:
    """One paragraph: "N participants (a female, b male; ...), aged M = x (range a-b), took part in ..."."""
    demo = read_demographics(tree) if tree is not None else {}
    n = len(participants)
    rows = [demo.get(p, {}) for p in participants]
    ages = []
    for r in rows:
        try:
            ages.append(float(r.get("age") or "nan"))
        except ValueError:
            continue
    ages = [a for a in ages if a == a]

    def counts(key: str) -> str:
        vals = [str(r.get(key) or "").strip() for r in rows]
        given = sorted({v for v in vals if v})
        parts = [f"{vals.count(v)} {v}" for v in given]
        missing = vals.count("")
        if missing:
            parts.append(f"{missing} not given")
        return ", ".join(parts)

    age = (
        f"aged M = {sum(ages) / len(ages):.1f} years (range {min(ages):g}-{max(ages):g}"
        + (f"; {n - len(ages)} did not give their age" if len(ages) < n else "")
        + ")"
        if ages
        else "age not recorded"
    )
    return (
        f"{n} participant{'s' * (n != 1)} took part in {experiment_title} (sex: {counts('sex')}; "
        f"handedness: {counts('handedness')}), {age}."
    )
