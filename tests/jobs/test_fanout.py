"""label, eval and export over many recordings, in one process and on Ray: every output
byte the same; a job that fails once is retried; a run cut short resumes from what it
wrote; the local Ray catviz starts listens on the loopback address only and does not
outlive a SIGKILLed catviz; --ray-address is checked and never waited on for ever.

Real commands (those on Ray in subprocesses, tests/_cli.py) and a real local Ray. Starting a
Ray costs seconds, so the commands share one (the ``cluster`` fixture, started the way
``--workers`` starts its own, joined through ``--ray-address``); one test starts its own to
look at its sockets and kill its driver. The rules that decide what a resumed run keeps are
unit tests (``job_key`` here, tests/jobs/test_resumable.py)."""

from __future__ import annotations

import filecmp
import re
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from catviz.core.errors import CatvizError
from catviz.jobs.fanout import check_ray_address, fan_out, local_ray
from catviz.jobs.resumable import PARTS_DIR
from tests._cli import catviz as run_catviz
from tests._cli import catviz_argv, catviz_process
from tests._flatworld import write_flat_bag

ray = pytest.importorskip("ray", reason="Ray is the optional extra catviz[ray]")
psutil = pytest.importorskip("psutil")
RUNS = ("a_wheeled", "b_wheeled", "c_wheeled")
LOOPBACK = ("127.0.0.1", "::1", "::ffff:127.0.0.1")


def catviz(*args: str, cwd: Path, code: int = 0, ray: bool = False) -> subprocess.CompletedProcess:
    """The command, asserted to end with ``code``: in this process (tests/_cli.py), or,
    with ``ray`` (it takes --ray-address), in a fresh one: this process holds the module's
    Ray (``cluster``), which a command run here would use whatever its flags say."""
    proc = catviz_process(*args, cwd=cwd) if ray else run_catviz(*args, cwd=cwd)
    assert proc.returncode == code, proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def recs(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fanout")
    for name in RUNS:
        write_flat_bag(root / "recs" / name, "mcap", n_frames=8)
    return root


@pytest.fixture(scope="module")
def cluster():
    """One local Ray of 2 CPUs for this module, started as ``--workers 2`` starts one;
    its GCS address for ``--ray-address``. In-process fan-outs use it as it is."""
    with local_ray(2) as address:
        yield address


def same_tree(a: Path, b: Path) -> None:
    """Every file under a and b: the same names and the same bytes (the label lock file
    aside, which names the process that held it, and the resume markers in .parts/,
    which name the output folder and its files' times)."""

    def kept(root: Path) -> list[Path]:
        return sorted(
            p.relative_to(root)
            for p in root.rglob("*")
            if p.is_file() and PARTS_DIR not in p.relative_to(root).parts
        )

    files_a, files_b = kept(a), kept(b)
    assert files_a == files_b
    for rel in files_a:
        if rel.name != ".catviz.lock":
            assert filecmp.cmp(a / rel, b / rel, shallow=False), rel


@pytest.fixture(scope="module")
def lab1(recs) -> Path:
    """The three recordings labelled in one process: what every Ray run must write."""
    catviz("label", *[f"recs/{n}" for n in RUNS], "--out", "lab1", cwd=recs)
    return recs / "lab1"


def test_label_on_ray_writes_what_one_process_writes(recs, cluster, lab1):
    bags = [f"recs/{n}" for n in RUNS]
    two = catviz("label", *bags, "--out", "lab2", "--ray-address", cluster, cwd=recs, ray=True)
    same_tree(lab1, recs / "lab2")
    assert sorted(p.name for p in (recs / "lab2").iterdir()) == [PARTS_DIR, *RUNS]
    workers = [line for line in two.stderr.splitlines() if line.startswith("worker ")]
    assert workers and all("frames/s" in w for w in workers)
    assert sum(int(w.split(": ")[1].split()[0]) for w in workers) == len(RUNS)


def test_a_label_run_killed_mid_run_resumes_on_ray_to_the_same_labels(recs, cluster, lab1):
    bags = [f"recs/{n}" for n in RUNS]
    args = ["label", *bags, "--out", "cut"]
    proc = subprocess.Popen(
        catviz_argv(*args), cwd=recs, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )

    def recorded() -> int:  # frames with their line in an index.jsonl
        return sum(p.read_text().count("\n") for p in (recs / "cut").glob("*/index.jsonl"))

    deadline = time.monotonic() + 600
    while proc.poll() is None and not recorded():
        assert time.monotonic() < deadline
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)  # mid-run: no chance to tidy up
    proc.wait()
    assert 1 <= recorded() < 8 * len(RUNS)
    again = catviz(*args, "--ray-address", cluster, cwd=recs, ray=True)
    resumed = sum(int(n) for n in re.findall(r"(\d+) resumed", again.stderr))
    assert resumed >= 1, again.stderr
    same_tree(lab1, recs / "cut")


