"""run.json as the report shows it: one citation line for tables.md, the rows of a page's
provenance list, seeds and paths as text."""

from __future__ import annotations

import json
import shlex
from pathlib import Path


def cite(doc: dict) -> str:
    """One line for tables.md: versions only (stable across reruns), the rest in run.json."""
    pk = doc["packages"]
    commit = doc["magbench"].get("commit")
    return (f"Made by magbench {doc['magbench']['version']} with Python {doc['python']}, "
            + ", ".join(f"{k} {v}" for k, v in pk.items() if k in ("numpy", "scipy", "casadi", "pandas") and v)
            + "; commit, machine, BLAS, command and times in `run.json`"
            + ("" if commit else " (no git checkout)") + ".")


def seeds_text(seeds) -> str:
    s = sorted(int(x) for x in seeds)
    if s and s == list(range(s[0], s[-1] + 1)) and len(s) > 2:
        return f"{s[0]}–{s[-1]} ({len(s)} seeds)"
    return ", ".join(map(str, s)) or "—"


def provenance_rows(doc: dict) -> list[tuple[str, str]]:
    """run.json as (what, value) rows for the page."""
    rows = []
    mb = doc.get("magbench", {})
    commit = mb.get("commit")
    rows.append(("magbench", f"{mb.get('version', '?')}, commit {commit or 'none (no git checkout)'}"
                 + (" (work tree had uncommitted changes)" if mb.get("dirty") else "")))
    rows.append(("Python", str(doc.get("python", "?"))))
    pk = doc.get("packages") or {}
    rows.append(("packages", ", ".join(f"{k} {v}" for k, v in pk.items() if v) or "—"))
    blas = doc.get("blas") or []
    rows.append(("BLAS", "; ".join(f"{b.get('internal_api')} {b.get('version')}, {b.get('num_threads')} thread(s)"
                                  + (f", {b['architecture']}" if b.get("architecture") else "") for b in blas) or "—"))
    m = doc.get("machine") or {}
    rows.append(("machine", f"{m.get('cpu', '?')}, {m.get('cores', '?')} core(s), {m.get('platform', '?')}"))
    cmd = doc.get("command")
    if cmd:
        rows.append(("command", " ".join(shlex.quote(str(c)) for c in cmd)))
    if "seeds" in doc:
        rows.append(("seeds", seeds_text(doc["seeds"])))
    rows.append(("scenario digest", str(doc.get("scenario_digest", "—"))))
    rows.append(("started / finished (UTC)", f"{doc.get('started_utc', '?')} / {doc.get('finished_utc', '?')}"))
    known = {"format", "magbench", "python", "packages", "blas", "machine", "command", "seeds", "scenario_digest",
             "started_utc", "finished_utc"}
    rows += [(k, json.dumps(v)) for k, v in doc.items() if k not in known]
    return rows


def display_path(path: Path) -> str:
    """A path as a page or message shows it: relative to the working folder where it is under it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)
