"""The command line: ``hiercorr COMMAND ...`` (see :mod:`hiercorr.cli.commands`)."""

from .commands import main

__all__ = ["main"]
