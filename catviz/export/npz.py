"""``catviz export``: each recording's model maps and masks as one ``.npz`` for notebooks.

Per recording ``<out>/<recording>.npz`` (N frames, all in the model's square frame,
``out_size`` x ``out_size`` = 224 x 224, the camera image squashed, not cropped; masks
resized nearest, as :func:`catviz.scoring.positives.to_square` does for evaluation):

- ``T/<profile>``: (N, 224, 224) float16, the raw traversability T_r in [-1, 1] of the
  checkpoint (display value (T + 1) / 2);
- ``positive/<profile>``: (N, 224, 224) uint8 0/1, the recording's future base path
  projected with THIS profile's footprint + safety buffer over THIS profile's horizon,
  depth-tested (:class:`catviz.pipeline.Pipeline`, the ``trajectory`` positives of
  ``catviz eval``). All zeros on frames without a pose or a visible future path (counted);
- ``gt/<profile>``: (N, 224, 224) uint8 0/1, catworld's ground-truth traversable mask
  (``/gt/traversable/<profile>``, > 127 = traversable); only when every exported frame
  has it, else the key is left out and the summary says why;
- ``stamp_ns``: (N,) int64, each frame's colour-image stamp, nanoseconds of the
  recording's clock;
- ``meta``: a 0-d unicode array holding a JSON object (``json.loads(str(z["meta"]))``):
  format, recording, robot, checkpoint, profiles, commit, image size, per-profile
  footprint and horizon, skipped frames and warnings.

Read it with ``np.load(path)`` (no pickle needed). The file is written atomically (temp
file in the same folder, then a rename).
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import tempfile
import zipfile
import zlib
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from catviz.config import ReplayConfig
from catviz.core.assets import DEFAULT_CHECKPOINT, trained_checkpoint
from catviz.core.atomic import atomic_open
from catviz.core.errors import CatvizError
from catviz.core.paths import check_output_dir, kind_of
from catviz.core.threads import frame_parallel, frame_split
from catviz.core.topics import gt_traversable_topic
from catviz.io.bag import NS_PER_S, recording_name
from catviz.io.frame import Frame
from catviz.io.sync import FrameSource
from catviz.jobs.resumable import Part, inputs_key
from catviz.pipeline import Pipeline, footprint_for
from catviz.profiles import ProfileSet, RobotProfile
from catviz.scoring.positives import to_square

if TYPE_CHECKING:
    from catviz.cat.inference import CATRunner, FrameMaps

EXPORT_FORMAT = "catviz-export"
EXPORT_FORMAT_VERSION = 1
GT_THRESHOLD = 127  # mono8 ground truth: 255 = traversable, 0 = not
SPOOL_CHUNK = 1 << 20  # bytes of a spool read back at a time


@dataclass
class ExportSummary:
    """What one recording's export wrote and left out (nothing is dropped silently)."""

    recording: str  # the recording's name (folder name or bag stem)
    path: Path | None  # the .npz written; None when no frame could be exported
    frames: int = 0  # frames in the file
    profiles: tuple[str, ...] = ()
    gt_profiles: tuple[str, ...] = ()  # profiles with a gt/<profile> key
    skipped: Counter = field(default_factory=Counter)  # reason -> frames left out
    warnings: Counter = field(default_factory=Counter)  # kind -> frames (still exported)
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "recording": self.recording,
            "frames": self.frames,
            "profiles": list(self.profiles),
            "gt_profiles": list(self.gt_profiles),
            "skipped": dict(sorted(self.skipped.items())),
            "warnings": dict(sorted(self.warnings.items())),
            "notes": self.notes,
        }


