"""Test-wide settings, made before anything imports torch, numba or huggingface_hub.

HF_HUB_OFFLINE=1: no weights can be downloaded here; a hub id then fails in ~2 s
instead of ~25 s of retries.

OMP_NUM_THREADS under pytest-xdist: every worker is a process of its own on the same
cores, and catviz's default thread count is the cores a process may use, so two workers
each running torch, numba and OpenCV on every core oversubscribe the machine (the suite
took 483 s of CPU on two workers against 421 s with one thread each, docs/performance.md).
Each worker gets its share of the cores, the way a user or a CI runner tells catviz:
``OMP_NUM_THREADS``, which :func:`catviz.core.threads.default_threads` reads. A value
already set is kept; tests of the thread policy set their own.
"""

import os

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")

_cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
_workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0") or 0)
if _workers > 1:
    os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (_cores or 1) // _workers)))


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """``-n auto``: one worker more than the cores. Most tests run on one core, and many
    wait: on a subprocess, on Ray, on a socket; the third worker fills those waits. On this
    2-core machine, idle: 154.5 s against 151.4 s with two; beside two processes spinning
    in sessions of their own, where the suite gets its share only while it keeps both
    cores asked for: 490.8 s against 539.6 s (docs/performance.md)."""
    return (_cores or 1) + 1


# OpenMP's wait policy (catviz.core.threads) before any test module imports torch
import catviz  # noqa: E402, F401
