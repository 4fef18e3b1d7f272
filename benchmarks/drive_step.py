"""One closed-loop control step of ``catviz drive``, by stage (render, sensor noise, the
model, the planner), the old step beside the new one, fp32 on the shipped model:

- old: the paper's greedy pursuit, a map every control step (``--planner pursuit``);
- new: the grid planner with a perception update (render, sensor, model, the geometry
  layer and fusion) every ``MAP_EVERY["grid"]`` (3) control steps; the grid carries the
  map in between, the planner plans on it every step (``--planner grid``, the default).

Per stage the median time of one call, and the step: each stage's median times its calls
per control step (1, or 1/3 for the perception stages of the new step), summed; the
issue's target is a step <= 100 ms. Both run one thread (torch and numba), as each
``--workers`` trial does, along the same drive (a straight line at the profile's speed,
so the planners see the same frames).

    python benchmarks/drive_step.py                     # street-kerb, wheeled, 15 updates
    python benchmarks/drive_step.py --updates 20 --scene forest-trail

Timings on a machine others share are inflated by their load: quote the medians, say so.
Each stage is timed twice, wall clock and this process's CPU time (one thread, so the
CPU time is what the stage costs, whatever the neighbours take): two tables.
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba loads (the renderer)

# catviz before numpy, as in the `catviz` command: its __init__ keeps OpenBLAS to one
# thread (numpy is imported in main)
from catviz.cat.inference import CATRunner
from catviz.config import ReplayConfig
from catviz.core.assets import trained_checkpoint
from catviz.core.topics import CAMERA_FRAME
from catviz.drive.trial import MAP_EVERY, base_pose, goal_x
from catviz.geometry.camera import CameraModel, millimetres_to_metres
from catviz.pipeline import footprint_for
from catviz.planner.grid import Goal, GridPlanner, StepLimits, compile_search
from catviz.planner.pursuit import plan_on_map
from catviz.profiles import load_profiles
from catviz.synth.renderer import CameraModel as RenderCamera
from catviz.synth.renderer import compile_renderer, render
from catviz.synth.scenes import build_scene
from catviz.synth.sensor import ColorModel, DepthModel, noisy_depth, sensor_rgb

STAGES = ("render", "sensor", "model", "planner")


def main() -> None:
    import numpy as np
    import torch

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="street-kerb")
    ap.add_argument("--seed", type=int, default=3000)
    ap.add_argument("--updates", type=int, default=15, help="perception updates timed")
    ap.add_argument("--profile", default="wheeled")
    args = ap.parse_args()
    torch.set_num_threads(1)
    compile_renderer()
    compile_search()
    profile = load_profiles()[args.profile]
    scene = build_scene(args.scene, args.seed)
    rc = RenderCamera()
    camera = CameraModel(rc.K, np.zeros(5), rc.width, rc.height, "plumb_bob", CAMERA_FRAME)
    footprint = footprint_for(profile, ReplayConfig())
    runner = CATRunner.from_checkpoint(trained_checkpoint(), dtype="fp32")
    dt = 0.2  # catviz drive's default 5 Hz
    tables = {"wall": [], "cpu": []}
    for name, every in (("old: pursuit", 1), ("new: grid", MAP_EVERY["grid"])):
        rng = np.random.default_rng(0)
        grid = GridPlanner(
            camera,
            profile.T_base_cam,
            profile.planner,
            footprint,
            profile.horizon_m,
            Goal((1.0, 0.0), goal_x(scene)),
            body_length_m=0.5,
            steps=StepLimits.of(profile),  # the geometry layer, as catviz drive has it
        )
        times = {c: {s: [] for s in STAGES} for c in tables}
        steps = (args.updates + 2) * every  # the first two updates warm up
        for k in range(steps):
            x = -3.0 + k * dt * profile.planner.speed_mps
            warm = k < 2 * every
            ticks = [_now()]
            if k % every == 0:
                T = base_pose(scene, x, 0.0, 0.0, profile) @ profile.T_base_cam
                clean = render(scene, rc, T)
                ticks.append(_now())
                rgb = sensor_rgb(clean.rgb, 1.0, ColorModel(), rng)
                depth = millimetres_to_metres(noisy_depth(clean.depth, rc.fx, DepthModel(), rng))
                ticks.append(_now())
                out = runner(rgb, depth, [profile.name])
                trav = (out.traversability[profile.name] + 1) / 2
                ticks.append(_now())
                if every == 1:
                    plan_on_map(
                        trav,
                        camera,
                        profile.T_base_cam,
                        depth,
                        profile.planner,
                        footprint,
                        profile.horizon_m,
                    )
                else:
                    grid.observe(trav, depth, (x, 0.0, 0.0), k * dt)
            else:
                ticks += [ticks[0]] * 3  # no perception on this step
            if every > 1:
                grid.command((x, 0.0, 0.0), k * dt)
            ticks.append(_now())
            if warm:
                continue
            for c, i in (("wall", 0), ("cpu", 1)):
                d = [b[i] - a[i] for a, b in itertools.pairwise(ticks)]
                if k % every == 0:
                    for stage, v in zip(STAGES[:3], d[:3], strict=True):
                        times[c][stage].append(v)
                times[c]["planner"].append(d[3])  # fusion on update steps + the search
        for c in tables:
            med = {s: statistics.median(v) for s, v in times[c].items()}
            per_step = {s: med[s] / every for s in STAGES[:3]}
            per_step["planner"] = statistics.mean(times[c]["planner"])  # updates and plain
            tables[c].append((name, every, med, per_step, sum(per_step.values())))
    print(
        f"load average (1 min) {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; "
        f"fp32, one thread; {args.updates} perception updates each"
    )
    for c, rows in tables.items():
        print(f"\n{c} time: median per call (/ 3: once every 3 control steps); step = per step")
        print("| step | map every | " + " | ".join(STAGES) + " | step |")
        print("|---|---|" + "---|" * (len(STAGES) + 1))
        for name, every, med, per_step, step in rows:
            cells = " | ".join(
                f"{per_step[s] * 1e3:.0f} ms"
                if s == "planner"
                else f"{med[s] * 1e3:.0f} ms" + (f" / {every}" if every > 1 else "")
                for s in STAGES
            )
            print(f"| {name} | {every} | {cells} | {step * 1e3:.0f} ms |")
        print(f"new step / old step: {rows[1][4] / rows[0][4]:.2f}")


def _now() -> tuple[float, float]:
    """(wall, this process's CPU) seconds."""
    return time.perf_counter(), time.process_time()


if __name__ == "__main__":
    main()