class _Spool:
    """One array key's frames on disk while the recording is read: each frame's bytes
    deflated (level 1) into a temporary file, so memory stays flat however long the
    recording is; read back once, in chunks, when the .npz is written."""

    def __init__(self, folder: Path, key: str) -> None:
        # removed by the OS when closed, or when this process ends however it ends
        self.file = tempfile.TemporaryFile(dir=folder, prefix=".export-spool-")  # noqa: SIM115
        self.deflate = zlib.compressobj(1)
        self.frames = 0
        self.frame_shape: tuple[int, ...] | None = None
        self.dtype: np.dtype | None = None
        self.key = key

    def append(self, array: np.ndarray) -> None:
        if self.frame_shape is None:
            self.frame_shape, self.dtype = array.shape, array.dtype
        elif array.shape != self.frame_shape or array.dtype != self.dtype:  # pragma: no cover
            raise ValueError(
                f"{self.key}: frame {array.shape} {array.dtype} after {self.frame_shape}"
            )
        self.file.write(self.deflate.compress(np.ascontiguousarray(array).tobytes()))
        self.frames += 1

    def write_npy(self, out: IO[bytes]) -> None:
        """The frames as one ``.npy`` (N, ...) into ``out``, ``SPOOL_CHUNK`` at a time."""
        assert self.frame_shape is not None and self.dtype is not None
        header = {
            "descr": np.lib.format.dtype_to_descr(self.dtype),
            "fortran_order": False,
            "shape": (self.frames, *self.frame_shape),
        }
        np.lib.format.write_array_header_1_0(out, header)
        self.file.write(self.deflate.flush())
        self.file.seek(0)
        inflate = zlib.decompressobj()
        while chunk := self.file.read(SPOOL_CHUNK):
            # at most SPOOL_CHUNK out at a time: 1 MB of deflated masks is ~100 MB of them
            while chunk:
                out.write(inflate.decompress(chunk, SPOOL_CHUNK))
                chunk = inflate.unconsumed_tail
        out.write(inflate.flush())

    def close(self) -> None:
        self.file.close()


@dataclass
class _Arrays:
    """Per-frame arrays of one recording, spooled to ``folder`` (the output folder: the
    same disk as the file) until the .npz is written; close() removes the spools."""

    folder: Path
    stamps: list[int] = field(default_factory=list)  # 8 bytes a frame: kept in memory
    spools: dict[str, _Spool] = field(default_factory=dict)
    image_size: tuple[int, int] | None = None  # (width, height) of the camera image, px

    def append(self, key: str, array: np.ndarray) -> None:
        if key not in self.spools:
            self.spools[key] = _Spool(self.folder, key)
        self.spools[key].append(array)

    def count(self, key: str) -> int:
        return self.spools[key].frames if key in self.spools else 0

    def close(self) -> None:
        for spool in self.spools.values():
            spool.close()


# ----------------------------------------------------------------------------- checks


def check_profiles(
    names: Sequence[str], runner: CATRunner, known: Mapping[str, RobotProfile]
) -> list[RobotProfile]:
    """The requested profiles, deduplicated in order; each must be scored by the
    checkpoint and have a footprint in the profiles file, else a CatvizError listing
    the known names."""
    names = list(dict.fromkeys(n.strip() for n in names if n.strip()))
    if not names:
        raise CatvizError(
            f"--profiles: none given; the checkpoint has {', '.join(runner.profiles)}"
        )
    unknown = [n for n in names if n not in runner.profiles]
    if unknown:
        raise CatvizError(
            f"--profiles {','.join(unknown)}: not a profile of the checkpoint "
            f"(known: {', '.join(runner.profiles)})"
        )
    no_footprint = [n for n in names if n not in known]
    if no_footprint:
        raise CatvizError(
            f"--profiles {','.join(no_footprint)}: no footprint/horizon in the "
            f"profiles file (known: {', '.join(known)})"
        )
    return [known[n] for n in names]


def check_output(recordings: Sequence[Path], out_dir: Path) -> dict[Path, Path]:
    """``<out_dir>/<recording>.npz`` for each recording; a CatvizError when ``out_dir``
    is (or lies inside) an input recording, is a file, or two recordings share a name."""
    check_output_dir(out_dir, "--out", recordings)
    targets: dict[Path, Path] = {}
    by_name: dict[str, Path] = {}
    for rec in recordings:
        name = recording_name(rec)
        if name in by_name:
            raise CatvizError(
                f"recordings {by_name[name]} and {rec} would both write "
                f"{name}.npz; export them to different --out folders"
            )
        by_name[name] = Path(rec)
        target = Path(out_dir) / f"{name}.npz"
        kind = kind_of(target)
        if kind not in (None, "a regular file"):
            raise CatvizError(f"{target}: is {kind}; remove it or choose another --out")
        targets[Path(rec)] = target
    return targets


