"""Regenerate the bad simulate-scenario corpus tests/bad_inputs/scenarios/*.yaml (one mutation of BASE each).

Each file starts with ``# REJECT: what`` and ``# expect: line=N field=F``; ``phri simulate FILE --out DIR`` must
exit 2 with one line naming the file, that line and that field, and write nothing. Run:
python tests/bad_inputs/scenarios/make_scenarios.py
"""

from __future__ import annotations

from pathlib import Path

OUT = Path(__file__).resolve().parent
BASE = """name: bad
description: "a short step scenario"
duration_s: 2.0
plant: {M: 40, D: 30, K: 10}
discretisation: euler
noise_std: 0.0
seed: 1
controller: {dt: 0.1, N: 30, Nc: 20, Nm: 2, lam: 0.3, u_min: -10, u_max: 10}
reference: {type: step, at_s: 0.0, from: 0.0, to: 5.0}
human: [{start_s: 0.0, duration_s: 1.0, force_N: 1.0}]
"""
LINE = {ln.split(":")[0]: i + 3 for i, ln in enumerate(BASE.splitlines())}  # +2 header lines, 1-based


def sub(key: str, value: str) -> str:
    """BASE with the line of top-level ``key`` replaced by ``key: value``."""
    return "\n".join(f"{key}: {value}" if ln.startswith(f"{key}:") else ln for ln in BASE.splitlines()) + "\n"


def drop(key: str) -> str:
    return "\n".join(ln for ln in BASE.splitlines() if not ln.startswith(f"{key}:")) + "\n"


# name -> (text, line, field, what)
CASES: dict[str, tuple[str, int, str, str]] = {
    "duration_negative": (sub("duration_s", "-1.0"), LINE["duration_s"], "duration_s", "negative duration"),
    "duration_zero": (sub("duration_s", "0"), LINE["duration_s"], "duration_s", "zero duration"),
    "duration_text": (sub("duration_s", "ten"), LINE["duration_s"], "duration_s", "a word"),
    "duration_yaml11": (sub("duration_s", "1e3"), LINE["duration_s"], "duration_s", "YAML 1.1 reads 1e3 as text"),
    "duration_huge": (sub("duration_s", "1.0e+12"), LINE["duration_s"], "duration_s", "10^13 controller periods"),
    "duration_nan": (sub("duration_s", ".nan"), LINE["duration_s"], "duration_s", "NaN"),
    "duration_missing": (drop("duration_s"), 1, "duration_s", "required key missing"),
    "name_path": (sub("name", "../../etc/x"), LINE["name"], "name", "output name escaping --out"),
    "name_absolute": (sub("name", "/tmp/x"), LINE["name"], "name", "absolute output name"),
    "name_empty": (sub("name", '""'), LINE["name"], "name", "empty output name"),
    "name_number": (sub("name", "[1, 2]"), LINE["name"], "name", "a list as the name"),
    "unknown_key": (BASE + "gain: 3\n", LINE["human"] + 1, "gain", "unknown top-level key"),
    "plant_negative_mass": (sub("plant", "{M: -40, D: 30, K: 10}"), LINE["plant"], "plant", "M < 0"),
    "plant_unknown": (sub("plant", "{M: 40, C: 1}"), LINE["plant"], "plant.C", "unknown plant parameter"),
    "plant_text": (sub("plant", "{M: heavy}"), LINE["plant"], "plant.M", "mass as a word"),
    "plant_list": (sub("plant", "[40, 30, 10]"), LINE["plant"], "plant", "a list, not a mapping"),
    "discretisation_bad": (sub("discretisation", "rk4"), LINE["discretisation"], "discretisation", "rk4"),
    "noise_negative": (sub("noise_std", "-0.1"), LINE["noise_std"], "noise_std", "negative noise"),
    "seed_float": (sub("seed", "1.5"), LINE["seed"], "seed", "non-integer seed"),
    "seed_negative": (sub("seed", "-3"), LINE["seed"], "seed", "negative seed"),
    "controller_nc_gt_n": (
        sub("controller", "{dt: 0.1, N: 10, Nc: 20, Nm: 2}"),
        LINE["controller"],
        "controller",
        "Nc > N",
    ),
    "controller_umin_gt_umax": (
        sub("controller", "{dt: 0.1, u_min: 10, u_max: -10}"),
        LINE["controller"],
        "controller",
        "u_min > u_max",
    ),
    "controller_n_zero": (sub("controller", "{dt: 0.1, N: 0}"), LINE["controller"], "controller", "horizon 0"),
    "controller_dt_zero": (sub("controller", "{dt: 0}"), LINE["controller"], "controller", "period 0 s"),
    "controller_unknown": (sub("controller", "{dt: 0.1, gain: 2}"), LINE["controller"], "controller", "unknown"),
    "controller_list": (sub("controller", "[1, 2]"), LINE["controller"], "controller", "a list"),
    "reference_list": (sub("reference", "[0, 5]"), LINE["reference"], "reference", "a list, not a mapping"),
    "reference_type": (sub("reference", "{type: ramp, to: 5}"), LINE["reference"], "reference.type", "ramp"),
    "reference_no_to": (sub("reference", "{type: step, at_s: 1.0}"), LINE["reference"], "reference.to", "no target"),
    "reference_text": (sub("reference", "{type: step, to: far}"), LINE["reference"], "reference.to", "a word"),
    "reference_unknown": (sub("reference", "{type: step, to: 5, slope: 1}"), LINE["reference"], "reference.slope", "?"),
    "reference_negative_time": (
        sub("reference", "{type: step, at_s: -1, to: 5}"),
        LINE["reference"],
        "reference.at_s",
        "a step before t = 0",
    ),
    "reference_constant_no_value": (
        sub("reference", "{type: constant}"),
        LINE["reference"],
        "reference.value",
        "constant without value",
    ),
    "human_not_list": (sub("human", "5"), LINE["human"], "human", "a number"),
    "human_missing_key": (
        sub("human", "[{start_s: 0.0, force_N: 1.0}]"),
        LINE["human"],
        "human[0].duration_s",
        "push without duration",
    ),
    "human_negative_duration": (
        sub("human", "[{start_s: 0.0, duration_s: -1.0, force_N: 1.0}]"),
        LINE["human"],
        "human[0].duration_s",
        "negative duration",
    ),
    "human_force_text": (
        sub("human", "[{start_s: 0.0, duration_s: 1.0, force_N: strong}]"),
        LINE["human"],
        "human[0].force_N",
        "a word",
    ),
    "human_unknown_key": (
        sub("human", "[{start_s: 0.0, duration_s: 1.0, force_N: 1.0, axis: y}]"),
        LINE["human"],
        "human[0].axis",
        "unknown key",
    ),
    "python_tag": (sub("name", "!!python/object/apply:os.system [touch PWNED]"), LINE["name"], "-", "code tag"),
    "yaml_syntax": (BASE.replace("reference: {", "reference: {{", 1), LINE["reference"] + 1, "-", "unclosed {"),
    "not_mapping": ("- name: bad\n- duration_s: 2\n", 1, "(top level)", "a list"),
    "empty": ("", 1, "(top level)", "empty file"),
}


def main() -> None:
    for old in OUT.glob("*.yaml"):
        old.unlink()
    for name, (text, line, field, what) in CASES.items():
        head = f"# REJECT: {what}\n# expect: line={line} field={field}\n"
        (OUT / f"{name}.yaml").write_text(head + text, encoding="utf-8")
    print(f"wrote {len(CASES)} files to {OUT}")


if __name__ == "__main__":
    main()
