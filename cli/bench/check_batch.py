"""A folder of checks on the local process pool (``--jobs 2``) against a Dask cluster on the same machine
(``--scheduler``, a ``distributed.LocalCluster`` of 2 worker processes): the same ``summary.csv``, the wall time of
each, and what a task costs to schedule against what a trial costs to check.

The logs are the bundled BROAD trials (``replay_logs/broad/*.hdf5``) and those of any folder named in
``IMURIG_BENCH_BROAD`` (``os.pathsep``-separated; a trial of the same name is taken once), each against its own
optical reference, with every estimator installed (the command's default) and ``--no-ribbon`` (the ribbon is a
VTK picture, not the check). Each run is the whole command (``python -m imurig.cli check``, start-up included) into
a fresh folder; the two alternate run by run and the worst of ``RUNS`` is kept. The cluster is started once, and
its workers check two short trials before the first run, untimed (a cluster runs before and after a batch: its
start and that warm-up are reported apart).

The overheads are measured on empty tasks: ``TASKS`` submitted to the cluster and gathered (per task), and mapped
on a 2-process pool. A cluster of W workers beats P local processes when a trial's check costs more than
``overhead / (1/P - 1/W)``; with W = P on one machine it never does (the figures say by how much it loses).

Run ``python -m imurig.cli.bench.check_batch`` for a table (dask.distributed is the ``cluster`` extra).
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from imurig.cli.bench._data import bundled_file

TRIALS = ("02_undisturbed_slow_rotation_B", "07_undisturbed_fast_rotation_B", "10_undisturbed_slow_translation_A",
          "24_disturbed_tapping_A", "33_disturbed_attached_magnet_2cm")
EXTRA_ENV = "IMURIG_BENCH_BROAD"
RUNS = 3
WORKERS = 2
TASKS = 200
#: --quick: two trials cut to this many seconds from the start of their movement (and 5 s of rest before)
QUICK_MOVING_S = 8.0


def trial_files() -> list[Path]:
    """The bundled trials, then those of the ``IMURIG_BENCH_BROAD`` folders not bundled (by name)."""
    files = [bundled_file(f"replay_logs/broad/{name}.hdf5") for name in TRIALS]
    seen = {p.name for p in files}
    for folder in filter(None, os.environ.get(EXTRA_ENV, "").split(os.pathsep)):
        for p in sorted(Path(folder).glob("*.hdf5")):
            if p.name not in seen:
                files.append(p)
                seen.add(p.name)
    return files


def cut_trial(src: Path, dst: Path, rest_s: float = 5.0, moving_s: float = QUICK_MOVING_S) -> None:
    """A BROAD trial cut to ``rest_s`` before its movement starts and ``moving_s`` after (same datasets, attrs):
    a short log the batch checks quickly (the quick bench, the scheduler's tests)."""
    import h5py

    with h5py.File(src) as f, h5py.File(dst, "w") as g:
        rate_hz = float(f.attrs["sampling_rate"])
        start = int(np.argmax(np.asarray(f["movement"])))
        a, b = start - int(rest_s * rate_hz), start + int(moving_s * rate_hz)
        for key in f:
            g[key] = f[key][a:b]
        for key, value in f.attrs.items():
            g.attrs[key] = value


def _check(logs: Path, out: Path, extra: list[str]) -> float:
    """Wall seconds of one ``imurig check LOGS -o OUT`` (the whole command, in a subprocess)."""
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "imurig.cli", "check", str(logs), "--no-ribbon", "-o", str(out),
                           *extra], capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"imurig check {' '.join(extra)} exited {proc.returncode}: {proc.stderr[-500:]}")
    return wall


def _noop(i: int) -> int:
    return i


def _overheads(client, tasks: int) -> dict:
    """Seconds per empty task: submitted to the cluster and gathered, and mapped on a local pool."""
    from concurrent.futures import ProcessPoolExecutor

    start = time.perf_counter()
    client.gather(client.map(_noop, range(tasks), pure=False))
    dask_s = (time.perf_counter() - start) / tasks
    with ProcessPoolExecutor(max_workers=WORKERS) as pool:
        list(pool.map(_noop, range(4)))                       # the processes started
        start = time.perf_counter()
        list(pool.map(_noop, range(tasks)))
        pool_s = (time.perf_counter() - start) / tasks
    return {"dask_s_per_task": dask_s, "pool_s_per_task": pool_s}


