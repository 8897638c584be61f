"""The figures' one style: font sizes no smaller than `MIN_FONT_PT` at the saved size,
human names for joints and conditions, a title that names what was run.

`style()` is the matplotlib ``rc`` context every figure of ``qprender plot`` and of the
study is drawn in; `small_texts()` lists the texts of a figure that are smaller than the
minimum (the tests read it from the artists, not from the pixels).
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from ..kinematics import FingerChain

#: The smallest font a figure may have, at the size it is saved [pt].
MIN_FONT_PT = 9.0
#: The figures' dots per inch when saved.
DPI = 100
#: The matplotlib settings of every figure.
RC: dict[str, Any] = {
    "font.size": 10.0, "axes.titlesize": 11.0, "axes.labelsize": 10.0,
    "xtick.labelsize": 9.0, "ytick.labelsize": 9.0, "legend.fontsize": 9.0,
    "legend.title_fontsize": 9.0, "figure.titlesize": 12.0, "axes.grid": True,
    "grid.alpha": 0.3, "legend.framealpha": 0.85, "savefig.dpi": DPI,
}


@contextmanager
def style() -> Iterator[None]:
    """Draw in the figures' style (`RC`)."""
    import matplotlib

    settings: Any = RC  # matplotlib types its keys as literals
    with matplotlib.rc_context(settings):
        yield


def small_texts(figure: Any, minimum: float = MIN_FONT_PT) -> list[str]:
    """Every visible, non-empty text of ``figure`` smaller than ``minimum`` points, as
    ``"'text' 7.0 pt"``: titles, labels, tick labels, legends, annotations."""
    from matplotlib.text import Text

    figure.canvas.draw()  # the tick labels exist once drawn
    found = []
    for text in figure.findobj(Text):
        if text.get_visible() and text.get_text().strip() and text.get_fontsize() < minimum:
            found.append(f"{text.get_text()!r} {text.get_fontsize():.1f} pt")
    return found


def joint_labels(chains: Sequence[FingerChain], n: int) -> list[str]:
    """Each of the ``n`` joints' human name: its finger's and its own (``"index MCP"``,
    ``"finger 3 PIP"``) from the device's chains; ``"joint j"`` for one they do not name."""
    labels = [f"joint {j}" for j in range(n)]
    for chain in chains:
        for j, name in zip(chain.joints, chain.names, strict=True):
            if 0 <= j < n:
                labels[j] = f"{chain.label} {name}".strip()
    return labels


#: The built-in conditions whose name alone says less than they are.
_CONDITIONS = {"operational_space": "OperationalSpace, true K_st",
               "actuator_space_avg": "ActuatorSpace, averaged K_q"}
#: The words of a condition's code name, as a reader says them.
_WORDS = {
    "force_space": "ForceSpace", "operational_space": "OperationalSpace",
    "actuator_space": "ActuatorSpace", "naive": "Naive", "rls": "RLS K_st",
    "tank": "energy tank", "geared": "geared actuator",
}


def condition_label(code: str) -> str:
    """A condition's code name as a reader says it: ``"operational_space_rls_tank"`` →
    ``"OperationalSpace, RLS K_st, energy tank"``; the words it does not know stay as they
    are, one phrase (``"…_low_threshold"`` → ``"…, low threshold"``)."""
    if code in _CONDITIONS:
        return _CONDITIONS[code]
    rest = code
    parts: list[str] = []
    loose: list[str] = []
    while rest:
        for word in sorted(_WORDS, key=len, reverse=True):
            if rest == word or rest.startswith(word + "_"):
                if loose:
                    parts.append(" ".join(loose))
                    loose = []
                parts.append(_WORDS[word])
                rest = rest[len(word) + 1:]
                break
        else:
            head, _, rest = rest.partition("_")
            loose.append(head)
    if loose:
        parts.append(" ".join(loose))
    return re.sub(r"\s+", " ", ", ".join(parts)).strip()
