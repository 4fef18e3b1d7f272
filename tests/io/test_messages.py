"""Decoding of every supported message type, on bags written with rosbags in all formats."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from catviz.core.errors import CatvizError
from catviz.geometry.transforms import make_T, rpy_to_matrix
from catviz.io.bag import iter_messages, open_bag
from catviz.io.messages import (
    decode_camera_info,
    decode_depth,
    decode_pose,
    decode_rgb,
    decode_tf,
)
from catviz.io.writer import BagWriter

STORAGES = ["ros1", "sqlite3", "mcap"]
H, W = 6, 7
T0 = 1_000_000_000


def _rgb() -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, (H, W, 3), dtype=np.uint8)


def _bag_name(storage: str) -> str:
    return "test.bag" if storage == "ros1" else "test_bag"


def _read_all(path: Path) -> dict[str, object]:
    with open_bag(path) as reader:
        return {
            c.topic: (c.msgtype, m) for c, _t, m in iter_messages(reader, reader.connections, path)
        }


@pytest.fixture(scope="module", params=STORAGES)
def image_bag(request, tmp_path_factory) -> tuple[Path, dict[str, np.ndarray]]:
    """One bag per storage format with an image topic per encoding/variant."""
    rgb = _rgb()
    rgba = np.dstack([rgb, np.full((H, W), 200, np.uint8)])
    gray = rgb[:, :, 0].copy()
    mm = np.arange(H * W, dtype=np.uint16).reshape(H, W) * 97 + 300
    mm[0, 0] = 0  # invalid
    metres = (mm / 1000.0).astype(np.float32)
    metres[0, 0] = np.nan
    f32 = metres.copy()
    f32[0, 1], f32[0, 2] = np.inf, 0.0
    f32_expected = metres.copy()
    f32_expected[0, 1:3] = np.nan
    expected = {}
    path = tmp_path_factory.mktemp(request.param) / _bag_name(request.param)
    with BagWriter(path, request.param) as bag:

        def put(name: str, arr: np.ndarray, enc: str, exp: np.ndarray, **kw) -> None:
            bag.write(f"/img/{name}", T0, bag.image(T0, "cam", arr, enc, **kw))
            expected[f"/img/{name}"] = exp

        put("rgb8", rgb, "rgb8", rgb)
        put("bgr8", rgb[:, :, ::-1], "bgr8", rgb)
        put("rgba8", rgba, "rgba8", rgb)
        put("bgra8", np.dstack([rgb[:, :, ::-1], rgba[:, :, 3]]), "bgra8", rgb)
        put("mono8", gray, "mono8", np.dstack([gray] * 3))
        put("mono16", gray.astype(np.uint16) << 8, "mono16", np.dstack([gray] * 3))
        put("rgb8_padded", rgb, "rgb8", rgb, pad_bytes=5)
        put("depth16", mm, "16UC1", metres)
        put("depth16_padded_bigendian", mm, "16UC1", metres, pad_bytes=3, bigendian=True)
        put("depth32", f32, "32FC1", f32_expected)
        put("depth32_bigendian", f32, "32FC1", f32_expected, bigendian=True)
        put("unknown", rgb, "yuv422", rgb)
        # JPEG is lossy: a smooth image with distinct channels (a swap would show).
        smooth = np.zeros((H, W, 3), np.uint8)
        smooth[..., 0], smooth[..., 1] = 200, 100
        smooth[..., 2] = np.linspace(20, 60, W, dtype=np.uint8)
        _, jpg = cv2.imencode(".jpg", smooth[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 100])
        bag.write(
            "/cmp/jpeg", T0, bag.compressed(T0, "cam", jpg.tobytes(), "rgb8; jpeg compressed bgr8")
        )
        expected["/cmp/jpeg"] = smooth
        _, png = cv2.imencode(".png", rgb[:, :, ::-1])
        bag.write("/cmp/png", T0, bag.compressed(T0, "cam", png.tobytes(), "png"))
        expected["/cmp/png"] = rgb
        # compressedDepth 16UC1 with the 12-byte ConfigHeader, and without (old publishers).
        _, dpng = cv2.imencode(".png", mm)
        header = np.array([(0, 0.0, 0.0)], dtype="<i4,<f4,<f4").tobytes()
        bag.write(
            "/cmp/depth16",
            T0,
            bag.compressed(T0, "cam", header + dpng.tobytes(), "16UC1; compressedDepth png"),
        )
        expected["/cmp/depth16"] = metres
        bag.write(
            "/cmp/depth16_noheader",
            T0,
            bag.compressed(T0, "cam", dpng.tobytes(), "16UC1; compressedDepth"),
        )
        expected["/cmp/depth16_noheader"] = metres
        # compressedDepth 32FC1: quantised inverse depth v = A / d + B (0 = invalid), with
        # image_transport's defaults: depth_quantization 100, depth_max 10 m.
        quant_a = 100.0 * (100.0 + 1.0) / 2.0
        quant_b = 1.0 - quant_a / 10.0
        valid = np.isfinite(metres)
        v = np.zeros((H, W), np.uint16)
        v[valid] = np.round(quant_a / metres[valid] + quant_b).astype(np.uint16)
        _, qpng = cv2.imencode(".png", v)
        qheader = np.array([(0, quant_a, quant_b)], dtype="<i4,<f4,<f4").tobytes()
        bag.write(
            "/cmp/depth32",
            T0,
            bag.compressed(T0, "cam", qheader + qpng.tobytes(), "32FC1; compressedDepth png"),
        )
        expected["/cmp/depth32"] = metres
    return path, expected


COLOR_TOPICS = [
    "/img/rgb8",
    "/img/bgr8",
    "/img/rgba8",
    "/img/bgra8",
    "/img/mono8",
    "/img/mono16",
    "/img/rgb8_padded",
    "/cmp/png",
]
DEPTH_TOPICS = [
    "/img/depth16",
    "/img/depth16_padded_bigendian",
    "/img/depth32",
    "/img/depth32_bigendian",
    "/cmp/depth16",
    "/cmp/depth16_noheader",
]


def test_colour_encodings_decode_exactly(image_bag):
    path, expected = image_bag
    msgs = _read_all(path)
    for topic in COLOR_TOPICS:
        got = decode_rgb(msgs[topic][1], topic)
        assert got.shape == (H, W, 3) and got.dtype == np.uint8, topic
        np.testing.assert_array_equal(got, expected[topic], err_msg=topic)


def test_jpeg_decodes_close_to_source(image_bag):
    path, expected = image_bag
    got = decode_rgb(_read_all(path)["/cmp/jpeg"][1], "/cmp/jpeg")
    assert got.shape == (H, W, 3)
    assert np.abs(got.astype(int) - expected["/cmp/jpeg"]).max() <= 6


def test_depth_encodings_give_metres_with_nan_invalid(image_bag):
    path, expected = image_bag
    msgs = _read_all(path)
    for topic in DEPTH_TOPICS:
        got = decode_depth(msgs[topic][1], topic)
        assert got.dtype == np.float32, topic
        np.testing.assert_allclose(got, expected[topic], rtol=0, atol=1e-6, err_msg=topic)
    # 32FC1 inf and 0 are invalid too
    d32 = decode_depth(msgs["/img/depth32"][1], "/img/depth32")
    assert np.isnan(d32[0, :3]).all()


def quant_a_default() -> float:
    return 100.0 * (100.0 + 1.0) / 2.0


def test_compressed_depth_32fc1_dequantises(image_bag):
    path, expected = image_bag
    got = decode_depth(_read_all(path)["/cmp/depth32"][1], "/cmp/depth32")
    exp = expected["/cmp/depth32"]
    assert np.isnan(got[0, 0])
    valid = np.isfinite(exp)
    # inverse-depth quantisation: error grows with d^2 / A
    tol = (exp[valid] ** 2).max() / quant_a_default() + 1e-4
    np.testing.assert_allclose(got[valid], exp[valid], atol=tol)


def test_unknown_encoding_is_a_clear_error(image_bag):
    path, _ = image_bag
    with pytest.raises(CatvizError, match="unsupported image encoding 'yuv422'"):
        decode_rgb(_read_all(path)["/img/unknown"][1], "/img/unknown")


@pytest.mark.parametrize("storage", STORAGES)
def test_camera_info_and_poses(tmp_path, storage):
    K = np.array([[500.0, 0, 320.5], [0, 510.0, 240.5], [0, 0, 1]])
    D = np.array([-0.1, 0.01, 0.001, -0.002, 0.0])
    T = make_T(rpy_to_matrix(0.1, -0.2, 0.3), np.array([1.0, 2.0, 3.0]))
    path = tmp_path / _bag_name(storage)
    with BagWriter(path, storage) as bag:
        bag.write("/info", T0, bag.camera_info(T0, "cam_optical", K, 640, 480, D))
        bag.write("/odom", T0, bag.odometry(T0, "odom", "base", T))
        bag.write("/pose", T0, bag.pose_stamped(T0, "map", T))
        bag.write("/posecov", T0, bag.pose_with_covariance(T0, "map", T))
        bag.write("/tf", T0, bag.tf([(T0, "map", "odom", T), (T0 + 5, "odom", "base", T)]))
    msgs = _read_all(path)
    cam = decode_camera_info(msgs["/info"][1], "/info")
    np.testing.assert_allclose(cam.K, K)
    np.testing.assert_allclose(cam.D, D)
    assert (cam.width, cam.height, cam.distortion_model, cam.frame_id) == (
        640,
        480,
        "plumb_bob",
        "cam_optical",
    )
    odom = decode_pose(msgs["/odom"][1], msgs["/odom"][0], "base_link")
    assert (odom.parent, odom.child, odom.stamp_ns) == ("odom", "base", T0)
    np.testing.assert_allclose(odom.T, T, atol=1e-12)
    for topic in ("/pose", "/posecov"):
        st = decode_pose(msgs[topic][1], msgs[topic][0], "base_link")
        assert (st.parent, st.child) == ("map", "base_link")
        np.testing.assert_allclose(st.T, T, atol=1e-12)
    tfs = decode_tf(msgs["/tf"][1])
    assert [(s.parent, s.child, s.stamp_ns) for s in tfs] == [
        ("map", "odom", T0),
        ("odom", "base", T0 + 5),
    ]
    np.testing.assert_allclose(tfs[1].T, T, atol=1e-12)


def test_bare_mcap_file_opens(tmp_path):
    folder = tmp_path / "bagdir"
    with BagWriter(folder, "mcap") as bag:
        bag.write("/img", T0, bag.image(T0, "cam", _rgb(), "rgb8"))
    (mcap,) = folder.glob("*.mcap")
    bare = tmp_path / "bare.mcap"
    bare.write_bytes(mcap.read_bytes())
    msgs = _read_all(bare)
    np.testing.assert_array_equal(decode_rgb(msgs["/img"][1], "/img"), _rgb())


def test_ros2_bag_without_message_definitions_reads_with_the_humble_types(tmp_path):
    # A bag from before ROS 2 stored definitions: the same sqlite3 bag, its table emptied.
    import sqlite3

    K = np.array([[500.0, 0, 320.5], [0, 510.0, 240.5], [0, 0, 1]])
    path = tmp_path / "old"
    with BagWriter(path, "sqlite3") as bag:
        bag.write("/info", T0, bag.camera_info(T0, "cam", K, 640, 480, np.zeros(5)))
        bag.write("/img", T0, bag.image(T0, "cam", _rgb(), "rgb8"))
    with open_bag(path) as reader:  # its own definitions: no default types built
        assert reader.default_typestore is None
    (db,) = path.glob("*.db3")
    with sqlite3.connect(db) as conn:
        conn.execute("DELETE FROM message_definitions")
    conn.close()
    with open_bag(path) as reader:
        assert reader.default_typestore is not None
    msgs = _read_all(path)
    np.testing.assert_allclose(decode_camera_info(msgs["/info"][1], "/info").K, K)
    np.testing.assert_array_equal(decode_rgb(msgs["/img"][1], "/img"), _rgb())


def test_poses_decode_to_the_rotation_quat_to_matrix_gives():
    """The pose decoder writes the quaternion's rotation out in Python floats (speed):
    it must be the shared quat_to_matrix's, non-unit quaternions included."""
    from types import SimpleNamespace as Msg

    from catviz.geometry.transforms import quat_to_matrix
    from catviz.io.messages import _checked_T

    rng = np.random.default_rng(0)
    for xyz, q in zip(rng.normal(size=(200, 3)), 3 * rng.normal(size=(200, 4)), strict=True):
        T, norm = _checked_T(
            Msg(x=xyz[0], y=xyz[1], z=xyz[2]), Msg(x=q[0], y=q[1], z=q[2], w=q[3]), "p"
        )
        np.testing.assert_allclose(T, make_T(quat_to_matrix(q), xyz), atol=1e-15)
        assert norm == pytest.approx(np.linalg.norm(q))
