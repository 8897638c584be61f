"""A build hook of the documentation site: the math that pymdownx.arithmatex marks
(``$...$`` inline, ``$$ ... $$`` display, in the pages and in the docstrings) becomes
MathML (latex2mathml), which browsers typeset themselves: no script, no CDN, readable
offline."""

from __future__ import annotations

import html
import re
from typing import Any

from latex2mathml.converter import convert

#: what arithmatex writes in its generic mode: display math in a div, inline in a span
_DISPLAY = re.compile(r'<div class="arithmatex">\\\[(.*?)\\\]</div>', re.S)
_INLINE = re.compile(r'<span class="arithmatex">\\\((.*?)\\\)</span>', re.S)


def _mathml(latex: str, display: str) -> str:
    return convert(html.unescape(latex).strip(), display=display)


def on_page_content(content: str, **kwargs: Any) -> str:
    """Every arithmatex formula of a page as MathML."""
    content = _DISPLAY.sub(lambda m: _mathml(m.group(1), "block"), content)
    return _INLINE.sub(lambda m: _mathml(m.group(1), "inline"), content)