def resolve_recordings(run: Path) -> list[Path]:
    """RUN as a list of recordings: RUN itself (ROS 2 bag folder with metadata.yaml, or
    a ROS 1 .bag) or the recordings directly inside the folder RUN (held-out included)."""
    from catviz.io.recordings import find_recordings

    if not Path(run).exists():
        raise CatvizError(
            f"recording not found: {run} (give a bag, a ROS 2 bag folder or a folder of them)"
        )
    return find_recordings(run, allow_test=True)


# ----------------------------------------------------------------------------- geometry


def future_within(frame: Frame, horizon_s: float, horizon_m: float) -> Frame:
    """A shallow copy of ``frame`` whose future base path (``future_T_world_base``,
    T_world_base) is cut to ``horizon_s`` seconds after the frame's stamp and
    ``horizon_m`` metres of path (the cut :class:`~catviz.io.sync.FrameSource` makes for
    a profile's own horizon). The decoded images are shared, not copied."""
    view = copy.copy(frame)  # keeps the cached rgb/depth of frame.__dict__
    T, stamps = frame.future_T_world_base, frame.future_stamps_ns
    if T is None or stamps is None:
        return view
    keep = stamps <= frame.stamp_ns + int(horizon_s * NS_PER_S)
    T, stamps = T[keep], stamps[keep]
    if len(T) > 1 and horizon_m:
        step = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
        within = np.concatenate([[0.0], np.cumsum(step)]) <= horizon_m
        T, stamps = T[within], stamps[within]
    view.future_T_world_base, view.future_stamps_ns = T, stamps
    return view


def longest_horizon(config: ReplayConfig, profiles: Sequence[RobotProfile]) -> ReplayConfig:
    """A copy of ``config`` whose horizon (seconds, metres of path) covers every profile's,
    so one pass over the recording serves them all (each is cut by :func:`future_within`)."""
    out = copy.deepcopy(config)
    out.trajectory.horizon_s = max(p.horizon_s for p in profiles)
    out.trajectory.horizon_m = max(p.horizon_m for p in profiles)
    return out


# ----------------------------------------------------------------------------- per frame


def _frame_maps(runner: CATRunner, frame: Frame, profiles: Sequence[str]) -> FrameMaps:
    """The model's maps of one frame (thread-safe: reads the frame, writes nothing)."""
    depth = frame.depth
    if depth is None:  # the encoder treats NaN as "no depth" (as Pipeline does)
        depth = np.full((frame.height, frame.width), np.nan, np.float32)
    return runner(frame.rgb, depth, profiles)


def _frame_arrays(
    frame: Frame,
    maps: FrameMaps,
    n: int,
    pipes: dict[str, Pipeline],
    profiles: Sequence[RobotProfile],
    arrays: _Arrays,
    summary: ExportSummary,
) -> None:
    """Append one frame's T (from the model's ``maps``, n x n), positive and gt arrays."""
    positives = {}
    for p in profiles:
        view = future_within(frame, p.horizon_s, p.horizon_m)
        traj = pipes[p.name].process(view).trajectory
        if traj is None or not traj.buffered.any():
            summary.warnings[f"empty positive/{p.name}"] += 1  # no pose or path not in view
            positives[p.name] = np.zeros((n, n), np.uint8)
        else:
            positives[p.name] = to_square(traj.buffered, n).astype(np.uint8)
    arrays.stamps.append(frame.stamp_ns)
    arrays.image_size = arrays.image_size or (frame.width, frame.height)
    for p in profiles:
        arrays.append(f"T/{p.name}", maps.traversability[p.name].astype(np.float16))
        arrays.append(f"positive/{p.name}", positives[p.name])
        gt = frame.ground_truth.get(gt_traversable_topic(p.name))
        if gt is not None:
            arrays.append(f"gt/{p.name}", to_square(gt > GT_THRESHOLD, n).astype(np.uint8))


