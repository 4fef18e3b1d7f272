"""Fault injection: the disk fills up (a file size limit) while catviz writes.

``RLIMIT_FSIZE`` in the child process makes every write past N bytes fail (EFBIG), as a
full disk does (ENOSPC), without root or a special file system. Outcomes (docs/faults.md):
exit 2 within seconds with one line, no ``.partial``/temporary file left behind, earlier
outputs untouched, and a label run resumes to the same result once there is room.
"""

from __future__ import annotations

import contextlib
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from catviz.labels.storage import read_index
from tests._cli import catviz, catviz_argv, catviz_process
from tests._flatworld import FlatWorld, write_flat_bag

TIMEOUT_S = 120


def catviz_limited(
    limit_bytes: int | None, *args: str, cwd: Path, timeout_s: float = TIMEOUT_S
) -> tuple[subprocess.CompletedProcess, float]:
    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of being killed
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    env = {**os.environ, "COLUMNS": "200"}
    t0 = time.perf_counter()
    if limit_bytes is None:  # in this process (tests/_cli.py)
        proc = catviz(*args, cwd=cwd, env=env)
    else:  # the limit is the process's own: a fresh one
        proc = catviz_process(*args, cwd=cwd, env=env, timeout=timeout_s, preexec_fn=limit)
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


def _hashes(folder: Path) -> dict[str, str]:
    """sha256 of each file directly in ``folder`` (an output set and its manifest)."""
    import hashlib

    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.iterdir())
        if p.is_file()
    }


def _no_staging_left(out: Path, name: str) -> None:
    left = [p.name for p in out.iterdir() if p.name.startswith(f".{name}.")]
    assert left == [], left  # no staging folder, no commit folder, no lock file


EVAL_ROOT = Path(__file__).parents[2]
EVAL_RUN = EVAL_ROOT / "recordings" / "rocky-passage_wheeled"
SLOW_S = 900  # a whole eval or drive under a shared machine's load


def test_eval_on_a_full_disk_leaves_the_earlier_set_whole_and_no_partial_one(tmp_path):
    """The disk fills up after eval wrote its tables and metrics.json, at the constant
    map (written last, ~400 kB): one line naming ``constant_map.npy`` in ``--out``; the
    earlier run's set is byte-for-byte what it was and still verifies against its
    manifest, with none of the new tables mixed in (before: the new tables beside the old
    metrics.json, a set that looked complete). With room again the rerun resumes from
    ``.parts`` and commits the new set whole."""
    import numpy as np

    from catviz.core.atomic import check_output_set

    prior = tmp_path / "prior.npy"
    np.save(prior, np.full((224, 224), 0.5))  # the constant map: 224 x 224 float64
    out = tmp_path / "results"
    args = ["eval", str(EVAL_RUN), "--no-baselines", "--prior", str(prior), "--no-progress"]
    first, _ = catviz_limited(
        None, *args, "--every", "40", "--out", str(out), cwd=tmp_path, timeout_s=SLOW_S
    )
    assert first.returncode == 0, first.stderr
    earlier = _hashes(out)
    assert {"table2.md", "metrics.json", "constant_map.npy", "eval.manifest.json"} <= set(earlier)
    check_output_set(out, "eval")
    limit = 100_000  # bytes: over every table and metrics.json, under the constant map
    sizes = {p.name: p.stat().st_size for p in out.iterdir() if p.is_file()}
    assert sizes.pop("constant_map.npy") > limit > max(sizes.values()), sizes

    proc, _ = catviz_limited(
        limit, *args, "--every", "30", "--out", str(out), cwd=tmp_path, timeout_s=SLOW_S
    )
    line = one_line(proc)
    assert f"{out / 'constant_map.npy'}: cannot write (File too large)" in line, line
    assert _hashes(out) == earlier  # the earlier set, whole; nothing of the new one
    check_output_set(out, "eval")
    _no_staging_left(out, "eval")
    assert list((out / ".parts").iterdir())  # the evaluated recording is kept for a rerun

    again, _ = catviz_limited(
        None, *args, "--every", "30", "--out", str(out), cwd=tmp_path, timeout_s=SLOW_S
    )
    assert again.returncode == 0, again.stderr
    assert "resuming: 1 of 1 recordings already evaluated" in again.stderr
    data = check_output_set(out, "eval")
    assert _hashes(out)["metrics.json"] != earlier["metrics.json"]  # the new run's
    assert set(data["files"]) == set(earlier) - {"eval.manifest.json"}
    assert not (out / ".parts").exists()
    _no_staging_left(out, "eval")


