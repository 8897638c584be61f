"""``python -m qprender``: the same as the ``qprender`` command."""

from .app.cli import main

main()
