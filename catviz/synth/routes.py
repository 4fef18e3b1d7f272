"""What a catworld scene asks a robot to drive: legs and routes, in ``odom`` metres.

A leaf: scenes (:mod:`catviz.synth.scenes`) define routes with these, the planner
(:mod:`catviz.synth.trajectories`) turns them into timed poses.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Leg:
    """One drive segment: a polyline in ``odom`` (metres), driven without stopping.

    ``speed_mps`` caps the cruise speed (None = the locomotion default); ``pause_s`` is a
    wait at the end of the leg; ``fast_turn`` makes the spot turn *before* this leg fast.
    """

    points: tuple[tuple[float, float], ...]
    speed_mps: float | None = None
    pause_s: float = 0.0
    fast_turn: bool = False


@dataclass(frozen=True)
class Route:
    """Legs driven one after the other, starting at rest at ``legs[0].points[0]``."""

    legs: tuple[Leg, ...]
    events: tuple = ()  # catviz.synth.events.Event instances, times in s from the start
