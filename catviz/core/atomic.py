"""Files written atomically: a temporary file in the same folder, then a rename.

A reader (or a run interrupted half-way) never sees a half-written file; two writers of
one output do not share a temporary file (:func:`output_lock`).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

from catviz.core.errors import CatvizError
from catviz.core.hashing import file_sha256


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):  # not supported everywhere (Windows)
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder + rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file 0600; give it the mode any other new file would get
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:
            # a failed write (disk full) names no file: name the one it was for
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise
    _fsync_dir(path.parent)


def atomic_write_text(path: Path, text: str) -> None:
    """:func:`atomic_write_bytes` of ``text`` as UTF-8."""
    atomic_write_bytes(path, text.encode())


def atomic_save_safetensors(
    path: Path, tensors: dict[str, Any], metadata: dict[str, str] | None = None
) -> None:
    """:func:`atomic_write_bytes` of ``tensors`` (name -> torch tensor) as safetensors.

    Serialised in memory first: safetensors' own file writer reports a full disk as its
    ``SafetensorError``, not an ``OSError`` naming the file (a traceback, not one line)."""
    from safetensors.torch import save

    data = save({k: v.contiguous() for k, v in tensors.items()}, metadata=metadata)
    atomic_write_bytes(path, data)


LOCK_SUFFIX = ".lock"


@contextlib.contextmanager
def output_lock(path: Path, option: str) -> Iterator[None]:
    """Hold ``path`` as this process's output for the duration: a second writer (another
    ``replay --save`` onto the same file) fails at once with one line naming the first,
    instead of both writing one temporary file and the last rename winning with a file
    neither wrote whole.

    The lock is an ``flock`` on ``.<name>.lock`` beside ``path``, which the kernel
    releases however the holder ends; the holder removes the file when done (a lock
    file that was removed and re-created meanwhile is detected and taken anew)."""
    path = Path(path)
    lock = path.with_name(f".{path.name}{LOCK_SUFFIX}")
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise CatvizError(
                f"{option} {path}: {holder} is writing it now; wait for it to finish "
                "or give another path"
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the holder removed it as we opened it: take the new one
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"catviz (pid {os.getpid()})".encode(), 0)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)
        os.close(fd)


@contextlib.contextmanager
def atomic_open(path: Path) -> Iterator[BinaryIO]:
    """A binary file to write ``path`` through, for output too large to hold in memory:
    a temporary file in the same folder, renamed onto ``path`` when the block ends
    without an error and removed when it ends with one (Ctrl-C included)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


# ----------------------------------------------------------------------------- output sets

MANIFEST_SUFFIX = ".manifest.json"
MANIFEST_FORMAT = "catviz-output-set"


def manifest_path(out: Path, name: str) -> Path:
    """The manifest of the output set ``name`` in ``out`` (``<out>/<name>.manifest.json``):
    written last, it says the set is complete and lists each file's size and SHA-256."""
    return Path(out) / f"{name}{MANIFEST_SUFFIX}"


def _commit_dir(out: Path, name: str) -> Path:
    return Path(out) / f".{name}.commit"


def _read_manifest(path: Path) -> dict[str, Any] | None:
    import json

    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    ok = (
        isinstance(data, dict)
        and data.get("format") == MANIFEST_FORMAT
        and isinstance(data.get("files"), dict)
    )
    return data if ok else None


def _roll_forward(out: Path, name: str) -> None:
    """Finish a commit of the set ``name``: every file of ``<out>/.<name>.commit/`` is
    complete on disk (the folder got that name only once they all were), so the files go
    into ``out`` (renames: no new bytes to write, a full disk cannot stop them), the
    earlier set's files that the new one lacks are removed, and the manifest comes last."""
    commit = _commit_dir(out, name)
    manifest = manifest_path(out, name)
    staged = _read_manifest(commit / manifest.name)
    if staged is None:  # cannot happen short of a hand edit: nothing of it is trusted
        import shutil

        shutil.rmtree(commit, ignore_errors=True)
        return
    with contextlib.suppress(FileNotFoundError):
        manifest.unlink()  # from here until the end the set reads as incomplete
    _fsync_dir(out)
    for rel in [*staged["files"], *staged.get("replaces", [])]:
        if "/" in rel or rel.startswith("."):  # pragma: no cover - written by us alone
            raise CatvizError(f"{commit / manifest.name}: names {rel!r}, not a file of {out}")
    for rel in staged["files"]:
        if (commit / rel).exists():  # already moved by a commit that was interrupted
            os.replace(commit / rel, out / rel)
    for rel in staged.get("replaces", []):
        with contextlib.suppress(FileNotFoundError):
            (out / rel).unlink()
    _fsync_dir(out)
    os.replace(commit / manifest.name, manifest)
    os.rmdir(commit)
    _fsync_dir(out)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def recover_output_set(out: Path, name: str, option: str = "--out") -> None:
    """Finish what an interrupted write of the set ``name`` left in ``out``: a commit that
    was under way is completed (its files were all written); staging folders of writers
    that are gone are removed (their set was never complete). Holds the set's lock, so
    a writer committing it now is not raced (one line instead)."""
    if not (Path(out) / f".{name}.commit").is_dir():
        return  # the usual case: nothing to finish, and no lock file made
    with output_lock(manifest_path(out, name), option):
        _recover(out, name)


