"""Every bad input in tests/bad_inputs/ through the real CLI: exit 2, one stderr line naming the file (and line)
and the field, no traceback, nothing written, recorded data byte-identical.

Corpus (docs/bad-inputs.md): the protocol files ``tests/bad_inputs/*.yaml`` (``phri check``, ``phri run``,
``phri pilot``), ratings CSVs ``ratings/*.csv`` (``phri analyze --ratings``), simulate scenarios
``scenarios/*.yaml`` (``phri simulate``), participant ids ``ids.txt`` (``phri run`` / ``phri check
--participant``) and corrupted session trees ``sessions/make_sessions.py`` (``phri analyze``, ``phri run
--resume``, ``phri identify``). Each case runs in-process through :func:`experiment.cli.main` inside an empty
working folder (the commands' default output folders land there); a sample also runs as a real subprocess.
"""

from __future__ import annotations

import ast
import hashlib
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from experiment.cli import main
from tests.bad_inputs.sessions import make_sessions
from tests.paths import BAD_INPUTS, ROOT

CORPUS = BAD_INPUTS
REPO = ROOT

PROTOCOLS = sorted(f for f in CORPUS.glob("*.yaml") if f.read_text(encoding="utf-8").startswith("# REJECT"))
SCENARIOS = sorted((CORPUS / "scenarios").glob("*.yaml"))
EXPECT = re.compile(r"^# expect: line=(\S+) field=(\S+)", re.M)
EXP2 = REPO / "protocols" / "exp2.yaml"


def _ratings_cases() -> list[tuple[Path, str, str]]:
    rows = (CORPUS / "ratings" / "expect.tsv").read_text(encoding="utf-8").splitlines()[1:]
    return [(CORPUS / "ratings" / f, line, field) for f, line, field, _ in (r.split("\t") for r in rows)]


def _safe_eval(src: str) -> str:
    """A string literal, or literals joined with ``+`` / repeated with ``*`` (no names, no calls)."""

    def ev(node: ast.AST) -> str | int:
        if isinstance(node, ast.Constant) and isinstance(node.value, str | int):
            return node.value
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add | ast.Mult):
            a, b = ev(node.left), ev(node.right)
            return a + b if isinstance(node.op, ast.Add) else a * b  # type: ignore[operator]
        raise ValueError(f"not a literal: {ast.dump(node)}")

    out = ev(ast.parse(src, mode="eval").body)
    assert isinstance(out, str)
    return out


def _ids() -> list[str]:
    out = []
    for line in (CORPUS / "ids.txt").read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.startswith("#"):
            out.append(_safe_eval(line.split("  #", 1)[0].strip()))
    return out


RATINGS = _ratings_cases()
IDS = _ids()


def snapshot(root: Path) -> dict[str, str]:
    """Every file and folder under ``root`` with the sha256 of its bytes (folders: "dir"; a symlink: its target,
    and for a file target the target's sha256, so that a write through it shows)."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        if p.is_symlink():
            tgt = p.resolve()
            out[rel] = f"symlink:{tgt}:" + (hashlib.sha256(tgt.read_bytes()).hexdigest() if tgt.is_file() else "")
        elif any(q.is_symlink() for q in p.relative_to(root).parents if str(q) != "." and (root / q).is_symlink()):
            continue
        else:
            out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """``phri ARGV`` in-process; returns (exit status, stderr). A SystemExit (argparse) counts as its code."""
    capsys.readouterr()
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse refused the command line itself: not what these inputs are for
        rc = 100 + int(exc.code or 0)
    return rc, capsys.readouterr().err


def assert_refused(rc: int, err: str, command: str, file: str | None, line: str | int | None, field: str) -> str:
    """Exit 2, exactly one stderr line ``phri CMD: error: FILE[:LINE]...: field...``, no traceback."""
    assert "Traceback" not in err, err
    lines = err.strip("\n").split("\n")
    assert rc == 2, f"exit {rc}: {err}"
    assert len(lines) == 1, f"{len(lines)} lines on stderr: {err!r}"
    msg = lines[0]
    assert msg.startswith(f"phri {command}: error: "), msg
    if file is not None:
        assert file in msg, f"message does not name {file}: {msg}"
        rest = msg.split(file, 1)[1]
        if line not in (None, "-", "any", -1):
            assert rest.startswith(f":{line}:") or rest.split(":", 1)[0].endswith(("yaml", "json", "csv", "tsv")), msg
            assert f"{file}:{line}:" in msg or re.search(rf"{re.escape(file)}\S*:{line}:", msg), msg
        elif line in ("any", -1):
            assert re.search(rf"{re.escape(file)}\S*:\d+:", msg), f"no line number after {file}: {msg}"
    if field not in ("-", ""):
        assert f": {field}" in msg or f" {field}:" in msg, f"message does not name field {field}: {msg}"
    return msg


@pytest.fixture
def workdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty working folder (default outputs such as data/ and out/ would appear here)."""
    wd = tmp_path / "wd"
    wd.mkdir()
    monkeypatch.chdir(wd)
    monkeypatch.setenv("PHRI_RT_REALTIME", "0")
    return wd


