"""Dense positive masks for training, read through :mod:`catviz.labels` storage.

A labels folder (``catviz label RUN --out labels/RUN/``) holds one PNG per frame keyed
by the colour image's stamp; the mask to train on is the human-refined one when it
exists, else the machine's (``FrameLabels.mask``). Frames are matched by stamp, so a
recording replayed with ``--every`` still finds its labels.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from catviz.errors import CatvizError


def read_dense_masks(
    folder: Path, stamps_ns: Sequence[int], sizes: Sequence[tuple[int, int]]
) -> list[np.ndarray | None]:
    """Per requested stamp, the (H, W) bool mask of ``folder`` or None when unlabelled.

    sizes: (H, W) of each frame's camera image; a stored mask of another size is a
    CatvizError (labels made from another recording or resolution).
    """
    try:
        from catviz.labels.storage import load_labels
    except ImportError as exc:  # pragma: no cover - the labels package ships with catviz
        raise CatvizError(
            f"cannot read labels in {folder}: catviz.labels is missing ({exc})"
        ) from None
    labels = load_labels(Path(folder))
    out: list[np.ndarray | None] = []
    for stamp, size in zip(stamps_ns, sizes, strict=True):
        lab = labels.get(int(stamp))
        if lab is None:
            out.append(None)
            continue
        mask = np.asarray(lab.mask, dtype=bool)
        if mask.shape != tuple(size):
            raise CatvizError(
                f"{folder}: mask of stamp {stamp} is {mask.shape[::-1]} (W, H), "
                f"the image is {tuple(size)[::-1]}: labels of another recording?"
            )
        out.append(mask)
    return out