def echo(job: object) -> object:
    return job


def test_eval_and_export_jobs_make_the_trip_to_a_ray_worker_whole(tmp_path, cluster):
    """label's jobs run on Ray end to end above; eval's and export's are built the same
    way: each comes back from a worker equal to what was sent."""
    from catviz.config import ReplayConfig
    from catviz.core.assets import CATWORLD_CHECKPOINT
    from catviz.eval.evaluate import EvalJob
    from catviz.export.npz import ExportJob
    from catviz.profiles import load_profiles

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # for Ray's workers
    wheeled = load_profiles()["wheeled"]
    jobs = [
        EvalJob(CATWORLD_CHECKPOINT, "fp32", None, tmp_path / "r", {"every": 2}, True, 2, None),
        ExportJob(
            CATWORLD_CHECKPOINT,
            "fp32",
            None,
            2,
            tmp_path / "r",
            (wheeled,),
            tmp_path / "r.npz",
            None,
            1,
            None,
            ReplayConfig(),
        ),
    ]
    back, _ = fan_out(echo, jobs, ["eval", "export"], workers=2, progress=False)
    assert back[0] == jobs[0]
    got = back[1]
    assert isinstance(got, ExportJob) and got.config == jobs[1].config
    assert got.profiles[0].name == "wheeled"
    assert (got.profiles[0].traversability == wheeled.traversability).all()


def test_a_kept_eval_part_is_used_only_for_the_same_job(tmp_path):
    from dataclasses import replace

    from catviz.core.assets import CATWORLD_CHECKPOINT
    from catviz.eval.evaluate import EvalJob, job_key

    rec = tmp_path / "r.bag"
    rec.write_bytes(b"x" * 10)
    job = EvalJob(CATWORLD_CHECKPOINT, "fp32", None, rec, {"every": 1}, True, 2, None)
    key = job_key(job)
    assert job_key(replace(job)) == key
    assert job_key(replace(job, options={"every": 2})) != key
    assert job_key(replace(job, dtype="bf16")) != key
    assert job_key(replace(job, threads=1)) != key
    rec.write_bytes(b"y" * 11)  # the recording changed
    assert job_key(job) != key


RAY_DRIVER = textwrap.dedent(
    """
    import sys, time
    from catviz.jobs.fanout import fan_out
    print("driver up", flush=True)
    fan_out(time.sleep, [300.0, 300.0], ["a", "b"], workers=2, progress=False)
    """
)


def _cmdline(p) -> str:
    try:
        return " ".join(p.cmdline())
    except psutil.Error:  # gone, or a zombie
        return ""


def _listening(procs) -> list[tuple[str, str, int]]:
    """(process name, address, port) of every listening TCP socket of ``procs``."""
    out = []
    for p in procs:
        try:
            for c in p.net_connections(kind="inet"):
                if c.status == psutil.CONN_LISTEN:
                    out.append((p.name(), c.laddr.ip, c.laddr.port))
        except psutil.Error:
            pass
    return out


def _running(procs) -> list:
    alive = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                alive.append(p)
        except psutil.Error:
            pass
    return alive


def test_the_local_ray_listens_on_loopback_only_and_dies_with_a_killed_driver(tmp_path):
    log = (tmp_path / "driver.log").open("w")
    driver = subprocess.Popen(
        [sys.executable, "-c", RAY_DRIVER],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=log,
        text=True,
    )
    me = psutil.Process(driver.pid)
    below: list = []
    try:
        assert driver.stdout.readline().strip() == "driver up"
        deadline = time.monotonic() + 120
        while True:  # until both tasks run: every kind of Ray process is up
            below = [
                p for p in me.children(recursive=True) if "catviz.core.procs" not in _cmdline(p)
            ]
            if sum("run_job" in _cmdline(p) for p in below) >= 2:
                break
            assert driver.poll() is None, (tmp_path / "driver.log").read_text()[-3000:]
            assert time.monotonic() < deadline
            time.sleep(0.2)
        time.sleep(1.0)  # agents open their ports as they start
        below = [p for p in me.children(recursive=True) if "catviz.core.procs" not in _cmdline(p)]
        ports = _listening([me, *below])
        assert {"gcs_server", "raylet"} <= {name for name, _, _ in ports}, ports
        assert all(ip in LOOPBACK for _, ip, _ in ports), ports
    finally:
        driver.send_signal(signal.SIGKILL)  # no finally, no atexit: only the reaper is left
        driver.wait()
    deadline = time.monotonic() + 10
    while _running(below) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _running(below), [_cmdline(p)[:60] for p in _running(below)]


