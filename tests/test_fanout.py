"""label, eval and export over many recordings, in one process and on a local Ray with 2
workers: every output byte the same; a job that fails once is retried; a run cut short
resumes from what it wrote. Real commands in subprocesses, a real local Ray."""

from __future__ import annotations

import filecmp
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from catviz.errors import CatvizError
from catviz.fanout import fan_out
from tests._flatworld import write_flat_bag

ray = pytest.importorskip("ray", reason="Ray is the optional extra catviz[ray]")
RUNS = ("a_wheeled", "b_wheeled", "c_wheeled")


def catviz(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, "-m", "catviz.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def recs(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fanout")
    for name in RUNS:
        write_flat_bag(root / "recs" / name, "mcap", n_frames=8)
    return root


def same_tree(a: Path, b: Path) -> None:
    """Every file under a and b: the same names and the same bytes (the label lock file
    aside, which names the process that held it)."""
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert files_a == files_b
    for rel in files_a:
        if rel.name != ".catviz.lock":
            assert filecmp.cmp(a / rel, b / rel, shallow=False), rel


def test_label_with_two_workers_writes_what_one_process_writes(recs):
    bags = [f"recs/{n}" for n in RUNS]
    catviz("label", *bags, "--out", "lab1", cwd=recs)
    two = catviz("label", *bags, "--out", "lab2", "--workers", "2", cwd=recs)
    same_tree(recs / "lab1", recs / "lab2")
    assert sorted(p.name for p in (recs / "lab2").iterdir()) == list(RUNS)
    workers = [line for line in two.stderr.splitlines() if line.startswith("worker ")]
    assert len(workers) == 2 and all("frames/s" in w for w in workers)


def test_an_interrupted_label_run_resumes_from_what_it_wrote(recs):
    bags = [f"recs/{n}" for n in RUNS]
    if not (recs / "lab1").exists():
        catviz("label", *bags, "--out", "lab1", cwd=recs)
    shutil.copytree(recs / "lab1", recs / "cut")
    shutil.rmtree(recs / "cut" / "c_wheeled")  # the run stopped before its last recording
    again = catviz("label", *bags, "--out", "cut", "--workers", "2", cwd=recs)
    assert "cut/a_wheeled: 8 frames, 0 labelled" in again.stderr.replace("\n", " ")
    assert "8 resumed" in again.stderr
    same_tree(recs / "lab1", recs / "cut")


def test_eval_tables_are_the_same_with_two_workers(recs):
    bags = [f"recs/{n}" for n in RUNS]
    args = ["eval", *bags, "--no-constant-map", "--no-progress"]
    catviz(*args, "--out", "ev1", cwd=recs)
    catviz(*args, "--out", "ev2", "--workers", "2", cwd=recs)
    tables = sorted(p.name for p in (recs / "ev1").iterdir() if p.name != "metrics.json")
    assert tables and tables == sorted(
        p.name for p in (recs / "ev2").iterdir() if p.name != "metrics.json"
    )
    for name in tables:
        assert filecmp.cmp(recs / "ev1" / name, recs / "ev2" / name, shallow=False), name
    m1, m2 = (
        json.loads((recs / d / "metrics.json").read_text())["datasets"] for d in ("ev1", "ev2")
    )
    for d in (m1, m2):  # the wall time of the run is the one note that differs
        d[0]["notes"] = [n for n in d[0]["notes"] if not n.startswith("evaluated ")]
    assert m1 == m2


def test_an_interrupted_eval_resumes_from_its_kept_parts(recs):
    import signal
    import time

    bags = [f"recs/{n}" for n in RUNS]
    args = ["eval", *bags, "--no-constant-map", "--no-progress"]
    if not (recs / "ev1").exists():
        catviz(*args, "--out", "ev1", cwd=recs)
    proc = subprocess.Popen(
        [sys.executable, "-m", "catviz.cli", *args, "--out", "evcut"],
        cwd=recs,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    parts = recs / "evcut" / ".parts"
    deadline = time.monotonic() + 300
    while proc.poll() is None and not any(parts.glob("*.json")):
        assert time.monotonic() < deadline
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)  # mid-run: no chance to tidy up
    proc.wait()
    kept = len(list(parts.glob("*.json")))
    assert 1 <= kept < len(RUNS) and not (recs / "evcut" / "metrics.json").exists()
    again = catviz(*args, "--out", "evcut", "--workers", "2", cwd=recs)
    assert f"resuming: {kept} of {len(RUNS)} recordings already evaluated" in again.stderr
    assert not parts.exists()  # gone once the tables are written
    for name in sorted(p.name for p in (recs / "ev1").iterdir() if p.name != "metrics.json"):
        assert filecmp.cmp(recs / "ev1" / name, recs / "evcut" / name, shallow=False), name