def _frames(source: FrameSource, max_frames: int | None) -> Iterator[Frame]:
    """The source's frames, at most ``max_frames``; the bag is closed when it stops."""
    with contextlib.closing(iter(source)) as frames:
        for i, frame in enumerate(frames):
            if max_frames is not None and i >= max_frames:
                return
            yield frame


# ----------------------------------------------------------------------------- writing


def _write_npz(
    target: Path,
    arrays: _Arrays,
    profiles: Sequence[RobotProfile],
    meta: dict[str, Any],
    summary: ExportSummary,
) -> None:
    """The .npz of one recording (zip-deflated), streamed from the spools into a
    temporary file that then replaces ``target``; notes in ``summary`` why a gt key is
    left out."""
    n_frames = len(arrays.stamps)
    keys = []
    gt_profiles = []
    for p in profiles:
        keys += [f"T/{p.name}", f"positive/{p.name}"]
        have = arrays.count(f"gt/{p.name}")
        if have == n_frames:
            keys.append(f"gt/{p.name}")
            gt_profiles.append(p.name)
        elif have == 0:
            summary.notes.append(
                f"no gt/{p.name}: the recording has no {gt_traversable_topic(p.name)}"
            )
        else:
            summary.notes.append(
                f"no gt/{p.name}: {gt_traversable_topic(p.name)} only on "
                f"{have} of {n_frames} frames"
            )
    summary.gt_profiles = tuple(gt_profiles)
    stamps = np.asarray(arrays.stamps, np.int64)
    meta = {**meta, **summary.to_dict(), "keys": [*sorted(["stamp_ns", *keys]), "meta"]}
    small = {"stamp_ns": stamps, "meta": np.array(json.dumps(meta, sort_keys=True))}
    order = ["stamp_ns", *keys, "meta"]  # the order np.savez would write them in
    with atomic_open(target) as f, zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key in order:
            with _npz_entry(zf, key) as entry:
                if key in small:
                    np.lib.format.write_array(entry, small[key], allow_pickle=False)
                else:
                    arrays.spools[key].write_npy(entry)


def _npz_entry(zf: zipfile.ZipFile, key: str) -> IO[bytes]:
    """An entry of an .npz being written, dated 1980-01-01 (see :func:`npz_bytes`)."""
    info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    return zf.open(info, "w", force_zip64=True)


