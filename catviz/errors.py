"""The one exception type a user sees.

A :class:`CatvizError` is a user mistake or bad input. The CLI prints its message on one
line and exits with code 2, without a traceback. Anything else is a bug in catviz.
"""

from __future__ import annotations


class CatvizError(Exception):
    """Bad input or a user mistake; the message names what is wrong and how to fix it."""


class SinkError(CatvizError):
    """The output stream stopped accepting data (a full disk, a viewer gone). Its
    library may still hold unsent data and wait for it at interpreter exit, so the CLI
    ends the process at once after printing the line (partial files are already gone)."""


EXIT_USER_ERROR = 2
