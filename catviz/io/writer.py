"""Write ROS bags (ROS 1 .bag, ROS 2 sqlite3 or mcap) with rosbags, from numpy data.

The one bag writer of catviz: catworld's recorder and closed-loop trials
(:mod:`catviz.synth.recorder`) write through it, and so do the tests and benchmarks that
make real recordings; it is there for anyone who wants to turn their own data into a bag
catviz can replay. The bag is written under a temporary name and renamed when closed, so
a crash never leaves a half-written bag under the final name.
"""

from __future__ import annotations

import functools
import os
import shutil
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np

try:  # the zstd module rosbags itself uses (stdlib from Python 3.14)
    from compression import zstd  # type: ignore[import-not-found]
except ImportError:  # pragma: no cover - depends on the Python version
    from backports import zstd  # type: ignore[import-not-found,no-redef]
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from catviz.geometry.transforms import matrix_to_quat

Storage = Literal["ros1", "sqlite3", "mcap"]
ROS2_BAG_VERSION: Literal[8, 9] = 8
# rosbags' Noetic store lacks tf2_msgs; its definition is one line.
TF_MESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms"
# What a latched ROS 2 topic offers (transient local, depth 1): a late subscriber still
# gets the last message (catworld's metadata and static TF).
LATCHED_QOS = Qos(
    QosHistory.KEEP_LAST,
    1,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    QosTime(0, 0),
    QosTime(0, 0),
    QosLiveliness.AUTOMATIC,
    QosTime(0, 0),
    False,
)


