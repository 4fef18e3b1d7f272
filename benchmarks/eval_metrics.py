"""Speed of the per-frame metrics on one 224 x 224 frame (target: under 5 ms a frame).

Times :func:`catviz.scoring.metrics.path_metrics` (Mean Trav., AUROC, AUPRC, Ext.Act.@90R
from one sort) and :func:`~catviz.scoring.metrics.embodiment_auroc` on random float32 score
maps with a path-like positive mask, and scikit-learn's ``roc_auc_score`` +
``average_precision_score`` on the same frame for scale (if installed).

Run: ``python benchmarks/eval_metrics.py [--frames N] [--side 224]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from catviz.scoring.metrics import embodiment_auroc, path_metrics

TARGET_MS = 5.0


def _median_ms(fn: Callable[[int], object], frames: int) -> float:
    times = []
    for i in range(frames):
        t0 = time.perf_counter()
        fn(i)
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--side", type=int, default=224)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    n = args.side
    scores = [rng.random((n, n), dtype=np.float32) for _ in range(args.frames)]
    cols = np.arange(n)[None, :]
    path = np.broadcast_to((cols > n * 0.35) & (cols < n * 0.65), (n, n)).copy()
    path[: n // 3] = False  # a corridor in the lower two thirds
    other = np.roll(path, n // 6, axis=1)
    rows = [
        (
            "path_metrics (4 metrics)",
            _median_ms(lambda i: path_metrics(scores[i], path), args.frames),
        ),
        (
            "embodiment_auroc",
            _median_ms(lambda i: embodiment_auroc(scores[i], path, other), args.frames),
        ),
    ]
    try:
        from sklearn.metrics import average_precision_score, roc_auc_score

        y = path.ravel()
        rows.append(
            (
                "sklearn roc_auc + average_precision",
                _median_ms(
                    lambda i: (
                        roc_auc_score(y, scores[i].ravel()),
                        average_precision_score(y, scores[i].ravel()),
                    ),
                    args.frames,
                ),
            )
        )
    except ImportError:
        pass
    print(f"{n}x{n} frame, median of {args.frames} frames, target < {TARGET_MS:g} ms")
    print(f"| {'what':<38} | ms/frame |")
    print(f"|{'-' * 40}|----------|")
    for name, ms in rows:
        print(f"| {name:<38} | {ms:8.2f} |")


if __name__ == "__main__":
    main()
