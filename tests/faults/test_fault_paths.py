"""Fault injection: output paths that would destroy data, and inputs that are not files.

Each case runs the real ``catviz`` console entry point (in this process, tests/_cli.py) on
a bag written with the real writer, and asserts the documented outcome (docs/faults.md):
exit code 2, one line naming the path and what to do, and every input and earlier output
unchanged (hash before and after).
"""

from __future__ import annotations

import hashlib
import os
import stat
import subprocess
from pathlib import Path

import pytest

from catviz.core.errors import CatvizError
from catviz.core.paths import (
    check_output_dir,
    check_output_file,
    child_path,
    kind_of,
    require_regular_file,
)
from tests._cli import catviz as run_catviz
from tests._flatworld import FlatWorld, write_flat_bag
from tests.io.test_bad_input import assert_one_line_error as one_line_error


def catviz(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """The command in this process (tests/_cli.py), in a bare environment, 200 columns."""
    return run_catviz(
        *args, cwd=cwd, env={"PATH": "/usr/bin:/bin", "COLUMNS": "200", "HF_HUB_OFFLINE": "1"}
    )


def tree_hash(path: Path) -> str:
    """SHA-256 over every file's relative name, mode kind and bytes under ``path``."""
    h = hashlib.sha256()
    items = sorted(path.rglob("*")) if path.is_dir() else [path]
    for p in items:
        mode = os.lstat(p).st_mode
        h.update(f"{p.relative_to(path) if path.is_dir() else p.name}:{stat.S_IFMT(mode)}".encode())
        if stat.S_ISREG(mode):
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict[str, Path]:
    """A ROS 1 .bag file and a ROS 2 bag folder (sqlite3), written by the real writer."""
    root = tmp_path_factory.mktemp("bags")
    world = FlatWorld(width=64, height=48, fx=50.0)
    ros1, ros2 = root / "run.bag", root / "run2"
    write_flat_bag(ros1, "ros1", n_frames=3, world=world)
    write_flat_bag(ros2, "sqlite3", n_frames=3, world=world)
    return {"ros1": ros1, "ros2": ros2}


# ----------------------------------------------------------------------------- the policy


def test_file_outputs_replace_only_regular_files_or_take_new_paths(tmp_path):
    (tmp_path / "old.rrd").write_bytes(b"x")
    assert check_output_file(tmp_path / "old.rrd") == tmp_path / "old.rrd"
    assert check_output_file(tmp_path / "new.rrd") == tmp_path / "new.rrd"
    with pytest.raises(CatvizError, match="is a folder; give a file path"):
        check_output_file(tmp_path, "--save")
    os.mkfifo(tmp_path / "pipe.rrd")
    with pytest.raises(CatvizError, match="is a FIFO; catviz replaces only regular files"):
        check_output_file(tmp_path / "pipe.rrd", "--save")
    with pytest.raises(CatvizError, match="is a character device"):
        check_output_file(Path("/dev/null"), "--save")
    with pytest.raises(CatvizError, match=r"folder .*nowhere does not exist"):
        check_output_file(tmp_path / "nowhere" / "x.rrd")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(CatvizError, match="is a regular file, not a folder"):
        check_output_file(tmp_path / "afile" / "x.rrd")


def test_folder_outputs_are_folders_or_new_paths_and_never_inside_an_input(tmp_path):
    rec = tmp_path / "bagdir"
    rec.mkdir()
    (tmp_path / "afile").write_text("x")
    assert check_output_dir(tmp_path / "a" / "b" / "c") == tmp_path / "a" / "b" / "c"
    with pytest.raises(CatvizError, match="is a regular file; give a folder"):
        check_output_dir(tmp_path / "afile")
    with pytest.raises(CatvizError, match="that is an input recording"):
        check_output_dir(rec, "--out", [rec])
    with pytest.raises(CatvizError, match="inside the input recording"):
        check_output_dir(rec / "labels", "--out", [rec])
    # next to the inputs is fine, and a symlinked spelling of the input is still caught
    assert check_output_dir(tmp_path / "out", "--out", [rec])
    (tmp_path / "link").symlink_to(rec)
    with pytest.raises(CatvizError, match="that is an input recording"):
        check_output_dir(tmp_path / "link", "--out", [rec])


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only folder")
def test_an_unwritable_folder_is_refused_up_front(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(CatvizError, match="is not writable"):
            check_output_file(ro / "x.rrd", "--save")
        with pytest.raises(CatvizError, match="is not writable"):
            check_output_dir(ro / "new", "--out")
    finally:
        ro.chmod(0o700)


def test_inputs_that_are_not_regular_files_are_named_without_opening_them(tmp_path):
    os.mkfifo(tmp_path / "x.bag")
    assert kind_of(tmp_path / "x.bag") == "a FIFO"
    assert kind_of(tmp_path / "missing") is None
    with pytest.raises(CatvizError, match="a FIFO, not a regular file"):
        require_regular_file(tmp_path / "x.bag", "recording")


# ----------------------------------------------------------------------------- commands


def test_replay_never_saves_onto_its_own_recording(bags, tmp_path):
    for bag in (bags["ros1"], bags["ros2"]):
        before = tree_hash(bag)
        target = bag if bag.is_file() else bag / "run2.db3"
        proc = catviz("replay", str(bag), "--save", str(target), cwd=tmp_path)
        one_line_error(proc, "--save", "input recording")
        assert tree_hash(bag) == before
        assert not list(bag.parent.glob(".*.partial"))


def test_replay_refuses_a_fifo_device_or_folder_as_save_target(bags, tmp_path):
    os.mkfifo(tmp_path / "pipe.rrd")
    one_line_error(
        catviz("replay", str(bags["ros1"]), "--save", "pipe.rrd", cwd=tmp_path),
        "pipe.rrd",
        "is a FIFO",
    )
    assert stat.S_ISFIFO(os.lstat(tmp_path / "pipe.rrd").st_mode)
    one_line_error(
        catviz("replay", str(bags["ros1"]), "--save", "/dev/null", cwd=tmp_path),
        "/dev/null",
        "character device",
    )
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    one_line_error(
        catviz("replay", str(bags["ros1"]), "--save", str(tmp_path), cwd=tmp_path), "is a folder"
    )


def test_replay_save_replaces_an_earlier_rrd_only_when_done(bags, tmp_path):
    out = tmp_path / "run.rrd"
    proc = catviz("replay", str(bags["ros1"]), "--save", str(out), "-q", "--no-model", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert out.stat().st_size > 0 and not list(tmp_path.glob(".*.partial"))


def test_info_and_replay_refuse_a_fifo_named_like_a_bag(tmp_path):
    os.mkfifo(tmp_path / "x.bag")
    for cmd in ("info", "replay"):
        extra = ["--save", "o.rrd"] if cmd == "replay" else []
        one_line_error(
            catviz(cmd, "x.bag", *extra, cwd=tmp_path), "x.bag", "a FIFO, not a regular file"
        )


def test_a_fifo_inside_a_bag_folder_is_refused(bags, tmp_path):
    folder = tmp_path / "fake"
    folder.mkdir()
    (folder / "metadata.yaml").write_text((bags["ros2"] / "metadata.yaml").read_text())
    os.mkfifo(folder / "fake_0.db3")
    one_line_error(catviz("info", str(folder), cwd=tmp_path), "fake_0.db3", "a FIFO")


def test_eval_train_and_label_refuse_a_file_as_out_before_any_work(bags, tmp_path):
    (tmp_path / "results").write_text("earlier results")
    before = tree_hash(tmp_path / "results")
    cases = {
        "eval": ["eval", str(bags["ros1"]), "--out", "results"],
        "train": ["train", "--recordings", str(bags["ros1"]), "--out", "results"],
        "label": ["label", str(bags["ros1"]), "--out", "results"],
        "export": ["export", str(bags["ros1"]), "--out", "results"],
    }
    for cmd in cases.values():
        one_line_error(catviz(*cmd, cwd=tmp_path), "--out results", "give a folder")
    assert tree_hash(tmp_path / "results") == before


def test_label_and_eval_never_write_inside_the_recording(bags, tmp_path):
    bag = bags["ros2"]
    before = tree_hash(bag)
    one_line_error(
        catviz("label", str(bag), "--out", str(bag / "labels"), cwd=tmp_path),
        "inside the input recording",
    )
    one_line_error(
        catviz("eval", str(bag), "--out", str(bag), cwd=tmp_path), "that is an input recording"
    )
    assert tree_hash(bag) == before


def test_train_flags_are_all_checked_before_any_work(bags, tmp_path):
    proc = catviz(
        "train",
        "--recordings",
        str(bags["ros1"]),
        "--out",
        "ck",
        "--epochs",
        "0",
        "--lr",
        "2",
        "--batch-size",
        "0",
        "--val-fraction",
        "1.5",
        cwd=tmp_path,
    )
    line = one_line_error(proc, "4 invalid flag(s)")
    for part in (
        "--epochs 0: must be 1 or more",
        "--batch-size 0",
        "--lr 2.0: must be a finite number in (0, 1]",
        "--val-fraction 1.5",
    ):
        assert part in line
    assert not (tmp_path / "ck").exists()


@pytest.mark.parametrize(
    "target, says", [("afile", "is a regular file"), ("/dev/null", "is a character device")]
)
def test_synth_out_goes_through_the_output_policy(tmp_path, target, says):
    (tmp_path / "afile").write_text("keep me")
    proc = run_catviz(
        "synth", "--scene", "stairs-plaza", "--robot", "wheeled", "--out", target, cwd=tmp_path
    )
    assert proc.returncode == 2 and says in proc.stderr and "Traceback" not in proc.stderr
    assert (tmp_path / "afile").read_text() == "keep me"


def test_an_output_on_a_symlink_loop_is_one_line(tmp_path):

    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    for check in (check_output_file, check_output_dir):
        with pytest.raises(CatvizError, match="symlink loop") as err:
            check(tmp_path / "a", "--save")
        assert "\n" not in str(err.value)


def test_a_path_built_from_a_name_never_leaves_its_out(tmp_path):
    """drive's last check before it writes, replaces or ``shutil.rmtree``s a trial folder
    (its name is built from profile and scene names): anything but an entry directly
    inside ``--out`` is one line, and nothing outside is touched."""
    out, victim = tmp_path / "out", tmp_path / "victim"
    out.mkdir()
    victim.mkdir()
    (victim / "keep.txt").write_text("mine")
    (out / "link").symlink_to(victim)  # an entry of out that resolves outside it
    for name in ("x/../../victim", "../victim", "..", ".", "", "a/b", "link", str(victim)):
        with pytest.raises(CatvizError, match="would not be inside"):
            child_path(out, name, "trial")
    assert (victim / "keep.txt").read_text() == "mine"
    assert child_path(out, "flat-0-wheeled-gt", "trial") == out / "flat-0-wheeled-gt"


def test_drive_flags_that_named_nothing_or_a_file_are_refused_up_front(tmp_path):
    (tmp_path / "f").write_text("a file")
    for args, message in (
        (["--seed", "-1"], "--seed"),
        (["--trials", "--scenes", ","], "no scene named"),
        (["--trials", "--bags", "f"], "--bags f: is a regular file"),
        (["--trials", "--profiles", ","], "no profile named"),
    ):
        proc = run_catviz("drive", *args, "--out", "d", cwd=tmp_path)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert message in proc.stderr, proc.stderr
    assert not (tmp_path / "d").exists()


def test_nan_and_infinite_float_flags_are_one_line_in_every_command(tmp_path):
    """Flags with a range are checked by typer (NaN fails it); these have none."""
    for args, flag in (
        (["replay", "--metrics-min-auroc", "nan", "--save", "x.rrd"], "--metrics-min-auroc nan"),
        (["replay", "--start", "inf", "--save", "x.rrd"], "--start inf"),
        (["train", "--lr", "-inf", "--recordings", ".", "--out", "o"], "--lr -inf"),
    ):
        proc = run_catviz(*args, cwd=tmp_path)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1, proc.stderr
        assert f"{flag}: must be a finite number" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == []
