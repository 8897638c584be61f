"""A build hook of the documentation site: docs/cli-reference.md's marker becomes the
reference of every ``qprender`` command and option, generated from the Typer app itself
(Typer's own Markdown docs), so the page can never drift from ``--help``."""

from __future__ import annotations

from typing import Any

MARKER = "<!-- qprender-cli-reference -->"


def cli_reference() -> str:
    """Every command's usage, arguments and options, as Markdown."""
    import typer
    import typer.main
    from typer.cli import MARKUP_MODE_KEY, get_docs_for_click

    from qprender.app.cli import app

    command = typer.main.get_command(app)
    ctx = typer.Context(command, info_name="qprender")
    ctx.obj = {MARKUP_MODE_KEY: app.rich_markup_mode}
    text = get_docs_for_click(obj=command, ctx=ctx, name="qprender", title="")
    # one level below the page's title
    return "\n".join("#" + line if line.startswith("#") else line
                     for line in text.strip().splitlines()) + "\n"


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    """The marker, wherever a page holds it, as the generated reference."""
    return markdown.replace(MARKER, cli_reference()) if MARKER in markdown else markdown
