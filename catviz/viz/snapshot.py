"""``catviz snapshot``: render a saved .rrd at one frame, with its blueprint, to a PNG.

Runs Rerun's own viewer headless (no window), bound to 127.0.0.1, drives its time cursor
to the frame and asks it for a screenshot. Rendering needs a Vulkan driver; on a machine
without a GPU, Debian's ``mesa-vulkan-drivers`` (lavapipe, a CPU rasteriser) is enough.
The command hands its flags over as a :class:`SnapshotRequest` to :func:`run_snapshot`.
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from catviz.core.errors import CatvizError
from catviz.core.paths import check_output_file
from catviz.core.procs import start_group, stop_group
from catviz.viz.paths import TIMELINE_FRAME

ICD_GLOBS = ("/usr/share/vulkan/icd.d/*.json", "/etc/vulkan/icd.d/*.json")
START_TIMEOUT_S = 30.0
LOAD_TIMEOUT_S = 60.0
SETTLE_S = 1.0  # let the viewer fetch the chunks of the new time before painting
WINDOW_SIZE = "1920x1080"


def vulkan_driver_present() -> bool:
    """Whether any Vulkan ICD (driver manifest) is installed, or one is named explicitly."""
    if os.environ.get("VK_ICD_FILENAMES") or os.environ.get("VK_DRIVER_FILES"):
        return True
    return any(glob.glob(g) for g in ICD_GLOBS)


NO_DRIVER = (
    "no Vulkan driver found: the headless viewer needs one to render; on Debian/Ubuntu "
    "install a CPU one with: apt-get install mesa-vulkan-drivers"
)


@dataclass(frozen=True, kw_only=True)
class SnapshotRequest:
    """``catviz snapshot``'s flags: ``frame`` a sequence number on the ``frame`` timeline
    (the recording's own frame numbers, from 0), ``views`` the names of views that also
    get a PNG each. The frame number is checked when it is made; the files, by
    :func:`run_snapshot` before the viewer starts."""

    recording: Path
    frame: int = 0
    out: Path = Path("snapshot.png")
    views: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.frame < 0:
            raise CatvizError(f"--frame {self.frame}: frames are numbered from 0")


def run_snapshot(req: SnapshotRequest) -> dict[str, Path]:
    """``catviz snapshot``: check ``req.out`` (not the recording itself), write the PNGs
    (:func:`snapshot`) and say each one's path; returns them by view."""
    from rich.console import Console

    check_output_file(req.out, "--out", [req.recording])
    written = snapshot(req.recording, req.frame, req.out, list(req.views))
    console = Console()
    for name, path in written.items():
        console.print(f"wrote {path} ({name})", highlight=False)
    return written


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rerun_command() -> list[str]:
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    return [exe] if Path(exe).exists() else [sys.executable, "-m", "rerun"]


def snapshot(
    rrd: Path, frame: int, out: Path, view_names: list[str] | None = None
) -> dict[str, Path]:
    """Write a PNG of ``rrd`` at sequence ``frame`` on the ``frame`` timeline to ``out``.

    ``view_names``: also write one PNG per named view (``out`` with ``.<view>.png``).
    Returns what was written. Files are written under a temporary name and renamed.
    """
    from rerun.experimental import ViewerClient

    rrd, out = Path(rrd).resolve(), Path(out).resolve()
    if not rrd.is_file():
        raise CatvizError(f"recording not found: {rrd}")
    if not out.parent.is_dir():
        raise CatvizError(f"--out {out}: folder {out.parent} does not exist")
    if not vulkan_driver_present():
        raise CatvizError(NO_DRIVER)
    port = _free_port()
    proc = start_group(
        [
            *_rerun_command(),
            "--headless",
            "--bind",
            "127.0.0.1",
            "--port",
            str(port),
            "--hide-welcome-screen",
            "--window-size",
            WINDOW_SIZE,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "XDG_RUNTIME_DIR": os.environ.get("XDG_RUNTIME_DIR", "/tmp")},
    )
    try:
        viewer = _connect(ViewerClient, port, proc)
        viewer.open([str(rrd)])
        state = _wait_loaded(viewer)
        _check_frame(state, frame, rrd)
        viewer.set_time(TIMELINE_FRAME, sequence=frame, play_state="paused")
        time.sleep(SETTLE_S)
        written = {"viewer": _screenshot(viewer, out)}
        views = {v.name: v.view_id for v in state.views}
        for name in view_names or []:
            if name not in views:
                raise CatvizError(f"{rrd}: no view named {name!r} (views: {', '.join(views)})")
            safe = "".join(ch if ch.isalnum() else "_" for ch in name)
            written[name] = _screenshot(viewer, out.with_suffix(f".{safe}.png"), views[name])
        return written
    finally:
        stop_group(proc)


def _connect(client_cls, port: int, proc: subprocess.Popen):
    deadline = time.time() + START_TIMEOUT_S
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    while time.time() < deadline:
        if proc.poll() is not None:
            err = (proc.stderr.read() if proc.stderr else "").strip().splitlines()
            last = err[-1] if err else f"exit code {proc.returncode}"
            raise CatvizError(f"the headless Rerun viewer did not start ({last}); {NO_DRIVER}")
        try:
            viewer = client_cls.connect(url)
            viewer.get_state()
            return viewer
        except Exception:
            time.sleep(0.3)
    raise CatvizError(f"the headless Rerun viewer did not answer on 127.0.0.1:{port}")


def _wait_loaded(viewer):
    deadline = time.time() + LOAD_TIMEOUT_S
    state = viewer.get_state()
    while (state.loading or not state.recordings) and time.time() < deadline:
        time.sleep(0.3)
        state = viewer.get_state()
    return state


def _check_frame(state, frame: int, rrd: Path) -> None:
    for recording in state.recordings:
        for timeline in recording.timelines:
            if timeline.name == TIMELINE_FRAME:
                if not timeline.start <= frame <= timeline.end:
                    raise CatvizError(
                        f"{rrd}: --frame {frame} is outside the recording "
                        f"(frames {timeline.start}..{timeline.end})"
                    )
                return
    raise CatvizError(f"{rrd}: no '{TIMELINE_FRAME}' timeline (not a catviz replay?)")


def _screenshot(viewer, out: Path, view_id=None) -> Path:
    tmp = out.with_name(f".{out.stem}.partial.png")
    viewer.save_screenshot(str(tmp), view_id=view_id)
    if not tmp.is_file():
        raise CatvizError(f"the viewer did not write a screenshot to {tmp}")
    os.replace(tmp, out)
    return out
