"""Regenerate the bad ratings-CSV corpus (tests/bad_inputs/ratings/*.csv) and its manifest ``expect.tsv``.

Each file is one mutation of the valid two-participant file ``BASE`` (schema shared/data/exp2_synth_SCHEMA.md);
``expect.tsv`` lists ``file  line  field  what``: ``phri analyze --ratings FILE`` must exit 2 with one line naming
the file, that line (``-`` = no line) and that field (``-`` = a line-level error with no single field).
Run: python tests/bad_inputs/ratings/make_ratings.py
"""

from __future__ import annotations

from pathlib import Path

OUT = Path(__file__).resolve().parent
HEADER = "participant,condition,force_N,position,sequence,anxious_relaxed,agitated_calm,quiescent_surprised,comfort"
ROWS = [
    "P01,a,6.25,1,abdc,5,4,2,100",
    "P01,b,12.5,2,abdc,4,4,2,31",
    "P01,d,250.0,3,abdc,2,3,4,-86",
    "P01,c,25.0,4,abdc,3,2,4,-71",
    "P02,b,12.5,1,bcad,4,5,1,60",
    "P02,c,25.0,2,bcad,3,3,3,-10",
    "P02,a,6.25,3,bcad,5,5,1,90",
    "P02,d,250.0,4,bcad,1,2,5,-100",
]
COLS = HEADER.split(",")


def text(header: str = HEADER, rows: list[str] | None = None) -> str:
    return "\n".join([header, *(ROWS if rows is None else rows)]) + "\n"


def cell(row: int, column: str, value: str) -> str:
    """BASE with data row ``row`` (0-based; file line row + 2) cell ``column`` set to ``value``."""
    rows = list(ROWS)
    parts = rows[row].split(",")
    parts[COLS.index(column)] = value
    rows[row] = ",".join(parts)
    return text(rows=rows)


