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

LIBRARY = ("drivers", "rig", "viz")
# what each part of the library may import of imurig (besides itself and the shared imurig.errors / version)
ALLOWED = {"drivers": set(), "rig": {"drivers"}, "viz": {"rig"}}


def _imurig_imports(path: Path) -> set[str]:
    """The imurig subpackages a module imports (``imurig.rig.quat`` -> ``rig``; ``imurig.errors`` -> ``errors``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names if node.module == "imurig"]
        for name in names:
            parts = name.split(".")
            if parts[0] in LIBRARY or parts[0] == "cli":
                out.add(f"bare {parts[0]}")          # an import outside the namespace
            elif parts[0] == "imurig" and len(parts) > 1:
                out.add(parts[1])
    return out


@pytest.mark.parametrize("part", LIBRARY)
def test_library_imports_run_one_way(part):
    wrong = {}
    for path in sorted((ROOT / part).rglob("*.py")):
        bad = {m for m in _imurig_imports(path) if m not in ALLOWED[part] | {part, "errors", "__version__"}}
        if bad:
            wrong[str(path.relative_to(ROOT))] = sorted(bad)
    assert not wrong, f"imports against the flow (allowed for {part}: {sorted(ALLOWED[part])}): {wrong}"


def test_command_line_imports_only_the_namespace():
    wrong = {str(p.relative_to(ROOT)): sorted(m for m in _imurig_imports(p) if m.startswith("bare "))
             for p in sorted((ROOT / "cli").rglob("*.py"))}
    assert not {k: v for k, v in wrong.items() if v}


@pytest.mark.slow
def test_wheel_puts_only_imurig_at_the_top_of_site_packages(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                    str(tmp_path), str(ROOT)], check=True, capture_output=True, timeout=300)
    wheel = next(tmp_path.glob("imurig-*.whl"))
    tops = {name.split("/", 1)[0] for name in zipfile.ZipFile(wheel).namelist()}
    assert tops == {"imurig", next(t for t in tops if t.endswith(".dist-info"))}, tops
    names = set(zipfile.ZipFile(wheel).namelist())
    for module in ("imurig/drivers/xsens.py", "imurig/rig/quat.py", "imurig/viz/view.py", "imurig/cli/__init__.py",
                   "imurig/errors.py"):
        assert module in names


def test_no_checkout_folder_shadows_the_installed_package():
    # `python -m imurig.cli` (and pytest) run from the checkout put it first on sys.path: a folder named imurig there
    # would be found instead of the installed package, without its subpackages (CI's bench failed on exactly this).
    assert not (ROOT / "imurig").exists(), "the shared core is in core/ (installs as imurig); see pyproject.toml"
    proc = subprocess.run([sys.executable, "-m", "imurig.cli", "--version"], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip(), proc.stderr