def test_ray_addresses_are_checked_before_any_work():
    assert check_ray_address("auto") is None
    assert check_ray_address("10.0.0.5:6379") == ("10.0.0.5", 6379)
    assert check_ray_address("[::1]:6379") == ("::1", 6379)
    assert check_ray_address("head-node.lan:6379") == ("head-node.lan", 6379)
    for bad, why in (
        ("ray://head:10001", "Ray Client"),
        ("http://head:8265", "http:// URL"),
        ("head", "not an address"),
        ("head:0", "not an address"),
        ("head:70000", "not an address"),
        ("head:63 79", "not an address"),
        (":6379", "not an address"),
        ("", "not an address"),
        ("he$ad:6379", "not a host name"),
    ):
        with pytest.raises(CatvizError, match=why):
            check_ray_address(bad)


def test_a_ray_address_that_does_not_answer_is_one_line_at_once(recs):
    t0 = time.monotonic()
    bags = [f"recs/{n}" for n in RUNS]
    out = catviz(
        "label", *bags, "--out", "nolab", "--ray-address", "127.0.0.1:1", cwd=recs, code=2, ray=True
    )
    assert time.monotonic() - t0 < 60
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "127.0.0.1:1: nothing answers there" in lines[0], out.stderr
    assert not (recs / "nolab").exists()
    bad = catviz(
        "label",
        *bags,
        "--out",
        "nolab",
        "--ray-address",
        "ray://HEAD:10001",
        cwd=recs,
        code=2,
        ray=True,
    )
    assert len(bad.stderr.strip().splitlines()) == 1 and "Ray Client" in bad.stderr
    # a port that accepts and never answers as Ray does: one line after the timeout
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        port = silent.getsockname()[1]
        script = (
            "import sys, catviz.jobs.fanout as f; f.RAY_CONNECT_TIMEOUT_S = 3.0; "
            "from catviz.cli import main; "
            f"sys.argv = ['catviz', 'label', *{bags!r}, '--out', 'nolab', "
            f"'--ray-address', '127.0.0.1:{port}']; main()"
        )
        t0 = time.monotonic()
        hung = subprocess.run(
            [sys.executable, "-c", script], cwd=recs, capture_output=True, text=True, timeout=120
        )
    assert hung.returncode == 2 and time.monotonic() - t0 < 60, hung.stderr[-2000:]
    assert "no Ray cluster answered in 3 s" in hung.stderr.strip().splitlines()[-1]
    assert "Traceback" not in hung.stderr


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
def test_a_job_that_fails_once_is_retried_and_one_that_always_fails_is_named(
    tmp_path, workers, request
):
    if workers > 1:
        request.getfixturevalue("cluster")  # on the module's Ray, not a new one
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


def test_largest_jobs_go_first_and_results_keep_the_jobs_order(tmp_path, cluster):
    from catviz.jobs.fanout import largest_first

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
    from catviz.jobs.fanout import path_bytes

    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "a.db3").write_bytes(b"x" * 10)
    (tmp_path / "bag" / "metadata.yaml").write_bytes(b"y" * 5)
    (tmp_path / "one.bag").write_bytes(b"z" * 7)
    assert path_bytes(tmp_path / "bag") == 15
    assert path_bytes(tmp_path / "one.bag") == 7


def test_workers_without_ray_say_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if the extra were not installed
    with pytest.raises(CatvizError, match=r"pip install 'catviz\[ray\]'"):
        fan_out(flaky, [], [], workers=2, progress=False)


def test_a_ray_that_cannot_start_is_one_line(monkeypatch):
    def broken_init(**kwargs):
        raise RuntimeError("Failed to start the GCS server\nmore lines")

    monkeypatch.setattr(ray, "init", broken_init)
    failed = pytest.raises(CatvizError, match=r"--workers 2: Ray did not start \(Failed to start")
    with failed, local_ray(2):
        pass
