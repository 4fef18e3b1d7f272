"""Timed events that stress label propagation, listed in each recording's metadata.

Times are seconds from the start of the recording. Every event a recording contains is
written to ``/catworld/metadata`` (see :func:`event_to_json`), so eval can, for example,
score the frames of an occlusion separately.

- :class:`Pedestrian`: a person (ground-truth class ``person``, not a terrain prompt)
  walks across the robot's path a few metres ahead of it.
- :class:`Exposure`: the camera's exposure jumps by a factor (a sudden brightening or
  darkening of the colour image; depth and ground truth are unchanged).
- :class:`Occlusion`: something covers the lens: the colour image goes dark and every
  depth pixel is invalid (0). Ground truth still describes the scene behind the cover.
- Fast turns are part of the route (a :class:`~catviz.synth.trajectories.Leg` with
  ``fast_turn=True``); the planner reports their times as ``fast_turn`` events.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Pedestrian:
    """A person crossing the robot's path.

    At ``start_s + duration_s / 2`` the person is ``ahead_m`` metres in front of the robot's
    position at that time, on its path; they walk perpendicular to the robot's heading at
    ``speed_mps`` (positive ``direction`` = from the robot's right to its left).
    """

    start_s: float
    duration_s: float = 4.0
    ahead_m: float = 5.0
    speed_mps: float = 1.3
    direction: int = 1
    kind: str = "pedestrian"


@dataclass(frozen=True)
class Exposure:
    """Colour gain ``gain`` (×) from ``start_s`` for ``duration_s``, with a sharp onset."""

    start_s: float
    duration_s: float = 1.5
    gain: float = 1.9
    kind: str = "exposure_change"


@dataclass(frozen=True)
class Occlusion:
    """The lens is fully covered from ``start_s`` for ``duration_s``."""

    start_s: float
    duration_s: float = 0.6
    kind: str = "occlusion"


Event = Pedestrian | Exposure | Occlusion


def active(event: Event | tuple[float, float], t: float) -> bool:
    """Whether time ``t`` (s) lies inside an event's interval [start, start + duration)."""
    if isinstance(event, tuple):
        start, duration = event
    else:
        start, duration = event.start_s, event.duration_s
    return start <= t < start + duration
