"""The thread policy (catviz.core.threads): environment, counts, and frames in parallel."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
import warnings

import cv2
import numpy as np
import pytest
import torch

from catviz.core import threads
from catviz.core.console import rate_text
from catviz.core.errors import CatvizError


def test_importing_catviz_sets_the_wait_policy_and_keeps_what_the_user_set():
    code = "import os, catviz; print(os.environ['OMP_WAIT_POLICY'], os.environ['KMP_BLOCKTIME'])"
    env = {k: v for k, v in os.environ.items() if k not in threads.LIBRARY_ENV}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.split() == ["PASSIVE", "0"], out.stderr
    env["OMP_WAIT_POLICY"] = "ACTIVE"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.split() == ["ACTIVE", "0"], out.stderr


def test_torch_imported_first_is_a_warning_where_its_threads_would_spin(monkeypatch):
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "OMP_NUM_THREADS")}
    code = "import torch; torch.set_num_threads(2); import catviz"
    late = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert "RuntimeWarning: torch was imported before catviz" in late.stderr, late.stderr
    # what decides, in this process (torch is loaded): threads that would spin, and no
    # wait policy of the user's
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
        with pytest.warns(RuntimeWarning, match="import catviz before torch"):
            threads.configure_environment()
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")  # the user's choice
            threads.configure_environment()
            torch.set_num_threads(1)  # no thread to spin
            monkeypatch.delenv("OMP_WAIT_POLICY")
            threads.configure_environment()
    finally:
        torch.set_num_threads(before)


# Three 12 MB arrays made and freed, 20 times: the page faults of the last 20 rounds.
_FAULTS = """
import resource, sys
if sys.argv[1] == "catviz":
    import catviz
import numpy as np

def rounds(n):
    for _ in range(n):
        xs = [np.ones(3_000_000, np.float32) for _ in range(3)]
        del xs

rounds(2)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
rounds(20)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


@pytest.mark.skipif(sys.platform != "linux", reason="glibc's malloc: Linux")
def test_importing_catviz_keeps_freed_memory_for_the_next_frame_instead_of_faulting_it_in():
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}

    def faults(mode: str) -> int:
        out = subprocess.run(
            [sys.executable, "-c", _FAULTS, mode], env=env, capture_output=True, text=True
        )
        assert out.returncode == 0, out.stderr
        return int(out.stdout)

    # glibc by itself hands the 36 MB back and faults it in again every round (~1,200
    # faults a round here); after `import catviz` the rounds reuse the same pages
    assert faults("plain") > 20 * 500
    assert faults("catviz") < 1_000


def test_default_threads_are_the_available_cores_unless_the_user_said(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setattr(threads, "available_cores", lambda: 2)
    assert threads.default_threads() == 2
    monkeypatch.setenv("OMP_NUM_THREADS", "3")  # the user's own setting wins
    assert threads.default_threads() == 3
    monkeypatch.setenv("OMP_NUM_THREADS", "lots")
    assert threads.default_threads() == 2


def test_threads_go_to_frames_first_then_into_each_frame():
    assert threads.frame_split(1) == (1, 1)
    assert threads.frame_split(2) == (2, 1)
    assert threads.frame_split(threads.MAX_PARALLEL_FRAMES) == (threads.MAX_PARALLEL_FRAMES, 1)
    assert threads.frame_split(16) == (4, 4)
    assert threads.frame_split(6) == (4, 1)


def test_a_count_nobody_chose_runs_two_frames_a_thread_up_to_the_most(monkeypatch):
    monkeypatch.setattr(threads, "_threads", None)
    monkeypatch.setattr(threads, "_chosen", None)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    for cores, split in ((1, (2, 1)), (2, (4, 1)), (3, (4, 1)), (16, (4, 4))):
        monkeypatch.setattr(threads, "available_cores", lambda cores=cores: cores)
        assert not threads.threads_chosen()
        assert threads.frame_split() == split, cores
    assert threads.frame_split(2) == (2, 1)  # a count given is the count
    monkeypatch.setattr(threads, "available_cores", lambda: 2)
    monkeypatch.setenv("OMP_NUM_THREADS", "2")  # the user's, a parent catviz's or Ray's
    assert threads.threads_chosen() and threads.frame_split() == (2, 1)


def test_apply_threads_sets_the_loaded_libraries_and_the_environment_of_the_rest(monkeypatch):
    before = torch.get_num_threads(), cv2.getNumThreads()
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.delitem(sys.modules, "numba", raising=False)
    monkeypatch.setattr(threads, "available_cores", lambda: 2)
    monkeypatch.setattr(threads, "_threads", None)
    monkeypatch.setattr(threads, "_chosen", None)
    try:
        assert threads.apply_threads() == 2  # the default: nothing in the environment
        assert "NUMBA_NUM_THREADS" not in os.environ and torch.get_num_threads() == 2
        assert not threads.threads_chosen()
        assert threads.apply_threads(1) == 1 and threads.threads_chosen()
        assert torch.get_num_threads() == 1 and cv2.getNumThreads() == 1
        assert os.environ["NUMBA_NUM_THREADS"] == "1"  # numba not loaded: read at import
        assert threads.current_threads() == 1
    finally:
        torch.set_num_threads(before[0])
        cv2.setNumThreads(before[1])


def test_the_count_holds_for_torch_where_numba_was_imported_first():
    """numba's OpenMP layer sets the libgomp it shares with torch when its pool starts,
    which setting numba's count does: a fresh interpreter with torch's OpenMP started and
    numba imported but its pool not (what this process cannot undo once a test has
    rendered). The old order left torch on 2 threads here."""
    code = (
        "import catviz, torch, numba  # torch first: numba then finds its libgomp\n"
        "from catviz.core.threads import apply_threads\n"
        "torch.get_num_threads()  # torch's OpenMP started, as any op would\n"
        "apply_threads(1)\n"
        "print(torch.get_num_threads(), numba.get_num_threads())"
    )
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.split() == ["1", "1"], out.stderr


def test_every_command_starts_with_the_policy(monkeypatch):
    from typer.testing import CliRunner

    from tests._cli import cli_app

    before = torch.get_num_threads(), cv2.getNumThreads()
    monkeypatch.setattr(threads, "_threads", None)
    monkeypatch.setattr(threads, "default_threads", lambda: 1)
    try:
        result = CliRunner().invoke(cli_app(), ["profiles", "show"])  # no --threads of its own
        assert result.exit_code == 0, result.output
        assert threads.current_threads() == 1 and torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before[0])
        cv2.setNumThreads(before[1])


