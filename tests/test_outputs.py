"""One rule for every command that writes: an output is never one of the command's inputs, an existing output is
replaced only with ``--overwrite``, and a full disk ends the command with one line naming the file, the partial
output removed and exit 1 (``cli/commands/_common.py`` ``check_output``, ``imurig.cli.main``).

The full disk is real: a 64 KiB tmpfs mounted for the test (the tests run as root in CI). Where it cannot be
mounted, those tests are skipped and ``test_a_full_disk_inside_a_command_removes_what_it_wrote`` still checks the
same path with a write that raises ENOSPC."""
from __future__ import annotations

import errno
import hashlib
import os
import shutil
import subprocess
import uuid
from pathlib import Path

import pytest

from conftest import BUNDLED_LOG, run_cli
from imurig.cli import main
from test_cli_errors import FULL_BODY, FULL_BODY_RIG, OUTPUTS, PORT, TRIAL07, _one_line_error

#: the input file a link posing as the output points at, where it is not the row's first argument
FIRST_INPUT = {("calibrate", "-o"): FULL_BODY_RIG}


def _argv(tmp_path: Path, command: str, base, path: str) -> list[str]:
    argv = [command, *(a.replace("{tmp}", str(tmp_path)) for a in base)]
    argv[argv.index("{}")] = path
    return argv


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


#: the file outputs of commands that read files (live and record read ports, and --rig: tested below; check's
#: folder: test_check_refuses_to_replace_an_earlier_report)
WRITERS = [row for row in OUTPUTS if row[0] not in ("live", "record") and row[4] != "folder"]


@pytest.mark.parametrize("command, option, base, suffix, kind", WRITERS, ids=[f"{c} {o}" for c, o, *_ in WRITERS])
def test_an_input_is_never_an_output_even_with_overwrite(capsys, tmp_path, command, option, base, suffix, kind):
    """The output named by a link to the command's input (another name, the same file) is refused, --overwrite or
    not, and the input is untouched. Before, ``decode copy.mcap -o copy.mcap`` replaced the recording with CSV."""
    base = list(base)
    source = Path(FIRST_INPUT.get((command, option), base[0] if not base[0].startswith("-") else base[1]))
    copy = tmp_path / f"input{source.suffix}"
    shutil.copyfile(source, copy)
    base[base.index(str(source))] = str(copy)
    link = tmp_path / f"same{suffix}"
    link.symlink_to(copy)
    before = _digest(copy)
    _one_line_error(capsys, [*_argv(tmp_path, command, base, str(link)), "--overwrite"], option, "is an input")
    _one_line_error(capsys, _argv(tmp_path, command, base, str(link)), option, "is an input")
    assert _digest(copy) == before


@pytest.mark.parametrize("command, option, base, suffix, kind", WRITERS, ids=[f"{c} {o}" for c, o, *_ in WRITERS])
def test_an_existing_output_is_replaced_only_with_overwrite(capsys, tmp_path, command, option, base, suffix, kind):
    old = tmp_path / f"old{suffix}"
    old.write_bytes(b"an earlier result")
    _one_line_error(capsys, _argv(tmp_path, command, base, str(old)), option, "already exists; give another")
    assert old.read_bytes() == b"an earlier result"


def test_record_never_writes_over_its_rig_file(capsys, tmp_path):
    rig = tmp_path / "arm.toml"
    shutil.copyfile(FULL_BODY_RIG, rig)
    before = _digest(rig)
    _one_line_error(capsys, ["record", *PORT, "--rig", str(rig), "-o", str(rig), "--overwrite"], "-o",
                    "is an input")
    assert _digest(rig) == before


def test_decode_and_integrate_refuse_their_own_input_and_overwrite_replaces_an_output(tmp_path):
    """The two commands of the issue, as a user types them."""
    copy = tmp_path / "copy.mcap"
    shutil.copyfile(BUNDLED_LOG, copy)
    proc = run_cli("decode", str(copy), "-o", str(copy), check=False)
    assert proc.returncode == 1 and "is an input" in proc.stderr and _digest(copy) == _digest(BUNDLED_LOG)
    samples = tmp_path / "s.csv"
    run_cli("decode", str(copy), "-o", str(samples))
    first = samples.read_bytes()
    proc = run_cli("integrate", str(samples), "-o", str(samples), check=False)
    assert proc.returncode == 1 and "is an input" in proc.stderr and samples.read_bytes() == first
    proc = run_cli("decode", str(copy), "-o", str(samples), check=False)
    assert proc.returncode == 1 and "--overwrite" in proc.stderr
    run_cli("decode", str(copy), "-o", str(samples), "--overwrite")
    assert samples.read_bytes() == first                     # the same samples, written again


