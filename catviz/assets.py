"""Where the checkout's shipped files live: one definition of each path.

The repository root, ``model/`` (profiles and the shipped checkpoint), ``recordings/``
(the bundled catworld runs). Nothing here imports the rest of catviz, so any layer may
ask for these paths.
"""

from __future__ import annotations

import json
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
MODEL_DIR = REPO_ROOT / "model"
# The default model, trained on catworld renders only.
SHIPPED_CHECKPOINT = MODEL_DIR / "cat-lite"
# The catworld-only model is the baseline beside which `catviz eval --real` scores a
# checkpoint on a real recording.
CATWORLD_CHECKPOINT = SHIPPED_CHECKPOINT
# Trained on catworld and a real street (KITTI, CC BY-NC-SA 3.0): for real runs; see its
# MODEL_CARD.md for why it is not the default.
STREET_CHECKPOINT = MODEL_DIR / "cat-lite-street"
RECORDINGS_DIR = REPO_ROOT / "recordings"


def trained_checkpoint(path: Path = SHIPPED_CHECKPOINT) -> Path | None:
    """``path`` when its config.json says it holds trained weights, else None (a fresh
    checkout before the first training run, or no checkpoint at all)."""
    try:
        meta = json.loads((Path(path) / "config.json").read_text())
    except (OSError, ValueError):
        return None
    return Path(path) if meta.get("provenance", {}).get("trained", False) else None
