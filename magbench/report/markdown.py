"""Markdown of a list of report blocks (report.blocks): tables.md, timing.md, compare.md and the
README summary are written by this one renderer.

Blocks are separated by a blank line, except consecutive figures (one per line); tables are
pipe tables with ' | ' between cells, cells verbatim.
"""

from __future__ import annotations

from .blocks import BulletList, Code, Figure, Heading, Paragraph, Table


def table(t: Table) -> str:
    out = ["| " + " | ".join(t.columns) + " |", "|" + "|".join("---" for _ in t.columns) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in t.rows]
    return "\n".join(out) + (f"\n\n{t.note}" if t.note else "")


def block(b) -> str:
    if isinstance(b, Heading):
        return f"{'#' * b.level} {b.text}"
    if isinstance(b, Paragraph):
        return b.text
    if isinstance(b, BulletList):
        return "\n".join(f"- {item}" for item in b.items)
    if isinstance(b, Table):
        return table(b)
    if isinstance(b, Figure):
        return f"![{b.caption}]({b.path})"
    if isinstance(b, Code):
        return f"```{b.language}\n{b.text}\n```"
    raise TypeError(f"not a report block: {b!r}")


def render(blocks) -> str:
    """The Markdown text of the blocks (no final newline)."""
    out, previous = [], None
    for b in blocks:
        if previous is not None:
            out.append("\n" if isinstance(b, Figure) and isinstance(previous, Figure) else "\n\n")
        out.append(block(b))
        previous = b
    return "".join(out)
