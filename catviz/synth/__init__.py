"""catworld: procedural RGB-D recordings with exact per-embodiment ground truth.

No real robot data can be downloaded here, so catviz renders its own: small outdoor
scenes (:mod:`~catviz.synth.scenes`), ray-cast per pixel (:mod:`~catviz.synth.renderer`)
through realistic sensor models (:mod:`~catviz.synth.sensor`) along per-robot routes
(:mod:`~catviz.synth.trajectories`) with timed events (:mod:`~catviz.synth.events`), with
ground truth per profile (:mod:`~catviz.synth.groundtruth`), written as ROS 2 mcap bags
(:mod:`~catviz.synth.recorder`). ``catviz synth`` is :func:`catviz.synth.commands.synth_command`.

This module only names the bundled recordings, so importing it stays cheap.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
RECORDINGS_DIR = REPO_ROOT / "recordings"
DEFAULT_SEED = 7
DEFAULT_DURATION_S = 12.0
DEFAULT_RATE_HZ = 10.0


@dataclass(frozen=True)
class BundledRun:
    """A recording shipped in ``recordings/``: a ROS 2 bag folder ``<scene>_<robot>``.

    ``split`` is ``"train"`` or ``"test"``; test runs are held out of any training.
    """

    scene: str
    robot: str
    split: str

    @property
    def name(self) -> str:
        return f"{self.scene}_{self.robot}"

    @property
    def path(self) -> Path:
        return RECORDINGS_DIR / self.name


BUNDLED_RUNS: tuple[BundledRun, ...] = (
    BundledRun("stairs-plaza", "wheeled", "train"),
    BundledRun("stairs-plaza", "legged", "train"),
    BundledRun("forest-trail", "wheeled", "train"),
    BundledRun("forest-trail", "legged", "train"),
    BundledRun("rocky-passage", "wheeled", "test"),
    BundledRun("rocky-passage", "legged", "test"),
)
TEST_SPLIT: tuple[str, ...] = tuple(r.name for r in BUNDLED_RUNS if r.split == "test")

# What `catviz replay` with no argument shows: the legged robot climbing the stairs
# (a training run; any bundled run works).
DEFAULT_DEMO_RECORDING: Path = RECORDINGS_DIR / "stairs-plaza_legged"


def split_of(scene: str, robot: str) -> str:
    """``"train"``/``"test"`` for a bundled run, ``"none"`` for any other."""
    for run in BUNDLED_RUNS:
        if (run.scene, run.robot) == (scene, robot):
            return run.split
    return "none"
