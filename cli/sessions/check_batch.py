"""A batch of checks (``imurig check FOLDER``): one check per log, on the local process pool (``--jobs``) or on a
Dask cluster (``--scheduler tcp://HOST:PORT``), resumable, and a log whose worker dies costs only that log.

A job is the command's tuple ``(imu_path, ref_path, params, outdir, ribbon, rig_path)``; ``worker(job)`` returns
``(imu_path, metrics | None, error | None, notes)`` (``cli.commands.check._worker``). The results come back in the
jobs' order whichever way they ran, as plain JSON values (what ``metrics.json`` holds), so ``summary.csv`` is the
same from the pool, the cluster or a resumed run.

**Resuming.** A finished log's folder holds :data:`STAMP` (the fingerprint of its job: the check's parameters,
its files, the report options, imurig's version). A log whose stamp matches and whose outputs (``metrics.json``,
``report.html``, the stamp) are all newer than its inputs (the log, its reference, the rig file, an ``--estimate``
file) is not checked again (unless ``force``): its stored ``metrics.json`` goes into the summary.

**Dying workers.** Each run of a log counts its attempts in :data:`ATTEMPTS` in its folder before it starts (the
logs, references and the output folder are on a file system every worker sees, at the same paths). When a worker
dies (killed, out of memory, crashed) the scheduler hands its log to another worker; that second attempt runs, a
third does not: the log is reported failed (its worker died twice) and the rest of the batch goes on. Dask's own
``KilledWorker`` (the scheduler's ``distributed.scheduler.allowed-failures``, 3 by default) is reported the same
way if it comes first. Only that log's row is lost; every other result is kept.

``IMURIG_TEST_WORKER_EXIT=STEM=N`` (tests only) makes the first N attempts at the log of that stem end their
worker process (``os._exit``) before checking it.
"""
from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, is_dataclass
from pathlib import Path

from imurig.errors import InputError

STAMP = "check_params.json"
ATTEMPTS = ".attempts"
#: the outputs that must be newer than a log's inputs for it to count as done
DONE_FILES = ("metrics.json", "report.html", STAMP)
#: seconds to reach the scheduler before giving up
CONNECT_TIMEOUT_S = 10
DIED_TWICE = "its worker died twice while checking it (killed, out of memory or crashed); the rest of the batch is kept"
TEST_EXIT_ENV = "IMURIG_TEST_WORKER_EXIT"


# --- resuming ------------------------------------------------------------------------------------------------

def _plain(value):
    """A job's parameters as JSON values (dataclasses, numpy arrays, paths), for the fingerprint."""
    from imurig.cli.report import jsonable

    if is_dataclass(value) and not isinstance(value, type):
        value = asdict(value)
    return json.loads(json.dumps(jsonable(value), sort_keys=True, default=str))


def job_parameters(job: tuple) -> dict:
    """What decides a log's outputs besides its files' contents: the files, the check's parameters, the report
    options and imurig's version."""
    import imurig

    imu_path, ref_path, params, _outdir, ribbon, rig = job
    return {"imu": str(Path(imu_path).resolve()), "reference": str(Path(ref_path).resolve()),
            "rig": str(Path(rig).resolve()) if rig else None, "ribbon": bool(ribbon), "params": _plain(params),
            "imurig": getattr(imurig, "__version__", "")}


