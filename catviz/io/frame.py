"""One colour image with everything assembled for it (:class:`Frame`), and the counts
of a replay (:class:`ReplayStats`): the types every reader of a recording shares."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from catviz.geometry.camera import CameraModel, MillimetreDepth, millimetres_to_metres
from catviz.io.bag import NS_PER_S
from catviz.io.messages import decode_rgb


@dataclass
class Frame:
    """One colour image with everything assembled for it.

    Times are nanoseconds of the recording's own clock. ``T_a_b`` is the pose of b in a.
    ``depth`` is float32 metres at the colour image's resolution, NaN where invalid.
    ``future_T_world_base`` starts with the pose at ``stamp_ns`` and runs over the horizon.
    """

    index: int  # position among the frames replay shows (0, 1, ...)
    # Position of its colour image among the recording's colour messages (0 = the first,
    # read or skipped, kept by --every or not): what the `frame` timeline shows.
    number: int
    stamp_ns: int
    rgb_topic: str
    rgb_msg: object = field(repr=False)
    width: int
    height: int
    camera: CameraModel
    # The recorded depth: uint16 millimetres (16UC1, 0 = invalid) or float32 metres (NaN
    # invalid); read it as ``depth`` (metres, converted on first use) or ``depth_lookup``.
    depth_mm: np.ndarray | None = field(default=None, repr=False)
    depth_m: np.ndarray | None = field(default=None, repr=False)
    depth_offset_s: float | None = None  # depth stamp - colour stamp
    T_world_base: np.ndarray | None = None
    T_base_cam: np.ndarray | None = None
    future_T_world_base: np.ndarray | None = field(default=None, repr=False)
    future_stamps_ns: np.ndarray | None = field(default=None, repr=False)
    ground_truth: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    warnings: list[tuple[str, str]] = field(default_factory=list)  # (kind, message)

    @cached_property
    def rgb(self) -> np.ndarray:
        """HxWx3 uint8 RGB, decoded on first use (replay alone never needs the pixels)."""
        return decode_rgb(self.rgb_msg, self.rgb_topic)

    @cached_property
    def depth(self) -> np.ndarray | None:
        """(H, W) float32 metres, NaN invalid; converted from millimetres on first use
        (replay without a model only ever reads the footprint's box of it)."""
        if self.depth_m is not None:
            return self.depth_m
        return None if self.depth_mm is None else millimetres_to_metres(self.depth_mm)

    @property
    def has_depth(self) -> bool:
        return self.depth_m is not None or self.depth_mm is not None

    @property
    def depth_lookup(self) -> np.ndarray | MillimetreDepth | None:
        """Depth that reads as float32 metres where indexed (``d[roi]``, ``d[rows, cols]``)
        without converting the whole image when it was recorded in millimetres."""
        if "depth" in self.__dict__ or self.depth_mm is None:
            return self.depth
        return MillimetreDepth(self.depth_mm)

    @cached_property
    def jpeg_bytes(self) -> bytes | None:
        """The colour image's JPEG bytes when it was recorded as JPEG, else None.

        Cached: replay asks for them once per entity that shows the image.
        """
        fmt = str(getattr(self.rgb_msg, "format", "")).lower()
        if hasattr(self.rgb_msg, "format") and ("jpeg" in fmt or "jpg" in fmt):
            return np.asarray(self.rgb_msg.data, dtype=np.uint8).tobytes()  # type: ignore[attr-defined]
        return None

    @property
    def stamp_s(self) -> float:
        return self.stamp_ns / NS_PER_S

    @property
    def T_world_cam(self) -> np.ndarray | None:
        if self.T_world_base is None or self.T_base_cam is None:
            return None
        return self.T_world_base @ self.T_base_cam

    def warn(self, kind: str, message: str) -> None:
        self.warnings.append((kind, message))


@dataclass
class ReplayStats:
    """Counts for the end-of-run summary."""

    frames_read: int = 0  # colour messages in the selected time range
    frames_selected: int = 0  # after --every
    frames_shown: int = 0
    frames_synced: int = 0  # with depth and pose
    skipped: Counter = field(default_factory=Counter)  # reason → count
    warnings: Counter = field(default_factory=Counter)  # kind → count
    notes: list[str] = field(default_factory=list)  # once-per-run remarks
