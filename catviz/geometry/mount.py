"""What reading a recording needs of the robot that drove it, as numbers: where its camera
sits on the base and how far ahead its future path is taken.

:class:`catviz.io.sync.FrameSource` takes a :class:`Mount`; a robot profile gives one
(:attr:`catviz.profiles.RobotProfile.mount`), so the reader does not depend on profiles.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Mount:
    """``T_base_cam``: the camera *optical* frame's pose in base_link (4x4, metres), used
    when the recording's TF has no camera frame; ``horizon_s`` / ``horizon_m``: the
    future path's horizon in seconds and metres of path (a config's own horizon wins);
    ``name``: whose mount it is, for the note that says it was used."""

    T_base_cam: np.ndarray = field(repr=False)
    horizon_s: float
    horizon_m: float
    name: str = "robot"
