"""NaviTrace loader: the hub schema as Parquet, JSONL and JSON; trace masks; clear errors."""

from __future__ import annotations

import base64
import json
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from catviz.core.errors import CatvizError
from catviz.eval.navitrace import (
    EMBODIMENT_PROFILES,
    embodiment_profile,
    find_index_files,
    load_navitrace,
    load_navitrace_report,
    trace_mask,
)

W, H = 40, 30  # every test image is 40 px wide, 30 px high
RGB_A = (200, 30, 10)  # the embedded PNG's colour, as RGB
RGB_B = (10, 120, 240)  # the JPEG file's colour, as RGB


def _image(rgb: tuple[int, int, int]) -> np.ndarray:
    """A (H, W, 3) BGR image (what cv2 writes) whose RGB colour is ``rgb``."""
    return np.full((H, W, 3), rgb[::-1], dtype=np.uint8)


def _png_bytes(rgb: tuple[int, int, int]) -> bytes:
    ok, buf = cv2.imencode(".png", _image(rgb))
    assert ok
    return buf.tobytes()


def _no_gt() -> dict:
    return {"Bicycle": None, "Human": None, "Legged Robot": None, "Wheeled Robot": None}


def _rows(root: Path) -> list[dict]:
    """Three samples in the NaviTrace hub schema; writes the JPEG file the second one names."""
    (root / "images").mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(root / "images" / "b.jpg"), _image(RGB_B))
    return [
        {
            "sample_id": "s1",
            "task": "Go to the door.",
            "embodiments": ["Legged Robot", "Wheeled Robot"],
            "image": {"bytes": _png_bytes(RGB_A), "path": "IMG_0001.png"},
            "segmentation_mask": [[0] * W for _ in range(H)],
            "ground_truth": {
                **_no_gt(),
                "Legged Robot": [[[1.0, 2.0], [10.0, 20.0], [30.5, 25.0]], [[5.0, 5.0]]],
                "Wheeled Robot": [[[3.5, 4.25], [30.0, 25.0]]],
            },
            "category": ["stairs"],
        },
        {
            "sample_id": "s2",
            "task": "Cross the street.",
            "embodiments": ["Human", "Bicycle"],
            "image": {"bytes": None, "path": "images/b.jpg"},
            "segmentation_mask": [[1] * W for _ in range(H)],
            "ground_truth": {
                **_no_gt(),
                "Human": [[[20.0, 29.0], [20.0, 3.0]]],
                "Bicycle": [[[21.0, 29.0], [35.0, 2.0]]],
            },
            "category": ["traffic"],
        },
        {  # normalised: every value in [0, 1]; scaled by the decoded image's 40 x 30
            "sample_id": "s3",
            "task": "Follow the path.",
            "embodiments": ["Legged Robot"],
            "image": {"bytes": _png_bytes(RGB_A), "path": None},
            "segmentation_mask": [[2] * W for _ in range(H)],
            "ground_truth": {**_no_gt(), "Legged Robot": [[[0.5, 1.0], [0.25, 0.5], [0.0, 0.1]]]},
            "category": [],
        },
    ]


def _write_parquet(path: Path, rows: list[dict]) -> None:
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    traces = pa.list_(pa.list_(pa.list_(pa.float64())))
    schema = pa.schema(  # the hub card's dataset_info, column for column
        [
            ("sample_id", pa.string()),
            ("task", pa.string()),
            ("embodiments", pa.list_(pa.string())),
            ("image", pa.struct([("bytes", pa.binary()), ("path", pa.string())])),
            ("segmentation_mask", pa.list_(pa.list_(pa.int64()))),
            (
                "ground_truth",
                pa.struct(
                    [(k, traces) for k in ("Bicycle", "Human", "Legged Robot", "Wheeled Robot")]
                ),
            ),
            ("category", pa.list_(pa.string())),
        ]
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows, schema=schema), path)


def _jsonable(row: dict) -> dict:
    row = dict(row)
    if isinstance(row.get("image"), dict) and row["image"]["bytes"] is not None:
        row["image"] = {**row["image"], "bytes": base64.b64encode(row["image"]["bytes"]).decode()}
    return row


def _write_jsonl(path: Path, rows: list[dict]) -> None:
    path.write_text("".join(json.dumps(_jsonable(r)) + "\n" for r in rows))