def test_frame_parallel_keeps_the_order_and_reads_ahead_a_bounded_number():
    pulled: list[int] = []

    def items():
        for i in range(20):
            pulled.append(i)
            yield i

    def slow_square(i: int) -> int:
        time.sleep(0.002 * (i % 3))  # out-of-order finishes
        return i * i

    seen = []
    for item, future in threads.frame_parallel(slow_square, items(), 3):
        assert len(pulled) - item <= 4  # at most threads + 1 in flight
        seen.append((item, future.result()))
    assert seen == [(i, i * i) for i in range(20)]


@pytest.mark.parametrize("n", [1, 2])
def test_frame_parallel_hands_each_error_to_its_own_item(n):
    def fn(i: int) -> int:
        if i == 2:
            raise CatvizError("frame 2 is bad")
        return i

    got = []
    for _, future in threads.frame_parallel(fn, range(5), n):
        try:
            got.append(future.result())
        except CatvizError as exc:
            got.append(str(exc))
    assert got == [0, 1, "frame 2 is bad", 3, 4]


def test_frame_parallel_runs_one_torch_thread_per_frame_and_restores_the_count():
    torch.set_num_threads(2)
    seen: set[int] = set()
    names: set[str] = set()

    def fn(i: int) -> int:
        seen.add(torch.get_num_threads())
        names.add(threading.current_thread().name)
        return i

    for _, f in threads.frame_parallel(fn, range(6), 2):
        f.result()
    assert seen == {1}
    assert all(name.startswith("catviz-frame") for name in names)
    assert torch.get_num_threads() == 2


def test_frame_parallel_stops_its_threads_when_the_caller_stops_early():
    started = []

    def fn(i: int) -> int:
        started.append(i)
        time.sleep(0.01)
        return i

    gen = threads.frame_parallel(fn, range(1000), 2)
    next(gen)
    gen.close()  # e.g. Ctrl-C in the caller's loop
    n = len(started)
    time.sleep(0.05)
    assert len(started) == n <= 4
    assert not [t for t in threading.enumerate() if t.name.startswith("catviz-frame")]


def test_frames_in_parallel_give_the_maps_of_one_thread(tmp_path):
    """The real model (random weights, lite encoder/segmenter): the same numbers frame by
    frame on 1 thread and on 3."""
    from catviz.cat.inference import CATRunner
    from catviz.cat.model import CATConfig
    from catviz.cat.presets import Preset, save_untrained
    from catviz.perception.encoders import EncoderConfig
    from catviz.perception.segmenter import SegmenterConfig
    from catviz.profiles import load_profiles

    cat = CATConfig(
        enc_dim=16, fused_dim=16, feat_dim=8, grid=4, decoder_channels=(16, 8, 8, 8), spade_hidden=8
    )
    preset = Preset(
        cat=cat.with_profiles(load_profiles()),
        encoder=EncoderConfig(kind="lite", lite_dim=16, lite_widths=(8, 8, 16), image_size=64),
        segmenter=SegmenterConfig(kind="lite", image_size=64, lite_widths=(8, 8, 8)),
    )
    runner = CATRunner.from_checkpoint(save_untrained(tmp_path / "ckpt", preset))
    g = np.random.default_rng(0)
    frames = [
        (g.integers(0, 255, (48, 64, 3), dtype=np.uint8), g.uniform(1, 5, (48, 64)).astype("f4"))
        for _ in range(5)
    ]

    def maps(frame):
        return runner(frame[0], frame[1], ["wheeled", "legged"]).traversability["legged"]

    before = torch.get_num_threads()
    torch.set_num_threads(1)  # what --threads 1 sets (catviz.core.threads.apply_threads)
    try:
        one = [f.result() for _, f in threads.frame_parallel(maps, frames, 1)]
    finally:
        torch.set_num_threads(before)
    three = [f.result() for _, f in threads.frame_parallel(maps, frames, 3)]
    for a, b in zip(one, three, strict=True):
        assert np.array_equal(a, b)


def test_rates_show_a_decimal_below_ten():
    assert rate_text(0.94) == "0.9 frames/s"
    assert rate_text(0.04) == "0.0 frames/s"
    assert rate_text(9.4) == "9.4 frames/s"
    assert rate_text(9.97) == "10 frames/s"
    assert rate_text(14.6) == "15 frames/s"
