"""A command's start-up without the cyclic garbage collector's passes.

Start-up (Rerun's and torch's imports, the model, the recording's index) allocates about
a million objects that live as long as the process, and almost no cyclic garbage. The
collector still walked them over and over: a replay's first frame spent 0.78 s of CPU in
it on the 2-core machine under load (4 full passes, 0.51 s, collecting 331 objects; 46
middle and 511 young ones, 0.27 s), a sixth of its start-up.

:func:`startup_without_gc` pauses the collector for a command's start-up;
:func:`end_startup`, called where the work proper begins (a replay's first frame), moves
everything alive then into the collector's permanent generation (:func:`gc.freeze`:
later passes skip it, so the frames' own passes stay short) and starts it again. When the
command ends, what was frozen goes back to the collector (:func:`gc.unfreeze`), so a
process that runs commands in turn (the test suite) keeps no garbage behind.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager

_state = {"paused": False, "frozen": False}


@contextmanager
def startup_without_gc() -> Iterator[None]:
    """The collector paused from here to :func:`end_startup` (or to the end of the block,
    whichever comes first); left alone when it is already off (the user's choice)."""
    if not gc.isenabled() or _state["paused"] or _state["frozen"]:
        yield
        return
    gc.disable()
    _state["paused"] = True
    try:
        yield
    finally:
        _state["paused"] = False
        gc.enable()
        if _state["frozen"]:
            _state["frozen"] = False
            gc.unfreeze()


def end_startup() -> None:
    """Start-up is over: what is alive now is kept out of the collector's passes until
    the command ends, and the collector runs again. Nothing when it was not paused."""
    if _state["paused"]:
        _state["paused"] = False
        gc.freeze()
        _state["frozen"] = True
        gc.enable()