def test_drive_trials_on_a_full_disk_leave_the_earlier_set_whole(tmp_path):
    """``drive --trials`` writes trials.md, .csv, .json and trials-runs.json as one set;
    the disk fills up at trials.json, after trials.md and trials.csv were written: one
    line naming it, the earlier set unchanged and verifying, the driven trials' records
    kept in runs/ so that a rerun with room drives nothing again and commits the set."""
    from catviz.core.atomic import check_output_set

    out = tmp_path / "trials"
    args = ["drive", "--trials", "--scenes", "flat", "--layouts", "1", "--seed", "0"]
    args += ["--maps", "gt", "--pursuit-maps", "gt", "--out", str(out), "--no-progress"]
    first, _ = catviz_limited(None, *args, "--timeout", "0.6", cwd=tmp_path, timeout_s=SLOW_S)
    assert first.returncode == 0, first.stderr
    earlier = _hashes(out)
    check_output_set(out, "trials")
    sizes = {p.name: p.stat().st_size for p in out.iterdir() if p.is_file()}
    limit = (sizes["trials.md"] + sizes["trials.json"]) // 2
    assert sizes["trials.md"] < limit < sizes["trials.json"], sizes
    assert max(p.stat().st_size for p in (out / "runs").iterdir()) < limit

    proc, _ = catviz_limited(limit, *args, "--timeout", "0.8", cwd=tmp_path, timeout_s=SLOW_S)
    line = one_line(proc)
    assert f"{out / 'trials.json'}: cannot write (File too large)" in line, line
    assert {k: v for k, v in _hashes(out).items() if k != "starts.json"} == {
        k: v for k, v in earlier.items() if k != "starts.json"
    }
    check_output_set(out, "trials")
    _no_staging_left(out, "trials")

    again, _ = catviz_limited(None, *args, "--timeout", "0.8", cwd=tmp_path, timeout_s=SLOW_S)
    assert again.returncode == 0, again.stderr
    assert "4 trials: 4 kept" in again.stdout, again.stdout
    check_output_set(out, "trials")
    assert _hashes(out)["trials-runs.json"] != earlier["trials-runs.json"]  # the 0.8 s run
    _no_staging_left(out, "trials")


# A child that commits a second output set into ``sys.argv[1]`` and is killed (SIGKILL,
# by itself) at the first rename of the commit, after the earlier manifest is removed.
_KILLED_MID_COMMIT = """
import os, signal, sys
from pathlib import Path
import catviz.core.atomic as atomic

out = Path(sys.argv[1])
real_replace = os.replace
def replace(src, dst):
    if Path(src).parent.name == ".runs.commit":  # the first file leaving the commit folder
        os.kill(os.getpid(), signal.SIGKILL)
    real_replace(src, dst)
atomic.os.replace = replace
with atomic.output_set(out, "runs") as staged:
    (staged / "a.txt").write_text("second a")
    (staged / "b.txt").write_text("second b")
"""


