"""``imurig bench`` finds the bundled recordings from any folder: the checkout the installed package was built from
(pip's ``direct_url.json``), ``--data CHECKOUT``, or says in one line what it needs before measuring anything.
Before, every part that reads ``replay_logs/`` failed unless the command ran in the repository folder or from an
editable install's source tree."""
from __future__ import annotations

import pytest

from conftest import BUNDLED_LOG, ROOT
from imurig.cli import main
from imurig.cli.bench import _data

LOG = "replay_logs/broad07_xsens.mcap"


@pytest.fixture
def elsewhere(tmp_path, monkeypatch):
    """Run from a folder without the data, with the package as a regular install sees itself (no source tree)."""
    site = tmp_path / "site-packages" / "imurig"
    site.mkdir(parents=True)
    monkeypatch.setattr(_data, "SOURCE_TREE", site)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_data_is_found_from_the_checkout_the_package_was_installed_from(elsewhere):
    if _data.installed_from() is None:
        pytest.fail("this imurig was not installed by pip from a folder (no direct_url.json): install it with "
                    "pip install -e . or pip install . from the checkout")
    assert _data.installed_from().resolve() == ROOT.resolve()
    assert _data.bundled_file(LOG).resolve() == BUNDLED_LOG.resolve()


def test_without_the_data_bench_says_what_it_needs_in_one_line(elsewhere, monkeypatch, capsys):
    monkeypatch.setattr(_data, "installed_from", lambda: None)     # a wheel installed from an index
    assert main(["bench", "--quick", "--only", "recording"]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("imurig bench: error: replay_logs/broad07_xsens.mcap"), lines
    assert "--data CHECKOUT" in lines[0] and str(elsewhere) in lines[0]


def test_data_names_the_checkout(elsewhere, monkeypatch, capsys):
    monkeypatch.setattr(_data, "installed_from", lambda: None)
    monkeypatch.setattr(_data, "data_root", None)
    assert main(["bench", "--quick", "--only", "recording", "--data", str(elsewhere / "nowhere")]) == 1
    assert "nowhere/replay_logs" in capsys.readouterr().err
    monkeypatch.setattr(_data, "data_root", ROOT)
    assert _data.bundled_file(LOG).resolve() == BUNDLED_LOG.resolve()
