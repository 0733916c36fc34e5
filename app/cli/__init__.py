"""The ``panocomp`` command line (``main``); each subcommand calls the headless pipeline or a library."""
from .main import main

__all__ = ["main"]
