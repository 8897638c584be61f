"""``python -m qprender``: the same as the ``qprender`` command."""

from .cli import main

main()
