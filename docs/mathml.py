"""Math as MathML, converted at build time (latex2mathml): the pages show their equations
offline, with no MathJax script fetched from the network when they are read. A Sphinx
extension: html_math_renderer = "mathml"."""

from docutils import nodes
from latex2mathml.converter import convert
from sphinx.util import logging

LOG = logging.getLogger(__name__)


def _mathml(node, latex: str, display: str) -> str:
    try:
        return convert(latex, display=display)
    # latex2mathml raises a dozen unrelated types (and IndexError, KeyError) for bad or unknown TeX;
    # the warning names the equation, and sphinx -W turns it into a failed build
    except Exception as exc:  # noqa: BLE001 -- no common base class to catch; the warning records it
        LOG.warning("cannot convert the math %r to MathML: %s", latex, exc, location=node)
        return latex


def visit_inline(self, node):
    self.body.append(_mathml(node, node.astext(), "inline"))
    raise nodes.SkipNode


def visit_block(self, node):
    number = f'<span class="eqno">({node["number"]})</span>' if node.get("number") else ""
    self.body.append(f'<div class="math">{number}{_mathml(node, node.astext(), "block")}</div>\n')
    raise nodes.SkipNode


def setup(app):
    app.add_html_math_renderer("mathml", inline_renderers=(visit_inline, None), block_renderers=(visit_block, None))
    return {"parallel_read_safe": True, "parallel_write_safe": True}
