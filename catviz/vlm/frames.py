"""The frames a VLM sees: uniform over the dataset's colour images, from a seed."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from catviz.config import ReplayConfig
from catviz.io.index import index_recording
from catviz.io.sync import FrameSource
from catviz.profiles import get_profile


@dataclass(frozen=True)
class SampledFrame:
    """One sampled image: which recording, which colour image of it, its stamp (ns)."""

    recording: str
    index: int
    stamp_ns: int
    rgb: np.ndarray = None  # type: ignore[assignment]  # (H, W, 3) uint8

    def to_dict(self) -> dict:
        return {"recording": self.recording, "index": self.index, "stamp_ns": self.stamp_ns}


def sample_positions(counts: list[int], n: int, seed: int) -> list[tuple[int, int]]:
    """``n`` (recording, image index) pairs spread evenly over all ``counts`` images of
    the recordings laid end to end: one per ``total / n`` stretch, at the same seeded
    phase in every stretch (a stratified sample: uniform, and no two frames bunched)."""
    total = sum(counts)
    if total == 0 or n <= 0:
        return []
    n = min(n, total)
    phase = float(np.random.default_rng(seed).uniform())
    flat = np.floor((np.arange(n) + phase) * total / n).astype(int)
    starts = np.cumsum([0, *counts])
    rec = np.searchsorted(starts, flat, side="right") - 1
    return [(int(r), int(f - starts[r])) for r, f in zip(rec, flat, strict=True)]


def sample_frames(
    recordings: list[Path], n: int, seed: int, config: ReplayConfig | None = None
) -> tuple[list[SampledFrame], int]:
    """The sampled frames with their images, and how many sampled images could not be
    decoded (left out, never replaced silently by another)."""
    config = config or ReplayConfig()
    indexes = [index_recording(Path(p), config) for p in recordings]
    counts = [ix.counts.get(ix.choice.rgb, 0) if ix.choice.rgb else 0 for ix in indexes]
    wanted: dict[int, set[int]] = {}
    for r, i in sample_positions(counts, n, seed):
        wanted.setdefault(r, set()).add(i)
    profile = get_profile(config.profile)
    frames: list[SampledFrame] = []
    for r, want in sorted(wanted.items()):
        source = FrameSource(Path(recordings[r]), config, profile.mount, index=indexes[r])
        for frame in source:
            if frame.index in want:
                frames.append(
                    SampledFrame(Path(recordings[r]).name, frame.index, frame.stamp_ns, frame.rgb)
                )
            if frame.index >= max(want):
                break
    return frames, sum(len(w) for w in wanted.values()) - len(frames)
