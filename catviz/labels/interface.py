"""The label-backend interface: what a backend is given per frame, what it answers, and
the seed rules every mask obeys. A leaf module, so that each backend
(:mod:`catviz.labels.backends`, :mod:`catviz.labels.sam2`) and the labelling loop import it
and never each other. The protocol's three calls are described in
:mod:`catviz.labels.backends`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from catviz.labels.propagate import Propagation
from catviz.labels.seeds import Seeds


@dataclass
class LabelInput:
    """One frame as a backend sees it. ``rgb`` (H, W, 3) uint8; ``depth`` metres or None."""

    index: int
    stamp_ns: int
    rgb: np.ndarray
    depth: np.ndarray | None
    seeds: Seeds


@dataclass
class Step:
    """A backend's answer for one frame: mask (H, W) bool and its confidence in [0, 1]."""

    mask: np.ndarray
    confidence: float | None
    info: dict = field(default_factory=dict)  # backend details for the index (boxes, ...)


@runtime_checkable
class LabelBackend(Protocol):
    """See the module docstring."""

    name: str

    def propose(self, inp: LabelInput) -> Step: ...

    def track(self, inp: LabelInput, prior: Propagation) -> Step: ...

    def restart_from(self, inp: LabelInput, mask: np.ndarray) -> None: ...


def keep_seeded_components(mask: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """The connected parts (8-connectivity) of ``mask`` that touch a seed pixel.

    The label is the ground the robot can reach from where it drove; a similar-coloured
    patch elsewhere (a gravel-coloured wall top) is not connected to it. With no seed
    the mask is returned unchanged.
    """
    if not seeds.any():
        return mask
    _, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    touched = np.unique(comp[seeds & mask])
    touched = touched[touched > 0]
    return np.isin(comp, touched)


def enforce_seeds(mask: np.ndarray, seeds: Seeds) -> np.ndarray:
    """Sure foreground in, sure background out, only parts connected to the path."""
    mask = (mask | seeds.foreground) & ~seeds.background
    return keep_seeded_components(mask, seeds.foreground)
