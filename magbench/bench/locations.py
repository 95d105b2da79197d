"""Where magbench finds its bundled scenarios, a checkout's committed results, and its cache.

- A checkout is the source tree magbench runs from: the folder above the package, when it holds
  the pyproject.toml that declares magbench. An installed wheel has none.
- The bundled scenarios and the standard suite are the package data of `magbench.scenarios`
  (pyproject.toml maps the repository's top-level scenarios/ folder to it), read with
  importlib.resources. Run from a checkout they are read from its scenarios/ folder directly:
  on PYTHONPATH alone (no install) there is no magbench.scenarios package, and an editable
  install of another checkout would map it there.
- The cache (platformdirs' user cache folder, or $MAGBENCH_CACHE) holds the built-in rows that
  `magbench compare` computed where no checkout results could be reused.
"""

from __future__ import annotations

import importlib.resources
import os
import re
from pathlib import Path

from ..errors import MagbenchInputError

CACHE_ENV = "MAGBENCH_CACHE"
SUFFIXES = (".yaml", ".yml")


def checkout() -> Path | None:
    """The source checkout magbench runs from, or None (an installed wheel): the folder above the
    package when it holds the pyproject.toml that names the project magbench."""
    root = Path(__file__).resolve().parents[2]
    try:
        declares = re.search(r'(?m)^name\s*=\s*"magbench"\s*$', (root / "pyproject.toml").read_text())
    except OSError:
        return None
    return root if declares else None


def _scenarios() -> Path:
    """The folder of the bundled scenario files (a real folder: pip installs packages unzipped)."""
    root = checkout()
    if root is not None and (root / "scenarios" / "suite.yaml").is_file():
        return root / "scenarios"
    files = importlib.resources.files("magbench.scenarios")
    path = Path(str(files))
    if not path.is_dir():
        raise RuntimeError(f"magbench.scenarios is not a folder on disk ({files!r}): install magbench unzipped")
    return path


SCENARIOS = _scenarios()
SUITE = SCENARIOS / "suite.yaml"


def bundled() -> list[str]:
    """Names of the bundled scenarios (file stems; the suite file is not a scenario)."""
    return sorted(p.stem for p in SCENARIOS.glob("*.yaml") if p.name != SUITE.name)


def scenario_path(text: str) -> str:
    """A scenario argument as a file: an existing path as given; a bare name (no folder, no .yaml)
    as the bundled file of that name ('dipole' -> .../scenarios/dipole.yaml, 'suite' -> the
    standard suite); an unknown bare name is a one-line error listing the bundled names. Any
    other text is returned unchanged, for the scenario loader to report."""
    if Path(text).exists() or Path(text).suffix in SUFFIXES or re.search(r"[/\\]", text):
        return text
    path = SCENARIOS / f"{text}.yaml"
    if path.is_file():
        return str(path)
    raise MagbenchInputError(f"scenario '{text}': no such file, and not a bundled scenario "
                             f"(bundled: {', '.join(bundled())}; or the suite: suite)")


def results() -> Path | None:
    """The checkout's committed results folder, or None (installed, or a checkout without one)."""
    root = checkout()
    return root / "results" if root is not None and (root / "results").is_dir() else None


def cache() -> Path:
    """The folder of magbench's cached computations: $MAGBENCH_CACHE, else the user's cache
    folder (platformdirs; ~/.cache/magbench on Linux)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    import platformdirs  # lazy: only compare needs it

    return Path(platformdirs.user_cache_dir("magbench", appauthor=False))
