"""Ctrl-C and two writers of one output (docs/faults.md).

Ctrl-C: exit code 130 and one line, in every command (typer hands the interrupt back as
a returned 130, which ``cli.main`` once dropped: exit 0); what was being written is gone,
what was there before is unchanged. Two ``replay --save`` onto one file: the second
fails at once with one line naming the first, which finishes a file Rerun reads whole
(they once shared one ``.X.partial`` and the survivor was reported "saved").
"""

from __future__ import annotations

import hashlib
import importlib
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import torch
import typer
from _rrd import rows_per_entity

from tests._cli import catviz, catviz_argv
from tests._flatworld import FlatWorld, write_flat_bag

# the module: the package's attribute catviz.cli.app is the Typer app it defines
cli = importlib.import_module("catviz.cli.app")

TIMEOUT_S = 300


@pytest.fixture(scope="module")
def long_bag(tmp_path_factory) -> Path:
    """Long enough that a replay is still writing when the test acts."""
    path = tmp_path_factory.mktemp("b") / "long.bag"
    write_flat_bag(path, "ros1", n_frames=600, world=FlatWorld(width=160, height=120))
    return path


def _start_replay(bag: Path, save: Path) -> subprocess.Popen:
    """A replay of the streams alone (the model adds minutes and nothing to what these
    tests check), with Ctrl-C's default action even when pytest itself was started in
    the background (where SIGINT is ignored, and Python then never raises
    KeyboardInterrupt)."""
    return subprocess.Popen(
        catviz_argv("replay", bag, "--save", save, "-q", "--no-model"),
        cwd=save.parent,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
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


def _open_files_in(folder: Path) -> list[str]:
    """Files this process holds open inside ``folder`` (an export's spools are unnamed
    temporary files there: ``/proc`` shows them as ``folder/#N (deleted)``)."""
    held = []
    for fd in Path("/proc/self/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed meanwhile
            continue
        if target.startswith(f"{folder}/"):
            held.append(target)
    return held


def test_ctrl_c_in_export_leaves_the_earlier_npz_and_no_spool(tmp_path):
    """Ctrl-C (a KeyboardInterrupt, which ``cli.main`` maps to 130 and one line: the test
    above) after frames were spooled: the spools are closed and gone, no temporary .npz
    is left, and the file that was there is unchanged. In-process: a subprocess export
    spends most of a minute starting up on a shared machine."""
    from catviz.cat.inference import CATRunner
    from catviz.cat.presets import save_untrained
    from catviz.export.npz import export_recording
    from catviz.profiles import get_profile
    from tests.faults.test_fault_writers import tiny_preset

    bag = tmp_path / "short.bag"
    write_flat_bag(bag, "ros1", n_frames=6, world=FlatWorld(width=160, height=120))
    preset = tiny_preset()
    preset = replace(preset, cat=replace(preset.cat, conditioning="global"))  # fewer convs
    runner = CATRunner.from_checkpoint(save_untrained(tmp_path / "ckpt", preset, seed=0))
    out = tmp_path / "out"
    out.mkdir()
    target = out / "short.npz"
    target.write_bytes(b"an earlier file")
    frames, spooling = [0], []

    def ctrl_c_on_the_third_frame() -> None:
        frames[0] += 1
        spooling.append(bool(_open_files_in(out)))
        if frames[0] == 3:
            raise KeyboardInterrupt

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # on a shared 2-core machine, ~8x faster than two
    try:
        with pytest.raises(KeyboardInterrupt):
            export_recording(
                runner, bag, [get_profile("wheeled")], target, robot="wheeled",
                on_frame=ctrl_c_on_the_third_frame,
            )  # fmt: skip
    finally:
        torch.set_num_threads(threads)
    assert all(spooling) and len(spooling) == 3  # the spools were there, in out/
    assert _open_files_in(out) == []
    assert sorted(p.name for p in out.iterdir()) == ["short.npz"]
    assert target.read_bytes() == b"an earlier file"


def test_a_second_replay_onto_the_same_file_fails_at_once_and_the_first_finishes(
    tmp_path, long_bag
):
    save = tmp_path / "same.rrd"
    first = _start_replay(long_bag, save)
    _wait_for(tmp_path / ".same.rrd.lock", first)
    second = catviz("replay", long_bag, "--save", save)  # here: the first is another process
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
