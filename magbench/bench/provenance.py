"""Provenance of a run: what made a result folder, so that two folders can be told apart.

run.json beside trials.csv holds magbench's version and git commit (and whether the work tree
was dirty), the Python and library versions, the BLAS libraries and their thread counts
(threadpoolctl), the CPU, the command line, the seeds, the scenario's digest, and the start
and end times (UTC). tables.md cites the stable part in one line (versions), not the times.
"""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import os
import platform
import subprocess
import sys
from pathlib import Path

from .. import __version__

PACKAGES = ("numpy", "scipy", "casadi", "pandas", "magpylib", "matplotlib")


def _git(root: Path) -> dict:
    """{'commit': sha or None, 'dirty': bool or None} of the checkout magbench runs from."""
    try:
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10, check=True).stdout
        return {"commit": sha, "dirty": bool(status.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}  # an installed wheel, or no git on the machine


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


def collect(*, seeds: list[int], digest: str, started: str, resumed: int = 0,
            argv: list[str] | None = None) -> dict:
    """The run.json document (finished now); resumed: trials taken from the journal, not run now."""
    root = Path(__file__).resolve().parents[2]
    return {
        "format": "magbench-run-1",
        "magbench": {"version": __version__, **_git(root)},
        "python": platform.python_version(),
        "packages": {name: _version(name) for name in PACKAGES},
        "blas": _blas(),
        "machine": {"cpu": _cpu(), "cores": os.cpu_count(), "platform": platform.platform()},
        "command": list(sys.argv if argv is None else argv),
        "seeds": list(seeds),
        "resumed_trials": int(resumed),
        "scenario_digest": digest,
        "started_utc": started,
        "finished_utc": now(),
    }

