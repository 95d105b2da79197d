"""Provenance of a run: what made a result folder, so that two folders can be told apart.

run.json beside trials.csv holds magbench's version, the hash of its source (`source_hash`) and
git commit (and whether the source was dirty: changed against the commit, the results/ folder and
the run's output folder aside), the Python and library versions, the BLAS libraries and their thread counts
(threadpoolctl), the CPU, the command line, the seeds, the scenario's digest, and the start
and end times (UTC). tables.md cites the stable part in one line (versions), not the times.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import importlib.metadata
import os
import platform
import subprocess
import sys
from pathlib import Path

from .. import __version__
from ..models import kernels
from .locations import checkout

PACKAGES = ("numpy", "scipy", "casadi", "pandas", "magpylib", "matplotlib")
PACKAGE = Path(__file__).resolve().parents[1]  # the magbench package folder
SOURCE_GLOBS = ("**/*.py", "**/*.c", "report/templates/*")


def source_files(package: Path | None = None) -> list[Path]:
    """The files whose content is magbench's behaviour (package: default the magbench folder
    running): every .py module, the compiled kernels' C sources and the HTML templates (the
    bundled scenarios are keyed by their own digest, not here)."""
    package = PACKAGE if package is None else package
    files = {p for g in SOURCE_GLOBS for p in package.glob(g)
             if p.is_file() and "__pycache__" not in p.parts and p.relative_to(package).parts[0] != "scenarios"}
    return sorted(files)


def source_hash(package: Path | None = None) -> str:
    """SHA-256 (first 16 hex digits) over the source files' paths and contents: two runs with the
    same hash ran the same magbench code, whatever commit or version string they report."""
    package = PACKAGE if package is None else package
    h = hashlib.sha256()
    for p in source_files(package):
        h.update(p.relative_to(package).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _inside(path: Path, root: Path) -> str | None:
    """path relative to root (posix), or None when it lies outside."""
    try:
        return Path(path).resolve().relative_to(root).as_posix()
    except ValueError:
        return None


def _git(root: Path | None, out: Path | None = None) -> dict:
    """{'commit': sha or None, 'dirty': bool or None} of the checkout magbench runs from. Dirty:
    a tracked file changed (staged or not) or an untracked file in magbench/; results/ and the
    run's output folder do not count (regenerating results rewrites tracked files there)."""
    if root is None:
        return {"commit": None, "dirty": None}  # an installed wheel
    ignore = ["results", *([rel] if out is not None and (rel := _inside(out, root)) not in (None, ".") else [])]
    try:
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "-z", "--untracked-files=all",
                                 "--", ".", *(f":(exclude){p}" for p in ignore)],
                                capture_output=True, text=True, timeout=10, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}  # no git on the machine, or not a git work tree
    # -z: entries 'XY path' separated by NUL; a rename's or copy's origin path follows as its own entry
    tokens, changed = iter(status.split("\0")), []
    for entry in tokens:
        if len(entry) > 3:
            changed.append(entry)
            if entry[0] in "RC":
                next(tokens, None)
    dirty = any(not e.startswith("??") or e[3:].startswith("magbench/") for e in changed)
    return {"commit": sha, "dirty": dirty}


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _blas() -> list[dict]:
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return []
    keep = ("user_api", "internal_api", "version", "num_threads", "architecture", "filepath")
    return [{k: lib.get(k) for k in keep} for lib in threadpool_info()]


def _version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def packages() -> dict:
    """The versions of the libraries whose numbers a result depends on (None: not installed)."""
    return {name: _version(name) for name in PACKAGES}


def collect(*, seeds: list[int], digest: str, started: str, resumed: int = 0,
            argv: list[str] | None = None, out: Path | None = None) -> dict:
    """The run.json document (finished now); resumed: trials taken from the journal, not run now;
    out: the run's output folder (its files do not make the source dirty)."""
    return {
        "format": "magbench-run-1",
        "magbench": {"version": __version__, "source_hash": source_hash(), **_git(checkout(), out)},
        "python": platform.python_version(),
        "packages": packages(),
        "blas": _blas(),
        "kernels": {name: kernels.status(name) for name in kernels.SIGNATURES},  # compiled ('c') or numpy
        "machine": {"cpu": _cpu(), "cores": os.cpu_count(), "platform": platform.platform()},
        "command": list(sys.argv if argv is None else argv),
        "seeds": list(seeds),
        "resumed_trials": int(resumed),
        "scenario_digest": digest,
        "started_utc": started,
        "finished_utc": now(),
    }

