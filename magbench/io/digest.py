"""The digest of a scenario: which scenario a results folder was made from (run.json, the
baseline, `compare`'s reuse of committed results, the HTML page's check of a scenario file)."""

from __future__ import annotations

import hashlib
import json


def scenario_digest(raw: dict) -> str:
    """16 hex digits of the SHA-256 of the scenario's mapping (keys sorted)."""
    return hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode()).hexdigest()[:16]
