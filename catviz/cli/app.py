"""The ``catviz`` Typer app: its callback (thread policy, ``--version``), the
registration of every command (one module each in this package), the float-flag check
and :func:`main`, the console entry point.

A :class:`~catviz.core.errors.CatvizError` anywhere below ends the command with its message on
one line and exit code 2; nothing else is caught, so bugs keep their traceback.
"""

from __future__ import annotations

import errno
import os
import signal
import sys
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape

from catviz import __version__
from catviz.core.errors import EXIT_USER_ERROR, CatvizError, ExitNowError
from catviz.core.threads import apply_threads

app = typer.Typer(
    name="catviz",
    help="Replay robot recordings through the CAT traversability pipeline into Rerun.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Help paragraphs are Markdown: docstring lines wrapped at 92 columns are joined.
    rich_markup_mode="markdown",
)
console = Console()
err_console = Console(stderr=True)


def _print_version(value: bool) -> None:
    if value:
        console.print(f"catviz {__version__}", highlight=False)
        raise typer.Exit()


@app.callback()
def _start(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print the version, exit."
        ),
    ] = False,
) -> None:
    """Every command starts with catviz's thread policy (catviz.core.threads); the commands
    that compute take --threads to change its count. ``catviz --version`` is the one
    option before a command."""
    apply_threads()


def _register_commands() -> None:
    """Every command, one module each (catviz.cli.<command>); a module imports only its
    options at start, the library when it runs, so ``catviz --help`` stays fast."""
    from catviz.cli import (
        ablate,
        drive,
        eval,
        export,
        info,
        label,
        profiles,
        replay,
        review,
        snapshot,
        synth,
        train,
    )

    app.command("info")(info.info)
    app.command("replay")(replay.replay)
    app.command("snapshot")(snapshot.snapshot)
    app.command("synth")(synth.synth)
    app.command("train")(train.train)
    app.command("eval")(eval.evaluate)
    app.command("ablate")(ablate.ablate)
    app.command("export")(export.export)
    app.command("label")(label.label)
    app.command("drive")(drive.drive)
    app.add_typer(review.app, name="review")
    app.add_typer(profiles.app, name="profiles")


_register_commands()


# errno values of a write that cannot succeed where it is: a user error, not a crash
WRITE_FAULTS = frozenset(
    {errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM}
)


EXIT_INTERRUPTED = 130  # 128 + SIGINT, what a shell reports for Ctrl-C
INTERRUPTED = (
    "interrupted (Ctrl-C): files already written are whole, the one being written was "
    "removed; the same command again resumes where a command can"
)


def _check_float_flags(typer_app: typer.Typer) -> None:
    """Every command of ``typer_app`` (and its groups) refuses NaN and infinite float
    flags with one line (:func:`catviz.core.values.finite_flags`)."""
    from catviz.core.values import finite_flags

    for info in typer_app.registered_commands:
        if info.callback is not None:
            info.callback = finite_flags(info.callback)
    for group in typer_app.registered_groups:
        if group.typer_instance is not None:
            _check_float_flags(group.typer_instance)


def main() -> None:
    """Console entry point: user errors are one line and exit code 2; Ctrl-C is one line
    and exit code 130."""
    # SIGTERM unwinds like Ctrl-C, so that viewers and servers catviz started are stopped.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    # Rerun's own log lines would repeat what catviz reports as its one error line (a
    # sink that stopped, a viewer gone); RUST_LOG=warn brings them back.
    os.environ.setdefault("RUST_LOG", "off")
    _check_float_flags(app)
    try:
        # Without standalone mode typer turns Ctrl-C into a returned 130, and a command's
        # own typer.Exit(code) into a returned code: both are exit codes, not results.
        code = app(standalone_mode=False)
    except ExitNowError as exc:
        # A library thread may be stuck (Rerun waiting for its dead sink, Ray joining a
        # cluster that never answers) and would hold the interpreter at exit: end now.
        err_console.print(f"[red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(EXIT_USER_ERROR)
    except CatvizError as exc:
        err_console.print(f"[red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
        sys.exit(EXIT_USER_ERROR)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except (typer.Abort, KeyboardInterrupt):
        err_console.print(INTERRUPTED, highlight=False, soft_wrap=True)
        sys.exit(EXIT_INTERRUPTED)
    except OSError as exc:
        if exc.errno not in WRITE_FAULTS:
            raise
        # Files are written through temporary files + rename, so the earlier state is
        # still in place; say which file could not be written and why.
        where = f"{escape(str(exc.filename))}: " if exc.filename else ""
        err_console.print(
            f"[red]error:[/] {where}cannot write ({exc.strerror}); free some "
            "space or choose another output folder",
            highlight=False,
            soft_wrap=True,
        )
        sys.exit(EXIT_USER_ERROR)
    except Exception as exc:
        import click

        # typer >= 0.29 raises its own vendored click's exceptions (typer.TyperException)
        usage = (click.exceptions.ClickException, getattr(typer, "TyperException", ()))
        if isinstance(exc, usage) and hasattr(exc, "show"):
            exc.show()
            sys.exit(EXIT_USER_ERROR)
        raise
    if code == EXIT_INTERRUPTED:
        err_console.print(INTERRUPTED, highlight=False, soft_wrap=True)
    if isinstance(code, int) and not isinstance(code, bool) and code != 0:
        sys.exit(code)