def fingerprint(job: tuple) -> str:
    """The sha256 of :func:`job_parameters` (canonical JSON)."""
    text = json.dumps(job_parameters(job), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def inputs_of(job: tuple) -> list[Path]:
    """The files a log's outputs are made from (those that exist): the log, its reference, the rig file and an
    ``--estimate`` file."""
    imu_path, ref_path, params, _outdir, _ribbon, rig = job
    files = [imu_path, ref_path, rig, getattr(params, "estimate_path", None)]
    return [Path(f) for f in files if f and Path(f).exists()]


def stamped(job: tuple) -> bool:
    """Whether the log's folder holds the outputs of this same job (its stamp matches), up to date or not."""
    stamp = Path(job[3]) / STAMP
    try:
        return json.loads(stamp.read_text()).get("fingerprint") == fingerprint(job)
    except (OSError, ValueError, AttributeError):
        return False


def _attempts(out: Path) -> tuple[int, str]:
    """(attempts begun, their job's fingerprint) of a log's folder: (0, "") when none is under way."""
    try:
        count, _, print_ = (out / ATTEMPTS).read_text().strip().partition(" ")
        return int(count), print_
    except (OSError, ValueError):
        return 0, ""


def owned(job: tuple) -> bool:
    """Whether the log's folder holds this same job's outputs, finished (:func:`stamped`) or begun (an attempt
    of it was under way when an earlier batch stopped): the batch replaces them without ``--overwrite``."""
    return stamped(job) or _attempts(Path(job[3]))[1] == fingerprint(job)


def stored_metrics(job: tuple) -> dict | None:
    """The metrics of an earlier run of this job whose outputs are newer than its inputs, else None."""
    out = Path(job[3])
    if not stamped(job):
        return None
    try:
        done = min(os.stat(out / name).st_mtime_ns for name in DONE_FILES)
        newest = max((os.stat(p).st_mtime_ns for p in inputs_of(job)), default=0)
        if done <= newest:
            return None
        return json.loads((out / "metrics.json").read_text())
    except (OSError, ValueError):
        return None


def write_stamp(job: tuple) -> None:
    """Mark a log's folder as holding the finished outputs of ``job``."""
    out = Path(job[3])
    (out / STAMP).write_text(json.dumps({"fingerprint": fingerprint(job), "job": job_parameters(job)},
                                        indent=2, sort_keys=True) + "\n")


# --- one log, on any worker ----------------------------------------------------------------------------------

def run_one(worker: Callable, job: tuple, exit_attempts: int = 0) -> tuple:
    """Run ``worker(job)`` once more, counting the attempt in the log's folder first; the third attempt after
    two that ended with their worker is not run but reported (:data:`DIED_TWICE`)."""
    out = Path(job[3])
    out.mkdir(parents=True, exist_ok=True)
    marker = out / ATTEMPTS
    started, _ = _attempts(out)
    if started >= 2:
        marker.unlink(missing_ok=True)
        return job[0], None, DIED_TWICE, ()
    marker.write_text(f"{started + 1} {fingerprint(job)}\n")
    (out / STAMP).unlink(missing_ok=True)  # being redone: not done until this attempt ends
    if started < exit_attempts:
        os._exit(70)                       # tests only: the worker process ends here, mid-batch
    result = worker(job)
    marker.unlink(missing_ok=True)
    if result[1] is not None:
        write_stamp(job)                   # here, not by the client: a finished log counts whatever happens next
    else:
        try:
            out.rmdir()                    # a log that failed leaves no empty folder
        except OSError:
            pass
    return result


def _test_exits() -> dict[str, int]:
    text = os.environ.get(TEST_EXIT_ENV, "")
    stem, _, n = text.partition("=")
    return {stem: int(n or 1)} if stem else {}


def _plain_result(result: tuple) -> tuple:
    """A worker's result with its metrics as ``metrics.json`` holds them (NaN as None), like a stored one."""
    from imurig.cli.report import jsonable

    imu_path, m, err, notes = result
    return imu_path, (json.loads(json.dumps(jsonable(m))) if m is not None else None), err, tuple(notes)


# --- the batch -----------------------------------------------------------------------------------------------

def run_batch(jobs: list[tuple], worker: Callable, *, processes: int | None = None, scheduler: str | None = None,
              force: bool = False, step: Callable[[str], None] = lambda what: None,
              say: Callable[[str], None] = lambda text: None) -> list[tuple[str, dict | None, str | None]]:
    """Check every job: skip those done before (:func:`stored_metrics`, unless ``force``), run the others on
    ``processes`` local processes, or on the Dask scheduler at ``scheduler``; returns ``(imu_path, metrics,
    error)`` per job in the jobs' order. ``step(name)`` is called as each log finishes (or is skipped), ``say`` for
    each note."""
    results: dict[int, tuple] = {}
    todo = []
    for i, job in enumerate(jobs):
        m = None if force else stored_metrics(job)
        if m is not None:
            results[i] = (job[0], m, None)
            say(f"{Path(job[0]).name}: up to date (outputs newer than its inputs, same parameters), skipped")
            step(Path(job[0]).name)
        else:
            (Path(job[3]) / ATTEMPTS).unlink(missing_ok=True)     # an interrupted earlier run counts nothing
            todo.append(i)
    exits = _test_exits()
    calls = [(worker, jobs[i], exits.get(Path(jobs[i][0]).stem, 0)) for i in todo]

    def done(i: int, result: tuple) -> None:
        imu_path, m, err, notes = _plain_result(result)
        for note in notes:
            say(f"{Path(imu_path).name}: {note}")
        results[i] = (imu_path, m, err)
        step(Path(imu_path).name)

    if calls and scheduler:
        _on_cluster(scheduler, todo, calls, done)
    elif calls:
        with ProcessPoolExecutor(max_workers=min(len(calls), processes or os.cpu_count() or 1)) as pool:
            for i, result in zip(todo, pool.map(run_one, *zip(*calls))):
                done(i, result)
    return [results[i] for i in range(len(jobs))]


def check_address(address: str) -> tuple[str, int]:
    """``(host, port)`` of a scheduler address ``SCHEME://HOST:PORT`` (or ``HOST:PORT``, tcp), or one
    :class:`InputError`; said before any log is read."""
    import re

    found = re.fullmatch(r"(?:([a-z][a-z0-9+]*)://)?(\[[^\]]+\]|[^:/\s]+):(\d{1,5})", address.strip())
    if not found or int(found.group(3)) > 65535:
        raise InputError(f"--scheduler {address}: give the scheduler's address as tcp://HOST:PORT (the one "
                         f"'dask scheduler' prints)")
    return found.group(2).strip("[]"), int(found.group(3))


def connect(address: str):
    """A ``distributed.Client`` of the scheduler at ``address`` that has a worker, or one :class:`InputError`
    saying what to do (not installed, nothing listening there, no answer, no workers)."""
    host, port = check_address(address)
    try:
        from distributed import Client
    except ImportError:
        raise InputError(f"--scheduler {address}: needs dask.distributed, which is not installed: pip install "
                         f"\"imurig[cluster]\" (or leave out --scheduler to use the local process pool)") from None
    todo = ("start one (dask scheduler; then dask worker ADDRESS on each machine) and give the address it prints, "
            "or leave out --scheduler to use the local process pool")
    if address.startswith(("tcp://", "tls://")) or "://" not in address:
        import socket

        try:                                   # nothing listening fails at once, not after the client's timeout
            socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
        except OSError as exc:
            raise InputError(f"--scheduler {address}: cannot reach a Dask scheduler there "
                             f"({exc.strerror or exc}); {todo}") from None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"--scheduler {address}: no Dask scheduler answers there ({why}); {todo}") from None
    try:
        client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
    except TimeoutError:
        client.close()
        raise InputError(f"--scheduler {address}: the scheduler has no workers (waited {CONNECT_TIMEOUT_S} s); "
                         f"start some: dask worker {address}") from None
    return client


def _on_cluster(address: str, todo: list[int], calls: list[tuple], done: Callable[[int, tuple], None]) -> None:
    with connect(address) as client:
        from distributed import as_completed
        from distributed.scheduler import KilledWorker

        batch = os.urandom(4).hex()
        futures = {}
        for i, (worker, job, exits) in zip(todo, calls):
            key = f"imurig-check-{Path(job[0]).stem}-{i}-{batch}"
            futures[client.submit(run_one, worker, job, exits, key=key, pure=False)] = (i, job)
        for future in as_completed(futures, loop=client.loop):
            i, job = futures[future]
            try:
                result = future.result()
            except KilledWorker:
                (Path(job[3]) / ATTEMPTS).unlink(missing_ok=True)
                result = (job[0], None, DIED_TWICE, ())
            except Exception as exc:        # noqa: BLE001 - one log's crash on the cluster is that log's error
                result = (job[0], None, f"failed on the cluster: {type(exc).__name__}: {exc}", ())
            # let the scheduler forget it: a result held on a worker that dies later would be checked again,
            # rewriting that log's folder while the batch goes on (or being cut off when it ends)
            future.release()
            done(i, result)
