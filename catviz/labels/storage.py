"""On-disk labels of one recording: one PNG mask per frame plus a JSONL index.

Layout of a labels folder (``catviz label RUN --out labels/RUN/``)::

    labels/RUN/
      labels.json                  what made it: recording, profile, backend, thresholds
      index.jsonl                  one JSON record per line (see LabelRecord)
      masks/<stamp_ns>.png         the machine's mask (proposed or propagated), mono8 0/255
      propagated/<stamp_ns>.png    the previous mask carried here by optical flow (what
                                   the temporal IoU compared against), when there was one
      human/<stamp_ns>.png         a human-refined mask (only ``catviz review import``
                                   writes here; ``catviz label`` never does)

``<stamp_ns>`` is the colour image's header stamp in nanoseconds, zero-padded to 19
digits so the files sort in time order. White (255) = traversable (positive), black (0)
= not labelled positive.

Writes are atomic: every PNG and ``labels.json`` is written to a temporary file in the
same folder and renamed over the final name, so a crash never leaves a half-written
mask. The index is append-only, one line per write, each flushed and fsync'ed after its
PNGs are in place; a reader ignores a torn last line and, for a stamp written more than
once, takes the last record. At the end of a run the index is compacted (one line per
stamp, in time order) by temp + rename.

Resume: a rerun skips every frame that already has a record whose PNG exists, and a frame
with a human mask is never relabelled, even with ``redo``: its human mask becomes the
state that propagation continues from.

One writer at a time: ``catviz label``, ``review import`` and ``review export`` hold
:func:`folder_lock` on the labels folder (an ``flock`` on ``.catviz.lock``, released by
the kernel when the process ends, however it ends), so a second one fails at once with a
message naming the first, instead of two runs interleaving their index lines.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from catviz.core.atomic import atomic_write_bytes
from catviz.core.errors import CatvizError
from catviz.io.messages import read_image_file

INDEX = "index.jsonl"
MANIFEST = "labels.json"
PROVENANCES = ("proposed", "propagated", "human")


def stamp_name(stamp_ns: int) -> str:
    """File stem of a frame: its stamp in ns, 19 digits (sorts in time order)."""
    return f"{int(stamp_ns):019d}"


@dataclass
class LabelRecord:
    """One frame's line in ``index.jsonl``. Paths are relative to the labels folder.

    ``provenance``: ``proposed`` (fresh from the trajectory), ``propagated`` (tracked from
    the previous frame and refined) or ``human`` (imported from review). ``machine``
    keeps the provenance of the machine mask once a human mask replaces it.
    ``confidence``, ``iou`` and ``support`` are the health numbers (None = not measured,
    :mod:`catviz.labels.health`); ``flagged`` and ``reason`` the verdict. ``seed_px``:
    sure-foreground (visible ribbon) pixels.
    """

    stamp_ns: int
    frame: int
    backend: str
    provenance: str
    confidence: float | None
    iou: float | None
    flagged: bool
    reason: str | None
    mask: str  # the mask to use: human/ when refined, else masks/
    proposal: str  # the machine's mask, kept when a human mask replaces it
    propagated: str | None = None
    seed_px: int = 0
    support: float | None = None  # trajectory support of the machine mask
    width: int = 0
    height: int = 0
    machine: str | None = None  # machine provenance, set when provenance is "human"
    human_source: str | None = None  # the reviewed file it came from
    info: dict = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> LabelRecord:
        names = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in d.items() if k in names})


def encode_png(img: np.ndarray) -> bytes:
    """PNG bytes of a mono8 (H, W) or RGB (H, W, 3) uint8 image."""
    arr = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", arr)
    if not ok:  # pragma: no cover - OpenCV always encodes uint8 PNG
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def write_mask(path: Path, mask: np.ndarray) -> None:
    """(H, W) bool -> mono8 PNG, 255 = positive, atomically."""
    atomic_write_bytes(path, encode_png(mask.astype(np.uint8) * 255))


def read_mask(path: Path) -> np.ndarray:
    """A stored mono8 0/255 PNG -> (H, W) bool."""
    try:
        img = read_image_file(path)
    except CatvizError as exc:
        raise CatvizError(f"cannot read mask PNG: {exc}") from None
    return img > 127


def read_index(folder: Path) -> dict[int, LabelRecord]:
    """Last record per stamp of ``folder/index.jsonl`` (a torn last line is ignored)."""
    path = Path(folder) / INDEX
    out: dict[int, LabelRecord] = {}
    if not path.is_file():
        return out
    lines = path.read_text().splitlines()
    for n, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rec = LabelRecord.from_dict(json.loads(line))
        except (json.JSONDecodeError, TypeError) as exc:
            if n == len(lines) - 1:
                break  # a write interrupted by a crash: that frame is redone
            raise CatvizError(f"{path}:{n + 1}: not a label record ({exc})") from None
        out[rec.stamp_ns] = rec
    return out


LOCK_FILE = ".catviz.lock"


@contextlib.contextmanager
def folder_lock(folder: Path, what: str) -> Iterator[None]:
    """Hold the labels folder ``folder`` (created if needed) for ``what`` (e.g. "catviz
    label"); a CatvizError naming the holder when another process has it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / LOCK_FILE, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            raise CatvizError(
                f"{folder}: in use by {holder}; wait for it to finish (two "
                "writers would interleave the labels)"
            ) from None
        f.seek(0)
        f.truncate()
        f.write(f"{what} (pid {os.getpid()})")
        f.flush()
        try:
            yield
        finally:
            f.seek(0)
            f.truncate()
            fcntl.flock(f, fcntl.LOCK_UN)


