"""tests/_cli.py: a command run in the test's process ends as it does for a user in a
fresh interpreter (exit code, stdout, stderr), and leaves the process as it found it."""

from __future__ import annotations

import os
import signal

from tests._cli import catviz, catviz_process


def test_in_process_and_fresh_interpreter_agree(tmp_path):
    env = {"PATH": "/usr/bin:/bin", "COLUMNS": "200", "HF_HUB_OFFLINE": "1"}
    for args in (["replay", "nope.bag"], ["profiles", "show", "--diff", "wheeled", "legged"]):
        here = catviz(*args, cwd=tmp_path, env=env)
        fresh = catviz_process(*args, cwd=tmp_path, env=env)
        assert (here.returncode, here.stdout, here.stderr) == (
            fresh.returncode,
            fresh.stdout,
            fresh.stderr,
        ), args
    assert here.returncode == 0 and "wheeled" in here.stdout
    assert catviz("replay", "nope.bag", cwd=tmp_path).returncode == 2


def test_in_process_runs_put_the_process_back(tmp_path):
    import torch

    before = (dict(os.environ), os.getcwd(), signal.getsignal(signal.SIGTERM))
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    # replay applies --threads (torch's count, NUMBA_NUM_THREADS) before it finds no bag
    proc = catviz("replay", "nope.bag", "--threads", "1", cwd=tmp_path, env={"COLUMNS": "90"})
    assert proc.returncode == 2 and "nope.bag" in proc.stderr, proc.stderr
    assert (dict(os.environ), os.getcwd(), signal.getsignal(signal.SIGTERM)) == before
    assert torch.get_num_threads() == 2
    torch.set_num_threads(threads)
