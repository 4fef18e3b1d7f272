"""Peak memory of ``catviz replay --save`` on a bag of size-bomb images, next to a clean one.

    python benchmarks/faults.py                 # 100 frames, every other one a bomb
    python benchmarks/faults.py --frames 300 --json out.json

Each colour image is a real 640 x 480 JPEG; in the bomb bag every other one has its SOF
header rewritten to claim 60000 x 60000 pixels (decoding that would need ~10 GB), and
every compressedDepth PNG likewise. Each bag is replayed in a fresh process; its peak
RSS is read with ``getrusage(RUSAGE_CHILDREN)`` after it exits. Target: the bomb bag
under 1 GB peak RSS (issue "Reliability"), with the bombs skipped and counted.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from catviz.io.writer import BagWriter, claim_size

# The test helpers (synthetic bags, random-weight models) live in tests/: the repo root
# goes on the path when this runs as a script.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from tests._flatworld import START_NS, FlatWorld

S = 1_000_000_000
CAM = "camera_color_optical_frame"
BOMB = (60000, 60000)
TARGET_MB = 1024.0


def write_bag(path: Path, frames: int, bombs: bool) -> None:
    w = FlatWorld(width=640, height=480)
    rng = np.random.default_rng(0)
    with BagWriter(path, "mcap") as bag:
        bag.write(
            "/camera/color/camera_info", START_NS, bag.camera_info(START_NS, CAM, w.K, 640, 480)
        )
        bag.write("/tf_static", START_NS, bag.tf([(START_NS, "base_link", CAM, w.T_base_cam)]))
        for t_s in np.arange(0, frames * 0.1 + 1, 0.02):
            t = START_NS + int(t_s * S)
            bag.write("/odom", t, bag.odometry(t, "odom", "base_link", w.T_odom_base(t_s)))
        for i in range(frames):
            t = START_NS + int(i * 0.1 * S)
            rgb = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
            jpg = cv2.imencode(".jpg", rgb)[1].tobytes()
            png = cv2.imencode(".png", np.full((480, 640), 2000, np.uint16))[1].tobytes()
            if bombs and i % 2:
                jpg, png = claim_size(jpg, *BOMB), claim_size(png, *BOMB)
            bag.write("/camera/color/image_raw/compressed", t, bag.compressed(t, CAM, jpg, "jpeg"))
            bag.write(
                "/camera/depth/image_raw/compressedDepth",
                t,
                bag.compressed(t, CAM, png, "16UC1; compressedDepth png"),
            )


def child(bag: str, out: str) -> None:
    """Run one replay and print its own peak RSS (kB) and wall seconds as JSON: the
    RUSAGE_CHILDREN maximum of a process with exactly one child is that child's."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "catviz.cli", "replay", bag, "--save", out, "-q", "--no-model"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if proc.returncode != 0:
        raise SystemExit(f"replay of {bag} failed: {proc.stderr.strip()}")
    summary = [
        " ".join(ln.replace("│", " ").split())
        for ln in proc.stdout.splitlines()
        if "│ skipped" in ln or "│ warning" in ln
    ]
    print(
        json.dumps(
            {
                "maxrss_kb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,
                "seconds": time.perf_counter() - t0,
                "summary": summary,
            }
        )
    )


def replay_peak(bag: Path, out: Path) -> tuple[float, float, str]:
    """(peak RSS MB, seconds, the summary's skipped/warning rows) of one replay in a
    fresh process."""
    proc = subprocess.run(
        [sys.executable, __file__, "--child", str(bag), str(out)],
        capture_output=True,
        text=True,
        timeout=900,
        check=True,
    )
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    return got["maxrss_kb"] / 1024.0, got["seconds"], "; ".join(got["summary"])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--child", nargs=2, metavar=("BAG", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(*args.child)
        return
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, bombs in (("size bombs (every other frame)", True), ("clean", False)):
            bag = Path(tmp) / f"{'bomb' if bombs else 'clean'}.mcap"
            write_bag(bag, args.frames, bombs)
            peak, seconds, skipped = replay_peak(bag, Path(tmp) / f"{bag.stem}.rrd")
            rows.append(
                {
                    "bag": name,
                    "frames": args.frames,
                    "peak_rss_mb": round(peak, 1),
                    "seconds": round(seconds, 2),
                    "skipped": skipped,
                }
            )
    print(f"{'bag':32} {'frames':>6} {'peak RSS MB':>12} {'s':>7}  skipped / warned")
    for r in rows:
        print(
            f"{r['bag']:32} {r['frames']:>6} {r['peak_rss_mb']:>12.1f} {r['seconds']:>7.2f}"
            f"  {r['skipped']}"
        )
    bomb = rows[0]["peak_rss_mb"]
    print(
        f"target: size-bomb bag < {TARGET_MB:.0f} MB peak RSS: "
        f"{'met' if bomb < TARGET_MB else 'MISSED'} ({bomb:.0f} MB)"
    )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
