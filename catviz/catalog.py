"""The dataset catalogue: which catworld recordings catviz ships, and the seed splits.

A leaf module (it imports only :mod:`catviz.core.assets`), so the command line, the
readers of many recordings (:mod:`catviz.io.recordings`), synth, train, eval and drive all
name runs and splits the same way without loading a renderer or a model:

- :data:`BUNDLED_RUNS`: the runs in ``recordings/`` with their train/test split
  (:data:`TEST_SPLIT` is held out of every training); the demo (:data:`DEMO_PAIR`);
- the seed splits of ``catviz synth --split``: :func:`split_runs` names the runs of
  train, val and test, :func:`split_of_run_name` tells a run's split from its name.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from catviz.core.assets import DEMO_RECORDING
from catviz.core.assets import RECORDINGS_DIR as RECORDINGS_DIR  # its home; named here too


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

# What `catviz replay` with no argument shows: a catworld v2 test-split run (a layout no
# model was trained on) where the legged robot steps over a kerb and crosses mud that the
# wheeled robot must avoid; its paired wheeled run is bundled beside it.
# A wheel ships the legged run only (catviz.core.assets.WHEEL_FILES).
DEMO_PAIR: tuple[str, ...] = (DEMO_RECORDING.name, "street-kerb-s3000_wheeled")
DEFAULT_DEMO_RECORDING: Path = DEMO_RECORDING
# The demo's model views: the pair's two robots side by side (a bag of one's own shows
# every profile of the checkpoint).
DEMO_PROFILES: tuple[str, ...] = ("wheeled", "legged")


def split_of(scene: str, robot: str) -> str:
    """``"train"``/``"test"`` for a bundled run, ``"none"`` for any other."""
    for run in BUNDLED_RUNS:
        if (run.scene, run.robot) == (scene, robot):
            return run.split
    return "none"


# ------------------------------------------------------------------------ seed splits
#
# ``catviz synth --split train|val|test`` renders N seeds of every scene type. Every scene
# builds a different layout per seed, so the splits are disjoint *layouts*: train and val
# use their own seed ranges over TRAIN_SCENES; test uses unseen seeds of every training
# type plus the whole scene type HELD_OUT_SCENE, which train and val never contain.

# Every scene type catviz.synth.scenes builds, named here so that the command line can
# list and check them without loading the renderer (numba).
SCENE_NAMES: tuple[str, ...] = (
    "stairs-plaza",
    "forest-trail",
    "rocky-passage",
    "street-kerb",
    "mud-field",
)
TRAIN_SCENES: tuple[str, ...] = ("stairs-plaza", "forest-trail", "street-kerb", "mud-field")
HELD_OUT_SCENE = "rocky-passage"
SPLIT_NAMES: tuple[str, ...] = ("train", "val", "test")
SPLIT_SEED_BASE: dict[str, int] = {"train": 1000, "val": 2000, "test": 3000}
SPLIT_ROBOTS: tuple[str, ...] = ("wheeled", "legged")
DEFAULT_SPLIT_SEEDS = 3
_SPLIT_RUN = re.compile(r"^(?P<scene>[a-z-]+)-s(?P<seed>\d+)_(?P<robot>[a-z]+)$")


@dataclass(frozen=True)
class SplitRun:
    """One run of a seed split: folder ``<scene>-s<seed>_<robot>``."""

    scene: str
    seed: int
    robot: str
    split: str

    @property
    def name(self) -> str:
        return split_run_name(self.scene, self.seed, self.robot)


def split_run_name(scene: str, seed: int, robot: str) -> str:
    """Folder name of a split run, e.g. ``street-kerb-s1002_legged``."""
    return f"{scene}-s{seed}_{robot}"


def split_scenes(split: str) -> tuple[str, ...]:
    """Scene types of a split: the training types, plus the held-out type for ``test``."""
    return (*TRAIN_SCENES, HELD_OUT_SCENE) if split == "test" else TRAIN_SCENES


def split_runs(split: str, n_seeds: int = DEFAULT_SPLIT_SEEDS) -> list[SplitRun]:
    """The runs of a split, in a fixed order: scene types x seeds x (wheeled, legged).

    Seeds are ``SPLIT_SEED_BASE[split] + 0 .. n_seeds - 1``, so the splits never share a
    layout (for n_seeds < 1000) and the same arguments always name the same runs.
    """
    if split not in SPLIT_SEED_BASE:
        raise ValueError(f"unknown split {split!r}; choose one of: {', '.join(SPLIT_NAMES)}")
    base = SPLIT_SEED_BASE[split]
    return [
        SplitRun(scene, base + i, robot, split)
        for scene in split_scenes(split)
        for i in range(n_seeds)
        for robot in SPLIT_ROBOTS
    ]


def split_of_run_name(name: str) -> str | None:
    """``"train"``/``"val"``/``"test"`` of a split run's folder name, None for other names.

    A run of the held-out scene type is ``"test"`` whatever its seed.
    """
    m = _SPLIT_RUN.match(name)
    if m is None:
        return None
    if m["scene"] == HELD_OUT_SCENE:
        return "test"
    seed = int(m["seed"])
    for split, base in sorted(SPLIT_SEED_BASE.items(), key=lambda kv: -kv[1]):
        if base <= seed < base + 1000:
            return split
    return None


def default_split_dir(split: str) -> Path:
    """Where ``catviz synth --split`` writes by default: ``~/.cache/catviz/catworld/<split>``."""
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "catviz" / "catworld" / split
