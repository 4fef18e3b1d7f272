"""Where a replay's stream goes: one of save / spawn / connect / serve, opened, flushed
and served (the sink as setup / flush / teardown, like Rerun's ``script_helpers``)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

import rerun as rr

from catviz.core.errors import CatvizError, SinkError
from catviz.core.paths import check_output_file
from catviz.core.procs import start_group, stop_group
from catviz.io.bag import recording_name

APP_ID = "catviz"
SERVE_GRPC_PORT = 9876
SERVE_WEB_PORT = 9090
FLUSH_TIMEOUT_S = 60.0  # a viewer or server that went away must not hang the replay
SAVE_FLUSH_TIMEOUT_S = 20.0  # a local file that takes longer has stopped (a full disk)


@dataclass
class Sink:
    """Where the stream goes: exactly one of save / spawn / connect / serve."""

    kind: str  # "save" | "spawn" | "connect" | "serve"
    target: str | None = None  # file path for save, URL for connect


def has_display() -> bool:
    """Whether a native viewer window can open here."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def default_sink(path: Path) -> Sink:
    """Spawn a viewer when there is a display, else save ``<recording-name>.rrd`` here."""
    if has_display():
        return Sink("spawn")
    return Sink("save", f"{recording_name(path)}.rrd")


def _start_server(rec: rr.RecordingStream, blueprint) -> subprocess.Popen:
    """A gRPC + web viewer server bound to 127.0.0.1 only, fed by this recording stream.

    The SDK's own serve_grpc() listens on every interface; the ``rerun`` CLI takes --bind.
    """
    exe = shutil.which("rerun") or sys.executable
    args = [] if exe != sys.executable else ["-m", "rerun"]
    proc = start_group(
        [
            exe,
            *args,
            "--bind",
            "127.0.0.1",
            "--serve-web",
            "--port",
            str(SERVE_GRPC_PORT),
            "--web-viewer-port",
            str(SERVE_WEB_PORT),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(1.0)
        if proc.poll() is not None:
            raise CatvizError(
                f"could not start the Rerun server on 127.0.0.1:{SERVE_GRPC_PORT} "
                "(is another viewer using the port?)"
            )
        rec.connect_grpc(
            f"rerun+http://127.0.0.1:{SERVE_GRPC_PORT}/proxy", default_blueprint=blueprint
        )
    except BaseException:  # interrupted or failed while starting: leave nothing behind
        stop_group(proc)
        raise
    return proc


def _check_listening(url: str) -> None:
    """Fail fast when nothing listens at a --connect URL (the SDK would retry, then drop
    everything it logged with only a log line)."""
    parsed = urlparse(url)
    if parsed.scheme not in ("rerun", "rerun+http", "rerun+https") or not parsed.hostname:
        raise CatvizError(f"--connect {url!r}: expected rerun+http://HOST:PORT/proxy")
    port = parsed.port or SERVE_GRPC_PORT
    try:
        with socket.create_connection((parsed.hostname, port), timeout=3.0):
            pass
    except OSError as exc:
        raise CatvizError(
            f"--connect {url}: nothing answers at {parsed.hostname}:{port} ({exc.strerror or exc});"
            " start a viewer there (rerun) or use --save FILE.rrd"
        ) from None


def flush(rec: rr.RecordingStream, sink: Sink) -> None:
    """Wait (at most ``SAVE_FLUSH_TIMEOUT_S`` for a file, ``FLUSH_TIMEOUT_S`` for a
    viewer) until the sink has everything logged so far; a sink that stopped accepting
    data (a full disk, a file over its size limit, a viewer that went away) is a
    :class:`SinkError` (one line, the process ends) instead of a traceback or a hang."""
    timeout = SAVE_FLUSH_TIMEOUT_S if sink.kind == "save" else FLUSH_TIMEOUT_S
    try:
        rec.flush(timeout_sec=timeout)
    except RuntimeError as exc:
        where = f"--save {sink.target}" if sink.kind == "save" else f"the {sink.kind} sink"
        hint = (
            "is the disk full or the file too large for it?"
            if sink.kind == "save"
            else "did the viewer close?"
        )
        raise SinkError(f"{where}: writing stopped ({str(exc).splitlines()[0]}); {hint}") from None


def check_sink(sink: Sink) -> None:
    """What can be checked of a viewer sink before any work (loading the model takes
    seconds): a display for --spawn, something listening at a --connect URL."""
    if sink.kind == "spawn" and not has_display():
        raise CatvizError(
            "--spawn needs a display and none is set (DISPLAY/WAYLAND_DISPLAY);"
            " use --save FILE.rrd or --serve instead"
        )
    if sink.kind == "connect":
        _check_listening(sink.target or "")


def open_stream(
    sink: Sink, name: str, blueprint
) -> tuple[rr.RecordingStream, Path | None, subprocess.Popen | None]:
    """A recording stream connected to the sink; for "save", a temp file to rename at the end."""
    rec = rr.RecordingStream(APP_ID, recording_id=name)
    rec.send_recording_name(name)
    tmp: Path | None = None
    server = None
    if sink.kind == "save":
        final = check_output_file(Path(sink.target or f"{name}.rrd"), "--save")
        tmp = final.with_name(f".{final.name}.partial")
        rec.save(tmp, default_blueprint=blueprint)
    elif sink.kind == "spawn":
        check_sink(sink)
        try:
            rec.spawn(default_blueprint=blueprint)
        except Exception as exc:
            raise CatvizError(
                f"could not spawn the Rerun viewer ({exc}); use --save FILE.rrd"
            ) from None
    elif sink.kind == "connect":
        check_sink(sink)
        rec.connect_grpc(sink.target, default_blueprint=blueprint)
    elif sink.kind == "serve":
        server = _start_server(rec, blueprint)
    else:  # pragma: no cover - the CLI only builds the kinds above
        raise ValueError(sink.kind)
    return rec, tmp, server


def keep_serving(server: subprocess.Popen) -> None:
    """Block until Ctrl-C, so viewers can keep loading from the local server."""
    print(
        f"serving on http://127.0.0.1:{SERVE_WEB_PORT}/?url=rerun%2Bhttp://127.0.0.1:"
        f"{SERVE_GRPC_PORT}/proxy  (native: rerun --connect rerun+http://127.0.0.1:"
        f"{SERVE_GRPC_PORT}/proxy); Ctrl-C to stop"
    )
    try:
        server.wait()
    except KeyboardInterrupt:
        pass
    finally:
        stop_group(server)
