"""The wheel's contents and the version (issue 29.2, 29.3): every package listed in pyproject.toml,
the bundled scenarios found by name, `magbench --version` the installed distribution's."""

import importlib.metadata
import re
import tomllib
from pathlib import Path

import pytest
import yaml

import magbench
from magbench.bench import locations
from magbench.bench.testing import ROOT
from magbench.cli import main


def test_every_package_is_listed_for_the_wheel():
    """pyproject lists the packages (magbench.scenarios lives outside magbench/, so find cannot
    be used): a new subpackage left out would be missing from the wheel."""
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "magbench").rglob("__init__.py")
             if "__pycache__" not in p.parts}
    assert set(tool["packages"]) == found | {"magbench.scenarios"}
    assert tool["package-dir"] == {"magbench.scenarios": "scenarios"}
    assert (ROOT / "scenarios" / "__init__.py").is_file()


def test_bundled_scenarios_are_the_checkouts_files():
    assert locations.SCENARIOS == ROOT / "scenarios" and locations.SUITE.is_file()
    names = locations.bundled()
    assert "dipole" in names and "suite" not in names
    assert names == sorted(p.stem for p in (ROOT / "scenarios").glob("*.yaml") if p.stem != "suite")
    assert Path(locations.scenario_path("dipole")) == ROOT / "scenarios" / "dipole.yaml"
    assert Path(locations.scenario_path("suite")) == locations.SUITE
    for as_given in ("scenarios/dipole.yaml", "no-such.yaml", str(ROOT / "scenarios" / "dipole.yaml")):
        assert locations.scenario_path(as_given) == as_given


def test_run_a_bundled_scenario_by_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no scenarios/ folder here: the name alone finds the file
    assert main(["run", "geomagnetic", "--seeds", "1", "--estimators", "vmf", "--out", "out", "--quiet",
                 "--jobs", "1"]) == 0
    assert (tmp_path / "out" / "geomagnetic" / "trials.csv").is_file()
    capsys.readouterr()
    assert main(["run", "no-such-scenario"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("magbench: error: scenario 'no-such-scenario': no such file"), err
    assert all(f" {name}," in err[0] or f" {name};" in err[0] for name in locations.bundled()), err


def test_version_flag_shows_the_installed_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"magbench {magbench.__version__}"
    try:
        installed = importlib.metadata.version("magbench")
    except importlib.metadata.PackageNotFoundError:
        installed = "0+unknown"
    assert magbench.__version__ == installed
    # PEP 440: release, optional .devN (commits since the last tag), optional +local (commit, date)
    assert re.fullmatch(r"\d+(\.\d+)*(\.dev\d+)?(\+[A-Za-z0-9.]+)?", magbench.__version__), magbench.__version__


def test_licence_citation_and_changelog():
    assert "MIT License" in (ROOT / "LICENSE").read_text() and "magbench developers" in (ROOT / "LICENSE").read_text()
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["license"] == "MIT"
    paper = cff["references"][0]
    assert paper["doi"] == "10.19651/j.cnki.emt.2106251" and [a["family-names"] for a in paper["authors"]] == [
        "Liu", "Zhang", "Zheng"]
    assert "## [Unreleased]" in (ROOT / "CHANGELOG.md").read_text()
