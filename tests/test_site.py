"""The documentation site as a reader gets it: built (``mkdocs build --strict``), then read
as HTML. No reStructuredText role or directive printed literally, the math typeset (as
MathML: no script, no CDN), every API entry rendered, every public module in the
reference, nothing fetched from the internet."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from .helpers import ROOT

#: reST as it would show when not rendered: a role, a directive
LITERAL_REST = re.compile(r":(?:class|func|meth|mod|attr|data|exc|obj|math|ref):`|"
                          r"^\s*\.\. [a-z-]+::", re.M)
#: the modules a user imports by name (docs, examples, the CLI's messages): each must be
#: in the reference
PUBLIC_MODULES = (
    "qprender.can.device", "qprender.can.emulator", "qprender.can.slcan_peer",
    "qprender.can.calibration", "qprender.can.recording", "qprender.app.study",
    "qprender.app.assembly", "qprender.app.plots", "qprender.app.entry",
    "qprender.app.bus_options", "qprender.control.signals", "qprender.control.scheduling",
    "qprender.batch.sim", "qprender.batch.control", "qprender.batch.render",
    "qprender.app.study.batched",
)


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("site")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet",
                           "--site-dir", str(out)], cwd=ROOT, capture_output=True, text=True,
                          timeout=600, env={"NO_MKDOCS_2_WARNING": "1",
                                            "PATH": str(Path(sys.executable).parent)})
    assert done.returncode == 0, done.stderr
    return out


def text_of(page: Path) -> str:
    """A page's visible text (its tags dropped; code stays)."""
    body = page.read_text(encoding="utf-8")
    body = re.sub(r"<(script|style)\b.*?</\1>", "", body, flags=re.S)
    return re.sub(r"<[^>]+>", "", body)


def test_no_page_prints_restructuredtext(site: Path) -> None:
    """Failed first: 427 roles (:class:`RenderState`) and 7 math directives were printed
    as they are written."""
    found = {str(p.relative_to(site)): LITERAL_REST.findall(text_of(p))[:3]
             for p in site.rglob("*.html")}
    assert {page: hits for page, hits in found.items() if hits} == {}


def test_the_math_is_typeset_offline(site: Path) -> None:
    strategies = (site / "api" / "strategies" / "index.html").read_text(encoding="utf-8")
    assert strategies.count("<math ") >= 3  # ForceSpace, OperationalSpace, ActuatorSpace
    for page in site.rglob("*.html"):
        html = page.read_text(encoding="utf-8")
        assert 'class="arithmatex"' not in html, page  # every formula converted
        assert "fonts.googleapis" not in html and "fonts.gstatic" not in html, page
        assert not re.search(r"<script[^>]+src=\"https?://", html), page  # no CDN


def test_every_api_entry_renders_and_every_public_module_is_there(site: Path) -> None:
    entries: dict[str, list[str]] = {}
    for md in sorted((ROOT / "docs" / "api").glob("*.md")):
        entries[md.stem] = re.findall(r"^::: (\S+)", md.read_text(encoding="utf-8"), re.M)
    for page, modules in entries.items():
        html = (site / "api" / page / "index.html").read_text(encoding="utf-8")
        for module in modules:
            heading = re.search(rf'id="{re.escape(module)}"', html)
            assert heading is not None, f"api/{page}: {module} rendered nothing"
    documented = {m for modules in entries.values() for m in modules}
    assert [m for m in PUBLIC_MODULES if m not in documented] == []


def test_the_command_reference_is_the_command(site: Path) -> None:
    """docs/cli-reference.md is generated from the Typer app: every command and every one
    of its options is on the page (failed first: there was no such page, and docs/cli.md's
    hand-written synopsis had missed options)."""
    import typer.main

    from qprender.app.cli import app

    page = text_of(site / "cli-reference" / "index.html")
    root = typer.main.get_command(app)
    commands = getattr(root, "commands", {})
    assert len(commands) >= 10
    for name, command in commands.items():
        assert f"qprender {name}" in page, name
        for param in command.params:
            for flag in getattr(param, "opts", []):
                if flag.startswith("-"):
                    assert flag in page, f"qprender {name} {flag}"


def test_the_command_page_keeps_its_lists_and_its_symbols(site: Path) -> None:
    """docs/cli.md, as rendered: each command its own list item (failed first: 10 of 11
    swallowed into the first item's paragraphs, a nested list indented by 2 spaces and a
    list item without a blank line before it), and no symbol set in italics by its
    asterisk (failed first: `x*, γ_d, z (γ*` became an emphasis); on every page."""
    import typer.main

    from qprender.app.cli import app

    html = (site / "cli" / "index.html").read_text(encoding="utf-8")
    items = set(re.findall(r"<li>\s*(?:<p>)?<strong><code>([\w-]+)</code></strong>", html))
    commands = set(getattr(typer.main.get_command(app), "commands", {}))
    assert len(commands) >= 10 and commands <= items, sorted(commands - items)
    for page in site.rglob("*.html"):
        accidental = [m for m in re.findall(r"<em>(.*?)</em>", page.read_text("utf-8"), re.S)
                      if re.search(r"[γτ]|\bx_|\bz\b", m)]
        assert accidental == [], (page, accidental[:3])
