"""Every command refuses bad output paths and bad option combinations before any work: one line naming the option,
exit status 1, no traceback. The matrix is checked against the parsers, so a new command (or a new output option)
that is not walked through it fails here."""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import pytest

from conftest import BUNDLED_LOG, BROAD, run_cli
from imurig.cli import COMMANDS, build_parser, main

TRIAL07 = BROAD / "07_undisturbed_fast_rotation_B.hdf5"
FULL_BODY = BUNDLED_LOG.parent / "full_body_xsens.mcap"
FULL_BODY_RIG = BUNDLED_LOG.parent / "full_body.toml"
OUTPUT_DESTS = ("output", "screenshot", "movie")
LIVE = ("live", "--port", "/dev/null", "--baud", "115200", "--protocol", "xsens", "--duration", "1")
PORT = ("--port", "/dev/null", "--baud", "115200", "--protocol", "xsens")

#: (command, option, base arguments with {} where the path goes, suffix of a good name, "folder" / "suffix" (the
#: suffix is checked) / "any")
OUTPUTS = [
    ("decode", "-o", (str(BUNDLED_LOG), "-o", "{}"), ".csv", "any"),
    ("integrate", "-o", (str(BUNDLED_LOG), "-o", "{}"), ".csv", "any"),
    ("replay", "--screenshot", (str(BUNDLED_LOG), "--screenshot", "{}"), ".png", "suffix"),
    ("replay", "--movie", (str(BUNDLED_LOG), "--movie", "{}"), ".mp4", "suffix"),
    ("live", "-o", (*LIVE[1:], "--screenshot", "{tmp}/ok.png", "-o", "{}"), ".mcap", "any"),
    ("live", "--screenshot", (*LIVE[1:], "--no-record", "--screenshot", "{}"), ".png", "suffix"),
    ("record", "-o", (*PORT, "-o", "{}"), ".mcap", "any"),
    ("check", "-o", (str(BUNDLED_LOG), "-r", str(TRIAL07), "-o", "{}"), "", "folder"),
    ("convert", "-o", (str(BUNDLED_LOG), "-o", "{}"), ".csv", "suffix"),
    ("calibrate", "-o", ("--rig", str(FULL_BODY_RIG), str(FULL_BODY), "-o", "{}"), ".toml", "suffix"),
    ("calibrate", "--screenshot", ("--mag", str(TRIAL07), "-o", "{tmp}/ok.toml", "--screenshot", "{}"), ".png",
     "suffix"),
    ("export", "-o", (str(FULL_BODY), "--rig", str(FULL_BODY_RIG), "-o", "{}"), ".sto", "suffix"),
    ("noise", "-o", (str(TRIAL07), "--window", "longest", "-o", "{}"), ".png", "suffix"),
    ("export", "--screenshot", (str(FULL_BODY), "--rig", str(FULL_BODY_RIG), "-o", "{tmp}/ok.csv",
                                "--screenshot", "{}"), ".png", "suffix"),
]


def _output_options() -> set[tuple[str, str]]:
    """(command, shortest flag) of every option whose dest says it writes a file."""
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    found = set()
    for name in COMMANDS:
        for action in sub.choices[name]._actions:
            if action.dest in OUTPUT_DESTS and action.option_strings:
                found.add((name, min(action.option_strings, key=len)))
    return found


def test_the_matrix_covers_every_output_option_of_every_command():
    assert {(c, o) for c, o, *_ in OUTPUTS} == _output_options()


def _unwritable(tmp_path: Path) -> Path:
    """A folder this process cannot write in: /sys for root (which passes every permission bit), else a
    read-only folder."""
    if os.geteuid() == 0:
        return Path("/sys")
    d = tmp_path / "readonly"
    d.mkdir()
    d.chmod(0o500)
    return d


def _cases(tmp_path: Path, suffix: str, kind: str) -> list[tuple[str, str]]:
    """(path, what the one line must say) for each bad output path."""
    a_file = tmp_path / "notes.txt"
    a_file.write_text("not a folder\n")
    name = "out" + suffix
    cases = [(str(tmp_path / "missing" / name), "does not exist"),
             (str(a_file / name), "is a file, not a folder"),
             (str(_unwritable(tmp_path) / name), "cannot write in")]
    if kind == "folder":
        cases.append((str(a_file), "a folder is wanted"))
    else:
        cases.append((str(tmp_path) + "/", "is a folder; give a file name such as"))
    if kind == "suffix":
        cases.append((str(tmp_path / "out.unknown"), "must end with" if suffix == ".csv" else "give a file ending in"))
    return cases


