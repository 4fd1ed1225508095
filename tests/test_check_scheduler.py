"""``imurig check FOLDER`` as a batch: on a Dask cluster (``--scheduler``, a ``distributed.LocalCluster`` of two
worker processes here) the same ``summary.csv`` as the local pool (``--jobs``); a worker killed mid-batch costs
only its log (retried once, then reported); a rerun skips the logs whose outputs are up to date; the errors for a
missing dask or an unreachable scheduler. The logs are the bundled BROAD trials cut to 13 s (5 s of rest, 8 s of
movement), each its own reference."""
from __future__ import annotations

import csv
import json
import os
import time
from pathlib import Path

import pytest

from conftest import BROAD
from imurig.cli.bench.check_batch import cut_trial

TRIALS = ("02_undisturbed_slow_rotation_B", "07_undisturbed_fast_rotation_B", "10_undisturbed_slow_translation_A")
KILLED = "b07"               # the log whose worker is killed
ARGS = ("--no-ribbon", "--estimator", "gyro", "vqf")


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("logs")
    for letter, trial in zip("abc", TRIALS):
        cut_trial(BROAD / f"{trial}.hdf5", folder / f"{letter}{trial[:2]}.hdf5", moving_s=8.0)
    return folder


def _names(folder: Path) -> list[str]:
    return sorted(p.stem for p in folder.glob("*.hdf5"))


@pytest.fixture(scope="module")
def by_jobs(logs, tmp_path_factory):
    """The local pool's batch: the outputs every cluster run is compared with."""
    from conftest import run_cli

    out = tmp_path_factory.mktemp("jobs") / "out"
    run_cli("check", str(logs), *ARGS, "--jobs", "2", "-o", str(out))
    return out


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed", reason="dask.distributed (extra 'cluster') runs the cluster")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, memory_limit="1GiB",
                                  scheduler_port=0, dashboard_address=":0", silence_logs=40) as c:
        with distributed.Client(c) as client:
            yield c, client


def _rows(out: Path) -> list[dict]:
    with open(out / "summary.csv", newline="") as f:
        return list(csv.DictReader(f))


def _metrics(out: Path, stem: str) -> dict:
    return json.loads((out / stem / "metrics.json").read_text())


def _pids(client) -> set[int]:
    return set(client.run(os.getpid).values())


def test_logs_are_short_real_trials(logs):
    assert _names(logs) == ["a02", "b07", "c10"]


def test_scheduler_batch_is_the_pools_and_survives_killed_workers(cli, logs, by_jobs, cluster, tmp_path,
                                                                   monkeypatch):
    """On the cluster, the worker checking b07 ends (os._exit) on its first attempt: the scheduler gives the log
    to a worker again, and the batch ends with the local pool's summary, every log's metrics the same. A rerun
    on the cluster checks nothing (every log is up to date) and writes the same summary. Then b07 ends its worker
    twice: its row says so, the other rows are the pool's, and a rerun with --jobs checks only b07.
    (One test: one cluster and one pool batch per xdist worker.)"""
    c, client = cluster
    client.wait_for_workers(2, timeout=120)        # (a worker the nanny restarts takes a while on a busy machine)
    pids = _pids(client)
    monkeypatch.setenv("IMURIG_TEST_WORKER_EXIT", f"{KILLED}=1")
    out = tmp_path / "out"
    proc = cli("check", str(logs), *ARGS, "--scheduler", c.scheduler_address, "-o", str(out))
    assert (out / "summary.csv").read_bytes() == (by_jobs / "summary.csv").read_bytes()
    assert len(_rows(out)) == 3 * 2 and all(r["error"] == "" for r in _rows(out))
    for stem in _names(logs):
        assert _metrics(out, stem) == _metrics(by_jobs, stem)
    assert (out / "summary.html").read_text() == (by_jobs / "summary.html").read_text()
    assert "imurig check [####################] 3/3" in proc.stderr      # the pool's progress lines
    assert len(pids - _pids(client)) == 1          # one of the two worker processes was killed
    monkeypatch.delenv("IMURIG_TEST_WORKER_EXIT")
    before = {s: (out / s / "metrics.json").stat().st_mtime_ns for s in _names(logs)}
    again = cli("check", str(logs), *ARGS, "--scheduler", c.scheduler_address, "-o", str(out))
    assert again.stderr.count("up to date") == 3
    assert {s: (out / s / "metrics.json").stat().st_mtime_ns for s in _names(logs)} == before
    assert (out / "summary.csv").read_bytes() == (by_jobs / "summary.csv").read_bytes()

    # b07 ends its worker on its first attempt and on its retry: reported in its row, nothing else lost
    client.wait_for_workers(2, timeout=120)
    pids = _pids(client)
    monkeypatch.setenv("IMURIG_TEST_WORKER_EXIT", f"{KILLED}=2")
    out = tmp_path / "twice"
    proc = cli("check", str(logs), *ARGS, "--scheduler", c.scheduler_address, "-o", str(out), check=False)
    assert proc.returncode == 1
    rows, expected = _rows(out), _rows(by_jobs)
    killed = [r for r in rows if Path(r["imu"]).stem == KILLED]
    assert len(killed) == 1 and "worker died twice" in killed[0]["error"]
    assert [r for r in rows if Path(r["imu"]).stem != KILLED] == [r for r in expected
                                                                 if Path(r["imu"]).stem != KILLED]
    assert f"{KILLED}.hdf5 error: its worker died twice" in proc.stderr
    assert not (out / KILLED / "metrics.json").exists()
    assert _pids(client) != pids                   # killed on its first attempt and on its retry (the same
    #                                               slot may have died twice: one pid gone, or two)
    # a rerun checks only the failed log (the others are up to date) and completes the batch
    monkeypatch.delenv("IMURIG_TEST_WORKER_EXIT")
    proc = cli("check", str(logs), *ARGS, "--jobs", "2", "-o", str(out))
    assert proc.stderr.count("up to date") == 2
    assert (out / "summary.csv").read_bytes() == (by_jobs / "summary.csv").read_bytes()


