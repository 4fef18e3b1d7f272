"""Human review round trip: export flagged frames, edit masks anywhere, import them back.

``catviz review export labels/RUN/ --out review/`` writes::

    review/
      README.txt                     these instructions
      review.json                    manifest: labels folder, recording, one entry per frame
      <frame:06d>_<stamp_ns>/        one folder per flagged frame, in time order
        image.png                    the colour image (RGB)
        proposal.png                 the machine's mask, white = traversable (reference)
        overlay.png                  the proposal tinted green over the image (reference)
        reason.txt                   why the frame was flagged
        edit.png                     EMPTY mask, all black, same size: paint it

To review a frame, paint ``edit.png`` white (255) where the ground is traversable and
leave the rest black (0); to accept the proposal as it is, copy ``proposal.png`` over
``edit.png``. Save it as a PNG of the same size, grey or RGB(A) with equal R, G and B,
values 0 and 255 only (switch off anti-aliasing / soft brushes). An ``edit.png`` left
all black counts as "not reviewed" and is skipped.

``catviz review import review/ --into labels/RUN/`` checks every edited mask first (size
equal to the frame, values 0/255, grey) and refuses the whole import with a one-line
error naming the file when one is wrong, so nothing is half-imported. Accepted masks go
to ``labels/RUN/human/<stamp_ns>.png``; the record gets provenance ``human``, keeps the
machine mask as its ``proposal`` and the machine's provenance in ``machine``, and names
the reviewed file in ``human_source``. ``catviz label`` never overwrites them.

The two commands hand their flags over as a :class:`ReviewExportRequest` /
:class:`ReviewImportRequest` to :func:`run_review_export` / :func:`run_review_import`.
"""

from __future__ import annotations

import contextlib
import json
import shutil
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from catviz.core.atomic import atomic_write_bytes
from catviz.core.errors import CatvizError
from catviz.core.paths import check_output_dir, require_regular_file
from catviz.io.messages import decode_image_bytes, jpeg_or_png_size
from catviz.io.sync import FrameSource
from catviz.labels.storage import (
    INDEX,
    LabelStore,
    encode_png,
    folder_lock,
    load_manifest,
    read_index,
    read_mask,
    stamp_name,
)
from catviz.profiles import get_profile

REVIEW_MANIFEST = "review.json"
EDIT = "edit.png"
README = __doc__ or ""


@dataclass
class ExportSummary:
    folder: Path
    frames: int  # exported
    missing_images: int  # flagged frames whose image was not found in the recording


@dataclass
class ImportSummary:
    folder: Path
    imported: int
    unreviewed: int  # edit.png left all black
    already_human: int  # same mask already imported


@dataclass(frozen=True, kw_only=True)
class ReviewExportRequest:
    """``catviz review export``'s arguments: the labels folder, the review folder to
    write, and the recording when it moved since labelling (None: the one ``labels.json``
    names). The folders are checked by :func:`run_review_export` before anything is
    written."""

    labels_dir: Path
    out: Path
    recording: Path | None = None


@dataclass(frozen=True, kw_only=True)
class ReviewImportRequest:
    """``catviz review import``'s arguments: the review folder made by ``review export``
    and the labels folder to merge into (both checked by :func:`import_review`)."""

    review_dir: Path
    into: Path


def run_review_export(req: ReviewExportRequest) -> ExportSummary:
    """``catviz review export``: check ``req.out`` (not an input), export the flagged
    frames (:func:`export_review`) and say, on stderr, how many and what to do next."""
    from rich.console import Console

    inputs = [req.labels_dir, *([req.recording] if req.recording else [])]
    check_output_dir(req.out, "--out", inputs)
    console = Console(stderr=True)
    with console.status("exporting flagged frames"):
        s = export_review(req.labels_dir, req.out, req.recording)
    console.print(
        f"{s.folder}: {s.frames} flagged frames exported"
        + (f", {s.missing_images} not found in the recording" if s.missing_images else "")
        + f". Paint each */edit.png (see {s.folder / 'README.txt'}), then: "
        f"catviz review import {s.folder} --into {req.labels_dir}",
        markup=False,
    )
    return s


def run_review_import(req: ReviewImportRequest) -> ImportSummary:
    """``catviz review import``: merge the edited masks (:func:`import_review`) and say, on
    stderr, how many were imported, left unreviewed or already there."""
    from rich.console import Console

    console = Console(stderr=True)
    with console.status("importing reviewed masks"):
        s = import_review(req.review_dir, req.into)
    console.print(
        f"{s.folder}: {s.imported} human masks imported, {s.unreviewed} left "
        f"unreviewed (all black), {s.already_human} unchanged",
        markup=False,
    )
    return s


