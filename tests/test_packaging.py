"""The package's shape: one import namespace, and imports that run one way (bytes -> samples -> orientations ->
poses -> pictures, the command line at the edge)."""
from __future__ import annotations

import ast
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT

# The rooms of the library, bottom to top, and what each may import of imurig besides itself. ``core`` is the shared
# floor (``imurig.errors``, ``imurig.quat``, the version); posing is the flat ``rig/*.py`` (model, joints, paths,
# stream, calibrate, export); the check and the standard channels sit beside each other above it; viz draws pose
# frames and never sees a driver.
ALLOWED = {
    "core": set(),
    "drivers": {"core"},
    "rig.estimate": {"core", "drivers"},
    "rig": {"core", "drivers", "rig.estimate"},
    "rig.check": {"core", "drivers", "rig.estimate", "rig"},
    "rig.channels": {"core", "drivers", "rig.estimate", "rig"},
    "rig.calibration": {"core", "drivers", "rig.estimate", "rig"},
    "viz": {"core", "rig.estimate", "rig"},
}
ROOM_DIRS = {"core": "core", "drivers": "drivers", "rig.estimate": "rig/estimate", "rig": "rig",
             "rig.check": "rig/check", "rig.channels": "rig/channels",
             "rig.calibration": "rig/calibration", "viz": "viz"}
CORE_MODULES = {"errors", "quat", "__version__"}
LIBRARY_DIRS = ("drivers", "rig", "viz", "core")


def _room(module: str) -> str | None:
    """The room of an imurig module path (``imurig.rig.check.align`` -> ``rig.check``; ``imurig.quat`` -> ``core``)."""
    parts = module.split(".")
    if parts[0] != "imurig":
        return None
    if len(parts) == 1 or parts[1] in CORE_MODULES:
        return "core"
    if parts[1] == "rig" and len(parts) > 2 and f"rig.{parts[2]}" in ALLOWED:
        return f"rig.{parts[2]}"
    return parts[1]


def _imports(path: Path) -> list[str]:
    """Every absolute module path a file imports (``from imurig.rig import model`` -> ``imurig.rig.model``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out += [f"{node.module}.{a.name}" for a in node.names]
    return out


def _file_room(path: Path) -> str:
    rel = path.relative_to(ROOT).parent.as_posix()
    return next(room for room, d in sorted(ROOM_DIRS.items(), key=lambda kv: -len(kv[1])) if rel.startswith(d))


def test_every_room_has_a_directory_and_a_docstring_saying_its_job():
    for room, d in ROOM_DIRS.items():
        init = ROOT / d / "__init__.py"
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8")))
        assert doc and len(doc) > 40, f"{init.relative_to(ROOT)}: one or two lines saying what {room} does"


@pytest.mark.parametrize("room", sorted(ALLOWED))
def test_library_imports_run_one_way(room):
    wrong = {}
    for path in sorted((ROOT / ROOM_DIRS[room]).rglob("*.py")):
        if _file_room(path) != room:
            continue
        bad = set()
        for module in _imports(path):
            top = module.split(".")[0]
            if top in LIBRARY_DIRS or top == "cli":
                bad.add(f"bare {module}")          # an import outside the namespace
            target = _room(module)
            if target is not None and target != room and target not in ALLOWED[room]:
                bad.add(module)
        if bad:
            wrong[str(path.relative_to(ROOT))] = sorted(bad)
    assert not wrong, f"imports against the flow (allowed for {room}: {sorted(ALLOWED[room])}): {wrong}"


def test_command_line_imports_only_the_namespace():
    wrong = {str(p.relative_to(ROOT)): sorted(m for m in _imports(p) if m.split(".")[0] in LIBRARY_DIRS + ("cli",))
             for p in sorted((ROOT / "cli").rglob("*.py"))}
    assert not {k: v for k, v in wrong.items() if v}


def test_commands_are_thin():
    """A command parses, calls the library and prints: no numpy or scipy, and no command imports another."""
    commands = sorted((ROOT / "cli" / "commands").glob("*.py"))
    names = {p.stem for p in commands}
    wrong = {}
    for path in commands:
        bad = sorted(m for m in _imports(path)
                     if m.split(".")[0] in ("numpy", "scipy")
                     or (m.startswith("imurig.cli.commands.") and m.split(".")[3] in names
                         and m.split(".")[3] != path.stem and not m.split(".")[3].startswith("_")))
        if bad:
            wrong[str(path.relative_to(ROOT))] = bad
    assert not wrong, f"computation or another command inside a command: {wrong}"


def test_sessions_run_below_the_commands():
    """The sessions (sources -> rig stream -> view or recording) are what commands call: they import no command,
    nor a command's helper module."""
    wrong = {str(p.relative_to(ROOT)): sorted(m for m in _imports(p) if m.startswith("imurig.cli.commands"))
             for p in sorted((ROOT / "cli" / "sessions").glob("*.py"))}
    assert not {k: v for k, v in wrong.items() if v}


def test_rotation_matrix_to_quaternion_is_written_once():
    hits = [f"{p.relative_to(ROOT)}:{n.name}" for d in LIBRARY_DIRS + ("cli",) for p in sorted((ROOT / d).rglob("*.py"))
            for n in ast.walk(ast.parse(p.read_text(encoding="utf-8")))
            if isinstance(n, ast.FunctionDef) and "matrix" in n.name and "quat" in n.name or
            isinstance(n, ast.FunctionDef) and n.name.endswith("from_matrix")]
    assert len(hits) == 1, hits


@pytest.mark.slow
def test_wheel_puts_only_imurig_at_the_top_of_site_packages(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                    str(tmp_path), str(ROOT)], check=True, capture_output=True, timeout=300)
    wheel = next(tmp_path.glob("imurig-*.whl"))
    tops = {name.split("/", 1)[0] for name in zipfile.ZipFile(wheel).namelist()}
    assert tops == {"imurig", next(t for t in tops if t.endswith(".dist-info"))}, tops
    names = set(zipfile.ZipFile(wheel).namelist())
    for module in ("imurig/drivers/xsens.py", "imurig/quat.py", "imurig/viz/view.py", "imurig/cli/__init__.py",
                   "imurig/errors.py"):
        assert module in names
    # every package of the checkout is in the wheel (a sub-package left out of pyproject's list installs nowhere)
    dirs = {"core": "imurig", "drivers": "imurig/drivers", "rig": "imurig/rig", "viz": "imurig/viz", "cli": "imurig/cli"}
    for src, dest in dirs.items():
        for init in (ROOT / src).rglob("__init__.py"):
            inside = init.relative_to(ROOT / src).as_posix()
            assert f"{dest}/{inside}" in names, f"{init.parent} is not installed: add it to pyproject's packages"


def test_no_checkout_folder_shadows_the_installed_package():
    # `python -m imurig.cli` (and pytest) run from the checkout put it first on sys.path: a folder named imurig there
    # would be found instead of the installed package, without its subpackages (CI's bench failed on exactly this).
    assert not (ROOT / "imurig").exists(), "the shared core is in core/ (installs as imurig); see pyproject.toml"
    proc = subprocess.run([sys.executable, "-m", "imurig.cli", "--version"], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip(), proc.stderr