def test_check_refuses_to_replace_an_earlier_report(capsys, tmp_path):
    """A check folder that holds files check writes is refused without --overwrite; one that holds only other files
    is used, and keeps them."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    argv = ["check", str(TRIAL07), "-o", str(out), "--no-ribbon", "--estimator", "gyro"]
    assert main(argv) == 0
    capsys.readouterr()
    assert (out / "report.html").is_file() and (out / "notes.txt").read_text() == "mine"
    report = (out / "metrics.json").read_bytes()
    _one_line_error(capsys, argv, "-o", "from an earlier run; give another folder, or --overwrite")
    assert (out / "metrics.json").read_bytes() == report
    (out / "metrics.json").write_text("{}")
    assert main([*argv, "--overwrite"]) == 0
    assert (out / "metrics.json").read_bytes() == report and (out / "notes.txt").read_text() == "mine"


# --- a full disk --------------------------------------------------------------------------------------------

@pytest.fixture
def full_disk(tmp_path):
    """A 64 KiB tmpfs: every output of the bundled recording fills it."""
    where = tmp_path / f"full-{uuid.uuid4().hex[:6]}"
    where.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(where)], capture_output=True,
                          text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({proc.stderr.strip()}): see the ENOSPC test below")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], check=True)


FULL_DISK = [
    ("decode", [str(BUNDLED_LOG), "-o", "{}/samples.csv"]),
    ("integrate", [str(BUNDLED_LOG), "-o", "{}/orientation.csv"]),
    ("convert", [str(BUNDLED_LOG), "-o", "{}/copy.mcap"]),
    ("convert", [str(BUNDLED_LOG), "-o", "{}/samples.csv"]),
    ("export", [str(FULL_BODY), "--rig", str(FULL_BODY_RIG), "-o", "{}/body.csv"]),
    ("replay", [str(BUNDLED_LOG), "--screenshot", "{}/replay.png", "--size", "640x480"]),
    ("check", [str(TRIAL07), "-o", "{}/check", "--no-ribbon", "--estimator", "gyro"]),
]


@pytest.mark.parametrize("command, args", FULL_DISK,
                         ids=[f"{c} {next(x for x in a if '{}' in x).rsplit('/', 1)[-1]}" for c, a in FULL_DISK])
def test_a_full_disk_gives_one_line_and_leaves_no_partial_file(full_disk, command, args):
    """Before: a traceback of OSError 28 and a cut file the size of the disk left behind."""
    argv = [a.replace("{}", str(full_disk)) for a in args]
    target = next(a for a in argv if a.startswith(str(full_disk)))
    proc = run_cli(command, *argv, check=False)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    assert lines[-1].startswith(f"imurig {command}: error: no space left on device writing {target}"), lines[-1]
    assert "partial output was removed" in lines[-1]
    assert not list(full_disk.iterdir()), list(full_disk.rglob("*"))


def test_a_full_disk_inside_a_command_removes_what_it_wrote(capsys, tmp_path, monkeypatch):
    """The same path without a tmpfs: the samples writer fails with ENOSPC halfway through its rows."""
    import imurig.cli.commands.decode as decode

    real = decode.write_samples_csv

    def fails_halfway(out, samples):
        real(out, samples[: len(samples) // 2])
        out.flush()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(decode, "write_samples_csv", fails_halfway)
    target = tmp_path / "samples.csv"
    assert main(["decode", str(BUNDLED_LOG), "-o", str(target)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"imurig decode: error: no space left on device writing {target}; the partial output was "
                   f"removed: free some space or write to another disk"]
    assert not target.exists()


def test_a_failed_record_leaves_no_empty_file_to_block_the_retry(tmp_path):
    """A port that is not there: before, the first try left a recording of metadata only, and the retry said
    "already exists"."""
    out = tmp_path / "session.mcap"
    argv = ["record", "--port", str(tmp_path / "ttyGONE"), "--baud", "115200", "--protocol", "xsens",
            "--no-reconnect", "-o", str(out)]
    for _ in range(2):
        proc = run_cli(*argv, check=False, timeout=60)
        assert proc.returncode == 1, proc.stderr
        assert "no such serial port" in proc.stderr and "already exists" not in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert not out.exists()
