"""An inline SVG figure for the results index: one metric by estimator, the median as a dot and
its bootstrap interval as a bar; log axis where the values span more than a factor LOG_SPAN.

Inline SVG rather than a PNG: a few hundred bytes per scenario, sharp at any zoom, and the page
stays self-contained (no xmlns URL is needed inside HTML).
"""

from __future__ import annotations

import math
from html import escape

WIDTH, ROW, TOP, BOTTOM, LABEL = 420, 20, 8, 34, 150  # px
LOG_SPAN = 30.0  # max/min beyond which the axis is logarithmic


def _ticks(lo: float, hi: float, log: bool) -> list[float]:
    if log:
        return [10.0**k for k in range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)]
    step = 10 ** math.floor(math.log10((hi - lo) or 1.0))
    for mult in (1, 2, 5, 10):
        if (hi - lo) / (step * mult) <= 5:
            step *= mult
            break
    return [k * step for k in range(math.floor(lo / step), math.ceil(hi / step) + 1)]


def _tick_text(x: float) -> str:
    return f"{x:g}" if 1e-3 <= abs(x) < 1e5 or x == 0 else f"{x:.0e}"


def interval_chart(entries: list[dict], label: str, best: str | None = None) -> str:
    """SVG markup; entries: {name, median, lo, hi} in the order drawn (top first); an entry
    without a finite median is left out."""
    rows = [e for e in entries if math.isfinite(e.get("median", math.nan))]
    if not rows:
        return ""
    vals = [v for e in rows for v in (e["lo"], e["median"], e["hi"]) if math.isfinite(v)]
    log = min(vals) > 0 and max(vals) / min(vals) > LOG_SPAN
    ticks = _ticks(min(vals), max(vals), log) if log else _ticks(min(0.0, min(vals)), max(vals), log)
    a, b = ticks[0], ticks[-1]
    if b == a:
        b = a + 1.0
    plot = WIDTH - LABEL - 16

    def x(v: float) -> float:
        f = (math.log10(v) - math.log10(a)) / (math.log10(b) - math.log10(a)) if log else (v - a) / (b - a)
        return LABEL + plot * min(max(f, 0.0), 1.0)

    height = TOP + ROW * len(rows) + BOTTOM
    out = [f'<svg class="chart" width="{WIDTH}" height="{height}" viewBox="0 0 {WIDTH} {height}" role="img" '
           f'aria-label="{escape(label)} by estimator: median and interval">']
    axis_y = TOP + ROW * len(rows)
    for t in ticks:
        out.append(f'<line x1="{x(t):.1f}" y1="{TOP}" x2="{x(t):.1f}" y2="{axis_y}" stroke="#e3e7eb"/>'
                   f'<text x="{x(t):.1f}" y="{axis_y + 13}" font-size="10" text-anchor="middle" fill="#5b6570">'
                   f"{_tick_text(t)}</text>")
    for i, e in enumerate(rows):
        y = TOP + ROW * i + ROW / 2
        color = "#2f7d32" if e["name"] == best else "#0b5cad"
        name = e["name"] if len(e["name"]) <= 24 else e["name"][:23] + "…"
        out.append(f'<text x="{LABEL - 6}" y="{y + 4:.1f}" font-size="11" text-anchor="end">{escape(name)}</text>')
        if math.isfinite(e["lo"]) and math.isfinite(e["hi"]) and e["hi"] > e["lo"]:
            out.append(f'<line x1="{x(e["lo"]):.1f}" y1="{y:.1f}" x2="{x(e["hi"]):.1f}" y2="{y:.1f}" '
                       f'stroke="{color}" stroke-width="3" stroke-opacity="0.45"/>')
        out.append(f'<circle cx="{x(e["median"]):.1f}" cy="{y:.1f}" r="4" fill="{color}"><title>{escape(e["name"])}: '
                   f'{escape(e.get("text", ""))} {escape(e.get("ci", ""))}</title></circle>')
    out.append(f'<text x="{LABEL + plot / 2:.1f}" y="{height - 4}" font-size="11" text-anchor="middle">'
               f'{escape(label)}{" (log scale)" if log else ""}</text></svg>')
    return "".join(out)