def check_nothing_written(workdir: Path, inputs: list[Path], before: tuple[dict, dict]) -> None:
    wd_before, in_before = before
    assert snapshot(workdir) == wd_before, "the command created or changed files in the working folder"
    assert {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in inputs} == in_before


def _hashes(paths: list[Path]) -> dict[str, str]:
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in paths}


# -- protocols ---------------------------------------------------------------------------------------------------
def _protocol_expect(path: Path) -> tuple[str, str]:
    m = EXPECT.search(path.read_text(encoding="utf-8"))
    assert m, f"{path}: no '# expect:' header"
    return m.group(1), m.group(2)


@pytest.mark.parametrize("path", PROTOCOLS, ids=[p.stem for p in PROTOCOLS])
def test_bad_protocol_refused_by_check_run_and_pilot(
    path: Path, workdir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    line, field = _protocol_expect(path)
    before = (snapshot(workdir), _hashes([path]))
    for argv in (
        ["check", str(path)],
        ["run", str(path), "--participant", "P01", "--no-display", "--data", "data"],
        ["pilot", str(path), "--participants", "2", "--seed", "1", "--data", "pilot"],
    ):
        rc, err = run_cli(argv, capsys)
        assert_refused(rc, err, argv[0], str(path), "any" if line == "any" else line, field)
        check_nothing_written(workdir, [path], before)


@pytest.mark.parametrize("command", ["check", "run", "pilot"])
def test_missing_protocol_file(command: str, workdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    extra = {"check": [], "run": ["--participant", "P01"], "pilot": ["--participants", "1", "--seed", "1"]}
    rc, err = run_cli([command, "no/such/protocol.yaml", *extra[command]], capsys)
    assert_refused(rc, err, command, "no/such/protocol.yaml", None, "-")
    assert snapshot(workdir) == {}


# -- ratings CSVs ----------------------------------------------------------------------------------------------------
def test_ratings_manifest_covers_every_file() -> None:
    assert sorted(p.name for p, _, _ in RATINGS) == sorted(p.name for p in (CORPUS / "ratings").glob("*.csv"))


@pytest.mark.parametrize("case", RATINGS, ids=[p.stem for p, _, _ in RATINGS])
def test_bad_ratings_csv_refused_by_analyze(
    case: tuple[Path, str, str], workdir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, line, field = case
    before = (snapshot(workdir), _hashes([path]))
    rc, err = run_cli(["analyze", "--ratings", str(path), "--out", "out"], capsys)
    assert_refused(rc, err, "analyze", str(path), line, field)
    check_nothing_written(workdir, [path], before)


def test_missing_ratings_file(workdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, err = run_cli(["analyze", "--ratings", "none.csv", "--out", "out"], capsys)
    assert_refused(rc, err, "analyze", "none.csv", None, "-")
    assert snapshot(workdir) == {}


# -- simulate scenarios ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_bad_scenario_refused_by_simulate(path: Path, workdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    line, field = _protocol_expect(path)
    before = (snapshot(workdir), _hashes([path]))
    rc, err = run_cli(["simulate", str(path), "--out", "out"], capsys)
    assert_refused(rc, err, "simulate", str(path), line, field)
    check_nothing_written(workdir, [path], before)
    assert not (workdir / "PWNED").exists()


def test_simulate_checks_every_scenario_before_writing(workdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = REPO / "protocols" / "simulations" / "fig5.yaml"
    bad = CORPUS / "scenarios" / "reference_list.yaml"
    rc, err = run_cli(["simulate", str(good), str(bad), "--out", "out"], capsys)
    assert_refused(rc, err, "simulate", str(bad), _protocol_expect(bad)[0], "reference")
    assert snapshot(workdir) == {}, "the good scenario's outputs were written before the bad one was refused"


# -- participant ids ---------------------------------------------------------------------------------------------------
def test_id_corpus_size() -> None:
    assert len(IDS) >= 30 and len(set(IDS)) == len(IDS)


@pytest.mark.parametrize("pid", IDS, ids=[ascii(p)[1:-1][:40] for p in IDS])
def test_bad_participant_id_refused(pid: str, workdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    shown = ascii(pid)
    for argv, field in (
        (["run", str(EXP2), "--participant", pid, "--no-display", "--data", "data"], "--participant"),
        (["check", str(EXP2), "--participant", pid], "participant"),
    ):
        rc, err = run_cli(argv, capsys)
        msg = assert_refused(rc, err, argv[0], None, None, field)
        assert "invalid participant id" in msg and shown in msg, msg
        assert msg.isascii() and msg.isprintable(), f"the id is not shown escaped: {msg!r}"
    assert snapshot(workdir) == {}


# -- corrupted session trees -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def trees(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("trees")
    return {"exp2": make_sessions.build_exp2(base / "exp2"), "exp1": make_sessions.build_exp1(base / "exp1")}


def test_uncorrupted_trees_load(trees: dict[str, Path]) -> None:
    """Control: the trees the corruptions start from are valid, so each refusal is the corruption's doing."""
    from analysis.load import load_sessions
    from experiment.storage.session import Session, StudyTree
    from experiment.storage.timeseries import read_timeseries

    study = load_sessions(trees["exp2"], "exp2")
    assert sorted(study.ratings["participant"].unique()) == ["P01", "P02", "P03"]
    tree = StudyTree(trees["exp2"], pilot=False, create=False)
    s = Session.open(tree, "P02", "exp2")
    assert s.status == "running" and s.next_condition == 3
    exp1 = load_sessions(trees["exp1"], "exp1")
    assert len(exp1.sessions) == 2
    for stem in sorted(trees["exp1"].glob("sourcedata/sub-*/ses-exp1/cond-*.json")):
        assert len(read_timeseries(stem)) == 200


@pytest.mark.parametrize("name", sorted(make_sessions.CASES))
def test_corrupted_session_refused(
    name: str, trees: dict[str, Path], tmp_path: Path, workdir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    kind, corrupt, argv, file, line, field, _ = make_sessions.CASES[name]
    root = tmp_path / "data"
    shutil.copytree(trees[kind], root)
    corrupt(root)
    recorded = snapshot(root)
    assert recorded != snapshot(trees[kind]), "the corruption changed nothing"
    before = snapshot(workdir)
    out = tmp_path / "out"
    rc, err = run_cli([a.format(data=root, out=out) for a in argv], capsys)
    assert_refused(rc, err, argv[0], str(root / file), line, field)
    assert snapshot(root) == recorded, "recorded data changed"
    assert not out.exists(), "an output folder was created"
    assert snapshot(workdir) == before


# -- a sample through a real process: exit status, one line, no traceback ------------------------------------
SAMPLE = [
    ["check", str(CORPUS / "controller_nc_gt_n.yaml")],
    ["analyze", "--ratings", str(CORPUS / "ratings" / "utf16.csv"), "--out", "out"],
    ["simulate", str(CORPUS / "scenarios" / "human_missing_key.yaml"), "--out", "out"],
    ["run", str(EXP2), "--participant", "../P01", "--data", "data"],
]


@pytest.mark.parametrize("argv", SAMPLE, ids=[a[0] for a in SAMPLE])
@pytest.mark.slow
def test_subprocess_sample(argv: list[str], tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "experiment.cli", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(REPO), "PHRI_RT_REALTIME": "0"},
    )
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert list(tmp_path.iterdir()) == []
