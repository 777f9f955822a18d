"""``python -m neuroplan``: the same as the ``neuroplan`` command."""

from .cli import main

main()
