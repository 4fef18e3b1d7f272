"""``label`` and ``eval`` over the bundled recordings with 1 and 2 workers: wall-clock of
the whole command (a fresh process each, Ray's start included) and the ratio. The
target of the fan-out issue: >= 1.6x with 2 workers on a 2-core machine.

    python benchmarks/fanout.py                        # every bundled recording
    python benchmarks/fanout.py --every 4 --repeats 1
    python benchmarks/fanout.py --commands label --repeats 3

Run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run(args: list[str], cwd: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "catviz.cli", *args],
        cwd=cwd,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=int, default=2, help="every N-th frame")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--commands", default="label,eval", help="comma-separated: label, eval")
    args = ap.parse_args()
    recs = sorted(p for p in (ROOT / "recordings").iterdir() if (p / "metadata.yaml").exists())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for what in args.commands.split(","):
            times: dict[int, list[float]] = {1: [], 2: []}
            for k in range(args.repeats):
                for workers in (1, 2):
                    out = work / f"{what}-{workers}-{k}"
                    extra = ["--no-constant-map", "--no-progress"] if what == "eval" else []
                    times[workers].append(
                        run(
                            [
                                what,
                                *map(str, recs),
                                "--out",
                                str(out),
                                "--every",
                                str(args.every),
                                "--workers",
                                str(workers),
                                *extra,
                            ],
                            work,
                        )
                    )
            t1, t2 = statistics.median(times[1]), statistics.median(times[2])
            rows.append((what, len(recs), t1, t2, t1 / t2))
    print(f"{len(recs)} recordings, every {args.every}, median of {args.repeats}")
    print("| command | recordings | 1 worker (s) | 2 workers (s) | ratio |")
    print("|---|---|---|---|---|")
    for what, n, t1, t2, r in rows:
        print(f"| {what} | {n} | {t1:.1f} | {t2:.1f} | {r:.2f}x |")


if __name__ == "__main__":
    main()
