"""Replay whole recordings into .rrd files and read them back with Rerun's reader."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pytest
from _rrd import rows_per_entity, timeline_values

from catviz.config import ReplayConfig, load_config
from catviz.core.assets import STREET_CHECKPOINT, trained_checkpoint
from catviz.core.errors import CatvizError
from catviz.replay import Sink, replay_checkpoint, run_replay
from tests._cli import catviz, catviz_argv
from tests._flatworld import FlatWorld, write_flat_bag

N = 12
PER_FRAME = [
    "/camera",
    "/camera/rgb",
    "/camera/depth",
    "/camera/trajectory/path_visible",
    "/camera/trajectory/path_occluded",
    "/camera/trajectory/footprint",
    "/world/trajectory/future",
    "/world/trajectory/past",
    "/world/robot",
    "/health/sync/depth_offset_ms",
    "/health/tf/pose_ok",
    "/health/trajectory/visible_fraction",
]
STATIC = ["/camera", "/world", "/world/trajectory/recorded", "/camera/trajectory/footprint"]


def bag_path(tmp_path: Path, storage: str) -> Path:
    return tmp_path / ("run.bag" if storage == "ros1" else "run")


@pytest.mark.parametrize("storage", ["ros1", "sqlite3", "mcap"])
def test_replay_every_storage_one_row_per_frame(tmp_path, storage):
    bag = bag_path(tmp_path, storage)
    write_flat_bag(bag, storage, n_frames=N, world=FlatWorld(wall_distance_m=3.0))
    out = tmp_path / "out.rrd"
    stats = run_replay(bag, ReplayConfig(), Sink("save", str(out)), show_progress=False).stats
    assert stats.frames_read == stats.frames_shown == stats.frames_synced == N
    assert not stats.skipped and not stats.warnings
    temporal, static = rows_per_entity(out)
    for entity in PER_FRAME:
        assert temporal[entity] == N, (entity, temporal[entity])
    for entity in STATIC:
        assert static[entity] >= 1, entity
    assert not list(tmp_path.glob(".*partial")), "temp file left behind"


def test_replay_selects_time_range_and_every(tmp_path):
    bag = bag_path(tmp_path, "mcap")
    write_flat_bag(bag, "mcap", n_frames=30)  # 10 Hz, poses start with the images
    out = tmp_path / "sel.rrd"
    stats = run_replay(
        bag,
        ReplayConfig(),
        Sink("save", str(out)),
        start_s=0.95,
        end_s=2.05,
        every=2,
        show_progress=False,
    ).stats
    # stamps 1.0 .. 2.0 s → 11 images, every 2nd → 6
    assert stats.frames_read == 11
    assert stats.frames_shown == 6
    assert rows_per_entity(out)[0]["/camera/rgb"] == 6
    # the frame timeline keeps the recording's numbers: images 10, 12, ... 20 of the bag
    assert timeline_values(out, "/camera/rgb") == [10, 12, 14, 16, 18, 20]


def count_opens(monkeypatch) -> dict[str, int]:
    """Count rosbags' real opens and closes of a recording (each still runs)."""
    from rosbags.highlevel import AnyReader

    counts = {"open": 0, "close": 0}
    real_open, real_close = AnyReader.open, AnyReader.close

    def counted(real, key):
        def call(self):
            counts[key] += 1
            return real(self)

        return call

    monkeypatch.setattr(AnyReader, "open", counted(real_open, "open"))
    monkeypatch.setattr(AnyReader, "close", counted(real_close, "close"))
    return counts