class LabelStore:
    """A labels folder open for writing (see the module docstring)."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise CatvizError(f"{self.folder}: exists and is not a folder; pick another --out")
        self.folder.mkdir(parents=True, exist_ok=True)
        self.records = read_index(self.folder)

    # ------------------------------------------------------------------ manifest
    def manifest(self) -> dict | None:
        path = self.folder / MANIFEST
        if not path.is_file():
            return None
        try:
            return json.loads(path.read_text())
        except json.JSONDecodeError:
            raise CatvizError(f"{path}: not valid JSON; remove it or pick another --out") from None

    def write_manifest(self, data: dict) -> None:
        atomic_write_bytes(
            self.folder / MANIFEST, (json.dumps(data, indent=2, sort_keys=True) + "\n").encode()
        )

    # ------------------------------------------------------------------ frames
    def path(self, rel: str) -> Path:
        return self.folder / rel

    def is_done(self, stamp_ns: int) -> bool:
        """A record exists and the mask it names is on disk."""
        rec = self.records.get(stamp_ns)
        return rec is not None and self.path(rec.mask).is_file()

    def is_human(self, stamp_ns: int) -> bool:
        rec = self.records.get(stamp_ns)
        return rec is not None and rec.provenance == "human" and self.path(rec.mask).is_file()

    def mask_of(self, stamp_ns: int) -> np.ndarray:
        return read_mask(self.path(self.records[stamp_ns].mask))

    def put(
        self,
        record: LabelRecord,
        mask: np.ndarray | None = None,
        propagated: np.ndarray | None = None,
        human: np.ndarray | None = None,
    ) -> None:
        """Write the PNGs given, then append the record (so it never names a missing file).

        Refuses to replace a human record with a machine one: human masks are final.
        """
        old = self.records.get(record.stamp_ns)
        if old is not None and old.provenance == "human" and record.provenance != "human":
            raise CatvizError(
                f"frame {record.frame} ({record.stamp_ns}): has a human-refined mask; "
                "catviz never overwrites it"
            )
        name = stamp_name(record.stamp_ns)
        if mask is not None:
            write_mask(self.folder / "masks" / f"{name}.png", mask)
        if propagated is not None:
            write_mask(self.folder / "propagated" / f"{name}.png", propagated)
        if human is not None:
            write_mask(self.folder / "human" / f"{name}.png", human)
        line = record.to_json() + "\n"
        with open(self.folder / INDEX, "a") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())
        self.records[record.stamp_ns] = record

    def compact(self) -> None:
        """Rewrite the index with one line per stamp, in time order (temp + rename)."""
        text = "".join(self.records[s].to_json() + "\n" for s in sorted(self.records))
        atomic_write_bytes(self.folder / INDEX, text.encode())


@dataclass
class FrameLabels:
    """Everything stored for one frame, for replay (``labels/*``, ``health/*``) and training.

    Masks are (H, W) bool, read from disk on access. ``mask`` is the label to train on
    (the human's when refined, else the machine's); ``proposal`` the machine's mask;
    ``propagated`` the previous mask carried here by optical flow (None when the frame
    started a fresh proposal).
    """

    folder: Path
    record: LabelRecord

    @property
    def stamp_ns(self) -> int:
        return self.record.stamp_ns

    @property
    def mask(self) -> np.ndarray:
        return read_mask(self.folder / self.record.mask)

    @property
    def proposal(self) -> np.ndarray:
        return read_mask(self.folder / self.record.proposal)

    @property
    def propagated(self) -> np.ndarray | None:
        rel = self.record.propagated
        return None if rel is None else read_mask(self.folder / rel)

    @property
    def confidence(self) -> float | None:
        return self.record.confidence

    @property
    def iou(self) -> float | None:
        return self.record.iou

    @property
    def support(self) -> float | None:
        return self.record.support

    @property
    def flagged(self) -> bool:
        return self.record.flagged

    @property
    def reason(self) -> str | None:
        return self.record.reason

    @property
    def provenance(self) -> str:
        return self.record.provenance


def load_labels(folder: Path) -> dict[int, FrameLabels]:
    """Per-frame labels of a labels folder keyed by the frame's stamp (ns), in time order.

    Raises CatvizError when the folder has no index. The thresholds the flags were made
    with are in :func:`load_manifest` (``thresholds``), for drawing them as lines.
    """
    folder = Path(folder)
    if not (folder / INDEX).is_file():
        raise CatvizError(
            f"{folder}: no {INDEX}; make labels with `catviz label RUN --out {folder}`"
        )
    recs = read_index(folder)
    return {s: FrameLabels(folder, recs[s]) for s in sorted(recs)}


def read_dense_masks(
    folder: Path, stamps_ns: Sequence[int], sizes: Sequence[tuple[int, int]]
) -> list[np.ndarray | None]:
    """Per requested stamp, the (H, W) bool mask to train on or None when unlabelled.

    The human-refined mask when there is one, else the machine's
    (:attr:`FrameLabels.mask`); frames are matched by the colour image's stamp, so a
    recording read with ``--every`` still finds its labels.

    sizes: (H, W) of each frame's camera image; a stored mask of another size is a
    CatvizError (labels made from another recording or resolution).
    """
    labels = load_labels(Path(folder))
    out: list[np.ndarray | None] = []
    for stamp, size in zip(stamps_ns, sizes, strict=True):
        lab = labels.get(int(stamp))
        if lab is None:
            out.append(None)
            continue
        mask = np.asarray(lab.mask, dtype=bool)
        if mask.shape != tuple(size):
            raise CatvizError(
                f"{folder}: mask of stamp {stamp} is {mask.shape[::-1]} (W, H), "
                f"the image is {tuple(size)[::-1]}: labels of another recording?"
            )
        out.append(mask)
    return out


def load_manifest(folder: Path) -> dict:
    """``labels.json`` of a labels folder (recording, profile, backend, thresholds)."""
    path = Path(folder) / MANIFEST
    if not path.is_file():
        raise CatvizError(f"{folder}: no {MANIFEST}; not a labels folder")
    return json.loads(path.read_text())
