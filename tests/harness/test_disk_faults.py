"""Disk full and read-only data folder (issue 7): the session refuses to start, or stops safely mid-run, with a clear
one-line message and no corrupt file.

The study tree lives on a small tmpfs mounted for the test (needs root and mount(2); skipped with the reason
otherwise): full before the start, too small for the whole session (fills during a condition), and remounted
read-only. The run is the real headless ``phri run`` (RT process, recorder, storage).
"""

from __future__ import annotations

import json
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from experiment.storage.session import EVENT_COLUMNS, RATING_COLUMNS, read_tsv
from experiment.storage.timeseries import read_timeseries
from harness.crash import HarnessConfig, child_env, phri_run_argv, write_inputs
from tests.paths import ROOT


def _mount(target: Path, size: str) -> None:
    subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(target)], check=True, capture_output=True
    )


@pytest.fixture
def mnt(tmp_path: Path) -> Iterator[Path]:
    target = tmp_path / "mnt"
    target.mkdir()
    if os.geteuid() != 0:
        pytest.skip("needs root to mount a small tmpfs (disk full / read-only)")
    try:
        _mount(target, "64k")
    except (subprocess.CalledProcessError, FileNotFoundError) as exc:
        pytest.skip(f"cannot mount a tmpfs here: {getattr(exc, 'stderr', b'').decode(errors='replace').strip()}")
    subprocess.run(["umount", str(target)], check=True)
    yield target
    while subprocess.run(["umount", str(target)], capture_output=True).returncode == 0:
        pass


def run_phri(tmp_path: Path, data: Path, *extra: str, timeout: float = 90) -> subprocess.CompletedProcess:
    inp = write_inputs(tmp_path / "in", HarnessConfig())
    inp.data = data
    argv = phri_run_argv(inp, "P01", "--resume" in extra)
    return subprocess.run(
        argv, env=child_env(), cwd=ROOT, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL
    )


def error_line(r: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("phri run: error:")]
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    assert len(lines) == 1, r.stderr[-3000:]
    return lines[0]


