"""Time catworld: scene build, one render per scene, and a short recording.

    python benchmarks/synth.py [--frames 10]

Prints seconds per stage; the regeneration estimate is frames x per-frame time for the
bundled runs (run in parallel by `catviz synth --all --jobs 2`).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from catviz.catalog import BUNDLED_RUNS
from catviz.profiles import load_profiles
from catviz.synth import DEFAULT_DURATION_S, DEFAULT_RATE_HZ, DEFAULT_SEED
from catviz.synth.recorder import RunConfig, record
from catviz.synth.renderer import CameraModel, render
from catviz.synth.scenes import SCENE_NAMES, build_scene
from catviz.synth.trajectories import plan_trajectory, route_key


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=10)
    args = parser.parse_args()
    profiles = load_profiles()
    camera = CameraModel()
    per_frame = []
    for name in SCENE_NAMES:
        t0 = time.perf_counter()
        scene = build_scene(name, DEFAULT_SEED)
        t_build = time.perf_counter() - t0
        prof = profiles["legged"]
        traj = plan_trajectory(
            scene, scene.routes[route_key("legged")], "legged", prof.footprint_width_m, 5.0
        )
        t0 = time.perf_counter()
        for k in range(5):
            render(scene, camera, traj.pose(0.5 * k) @ prof.T_base_cam)
        t_render = (time.perf_counter() - t0) / 5
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            record(RunConfig(name, "legged", DEFAULT_SEED, frames=args.frames), Path(tmp))
            t_frame = (time.perf_counter() - t0) / args.frames
        per_frame.append(t_frame)
        print(
            f"{name:14s} build {t_build:5.2f} s  render {t_render * 1000:5.0f} ms  "
            f"recorded frame {t_frame * 1000:5.0f} ms"
        )
    frames = DEFAULT_DURATION_S * DEFAULT_RATE_HZ * len(BUNDLED_RUNS)
    mean = sum(per_frame) / len(per_frame)
    print(
        f"estimated --all regeneration: {frames * mean / 60:.1f} min on one core, "
        f"~{frames * mean / 120:.1f} min with --jobs 2"
    )


if __name__ == "__main__":
    main()
