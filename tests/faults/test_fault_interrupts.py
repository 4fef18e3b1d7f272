"""Ctrl-C and two writers of one output (docs/faults.md).

Ctrl-C: exit code 130 and one line, in every command (typer hands the interrupt back as
a returned 130, which ``cli.main`` once dropped: exit 0); what was being written is gone,
what was there before is unchanged. Two ``replay --save`` onto one file: the second
fails at once with one line naming the first, which finishes a file Rerun reads whole
(they once shared one ``.X.partial`` and the survivor was reported "saved").
"""

from __future__ import annotations

import hashlib
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import typer
from _rrd import rows_per_entity

from catviz import cli
from tests._flatworld import FlatWorld, write_flat_bag

TIMEOUT_S = 300


@pytest.fixture(scope="module")
def long_bag(tmp_path_factory) -> Path:
    """Long enough that a replay is still writing when the test acts."""
    path = tmp_path_factory.mktemp("b") / "long.bag"
    write_flat_bag(path, "ros1", n_frames=600, world=FlatWorld(width=160, height=120))
    return path


def _start_replay(bag: Path, save: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "catviz.cli", "replay", str(bag), "--save", str(save), "-q"],
        cwd=save.parent,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for(path: Path, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.01)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_ctrl_c_in_replay_is_130_and_one_line_and_leaves_the_earlier_file(tmp_path, long_bag):
    save = tmp_path / "out.rrd"
    save.write_bytes(b"an earlier replay")
    before = _digest(save)
    proc = _start_replay(long_bag, save)
    _wait_for(tmp_path / ".out.rrd.partial", proc)
    time.sleep(0.3)  # frames are being written
    proc.send_signal(signal.SIGINT)  # what the terminal sends on Ctrl-C
    _, err = proc.communicate(timeout=TIMEOUT_S)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert proc.returncode == 130, err
    assert len(lines) == 1 and lines[0].startswith("interrupted (Ctrl-C)"), err
    assert _digest(save) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.rrd"]  # no .partial, no .lock


def test_a_second_replay_onto_the_same_file_fails_at_once_and_the_first_finishes(
    tmp_path, long_bag
):
    save = tmp_path / "same.rrd"
    first = _start_replay(long_bag, save)
    _wait_for(tmp_path / ".same.rrd.lock", first)
    second = subprocess.run(
        [sys.executable, "-m", "catviz.cli", "replay", str(long_bag), "--save", str(save)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    lines = [ln for ln in second.stderr.splitlines() if ln.strip()]
    assert second.returncode == 2 and len(lines) == 1, second.stderr
    assert "is writing it now" in lines[0] and f"pid {first.pid}" in lines[0]
    _, err = first.communicate(timeout=TIMEOUT_S)
    assert first.returncode == 0, err
    temporal, _ = rows_per_entity(save)  # Rerun reads the file whole
    assert temporal["/camera/rgb"] == 600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["same.rrd"]


def _main_with(command, monkeypatch, capsys) -> tuple[int, str]:
    app = typer.Typer()
    app.command()(command)
    monkeypatch.setattr(cli, "app", app)
    monkeypatch.setattr(sys, "argv", ["catviz"])
    with pytest.raises(SystemExit) as exit_:
        cli.main()
    return exit_.value.code, capsys.readouterr().err


def test_main_maps_an_interrupt_and_a_commands_own_exit_code(monkeypatch, capsys):
    def interrupted() -> None:
        raise KeyboardInterrupt

    code, err = _main_with(interrupted, monkeypatch, capsys)
    assert code == 130 and err.strip().startswith("interrupted (Ctrl-C)")

    def exits_3() -> None:
        raise typer.Exit(3)

    code, err = _main_with(exits_3, monkeypatch, capsys)
    assert code == 3 and not err.strip()