def _recover(out: Path, name: str) -> None:
    import shutil

    out = Path(out)
    if _commit_dir(out, name).is_dir():
        _roll_forward(out, name)
    for staging in out.glob(f".{name}.staging-*"):
        pid = staging.name.rsplit("-", 1)[-1]
        if not pid.isdigit() or not _pid_alive(int(pid)) or int(pid) == os.getpid():
            shutil.rmtree(staging, ignore_errors=True)


@contextlib.contextmanager
def output_set(out: Path, name: str, option: str = "--out") -> Iterator[Path]:
    """Write a set of files into ``out`` all or nothing: the block writes them into the
    folder it is given (``<out>/.<name>.staging-<pid>/``, on the same disk); when it ends
    without an error a manifest listing each file's size and SHA-256 is written there too,
    the folder is renamed ``.<name>.commit`` (the commit point: every byte is on disk),
    and its files are renamed into ``out``, the manifest last (:func:`_roll_forward`).

    A full disk, Ctrl-C or any error in the block: the staging folder is removed and
    ``out`` is as it was (an earlier set whole, with its manifest); an ``OSError`` names
    the file in ``out`` it was for. Killed during the renames: the commit folder holds the
    rest and the next writer (or :func:`recover_output_set`) completes it; until then the
    set has no manifest and :func:`check_output_set` says it is incomplete. This is
    Hadoop's output committer (files staged, then moved, ``_SUCCESS`` last) with a roll
    forward instead of a rerun. A second writer of the same set fails at once
    (:func:`output_lock`). Files only, no subfolders."""
    import json
    import shutil

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    manifest = manifest_path(out, name)
    with output_lock(manifest, option):
        _recover(out, name)
        staging = out / f".{name}.staging-{os.getpid()}"
        staging.mkdir()
        try:
            yield staging
            files = {}
            for p in sorted(staging.iterdir()):
                if not p.is_file() or p.is_symlink():  # pragma: no cover - a caller's bug
                    raise CatvizError(f"{p}: an output set holds regular files only")
                files[p.name] = {"bytes": p.stat().st_size, "sha256": file_sha256(p)}
            earlier = _read_manifest(manifest)
            replaces = sorted(set(earlier["files"]) - set(files)) if earlier else []
            data = {"format": MANIFEST_FORMAT, "set": name, "files": files, "replaces": replaces}
            atomic_write_text(staging / manifest.name, json.dumps(data, indent=1) + "\n")
            os.replace(staging, _commit_dir(out, name))  # the commit point
        except BaseException as exc:
            shutil.rmtree(staging, ignore_errors=True)
            filename = getattr(exc, "filename", None)
            if isinstance(exc, OSError) and filename is not None:
                with contextlib.suppress(ValueError):
                    rel = Path(filename).relative_to(staging)
                    # name the file of the set, not its staging copy
                    raise OSError(exc.errno, exc.strerror, str(out / rel)) from exc
            raise
        _fsync_dir(out)
        _roll_forward(out, name)


def check_output_set(out: Path, name: str) -> dict[str, Any]:
    """The manifest of the complete set ``name`` in ``out``, each file checked against
    it (size, SHA-256); a CatvizError naming what is wrong when a write of it was
    interrupted, it has no manifest, or a file is missing or differs."""
    out = Path(out)
    manifest = manifest_path(out, name)
    if _commit_dir(out, name).is_dir():
        raise CatvizError(
            f"{out}: a write of its {name} outputs was interrupted; run the command again "
            "to finish it"
        )
    data = _read_manifest(manifest)
    if data is None:
        raise CatvizError(
            f"{manifest}: missing or unreadable, so the {name} outputs in {out} are not "
            "known to be complete; run the command again"
        )
    for rel, want in data["files"].items():
        p = out / rel
        if not p.is_file():
            raise CatvizError(f"{p}: listed in {manifest.name} but missing; run the command again")
        if p.stat().st_size != want.get("bytes") or file_sha256(p) != want.get("sha256"):
            raise CatvizError(
                f"{p}: not the file {manifest.name} lists (changed since it was written)"
            )
    return data