# name -> (content, line, field, what)
CASES: dict[str, tuple[str | bytes, str, str, str]] = {
    "value_above_scale": (cell(0, "anxious_relaxed", "6"), "2", "anxious_relaxed", "Godspeed answer 6 > 5"),
    "value_zero": (cell(1, "agitated_calm", "0"), "3", "agitated_calm", "Godspeed answer 0 < 1"),
    "value_negative": (cell(2, "quiescent_surprised", "-1"), "4", "quiescent_surprised", "negative Godspeed"),
    "value_fraction": (cell(3, "anxious_relaxed", "2.5"), "5", "anxious_relaxed", "non-integer Godspeed answer"),
    "comfort_above": (cell(4, "comfort", "101"), "6", "comfort", "comfort 101 > 100"),
    "comfort_below": (cell(5, "comfort", "-250"), "7", "comfort", "comfort -250 < -100"),
    "comfort_inf": (cell(6, "comfort", "inf"), "8", "comfort", "infinite answer"),
    "comfort_overflow": (cell(7, "comfort", "1e999"), "9", "comfort", "overflows to infinity"),
    "value_text": (cell(0, "agitated_calm", "calm"), "2", "agitated_calm", "a word instead of a number"),
    "value_comma_decimal": (cell(0, "comfort", '"3,5"'), "2", "comfort", "decimal comma"),
    "value_percent": (cell(1, "comfort", "50%"), "3", "comfort", "percent sign"),
    "duplicated_cell": (text(rows=ROWS + [ROWS[2]]), "10", "condition", "P01 x d twice (never averaged)"),
    "duplicated_cell_other_values": (
        text(rows=ROWS + ["P02,c,25.0,2,bcad,1,1,1,0"]),
        "10",
        "condition",
        "P02 x c twice with different answers",
    ),
    "missing_column": (
        "\n".join(",".join(r.split(",")[:-1]) for r in [HEADER, *ROWS]) + "\n",
        "1",
        "header",
        "no comfort column",
    ),
    "unknown_column": (
        "\n".join(r + ",x" for r in [HEADER.replace("comfort", "comfort,notes"), *ROWS]) + "\n",
        "1",
        "header",
        "an extra notes column",
    ),
    "misspelt_column": (text(header=HEADER.replace("agitated_calm", "agitated_clam")), "1", "header", "typo"),
    "duplicated_column": (
        "\n".join(r + "," + r.split(",")[-1] for r in [HEADER, *ROWS]) + "\n",
        "1",
        "header",
        "comfort twice",
    ),
    "upper_case_header": (text(header=HEADER.upper()), "1", "header", "column names in capitals"),
    "semicolon_separated": (
        "\n".join(r.replace(",", ";") for r in [HEADER, *ROWS]) + "\n",
        "1",
        "header",
        "European Excel export",
    ),
    "tab_separated": ("\n".join(r.replace(",", "\t") for r in [HEADER, *ROWS]) + "\n", "1", "header", "a TSV"),
    "bom": ("\ufeff" + text(), "1", "header", "UTF-8 byte-order mark glued to the first column name"),
    "utf16": (text().encode("utf-16"), "1", "encoding", "UTF-16 export"),
    "latin1_byte": (text().replace("P02,d", "P02,d\xe9", 1).encode("latin-1"), "9", "encoding", "a Latin-1 byte"),
    "binary_junk": (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe", "1", "encoding", "a PNG, not a CSV"),
    "empty_file": ("", "1", "header", "zero bytes"),
    "blank_lines_only": ("\n\n\n", "1", "header", "only newlines"),
    "header_only": (HEADER + "\n", "2", "rows", "no data rows"),
    "participant_lower": (cell(0, "participant", "p01"), "2", "participant", "lower-case p"),
    "participant_short": (cell(0, "participant", "P1"), "2", "participant", "one digit"),
    "participant_long": (cell(0, "participant", "P00001"), "2", "participant", "five digits"),
    "participant_path": (cell(0, "participant", "../P01"), "2", "participant", "a path"),
    "participant_cyrillic": (cell(0, "participant", "\u0420" + "01"), "2", "participant", "Cyrillic Er"),
    "participant_fullwidth": (cell(0, "participant", "P\uff10\uff11"), "2", "participant", "full-width digits"),
    "participant_space": (cell(0, "participant", "P 01"), "2", "participant", "inner space"),
    "participant_empty": (cell(0, "participant", ""), "2", "participant", "empty id"),
    "participant_nul": (cell(0, "participant", "P01\x00"), "2", "participant", "NUL byte"),
    "condition_unknown": (cell(0, "condition", "e"), "2", "condition", "no condition e"),
    "condition_upper": (cell(0, "condition", "A"), "2", "condition", "upper-case A"),
    "condition_empty": (cell(0, "condition", ""), "2", "condition", "empty condition"),
    "condition_number": (cell(0, "condition", "1"), "2", "condition", "an Exp 1 condition id"),
    "force_mismatch": (cell(0, "force_N", "12.5"), "2", "force_N", "a at 12.5 N"),
    "force_text": (cell(0, "force_N", "low"), "2", "force_N", "force as a word"),
    "force_with_unit": (cell(0, "force_N", "6.25N"), "2", "force_N", "unit in the cell"),
    "position_zero": (cell(0, "position", "0"), "2", "position", "position 0"),
    "position_five": (cell(0, "position", "5"), "2", "position", "position 5 of 4"),
    "position_float": (cell(0, "position", "1.0"), "2", "position", "position 1.0"),
    "position_wrong": (cell(0, "position", "2"), "2", "position", "a is first in abdc, not second"),
    "sequence_short": (cell(0, "sequence", "abd"), "2", "sequence", "three letters"),
    "sequence_repeat": (cell(0, "sequence", "aabd"), "2", "sequence", "not a permutation"),
    "sequence_inconsistent": (
        text(rows=[ROWS[0], ROWS[1].replace("abdc", "abcd")] + ROWS[2:]),
        "3",
        "sequence",
        "P01's sequence changes between rows",
    ),
    "row_short": (text(rows=[ROWS[0], ",".join(ROWS[1].split(",")[:-2])] + ROWS[2:]), "3", "-", "7 of 9 fields"),
    "row_long": (text(rows=[ROWS[0] + ",1"] + ROWS[1:]), "2", "-", "10 of 9 fields"),
    "unterminated_quote": (text(rows=[ROWS[0], '"P01,b,12.5,2,abdc,4,4,2,31'] + ROWS[2:]), "3", "-", 'open "'),
}


def main() -> None:
    for old in OUT.glob("*.csv"):
        old.unlink()
    lines = ["file\tline\tfield\twhat"]
    for name, (content, line, field, what) in CASES.items():
        data = content if isinstance(content, bytes) else content.encode("utf-8")
        (OUT / f"{name}.csv").write_bytes(data)
        lines.append(f"{name}.csv\t{line}\t{field}\t{what}")
    (OUT / "expect.tsv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {len(CASES)} files to {OUT}")


if __name__ == "__main__":
    main()
