"""Fault injection: images whose declared size is a bomb, empty, or absent.

A JPEG or PNG header can claim 60000 x 60000 pixels in a few bytes; decoding it would
allocate ~10 GB. catviz reads the size from the header (or the Image fields) first and
skips the frame, with the reason counted, when it is empty or over ``[sync]
max_image_pixels``. Depth and ground-truth images over it are warned about on the frame.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from catviz.config import ReplayConfig, SyncConfig
from catviz.core.errors import CatvizError
from catviz.io.messages import check_image_size, declared_size, jpeg_or_png_size
from catviz.io.sync import FrameSource
from catviz.io.writer import BagWriter, claim_size
from catviz.profiles import get_profile
from tests._flatworld import START_NS, FlatWorld

S = 1_000_000_000
CAM = "camera_color_optical_frame"
BOMB = (60000, 60000)


def jpeg(w: int = 64, h: int = 48) -> bytes:
    ok, buf = cv2.imencode(".jpg", np.full((h, w, 3), 90, np.uint8))
    assert ok
    return buf.tobytes()


def write_bag(path, colour: list[bytes | np.ndarray], depth_png: list[bytes] | None = None):
    """Colour frames (JPEG bytes, or raw rgb8 arrays), 10 Hz, with odometry and
    camera info; optional compressedDepth PNG payloads with the same stamps."""
    w = FlatWorld(width=64, height=48)
    with BagWriter(path, "mcap") as bag:
        bag.write(
            "/camera/color/camera_info", START_NS, bag.camera_info(START_NS, CAM, w.K, 64, 48)
        )
        bag.write("/tf_static", START_NS, bag.tf([(START_NS, "base_link", CAM, w.T_base_cam)]))
        for t_s in np.arange(0, 2, 0.05):
            t = START_NS + int(t_s * S)
            bag.write("/odom", t, bag.odometry(t, "odom", "base_link", w.T_odom_base(t_s)))
        for i, img in enumerate(colour):
            t = START_NS + int(i * 0.1 * S)
            if isinstance(img, bytes):
                bag.write(
                    "/camera/color/image_raw/compressed", t, bag.compressed(t, CAM, img, "jpeg")
                )
            else:
                bag.write("/camera/color/image_raw", t, bag.image(t, CAM, img, "rgb8"))
            if depth_png is not None:
                bag.write(
                    "/camera/depth/image_raw/compressedDepth",
                    t,
                    bag.compressed(t, CAM, depth_png[i], "16UC1; compressedDepth png"),
                )


def frames_of(path, **sync):
    src = FrameSource(path, ReplayConfig(sync=SyncConfig(**sync)), get_profile("wheeled").mount)
    return list(src), src.stats


def test_a_jpeg_claiming_60000x60000_is_skipped_and_counted(tmp_path):
    good = jpeg()
    write_bag(tmp_path / "b.mcap", [good, claim_size(good, *BOMB), good])
    frames, stats = frames_of(tmp_path / "b.mcap")
    assert len(frames) == 2 and stats.frames_read == 3
    assert stats.skipped == {"image too large": 1}


def test_the_limit_is_configurable(tmp_path):
    write_bag(tmp_path / "b.mcap", [jpeg(), jpeg()])
    frames, stats = frames_of(tmp_path / "b.mcap", max_image_pixels=64 * 48 - 1)
    assert frames == [] and stats.skipped == {"image too large": 2}


def test_empty_raw_frames_are_skipped_not_a_crash(tmp_path):
    ok = np.full((48, 64, 3), 100, np.uint8)
    write_bag(tmp_path / "b.mcap", [ok, np.zeros((0, 0, 3), np.uint8), ok])
    frames, stats = frames_of(tmp_path / "b.mcap")
    assert len(frames) == 2 and stats.skipped == {"empty image": 1}


def test_a_depth_png_bomb_is_a_warning_on_its_frame(tmp_path):
    ok, png = cv2.imencode(".png", np.full((48, 64), 2000, np.uint16))
    assert ok
    good = png.tobytes()
    write_bag(tmp_path / "b.mcap", [jpeg(), jpeg()], [good, claim_size(good, *BOMB)])
    frames, stats = frames_of(tmp_path / "b.mcap")
    assert len(frames) == 2
    assert frames[0].has_depth and not frames[1].has_depth
    assert stats.warnings["bad depth"] == 1


def test_header_sizes_are_read_without_decoding():
    data = claim_size(jpeg(), 123, 45)
    assert jpeg_or_png_size(data) == (123, 45)
    _, png = cv2.imencode(".png", np.zeros((7, 9), np.uint8))
    assert jpeg_or_png_size(claim_size(png.tobytes(), 11, 13)) == (11, 13)


class _Msg:  # a message as rosbags deserialises it: attributes only
    def __init__(self, **kw):
        self.__dict__.update(kw)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=64), st.sampled_from(["jpeg", "png", "16UC1; compressedDepth"]))
def test_arbitrary_compressed_bytes_give_a_size_or_one_catviz_error(data, fmt):
    msg = _Msg(format=fmt, data=np.frombuffer(data, np.uint8))
    try:
        w, h = check_image_size(msg, "/t", 1_000_000)
    except CatvizError as exc:
        assert str(exc).startswith("/t: ") and "\n" not in str(exc)
    else:
        assert 0 < w * h <= 1_000_000


@settings(max_examples=200, deadline=None)
@given(st.integers(-(2**31), 2**31), st.integers(-(2**31), 2**31))
def test_raw_image_fields_are_checked_whatever_they_say(width, height):
    msg = _Msg(width=width, height=height, encoding="rgb8", data=b"")
    assert declared_size(msg, "/t") == (width, height)
    if width > 0 and height > 0 and width * height <= 10**6:
        assert check_image_size(msg, "/t", 10**6) == (width, height)
    else:
        with pytest.raises(CatvizError, match=r"^/t: (empty image|image too large)"):
            check_image_size(msg, "/t", 10**6)


def test_truncated_and_headless_jpegs_are_skipped_even_when_not_decoded(tmp_path):
    good = jpeg()
    sos = good.index(b"\xff\xda")
    headless = good[:sos] + b"\x00" * 200  # a valid header, then nothing decodable
    truncated = good[: sos + (len(good) - sos) // 2]  # its scan cut in half
    write_bag(tmp_path / "b.mcap", [good, headless, truncated, good])
    frames, stats = frames_of(tmp_path / "b.mcap")
    assert len(frames) == 2 and all(f.jpeg_bytes is not None for f in frames)
    assert stats.skipped == {"JPEG has no image data": 1, "JPEG is truncated": 1}


def test_complete_jpegs_with_undecodable_data_are_skipped_like_label_skips_them(tmp_path):
    """Size, scan and end marker in place but the Huffman tables zeroed: replay without a
    model (JPEGs passed to the viewer as they are) skips and counts the frame, exactly
    where a full decode (what label, eval and train do) fails too."""
    good = jpeg(320, 240)
    dht = good.index(b"\xff\xc4")
    broken = good[: dht + 4] + bytes(26) + good[dht + 30 :]
    assert cv2.imdecode(np.frombuffer(broken, np.uint8), cv2.IMREAD_COLOR) is None
    write_bag(tmp_path / "b.mcap", [good, broken, good])
    frames, stats = frames_of(tmp_path / "b.mcap")
    assert len(frames) == 2 and all(f.jpeg_bytes is not None for f in frames)
    assert stats.skipped == {"JPEG could not be decoded": 1}


# A child that reads a 30000 x 30000 edit.png bomb as a reviewed mask and as a stored
# mask, and prints each error (its peak RSS is measured by tests._rss).
_READ_BOMBS = """
import sys
from pathlib import Path
from catviz.core.errors import CatvizError
from catviz.labels.review import read_edited_mask
from catviz.labels.storage import read_mask
for read in (lambda p: read_edited_mask(p, 320, 240), read_mask):
    try:
        read(Path(sys.argv[1]))
    except CatvizError as exc:
        print("refused:", exc)