def test_jobs_resume_redoes_what_changed(cli, logs, tmp_path):
    """--jobs: a rerun skips up-to-date logs; a log newer than its outputs is checked again; --force redoes all;
    other parameters are another check, refused over the stored one without --overwrite."""
    mine = tmp_path / "logs"
    mine.mkdir()
    for name in ("a02.hdf5", "c10.hdf5"):            # two logs: one round on two processes
        (mine / name).write_bytes((logs / name).read_bytes())
    out = tmp_path / "out"
    cli("check", str(mine), *ARGS, "--jobs", "2", "-o", str(out))
    expected = _rows(out)
    stamp = json.loads((out / "a02" / "check_params.json").read_text())
    assert stamp["job"]["params"]["estimators"] == ["gyro", "vqf"] and len(stamp["fingerprint"]) == 64
    later = time.time_ns() + 5_000_000_000
    os.utime(mine / "c10.hdf5", ns=(later, later))          # c10's log is newer than its outputs
    before = {s: (out / s / "metrics.json").stat().st_mtime_ns for s in _names(mine)}
    proc = cli("check", str(mine), *ARGS, "--jobs", "2", "-o", str(out))
    assert proc.stderr.count("up to date") == 1 and "a02.hdf5: up to date" in proc.stderr
    after = {s: (out / s / "metrics.json").stat().st_mtime_ns for s in _names(mine)}
    assert [s for s in before if before[s] != after[s]] == ["c10"]
    assert _rows(out) == expected and len(expected) == 2 * 2
    proc = cli("check", str(mine), *ARGS, "--jobs", "2", "--force", "-o", str(out))
    assert "up to date" not in proc.stderr and _rows(out) == expected
    refused = cli("check", str(mine), "--no-ribbon", "--estimator", "gyro", "-o", str(out), check=False)
    assert refused.returncode == 1 and "--overwrite" in refused.stderr and "earlier run" in refused.stderr


def test_scheduler_errors_are_one_line(cli, logs, tmp_path):
    import socket

    with socket.socket() as s:                       # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "out"
    proc = cli("check", str(logs), "--scheduler", f"tcp://127.0.0.1:{port}", "-o", str(out), check=False)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]
    assert f"tcp://127.0.0.1:{port}" in proc.stderr and "cannot reach" in proc.stderr
    assert "dask scheduler" in proc.stderr and "leave out --scheduler" in proc.stderr
    bad = cli("check", str(logs), "--scheduler", "localhost", "-o", str(out), check=False)
    assert bad.returncode == 1 and "tcp://HOST:PORT" in bad.stderr
    both = cli("check", str(logs), "--scheduler", "tcp://127.0.0.1:1", "--jobs", "2", "-o", str(out), check=False)
    assert both.returncode == 1 and "not both" in both.stderr


def test_scheduler_without_dask_says_what_to_install(cli, logs, tmp_path, monkeypatch):
    """dask.distributed not importable (a package of that name that fails to import, first on the path)."""
    fake = tmp_path / "site" / "distributed"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('not installed (test)')\n")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(fake.parent), os.environ.get("PYTHONPATH", "")]))
    proc = cli("check", str(logs), "--scheduler", "tcp://127.0.0.1:8786", "-o", str(tmp_path / "out"), check=False)
    assert proc.returncode == 1, proc.stderr
    line = proc.stderr.strip()
    assert line.splitlines() == [line] and "imurig[cluster]" in line and "tcp://127.0.0.1:8786" in line
