"""Dense positive masks grown from a route over the segmenter's terrain segments.

The paper densifies the projected trajectory with GroundingDINO + SAM 2: "segment the
ground region the robot drove on". Neither model runs offline here. This is the same
idea on what does run: the frozen segmenter's class map is cut into connected segments
(one class each), and every segment the route covers with at least ``min_cells`` cells
becomes part of the dense mask. So a route across a paved square labels the square, a
route through mud labels the mud patch, and nothing of another class is added.

Why it matters: every pixel outside the positive masks is a NEGATIVE of the InfoNCE
objective. With the buffered ribbon as the only "dense" mask, the grass verge one metre
beside the route is taught as untraversable on every frame, which is what made the
decoder rank worse than the segmenter's own prior on ground truth.

The robot's vector still demotes: a dense segment of mud is kept for the legged robot
and demoted to negatives for the wheeled one (:func:`catviz.train.losses.demote`).

Masks are (H, W) bool in the model's square frame; the class map is the argmax of the
cached (C, s, s) softmax at its native side s (56 for the head segmenter).
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
import torch.nn.functional as F

MIN_CELLS = 3  # segment cells (at the segmenter's side) the route must cover


def segment_mask(seed: np.ndarray, classes: np.ndarray, min_cells: int = MIN_CELLS) -> np.ndarray:
    """Union of the class segments that ``seed`` covers, at the class map's side.

    seed (s, s) bool: the route's cells; classes (s, s) int: the class map. A segment is a
    4-connected region of one class; it is kept when at least ``min_cells`` of its cells
    are seed cells. Returns (s, s) bool.
    """
    out = np.zeros(classes.shape, bool)
    if not seed.any():
        return out
    for c in np.unique(classes[seed]):
        n, comp = cv2.connectedComponents((classes == c).astype(np.uint8), connectivity=4)
        hits = np.bincount(comp[seed & (classes == c)], minlength=n)
        keep = np.flatnonzero(hits >= min_cells)
        keep = keep[keep > 0]  # label 0 is the background of this class's mask
        if len(keep):
            out |= np.isin(comp, keep)
    return out


def densify(
    route: torch.Tensor, semantic: torch.Tensor, min_cells: int = MIN_CELLS
) -> torch.Tensor:
    """Dense masks for N frames: route (N, S, S) bool, semantic (N, C, s, s) softmax.

    Each frame's route is reduced to the class map's grid (a cell is a route cell when
    any of its pixels is), grown by :func:`segment_mask`, brought back to S x S (nearest)
    and OR-ed with the route itself. Returns (N, S, S) bool.
    """
    n, size = route.shape[0], route.shape[-1]
    side = semantic.shape[-1]
    classes = semantic.argmax(dim=1).numpy()
    cells = F.adaptive_max_pool2d(route[:, None].float(), side)[:, 0].numpy() > 0
    out = np.zeros((n, side, side), bool)
    for i in range(n):
        out[i] = segment_mask(cells[i], classes[i], min_cells)
    up = (
        F.interpolate(torch.from_numpy(out)[:, None].float(), size=(size, size), mode="nearest")[
            :, 0
        ]
        > 0
    )
    return up | route