"""


def test_image_files_are_size_checked_from_their_header_before_decoding(tmp_path):
    """A reviewed edit.png, a stored mask: a 30000 x 30000 header is refused before one
    pixel is decoded (an edit.png once reached 1.85 GB before its size error). Peak RSS
    of a fresh process reading them: far under 1 GB (900 MP would be 0.9 GB at least)."""
    from catviz.labels.review import read_edited_mask
    from catviz.labels.storage import read_mask
    from tests._rss import peak_rss_mb

    png = cv2.imencode(".png", np.full((240, 320), 255, np.uint8))[1].tobytes()
    bomb = tmp_path / "edit.png"
    bomb.write_bytes(claim_size(png, 30000, 30000))
    peak_mb, out = peak_rss_mb(_READ_BOMBS, str(bomb))
    refused = [ln for ln in out.splitlines() if ln.startswith("refused:")]
    assert len(refused) == 2, out
    assert "edit.png: 30000x30000, expected 320x240" in refused[0]
    assert "image too large (30000x30000 in its header" in refused[1]
    assert peak_mb < 500, f"{peak_mb:.0f} MB"  # the interpreter, numpy, OpenCV, torch
    fine = tmp_path / "ok.png"
    fine.write_bytes(png)
    assert read_edited_mask(fine, 320, 240).all() and read_mask(fine).shape == (240, 320)


def test_label_goes_on_when_the_image_size_changes_mid_stream(tmp_path):
    """Optical flow needs two images of one size: the first frame at the new size is
    proposed afresh, with the reason in its record (it was a cv2 assertion)."""
    from catviz.labels.backends import make_backend
    from catviz.labels.labeler import label_recording
    from catviz.labels.storage import read_index, read_mask

    big, small = FlatWorld(width=160, height=120), FlatWorld(width=80, height=60, fx=125.0)
    with BagWriter(tmp_path / "b", "mcap") as bag:
        info = bag.camera_info(START_NS, CAM, big.K, big.width, big.height)
        bag.write("/camera/color/camera_info", START_NS, info)
        bag.write("/tf_static", START_NS, bag.tf([(START_NS, "base_link", CAM, big.T_base_cam)]))
        for t_s in np.arange(0, 12, 0.02):
            t = START_NS + int(t_s * S)
            bag.write("/odom", t, bag.odometry(t, "odom", "base_link", big.T_odom_base(t_s)))
        for i, w in enumerate([big] * 3 + [small] * 3):
            t = START_NS + int(i * 0.1 * S)
            bag.write("/camera/color/image_raw", t, bag.image(t, CAM, w.rgb(i), "rgb8"))
            mm = np.nan_to_num(w.depth() * 1000.0, nan=0.0).astype(np.uint16)
            bag.write("/camera/depth/image_raw", t, bag.image(t, CAM, mm, "16UC1"))
    summary = label_recording(tmp_path / "b", tmp_path / "lab", make_backend("classic"))
    records = sorted(read_index(tmp_path / "lab").values(), key=lambda r: r.stamp_ns)
    assert summary.frames == 6 and len(records) == 6
    assert [(r.width, r.height) for r in records] == [(160, 120)] * 3 + [(80, 60)] * 3
    assert read_mask(tmp_path / "lab" / records[2].mask).any()  # there was a mask to carry
    assert (
        records[3].reason is not None and "image size changed (160x120 before)" in records[3].reason
    )


def test_a_topic_flag_naming_a_topic_of_another_type_is_one_line(tmp_path):
    from catviz.io.bag import open_bag
    from catviz.io.discovery import discover_streams

    write_bag(tmp_path / "b.mcap", [jpeg()] * 2)
    for flag, field in (("--rgb-topic", "rgb"), ("--depth-topic", "depth")):
        config = ReplayConfig()
        setattr(config.topics, field, "/odom")
        with open_bag(tmp_path / "b.mcap") as reader, pytest.raises(CatvizError) as err:
            discover_streams(reader, tmp_path / "b.mcap", config)
        assert f"{flag} '/odom' carries nav_msgs/msg/Odometry, not sensor_msgs" in str(err.value)
    config = ReplayConfig()
    config.topics.pose = "/camera/color/image_raw/compressed"
    with open_bag(tmp_path / "b.mcap") as reader, pytest.raises(CatvizError, match="--pose-topic"):
        discover_streams(reader, tmp_path / "b.mcap", config)


def test_a_bare_mcap_is_a_recording_and_a_stray_file_is_one_line(tmp_path):
    from catviz.io.recordings import find_recordings

    write_bag(tmp_path / "b.mcap", [jpeg()] * 2)
    assert find_recordings(tmp_path / "b.mcap") == [tmp_path / "b.mcap"]
    assert find_recordings(tmp_path) == [tmp_path / "b.mcap"]
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(CatvizError, match=r"notes\.txt: not a recording"):
        find_recordings(tmp_path / "notes.txt")