def _frame_dir(frame: int, stamp_ns: int) -> str:
    return f"{frame:06d}_{stamp_name(stamp_ns)}"


def export_review(labels_dir: Path, out: Path, recording: Path | None = None) -> ExportSummary:
    """Write every flagged frame of ``labels_dir`` into ``out`` (layout: module docstring).

    Frames already refined by a human are not exported again. ``recording`` overrides
    the recording path stored in ``labels.json`` (for a moved bag).
    """
    labels_dir, out = Path(labels_dir), Path(out)
    if not labels_dir.is_dir():
        raise CatvizError(f"{labels_dir}: not a labels folder (made by `catviz label`)")
    with folder_lock(labels_dir, "catviz review export"):
        existed = out.is_dir()
        before = set(out.iterdir()) if existed else set()
        try:
            return _export(labels_dir, out, recording)
        except BaseException:
            # Disk full, Ctrl-C, a bad frame: the frame folders this run began are removed
            # (each file is atomic, a set of them is not), so a review folder is whole or
            # what it was; a folder this run made goes too.
            _remove_new_entries(out, before, remove_folder=not existed)
            raise


def _remove_new_entries(out: Path, before: set[Path], remove_folder: bool) -> None:
    if not out.is_dir():
        return
    for entry in set(out.iterdir()) - before:
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                entry.unlink()
    if remove_folder:
        with contextlib.suppress(OSError):  # not empty: something else wrote there
            out.rmdir()


def _export(labels_dir: Path, out: Path, recording: Path | None) -> ExportSummary:
    manifest = load_manifest(labels_dir)
    records = read_index(labels_dir)
    flagged = {s: r for s, r in records.items() if r.flagged and r.provenance != "human"}
    rec_path = Path(recording or manifest["recording_path"])
    if flagged and not rec_path.exists():
        raise CatvizError(f"{rec_path}: recording of {labels_dir} not found; pass --recording")
    out.mkdir(parents=True, exist_ok=True)
    entries: list[dict[str, Any]] = []
    found = 0
    if flagged:
        from catviz.config import ReplayConfig

        source = FrameSource(rec_path, ReplayConfig(), get_profile(manifest["profile"]).mount)
        for frame in source:
            rec = flagged.get(frame.stamp_ns)
            if rec is None:
                continue
            d = out / _frame_dir(rec.frame, rec.stamp_ns)
            proposal = read_mask(labels_dir / rec.proposal)
            if proposal.shape != (frame.height, frame.width):
                raise CatvizError(
                    f"{labels_dir / rec.proposal}: {proposal.shape[1]}x"
                    f"{proposal.shape[0]}, recording frame is "
                    f"{frame.width}x{frame.height}"
                )
            overlay = frame.rgb.copy()
            tint = np.array([0, 255, 0], np.float32)
            overlay[proposal] = (0.55 * overlay[proposal] + 0.45 * tint).astype(np.uint8)
            atomic_write_bytes(d / "image.png", encode_png(frame.rgb))
            atomic_write_bytes(d / "proposal.png", encode_png(proposal.astype(np.uint8) * 255))
            atomic_write_bytes(d / "overlay.png", encode_png(overlay))
            atomic_write_bytes(d / "reason.txt", f"{rec.reason}\n".encode())
            atomic_write_bytes(d / EDIT, encode_png(np.zeros(proposal.shape, np.uint8)))
            entries.append(
                {
                    "stamp_ns": rec.stamp_ns,
                    "frame": rec.frame,
                    "folder": d.name,
                    "reason": rec.reason,
                    "width": frame.width,
                    "height": frame.height,
                }
            )
            found += 1
    entries.sort(key=lambda e: e["stamp_ns"])
    atomic_write_bytes(
        out / REVIEW_MANIFEST,
        (
            json.dumps(
                {
                    "labels_dir": str(labels_dir.resolve()),
                    "recording": manifest["recording"],
                    "frames": entries,
                },
                indent=2,
            )
            + "\n"
        ).encode(),
    )
    atomic_write_bytes(out / "README.txt", README.encode())
    return ExportSummary(out, found, len(flagged) - found)