class BagWriter:
    """A bag open for writing: ``write(topic, t_ns, msg)`` plus message builders.

    ``storage`` is "ros1" (a .bag file at ``path``), "sqlite3" or "mcap" (a ROS 2 bag
    folder at ``path``). Times are nanoseconds. ``version``: the ROS 2 bag format (8 or
    9). ``zstd_level`` (mcap only): zstd chunk compression at that level; any mcap reader
    (rosbags, ros2 bag, Foxglove) decompresses it transparently. Use it as a context
    manager, or :meth:`open` and :meth:`close` it.
    """

    def __init__(
        self,
        path: Path,
        storage: Storage,
        *,
        version: Literal[8, 9] = ROS2_BAG_VERSION,
        zstd_level: int | None = None,
    ) -> None:
        self.path = Path(path)
        self.storage = storage
        self.is_ros1 = storage == "ros1"
        self.typestore = get_typestore(Stores.ROS1_NOETIC if self.is_ros1 else Stores.ROS2_HUMBLE)
        if "tf2_msgs/msg/TFMessage" not in self.typestore.types:
            self.typestore.register(get_types_from_msg(TF_MESSAGE_MSG, "tf2_msgs/msg/TFMessage"))
        # ROS 1: the file under a temporary name. ROS 2: the bag folder under its own name
        # inside a temporary folder, because rosbags names the storage file after the bag
        # folder and a version-9 mcap carries that name inside it.
        self._tmp = self.path.with_name(f".{self.path.name}.partial")
        if self._tmp.exists():
            shutil.rmtree(self._tmp) if self._tmp.is_dir() else self._tmp.unlink()
        if self.is_ros1:
            self._writer: Writer1 | Writer2 = Writer1(self._tmp)
        else:
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            self._tmp.mkdir(parents=True)  # as rosbags makes a bag folder
            self._writer = Writer2(
                self._tmp / self.path.name, version=version, storage_plugin=plugin
            )
        if zstd_level is not None and storage != "mcap":
            raise ValueError(f"zstd_level is for mcap bags, not {storage}")
        self.zstd_level = zstd_level
        if zstd_level is not None:
            assert isinstance(self._writer, Writer2)
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._connections: dict[str, Connection] = {}

    def open(self) -> BagWriter:
        """Start writing (under the temporary name)."""
        self._writer.open()
        if self.zstd_level is not None:
            # rosbags compresses chunks at zstd's default level 3; the hook for another
            # level is rosbags 0.11's mcap storage attribute. If a future version lacks
            # it, the bag is still valid, only larger.
            storage: Any = getattr(self._writer, "storage", None)
            if getattr(storage, "compression", None) == "zstd" and hasattr(storage, "compressor"):
                storage.compressor = functools.partial(zstd.compress, level=self.zstd_level)
        return self

    def close(self, complete: bool = True) -> None:
        """Finish the bag: renamed to its final name when ``complete``, else removed."""
        self.__exit__(None if complete else RuntimeError, None, None)

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._writer.close()
        if exc_type is None:
            if self.path.exists():
                shutil.rmtree(self.path) if self.path.is_dir() else self.path.unlink()
            os.replace(self._tmp if self.is_ros1 else self._tmp / self.path.name, self.path)
            if not self.is_ros1:
                self._tmp.rmdir()
        else:
            shutil.rmtree(
                self._tmp, ignore_errors=True
            ) if self._tmp.is_dir() else self._tmp.unlink(missing_ok=True)

    # ------------------------------------------------------------------ writing

    def write(self, topic: str, t_ns: int, msg: object, *, latched: bool = False) -> None:
        """Serialise and write one message at log time ``t_ns``; ``latched`` (ROS 2): the
        topic's connection offers :data:`LATCHED_QOS` (decided by its first message)."""
        msgtype = msg.__msgtype__  # type: ignore[attr-defined]
        conn = self._connections.get(topic)
        if conn is None:
            if self.is_ros1:
                conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
            else:
                assert isinstance(self._writer, Writer2)
                conn = self._writer.add_connection(
                    topic,
                    msgtype,
                    typestore=self.typestore,
                    offered_qos_profiles=[LATCHED_QOS] if latched else [],
                )
            self._connections[topic] = conn
        if self.is_ros1:
            data = self.typestore.serialize_ros1(msg, msgtype)
        else:
            data = self.typestore.serialize_cdr(msg, msgtype)
        self._writer.write(conn, t_ns, data)

    # ------------------------------------------------------------------ builders

    def _t(self, name: str):
        return self.typestore.types[name]

    def time(self, t_ns: int) -> object:
        return self._t("builtin_interfaces/msg/Time")(
            sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000
        )

    def header(self, t_ns: int, frame_id: str) -> object:
        Header = self._t("std_msgs/msg/Header")
        if self.is_ros1:
            return Header(seq=0, stamp=self.time(t_ns), frame_id=frame_id)
        return Header(stamp=self.time(t_ns), frame_id=frame_id)

    def image(
        self,
        t_ns: int,
        frame_id: str,
        array: np.ndarray,
        encoding: str,
        *,
        pad_bytes: int = 0,
        bigendian: bool = False,
    ) -> object:
        """sensor_msgs/Image; ``pad_bytes`` extra bytes per row exercise ``step`` handling."""
        arr = np.ascontiguousarray(array)
        if bigendian and arr.dtype.itemsize > 1:
            arr = arr.astype(arr.dtype.newbyteorder(">"))
        h, w = arr.shape[:2]
        # an empty image (0 x 0 is legal in a message, and a fault case) has 0-byte rows
        row = arr.reshape(h, w * int(np.prod(arr.shape[2:]))).view(np.uint8)
        if pad_bytes:
            row = np.concatenate([row, np.zeros((h, pad_bytes), np.uint8)], axis=1)
        return self._t("sensor_msgs/msg/Image")(
            header=self.header(t_ns, frame_id),
            height=h,
            width=w,
            encoding=encoding,
            is_bigendian=int(bigendian),
            step=row.shape[1],
            data=row.ravel().copy(),
        )

    def compressed(self, t_ns: int, frame_id: str, data: bytes, fmt: str) -> object:
        """sensor_msgs/CompressedImage with raw payload bytes and a format string."""
        return self._t("sensor_msgs/msg/CompressedImage")(
            header=self.header(t_ns, frame_id),
            format=fmt,
            data=np.frombuffer(data, np.uint8).copy(),
        )

    def camera_info(
        self,
        t_ns: int,
        frame_id: str,
        K: np.ndarray,
        width: int,
        height: int,
        D: np.ndarray | None = None,
        model: str = "plumb_bob",
    ) -> object:
        D = np.zeros(5) if D is None else np.asarray(D, dtype=np.float64)
        P = np.zeros((3, 4))
        P[:, :3] = K
        RegionOfInterest = self._t("sensor_msgs/msg/RegionOfInterest")
        fields = {
            "header": self.header(t_ns, frame_id),
            "height": height,
            "width": width,
            "distortion_model": model,
            "binning_x": 0,
            "binning_y": 0,
            "roi": RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
        }
        arrays = {"d": D, "k": np.asarray(K, float).ravel(), "r": np.eye(3).ravel(), "p": P.ravel()}
        for key, value in arrays.items():
            fields[key.upper() if self.is_ros1 else key] = value
        return self._t("sensor_msgs/msg/CameraInfo")(**fields)

    def _pose(self, T: np.ndarray) -> object:
        q = matrix_to_quat(T[:3, :3])
        return self._t("geometry_msgs/msg/Pose")(
            position=self._t("geometry_msgs/msg/Point")(x=T[0, 3], y=T[1, 3], z=T[2, 3]),
            orientation=self._t("geometry_msgs/msg/Quaternion")(x=q[0], y=q[1], z=q[2], w=q[3]),
        )

    def odometry(self, t_ns: int, parent: str, child: str, T: np.ndarray) -> object:
        """nav_msgs/Odometry: T is T_parent_child (4x4)."""
        cov = np.zeros(36)
        Vector3 = self._t("geometry_msgs/msg/Vector3")
        twist = self._t("geometry_msgs/msg/Twist")(
            linear=Vector3(x=0.0, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.0)
        )
        return self._t("nav_msgs/msg/Odometry")(
            header=self.header(t_ns, parent),
            child_frame_id=child,
            pose=self._t("geometry_msgs/msg/PoseWithCovariance")(
                pose=self._pose(T), covariance=cov
            ),
            twist=self._t("geometry_msgs/msg/TwistWithCovariance")(twist=twist, covariance=cov),
        )

    def pose_stamped(self, t_ns: int, parent: str, T: np.ndarray) -> object:
        return self._t("geometry_msgs/msg/PoseStamped")(
            header=self.header(t_ns, parent), pose=self._pose(T)
        )

    def pose_with_covariance(self, t_ns: int, parent: str, T: np.ndarray) -> object:
        return self._t("geometry_msgs/msg/PoseWithCovarianceStamped")(
            header=self.header(t_ns, parent),
            pose=self._t("geometry_msgs/msg/PoseWithCovariance")(
                pose=self._pose(T), covariance=np.zeros(36)
            ),
        )

    def tf(self, items: list[tuple[int, str, str, np.ndarray]]) -> object:
        """tf2_msgs/TFMessage from (t_ns, parent, child, T_parent_child) tuples."""
        transforms = []
        for t_ns, parent, child, T in items:
            q = matrix_to_quat(T[:3, :3])
            transforms.append(
                self._t("geometry_msgs/msg/TransformStamped")(
                    header=self.header(t_ns, parent),
                    child_frame_id=child,
                    transform=self._t("geometry_msgs/msg/Transform")(
                        translation=self._t("geometry_msgs/msg/Vector3")(
                            x=T[0, 3], y=T[1, 3], z=T[2, 3]
                        ),
                        rotation=self._t("geometry_msgs/msg/Quaternion")(
                            x=q[0], y=q[1], z=q[2], w=q[3]
                        ),
                    ),
                )
            )
        return self._t("tf2_msgs/msg/TFMessage")(transforms=transforms)

    def string(self, text: str) -> object:
        return self._t("std_msgs/msg/String")(data=text)


def claim_size(data: bytes, width: int, height: int) -> bytes:
    """A JPEG or PNG whose header is rewritten to claim ``width`` x ``height`` (the pixel
    data stays as it is): the size-bomb images of fault-injection tests and benchmarks."""
    b = bytearray(data)
    if b[:4] == b"\x89PNG":
        b[16:20], b[20:24] = width.to_bytes(4, "big"), height.to_bytes(4, "big")
        return bytes(b)
    i = 2
    while b[i + 1] != 0xC0:  # to the baseline SOF marker, segment by segment
        i += 2 + int.from_bytes(b[i + 2 : i + 4], "big")
    b[i + 5 : i + 7], b[i + 7 : i + 9] = height.to_bytes(2, "big"), width.to_bytes(2, "big")
    return bytes(b)