def test_replay_opens_the_bag_once_for_the_index_and_the_frames(tmp_path, monkeypatch):
    bag = bag_path(tmp_path, "mcap")
    write_flat_bag(bag, "mcap", n_frames=30)
    counts = count_opens(monkeypatch)
    out = tmp_path / "once.rrd"
    stats = run_replay(
        bag, ReplayConfig(), Sink("save", str(out)), start_s=0.95, end_s=2.05, show_progress=False
    ).stats
    # the same frames as with two opens: the index pass left the reader as it found it
    assert (stats.frames_read, stats.frames_synced) == (11, 11)
    assert timeline_values(out, "/camera/rgb") == list(range(10, 21))
    assert counts == {"open": 1, "close": 1}
    # and closed when the replay fails after the index, here for want of intrinsics
    write_flat_bag(tmp_path / "nocam", "mcap", n_frames=4, with_camera_info=False)
    with pytest.raises(CatvizError, match="--intrinsics"):
        run_replay(tmp_path / "nocam", ReplayConfig(), Sink("save", str(out)), show_progress=False)
    assert counts == {"open": 2, "close": 2}


def test_replay_without_camera_info_needs_intrinsics(tmp_path):
    bag = bag_path(tmp_path, "mcap")
    write_flat_bag(bag, "mcap", n_frames=4, with_camera_info=False)
    config = ReplayConfig(intrinsics="250,250,160,120")
    out = tmp_path / "k.rrd"
    stats = run_replay(bag, config, Sink("save", str(out)), show_progress=False).stats
    assert stats.frames_shown == 4


def test_raw_image_and_pose_stamped_and_tf_pose(tmp_path):
    for i, (color, pose) in enumerate([("bgr8", "pose"), ("rgb8", "tf")]):
        bag = tmp_path / f"b{i}"
        write_flat_bag(bag, "sqlite3", n_frames=5, color=color, pose=pose, depth="compressed16")
        stats = run_replay(
            bag, ReplayConfig(), Sink("save", str(tmp_path / f"{i}.rrd")), show_progress=False
        ).stats
        assert stats.frames_synced == 5, (color, pose, stats)


def test_cli_replay_prints_summary_and_how_to_open(tmp_path):
    bag = bag_path(tmp_path, "mcap")
    write_flat_bag(bag, "mcap", n_frames=5)
    proc = catviz(
        "replay",
        bag,
        "-q",
        "--threads",
        "2",
        "--no-model",
        cwd=tmp_path,
        env={"PATH": "/usr/bin:/bin", "COLUMNS": "120"},
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "run.rrd").is_file()  # default sink: <recording-name>.rrd here
    assert "frames read" in proc.stdout and "5" in proc.stdout
    assert "rerun run.rrd" in proc.stdout
    assert "--bind 127.0.0.1 --serve-web" in proc.stdout
    temporal, _ = rows_per_entity(tmp_path / "run.rrd")
    assert temporal["/camera/rgb"] == 5 and not any(e.startswith("/profiles") for e in temporal)


def test_config_file_overrides_defaults_and_flags_override_the_file(tmp_path):
    bag = bag_path(tmp_path, "mcap")
    write_flat_bag(bag, "mcap", n_frames=6)
    cfg = tmp_path / "catviz.toml"
    cfg.write_text(
        'profile = "atv"\n[sync]\ndepth_tolerance_s = 0.0\n[trajectory]\nhorizon_s = 2.0\n'
    )
    config = load_config(cfg)
    assert config.profile == "atv" and config.trajectory.horizon_s == 2.0
    # zero tolerance still matches depth recorded at the same stamp
    stats = run_replay(
        bag, config, Sink("save", str(tmp_path / "c.rrd")), show_progress=False
    ).stats
    assert stats.frames_synced == 6
    cfg.write_text("[sync]\ndepth_tolerance = 1\n")
    with pytest.raises(CatvizError, match="unknown key 'depth_tolerance'"):
        load_config(cfg)
    proc = catviz("replay", bag, "-q", "--config", cfg)
    assert proc.returncode == 2 and "unknown key" in proc.stderr


