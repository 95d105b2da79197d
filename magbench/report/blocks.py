"""The document model of a run's report: one list of typed blocks, rendered to tables.md by
report.markdown and to the HTML page by the jinja templates, so that the two cannot disagree and
nothing parses Markdown back.

Text in blocks (paragraphs, list items, table cells) may hold the inline marks `code`,
**bold** and [text](url); each renderer turns them into its own markup.

The blocks of tables.md are also stored beside it as tables.json (FORMAT, below): the page of a
committed run folder is drawn from them. They cannot be rebuilt from trials.csv alone: the CSV
keeps 10 significant digits, which turns paired differences of 1e-12 between solvers of one
objective into exact zeros and so changes Wilcoxon p values; the first seed's truth is in no
data file; and the scenario file or a plug-in may have changed since the run.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

from ..errors import MagbenchInputError

FORMAT = "magbench-blocks-1"  # the version of tables.json; a reader refuses any other


@dataclass(frozen=True)
class Heading:
    """A heading; level 1 is the document's title, level 2 a section."""

    text: str
    level: int = 2


@dataclass(frozen=True)
class Paragraph:
    text: str


@dataclass(frozen=True)
class BulletList:
    items: tuple[str, ...]


@dataclass(frozen=True)
class Table:
    """A table of text cells; note: a line shown under it."""

    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    note: str = ""


@dataclass(frozen=True)
class Figure:
    """A figure file of the run folder (path relative to it) and its caption."""

    path: str
    caption: str = ""


@dataclass(frozen=True)
class Code:
    """Preformatted text, shown verbatim."""

    text: str
    language: str = ""


KINDS = {cls.__name__: cls for cls in (Heading, Paragraph, BulletList, Table, Figure, Code)}


def table(columns, rows, note: str = "") -> Table:
    """A Table from any sequences of cells (lists as the table builders make them)."""
    return Table(tuple(columns), tuple(tuple(r) for r in rows), note)


def to_json(blocks: list) -> str:
    """tables.json: the blocks with their kind, under the format version."""
    return json.dumps({"format": FORMAT, "blocks": [{"kind": type(b).__name__, **asdict(b)} for b in blocks]},
                      indent=1, ensure_ascii=False) + "\n"


def from_json(text: str, where: str = "tables.json") -> list:
    """The blocks of a tables.json; MagbenchInputError (one line) for another format."""
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise MagbenchInputError(f"{where}: not JSON ({exc})") from None
    fmt = doc.get("format") if isinstance(doc, dict) else None
    if fmt != FORMAT:
        raise MagbenchInputError(f"{where}: format {fmt!r}, this magbench reads {FORMAT!r}: "
                                 "rerun `magbench run` on the scenario to rewrite it")
    out = []
    for b in doc.get("blocks", []):
        b = dict(b)
        kind = KINDS.get(b.pop("kind", None))
        if kind is None:
            raise MagbenchInputError(f"{where}: unknown block {b!r}")
        if kind is Table:
            b = {**b, "columns": tuple(b["columns"]), "rows": tuple(map(tuple, b["rows"]))}
        elif kind is BulletList:
            b["items"] = tuple(b["items"])
        out.append(kind(**b))
    return out