def test_an_output_set_killed_mid_commit_reads_incomplete_until_rolled_forward(tmp_path):
    """A writer SIGKILLed between its commit point and its last rename: the set has no
    manifest and :func:`check_output_set` says the write was interrupted (never a mix of
    old and new that verifies); the next writer, or ``recover_output_set``, finishes the
    commit from the files that were all on disk, and drops the earlier set's file that
    the new set does not have."""
    from catviz.core.atomic import check_output_set, output_set, recover_output_set
    from catviz.core.errors import CatvizError

    out = tmp_path / "out"
    with output_set(out, "runs") as staged:
        for name in ("a.txt", "b.txt", "old.txt"):
            (staged / name).write_text(f"first {name[0]}")
    assert set(check_output_set(out, "runs")["files"]) == {"a.txt", "b.txt", "old.txt"}

    proc = subprocess.run(
        [sys.executable, "-c", _KILLED_MID_COMMIT, str(out)],
        cwd=Path(__file__).parents[2],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert not (out / "runs.manifest.json").exists()
    with pytest.raises(CatvizError, match="was interrupted; run the command again"):
        check_output_set(out, "runs")
    recover_output_set(out, "runs")
    data = check_output_set(out, "runs")
    assert set(data["files"]) == {"a.txt", "b.txt"}
    assert (out / "a.txt").read_text() == "second a" and not (out / "old.txt").exists()
    _no_staging_left(out, "runs")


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
    """A free loopback port below the kernel's ephemeral range. One from that range (what
    binding port 0 gives) could be taken meanwhile by any outgoing connection or by a Ray
    of another test on this machine, and a connect to it while nothing listens can meet
    itself (TCP self-connect) and pass for a listening server: the test then saw
    "Connection refused" at --connect once the impostor was gone."""
    import random
    import socket

    try:
        low = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        low = 32768
    rng = random.Random(os.getpid() ^ time.time_ns())
    for _ in range(200):
        port = rng.randrange(20000, max(low, 20001))
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        return port
    raise AssertionError("no free port below the ephemeral range")


def _wait_listening(port: int, server: subprocess.Popen, timeout_s: float = 60.0) -> None:
    """Until ``server`` listens on ``port``: a connection that is not a self-connect,
    while the server still runs (one that could not bind has exited)."""
    import socket

    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        assert server.poll() is None, f"the Rerun server exited ({server.returncode})"
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=1.0) as s:
                if s.getsockname() != s.getpeername():
                    return
        except OSError:
            pass
        time.sleep(0.1)
    raise AssertionError(f"nothing listens on {port}")


def _connections(pid: int, port: int) -> set[str]:
    """Inodes of the established TCP connections process ``pid`` holds to ``port``
    (its fds in /proc/PID/fd against the kernel's /proc/net/tcp tables)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with contextlib.suppress(OSError):
            target = os.readlink(fd)
            if target.startswith("socket:["):
                inodes.add(target[len("socket:[") : -1])
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with contextlib.suppress(OSError):
            for row in Path(table).read_text().splitlines()[1:]:
                f = row.split()
                established = f[3] == "01"
                if established and int(f[2].rsplit(":", 1)[1], 16) == port and f[9] in inodes:
                    found.add(f[9])
    return found


def _wait_streaming(proc: subprocess.Popen, port: int, timeout_s: float = 240.0) -> None:
    """Until ``proc`` holds one connection to ``port`` for a second (the SDK's gRPC
    stream, not replay's connect check, which closes at once)."""
    t0 = time.monotonic()
    seen: dict[str, float] = {}
    while time.monotonic() - t0 < timeout_s:
        assert proc.poll() is None, proc.communicate()
        now = time.monotonic()
        live = _connections(proc.pid, port)
        seen = {i: seen.get(i, now) for i in live}
        if any(now - since >= 1.0 for since in seen.values()):
            return
        time.sleep(0.1)
    raise AssertionError(f"the replay did not connect to port {port} in {timeout_s:.0f} s")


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
        _wait_listening(port, server)
        replay = subprocess.Popen(
            catviz_argv(
                "replay",
                long_bag,
                "--no-model",
                "--connect",
                f"rerun+http://127.0.0.1:{port}/proxy",
                "-q",
            ),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        # Killed once the replay streams to it: a fixed wait (3 s) killed it, at load 10,
        # before the replay had even connected ("nothing answers", not this fault).
        _wait_streaming(replay, port)
        assert replay.poll() is None, "the replay ended before the viewer was killed"
        assert server.poll() is None, "the Rerun server ended before it was killed"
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
