"""Peak memory of ``catviz export`` against the length of the recording: it must stay flat.

    python benchmarks/export_memory.py                    # 500 and 5000 frames
    python benchmarks/export_memory.py --frames 1000 --json out.json
    python benchmarks/export_memory.py --checkpoint model/cat-lite   # the shipped model

Each bag is written with rosbags (catviz's BagWriter): 320 x 240 JPEG colour, 16UC1
depth, odometry at 50 Hz, 10 frames a second. Each export runs in a fresh process that
scores two profiles (T, positive masks: ~0.3 MB of arrays a frame); its peak RSS is read
with ``getrusage(RUSAGE_CHILDREN)`` after it exits. Target (issue "Reliability, second
pass"): under 600 MB on a 5,000-frame bag. Before, export held every frame in memory
(1.31 GB at 500 frames with the shipped model).

The model is a random-weight checkpoint of the lite architecture at the real output size
(224 x 224, a per-channel decoder) unless ``--checkpoint`` is given: the arrays per frame,
which is what memory depends on, are the same; the frames per second are not the shipped
model's. torch runs one thread unless OMP_NUM_THREADS says otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from catviz.io.writer import BagWriter

# The test helpers (synthetic worlds) live in tests/: the repo root goes on the path
# when this runs as a script.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from tests._flatworld import START_NS, FlatWorld

S = 1_000_000_000
CAM = "camera_color_optical_frame"
TARGET_MB = 600.0
TARGET_FRAMES = 5000


def write_bag(path: Path, frames: int) -> None:
    """A flat-ground drive of ``frames`` colour + depth frames at 10 Hz."""
    w = FlatWorld()
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (w.height, w.width, 3), dtype=np.uint8)
    jpg = cv2.imencode(".jpg", rgb)[1].tobytes()
    depth = np.full((w.height, w.width), 3000, np.uint16)
    with BagWriter(path, "mcap") as bag:
        info = bag.camera_info(START_NS, CAM, w.K, w.width, w.height)
        bag.write("/camera/color/camera_info", START_NS, info)
        bag.write("/tf_static", START_NS, bag.tf([(START_NS, "base_link", CAM, w.T_base_cam)]))
        for t_s in np.arange(0, frames * 0.1 + 5, 0.02):
            t = START_NS + int(t_s * S)
            bag.write("/odom", t, bag.odometry(t, "odom", "base_link", w.T_odom_base(t_s)))
        for i in range(frames):
            t = START_NS + int(i * 0.1 * S)
            bag.write("/camera/color/image_raw/compressed", t, bag.compressed(t, CAM, jpg, "jpeg"))
            bag.write("/camera/depth/image_raw", t, bag.image(t, CAM, depth, "16UC1"))


def lite_checkpoint(folder: Path) -> Path:
    """A random-weight lite CAT checkpoint with the real 224 x 224 output."""
    from catviz.cat.model import CATConfig
    from catviz.cat.presets import Preset, save_untrained
    from catviz.perception.encoders import EncoderConfig
    from catviz.perception.segmenter import SegmenterConfig
    from catviz.profiles import load_profiles

    cat = CATConfig(
        enc_dim=16,
        fused_dim=16,
        feat_dim=8,
        grid=14,
        decoder_channels=(16, 8, 8, 8),
        spade_hidden=8,
        conditioning="global",  # a per-channel decoder: the same arrays, far fewer convs
    )
    preset = Preset(
        cat=cat.with_profiles(load_profiles()),
        encoder=EncoderConfig(kind="lite", lite_dim=16, lite_widths=(8, 8, 16), image_size=224),
        segmenter=SegmenterConfig(kind="lite", image_size=64, lite_widths=(8, 8, 8)),
    )
    return save_untrained(folder, preset, seed=0)


def child(bag: str, checkpoint: str, out: str) -> None:
    """Run one export and print its own peak RSS (kB) and wall seconds as JSON: the
    RUSAGE_CHILDREN maximum of a process with exactly one child is that child's."""
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "catviz.cli", "export", bag, "--out", out, "--no-progress"]
    cmd += ["--checkpoint", checkpoint, "--profiles", "wheeled,legged", "--robot", "wheeled"]
    # one torch thread: the same arrays, and on a shared machine several times faster
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=6 * 3600, env=env)
    if proc.returncode != 0:
        raise SystemExit(f"export of {bag} failed: {proc.stderr.strip()[-2000:]}")
    files = sorted(Path(out).glob("*.npz"))
    frames = int(np.load(files[0])["stamp_ns"].shape[0]) if files else 0
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    print(
        json.dumps(
            {
                "peak_kb": peak_kb,
                "seconds": time.perf_counter() - t0,
                "frames_exported": frames,
                "file_mb": sum(f.stat().st_size for f in files) / 1e6,
            }
        )
    )


def measure(bag: Path, checkpoint: Path, out: Path) -> dict:
    proc = subprocess.run(
        [sys.executable, __file__, "--child", str(bag), str(checkpoint), str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, nargs="+", default=[500, TARGET_FRAMES])
    ap.add_argument("--checkpoint", type=Path, help="a CAT checkpoint (default: random lite)")
    ap.add_argument("--json", type=Path, help="also write the rows here")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return
    rows = []
    with tempfile.TemporaryDirectory(prefix="catviz-export-mem-") as tmp:
        root = Path(tmp)
        checkpoint = args.checkpoint or lite_checkpoint(root / "ckpt")
        for n in args.frames:
            bag = root / f"drive-{n}"
            write_bag(bag, n)
            got = measure(bag, checkpoint, root / f"out-{n}")
            rows.append({"frames": n, **got, "peak_mb": got["peak_kb"] / 1024})
            # each row as it comes: a long run cut short still says what it measured
            print(json.dumps(rows[-1]), flush=True)
            for f in (root / f"out-{n}").glob("*.npz"):  # 0.1 MB a frame: room for the next
                f.unlink()
    print(f"{'frames':>7} {'exported':>8} {'peak RSS MB':>11} {'file MB':>8} {'s':>7}")
    for r in rows:
        print(
            f"{r['frames']:>7} {r['frames_exported']:>8} {r['peak_mb']:>11.0f} "
            f"{r['file_mb']:>8.1f} {r['seconds']:>7.0f}"
        )
    big = [r for r in rows if r["frames"] >= TARGET_FRAMES]
    if big:
        ok = all(r["peak_mb"] < TARGET_MB for r in big)
        print(
            f"target: < {TARGET_MB:.0f} MB at {TARGET_FRAMES} frames: {'met' if ok else 'NOT met'}"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
