"""Every command that reads a bag takes the same recording options (``--config``,
``--rgb-topic``, ``--depth-topic``, ``--camera-info-topic``, ``--pose-topic``,
``--intrinsics``): a bag that needs one can be labelled, trained on, evaluated and
exported, not only replayed. Real commands in a subprocess on real bags."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests._flatworld import write_flat_bag
from tests._rrd import rows_per_entity
from tests.io.test_bad_input import assert_one_line_error

INTRINSICS = "250,250,160,120"


def catviz(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "catviz.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def noinfo(tmp_path_factory) -> Path:
    """A bag without CameraInfo: nothing can read it without --intrinsics."""
    root = tmp_path_factory.mktemp("noinfo")
    write_flat_bag(root / "noinfo_wheeled", "mcap", n_frames=6, with_camera_info=False)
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
        "--no-progress",
        "--cache-dir",
        "cache",
    ],
}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_intrinsics_flag_and_config_file_reach_the_reader(noinfo, name):
    args = COMMANDS[name]
    assert_one_line_error(catviz(*args, cwd=noinfo), "no CameraInfo", "--intrinsics")
    ok = catviz(*args, "--intrinsics", INTRINSICS, cwd=noinfo)
    assert ok.returncode == 0, ok.stderr[-2000:]
    (noinfo / f"{name}.toml").write_text(f'intrinsics = "{INTRINSICS}"\n')
    args = [a if a not in ("l", "e", "x", "c") else a + "2" for a in args]
    ok = catviz(*args, "--config", f"{name}.toml", cwd=noinfo)
    assert ok.returncode == 0, ok.stderr[-2000:]


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_a_wrong_topic_flag_is_named(noinfo, name):
    proc = catviz(*COMMANDS[name], "--rgb-topic", "/nope", "--intrinsics", INTRINSICS, cwd=noinfo)
    assert_one_line_error(proc, "--rgb-topic '/nope' is not in the bag")


def test_replay_profiles_alone_use_the_shipped_model(noinfo):
    from catviz.assets import trained_checkpoint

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


@pytest.mark.parametrize("name", ["label", "eval", "export"])
def test_profiles_file_reaches_every_command_that_uses_profiles(noinfo, name):
    """A profiles file that adds a robot ("rover", wheeled geometry and a vector that
    drives anywhere): label can use it as --profile, eval and export take the file (its
    vectors replace the checkpoint's for the profiles it names)."""
    from catviz.profiles import DEFAULT_PROFILES_PATH

    text = DEFAULT_PROFILES_PATH.read_text()
    rover = text[text.index("[profiles.wheeled]") : text.index("[profiles.legged]")]
    (noinfo / "rover.toml").write_text(text + rover.replace("profiles.wheeled", "profiles.rover"))
    args = [a if a not in ("l", "e", "x") else a + "-rover" for a in COMMANDS[name]]
    extra = ["--profile", "rover"] if name == "label" else []
    ok = catviz(
        *args, "--intrinsics", INTRINSICS, "--profiles-file", "rover.toml", *extra, cwd=noinfo
    )
    assert ok.returncode == 0, ok.stderr[-2000:]
    if name != "label":
        assert "from rover.toml replace the checkpoint's" in ok.stdout
    missing = catviz(*args, "--intrinsics", INTRINSICS, "--profiles-file", "nope.toml", cwd=noinfo)
    assert missing.returncode != 0 and "nope.toml" in missing.stderr


def test_replay_drive_and_train_list_profiles_file():
    for cmd in ("replay", "drive", "train", "label", "eval", "export"):
        out = subprocess.run(
            [sys.executable, "-m", "catviz.cli", cmd, "--help"],
            capture_output=True,
            text=True,
            timeout=120,
            env={**__import__("os").environ, "COLUMNS": "200"},
        )
        assert "--profiles-file" in out.stdout, cmd
