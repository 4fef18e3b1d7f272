"""Replay I/O benchmark: frames/s of ``replay --save`` without a model, and peak memory.

Writes 640x480 RGB-D bags (JPEG colour, 16UC1 depth, 50 Hz odometry, like a RealSense on
a robot) of 300 and 1200 frames, replays each in a fresh process (so peak RSS is that of
one replay), and prints a table. Targets (issue 2): >= 100 frames/s, and peak memory for
1200 frames within 1.2x of 300 frames (memory must not grow with bag length).

    python benchmarks/replay_io.py [--frames 300 1200] [--repeats 3] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# The test helpers (synthetic bags, random-weight models) live in tests/: the repo root
# goes on the path when this runs as a script.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from tests._flatworld import FlatWorld, write_flat_bag

CHILD = r"""
import json, resource, sys, time
from pathlib import Path
from catviz.config import ReplayConfig
from catviz.replay import Sink, run_replay
bag, out = Path(sys.argv[1]), sys.argv[2]
t0, c0 = time.perf_counter(), time.process_time()
stats = run_replay(bag, ReplayConfig(), Sink("save", out), show_progress=False).stats
dt, cpu = time.perf_counter() - t0, time.process_time() - c0
peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"frames": stats.frames_shown, "seconds": dt, "cpu_seconds": cpu,
                  "peak_mb": peak_mb}))
"""


def replay_once(bag: Path, out: Path) -> dict:
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(bag), str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, nargs="+", default=[300, 1200])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--keep", type=Path, default=None, help="keep bags here")
    args = parser.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="catviz-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    world = FlatWorld(width=640, height=480, fx=500.0, wall_distance_m=3.0)
    rows = []
    try:
        for n in args.frames:
            bag = work / f"rgbd640_{n}"
            if not bag.exists():
                t0 = time.perf_counter()
                write_flat_bag(bag, "mcap", n_frames=n, world=world)
                print(f"wrote {bag.name} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
            runs = [replay_once(bag, work / f"out_{n}.rrd") for _ in range(args.repeats)]
            fps = [r["frames"] / r["seconds"] for r in runs]
            cpu_ms = [1e3 * r["cpu_seconds"] / r["frames"] for r in runs]
            rows.append(
                {
                    "frames": n,
                    "fps_median": statistics.median(fps),
                    "fps_min": min(fps),
                    "cpu_ms_median": statistics.median(cpu_ms),
                    "peak_mb_median": statistics.median(r["peak_mb"] for r in runs),
                    "rrd_mb": (work / f"out_{n}.rrd").stat().st_size / 1e6,
                }
            )
    finally:
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)

    print(f"\nreplay --save, 640x480 JPEG + 16UC1 depth, no model, {args.repeats} runs each")
    print(
        f"{'frames':>7} {'frames/s (median)':>18} {'frames/s (min)':>15} "
        f"{'CPU ms/frame':>13} {'peak RSS MB':>12} {'.rrd MB':>8}"
    )
    for r in rows:
        print(
            f"{r['frames']:>7} {r['fps_median']:>18.1f} {r['fps_min']:>15.1f} "
            f"{r['cpu_ms_median']:>13.2f} {r['peak_mb_median']:>12.0f} {r['rrd_mb']:>8.0f}"
        )
    print(
        "(CPU ms/frame counts every thread of the replay process, Rerun's writer included;"
        " wall-clock frames/s depend on what else the machine runs)"
    )
    base = rows[0]
    print(
        f"\ntarget >= 100 frames/s: {'met' if base['fps_median'] >= 100 else 'NOT met'} "
        f"({base['fps_median']:.0f} at {base['frames']} frames)"
    )
    if len(rows) > 1:
        ratio = rows[-1]["peak_mb_median"] / base["peak_mb_median"]
        print(
            f"peak memory {rows[-1]['frames']} vs {base['frames']} frames: {ratio:.2f}x "
            f"(target <= 1.2x: {'met' if ratio <= 1.2 else 'NOT met'})"
        )


if __name__ == "__main__":
    main()
