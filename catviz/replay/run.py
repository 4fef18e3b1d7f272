"""``catviz replay``: stream a recording through the pipeline into a Rerun sink."""

from __future__ import annotations

import os
import subprocess
import time
from collections import deque
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import rerun as rr
from rich.markup import escape
from rich.progress import Progress

from catviz.config import ReplayConfig
from catviz.core.atomic import output_lock
from catviz.core.console import progress_bar, rate_text
from catviz.core.errors import CatvizError
from catviz.core.paths import check_output_file
from catviz.core.procs import stop_group
from catviz.core.startup import end_startup
from catviz.core.threads import frame_parallel
from catviz.io.bag import NS_PER_S, recording_name
from catviz.io.frame import ReplayStats
from catviz.io.index import RecordingIndex
from catviz.io.sync import FrameSource
from catviz.pipeline import Pipeline
from catviz.profiles import ProfileSet
from catviz.replay.sink import Sink, check_sink, flush, open_stream
from catviz.replay.views import LabelsView, MetricsView, ModelOptions, PlanView, load_model
from catviz.viz.blueprint import replay_blueprint
from catviz.viz.log import (
    ScalarColumns,
    depth_display_max_m,
    gt_entity,
    log_frame,
    log_labels_static,
    log_model_static,
    log_plan_static,
    log_static,
)
from catviz.viz.paths import LOG

MAX_STATIC_PATH_POINTS = 5000
# The SDK queues logged data for its writer thread without bound; waiting for it every
# so many frames keeps memory flat when logging outpaces the disk or the viewer.
FLUSH_EVERY_FRAMES = 50


def _recorded_path(index: RecordingIndex) -> np.ndarray:
    """Positions (N, 3) of the base over the whole recording, for the static 3D path."""
    return index.base_path(max_points=MAX_STATIC_PATH_POINTS)[:, :3, 3]


@dataclass
class ReplayResult:
    """Counts for the summary, and the local server process when serving (--serve)."""

    stats: ReplayStats
    server: subprocess.Popen | None = None
    metrics: MetricsView | None = None
    plans: PlanView | None = None


def run_replay(
    path: Path,
    config: ReplayConfig,
    sink: Sink,
    start_s: float | None = None,
    end_s: float | None = None,
    every: int = 1,
    show_progress: bool = True,
    model: ModelOptions | None = None,
    labels_dir: Path | None = None,
    metrics: MetricsView | None = None,
    plans: PlanView | None = None,
) -> ReplayResult:
    """Replay one recording into ``sink``; returns the counts for the summary.

    ``metrics`` (needs ``model``): per-frame path metrics per profile as time series;
    ``plans`` (needs ``model``): each profile's pure-pursuit plan on its map. A file
    sink is held for the whole replay: a second replay onto it fails at once."""
    with ExitStack() as held:  # the output lock and the open bag, for the whole replay
        if sink.kind == "save":
            # before any work, and never onto the recording itself
            target = check_output_file(
                Path(sink.target or f"{recording_name(path)}.rrd"), "--save", [path]
            )
            held.enter_context(output_lock(target, "--save"))
        args = (path, config, sink, start_s, end_s, every, show_progress, model, labels_dir)
        return _replay(held, *args, metrics, plans)


