"""A spatially held-out part of one recording: the end of its route, never trained on.

A real recording has no separate test split, and its neighbouring frames are near
duplicates, so a random or interleaved split would test on the training frames' twins.
Instead the last ``fraction`` of the route (by distance driven along the pose stream) is
held out, and training also leaves out every frame whose base lies within ``gap_m`` of
that held-out route: what the camera saw just before the held-out part starts (the street
ahead) is not trained on either. :func:`route_holdout` decides; training
(``catviz train --real BAG --hold-out-route F``) and evaluation (``catviz eval --real``)
call the same function, so both see the same split.

Positions are the base's xy in the pose stream's world frame, metres; stamps nanoseconds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from catviz.core.errors import CatvizError

if TYPE_CHECKING:  # the CLI reads the defaults below; reading bags is imported when used
    from catviz.io.frame import Frame
    from catviz.io.index import RecordingIndex

Role = Literal["train", "heldout", "gap"]
DEFAULT_HOLDOUT_FRACTION = 0.25
DEFAULT_GAP_M = 50.0  # about what a car's camera sees ahead on a street
ROUTE_STEP_S = 0.1


@dataclass(frozen=True)
class RouteHoldout:
    """The held-out end of one route.

    heldout_from_ns: frames at or after this stamp are held out. heldout_xy (M, 2): the
    held-out route. gap_m: training frames stay further than this from it.
    route_m / heldout_m: length of the whole route and of its held-out end.
    """

    heldout_from_ns: int
    heldout_xy: np.ndarray
    gap_m: float
    route_m: float
    heldout_m: float
    fraction: float

    def distance_m(self, T_world_base: np.ndarray | None) -> float:
        """xy distance (metres) from a base pose to the held-out route (inf: no pose)."""
        if T_world_base is None:
            return float("inf")
        d = np.linalg.norm(self.heldout_xy - np.asarray(T_world_base)[:2, 3], axis=1)
        return float(d.min())

    def role(self, stamp_ns: int, T_world_base: np.ndarray | None) -> Role:
        """ "heldout" from ``heldout_from_ns`` on; before it "gap" within ``gap_m`` of the
        held-out route (or without a pose), else "train"."""
        if stamp_ns >= self.heldout_from_ns:
            return "heldout"
        if T_world_base is None or self.distance_m(T_world_base) <= self.gap_m:
            return "gap"
        return "train"

    def describe(self, start_ns: int) -> str:
        """One line for logs: where the held-out part starts and how long it is."""
        from catviz.io.bag import NS_PER_S

        return (
            f"held out: the last {self.fraction:.0%} of the route ({self.heldout_m:.0f} of "
            f"{self.route_m:.0f} m, from t = "
            f"{(self.heldout_from_ns - start_ns) / NS_PER_S:.1f} s); "
            f"training frames stay more than {self.gap_m:.0f} m from it"
        )


def route_holdout(
    index: RecordingIndex,
    fraction: float = DEFAULT_HOLDOUT_FRACTION,
    gap_m: float = DEFAULT_GAP_M,
) -> RouteHoldout:
    """The held-out end of ``index``'s route: its last ``fraction`` by distance driven."""
    from catviz.io.bag import NS_PER_S

    if not (np.isfinite(fraction) and 0.0 < fraction < 1.0):
        raise CatvizError(f"hold-out fraction {fraction}: must be in (0, 1), e.g. 0.25")
    if not (np.isfinite(gap_m) and gap_m >= 0.0):
        raise CatvizError(f"hold-out gap {gap_m} m: must be a finite number >= 0")
    samples = index.tf.samples(index.base_frame)
    if index.world_frame is None or len(samples) < 2:
        raise CatvizError(
            f"{index.path}: no pose stream, so no route to hold a part of out; "
            "give it a pose topic (--pose-topic) or leave out the hold-out"
        )
    # The route the camera saw: poses from the first colour image to the last (a pose
    # stream often runs on past the images; that stretch has no frames to hold out).
    first, last = _image_span(index)
    lo, hi = max(int(samples[0]), first), min(int(samples[-1]), last)
    if hi <= lo:
        raise CatvizError(f"{index.path}: no poses while the colour images run")
    stamps = np.arange(lo, hi, int(ROUTE_STEP_S * NS_PER_S), dtype=np.int64)
    res = index.tf.lookup_many(index.world_frame, index.base_frame, stamps)
    stamps, xy = stamps[res.ok], res.T[res.ok][:, :2, 3]
    if len(xy) < 2:
        raise CatvizError(f"{index.path}: fewer than 2 poses along the route")
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    total = float(along[-1])
    if total <= 0.0:
        raise CatvizError(
            f"{index.path}: the robot never moves, so no part of its route can be held out"
        )
    first = int(np.searchsorted(along, (1.0 - fraction) * total))
    return RouteHoldout(
        heldout_from_ns=int(stamps[first]),
        heldout_xy=xy[first:].copy(),
        gap_m=float(gap_m),
        route_m=total,
        heldout_m=total - float(along[first]),
        fraction=float(fraction),
    )


def _image_span(index: RecordingIndex) -> tuple[int, int]:
    """Log times (ns) of the first and last colour image (messages not decoded)."""
    from catviz.io.bag import open_bag

    with open_bag(index.path) as reader:
        conns = [c for c in reader.connections if c.topic == index.choice.rgb]
        stamps = [t for _, t, _ in reader.messages(connections=conns)]
    if not stamps:
        raise CatvizError(f"{index.path}: no colour images on {index.choice.rgb}")
    return min(stamps), max(stamps)


@dataclass(frozen=True)
class FrameFilter:
    """Which frames of a recording to use: ``accept(frame)``; ``tag`` names the selection
    where results of it are stored (the feature cache), e.g. ``-train-h25-g50``."""

    accept: Callable[[Frame], bool]
    tag: str

    def __call__(self, frame: Frame) -> bool:
        return self.accept(frame)


def role_filter(split: RouteHoldout, role: Role) -> FrameFilter:
    """The frames of ``split`` with ``role`` ("train" or "heldout")."""
    tag = f"-{role}-h{round(split.fraction * 100)}-g{round(split.gap_m)}"
    return FrameFilter(lambda f: split.role(f.stamp_ns, f.T_world_base) == role, tag)
