"""Decode ROS messages (as rosbags deserialises them) into numpy arrays and dataclasses.

Colour images come out as HxWx3 uint8 RGB; depth as HxW float32 metres with NaN where
invalid (0 in a 16UC1/mono16 image, 0/NaN/inf in 32FC1). ROS 1 and ROS 2 spell some
fields differently (``K`` vs ``k``); the helpers here accept both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from catviz.core.errors import CatvizError
from catviz.geometry.camera import CameraModel, millimetres_to_metres

# sensor_msgs/Image encodings: (numpy dtype, channels).
IMAGE_ENCODINGS: dict[str, tuple[str, int]] = {
    "rgb8": ("u1", 3),
    "bgr8": ("u1", 3),
    "rgba8": ("u1", 4),
    "bgra8": ("u1", 4),
    "mono8": ("u1", 1),
    "8UC1": ("u1", 1),
    "mono16": ("u2", 1),
    "16UC1": ("u2", 1),
    "32FC1": ("f4", 1),
}
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")
PNG_MAGIC = b"\x89PNG"
COMPRESSED_DEPTH_HEADER_BYTES = 12  # int32 format + float32 depthParam[2]


def stamp_ns(msg: object) -> int:
    """Header stamp of a stamped message in nanoseconds."""
    stamp = msg.header.stamp  # type: ignore[attr-defined]
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _field(msg: object, name: str) -> object:
    """A field spelled lower-case in ROS 2 and upper-case in ROS 1 (K/k, D/d, ...)."""
    if hasattr(msg, name):
        return getattr(msg, name)
    return getattr(msg, name.upper())


# ---------------------------------------------------------------------------- images


def image_to_array(msg: object, topic: str) -> np.ndarray:
    """A sensor_msgs/Image as a numpy array (H, W) or (H, W, C) in its own encoding.

    Honours ``step`` (row padding) and ``is_bigendian``. Raises CatvizError for an unknown
    encoding or a buffer too short for the stated size.
    """
    enc = str(msg.encoding)  # type: ignore[attr-defined]
    if enc not in IMAGE_ENCODINGS:
        raise CatvizError(
            f"{topic}: unsupported image encoding {enc!r} (supported: {', '.join(IMAGE_ENCODINGS)})"
        )
    kind, channels = IMAGE_ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)  # type: ignore[attr-defined]
    itemsize = int(kind[1])
    order = ">" if msg.is_bigendian else "<"  # type: ignore[attr-defined]
    dtype = np.dtype(order + kind)
    row_bytes = w * channels * itemsize
    data = np.asarray(msg.data, dtype=np.uint8)  # type: ignore[attr-defined]
    if step < row_bytes or data.size < step * (h - 1) + row_bytes:
        raise CatvizError(
            f"{topic}: image data too short for {w}x{h} {enc} (step {step}, {data.size} bytes)"
        )
    if data.size < step * h:  # last row may lack its padding
        data = np.concatenate([data, np.zeros(step * h - data.size, np.uint8)])
    rows = data[: step * h].reshape(h, step)[:, :row_bytes]
    arr = np.ascontiguousarray(rows).view(dtype).reshape(h, w, channels)
    if not dtype.isnative:
        arr = arr.astype(dtype.newbyteorder("="))
    return arr[:, :, 0] if channels == 1 else arr


def jpeg_or_png_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's SOF marker or a PNG's IHDR chunk; None if neither."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        length = int.from_bytes(data[i + 2 : i + 4], "big")
        # SOF0..SOF15 except DHT (C4), JPG (C8) and DAC (CC) carry the frame size.
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            h = int.from_bytes(data[i + 5 : i + 7], "big")
            w = int.from_bytes(data[i + 7 : i + 9], "big")
            return w, h
        i += 2 + length
    return None


# The largest image file catviz decodes outside a recording (a NaviTrace image, a
# reviewed mask): an 8K frame is 33 MP; a header claiming 20000 x 20000 would need 1.2 GB.
MAX_FILE_IMAGE_PIXELS = 40_000_000


def decode_image_bytes(data: bytes, what: str, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """A PNG or JPEG (its bytes) decoded by OpenCV, its size read from its header first:
    empty, over :data:`MAX_FILE_IMAGE_PIXELS`, neither PNG nor JPEG, or undecodable is one
    line naming ``what``, before anything is allocated for the pixels."""
    size = jpeg_or_png_size(data)
    if size is None:
        raise CatvizError(f"{what}: not a PNG or JPEG image; save it as PNG or JPEG")
    w, h = size
    if w <= 0 or h <= 0:
        raise CatvizError(f"{what}: empty image ({w}x{h})")
    if w * h > MAX_FILE_IMAGE_PIXELS:
        raise CatvizError(
            f"{what}: image too large ({w}x{h} in its header, over {MAX_FILE_IMAGE_PIXELS:,} "
            "pixels); a damaged or hostile file"
        )
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None:
        raise CatvizError(f"{what}: the image cannot be decoded (damaged?)")
    if img.shape[:2] != (h, w):  # pragma: no cover - OpenCV decodes what the header says
        raise CatvizError(f"{what}: decoded {img.shape[1]}x{img.shape[0]}, header says {w}x{h}")
    return img


def read_image_file(path: Path, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """:func:`decode_image_bytes` of the file at ``path`` (a regular file only)."""
    from catviz.core.paths import require_regular_file

    require_regular_file(path, "image")
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise CatvizError(f"{path}: cannot read ({exc.strerror})") from None
    return decode_image_bytes(data, str(path), flags)


def check_jpeg_structure(data: bytes, topic: str) -> None:
    """A CatvizError for a JPEG that the viewer would get broken: no scan (SOS) after its
    header, no end marker (EOI), or entropy data libjpeg cannot decode. Replay passes
    JPEGs to the viewer undecoded, so this is what stands between a broken image and the
    viewer. The decode runs at 1/8 scale in grey (the entropy data is read whole, the
    inverse DCT mostly skipped: ~0.25 ms on 640x480 against ~0.7 ms for a full decode)
    and fails exactly where the full decode of label, eval and train fails; corruption
    libjpeg tolerates (a warning, a garbled patch) passes in every command alike."""
    sos = data.find(b"\xff\xda")
    if sos < 0:
        raise CatvizError(f"{topic}: JPEG has no image data (no scan after its header)")
    if data.rfind(b"\xff\xd9") < sos:
        raise CatvizError(f"{topic}: JPEG is truncated (no end marker)")
    if cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_REDUCED_GRAYSCALE_8) is None:
        raise CatvizError(f"{topic}: JPEG could not be decoded (corrupt image data)")


def declared_size(msg: object, topic: str) -> tuple[int, int]:
    """(width, height) an Image or CompressedImage (JPEG, PNG, compressedDepth) declares,
    read from its fields or its header without decoding any pixel."""
    if hasattr(msg, "width") and not hasattr(msg, "format"):
        return int(msg.width), int(msg.height)  # type: ignore[attr-defined]
    data = np.asarray(msg.data, dtype=np.uint8).tobytes()  # type: ignore[attr-defined]
    if "compresseddepth" in str(getattr(msg, "format", "")).lower() and not data.startswith(
        PNG_MAGIC
    ):
        data = data[COMPRESSED_DEPTH_HEADER_BYTES:]
    size = jpeg_or_png_size(data)
    if size is None:
        raise CatvizError(f"{topic}: compressed image is neither JPEG nor PNG (undecodable)")
    return size


def check_image_size(msg: object, topic: str, max_pixels: int) -> tuple[int, int]:
    """:func:`declared_size`, refused (CatvizError) when empty or over ``max_pixels``
    (``[sync] max_image_pixels``): checked before anything is allocated for the pixels."""
    w, h = declared_size(msg, topic)
    if w <= 0 or h <= 0:
        raise CatvizError(f"{topic}: empty image ({w}x{h})")
    if w * h > max_pixels:
        raise CatvizError(
            f"{topic}: image too large ({w}x{h} declared, over the limit of "
            f"{max_pixels:,} pixels; raise [sync] max_image_pixels if real)"
        )
    return w, h


def to_rgb(arr: np.ndarray, encoding: str) -> np.ndarray:
    """Convert an image array in a ROS encoding to HxWx3 uint8 RGB."""
    if encoding == "rgb8":
        return arr
    if encoding == "bgr8":
        return cv2.cvtColor(arr, cv2.COLOR_BGR2RGB)
    if encoding == "rgba8":
        return np.ascontiguousarray(arr[:, :, :3])
    if encoding == "bgra8":
        return cv2.cvtColor(arr, cv2.COLOR_BGRA2RGB)
    if arr.dtype == np.uint16:
        arr = (arr >> 8).astype(np.uint8)
    elif arr.dtype != np.uint8:
        arr = np.clip(np.nan_to_num(arr), 0, 255).astype(np.uint8)
    return cv2.cvtColor(arr, cv2.COLOR_GRAY2RGB)


def depth_to_metres(arr: np.ndarray, encoding: str, topic: str) -> np.ndarray:
    """Depth array (16UC1/mono16 millimetres or 32FC1 metres) to float32 metres, NaN invalid.

    Zero, negative, NaN and inf are all invalid: drivers use each of them for "no return".
    """
    if encoding in ("16UC1", "mono16"):
        return millimetres_to_metres(arr)
    if encoding == "32FC1":
        depth = arr.astype(np.float32, copy=True)
    else:
        raise CatvizError(
            f"{topic}: depth image has encoding {encoding!r}; expected 16UC1 (mm) or 32FC1 (m)"
        )
    depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
    return depth


def decode_image(msg: object, topic: str) -> tuple[np.ndarray, str]:
    """Decode a sensor_msgs/Image: (array in its encoding, encoding)."""
    return image_to_array(msg, topic), str(msg.encoding)  # type: ignore[attr-defined]


def decode_rgb(msg: object, topic: str) -> np.ndarray:
    """Any colour message (Image or CompressedImage) to HxWx3 uint8 RGB."""
    if hasattr(msg, "encoding"):
        arr, enc = decode_image(msg, topic)
        return to_rgb(arr, enc)
    return decode_compressed_rgb(msg, topic)


def decode_compressed_rgb(msg: object, topic: str) -> np.ndarray:
    """A sensor_msgs/CompressedImage (JPEG or PNG) to HxWx3 uint8 RGB."""
    fmt = str(msg.format).lower()  # type: ignore[attr-defined]
    if "compresseddepth" in fmt:
        raise CatvizError(f"{topic}: compressedDepth image on a colour topic (use --depth-topic)")
    buf = np.asarray(msg.data, dtype=np.uint8)  # type: ignore[attr-defined]
    img: np.ndarray | None = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise CatvizError(f"{topic}: compressed image (format {fmt!r}) cannot be decoded")
    if img.ndim == 2:
        return to_rgb(img, "mono16" if img.dtype == np.uint16 else "mono8")
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    code = cv2.COLOR_BGRA2RGB if img.shape[2] == 4 else cv2.COLOR_BGR2RGB
    # image_transport's "rgb8; jpeg compressed bgr8" means OpenCV already gives BGR.
    return cv2.cvtColor(img, code)


def decode_depth(msg: object, topic: str) -> np.ndarray:
    """Any depth message (Image 16UC1/32FC1 or compressedDepth) to float32 metres."""
    if hasattr(msg, "encoding"):
        arr, enc = decode_image(msg, topic)
        return depth_to_metres(arr, enc, topic)
    return decode_compressed_depth(msg, topic)


def decode_depth_raw(msg: object, topic: str) -> tuple[np.ndarray, bool]:
    """A depth message as recorded when that is integer millimetres, else metres.

    Returns (array, is_mm): uint16 millimetres (0 = invalid) for Image 16UC1/mono16, which
    replay can log without converting, or float32 metres (NaN invalid) for the rest.
    """
    if getattr(msg, "encoding", None) in ("16UC1", "mono16"):
        arr, _ = decode_image(msg, topic)
        return arr, True
    return decode_depth(msg, topic), False


def decode_compressed_depth(msg: object, topic: str) -> np.ndarray:
    """image_transport ``compressedDepth`` (PNG) to float32 metres, NaN invalid.

    Format strings look like ``"16UC1; compressedDepth png"`` or ``"32FC1; compressedDepth"``.
    The payload is a 12-byte ConfigHeader (int32 format, float32 depthQuantA, depthQuantB)
    followed by a 16-bit PNG; very old publishers of 16UC1 omit the header. 32FC1 depth is
    stored as quantised inverse depth: ``d = depthQuantA / (v - depthQuantB)``, v = 0 invalid.
    """
    fmt = str(msg.format)  # type: ignore[attr-defined]
    data = bytes(np.asarray(msg.data, dtype=np.uint8))  # type: ignore[attr-defined]
    if "compresseddepth" not in fmt.lower():
        raise CatvizError(f"{topic}: CompressedImage format {fmt!r} is not a depth format")
    if "rvl" in fmt.lower():
        raise CatvizError(f"{topic}: compressedDepth RVL is not supported; republish as png")
    encoding = fmt.split(";")[0].strip()
    header = b""
    if not data.startswith(PNG_MAGIC):
        header, data = (
            data[:COMPRESSED_DEPTH_HEADER_BYTES],
            data[COMPRESSED_DEPTH_HEADER_BYTES:],
        )
    png = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if png is None or png.dtype != np.uint16:
        raise CatvizError(f"{topic}: compressedDepth payload is not a 16-bit PNG")
    if encoding == "16UC1":
        return depth_to_metres(png, "16UC1", topic)
    if encoding == "32FC1":
        if len(header) != COMPRESSED_DEPTH_HEADER_BYTES:
            raise CatvizError(f"{topic}: 32FC1 compressedDepth without its quantisation header")
        _fmt, quant_a, quant_b = np.frombuffer(header, dtype="<i4,<f4,<f4")[0].tolist()
        v = png.astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.where(v > 0, quant_a / (v - quant_b), np.nan).astype(np.float32)
        depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
        return depth
    raise CatvizError(f"{topic}: compressedDepth with encoding {encoding!r} is not supported")


# ---------------------------------------------------------------------- camera info


SUPPORTED_DISTORTION = ("plumb_bob", "rational_polynomial", "")
DISTORTION_LENGTHS = (4, 5, 8, 12, 14)  # the coefficient counts OpenCV accepts


def decode_camera_info(msg: object, topic: str, notes: list[str] | None = None) -> CameraModel:
    """sensor_msgs/CameraInfo (ROS 1 or 2) to a CameraModel.

    K must be finite with fx, fy > 0 (else a CatvizError saying to pass --intrinsics).
    A distortion vector of a length OpenCV cannot use (3, 6, ...) or with NaN/inf is
    dropped, with a line added to ``notes``. A size of 0 x 0 ("unknown") is kept as 0 x 0:
    the intrinsics are then taken as the images' own (:meth:`CameraModel.scaled_to`).
    """
    K = np.asarray(_field(msg, "k"), dtype=np.float64).reshape(3, 3)
    D = np.asarray(_field(msg, "d"), dtype=np.float64).ravel()
    model = str(msg.distortion_model)  # type: ignore[attr-defined]
    if not np.isfinite(K).all():
        raise CatvizError(
            f"{topic}: CameraInfo K has NaN/inf values; pass --intrinsics fx,fy,cx,cy to replace it"
        )
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CatvizError(f"{topic}: CameraInfo has no intrinsics (K is zero); use --intrinsics")
    if model not in SUPPORTED_DISTORTION and np.any(D != 0):
        raise CatvizError(
            f"{topic}: distortion model {model!r} is not supported "
            f"(supported: plumb_bob, rational_polynomial)"
        )
    if D.size and (D.size not in DISTORTION_LENGTHS or not np.isfinite(D).all()):
        if notes is not None:
            why = "NaN/inf values" if D.size in DISTORTION_LENGTHS else f"{D.size} values"
            notes.append(
                f"{topic}: distortion vector has {why} (OpenCV takes "
                f"{', '.join(map(str, DISTORTION_LENGTHS))} finite ones): ignored, "
                "the camera is taken as undistorted"
            )
        D = np.zeros(5)
    width, height = int(msg.width), int(msg.height)  # type: ignore[attr-defined]
    cx, cy = K[0, 2], K[1, 2]
    if width > 0 and height > 0 and not (-width <= cx <= 2 * width and -height <= cy <= 2 * height):
        # a principal point a frame away from the image is no camera: every projected
        # pixel would lie off it (cx = -1e6 replayed as a recording without a path)
        raise CatvizError(
            f"{topic}: CameraInfo principal point ({cx:g}, {cy:g}) lies far outside its "
            f"{width}x{height} image; pass --intrinsics fx,fy,cx,cy to replace it"
        )
    if width <= 0 or height <= 0:
        width = height = 0
        if notes is not None:
            notes.append(
                f"{topic}: CameraInfo gives no image size; its intrinsics are "
                "taken as the images' own"
            )
    return CameraModel(
        K=K,
        D=D,
        width=width,
        height=height,
        distortion_model=model,
        frame_id=str(msg.header.frame_id).lstrip("/"),  # type: ignore[attr-defined]
    )


def intrinsics_camera(spec: str, width: int, height: int, frame_id: str) -> CameraModel:
    """A CameraModel from the ``--intrinsics fx,fy,cx,cy`` flag (no distortion)."""
    try:
        fx, fy, cx, cy = (float(v) for v in spec.split(","))
    except ValueError:
        raise CatvizError(
            f"--intrinsics {spec!r}: expected four numbers fx,fy,cx,cy in pixels"
        ) from None
    if not (np.isfinite([fx, fy, cx, cy]).all() and fx > 0 and fy > 0):
        raise CatvizError(
            f"--intrinsics {spec!r}: fx and fy must be > 0 and all four finite (pixels)"
        )
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)
    return CameraModel(K, np.zeros(5), width, height, "plumb_bob", frame_id)


# ---------------------------------------------------------------------------- poses


@dataclass(frozen=True)
class StampedTransform:
    """T_parent_child at one time: the pose of ``child`` in ``parent``."""

    stamp_ns: int
    parent: str
    child: str
    T: np.ndarray  # 4x4
    q_norm: float = 1.0  # the recorded quaternion's length (it is normalised in T)


MIN_QUATERNION_NORM = 1e-6  # a shorter quaternion has no direction: the pose is invalid


def _checked_T(xyz: object, q: object, what: str) -> tuple[np.ndarray, float]:
    """(T, |q|) from a position/translation and an (x, y, z, w) quaternion; CatvizError
    for NaN/inf anywhere or a zero quaternion (non-unit ones are normalised).

    The rotation is :func:`catviz.geometry.transforms.quat_to_matrix`'s, written out in
    Python floats: every pose and transform of a recording passes here (thousands per
    index), and numpy on seven numbers took ten times as long (40 against 4 µs)."""
    t = (float(xyz.x), float(xyz.y), float(xyz.z))  # type: ignore[attr-defined]
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)  # type: ignore[attr-defined]
    if not all(map(math.isfinite, (*t, x, y, z, w))):
        raise CatvizError(f"{what}: NaN/inf in the position or orientation")
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if norm < MIN_QUATERNION_NORM:
        raise CatvizError(f"{what}: zero quaternion (no orientation)")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    T = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w), t[0]],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w), t[1]],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y), t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )
    return T, norm


def _pose_to_T(pose: object, what: str) -> tuple[np.ndarray, float]:
    return _checked_T(pose.position, pose.orientation, what)  # type: ignore[attr-defined]


def decode_pose(msg: object, msgtype: str, default_child: str) -> StampedTransform:
    """nav_msgs/Odometry, geometry_msgs/PoseStamped or PoseWithCovarianceStamped.

    Odometry names its child frame; the two pose types do not, so ``default_child`` (the
    configured base frame) is used for them. A pose with NaN/inf or a zero quaternion is
    a CatvizError.
    """
    parent = str(msg.header.frame_id).lstrip("/")  # type: ignore[attr-defined]
    if msgtype.endswith("Odometry"):
        child = str(msg.child_frame_id).lstrip("/") or default_child  # type: ignore[attr-defined]
        pose = msg.pose.pose  # type: ignore[attr-defined]
    elif msgtype.endswith("PoseWithCovarianceStamped"):
        child, pose = default_child, msg.pose.pose  # type: ignore[attr-defined]
    else:
        child, pose = default_child, msg.pose  # type: ignore[attr-defined]
    T, norm = _pose_to_T(pose, f"pose {parent}->{child}")
    return StampedTransform(stamp_ns(msg), parent, child, T, norm)


def decode_tf(msg: object, rejected: list[str] | None = None) -> list[StampedTransform]:
    """tf2_msgs/TFMessage (ROS 1 tf/tfMessage too) to its list of transforms.

    A transform with NaN/inf or a zero quaternion is left out and its reason appended to
    ``rejected`` (None: raised as a CatvizError); the others in the message are kept.
    """
    out = []
    for ts in msg.transforms:  # type: ignore[attr-defined]
        parent = str(ts.header.frame_id).lstrip("/")
        child = str(ts.child_frame_id).lstrip("/")
        try:
            T, norm = _checked_T(
                ts.transform.translation, ts.transform.rotation, f"transform {parent}->{child}"
            )
        except CatvizError as exc:
            if rejected is None:
                raise
            rejected.append(str(exc))
            continue
        out.append(StampedTransform(stamp_ns(ts), parent, child, T, norm))
    return out
