"""Throughput on a busy machine: replay, export and a drive step, idle and under load.

Each command runs in a fresh process (its start-up counts), four times over: on its
own ("idle"), beside two processes that spin on a core each in their own sessions, as
another user's jobs would ("spin"), the same two started from this session, as a CI
job's parallel steps or a user's own background jobs would ("spin-here"), and beside a
torch job in its own session that multiplies matrices on torch's default threads
("torch"). With the kernel's autogroup scheduling on (a desktop's default), CPU time is
shared between sessions first: beside "spin" a command gets a third of two cores
whatever it does. Prints one markdown table, with the targets of issue 25:

- loaded time <= 1.6x idle, in both loaded cases;
- replay (demo recording, shipped model, Rerun logging to --save): steady idle >= 15
  frames/s with 2 profiles and >= 10 with 4; the first frame <= 3 s after the command
  starts; frames 1-30 at >= 70 % of the steady rate;
- the maps unchanged: max |T - T_ref| over every frame and profile, against a
  reference run on one thread that scores with the full-resolution features (the
  formula before the low-resolution scoring, ``CATModel.forward``).

    python benchmarks/contention.py                   # the whole table (~5 min idle)
    python benchmarks/contention.py --only replay2 --loads idle,spin --seconds 6

Loads and measurements share the machine: run it where nothing else runs, and say so
when you quote it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT / "recordings" / "street-kerb-s3000_legged"
TARGET_LOADED_RATIO = 1.6
TARGET_FIRST_FRAME_S = 3.0
TARGET_EARLY_SHARE = 0.7  # frames 1-30 against the steady rate
TARGET_STEADY = {2: 15.0, 4: 10.0}  # frames/s by profile count, idle
EARLY_FRAMES = 30
PROFILES = {2: "wheeled,legged", 4: "wheeled,legged,differential,atv"}

# The measured process: the real command line (catviz.cli.main). For replay, two hooks
# that only watch: when each frame was logged (log_frame, on the main thread, in order)
# and the maps each frame produced (Pipeline.process, wherever it ran). --reference
# scores as CATModel.forward does, with the full-size features u.
COMMAND_CHILD = r"""
import json, sys, time
t_start = float(sys.argv[1]); maps_out = sys.argv[2]; argv = sys.argv[3:]
import numpy as np
if "--reference" in argv:
    argv.remove("--reference")
    from catviz.cat.model import CATModel
    def infer(self, f_vis, semantic, idx):
        o = self.forward(f_vis, semantic, idx)
        return o.modulated, o.scores
    CATModel.infer = infer
maps, logged = {}, []
if argv[0] == "replay":
    import catviz.pipeline as pipeline
    import catviz.replay.run as run
    process, log_frame = pipeline.Pipeline.process, run.log_frame
    def watched_process(self, frame):
        result = process(self, frame)
        t = result.maps.traversability
        maps[frame.index] = np.stack([t[k] for k in sorted(t)])
        return result
    def watched_log(*args, **kwargs):
        log_frame(*args, **kwargs)
        logged.append((time.time() - t_start, time.process_time()))
    pipeline.Pipeline.process, run.log_frame = watched_process, watched_log
from catviz.cli import main
sys.argv = ["catviz", *argv]
try:
    main()
except SystemExit as exc:
    if exc.code:
        raise
if maps:
    np.save(maps_out, np.stack([maps[i] for i in sorted(maps)]))
print(json.dumps({"logged": logged, "end": time.time() - t_start,
                  "cpu": time.process_time()}))
"""

DRIVE_CHILD = r"""
import json, sys, time
t_start = float(sys.argv[1]); out = sys.argv[2]; steps = int(sys.argv[3])
threads = None if sys.argv[4] == "-" else int(sys.argv[4])
from catviz.core.threads import apply_threads
apply_threads(threads)
from catviz.core.assets import trained_checkpoint
from catviz.cat.inference import CATRunner
from catviz.drive.trial import MapSources, TrialConfig, drive_trial
from catviz.synth.renderer import compile_renderer
compile_renderer()
runner = CATRunner.from_checkpoint(trained_checkpoint())
marks = []
cfg = TrialConfig("street-kerb", 3000, "wheeled", "cat", 5.0, steps / 5.0, 0.0, 0.0)
drive_trial(cfg, out, MapSources(runner=runner),
            progress=lambda done, total: marks.append(time.perf_counter()))
