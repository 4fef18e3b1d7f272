"""Where a checkpoint wins or loses Embodiment AUROC on paired planned paths, per scene.

    python benchmarks/planned_paths.py model/cat-lite --recordings out/cat-lite-work/catworld/val
    python benchmarks/planned_paths.py CKPT --recordings DIR --every 8

For each frame with both profiles' ground truth, the paired planned paths of
:mod:`catviz.eval.paired_paths` are planned, and the legged path's exclusive pixels are
split into *hazard* (not wheeled-traversable: stairs, mud, rocks) and *shared* (wheeled-
traversable, just off the wheeled route). Printed per scene type and method (CAT, the
semantic prior, the uniform-capability model):

- ``embw`` / ``embl``: Emb-W / Emb-L of the frame (mean over frames);
- ``embw_haz`` / ``embw_shr``: Emb-W with only the hazard / only the shared pixels as the
  other path: a low ``embw_haz`` means the wheeled map does not push hazards down, a low
  ``embw_shr`` that it prefers the middle of the image (the position prior);
- ``Tw_wex``, ``Tw_haz``, ``Tw_shr``: the wheeled map's mean (T+1)/2 on its own exclusive
  pixels, on the hazard and on the shared pixels; ``Tl_lex``, ``Tl_wex``: the legged map's
  on its own and on the wheeled path's exclusive pixels;
- ``haz``: the hazard share of the legged path's exclusive pixels.

This is how the previous recipe's missing Emb-W was traced to hazards scored 0.57 by the
wheeled map (its detour: 0.76), which the demoted-pixel negatives of the current recipe fix.
Choose settings on the validation split, not the test split.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

from catviz.cat.inference import CATRunner
from catviz.config import ReplayConfig
from catviz.eval.capability import ground_truth_pair
from catviz.eval.defaults import TRACE_WIDTH_FRAC
from catviz.eval.evaluate import PAIR, MethodScores, _square_depth
from catviz.eval.paired_paths import depth_width_fn, plan_paired_paths
from catviz.io.recordings import find_recordings, robot_of
from catviz.io.sync import FrameSource
from catviz.pipeline import footprint_for
from catviz.profiles import load_profiles
from catviz.scoring.metrics import embodiment_auroc

METHODS = ("cat", "semantic_prior", "uniform_capability")
COLUMNS = ("embw", "embl", "embw_haz", "embw_shr", "Tw_wex", "Tw_haz", "Tw_shr", "Tl_lex", "Tl_wex")


def frame_values(scores: dict, masks: dict, wheeled_gt: np.ndarray) -> dict | None:
    """The columns of one frame and method (None: no exclusive pixels on one side)."""
    w, g = masks["wheeled"], masks["legged"]
    lex, wex = g & ~w, w & ~g
    if not lex.any() or not wex.any():
        return None
    haz, shr = lex & ~wheeled_gt, lex & wheeled_gt
    tw, tl = scores["wheeled"], scores["legged"]
    out = {
        "embw": embodiment_auroc(tw, w, g),
        "embl": embodiment_auroc(tl, g, w),
        "Tw_wex": tw[wex].mean(),
        "Tl_lex": tl[lex].mean(),
        "Tl_wex": tl[wex].mean(),
    }
    if haz.any():
        out |= {"embw_haz": embodiment_auroc(tw, wex, haz), "Tw_haz": tw[haz].mean()}
    if shr.any():
        out |= {"embw_shr": embodiment_auroc(tw, wex, shr), "Tw_shr": tw[shr].mean()}
    out["haz"] = haz.sum() / lex.sum()
    return out


def column(
    acc: dict[tuple[str, str, str], list[float]], method: str, scene: str, key: str
) -> list[float]:
    """Every frame's value of ``key`` for ``method`` in ``scene`` ("ALL": every scene)."""
    return [
        v
        for (s, m, k), vs in acc.items()
        for v in vs
        if m == method and k == key and scene in (s, "ALL")
    ]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument(
        "--recordings",
        type=Path,
        required=True,
        help="a folder of catworld runs (held-out included)",
    )
    ap.add_argument("--every", type=int, default=8)
    args = ap.parse_args(argv)
    runner = CATRunner.from_checkpoint(args.checkpoint)
    scores_of = MethodScores(runner, baselines=True)
    profiles, config, n = load_profiles(), ReplayConfig(), runner.out_size
    width_m = max(
        f.width_m + 2 * f.safety_buffer_m
        for f in (footprint_for(profiles[p], config) for p in PAIR)
    )
    acc: dict[tuple[str, str, str], list[float]] = defaultdict(list)
    for rec in find_recordings(args.recordings, allow_test=True):
        probe = FrameSource(rec, config, next(iter(profiles.values())))
        robot = robot_of(probe, rec, profiles)
        scene = rec.name.split("-s")[0]
        for frame in FrameSource(rec, config, profiles[robot], every=args.every, index=probe.index):
            truth = ground_truth_pair(frame.ground_truth, n)
            if truth is None or frame.depth is None:
                continue
            fx = float(frame.camera.scaled_to(n, n).K[0, 0])
            plan = plan_paired_paths(
                truth,
                depth_width_fn(_square_depth(frame.depth, n), fx, width_m, TRACE_WIDTH_FRAC * n),
            )
            if isinstance(plan, str):
                continue
            scores = scores_of(frame.rgb, frame.depth, list(PAIR))
            for method in METHODS:
                values = frame_values(scores[method], plan.masks, truth["wheeled"])
                for key, v in (values or {}).items():
                    acc[(scene, method, key)].append(float(v))
    scenes = sorted({s for s, _, _ in acc})
    for method in METHODS:
        print(method)
        print(f"{'scene':16} {'n':>4} " + " ".join(f"{c:>9}" for c in COLUMNS) + "   haz")
        for scene in [*scenes, "ALL"]:
            cols = {k: column(acc, method, scene, k) for k in (*COLUMNS, "haz")}
            cells = [np.nanmean(cols[c]) if cols[c] else float("nan") for c in COLUMNS]
            print(
                f"{scene:16} {len(cols['embw']):>4} "
                + " ".join(f"{c:9.3f}" for c in cells)
                + f"  {np.mean(cols['haz']):.2f}"
            )


if __name__ == "__main__":
    main()
