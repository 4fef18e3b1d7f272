"""Turn a recording into a stream of :class:`Frame` objects, one per colour image.

Two passes. The first (:func:`catviz.io.index.index_recording`) reads only the small
streams (camera_info, /tf, /tf_static and the pose topic) into a :class:`TfBuffer`:
replay needs the *future* poses of every frame, so the pose stream must be indexed
before the images are. The second pass streams the
colour, depth and ground-truth images in log-time order and pairs each colour image with
the nearest depth (by header stamp) within the tolerance. Only about one second of
images is ever held in memory, whatever the length of the bag.
"""

from __future__ import annotations

import math
import statistics
from collections import Counter, deque
from collections.abc import Generator
from contextlib import ExitStack, nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection

from catviz.config import ReplayConfig, validate_config
from catviz.core.errors import CatvizError
from catviz.core.values import MAX_SECONDS
from catviz.geometry.camera import CameraModel
from catviz.geometry.mount import Mount
from catviz.io.bag import NS_PER_S, iter_messages, open_bag
from catviz.io.frame import Frame, ReplayStats
from catviz.io.index import RecordingIndex, index_recording
from catviz.io.messages import (
    check_image_size,
    check_jpeg_structure,
    decode_depth_raw,
    decode_image,
    intrinsics_camera,
    stamp_ns,
)

# A colour frame waits for its depth at most this long in *log* time past its own stamp
# plus the tolerance; past that the depth stream is taken to have a hole.
MAX_WAIT_NS = int(1.0 * NS_PER_S)
# Hard cap on buffered depth/GT messages per topic (protects memory on broken stamps).
MAX_BUFFERED = 256
FUTURE_SAMPLE_HZ = 10.0  # sampling of the future path when the base moves by a static chain


