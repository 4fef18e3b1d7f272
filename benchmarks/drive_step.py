"""One closed-loop control step of ``catviz drive``, by stage: render, sensor noise, the
model, the planner; medians over a short drive, and the ratio to the 0.3 s render the
planner issue started from (its target: a whole step >= 3x faster, <= 0.1 s).

    python benchmarks/drive_step.py                     # shipped model, fp32 and bf16
    python benchmarks/drive_step.py --steps 20 --scene forest-trail

Run it on an otherwise idle machine: the stages are CPU-bound on both cores.
"""

from __future__ import annotations

import argparse
import statistics
import time

# catviz before numpy, as in the `catviz` command: its __init__ keeps OpenBLAS to one
# thread (numpy is imported in main)
from catviz.assets import trained_checkpoint
from catviz.cat.inference import CATRunner
from catviz.config import ReplayConfig
from catviz.drive.trial import base_pose
from catviz.geometry.camera import CameraModel, millimetres_to_metres
from catviz.pipeline import footprint_for
from catviz.planner.pursuit import plan_on_map
from catviz.profiles import load_profiles
from catviz.synth.renderer import CameraModel as RenderCamera
from catviz.synth.renderer import render
from catviz.synth.scenes import build_scene
from catviz.synth.sensor import ColorModel, DepthModel, noisy_depth, sensor_rgb
from catviz.topics import CAMERA_FRAME

BASELINE_RENDER_S = 0.3  # the starting point for one 320x240 render


def main() -> None:
    import numpy as np

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="street-kerb")
    ap.add_argument("--seed", type=int, default=3000)
    ap.add_argument("--steps", type=int, default=15)
    ap.add_argument("--profile", default="wheeled")
    args = ap.parse_args()
    profile = load_profiles()[args.profile]
    scene = build_scene(args.scene, args.seed)
    rc = RenderCamera()
    camera = CameraModel(rc.K, np.zeros(5), rc.width, rc.height, "plumb_bob", CAMERA_FRAME)
    footprint = footprint_for(profile, ReplayConfig())
    rng = np.random.default_rng(0)
    checkpoint = trained_checkpoint()
    rows = []
    for dtype in ("fp32", "bf16"):
        runner = CATRunner.from_checkpoint(checkpoint, dtype=dtype)
        times: dict[str, list[float]] = {"render": [], "sensor": [], "model": [], "planner": []}
        for k in range(args.steps + 2):  # the first two warm up
            T = base_pose(scene, 0.1 * k, 0.0, 0.0, profile) @ profile.T_base_cam
            t0 = time.perf_counter()
            clean = render(scene, rc, T)
            t1 = time.perf_counter()
            rgb = sensor_rgb(clean.rgb, 1.0, ColorModel(), rng)
            depth = millimetres_to_metres(noisy_depth(clean.depth, rc.fx, DepthModel(), rng))
            t2 = time.perf_counter()
            out = runner(rgb, depth, [profile.name])
            t3 = time.perf_counter()
            plan_on_map(
                (out.traversability[profile.name] + 1) / 2,
                camera,
                profile.T_base_cam,
                depth,
                profile.planner,
                footprint,
                profile.horizon_m,
            )
            t4 = time.perf_counter()
            if k >= 2:
                for name, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
                    times[name].append(dt)
        med = {k: statistics.median(v) for k, v in times.items()}
        rows.append((dtype, med, sum(med.values())))
    print(f"| model | {' | '.join(rows[0][1])} | step | step vs {BASELINE_RENDER_S} s |")
    print("|---|" + "---|" * (len(rows[0][1]) + 2))
    for dtype, med, step in rows:
        cells = " | ".join(f"{v * 1e3:.0f} ms" for v in med.values())
        print(f"| {dtype} | {cells} | {step * 1e3:.0f} ms | {BASELINE_RENDER_S / step:.2f}x |")


if __name__ == "__main__":
    main()
