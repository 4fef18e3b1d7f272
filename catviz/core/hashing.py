"""File digests (a leaf module: checkpoints and frozen weights both pin files by them)."""

from __future__ import annotations

import hashlib
from pathlib import Path


def file_sha256(path: Path) -> str:
    """Hex sha256 of a file, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def inputs_digest(*, read: list[Path], stamped: list[Path], text: str) -> str:
    """Hex sha256 of what a job's output depends on, to tell whether a kept output still
    belongs to the same job: the contents of the files in ``read`` (a checkpoint folder:
    its files), the path, size and modification time of every file under ``stamped``
    (recordings: too large to read for this), and ``text`` (options, versions)."""
    h = hashlib.sha256()
    for path in read:
        files = sorted(path.iterdir()) if path.is_dir() else [path]
        for f in files:
            if f.is_file():
                h.update(f"{f.name}:{file_sha256(f)}\n".encode())
    for path in stamped:
        path = path.resolve()
        files = sorted(path.rglob("*")) if path.is_dir() else [path]
        for f in files:
            if f.is_file():
                st = f.stat()
                h.update(f"{f}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    h.update(text.encode())
    return h.hexdigest()
