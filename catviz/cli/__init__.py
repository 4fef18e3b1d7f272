"""The ``catviz`` command line: :mod:`catviz.cli.app` holds the Typer app and
:func:`main`; each command is one module here (``catviz.cli.replay``, ...) whose body
builds a request and makes one library call; the options two commands share are declared
once in :mod:`catviz.cli.options`."""

from catviz.cli.app import app, main

__all__ = ["app", "main"]
