"""`panocomp` subcommands of the lighting stages (stabilise, itm, sun, light, process)."""
from __future__ import annotations


def register(sub) -> None:
    """Add the lighting subcommands to the main parser's subparsers."""