class FrameSource:
    """Iterate the frames of one recording; ``stats`` fills in as it goes.

    ``start_s``/``end_s`` are seconds from the first message of the bag; ``every`` keeps
    every N-th colour image of that range. ``keep_open``: open the bag once, for the index
    and then the frames, and keep it open until :meth:`close` (or the end of a ``with``
    block): the bag's files and message types are set up once, not again for the images
    (a replay's first frame comes that much sooner). Otherwise each pass opens it.
    """

    def __init__(
        self,
        path: Path,
        config: ReplayConfig,
        mount: Mount,
        start_s: float | None = None,
        end_s: float | None = None,
        every: int = 1,
        index: RecordingIndex | None = None,
        keep_open: bool = False,
    ) -> None:
        """``mount``: the recording robot's camera mount and future-path horizon (a
        profile's :attr:`~catviz.profiles.RobotProfile.mount`). ``index``: the
        recording's :func:`index_recording`, when the caller has it already (it is the
        costly first pass, independent of the mount)."""
        if every < 1:
            raise CatvizError(f"--every {every}: must be 1 or more")
        validate_config(config)  # flags and files alike, before the bag is opened
        if config.intrinsics is not None:
            intrinsics_camera(config.intrinsics, 1, 1, "")  # the format, once, up front
        for flag, v in (("--start", start_s), ("--end", end_s)):
            if v is not None and not (math.isfinite(v) and 0 <= v <= MAX_SECONDS):
                raise CatvizError(
                    f"{flag} {v}: must be a finite number of seconds in [0, {MAX_SECONDS:g}] "
                    "(from the bag's first message)"
                )
        if start_s is not None and end_s is not None and end_s <= start_s:
            raise CatvizError(f"--end {end_s} must be after --start {start_s}")
        self.path = Path(path)
        self.config = config
        self.mount = mount
        self.every = every
        self._bag = ExitStack()  # holds the reader kept open (keep_open)
        self.reader = self._bag.enter_context(open_bag(self.path)) if keep_open else None
        try:
            self.index = (
                index if index is not None else index_recording(self.path, config, self.reader)
            )
        except BaseException:
            self.close()
            raise
        self.stats = ReplayStats(notes=list(self.index.notes))
        idx = self.index
        self.start_ns = None if start_s is None else idx.start_ns + int(start_s * NS_PER_S)
        self.stop_ns = None if end_s is None else idx.start_ns + int(end_s * NS_PER_S)
        self.skip_log: list[str] = []  # skipped frames since the last drain (replay logs them)
        self._mount_note_done = False
        self._pose_cache: tuple[np.ndarray, np.ndarray] | None = None
        self._resize_note_done = False
        if idx.camera is None and config.intrinsics is None:
            self.close()
            raise CatvizError(
                f"{self.path}: no CameraInfo topic for {idx.choice.rgb}; pass --intrinsics "
                "fx,fy,cx,cy (pixels) or --camera-info-topic"
            )
        self.horizon_s = config.trajectory.horizon_s or mount.horizon_s
        self.horizon_m = config.trajectory.horizon_m or mount.horizon_m

    def close(self) -> None:
        """Close the bag kept open (``keep_open``); nothing otherwise. Idempotent."""
        self.reader = None
        self._bag.close()

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ per frame

    def _camera_for(self, width: int, height: int) -> CameraModel:
        idx = self.index
        if idx.camera is None:
            frame_id = idx.camera_frame or "camera"
            return intrinsics_camera(self.config.intrinsics or "", width, height, frame_id)
        if (idx.camera.width, idx.camera.height) != (width, height):
            if idx.camera.width and not self._resize_note_done:  # 0 x 0: size unknown
                self.stats.notes.append(
                    f"camera_info is {idx.camera.width}x{idx.camera.height} but images are "
                    f"{width}x{height}: intrinsics scaled to the images"
                )
                self._resize_note_done = True
            return idx.camera.scaled_to(width, height)
        return idx.camera

    def _attach_pose(self, frame: Frame) -> None:
        idx, tf = self.index, self.index.tf
        if idx.world_frame is None:
            frame.warn("no pose", "no pose source in the recording")
            return
        try:
            frame.T_world_base = tf.lookup(idx.world_frame, idx.base_frame, frame.stamp_ns)
        except LookupError as exc:
            frame.warn("no pose", str(exc))
        cam_frame = idx.camera_frame
        if cam_frame and cam_frame in tf.frames() and idx.base_frame in tf.frames():
            try:
                frame.T_base_cam = tf.lookup(idx.base_frame, cam_frame, frame.stamp_ns)
            except LookupError as exc:
                frame.warn("no camera extrinsic", str(exc))
        if frame.T_base_cam is None and "no camera extrinsic" not in dict(frame.warnings):
            frame.T_base_cam = self.mount.T_base_cam
            if not self._mount_note_done:
                self.stats.notes.append(
                    f"TF has no camera frame {cam_frame!r} connected to {idx.base_frame!r}: "
                    f"using the {self.mount.name} profile's camera_mount"
                )
                self._mount_note_done = True
        if frame.T_world_base is not None:
            self._attach_future(frame)

    def _attach_future(self, frame: Frame) -> None:
        """Future base poses over the horizon (seconds and path length), from the index."""
        idx, tf = self.index, self.index.tf
        t0 = frame.stamp_ns
        t1 = t0 + int(self.horizon_s * NS_PER_S)
        samples = tf.samples(idx.base_frame)
        if tf.is_dynamic(idx.base_frame) and len(samples):
            # The future runs over the pose stream's own samples: look the whole stream
            # up once (as many poses as the TF buffer already holds) and slice it.
            all_T, all_ok = self._pose_samples()
            i0, i1 = np.searchsorted(samples, [t0, t1], side="right")
            times = np.concatenate([[t0], samples[i0:i1]]).astype(np.int64)
            T = np.concatenate([frame.T_world_base[None], all_T[i0:i1]])  # type: ignore[index]
            ok = np.concatenate([[True], all_ok[i0:i1]])
        else:
            times = np.arange(t0, t1, int(NS_PER_S / FUTURE_SAMPLE_HZ))[1:]
            times = np.concatenate([[t0], times]).astype(np.int64)
            res = tf.lookup_many(idx.world_frame or "", idx.base_frame, times)
            T, ok = res.T, res.ok
        # Keep the future up to the first miss: a gap ends the known future.
        n_ok = int(np.argmin(ok)) if not ok.all() else len(times)
        T = T[:n_ok]
        if len(T) > 1 and self.horizon_m:
            step = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
            dist = np.concatenate([[0.0], np.cumsum(step)])
            T = T[dist <= self.horizon_m]
        frame.future_T_world_base = T
        frame.future_stamps_ns = times[: len(T)]

    def _pose_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """T_world_base (N, 4, 4) and ok (N,) at every sample stamp of the base's edge."""
        if self._pose_cache is None:
            idx = self.index
            res = idx.tf.lookup_many(
                idx.world_frame or "", idx.base_frame, idx.tf.samples(idx.base_frame)
            )
            self._pose_cache = (res.T, res.ok)
        return self._pose_cache

    # ------------------------------------------------------------------ streaming

    def _emit(
        self, n: int, number: int, stamp: int, msg: object, buffers: dict[str, deque]
    ) -> Frame:
        idx, cfg = self.index, self.config
        topic = idx.choice.rgb
        width, height = check_image_size(msg, topic, cfg.sync.max_image_pixels)
        frame = Frame(
            index=n,
            number=number,
            stamp_ns=stamp,
            rgb_topic=topic,
            rgb_msg=msg,
            width=width,
            height=height,
            camera=self._camera_for(width, height),
        )
        if frame.jpeg_bytes is None:
            _ = frame.rgb  # decode now: a bad colour image skips the frame here, not in viz
        else:  # passed to the viewer as is: at least its structure must be whole
            check_jpeg_structure(frame.jpeg_bytes, topic)
        tol = int(cfg.sync.depth_tolerance_s * NS_PER_S)
        if idx.choice.depth:
            match = _nearest(buffers[idx.choice.depth], stamp, tol)
            if match is None:
                frame.warn("no depth", f"no depth within {cfg.sync.depth_tolerance_s * 1e3:.0f} ms")
            else:
                dstamp, dmsg = match
                frame.depth_offset_s = (dstamp - stamp) / NS_PER_S
                try:
                    check_image_size(dmsg, idx.choice.depth, cfg.sync.max_image_pixels)
                    depth, is_mm = decode_depth_raw(dmsg, idx.choice.depth)
                    depth = self._depth_for(depth, frame, is_mm)
                    if is_mm:
                        frame.depth_mm = depth
                    else:
                        frame.depth_m = depth
                except CatvizError as exc:
                    frame.warn("bad depth", str(exc))
        for gt_topic in idx.choice.ground_truth:
            match = _nearest(buffers[gt_topic], stamp, tol)
            if match is not None:
                try:
                    check_image_size(match[1], gt_topic, cfg.sync.max_image_pixels)
                    frame.ground_truth[gt_topic] = decode_image(match[1], gt_topic)[0]
                except CatvizError as exc:
                    frame.warn("bad ground truth", str(exc))
        self._attach_pose(frame)
        return frame

    def _depth_for(self, depth: np.ndarray, frame: Frame, is_mm: bool) -> np.ndarray:
        if depth.shape != (frame.height, frame.width):
            if not self._resize_note_done:
                self.stats.notes.append(
                    f"depth is {depth.shape[1]}x{depth.shape[0]}, colour {frame.width}x"
                    f"{frame.height}: depth resized (nearest), assuming registered depth"
                )
                self._resize_note_done = True
            depth = cv2.resize(depth, (frame.width, frame.height), interpolation=cv2.INTER_NEAREST)
        if not (depth.any() if is_mm else np.isfinite(depth).any()):
            frame.warn("empty depth", "depth image has no valid pixel (all 0/NaN/inf)")
        return depth

    def __iter__(self) -> Generator[Frame, None, None]:
        idx, stats = self.index, self.stats
        choice = idx.choice
        aux = [t for t in (choice.depth, *choice.ground_truth) if t]
        buffers: dict[str, deque] = {t: deque(maxlen=MAX_BUFFERED) for t in aux}
        latest: dict[str, int] = {t: -1 for t in aux}
        pending: deque[tuple[int, int, object]] = deque()  # (stamp, number, message)
        tol = int(self.config.sync.depth_tolerance_s * NS_PER_S)
        last_rgb = -1
        shown = 0
        guards = {t: StampGuard() for t in (choice.rgb, *aux)}
        dropped: Counter[str] = Counter()
        with open_bag(self.path) if self.reader is None else nullcontext(self.reader) as reader:
            conns = [c for c in reader.connections if c.topic in (choice.rgb, *aux)]
            rgb_conns = [c for c in conns if c.topic == choice.rgb]
            # A frame's number is its colour message's position in the whole recording,
            # so that --start and --every keep the recording's numbering.
            before = _count_before(reader, rgb_conns, self.path, self.start_ns)
            stream = iter_messages(reader, conns, self.path, self.start_ns, self.stop_ns)
            for conn, log_ns, msg in stream:
                if conn.topic == choice.rgb:
                    stats.frames_read += 1
                    number = before + stats.frames_read - 1
                    stamp = _stamp_or_log(msg, log_ns)
                    jumps = guards[conn.topic].jumps
                    if not guards[conn.topic].accept(stamp, log_ns):
                        stats.skipped["timestamp far from its log time"] += 1
                        self.skip_log.append(
                            f"skipped frame stamped t={stamp / NS_PER_S:.3f} s, logged at "
                            f"{log_ns / NS_PER_S:.3f} s: a stamp {MAX_STAMP_JUMP_S:.0f}+ s away "
                            "from the stream's clock"
                        )
                        continue
                    if guards[conn.topic].jumps != jumps:
                        last_rgb = -1  # a new clock: "in order" starts again
                    if stamp <= last_rgb:
                        stats.skipped["timestamp out of order"] += 1
                        self.skip_log.append(
                            f"skipped frame at t={stamp / NS_PER_S:.3f} s: stamp not after the "
                            f"previous colour image ({last_rgb / NS_PER_S:.3f} s)"
                        )
                        continue
                    last_rgb = stamp
                    if (stats.frames_read - 1) % self.every:
                        continue
                    stats.frames_selected += 1
                    pending.append((stamp, number, msg))
                else:
                    stamp = _stamp_or_log(msg, log_ns)
                    if not guards[conn.topic].accept(stamp, log_ns):
                        dropped[conn.topic] += 1
                        continue
                    buffers[conn.topic].append((stamp, msg))
                    latest[conn.topic] = max(latest[conn.topic], stamp)
                while pending and _ready(pending[0][0], latest, tol, log_ns):
                    stamp, number, rgb_msg = pending.popleft()
                    frame = self._finish(shown, number, stamp, rgb_msg, buffers)
                    if frame is not None:
                        shown += 1
                        yield frame
                oldest = pending[0][0] if pending else last_rgb
                for buf in buffers.values():
                    while buf and buf[0][0] < oldest - tol:
                        buf.popleft()
            while pending:
                stamp, number, rgb_msg = pending.popleft()
                frame = self._finish(shown, number, stamp, rgb_msg, buffers)
                if frame is not None:
                    shown += 1
                    yield frame
        for topic, n in sorted(dropped.items()):
            stats.notes.append(
                f"{topic}: {n} messages stamped {MAX_STAMP_JUMP_S:.0f}+ s away "
                "from the stream's clock were dropped"
            )
        for topic, g in guards.items():
            if g.jumps:
                stats.notes.append(
                    f"{topic}: the stamps' clock jumped {g.jumps} time(s) "
                    "(stamp - log time changed for good); followed it"
                )

    def _finish(
        self, n: int, number: int, stamp: int, msg: object, buffers: dict[str, deque]
    ) -> Frame | None:
        """Assemble one frame, or count it as skipped when its colour image is unusable."""
        try:
            frame = self._emit(n, number, stamp, msg, buffers)
        except CatvizError as exc:
            self.stats.skipped[_reason(exc)] += 1
            self.skip_log.append(f"skipped frame at t={stamp / NS_PER_S:.3f} s: {exc}")
            return None
        self.stats.frames_shown += 1
        kinds = {k for k, _ in frame.warnings}
        if frame.has_depth and frame.T_world_base is not None:
            self.stats.frames_synced += 1
        for kind in kinds:
            self.stats.warnings[kind] += 1
        return frame


