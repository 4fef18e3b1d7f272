"""Fault injection: the disk fills up (a file size limit) while catviz writes.

``RLIMIT_FSIZE`` in the child process makes every write past N bytes fail (EFBIG), as a
full disk does (ENOSPC), without root or a special file system. Outcomes (docs/faults.md):
exit 2 within seconds with one line, no ``.partial``/temporary file left behind, earlier
outputs untouched, and a label run resumes to the same result once there is room.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from catviz.labels.storage import read_index
from tests._flatworld import FlatWorld, write_flat_bag

TIMEOUT_S = 120


def catviz_limited(
    limit_bytes: int | None, *args: str, cwd: Path
) -> tuple[subprocess.CompletedProcess, float]:
    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of being killed
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "catviz.cli", *args],
        cwd=cwd,
        preexec_fn=None if limit_bytes is None else limit,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        env={**os.environ, "COLUMNS": "200"},
    )
    return proc, time.perf_counter() - t0


def one_line(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    return lines[0]


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("b") / "run.bag"
    write_flat_bag(path, "ros1", n_frames=40, world=FlatWorld(width=160, height=120))
    return path


def test_replay_save_on_a_full_disk_ends_in_one_line_and_leaves_nothing(bag, tmp_path):
    (tmp_path / "run.rrd").write_bytes(b"an earlier recording")
    proc, seconds = catviz_limited(
        50_000, "replay", str(bag), "--save", "run.rrd", "-q", "--no-model", cwd=tmp_path
    )
    line = one_line(proc)
    assert "--save run.rrd: writing stopped" in line and "disk full" in line
    assert seconds < 60
    assert (tmp_path / "run.rrd").read_bytes() == b"an earlier recording"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]


def test_label_on_a_full_disk_stops_cleanly_and_resumes_to_the_same_labels(bag, tmp_path):
    full = tmp_path / "full"
    proc, _ = catviz_limited(3_000, "label", str(bag), "--out", str(full), cwd=tmp_path)
    assert "cannot write (File too large)" in one_line(proc)
    assert not list(full.rglob("*.tmp"))  # temporary files of atomic writes are gone
    proc, _ = catviz_limited(None, "label", str(bag), "--out", str(full), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    clean = tmp_path / "clean"
    proc, _ = catviz_limited(None, "label", str(bag), "--out", str(clean), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    a, b = read_index(full), read_index(clean)
    assert a.keys() == b.keys() and len(a) > 0
    for stamp in a:
        assert (full / a[stamp].mask).read_bytes() == (clean / b[stamp].mask).read_bytes()


def test_review_export_on_a_full_disk_leaves_no_partial_folder(tmp_path):
    """The disk fills up after the first flagged frame: one line, and the review folder
    is absent, not a set of frames without its review.json (each file was atomic, the
    set was not); with room again, the same export is whole."""
    import hashlib

    from catviz.labels.backends import ClassicBackend
    from catviz.labels.health import HealthThresholds
    from catviz.labels.labeler import label_recording
    from catviz.labels.review import export_review
    from catviz.profiles import get_profile

    write_flat_bag(tmp_path / "flat", n_frames=4)
    labels = tmp_path / "labels"
    everything = HealthThresholds(min_confidence=0.0, min_iou=0.999)  # flag every frame
    label_recording(
        tmp_path / "flat",
        labels,
        ClassicBackend(),
        profile=get_profile("wheeled"),
        thresholds=everything,
    )
    clean = tmp_path / "clean"
    export_review(labels, clean)

    def files(folder: Path) -> dict[str, str]:
        return {
            str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != "review.json"  # it names the folder
        }

    frames = sorted(d for d in clean.iterdir() if d.is_dir())
    limit = max(p.stat().st_size for p in frames[0].iterdir())  # the first frame fits
    later = [p for d in frames[1:] for p in d.iterdir() if p.stat().st_size > limit]
    assert later, "every later frame fits under the first one's largest file"

    out = tmp_path / "review"
    proc, _ = catviz_limited(
        limit, "review", "export", str(labels), "--out", str(out), cwd=tmp_path
    )
    assert "cannot write (File too large)" in one_line(proc)
    assert not out.exists()
    export_review(labels, out)
    assert files(out) == files(clean)


def test_files_written_atomically_get_the_usual_permissions(tmp_path):
    from catviz.core.atomic import atomic_write_text

    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "x.json", "{}")
    finally:
        os.umask(old)
    assert (tmp_path / "x.json").stat().st_mode & 0o777 == 0o644


# A child that saves a tiny checkpoint and a training state over ``sys.argv[1]`` and
# prints what each save raised (train's outputs on a full disk).
_SAVE_UNDER_LIMIT = """
import json, sys, torch
from pathlib import Path
from catviz.core.atomic import atomic_save_safetensors
from catviz.cat.presets import save_untrained
from tests.faults.test_fault_writers import tiny_preset