def _replay(
    held: ExitStack,
    path: Path,
    config: ReplayConfig,
    sink: Sink,
    start_s: float | None,
    end_s: float | None,
    every: int,
    show_progress: bool,
    model: ModelOptions | None,
    labels_dir: Path | None,
    metrics: MetricsView | None,
    plans: PlanView | None,
) -> ReplayResult:
    name = recording_name(path)
    check_sink(sink)  # a viewer that cannot be reached: before the model loads
    # the command's one profile set: the recording robot's, and the model's footprints
    profiles = ProfileSet.load(None if model is None else model.profiles_file)
    profile = profiles.get_profile(config.profile)
    # One reader for both passes, the index and then the frames (``held`` closes it)
    source = held.enter_context(
        FrameSource(path, config, profile.mount, start_s, end_s, every, keep_open=True)
    )
    index = source.index
    gt_entities = sorted({e for t in index.choice.ground_truth if (e := gt_entity(t))})
    runner, model_profiles = (None, []) if model is None else load_model(model, profiles, profile)
    labels = None if labels_dir is None else LabelsView.load(labels_dir)
    if metrics is not None and model is None:
        raise CatvizError("--metrics scores the model's maps: replay with a model")
    if plans is not None and model is None:
        raise CatvizError("--plan plans on the model's maps: replay with a model")
    blueprint = replay_blueprint(
        gt_entities,
        [p.name for p in model_profiles],
        labels=labels is not None,
        metrics=metrics is not None,
        plan=plans is not None,
    )
    pipeline = Pipeline(config, profile, runner, model_profiles, plan=plans is not None)
    expected = max(1, index.counts.get(index.choice.rgb, 0) // every)
    past: deque[tuple[int, np.ndarray]] = deque()
    past_ns = int(config.trajectory.past_s * NS_PER_S)
    static_done = False
    viz = config.viz
    rec, tmp, server = open_stream(sink, name, blueprint)
    # A file is read after the replay: its time series can go in batches (far fewer
    # calls); a live viewer gets every value as it happens.
    columns = ScalarColumns() if sink.kind == "save" else None
    t0 = time.perf_counter()
    try:
        with progress_bar(fields="{task.fields[rate]}", remaining=True) as bar:
            task = bar.add_task(f"replay {name}", total=expected, rate="", visible=show_progress)
            # Frames go through the pipeline on the policy's threads, a few ahead of
            # the one logged here (catviz.core.threads.frame_parallel): logging, decoding
            # and the model overlap, and each frame is computed as in a serial run.
            for frame, processed in frame_parallel(pipeline.process, source):
                if not static_done:
                    # one depth colour range for the whole replay, from its first frame
                    depth_max = depth_display_max_m(
                        frame.depth if frame.has_depth else None, viz.depth_max_m
                    )
                    viz = replace(viz, depth_max_m=depth_max)
                    log_static(
                        rec, frame.camera, _recorded_path(index), bool(gt_entities), depth_max
                    )
                    if runner is not None:
                        log_model_static(
                            rec,
                            runner.class_names,
                            [p.name for p in model_profiles],
                            (frame.width, frame.height),
                            runner.out_size,
                        )
                    if labels is not None:
                        log_labels_static(rec, labels.min_confidence, labels.min_iou)
                    if plans is not None:
                        log_plan_static(rec, [p.name for p in model_profiles])
                    static_done = True
                result = processed.result()
                if frame.T_world_base is not None:
                    past.append((frame.stamp_ns, frame.T_world_base[:3, 3]))
                while past and past[0][0] < frame.stamp_ns - past_ns:
                    past.popleft()
                log_frame(
                    rec,
                    result,
                    np.array([p for _, p in past]),
                    viz,
                    columns,
                    planning=plans is not None,
                )
                end_startup()  # the first frame is out: the collector runs again (once)
                if labels is not None:
                    labels.log(rec, result, config.viz.jpeg_quality)
                if metrics is not None:
                    metrics.log(rec, result, columns)
                if plans is not None:
                    plans.log(rec, result)
                _log_skips(rec, source, bar)
                if frame.index % FLUSH_EVERY_FRAMES == FLUSH_EVERY_FRAMES - 1:
                    if columns is not None:
                        columns.send(rec)
                    flush(rec, sink)
                fps = (frame.index + 1) / max(time.perf_counter() - t0, 1e-9)
                bar.update(task, completed=frame.index + 1, rate=rate_text(fps))
        if columns is not None:
            columns.send(rec)
        flush(rec, sink)
        rec.disconnect()
        stats = source.stats
        if stats.frames_shown == 0:
            why = ", ".join(f"{n} {r}" for r, n in stats.skipped.items()) or "no colour image"
            raise CatvizError(f"{path}: no frame could be shown ({why}); see: catviz info {path}")
        if tmp is not None:
            os.replace(tmp, Path(sink.target or f"{name}.rrd"))
    except BaseException:
        if server is not None:  # a failed or interrupted replay leaves no server behind
            stop_group(server)
        raise
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()
    return ReplayResult(stats, server, metrics, plans)


def _log_skips(rec: rr.RecordingStream, source: FrameSource, bar: Progress) -> None:
    """Skipped frames go to the viewer's log and to the terminal, then are cleared."""
    for line in source.skip_log:
        rec.log(LOG, rr.TextLog(line, level=rr.TextLogLevel.WARN))
        bar.console.print(f"[yellow]warning:[/] {escape(line)}", highlight=False)
    source.skip_log.clear()
