"""Provenance a cache can trust (issue 25.6): the source hash keys compare's reuse of built-in rows
(an edited source recomputes them; the user cache serves them the second time), and `dirty` says
whether the source differs from the commit, whatever results/ and the output folder hold."""

import json
import shutil
import subprocess

import pandas as pd
import yaml

from magbench.bench import compare, provenance
from magbench.bench.testing import ROOT, SCENARIOS, with_changes

PLUGIN = "examples.my_estimator:RobustVMF"


def _line(text: str, scenario: str) -> str:
    return next(x for x in text.splitlines() if x.startswith(f"- {scenario}:"))


def test_cached_builtins_are_reused_until_an_estimator_source_changes(tmp_path, monkeypatch):
    scn = tmp_path / "geomagnetic.yaml"  # two built-ins: quick
    scn.write_text(yaml.safe_dump(with_changes(SCENARIOS / "geomagnetic.yaml", estimators=["vmf", "ti-newton"])))
    suite = tmp_path / "suite.yaml"
    suite.write_text(yaml.safe_dump({"suite": [{"file": str(scn), "seeds": 3}]}))

    def run(name):
        path = compare.compare(PLUGIN, suite_path=suite, seeds=3, out=tmp_path / name, results=tmp_path / "none",
                               cache=tmp_path / "cache", jobs=1, log=lambda line: None)
        trials = pd.read_csv(path.parent / "geomagnetic" / "trials.csv")
        return _line(path.read_text(), "geomagnetic"), trials[trials.estimator != PLUGIN]

    first, rows = run("first")
    stored = tmp_path / "cache" / "compare" / "geomagnetic"
    assert first.startswith("- geomagnetic: recomputed: ") and f"stored in {stored}" in first, first
    doc = json.loads((stored / "run.json").read_text())
    assert doc["magbench"]["source_hash"] == provenance.source_hash() and doc["seeds"] == [1, 2, 3]
    assert set(pd.read_csv(stored / "trials.csv").estimator) == {"vmf", "ti-newton"}  # not the plug-in's

    second, again = run("second")
    assert second.startswith(f"- geomagnetic: reused {stored} (digest "), second
    pd.testing.assert_frame_equal(again.reset_index(drop=True), rows.reset_index(drop=True))

    # The same package with one estimator's source edited (a comment: content is hashed, not meaning).
    copy = tmp_path / "magbench"
    shutil.copytree(provenance.PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    with open(copy / "estimators" / "ti_newton.py", "a") as f:
        f.write("# edited\n")
    edited = provenance.source_hash(copy)
    assert edited != provenance.source_hash()
    monkeypatch.setattr(provenance, "PACKAGE", copy)
    third, _ = run("third")
    assert third.startswith("- geomagnetic: recomputed: ") and f"this is {edited}" in third, third
    assert json.loads((stored / "run.json").read_text())["magbench"]["source_hash"] == edited


def test_source_hash_covers_modules_kernels_and_templates_only(tmp_path):
    files = {p.relative_to(provenance.PACKAGE).as_posix() for p in provenance.source_files()}
    assert {"cli.py", "estimators/vmf.py", "models/full_model.c", "report/templates/index.html.j2"} <= files
    assert not [f for f in files if "__pycache__" in f or f.startswith("scenarios/")]
    copy = tmp_path / "magbench"
    shutil.copytree(provenance.PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = provenance.source_hash(copy)
    (copy / "notes.txt").write_text("not source")
    assert provenance.source_hash(copy) == before
    (copy / "report" / "templates" / "index.html.j2").write_text("changed")
    changed = provenance.source_hash(copy)
    assert changed != before
    (copy / "models" / "full_model.c").write_text("/* changed */")
    assert provenance.source_hash(copy) != changed


def _git(root, *args):
    subprocess.run(["git", "-C", str(root), "-c", "user.name=t", "-c", "user.email=t@example.org", *args],
                   check=True, capture_output=True)


def test_dirty_ignores_results_and_the_output_folder_but_not_the_source(tmp_path):
    root = tmp_path / "repo"
    for rel in ("magbench/a.py", "scenarios/s.yaml", "results/dipole/run.json", "out/dipole/trials.csv", "README.md"):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text("v1\n")
    _git(root, "init", "-q")
    _git(root, "add", ".")
    _git(root, "commit", "-q", "-m", "init")
    assert provenance._git(root)["dirty"] is False
    # Regenerated results and a run's output folder (tracked or new files) leave the source clean.
    (root / "results" / "dipole" / "run.json").write_text("v2\n")
    (root / "results" / "new" / "trials.csv").parent.mkdir(parents=True)
    (root / "results" / "new" / "trials.csv").write_text("new\n")
    (root / "out" / "dipole" / "trials.csv").write_text("v2\n")
    assert provenance._git(root, out=root / "out" / "dipole")["dirty"] is False
    assert provenance._git(root)["dirty"] is True  # out/ is only ignored as the run's output folder
    (root / "notes.txt").write_text("scratch\n")  # untracked outside magbench/: not the source
    assert provenance._git(root, out=root / "out")["dirty"] is False
    for change in (lambda: (root / "magbench" / "b.py").write_text("new module\n"),  # untracked, in magbench/
                   lambda: (root / "scenarios" / "s.yaml").write_text("v2\n"),
                   lambda: _git(root, "rm", "-q", "--cached", "README.md")):  # staged
        _git(root, "stash", "-q", "--include-untracked")
        _git(root, "stash", "drop", "-q")
        assert provenance._git(root)["dirty"] is False
        change()
        assert provenance._git(root, out=root / "out")["dirty"] is True
    assert provenance._git(tmp_path / "not-a-repo") == {"commit": None, "dirty": None}
    assert provenance._git(None) == {"commit": None, "dirty": None}


def test_every_committed_run_was_made_from_a_clean_tree_with_a_source_hash():
    runs = sorted((ROOT / "results").glob("*/run.json"))
    assert runs
    bad = [f"{p.parent.name}: dirty {doc['magbench'].get('dirty')}, source_hash {doc['magbench'].get('source_hash')}"
           for p in runs if (doc := json.loads(p.read_text()))
           and not (doc["magbench"].get("dirty") is False and doc["magbench"].get("source_hash"))]
    assert not bad, bad