def test_a_kept_eval_part_is_used_only_for_the_same_job(tmp_path):
    from dataclasses import replace

    from catviz.assets import SHIPPED_CHECKPOINT
    from catviz.eval.evaluate import EvalJob, job_key

    rec = tmp_path / "r.bag"
    rec.write_bytes(b"x" * 10)
    job = EvalJob(SHIPPED_CHECKPOINT, "fp32", None, rec, {"every": 1}, True, 2, None)
    key = job_key(job)
    assert job_key(replace(job)) == key
    assert job_key(replace(job, options={"every": 2})) != key
    assert job_key(replace(job, dtype="bf16")) != key
    assert job_key(replace(job, threads=1)) != key
    rec.write_bytes(b"y" * 11)  # the recording changed
    assert job_key(job) != key


def test_export_files_are_the_same_bytes_with_two_workers(recs):
    catviz("export", "recs", "--out", "x1", "--no-progress", cwd=recs)
    catviz("export", "recs", "--out", "x2", "--no-progress", "--workers", "2", cwd=recs)
    same_tree(recs / "x1", recs / "x2")
    assert sorted(p.name for p in (recs / "x1").iterdir()) == [f"{n}.npz" for n in RUNS]


def test_an_interrupted_export_keeps_what_it_wrote_and_redoes_what_changed(recs):
    if not (recs / "x1").exists():
        catviz("export", "recs", "--out", "x1", "--no-progress", cwd=recs)
    shutil.copytree(recs / "x1", recs / "xcut")
    (recs / "xcut" / "c_wheeled.npz").unlink()  # the run stopped before its last recording
    before = {p.name: p.stat().st_mtime_ns for p in (recs / "xcut").iterdir()}
    again = catviz("export", "recs", "--out", "xcut", "--no-progress", "--workers", "2", cwd=recs)
    assert again.stderr.count("kept: an earlier run exported it") == 2
    same_tree(recs / "x1", recs / "xcut")
    assert all((recs / "xcut" / n).stat().st_mtime_ns == t for n, t in before.items())
    # other options: nothing is kept
    other = catviz("export", "recs", "--out", "xcut", "--no-progress", "--every", "2", cwd=recs)
    assert "kept:" not in other.stderr


def flaky(job: tuple[Path, int]) -> int:
    """Fails the first time it runs for a marker, then works: a transient fault."""
    marker, value = job
    if not marker.exists():
        marker.write_text("failed once")
        raise RuntimeError("transient: the first attempt fails")
    return value * 2


def always_fails(job: int) -> int:
    """Job 1 is broken for good; the others work."""
    if job == 1:
        raise RuntimeError(f"job {job} is broken")
    return job


@pytest.mark.parametrize("workers", [1, 2])
def test_a_job_that_fails_once_is_retried_and_one_that_always_fails_is_named(tmp_path, workers):
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # for Ray's workers
    lines: list[str] = []
    jobs = [(tmp_path / f"m{i}", i) for i in range(3)]
    out, stats = fan_out(
        flaky, jobs, ["r0", "r1", "r2"], workers=workers, progress=False, log=lines.append
    )
    assert out == [0, 2, 4]
    assert sorted(line.split()[1] for line in lines) == ["r0", "r1", "r2"]
    assert all("retrying once" in line for line in lines)
    assert sum(s.jobs for s in stats) == 3
    with pytest.raises(CatvizError, match=r"r1: failed twice \(job 1 is broken\)"):
        fan_out(
            always_fails, [0, 1], ["r0", "r1"], workers=workers, progress=False, log=lines.append
        )


def test_largest_jobs_go_first_and_results_keep_the_jobs_order(tmp_path):
    from catviz.fanout import largest_first

    sizes = [1.0, 5.0, 3.0, 4.0, 2.0, 3.0]
    assert largest_first(sizes) == [1, 3, 2, 5, 4, 0]  # ties keep their order
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # for Ray's workers
    jobs = [(tmp_path / f"m{i}", i) for i in range(6)]
    out, stats = fan_out(
        flaky, jobs, list("abcdef"), workers=2, sizes=sizes, progress=False, log=lambda line: None
    )
    assert out == [0, 2, 4, 6, 8, 10]
    assert sum(s.jobs for s in stats) == 6


def test_path_bytes_counts_a_bag_folder(tmp_path):
    from catviz.fanout import path_bytes

    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "a.db3").write_bytes(b"x" * 10)
    (tmp_path / "bag" / "metadata.yaml").write_bytes(b"y" * 5)
    (tmp_path / "one.bag").write_bytes(b"z" * 7)
    assert path_bytes(tmp_path / "bag") == 15
    assert path_bytes(tmp_path / "one.bag") == 7


def test_workers_without_ray_say_how_to_install_it(recs, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if the extra were not installed
    with pytest.raises(CatvizError, match=r"pip install 'catviz\[ray\]'"):
        fan_out(flaky, [], [], workers=2, progress=False)