def read_edited_mask(path: Path, width: int, height: int) -> np.ndarray:
    """Validate an edited mask file; (H, W) bool or CatvizError naming what is wrong."""
    require_regular_file(path, "edited mask")
    data = path.read_bytes()
    size = jpeg_or_png_size(data)
    if size is None:
        raise CatvizError(f"{path}: not a readable image; save the mask as PNG")
    if size != (width, height):  # from the header: a 30000 x 30000 file is never decoded
        raise CatvizError(
            f"{path}: {size[0]}x{size[1]}, expected {width}x{height} "
            "(the size of image.png); do not crop or resize it"
        )
    img = decode_image_bytes(data, str(path))
    if img.dtype != np.uint8:
        raise CatvizError(f"{path}: {img.dtype} pixels; save an 8-bit PNG (values 0 and 255)")
    if img.shape[:2] != (height, width):
        raise CatvizError(
            f"{path}: {img.shape[1]}x{img.shape[0]}, expected {width}x{height} "
            "(the size of image.png); do not crop or resize it"
        )
    if img.ndim == 3:
        colour = img[..., :3]  # alpha, if any, is ignored
        if not ((colour == colour[..., :1]).all()):
            raise CatvizError(
                f"{path}: has coloured pixels; paint in white (255) and black (0) only"
            )
        img = colour[..., 0]
    bad = int(((img != 0) & (img != 255)).sum())
    if bad:
        raise CatvizError(
            f"{path}: {bad} pixels are neither 0 nor 255; switch off "
            "anti-aliasing / soft brushes and paint pure white on black"
        )
    return img == 255


def _edit_path(review_dir: Path, entry: dict, mpath: Path) -> Path:
    """The ``edit.png`` of one review.json entry: only ever a file inside ``review_dir``
    (a ``folder`` of ``../x`` or ``/abs`` would import masks from anywhere)."""
    folder = entry.get("folder")
    if not isinstance(folder, str) or not folder or Path(folder).is_absolute():
        raise CatvizError(
            f"{mpath}: frame folder {folder!r} must be a relative name inside the review folder"
        )
    path = review_dir / folder / EDIT
    root = review_dir.resolve()
    if root not in path.resolve().parents:
        raise CatvizError(f"{mpath}: frame folder {folder!r} points outside {review_dir}")
    return path


def import_review(review_dir: Path, into: Path) -> ImportSummary:
    """Merge the edited masks of ``review_dir`` into the labels folder ``into`` (locked
    while it runs, see :func:`catviz.labels.storage.folder_lock`)."""
    review_dir, into = Path(review_dir), Path(into)
    mpath = review_dir / REVIEW_MANIFEST
    if not mpath.exists():
        raise CatvizError(
            f"{review_dir}: no {REVIEW_MANIFEST}; export with `catviz review "
            "export LABELS --out DIR` first"
        )
    require_regular_file(mpath, "review manifest")
    try:
        review = json.loads(mpath.read_text())
        frames = list(review.get("frames", []))
        for e in frames:
            int(e["stamp_ns"]), int(e["frame"]), int(e["width"]), int(e["height"])
    except (ValueError, UnicodeDecodeError, AttributeError, TypeError, KeyError) as exc:
        raise CatvizError(
            f"{mpath}: not a review manifest ({type(exc).__name__}: {exc}); "
            "export again with `catviz review export`"
        ) from None
    if not (into / INDEX).is_file():
        raise CatvizError(f"{into}: no {INDEX}; --into must be the labels folder exported from")
    with folder_lock(into, "catviz review import"):
        return _import(review_dir, into, review, frames, mpath)


def _import(
    review_dir: Path, into: Path, review: dict, frames: list[dict], mpath: Path
) -> ImportSummary:
    manifest = load_manifest(into)
    if manifest.get("recording") != review.get("recording"):
        raise CatvizError(
            f"{review_dir} was exported from labels of {review.get('recording')!r}, "
            f"but {into} holds {manifest.get('recording')!r}"
        )
    store = LabelStore(into)
    # Validate everything before writing anything: all or nothing.
    accepted: list[tuple[dict, np.ndarray, Path]] = []
    unreviewed = already = 0
    for e in frames:
        path = _edit_path(review_dir, e, mpath)
        rec = store.records.get(int(e["stamp_ns"]))
        if rec is None:
            raise CatvizError(
                f"{path}: frame {e['frame']} ({e['stamp_ns']}) is not in {into / INDEX}"
            )
        if not path.is_file():
            raise CatvizError(f"{path}: missing; keep the exported {EDIT} (all black = skip)")
        mask = read_edited_mask(path, rec.width or int(e["width"]), rec.height or int(e["height"]))
        if not mask.any():
            unreviewed += 1
            continue
        accepted.append((e, mask, path))
    for e, mask, path in accepted:
        stamp = int(e["stamp_ns"])
        rec = store.records[stamp]
        if rec.provenance == "human" and np.array_equal(store.mask_of(stamp), mask):
            already += 1
            continue
        human = replace(
            rec,
            provenance="human",
            mask=f"human/{stamp_name(stamp)}.png",
            machine=rec.machine if rec.provenance == "human" else rec.provenance,
            human_source=str(path.resolve()),
            flagged=rec.flagged,
            reason=rec.reason,
        )
        store.put(human, human=mask)
    store.compact()
    return ImportSummary(into, len(accepted) - already, unreviewed, already)