steps_s = sorted(b - a for a, b in zip(marks[2:], marks[3:]))
print(json.dumps({"step_s": steps_s[len(steps_s) // 2], "steps": len(marks),
                  "end": time.time() - t_start, "cpu": time.process_time()}))
"""

SPIN = "while True: pass"
TORCH_JOB = (
    "import torch\n"
    "a = torch.randn(1024, 1024)\n"
    "print('ready', flush=True)\n"
    "while True:\n"
    "    a = torch.tanh(a @ a)\n"
)


@dataclass
class Row:
    what: str
    load: str
    wall_s: float
    cpu_s: float
    first_s: float | None = None
    first_cpu_s: float | None = None  # CPU seconds of the process up to its first frame
    steady_cpu_ms: float | None = None  # CPU ms per frame past frame 30, all threads
    early_fps: float | None = None
    steady_fps: float | None = None
    step_ms: float | None = None
    diff: float | None = None
    f16_steps: float | None = None  # export: the largest difference in float16 steps
    loadavg: float = 0.0


class Load:
    """Background processes for one case (see ``__enter__``); stopped on exit."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.procs: list[subprocess.Popen] = []

    def __enter__(self) -> Load:
        if self.kind in ("spin", "spin-here"):
            # "spin": another user's jobs (own sessions: the kernel's autogroup shares the
            # CPU between sessions, so the measured command gets a third of two cores
            # whatever its thread count). "spin-here": jobs started from the same shell
            # or CI job (one session: the CPU is shared thread by thread).
            for _ in range(2):
                self.procs.append(
                    subprocess.Popen(
                        [sys.executable, "-c", SPIN], start_new_session=self.kind == "spin"
                    )
                )
            time.sleep(1.0)
        elif self.kind == "torch":
            # a user's plain torch script: default threads, default OpenMP wait policy
            env = {k: v for k, v in os.environ.items() if not k.startswith(("OMP_", "KMP_"))}
            proc = subprocess.Popen(
                [sys.executable, "-c", TORCH_JOB],
                stdout=subprocess.PIPE,
                text=True,
                env=env,
                start_new_session=True,
            )
            self.procs.append(proc)
            assert proc.stdout is not None
            proc.stdout.readline()  # "ready": torch imported, the loop starts
            time.sleep(1.0)
        return self

    def __exit__(self, *exc: object) -> None:
        for proc in self.procs:
            proc.kill()
            proc.wait()


def run_child(code: str, args: list[str]) -> dict:
    """Run ``code`` in a fresh interpreter; its last stdout line is JSON. The start time
    is taken here, before the process exists: start-up counts."""
    t_start = time.time()
    proc = subprocess.run(
        [sys.executable, "-c", code, repr(t_start), *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    if proc.returncode != 0:
        sys.exit(f"benchmark child failed ({' '.join(args[:3])}):\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def replay_row(
    what: str, load: str, n_profiles: int, work: Path, seconds: float, threads: list[str]
) -> tuple[Row, np.ndarray]:
    maps = work / f"{what}-{load}.npy"
    args = [str(maps), "replay", str(DEMO), "--save", str(work / "out.rrd"), "-q"]
    args += ["--profiles", PROFILES[n_profiles], "--end", str(seconds), *threads]
    r = run_child(COMMAND_CHILD, args)
    t = [wall for wall, _ in r["logged"]]
    cpu = [c for _, c in r["logged"]]
    early = min(EARLY_FRAMES, len(t))
    row = Row(what, load, r["end"], r["cpu"], first_s=t[0], loadavg=os.getloadavg()[0])
    row.first_cpu_s = cpu[0]
    if early > 1:
        row.early_fps = (early - 1) / (t[early - 1] - t[0])
    if len(t) > early:
        row.steady_fps = (len(t) - early) / (t[-1] - t[early - 1])
        # the machine's load does not change this much: the work per frame
        row.steady_cpu_ms = (cpu[-1] - cpu[early - 1]) / (len(t) - early) * 1e3
    return row, np.load(maps)


def export_row(
    load: str, work: Path, frames: int, threads: list[str], reference: bool = False
) -> tuple[Row, np.ndarray]:
    out = work / f"export-{load}"
    shutil.rmtree(out, ignore_errors=True)
    cmd = [
        "export",
        str(DEMO),
        "--out",
        str(out),
        "--profiles",
        PROFILES[2],
        "--max-frames",
        str(frames),
        "--no-progress",
        *threads,
    ]
    r = run_child(COMMAND_CHILD, ["-", *cmd, *(["--reference"] if reference else [])])
    with np.load(out / f"{DEMO.name}.npz") as z:
        t = np.stack([z[f"T/{p}"] for p in sorted(PROFILES[2].split(","))], axis=1)
    return Row("export", load, r["end"], r["cpu"], loadavg=os.getloadavg()[0]), t


def drive_row(load: str, work: Path, steps: int, threads: list[str]) -> Row:
    out = work / f"drive-{load}"
    shutil.rmtree(out, ignore_errors=True)
    n = threads[1] if threads else "-"
    r = run_child(DRIVE_CHILD, [str(out), str(steps), n])
    return Row(
        "drive step",
        load,
        r["end"],
        r["cpu"],
        step_ms=r["step_s"] * 1e3,
        loadavg=os.getloadavg()[0],
    )


def fmt(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def print_table(rows: list[Row]) -> None:
    idle = {r.what: r for r in rows if r.load == "idle"}
    print(
        "| what | load | wall s | x idle | CPU s | first frame s (CPU s) | frames 1-30 /s "
        "| steady /s | steady CPU ms/frame | early/steady | step ms | max abs dT | load avg |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        base = idle.get(r.what)
        key = r.step_ms if r.what == "drive step" else r.wall_s
        ref = None if base is None else (base.step_ms if r.what == "drive step" else base.wall_s)
        ratio = None if ref in (None, 0) or key is None else key / ref
        share = None if r.early_fps is None or not r.steady_fps else r.early_fps / r.steady_fps
        print(
            f"| {r.what} | {r.load} | {r.wall_s:.1f} | {fmt(ratio, '.2f')} | {r.cpu_s:.1f} "
            f"| {fmt(r.first_s, '.2f')}"
            f"{'' if r.first_cpu_s is None else f' ({r.first_cpu_s:.2f})'} "
            f"| {fmt(r.early_fps, '.1f')} | {fmt(r.steady_fps, '.1f')} "
            f"| {fmt(r.steady_cpu_ms, '.0f')} | {fmt(share, '.0%')} | {fmt(r.step_ms, '.0f')} "
            f"| {fmt(r.diff, '.1e')}"
            f"{'' if r.f16_steps is None else f' ({r.f16_steps:.0f} fp16 step)'} "
            f"| {r.loadavg:.1f} |"
        )
    print(
        f"\ntargets: x idle <= {TARGET_LOADED_RATIO} loaded; idle steady >= "
        f"{TARGET_STEADY[2]:.0f} /s (2 profiles), >= {TARGET_STEADY[4]:.0f} /s (4); first "
        f"frame <= {TARGET_FIRST_FRAME_S:.0f} s; frames 1-{EARLY_FRAMES} >= "
        f"{TARGET_EARLY_SHARE:.0%} of steady; maps unchanged (max abs dT against a "
        "one-thread run that scores with full-size features). 'x idle' of a drive step is "
        "its median step time's; wall s includes start-up; first frame: wall seconds after "
        "the command started (its process's CPU seconds to then); steady CPU ms/frame: the "
        "process's CPU time (all threads) per frame past frame 30, what the load changes "
        f"least ({os.cpu_count()} cores at {TARGET_STEADY[2]:.0f} frames/s allow "
        f"{os.cpu_count() * 1e3 / TARGET_STEADY[2]:.0f} ms); load avg: the 1-minute load "
        f"average after each run (its own load and the case's included), on {os.cpu_count()} "
        "CPUs."
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--only",
        default="replay2,replay4,export,drive",
        help="comma-separated: replay2, replay4, export, drive",
    )
    ap.add_argument(
        "--loads",
        default="idle,spin,spin-here,torch",
        help="idle, spin (two spinners, their own sessions), spin-here (two spinners in "
        "this session), torch",
    )
    ap.add_argument(
        "--seconds",
        type=float,
        default=12.0,
        help="replay this many seconds of the demo (10 frames/s; 12 = all)",
    )
    ap.add_argument("--export-frames", type=int, default=60)
    ap.add_argument("--drive-steps", type=int, default=12)
    ap.add_argument("--threads", type=int, default=None, help="--threads of every command")
    args = ap.parse_args()
    threads = [] if args.threads is None else ["--threads", str(args.threads)]
    only = args.only.split(",")
    loads = args.loads.split(",")
    work = Path(tempfile.mkdtemp(prefix="catviz-contention-"))
    print(
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the start; "
        f"work in {work}",
        file=sys.stderr,
    )
    rows: list[Row] = []
    try:
        for n in (2, 4):
            what = f"replay{n}"
            if what not in only:
                continue
            _, ref = replay_row(
                what, "ref", n, work, args.seconds, ["--threads", "1", "--reference"]
            )
            for load in loads:
                with Load(load):
                    row, t = replay_row(what, load, n, work, args.seconds, threads)
                row.what = f"replay, {n} profiles"
                row.diff = float(np.abs(t - ref).max()) if t.shape == ref.shape else None
                rows.append(row)
                print(f"done: {row.what}, {load}", file=sys.stderr)
        if "export" in only:
            _, ref_t = export_row("ref", work, args.export_frames, ["--threads", "1"], True)
            for load in loads:
                with Load(load):
                    row, t = export_row(load, work, args.export_frames, threads)
                # export stores T as float16: a 1e-7 change can round to the next float16
                # (4.9e-4 apart at 0.25-0.5); the diff is also counted in those steps
                diff = np.abs(t.astype(np.float32) - ref_t.astype(np.float32))
                row.diff = float(diff.max())
                row.f16_steps = float((diff / np.spacing(np.abs(ref_t))).max())
                rows.append(row)
                print(f"done: export, {load}", file=sys.stderr)
        if "drive" in only:
            for load in loads:
                with Load(load):
                    rows.append(drive_row(load, work, args.drive_steps, threads))
                print(f"done: drive, {load}", file=sys.stderr)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print_table(rows)


if __name__ == "__main__":
    main()
