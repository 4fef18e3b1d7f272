"""The one exception type a user sees.

A :class:`CatvizError` is a user mistake or bad input. The CLI prints its message on one
line and exits with code 2, without a traceback. Anything else is a bug in catviz.
"""

from __future__ import annotations


class CatvizError(Exception):
    """Bad input or a user mistake; the message names what is wrong and how to fix it."""


class ExitNowError(CatvizError):
    """A user error after which a library thread may be stuck for good (a dead sink, a
    cluster that never answers), and would hold the interpreter at exit: the CLI prints
    the line and ends the process at once (partial files are already gone)."""


class SinkError(ExitNowError):
    """The output stream stopped accepting data (a full disk, a viewer gone). Its
    library may still hold unsent data and wait for it at interpreter exit."""


EXIT_USER_ERROR = 2