def _one_line_error(capsys, argv: list[str], option: str, says: str) -> None:
    code = main(argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 1, (argv, err)
    assert len(lines) == 1, (argv, err)
    assert lines[0].startswith(f"imurig {argv[0]}: error: "), err
    assert option in lines[0] and says in lines[0], (argv, err)


@pytest.mark.parametrize("command, option, base, suffix, kind", OUTPUTS, ids=[f"{c} {o}" for c, o, *_ in OUTPUTS])
def test_a_bad_output_path_is_refused_before_any_work(capsys, tmp_path, command, option, base, suffix, kind):
    for path, says in _cases(tmp_path, suffix, kind):
        argv = [command, *(a.replace("{tmp}", str(tmp_path)) for a in base)]
        argv[argv.index("{}")] = path
        _one_line_error(capsys, argv, option, says)
    assert not any(p.name.startswith("out") for p in tmp_path.iterdir())     # nothing was written anywhere


def test_record_refuses_an_existing_file_unless_overwrite(capsys, tmp_path):
    existing = tmp_path / "session.mcap"
    existing.write_bytes(b"keep me")
    _one_line_error(capsys, ["record", *PORT, "-o", str(existing)], "-o", "already exists")
    assert existing.read_bytes() == b"keep me"


@pytest.mark.parametrize("argv, option, says", [
    (["replay", str(BUNDLED_LOG), "--colour", "error", "--screenshot", "{tmp}/x.png"], "--colour error",
     "needs --reference"),
    (["replay", str(BUNDLED_LOG), "--at", "10"], "--at", "--screenshot or the start of --movie"),
    (["replay", str(BUNDLED_LOG), "--screenshot", "{tmp}/x.png", "--at", "-1"], "--at", "≥ 0"),
    (["replay", str(BUNDLED_LOG), "--speed", "0"], "--speed", "> 0"),
    (["replay", str(BUNDLED_LOG), "--size", "10x10", "--screenshot", "{tmp}/x.png"], "--size", "at least 64"),
    (["live", *PORT, "--screenshot", "{tmp}/x.png"], "--screenshot", "needs --duration"),
    (["live", *LIVE[1:], "--no-record", "--screenshot", "{tmp}/x.png", "--duration", "0"], "--duration",
     "positive"),
    (["convert", str(BUNDLED_LOG), "-o", str(BUNDLED_LOG)], "-o", "is an input of this command"),
    (["replay", str(BUNDLED_LOG), "--port", "=ttyUSB0", "--screenshot", "{tmp}/x.png"], "--port",
     "SENSOR=PORT"),
    (["record", *PORT, "-o", "{tmp}/r.mcap", "--duration", "-1"], "--duration", "positive"),
    (["live", *LIVE[1:-2], "--no-record", "--screenshot", "{tmp}/x.png", "--duration", "nan"], "--duration",
     "positive"),
], ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_a_bad_option_combination_is_refused_before_any_work(capsys, tmp_path, argv, option, says):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    _one_line_error(capsys, argv, option, says)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv", [["replay", str(BUNDLED_LOG), "--speed", "4"], [*LIVE[:-2], "--no-record"]],
                         ids=["replay", "live"])
def test_no_display_is_one_line_that_says_what_to_do(argv):
    """The README's own ``imurig replay LOG --speed 4`` on a machine with no display (a real process)."""
    env_display = os.environ.pop("DISPLAY", None)
    try:
        proc = run_cli(*argv, check=False, timeout=60)
    finally:
        if env_display is not None:
            os.environ["DISPLAY"] = env_display
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1, proc.stderr
    assert "no display" in lines[0] and "--screenshot" in lines[0] and "xvfb-run" in lines[0]
    assert "Traceback" not in proc.stderr


def test_a_real_process_prints_the_same_line(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    proc = run_cli("check", str(BUNDLED_LOG), "-r", str(TRIAL07), "-o", str(tmp_path / "notes.txt"), check=False)
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "-o" in proc.stderr and "a folder is wanted" in proc.stderr


def test_point_colours_with_a_parallel_path_draw(cli, tmp_path):
    # one traced point coloured by point: its legend entry takes the one colour the point has (was an IndexError)
    png = tmp_path / "p.png"
    cli("replay", str(BUNDLED_LOG), "--colour", "point", "--path", "parallel", "--size", "320x240", "--at", "20",
        "--trail-s", "4", "--screenshot", str(png))
    assert png.stat().st_size > 1000


@pytest.mark.parametrize("command", [LIVE, ("record", *PORT, "--duration", "1")], ids=["live", "record"])
def test_an_existing_recording_is_kept_unless_overwrite_is_given(capsys, tmp_path, command):
    old = tmp_path / "old.mcap"
    old.write_bytes(b"an earlier session")
    _one_line_error(capsys, [*command, "-o", str(old)], "-o", "exists")
    assert old.read_bytes() == b"an earlier session"


@pytest.mark.parametrize("argv, module, says", [
    (["replay", str(BUNDLED_LOG), "--movie", "{tmp}/m.mp4"], "imageio", 'pip install "imurig[movie]"'),
    (["check", str(BUNDLED_LOG), "-r", str(TRIAL07), "-o", "{tmp}/out"], "matplotlib",
     'pip install "imurig[report]"'),
], ids=["replay --movie", "check"])
def test_a_missing_extra_is_said_before_any_work(capsys, monkeypatch, tmp_path, argv, module, says):
    monkeypatch.setitem(sys.modules, module, None)          # as if it were not installed
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    _one_line_error(capsys, argv, module, says)
    assert not [p for p in tmp_path.rglob("*") if p.is_file()]
