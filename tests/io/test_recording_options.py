"""Every command that reads a bag takes the same recording options (``--config``,
``--rgb-topic``, ``--depth-topic``, ``--camera-info-topic``, ``--pose-topic``,
``--intrinsics``): a bag that needs one can be labelled, trained on, evaluated and
exported, not only replayed. Each command runs once end to end on a real three-frame bag
(in this process, through the console entry point: tests/_cli.py); which option reaches
its reader is checked where a bad value makes the reader fail before any work."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests._cli import catviz
from tests._flatworld import write_flat_bag
from tests._rrd import rows_per_entity

INTRINSICS = "250,250,160,120"


@pytest.fixture(scope="module")
def noinfo(tmp_path_factory) -> Path:
    """A bag without CameraInfo: nothing can read it without --intrinsics."""
    root = tmp_path_factory.mktemp("noinfo")
    # three frames: label proposes and tracks, train has a batch of two and a validation frame
    write_flat_bag(root / "noinfo_wheeled", "mcap", n_frames=3, with_camera_info=False)
    return root


COMMANDS = {
    "label": ["label", "noinfo_wheeled", "--out", "l"],
    "eval": ["eval", "noinfo_wheeled", "--out", "e", "--no-constant-map", "--no-progress"],
    "export": ["export", "noinfo_wheeled", "--out", "x", "--no-progress"],
    "train": [
        "train",
        "--recordings",
        "noinfo_wheeled",
        "--out",
        "c",
        "--epochs",
        "1",
        "--every",
        "1",
        "--batch-size",
        "2",
        "--no-progress",
        "--cache-dir",
        "cache",
    ],
}
USES_PROFILES = ("label", "eval", "export")  # the commands that take --profiles-file


def failing(name: str) -> list[str]:
    """The command's arguments with its own output folder (the runs below fail)."""
    return [a + "-fails" if a in ("l", "e", "x", "c") else a for a in COMMANDS[name]]


def error_of(args: list[str], cwd: Path) -> str:
    """The one error line the command ends with (exit code 2), run in this process."""
    proc = catviz(*args, cwd=cwd)
    assert proc.returncode == 2, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    return proc.stderr


@pytest.fixture(scope="module")
def rover(noinfo) -> str:
    """A profiles file that adds a robot ("rover", wheeled geometry and a vector that
    drives anywhere)."""
    from catviz.profiles import DEFAULT_PROFILES_PATH

    text = DEFAULT_PROFILES_PATH.read_text()
    rover = text[text.index("[profiles.wheeled]") : text.index("[profiles.legged]")]
    (noinfo / "rover.toml").write_text(text + rover.replace("profiles.wheeled", "profiles.rover"))
    return "rover.toml"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_reads_a_bag_that_needs_its_recording_options(noinfo, rover, name):
    """End to end, the real command: the bag needs --intrinsics; label,
    eval and export also take a profiles file (label can use its robot as --profile,
    eval and export say its vectors replace the checkpoint's)."""
    args = [*COMMANDS[name], "--intrinsics", INTRINSICS]
    if name in USES_PROFILES:
        args += ["--profiles-file", rover]
    if name == "label":
        args += ["--profile", "rover"]
    ok = catviz(*args, cwd=noinfo)
    assert ok.returncode == 0, (ok.stdout[-2000:], ok.stderr[-2000:])
    if name in ("eval", "export"):
        assert "from rover.toml replace the checkpoint's" in ok.stdout + ok.stderr


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_flags_and_the_config_file_reach_each_commands_reader(noinfo, name):
    """Which options reach the reader, per command, decided in this process (fast): a
    bad value only the reader checks fails there, from the flag and from --config."""
    args = failing(name)
    msg = error_of(args, noinfo)
    assert "no CameraInfo" in msg and "--intrinsics" in msg, msg
    bad = "0,250,160,120"  # fx = 0: only the reader refuses it (catviz.io.messages)
    msg = error_of([*args, "--intrinsics", bad], noinfo)
    assert "fx and fy must be > 0" in msg, msg
    (noinfo / f"{name}-bad.toml").write_text(f'intrinsics = "{bad}"\n')
    msg = error_of([*args, "--config", f"{name}-bad.toml"], noinfo)
    assert "fx and fy must be > 0" in msg, msg
    wrong = [*args, "--rgb-topic", "/nope", "--intrinsics", INTRINSICS]
    assert "--rgb-topic '/nope' is not in the bag" in error_of(wrong, noinfo)


@pytest.mark.parametrize("name", USES_PROFILES)
def test_a_missing_profiles_file_is_named(noinfo, name):
    args = [*failing(name), "--intrinsics", INTRINSICS, "--profiles-file", "nope.toml"]
    assert "nope.toml" in error_of(args, noinfo)


def test_replay_profiles_alone_use_the_shipped_model(noinfo):
    from catviz.core.assets import trained_checkpoint

    if trained_checkpoint() is None:
        pytest.skip("the shipped model/cat-lite is not trained in this checkout")
    proc = catviz(
        "replay",
        "noinfo_wheeled",
        "--intrinsics",
        INTRINSICS,
        "--profiles",
        "wheeled,legged",
        "--save",
        "p.rrd",
        "-q",
        cwd=noinfo,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    temporal, _ = rows_per_entity(noinfo / "p.rrd")  # read back with Rerun's own reader
    entities = set(temporal)
    assert {
        "/profiles/wheeled/traversability",
        "/profiles/legged/traversability",
        "/compare/wheeled_vs_legged",
    } <= entities, sorted(entities)


def test_replay_drive_and_train_list_profiles_file():
    for cmd in ("replay", "drive", "train", "label", "eval", "export"):
        out = catviz(cmd, "--help", env={**os.environ, "COLUMNS": "200"})
        assert out.returncode == 0 and "--profiles-file" in out.stdout, cmd