def _count_before(
    reader: AnyReader, connections: list[Connection], path: Path, stop_ns: int | None
) -> int:
    """Messages on ``connections`` logged before ``stop_ns`` (0 without one); reads their
    timestamps only, never decodes a payload."""
    if stop_ns is None or not connections:
        return 0
    try:
        return sum(1 for _ in reader.messages(connections=connections, stop=stop_ns))
    except Exception as exc:  # rosbags raises many kinds on a truncated file
        raise CatvizError(
            f"{path}: reading failed before --start ({type(exc).__name__}: {exc}); "
            "the bag may be truncated or corrupt"
        ) from None


MAX_STAMP_JUMP_S = 60.0  # a stamp this far off its stream's (stamp - log time) is bad
STAMP_WINDOW = 5  # the stream's clock: the median offset of this many accepted messages
CLOCK_JUMP_CONFIRM = 5  # ... unless this many in a row agree: then the clock jumped


@dataclass
class StampGuard:
    """Keeps one wrongly stamped message from derailing a stream.

    Header stamps and log times may differ by any constant (sim time, a clock set wrong at
    recording), so each message is judged by its offset = stamp - log time against the
    stream's: the median offset of its last accepted messages. One image stamped five
    years ahead is then one bad message, not a stamp every later frame is "before". When
    ``CLOCK_JUMP_CONFIRM`` rejected messages in a row agree with each other, the clock
    really changed: the guard follows it (counted in ``jumps``).
    """

    recent: deque = field(default_factory=lambda: deque(maxlen=STAMP_WINDOW))
    rejected: list[int] = field(default_factory=list)
    jumps: int = 0

    def accept(self, stamp_ns: int, log_ns: int) -> bool:
        offset = stamp_ns - log_ns
        limit = MAX_STAMP_JUMP_S * NS_PER_S
        if not self.recent or abs(offset - statistics.median(self.recent)) <= limit:
            self.recent.append(offset)
            self.rejected.clear()
            return True
        self.rejected.append(offset)
        if (
            len(self.rejected) >= CLOCK_JUMP_CONFIRM
            and max(self.rejected) - min(self.rejected) <= limit
        ):
            self.recent.clear()
            self.recent.extend(self.rejected)
            self.rejected.clear()
            self.jumps += 1
            return True
        return False


def _reason(exc: CatvizError) -> str:
    """The short reason of a decode error ("topic: reason (details)" → "reason")."""
    return str(exc).split(": ", 1)[-1].split(" (")[0]


def _ready(stamp: int, latest: dict[str, int], tol: int, log_ns: int) -> bool:
    """A pending colour frame is complete once every aux stream is past its window."""
    if log_ns > stamp + tol + MAX_WAIT_NS:
        return True
    return all(t >= stamp + tol for t in latest.values())


def _nearest(buf: deque, stamp: int, tol: int) -> tuple[int, object] | None:
    best = None
    best_dt = tol + 1
    for s, msg in buf:
        dt = abs(s - stamp)
        if dt < best_dt:
            best, best_dt = (s, msg), dt
    return best


def _stamp_or_log(msg: object, log_ns: int) -> int:
    """Header stamp, or the log time when the publisher left the stamp at zero."""
    s = stamp_ns(msg)
    return s if s > 0 else log_ns


__all__ = ["FrameSource"]
