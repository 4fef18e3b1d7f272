"""A command's start-up runs without the cyclic collector, up to its first frame
(catviz.core.startup), and leaves the collector as it found it."""

from __future__ import annotations

import gc

import pytest

from catviz.config import ReplayConfig
from catviz.core.startup import end_startup, startup_without_gc
from catviz.replay import Sink, run_replay
from tests._flatworld import write_flat_bag


def test_paused_until_the_start_up_ends_then_frozen_until_the_block_ends():
    frozen = gc.get_freeze_count()
    with startup_without_gc():
        assert not gc.isenabled()
        kept = object()  # alive at the end of start-up: out of the collector's passes
        end_startup()
        assert gc.isenabled()
        assert gc.get_freeze_count() > frozen
        end_startup()  # once only: later calls (every frame's) change nothing
        assert gc.isenabled()
    assert gc.isenabled() and gc.get_freeze_count() == frozen  # all handed back
    del kept


def test_a_start_up_that_fails_turns_the_collector_back_on():
    with pytest.raises(RuntimeError), startup_without_gc():
        assert not gc.isenabled()
        raise RuntimeError("before the first frame")
    assert gc.isenabled()


def test_a_collector_already_off_is_left_off():
    gc.disable()
    try:
        with startup_without_gc():
            end_startup()
            assert not gc.isenabled()
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_a_replay_turns_the_collector_on_at_its_first_frame(tmp_path):
    bag = tmp_path / "run"
    write_flat_bag(bag, "mcap", n_frames=3)
    frozen = gc.get_freeze_count()
    with startup_without_gc():
        stats = run_replay(
            bag, ReplayConfig(), Sink("save", str(tmp_path / "o.rrd")), show_progress=False
        ).stats
        assert stats.frames_shown == 3
        assert gc.isenabled() and gc.get_freeze_count() > frozen
    assert gc.get_freeze_count() == frozen