def measure(quick: bool = False) -> dict:
    """Both ways over the trials (``quick``: two trials cut to 13 s, one run each, no warm-up): worst wall times,
    the same summary or not, the cluster's start, the per-task overheads and the per-trial cost."""
    from distributed import Client, LocalCluster

    runs = 1 if quick else RUNS
    with tempfile.TemporaryDirectory(prefix="imurig-bench-batch-") as tmp:
        logs = Path(tmp) / "logs"
        logs.mkdir()
        files = trial_files()[:2] if quick else trial_files()
        for p in files:
            if quick:
                cut_trial(p, logs / p.name)
            else:
                (logs / p.name).symlink_to(p.resolve())
        extra = ["--estimator", "gyro"] if quick else []
        start = time.perf_counter()
        with LocalCluster(n_workers=WORKERS, threads_per_worker=1, processes=True, scheduler_port=0,
                          dashboard_address=":0", silence_logs=40) as cluster, Client(cluster) as client:
            cluster_s = time.perf_counter() - start
            ways = {"jobs": ["--jobs", str(WORKERS)], "dask": ["--scheduler", cluster.scheduler_address]}
            warm_s = 0.0
            if not quick:                              # the workers import and compile once, untimed
                warm = Path(tmp) / "warm"
                warm.mkdir()
                for p in files[:WORKERS]:
                    cut_trial(p, warm / p.name, moving_s=2.0)
                warm_s = _check(warm, Path(tmp) / "warm_out", ways["dask"])
            walls: dict[str, list[float]] = {"jobs": [], "dask": []}
            summaries: dict[str, set[bytes]] = {"jobs": set(), "dask": set()}
            for k in range(runs):
                for way in (("jobs", "dask") if k % 2 == 0 else ("dask", "jobs")):   # the order alternates
                    out = Path(tmp) / f"{way}{k}"
                    walls[way].append(_check(logs, out, [*ways[way], *extra]))
                    summaries[way].add((out / "summary.csv").read_bytes())
            over = _overheads(client, 50 if quick else TASKS)
    worst = {way: max(v) for way, v in walls.items()}
    per_trial_s = worst["jobs"] * WORKERS / len(files)         # core-seconds of one trial's check
    # what the cluster adds per batch (the client's import and connection, the round trips), run by run
    fixed_s = float(np.median([d - j for d, j in zip(walls["dask"], walls["jobs"])]))
    return {"trials": [p.name for p in files], "estimators": "gyro" if quick else "every one installed",
            "runs": runs, "jobs_s": walls["jobs"], "dask_s": walls["dask"],
            "jobs_worst_s": round(worst["jobs"], 2), "dask_worst_s": round(worst["dask"], 2),
            "same_summary": len(summaries["jobs"] | summaries["dask"]) == 1,
            "cluster_start_s": round(cluster_s, 2), "cluster_warmup_s": round(warm_s, 2),
            "check_s_per_trial": round(per_trial_s, 2),
            "dask_ms_per_task": round(over["dask_s_per_task"] * 1e3, 3),
            "pool_ms_per_task": round(over["pool_s_per_task"] * 1e3, 3),
            "dask_extra_s_per_batch": round(fixed_s, 2),
            "break_even": _break_even(per_trial_s, over["dask_s_per_task"], fixed_s)}


def _break_even(check_s: float, task_s: float, fixed_s: float, remote_workers: int = 8) -> str:
    """When a cluster of W workers beats the local pool of P processes, in words with this run's figures."""
    gain_s = check_s * (1 / WORKERS - 1 / remote_workers) - task_s      # saved per trial on W workers
    fixed_s = max(fixed_s, 0.0)                     # within the noise the cluster may come out ahead
    trials = max(1, math.ceil(fixed_s / gain_s)) if gain_s > 0 else float("inf")
    return (f"a cluster of W workers beats {WORKERS} local processes when trials x check_s x (1/{WORKERS} - 1/W) > "
            f"extra_s + trials x task_s; here check {check_s:.2f} core-s per trial against {task_s * 1e3:.1f} ms "
            f"scheduling a task (a trial must cost over {task_s / (1 / WORKERS - 1 / remote_workers) * 1e3:.0f} ms "
            f"for W={remote_workers} to pay per task), and {fixed_s:.2f} s more per batch: with W={WORKERS} (this "
            f"machine's cores) never faster; with W={remote_workers} workers as fast, from {trials} trials")


def run(quick: bool = False) -> dict:
    """The ``check_batch`` part of ``imurig bench`` (skipped, said so, without dask.distributed)."""
    from importlib.util import find_spec

    if find_spec("distributed") is None:
        return {"check_batch": {"skipped": "dask.distributed is not installed (pip install \"imurig[cluster]\")"}}
    m = measure(quick)
    n = len(m["trials"])
    return {"check_batch": {
        "scope": f"imurig check FOLDER, {n} BROAD trials{' cut to 13 s' if quick else ''} each against its own "
                 f"reference, {m['estimators']} estimator(s), --no-ribbon; --jobs {WORKERS} against --scheduler "
                 f"(LocalCluster, {WORKERS} worker processes, 1 thread each) on this machine; whole command wall "
                 f"time, worst of {m['runs']} alternating; overheads on {TASKS if not quick else 50} empty tasks",
        **m}}


def main() -> int:
    m = run()["check_batch"]
    print(f"{len(m['trials'])} trials ({', '.join(t[:2] for t in m['trials'])}), {m['estimators']}; "
          f"summary.csv the same: {m['same_summary']}")
    print("| way | runs (s) | worst (s) |")
    print("|---|---|---|")
    for way in ("jobs", "dask"):
        print(f"| {way} | {', '.join(f'{w:.2f}' for w in m[f'{way}_s'])} | {m[f'{way}_worst_s']:.2f} |")
    print(f"cluster start {m['cluster_start_s']} s, warm-up {m['cluster_warmup_s']} s; a check costs "
          f"{m['check_s_per_trial']} core-s per trial; scheduling {m['dask_ms_per_task']} ms per task on the "
          f"cluster, {m['pool_ms_per_task']} ms on the pool; the cluster adds {m['dask_extra_s_per_batch']} s "
          f"per batch")
    print(m["break_even"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
