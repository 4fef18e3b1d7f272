"""TF chaining and interpolation against values computed by hand."""

from __future__ import annotations

import numpy as np
import pytest

from catviz.geometry.transforms import make_T, rpy_to_matrix
from catviz.io.messages import StampedTransform
from catviz.io.tf import TfBuffer, TfMiss

S = 1_000_000_000


def rz(deg: float) -> np.ndarray:
    return rpy_to_matrix(0.0, 0.0, np.radians(deg))


@pytest.fixture
def buf() -> TfBuffer:
    """map→odom static offset, odom→base_link moving, base_link→camera static."""
    b = TfBuffer(max_gap_s=0.5)
    b.add(StampedTransform(0, "map", "odom", make_T(rz(90), np.array([10.0, 0, 0]))), static=True)
    b.add(StampedTransform(1 * S, "odom", "base_link", make_T(rz(0), np.array([0.0, 0, 0]))))
    b.add(StampedTransform(2 * S // 1, "odom", "base_link", make_T(rz(0), np.array([0.0, 0, 0]))))
    b.add(StampedTransform(2 * S, "odom", "base_link", make_T(rz(90), np.array([2.0, 0, 0]))))
    b.add(
        StampedTransform(0, "base_link", "camera", make_T(np.eye(3), np.array([0.5, 0, 1.0]))),
        static=True,
    )
    return b


def test_chain_composes_edges_in_order():
    b = TfBuffer()
    b.add(StampedTransform(0, "map", "odom", make_T(rz(90), np.array([10.0, 0, 0]))), static=True)
    b.add(
        StampedTransform(0, "odom", "base_link", make_T(np.eye(3), np.array([1.0, 0, 0]))),
        static=True,
    )
    b.add(
        StampedTransform(0, "base_link", "camera", make_T(np.eye(3), np.array([0.5, 0, 1.0]))),
        static=True,
    )
    T = b.lookup("map", "camera", 5 * S)
    # camera at base (1.5, 0, 1) in odom; odom rotated 90° about z and shifted by 10 in x:
    # (x, y) → (-y, x) + (10, 0) → (10, 1.5)
    np.testing.assert_allclose(T[:3, 3], [10.0, 1.5, 1.0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], rz(90), atol=1e-12)
    # inverse direction is the inverse transform
    np.testing.assert_allclose(b.lookup("camera", "map", 5 * S) @ T, np.eye(4), atol=1e-12)
    # siblings through the common ancestor
    np.testing.assert_allclose(b.lookup("base_link", "camera", 0)[:3, 3], [0.5, 0, 1.0])


def test_interpolation_linear_translation_and_slerp(buf):
    # Two samples 1 s apart would be a gap > 0.5 s: use a tolerant buffer for this check.
    b = TfBuffer(max_gap_s=2.0)
    b.add(StampedTransform(1 * S, "odom", "base_link", make_T(rz(0), np.zeros(3))))
    b.add(StampedTransform(2 * S, "odom", "base_link", make_T(rz(90), np.array([2.0, 4.0, 0]))))
    T = b.lookup("odom", "base_link", int(1.25 * S))
    np.testing.assert_allclose(T[:3, 3], [0.5, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], rz(22.5), atol=1e-9)  # slerp: a quarter of 90°
    # exactly at a sample
    np.testing.assert_allclose(b.lookup("odom", "base_link", 2 * S)[:3, :3], rz(90), atol=1e-12)


def test_slerp_takes_the_short_way():
    b = TfBuffer(max_gap_s=2.0)
    b.add(StampedTransform(0, "odom", "base", make_T(rz(170), np.zeros(3))))
    b.add(StampedTransform(S, "odom", "base", make_T(rz(-170), np.zeros(3))))
    np.testing.assert_allclose(b.lookup("odom", "base", S // 2)[:3, :3], rz(180), atol=1e-9)


def test_outside_range_is_a_miss_not_an_extrapolation(buf):
    with pytest.raises(TfMiss, match=r"no data at t=3\.000 s"):
        buf.lookup("map", "camera", 3 * S)
    with pytest.raises(TfMiss, match="no data"):
        buf.lookup("odom", "base_link", S - 1)


def test_gap_longer_than_max_gap_is_a_miss():
    b = TfBuffer(max_gap_s=0.5)
    b.add(StampedTransform(0, "odom", "base", np.eye(4)))
    b.add(StampedTransform(S, "odom", "base", np.eye(4)))
    with pytest.raises(TfMiss, match=r"gap of 1\.00 s"):
        b.lookup("odom", "base", S // 2)


def test_unknown_or_unconnected_frames_name_the_problem(buf):
    with pytest.raises(TfMiss, match="unknown frame 'lidar'"):
        buf.lookup("map", "lidar", S)
    buf.add(StampedTransform(0, "world", "other", np.eye(4)), static=True)
    with pytest.raises(TfMiss, match="not connected"):
        buf.lookup("map", "other", S)


def test_lookup_many_flags_each_time(buf):
    res = buf.lookup_many("odom", "base_link", np.array([S, 2 * S, 3 * S]))
    assert res.ok.tolist() == [True, True, False]
    assert "no data" in res.reason


def test_static_chain_is_cached_until_tf_static_changes():
    b = TfBuffer()
    b.add(StampedTransform(0, "base", "cam", make_T(np.eye(3), np.array([1.0, 0, 0]))), static=True)
    assert b.lookup("base", "cam", 5 * S)[0, 3] == 1.0
    assert b.lookup("base", "cam", 9 * S)[0, 3] == 1.0  # served from the cache
    b.add(StampedTransform(0, "base", "cam", make_T(np.eye(3), np.array([2.0, 0, 0]))), static=True)
    assert b.lookup("base", "cam", 5 * S)[0, 3] == 2.0  # a re-published /tf_static wins


def test_duplicate_stamps_keep_the_later_sample_instead_of_a_zig_zag():
    """Two samples with one stamp and two poses: interpolating between them zig-zagged
    the path (fault pass, issue #26); the later one is kept, with a note."""
    import numpy as np

    from catviz.geometry.transforms import make_T
    from catviz.io.messages import StampedTransform
    from catviz.io.tf import TfBuffer

    buf = TfBuffer()
    for t_ns, x in ((0, 0.0), (100_000_000, 5.0), (100_000_000, 1.0), (200_000_000, 2.0)):
        buf.add(StampedTransform(t_ns, "odom", "base_link", make_T(np.eye(3), np.array([x, 0, 0]))))
    buf.freeze()
    assert list(buf.samples("base_link")) == [0, 100_000_000, 200_000_000]
    xs = [buf.lookup("odom", "base_link", t)[0, 3] for t in (50_000_000, 100_000_000, 150_000_000)]
    assert np.allclose(xs, [0.5, 1.0, 1.5])  # a straight line, not out to 5 and back
    assert any("1 samples share a stamp" in note for note in buf.conflicts)
