"""`phri pilot --jobs 2` and `--scheduler` (a dask.distributed scheduler this test starts on 127.0.0.1) give the
same tree as `--jobs 1`, timing fields excepted; `--no-traces` keeps ratings, events and summaries only."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from experiment.storage.session import EVENT_COLUMNS, PARTICIPANT_COLUMNS, RATING_COLUMNS, read_tsv
from experiment.storage.timeseries import read_timeseries
from tests.paths import ROOT
from tests.phri_cli import phri, short_protocol

pytestmark = pytest.mark.slow  # every test here takes > ~5 s (or shares a fixture that does)

PIDS = ("P01", "P02")
TIMING_TRACE_COLUMNS = ("late", "solve_us")  # wall-clock measurements of the loop, not results
TIMING_ATTEMPT_KEYS = ("started", "ended", "timing")


def pilot(proto: Path, data: Path, *extra: str) -> subprocess.CompletedProcess:
    args = ["pilot", str(proto), "--participants", str(len(PIDS)), "--seed", "11", "--data", str(data), *extra]
    r = phri(*args)
    assert r.returncode == 0, r.stderr
    assert f"{len(PIDS)}/{len(PIDS)} pilot sessions completed" in r.stdout
    return r


@pytest.fixture(scope="module")
def trees(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from distributed import LocalCluster

    tmp = tmp_path_factory.mktemp("parallel")
    proto = short_protocol(tmp, name="exp2_tiny.yaml")
    out = {name: tmp / name for name in ("serial", "jobs2", "scheduler")}
    pilot(proto, out["serial"])
    r = pilot(proto, out["jobs2"], "--jobs", "2")
    # one plain progress line per participant (completion order), counted 1..2
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("pilot: ")]
    assert [ln.split("(")[1].split(",")[0] for ln in lines] == ["1/2", "2/2"]
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address=None,
        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
        silence_logs=logging.ERROR,
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        pilot(proto, out["scheduler"], "--scheduler", cluster.scheduler_address, "--no-traces")
    return out


def events(tree: Path, pid: str) -> list[dict[str, str]]:
    rows = read_tsv(tree / "sourcedata" / f"sub-{pid}" / "ses-exp2" / "events.tsv", EVENT_COLUMNS)
    for r in rows:  # the session's start is stamped before the virtual clock takes over: a wall-clock time
        if r["type"] == "session_start":
            r["onset_s"] = "-"
    return rows


def session(tree: Path, pid: str) -> dict:
    return json.loads((tree / "sourcedata" / f"sub-{pid}" / "ses-exp2" / "session.json").read_text())


def results_of(meta: dict) -> list[dict]:
    """Per condition: status and each attempt without its wall-clock fields."""
    return [
        {
            "id": c["id"],
            "status": c["status"],
            "attempts": [{k: v for k, v in a.items() if k not in TIMING_ATTEMPT_KEYS} for a in c["attempts"]],
        }
        for c in meta["conditions"]
    ]


@pytest.mark.parametrize("mode", ["jobs2", "scheduler"])
def test_parallel_pilot_equals_serial(trees: dict[str, Path], mode: str) -> None:
    a, b = trees["serial"], trees[mode]
    assert [r["participant_id"] for r in read_tsv(b / "participants.tsv", PARTICIPANT_COLUMNS)] == [
        f"sub-{p}" for p in PIDS
    ]
    for pid in PIDS:
        ra = read_tsv(a / "sourcedata" / f"sub-{pid}" / "ses-exp2" / "ratings.tsv", RATING_COLUMNS)
        rb = read_tsv(b / "sourcedata" / f"sub-{pid}" / "ses-exp2" / "ratings.tsv", RATING_COLUMNS)
        assert len(ra) == 16 and ra == rb  # 4 conditions x (3 Godspeed items + comfort), every column
        assert events(a, pid) == events(b, pid)
        ma, mb = session(a, pid), session(b, pid)
        for key in ("order", "draws", "simulated_participant", "limits", "controller", "status"):
            assert ma[key] == mb[key], key
        assert results_of(ma) == results_of(mb)


def test_parallel_pilot_traces_equal_serial_but_timing(trees: dict[str, Path]) -> None:
    a, b = trees["serial"], trees["jobs2"]
    n = 0
    for pid in PIDS:
        for f in sorted((a / "sourcedata" / f"sub-{pid}" / "ses-exp2").glob("*.f64")):
            ta, tb = (
                read_timeseries(f.with_suffix("")),
                read_timeseries(b / "sourcedata" / f"sub-{pid}" / "ses-exp2" / f.stem),
            )
            assert list(ta.columns) == list(tb.columns) and len(ta) == len(tb) > 0
            for c in ta.columns:
                if c not in TIMING_TRACE_COLUMNS:
                    assert np.array_equal(ta[c].to_numpy(), tb[c].to_numpy(), equal_nan=True), (f.name, c)
            n += 1
    assert n == 4 * len(PIDS)


def test_no_traces_keeps_ratings_events_and_summaries_only(trees: dict[str, Path]) -> None:
    tree = trees["scheduler"]
    for pid in PIDS:
        d = tree / "sourcedata" / f"sub-{pid}" / "ses-exp2"
        assert sorted(p.name for p in d.iterdir()) == [".lock", "events.tsv", "ratings.tsv", "session.json"]
        meta = session(tree, pid)
        assert meta["traces_kept"] is False
        assert all(
            c["attempts"][0]["summary"]["hits"] + c["attempts"][0]["summary"]["misses"] == 2 for c in meta["conditions"]
        )
    traced = sum(f.stat().st_size for f in trees["serial"].rglob("*") if f.is_file())
    bare = sum(f.stat().st_size for f in tree.rglob("*") if f.is_file())
    assert bare * 20 < traced


def test_bad_jobs_is_one_line_exit_2(tmp_path: Path) -> None:
    proto = short_protocol(tmp_path, name="exp2_tiny.yaml")
    r = subprocess.run(
        [sys.executable, "-m", "experiment", "pilot", str(proto), "--participants", "1", "--seed", "1"]
        + ["--data", str(tmp_path / "d"), "--jobs", "0"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and "--jobs" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "d").exists()


def test_local_cluster_workers_run_single_threaded_blas() -> None:
    """Forked workers inherit this process's OpenBLAS pool; its idle threads spinning on the other core made two
    workers on two cores each run at ~0.65x the speed of one. Every local worker is limited to one BLAS thread."""
    from threadpoolctl import threadpool_info

    from experiment import parallel

    def blas_threads() -> list[int]:
        return [int(p["num_threads"]) for p in threadpool_info() if p["user_api"] == "blas"]

    with parallel.dask_client(2, None) as client:
        per_worker = client.run(blas_threads)
    assert len(per_worker) == 2
    assert all(threads and set(threads) == {1} for threads in per_worker.values()), per_worker  # every BLAS pool
