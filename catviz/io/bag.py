"""Open any ROS recording through rosbags and stream its messages in time order.

Accepted: a ROS 1 ``.bag`` file, a ROS 2 bag folder (``metadata.yaml`` with sqlite3
``.db3`` or ``.mcap`` storage), and a bare ``.mcap`` or ``.db3`` file. Messages are read
lazily by rosbags (chunk by chunk), so memory does not grow with the length of the bag.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.typesys import Stores, get_typestore

from catviz.core.errors import CatvizError
from catviz.core.paths import kind_of, require_regular_file

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class TopicSummary:
    """What ``catviz info`` shows per topic. Times in seconds since the bag start."""

    name: str
    msgtype: str
    count: int
    first_s: float | None
    last_s: float | None

    @property
    def rate_hz(self) -> float | None:
        """Mean rate over the topic's own span; None with fewer than two messages."""
        if self.count < 2 or self.first_s is None or self.last_s is None:
            return None
        span = self.last_s - self.first_s
        return (self.count - 1) / span if span > 0 else None


def recording_name(path: Path) -> str:
    """A short name for a recording: the bag file's stem or the bag folder's name."""
    path = Path(os.path.abspath(path))  # "recs/a/.." is named "recs", not ".."
    return path.name if path.is_dir() else path.stem


def _check_path(path: Path) -> None:
    """Refuse what is not a recording from its name and ``stat`` alone, before opening it
    (a FIFO or device named ``x.bag`` would block or never end)."""
    kind = kind_of(path)
    if kind is None:
        raise CatvizError(f"recording not found: {path} (check the path)")
    if kind == "a folder":
        if kind_of(path / "metadata.yaml") is None:
            raise CatvizError(
                f"{path}: a folder but not a ROS 2 bag (no metadata.yaml); "
                "pass the bag folder, a .bag, .mcap or .db3 file"
            )
        for part in (
            path / "metadata.yaml",
            *sorted(path.glob("*.db3")),
            *sorted(path.glob("*.mcap")),
        ):
            require_regular_file(part, "recording")
        return
    require_regular_file(path, "recording")
    if path.suffix not in (".bag", ".mcap", ".db3"):
        raise CatvizError(
            f"{path}: not a recording catviz can read (expected a ROS 1 .bag, a ROS 2 bag "
            "folder, or a .mcap/.db3 file)"
        )


@contextmanager
def open_bag(path: Path) -> Iterator[AnyReader]:
    """Open a recording for reading; every rosbags failure becomes a one-line CatvizError."""
    path = Path(path)
    _check_path(path)
    reader = AnyReader([path])
    try:
        try:
            reader.open()
        except AnyReaderError:
            # Older ROS 2 bags carry no message definitions: again with the Humble types.
            # Only then: building them imports every ROS 2 distribution's types, ~0.1 s
            # of every command's start-up otherwise. A bag that is broken fails again.
            reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError, IndexError) as exc:
        raise CatvizError(
            f"{path}: cannot open as a bag ({_first_line(exc)}); is it truncated or corrupt?"
        ) from None
    try:
        yield reader
    finally:
        reader.close()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


def iter_messages(
    reader: AnyReader,
    connections: Sequence[Connection],
    path: Path,
    start_ns: int | None = None,
    stop_ns: int | None = None,
) -> Iterator[tuple[Connection, int, object]]:
    """Yield (connection, log time ns, decoded message) in log-time order.

    A message that fails to deserialise is a corrupt recording: it raises a CatvizError
    naming the topic and time, since everything after it is suspect too.
    """
    if not connections:
        return
    try:
        for conn, t_ns, raw in reader.messages(
            connections=connections, start=start_ns, stop=stop_ns
        ):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except (AnyReaderError, ValueError, IndexError, KeyError) as exc:
                raise CatvizError(
                    f"{path}: message on {conn.topic} at t={t_ns / NS_PER_S:.3f} s cannot be "
                    f"decoded ({_first_line(exc)}); the bag may be corrupt"
                ) from None
            yield conn, t_ns, msg
    except CatvizError:
        raise
    except Exception as exc:  # rosbags raises many kinds on a truncated file
        raise CatvizError(
            f"{path}: reading failed ({type(exc).__name__}: {_first_line(exc)}); "
            "the bag may be truncated or corrupt"
        ) from None


def summarize_topics(reader: AnyReader, path: Path) -> list[TopicSummary]:
    """Per-topic type, count and first/last log times (seconds since the bag start).

    Reads only the index where rosbags has one; the first/last times need one pass over
    the message timestamps (not the payloads are decoded).
    """
    start = reader.start_time
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    try:
        for conn, t_ns, _raw in reader.messages():
            first.setdefault(conn.topic, t_ns)
            last[conn.topic] = t_ns
    except Exception as exc:
        raise CatvizError(
            f"{path}: reading failed ({type(exc).__name__}: {_first_line(exc)}); "
            "the bag may be truncated or corrupt"
        ) from None
    out = []
    for name, info in sorted(reader.topics.items()):
        f, la = first.get(name), last.get(name)
        out.append(
            TopicSummary(
                name=name,
                msgtype=info.msgtype or "?",
                count=info.msgcount,
                first_s=None if f is None else (f - start) / NS_PER_S,
                last_s=None if la is None else (la - start) / NS_PER_S,
            )
        )
    return out
