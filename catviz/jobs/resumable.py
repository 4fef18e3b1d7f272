"""Resumable jobs: a command over many recordings keeps each recording's finished part,
so the same command run again after an interruption does only what is missing.

One scheme for ``label``, ``eval`` and ``export``:

- **the job folder** is the command's ``--out``; its bookkeeping lives in
  ``<out>/.parts/`` (:data:`PARTS_DIR`), one marker per part;
- **a part** is one recording's share, named uniquely in the folder (:class:`Part`). It
  carries its **key** (:func:`inputs_key`): a digest of everything its output depends on
  (the checkpoint's files, the profiles file, the recording's path, sizes and times, the
  options, catviz's version and commit);
- **done** (:meth:`Part.done`): the marker ``<out>/.parts/<name>.done.json`` holds the
  same key, and every output it names is still there with the size and time it had when
  the part finished. Another key (something changed), a damaged marker or a touched
  output: the part is done again;
- **finish** (:meth:`Part.finish`): the part's outputs are written first (each
  atomically, by its own writer), then the marker, atomically: a run killed between the
  two leaves no marker, and the part is redone.

:func:`resume` splits a list of parts into the kept ones (with what each was finished
with) and those still to do. A part without a key (nothing pins its inputs, e.g. a model
handed in from outside) is never kept.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from catviz.core.atomic import atomic_write_text

PARTS_DIR = ".parts"
MARKER_SUFFIX = ".done.json"
MARKER_FORMAT = 1


def inputs_key(*, read: Sequence[Path] = (), stamped: Sequence[Path] = (), options: Any) -> str:
    """A digest of what a part's output depends on: the contents of the files in ``read``
    (a checkpoint folder: its files; a profiles file), the path, size and modification
    time of every file under ``stamped`` (recordings: too large to read for this),
    ``options`` (by their repr), and catviz's version and commit."""
    from catviz import __version__
    from catviz.core.hashing import inputs_digest
    from catviz.core.provenance import git_commit

    return inputs_digest(
        read=[Path(p) for p in read],
        stamped=[Path(p) for p in stamped],
        text=repr((options, __version__, git_commit())),
    )


def _stamp(path: Path) -> list[int] | None:
    """(size in bytes, modification time in ns) of a file, None when it is not one."""
    try:
        st = path.stat()
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns] if path.is_file() else None


@dataclass(frozen=True)
class Part:
    """One recording's share of a job in ``folder`` (the command's ``--out``); ``name``
    is unique in the folder and safe as a file name; ``key``: :func:`inputs_key` of the
    part, None when nothing pins its inputs (never kept). Pickles (a Ray job carries it)."""

    folder: Path
    name: str
    key: str | None

    @property
    def marker(self) -> Path:
        return Path(self.folder) / PARTS_DIR / f"{self.name}{MARKER_SUFFIX}"

    def done(self) -> dict[str, Any] | None:
        """What the part was finished with (the ``payload`` of :meth:`finish`) when it is
        done for this same key and its outputs are untouched since; else None."""
        if self.key is None or not self.marker.is_file():
            return None
        try:
            data = json.loads(self.marker.read_text())
            if data.get("format") != MARKER_FORMAT or data.get("key") != self.key:
                return None
            outputs: dict[str, list[int]] = data["outputs"]
            for rel, stamp in outputs.items():
                if _stamp(Path(self.folder) / rel) != stamp:
                    return None  # removed, replaced or edited since
            payload = data["payload"]
        except (OSError, ValueError, KeyError, TypeError):
            return None  # a damaged marker: the part is done again
        return payload if isinstance(payload, dict) else None

    def finish(self, payload: dict[str, Any], outputs: Sequence[Path] = ()) -> None:
        """Mark the part done, after its ``outputs`` (files, each already written in
        full) are in place: the marker names them with their size and time, the key and
        ``payload`` (JSON: what a rerun hands back instead of doing the part again)."""
        if self.key is None:
            return
        stamps = {}
        for path in outputs:
            stamp = _stamp(Path(path))
            if stamp is None:
                raise FileNotFoundError(f"{path}: a part's output is missing at its finish")
            stamps[Path(path).resolve().relative_to(Path(self.folder).resolve()).as_posix()] = stamp
        self.marker.parent.mkdir(parents=True, exist_ok=True)
        data = {"format": MARKER_FORMAT, "key": self.key, "outputs": stamps, "payload": payload}
        # floats round-trip exactly through JSON, NaN included
        atomic_write_text(self.marker, json.dumps(data, sort_keys=True))


def resume(parts: Sequence[Part | None]) -> tuple[dict[int, dict[str, Any]], list[int]]:
    """The kept parts (index -> the payload each was finished with) and the indices still
    to do, in order. None (a part that is never kept) is always to do."""
    kept: dict[int, dict[str, Any]] = {}
    for i, part in enumerate(parts):
        if part is not None and (payload := part.done()) is not None:
            kept[i] = payload
    return kept, [i for i in range(len(parts)) if i not in kept]


def resuming_line(kept: int, total: int, what: str, folder: Path) -> str:
    """``resuming: 2 of 3 recordings already evaluated (kept in out/.parts)``."""
    return f"resuming: {kept} of {total} recordings already {what} (kept in {parts_dir(folder)})"


def parts_dir(folder: Path) -> Path:
    """Where a job folder keeps its markers."""
    return Path(folder) / PARTS_DIR


def clear(folder: Path) -> None:
    """Forget every kept part of ``folder`` (a job whose parts live on only in what it
    wrote from them, e.g. eval's tables)."""
    shutil.rmtree(parts_dir(folder), ignore_errors=True)