def files(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def assert_no_corrupt_file(data: Path) -> None:
    """Every file of the tree parses: JSON objects, TSVs with whole rows, traces with their column dictionary."""
    for p in data.rglob("*"):
        if not p.is_file() or p.name == ".lock":
            continue
        assert not p.name.endswith(".tmp"), f"temporary file left: {p}"
        if p.suffix == ".json":
            assert isinstance(json.loads(p.read_text()), dict), p
        elif p.name == "events.tsv":
            read_tsv(p, EVENT_COLUMNS)
        elif p.name == "ratings.tsv":
            read_tsv(p, RATING_COLUMNS)
        elif p.suffix == ".f64":
            read_timeseries(p)  # a torn last row is dropped; the column dictionary must be there


def test_full_disk_refuses_to_start_and_writes_nothing(tmp_path: Path, mnt: Path) -> None:
    _mount(mnt, "64k")
    (mnt / "fill").write_bytes(b"\0" * 64 * 1024)  # tmpfs full
    r = run_phri(tmp_path, mnt / "data")
    assert r.returncode == 2, r.stderr[-2000:]
    line = error_line(r)
    assert str(mnt / "data") in line and "No space left on device" in line
    assert not (mnt / "data").exists(), files(mnt)  # not even an empty tree is left
    assert_no_corrupt_file(mnt)


@pytest.mark.slow
def test_full_disk_before_the_session_folder_leaves_no_half_session(tmp_path: Path, mnt: Path) -> None:
    """Room for the tree's files but not for session.json: the half-made session folder is removed again, so the
    participant can be started once there is space (no 'session exists' without a session.json)."""
    _mount(mnt, "64k")
    data = mnt / "data"
    (mnt / "fill").write_bytes(b"\0" * (64 * 1024 - 8 * 1024))  # 8 KiB left: tree files fit, session.json does not
    r = run_phri(tmp_path, data)
    assert r.returncode == 2, r.stderr[-2000:]
    line = error_line(r)
    assert "No space left on device" in line
    assert not (data / "sourcedata" / "sub-P01" / "ses-exp1").exists(), files(mnt)
    assert_no_corrupt_file(mnt)
    (mnt / "fill").unlink()
    subprocess.run(["mount", "-o", "remount,size=4m", str(mnt)], check=True)
    r = run_phri(tmp_path, data)
    assert r.returncode == 0, r.stderr[-2000:]  # started again, nothing in the way


@pytest.mark.slow
def test_disk_full_mid_run_stops_safely_and_resumes(tmp_path: Path, mnt: Path) -> None:
    _mount(mnt, "400k")  # 128 kB session reserve + the three 1.3 s traces (~800 kB): fills during condition 2 (or 1)
    data = mnt / "data"
    r = run_phri(tmp_path, data)
    assert r.returncode == 2, r.stderr[-3000:]
    line = error_line(r)
    assert "No space left on device" in line
    sdir = data / "sourcedata" / "sub-P01" / "ses-exp1"
    assert_no_corrupt_file(mnt)
    meta = json.loads((sdir / "session.json").read_text())
    # the session is closed "faulted" with the cause although the disk is full (the session's reserve)
    assert meta["status"] == "faulted" and "No space left on device" in meta["reason"], meta["status"]
    # the disk fills either while a condition records (that condition is faulted) or while a completed
    # condition's BIDS files are derived between conditions (no condition faulted; --resume derives them)
    running = [c for c in meta["conditions"] if c["status"] == "faulted"]
    assert len(running) <= 1 and all(c["status"] in ("completed", "pending", "faulted") for c in meta["conditions"])
    assert running or any(c["status"] == "completed" for c in meta["conditions"])
    events = read_tsv(sdir / "events.tsv", EVENT_COLUMNS)
    faults = [json.loads(e["details"]) for e in events if e["type"] == "fault"]
    if faults:  # the loop failed closed on the recorder error, with the cause
        assert "No space left on device" in faults[-1]["cause"]
    for c in running:
        stem = c["attempts"][-1]["stem"]
        assert (sdir / f"{stem}.json").exists()  # the stopped condition's trace reads up to its last whole row
        read_timeseries(sdir / stem)
    done = {c["id"]: c["attempts"][-1]["stem"] for c in meta["conditions"] if c["status"] == "completed"}
    kept = {s: (sdir / f"{s}.f64").read_bytes() for s in done.values()}
    # free space, resume: the stopped condition is run again, the completed ones are untouched
    subprocess.run(["mount", "-o", "remount,size=8m", str(mnt)], check=True)
    r = run_phri(tmp_path, data, "--resume")
    assert r.returncode == 0, r.stderr[-3000:]
    meta = json.loads((sdir / "session.json").read_text())
    assert meta["status"] == "completed"
    assert all(c["status"] == "completed" for c in meta["conditions"])
    for s, b in kept.items():
        assert (sdir / f"{s}.f64").read_bytes() == b
    # every completed condition has its BIDS motion file, including one whose derivation the full disk stopped
    assert len(list((data / "sub-P01" / "ses-exp1" / "motion").glob("*_motion.tsv"))) == len(meta["conditions"])
    assert_no_corrupt_file(mnt)


@pytest.mark.slow
def test_read_only_data_folder_refuses_with_one_line(tmp_path: Path, mnt: Path) -> None:
    _mount(mnt, "4m")
    data = mnt / "data"
    r = run_phri(tmp_path, data)  # a completed session, then the folder becomes read-only
    assert r.returncode == 0, r.stderr[-2000:]
    before = files(mnt)
    subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True)
    inp = write_inputs(tmp_path / "in", HarnessConfig())
    argv = phri_run_argv(inp, "P02", False)
    argv[argv.index("--data") + 1] = str(data)
    r2 = subprocess.run(argv, env=child_env(), cwd=ROOT, capture_output=True, text=True, timeout=90)
    assert r2.returncode == 2, r2.stderr[-2000:]
    line = error_line(r2)
    assert "Read-only file system" in line and str(data) in line
    r3 = run_phri(tmp_path, data, "--resume")  # the completed session: refused (nothing to resume), no traceback
    assert r3.returncode == 2
    error_line(r3)
    assert files(mnt) == before  # nothing changed
    # a read-only empty folder: refused before anything is written
    subprocess.run(["mount", "-o", "remount,rw", str(mnt)], check=True)
    (mnt / "empty").mkdir()
    subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True)
    r4 = run_phri(tmp_path, mnt / "empty" / "tree")
    assert r4.returncode == 2 and "Read-only file system" in error_line(r4)
