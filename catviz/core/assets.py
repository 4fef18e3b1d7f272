"""Where catviz's shipped files live: one definition of each path.

``model/`` holds the robot profiles and the shipped checkpoint, ``recordings/`` the
bundled catworld runs. In a source checkout (an editable install) they are the
checkout's own folders. A wheel carries the files a user needs to run catviz on their
own bag (:data:`WHEEL_FILES`: the profiles, the catworld-only checkpoint's weights, config
and model card, and the demo recording) as package data under ``catviz/_shipped/``, with the
same layout; the other bundled recordings (about 27 MB) and the checkpoints' result
folders stay in the checkout. Nothing here imports the rest of catviz, so any layer may
ask for these paths, and ``setup.py`` reads :data:`WHEEL_FILES` from this file.
"""

from __future__ import annotations

import json
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[1]  # catviz/, this file is catviz/core/assets.py
REPO_ROOT = PACKAGE_DIR.parent  # the checkout; an installed wheel's site-packages
# Where a wheel's copy of model/ and of the demo recording lands (setup.py).
SHIPPED_DIR_NAME = "_shipped"
_SHIPPED = PACKAGE_DIR / SHIPPED_DIR_NAME
ROOT = _SHIPPED if _SHIPPED.is_dir() else REPO_ROOT  # what model/ and recordings/ are under

MODEL_DIR = ROOT / "model"
PROFILES_FILE = MODEL_DIR / "profiles.toml"
# Trained on catworld renders only (Apache-2.0): the model a wheel carries, where
# `catviz train` and `ablate` start, and the baseline beside which `catviz eval --real`
# scores a checkpoint on a real recording.
CATWORLD_CHECKPOINT = MODEL_DIR / "cat-lite"
# Trained on catworld and a real street (KITTI, CC BY-NC-SA 3.0): the default wherever it
# is installed (a checkout). A wheel leaves it out (its licence is non-commercial), so
# there the default is the catworld-only model.
STREET_CHECKPOINT = MODEL_DIR / "cat-lite-street"
# What replay, eval, export and drive run without --checkpoint.
DEFAULT_CHECKPOINT = (
    STREET_CHECKPOINT
    if (STREET_CHECKPOINT / "model.safetensors").is_file()
    else CATWORLD_CHECKPOINT
)
RECORDINGS_DIR = ROOT / "recordings"
# What `catviz replay` with no argument shows (catviz.catalog.DEMO_PAIR says why this run).
DEMO_RECORDING = RECORDINGS_DIR / "street-kerb-s3000_legged"

# What a checkpoint folder needs at run time; its results/ and curves stay in the checkout.
CHECKPOINT_FILES = ("config.json", "model.safetensors", "MODEL_CARD.md")
# Package data of a wheel, relative to the checkout (setup.py copies them): required
# ones fail the build when missing, optional ones are copied when present. The street
# model is not in the wheel: its CC BY-NC-SA weights stay out of an Apache-2.0 package
# (users of a wheel get it from a checkout, or train their own with `train --real`).
WHEEL_FILES: tuple[Path, ...] = (
    PROFILES_FILE.relative_to(ROOT),
    *(CATWORLD_CHECKPOINT.relative_to(ROOT) / name for name in CHECKPOINT_FILES),
    DEMO_RECORDING.relative_to(ROOT) / "metadata.yaml",
    DEMO_RECORDING.relative_to(ROOT) / f"{DEMO_RECORDING.name}.mcap",
)
OPTIONAL_WHEEL_FILES: tuple[Path, ...] = ()


def trained_checkpoint(path: Path = DEFAULT_CHECKPOINT) -> Path | None:
    """``path`` when its config.json says it holds trained weights, else None (a fresh
    checkout before the first training run, or no checkpoint at all)."""
    try:
        meta = json.loads((Path(path) / "config.json").read_text())
    except (OSError, ValueError):
        return None
    return Path(path) if meta.get("provenance", {}).get("trained", False) else None
