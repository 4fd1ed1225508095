"""Rig files (and the rig a recording carries) that used to give tracebacks, hangs or gigabytes: each is refused in
one line naming the file, and the limits are the ones docs/rig.md states. Built from the bundled rigs and the
bundled recording, damaged in tmp_path."""
from __future__ import annotations

import time

import numpy as np
import pytest

from conftest import REPLAY_LOGS, run_cli

from imurig.errors import InputError
from imurig.rig import model
from imurig.rig.model import load_rig

ARM = REPLAY_LOGS / "arm_pair.toml"
FULL_BODY = REPLAY_LOGS / "full_body.toml"


def _one_line(proc) -> str:
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0]


def test_bundled_rigs_are_within_the_limits():
    for path in (ARM, FULL_BODY):
        rig = load_rig(path)
        assert len(rig.bodies) <= model.MAX_BODIES
        assert path.stat().st_size < model.MAX_RIG_BYTES / 50   # the limits leave a real rig ample room


def test_a_rig_file_that_is_not_utf8(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(ARM.read_bytes().replace(b"# ", "# Gelenk \u00e4 ".encode("latin-1"), 1))
    with pytest.raises(InputError, match=r"latin1.toml: not a text \(UTF-8\) rig file \(byte \d+"):
        load_rig(bad)


def test_deeply_nested_arrays_in_a_rig_file(tmp_path):
    bad = tmp_path / "nested.toml"
    bad.write_text(ARM.read_text() + "\ndescription = " + "[" * 50_000 + "]" * 50_000 + "\n")
    with pytest.raises(InputError, match="nested.toml: arrays or tables nested too deeply"):
        load_rig(bad)


def test_deeply_nested_rig_in_a_recording_is_one_line(tmp_path):
    """A recording whose metadata carries the rig text: ``convert`` reads it (RecursionError before)."""
    from _recording_helpers import bundled_chunks, write_with_sizes

    rec = tmp_path / "rig_rec.mcap"
    text = ARM.read_text() + "\ndescription = " + "[" * 50_000 + "]" * 50_000 + "\n"
    write_with_sizes(rec, bundled_chunks()[:20], metadata={"protocol": "xsens", "port": "ttyUSB0", "rig": text,
                                                          "rig_path": "arm_pair.toml"})
    # convert copies the raw channels of a recording whose rig does not validate, and says why (its rule)
    proc = run_cli("convert", str(rec), "-o", str(tmp_path / "out.mcap"), check=False)
    assert "Traceback" not in proc.stderr
    line = next(x for x in proc.stderr.splitlines() if "without standard channels" in x)
    assert "rig_rec.mcap (metadata rig" in line and "nested too deeply" in line and "--rig" in line


@pytest.mark.parametrize("key, value", [("lever_arm_m", "[1e300, 0.0, 0.0]"),
                                        ("points", "{ tip = [0.0, 1e300, 0.0] }")])
def test_lever_arms_and_points_of_1e300(tmp_path, key, value):
    text = ('[[body]]\nname = "a"\nsensor = "imu0"\n'
            f'{key} = {value}\n')
    path = tmp_path / "huge.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=rf"huge.toml:4: .*within ±1000 m"):
        load_rig(path)


def test_lever_arm_of_1e300_in_replay_is_one_line(tmp_path):
    """``replay --screenshot`` with such a rig raised ValueError from the picture before."""
    rig = tmp_path / "pointer.toml"
    rig.write_text('[[body]]\nname = "a"\nsensor = "imu"\nlever_arm_m = [1e300, 0, 0]\npoints = { tip = [1, 0, 0] }\n')
    line = _one_line(run_cli("replay", str(REPLAY_LOGS / "broad07_xsens.mcap"), "--rig", str(rig),
                             "--screenshot", str(tmp_path / "s.png"), check=False))
    assert "pointer.toml:4" in line and "lever_arm_m" in line


def test_many_points_on_one_body_are_refused_quickly(tmp_path):
    """400k points on one body took 17 GB before; a file of that size is refused by its size, and a rig within
    the size by its point count."""
    big = tmp_path / "points.toml"
    big.write_text('[[body]]\nname = "a"\nsensor = "imu"\npoints = { '
                   + ", ".join(f"p{i} = [0.1, 0.0, 0.0]" for i in range(400_000)) + " }\n")
    with pytest.raises(InputError, match=r"points.toml: rig file of \d+ bytes; a rig file is at most 1000000"):
        load_rig(big)
    many = tmp_path / "many.toml"
    many.write_text('[[body]]\nname = "a"\nsensor = "imu"\npoints = { '
                    + ", ".join(f"p{i} = [0.1, 0, 0]" for i in range(model.MAX_POINTS + 1)) + " }\n")
    with pytest.raises(InputError, match=rf"many.toml:4: body 'a': {model.MAX_POINTS + 1} points.*at most "
                                         rf"{model.MAX_POINTS}"):
        load_rig(many)


def _chain(n: int) -> str:
    return "\n".join(['[[body]]\nname = "b0"\nsensor = "s0"\n']
                     + [f'[[body]]\nname = "b{i}"\nparent = "b{i - 1}"\n' for i in range(1, n)])


def test_a_long_chain_is_refused_and_ordering_is_linear(tmp_path, monkeypatch):
    """A 131k-body chain hung; the limit refuses it at once, and the ordering is linear below the limit."""
    chain = tmp_path / "chain.toml"
    chain.write_text(_chain(257))
    with pytest.raises(InputError, match=r"chain.toml:1: 257 bodies; a rig has at most 256"):
        load_rig(chain)
    # the ordering itself: 8,000 bodies listed children first took 3.4 s (quadratic); now a fraction of that
    monkeypatch.setattr(model, "MAX_BODIES", 10**6, raising=False)
    text = "\n".join(reversed(_chain(8000).split("\n\n")))   # every child before its parent: the worst order
    import tomllib
    data = tomllib.loads(text)
    t0 = time.process_time()
    rig = model.rig_from_dict(data, text, "chain")
    took = time.process_time() - t0
    assert [b.name for b in rig.bodies] == [f"b{i}" for i in range(8000)]
    assert took < 2.0, took


def test_order_is_level_by_level_in_file_order(tmp_path):
    text = ('[[body]]\nname = "c"\nparent = "a"\nsensor = "s2"\n'
            '[[body]]\nname = "a"\nsensor = "s0"\n'
            '[[body]]\nname = "d"\nparent = "c"\n'
            '[[body]]\nname = "b"\nsensor = "s1"\n'
            '[[body]]\nname = "e"\nparent = "b"\n')
    path = tmp_path / "tree.toml"
    path.write_text(text)
    assert [b.name for b in load_rig(path).bodies] == ["a", "b", "c", "e", "d"]
    path.write_text(text.replace('name = "a"\nsensor = "s0"', 'name = "a"\nparent = "d"\nsensor = "s0"'))
    with pytest.raises(InputError, match="the parents form a cycle"):
        load_rig(path)


def test_a_recording_whose_rig_has_4000_bodies(tmp_path):
    """``convert`` of it took 7 GB before: refused in one line."""
    from _recording_helpers import bundled_chunks, write_with_sizes

    rec = tmp_path / "big_rig.mcap"
    text = _chain(4000).replace('sensor = "s0"', 'sensor = "ttyUSB0"')
    write_with_sizes(rec, bundled_chunks()[:20], metadata={"protocol": "xsens", "port": "ttyUSB0", "rig": text,
                                                          "rig_path": "big.toml"})
    proc = run_cli("convert", str(rec), "-o", str(tmp_path / "out.mcap"), check=False, timeout=120)
    assert "Traceback" not in proc.stderr
    line = next(x for x in proc.stderr.splitlines() if "without standard channels" in x)
    assert "4000 bodies; a rig has at most" in line


def test_a_non_string_top_level_name(tmp_path):
    bad = tmp_path / "named.toml"
    bad.write_text("name = 42\n" + ARM.read_text().replace('name = "arm"\n', "", 1))
    with pytest.raises(InputError, match=r"named.toml:1: top-level key 'name' must be a string.*got 42"):
        load_rig(bad)


def test_a_hinge_axis_of_1e300(tmp_path):
    path = tmp_path / "hinge.toml"
    path.write_text(ARM.read_text().replace('parent = "upper_arm"\n',
                                            'parent = "upper_arm"\nhinge = true\nhinge_axis = [1e300, 1e300, 0]\n', 1))
    with pytest.raises(InputError, match=r"hinge.toml:\d+: body 'forearm': key 'hinge_axis' must be 3 numbers"):
        load_rig(path)
