"""Load a NaviTrace-format dataset: images with human-drawn ground-truth traces per embodiment.

NaviTrace (Windecker et al. 2025, arXiv:2510.26909) is published on the Hugging Face hub as
``leggedrobotics/navitrace``: Parquet shards ``data/validation-*.parquet`` and
``data/test-*.parquet``. This module reads that layout, plus a simple catviz schema written
as JSONL or JSON, into :class:`NaviTraceSample` objects.

Index files
-----------
``root`` is searched first, then ``root / "data"`` (the hub layout); the first of the two
that holds an index file is used. In that folder the first format present in the order
``*.parquet``, ``*.jsonl``, ``*.json`` is read, and only that format: every file of it,
sorted by name, concatenated (hub shards). Files of the other formats there are ignored, and
so are hidden files. ``split="validation"`` keeps only files whose name starts with
``validation`` (the hub's ``data/validation-*`` pattern). A JSON index is a list of sample
objects or ``{"samples": [...]}``; a JSONL index holds one sample object per line.

Fields of one sample (first name listed is NaviTrace's, the others are catviz aliases)
-------------------------------------------------------------------------------------
``sample_id`` | ``id``
    str, required and unique.
``image`` | ``image_path``
    A path string, or a struct/object ``{"bytes": ..., "path": ...}`` (the Hugging Face
    ``Image`` feature). Non-empty ``bytes`` win: the image is embedded and
    :attr:`NaviTraceSample.image_path` is ``None``; in JSON the bytes are base64 text.
    Otherwise ``path`` is used; relative paths resolve against ``root``.
``ground_truth`` | ``traces``
    Mapping embodiment name -> list of traces (``null`` where the embodiment does not apply,
    and everywhere in the hub's test split, which hides its ground truth); each trace is a
    list of ``[x, y]`` points.
``embodiments``
    List of embodiment names (e.g. ``"Legged Robot"``). Optional in the catviz schema; when
    absent, every embodiment with traces is used. Every listed embodiment must have at least
    one trace; traces of unlisted embodiments are ignored.
``coordinates`` (catviz only, optional)
    ``"pixels"`` or ``"normalized"``. When absent, a sample whose trace values all lie in
    [0, 1] is taken as normalised.
``image_width``, ``image_height`` (catviz only, optional)
    The image size in pixels, used to scale normalised traces; without them the image is
    decoded to read its size. Scaling is ``x_px = x * width``, ``y_px = y * height``, the
    convention of the NaviTrace evaluation notebook.

Other columns (``task``, ``category``, ``context``, ``metadata``, ``segmentation_mask``) are
not read.

Coordinates
-----------
Trace points are float64 pixel ``(x, y)`` in the image's own pixel frame: origin at the top-left,
x to the right (column), y down (row); pixel ``(col, row)`` has its centre at the integer point
``(col, row)``, as in NaviTrace's scorer, which indexes pixels with ``round(y), round(x)``.

What was verified and what was assumed
--------------------------------------
Verified from the hub dataset card's ``dataset_info`` (huggingface.co/datasets/leggedrobotics/
navitrace, README.md) and the evaluation notebook (github.com/leggedrobotics/navitrace_evaluation,
src/run_evaluation.ipynb): the column names ``sample_id``, ``task``, ``embodiments`` (list of
str), ``image`` (``Image`` feature), ``segmentation_mask``, ``ground_truth`` (struct with the
fields ``Bicycle``, ``Human``, ``Legged Robot``, ``Wheeled Robot``, each a list of traces of
``[x, y]`` float64 points), ``category``, ``context``, ``metadata``; that the notebook looks traces
up as ``ground_truth[embodiment]``, finds ``None`` in the test split, scales model outputs from
[0, 1] by the image width and height before comparing them with ground truth, and rasterises
ground truth directly into the segmentation mask's pixel grid (so ground truth is in pixels).
That a Parquet ``Image`` column is stored as ``struct<bytes: binary, path: string>`` is the
``datasets`` library's encoding. Assumed, not seen in a downloaded shard: that the hub images
are embedded (``bytes`` set), and the exact shard file names beyond the card's
``data/validation-*`` / ``data/test-*`` patterns. The catviz aliases and the ``coordinates``,
``image_width`` and ``image_height`` fields are catviz's own.

Embodiments map to catviz profile names through :data:`EMBODIMENT_PROFILES`; NaviTrace's
``Human`` and ``Bicycle`` have no catviz profile and are kept as ``"human"`` and ``"bicycle"``.
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from catviz.core.errors import CatvizError

EMBODIMENT_PROFILES: dict[str, str] = {
    "legged robot": "legged",
    "wheeled robot": "wheeled",
}
"""NaviTrace embodiment name (lower case, single spaces) -> catviz profile name."""

INDEX_FORMATS = (".parquet", ".jsonl", ".json")
"""Index file suffixes, in the order they are searched for."""

_ID_FIELDS = ("sample_id", "id")
_IMAGE_FIELDS = ("image", "image_path")
_TRACE_FIELDS = ("ground_truth", "traces")
_READ_COLUMNS = (
    *_ID_FIELDS,
    *_IMAGE_FIELDS,
    *_TRACE_FIELDS,
    "embodiments",
    "coordinates",
    "image_width",
    "image_height",
)


def embodiment_profile(name: str) -> str:
    """The catviz profile name for a NaviTrace embodiment name, matched case-insensitively.

    Underscores count as spaces and runs of white space as one. An embodiment not in
    :data:`EMBODIMENT_PROFILES` keeps its own (normalised, lower-case) name.
    """
    key = " ".join(str(name).replace("_", " ").split()).lower()
    return EMBODIMENT_PROFILES.get(key, key)


@dataclass(frozen=True, eq=False)
class NaviTraceSample:
    """One NaviTrace scenario: an image and the ground-truth traces of its embodiments.

    ``traces[profile]`` holds one or more polylines, each a read-only ``(N, 2)`` float64 array
    of pixel ``(x, y)`` points, origin top-left, x right, y down, in the image's own pixel
    frame. ``embodiments`` lists the same profile names, in the index's order.
    ``image_path`` is ``None`` when the image is embedded in the index; its encoded bytes
    (PNG/JPEG) are then in ``image_bytes``.
    """

    sample_id: str
    image_path: Path | None
    embodiments: tuple[str, ...]
    traces: dict[str, tuple[np.ndarray, ...]]
    image_bytes: bytes | None = field(default=None, repr=False)

    declared_size: tuple[int, int] | None = None  # image_width/image_height of the index

    def load_image(self) -> np.ndarray:
        """The image as an ``(H, W, 3)`` uint8 RGB array (decoded with OpenCV); one line
        when it is not the size the index declares (its traces would not fit it)."""
        here = f"sample {self.sample_id!r}"
        rgb = _decode_image(self.image_path, self.image_bytes, here)
        if self.declared_size is not None and self.declared_size != (rgb.shape[1], rgb.shape[0]):
            w, h = self.declared_size
            raise CatvizError(
                f"{here}: the image is {rgb.shape[1]}x{rgb.shape[0]}, the index says {w}x{h}"
            )
        return rgb


def load_navitrace(root: Path, *, split: str | None = None) -> list[NaviTraceSample]:
    """Load the usable samples of the NaviTrace-format dataset in ``root``.

    ``split`` keeps only the index files whose name starts with it (``"validation"`` picks the
    hub's ``data/validation-*.parquet``; its test split has no ground truth). Malformed
    samples are skipped with a warning that counts them; :func:`load_navitrace_report`
    returns every reason. Raises :class:`CatvizError` when no
    index is found, an index cannot be read, or no sample is usable.
    """
    root = Path(root)
    samples, skipped = load_navitrace_report(root, split=split)
    if not samples:
        raise CatvizError(
            f"no usable NaviTrace sample in {root}: all {len(skipped)} were skipped;"
            f" first: {skipped[0]}"
        )
    if skipped:
        warnings.warn(
            f"{len(skipped)} of {len(samples) + len(skipped)} NaviTrace samples in {root}"
            f" were skipped; first: {skipped[0]} (load_navitrace_report lists all)",
            stacklevel=2,
        )
    return samples


def load_navitrace_report(
    root: Path, *, split: str | None = None
) -> tuple[list[NaviTraceSample], list[str]]:
    """Load ``root`` as :func:`load_navitrace` does; also return why each bad sample was skipped.

    Returns ``(samples, reasons)``: one one-line reason per skipped sample, naming the index
    file, the row (the sample's 1-based position in that file) and the sample. Unlike
    :func:`load_navitrace` this does not raise when every sample is bad; it does raise
    :class:`CatvizError` for a missing or unreadable index.
    """
    root = Path(root)
    samples: list[NaviTraceSample] = []
    skipped: list[str] = []
    seen: set[str] = set()
    for index in find_index_files(root, split=split):
        for row_no, row in enumerate(_read_index(index), start=1):
            where = f"{index} row {row_no}"
            try:
                if isinstance(row, CatvizError):
                    raise row
                sample = _parse_sample(row, where, root)
                if sample.sample_id in seen:
                    raise CatvizError(
                        f"{where}: sample_id {sample.sample_id!r} appears twice;"
                        " give every sample its own id"
                    )
            except CatvizError as exc:
                skipped.append(str(exc))
                continue
            seen.add(sample.sample_id)
            samples.append(sample)
    if not samples and not skipped:
        raise CatvizError(f"the NaviTrace index in {root} holds no samples; add some")
    return samples, skipped


def find_index_files(root: Path, *, split: str | None = None) -> list[Path]:
    """The index files :func:`load_navitrace` reads from ``root`` (see the module docstring)."""
    root = Path(root)
    if not root.is_dir():
        raise CatvizError(f"NaviTrace folder {root} does not exist or is not a folder")
    for folder in (root, root / "data"):
        if not folder.is_dir():
            continue
        for suffix in INDEX_FORMATS:
            files = sorted(
                p
                for p in folder.iterdir()
                if p.is_file() and p.suffix.lower() == suffix and not p.name.startswith(".")
            )
            if not files:
                continue
            if split is None:
                return files
            chosen = [p for p in files if p.name.startswith(split)]
            if not chosen:
                raise CatvizError(
                    f"no {suffix} index of split {split!r} in {folder} (found"
                    f" {', '.join(p.name for p in files)}); pick a split among those names"
                )
            return chosen
    raise CatvizError(
        f"no NaviTrace index in {root}: looked for *.parquet, *.jsonl, *.json there and in"
        f" {root / 'data'}; point at the dataset folder (the hub's holds data/validation-*.parquet)"
        " or write an index.jsonl (see catviz.eval.navitrace)"
    )


def trace_mask(
    polylines: Sequence[np.ndarray], shape: tuple[int, int], width_px: float
) -> np.ndarray:
    """Pixels covered by the polylines drawn ``width_px`` wide, as an ``(H, W)`` bool mask.

    ``polylines`` hold pixel ``(x, y)`` points (origin top-left, x right, y down), ``shape``
    is ``(H, W)``, ``width_px`` the total width in pixels (the trace widened by the safety
    buffer). A pixel is covered when its centre lies within ``width_px / 2`` of a polyline
    (boundary included): a band with round caps and joins, a filled disc for a single
    point, clipped to the image. A horizontal line 5 px wide covers rows ``y-2 .. y+2``.

    Each polyline is drawn one pixel wide with ``cv2.polylines`` (8-connected, no
    anti-aliasing, points rounded to whole pixels) on a canvas padded by the half width,
    then widened with an exact Euclidean distance transform. ``cv2.polylines``' own
    ``thickness`` is not used for the widening: OpenCV draws a thickness of 5 seven rows
    wide (and 3 five rows wide), so the band would be two pixels wider than asked.
    """
    height, width = (int(v) for v in shape)
    if height <= 0 or width <= 0:
        raise CatvizError(f"trace_mask: shape must be two positive sizes (H, W), got {shape}")
    if not math.isfinite(width_px) or width_px <= 0:
        raise CatvizError(
            f"trace_mask: width_px must be a positive number of pixels, got {width_px}"
        )
    half = width_px / 2.0
    pad = math.ceil(half) + 1
    canvas = np.full((height + 2 * pad, width + 2 * pad), 255, dtype=np.uint8)
    for k, line in enumerate(polylines):
        points = _as_points(line, f"trace_mask: polyline {k}")
        pixels = np.rint(points).astype(np.int64) + pad
        # cv2 takes int32 points: coordinates beyond +-2**30 px are clamped.
        pixels = np.clip(pixels, -(2**30), 2**30).astype(np.int32)
        if len(pixels) == 1:
            pixels = np.repeat(pixels, 2, axis=0)  # a zero-length segment draws its pixel
        cv2.polylines(
            canvas, [pixels.reshape(-1, 1, 2)], False, 0, thickness=1, lineType=cv2.LINE_8
        )
    distance = cv2.distanceTransform(canvas, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    covered = distance <= half + 1e-4
    return covered[pad : pad + height, pad : pad + width].copy()


# --- reading ---------------------------------------------------------------------------------


def _read_index(path: Path) -> Sequence[dict[str, Any] | CatvizError]:
    """The rows of one index file; a JSONL line that is not an object becomes an error."""
    suffix = path.suffix.lower()
    if suffix == ".parquet":
        return _read_parquet(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CatvizError(f"cannot read NaviTrace index {path}: {exc}") from exc
    if suffix == ".jsonl":
        rows: list[dict[str, Any] | CatvizError] = []
        for line_no, line in enumerate(text.splitlines(), start=1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as exc:
                row = CatvizError(f"{path} line {line_no}: not valid JSON ({exc}); fix that line")
            if not isinstance(row, (dict, CatvizError)):
                row = CatvizError(
                    f"{path} line {line_no}: expected a JSON object per line, got"
                    f" {type(row).__name__}"
                )
            rows.append(row)
        return rows
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CatvizError(
            f"cannot read NaviTrace index {path}: not valid JSON ({exc}); fix or re-export it"
        ) from exc
    if isinstance(data, dict) and isinstance(data.get("samples"), list):
        data = data["samples"]
    if not isinstance(data, list):
        raise CatvizError(
            f"cannot read NaviTrace index {path}: expected a list of samples or"
            ' {"samples": [...]}, got a JSON ' + type(data).__name__
        )
    return [
        r if isinstance(r, dict) else CatvizError(f"{path} item {i}: expected a JSON object")
        for i, r in enumerate(data, start=1)
    ]


def _read_parquet(path: Path) -> list[dict[str, Any]]:
    try:
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise CatvizError(
            f"{path} is a Parquet index: install pyarrow (pip install pyarrow) to read Parquet"
            " indexes"
        ) from exc
    try:
        names = pq.read_schema(path).names
        # Only the columns used: segmentation_mask alone is one int64 per pixel.
        table = pq.read_table(path, columns=[c for c in _READ_COLUMNS if c in names])
    except Exception as exc:  # pyarrow raises several unrelated types for a bad file
        raise CatvizError(
            f"cannot read NaviTrace index {path}: {type(exc).__name__}: {exc};"
            " re-download it or check that it is a Parquet file"
        ) from exc
    return table.to_pylist()


def _first(row: dict[str, Any], names: Sequence[str]) -> Any:
    for name in names:
        if row.get(name) is not None:
            return row[name]
    return None


def _parse_sample(row: dict[str, Any], where: str, root: Path) -> NaviTraceSample:
    """One index row -> a sample; any problem raises a one-line :class:`CatvizError`."""
    raw_id = _first(row, _ID_FIELDS)
    if raw_id is None or str(raw_id) == "":
        raise CatvizError(f"{where}: no 'sample_id' (or 'id'); give every sample an id")
    sample_id = str(raw_id)
    here = f"{where}, sample {sample_id!r}"

    image_path, image_bytes = _parse_image(_first(row, _IMAGE_FIELDS), here, root)

    ground_truth = _first(row, _TRACE_FIELDS)
    if not isinstance(ground_truth, dict):
        raise CatvizError(
            f"{here}: no ground truth: 'ground_truth' (or 'traces') must map embodiment names"
            " to lists of traces"
        )
    present: dict[str, list[Any]] = {}  # profile name -> traces, all names that map to it
    for name, value in ground_truth.items():
        if value is None:
            continue
        if not isinstance(value, (list, tuple)):
            raise CatvizError(
                f"{here}: the traces of {name!r} must be a list of traces ([[x, y], ...]),"
                f" got {type(value).__name__}"
            )
        if len(value) > 0:
            present.setdefault(embodiment_profile(name), []).extend(value)
    if not present:
        raise CatvizError(
            f"{here}: no ground-truth traces (the NaviTrace test split hides them; use the"
            " validation split)"
        )
    listed = row.get("embodiments")
    if listed is None:
        listed = list(present)
    elif isinstance(listed, str) or not all(isinstance(e, str) for e in listed):
        raise CatvizError(f"{here}: 'embodiments' must be a list of names, got {listed!r}")

    traces: dict[str, list[np.ndarray]] = {}
    for name in listed:
        profile = embodiment_profile(name)
        if profile in traces:
            continue
        if profile not in present:
            raise CatvizError(
                f"{here}: embodiment {name!r} is listed but has no traces; add them or drop it"
                " from 'embodiments'"
            )
        traces[profile] = [
            _as_points(t, f"{here}: trace {k} of {name!r}") for k, t in enumerate(present[profile])
        ]

    coords = row.get("coordinates")
    if coords is None:
        everything = np.concatenate([p.ravel() for lines in traces.values() for p in lines])
        normalised = bool(np.all((everything >= 0.0) & (everything <= 1.0)))
    elif str(coords).lower() in ("normalized", "normalised"):
        normalised = True
    elif str(coords).lower() == "pixels":
        normalised = False
    else:
        raise CatvizError(f"{here}: 'coordinates' must be 'pixels' or 'normalized', got {coords!r}")
    if normalised:
        width, height = _image_size(row, image_path, image_bytes, here)
        scale = np.array([width, height], dtype=np.float64)
        traces = {name: [p * scale for p in lines] for name, lines in traces.items()}

    frozen: dict[str, tuple[np.ndarray, ...]] = {}
    for name, lines in traces.items():
        for p in lines:
            p.setflags(write=False)
        frozen[name] = tuple(lines)
    return NaviTraceSample(
        sample_id=sample_id,
        image_path=image_path,
        embodiments=tuple(frozen),
        traces=frozen,
        image_bytes=image_bytes,
        declared_size=_declared_size(row, here),
    )


def _parse_image(value: Any, here: str, root: Path) -> tuple[Path | None, bytes | None]:
    """``(path, None)`` for an image file, ``(None, bytes)`` for an embedded one."""
    path_text: Any = value
    if isinstance(value, dict):
        data = value.get("bytes")
        if isinstance(data, str):  # JSON carries bytes as base64 text
            try:
                data = base64.b64decode(data, validate=True)
            except (binascii.Error, ValueError) as exc:
                raise CatvizError(f"{here}: image 'bytes' is not valid base64 ({exc})") from exc
        if data:
            return None, bytes(data)
        path_text = value.get("path")
    if not isinstance(path_text, str) or not path_text:
        raise CatvizError(
            f'{here}: no image: give \'image\' as a path or {{"bytes": ..., "path": ...}},'
            " or 'image_path'"
        )
    path = Path(path_text)
    if not path.is_absolute():
        path = root / path
    if not path.is_file():
        raise CatvizError(
            f"{here}: image {path} not found; fix the path (relative paths resolve against {root})"
        )
    return path, None


def _declared_size(row: dict[str, Any], here: str) -> tuple[int, int] | None:
    """``(image_width, image_height)`` of the index row, None when it gives neither."""
    w, h = row.get("image_width"), row.get("image_height")
    if w is None and h is None:
        return None
    ok = all(isinstance(v, int) and not isinstance(v, bool) and 0 < v <= 100_000 for v in (w, h))
    if not ok:
        raise CatvizError(
            f"{here}: image_width/image_height must be positive whole pixel counts, got {w}, {h}"
        )
    return int(w), int(h)  # type: ignore[arg-type]


def _image_size(
    row: dict[str, Any], path: Path | None, data: bytes | None, here: str
) -> tuple[int, int]:
    """``(width, height)`` in pixels: from ``image_width``/``image_height`` or the image's
    header."""
    return _declared_size(row, here) or _header_size(path, data, here)


def _decode_image(path: Path | None, data: bytes | None, here: str) -> np.ndarray:
    """The sample's image as RGB, its size checked from its header before decoding."""
    from catviz.io.messages import decode_image_bytes, read_image_file

    if data is not None:
        bgr = decode_image_bytes(data, f"{here}: the embedded image", cv2.IMREAD_COLOR)
    elif path is not None:
        if not path.is_file():
            raise CatvizError(f"{here}: image {path} not found")
        bgr = read_image_file(path, cv2.IMREAD_COLOR)
    else:
        raise CatvizError(f"{here}: has no image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _header_size(path: Path | None, data: bytes | None, here: str) -> tuple[int, int]:
    """``(width, height)`` from the image's header alone (nothing decoded)."""
    from catviz.io.messages import jpeg_or_png_size

    if data is None and path is not None:
        with open(path, "rb") as f:
            data = f.read(1 << 20)  # the SOF of a JPEG sits after its APP segments
    size = jpeg_or_png_size(data or b"")
    if size is None:
        raise CatvizError(f"{here}: image is not a PNG or JPEG with a readable header")
    return size


def _as_points(value: Any, what: str) -> np.ndarray:
    """A polyline as an ``(N, 2)`` float64 array of finite points, N >= 1."""
    try:
        points = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        points = None
    if points is None or points.ndim != 2 or points.shape[0] < 1 or points.shape[1] != 2:
        shape = "ragged" if points is None else points.shape
        raise CatvizError(
            f"{what} has shape {shape}, expected (N, 2) [x, y] pixel points; write each trace"
            " as [[x, y], ...] and each embodiment's traces as a list of those"
        )
    if not np.all(np.isfinite(points)):
        raise CatvizError(f"{what} holds NaN or infinite coordinates; remove those points")
    return points