def _write_json(path: Path, rows: list[dict]) -> None:
    path.write_text(json.dumps([_jsonable(r) for r in rows]))


WRITERS = {
    "parquet": lambda root, rows: _write_parquet(
        root / "data" / "validation-00000-of-00001.parquet", rows
    ),
    "jsonl": lambda root, rows: _write_jsonl(root / "index.jsonl", rows),
    "json": lambda root, rows: _write_json(root / "index.json", rows),
}


@pytest.mark.parametrize("fmt", sorted(WRITERS))
def test_hub_schema_loads_from_every_index_format(tmp_path, fmt):
    WRITERS[fmt](tmp_path, _rows(tmp_path))
    samples = load_navitrace(tmp_path)
    assert [s.sample_id for s in samples] == ["s1", "s2", "s3"]
    s1, s2, s3 = samples

    assert s1.embodiments == ("legged", "wheeled")
    assert s2.embodiments == ("human", "bicycle")
    assert set(s1.traces) == {"legged", "wheeled"}
    legged = s1.traces["legged"]
    assert len(legged) == 2
    for line in (*legged, *s1.traces["wheeled"]):
        assert line.dtype == np.float64 and line.ndim == 2 and line.shape[1] == 2
    np.testing.assert_array_equal(legged[0], [[1, 2], [10, 20], [30.5, 25]])
    np.testing.assert_array_equal(legged[1], [[5, 5]])
    np.testing.assert_array_equal(s1.traces["wheeled"][0], [[3.5, 4.25], [30, 25]])
    np.testing.assert_array_equal(s2.traces["bicycle"][0], [[21, 29], [35, 2]])
    # normalised -> pixels: x * 40, y * 30
    np.testing.assert_allclose(s3.traces["legged"][0], [[20, 30], [10, 15], [0, 3]])
    with pytest.raises(ValueError):  # read-only, like the frozen sample holding it
        legged[0][0, 0] = 99.0

    # embedded bytes: no path, decoded as RGB; the stale hub path is not used
    assert s1.image_path is None and s1.image_bytes is not None
    image = s1.load_image()
    assert image.shape == (H, W, 3) and image.dtype == np.uint8
    assert tuple(image[0, 0]) == RGB_A  # lossless PNG, channel order RGB
    # a path relative to root
    assert s2.image_path == tmp_path / "images" / "b.jpg" and s2.image_bytes is None
    jpeg = s2.load_image()
    assert jpeg.shape == (H, W, 3)
    assert np.abs(jpeg[H // 2, W // 2].astype(int) - RGB_B).max() <= 3  # JPEG is lossy


def test_catviz_schema_with_aliases_explicit_size_and_coordinates(tmp_path):
    assert cv2.imwrite(str(tmp_path / "a.png"), _image(RGB_A))
    rows = [
        {  # no 'embodiments': every embodiment with traces, in order
            "id": "c1",
            "image_path": "a.png",
            "traces": {"Legged": [[[0.5, 0.5], [1.0, 0.0]]], "ATV": [[[0, 1], [1, 0]]]},
            "coordinates": "pixels",
        },
        {  # explicit size: scaled by it, not by the 40 x 30 file
            "id": "c2",
            "image_path": str(tmp_path / "a.png"),
            "traces": {"wheeled robot": [[[0.5, 0.25]]]},
            "coordinates": "normalized",
            "image_width": 1000,
            "image_height": 500,
        },
    ]
    (tmp_path / "index.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n\n")
    c1, c2 = load_navitrace(tmp_path)
    assert c1.embodiments == ("legged", "atv")
    # 'coordinates': 'pixels' although every value lies in [0, 1]
    np.testing.assert_array_equal(c1.traces["legged"][0], [[0.5, 0.5], [1.0, 0.0]])
    np.testing.assert_array_equal(c1.traces["atv"][0], [[0, 1], [1, 0]])
    assert c2.embodiments == ("wheeled",)
    np.testing.assert_array_equal(c2.traces["wheeled"][0], [[500, 125]])
    assert c2.image_path == tmp_path / "a.png"


def test_embodiment_names_map_case_insensitively():
    assert EMBODIMENT_PROFILES["legged robot"] == "legged"
    assert EMBODIMENT_PROFILES["wheeled robot"] == "wheeled"
    assert embodiment_profile("Legged Robot") == "legged"
    assert embodiment_profile("WHEELED  robot") == "wheeled"
    assert embodiment_profile("wheeled_robot") == "wheeled"
    assert embodiment_profile("Human") == "human"  # no catviz profile: kept, lower case
    assert embodiment_profile("Bicycle") == "bicycle"


def test_index_search_order_and_split(tmp_path):
    rows = _rows(tmp_path)
    _write_parquet(tmp_path / "data" / "validation-00000-of-00001.parquet", rows[:2])
    test_rows = [{**r, "sample_id": "t" + r["sample_id"], "ground_truth": _no_gt()} for r in rows]
    _write_parquet(tmp_path / "data" / "test-00000-of-00001.parquet", test_rows)
    (tmp_path / "data" / "notes.json").write_text("[]")  # a lower-priority format: ignored

    assert [p.name for p in find_index_files(tmp_path)] == [
        "test-00000-of-00001.parquet",
        "validation-00000-of-00001.parquet",
    ]
    assert [s.sample_id for s in load_navitrace(tmp_path, split="validation")] == ["s1", "s2"]
    # both splits: the test split's hidden ground truth is reported, not loaded
    samples, skipped = load_navitrace_report(tmp_path)
    assert [s.sample_id for s in samples] == ["s1", "s2"]
    assert len(skipped) == 3
    assert all("test split hides them" in r and "test-00000-of-00001.parquet" in r for r in skipped)
    with pytest.warns(UserWarning, match="3 of 5 NaviTrace samples"):
        load_navitrace(tmp_path)
    with pytest.raises(CatvizError, match=r"all 3 were skipped.*hides them"):
        load_navitrace(tmp_path, split="test")
    with pytest.raises(CatvizError, match=r"split 'train'.*test-00000-of-00001.parquet"):
        load_navitrace(tmp_path, split="train")

    # an index in root wins over data/; in root, Parquet wins over JSON
    _write_json(tmp_path / "index.json", rows[2:])
    assert [s.sample_id for s in load_navitrace(tmp_path)] == ["s3"]
    _write_parquet(tmp_path / "index.parquet", rows[1:2])
    assert [s.sample_id for s in load_navitrace(tmp_path)] == ["s2"]


def test_bad_samples_are_skipped_with_reasons(tmp_path):
    good = _rows(tmp_path)[0]
    bad = [
        {**good, "sample_id": "noimg", "image": {"bytes": None, "path": None}},
        {**good, "sample_id": "gone", "image": "images/missing.png"},
        {**good, "sample_id": "flat", "ground_truth": {"Legged Robot": [[1.0, 2.0]]}},
        {**good, "sample_id": "xyz", "ground_truth": {"Legged Robot": [[[1, 2, 3]]]}},
        {**good, "sample_id": "ragged", "ground_truth": {"Legged Robot": [[[1, 2], [3]]]}},
        {**good, "sample_id": "nan", "ground_truth": {"Legged Robot": [[[1, 2], [None, 3]]]}},
        {**good, "sample_id": "unlisted"},  # lists Wheeled Robot ...
        {**good, "sample_id": "s1"},  # a second s1
        {**good, "sample_id": None},
    ]
    bad[6]["ground_truth"] = {"Legged Robot": [[[1, 2]]]}  # ... but has no trace for it
    path = tmp_path / "index.jsonl"
    _write_jsonl(path, [good, *bad])
    with path.open("a") as f:
        f.write("{not json\n")
    samples, skipped = load_navitrace_report(tmp_path)
    assert [s.sample_id for s in samples] == ["s1"]
    assert len(skipped) == len(bad) + 1
    expected = [
        r"row 2, sample 'noimg': no image",
        r"row 3, sample 'gone': image .*images/missing.png not found; fix the path",
        r"row 4, sample 'flat': trace 0 of 'Legged Robot' has shape \(2,\), expected \(N, 2\)",
        r"row 5, sample 'xyz': trace 0 of 'Legged Robot' has shape \(1, 3\)",
        r"row 6, sample 'ragged': trace 0 of 'Legged Robot' has shape ragged",
        r"row 7, sample 'nan': trace 0 of 'Legged Robot' holds NaN",
        r"row 8, sample 'unlisted': embodiment 'Wheeled Robot' is listed but has no traces",
        r"row 9: sample_id 's1' appears twice",
        r"row 10: no 'sample_id'",
        r"line 11: not valid JSON",
    ]
    for reason, pattern in zip(skipped, expected, strict=True):
        assert str(path) in reason and "\n" not in reason
        assert re.search(pattern, reason), (pattern, reason)

    _write_jsonl(path, bad[:3])
    with pytest.raises(CatvizError, match=r"all 3 were skipped; first: .*'noimg': no image"):
        load_navitrace(tmp_path)


def test_bad_images_fail_when_loaded(tmp_path):
    row = {**_rows(tmp_path)[0], "image": {"bytes": b"not an image", "path": None}}
    (tmp_path / "broken.jpg").write_bytes(b"\xff\xd8 truncated")
    row2 = {**row, "sample_id": "s2", "image": "broken.jpg"}
    _write_jsonl(tmp_path / "index.jsonl", [row, row2])
    s1, s2 = load_navitrace(tmp_path)  # pixel traces: images are not decoded at load
    with pytest.raises(CatvizError, match=r"sample 's1': the embedded image: not a PNG or JPEG"):
        s1.load_image()
    with pytest.raises(CatvizError, match=r"broken.jpg: not a PNG or JPEG"):
        s2.load_image()
    (tmp_path / "broken.jpg").unlink()
    with pytest.raises(CatvizError, match=r"broken.jpg not found"):
        s2.load_image()
    # normalised traces need the size, so an undecodable image is caught at load
    row3 = {**row, "sample_id": "s3", "ground_truth": {"Legged Robot": [[[0.5, 0.5]]]}}
    row3["embodiments"] = ["Legged Robot"]
    _write_jsonl(tmp_path / "index.jsonl", [row3])
    with pytest.raises(CatvizError, match=r"sample 's3': image is not a PNG or JPEG"):
        load_navitrace(tmp_path)


_LOAD_BOMB = """
import sys
from catviz.core.errors import CatvizError
from catviz.eval.navitrace import load_navitrace
try:
    load_navitrace(sys.argv[1])[0].load_image()
except CatvizError as exc:
    print("refused:", exc)
"""


def test_a_size_bomb_and_a_mis_sized_image_are_refused_from_the_header(tmp_path):
    import cv2

    from catviz.io.writer import claim_size
    from tests._rss import peak_rss_mb

    png = cv2.imencode(".png", np.zeros((50, 100, 3), np.uint8))[1].tobytes()
    (tmp_path / "bomb.png").write_bytes(claim_size(png, 20000, 20000))  # 1.2 GB decoded
    row = {**_rows(tmp_path)[0], "sample_id": "bomb", "image": "bomb.png"}
    (tmp_path / "ok.png").write_bytes(png)
    wrong = {**row, "sample_id": "wrong", "image": "ok.png", "image_width": 640}
    wrong["image_height"] = 480
    _write_jsonl(tmp_path / "index.jsonl", [row, wrong])
    bomb, mis = load_navitrace(tmp_path)
    with pytest.raises(CatvizError, match=r"bomb.png: image too large \(20000x20000 in its"):
        bomb.load_image()
    # in a fresh process (whose peak is its own): far under the 1.2 GB a decode would take
    peak_mb, out = peak_rss_mb(_LOAD_BOMB, str(tmp_path))
    assert "refused: " in out and "20000x20000" in out, out
    assert peak_mb < 500, f"{peak_mb:.0f} MB"
    with pytest.raises(CatvizError, match=r"'wrong': the image is 100x50, the index says 640x480"):
        mis.load_image()


def test_missing_and_unreadable_indexes(tmp_path):
    with pytest.raises(CatvizError, match=r"folder .*nowhere does not exist"):
        load_navitrace(tmp_path / "nowhere")
    with pytest.raises(
        CatvizError, match=r"no NaviTrace index in .*\*\.parquet, \*\.jsonl, \*\.json"
    ):
        load_navitrace(tmp_path)
    (tmp_path / "index.json").write_text("{broken")
    with pytest.raises(
        CatvizError, match=r"cannot read NaviTrace index .*index.json: not valid JSON"
    ):
        load_navitrace(tmp_path)
    (tmp_path / "index.json").write_text('{"rows": []}')
    with pytest.raises(CatvizError, match=r'expected a list of samples or \{"samples"'):
        load_navitrace(tmp_path)
    (tmp_path / "index.json").write_text('{"samples": []}')
    with pytest.raises(CatvizError, match=r"holds no samples"):
        load_navitrace(tmp_path)
    pytest.importorskip("pyarrow")
    (tmp_path / "index.parquet").write_bytes(b"PAR1 this is not parquet")
    with pytest.raises(
        CatvizError, match=r"cannot read NaviTrace index .*index.parquet: .*Parquet"
    ):
        load_navitrace(tmp_path)


def test_parquet_without_pyarrow_says_how_to_install_it(tmp_path):
    (tmp_path / "index.parquet").write_bytes(b"PAR1")
    code = (
        "import sys; sys.modules['pyarrow'] = None\n"  # makes `import pyarrow` fail
        "from catviz.eval.navitrace import load_navitrace\n"
        "from catviz.core.errors import CatvizError\n"
        "try:\n"
        f"    load_navitrace({str(tmp_path)!r})\n"
        "except CatvizError as e:\n"
        "    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "index.parquet is a Parquet index" in out.stdout
    assert "install pyarrow (pip install pyarrow) to read Parquet indexes" in out.stdout


# --- trace_mask --------------------------------------------------------------------------------


def test_horizontal_line_covers_its_width_with_round_caps():
    mask = trace_mask([np.array([[5.0, 10.0], [14.0, 10.0]])], (20, 20), 5)
    assert mask.shape == (20, 20) and mask.dtype == bool
    # over the x range exactly rows y-2 .. y+2
    assert mask[8:13, 5:15].all()
    assert not mask[:8].any() and not mask[13:].any()
    # round caps of radius 2.5: (dx, dy) with dx^2 + dy^2 <= 6.25
    expected = np.zeros((20, 20), dtype=bool)
    expected[8:13, 4:16] = True  # dx = 1: |dy| <= 2
    expected[9:12, 3] = expected[9:12, 16] = True  # dx = 2: |dy| <= 1
    np.testing.assert_array_equal(mask, expected)


def test_even_width_includes_pixels_on_the_boundary():
    mask = trace_mask([np.array([[0.0, 10.0], [19.0, 10.0]])], (20, 20), 4)
    assert np.nonzero(mask.any(axis=1))[0].tolist() == [8, 9, 10, 11, 12]  # |dy| <= 2


def test_mask_is_clipped_to_the_image():
    near_top = trace_mask([np.array([[-5.0, 1.0], [30.0, 1.0]])], (20, 20), 5)
    assert near_top[0:4].all() and not near_top[4:].any()  # row -1 is cut off
    above = trace_mask([np.array([[-5.0, -1.0], [30.0, -1.0]])], (20, 20), 5)
    assert above[0:2].all() and not above[2:].any()  # a line outside still reaches in
    far = trace_mask([np.array([[-1e7, 5.0], [1e7, 5.0]])], (10, 10), 1)
    assert far[5].all() and far.sum() == 10


def test_single_point_is_a_disc_and_width_one_is_the_line():
    disc = trace_mask([np.array([[8.0, 7.0]])], (20, 20), 5)
    ys, xs = np.nonzero(disc)
    assert disc.sum() == 21  # integer (dx, dy) with dx^2 + dy^2 <= 6.25
    assert np.all((xs - 8) ** 2 + (ys - 7) ** 2 <= 6.25)
    assert disc[7, 8] and not disc[7, 11] and not disc[9, 10]
    line = trace_mask([np.array([[2.4, 3.0], [2.4, 9.0]]), np.array([[7.0, 1.0]])], (12, 10), 1)
    expected = np.zeros((12, 10), dtype=bool)
    expected[3:10, 2] = True  # x 2.4 rounds to column 2
    expected[1, 7] = True
    np.testing.assert_array_equal(line, expected)
    assert not trace_mask([], (4, 4), 3).any()


def test_trace_mask_rejects_bad_input():
    with pytest.raises(CatvizError, match=r"polyline 0 has shape \(3,\), expected \(N, 2\)"):
        trace_mask([np.array([1.0, 2.0, 3.0])], (5, 5), 3)
    with pytest.raises(CatvizError, match="width_px must be a positive"):
        trace_mask([np.array([[1.0, 2.0]])], (5, 5), 0)
    with pytest.raises(CatvizError, match="shape must be two positive sizes"):
        trace_mask([np.array([[1.0, 2.0]])], (0, 5), 3)