out = {}
for what, save in (
    ("checkpoint", lambda: save_untrained(Path(sys.argv[1]), tiny_preset(), seed=4)),
    ("state", lambda: atomic_save_safetensors(
        Path(sys.argv[1]) / "state.safetensors", {"w": torch.ones(50_000)})),
):
    try:
        save()
        out[what] = None
    except BaseException as exc:
        out[what] = [type(exc).__name__, getattr(exc, "errno", None),
                     getattr(exc, "filename", None)]
print(json.dumps(out))
"""


def tiny_preset():
    from catviz.cat.model import CATConfig
    from catviz.cat.presets import Preset
    from catviz.perception.encoders import EncoderConfig
    from catviz.perception.segmenter import SegmenterConfig
    from catviz.profiles import load_profiles

    cat = CATConfig(
        enc_dim=16, fused_dim=16, feat_dim=8, grid=4, decoder_channels=(16, 8, 8, 8), spade_hidden=8
    )
    return Preset(
        cat=cat.with_profiles(load_profiles()),
        encoder=EncoderConfig(kind="lite", lite_dim=16, lite_widths=(8, 8, 16), image_size=64),
        segmenter=SegmenterConfig(kind="lite", image_size=64, lite_widths=(8, 8, 8)),
    )


def test_train_outputs_on_a_full_disk_are_an_os_error_naming_the_file(tmp_path):
    """safetensors' file writer reported a full disk as a ``SafetensorError`` (a traceback
    from train); now every tensor file is an atomic write whose failure is an ``OSError``
    naming the file, which ``cli.main`` prints as one line. The checkpoint already there
    is unchanged and still loads; no temporary file is left."""
    import hashlib
    import json

    from catviz.cat.checkpoint import from_pretrained
    from catviz.cat.presets import save_untrained

    ckpt = save_untrained(tmp_path / "ckpt", tiny_preset(), seed=3)

    def files() -> dict[str, str]:
        return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in ckpt.iterdir()}

    before = files()
    limit = 20_000  # bytes: below the tiny model's weights (~100 kB) and the state
    assert (ckpt / "model.safetensors").stat().st_size > limit

    def limited() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = subprocess.run(
        [sys.executable, "-c", _SAVE_UNDER_LIMIT, str(ckpt)],
        cwd=Path(__file__).parents[2],
        preexec_fn=limited,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["checkpoint"] == ["OSError", 27, str(ckpt / "model.safetensors")], got
    assert got["state"] == ["OSError", 27, str(ckpt / "state.safetensors")], got
    assert files() == before  # no temporary file, nothing replaced
    from_pretrained(ckpt)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_listening(port: int, timeout_s: float = 20.0) -> None:
    import socket

    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.1)
    raise AssertionError(f"nothing listens on {port}")


def test_a_viewer_killed_mid_replay_ends_it_in_one_line_within_seconds(tmp_path_factory):
    """A real Rerun gRPC server (rerun --serve-grpc) fed by replay --connect is killed with
    SIGKILL mid-replay: the replay ends with exit 2 and one line naming the sink, within
    seconds, instead of a hang or a traceback."""
    root = tmp_path_factory.mktemp("connect")
    long_bag = root / "long"
    write_flat_bag(long_bag, "mcap", n_frames=900, world=FlatWorld(width=640, height=480, fx=500.0))
    port = _free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "rerun", "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        _wait_listening(port)
        replay = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "catviz.cli",
                "replay",
                str(long_bag),
                "--no-model",
                "--connect",
                f"rerun+http://127.0.0.1:{port}/proxy",
                "-q",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        time.sleep(3.0)
        assert replay.poll() is None, "the replay ended before the viewer was killed"
        os.killpg(server.pid, signal.SIGKILL)
        killed = time.monotonic()
        out, err = replay.communicate(timeout=90)
        took = time.monotonic() - killed
    finally:
        if server.poll() is None:
            os.killpg(server.pid, signal.SIGKILL)
    assert replay.returncode == 2, (out, err)
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "the connect sink: writing stopped" in lines[0], err
    assert took < 25, f"took {took:.0f} s after the viewer died"
