"""The first pass over a recording (:func:`index_recording`): streams, camera, TF, poses
and metadata, read from the small streams only, before any image is."""

from __future__ import annotations

import json
import math
from collections import Counter
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from catviz.config import ReplayConfig
from catviz.core.errors import CatvizError
from catviz.geometry.camera import CameraModel
from catviz.io.bag import NS_PER_S, iter_messages, open_bag
from catviz.io.discovery import POSE_SOURCE_TF, StreamChoice, discover_streams
from catviz.io.messages import decode_camera_info, decode_pose, decode_tf
from catviz.io.tf import TfBuffer

NON_UNIT_QUATERNION = 1e-3  # |q| further from 1 than this gets a note (it is normalised)


@dataclass
class NormRange:
    """How many recorded quaternions were off unit length, and their range (bounded
    memory however long the bag)."""

    off: int = 0
    low: float = math.inf
    high: float = -math.inf

    def add(self, norm: float) -> None:
        if abs(norm - 1.0) > NON_UNIT_QUATERNION:
            self.off += 1
            self.low, self.high = min(self.low, norm), max(self.high, norm)


def _pose_notes(rejected: list[str], q_norms: NormRange) -> list[str]:
    """The index notes about left-out and normalised poses and transforms."""
    notes = []
    if rejected:
        kinds = Counter(r.split(": ", 1)[-1] for r in rejected)
        notes.append(
            f"{len(rejected)} pose/transform samples left out ("
            + ", ".join(f"{n} {k}" for k, n in kinds.most_common())
            + f"; first: {rejected[0]}); frames at their times get no pose"
        )
    if q_norms.off:
        notes.append(
            f"{q_norms.off} orientations were not unit quaternions (|q| from "
            f"{q_norms.low:.3g} to {q_norms.high:.3g}): normalised"
        )
    return notes


@dataclass
class RecordingIndex:
    """What the first pass learns: streams, camera, TF and the names of frames."""

    path: Path
    choice: StreamChoice
    camera: CameraModel | None
    tf: TfBuffer
    world_frame: str | None
    base_frame: str
    camera_frame: str | None
    start_ns: int  # log time of the bag's first message
    end_ns: int
    metadata: dict | None
    notes: list[str]
    counts: dict[str, int]  # messages per topic

    def base_path(self, step_s: float | None = None, max_points: int | None = None) -> np.ndarray:
        """T_world_base (N, 4, 4) over the whole recording where the pose is known: at the
        pose stream's own samples (thinned to at most about ``max_points``), or every
        ``step_s`` seconds from its first sample to its last. Empty without a world frame
        or poses."""
        samples = self.tf.samples(self.base_frame)
        if self.world_frame is None or len(samples) == 0:
            return np.zeros((0, 4, 4))
        if step_s is not None:
            stamps = np.arange(samples[0], samples[-1], int(step_s * NS_PER_S), dtype=np.int64)
        else:
            stamps = samples[:: max(1, len(samples) // max_points)] if max_points else samples
        res = self.tf.lookup_many(self.world_frame, self.base_frame, stamps)
        return res.T[res.ok]


def _pose_frames(
    choice: StreamChoice, config: ReplayConfig, tf: TfBuffer, pose_samples: list
) -> tuple[str | None, str]:
    """World and base frame names from the pose source and config."""
    base = config.frames.base
    world = config.frames.world
    if pose_samples:
        world = world or pose_samples[0].parent
        base = pose_samples[0].child
    elif choice.pose == POSE_SOURCE_TF:
        if not tf.is_dynamic(base) and config.frames.base == "base_link":
            moving = [f for f in tf.frames() if tf.is_dynamic(f)]
            if moving:
                base = sorted(moving)[0]
        if world is None and base in tf.frames():
            world = tf._chain(base)[-1]
    return world, base


def index_recording(
    path: Path, config: ReplayConfig, reader: AnyReader | None = None
) -> RecordingIndex:
    """First pass: discover streams, read camera_info, TF, poses and metadata.

    ``reader``: ``path`` already open (:func:`~catviz.io.bag.open_bag`), left open for
    the caller's second pass; None: opened and closed here."""
    path = Path(path)
    with open_bag(path) if reader is None else nullcontext(reader) as reader:
        choice = discover_streams(reader, path, config)
        small = [
            t for t in (choice.camera_info, *choice.tf, *choice.tf_static, choice.metadata) if t
        ]
        if choice.pose and choice.pose != POSE_SOURCE_TF:
            small.append(choice.pose)
        conns = [c for c in reader.connections if c.topic in small]
        tf = TfBuffer(max_gap_s=config.sync.pose_max_gap_s)
        camera: CameraModel | None = None
        metadata: dict | None = None
        pose_samples = []
        notes: list[str] = []
        rejected: list[str] = []  # poses and transforms left out, and why
        q_norms = NormRange()
        for conn, _t, msg in iter_messages(reader, conns, path):
            topic = conn.topic
            if topic == choice.camera_info:
                if camera is None and config.intrinsics is None:
                    camera = decode_camera_info(msg, topic, notes)
            elif topic in choice.tf or topic in choice.tf_static:
                for st in decode_tf(msg, rejected):
                    q_norms.add(st.q_norm)
                    tf.add(st, static=topic in choice.tf_static)
            elif topic == choice.pose:
                try:
                    st = decode_pose(msg, conn.msgtype, config.frames.base)
                except CatvizError as exc:
                    rejected.append(str(exc))
                    continue
                q_norms.add(st.q_norm)
                pose_samples.append(st)
            elif topic == choice.metadata and metadata is None:
                try:
                    metadata = json.loads(msg.data)  # type: ignore[attr-defined]
                except (ValueError, TypeError):
                    notes.append(f"{topic}: metadata is not JSON; ignored")
        start_ns, end_ns = reader.start_time, reader.end_time
        counts = {name: info.msgcount for name, info in reader.topics.items()}
    notes.extend(_pose_notes(rejected, q_norms))

    if pose_samples:
        parent, child = pose_samples[0].parent, pose_samples[0].child
        if tf.is_dynamic(child):
            notes.append(f"{choice.pose}: {parent}->{child} also on /tf; using /tf for it")
        else:
            for st in pose_samples:
                if st.parent == parent and st.child == child:
                    tf.add(st)
    tf.freeze()  # sorts the samples (and notes duplicate stamps) before the notes are taken
    notes.extend(tf.conflicts)
    world, base = _pose_frames(choice, config, tf, pose_samples)
    camera_frame = config.frames.camera or (camera.frame_id if camera else None)
    return RecordingIndex(
        path,
        choice,
        camera,
        tf,
        world,
        base,
        camera_frame,
        start_ns,
        end_ns,
        metadata,
        notes,
        counts,
    )
