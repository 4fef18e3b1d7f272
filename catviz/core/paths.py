"""One policy for the paths catviz reads and writes, checked before any work.

Inputs (recordings, checkpoints): only regular files and folders are opened. A FIFO or a
device named ``x.bag`` would block ``open()`` forever or read a stream that never ends,
so it is refused from its ``stat`` alone, without opening it.

Outputs (``--save``, ``--out``, label folders, checkpoints):

- never an input recording, nor anything inside one (a ROS 2 bag folder). Writing next
  to the inputs is fine (``--out recordings/``): no output is named like a recording;
- a file output replaces only a regular file or takes a new path; a folder, FIFO, device
  or socket there is a one-line error (replacing a device node with a regular file is
  how ``--save /dev/...`` once destroyed one);
- a folder output is an existing folder or a new path, never a file;
- the parent folder of a new path must exist (file outputs) or be creatable (folders),
  and be writable.

Every check raises :class:`catviz.core.errors.CatvizError` with the option's name, the path
and what to do.
"""

from __future__ import annotations

import os
import re
import stat
from collections.abc import Iterable
from pathlib import Path

from catviz.core.errors import CatvizError


def kind_of(path: Path) -> str | None:
    """What is at ``path``, in words ("a regular file", "a FIFO", ...); None if nothing.

    Uses ``stat`` (following symlinks), so nothing is opened."""
    try:
        mode = os.stat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):  # nothing there (or under a file)
        return None
    except OSError as exc:
        raise CatvizError(f"{path}: cannot stat ({exc.strerror})") from None
    if stat.S_ISREG(mode):
        return "a regular file"
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def require_regular_file(path: Path, what: str = "input") -> None:
    """Refuse anything at ``path`` that is not a regular file, without opening it."""
    kind = kind_of(path)
    if kind is None:
        raise CatvizError(f"{what} not found: {path} (check the path)")
    if kind != "a regular file":
        raise CatvizError(
            f"{path}: {kind}, not a regular file; catviz reads {what}s only from regular files"
        )


def _resolved(path: Path) -> Path:
    try:
        return Path(os.path.abspath(Path(path).expanduser())).resolve()
    except (RuntimeError, OSError) as exc:  # a symlink loop (RuntimeError before 3.13)
        raise CatvizError(f"{path}: cannot resolve ({exc}); is it a symlink loop?") from None


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _check_not_input(path: Path, option: str, inputs: Iterable[Path]) -> None:
    target = _resolved(path)
    for inp in inputs:
        src = _resolved(inp)
        if target == src:
            raise CatvizError(
                f"{option} {path}: that is an input recording; writing there "
                "would destroy it. Give another path"
            )
        if src.is_dir() and _inside(target, src):
            raise CatvizError(
                f"{option} {path}: inside the input recording {inp}; give a path outside it"
            )


def _check_writable(folder: Path, option: str, path: Path) -> None:
    if not os.access(folder, os.W_OK | os.X_OK):
        raise CatvizError(f"{option} {path}: folder {folder} is not writable")


def check_output_file(path: Path, option: str = "--out", inputs: Iterable[Path] = ()) -> Path:
    """Check a file output before any work (module docstring); returns ``path``."""
    path = Path(path)
    _check_not_input(path, option, inputs)
    kind = kind_of(path)
    if kind == "a folder":
        raise CatvizError(f"{option} {path}: is a folder; give a file path")
    if kind is not None and kind != "a regular file":
        raise CatvizError(f"{option} {path}: is {kind}; catviz replaces only regular files")
    parent = path.parent if str(path.parent) else Path(".")
    parent_kind = kind_of(parent)
    if parent_kind is None:
        raise CatvizError(f"{option} {path}: folder {parent} does not exist")
    if parent_kind != "a folder":
        raise CatvizError(f"{option} {path}: {parent} is {parent_kind}, not a folder")
    _check_writable(parent, option, path)
    return path


def check_output_dir(path: Path, option: str = "--out", inputs: Iterable[Path] = ()) -> Path:
    """Check a folder output before any work (module docstring); returns ``path``.

    The folder itself may not exist yet (it is created later); its nearest existing
    ancestor must be a writable folder."""
    path = Path(path)
    _check_not_input(path, option, inputs)
    kind = kind_of(path)
    if kind is not None and kind != "a folder":
        raise CatvizError(f"{option} {path}: is {kind}; give a folder")
    existing = path if kind is not None else _nearest_existing(path)
    ekind = kind_of(existing)
    if ekind != "a folder":
        raise CatvizError(f"{option} {path}: {existing} is {ekind}, not a folder")
    _check_writable(existing, option, path)
    return path


def _nearest_existing(path: Path) -> Path:
    p = _resolved(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


# ----------------------------------------------------------------------------- names
# A name catviz turns into a file or folder name, a TOML table or an archive entry (a
# profile name, a checkpoint's profile, a trial name): one rule for all of them, so that
# no name read from a file or a flag can climb out of its output folder
# (``x/../../victim``), hide a file (``.x``) or look like a flag (``-x``).
NAME_RULE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
NAME_RULE_TEXT = "1 to 64 letters, digits, '_' or '-', starting with a letter or digit"


def check_name(name: object, what: str) -> str:
    """``name`` if it follows :data:`NAME_RULE`, else one line naming ``what`` it is."""
    if not isinstance(name, str) or not NAME_RULE.fullmatch(name):
        shown = repr(name) if len(repr(name)) <= 70 else repr(name)[:67] + "..."
        raise CatvizError(f"{what} {shown}: a name must be {NAME_RULE_TEXT}")
    return name


def child_path(folder: Path, name: str, what: str = "output") -> Path:
    """``folder / name``, refused (one line) unless it is an entry directly inside
    ``folder``: the last check before catviz writes, replaces or removes it."""
    path = Path(folder) / name
    if (
        Path(name).name != name
        or name in ("", ".", "..")
        or _resolved(path).parent != _resolved(folder)
    ):
        raise CatvizError(f"{what} {name!r}: would not be inside {folder}; refused")
    return path
