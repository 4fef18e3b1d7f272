"""Pick the streams replay uses: colour, depth, camera_info, pose. Each choice says why.

The rules, in order (each can be overridden with the flag it names):

- colour (``--rgb-topic``): sensor_msgs/Image or CompressedImage topics that carry colour
  (rgb8/bgr8/rgba8/bgra8/mono8, JPEG/PNG) and are not depth or ground truth. Preferred:
  a name with "color"/"rgb"; then CompressedImage (passed to the viewer without
  re-encoding); then the most messages; then alphabetical order.
- depth (``--depth-topic``): images with a depth encoding (16UC1, 32FC1, compressedDepth)
  or "depth" in the name. Preferred: the namespace shared with the colour topic, then
  "aligned"/"registered" in the name, then the most messages.
- camera_info (``--camera-info-topic``): the CameraInfo topic sharing the longest leading
  namespace with the colour topic.
- pose (``--pose-topic``): nav_msgs/Odometry, else PoseWithCovarianceStamped, else
  PoseStamped (most messages first); else ``tf`` when /tf has a moving base frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection

from catviz.config import ReplayConfig
from catviz.core.errors import CatvizError
from catviz.core.topics import GT_PREFIX, METADATA_TOPIC
from catviz.io.bag import iter_messages
from catviz.io.messages import DEPTH_ENCODINGS

IMAGE_TYPES = ("sensor_msgs/msg/Image",)
COMPRESSED_TYPES = ("sensor_msgs/msg/CompressedImage",)
CAMERA_INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)
ODOM_TYPES = ("nav_msgs/msg/Odometry",)
POSE_COV_TYPES = ("geometry_msgs/msg/PoseWithCovarianceStamped",)
POSE_TYPES = ("geometry_msgs/msg/PoseStamped",)
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
POSE_SOURCE_TF = "tf"


@dataclass
class StreamChoice:
    """The topics replay reads, and a one-line reason per choice (for ``catviz info``)."""

    rgb: str
    depth: str | None
    camera_info: str | None
    pose: str | None  # a pose topic, POSE_SOURCE_TF, or None
    tf: list[str] = field(default_factory=list)
    tf_static: list[str] = field(default_factory=list)
    ground_truth: list[str] = field(default_factory=list)
    metadata: str | None = None
    reasons: dict[str, str] = field(default_factory=dict)
    msgtypes: dict[str, str] = field(default_factory=dict)


def _segments(topic: str) -> list[str]:
    return [s for s in topic.split("/") if s]


def _common_prefix(a: str, b: str) -> int:
    n = 0
    for x, y in zip(_segments(a), _segments(b), strict=False):
        if x != y:
            break
        n += 1
    return n


def _namespace(topic: str) -> str:
    """The camera namespace of an image topic: /camera/color/image_raw → /camera."""
    segs = _segments(topic)
    return "/" + segs[0] if segs else "/"


def _is_ground_truth(topic: str) -> bool:
    return topic.startswith(GT_PREFIX) or any(
        s in ("gt", "ground_truth", "groundtruth") for s in _segments(topic)
    )


def _peek(reader: AnyReader, conn: Connection, path: Path) -> object | None:
    for _conn, _t, msg in iter_messages(reader, [conn], path):
        return msg
    return None


def _encoding(msg: object | None) -> str:
    return str(getattr(msg, "encoding", None) or getattr(msg, "format", ""))


def _image_kind(
    reader: AnyReader, topic: str, conns: list[Connection], path: Path
) -> tuple[str, str]:
    """('depth' | 'color' | 'other', encoding) of an image topic, from name and first message."""
    msg = _peek(reader, conns[0], path)
    return _kind_of(topic, conns[0].msgtype, msg), _encoding(msg)


def _kind_of(topic: str, msgtype: str, msg: object | None) -> str:
    name = topic.lower()
    if msgtype in COMPRESSED_TYPES:
        fmt = str(getattr(msg, "format", "")).lower()
        if "compresseddepth" in fmt or "compresseddepth" in name.replace("_", ""):
            return "depth"
        return "depth" if "depth" in name else "color"
    enc = str(getattr(msg, "encoding", ""))
    if enc in ("16UC1", "32FC1") or "depth" in name:
        return "depth" if enc in (*DEPTH_ENCODINGS, "") else "other"
    if enc in ("rgb8", "bgr8", "rgba8", "bgra8", "mono8", "8UC1", "mono16", ""):
        return "color"
    return "other"


def _by_topic(reader: AnyReader) -> dict[str, list[Connection]]:
    out: dict[str, list[Connection]] = {}
    for conn in reader.connections:
        out.setdefault(conn.topic, []).append(conn)
    return out


def _count(conns: list[Connection]) -> int:
    return sum(c.msgcount for c in conns)


def _require_topic(
    topic: str,
    topics: dict[str, list[Connection]],
    flag: str,
    path: Path,
    types: tuple[str, ...] = (),
) -> None:
    """A topic named by a flag must be in the bag and, given ``types``, of one of them
    (``--rgb-topic /odom`` would otherwise be decoded as an image)."""
    if topic not in topics:
        raise CatvizError(
            f"{path}: {flag} {topic!r} is not in the bag (topics: {', '.join(sorted(topics))})"
        )
    msgtype = topics[topic][0].msgtype
    if types and msgtype not in types:
        fitting = sorted(t for t, c in topics.items() if c[0].msgtype in types)
        raise CatvizError(
            f"{path}: {flag} {topic!r} carries {msgtype}, not {' or '.join(types)}"
            f" (topics that do: {', '.join(fitting) or 'none'})"
        )


def discover_streams(reader: AnyReader, path: Path, config: ReplayConfig) -> StreamChoice:
    """Choose colour, depth, camera_info and pose streams by the rules in the module doc."""
    topics = _by_topic(reader)
    msgtype = {t: c[0].msgtype for t, c in topics.items()}
    reasons: dict[str, str] = {}
    overrides = config.topics

    images = [
        t
        for t, c in topics.items()
        if msgtype[t] in IMAGE_TYPES + COMPRESSED_TYPES and not _is_ground_truth(t)
    ]
    peeked = {t: _image_kind(reader, t, topics[t], path) for t in images}
    kinds = {t: kind for t, (kind, _enc) in peeked.items()}
    colors = [t for t in images if kinds[t] == "color"]
    depths = [t for t in images if kinds[t] == "depth"]

    # ---- colour
    if overrides.rgb:
        _require_topic(overrides.rgb, topics, "--rgb-topic", path, IMAGE_TYPES + COMPRESSED_TYPES)
        rgb = overrides.rgb
        reasons["rgb"] = "set with --rgb-topic / config"
    else:
        if not colors:
            others = [f"{t} has {peeked[t][1]!r}" for t in images if kinds[t] == "other"]
            detail = (
                f" ({', '.join(others)}: unsupported encoding; supported: "
                "rgb8, bgr8, rgba8, bgra8, mono8, mono16, JPEG, PNG)"
                if others
                else ""
            )
            raise CatvizError(
                f"{path}: no colour image topic (sensor_msgs/Image or CompressedImage) found"
                f"{detail}; pass one with --rgb-topic"
            )

        def color_rank(t: str) -> tuple:
            named = any(k in t.lower() for k in ("color", "colour", "rgb"))
            return (-named, -(msgtype[t] in COMPRESSED_TYPES), -_count(topics[t]), t)

        colors.sort(key=color_rank)
        rgb = colors[0]
        reasons["rgb"] = (
            "the only colour image topic"
            if len(colors) == 1
            else (
                f"{len(colors)} colour topics ({', '.join(colors)}); took {rgb} by the rule "
                "'color/rgb in name, then compressed, then most messages' "
                "(override with --rgb-topic)"
            )
        )

    # ---- depth
    if overrides.depth:
        _require_topic(
            overrides.depth, topics, "--depth-topic", path, IMAGE_TYPES + COMPRESSED_TYPES
        )
        depth: str | None = overrides.depth
        reasons["depth"] = "set with --depth-topic / config"
    elif depths:

        def depth_rank(t: str) -> tuple:
            same_ns = _namespace(t) == _namespace(rgb)
            aligned = any(k in t.lower() for k in ("aligned", "registered"))
            return (-same_ns, -aligned, -_count(topics[t]), t)

        depths.sort(key=depth_rank)
        depth = depths[0]
        reasons["depth"] = (
            "the only depth topic"
            if len(depths) == 1
            else (
                f"{len(depths)} depth topics ({', '.join(depths)}); took {depth} by the rule "
                "'same namespace as colour, then aligned/registered, then most messages' "
                "(override with --depth-topic)"
            )
        )
    else:
        depth = None
        reasons["depth"] = "no depth topic: frames are shown without depth or occlusion test"

    # ---- camera_info
    infos = [t for t in topics if msgtype[t] in CAMERA_INFO_TYPES]
    if overrides.camera_info:
        _require_topic(
            overrides.camera_info, topics, "--camera-info-topic", path, CAMERA_INFO_TYPES
        )
        camera_info: str | None = overrides.camera_info
        reasons["camera_info"] = "set with --camera-info-topic / config"
    elif infos:
        infos.sort(key=lambda t: (-_common_prefix(t, rgb), -_count(topics[t]), t))
        camera_info = infos[0]
        reasons["camera_info"] = (
            f"shares the namespace /{'/'.join(_segments(rgb)[: _common_prefix(camera_info, rgb)])}"
            f" with {rgb}"
            + ("" if len(infos) == 1 else f" (of {len(infos)}; override with --camera-info-topic)")
        )
    else:
        camera_info = None
        reasons["camera_info"] = "no CameraInfo topic: needs --intrinsics fx,fy,cx,cy"

    # ---- TF and pose
    tf = [t for t in topics if msgtype[t] in TF_TYPES and "static" not in t]
    tf_static = [t for t in topics if msgtype[t] in TF_TYPES and "static" in t]
    if overrides.pose:
        if overrides.pose != POSE_SOURCE_TF:
            _require_topic(
                overrides.pose,
                topics,
                "--pose-topic",
                path,
                ODOM_TYPES + POSE_COV_TYPES + POSE_TYPES,
            )
        pose: str | None = overrides.pose
        reasons["pose"] = "set with --pose-topic / config"
    else:
        pose = None
        for types, label in (
            (ODOM_TYPES, "nav_msgs/Odometry"),
            (POSE_COV_TYPES, "PoseWithCovarianceStamped"),
            (POSE_TYPES, "PoseStamped"),
        ):
            cands = sorted(
                (t for t in topics if msgtype[t] in types), key=lambda t: (-_count(topics[t]), t)
            )
            if cands:
                pose = cands[0]
                more = f" with the most messages of {', '.join(cands)}" if len(cands) > 1 else ""
                reasons["pose"] = f"{label} topic{more} (override with --pose-topic)"
                break
        if pose is None and tf:
            pose = POSE_SOURCE_TF
            reasons["pose"] = f"no pose topic; the base frame's motion from {', '.join(tf)}"
        elif pose is None:
            reasons["pose"] = "no pose topic and no /tf: frames have no pose or trajectory"

    ground_truth = sorted(t for t in topics if _is_ground_truth(t))
    return StreamChoice(
        rgb=rgb,
        depth=depth,
        camera_info=camera_info,
        pose=pose,
        tf=tf,
        tf_static=tf_static,
        ground_truth=ground_truth,
        metadata=METADATA_TOPIC if METADATA_TOPIC in topics else None,
        reasons=reasons,
        msgtypes=msgtype,
    )
