"""Label backends: a dense positive mask per frame from the trajectory seeds.

One interface, :class:`LabelBackend`, three calls, each for one frame in time order:

- ``propose(inp)`` starts afresh from the frame's trajectory seeds (first frame, and any
  frame the health check flagged);
- ``track(inp, prior)`` carries the backend's state from the previous frame to this one
  and refines it; ``prior`` is the previous mask warped onto this frame by dense optical
  flow (:mod:`catviz.labels.propagate`), computed once by the labelling loop for both
  backends so that the temporal IoU means the same thing for both;
- ``restart_from(inp, mask)`` makes a stored mask (a human's, or a resumed run's) the
  state to track from, without computing anything for this frame.

Each returns a :class:`Step` with the mask and the backend's own confidence in it:

- ``classic``: :class:`ClassicBackend`, OpenCV GrabCut. Confidence = forward-backward
  consistency of the flow over the propagated mask (share of its pixels whose round
  trip returns within max(1.5 px, 10 % of the flow)); None on a fresh proposal, which
  has no flow to judge.
- ``grounded-sam2``: :class:`catviz.labels.sam2.GroundedSam2Backend`. Confidence = SAM 2's
  predicted IoU of the mask it output.

Every mask contains the frame's sure-foreground seeds and none of its sure background.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from catviz.core.errors import CatvizError
from catviz.labels.interface import LabelBackend, LabelInput, Step, enforce_seeds
from catviz.labels.propagate import Propagation
from catviz.labels.seeds import Seeds

BACKENDS = ("classic", "grounded-sam2")


@dataclass(frozen=True)
class ClassicParams:
    """GrabCut settings (pixels, iterations)."""

    iterations: int = 4
    # Around the ribbon: probable foreground within this many pixels on a fresh proposal,
    # so GrabCut's first foreground model sees the ground next to the path too.
    ring_px: int = 6
    # The warped previous mask is probable foreground after eroding it by this much
    # (its border is where flow errors and real changes are).
    prior_erode_px: int = 2
    seed: int = 0  # OpenCV RNG seed for GrabCut's k-means GMM init: same input, same mask


class ClassicBackend:
    """GrabCut seeded by the trajectory, propagated by optical flow and re-refined.

    Seeding of GrabCut's four-state mask: sure foreground = visible ribbon; sure
    background = clearly-not-ground (:mod:`catviz.labels.seeds`); probable foreground =
    on a fresh proposal a ``ring_px`` band around the ribbon, when tracking the eroded
    flow-warped previous mask; probable background = the rest. No learned model: runs
    offline anywhere; labelling took 211 ms a frame on the held-out catworld runs
    (320x240) and 261 ms on the real street (benchmarks/labels.py), most of it GrabCut.
    """

    name = "classic"

    def __init__(self, params: ClassicParams | None = None) -> None:
        self.params = params or ClassicParams()

    def _grabcut(self, rgb: np.ndarray, seeds: Seeds, probable_fg: np.ndarray) -> np.ndarray:
        if not seeds.has_foreground:
            # Nothing to seed from: GrabCut without a sure foreground is unanchored.
            return enforce_seeds(probable_fg, seeds)
        gc = np.full(seeds.foreground.shape, cv2.GC_PR_BGD, np.uint8)
        gc[probable_fg] = cv2.GC_PR_FGD
        gc[seeds.background] = cv2.GC_BGD
        gc[seeds.foreground] = cv2.GC_FGD
        if not (gc == cv2.GC_BGD).any() and not (gc == cv2.GC_PR_BGD).any():
            return enforce_seeds(np.ones_like(seeds.foreground), seeds)
        bgd = np.zeros((1, 65), np.float64)
        fgd = np.zeros((1, 65), np.float64)
        bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
        cv2.setRNGSeed(self.params.seed)
        try:
            # rect is unused with GC_INIT_WITH_MASK: the empty Rect (what None converts to)
            rect = (0, 0, 0, 0)
            cv2.grabCut(bgr, gc, rect, bgd, fgd, self.params.iterations, cv2.GC_INIT_WITH_MASK)
        except cv2.error:
            # GrabCut refuses a mask with only one class of samples (e.g. a frame that
            # is all ribbon and no background): keep the seeds as they are.
            return enforce_seeds(probable_fg, seeds)
        out = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
        return enforce_seeds(out, seeds)

    def propose(self, inp: LabelInput) -> Step:
        k = 2 * self.params.ring_px + 1
        ring = cv2.dilate(inp.seeds.foreground.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
        return Step(self._grabcut(inp.rgb, inp.seeds, ring), None)

    def track(self, inp: LabelInput, prior: Propagation) -> Step:
        if not inp.seeds.has_foreground:
            # No trajectory in view: GrabCut has no anchor and is not run, so the warped
            # mask is the label as it is. Eroding it here (the margin GrabCut re-grows)
            # shrank a carried label by a 2 px band every frame: ~8 % of its area a frame
            # on 320x240 catworld, until it vanished.
            return Step(enforce_seeds(prior.mask, inp.seeds), prior.consistency)
        e = self.params.prior_erode_px
        probable = prior.mask
        if e > 0:
            probable = (
                cv2.erode(probable.astype(np.uint8), np.ones((2 * e + 1, 2 * e + 1), np.uint8)) > 0
            )
        return Step(self._grabcut(inp.rgb, inp.seeds, probable), prior.consistency)

    def restart_from(self, inp: LabelInput, mask: np.ndarray) -> None:
        # Stateless between frames: the loop keeps the previous image and mask.
        return None


def make_backend(
    name: str, detector: str | None = None, sam: str | None = None, **kwargs
) -> LabelBackend:
    """Build a backend by its CLI name. ``detector``/``sam``: hub ids or local folders."""
    if name == "classic":
        return ClassicBackend()
    if name == "grounded-sam2":
        if not detector or not sam:
            raise CatvizError(
                "--backend grounded-sam2 needs --detector (a GroundingDINO hub id or folder, "
                "e.g. IDEA-Research/grounding-dino-tiny) and --sam (a SAM 2 video hub id or "
                "folder, e.g. facebook/sam2.1-hiera-tiny)"
            )
        from catviz.labels.sam2 import GroundedSam2Backend

        return GroundedSam2Backend.from_pretrained(detector, sam, **kwargs)
    raise CatvizError(f"unknown label backend {name!r}; choose one of: {', '.join(BACKENDS)}")