def npz_bytes(data: dict[str, np.ndarray]) -> bytes:
    """``np.savez_compressed``'s format, with every entry dated 1980-01-01: numpy stamps
    entries with the time of writing, so the same arrays would give other bytes on
    every run (and per worker)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key, array in data.items():
            with _npz_entry(zf, key) as f:
                np.lib.format.write_array(f, np.asanyarray(array), allow_pickle=False)
    return buf.getvalue()


def _meta(
    path: Path,
    robot: str,
    runner: CATRunner,
    profiles: Sequence[RobotProfile],
    checkpoint: Path | None,
    every: int,
    arrays: _Arrays,
) -> dict[str, Any]:
    """Provenance and frame conventions stored as ``meta`` (JSON)."""
    from catviz import __version__
    from catviz.core.provenance import git_commit, portable_path

    config = ReplayConfig()
    return {
        "format": EXPORT_FORMAT,
        "format_version": EXPORT_FORMAT_VERSION,
        "catviz_version": __version__,
        "commit": git_commit(),
        "recording_path": portable_path(path),
        "robot": robot,
        "checkpoint": None if checkpoint is None else portable_path(checkpoint),
        "out_size": runner.out_size,
        "every": every,
        "image_size_wh": list(arrays.image_size) if arrays.image_size else None,
        "T_range": [-1.0, 1.0],
        "footprints": {
            p.name: {
                "horizon_s": p.horizon_s,
                "horizon_m": p.horizon_m,
                **asdict(footprint_for(p, config)),
            }
            for p in profiles
        },
    }


# ----------------------------------------------------------------------------- library


def _open_source(
    path: Path,
    profiles: Sequence[RobotProfile],
    robot: str | None,
    every: int,
    config: ReplayConfig | None = None,
    known: Mapping[str, RobotProfile] | None = None,
) -> tuple[FrameSource, str]:
    """The recording's frames with the longest of the profiles' horizons, and the robot
    that recorded it (metadata / name suffix unless given)."""
    from catviz.io.recordings import robot_of

    known = known if known is not None else ProfileSet.load()
    config = longest_horizon(config or ReplayConfig(), profiles)
    probe = FrameSource(path, config, profiles[0].mount)
    if robot is None:
        try:
            robot = robot_of(probe, path, known)
        except CatvizError as exc:
            raise CatvizError(f"{exc}; say which with --robot") from None
    elif robot not in known:
        raise CatvizError(f"--robot {robot!r}: not a profile ({', '.join(known)})")
    # the same index, now with the robot's camera mount as the fallback extrinsic
    return FrameSource(path, config, known[robot].mount, every=every, index=probe.index), robot


def export_recording(
    runner: CATRunner,
    path: Path,
    profiles: Sequence[RobotProfile],
    target: Path,
    *,
    robot: str | None = None,
    every: int = 1,
    max_frames: int | None = None,
    checkpoint: Path | None = None,
    console: Console | None = None,
    on_frame: Callable[[], None] | None = None,
    on_total: Callable[[int], None] | None = None,
    config: ReplayConfig | None = None,
    known: Mapping[str, RobotProfile] | None = None,
    threads: int | None = 1,
) -> ExportSummary:
    """Export one recording to ``target`` (.npz, see the module docstring).

    robot: the profile of the robot that recorded it (its camera mount stands in when TF
    has no camera frame); None = catworld's metadata or the ``_<profile>`` name suffix.
    known: every profile (None: model/profiles.toml's), for the robot's mount.
    every: keep every N-th colour frame; max_frames: stop after this many. on_total(n)
    is called once with the number of frames to expect, on_frame() after each.
    threads: more than 1 runs the model on several frames in parallel, each on its share
    of the threads (:func:`catviz.core.threads.frame_parallel`; None: the policy's); the
    arrays are appended in frame order.
    """
    console = console or Console(stderr=True)
    path = Path(path)
    source, robot = _open_source(path, profiles, robot, every, config, known)
    if on_total is not None:
        expected = -(-source.index.counts.get(source.index.choice.rgb or "", 0) // every)
        on_total(expected if max_frames is None else min(expected, max_frames))
    pipes = {p.name: Pipeline(source.config, p) for p in profiles}
    summary = ExportSummary(recording_name(path), None, profiles=tuple(p.name for p in profiles))
    # spooled to the output's folder as the frames come; gone however this ends
    Path(target).parent.mkdir(parents=True, exist_ok=True)
    with contextlib.closing(_Arrays(Path(target).parent)) as arrays:
        warned: set[str] = set()
        names = [p.name for p in profiles]
        for frame, maps in frame_parallel(
            lambda f: _frame_maps(runner, f, names), _frames(source, max_frames), threads
        ):
            at = f"frame at {(frame.stamp_ns - source.index.start_ns) / NS_PER_S:.2f} s"
            _warn_new(console, f"{summary.recording}: {at}", frame, warned)
            try:
                _frame_arrays(
                    frame, maps.result(), runner.out_size, pipes, profiles, arrays, summary
                )
            except CatvizError as exc:
                summary.skipped[str(exc).split(": ", 1)[-1][:80]] += 1
                console.print(
                    f"[yellow]warning:[/] {escape(f'{summary.recording}: skipped {at}: {exc}')}",
                    highlight=False,
                )
            _drain_skips(console, summary.recording, source)
            if on_frame is not None:
                on_frame()
        _drain_skips(console, summary.recording, source)
        summary.skipped.update(source.stats.skipped)
        summary.warnings.update(source.stats.warnings)
        summary.notes.extend(source.stats.notes)
        summary.frames = len(arrays.stamps)
        if not summary.frames:
            summary.notes.append("nothing written: no frame could be exported")
            return summary
        meta = _meta(path, robot, runner, profiles, checkpoint, every, arrays)
        _write_npz(target, arrays, profiles, meta, summary)
        summary.path = target
        return summary


def _drain_skips(console: Console, name: str, source: FrameSource) -> None:
    """Print the frames the source skipped since the last call (it counts them)."""
    for line in source.skip_log:
        console.print(f"[yellow]warning:[/] {escape(f'{name}: {line}')}", highlight=False)
    source.skip_log.clear()


def _warn_new(console: Console, where: str, frame: Frame, warned: set[str]) -> None:
    """Print a frame warning the first time its kind shows up (all are counted)."""
    for kind, message in frame.warnings:
        if kind not in warned:
            warned.add(kind)
            line = f"{where}: {kind}: {message} (each one counted in the summary)"
            console.print(f"[yellow]warning:[/] {escape(line)}", highlight=False)


def export_recordings(
    runner: CATRunner,
    recordings: Sequence[Path],
    profiles: Sequence[str],
    out_dir: Path,
    *,
    every: int = 1,
    max_frames: int | None = None,
    robot: str | None = None,
    checkpoint: Path | None = None,
    progress: bool = True,
    console: Console | None = None,
    config: ReplayConfig | None = None,
    profile_set: ProfileSet | None = None,
    workers: int = 1,
    address: str | None = None,
    dtype: str = "fp32",
    log: Callable[[str], None] | None = None,
    on_stats: Callable[[list], None] | None = None,
) -> list[ExportSummary]:
    """One ``<out_dir>/<recording>.npz`` per recording (see the module docstring).

    profiles: profile names the checkpoint scores (each with its footprint and horizon
    in ``model/profiles.toml``). checkpoint: the folder ``runner`` came from, recorded
    in ``meta``. workers / address: one Ray task per recording (:mod:`catviz.jobs.fanout`;
    needs ``checkpoint``, loaded once per worker with ``dtype``). Raises CatvizError
    for unknown profiles, a missing recording or an ``out_dir`` inside an input
    recording, before any frame is read.
    """
    from catviz.core.console import progress_bar

    if every < 1:
        raise CatvizError(f"--every {every}: must be 1 or more")
    if max_frames is not None and max_frames < 1:
        raise CatvizError(f"--max-frames {max_frames}: must be 1 or more")
    for rec in recordings:
        if not Path(rec).exists():
            raise CatvizError(f"recording not found: {rec}")
    known = profile_set if profile_set is not None else ProfileSet.load()
    # the file a worker reads its profiles from (and that pins its result)
    profiles_file = known.path if known.replaces_vectors else None
    chosen = check_profiles(profiles, runner, known)
    if robot is not None and robot not in known:
        raise CatvizError(f"--robot {robot!r}: not a profile ({', '.join(known)})")
    targets = check_output(recordings, out_dir)
    console = console or Console(stderr=True)
    import torch

    # Here (no Ray): the policy's threads run several frames at once, each on its share
    # of torch threads (catviz.core.threads.frame_parallel); a Ray task runs frames one by one.
    local = workers == 1 and address is None
    per_frame = frame_split()[1]
    jobs = [
        ExportJob(
            checkpoint,
            dtype,
            profiles_file,
            per_frame if local else torch.get_num_threads(),
            Path(rec),
            tuple(chosen),
            targets[Path(rec)],
            robot,
            every,
            max_frames,
            config,
        )
        for rec in recordings
    ]
    # each recording is a part of out_dir: a rerun keeps the files it finished before
    jobs = [with_part(job, out_dir) for job in jobs]
    if workers == 1 and address is None:
        summaries = []
        with progress_bar(console, transient=True, enabled=progress) as bar:
            for job in jobs:
                task = bar.add_task(recording_name(job.recording), total=None)
                summaries.append(
                    export_job(
                        job,
                        runner,
                        known,
                        threads=None,  # the policy's
                        console=bar.console,
                        # mypy cannot infer a lambda whose default binds the loop's task
                        on_frame=lambda task=task: bar.advance(task),  # type: ignore[misc]
                        on_total=lambda n, task=task: bar.update(task, total=n),  # type: ignore[misc]
                    )
                )
        return summaries
    if checkpoint is None:
        raise CatvizError("--workers needs the checkpoint folder (each worker loads it)")
    from catviz.jobs.fanout import fan_out, path_bytes

    summaries, stats = fan_out(
        export_job,
        jobs,
        [recording_name(j.recording) for j in jobs],
        workers=workers,
        address=address,
        sizes=[path_bytes(j.recording) for j in jobs],
        what="recordings to export",
        progress=progress,
        log=log or console.print,
    )
    if on_stats is not None:
        on_stats(stats)  # each worker's share, for the summary
    return summaries


@dataclass(frozen=True)
class ExportJob:
    """One recording's export, as a picklable job for :func:`catviz.jobs.fanout.fan_out`;
    ``threads``: torch's intra-op threads, the driver's (the maps are then the same in
    any worker); ``part``: the job's part of ``--out`` (:mod:`catviz.jobs.resumable`), so
    a rerun keeps a file it already finished; None: always exported."""

    checkpoint: Path | None
    dtype: str
    profiles_file: Path | None
    threads: int
    recording: Path
    profiles: tuple[RobotProfile, ...]
    target: Path
    robot: str | None
    every: int
    max_frames: int | None
    config: ReplayConfig | None
    part: Part | None = None


def export_job(
    job: ExportJob,
    runner: CATRunner | None = None,
    known: ProfileSet | None = None,
    threads: int | None = 1,
    console: Console | None = None,
    on_frame: Callable[[], None] | None = None,
    on_total: Callable[[int], None] | None = None,
) -> ExportSummary:
    """:func:`export_recording` of the job: the same code path here (``runner`` given)
    and in a Ray worker (the checkpoint loaded once per process). ``threads``: for
    :func:`export_recording` (here the policy's; a Ray task's frames run one by one, on
    ``job.threads`` torch threads). ``known``: the command's profiles (a worker's: read
    once per process)."""
    import torch

    from catviz.cat.inference import process_profiles, process_runner

    torch.set_num_threads(job.threads)
    if job.part is not None and (payload := job.part.done()) is not None:
        kept = summary_from_dict(payload, job.target)
        if kept is not None:
            return kept
    if runner is None:
        assert job.checkpoint is not None
        runner = process_runner(job.checkpoint, job.dtype, job.profiles_file)
    summary = export_recording(
        runner,
        job.recording,
        job.profiles,
        job.target,
        robot=job.robot,
        every=job.every,
        max_frames=job.max_frames,
        checkpoint=job.checkpoint,
        console=console,
        on_frame=on_frame,
        on_total=on_total,
        config=job.config,
        known=known if known is not None else process_profiles(job.profiles_file),
        threads=threads,
    )
    if job.part is not None and summary.path is not None:
        job.part.finish(summary.to_dict(), outputs=[summary.path])
    return summary


def job_key(job: ExportJob) -> str | None:
    """:func:`catviz.jobs.resumable.inputs_key` of everything the job's file depends on
    (checkpoint files, profiles file, recording, options, threads); None without a
    checkpoint folder (a runner handed in from outside: nothing to pin it by)."""
    if job.checkpoint is None:
        return None
    from catviz.profiles import DEFAULT_PROFILES_PATH

    options = (
        [(p, p.traversability.tolist()) for p in job.profiles],
        job.dtype,
        job.threads,
        job.robot,
        job.every,
        job.max_frames,
        job.config,
    )
    return inputs_key(
        read=[Path(job.checkpoint), job.profiles_file or DEFAULT_PROFILES_PATH],
        stamped=[Path(job.recording)],
        options=options,
    )


def with_part(job: ExportJob, out_dir: Path) -> ExportJob:
    """``job`` as the part of ``out_dir`` named after its recording."""
    return replace(job, part=Part(Path(out_dir), recording_name(job.recording), job_key(job)))


def summary_from_dict(d: dict[str, Any], target: Path) -> ExportSummary | None:
    """The summary a finished part was kept with (:meth:`ExportSummary.to_dict`), noted
    as kept; None when it is not one (exported again)."""
    try:
        return ExportSummary(
            d["recording"],
            target,
            frames=int(d["frames"]),
            profiles=tuple(d["profiles"]),
            gt_profiles=tuple(d["gt_profiles"]),
            skipped=Counter(d["skipped"]),
            warnings=Counter(d["warnings"]),
            notes=[*d["notes"], "kept: an earlier run exported it from the same inputs"],
        )
    except (KeyError, TypeError, ValueError):
        return None


# ----------------------------------------------------------------------------- command


def summary_table(s: ExportSummary) -> Table:
    """One recording's end-of-export table: file, frames, gt keys, skips and warnings."""
    table = Table(title=f"export {s.recording}", show_header=False)
    table.add_column("what")
    table.add_column("value", justify="right", overflow="fold")
    table.add_row("written", str(s.path) if s.path else "nothing")
    table.add_row("frames exported", str(s.frames))
    table.add_row("gt/ keys", ",".join(s.gt_profiles) or "none")
    for reason, n in sorted(s.skipped.items()):
        table.add_row(f"skipped: {reason}", str(n))
    for kind, n in sorted(s.warnings.items()):
        table.add_row(f"warning: {kind}", str(n))
    return table


@dataclass(frozen=True, kw_only=True)
class ExportRequest:
    """``catviz export``'s flags: ``run`` a recording or a folder of them, ``profiles``
    comma-separated (None: every profile of the checkpoint), ``checkpoint`` None: the
    shipped model."""

    run: Path
    out: Path
    checkpoint: Path | None = None
    profiles: str | None = None
    robot: str | None = None
    every: int = 1
    max_frames: int | None = None
    dtype: str = "fp32"
    progress: bool = True
    profiles_file: Path | None = None
    workers: int = 1
    ray_address: str | None = None
    threads: int | None = None
    config: ReplayConfig = field(default_factory=ReplayConfig)  # --config and its flags


def run_export(req: ExportRequest) -> None:
    """Each recording's T_r, positive and ground-truth masks as one .npz (the module
    docstring), a summary table per recording; raises CatvizError when nothing could be
    exported."""
    checkpoint = req.checkpoint
    from catviz.cat.inference import CATRunner
    from catviz.core.threads import apply_threads
    from catviz.jobs.fanout import summary_rows

    apply_threads(req.threads)

    recordings = resolve_recordings(req.run)
    check_output(recordings, req.out)  # before the model loads
    if checkpoint is None:
        checkpoint = trained_checkpoint()
        if checkpoint is None:
            raise CatvizError(
                f"no --checkpoint given and the shipped {DEFAULT_CHECKPOINT} "
                "is not trained; pass --checkpoint FOLDER"
            )
    known = ProfileSet.load(req.profiles_file)  # the command's one profile set
    runner = CATRunner.from_checkpoint(checkpoint, dtype=req.dtype, profiles=known, note=print)
    names = req.profiles.split(",") if req.profiles is not None else list(runner.profiles)
    console = Console(stderr=True)
    worker_rows: list[tuple[str, str]] = []
    summaries = export_recordings(
        runner,
        recordings,
        names,
        req.out,
        every=req.every,
        max_frames=req.max_frames,
        robot=req.robot,
        checkpoint=checkpoint,
        progress=req.progress,
        console=console,
        config=req.config,
        profile_set=known,
        workers=req.workers,
        address=req.ray_address,
        dtype=req.dtype,
        log=lambda line: console.print(line, highlight=False),
        on_stats=lambda stats: worker_rows.extend(summary_rows(stats)),
    )
    for label, value in worker_rows:
        console.print(f"{label}: {value}", highlight=False)
    for s in summaries:
        Console().print(summary_table(s))
        for note in s.notes:
            console.print(f"{s.recording}: {note}", highlight=False)
    written = [s for s in summaries if s.path is not None]
    if not written:
        raise CatvizError(f"{req.run}: no frame could be exported from any recording")
    console.print(
        f"wrote {len(written)} file(s) to {req.out}/; load one with np.load('{written[0].path}')",
        highlight=False,
    )