@pytest.mark.parametrize("storage", ["ros1", "sqlite3", "mcap"])
def test_info_lists_topics_and_the_choice(tmp_path, storage):
    bag = bag_path(tmp_path, storage)
    write_flat_bag(bag, storage, n_frames=5)
    proc = catviz("info", bag, env={"PATH": "/usr/bin:/bin", "COLUMNS": "200"})
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    for needle in (
        "/camera/color/image_raw/compressed",
        "colour",
        "depth",
        "camera_info",
        "nav_msgs/msg/Odometry",
        "10.0",
        "rgb: the only colour image topic",
    ):
        assert needle in out, needle


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp) listening on ``port``."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            if state == "0A" and int(local.rsplit(":", 1)[1], 16) == port:
                out.append(local.rsplit(":", 1)[0])
    return out


def test_serve_binds_to_localhost_only(tmp_path):
    from catviz.replay import SERVE_GRPC_PORT, SERVE_WEB_PORT

    if _listening(SERVE_GRPC_PORT) or _listening(SERVE_WEB_PORT):
        pytest.skip("Rerun's default ports are in use on this machine")
    bag = bag_path(tmp_path, "mcap")
    write_flat_bag(bag, "mcap", n_frames=3)
    proc = subprocess.Popen(
        catviz_argv("replay", bag, "--serve", "-q", "--no-model"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not _listening(SERVE_WEB_PORT):
            time.sleep(0.2)
        addrs = _listening(SERVE_GRPC_PORT) + _listening(SERVE_WEB_PORT)
        assert addrs, "server did not start"
        assert set(addrs) == {"0100007F"}, addrs  # 127.0.0.1 only, nothing on 0.0.0.0
    finally:
        proc.send_signal(signal.SIGTERM)  # catviz alone: it must stop its server itself
        proc.wait(timeout=30)
    deadline = time.time() + 15
    while time.time() < deadline and _listening(SERVE_WEB_PORT):
        time.sleep(0.2)
    assert not _listening(SERVE_GRPC_PORT) and not _listening(SERVE_WEB_PORT), "server left"


def test_connect_streams_into_a_running_server(tmp_path):
    import socket

    from catviz.core.procs import start_group, stop_group
    from catviz.viz.snapshot import _rerun_command

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = start_group(
        [*_rerun_command(), "--bind", "127.0.0.1", "--serve-grpc", "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.time() + 30
        while time.time() < deadline and not _listening(port):
            time.sleep(0.2)
        bag = bag_path(tmp_path, "mcap")
        write_flat_bag(bag, "mcap", n_frames=3)
        proc = catviz(
            "replay", bag, "-q", "--no-model", "--connect", f"rerun+http://127.0.0.1:{port}/proxy"
        )
        assert proc.returncode == 0, proc.stderr
        assert "frames shown" in proc.stdout and "ERROR" not in proc.stderr
    finally:
        stop_group(server)


def test_replay_runs_the_shipped_model_unless_told_otherwise(tmp_path):
    shipped = trained_checkpoint()
    # a checkout has the model trained with the real street: it is the default
    assert shipped == STREET_CHECKPOINT, "the checkout's model/cat-lite-street is trained"
    assert replay_checkpoint(None, False, []) == (shipped, None)
    mine = tmp_path / "mine"
    assert replay_checkpoint(mine, False, ["--checkpoint"]) == (mine, None)
    assert replay_checkpoint(None, True, []) == (None, None)
    with pytest.raises(CatvizError, match="--no-model replays without the model: drop --plan"):
        replay_checkpoint(None, True, ["--plan"])
    # a shipped folder without trained weights: a note, or an error when a flag needs it
    untrained = tmp_path / "untrained"
    untrained.mkdir()
    (untrained / "config.json").write_text('{"provenance": {"trained": false}}')
    checkpoint, note = replay_checkpoint(None, False, [], shipped=untrained)
    assert checkpoint is None and note is not None and "replaying without the model" in note
    with pytest.raises(CatvizError, match=r"--metrics needs a model: .* pass --checkpoint"):
        replay_checkpoint(None, False, ["--metrics"], shipped=untrained)
