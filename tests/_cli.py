"""``catviz ...`` as a user runs it, for tests: the one place tests start catviz's CLI.

- :func:`catviz` runs it in this process: the console entry point ``main()`` with
  ``sys.argv`` set, stdout and stderr captured as text, the exit code as ``main()`` ends
  (``sys.exit``), and a traceback on stderr with code 1 where an error escapes, as the
  interpreter would print it. No interpreter start-up and no second torch import:
  seconds a call. The process-wide state a command changes (thread counts, signal
  handlers, environment, working folder, warnings filters, logging, module-level rich
  consoles) is put back afterwards, so that tests do not leak into each other.
- :func:`catviz_process` runs ``python -m catviz.cli`` in a fresh interpreter: for what
  only a process shows (a signal or Ctrl-C, an exit that ends the interpreter at once,
  what is read when the interpreter or a library starts, a command that must not leave
  anything loaded in the test's process, such as a Ray driver).

Both return a :class:`subprocess.CompletedProcess` (``returncode``, ``stdout``,
``stderr``) and never raise on a non-zero exit.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import signal
import subprocess
import sys
import traceback
import warnings
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

import typer

_SIGNALS = (signal.SIGTERM, signal.SIGINT)


class _InterpreterExit(BaseException):
    """``os._exit`` was called: in a user's process the interpreter ends there."""

    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code


def _raise_exit(code: int) -> None:
    raise _InterpreterExit(code)


def _consoles() -> list[tuple[object, str, object]]:
    """(module, attribute, console) for every rich Console a loaded catviz module holds
    at its top level: built at import, they fixed their width (COLUMNS) and colours then."""
    from rich.console import Console

    found = []
    for name, module in list(sys.modules.items()):
        if name == "catviz" or name.startswith("catviz."):
            for attr, value in list(vars(module).items()):
                if isinstance(value, Console):
                    found.append((module, attr, value))
    return found


@contextlib.contextmanager
def _process_state(env: Mapping[str, str] | None) -> Iterator[None]:
    """Put back, on the way out, what a command may change for the whole process."""
    from catviz.core import threads as catviz_threads

    saved_env = dict(os.environ)
    saved_argv = sys.argv[:]
    saved_cwd = os.getcwd()
    saved_signals = {s: signal.getsignal(s) for s in _SIGNALS}
    saved_threads = catviz_threads._threads
    counts = _thread_counts()
    root = logging.getLogger()
    saved_logging = root.level, root.handlers[:]
    consoles = _consoles()
    saved_exit = os._exit
    try:
        if env is not None:  # like subprocess's env=: exactly these variables
            os.environ.clear()
            os.environ.update(env)
        from rich.console import Console

        for module, attr, console in consoles:
            # a fresh console sees this call's COLUMNS and a captured (non-tty) stream
            setattr(module, attr, Console(stderr=console.stderr))
        os._exit = _raise_exit  # type: ignore[assignment]
        with warnings.catch_warnings():
            yield
    finally:
        os._exit = saved_exit
        for module, attr, console in consoles:
            setattr(module, attr, console)
        root.setLevel(saved_logging[0])
        root.handlers[:] = saved_logging[1]
        _set_thread_counts(counts)
        catviz_threads._threads = saved_threads
        for s, handler in saved_signals.items():
            signal.signal(s, handler)
        os.chdir(saved_cwd)
        sys.argv[:] = saved_argv
        os.environ.clear()
        os.environ.update(saved_env)


def _thread_counts() -> dict[str, int]:
    counts = {}
    if "torch" in sys.modules:
        counts["torch"] = sys.modules["torch"].get_num_threads()
    if "cv2" in sys.modules:
        counts["cv2"] = sys.modules["cv2"].getNumThreads()
    if "numba" in sys.modules:
        counts["numba"] = sys.modules["numba"].get_num_threads()
    return counts


def _set_thread_counts(counts: dict[str, int]) -> None:
    if "torch" in counts:
        sys.modules["torch"].set_num_threads(counts["torch"])
    if "cv2" in counts:
        sys.modules["cv2"].setNumThreads(counts["cv2"])
    if "numba" in counts:
        sys.modules["numba"].set_num_threads(counts["numba"])


def cli_app() -> typer.Typer:
    """catviz's Typer app, for a test that looks at this process's state after a command
    (typer's runner puts nothing back)."""
    from catviz.cli import app

    return app


def catviz(
    *args: str | Path, cwd: Path | str | None = None, env: Mapping[str, str] | None = None
) -> subprocess.CompletedProcess:
    """Run ``catviz ARGS`` in this process, as the console script does (see the module
    docstring); ``env`` replaces the environment for the call, as subprocess's does."""
    from catviz.cli import main  # the one import of the CLI in the tests

    argv = ["catviz", *map(str, args)]
    out, err = io.StringIO(), io.StringIO()
    code = 0
    with _process_state(env):
        if cwd is not None:
            os.chdir(cwd)
        sys.argv[:] = argv
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                main()
            except SystemExit as exc:
                if exc.code is None or isinstance(exc.code, int):
                    code = exc.code or 0
                else:  # sys.exit("message"): printed, exit code 1
                    print(exc.code, file=sys.stderr)
                    code = 1
            except _InterpreterExit as exc:
                raise AssertionError(
                    f"catviz {' '.join(argv[1:])} ended the interpreter (os._exit({exc.code})), "
                    "which would leave its stuck threads in the test process: run it with "
                    f"catviz_process.\nstderr: {err.getvalue()}"
                ) from None
            except Exception:  # what the interpreter prints for an uncaught error
                traceback.print_exc()
                code = 1
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())


def catviz_argv(*args: str | Path) -> list[str]:
    """The command line of ``catviz ARGS`` in a fresh interpreter, for a test that starts
    it itself (``subprocess.Popen``: to signal or kill it mid-run)."""
    return [sys.executable, "-m", "catviz.cli", *map(str, args)]


def catviz_process(
    *args: str | Path,
    cwd: Path | str | None = None,
    env: Mapping[str, str] | None = None,
    timeout: float = 600,
    preexec_fn: Callable[[], None] | None = None,
) -> subprocess.CompletedProcess:
    """Run ``python -m catviz.cli ARGS`` in a fresh interpreter and return the finished
    process; ``preexec_fn`` runs in the child before catviz starts (a resource limit)."""
    return subprocess.run(
        catviz_argv(*args),
        cwd=cwd,
        env=env,
        preexec_fn=preexec_fn,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
